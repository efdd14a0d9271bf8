//! A headless Bevy app (MinimalPlugins + assets + transforms + animation, no window, no GPU) loads
//! a sample through the plugin, plays `walk.bvh#Animation0` with Bevy's AnimationPlayer, and the
//! joints' transforms equal the bvh2gltf runtime's sampling of the same glTF at the same times
//! (within 1e-5 of the skeleton height). Once with the load-time conversion, once through Bevy's
//! asset processor with settings from a `.meta` file.

use std::path::{Path, PathBuf};
use std::time::Duration;

use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy_animation::graph::{AnimationGraph, AnimationGraphHandle};
use bevy_animation::{AnimationClip, AnimationPlayer, AnimationPlugin};
use bevy_asset::processor::{AssetProcessor, FileTransactionLogFactory};
use bevy_asset::{AssetMode, AssetPlugin, AssetServer, Assets, Handle, LoadState};
use bevy_bvh2gltf::{Bvh2GltfPlugin, BvhAnimation, BvhSettings};
use bvh2gltf_runtime::Rig;

fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../samples")
}

/// The app: MinimalPlugins, the asset server over `assets` (processed into `processed` when
/// given), transforms, animation and the plugin; time advances 17.3 ms per update.
fn app(assets: &Path, processed: Option<&Path>) -> App {
    let mut app = App::new();
    let mut asset_plugin = AssetPlugin {
        file_path: assets.display().to_string(),
        ..default()
    };
    if let Some(p) = processed {
        asset_plugin.mode = AssetMode::Processed;
        asset_plugin.processed_file_path = p.display().to_string();
    }
    app.add_plugins((
        MinimalPlugins,
        asset_plugin,
        TransformPlugin,
        AnimationPlugin,
        Bvh2GltfPlugin,
    ));
    if let Some(p) = processed {
        // The processor's transaction log goes to `imported_assets/log` below the crate unless
        // told otherwise: keep it in the test's folder.
        let log = FileTransactionLogFactory {
            file_path: p.join("log"),
        };
        let processor = app.world().resource::<AssetProcessor>();
        assert!(processor.data().set_log_factory(Box::new(log)).is_ok());
    }
    app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(
        0.0173,
    )));
    app
}

/// Runs updates until `done` (at most 20 s of wall time).
fn update_until(app: &mut App, what: &str, mut done: impl FnMut(&mut App) -> bool) {
    let start = std::time::Instant::now();
    while !done(app) {
        assert!(
            start.elapsed().as_secs() < 20,
            "timed out waiting for {what}"
        );
        app.update();
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Loads `walk.bvh` through the plugin, plays its clip and compares every frame with `rig`;
/// returns how many frames were compared.
fn play_and_compare(app: &mut App, rig: &Rig) -> usize {
    let server = app.world().resource::<AssetServer>().clone();
    let animation: Handle<BvhAnimation> = server.load("walk.bvh");
    let clip: Handle<AnimationClip> = server.load("walk.bvh#Animation0");
    update_until(app, "walk.bvh to load", |_| {
        if let LoadState::Failed(e) = server.load_state(&animation) {
            panic!("walk.bvh failed to load: {e}");
        }
        server.is_loaded_with_dependencies(&animation) && server.is_loaded(&clip)
    });
    let (graph, node) = AnimationGraph::from_clip(clip.clone());
    let graph = app
        .world_mut()
        .resource_mut::<Assets<AnimationGraph>>()
        .add(graph);
    let mut player = AnimationPlayer::default();
    player.play(node);
    let root = app
        .world_mut()
        .spawn((player, AnimationGraphHandle(graph), Transform::default()))
        .id();
    let anim = app
        .world()
        .resource::<Assets<BvhAnimation>>()
        .get(&animation)
        .cloned()
        .expect("loaded");
    let entities = {
        let world = app.world_mut();
        let mut commands = world.commands();
        let entities = anim.spawn_skeleton(&mut commands, root);
        world.flush();
        entities
    };
    let duration = anim.duration;
    let joints: Vec<_> = anim.joints.iter().cloned().zip(entities).collect();
    assert!(
        (duration as f64 - rig.duration()).abs() < 1e-6,
        "{duration} vs {}",
        rig.duration()
    );
    let nodes: Vec<usize> = joints
        .iter()
        .map(|(j, _)| rig.node_named(&j.name).expect("same nodes"))
        .collect();
    assert_eq!(nodes.len(), rig.nodes.len());

    // The skeleton height, from the rest pose.
    let (mut pose, mut at) = (Vec::new(), Vec::new());
    rig.world_positions(0.0, &mut pose, &mut at);
    let height = (0..3)
        .map(|k| {
            let v = at.iter().map(|p| p.to_array()[k]);
            v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
        })
        .fold(0.0, f64::max);
    assert!(height > 1.0, "{height}");

    let mut compared = 0;
    let mut last = 0.0f32;
    let mut skipped = false;
    while last < duration {
        app.update();
        let world = app.world_mut();
        let seek = world
            .get::<AnimationPlayer>(root)
            .and_then(|p| p.playing_animations().next().map(|(_, a)| a.seek_time()))
            .expect("playing");
        last = seek;
        if seek == 0.0 {
            continue; // not started yet: nothing sampled
        }
        // The frame the animation graph is first used on can leave the joints at rest (the
        // graph is prepared in that frame's PostUpdate): once, and only if nothing moved.
        let at_rest = joints
            .iter()
            .all(|(j, e)| world.get::<Transform>(*e) == Some(&j.transform));
        if at_rest && !skipped {
            skipped = true;
            continue;
        }
        let t = seek as f64;
        rig.local_pose(t, &mut pose);
        rig.world_positions(t, &mut Vec::new(), &mut at);
        for ((joint, entity), &n) in joints.iter().zip(&nodes) {
            let local = world.get::<Transform>(*entity).expect("joint");
            let global = world.get::<GlobalTransform>(*entity).expect("joint");
            let want = pose[n].transform;
            let dt = distance(local.translation.to_array(), want.translation.to_array());
            let r = local.rotation.to_array();
            let w = want.rotation.to_array();
            // 2 |r - w| (either sign: q and -q are one rotation) is the angle between them, up to
            // O(angle^3); acos of the dot product would drown in the f32 norm's rounding.
            let apart = |sign: f64| {
                (0..4)
                    .map(|k| (r[k] as f64 - sign * w[k]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            };
            let angle = 2.0 * apart(1.0).min(apart(-1.0));
            let dw = distance(global.translation().to_array(), at[n].to_array());
            for (what, err) in [
                ("local translation", dt),
                ("local rotation (rad x height)", angle * height),
                ("world position", dw),
            ] {
                assert!(
                    err <= 1e-5 * height,
                    "{} at t = {t}: {what} differs by {err:e} (height {height})",
                    joint.name
                );
            }
        }
        compared += 1;
    }
    compared
}

/// The distance between a Bevy (f32) and a runtime (f64) point.
fn distance(a: [f32; 3], b: [f64; 3]) -> f64 {
    (0..3)
        .map(|k| (a[k] as f64 - b[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn load_time_conversion_plays_as_the_runtime_samples() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(samples().join("walk.bvh"), dir.path().join("walk.bvh")).unwrap();
    std::fs::write(
        dir.path().join("walk.bvh.meta"),
        r#"(
    meta_format_version: "1.0",
    asset: Load(
        loader: "bevy_bvh2gltf::BvhLoader",
        settings: (convert: {"keys": "all"}),
    ),
)
"#,
    )
    .unwrap();
    let mut app = app(dir.path(), None);
    // The same conversion as the loader's, with the .meta file's settings.
    let bvh = std::fs::read(samples().join("walk.bvh")).unwrap();
    let mut meta = BvhSettings::default();
    meta.convert.insert("keys".into(), "all".into());
    let settings = meta.settings().unwrap();
    let glb = bvh2gltf_convert::convert::convert(&bvh, "walk", &settings)
        .unwrap()
        .glb;
    let rig = Rig::from_slice(&glb, Path::new("walk.glb")).unwrap();
    let frames = play_and_compare(&mut app, &rig);
    assert!(frames > 100, "{frames} frames compared");
}

#[test]
fn the_asset_processor_writes_our_gltf_with_the_meta_settings() {
    let dir = tempfile::tempdir().unwrap();
    let (assets, processed) = (
        dir.path().join("assets"),
        dir.path().join("imported_assets"),
    );
    std::fs::create_dir_all(&assets).unwrap();
    std::fs::copy(samples().join("walk.bvh"), assets.join("walk.bvh")).unwrap();
    std::fs::write(
        assets.join("walk.bvh.meta"),
        r#"(
    meta_format_version: "1.0",
    asset: Process(
        processor: "bevy_bvh2gltf::BvhProcessor",
        settings: (
            convert: {"keys": "bounded", "tolerance": "0.05%"},
        ),
    ),
)
"#,
    )
    .unwrap();
    let mut app = app(&assets, Some(&processed));
    let bvh = std::fs::read(samples().join("walk.bvh")).unwrap();
    let mut meta = BvhSettings::default();
    meta.convert.insert("keys".into(), "bounded".into());
    meta.convert.insert("tolerance".into(), "0.05%".into());
    let glb = bvh2gltf_convert::convert::convert(&bvh, "walk", &meta.settings().unwrap())
        .unwrap()
        .glb;
    let rig = Rig::from_slice(&glb, Path::new("walk.glb")).unwrap();
    let frames = play_and_compare(&mut app, &rig);
    assert!(frames > 100, "{frames} frames compared");
    // What the processor wrote is the converter's file, byte for byte, loaded by our loader.
    let written = std::fs::read(processed.join("walk.bvh")).unwrap();
    assert!(
        written == glb,
        "the processed file is not the converter's GLB"
    );
    let meta = std::fs::read_to_string(processed.join("walk.bvh.meta")).unwrap();
    assert!(meta.contains("bevy_bvh2gltf::ConvertedBvhLoader"), "{meta}");
}

#[test]
fn settings_are_pipeline_convert_keys_and_compress_is_refused() {
    let mut s = BvhSettings::default();
    assert_eq!(s.settings().unwrap(), bvh2gltf_convert::Settings::default());
    s.convert.insert("threshhold".into(), 10.0.into());
    let e = s.settings().unwrap_err().to_string();
    assert!(e.contains("threshhold") && e.contains("unknown"), "{e}");
    let mut s = BvhSettings::default();
    s.convert.insert("keys".into(), "bounded".into());
    s.convert.insert("compress".into(), "meshopt".into());
    let e = s.settings().unwrap_err().to_string();
    assert!(e.contains("compress"), "{e}");
}

//! Property tests on random skeletons and motions (proptest, fixed seed; `BVH2GLTF_PROP_SEED`
//! and `PROPTEST_CASES` vary them for longer runs): 1-300 joints and End Sites, depth up to 100,
//! random channel sets and orders with position channels anywhere.
//! - our BVH writer -> parse gives the same model, and writing it again the same text;
//! - `--keys all` plays back within 1e-4 % of the skeleton height of a forward kinematics
//!   computed here (not the project's);
//! - in every lossy mode, the reported error equals the error re-measured here from the written
//!   bytes (played by the runtime) against that same forward kinematics.

use glam::{DMat3, DVec3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

use bvh2gltf_bvh::{parse, write, Bvh, Channel, Joint};
use bvh2gltf_convert::clip::Positions;
use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::units::ScaleSetting;
use bvh2gltf_convert::Settings;
use bvh2gltf_core::rng::Rng;

const ALL: [Channel; 6] = [
    Channel::Xposition,
    Channel::Yposition,
    Channel::Zposition,
    Channel::Xrotation,
    Channel::Yrotation,
    Channel::Zrotation,
];

/// A random skeleton of `n` joints and End Sites (depth-first, depth <= 100) with `frames`
/// frames of random motion, from `seed`.
fn random_bvh(n: usize, frames: usize, seed: u64) -> Bvh {
    let mut rng = Rng::new(seed);
    let mut joints: Vec<Joint> = Vec::with_capacity(n);
    let mut depth: Vec<usize> = Vec::with_capacity(n);
    // the joints a new one may hang from: the path from the root to the last joint
    let mut path: Vec<usize> = Vec::new();
    let mut channels = 0;
    // from bushy (half the joints start a branch) to nearly one long chain
    let bias = 50 + rng.below(50);
    for i in 0..n {
        let parent = if i == 0 {
            None
        } else {
            // the last joint (a chain goes on) as often as this skeleton's bias says, else
            // anywhere up the path; depth <= 100
            let k = if rng.below(100) < bias {
                path.len() - 1
            } else {
                rng.below(path.len())
            };
            let mut p = path[k];
            while depth[p] >= 99 {
                p = joints[p].parent.unwrap_or(0);
            }
            Some(p)
        };
        let d = parent.map_or(0, |p| depth[p] + 1);
        // an End Site only under the last joint, while it has no children
        let end_site =
            i > 0 && parent == Some(i - 1) && !joints[i - 1].end_site && rng.below(5) == 0;
        let mut chans: Vec<Channel> = Vec::new();
        if !end_site {
            let mut order = ALL;
            for a in (1..6).rev() {
                order.swap(a, rng.below(a + 1));
            }
            let count = if i == 0 {
                1 + rng.below(6)
            } else {
                rng.below(7)
            };
            chans = order[..count].to_vec();
        }
        let name = match parent {
            Some(p) if end_site => format!("{}_end", joints[p].name),
            _ => format!("J{i}x{}", rng.below(1000)),
        };
        let mut offset = [0.0; 3];
        for o in &mut offset {
            *o = rng.range(-20.0, 20.0);
        }
        joints.push(Joint {
            name,
            parent,
            offset,
            channels: chans.clone(),
            first_channel: channels,
            end_site,
            line: 0,
        });
        channels += chans.len();
        depth.push(d);
        // the new path: up to the parent, then this joint (End Sites take no children)
        if let Some(p) = parent {
            let at = path.iter().position(|&x| x == p).unwrap_or(0);
            path.truncate(at + 1);
        }
        if !end_site {
            path.push(i);
        }
        if path.is_empty() {
            path.push(0);
        }
    }
    let mut motion = Vec::with_capacity(frames * channels);
    for _ in 0..frames {
        for j in &joints {
            for c in &j.channels {
                motion.push(if c.is_position() {
                    rng.range(-50.0, 50.0)
                } else {
                    rng.range(-180.0, 180.0)
                });
            }
        }
    }
    let frame_time = [1.0 / 30.0, 1.0 / 120.0, 0.0083333, 0.05][rng.below(4)];
    Bvh {
        joints,
        frame_time,
        frames,
        channels,
        motion: bvh2gltf_bvh::Motion::new(channels, motion),
        warnings: Vec::new(),
    }
}

fn runner(cases: u32) -> TestRunner {
    let seed: u64 = std::env::var("BVH2GLTF_PROP_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20261216);
    let mut bytes = [0u8; 32];
    bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(cases);
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &bytes),
    )
}

fn skeletons() -> impl Strategy<Value = Bvh> {
    (1usize..=300, 1usize..=8, any::<u64>()).prop_map(|(n, f, s)| random_bvh(n, f, s))
}

/// World positions `[frame][joint]` by a forward kinematics written here: intrinsic rotations in
/// channel order, position channels replacing the OFFSET.
fn own_fk(bvh: &Bvh) -> Vec<Vec<DVec3>> {
    (0..bvh.frames)
        .map(|i| {
            let values = &*bvh.frame(i);
            let mut world: Vec<(DMat3, DVec3)> = Vec::with_capacity(bvh.joints.len());
            for j in &bvh.joints {
                let mut r = DMat3::IDENTITY;
                let mut t = DVec3::from_array(j.offset);
                if j.channels.iter().any(|c| c.is_position()) {
                    t = DVec3::ZERO;
                }
                for (k, c) in j.channels.iter().enumerate() {
                    let v = values[j.first_channel + k];
                    match c {
                        Channel::Xposition => t.x = v,
                        Channel::Yposition => t.y = v,
                        Channel::Zposition => t.z = v,
                        Channel::Xrotation => r *= DMat3::from_rotation_x(v.to_radians()),
                        Channel::Yrotation => r *= DMat3::from_rotation_y(v.to_radians()),
                        Channel::Zrotation => r *= DMat3::from_rotation_z(v.to_radians()),
                    }
                }
                world.push(match j.parent {
                    Some(p) => (world[p].0 * r, world[p].1 + world[p].0 * t),
                    None => (r, t),
                });
            }
            world.into_iter().map(|w| w.1).collect()
        })
        .collect()
}

/// The largest extent of the rest pose (OFFSETs only), as the project defines the height.
fn own_height(bvh: &Bvh) -> f64 {
    let mut rest: Vec<DVec3> = Vec::with_capacity(bvh.joints.len());
    for j in &bvh.joints {
        let o = DVec3::from_array(j.offset);
        rest.push(j.parent.map_or(o, |p| rest[p] + o));
    }
    let (lo, hi) = rest.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(a, b), p| (a.min(*p), b.max(*p)),
    );
    (hi - lo).max_element()
}

#[test]
fn random_skeletons_reach_the_depth_limit_and_mix_channels() {
    let depth = |b: &Bvh| {
        let mut d = vec![0usize; b.joints.len()];
        for (i, j) in b.joints.iter().enumerate() {
            d[i] = j.parent.map_or(0, |p| d[p] + 1);
        }
        d.into_iter().max().unwrap_or(0)
    };
    let many: Vec<Bvh> = (0..20).map(|s| random_bvh(300, 1, s)).collect();
    let deepest = many.iter().map(depth).max().unwrap();
    assert!((60..=100).contains(&deepest), "deepest {deepest}");
    // position channels below the root, and End Sites, occur
    assert!(many
        .iter()
        .any(|b| b.joints[1..].iter().any(|j| j.has_position())));
    assert!(many.iter().any(|b| b.joints.iter().any(|j| j.end_site)));
}

#[test]
fn written_bvh_parses_back_to_the_same_model() {
    runner(48)
        .run(&skeletons(), |bvh| {
            let text = write::to_text(&bvh);
            let back = parse(text.as_bytes(), &Default::default())
                .map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
            prop_assert_eq!(back.joints.len(), bvh.joints.len());
            for (a, b) in bvh.joints.iter().zip(&back.joints) {
                prop_assert_eq!(&a.name, &b.name);
                prop_assert_eq!(a.parent, b.parent);
                prop_assert_eq!(a.offset, b.offset);
                prop_assert_eq!(&a.channels, &b.channels);
                prop_assert_eq!(a.first_channel, b.first_channel);
                prop_assert_eq!(a.end_site, b.end_site);
            }
            prop_assert_eq!(back.frames, bvh.frames);
            prop_assert_eq!(back.frame_time, bvh.frame_time);
            prop_assert_eq!(&back.motion, &bvh.motion);
            prop_assert!(back.warnings.is_empty(), "{:?}", back.warnings);
            prop_assert_eq!(write::to_text(&back), text);
            Ok(())
        })
        .unwrap();
}

/// Converts `bvh` (written to a file) with `settings`; returns the report and the played-back
/// error (max % of height) re-measured here.
fn convert_and_remeasure(
    bvh: &Bvh,
    settings: &Settings,
) -> Result<(bvh2gltf_convert::convert::Report, f64), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("r.bvh");
    std::fs::write(&input, write::to_text(bvh)).unwrap();
    let output = dir.path().join("r.glb");
    let report = bvh2gltf_convert::convert::convert_file(&input, &output, settings)
        .map_err(|e| TestCaseError::fail(format!("conversion failed: {e}")))?;
    let rig = bvh2gltf_runtime::Rig::load(&output).unwrap();
    let reference = own_fk(bvh);
    let height = own_height(bvh);
    // nodes by name, in order (names repeat: End Sites of one parent)
    let mut used = vec![false; rig.nodes.len()];
    let nodes: Vec<usize> = bvh
        .joints
        .iter()
        .map(|j| {
            let k = (0..rig.nodes.len())
                .find(|&k| !used[k] && rig.nodes[k].name == j.name)
                .expect("a node per joint");
            used[k] = true;
            k
        })
        .collect();
    let (mut scratch, mut world) = (Vec::new(), Vec::new());
    let mut worst = 0.0f64;
    for (i, frame) in reference.iter().enumerate() {
        let t = (i as f64 * bvh.frame_time) as f32 as f64;
        rig.world_positions(t, &mut scratch, &mut world);
        for (j, want) in frame.iter().enumerate() {
            // output is in BVH units (scale 1, Y up)
            worst = worst.max((world[nodes[j]] - *want).length());
        }
    }
    Ok((report, 100.0 * worst / height))
}

fn exact_settings(keys: KeyMode) -> Settings {
    let mut s = Settings::default().with_keys(keys);
    s.positions = Positions::Replace;
    s.scale = ScaleSetting::Factor(1.0);
    s
}

#[test]
fn keys_all_plays_back_the_forward_kinematics_of_random_skeletons() {
    runner(16)
        .run(&skeletons(), |bvh| {
            prop_assume!(own_height(&bvh) > 1.0);
            let (report, err) = convert_and_remeasure(&bvh, &exact_settings(KeyMode::All))?;
            prop_assert!(err <= 1e-4, "max error {err} % of height");
            prop_assert!((report.error.sampler.max_pct - err).abs() <= 1e-6 + 1e-6 * err);
            Ok(())
        })
        .unwrap();
}

#[test]
fn lossy_modes_report_the_error_the_written_bytes_play_back() {
    runner(12)
        .run(&skeletons(), |bvh| {
            prop_assume!(own_height(&bvh) > 1.0);
            let mut bounded = exact_settings(KeyMode::Bounded);
            bounded.tolerance = "0.5%".parse().unwrap();
            for settings in [exact_settings(KeyMode::Features), bounded] {
                let (report, err) = convert_and_remeasure(&bvh, &settings)?;
                let said = report.error.sampler.max_pct;
                prop_assert!(
                    (said - err).abs() <= 1e-6 + 1e-6 * err,
                    "{:?}: reported {said} %, re-measured {err} %",
                    settings.keys
                );
                if settings.keys == KeyMode::Bounded {
                    prop_assert!(err <= 0.5, "bounded at 0.5 %: {err}");
                }
            }
            Ok(())
        })
        .unwrap();
}

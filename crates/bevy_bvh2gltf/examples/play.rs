//! Plays samples/walk.bvh with Bevy's AnimationPlayer on the skeleton it comes with, headless,
//! and prints where the head is (`cargo run --example play`). A game adds `Bvh2GltfPlugin`
//! beside `DefaultPlugins` instead, and keeps its clips in `assets/`.
use std::time::Duration;

use bevy::app::ScheduleRunnerPlugin;
use bevy::prelude::*;
use bevy_animation::graph::{AnimationGraph, AnimationGraphHandle};
use bevy_animation::{AnimationClip, AnimationPlayer, AnimationPlugin};
use bevy_asset::{AssetPlugin, AssetServer, Assets, Handle};
use bevy_bvh2gltf::{Bvh2GltfPlugin, BvhAnimation};

fn main() {
    App::new()
        .add_plugins((
            MinimalPlugins.set(ScheduleRunnerPlugin::run_loop(Duration::from_secs_f64(
                1.0 / 60.0,
            ))),
            AssetPlugin {
                file_path: "../../samples".into(), // a game's default is "assets"
                ..default()
            },
            TransformPlugin,
            AnimationPlugin,
            Bvh2GltfPlugin,
        ))
        .add_systems(Startup, load)
        .add_systems(Update, (spawn_when_loaded, print_head))
        .run();
}

/// The clip being played, and its skeleton once it is spawned.
#[derive(Resource)]
struct Walk {
    animation: Handle<BvhAnimation>,
    clip: Handle<AnimationClip>,
    spawned: bool,
}

fn load(mut commands: Commands, server: Res<AssetServer>) {
    commands.insert_resource(Walk {
        animation: server.load("walk.bvh"),
        clip: server.load("walk.bvh#Animation0"),
        spawned: false,
    });
}

fn spawn_when_loaded(
    mut commands: Commands,
    mut walk: ResMut<Walk>,
    animations: Res<Assets<BvhAnimation>>,
    mut graphs: ResMut<Assets<AnimationGraph>>,
) {
    let Some(animation) = animations.get(&walk.animation) else {
        return;
    };
    if walk.spawned {
        return;
    }
    walk.spawned = true;
    let (graph, node) = AnimationGraph::from_clip(walk.clip.clone());
    let mut player = AnimationPlayer::default();
    player.play(node).repeat();
    let graph = AnimationGraphHandle(graphs.add(graph));
    let root = commands.spawn((player, graph, Transform::default())).id();
    animation.spawn_skeleton(&mut commands, root);
}

fn print_head(
    joints: Query<(&Name, &GlobalTransform)>,
    time: Res<Time>,
    mut exit: MessageWriter<AppExit>,
) {
    for (name, at) in &joints {
        if name.as_str() == "Head" && time.elapsed().subsec_millis() < 17 {
            println!(
                "{:.1} s: head at {:.3}",
                time.elapsed_secs(),
                at.translation()
            );
        }
    }
    if time.elapsed_secs() > 3.0 {
        exit.write(AppExit::Success);
    }
}

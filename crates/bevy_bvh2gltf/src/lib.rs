//! Bevy plugin for motion-capture BVH files: `asset_server.load("walk.bvh#Animation0")` gives an
//! [`AnimationClip`] that Bevy's [`AnimationPlayer`](bevy_animation::AnimationPlayer) plays.
//!
//! - With Bevy's asset processor (`AssetPlugin { mode: AssetMode::Processed, .. }`), [`BvhProcessor`]
//!   turns every `.bvh` of `assets/` into the glTF that `bvh2gltf` writes (in
//!   `imported_assets/`), and [`ConvertedBvhLoader`] loads that at run time.
//! - Without it, [`BvhLoader`] converts the `.bvh` when it is loaded.
//!
//! Either way the settings are the asset's `.meta` file's [`BvhSettings`]: the keys of
//! pipeline.toml's `[convert]` table, each absent key at its built-in default. The clip is built
//! from the runtime's [`Rig`] (the glTF as `bvh2gltf-runtime` reads it), not with `bevy_gltf`, so
//! nothing of Bevy's render stack is compiled. The root asset, [`BvhAnimation`], holds the clip's
//! handle and the skeleton, which [`BvhAnimation::spawn_skeleton`] spawns for a player.

#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::path::Path;

use bevy_animation::animation_curves::{AnimatableCurve, AnimatableKeyframeCurve, AnimatedField};
use bevy_animation::gltf_curves::SteppedKeyframeCurve;
use bevy_animation::{animated_field, AnimatedBy, AnimationClip, AnimationTargetId};
use bevy_app::{App, Plugin};
use bevy_asset::io::{Reader, Writer};
use bevy_asset::processor::{Process, ProcessContext, ProcessError};
use bevy_asset::{Asset, AssetApp, AssetLoader, AsyncWriteExt, Handle, LoadContext};
use bevy_ecs::entity::Entity;
use bevy_ecs::hierarchy::ChildOf;
use bevy_ecs::name::Name;
use bevy_ecs::system::Commands;
use bevy_math::curve::{ConstantCurve, Interval};
use bevy_math::{Quat, Vec3};
use bevy_reflect::TypePath;
use bevy_transform::components::Transform;
use bvh2gltf_convert::settings::Compress;
use bvh2gltf_convert::{Settings, SettingsPatch};
use bvh2gltf_runtime::{Rig, Target};
use serde::{Deserialize, Serialize};

/// The label of the clip below a `.bvh` asset (`walk.bvh#Animation0`), as `bevy_gltf` names a
/// file's first animation.
pub const ANIMATION_LABEL: &str = "Animation0";

/// Registers the assets, the loaders and (with Bevy's asset processor) the `.bvh` processor.
#[derive(Clone, Copy, Debug, Default)]
pub struct Bvh2GltfPlugin;

impl Plugin for Bvh2GltfPlugin {
    fn build(&self, app: &mut App) {
        app.init_asset::<BvhAnimation>()
            .register_asset_loader(BvhLoader)
            .register_asset_loader(ConvertedBvhLoader)
            .register_asset_processor(BvhProcessor)
            .set_default_asset_processor::<BvhProcessor>("bvh");
    }
}

/// Per-asset settings (the `settings` of a `.bvh.meta` file): pipeline.toml's `[convert]` keys
/// and values (`{"keys": "bounded", "tolerance": "0.1%"}`); an absent key keeps its default.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BvhSettings {
    /// `[convert]` keys and their values, as in pipeline.toml.
    #[serde(default)]
    pub convert: BTreeMap<String, serde_json::Value>,
}

impl BvhSettings {
    /// The conversion settings these keys give on top of the built-in defaults; `compress` is
    /// refused (Bevy has no `EXT_meshopt_compression` decoder).
    pub fn settings(&self) -> Result<Settings, BvhError> {
        let mut patch = SettingsPatch::default();
        for (key, value) in &self.convert {
            patch
                .set_key(key, value.clone())
                .map_err(|e| BvhError::Settings {
                    key: key.clone(),
                    message: e.to_string(),
                })?;
        }
        let settings = Settings::default().patched(&patch);
        if settings.compress != Compress::None {
            return Err(BvhError::Compress);
        }
        Ok(settings)
    }
}

/// Everything that can fail when a `.bvh` asset is converted or loaded.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    /// The asset's bytes could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The asset.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A key of the `.meta` settings is unknown or has a bad value.
    #[error("settings `{key}`: {message}")]
    Settings {
        /// The key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// `compress` was asked for: Bevy cannot load `EXT_meshopt_compression`.
    #[error(
        "settings `compress`: Bevy cannot load EXT_meshopt_compression files; remove `compress`"
    )]
    Compress,
    /// The BVH does not convert (a parse error names the file, line and column).
    #[error(transparent)]
    Convert(#[from] bvh2gltf_convert::Error),
    /// The converted glTF cannot be read back.
    #[error(transparent)]
    Load(#[from] bvh2gltf_runtime::LoadError),
    /// The glTF's animation cannot be made into a Bevy clip.
    #[error("{path}: {message}")]
    Clip {
        /// The asset.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// One joint (glTF node) of a skeleton: its name, parent, rest pose and animation target.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// The node's name (the BVH joint's name).
    pub name: String,
    /// Index of the parent joint.
    pub parent: Option<usize>,
    /// Rest pose (local).
    pub transform: Transform,
    /// The target id the clip's curves use for this joint (the names from the root down).
    pub target: AnimationTargetId,
}

/// A converted `.bvh`: its clip (also the labeled asset [`ANIMATION_LABEL`]) and its skeleton.
#[derive(Asset, TypePath, Clone, Debug)]
pub struct BvhAnimation {
    /// The animation clip.
    pub clip: Handle<AnimationClip>,
    /// Every node of the converted file, parents before children.
    pub joints: Vec<Joint>,
    /// The clip's length in seconds.
    pub duration: f32,
    /// The converter's warnings (empty when it was converted by the asset processor).
    pub warnings: Vec<String>,
}

impl BvhAnimation {
    /// Spawns the skeleton's joints in their rest pose below `player` (the entity that gets the
    /// `AnimationPlayer`), each with its name, transform, animation target and `AnimatedBy`;
    /// returns the joint entities in the order of [`BvhAnimation::joints`].
    pub fn spawn_skeleton(&self, commands: &mut Commands, player: Entity) -> Vec<Entity> {
        let mut entities: Vec<Entity> = Vec::with_capacity(self.joints.len());
        for joint in &self.joints {
            let parent = joint
                .parent
                .and_then(|p| entities.get(p).copied())
                .unwrap_or(player);
            let e = commands
                .spawn((
                    Name::new(joint.name.clone()),
                    joint.transform,
                    joint.target,
                    AnimatedBy(player),
                    ChildOf(parent),
                ))
                .id();
            entities.push(e);
        }
        entities
    }
}

/// Reads the whole asset.
async fn read_all(reader: &mut dyn Reader, path: &str) -> Result<Vec<u8>, BvhError> {
    let mut bytes = Vec::new();
    reader
        .read_to_end(&mut bytes)
        .await
        .map_err(|source| BvhError::Io {
            path: path.to_string(),
            source,
        })?;
    Ok(bytes)
}

/// Converts BVH bytes as `bvh2gltf convert` does; returns the GLB bytes and the warnings.
fn convert(
    bytes: &[u8],
    path: &Path,
    settings: &BvhSettings,
) -> Result<(Vec<u8>, Vec<String>), BvhError> {
    let settings = settings.settings()?;
    let name = bvh2gltf_convert::convert::clip_name(path);
    let out = bvh2gltf_convert::convert::convert(bytes, &name, &settings).map_err(|e| match e {
        // the in-memory parse names the clip; name the asset's path instead
        bvh2gltf_convert::Error::Parse { source, .. } => bvh2gltf_convert::Error::Parse {
            path: path.to_path_buf(),
            source,
        },
        e => e,
    })?;
    Ok((out.glb, out.report.warnings))
}

/// Loads `.bvh` files, converting them at load time (the path without the asset processor).
#[derive(Clone, Copy, Debug, Default, TypePath)]
pub struct BvhLoader;

impl AssetLoader for BvhLoader {
    type Asset = BvhAnimation;
    type Settings = BvhSettings;
    type Error = BvhError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        settings: &BvhSettings,
        load_context: &mut LoadContext<'_>,
    ) -> Result<BvhAnimation, BvhError> {
        let path = load_context.path().path().to_path_buf();
        let bytes = read_all(reader, &path.display().to_string()).await?;
        let (glb, warnings) = convert(&bytes, &path, settings)?;
        let mut asset = load_glb(&glb, &path, load_context)?;
        asset.warnings = warnings;
        Ok(asset)
    }

    fn extensions(&self) -> &[&str] {
        &["bvh"]
    }
}

/// Loads what [`BvhProcessor`] wrote: the converter's GLB, kept under the `.bvh` name.
#[derive(Clone, Copy, Debug, Default, TypePath)]
pub struct ConvertedBvhLoader;

impl AssetLoader for ConvertedBvhLoader {
    type Asset = BvhAnimation;
    type Settings = ();
    type Error = BvhError;

    async fn load(
        &self,
        reader: &mut dyn Reader,
        _settings: &(),
        load_context: &mut LoadContext<'_>,
    ) -> Result<BvhAnimation, BvhError> {
        let path = load_context.path().path().to_path_buf();
        let bytes = read_all(reader, &path.display().to_string()).await?;
        load_glb(&bytes, &path, load_context)
    }
}

/// The asset processor's step for `.bvh`: converts with the `.meta` settings and writes the GLB.
#[derive(Clone, Copy, Debug, Default, TypePath)]
pub struct BvhProcessor;

impl Process for BvhProcessor {
    type Settings = BvhSettings;
    type OutputLoader = ConvertedBvhLoader;

    async fn process(
        &self,
        context: &mut ProcessContext<'_>,
        settings: &BvhSettings,
        writer: &mut Writer,
    ) -> Result<(), ProcessError> {
        let path = context.path().path().to_path_buf();
        let shown = path.display().to_string();
        let failed = |e: BvhError| ProcessError::AssetTransformError(Box::new(e));
        let bytes = read_all(context.asset_reader(), &shown)
            .await
            .map_err(failed)?;
        let (glb, _warnings) = convert(&bytes, &path, settings).map_err(failed)?;
        writer.write_all(&glb).await.map_err(|source| {
            failed(BvhError::Io {
                path: shown,
                source,
            })
        })?;
        Ok(())
    }
}

/// Reads GLB bytes with the runtime and adds the clip as the labeled asset [`ANIMATION_LABEL`].
fn load_glb(
    glb: &[u8],
    path: &Path,
    load_context: &mut LoadContext<'_>,
) -> Result<BvhAnimation, BvhError> {
    let rig = Rig::from_slice(glb, path)?;
    let (clip, joints) = clip_of(&rig, path)?;
    let duration = clip.duration();
    let clip = load_context.add_labeled_asset(ANIMATION_LABEL, clip);
    Ok(BvhAnimation {
        clip,
        joints,
        duration,
        warnings: Vec::new(),
    })
}

/// Adds one channel's keys to a clip: a constant for one key, else a LINEAR (or STEP) curve
/// (a macro: one body for the `Vec3` and `Quat` properties, whose reflection bounds a generic
/// function would have to spell out). Evaluates to `Result<(), String>`.
macro_rules! add_curve {
    ($clip:expr, $target:expr, $property:expr, $keys:expr, $step:expr) => {{
        let (clip, target, keys): (&mut AnimationClip, AnimationTargetId, Vec<_>) =
            ($clip, $target, $keys);
        match keys.as_slice() {
            [] => Err("no keys".to_string()),
            [(_, v)] => {
                let curve = ConstantCurve::new(Interval::EVERYWHERE, *v);
                clip.add_curve_to_target(target, AnimatableCurve::new($property, curve));
                Ok(())
            }
            _ if $step => SteppedKeyframeCurve::new(keys)
                .map(|curve| {
                    clip.add_curve_to_target(target, AnimatableCurve::new($property, curve))
                })
                .map_err(|e| e.to_string()),
            _ => AnimatableKeyframeCurve::new(keys)
                .map(|curve| {
                    clip.add_curve_to_target(target, AnimatableCurve::new($property, curve))
                })
                .map_err(|e| e.to_string()),
        }
    }};
}

/// The Bevy clip and skeleton of a loaded rig: a curve per channel, LINEAR (or STEP) as the file
/// says, targeting each node by the names from its root down.
pub fn clip_of(rig: &Rig, path: &Path) -> Result<(AnimationClip, Vec<Joint>), BvhError> {
    let bad = |message: String| BvhError::Clip {
        path: path.display().to_string(),
        message,
    };
    let mut targets: Vec<Option<(Vec<String>, AnimationTargetId)>> = vec![None; rig.nodes.len()];
    let mut joints = Vec::with_capacity(rig.nodes.len());
    let mut index = vec![usize::MAX; rig.nodes.len()];
    for &i in &rig.order {
        let node = rig
            .nodes
            .get(i)
            .ok_or_else(|| bad(format!("no node {i}")))?;
        let mut names = match node.parent.and_then(|p| targets.get(p).cloned().flatten()) {
            Some((names, _)) => names,
            None => Vec::new(),
        };
        names.push(node.name.clone());
        let target = AnimationTargetId::from_iter(names.iter());
        targets[i] = Some((names, target));
        let t = node.rest.translation;
        let r = node.rest.rotation;
        let s = node.scale;
        index[i] = joints.len();
        joints.push(Joint {
            name: node.name.clone(),
            parent: node.parent.and_then(|p| index.get(p).copied()),
            transform: Transform {
                translation: Vec3::new(t.x as f32, t.y as f32, t.z as f32),
                rotation: Quat::from_xyzw(r.x as f32, r.y as f32, r.z as f32, r.w as f32),
                scale: Vec3::new(s.x as f32, s.y as f32, s.z as f32),
            },
            target,
        });
    }
    let mut clip = AnimationClip::default();
    for c in &rig.channels {
        let Some((_, target)) = targets.get(c.node).cloned().flatten() else {
            return Err(bad(format!(
                "a channel targets node {}, which does not exist",
                c.node
            )));
        };
        match c.target {
            Target::Translation | Target::Scale => {
                let keys: Vec<(f32, Vec3)> = c
                    .times
                    .iter()
                    .zip(c.values.chunks_exact(3))
                    .map(|(&t, v)| (t, Vec3::new(v[0], v[1], v[2])))
                    .collect();
                if c.target == Target::Translation {
                    add_curve!(
                        &mut clip,
                        target,
                        animated_field!(Transform::translation),
                        keys,
                        c.step
                    )
                } else {
                    add_curve!(
                        &mut clip,
                        target,
                        animated_field!(Transform::scale),
                        keys,
                        c.step
                    )
                }
            }
            Target::Rotation => {
                let keys: Vec<(f32, Quat)> = c
                    .times
                    .iter()
                    .zip(c.values.chunks_exact(4))
                    // int16 keys (`keys = "bounded"`) are not unit length: glTF players
                    // normalize, and so does the runtime; Bevy's slerp expects unit inputs
                    .map(|(&t, v)| (t, Quat::from_xyzw(v[0], v[1], v[2], v[3]).normalize()))
                    .collect();
                add_curve!(
                    &mut clip,
                    target,
                    animated_field!(Transform::rotation),
                    keys,
                    c.step
                )
            }
        }
        .map_err(|e| bad(format!("channel on node {}: {e}", c.node)))?;
    }
    Ok((clip, joints))
}

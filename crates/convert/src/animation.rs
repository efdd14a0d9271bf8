//! BVH + unit conversion + kept frames -> a plain glTF-shaped scene model (nodes, skin, tracks).
//!
//! The model is what the writer serializes; it is also what tests and reports inspect. Rules:
//! - one node per joint, named as in the BVH; End Sites are child nodes named `<parent>_end`;
//! - rest pose = OFFSETs with no rotation (root: plus the axis change); inverse bind matrices are
//!   the inverses of the rest-pose world transforms, and the skin lists every joint (End Sites too);
//! - a joint's rotation (translation) gets a track only when its rotation (position) channels take
//!   more than one value over the kept frames; otherwise the constant value becomes the node's
//!   static transform;
//! - rotations are normalized and kept in one hemisphere from key to key (neighbour dot >= 0);
//! - optional IK target nodes (see [`build`]) carry the effectors' poses for a runtime IK pass.

use glam::{DMat4, DQuat, DVec3};

use crate::effectors::Effector;
use crate::units::Conversion;
use bvh2gltf_bvh::fk::{local_transform_at, local_translation_at, Transform};
use bvh2gltf_bvh::Bvh;
use bvh2gltf_core::tree;
use bvh2gltf_runtime::extras::{AnimationExtras, IkChainExtra};

/// Which node property a track animates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Property {
    /// `translation`, VEC3.
    Translation,
    /// `rotation`, VEC4 quaternion (x, y, z, w).
    Rotation,
}

impl Property {
    /// Number of components per key.
    pub fn width(self) -> usize {
        match self {
            Property::Translation => 3,
            Property::Rotation => 4,
        }
    }
}

/// One node of the output scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// Node name (the BVH joint name, or `<parent>_end` for an End Site).
    pub name: String,
    /// Parent node index.
    pub parent: Option<usize>,
    /// Static local translation.
    pub translation: [f32; 3],
    /// Static local rotation (x, y, z, w).
    pub rotation: [f32; 4],
}

/// One animation channel with its LINEAR sampler.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Target node index.
    pub node: usize,
    /// Target property.
    pub property: Property,
    /// Index into [`Clip::time_sets`] of this track's key times.
    pub times: usize,
    /// Key values, `property.width()` floats per key.
    pub values: Vec<f32>,
}

/// The animation: shared key-time sets and the tracks that use them.
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    /// Animation name (the input file's stem).
    pub name: String,
    /// Distinct sets of key times in seconds, each strictly increasing.
    pub time_sets: Vec<Vec<f32>>,
    /// Tracks in node order, rotation before translation.
    pub tracks: Vec<Track>,
    /// Optional `extras` JSON of the animation.
    pub extras: Option<serde_json::Value>,
    /// How rotation key values are stored.
    pub rotations: RotationEncoding,
}

/// Storage of rotation sampler outputs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RotationEncoding {
    /// float32 components.
    #[default]
    Float,
    /// Normalized int16 (componentType SHORT, `normalized: true`); track values must lie on the
    /// grid `c / 32767` (float32), as [`crate::playback::QKey::floats`] gives them.
    Int16,
}

/// The whole output scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// Nodes, parents before children.
    pub nodes: Vec<Node>,
    /// Nodes that are skin joints, in skin order.
    pub joints: Vec<usize>,
    /// Inverse bind matrix per skin joint, column-major.
    pub inverse_bind: Vec<[f32; 16]>,
    /// The animation, if there are frames.
    pub clip: Option<Clip>,
}

/// The glTF key time of BVH frame `frame`: `frame * frame_time` rounded to float32, as stored.
pub fn key_time(frame: usize, frame_time: f64) -> f32 {
    (frame as f64 * frame_time) as f32
}

pub use bvh2gltf_runtime::strictly_increasing;

fn quat32(q: DQuat) -> [f32; 4] {
    let q = q.normalize();
    [q.x as f32, q.y as f32, q.z as f32, q.w as f32]
}

fn vec32(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// A BVH-space local transform `t` of joint `j` in glTF space (a root's with the axis change).
pub fn to_gltf(bvh: &Bvh, conv: &Conversion, j: usize, t: &Transform) -> Transform {
    if bvh.joints[j].parent.is_none() {
        conv.root(t)
    } else {
        conv.child(t)
    }
}

/// Local transform of joint `j` at frame `i` in glTF space.
pub fn gltf_local(bvh: &Bvh, conv: &Conversion, j: usize, i: usize) -> Transform {
    to_gltf(bvh, conv, j, &local_transform_at(bvh, j, i))
}

/// The translation of [`gltf_local`] alone (no rotation computed).
fn gltf_local_translation(bvh: &Bvh, conv: &Conversion, j: usize, i: usize) -> DVec3 {
    let t = Transform {
        rotation: DQuat::IDENTITY,
        translation: local_translation_at(bvh, j, i),
    };
    to_gltf(bvh, conv, j, &t).translation
}

/// Rest-pose local transform of joint `j` in glTF space (OFFSET, no rotation).
pub fn gltf_rest(bvh: &Bvh, conv: &Conversion, j: usize) -> Transform {
    let t = Transform {
        rotation: DQuat::IDENTITY,
        translation: DVec3::from(bvh.joints[j].offset),
    };
    to_gltf(bvh, conv, j, &t)
}

/// World transforms (glTF space) of every joint at frame `i`.
pub fn world_at(bvh: &Bvh, conv: &Conversion, i: usize) -> Vec<Transform> {
    let mut out: Vec<Transform> = Vec::with_capacity(bvh.joints.len());
    for j in 0..bvh.joints.len() {
        let local = gltf_local(bvh, conv, j, i);
        let w = match bvh.joints[j].parent {
            Some(p) => out[p].compose(&local),
            None => local,
        };
        out.push(w);
    }
    out
}

/// A rotation track: normalized keys, each in the hemisphere of the one before.
fn rotation_track(node: usize, qs: impl Iterator<Item = DQuat>) -> Track {
    let mut values = Vec::new();
    let mut prev: Option<DQuat> = None;
    for q in qs {
        let mut q = q.normalize();
        if prev.is_some_and(|p| p.dot(q) < 0.0) {
            q = -q;
        }
        prev = Some(q);
        values.extend_from_slice(&quat32(q));
    }
    Track {
        node,
        property: Property::Rotation,
        times: 0,
        values,
    }
}

/// Every frame's local rotations of the joints with rotation channels that have a parent (their
/// glTF local rotations, [`gltf_local`]), kept from the forward-kinematics pass that also gives
/// the world positions (see [`LocalRotations::keep`]), so the model's tracks need no
/// trigonometry of their own.
#[derive(Clone, Debug, Default)]
pub struct LocalRotations {
    /// Per joint its column in a row (None for roots and joints without rotation channels).
    slot: Vec<Option<usize>>,
    /// `rows[frame][slot]`.
    rows: Vec<Vec<DQuat>>,
}

impl LocalRotations {
    /// The most joint-frames held (32 bytes each: 32 MiB), so that a long clip's peak memory
    /// does not grow by them.
    pub const MAX_HELD: usize = 1 << 20;

    /// What [`bvh2gltf_bvh::fk::Poses::with_locals`] keeps of a frame for these rotations.
    pub fn keep(bvh: &Bvh) -> impl Fn(usize, &[Transform]) -> Vec<DQuat> + Sync + '_ {
        move |_, locals| {
            bvh.joints
                .iter()
                .zip(locals)
                .filter(|(joint, _)| Self::held(joint))
                .map(|(_, l)| l.rotation)
                .collect()
        }
    }

    /// True for the joints whose rotations are held: rotation channels and a parent (a root's
    /// glTF rotation also holds the axis change).
    fn held(joint: &bvh2gltf_bvh::Joint) -> bool {
        joint.parent.is_some() && joint.has_rotation()
    }

    /// The rotations from the rows [`LocalRotations::keep`] made, frame by frame.
    pub fn new(bvh: &Bvh, rows: Vec<Vec<DQuat>>) -> LocalRotations {
        let mut next = 0;
        let slot = bvh
            .joints
            .iter()
            .map(|j| {
                Self::held(j).then(|| {
                    next += 1;
                    next - 1
                })
            })
            .collect();
        LocalRotations { slot, rows }
    }

    /// The local rotation of joint `j` at every frame of `kept`, if all are held.
    fn of(&self, j: usize, kept: &[usize]) -> Option<Vec<DQuat>> {
        let s = (*self.slot.get(j)?)?;
        kept.iter()
            .map(|&i| self.rows.get(i)?.get(s).copied())
            .collect()
    }
}

/// A translation track.
fn translation_track(node: usize, ts: impl Iterator<Item = DVec3>) -> Track {
    let values = ts.flat_map(vec32).collect();
    Track {
        node,
        property: Property::Translation,
        times: 0,
        values,
    }
}

/// True when the listed channel values of joint `j` differ between any two kept frames.
fn varies(bvh: &Bvh, j: usize, kept: &[usize], position: bool) -> bool {
    let joint = &bvh.joints[j];
    let Some(&first) = kept.first() else {
        return false;
    };
    let cols: Vec<usize> = joint
        .channels
        .iter()
        .enumerate()
        .filter(|(_, c)| c.is_position() == position)
        .map(|(k, _)| joint.first_channel + k)
        .collect();
    kept.iter().any(|&i| {
        cols.iter()
            .any(|&c| bvh.motion.value(i, c).to_bits() != bvh.motion.value(first, c).to_bits())
    })
}

/// The name of effector `e`'s IK target node (`<effector>_ik_target`, numbered when `nodes`
/// already has that name; joint names are the first nodes' names) and its chain's entry in the animation's extras, for a target node
/// appended after `nodes`.
pub fn ik_target_for(nodes: &[Node], e: &Effector) -> (String, IkChainExtra) {
    let name_of = |j: usize| nodes.get(j).map_or_else(String::new, |n| n.name.clone());
    let base = format!("{}_ik_target", name_of(e.joint));
    let mut target_name = base.clone();
    let mut k = 2;
    while nodes.iter().any(|n: &Node| n.name == target_name) {
        target_name = format!("{base}{k}");
        k += 1;
    }
    let extra = IkChainExtra::new(
        e.part.name(),
        &name_of(e.joint),
        e.joint,
        e.chain.iter().map(|&j| name_of(j)).collect(),
        e.chain.clone(),
        &target_name,
        nodes.len(),
        e.solver,
    );
    (target_name, extra)
}

/// Joint `j`'s node (static transform) and its rotation and translation tracks over `kept`, its
/// local rotations taken from `cached` when it holds them.
fn joint_tracks(
    bvh: &Bvh,
    conv: &Conversion,
    kept: &[usize],
    j: usize,
    cached: Option<&LocalRotations>,
) -> (Node, Vec<Track>) {
    let joint = &bvh.joints[j];
    let rest = gltf_rest(bvh, conv, j);
    let rot_animated = joint.has_rotation() && varies(bvh, j, kept, false);
    let pos_animated = joint.has_position() && varies(bvh, j, kept, true);
    let mut node = Node {
        name: joint.name.clone(),
        parent: joint.parent,
        translation: vec32(rest.translation),
        rotation: quat32(rest.rotation),
    };
    if let Some(f) = kept.first().map(|&i| gltf_local(bvh, conv, j, i)) {
        if joint.has_rotation() && !rot_animated {
            node.rotation = quat32(f.rotation);
        }
        if joint.has_position() && !pos_animated {
            node.translation = vec32(f.translation);
        }
    }
    let mut tracks = Vec::new();
    if rot_animated {
        tracks.push(match cached.and_then(|c| c.of(j, kept)) {
            Some(rotations) => rotation_track(j, rotations.into_iter()),
            None => rotation_track(
                j,
                kept.iter().map(|&i| gltf_local(bvh, conv, j, i).rotation),
            ),
        });
    }
    if pos_animated {
        tracks.push(translation_track(
            j,
            kept.iter()
                .map(|&i| gltf_local_translation(bvh, conv, j, i)),
        ));
    }
    (node, tracks)
}

/// Builds the output model for the given kept frames (sorted, unique, within range).
///
/// With effectors in `ik`, each gets an IK target node (a child of its skeleton's root, named
/// `<effector>_ik_target`) keyed at the same times with the effector's pose relative to the root,
/// and the animation's `extras.bvh2gltf.ik` lists effector, chain, target node and solver.
pub fn build(bvh: &Bvh, conv: &Conversion, kept: &[usize], name: &str, ik: &[Effector]) -> Model {
    build_with(bvh, conv, kept, name, ik, None)
}

/// Each joint's inverse bind matrix: the inverse of its rest-pose world transform.
fn inverse_binds(rest_world: &[Transform]) -> Vec<[f32; 16]> {
    rest_world
        .iter()
        .map(|w| {
            let inv = w.inverse();
            let m = DMat4::from_rotation_translation(inv.rotation.normalize(), inv.translation);
            m.to_cols_array().map(|x| x as f32)
        })
        .collect()
}

/// The inverse bind matrices of [`build`]'s model when each rest translation is written as
/// `round` makes it (the bounded keys' decimal step), so that they match the written rest pose.
pub fn inverse_bind_rounded(
    bvh: &Bvh,
    conv: &Conversion,
    round: impl Fn([f32; 3]) -> [f32; 3],
) -> Vec<[f32; 16]> {
    inverse_binds(&rest_worlds(bvh, conv, |t| {
        let r = round([t.x as f32, t.y as f32, t.z as f32]);
        DVec3::new(r[0] as f64, r[1] as f64, r[2] as f64)
    }))
}

/// Each joint's rest-pose world transform ([`gltf_rest`] down the tree), with each rest
/// translation as `translation` makes it.
fn rest_worlds(
    bvh: &Bvh,
    conv: &Conversion,
    translation: impl Fn(DVec3) -> DVec3,
) -> Vec<Transform> {
    let mut rest_world: Vec<Transform> = Vec::with_capacity(bvh.joints.len());
    for (j, joint) in bvh.joints.iter().enumerate() {
        let mut rest = gltf_rest(bvh, conv, j);
        rest.translation = translation(rest.translation);
        rest_world.push(match joint.parent {
            Some(p) => rest_world[p].compose(&rest),
            None => rest,
        });
    }
    rest_world
}

/// [`build`] with the local rotations already computed (see [`LocalRotations`]), when given.
pub fn build_with(
    bvh: &Bvh,
    conv: &Conversion,
    kept: &[usize],
    name: &str,
    ik: &[Effector],
    cached: Option<&LocalRotations>,
) -> Model {
    use rayon::prelude::*;
    let n = bvh.joints.len();
    let rest_world = rest_worlds(bvh, conv, |t| t);
    // Each joint's node and tracks on its own (joints on all cores, in joint order).
    let per_joint: Vec<(Node, Vec<Track>)> = (0..n)
        .into_par_iter()
        .map(|j| joint_tracks(bvh, conv, kept, j, cached))
        .collect();
    let mut nodes = Vec::with_capacity(n);
    let mut tracks = Vec::new();
    for (node, t) in per_joint {
        nodes.push(node);
        tracks.extend(t);
    }
    let mut ik_chains = Vec::new();
    if !ik.is_empty() && !kept.is_empty() {
        let worlds: Vec<Vec<Transform>> = kept.iter().map(|&i| world_at(bvh, conv, i)).collect();
        let parents = bvh.parents();
        for e in ik {
            let root = tree::root_of(&parents, e.joint);
            let rel: Vec<Transform> = worlds
                .iter()
                .map(|w| w[root].inverse().compose(&w[e.joint]))
                .collect();
            let node = nodes.len();
            let (target_name, extra) = ik_target_for(&nodes, e);
            nodes.push(Node {
                name: target_name,
                parent: Some(root),
                translation: vec32(rel[0].translation),
                rotation: quat32(rel[0].rotation),
            });
            tracks.push(rotation_track(node, rel.iter().map(|t| t.rotation)));
            tracks.push(translation_track(node, rel.iter().map(|t| t.translation)));
            ik_chains.push(extra);
        }
    }
    if tracks.is_empty() && !kept.is_empty() {
        // Nothing moves: still emit the animation, as a constant root rotation, so the clip exists.
        if let Some(root) = bvh.roots().next() {
            let q = nodes[root].rotation;
            let values = kept.iter().flat_map(|_| q).collect();
            tracks.push(Track {
                node: root,
                property: Property::Rotation,
                times: 0,
                values,
            });
        }
    }
    let joints: Vec<usize> = (0..n).collect();
    let inverse_bind = inverse_binds(&rest_world);
    let clip = (!kept.is_empty()).then(|| Clip {
        name: name.to_string(),
        time_sets: vec![kept.iter().map(|&i| key_time(i, bvh.frame_time)).collect()],
        tracks,
        extras: (!ik_chains.is_empty())
            .then(|| serde_json::to_value(AnimationExtras::new(ik_chains)))
            .and_then(Result::ok),
        rotations: RotationEncoding::Float,
    });
    Model {
        nodes,
        joints,
        inverse_bind,
        clip,
    }
}

//! Playback runtime: loads a glTF skeleton animation and samples it exactly as the glTF 2.0 spec
//! defines LINEAR interpolation (lerp for translations, shortest-path slerp for rotations).
//!
//! This is the library an engine embeds to restore dropped frames; the converter also uses it to
//! measure what a runtime will show. It reads files with the `gltf` crate, not with our writer's code.

use std::path::Path;

use glam::{DQuat, DVec3};

use crate::error::{Error, Result};
use crate::skeleton::Transform;

/// Which node property a channel drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// Node translation.
    Translation,
    /// Node rotation.
    Rotation,
    /// Node scale.
    Scale,
}

/// One animation channel, decoded to f32 keys.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    /// Target node index.
    pub node: usize,
    /// Target property.
    pub target: Target,
    /// Key times in seconds.
    pub times: Vec<f32>,
    /// Key values: 3 floats per key (translation, scale) or 4 (rotation x, y, z, w).
    pub values: Vec<f32>,
    /// True for STEP interpolation (LINEAR otherwise; CUBICSPLINE is rejected at load).
    pub step: bool,
}

/// A node of the loaded scene.
#[derive(Clone, Debug, PartialEq)]
pub struct RigNode {
    /// Node name ("" when absent).
    pub name: String,
    /// Parent node index.
    pub parent: Option<usize>,
    /// Static local transform (translation, rotation; scale kept separately).
    pub rest: Transform,
    /// Static local scale.
    pub scale: DVec3,
}

/// How an IK chain is solved at runtime.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IkSolver {
    /// Analytic two-bone IK (three joints).
    TwoBone,
    /// Cyclic coordinate descent (any length).
    Ccd,
}

/// One IK chain from the animation's `extras.bvh2gltf.ik`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IkChain {
    /// Node indices of the chain, from its root down to the effector.
    pub chain: Vec<usize>,
    /// Node index of the target the effector follows.
    pub target: usize,
    /// The solver.
    pub solver: IkSolver,
}

/// Reads the IK chains of `extras.bvh2gltf.ik`; entries that do not fit the node list are dropped.
fn ik_chains(extras: Option<&serde_json::Value>, nodes: usize) -> Vec<IkChain> {
    let Some(list) = extras
        .and_then(|e| e.get("bvh2gltf"))
        .and_then(|b| b.get("ik"))
        .and_then(|l| l.as_array())
    else {
        return Vec::new();
    };
    list.iter()
        .filter_map(|c| {
            let chain: Vec<usize> = c
                .get("chain_nodes")?
                .as_array()?
                .iter()
                .map(|v| v.as_u64().map(|x| x as usize))
                .collect::<Option<_>>()?;
            let target = c.get("target_node")?.as_u64()? as usize;
            let solver = match c.get("solver")?.as_str()? {
                "two_bone" if chain.len() == 3 => IkSolver::TwoBone,
                _ => IkSolver::Ccd,
            };
            let fits = !chain.is_empty() && chain.iter().chain([&target]).all(|&k| k < nodes);
            fits.then_some(IkChain {
                chain,
                target,
                solver,
            })
        })
        .collect()
}

/// A loaded skeleton with one animation, ready to sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// All nodes of the file.
    pub nodes: Vec<RigNode>,
    /// Node indices with every parent before its children.
    pub order: Vec<usize>,
    /// The channels of the chosen animation.
    pub channels: Vec<Channel>,
    /// Name of the chosen animation.
    pub animation: Option<String>,
    /// The animation's `extras` JSON, if any.
    pub extras: Option<serde_json::Value>,
    /// IK chains described in the extras (empty when the file has no IK targets).
    pub ik: Vec<IkChain>,
}

fn gltf_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Gltf {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl Rig {
    /// Loads a `.glb` or `.gltf` (external buffers are read relative to the file) and its first animation.
    pub fn load(path: &Path) -> Result<Rig> {
        let bytes = std::fs::read(path).map_err(|source| Error::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Rig::from_slice(&bytes, path)
    }

    /// Loads from bytes; `path` names the file in errors and anchors relative buffer URIs.
    ///
    /// Damaged files give an error, never a panic: the `gltf` crate's reader can panic on some
    /// invalid values its validation lets through, so that is caught and reported too.
    pub fn from_slice(bytes: &[u8], path: &Path) -> Result<Rig> {
        std::panic::catch_unwind(|| Rig::read(bytes, path)).unwrap_or_else(|_| {
            Err(gltf_err(
                path,
                "malformed glTF: the reader failed on invalid data",
            ))
        })
    }

    fn read(bytes: &[u8], path: &Path) -> Result<Rig> {
        let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| gltf_err(path, e.to_string()))?;
        let doc = &gltf.document;
        let buffers = load_buffers(&gltf, path).map_err(|m| gltf_err(path, m))?;
        let mut nodes: Vec<RigNode> = doc
            .nodes()
            .map(|n| {
                let (t, r, s) = n.transform().decomposed();
                RigNode {
                    name: n.name().unwrap_or("").to_string(),
                    parent: None,
                    rest: Transform {
                        rotation: DQuat::from_xyzw(
                            r[0] as f64,
                            r[1] as f64,
                            r[2] as f64,
                            r[3] as f64,
                        ),
                        translation: DVec3::new(t[0] as f64, t[1] as f64, t[2] as f64),
                    },
                    scale: DVec3::new(s[0] as f64, s[1] as f64, s[2] as f64),
                }
            })
            .collect();
        for n in doc.nodes() {
            for c in n.children() {
                if nodes[c.index()].parent.is_some() {
                    return Err(gltf_err(
                        path,
                        format!("node {} has two parents", c.index()),
                    ));
                }
                nodes[c.index()].parent = Some(n.index());
            }
        }
        let order = topological_order(&nodes)
            .ok_or_else(|| gltf_err(path, "the node hierarchy has a cycle"))?;
        let mut channels = Vec::new();
        let anim = doc.animations().next();
        if let Some(a) = &anim {
            for ch in a.channels() {
                // Read the enums from the JSON layer: the accessor methods panic on invalid values.
                use gltf::json::validation::Checked;
                let root = doc.as_json();
                let (a_json, c_json) = (&root.animations[a.index()], ch.index());
                let c_json = &a_json.channels[c_json];
                let s_json = &a_json.samplers[c_json.sampler.value()];
                let target = match c_json.target.path {
                    Checked::Valid(gltf::animation::Property::Translation) => Target::Translation,
                    Checked::Valid(gltf::animation::Property::Rotation) => Target::Rotation,
                    Checked::Valid(gltf::animation::Property::Scale) => Target::Scale,
                    Checked::Valid(gltf::animation::Property::MorphTargetWeights) => continue,
                    Checked::Invalid => {
                        return Err(gltf_err(
                            path,
                            "animation channel with an unknown target path",
                        ))
                    }
                };
                let step = match s_json.interpolation {
                    Checked::Valid(gltf::animation::Interpolation::Linear) => false,
                    Checked::Valid(gltf::animation::Interpolation::Step) => true,
                    Checked::Valid(gltf::animation::Interpolation::CubicSpline) => {
                        return Err(gltf_err(path, "CUBICSPLINE samplers are not supported"))
                    }
                    Checked::Invalid => {
                        return Err(gltf_err(
                            path,
                            "animation sampler with an unknown interpolation",
                        ))
                    }
                };
                // The accessor types the spec allows for this target (the reader assumes them).
                use gltf::json::accessor::{
                    ComponentType as C, GenericComponentType as G, Type as T,
                };
                let (want_type, float_only) = match target {
                    Target::Rotation => (T::Vec4, false),
                    Target::Translation | Target::Scale => (T::Vec3, true),
                };
                for (acc, want, float) in [
                    (s_json.input, T::Scalar, true),
                    (s_json.output, want_type, float_only),
                ] {
                    let j = &root.accessors[acc.value()];
                    let ok = match (&j.component_type, &j.type_) {
                        (Checked::Valid(G(c)), Checked::Valid(t)) => {
                            *t == want && (*c == C::F32 || (!float && *c != C::U32))
                        }
                        _ => false,
                    };
                    if !ok {
                        return Err(gltf_err(
                            path,
                            format!(
                                "accessor {} has the wrong type for an animation {}",
                                acc.value(),
                                if acc == s_json.input {
                                    "input"
                                } else {
                                    "output"
                                }
                            ),
                        ));
                    }
                }
                let reader = ch.reader(|b| buffers.get(b.index()).map(|v| v.as_slice()));
                let times: Vec<f32> = reader
                    .read_inputs()
                    .ok_or_else(|| gltf_err(path, "animation sampler input cannot be read"))?
                    .collect();
                let values: Vec<f32> = match reader
                    .read_outputs()
                    .ok_or_else(|| gltf_err(path, "animation sampler output cannot be read"))?
                {
                    gltf::animation::util::ReadOutputs::Translations(it) => it.flatten().collect(),
                    gltf::animation::util::ReadOutputs::Scales(it) => it.flatten().collect(),
                    gltf::animation::util::ReadOutputs::Rotations(r) => {
                        r.into_f32().flatten().collect()
                    }
                    gltf::animation::util::ReadOutputs::MorphTargetWeights(_) => continue,
                };
                let width = if target == Target::Rotation { 4 } else { 3 };
                if times.is_empty() || values.len() != times.len() * width {
                    return Err(gltf_err(
                        path,
                        format!(
                            "channel on node {} has {} key times but {} values",
                            ch.target().node().index(),
                            times.len(),
                            values.len() / width
                        ),
                    ));
                }
                if !crate::animation::strictly_increasing(&times) {
                    return Err(gltf_err(
                        path,
                        "animation key times are not strictly increasing",
                    ));
                }
                channels.push(Channel {
                    node: ch.target().node().index(),
                    target,
                    times,
                    values,
                    step,
                });
            }
        }
        let extras = anim.as_ref().and_then(|a| {
            a.extras()
                .as_ref()
                .and_then(|raw| serde_json::from_str(raw.get()).ok())
        });
        let ik = ik_chains(extras.as_ref(), nodes.len());
        Ok(Rig {
            nodes,
            order,
            channels,
            animation: anim.and_then(|a| a.name().map(str::to_string)),
            extras,
            ik,
        })
    }

    /// Index of the first node with this name.
    pub fn node_named(&self, name: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.name == name)
    }

    /// Time of the last key of any channel (0 without animation).
    pub fn duration(&self) -> f64 {
        self.channels
            .iter()
            .filter_map(|c| c.times.last())
            .fold(0.0f64, |a, &t| a.max(t as f64))
    }

    /// Local transforms (translation, rotation) and scales of every node at time `t`.
    pub fn local_pose(&self, t: f64, out: &mut Vec<(Transform, DVec3)>) {
        out.clear();
        out.extend(self.nodes.iter().map(|n| (n.rest, n.scale)));
        for c in &self.channels {
            let (k, u) = locate(&c.times, t, c.step);
            let slot = &mut out[c.node];
            match c.target {
                Target::Translation => slot.0.translation = lerp3(&c.values, k, u),
                Target::Scale => slot.1 = lerp3(&c.values, k, u),
                Target::Rotation => slot.0.rotation = slerp(&c.values, k, u),
            }
        }
    }

    /// Local pose at time `t` after the IK pass: every chain's effector is moved onto its
    /// interpolated target (position and orientation), head chain first, then the limbs.
    ///
    /// Between keys only: where the target's own track sits exactly on a key (or before the
    /// first / after the last), the sampled pose already is the key pose and is left as it is.
    /// The pass assumes unit node scales (what this converter writes).
    pub fn local_pose_ik(&self, t: f64, out: &mut Vec<(Transform, DVec3)>) {
        self.local_pose(t, out);
        let mut world = Vec::with_capacity(self.nodes.len());
        for c in &self.ik {
            let on_key = self
                .channels
                .iter()
                .find(|ch| ch.node == c.target && ch.target == Target::Translation)
                .is_none_or(|ch| locate(&ch.times, t, ch.step).1 == 0.0);
            if on_key {
                continue;
            }
            self.world_transforms(out, &mut world);
            let parent_world = self.nodes[c.chain[0]]
                .parent
                .map_or(Transform::IDENTITY, |p| world[p]);
            let target = match self.nodes[c.target].parent {
                Some(p) => world[p].compose(&out[c.target].0),
                None => out[c.target].0,
            };
            let locals: Vec<(DVec3, DQuat)> = c
                .chain
                .iter()
                .map(|&j| (out[j].0.translation, out[j].0.rotation))
                .collect();
            let parent = (parent_world.rotation, parent_world.translation);
            let solution = match (
                c.solver,
                <&[(DVec3, DQuat); 3]>::try_from(locals.as_slice()),
            ) {
                (IkSolver::TwoBone, Ok(three)) => {
                    crate::ik::two_bone(parent, three, target.translation, Some(target.rotation))
                }
                _ => {
                    let length: f64 = locals.iter().skip(1).map(|l| l.0.length()).sum();
                    crate::ik::ccd(
                        parent,
                        &locals,
                        target.translation,
                        Some(target.rotation),
                        1e-6 * length.max(f64::MIN_POSITIVE),
                        CCD_ITERATIONS,
                    )
                }
            };
            for (&j, q) in c.chain.iter().zip(solution.rotations) {
                out[j].0.rotation = q;
            }
        }
    }

    /// World transforms of every node for a local pose (scales ignored).
    pub fn world_transforms(&self, pose: &[(Transform, DVec3)], out: &mut Vec<Transform>) {
        out.clear();
        out.resize(self.nodes.len(), Transform::IDENTITY);
        for &i in &self.order {
            let local = pose[i].0;
            out[i] = match self.nodes[i].parent {
                Some(p) => out[p].compose(&local),
                None => local,
            };
        }
    }

    /// World positions at time `t` after the IK pass (see [`Rig::local_pose_ik`]).
    pub fn world_positions_ik(
        &self,
        t: f64,
        scratch: &mut Vec<(Transform, DVec3)>,
        out: &mut Vec<DVec3>,
    ) {
        self.local_pose_ik(t, scratch);
        self.positions_of(scratch, out);
    }

    /// World positions of every node at time `t` (LINEAR sampling, no IK).
    pub fn world_positions(
        &self,
        t: f64,
        scratch: &mut Vec<(Transform, DVec3)>,
        out: &mut Vec<DVec3>,
    ) {
        self.local_pose(t, scratch);
        self.positions_of(scratch, out);
    }

    /// World positions of every node for a local pose (node scales included).
    pub fn positions_of(&self, scratch: &[(Transform, DVec3)], out: &mut Vec<DVec3>) {
        out.clear();
        if scratch.iter().all(|(_, s)| *s == DVec3::ONE) {
            // No scale anywhere (what this converter writes): rigid transforms suffice.
            let mut world = Vec::with_capacity(self.nodes.len());
            self.world_transforms(scratch, &mut world);
            out.extend(world.iter().map(|w| w.translation));
            return;
        }
        let mut world = vec![glam::DMat4::IDENTITY; self.nodes.len()];
        for &i in &self.order {
            let (tr, s) = scratch[i];
            let local =
                glam::DMat4::from_scale_rotation_translation(s, tr.rotation, tr.translation);
            world[i] = match self.nodes[i].parent {
                Some(p) => world[p] * local,
                None => local,
            };
        }
        out.extend(world.iter().map(|m| m.w_axis.truncate()));
    }
}

/// CCD sweeps per chain and frame in the runtime IK pass.
const CCD_ITERATIONS: usize = 16;

/// Key index and interpolation factor for time `t` (clamped to the first/last key).
fn locate(times: &[f32], t: f64, step: bool) -> (usize, f64) {
    let n = times.len();
    if n == 1 || t <= times[0] as f64 {
        return (0, 0.0);
    }
    if t >= times[n - 1] as f64 {
        return (n - 1, 0.0);
    }
    // times[k] <= t < times[k + 1]
    let k = times.partition_point(|&x| (x as f64) <= t) - 1;
    if step {
        return (k, 0.0);
    }
    let (a, b) = (times[k] as f64, times[k + 1] as f64);
    (k, (t - a) / (b - a))
}

fn vec3_at(v: &[f32], k: usize) -> DVec3 {
    DVec3::new(v[3 * k] as f64, v[3 * k + 1] as f64, v[3 * k + 2] as f64)
}

fn quat_at(v: &[f32], k: usize) -> DQuat {
    DQuat::from_xyzw(
        v[4 * k] as f64,
        v[4 * k + 1] as f64,
        v[4 * k + 2] as f64,
        v[4 * k + 3] as f64,
    )
}

fn lerp3(v: &[f32], k: usize, u: f64) -> DVec3 {
    let a = vec3_at(v, k);
    if u == 0.0 {
        return a;
    }
    a + (vec3_at(v, k + 1) - a) * u
}

/// The glTF spec's slerp: shortest path, normalized result.
fn slerp(v: &[f32], k: usize, u: f64) -> DQuat {
    let a = quat_at(v, k);
    if u == 0.0 {
        return a.normalize();
    }
    slerp_quat(a, quat_at(v, k + 1), u)
}

/// Spherical linear interpolation from `a` to `b` along the shorter arc, as the glTF spec writes it.
pub fn slerp_quat(a: DQuat, b: DQuat, u: f64) -> DQuat {
    let d = a.dot(b);
    let (b, d) = if d < 0.0 { (-b, -d) } else { (b, d) };
    if d > 1.0 - 1e-12 {
        return (a + (b - a) * u).normalize();
    }
    let theta = d.min(1.0).acos();
    let s = theta.sin();
    let wa = ((1.0 - u) * theta).sin() / s;
    let wb = (u * theta).sin() / s;
    (a * wa + b * wb).normalize()
}

/// The bytes of every buffer of a loaded glTF: the GLB BIN chunk, or a file beside `path` named
/// by a plain relative URI (no `..`, no absolute path, no `data:`: a runtime must not read
/// arbitrary files because a downloaded asset names them).
pub fn load_buffers(gltf: &gltf::Gltf, path: &Path) -> Result<Vec<Vec<u8>>, String> {
    let mut out = Vec::new();
    for b in gltf.document.buffers() {
        let data = match b.source() {
            gltf::buffer::Source::Bin => gltf.blob.clone().ok_or_else(|| {
                format!("buffer {} uses a GLB BIN chunk that is missing", b.index())
            })?,
            gltf::buffer::Source::Uri(uri) => {
                let rel = percent_decode(uri)
                    .filter(|u| is_plain_relative(u))
                    .ok_or_else(|| {
                        format!(
                            "buffer {}: uri `{uri}` is not a file beside the glTF",
                            b.index()
                        )
                    })?;
                let file = path.parent().unwrap_or(Path::new(".")).join(rel);
                std::fs::read(&file).map_err(|e| {
                    format!("buffer {}: cannot read {}: {e}", b.index(), file.display())
                })?
            }
        };
        if data.len() < b.length() {
            return Err(format!(
                "buffer {} holds {} bytes, {} declared",
                b.index(),
                data.len(),
                b.length()
            ));
        }
        out.push(data);
    }
    Ok(out)
}

/// True for `a/b.bin`-style paths: every `/`-separated part a plain name (no `.`, `..`, root,
/// drive or backslash).
pub fn is_plain_relative(p: &str) -> bool {
    !p.is_empty()
        && p.split('/').all(|part| {
            let mut c = Path::new(part).components();
            matches!(
                (c.next(), c.next()),
                (Some(std::path::Component::Normal(_)), None)
            ) && !part.contains('\\')
        })
}

fn topological_order(nodes: &[RigNode]) -> Option<Vec<usize>> {
    let mut order = Vec::with_capacity(nodes.len());
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); nodes.len()];
    for (i, n) in nodes.iter().enumerate() {
        if let Some(p) = n.parent {
            children[p].push(i);
        }
    }
    let mut stack: Vec<usize> = (0..nodes.len())
        .rev()
        .filter(|&i| nodes[i].parent.is_none())
        .collect();
    while let Some(i) = stack.pop() {
        order.push(i);
        stack.extend(children[i].iter().rev());
    }
    (order.len() == nodes.len()).then_some(order)
}

/// Decodes the `%XX` escapes of a URI; None for a broken escape or bytes that are not UTF-8.
pub fn percent_decode(s: &str) -> Option<String> {
    let hex = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let h = b.get(i + 1).copied().and_then(hex)?;
            let l = b.get(i + 2).copied().and_then(hex)?;
            out.push(h * 16 + l);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_clamps_and_interpolates() {
        let t = [0.0f32, 1.0, 3.0];
        assert_eq!(locate(&t, -1.0, false), (0, 0.0));
        assert_eq!(locate(&t, 0.5, false), (0, 0.5));
        assert_eq!(locate(&t, 2.0, false), (1, 0.5));
        assert_eq!(locate(&t, 1.0, false), (1, 0.0));
        assert_eq!(locate(&t, 5.0, false), (2, 0.0));
        assert_eq!(locate(&t, 2.0, true), (1, 0.0));
    }

    #[test]
    fn slerp_takes_the_short_way_and_halves_the_angle() {
        let a = DQuat::IDENTITY;
        let b = -DQuat::from_rotation_y(1.0); // same rotation, other hemisphere
        let m = slerp_quat(a, b, 0.5);
        let want = DQuat::from_rotation_y(0.5);
        assert!(m.dot(want).abs() > 1.0 - 1e-12, "{m:?}");
    }

    #[test]
    fn percent_decoding_of_uris() {
        assert_eq!(percent_decode("a%20b.bin").as_deref(), Some("a b.bin"));
        assert_eq!(percent_decode("plain.bin").as_deref(), Some("plain.bin"));
        assert_eq!(percent_decode("bad%2"), None);
        assert_eq!(percent_decode("%é%zz"), None);
        assert_eq!(percent_decode("%C3%A9.bin").as_deref(), Some("é.bin"));
    }

    #[test]
    fn buffer_uris_must_stay_beside_the_file() {
        for ok in ["a.bin", "sub/a.bin", "a b.bin"] {
            assert!(is_plain_relative(ok), "{ok}");
        }
        for bad in [
            "",
            "/etc/passwd",
            "../a.bin",
            "sub/../../a.bin",
            "./a.bin",
            "a\\..\\b",
            "sub//a.bin",
        ] {
            assert!(!is_plain_relative(bad), "{bad}");
        }
    }
}

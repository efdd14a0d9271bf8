//! Loading: a `.glb` or `.gltf` with its buffers into a [`Rig`] (nodes, the first animation's
//! channels decoded to f32 keys, the IK chains of its extras).
//!
//! Reads files with the `gltf` crate, not with the converter's writer code. Damaged files give a
//! [`LoadError`], never a panic.

use std::path::Path;

use bvh2gltf_core::paths::is_plain_relative;
use bvh2gltf_core::{tree, Transform};
use glam::{DQuat, DVec3};

use crate::error::LoadError;
use crate::extras::IkChain;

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
    /// Key times in seconds (shared by the channels of one sampler input).
    pub times: std::sync::Arc<[f32]>,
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

fn gltf_err(path: &Path, message: impl Into<String>) -> LoadError {
    LoadError::Gltf {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl Rig {
    /// Loads a `.glb` or `.gltf` (external buffers are read relative to the file) and its first animation.
    pub fn load(path: &Path) -> Result<Rig, LoadError> {
        let bytes = std::fs::read(path).map_err(|source| LoadError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Rig::from_slice(&bytes, path)
    }

    /// Loads from bytes; `path` names the file in errors and anchors relative buffer URIs.
    ///
    /// Damaged files give an error, never a panic: the `gltf` crate's reader can panic on some
    /// invalid values its validation lets through, so that is caught and reported too.
    pub fn from_slice(bytes: &[u8], path: &Path) -> Result<Rig, LoadError> {
        Rig::from_slice_clip(bytes, path, 0)
    }

    /// Like [`Rig::from_slice`], with the file's animation number `clip` (from 0; a file with
    /// several clips holds one animation per clip). A file without animations loads its rest pose
    /// for clip 0; a `clip` past the last animation is an error.
    pub fn from_slice_clip(bytes: &[u8], path: &Path, clip: usize) -> Result<Rig, LoadError> {
        std::panic::catch_unwind(|| Rig::read(bytes, path, clip)).unwrap_or_else(|_| {
            Err(gltf_err(
                path,
                "malformed glTF: the reader failed on invalid data",
            ))
        })
    }

    /// [`Rig::from_slice`] without its panic guard: what the reader itself does with the bytes,
    /// so that tests can see (and count) its panics, which `from_slice` turns into errors.
    #[doc(hidden)]
    pub fn from_slice_unguarded(bytes: &[u8], path: &Path) -> Result<Rig, LoadError> {
        Rig::read(bytes, path, 0)
    }

    /// Reads animation `clip` of a file (see [`Rig::from_slice_clip`]).
    fn read(bytes: &[u8], path: &Path, clip: usize) -> Result<Rig, LoadError> {
        let plain = decompressed(bytes, path)?;
        let mut gltf = gltf::Gltf::from_slice(&plain).map_err(|e| gltf_err(path, e.to_string()))?;
        let mut blob = gltf.blob.take();
        let doc = &gltf.document;
        let buffers = buffers_of(doc, || blob.take(), path).map_err(|m| gltf_err(path, m))?;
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
        let parents: Vec<Option<usize>> = nodes.iter().map(|n| n.parent).collect();
        let order = tree::topological_order(&parents)
            .ok_or_else(|| gltf_err(path, "the node hierarchy has a cycle"))?;
        let mut channels = Vec::new();
        let anim = doc.animations().nth(clip);
        if anim.is_none() && clip > 0 {
            return Err(gltf_err(
                path,
                format!(
                    "the file has {} animation(s), no animation number {clip} (from 0)",
                    doc.animations().len()
                ),
            ));
        }
        if let Some(a) = &anim {
            let mut shared_times: std::collections::HashMap<usize, std::sync::Arc<[f32]>> =
                std::collections::HashMap::new();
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
                let node = c_json.target.node.value();
                if node >= root.nodes.len() {
                    return Err(gltf_err(
                        path,
                        format!("animation channel targets node {node}, which does not exist"),
                    ));
                }
                let reader = ch.reader(|b| buffers.get(b.index()).map(|v| v.as_slice()));
                let input = s_json.input.value();
                let times: std::sync::Arc<[f32]> = match shared_times.get(&input) {
                    Some(t) => std::sync::Arc::clone(t),
                    None => {
                        let t: std::sync::Arc<[f32]> = match plain_floats(root, input, &buffers, 1)
                        {
                            Some(t) => t.into(),
                            None => reader
                                .read_inputs()
                                .ok_or_else(|| {
                                    gltf_err(path, "animation sampler input cannot be read")
                                })?
                                .collect(),
                        };
                        shared_times.insert(input, std::sync::Arc::clone(&t));
                        t
                    }
                };
                let width = if target == Target::Rotation { 4 } else { 3 };
                let fast = plain_floats(root, s_json.output.value(), &buffers, width);
                let values: Vec<f32> = match fast {
                    Some(v) => v,
                    None => match reader
                        .read_outputs()
                        .ok_or_else(|| gltf_err(path, "animation sampler output cannot be read"))?
                    {
                        gltf::animation::util::ReadOutputs::Translations(it) => {
                            it.flatten().collect()
                        }
                        gltf::animation::util::ReadOutputs::Scales(it) => it.flatten().collect(),
                        gltf::animation::util::ReadOutputs::Rotations(r) => {
                            r.into_f32().flatten().collect()
                        }
                        gltf::animation::util::ReadOutputs::MorphTargetWeights(_) => continue,
                    },
                };
                if times.is_empty() || values.len() != times.len() * width {
                    return Err(gltf_err(
                        path,
                        format!(
                            "channel on node {node} has {} key times but {} values",
                            times.len(),
                            values.len() / width
                        ),
                    ));
                }
                if !strictly_increasing(&times) {
                    return Err(gltf_err(
                        path,
                        "animation key times are not strictly increasing",
                    ));
                }
                channels.push(Channel {
                    node,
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
        let ik = crate::extras::ik_chains(extras.as_ref(), nodes.len());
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
}

/// The values of a plain accessor (FLOAT, or SHORT decoded as normalized int16 the way the `gltf`
/// crate's rotation reader does; no sparse part; within its buffer view) as f32, `width` per
/// element; None for any other accessor, which the `gltf` crate's reader then reads. The same
/// values as that reader, read as slices rather than element by element.
fn plain_floats(
    root: &gltf::json::Root,
    accessor: usize,
    buffers: &[Vec<u8>],
    width: usize,
) -> Option<Vec<f32>> {
    use gltf::json::accessor::{ComponentType as C, GenericComponentType as G};
    use gltf::json::validation::Checked;
    let a = root.accessors.get(accessor)?;
    if a.sparse.is_some() {
        return None;
    }
    let comp = match a.component_type {
        Checked::Valid(G(C::F32)) => 4,
        Checked::Valid(G(C::I16)) if width == 4 => 2,
        _ => return None,
    };
    let view = root.buffer_views.get(a.buffer_view?.value())?;
    let buffer = buffers.get(view.buffer.value())?;
    let elem = comp * width;
    let stride = view.byte_stride.map_or(elem, |s| s.0);
    let count = usize::try_from(a.count.0).ok().filter(|&c| c > 0)?;
    let view_start = usize::try_from(view.byte_offset.map_or(0, |o| o.0)).ok()?;
    let view_len = usize::try_from(view.byte_length.0).ok()?;
    let bytes = buffer.get(view_start..view_start.checked_add(view_len)?)?;
    let start = usize::try_from(a.byte_offset.map_or(0, |o| o.0)).ok()?;
    let end = stride
        .checked_mul(count - 1)?
        .checked_add(elem)?
        .checked_add(start)?;
    if stride < elem || end > bytes.len() {
        return None;
    }
    let mut out = Vec::with_capacity(count * width);
    for k in 0..count {
        let e = &bytes[start + k * stride..start + k * stride + elem];
        if comp == 4 {
            out.extend(
                e.chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            );
        } else {
            out.extend(e.chunks_exact(2).map(|b| {
                (i16::from_le_bytes([b[0], b[1]]) as f32 * 32767.0_f32.recip()).max(-1.0)
            }));
        }
    }
    Some(out)
}

/// True when key times are finite and strictly increasing, as glTF requires of sampler inputs.
pub fn strictly_increasing(times: &[f32]) -> bool {
    times.iter().all(|t| t.is_finite()) && times.windows(2).all(|w| w[0] < w[1])
}

/// True when a glTF (GLB or JSON) names a meshopt compression extension.
fn names_meshopt(bytes: &[u8]) -> bool {
    let json = match bytes.get(..4) {
        Some(b"glTF") => {
            let len = bytes
                .get(12..16)
                .map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
            bytes.get(20..20usize.saturating_add(len)).unwrap_or(&[])
        }
        _ => bytes,
    };
    json.windows(20).any(|w| w == b"_meshopt_compression")
}

/// The file with its `EXT_meshopt_compression` buffer views decoded (the `gltf` crate refuses
/// unknown required extensions), or the bytes as they are when it uses none. A compressed
/// `.gltf` becomes one GLB: its buffer 0 is read from the file its URI names (beside `path`,
/// under the rule of [`load_buffers`]).
pub fn decompressed<'a>(
    bytes: &'a [u8],
    path: &Path,
) -> Result<std::borrow::Cow<'a, [u8]>, LoadError> {
    if !names_meshopt(bytes) {
        return Ok(std::borrow::Cow::Borrowed(bytes));
    }
    #[cfg(feature = "meshopt")]
    {
        let codec =
            |e: crate::meshopt::Error| gltf_err(path, format!("EXT_meshopt_compression: {e}"));
        let decoded = if bytes.starts_with(b"glTF") {
            crate::meshopt::decode(bytes)
                .and_then(|d| d.to_glb())
                .map_err(codec)?
        } else {
            let mut root = gltf::json::Root::from_slice(bytes)
                .map_err(|e| gltf_err(path, format!("invalid glTF JSON: {e}")))?;
            let bin = match root.buffers.first_mut().and_then(|b| b.uri.take()) {
                Some(uri) => Some(read_beside(&uri, 0, path).map_err(|m| gltf_err(path, m))?),
                None => None,
            };
            let bin = crate::meshopt::decode_root(&mut root, bin.as_deref()).map_err(codec)?;
            crate::meshopt::write_glb(&root, &bin).map_err(codec)?
        };
        Ok(std::borrow::Cow::Owned(decoded))
    }
    #[cfg(not(feature = "meshopt"))]
    Err(gltf_err(
        path,
        "the file uses EXT_meshopt_compression; build bvh2gltf-runtime with the `meshopt` feature to read it",
    ))
}

/// Reads the file a buffer URI names, beside `path`: only a plain relative name (no `..`, no
/// absolute path, no `data:`).
fn read_beside(uri: &str, buffer: usize, path: &Path) -> Result<Vec<u8>, String> {
    let rel = uri::percent_decode(uri)
        .filter(|u| is_plain_relative(u))
        .ok_or_else(|| format!("buffer {buffer}: uri `{uri}` is not a file beside the glTF"))?;
    let file = path.parent().unwrap_or(Path::new(".")).join(rel);
    std::fs::read(&file)
        .map_err(|e| format!("buffer {buffer}: cannot read {}: {e}", file.display()))
}

/// The bytes of every buffer of a loaded glTF: the GLB BIN chunk, or a file beside `path` named
/// by a plain relative URI (no `..`, no absolute path, no `data:`: a runtime must not read
/// arbitrary files because a downloaded asset names them).
pub fn load_buffers(gltf: &gltf::Gltf, path: &Path) -> Result<Vec<Vec<u8>>, String> {
    buffers_of(&gltf.document, || gltf.blob.clone(), path)
}

/// [`load_buffers`] of a document whose GLB BIN chunk `bin` gives (once per buffer that uses it).
fn buffers_of(
    doc: &gltf::Document,
    mut bin: impl FnMut() -> Option<Vec<u8>>,
    path: &Path,
) -> Result<Vec<Vec<u8>>, String> {
    let mut out: Vec<Vec<u8>> = Vec::new();
    let mut bin_at: Option<usize> = None; // the buffer that holds the BIN chunk
    for b in doc.buffers() {
        let data = match b.source() {
            gltf::buffer::Source::Bin if bin_at.is_some() => {
                bin_at.and_then(|k| out.get(k)).cloned().unwrap_or_default()
            }
            gltf::buffer::Source::Bin => bin().ok_or_else(|| {
                format!("buffer {} uses a GLB BIN chunk that is missing", b.index())
            })?,
            gltf::buffer::Source::Uri(uri) => read_beside(uri, b.index(), path)?,
        };
        if data.len() < b.length() {
            return Err(format!(
                "buffer {} holds {} bytes, {} declared",
                b.index(),
                data.len(),
                b.length()
            ));
        }
        if bin_at.is_none() && matches!(b.source(), gltf::buffer::Source::Bin) {
            bin_at = Some(out.len());
        }
        out.push(data);
    }
    Ok(out)
}

/// Decoding of buffer URIs.
mod uri {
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
        fn percent_decoding_of_uris() {
            assert_eq!(percent_decode("a%20b.bin").as_deref(), Some("a b.bin"));
            assert_eq!(percent_decode("plain.bin").as_deref(), Some("plain.bin"));
            assert_eq!(percent_decode("bad%2"), None);
            assert_eq!(percent_decode("%é%zz"), None);
            assert_eq!(percent_decode("%C3%A9.bin").as_deref(), Some("é.bin"));
        }
    }
}

//! Several clips of one skeleton in one file: one skin, one animation per clip.
//!
//! Each clip is converted on its own into a GLB (see [`crate::convert`]); this stage joins them.
//! The first clip's document is the base: its nodes, skin and inverse bind matrices are kept, and
//! every other clip's animation is appended with its key data. The documents must agree (same
//! nodes in the same hierarchy, same names, same skin joints); [`skeleton_difference`] compares
//! the BVH skeletons themselves (rest offsets), as [`crate::convert::convert_files`] does before
//! joining. The first difference is an error. Where a later clip stores a node's translation or rotation as a constant in the node
//! itself (a track that does not move, or a bounded fit's static value) and that constant differs
//! from the base's node, the clip gets a one-key track holding it, so every clip plays exactly as
//! in its own file. Compressed (`EXT_meshopt_compression`) documents are not joined as they are:
//! [`crate::convert::convert_files`] joins each clip's uncompressed fit and compresses the joined
//! file as a whole.

use gltf_json as json;
use json::validation::{Checked::Valid, USize64};

use crate::error::{Error, Result};
use crate::write::accessor;
use bvh2gltf_bvh::Bvh;

/// One converted clip: its name (for errors) and its GLB bytes.
pub struct Part<'a> {
    /// The clip's name (its input's file stem), named in errors.
    pub name: &'a str,
    /// The clip's own GLB (uncompressed).
    pub glb: &'a [u8],
}

fn bad(message: String) -> Error {
    Error::Usage(message)
}

fn read(part: &Part) -> Result<(json::Root, Vec<u8>)> {
    let glb = gltf::binary::Glb::from_slice(part.glb)
        .map_err(|e| Error::Encode(format!("re-reading clip `{}`: {e}", part.name)))?;
    let root = json::Root::from_slice(&glb.json)
        .map_err(|e| Error::Encode(format!("re-reading clip `{}`: {e}", part.name)))?;
    if root
        .extensions_used
        .iter()
        .any(|e| e == "EXT_meshopt_compression")
    {
        return Err(bad(format!(
            "clip `{}` is compressed: join the clips' uncompressed key data, then compress the joined file",
            part.name
        )));
    }
    let bin = glb.bin.map(|b| b.into_owned()).unwrap_or_default();
    Ok((root, bin))
}

/// The first way BVH skeleton `other` differs from `first`'s, if any: joint names, hierarchy,
/// End Sites and rest offsets (to 1e-6 of their length). The offset of a joint with position
/// channels in both is not compared: those channels place it (a capture's start, a standing
/// height), and each clip keys its own.
pub fn skeleton_difference(first: &Bvh, other: &Bvh) -> Option<String> {
    if first.joints.len() != other.joints.len() {
        return Some(format!(
            "it has {} joints and End Sites, the first clip {}",
            other.joints.len(),
            first.joints.len()
        ));
    }
    for (a, b) in first.joints.iter().zip(&other.joints) {
        if a.name != b.name || a.end_site != b.end_site {
            return Some(format!(
                "line {}: `{}` where the first clip has `{}`",
                b.line, b.name, a.name
            ));
        }
        if a.parent != b.parent {
            return Some(format!(
                "line {}: `{}` hangs from another parent than in the first clip",
                b.line, b.name
            ));
        }
        if a.has_position() && b.has_position() {
            continue;
        }
        let d = (0..3).fold(0.0f64, |m, k| m.max((a.offset[k] - b.offset[k]).abs()));
        let len = (0..3).fold(0.0f64, |m, k| m.max(a.offset[k].abs()));
        if d.is_nan() || d > 1e-6 * len.max(1e-9) {
            return Some(format!(
                "line {}: `{}` has OFFSET {:?}, in the first clip {:?}",
                b.line, b.name, b.offset, a.offset
            ));
        }
    }
    None
}

/// The first way `other`'s document differs from `base`'s in its nodes, if any.
fn document_difference(base: &json::Root, other: &json::Root) -> Option<String> {
    let name = |r: &json::Root, i: usize| r.nodes[i].name.clone().unwrap_or_default();
    if base.nodes.len() != other.nodes.len() {
        return Some(format!(
            "it has {} nodes, the first clip {}",
            other.nodes.len(),
            base.nodes.len()
        ));
    }
    for i in 0..base.nodes.len() {
        if name(base, i) != name(other, i) {
            return Some(format!(
                "node {i} is `{}`, in the first clip `{}`",
                name(other, i),
                name(base, i)
            ));
        }
        let kids = |r: &json::Root| -> Vec<usize> {
            r.nodes[i]
                .children
                .iter()
                .flatten()
                .map(|c| c.value())
                .collect()
        };
        if kids(base) != kids(other) {
            return Some(format!(
                "`{}` has other children than in the first clip",
                name(base, i)
            ));
        }
    }
    let joints = |r: &json::Root| -> Vec<usize> {
        r.skins
            .first()
            .map(|s| s.joints.iter().map(|j| j.value()).collect())
            .unwrap_or_default()
    };
    if joints(base) != joints(other) {
        return Some("its skin has other joints than the first clip's".to_string());
    }
    None
}

fn align4(bin: &mut Vec<u8>) {
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
}

/// Joins the clips into one GLB: the first clip's skeleton and skin, one animation per clip, in
/// order. Fails, naming the clip, when a skeleton differs from the first or a clip is compressed.
pub fn bundle(parts: &[Part]) -> Result<Vec<u8>> {
    let Some(first) = parts.first() else {
        return Err(bad("no clips to put in one file".to_string()));
    };
    let (mut root, mut bin) = read(first)?;
    let mut names = vec![first.name.to_string()];
    for part in &parts[1..] {
        if names.iter().any(|n| n == part.name) {
            return Err(bad(format!(
                "two clips are named `{}`: give the inputs different file names",
                part.name
            )));
        }
        names.push(part.name.to_string());
        let (other, other_bin) = read(part)?;
        if let Some(d) = document_difference(&root, &other) {
            return Err(bad(format!(
                "clip `{}` does not share the first clip's skeleton: {d}",
                part.name
            )));
        }
        for mut anim in other.animations.iter().cloned() {
            // the accessors this animation reads, with their views, copied over
            let mut acc_map: Vec<Option<usize>> = vec![None; other.accessors.len()];
            let mut view_map: Vec<Option<usize>> = vec![None; other.buffer_views.len()];
            for s in &mut anim.samplers {
                for acc in [&mut s.input, &mut s.output] {
                    let a = acc.value();
                    let new = match acc_map.get(a).copied().flatten() {
                        Some(n) => n,
                        None => {
                            let mut copy = other
                                .accessors
                                .get(a)
                                .cloned()
                                .ok_or_else(|| Error::Encode("accessor out of range".into()))?;
                            if let Some(v) = copy.buffer_view {
                                let vi = v.value();
                                let nv = match view_map.get(vi).copied().flatten() {
                                    Some(n) => n,
                                    None => {
                                        let mut view =
                                            other.buffer_views.get(vi).cloned().ok_or_else(
                                                || Error::Encode("buffer view out of range".into()),
                                            )?;
                                        let start = view.byte_offset.map_or(0, |o| o.0 as usize);
                                        let len = view.byte_length.0 as usize;
                                        let data =
                                            other_bin.get(start..start + len).ok_or_else(|| {
                                                Error::Encode("buffer view past the buffer".into())
                                            })?;
                                        align4(&mut bin);
                                        view.byte_offset = Some(USize64::from(bin.len()));
                                        view.buffer = json::Index::new(0);
                                        bin.extend_from_slice(data);
                                        root.buffer_views.push(view);
                                        let n = root.buffer_views.len() - 1;
                                        view_map[vi] = Some(n);
                                        n
                                    }
                                };
                                copy.buffer_view = Some(json::Index::new(nv as u32));
                            }
                            root.accessors.push(copy);
                            let n = root.accessors.len() - 1;
                            acc_map[a] = Some(n);
                            n
                        }
                    };
                    *acc = json::Index::new(new as u32);
                }
            }
            // constants the clip keeps in its nodes where they differ from the base's nodes
            let animated = |node: usize, path: json::animation::Property| {
                anim.channels
                    .iter()
                    .any(|c| c.target.node.value() == node && c.target.path == Valid(path))
            };
            let mut constants: Vec<(usize, json::animation::Property, Vec<f32>)> = Vec::new();
            for (i, (b, o)) in root.nodes.iter().zip(&other.nodes).enumerate() {
                use json::animation::Property as P;
                let (bt, ot) = (
                    b.translation.unwrap_or([0.0; 3]),
                    o.translation.unwrap_or([0.0; 3]),
                );
                if bt != ot && !animated(i, P::Translation) {
                    constants.push((i, P::Translation, ot.to_vec()));
                }
                let unit = [0.0, 0.0, 0.0, 1.0];
                let (br, or) = (
                    b.rotation.map_or(unit, |r| r.0),
                    o.rotation.map_or(unit, |r| r.0),
                );
                if br != or && !animated(i, P::Rotation) {
                    constants.push((i, P::Rotation, or.to_vec()));
                }
            }
            if !constants.is_empty() {
                align4(&mut bin);
                let view_start = bin.len();
                let t0 = 0.0f32;
                let time_at = bin.len() - view_start;
                bin.extend_from_slice(&t0.to_le_bytes());
                let mut value_at = Vec::new();
                for (_, _, v) in &constants {
                    value_at.push(bin.len() - view_start);
                    for x in v {
                        bin.extend_from_slice(&x.to_le_bytes());
                    }
                }
                root.buffer_views.push(json::buffer::View {
                    buffer: json::Index::new(0),
                    byte_length: USize64::from(bin.len() - view_start),
                    byte_offset: Some(USize64::from(view_start)),
                    byte_stride: None,
                    extensions: None,
                    extras: Default::default(),
                    name: None,
                    target: None,
                });
                let view = root.buffer_views.len() - 1;
                let view = json::Index::new(view as u32);
                root.accessors.push(accessor(
                    view,
                    time_at,
                    1,
                    json::accessor::Type::Scalar,
                    Some((serde_json::json!([t0]), serde_json::json!([t0]))),
                ));
                let time_acc = root.accessors.len() - 1;
                for ((node, path, v), at) in constants.iter().zip(value_at) {
                    let ty = if v.len() == 4 {
                        json::accessor::Type::Vec4
                    } else {
                        json::accessor::Type::Vec3
                    };
                    root.accessors.push(accessor(view, at, 1, ty, None));
                    let out = root.accessors.len() - 1;
                    anim.samplers.push(json::animation::Sampler {
                        extensions: None,
                        extras: Default::default(),
                        input: json::Index::new(time_acc as u32),
                        interpolation: Valid(json::animation::Interpolation::Linear),
                        output: json::Index::new(out as u32),
                    });
                    anim.channels.push(json::animation::Channel {
                        sampler: json::Index::new((anim.samplers.len() - 1) as u32),
                        target: json::animation::Target {
                            extensions: None,
                            extras: Default::default(),
                            node: json::Index::new(*node as u32),
                            path: Valid(*path),
                        },
                        extensions: None,
                        extras: Default::default(),
                    });
                }
            }
            root.animations.push(anim);
        }
    }
    align4(&mut bin);
    if let Some(b) = root.buffers.first_mut() {
        b.byte_length = USize64::from(bin.len());
    }
    let json = json::serialize::to_vec(&root)
        .map_err(|e| Error::Encode(format!("writing the joined document: {e}")))?;
    let json = crate::write::without_defaults(&json)?;
    crate::write::glb_bytes(&crate::write::Encoded { json, bin })
}

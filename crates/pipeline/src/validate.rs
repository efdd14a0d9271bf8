//! Structural checks of an output against its BVH, reading the file with the `gltf` crate: the
//! document validates, every buffer, view and accessor is in bounds, the animation's key times
//! are finite and strictly increasing with matching min/max, rotations are unit quaternions, and
//! there is a node for every BVH joint (and End Site) under the same parent, all in a skin.
//!
//! Bounds are checked before any accessor is read, so a damaged file gives problems, not a panic.

use std::collections::HashMap;
use std::path::Path;

use gltf::accessor::{DataType, Dimensions};
use gltf::animation::util::ReadOutputs;
use gltf::animation::{Interpolation, Property};

use bvh2gltf_bvh::Bvh;
use bvh2gltf_runtime::{decompressed, load_buffers};

/// How far a rotation's length may be from 1.
pub const UNIT_TOLERANCE: f32 = 1e-3;

/// What a structurally valid output holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Structure {
    /// Key times of the animation (the longest sampler input).
    pub keys: usize,
    /// Distinct key times over all samplers.
    pub distinct_times: usize,
    /// Keys stored over all channels (each channel's key count, summed).
    pub stored_keys: usize,
    /// Time of the last key, in seconds.
    pub duration: f64,
    /// Nodes in the file.
    pub nodes: usize,
    /// Animation channels.
    pub channels: usize,
    /// The same counts for each animation, in file order.
    pub clips: Vec<ClipStructure>,
}

/// What one animation of a valid output holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClipStructure {
    /// The animation's name.
    pub name: String,
    /// Distinct key times over its samplers.
    pub distinct_times: usize,
    /// Keys stored over its channels of more than one key.
    pub stored_keys: usize,
    /// Its channels of more than one key (a one-key channel holds a constant: a joined file
    /// keeps a clip's constants that way where the first clip's nodes hold others).
    pub channels: usize,
    /// Bytes of the key data its samplers read (each accessor once, as decoded).
    pub data_bytes: u64,
}

/// Checks what the `gltf` crate's validation leaves out and its API would panic on: animation
/// channel targets (node index, property).
fn channel_targets(doc: &gltf::Document, problems: &mut Vec<String>) {
    let root = doc.as_json();
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, ch) in anim.channels.iter().enumerate() {
            if ch.target.node.value() >= root.nodes.len() {
                problems.push(format!(
                    "animation {a} channel {c} targets node {}, the file has {} nodes",
                    ch.target.node.value(),
                    root.nodes.len()
                ));
            }
            if !matches!(ch.target.path, gltf::json::validation::Checked::Valid(_)) {
                problems.push(format!(
                    "animation {a} channel {c} targets an unknown property"
                ));
            }
        }
    }
}

/// Checks that every view lies in its buffer and every accessor in its view.
fn bounds(doc: &gltf::Document, problems: &mut Vec<String>) {
    for v in doc.views() {
        let end = v.offset().checked_add(v.length());
        if end.is_none_or(|e| e > v.buffer().length()) {
            problems.push(format!(
                "buffer view {} (offset {}, length {}) does not fit buffer {} ({} bytes)",
                v.index(),
                v.offset(),
                v.length(),
                v.buffer().index(),
                v.buffer().length()
            ));
        }
        if let Some(s) = v.stride() {
            if !(4..=252).contains(&s) || s % 4 != 0 {
                problems.push(format!("buffer view {} has stride {s}", v.index()));
            }
        }
    }
    for a in doc.accessors() {
        let Some(view) = a.view() else {
            problems.push(format!("accessor {} has no buffer view", a.index()));
            continue;
        };
        if a.count() == 0 {
            problems.push(format!("accessor {} is empty", a.index()));
            continue;
        }
        let elem = a.size();
        let stride = view.stride().unwrap_or(elem);
        let need = stride
            .checked_mul(a.count() - 1)
            .and_then(|x| x.checked_add(elem))
            .and_then(|x| x.checked_add(a.offset()));
        if need.is_none_or(|n| n > view.length()) || stride < elem {
            problems.push(format!(
                "accessor {} ({} elements of {elem} bytes at offset {}) does not fit buffer view {} ({} bytes)",
                a.index(),
                a.count(),
                a.offset(),
                view.index(),
                view.length()
            ));
        }
        if a.offset() % a.data_type().size() != 0 {
            problems.push(format!("accessor {} is misaligned", a.index()));
        }
    }
}

/// Reads a number out of an accessor's min or max (a one-element array).
fn bound_value(v: Option<gltf::json::Value>) -> Option<f32> {
    v?.as_array()?.first()?.as_f64().map(|x| x as f32)
}

/// What [`animation`] counts.
#[derive(Default)]
struct Counts {
    keys: usize,
    duration: f64,
    channels: usize,
    stored_keys: usize,
    times: std::collections::BTreeSet<u32>,
    clips: Vec<ClipStructure>,
}

/// Checks the animations' samplers.
fn animation(doc: &gltf::Document, data: &[Vec<u8>], problems: &mut Vec<String>) -> Counts {
    let mut n = Counts::default();
    if doc.animations().next().is_none() {
        problems.push("the file has no animation".into());
    }
    for anim in doc.animations() {
        let aname = anim.name().unwrap_or("").to_string();
        let mut clip = ClipStructure {
            name: aname.clone(),
            ..ClipStructure::default()
        };
        let mut clip_times = std::collections::BTreeSet::new();
        let mut read = std::collections::BTreeSet::new();
        for s in anim.samplers() {
            for a in [s.input(), s.output()] {
                if read.insert(a.index()) {
                    clip.data_bytes += (a.count() * a.size()) as u64;
                }
            }
        }
        for ch in anim.channels() {
            n.channels += 1;
            let node = ch.target().node();
            let what = format!(
                "animation `{aname}` channel {} ({:?} of node `{}`)",
                ch.index(),
                ch.target().property(),
                node.name().unwrap_or("")
            );
            let s = ch.sampler();
            let input = s.input();
            if input.data_type() != DataType::F32 || input.dimensions() != Dimensions::Scalar {
                problems.push(format!("{what}: key times are not float scalars"));
                continue;
            }
            let output = s.output();
            let fits = match ch.target().property() {
                Property::Translation | Property::Scale => {
                    output.data_type() == DataType::F32 && output.dimensions() == Dimensions::Vec3
                }
                Property::Rotation => {
                    output.dimensions() == Dimensions::Vec4 && output.data_type() != DataType::U32
                }
                Property::MorphTargetWeights => output.dimensions() == Dimensions::Scalar,
            };
            if !fits {
                problems.push(format!(
                    "{what}: values are {:?} {:?}, not what the property takes",
                    output.data_type(),
                    output.dimensions()
                ));
                continue;
            }
            let per_key = if s.interpolation() == Interpolation::CubicSpline {
                3
            } else {
                1
            };
            if s.output().count() != input.count() * per_key {
                problems.push(format!(
                    "{what}: {} key times but {} values",
                    input.count(),
                    s.output().count()
                ));
                continue;
            }
            let reader = ch.reader(|b| data.get(b.index()).map(Vec::as_slice));
            let Some(times) = reader.read_inputs().map(|t| t.collect::<Vec<f32>>()) else {
                problems.push(format!("{what}: key times cannot be read"));
                continue;
            };
            if times.iter().any(|t| !t.is_finite() || *t < 0.0) {
                problems.push(format!("{what}: a key time is negative or not finite"));
            } else if !times.windows(2).all(|w| w[0] < w[1]) {
                let k = times.windows(2).position(|w| w[0] >= w[1]).unwrap_or(0);
                problems.push(format!(
                    "{what}: key times are not strictly increasing (key {} at {} s, key {} at {} s)",
                    k,
                    times[k],
                    k + 1,
                    times[k + 1]
                ));
            }
            let (Some(&first), Some(&last)) = (times.first(), times.last()) else {
                problems.push(format!("{what}: no key times"));
                continue;
            };
            if bound_value(input.min()) != Some(first) || bound_value(input.max()) != Some(last) {
                problems.push(format!(
                    "{what}: key time min/max are missing or differ from the first and last key ({first}, {last})"
                ));
            }
            n.keys = n.keys.max(times.len());
            n.duration = n.duration.max(last as f64);
            n.stored_keys += times.len();
            n.times.extend(times.iter().map(|t| t.to_bits()));
            if times.len() > 1 {
                clip.channels += 1;
                clip.stored_keys += times.len();
                clip_times.extend(times.iter().map(|t| t.to_bits()));
            }
            match reader.read_outputs() {
                Some(ReadOutputs::Rotations(r)) => {
                    for (k, q) in r.into_f32().enumerate() {
                        let len = q.iter().map(|x| x * x).sum::<f32>().sqrt();
                        let unit = (len - 1.0).abs() < UNIT_TOLERANCE;
                        if !unit {
                            problems.push(format!(
                                "{what}: rotation {k} is not a unit quaternion (length {len})"
                            ));
                            break;
                        }
                    }
                }
                Some(ReadOutputs::Translations(t)) | Some(ReadOutputs::Scales(t)) => {
                    if t.flatten().any(|x| !x.is_finite()) {
                        problems.push(format!("{what}: a value is not finite"));
                    }
                }
                Some(ReadOutputs::MorphTargetWeights(_)) => {}
                None => problems.push(format!("{what}: values cannot be read")),
            }
        }
        clip.distinct_times = clip_times.len();
        n.clips.push(clip);
    }
    n
}

/// Checks that every BVH joint and End Site has a node of its name under the same parent, in a skin.
fn skeleton(doc: &gltf::Document, bvh: &Bvh, problems: &mut Vec<String>) {
    let mut parent: Vec<Option<usize>> = vec![None; doc.nodes().len()];
    for n in doc.nodes() {
        for c in n.children() {
            parent[c.index()] = Some(n.index());
        }
    }
    let names: Vec<&str> = doc.nodes().map(|n| n.name().unwrap_or("")).collect();
    let mut by_name: HashMap<&str, Vec<usize>> = HashMap::new();
    for (k, n) in names.iter().enumerate() {
        by_name.entry(n).or_default().push(k);
    }
    let mut node_of: Vec<Option<usize>> = Vec::with_capacity(bvh.joints.len());
    for j in &bvh.joints {
        let k = by_name
            .get_mut(j.name.as_str())
            .and_then(|ks| (!ks.is_empty()).then(|| ks.remove(0)));
        if k.is_none() {
            problems.push(format!("no node named `{}` (a joint of the BVH)", j.name));
        }
        node_of.push(k);
    }
    for (j, joint) in bvh.joints.iter().enumerate() {
        let Some(k) = node_of[j] else { continue };
        let want = joint.parent.and_then(|p| node_of[p]);
        let got = parent[k];
        if joint.parent.is_some() && want.is_some() && got != want {
            problems.push(format!(
                "node `{}` is under `{}`, the BVH has it under `{}`",
                joint.name,
                got.map_or("(no parent)", |g| names[g]),
                joint.parent.map_or("", |p| bvh.joints[p].name.as_str())
            ));
        }
    }
    let skinned = doc.skins().any(|s| {
        let joints: Vec<usize> = s.joints().map(|n| n.index()).collect();
        node_of.iter().flatten().all(|k| joints.contains(k))
    });
    if !skinned {
        problems.push("no skin lists every joint of the BVH".into());
    }
}

/// Checks an output's bytes (`path` anchors a `.gltf`'s buffer files) against its BVH.
///
/// A file with `EXT_meshopt_compression` is checked as it decodes.
pub fn validate(path: &Path, bytes: &[u8], bvh: &Bvh) -> Result<Structure, Vec<String>> {
    let bytes = decompressed(bytes, path).map_err(|e| vec![format!("not valid glTF: {e}")])?;
    let doc = gltf::Gltf::from_slice(&bytes).map_err(|e| vec![format!("not valid glTF: {e}")])?;
    let mut problems = Vec::new();
    // The runtime's loader: the same URI rule (plain relative names beside the file, strict
    // percent-decoding) and the same size check as what an engine will read.
    let data = load_buffers(&doc, path).unwrap_or_else(|m| {
        problems.push(m);
        Vec::new()
    });
    channel_targets(&doc.document, &mut problems);
    bounds(&doc.document, &mut problems);
    if !problems.is_empty() {
        return Err(problems);
    }
    let n = animation(&doc.document, &data, &mut problems);
    skeleton(&doc.document, bvh, &mut problems);
    if problems.is_empty() {
        Ok(Structure {
            keys: n.keys,
            distinct_times: n.times.len(),
            stored_keys: n.stored_keys,
            duration: n.duration,
            nodes: doc.document.nodes().len(),
            channels: n.channels,
            clips: n.clips,
        })
    } else {
        Err(problems)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvh2gltf_bvh::{parse, ParseOptions};
    use bvh2gltf_convert::convert::convert_bvh;
    use bvh2gltf_convert::Settings;

    const SMALL: &str = "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
        JOINT Spine\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 50 0\n}\n}\n}\n\
        MOTION\nFrames: 3\nFrame Time: 0.1\n0 90 0 0 0 0 0 0 0\n0 91 0 5 0 0 10 0 0\n0 92 0 10 0 0 20 0 0\n";

    fn glb(bvh: &Bvh) -> Vec<u8> {
        let c = convert_bvh(
            bvh,
            "small",
            &Settings::default().with_keys(bvh2gltf_convert::keys::KeyMode::All),
        )
        .unwrap();
        bvh2gltf_convert::write::glb_bytes(
            &bvh2gltf_convert::write::encode(&c.model, None).unwrap(),
        )
        .unwrap()
    }

    #[test]
    fn a_fresh_output_is_valid() {
        let bvh = parse(SMALL.as_bytes(), &ParseOptions::default()).unwrap();
        let s = validate(Path::new("x.glb"), &glb(&bvh), &bvh).unwrap();
        assert_eq!(s.keys, 3);
        assert!((s.duration - 0.2).abs() < 1e-6);
    }

    #[test]
    fn damage_is_found_without_panicking() {
        let bvh = parse(SMALL.as_bytes(), &ParseOptions::default()).unwrap();
        let good = glb(&bvh);
        // Truncations anywhere: errors, never a panic.
        for cut in [0, 12, 20, good.len() / 2, good.len() - 4] {
            assert!(
                validate(Path::new("x.glb"), &good[..cut], &bvh).is_err(),
                "cut {cut}"
            );
        }
        // Every number of the JSON chunk made huge, one at a time (counts, offsets, lengths,
        // indices): problems or a valid file, never a panic.
        let json_len = u32::from_le_bytes([good[12], good[13], good[14], good[15]]) as usize;
        let conv =
            bvh2gltf_convert::units::Conversion::new(0.01, bvh2gltf_convert::units::UpAxis::Y);
        let mut tried = 0;
        for i in 20..20 + json_len {
            if good[i].is_ascii_digit() && !good[i - 1].is_ascii_digit() {
                for digit in [b'0', b'1', b'9'] {
                    let mut bad = good.clone();
                    bad[i] = digit;
                    tried += 1;
                    if let Ok(s) = validate(Path::new("x.glb"), &bad, &bvh) {
                        // Still valid: then measuring it must work too.
                        let _ = bvh2gltf_convert::measure::measure_glb(
                            &bvh,
                            &bad,
                            &conv,
                            1.0,
                            Path::new("x.glb"),
                            &[],
                        );
                        assert!(s.keys > 0);
                    }
                }
            }
        }
        assert!(tried > 100, "{tried}");
        // A BVH with another joint name: the node is missing.
        let other = parse(
            SMALL.replace("Spine", "Chest").as_bytes(),
            &ParseOptions::default(),
        )
        .unwrap();
        let e = validate(Path::new("x.glb"), &good, &other).unwrap_err();
        assert!(
            e.iter().any(|p| p.contains("no node named `Chest`")),
            "{e:?}"
        );
    }
}

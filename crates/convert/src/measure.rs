//! Error of a played-back glTF against the original BVH forward kinematics, at every BVH frame.
//!
//! The reference is [`bvh2gltf_bvh::fk`] on the BVH channel values; the candidate is what a runtime
//! shows, sampled by [`bvh2gltf_runtime`] from the written file. glTF positions are mapped back into
//! BVH space through the known unit/axis conversion, so errors are in BVH units and in % of the
//! skeleton height (the largest extent of the rest pose, joints and End Sites).

use glam::DVec3;

use std::path::Path;

use crate::animation::key_time;
use crate::contacts::{contacts, Contact, SlideMeter};
use crate::error::{Error, Result};
use crate::units::Conversion;
use bvh2gltf_bvh::fk::{self as skeleton, Reference};
use bvh2gltf_bvh::Bvh;
use bvh2gltf_runtime::{Playhead, Rig};

/// Summary of position errors over all matched joints and frames.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ErrorStats {
    /// Mean error in % of skeleton height.
    pub mean_pct: f64,
    /// Maximum error in % of skeleton height.
    pub max_pct: f64,
    /// Mean error in centimetres of the output (after the unit scale; output units are metres).
    pub mean_cm: f64,
    /// Maximum error in centimetres of the output.
    pub max_cm: f64,
    /// Frame of the maximum error.
    pub max_frame: usize,
    /// Joint (or `<parent>_end`) of the maximum error.
    pub max_joint: String,
}

impl ErrorStats {
    /// The largest error in output units, given the skeleton height (BVH units) and the scale.
    pub fn max_units(&self, height: f64, scale: f64) -> f64 {
        self.max_pct / 100.0 * height * scale
    }
}

/// Accumulates per-point errors into [`ErrorStats`].
#[derive(Clone, Debug, Default)]
pub struct ErrorAccumulator {
    sum: f64,
    count: usize,
    max: f64,
    max_frame: usize,
    max_joint: usize,
}

impl ErrorAccumulator {
    /// Adds one point's error (BVH units) at a frame and joint.
    pub fn add(&mut self, err: f64, frame: usize, joint: usize) {
        // NaN must not hide: it becomes the maximum.
        let err = if err.is_nan() { f64::INFINITY } else { err };
        self.sum += err;
        self.count += 1;
        if err > self.max || self.count == 1 {
            self.max = err;
            self.max_frame = frame;
            self.max_joint = joint;
        }
    }

    /// The summary, given the skeleton height (BVH units), output scale and joint names.
    pub fn finish(&self, height: f64, scale: f64, names: &[String]) -> ErrorStats {
        let mean = if self.count > 0 {
            self.sum / self.count as f64
        } else {
            0.0
        };
        let pct = |x: f64| {
            if height > 0.0 {
                100.0 * x / height
            } else {
                0.0
            }
        };
        ErrorStats {
            mean_pct: pct(mean),
            max_pct: pct(self.max),
            mean_cm: mean * scale * 100.0,
            max_cm: self.max * scale * 100.0,
            max_frame: self.max_frame,
            max_joint: names.get(self.max_joint).cloned().unwrap_or_default(),
        }
    }
}

/// For each BVH joint, the glTF node of the same name (first unused one; names may repeat).
pub fn match_nodes(bvh: &Bvh, rig: &Rig) -> Vec<Option<usize>> {
    // Node indices by name, in order; each BVH joint takes the next unused one of its name.
    let mut by_name: std::collections::HashMap<&str, std::collections::VecDeque<usize>> =
        std::collections::HashMap::new();
    for (k, n) in rig.nodes.iter().enumerate() {
        by_name.entry(n.name.as_str()).or_default().push_back(k);
    }
    bvh.joints
        .iter()
        .map(|j| by_name.get_mut(j.name.as_str()).and_then(|q| q.pop_front()))
        .collect()
}

/// Error of `rig` sampled at every BVH frame time (as float32) against the BVH forward kinematics `reference`
/// (`reference[frame][joint]`, BVH units). Joints without a node of their name count as errors.
pub fn compare<'r>(
    bvh: &Bvh,
    reference: impl Into<Reference<'r>>,
    rig: &Rig,
    conv: &Conversion,
    height: f64,
) -> Result<ErrorStats, String> {
    compare_with(bvh, reference, rig, conv, height, false)
}

/// Like [`compare`], with the runtime IK pass applied after sampling when `ik` is true.
pub fn compare_with<'r>(
    bvh: &Bvh,
    reference: impl Into<Reference<'r>>,
    rig: &Rig,
    conv: &Conversion,
    height: f64,
    ik: bool,
) -> Result<ErrorStats, String> {
    compare_tracking(bvh, reference.into(), rig, conv, height, ik, &[], &[]).map(|(stats, _)| stats)
}

/// [`compare_with`], also measuring the largest slide (BVH units) of the `tracked` joints during
/// their `contacts` as played (see [`SlideMeter`]).
#[allow(clippy::too_many_arguments)]
fn compare_tracking(
    bvh: &Bvh,
    reference: Reference,
    rig: &Rig,
    conv: &Conversion,
    height: f64,
    ik: bool,
    tracked: &[usize],
    found: &[Contact],
) -> Result<(ErrorStats, f64), String> {
    let names: Vec<String> = bvh.joints.iter().map(|j| j.name.clone()).collect();
    let mut acc = ErrorAccumulator::default();
    // slot of each tracked joint (a joint may be tracked once)
    let mut slot = vec![None; bvh.joints.len()];
    for (k, &j) in tracked.iter().enumerate() {
        if let Some(s) = slot.get_mut(j) {
            if s.is_none() {
                *s = Some(k);
            }
        }
    }
    let mut slide = SlideMeter::new(found, tracked);
    for_each_point(bvh, reference, rig, conv, ik, |i, j, err, got| {
        acc.add(err, i, j);
        if let Some(k) = slot.get(j).copied().flatten() {
            slide.add(i, k, got);
        }
    })?;
    Ok((acc.finish(height, conv.scale, &names), slide.worst()))
}

/// Plays `rig` back at every BVH frame time (as float32; with the IK pass when `ik`) and calls
/// `f(frame, joint, error, played)` for every joint: the distance (BVH units) between the
/// played-back position `played` (mapped back into BVH space) and `reference[frame][joint]`.
/// [`compare_with`] sums these; the HTML report draws them. Joints without a node of their name
/// are an error.
pub fn for_each_point<'r>(
    bvh: &Bvh,
    reference: impl Into<Reference<'r>>,
    rig: &Rig,
    conv: &Conversion,
    ik: bool,
    mut f: impl FnMut(usize, usize, f64, DVec3) + Send,
) -> Result<(), String> {
    let reference = reference.into();
    // Played back on all cores in runs of frames, each point's distance with it; the points are
    // then handed to `f` in frame order on this thread while the next run is played.
    let nodes = node_of_each_joint(bvh, rig)?;
    let runs = runs_of_frames(reference.frames());
    let play = |run: &std::ops::Range<usize>, out: &mut Vec<(DVec3, f64)>| {
        play_run(bvh, reference, rig, conv, ik, &nodes, run.clone(), out)
    };
    let n = nodes.len();
    let mut hand = |run: &std::ops::Range<usize>, points: &[(DVec3, f64)]| {
        for (k, &(got, err)) in points.iter().enumerate() {
            f(run.start + k / n, k % n, err, got);
        }
    };
    let (mut now, mut next) = (Vec::new(), Vec::new());
    if let Some(first) = runs.first() {
        play(first, &mut now);
    }
    for (k, run) in runs.iter().enumerate() {
        rayon::join(
            || hand(run, &now),
            || {
                if let Some(after) = runs.get(k + 1) {
                    play(after, &mut next);
                }
            },
        );
        std::mem::swap(&mut now, &mut next);
    }
    Ok(())
}

/// The largest distance (BVH units; NaN counts as infinite) between `rig` played at every BVH
/// frame time and `reference`, as [`compare_with`] measures it without IK, or `None` as soon as
/// a run of frames holds one above `stop`: the early answer for a candidate over a bound.
pub fn max_error_unless_over<'r>(
    bvh: &Bvh,
    reference: impl Into<Reference<'r>>,
    rig: &Rig,
    conv: &Conversion,
    stop: f64,
) -> Result<Option<f64>, String> {
    let reference = reference.into();
    let nodes = node_of_each_joint(bvh, rig)?;
    let mut points = Vec::new();
    let mut max = 0.0f64;
    for run in runs_of_frames(reference.frames()) {
        play_run(bvh, reference, rig, conv, false, &nodes, run, &mut points);
        for &(_, err) in &points {
            max = max.max(if err.is_nan() { f64::INFINITY } else { err });
        }
        if max > stop {
            return Ok(None);
        }
    }
    Ok(Some(max))
}

/// Each point's largest distance (BVH units; NaN counts as infinite) over every BVH frame time
/// between `rig` played without IK and `reference`, in the order of the reference's points
/// (every BVH joint, End Sites included): which parts of a skeleton have room left under a bound.
pub fn max_error_per_point<'r>(
    bvh: &Bvh,
    reference: impl Into<Reference<'r>>,
    rig: &Rig,
    conv: &Conversion,
) -> Result<Vec<f64>, String> {
    let reference = reference.into();
    let nodes = node_of_each_joint(bvh, rig)?;
    let mut points = Vec::new();
    let mut max = vec![0.0f64; nodes.len()];
    for run in runs_of_frames(reference.frames()) {
        play_run(bvh, reference, rig, conv, false, &nodes, run, &mut points);
        for (k, &(_, err)) in points.iter().enumerate() {
            let m = &mut max[k % nodes.len()];
            *m = m.max(if err.is_nan() { f64::INFINITY } else { err });
        }
    }
    Ok(max)
}

/// The rig's node of each BVH joint ([`match_nodes`]); a joint without one is an error.
pub(crate) fn node_of_each_joint(bvh: &Bvh, rig: &Rig) -> Result<Vec<usize>, String> {
    let matched = match_nodes(bvh, rig);
    if let Some(j) = matched.iter().position(|m| m.is_none()) {
        return Err(format!(
            "the glTF has no node named '{}'",
            bvh.joints[j].name
        ));
    }
    Ok(matched.iter().map(|m| m.unwrap_or(0)).collect())
}

/// The runs of frames played at a time: [`PLAYED_PER_THREAD`] frames per thread.
fn runs_of_frames(frames: usize) -> Vec<std::ops::Range<usize>> {
    let block = PLAYED_PER_THREAD * rayon::current_num_threads().max(1);
    (0..frames)
        .step_by(block)
        .map(|s| s..(s + block).min(frames))
        .collect()
}

/// Frames each thread plays at a time in [`for_each_point`] (two runs are held, each point with
/// its distance: 32 bytes; as many frames as before the runs were played beside the hand-over)
/// and in [`max_error_unless_over`] (one run held).
const PLAYED_PER_THREAD: usize = 256;

/// The points of frames `run` as played (`out[(frame - run.start) * n + k]` for `nodes[k]`,
/// `n = nodes.len()`): each position mapped back into BVH space and its distance to the
/// reference.
#[allow(clippy::too_many_arguments)]
fn play_run(
    bvh: &Bvh,
    reference: Reference,
    rig: &Rig,
    conv: &Conversion,
    ik: bool,
    nodes: &[usize],
    run: std::ops::Range<usize>,
    out: &mut Vec<(DVec3, f64)>,
) {
    use rayon::prelude::*;
    let n = nodes.len();
    out.clear();
    out.resize(run.len() * n, (DVec3::ZERO, 0.0));
    if n == 0 {
        return;
    }
    let wanted = reference.block(run.clone());
    out.par_chunks_mut(n)
        .zip(wanted.par_iter())
        .zip(run.into_par_iter())
        .with_min_len(32)
        .for_each_init(
            // (a task's frames come in order: the playhead steps from key to key)
            || (Playhead::new(rig), Vec::new(), Vec::new()),
            |(head, scratch, world), ((points, want_row), i)| {
                // The frame's time on a float32 timeline (how key times are stored), so a
                // key meant for frame i is hit exactly rather than a few ulp beside it.
                let t = key_time(i, bvh.frame_time) as f64;
                if ik {
                    head.world_positions_ik(t, scratch, world);
                } else {
                    head.world_positions(t, scratch, world);
                }
                for ((point, &node), &want) in points.iter_mut().zip(nodes).zip(want_row) {
                    let got = conv.point_back(world[node]);
                    *point = (got, (got - want).length());
                }
            },
        );
}

/// How far effectors slide during their contacts: in the source and as played.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct Sliding {
    /// Contacts detected in the source (see [`crate::contacts`]).
    pub contacts: usize,
    /// Largest travel during a contact in the source, in centimetres of the output.
    pub source_cm: f64,
    /// The same, played by the LINEAR sampler.
    pub sampler_cm: f64,
    /// The same, after the IK pass (null without IK targets).
    pub ik_cm: Option<f64>,
}

/// Bytes of a written file by what they hold.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[non_exhaustive]
pub struct BytesByKind {
    /// The JSON chunk (scene, accessors, animation description).
    pub json: u64,
    /// Key times (sampler inputs).
    pub times: u64,
    /// Rotation key values.
    pub rotations: u64,
    /// Translation key values.
    pub translations: u64,
    /// Scale key values.
    pub scales: u64,
    /// Everything else: inverse bind matrices, padding, GLB headers.
    pub other: u64,
}

/// Splits a GLB file's bytes by kind. A compressed view (`EXT_meshopt_compression`) counts
/// its stored size; a plain view counts the bytes of the accessors in it.
pub fn bytes_by_kind(glb: &[u8]) -> crate::Result<BytesByKind> {
    let bad = |e: String| crate::Error::Encode(format!("re-reading our own glTF: {e}"));
    use gltf_json::validation::Checked;
    let file = gltf::binary::Glb::from_slice(glb).map_err(|e| bad(e.to_string()))?;
    let json = &file.json[..];
    let root = gltf_json::Root::from_slice(json).map_err(|e| bad(e.to_string()))?;
    // Accessor -> kind (1 times, 2 rotations, 3 translations, 4 scales).
    let mut kind = vec![0u8; root.accessors.len()];
    for anim in &root.animations {
        for ch in &anim.channels {
            let Some(s) = anim.samplers.get(ch.sampler.value()) else {
                continue;
            };
            if let Some(k) = kind.get_mut(s.input.value()) {
                *k = 1;
            }
            let out = match ch.target.path {
                Checked::Valid(gltf_json::animation::Property::Rotation) => 2,
                Checked::Valid(gltf_json::animation::Property::Translation) => 3,
                Checked::Valid(gltf_json::animation::Property::Scale) => 4,
                _ => 0,
            };
            if let Some(k) = kind.get_mut(s.output.value()) {
                *k = out;
            }
        }
    }
    let mut by = [0u64; 5];
    for (vi, view) in root.buffer_views.iter().enumerate() {
        let users: Vec<(usize, &gltf_json::Accessor)> = root
            .accessors
            .iter()
            .enumerate()
            .filter(|(_, a)| a.buffer_view.map(|v| v.value()) == Some(vi))
            .collect();
        let compressed = view
            .extensions
            .as_ref()
            .and_then(|e| e.others.get("EXT_meshopt_compression"))
            .and_then(|e| e.get("byteLength"))
            .and_then(|b| b.as_u64());
        match compressed {
            Some(stored) => {
                let k = users.first().map_or(0, |(i, _)| kind[*i]);
                by[k as usize] += stored;
            }
            None => {
                for (i, a) in users {
                    let comp = match a.component_type {
                        Checked::Valid(c) => c.0.size(),
                        _ => 0,
                    };
                    let width = match a.type_ {
                        Checked::Valid(t) => t.multiplicity(),
                        _ => 0,
                    };
                    by[kind[i] as usize] += (a.count.0 as usize * comp * width) as u64;
                }
            }
        }
    }
    let json_bytes = json.len() as u64;
    let total = glb.len() as u64;
    let [_, times, rotations, translations, scales] = by;
    Ok(BytesByKind {
        json: json_bytes,
        times,
        rotations,
        translations,
        scales,
        other: total.saturating_sub(json_bytes + times + rotations + translations + scales),
    })
}

/// Restoration error figures of a conversion report.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct ErrorReport {
    /// Error of the runtime's LINEAR sampler alone, against the BVH forward kinematics.
    pub sampler: ErrorStats,
    /// Error after the IK pass (null when the file has no IK targets).
    pub ik: Option<ErrorStats>,
    /// Sliding of the given effectors during their contacts (null when none were given).
    pub sliding: Option<Sliding>,
}

/// Measures encoded GLB bytes against the BVH forward kinematics: the sampler alone, and with the
/// IK pass when the file has IK chains; with `effectors`, also their sliding during contacts.
pub fn measure_glb(
    bvh: &Bvh,
    glb: &[u8],
    conv: &Conversion,
    height: f64,
    path: &Path,
    effectors: &[usize],
) -> Result<ErrorReport> {
    measure_glb_clip(bvh, glb, 0, conv, height, path, effectors)
}

/// [`measure_glb`] for the file's animation number `clip` (a file with several clips).
pub fn measure_glb_clip(
    bvh: &Bvh,
    glb: &[u8],
    clip: usize,
    conv: &Conversion,
    height: f64,
    path: &Path,
    effectors: &[usize],
) -> Result<ErrorReport> {
    if !skeleton::Poses::fit(bvh) {
        let reference = Reference::Computed(bvh);
        return measure_glb_against(bvh, reference, glb, clip, conv, height, path, effectors);
    }
    let reference = skeleton::world_positions(bvh);
    measure_glb_against(bvh, &reference, glb, clip, conv, height, path, effectors)
}

/// [`measure_glb_clip`] against given reference positions (`reference[frame][joint]`, the BVH
/// forward kinematics of `bvh`, when already computed).
#[allow(clippy::too_many_arguments)]
pub fn measure_glb_against<'r>(
    bvh: &Bvh,
    reference: impl Into<Reference<'r>>,
    glb: &[u8],
    clip: usize,
    conv: &Conversion,
    height: f64,
    path: &Path,
    effectors: &[usize],
) -> Result<ErrorReport> {
    let reference = reference.into();
    let rig = Rig::from_slice_clip(glb, path, clip)?;
    let err = |message| Error::Gltf {
        path: path.to_path_buf(),
        message,
    };
    // the effectors' source paths give their contacts and the source's own sliding, and are
    // let go before the file is played (a long clip does not hold them beside the playback)
    let (found, source_slide) = {
        let tracks = reference.tracks(effectors);
        let found = if effectors.is_empty() {
            Vec::new()
        } else {
            contacts(&tracks, effectors, conv, height, bvh.frame_time)
        };
        let mut source = SlideMeter::new(&found, effectors);
        for i in 0..reference.frames() {
            for (k, track) in tracks.iter().enumerate() {
                source.add(i, k, track[i]);
            }
        }
        (found, source.worst())
    };
    let (sampler, played_slide) =
        compare_tracking(bvh, reference, &rig, conv, height, false, effectors, &found)
            .map_err(err)?;
    let (ik, ik_slide) = if rig.ik.is_empty() {
        (None, None)
    } else {
        let (s, p) = compare_tracking(bvh, reference, &rig, conv, height, true, effectors, &found)
            .map_err(err)?;
        (Some(s), Some(p))
    };
    let sliding = (!effectors.is_empty()).then(|| {
        let cm = |d: f64| d * conv.scale * 100.0;
        Sliding {
            contacts: found.len(),
            source_cm: cm(source_slide),
            sampler_cm: cm(played_slide),
            ik_cm: ik_slide.map(cm),
        }
    });
    Ok(ErrorReport {
        sampler,
        ik,
        sliding,
    })
}

//! `--compress meshopt`: bounded keys written with `EXT_meshopt_compression` (the layout of
//! `gltfpack -cc`), with the world-position bound checked on the *decoded* file.
//!
//! The tolerance `T` is split in two: a share `s` goes to the key fit ([`bounded::build`] with
//! tolerance `s * T`), the rest to the lossy meshopt filters (QUATERNION for rotations,
//! EXPONENTIAL for translations and, optionally, key times). Besides the per-track key fits, a
//! fit that keeps every frame on every animated track ([`Search::dense_shares`]) is tried: one
//! shared time set and regular steps, which the filters' delta coding packs best on short or
//! noisy clips. The other fits store their key times on a power-of-two grid
//! ([`bounded::Options::time_grid`], each key up to half a frame after its frame, which the fits
//! play as such), so the EXPONENTIAL filter stores every time exactly as a small integer.
//! Each of those fits is tried twice ([`Search::compressed_sharing`]): with its tracks' key-time
//! sets merged where core glTF's key costs make one accessor fewer pay, and where a compressed
//! file's do (a key costs there about a third of its core bytes, so more merges pay).
//! For each share and sharing the filter settings
//! are searched coordinate by coordinate (rotation bits; then fewer rotation bits for joints that
//! reach less far, [`meshopt::Options::rotation_falloff`]; vector bits and exponent mode; time
//! bits; repeated while something improves): a parent's rotation
//! error moves everything below it, a finger's moves only the finger, so bits spent evenly on
//! both are wasted on the finger. The best file's rotation outputs (of the fits sharing key
//! times at core glTF's key costs) then get fewer bits still, output by output, where the points
//! below their joints have room under the bound ([`meshopt::Options::rotation_accessor_bits`]);
//! so do those of the best file sharing them at a compressed file's costs, when it is within 3 %
//! of the smallest, and the smaller result wins. A candidate is accepted only when the file
//! *as decoded* (by the runtime's meshopt decoder, then [`Rig`]) plays within `T * (1 - guard)`
//! under both runtime models of [`crate::playback`]: the spec sampler (what
//! [`measure_glb`](crate::measure::measure_glb) measures) and three.js (raw slerp, non-unit
//! quaternions used as they are). The smallest accepted file over all shares wins; the winner is
//! measured once more with [`measure_glb`](crate::measure::measure_glb) itself, and nothing over
//! `T` is ever returned.
//!
//! Everything is deterministic: the same input and settings give the same bytes.

use std::ops::RangeInclusive;
use std::path::Path;

use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_bvh::Bvh;
use bvh2gltf_runtime::load::Target;
use bvh2gltf_runtime::meshopt::{self, ExpMode};
use bvh2gltf_runtime::Rig;
use glam::{DMat3, DQuat, DVec3};
use gltf_json as json;
use rayon::prelude::*;

use crate::animation::key_time;
use crate::bounded;
use crate::error::{Error, Result};
use crate::measure;
use crate::playback::{matrix_raw, slerp_raw};
use crate::units::Conversion;
use crate::write;

/// What [`meshopt_within`] tries.
#[derive(Clone, Debug, PartialEq)]
pub struct Search {
    /// Shares of the tolerance given to the key fit (the rest is left to the filters); each is
    /// tried and the smallest file wins.
    pub shares: Vec<f64>,
    /// Shares tried with every frame kept on every animated track (one shared time set: what
    /// the filters' delta coding packs best on short or noisy clips).
    pub dense_shares: Vec<f64>,
    /// QUATERNION filter bits per component tried for rotations (within 4..=16).
    pub rotation_bits: RangeInclusive<u8>,
    /// EXPONENTIAL mantissa bits tried for translations (lossless storage is always a candidate).
    pub vector_bits: Vec<u8>,
    /// Exponent sharing modes tried for translations.
    pub vector_modes: Vec<ExpMode>,
    /// EXPONENTIAL mantissa bits tried for key times (lossless storage is always a candidate).
    pub time_bits: Vec<u8>,
    /// Falloffs tried for rotations ([`meshopt::Options::rotation_falloff`]; empty: the same
    /// bits for every joint).
    pub falloffs: Vec<u8>,
    /// After the search, lower the bits of single rotation outputs wherever the points they
    /// move still have room under the bound.
    pub refine_rotations: bool,
    /// How the key fits search for keys ([`bounded::Options::key_search`]).
    pub key_search: bounded::KeySearch,
    /// Whether the key fits store their times on a power-of-two grid
    /// ([`bounded::Options::time_grid`]), which the exponential filter stores exactly in few bits
    /// (all but the fits keeping every frame, [`Search::dense_shares`]).
    pub time_grid: bool,
    /// Whether each sparse fit is also tried with its key times shared as a compressed file
    /// prices a key ([`bounded::Options::compressed_sharing`]), the smaller compressed file kept.
    pub compressed_sharing: bool,
    /// Share of the tolerance kept free for other decoders (three.js's WebAssembly decoder may
    /// differ from ours by one int16 step): a candidate must measure at most `T * (1 - guard)`.
    pub guard: f64,
}

impl Default for Search {
    fn default() -> Search {
        Search {
            shares: vec![0.9, 0.75, 0.6],
            dense_shares: vec![0.5],
            rotation_bits: 6..=16,
            vector_bits: vec![8, 10, 12, 14, 16, 18, 20],
            vector_modes: vec![
                ExpMode::SharedVector,
                ExpMode::SharedComponent,
                ExpMode::Separate,
            ],
            time_bits: vec![12, 14, 16, 18, 20],
            falloffs: vec![0, 1, 2, 3],
            refine_rotations: true,
            key_search: bounded::KeySearch::Wide,
            time_grid: true,
            compressed_sharing: true,
            guard: 0.02,
        }
    }
}

/// The settings [`meshopt_within`] chose.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// Share of the tolerance given to the key fit.
    pub share: f64,
    /// True when the fit kept every frame on every animated track.
    pub dense: bool,
    /// Meshopt encoder settings.
    pub options: meshopt::Options,
    /// True when the fit's key times were shared as a compressed file prices a key
    /// ([`Search::compressed_sharing`]), false when as core glTF does.
    pub compressed_sharing: bool,
}

impl std::fmt::Display for Choice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let bits = |b: Option<u8>| b.map_or("lossless".to_string(), |b| format!("{b} bits"));
        let mode = match self.options.vector_mode {
            ExpMode::Separate => "separate",
            ExpMode::SharedVector => "shared-vector",
            ExpMode::SharedComponent => "shared-component",
        };
        write!(
            f,
            "share {}{}{}, rotations {}{}{}, translations {} ({mode}), times {}",
            self.share,
            if self.dense { " (every frame)" } else { "" },
            if self.compressed_sharing {
                " (key times shared at compressed costs)"
            } else {
                ""
            },
            bits(self.options.rotation_bits),
            match self.options.rotation_falloff {
                Some(k) => format!(" (one fewer per halving of reach beyond 2^{k})"),
                None => String::new(),
            },
            match refined(&self.options) {
                0 => String::new(),
                n => format!(" ({n} outputs fewer where their points have room)"),
            },
            bits(self.options.vector_bits),
            bits(self.options.time_bits),
        )
    }
}

/// How many rotation outputs `options` give bits of their own
/// ([`meshopt::Options::rotation_accessor_bits`]).
pub fn refined(options: &meshopt::Options) -> usize {
    options
        .rotation_accessor_bits
        .iter()
        .filter(|b| (4..=16).contains(*b))
        .count()
}

/// A compressed clip: the `EXT_meshopt_compression` GLB, its plain twin, and what was chosen.
#[derive(Clone, Debug)]
pub struct Compressed {
    /// The `EXT_meshopt_compression` GLB.
    pub glb: Vec<u8>,
    /// The same document decoded: plain core glTF with exactly the keys and values a reader of
    /// `glb` gets (for validators and readers without meshopt).
    pub twin: Vec<u8>,
    /// The settings chosen.
    pub choice: Choice,
    /// The bounded fit behind the chosen file.
    pub bounded: bounded::Outcome,
    /// Size of the chosen fit written uncompressed (our plain writer), in bytes.
    pub plain_bytes: usize,
    /// The decoded file's error as [`measure_glb`](crate::measure::measure_glb) reports it.
    pub error: measure::ErrorStats,
    /// Largest error of the decoded file, output units, spec sampler.
    pub max_err_normalized: f64,
    /// Largest error of the decoded file, output units, three.js-style playback.
    pub max_err_raw: f64,
    /// Candidate files encoded and measured during the search.
    pub candidates: usize,
}

/// The source motion and bound, shared by every candidate.
struct Context<'a> {
    /// The animation of the file measured (a joined file has one per clip).
    clip: usize,
    bvh: &'a Bvh,
    conv: &'a Conversion,
    height: f64,
    reference: Vec<Vec<DVec3>>,
    /// Largest accepted error, output units.
    limit: f64,
}

/// One measured candidate.
struct Candidate {
    glb: Vec<u8>,
    options: meshopt::Options,
    normalized: f64,
    raw: f64,
}

fn codec_err(e: meshopt::Error) -> Error {
    Error::Encode(format!("EXT_meshopt_compression: {e}"))
}

/// Largest world-position error (BVH units) of `rig` played the way three.js plays it: slerp on
/// the decoded (non-unit) quaternions without renormalizing, and the non-unit result used as it
/// is in the node matrix ([`matrix_raw`]). Translations are interpolated linearly.
fn raw_max_error(ctx: &Context, rig: &Rig, matched: &[usize]) -> f64 {
    raw_point_errors(ctx, rig, matched)
        .into_iter()
        .fold(0.0, f64::max)
}

/// Each point's largest error (BVH units) as [`raw_max_error`] plays the rig, in the order of
/// `matched` (the reference's points).
fn raw_point_errors(ctx: &Context, rig: &Rig, matched: &[usize]) -> Vec<f64> {
    // runs of frames on all cores; the largest of their maxima (order-free, so deterministic)
    const RUN: usize = 64;
    let frames = ctx.reference.len();
    (0..frames.div_ceil(RUN))
        .into_par_iter()
        .map(|r| raw_max_error_of(ctx, rig, matched, r * RUN..((r + 1) * RUN).min(frames)))
        .reduce(
            || vec![0.0; matched.len()],
            |a, b| a.iter().zip(&b).map(|(a, b)| a.max(*b)).collect(),
        )
}

/// [`raw_point_errors`] over the frames `run`.
fn raw_max_error_of(
    ctx: &Context,
    rig: &Rig,
    matched: &[usize],
    run: std::ops::Range<usize>,
) -> Vec<f64> {
    let n = rig.nodes.len();
    let mut rot = vec![DQuat::IDENTITY; n];
    let mut pos = vec![DVec3::ZERO; n];
    let mut wmat = vec![DMat3::IDENTITY; n];
    let mut wpos = vec![DVec3::ZERO; n];
    let mut max = vec![0.0f64; matched.len()];
    // (the run's frames come in order: each channel's key is found from the frame before's)
    let mut cursors = vec![bvh2gltf_runtime::Cursor::default(); rig.channels.len()];
    let quat = |v: &[f32], k: usize| {
        DQuat::from_xyzw(
            v[4 * k] as f64,
            v[4 * k + 1] as f64,
            v[4 * k + 2] as f64,
            v[4 * k + 3] as f64,
        )
    };
    let vec3 =
        |v: &[f32], k: usize| DVec3::new(v[3 * k] as f64, v[3 * k + 1] as f64, v[3 * k + 2] as f64);
    for (i, frame) in run.clone().zip(&ctx.reference[run]) {
        let t = key_time(i, ctx.bvh.frame_time) as f64;
        for (k, node) in rig.nodes.iter().enumerate() {
            rot[k] = node.rest.rotation;
            pos[k] = node.rest.translation;
        }
        for (c, cursor) in rig.channels.iter().zip(&mut cursors) {
            let (k, u) = cursor.locate(&c.times, t, c.step);
            match c.target {
                Target::Rotation => {
                    let a = quat(&c.values, k);
                    rot[c.node] = if u == 0.0 {
                        a
                    } else {
                        slerp_raw(a, quat(&c.values, k + 1), u)
                    };
                }
                Target::Translation => {
                    let a = vec3(&c.values, k);
                    pos[c.node] = if u == 0.0 {
                        a
                    } else {
                        a + (vec3(&c.values, k + 1) - a) * u
                    };
                }
                Target::Scale => {}
            }
        }
        for &k in &rig.order {
            let m = matrix_raw(rot[k]);
            (wmat[k], wpos[k]) = match rig.nodes[k].parent {
                Some(p) => (wmat[p] * m, wpos[p] + wmat[p] * pos[k]),
                None => (m, pos[k]),
            };
        }
        for ((&want, &m), max) in frame.iter().zip(matched).zip(&mut max) {
            let got = ctx.conv.point_back(wpos[m]);
            let e = (got - want).length();
            // NaN must not hide
            *max = if e.is_nan() {
                f64::INFINITY
            } else {
                max.max(e)
            };
        }
    }
    max
}

impl Context<'_> {
    /// The decoded rig of GLB bytes (this context's clip).
    fn rig(&self, glb: &[u8]) -> Result<Rig> {
        Ok(Rig::from_slice_clip(glb, Path::new(CANDIDATE), self.clip)?)
    }

    /// A spec-sampler distance (BVH units) in output units, through the same summary
    /// [`measure::compare_with`] makes (its `max_pct`).
    fn output_units(&self, e: f64) -> f64 {
        let mut acc = measure::ErrorAccumulator::default();
        acc.add(e, 0, 0);
        let stats = acc.finish(self.height, self.conv.scale, &[]);
        units(&stats, self.height, self.conv.scale)
    }

    /// `(spec sampler error, three.js error)` of GLB bytes (decoded first), output units.
    fn errors(&self, glb: &[u8]) -> Result<(f64, f64)> {
        let rig = self.rig(glb)?;
        // Stop playing once a point is over the bound (a hair above it, so rounding in the
        // conversion to output units cannot turn a pass into a stop).
        let stop = self.limit / self.conv.scale * (1.0 + 1e-9);
        let max = measure::max_error_unless_over(self.bvh, &self.reference, &rig, self.conv, stop)
            .map_err(candidate_err)?;
        let Some(max) = max else {
            return Ok((f64::INFINITY, f64::INFINITY)); // over the bound: fails either way
        };
        let normalized = self.output_units(max);
        // (every joint has a node: max_error_unless_over checked)
        let matched = measure::node_of_each_joint(self.bvh, &rig).map_err(candidate_err)?;
        // (a candidate over the bound under the spec sampler fails whatever three.js gives)
        let raw = if normalized <= self.limit {
            raw_max_error(self, &rig, &matched) * self.conv.scale
        } else {
            f64::INFINITY
        };
        Ok((normalized, raw))
    }

    /// The node each of the reference's points is on in GLB bytes (decoded), and each point's
    /// largest error (output units) over the frames under either runtime model.
    fn point_errors(&self, glb: &[u8]) -> Result<(Vec<usize>, Vec<f64>)> {
        let rig = self.rig(glb)?;
        let spec = measure::max_error_per_point(self.bvh, &self.reference, &rig, self.conv)
            .map_err(candidate_err)?;
        let matched = measure::node_of_each_joint(self.bvh, &rig).map_err(candidate_err)?;
        let raw = raw_point_errors(self, &rig, &matched);
        let worst = spec
            .iter()
            .zip(&raw)
            .map(|(&s, &r)| self.output_units(s).max(r * self.conv.scale))
            .collect();
        Ok((matched, worst))
    }
}

/// The name a candidate's errors are reported under.
const CANDIDATE: &str = "compressed.glb";

/// A measurement's message about a candidate as an error.
fn candidate_err(message: String) -> Error {
    Error::Gltf {
        path: Path::new(CANDIDATE).to_path_buf(),
        message,
    }
}

/// Lowers the QUATERNION bits of single rotation outputs below those of `best` wherever every
/// point the output moves (the points strictly below its joint) stays within its clip's bound: a
/// bound is one number for the whole skeleton, but only the joints on the worst point's chain
/// have none to spare. Outputs of one clip whose joints are not above or at one another (and
/// outputs of different clips) are lowered together, one bit per trial, deepest joints first: no
/// point is moved by two of them, so the change of a point's error is one output's doing and one
/// measurement judges them all. An output whose points would go over keeps its bits. The result
/// replaces `best` only when the whole file, measured as every candidate is, is accepted and
/// smaller.
fn refine_rotation_bits(
    ctxs: &[Context],
    root: &json::Root,
    bin: &[u8],
    best: &mut Candidate,
    tried: &mut usize,
) -> Result<()> {
    let Some(top) = best.options.rotation_bits else {
        return Ok(()); // lossless rotations
    };
    let of = |options: &meshopt::Options| {
        let bits = meshopt::rotation_bits(root, options);
        if bits.is_empty() {
            vec![top; root.accessors.len()]
        } else {
            bits
        }
    };
    let mut bits = of(&best.options);
    // what the search's setting gives each output without bits of its own
    let plain = of(&meshopt::Options {
        rotation_accessor_bits: Vec::new(),
        ..best.options.clone()
    });
    // The rotation outputs: each accessor with the nodes it turns and the clips it plays in.
    struct Output {
        accessor: usize,
        nodes: Vec<usize>,
        clips: Vec<usize>,
    }
    let mut outputs: Vec<Output> = Vec::new();
    for (clip, anim) in root.animations.iter().enumerate() {
        for ch in &anim.channels {
            if ch.target.path
                != json::validation::Checked::Valid(json::animation::Property::Rotation)
            {
                continue;
            }
            let Some(s) = anim.samplers.get(ch.sampler.value()) else {
                continue;
            };
            let (accessor, node) = (s.output.value(), ch.target.node.value());
            if accessor >= bits.len() {
                continue;
            }
            let i = match outputs.iter().position(|o| o.accessor == accessor) {
                Some(i) => i,
                None => {
                    outputs.push(Output {
                        accessor,
                        nodes: Vec::new(),
                        clips: Vec::new(),
                    });
                    outputs.len() - 1
                }
            };
            let o = &mut outputs[i];
            if !o.nodes.contains(&node) {
                o.nodes.push(node);
            }
            if !o.clips.contains(&clip) {
                o.clips.push(clip);
            }
        }
    }
    // The hierarchy as the runtime reads it.
    let rig = Rig::from_slice_clip(&best.glb, Path::new(CANDIDATE), 0)?;
    let parent = |k: usize| rig.nodes.get(k).and_then(|n| n.parent);
    // (the loader rejects cycles; the walks are bounded by the node count anyway)
    let up = |k: usize| std::iter::successors(Some(k), |&p| parent(p)).take(rig.nodes.len() + 1);
    let above_or_at = |a: usize, k: usize| up(k).any(|x| x == a);
    let depth = |k: usize| up(k).count();
    // (outputs of different clips never play together)
    let disjoint = |a: &Output, b: &Output| {
        !a.clips.iter().any(|c| b.clips.contains(c))
            || a.nodes.iter().all(|&x| {
                b.nodes
                    .iter()
                    .all(|&y| !above_or_at(x, y) && !above_or_at(y, x))
            })
    };
    // deepest first (ties in accessor order)
    let mut order: Vec<usize> = (0..outputs.len()).collect();
    order.sort_by_key(|&i| {
        let d = outputs[i]
            .nodes
            .iter()
            .map(|&k| depth(k))
            .max()
            .unwrap_or(0);
        (std::cmp::Reverse(d), outputs[i].accessor)
    });
    let mut settled = vec![false; outputs.len()];
    let mut lowered = false;
    loop {
        let mut set: Vec<usize> = Vec::new();
        for &i in &order {
            if !settled[i]
                && bits[outputs[i].accessor] > 4
                && set.iter().all(|&j| disjoint(&outputs[i], &outputs[j]))
            {
                set.push(i);
            }
        }
        if set.is_empty() {
            break;
        }
        let mut trial = bits.clone();
        for &i in &set {
            trial[outputs[i].accessor] -= 1;
        }
        let options = meshopt::Options {
            rotation_accessor_bits: trial,
            ..best.options.clone()
        };
        let glb = encode(root, bin, &options)?;
        *tried += 1;
        let mut over = vec![false; set.len()];
        let mut unexplained = false;
        for ctx in ctxs {
            if !set.iter().any(|&i| outputs[i].clips.contains(&ctx.clip)) {
                continue; // plays as the search's best did
            }
            let (matched, worst) = ctx.point_errors(&glb)?;
            for (&node, &err) in matched.iter().zip(&worst) {
                if err <= ctx.limit {
                    continue;
                }
                // every output of this clip turning a node above this point's
                let mut found = false;
                for (o, &i) in over.iter_mut().zip(&set) {
                    let out = &outputs[i];
                    if out.clips.contains(&ctx.clip)
                        && out.nodes.iter().any(|&k| k != node && above_or_at(k, node))
                    {
                        *o = true;
                        found = true;
                    }
                }
                // (a point no lowered output moves went over: the views' storage changed as
                // a whole, which this step does not model; stop here)
                unexplained |= !found;
            }
        }
        if unexplained {
            break;
        }
        for (&o, &i) in over.iter().zip(&set) {
            if o {
                settled[i] = true;
            } else {
                bits[outputs[i].accessor] -= 1;
                lowered = true;
            }
        }
    }
    if !lowered {
        return Ok(());
    }
    // (only the outputs whose bits differ from the setting's listed)
    let options = meshopt::Options {
        rotation_accessor_bits: bits
            .iter()
            .zip(&plain)
            .map(|(&b, &p)| if b != p { b } else { 0 })
            .collect(),
        ..best.options.clone()
    };
    *tried += 1;
    if let Some(c) = accept(ctxs, encode(root, bin, &options)?, &options)? {
        if c.glb.len() < best.glb.len() {
            *best = c;
        }
    }
    Ok(())
}

/// Our plain GLB as the encoder takes it: the document and its binary chunk.
fn parsed(plain: &[u8]) -> Result<(json::Root, &[u8])> {
    let (json_bytes, bin) = meshopt::read_glb(plain).map_err(codec_err)?;
    let root = json::Root::from_slice(json_bytes)
        .map_err(|e| Error::Encode(format!("re-reading our own glTF: {e}")))?;
    Ok((root, bin.unwrap_or(&[])))
}

/// The plain document encoded with `options`.
fn encode(root: &json::Root, bin: &[u8], options: &meshopt::Options) -> Result<Vec<u8>> {
    let mut root = root.clone();
    let enc = meshopt::encode(&mut root, bin, options).map_err(codec_err)?;
    let glb = meshopt::write_glb(&root, &enc.bin).map_err(codec_err)?;
    write::glb_without_defaults(&glb)
}

/// The encoded bytes as a candidate when every clip (context) plays them within its limit under
/// both runtime models (measured clip by clip, stopping at the first over), else `None`. The
/// candidate's errors are the largest over the clips.
fn accept(ctxs: &[Context], glb: Vec<u8>, options: &meshopt::Options) -> Result<Option<Candidate>> {
    let (mut normalized, mut raw) = (0.0f64, 0.0f64);
    for ctx in ctxs {
        let (n, r) = ctx.errors(&glb)?;
        if !(n <= ctx.limit && r <= ctx.limit) {
            return Ok(None);
        }
        (normalized, raw) = (normalized.max(n), raw.max(r));
    }
    Ok(Some(Candidate {
        glb,
        options: options.clone(),
        normalized,
        raw,
    }))
}

/// The largest error of `e` in output units ([`measure::ErrorStats::max_units`]); NaN counts as
/// infinite, so it never passes a bound.
fn units(e: &measure::ErrorStats, height: f64, scale: f64) -> f64 {
    let u = e.max_units(height, scale);
    if u.is_nan() {
        f64::INFINITY
    } else {
        u
    }
}

/// The smallest accepted candidate for one key fit: coordinate search over the filter settings
/// (without lossy key times where the fit keyed on the time grid: moved off it, its keys no
/// longer play as fitted).
fn best_for_fit(
    ctxs: &[Context],
    search: &Search,
    (root, bin): (&json::Root, &[u8]),
    on_time_grid: bool,
    tried: &mut usize,
) -> Result<Option<Candidate>> {
    let eval = |o: meshopt::Options, tried: &mut usize| -> Result<Option<Candidate>> {
        *tried += 1;
        accept(ctxs, encode(root, bin, &o)?, &o)
    };
    // Start from the most precise lossy setting, then lossless rotations.
    let start = meshopt::Options {
        rotation_bits: Some(16),
        rotation_falloff: None,
        rotation_accessor_bits: Vec::new(),
        vector_bits: None,
        vector_mode: ExpMode::SharedVector,
        time_bits: None,
    };
    let mut best = match eval(start.clone(), tried)? {
        Some(c) => c,
        None => match eval(
            meshopt::Options {
                rotation_bits: None,
                ..start
            },
            tried,
        )? {
            Some(c) => c,
            None => return Ok(None),
        },
    };
    // One coordinate at a time, each from the best so far, while the file gets smaller.
    let axes: [Axis; 4] = [
        Box::new(|o| {
            let mut v: Vec<_> = search
                .rotation_bits
                .clone()
                .filter(|b| (4..=16).contains(b))
                .map(|b| meshopt::Options {
                    rotation_bits: Some(b),
                    ..o.clone()
                })
                .collect();
            v.push(meshopt::Options {
                rotation_bits: None,
                rotation_falloff: None, // nothing to fall off from
                ..o.clone()
            });
            v
        }),
        Box::new(|o| {
            let mut v = vec![meshopt::Options {
                rotation_falloff: None,
                ..o.clone()
            }];
            // a falloff frees bits below the farthest-reaching joints, which may then afford
            // more themselves
            if let Some(b0) = o.rotation_bits {
                for &k in &search.falloffs {
                    for b in b0..=(b0 + 3).min(16) {
                        v.push(meshopt::Options {
                            rotation_bits: Some(b),
                            rotation_falloff: Some(k),
                            ..o.clone()
                        });
                    }
                }
            }
            v
        }),
        Box::new(|o| {
            let mut v = vec![meshopt::Options {
                vector_bits: None,
                ..o.clone()
            }];
            for &mode in &search.vector_modes {
                for &b in search.vector_bits.iter().filter(|b| (1..=24).contains(*b)) {
                    v.push(meshopt::Options {
                        vector_bits: Some(b),
                        vector_mode: mode,
                        ..o.clone()
                    });
                }
            }
            v
        }),
        Box::new(|o| {
            let mut v = vec![meshopt::Options {
                time_bits: None,
                ..o.clone()
            }];
            let bits = search.time_bits.iter().filter(|_| !on_time_grid);
            for &b in bits.filter(|b| (1..=24).contains(*b)) {
                v.push(meshopt::Options {
                    time_bits: Some(b),
                    ..o.clone()
                });
            }
            v
        }),
    ];
    search_axes(ctxs, root, bin, &axes, &mut best, tried)?;
    Ok(Some(best))
}

/// One coordinate of [`best_for_fit`]'s search: the candidates that change it, from a setting.
type Axis<'s> = Box<dyn Fn(meshopt::Options) -> Vec<meshopt::Options> + 's>;

/// The coordinate search of [`best_for_fit`] from `best`: each axis in turn, while a round makes
/// the file smaller (at most 3 rounds).
fn search_axes(
    ctxs: &[Context],
    root: &json::Root,
    bin: &[u8],
    axes: &[Axis],
    best: &mut Candidate,
    tried: &mut usize,
) -> Result<()> {
    for _round in 0..3 {
        let before = best.glb.len();
        for axis in axes {
            let from = best.options.clone();
            let cands: Vec<meshopt::Options> = axis(from.clone())
                .into_iter()
                .filter(|c| *c != from)
                .collect();
            // Encoding is cheap, measuring is not: encode every candidate, then measure only
            // those smaller than the best so far, smallest first (ties in axis order), until
            // one fits. That is the candidate a full measurement of all would choose.
            let mut sized = cands
                .par_iter()
                .map(|o| encode(root, bin, o).map(|glb| (glb, o.clone())))
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .enumerate()
                .filter(|(_, (glb, _))| glb.len() < best.glb.len())
                .collect::<Vec<_>>();
            sized.sort_by_key(|(k, (glb, _))| (glb.len(), *k));
            // Two at a time (one per core); the first fitting one in order wins.
            'axis: for pair in sized.chunks(2) {
                *tried += pair.len();
                let measured = pair
                    .par_iter()
                    .map(|(_, (glb, o))| accept(ctxs, glb.clone(), o))
                    .collect::<Result<Vec<_>>>()?;
                if let Some(c) = measured.into_iter().flatten().next() {
                    *best = c;
                    break 'axis;
                }
            }
        }
        if best.glb.len() >= before {
            break;
        }
    }
    Ok(())
}

/// How much larger than the smallest file the best file sharing key times at compressed costs
/// may be and still have its rotation bits refined for the final choice ([`meshopt_within`]).
const REFINE_CLOSE: f64 = 1.03;

/// Converts a clip with bounded keys into the smallest `EXT_meshopt_compression` GLB found whose
/// decoded playback stays within `tolerance` (output units) of the BVH (see the module docs).
///
/// `height` is the skeleton height in BVH units ([`skeleton::height`]), `name` the animation
/// name. Fails with [`Error::Compress`] when no share and setting meets the bound.
pub fn meshopt_within(
    bvh: &Bvh,
    conversion: &Conversion,
    height: f64,
    name: &str,
    tolerance: f64,
    search: &Search,
) -> Result<Compressed> {
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(Error::Settings(format!(
            "the tolerance must be a positive length, not {tolerance}"
        )));
    }
    if !(0.0..1.0).contains(&search.guard) {
        return Err(Error::Settings(format!(
            "the decoder guard must be in [0, 1), not {}",
            search.guard
        )));
    }
    let ctx = Context {
        clip: 0,
        bvh,
        conv: conversion,
        height,
        reference: skeleton::world_positions(bvh),
        limit: tolerance * (1.0 - search.guard),
    };
    let mut tried = 0;
    /// The smallest file so far: its candidate, fit settings, fit, and the fit's plain file.
    struct Winner {
        candidate: Candidate,
        share: f64,
        dense: bool,
        compressed_sharing: bool,
        fit: bounded::Outcome,
        plain: Vec<u8>,
    }
    // the smallest file of the fits sharing their key times as core glTF prices them (and of
    // the dense fits), and of those sharing them as a compressed file would
    let mut best: [Option<Winner>; 2] = [None, None];
    // one decimal step for the static translations of every share's fit, that of the whole
    // tolerance (as in the core file): the clips of a joined file, each with its own winning
    // share, then share a rest pose
    let step = bounded::translation_quantum(tolerance * (1.0 - bounded::DEFAULT_MARGIN));
    let fits = search
        .shares
        .iter()
        .map(|&s| (s, false))
        .chain(search.dense_shares.iter().map(|&s| (s, true)));
    for (share, dense) in fits {
        if !(share > 0.0 && share <= 1.0) {
            return Err(Error::Settings(format!(
                "a tolerance share must be in (0, 1], not {share}"
            )));
        }
        let opts = bounded::Options {
            tolerance: tolerance * share,
            seed: if dense {
                (0..bvh.frames).collect()
            } else {
                Vec::new()
            },
            margin: bounded::DEFAULT_MARGIN,
            ik: Vec::new(),
            contacts: Vec::new(),
            // several fits run here anyway, and a few keys fewer can save a filter bit
            own_rotations: true,
            // (one fit per share: the shares already try several, judged compressed)
            plainer_fits: false,
            // (a key at every frame plays each frame exactly only at the frame's own time, in
            // the regular steps the filters pack best; one time set costs little)
            time_grid: search.time_grid && !dense,
            key_search: search.key_search,
            translation_step: Some(step),
            compressed_sharing: search.compressed_sharing && !dense,
        };
        // A share too small for int16 rotations: try the next one.
        let Ok(mut fit) = bounded::build(bvh, conversion, name, &opts) else {
            continue;
        };
        // the fit as core glTF shares its key times, then as a compressed file would
        let other = fit.compressed_sharing.take();
        for (family, fit) in std::iter::once(fit).chain(other.map(|o| *o)).enumerate() {
            let plain = write::glb_bytes(&write::encode(&fit.model, None)?)?;
            let (root, bin) = parsed(&plain)?;
            if let Some(c) = best_for_fit(
                std::slice::from_ref(&ctx),
                search,
                (&root, bin),
                fit.stats.on_time_grid,
                &mut tried,
            )? {
                if best[family]
                    .as_ref()
                    .is_none_or(|b| c.glb.len() < b.candidate.glb.len())
                {
                    best[family] = Some(Winner {
                        candidate: c,
                        share,
                        dense,
                        compressed_sharing: family == 1,
                        fit,
                        plain,
                    });
                }
            }
        }
    }
    let smallest = best
        .iter()
        .flatten()
        .map(|w| w.candidate.glb.len())
        .min()
        .ok_or_else(|| {
            Error::Compress(format!(
                "no key fit and meshopt setting plays back within {tolerance:.4e} (output units)"
            ))
        })?;
    // The winners' rotations, joint by joint where the skeleton has room: the core pricing's
    // winner (what the search kept before the other pricing was tried), and the other's when
    // within REFINE_CLOSE of the smallest file (lower bits per output can reverse a small lead).
    let mut refined: Vec<Winner> = Vec::new();
    for (family, w) in best.into_iter().enumerate() {
        let Some(mut w) = w else { continue };
        if family > 0 && w.candidate.glb.len() as f64 > smallest as f64 * REFINE_CLOSE {
            continue;
        }
        if search.refine_rotations {
            let (root, bin) = parsed(&w.plain)?;
            refine_rotation_bits(
                std::slice::from_ref(&ctx),
                &root,
                bin,
                &mut w.candidate,
                &mut tried,
            )?;
        }
        refined.push(w);
    }
    // (the first of the smallest: the core family's on a tie)
    let Some(Winner {
        candidate: c,
        share,
        dense,
        compressed_sharing,
        fit,
        plain,
    }) = refined.into_iter().reduce(|a, b| {
        if b.candidate.glb.len() < a.candidate.glb.len() {
            b
        } else {
            a
        }
    })
    else {
        return Err(Error::Compress(
            "internal error: no winner to refine".to_string(),
        ));
    };
    let plain_bytes = plain.len();
    // The final check, on the returned bytes, by the converter's own measurement.
    let report =
        crate::measure::measure_glb(bvh, &c.glb, conversion, height, Path::new("out.glb"), &[])?;
    let got = units(&report.sampler, height, conversion.scale);
    if got > tolerance || c.raw > tolerance {
        return Err(Error::Compress(format!(
            "internal error: the chosen file measures {:.4e} > {tolerance:.4e} (output units)",
            got.max(c.raw)
        )));
    }
    let twin = meshopt::decode(&c.glb)
        .and_then(|d| d.to_glb())
        .map_err(codec_err)?;
    Ok(Compressed {
        glb: c.glb,
        twin,
        choice: Choice {
            share,
            dense,
            options: c.options,
            compressed_sharing,
        },
        bounded: fit,
        plain_bytes,
        error: report.sampler,
        max_err_normalized: c.normalized,
        max_err_raw: c.raw,
        candidates: tried,
    })
}

/// One clip of a joined file (see [`meshopt_joined`]): its animation's number, its source and
/// bound.
pub struct JoinedClip<'a> {
    /// The clip's BVH (the clip as converted).
    pub bvh: &'a Bvh,
    /// Its conversion (scale, up axis).
    pub conversion: &'a Conversion,
    /// Its skeleton height in BVH units.
    pub height: f64,
    /// Its bound in output units; None when its values must stay exact (keys other than bounded).
    pub tolerance: Option<f64>,
    /// The filter settings its own search ([`meshopt_within`]) chose; None for exact values.
    pub chosen: Option<meshopt::Options>,
}

/// The most precise of the filter settings `all` (the most bits of each kind, lossless where any
/// is; the largest falloff, none where any has none). With a falloff this is not always at least
/// as precise as each clip's own file: the farthest-reaching rotated joint is taken over every
/// clip of the joined file, so a clip whose own file did not key it gets fewer bits there; every
/// candidate is measured on every clip anyway.
fn most_precise(all: &[meshopt::Options]) -> meshopt::Options {
    let bits = |f: &dyn Fn(&meshopt::Options) -> Option<u8>| -> Option<u8> {
        all.iter().map(f).try_fold(0u8, |m, b| b.map(|b| m.max(b)))
    };
    let modes: Vec<ExpMode> = all.iter().map(|o| o.vector_mode).collect();
    meshopt::Options {
        rotation_bits: bits(&|o| o.rotation_bits),
        // a falloff of lossless rotations is meaningless: none
        rotation_falloff: bits(&|o| o.rotation_bits.and(o.rotation_falloff)),
        // (per-accessor bits belong to one file's accessors)
        rotation_accessor_bits: Vec::new(),
        vector_bits: bits(&|o| o.vector_bits),
        vector_mode: if modes.windows(2).all(|w| w[0] == w[1]) {
            modes.first().copied().unwrap_or(ExpMode::Separate)
        } else {
            ExpMode::Separate
        },
        time_bits: bits(&|o| o.time_bits),
    }
}

/// Compresses a file of several clips (the plain GLB [`crate::bundle::bundle`] joined, animation
/// `k` being `clips[k]`) with `EXT_meshopt_compression`. The filters apply to the whole file, so
/// the candidates are the settings each clip's own search chose (in every exponent mode), the
/// most precise of them, and the result of [`meshopt_within`]'s filter search (`search`) run on
/// the joined file with every clip judging each candidate; the smallest candidate under which
/// every clip, decoded, plays within its bound (less `search.guard`, under both runtime models,
/// as [`meshopt_within`] accepts a file) wins, its rotation outputs then lowered one by one
/// where the clips leave room, as [`meshopt_within`] does. When none does, or a clip's
/// values must stay exact, every filter is off ([`lossless`]): the clips' values as joined, which
/// their fits keep within their bounds. Returns the bytes and the settings used.
pub fn meshopt_joined(
    plain: &[u8],
    clips: &[JoinedClip],
    search: &Search,
) -> Result<(Vec<u8>, meshopt::Options)> {
    let guard = search.guard;
    let off = meshopt::Options {
        rotation_bits: None,
        vector_bits: None,
        time_bits: None,
        ..meshopt::Options::default()
    };
    let chosen: Option<Vec<meshopt::Options>> = clips.iter().map(|c| c.chosen.clone()).collect();
    let Some(chosen) = chosen.filter(|c| !c.is_empty()) else {
        return Ok((lossless(plain)?, off));
    };
    let mut candidates: Vec<meshopt::Options> = Vec::with_capacity(chosen.len() + 1);
    // each chosen setting in every exponent mode (a report does not keep the mode)
    let modes = [
        ExpMode::SharedVector,
        ExpMode::SharedComponent,
        ExpMode::Separate,
    ];
    // (a clip's bits per accessor are its own file's accessors: not these)
    let own = |o: &meshopt::Options| meshopt::Options {
        rotation_accessor_bits: Vec::new(),
        ..o.clone()
    };
    let each = chosen.iter().flat_map(|o| {
        std::iter::once(own(o)).chain(modes.iter().map(|&m| meshopt::Options {
            vector_mode: m,
            ..own(o)
        }))
    });
    for o in each.chain([most_precise(&chosen)]) {
        if !candidates.contains(&o) {
            candidates.push(o);
        }
    }
    let (root, bin) = parsed(plain)?;
    let contexts: Vec<Context> = clips
        .iter()
        .enumerate()
        .map(|(k, c)| Context {
            clip: k,
            bvh: c.bvh,
            conv: c.conversion,
            height: c.height,
            reference: skeleton::world_positions(c.bvh),
            limit: c.tolerance.unwrap_or(0.0) * (1.0 - guard),
        })
        .collect();
    if contexts.is_empty() {
        return Ok((lossless(plain)?, off));
    }
    // The clips' own settings, smallest first (ties in candidate order): the first that every
    // clip accepts...
    let mut sized = Vec::with_capacity(candidates.len());
    for (k, o) in candidates.iter().enumerate() {
        sized.push((encode(&root, bin, o)?, k));
    }
    sized.sort_by_key(|(glb, k)| (glb.len(), *k));
    let mut found = None;
    for (glb, k) in sized {
        if let Some(c) = accept(&contexts, glb, &candidates[k])? {
            found = Some(c);
            break;
        }
    }
    // ...or the search of a single clip's file run on the joined file, every clip judging each
    // candidate: each clip's settings are tuned to the edge of its own bound, and the filters'
    // shared exponents and the fits of the other clips can tip it over in the joined file.
    let mut tried = 0;
    if let Some(c) = best_for_fit(&contexts, search, (&root, bin), false, &mut tried)? {
        if found.as_ref().is_none_or(|f| c.glb.len() < f.glb.len()) {
            found = Some(c);
        }
    }
    if let Some(c) = found.as_mut().filter(|_| search.refine_rotations) {
        refine_rotation_bits(&contexts, &root, bin, c, &mut tried)?;
    }
    match found {
        Some(c) => Ok((c.glb, c.options)),
        None => Ok((lossless(plain)?, off)),
    }
}

/// Re-encodes a GLB of our writer with `EXT_meshopt_compression`, every lossy filter off: the
/// values stay exactly as they are (key times on one power-of-two grid may take the exact
/// EXPONENTIAL form).
pub fn lossless(glb: &[u8]) -> Result<Vec<u8>> {
    let options = meshopt::Options {
        rotation_bits: None,
        vector_bits: None,
        time_bits: None,
        ..meshopt::Options::default()
    };
    let (root, bin) = parsed(glb)?;
    encode(&root, bin, &options)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::UpAxis;
    use bvh2gltf_bvh::{parse, ParseOptions};
    use serde_json::Value;

    /// A small walking-like skeleton (root travel, a spine chain, two legs), 150 frames at
    /// 120 fps, with a little deterministic jitter.
    fn clip() -> Bvh {
        let mut t = String::from(
            "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
             JOINT Spine\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
             JOINT Head\n{\nOFFSET 0 12 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 6 0\n}\n}\n}\n\
             JOINT LeftLeg\n{\nOFFSET 3 -2 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
             JOINT LeftFoot\n{\nOFFSET 0 -18 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 -18 2\n}\n}\n}\n\
             JOINT RightLeg\n{\nOFFSET -3 -2 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 -36 0\n}\n}\n}\nMOTION\n",
        );
        let frames = 150;
        t.push_str(&format!("Frames: {frames}\nFrame Time: 0.0083333\n"));
        let mut rng = bvh2gltf_core::rng::Rng::new(987654321u64);
        let mut noise = || rng.signed_unit() * 0.1;
        for i in 0..frames {
            let x = i as f64 * 0.06;
            let v = [
                2.0 * x.sin(),
                36.0 + 0.5 * (2.0 * x).cos() + noise(),
                3.0 * x,
                5.0 * x.sin() + noise(),
                3.0 + noise(),
                30.0 * (0.4 * x).sin(),
                8.0 * x.cos() + noise(),
                noise(),
                2.0 + noise(),
                10.0 * (1.3 * x).sin() + noise(),
                noise(),
                noise(),
                noise(),
                35.0 * x.sin() + noise(),
                noise(),
                20.0 * (x + 1.0).sin().max(0.0) + noise(),
                noise(),
                noise(),
                -35.0 * x.sin() + noise(),
                noise(),
                noise(),
            ];
            let line: Vec<String> = v.iter().map(|a| format!("{a:.4}")).collect();
            t.push_str(&line.join(" "));
            t.push('\n');
        }
        parse(t.as_bytes(), &ParseOptions::default()).unwrap()
    }

    /// The largest error (output units) of GLB bytes as the converter's measurement gives it.
    fn measured(bvh: &Bvh, glb: &[u8], conv: &Conversion, height: f64) -> f64 {
        let e =
            crate::measure::measure_glb(bvh, glb, conv, height, Path::new("t.glb"), &[]).unwrap();
        units(&e.sampler, height, conv.scale)
    }

    fn run(bvh: &Bvh, conv: &Conversion, share_of_height: f64) -> (Compressed, f64, f64) {
        let height = skeleton::height(bvh);
        let tol = share_of_height * height * conv.scale;
        let c = meshopt_within(bvh, conv, height, "t", tol, &Search::default()).unwrap();
        (c, tol, height)
    }

    /// meshoptimizer's scalar QUATERNION decode filter (`vertexfilter.cpp`), in Rust.
    fn quat_filter(d: &mut [i16]) {
        let scale = 1.0f32 / 2.0f32.sqrt();
        for q in d.chunks_exact_mut(4) {
            let sf = (q[3] as i32) | 3;
            let ss = scale / sf as f32;
            let x = q[0] as f32 * ss;
            let y = q[1] as f32 * ss;
            let z = q[2] as f32 * ss;
            let ww = 1.0f32 - x * x - y * y - z * z;
            let w = if ww >= 0.0 { ww } else { 0.0 }.sqrt();
            let r = |v: f32| (v * 32767.0 + if v >= 0.0 { 0.5 } else { -0.5 }) as i32 as i16;
            let (xf, yf, zf, wf) = (r(x), r(y), r(z), (w * 32767.0 + 0.5) as i32 as i16);
            let qc = (q[3] & 3) as usize;
            q[(qc + 1) & 3] = xf;
            q[(qc + 2) & 3] = yf;
            q[(qc + 3) & 3] = zf;
            q[qc] = wf;
        }
    }

    /// meshoptimizer's scalar EXPONENTIAL decode filter, in Rust.
    fn exp_filter(d: &mut [u32]) {
        for v in d {
            let m = ((*v << 8) as i32) >> 8;
            let e = (*v as i32) >> 24;
            let p = f32::from_bits(((e + 127) as u32) << 23);
            *v = (p * m as f32).to_bits();
        }
    }

    /// The decoded buffer views of a GLB (one byte vector per view).
    fn views(glb: &[u8]) -> Vec<Vec<u8>> {
        let d = meshopt::decode(glb).unwrap();
        d.root
            .buffer_views
            .iter()
            .map(|v| {
                let at = v.byte_offset.map_or(0, |o| o.0 as usize);
                d.bin[at..at + v.byte_length.0 as usize].to_vec()
            })
            .collect()
    }

    #[test]
    fn joined_settings_are_at_least_as_precise_as_each_clips() {
        let a = meshopt::Options {
            rotation_bits: Some(8),
            rotation_falloff: Some(0),
            rotation_accessor_bits: Vec::new(),
            vector_bits: Some(12),
            vector_mode: ExpMode::SharedVector,
            time_bits: None,
        };
        let b = meshopt::Options {
            rotation_bits: Some(11),
            rotation_falloff: Some(2),
            rotation_accessor_bits: Vec::new(),
            vector_bits: Some(10),
            vector_mode: ExpMode::Separate,
            time_bits: Some(14),
        };
        let m = most_precise(&[a.clone(), b.clone()]);
        assert_eq!(
            (m.rotation_bits, m.vector_bits, m.vector_mode, m.time_bits),
            (Some(11), Some(12), ExpMode::Separate, None)
        );
        // a larger falloff drops fewer bits
        assert_eq!(m.rotation_falloff, Some(2));
        let uniform = meshopt::Options {
            rotation_falloff: None,
            ..a
        };
        // none drops none
        assert_eq!(most_precise(&[uniform, b.clone()]).rotation_falloff, None);
        assert_eq!(most_precise(&[b.clone(), b.clone()]), b);
    }

    #[test]
    fn a_joined_file_keeps_its_clip_within_its_bound_or_stores_it_exactly() {
        let bvh = clip();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let (c, tol, height) = run(&bvh, &conv, 0.001);
        let plain = write::glb_bytes(&write::encode(&c.bounded.model, None).unwrap()).unwrap();
        let one = |tolerance| JoinedClip {
            bvh: &bvh,
            conversion: &conv,
            height,
            tolerance: Some(tolerance),
            chosen: Some(c.choice.options.clone()),
        };
        let channels = |glb: &[u8]| {
            let rig = Rig::from_slice(glb, Path::new("x.glb")).unwrap();
            rig.channels
                .iter()
                .map(|ch| (ch.times.clone(), ch.values.clone()))
                .collect::<Vec<_>>()
        };
        // under its own bound: its own choice, as small as its own file, within the bound
        let (glb, used) = meshopt_joined(&plain, &[one(tol)], &Search::default()).unwrap();
        assert_eq!(used, c.choice.options);
        assert_eq!(glb.len(), c.glb.len());
        let m = measure::measure_glb(&bvh, &glb, &conv, height, Path::new("x.glb"), &[]).unwrap();
        assert!(units(&m.sampler, height, conv.scale) <= tol);
        // under a bound no filter meets: every filter off, the fit's values exactly
        let (glb, used) = meshopt_joined(&plain, &[one(1e-12)], &Search::default()).unwrap();
        assert_eq!(
            (used.rotation_bits, used.vector_bits, used.time_bits),
            (None, None, None)
        );
        assert_eq!(channels(&glb), channels(&plain));
    }

    #[test]
    fn decoding_gives_exactly_the_buffers_the_stored_values_imply() {
        let bvh = clip();
        let (c, _, _) = run(&bvh, &Conversion::new(0.01, UpAxis::Y), 0.001);
        let (json_bytes, bin) = meshopt::read_glb(&c.glb).unwrap();
        let mut doc: Value = serde_json::from_slice(json_bytes).unwrap();
        let decoded = views(&c.glb);
        // The same file with every filter taken off: the attribute codec's output, i.e. the
        // stored quantized values.
        let mut filters = Vec::new();
        for v in doc["bufferViews"].as_array_mut().unwrap() {
            let ext = v
                .get_mut("extensions")
                .and_then(|e| e.get_mut(meshopt::EXT))
                .and_then(|e| e.as_object_mut());
            filters.push(ext.and_then(|e| e.remove("filter")));
        }
        assert!(
            filters.iter().any(|f| f.is_some()),
            "the lossy filters are used"
        );
        let unfiltered = meshopt::write_glb(
            &json::Root::from_slice(&serde_json::to_vec(&doc).unwrap()).unwrap(),
            bin.unwrap(),
        )
        .unwrap();
        let stored = views(&unfiltered);
        assert_eq!(stored.len(), decoded.len());
        for ((s, d), f) in stored.iter().zip(&decoded).zip(&filters) {
            assert_eq!(s.len(), d.len());
            let i16s = |b: &[u8]| -> Vec<i16> {
                b.chunks_exact(2)
                    .map(|b| i16::from_le_bytes([b[0], b[1]]))
                    .collect()
            };
            match f.as_ref().and_then(|f| f.as_str()) {
                // lossless views: the stored bytes themselves
                None => assert!(s == d, "a lossless view decodes to other bytes"),
                Some("QUATERNION") => {
                    let mut want = i16s(s);
                    quat_filter(&mut want);
                    let got = i16s(d);
                    // Our decoder is meshoptimizer's SIMD one, which rounds a component now and
                    // then one unit away from the scalar reference (the extension allows 1 ulp).
                    let mut off = 0;
                    for (w, g) in want.iter().zip(&got) {
                        assert!((*w as i32 - *g as i32).abs() <= 1, "{w} vs {g}");
                        off += usize::from(w != g);
                    }
                    assert!(
                        off * 100 <= got.len(),
                        "{off} of {} components off",
                        got.len()
                    );
                }
                Some("EXPONENTIAL") => {
                    let mut want: Vec<u32> = s
                        .chunks_exact(4)
                        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect();
                    exp_filter(&mut want);
                    let want: Vec<u8> = want.iter().flat_map(|v| v.to_le_bytes()).collect();
                    assert!(&want == d, "an EXPONENTIAL view decodes to other bytes");
                }
                Some(other) => panic!("unexpected filter {other}"),
            }
        }
        // The twin is exactly the decoded document, and plays exactly like the compressed file.
        assert_eq!(meshopt::decode(&c.glb).unwrap().to_glb().unwrap(), c.twin);
        let rig = Rig::from_slice(&c.twin, Path::new("twin.glb")).unwrap();
        let keys: usize = rig.channels.iter().map(|ch| ch.times.len()).sum();
        assert_eq!(keys, c.bounded.stats.keys, "same keys as the fit");
    }

    #[test]
    fn the_key_fits_store_their_times_on_the_grid_and_the_file_stays_within_the_bound() {
        let bvh = clip();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let height = skeleton::height(&bvh);
        let tol = 0.001 * height * conv.scale;
        for time_grid in [true, false] {
            // (no dense candidate: it keys at the frames' own times, and wins on this clip)
            let search = Search {
                time_grid,
                dense_shares: Vec::new(),
                ..Search::default()
            };
            let c = meshopt_within(&bvh, &conv, height, "t", tol, &search).unwrap();
            assert!(!c.choice.dense);
            assert_eq!(c.bounded.stats.on_time_grid, time_grid);
            // the written key times: the exact EXPONENTIAL form on the grid
            let (json_bytes, _) = meshopt::read_glb(&c.glb).unwrap();
            let doc: Value = serde_json::from_slice(json_bytes).unwrap();
            let input = doc["animations"][0]["samplers"][0]["input"]
                .as_u64()
                .unwrap() as usize;
            let view = doc["accessors"][input]["bufferView"].as_u64().unwrap() as usize;
            let filter = &doc["bufferViews"][view]["extensions"][meshopt::EXT]["filter"];
            if time_grid {
                assert_eq!(filter, "EXPONENTIAL");
            }
            for bytes in [&c.glb, &c.twin] {
                let got = measured(&bvh, bytes, &conv, height);
                assert!(got <= tol, "{time_grid}: {got} > {tol}");
            }
            // 120 fps: each key at the first 1/256 s at or after its frame (the last frame's
            // at the first 1/65536 s: nothing in the clip turns 60 degrees a frame), or at the
            // frame
            let grid = time_grid.then_some(1.0 / 256.0);
            let last = bvh.frames - 1;
            bounded::assert_key_times(&c.bounded.model, bvh.frame_time, grid, |i| i == last);
        }
    }

    #[test]
    fn key_times_shared_at_compressed_costs_are_checked_and_kept_when_smaller() {
        let bvh = clip();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let height = skeleton::height(&bvh);
        let tol = 0.005 * height * conv.scale;
        let run = |compressed_sharing| {
            let search = Search {
                compressed_sharing,
                ..Search::default()
            };
            meshopt_within(&bvh, &conv, height, "t", tol, &search).unwrap()
        };
        let (on, off) = (run(true), run(false));
        assert!(!off.choice.compressed_sharing);
        for c in [&on, &off] {
            for bytes in [&c.glb, &c.twin] {
                let got = measured(&bvh, bytes, &conv, height);
                assert!(got <= tol, "{}: {got} > {tol}", c.choice);
            }
        }
        // the core-priced candidates are the same either way: a smaller file comes from the
        // other pricing, which wins on this clip
        assert!(
            on.glb.len() < off.glb.len(),
            "{} >= {}",
            on.glb.len(),
            off.glb.len()
        );
        assert!(on.choice.compressed_sharing, "{}", on.choice);
        // the fit itself returns the other sharing checked: within the bound from its bytes
        let opts = bounded::Options {
            tolerance: tol * 0.9,
            seed: Vec::new(),
            margin: bounded::DEFAULT_MARGIN,
            ik: Vec::new(),
            contacts: Vec::new(),
            own_rotations: true,
            key_search: bounded::KeySearch::Wide,
            translation_step: None,
            plainer_fits: false,
            time_grid: true,
            compressed_sharing: true,
        };
        let fit = bounded::build(&bvh, &conv, "t", &opts).unwrap();
        let alt = fit
            .compressed_sharing
            .as_ref()
            .expect("another sharing on this clip");
        let plain = write::glb_bytes(&write::encode(&alt.model, None).unwrap()).unwrap();
        let got = measured(&bvh, &plain, &conv, height);
        assert!(got <= tol * 0.9, "{got} > {}", tol * 0.9);
        let time_sets = |o: &bounded::Outcome| o.model.clip.as_ref().unwrap().time_sets.len();
        assert!(time_sets(alt) < time_sets(&fit), "more key times shared");
    }

    #[test]
    fn the_decoded_file_stays_within_the_bound() {
        let bvh = clip();
        for conv in [
            Conversion::new(0.01, UpAxis::Y),
            Conversion::new(1.0, UpAxis::Z),
        ] {
            for share in [0.001, 0.0003, 0.005] {
                let (c, tol, height) = run(&bvh, &conv, share);
                for bytes in [&c.glb, &c.twin] {
                    let got = measured(&bvh, bytes, &conv, height);
                    assert!(got <= tol, "{share}: {got} > {tol}");
                    assert!((got - c.max_err_normalized).abs() <= 1e-12 * tol.max(1.0));
                }
                assert!(
                    c.max_err_raw <= tol,
                    "three.js model {} > {tol}",
                    c.max_err_raw
                );
                assert!(
                    c.glb.len() < c.plain_bytes,
                    "compression pays: {} vs {}",
                    c.glb.len(),
                    c.plain_bytes
                );
                let (json_bytes, _) = meshopt::read_glb(&c.glb).unwrap();
                let doc: Value = serde_json::from_slice(json_bytes).unwrap();
                assert_eq!(doc["extensionsRequired"][0], meshopt::EXT);
            }
        }
    }

    #[test]
    fn rotations_lowered_output_by_output_stay_within_the_bound_and_shrink_the_file() {
        let bvh = clip();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let height = skeleton::height(&bvh);
        let mut lowered_somewhere = false;
        for share in [0.001, 0.0003] {
            let tol = share * height * conv.scale;
            let plain = Search {
                refine_rotations: false,
                ..Search::default()
            };
            let a = meshopt_within(&bvh, &conv, height, "t", tol, &plain).unwrap();
            let b = meshopt_within(&bvh, &conv, height, "t", tol, &Search::default()).unwrap();
            assert!(
                b.glb.len() <= a.glb.len(),
                "{} > {}",
                b.glb.len(),
                a.glb.len()
            );
            let (json_bytes, _) = meshopt::read_glb(&a.glb).unwrap();
            let root = json::Root::from_slice(json_bytes).unwrap();
            if refined(&b.choice.options) > 0 {
                lowered_somewhere = true;
                assert!(b.glb.len() < a.glb.len());
                assert_eq!(refined(&a.choice.options), 0);
                // each listed output has fewer bits than the search's setting gives it
                let base = meshopt::rotation_bits(
                    &root,
                    &meshopt::Options {
                        rotation_accessor_bits: Vec::new(),
                        ..b.choice.options.clone()
                    },
                );
                let top = b.choice.options.rotation_bits.unwrap();
                for (k, &bits) in b.choice.options.rotation_accessor_bits.iter().enumerate() {
                    if bits != 0 {
                        assert!(bits < base.get(k).copied().unwrap_or(top), "accessor {k}");
                    }
                }
            }
            // the file as written, measured from its bytes, under both models
            for bytes in [&b.glb, &b.twin] {
                assert!(measured(&bvh, bytes, &conv, height) <= tol);
            }
            assert!(b.max_err_raw <= tol);
        }
        assert!(lowered_somewhere, "no rotation was lowered on the clip");
    }

    #[test]
    fn the_same_input_gives_the_same_bytes() {
        let bvh = clip();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let (a, _, _) = run(&bvh, &conv, 0.001);
        let (b, _, _) = run(&bvh, &conv, 0.001);
        assert!(a.glb == b.glb && a.twin == b.twin);
        assert_eq!(a.choice, b.choice);
    }

    #[test]
    fn an_unreachable_bound_is_an_error() {
        let bvh = clip();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let height = skeleton::height(&bvh);
        let search = Search {
            shares: vec![0.9],
            ..Search::default()
        };
        let r = meshopt_within(&bvh, &conv, height, "t", 1e-9, &search);
        assert!(matches!(r, Err(Error::Compress(_))), "{r:?}");
        let r = meshopt_within(&bvh, &conv, height, "t", -1.0, &search);
        assert!(matches!(r, Err(Error::Settings(_))));
    }
}

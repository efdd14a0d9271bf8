//! Error-bounded key selection (`--keys bounded --tolerance T`): per-track key times, int16
//! rotations, and a guarantee on the played-back world positions.
//!
//! Guarantee: the largest world-space distance, over every joint and End Site at every original
//! frame, between the BVH forward kinematics and the written file as a LINEAR glTF sampler plays
//! it (float32 times, decoded int16 rotations, shortest-path slerp; with and without
//! renormalization, see [`crate::playback`]) is at most the tolerance. It is checked here by an
//! exact f64 forward kinematics over the stored values before a model is returned.
//!
//! Method (joints fitted top-down, parents before children, each against what its ancestors'
//! *played* tracks already do):
//! 1. *compensated targets*: a joint's translation target is where the source puts the joint,
//!    seen from the parent's played transform; its rotation target is the local rotation that puts
//!    the points it places (its descendants up to the next joint with an animated rotation, End
//!    Sites included) where the source has them, from its played position (least squares, two
//!    Gauss-Newton steps from the source rotation). Capture jitter that cancels between a parent
//!    and a child in world space (CMU hips vs thighs) thus vanishes from the child's target;
//! 2. the error a fit checks is exact: the distance of each placed point from its source position
//!    given the played ancestors. A point may be off by `min(cap, residual + budget)`, `residual`
//!    what the ideal target leaves (bone-direction errors inherited from above), and a lookahead
//!    keeps a placed joint's distance to its own points within `LOOKAHEAD` of the cap, so the
//!    joint's own fit can still reach them;
//! 3. keys by a greedy forward fit with *free key values*: from a fixed key, the next key is the
//!    farthest frame (exponential then binary search) for which the least-squares line through the
//!    targets in the tangent space of the previous key (slerp from a key is a straight line there),
//!    quantized to int16 before it is checked, keeps every frame in between within its allowance
//!    (searched on estimates, the end found then keyed and checked exactly).
//!    With [`KeySearch::Wide`] (`--effort best`, the default) the keys come from a
//!    search over frames instead: each frame extends one of the partial key sets ending there,
//!    of those with the fewest keys the one from whose last key the next segment reaches
//!    farthest, to the ends up to four frames before its farthest one, each with its
//!    least-squares value and that value moved along each tangent axis both ways (on capture
//!    jitter the value a key leaves the next segment matters more than how far its own segment
//!    reaches); [`KeySearch::Narrow`] (`--effort balanced`) scores two sets, ends a segment at its
//!    farthest end and the frame before it, and tries the least-squares values only. The search
//!    runs on estimates; its keys are then rounded and checked exactly (these fits live in
//!    `bounded/search.rs`);
//! 4. the full check: an f64 forward kinematics of the stored values under both runtime models.
//!    Where a point is over the bound, the allowances of every fit above it are halved at that
//!    frame and its neighbours, and everything is refit (two or three rounds on the corpus).
//!
//! Tracks that fit one constant value become the node's static transform; tracks that never move
//! are not written. Static translations are written at a decimal step of a thousandth of the
//! tolerance, and static rotations with three components at the coarsest decimal step that moves
//! the farthest point they turn by a hundredth of it (the fourth from unit length), which the
//! full check measures with the rest of the motion. Identical key-time
//! sets share one accessor, and sets are merged where one accessor fewer saves more JSON than
//! the added keys cost (the merged tracks are checked again; the meshopt search also merges them
//! at a compressed file's key costs, [`Options::compressed_sharing`]).
//! Small clips (up to 100,000 joint-frames) are fitted again keying a rotation from the source's
//! own local rotations wherever that needs fewer keys than its compensated fit (their misses left
//! to the repair rounds), and when searching also looking ahead and greedily (each key picked by
//! how far the next segment reaches, or each segment as far as it can), both ways: six fits; the
//! smallest file is kept.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use glam::{DQuat, DVec3};
use rayon::prelude::*;

use crate::animation::{self, key_time, Clip, Model, Property, RotationEncoding, Track};
use crate::contacts::Contact;
use crate::effectors::Effector;
use crate::playback::{self, quantize, QKey};
use crate::units::Conversion;
use bvh2gltf_bvh::fk::local_transform_at;
use bvh2gltf_bvh::Bvh;
use bvh2gltf_core::tree;
use bvh2gltf_runtime::extras::{AnimationExtras, IkChainExtra};
use bvh2gltf_runtime::KeyPairSlerp;

mod search;
use search::{dirty_counts, greedy, key_track, Curve, Keying, Replay, Step, Times, Width};

/// A position tolerance: a length in output units or a share of the skeleton height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tolerance {
    /// A length in output (glTF) units: metres when the output is in metres.
    Length(f64),
    /// A fraction of the skeleton height (0.001 for `0.1%`).
    HeightShare(f64),
}

impl Default for Tolerance {
    fn default() -> Tolerance {
        Tolerance::HeightShare(0.001)
    }
}

impl Tolerance {
    /// The tolerance in output units for a skeleton height (BVH units) and output scale.
    pub fn output_units(self, height: f64, scale: f64) -> f64 {
        match self {
            Tolerance::Length(l) => l,
            Tolerance::HeightShare(f) => f * height * scale,
        }
    }
}

impl std::str::FromStr for Tolerance {
    type Err = String;
    /// `0.1%` (of skeleton height), `2mm`, `0.5cm`, `0.004m` (output units read as metres).
    fn from_str(s: &str) -> Result<Tolerance, String> {
        let t = s.trim();
        let (num, unit) = match t.find(|c: char| c.is_ascii_alphabetic() || c == '%') {
            Some(k) => t.split_at(k),
            None => (t, ""),
        };
        const FORMS: &str =
            "a positive share of the skeleton height (0.1%) or length in output units (2mm, 0.5cm, 0.004m)";
        let v: f64 = num
            .trim()
            .parse()
            .map_err(|_| format!("tolerance `{s}` is not {FORMS}"))?;
        if !(v.is_finite() && v > 0.0) {
            return Err(format!("tolerance `{s}` is not {FORMS}"));
        }
        match unit.trim().to_ascii_lowercase().as_str() {
            "%" => Ok(Tolerance::HeightShare(v / 100.0)),
            "mm" => Ok(Tolerance::Length(v / 1000.0)),
            "cm" => Ok(Tolerance::Length(v / 100.0)),
            "m" => Ok(Tolerance::Length(v)),
            _ => Err(format!("tolerance `{s}` is not {FORMS}")),
        }
    }
}

impl<'de> serde::Deserialize<'de> for Tolerance {
    /// The text form (`"0.1%"`, `"2mm"`), as [`std::str::FromStr`] reads it.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = <String as serde::Deserialize>::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

impl std::fmt::Display for Tolerance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Tolerance::Length(l) => write!(f, "{}m", short(*l)),
            Tolerance::HeightShare(x) => write!(f, "{}%", short(x * 100.0)),
        }
    }
}

/// A number with at most 12 significant digits and no trailing zeros (`0.03`, not
/// `0.030000000000000002`).
fn short(v: f64) -> String {
    let t = format!(
        "{:.*}",
        (11 - v.abs().log10().floor().max(-300.0) as i32).clamp(0, 300) as usize,
        v
    );
    let t = if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    };
    t
}

/// The share of the tolerance [`build`] holds back by default (1 %): for what the models cannot
/// see, such as a player's float32 arithmetic (three.js played louise's right wrist 3.8 um, 0.75 %
/// of a 0.03 % bound, beyond our raw model once the fits kept closer to the bound; 0.5 % was
/// held back before).
pub const DEFAULT_MARGIN: f64 = 0.01;

/// Inputs of [`build`] besides the BVH.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// The bound in output units (world-space distance).
    pub tolerance: f64,
    /// Frames every animated track must keep (for example feature points); may be empty.
    pub seed: Vec<usize>,
    /// Share of the tolerance held back for what the models cannot see (0.01 = 1 %).
    pub margin: f64,
    /// Effectors to give IK targets: top-level nodes keyed at times of their own with the
    /// effector's world pose (within [`TARGET_SHARE`] of the bound); the bound itself holds under
    /// the sampler alone.
    pub ik: Vec<Effector>,
    /// Contacts of those effectors: their targets stand still through each one.
    pub contacts: Vec<Contact>,
    /// Also fit each rotation to the source's own local rotations in the first fit, taking
    /// that where it needs fewer keys and passes every frame: a few % fewer keys on some clips,
    /// at about twice the rotation fits' time (the meshopt search, which runs several fits and
    /// whose filter bits can step on a few keys, sets it).
    pub own_rotations: bool,
    /// How each track's keys are searched for.
    pub key_search: KeySearch,
    /// The decimal step static translations are written at ([`translation_quantum`]); `None`:
    /// that of this fit's own tolerance. The meshopt search gives every share's fit the step of
    /// the whole tolerance, so the clips of a joined file share one rest pose.
    pub translation_step: Option<f64>,
    /// On a small clip, also run the plainer fits and the fit trusting the source's own
    /// rotations, keeping the smallest core file (see `fit_smallest`). The meshopt search, which
    /// runs a fit per tolerance share and judges each by its compressed size, leaves it off:
    /// about 40 % less time there for 0.1-0.2 % more bytes on the corpus.
    pub plainer_fits: bool,
    /// Store each key at the first time at or after its frame on a power-of-two grid of a
    /// quarter to a half of the frame time (1/256 s at 120 fps, see [`time_grid_exponent`]; the
    /// last frame and a frame a rotation turns into by more than 60 degrees on a grid 256 times
    /// finer). The fits play each frame at its own time between keys stored there, and
    /// meshopt's exponential filter stores such times exactly as small integers (the meshopt
    /// search sets it; on CMU 01_01 at 0.1 %, 8.7 bits per key time where 12.4 were at the
    /// frames' own times).
    pub time_grid: bool,
    /// Also share the key times as a compressed file prices a key (1 byte a time, 3 a rotation
    /// key, 5 a translation key, where core glTF's are 4, 8 and 12), and return that file as
    /// [`Outcome::compressed_sharing`] where it shares them otherwise (the meshopt search sets it
    /// and keeps the smaller compressed file).
    pub compressed_sharing: bool,
}

/// The turn of a rotation into a frame (in radians: 60 degrees) above which the frame's key is
/// stored on the finer grid of [`GRID_FINE_BITS`]: a key up to half a frame after its frame
/// carries the turn into it up to 1.5 times on when the fit plays the frame from the key before,
/// and on a large turn that is far from the motion (slerp's shortest path breaks at 180
/// degrees). Such turns are rare in capture (a T-pose first frame, a wrapped thumb): one frame
/// of CMU 01_01 (its first after the T-pose), 37 of 01_03's 4,511.
const GRID_FINE_TURN: f64 = 60.0 * std::f64::consts::PI / 180.0;

/// How many times finer, in powers of two, the grid of the keys after a large turn
/// ([`GRID_FINE_TURN`]) and of the last frame is: such a key is at most 1/256 of the grid after
/// its frame. The meshopt encoder stores every key time with the finer grid's one exponent, so
/// a key on the coarse grid is an integer with a zero low byte, and the codec's byte deltas
/// pack those as if the fine keys were not there. A clip whose times the finer grid cannot hold
/// in 2^23 steps (over 128 s at 120 fps) keeps every key on the coarse grid.
const GRID_FINE_BITS: i32 = 8;

/// The exponent `e` of the time grid `2^e` of [`Options::time_grid`]: half of the frame time or
/// less, more than a quarter. `None` for a frame time that is not a positive finite number.
pub fn time_grid_exponent(frame_time: f64) -> Option<i32> {
    (frame_time.is_finite() && frame_time > 0.0).then(|| frame_time.log2().floor() as i32 - 1)
}

/// How a bounded fit searches for each track's keys (measured on the longest corpus clip, CMU
/// 01_03 at 0.1 %, docs/BENCHMARKS.md fifteenth pass: the whole conversion about 3.6, 4.5 and
/// 14 times the default keys' time; over the corpus 12 % and 4 % more core bytes than `Wide`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum KeySearch {
    /// Each segment reaches as far as it can (`--effort fast`).
    Greedy,
    /// A search over frames extending, at each frame, the farther-reaching of two scored partial
    /// key sets to its next segment's end and the frame before it (`--effort balanced`).
    Narrow,
    /// The same search scoring more sets, ending segments up to four frames back, with moved
    /// key values too (`--effort best`).
    #[default]
    Wide,
}

impl KeySearch {
    /// How the fits key a track.
    fn keying(self) -> Keying {
        match self {
            KeySearch::Greedy => Keying::Greedy,
            KeySearch::Narrow => Keying::Frames(Width::NARROW),
            KeySearch::Wide => Keying::Frames(Width::WIDE),
        }
    }
}

/// Whether and how a fit also keys a rotation from the source's own local rotations (which may
/// need far fewer keys than the compensated targets where the ancestors' error leaves room: a
/// held pose under a moving arm).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum OwnFit {
    /// Not fitted (the default first fit: on the corpus it won 27 keys of 1,826 at best and
    /// doubled the rotation fits' cost).
    Skip,
    /// Fitted, taken where it needs fewer keys and passes every frame.
    Checked,
    /// Fitted, taken wherever it needs fewer keys, its misses left to the repair rounds (a
    /// small clip's second fit, see [`fit_smallest`]).
    Trusted,
}

/// How the fits of a round key their tracks.
#[derive(Clone, Copy, Debug)]
struct Fitting {
    /// Whether a rotation is also keyed from the source's own local rotations.
    own: OwnFit,
    /// How the keys are picked.
    keying: Keying,
}

/// Figures of a bounded fit.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    /// Whether keys were moved off their frames onto the time grid ([`Options::time_grid`]).
    pub on_time_grid: bool,
    /// Keys over all written tracks.
    pub keys: usize,
    /// Rotation keys.
    pub rotation_keys: usize,
    /// Translation keys.
    pub translation_keys: usize,
    /// Written tracks.
    pub tracks: usize,
    /// Animated tracks folded into a static node transform.
    pub folded: usize,
    /// Distinct key-time sets.
    pub time_sets: usize,
    /// Share of the tolerance each fit started with (1: the whole bound).
    pub budget_scale: f64,
    /// Unused (kept at 1): fits are exact per point, not split along chains.
    pub chain_tracks: usize,
    /// Largest error, output units, spec sampler (normalized slerp).
    pub max_err_normalized: f64,
    /// Largest error, output units, three.js-style raw slerp.
    pub max_err_raw: f64,
    /// Fit rounds (full refits after local repairs).
    pub fits: usize,
    /// Joints whose barely moving rotation was folded into a constant before fitting.
    pub prefolded: usize,
    /// Keys of the IK targets' tracks (included in `keys`).
    pub ik_target_keys: usize,
}

/// A bounded fit: the model to write, the union of key frames, and figures.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The scene model (int16 rotations, per-track key times).
    pub model: Model,
    /// Sorted union of all key frames.
    pub key_frames: Vec<usize>,
    /// Figures.
    pub stats: Stats,
    /// The same fit with its key times shared as a compressed file prices them, where that
    /// shares them otherwise ([`Options::compressed_sharing`]); checked like the model.
    pub compressed_sharing: Option<Box<Outcome>>,
}

/// The source motion in glTF space.
#[derive(Clone)]
struct Source {
    n: usize,
    frames: usize,
    /// Each frame's own time (where the error is measured).
    times: Vec<f32>,
    /// The time a key at each frame is stored at (see [`Options::time_grid`]).
    key_times: Vec<f32>,
    /// The decimal step static translations are rounded to ([`translation_quantum`]; 0: none).
    quantum: f64,
    /// `[joint][frame]` unit local rotations, hemisphere-continuous.
    rot: Vec<Vec<DQuat>>,
    /// `[frame * n + joint]` world rotations.
    wrot: Vec<DQuat>,
    /// `[frame * n + joint]` world positions.
    world: Vec<DVec3>,
    parent: Vec<Option<usize>>,
    /// Points a joint's rotation places: descendants reached through joints without an animated
    /// rotation (the first joint with one, and End Sites, end a path).
    ctrl: Vec<Vec<usize>>,
    rot_anim: Vec<bool>,
    pos_anim: Vec<bool>,
    children: Vec<Vec<usize>>,
}

/// Per joint, the points its rotation places: descendants reached through joints without an
/// animated rotation (the first joint with one, and End Sites, end a path).
fn placed(children: &[Vec<usize>], rot_anim: &[bool]) -> Vec<Vec<usize>> {
    let mut ctrl = vec![Vec::new(); children.len()];
    for (j, c) in ctrl.iter_mut().enumerate() {
        let mut stack: Vec<usize> = children[j].iter().rev().copied().collect();
        while let Some(d) = stack.pop() {
            c.push(d);
            if !rot_anim[d] {
                stack.extend(children[d].iter().rev());
            }
        }
    }
    ctrl
}

impl Source {
    /// Folds joints whose rotation barely moves into a constant (their mean), when the points
    /// below them, with every folded joint on the way constant too, stay within `limit` of the
    /// source with the ancestors exact; their parents' fits then place those points directly.
    /// Returns the joints to fold and their constants ([`Source::folded`] applies them).
    fn prefold(&self, limit: f64) -> Vec<(usize, [f32; 4])> {
        let n = self.n;
        let reach = self.reach();
        let mut acc = vec![0.0f64; n];
        let mut folded = Vec::new();
        for j in (0..n).rev() {
            let below = self.children[j].iter().fold(0.0f64, |a, &c| a.max(acc[c]));
            if !self.rot_anim[j] {
                acc[j] = below;
                continue;
            }
            let mean = self.rot[j]
                .iter()
                .fold(DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0), |a, &q| a + q);
            let c = static_rotation(mean, reach[j], ROTATION_ROUNDING * self.quantum);
            let cq = dq(c).normalize();
            if !cq.is_finite() {
                continue;
            }
            let angle = self.rot[j]
                .iter()
                .fold(0.0f64, |a, q| a.max(cq.angle_between(*q)));
            let dev = angle * reach[j] + below;
            if dev <= limit {
                acc[j] = dev;
                folded.push((j, c));
            }
        }
        folded
    }

    /// Per joint, the distance to its farthest descendant at the first frame.
    fn reach(&self) -> Vec<f64> {
        let mut reach = vec![0.0f64; self.n];
        for d in (0..self.n).rev() {
            let mut a = self.parent[d];
            while let Some(j) = a {
                let r = (self.world[d] - self.world[j]).length();
                reach[j] = reach[j].max(r);
                a = self.parent[j];
            }
        }
        reach
    }

    /// The source with the given joints' rotations taken as not animated (their points then
    /// belong to the nearest animated ancestor).
    fn folded(&self, joints: &[(usize, [f32; 4])]) -> Source {
        let mut s = self.clone();
        for &(j, _) in joints {
            s.rot_anim[j] = false;
        }
        s.ctrl = placed(&s.children, &s.rot_anim);
        s
    }
}

/// One frame of a [`Source`], per joint: the unit local rotation and the local translation in
/// glTF space, the world position and the unit world rotation.
type FrameRow = Vec<(DQuat, DVec3, DVec3, DQuat)>;

/// The [`FrameRow`] of a frame whose BVH-space local transforms are `local(joint)`.
fn frame_row(
    bvh: &Bvh,
    conv: &Conversion,
    local: impl Fn(usize) -> bvh2gltf_core::Transform,
    wt: &mut Vec<bvh2gltf_core::Transform>,
) -> FrameRow {
    wt.clear();
    (0..bvh.joints.len())
        .map(|j| {
            let l = animation::to_gltf(bvh, conv, j, &local(j));
            let t = match bvh.joints[j].parent {
                Some(p) => wt[p].compose(&l),
                None => l,
            };
            wt.push(t);
            (
                l.rotation.normalize(),
                l.translation,
                t.translation,
                t.rotation.normalize(),
            )
        })
        .collect()
}

impl Source {
    /// Where keys are stored and the error is measured.
    fn times(&self) -> Times<'_> {
        Times {
            key: &self.key_times,
            at: &self.times,
        }
    }

    /// Keys stored on the time grid of [`time_grid_exponent`], each at the first grid time at or
    /// after its frame; those of the last frame and of frames a rotation turns into by more than
    /// [`GRID_FINE_TURN`] on a finer grid ([`GRID_FINE_BITS`]; see [`Options::time_grid`]).
    /// Whether that moved any key off its frame; unchanged where that would not keep every
    /// frame's key before the next frame.
    fn on_time_grid(&mut self, frame_time: f64) -> bool {
        let Some(e) = time_grid_exponent(frame_time) else {
            return false;
        };
        let n = self.times.len();
        let mut fine = vec![false; n];
        for r in &self.rot {
            for (i, w) in r.windows(2).enumerate() {
                if 2.0 * w[0].dot(w[1]).abs().min(1.0).acos() > GRID_FINE_TURN {
                    fine[i + 1] = true;
                }
            }
        }
        // the last frame too: the clip then ends at its last frame, as it does at the frames'
        // own times (a loop keeps its length)
        if let Some(last) = fine.last_mut() {
            *last = true;
        }
        // the finer grid 256 times finer (a byte lower in the stored integers); none (the
        // coarse grid for all) where the clip's key times would not all stay below 2^23 steps
        // of it (over 128 s at 120 fps): a grid only a few bits finer costs each byte's delta
        let end = self.times.last().map_or(0.0, |&t| t as f64) + (e as f64).exp2();
        let low = (end.max(f64::MIN_POSITIVE).log2().floor() - 22.0) as i32;
        let fine_e = if e - GRID_FINE_BITS >= low {
            e - GRID_FINE_BITS
        } else {
            e
        };
        let snap = |t: f32, g: f64| ((t as f64 / g).ceil() * g) as f32;
        let (coarse, finer) = ((e as f64).exp2(), (fine_e as f64).exp2());
        let snapped: Vec<f32> = (0..n)
            .map(|i| snap(self.times[i], if fine[i] { finer } else { coarse }))
            .collect();
        let fits = (0..n)
            .all(|i| snapped[i] >= self.times[i] && (i + 1 == n || snapped[i] < self.times[i + 1]));
        let moved = fits && snapped != self.times;
        if moved {
            self.key_times = snapped;
        }
        moved
    }

    /// The source motion of `bvh` in glTF space.
    fn new(bvh: &Bvh, conv: &Conversion) -> Source {
        // every frame's local and world transforms, on all cores
        let rows: Vec<FrameRow> = (0..bvh.frames)
            .into_par_iter()
            .with_min_len(64)
            .map_init(Vec::new, |wt, i| {
                frame_row(bvh, conv, |j| local_transform_at(bvh, j, i), wt)
            })
            .collect();
        Source::from_rows(bvh, rows)
    }

    /// The source motion of a prepared clip; when its world positions (the measurement's
    /// reference, [`crate::clip::Source::poses`]) are to be held and are not computed yet, they
    /// are computed in the same pass, from the same local transforms.
    fn of_clip(clip: &crate::clip::Source, conv: &Conversion) -> Source {
        let bvh: &Bvh = &clip.bvh;
        if bvh2gltf_bvh::fk::Poses::fit(bvh) {
            let rows = clip.poses_with(|_, locals| {
                frame_row(
                    bvh,
                    conv,
                    |j| locals[j],
                    &mut Vec::with_capacity(locals.len()),
                )
            });
            if let Some(rows) = rows {
                return Source::from_rows(bvh, rows);
            }
        }
        Source::new(bvh, conv)
    }

    /// The source from every frame's [`FrameRow`].
    fn from_rows(bvh: &Bvh, rows: Vec<FrameRow>) -> Source {
        let n = bvh.joints.len();
        let frames = bvh.frames;
        // `[frame * n + joint]`, and per joint the local rotations kept in one hemisphere from
        // frame to frame: each written on all cores straight from the rows
        let flat = |k: usize| &rows[k / n][k % n];
        let (mut world, mut wrot) = (Vec::new(), Vec::new());
        (0..frames * n)
            .into_par_iter()
            .map(|k| flat(k).2)
            .collect_into_vec(&mut world);
        (0..frames * n)
            .into_par_iter()
            .map(|k| flat(k).3)
            .collect_into_vec(&mut wrot);
        // (a joint's local translations are only looked at: whether they move)
        let (rot, pos_anim): (Vec<Vec<DQuat>>, Vec<bool>) = (0..n)
            .into_par_iter()
            .map(|j| {
                let mut r: Vec<DQuat> = Vec::with_capacity(frames);
                for row in &rows {
                    let mut q = row[j].0;
                    if let Some(&p) = r.last() {
                        if q.dot(p) < 0.0 {
                            q = -q;
                        }
                    }
                    r.push(q);
                }
                let moves = bvh.joints[j].has_position()
                    && rows
                        .first()
                        .is_some_and(|first| rows.iter().any(|row| row[j].1 != first[j].1));
                (r, moves)
            })
            .unzip();
        drop(rows);
        let parent: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
        let children = bvh.child_lists();
        let rot_anim: Vec<bool> = (0..n)
            .map(|j| bvh.joints[j].has_rotation() && rot[j].iter().any(|q| *q != rot[j][0]))
            .collect();
        let ctrl = placed(&children, &rot_anim);
        let times: Vec<f32> = (0..frames).map(|i| key_time(i, bvh.frame_time)).collect();
        Source {
            n,
            frames,
            key_times: times.clone(),
            quantum: 0.0,
            times,
            rot,
            wrot,
            world,
            parent,
            ctrl,
            rot_anim,
            children,
            pos_anim,
        }
    }
}

/// Bitwise equality of float slices.
fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Bitwise equality of vector slices.
fn same_vecs(a: &[DVec3], b: &[DVec3]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.to_array().map(f64::to_bits) == y.to_array().map(f64::to_bits))
}

/// Bitwise equality of two quaternions.
fn same_quat(a: DQuat, b: DQuat) -> bool {
    a.to_array().map(f64::to_bits) == b.to_array().map(f64::to_bits)
}

/// A rotation track against compensated targets: the error at frame `i` of a played local
/// rotation `P` is `max_d |P o_d - r_d|` over the joint's placed points (`o_d` the point in the
/// joint's source frame, `r_d` where it must land, in the parent's played frame).
struct RotCurve {
    target: Vec<DQuat>,
    points: usize,
    o: Vec<DVec3>,
    r: Vec<DVec3>,
    /// Allowed error per frame and point: `min(cap, residual + budget)`.
    allow: Vec<f64>,
    /// Lookahead pairs (point index `d` of a placed joint, one of that joint's own points):
    /// the distance from the played joint to the point must stay near the bone length, or the
    /// joint's own fit cannot reach it.
    look: Vec<usize>,
    /// Per frame and pair: where the pair's point must land (parent's played frame).
    look_q: Vec<DVec3>,
    /// Per frame and pair: bone length from the placed joint to the point.
    look_len: Vec<f64>,
    /// Per frame and pair: allowed length mismatch.
    look_allow: Vec<f64>,
}

impl RotCurve {
    /// Largest excess of a point's error over what it is allowed at frame `i` (<= 0 passes).
    fn err_of(&self, i: usize, p: DQuat) -> f64 {
        let k = self.points;
        let mut worst = f64::NEG_INFINITY;
        for d in 0..k {
            let e = (p * self.o[i * k + d] - self.r[i * k + d]).length();
            worst = worst.max(e - self.allow[i * k + d]);
        }
        let m = self.look.len();
        for (x, &d) in self.look.iter().enumerate() {
            let c = p * self.o[i * k + d];
            let lr = ((self.look_q[i * m + x] - c).length() - self.look_len[i * m + x]).abs();
            worst = worst.max(lr - self.look_allow[i * m + x]);
        }
        worst
    }

    /// Whether `err_of(i, p) <= 0` for a unit `p` (up to rounding at the boundary: the rotation
    /// as a matrix, squared distances; a negative allowance fails), stopping at the first point
    /// over.
    fn within(&self, i: usize, p: DQuat) -> bool {
        let k = self.points;
        let (o, r) = (&self.o[i * k..(i + 1) * k], &self.r[i * k..(i + 1) * k]);
        let allow = &self.allow[i * k..(i + 1) * k];
        // the rotation as a matrix once for all the points; squared distances (a negative
        // allowance fails; `e > a` is false for a NaN error, which err_of's max ignores too)
        let rot = glam::DMat3::from_quat(p);
        if (0..k).any(|d| {
            let a = allow[d];
            a < 0.0 || (rot * o[d] - r[d]).length_squared() > a * a
        }) {
            return false;
        }
        let m = self.look.len();
        !self.look.iter().enumerate().any(|(x, &d)| {
            let c = rot * o[d];
            let lr = ((self.look_q[i * m + x] - c).length() - self.look_len[i * m + x]).abs();
            lr > self.look_allow[i * m + x]
        })
    }
}

/// Largest distance (as unit 4-vectors) between a unit rotation and its int16 key normalized,
/// with a margin: the nearest rounding is within 9.3e-5 and [`quantize`] keeps a key of no more
/// cost, so within half of the nearest one's (each component off by at most half a step, 1/65534,
/// plus float32 decoding).
const QUANTIZED_CHORD: f64 = 1.5e-4;

/// Rotation vector of a unit quaternion (shortest way).
fn log_q(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-12 {
        return 2.0 * v;
    }
    v * (2.0 * s.atan2(q.w) / s)
}

/// [`log_q`] for estimates: where the angle is small (under 2 atan(0.1)), the first two terms of
/// its series, without trigonometry.
fn log_q_estimate(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let iw = 1.0 / q.w;
    let x2 = v.length_squared() * (iw * iw);
    if x2.is_nan() || x2 >= 0.01 {
        return log_q(q);
    }
    // 2 atan(x) / x * v / w with atan(x) = x - x^3 / 3 + ..., x = |v| / w
    v * (2.0 * iw * (1.0 - x2 * (1.0 / 3.0)))
}

/// The int16 key of a target rotation, in the hemisphere of the key before ([`Curve::pin`]).
fn pin_rotation(target: DQuat, near: Option<&QKey>) -> QKey {
    quantize(target, near.map(|k| k.value))
}

/// The rotation vector from a key to a target rotation ([`Curve::tangent`]).
fn rotation_tangent(base: &QKey, target: DQuat) -> DVec3 {
    log_q(base.value.normalize().conjugate() * target)
}

impl RotCurve {
    /// The [`Replay`] dirty counts of this curve against the `old` one of an earlier round:
    /// the values a fit reads at each frame, the target rotations included only when
    /// `with_target` (the fit to the source's own rotations reads other targets, the same every
    /// round).
    fn dirty_against(&self, old: &RotCurve, with_target: bool) -> Vec<usize> {
        let f = self.target.len();
        if self.points != old.points || self.look != old.look || f != old.target.len() {
            return dirty_counts(f, |_| false);
        }
        dirty_counts(f, |i| {
            (!with_target || same_quat(self.target[i], old.target[i]))
                && self.same_values_at(old, i)
        })
    }

    /// Whether the points, allowances and lookahead values at frame `i` are those of `old`
    /// (same layout), bit for bit.
    fn same_values_at(&self, old: &RotCurve, i: usize) -> bool {
        let (k, m) = (self.points, self.look.len());
        let (pk, pm) = (i * k..(i + 1) * k, i * m..(i + 1) * m);
        same_vecs(&self.o[pk.clone()], &old.o[pk.clone()])
            && same_vecs(&self.r[pk.clone()], &old.r[pk.clone()])
            && same_bits(&self.allow[pk.clone()], &old.allow[pk])
            && same_vecs(&self.look_q[pm.clone()], &old.look_q[pm.clone()])
            && same_bits(&self.look_len[pm.clone()], &old.look_len[pm.clone()])
            && same_bits(&self.look_allow[pm.clone()], &old.look_allow[pm])
    }
}

/// A rotation curve as the greedy fitter keys it, toward `target`: the curve's own compensated
/// targets ([`RotCurve::track`]) or other ones (the source's own rotations), every allowance as
/// the curve's.
struct RotTrack<'a> {
    curve: &'a RotCurve,
    target: &'a [DQuat],
}

impl RotCurve {
    /// The curve keyed toward its own compensated targets.
    fn track(&self) -> RotTrack<'_> {
        RotTrack {
            curve: self,
            target: &self.target,
        }
    }
}

/// The rotation a key `base` moved by the rotation vector `y` stands for, before quantization.
fn rotation_step(base: &QKey, y: DVec3) -> DQuat {
    base.value.normalize() * DQuat::from_scaled_axis(y)
}

/// [`rotation_step`] for estimates ([`small_rotation`]).
fn rotation_step_estimate(base: &QKey, y: DVec3) -> DQuat {
    base.value.normalize() * small_rotation(y)
}

/// `DQuat::from_scaled_axis(y)`, where the half angle is small (under 0.1) by the series of its
/// sine and cosine to the sixth power (off by under 1e-12), without trigonometry.
fn small_rotation(y: DVec3) -> DQuat {
    let h2 = 0.25 * y.length_squared();
    if h2.is_nan() || h2 >= 0.01 {
        return DQuat::from_scaled_axis(y);
    }
    // sin(h) / h and cos(h), h the half angle (Horner's scheme, no division)
    let s = 1.0 + h2 * (-1.0 / 6.0 + h2 * (1.0 / 120.0 - h2 * (1.0 / 5040.0)));
    let c = 1.0 + h2 * (-0.5 + h2 * (1.0 / 24.0 - h2 * (1.0 / 720.0)));
    let v = y * (0.5 * s);
    DQuat::from_xyzw(v.x, v.y, v.z, c)
}

impl Curve for RotTrack<'_> {
    type K = QKey;
    fn pin(&self, i: usize, near: Option<&QKey>) -> QKey {
        pin_rotation(self.target[i], near)
    }
    fn tangent(&self, base: &QKey, i: usize) -> DVec3 {
        rotation_tangent(base, self.target[i])
    }
    fn tangent_estimate(&self, base: &QKey, i: usize) -> DVec3 {
        log_q_estimate(base.value.normalize().conjugate() * self.target[i])
    }
    fn tangents(
        &self,
        base: &QKey,
        frames: std::ops::Range<usize>,
        exact: bool,
        out: &mut Vec<DVec3>,
    ) {
        // (the key normalized once: the same bits as tangent and tangent_estimate)
        let inv = base.value.normalize().conjugate();
        let targets = &self.target[frames];
        if exact {
            out.extend(targets.iter().map(|&t| log_q(inv * t)));
        } else {
            out.extend(targets.iter().map(|&t| log_q_estimate(inv * t)));
        }
    }
    fn retract(&self, base: &QKey, y: DVec3) -> QKey {
        quantize(rotation_step(base, y), Some(base.value))
    }
    fn retract_unless_over(&self, base: &QKey, y: DVec3, end: Option<usize>) -> Option<QKey> {
        let b = rotation_step(base, y);
        if let Some(i) = end {
            // the quantized key, normalized, is within QUANTIZED_CHORD of `b` normalized, which
            // moves a point at distance `reach` by at most twice that
            let q = b.normalize();
            if q.is_finite() {
                let c = self.curve;
                let k = c.points;
                let reach = c.o[i * k..(i + 1) * k]
                    .iter()
                    .fold(0.0f64, |m, o| m.max(o.length()));
                if c.err_of(i, q) > 2.0 * QUANTIZED_CHORD * reach + 1e-12 {
                    return None;
                }
            }
        }
        Some(quantize(b, Some(base.value)))
    }
    /// The first key, and the slerp to the second (`None`: the normalized lerp to it).
    type Seg = (DQuat, Option<playback::SlerpNorm>, DQuat);
    fn segment(&self, a: &QKey, b: &QKey) -> Self::Seg {
        (
            a.value,
            Some(playback::SlerpNorm::new(a.value, b.value)),
            b.value,
        )
    }
    fn segment_estimate(&self, a: &QKey, b: &QKey) -> Self::Seg {
        let b = if a.value.dot(b.value) < 0.0 {
            -b.value
        } else {
            b.value
        };
        (a.value, None, b)
    }
    fn err_at(&self, (a, seg, b): &Self::Seg, u: f64, i: usize) -> f64 {
        let q = match seg {
            Some(s) => s.at(*a, u),
            None => (*a + (*b - *a) * u).normalize(),
        };
        self.curve.err_of(i, q)
    }
    fn ok_at(&self, (a, seg, b): &Self::Seg, u: f64, i: usize) -> bool {
        let q = match seg {
            Some(s) => s.at(*a, u),
            None => (*a + (*b - *a) * u).normalize(),
        };
        self.curve.within(i, q)
    }
    fn same(a: &QKey, b: &QKey) -> bool {
        a.code == b.code && same_quat(a.value, b.value)
    }
    fn retract_estimate(&self, base: &QKey, y: DVec3) -> QKey {
        QKey {
            code: [0; 4],
            value: rotation_step_estimate(base, y),
        }
    }
    fn scale(&self, i: usize) -> f64 {
        let c = self.curve;
        let k = c.points;
        (0..k)
            .map(|d| c.allow[i * k + d] / c.o[i * k + d].length().max(1e-9))
            .fold(f64::INFINITY, f64::min)
            .min(0.1)
    }
}

/// A translation track against compensated targets (the joint's world position error).
struct PosCurve {
    target: Vec<DVec3>,
    /// Allowed error per frame.
    allow: Vec<f64>,
}

/// The decimal step static translations are written at: the largest power of ten at most a
/// thousandth of the fit's tolerance `target` (1e-6 m at 0.1 % of a 1.7 m body), so a
/// translation costs a few digits less in the JSON and at most half a step of error per axis,
/// which the full check measures like any other. 0 (none) for a target that is not a positive
/// finite length.
pub fn translation_quantum(target: f64) -> f64 {
    let x = target * 1e-3;
    if !(x.is_finite() && x > 0.0) {
        return 0.0;
    }
    // the exponent from log10, corrected by exact comparisons where it sits on a decade
    let mut k = x.log10().floor() as i32;
    while k > -300 && 10f64.powi(k) > x {
        k -= 1;
    }
    while k < 300 && 10f64.powi(k + 1) <= x {
        k += 1;
    }
    10f64.powi(k)
}

/// `v` rounded to a multiple of the power of ten `q` (as the float32 nearest the decimal);
/// unchanged for `q` 0, and each value where the rounding would not be finite.
fn round_to(v: [f32; 3], q: f64) -> [f32; 3] {
    if !(q.is_finite() && q > 0.0) {
        return v;
    }
    let digits = decimal_digits(q);
    v.map(|x| decimal(x as f64, q, digits).unwrap_or(x))
}

/// Decimal places of the power of ten `q`.
fn decimal_digits(q: f64) -> usize {
    (-q.log10()).round().max(0.0) as usize
}

/// `x` at the nearest multiple of the power of ten `q` (`digits` places), as the float32 nearest
/// that decimal; `None` where it would not be finite.
fn decimal(x: f64, q: f64, digits: usize) -> Option<f32> {
    let d = (x / q).round() * q;
    if !d.is_finite() {
        return None;
    }
    // the float32 nearest the decimal, through its text (the division is not exact); `-0`
    // written as `0`
    let v = format!("{d:.digits$}").parse::<f32>().ok()?;
    Some(if v == 0.0 { 0.0 } else { v })
}

/// Decimal steps a static rotation is tried at, coarsest first ([`static_rotation`]).
const ROTATION_STEPS: [f64; 4] = [1e-3, 1e-4, 1e-5, 1e-6];

/// How far, in decimal steps of static translations ([`translation_quantum`], a thousandth of
/// the tolerance), a static rotation's rounding may move the farthest point it turns: about a
/// hundredth of the tolerance.
const ROTATION_ROUNDING: f64 = 10.0;

/// The unit rotation `q` in the `w >= 0` hemisphere with all but its largest component at the
/// nearest multiple of the power of ten `step` and the largest from unit length, so that the
/// float32 quaternion is as unit as an exact one (a node's rotation must be; runtimes that do
/// not normalize would play a shorter one as a scale); `None` where the rounded components leave
/// no room or `q` is not finite.
fn round_rotation(q: DQuat, step: f64) -> Option<[f32; 4]> {
    let q = q.normalize();
    if !q.is_finite() {
        return None;
    }
    let q = if q.w < 0.0 { -q } else { q };
    let c = q.to_array();
    let big = (0..4).fold(0, |b, k| if c[k].abs() > c[b].abs() { k } else { b });
    let digits = decimal_digits(step);
    let mut out = [0.0f32; 4];
    let mut rest = 0.0f64;
    for k in (0..4).filter(|&k| k != big) {
        out[k] = decimal(c[k], step, digits)?;
        rest += (out[k] as f64) * (out[k] as f64);
    }
    if rest >= 1.0 {
        return None;
    }
    out[big] = ((1.0 - rest).sqrt() * c[big].signum()) as f32;
    Some(out)
}

/// The static rotation `q` ([`quat32`]) written at the coarsest of [`ROTATION_STEPS`] whose
/// rounding moves a point at distance `reach` from the joint by at most `limit`; `q` with every
/// digit where none does (or `limit` is 0).
fn static_rotation(q: DQuat, reach: f64, limit: f64) -> [f32; 4] {
    let exact = quat32(q);
    let e = dq(exact).normalize();
    if !(limit > 0.0 && e.is_finite()) {
        return exact;
    }
    ROTATION_STEPS
        .iter()
        .filter_map(|&s| round_rotation(q, s))
        .find(|c| dq(*c).normalize().angle_between(e) * reach <= limit)
        .unwrap_or(exact)
}

fn f32x3(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn d3(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

impl Curve for PosCurve {
    type K = [f32; 3];
    fn pin(&self, i: usize, _near: Option<&[f32; 3]>) -> [f32; 3] {
        f32x3(self.target[i])
    }
    fn tangent(&self, base: &[f32; 3], i: usize) -> DVec3 {
        self.target[i] - d3(*base)
    }
    fn retract(&self, base: &[f32; 3], y: DVec3) -> [f32; 3] {
        f32x3(d3(*base) + y)
    }
    type Seg = (DVec3, DVec3);
    fn segment(&self, a: &[f32; 3], b: &[f32; 3]) -> Self::Seg {
        (d3(*a), d3(*b))
    }
    fn err_at(&self, &(a, b): &Self::Seg, u: f64, i: usize) -> f64 {
        let p = if u == 0.0 { a } else { a + (b - a) * u };
        (p - self.target[i]).length() - self.allow[i]
    }
    fn same(a: &[f32; 3], b: &[f32; 3]) -> bool {
        a.map(f32::to_bits) == b.map(f32::to_bits)
    }
    fn scale(&self, i: usize) -> f64 {
        self.allow[i]
    }
}

impl PosCurve {
    /// The [`Replay`] dirty counts of this curve against the `old` one of an earlier round.
    fn dirty_against(&self, old: &PosCurve) -> Vec<usize> {
        let f = self.target.len();
        if f != old.target.len() {
            return dirty_counts(f, |_| false);
        }
        dirty_counts(f, |i| {
            same_vecs(&self.target[i..=i], &old.target[i..=i])
                && self.allow[i].to_bits() == old.allow[i].to_bits()
        })
    }
}

/// A fitted track.
#[derive(Clone, Debug)]
enum Plan {
    /// One constant value, folded into the node.
    StaticRot(usize, [f32; 4]),
    StaticPos(usize, [f32; 3]),
    Rot(usize, Vec<usize>, Vec<QKey>),
    Pos(usize, Vec<usize>, Vec<[f32; 3]>),
}

impl Plan {
    /// The node a plan animates or sets.
    fn node(&self) -> usize {
        match self {
            Plan::StaticRot(j, _) | Plan::StaticPos(j, _) | Plan::Rot(j, ..) | Plan::Pos(j, ..) => {
                *j
            }
        }
    }

    /// The keyed joint of a track plan.
    fn joint(&self) -> Option<usize> {
        match self {
            Plan::Rot(j, ..) | Plan::Pos(j, ..) => Some(*j),
            _ => None,
        }
    }

    /// The key frames of a track plan.
    fn frames(&self) -> &[usize] {
        match self {
            Plan::Rot(_, fr, _) | Plan::Pos(_, fr, _) => fr,
            _ => &[],
        }
    }
}

fn quat32(q: DQuat) -> [f32; 4] {
    let q = q.normalize();
    [q.x as f32, q.y as f32, q.z as f32, q.w as f32]
}

fn dq(q: [f32; 4]) -> DQuat {
    DQuat::from_xyzw(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64)
}

/// Played value at every frame of keys at `frames` (LINEAR, as the spec sampler plays them).
fn play<K: Copy, V>(
    times: Times<'_>,
    frames: &[usize],
    keys: &[K],
    mut at: impl FnMut(&K, &K, f64) -> V,
) -> Vec<V> {
    let kt: Vec<f32> = frames.iter().map(|&i| times.key[i]).collect();
    let mut cursor = playback::Cursor::default();
    times
        .at
        .iter()
        .map(|&t| {
            let (k, u) = cursor.locate(&kt, t as f64);
            let b = if u == 0.0 { k } else { k + 1 };
            at(&keys[k], &keys[b], u)
        })
        .collect()
}

/// [`play`] of rotation keys by the spec sampler ([`playback::slerp_norm`]), each slerp set up
/// once for the frames between its two keys ([`KeyPairSlerp`]): the same values bit for bit.
fn play_rot(times: Times<'_>, frames: &[usize], keys: &[QKey]) -> Vec<DQuat> {
    let kt: Vec<f32> = frames.iter().map(|&i| times.key[i]).collect();
    let mut cursor = playback::Cursor::default();
    let mut seg = KeyPairSlerp::default();
    times
        .at
        .iter()
        .map(|&t| {
            let (k, u) = cursor.locate(&kt, t as f64);
            seg.at(k, keys[k].value, || keys[k + 1].value, u)
        })
        .collect()
}

/// A keyed track's float32 key times and stored values.
type Keyed<'a, K> = Option<(Vec<f32>, &'a [K])>;

/// Played local transforms of a plan set, per joint: static values or keyed tracks.
struct Pose<'a> {
    rot_static: Vec<DQuat>,
    pos_static: Vec<DVec3>,
    rot_track: Vec<Keyed<'a, QKey>>,
    pos_track: Vec<Keyed<'a, [f32; 3]>>,
}

impl<'a> Pose<'a> {
    fn new(src: &Source, nodes: &[animation::Node], plans: &'a [Plan]) -> Pose<'a> {
        let mut p = Pose {
            rot_static: nodes.iter().map(|n| dq(n.rotation)).collect(),
            pos_static: nodes.iter().map(|n| d3(n.translation)).collect(),
            rot_track: vec![None; src.n],
            pos_track: vec![None; src.n],
        };
        let times = |fr: &[usize]| fr.iter().map(|&i| src.key_times[i]).collect::<Vec<f32>>();
        for plan in plans {
            match plan {
                Plan::StaticRot(j, q) => p.rot_static[*j] = dq(*q),
                Plan::StaticPos(j, t) => p.pos_static[*j] = d3(*t),
                Plan::Rot(j, fr, k) => p.rot_track[*j] = Some((times(fr), k.as_slice())),
                Plan::Pos(j, fr, k) => p.pos_track[*j] = Some((times(fr), k.as_slice())),
            }
        }
        p
    }

    /// Played local rotation of joint `j` at frame `i` (spec sampler, normalized slerp).
    fn local_rotation(&self, src: &Source, j: usize, i: usize) -> DQuat {
        match &self.rot_track[j] {
            None => self.rot_static[j],
            Some((times, keys)) => {
                let (k, u) = playback::locate(times, src.times[i] as f64);
                if u == 0.0 {
                    keys[k].value.normalize()
                } else {
                    playback::slerp_norm(keys[k].value, keys[k + 1].value, u)
                }
            }
        }
    }

    /// Played world rotation of joint `j` at every frame (spec sampler).
    fn world_rotations(&self, src: &Source, j: usize) -> Vec<DQuat> {
        let line = tree::ancestors(&src.parent, j);
        (0..src.frames)
            .map(|i| {
                line.iter()
                    .rev()
                    .fold(DQuat::IDENTITY, |w, &a| w * self.local_rotation(src, a, i))
                    .normalize()
            })
            .collect()
    }

    /// The full check under both runtime models: per joint the largest world error under each
    /// (normalized, raw), and every (frame, joint) pair above `limit` under either.
    fn check(&self, src: &Source, limit: f64) -> Check {
        self.check_changed(src, limit, &vec![true; src.n], None, &Check::default())
    }

    /// [`Pose::check`] of a pose that differs from the one `prev` checked only in the local
    /// transforms of the joints marked in `changed`, and (when given, and `prev` holds every
    /// frame's figures) only at the frames marked in `frames`: the other points play as before,
    /// so their figures are taken from `prev` and only the others are played again.
    fn check_changed(
        &self,
        src: &Source,
        limit: f64,
        changed: &[bool],
        frames: Option<&[bool]>,
        prev: &Check,
    ) -> Check {
        let (n, f) = (src.n, src.frames);
        let held = f.saturating_mul(n) <= Check::MAX_HELD;
        let from_prev = held && prev.errs.len() == f * n;
        // a check that holds every point's errors but has none to start from plays them all
        let all = held && !from_prev;
        // played again: a changed joint and everything below it; composed: those and the
        // joints above them (parents come before children)
        let mut again = vec![false; n];
        for j in 0..n {
            again[j] = all || changed[j] || src.parent[j].is_some_and(|p| again[p]);
        }
        let mut need = again.clone();
        for j in (0..n).rev() {
            if need[j] {
                if let Some(p) = src.parent[j] {
                    need[p] = true;
                }
            }
        }
        let frames = frames.filter(|_| from_prev);
        let list: Vec<usize> = (0..f).filter(|&i| frames.is_none_or(|m| m[i])).collect();
        if !again.contains(&true) || list.is_empty() {
            return prev.clone();
        }
        let eval = |s: &mut CheckScratch,
                    i: usize,
                    row: &mut [[f64; 2]],
                    over: &mut Vec<(usize, usize)>| {
            s.cursors.resize(n, [playback::Cursor::default(); 2]);
            s.segs.resize(n, KeyPairSlerp::default());
            for m in 0..2 {
                s.wm[m].clear();
                s.wp[m].clear();
            }
            // both models at the frame's float32 time, where its keys are unless they sit on
            // the time grid, up to half a frame later (a player that
            // samples between, e.g. at the exact f64 frame time of a clip over 512 s long,
            // sees a jump of the motion across that gap too; no key set changes that)
            let t = src.times[i] as f64;
            for (j, (cur, seg)) in s.cursors.iter_mut().zip(s.segs.iter_mut()).enumerate() {
                if !need[j] {
                    for m in 0..2 {
                        s.wm[m].push(glam::DMat3::IDENTITY);
                        s.wp[m].push(DVec3::ZERO);
                    }
                    continue;
                }
                // [normalized, raw]
                let q = match &self.rot_track[j] {
                    None => [self.rot_static[j]; 2],
                    Some((times, keys)) => {
                        let (k, u) = cur[0].locate(times, t);
                        let a = keys[k].value;
                        if u == 0.0 {
                            [a.normalize(), a]
                        } else {
                            let b = keys[k + 1].value;
                            [seg.at(k, a, || b, u), playback::slerp_raw(a, b, u)]
                        }
                    }
                };
                let tr = match &self.pos_track[j] {
                    None => self.pos_static[j],
                    Some((times, keys)) => {
                        let (k, u) = cur[1].locate(times, t);
                        let a = d3(keys[k]);
                        if u == 0.0 {
                            a
                        } else {
                            a + (d3(keys[k + 1]) - a) * u
                        }
                    }
                };
                let local = [glam::DMat3::from_quat(q[0]), playback::matrix_raw(q[1])];
                for (m, local) in local.into_iter().enumerate() {
                    let (wm, wp) = (&mut s.wm[m], &mut s.wp[m]);
                    let (mm, p) = match src.parent[j] {
                        Some(par) => (wm[par] * local, wp[par] + wm[par] * tr),
                        None => (local, tr),
                    };
                    if again[j] {
                        let e = (p - src.world[i * n + j]).length();
                        row[j][m] = e;
                        if e.is_nan() || e > limit {
                            over.push((i, j));
                        }
                    }
                    wm.push(mm);
                    wp.push(p);
                }
            }
        };
        let mut played = vec![false; f];
        for &i in &list {
            played[i] = true;
        }
        let mut over: Vec<(usize, usize)> = prev
            .over
            .iter()
            .copied()
            .filter(|&(i, j)| !(played[i] && again[j]))
            .collect();
        let mut out = if held {
            // every frame's figures, kept for the next check
            let mut errs = if from_prev {
                prev.errs.clone()
            } else {
                vec![[0.0; 2]; f * n]
            };
            let rows: Vec<FrameErrors> = list
                .par_iter()
                .with_min_len(16)
                .map_init(CheckScratch::default, |s, &i| {
                    let mut row = vec![[0.0; 2]; n];
                    let mut o = Vec::new();
                    eval(s, i, &mut row, &mut o);
                    (i, row, o)
                })
                .collect();
            for (i, row, o) in rows {
                for (j, e) in row.into_iter().enumerate() {
                    if again[j] {
                        errs[i * n + j] = e;
                    }
                }
                over.extend(o);
            }
            let mut worst = vec![[0.0f64; 2]; n];
            for (k, e) in errs.iter().enumerate() {
                worst[k % n] = max2(worst[k % n], *e);
            }
            Check { worst, over, errs }
        } else {
            // the largest per joint only (a long clip does not hold every frame's figures)
            let (worst, more) = (0..f)
                .into_par_iter()
                .fold(
                    || {
                        (
                            CheckScratch::default(),
                            vec![[0.0f64; 2]; n],
                            vec![[0.0f64; 2]; n],
                            Vec::new(),
                        )
                    },
                    |(mut s, mut row, mut worst, mut over), i| {
                        eval(&mut s, i, &mut row, &mut over);
                        for (w, e) in worst.iter_mut().zip(&row) {
                            *w = max2(*w, *e);
                        }
                        (s, row, worst, over)
                    },
                )
                .map(|(_, _, worst, over)| (worst, over))
                .reduce(
                    || (vec![[0.0f64; 2]; n], Vec::new()),
                    |(mut wa, mut oa), (wb, ob)| {
                        for (a, b) in wa.iter_mut().zip(&wb) {
                            *a = max2(*a, *b);
                        }
                        oa.extend(ob);
                        (wa, oa)
                    },
                );
            over.extend(more);
            let worst = (0..n)
                .map(|j| match again[j] {
                    true => worst[j],
                    false => prev.worst.get(j).copied().unwrap_or([0.0; 2]),
                })
                .collect();
            Check {
                worst,
                over,
                errs: Vec::new(),
            }
        };
        out.over.sort_unstable();
        out.over.dedup();
        out
    }
}

/// The larger of two errors under each runtime model (`f64::max`: a NaN is not kept; the
/// points over the limit record it).
fn max2(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0].max(b[0]), a[1].max(b[1])]
}

/// One frame played by [`Pose::check_changed`]: its index, each joint's errors under both
/// runtime models, and the points over the limit.
type FrameErrors = (usize, Vec<[f64; 2]>, Vec<(usize, usize)>);

/// The result of [`Pose::check`]: per joint the largest world error under each runtime model
/// (normalized, raw), the (frame, joint) pairs over the limit under either (sorted), and, on a
/// clip of up to [`Check::MAX_HELD`] joint-frames, every point's errors (`[frame * n + joint]`).
#[derive(Clone, Debug, Default)]
struct Check {
    worst: Vec<[f64; 2]>,
    over: Vec<(usize, usize)>,
    errs: Vec<[f64; 2]>,
}

impl Check {
    /// The most joint-frames whose errors a check holds (16 bytes each: 64 MiB).
    const MAX_HELD: usize = 1 << 22;

    /// The largest error under runtime model `m` (0 normalized, 1 raw) over all joints.
    fn max(&self, m: usize) -> f64 {
        self.worst.iter().fold(0.0f64, |a, w| a.max(w[m]))
    }

    /// True when no point is over the limit and both runtime models stay within `limit`.
    fn passes(&self, limit: f64) -> bool {
        self.over.is_empty() && self.max(0) <= limit && self.max(1) <= limit
    }
}

/// Per-thread buffers of [`Pose::check`]: key cursors and the world transforms of one frame
/// under each runtime model.
#[derive(Default)]
struct CheckScratch {
    cursors: Vec<[playback::Cursor; 2]>,
    /// Per joint: the spec slerp of its current key pair.
    segs: Vec<KeyPairSlerp>,
    wm: [Vec<glam::DMat3>; 2],
    wp: [Vec<DVec3>; 2],
}

/// Where plan sets `a` and `b` (the same tracks in the same order; any other pair marks
/// everything) play differently: the joints whose local transform differs at some frame, and
/// the frames where one does. A keyed track plays the same at a frame where it interpolates
/// the same two stored keys at the same factor (or hits the same key).
fn changed_points(src: &Source, a: &[Plan], b: &[Plan]) -> (Vec<bool>, Vec<bool>) {
    let f = src.frames;
    if a.len() != b.len() {
        return (vec![true; src.n], vec![true; f]);
    }
    let (mut joints, mut frames) = (vec![false; src.n], vec![false; f]);
    // per frame: the key index and the factor's bits (the inputs of the played value)
    let inputs = |fr: &[usize]| -> Vec<(usize, u64)> {
        let kt: Vec<f32> = fr.iter().map(|&i| src.key_times[i]).collect();
        let mut cursor = playback::Cursor::default();
        src.times
            .iter()
            .map(|&t| {
                let (k, u) = cursor.locate(&kt, t as f64);
                (k, u.to_bits())
            })
            .collect()
    };
    for (x, y) in a.iter().zip(b) {
        if same_plan(x, y) {
            continue;
        }
        for j in [x.node(), y.node()] {
            if let Some(c) = joints.get_mut(j) {
                *c = true;
            }
        }
        let bits = |v: [f32; 3]| v.map(f32::to_bits);
        let same_at = |(k, u): (usize, u64), (l, v): (usize, u64)| -> bool {
            let keys = |k: usize, l: usize| match (x, y) {
                (Plan::Rot(_, _, p), Plan::Rot(_, _, q)) => p[k].code == q[l].code,
                (Plan::Pos(_, _, p), Plan::Pos(_, _, q)) => bits(p[k]) == bits(q[l]),
                _ => false,
            };
            u == v && keys(k, l) && (u == 0 || keys(k + 1, l + 1))
        };
        match (x, y) {
            (Plan::Rot(i, fx, _), Plan::Rot(j, fy, _))
            | (Plan::Pos(i, fx, _), Plan::Pos(j, fy, _))
                if i == j =>
            {
                let (ix, iy) = (inputs(fx), inputs(fy));
                for (m, (&p, &q)) in frames.iter_mut().zip(ix.iter().zip(&iy)) {
                    *m |= !same_at(p, q);
                }
            }
            _ => frames.iter_mut().for_each(|m| *m = true),
        }
    }
    (joints, frames)
}

/// Bitwise equality of two track plans.
fn same_plan(a: &Plan, b: &Plan) -> bool {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    match (a, b) {
        (Plan::StaticRot(i, p), Plan::StaticRot(j, q)) => i == j && bits(p) == bits(q),
        (Plan::StaticPos(i, p), Plan::StaticPos(j, q)) => i == j && bits(p) == bits(q),
        (Plan::Rot(i, f, p), Plan::Rot(j, g, q)) => {
            i == j && f == g && p.len() == q.len() && p.iter().zip(q).all(|(x, y)| x.code == y.code)
        }
        (Plan::Pos(i, f, p), Plan::Pos(j, g, q)) => {
            i == j
                && f == g
                && p.len() == q.len()
                && p.iter().zip(q).all(|(x, y)| bits(x) == bits(y))
        }
        _ => false,
    }
}

/// Compensated local rotation targets of joint `j` and its placed points, given the played
/// world transforms of its parent (`wpr`, `wpp`) and its own played world positions (`pos_j`).
///
/// The target rotation puts the placed points, in least squares, where the source has them,
/// starting from the source rotation (two Gauss-Newton steps, twist kept by a small damping).
fn rot_curve(
    src: &Source,
    j: usize,
    wpr: &[DQuat],
    pos_j: &[DVec3],
    budget: &[f64],
    cap: f64,
) -> RotCurve {
    let n = src.n;
    let pts = &src.ctrl[j];
    let k = pts.len();
    // lookahead pairs: placed joints that place points of their own
    let mut look = Vec::new();
    let mut look_pt = Vec::new();
    for (x, &c) in pts.iter().enumerate() {
        if src.rot_anim[c] {
            for &g in &src.ctrl[c] {
                look.push(x);
                look_pt.push((c, g));
            }
        }
    }
    let lm = look.len();
    // One frame's placed points, allowances and lookahead values, appended to `out`, and its
    // compensated target (before the hemisphere is chosen): each frame on its own.
    let frame = |i: usize, out: &mut RotCurve| -> DQuat {
        let wj = src.wrot[i * n + j];
        let pj = src.world[i * n + j];
        let pinv = wpr[i].conjugate();
        let at = out.o.len();
        for &d in pts {
            out.o.push(wj.conjugate() * (src.world[i * n + d] - pj));
            out.r.push(pinv * (src.world[i * n + d] - pos_j[i]));
        }
        let (oi, ri) = (&out.o[at..], &out.r[at..]);
        let mut l = src.rot[j][i];
        for _ in 0..2 {
            let mut a = glam::DMat3::ZERO;
            let mut b = DVec3::ZERO;
            let mut scale = 0.0;
            for d in 0..k {
                let v = l * oi[d];
                let e = ri[d] - v;
                let vv = v.length_squared();
                a += glam::DMat3::from_diagonal(DVec3::splat(vv))
                    - glam::DMat3::from_cols(v * v.x, v * v.y, v * v.z);
                b += v.cross(e);
                scale += vv;
            }
            if scale <= 0.0 {
                break;
            }
            a += glam::DMat3::from_diagonal(DVec3::splat(1e-6 * scale));
            let det = a.determinant();
            if det == 0.0 || det.is_nan() {
                break;
            }
            let delta = a.inverse() * b;
            if !delta.is_finite() {
                break;
            }
            l = (small_rotation(delta) * l).normalize();
        }
        for d in 0..k {
            let res = (l * oi[d] - ri[d]).length();
            out.allow.push(cap.min(res + budget[i]));
        }
        for (x, &(c, g)) in look.iter().zip(&look_pt) {
            let q = pinv * (src.world[i * n + g] - pos_j[i]);
            let len = (src.world[i * n + g] - src.world[i * n + c]).length();
            let lr = ((q - l * oi[*x]).length() - len).abs();
            out.look_q.push(q);
            out.look_len.push(len);
            out.look_allow.push((LOOKAHEAD * cap).max(lr));
        }
        l
    };
    let empty = |frames: usize| RotCurve {
        target: Vec::with_capacity(frames),
        points: k,
        o: Vec::with_capacity(frames * k),
        r: Vec::with_capacity(frames * k),
        allow: Vec::with_capacity(frames * k),
        look: look.clone(),
        look_q: Vec::with_capacity(frames * lm),
        look_len: Vec::with_capacity(frames * lm),
        look_allow: Vec::with_capacity(frames * lm),
    };
    // runs of frames on all cores, joined in frame order
    const RUN: usize = 512;
    let runs: Vec<RotCurve> = (0..src.frames.div_ceil(RUN))
        .into_par_iter()
        .map(|r| {
            let range = r * RUN..((r + 1) * RUN).min(src.frames);
            let mut out = empty(range.len());
            for i in range {
                let l = frame(i, &mut out);
                out.target.push(l);
            }
            out
        })
        .collect();
    let mut curve = empty(src.frames);
    for run in runs {
        curve.target.extend(run.target);
        curve.o.extend(run.o);
        curve.r.extend(run.r);
        curve.allow.extend(run.allow);
        curve.look_q.extend(run.look_q);
        curve.look_len.extend(run.look_len);
        curve.look_allow.extend(run.look_allow);
    }
    // the targets kept in one hemisphere from frame to frame
    for i in 1..curve.target.len() {
        if curve.target[i].dot(curve.target[i - 1]) < 0.0 {
            curve.target[i] = -curve.target[i];
        }
    }
    curve
}

/// JSON bytes of one more key-time accessor (what a track keyed at every frame saves).
const TIME_ACCESSOR_BYTES: usize = 120;

/// A track keyed at most frames costs more with its own key times than keyed at every frame on
/// the clip's shared all-frames time set: then key it at every frame (values pinned to the
/// targets, which the checks above allow wherever any value is allowed).
fn densify<C: Curve>(
    c: &C,
    times: Times<'_>,
    (frames, keys): (Vec<usize>, Vec<C::K>),
    value_bytes: usize,
) -> (Vec<usize>, Vec<C::K>) {
    let (k, f) = (frames.len(), times.len());
    // a key at every frame plays each frame's own value only where keys sit at the frames
    if k == f
        || k * (4 + value_bytes) + TIME_ACCESSOR_BYTES <= f * value_bytes
        || times.key != times.at
    {
        return (frames, keys);
    }
    let mut out: Vec<C::K> = Vec::with_capacity(f);
    for i in 0..f {
        let v = c.pin(i, out.last());
        out.push(v);
    }
    ((0..f).collect(), out)
}

/// JSON bytes of one more key-time accessor in the written file, the way `write.rs` writes it
/// (`{"bufferView":1,"byteOffset":40,"componentType":5126,"count":21,"max":[2.50002],"min":[0],
/// "type":"SCALAR"},` is about 100).
const TIME_SET_JSON: usize = 100;

/// Bytes a key costs in a file, by what it stores, as [`share_times`] weighs a merge.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct ShareCosts {
    /// A key time.
    time: usize,
    /// A rotation key's value.
    rotation: usize,
    /// A translation key's value.
    translation: usize,
}

/// Key costs in core glTF: float32 times, int16 rotations, float32 translations.
const CORE_COSTS: ShareCosts = ShareCosts {
    time: 4,
    rotation: 8,
    translation: 12,
};

/// Key costs in a meshopt-compressed file, about what CMU 01_01's file at 0.1 % pays (times on
/// the grid 1.1 bytes, rotations 3.1, translations 4-5): there a merge pays for more added keys
/// than in core glTF. The meshopt search judges both by their compressed size.
const COMPRESSED_COSTS: ShareCosts = ShareCosts {
    time: 1,
    rotation: 3,
    translation: 5,
};

/// Stored bytes per key of a plan's values.
fn value_bytes(plan: &Plan, costs: ShareCosts) -> usize {
    match plan {
        Plan::Rot(..) => costs.rotation,
        Plan::Pos(..) => costs.translation,
        _ => 0,
    }
}

/// A sorted frame list as one bit per frame.
fn frame_bits(frames: &[usize], count: usize) -> Vec<u64> {
    let mut bits = vec![0u64; count.div_ceil(64)];
    for &i in frames {
        bits[i / 64] |= 1 << (i % 64);
    }
    bits
}

/// Number of frames in the union of two frame sets ([`frame_bits`]).
fn union_len(a: &[u64], b: &[u64]) -> usize {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x | y).count_ones() as usize)
        .sum()
}

/// The union of two sorted frame lists.
fn union_of(a: &[usize], b: &[usize]) -> Vec<usize> {
    let mut u: Vec<usize> = a.iter().chain(b).copied().collect();
    u.sort_unstable();
    u.dedup();
    u
}

/// Key times shared between tracks where one accessor fewer saves more bytes than the keys it
/// adds: two key-time sets are merged (greedily, the best saving first) when the JSON of one
/// time accessor and the union's fewer times outweigh the values the tracks of both gain. A track
/// moved onto more times gets, at each new time, the value it plays there (quantized for
/// rotations), so its curve is unchanged but for that rounding; the caller verifies the result.
/// `None` when no merge pays.
fn share_times(times: &[f32], plans: &[Plan], costs: ShareCosts) -> Option<Vec<Plan>> {
    let mut sets: Vec<Vec<usize>> = Vec::new();
    let mut weight: Vec<usize> = Vec::new();
    let mut of_plan: Vec<Option<usize>> = vec![None; plans.len()];
    let mut index: HashMap<&[usize], usize> = HashMap::new();
    for (p, plan) in plans.iter().enumerate() {
        if plan.joint().is_none() {
            continue; // a constant folded into its node
        }
        let fr = plan.frames();
        let s = *index.entry(fr).or_insert_with(|| {
            sets.push(fr.to_vec());
            weight.push(0);
            sets.len() - 1
        });
        weight[s] += value_bytes(plan, costs);
        of_plan[p] = Some(s);
    }
    let n = sets.len();
    if n < 2 {
        return None;
    }
    let mut bits: Vec<Vec<u64>> = sets.iter().map(|s| frame_bits(s, times.len())).collect();
    // saving (bytes) of merging sets a and b; 0 when it does not pay
    let gain =
        |sets: &[Vec<usize>], bits: &[Vec<u64>], weight: &[usize], a: usize, b: usize| -> usize {
            let (la, lb) = (sets[a].len(), sets[b].len());
            let saved_max = TIME_SET_JSON + costs.time * la.min(lb);
            // the union has at least max(la, lb) frames: a cheap bound before the exact count
            let (small_w, diff) = if la < lb {
                (weight[a], lb - la)
            } else {
                (weight[b], la - lb)
            };
            if small_w * diff >= saved_max {
                return 0;
            }
            let u = union_len(&bits[a], &bits[b]);
            let saved = TIME_SET_JSON + costs.time * (la + lb - u);
            let cost = weight[a] * (u - la) + weight[b] * (u - lb);
            saved.saturating_sub(cost)
        };
    let mut alive = vec![true; n];
    let mut parent: Vec<usize> = (0..n).collect();
    // best partner per set: (gain, partner), ties to the lower index
    let best_of =
        |sets: &[Vec<usize>], bits: &[Vec<u64>], weight: &[usize], alive: &[bool], a: usize| {
            (0..n)
                .filter(|&b| b != a && alive[b])
                .map(|b| (gain(sets, bits, weight, a, b), b))
                .max_by_key(|&(g, b)| (g, std::cmp::Reverse(b)))
                .filter(|&(g, _)| g > 0)
        };
    let mut best: Vec<Option<(usize, usize)>> = (0..n)
        .map(|a| best_of(&sets, &bits, &weight, &alive, a))
        .collect();
    let mut merged = false;
    loop {
        let pick = (0..n)
            .filter(|&a| alive[a])
            .filter_map(|a| best[a].map(|(g, b)| (g, a, b)))
            .max_by_key(|&(g, a, _)| (g, std::cmp::Reverse(a)));
        let Some((_, a, b)) = pick else { break };
        merged = true;
        sets[a] = union_of(&sets[a], &sets[b]);
        let merged_bits = std::mem::take(&mut bits[b]);
        for (x, y) in bits[a].iter_mut().zip(&merged_bits) {
            *x |= y;
        }
        bits[b] = merged_bits;
        weight[a] += weight[b];
        alive[b] = false;
        parent[b] = a;
        sets[b].clear();
        for c in 0..n {
            if !alive[c] {
                best[c] = None;
            } else if c == a || best[c].is_some_and(|(_, p)| p == a || p == b) {
                best[c] = best_of(&sets, &bits, &weight, &alive, c);
            } else {
                let g = gain(&sets, &bits, &weight, c, a);
                if g > 0 && best[c].is_none_or(|(bg, _)| g > bg) {
                    best[c] = Some((g, a));
                }
            }
        }
    }
    if !merged {
        return None;
    }
    let root = |mut s: usize| {
        while parent[s] != s {
            s = parent[s];
        }
        s
    };
    let out = plans
        .iter()
        .zip(&of_plan)
        .map(|(plan, s)| {
            let Some(s) = *s else { return plan.clone() };
            let to = &sets[root(s)];
            match plan {
                Plan::Rot(j, fr, keys) if to != fr => {
                    let kt: Vec<f32> = fr.iter().map(|&i| times[i]).collect();
                    let mut out: Vec<QKey> = Vec::with_capacity(to.len());
                    for &i in to {
                        let (k, u) = playback::locate(&kt, times[i] as f64);
                        let key = if u == 0.0 {
                            keys[k]
                        } else {
                            let q = playback::slerp_norm(keys[k].value, keys[k + 1].value, u);
                            quantize(q, out.last().map(|p| p.value))
                        };
                        out.push(key);
                    }
                    Plan::Rot(*j, to.clone(), out)
                }
                Plan::Pos(j, fr, keys) if to != fr => {
                    let kt: Vec<f32> = fr.iter().map(|&i| times[i]).collect();
                    let out = to
                        .iter()
                        .map(|&i| {
                            let (k, u) = playback::locate(&kt, times[i] as f64);
                            if u == 0.0 {
                                keys[k]
                            } else {
                                let a = d3(keys[k]);
                                f32x3(a + (d3(keys[k + 1]) - a) * u)
                            }
                        })
                        .collect();
                    Plan::Pos(*j, to.clone(), out)
                }
                _ => plan.clone(),
            }
        })
        .collect();
    Some(out)
}

/// Share of the cap a translation fit may use when the same joint's rotation is animated too
/// (measured on the corpus against the whole cap: fewer bytes at every bound, -0.1 % at
/// 0.03 %, -0.7 % at 0.1 %, -3.3 % at 0.5 %; 0.5 and 0.7 were each worse at some bound; and one
/// fit round where three were needed, e.g. on CMU 01_01 and 01_03).
const TRANSLATION_SHARE: f64 = 0.6;

/// Share of the cap a placed joint's distance to its own points may be off (what its own fit
/// cannot correct), leaving the rest to that fit.
const LOOKAHEAD: f64 = 0.85;

/// Share of the bound the fits aim at (the full check is against the bound itself).
const FIT_HEADROOM: f64 = 0.985;

/// What a joint's fits of one round leave to the next: the curves its greedy fits read and
/// their steps (replayed where nothing they read changed).
#[derive(Default)]
struct JointMemo {
    pos: Option<(PosCurve, Vec<Step<[f32; 3]>>)>,
    rot: Option<RotMemo>,
}

/// The rotation part of a [`JointMemo`]: the compensated curve, the steps of its fit, and
/// those of the fit to the source's own rotations on the same curve (empty when not run: a fit
/// that does not trust them).
struct RotMemo {
    curve: RotCurve,
    steps: Vec<Step<QKey>>,
    own_steps: Vec<Step<QKey>>,
}

/// Played world transforms of one joint at every frame.
struct JointPlay {
    rot: Vec<DQuat>,
    pos: Vec<DVec3>,
}

/// Fits joint `j`'s tracks (translation, then rotation) against targets compensating what its
/// ancestors' fits already do; returns the plans and the joint's played world transforms.
/// `forced` frames are kept; `how` says whether a rotation is also keyed from the source's own
/// local rotations and how the keys are picked.
fn fit_joint(
    src: &Source,
    nodes: &[animation::Node],
    parent: Option<&JointPlay>,
    j: usize,
    budget: &[f64],
    cap: f64,
    (forced, how, memo): (&[bool], Fitting, &mut JointMemo),
) -> (Vec<Plan>, JointPlay) {
    let f = src.frames;
    let own_fit = how.own;
    let keyed = (forced, how.keying);
    let seeded = (1..f).any(|i| forced[i]);
    let root_frame;
    let (wpr, wpp): (&[DQuat], &[DVec3]) = match parent {
        Some(p) => (&p.rot, &p.pos),
        None => {
            root_frame = (vec![DQuat::IDENTITY; f], vec![DVec3::ZERO; f]);
            (&root_frame.0, &root_frame.1)
        }
    };
    let mut plans = Vec::new();
    // translation
    let local_t: Vec<DVec3> = if src.pos_anim[j] {
        let target: Vec<DVec3> = (0..f)
            .map(|i| wpr[i].conjugate() * (src.world[i * src.n + j] - wpp[i]))
            .collect();
        // the joint's own rotation cannot undo an error of its position at the points it
        // places: leave it part of the bound
        let share = if src.rot_anim[j] {
            TRANSLATION_SHARE
        } else {
            1.0
        };
        let allow: Vec<f64> = budget.iter().map(|b| b.min(cap) * share).collect();
        let curve = PosCurve { target, allow };
        let mean = curve.target.iter().fold(DVec3::ZERO, |a, &p| a + p) / f as f64;
        // the source's own first value too: a joint that does not compensate may still pass
        let q = src.quantum;
        let fixed = [
            round_to(f32x3(mean), q),
            round_to(f32x3(curve.target[0]), q),
            f32x3(mean),
            f32x3(curve.target[0]),
            nodes[j].translation,
        ]
        .into_iter()
        .find(|c| !seeded && (0..f).all(|i| (d3(*c) - curve.target[i]).length() <= curve.allow[i]));
        match fixed {
            Some(c) => {
                plans.push(Plan::StaticPos(j, c));
                vec![d3(c); f]
            }
            None => {
                let mut steps = Vec::new();
                let old = memo.pos.take();
                // (no steps to replay, as the search over frames leaves: no counts to make)
                let dirty = old
                    .as_ref()
                    .filter(|(_, st)| !st.is_empty())
                    .map(|(c, _)| curve.dirty_against(c));
                let replay = old
                    .as_ref()
                    .zip(dirty.as_deref())
                    .map(|((_, st), d)| Replay {
                        steps: st,
                        dirty: d,
                    });
                let fit = key_track(&curve, src.times(), keyed, replay, &mut steps);
                let (fr, keys) = densify(&curve, src.times(), fit, 12);
                let out = play(src.times(), &fr, &keys, |a, b, u| {
                    let a = d3(*a);
                    if u == 0.0 {
                        a
                    } else {
                        a + (d3(*b) - a) * u
                    }
                });
                plans.push(Plan::Pos(j, fr, keys));
                memo.pos = Some((curve, steps));
                out
            }
        }
    } else {
        vec![d3(nodes[j].translation); f]
    };
    let pos: Vec<DVec3> = (0..f).map(|i| wpp[i] + wpr[i] * local_t[i]).collect();
    // rotation
    let local_r: Vec<DQuat> = if src.rot_anim[j] {
        if src.ctrl[j].is_empty() {
            // Moves no measured point: a constant is exact, at any step.
            let c = static_rotation(src.rot[j][0], 0.0, f64::INFINITY);
            plans.push(Plan::StaticRot(j, c));
            vec![dq(c).normalize(); f]
        } else {
            let curve = rot_curve(src, j, wpr, &pos, budget, cap);
            let mean = curve
                .target
                .iter()
                .fold(DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0), |a, &q| a + q);
            // (the mean first at a decimal step: it writes shorter, and is checked the same)
            let reach = curve.o.iter().fold(0.0f64, |m, o| m.max(o.length()));
            let short = static_rotation(mean, reach, ROTATION_ROUNDING * src.quantum);
            let fixed = [
                short,
                quat32(mean),
                quat32(curve.target[0]),
                nodes[j].rotation,
            ]
            .into_iter()
            .find(|c| {
                let q = dq(*c).normalize();
                !seeded && q.is_finite() && (0..f).all(|i| curve.within(i, q))
            });
            match fixed {
                Some(c) => {
                    plans.push(Plan::StaticRot(j, c));
                    vec![dq(c).normalize(); f]
                }
                None => {
                    let old = memo.rot.take();
                    let dirty = old
                        .as_ref()
                        .filter(|m| !m.steps.is_empty())
                        .map(|m| curve.dirty_against(&m.curve, true));
                    let (mut steps, mut own_steps) = (Vec::new(), Vec::new());
                    let replay = old.as_ref().zip(dirty.as_deref()).map(|(m, d)| Replay {
                        steps: &m.steps,
                        dirty: d,
                    });
                    // The compensated targets follow what the ancestors' sparse keys got wrong;
                    // the source's own local rotations (see [`OwnFit`]) are fitted at once
                    // with them when asked, and used only when the compensated fit needs over
                    // two keys.
                    let compensated =
                        || key_track(&curve.track(), src.times(), keyed, replay, &mut steps);
                    let fit = if own_fit == OwnFit::Skip {
                        compensated()
                    } else {
                        // (kept in one hemisphere from frame to frame by Source::new)
                        let own = &src.rot[j];
                        // the own targets are the same every round: only the other values of
                        // the curve can have changed
                        let own_dirty = old
                            .as_ref()
                            .filter(|m| !m.own_steps.is_empty())
                            .map(|m| curve.dirty_against(&m.curve, false));
                        let own_replay =
                            old.as_ref().zip(own_dirty.as_deref()).map(|(m, d)| Replay {
                                steps: &m.own_steps,
                                dirty: d,
                            });
                        let own_curve = RotTrack {
                            curve: &curve,
                            target: own,
                        };
                        let (fit, alt) = rayon::join(compensated, || {
                            key_track(&own_curve, src.times(), keyed, own_replay, &mut own_steps)
                        });
                        // (pinned keys are not checked by the greedy fit: check every frame,
                        // unless the repair rounds are trusted with it)
                        let passes = |alt: &(Vec<usize>, Vec<QKey>)| {
                            own_fit == OwnFit::Trusted
                                || play_rot(src.times(), &alt.0, &alt.1)
                                    .iter()
                                    .enumerate()
                                    .all(|(i, &q)| curve.within(i, q))
                        };
                        if fit.0.len() > 2 && alt.0.len() < fit.0.len() && passes(&alt) {
                            alt
                        } else {
                            fit
                        }
                    };
                    let (fr, keys) = densify(&curve.track(), src.times(), fit, 8);
                    let out = play_rot(src.times(), &fr, &keys);
                    plans.push(Plan::Rot(j, fr, keys));
                    memo.rot = Some(RotMemo {
                        curve,
                        steps,
                        own_steps,
                    });
                    out
                }
            }
        }
    } else {
        vec![dq(nodes[j].rotation); f]
    };
    let rot = (0..f).map(|i| wpr[i] * local_r[i]).collect();
    (plans, JointPlay { rot, pos })
}

/// Fits every track, each joint as soon as its parent is fitted (subtrees on all cores);
/// `budget[joint][frame]` is a joint's own allowed deviation, `cap` the most any point may be
/// off. A joint's fit reads only its parent's played result, so the order in which the subtrees
/// run does not change it.
fn fit_all(
    src: &Source,
    nodes: &[animation::Node],
    budget: &[Vec<f64>],
    cap: f64,
    forced: &[bool],
    how: Fitting,
    memo: &mut [JointMemo],
) -> Vec<Plan> {
    let tree = FitTree {
        src,
        nodes,
        budget,
        cap,
        forced,
        how,
        cells: memo
            .iter_mut()
            .map(|m| Mutex::new((std::mem::take(m), Vec::new())))
            .collect(),
    };
    let t = &tree;
    rayon::scope(|s| {
        for r in (0..src.n).filter(|&j| src.parent[j].is_none()) {
            s.spawn(move |s| t.subtree(s, r, None));
        }
    });
    // node order, rotation before translation
    let mut out = Vec::new();
    for (m, cell) in memo.iter_mut().zip(tree.cells) {
        let (jm, plans) = cell.into_inner().unwrap_or_else(|e| e.into_inner());
        *m = jm;
        let (r, t): (Vec<Plan>, Vec<Plan>) = plans
            .into_iter()
            .partition(|p| matches!(p, Plan::StaticRot(..) | Plan::Rot(..)));
        out.extend(r);
        out.extend(t);
    }
    out
}

/// What [`fit_all`] fits the joints with, and per joint its memo and fitted plans (each cell
/// locked once, by the one task that fits its joint).
struct FitTree<'a> {
    src: &'a Source,
    nodes: &'a [animation::Node],
    budget: &'a [Vec<f64>],
    cap: f64,
    forced: &'a [bool],
    how: Fitting,
    cells: Vec<Mutex<(JointMemo, Vec<Plan>)>>,
}

impl FitTree<'_> {
    /// Fits joint `j` against its parent's played result, then starts its children's subtrees
    /// (as tasks of `scope`, so that a deep chain does not deepen the stack) against its own; a
    /// joint's played result is dropped once they are done.
    fn subtree<'s>(&'s self, scope: &rayon::Scope<'s>, j: usize, parent: Option<Arc<JointPlay>>) {
        let played = {
            let mut cell = self.cells[j].lock().unwrap_or_else(|e| e.into_inner());
            let (memo, plans) = &mut *cell;
            let (p, jp) = fit_joint(
                self.src,
                self.nodes,
                parent.as_deref(),
                j,
                &self.budget[j],
                self.cap,
                (self.forced, self.how, memo),
            );
            *plans = p;
            Arc::new(jp)
        };
        drop(parent);
        for &c in &self.src.children[j] {
            let played = Arc::clone(&played);
            scope.spawn(move |s| self.subtree(s, c, Some(played)));
        }
    }
}

/// Chooses per-track keys meeting `opts.tolerance` and builds the model (int16 rotations).
///
/// Each fit is exact per point against the played result of its ancestors, so every fit starts
/// with the whole tolerance; where the full check (both runtime models) finds a point over it,
/// the fits above that point are tightened at that frame and all is refit (after 12 rounds,
/// everything is tightened). Fails, rather than return a model breaking the bound, when 24
/// rounds do not pass (e.g. a tolerance below the int16 rotation step).
pub fn build(bvh: &Bvh, conv: &Conversion, name: &str, opts: &Options) -> crate::Result<Outcome> {
    build_from(bvh, conv, name, opts, || Source::new(bvh, conv))
}

/// [`build`] on a prepared clip, whose world positions (the measurement's reference) then come
/// from the same forward-kinematics pass as the fit's source motion when they are held.
pub fn build_clip(
    clip: &crate::clip::Source,
    conv: &Conversion,
    name: &str,
    opts: &Options,
) -> crate::Result<Outcome> {
    build_from(&clip.bvh, conv, name, opts, || Source::of_clip(clip, conv))
}

/// [`build`] with the source motion from `source`.
fn build_from(
    bvh: &Bvh,
    conv: &Conversion,
    name: &str,
    opts: &Options,
    source: impl FnOnce() -> Source,
) -> crate::Result<Outcome> {
    let base = animation::build(bvh, conv, &[0], name, &[]);
    if bvh.frames == 0 {
        let model = animation::build(bvh, conv, &[], name, &[]);
        return Ok(Outcome {
            model,
            key_frames: vec![],
            stats: Stats::default(),
            compressed_sharing: None,
        });
    }
    let mut src = source();
    let target = opts.tolerance * (1.0 - opts.margin);
    let mut rest = animation::build(bvh, conv, &[], name, &[]).nodes;
    // static translations (bone offsets, constant channels) at a decimal step, checked with
    // the rest of the played motion; the inverse bind matrices of that rest pose
    let mut base = base;
    src.quantum = opts
        .translation_step
        .unwrap_or_else(|| translation_quantum(target));
    for n in rest.iter_mut().chain(base.nodes.iter_mut()) {
        n.translation = round_to(n.translation, src.quantum);
    }
    base.inverse_bind = animation::inverse_bind_rounded(bvh, conv, |v| round_to(v, src.quantum));
    // constant rotation channels at a decimal step too, one that moves the points below by a
    // hundredth of the tolerance at most: the reach is the longest chain of rest offsets below
    // the joint (a bound on every pose without position channels below it), so the step
    // depends on the skeleton and the whole tolerance only and the clips of a joined file
    // round a shared constant alike
    let mut reach = vec![0.0f64; src.n];
    for j in (0..src.n).rev() {
        for &c in &src.children[j] {
            reach[j] = reach[j].max(reach[c] + d3(rest[c].translation).length());
        }
    }
    for (j, n) in base.nodes.iter_mut().enumerate().take(src.n) {
        if bvh.joints[j].has_rotation() && !src.rot_anim[j] {
            let q = dq(n.rotation);
            n.rotation = static_rotation(q, reach[j], ROTATION_ROUNDING * src.quantum);
        }
    }
    // Keys on the time grid where asked for; where no key set meets the bound there, at the
    // frames' own times.
    if opts.time_grid && src.on_time_grid(bvh.frame_time) {
        match fit_folded(&src, base.clone(), &rest, name, opts, target) {
            Err(crate::Error::ToleranceUnreachable(_)) => src.key_times = src.times.clone(),
            done => return done,
        }
    }
    fit_folded(&src, base, &rest, name, opts, target)
}

/// [`fit_smallest`], first with the barely moving joints folded (their parents then place their
/// points), and if that cannot meet the bound, without.
fn fit_folded(
    src: &Source,
    base: Model,
    rest: &[animation::Node],
    name: &str,
    opts: &Options,
    target: f64,
) -> crate::Result<Outcome> {
    let folded = src.prefold(target * PREFOLD);
    if !folded.is_empty() {
        let folded_src = src.folded(&folded);
        let mut base = base.clone();
        for &(j, c) in &folded {
            base.nodes[j].rotation = c;
        }
        match fit_smallest(&folded_src, base, rest, name, opts, target) {
            Ok(mut o) => {
                o.stats.prefolded = folded.len();
                if let Some(alt) = o.compressed_sharing.as_mut() {
                    alt.stats.prefolded = folded.len();
                }
                return Ok(o);
            }
            Err(crate::Error::ToleranceUnreachable(_)) => {}
            Err(e) => return Err(e),
        }
    }
    fit_smallest(src, base, rest, name, opts, target)
}

/// Clips up to this many joint-frames are fitted several times (see [`fit_smallest`]).
const SMALL_CLIP: usize = 100_000;

/// [`fit`], and on a small clip also [`fit`] trusting the source's own local rotations wherever
/// they need fewer keys (their misses left to the full check's repair rounds) and, when the fits
/// search over frames, both looking ahead and both greedy, keeping the file with fewer bytes: the
/// one trusting the own rotations wins on clips with held poses under moving limbs (Second Life
/// poses) and loses on others, a plainer fit wins on some clips where a parent's sparser track
/// costs its children more than it saves, and on a small clip trying them all costs little (six
/// fits instead of one: tens of ms). So a small clip's core file is never larger searched than
/// with the plainer fits; a long clip's is not held to it (01_03 at 0.03 %: 672 B larger
/// searched than looking ahead, smaller at 0.1 and 0.5 %).
fn fit_smallest(
    src: &Source,
    base: Model,
    rest: &[animation::Node],
    name: &str,
    opts: &Options,
    target: f64,
) -> crate::Result<Outcome> {
    let own = if opts.own_rotations {
        OwnFit::Checked
    } else {
        OwnFit::Skip
    };
    let how = |own, keying| Fitting { own, keying };
    let keying = opts.key_search.keying();
    let first = fit(
        src,
        base.clone(),
        rest,
        name,
        opts,
        target,
        how(own, keying),
    );
    if src.frames * src.n > SMALL_CLIP || !opts.plainer_fits {
        return first;
    }
    // Searching harder leaves fewer keys on the whole, but on some clips a parent's sparser
    // track costs its children more than it saves: a small clip also tries the plainer fits
    // (the look-ahead still left the smallest file on 2 of the 45 small corpus clips at 0.1 %,
    // 8 % smaller than the search on xia_neutral_01_000).
    let mut others = vec![how(OwnFit::Trusted, keying)];
    if opts.key_search != KeySearch::Greedy {
        for k in [Keying::LookAhead, Keying::Greedy] {
            others.extend([how(own, k), how(OwnFit::Trusted, k)]);
        }
    }
    let size = |o: &Outcome| {
        crate::write::encode(&o.model, None).map_or(usize::MAX, |e| e.json.len() + e.bin.len())
    };
    let mut best = first.map(|o| (size(&o), o));
    for h in others {
        let Ok(o) = fit(src, base.clone(), rest, name, opts, target, h) else {
            continue;
        };
        let n = size(&o);
        if best.as_ref().is_err() || best.as_ref().is_ok_and(|(b, _)| n < *b) {
            best = Ok((n, o));
        }
    }
    best.map(|(_, o)| o)
}

/// Share of the bound the joints folded before fitting may use up ([`Source::prefold`]).
const PREFOLD: f64 = 1.0;

/// The fit-and-verify rounds of [`build`] on one source.
fn fit(
    src: &Source,
    base: Model,
    rest: &[animation::Node],
    name: &str,
    opts: &Options,
    target: f64,
    how: Fitting,
) -> crate::Result<Outcome> {
    let mut forced = vec![false; src.frames];
    for &s in &opts.seed {
        if s < src.frames {
            forced[s] = true;
        }
    }
    // `BVH2GLTF_DEBUG` prints each round's figures to stderr (the output does not change)
    let debug = std::env::var_os("BVH2GLTF_DEBUG").is_some();
    // Every fit's own deviation starts at the whole tolerance; where the full check finds a point
    // over it, the fits above that point get a smaller allowance at that frame, and all is refit.
    let mut budget = vec![vec![target; src.frames]; src.n];
    // the fits aim a little below the bound: what they do not model (non-unit decoded
    // quaternions, float32 statics) stays under it
    let mut cap = target * FIT_HEADROOM;
    let mut memo: Vec<JointMemo> = (0..src.n).map(|_| JointMemo::default()).collect();
    for round in 0..24 {
        // (the rounds fitted so far, this one included)
        let fits = round + 1;
        let t0 = std::time::Instant::now();
        let plans = fit_all(src, &base.nodes, &budget, cap, &forced, how, &mut memo);
        let t1 = t0.elapsed().as_secs_f64();
        let pose = Pose::new(src, &base.nodes, &plans);
        let checked = pose.check(src, target);
        let (en, er) = (checked.max(0), checked.max(1));
        if debug {
            let keys: Vec<String> = plans
                .iter()
                .map(|p| match p {
                    Plan::Rot(j, f, _) => format!("r{j}:{}", f.len()),
                    Plan::Pos(j, f, _) => format!("t{j}:{}", f.len()),
                    _ => "s".to_string(),
                })
                .collect();
            eprintln!(
                "round {round} fit {t1:.3}s verify {:.3}s err {en:.5} raw {er:.5} target {target:.5} over {} keys {}",
                t0.elapsed().as_secs_f64() - t1,
                checked.over.len(),
                keys.join(" ")
            );
        }
        if checked.passes(target) {
            drop(pose);
            let share =
                |costs| shared_times(src, &base.nodes, (&plans, &checked), target, costs, debug);
            let core_shared = share(CORE_COSTS);
            // (no alternative where nothing merges at compressed costs)
            let compressed = opts
                .compressed_sharing
                .then(|| share(COMPRESSED_COSTS))
                .flatten();
            let core = core_shared.unwrap_or((plans, en, er));
            let compressed = compressed.filter(|c| {
                c.0.len() != core.0.len()
                    || c.0
                        .iter()
                        .zip(&core.0)
                        .any(|(a, b)| a.frames() != b.frames())
            });
            let finish = |(plans, en, er)| {
                finish_fit(
                    src,
                    opts,
                    (base.clone(), rest),
                    plans,
                    cap,
                    name,
                    [en, er],
                    fits,
                )
            };
            let mut out = finish(core);
            out.compressed_sharing = compressed.map(|c| Box::new(finish(c)));
            return Ok(out);
        }
        for (i, d) in checked.over {
            // the point's own translation fit and every fit above it
            for j in tree::ancestors(&src.parent, d) {
                let near = i.saturating_sub(1)..(i + 2).min(src.frames);
                for x in &mut budget[j][near] {
                    *x *= 0.5;
                }
            }
        }
        if round >= 12 {
            // not converging by local repair: tighten everything
            for b in budget.iter_mut() {
                for x in b.iter_mut() {
                    *x *= 0.5;
                }
            }
            cap *= 0.8;
        }
    }
    Err(crate::Error::ToleranceUnreachable(format!(
        "no key set meets the tolerance {:.3e} (output units) with int16 rotations",
        opts.tolerance
    )))
}

/// A rotation track in world space for joint `j`'s points `points`: at frame `i` the played
/// rotation should be `rot(i)` (kept hemisphere-continuous), and each point, at its source offset
/// in `j`'s source frame, may be off by `allow`.
fn world_rotation_curve(
    src: &Source,
    j: usize,
    points: &[usize],
    rot: impl Fn(usize) -> DQuat,
    allow: f64,
) -> RotCurve {
    let (n, f, k) = (src.n, src.frames, points.len());
    let mut o = Vec::with_capacity(f * k);
    let mut r = Vec::with_capacity(f * k);
    let mut target: Vec<DQuat> = Vec::with_capacity(f);
    for i in 0..f {
        let (ws, w) = (src.wrot[i * n + j], rot(i));
        for &d in points {
            let off = ws.conjugate() * (src.world[i * n + d] - src.world[i * n + j]);
            o.push(off);
            r.push(w * off);
        }
        target.push(match target.last() {
            Some(p) if w.dot(*p) < 0.0 => -w,
            _ => w,
        });
    }
    RotCurve {
        target,
        points: k,
        o,
        r,
        allow: vec![allow; f * k],
        look: Vec::new(),
        look_q: Vec::new(),
        look_len: Vec::new(),
        look_allow: Vec::new(),
    }
}

/// Share of the bound an IK target's translation, and separately the points its rotation
/// places, may be off from the source effector (so the effector's points stay within the bound
/// where the IK pass puts them; contacts excepted, where the target stands still on purpose).
pub const TARGET_SHARE: f64 = 0.5;

/// Fits the IK target tracks of `opts.ik` and appends their nodes to `model` and `rest` and their plans to `plans`; returns
/// the chains for the animation's extras.
///
/// A target's translation is the effector's source world position, held still through each of
/// its contacts; its rotation is the effector's *played* world rotation (`played[k]`, what the
/// joint fits give it), judged at every point below the effector: the fits of the joints below
/// compensate that rotation, so matching the source's instead would move them.
fn add_targets(
    src: &Source,
    opts: &Options,
    played: &[Vec<DQuat>],
    cap: f64,
    model: &mut Model,
    rest: &mut Vec<animation::Node>,
    plans: &mut Vec<Plan>,
) -> Vec<IkChainExtra> {
    let (n, f) = (src.n, src.frames);
    let forced = vec![false; f];
    let allow = cap * TARGET_SHARE;
    let mut chains = Vec::new();
    for e in &opts.ik {
        let j = e.joint;
        if j >= n {
            continue;
        }
        let node = model.nodes.len();
        let (name, extra) = animation::ik_target_for(&model.nodes, e);
        // translation: the effector's world position, constant through each contact
        let mut target: Vec<DVec3> = (0..f).map(|i| src.world[i * n + j]).collect();
        for c in opts.contacts.iter().filter(|c| c.joint == j && c.last < f) {
            let span = &mut target[c.first..=c.last];
            let mean = span.iter().fold(DVec3::ZERO, |a, &p| a + p) / span.len() as f64;
            span.fill(mean);
        }
        let pos = PosCurve {
            target,
            allow: vec![allow; f],
        };
        let (fr, keys) = densify(&pos, src.times(), greedy(&pos, src.times(), &forced), 12);
        let first_t = keys.first().copied().unwrap_or([0.0; 3]);
        if fr.len() == 1 {
            plans.push(Plan::StaticPos(node, first_t));
        } else {
            plans.push(Plan::Pos(node, fr, keys));
        }
        // rotation: the effector's played world rotation, judged at every point below it
        let mut below = Vec::new();
        let mut stack = src.children[j].clone();
        while let Some(d) = stack.pop() {
            below.push(d);
            stack.extend(&src.children[d]);
        }
        below.sort_unstable();
        let k = below.len();
        let first_r = quat32(src.wrot[j]);
        match played.get(opts.ik.iter().position(|x| x == e).unwrap_or(0)) {
            Some(pr) if k > 0 && pr.len() == f => {
                let rot = world_rotation_curve(src, j, &below, |i| pr[i], allow);
                let track = rot.track();
                let (fr, keys) =
                    densify(&track, src.times(), greedy(&track, src.times(), &forced), 8);
                if fr.len() == 1 {
                    plans.push(Plan::StaticRot(node, keys[0].floats()));
                } else {
                    plans.push(Plan::Rot(node, fr, keys));
                }
            }
            _ => plans.push(Plan::StaticRot(node, first_r)),
        }
        let n_node = animation::Node {
            name,
            parent: None,
            translation: first_t,
            rotation: first_r,
        };
        model.nodes.push(n_node.clone());
        rest.push(n_node);
        chains.push(extra);
    }
    chains
}

/// The plans of a fit that passed the full check (`checked`) with key-time sets merged where
/// [`share_times`] finds that pays at `costs`, and their largest errors under both runtime
/// models; a track whose inserted (rounded) keys put a point over the bound goes back to its own
/// key times, the others stay shared. `None` when no merge pays or none holds.
fn shared_times(
    src: &Source,
    nodes: &[animation::Node],
    (plans, checked): (&[Plan], &Check),
    target: f64,
    costs: ShareCosts,
    debug: bool,
) -> Option<(Vec<Plan>, f64, f64)> {
    let mut shared = share_times(&src.key_times, plans, costs)?;
    for _ in 0..4 {
        // only the points under tracks moved to shared times, at the frames where those play
        // differently, differ from the checked fit
        let (joints, frames) = changed_points(src, plans, &shared);
        let c = Pose::new(src, nodes, &shared).check_changed(
            src,
            target,
            &joints,
            Some(&frames),
            checked,
        );
        let (sn, sr) = (c.max(0), c.max(1));
        if debug {
            eprintln!(
                "shared key times ({}/{}/{} bytes a time/rotation/translation): err {sn:.5} raw {sr:.5} over {} (played again: {} of {} frames under {} joints)",
                costs.time,
                costs.rotation,
                costs.translation,
                c.over.len(),
                frames.iter().filter(|&&m| m).count(),
                src.frames,
                joints.iter().filter(|&&m| m).count()
            );
        }
        if c.passes(target) {
            return Some((shared, sn, sr));
        }
        // the joints over the bound and every joint above them
        let mut above = vec![false; src.n];
        for &(_, d) in &c.over {
            for j in tree::ancestors(&src.parent, d) {
                above[j] = true;
            }
        }
        let mut reverted = false;
        for (s, p) in shared.iter_mut().zip(plans) {
            if s.joint().is_some_and(|j| above[j]) && s.frames() != p.frames() {
                *s = p.clone();
                reverted = true;
            }
        }
        if !reverted {
            return None;
        }
    }
    None
}

/// The outcome of a fit that passed: its plans with the IK targets added where asked for, as a
/// model over `base` and the rest pose `rest`.
#[allow(clippy::too_many_arguments)]
fn finish_fit(
    src: &Source,
    opts: &Options,
    (mut base, rest): (Model, &[animation::Node]),
    mut plans: Vec<Plan>,
    cap: f64,
    name: &str,
    errs: [f64; 2],
    fits: usize,
) -> Outcome {
    // the played world rotations of the IK effectors (no pose to play without any)
    let played: Vec<Vec<DQuat>> = if opts.ik.is_empty() {
        Vec::new()
    } else {
        let pose = Pose::new(src, &base.nodes, &plans);
        opts.ik
            .iter()
            .map(|e| pose.world_rotations(src, e.joint.min(src.n - 1)))
            .collect()
    };
    let mut rest = rest.to_vec();
    let chains = add_targets(src, opts, &played, cap, &mut base, &mut rest, &mut plans);
    let mut out = assemble(src, base, &rest, plans, name, errs, fits);
    if !chains.is_empty() {
        if let Some(clip) = out.model.clip.as_mut() {
            clip.extras = serde_json::to_value(AnimationExtras::new(chains)).ok();
        }
    }
    out
}

fn assemble(
    src: &Source,
    mut model: Model,
    rest: &[animation::Node],
    plans: Vec<Plan>,
    name: &str,
    [en, er]: [f64; 2],
    fits: usize,
) -> Outcome {
    let mut stats = Stats {
        budget_scale: 1.0,
        chain_tracks: 1,
        max_err_normalized: en,
        max_err_raw: er,
        fits,
        on_time_grid: src.key_times != src.times,
        ..Stats::default()
    };
    let mut time_sets: Vec<Vec<f32>> = Vec::new();
    let mut by_times: HashMap<Vec<usize>, usize> = HashMap::new();
    let mut union = vec![false; src.frames];
    let mut tracks = Vec::new();
    let mut set_of = |fr: &[usize], time_sets: &mut Vec<Vec<f32>>| -> usize {
        for &i in fr {
            union[i] = true;
        }
        *by_times.entry(fr.to_vec()).or_insert_with(|| {
            time_sets.push(fr.iter().map(|&i| src.key_times[i]).collect());
            time_sets.len() - 1
        })
    };
    // node order, rotation before translation (plans come in that order)
    for plan in &plans {
        match plan {
            Plan::StaticRot(j, q) => {
                model.nodes[*j].rotation = *q;
                stats.folded += 1;
            }
            Plan::StaticPos(j, t) => {
                model.nodes[*j].translation = *t;
                stats.folded += 1;
            }
            Plan::Rot(j, fr, keys) => {
                if *j >= src.n {
                    stats.ik_target_keys += keys.len();
                }
                // the track sets the node's rotation: the node keeps the rest pose (as with
                // every other key mode), not a value nothing plays
                model.nodes[*j].rotation = rest[*j].rotation;
                let times = set_of(fr, &mut time_sets);
                stats.rotation_keys += keys.len();
                tracks.push(Track {
                    node: *j,
                    property: Property::Rotation,
                    times,
                    values: keys.iter().flat_map(|k| k.floats()).collect(),
                });
            }
            Plan::Pos(j, fr, keys) => {
                if *j >= src.n {
                    stats.ik_target_keys += keys.len();
                }
                model.nodes[*j].translation = rest[*j].translation;
                let times = set_of(fr, &mut time_sets);
                stats.translation_keys += keys.len();
                tracks.push(Track {
                    node: *j,
                    property: Property::Translation,
                    times,
                    values: keys.iter().flatten().copied().collect(),
                });
            }
        }
    }
    if tracks.is_empty() {
        // Nothing moves beyond the tolerance: one constant key keeps the clip in the file.
        let root = src.parent.iter().position(|p| p.is_none()).unwrap_or(0);
        let times = set_of(&[0], &mut time_sets);
        tracks.push(Track {
            node: root,
            property: Property::Translation,
            times,
            values: model.nodes[root].translation.to_vec(),
        });
        stats.translation_keys += 1;
    }
    stats.tracks = tracks.len();
    stats.keys = stats.rotation_keys + stats.translation_keys;
    stats.time_sets = time_sets.len();
    model.clip = Some(Clip {
        name: name.to_string(),
        time_sets,
        tracks,
        extras: None,
        rotations: RotationEncoding::Int16,
    });
    Outcome {
        model,
        key_frames: union
            .iter()
            .enumerate()
            .filter(|(_, &k)| k)
            .map(|(i, _)| i)
            .collect(),
        stats,
        compressed_sharing: None,
    }
}

/// Diagnostic behind `BVH2GLTF_IK_ESTIMATE` (stderr only; the output does not change): a lower
/// bound on the bytes an "error after IK" key mode could save on this clip. Per two-bone limb, the
/// bytes of its three joints' rotation keys in `out` (12 per key, times counted) against those of
/// world-space IK targets fitted here (translation within 0.6 of the bound, 16 bytes per key;
/// rotation judged at the effector's placed points within 0.4, 12 per key) plus two keys for each
/// of the two upper joints (what would be left to key the bend plane).
pub(crate) fn ik_bound_estimate(bvh: &Bvh, conv: &Conversion, out: &Outcome, tolerance: f64) {
    let src = Source::new(bvh, conv);
    let (n, f) = (src.n, src.frames);
    let cap = tolerance * (1.0 - DEFAULT_MARGIN) * FIT_HEADROOM;
    let Some(clip) = out.model.clip.as_ref() else {
        return;
    };
    let keys_of = |j: usize| -> usize {
        clip.tracks
            .iter()
            .find(|t| t.node == j && t.property == Property::Rotation)
            .map_or(0, |t| t.values.len() / 4)
    };
    let forced = vec![false; f];
    let (mut chain_bytes, mut target_bytes) = (0usize, 0usize);
    for e in crate::effectors::detect(bvh) {
        if e.solver != crate::effectors::Solver::TwoBone || e.joint >= n {
            continue;
        }
        let c = e.joint;
        let pos = PosCurve {
            target: (0..f).map(|i| src.world[i * n + c]).collect(),
            allow: vec![cap * 0.6; f],
        };
        let t_keys = greedy(&pos, src.times(), &forced).0.len();
        let pts = &src.ctrl[c];
        let k = pts.len();
        let rot = world_rotation_curve(&src, c, pts, |i| src.wrot[i * n + c], cap * 0.4);
        let r_keys = if k > 0 {
            greedy(&rot.track(), src.times(), &forced).0.len()
        } else {
            0
        };
        chain_bytes += e.chain.iter().map(|&j| keys_of(j)).sum::<usize>() * 12;
        target_bytes += t_keys * 16 + r_keys * 12 + 2 * 2 * 12;
    }
    eprintln!("ik-bound estimate: chain_bytes {chain_bytes} target_bytes {target_bytes}");
}

/// Asserts that every key time of `model` sits at its frame's own float32 time, or, with `grid`
/// (`2^e` seconds), at the first multiple of the grid at or after its frame; of the grid 256
/// times finer for the frames `fine` names.
#[cfg(test)]
pub(crate) fn assert_key_times(
    model: &Model,
    frame_time: f64,
    grid: Option<f64>,
    fine: impl Fn(usize) -> bool,
) {
    for &t in model.clip.as_ref().unwrap().time_sets.iter().flatten() {
        let i = (t as f64 / frame_time).round() as usize;
        let frame = key_time(i, frame_time);
        match grid {
            Some(g) => {
                let g = if fine(i) {
                    g / (GRID_FINE_BITS as f64).exp2()
                } else {
                    g
                };
                assert!(t >= frame && ((t - frame) as f64) < g, "{t} for frame {i}");
                assert_eq!((t as f64 / g).fract(), 0.0, "{t} off the grid {g}");
            }
            None => assert_eq!(t, frame, "frame {i}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::search::{greedy_replay, search_frames, segment_ok};
    use super::*;
    use crate::units::UpAxis;
    use bvh2gltf_bvh::{parse, ParseOptions};

    /// A small skeleton: T-pose first frame, then a jump into jittery motion with fast spins
    /// (170 degrees per frame about Y for a stretch), at 120 fps.
    fn clip(frames: usize) -> Bvh {
        let mut t = String::from(
            "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
             JOINT Spine\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
             JOINT Head\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 5 0\n}\n}\n}\n\
             JOINT Leg\n{\nOFFSET 3 -2 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 -20 0\n}\n}\n}\nMOTION\n",
        );
        t.push_str(&format!("Frames: {frames}\nFrame Time: 0.0083333\n"));
        let mut rng = bvh2gltf_core::rng::Rng::new(12345u64);
        let mut noise = || rng.signed_unit() * 0.3;
        for i in 0..frames {
            if i == 0 {
                t.push_str(&["0"; 15].join(" "));
            } else {
                let x = i as f64 * 0.05;
                let spin = if (50..70).contains(&i) {
                    (i - 50) as f64 * 170.0
                } else {
                    0.0
                };
                let v = [
                    x.sin() * 5.0,
                    30.0 + noise(),
                    x,
                    10.0 * x.sin() + noise(),
                    5.0 + noise(),
                    spin + 20.0 * (0.3 * x).cos() + noise(),
                    20.0 * x.cos() + noise(),
                    noise(),
                    3.0 + noise(),
                    noise(),
                    15.0 * (0.7 * x).sin(),
                    noise(),
                    40.0 * x.sin() + noise(),
                    noise(),
                    noise(),
                ];
                let line: Vec<String> = v.iter().map(|a| format!("{a:.4}")).collect();
                t.push_str(&line.join(" "));
            }
            t.push('\n');
        }
        parse(t.as_bytes(), &ParseOptions::default()).unwrap()
    }

    #[test]
    fn a_chain_as_deep_as_the_parser_allows_meets_the_bound() {
        // 998 joints in one chain (the parser refuses 1,000 levels), each bending a little
        let n = 998;
        let mut t = String::from("HIERARCHY\nROOT J0\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
        for i in 1..n {
            t.push_str(&format!(
                "JOINT J{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
            ));
        }
        t.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
        t.push_str(&"}\n".repeat(n));
        let frames = 12;
        t.push_str(&format!(
            "MOTION\nFrames: {frames}\nFrame Time: 0.0333333\n"
        ));
        for f in 0..frames {
            let mut v = vec!["0".to_string(); 6];
            for i in 1..n {
                let z = 2.0 * (0.3 * f as f64 + 0.01 * i as f64).sin();
                v.extend([format!("{z:.4}"), "0".into(), "0".into()]);
            }
            t.push_str(&v.join(" "));
            t.push('\n');
        }
        let bvh = parse(t.as_bytes(), &ParseOptions::default()).unwrap();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let opts = plain_options(0.01);
        let out = build(&bvh, &conv, "chain", &opts).expect("the bound is met");
        assert!(out.stats.max_err_normalized <= opts.tolerance);
        assert!(out.stats.max_err_raw <= opts.tolerance);
        assert!(out.stats.rotation_keys > 0);
    }

    #[test]
    fn a_refit_replaying_its_memo_equals_a_fresh_fit() {
        let bvh = clip(400);
        let conv = Conversion::new(0.01, UpAxis::Y);
        let src = Source::new(&bvh, &conv);
        let nodes = animation::build(&bvh, &conv, &[0], "c", &[]).nodes;
        let target = 0.002;
        let forced = vec![false; src.frames];
        for keying in [Keying::Greedy, Keying::LookAhead] {
            let how = Fitting {
                own: OwnFit::Checked,
                keying,
            };
            let fresh_memo = || (0..src.n).map(|_| JointMemo::default()).collect::<Vec<_>>();
            let mut budget = vec![vec![target; src.frames]; src.n];
            let mut memo = fresh_memo();
            let first = fit_all(&src, &nodes, &budget, target, &forced, how, &mut memo);
            // a tightening over a stretch of every joint (a look-ahead that read frames of it
            // and a stale reach would replay a step a fresh fit takes otherwise: tried)
            for b in budget.iter_mut() {
                for x in &mut b[200..240] {
                    *x *= 0.3;
                }
            }
            let replayed = fit_all(&src, &nodes, &budget, target, &forced, how, &mut memo);
            let fresh = fit_all(
                &src,
                &nodes,
                &budget,
                target,
                &forced,
                how,
                &mut fresh_memo(),
            );
            let same = |a: &[Plan], b: &[Plan]| {
                a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same_plan(x, y))
            };
            assert!(!same(&first, &fresh), "the tightening changes some track");
            assert!(
                same(&replayed, &fresh),
                "{keying:?}: a replayed step differs"
            );
        }
    }

    #[test]
    fn a_check_of_the_changed_points_only_equals_the_full_check() {
        let bvh = clip(400);
        let conv = Conversion::new(0.01, UpAxis::Y);
        let src = Source::new(&bvh, &conv);
        let nodes = animation::build(&bvh, &conv, &[0], "c", &[]).nodes;
        let target = 0.002;
        let budget = vec![vec![target; src.frames]; src.n];
        let mut memo: Vec<JointMemo> = (0..src.n).map(|_| JointMemo::default()).collect();
        let plans = fit_all(
            &src,
            &nodes,
            &budget,
            target,
            &vec![false; src.frames],
            Fitting {
                own: OwnFit::Skip,
                keying: KeySearch::Wide.keying(),
            },
            &mut memo,
        );
        let checked = Pose::new(&src, &nodes, &plans).check(&src, target);
        assert_eq!(checked.errs.len(), src.frames * src.n);
        // a key inserted into one rotation track (as shared key times do), one key of another
        // nudged: each changes some frames of some joints
        let (mut moved, mut nudged) = (plans.clone(), plans.clone());
        let at = |p: &Plan| match p {
            Plan::Rot(_, fr, _) => fr.windows(2).position(|w| w[1] - w[0] > 2),
            _ => None,
        };
        let r = plans
            .iter()
            .position(|p| at(p).is_some())
            .expect("a rotation track with a gap");
        if let Plan::Rot(_, fr, keys) = &mut moved[r] {
            let k = fr.windows(2).position(|w| w[1] - w[0] > 2).unwrap_or(0);
            fr.insert(k + 1, fr[k] + 1);
            keys.insert(k + 1, keys[k]);
        }
        let mut nudges = 0;
        for p in nudged.iter_mut().rev() {
            if let Plan::Rot(_, _, keys) = p {
                if nudges == 0 && keys.len() > 3 {
                    let mut code = keys[2].code;
                    code[0] = code[0].saturating_add(40);
                    keys[2] = QKey::from_code(code);
                    nudges += 1;
                }
            }
        }
        assert_eq!(nudges, 1);
        let same_plans = |a: &[Plan], b: &[Plan]| a.iter().zip(b).all(|(x, y)| same_plan(x, y));
        for changed in [moved, nudged, plans.clone()] {
            let (joints, frames) = changed_points(&src, &plans, &changed);
            let pose = Pose::new(&src, &nodes, &changed);
            let full = pose.check(&src, target);
            let part = pose.check_changed(&src, target, &joints, Some(&frames), &checked);
            let played = frames.iter().filter(|&&m| m).count();
            assert!(played < src.frames);
            assert_eq!(played == 0, same_plans(&changed, &plans));
            let bits = |c: &Check| {
                c.errs
                    .iter()
                    .map(|e| e.map(f64::to_bits))
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&part), bits(&full));
            assert_eq!(part.over, full.over);
            assert_eq!(
                part.worst
                    .iter()
                    .map(|w| w.map(f64::to_bits))
                    .collect::<Vec<_>>(),
                full.worst
                    .iter()
                    .map(|w| w.map(f64::to_bits))
                    .collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn the_bound_holds_on_edge_cases() {
        for frames in [1, 2, 3, 200] {
            for (scale, up) in [(1.0, UpAxis::Y), (0.0254, UpAxis::Z)] {
                let bvh = clip(frames);
                let conv = Conversion::new(scale, up);
                let height = bvh2gltf_bvh::fk::height(&bvh);
                let tol = 0.001 * height * scale;
                let opts = Options {
                    // the checked fit to the source's own rotations on half the cases, key
                    // times on the grid on the other half
                    own_rotations: up == UpAxis::Z,
                    time_grid: up == UpAxis::Y,
                    ..plain_options(tol)
                };
                let out = build(&bvh, &conv, "t", &opts).unwrap();
                if opts.time_grid {
                    // each key at the first 1/256 s at or after its frame (1/120 s apart); the
                    // frames the spins turn into (170 degrees a frame, 51 to 69) and the last
                    // one at the first 1/65536 s
                    let grid = (frames > 1).then_some(1.0 / 256.0);
                    let fine = |i: usize| (51..=69).contains(&i) || i + 1 == frames;
                    assert_key_times(&out.model, bvh.frame_time, grid, fine);
                }
                let enc = crate::write::encode(&out.model, None).unwrap();
                let glb = crate::write::glb_bytes(&enc).unwrap();
                let err = crate::measure::measure_glb(
                    &bvh,
                    &glb,
                    &conv,
                    height,
                    std::path::Path::new("t.glb"),
                    &[],
                )
                .unwrap();
                assert!(
                    err.sampler.max_pct <= 0.1,
                    "{frames} frames, scale {scale}: {}",
                    err.sampler.max_pct
                );
                let clip = out.model.clip.as_ref().unwrap();
                for t in clip
                    .tracks
                    .iter()
                    .filter(|t| t.property == Property::Rotation)
                {
                    for w in t.values.chunks(4).collect::<Vec<_>>().windows(2) {
                        let d: f32 = w[0].iter().zip(w[1]).map(|(a, b)| a * b).sum();
                        assert!(d >= 0.0, "neighbour keys in opposite hemispheres");
                    }
                }
                if frames > 50 {
                    assert!(out.stats.keys < 4 * frames, "{}", out.stats.keys);
                }
            }
        }
    }

    #[test]
    fn a_clip_longer_than_512_seconds_with_jumps_meets_the_bound() {
        // 16,000 frames at 30 fps (533 s); the root walks 6 units a frame and jumps back 5.34 m
        // every 90 frames. Beyond 512 s a frame's exact f64 time is up to 3e-5 s from its float32 key
        // time: checked there, no key set passed ("no key set meets the tolerance").
        let frames = 16_000;
        let mut t = String::from(
            "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n\
             End Site\n{\nOFFSET 0 170 0\n}\n}\nMOTION\n",
        );
        t.push_str(&format!("Frames: {frames}\nFrame Time: 0.0333333\n"));
        for i in 0..frames {
            t.push_str(&format!("{} 90 0\n", (i % 90) * 6));
        }
        let bvh = parse(t.as_bytes(), &ParseOptions::default()).unwrap();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let height = bvh2gltf_bvh::fk::height(&bvh);
        let opts = plain_options(0.001 * height * 0.01);
        let out = build(&bvh, &conv, "t", &opts).expect("the bound is met");
        let glb =
            crate::write::glb_bytes(&crate::write::encode(&out.model, None).unwrap()).unwrap();
        let err =
            crate::measure::measure_glb(&bvh, &glb, &conv, height, std::path::Path::new("t"), &[])
                .unwrap();
        assert!(err.sampler.max_pct <= 0.1, "{}", err.sampler.max_pct);
        // every jump is keyed on both sides: far fewer keys than frames otherwise
        assert!(out.stats.keys < frames / 20, "{} keys", out.stats.keys);
    }

    /// Fit settings for `tolerance` with nothing else asked for: no seed, the default margin,
    /// no IK targets, the own-rotation fit skipped, the plainer fits on small clips, keys at the
    /// frames' own times, the search over frames.
    fn plain_options(tolerance: f64) -> Options {
        Options {
            tolerance,
            seed: Vec::new(),
            margin: DEFAULT_MARGIN,
            ik: Vec::new(),
            contacts: Vec::new(),
            own_rotations: false,
            plainer_fits: true,
            time_grid: false,
            key_search: KeySearch::Wide,
            translation_step: None,
            compressed_sharing: false,
        }
    }

    /// Asserts that keys at `frames` span the track's first to last frame in increasing order,
    /// every segment within its allowance (exactly checked), keys at the frames' own `times`.
    fn assert_segments_pass<C: Curve>(
        c: &C,
        times: &[f32],
        (frames, keys): (&[usize], &[C::K]),
        what: &str,
    ) {
        let f = times.len();
        assert_eq!(
            (frames[0], *frames.last().unwrap()),
            (0, f - 1),
            "{what}ends"
        );
        for k in 1..frames.len() {
            let (a, b) = (frames[k - 1], frames[k]);
            assert!(a < b, "{what}keys {a}, {b} out of order");
            let ok = segment_ok(c, Times::own(times), (a, &keys[k - 1]), (b, &keys[k]), true);
            assert!(ok, "{what}segment {a}..{b} over its allowance");
        }
    }

    #[test]
    fn a_search_over_frames_keys_a_noisy_track_with_fewer_keys_each_segment_within_its_allowance() {
        // a slow drift under per-frame jitter about the size of the allowance (what 120 fps
        // capture looks like to a fit at 0.1 %)
        let f = 600;
        let mut rng = bvh2gltf_core::rng::Rng::new(7u64);
        let target: Vec<DVec3> = (0..f)
            .map(|i| {
                let x = i as f64 * 0.02;
                DVec3::new(x.sin(), 0.5 * (0.7 * x).cos(), 0.1 * x)
                    + DVec3::new(rng.signed_unit(), rng.signed_unit(), rng.signed_unit()) * 0.01
            })
            .collect();
        let curve = PosCurve {
            target,
            allow: vec![0.012; f],
        };
        let times: Vec<f32> = (0..f).map(|i| i as f32 / 120.0).collect();
        let forced = vec![false; f];
        let plain = greedy(&curve, Times::own(&times), &forced);
        let ahead = greedy_replay(
            &curve,
            Times::own(&times),
            (&forced, true),
            None,
            &mut Vec::new(),
        );
        let searched = search_frames(&curve, Times::own(&times), &forced, Width::WIDE);
        let narrow = search_frames(&curve, Times::own(&times), &forced, Width::NARROW);
        for (frames, keys) in [&plain, &ahead, &searched, &narrow] {
            assert_segments_pass(&curve, &times, (frames, keys), "");
        }
        // (217 keys greedy, 162 looking ahead, 139 searched when this test was written; 180
        // searched narrowly, 138 widely, when the narrow search came)
        assert!(
            ahead.0.len() * 10 <= plain.0.len() * 9,
            "{} keys looking ahead, {} greedy",
            ahead.0.len(),
            plain.0.len()
        );
        assert!(
            searched.0.len() * 10 <= plain.0.len() * 8,
            "{} keys searched over frames, {} greedy",
            searched.0.len(),
            plain.0.len()
        );
        assert!(
            narrow.0.len() * 10 <= plain.0.len() * 9 && searched.0.len() <= narrow.0.len(),
            "{} keys searched narrowly, {} widely, {} greedy",
            narrow.0.len(),
            searched.0.len(),
            plain.0.len()
        );
    }

    #[test]
    fn a_search_over_frames_keeps_forced_frames_and_keys_one_and_two_frame_tracks() {
        let mut rng = bvh2gltf_core::rng::Rng::new(11u64);
        for f in [1usize, 2, 3, 40] {
            let target: Vec<DVec3> = (0..f)
                .map(|i| {
                    DVec3::new((i as f64 * 0.1).sin(), 0.0, 0.0)
                        + DVec3::new(rng.signed_unit(), rng.signed_unit(), 0.0) * 0.01
                })
                .collect();
            let curve = PosCurve {
                target,
                allow: vec![0.012; f],
            };
            let times: Vec<f32> = (0..f).map(|i| i as f32 / 120.0).collect();
            let mut forced = vec![false; f];
            for i in (7..f).step_by(9) {
                forced[i] = true;
            }
            for width in [Width::WIDE, Width::NARROW] {
                let (frames, keys) = search_frames(&curve, Times::own(&times), &forced, width);
                assert_eq!(frames.len(), keys.len());
                for (i, _) in forced.iter().enumerate().filter(|x| *x.1) {
                    assert!(
                        frames.contains(&i),
                        "forced frame {i} of {f} not keyed ({width:?})"
                    );
                }
                let what = format!("{f} frames, {width:?}: ");
                assert_segments_pass(&curve, &times, (&frames, &keys), &what);
            }
        }
    }

    #[test]
    fn a_bounded_fit_searching_over_frames_meets_the_bound_from_its_bytes_with_fewer_keys() {
        let bvh = clip(600);
        let conv = Conversion::new(0.01, UpAxis::Y);
        let height = bvh2gltf_bvh::fk::height(&bvh);
        // (one fit each, so that the searches themselves are compared, not the smallest of the
        // plainer fits a small clip also tries)
        let fit = |key_search| {
            let opts = Options {
                key_search,
                plainer_fits: false,
                ..plain_options(0.001 * height * 0.01)
            };
            let out = build(&bvh, &conv, "t", &opts).expect("the bound is met");
            let (_, pct) = written_max_pct(&bvh, &out.model, &conv, height);
            assert!(pct <= 0.1, "{pct}");
            out.stats.keys
        };
        let (plain, narrow, searched) = (
            fit(KeySearch::Greedy),
            fit(KeySearch::Narrow),
            fit(KeySearch::Wide),
        );
        // (2,126 greedy, 2,091 narrowly, 2,061 widely when the narrow search came)
        assert!(
            searched <= narrow && narrow < plain,
            "{searched} keys searched widely, {narrow} narrowly, {plain} greedy"
        );
    }

    #[test]
    fn the_estimates_of_a_rotation_curve_are_close_to_its_exact_values() {
        let mut rng = bvh2gltf_core::rng::Rng::new(3u64);
        let mut v = || DVec3::new(rng.signed_unit(), rng.signed_unit(), rng.signed_unit());
        // (0.19 rad is just under the series' cutoff, 2 atan(0.1); 1 and 3 rad take the exact
        // logarithm)
        for angle in [1e-4, 1e-2, 0.15, 0.19, 1.0, 3.0] {
            let base = quantize(DQuat::from_scaled_axis(v()), None);
            let target: Vec<DQuat> = (0..20)
                .map(|_| base.value.normalize() * DQuat::from_scaled_axis(v().normalize() * angle))
                .collect();
            let curve = RotCurve {
                target: target.clone(),
                points: 1,
                o: vec![DVec3::Y; 20],
                r: target.iter().map(|q| *q * DVec3::Y).collect(),
                allow: vec![0.01; 20],
                look: vec![],
                look_q: vec![],
                look_len: vec![],
                look_allow: vec![],
            };
            let track = curve.track();
            for i in 0..20 {
                let (e, x) = (track.tangent_estimate(&base, i), track.tangent(&base, i));
                assert!(
                    (e - x).length() <= 3e-5 * x.length() + 1e-12,
                    "angle {angle}: {e} against {x}"
                );
            }
            // the tangents of a run of frames are those frame by frame, bit for bit
            for exact in [true, false] {
                let mut run = Vec::new();
                track.tangents(&base, 3..17, exact, &mut run);
                for (i, t) in (3..17).zip(&run) {
                    let one = if exact {
                        track.tangent(&base, i)
                    } else {
                        track.tangent_estimate(&base, i)
                    };
                    assert_eq!(t.to_array(), one.to_array(), "angle {angle}, frame {i}");
                }
            }
            // a small rotation by its series against the trigonometry (0.19 rad is under the
            // series' cutoff of a 0.1 half angle, 1 and 3 rad take the trigonometry)
            let y = v().normalize() * angle;
            let (series, trig) = (small_rotation(y), DQuat::from_scaled_axis(y));
            assert!(
                (series - trig).length() <= 1e-12,
                "angle {angle}: {series} against {trig}"
            );
            // the normalized lerp against the slerp along a short segment
            let end = quantize(target[5], Some(base.value));
            let (exact, est) = (
                track.segment(&base, &end),
                track.segment_estimate(&base, &end),
            );
            for i in 0..20 {
                let u = i as f64 / 19.0;
                let d = (track.err_at(&exact, u, i) - track.err_at(&est, u, i)).abs();
                assert!(d <= 0.01 * angle.powi(3) + 1e-12, "angle {angle}: {d}");
            }
        }
    }

    #[test]
    fn short_tracks_share_key_times_and_play_the_same() {
        let times: Vec<f32> = (0..10).map(|i| i as f32 / 30.0).collect();
        let q = |a: f64| quantize(DQuat::from_rotation_y(a), None);
        // two rotation tracks with nearly the same few key times: one accessor pays
        let a = Plan::Rot(1, vec![0, 4, 9], vec![q(0.0), q(0.4), q(0.9)]);
        let b = Plan::Rot(2, vec![0, 5, 9], vec![q(0.1), q(0.6), q(-0.2)]);
        let t = Plan::Pos(0, vec![0, 9], vec![[0.0, 1.0, 0.0], [0.9, 1.0, 0.0]]);
        let long = |j, w: usize| Plan::Rot(j, (0..10).step_by(w).collect(), vec![q(0.2); 10 / w]);
        let plans = vec![a.clone(), b.clone(), t.clone(), long(3, 1)];
        let shared = share_times(&times, &plans, CORE_COSTS).expect("merging the short sets pays");
        assert_eq!(
            union_len(&frame_bits(&[0, 4, 9], 10), &frame_bits(&[0, 5, 9], 10)),
            4
        );
        // the two short rotation tracks now share [0, 4, 5, 9]; each still plays its own curve
        assert_eq!(shared[0].frames(), shared[1].frames());
        assert_eq!(shared[0].frames(), &[0, 4, 5, 9]);
        for (old, new) in plans.iter().zip(&shared) {
            if let (Plan::Rot(_, f0, k0), Plan::Rot(_, f1, k1)) = (old, new) {
                let p0 = play(Times::own(&times), f0, k0, |a, b, u| {
                    playback::slerp_norm(a.value, b.value, u)
                });
                let p1 = play(Times::own(&times), f1, k1, |a, b, u| {
                    playback::slerp_norm(a.value, b.value, u)
                });
                for (x, y) in p0.iter().zip(&p1) {
                    assert!(x.angle_between(*y) < 1e-4, "{x} vs {y}");
                }
            }
        }
        // a track keyed at every frame is not worth merging with: 8 bytes a key outweigh one
        // accessor (the two-key translation is moved only if the union is cheap)
        assert_eq!(shared[3].frames().len(), 10);
        // three tracks on each of two interleaved sets: the union would add 4 keys to each of
        // six tracks (192 bytes) to save one accessor and 2 times (108): nothing merges
        let even = |j| Plan::Rot(j, vec![0, 2, 4, 6, 8, 9], vec![q(0.0); 6]);
        let odd = |j| Plan::Rot(j, vec![0, 1, 3, 5, 7, 9], vec![q(0.0); 6]);
        let apart = vec![even(1), even(2), even(3), odd(4), odd(5), odd(6)];
        assert!(share_times(&times, &apart, CORE_COSTS).is_none());
        // priced as a compressed file prices a key (3 bytes a rotation, 1 a time) the union
        // adds 72 bytes to save 102: the six tracks share one set
        let merged = share_times(&times, &apart, COMPRESSED_COSTS).expect("compressed, it pays");
        assert!(merged
            .iter()
            .all(|p| p.frames() == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]));
        // with one track on each, it pays (64 bytes of keys for 108)
        let pair = share_times(&times, &[even(1), odd(2)], CORE_COSTS).expect("one pair merges");
        assert_eq!(pair[0].frames(), &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]);
    }

    #[test]
    fn the_time_grid_is_a_quarter_to_a_half_of_a_frame() {
        assert_eq!(time_grid_exponent(1.0 / 120.0), Some(-8));
        assert_eq!(time_grid_exponent(0.0083333), Some(-8));
        assert_eq!(time_grid_exponent(1.0 / 30.0), Some(-6));
        assert_eq!(time_grid_exponent(1.0 / 32.0), Some(-6));
        assert_eq!(time_grid_exponent(1.0), Some(-1));
        for bad in [0.0, -0.01, f64::NAN, f64::INFINITY] {
            assert_eq!(time_grid_exponent(bad), None, "{bad}");
        }
        for fps in [
            1.0, 23.976, 24.0, 25.0, 29.97, 30.0, 50.0, 60.0, 100.0, 120.0, 125.0, 1000.0,
        ] {
            let frame: f64 = 1.0 / fps;
            let g = (time_grid_exponent(frame).unwrap() as f64).exp2();
            assert!(g <= frame / 2.0 && g > frame / 4.0, "{fps} fps: {g}");
        }
    }

    /// `model` written as a GLB, and its largest error (% of `height`) measured from the bytes.
    fn written_max_pct(bvh: &Bvh, model: &Model, conv: &Conversion, height: f64) -> (Vec<u8>, f64) {
        let glb = crate::write::glb_bytes(&crate::write::encode(model, None).unwrap()).unwrap();
        let err =
            crate::measure::measure_glb(bvh, &glb, conv, height, std::path::Path::new("t"), &[])
                .unwrap();
        (glb, err.sampler.max_pct)
    }

    /// One joint swinging 30 degrees (`sin(i * step)`) over `frames` frames of `frame_time`,
    /// fitted at 0.1 % with the key times on the grid.
    fn one_joint_on_the_grid(frames: usize, frame_time: &str, step: f64) -> (Bvh, Outcome) {
        let mut t = format!(
            "HIERARCHY\nROOT Hips\n{{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
             End Site\n{{\nOFFSET 0 10 0\n}}\n}}\nMOTION\nFrames: {frames}\nFrame Time: {frame_time}\n"
        );
        for i in 0..frames {
            t.push_str(&format!("{:.4} 0 0\n", (i as f64 * step).sin() * 30.0));
        }
        let bvh = parse(t.as_bytes(), &ParseOptions::default()).unwrap();
        let conv = Conversion::new(0.01, UpAxis::Y);
        let height = bvh2gltf_bvh::fk::height(&bvh);
        let opts = Options {
            time_grid: true,
            ..plain_options(0.001 * height * 0.01)
        };
        let out = build(&bvh, &conv, "t", &opts).unwrap();
        (bvh, out)
    }

    #[test]
    fn frame_times_already_on_the_grid_stay_where_they_are() {
        // 32 fps: every frame time is a multiple of 2^-5, so of the 2^-6 grid (and the finer)
        let (bvh, out) = one_joint_on_the_grid(40, "0.03125", 0.2);
        assert!(!out.stats.on_time_grid);
        assert_key_times(&out.model, bvh.frame_time, None, |_| false);
    }

    #[test]
    fn a_clip_over_128_seconds_at_120_fps_keeps_every_key_on_the_coarse_grid() {
        // 16,002 frames at 120 fps (133 s): on the 2^-16 grid its times would need more than
        // 2^23 steps, and a grid only 7 bits finer costs every byte's delta, so the last frame's
        // key sits on the 2^-8 grid like the others (its own float32 time is an odd multiple of
        // 2^-16, so on neither grid)
        let frames = 16_002;
        let (bvh, out) = one_joint_on_the_grid(frames, "0.0083333", 0.01);
        assert!(out.stats.on_time_grid);
        assert_key_times(&out.model, bvh.frame_time, Some(1.0 / 256.0), |_| false);
        let last = key_time(frames - 1, bvh.frame_time);
        assert_ne!(((last as f64) * 65536.0 / 2.0).fract(), 0.0);
        let sets = &out.model.clip.as_ref().unwrap().time_sets;
        assert!(
            sets.iter().flatten().any(|&k| k > last),
            "the last frame keyed, moved"
        );
    }

    #[test]
    fn static_rotations_are_written_short_and_unit() {
        // round_rotation: three components at the step, the largest from unit length
        let mut rng = bvh2gltf_core::rng::Rng::new(20261224);
        for _ in 0..200 {
            let axis = DVec3::new(rng.signed_unit(), rng.signed_unit(), rng.signed_unit());
            let q = DQuat::from_axis_angle(axis.normalize(), 3.0 * rng.signed_unit());
            for step in ROTATION_STEPS {
                let c = round_rotation(q, step).unwrap();
                let r = dq(c);
                assert!((r.length() - 1.0).abs() < 2e-7, "{c:?}");
                assert!(r.w >= 0.0);
                let big = (0..4)
                    .max_by(|&a, &b| c[a].abs().total_cmp(&c[b].abs()))
                    .unwrap();
                for k in (0..4).filter(|&k| k != big) {
                    let x = c[k] as f64 / step;
                    assert!(
                        (x - x.round()).abs() < 1e-3 + 1e-7 / step,
                        "{c:?} at {step}"
                    );
                }
                assert!(
                    r.normalize().angle_between(q) <= 4.0 * step,
                    "{c:?} at {step}"
                );
            }
        }
        // a step only where the farthest point it turns moves by at most the limit
        let q = DQuat::from_euler(glam::EulerRot::ZXY, 0.2154, 0.1377, -0.056);
        assert_eq!(static_rotation(q, 1.0, 0.0), quat32(q));
        let far = static_rotation(q, 10.0, 1e-4);
        let near = static_rotation(q, 0.01, 1e-4);
        // (at 1e-3 the turn is at most 4e-3: 4e-5 at 0.01, within 1e-4)
        assert_eq!(Some(near), round_rotation(q, 1e-3));
        assert!(far != near && far != quat32(q), "{far:?}");
        assert!(dq(far).normalize().angle_between(q) * 10.0 <= 1e-4);
        // a constant rotation channel in a clip: written short, checked from the bytes
        let mut t = String::from(
            "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
             JOINT Spine\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
             JOINT Head\n{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
             End Site\n{\nOFFSET 0 0.5 0\n}\n}\n}\n}\nMOTION\nFrames: 30\nFrame Time: 0.0333333\n",
        );
        for i in 0..30 {
            let a = (i as f64 * 0.2).sin() * 20.0;
            t.push_str(&format!(
                "0 0 0 {a:.4} 0 0 12.3456 7.891 -3.21 {a:.4} 0 0\n"
            ));
        }
        let bvh = parse(t.as_bytes(), &ParseOptions::default()).unwrap();
        let conv = Conversion::new(1.0, UpAxis::Y);
        let height = bvh2gltf_bvh::fk::height(&bvh);
        let out = build(&bvh, &conv, "t", &plain_options(0.001 * height)).unwrap();
        let (glb, pct) = written_max_pct(&bvh, &out.model, &conv, height);
        assert!(pct <= 0.1, "{pct}");
        let (json_bytes, _) = bvh2gltf_runtime::meshopt::read_glb(&glb).unwrap();
        let doc: serde_json::Value = serde_json::from_slice(json_bytes).unwrap();
        let spine = doc["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["name"] == "Spine")
            .unwrap();
        let c: Vec<String> = spine["rotation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.to_string())
            .collect();
        // (the Spine turns the Head's 1.5 units: 1e-5 moves them by under 1e-4, the limit at
        // this bound's translation step of 1e-5)
        let places = |x: &String| x.split('.').nth(1).map_or(0, str::len);
        assert_eq!(c.iter().filter(|x| places(x) <= 5).count(), 3, "{c:?}");
        let exact = animation::build(&bvh, &conv, &[0], "t", &[]);
        let e = exact.nodes.iter().find(|n| n.name == "Spine").unwrap();
        assert!(
            e.rotation
                .iter()
                .filter(|x| x.to_string().len() > 8)
                .count()
                >= 3
        );
    }

    #[test]
    fn static_translations_are_written_at_a_thousandth_of_the_tolerance() {
        // a body 15.7 units tall at 0.1 %: the fits aim at 0.0155 units, so offsets and
        // constant channels go to multiples of 1e-5 (the exact file keeps every digit)
        let mut t = String::from(
            "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
             JOINT Spine\n{\nOFFSET 0.00000123 10.71828183 -3.25432198\nCHANNELS 3 Zrotation Xrotation Yrotation\n\
             End Site\n{\nOFFSET 0 5 0\n}\n}\n}\nMOTION\nFrames: 30\nFrame Time: 0.0333333\n",
        );
        for i in 0..30 {
            let a = (i as f64 * 0.2).sin() * 20.0;
            // Xposition barely moves (the fit folds it, preferring the rounded mean); the
            // others are constant (the first frame's value)
            let x = 1.23456789 + 3e-7 * (i as f64).sin();
            t.push_str(&format!(
                "{x:.9} 0.00000042 -7.65432198 {a:.4} 0 0 0 {a:.4} 0\n"
            ));
        }
        let bvh = parse(t.as_bytes(), &ParseOptions::default()).unwrap();
        let conv = Conversion::new(1.0, UpAxis::Y);
        let height = bvh2gltf_bvh::fk::height(&bvh);
        assert!((height - 15.72).abs() < 0.1, "{height}");
        let opts = plain_options(0.001 * height);
        let out = build(&bvh, &conv, "t", &opts).unwrap();
        let node = |m: &Model, name: &str| {
            m.nodes
                .iter()
                .find(|n| n.name == name)
                .map(|n| n.translation)
                .unwrap()
        };
        assert_eq!(node(&out.model, "Spine"), [0.0, 10.71828, -3.25432]);
        assert_eq!(node(&out.model, "Hips"), [1.23457, 0.0, -7.65432]);
        assert_eq!(out.stats.folded, 1, "the Hips translation: moving, folded");
        // the inverse bind matrices are those of the written rest pose: the Spine's undoes
        // the rounded offsets (the root's OFFSET is 0)
        let spine = out
            .model
            .nodes
            .iter()
            .position(|n| n.name == "Spine")
            .unwrap();
        assert_eq!(
            out.model.inverse_bind[spine][12..15],
            [0.0, -10.71828, 3.25432]
        );
        let exact = animation::build(&bvh, &conv, &[0], "t", &[]);
        assert_eq!(node(&exact, "Spine"), [0.00000123, 10.718282, -3.254322]);
        assert_eq!(
            exact.inverse_bind[spine][12..15],
            [-0.00000123, -10.718282, 3.254322]
        );
        // written short, and within the bound from the bytes
        let (glb, pct) = written_max_pct(&bvh, &out.model, &conv, height);
        let text = String::from_utf8_lossy(&glb);
        assert!(text.contains("[0,10.71828,-3.25432]"), "{text}");
        assert!(pct <= 0.1, "{pct}");
        assert_eq!(translation_quantum(0.0155), 1e-5);
        assert_eq!(translation_quantum(1.0), 1e-3);
        assert_eq!(translation_quantum(2e6), 1e3);
        assert_eq!(translation_quantum(-1.0), 0.0);
        assert_eq!(round_to([1234.5, -0.4, 12.0], 10.0), [1230.0, 0.0, 10.0]);
        assert_eq!(
            round_to([-1e-9, 0.1234567, 7.0], 1e-6),
            [0.0, 0.123457, 7.0]
        );
        assert_eq!(round_to([0.1234567, 1.0, 2.0], 0.0), [0.1234567, 1.0, 2.0]);
        assert_eq!(
            round_to([0.1234567, 1.0, 2.0], f64::NAN),
            [0.1234567, 1.0, 2.0]
        );
        assert_eq!(translation_quantum(0.0), 0.0);
        assert_eq!(translation_quantum(f64::NAN), 0.0);
    }

    #[test]
    fn tolerances_parse_with_units() {
        assert_eq!("0.1%".parse(), Ok(Tolerance::HeightShare(0.001)));
        assert_eq!("2mm".parse(), Ok(Tolerance::Length(0.002)));
        assert_eq!("0.5cm".parse(), Ok(Tolerance::Length(0.005)));
        assert_eq!("0.004m".parse(), Ok(Tolerance::Length(0.004)));
        assert!("0.1".parse::<Tolerance>().is_err());
        assert!("-1%".parse::<Tolerance>().is_err());
        assert!("nan%".parse::<Tolerance>().is_err());
    }

    #[test]
    fn quantized_keys_stay_within_the_chord_the_fit_skips_by() {
        // what `retract_unless_over` relies on: a unit rotation and its int16 key, normalized, are
        // within QUANTIZED_CHORD (as 4-vectors, up to sign). The bound is the proven one with
        // a margin; the worst case sampled is about 3.4e-5, beyond half a rounding step
        // (1.5e-5), so the samples do reach keys rounded off their nearest grid point.
        let mut rng = bvh2gltf_core::rng::Rng::new(11u64);
        let mut r = || rng.signed_unit();
        let mut worst = 0.0f64;
        for i in 0..300_000 {
            let mut c = [r(), r(), r(), r()];
            if i % 5 == 0 {
                c[i % 4] = 0.0;
            }
            let q = DQuat::from_xyzw(c[0], c[1], c[2], c[3]).normalize();
            if !q.is_finite() {
                continue;
            }
            let near = (i % 2 == 0).then(|| DQuat::from_xyzw(r(), r(), r(), r()));
            let k = quantize(q, near).value.normalize();
            let d = (k - q).length().min((k + q).length());
            assert!(d <= QUANTIZED_CHORD, "{q}: {d}");
            worst = worst.max(d);
        }
        assert!(worst > 1.5e-5, "{worst}");
    }

    #[test]
    fn a_track_played_with_its_slerps_set_up_once_per_key_pair_plays_the_same_bits() {
        // keys far apart, close, within the lerp threshold, across hemispheres, and a segment
        // of one frame; frames at and between keys, on 120 fps float32 times
        let times: Vec<f32> = (0..400).map(|i| key_time(i, 1.0 / 120.0)).collect();
        let frames: Vec<usize> = vec![0, 1, 7, 8, 30, 31, 90, 170, 171, 250, 399];
        let mut keys: Vec<QKey> = Vec::new();
        for (k, _) in frames.iter().enumerate() {
            let x = k as f64;
            let q = DQuat::from_euler(glam::EulerRot::ZYX, x * 0.9, x * 0.31, -x * 0.2);
            let q = match k % 4 {
                1 => keys[k - 1].value.normalize() * DQuat::from_rotation_x(1e-7),
                3 => -q,
                _ => q,
            };
            keys.push(quantize(q, None));
        }
        let bits = |v: &[DQuat]| -> Vec<[u64; 4]> {
            v.iter().map(|q| q.to_array().map(f64::to_bits)).collect()
        };
        let each = play(Times::own(&times), &frames, &keys, |a, b, u| {
            playback::slerp_norm(a.value, b.value, u)
        });
        assert_eq!(
            bits(&play_rot(Times::own(&times), &frames, &keys)),
            bits(&each)
        );
    }

    #[test]
    fn log_of_a_rotation_is_its_rotation_vector() {
        let v = DVec3::new(0.3, -0.2, 0.9);
        let r = log_q(DQuat::from_scaled_axis(v));
        assert!((r - v).length() < 1e-12);
        let r = log_q(-DQuat::from_scaled_axis(v));
        assert!((r - v).length() < 1e-12);
    }
}

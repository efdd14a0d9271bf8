//! Feature-point (keyframe) detection on end-effector trajectories.
//!
//! This is stage 2 of the paper's simplification (section 3.2.2): a frame is a
//! *feature point* when the motion direction of an end effector changes there by
//! more than a threshold angle. If any effector marks a frame, the whole frame is
//! kept; the first and the last frame are always kept. Everything in between is
//! later restored by linear interpolation between kept frames.
//!
//! # Indexing convention
//!
//! For a trajectory `p_0 .. p_{n-1}` the motion vector of frame `i >= 1` is
//! `v_i = p_i - p_{i-1}`, the segment *arriving* at frame `i`. A direction change
//! "at frame `i`" compares `v_i` (arriving) with `v_{i+1}` (leaving), so only the
//! interior frames `1 ..= n-2` can be marked, and the marked frame is the corner of
//! the polyline: a sharp 90-degree turn at frame `k` yields a key at exactly `k`,
//! which is the frame linear interpolation needs to reproduce the turn.
//!
//! # Detectors
//!
//! * [`Detector::Paper`] follows equation (9) literally: the direction of a motion
//!   vector is `theta = acos(y / r)`, `phi = atan2(x, z)`, and frame `i` is a
//!   feature when `|Δtheta|` or the wrapped `|Δphi|` exceeds the threshold. There
//!   is no speed floor, and a zero vector gets `theta = 0`, `phi = atan2(0, 0)`, so
//!   sensor noise on a resting effector marks features — the paper's weak point,
//!   kept on purpose so it can be measured.
//! * [`Detector::Angle`] uses the true angle between `v_i` and `v_{i+1}`,
//!   `atan2(|v_i × v_{i+1}|, v_i · v_{i+1})`, and skips the pair when either vector
//!   is shorter than `speed_floor * height` (its direction is noise).
//! * [`Detector::AngleSinceKey`] compares `v_{i+1}` with a per-effector reference
//!   direction: the motion vector leaving the last kept frame. When the angle
//!   exceeds the threshold, frame `i` is a feature. Whenever a frame is kept (by
//!   any effector), *every* effector's reference resets to its own vector leaving
//!   that frame, because restoration interpolates all effectors between the same
//!   kept frames. This catches slow, steady curves that `Angle` misses. If the
//!   vector leaving the kept frame is below the speed floor, the reference is taken
//!   from the next vector that is at or above the floor.
//!
//! # Starting and stopping (Angle and AngleSinceKey)
//!
//! A stop or a start is a feature of the motion even though no direction is
//! defined at rest. Each effector carries a moving/resting state per motion vector,
//! with hysteresis so that speed hovering around the floor does not flicker:
//! a resting effector becomes moving when `|v| >= floor`, a moving one becomes
//! resting only when `|v| < floor / 2` (the state of the first vector is
//! `|v_1| >= floor`). When the state of `v_{i+1}` differs from that of `v_i`,
//! frame `i` is marked. So for "rest, move, rest" the start key is the **last
//! resting frame** (the frame the motion leaves) and the stop key is the **first
//! resting frame** (the frame the motion arrives at): exactly the two corners that
//! linear interpolation needs to restore the rest-move-rest profile.
//!
//! # Robustness
//!
//! * The frame count is the length of the longest trajectory; a shorter
//!   trajectory's missing frames are treated like non-finite positions.
//! * A motion vector that is not finite (a NaN/infinite position at either end, or
//!   an overflowing difference) carries no information: every comparison involving
//!   it is skipped (no feature, for every detector) and it does not change the
//!   moving/resting state, which resumes from the last finite vector.
//! * A non-finite, zero or negative `speed_floor * height` means a floor of 0 (no
//!   pair skipped, no rest state). A NaN threshold marks nothing.
//! * The pass is deterministic, never panics, and costs O(frames × effectors).

use glam::DVec3;
use std::fmt;
use std::str::FromStr;

/// Which detector to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Detector {
    /// The paper's section 3.2.2: spherical direction (polar acos(y/r), azimuth atan2(x,z)) of consecutive motion vectors.
    Paper,
    /// Angle between successive motion vectors, ignoring motion slower than a speed floor.
    Angle,
    /// Angle between the current motion vector and the direction at the last kept feature, with a speed floor (catches slow curves).
    AngleSinceKey,
}

impl Detector {
    /// All detectors, in declaration order.
    pub const ALL: [Detector; 3] = [Detector::Paper, Detector::Angle, Detector::AngleSinceKey];

    /// The detector's command-line name (`paper`, `angle`, `angle-since-key`).
    pub fn name(self) -> &'static str {
        match self {
            Detector::Paper => "paper",
            Detector::Angle => "angle",
            Detector::AngleSinceKey => "angle-since-key",
        }
    }
}

impl fmt::Display for Detector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error returned when parsing an unknown detector name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownDetector(pub String);

impl fmt::Display for UnknownDetector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown detector `{}` (expected paper, angle or angle-since-key)",
            self.0
        )
    }
}

impl std::error::Error for UnknownDetector {}

impl FromStr for Detector {
    type Err = UnknownDetector;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "paper" => Ok(Detector::Paper),
            "angle" => Ok(Detector::Angle),
            "angle-since-key" | "anglesincekey" => Ok(Detector::AngleSinceKey),
            _ => Err(UnknownDetector(s.to_string())),
        }
    }
}

impl<'de> serde::Deserialize<'de> for Detector {
    /// A detector name, as [`FromStr`] reads it.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = <String as serde::Deserialize>::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Settings for feature detection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureSettings {
    /// Which detector to run.
    pub detector: Detector,
    /// Direction change (degrees) that must be exceeded for a frame to be a feature.
    pub threshold_deg: f64,
    /// Speed floor as a fraction of the skeleton height per frame (e.g. 1e-3); ignored by `Paper`.
    pub speed_floor: f64,
}

impl Default for FeatureSettings {
    /// `AngleSinceKey`, 30 degrees, speed floor 1e-3 of height per frame (measured; see
    /// docs/FEATURES.md, produced by `bvh2gltf sweep`).
    ///
    /// * `AngleSinceKey`: on the 47-file corpus at 30 degrees it removes 52 % of frames at a mean
    ///   error of 0.15 % of height, against 60 % at 0.70 % for `Angle` and 31 % at 0.44 % for
    ///   `Paper`; at any removal rate it has the lowest error, and it bounds the worst file best
    ///   (slow curves are caught because the direction is compared with the last kept frame).
    /// * 30 degrees: the paper recommends 30-40 degrees; at 40 the mean error grows by half
    ///   (0.21 %) for 5 points more removed, so 30 is the default.
    /// * 1e-3 of height per frame: 1.7 mm/frame for a 1.7 m skeleton, about 5 cm/s at 30 fps —
    ///   slower than deliberate motion of a head, hand or foot, yet about ten times typical
    ///   mocap jitter (~0.1 mm), so rest noise never reaches it (the rest threshold is half of
    ///   it). Floors from 1e-4 to 3e-3 trade removal for error along the same curve.
    fn default() -> Self {
        FeatureSettings {
            detector: Detector::AngleSinceKey,
            threshold_deg: 30.0,
            speed_floor: 1e-3,
        }
    }
}

/// Kept frame indices (sorted, unique; always includes 0 and n-1 when n>0) and, per frame, which effectors marked it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FeaturePoints {
    /// Kept frame indices, sorted and unique; `[0, .., n-1]` when n > 1, `[0]` when n == 1, empty when n == 0.
    pub frames: Vec<usize>,
    /// For each kept frame, the sorted effector indices that marked it (always empty for the first and last frame).
    pub marked_by: Vec<Vec<usize>>,
}

impl FeaturePoints {
    /// Number of kept frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when no frame is kept (only for an empty clip).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

/// Hysteresis: a moving effector becomes resting below this fraction of the floor.
const REST_FRACTION: f64 = 0.5;

/// Per-effector state carried through the forward pass.
#[derive(Clone, Copy, Default)]
struct Track {
    /// Moving/resting state of the last finite motion vector (None before the first).
    moving: Option<bool>,
    /// AngleSinceKey reference direction (None while undefined, e.g. at rest).
    reference: Option<DVec3>,
}

/// Detects feature frames: a frame is kept when any effector's motion direction changes by more than the threshold there; first and last frames are always kept.
pub fn detect(
    trajectories: &[Vec<DVec3>],
    height: f64,
    settings: &FeatureSettings,
) -> FeaturePoints {
    let n = trajectories.iter().map(Vec::len).max().unwrap_or(0);
    let mut out = FeaturePoints::default();
    if n == 0 {
        return out;
    }
    out.frames.push(0);
    out.marked_by.push(Vec::new());
    if n == 1 {
        return out;
    }

    let floor = settings.speed_floor * height;
    let floor = if floor.is_finite() && floor > 0.0 {
        floor
    } else {
        0.0
    };
    let threshold = settings.threshold_deg;
    let detector = settings.detector;

    // prev[e] = v_i, next[e] = v_{i+1}; None when not finite.
    let mut prev: Vec<Option<DVec3>> = trajectories.iter().map(|t| motion(t, 1)).collect();
    let mut next: Vec<Option<DVec3>> = vec![None; trajectories.len()];
    let mut tracks: Vec<Track> = prev
        .iter()
        .map(|v| Track {
            moving: v.map(|v| v.length() >= floor),
            reference: v.filter(|v| v.length() >= floor),
        })
        .collect();
    let mut marks: Vec<usize> = Vec::new();

    for i in 1..n - 1 {
        marks.clear();
        for (e, traj) in trajectories.iter().enumerate() {
            let a = prev[e];
            let b = motion(traj, i + 1);
            next[e] = b;
            let marked = match detector {
                Detector::Paper => match (a, b) {
                    (Some(a), Some(b)) => paper_change(a, b, threshold),
                    _ => false,
                },
                Detector::Angle => {
                    let transition = update_state(&mut tracks[e], b, floor);
                    let turn = match (a, b) {
                        (Some(a), Some(b)) if a.length() >= floor && b.length() >= floor => {
                            angle_deg(a, b) > threshold
                        }
                        _ => false,
                    };
                    transition || turn
                }
                Detector::AngleSinceKey => {
                    let transition = update_state(&mut tracks[e], b, floor);
                    let turn = match b {
                        Some(b) if b.length() >= floor => match tracks[e].reference {
                            Some(r) => angle_deg(r, b) > threshold,
                            None => {
                                tracks[e].reference = Some(b);
                                false
                            }
                        },
                        _ => false,
                    };
                    transition || turn
                }
            };
            if marked {
                marks.push(e);
            }
        }
        if !marks.is_empty() {
            out.frames.push(i);
            out.marked_by.push(marks.clone());
            if detector == Detector::AngleSinceKey {
                for (track, v) in tracks.iter_mut().zip(&next) {
                    track.reference = v.filter(|v| v.length() >= floor);
                }
            }
        }
        std::mem::swap(&mut prev, &mut next);
    }

    out.frames.push(n - 1);
    out.marked_by.push(Vec::new());
    out
}

/// Motion vector `v_i = p_i - p_{i-1}`, or None if a position is missing or the result is not finite.
fn motion(traj: &[DVec3], i: usize) -> Option<DVec3> {
    let a = *traj.get(i.checked_sub(1)?)?;
    let b = *traj.get(i)?;
    let v = b - a;
    v.is_finite().then_some(v)
}

/// Advances the moving/resting state with the vector `v` (leaving the current frame); true on a transition.
fn update_state(track: &mut Track, v: Option<DVec3>, floor: f64) -> bool {
    let Some(v) = v else {
        return false;
    };
    let speed = v.length();
    let now = match track.moving {
        None => speed >= floor,
        Some(true) => speed >= floor * REST_FRACTION,
        Some(false) => speed >= floor,
    };
    let transition = track.moving == Some(!now);
    track.moving = Some(now);
    transition
}

/// Angle between two vectors in degrees, `atan2(|a × b|, a · b)`; 0 if either is zero.
fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b)).to_degrees()
}

/// The paper's spherical direction `(theta, phi)` in degrees; `r = 0` gives `theta = 0`.
fn spherical_deg(v: DVec3) -> (f64, f64) {
    let r = v.length();
    let theta = if r > 0.0 {
        (v.y / r).clamp(-1.0, 1.0).acos()
    } else {
        0.0
    };
    let phi = v.x.atan2(v.z);
    (theta.to_degrees(), phi.to_degrees())
}

/// Wraps an angle in degrees into (-180, 180].
fn wrap_deg(d: f64) -> f64 {
    let w = d.rem_euclid(360.0);
    if w > 180.0 {
        w - 360.0
    } else {
        w
    }
}

/// The paper's test: `|Δtheta| > threshold` or `|wrapped Δphi| > threshold`.
fn paper_change(a: DVec3, b: DVec3, threshold: f64) -> bool {
    let (ta, pa) = spherical_deg(a);
    let (tb, pb) = spherical_deg(b);
    (tb - ta).abs() > threshold || wrap_deg(pb - pa).abs() > threshold
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEIGHT: f64 = 1.7;

    /// Fixed-seed linear congruential generator (Knuth MMIX constants).
    use bvh2gltf_core::rng::Rng;

    /// A vector with components uniform in [-a, a).
    fn jitter(rng: &mut Rng, a: f64) -> DVec3 {
        DVec3::new(
            rng.signed_unit() * a,
            rng.signed_unit() * a,
            rng.signed_unit() * a,
        )
    }

    fn settings(detector: Detector, threshold_deg: f64) -> FeatureSettings {
        FeatureSettings {
            detector,
            threshold_deg,
            ..FeatureSettings::default()
        }
    }

    fn frames(trajs: &[Vec<DVec3>], detector: Detector, threshold: f64) -> Vec<usize> {
        detect(trajs, HEIGHT, &settings(detector, threshold)).frames
    }

    fn line(n: usize, start: DVec3, step: DVec3) -> Vec<DVec3> {
        (0..n).map(|i| start + step * i as f64).collect()
    }

    /// Moves +X for `k` frames, then +Z.
    fn turn_at(n: usize, k: usize, step: f64) -> Vec<DVec3> {
        (0..n)
            .map(|i| {
                if i <= k {
                    DVec3::new(i as f64 * step, 0.0, 0.0)
                } else {
                    DVec3::new(k as f64 * step, 0.0, (i - k) as f64 * step)
                }
            })
            .collect()
    }

    /// Horizontal circle of radius `r`, turning `deg` degrees per frame.
    fn circle(n: usize, r: f64, deg: f64) -> Vec<DVec3> {
        (0..n)
            .map(|i| {
                let a = (i as f64 * deg).to_radians();
                DVec3::new(r * a.cos(), 1.0, r * a.sin())
            })
            .collect()
    }

    fn noisy_rest(n: usize, seed: u64, amp: f64) -> Vec<DVec3> {
        let mut rng = Rng::new(seed);
        let base = DVec3::new(0.2, 1.5, 0.1);
        (0..n).map(|_| base + jitter(&mut rng, amp)).collect()
    }

    /// Rests for `rest` frames, moves in a straight line for `moving` frames, rests for `rest` frames.
    fn rest_move_rest(rest: usize, moving: usize, step: DVec3) -> Vec<DVec3> {
        let n = rest + moving + rest;
        let base = DVec3::new(0.1, 0.9, -0.3);
        (0..n)
            .map(|i| {
                let k = i.saturating_sub(rest - 1).min(moving);
                base + step * k as f64
            })
            .collect()
    }

    #[test]
    fn straight_line_keeps_only_ends() {
        let t = vec![line(
            50,
            DVec3::new(0.3, 0.1, -0.2),
            DVec3::new(0.01, 0.004, -0.007),
        )];
        for d in Detector::ALL {
            assert_eq!(frames(&t, d, 30.0), vec![0, 49], "{d}");
            // Even a tiny threshold: the direction is constant.
            assert_eq!(frames(&t, d, 1.0), vec![0, 49], "{d} at 1 deg");
        }
    }

    #[test]
    fn sharp_turn_is_keyed_at_the_corner() {
        let t = vec![turn_at(40, 20, 0.02)];
        for d in Detector::ALL {
            let fp = detect(&t, HEIGHT, &settings(d, 30.0));
            assert_eq!(fp.frames, vec![0, 20, 39], "{d}");
            assert_eq!(fp.marked_by, vec![vec![], vec![0], vec![]], "{d}");
        }
        // 90 degrees is not *more* than 90: nothing marked at a 90 threshold.
        assert_eq!(frames(&t, Detector::Angle, 90.0), vec![0, 39]);
        assert_eq!(frames(&t, Detector::Angle, 89.0), vec![0, 20, 39]);
    }

    #[test]
    fn rest_noise_marks_nothing_with_speed_floor_but_many_with_paper() {
        let n = 100;
        let t = vec![noisy_rest(n, 0x5eed, 1e-4)];
        assert_eq!(frames(&t, Detector::Angle, 30.0), vec![0, n - 1]);
        assert_eq!(frames(&t, Detector::AngleSinceKey, 30.0), vec![0, n - 1]);
        // The paper's weakness: noise directions are random, so most frames are "features".
        let paper = frames(&t, Detector::Paper, 30.0);
        assert!(paper.len() > n / 2, "paper kept only {}", paper.len());
        // Even at 90 degrees the paper keeps a lot of noise.
        assert!(frames(&t, Detector::Paper, 90.0).len() > n / 10);
    }

    #[test]
    fn near_vertical_motion_breaks_paper_azimuth() {
        // Straight vertical motion with 10 um lateral noise: phi is noise.
        let mut rng = Rng::new(7);
        let t = vec![(0..60)
            .map(|i| DVec3::new(0.0, 0.01 * i as f64, 0.0) + jitter(&mut rng, 1e-5))
            .collect::<Vec<_>>()];
        assert_eq!(frames(&t, Detector::Angle, 30.0), vec![0, 59]);
        assert_eq!(frames(&t, Detector::AngleSinceKey, 30.0), vec![0, 59]);
        assert!(frames(&t, Detector::Paper, 30.0).len() > 20);
    }

    #[test]
    fn slow_circle_caught_only_by_angle_since_key() {
        let n = 90;
        let t = vec![circle(n, 1.0, 2.0)];
        assert_eq!(frames(&t, Detector::Angle, 30.0), vec![0, n - 1]);
        assert_eq!(frames(&t, Detector::Paper, 30.0), vec![0, n - 1]);

        let f = frames(&t, Detector::AngleSinceKey, 30.0);
        assert!(f.len() >= 7, "{f:?}");
        let (last, rest) = f.split_last().unwrap();
        assert_eq!(*last, n - 1);
        for w in rest.windows(2) {
            assert!((14..=16).contains(&(w[1] - w[0])), "{f:?}");
        }
        // The final gap runs into the forced last frame, so it may be shorter.
        assert!(n - 1 - rest.last().unwrap() <= 16, "{f:?}");
    }

    #[test]
    fn start_and_stop_are_keyed() {
        // Rest frames 0..=19, move frames 19..=39, rest frames 39..=59.
        let t = vec![rest_move_rest(20, 20, DVec3::new(0.01, 0.002, 0.005))];
        assert_eq!(t[0].len(), 60);
        // Start key = last resting frame (19), stop key = first resting frame (39).
        let want = vec![0, 19, 39, 59];
        assert_eq!(frames(&t, Detector::Angle, 30.0), want);
        assert_eq!(frames(&t, Detector::AngleSinceKey, 30.0), want);
        let fp = detect(&t, HEIGHT, &FeatureSettings::default());
        assert_eq!(fp.marked_by, vec![vec![], vec![0], vec![0], vec![]]);
    }

    #[test]
    fn paper_treats_zero_vectors_literally() {
        assert_eq!(spherical_deg(DVec3::ZERO), (0.0, 0.0));
        // Exact rest: zero vectors all read (0, 0), so nothing in the rest phases; the
        // jump from theta = 0 to the moving direction marks the start and the stop.
        let t = vec![rest_move_rest(20, 20, DVec3::new(0.01, 0.002, 0.005))];
        assert_eq!(frames(&t, Detector::Paper, 30.0), vec![0, 19, 39, 59]);
    }

    #[test]
    fn hysteresis_ignores_speed_hovering_around_the_floor() {
        let floor = FeatureSettings::default().speed_floor * HEIGHT;
        let dir = DVec3::new(0.6, 0.0, 0.8);
        // Rest for frames 0..=9, then speed alternates 1.3 and 0.7 times the floor.
        let mut p = DVec3::new(0.0, 1.0, 0.0);
        let mut t = vec![p; 10];
        for k in 0..40 {
            let s = if k % 2 == 0 { 1.3 } else { 0.7 };
            p += dir * (s * floor);
            t.push(p);
        }
        let n = t.len();
        let t = vec![t];
        for d in [Detector::Angle, Detector::AngleSinceKey] {
            assert_eq!(frames(&t, d, 30.0), vec![0, 9, n - 1], "{d}");
        }
        // Dropping below half the floor is a real stop/start: every frame is a transition.
        let mut p = DVec3::ZERO;
        let mut t = vec![p];
        for k in 0..20 {
            let s = if k % 2 == 0 { 1.3 } else { 0.3 };
            p += dir * (s * floor);
            t.push(p);
        }
        let f = frames(&[t], Detector::Angle, 30.0);
        assert_eq!(f, (0..=20).collect::<Vec<_>>());
    }

    #[test]
    fn any_effector_keeps_the_frame_and_is_listed() {
        let n = 40;
        let e0 = turn_at(n, 25, 0.01);
        let e1 = turn_at(n, 10, 0.02);
        let e2 = {
            // Moves +Z, turns to -X at frame 25.
            (0..n)
                .map(|i| {
                    let i = i as f64;
                    if i <= 25.0 {
                        DVec3::new(0.0, 0.5, 0.01 * i)
                    } else {
                        DVec3::new(-0.01 * (i - 25.0), 0.5, 0.25)
                    }
                })
                .collect()
        };
        let e3 = noisy_rest(n, 99, 1e-4);
        let e4 = line(n, DVec3::ZERO, DVec3::new(0.0, 0.01, 0.01));
        let t = vec![e0, e1, e2, e3, e4];
        for d in [Detector::Angle, Detector::AngleSinceKey] {
            let fp = detect(&t, HEIGHT, &settings(d, 30.0));
            assert_eq!(fp.frames, vec![0, 10, 25, 39], "{d}");
            assert_eq!(
                fp.marked_by,
                vec![vec![], vec![1], vec![0, 2], vec![]],
                "{d}"
            );
        }
    }

    #[test]
    fn angle_since_key_resets_every_effector_at_any_kept_frame() {
        let n = 60;
        // Effector 0: slow circle (2 deg/frame); effector 1: sharp turn at frame 10.
        let t = vec![circle(n, 1.0, 2.0), turn_at(n, 10, 0.02)];
        let f = frames(&t, Detector::AngleSinceKey, 30.0);
        assert_eq!(f[1], 10, "{f:?}");
        // Without the reset the circle would key at 15/16; with it, 15..16 frames after 10.
        assert!((25..=26).contains(&f[2]), "{f:?}");
        assert!(!f.contains(&15) && !f.contains(&16), "{f:?}");
        // Alone, the circle keys at 15 or 16.
        let alone = frames(&t[..1], Detector::AngleSinceKey, 30.0);
        assert!((15..=16).contains(&alone[1]), "{alone:?}");
    }

    #[test]
    fn threshold_sweep_is_monotone_on_random_walk() {
        let mut rng = Rng::new(42);
        let walks: Vec<Vec<DVec3>> = (0..3)
            .map(|_| {
                let mut p = DVec3::ZERO;
                (0..500)
                    .map(|_| {
                        p += jitter(&mut rng, 0.01);
                        p
                    })
                    .collect()
            })
            .collect();
        for t in [&walks[..1], &walks[..]] {
            let mut previous: Option<Vec<usize>> = None;
            let mut counts = Vec::new();
            for thr in (10..=90).step_by(10) {
                let f = frames(t, Detector::Angle, thr as f64);
                if let Some(prev) = &previous {
                    assert!(f.len() <= prev.len(), "{thr}: {} > {}", f.len(), prev.len());
                    assert!(f.iter().all(|k| prev.contains(k)), "{thr}: not a subset");
                }
                counts.push(f.len());
                previous = Some(f);
            }
            assert!(counts[0] > 450, "{counts:?}");
            if t.len() == 1 {
                // One effector: the sweep must actually thin the keys out.
                assert!(counts[8] < counts[0] * 3 / 4, "{counts:?}");
            }
        }
    }

    #[test]
    fn first_and_last_frames_and_degenerate_sizes() {
        for d in Detector::ALL {
            let s = settings(d, 30.0);
            assert_eq!(detect(&[], HEIGHT, &s), FeaturePoints::default());
            assert!(detect(&[vec![]], HEIGHT, &s).is_empty());
            let one = detect(&[vec![DVec3::ONE]], HEIGHT, &s);
            assert_eq!(one.frames, vec![0]);
            assert_eq!(one.marked_by, vec![Vec::<usize>::new()]);
            let two = detect(&[vec![DVec3::ZERO, DVec3::ONE]], HEIGHT, &s);
            assert_eq!(two.frames, vec![0, 1]);
            assert_eq!(two.marked_by.len(), 2);
        }
    }

    #[test]
    fn non_finite_positions_are_skipped() {
        let mut t = line(40, DVec3::ZERO, DVec3::new(0.01, 0.0, 0.02));
        t[20] = DVec3::new(f64::NAN, 0.0, 0.0);
        t[30] = DVec3::splat(f64::INFINITY);
        let t = vec![t];
        for d in Detector::ALL {
            assert_eq!(frames(&t, d, 30.0), vec![0, 39], "{d}");
        }
        // A trajectory that is NaN throughout marks nothing.
        let nan = vec![vec![DVec3::NAN; 10]];
        for d in Detector::ALL {
            assert_eq!(frames(&nan, d, 30.0), vec![0, 9], "{d}");
        }
    }

    #[test]
    fn hostile_inputs_do_not_panic() {
        let mut rng = Rng::new(3);
        let walk: Vec<DVec3> = (0..50).map(|_| jitter(&mut rng, 1.0)).collect();
        let huge: Vec<DVec3> = (0..10)
            .map(|i| DVec3::splat(if i % 2 == 0 { f64::MAX } else { -f64::MAX }))
            .collect();
        let ragged = vec![walk.clone(), walk[..7].to_vec(), vec![], huge];
        for d in Detector::ALL {
            for h in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-300] {
                for thr in [f64::NAN, -1.0, 0.0, 180.0, f64::INFINITY] {
                    for floor in [f64::NAN, -1.0, 0.0, 1e9] {
                        let s = FeatureSettings {
                            detector: d,
                            threshold_deg: thr,
                            speed_floor: floor,
                        };
                        let fp = detect(&ragged, h, &s);
                        assert_eq!(fp.frames.first(), Some(&0));
                        assert_eq!(fp.frames.last(), Some(&49));
                        assert!(fp.frames.windows(2).all(|w| w[0] < w[1]));
                        assert_eq!(fp.frames.len(), fp.marked_by.len());
                    }
                }
            }
        }
        // NaN threshold marks nothing.
        let s = FeatureSettings {
            threshold_deg: f64::NAN,
            ..FeatureSettings::default()
        };
        assert_eq!(detect(&[walk], HEIGHT, &s).frames, vec![0, 49]);
    }

    #[test]
    fn deterministic() {
        let mut rng = Rng::new(11);
        let t: Vec<Vec<DVec3>> = (0..5)
            .map(|_| (0..200).map(|_| jitter(&mut rng, 0.05)).collect())
            .collect();
        for d in Detector::ALL {
            let s = settings(d, 30.0);
            assert_eq!(detect(&t, HEIGHT, &s), detect(&t, HEIGHT, &s));
        }
    }

    #[test]
    fn paper_wraps_azimuth() {
        // Azimuth going from +179 to -179 degrees is a 2-degree change, not 358.
        let a = DVec3::new(1f64.to_radians().sin(), 0.0, -1f64.to_radians().cos());
        let b = DVec3::new(-(1f64.to_radians().sin()), 0.0, -1f64.to_radians().cos());
        assert!(!paper_change(a, b, 30.0));
        assert!((wrap_deg(-180.0) - 180.0).abs() < 1e-12);
        assert!((wrap_deg(180.0) - 180.0).abs() < 1e-12);
        assert!((wrap_deg(-358.0) - 2.0).abs() < 1e-9);
        // theta change alone triggers: horizontal to 45 degrees up, same azimuth.
        assert!(paper_change(DVec3::X, DVec3::new(1.0, 1.0, 0.0), 30.0));
        assert!(!paper_change(
            DVec3::X,
            DVec3::new(1.0, 1.0, 0.0),
            45.0 + 1e-9
        ));
    }

    #[test]
    fn detector_names_round_trip() {
        for d in Detector::ALL {
            assert_eq!(d.name().parse::<Detector>(), Ok(d));
            assert_eq!(d.to_string(), d.name());
        }
        assert_eq!("Angle_Since_Key".parse(), Ok(Detector::AngleSinceKey));
        assert!("bogus".parse::<Detector>().is_err());
    }

    #[test]
    fn default_settings() {
        let s = FeatureSettings::default();
        assert_eq!(s.detector, Detector::AngleSinceKey);
        assert_eq!(s.threshold_deg, 30.0);
        assert_eq!(s.speed_floor, 1e-3);
    }
}

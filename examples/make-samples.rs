//! Generates the project's own sample BVH clips in `samples/`.
//!
//! ```text
//! cargo run --example make-samples            # writes into <crate root>/samples
//! cargo run --example make-samples -- OUT_DIR # writes somewhere else
//! ```
//!
//! Everything here is procedural and std-only, so the clips are the project's own work (no
//! third-party motion data) and the output is byte-identical on every run: no randomness, and every
//! number is rounded to 4 decimals (the only thing that could in principle move a last digit is a
//! platform whose libm `sin`/`cos` round differently). After writing, the example reads every file back with a tiny
//! BVH reader of its own, checks that it is well formed, and checks two numeric properties
//! (the Z-up walk is the Y-up walk rotated, and the mixed-channel file reproduces the motion it
//! was generated from). It panics if any check fails.
//!
//! Conventions shared by all clips: centimetres, a humanoid about 170 cm tall, 30 fps. The Y-up
//! clips have +Y up, the character facing +Z, its left side at +X. A joint's rotation is the product
//! of its rotation channels in the order written (`CHANNELS 3 Zrotation Xrotation Yrotation` means
//! R = Rz * Rx * Ry), and position channels are the joint's local translation: they replace the
//! OFFSET, whatever their place in the CHANNELS list.

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::PathBuf;

const FPS: f64 = 30.0;
/// Written as `Frame Time:`; 1/30 s.
const FRAME_TIME_TEXT: &str = "0.0333333";

type V3 = [f64; 3];
type M3 = [[f64; 3]; 3];

const X: usize = 0;
const Y: usize = 1;
const Z: usize = 2;
const AXIS_NAME: [&str; 3] = ["X", "Y", "Z"];
const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

// ---------------------------------------------------------------------------------------------
// Small vector / matrix helpers (column vectors, right-handed, angles in degrees).

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn length(a: V3) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn normalize(a: V3) -> V3 {
    scale(a, 1.0 / length(a))
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

fn lerp3(a: V3, b: V3, t: f64) -> V3 {
    [
        lerp(a[0], b[0], t),
        lerp(a[1], b[1], t),
        lerp(a[2], b[2], t),
    ]
}

/// Smoothstep on [0, 1], clamped outside.
fn ss(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Cubic Hermite from (t0, p0, slope v0) to (t1, p1, slope v1), evaluated at t.
fn hermite(t: f64, (t0, p0, v0): (f64, f64, f64), (t1, p1, v1): (f64, f64, f64)) -> f64 {
    let h = t1 - t0;
    let s = ((t - t0) / h).clamp(0.0, 1.0);
    let (s2, s3) = (s * s, s * s * s);
    (2.0 * s3 - 3.0 * s2 + 1.0) * p0
        + (s3 - 2.0 * s2 + s) * h * v0
        + (-2.0 * s3 + 3.0 * s2) * p1
        + (s3 - s2) * h * v1
}

/// Piecewise smoothstep through `(time, value)` keys (zero slope at every key).
fn keys(t: f64, k: &[(f64, f64)]) -> f64 {
    let first = k[0];
    if t <= first.0 {
        return first.1;
    }
    for w in k.windows(2) {
        let ((t0, v0), (t1, v1)) = (w[0], w[1]);
        if t <= t1 {
            return lerp(v0, v1, ss((t - t0) / (t1 - t0)));
        }
    }
    k[k.len() - 1].1
}

fn rot(axis: usize, deg: f64) -> M3 {
    let (s, c) = deg.to_radians().sin_cos();
    match axis {
        X => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        Y => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

fn mul(a: &M3, b: &M3) -> M3 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn apply(m: &M3, v: V3) -> V3 {
    std::array::from_fn(|i| (0..3).map(|k| m[i][k] * v[k]).sum())
}

fn transpose(m: &M3) -> M3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[j][i]))
}

/// R = Rz(z) * Rx(x) * Ry(y): the rotation of a `Zrotation Xrotation Yrotation` joint.
fn zxy(z: f64, x: f64, y: f64) -> M3 {
    mul(&mul(&rot(Z, z), &rot(X, x)), &rot(Y, y))
}

/// Euler angles (degrees) `[a, b, c]` with `m = R_i(a) * R_j(b) * R_k(c)` for `order = [i, j, k]`
/// (three distinct axes). The middle angle is in [-90, 90]; none of the clips comes near +-90.
fn euler(order: [usize; 3], m: &M3) -> V3 {
    let [i, j, k] = order;
    let s = if j == (i + 1) % 3 { 1.0 } else { -1.0 };
    let b = (s * m[i][k]).clamp(-1.0, 1.0).asin();
    let a = (-s * m[j][k]).atan2(m[k][k]);
    let c = (-s * m[i][j]).atan2(m[i][i]);
    [a.to_degrees(), b.to_degrees(), c.to_degrees()]
}

// ---------------------------------------------------------------------------------------------
// Skeleton, poses and the BVH writer.

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Ch {
    Pos(usize),
    Rot(usize),
}

impl Ch {
    fn name(self) -> String {
        match self {
            Ch::Pos(a) => format!("{}position", AXIS_NAME[a]),
            Ch::Rot(a) => format!("{}rotation", AXIS_NAME[a]),
        }
    }

    fn parse(s: &str) -> Option<Ch> {
        let axis = AXIS_NAME.iter().position(|a| s.starts_with(a))?;
        match &s[1..] {
            "position" => Some(Ch::Pos(axis)),
            "rotation" => Some(Ch::Rot(axis)),
            _ => None,
        }
    }
}

/// Channels from a space-separated list such as `"Zrotation Xrotation Yrotation"`.
fn chans(list: &str) -> Vec<Ch> {
    list.split_whitespace()
        .map(|s| Ch::parse(s).unwrap_or_else(|| panic!("bad channel {s}")))
        .collect()
}

#[derive(Clone, Debug)]
struct Joint {
    name: String,
    parent: Option<usize>,
    offset: V3,
    end: Option<V3>,
    channels: Vec<Ch>,
}

/// One frame: every joint's local translation (its OFFSET unless it has position channels) and
/// local rotation.
#[derive(Clone, Debug)]
struct Pose {
    trans: Vec<V3>,
    rot: Vec<M3>,
}

impl Pose {
    fn rest(joints: &[Joint]) -> Pose {
        Pose {
            trans: joints.iter().map(|j| j.offset).collect(),
            rot: vec![IDENTITY; joints.len()],
        }
    }
}

// Joint indices of the humanoid, in depth-first file order.
const HIPS: usize = 0;
const SPINE: usize = 1;
const SPINE1: usize = 2;
const NECK: usize = 3;
const HEAD: usize = 4;
const L_SHOULDER: usize = 5;
const L_ARM: usize = 6;
const L_FOREARM: usize = 7;
const L_HAND: usize = 8;
const R_SHOULDER: usize = 9;
const R_ARM: usize = 10;
const R_FOREARM: usize = 11;
const R_HAND: usize = 12;
const L_UPLEG: usize = 13;
const L_LEG: usize = 14;
const L_FOOT: usize = 15;
const L_TOE: usize = 16;
const R_UPLEG: usize = 17;
const R_LEG: usize = 18;
const R_FOOT: usize = 19;
const R_TOE: usize = 20;

/// Height of the Hips standing with straight legs (ankles 8 cm, toe joints 2 cm above the floor).
/// Only `mixed_channels.bvh` uses it as the Hips OFFSET: elsewhere the Hips OFFSET is zero, so that
/// readers that add root position channels to the OFFSET (three.js's `BVHLoader`) and readers
/// that replace it (Blender, this crate) see the same motion.
const HIPS_HEIGHT: f64 = 93.0;
/// Hip joint relative to the Hips (mirrored for the right side).
const HIP: V3 = [9.0, -3.0, 0.0];
const THIGH: f64 = 42.0;
const SHIN: f64 = 40.0;
const ANKLE_HEIGHT: f64 = 8.0;
/// `ToeBase` relative to the ankle (the toe joint doubles as the pivot when the heel lifts).
const TOE: V3 = [0.0, -6.0, 13.0];
/// Heel contact point relative to the ankle (not a joint; the pivot at heel strike).
const HEEL: V3 = [0.0, -8.0, -5.0];

/// The humanoid: 21 joints + 5 End Sites, 170 cm tall (and 170 cm finger tip to finger tip in
/// the T-pose rest), Y up, facing +Z, left at +X. The Hips get `root` channels, every other joint
/// `other` channels.
fn humanoid(root: &str, other: &str) -> Vec<Joint> {
    let m = |v: V3| [-v[0], v[1], v[2]];
    let spec: [(&str, Option<usize>, V3, Option<V3>); 21] = [
        ("Hips", None, [0.0; 3], None),
        ("Spine", Some(HIPS), [0.0, 7.0, 0.0], None),
        ("Spine1", Some(SPINE), [0.0, 15.0, 0.0], None),
        ("Neck", Some(SPINE1), [0.0, 30.0, 0.0], None),
        ("Head", Some(NECK), [0.0, 10.0, 0.0], Some([0.0, 15.0, 0.0])),
        ("LeftShoulder", Some(SPINE1), [4.0, 25.0, 0.0], None),
        ("LeftArm", Some(L_SHOULDER), [12.0, 0.0, 0.0], None),
        ("LeftForeArm", Some(L_ARM), [28.0, 0.0, 0.0], None),
        (
            "LeftHand",
            Some(L_FOREARM),
            [24.0, 0.0, 0.0],
            Some([17.0, 0.0, 0.0]),
        ),
        ("RightShoulder", Some(SPINE1), m([4.0, 25.0, 0.0]), None),
        ("RightArm", Some(R_SHOULDER), m([12.0, 0.0, 0.0]), None),
        ("RightForeArm", Some(R_ARM), m([28.0, 0.0, 0.0]), None),
        (
            "RightHand",
            Some(R_FOREARM),
            m([24.0, 0.0, 0.0]),
            Some(m([17.0, 0.0, 0.0])),
        ),
        ("LeftUpLeg", Some(HIPS), HIP, None),
        ("LeftLeg", Some(L_UPLEG), [0.0, -THIGH, 0.0], None),
        ("LeftFoot", Some(L_LEG), [0.0, -SHIN, 0.0], None),
        ("LeftToeBase", Some(L_FOOT), TOE, Some([0.0, 0.0, 7.0])),
        ("RightUpLeg", Some(HIPS), m(HIP), None),
        ("RightLeg", Some(R_UPLEG), [0.0, -THIGH, 0.0], None),
        ("RightFoot", Some(R_LEG), [0.0, -SHIN, 0.0], None),
        (
            "RightToeBase",
            Some(R_FOOT),
            m(TOE),
            Some(m([0.0, 0.0, 7.0])),
        ),
    ];
    let joints: Vec<Joint> = spec
        .iter()
        .map(|&(name, parent, offset, end)| Joint {
            name: name.to_string(),
            parent,
            offset,
            end,
            channels: chans(if parent.is_none() { root } else { other }),
        })
        .collect();
    // The writer emits children in index order, so the indices must be a depth-first order.
    let mut order = Vec::new();
    let mut stack = vec![HIPS];
    while let Some(j) = stack.pop() {
        order.push(j);
        stack.extend(
            (0..joints.len())
                .rev()
                .filter(|&c| joints[c].parent == Some(j)),
        );
    }
    assert!(
        order.iter().copied().eq(0..joints.len()),
        "joint table is not depth-first"
    );
    joints
}

const STANDARD_ROOT: &str = "Xposition Yposition Zposition Zrotation Xrotation Yrotation";
const STANDARD_JOINT: &str = "Zrotation Xrotation Yrotation";

/// Fixed 4 decimals, never `-0.0000` (used in the HIERARCHY section).
fn fixed(v: f64) -> String {
    let s = format!("{v:.4}");
    if s == "-0.0000" {
        "0.0000".to_string()
    } else {
        s
    }
}

/// Rounded to 4 decimals like [`fixed`], trailing zeros dropped (`90.5000` -> `90.5`,
/// `0.0000` -> `0`). Used for the MOTION values to keep the files small; still deterministic.
fn short(v: f64) -> String {
    let s = fixed(v);
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn write_joint(out: &mut String, joints: &[Joint], j: usize, depth: usize) {
    let ind = "\t".repeat(depth);
    let joint = &joints[j];
    let kw = if joint.parent.is_none() {
        "ROOT"
    } else {
        "JOINT"
    };
    let o = joint.offset.map(fixed).join(" ");
    let ch: Vec<String> = joint.channels.iter().map(|c| c.name()).collect();
    writeln!(out, "{ind}{kw} {}\n{ind}{{\n{ind}\tOFFSET {o}", joint.name).unwrap();
    writeln!(out, "{ind}\tCHANNELS {} {}", ch.len(), ch.join(" ")).unwrap();
    for c in (0..joints.len()).filter(|&c| joints[c].parent == Some(j)) {
        write_joint(out, joints, c, depth + 1);
    }
    if let Some(e) = joint.end {
        let e = e.map(fixed).join(" ");
        writeln!(
            out,
            "{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {e}\n{ind}\t}}"
        )
        .unwrap();
    }
    writeln!(out, "{ind}}}").unwrap();
}

/// The rotation order of a joint's channels (`[i, j, k]` for `R = R_i * R_j * R_k`).
fn rotation_order(channels: &[Ch]) -> [usize; 3] {
    let axes: Vec<usize> = channels
        .iter()
        .filter_map(|c| match c {
            Ch::Rot(a) => Some(*a),
            Ch::Pos(_) => None,
        })
        .collect();
    axes.try_into()
        .expect("every joint has exactly three rotation channels")
}

fn write_bvh(joints: &[Joint], frames: &[Pose]) -> String {
    let mut out = String::from("HIERARCHY\n");
    write_joint(&mut out, joints, HIPS, 0);
    writeln!(
        out,
        "MOTION\nFrames: {}\nFrame Time: {FRAME_TIME_TEXT}",
        frames.len()
    )
    .unwrap();
    for pose in frames {
        let mut values = Vec::new();
        for (j, joint) in joints.iter().enumerate() {
            let order = rotation_order(&joint.channels);
            let angles = euler(order, &pose.rot[j]);
            for c in &joint.channels {
                values.push(match *c {
                    Ch::Pos(a) => pose.trans[j][a],
                    Ch::Rot(a) => angles[order.iter().position(|&o| o == a).unwrap()],
                });
            }
        }
        let line: Vec<String> = values.into_iter().map(short).collect();
        out.push_str(&line.join(" "));
        out.push('\n');
    }
    out
}

fn frame_times(seconds: f64) -> impl Iterator<Item = f64> {
    let n = (seconds * FPS).round() as usize;
    (0..n).map(|i| i as f64 / FPS)
}

// ---------------------------------------------------------------------------------------------
// Motion building blocks.

/// Rotation of an upper arm (bone along +X for `side` = 1, -X for `side` = -1, rotation Rz * Ry)
/// that points the bone along the unit direction `d` (in the shoulder's frame; needs
/// `side * d.x > 0`).
fn arm_towards(side: f64, d: V3) -> M3 {
    let d = normalize(d);
    let c = -side * d[Z].clamp(-1.0, 1.0).asin().to_degrees();
    let theta = (side * d[Y]).atan2(side * d[X]).to_degrees();
    zxy(theta, 0.0, c)
}

/// Rotation of an upper arm hanging down (10 degrees out from the body) and swung `alpha`
/// degrees forward about the shoulder's X axis. A swing about one fixed axis stays smooth in
/// `Zrotation Xrotation Yrotation` even through the horizontal, unlike [`arm_towards`].
fn arm_swing(side: f64, alpha: f64) -> M3 {
    mul(&rot(X, -alpha), &rot(Z, -side * 80.0))
}

/// Two-bone leg IK. Puts the ankle of the leg whose hip sits at `hip` (in the Hips frame) at the
/// world point `ankle`, knee forward, and gives the foot the world rotation `foot_world`.
/// Returns the local rotations of `UpLeg`, `Leg` and `Foot`. A target out of reach straightens the leg.
fn leg_ik(root_pos: V3, root_rot: &M3, hip: V3, ankle: V3, foot_world: &M3) -> [M3; 3] {
    let hip_world = add(root_pos, apply(root_rot, hip));
    let t = apply(&transpose(root_rot), sub(ankle, hip_world));
    // Abduction about Z brings the target into the leg's YZ plane.
    let abduct = t[X].atan2(-t[Y]).to_degrees();
    let down = (t[X] * t[X] + t[Y] * t[Y]).sqrt();
    let fwd = t[Z];
    let d = (down * down + fwd * fwd)
        .sqrt()
        .clamp(5.0, (THIGH + SHIN) * 0.9995);
    let alpha = fwd.atan2(down);
    let cos_knee = (THIGH * THIGH + SHIN * SHIN - d * d) / (2.0 * THIGH * SHIN);
    let knee = PI - cos_knee.clamp(-1.0, 1.0).acos();
    let cos_hip = (THIGH * THIGH + d * d - SHIN * SHIN) / (2.0 * THIGH * d);
    let flex = alpha + cos_hip.clamp(-1.0, 1.0).acos();
    // Negative X rotation swings the (downward) thigh forward; positive X bends the knee.
    let upleg = mul(&rot(Z, abduct), &rot(X, -flex.to_degrees()));
    let leg = rot(X, knee.to_degrees());
    let chain = mul(&mul(root_rot, &upleg), &leg);
    let foot = mul(&transpose(&chain), foot_world);
    [upleg, leg, foot]
}

/// Where the ankle is when the foot, lying flat with its ankle at `flat`, is pitched by `pitch`
/// degrees (positive: toes down) about the contact point `flat + pivot`.
fn pivoted(flat: V3, pivot: V3, pitch: f64) -> V3 {
    add(add(flat, pivot), apply(&rot(X, pitch), scale(pivot, -1.0)))
}

#[derive(Clone, Copy, Debug)]
struct Foot {
    ankle: V3,
    /// Foot pitch in the world, degrees about X (positive: toes down).
    pitch: f64,
    /// `ToeBase` rotation about X relative to the foot.
    toe: f64,
}

fn set_leg(pose: &mut Pose, [upleg, leg, foot, toe]: [usize; 4], f: Foot, hip: V3) {
    let [a, b, c] = leg_ik(
        pose.trans[HIPS],
        &pose.rot[HIPS],
        hip,
        f.ankle,
        &rot(X, f.pitch),
    );
    pose.rot[upleg] = a;
    pose.rot[leg] = b;
    pose.rot[foot] = c;
    pose.rot[toe] = rot(X, f.toe);
}

const LEFT_LEG: [usize; 4] = [L_UPLEG, L_LEG, L_FOOT, L_TOE];
const RIGHT_LEG: [usize; 4] = [R_UPLEG, R_LEG, R_FOOT, R_TOE];

fn mirror(v: V3) -> V3 {
    [-v[0], v[1], v[2]]
}

fn flat_foot(x: f64, z: f64) -> Foot {
    Foot {
        ankle: [x, ANKLE_HEIGHT, z],
        pitch: 0.0,
        toe: 0.0,
    }
}

// ---------------------------------------------------------------------------------------------
// 1. walk.bvh

/// Walk cycle: one stride (two steps) per second, 120 cm per stride, so 1.2 m/s along +Z.
const CYCLE: f64 = 1.0;
const STRIDE: f64 = 120.0;
/// Fraction of the cycle a foot is on the ground (heel strike at 0, toe-off at STANCE).
const STANCE: f64 = 0.6;
/// Flat-foot ankle position ahead of the Hips at heel strike, cm.
const FOOT_AHEAD: f64 = 30.0;
/// Foot pitch at heel strike (toes up) and at toe-off (heel up), degrees.
const HEEL_STRIKE_PITCH: f64 = -10.0;
const TOE_OFF_PITCH: f64 = 40.0;
/// Hips height: `BOB_MID + BOB_AMP` at mid-stance, lowest in double support.
const BOB_MID: f64 = 89.8;
const BOB_AMP: f64 = 2.2;
/// Forward speed of the ankle when the swing starts, cm/s, and the extra swing lift, cm.
const SWING_START_SPEED: f64 = 100.0;
const SWING_LIFT: f64 = 6.0;
/// Foot pitch rate at the start of the swing (degrees per unit of swing phase): the foot keeps
/// rolling a little after toe-off before it turns toes-up for the next heel strike.
const PITCH_RATE: f64 = 60.0;

/// A foot during stance (`f` in [0, STANCE]) planted with its flat ankle at `flat`: rolls down
/// from the heel, stays flat, then peels off over the toes.
fn stance_foot(flat: V3, f: f64) -> Foot {
    if f < 0.1 {
        let pitch = lerp(HEEL_STRIKE_PITCH, 0.0, ss(f / 0.1));
        Foot {
            ankle: pivoted(flat, HEEL, pitch),
            pitch,
            toe: 0.0,
        }
    } else if f < 0.42 {
        Foot {
            ankle: flat,
            pitch: 0.0,
            toe: 0.0,
        }
    } else {
        // Ease-in, so the foot is still rolling over the toes at toe-off.
        let q = (f - 0.42) / (STANCE - 0.42);
        let pitch = TOE_OFF_PITCH * q * q;
        Foot {
            ankle: pivoted(flat, TOE, pitch),
            pitch,
            toe: -pitch,
        }
    }
}

/// A walking foot at time `t`; `phase` is the fraction of the cycle at which its heel strikes.
fn walk_foot(t: f64, x: f64, phase: f64) -> Foot {
    let u = t / CYCLE - phase;
    let n = u.floor();
    let f = u - n;
    // Planted ankle of step k: FOOT_AHEAD ahead of where the Hips are at that heel strike.
    let flat = |k: f64| [x, ANKLE_HEIGHT, STRIDE * (k + phase) + FOOT_AHEAD];
    if f < STANCE {
        return stance_foot(flat(n), f);
    }
    // Swing: leave the toe-off pose moving forward at SWING_START_SPEED, lift early (highest a
    // third of the way through), arrive at the next heel strike with no forward speed.
    let swing_time = (1.0 - STANCE) * CYCLE;
    let s = (f - STANCE) / (1.0 - STANCE);
    let (a, b) = (
        stance_foot(flat(n), STANCE),
        stance_foot(flat(n + 1.0), 0.0),
    );
    let z = hermite(
        s,
        (0.0, a.ankle[Z], SWING_START_SPEED * swing_time),
        (1.0, b.ankle[Z], 0.0),
    );
    let lift = SWING_LIFT * 6.75 * s * (1.0 - s) * (1.0 - s);
    Foot {
        ankle: [x, lerp(a.ankle[Y], b.ankle[Y], s) + lift, z],
        pitch: hermite(s, (0.0, a.pitch, PITCH_RATE), (0.7, b.pitch, 0.0)),
        toe: lerp(a.toe, b.toe, ss(s / 0.5)),
    }
}

fn walk_pose(joints: &[Joint], t: f64) -> Pose {
    let mut p = Pose::rest(joints);
    let ph = 2.0 * PI * t / CYCLE;
    // Left heel strikes at phase 0, right at 0.5; mid-stance (highest, over the stance foot) at
    // 0.3 and 0.8.
    let side = (ph - 0.6 * PI).cos(); // +1 at left mid-stance, -1 at right mid-stance
    let bob = (2.0 * (ph - 0.6 * PI)).cos();
    p.trans[HIPS] = [2.0 * side, BOB_MID + BOB_AMP * bob, STRIDE / CYCLE * t];
    // Pelvis: the swing side drops (roll), the forward leg's side leads (yaw), slight forward tilt.
    p.rot[HIPS] = zxy(3.0 * side, 4.0 + bob, -5.0 * ph.cos());
    set_leg(&mut p, LEFT_LEG, walk_foot(t, HIP[X], 0.0), HIP);
    set_leg(&mut p, RIGHT_LEG, walk_foot(t, -HIP[X], 0.5), mirror(HIP));
    // Chest counter-rotates; neck and head keep the gaze level and forward.
    p.rot[SPINE] = zxy(-1.5 * side, -2.0, 4.0 * ph.cos());
    p.rot[SPINE1] = zxy(-side, -1.0, 4.0 * ph.cos());
    p.rot[NECK] = zxy(-0.5 * side, -1.0, -1.5 * ph.cos());
    p.rot[HEAD] = zxy(0.0, -bob, -1.5 * ph.cos());
    // Arms counter-swing the legs: the left arm is forward when the right leg is.
    for (side, arm, fore, swing) in [
        (1.0, L_ARM, L_FOREARM, -18.0 * ph.cos()),
        (-1.0, R_ARM, R_FOREARM, 18.0 * ph.cos()),
    ] {
        p.rot[arm] = arm_swing(side, swing);
        // Elbow flexion (forward) about the forearm's Y axis; sign flips with the bone direction.
        let elbow = 15.0 + 10.0 * swing.max(0.0) / 18.0;
        p.rot[fore] = rot(Y, -side * elbow);
    }
    p
}

// ---------------------------------------------------------------------------------------------
// 2. wave.bvh

const STAND_HEIGHT: f64 = 92.8;

fn wave_pose(joints: &[Joint], t: f64) -> Pose {
    let mut p = Pose::rest(joints);
    p.trans[HIPS] = [0.0, STAND_HEIGHT, 0.0];
    set_leg(&mut p, LEFT_LEG, flat_foot(HIP[X], 0.0), HIP);
    set_leg(&mut p, RIGHT_LEG, flat_foot(-HIP[X], 0.0), mirror(HIP));
    // Raise the right arm (0.1-0.6 s), wave at 2 Hz, lower it again (2.4-2.9 s).
    let raise = ss((t - 0.1) / 0.5) - ss((t - 2.4) / 0.5);
    let envelope = ss((t - 0.45) / 0.3) - ss((t - 2.25) / 0.3);
    let wave = 25.0 * (2.0 * PI * 2.0 * (t - 0.6)).sin() * envelope;
    let up = lerp3([-0.15, -1.0, 0.05], [-0.85, 0.35, 0.35], raise);
    p.rot[R_ARM] = arm_towards(-1.0, up);
    p.rot[R_FOREARM] = mul(&rot(Z, -75.0 * raise + wave), &rot(Y, 10.0 * (1.0 - raise)));
    p.rot[R_HAND] = rot(Z, 0.5 * wave);
    p.rot[L_ARM] = arm_towards(1.0, [0.15, -1.0, 0.05]);
    p.rot[L_FOREARM] = rot(Y, -10.0);
    // Breathing, a lean away from the raised arm, and the head turning towards the hand.
    let breath = (2.0 * PI * t / 3.0).sin();
    p.rot[SPINE] = zxy(-2.0 * raise, 0.0, 0.0);
    p.rot[SPINE1] = zxy(-raise, breath, 0.0);
    p.rot[NECK] = zxy(0.0, 0.0, -5.0 * raise);
    p.rot[HEAD] = zxy(
        4.0 * raise,
        -2.0 * breath,
        -12.0 * raise + 4.0 * (2.0 * PI * t / 1.5).sin(),
    );
    p
}

// ---------------------------------------------------------------------------------------------
// 3. jump.bvh

const GRAVITY: f64 = 981.0;
/// Foot pitch on tip-toe, at take-off and touch-down, degrees.
const TIPTOE_PITCH: f64 = 25.0;
/// Apex height above take-off, cm.
const JUMP_RISE: f64 = 40.0;
const T_CROUCH: f64 = 0.2;
const T_LOW: f64 = 0.6;
const T_TAKEOFF: f64 = 0.75;
const T_ABSORB: f64 = 1.55;
const T_STAND: f64 = 1.85;
const CROUCH_HEIGHT: f64 = 70.0;
const ABSORB_HEIGHT: f64 = 72.0;

/// Take-off speed and flight time of a ballistic rise of [`JUMP_RISE`].
fn flight() -> (f64, f64) {
    let v0 = (2.0 * GRAVITY * JUMP_RISE).sqrt();
    (v0, 2.0 * v0 / GRAVITY)
}

/// Ankle of a foot on tip-toe (pitched by [`TIPTOE_PITCH`] about its toe).
fn tiptoe_ankle(x: f64) -> V3 {
    pivoted([x, ANKLE_HEIGHT, 0.0], TOE, TIPTOE_PITCH)
}

/// Hips height at take-off and touch-down: legs almost straight, on tip-toe.
fn takeoff_height() -> f64 {
    let a = tiptoe_ankle(HIP[X]);
    let reach = 81.2;
    a[Y] + (reach * reach - a[Z] * a[Z]).sqrt() - HIP[Y]
}

fn jump_pose(joints: &[Joint], t: f64) -> Pose {
    let mut p = Pose::rest(joints);
    let (v0, tf) = flight();
    let t_land = T_TAKEOFF + tf;
    let ty = takeoff_height();
    let y = if t < T_CROUCH {
        STAND_HEIGHT
    } else if t < T_LOW {
        hermite(
            t,
            (T_CROUCH, STAND_HEIGHT, 0.0),
            (T_LOW, CROUCH_HEIGHT, 0.0),
        )
    } else if t < T_TAKEOFF {
        hermite(t, (T_LOW, CROUCH_HEIGHT, 0.0), (T_TAKEOFF, ty, v0))
    } else if t < t_land {
        let tau = t - T_TAKEOFF;
        ty + v0 * tau - 0.5 * GRAVITY * tau * tau
    } else if t < T_ABSORB {
        hermite(t, (t_land, ty, -v0), (T_ABSORB, ABSORB_HEIGHT, 0.0))
    } else {
        hermite(
            t,
            (T_ABSORB, ABSORB_HEIGHT, 0.0),
            (T_STAND, STAND_HEIGHT, 0.0),
        )
    };
    // How deep the crouch is (drives the forward lean and the hips moving back).
    let crouch = keys(
        t,
        &[
            (T_CROUCH, 0.0),
            (T_LOW, 1.0),
            (T_TAKEOFF, 0.0),
            (t_land, 0.0),
            (T_ABSORB, 0.8),
            (T_STAND, 0.0),
        ],
    );
    p.trans[HIPS] = [0.0, y, -8.0 * crouch];
    p.rot[HIPS] = rot(X, 30.0 * crouch);
    p.rot[SPINE] = rot(X, 5.0 * crouch);
    p.rot[NECK] = rot(X, -10.0 * crouch);
    p.rot[HEAD] = rot(X, -15.0 * crouch);
    for (x, leg, hip) in [(HIP[X], LEFT_LEG, HIP), (-HIP[X], RIGHT_LEG, mirror(HIP))] {
        let flat = [x, ANKLE_HEIGHT, 0.0];
        let foot = if t < T_LOW || t >= t_land + 0.12 {
            flat_foot(x, 0.0)
        } else if t < T_TAKEOFF || t >= t_land {
            // Rising onto the toes for the push, or rolling down from them after touch-down.
            let pitch = if t < T_TAKEOFF {
                TIPTOE_PITCH * ss((t - T_LOW) / (T_TAKEOFF - T_LOW))
            } else {
                TIPTOE_PITCH * (1.0 - ss((t - t_land) / 0.12))
            };
            Foot {
                ankle: pivoted(flat, TOE, pitch),
                pitch,
                toe: -pitch,
            }
        } else {
            // In the air: feet follow the hips, knees tuck a little at the top.
            let k = (PI * (t - T_TAKEOFF) / tf).sin();
            let mut ankle = tiptoe_ankle(x);
            ankle[Y] += y - ty + 14.0 * k;
            ankle[Z] += 6.0 * k;
            Foot {
                ankle,
                pitch: TIPTOE_PITCH,
                toe: -TIPTOE_PITCH + 20.0 * k,
            }
        };
        set_leg(&mut p, leg, foot, hip);
    }
    // Arms swing back in the crouch, up over the head for the jump, forward for the landing.
    let alpha = keys(
        t,
        &[
            (T_CROUCH, 0.0),
            (T_LOW, -50.0),
            (T_TAKEOFF + 0.15, 160.0),
            (T_TAKEOFF + 0.4, 150.0),
            (t_land, 60.0),
            (T_ABSORB, 35.0),
            (T_STAND, 0.0),
        ],
    );
    let elbow = keys(
        t,
        &[(0.0, 10.0), (T_LOW, 15.0), (t_land, 25.0), (T_STAND, 10.0)],
    );
    for (side, arm, fore) in [(1.0, L_ARM, L_FOREARM), (-1.0, R_ARM, R_FOREARM)] {
        p.rot[arm] = arm_swing(side, alpha);
        p.rot[fore] = rot(Y, -side * elbow);
    }
    p
}

// ---------------------------------------------------------------------------------------------
// 4. zup_walk.bvh

/// Y-up -> Z-up: +90 degrees about X, (x, y, z) -> (x, -z, y). Written out exactly (no cos 90).
const TO_Z_UP: M3 = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];

/// Re-authors a Y-up clip Z-up. With C = [`TO_Z_UP`], every OFFSET, End Site and local
/// translation becomes C * v and every local rotation becomes C * R * C^T (then re-expressed in
/// the joint's own channel order, so the CHANNELS lines are unchanged). By induction along each
/// chain, `world_zup = C * world_yup` for every joint and End Site in every frame, so rotating the
/// result by C^T = -90 degrees about X ((x, y, z) -> (x, z, -y)) gives back walk.bvh's motion
/// exactly (up to the 4-decimal rounding). Note what that means: up is +Z and the character
/// faces C * (+Z) = -Y (left still at +X), the Blender-style Z-up convention; +Y-forward would
/// need an extra 180-degree turn and would not map back onto walk.bvh under (x, z, -y).
///
/// (Composing a constant +90-degree X rotation in front of the root rotation alone, `C * R_root`,
/// would only be right if the child OFFSETs stayed Y-up; with all OFFSETs converted, each joint's
/// rotation has to be conjugated instead.)
fn to_z_up(joints: &[Joint], frames: &[Pose]) -> (Vec<Joint>, Vec<Pose>) {
    let c = TO_Z_UP;
    let ct = transpose(&c);
    let joints = joints
        .iter()
        .map(|j| Joint {
            offset: apply(&c, j.offset),
            end: j.end.map(|e| apply(&c, e)),
            ..j.clone()
        })
        .collect();
    let frames = frames
        .iter()
        .map(|p| Pose {
            trans: p.trans.iter().map(|&t| apply(&c, t)).collect(),
            rot: p.rot.iter().map(|r| mul(&mul(&c, r), &ct)).collect(),
        })
        .collect();
    (joints, frames)
}

// ---------------------------------------------------------------------------------------------
// 5. mixed_channels.bvh

/// Six channels on every joint, all six rotation orders, two permuted position orders, and one
/// joint (Spine1) with its rotations before its positions.
const MIXED_CHANNELS: [&str; 21] = [
    "Xposition Yposition Zposition Zrotation Yrotation Xrotation", // Hips: ZYX
    "Xposition Yposition Zposition Xrotation Yrotation Zrotation", // Spine: XYZ
    "Zrotation Xrotation Yrotation Xposition Yposition Zposition", // Spine1: ZXY, rotations first
    "Xposition Yposition Zposition Yrotation Zrotation Xrotation", // Neck: YZX
    "Xposition Yposition Zposition Yrotation Xrotation Zrotation", // Head: YXZ
    "Xposition Yposition Zposition Xrotation Zrotation Yrotation", // LeftShoulder: XZY
    "Xposition Yposition Zposition Yrotation Zrotation Xrotation", // LeftArm: YZX
    "Zposition Xposition Yposition Zrotation Yrotation Xrotation", // LeftForeArm: ZYX
    "Xposition Yposition Zposition Xrotation Yrotation Zrotation", // LeftHand: XYZ
    "Xposition Yposition Zposition Yrotation Xrotation Zrotation", // RightShoulder: YXZ
    "Xposition Yposition Zposition Xrotation Zrotation Yrotation", // RightArm: XZY
    "Xposition Yposition Zposition Zrotation Xrotation Yrotation", // RightForeArm: ZXY
    "Xposition Yposition Zposition Yrotation Zrotation Xrotation", // RightHand: YZX
    "Xposition Yposition Zposition Xrotation Yrotation Zrotation", // LeftUpLeg: XYZ
    "Xposition Yposition Zposition Yrotation Zrotation Xrotation", // LeftLeg: YZX
    "Xposition Yposition Zposition Zrotation Yrotation Xrotation", // LeftFoot: ZYX
    "Xposition Yposition Zposition Xrotation Zrotation Yrotation", // LeftToeBase: XZY
    "Xposition Yposition Zposition Zrotation Xrotation Yrotation", // RightUpLeg: ZXY
    "Xposition Yposition Zposition Xrotation Yrotation Zrotation", // RightLeg: XYZ
    "Yposition Xposition Zposition Yrotation Xrotation Zrotation", // RightFoot: YXZ
    "Xposition Yposition Zposition Zrotation Yrotation Xrotation", // RightToeBase: ZYX
];

fn mixed_skeleton() -> Vec<Joint> {
    let mut joints = humanoid(STANDARD_ROOT, STANDARD_JOINT);
    for (j, list) in joints.iter_mut().zip(MIXED_CHANNELS) {
        j.channels = chans(list);
    }
    // Here every position channel replaces a non-zero OFFSET, the root's included.
    joints[HIPS].offset = [0.0, HIPS_HEIGHT, 0.0];
    joints
}

/// A little dance: hips sway and turn over a wide stance with a knee bounce, arms circle
/// forward, the head nods; the spine stretches by a few millimetres (position channels).
fn dance_pose(joints: &[Joint], t: f64) -> Pose {
    let mut p = Pose::rest(joints);
    let w = 2.0 * PI * t; // one sway / arm circle per second
    p.trans[HIPS] = [4.0 * w.sin(), 91.5 + 1.2 * (2.0 * w).cos(), 0.0];
    p.rot[HIPS] = zxy(3.0 * w.sin(), 2.0, 12.0 * w.sin());
    set_leg(&mut p, LEFT_LEG, flat_foot(11.0, 0.0), HIP);
    set_leg(&mut p, RIGHT_LEG, flat_foot(-11.0, 0.0), mirror(HIP));
    p.rot[SPINE] = zxy(-3.0 * w.sin(), -1.0, -4.0 * w.sin());
    p.rot[SPINE1] = zxy(-w.sin(), 0.0, -6.0 * w.sin());
    p.rot[NECK] = zxy(0.0, 0.0, -2.0 * w.sin());
    p.rot[HEAD] = zxy(2.0 * w.cos(), 8.0 * (2.0 * w).sin(), 0.0);
    // Position channels replace the OFFSET: offset plus a wobble of a few millimetres.
    p.trans[SPINE1][Y] += 0.4 * (2.0 * w).sin();
    p.trans[NECK][Y] += 0.3 * (2.0 * w + 1.0).sin();
    p.trans[HEAD][Z] += 0.25 * w.sin();
    p.trans[L_SHOULDER][Y] += 0.3 * w.sin();
    p.trans[R_SHOULDER][Y] -= 0.3 * w.sin();
    // Arm circles: each arm traces a 35-degree cone around its sideways rest direction.
    let (sc, cc) = 35f64.to_radians().sin_cos();
    for (side, shoulder, arm, fore, hand) in [
        (1.0, L_SHOULDER, L_ARM, L_FOREARM, L_HAND),
        (-1.0, R_SHOULDER, R_ARM, R_FOREARM, R_HAND),
    ] {
        let d = [side * cc, sc * w.cos(), sc * w.sin()];
        p.rot[shoulder] = rot(Z, side * 4.0 * (w - 0.5 * PI).sin().max(0.0));
        p.rot[arm] = arm_towards(side, d);
        p.rot[fore] = rot(Y, -side * (10.0 + 5.0 * w.sin()));
        p.rot[hand] = zxy(side * 10.0 * w.cos(), 0.0, 0.0);
    }
    p
}

// ---------------------------------------------------------------------------------------------
// Reading the files back, and the checks.

struct Parsed {
    joints: Vec<Joint>,
    frames: Vec<Vec<f64>>,
}

/// A minimal BVH reader for the files written here: checks that every frame line has exactly
/// the sum of the CHANNELS counts and that `Frames:` equals the number of frame lines.
fn parse_bvh(text: &str) -> Result<Parsed, String> {
    let (head, motion) = text.split_once("MOTION\n").ok_or("no MOTION")?;
    let mut tok = head.split_whitespace();
    if tok.next() != Some("HIERARCHY") {
        return Err("no HIERARCHY".into());
    }
    let mut joints: Vec<Joint> = Vec::new();
    let mut stack: Vec<Option<usize>> = Vec::new(); // None: an End Site block
    let mut opening: Option<Option<usize>> = None;
    let num = |tok: &mut std::str::SplitWhitespace| -> Result<f64, String> {
        let s = tok.next().ok_or("unexpected end")?;
        s.parse::<f64>().map_err(|e| format!("{s}: {e}"))
    };
    while let Some(t) = tok.next() {
        match t {
            "ROOT" | "JOINT" => {
                let name = tok.next().ok_or("joint without name")?.to_string();
                let parent = stack.last().copied().flatten();
                if (t == "ROOT") != parent.is_none() || stack.last() == Some(&None) {
                    return Err(format!("misplaced {t} {name}"));
                }
                joints.push(Joint {
                    name,
                    parent,
                    offset: [0.0; 3],
                    end: None,
                    channels: Vec::new(),
                });
                opening = Some(Some(joints.len() - 1));
            }
            "End" => {
                if tok.next() != Some("Site") {
                    return Err("End without Site".into());
                }
                opening = Some(None);
            }
            "{" => stack.push(opening.take().ok_or("stray {")?),
            "}" => {
                stack.pop().ok_or("stray }")?;
            }
            "OFFSET" => {
                let v = [num(&mut tok)?, num(&mut tok)?, num(&mut tok)?];
                match stack.as_slice() {
                    [.., Some(j), None] => joints[*j].end = Some(v),
                    [.., Some(j)] => joints[*j].offset = v,
                    _ => return Err("misplaced OFFSET".into()),
                }
            }
            "CHANNELS" => {
                let j = stack
                    .last()
                    .copied()
                    .flatten()
                    .ok_or("misplaced CHANNELS")?;
                let n = num(&mut tok)? as usize;
                for _ in 0..n {
                    let c = tok.next().ok_or("short CHANNELS")?;
                    joints[j]
                        .channels
                        .push(Ch::parse(c).ok_or(format!("bad channel {c}"))?);
                }
            }
            other => return Err(format!("unexpected token {other}")),
        }
    }
    if !stack.is_empty() {
        return Err("unbalanced braces".into());
    }
    let mut lines = motion.lines();
    let frames_line = lines.next().ok_or("no Frames")?;
    let n: usize = frames_line
        .strip_prefix("Frames: ")
        .and_then(|s| s.parse().ok())
        .ok_or("bad Frames line")?;
    if lines.next() != Some(&*format!("Frame Time: {FRAME_TIME_TEXT}")) {
        return Err("bad Frame Time line".into());
    }
    let width: usize = joints.iter().map(|j| j.channels.len()).sum();
    let mut frames = Vec::new();
    for (i, line) in lines.enumerate() {
        let values: Vec<f64> = line
            .split(' ')
            .map(|s| s.parse::<f64>().map_err(|e| format!("frame {i}: {s}: {e}")))
            .collect::<Result<_, _>>()?;
        if values.len() != width {
            return Err(format!(
                "frame {i}: {} values, expected {width}",
                values.len()
            ));
        }
        frames.push(values);
    }
    if frames.len() != n {
        return Err(format!("Frames: {n} but {} frame lines", frames.len()));
    }
    Ok(Parsed { joints, frames })
}

/// World positions of every joint, then every End Site.
fn forward_kinematics(joints: &[Joint], pose: &Pose) -> Vec<V3> {
    let mut world: Vec<(V3, M3)> = Vec::with_capacity(joints.len());
    for (j, joint) in joints.iter().enumerate() {
        let (pos, r) = match joint.parent {
            None => (pose.trans[j], pose.rot[j]),
            Some(p) => {
                let (pp, pr) = world[p];
                (add(pp, apply(&pr, pose.trans[j])), mul(&pr, &pose.rot[j]))
            }
        };
        world.push((pos, r));
    }
    let ends = joints
        .iter()
        .zip(&world)
        .filter_map(|(j, (p, r))| j.end.map(|e| add(*p, apply(r, e))));
    world.iter().map(|w| w.0).chain(ends).collect()
}

/// The pose a frame line of a parsed file describes (position channels replace the OFFSET).
fn pose_of(joints: &[Joint], values: &[f64]) -> Pose {
    let mut pose = Pose::rest(joints);
    let mut v = values.iter();
    for (j, joint) in joints.iter().enumerate() {
        for c in &joint.channels {
            let x = *v.next().unwrap();
            match *c {
                Ch::Pos(a) => pose.trans[j][a] = x,
                Ch::Rot(a) => pose.rot[j] = mul(&pose.rot[j], &rot(a, x)),
            }
        }
    }
    pose
}

fn parsed_world(p: &Parsed) -> Vec<Vec<V3>> {
    p.frames
        .iter()
        .map(|f| forward_kinematics(&p.joints, &pose_of(&p.joints, f)))
        .collect()
}

/// Largest distance between corresponding points, after mapping `b`'s points through `m`.
fn max_distance(a: &[Vec<V3>], b: &[Vec<V3>], m: &M3) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(fa, fb)| {
            assert_eq!(fa.len(), fb.len());
            fa.iter()
                .zip(fb)
                .map(|(&pa, &pb)| length(sub(pa, apply(m, pb))))
        })
        .fold(0.0, f64::max)
}

fn check_euler_round_trip() {
    let orders = [
        [X, Y, Z],
        [X, Z, Y],
        [Y, X, Z],
        [Y, Z, X],
        [Z, X, Y],
        [Z, Y, X],
    ];
    let samples = [
        [10.0, -20.0, 30.0],
        [-150.0, 60.0, 100.0],
        [170.0, -80.0, -45.0],
    ];
    for order in orders {
        for a in samples {
            let m = mul(
                &mul(&rot(order[0], a[0]), &rot(order[1], a[1])),
                &rot(order[2], a[2]),
            );
            let b = euler(order, &m);
            assert!(
                a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9),
                "euler round trip failed for {order:?}: {a:?} -> {b:?}"
            );
        }
    }
}

fn main() {
    let out_dir = std::env::args_os().nth(1).map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("samples"),
        PathBuf::from,
    );
    std::fs::create_dir_all(&out_dir).expect("create output directory");
    check_euler_round_trip();

    let standard = humanoid(STANDARD_ROOT, STANDARD_JOINT);
    let walk: Vec<Pose> = frame_times(3.0).map(|t| walk_pose(&standard, t)).collect();
    let wave: Vec<Pose> = frame_times(3.0).map(|t| wave_pose(&standard, t)).collect();
    let jump: Vec<Pose> = frame_times(2.0).map(|t| jump_pose(&standard, t)).collect();
    let (zup_joints, zup_walk) = to_z_up(&standard, &walk);
    let mixed = mixed_skeleton();
    let dance: Vec<Pose> = frame_times(2.0).map(|t| dance_pose(&mixed, t)).collect();

    let files = [
        ("walk.bvh", &standard, &walk),
        ("wave.bvh", &standard, &wave),
        ("jump.bvh", &standard, &jump),
        ("zup_walk.bvh", &zup_joints, &zup_walk),
        ("mixed_channels.bvh", &mixed, &dance),
    ];
    let mut parsed = Vec::new();
    for (name, joints, frames) in files {
        let text = write_bvh(joints, frames);
        let path = out_dir.join(name);
        std::fs::write(&path, &text).unwrap_or_else(|e| panic!("write {}: {e}", path.display()));
        let p = parse_bvh(&text).unwrap_or_else(|e| panic!("{name} is malformed: {e}"));
        let channels: usize = p.joints.iter().map(|j| j.channels.len()).sum();
        println!(
            "{name:<20} {:>6} bytes  {:>3} frames  {} joints + {} end sites  {channels} channels",
            text.len(),
            p.frames.len(),
            p.joints.len(),
            p.joints.iter().filter(|j| j.end.is_some()).count(),
        );
        assert!(text.len() < 60_000, "{name} is too large");
        parsed.push(p);
    }

    // zup_walk.bvh rotated by -90 degrees about X must be walk.bvh, point for point.
    let walk_world = parsed_world(&parsed[0]);
    let zup_world = parsed_world(&parsed[3]);
    let err = max_distance(&walk_world, &zup_world, &transpose(&TO_Z_UP));
    println!("check: zup_walk.bvh with (x, y, z) -> (x, z, -y) vs walk.bvh: max {err:.6} cm");
    assert!(err < 0.01, "Z-up walk does not match the Y-up walk");

    // mixed_channels.bvh must reproduce the motion it was generated from.
    let intended: Vec<Vec<V3>> = dance
        .iter()
        .map(|p| forward_kinematics(&mixed, p))
        .collect();
    let err = max_distance(&intended, &parsed_world(&parsed[4]), &IDENTITY);
    println!("check: mixed_channels.bvh vs the generating motion: max {err:.6} cm");
    assert!(
        err < 0.01,
        "mixed-channel file does not reproduce its motion"
    );
}

//! Exact f64 models of how a glTF runtime plays stored keys, for verifying error bounds before
//! anything is written.
//!
//! Two runtime models are kept, and a bounded conversion must meet its bound under both:
//! - [`Runtime::Normalized`]: the glTF spec's sampler as [`bvh2gltf_runtime`] implements it (decoded
//!   quaternions, shortest-path slerp, normalized result);
//! - [`Runtime::Raw`]: three.js (`Quaternion.slerpFlat` on the decoded values without
//!   renormalizing, then `Matrix4.compose`, which uses a non-unit quaternion as it is).
//!
//! Rotations are stored as normalized int16 and decoded as `max(c / 32767, -1)` in float32, the
//! way the `gltf` crate and three.js read them; [`quantize`] picks, among the 16 neighbouring
//! grid points, the one closest in direction and unit length.

use glam::{DMat3, DQuat, DVec3};

/// Which runtime behaviour to model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Runtime {
    /// Spec sampler: normalized slerp (what `restore.rs` does).
    Normalized,
    /// three.js: slerp on the decoded values, non-unit result used as is.
    Raw,
}

/// An int16 quaternion as stored (x, y, z, w), with its float32 decoding as f64.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QKey {
    /// Stored components.
    pub code: [i16; 4],
    /// Decoded value (`max(c as f32 / 32767, -1)` widened to f64), not normalized.
    pub value: DQuat,
}

/// Decodes one normalized int16 component exactly as the `gltf` crate does.
pub fn decode_i16(c: i16) -> f32 {
    (c as f32 * 32767.0_f32.recip()).max(-1.0)
}

fn decode4(c: [i16; 4]) -> DQuat {
    DQuat::from_xyzw(
        decode_i16(c[0]) as f64,
        decode_i16(c[1]) as f64,
        decode_i16(c[2]) as f64,
        decode_i16(c[3]) as f64,
    )
}

impl QKey {
    /// The key from stored components.
    pub fn from_code(code: [i16; 4]) -> QKey {
        QKey {
            code,
            value: decode4(code),
        }
    }

    /// The same rotation with all signs flipped (exact on the int16 grid, since -32768 is never used).
    pub fn negated(self) -> QKey {
        QKey::from_code(self.code.map(|c| -c))
    }

    /// The decoded floats as written into a model track (`c / 32767` in float32).
    pub fn floats(self) -> [f32; 4] {
        self.code.map(decode_i16)
    }
}

/// Per component of `q` (normalized, identity if not finite, in the hemisphere of `near`) its two
/// int16 grid neighbours (code, decoded value); also that `q`.
fn grid_around(q: DQuat, near: Option<DQuat>) -> (DQuat, [[(i16, f64); 2]; 4]) {
    let mut q = q.normalize();
    if !q.is_finite() {
        q = DQuat::IDENTITY;
    }
    if near.is_some_and(|n| n.dot(q) < 0.0) {
        q = -q;
    }
    let comps = [q.x, q.y, q.z, q.w];
    let mut grid = [[(0i16, 0.0f64); 2]; 4];
    for k in 0..4 {
        let lo = (comps[k] * 32767.0).floor().clamp(-32767.0, 32767.0) as i16;
        let hi = lo.saturating_add(1);
        grid[k] = [(lo, decode_i16(lo) as f64), (hi, decode_i16(hi) as f64)];
    }
    (q, grid)
}

/// Quantizes a rotation to int16, in the hemisphere of `near` when given (dot >= 0).
///
/// Of the 16 floor/ceil combinations, the one with the smallest direction error plus unit-length
/// error is kept (the second matters to runtimes that do not renormalize).
pub fn quantize(q: DQuat, near: Option<DQuat>) -> QKey {
    let (q, grid) = grid_around(q, near);
    let comps = [q.x, q.y, q.z, q.w];
    let value_of = |mask: u32| {
        let v = |k: usize| grid[k][((mask >> k) & 1) as usize].1;
        DQuat::from_xyzw(v(0), v(1), v(2), v(3))
    };
    let cost_of = |value: DQuat, len2: f64| {
        let dir = value / len2.sqrt();
        2.0 * (dir - q).length() + (len2 - 1.0).abs()
    };
    // The cost of the mask rounding each component to its nearer neighbour bounds the minimum;
    // a mask whose unit-length error alone exceeds it cannot be the first minimum (the
    // direction term is >= 0 and float addition is monotone), so its direction is not computed.
    let near_mask = (0..4).fold(0u32, |m, k| {
        let [(_, lo), (_, hi)] = grid[k];
        m | (((hi - comps[k]).abs() < (comps[k] - lo).abs()) as u32) << k
    });
    let nearest = value_of(near_mask);
    let near_len2 = nearest.length_squared();
    let bound = if near_len2 > 0.0 {
        cost_of(nearest, near_len2)
    } else {
        f64::INFINITY
    };
    // the squares of the neighbours, summed in `length_squared`'s order: the same bits
    let sq = grid.map(|[(_, lo), (_, hi)]| [lo * lo, hi * hi]);
    let mut best: Option<(f64, u32)> = None;
    for mask in 0..16u32 {
        let s = |k: usize| sq[k][((mask >> k) & 1) as usize];
        let len2 = ((s(0) + s(1)) + s(2)) + s(3);
        if len2 <= 0.0 || (len2 - 1.0).abs() > bound {
            continue;
        }
        let value = value_of(mask);
        let cost = if mask == near_mask {
            bound
        } else {
            // A lower bound without square roots: |dir - q| >= |value - q| - |len2 - 1|, so
            // cost >= 2 |value - q| - |len2 - 1|. A mask surely above the smaller of the running
            // minimum and the nearest mask's cost is never the first minimum (with a relative
            // margin far above the rounding of either side).
            let thr = best.map_or(bound, |(c, _)| c.min(bound));
            let e = (len2 - 1.0).abs();
            let half = 0.5 * (thr + e);
            if (value - q).length_squared() > half * half * (1.0 + 1e-9) {
                continue;
            }
            cost_of(value, len2)
        };
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((cost, mask));
        }
    }
    let best = best.map(|(c, mask)| {
        let code = [0, 1, 2, 3].map(|k| grid[k][((mask >> k) & 1) as usize].0);
        (c, QKey::from_code(code))
    });
    let mut key = best.map_or(QKey::from_code([0, 0, 0, 32767]), |(_, k)| k);
    if let Some(n) = near {
        if n.dot(key.value) < 0.0 {
            key = key.negated();
        }
    }
    key
}

/// Key index and factor for time `t` over float32 key times (clamped): the runtime's LINEAR lookup.
pub fn locate(times: &[f32], t: f64) -> (usize, f64) {
    bvh2gltf_runtime::sample::locate(times, t, false)
}

/// [`locate`] for times that mostly increase from one call to the next: the same results, found
/// from the previous key instead of by a search over all keys (the runtime's [`Cursor`]
/// (bvh2gltf_runtime::Cursor), LINEAR).
#[derive(Clone, Copy, Debug, Default)]
pub struct Cursor(bvh2gltf_runtime::Cursor);

impl Cursor {
    /// Key index and factor for time `t` over `times`, exactly as [`locate`] gives them.
    pub fn locate(&mut self, times: &[f32], t: f64) -> (usize, f64) {
        self.0.locate(times, t, false)
    }
}

/// three.js `Quaternion.slerpFlat` on the given (possibly non-unit) values.
pub fn slerp_raw(a: DQuat, b: DQuat, t: f64) -> DQuat {
    if t == 0.0 {
        return a;
    }
    if t == 1.0 {
        return b;
    }
    if a == b {
        return a;
    }
    let mut s = 1.0 - t;
    let mut tt = t;
    let cos = a.dot(b);
    let dir = if cos >= 0.0 { 1.0 } else { -1.0 };
    let sqr_sin = 1.0 - cos * cos;
    if sqr_sin > f64::EPSILON {
        let sin = sqr_sin.sqrt();
        let len = sin.atan2(cos * dir);
        s = (s * len).sin() / sin;
        tt = (tt * len).sin() / sin;
    }
    let t_dir = tt * dir;
    let mut r = DQuat::from_xyzw(
        a.x * s + b.x * t_dir,
        a.y * s + b.y * t_dir,
        a.z * s + b.z * t_dir,
        a.w * s + b.w * t_dir,
    );
    if s == 1.0 - t {
        let f = 1.0 / r.length();
        r = DQuat::from_xyzw(r.x * f, r.y * f, r.z * f, r.w * f);
    }
    r
}

/// The rotation part of three.js `Matrix4.compose` for a quaternion used as it is (unit scale).
pub fn matrix_raw(q: DQuat) -> DMat3 {
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    let (x2, y2, z2) = (x + x, y + y, z + z);
    let (xx, xy, xz) = (x * x2, x * y2, x * z2);
    let (yy, yz, zz) = (y * y2, y * z2, z * z2);
    let (wx, wy, wz) = (w * x2, w * y2, w * z2);
    DMat3::from_cols(
        DVec3::new(1.0 - (yy + zz), xy + wz, xz - wy),
        DVec3::new(xy - wz, 1.0 - (xx + zz), yz + wx),
        DVec3::new(xz + wy, yz - wx, 1.0 - (xx + yy)),
    )
}

/// Spec slerp of two decoded keys at factor `u` (shortest path, normalized), as `restore.rs` plays it.
pub fn slerp_norm(a: DQuat, b: DQuat, u: f64) -> DQuat {
    if u == 0.0 {
        return a.normalize();
    }
    bvh2gltf_runtime::slerp_quat(a, b, u)
}

/// [`slerp_norm`] from `a` to `b` prepared once for many factors (the same values bit for bit).
#[derive(Clone, Copy, Debug)]
pub struct SlerpNorm(bvh2gltf_runtime::Slerp);

impl SlerpNorm {
    /// The interpolation between two decoded keys.
    pub fn new(a: DQuat, b: DQuat) -> SlerpNorm {
        SlerpNorm(bvh2gltf_runtime::Slerp::new(a, b))
    }

    /// [`slerp_norm`]`(a, b, u)`.
    pub fn at(&self, a: DQuat, u: f64) -> DQuat {
        if u == 0.0 {
            return a.normalize();
        }
        self.0.at(u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cursor_locates_as_the_search_does() {
        let times: Vec<f32> = vec![0.0, 0.1, 0.25, 0.3, 0.7, 1.0];
        let mut c = Cursor::default();
        let mut ts: Vec<f64> = (0..=120).map(|i| i as f64 / 100.0 - 0.1).collect();
        ts.extend([0.5, 0.05, 0.3, 0.3, 0.99, 0.0, 1.2, 0.26]); // backwards and repeated
        for t in ts {
            assert_eq!(c.locate(&times, t), locate(&times, t), "t = {t}");
        }
        assert_eq!(Cursor::default().locate(&[0.5], 0.7), (0, 0.0));
    }

    #[test]
    fn quantized_keys_stay_close_and_in_the_hemisphere() {
        let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 2.9);
        let k = quantize(q, Some(-q));
        assert!(k.value.dot(-q) > 0.0);
        assert!((k.value.length() - 1.0).abs() < 4e-5);
        assert!(k.code.iter().all(|&c| c > -32768));
        assert!(k.negated().negated() == k);
    }

    /// [`quantize`] as it was before masks were skipped: every mask's cost, first minimum.
    fn quantize_all_masks(q: DQuat, near: Option<DQuat>) -> QKey {
        let (q, grid) = grid_around(q, near);
        let mut best: Option<(f64, u32)> = None;
        for mask in 0..16u32 {
            let v = |k: usize| grid[k][((mask >> k) & 1) as usize].1;
            let value = DQuat::from_xyzw(v(0), v(1), v(2), v(3));
            let len2 = value.length_squared();
            if len2 <= 0.0 {
                continue;
            }
            let dir = value / len2.sqrt();
            let cost = 2.0 * (dir - q).length() + (len2 - 1.0).abs();
            if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                best = Some((cost, mask));
            }
        }
        let code =
            best.map(|(_, mask)| [0, 1, 2, 3].map(|k| grid[k][((mask >> k) & 1) as usize].0));
        let mut key = QKey::from_code(code.unwrap_or([0, 0, 0, 32767]));
        if let Some(n) = near {
            if n.dot(key.value) < 0.0 {
                key = key.negated();
            }
        }
        key
    }

    #[test]
    fn skipping_masks_keeps_every_quantized_key() {
        let mut rng = bvh2gltf_core::rng::Rng::new(7u64);
        let mut r = || rng.signed_unit();
        for i in 0..400_000 {
            // random rotations, some near the axes and on grid points, some tiny or huge
            let mut c = [r(), r(), r(), r()];
            if i % 5 == 0 {
                c[i % 4] = 0.0;
            }
            if i % 7 == 0 {
                c = c.map(|x| (x * 32767.0).round() / 32767.0);
            }
            let scale = [1.0, 1e-3, 1e3][i % 3];
            let q = DQuat::from_xyzw(c[0] * scale, c[1] * scale, c[2] * scale, c[3] * scale);
            let near = (i % 2 == 0).then(|| DQuat::from_xyzw(r(), r(), r(), r()));
            assert_eq!(
                quantize(q, near),
                quantize_all_masks(q, near),
                "{q} near {near:?}"
            );
        }
        for q in [
            DQuat::IDENTITY,
            -DQuat::IDENTITY,
            DQuat::from_xyzw(0.5, 0.5, 0.5, 0.5),
        ] {
            assert_eq!(quantize(q, None), quantize_all_masks(q, None));
        }
    }

    #[test]
    fn raw_slerp_matches_spec_slerp_on_unit_input() {
        let a = DQuat::from_rotation_y(0.3);
        let b = DQuat::from_rotation_x(1.2);
        for u in [0.0, 0.25, 0.5, 0.9, 1.0] {
            let r = slerp_raw(a, b, u);
            let n = slerp_norm(a, b, u);
            assert!((r - n).length() < 1e-12, "{u}");
            let m = matrix_raw(r);
            let v = DVec3::new(0.3, -1.0, 2.0);
            assert!((m * v - n * v).length() < 1e-12);
        }
    }
}

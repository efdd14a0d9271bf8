//! Contacts: stretches of frames in which an effector stands nearly still near its lowest
//! height (a planted foot, a hand on the floor), found in the BVH forward kinematics. The
//! measurement reports how far effectors slide during them; IK targets of bounded keys are held
//! still through them.

use glam::DVec3;

use crate::units::Conversion;

/// Frames an effector must stand still for to count as a contact (and at least 0.1 s).
pub const CONTACT_MIN_FRAMES: usize = 3;

/// Speed under which an effector counts as still, in skeleton heights per second.
pub const CONTACT_SPEED: f64 = 0.1;

/// Height above an effector's lowest point (over the clip) within which it may be in contact, in
/// skeleton heights.
pub const CONTACT_HEIGHT: f64 = 0.05;

/// A stretch of frames in which an effector stands nearly still near its lowest height (a
/// planted foot, a hand on the floor).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Contact {
    /// The effector joint.
    pub joint: usize,
    /// First frame of the contact.
    pub first: usize,
    /// Last frame of the contact (inclusive).
    pub last: usize,
}

/// The contacts of the `effectors` in the BVH forward kinematics (`reference[frame][joint]`):
/// runs of at least [`CONTACT_MIN_FRAMES`] frames (and 0.1 s) where the effector moves slower
/// than [`CONTACT_SPEED`] heights per second and sits within [`CONTACT_HEIGHT`] heights of its
/// own lowest point along the source's up axis.
pub fn contacts(
    reference: &[Vec<DVec3>],
    effectors: &[usize],
    conv: &Conversion,
    height: f64,
    frame_time: f64,
) -> Vec<Contact> {
    let f = reference.len();
    let mut out = Vec::new();
    if f < 2 || height.is_nan() || height <= 0.0 || frame_time.is_nan() || frame_time <= 0.0 {
        return out;
    }
    // the source's up axis in BVH space
    let up = conv.rotation.inverse() * DVec3::Y;
    let min_frames = CONTACT_MIN_FRAMES.max((0.1 / frame_time).ceil() as usize);
    for &j in effectors {
        let at = |i: usize| reference[i].get(j).copied().unwrap_or(DVec3::ZERO);
        let lowest = (0..f).map(|i| at(i).dot(up)).fold(f64::INFINITY, f64::min);
        let still = |i: usize| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(f - 1));
            let speed = (at(b) - at(a)).length() / ((b - a) as f64 * frame_time);
            speed < CONTACT_SPEED * height && at(i).dot(up) - lowest <= CONTACT_HEIGHT * height
        };
        let mut i = 0;
        while i < f {
            if !still(i) {
                i += 1;
                continue;
            }
            let first = i;
            while i < f && still(i) {
                i += 1;
            }
            if i - first >= min_frames {
                out.push(Contact {
                    joint: j,
                    first,
                    last: i - 1,
                });
            }
        }
    }
    out
}

/// Largest travel of an effector during one of the `contacts`: the farthest it gets from where
/// it stood at the contact's first frame, in BVH units. `positions[frame][k]` holds the
/// position of `effectors[k]`.
pub fn largest_slide(contacts: &[Contact], effectors: &[usize], positions: &[Vec<DVec3>]) -> f64 {
    let mut worst = 0.0f64;
    for c in contacts {
        let Some(k) = effectors.iter().position(|&e| e == c.joint) else {
            continue;
        };
        let Some(start) = positions.get(c.first).and_then(|p| p.get(k)) else {
            continue;
        };
        for p in positions.iter().take(c.last + 1).skip(c.first) {
            if let Some(q) = p.get(k) {
                let d = (*q - *start).length();
                worst = worst.max(if d.is_nan() { f64::INFINITY } else { d });
            }
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::UpAxis;

    /// A foot that swings, stands for 40 frames (drifting 1 mm per frame), then swings again.
    fn steps() -> Vec<Vec<DVec3>> {
        (0..100)
            .map(|i| {
                let p = match i {
                    0..30 => DVec3::new(i as f64, 10.0 + (30 - i) as f64, 0.0),
                    30..70 => DVec3::new(30.0 + 0.1 * (i - 30) as f64, 10.0, 0.0),
                    _ => DVec3::new(34.0 + (i - 70) as f64, 10.0 + (i - 70) as f64, 0.0),
                };
                vec![DVec3::ZERO, p]
            })
            .collect()
    }

    #[test]
    fn a_planted_foot_is_one_contact_and_its_drift_is_the_slide() {
        let conv = Conversion::new(1.0, UpAxis::Y);
        // height 170, 30 fps: still means slower than 17 units/s, i.e. 0.57 per frame
        let found = contacts(&steps(), &[1], &conv, 170.0, 1.0 / 30.0);
        assert_eq!(found.len(), 1, "{found:?}");
        let c = found[0];
        assert_eq!(c.joint, 1);
        // the frames next to the swings move faster than the floor speed
        assert!(
            (30..=31).contains(&c.first) && (68..=69).contains(&c.last),
            "{c:?}"
        );
        let positions: Vec<Vec<DVec3>> = steps().iter().map(|f| vec![f[1]]).collect();
        let slide = largest_slide(&found, &[1], &positions);
        assert!(
            (slide - 0.1 * (c.last - c.first) as f64).abs() < 1e-9,
            "{slide}"
        );
        // the root never moves, but it is not watched
        assert!(contacts(&steps(), &[], &conv, 170.0, 1.0 / 30.0).is_empty());
    }
}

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

/// The contacts of the `effectors` in the BVH forward kinematics (`tracks[k][frame]`, the
/// positions of `effectors[k]`, [`bvh2gltf_bvh::fk::Reference::tracks`]):
/// runs of at least [`CONTACT_MIN_FRAMES`] frames (and 0.1 s) where the effector moves slower
/// than [`CONTACT_SPEED`] heights per second and sits within [`CONTACT_HEIGHT`] heights of its
/// own lowest point along the source's up axis.
pub fn contacts(
    tracks: &[Vec<DVec3>],
    effectors: &[usize],
    conv: &Conversion,
    height: f64,
    frame_time: f64,
) -> Vec<Contact> {
    let f = tracks.first().map_or(0, Vec::len);
    let mut out = Vec::new();
    if f < 2 || height.is_nan() || height <= 0.0 || frame_time.is_nan() || frame_time <= 0.0 {
        return out;
    }
    // the source's up axis in BVH space
    let up = conv.rotation.inverse() * DVec3::Y;
    let min_frames = CONTACT_MIN_FRAMES.max((0.1 / frame_time).ceil() as usize);
    for (&j, track) in effectors.iter().zip(tracks) {
        let at = |i: usize| track.get(i).copied().unwrap_or(DVec3::ZERO);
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

/// Largest travel of an effector during one of its contacts: the farthest it gets from where it
/// stood at the contact's first frame (BVH units), fed one position at a time, frames in
/// increasing order per effector, so that the positions need not be kept. A contact whose first
/// frame is never fed does not count.
#[derive(Clone, Debug)]
pub struct SlideMeter {
    /// Per effector slot: its contacts (first, last), by first frame.
    spans: Vec<Vec<(usize, usize)>>,
    /// Per effector slot: its first contact not yet over.
    next: Vec<usize>,
    /// Per effector slot and contact: where the effector stood at the contact's first frame.
    start: Vec<Vec<Option<DVec3>>>,
    worst: f64,
}

impl SlideMeter {
    /// A meter of the `contacts` of `effectors` (slot `k` is `effectors[k]`).
    pub fn new(contacts: &[Contact], effectors: &[usize]) -> SlideMeter {
        let mut spans: Vec<Vec<(usize, usize)>> = effectors
            .iter()
            .map(|&e| {
                contacts
                    .iter()
                    .filter(|c| c.joint == e)
                    .map(|c| (c.first, c.last))
                    .collect()
            })
            .collect();
        // a joint watched twice counts once, in its first slot
        for k in 0..effectors.len() {
            if effectors[..k].contains(&effectors[k]) {
                spans[k].clear();
            }
        }
        spans.iter_mut().for_each(|s| s.sort_unstable());
        let start = spans.iter().map(|s| vec![None; s.len()]).collect();
        SlideMeter {
            next: vec![0; spans.len()],
            spans,
            start,
            worst: 0.0,
        }
    }

    /// The position `p` of slot `k`'s effector at `frame`.
    pub fn add(&mut self, frame: usize, k: usize, p: DVec3) {
        let Some(spans) = self.spans.get(k) else {
            return;
        };
        let next = &mut self.next[k];
        while spans.get(*next).is_some_and(|&(_, last)| last < frame) {
            *next += 1;
        }
        for (x, &(first, last)) in spans.iter().enumerate().skip(*next) {
            if first > frame {
                break;
            }
            if frame > last {
                continue;
            }
            if frame == first {
                self.start[k][x] = Some(p);
            }
            if let Some(start) = self.start[k][x] {
                let d = (p - start).length();
                self.worst = self.worst.max(if d.is_nan() { f64::INFINITY } else { d });
            }
        }
    }

    /// The largest travel so far (BVH units).
    pub fn worst(&self) -> f64 {
        self.worst
    }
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
    fn the_slide_meter_finds_each_contacts_farthest_travel_from_its_start() {
        // two effectors; slot 0 has two contacts, slot 1 one that overlaps them in time
        let contacts = [
            Contact {
                joint: 7,
                first: 2,
                last: 4,
            },
            Contact {
                joint: 9,
                first: 0,
                last: 9,
            },
            Contact {
                joint: 7,
                first: 6,
                last: 8,
            },
        ];
        let pos = |i: usize, k: usize| DVec3::new(i as f64 * (k + 1) as f64, 0.0, 0.0);
        let mut meter = SlideMeter::new(&contacts, &[7, 9]);
        for i in 0..12 {
            for k in 0..2 {
                meter.add(i, k, pos(i, k));
            }
        }
        // slot 0: 2 units (frames 2..4 and 6..8, 1 per frame); slot 1: 9 frames x 2 = 18
        assert_eq!(meter.worst(), 18.0);
        let mut only_first = SlideMeter::new(&contacts[..1], &[7, 9]);
        (0..12).for_each(|i| only_first.add(i, 0, pos(i, 0)));
        assert_eq!(only_first.worst(), 2.0);
        // a NaN position during a contact is the worst slide, not hidden
        let mut nan = SlideMeter::new(&contacts[..1], &[7]);
        nan.add(2, 0, DVec3::ZERO);
        nan.add(3, 0, DVec3::NAN);
        assert_eq!(nan.worst(), f64::INFINITY);
        // positions outside every contact do not count, nor a contact whose start is not seen
        let mut outside = SlideMeter::new(&contacts[..1], &[7]);
        (5..12).for_each(|i| outside.add(i, 0, pos(i, 0)));
        assert_eq!(outside.worst(), 0.0);
        let mut late = SlideMeter::new(&contacts[..1], &[7]);
        (3..12).for_each(|i| late.add(i, 0, pos(i, 0)));
        assert_eq!(late.worst(), 0.0);
    }

    #[test]
    fn a_planted_foot_is_one_contact_and_its_drift_is_the_slide() {
        let conv = Conversion::new(1.0, UpAxis::Y);
        // height 170, 30 fps: still means slower than 17 units/s, i.e. 0.57 per frame
        let tracks = bvh2gltf_bvh::fk::Reference::from(&steps()).tracks(&[1]);
        let found = contacts(&tracks, &[1], &conv, 170.0, 1.0 / 30.0);
        assert_eq!(found.len(), 1, "{found:?}");
        let c = found[0];
        assert_eq!(c.joint, 1);
        // the frames next to the swings move faster than the floor speed
        assert!(
            (30..=31).contains(&c.first) && (68..=69).contains(&c.last),
            "{c:?}"
        );
        let mut meter = SlideMeter::new(&found, &[1]);
        for (i, f) in steps().iter().enumerate() {
            meter.add(i, 0, f[1]);
        }
        let slide = meter.worst();
        assert!(
            (slide - 0.1 * (c.last - c.first) as f64).abs() < 1e-9,
            "{slide}"
        );
        // the root never moves, but it is not watched
        assert!(contacts(&[], &[], &conv, 170.0, 1.0 / 30.0).is_empty());
    }
}

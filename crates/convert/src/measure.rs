//! Error of a played-back glTF against the original BVH forward kinematics, at every BVH frame.
//!
//! The reference is [`bvh2gltf_bvh::fk`] on the BVH channel values; the candidate is what a runtime
//! shows, sampled by [`bvh2gltf_runtime`] from the written file. glTF positions are mapped back into
//! BVH space through the known unit/axis conversion, so errors are in BVH units and in % of the
//! skeleton height (the largest extent of the rest pose, joints and End Sites).

use glam::DVec3;

use crate::animation::key_time;
use crate::units::Conversion;
use bvh2gltf_bvh::Bvh;
use bvh2gltf_runtime::Rig;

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
pub fn compare(
    bvh: &Bvh,
    reference: &[Vec<DVec3>],
    rig: &Rig,
    conv: &Conversion,
    height: f64,
) -> Result<ErrorStats, String> {
    compare_with(bvh, reference, rig, conv, height, false)
}

/// Like [`compare`], with the runtime IK pass applied after sampling when `ik` is true.
pub fn compare_with(
    bvh: &Bvh,
    reference: &[Vec<DVec3>],
    rig: &Rig,
    conv: &Conversion,
    height: f64,
    ik: bool,
) -> Result<ErrorStats, String> {
    let matched = match_nodes(bvh, rig);
    if let Some(j) = matched.iter().position(|m| m.is_none()) {
        return Err(format!(
            "the glTF has no node named '{}'",
            bvh.joints[j].name
        ));
    }
    let names: Vec<String> = bvh.joints.iter().map(|j| j.name.clone()).collect();
    let mut acc = ErrorAccumulator::default();
    let mut scratch = Vec::new();
    let mut world = Vec::new();
    for (i, frame) in reference.iter().enumerate() {
        // The frame's time on a float32 timeline (how key times are stored), so a key meant for
        // frame i is hit exactly rather than a few ulp beside it.
        let t = key_time(i, bvh.frame_time) as f64;
        if ik {
            rig.world_positions_ik(t, &mut scratch, &mut world);
        } else {
            rig.world_positions(t, &mut scratch, &mut world);
        }
        for (j, (&want, m)) in frame.iter().zip(&matched).enumerate() {
            let got = conv.point_back(world[m.unwrap_or(0)]);
            acc.add((got - want).length(), i, j);
        }
    }
    Ok(acc.finish(height, conv.scale, &names))
}

//! The IK pass: after LINEAR sampling, each chain's effector is moved onto its interpolated
//! target node (position and orientation), so effectors follow their restored paths; the head
//! chain goes first, then the limbs.
//!
//! The pass runs at every time, keys included: a target may be keyed at other times than the
//! joints of its chain (`--keys bounded --ik-targets`), so the sampled pose at a target key is
//! not in general the pose that puts the effector on the target. Where it already is (targets
//! keyed with the joints, at a shared key), the solvers change the pose only by rounding (see
//! [`crate::ik`]). The pass assumes unit node scales (what this converter writes).

use bvh2gltf_core::Transform;

use crate::extras::Solver;
use crate::load::Rig;
use crate::sample::Pose;

/// CCD sweeps per chain and frame in the runtime IK pass.
const CCD_ITERATIONS: usize = 16;

impl Rig {
    /// Local pose at time `t` after the IK pass (see [`crate::ik_pass`]).
    pub fn local_pose_ik(&self, t: f64, out: &mut Pose) {
        self.local_pose(t, out);
        self.ik_pass(out);
    }

    /// The IK pass over a sampled local pose `out` (see [`crate::ik_pass`]).
    pub fn ik_pass(&self, out: &mut Pose) {
        let mut world = Vec::with_capacity(self.nodes.len());
        for c in &self.ik {
            self.world_transforms(out, &mut world);
            let parent_world = self.nodes[c.chain[0]]
                .parent
                .map_or(Transform::IDENTITY, |p| world[p]);
            let target = match self.nodes[c.target].parent {
                Some(p) => world[p].compose(&out[c.target].transform),
                None => out[c.target].transform,
            };
            let locals: Vec<Transform> = c.chain.iter().map(|&j| out[j].transform).collect();
            let solution = match (c.solver, <&[Transform; 3]>::try_from(locals.as_slice())) {
                (Solver::TwoBone, Ok(three)) => crate::ik::two_bone(
                    parent_world,
                    three,
                    target.translation,
                    Some(target.rotation),
                ),
                _ => {
                    let length: f64 = locals.iter().skip(1).map(|l| l.translation.length()).sum();
                    crate::ik::ccd(
                        parent_world,
                        &locals,
                        target.translation,
                        Some(target.rotation),
                        1e-6 * length.max(f64::MIN_POSITIVE),
                        CCD_ITERATIONS,
                    )
                }
            };
            for (&j, q) in c.chain.iter().zip(solution.rotations) {
                out[j].transform.rotation = q;
            }
        }
    }
}

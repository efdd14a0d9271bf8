//! The animation's `extras.bvh2gltf` object: a typed, versioned description of the IK chains,
//! written by the converter and read by the runtime.
//!
//! ```json
//! {"bvh2gltf": {"version": 1, "ik": [{"part": "left_hand", "effector": "LeftHand",
//!   "effector_node": 20, "chain": ["LeftArm", "LeftForeArm", "LeftHand"], "chain_nodes": [18, 19, 20],
//!   "target": "LeftHand_ik_target", "target_node": 40, "solver": "two_bone"}]}}
//! ```

use serde::{Deserialize, Serialize};

/// The version of the extras this crate writes and reads.
pub const IK_EXTRAS_VERSION: u32 = 1;

/// How an IK chain is solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// Analytic two-bone IK on (grandparent, parent, effector).
    TwoBone,
    /// Cyclic coordinate descent on the whole chain.
    Ccd,
}

/// The `extras` of an animation written by bvh2gltf.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct AnimationExtras {
    /// The bvh2gltf part.
    pub bvh2gltf: IkExtras,
}

/// `extras.bvh2gltf`: the version and the IK chains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct IkExtras {
    /// Format version ([`IK_EXTRAS_VERSION`]).
    pub version: u32,
    /// One entry per IK chain.
    pub ik: Vec<IkChainExtra>,
}

/// One IK chain as stored in the file.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct IkChainExtra {
    /// The body part of the effector (`head`, `left_hand`, ...).
    pub part: String,
    /// Name of the effector joint.
    pub effector: String,
    /// Node index of the effector.
    pub effector_node: usize,
    /// Joint names of the chain, from its root down to the effector.
    pub chain: Vec<String>,
    /// Node indices of the chain, in the same order.
    pub chain_nodes: Vec<usize>,
    /// Name of the target node.
    pub target: String,
    /// Node index of the target node.
    pub target_node: usize,
    /// How the chain is solved.
    pub solver: Solver,
}

impl AnimationExtras {
    /// Extras of the current version holding these chains.
    pub fn new(ik: Vec<IkChainExtra>) -> AnimationExtras {
        AnimationExtras {
            bvh2gltf: IkExtras {
                version: IK_EXTRAS_VERSION,
                ik,
            },
        }
    }
}

impl IkChainExtra {
    /// An entry from its parts.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        part: &str,
        effector: &str,
        effector_node: usize,
        chain: Vec<String>,
        chain_nodes: Vec<usize>,
        target: &str,
        target_node: usize,
        solver: Solver,
    ) -> IkChainExtra {
        IkChainExtra {
            part: part.to_string(),
            effector: effector.to_string(),
            effector_node,
            chain,
            chain_nodes,
            target: target.to_string(),
            target_node,
            solver,
        }
    }
}

/// One IK chain of a loaded rig, checked against its node list.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IkChain {
    /// Node indices of the chain, from its root down to the effector.
    pub chain: Vec<usize>,
    /// Node index of the target the effector follows.
    pub target: usize,
    /// The solver (a two-bone entry whose chain is not three joints long is solved by CCD).
    pub solver: Solver,
}

/// The IK chains of an animation's extras, checked against `nodes` nodes.
///
/// Extras of another tool, of another version, or entries that do not fit the node list give no
/// chain: the file then plays as a plain animation.
pub fn ik_chains(extras: Option<&serde_json::Value>, nodes: usize) -> Vec<IkChain> {
    let Some(b) = extras.and_then(|e| e.get("bvh2gltf")) else {
        return Vec::new();
    };
    if b.get("version").and_then(|v| v.as_u64()) != Some(IK_EXTRAS_VERSION as u64) {
        return Vec::new();
    }
    let Some(list) = b.get("ik").and_then(|l| l.as_array()) else {
        return Vec::new();
    };
    list.iter()
        .filter_map(|c| serde_json::from_value::<IkChainExtra>(c.clone()).ok())
        .filter_map(|c| {
            let fits = !c.chain_nodes.is_empty()
                && c.chain_nodes
                    .iter()
                    .chain([&c.target_node])
                    .all(|&k| k < nodes);
            let solver = match c.solver {
                Solver::TwoBone if c.chain_nodes.len() == 3 => Solver::TwoBone,
                _ => Solver::Ccd,
            };
            fits.then_some(IkChain {
                chain: c.chain_nodes,
                target: c.target_node,
                solver,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(nodes: Vec<usize>, target: usize, solver: Solver) -> IkChainExtra {
        let names = nodes.iter().map(|n| format!("j{n}")).collect();
        IkChainExtra::new("left_hand", "j2", 2, names, nodes, "t", target, solver)
    }

    #[test]
    fn written_extras_read_back() {
        let x = AnimationExtras::new(vec![
            entry(vec![0, 1, 2], 5, Solver::TwoBone),
            entry(vec![0, 1], 4, Solver::TwoBone),
        ]);
        let v = serde_json::to_value(&x).unwrap();
        assert_eq!(v["bvh2gltf"]["version"], 1);
        assert_eq!(v["bvh2gltf"]["ik"][0]["solver"], "two_bone");
        let chains = ik_chains(Some(&v), 6);
        assert_eq!(chains.len(), 2);
        assert_eq!(chains[0].solver, Solver::TwoBone);
        // a two-bone entry on a two-joint chain falls back to CCD
        assert_eq!(chains[1].solver, Solver::Ccd);
        // chains that do not fit the node list are dropped
        assert_eq!(ik_chains(Some(&v), 5).len(), 1);
    }

    #[test]
    fn other_versions_and_shapes_give_no_chains() {
        let mut v = serde_json::to_value(AnimationExtras::new(vec![entry(
            vec![0, 1, 2],
            3,
            Solver::Ccd,
        )]))
        .unwrap();
        assert_eq!(ik_chains(Some(&v), 4).len(), 1);
        v["bvh2gltf"]["version"] = 2.into();
        assert!(ik_chains(Some(&v), 4).is_empty());
        assert!(ik_chains(Some(&serde_json::json!({"other": 1})), 4).is_empty());
        assert!(ik_chains(
            Some(&serde_json::json!({"bvh2gltf": {"version": 1, "ik": 3}})),
            4
        )
        .is_empty());
        assert!(ik_chains(None, 4).is_empty());
    }
}

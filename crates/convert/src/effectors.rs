//! End-effectors (head, hands, feet) found from joint names and the hierarchy, and their IK chains.
//!
//! A joint's name is reduced to a *base*: the namespace before the last `:` or `|` is dropped
//! (`mixamorig:LeftHand`), a Second Life `m` prefix before a capital is dropped (`mWristLeft`),
//! a side cue is taken off (`Left`/`Right` at either end, `L`/`R`/`l`/`r` before a capital or with
//! `_`/`.`/`-` at either end: `lHand`, `Hand_L`, `L_Foot`), and what is left is lower-cased without
//! separators. The effectors are the joints whose base is exactly:
//! - head: `head`;
//! - hands: `hand` or `wrist` (so `LeftHandThumb1` and `LeftHand_End` are not hands: on a
//!   skeleton with fingers the effector is the wrist-level joint, and the fingers follow it);
//! - feet: `foot` or `ankle` (the ankle-level joint; toes follow it).
//!
//! When several joints qualify for one slot, the one nearest the root wins (then file order).
//! End Sites are never effectors. A skeleton may lack some (a legs-only clip has only feet).
//! A skeleton where no name matches falls back to its topology: every leaf joint is watched.
//! The IK chain of a hand or foot is the effector with its parent and grandparent (shoulder-elbow-
//! wrist, hip-knee-ankle): an analytic two-bone problem. The head's chain runs from the head up the
//! spine (at most 6 joints), never into a root or a joint that also carries the feet (the hips),
//! and is solved by CCD.

use bvh2gltf_bvh::Bvh;

/// Which body part an effector is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// The head.
    Head,
    /// The left hand.
    LeftHand,
    /// The right hand.
    RightHand,
    /// The left foot.
    LeftFoot,
    /// The right foot.
    RightFoot,
    /// Named by the user (`--effectors`).
    Custom,
}

impl Part {
    /// The part's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Part::Head => "head",
            Part::LeftHand => "left_hand",
            Part::RightHand => "right_hand",
            Part::LeftFoot => "left_foot",
            Part::RightFoot => "right_foot",
            Part::Custom => "custom",
        }
    }
}

pub use bvh2gltf_runtime::Solver;

/// One end-effector and its IK chain.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Effector {
    /// The body part.
    pub part: Part,
    /// Joint index of the effector.
    pub joint: usize,
    /// Joint indices of the IK chain, from its root down to the effector (inclusive).
    pub chain: Vec<usize>,
    /// How the chain is solved.
    pub solver: Solver,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
    None,
}

/// Splits a side cue off a name: returns the side and the rest.
fn side_of(name: &str) -> (Side, String) {
    let lower = name.to_ascii_lowercase();
    for (cue, side) in [("left", Side::Left), ("right", Side::Right)] {
        if lower.starts_with(cue) {
            return (side, name[cue.len()..].to_string());
        }
        if lower.ends_with(cue) {
            return (side, name[..name.len() - cue.len()].to_string());
        }
    }
    let b = name.as_bytes();
    let sep = |c: u8| matches!(c, b'_' | b'.' | b'-' | b' ');
    let side = |c: u8| match c {
        b'l' | b'L' => Side::Left,
        b'r' | b'R' => Side::Right,
        _ => Side::None,
    };
    if b.len() >= 2 {
        // lHand, LHand (L/R before a capital), L_Hand
        let s = side(b[0]);
        if s != Side::None
            && (sep(b[1])
                || (b[1].is_ascii_uppercase()
                    && (b[0].is_ascii_lowercase() || b.len() > 2 && b[2].is_ascii_lowercase())))
        {
            return (s, name[1..].to_string());
        }
        // Hand_L, Hand.l
        let s = side(b[b.len() - 1]);
        if s != Side::None && sep(b[b.len() - 2]) {
            return (s, name[..name.len() - 1].to_string());
        }
    }
    (Side::None, name.to_string())
}

fn base(rest: &str) -> String {
    rest.chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect::<String>()
        .to_ascii_lowercase()
}

/// The body part a joint name denotes, if it is an effector name.
pub fn classify(name: &str) -> Option<Part> {
    let mut n = name.rsplit([':', '|']).next().unwrap_or(name);
    let b = n.as_bytes();
    if b.len() > 2 && b[0] == b'm' && b[1].is_ascii_uppercase() {
        n = &n[1..];
    }
    let (side, rest) = side_of(n);
    match (side, base(&rest).as_str()) {
        (Side::None, "head") => Some(Part::Head),
        (Side::Left, "hand" | "wrist") => Some(Part::LeftHand),
        (Side::Right, "hand" | "wrist") => Some(Part::RightHand),
        (Side::Left, "foot" | "ankle") => Some(Part::LeftFoot),
        (Side::Right, "foot" | "ankle") => Some(Part::RightFoot),
        _ => None,
    }
}

fn depth(bvh: &Bvh, mut j: usize) -> usize {
    let mut d = 0;
    while let Some(p) = bvh.joints[j].parent {
        d += 1;
        j = p;
    }
    d
}

fn is_ancestor(bvh: &Bvh, a: usize, mut j: usize) -> bool {
    while let Some(p) = bvh.joints[j].parent {
        if p == a {
            return true;
        }
        j = p;
    }
    false
}

/// The IK chain for an effector joint: two-bone on (grandparent, parent, effector) for limbs and
/// custom effectors (CCD when the chain is shorter); for the head, CCD up the spine, stopping
/// below any joint that also carries the legs (`stop_above`).
pub fn chain_for(
    bvh: &Bvh,
    joint: usize,
    part: Part,
    stop_above: &[usize],
) -> (Vec<usize>, Solver) {
    let mut chain = vec![joint];
    let limit = if part == Part::Head { 6 } else { 3 };
    let mut j = joint;
    while chain.len() < limit {
        match bvh.joints[j].parent {
            // never include a root (it carries the clip's placement), nor the hips level
            Some(p)
                if bvh.joints[p].parent.is_some()
                    && (limit == 3 || !stop_above.iter().any(|&f| is_ancestor(bvh, p, f))) =>
            {
                chain.push(p);
                j = p;
            }
            _ => break,
        }
    }
    chain.reverse();
    let solver = if chain.len() == 3 && part != Part::Head {
        Solver::TwoBone
    } else {
        Solver::Ccd
    };
    (chain, solver)
}

/// Detects the effectors of a skeleton by name (see the module docs), in part order.
///
/// When no joint has an effector name, falls back to the topology: every leaf joint (a joint
/// whose only children are End Sites, or that has none) becomes a [`Part::Custom`] effector, so
/// feature detection still watches the ends of every limb.
pub fn detect(bvh: &Bvh) -> Vec<Effector> {
    let by_name = detect_by_name(bvh);
    if !by_name.is_empty() {
        return by_name;
    }
    let children = bvh.child_lists();
    let leaves: Vec<usize> = (0..bvh.joints.len())
        .filter(|&j| !bvh.joints[j].end_site && bvh.joints[j].parent.is_some())
        .filter(|&j| children[j].iter().all(|&c| bvh.joints[c].end_site))
        .collect();
    leaves
        .into_iter()
        .map(|joint| {
            let (chain, solver) = chain_for(bvh, joint, Part::Custom, &[]);
            Effector {
                part: Part::Custom,
                joint,
                chain,
                solver,
            }
        })
        .collect()
}

fn detect_by_name(bvh: &Bvh) -> Vec<Effector> {
    let mut best: Vec<(Part, usize, usize)> = Vec::new(); // (part, depth, joint)
    for (j, joint) in bvh.joints.iter().enumerate() {
        if joint.end_site {
            continue;
        }
        let Some(part) = classify(&joint.name) else {
            continue;
        };
        let d = depth(bvh, j);
        match best.iter_mut().find(|b| b.0 == part) {
            Some(b) if d < b.1 => *b = (part, d, j),
            Some(_) => {}
            None => best.push((part, d, j)),
        }
    }
    best.sort();
    let feet = feet_of(&best);
    best.into_iter()
        .map(|(part, _, joint)| {
            let (chain, solver) = chain_for(bvh, joint, part, &feet);
            Effector {
                part,
                joint,
                chain,
                solver,
            }
        })
        .collect()
}

fn feet_of(found: &[(Part, usize, usize)]) -> Vec<usize> {
    found
        .iter()
        .filter(|f| matches!(f.0, Part::LeftFoot | Part::RightFoot))
        .map(|f| f.2)
        .collect()
}

/// Effectors named by the user: exact joint names; an error names the first that is missing.
pub fn from_names(bvh: &Bvh, names: &[String]) -> Result<Vec<Effector>, String> {
    let feet: Vec<usize> = detect(bvh)
        .iter()
        .filter(|e| matches!(e.part, Part::LeftFoot | Part::RightFoot))
        .map(|e| e.joint)
        .collect();
    names
        .iter()
        .map(|n| {
            let joint = bvh
                .joints
                .iter()
                .position(|j| !j.end_site && j.name == *n)
                .ok_or_else(|| format!("no joint named '{n}' for --effectors"))?;
            let part = classify(n).unwrap_or(Part::Custom);
            let (chain, solver) = chain_for(bvh, joint, part, &feet);
            Ok(Effector {
                part,
                joint,
                chain,
                solver,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unnamed_skeletons_fall_back_to_their_leaves() {
        let text = "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n JOINT b\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  JOINT c\n  {\n   OFFSET 0 1 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n   End Site\n   {\n    OFFSET 0 1 0\n   }\n  }\n }\n JOINT d\n {\n  OFFSET 1 0 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 0 0 0 0 0 0 0 0 0\n";
        let bvh = bvh2gltf_bvh::parse(text.as_bytes(), &Default::default()).unwrap();
        let e = detect(&bvh);
        let names: Vec<&str> = e
            .iter()
            .map(|e| bvh.joints[e.joint].name.as_str())
            .collect();
        assert_eq!(names, ["c", "d"]);
        assert!(e.iter().all(|e| e.part == Part::Custom));
        assert_eq!(e[0].chain, vec![1, 2]); // b > c: the root is never part of a chain
    }

    #[test]
    fn names_from_every_corpus_convention() {
        let cases = [
            ("Head", Some(Part::Head)),
            ("head", Some(Part::Head)),
            ("mHead", Some(Part::Head)),
            ("mixamorig:Head", Some(Part::Head)),
            ("mixamorig:HeadTop_End", None),
            ("LeftHand", Some(Part::LeftHand)),
            ("RightHand", Some(Part::RightHand)),
            ("LeftHand_End", None),
            ("LeftHandThumb1", None),
            ("mHandMiddle1Left", None),
            ("LeftWrist", Some(Part::LeftHand)),
            ("mWristLeft", Some(Part::LeftHand)),
            ("lHand", Some(Part::LeftHand)),
            ("rHand", Some(Part::RightHand)),
            ("Hand_L", Some(Part::LeftHand)),
            ("Hand_R", Some(Part::RightHand)),
            ("mixamorig:LeftHand", Some(Part::LeftHand)),
            ("LeftFoot", Some(Part::LeftFoot)),
            ("RightAnkle", Some(Part::RightFoot)),
            ("lFoot", Some(Part::LeftFoot)),
            ("rFoot", Some(Part::RightFoot)),
            ("Foot_L", Some(Part::LeftFoot)),
            ("mAnkleRight", Some(Part::RightFoot)),
            ("L_Foot", Some(Part::LeftFoot)),
            ("LeftForeFoot", None),
            ("LeftToeBase", None),
            ("LHipJoint", None),
            ("Neck", None),
            ("lShldr", None),
            ("mFaceForeheadLeft", None),
        ];
        for (name, want) in cases {
            assert_eq!(classify(name), want, "{name}");
        }
    }
}

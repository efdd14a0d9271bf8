//! End-effectors (head, hands, feet) found from joint names and the hierarchy, and their IK chains.
//!
//! A joint's name is split into lower-case words (at separators and case changes, after any
//! `namespace:`) and matched against a small table (see [`classify`]): the head is a name ending
//! in `head` with no side; a hand ends in `hand` or `wrist`, a foot in `foot` or `ankle`, with a
//! side word (`l`, `left`, `r`, `right`) next to it (`LeftHand`, `Hand_L`, `hand.L`, `L_Wrist`,
//! `CC_Base_L_Hand`, `Bip01 L Foot`, `mWristLeft`, `lhand`), so on a skeleton with fingers the
//! effector is the wrist-level joint (`LeftHandThumb1` and `LeftHand_End` are not hands) and toes
//! follow the ankle. IK, twist and helper bones (`ik_hand_l`, `hand_twist_01_l`) and chain tips
//! (`HeadTop_End`) are never effectors. Case does not matter.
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
}

/// The words of a joint name, lower-case: split at separators and at case changes
/// (`CC_Base_L_Hand` -> cc base l hand, `mWristLeft` -> m wrist left, `LHand` -> l hand).
fn tokens(name: &str) -> Vec<String> {
    let mut out = Vec::new();
    for word in name.split(|c: char| !c.is_ascii_alphanumeric()) {
        let cs: Vec<char> = word.chars().collect();
        let mut start = 0;
        for i in 1..cs.len() {
            let lower_upper = cs[i - 1].is_ascii_lowercase() && cs[i].is_ascii_uppercase();
            let acronym_end = cs[i - 1].is_ascii_uppercase()
                && cs[i].is_ascii_uppercase()
                && cs.get(i + 1).is_some_and(|c| c.is_ascii_lowercase());
            if lower_upper || acronym_end {
                out.push(cs[start..i].iter().collect::<String>().to_ascii_lowercase());
                start = i;
            }
        }
        if start < cs.len() {
            out.push(cs[start..].iter().collect::<String>().to_ascii_lowercase());
        }
    }
    out
}

fn side_word(t: &str) -> Option<Side> {
    match t {
        "l" | "left" => Some(Side::Left),
        "r" | "right" => Some(Side::Right),
        _ => None,
    }
}

/// Which effector a word names: 0 head, 1 hand, 2 foot.
fn part_word(t: &str) -> Option<u8> {
    match t {
        "head" => Some(0),
        "hand" | "wrist" => Some(1),
        "foot" | "ankle" => Some(2),
        _ => None,
    }
}

/// Words that make a joint something other than the body part: IK and helper bones, twist
/// bones, the tip of a chain.
const NOT_A_BODY_PART: [&str; 11] = [
    "ik", "twist", "roll", "end", "nub", "top", "target", "pole", "ctrl", "helper", "site",
];

/// The body part a joint name denotes, if it is an effector name.
///
/// The name (after any `namespace:` or `path|`) is split into lower-case words. It names a part
/// when its last word is the part (`head`; `hand`/`wrist`; `foot`/`ankle`), or its last word is a
/// side and the one before it the part, with the side (`l`, `left`, `r`, `right`) next to the part
/// for hands and feet, and no side for the head; any words may come before (`CC_Base_L_Hand`,
/// `Bip01 L Foot`, `Skeleton_LHand`). A single word may join side and part (`lhand`, `rfoot`).
/// A name with a word such as `ik`, `twist`, `end` or `nub` (`ik_hand_l`, `HeadTop_End`) is not
/// an effector.
pub fn classify(name: &str) -> Option<Part> {
    let n = name.rsplit([':', '|']).next().unwrap_or(name);
    let mut t = tokens(n);
    if t.iter().any(|w| NOT_A_BODY_PART.contains(&w.as_str())) {
        return None;
    }
    // `lhand`, `righthand`: a side glued to the part in one word.
    if let Some(last) = t.last().cloned() {
        for cue in ["left", "right", "l", "r"] {
            if let Some(rest) = last.strip_prefix(cue) {
                if matches!(part_word(rest), Some(1 | 2)) {
                    t.pop();
                    t.push(cue.to_string());
                    t.push(rest.to_string());
                    break;
                }
            }
        }
    }
    let (part, side) = match t.as_slice() {
        [.., p, s] if part_word(p).is_some() && side_word(s).is_some() => {
            (part_word(p)?, side_word(s))
        }
        [.., s, p] if part_word(p).is_some() && side_word(s).is_some() => {
            (part_word(p)?, side_word(s))
        }
        [.., p] if part_word(p).is_some() => (part_word(p)?, None),
        _ => return None,
    };
    match (part, side) {
        (0, None) => Some(Part::Head),
        (1, Some(Side::Left)) => Some(Part::LeftHand),
        (1, Some(Side::Right)) => Some(Part::RightHand),
        (2, Some(Side::Left)) => Some(Part::LeftFoot),
        (2, Some(Side::Right)) => Some(Part::RightFoot),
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

/// The hands, feet and custom effectors (everything but the head): the joints whose contacts
/// (a planted foot, a hand on the floor) are watched for sliding.
pub fn limbs(effectors: &[Effector]) -> Vec<usize> {
    effectors
        .iter()
        .filter(|e| e.part != Part::Head)
        .map(|e| e.joint)
        .collect()
}

/// Detects the effectors of a skeleton by name (see the module docs), in part order.
///
/// When no joint has an effector name, falls back to the topology: the ends of the (at most
/// five) longest limbs become [`Part::Custom`] effectors (see [`extremities`]), so feature
/// detection watches the limbs, not every finger and toe.
pub fn detect(bvh: &Bvh) -> Vec<Effector> {
    let by_name = detect_by_name(bvh);
    if !by_name.is_empty() {
        return by_name;
    }
    extremities(bvh, 5)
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

/// The ends of the `n` longest limbs of the rest pose, in joint order: leaf joints (whose only
/// children are End Sites, or none) picked one at a time, each time the one whose branch (the
/// bone length from it up to the nearest joint already on a picked limb, the root at first) is
/// longest. Fingers and toes branch off a picked arm or leg a few centimetres from its end, so
/// they come last.
pub fn extremities(bvh: &Bvh, n: usize) -> Vec<usize> {
    let children = bvh.child_lists();
    let leaves: Vec<usize> = (0..bvh.joints.len())
        .filter(|&j| !bvh.joints[j].end_site && bvh.joints[j].parent.is_some())
        .filter(|&j| children[j].iter().all(|&c| bvh.joints[c].end_site))
        .collect();
    let length = |j: usize| {
        let o = bvh.joints[j].offset;
        (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt()
    };
    let mut covered = vec![false; bvh.joints.len()];
    for (j, joint) in bvh.joints.iter().enumerate() {
        covered[j] = joint.parent.is_none();
    }
    let mut picked = Vec::new();
    while picked.len() < n {
        let branch = |leaf: usize| {
            let (mut j, mut len) = (leaf, 0.0);
            while !covered[j] {
                len += length(j);
                match bvh.joints[j].parent {
                    Some(p) => j = p,
                    None => break,
                }
            }
            len
        };
        let best = leaves
            .iter()
            .filter(|l| !picked.contains(*l))
            .map(|&l| (branch(l), l))
            .fold(None, |b: Option<(f64, usize)>, c| match b {
                Some(b) if b.0 >= c.0 => Some(b),
                _ => Some(c),
            });
        let Some((_, leaf)) = best else { break };
        picked.push(leaf);
        let mut j = leaf;
        while !covered[j] {
            covered[j] = true;
            match bvh.joints[j].parent {
                Some(p) => j = p,
                None => break,
            }
        }
    }
    picked.sort_unstable();
    picked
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

/// Effectors named by the user: exact joint names, each once (a repeated name counts once); an
/// error names the first that is missing.
pub fn from_names(bvh: &Bvh, names: &[String]) -> Result<Vec<Effector>, String> {
    let feet: Vec<usize> = detect(bvh)
        .iter()
        .filter(|e| matches!(e.part, Part::LeftFoot | Part::RightFoot))
        .map(|e| e.joint)
        .collect();
    names
        .iter()
        .enumerate()
        .filter(|(k, n)| !names[..*k].contains(n))
        .map(|(_, n)| {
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

    /// Head, left hand, right hand, left foot, right foot, then joints that are none of them,
    /// in the naming schemes of the tools that write BVH.
    const SCHEMES: [(&str, [&str; 5], &[&str]); 16] = [
        (
            "CMU",
            ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"],
            &["LeftHandIndex1", "LThumb", "LeftToeBase", "LeftUpLeg"],
        ),
        (
            "Mixamo",
            [
                "mixamorig:Head",
                "mixamorig:LeftHand",
                "mixamorig:RightHand",
                "mixamorig:LeftFoot",
                "mixamorig:RightFoot",
            ],
            &[
                "mixamorig:HeadTop_End",
                "mixamorig:LeftHandThumb1",
                "mixamorig:LeftToe_End",
            ],
        ),
        (
            "Bandai Namco",
            ["Head", "Hand_L", "Hand_R", "Foot_L", "Foot_R"],
            &["Toes_L", "LowerArm_L", "UpperLeg_R"],
        ),
        (
            "Second Life",
            [
                "mHead",
                "mWristLeft",
                "mWristRight",
                "mAnkleLeft",
                "mAnkleRight",
            ],
            &[
                "mHandMiddle1Left",
                "mToeLeft",
                "mFaceForeheadLeft",
                "mShoulderRight",
            ],
        ),
        (
            "MakeHuman",
            ["head", "hand.L", "hand.R", "foot.L", "foot.R"],
            &["finger1-1.L", "toe1-1.R", "lowerarm01.L"],
        ),
        (
            "Reallusion CC3/CC4",
            [
                "CC_Base_Head",
                "CC_Base_L_Hand",
                "CC_Base_R_Hand",
                "CC_Base_L_Foot",
                "CC_Base_R_Foot",
            ],
            &[
                "CC_Base_L_ForearmTwist01",
                "CC_Base_L_CalfTwist02",
                "CC_Base_L_ToeBase",
                "CC_Base_R_Thumb1",
                "CC_Base_FacialBone",
                "CC_Base_L_Eye",
            ],
        ),
        (
            "Rokoko",
            ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"],
            &["LeftFinger1Tip", "LeftToe", "HeadTop_End"],
        ),
        (
            "Xsens MVN",
            ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"],
            &["LeftToe", "LeftForeArm", "LeftLowerLeg"],
        ),
        (
            "Perception Neuron",
            ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"],
            &["LeftInHandIndex", "LeftHandIndex1", "RightHandThumb3"],
        ),
        (
            "OptiTrack Motive",
            [
                "Skeleton_Head",
                "Skeleton_LHand",
                "Skeleton_RHand",
                "Skeleton_LFoot",
                "Skeleton_RFoot",
            ],
            &[
                "Skeleton_LUArm",
                "Skeleton_LFArm",
                "Skeleton_LToe",
                "Skeleton_RShin",
            ],
        ),
        (
            "Vicon Shogun",
            [
                "Actor1:Head",
                "Actor1:LeftHand",
                "Actor1:RightHand",
                "Actor1:LeftFoot",
                "Actor1:RightFoot",
            ],
            &["Actor1:LeftHandIndex1", "Actor1:LeftToeBase"],
        ),
        (
            "Unreal mannequin",
            ["head", "hand_l", "hand_r", "foot_l", "foot_r"],
            &[
                "ik_hand_l",
                "ik_hand_gun",
                "ik_foot_r",
                "lowerarm_twist_01_l",
                "ball_l",
                "thumb_01_l",
            ],
        ),
        (
            "SMPL",
            [
                "head",
                "left_wrist",
                "right_wrist",
                "left_ankle",
                "right_ankle",
            ],
            &["left_collar", "left_knee", "jaw"],
        ),
        (
            "3ds Max Biped",
            [
                "Bip01 Head",
                "Bip01 L Hand",
                "Bip01 R Hand",
                "Bip01 L Foot",
                "Bip01 R Foot",
            ],
            &[
                "Bip01 HeadNub",
                "Bip01 L Finger0",
                "Bip01 L Toe0",
                "Bip01 L Forearm",
            ],
        ),
        (
            "lower-case research code",
            ["head", "lhand", "rhand", "lfoot", "rfoot"],
            &["lshoulder", "ltoe", "lelbow"],
        ),
        (
            "upper-case",
            ["HEAD", "L_WRIST", "R_WRIST", "L_ANKLE", "R_ANKLE"],
            &["L_ELBOW", "R_KNEE", "L_TOE"],
        ),
    ];

    #[test]
    fn names_from_every_naming_scheme() {
        let parts = [
            Part::Head,
            Part::LeftHand,
            Part::RightHand,
            Part::LeftFoot,
            Part::RightFoot,
        ];
        for (scheme, names, others) in SCHEMES {
            for (name, part) in names.iter().zip(parts) {
                assert_eq!(classify(name), Some(part), "{scheme}: {name}");
            }
            for name in others {
                assert_eq!(classify(name), None, "{scheme}: {name}");
            }
        }
    }

    #[test]
    fn a_name_given_twice_is_one_effector_and_a_missing_one_is_named() {
        let bvh = skeleton(&[("Hips", None), ("Spine", Some(0)), ("Head", Some(1))]);
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let e = from_names(&bvh, &names(&["Head", "Spine", "Head"])).unwrap();
        assert_eq!(e.iter().map(|e| e.joint).collect::<Vec<_>>(), vec![2, 1]);
        let err = from_names(&bvh, &names(&["Head", "Tail"])).unwrap_err();
        assert!(err.contains("'Tail'"), "{err}");
    }

    /// A BVH of the given joints (name, parent index), every joint with 3 rotation channels,
    /// spread out so every bone has a length; one frame.
    fn skeleton(joints: &[(&str, Option<usize>)]) -> Bvh {
        fn write(joints: &[(&str, Option<usize>)], j: usize, depth: usize, out: &mut String) {
            let pad = " ".repeat(depth);
            let (kw, name) = (if j == 0 { "ROOT" } else { "JOINT" }, joints[j].0);
            out.push_str(&format!(
                "{pad}{kw} {name}\n{pad}{{\n{pad} OFFSET {} 1 0\n{pad} CHANNELS 3 Zrotation Xrotation Yrotation\n",
                j % 3
            ));
            let kids: Vec<usize> = (0..joints.len())
                .filter(|&k| joints[k].1 == Some(j))
                .collect();
            if kids.is_empty() {
                out.push_str(&format!(
                    "{pad} End Site\n{pad} {{\n{pad}  OFFSET 0 1 0\n{pad} }}\n"
                ));
            }
            for k in kids {
                write(joints, k, depth + 1, out);
            }
            out.push_str(&format!("{pad}}}\n"));
        }
        let mut t = String::from("HIERARCHY\n");
        write(joints, 0, 0, &mut t);
        t.push_str(&format!(
            "MOTION\nFrames: 1\nFrame Time: 0.1\n{}\n",
            vec!["0"; 3 * joints.len()].join(" ")
        ));
        bvh2gltf_bvh::parse(t.as_bytes(), &Default::default()).unwrap()
    }

    fn found(bvh: &Bvh) -> Vec<(Part, &str)> {
        detect(bvh)
            .iter()
            .map(|e| (e.part, bvh.joints[e.joint].name.as_str()))
            .collect()
    }

    #[test]
    fn unreal_ik_bones_near_the_root_are_not_the_hands() {
        // root > ik_hand_root > ik_hand_l (depth 2), root > pelvis > spine > clavicle_l >
        // upperarm_l > lowerarm_l > hand_l (depth 6): the nearest candidate would be the IK bone.
        let bvh = skeleton(&[
            ("root", None),
            ("ik_hand_root", Some(0)),
            ("ik_hand_l", Some(1)),
            ("ik_foot_l", Some(1)),
            ("pelvis", Some(0)),
            ("spine_01", Some(4)),
            ("head", Some(5)),
            ("clavicle_l", Some(5)),
            ("upperarm_l", Some(7)),
            ("lowerarm_l", Some(8)),
            ("hand_l", Some(9)),
            ("thigh_l", Some(4)),
            ("calf_l", Some(11)),
            ("foot_l", Some(12)),
        ]);
        assert_eq!(
            found(&bvh),
            [
                (Part::Head, "head"),
                (Part::LeftHand, "hand_l"),
                (Part::LeftFoot, "foot_l")
            ]
        );
    }

    #[test]
    fn reallusion_skeletons_with_twist_bones_get_five_effectors() {
        let bvh = skeleton(&[
            ("CC_Base_BoneRoot", None),
            ("CC_Base_Hip", Some(0)),
            ("CC_Base_Spine01", Some(1)),
            ("CC_Base_NeckTwist01", Some(2)),
            ("CC_Base_Head", Some(3)),
            ("CC_Base_L_Upperarm", Some(2)),
            ("CC_Base_L_Forearm", Some(5)),
            ("CC_Base_L_ForearmTwist01", Some(6)),
            ("CC_Base_L_Hand", Some(6)),
            ("CC_Base_R_Upperarm", Some(2)),
            ("CC_Base_R_Forearm", Some(9)),
            ("CC_Base_R_Hand", Some(10)),
            ("CC_Base_L_Thigh", Some(1)),
            ("CC_Base_L_Calf", Some(12)),
            ("CC_Base_L_CalfTwist01", Some(13)),
            ("CC_Base_L_Foot", Some(13)),
            ("CC_Base_L_ToeBase", Some(15)),
            ("CC_Base_R_Thigh", Some(1)),
            ("CC_Base_R_Calf", Some(17)),
            ("CC_Base_R_Foot", Some(18)),
        ]);
        let e = detect(&bvh);
        assert_eq!(
            found(&bvh),
            [
                (Part::Head, "CC_Base_Head"),
                (Part::LeftHand, "CC_Base_L_Hand"),
                (Part::RightHand, "CC_Base_R_Hand"),
                (Part::LeftFoot, "CC_Base_L_Foot"),
                (Part::RightFoot, "CC_Base_R_Foot")
            ]
        );
        // Hands and feet are two-bone chains: upper arm > forearm > hand.
        let names = |c: &[usize]| {
            c.iter()
                .map(|&j| bvh.joints[j].name.clone())
                .collect::<Vec<_>>()
        };
        assert_eq!(
            names(&e[1].chain),
            ["CC_Base_L_Upperarm", "CC_Base_L_Forearm", "CC_Base_L_Hand"]
        );
    }

    #[test]
    fn lower_case_names_are_found_too() {
        let bvh = skeleton(&[
            ("hips", None),
            ("chest", Some(0)),
            ("head", Some(1)),
            ("lshoulder", Some(1)),
            ("lelbow", Some(3)),
            ("lhand", Some(4)),
            ("rshoulder", Some(1)),
            ("relbow", Some(6)),
            ("rhand", Some(7)),
            ("lhip", Some(0)),
            ("lknee", Some(9)),
            ("lfoot", Some(10)),
            ("rhip", Some(0)),
            ("rknee", Some(12)),
            ("rfoot", Some(13)),
        ]);
        assert_eq!(found(&bvh).len(), 5, "{:?}", found(&bvh));
    }

    #[test]
    fn unnamed_skeletons_watch_their_five_longest_limbs() {
        // A human shape with anonymous names: two legs with a toe, two arms with three fingers
        // each, a neck and head. 10 leaves; the fallback keeps the ends of the five limbs.
        let mut j: Vec<(&str, Option<usize>)> = vec![("j0", None), ("j1", Some(0))];
        // legs: j2 j3 j4 (+ toe j5), j6 j7 j8 (+ toe j9)
        j.extend([
            ("j2", Some(0)),
            ("j3", Some(2)),
            ("j4", Some(3)),
            ("j5", Some(4)),
        ]);
        j.extend([
            ("j6", Some(0)),
            ("j7", Some(6)),
            ("j8", Some(7)),
            ("j9", Some(8)),
        ]);
        // neck, head: j10 j11
        j.extend([("j10", Some(1)), ("j11", Some(10))]);
        // arms: j12 j13 j14 and fingers j15 j16 j17; j18 j19 j20 and fingers j21 j22 j23
        j.extend([("j12", Some(1)), ("j13", Some(12)), ("j14", Some(13))]);
        j.extend([("j15", Some(14)), ("j16", Some(14)), ("j17", Some(14))]);
        j.extend([("j18", Some(1)), ("j19", Some(18)), ("j20", Some(19))]);
        j.extend([("j21", Some(20)), ("j22", Some(20)), ("j23", Some(20))]);
        let bvh = skeleton(&j);
        let e = detect(&bvh);
        assert_eq!(e.len(), 5, "{:?}", found(&bvh));
        assert!(e.iter().all(|e| e.part == Part::Custom));
        let ends: Vec<&str> = e
            .iter()
            .map(|e| bvh.joints[e.joint].name.as_str())
            .collect();
        // one end per limb: a toe of each leg, the head, a finger of each hand
        assert!(
            ends.contains(&"j5") && ends.contains(&"j9") && ends.contains(&"j11"),
            "{ends:?}"
        );
        let on_arm = |lo: usize, hi: usize| {
            ends.iter()
                .filter(|n| (lo..=hi).contains(&n[1..].parse::<usize>().unwrap()))
                .count()
        };
        assert_eq!((on_arm(15, 17), on_arm(21, 23)), (1, 1), "{ends:?}");
    }
}

//! Feature-point keys and the IK pass, end to end through the converter and the runtime.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use bvh2gltf_convert::convert::convert_file;
use bvh2gltf_convert::features::Detector;
use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::Settings;
use bvh2gltf_core::Transform;
use bvh2gltf_runtime::ik::{self, IkSolution};
use bvh2gltf_runtime::{IkChain, Rig, Solver, Target};

use crate::util::rng::Rng;

/// A minimal humanoid (cm): Hips > Spine > Head, two arms and two legs, named so that the
/// effector detector finds head, hands and feet. Only the root moves: `root(i)` gives its position.
fn humanoid(frames: usize, root: impl Fn(usize) -> [f64; 3]) -> String {
    let mut s = String::from("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    s.push_str(" JOINT Spine\n {\n  OFFSET 0 20 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  JOINT Head\n  {\n   OFFSET 0 40 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n   End Site\n   {\n    OFFSET 0 20 0\n   }\n  }\n");
    for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
        let _ = write!(s, "  JOINT {side}Arm\n  {{\n   OFFSET {} 30 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n   JOINT {side}ForeArm\n   {{\n    OFFSET {} 0 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    JOINT {side}Hand\n    {{\n     OFFSET {} 0 0\n     CHANNELS 3 Zrotation Xrotation Yrotation\n     End Site\n     {{\n      OFFSET {} 0 0\n     }}\n    }}\n   }}\n  }}\n", 15.0 * x, 28.0 * x, 25.0 * x, 8.0 * x);
    }
    s.push_str(" }\n");
    for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
        let _ = write!(s, " JOINT {side}UpLeg\n {{\n  OFFSET {} -5 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  JOINT {side}Leg\n  {{\n   OFFSET 0 -42 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n   JOINT {side}Foot\n   {{\n    OFFSET 0 -42 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {{\n     OFFSET 0 -5 12\n    }}\n   }}\n  }}\n }}\n", 9.0 * x);
    }
    s.push_str("}\nMOTION\n");
    let _ = write!(s, "Frames: {frames}\nFrame Time: 0.0333333\n");
    let joints = 1 + 2 + 2 * 3 + 2 * 3;
    for i in 0..frames {
        let p = root(i);
        let _ = write!(s, "{:.6} {:.6} {:.6} 0 0 0", p[0], p[1], p[2]);
        for _ in 1..joints {
            s.push_str(" 0 0 0");
        }
        s.push('\n');
    }
    s
}

fn features(detector: Detector) -> Settings {
    let mut s = Settings::default().with_keys(KeyMode::Features);
    s.detection.detector = detector;
    s
}

/// Converts BVH text and returns the kept key times of the written file (in frames).
fn kept_frames(
    dir: &Path,
    name: &str,
    bvh: &str,
    settings: &Settings,
) -> (Vec<usize>, bvh2gltf_convert::convert::Report) {
    let input = dir.join(format!("{name}.bvh"));
    std::fs::write(&input, bvh).unwrap();
    let out = dir.join(format!("{name}.glb"));
    let report = convert_file(&input, &out, settings).unwrap();
    let rig = Rig::load(&out).unwrap();
    let times = &rig.channels[0].times;
    for c in &rig.channels {
        assert_eq!(&c.times, times, "all tracks share the kept times");
    }
    let frames = times
        .iter()
        .map(|&t| (t as f64 / 0.0333333).round() as usize)
        .collect();
    (frames, report)
}

#[test]
fn straight_line_motion_keeps_only_the_ends_and_restores_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let bvh = humanoid(60, |i| [0.0, 95.0, 2.0 * i as f64]);
    for d in [Detector::Paper, Detector::Angle, Detector::AngleSinceKey] {
        let (kept, report) = kept_frames(dir.path(), "line", &bvh, &features(d));
        assert_eq!(kept, vec![0, 59], "{d}");
        assert_eq!(report.kept_frames, 2);
        assert!((report.removed_pct - 100.0 * 58.0 / 60.0).abs() < 1e-9);
        // a straight constant-speed path is what LINEAR restores exactly
        assert!(
            report.error.sampler.max_pct < 1e-4,
            "{d}: {}",
            report.error.sampler.max_pct
        );
    }
}

#[test]
fn a_sharp_turn_is_a_key() {
    let dir = tempfile::tempdir().unwrap();
    let bvh = humanoid(40, |i| {
        if i <= 20 {
            [0.0, 95.0, 2.0 * i as f64]
        } else {
            [2.0 * (i - 20) as f64, 95.0, 40.0]
        }
    });
    for d in [Detector::Paper, Detector::Angle, Detector::AngleSinceKey] {
        let (kept, report) = kept_frames(dir.path(), "turn", &bvh, &features(d));
        assert_eq!(kept, vec![0, 20, 39], "{d}");
        assert!(
            report.error.sampler.max_pct < 1e-4,
            "{d}: {}",
            report.error.sampler.max_pct
        );
    }
}

#[test]
fn resting_noise_marks_no_feature_with_the_angle_detectors() {
    // +-0.1 mm of jitter on a standing body (cm units): 0.01 cm, from the fixed-seed generator
    let mut rng = Rng::new(0x2545_f491_4f6c_dd1d);
    let mut noise = move || rng.signed_unit() * 0.01;
    let pts: Vec<[f64; 3]> = (0..90)
        .map(|_| [noise(), 95.0 + noise(), noise()])
        .collect();
    let bvh = humanoid(90, |i| pts[i]);
    let dir = tempfile::tempdir().unwrap();
    for d in [Detector::Angle, Detector::AngleSinceKey] {
        let (kept, _) = kept_frames(dir.path(), "rest", &bvh, &features(d));
        assert_eq!(kept, vec![0, 89], "{d}");
    }
    // the paper's detector has no speed floor: noise directions mark features
    let (kept, _) = kept_frames(dir.path(), "rest", &bvh, &features(Detector::Paper));
    assert!(
        kept.len() > 20,
        "paper detector on noise kept {}",
        kept.len()
    );
}

fn sample_walk() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/walk.bvh")
}

/// A pose as the runtime samples it: local transform and scale per node.
type Pose = Vec<bvh2gltf_runtime::NodePose>;

/// CCD sweeps per chain, as in the runtime's IK pass.
const CCD_ITERATIONS: usize = 16;

/// The target of chain `c` in world space, on `pose` (with its world transforms `world`).
fn target_world(rig: &Rig, c: &IkChain, pose: &Pose, world: &[Transform]) -> Transform {
    match rig.nodes[c.target].parent {
        Some(p) => world[p].compose(&pose[c.target].transform),
        None => pose[c.target].transform,
    }
}

/// The solver the IK pass uses for chain `c`, called directly on `pose`: two-bone IK for a
/// three-joint two-bone chain, CCD otherwise, with the pass's tolerance and sweeps.
fn solve(rig: &Rig, c: &IkChain, pose: &Pose, world: &[Transform]) -> IkSolution {
    let parent = rig.nodes[c.chain[0]]
        .parent
        .map_or(Transform::IDENTITY, |p| world[p]);
    let target = target_world(rig, c, pose, world);
    let locals: Vec<Transform> = c.chain.iter().map(|&j| pose[j].transform).collect();
    match (c.solver, <&[Transform; 3]>::try_from(locals.as_slice())) {
        (Solver::TwoBone, Ok(three)) => {
            ik::two_bone(parent, three, target.translation, Some(target.rotation))
        }
        _ => {
            let length: f64 = locals.iter().skip(1).map(|l| l.translation.length()).sum();
            ik::ccd(
                parent,
                &locals,
                target.translation,
                Some(target.rotation),
                1e-6 * length.max(f64::MIN_POSITIVE),
                CCD_ITERATIONS,
            )
        }
    }
}

/// Distance from chain `c`'s effector to its target on `pose`.
fn effector_off(rig: &Rig, c: &IkChain, pose: &Pose, world: &[Transform]) -> f64 {
    let effector = world[*c.chain.last().unwrap()].translation;
    (effector - target_world(rig, c, pose, world).translation).length()
}

#[test]
fn ik_pass_changes_nothing_at_key_times_and_reaches_targets_between() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.glb");
    let mut s = features(Detector::AngleSinceKey);
    s.ik_targets = true;
    let report = convert_file(&sample_walk(), &out, &s).unwrap();
    assert!(report.kept_frames < report.frames && report.error.ik.is_some());
    let rig = Rig::load(&out).unwrap();
    assert_eq!(rig.ik.len(), 5, "head, two hands, two feet");
    let times = rig
        .channels
        .iter()
        .find(|c| c.node == rig.ik[0].target && c.target == Target::Translation)
        .unwrap()
        .times
        .clone();
    let (mut plain, mut with_ik) = (Vec::new(), Vec::new());
    let (mut world, mut world_ik) = (Vec::new(), Vec::new());
    // At key times there is nothing to correct: the targets sit on their effectors (to float32
    // precision) and every chain's solver, run on the sampled pose, turns no joint (so the pass,
    // which runs at every time, changes the pose there only by rounding).
    for &t in times.iter() {
        rig.local_pose(t as f64, &mut plain);
        rig.world_transforms(&plain, &mut world);
        for c in &rig.ik {
            let effector = world[*c.chain.last().unwrap()];
            let target = target_world(&rig, c, &plain, &world);
            let off = (effector.translation - target.translation).length();
            assert!(
                off < 1e-5,
                "target {} is {off} m off its effector at key {t}",
                c.target
            );
            assert!(effector.rotation.dot(target.rotation).abs() > 1.0 - 1e-9);
            let sol = solve(&rig, c, &plain, &world);
            for (&j, q) in c.chain.iter().zip(&sol.rotations) {
                let turn = plain[j].transform.rotation.angle_between(*q);
                assert!(
                    turn < 1e-4,
                    "{:?} solver would turn node {j} by {turn} rad at key {t}",
                    c.solver
                );
            }
        }
    }
    // Between keys the pass does work: LINEAR sampling leaves effectors off their interpolated
    // targets, the pass turns the chains, and no effector ends up further from its target.
    let (mut moved, mut closer) = (0, 0);
    for w in times.windows(2) {
        let t = (w[0] as f64 + w[1] as f64) / 2.0;
        rig.local_pose(t, &mut plain);
        rig.world_transforms(&plain, &mut world);
        rig.local_pose_ik(t, &mut with_ik);
        rig.world_transforms(&with_ik, &mut world_ik);
        for c in &rig.ik {
            let reach: f64 = c.chain[1..]
                .iter()
                .map(|&j| plain[j].transform.translation.length())
                .sum();
            let before = effector_off(&rig, c, &plain, &world);
            let after = effector_off(&rig, c, &with_ik, &world_ik);
            assert!(
                after <= before + 1e-9 * reach,
                "chain {:?} at t={t}: IK moved the effector away, {before} -> {after}",
                c.chain
            );
            let turned = c.chain.iter().any(|&j| {
                plain[j]
                    .transform
                    .rotation
                    .angle_between(with_ik[j].transform.rotation)
                    > 1e-9
            });
            if before > 1e-4 * reach {
                assert!(
                    turned,
                    "chain {:?} at t={t}: off by {before}, not turned",
                    c.chain
                );
                moved += 1;
                if after < 0.5 * before {
                    closer += 1;
                }
            }
        }
    }
    eprintln!(
        "{} key intervals x {} chains: {moved} off their targets and turned, {closer} brought to \
         under half the distance",
        times.len() - 1,
        rig.ik.len()
    );
    assert!(
        moved >= rig.ik.len() * (times.len() - 1) / 2 && closer >= moved * 3 / 4,
        "{moved} chains off their targets between keys, {closer} brought closer"
    );
    // The two-bone chains put the effector on its interpolated target where it is in reach.
    let mut checked = 0;
    for w in times.windows(2) {
        let t = (w[0] as f64 + w[1] as f64) / 2.0;
        rig.local_pose_ik(t, &mut with_ik);
        rig.world_transforms(&with_ik, &mut world);
        for c in rig.ik.iter().filter(|c| c.solver == Solver::TwoBone) {
            let effector = world[*c.chain.last().unwrap()].translation;
            let parent = rig.nodes[c.target].parent.unwrap();
            let target = world[parent]
                .compose(&with_ik[c.target].transform)
                .translation;
            let reach: f64 = c.chain[1..]
                .iter()
                .map(|&j| with_ik[j].transform.translation.length())
                .sum();
            let upper = world[c.chain[0]].translation;
            if (target - upper).length() < 0.999 * reach {
                checked += 1;
                assert!(
                    (effector - target).length() < 1e-4 * reach,
                    "chain {:?} at t={t}: off by {}",
                    c.chain,
                    (effector - target).length()
                );
            }
        }
    }
    assert!(
        checked >= 4 * (times.len() - 1) / 2,
        "only {checked} reachable checks ran"
    );
    // The head's CCD chain, end to end on the rig: after the pass the head sits on its
    // interpolated target (CCD stops within 1e-6 of the chain's length, or after 16 sweeps) and
    // its world orientation is the target's.
    let head = rig
        .ik
        .iter()
        .find(|c| c.solver == Solver::Ccd)
        .expect("the head chain is solved by CCD");
    assert!(head.chain.len() >= 3, "{:?}", head.chain);
    let mut reached = 0;
    for w in times.windows(2) {
        let t = (w[0] as f64 + w[1] as f64) / 2.0;
        rig.local_pose(t, &mut plain);
        rig.world_transforms(&plain, &mut world);
        let before = effector_off(&rig, head, &plain, &world);
        rig.local_pose_ik(t, &mut with_ik);
        rig.world_transforms(&with_ik, &mut world_ik);
        let reach: f64 = head.chain[1..]
            .iter()
            .map(|&j| with_ik[j].transform.translation.length())
            .sum();
        let after = effector_off(&rig, head, &with_ik, &world_ik);
        let turned = head.chain[..head.chain.len() - 1].iter().any(|&j| {
            plain[j]
                .transform
                .rotation
                .angle_between(with_ik[j].transform.rotation)
                > 1e-9
        });
        if before > 1e-4 * reach {
            assert!(turned, "head chain at t={t}: off by {before}, not turned");
            assert!(
                after < 1e-3 * reach,
                "head chain at t={t}: {before} -> {after} off its target (reach {reach})"
            );
            reached += 1;
        }
        let target = target_world(&rig, head, &with_ik, &world_ik);
        let effector = world_ik[*head.chain.last().unwrap()];
        assert!(
            effector.rotation.angle_between(target.rotation) < 1e-6,
            "head at t={t} not oriented as its target"
        );
    }
    eprintln!(
        "head chain: off its target (and put on it) between {reached} of {} key pairs",
        times.len() - 1
    );
    assert!(reached >= 5, "the head check ran only {reached} times");
}

#[test]
fn features_output_keys_a_subset_of_frames_in_one_shared_accessor() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("walk.gltf");
    let report = convert_file(&sample_walk(), &out, &features(Detector::AngleSinceKey)).unwrap();
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let samplers = json["animations"][0]["samplers"].as_array().unwrap();
    let input = &samplers[0]["input"];
    assert!(
        samplers.iter().all(|s| &s["input"] == input),
        "one shared time accessor"
    );
    let acc = &json["accessors"][input.as_u64().unwrap() as usize];
    assert_eq!(acc["count"].as_u64().unwrap() as usize, report.kept_frames);
    assert_eq!(acc["min"][0].as_f64().unwrap(), 0.0);
    let last = (report.frames - 1) as f64 * 0.0333333;
    assert!(
        (acc["max"][0].as_f64().unwrap() - last).abs() < 1e-5,
        "last frame is always kept"
    );
    assert!(report.removed_pct > 0.0 && report.error.sampler.max_pct > 0.0);
    assert!(report.error.ik.is_none(), "no IK targets asked for");
}

/// The model's tracks are the same whether its local rotations come from the forward-kinematics
/// pass that gives the world positions (`LocalRotations`) or are computed again.
fn models_from_held_rotations_equal_those_computed_again(files: &[PathBuf]) {
    use bvh2gltf_bvh::fk::Poses;
    use bvh2gltf_convert::animation::{build, build_with, LocalRotations};
    use bvh2gltf_convert::units::{Conversion, UpAxis};
    assert!(!files.is_empty());
    for f in files {
        let text = std::fs::read(f).unwrap();
        let bvh = bvh2gltf_bvh::parse(&text, &Default::default()).unwrap();
        let (_, rows) = Poses::with_locals(&bvh, LocalRotations::keep(&bvh));
        let held = LocalRotations::new(&bvh, rows);
        let conv = Conversion::new(0.01, UpAxis::Y);
        // every frame, and every third
        for kept in [
            (0..bvh.frames).collect::<Vec<_>>(),
            (0..bvh.frames).step_by(3).collect(),
        ] {
            let want = build(&bvh, &conv, &kept, "x", &[]);
            let got = build_with(&bvh, &conv, &kept, "x", &[], Some(&held));
            assert!(got == want, "{}: the models differ", f.display());
        }
    }
}

#[test]
fn the_models_rotations_from_the_shared_pass_are_those_computed_again() {
    models_from_held_rotations_equal_those_computed_again(&crate::util::samples());
}

#[test]
#[ignore = "needs ../shared"]
fn the_models_rotations_from_the_shared_pass_are_those_computed_again_on_the_corpus() {
    models_from_held_rotations_equal_those_computed_again(&crate::util::corpus());
}

/// A long clip's stages read its world positions computed again block by block
/// (`Reference::Computed`) and its motion held as decimal mantissas (`Motion::compact`): both
/// must give exactly what the held positions and the plain doubles give — the same key frames
/// (world and root space), the same file bytes and the same error figures.
fn long_clip_readings_equal_the_held_ones(files: &[PathBuf]) {
    use bvh2gltf_bvh::fk::{self, Reference};
    use bvh2gltf_convert::convert::convert_bvh;
    use bvh2gltf_convert::keys::{self, Space};
    use bvh2gltf_convert::measure::measure_glb_against;
    use bvh2gltf_convert::units::{Conversion, UpAxis};
    use bvh2gltf_convert::{effectors, write};
    assert!(!files.is_empty());
    let mut compacted = 0;
    for f in files {
        let text = std::fs::read(f).unwrap();
        let plain = bvh2gltf_bvh::parse(&text, &Default::default()).unwrap();
        let mut compact = plain.clone();
        compact.motion = compact.motion.compact();
        compacted += usize::from(compact.motion.is_compact());
        let held = fk::world_positions(&plain);
        let found = effectors::detect(&plain);
        let height = fk::height(&plain);
        let settings = Settings::default();
        for space in [Space::World, Space::Root] {
            let select = |bvh, reference| {
                keys::select(
                    bvh,
                    reference,
                    KeyMode::Features,
                    &found,
                    space,
                    &settings.detection,
                    height,
                )
            };
            let want = select(&plain, Reference::from(&held));
            for bvh in [&plain, &compact] {
                let got = select(bvh, Reference::Computed(bvh));
                assert_eq!(got, want, "{}", f.display());
            }
        }
        let glb = |bvh| {
            let c = convert_bvh(bvh, "x", &settings).unwrap();
            let enc = write::encode(&c.model, None).unwrap();
            let copied = write::glb_bytes(&enc).unwrap();
            // the GLB made in the buffer's own allocation is the same file
            assert!(write::into_glb(enc).unwrap() == copied, "{}", f.display());
            copied
        };
        let bytes = glb(&plain);
        assert!(glb(&compact) == bytes, "{}: the files differ", f.display());
        let conv = Conversion::new(0.01, UpAxis::Y);
        let limbs = effectors::limbs(&found);
        let measure = |bvh, reference| {
            let path = Path::new("x.glb");
            measure_glb_against(bvh, reference, &bytes, 0, &conv, height, path, &limbs).unwrap()
        };
        let want = measure(&plain, Reference::from(&held));
        for bvh in [&plain, &compact] {
            let got = measure(bvh, Reference::Computed(bvh));
            assert_eq!(got, want, "{}", f.display());
        }
    }
    // the decimal codes were in play: nearly every file is short decimals throughout (44 of
    // the 47 corpus files; the others hold numerical zeros such as 6.6e-19)
    assert!(
        compacted * 10 >= files.len() * 9,
        "{compacted} of {} compacted",
        files.len()
    );
}

#[test]
fn long_clip_readings_give_the_held_keys_bytes_and_figures() {
    long_clip_readings_equal_the_held_ones(&crate::util::samples());
}

#[test]
#[ignore = "needs ../shared"]
fn long_clip_readings_give_the_held_keys_bytes_and_figures_on_the_corpus() {
    long_clip_readings_equal_the_held_ones(&crate::util::corpus());
}

//! `--keys bounded`: the bound holds on the written bytes, measured independently of the fit
//! (the file read back by the runtime, sampled at every BVH frame, against the BVH forward
//! kinematics), for every corpus file and the samples, at several tolerances and settings.

use std::path::Path;

use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_convert::bounded::Tolerance;
use bvh2gltf_convert::convert::{convert_file, read_bvh};
use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::measure;
use bvh2gltf_convert::settings::{Compress, Effort};
use bvh2gltf_convert::units::{Conversion, ScaleSetting, UpAxis};
use bvh2gltf_convert::Settings;
use bvh2gltf_runtime::Rig;

use crate::util;

fn bounded(tolerance: &str) -> Settings {
    Settings::default()
        .with_keys(KeyMode::Bounded)
        .with_tolerance(tolerance.parse().unwrap())
}

/// Converts and re-measures the written file; returns (bytes, max error in % of height).
fn check_bound(input: &Path, output: &Path, settings: &Settings) -> (u64, f64) {
    let report = convert_file(input, output, settings)
        .unwrap_or_else(|e| panic!("{}: conversion failed: {e}", input.display()));
    let bvh = read_bvh(input, false).unwrap();
    let rig =
        Rig::load(output).unwrap_or_else(|e| panic!("{}: cannot read back: {e}", output.display()));
    let reference = skeleton::world_positions(&bvh);
    let height = skeleton::height(&bvh);
    let conv = Conversion::new(report.scale, settings.up);
    let stats = measure::compare(&bvh, &reference, &rig, &conv, height).unwrap();
    let bound_pct = match settings.tolerance {
        Tolerance::HeightShare(f) => f * 100.0,
        Tolerance::Length(l) => l / (height * report.scale) * 100.0,
    };
    assert!(
        stats.max_pct <= bound_pct,
        "{}: max error {}% of height at frame {} joint {} > tolerance {bound_pct}%",
        input.display(),
        stats.max_pct,
        stats.max_frame,
        stats.max_joint
    );
    // Rotations are stored as normalized int16 (the core-glTF compact form); a compressed file
    // decodes to the same form.
    let bytes = std::fs::read(output).unwrap();
    let plain = bvh2gltf_runtime::decompressed(&bytes, output).unwrap();
    let doc = gltf::Gltf::from_slice(&plain).unwrap();
    for a in doc.animations() {
        for ch in a.channels() {
            if ch.target().property() == gltf::animation::Property::Rotation {
                let acc = ch.sampler().output();
                assert_eq!(acc.data_type(), gltf::accessor::DataType::I16);
                assert!(acc.normalized());
            }
        }
    }
    assert!((report.error.sampler.max_pct - stats.max_pct).abs() <= 1e-9);
    (report.bytes, stats.max_pct)
}

#[test]
fn samples_stay_within_the_bound_and_are_smaller_than_all_keys() {
    let dir = tempfile::tempdir().unwrap();
    let mut smaller_than_fast = 0;
    for f in util::samples() {
        let out = dir.path().join("b.glb");
        let (bytes, _) = check_bound(&f, &out, &bounded("0.1%"));
        // the default effort searches over frames; a small clip also tries the fast effort's
        // fits and keeps the smallest (as it is before the GLB pads its chunks), so its file is
        // not larger
        let (fast, _) = check_bound(&f, &out, &bounded("0.1%").with_effort(Effort::Fast));
        assert!(bytes <= fast, "{}: best {bytes} > fast {fast}", f.display());
        // (a small clip's balanced fits include the fast ones too)
        let balanced = bounded("0.1%").with_effort(Effort::Balanced);
        let (narrow, _) = check_bound(&f, &out, &balanced);
        assert!(
            narrow <= fast,
            "{}: balanced {narrow} > fast {fast}",
            f.display()
        );
        smaller_than_fast += usize::from(bytes < fast);
        let all = convert_file(
            &f,
            &dir.path().join("a.glb"),
            &Settings::default().with_keys(KeyMode::All),
        )
        .unwrap();
        assert!(
            bytes < all.bytes,
            "{}: {bytes} >= {}",
            f.display(),
            all.bytes
        );
        let packed = dir.path().join("m.glb");
        let (meshopt_bytes, _) = check_bound(
            &f,
            &packed,
            &bounded("0.1%").with_compress(Compress::Meshopt),
        );
        assert!(
            meshopt_bytes < bytes,
            "{}: meshopt {meshopt_bytes} >= core {bytes}",
            f.display()
        );
        let text = String::from_utf8_lossy(&std::fs::read(&packed).unwrap()).into_owned();
        assert!(text.contains("\"extensionsRequired\":[\"EXT_meshopt_compression\"]"));
    }
    assert!(
        smaller_than_fast > 0,
        "searching over frames made no sample smaller"
    );
}

#[test]
#[ignore = "needs ../shared"]
fn every_corpus_file_stays_within_0_1_and_0_03_percent() {
    every_corpus_file_within(Compress::None, Effort::Best, &["0.1%", "0.03%"]);
}

/// The other efforts' fits hold the bound too (their keys are picked otherwise).
#[test]
#[ignore = "needs ../shared"]
fn every_corpus_file_stays_within_0_1_percent_at_the_other_efforts() {
    for effort in [Effort::Balanced, Effort::Fast] {
        every_corpus_file_within(Compress::None, effort, &["0.1%"]);
    }
}

/// The same with `--compress meshopt`, measured on what the written file decodes to (slow in a
/// debug build: .ci/run runs it in the release step).
#[test]
#[ignore = "needs ../shared"]
fn meshopt_every_corpus_file_stays_within_0_1_and_0_03_percent() {
    every_corpus_file_within(Compress::Meshopt, Effort::Best, &["0.1%", "0.03%"]);
}

fn every_corpus_file_within(compress: Compress, effort: Effort, tolerances: &[&str]) {
    let files = util::corpus();
    assert_eq!(files.len(), 47, "the corpus README lists 47 files");
    let dir = tempfile::tempdir().unwrap();
    for &tol in tolerances {
        let (mut total, mut worst) = (0u64, (0.0f64, String::new()));
        for f in &files {
            let out = dir
                .path()
                .join(format!("{}.glb", util::short(f).replace('/', "__")));
            let settings = bounded(tol).with_compress(compress).with_effort(effort);
            let (bytes, e) = check_bound(f, &out, &settings);
            total += bytes;
            if e > worst.0 {
                worst = (e, util::short(f));
            }
        }
        eprintln!(
            "bounded {tol}, compress {}, effort {}: {} files, {total} bytes, worst max error {:.4}% ({})",
            compress.name(),
            effort.name(),
            files.len(),
            worst.0,
            worst.1
        );
    }
}

#[test]
#[ignore = "needs ../shared"]
fn lengths_scale_and_z_up_keep_the_bound() {
    let dir = tempfile::tempdir().unwrap();
    let files = util::corpus();
    for name in [
        "01_01.bvh",
        "milad.bvh",
        "walk_normal_001.bvh",
        "bvh_example.bvh",
    ] {
        let f = files
            .iter()
            .find(|p| p.to_string_lossy().ends_with(name))
            .unwrap();
        let out = dir.path().join("o.glb");
        check_bound(
            f,
            &out,
            &bounded("0.1%")
                .with_scale(ScaleSetting::Factor(0.0254))
                .with_up(UpAxis::Z),
        );
        check_bound(f, &out, &bounded("2mm"));
        check_bound(f, &out, &bounded("0.5%"));
    }
}

/// Walking and running clips of the corpus, where feet plant (issue 12's sliding figures).
const GAIT: [&str; 7] = [
    "pybvh/cmu_12_01_walk.bvh",
    "bvh-matlab/walk.bvh",
    "bandai-namco-motiondataset-1/dataset-1_walk_normal_001.bvh",
    "bandai-namco-motiondataset-1/dataset-1_walk-back_tired_001.bvh",
    "bandai-namco-motiondataset-1/dataset-1_run_happy_001.bvh",
    "pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh",
    "bvh-toolbox/walk01.bvh",
];

#[test]
#[ignore = "needs ../shared"]
fn ik_targets_keep_the_sampler_bound_and_planted_feet_do_not_slide() {
    let dir = tempfile::tempdir().unwrap();
    for name in GAIT {
        let input = util::shared("corpus").join(name);
        for targets in [false, true] {
            let out = dir.path().join("g.glb");
            let settings = bounded("0.1%").with_ik_targets(targets);
            // the bound holds under the LINEAR sampler alone, measured from the bytes
            check_bound(&input, &out, &settings);
            let report = convert_file(&input, &out, &settings).unwrap();
            let s = report.error.sliding.as_ref().expect("sliding figures");
            assert!(
                s.contacts > 0,
                "{name}: no foot contact found in a gait clip"
            );
            eprintln!(
                "{name} targets={targets}: {} contacts, sliding source {:.2} cm, sampler {:.2} cm, \
                 IK {:?} cm; error after IK {:?}",
                s.contacts,
                s.source_cm,
                s.sampler_cm,
                s.ik_cm,
                report.error.ik.as_ref().map(|e| (e.max_pct, e.mean_pct))
            );
            assert!(s.sampler_cm <= s.source_cm + 0.5, "{name}: {s:?}");
            if targets {
                let ik = s.ik_cm.expect("IK sliding with targets");
                assert!(ik <= s.source_cm + 0.5, "{name}: {s:?}");
                // targets are held still through contacts: the IK pass slides less than the source
                assert!(ik < s.source_cm, "{name}: {s:?}");
                let b = report.bounded.as_ref().unwrap();
                assert!(b.ik_target_keys > 0);
                let rig = Rig::load(&out).unwrap();
                assert_eq!(rig.ik.len(), report.effectors.len(), "{name}");
            } else {
                assert!(s.ik_cm.is_none() && report.error.ik.is_none());
            }
        }
    }
}

/// The runtime's [`Playhead`] (keys looked for from the last sample's, slerps set up once per
/// key pair) gives the poses of `Rig::local_pose` bit for bit, with and without the IK pass, on
/// files with per-track keys: every frame forward, then backward, then in a seeded random order,
/// at the keys, between them and outside the clip.
#[test]
fn a_playhead_gives_the_poses_of_local_pose_bit_for_bit() {
    use bvh2gltf_runtime::{NodePose, Playhead, Pose};
    let bits = |pose: &Pose| -> Vec<[u64; 10]> {
        pose.iter()
            .map(|p: &NodePose| {
                let (r, t, s) = (p.transform.rotation, p.transform.translation, p.scale);
                [r.x, r.y, r.z, r.w, t.x, t.y, t.z, s.x, s.y, s.z].map(f64::to_bits)
            })
            .collect()
    };
    let dir = tempfile::tempdir().unwrap();
    let mut files = 0;
    for input in util::samples() {
        let out = dir.path().join("p.glb");
        let settings = bounded("0.1%").with_ik_targets(true);
        let report = convert_file(&input, &out, &settings).unwrap();
        let rig = Rig::load(&out).unwrap();
        let dt = 1.0 / report.fps;
        let frames = report.frames;
        let at = |i: f64| i * dt;
        // every frame time (as stored: float32), then halfway between frames, backward, and
        // a seeded random walk with jumps; outside the clip on both sides
        let mut times: Vec<f64> = (0..frames)
            .map(|i| bvh2gltf_convert::animation::key_time(i, dt) as f64)
            .collect();
        times.extend((0..frames).rev().map(|i| at(i as f64 + 0.5)));
        let mut rng = bvh2gltf_core::rng::Rng::new(7);
        times.extend((0..4 * frames).map(|_| at(rng.range(-2.0, frames as f64 + 2.0))));
        times.extend([-1.0, 0.0, at(frames as f64 + 10.0)]);
        let (mut plain, mut ik) = (Playhead::new(&rig), Playhead::new(&rig));
        let (mut a, mut b) = (Pose::new(), Pose::new());
        let mut tracks_with_few_keys = 0;
        for c in &rig.channels {
            tracks_with_few_keys += usize::from(c.times.len() < frames);
        }
        assert!(
            tracks_with_few_keys > 0,
            "{}: no track with fewer keys than frames",
            input.display()
        );
        for &t in &times {
            rig.local_pose(t, &mut a);
            plain.local_pose(t, &mut b);
            assert_eq!(bits(&a), bits(&b), "{} at t = {t}", input.display());
            rig.local_pose_ik(t, &mut a);
            ik.local_pose_ik(t, &mut b);
            assert_eq!(bits(&a), bits(&b), "{} with IK at t = {t}", input.display());
        }
        files += 1;
    }
    assert!(files >= 4, "samples/ holds the project's clips");
}

/// The meshopt search's early answer: the same largest error as the full measurement when no
/// point is over `stop`, and `None` when one is (so a candidate over the bound can stop early
/// without a candidate within it ever being turned away).
#[test]
fn the_early_stopping_maximum_is_the_measurements_maximum_or_none() {
    let dir = tempfile::tempdir().unwrap();
    let mut files = 0;
    for input in util::samples() {
        let out = dir.path().join("e.glb");
        // the paper's feature keys: a clear error to find
        let report = convert_file(&input, &out, &Settings::default()).unwrap();
        let bvh = read_bvh(&input, false).unwrap();
        let rig = Rig::load(&out).unwrap();
        let reference = skeleton::world_positions(&bvh);
        let height = skeleton::height(&bvh);
        let conv = Conversion::new(report.scale, UpAxis::Y);
        let stats = measure::compare(&bvh, &reference, &rig, &conv, height).unwrap();
        let early = |stop| measure::max_error_unless_over(&bvh, &reference, &rig, &conv, stop);
        let max = early(f64::INFINITY).unwrap().unwrap();
        assert!(max > 0.0, "{}: nothing to find", input.display());
        assert_eq!(100.0 * max / height, stats.max_pct, "{}", input.display());
        assert_eq!(early(max).unwrap(), Some(max), "{}", input.display());
        assert_eq!(early(max * 0.999).unwrap(), None, "{}", input.display());
        files += 1;
    }
    assert!(files >= 4, "samples/ holds the project's clips");
}

//! Every corpus file converts, and `--keys all` output is exact: sampled back from the written
//! file (read with the `gltf` crate, sampled by the crate's LINEAR sampler), every joint and End
//! Site is within 1e-4 % of the skeleton height of the BVH forward kinematics at every frame.

use std::path::Path;

use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_convert::convert::{convert_file, read_bvh};
use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::measure;
use bvh2gltf_convert::units::{Conversion, ScaleSetting, UpAxis};
use bvh2gltf_convert::Settings;
use bvh2gltf_runtime::Rig;

use crate::util;

/// Settings for `--keys all`.
fn exact() -> Settings {
    Settings::default().with_keys(KeyMode::All)
}

/// The bound the issue sets for float32 storage: 1e-4 % of the skeleton height.
const EXACT_PCT: f64 = 1e-4;

fn check_exact(input: &Path, output: &Path, settings: &Settings) -> f64 {
    let report = convert_file(input, output, settings)
        .unwrap_or_else(|e| panic!("{}: conversion failed: {e}", input.display()));
    let bvh = read_bvh(input, false).unwrap();
    let rig =
        Rig::load(output).unwrap_or_else(|e| panic!("{}: cannot read back: {e}", output.display()));
    // Structure: one node per joint and End Site, named as in the BVH, in the same order.
    assert_eq!(rig.nodes.len(), bvh.joints.len(), "{}", input.display());
    for (n, j) in rig.nodes.iter().zip(&bvh.joints) {
        assert_eq!(n.name, j.name);
    }
    assert_eq!(
        rig.animation.as_deref(),
        input.file_stem().and_then(|s| s.to_str())
    );
    // Every channel keys every frame in --keys all.
    for c in &rig.channels {
        assert_eq!(c.times.len(), bvh.frames, "{}", input.display());
    }
    let reference = skeleton::world_positions(&bvh);
    let height = skeleton::height(&bvh);
    let conv = Conversion::new(report.scale, settings.up);
    let stats = measure::compare(&bvh, &reference, &rig, &conv, height).unwrap();
    assert!(
        stats.max_pct <= EXACT_PCT,
        "{}: max error {}% of height at frame {} joint {} (bound {EXACT_PCT}%)",
        input.display(),
        stats.max_pct,
        stats.max_frame,
        stats.max_joint
    );
    // The report's own figure is the same measurement of the same bytes.
    assert!((report.error.sampler.max_pct - stats.max_pct).abs() <= 1e-9);
    assert_eq!(report.kept_frames, bvh.frames);
    assert_eq!(report.frames, bvh.frames);
    assert_eq!(
        report.bytes,
        std::fs::metadata(output).unwrap().len() + {
            if output.extension().is_some_and(|e| e == "gltf") {
                let bin = bvh2gltf_convert::write::bin_of_gltf(output).expect("a .bin");
                std::fs::metadata(bin).unwrap().len()
            } else {
                0
            }
        }
    );
    stats.max_pct
}

#[test]
#[ignore = "needs ../shared"]
fn every_corpus_file_converts_exactly() {
    let files = util::corpus();
    assert_eq!(files.len(), 47, "the corpus README lists 47 files");
    let dir = tempfile::tempdir().unwrap();
    let mut worst = (0.0, String::new());
    for f in &files {
        let out = dir
            .path()
            .join(format!("{}.glb", util::short(f).replace('/', "__")));
        let e = check_exact(f, &out, &exact());
        if e > worst.0 {
            worst = (e, util::short(f));
        }
    }
    eprintln!(
        "{} files exact; worst max error {:.3e}% of height ({})",
        files.len(),
        worst.0,
        worst.1
    );
}

#[test]
#[ignore = "needs ../shared"]
fn gltf_with_bin_is_exact_too() {
    let files = util::corpus();
    let dir = tempfile::tempdir().unwrap();
    for f in files.iter().filter(|f| {
        let s = util::short(f);
        s.contains("01_01") || s.contains("walk_normal") || s.contains("milad")
    }) {
        let out = dir.path().join(format!(
            "{} x.gltf",
            f.file_stem().unwrap().to_string_lossy()
        ));
        check_exact(f, &out, &exact());
        assert!(bvh2gltf_convert::write::bin_of_gltf(&out).is_some_and(|b| b.is_file()));
    }
}

#[test]
#[ignore = "needs ../shared"]
fn fixed_scale_and_z_up_stay_exact() {
    let files = util::corpus();
    let dir = tempfile::tempdir().unwrap();
    let settings = exact()
        .with_scale(ScaleSetting::Factor(0.0254))
        .with_up(UpAxis::Z);
    for f in files.iter().filter(|f| {
        let s = util::short(f);
        s.contains("bvh_example") || s.contains("walks_run") || s.contains("louise")
    }) {
        let out = dir
            .path()
            .join(format!("{}.glb", f.file_stem().unwrap().to_string_lossy()));
        check_exact(f, &out, &settings);
    }
}

#[test]
fn samples_convert_exactly() {
    let files = util::samples();
    let dir = tempfile::tempdir().unwrap();
    for f in &files {
        let out = dir
            .path()
            .join(format!("{}.glb", f.file_stem().unwrap().to_string_lossy()));
        check_exact(f, &out, &exact());
    }
}

#[test]
#[ignore = "needs ../shared"]
fn output_is_byte_identical_across_runs() {
    let files = util::corpus();
    let dir = tempfile::tempdir().unwrap();
    let features_ik = Settings::default().with_ik_targets(true);
    for f in files.iter().step_by(5) {
        for (settings, ext) in [(exact(), "glb"), (features_ik.clone(), "gltf")] {
            // same file name in two folders, so a .gltf names the same .bin in both
            let out = |run: &str| {
                let d = dir.path().join(run);
                std::fs::create_dir_all(&d).unwrap();
                d.join(format!("x.{ext}"))
            };
            let (a, b) = (out("a"), out("b"));
            convert_file(f, &a, &settings).unwrap();
            convert_file(f, &b, &settings).unwrap();
            let same = |x: &Path, y: &Path| std::fs::read(x).unwrap() == std::fs::read(y).unwrap();
            assert!(same(&a, &b), "{} ({ext}) differs between runs", f.display());
            if ext == "gltf" {
                let bin = |g: &Path| bvh2gltf_convert::write::bin_of_gltf(g).expect("a .bin");
                assert!(same(&bin(&a), &bin(&b)), "{} .bin differs", f.display());
            }
        }
    }
}

#[test]
#[ignore = "needs ../shared"]
fn output_does_not_depend_on_the_number_of_threads() {
    // The work inside one conversion is split across cores (the frame lines, forward kinematics,
    // the measurement): one thread and three must write the same bytes and the same report.
    let dir = tempfile::tempdir().unwrap();
    let mut files: Vec<_> = util::corpus().into_iter().step_by(4).collect();
    files.extend(util::bvh_files(&util::shared("corpus-edge")));
    let mut checked = 0;
    for f in &files {
        let small = std::fs::metadata(f).map(|m| m.len()).unwrap_or(0) < 400_000;
        let mut modes = vec![vec![], vec!["--keys", "all"]];
        if small {
            modes.push(vec!["--keys", "bounded", "--tolerance", "0.1%"]);
        }
        for mode in modes {
            let run = |threads: &str| {
                // the same relative output path: the report names it
                let d = dir.path().join(threads);
                std::fs::create_dir_all(&d).unwrap();
                let out = d.join("x.glb");
                let o = util::bin()
                    .current_dir(&d)
                    .env("RAYON_NUM_THREADS", threads)
                    .arg("convert")
                    .arg(f)
                    .args(["-o", "x.glb"])
                    .args(&mode)
                    .args(["--report", "json"])
                    .output()
                    .unwrap();
                let report = String::from_utf8_lossy(&o.stdout).to_string();
                // the report's own timing is the one figure that may differ
                let report: Vec<&str> = report
                    .split(',')
                    .filter(|x| !x.contains("\"seconds\""))
                    .collect();
                (o.status.code(), report.join(","), std::fs::read(&out).ok())
            };
            let (one, three) = (run("1"), run("3"));
            assert_eq!(one.0, three.0, "{} {mode:?}: exit codes", f.display());
            assert!(
                one.2 == three.2,
                "{} {mode:?}: the output differs",
                f.display()
            );
            assert_eq!(
                one.1,
                three.1,
                "{} {mode:?}: the report differs",
                f.display()
            );
            checked += usize::from(one.2.is_some());
        }
    }
    assert!(checked > 20, "only {checked} conversions compared");
}

#[test]
#[ignore = "needs ../shared"]
fn the_measurement_sees_a_one_degree_error() {
    // Guard against a measurement that cannot fail: turn one joint by one degree at one key.
    let files = util::corpus();
    let f = files
        .iter()
        .find(|f| util::short(f).contains("walk01"))
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.glb");
    let report = convert_file(f, &out, &exact()).unwrap();
    let bvh = read_bvh(f, false).unwrap();
    let mut rig = Rig::load(&out).unwrap();
    let c = rig
        .channels
        .iter_mut()
        .find(|c| c.target == bvh2gltf_runtime::Target::Rotation && c.node == 1)
        .unwrap();
    let q =
        glam::Quat::from_slice(&c.values[40..44]) * glam::Quat::from_rotation_x(1f32.to_radians());
    c.values[40..44].copy_from_slice(&q.to_array());
    let conv = Conversion::new(report.scale, UpAxis::Y);
    let stats = measure::compare(
        &bvh,
        &skeleton::world_positions(&bvh),
        &rig,
        &conv,
        skeleton::height(&bvh),
    )
    .unwrap();
    assert!(
        stats.max_pct > 0.1,
        "a 1-degree turn of a spine joint must show: {}",
        stats.max_pct
    );
    assert_eq!(stats.max_frame, 10);
}

//! The real binary: `convert`, `info`, reports, exit codes, help.

use std::path::Path;

use assert_cmd::assert::OutputAssertExt;

use crate::util::bin;

/// A small valid BVH written by the test itself (3 joints, 2 End Sites, 4 frames, cm units).
const SMALL: &str = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 100 0
\t\t}
\t}
\tJOINT Leg
\t{
\t\tOFFSET 10 -5 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -90 10
\t\t}
\t}
}
MOTION
Frames: 4
Frame Time: 0.1
0 95 0 0 0 0 0 0 0 0 0 0
0 95 5 10 0 0 0 0 0 0 0 0
0 95 10 20 0 0 0 0 0 0 0 0
0 95 15 30 0 0 0 0 0 0 0 0
";

fn write_small(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("small.bvh");
    std::fs::write(&p, SMALL).unwrap();
    p
}

#[test]
fn convert_reports_json_with_the_documented_fields() {
    let dir = tempfile::tempdir().unwrap();
    let input = write_small(dir.path());
    let out = dir.path().join("nested/dir/small.glb");
    let a = bin()
        .arg("convert")
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .args(["--report", "json", "--keys", "all"])
        .assert()
        .success();
    let stdout = String::from_utf8(a.get_output().stdout.clone()).unwrap();
    assert_eq!(
        stdout.lines().count(),
        1,
        "one JSON object on one line: {stdout}"
    );
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["input"], input.display().to_string());
    assert_eq!(v["output"], out.display().to_string());
    assert_eq!(v["joints"], 3);
    assert_eq!(v["end_sites"], 2);
    assert_eq!(v["frames"], 4);
    assert_eq!(v["kept_frames"], 4);
    assert_eq!(v["removed_pct"], 0.0);
    assert_eq!(v["keys"], "all");
    assert_eq!(v["format"], "glb");
    assert_eq!(v["up"], "y");
    assert_eq!(v["bytes"], std::fs::metadata(&out).unwrap().len());
    assert!(v["seconds"].as_f64().unwrap() >= 0.0);
    // rest pose spans y = -95 .. 110 -> height 205 units; without the bones off the root the
    // body is 190 units: a human in centimetres
    assert_eq!(v["height"], 205.0);
    assert_eq!(v["scale"], 0.01);
    assert!(v["scale_reason"].as_str().unwrap().contains("centimetres"));
    let s = &v["error"]["sampler"];
    for k in ["mean_pct", "max_pct", "mean_cm", "max_cm"] {
        assert!(s[k].as_f64().unwrap() < 1e-4, "{k} = {}", s[k]);
    }
    assert!(v["error"]["ik"].is_null());
    assert_eq!(v["warnings"], serde_json::json!([]));
}

#[test]
fn text_report_goes_to_stderr_and_gltf_output_writes_a_bin() {
    let dir = tempfile::tempdir().unwrap();
    let input = write_small(dir.path());
    let out = dir.path().join("small.gltf");
    let a = bin()
        .arg("convert")
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .args(["--keys", "all"])
        .assert()
        .success();
    assert!(a.get_output().stdout.is_empty());
    let stderr = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(stderr.contains("4/4 frames kept"), "{stderr}");
    assert!(out.is_file());
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    // The .bin is named after its content: small.<16 hex digits>.bin.
    let uri = json["buffers"][0]["uri"].as_str().unwrap();
    assert!(
        bvh2gltf_convert::write::is_bin_name_of("small", uri) && uri != "small.bin",
        "{uri}"
    );
    assert!(dir.path().join(uri).is_file());
    assert_eq!(
        json["asset"]["generator"],
        format!("bvh2gltf {}", env!("CARGO_PKG_VERSION"))
    );
    assert_eq!(json["animations"][0]["name"], "small");
    // Spine's rotation is constant (all zero): no track for it; Hips rotation and translation are animated.
    let channels = json["animations"][0]["channels"].as_array().unwrap();
    assert_eq!(channels.len(), 2, "{channels:?}");
}

#[test]
fn default_output_is_the_input_with_glb() {
    let dir = tempfile::tempdir().unwrap();
    let input = write_small(dir.path());
    bin().arg("convert").arg(&input).assert().success();
    assert!(dir.path().join("small.glb").is_file());
}

#[test]
fn refuses_to_overwrite_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let input = write_small(dir.path());
    let a = bin()
        .arg("convert")
        .arg(&input)
        .arg("-o")
        .arg(&input)
        .assert()
        .code(2);
    let stderr = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(stderr.contains("overwrite the input"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&input).unwrap(), SMALL);
}

#[test]
fn errors_are_one_line_with_location_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.bvh");
    // drop one value from the third frame line (line 30)
    let text = SMALL.replace("0 95 10 20 0 0 0 0 0 0 0 0", "0 95 10 20 0 0 0 0 0 0 0");
    std::fs::write(&bad, text).unwrap();
    let out = dir.path().join("bad.glb");
    let a = bin()
        .arg("convert")
        .arg(&bad)
        .arg("-o")
        .arg(&out)
        .assert()
        .code(1);
    let stderr = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert_eq!(
        stderr,
        format!(
            "bvh2gltf: error: {}:30:1: expected 12 values (the sum of all CHANNELS), found 11\n",
            bad.display()
        )
    );
    assert!(!out.exists());
    // a missing file
    let a = bin()
        .arg("convert")
        .arg(dir.path().join("missing.bvh"))
        .assert()
        .code(1);
    let stderr = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("bvh2gltf: error: cannot read "),
        "{stderr}"
    );
    assert_eq!(
        stderr.matches("No such file").count(),
        1,
        "cause printed once: {stderr}"
    );
}

#[test]
fn sweep_takes_the_effort_to_its_bounded_fits() {
    let row = |effort: &str| -> (u64, u64) {
        let a = bin()
            .args([
                "sweep",
                "samples",
                "--tolerances",
                "0.1%",
                "--effort",
                effort,
            ])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .assert()
            .success();
        let table = String::from_utf8_lossy(&a.get_output().stdout).into_owned();
        let cells: Vec<String> = table
            .lines()
            .find(|l| l.starts_with("| 0.1% | none |"))
            .unwrap_or_else(|| panic!("{table}"))
            .split('|')
            .map(|c| c.trim().to_string())
            .collect();
        (cells[4].parse().unwrap(), cells[5].parse().unwrap())
    };
    let ((best_bytes, best_keys), (fast_bytes, fast_keys)) = (row("best"), row("fast"));
    let (balanced_bytes, balanced_keys) = row("balanced");
    assert!(
        best_bytes <= fast_bytes && balanced_bytes <= fast_bytes,
        "best {best_bytes} B, balanced {balanced_bytes} B, fast {fast_bytes} B"
    );
    // (3,602 / 3,684 / 3,778 keys when the balanced effort came)
    assert!(
        best_keys != fast_keys && balanced_keys != best_keys && balanced_keys != fast_keys,
        "the effort did not reach the fits: {best_keys} / {balanced_keys} / {fast_keys} keys"
    );
}

#[test]
fn effort_is_reported_for_bounded_keys_and_a_bad_one_is_a_usage_error() {
    let dir = tempfile::tempdir().unwrap();
    let walk = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/walk.bvh");
    let json =
        |flags: &[&str]| crate::util::convert_report(&walk, &dir.path().join("w.glb"), flags);
    let bounded = ["--keys", "bounded", "--tolerance", "0.1%"];
    let best = json(&bounded);
    let fast = json(&[&bounded[..], &["--effort", "fast"]].concat());
    let balanced = json(&[&bounded[..], &["--effort", "balanced"]].concat());
    assert_eq!(best["effort"], "best");
    assert_eq!(fast["effort"], "fast");
    assert_eq!(balanced["effort"], "balanced");
    for r in [&best, &fast, &balanced] {
        assert!(r["error"]["sampler"]["max_pct"].as_f64().unwrap() <= 0.1);
    }
    assert!(json(&[])["effort"].is_null());
    let a = bin()
        .args([
            "convert", "x.bvh", "--keys", "bounded", "--effort", "hardest",
        ])
        .assert()
        .code(2);
    let stderr = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(
        stderr.contains("fast") && stderr.contains("best") && stderr.contains("balanced"),
        "{stderr}"
    );
}

#[test]
fn usage_errors_exit_2_and_help_has_examples() {
    bin().arg("convert").assert().code(2);
    bin()
        .args(["convert", "x.bvh", "--keys", "sometimes"])
        .assert()
        .code(2);
    bin()
        .args(["convert", "x.bvh", "--scale", "-3"])
        .assert()
        .code(2);
    bin()
        .args(["convert", "x.bvh", "--up", "x"])
        .assert()
        .code(2);
    for bad in ["--threshold=-1", "--threshold=nan", "--speed-floor=-0.5"] {
        bin().args(["convert", "x.bvh", bad]).assert().code(2);
    }
    bin()
        .args(["sweep", "x.bvh", "--thresholds=10,-5"])
        .assert()
        .code(2);
    // a sweep over a path that is not there fails before printing anything
    let a = bin().args(["sweep", "nothere"]).assert().code(2);
    assert!(
        a.get_output().stdout.is_empty(),
        "a table header was printed"
    );
    assert!(String::from_utf8_lossy(&a.get_output().stderr).contains("nothere does not exist"));
    // usage errors found after reading the input are exit 2 too
    let dir = tempfile::tempdir().unwrap();
    let input = write_small(dir.path());
    let a = bin()
        .arg("convert")
        .arg(&input)
        .args(["--effectors", "Nope"])
        .assert()
        .code(2);
    assert_eq!(
        String::from_utf8_lossy(&a.get_output().stderr),
        "bvh2gltf: error: no joint named 'Nope' for --effectors\n"
    );
    let a = bin().arg("--help").assert().success();
    assert!(String::from_utf8_lossy(&a.get_output().stdout).contains("Examples:"));
    let a = bin().args(["convert", "--help"]).assert().success();
    let help = String::from_utf8_lossy(&a.get_output().stdout).into_owned();
    assert!(
        help.contains("Examples:") && help.contains("--keys") && help.contains("--scale"),
        "{help}"
    );
}

#[test]
fn info_shows_tree_channels_frames_and_units() {
    let dir = tempfile::tempdir().unwrap();
    let input = write_small(dir.path());
    let a = bin().arg("info").arg(&input).assert().success();
    let out = String::from_utf8(a.get_output().stdout.clone()).unwrap();
    assert!(out.contains("4 frames at 10.0000 fps"), "{out}");
    assert!(out.contains("3 joints + 2 End Sites, 12 channels"), "{out}");
    assert!(out.contains("scale 0.01 (cm -> m)"), "{out}");
    assert!(
        out.contains("\n  Hips [Xposition Yposition Zposition Zrotation Xrotation Yrotation]"),
        "{out}"
    );
    assert!(
        out.contains("\n    Spine [Zrotation Xrotation Yrotation]"),
        "{out}"
    );
    assert!(out.contains("\n      Spine_end (End Site)"), "{out}");
    let a = bin()
        .arg("info")
        .arg(&input)
        .arg("--json")
        .assert()
        .success();
    let v: serde_json::Value = serde_json::from_slice(&a.get_output().stdout).unwrap();
    assert_eq!(v["frames"], 4);
    assert_eq!(v["skeleton"][1]["name"], "Spine");
    assert_eq!(v["skeleton"][1]["parent"], "Hips");
    assert_eq!(v["skeleton"][2]["end_site"], true);
}

#[test]
fn z_up_sample_matches_the_y_up_walk() {
    // samples/zup_walk.bvh is samples/walk.bvh authored Z-up: converted with --up z both must
    // put every joint at the same place (in metres) at every frame.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples");
    let (walk, zup) = (root.join("walk.bvh"), root.join("zup_walk.bvh"));
    if !walk.is_file() || !zup.is_file() {
        panic!("samples/walk.bvh and samples/zup_walk.bvh are part of the repository");
    }
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.glb"), dir.path().join("b.glb"));
    bin()
        .arg("convert")
        .arg(&walk)
        .arg("-o")
        .arg(&a)
        .args(["--keys", "all"])
        .assert()
        .success();
    bin()
        .arg("convert")
        .arg(&zup)
        .arg("-o")
        .arg(&b)
        .args(["--up", "z", "--keys", "all"])
        .assert()
        .success();
    let (ra, rb) = (
        bvh2gltf_runtime::Rig::load(&a).unwrap(),
        bvh2gltf_runtime::Rig::load(&b).unwrap(),
    );
    let (mut s, mut pa, mut pb) = (Vec::new(), Vec::new(), Vec::new());
    let mut worst = 0.0f64;
    let mut t = 0.0;
    while t <= ra.duration() {
        ra.world_positions(t, &mut s, &mut pa);
        rb.world_positions(t, &mut s, &mut pb);
        for (name_idx, p) in pa.iter().enumerate() {
            let k = rb.node_named(&ra.nodes[name_idx].name).unwrap();
            worst = worst.max((*p - pb[k]).length());
        }
        t += 0.05;
    }
    assert!(
        worst < 1e-4,
        "Z-up walk differs from Y-up walk by {worst} m"
    );
}

#[test]
fn sweep_over_tolerances_keeps_every_bound_and_meshopt_is_smaller() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("bounded.csv");
    let out = bin()
        .args(["sweep", "samples", "--tolerances", "0.1%,0.5%"])
        .args(["--compress", "none,meshopt", "--bounded-csv"])
        .arg(&csv)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("| 0.5% | meshopt |"), "{table}");
    // No threshold sweep without --thresholds when tolerances are asked for.
    assert!(!table.contains("angle-since-key"), "{table}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let samples = crate::util::samples().len();
    assert_eq!(rows.len(), samples * 4, "{text}");
    let bytes_of = |file: &str, tol: &str, c: &str| -> u64 {
        rows.iter()
            .find(|r| r[0] == file && r[1] == tol && r[3] == c)
            .map(|r| r[10].parse().unwrap())
            .unwrap()
    };
    for r in &rows {
        let (tol_pct, max_pct): (f64, f64) = (r[2].parse().unwrap(), r[9].parse().unwrap());
        assert!(max_pct <= tol_pct, "{r:?}");
        if r[3] == "meshopt" {
            assert!(
                bytes_of(r[0], r[1], "meshopt") < bytes_of(r[0], r[1], "none"),
                "{r:?}"
            );
        }
    }
}

#[test]
fn an_output_that_is_a_folder_or_not_gltf_is_a_usage_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let input = write_small(dir.path());
    let folder = format!("{}/", dir.path().display());
    let txt = dir.path().join("out.txt");
    for (out, want) in [
        (folder.as_str(), "is a folder: name the file, e.g."),
        (
            txt.to_str().unwrap(),
            "has neither a .glb nor a .gltf extension",
        ),
    ] {
        let a = bin()
            .arg("convert")
            .arg(&input)
            .args(["-o", out])
            .assert()
            .code(2);
        let stderr = String::from_utf8(a.get_output().stderr.clone()).unwrap();
        assert!(
            stderr.contains(want) && stderr.lines().count() == 1,
            "{stderr}"
        );
    }
    assert!(!txt.exists());
}

#[test]
fn check_creates_the_folders_of_its_report_files() {
    let p = crate::util::project::Project::new();
    p.sample("walk", "in/walk.bvh");
    p.config(crate::util::project::CONFIG);
    assert!(p.run(&["build"]).status.success());
    let o = p.run(&[
        "check",
        "--junit",
        "reports/ci/check.xml",
        "--json",
        "reports/check.json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(p.path("reports/ci/check.xml").is_file());
    assert!(p.path("reports/check.json").is_file());
}

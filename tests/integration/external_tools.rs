//! Independent checks with code this project did not write (../shared/tools): the Khronos
//! glTF-Validator must report 0 errors and 0 warnings on every output, and three.js (BVHLoader vs
//! GLTFLoader, the `oracle`) must agree with the BVH within 1e-3 % of the skeleton height for
//! `--keys all`, and with our own restoration error within 1 % for `--keys features`.
//!
//! Every test here is `#[ignore = "needs ../shared"]`; run without ../shared/tools or Node.js,
//! it fails.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use crate::util;

/// The validator and the oracle.
struct Tools {
    validate: PathBuf,
    oracle: PathBuf,
}

/// The tools of ../shared/tools (panics when they or Node.js cannot run here).
fn tools() -> Tools {
    let dir = util::shared("tools");
    if let Err(e) = Command::new("node").arg("--version").output() {
        panic!("node (Node.js) cannot run, ../shared/tools needs it: {e}");
    }
    Tools {
        validate: dir.join("validate"),
        oracle: dir.join("oracle"),
    }
}

fn run(cmd: &mut Command) -> String {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let s = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{cmd:?} failed: {s}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    s
}

fn last_line_field(text: &str, key: &str) -> Option<String> {
    let line = text.lines().rev().find(|l| !l.trim().is_empty())?;
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix(&format!("{key}=")).map(str::to_string))
}

impl Tools {
    /// Ok when the Khronos validator reports 0 errors and 0 warnings.
    fn validate_clean(&self, file: &Path) -> Result<(), String> {
        let v = run(Command::new(&self.validate).arg(file));
        let zero = |k: &str| last_line_field(&v, k).as_deref() == Some("0");
        if zero("errors") && zero("warnings") {
            Ok(())
        } else {
            Err(format!("{}: validator: {v}", file.display()))
        }
    }

    /// The oracle's final line for a BVH and its glTF (with `--scale` when given).
    fn oracle(&self, bvh: &Path, gltf: &Path, scale: Option<f64>) -> String {
        let mut cmd = Command::new(&self.oracle);
        cmd.arg("--bvh").arg(bvh).arg("--gltf").arg(gltf);
        if let Some(s) = scale {
            cmd.arg("--scale").arg(s.to_string());
        }
        run(&mut cmd)
    }
}

/// Runs `check` over `files` on two worker threads; returns the failures.
fn parallel(
    files: &[PathBuf],
    check: impl Fn(&Path) -> Result<String, String> + Sync,
) -> Vec<String> {
    let next = Mutex::new(0usize);
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = {
                    let mut n = next.lock().unwrap();
                    *n += 1;
                    *n - 1
                };
                let Some(f) = files.get(i) else { break };
                match check(f) {
                    Ok(line) => eprintln!("{line}"),
                    Err(e) => failures.lock().unwrap().push(e),
                }
            });
        }
    });
    failures.into_inner().unwrap()
}

/// Runs `check` on every corpus file with an output path in a temp dir; asserts no failures.
fn over_corpus(check: impl Fn(&Tools, &Path, &Path) -> Result<String, String> + Sync) {
    let tools = tools();
    let files = util::corpus();
    let dir = tempfile::tempdir().unwrap();
    let failures = parallel(&files, |f| {
        let out = dir
            .path()
            .join(format!("{}.glb", util::short(f).replace('/', "__")));
        check(&tools, f, &out)
    });
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
#[ignore = "needs ../shared"]
fn validator_and_oracle_accept_every_exact_corpus_output() {
    over_corpus(|tools, f, out| {
        util::convert_report(f, out, &["--keys", "all"]);
        tools.validate_clean(out)?;
        let o = tools.oracle(f, out, None);
        let max: f64 = last_line_field(&o, "max_err_pct")
            .and_then(|s| s.parse().ok())
            .unwrap_or(f64::NAN);
        let joints = last_line_field(&o, "joints").unwrap_or_default();
        let ends = last_line_field(&o, "end_sites").unwrap_or_default();
        let all_matched = |s: &str| s.split_once('/').is_some_and(|(a, b)| a == b);
        let within = max <= 1e-3; // false for NaN too
        if !within || !all_matched(&joints) || !all_matched(&ends) {
            return Err(format!(
                "{}: oracle max_err_pct={max} joints={joints} end_sites={ends}\n{o}",
                util::short(f)
            ));
        }
        Ok(format!(
            "{:<60} validator 0/0  oracle max_err_pct={max:.3e} joints={joints} end_sites={ends}",
            util::short(f)
        ))
    });
}

/// `--keys features` at 30 degrees with IK targets: valid output for every corpus file, and the
/// independent three.js restoration error agrees with our own sampler-only figure within 1 %.
#[test]
#[ignore = "needs ../shared"]
fn feature_keys_are_valid_and_our_error_matches_three_js() {
    over_corpus(|tools, f, out| {
        let r = util::convert_report(
            f,
            out,
            &["--keys", "features", "--threshold", "30", "--ik-targets"],
        );
        tools.validate_clean(out)?;
        let o = tools.oracle(f, out, r["scale"].as_f64());
        let field = |k: &str| {
            last_line_field(&o, k)
                .and_then(|s| s.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        let (three_max, three_mean) = (field("max_err_pct"), field("mean_err_pct"));
        let ours = &r["error"]["sampler"];
        let (our_max, our_mean) = (
            ours["max_pct"].as_f64().unwrap(),
            ours["mean_pct"].as_f64().unwrap(),
        );
        // within 1 % of each other (relative), or both at float32 noise level
        let agree =
            |a: f64, b: f64| (a - b).abs() <= 0.01 * a.abs().max(b.abs()) || a.max(b) < 1e-3;
        if !(agree(our_max, three_max) && agree(our_mean, three_mean)) {
            return Err(format!(
                "{}: ours max {our_max} mean {our_mean}, three.js max {three_max} mean {three_mean}",
                util::short(f)
            ));
        }
        Ok(format!(
            "{:<60} kept {}/{}  ours max {our_max:.4}% mean {our_mean:.4}%  three.js max {three_max:.4}% mean {three_mean:.4}%",
            util::short(f),
            r["kept_frames"],
            r["frames"]
        ))
    });
}

/// `--keys bounded --tolerance 0.1%`, core and `--compress meshopt`, on every third corpus file:
/// the validator reports 0 errors and 0 warnings on both files and on the compressed file's
/// decoded twin (it cannot look inside compressed views), and three.js (with its own meshopt
/// decoder) measures at most the tolerance.
#[test]
#[ignore = "needs ../shared"]
fn bounded_keys_core_and_meshopt_are_valid_and_within_the_bound_in_three_js() {
    let tools = tools();
    let files: Vec<PathBuf> = util::corpus().into_iter().step_by(3).collect();
    let dir = tempfile::tempdir().unwrap();
    let failures = parallel(&files, |f| {
        let stem = util::short(f).replace('/', "__");
        let mut line = format!("{:<50}", util::short(f));
        for compress in ["none", "meshopt"] {
            let out = dir.path().join(format!("{stem}.{compress}.glb"));
            let r = util::convert_report(
                f,
                &out,
                &[
                    "--keys",
                    "bounded",
                    "--tolerance",
                    "0.1%",
                    "--compress",
                    compress,
                ],
            );
            tools.validate_clean(&out)?;
            if compress == "meshopt" {
                let bytes = std::fs::read(&out).unwrap();
                let twin = bvh2gltf_runtime::meshopt::decode(&bytes)
                    .and_then(|d| d.to_glb())
                    .map_err(|e| format!("{}: cannot decode: {e}", out.display()))?;
                let twin_path = dir.path().join(format!("{stem}.twin.glb"));
                std::fs::write(&twin_path, twin).unwrap();
                tools.validate_clean(&twin_path)?;
            }
            let o = tools.oracle(f, &out, r["scale"].as_f64());
            let max = last_line_field(&o, "max_err_pct")
                .and_then(|s| s.parse::<f64>().ok())
                .unwrap_or(f64::NAN);
            if max.is_nan() || max > 0.1 {
                return Err(format!(
                    "{} ({compress}): three.js max error {max}% > 0.1%",
                    util::short(f)
                ));
            }
            line.push_str(&format!(
                "  {compress}: {} B, three.js max {max:.4}%",
                r["bytes"]
            ));
        }
        Ok(line)
    });
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
#[ignore = "needs ../shared"]
fn validator_accepts_gltf_with_bin_and_samples() {
    let tools = tools();
    let dir = tempfile::tempdir().unwrap();
    let failures = parallel(&util::samples(), |f| {
        let stem = f.file_stem().unwrap().to_string_lossy().into_owned();
        let up = if stem.contains("zup") { "z" } else { "y" };
        let mut done = Vec::new();
        for (name, keys) in [
            (format!("{stem}.glb"), "all"),
            (format!("{stem}.gltf"), "features"),
        ] {
            let out = dir.path().join(name);
            util::convert_report(f, &out, &["--keys", keys, "--up", up, "--ik-targets"]);
            tools.validate_clean(&out)?;
            done.push(format!("{} ok", out.file_name().unwrap().to_string_lossy()));
        }
        Ok(done.join(", "))
    });
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The `restore` example (examples/restore.rs), built for this test's profile by cargo itself
/// (`cargo test --test integration` does not build examples; when they are built this is a no-op).
fn restore_example() -> PathBuf {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| env!("CARGO").into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(env!("CARGO_MANIFEST_DIR")).args([
        "build",
        "--quiet",
        "--example",
        "restore",
        "--message-format=json",
    ]);
    if !cfg!(debug_assertions) {
        cmd.arg("--release");
    }
    let out = run(&mut cmd);
    out.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|m| m["reason"] == "compiler-artifact" && m["target"]["name"] == "restore")
        .find_map(|m| m["executable"].as_str().map(PathBuf::from))
        .unwrap_or_else(|| panic!("cargo build --example restore named no executable:\n{out}"))
}

/// The IK pass of runtime/three (three.js) agrees with the Rust runtime's within 1e-4 of the
/// skeleton height on corpus files converted with `--ik-targets`, both when it starts from the
/// spec's sampled pose and behind three's AnimationMixer, and without the pass three.js is
/// farther than that from Rust-with-IK on some file (runtime/three/test.mjs says how).
#[test]
#[ignore = "needs ../shared"]
fn three_js_ik_pass_agrees_with_the_rust_runtime() {
    let _ = tools(); // Node.js must run
    let restore = restore_example();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("runtime/three/run-test");
    let start = std::time::Instant::now();
    let out = run(Command::new(&script)
        .arg("--bin")
        .arg(env!("CARGO_BIN_EXE_bvh2gltf"))
        .arg("--restore")
        .arg(&restore)
        .arg("--corpus")
        .arg(util::shared("corpus")));
    println!(
        "{out}three.js IK agreement: {:.1}s",
        start.elapsed().as_secs_f64()
    );
    let last = out.lines().last().unwrap_or("");
    assert!(last.starts_with("PASS "), "{out}");
}

/// Cases for the solvers: random limbs and spines, and the degenerate ones `ik.rs` has rules for
/// (straight and folded limbs, targets on the limb's line, on a pivot, out of reach or inside the
/// inner radius, at the current effector, zero-length bones, zero / unnormalized / negative-w
/// quaternions, stacked chains, one- and zero-joint chains, tolerances 0, 1e-3 and NaN).
fn solver_cases() -> Vec<serde_json::Value> {
    use bvh2gltf_core::{rng::Rng, Transform};
    use bvh2gltf_runtime::ik;
    use glam::{DQuat, DVec3};
    use serde_json::json;

    fn dir(rng: &mut Rng) -> DVec3 {
        loop {
            let v = DVec3::new(rng.signed_unit(), rng.signed_unit(), rng.signed_unit());
            if v.length() > 0.1 && v.length() <= 1.0 {
                return v.normalize();
            }
        }
    }
    /// A rotation by up to `max` radians, in either hemisphere.
    fn quat(rng: &mut Rng, max: f64) -> DQuat {
        let q = DQuat::from_axis_angle(dir(rng), rng.range(-max, max));
        if rng.unit() < 0.5 {
            -q
        } else {
            q
        }
    }
    let mut rng = Rng::new(2024);
    let tf = |r: DQuat, p: DVec3| Transform {
        rotation: r,
        translation: p,
    };
    let js = |t: &Transform| json!({"r": t.rotation.to_array(), "p": t.translation.to_array()});
    let mut cases = Vec::new();
    let mut push = |kind: &str,
                    parent: Transform,
                    locals: &[Transform],
                    target: DVec3,
                    rot: Option<DQuat>,
                    tol: f64,
                    iters: usize| {
        let sol = match (kind, <&[Transform; 3]>::try_from(locals)) {
            ("two_bone", Ok(three)) => ik::two_bone(parent, three, target, rot),
            _ => ik::ccd(parent, locals, target, rot, tol, iters),
        };
        let rotations: Vec<[f64; 4]> = sol.rotations.iter().map(|q| q.to_array()).collect();
        cases.push(json!({
            "kind": kind, "parent": js(&parent), "locals": locals.iter().map(js).collect::<Vec<_>>(),
            "target": target.to_array(), "target_rot": rot.map(|q| q.to_array()),
            "tolerance": if tol.is_nan() { json!("NaN") } else { json!(tol) }, "iterations": iters,
            "rotations": rotations, "position_error": sol.position_error,
        }));
    };

    for case in 0..300 {
        let parent = tf(quat(&mut rng, 3.1), dir(&mut rng) * rng.range(0.0, 3.0));
        let mut limb = [
            tf(quat(&mut rng, 3.1), dir(&mut rng) * rng.range(0.0, 0.5)),
            tf(quat(&mut rng, 2.5), dir(&mut rng) * rng.range(0.3, 0.7)),
            tf(quat(&mut rng, 3.1), dir(&mut rng) * rng.range(0.3, 0.7)),
        ];
        match case % 10 {
            // straight and folded limbs: the lower bone along / against the upper one
            1 | 2 => {
                let b = limb[1].translation.normalize();
                limb[1].rotation = DQuat::IDENTITY;
                limb[2].translation = b * (if case % 10 == 1 { 0.45 } else { -0.45 });
            }
            // a zero-length bone
            3 => limb[2].translation = DVec3::ZERO,
            // odd quaternions
            4 => {
                limb[0].rotation = DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0);
                limb[1].rotation = DQuat::from_xyzw(0.0, 0.0, 3.0, -4.0);
                limb[2].rotation = DQuat::from_xyzw(0.1, 0.0, 0.0, -1e-3);
            }
            _ => {}
        }
        let w = ik::chain_world(parent, &limb);
        let (a, end) = (w[0].translation, w[2].translation);
        let target = match (case / 10) % 6 {
            0 => a + dir(&mut rng) * rng.range(0.0, 1.2), // anywhere, also out of reach
            1 => a + (end - a) * rng.range(-1.5, 1.5),    // on the limb's line, either side
            2 => end,                                     // at the effector: no-op
            3 => a,                                       // on the upper joint
            4 => a + dir(&mut rng) * 1e-3,                // inside the inner radius
            _ => end + dir(&mut rng) * 1e-7,              // a hair away
        };
        let rot = (case % 3 != 0).then(|| quat(&mut rng, 3.1));
        push("two_bone", parent, &limb, target, rot, 0.0, 0);
    }
    for case in 0..120 {
        let parent = tf(quat(&mut rng, 0.5), DVec3::new(0.0, 1.0, 0.0));
        let n = [4, 5, 3, 2, 1, 0][case % 6];
        let mut spine: Vec<Transform> = (0..n)
            .map(|i| {
                let t = if i == 0 {
                    DVec3::ZERO
                } else {
                    DVec3::new(0.0, 0.25, 0.0)
                };
                tf(quat(&mut rng, 0.4), t)
            })
            .collect();
        if case % 12 == 1 {
            spine.iter_mut().for_each(|j| j.rotation = DQuat::IDENTITY); // straight: the kick
        }
        if case % 24 == 7 {
            spine.iter_mut().for_each(|j| j.translation = DVec3::ZERO); // stacked
        }
        let w = ik::chain_world(parent, &spine);
        let base = w.first().map_or(parent.translation, |j| j.translation);
        let end = w.last().map_or(parent.translation, |j| j.translation);
        let target = match (case / 6) % 5 {
            0 => base + dir(&mut rng) * rng.range(0.0, 0.7),
            1 => base + (end - base) * rng.range(0.1, 1.4), // on the chain's line
            2 => end,
            3 => w.get(1).map_or(base, |j| j.translation), // on a pivot
            _ => base + dir(&mut rng) * 3.0,               // out of reach
        };
        let rot = (case % 2 == 0).then(|| quat(&mut rng, 3.1));
        let tol = [1e-6, 0.0, 1e-3, f64::NAN][case % 4];
        let iters = [16, 100, 3, 0][(case / 4) % 4];
        push("ccd", parent, &spine, target, rot, tol, iters);
    }
    // A straight limb aimed exactly behind itself: no bend, a half turn about the hinge axis.
    for f in [-1.0, -1.3, -0.5] {
        let parent = tf(quat(&mut rng, 3.1), dir(&mut rng));
        let b = dir(&mut rng);
        let limb = [
            tf(quat(&mut rng, 3.1), dir(&mut rng) * 0.1),
            tf(DQuat::IDENTITY, b * 0.45),
            tf(quat(&mut rng, 3.1), b * 0.42),
        ];
        let w = ik::chain_world(parent, &limb);
        let (a, end) = (w[0].translation, w[2].translation);
        push("two_bone", parent, &limb, a + (end - a) * f, None, 0.0, 0);
    }
    // Straight chains aimed along their own line: stuck at first, bent once (`kick`).
    for n in [3, 4, 5] {
        let parent = tf(DQuat::from_rotation_z(0.3), DVec3::new(0.5, 1.0, 0.0));
        let spine: Vec<Transform> = (0..n)
            .map(|i| {
                tf(
                    DQuat::IDENTITY,
                    DVec3::new(0.0, if i == 0 { 0.0 } else { 0.25 }, 0.0),
                )
            })
            .collect();
        let w = ik::chain_world(parent, &spine);
        let (base, end) = (w[0].translation, w[n - 1].translation);
        for f in [0.5, 0.1, 0.7, 1.2, -0.5] {
            for (tol, iters) in [(1e-8, 10_000), (1e-6, 16)] {
                push(
                    "ccd",
                    parent,
                    &spine,
                    base + (end - base) * f,
                    None,
                    tol,
                    iters,
                );
            }
        }
    }
    cases
}

/// The solvers of runtime/three/bvh2gltf-ik.mjs give what `ik.rs` gives on [`solver_cases`]
/// (runtime/three/solvers-test.mjs compares; it needs Node.js only).
#[test]
#[ignore = "needs ../shared"]
fn three_js_solvers_match_ik_rs_on_edge_cases() {
    let _ = tools(); // Node.js must run
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("cases.json");
    std::fs::write(&file, serde_json::to_string(&solver_cases()).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("runtime/three/solvers-test.mjs");
    let out = run(Command::new("node").arg(&script).arg(&file));
    println!("{out}");
    let last = out.lines().last().unwrap_or("");
    assert!(last.starts_with("PASS "), "{out}");
}

/// Clips of one skeleton joined into one file (the Bandai Namco set shares one): the validator
/// finds 0 errors and 0 warnings in every key mode, and the file holds one animation per clip.
#[test]
#[ignore = "needs ../shared"]
fn several_clips_in_one_file_validate_clean() {
    let t = tools();
    let dir = tempfile::tempdir().unwrap();
    let set = util::shared("corpus").join("bandai-namco-motiondataset-1");
    let clips: Vec<PathBuf> = [
        "dataset-1_walk_normal_001",
        "dataset-1_run_happy_001",
        "dataset-1_kick_normal_001",
        "dataset-1_bow_old_001",
    ]
    .iter()
    .map(|n| set.join(format!("{n}.bvh")))
    .collect();
    for (k, mode) in [
        &["--keys", "all"][..],
        &[],
        &["--keys", "bounded", "--tolerance", "0.1%"],
        &["--keys", "bounded", "--ik-targets"],
        &["--keys", "all", "--compress", "meshopt"],
        &[
            "--keys",
            "bounded",
            "--tolerance",
            "0.1%",
            "--compress",
            "meshopt",
        ],
    ]
    .iter()
    .enumerate()
    {
        let out = dir.path().join(format!("set{k}.glb"));
        let o = util::bin()
            .arg("convert")
            .args(&clips)
            .arg("-o")
            .arg(&out)
            .args(*mode)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{mode:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        t.validate_clean(&out).unwrap();
        // a compressed file: its decoded twin too (the validator cannot look inside the views)
        let bytes = std::fs::read(&out).unwrap();
        let twin = bvh2gltf_runtime::meshopt::decode(&bytes)
            .and_then(|d| d.to_glb())
            .unwrap();
        let twin_path = dir.path().join(format!("set{k}.twin.glb"));
        std::fs::write(&twin_path, &twin).unwrap();
        t.validate_clean(&twin_path).unwrap();
        let doc = gltf::Gltf::from_slice(&twin).unwrap();
        assert_eq!(doc.animations().count(), clips.len(), "{mode:?}");
        eprintln!(
            "{mode:?}: {} clips, {} bytes, validator clean",
            clips.len(),
            bytes.len()
        );
        // bounded and compressed: smaller joined than the clips' own files together (each
        // clip's filters are tuned to the edge of its own bound; the joined file must find
        // settings every clip accepts, not fall back to storing every value exactly)
        if mode.contains(&"bounded") && mode.contains(&"meshopt") {
            let mut apart = 0;
            for (c, clip) in clips.iter().enumerate() {
                let own = dir.path().join(format!("own{c}.glb"));
                let o = util::bin()
                    .arg("convert")
                    .arg(clip)
                    .arg("-o")
                    .arg(&own)
                    .args(*mode)
                    .output()
                    .unwrap();
                assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
                apart += std::fs::metadata(&own).unwrap().len() as usize;
            }
            assert!(
                bytes.len() < apart,
                "joined {} B, apart {apart} B",
                bytes.len()
            );
        }
    }
}

/// A pipeline `[[bundle]]` of the project's samples (walk, jump, wave: one skeleton), in three
/// key modes: every output validates 0/0 and holds one animation per clip.
#[test]
#[ignore = "needs ../shared"]
fn a_pipeline_bundle_validates_clean() {
    use crate::util::project::{text, Project, CONFIG};
    let t = tools();
    let p = Project::new();
    for n in ["walk", "jump", "wave"] {
        p.sample(n, &format!("in/hero/{n}.bvh"));
    }
    p.config(&format!(
        "{CONFIG}\n\
         [[bundle]]\noutput = \"all.glb\"\ninputs = [\"hero/*.bvh\"]\nkeys = \"all\"\n\n\
         [[bundle]]\noutput = \"features.glb\"\ninputs = [\"hero/walk.bvh\", \"hero/jump.bvh\", \"hero/wave.bvh\"]\n\n\
         [[bundle]]\noutput = \"bounded.glb\"\ninputs = [\"hero/wave.bvh\", \"hero/*.bvh\"]\nkeys = \"bounded\"\ntolerance = \"0.1%\"\nik_targets = true\n\n\
         [[bundle]]\noutput = \"meshopt.glb\"\ninputs = [\"hero/*.bvh\"]\nkeys = \"bounded\"\ntolerance = \"0.1%\"\ncompress = \"meshopt\"\n"
    ));
    let o = p.run(&["build"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let o = p.run(&["check"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    for f in ["all.glb", "features.glb", "bounded.glb", "meshopt.glb"] {
        let out = p.path(&format!("out/{f}"));
        t.validate_clean(&out).unwrap();
        let twin = bvh2gltf_runtime::meshopt::decode(&std::fs::read(&out).unwrap())
            .and_then(|d| d.to_glb())
            .unwrap();
        let twin_path = p.path(&format!("{f}.twin.glb"));
        std::fs::write(&twin_path, &twin).unwrap();
        t.validate_clean(&twin_path).unwrap();
        let doc = gltf::Gltf::from_slice(&twin).unwrap();
        assert_eq!(doc.animations().count(), 3, "{f}");
        eprintln!(
            "{f}: 3 clips, {} bytes, validator clean",
            std::fs::metadata(&out).unwrap().len()
        );
    }
}

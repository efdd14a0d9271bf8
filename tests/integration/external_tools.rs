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

/// Converts with the real binary and returns its JSON report.
fn convert(input: &Path, output: &Path, extra: &[&str]) -> serde_json::Value {
    let out = util::bin()
        .arg("convert")
        .arg(input)
        .arg("-o")
        .arg(output)
        .args(["--report", "json"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "convert {}: {}",
        input.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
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
        convert(f, out, &["--keys", "all"]);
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
        let r = convert(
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
            let r = convert(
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
            convert(f, &out, &["--keys", keys, "--up", up, "--ik-targets"]);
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

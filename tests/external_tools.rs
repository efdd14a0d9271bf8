//! Independent checks with code this project did not write (../shared/tools): the Khronos
//! glTF-Validator must report 0 errors and 0 warnings on every output, and three.js (BVHLoader vs
//! GLTFLoader, the `oracle`) must agree with the BVH within 1e-3 % of the skeleton height.
//!
//! Skips with a printed reason when ../shared/tools or Node.js is absent.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

fn tool(name: &str) -> Option<PathBuf> {
    let dir = common::shared("tools")?;
    if Command::new("node").arg("--version").output().is_err() {
        common::skip("node (Node.js) not found");
        return None;
    }
    Some(dir.join(name))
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

fn convert(input: &Path, output: &Path, extra: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_bvh2gltf"))
        .arg("convert")
        .arg(input)
        .arg("-o")
        .arg(output)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "convert {}: {}",
        input.display(),
        String::from_utf8_lossy(&out.stderr)
    );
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

#[test]
fn validator_and_oracle_accept_every_corpus_output() {
    let (Some(validate), Some(oracle)) = (tool("validate"), tool("oracle")) else {
        return;
    };
    let Some(files) = common::corpus() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let failures = parallel(&files, |f| {
        let out = dir
            .path()
            .join(format!("{}.glb", common::short(f).replace('/', "__")));
        convert(f, &out, &["--keys", "all"]);
        let v = run(Command::new(&validate).arg(&out));
        let errors = last_line_field(&v, "errors");
        let warnings = last_line_field(&v, "warnings");
        if errors.as_deref() != Some("0") || warnings.as_deref() != Some("0") {
            return Err(format!("{}: validator: {v}", common::short(f)));
        }
        let o = run(Command::new(&oracle)
            .arg("--bvh")
            .arg(f)
            .arg("--gltf")
            .arg(&out));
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
                common::short(f)
            ));
        }
        Ok(format!(
            "{:<60} validator 0/0  oracle max_err_pct={max:.3e} joints={joints} end_sites={ends}",
            common::short(f)
        ))
    });
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn validator_accepts_gltf_with_bin_and_samples() {
    let Some(validate) = tool("validate") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let samples = common::samples();
    let failures = parallel(&samples, |f| {
        let stem = f.file_stem().unwrap().to_string_lossy().into_owned();
        let mut msgs = Vec::new();
        for (name, extra) in [
            (format!("{stem}.glb"), vec![]),
            (format!("{stem}.gltf"), vec!["--scale", "0.01"]),
        ] {
            let out = dir.path().join(name);
            let mut args = extra.clone();
            if stem.contains("zup") {
                args.extend(["--up", "z"]);
            }
            args.extend(["--keys", "all"]);
            convert(f, &out, &args);
            let v = run(Command::new(&validate).arg(&out));
            if last_line_field(&v, "errors").as_deref() != Some("0")
                || last_line_field(&v, "warnings").as_deref() != Some("0")
            {
                return Err(format!("{}: {v}", out.display()));
            }
            msgs.push(format!("{} ok", out.file_name().unwrap().to_string_lossy()));
        }
        Ok(msgs.join(", "))
    });
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn json_report(input: &Path, output: &Path, extra: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_bvh2gltf"))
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

/// `--keys features` at 30 degrees with IK targets: valid output for every corpus file, and the
/// independent three.js restoration error agrees with our own sampler-only figure within 1 %.
#[test]
fn feature_keys_are_valid_and_our_error_matches_three_js() {
    let (Some(validate), Some(oracle)) = (tool("validate"), tool("oracle")) else {
        return;
    };
    let Some(files) = common::corpus() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let failures = parallel(&files, |f| {
        let out = dir
            .path()
            .join(format!("{}.glb", common::short(f).replace('/', "__")));
        let r = json_report(
            f,
            &out,
            &["--keys", "features", "--threshold", "30", "--ik-targets"],
        );
        let v = run(Command::new(&validate).arg(&out));
        if last_line_field(&v, "errors").as_deref() != Some("0")
            || last_line_field(&v, "warnings").as_deref() != Some("0")
        {
            return Err(format!("{}: validator: {v}", common::short(f)));
        }
        let scale = r["scale"].as_f64().unwrap().to_string();
        let o = run(Command::new(&oracle)
            .arg("--bvh")
            .arg(f)
            .arg("--gltf")
            .arg(&out)
            .arg("--scale")
            .arg(&scale));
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
                common::short(f)
            ));
        }
        Ok(format!(
            "{:<60} kept {}/{}  ours max {our_max:.4}% mean {our_mean:.4}%  three.js max {three_max:.4}% mean {three_mean:.4}%",
            common::short(f),
            r["kept_frames"],
            r["frames"]
        ))
    });
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

//! The build-script helper in a real cargo build: a generated game crate (in a temporary folder)
//! whose `build.rs` is the example's (`examples/build-script/build.rs`, copied verbatim) and which
//! depends on the pipeline crate by path.
//!
//! Its target folder is shared below the workspace's (`target/tmp/build-script-test`), so only the
//! first run compiles the pipeline crate for it; it builds `--offline` with the workspace's
//! Cargo.lock when the crates are already fetched.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The generated crate: the example's build.rs and src/main.rs, its own Cargo.toml (a path
/// dependency on this checkout's pipeline crate) and a pipeline.toml over `assets/`.
fn generate(dir: &Path) {
    let ws = workspace();
    let example = ws.join("examples/build-script");
    std::fs::create_dir_all(dir.join("src")).unwrap();
    std::fs::create_dir_all(dir.join("assets/npc")).unwrap();
    std::fs::copy(example.join("build.rs"), dir.join("build.rs")).unwrap();
    std::fs::copy(example.join("src/main.rs"), dir.join("src/main.rs")).unwrap();
    std::fs::copy(ws.join("Cargo.lock"), dir.join("Cargo.lock")).unwrap();
    std::fs::write(
        dir.join("Cargo.toml"),
        format!(
            "[package]\nname = \"game\"\nversion = \"0.1.0\"\nedition = \"2021\"\npublish = false\n\n\
             [build-dependencies]\nbvh2gltf-pipeline = {{ path = {:?} }}\n\n[workspace]\n",
            ws.join("crates/pipeline").display().to_string()
        ),
    )
    .unwrap();
    std::fs::write(
        dir.join("pipeline.toml"),
        "[input]\nroots = [\"assets\"]\n\n[output]\nroot = \"out\" # not used by the build script\n",
    )
    .unwrap();
    for (from, to) in [("walk.bvh", "walk.bvh"), ("wave.bvh", "npc/wave.bvh")] {
        std::fs::copy(ws.join("samples").join(from), dir.join("assets").join(to)).unwrap();
    }
}

/// Runs `cargo build -vv` in the generated crate (offline first); returns success, stdout and
/// stderr (where -vv shows the build script's lines, prefixed `[game 0.1.0] `).
fn cargo_build(dir: &Path, target: &Path) -> (bool, String) {
    let run = |offline: bool| {
        let mut c = Command::new(env!("CARGO"));
        c.arg("build").arg("-vv").current_dir(dir);
        if offline {
            c.arg("--offline");
        }
        c.env("CARGO_TARGET_DIR", target)
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_ENCODED_RUSTFLAGS");
        let o = c.output().unwrap();
        let text = format!(
            "{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        (o.status.success(), text)
    };
    let (ok, text) = run(true);
    if !ok && text.contains("offline") {
        return run(false);
    }
    (ok, text)
}

/// The inputs the build script converted, from its `built IN -> OUT (why)` lines.
fn converted(log: &str) -> Vec<String> {
    let mut v: Vec<String> = log
        .lines()
        .filter_map(|l| l.strip_prefix("[game 0.1.0] built "))
        .filter(|l| l.contains(" -> "))
        .filter_map(|l| l.split(" -> ").next())
        .map(str::to_string)
        .collect();
    v.sort();
    v
}

#[test]
#[ignore = "compiles a cargo project (the pipeline crate as a build dependency, about 2 min the first time); .ci/run runs it"]
fn a_game_build_script_converts_what_changed_and_fails_on_a_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let game = dir.path();
    generate(game);
    let target = Path::new(env!("CARGO_TARGET_TMPDIR")).join("build-script-test");
    // The crate's OUT_DIR is named by its package id, not by its folder: the same folder in
    // every run, with the manifest of the last one. Start from none (its dependencies stay).
    let _ = Command::new(env!("CARGO"))
        .args(["clean", "--offline", "-p", "game"])
        .current_dir(game)
        .env("CARGO_TARGET_DIR", &target)
        .output();

    let t = Instant::now();
    let (ok, log) = cargo_build(game, &target);
    assert!(ok, "first build failed:\n{log}");
    eprintln!("first build: {:.1} s", t.elapsed().as_secs_f64());
    assert_eq!(
        converted(&log),
        ["assets/npc/wave.bvh", "assets/walk.bvh"],
        "{log}"
    );
    for want in [
        "pipeline.toml",
        "assets",
        "assets/walk.bvh",
        "assets/npc/wave.bvh",
    ] {
        assert!(
            log.contains(&format!("cargo:rerun-if-changed={want}")),
            "no rerun-if-changed for {want}:\n{log}"
        );
    }
    // Outputs are below OUT_DIR only (the config's own output root is not touched).
    assert!(!game.join("out").exists(), "wrote outside OUT_DIR");
    let out_dir = log
        .lines()
        .find_map(|l| l.strip_prefix("[game 0.1.0] cargo:rustc-env=BVH2GLTF_OUT_DIR="))
        .map(PathBuf::from)
        .unwrap_or_else(|| panic!("no BVH2GLTF_OUT_DIR in:\n{log}"));
    assert!(out_dir.starts_with(&target), "{}", out_dir.display());
    assert!(out_dir.join("walk.glb").is_file() && out_dir.join("npc/wave.glb").is_file());
    assert!(out_dir.join(".bvh2gltf-manifest.json").is_file());

    // Nothing changed: cargo does not even run the build script again.
    let t = Instant::now();
    let (ok, log) = cargo_build(game, &target);
    assert!(ok, "second build failed:\n{log}");
    eprintln!("second build: {:.1} s", t.elapsed().as_secs_f64());
    assert!(converted(&log).is_empty(), "{log}");

    // A new modification time alone: the script runs, the manifest converts nothing.
    let walk = game.join("assets/walk.bvh");
    let bytes = std::fs::read(&walk).unwrap();
    std::fs::write(&walk, &bytes).unwrap();
    let (ok, log) = cargo_build(game, &target);
    assert!(ok, "{log}");
    assert!(converted(&log).is_empty(), "{log}");
    assert!(
        log.contains("[game 0.1.0] nothing to do: 2 of 2 outputs up to date"),
        "{log}"
    );

    // Changed bytes in one input: only it is converted again.
    let wave = game.join("assets/npc/wave.bvh");
    let mut text = std::fs::read_to_string(&wave).unwrap();
    text.push('\n');
    std::fs::write(&wave, text).unwrap();
    let (ok, log) = cargo_build(game, &target);
    assert!(ok, "{log}");
    assert_eq!(converted(&log), ["assets/npc/wave.bvh"], "{log}");

    // A new, malformed input: seen (the folder is watched), the build fails with a warning that
    // names its file, line and column.
    std::fs::write(
        game.join("assets/bad.bvh"),
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 x\n}\n",
    )
    .unwrap();
    let (ok, log) = cargo_build(game, &target);
    assert!(!ok, "a bad input did not fail the build:\n{log}");
    let warning = log
        .lines()
        .find(|l| l.contains("cargo:warning=assets/bad.bvh:"))
        .unwrap_or_else(|| panic!("no located warning:\n{log}"));
    let at = warning
        .split("cargo:warning=assets/bad.bvh:")
        .nth(1)
        .unwrap_or("");
    let mut parts = at.splitn(3, ':');
    let (line, column) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    assert!(
        line.parse::<usize>().is_ok() && column.parse::<usize>().is_ok(),
        "not file:line:column: {warning}"
    );
    if let Some(shown) = log
        .lines()
        .find(|l| l.starts_with("warning:") && l.contains("bad.bvh"))
    {
        eprintln!("cargo shows: {shown}");
    }
    assert!(
        log.contains("warning: assets/bad.bvh:")
            || log.contains("warning: game@0.1.0: assets/bad.bvh:"),
        "cargo does not show the warning:\n{log}"
    );
}

//! The asset pipeline through the real binary: `build` (incremental, parallel, atomic, contained
//! in its output root), `check` (freshness, structure, budgets, JUnit and JSON), and the
//! configuration's errors and defaults.

use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

use crate::util;
use crate::util::project::{self, loads, sample, text, Project};

/// A tree with nested folders: `in/walk.bvh`, `in/a/wave.bvh`, `in/a/b/jump.bvh`.
fn tree() -> Project {
    let p = Project::new();
    p.sample("walk", "in/walk.bvh");
    p.sample("wave", "in/a/wave.bvh");
    p.sample("jump", "in/a/b/jump.bvh");
    p
}

/// A sample cut in the middle of its motion: declares more frames than it has.
fn broken() -> Vec<u8> {
    let w = sample("walk");
    w[..w.len() * 2 / 3].to_vec()
}

fn assert_code(o: &std::process::Output, code: i32) {
    let (out, err) = text(o);
    assert_eq!(
        o.status.code(),
        Some(code),
        "stdout:\n{out}\nstderr:\n{err}"
    );
}

/// The input names a build's log says it converted.
fn built(stderr: &str) -> Vec<String> {
    let mut v: Vec<String> = stderr
        .lines()
        .filter_map(|l| l.strip_prefix("built "))
        .filter_map(|l| l.split(" -> ").next())
        .filter(|l| !l.contains(','))
        .map(str::to_string)
        .collect();
    v.sort();
    v
}

#[test]
fn build_converts_a_nested_tree_and_reports_the_broken_file() {
    let p = tree();
    p.write("in/a/broken.bvh", &broken());
    let o = p.run(&["build"]);
    assert_code(&o, 1);
    let (_, err) = text(&o);
    assert_eq!(
        built(&err),
        ["in/a/b/jump.bvh", "in/a/wave.bvh", "in/walk.bvh"],
        "{err}"
    );
    assert!(err.contains("FAILED in/a/broken.bvh"), "{err}");
    // The summary lists the failure with its error, file and line.
    let summary = err.split("1 failed:").nth(1).expect("failure list");
    assert!(summary.contains("in/a/broken.bvh: "), "{err}");
    assert!(summary.contains("broken.bvh:"), "{err}");
    assert!(
        err.contains("built 3, up to date 0, failed 1 of 4 inputs"),
        "{err}"
    );
    assert_eq!(p.outputs("glb"), ["a/b/jump.glb", "a/wave.glb", "walk.glb"]);
    for f in p.outputs("glb") {
        assert!(loads(&p.path(&format!("out/{f}"))), "{f}");
    }
    // Still broken: tried again, still reported, the others untouched.
    let o = p.run(&["build"]);
    assert_code(&o, 1);
    let (_, err) = text(&o);
    assert!(built(&err).is_empty(), "{err}");
    assert!(
        err.contains("built 0, up to date 3, failed 1 of 4 inputs"),
        "{err}"
    );
}

#[test]
#[cfg(target_os = "linux")]
fn an_output_root_that_cannot_be_written_is_one_error_line() {
    // A folder no one can create files in, not even root: /proc/self (a read-only output root
    // used to print the manifest's path twice and no summary line).
    let root = Path::new("/proc/self");
    assert!(
        std::fs::write(root.join("bvh2gltf-probe"), b"x").is_err(),
        "/proc/self is writable here: the test needs a folder that is not"
    );
    let p = tree();
    p.config("[input]\nroots = [\"in\"]\n\n[output]\nroot = \"/proc/self\"\n");
    let o = p.run(&["build"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "one line, got: {err}");
    assert!(
        lines[0].starts_with("bvh2gltf: error: /proc/self/"),
        "{err}"
    );
    assert!(lines[0].contains("lock of the output root"), "{err}");
    assert!(out.is_empty(), "{out}");
    // check only reads: it finds nothing built there, says so per asset and in its summary
    let o = p.run(&["check"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(out.contains("not built yet"), "{out}");
    assert!(out.contains("0 passed, 3 failed of 3 assets"), "{out}");
}

#[test]
fn second_build_converts_nothing_and_says_so() {
    let p = tree();
    assert_code(&p.run(&["build"]), 0);
    // every output's bytes and modification time
    let snapshot = || -> Vec<_> {
        p.outputs("glb")
            .iter()
            .map(|f| {
                let rel = format!("out/{f}");
                (std::fs::read(p.path(&rel)).unwrap(), p.mtime(&rel))
            })
            .collect()
    };
    let before = snapshot();
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert!(built(&err).is_empty(), "{err}");
    assert!(
        err.contains("nothing to do: 3 of 3 outputs up to date"),
        "{err}"
    );
    let after = snapshot();
    assert_eq!(before, after);
    // --verbose says why each file was left alone.
    let (_, err) = text(&p.run(&["build", "--verbose"]));
    assert_eq!(err.matches("up to date in/").count(), 3, "{err}");
    // --force converts everything again.
    let (_, err) = text(&p.run(&["build", "--force", "--jobs", "1"]));
    assert_eq!(built(&err).len(), 3, "{err}");
}

#[test]
fn editing_one_input_rebuilds_only_that_one() {
    let p = tree();
    assert_code(&p.run(&["build"]), 0);
    p.sample("walk", "in/a/wave.bvh");
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert_eq!(built(&err), ["in/a/wave.bvh"], "{err}");
    assert!(err.contains("(input changed)"), "{err}");
    assert!(err.contains("built 1, up to date 2"), "{err}");
    // The output follows the new content (walk is 90 frames at 30 fps).
    let d = project::duration(&p.path("out/a/wave.glb")).unwrap();
    assert!((d - 89.0 / 30.0).abs() < 1e-3, "{d}");
    // A damaged or deleted output is rebuilt too.
    std::fs::write(p.path("out/walk.glb"), b"glTF").unwrap();
    std::fs::remove_file(p.path("out/a/b/jump.glb")).unwrap();
    let (_, err) = text(&p.run(&["build"]));
    assert_eq!(built(&err), ["in/a/b/jump.bvh", "in/walk.bvh"], "{err}");
    assert!(
        err.contains("was modified") && err.contains("is missing"),
        "{err}"
    );
}

#[test]
fn changing_settings_rebuilds_the_files_they_apply_to() {
    let p = tree();
    assert_code(&p.run(&["build"]), 0);
    // A rule for one folder: only the files below it.
    p.config(&format!(
        "{}\n[[rule]]\nglob = \"a/b/**\"\nkeys = \"all\"\n",
        project::CONFIG
    ));
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert_eq!(built(&err), ["in/a/b/jump.bvh"], "{err}");
    assert!(err.contains("settings changed"), "{err}");
    let rig = bvh2gltf_runtime::Rig::load(&p.path("out/a/b/jump.glb")).unwrap();
    assert_eq!(
        rig.channels[0].times.len(),
        60,
        "keys = all keeps every frame"
    );
    // A [convert] setting: everything.
    p.config(&format!(
        "{}\n[convert]\nthreshold = 45\n\n[[rule]]\nglob = \"a/b/**\"\nkeys = \"all\"\n",
        project::CONFIG
    ));
    let (_, err) = text(&p.run(&["build"]));
    assert_eq!(built(&err).len(), 3, "{err}");
    // The output format: .gltf + .bin replace the .glb files, which are removed as stale.
    p.config(&project::CONFIG.replace("root = \"out\"", "root = \"out\"\nformat = \"gltf\""));
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    assert!(p.outputs("glb").is_empty(), "{}", text(&o).1);
    assert_eq!(
        p.outputs("gltf"),
        ["a/b/jump.gltf", "a/wave.gltf", "walk.gltf"]
    );
    assert_eq!(p.outputs("bin").len(), 3);
    for f in p.outputs("gltf") {
        assert!(loads(&p.path(&format!("out/{f}"))), "{f}");
    }
    assert_code(&p.run(&["check"]), 0);
}

/// Fills `in/` with `copies` of each of four of the project's samples, in nested folders;
/// returns the number of inputs.
fn samples_tree(p: &Project, copies: usize) -> usize {
    let mut n = 0;
    for k in 0..copies {
        for name in ["walk", "wave", "jump", "mixed_channels"] {
            p.sample(name, &format!("in/d{}/e{}/{name}_{k}.bvh", k % 7, k % 3));
            n += 1;
        }
    }
    n
}

/// Fills `in/` for the interrupted builds with 24 copies of each CMU file of ../shared/corpus (2.1
/// and 3.4 MB, the largest there; outputs of 0.4 and 1.9 MB); returns the number of inputs.
fn large_tree(p: &Project) -> usize {
    let files = util::bvh_files(&util::shared("corpus/cmu-cgspeed-via-assimp"));
    assert!(!files.is_empty(), "no CMU files in ../shared/corpus");
    let mut n = 0;
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        for k in 0..24 {
            p.write(&format!("in/copy{:02}/{name}", k), &bytes);
            n += 1;
        }
    }
    n
}

/// Output names the manifest lists, with their recorded hashes (none when there is no manifest).
pub(crate) fn recorded(p: &Project) -> std::collections::BTreeMap<String, String> {
    let Ok(bytes) = std::fs::read(p.path("out/.bvh2gltf-manifest.json")) else {
        return Default::default();
    };
    // Written atomically: whenever it is there, it is whole.
    let m: serde_json::Value = serde_json::from_slice(&bytes).expect("the manifest is whole JSON");
    let mut out = std::collections::BTreeMap::new();
    for e in m["entries"].as_object().unwrap().values() {
        for (f, h) in e["files"].as_object().unwrap() {
            out.insert(f.clone(), h.as_str().unwrap().to_string());
        }
    }
    out
}

/// What an interrupted build must leave, wherever it stopped: every output whole and, when the
/// manifest lists it, with the recorded hash; the manifest lists only files that are there.
fn assert_whole(p: &Project, when: &str) {
    let listed = recorded(p);
    for f in p.outputs("glb") {
        let path = p.path(&format!("out/{f}"));
        assert!(loads(&path), "{when}: truncated or damaged output {f}");
        if let Some(hash) = listed.get(&f) {
            let bytes = std::fs::read(&path).unwrap();
            assert_eq!(
                &bvh2gltf_pipeline::manifest::sha256(&bytes),
                hash,
                "{when}: {f} is not what the manifest recorded"
            );
        }
    }
    for f in listed.keys() {
        assert!(p.path(&format!("out/{f}")).is_file(), "{when}: {f}");
    }
}

/// Repairs after interruptions: the next build converts exactly what the manifest does not list,
/// removes the temporary files and leaves a complete, checked output tree; one more is a no-op.
fn assert_repaired(p: &Project, total: usize) {
    let listed = recorded(p).len();
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert_eq!(built(&err).len(), total - listed, "{err}");
    let all = p.outputs("glb");
    assert_eq!(all.len(), total);
    for f in &all {
        assert!(loads(&p.path(&format!("out/{f}"))), "{f}");
    }
    assert!(p.outputs("tmp").is_empty(), "{:?}", p.outputs("tmp"));
    assert_eq!(recorded(p).len(), total);
    assert_code(&p.run(&["check", "--quiet"]), 0);
    let (_, err) = text(&p.run(&["build"]));
    assert!(err.contains("nothing to do"), "{err}");
}

/// `build --jobs 1` stopped by the binary's test hook (`BVH2GLTF_TEST_STOP`) at a named point.
fn build_stopped(p: &Project, at: &str) -> std::process::Output {
    util::bin()
        .args(["build", "--jobs", "1", "--quiet"])
        .env("BVH2GLTF_TEST_STOP", at)
        .current_dir(p.root())
        .output()
        .unwrap()
}

/// Interruptions at named points (no timing involved): after outputs whose entries are not
/// saved, right after a manifest save, in the middle of writing an output. Each leaves exactly
/// the files it must, and the next build converts exactly what is missing.
#[test]
fn interrupted_builds_leave_only_whole_outputs_and_the_next_build_repairs_them() {
    let p = Project::new();
    let total = samples_tree(&p, 3);
    let stopped = bvh2gltf_pipeline::build::TEST_STOP_EXIT;
    // After two outputs, before any save: two whole outputs that no manifest lists yet.
    assert_code(&build_stopped(&p, "outputs:2"), stopped);
    assert_eq!(p.outputs("glb").len(), 2);
    assert!(!p.path("out/.bvh2gltf-manifest.json").exists());
    assert_whole(&p, "outputs:2");
    // Right after the third save (with the hook, one after every output): it lists the three
    // outputs there are (the same order, so the first two are rewritten, not added to).
    assert_code(&build_stopped(&p, "saves:3"), stopped);
    assert_eq!(p.outputs("glb").len(), 3);
    assert_eq!(recorded(&p).len(), 3);
    assert_whole(&p, "saves:3");
    // In the middle of the second output of the next build: its temporary file is written,
    // not renamed; the first one is in place but not saved in the manifest.
    assert_code(&build_stopped(&p, "mid-write:2"), stopped);
    assert_eq!(p.outputs("tmp").len(), 1, "{:?}", p.outputs("tmp"));
    assert_eq!(p.outputs("glb").len(), 4);
    assert_eq!(recorded(&p).len(), 3);
    assert_whole(&p, "mid-write:2");
    assert_repaired(&p, total);
    // A hook that does not parse is a usage error.
    let o = build_stopped(&p, "after:lunch");
    assert_code(&o, 2);
    assert!(text(&o).1.contains("BVH2GLTF_TEST_STOP"), "{}", text(&o).1);
}

/// Kills a build (SIGKILL: no cleanup at all) at `rounds` pseudo-random moments in its first
/// `span`, then repairs. Whenever each kill lands (even after the build ended), every output is
/// whole and the next build repairs everything: a property, with no assertion on the timing.
fn killed_at_random(p: &Project, total: usize, rounds: usize, span: Duration, seed: u64) {
    let mut rng = util::rng::Rng::new(seed);
    for round in 0..rounds {
        let at = Duration::from_millis(rng.below(span.as_millis() as usize) as u64);
        let start = std::time::Instant::now();
        let mut child = util::bin()
            .args(["build", "--jobs", "1", "--quiet"])
            .current_dir(p.root())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Polled without sleeping, so the kill lands close to its moment.
        while start.elapsed() < at && child.try_wait().unwrap().is_none() {
            std::thread::yield_now();
        }
        let _ = child.kill();
        child.wait().unwrap();
        let when = format!("round {round}, killed at {at:?}");
        eprintln!(
            "{when}: {} of {total} outputs, {} listed, {} temporary files",
            p.outputs("glb").len(),
            recorded(p).len(),
            p.outputs("tmp").len()
        );
        assert_whole(p, &when);
    }
    assert_repaired(p, total);
}

#[test]
fn builds_killed_at_random_moments_leave_only_whole_outputs() {
    let p = Project::new();
    let total = samples_tree(&p, 100);
    killed_at_random(
        &p,
        total,
        8,
        Duration::from_millis(1500),
        0x9e37_79b9_7f4a_7c15,
    );
}

#[test]
#[ignore = "needs ../shared"]
fn interrupted_builds_of_large_corpus_files_leave_only_whole_outputs() {
    let p = Project::new();
    let total = large_tree(&p);
    killed_at_random(&p, total, 8, Duration::from_secs(20), 0x2545_f491_4f6c_dd1d);
}

#[test]
fn outputs_cannot_escape_the_output_root() {
    let p = tree();
    std::fs::create_dir_all(p.path("out")).unwrap();
    std::fs::create_dir_all(p.path("elsewhere")).unwrap();
    #[cfg(unix)]
    {
        // out/a is a symbolic link to a folder outside: in/a/* must not be written through it.
        std::os::unix::fs::symlink(p.path("elsewhere"), p.path("out/a")).unwrap();
        let o = p.run(&["build"]);
        assert_code(&o, 1);
        let (_, err) = text(&o);
        assert!(err.contains("would leave the output root"), "{err}");
        assert_eq!(std::fs::read_dir(p.path("elsewhere")).unwrap().count(), 0);
        assert!(loads(&p.path("out/walk.glb")));
        std::fs::remove_file(p.path("out/a")).unwrap();
    }
    assert_code(&p.run(&["build"]), 0);
    // A tampered manifest cannot make stale-output removal delete files outside.
    p.write("victim.glb", b"keep me");
    p.write("elsewhere/victim.glb", b"keep me");
    let manifest = p.path("out/.bvh2gltf-manifest.json");
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    let template = m["entries"]["walk.glb"].clone();
    for bad in ["../victim.glb", "a/../../victim.glb", "/tmp/victim.glb"] {
        let mut e = template.clone();
        e["input"] = serde_json::json!("in/gone.bvh");
        e["files"] = serde_json::json!({ bad: "0" });
        m["entries"][bad] = e;
    }
    std::fs::write(&manifest, serde_json::to_vec(&m).unwrap()).unwrap();
    let o = p.run(&["build"]);
    let (_, err) = text(&o);
    assert!(err.contains("not a plain relative path"), "{err}");
    // The summary says why they were kept: not --keep-stale, which was not given.
    assert!(
        err.contains("; kept 3 stale (could not remove them: see the warnings above)")
            && !err.contains("--keep-stale"),
        "{err}"
    );
    assert_eq!(std::fs::read(p.path("victim.glb")).unwrap(), b"keep me");
    assert_eq!(
        std::fs::read(p.path("elsewhere/victim.glb")).unwrap(),
        b"keep me"
    );
}

#[test]
fn stale_outputs_are_removed_or_kept_with_keep_stale() {
    let p = tree();
    assert_code(&p.run(&["build"]), 0);
    std::fs::remove_file(p.path("in/a/b/jump.bvh")).unwrap();
    let o = p.run(&["build", "--keep-stale"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert!(
        err.contains(
            "stale out/a/b/jump.glb (its input in/a/b/jump.bvh is gone; kept by --keep-stale)"
        ),
        "{err}"
    );
    assert!(p.path("out/a/b/jump.glb").is_file());
    // check warns about it but does not fail.
    let o = p.run(&["check"]);
    assert_code(&o, 0);
    assert!(
        text(&o).1.contains("stale output out/a/b/jump.glb"),
        "{:?}",
        text(&o)
    );
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert!(
        err.contains("removed out/a/b/jump.glb (its input in/a/b/jump.bvh is gone)"),
        "{err}"
    );
    assert!(
        !p.path("out/a/b").exists(),
        "the emptied folder is removed too"
    );
    assert_eq!(p.outputs("glb"), ["a/wave.glb", "walk.glb"]);
    // Files the pipeline did not write are never touched.
    p.write("out/readme.txt", b"mine");
    let _ = p.run(&["build"]);
    assert!(p.path("out/readme.txt").is_file());
}

#[test]
fn inputs_that_clash_keep_the_output_they_had() {
    let p = Project::new();
    p.sample("walk", "in/walk.bvh");
    p.sample("wave", "in/other.bvh");
    assert_code(&p.run(&["build"]), 0);
    let before = std::fs::read(p.path("out/walk.glb")).unwrap();
    // A second input for the same output: both fail, and the output stays (its input exists).
    p.sample("jump", "in/walk.BVH");
    let o = p.run(&["build"]);
    assert_code(&o, 1);
    let (_, err) = text(&o);
    for name in ["in/walk.bvh", "in/walk.BVH"] {
        assert!(
            err.contains(&format!(
                "FAILED {name}: 2 inputs would write the same output `walk.glb`"
            )),
            "{err}"
        );
    }
    assert!(!err.contains("removed"), "{err}");
    assert!(
        err.contains("built 0, up to date 1, failed 2 of 3 inputs"),
        "{err}"
    );
    assert_eq!(std::fs::read(p.path("out/walk.glb")).unwrap(), before);
    // check fails both, and does not call the output stale either.
    let o = p.run(&["check", "--json", "check.json"]);
    assert_code(&o, 1);
    assert!(!text(&o).1.contains("stale"), "{:?}", text(&o));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p.path("check.json")).unwrap()).unwrap();
    assert_eq!(json["stale"], serde_json::json!([]));
    assert_eq!(json["failed"], 2);
    // With the second one gone, the first one's output is up to date again.
    std::fs::remove_file(p.path("in/walk.BVH")).unwrap();
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    assert!(
        text(&o)
            .1
            .contains("nothing to do: 2 of 2 outputs up to date"),
        "{:?}",
        text(&o)
    );
    assert_code(&p.run(&["check"]), 0);
}

#[test]
fn a_build_where_nothing_converts_sums_zero_seconds() {
    let p = Project::new();
    p.write("in/broken.bvh", &broken());
    let o = p.run(&["build"]);
    assert_code(&o, 1);
    let (_, err) = text(&o);
    assert!(
        err.contains("built 0, up to date 0, failed 1 of 1 inputs"),
        "{err}"
    );
    assert!(err.contains("(sum of per-file times 0.00 s,"), "{err}");
    assert!(!err.contains("-0.00"), "{err}");
}

#[test]
fn only_temporary_files_of_the_pipelines_outputs_are_removed() {
    let p = tree();
    assert_code(&p.run(&["build"]), 0);
    // What a killed run leaves: `.NAME.PID.tmp` beside its outputs and its manifest. The process
    // id cannot be running (Linux's pid_max is at most 2^22).
    let dead = u32::MAX;
    let ours = [
        ".walk.glb",
        "a/.wave.glb",
        "a/b/.jump.glb",
        "..bvh2gltf-manifest.json",
    ];
    // Files of the same form that this pipeline does not write.
    let theirs = [
        ".notes.txt",
        "a/.walk.glb",
        "a/.wave.gltf",
        "elsewhere/.walk.glb",
        "a/b/c/.jump.glb",
    ];
    for f in ours.iter().chain(&theirs) {
        p.write(&format!("out/{f}.{dead}.tmp"), b"partial");
    }
    let o = p.run(&["build", "--verbose"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    for f in ours {
        assert!(
            !p.path(&format!("out/{f}.{dead}.tmp")).exists(),
            "{f}: {err}"
        );
    }
    assert_eq!(
        err.matches("(left by an interrupted run)").count(),
        ours.len(),
        "{err}"
    );
    for f in theirs {
        assert!(
            p.path(&format!("out/{f}.{dead}.tmp")).is_file(),
            "{f}: {err}"
        );
    }
}

#[test]
fn an_output_root_that_is_or_holds_an_input_root_is_a_config_error() {
    let p = tree();
    // What a build over the whole project folder would have found and deleted.
    p.write(&format!("target/.x.glb.{}.tmp", u32::MAX), b"not ours");
    let cases = [
        (
            "[input]\nroots = [\"in\"]\n\n[output]\nroot = \".\"\n",
            "pipeline.toml:5:",
            "[output] root: `.` contains the input root `in`",
        ),
        (
            "[input]\nroots = [\"in\"]\n\n[output]\nroot = \"in\"\n",
            "pipeline.toml:5:",
            "[output] root: `in` is the input root `in`",
        ),
        (
            "[output]\nroot = \"./\"\n",
            "pipeline.toml:2:",
            "[output] root: `./` is the input root `.`",
        ),
        (
            "[input]\nroots = [\"in/a\"]\n\n[output]\nroot = \"in/x/..\"\n",
            "pipeline.toml:5:",
            "[output] root: `in/x/..` contains the input root `in/a`",
        ),
        // The default output root `out`, holding the input root: the line of the root.
        (
            "[input]\nroots = [\"out/in\"]\n",
            "pipeline.toml:2:",
            "[output] root: `out` (the default) contains the input root `out/in`",
        ),
    ];
    std::fs::create_dir_all(p.path("out/in")).unwrap();
    for (config, at, what) in cases {
        p.config(config);
        for cmd in ["build", "check", "watch"] {
            let o = p.run(&[cmd]);
            assert_code(&o, 2);
            let (_, err) = text(&o);
            assert!(err.contains(at) && err.contains(what), "{cmd}: {err}");
        }
    }
    assert!(p.path(&format!("target/.x.glb.{}.tmp", u32::MAX)).is_file());
    assert_eq!(
        std::fs::read_dir(p.path("out")).unwrap().count(),
        1,
        "only out/in"
    );
    // One inside an input root is fine: the search skips it, so outputs are never inputs.
    p.config("[input]\nroots = [\"in\"]\ninclude = [\"*\"]\n\n[output]\nroot = \"in/out\"\n");
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    assert!(
        text(&o).1.contains("failed 0 of 3 inputs"),
        "{:?}",
        text(&o)
    );
    assert!(loads(&p.path("in/out/a/wave.glb")));
    let o = p.run(&["build"]);
    assert!(
        text(&o)
            .1
            .contains("nothing to do: 3 of 3 outputs up to date"),
        "{:?}",
        text(&o)
    );
}

#[test]
fn config_errors_exit_2_naming_the_key_and_line() {
    let p = tree();
    let cases = [
        (
            format!(
                "{}\n[convert]\nkeys = \"all\"\nthreshhold = 30\n",
                project::CONFIG
            ),
            "pipeline.toml:9:",
            "[convert] threshhold: unknown key `threshhold`",
        ),
        (
            format!("{}\n[convert]\nthreshold = -1\n", project::CONFIG),
            "pipeline.toml:8:",
            "[convert] threshold: must be a number >= 0",
        ),
        (
            format!("{}\n[convert]\ntolerance = \"5 parsecs\"\n", project::CONFIG),
            "pipeline.toml:8:",
            "[convert] tolerance: tolerance `5 parsecs` is not a positive share of the skeleton height (0.1%)",
        ),
        (
            format!("{}\n[check]\nmax_error_pct = \"small\"\n", project::CONFIG),
            "pipeline.toml:8:",
            "[check] max_error_pct",
        ),
        (
            format!(
                "{}\n[[rule]]\nglob = \"a/**\"\nup = \"x\"\n",
                project::CONFIG
            ),
            "pipeline.toml:9:",
            "[[rule]] up: unknown variant `x`",
        ),
    ];
    for (config, at, what) in &cases {
        p.config(config);
        for cmd in ["build", "check", "watch"] {
            let o = p.run(&[cmd]);
            assert_code(&o, 2);
            let (_, err) = text(&o);
            assert!(err.contains(at) && err.contains(what), "{cmd}: {err}");
        }
    }
    assert!(
        !p.path("out").exists(),
        "nothing is built from a bad configuration"
    );
    // A --config that does not exist is an error too (not the defaults).
    let o = p.run(&["build", "--config", "nope.toml"]);
    assert_code(&o, 2);
    assert!(text(&o).1.contains("nope.toml"));
    // Usage errors.
    assert_code(&p.run(&["build", "--jobs", "0"]), 2);
    assert_code(&p.run(&["build", "--quiet", "--verbose"]), 2);
}

#[test]
fn a_missing_config_means_the_defaults_said_once() {
    let p = tree();
    std::fs::remove_file(p.path("pipeline.toml")).unwrap();
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert_eq!(err.matches("built-in defaults").count(), 1, "{err}");
    assert!(err.contains("no pipeline.toml here"), "{err}");
    // Every *.bvh below the current folder, mirrored into out/.
    assert_eq!(
        p.outputs("glb"),
        ["in/a/b/jump.glb", "in/a/wave.glb", "in/walk.glb"]
    );
    let o = p.run(&["check"]);
    assert_code(&o, 0);
    assert_eq!(text(&o).1.matches("built-in defaults").count(), 1);
}

#[test]
fn check_passes_on_a_fresh_build_with_junit_and_json() {
    let p = tree();
    p.config(&format!(
        "{}\n[check]\nmax_error_pct = 10\nmax_error_cm = 20\nmin_removed_pct = 40\nmax_bytes_per_second = 12000\n",
        project::CONFIG
    ));
    let o = p.run(&["check"]);
    assert_code(&o, 1);
    assert!(text(&o).0.contains("not built yet"), "{:?}", text(&o));
    assert_code(&p.run(&["build"]), 0);
    let o = p.run(&[
        "check",
        "--junit",
        "out/check.xml",
        "--json",
        "out/check.json",
    ]);
    assert_code(&o, 0);
    let (out, _) = text(&o);
    assert_eq!(
        out.matches("\nok   ").count() + usize::from(out.starts_with("ok   ")),
        3,
        "{out}"
    );
    assert!(
        out.contains("check: 3 passed, 0 failed of 3 assets"),
        "{out}"
    );

    let xml = std::fs::read_to_string(p.path("out/check.xml")).unwrap();
    let doc = roxmltree::Document::parse(&xml).expect("JUnit parses as XML");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "testsuites");
    assert_eq!(root.attribute("tests"), Some("3"));
    assert_eq!(root.attribute("failures"), Some("0"));
    let suites: Vec<_> = root
        .children()
        .filter(|n| n.has_tag_name("testsuite"))
        .collect();
    assert_eq!(suites.len(), 1);
    let cases: Vec<_> = suites[0]
        .children()
        .filter(|n| n.has_tag_name("testcase"))
        .collect();
    assert_eq!(cases.len(), 3, "one testcase per asset");
    let names: Vec<(&str, &str)> = cases
        .iter()
        .map(|c| {
            (
                c.attribute("classname").unwrap(),
                c.attribute("name").unwrap(),
            )
        })
        .collect();
    assert_eq!(
        names,
        [
            ("in.a.b", "jump.bvh"),
            ("in.a", "wave.bvh"),
            ("in", "walk.bvh")
        ]
    );
    assert!(cases.iter().all(|c| c.attribute("time").is_some()));
    assert!(!xml.contains("<failure"));

    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p.path("out/check.json")).unwrap()).unwrap();
    assert_eq!(json["passed"], 3);
    assert_eq!(json["failed"], 0);
    assert_eq!(json["budgets"]["min_removed_pct"], 40.0);
    let assets = json["assets"].as_array().unwrap();
    assert_eq!(assets.len(), 3);
    for a in assets {
        assert_eq!(a["pass"], true);
        assert_eq!(a["reasons"], serde_json::json!([]));
        // Every figure of the conversion report, and the re-measured ones.
        for key in [
            "input",
            "output",
            "format",
            "joints",
            "end_sites",
            "frames",
            "kept_frames",
            "removed_pct",
            "fps",
            "duration",
            "keys",
            "detector",
            "threshold_deg",
            "space",
            "effectors",
            "ik_targets",
            "height",
            "scale",
            "scale_reason",
            "up",
            "bytes",
            "seconds",
            "error",
            "warnings",
        ] {
            assert!(a["report"].get(key).is_some(), "report.{key} in {a}");
        }
        let m = &a["measured"];
        for key in [
            "frames",
            "kept_frames",
            "removed_pct",
            "duration",
            "bytes",
            "bytes_per_second",
        ] {
            assert!(m[key].is_number(), "measured.{key} in {a}");
        }
        // Measured on the file: the same figures the build recorded.
        assert_eq!(m["kept_frames"], a["report"]["kept_frames"]);
        assert_eq!(m["bytes"], a["report"]["bytes"]);
        assert_eq!(m["error"]["sampler"], a["report"]["error"]["sampler"]);
    }
    // --json - puts only the JSON on stdout.
    let o = p.run(&["check", "--json", "-"]);
    assert_code(&o, 0);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is JSON");
    assert_eq!(v["assets"].as_array().unwrap().len(), 3);
}

#[test]
fn check_fails_clearly_after_an_input_changes() {
    let p = tree();
    assert_code(&p.run(&["build"]), 0);
    p.sample("wave", "in/walk.bvh");
    let o = p.run(&["check", "--junit", "check.xml"]);
    assert_code(&o, 1);
    let (out, _) = text(&o);
    assert!(
        out.contains(
            "FAIL in/walk.bvh -> out/walk.glb: out of date: input changed; run `bvh2gltf build`"
        ),
        "{out}"
    );
    assert!(
        out.contains("check: 2 passed, 1 failed of 3 assets"),
        "{out}"
    );
    let xml = std::fs::read_to_string(p.path("check.xml")).unwrap();
    let doc = roxmltree::Document::parse(&xml).unwrap();
    let failures: Vec<_> = doc
        .descendants()
        .filter(|n| n.has_tag_name("failure"))
        .collect();
    assert_eq!(failures.len(), 1);
    assert!(failures[0]
        .attribute("message")
        .unwrap()
        .contains("out of date"));
    assert_eq!(
        failures[0].parent().unwrap().attribute("name"),
        Some("walk.bvh")
    );
    // A damaged output: modified, and not valid glTF.
    assert_code(&p.run(&["build"]), 0);
    let glb = std::fs::read(p.path("out/a/wave.glb")).unwrap();
    std::fs::write(p.path("out/a/wave.glb"), &glb[..glb.len() / 2]).unwrap();
    let o = p.run(&["check"]);
    assert_code(&o, 1);
    let (out, _) = text(&o);
    assert!(
        out.contains("output a/wave.glb was modified") && out.contains("invalid output"),
        "{out}"
    );
}

#[test]
fn check_fails_clearly_when_a_budget_is_tightened() {
    let p = tree();
    assert_code(&p.run(&["build"]), 0);
    assert_code(&p.run(&["check"]), 0);
    let budgets = [
        ("max_error_pct = 0.001", "exceeds max_error_pct = 0.001"),
        ("max_error_cm = 0.01", "exceeds max_error_cm = 0.01"),
        ("min_removed_pct = 99", "is below min_removed_pct = 99"),
        (
            "max_bytes_per_second = 100",
            "exceeds max_bytes_per_second = 100",
        ),
    ];
    for (budget, message) in budgets {
        p.config(&format!("{}\n[check]\n{budget}\n", project::CONFIG));
        // Budgets are not conversion settings: the outputs stay up to date.
        let (_, err) = text(&p.run(&["build"]));
        assert!(err.contains("nothing to do"), "{err}");
        let o = p.run(&["check", "--json", "check.json"]);
        assert_code(&o, 1);
        let (out, _) = text(&o);
        assert_eq!(out.matches(message).count(), 3, "{budget}: {out}");
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(p.path("check.json")).unwrap()).unwrap();
        assert_eq!(json["failed"], 3);
        assert!(json["assets"][0]["reasons"][0]
            .as_str()
            .unwrap()
            .contains(message));
        assert_eq!(json["assets"][0]["pass"], false);
    }
}

#[test]
fn the_repository_pipeline_builds_the_samples() {
    // pipeline.toml at the repository root is the working example; build it into a temp copy.
    let p = Project::new();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = std::fs::read_to_string(repo.join("pipeline.toml")).unwrap();
    p.config(&config);
    for s in util::samples() {
        let name = s.file_name().unwrap().to_string_lossy().into_owned();
        p.write(&format!("samples/{name}"), &std::fs::read(&s).unwrap());
    }
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    assert_eq!(p.outputs("glb").len(), util::samples().len());
    let o = p.run(&["check"]);
    assert_code(&o, 0);
    // The rule for Z-up files applies to zup_walk only.
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p.path("out/.bvh2gltf-manifest.json")).unwrap())
            .unwrap();
    assert_eq!(m["entries"]["zup_walk.glb"]["report"]["up"], "z");
    assert_eq!(m["entries"]["walk.glb"]["report"]["up"], "y");
    // Its commented [[bundle]] example, uncommented, works as it says: the three clips in one
    // file, in the order listed, and no output of their own.
    let start = config
        .find("# [[bundle]]")
        .expect("a commented [[bundle]] example");
    let end = start + config[start..].find("\n\n").unwrap();
    let example: String = config[start..end]
        .lines()
        .map(|l| l.strip_prefix("# ").unwrap_or(l))
        .collect::<Vec<_>>()
        .join("\n");
    p.config(&format!("{}{example}{}", &config[..start], &config[end..]));
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    assert_eq!(
        p.outputs("glb"),
        ["characters/hero.glb", "mixed_channels.glb", "zup_walk.glb"]
    );
    let doc =
        gltf::Gltf::from_slice(&std::fs::read(p.path("out/characters/hero.glb")).unwrap()).unwrap();
    let names: Vec<&str> = doc.animations().map(|a| a.name().unwrap_or("")).collect();
    assert_eq!(names, ["walk", "jump", "wave"]);
    assert_code(&p.run(&["check"]), 0);
}

/// A bounded asset carries its contract: `check` fails one whose file plays back with more error
/// than the tolerance it was built for, even when the manifest vouches for the bytes (here a
/// feature-key file slipped in under the bounded asset's name, with its hash recorded).
#[test]
fn check_fails_a_bounded_asset_over_its_own_tolerance() {
    let p = tree();
    p.config(&format!(
        "{}\n[convert]\nkeys = \"bounded\"\ntolerance = \"0.5%\"\ncompress = \"meshopt\"\n",
        project::CONFIG
    ));
    assert_code(&p.run(&["build"]), 0);
    assert_code(&p.run(&["check"]), 0);
    let out = p.path("out/walk.glb");
    let o = util::bin()
        .args([
            "convert",
            "in/walk.bvh",
            "-o",
            "features.glb",
            "--keys",
            "features",
        ])
        .current_dir(p.root())
        .output()
        .unwrap();
    assert!(o.status.success());
    let bytes = std::fs::read(p.path("features.glb")).unwrap();
    std::fs::write(&out, &bytes).unwrap();
    let manifest = p.path("out/.bvh2gltf-manifest.json");
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    m["entries"]["walk.glb"]["files"]["walk.glb"] =
        bvh2gltf_pipeline::manifest::sha256(&bytes).into();
    std::fs::write(&manifest, serde_json::to_vec(&m).unwrap()).unwrap();
    let o = p.run(&["check"]);
    assert_code(&o, 1);
    let (stdout, _) = text(&o);
    let line = stdout
        .lines()
        .find(|l| l.contains("in/walk.bvh"))
        .unwrap_or_default();
    assert!(
        line.starts_with("FAIL") && line.contains("exceeds its tolerance 0.5%"),
        "{stdout}"
    );
    assert!(!line.contains("out of date"), "{line}");
    // The other bounded, compressed assets still pass.
    assert!(
        stdout.contains("ok   in/a/wave.bvh") && stdout.contains("ok   in/a/b/jump.bvh"),
        "{stdout}"
    );
}

/// A glob the regex engine cannot compile (nested 150 deep, or 100,000 `*`) is a configuration
/// error at its line (exit 2), in `[input]` and in `[[rule]]` alike; it used to panic (exit 101).
#[test]
fn globs_that_cannot_be_compiled_are_configuration_errors() {
    let p = tree();
    let nested = format!("{}b{}", "{a,".repeat(150), "}".repeat(150));
    let stars = format!("{}.bvh", "*".repeat(100_000));
    for (extra, line) in [
        (format!("include = [\"{nested}\"]\n"), 3),
        (format!("exclude = [\"*.txt\", \"{stars}\"]\n"), 3),
        (format!("\n[[rule]]\nglob = \"{stars}\"\nup = \"z\"\n"), 8),
    ] {
        let config = if extra.contains("[[rule]]") {
            format!("{}{extra}", project::CONFIG)
        } else {
            project::CONFIG.replace("roots = [\"in\"]\n", &format!("roots = [\"in\"]\n{extra}"))
        };
        p.config(&config);
        for cmd in ["build", "check"] {
            let o = p.run(&[cmd]);
            assert_code(&o, 2);
            let (_, err) = text(&o);
            assert!(
                err.contains(&format!("pipeline.toml:{line}:"))
                    && err.contains("cannot be compiled"),
                "{cmd}: {}",
                &err[..err.len().min(2000)]
            );
            assert!(
                err.len() < 2000,
                "the glob is echoed cut: {} bytes",
                err.len()
            );
        }
    }
}

/// A file whose name is not UTF-8 is no concern of the pipeline unless it would be an input:
/// `build` and `check` pass beside it; an input with such a name fails alone, for its name.
#[cfg(unix)]
#[test]
fn files_with_non_utf8_names_fail_only_when_they_are_inputs() {
    use std::os::unix::ffi::OsStrExt;
    let p = tree();
    let odd = |name: &[u8]| p.path("in/a").join(std::ffi::OsStr::from_bytes(name));
    std::fs::write(odd(b"readme\xfe.txt"), b"notes").unwrap();
    std::fs::create_dir_all(odd(b"folder\xff")).unwrap();
    std::fs::write(odd(b"folder\xff/notes.txt"), b"notes").unwrap();
    for config in [
        project::CONFIG.to_string(),
        project::CONFIG.replace(
            "roots = [\"in\"]\n",
            "roots = [\"in\"]\nexclude = [\"*.txt\"]\n",
        ),
    ] {
        p.config(&config);
        let o = p.run(&["build"]);
        assert_code(&o, 0);
        assert_code(&p.run(&["check"]), 0);
    }
    // An input with such a name fails, and only it.
    std::fs::write(odd(b"walk\xfe.bvh"), sample("walk")).unwrap();
    let o = p.run(&["build"]);
    assert_code(&o, 1);
    let (_, err) = text(&o);
    assert!(
        err.contains("failed 1 of 4 inputs") && err.contains("is not valid UTF-8; rename it"),
        "{err}"
    );
    assert_eq!(err.matches("not valid UTF-8").count(), 2, "{err}");
}

/// A control character in a file name (a newline, an escape sequence) is printed escaped, so
/// every log line stays one line; a 1 MB value in the configuration is echoed cut, once.
#[cfg(unix)]
#[test]
fn printed_paths_and_values_are_escaped_and_cut() {
    let p = Project::new();
    p.sample("walk", "in/new\nline\u{1b}[31m.bvh");
    let o = p.run(&["build"]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert!(
        err.contains("built in/new\\nline\\u{1b}[31m.bvh -> out/new\\nline\\u{1b}[31m.glb"),
        "{err}"
    );
    assert!(!err.contains('\u{1b}'), "{err:?}");
    let o = p.run(&["check"]);
    assert_code(&o, 0);
    let (out, _) = text(&o);
    assert!(out.contains("ok   in/new\\nline\\u{1b}[31m.bvh"), "{out}");
    // `convert` prints its report line the same way.
    let o = p.run(&[
        "convert",
        "in/new\nline\u{1b}[31m.bvh",
        "-o",
        "one\nfile.glb",
    ]);
    assert_code(&o, 0);
    let (_, err) = text(&o);
    assert_eq!(err.lines().count(), 1, "{err:?}");
    assert!(!err.contains('\u{1b}'), "{err:?}");
    let long = "x".repeat(1 << 20);
    for config in [
        format!("[input]\nroots = [\"{long}\"]\n"),
        format!("[convert]\nscale = \"{long}\"\n"),
    ] {
        p.config(&config);
        let o = p.run(&["build"]);
        assert_code(&o, 2);
        let (_, err) = text(&o);
        assert!(err.len() < 1500, "{} bytes: {}", err.len(), &err[..1500]);
        assert!(err.contains("xxx… (1048576 characters)"), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

/// Holds the lock of `out/` in this process, as another bvh2gltf would.
fn hold_lock(p: &Project) -> bvh2gltf_pipeline::lock::OutputLock {
    std::fs::create_dir_all(p.path("out")).unwrap();
    bvh2gltf_pipeline::lock::OutputLock::try_acquire(&p.path("out"))
        .unwrap()
        .expect("the lock is free")
}

/// A second process on one output root waits for the first, saying so, or with `--no-wait`
/// fails with exit 2; the lock is released however a build ends.
#[test]
fn a_second_build_on_one_output_root_waits_or_fails_with_no_wait() {
    let p = tree();
    let lock = hold_lock(&p);
    let o = p.run(&["build", "--no-wait"]);
    assert_code(&o, 2);
    let (_, err) = text(&o);
    assert!(
        err.contains("another bvh2gltf is working on the output root"),
        "{err}"
    );
    assert!(p.outputs("glb").is_empty());
    let log = p.path("build.log");
    let mut child = util::bin()
        .args(["build"])
        .current_dir(p.root())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let said = project::wait_for(Duration::from_secs(20), || {
        std::fs::read_to_string(&log).is_ok_and(|l| l.contains("waiting for another bvh2gltf"))
    });
    assert!(
        said,
        "{}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    assert!(child.try_wait().unwrap().is_none(), "it waits");
    assert!(
        p.outputs("glb").is_empty(),
        "nothing is written while it waits"
    );
    drop(lock);
    assert!(child.wait().unwrap().success());
    assert_eq!(p.outputs("glb").len(), 3);
    // A build stopped half-way (no cleanup) does not leave the root locked.
    p.sample("walk", "in/new.bvh");
    assert_code(
        &build_stopped(&p, "outputs:1"),
        bvh2gltf_pipeline::build::TEST_STOP_EXIT,
    );
    assert_code(&p.run(&["build", "--no-wait"]), 0);
}

/// A long clip: the walk's motion repeated to 5400 frames (a large input next to the samples).
pub(crate) fn big_clip() -> Vec<u8> {
    let walk = String::from_utf8(sample("walk")).unwrap();
    let (head, motion) = walk.split_once("MOTION").unwrap();
    let mut lines = motion.lines().filter(|l| !l.trim().is_empty());
    lines.next(); // Frames: 90
    let frame_time = lines.next().unwrap().to_string();
    let frames: Vec<&str> = lines.collect();
    let n = frames.len() * 60;
    format!(
        "{head}MOTION\nFrames: {n}\n{frame_time}\n{}\n",
        frames
            .iter()
            .cycle()
            .take(n)
            .copied()
            .collect::<Vec<_>>()
            .join("\n")
    )
    .into_bytes()
}

/// Starts `build --force --jobs 1` and returns once it has converted its first file (so it has
/// found its inputs and holds the lock); its log goes to `log`.
pub(crate) fn forced_build_under_way(p: &Project, log: &Path) -> std::process::Child {
    let child = util::bin()
        .args(["build", "--force", "--jobs", "1"])
        .current_dir(p.root())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap();
    let started = project::wait_for(Duration::from_secs(60), || {
        std::fs::read_to_string(log)
            .is_ok_and(|l| l.contains("\nbuilt ") || l.starts_with("built "))
    });
    assert!(
        started,
        "{}",
        std::fs::read_to_string(log).unwrap_or_default()
    );
    child
}

/// Writes an input whole (renamed into place), so a build never reads half of it.
pub(crate) fn put(p: &Project, rel: &str, bytes: &[u8]) {
    let part = format!("{rel}.part");
    let (dir, name) = part.rsplit_once('/').unwrap();
    let hidden = format!("{dir}/.{name}");
    p.write(&hidden, bytes);
    std::fs::rename(p.path(&hidden), p.path(rel)).unwrap();
}

/// Two builds at once on one output root (a `--force` of many inputs and large ones, and one
/// that converts a new file) end with a manifest that lists every output there is; one more
/// build is a no-op. Without the lock, the last save won and the new output became an orphan.
#[test]
fn concurrent_builds_lose_no_manifest_entries() {
    let p = Project::new();
    let mut total = samples_tree(&p, 60);
    let big = big_clip();
    for k in 0..3 {
        p.write(&format!("in/big/big_{k}.bvh"), &big);
        total += 1;
    }
    assert_code(&p.run(&["build"]), 0);
    for round in 0..2 {
        let log = p.path("force.log");
        let force = forced_build_under_way(&p, &log);
        put(&p, &format!("in/new_{round}.bvh"), &sample("wave"));
        let o = p.run(&["build", "--jobs", "1"]);
        let force = force.wait_with_output().unwrap();
        assert!(
            force.status.success(),
            "{}",
            std::fs::read_to_string(&log).unwrap()
        );
        assert_code(&o, 0);
        let on_disk: Vec<String> = p.outputs("glb");
        let listed: Vec<String> = recorded(&p).into_keys().collect();
        assert_eq!(on_disk.len(), total + round + 1);
        let unlisted: Vec<&String> = on_disk.iter().filter(|f| !listed.contains(f)).collect();
        assert!(
            unlisted.is_empty() && listed.len() == on_disk.len(),
            "round {round}: outputs the manifest does not list: {unlisted:?}"
        );
        let (_, err) = text(&p.run(&["build"]));
        assert!(err.contains("nothing to do"), "round {round}: {err}");
    }
}

/// A `.gltf` + `.bin` pair is replaced so that a reader never sees a new `.gltf` with an old
/// `.bin`: the `.bin` is named after its content and written first, the `.gltf` replaces the
/// old one in one rename, then the old `.bin` is removed. A build stopped between the two (the
/// new `.bin` in place, the new `.gltf` not yet renamed) leaves the old pair whole.
#[test]
fn gltf_pairs_are_replaced_whole() {
    let p = Project::new();
    p.config(&project::CONFIG.replace("root = \"out\"", "root = \"out\"\nformat = \"gltf\""));
    p.sample("walk", "in/clip.bvh");
    assert_code(&p.run(&["build"]), 0);
    let first = p.outputs("bin");
    assert_eq!(first.len(), 1);
    let seconds = |frames: usize| (frames - 1) as f64 / 30.0;
    let length = || project::duration(&p.path("out/clip.gltf")).unwrap_or(-1.0);
    assert!((length() - seconds(90)).abs() < 1e-3, "{}", length());
    p.sample("jump", "in/clip.bvh");
    assert_code(
        &build_stopped(&p, "mid-write:2"),
        bvh2gltf_pipeline::build::TEST_STOP_EXIT,
    );
    assert_eq!(p.outputs("bin").len(), 2, "the new .bin beside the old one");
    assert!(
        (length() - seconds(90)).abs() < 1e-3,
        "the old pair: {}",
        length()
    );
    // The next build completes the replacement: the new pair, the old .bin and the temporary
    // file gone.
    assert_code(&p.run(&["build"]), 0);
    let second = p.outputs("bin");
    assert_eq!(second.len(), 1);
    assert_ne!(second, first);
    assert!(
        (length() - seconds(60)).abs() < 1e-3,
        "the new pair: {}",
        length()
    );
    assert!(p.outputs("tmp").is_empty(), "{:?}", p.outputs("tmp"));
    assert_eq!(recorded(&p).len(), 2);
    assert_code(&p.run(&["check"]), 0);
    let (_, err) = text(&p.run(&["build"]));
    assert!(err.contains("nothing to do"), "{err}");
}

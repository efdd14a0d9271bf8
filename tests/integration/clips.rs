//! Source conventions and clip controls through the real binary and the pipeline: the flags and
//! pipeline.toml keys, their usage errors, and `check` agreeing with `build` on every clip.

use crate::util::bin;
use crate::util::project::{sample, text, Project};

/// `samples/walk.bvh` as iClone writes position channels: the hips OFFSET holds the standing
/// height (88) and the Yposition channel only the motion around it.
fn iclone_walk() -> Vec<u8> {
    let walk = String::from_utf8(sample("walk")).unwrap();
    let mut out = Vec::new();
    let mut motion = false;
    let mut offset_done = false;
    for (i, line) in walk.lines().enumerate() {
        let line = if i == 3 {
            offset_done = true;
            "\tOFFSET 0.0000 88.0000 0.0000".to_string()
        } else if motion && line.split_whitespace().count() > 3 {
            let mut v: Vec<String> = line.split_whitespace().map(str::to_string).collect();
            let y: f64 = v[1].parse().unwrap();
            v[1] = format!("{:.4}", y - 88.0);
            v.join(" ")
        } else {
            line.to_string()
        };
        motion |= line.starts_with("Frame Time");
        out.push(line);
    }
    assert!(offset_done && motion);
    (out.join("\n") + "\n").into_bytes()
}

/// A tiny skeleton (30 units, no head or feet by name): no unit fits it.
const TINY: &str = "HIERARCHY\nROOT Pelvis\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Chest\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 20 0\n  }\n }\n}\nMOTION\nFrames: 3\nFrame Time: 0.1\n0 0 0 0 0 0 0 0 0\n1 0 0 0 0 0 10 0 0\n2 0 0 0 0 0 20 0 0\n";

fn json(o: &std::process::Output) -> serde_json::Value {
    assert_eq!(o.status.code(), Some(0), "{:?}", text(o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn convert_takes_the_clip_flags_and_reports_what_it_made() {
    let p = Project::new();
    p.write("in/ic.bvh", &iclone_walk());
    let o = p.run(&[
        "convert",
        "in/ic.bvh",
        "-o",
        "out/ic.glb",
        "--report",
        "json",
        "--frames",
        "10..69",
        "--fps",
        "20",
        "--root-motion",
        "extract",
        "--name",
        "Walk",
    ]);
    let r = json(&o);
    assert_eq!(r["positions"], "add", "{r}");
    assert!(r["positions_reason"]
        .as_str()
        .unwrap()
        .contains("under the floor"));
    assert_eq!(r["name"], "Walk");
    assert_eq!(
        r["frames"], 40,
        "60 frames at 30 fps are 59/30 s: 40 frames at 20 fps"
    );
    assert_eq!(r["fps"], 20.0);
    let clip: Vec<&str> = r["clip"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(clip.len(), 3, "{clip:?}");
    assert!(clip[0].starts_with("frames 10..69 of 90"), "{clip:?}");
    assert!(clip[1].starts_with("resampled from 30"), "{clip:?}");
    assert!(clip[2].contains("root_motion"), "{clip:?}");
    assert!(r["error"]["sampler"]["max_pct"].as_f64().unwrap() < 10.0);
    // Forced the other way, the body stands 0.88 m lower: the report says it was given.
    let o = p.run(&[
        "convert",
        "in/ic.bvh",
        "-o",
        "out/r.glb",
        "--report",
        "json",
        "--positions",
        "replace",
    ]);
    assert_eq!(json(&o)["positions_reason"], "given: replace");
}

#[test]
fn clip_flag_mistakes_are_usage_errors() {
    let p = Project::new();
    p.sample("walk", "in/walk.bvh");
    for (args, says) in [
        (
            vec!["--frames", "80..95"],
            "--frames 80..95: the clip has 90 frames (0..89)",
        ),
        (
            vec!["--frames", "9..3"],
            "the last frame is before the first",
        ),
        (vec!["--fps", "0"], "must be a number > 0"),
        (vec!["--positions", "both"], "invalid value 'both'"),
        (vec!["--root-motion", "drop"], "invalid value 'drop'"),
        (vec!["--start", "5"], "keeps no frame"),
    ] {
        let mut a = vec!["convert", "in/walk.bvh", "-o", "out/w.glb"];
        a.extend(args.iter().copied());
        let o = p.run(&a);
        let (_, err) = text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!p.path("out/w.glb").exists());
    }
}

#[test]
fn unknown_units_warn_and_are_not_centimetres() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("tiny.bvh");
    std::fs::write(&f, TINY).unwrap();
    let o = bin()
        .args([
            "convert",
            f.to_str().unwrap(),
            "-o",
            dir.path().join("t.glb").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(err.matches("warning:").count(), 1, "{err}");
    assert!(err.contains("units unknown"), "{err}");
    assert!(
        err.contains(" units) mean") && !err.contains(" cm)"),
        "{err}"
    );
}

#[test]
fn pipeline_clip_settings_build_and_check_agree() {
    let p = Project::new();
    p.write("in/ic.bvh", &iclone_walk());
    p.write("in/tiny.bvh", TINY.as_bytes());
    p.config(&format!(
        "{}\n[convert]\nkeys = \"all\"\n\n[[rule]]\nglob = \"ic.bvh\"\npositions = \"add\"\nroot_motion = \"extract\"\nfps = 15\nframes = \"0..59\"\nname = \"walk_cycle\"\n",
        crate::util::project::CONFIG
    ));
    let o = p.run(&["build"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(
        err.matches("units unknown").count(),
        1,
        "once, for tiny.bvh: {err}"
    );
    let o = p.run(&["check", "--json", "out/check.json"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}\n{err}");
    assert_eq!(err.matches("units unknown").count(), 1, "{err}");
    assert!(out.contains("units),") && out.contains("cm),"), "{out}");
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p.path("out/check.json")).unwrap()).unwrap();
    let ic = j["assets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["input"] == "in/ic.bvh")
        .unwrap();
    assert_eq!(ic["measured"]["frames"], 30, "{ic}");
    assert!(
        ic["measured"]["error"]["sampler"]["max_pct"]
            .as_f64()
            .unwrap()
            < 1e-3,
        "{ic}"
    );
    // The settings are the manifest key: changing one rebuilds only that input.
    p.config(&format!(
        "{}\n[convert]\nkeys = \"all\"\n\n[[rule]]\nglob = \"ic.bvh\"\npositions = \"add\"\nroot_motion = \"in-place\"\nfps = 15\nframes = \"0..59\"\nname = \"walk_cycle\"\n",
        crate::util::project::CONFIG
    ));
    let (_, err) = text(&p.run(&["build"]));
    assert!(err.contains("built 1, up to date 1"), "{err}");
}

#[test]
fn info_warns_about_a_placeholder_frame_time_as_convert_does() {
    let p = Project::new();
    let walk = String::from_utf8(sample("walk")).unwrap();
    let slow = walk.replacen(
        &walk
            .lines()
            .find(|l| l.starts_with("Frame Time:"))
            .unwrap()
            .to_string(),
        "Frame Time: 1.0",
        1,
    );
    p.write("in/slow.bvh", slow.as_bytes());
    let o = p.run(&["info", "in/slow.bvh"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        err.contains("warning") && err.contains("Frame Time 1 s") && err.contains("--source-fps"),
        "{err}"
    );
    // the same words as the conversion report's warning
    let c = p.run(&[
        "convert",
        "in/slow.bvh",
        "-o",
        "out/slow.glb",
        "--report",
        "json",
    ]);
    let report = json(&c);
    let w = report["warnings"][0].as_str().unwrap().to_string();
    let tail = w.split_once("Frame Time").unwrap().1;
    assert!(err.contains(tail), "info: {err}\nconvert: {w}");
    // a real rate: no warning
    p.write("in/walk.bvh", walk.as_bytes());
    let o = p.run(&["info", "in/walk.bvh"]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("Frame Time"));
}

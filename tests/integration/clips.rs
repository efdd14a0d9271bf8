//! Source conventions and clip controls through the real binary and the pipeline: the flags and
//! pipeline.toml keys, their usage errors, and `check` agreeing with `build` on every clip.

use crate::util::bin;
use crate::util::project::{json_lines, sample, text, Project};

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

/// World positions of every node at every frame time of `bvh`, as `rig` plays it.
pub(crate) fn played(
    rig: &bvh2gltf_runtime::Rig,
    frames: usize,
    frame_time: f64,
) -> Vec<Vec<glam::DVec3>> {
    let (mut scratch, mut world) = (Vec::new(), Vec::new());
    (0..frames)
        .map(|i| {
            let t = bvh2gltf_convert::animation::key_time(i, frame_time) as f64;
            rig.world_positions(t, &mut scratch, &mut world);
            world.clone()
        })
        .collect()
}

/// The largest distance (m) between the nodes of clip `clip` of `file` and those of the clip's
/// own file `own`, both played at every frame time of `bvh`.
pub(crate) fn farthest_from_own_file(
    file: &std::path::Path,
    clip: usize,
    own: &std::path::Path,
    bvh: &bvh2gltf_bvh::Bvh,
) -> f64 {
    use bvh2gltf_runtime::Rig;
    let bytes = std::fs::read(file).unwrap();
    let in_file = Rig::from_slice_clip(&bytes, file, clip).unwrap();
    let alone = Rig::load(own).unwrap();
    let (a, b) = (
        played(&in_file, bvh.frames, bvh.frame_time),
        played(&alone, bvh.frames, bvh.frame_time),
    );
    a.iter()
        .zip(&b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (*p - *q).length()))
        .fold(0.0f64, f64::max)
}

#[test]
fn several_clips_go_into_one_file_and_each_plays_as_in_its_own() {
    use bvh2gltf_runtime::Rig;
    let p = Project::new();
    let names = ["walk", "jump", "wave"];
    for n in names {
        p.sample(n, &format!("in/{n}.bvh"));
    }
    let modes: [&[&str]; 3] = [
        &["--keys", "all"],
        &[],
        &["--keys", "bounded", "--tolerance", "0.1%"],
    ];
    for mode in modes {
        let mut args = vec!["convert", "in/walk.bvh", "in/jump.bvh", "in/wave.bvh"];
        args.extend(["-o", "out/hero.glb", "--report", "json"]);
        args.extend(mode);
        let o = p.run(&args);
        assert_eq!(o.status.code(), Some(0), "{mode:?}: {:?}", text(&o));
        let reports = json_lines(&o);
        assert_eq!(reports.len(), 3, "one report per clip");
        let merged = std::fs::read(p.path("out/hero.glb")).unwrap();
        let doc = gltf::Gltf::from_slice(&merged).unwrap();
        assert_eq!(doc.skins().count(), 1);
        let anims: Vec<String> = doc
            .animations()
            .map(|a| a.name().unwrap_or("").to_string())
            .collect();
        assert_eq!(
            anims, names,
            "{mode:?}: one animation per clip, named by stem"
        );
        for (k, n) in names.iter().enumerate() {
            // the clip alone, converted the same way
            let own = format!("sep/{n}.glb");
            let mut one = vec![
                "convert".to_string(),
                format!("in/{n}.bvh"),
                "-o".into(),
                own.clone(),
            ];
            one.extend(mode.iter().map(|s| s.to_string()));
            let one: Vec<&str> = one.iter().map(String::as_str).collect();
            assert_eq!(p.run(&one).status.code(), Some(0));
            let bvh = bvh2gltf_convert::convert::read_bvh(&p.path(&format!("in/{n}.bvh")), false)
                .unwrap();
            let path = p.path("out/hero.glb");
            let in_file = Rig::from_slice_clip(&merged, &path, k).unwrap();
            let worst = farthest_from_own_file(&path, k, &p.path(&own), &bvh);
            // the same float32 values, but a constant the clip kept in a node is a one-key track
            // in the joined file, and the runtime normalizes sampled rotations (not node ones):
            // rounding apart (1e-6 of the 1.7 m height), the clip plays as in its own file
            assert!(
                worst < 1.7e-6,
                "{mode:?} {n}: plays {worst} m away from its own file"
            );
            // and its figures are those of the joined file, against the BVH forward kinematics
            let reference = bvh2gltf_bvh::fk::world_positions(&bvh);
            let height = bvh2gltf_bvh::fk::height(&bvh);
            let scale = reports[k]["scale"].as_f64().unwrap();
            let conv =
                bvh2gltf_convert::units::Conversion::new(scale, bvh2gltf_convert::units::UpAxis::Y);
            let stats =
                bvh2gltf_convert::measure::compare(&bvh, &reference, &in_file, &conv, height)
                    .unwrap();
            let said = reports[k]["error"]["sampler"]["max_pct"].as_f64().unwrap();
            assert!(
                (stats.max_pct - said).abs() < 1e-9,
                "{n}: {} vs {said}",
                stats.max_pct
            );
            if mode.contains(&"all") {
                assert!(
                    stats.max_pct < 1e-4,
                    "{n}: --keys all is exact, {}",
                    stats.max_pct
                );
            }
            if mode.contains(&"bounded") {
                assert!(stats.max_pct <= 0.1, "{n}: {}", stats.max_pct);
            }
            assert_eq!(reports[k]["bytes"].as_u64().unwrap(), merged.len() as u64);
        }
    }
    // clips of other skeletons: a usage error naming the file, line and joint, nothing written
    let walk = String::from_utf8(sample("walk")).unwrap();
    let longer = walk.replacen(
        "OFFSET 0.0000 -42.0000 0.0000",
        "OFFSET 0.0000 -45.0000 0.0000",
        1,
    );
    assert_ne!(walk, longer, "the sample has a 42 cm shin");
    p.write("in/other.bvh", longer.as_bytes());
    let o = p.run(&[
        "convert",
        "in/walk.bvh",
        "in/other.bvh",
        "-o",
        "out/bad.glb",
    ]);
    assert_eq!(o.status.code(), Some(2), "{:?}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("in/other.bvh does not share the skeleton of in/walk.bvh: line ")
            && err.contains("-45"),
        "{err}"
    );
    assert!(!p.path("out/bad.glb").exists());
    // several inputs need a named output; one clip's --name cannot name several
    let o = p.run(&["convert", "in/walk.bvh", "in/jump.bvh"]);
    assert_eq!(o.status.code(), Some(2), "{:?}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("-o"));
    let o = p.run(&[
        "convert",
        "in/walk.bvh",
        "in/jump.bvh",
        "-o",
        "out/h.glb",
        "--name",
        "X",
    ]);
    assert_eq!(o.status.code(), Some(2), "{:?}", text(&o));
}

//! `[[bundle]]` in pipeline.toml through the real binary: several inputs of one skeleton into one
//! output (one animation per input), built as one job, recorded as one manifest entry, checked
//! one row per clip, rebuilt when a clip changes; a skeleton mismatch fails that bundle only.

use std::path::Path;

use bvh2gltf_runtime::Rig;

use crate::clips::farthest_from_own_file;
use crate::util::project::{json_lines, sample, text, Project, CONFIG};

/// `in/hero/{walk,jump,wave}.bvh` (one skeleton) and `in/solo/mixed.bvh` (another one).
fn hero() -> Project {
    let p = Project::new();
    for n in ["walk", "jump", "wave"] {
        p.sample(n, &format!("in/hero/{n}.bvh"));
    }
    p.sample("mixed_channels", "in/solo/mixed.bvh");
    p
}

/// The configuration with `bundles` appended.
fn config(p: &Project, bundles: &str) {
    p.config(&format!("{CONFIG}\n{bundles}"));
}

fn manifest(p: &Project) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p.path("out/.bvh2gltf-manifest.json")).unwrap()).unwrap()
}

/// The JSON document of a GLB (read here, so compressed files too).
fn glb_json(path: &Path) -> serde_json::Value {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..4], b"glTF", "{}", path.display());
    let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    serde_json::from_slice(&bytes[20..20 + len]).unwrap()
}

/// The animation names of a GLB file, in order.
fn animations(path: &Path) -> Vec<String> {
    glb_json(path)["animations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["name"].as_str().unwrap_or("").to_string())
        .collect()
}

/// The largest error (% of the skeleton height) of clip `k` of a file against its BVH's forward
/// kinematics, measured here from the file's bytes.
fn clip_error(file: &Path, k: usize, bvh_path: &Path, scale: f64) -> f64 {
    let bytes = std::fs::read(file).unwrap();
    let rig = Rig::from_slice_clip(&bytes, file, k).unwrap();
    let bvh = bvh2gltf_convert::convert::read_bvh(bvh_path, false).unwrap();
    let reference = bvh2gltf_bvh::fk::world_positions(&bvh);
    let height = bvh2gltf_bvh::fk::height(&bvh);
    let conv = bvh2gltf_convert::units::Conversion::new(scale, bvh2gltf_convert::units::UpAxis::Y);
    bvh2gltf_convert::measure::compare(&bvh, &reference, &rig, &conv, height)
        .unwrap()
        .max_pct
}

/// 1-based line of the first line of `text` that starts with `prefix` (after `after` lines).
fn line_of(text: &str, prefix: &str, after: usize) -> usize {
    text.lines()
        .enumerate()
        .skip(after)
        .find(|(_, l)| l.trim_start().starts_with(prefix))
        .map(|(i, _)| i + 1)
        .unwrap_or_else(|| panic!("no line starting with {prefix:?}"))
}

#[test]
fn a_bundle_is_one_output_whose_clips_play_as_their_own_files() {
    let p = hero();
    // walk first, then the rest of the glob's matches in path order (walk once)
    config(
        &p,
        "[[bundle]]\noutput = \"characters/hero.glb\"\ninputs = [\"hero/walk.bvh\", \"hero/*.bvh\"]\nkeys = \"all\"\n",
    );
    let o = p.run(&["build"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    // the clips are not converted on their own
    assert_eq!(
        p.outputs("glb"),
        ["characters/hero.glb", "solo/mixed.glb"],
        "{err}"
    );
    assert!(
        err.contains("built 2, up to date 0, failed 0 of 2 inputs"),
        "{err}"
    );
    let file = p.path("out/characters/hero.glb");
    let names = ["walk", "jump", "wave"];
    assert_eq!(animations(&file), names);
    let doc = gltf::Gltf::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    assert_eq!(doc.skins().count(), 1);
    // one manifest entry listing every input with its hash and clip
    let m = manifest(&p);
    let e = &m["entries"]["characters/hero.glb"];
    let listed: Vec<(String, String, String)> = e["inputs"]
        .as_array()
        .expect("the entry lists its inputs")
        .iter()
        .map(|i| {
            (
                i["input"].as_str().unwrap().to_string(),
                i["input_sha256"].as_str().unwrap().to_string(),
                i["clip"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let want: Vec<(String, String, String)> = names
        .iter()
        .map(|n| {
            let rel = format!("in/hero/{n}.bvh");
            let sha = bvh2gltf_pipeline::manifest::sha256(&std::fs::read(p.path(&rel)).unwrap());
            (rel, sha, n.to_string())
        })
        .collect();
    assert_eq!(listed, want);
    assert_eq!(e["report"].as_array().map(Vec::len), Some(3), "{e}");
    assert!(m["entries"]["hero/walk.glb"].is_null());
    // every clip plays as the same input converted on its own, and exactly (keys = all) against
    // its BVH
    for (k, n) in names.iter().enumerate() {
        let input = p.path(&format!("in/hero/{n}.bvh"));
        let own = format!("own/{n}.glb");
        let o = p.run(&[
            "convert",
            input.to_str().unwrap(),
            "-o",
            &own,
            "--keys",
            "all",
        ]);
        assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
        let bvh = bvh2gltf_convert::convert::read_bvh(&input, false).unwrap();
        let worst = farthest_from_own_file(&file, k, &p.path(&own), &bvh);
        assert!(
            worst < 1.7e-6,
            "{n}: plays {worst} m away from its own file"
        );
        let pct = clip_error(&file, k, &input, 0.01);
        assert!(pct < 1e-4, "{n}: {pct}% of the height");
    }
    // nothing changed: nothing to do
    let (_, err) = text(&p.run(&["build"]));
    assert!(
        err.contains("nothing to do: 2 of 2 outputs up to date"),
        "{err}"
    );
}

/// The rows of `check`'s JSON (out/check.json) for the bundle's output, out/hero.glb.
fn hero_rows(p: &Project) -> Vec<serde_json::Value> {
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(p.path("out/check.json")).unwrap()).unwrap();
    j["assets"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["output"] == "out/hero.glb")
        .cloned()
        .collect()
}

#[test]
fn check_gives_one_row_per_clip_and_fails_the_clip_over_its_budget() {
    let p = hero();
    let bundle = "[[bundle]]\noutput = \"hero.glb\"\ninputs = [\"hero/*.bvh\"]\n";
    config(&p, bundle);
    let o = p.run(&["build"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    // each clip's error, measured here; a budget between the worst and the next fails only the worst
    let file = p.path("out/hero.glb");
    let names = animations(&file);
    assert_eq!(names, ["jump", "walk", "wave"]);
    let errors: Vec<f64> = names
        .iter()
        .enumerate()
        .map(|(k, n)| clip_error(&file, k, &p.path(&format!("in/hero/{n}.bvh")), 0.01))
        .collect();
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    assert!(
        sorted[2] - sorted[1] > 0.1,
        "{errors:?}: no clear worst clip"
    );
    let budget = (sorted[1] + sorted[2]) / 2.0;
    let worst = names[errors.iter().position(|&e| e == sorted[2]).unwrap()].clone();
    let worst_input = format!("in/hero/{worst}.bvh");
    config(
        &p,
        &format!("{bundle}\n[check]\nmax_error_pct = {budget}\n"),
    );
    let o = p.run(&[
        "check",
        "--json",
        "out/check.json",
        "--junit",
        "out/check.xml",
        "--html",
        "out/index.html",
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    // the table: one line per clip, the worst one failing
    for (n, e) in names.iter().zip(&errors) {
        let line = out
            .lines()
            .find(|l| l.contains(&format!("in/hero/{n}.bvh -> out/hero.glb (clip {n})")))
            .unwrap_or_else(|| panic!("no row for clip {n}:\n{out}"));
        let failed = *n == worst;
        assert_eq!(line.starts_with("FAIL"), failed, "{line}");
        if failed {
            assert!(
                line.contains(&format!("error max {e:.4}%")) && line.contains("max_error_pct"),
                "{line}"
            );
        }
    }
    assert!(
        out.contains("check: 3 passed, 1 failed of 4 assets"),
        "{out}"
    );
    // the JSON: the same rows, with each clip's own figures
    let rows = hero_rows(&p);
    assert_eq!(rows.len(), 3);
    for (n, e) in names.iter().zip(&errors) {
        let r = rows.iter().find(|r| r["clip"] == *n).unwrap();
        assert_eq!(r["input"], format!("in/hero/{n}.bvh"));
        assert_eq!(r["pass"], *n != worst, "{r}");
        let got = r["measured"]["error"]["sampler"]["max_pct"]
            .as_f64()
            .unwrap();
        assert!((got - e).abs() < 1e-9, "{n}: check {got}, here {e}");
        assert_eq!(r["report"]["name"], *n, "the clip's own build report");
    }
    // the clips' bytes add up to the file's
    let bytes: u64 = rows
        .iter()
        .map(|r| r["measured"]["bytes"].as_u64().unwrap())
        .sum();
    let size = std::fs::metadata(&file).unwrap().len();
    assert!(bytes.abs_diff(size) <= 2, "{bytes} of {size}");
    // JUnit: one case per clip, the failure on the worst one's
    let xml = std::fs::read_to_string(p.path("out/check.xml")).unwrap();
    let doc = roxmltree::Document::parse(&xml).unwrap();
    let cases: Vec<roxmltree::Node> = doc
        .descendants()
        .filter(|n| n.has_tag_name("testcase"))
        .filter(|n| n.attribute("classname") == Some("in.hero"))
        .collect();
    assert_eq!(cases.len(), 3, "{xml}");
    for c in &cases {
        let failed = c.children().any(|k| k.has_tag_name("failure"));
        assert_eq!(
            failed,
            c.attribute("file") == Some(worst_input.as_str()),
            "{xml}"
        );
    }
    // the HTML index: a row per clip with its verdict, each linking its page
    let html = std::fs::read_to_string(p.path("out/index.html")).unwrap();
    for n in &names {
        let row = html
            .lines()
            .find(|l| l.contains(&format!("in/hero/{n}.bvh (clip {n} of out/hero.glb)")))
            .unwrap_or_else(|| panic!("no index row for {n}:\n{html}"));
        assert_eq!(row.contains(">FAIL<"), *n == worst, "{row}");
        assert!(p
            .path(&format!("out/index.reports/hero/{n}.html"))
            .is_file());
    }
}

#[test]
fn a_changed_clip_rebuilds_its_bundle_and_a_removed_bundle_its_clips() {
    let p = hero();
    let bundle = "[[bundle]]\noutput = \"hero.glb\"\ninputs = [\"hero/*.bvh\"]\n";
    config(&p, bundle);
    assert_eq!(p.run(&["build"]).status.code(), Some(0));
    // wave (90 frames) becomes jump's motion (60 frames)
    p.sample("jump", "in/hero/wave.bvh");
    let (_, err) = text(&p.run(&["build"]));
    assert!(
        err.contains("built [[bundle]] hero.glb -> out/hero.glb (input in/hero/wave.bvh changed)"),
        "{err}"
    );
    assert!(err.contains("built 1, up to date 1"), "{err}");
    let bytes = std::fs::read(p.path("out/hero.glb")).unwrap();
    let wave = Rig::from_slice_clip(&bytes, &p.path("out/hero.glb"), 2).unwrap();
    assert!(
        (wave.duration() - 59.0 / 30.0).abs() < 1e-3,
        "{}",
        wave.duration()
    );
    let sha = bvh2gltf_pipeline::manifest::sha256(&sample("jump"));
    assert_eq!(
        manifest(&p)["entries"]["hero.glb"]["inputs"][2]["input_sha256"],
        sha.as_str()
    );
    assert_eq!(p.run(&["check"]).status.code(), Some(0));
    // a new file the glob matches is a new clip
    p.sample("walk", "in/hero/walk2.bvh");
    let (_, err) = text(&p.run(&["build"]));
    assert!(err.contains("(input in/hero/walk2.bvh added)"), "{err}");
    assert_eq!(
        animations(&p.path("out/hero.glb")),
        ["jump", "walk", "walk2", "wave"]
    );
    // the bundle's own settings are its settings
    config(&p, &format!("{bundle}threshold = 45\n"));
    let (_, err) = text(&p.run(&["build"]));
    assert!(err.contains("(settings changed: threshold "), "{err}");
    // without the bundle, its output is stale and its inputs are converted one by one
    config(&p, "");
    let o = p.run(&["build"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("removed out/hero.glb"), "{err}");
    assert_eq!(
        p.outputs("glb"),
        [
            "hero/jump.glb",
            "hero/walk.glb",
            "hero/walk2.glb",
            "hero/wave.glb",
            "solo/mixed.glb"
        ]
    );
}

#[test]
fn a_skeleton_mismatch_fails_only_its_bundle_naming_it_and_the_difference() {
    let p = hero();
    let walk = String::from_utf8(sample("walk")).unwrap();
    let longer = walk.replacen(
        "OFFSET 0.0000 -42.0000 0.0000",
        "OFFSET 0.0000 -45.0000 0.0000",
        1,
    );
    assert_ne!(walk, longer, "the sample has a 42 cm shin");
    // the joint whose OFFSET differs: the last JOINT line above the changed OFFSET
    let offset_line = line_of(&longer, "OFFSET 0.0000 -45.0000", 0);
    let (bvh_line, joint) = longer
        .lines()
        .take(offset_line)
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with("JOINT"))
        .last()
        .map(|(i, l)| (i + 1, l.split_whitespace().nth(1).unwrap().to_string()))
        .unwrap();
    p.write("in/other/a.bvh", walk.as_bytes());
    p.write("in/other/b.bvh", longer.as_bytes());
    let bundles = "[[bundle]]\noutput = \"hero.glb\"\ninputs = [\"hero/*.bvh\"]\n\n\
                   [[bundle]]\noutput = \"other.glb\"\ninputs = [\"other/a.bvh\", \"other/b.bvh\"]\n";
    config(&p, bundles);
    let text_of_config = std::fs::read_to_string(p.path("pipeline.toml")).unwrap();
    let first = line_of(&text_of_config, "[[bundle]]", 0);
    let second = line_of(&text_of_config, "[[bundle]]", first);
    let o = p.run(&["build"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let want = format!(
        "FAILED [[bundle]] other.glb: pipeline.toml:{second}: in/other/b.bvh does not share the skeleton of in/other/a.bvh: line {bvh_line}: `{joint}` has OFFSET"
    );
    assert!(err.contains(&want), "want {want}\n{err}");
    assert!(err.contains("-45"), "{err}");
    assert!(
        err.contains("built 2, up to date 0, failed 1 of 3 inputs"),
        "{err}"
    );
    assert_eq!(p.outputs("glb"), ["hero.glb", "solo/mixed.glb"]);
    // check says the same of each of its clips
    let (out, _) = text(&p.run(&["check", "--quiet"]));
    assert!(
        out.contains("FAIL in/other/a.bvh -> out/other.glb (clip a)"),
        "{out}"
    );
    assert!(
        out.contains("FAIL in/other/b.bvh -> out/other.glb (clip b)"),
        "{out}"
    );
    assert!(!out.contains("hero"), "{out}");
}

#[test]
fn bundle_mistakes_are_located_errors() {
    let p = hero();
    // configuration errors: every one, in file order, with its line
    config(
        &p,
        "[[bundle]]\noutput = \"a.gltf\"\ninputs = [\"hero/*.bvh\"]\n\n\
         [[bundle]]\noutput = \"b.glb\"\ninputs = [\"hero/walk.bvh\"]\nname = \"x\"\n\n\
         [[bundle]]\noutput = \"../c.glb\"\ninputs = [\"hero/wave.bvh\"]\n",
    );
    let o = p.run(&["build"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("error:")).collect();
    let at: Vec<usize> = lines
        .iter()
        .map(|l| {
            let at = l.split("pipeline.toml:").nth(1).unwrap();
            at.split(':').next().unwrap().parse().unwrap()
        })
        .collect();
    let base = CONFIG.lines().count() + 1;
    assert_eq!(at, [base + 2, base + 8, base + 11], "{err}");
    assert!(
        lines[0].contains("[[bundle]] output") && lines[0].contains(".glb"),
        "{err}"
    );
    assert!(lines[1].contains("[[bundle]] name"), "{err}");
    assert!(
        lines[2].contains("[[bundle]] output") && lines[2].contains(".."),
        "{err}"
    );
    // the same output twice
    config(
        &p,
        "[[bundle]]\noutput = \"a.glb\"\ninputs = [\"hero/walk.bvh\"]\n[[bundle]]\noutput = \"A.glb\"\ninputs = [\"hero/wave.bvh\"]\n",
    );
    let (_, err) = text(&p.run(&["build"]));
    assert!(
        err.contains("also the output of the [[bundle]] at line"),
        "{err}"
    );
    // at build time: an entry that matches nothing fails its bundle only; an input may be a
    // clip of two bundles
    config(
        &p,
        "[[bundle]]\noutput = \"a.glb\"\ninputs = [\"hero/walk.bvh\", \"hero/nothere.bvh\"]\n\n\
         [[bundle]]\noutput = \"b.glb\"\ninputs = [\"hero/jump.bvh\"]\n\n\
         [[bundle]]\noutput = \"c.glb\"\ninputs = [\"hero/j*.bvh\", \"hero/wave.bvh\"]\n",
    );
    let o = p.run(&["build"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("FAILED [[bundle]] a.glb: pipeline.toml:")
            && err.contains("inputs entry `hero/nothere.bvh` matches no input"),
        "{err}"
    );
    assert!(err.contains("failed 1 of 4 inputs"), "{err}");
    assert_eq!(
        p.outputs("glb"),
        ["b.glb", "c.glb", "solo/mixed.glb"],
        "{err}"
    );
    assert_eq!(animations(&p.path("out/b.glb")), ["jump"]);
    assert_eq!(animations(&p.path("out/c.glb")), ["jump", "wave"]);
}

#[test]
fn compressed_bundles_keep_every_clip_within_its_bound() {
    let p = hero();
    let names = ["walk", "jump", "wave"];
    // --keys all: stored exactly (every filter off), each clip plays as its own compressed file
    // and as the BVH; bounded: the filters the clips' searches chose, each clip within its bound
    // as measured here from the written bytes
    for (mode, bound) in [
        (&["--keys", "all"][..], None),
        (&["--keys", "bounded", "--tolerance", "0.1%"][..], Some(0.1)),
        (&["--keys", "bounded", "--tolerance", "1%"][..], Some(1.0)),
    ] {
        let mut args = vec![
            "convert",
            "in/hero/walk.bvh",
            "in/hero/jump.bvh",
            "in/hero/wave.bvh",
            "-o",
            "out/hero.glb",
            "--compress",
            "meshopt",
            "--report",
            "json",
        ];
        args.extend(mode);
        let o = p.run(&args);
        assert_eq!(o.status.code(), Some(0), "{mode:?}: {:?}", text(&o));
        let reports = json_lines(&o);
        let file = p.path("out/hero.glb");
        let doc = glb_json(&file);
        assert!(
            doc["extensionsUsed"]
                .as_array()
                .unwrap()
                .iter()
                .any(|e| e == "EXT_meshopt_compression"),
            "{mode:?}"
        );
        assert_eq!(animations(&file), names);
        // bounded: the joined file's rotation outputs were lowered one by one where every clip
        // left room (the joined file's count in every clip's report)
        let refined: Vec<u64> = reports
            .iter()
            .map(|r| r["meshopt"]["rotation_refined"].as_u64().unwrap())
            .collect();
        assert!(refined.windows(2).all(|w| w[0] == w[1]), "{refined:?}");
        if bound == Some(0.1) {
            assert!(refined[0] > 0, "{mode:?}: no rotation output lowered");
        }
        for (k, n) in names.iter().enumerate() {
            let input = p.path(&format!("in/hero/{n}.bvh"));
            let pct = clip_error(&file, k, &input, 0.01);
            let said = reports[k]["error"]["sampler"]["max_pct"].as_f64().unwrap();
            assert!((pct - said).abs() < 1e-9, "{mode:?} {n}: {pct} vs {said}");
            match bound {
                Some(b) => assert!(pct <= b, "{mode:?} {n}: {pct}% over {b}%"),
                None => {
                    assert!(pct < 1e-4, "{n}: {pct}");
                    let own = format!("own/{n}.glb");
                    let o = p.run(&[
                        "convert",
                        input.to_str().unwrap(),
                        "-o",
                        &own,
                        "--keys",
                        "all",
                        "--compress",
                        "meshopt",
                    ]);
                    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
                    let bvh = bvh2gltf_convert::convert::read_bvh(&input, false).unwrap();
                    let worst = farthest_from_own_file(&file, k, &p.path(&own), &bvh);
                    assert!(worst < 1.7e-6, "{n}: {worst} m from its own file");
                }
            }
        }
        // Joined, the clips share the skeleton's nodes, skin and JSON and keep their filters:
        // smaller than their own compressed files together (the filters were not all turned
        // off because one setting could not serve every clip).
        if bound.is_some() {
            let mut apart = 0;
            for n in names {
                let own = format!("own/{n}.glb");
                let mut args = vec!["convert", "", "-o", &own, "--compress", "meshopt"];
                let input = p.path(&format!("in/hero/{n}.bvh"));
                args[1] = input.to_str().unwrap();
                args.extend(mode);
                let o = p.run(&args);
                assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
                apart += std::fs::metadata(p.path(&own)).unwrap().len();
            }
            let joined = std::fs::metadata(&file).unwrap().len();
            assert!(
                joined < apart,
                "{mode:?}: joined {joined} B, apart {apart} B"
            );
            assert_eq!(reports[0]["meshopt"]["lossless"], false, "{mode:?}");
        }
    }
    // and from pipeline.toml: built, then checked per clip against the bound
    config(
        &p,
        "[[bundle]]\noutput = \"hero.glb\"\ninputs = [\"hero/*.bvh\"]\nkeys = \"bounded\"\ntolerance = \"0.1%\"\ncompress = \"meshopt\"\n",
    );
    let o = p.run(&["build"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let o = p.run(&["check", "--json", "out/check.json"]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let rows = hero_rows(&p);
    assert_eq!(rows.len(), 3);
    for r in rows {
        let n = r["clip"].as_str().unwrap();
        let here = clip_error(
            &p.path("out/hero.glb"),
            ["jump", "walk", "wave"]
                .iter()
                .position(|c| *c == n)
                .unwrap(),
            &p.path(&format!("in/hero/{n}.bvh")),
            0.01,
        );
        let got = r["measured"]["error"]["sampler"]["max_pct"]
            .as_f64()
            .unwrap();
        assert!(
            (got - here).abs() < 1e-9 && here <= 0.1,
            "{n}: {got} {here}"
        );
    }
}

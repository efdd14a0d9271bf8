//! `bvh2gltf report`: the page's SVG parts, read as XML, show what the conversion did: one key
//! mark per key time of the converted file (read from the file with the `gltf` crate), and an
//! error curve whose raw values peak at the `max_pct` that `convert --report json` measures with
//! the same settings.

use std::path::{Path, PathBuf};

use crate::util;

/// Runs `report` with `flags`; returns the HTML and the GLB it wrote with `--glb`.
fn report(input: &Path, dir: &Path, flags: &[&str]) -> (String, PathBuf) {
    let html = dir.join("page.html");
    let glb = dir.join("page.glb");
    let out = util::bin()
        .arg("report")
        .arg(input)
        .arg("-o")
        .arg(&html)
        .arg("--glb")
        .arg(&glb)
        .args(flags)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "report {}: {}",
        input.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    (std::fs::read_to_string(&html).unwrap(), glb)
}

/// `convert --report json` with `flags`; returns the report.
fn convert_json(input: &Path, dir: &Path, flags: &[&str]) -> serde_json::Value {
    util::convert_report(input, &dir.join("plain.glb"), flags)
}

/// The `<svg>...</svg>` parts of a page.
fn svgs(html: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = html;
    while let Some(a) = rest.find("<svg ") {
        let b = rest[a..].find("</svg>").expect("an <svg> is closed") + a + "</svg>".len();
        out.push(&rest[a..b]);
        rest = &rest[b..];
    }
    out
}

/// Distinct key times of every animation channel of a file, ascending.
fn file_key_times(glb: &Path) -> Vec<f32> {
    let (doc, buffers) = util::import(glb);
    let mut t: Vec<f32> = Vec::new();
    for anim in doc.animations() {
        for ch in anim.channels() {
            let r = ch.reader(|b| Some(&buffers[b.index()]));
            t.extend(r.read_inputs().unwrap());
        }
    }
    t.sort_by(f32::total_cmp);
    t.dedup();
    t
}

fn values(node: roxmltree::Node) -> Vec<f64> {
    node.attribute("data-values")
        .expect("a curve carries data-values")
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect()
}

fn has_class(n: &roxmltree::Node, class: &str) -> bool {
    n.attribute("class")
        .is_some_and(|c| c.split_whitespace().any(|w| w == class))
}

/// Checks one page against the conversion report and the file.
fn check_page(input: &Path, flags: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let json = convert_json(input, dir.path(), flags);
    let (html, glb) = report(input, dir.path(), flags);
    let keys = file_key_times(&glb);
    let kept = json["kept_frames"].as_u64().unwrap() as usize;
    assert_eq!(
        keys.len(),
        kept,
        "{}: key times of the file",
        input.display()
    );
    let frames = json["frames"].as_u64().unwrap() as usize;
    let parts = svgs(&html);
    assert!(parts.len() >= 3, "error chart, poses and trajectories");
    let (mut trajectories, mut error_charts) = (0, 0);
    for part in parts {
        let doc = roxmltree::Document::parse(part)
            .unwrap_or_else(|e| panic!("{}: an SVG part is not XML: {e}", input.display()));
        let root = doc.root_element();
        let marks: Vec<f32> = root
            .descendants()
            .filter(|n| has_class(n, "key"))
            .map(|n| n.attribute("data-t").unwrap().parse().unwrap())
            .collect();
        if has_class(&root, "trajectory") || has_class(&root, "error-chart") {
            assert_eq!(
                marks,
                keys,
                "{}: key marks are the file's key times",
                input.display()
            );
        }
        let curve = |class: &str| {
            root.descendants()
                .find(|n| n.has_tag_name("polyline") && has_class(n, class))
                .map(values)
        };
        if has_class(&root, "trajectory") {
            trajectories += 1;
            for axis in ["x", "y", "z"] {
                let c = root
                    .descendants()
                    .filter(|n| n.has_tag_name("polyline") && has_class(n, axis))
                    .count();
                assert_eq!(c, 2, "original and restored {axis}");
            }
        }
        if has_class(&root, "error-chart") {
            error_charts += 1;
            let sampler = curve("sampler").expect("the sampler curve");
            assert_eq!(sampler.len(), frames);
            let max = sampler.iter().copied().fold(f64::MIN, f64::max);
            let want = json["error"]["sampler"]["max_pct"].as_f64().unwrap();
            assert_eq!(
                max,
                want,
                "{}: plotted max vs convert's max_pct",
                input.display()
            );
            let at = json["error"]["sampler"]["max_frame"].as_u64().unwrap() as usize;
            assert_eq!(sampler[at], want, "the worst frame carries the worst value");
            // the highest drawn point (smallest y) is the worst frame's point
            let pl = root
                .descendants()
                .find(|n| n.has_tag_name("polyline") && has_class(n, "sampler"))
                .unwrap();
            let points: Vec<(f64, f64)> = pl
                .attribute("points")
                .unwrap()
                .split(' ')
                .map(|p| {
                    let (x, y) = p.split_once(',').unwrap();
                    (x.parse::<f64>().unwrap(), y.parse::<f64>().unwrap())
                })
                .collect();
            let top = points.iter().map(|p| p.1).fold(f64::MAX, f64::min);
            let worst = root.descendants().find(|n| has_class(n, "worst")).unwrap();
            let cx: f64 = worst.attribute("cx").unwrap().parse().unwrap();
            let cy: f64 = worst.attribute("cy").unwrap().parse().unwrap();
            // (several frames may share the maximum: the circle is on one of them)
            assert!((top - cy).abs() < 0.11, "circle at y {cy}, curve top {top}");
            assert!(
                points
                    .iter()
                    .any(|p| (p.0 - cx).abs() < 0.11 && (p.1 - cy).abs() < 0.11),
                "the circle ({cx}, {cy}) is on the curve"
            );
            match json["error"]["ik"]["max_pct"].as_f64() {
                Some(ik_max) => {
                    let ik = curve("ik").expect("an IK curve when the file has IK targets");
                    assert_eq!(ik.iter().copied().fold(f64::MIN, f64::max), ik_max);
                }
                None => assert!(curve("ik").is_none()),
            }
        }
    }
    assert_eq!(error_charts, 1);
    let effectors = json["effectors"].as_array().unwrap().len();
    assert_eq!(trajectories, effectors, "one trajectory chart per effector");
    // the summary carries the same figures
    let table_max = html
        .split("data-max-pct=\"")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .unwrap();
    assert_eq!(
        table_max.parse::<f64>().unwrap(),
        json["error"]["sampler"]["max_pct"].as_f64().unwrap()
    );
    for link in ["<script src", "<link ", "url(", "https://"] {
        assert!(!html.contains(link), "self-contained: no {link}");
    }
}

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("samples")
        .join(name)
}

#[test]
fn feature_keys_page_marks_every_key_and_plots_the_measured_maximum() {
    check_page(&sample("walk.bvh"), &[]);
}

#[test]
fn ik_targets_page_also_plots_the_ik_error() {
    check_page(&sample("jump.bvh"), &["--ik-targets"]);
}

#[test]
fn bounded_keys_page_marks_the_union_of_per_joint_keys() {
    check_page(
        &sample("wave.bvh"),
        &["--keys", "bounded", "--tolerance", "0.5%"],
    );
}

#[test]
fn a_trimmed_resampled_clip_is_reported_as_converted() {
    check_page(
        &sample("zup_walk.bvh"),
        &["--up", "z", "--frames", "10..70", "--fps", "24"],
    );
}

#[test]
fn report_writes_the_preview_mesh_file_and_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let (_, glb) = report(&sample("walk.bvh"), dir.path(), &[]);
    let (doc, _) = util::import(&glb);
    assert_eq!(doc.meshes().count(), 1, "report turns the preview mesh on");
    let out = util::bin()
        .arg("report")
        .arg(dir.path().join("missing.bvh"))
        .arg("-o")
        .arg(dir.path().join("x.html"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cannot read") && err.contains("missing.bvh"),
        "{err}"
    );
    assert!(!dir.path().join("x.html").exists());
}

#[test]
#[ignore = "needs ../shared"]
fn corpus_pages_agree_with_their_conversions() {
    // a few real clips of different sources and lengths
    let files = util::corpus();
    for f in files.iter().step_by(9) {
        check_page(f, &[]);
        eprintln!(
            "report page of {} agrees with its conversion",
            util::short(f)
        );
    }
}

#[test]
fn build_and_check_html_index_a_row_per_asset_linking_to_its_report() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    std::fs::create_dir(root.join("in")).unwrap();
    for s in ["walk.bvh", "wave.bvh"] {
        std::fs::copy(sample(s), root.join("in").join(s)).unwrap();
    }
    std::fs::write(root.join("in/broken.bvh"), "not a bvh\n").unwrap();
    std::fs::write(
        root.join("pipeline.toml"),
        "[input]\nroots = [\"in\"]\n[output]\nroot = \"out\"\n",
    )
    .unwrap();
    let build = util::bin()
        .current_dir(root)
        .args(["build", "--quiet", "--html", "out/assets.html"])
        .output()
        .unwrap();
    assert_eq!(
        build.status.code(),
        Some(1),
        "the broken input fails the build"
    );
    let check = util::bin()
        .current_dir(root)
        .args([
            "check",
            "--quiet",
            "--json",
            "check.json",
            "--html",
            "check.html",
        ])
        .output()
        .unwrap();
    assert_eq!(check.status.code(), Some(1));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("check.json")).unwrap()).unwrap();
    for (page, folder) in [("out/assets.html", "out"), ("check.html", ".")] {
        let html = std::fs::read_to_string(root.join(page)).unwrap();
        // one row per asset: two with figures and a report link, one saying why it is missing
        let rows: Vec<&str> = html.split("<tr").skip(2).collect();
        assert_eq!(rows.len(), 3, "{page}");
        assert!(rows[0].contains("in/broken.bvh") && rows[0].contains("not converted"));
        for (row, name) in rows[1..].iter().zip(["walk", "wave"]) {
            let link = row
                .split("href=\"")
                .nth(1)
                .and_then(|r| r.split('"').next())
                .unwrap();
            let report = root.join(folder).join(link);
            assert!(report.is_file(), "{page}: {} is written", report.display());
            assert!(std::fs::read_to_string(&report)
                .unwrap()
                .contains(&format!("<h1>{name}:")));
            // the row's error is what `check` measures on the built file
            let max: f64 = row
                .split("data-max-pct=\"")
                .nth(1)
                .and_then(|r| r.split('"').next())
                .unwrap()
                .parse()
                .unwrap();
            let asset = json["assets"]
                .as_array()
                .unwrap()
                .iter()
                .find(|a| a["input"] == format!("in/{name}.bvh"))
                .unwrap();
            assert_eq!(
                max,
                asset["measured"]["error"]["sampler"]["max_pct"]
                    .as_f64()
                    .unwrap()
            );
            let svg = &row[row.find("<svg").unwrap()..row.find("</svg>").unwrap() + 6];
            let doc = roxmltree::Document::parse(svg).unwrap();
            assert!(
                doc.descendants().filter(|n| n.has_tag_name("line")).count() > 10,
                "a thumbnail pose"
            );
            if page == "check.html" {
                assert!(row.contains("pass"));
            }
        }
        if page == "check.html" {
            assert!(rows[0].contains("FAIL"));
        }
    }
}

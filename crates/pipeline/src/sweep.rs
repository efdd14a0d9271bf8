//! The paper's experiment: removed frames and restoration error per threshold and detector, over
//! many files, with and without the IK pass (its Tables 1 and 2), as text, CSV and an SVG chart;
//! and the error-bounded keys per tolerance (and storage): bytes, keys and measured error.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use bvh2gltf_convert::convert::{
    self as conversion, clip_name, convert_bvh, read_bvh, removed_pct,
};
use bvh2gltf_convert::error::Result;
use bvh2gltf_convert::features::Detector;
use bvh2gltf_convert::keys::{KeyMode, Space};
use bvh2gltf_convert::measure::measure_glb;
use bvh2gltf_convert::settings::{Compress, Tolerance};
use bvh2gltf_convert::write;

use crate::svg;
use bvh2gltf_convert::Settings;

use crate::log::Log;

/// One conversion of the sweep: a file at one detector, space and threshold.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Sample {
    /// Input file.
    pub file: String,
    /// Detector.
    pub detector: String,
    /// Trajectory space.
    pub space: Space,
    /// Threshold in degrees.
    pub threshold_deg: f64,
    /// BVH frames.
    pub frames: usize,
    /// Kept frames.
    pub kept_frames: usize,
    /// Share of frames removed, %.
    pub removed_pct: f64,
    /// Mean sampler error, % of height.
    pub sampler_mean_pct: f64,
    /// Max sampler error, % of height.
    pub sampler_max_pct: f64,
    /// Mean error after IK, % of height.
    pub ik_mean_pct: f64,
    /// Max error after IK, % of height.
    pub ik_max_pct: f64,
    /// Output bytes (GLB with IK targets).
    pub bytes: usize,
}

/// Means over files for one (detector, space, threshold).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Row {
    /// Detector.
    pub detector: String,
    /// Trajectory space.
    pub space: Space,
    /// Threshold in degrees.
    pub threshold_deg: f64,
    /// Files averaged.
    pub files: usize,
    /// Mean removed %, the paper's Table 1.
    pub removed_pct: f64,
    /// Mean of the per-file mean sampler error, % of height (the paper's Table 2, sampler only).
    pub sampler_mean_pct: f64,
    /// Mean of the per-file max sampler error.
    pub sampler_max_pct: f64,
    /// Mean of the per-file mean error after IK.
    pub ik_mean_pct: f64,
    /// Mean of the per-file max error after IK.
    pub ik_max_pct: f64,
    /// Largest per-file max sampler error (the paper's "Data 25" case).
    pub worst_max_pct: f64,
}

/// Every `.bvh` file under the given paths (files are taken as they are), sorted.
pub fn collect_inputs(paths: &[PathBuf]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            for e in walkdir::WalkDir::new(p).into_iter().filter_map(|e| e.ok()) {
                let path = e.into_path();
                if path
                    .extension()
                    .is_some_and(|x| x.eq_ignore_ascii_case("bvh"))
                {
                    out.push(path);
                }
            }
        } else {
            out.push(p.clone());
        }
    }
    out.sort();
    out.dedup();
    out
}

/// Runs one file at one setting, in memory.
fn run_one(
    path: &Path,
    base: &Settings,
    detector: Detector,
    space: Space,
    threshold: f64,
) -> Result<Sample> {
    let bvh = read_bvh(path, base.strict)?;
    let mut s = base.clone();
    s.keys = KeyMode::Features;
    s.detection.detector = detector;
    s.detection.threshold_deg = threshold;
    s.space = space;
    s.ik_targets = true;
    let c = convert_bvh(&bvh, &clip_name(path), &s)?;
    let glb = write::glb_bytes(&write::encode(&c.model, None)?)?;
    let e = measure_glb(&bvh, &glb, &c.conversion, c.height, path, &[])?;
    let ik = e.ik.as_ref().unwrap_or(&e.sampler);
    Ok(Sample {
        file: path.display().to_string(),
        detector: detector.to_string(),
        space,
        threshold_deg: threshold,
        frames: bvh.frames,
        kept_frames: c.kept.len(),
        removed_pct: removed_pct(bvh.frames, c.kept.len()),
        sampler_mean_pct: e.sampler.mean_pct,
        sampler_max_pct: e.sampler.max_pct,
        ik_mean_pct: ik.mean_pct,
        ik_max_pct: ik.max_pct,
        bytes: glb.len(),
    })
}

/// Runs every file at every (detector, space, threshold) in parallel; failures are returned apart.
pub fn run(
    files: &[PathBuf],
    base: &Settings,
    detectors: &[Detector],
    spaces: &[Space],
    thresholds: &[f64],
    log: &Log,
) -> (Vec<Sample>, Vec<String>) {
    let mut jobs = Vec::new();
    for f in files {
        for &d in detectors {
            for &sp in spaces {
                for &t in thresholds {
                    jobs.push((f.clone(), (d, sp, t)));
                }
            }
        }
    }
    run_jobs(&jobs, log, |f, &(d, sp, t)| {
        run_one(f, base, d, sp, t).map_err(|e| e.to_string())
    })
}

/// Runs every (file, settings) job in parallel, counting them on the log's progress bar; the
/// successes in order and each distinct failure once.
fn run_jobs<J: Sync, T: Send>(
    jobs: &[(PathBuf, J)],
    log: &Log,
    one: impl Fn(&Path, &J) -> std::result::Result<T, String> + Sync,
) -> (Vec<T>, Vec<String>) {
    log.begin(jobs.len());
    let results = jobs
        .par_iter()
        .map(|(f, j)| {
            log.working_on(&f.display().to_string());
            let r = one(f, j);
            log.step();
            r
        })
        .collect();
    log.end();
    split(results)
}

/// The successes in order, and each distinct failure once.
fn split<T>(results: Vec<std::result::Result<T, String>>) -> (Vec<T>, Vec<String>) {
    let mut samples = Vec::new();
    let mut failures = Vec::new();
    for r in results {
        match r {
            Ok(s) => samples.push(s),
            Err(e) if !failures.contains(&e) => failures.push(e),
            Err(_) => {}
        }
    }
    (samples, failures)
}

/// A CSV field: quoted (with doubled quotes) when it holds a comma or a quote.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Averages samples per (detector, space, threshold), in the order of first appearance.
pub fn summarize(samples: &[Sample]) -> Vec<Row> {
    let mut rows: Vec<Row> = Vec::new();
    for s in samples {
        let row = match rows.iter_mut().find(|r| {
            r.detector == s.detector && r.space == s.space && r.threshold_deg == s.threshold_deg
        }) {
            Some(r) => r,
            None => {
                rows.push(Row {
                    detector: s.detector.clone(),
                    space: s.space,
                    threshold_deg: s.threshold_deg,
                    files: 0,
                    removed_pct: 0.0,
                    sampler_mean_pct: 0.0,
                    sampler_max_pct: 0.0,
                    ik_mean_pct: 0.0,
                    ik_max_pct: 0.0,
                    worst_max_pct: 0.0,
                });
                rows.last_mut().expect("just pushed")
            }
        };
        row.files += 1;
        row.removed_pct += s.removed_pct;
        row.sampler_mean_pct += s.sampler_mean_pct;
        row.sampler_max_pct += s.sampler_max_pct;
        row.ik_mean_pct += s.ik_mean_pct;
        row.ik_max_pct += s.ik_max_pct;
        row.worst_max_pct = row.worst_max_pct.max(s.sampler_max_pct);
    }
    for r in &mut rows {
        let n = r.files.max(1) as f64;
        r.removed_pct /= n;
        r.sampler_mean_pct /= n;
        r.sampler_max_pct /= n;
        r.ik_mean_pct /= n;
        r.ik_max_pct /= n;
    }
    rows
}

/// The paper's numbers (Table 1: removed %, Table 2: error %) at the thresholds it reports.
pub fn paper_row(threshold: f64) -> (Option<f64>, Option<f64>) {
    let t1 = [
        (10.0, 1.7),
        (30.0, 19.6),
        (45.0, 30.6),
        (60.0, 39.0),
        (90.0, 50.8),
    ];
    let t2 = [
        (10.0, 0.78),
        (20.0, 1.64),
        (30.0, 1.98),
        (40.0, 3.13),
        (50.0, 3.88),
        (60.0, 4.28),
        (70.0, 5.31),
        (80.0, 6.97),
        (90.0, 9.02),
    ];
    let find = |t: &[(f64, f64)]| t.iter().find(|(k, _)| *k == threshold).map(|&(_, v)| v);
    (find(&t1), find(&t2))
}

/// The summary as a Markdown table.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::new();
    s.push_str("| detector | space | threshold | files | removed % | error % mean (sampler) | error % mean (IK) | max % (sampler, mean over files) | max % (IK) | worst file max % | paper removed % | paper error % |\n");
    s.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in rows {
        let (p1, p2) = paper_row(r.threshold_deg);
        let o = |v: Option<f64>| v.map_or("".to_string(), |v| format!("{v}"));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {:.3} | {:.3} | {:.2} | {:.2} | {:.2} | {} | {} |",
            r.detector,
            match r.space {
                Space::World => "world",
                Space::Root => "root",
            },
            r.threshold_deg,
            r.files,
            r.removed_pct,
            r.sampler_mean_pct,
            r.ik_mean_pct,
            r.sampler_max_pct,
            r.ik_max_pct,
            r.worst_max_pct,
            o(p1),
            o(p2)
        );
    }
    s
}

/// Per-file samples as CSV.
pub fn csv(samples: &[Sample]) -> String {
    let mut s = String::from("file,detector,space,threshold_deg,frames,kept_frames,removed_pct,sampler_mean_pct,sampler_max_pct,ik_mean_pct,ik_max_pct,bytes\n");
    for x in samples {
        let file = csv_field(&x.file);
        let _ = writeln!(
            s,
            "{file},{},{},{},{},{},{:.4},{:.6},{:.6},{:.6},{:.6},{}",
            x.detector,
            match x.space {
                Space::World => "world",
                Space::Root => "root",
            },
            x.threshold_deg,
            x.frames,
            x.kept_frames,
            x.removed_pct,
            x.sampler_mean_pct,
            x.sampler_max_pct,
            x.ik_mean_pct,
            x.ik_max_pct,
            x.bytes
        );
    }
    s
}

/// A labelled line of (removed %, error %, threshold) points.
type Series = (String, Vec<(f64, f64, f64)>);

/// An SVG chart: mean error % (y) against removed % (x), one colour per detector and space (dashed
/// with the IK pass), points carrying their threshold as a tooltip, and the paper's Table 1+2
/// pairs in black for reference.
pub fn svg(rows: &[Row]) -> String {
    let (w, h, m) = (760.0, 480.0, 60.0);
    let mut series: Vec<Series> = Vec::new();
    for r in rows {
        let sp = match r.space {
            Space::World => "world",
            Space::Root => "root",
        };
        for (label, err) in [
            (format!("{} {sp} sampler", r.detector), r.sampler_mean_pct),
            (format!("{} {sp} +IK", r.detector), r.ik_mean_pct),
        ] {
            match series.iter_mut().find(|s| s.0 == label) {
                Some(s) => s.1.push((r.removed_pct, err, r.threshold_deg)),
                None => series.push((label, vec![(r.removed_pct, err, r.threshold_deg)])),
            }
        }
    }
    let paper: Vec<(f64, f64, f64)> = [10.0, 30.0, 60.0, 90.0]
        .iter()
        .filter_map(|&t| match paper_row(t) {
            (Some(a), Some(b)) => Some((a, b, t)),
            _ => None,
        })
        .collect();
    series.push(("paper (Tables 1, 2)".to_string(), paper));
    let ymax = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .fold(1.0f64, f64::max)
        * 1.1;
    let x = |v: f64| m + (w - 2.0 * m) * v / 100.0;
    let y = |v: f64| h - m - (h - 2.0 * m) * v / ymax;
    let mut s = svg::open(w, h, "");
    svg::axes(&mut s, m, m, w - m, h - m);
    for k in 0..=10 {
        let v = k as f64 * 10.0;
        svg::text(
            &mut s,
            format!("{:.1}", x(v)),
            h - m + 15.0,
            Some("middle"),
            "",
            &v.to_string(),
        );
        let e = ymax * k as f64 / 10.0;
        svg::text(
            &mut s,
            m - 5.0,
            format!("{:.1}", y(e) + 4.0),
            Some("end"),
            "",
            &format!("{e:.2}"),
        );
    }
    svg::text(
        &mut s,
        w / 2.0,
        h - 15.0,
        Some("middle"),
        "",
        "frames removed (%)",
    );
    svg::text(
        &mut s,
        15,
        h / 2.0,
        Some("middle"),
        &format!(" transform=\"rotate(-90 15 {})\"", h / 2.0),
        "mean error (% of skeleton height)",
    );
    let last = series.len() - 1;
    for (i, (label, pts)) in series.iter().enumerate() {
        // one colour per detector/space; the IK variant is dashed; the paper is black
        let (c, dash) = if i == last {
            ("#000000", "6,3")
        } else {
            (
                svg::COLORS[(i / 2) % svg::COLORS.len()],
                if i % 2 == 1 { "4,3" } else { "none" },
            )
        };
        let path: Vec<String> = pts
            .iter()
            .map(|p| format!("{:.1},{:.1}", x(p.0), y(p.1)))
            .collect();
        svg::polyline(&mut s, &path, c, 1.5, dash, "");
        for p in pts {
            svg::circle(
                &mut s,
                format!("{:.1}", x(p.0)),
                format!("{:.1}", y(p.1)),
                2.5,
                c,
                "",
                &format!("{label} {}deg: {:.1}% removed, {:.3}% error", p.2, p.0, p.1),
            );
        }
        svg::legend(&mut s, m + 8.0, m + 14.0 * i as f64, c, dash, label);
    }
    svg::close(&mut s);
    s
}

/// One bounded conversion of the sweep: a file at one tolerance and storage.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BoundedSample {
    /// Input file.
    pub file: String,
    /// The tolerance as given (`0.1%`, `2mm`).
    pub tolerance: String,
    /// The tolerance in % of the skeleton height.
    pub tolerance_pct: f64,
    /// Storage.
    pub compress: Compress,
    /// BVH frames.
    pub frames: usize,
    /// Keys stored over all tracks.
    pub keys: usize,
    /// Distinct key times.
    pub kept_frames: usize,
    /// Share of (frames x written tracks) not stored, %.
    pub removed_pct: f64,
    /// Mean sampler error, % of height.
    pub mean_pct: f64,
    /// Max sampler error, % of height (at most `tolerance_pct`).
    pub max_pct: f64,
    /// Output bytes (GLB).
    pub bytes: usize,
}

/// Runs every file at every (tolerance, storage) with bounded keys, in parallel; failures are
/// returned apart.
pub fn run_bounded(
    files: &[PathBuf],
    base: &Settings,
    tolerances: &[Tolerance],
    compress: &[Compress],
    log: &Log,
) -> (Vec<BoundedSample>, Vec<String>) {
    let mut jobs = Vec::new();
    for f in files {
        for &t in tolerances {
            for &c in compress {
                jobs.push((f.clone(), (t, c)));
            }
        }
    }
    run_jobs(&jobs, log, |f, &(t, c)| bounded_one(f, base, t, c))
}

/// One file at one tolerance and storage.
fn bounded_one(
    f: &Path,
    base: &Settings,
    t: Tolerance,
    c: Compress,
) -> std::result::Result<BoundedSample, String> {
    let s = base
        .clone()
        .with_keys(KeyMode::Bounded)
        .with_tolerance(t)
        .with_compress(c)
        .with_ik_targets(false);
    let bytes = std::fs::read(f).map_err(|e| format!("cannot read {}: {e}", f.display()))?;
    let out =
        conversion::convert(&bytes, &f.display().to_string(), &s).map_err(|e| e.to_string())?;
    let r = &out.report;
    let units = r.tolerance_units.unwrap_or(f64::NAN);
    Ok(BoundedSample {
        file: f.display().to_string(),
        tolerance: t.to_string(),
        tolerance_pct: 100.0 * units / (r.height * r.scale),
        compress: c,
        frames: r.frames,
        keys: r.bounded.as_ref().map_or(0, |b| b.keys),
        kept_frames: r.kept_frames,
        removed_pct: r.removed_pct,
        mean_pct: r.error.sampler.mean_pct,
        max_pct: r.error.sampler.max_pct,
        bytes: out.glb.len(),
    })
}

/// The bounded samples per (tolerance, storage) as a Markdown table: files, total bytes, keys,
/// mean removed %, mean of the per-file max error, the worst file's max error.
pub fn bounded_table(samples: &[BoundedSample]) -> String {
    let mut groups: Vec<(&str, Compress, Vec<&BoundedSample>)> = Vec::new();
    for x in samples {
        match groups
            .iter_mut()
            .find(|g| g.0 == x.tolerance && g.1 == x.compress)
        {
            Some(g) => g.2.push(x),
            None => groups.push((&x.tolerance, x.compress, vec![x])),
        }
    }
    let mut s = String::from(
        "| tolerance | compress | files | bytes | keys | removed % (mean) | max error % (mean over files) | worst file max % |\n\
         |---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    for (t, c, xs) in &groups {
        let n = xs.len().max(1) as f64;
        let sum = |f: fn(&BoundedSample) -> f64| xs.iter().map(|x| f(x)).sum::<f64>();
        let _ = writeln!(
            s,
            "| {t} | {} | {} | {} | {} | {:.1} | {:.4} | {:.4} |",
            c.name(),
            xs.len(),
            xs.iter().map(|x| x.bytes).sum::<usize>(),
            xs.iter().map(|x| x.keys).sum::<usize>(),
            sum(|x| x.removed_pct) / n,
            sum(|x| x.max_pct) / n,
            xs.iter().map(|x| x.max_pct).fold(0.0, f64::max)
        );
    }
    s
}

/// Per-file bounded samples as CSV.
pub fn bounded_csv(samples: &[BoundedSample]) -> String {
    let mut s = String::from(
        "file,tolerance,tolerance_pct,compress,frames,keys,kept_frames,removed_pct,mean_pct,max_pct,bytes\n",
    );
    for x in samples {
        let file = csv_field(&x.file);
        let _ = writeln!(
            s,
            "{file},{},{:.6},{},{},{},{},{:.4},{:.6},{:.6},{}",
            x.tolerance,
            x.tolerance_pct,
            x.compress.name(),
            x.frames,
            x.keys,
            x.kept_frames,
            x.removed_pct,
            x.mean_pct,
            x.max_pct,
            x.bytes
        );
    }
    s
}

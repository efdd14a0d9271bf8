//! `bvh2gltf report`: one self-contained HTML page (inline SVG, no script, no network) that shows
//! what a conversion kept and what it costs.
//!
//! The page holds the summary figures of the conversion report; per effector its trajectory over
//! time (x, y, z of the original and of the played-back file) with the key times marked; the
//! restoration error over time (the sampler alone, and with the IK pass when the file has IK
//! targets) with the worst joint named; and a strip of stick-figure poses (front and side,
//! orthographic) at the worst frames, original and restored overlaid.
//!
//! As `convert` measures ([`bvh2gltf_convert::measure::for_each_point`]), the reference is the BVH
//! forward kinematics and the played-back side is the written GLB decoded by
//! [`bvh2gltf_runtime::Rig`]. Drawn coordinates are rounded; the raw values ride along in `data-*`
//! attributes (`data-values` on a curve, `data-t` on a key mark, `data-max-pct` on the error
//! chart) so a reader or a test can check what was drawn.

use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;

use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_bvh::Bvh;
use bvh2gltf_convert::animation::key_time;
use bvh2gltf_convert::convert::{self, Report};
use bvh2gltf_convert::error::{Error, Result};
use bvh2gltf_convert::measure::for_each_point;
use bvh2gltf_convert::units::Conversion;
use bvh2gltf_convert::Settings;
use bvh2gltf_runtime::Rig;

use crate::svg::{self, esc, Scale};

/// Most worst frames drawn as poses.
pub const POSES: usize = 6;

/// Plot width of the time charts, in pixels (curves are thinned to two points per pixel).
const PLOT_W: f64 = 860.0;

/// A finished report: the page, the converted file it describes and the conversion report.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct Page {
    /// The HTML page.
    pub html: String,
    /// The GLB the page describes (played back for the restored side).
    pub glb: Vec<u8>,
    /// The conversion report (`input` is the path given).
    pub report: Report,
    /// A small SVG of the worst frame's pose (front view, original and restored).
    pub thumbnail: String,
}

/// Per-frame figures of one playback (sampler alone or with IK).
struct Playback {
    /// Per frame, the largest joint error in % of the skeleton height.
    max_pct: Vec<f64>,
    /// Per frame, the joint of that error.
    worst_joint: Vec<usize>,
    /// Per frame and joint, the played-back position in output space (sampler playback only).
    positions: Vec<Vec<DVec3>>,
}

/// What a playback compares: the clip, its FK reference, the file's rig and the conversion.
struct Player<'a> {
    bvh: &'a Bvh,
    reference: &'a [Vec<DVec3>],
    rig: &'a Rig,
    conv: &'a Conversion,
    height: f64,
    path: &'a Path,
}

/// Plays the rig back at every frame (with the IK pass when `ik`) and collects [`Playback`]
/// figures; `keep_positions` keeps the played-back points too.
fn play(p: &Player, ik: bool, keep_positions: bool) -> Result<Playback> {
    let Player {
        bvh,
        reference,
        rig,
        conv,
        height,
        path,
    } = *p;
    let frames = reference.len();
    let joints = bvh.joints.len();
    // the same rule as the measurement's accumulator: NaN counts as infinite, the first of equal
    // maxima wins
    let mut max = vec![f64::NEG_INFINITY; frames];
    let mut worst = vec![0; frames];
    let mut positions = if keep_positions {
        vec![vec![DVec3::ZERO; joints]; frames]
    } else {
        Vec::new()
    };
    for_each_point(bvh, reference, rig, conv, ik, |i, j, err, got| {
        let err = if err.is_nan() { f64::INFINITY } else { err };
        if err > max[i] || j == 0 {
            max[i] = err;
            worst[i] = j;
        }
        if keep_positions {
            positions[i][j] = conv.point(got);
        }
    })
    .map_err(|message| Error::Gltf {
        path: path.to_path_buf(),
        message,
    })?;
    let pct = |x: f64| {
        if height > 0.0 {
            100.0 * x / height
        } else {
            0.0
        }
    };
    Ok(Playback {
        max_pct: max.into_iter().map(pct).collect(),
        worst_joint: worst,
        positions,
    })
}

/// Converts `input` under `settings` and makes its report page (nothing is written).
pub fn report(input: &Path, settings: &Settings) -> Result<Page> {
    let bytes = std::fs::read(input).map_err(|source| Error::Read {
        path: input.to_path_buf(),
        source,
    })?;
    // parsed here with the path for messages; the conversion parses the same bytes again
    let parsed = convert::parse_bvh(&bytes, input, settings.strict)?;
    let name = convert::clip_name(input);
    let converted = convert::convert(&bytes, &name, settings)?;
    let mut report = converted.report;
    report.input = input.display().to_string();
    let src = convert::source(&parsed, settings)?;
    let bvh: &Bvh = &src.bvh;
    let conv = Conversion::new(report.scale, settings.up);
    let rig = Rig::from_slice(&converted.glb, input)?;
    let reference = skeleton::world_positions(bvh);
    let player = Player {
        bvh,
        reference: &reference,
        rig: &rig,
        conv: &conv,
        height: report.height,
        path: input,
    };
    let sampler = play(&player, false, true)?;
    let ik = if rig.ik.is_empty() {
        None
    } else {
        Some(play(&player, true, false)?)
    };
    let original: Vec<Vec<DVec3>> = reference
        .iter()
        .map(|f| f.iter().map(|&p| conv.point(p)).collect())
        .collect();
    let keys = key_times(&rig);
    let inputs = Inputs {
        report: &report,
        bvh,
        original: &original,
        sampler: &sampler,
        ik: ik.as_ref(),
        keys: &keys,
        preview: settings.preview_mesh,
    };
    let html = page(&inputs);
    let thumbnail = thumbnail(&inputs, 90.0);
    Ok(Page {
        html,
        thumbnail,
        glb: converted.glb,
        report,
    })
}

/// The distinct key times of every channel of the file, ascending.
pub fn key_times(rig: &Rig) -> Vec<f32> {
    let mut t: Vec<f32> = rig
        .channels
        .iter()
        .flat_map(|c| c.times.iter().copied())
        .collect();
    t.sort_by(f32::total_cmp);
    t.dedup();
    t
}

/// What the page is drawn from.
struct Inputs<'a> {
    report: &'a Report,
    bvh: &'a Bvh,
    /// BVH FK positions, output space, `[frame][joint]`.
    original: &'a [Vec<DVec3>],
    sampler: &'a Playback,
    ik: Option<&'a Playback>,
    keys: &'a [f32],
    /// The file carries the preview mesh.
    preview: bool,
}

/// A percentage for people: 3 decimals, or scientific when that small.
fn pct(v: f64) -> String {
    if v == 0.0 || v >= 1e-3 {
        format!("{v:.3}%")
    } else {
        format!("{v:.1e}%")
    }
}

/// Raw values, comma-separated, each exactly as Rust prints it (shortest round trip).
fn raw(values: impl IntoIterator<Item = f64>) -> String {
    values
        .into_iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// The indices of the points drawn of a curve of `n` points: all of them when they fit two per
/// pixel, else the first, smallest, largest and last of each bucket (peaks are never lost).
fn thinned(values: &[f64]) -> Vec<usize> {
    let n = values.len();
    let buckets = (PLOT_W as usize).max(1);
    if n <= 2 * buckets {
        return (0..n).collect();
    }
    let mut out = Vec::new();
    for b in 0..buckets {
        let (lo, hi) = (b * n / buckets, ((b + 1) * n / buckets).min(n));
        if lo >= hi {
            continue;
        }
        let range = lo..hi;
        let min = range
            .clone()
            .min_by(|&a, &b| values[a].total_cmp(&values[b]))
            .unwrap_or(lo);
        let max = range
            .max_by(|&a, &b| values[a].total_cmp(&values[b]))
            .unwrap_or(lo);
        let mut pick = [lo, min, max, hi - 1];
        pick.sort_unstable();
        for i in pick {
            if out.last() != Some(&i) {
                out.push(i);
            }
        }
    }
    out
}

/// The time of frame `i` in seconds (as the key times are stored).
fn time(i: usize, frame_time: f64) -> f64 {
    key_time(i, frame_time) as f64
}

/// Left and right edges of the time plots, in pixels.
const LEFT: f64 = 60.0;

/// The time scale of a chart `w` pixels wide.
fn time_scale(w: f64, duration: f64) -> Scale {
    Scale {
        lo: 0.0,
        hi: duration,
        from: LEFT,
        to: w - 20.0,
    }
}

/// Axes, grid and tick labels of one plot area (`x`: time; `y`: values, `from` at the bottom);
/// time tick labels only when `time_labels`.
fn plot_area(s: &mut String, x: &Scale, y: &Scale, time_labels: bool, y_label: &str) {
    svg::axes(s, x.from, y.to, x.to, y.from);
    if time_labels {
        for t in svg::ticks(x.lo, x.hi, 10) {
            svg::text(
                s,
                format!("{:.1}", x.at(t)),
                y.from + 14.0,
                Some("middle"),
                "",
                &format!("{}", round_tick(t)),
            );
        }
        svg::text(
            s,
            (x.from + x.to) / 2.0,
            y.from + 28.0,
            Some("middle"),
            "",
            "time (s)",
        );
    }
    for v in svg::ticks(y.lo, y.hi, 3) {
        svg::text(
            s,
            x.from - 5.0,
            format!("{:.1}", y.at(v) + 4.0),
            Some("end"),
            "",
            &format!("{}", round_tick(v)),
        );
        svg::line(
            s,
            x.from,
            format!("{:.1}", y.at(v)),
            x.to,
            format!("{:.1}", y.at(v)),
            " stroke=\"#eee\"",
        );
    }
    if !y_label.is_empty() {
        let mid = (y.from + y.to) / 2.0;
        svg::text(
            s,
            14,
            format!("{mid:.1}"),
            Some("middle"),
            &format!(" transform=\"rotate(-90 14 {mid:.1})\""),
            y_label,
        );
    }
}

/// A chart's title at the top left and its legend entries in a row at the top right.
fn header(s: &mut String, w: f64, title: &str, legend: &[(&str, &str, String)]) {
    svg::text(s, LEFT, 14.0, None, " font-weight=\"bold\"", title);
    let mut x = w - 20.0;
    for (c, dash, label) in legend.iter().rev() {
        x -= 34.0 + 6.0 * label.chars().count() as f64;
        svg::legend(s, x, 5.0, c, dash, label);
    }
}

/// A tick value without float noise (0.30000000000000004 -> 0.3).
fn round_tick(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// `(lo, hi)` of values with a margin; a flat curve gets a unit-wide range around it.
fn range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    let m = 0.05 * (hi - lo);
    (lo - m, hi + m)
}

/// A curve over frames: the thinned polyline with the raw values in `data-values`.
fn curve(
    s: &mut String,
    x: &Scale,
    y: &Scale,
    frame_time: f64,
    values: &[f64],
    (stroke, dash): (&str, &str),
    attrs: &str,
) {
    let pts: Vec<String> = thinned(values)
        .into_iter()
        .map(|i| {
            let v = if values[i].is_finite() {
                values[i]
            } else {
                y.hi
            };
            format!("{:.1},{:.1}", x.at(time(i, frame_time)), y.at(v))
        })
        .collect();
    let attrs = format!("{attrs} data-values=\"{}\"", raw(values.iter().copied()));
    svg::polyline(s, &pts, stroke, 1.2, dash, &attrs);
}

/// Colour of the key-time marks.
const KEY_COLOR: &str = "#f4a261";

/// Marks of the key times from pixel row `bottom` up to `top`: a faint vertical line each,
/// `class="key"` with the time in `data-t`.
fn key_marks(s: &mut String, x: &Scale, bottom: f64, top: f64, keys: &[f32]) {
    let _ = writeln!(
        s,
        "<g class=\"keys\" stroke=\"{KEY_COLOR}\" stroke-width=\"1\" opacity=\"0.6\">"
    );
    for &t in keys {
        let _ = writeln!(
            s,
            "<line class=\"key\" data-t=\"{t}\" x1=\"{0:.1}\" y1=\"{bottom:.1}\" x2=\"{0:.1}\" y2=\"{top:.1}\"/>",
            x.at(t as f64),
        );
    }
    s.push_str("</g>\n");
}

/// The error-over-time chart.
fn error_chart(inp: &Inputs) -> String {
    let r = inp.report;
    let ft = inp.bvh.frame_time;
    let (w, h) = (PLOT_W + 80.0, 250.0);
    let all = inp
        .sampler
        .max_pct
        .iter()
        .chain(inp.ik.iter().flat_map(|p| &p.max_pct))
        .copied();
    let (_, hi) = range(all);
    let mut s = svg::open(
        w,
        h,
        &format!(
            " class=\"error-chart\" data-max-pct=\"{}\"",
            r.error.sampler.max_pct
        ),
    );
    let x = time_scale(w, r.duration.max(ft));
    let y = Scale {
        lo: 0.0,
        hi: hi.max(1e-6),
        from: h - 40.0,
        to: 28.0,
    };
    plot_area(&mut s, &x, &y, true, "% of height");
    key_marks(&mut s, &x, y.from, y.to, inp.keys);
    curve(
        &mut s,
        &x,
        &y,
        ft,
        &inp.sampler.max_pct,
        (svg::COLORS[1], "none"),
        " class=\"error sampler\"",
    );
    let mut legend = vec![(svg::COLORS[1], "none", "sampler (LINEAR keys)".to_string())];
    if let Some(ik) = inp.ik {
        curve(
            &mut s,
            &x,
            &y,
            ft,
            &ik.max_pct,
            (svg::COLORS[0], "4,3"),
            " class=\"error ik\"",
        );
        legend.push((svg::COLORS[0], "4,3", "sampler + IK pass".to_string()));
    }
    let f = r.error.sampler.max_frame;
    if let Some(&v) = inp.sampler.max_pct.get(f) {
        svg::circle(
            &mut s,
            format!("{:.1}", x.at(time(f, ft))),
            format!("{:.1}", y.at(v.min(y.hi))),
            4.0,
            "none",
            " stroke=\"black\" class=\"worst\"",
            &format!(
                "worst: {} at frame {f}, {}",
                r.error.sampler.max_joint,
                pct(v)
            ),
        );
    }
    legend.push((KEY_COLOR, "none", format!("{} key times", inp.keys.len())));
    header(&mut s, w, "largest joint error per frame", &legend);
    svg::close(&mut s);
    s
}

/// One chart per effector, a row per axis: the original (solid) and the played-back file
/// (dashed), each row on its own scale, the key times across all rows.
fn trajectory_chart(inp: &Inputs, joint: usize, units: &str) -> String {
    let r = inp.report;
    let ft = inp.bvh.frame_time;
    let (w, row) = (PLOT_W + 80.0, 92.0);
    let (top, gap) = (26.0, 8.0);
    let h = top + 3.0 * row + 2.0 * gap + 34.0;
    let axis = |set: &[Vec<DVec3>], k: usize| -> Vec<f64> {
        set.iter()
            .map(|f| f.get(joint).map_or(f64::NAN, |p| p[k]))
            .collect()
    };
    let name = &inp.bvh.joints[joint].name;
    let mut s = svg::open(
        w,
        h,
        &format!(" class=\"trajectory\" data-joint=\"{}\"", esc(name)),
    );
    let x = time_scale(w, r.duration.max(ft));
    let colors = [svg::COLORS[1], svg::COLORS[2], svg::COLORS[0]];
    let bottom = top + 3.0 * row + 2.0 * gap;
    key_marks(&mut s, &x, bottom, top, inp.keys);
    for (k, label) in ["x", "y", "z"].iter().enumerate() {
        let orig = axis(inp.original, k);
        let played = axis(&inp.sampler.positions, k);
        let (lo, hi) = range(orig.iter().chain(&played).copied());
        let row_top = top + k as f64 * (row + gap);
        let y = Scale {
            lo,
            hi,
            from: row_top + row,
            to: row_top,
        };
        plot_area(&mut s, &x, &y, k == 2, &format!("{label} ({units})"));
        curve(
            &mut s,
            &x,
            &y,
            ft,
            &orig,
            (colors[k], "none"),
            &format!(" class=\"original {label}\""),
        );
        curve(
            &mut s,
            &x,
            &y,
            ft,
            &played,
            ("#000000", "3,3"),
            &format!(" class=\"restored {label}\" opacity=\"0.7\""),
        );
    }
    header(
        &mut s,
        w,
        &format!("{name}: world position"),
        &[
            (colors[0], "none", "x".to_string()),
            (colors[1], "none", "y".to_string()),
            (colors[2], "none", "z (solid: original)".to_string()),
            ("#000000", "3,3", "played back".to_string()),
            (KEY_COLOR, "none", format!("{} key times", inp.keys.len())),
        ],
    );
    svg::close(&mut s);
    s
}

/// Up to [`POSES`] frames of largest sampler error, worst first, at least 1/30 of the clip apart.
pub fn worst_frames(max_pct: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..max_pct.len()).collect();
    order.sort_by(|&a, &b| max_pct[b].total_cmp(&max_pct[a]).then(a.cmp(&b)));
    let gap = (max_pct.len() / 30).max(1);
    let mut picked: Vec<usize> = Vec::new();
    for i in order {
        if picked.len() == POSES {
            break;
        }
        if picked.iter().all(|&p| p.abs_diff(i) >= gap) {
            picked.push(i);
        }
    }
    picked
}

/// Where a pose is drawn: front (x right) or side (looking from +x: -z right), y up, the point
/// `centre` at pixel `origin`, `px` pixels per unit.
struct View {
    side: bool,
    centre: DVec3,
    origin: (f64, f64),
    px: f64,
}

impl View {
    fn project(&self, p: DVec3) -> (f64, f64) {
        let c = self.centre;
        let horizontal = if self.side { c.z - p.z } else { p.x - c.x };
        (
            self.origin.0 + horizontal * self.px,
            self.origin.1 - (p.y - c.y) * self.px,
        )
    }
}

/// The middle of the box around two poses (finite points only).
fn centre(a: &[DVec3], b: &[DVec3]) -> DVec3 {
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in a.iter().chain(b).filter(|p| p.is_finite()) {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    if lo.is_finite() && hi.is_finite() {
        (lo + hi) / 2.0
    } else {
        DVec3::ZERO
    }
}

/// Stick figures of the original pose (grey, wide) and the restored one (red, thin) over it,
/// one line per bone; `thickness` scales the strokes.
fn draw_pose(
    s: &mut String,
    parents: &[Option<usize>],
    original: &[DVec3],
    restored: &[DVec3],
    view: &View,
    thickness: f64,
) {
    for (set, stroke, width, class) in [
        (original, "#9a9a9a", 3.2, "original"),
        (restored, svg::COLORS[1], 1.3, "restored"),
    ] {
        let _ = writeln!(
            s,
            "<g class=\"{class}\" stroke=\"{stroke}\" stroke-width=\"{}\" stroke-linecap=\"round\" opacity=\"0.85\">",
            width * thickness
        );
        for (j, parent) in parents.iter().enumerate() {
            let (Some(a), Some(b)) = (set.get(j), parent.and_then(|p| set.get(p))) else {
                continue;
            };
            let ((x1, y1), (x2, y2)) = (view.project(*b), view.project(*a));
            svg::line(
                s,
                format!("{x1:.1}"),
                format!("{y1:.1}"),
                format!("{x2:.1}"),
                format!("{y2:.1}"),
                "",
            );
        }
        s.push_str("</g>\n");
    }
}

/// A small front view of the worst frame's pose, original and restored (for index pages).
fn thumbnail(inp: &Inputs, size: f64) -> String {
    let parents: Vec<Option<usize>> = inp.bvh.joints.iter().map(|j| j.parent).collect();
    let mut s = svg::open(size, size, " class=\"thumbnail\"");
    let f = inp.report.error.sampler.max_frame;
    if let (Some(a), Some(b)) = (inp.original.get(f), inp.sampler.positions.get(f)) {
        let extent = skeleton::extent(a.iter().chain(b).copied()).max(1e-9);
        let view = View {
            side: false,
            centre: centre(a, b),
            origin: (size / 2.0, size / 2.0),
            px: (size - 8.0) / extent,
        };
        draw_pose(&mut s, &parents, a, b, &view, 0.6);
    }
    svg::close(&mut s);
    s
}

/// The strip of poses at the worst frames: per frame a front (x, y) and a side (-z, y) view.
fn pose_strip(inp: &Inputs) -> String {
    let frames = worst_frames(&inp.sampler.max_pct);
    let panel = 150.0;
    let per_row = 3usize;
    let rows = frames.len().div_ceil(per_row).max(1);
    let (w, h) = (
        (2.0 * panel + 12.0) * frames.len().clamp(1, per_row) as f64,
        (panel + 40.0) * rows as f64,
    );
    let parents: Vec<Option<usize>> = inp.bvh.joints.iter().map(|j| j.parent).collect();
    // one scale for every panel: the largest extent of any drawn pose
    let extent = frames
        .iter()
        .flat_map(|&f| [&inp.original[f], &inp.sampler.positions[f]])
        .map(|pts| skeleton::extent(pts.iter().copied()))
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let px = (panel - 16.0) / extent;
    let mut s = svg::open(w, h, " class=\"poses\"");
    for (k, &f) in frames.iter().enumerate() {
        let c = centre(&inp.original[f], &inp.sampler.positions[f]);
        let x0 = (k % per_row) as f64 * (2.0 * panel + 12.0);
        let y0 = (k / per_row) as f64 * (panel + 40.0);
        let joint = inp
            .bvh
            .joints
            .get(inp.sampler.worst_joint[f])
            .map_or("", |j| j.name.as_str());
        for (v, view) in ["front", "side"].iter().enumerate() {
            let ox = x0 + v as f64 * panel + panel / 2.0;
            let oy = y0 + 20.0 + panel / 2.0;
            let _ = writeln!(
                s,
                "<rect x=\"{:.1}\" y=\"{}\" width=\"{}\" height=\"{panel}\" fill=\"#fafafa\" stroke=\"#ddd\"/>",
                x0 + v as f64 * panel,
                y0 + 20.0,
                panel - 4.0
            );
            let at = View {
                side: v == 1,
                centre: c,
                origin: (ox, oy),
                px,
            };
            draw_pose(
                &mut s,
                &parents,
                &inp.original[f],
                &inp.sampler.positions[f],
                &at,
                1.0,
            );
            svg::text(
                &mut s,
                ox,
                y0 + panel + 32.0,
                Some("middle"),
                " fill=\"#666\"",
                view,
            );
        }
        svg::text(
            &mut s,
            x0 + 4.0,
            y0 + 14.0,
            None,
            &format!(" data-frame=\"{f}\""),
            &format!(
                "#{} frame {f} ({:.2} s): {} at {joint}",
                k + 1,
                time(f, inp.bvh.frame_time),
                pct(inp.sampler.max_pct[f])
            ),
        );
    }
    svg::close(&mut s);
    s
}

/// The summary table of the conversion report.
fn summary(inp: &Inputs) -> String {
    let r = inp.report;
    let preview = inp.preview;
    let e = &r.error.sampler;
    let mut rows: Vec<(&str, String)> = vec![
        ("input", r.input.clone()),
        (
            "frames",
            format!("{} at {:.3} fps ({:.3} s)", r.frames, r.fps, r.duration),
        ),
        (
            "keys",
            format!(
                "{} ({}{}): {} key times, {:.1}% removed",
                r.keys.name(),
                match r.keys {
                    bvh2gltf_convert::keys::KeyMode::Features =>
                        format!("{} {}°", r.detector, r.threshold_deg),
                    bvh2gltf_convert::keys::KeyMode::Bounded =>
                        format!("tolerance {}", r.tolerance.clone().unwrap_or_default()),
                    _ => "every frame".to_string(),
                },
                if r.compress == bvh2gltf_convert::settings::Compress::None {
                    String::new()
                } else {
                    format!(", {}", r.compress.name())
                },
                r.kept_frames,
                r.removed_pct
            ),
        ),
        (
            "bytes",
            format!(
                "{} (the file this page played back{})",
                r.bytes,
                if preview {
                    ", with the preview mesh"
                } else {
                    ""
                }
            ),
        ),
        (
            "error (sampler)",
            format!(
                "max {} ({:.3} cm), mean {} of height; worst: {} at frame {}",
                pct(e.max_pct),
                e.max_cm,
                pct(e.mean_pct),
                e.max_joint,
                e.max_frame
            ),
        ),
    ];
    if let Some(ik) = &r.error.ik {
        rows.push((
            "error (sampler + IK)",
            format!(
                "max {} ({:.3} cm), mean {}; worst: {} at frame {}",
                pct(ik.max_pct),
                ik.max_cm,
                pct(ik.mean_pct),
                ik.max_joint,
                ik.max_frame
            ),
        ));
    }
    rows.push((
        "skeleton",
        format!(
            "{} joints + {} End Sites, {:.4} units tall; {}",
            r.joints, r.end_sites, r.height, r.scale_reason
        ),
    ));
    rows.push(("effectors", r.effectors.join(", ")));
    for n in &r.clip {
        rows.push(("clip", n.clone()));
    }
    for w in &r.warnings {
        rows.push(("warning", w.clone()));
    }
    let mut s = format!(
        "<table class=\"summary\" data-max-pct=\"{}\" data-kept-frames=\"{}\" data-frames=\"{}\">\n",
        e.max_pct, r.kept_frames, r.frames
    );
    for (k, v) in rows {
        let _ = writeln!(s, "<tr><th>{}</th><td>{}</td></tr>", esc(k), esc(&v));
    }
    s.push_str("</table>\n");
    s
}

/// The whole page.
fn page(inp: &Inputs) -> String {
    let r = inp.report;
    let units = if r.units_known { "m" } else { "output units" };
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{} - bvh2gltf report</title>\n<style>\nbody {{ font-family: sans-serif; margin: 24px; color: #222; max-width: 980px; }}\nh1 {{ font-size: 20px; }} h2 {{ font-size: 16px; margin-top: 28px; }}\ntable.summary th {{ text-align: left; padding-right: 16px; vertical-align: top; color: #555; font-weight: normal; }}\nsvg {{ display: block; margin: 6px 0; }}\np.note {{ color: #555; font-size: 13px; }}\n</style>\n</head>\n<body>\n",
        esc(&r.name)
    );
    let _ = writeln!(
        s,
        "<h1>{}: {} of {} frames kept, error max {}</h1>",
        esc(&r.name),
        r.kept_frames,
        r.frames,
        pct(r.error.sampler.max_pct)
    );
    s.push_str(&summary(inp));
    s.push_str("<h2>Restoration error over time</h2>\n<p class=\"note\">The largest world-position error of any joint at each frame, between the file as a glTF runtime plays it (LINEAR sampler) and the BVH forward kinematics. Orange lines: key times. Circle: the worst frame.</p>\n");
    s.push_str(&error_chart(inp));
    let _ = writeln!(
        s,
        "<p class=\"worst\">worst joint: <b>{}</b> at frame {} ({})</p>",
        esc(&r.error.sampler.max_joint),
        r.error.sampler.max_frame,
        pct(r.error.sampler.max_pct)
    );
    s.push_str("<h2>Worst frames</h2>\n<p class=\"note\">Stick figures from the BVH forward kinematics (grey, wide) and the played-back file (red, thin), orthographic, front (x right, y up) and side (looking from +x).</p>\n");
    s.push_str(&pose_strip(inp));
    s.push_str("<h2>Effector trajectories</h2>\n<p class=\"note\">World position over time: original solid, played back dashed; orange lines are the key times.</p>\n");
    let mut seen = Vec::new();
    for name in &r.effectors {
        if let Some(j) = inp
            .bvh
            .joints
            .iter()
            .position(|jt| &jt.name == name)
            .filter(|j| !seen.contains(j))
        {
            seen.push(j);
            s.push_str(&trajectory_chart(inp, j, units));
        }
    }
    if seen.is_empty() {
        s.push_str("<p>No effectors (name them with --effectors).</p>\n");
    }
    let _ = writeln!(
        s,
        "<p class=\"note\">Made by {}.</p>\n</body>\n</html>",
        esc(&bvh2gltf_convert::write::generator())
    );
    s
}

/// An index row's content: the report, thumbnail and page link, or why there is none.
type RowResult = std::result::Result<(Report, String, String), String>;

/// What an index page says of one asset beside its figures: passed or failed, and why.
pub type Verdict = Option<(bool, String)>;

/// `build --html` / `check --html`: writes one report page per input of the configuration into
/// the folder `<index stem>.reports/` beside `index` (mirroring the output tree), and `index`
/// itself, a table with a row per asset (frames -> keys, bytes, max error, a thumbnail of its
/// worst frame, the verdict from `verdict` when given) linking to each page. The pages are made
/// from the inputs and their effective settings (conversions in memory, as `build` makes them).
/// A `[[bundle]]` has a row and a page per clip (the clip converted with the bundle's settings,
/// which plays as it does in the joined file), below `<bundle output stem>/`.
/// Returns the number of pages written and of inputs that failed to convert.
pub fn write_index(
    config: &crate::config::Config,
    index: &Path,
    verdict: &(dyn Fn(&str) -> Verdict + Sync),
) -> Result<(usize, usize)> {
    use rayon::prelude::*;
    let plan = crate::inputs::discover(config);
    let stem = index
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "index".to_string());
    let dir_name = format!("{stem}.reports");
    let dir = index.with_file_name(&dir_name);
    // (input, the page's path below the reports folder, the name shown)
    let mut pages: Vec<(&crate::inputs::Input, std::path::PathBuf, String)> = plan
        .inputs
        .iter()
        .map(|inp| {
            (
                inp,
                Path::new(&inp.output).with_extension("html"),
                inp.name.clone(),
            )
        })
        .collect();
    for b in &plan.bundles {
        for clip in &b.clips {
            let name = clip.clip_name();
            pages.push((
                clip,
                Path::new(&b.output)
                    .with_extension("")
                    .join(format!("{name}.html")),
                format!(
                    "{} (clip {name} of {})",
                    clip.name,
                    config.output_name(&b.output)
                ),
            ));
        }
    }
    let rows: Vec<(String, String, RowResult)> = pages
        .par_iter()
        .with_max_len(1)
        .map(|(inp, page_rel, shown)| {
            let done = report(&inp.path, &inp.settings).and_then(|page| {
                let path = dir.join(page_rel);
                if let Some(parent) = path.parent() {
                    std::fs::create_dir_all(parent).map_err(|source| Error::Write {
                        path: parent.to_path_buf(),
                        source,
                    })?;
                }
                bvh2gltf_convert::write::write_atomic(&path, page.html.as_bytes())?;
                let link = format!(
                    "{}/{}",
                    dir_name,
                    page_rel.to_string_lossy().replace('\\', "/")
                );
                Ok((page.report, page.thumbnail, link))
            });
            (
                inp.name.clone(),
                shown.clone(),
                done.map_err(|e| e.to_string()),
            )
        })
        .collect();
    let mut rows = rows;
    for (name, message) in &plan.problems {
        rows.push((name.clone(), name.clone(), Err(message.clone())));
    }
    rows.sort_by(|a, b| a.0.cmp(&b.0));
    let failed = rows.iter().filter(|r| r.2.is_err()).count();
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>bvh2gltf assets ({})</title>\n<style>\nbody {{ font-family: sans-serif; margin: 24px; color: #222; }}\ntable {{ border-collapse: collapse; }}\ntd, th {{ padding: 4px 10px; border-bottom: 1px solid #eee; text-align: left; vertical-align: middle; }}\ntd.n {{ text-align: right; }} .fail {{ color: #c0392b; }} .pass {{ color: #27ae60; }}\nsvg {{ display: block; }}\n</style>\n</head>\n<body>\n<h1>{} assets, {} failed to convert</h1>\n<p>Configuration: {}. Each row links to the asset's report.</p>\n<table class=\"assets\">\n<tr><th>worst frame</th><th>input</th><th>frames &#8594; keys</th><th>bytes (GLB)</th><th>max error</th><th>worst joint</th><th>verdict</th></tr>\n",
        esc(&config.describe()),
        rows.len(),
        failed,
        esc(&config.describe())
    );
    for (name, shown, row) in &rows {
        let v = match verdict(name) {
            Some((true, _)) => "<span class=\"pass\">pass</span>".to_string(),
            Some((false, why)) => format!("<span class=\"fail\">FAIL</span> {}", esc(&why)),
            None => String::new(),
        };
        match row {
            Ok((r, thumb, link)) => {
                let _ = writeln!(
                    s,
                    "<tr data-max-pct=\"{}\"><td><a href=\"{}\">{}</a></td><td><a href=\"{}\">{}</a></td><td class=\"n\">{} &#8594; {}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td><td>{v}</td></tr>",
                    r.error.sampler.max_pct,
                    esc(link),
                    thumb.trim_end(),
                    esc(link),
                    esc(shown),
                    r.frames,
                    r.kept_frames,
                    r.bytes,
                    pct(r.error.sampler.max_pct),
                    esc(&r.error.sampler.max_joint)
                );
            }
            Err(e) => {
                let _ = writeln!(
                    s,
                    "<tr><td></td><td>{}</td><td colspan=\"4\" class=\"fail\">not converted: {}</td><td>{v}</td></tr>",
                    esc(shown),
                    esc(e)
                );
            }
        }
    }
    let _ = writeln!(
        s,
        "</table>\n<p>Made by {}.</p>\n</body>\n</html>",
        esc(&bvh2gltf_convert::write::generator())
    );
    if let Some(parent) = index.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| Error::Write {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    bvh2gltf_convert::write::write_atomic(index, s.as_bytes())?;
    Ok((rows.len() - failed, failed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_every_peak_and_both_ends() {
        let v: Vec<f64> = (0..10_000).map(|i| ((i * 7919) % 1000) as f64).collect();
        let kept = thinned(&v);
        assert!(kept.len() < v.len() / 2);
        assert_eq!((kept[0], *kept.last().unwrap()), (0, 9_999));
        let max = v.iter().copied().fold(f64::MIN, f64::max);
        assert!(kept.iter().any(|&i| v[i] == max));
        assert!(kept.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(thinned(&v[..100]).len(), 100);
    }

    #[test]
    fn worst_frames_are_apart_and_worst_first() {
        let mut v = vec![0.0; 300];
        v[100] = 5.0;
        v[101] = 4.9; // too close to 100
        v[200] = 3.0;
        assert_eq!(&worst_frames(&v)[..2], &[100, 200]);
        assert!(!worst_frames(&v).contains(&101));
        assert_eq!(worst_frames(&v).len(), POSES);
    }
}

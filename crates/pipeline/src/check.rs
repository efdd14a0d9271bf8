//! `check`: the CI gate. For every input: its output exists and is up to date (manifest: input
//! hash, settings hash, tool version, output hashes); the output is structurally valid
//! ([`super::validate`]); and the figures re-measured from the source, on the output file's own
//! bytes, are within the `[check]` budgets.
//!
//! The restoration error is measured as `convert` measures it ([`bvh2gltf_convert::convert::measure_output`]):
//! the written file is played back by the runtime and compared with the BVH forward kinematics at
//! every frame; the removed share counts the keys of every channel in the file against frames x
//! channels (`kept_frames` is the number of distinct key times); bytes per second divide the
//! output size by the clip length (first to last frame; one frame time for a one-frame clip). An
//! asset made with bounded keys also fails when its error exceeds the tolerance it was made for.
//!
//! A `[[bundle]]` gives one verdict per clip: the bundle's freshness (any of its inputs or its
//! settings changed) applies to every clip; each clip's animation is measured against its own BVH
//! and the budgets apply to it alone. A clip's `bytes` are the file's, shared over the clips in
//! proportion to the key data each animation reads.

use std::path::Path;
use std::time::Instant;

use rayon::prelude::*;

use super::config::{Budgets, Config};
use super::inputs::{self, Input};
use super::manifest::{self, Manifest};
use super::validate;
use super::{paths, PipelineError, Result};
use bvh2gltf_convert::convert::{self as conversion, measure_output_clip, parse_bvh, removed_pct};
use bvh2gltf_convert::measure::ErrorReport;

/// Figures re-measured from an input and its output file.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Measured {
    /// BVH frames.
    pub frames: usize,
    /// Distinct key times in the output.
    pub kept_frames: usize,
    /// Share of (frames x animated channels) not stored as keys, in %; with keys at the same
    /// times on every channel, `100 * (frames - kept_frames) / frames`.
    pub removed_pct: f64,
    /// Clip length in seconds (first to last frame).
    pub duration: f64,
    /// Output size (all files).
    pub bytes: u64,
    /// `bytes` per second of animation.
    pub bytes_per_second: f64,
    /// Skeleton height in BVH units.
    pub height: f64,
    /// Output units per BVH unit.
    pub scale: f64,
    /// False when the output's units are unknown (`scale = "auto"` kept 1): `max_cm` is then
    /// not centimetres, and the text gives BVH units.
    pub units_known: bool,
    /// Restoration error of the output file against the BVH.
    pub error: ErrorReport,
}

impl Measured {
    /// The largest error as a length: centimetres, or BVH units when the units are unknown.
    pub fn max_length(&self, decimals: usize) -> String {
        if self.units_known {
            format!("{:.*} cm", decimals, self.error.sampler.max_cm)
        } else {
            format!(
                "{:.*} units",
                decimals + 2,
                self.error.sampler.max_cm / 100.0 / self.scale
            )
        }
    }
}

/// The verdict on one asset.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Asset {
    /// The input, relative to the configuration's folder.
    pub input: String,
    /// The output, relative to the configuration's folder.
    pub output: String,
    /// The animation of a `[[bundle]]` output this row is about (absent for a single file).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clip: Option<String>,
    /// True when every check passed.
    pub pass: bool,
    /// Why it failed, one reason per check (empty when it passed).
    pub reasons: Vec<String>,
    /// What passed but deserves a look (an output in unknown units), one line each.
    pub warnings: Vec<String>,
    /// Seconds spent checking it.
    pub seconds: f64,
    /// The figures measured now (None when the output could not be measured).
    pub measured: Option<Measured>,
    /// The conversion report recorded by `build` (None when there is no manifest entry).
    pub report: Option<serde_json::Value>,
}

impl Asset {
    /// One line for the text output.
    pub fn line(&self) -> String {
        let head = match &self.clip {
            Some(c) => format!("{} -> {} (clip {c})", self.input, self.output),
            None => format!("{} -> {}", self.input, self.output),
        };
        match (&self.measured, self.pass) {
            (Some(m), true) => format!(
                "ok   {head}: error max {:.3}% of height ({}), {}/{} frames kept ({:.1}% removed), {:.0} bytes/s",
                m.error.sampler.max_pct,
                m.max_length(2),
                m.kept_frames,
                m.frames,
                m.removed_pct,
                m.bytes_per_second
            ),
            (_, true) => format!("ok   {head}"),
            (_, false) => format!("FAIL {head}: {}", self.reasons.join("; ")),
        }
    }
}

impl Asset {
    /// Every measured figure in one line (JUnit `<system-out>`, `check --verbose`).
    pub fn figures(&self) -> String {
        match &self.measured {
            Some(m) => format!(
                "output {}{}: {}/{} frames kept ({:.2}% removed), {} bytes ({:.0} bytes/s over {:.3} s), error max {:.4}% of height ({}, frame {}, {}), mean {:.4}%",
                self.output,
                self.clip
                    .as_ref()
                    .map_or(String::new(), |c| format!(" (clip {c})")),
                m.kept_frames,
                m.frames,
                m.removed_pct,
                m.bytes,
                m.bytes_per_second,
                m.duration,
                m.error.sampler.max_pct,
                m.max_length(3),
                m.error.sampler.max_frame,
                m.error.sampler.max_joint,
                m.error.sampler.mean_pct
            ),
            None => format!("output {}: not measured", self.output),
        }
    }
}

/// The result of `check`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CheckReport {
    /// `bvh2gltf <version>`.
    pub tool: String,
    /// The configuration file (or "built-in defaults").
    pub config: String,
    /// The output root as written.
    pub output_root: String,
    /// The budgets applied.
    pub budgets: Budgets,
    /// Assets that passed.
    pub passed: usize,
    /// Assets that failed.
    pub failed: usize,
    /// Wall time in seconds.
    pub seconds: f64,
    /// One verdict per input, sorted.
    pub assets: Vec<Asset>,
    /// Outputs in the manifest whose input is gone, relative to the configuration's folder (not
    /// failures; `build` removes them).
    pub stale: Vec<String>,
}

impl CheckReport {
    /// True when every asset passed.
    pub fn ok(&self) -> bool {
        self.failed == 0
    }

    /// The closing line.
    pub fn summary(&self) -> String {
        format!(
            "check: {} passed, {} failed of {} assets in {:.2} s",
            self.passed,
            self.failed,
            self.assets.len(),
            self.seconds
        )
    }
}

/// Checks every input of the configuration with `jobs` worker threads (None: one per core).
pub fn check(config: &Config, jobs: Option<usize>) -> Result<CheckReport> {
    let start = Instant::now();
    let (manifest, warning) = Manifest::load(&config.output_root);
    let plan = inputs::discover(config);
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(j) = jobs.filter(|&j| j > 0) {
        builder = builder.num_threads(j);
    }
    let pool = builder.build().map_err(|e| PipelineError::Io {
        path: config.output_root.clone(),
        what: "cannot start worker threads".into(),
        source: e.into(),
    })?;
    let mut jobs = plan.jobs();
    // Largest inputs first (as `build` does), so a big file does not start last and leave the
    // other workers idle; the verdicts are sorted below.
    let size = |i: &Input| {
        let bytes = |p: &std::path::Path| std::fs::metadata(p).map_or(0, |m| m.len());
        bytes(&i.path) + i.clips.iter().map(|c| bytes(&c.path)).sum::<u64>()
    };
    jobs.sort_by_cached_key(|i| std::cmp::Reverse(size(i)));
    let mut assets: Vec<Asset> = pool.install(|| {
        jobs.par_iter()
            .with_max_len(1)
            .flat_map_iter(|inp| {
                if inp.is_bundle() {
                    check_bundle(config, &manifest, warning.as_deref(), inp)
                } else {
                    vec![check_one(config, &manifest, warning.as_deref(), inp)]
                }
            })
            .collect()
    });
    for (input, message) in &plan.problems {
        assets.push(Asset {
            input: input.clone(),
            output: String::new(),
            clip: None,
            pass: false,
            reasons: vec![message.clone()],
            warnings: Vec::new(),
            seconds: 0.0,
            measured: None,
            report: None,
        });
    }
    assets.sort_by(|a, b| (&a.input, &a.output).cmp(&(&b.input, &b.output)));
    // As `build` decides: outputs of inputs that exist but have a problem are not stale.
    let stale = manifest
        .entries
        .iter()
        .filter(|(k, e)| !plan.claims(k, &e.input))
        .map(|(k, _)| config.output_name(k))
        .collect();
    let failed = assets.iter().filter(|a| !a.pass).count();
    Ok(CheckReport {
        tool: bvh2gltf_convert::write::generator(),
        config: config.describe(),
        output_root: config.output_written.clone(),
        budgets: config.budgets.clone(),
        passed: assets.len() - failed,
        failed,
        seconds: start.elapsed().as_secs_f64(),
        assets,
        stale,
    })
}

/// Checks one input against its output.
fn check_one(config: &Config, manifest: &Manifest, warning: Option<&str>, inp: &Input) -> Asset {
    let start = Instant::now();
    let entry = manifest.entries.get(&inp.output);
    let mut reasons = Vec::new();
    let (measured, report) = match inspect(config, entry, warning, inp, &mut reasons) {
        Some(m) => {
            budgets(&config.budgets, &m, &mut reasons);
            (Some(m), entry.map(|e| e.report.clone()))
        }
        None => (None, entry.map(|e| e.report.clone())),
    };
    Asset {
        input: inp.name.clone(),
        output: config.output_name(&inp.output),
        clip: None,
        pass: reasons.is_empty(),
        reasons,
        warnings: units_warning(inp, measured.as_ref()),
        seconds: start.elapsed().as_secs_f64(),
        measured,
        report,
    }
}

/// The warning of an output in unknown units, if it is one.
fn units_warning(inp: &Input, measured: Option<&Measured>) -> Vec<String> {
    match measured {
        Some(m) if !m.units_known => vec![format!(
            "{}: units unknown: scale 1 was kept (no unit makes the skeleton, {:.4} units, a human height), so lengths are BVH units; set scale in pipeline.toml",
            inp.name, m.height
        )],
        _ => Vec::new(),
    }
}

/// Checks one `[[bundle]]`: one verdict per clip.
fn check_bundle(
    config: &Config,
    manifest: &Manifest,
    warning: Option<&str>,
    bundle: &Input,
) -> Vec<Asset> {
    let start = Instant::now();
    let entry = manifest.entries.get(&bundle.output);
    // what holds for every clip: the bundle's freshness
    let mut common = Vec::new();
    let mut fresh = true;
    match super::build::read_sha256(bundle) {
        Err(m) => {
            common.push(m);
            fresh = false;
        }
        Ok((sha, _, clips)) => {
            if let Some(why) = manifest::source_staleness(entry, bundle, &sha) {
                let why = match (entry, warning) {
                    (Some(e), _) if why == "inputs changed" => {
                        manifest::clips_difference(&e.inputs, &clips)
                    }
                    (None, Some(w)) => format!("{why} ({w})"),
                    _ => why,
                };
                common.push(format!("out of date: {why}; run `bvh2gltf build`"));
                fresh = false;
            }
        }
    }
    if fresh {
        if let Some(why) = entry
            .and_then(|e| manifest::output_staleness(e, bundle, config.format, &config.output_root))
        {
            common.push(format!("out of date: {why}; run `bvh2gltf build`"));
        }
    }
    bundle
        .clips
        .iter()
        .enumerate()
        .map(|(k, clip)| {
            let mut reasons = common.clone();
            let name = clip.clip_name();
            let measured = if fresh {
                match std::fs::read(&clip.path) {
                    Ok(source) => examine(config, entry, clip, &source, Some(&name), &mut reasons),
                    Err(e) => {
                        reasons.push(format!("cannot read {}: {e}", clip.path.display()));
                        None
                    }
                }
            } else {
                None
            };
            if let Some(m) = &measured {
                budgets(&config.budgets, m, &mut reasons);
            }
            let report =
                entry.and_then(|e| e.report.as_array().and_then(|list| list.get(k)).cloned());
            Asset {
                input: clip.name.clone(),
                output: config.output_name(&bundle.output),
                clip: Some(name),
                pass: reasons.is_empty(),
                reasons,
                warnings: units_warning(clip, measured.as_ref()),
                seconds: start.elapsed().as_secs_f64(),
                measured,
                report,
            }
        })
        .collect()
}

/// Freshness, structure and measurement; returns the figures when the output could be measured.
fn inspect(
    config: &Config,
    entry: Option<&manifest::Entry>,
    warning: Option<&str>,
    inp: &Input,
    reasons: &mut Vec<String>,
) -> Option<Measured> {
    let root = &config.output_root;
    let source = match std::fs::read(&inp.path) {
        Ok(b) => b,
        Err(e) => {
            reasons.push(format!("cannot read {}: {e}", inp.path.display()));
            return None;
        }
    };
    let sha = manifest::sha256(&source);
    // An output made from other bytes or settings says nothing about this input: stop there.
    if let Some(why) = manifest::source_staleness(entry, inp, &sha) {
        let why = match (entry, warning) {
            (None, Some(w)) => format!("{why} ({w})"),
            _ => why,
        };
        reasons.push(format!("out of date: {why}; run `bvh2gltf build`"));
        return None;
    }
    // A damaged output is still examined, to say what is wrong with it.
    if let Some(why) = entry.and_then(|e| manifest::output_staleness(e, inp, config.format, root)) {
        reasons.push(format!("out of date: {why}; run `bvh2gltf build`"));
    }
    examine(config, entry, inp, &source, None, reasons)
}

/// Structure and measurement of an output whose source bytes are `source`: of its animation
/// named `clip` (a bundle's), or of its only one.
fn examine(
    config: &Config,
    entry: Option<&manifest::Entry>,
    inp: &Input,
    source: &[u8],
    clip: Option<&str>,
    reasons: &mut Vec<String>,
) -> Option<Measured> {
    let root = &config.output_root;
    let parsed = match parse_bvh(source, Path::new(&inp.name), inp.settings.strict) {
        Ok(b) => b,
        Err(e) => {
            reasons.push(e.to_string());
            return None;
        }
    };
    // The output holds the clip the settings make of the source (position convention, ...).
    let src = match conversion::source(&parsed, &inp.settings) {
        Ok(s) => s,
        Err(e) => {
            reasons.push(e.to_string());
            return None;
        }
    };
    let bvh: &bvh2gltf_bvh::Bvh = &src.bvh;
    // The files recorded (a `.bin` has a content-derived name), or else those expected.
    let files: Vec<String> = match entry {
        Some(e) => e.files.keys().cloned().collect(),
        None => inp.output_files(config.format),
    };
    let mut bytes = 0u64;
    for f in &files {
        match paths::existing(root, f).and_then(|p| {
            std::fs::metadata(&p).map_err(|e| format!("no output {}: {e}", p.display()))
        }) {
            Ok(m) => bytes += m.len(),
            Err(m) => {
                reasons.push(m);
                return None;
            }
        }
    }
    let out = match paths::existing(root, &inp.output) {
        Ok(p) => p,
        Err(m) => {
            reasons.push(m);
            return None;
        }
    };
    let data = match std::fs::read(&out) {
        Ok(d) => d,
        Err(e) => {
            reasons.push(format!("cannot read {}: {e}", out.display()));
            return None;
        }
    };
    let structure = match validate::validate(&out, &data, bvh) {
        Ok(s) => s,
        Err(problems) => {
            reasons.extend(problems.into_iter().map(|p| format!("invalid output: {p}")));
            return None;
        }
    };
    // the animation measured, and its share of the file's bytes
    let (k, counts) = match clip {
        None => (
            0,
            validate::ClipStructure {
                name: String::new(),
                distinct_times: structure.distinct_times,
                stored_keys: structure.stored_keys,
                channels: structure.channels,
                data_bytes: 0,
            },
        ),
        Some(name) => match structure.clips.iter().position(|c| c.name == name) {
            Some(k) => {
                let all: u64 = structure.clips.iter().map(|c| c.data_bytes).sum();
                let own = structure.clips[k].data_bytes;
                if all > 0 {
                    bytes = (bytes as f64 * own as f64 / all as f64).round() as u64;
                }
                (k, structure.clips[k].clone())
            }
            None => {
                reasons.push(format!("invalid output: it has no animation `{name}`"));
                return None;
            }
        },
    };
    let m = match measure_output_clip(&src, &data, k, &inp.settings, Path::new(&out)) {
        Ok(m) => m,
        Err(e) => {
            reasons.push(format!("cannot measure the output: {e}"));
            return None;
        }
    };
    // A bounded asset carries its own contract: the tolerance it was built for.
    if let Some(bound) = m.tolerance_units {
        let got = m.max_error_units();
        if !at_most(got, bound) {
            reasons.push(format!(
                "error max {got:.4e} ({:.4}% of height, at frame {}, {}) exceeds its tolerance {} ({bound:.4e} output units)",
                m.error.sampler.max_pct,
                m.error.sampler.max_frame,
                m.error.sampler.max_joint,
                inp.settings.tolerance
            ));
        }
    }
    let frames = bvh.frames;
    if counts.distinct_times > frames {
        reasons.push(format!(
            "invalid output: {} key times for {frames} frames",
            counts.distinct_times
        ));
    }
    let kept = counts.distinct_times.min(frames);
    let slots = frames * counts.channels;
    let duration = bvh.duration();
    let length = if duration > 0.0 {
        duration
    } else {
        bvh.frame_time
    };
    Some(Measured {
        frames,
        kept_frames: kept,
        removed_pct: removed_pct(slots, counts.stored_keys.min(slots)),
        duration,
        bytes,
        bytes_per_second: if length > 0.0 {
            bytes as f64 / length
        } else {
            0.0
        },
        height: m.height,
        scale: m.scale,
        units_known: m.units_known,
        error: m.error,
    })
}

/// `x <= max`, false when either is NaN (a NaN figure never passes a budget).
fn at_most(x: f64, max: f64) -> bool {
    x <= max
}

/// Adds a reason for every budget the figures exceed.
fn budgets(b: &Budgets, m: &Measured, reasons: &mut Vec<String>) {
    let e = &m.error.sampler;
    let at = format!("at frame {}, {}", e.max_frame, e.max_joint);
    if let Some(max) = b.max_error_pct {
        if !at_most(e.max_pct, max) {
            reasons.push(format!(
                "error max {:.4}% of height ({at}) exceeds max_error_pct = {max}",
                e.max_pct
            ));
        }
    }
    if let Some(max) = b.max_error_cm {
        if !at_most(e.max_cm, max) {
            reasons.push(format!(
                "error max {:.3} cm ({at}) exceeds max_error_cm = {max}",
                e.max_cm
            ));
        }
    }
    if let Some(min) = b.min_removed_pct {
        if !at_most(min, m.removed_pct) {
            reasons.push(format!(
                "{:.1}% of frames removed ({}/{} kept) is below min_removed_pct = {min}",
                m.removed_pct, m.kept_frames, m.frames
            ));
        }
    }
    if let Some(max) = b.max_bytes_per_second {
        if !at_most(m.bytes_per_second, max) {
            reasons.push(format!(
                "{:.0} bytes per second ({} bytes over {:.3} s) exceeds max_bytes_per_second = {max}",
                m.bytes_per_second, m.bytes, m.duration
            ));
        }
    }
}

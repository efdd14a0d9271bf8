//! One conversion end to end: read -> parse -> units -> key selection -> model -> encode -> measure -> write.
//!
//! The measurement re-reads the encoded bytes with [`bvh2gltf_runtime::Rig`] (the `gltf` crate) and
//! compares them with the BVH forward kinematics at every original frame.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::animation::{self, Model};
use crate::bounded;
use crate::effectors::{self, Effector};
use crate::error::{Error, Result};
use crate::keys::{self, KeyMode, Space};
use crate::measure::{self, ErrorStats};
use crate::settings::{Compress, Settings};
use crate::units::{choose_scale, Conversion, ScaleChoice, UpAxis};
use crate::write::{self, Format};
use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_bvh::Bvh;
use bvh2gltf_bvh::{parse, ParseOptions};
use bvh2gltf_runtime::Rig;

/// Restoration error figures of a conversion report.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct ErrorReport {
    /// Error of the runtime's LINEAR sampler alone, against the BVH forward kinematics.
    pub sampler: ErrorStats,
    /// Error after the IK pass (null when the file has no IK targets).
    pub ik: Option<ErrorStats>,
}

/// What a conversion did and measured (`--report json` prints this).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct Report {
    /// Input path.
    pub input: String,
    /// Output path.
    pub output: String,
    /// Output form.
    pub format: Format,
    /// Joints (End Sites not counted).
    pub joints: usize,
    /// End Sites.
    pub end_sites: usize,
    /// BVH frames.
    pub frames: usize,
    /// Frames kept as keys.
    pub kept_frames: usize,
    /// One human-readable line describing a conversion.
    /// Share of frames removed, in % (the paper's Table 1 measure).
    pub removed_pct: f64,
    /// Frames per second of the source.
    pub fps: f64,
    /// Clip duration in seconds.
    pub duration: f64,
    /// Key selection mode.
    pub keys: KeyMode,
    /// Feature detector (used with `keys: features`).
    pub detector: String,
    /// Direction-change threshold in degrees (used with `keys: features`).
    pub threshold_deg: f64,
    /// Space of the effector trajectories (used with `keys: features`).
    pub space: Space,
    /// Effector joints watched by the detector (and given IK targets).
    pub effectors: Vec<String>,
    /// Whether the output carries IK targets.
    pub ik_targets: bool,
    /// Skeleton height in BVH units (largest rest-pose extent).
    pub height: f64,
    /// Output units per BVH unit.
    pub scale: f64,
    /// Why that scale.
    pub scale_reason: String,
    /// Source up axis.
    pub up: UpAxis,
    /// Output size in bytes (both files for `.gltf` + `.bin`).
    pub bytes: u64,
    /// Wall time of the conversion in seconds.
    pub seconds: f64,
    /// Restoration error against the BVH forward kinematics.
    pub error: ErrorReport,
    /// Oddities of the input that were accepted, one line each.
    pub warnings: Vec<String>,
    /// The bound of `keys: bounded` as given (`0.1%`, `2mm`); null in the other modes.
    pub tolerance: Option<String>,
    /// The same bound in output units (metres when the output is in metres); null in the other modes.
    pub tolerance_units: Option<f64>,
    /// Figures of the bounded fit (keys per kind, tracks, fit rounds); null in the other modes.
    pub bounded: Option<bounded::Stats>,
}

impl Report {
    /// One human-readable line describing the conversion.
    pub fn summary_line(&self) -> String {
        let r = self;
        let ik = match &r.error.ik {
            Some(e) => format!(", with IK max {} mean {}", pct(e.max_pct), pct(e.mean_pct)),
            None => String::new(),
        };
        format!(
            "{} -> {}: {} joints, {}/{} frames kept ({:.1}% removed), {} bytes; error max {} ({:.3} cm) mean {} of height{ik}; scale {} ({}); {:.3}s",
            r.input,
            r.output,
            r.joints,
            r.kept_frames,
            r.frames,
            r.removed_pct,
            r.bytes,
            pct(r.error.sampler.max_pct),
            r.error.sampler.max_cm,
            pct(r.error.sampler.mean_pct),
            r.scale,
            r.scale_reason,
            r.seconds
        )
    }
}

/// A percentage with 3 decimals, or in scientific notation when it is that small.
fn pct(v: f64) -> String {
    if v == 0.0 || v >= 1e-3 {
        format!("{v:.3}%")
    } else {
        format!("{v:.1e}%")
    }
}

/// Share of frames removed, in % (the paper's Table 1 measure); 0 for an empty clip.
pub fn removed_pct(frames: usize, kept: usize) -> f64 {
    if frames > 0 {
        100.0 * frames.saturating_sub(kept) as f64 / frames as f64
    } else {
        0.0
    }
}

/// Reads and parses a BVH file; parse errors carry the path, line and column.
pub fn read_bvh(path: &Path, strict: bool) -> Result<Bvh> {
    let text = std::fs::read(path).map_err(|source| Error::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, &ParseOptions { strict }).map_err(|source| Error::Parse {
        path: path.to_path_buf(),
        source,
    })
}

/// A clip ready to encode: the model and the choices made.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The scene model.
    pub model: Model,
    /// Kept frame indices.
    pub kept: Vec<usize>,
    /// The BVH-to-glTF conversion used.
    pub conversion: Conversion,
    /// The scale decision.
    pub scale: ScaleChoice,
    /// Skeleton height in BVH units.
    pub height: f64,
    /// The effectors watched (and given IK targets when asked).
    pub effectors: Vec<Effector>,
    /// Figures of the bounded fit (`keys: bounded` only).
    pub bounded: Option<bounded::Stats>,
}

/// Converts a parsed BVH into an output model (no I/O); fails only on unknown `--effectors` names.
pub fn convert_bvh(bvh: &Bvh, name: &str, settings: &Settings) -> Result<Prepared> {
    let height = skeleton::height(bvh);
    let scale = choose_scale(settings.scale, skeleton::body_size(bvh));
    let conversion = Conversion::new(scale.factor, settings.up);
    let effectors = match &settings.effectors {
        Some(names) => effectors::from_names(bvh, names).map_err(Error::Usage)?,
        None => effectors::detect(bvh),
    };
    if settings.keys == KeyMode::Bounded {
        if settings.ik_targets {
            return Err(Error::Usage(
                "--ik-targets cannot be combined with --keys bounded".to_string(),
            ));
        }
        let opts = bounded::Options {
            tolerance: settings.tolerance.output_units(height, conversion.scale),
            seed: Vec::new(),
            margin: bounded::DEFAULT_MARGIN,
        };
        let out = bounded::build(bvh, &conversion, name, &opts).map_err(Error::Encode)?;
        return Ok(Prepared {
            model: out.model,
            kept: out.key_frames,
            conversion,
            scale,
            height,
            effectors,
            bounded: Some(out.stats),
        });
    }
    let kept = keys::select(
        bvh,
        settings.keys,
        &effectors,
        settings.space,
        &settings.detection,
        height,
    );
    let ik: &[Effector] = if settings.ik_targets { &effectors } else { &[] };
    let model = animation::build(bvh, &conversion, &kept, name, ik);
    Ok(Prepared {
        model,
        kept,
        conversion,
        scale,
        height,
        effectors,
        bounded: None,
    })
}

/// Measures encoded GLB bytes against the BVH forward kinematics: the sampler alone, and with the
/// IK pass when the file has IK chains.
pub fn measure_glb(
    bvh: &Bvh,
    glb: &[u8],
    conv: &Conversion,
    height: f64,
    path: &Path,
) -> Result<ErrorReport> {
    let rig = Rig::from_slice(glb, path)?;
    let reference = skeleton::world_positions(bvh);
    let err = |message| Error::Gltf {
        path: path.to_path_buf(),
        message,
    };
    let sampler = measure::compare_with(bvh, &reference, &rig, conv, height, false).map_err(err)?;
    let ik = if rig.ik.is_empty() {
        None
    } else {
        Some(measure::compare_with(bvh, &reference, &rig, conv, height, true).map_err(err)?)
    };
    Ok(ErrorReport { sampler, ik })
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// The animation name for an input path: its file stem.
pub fn clip_name(input: &Path) -> String {
    input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "animation".to_string())
}

/// A conversion done in memory: the GLB bytes and the report.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct Converted {
    /// The GLB file.
    pub glb: Vec<u8>,
    /// What was done and measured (`output` is the clip name with `.glb`).
    pub report: Report,
}

/// Parses BVH bytes; errors carry `name` (a path or a label), line and column.
pub fn parse_bvh(bytes: &[u8], name: &Path, strict: bool) -> Result<Bvh> {
    parse(bytes, &ParseOptions { strict }).map_err(|source| Error::Parse {
        path: name.to_path_buf(),
        source,
    })
}

/// Converts BVH bytes to a GLB in memory: parse, select keys, encode and measure, as
/// [`convert_file`] does without touching the file system.
///
/// ```
/// use bvh2gltf_convert::{convert::convert, keys::KeyMode, Settings};
///
/// let bvh = b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n \
///             End Site\n {\n  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 3\nFrame Time: 0.1\n\
///             0 0 0\n1 0 0\n2 0 0\n";
/// let mut settings = Settings::default();
/// settings.keys = KeyMode::All;
/// let out = convert(bvh, "slide", &settings).unwrap();
/// assert_eq!(&out.glb[..4], b"glTF");
/// assert_eq!(out.report.frames, 3);
/// assert!(out.report.error.sampler.max_pct < 1e-3);
/// ```
pub fn convert(bvh: &[u8], name: &str, settings: &Settings) -> Result<Converted> {
    let start = Instant::now();
    let output = PathBuf::from(format!("{name}.glb"));
    let parsed = parse_bvh(bvh, Path::new(name), settings.strict)?;
    let done = encode_measured(&parsed, name, settings, &output)?;
    let bytes = done.glb.len() as u64;
    let report = done.report(&parsed, settings, name, &output, Format::Glb, bytes, start);
    Ok(Converted {
        glb: done.glb,
        report,
    })
}

/// An encoded, measured clip before it is written.
struct Measured {
    prepared: Prepared,
    glb: Vec<u8>,
    error: ErrorReport,
    tolerance_units: Option<f64>,
}

/// Selects keys, encodes a GLB and measures it; a bounded file over its bound is an error.
fn encode_measured(bvh: &Bvh, name: &str, settings: &Settings, output: &Path) -> Result<Measured> {
    if settings.compress != Compress::None {
        return Err(Error::Usage(format!(
            "--compress {} is not available yet",
            settings.compress.name()
        )));
    }
    let c = convert_bvh(bvh, name, settings)?;
    let glb = write::glb_bytes(&write::encode(&c.model, None)?)?;
    let error = measure_glb(bvh, &glb, &c.conversion, c.height, output)?;
    let tolerance_units = (settings.keys == KeyMode::Bounded).then(|| {
        settings
            .tolerance
            .output_units(c.height, c.conversion.scale)
    });
    if let Some(bound) = tolerance_units {
        // The final check, on the encoded bytes: a file breaking the bound is never emitted.
        let got = error.sampler.max_pct / 100.0 * c.height * c.conversion.scale;
        if got.is_nan() || got > bound {
            return Err(Error::BoundBroken {
                path: output.to_path_buf(),
                measured: got,
                tolerance: bound,
            });
        }
    }
    Ok(Measured {
        prepared: c,
        glb,
        error,
        tolerance_units,
    })
}

impl Measured {
    /// The conversion report.
    #[allow(clippy::too_many_arguments)]
    fn report(
        &self,
        bvh: &Bvh,
        settings: &Settings,
        input: &str,
        output: &Path,
        format: Format,
        bytes: u64,
        start: Instant,
    ) -> Report {
        let c = &self.prepared;
        let frames = bvh.frames;
        let kept = c.kept.len();
        Report {
            input: input.to_string(),
            output: output.display().to_string(),
            format,
            joints: bvh.joint_count(),
            end_sites: bvh.joints.len() - bvh.joint_count(),
            frames,
            kept_frames: kept,
            removed_pct: match &c.bounded {
                // Per-track keys: the share of (frames x animated tracks) not stored.
                Some(b) => removed_pct(frames * (b.tracks + b.folded), b.keys),
                None => removed_pct(frames, kept),
            },
            fps: 1.0 / bvh.frame_time,
            duration: bvh.duration(),
            keys: settings.keys,
            detector: settings.detection.detector.to_string(),
            threshold_deg: settings.detection.threshold_deg,
            space: settings.space,
            effectors: c
                .effectors
                .iter()
                .map(|e| bvh.joints[e.joint].name.clone())
                .collect(),
            ik_targets: settings.ik_targets,
            height: c.height,
            scale: c.conversion.scale,
            scale_reason: c.scale.reason.clone(),
            up: settings.up,
            bytes,
            seconds: start.elapsed().as_secs_f64(),
            error: self.error.clone(),
            warnings: bvh
                .warnings
                .iter()
                .map(|w| format!("{input}:{}: {}", w.line, w.message))
                .collect(),
            tolerance: self.tolerance_units.map(|_| settings.tolerance.to_string()),
            tolerance_units: self.tolerance_units,
            bounded: c.bounded.clone(),
        }
    }
}

/// Converts `input` to `output` (GLB, or `.gltf` + `.bin`), measures it, and writes it atomically.
///
/// Nothing is written unless everything before the write succeeded.
pub fn convert_file(input: &Path, output: &Path, settings: &Settings) -> Result<Report> {
    let start = Instant::now();
    if same_file(input, output)
        || (Format::from_path(output) == Format::Gltf && same_file(input, &write::bin_path(output)))
    {
        return Err(Error::Usage(format!(
            "output {} would overwrite the input",
            output.display()
        )));
    }
    let bvh = read_bvh(input, settings.strict)?;
    let name = clip_name(input);
    let done = encode_measured(&bvh, &name, settings, output)?;
    let format = Format::from_path(output);
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| Error::Write {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let bytes = match format {
        Format::Glb => {
            write::write_atomic(output, &done.glb)?;
            done.glb.len() as u64
        }
        Format::Gltf => write::write_model(&done.prepared.model, output)?,
    };
    let input = input.display().to_string();
    Ok(done.report(&bvh, settings, &input, output, format, bytes, start))
}

/// Re-measures a written file (GLB bytes) against its BVH under the settings it was made with.
pub fn measure_output(
    bvh: &Bvh,
    glb: &[u8],
    settings: &Settings,
    path: &Path,
) -> Result<Measurement> {
    let height = skeleton::height(bvh);
    let scale = choose_scale(settings.scale, skeleton::body_size(bvh)).factor;
    let conversion = Conversion::new(scale, settings.up);
    let error = measure_glb(bvh, glb, &conversion, height, path)?;
    let tolerance_units =
        (settings.keys == KeyMode::Bounded).then(|| settings.tolerance.output_units(height, scale));
    Ok(Measurement {
        height,
        scale,
        error,
        tolerance_units,
    })
}

/// The figures [`measure_output`] finds.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Measurement {
    /// Skeleton height in BVH units.
    pub height: f64,
    /// Output units per BVH unit.
    pub scale: f64,
    /// Restoration error against the BVH forward kinematics.
    pub error: ErrorReport,
    /// The bound of bounded keys in output units (None in the other modes).
    pub tolerance_units: Option<f64>,
}

impl Measurement {
    /// The largest error in output units.
    pub fn max_error_units(&self) -> f64 {
        self.error.sampler.max_pct / 100.0 * self.height * self.scale
    }
}

/// Default output path for an input: same folder and stem, `.glb`.
pub fn default_output(input: &Path) -> PathBuf {
    input.with_extension("glb")
}

//! One conversion end to end: read -> parse -> units -> key selection -> model -> encode -> measure -> write.
//!
//! The measurement re-reads the encoded bytes with [`bvh2gltf_runtime::Rig`] (the `gltf` crate) and
//! compares them with the BVH forward kinematics at every original frame.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::animation::{self, Model};
use crate::bounded::{self, Tolerance};
use crate::effectors::{self, Effector};
use crate::error::{Error, Result};
use crate::features::FeatureSettings;
use crate::keys::{self, KeyMode, Space};
use crate::measure::{self, ErrorStats};
use crate::units::{choose_scale, Conversion, ScaleChoice, ScaleSetting, UpAxis};
use crate::write::{self, Format};
use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_bvh::Bvh;
use bvh2gltf_bvh::{parse, ParseOptions};
use bvh2gltf_runtime::Rig;

/// Everything that decides the output of a conversion.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// How key frames are chosen.
    pub keys: KeyMode,
    /// Feature detection (detector, threshold, speed floor) for [`KeyMode::Features`].
    pub detection: FeatureSettings,
    /// Where effector trajectories are measured for detection.
    pub space: Space,
    /// Effector joint names; None detects them (see [`crate::effectors`]).
    pub effectors: Option<Vec<String>>,
    /// Write IK target nodes and chain descriptions for a runtime IK pass.
    pub ik_targets: bool,
    /// Output units per BVH unit, or auto.
    pub scale: ScaleSetting,
    /// The source's up axis.
    pub up: UpAxis,
    /// Reject trailing lines after the declared frames instead of warning.
    pub strict: bool,
    /// The world-position bound of [`KeyMode::Bounded`].
    pub tolerance: Tolerance,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings {
            keys: KeyMode::Features,
            detection: FeatureSettings::default(),
            space: Space::default(),
            effectors: None,
            ik_targets: false,
            scale: ScaleSetting::Auto,
            up: UpAxis::Y,
            strict: false,
            tolerance: Tolerance::default(),
        }
    }
}

/// Restoration error figures of a conversion report.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ErrorReport {
    /// Error of the runtime's LINEAR sampler alone, against the BVH forward kinematics.
    pub sampler: ErrorStats,
    /// Error after the IK pass (null when the file has no IK targets).
    pub ik: Option<ErrorStats>,
}

/// What a conversion did and measured (`--report json` prints this).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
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

/// A converted clip in memory: the model, its encoded bytes and the choices made.
#[derive(Clone, Debug)]
pub struct Converted {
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
pub fn convert_bvh(bvh: &Bvh, name: &str, settings: &Settings) -> Result<Converted> {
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
        return Ok(Converted {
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
    Ok(Converted {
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
    let c = convert_bvh(&bvh, &name, settings)?;
    let format = Format::from_path(output);
    let glb = write::glb_bytes(&write::encode(&c.model, None)?)?;
    let error = measure_glb(&bvh, &glb, &c.conversion, c.height, output)?;
    let tolerance_units = (settings.keys == KeyMode::Bounded).then(|| {
        settings
            .tolerance
            .output_units(c.height, c.conversion.scale)
    });
    if let Some(bound) = tolerance_units {
        // The final check, on the written bytes: a file breaking the bound is never emitted.
        let got = error.sampler.max_pct / 100.0 * c.height * c.conversion.scale;
        if got.is_nan() || got > bound {
            return Err(Error::BoundBroken {
                path: output.to_path_buf(),
                measured: got,
                tolerance: bound,
            });
        }
    }
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| Error::Write {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let bytes = match format {
        Format::Glb => {
            write::write_atomic(output, &glb)?;
            glb.len() as u64
        }
        Format::Gltf => write::write_model(&c.model, output)?,
    };
    let frames = bvh.frames;
    let kept = c.kept.len();
    Ok(Report {
        input: input.display().to_string(),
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
        scale_reason: c.scale.reason,
        up: settings.up,
        bytes,
        seconds: start.elapsed().as_secs_f64(),
        error,
        warnings: bvh
            .warnings
            .iter()
            .map(|w| format!("{}:{}: {}", input.display(), w.line, w.message))
            .collect(),
        tolerance: tolerance_units.map(|_| settings.tolerance.to_string()),
        tolerance_units,
        bounded: c.bounded,
    })
}

/// Default output path for an input: same folder and stem, `.glb`.
pub fn default_output(input: &Path) -> PathBuf {
    input.with_extension("glb")
}

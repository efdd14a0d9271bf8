//! One conversion end to end: read -> parse -> units -> key selection -> model -> encode -> measure -> write.
//!
//! The measurement re-reads the encoded bytes with [`crate::restore::Rig`] (the `gltf` crate) and
//! compares them with the BVH forward kinematics at every original frame.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::animation::{self, Model};
use crate::bvh::Bvh;
use crate::error::{Error, Result};
use crate::keys::{self, KeyMode};
use crate::measure::{self, ErrorStats};
use crate::parse::{parse, ParseOptions};
use crate::restore::Rig;
use crate::skeleton;
use crate::units::{choose_scale, Conversion, ScaleChoice, ScaleSetting, UpAxis};
use crate::write::{self, Format};

/// Everything that decides the output of a conversion.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Settings {
    /// How key frames are chosen.
    pub keys: KeyMode,
    /// Output units per BVH unit, or auto.
    pub scale: ScaleSetting,
    /// The source's up axis.
    pub up: UpAxis,
    /// Reject trailing lines after the declared frames instead of warning.
    pub strict: bool,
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
    /// Share of frames removed, in % (the paper's Table 1 measure).
    pub removed_pct: f64,
    /// Frames per second of the source.
    pub fps: f64,
    /// Clip duration in seconds.
    pub duration: f64,
    /// Key selection mode.
    pub keys: KeyMode,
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
}

/// Converts a parsed BVH into an output model (no I/O).
pub fn convert_bvh(bvh: &Bvh, name: &str, settings: &Settings) -> Converted {
    let height = skeleton::height(bvh);
    let scale = choose_scale(settings.scale, skeleton::body_size(bvh));
    let conversion = Conversion::new(scale.factor, settings.up);
    let kept = keys::select(bvh, settings.keys);
    let model = animation::build(bvh, &conversion, &kept, name);
    Converted {
        model,
        kept,
        conversion,
        scale,
        height,
    }
}

/// Measures the sampler error of encoded GLB bytes against the BVH forward kinematics.
pub fn measure_glb(
    bvh: &Bvh,
    glb: &[u8],
    conv: &Conversion,
    height: f64,
    path: &Path,
) -> Result<ErrorStats> {
    let rig = Rig::from_slice(glb, path)?;
    let reference = skeleton::world_positions(bvh);
    measure::compare(bvh, &reference, &rig, conv, height).map_err(|message| Error::Gltf {
        path: path.to_path_buf(),
        message,
    })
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
        return Err(Error::Settings(format!(
            "output {} would overwrite the input",
            output.display()
        )));
    }
    let bvh = read_bvh(input, settings.strict)?;
    let name = clip_name(input);
    let c = convert_bvh(&bvh, &name, settings);
    let format = Format::from_path(output);
    let glb = write::glb_bytes(&write::encode(&c.model, None)?)?;
    let sampler = measure_glb(&bvh, &glb, &c.conversion, c.height, output)?;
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
        removed_pct: if frames > 0 {
            100.0 * (frames - kept) as f64 / frames as f64
        } else {
            0.0
        },
        fps: 1.0 / bvh.frame_time,
        duration: bvh.duration(),
        keys: settings.keys,
        height: c.height,
        scale: c.conversion.scale,
        scale_reason: c.scale.reason,
        up: settings.up,
        bytes,
        seconds: start.elapsed().as_secs_f64(),
        error: ErrorReport { sampler, ik: None },
        warnings: bvh
            .warnings
            .iter()
            .map(|w| format!("{}:{}: {}", input.display(), w.line, w.message))
            .collect(),
    })
}

/// Default output path for an input: same folder and stem, `.glb`.
pub fn default_output(input: &Path) -> PathBuf {
    input.with_extension("glb")
}

//! One conversion end to end: read -> parse -> units -> key selection -> model -> encode -> measure -> write.
//!
//! The measurement re-reads the encoded bytes with [`bvh2gltf_runtime::Rig`] (the `gltf` crate) and
//! compares them with the BVH forward kinematics at every original frame.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::animation::{self, Model, Property};
use crate::bounded;
use crate::bundle;
use crate::clip::{self, Positions, Source};
use crate::contacts;
use crate::effectors::{self, Effector};
use crate::error::{Error, Result};
use crate::keys::{self, KeyMode, Space};
use crate::measure::{self, BytesByKind, ErrorReport};
use crate::settings::{Compress, Effort, Settings};
use crate::units::{choose_scale, Conversion, ScaleChoice, UpAxis};
use crate::write::{self, Format};
use bvh2gltf_bvh::Bvh;
use bvh2gltf_bvh::{parse, ParseOptions};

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
    /// Frames of the clip written (the BVH frames, after --frames/--fps).
    pub frames: usize,
    /// Frames kept as keys.
    pub kept_frames: usize,
    /// One human-readable line describing a conversion.
    /// Share of frames removed, in % (the paper's Table 1 measure).
    pub removed_pct: f64,
    /// Frames per second of the clip written (the source's, or --source-fps/--fps).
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
    /// False when `auto` found no unit and kept scale 1: the `_cm` error figures are then
    /// hundredths of BVH units, not centimetres, and the summary gives BVH units.
    pub units_known: bool,
    /// Source up axis.
    pub up: UpAxis,
    /// The animation's name.
    pub name: String,
    /// What was made of the source: trim, resampling, root motion (empty: written as is).
    pub clip: Vec<String>,
    /// How position channels were read: `replace` or `add`.
    pub positions: Positions,
    /// Why that convention.
    pub positions_reason: String,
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
    /// How hard the bounded fit worked (`fast` or `best`); null in the other modes.
    pub effort: Option<Effort>,
    /// Figures of the bounded fit (keys per kind, tracks, fit rounds); null in the other modes.
    pub bounded: Option<bounded::Stats>,
    /// How the file stores its data.
    pub compress: Compress,
    /// What `compress: meshopt` chose; null without compression.
    pub meshopt: Option<MeshoptReport>,
    /// Keys stored per animated joint (rotation and translation), in node order.
    pub keys_per_joint: Vec<JointKeys>,
    /// The file's bytes by what they hold (for `.gltf`, as the same document in one GLB).
    pub bytes_by_kind: BytesByKind,
}

/// Keys stored for one joint.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[non_exhaustive]
pub struct JointKeys {
    /// The node name.
    pub joint: String,
    /// Rotation keys (0: not animated).
    pub rotation: usize,
    /// Translation keys (0: not animated).
    pub translation: usize,
}

/// The settings `compress: meshopt` chose.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct MeshoptReport {
    /// True when every value is stored exactly (modes other than bounded keys).
    pub lossless: bool,
    /// Share of the tolerance given to the key fit (the rest went to the filters).
    pub tolerance_share: Option<f64>,
    /// True when the fit kept every frame on every animated track (one shared time set).
    pub dense: bool,
    /// True when the tracks' key times were shared as a compressed file prices a key, which
    /// left a smaller file than core glTF's pricing.
    pub compressed_sharing: bool,
    /// Bits per component of the QUATERNION filter for rotations (null: lossless).
    pub rotation_bits: Option<u8>,
    /// Rotations whose joint reaches `2^(k + m)` times less far than the farthest-reaching
    /// one get `m` bits fewer (at least 4); null: every rotation has `rotation_bits`.
    pub rotation_falloff: Option<u8>,
    /// Rotation outputs (one per joint and clip) given fewer bits than `rotation_bits` and
    /// `rotation_falloff` give them, where the points below their joints had room under the
    /// bound (0: none); for a clip of a file of several clips, the joined file's count.
    pub rotation_refined: usize,
    /// Mantissa bits of the EXPONENTIAL filter for translations (null: lossless).
    pub translation_bits: Option<u8>,
    /// Mantissa bits of the EXPONENTIAL filter for key times (null: lossless).
    pub time_bits: Option<u8>,
    /// Size of the same file without compression (decoded), in bytes.
    pub uncompressed_bytes: u64,
}

/// Keys per animated joint of a model, in node order.
pub fn keys_per_joint(model: &Model) -> Vec<JointKeys> {
    let mut out: Vec<JointKeys> = Vec::new();
    let Some(clip) = &model.clip else {
        return out;
    };
    let mut at: Vec<Option<usize>> = vec![None; model.nodes.len()];
    for t in &clip.tracks {
        let Some(node) = model.nodes.get(t.node) else {
            continue;
        };
        let k = *at[t.node].get_or_insert_with(|| {
            out.push(JointKeys {
                joint: node.name.clone(),
                rotation: 0,
                translation: 0,
            });
            out.len() - 1
        });
        let keys = t.values.len() / t.property.width();
        match t.property {
            Property::Rotation => out[k].rotation += keys,
            Property::Translation => out[k].translation += keys,
        }
    }
    out
}

impl Report {
    /// One human-readable line describing the conversion.
    pub fn summary_line(&self) -> String {
        let r = self;
        let ik = match &r.error.ik {
            Some(e) => format!(", with IK max {} mean {}", pct(e.max_pct), pct(e.mean_pct)),
            None => String::new(),
        };
        let length = if r.units_known {
            format!("{:.3} cm", r.error.sampler.max_cm)
        } else {
            // Unknown units: the error in BVH units (max_cm is 100 x BVH units x scale).
            format!("{:.4} units", r.error.sampler.max_cm / 100.0 / r.scale)
        };
        // What was made of the source, named only when something was (default lines stay).
        let mut made = String::new();
        if r.positions == Positions::Add {
            made.push_str("; positions add (OFFSET + channels)");
        }
        for n in &r.clip {
            made.push_str("; ");
            made.push_str(n);
        }
        format!(
            "{} -> {}: {} joints, {}/{} frames kept ({:.1}% removed), {} bytes; error max {} ({length}) mean {} of height{ik}; {}{made}; {:.3}s",
            r.input,
            r.output,
            r.joints,
            r.kept_frames,
            r.frames,
            r.removed_pct,
            r.bytes,
            pct(r.error.sampler.max_pct),
            pct(r.error.sampler.mean_pct),
            r.scale_reason,
            r.seconds
        )
    }
}

/// The animation name of a conversion: `settings.name`, else the file stem of `input`.
fn input_name_or(settings: &Settings, input: &str) -> String {
    settings
        .name
        .clone()
        .unwrap_or_else(|| clip_name(Path::new(input)))
}

/// The warning of a clip kept at scale 1 in unknown units (`reason`: the scale's).
fn unknown_units_warning(height: f64, reason: &str) -> String {
    let why = reason.strip_prefix("auto: ").unwrap_or(reason);
    let why = why
        .strip_suffix("; kept scale 1, units unknown (set --scale)")
        .unwrap_or(why);
    format!(
        "units unknown ({why}): the output is {height:.4} m tall; set --scale (0.01 for cm, 0.0254 for inches, {} for CMU ASF units)",
        0.0254 / 0.45
    )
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
    let text = read_text(path).map_err(|source| Error::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, &ParseOptions { strict }).map_err(|source| Error::Parse {
        path: path.to_path_buf(),
        source,
    })
}

/// Files from this size on are read into memory of their own from the system (an anonymous
/// mapping, a copy of the file: not the file mapped, which a writer could truncate under us),
/// returned to it as soon as the text is parsed; the allocator would keep a freed heap copy
/// resident for later, beside the clip's motion.
const OWN_MAPPING_FROM: u64 = 64 << 20;

/// The bytes of a file.
fn read_text(path: &Path) -> std::io::Result<Text> {
    use std::io::Read;
    let mut file = std::fs::File::open(path)?;
    let len = file.metadata()?.len();
    if len < OWN_MAPPING_FROM {
        let mut v = Vec::new();
        file.read_to_end(&mut v)?;
        return Ok(Text::Heap(v));
    }
    let size = usize::try_from(len).map_err(|_| std::io::ErrorKind::OutOfMemory)?;
    let mut map = memmap2::MmapMut::map_anon(size)?;
    let mut got = 0;
    while got < size {
        match file.read(&mut map[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    let mut more = [0u8; 1];
    if got < size || file.read(&mut more)? > 0 {
        // the file changed size while read: read it whole, as a smaller file is
        let mut v = Vec::new();
        std::fs::File::open(path)?.read_to_end(&mut v)?;
        return Ok(Text::Heap(v));
    }
    Ok(Text::Mapped(map))
}

/// The bytes of an input file.
enum Text {
    Heap(Vec<u8>),
    Mapped(memmap2::MmapMut),
}

impl std::ops::Deref for Text {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Text::Heap(v) => v,
            Text::Mapped(m) => m,
        }
    }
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

/// What every conversion decides first.
struct Setup {
    height: f64,
    scale: ScaleChoice,
    conversion: Conversion,
    effectors: Vec<Effector>,
}

fn setup(src: &Source, settings: &Settings) -> Result<Setup> {
    let bvh: &Bvh = &src.bvh;
    let height = src.height;
    let scale = choose_scale(settings.scale, src.body_size, src.full_body);
    let conversion = Conversion::new(scale.factor, settings.up);
    let effectors = match &settings.effectors {
        Some(names) => effectors::from_names(bvh, names).map_err(Error::Usage)?,
        None => effectors::detect(bvh),
    };
    if settings.keys == KeyMode::Bounded
        && settings.ik_targets
        && settings.compress == Compress::Meshopt
    {
        return Err(Error::Usage(
            "--ik-targets with --keys bounded cannot be combined with --compress meshopt yet"
                .to_string(),
        ));
    }
    Ok(Setup {
        height,
        scale,
        conversion,
        effectors,
    })
}

/// The clip of a parsed BVH under the settings (position convention; see [`clip::prepare`]).
pub fn source<'a>(bvh: &'a Bvh, settings: &Settings) -> Result<Source<'a>> {
    let c = clip::ClipSettings {
        positions: settings.positions,
        up: settings.up,
        source_fps: settings.source_fps,
        frames: settings.frames,
        start: settings.start,
        end: settings.end,
        fps: settings.fps,
        root_motion: settings.root_motion,
        remove_heading: settings.remove_heading,
    };
    clip::prepare(bvh, &c)
}

/// Converts a parsed BVH into an output model (no I/O); fails only on unknown `--effectors` names.
pub fn convert_bvh(bvh: &Bvh, name: &str, settings: &Settings) -> Result<Prepared> {
    convert_source(&source(bvh, settings)?, name, settings)
}

/// Converts a clip into an output model (no I/O); `settings.name` overrides `name`.
fn convert_source(src: &Source, name: &str, settings: &Settings) -> Result<Prepared> {
    let name = settings.name.as_deref().unwrap_or(name);
    let Setup {
        height,
        scale,
        conversion,
        effectors,
    } = setup(src, settings)?;
    let bvh: &Bvh = &src.bvh;
    if settings.keys == KeyMode::Bounded {
        let opts = bounded::Options {
            tolerance: settings.tolerance.output_units(height, conversion.scale),
            seed: Vec::new(),
            margin: bounded::DEFAULT_MARGIN,
            ik: if settings.ik_targets {
                effectors.clone()
            } else {
                Vec::new()
            },
            contacts: if settings.ik_targets {
                let limbs = effectors::limbs(&effectors);
                contacts::contacts(
                    &src.reference().tracks(&limbs),
                    &limbs,
                    &conversion,
                    height,
                    bvh.frame_time,
                )
            } else {
                Vec::new()
            },
            own_rotations: false,
            plainer_fits: true,
            time_grid: false,
            key_search: settings.effort.key_search(),
            translation_step: None,
            compressed_sharing: false,
        };
        let out = bounded::build_clip(src, &conversion, name, &opts)?;
        if std::env::var_os("BVH2GLTF_IK_ESTIMATE").is_some() {
            bounded::ik_bound_estimate(bvh, &conversion, &out, opts.tolerance);
        }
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
    // the local rotations of the model come from the pass that gives the world positions, on
    // clips whose rotations fit in a few tens of MB (a long clip computes them again instead)
    let cached = (bvh.frames * bvh.joints.len() <= animation::LocalRotations::MAX_HELD)
        .then(|| src.poses_with(animation::LocalRotations::keep(bvh)))
        .flatten()
        .map(|rows| animation::LocalRotations::new(bvh, rows));
    let kept = keys::select(
        bvh,
        src.reference(),
        settings.keys,
        &effectors,
        settings.space,
        &settings.detection,
        height,
    );
    let ik: &[Effector] = if settings.ik_targets { &effectors } else { &[] };
    let model = animation::build_with(bvh, &conversion, &kept, name, ik, cached.as_ref());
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
    let src = source(&parsed, settings)?;
    let done = encode_measured(&src, name, settings, &output, (Keep::GlbOnly, false))?;
    let bytes = done.glb.len() as u64;
    let report = done.report(&src, settings, name, &output, Format::Glb, bytes, start);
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
    meshopt: Option<MeshoptReport>,
    /// The model's keys per joint (counted before its animation may be released).
    keys_per_joint: Vec<JointKeys>,
}

/// `--compress meshopt`: bounded keys with the bound shared between the fit and the filters
/// ([`crate::compress`]); the other modes keep their values exactly (lossless codec only).
#[cfg(feature = "meshopt")]
fn encode_meshopt(
    src: &Source,
    name: &str,
    settings: &Settings,
    joined: bool,
) -> Result<(Prepared, Vec<u8>, Option<MeshoptReport>)> {
    if settings.keys != KeyMode::Bounded {
        let c = convert_source(src, name, settings)?;
        let plain = write::glb_bytes(&write::encode(&c.model, None)?)?;
        let glb = crate::compress::lossless(&plain)?;
        let report = MeshoptReport {
            lossless: true,
            tolerance_share: None,
            dense: false,
            compressed_sharing: false,
            rotation_bits: None,
            rotation_falloff: None,
            rotation_refined: 0,
            translation_bits: None,
            time_bits: None,
            uncompressed_bytes: plain.len() as u64,
        };
        return Ok((c, glb, Some(report)));
    }
    let Setup {
        height,
        scale,
        conversion,
        effectors,
    } = setup(src, settings)?;
    let tolerance = settings.tolerance.output_units(height, conversion.scale);
    let out = crate::compress::meshopt_within(
        &src.bvh,
        &conversion,
        height,
        settings.name.as_deref().unwrap_or(name),
        tolerance,
        &crate::compress::Search {
            key_search: settings.effort.key_search(),
            // a joined file stores every clip's times in one view: on one grid only if every
            // clip's fit keyed on it, which a clip's own search does not promise (its dense fit
            // keys at the frames' own times)
            time_grid: !joined,
            ..crate::compress::Search::default()
        },
    )?;
    let report = MeshoptReport {
        lossless: false,
        tolerance_share: Some(out.choice.share),
        dense: out.choice.dense,
        compressed_sharing: out.choice.compressed_sharing,
        rotation_bits: out.choice.options.rotation_bits,
        rotation_falloff: out.choice.options.rotation_falloff,
        rotation_refined: crate::compress::refined(&out.choice.options),
        translation_bits: out.choice.options.vector_bits,
        time_bits: out.choice.options.time_bits,
        uncompressed_bytes: out.twin.len() as u64,
    };
    let c = Prepared {
        model: out.bounded.model,
        kept: out.bounded.key_frames,
        conversion,
        scale,
        height,
        effectors,
        bounded: Some(out.bounded.stats),
    };
    Ok((c, out.glb, Some(report)))
}

#[cfg(not(feature = "meshopt"))]
fn encode_meshopt(
    _src: &Source,
    _name: &str,
    _settings: &Settings,
    _joined: bool,
) -> Result<(Prepared, Vec<u8>, Option<MeshoptReport>)> {
    Err(Error::Usage(
        "this build has no meshopt support (the `meshopt` feature of bvh2gltf-convert)".to_string(),
    ))
}

/// Whether [`encode_measured`]'s caller reads the model's animation after the GLB is made.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Keep {
    /// It writes or joins the model itself (`.gltf` output, a bundle).
    Model,
    /// The GLB bytes are all it writes: the animation is released before the measurement, so
    /// that a long clip does not hold its keys twice (the report keeps their counts).
    GlbOnly,
}

/// Selects keys, encodes a GLB and measures it (`joined`: as a clip of a joined file); a bounded
/// file over its bound is an error.
fn encode_measured(
    src: &Source,
    name: &str,
    settings: &Settings,
    output: &Path,
    (keep, joined): (Keep, bool),
) -> Result<Measured> {
    let (mut c, glb, meshopt) = match settings.compress {
        Compress::None => {
            let c = convert_source(src, name, settings)?;
            let glb = write::into_glb(write::encode(&c.model, None)?)?;
            (c, glb, None)
        }
        Compress::Meshopt => encode_meshopt(src, name, settings, joined)?,
    };
    let glb = if settings.preview_mesh {
        crate::preview::with_preview_mesh(&glb, &c.model, c.height * c.conversion.scale)?
    } else {
        glb
    };
    let keys_per_joint = keys_per_joint(&c.model);
    if keep == Keep::GlbOnly {
        c.model.clip = None;
    }
    let m = measured_within_bound(src, &c, &glb, 0, settings, output)?;
    Ok(Measured {
        prepared: c,
        glb,
        error: m.error,
        tolerance_units: m.tolerance_units,
        meshopt,
        keys_per_joint,
    })
}

/// Animation `clip` of encoded bytes measured against its clip `src` as prepared in `c`; a
/// bounded file over its bound is an error (the final check, on the encoded bytes: such a file
/// is never emitted).
fn measured_within_bound(
    src: &Source,
    c: &Prepared,
    glb: &[u8],
    clip: usize,
    settings: &Settings,
    output: &Path,
) -> Result<Measurement> {
    let error = measure::measure_glb_against(
        &src.bvh,
        src.reference(),
        glb,
        clip,
        &c.conversion,
        c.height,
        output,
        &effectors::limbs(&c.effectors),
    )?;
    let m = Measurement::new(error, c.height, c.conversion.scale, settings);
    m.check_bound(output)?;
    Ok(m)
}

impl Measured {
    /// The conversion report.
    #[allow(clippy::too_many_arguments)]
    fn report(
        &self,
        src: &Source,
        settings: &Settings,
        input: &str,
        output: &Path,
        format: Format,
        bytes: u64,
        start: Instant,
    ) -> Report {
        let c = &self.prepared;
        let bvh: &Bvh = &src.bvh;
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
                // Per-track keys: the share of (frames x written tracks) not stored (tracks
                // folded into a constant are not counted; `check` counts the same from the file).
                Some(b) => removed_pct(frames * b.tracks, b.keys),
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
            units_known: c.scale.known,
            up: settings.up,
            name: input_name_or(settings, input),
            clip: src.notes.clone(),
            positions: src.positions.mode,
            positions_reason: src.positions.reason.clone(),
            bytes,
            seconds: start.elapsed().as_secs_f64(),
            error: self.error.clone(),
            warnings: bvh
                .warnings
                .iter()
                .map(|w| format!("{input}:{}: {}", w.line, w.message))
                .chain(src.warnings.iter().map(|w| format!("{input}: {w}")))
                .chain((!c.scale.known).then(|| {
                    format!(
                        "{input}: {}",
                        unknown_units_warning(c.height, &c.scale.reason)
                    )
                }))
                .collect(),
            tolerance: self.tolerance_units.map(|_| settings.tolerance.to_string()),
            tolerance_units: self.tolerance_units,
            effort: self.tolerance_units.map(|_| settings.effort),
            bounded: c.bounded.clone(),
            compress: settings.compress,
            meshopt: self.meshopt.clone(),
            keys_per_joint: self.keys_per_joint.clone(),
            bytes_by_kind: measure::bytes_by_kind(&self.glb).unwrap_or_default(),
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
    check_output_path(input, output)?;
    let bvh = read_bvh(input, settings.strict)?;
    let src = source(&bvh, settings)?;
    let name = clip_name(input);
    let format = Format::from_path(output);
    let keep = match format {
        Format::Glb => Keep::GlbOnly,
        Format::Gltf => Keep::Model,
    };
    let done = encode_measured(&src, &name, settings, output, (keep, false))?;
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
        Format::Gltf if done.meshopt.is_some() || settings.preview_mesh => {
            write::write_glb_as_gltf(&done.glb, output)?
        }
        Format::Gltf => write::write_model(&done.prepared.model, output)?,
    };
    let input = input.display().to_string();
    Ok(done.report(&src, settings, &input, output, format, bytes, start))
}

/// Converts several clips of one skeleton into one file (`output`, GLB or `.gltf` + `.bin`): one
/// skin, one animation per input, named by its file stem, in input order (see [`crate::bundle`]).
/// Every clip is measured again from the joined bytes (its own animation against its own BVH),
/// and a bounded clip over its bound fails the whole file. Returns one report per clip (`bytes`
/// is the whole file's). Nothing is written unless everything succeeded.
pub fn convert_files(
    inputs: &[PathBuf],
    output: &Path,
    settings: &Settings,
) -> Result<Vec<Report>> {
    let start = Instant::now();
    if inputs.len() == 1 {
        return Ok(vec![convert_file(&inputs[0], output, settings)?]);
    }
    if settings.name.is_some() {
        return Err(Error::Usage(
            "--name names one clip; with several inputs each clip is named by its file stem"
                .to_string(),
        ));
    }
    for input in inputs {
        if same_file(input, output)
            || (Format::from_path(output) == Format::Gltf
                && same_file(input, &write::bin_path(output)))
        {
            return Err(Error::Usage(format!(
                "output {} would overwrite the input {}",
                output.display(),
                input.display()
            )));
        }
        check_output_path(input, output)?;
    }
    let bvhs: Vec<Bvh> = inputs
        .iter()
        .map(|i| read_bvh(i, settings.strict))
        .collect::<Result<_>>()?;
    for (input, bvh) in inputs.iter().zip(&bvhs).skip(1) {
        if let Some(d) = bundle::skeleton_difference(&bvhs[0], bvh) {
            return Err(Error::Usage(format!(
                "{} does not share the skeleton of {}: {d}",
                input.display(),
                inputs[0].display()
            )));
        }
    }
    let mut clips = Vec::with_capacity(inputs.len());
    for (input, bvh) in inputs.iter().zip(&bvhs) {
        let src = source(bvh, settings)?;
        let name = clip_name(input);
        let done = encode_measured(&src, &name, settings, output, (Keep::Model, true))?;
        clips.push((src, name, done));
    }
    // Compressed clips are joined as their plain key data (the fit each clip's search chose)
    // and the joined file compressed as a whole (see `compressed`).
    let plain: Vec<Vec<u8>> = match settings.compress {
        Compress::None => Vec::new(),
        Compress::Meshopt => clips
            .iter()
            .map(|(_, _, done)| plain_clip(&done.prepared, settings.preview_mesh))
            .collect::<Result<_>>()?,
    };
    let parts: Vec<bundle::Part> = clips
        .iter()
        .enumerate()
        .map(|(k, (_, name, done))| bundle::Part {
            name,
            glb: plain.get(k).unwrap_or(&done.glb),
        })
        .collect();
    let glb = bundle::bundle(&parts)?;
    let glb = match settings.compress {
        Compress::None => glb,
        Compress::Meshopt => {
            let joined: Vec<Joined> = clips
                .iter()
                .map(|(src, _, done)| Joined {
                    bvh: &src.bvh,
                    prepared: &done.prepared,
                    tolerance: done.tolerance_units,
                    meshopt: done.meshopt.as_ref(),
                })
                .collect();
            let (compressed, reports) = compressed(&glb, &joined)?;
            for ((_, _, done), r) in clips.iter_mut().zip(reports) {
                done.meshopt = Some(r);
            }
            compressed
        }
    };
    // each clip measured again, from the joined bytes
    for (k, (src, _, done)) in clips.iter_mut().enumerate() {
        done.error = measured_within_bound(src, &done.prepared, &glb, k, settings, output)?.error;
    }
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| Error::Write {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let format = Format::from_path(output);
    let bytes = match format {
        Format::Glb => {
            write::write_atomic(output, &glb)?;
            glb.len() as u64
        }
        Format::Gltf => write::write_glb_as_gltf(&glb, output)?,
    };
    Ok(clips
        .iter()
        .zip(inputs)
        .map(|((src, _, done), input)| {
            done.report(
                src,
                settings,
                &input.display().to_string(),
                output,
                format,
                bytes,
                start,
            )
        })
        .collect())
}

/// An output path must name a `.glb` or `.gltf` file, not a folder.
fn check_output_path(input: &Path, output: &Path) -> Result<()> {
    let would = output.join(default_output(Path::new(
        input
            .file_name()
            .unwrap_or(std::ffi::OsStr::new("clip.bvh")),
    )));
    let text = output.to_string_lossy();
    if output.is_dir() || text.ends_with('/') || text.ends_with(std::path::MAIN_SEPARATOR) {
        return Err(Error::Usage(format!(
            "output {} is a folder: name the file, e.g. {}",
            output.display(),
            would.display()
        )));
    }
    match output.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("glb") || e.eq_ignore_ascii_case("gltf") => Ok(()),
        _ => Err(Error::Usage(format!(
            "output {} has neither a .glb nor a .gltf extension (binary glTF or JSON + .bin)",
            output.display()
        ))),
    }
}

/// Re-measures a written file (GLB bytes) against its clip (see [`source`]) under the settings it
/// was made with.
pub fn measure_output(
    src: &Source,
    glb: &[u8],
    settings: &Settings,
    path: &Path,
) -> Result<Measurement> {
    measure_output_clip(src, glb, 0, settings, path)
}

/// [`measure_output`] for the file's animation number `clip` (a file with several clips).
pub fn measure_output_clip(
    src: &Source,
    glb: &[u8],
    clip: usize,
    settings: &Settings,
    path: &Path,
) -> Result<Measurement> {
    let height = src.height;
    let choice = choose_scale(settings.scale, src.body_size, src.full_body);
    let scale = choice.factor;
    let conversion = Conversion::new(scale, settings.up);
    let found = match &settings.effectors {
        Some(names) => effectors::from_names(&src.bvh, names).map_err(Error::Usage)?,
        None => effectors::detect(&src.bvh),
    };
    let error = measure::measure_glb_against(
        &src.bvh,
        src.reference(),
        glb,
        clip,
        &conversion,
        height,
        path,
        &effectors::limbs(&found),
    )?;
    let mut m = Measurement::new(error, height, scale, settings);
    m.units_known = choice.known;
    Ok(m)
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
    /// False when the output's units are unknown (`auto` kept scale 1): lengths in centimetres
    /// mean nothing then.
    pub units_known: bool,
}

impl Measurement {
    /// The figures of a measured file, with its bound (bounded keys) from the settings.
    fn new(error: ErrorReport, height: f64, scale: f64, settings: &Settings) -> Measurement {
        let tolerance_units = (settings.keys == KeyMode::Bounded)
            .then(|| settings.tolerance.output_units(height, scale));
        Measurement {
            height,
            scale,
            error,
            tolerance_units,
            units_known: true,
        }
    }

    /// The largest error in output units.
    pub fn max_error_units(&self) -> f64 {
        self.error.sampler.max_units(self.height, self.scale)
    }

    /// An error when the file (written to `path`) is over its bound (bounded keys only).
    fn check_bound(&self, path: &Path) -> Result<()> {
        if let Some(bound) = self.tolerance_units {
            let got = self.max_error_units();
            if got.is_nan() || got > bound {
                return Err(Error::BoundBroken {
                    path: path.to_path_buf(),
                    measured: got,
                    tolerance: bound,
                });
            }
        }
        Ok(())
    }
}

/// Default output path for an input: same folder and stem, `.glb`.
pub fn default_output(input: &Path) -> PathBuf {
    input.with_extension("glb")
}

/// A clip's GLB with its key data uncompressed (the fit a compressed clip's search chose, with
/// the preview mesh when asked): what [`bundle::bundle`] joins before the joined file is compressed.
fn plain_clip(c: &Prepared, preview_mesh: bool) -> Result<Vec<u8>> {
    let glb = crate::write::glb_bytes(&crate::write::encode(&c.model, None)?)?;
    if preview_mesh {
        crate::preview::with_preview_mesh(&glb, &c.model, c.height * c.conversion.scale)
    } else {
        Ok(glb)
    }
}

/// One clip of a joined file to compress: its source, its conversion, its bound and what its own
/// compression chose.
#[cfg_attr(not(feature = "meshopt"), allow(dead_code))] // read by the meshopt search only
struct Joined<'a> {
    /// The clip's BVH (as converted).
    bvh: &'a Bvh,
    /// Its conversion.
    prepared: &'a Prepared,
    /// Its bound in output units (bounded keys), None when its values stay exact.
    tolerance: Option<f64>,
    /// What its own compression chose.
    meshopt: Option<&'a MeshoptReport>,
}

/// Compresses a joined file (`plain`, from [`bundle::bundle`] of `plain_clip`s) with
/// `EXT_meshopt_compression` ([`crate::compress::meshopt_joined`]: the smallest of the clips' own
/// filter settings and the filter search run on the joined file under which every clip still
/// plays within its bound, else every filter off).
/// Returns the bytes and each clip's meshopt report for the joined file.
#[cfg(feature = "meshopt")]
fn compressed(plain: &[u8], clips: &[Joined]) -> Result<(Vec<u8>, Vec<MeshoptReport>)> {
    use bvh2gltf_runtime::meshopt::Options;
    let joined: Vec<crate::compress::JoinedClip> = clips
        .iter()
        .map(|c| crate::compress::JoinedClip {
            bvh: c.bvh,
            conversion: &c.prepared.conversion,
            height: c.prepared.height,
            tolerance: c.tolerance,
            chosen: c
                .meshopt
                .filter(|m| !m.lossless && c.tolerance.is_some())
                .map(|m| Options {
                    rotation_bits: m.rotation_bits,
                    rotation_falloff: m.rotation_falloff,
                    vector_bits: m.translation_bits,
                    time_bits: m.time_bits,
                    ..Options::default()
                }),
        })
        .collect();
    let (glb, used) =
        crate::compress::meshopt_joined(plain, &joined, &crate::compress::Search::default())?;
    let lossless =
        used.rotation_bits.is_none() && used.vector_bits.is_none() && used.time_bits.is_none();
    let reports = clips
        .iter()
        .map(|c| MeshoptReport {
            lossless,
            tolerance_share: c.meshopt.and_then(|m| m.tolerance_share),
            dense: c.meshopt.is_some_and(|m| m.dense),
            compressed_sharing: c.meshopt.is_some_and(|m| m.compressed_sharing),
            rotation_bits: used.rotation_bits,
            rotation_falloff: used.rotation_falloff,
            rotation_refined: crate::compress::refined(&used),
            translation_bits: used.vector_bits,
            time_bits: used.time_bits,
            uncompressed_bytes: plain.len() as u64,
        })
        .collect();
    Ok((glb, reports))
}

/// Without the `meshopt` feature there is nothing to compress with.
#[cfg(not(feature = "meshopt"))]
fn compressed(_plain: &[u8], _clips: &[Joined]) -> Result<(Vec<u8>, Vec<MeshoptReport>)> {
    Err(Error::Usage(
        "this build has no meshopt support (the `meshopt` feature of bvh2gltf-convert)".to_string(),
    ))
}

//! [`Model`] -> glTF 2.0 bytes (gltf-json), and atomic writing of `.glb` or `.gltf` + `.bin`.
//!
//! Buffer layout: inverse bind matrices, then every key-time set, then every track's float values,
//! then (with [`RotationEncoding::Int16`]) the int16 rotations, each accessor 4-byte aligned; two
//! unnamed buffer views without stride, one for the matrices and one for all animation data
//! (every more view or name only adds JSON; the meshopt encoder regroups by kind). Key-time accessors carry min/max as the spec requires. Output is deterministic: no timestamps, no map ordering.

use std::path::{Path, PathBuf};

use gltf_json as json;
use json::validation::{Checked::Valid, USize64};

use crate::animation::{Model, Property, RotationEncoding};
use crate::error::{Error, Result};
use bvh2gltf_runtime::strictly_increasing;

/// The generator string written to `asset.generator`.
pub fn generator() -> String {
    format!("bvh2gltf {}", env!("CARGO_PKG_VERSION"))
}

/// A serialized glTF: the JSON document and its binary buffer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Encoded {
    /// The JSON text of the document.
    pub json: Vec<u8>,
    /// The single binary buffer.
    pub bin: Vec<u8>,
}

/// The file form of the output.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Binary `.glb`.
    Glb,
    /// `.gltf` JSON plus a `.bin` beside it.
    Gltf,
}

impl Format {
    /// The format an output path asks for: `.gltf` means JSON + `.bin`, anything else GLB.
    pub fn from_path(path: &Path) -> Format {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("gltf") => Format::Gltf,
            _ => Format::Glb,
        }
    }
}

/// A float accessor in `view` (min/max as given: the spec wants them on key times).
pub(crate) fn accessor(
    view: json::Index<json::buffer::View>,
    offset: usize,
    count: usize,
    type_: json::accessor::Type,
    minmax: Option<(serde_json::Value, serde_json::Value)>,
) -> json::Accessor {
    let (min, max) = match minmax {
        Some((a, b)) => (Some(a), Some(b)),
        None => (None, None),
    };
    json::Accessor {
        buffer_view: Some(view),
        byte_offset: Some(USize64::from(offset)),
        count: USize64::from(count),
        component_type: Valid(json::accessor::GenericComponentType(
            json::accessor::ComponentType::F32,
        )),
        extensions: None,
        extras: Default::default(),
        type_: Valid(type_),
        min,
        max,
        name: None,
        normalized: false,
        sparse: None,
    }
}

fn push_f32(bin: &mut Vec<u8>, values: &[f32]) -> usize {
    let at = bin.len();
    bin.reserve(values.len() * 4);
    for v in values {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    at
}

/// Encodes a model as a glTF document with one binary buffer (`uri` None for GLB).
pub fn encode(model: &Model, buffer_uri: Option<&str>) -> Result<Encoded> {
    if !all_finite(model) {
        return Err(Error::Settings(
            "a transform does not fit a 32-bit float after unit scaling (is --scale too large?)"
                .to_string(),
        ));
    }
    let mut root = json::Root {
        asset: json::Asset {
            generator: Some(generator()),
            version: "2.0".to_string(),
            copyright: None,
            extensions: None,
            extras: Default::default(),
            min_version: None,
        },
        ..Default::default()
    };
    // room for the whole GLB, so that [`into_glb`] puts the header and JSON in front in place
    let mut bin = Vec::with_capacity(bin_capacity(model));
    // Two unnamed views: the inverse bind matrices (the validator wants a view used as IBM to
    // hold nothing else) and every animation accessor (each more view or name adds only JSON);
    // their lengths are set once the data is in.
    let plain_view = || json::buffer::View {
        buffer: json::Index::new(0),
        byte_length: USize64::from(0u64),
        byte_offset: None,
        byte_stride: None,
        name: None,
        target: None,
        extensions: None,
        extras: Default::default(),
    };
    let ibm_view = root.push(plain_view());

    // Nodes
    let mut child_lists: Vec<Vec<json::Index<json::Node>>> = vec![Vec::new(); model.nodes.len()];
    for (k, n) in model.nodes.iter().enumerate() {
        if let Some(p) = n.parent {
            child_lists[p].push(json::Index::new(k as u32));
        }
    }
    for (n, children) in model.nodes.iter().zip(child_lists) {
        let identity_r = n.rotation == [0.0, 0.0, 0.0, 1.0];
        let zero_t = n.translation == [0.0; 3];
        root.push(json::Node {
            name: Some(n.name.clone()),
            children: (!children.is_empty()).then_some(children),
            translation: (!zero_t).then_some(n.translation),
            rotation: (!identity_r).then_some(json::scene::UnitQuaternion(n.rotation)),
            ..Default::default()
        });
    }
    let roots: Vec<json::Index<json::Node>> = model
        .nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| n.parent.is_none())
        .map(|(k, _)| json::Index::new(k as u32))
        .collect();

    // Skin
    let flat: Vec<f32> = model.inverse_bind.iter().flatten().copied().collect();
    push_f32(&mut bin, &flat);
    root.buffer_views[ibm_view.value()].byte_length = USize64::from(bin.len());
    let ibm = root.push(accessor(
        ibm_view,
        0,
        model.inverse_bind.len(),
        json::accessor::Type::Mat4,
        None,
    ));
    root.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: Some(ibm),
        joints: model
            .joints
            .iter()
            .map(|&j| json::Index::new(j as u32))
            .collect(),
        name: None,
        // optional, and the scene's single root says the same: left out
        skeleton: None,
    });

    // Animation
    if let Some(clip) = &model.clip {
        let data = root.push(plain_view());
        let start = bin.len();
        root.buffer_views[data.value()].byte_offset = Some(USize64::from(start));
        let mut time_accessors = Vec::with_capacity(clip.time_sets.len());
        let mut time_ranges = Vec::new();
        for times in &clip.time_sets {
            if !strictly_increasing(times) {
                return Err(Error::Settings(
                    "key times are not strictly increasing in 32-bit floats (Frame Time too small for the clip length?)"
                        .to_string(),
                ));
            }
            let at = push_f32(&mut bin, times);
            time_ranges.push((at - start, times.len(), times[0], times[times.len() - 1]));
        }
        for (off, count, lo, hi) in time_ranges {
            time_accessors.push(root.push(accessor(
                data,
                off,
                count,
                json::accessor::Type::Scalar,
                Some((serde_json::json!([lo]), serde_json::json!([hi]))),
            )));
        }
        // Float values, then int16 rotations (when asked), each 4-byte aligned.
        let int16 = clip.rotations == RotationEncoding::Int16;
        let is_i16 = |t: &crate::animation::Track| int16 && t.property == Property::Rotation;
        let mut outs = vec![0; clip.tracks.len()];
        for (k, t) in clip.tracks.iter().enumerate().filter(|(_, t)| !is_i16(t)) {
            outs[k] = push_f32(&mut bin, &t.values) - start;
        }
        for (k, t) in clip.tracks.iter().enumerate().filter(|(_, t)| is_i16(t)) {
            outs[k] = bin.len() - start;
            for v in &t.values {
                let c = (*v as f64 * 32767.0).round().clamp(-32767.0, 32767.0) as i16;
                bin.extend_from_slice(&c.to_le_bytes());
            }
            while bin.len() % 4 != 0 {
                bin.push(0);
            }
        }
        let mut channels = Vec::new();
        let mut samplers = Vec::new();
        for (t, off) in clip.tracks.iter().zip(outs) {
            let (type_, path) = match t.property {
                Property::Rotation => (
                    json::accessor::Type::Vec4,
                    json::animation::Property::Rotation,
                ),
                Property::Translation => (
                    json::accessor::Type::Vec3,
                    json::animation::Property::Translation,
                ),
            };
            let mut acc = accessor(data, off, t.values.len() / t.property.width(), type_, None);
            if is_i16(t) {
                acc.component_type = Valid(json::accessor::GenericComponentType(
                    json::accessor::ComponentType::I16,
                ));
                acc.normalized = true;
            }
            let out = root.push(acc);
            samplers.push(json::animation::Sampler {
                extensions: None,
                extras: Default::default(),
                input: time_accessors[t.times],
                interpolation: Valid(json::animation::Interpolation::Linear),
                output: out,
            });
            channels.push(json::animation::Channel {
                sampler: json::Index::new(samplers.len() as u32 - 1),
                target: json::animation::Target {
                    extensions: None,
                    extras: Default::default(),
                    node: json::Index::new(t.node as u32),
                    path: Valid(path),
                },
                extensions: None,
                extras: Default::default(),
            });
        }
        let extras = match &clip.extras {
            Some(v) => Some(
                serde_json::value::to_raw_value(v)
                    .map_err(|e| Error::Encode(format!("animation extras: {e}")))?,
            ),
            None => None,
        };
        root.buffer_views[data.value()].byte_length = USize64::from(bin.len() - start);
        root.push(json::Animation {
            extensions: None,
            extras,
            channels,
            name: Some(clip.name.clone()),
            samplers,
        });
    }

    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    root.push(json::Buffer {
        byte_length: USize64::from(bin.len()),
        name: None,
        uri: buffer_uri.map(str::to_string),
        extensions: None,
        extras: Default::default(),
    });
    let scene = root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: None,
        nodes: roots,
    });
    root.scene = Some(scene);
    let json = root
        .to_vec()
        .map_err(|e| Error::Encode(format!("JSON: {e}")))?;
    Ok(Encoded {
        json: without_defaults(&json)?,
        bin,
    })
}

/// glTF JSON without the properties that only repeat the specification's default (a sampler's
/// `"interpolation": "LINEAR"`, a view's or accessor's `"byteOffset": 0`) and with whole numbers
/// written without a fraction (a short clip's file is mostly JSON).
pub fn without_defaults(json: &[u8]) -> Result<Vec<u8>> {
    let mut doc: serde_json::Value = serde_json::from_slice(json)
        .map_err(|e| Error::Encode(format!("re-reading our own glTF: {e}")))?;
    let drop_if = |list: Option<&mut serde_json::Value>, key: &str, default: serde_json::Value| {
        for item in list.and_then(|l| l.as_array_mut()).into_iter().flatten() {
            if let Some(o) = item.as_object_mut() {
                if o.get(key) == Some(&default) {
                    o.remove(key);
                }
            }
        }
    };
    drop_if(doc.get_mut("accessors"), "byteOffset", 0.into());
    for item in doc
        .get_mut("accessors")
        .and_then(|l| l.as_array_mut())
        .into_iter()
        .flatten()
    {
        for key in ["min", "max"] {
            for v in item
                .get_mut(key)
                .and_then(|l| l.as_array_mut())
                .into_iter()
                .flatten()
            {
                if let Some(short) = v.as_f64().and_then(short_f32) {
                    *v = short;
                }
            }
        }
    }
    drop_if(doc.get_mut("bufferViews"), "byteOffset", 0.into());
    for anim in doc
        .get_mut("animations")
        .and_then(|a| a.as_array_mut())
        .into_iter()
        .flatten()
    {
        drop_if(anim.get_mut("samplers"), "interpolation", "LINEAR".into());
    }
    let mut out = Vec::with_capacity(json.len());
    let mut ser = serde_json::Serializer::with_formatter(&mut out, ShortNumbers);
    serde::Serialize::serialize(&doc, &mut ser).map_err(|e| Error::Encode(format!("JSON: {e}")))?;
    Ok(out)
}

/// The shortest decimal that reads back as the same float32, for a number that is one (the
/// spec says accessor bounds of float components are single precision and are rounded to it
/// before use): `2.50002` instead of the float's exact double `2.5000200271606445`.
fn short_f32(v: f64) -> Option<serde_json::Value> {
    let f = v as f32;
    if !f.is_finite() || f as f64 != v || v.fract() == 0.0 {
        return None;
    }
    let shortest: f64 = f.to_string().parse().ok()?;
    serde_json::Number::from_f64(shortest).map(serde_json::Value::Number)
}

/// Compact JSON that writes whole floating-point numbers without a fraction (`0` for `0.0`
/// and `-0.0`, `42` for `42.0`): the same values, fewer bytes.
struct ShortNumbers;

impl serde_json::ser::Formatter for ShortNumbers {
    fn write_f64<W: ?Sized + std::io::Write>(&mut self, w: &mut W, v: f64) -> std::io::Result<()> {
        if v.fract() == 0.0 && v.abs() < 1e15 {
            write!(w, "{}", v as i64)
        } else {
            serde_json::ser::CompactFormatter.write_f64(w, v)
        }
    }
}

/// A GLB file with [`without_defaults`] applied to its JSON chunk.
pub fn glb_without_defaults(glb: &[u8]) -> Result<Vec<u8>> {
    let file = gltf::binary::Glb::from_slice(glb)
        .map_err(|e| Error::Encode(format!("GLB container: {e}")))?;
    let json = without_defaults(&file.json)?;
    let bin = file.bin.map(|b| b.into_owned()).unwrap_or_default();
    glb_bytes(&Encoded { json, bin })
}

/// True when every number the model would write is a finite 32-bit float.
fn all_finite(model: &Model) -> bool {
    let nodes = model
        .nodes
        .iter()
        .flat_map(|n| n.translation.iter().chain(&n.rotation));
    let ibm = model.inverse_bind.iter().flatten();
    let tracks = model
        .clip
        .iter()
        .flat_map(|c| c.tracks.iter().flat_map(|t| &t.values));
    nodes.chain(ibm).chain(tracks).all(|v| v.is_finite())
}

/// GLB container bytes for an encoded document.
pub fn glb_bytes(enc: &Encoded) -> Result<Vec<u8>> {
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: 0, // computed by the writer
        },
        json: std::borrow::Cow::Borrowed(&enc.json),
        bin: (!enc.bin.is_empty()).then_some(std::borrow::Cow::Borrowed(&enc.bin)),
    };
    glb.to_vec()
        .map_err(|e| Error::Encode(format!("GLB container: {e}")))
}

/// Bytes [`encode`] reserves for the buffer: every key time and value as 4 bytes, each
/// accessor padded, the inverse bind matrices, and room for the GLB header and JSON.
fn bin_capacity(model: &Model) -> usize {
    let clip = model.clip.as_ref();
    let times: usize = clip.map_or(0, |c| c.time_sets.iter().map(|t| 4 * t.len() + 4).sum());
    let values: usize = clip.map_or(0, |c| c.tracks.iter().map(|t| 4 * t.values.len() + 4).sum());
    times + values + 64 * model.inverse_bind.len() + GLB_ROOM
}

/// What [`bin_capacity`] leaves for the GLB header and JSON.
const GLB_ROOM: usize = 1 << 16;

/// [`glb_bytes`] of `enc`, made in the buffer's own allocation when it has the room (no copy
/// of the buffer); the same bytes.
pub fn into_glb(enc: Encoded) -> Result<Vec<u8>> {
    let Encoded { json, mut bin } = enc;
    let bin_chunk = bin.len().div_ceil(4) * 4;
    let head = match bvh2gltf_runtime::glb::head(&json, bin.len()) {
        Some(h) if !bin.is_empty() && bin.capacity() >= h.len() + bin_chunk => h,
        _ => return glb_bytes(&Encoded { json, bin }),
    };
    bin.resize(bin_chunk, 0);
    bin.splice(0..0, head);
    Ok(bin)
}

/// The `.bin` path earlier versions wrote beside a `.gltf` output (`walk.bin`; now the name
/// also holds the content: [`versioned_bin_path`]).
pub fn bin_path(gltf_path: &Path) -> PathBuf {
    gltf_path.with_extension("bin")
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = write_temp(path, bytes)?;
    commit(&tmp, path)
}

/// Writes `bytes` to `.NAME.PID.tmp` beside `path` and flushes it to disk; returns that path.
fn write_temp(path: &Path, bytes: &[u8]) -> Result<PathBuf> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{file_name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    match result {
        Ok(()) => Ok(tmp),
        Err(source) => {
            let _ = std::fs::remove_file(&tmp);
            Err(Error::Write {
                path: path.to_path_buf(),
                source,
            })
        }
    }
}

/// A function called with each output path just before its finished temporary file is renamed
/// over it. A test hook: `bvh2gltf build` with `BVH2GLTF_TEST_STOP=mid-write:N` stops there.
static BEFORE_COMMIT: std::sync::OnceLock<fn(&Path)> = std::sync::OnceLock::new();

/// Sets the hook called with each output path just before its temporary file is renamed over
/// it (once per process; returns false when one was set already). For tests of interruption.
pub fn set_before_commit(hook: fn(&Path)) -> bool {
    BEFORE_COMMIT.set(hook).is_ok()
}

/// Renames a finished temporary file over `path` (removing the temporary file on failure).
fn commit(tmp: &Path, path: &Path) -> Result<()> {
    if let Some(hook) = BEFORE_COMMIT.get() {
        hook(path);
    }
    std::fs::rename(tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(tmp);
        Error::Write {
            path: path.to_path_buf(),
            source,
        }
    })
}

/// Encodes and writes a model to `path` (GLB, or `.gltf` + `.bin` by the extension); returns bytes written.
///
/// For `.gltf` the `.bin` is named after its content ([`versioned_bin_path`]) and written
/// first, then the `.gltf` replaces the old one in one rename, then the `.bin` the old `.gltf`
/// named is removed: a reader sees the old pair or the new pair, never a new `.gltf` with an old
/// `.bin`; a failed write (a full disk) leaves the old pair as it was.
pub fn write_model(model: &Model, path: &Path) -> Result<u64> {
    match Format::from_path(path) {
        Format::Glb => {
            let bytes = glb_bytes(&encode(model, None)?)?;
            write_atomic(path, &bytes)?;
            Ok(bytes.len() as u64)
        }
        Format::Gltf => {
            let enc = encode(model, None)?;
            write_gltf(&enc.json, &enc.bin, path)
        }
    }
}

/// A path's file name as text (empty when it has none).
fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// FNV-1a (64 bits) of bytes: the content part of a `.bin` name.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The `.bin` of a `.gltf` output whose buffer holds `bin`: beside it, named after the `.gltf`
/// and the content (`walk.gltf` -> `walk.0123456789abcdef.bin`, 16 hex digits of FNV-1a).
pub fn versioned_bin_path(gltf_path: &Path, bin: &[u8]) -> PathBuf {
    let stem = gltf_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    gltf_path.with_file_name(format!("{stem}.{:016x}.bin", fnv1a(bin)))
}

/// True when `name` is a `.bin` name this writer gives the `.gltf` named `stem`.gltf: `stem.bin`
/// (as earlier versions named it) or `stem.<16 hex digits>.bin`.
pub fn is_bin_name_of(stem: &str, name: &str) -> bool {
    let Some(middle) = name
        .strip_prefix(stem)
        .and_then(|r| r.strip_prefix('.'))
        .and_then(|r| r.strip_suffix("bin"))
    else {
        return false;
    };
    middle.is_empty()
        || middle
            .strip_suffix('.')
            .is_some_and(|h| h.len() == 16 && h.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// The `.bin` file a `.gltf` written by this crate names (buffer 0's URI, when it is one of
/// [`is_bin_name_of`]'s names beside it); None when the file is absent, unreadable or names
/// anything else.
pub fn bin_of_gltf(gltf_path: &Path) -> Option<PathBuf> {
    let bytes = std::fs::read(gltf_path).ok()?;
    let doc: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    let uri = doc.get("buffers")?.get(0)?.get("uri")?.as_str()?;
    let stem = gltf_path.file_stem()?.to_string_lossy().into_owned();
    // Our URIs are percent-encoded file names: compare with the encoded forms.
    let plain = format!("{stem}.bin");
    let name = if uri == percent_encode(&plain) {
        plain
    } else {
        let hex = uri
            .strip_prefix(&percent_encode(&stem))?
            .strip_prefix('.')?
            .strip_suffix(".bin")?;
        format!("{stem}.{hex}.bin")
    };
    is_bin_name_of(&stem, &name).then(|| gltf_path.with_file_name(name))
}

/// Writes a GLB file's document as `.gltf` + `.bin` (the binary chunk in a `.bin` beside it
/// named after its content, buffer 0 pointing there, replaced as [`write_model`] replaces a
/// pair); returns bytes written.
pub fn write_glb_as_gltf(glb: &[u8], path: &Path) -> Result<u64> {
    let file = gltf::binary::Glb::from_slice(glb)
        .map_err(|e| Error::Encode(format!("GLB container: {e}")))?;
    write_gltf(&file.json, file.bin.as_deref().unwrap_or(&[]), path)
}

/// Writes a document whose buffer 0 has no URI as `.gltf` + `.bin`: buffer 0 then names the
/// content-named `.bin` ([`versioned_bin_path`]), and the pair is replaced as [`write_pair`] does.
fn write_gltf(json: &[u8], bin_bytes: &[u8], path: &Path) -> Result<u64> {
    let mut doc: serde_json::Value = serde_json::from_slice(json)
        .map_err(|e| Error::Encode(format!("re-reading our own glTF: {e}")))?;
    let bin = versioned_bin_path(path, bin_bytes);
    if let Some(b0) = doc
        .get_mut("buffers")
        .and_then(|b| b.get_mut(0))
        .and_then(|b| b.as_object_mut())
    {
        b0.insert("uri".into(), percent_encode(&file_name(&bin)).into());
    }
    let json = serde_json::to_vec(&doc).map_err(|e| Error::Encode(format!("glTF JSON: {e}")))?;
    write_pair(path, &json, bin_bytes, &bin)
}

/// Writes `.gltf` JSON and its `.bin` (at `bin`, a name no other content has): both completely
/// to temporary names first; then the `.bin` is renamed into place, then the `.gltf`, and last
/// the `.bin` the old `.gltf` named is removed.
fn write_pair(path: &Path, json: &[u8], bin_bytes: &[u8], bin: &Path) -> Result<u64> {
    let old_bin = bin_of_gltf(path).filter(|old| old != bin);
    let tmp_bin = write_temp(bin, bin_bytes)?;
    let tmp_json = match write_temp(path, json) {
        Ok(t) => t,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp_bin);
            return Err(e);
        }
    };
    if let Err(e) = commit(&tmp_bin, bin) {
        let _ = std::fs::remove_file(&tmp_json);
        return Err(e);
    }
    commit(&tmp_json, path)?;
    if let Some(old) = old_bin {
        let _ = std::fs::remove_file(old);
    }
    Ok((json.len() + bin_bytes.len()) as u64)
}

/// Percent-encodes the characters a relative URI cannot hold as they are.
fn percent_encode(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_bounds_come_out_as_the_shortest_decimal_of_their_float32() {
        // 22.924911499023438 is a float32 (a key time on the 2^-16 grid) whose exact double a
        // fast, not correctly rounding, JSON reader takes one bit off, and then keeps long
        for (exact, short) in [
            (22.924911499023438f64, "22.924911"),
            (2.5000200271606445, "2.50002"),
            (0.008333333767950535, "0.008333334"),
        ] {
            assert_eq!(exact as f32 as f64, exact, "{exact} is a float32");
            let json =
                format!(r#"{{"accessors":[{{"byteOffset":0,"min":[0.0],"max":[{exact:?}]}}]}}"#);
            let out = String::from_utf8(without_defaults(json.as_bytes()).unwrap()).unwrap();
            assert_eq!(
                out,
                format!(r#"{{"accessors":[{{"max":[{short}],"min":[0]}}]}}"#)
            );
            assert_eq!(short.parse::<f32>().unwrap(), exact as f32);
        }
    }
}

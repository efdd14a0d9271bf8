//! `EXT_meshopt_compression` for glTF skeleton animations: writing ([`encode`]) and reading
//! ([`decode`], [`decode_root`]).
//!
//! # Writing
//!
//! [`encode`] rewrites a document made by our writer (one GLB buffer; inverse bind matrices, key
//! times and key values as accessors) the way `gltfpack -cc` lays out animation data: the
//! accessors are regrouped into one buffer view per kind of data (every view then holds elements
//! of one size, which the attribute codec needs), and each view is stored as
//!
//! * rotation outputs (LINEAR/STEP): the QUATERNION filter with [`Options::rotation_bits`] bits
//!   per component, so the accessor becomes `SHORT` normalized `VEC4` (8 bytes per key); with
//!   [`Options::rotation_falloff`], fewer bits for nodes whose subtree reaches less far (the
//!   filter stores each quaternion's scale with it, so one view can mix bit depths), and with
//!   [`Options::rotation_accessor_bits`], bits chosen per accessor;
//! * translation and scale outputs: the EXPONENTIAL filter with a shared exponent per vector and
//!   [`Options::vector_bits`] mantissa bits (accessor stays `FLOAT VEC3`);
//! * key times: no filter (lossless); EXPONENTIAL with one exponent for all, exactly, where every
//!   time sits on one power-of-two grid (small integers the codec packs well: always tried);
//!   or EXPONENTIAL with [`Options::time_bits`] when that is set;
//! * anything else (inverse bind matrices, CUBICSPLINE outputs, weights): no filter (lossless).
//!
//! For every view the smallest of these forms is kept: the plain bytes (uncompressed view in the
//! GLB buffer), the attribute codec on the plain bytes (filter NONE, lossless), for key times on
//! one grid the codec after the exact EXPONENTIAL form (lossless, whatever the options), and the
//! attribute codec after the lossy filter (only when its option is set). Compressed views point at a
//! fallback buffer without data (`byteLength` only, `"fallback": true`), so the extension is
//! listed in both `extensionsUsed` and `extensionsRequired`. The attribute codec is written in
//! format version 0 (header byte `0xa0`), the only one `EXT_meshopt_compression` allows.
//!
//! # Precision
//!
//! The filters are lossy; the attribute codec itself is exact. What a reader gets back is
//! *defined by the decoder*, not by the encoder's arithmetic: run [`decode_root`] on the encoded
//! document and measure error on what it returns. Those bytes are exactly what this module's
//! decoder (meshoptimizer's reference C++ decoder) produces, and they are deterministic. The
//! QUATERNION filter stores the three smallest components scaled by sqrt(2) as K-bit signed
//! integers plus the index of the largest component, which the decoder rebuilds as
//! `sqrt(1 - x² - y² - z²)` and rounds, like the others, to 16-bit normalized integers; so a
//! decoded rotation is within about `1 / (sqrt(2) * (2^(K-1) - 1))` per component of the input
//! and is not exactly unit length. Its sign is canonical (largest component positive), which
//! may flip between neighbouring keys: interpolate with the shortest-path slerp that glTF
//! specifies. The specification allows decoders one unit in the last place of difference
//! in filter output, so a SIMD decoder (three.js's WebAssembly one) may differ from ours by 1 in
//! an int16 component (about 3e-5).
//!
//! # Reading
//!
//! [`decode`] turns a GLB that uses `EXT_meshopt_compression` (or `KHR_meshopt_compression`)
//! into a plain GLB document that the `gltf` crate loads: every compressed view is decoded (all
//! three modes and all filters), all views are packed into the one GLB buffer, fallback buffers
//! and the extension are removed. Hostile input gives an [`Error`], never a panic; the amount of
//! memory a file can make the decoder allocate is bounded by [`MAX_DECODED_BYTES`] and by the
//! size of its compressed data.
//!
//! The document types are `gltf_json`'s; its `extensions` feature must be on (it keeps unknown
//! extension objects, which is where `EXT_meshopt_compression` lives).

use std::os::raw::c_void;

use bvh2gltf_core::tree;
use gltf_json as json;
use json::accessor::{ComponentType, GenericComponentType, Type};
use json::validation::{Checked, USize64};
use meshopt::ffi;
use serde_json::{Map, Value};

/// The extension name this module writes (and reads).
pub const EXT: &str = "EXT_meshopt_compression";
/// The Khronos successor, which this module also reads (it allows codec version 1 and the COLOR
/// filter).
pub const KHR: &str = "KHR_meshopt_compression";
/// The largest total size of decoded buffer views [`decode`] accepts (1 GiB).
pub const MAX_DECODED_BYTES: u64 = 1 << 30;

/// What can go wrong when encoding or decoding.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The bytes are not a well-formed GLB container.
    #[error("not a valid GLB file: {0}")]
    Glb(String),
    /// The JSON chunk is not a glTF document.
    #[error("invalid glTF JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The document is inconsistent (dangling index, range outside its buffer, bad layout).
    #[error("invalid glTF document: {0}")]
    Document(String),
    /// An `EXT_meshopt_compression` object breaks the extension's rules.
    #[error("bufferView {view}: invalid {EXT} object: {reason}")]
    Extension {
        /// The buffer view index.
        view: usize,
        /// What is wrong.
        reason: String,
    },
    /// The compressed bytes of a view do not decode (truncated or corrupt data).
    #[error(
        "bufferView {view}: compressed data is truncated or corrupt (meshoptimizer code {code})"
    )]
    Corrupt {
        /// The buffer view index.
        view: usize,
        /// The decoder's result code (negative).
        code: i32,
    },
    /// The decoded data of the file would exceed [`MAX_DECODED_BYTES`] or what its compressed
    /// data can hold.
    #[error("bufferView {view}: declared size {bytes} bytes is more than its data can decode to or than the limit")]
    TooLarge {
        /// The buffer view index.
        view: usize,
        /// The declared decoded size.
        bytes: u64,
    },
    /// A valid document that this module does not handle.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// An accessor's values cannot go through the requested filter (not finite, zero quaternion).
    #[error("accessor {accessor}: {reason}")]
    Data {
        /// The accessor index.
        accessor: usize,
        /// What is wrong.
        reason: String,
    },
    /// An [`Options`] field is out of range.
    #[error("invalid option: {0}")]
    Options(String),
}

/// The result type of this module.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The compression mode of a view (the `mode` property).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// Vertex attribute codec (`"ATTRIBUTES"`): any data, `byteStride` a multiple of 4.
    Attributes,
    /// Triangle index codec (`"TRIANGLES"`).
    Triangles,
    /// Index sequence codec (`"INDICES"`).
    Indices,
}

/// The post-decode filter of an ATTRIBUTES view (the `filter` property).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Filter {
    /// Data used as decoded.
    None,
    /// Octahedral unit vectors.
    Octahedral,
    /// Unit quaternions, three K-bit components plus the index of the dropped one.
    Quaternion,
    /// 8-bit exponent and 24-bit mantissa per 32-bit value.
    Exponential,
    /// YCoCg colours (`KHR_meshopt_compression` only).
    Color,
}

/// How the EXPONENTIAL filter shares exponents (meshoptimizer's `meshopt_EncodeExpMode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ExpMode {
    /// One exponent per component of each vector (most precise, least compressible).
    Separate,
    /// One exponent per vector, the largest of its components (gltfpack's choice for
    /// translations: error relative to the vector's largest component).
    SharedVector,
    /// One exponent per component over the whole view: fixed point per axis, error relative to
    /// the largest magnitude that axis takes anywhere in the view.
    SharedComponent,
}

/// Encoder settings. [`Options::default`] is gltfpack `-cc`'s: 12-bit quaternions, 16-bit
/// translation and scale mantissas with a shared exponent per vector, lossless key times.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Options {
    /// Bits per component (4..=16) of the QUATERNION filter for rotation outputs; `None` stores
    /// rotations losslessly (codec on their original bytes).
    pub rotation_bits: Option<u8>,
    /// Fewer QUATERNION bits where a rotation moves less: `Some(k)` gives the rotation output of a
    /// node whose subtree reaches `2^(k + m)` times less far than the farthest-reaching node with
    /// a rotation channel in any animation of the document `m` bits fewer than
    /// [`Options::rotation_bits`] (at least 4); `None` gives every rotation the same bits. Reach
    /// is read from the nodes' rest translations.
    pub rotation_falloff: Option<u8>,
    /// QUATERNION bits per accessor (by accessor index), overriding [`Options::rotation_bits`]
    /// and [`Options::rotation_falloff`] where an entry is in 4..=16; other entries and
    /// accessors past the end use them. Ignored when `rotation_bits` is `None`.
    pub rotation_accessor_bits: Vec<u8>,
    /// Mantissa bits (1..=24, sign included) of the EXPONENTIAL filter for translation and scale
    /// outputs; `None` stores them losslessly.
    pub vector_bits: Option<u8>,
    /// Exponent sharing for translation and scale outputs.
    pub vector_mode: ExpMode,
    /// Mantissa bits (1..=24) of the EXPONENTIAL filter for key times (one exponent per time);
    /// `None` (the default) stores them losslessly. Used only where the decoded times stay
    /// strictly increasing.
    pub time_bits: Option<u8>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            rotation_bits: Some(12),
            rotation_falloff: None,
            rotation_accessor_bits: Vec::new(),
            vector_bits: Some(16),
            vector_mode: ExpMode::SharedVector,
            time_bits: None,
        }
    }
}

/// The result of [`encode`]: the new GLB binary chunk and what was done to each view.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Encoded {
    /// The new contents of buffer 0 (the GLB BIN chunk), padded to 4 bytes.
    pub bin: Vec<u8>,
    /// One entry per buffer view of the new document, in view order.
    pub views: Vec<ViewReport>,
}

/// How one buffer view of an encoded document is stored.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ViewReport {
    /// The view's name (`keyTimes`, `rotations`, `translations`, `scales`, or the name of the
    /// original view the data came from).
    pub name: Option<String>,
    /// Decoded size in bytes (the view's `byteLength`).
    pub decoded_bytes: usize,
    /// Bytes the view takes in the binary chunk.
    pub stored_bytes: usize,
    /// `None` for a view stored uncompressed, else the filter of its compressed form.
    pub filter: Option<Filter>,
}

/// A decoded document: no compression extension, one buffer (the GLB BIN chunk).
#[derive(Clone, Debug)]
pub struct Decoded {
    /// The document; `buffers` holds exactly one buffer without URI when `bin` is not empty.
    pub root: json::Root,
    /// The binary chunk.
    pub bin: Vec<u8>,
}

impl Decoded {
    /// The decoded document as GLB bytes.
    pub fn to_glb(&self) -> Result<Vec<u8>> {
        write_glb(&self.root, &self.bin)
    }
}

// ---------------------------------------------------------------------------------------------
// GLB container

/// Splits a GLB file into its JSON chunk and optional BIN chunk (checked, never panics).
pub fn read_glb(glb: &[u8]) -> Result<(&[u8], Option<&[u8]>)> {
    let u32_at = |at: usize| -> Option<u32> {
        let b = glb.get(at..at.checked_add(4)?)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if glb.len() < 20 || &glb[0..4] != b"glTF" {
        return Err(Error::Glb("no glTF header".into()));
    }
    if u32_at(4) != Some(2) {
        return Err(Error::Glb("not GLB version 2".into()));
    }
    let total = u32_at(8).unwrap_or(0) as usize;
    if total > glb.len() || total < 20 {
        return Err(Error::Glb(format!(
            "header length {total} does not fit the {} bytes read",
            glb.len()
        )));
    }
    let glb = &glb[..total];
    let mut at = 12;
    let mut json = None;
    let mut bin = None;
    while at < total {
        let (len, kind) = match (u32_at(at), glb.get(at + 4..at + 8)) {
            (Some(l), Some(k)) => (l as usize, k),
            _ => return Err(Error::Glb("truncated chunk header".into())),
        };
        let start = at + 8;
        let end = start
            .checked_add(len)
            .filter(|&e| e <= total)
            .ok_or_else(|| Error::Glb("chunk runs past the end of the file".into()))?;
        match (kind, json.is_none(), bin.is_none()) {
            (b"JSON", true, _) => json = Some(&glb[start..end]),
            (b"BIN\0", false, true) => bin = Some(&glb[start..end]),
            (b"JSON", false, _) | (b"BIN\0", _, _) => {
                return Err(Error::Glb("misplaced or repeated chunk".into()))
            }
            _ => {} // unknown chunk types are skipped, as the spec asks
        }
        at = end.checked_add(3).map(|e| e & !3).unwrap_or(usize::MAX);
    }
    match json {
        Some(j) => Ok((j, bin)),
        None => Err(Error::Glb("no JSON chunk".into())),
    }
}

/// Assembles a GLB file from a document and its binary chunk (chunks padded to 4 bytes).
pub fn write_glb(root: &json::Root, bin: &[u8]) -> Result<Vec<u8>> {
    let json = serde_json::to_vec(root)?;
    let mut out = crate::glb::head(&json, bin.len())
        .ok_or_else(|| Error::Unsupported("GLB over 4 GiB".into()))?;
    out.extend_from_slice(bin);
    out.resize(out.len() + bin.len().div_ceil(4) * 4 - bin.len(), 0);
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Decoding

/// Decodes a GLB file that may use `EXT_meshopt_compression` / `KHR_meshopt_compression` into a
/// plain document (see the module docs). A file without compression comes back repacked.
pub fn decode(glb: &[u8]) -> Result<Decoded> {
    let (json_bytes, bin) = read_glb(glb)?;
    let mut root = json::Root::from_slice(json_bytes)?;
    let bin = decode_root(&mut root, bin)?;
    Ok(Decoded { root, bin })
}

/// Decodes a parsed document in place; `bin` is the GLB BIN chunk (buffer 0 when that buffer has
/// no URI). Returns the new buffer 0 contents: every view, decoded, packed at 4-byte aligned
/// offsets. Afterwards `root` has one buffer (none if there are no views), no compressed views and
/// no meshopt extension in `extensionsUsed`/`extensionsRequired`; `KHR_mesh_quantization` is
/// dropped too when the document has no meshes, since it then has no effect (core glTF already
/// allows normalized integer animation outputs) and the `gltf` crate refuses it.
pub fn decode_root(root: &mut json::Root, bin: Option<&[u8]>) -> Result<Vec<u8>> {
    let sources: Vec<Source> = root
        .buffers
        .iter()
        .enumerate()
        .map(|(i, b)| match (&b.uri, i, bin) {
            (None, 0, Some(bin)) => Source::Data(bin),
            (Some(_), _, _) => Source::External,
            _ => Source::Empty,
        })
        .collect();
    let mut out: Vec<u8> = Vec::new();
    let mut total: u64 = 0;
    let mut placed = Vec::with_capacity(root.buffer_views.len());
    for (vi, view) in root.buffer_views.iter().enumerate() {
        let length = view.byte_length.0;
        total = total.saturating_add(length);
        if total > MAX_DECODED_BYTES {
            return Err(Error::TooLarge {
                view: vi,
                bytes: length,
            });
        }
        let ext = view.extensions.as_ref().and_then(|e| {
            e.others
                .get(EXT)
                .map(|v| (v, false))
                .or_else(|| e.others.get(KHR).map(|v| (v, true)))
        });
        let at = align4(out.len());
        out.resize(at, 0);
        match ext {
            Some((value, khr)) => {
                let ev = ExtView::parse(vi, value, khr)?;
                if ev.count.checked_mul(ev.stride) != Some(length) {
                    return Err(ext_err(
                        vi,
                        format!(
                            "count {} x byteStride {} is not the bufferView byteLength {length}",
                            ev.count, ev.stride
                        ),
                    ));
                }
                if let Some(s) = view.byte_stride {
                    if s.0 as u64 != ev.stride {
                        return Err(ext_err(
                            vi,
                            "byteStride differs from the bufferView's".into(),
                        ));
                    }
                }
                let data = source_range(&sources, ev.buffer, ev.offset, ev.length, vi)?;
                let decoded = decode_stream(vi, &ev, data)?;
                out.extend_from_slice(&decoded);
            }
            None => {
                let offset = view.byte_offset.map_or(0, |o| o.0);
                let data = source_range(&sources, view.buffer.value() as u64, offset, length, vi)?;
                out.extend_from_slice(data);
            }
        }
        placed.push(at);
    }
    out.resize(align4(out.len()), 0);

    for (view, at) in root.buffer_views.iter_mut().zip(placed) {
        view.buffer = json::Index::new(0);
        view.byte_offset = Some(USize64::from(at));
        if let Some(e) = &mut view.extensions {
            e.others.remove(EXT);
            e.others.remove(KHR);
            if e.others.is_empty() {
                view.extensions = None;
            }
        }
    }
    root.buffers = if out.is_empty() && root.buffer_views.is_empty() {
        Vec::new()
    } else {
        vec![json::Buffer {
            byte_length: USize64::from(out.len()),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        }]
    };
    let no_meshes = root.meshes.is_empty();
    let keep = |e: &String| e != EXT && e != KHR && !(no_meshes && e == "KHR_mesh_quantization");
    root.extensions_used.retain(keep);
    root.extensions_required.retain(keep);
    Ok(out)
}

enum Source<'a> {
    Data(&'a [u8]),
    External,
    Empty,
}

fn source_range<'a>(
    sources: &[Source<'a>],
    buffer: u64,
    offset: u64,
    length: u64,
    view: usize,
) -> Result<&'a [u8]> {
    let data = match usize::try_from(buffer).ok().and_then(|b| sources.get(b)) {
        Some(Source::Data(d)) => *d,
        Some(Source::External) => {
            return Err(Error::Unsupported(format!(
                "bufferView {view} reads buffer {buffer}, which has a URI; only GLB-embedded data is read"
            )))
        }
        Some(Source::Empty) => {
            return Err(Error::Document(format!(
                "bufferView {view} reads buffer {buffer}, which has no data (a fallback buffer needs {EXT} on the view)"
            )))
        }
        None => {
            return Err(Error::Document(format!(
                "bufferView {view} reads buffer {buffer}, which does not exist"
            )))
        }
    };
    offset
        .checked_add(length)
        .filter(|&end| end <= data.len() as u64)
        .map(|end| &data[offset as usize..end as usize])
        .ok_or_else(|| {
            Error::Document(format!(
                "bufferView {view}: bytes {offset}+{length} are outside buffer {buffer} ({} bytes)",
                data.len()
            ))
        })
}

/// A parsed and checked extension object.
#[derive(Clone, Copy, Debug)]
struct ExtView {
    buffer: u64,
    offset: u64,
    length: u64,
    stride: u64,
    count: u64,
    mode: Mode,
    filter: Filter,
    khr: bool,
}

fn ext_err(view: usize, reason: String) -> Error {
    Error::Extension { view, reason }
}

impl ExtView {
    fn parse(view: usize, value: &Value, khr: bool) -> Result<ExtView> {
        let obj = value
            .as_object()
            .ok_or_else(|| ext_err(view, "not an object".into()))?;
        let uint = |key: &str, default: Option<u64>| -> Result<u64> {
            match obj.get(key) {
                Some(v) => v
                    .as_u64()
                    .ok_or_else(|| ext_err(view, format!("{key} is not a non-negative integer"))),
                None => default.ok_or_else(|| ext_err(view, format!("{key} is missing"))),
            }
        };
        let text = |key: &str, default: Option<&'static str>| -> Result<String> {
            match obj.get(key) {
                Some(Value::String(s)) => Ok(s.clone()),
                Some(_) => Err(ext_err(view, format!("{key} is not a string"))),
                None => default
                    .map(str::to_string)
                    .ok_or_else(|| ext_err(view, format!("{key} is missing"))),
            }
        };
        let mode = match text("mode", None)?.as_str() {
            "ATTRIBUTES" => Mode::Attributes,
            "TRIANGLES" => Mode::Triangles,
            "INDICES" => Mode::Indices,
            m => return Err(ext_err(view, format!("unknown mode {m:?}"))),
        };
        let filter = match text("filter", Some("NONE"))?.as_str() {
            "NONE" => Filter::None,
            "OCTAHEDRAL" => Filter::Octahedral,
            "QUATERNION" => Filter::Quaternion,
            "EXPONENTIAL" => Filter::Exponential,
            "COLOR" if khr => Filter::Color,
            f => return Err(ext_err(view, format!("unknown filter {f:?}"))),
        };
        let ev = ExtView {
            buffer: uint("buffer", None)?,
            offset: uint("byteOffset", Some(0))?,
            length: uint("byteLength", None)?,
            stride: uint("byteStride", None)?,
            count: uint("count", None)?,
            mode,
            filter,
            khr,
        };
        let s = ev.stride;
        let rule = match (mode, filter) {
            (Mode::Attributes, _) if s == 0 || s % 4 != 0 || s > 256 => {
                Some("ATTRIBUTES needs a byteStride that is a multiple of 4 and at most 256")
            }
            (Mode::Triangles | Mode::Indices, _) if s != 2 && s != 4 => {
                Some("TRIANGLES and INDICES need a byteStride of 2 or 4")
            }
            (Mode::Triangles | Mode::Indices, f) if f != Filter::None => {
                Some("TRIANGLES and INDICES take no filter")
            }
            (Mode::Triangles, _) if ev.count % 3 != 0 => {
                Some("TRIANGLES needs a count divisible by 3")
            }
            (_, Filter::Octahedral | Filter::Color) if s != 4 && s != 8 => {
                Some("OCTAHEDRAL and COLOR need a byteStride of 4 or 8")
            }
            (_, Filter::Quaternion) if s != 8 => Some("QUATERNION needs a byteStride of 8"),
            _ => None,
        };
        match rule {
            Some(r) => Err(ext_err(view, r.into())),
            None => Ok(ev),
        }
    }
}

/// Decodes one compressed stream (already checked by [`ExtView::parse`]) into `count * stride`
/// bytes.
fn decode_stream(view: usize, ev: &ExtView, data: &[u8]) -> Result<Vec<u8>> {
    let size = ev.count * ev.stride; // checked against byteLength <= MAX_DECODED_BYTES by the caller
    let len = data.len() as u64;
    // Each codec needs a minimum number of compressed bytes per decoded element: the attribute
    // codec 2 header bits per 16 bytes of data in version 0 (1/64), less in version 1 where a
    // whole byte channel can be declared constant (1/1024 is a safe bound); every triangle needs
    // a code byte and every index at least one byte.
    let fits = match ev.mode {
        Mode::Attributes => size <= len.saturating_mul(1024).saturating_add(ev.stride * 256),
        Mode::Triangles => ev.count / 3 <= len,
        Mode::Indices => ev.count <= len,
    };
    if !fits {
        return Err(Error::TooLarge { view, bytes: size });
    }
    let (header, versions): (u8, &[u8]) = match (ev.mode, ev.khr) {
        (Mode::Attributes, false) => (0xa0, &[0]),
        (Mode::Attributes, true) => (0xa0, &[0, 1]),
        (Mode::Triangles, _) => (0xe0, &[0, 1]),
        (Mode::Indices, _) => (0xd0, &[1]),
    };
    match data.first() {
        Some(&h) if h & 0xf0 == header && versions.contains(&(h & 0x0f)) => {}
        Some(&h) => {
            return Err(ext_err(
                view,
                format!(
                    "stream header byte {h:#04x} is not a supported {:?} format",
                    ev.mode
                ),
            ))
        }
        None => return Err(Error::Corrupt { view, code: -2 }),
    }
    let count = ev.count as usize;
    let stride = ev.stride as usize;
    // u32 storage keeps the buffer aligned for the filters' 16/32-bit access.
    let mut words = vec![0u32; (size as usize).div_ceil(4)];
    let dst = words.as_mut_ptr().cast::<c_void>();
    // SAFETY: `dst` has room for count * stride bytes; `data` is a valid slice; the codecs'
    // preconditions (stride multiple of 4 and <= 256 for attributes, 2 or 4 and count % 3 == 0 for
    // indices) were checked in ExtView::parse. The decoders are meant for untrusted input and
    // report malformed data through their return code.
    let code = unsafe {
        match ev.mode {
            Mode::Attributes => {
                ffi::meshopt_decodeVertexBuffer(dst, count, stride, data.as_ptr(), data.len())
            }
            Mode::Triangles => {
                ffi::meshopt_decodeIndexBuffer(dst, count, stride, data.as_ptr(), data.len())
            }
            Mode::Indices => {
                ffi::meshopt_decodeIndexSequence(dst, count, stride, data.as_ptr(), data.len())
            }
        }
    };
    if code != 0 {
        return Err(Error::Corrupt { view, code });
    }
    unfilter(ev.filter, &mut words, count, stride);
    let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_ne_bytes()).collect();
    bytes.truncate(size as usize);
    Ok(bytes)
}

/// Applies a decode filter in place to `count` elements of `stride` bytes held in `words`.
/// The stride must suit the filter (checked by the callers).
fn unfilter(filter: Filter, words: &mut [u32], count: usize, stride: usize) {
    debug_assert!(words.len() * 4 >= count * stride);
    let ptr = words.as_mut_ptr().cast::<c_void>();
    // SAFETY: `words` holds count * stride bytes, 4-byte aligned; stride rules per filter were
    // checked (octahedral/color 4 or 8, quaternion 8, exponential a multiple of 4).
    unsafe {
        match filter {
            Filter::None => {}
            Filter::Octahedral => ffi::meshopt_decodeFilterOct(ptr, count, stride),
            Filter::Quaternion => ffi::meshopt_decodeFilterQuat(ptr, count, stride),
            Filter::Exponential => ffi::meshopt_decodeFilterExp(ptr, count, stride),
            Filter::Color => ffi::meshopt_decodeFilterColor(ptr, count, stride),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Encoding

/// What an accessor holds, as far as compression is concerned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
enum Role {
    /// Not referenced yet (resolved to `Other`).
    Unset,
    /// Inverse bind matrices, CUBICSPLINE or weight outputs, unreferenced accessors: lossless.
    Other,
    /// Sampler input (FLOAT SCALAR).
    Time,
    /// LINEAR/STEP rotation output (VEC4).
    Rotation,
    /// LINEAR/STEP translation output (FLOAT VEC3).
    Translation,
    /// LINEAR/STEP scale output (FLOAT VEC3).
    Scale,
}

fn assign(roles: &mut [Role], index: usize, role: Role) -> Result<()> {
    let slot = roles
        .get_mut(index)
        .ok_or_else(|| Error::Document(format!("accessor {index} does not exist")))?;
    *slot = if *slot == Role::Unset || *slot == role {
        role
    } else {
        Role::Other
    };
    Ok(())
}

/// The QUATERNION bits `options` give each accessor of `root` (by index; what a rotation output
/// gets), or an empty list when every rotation gets [`Options::rotation_bits`] (and when that is
/// `None`: lossless).
pub fn rotation_bits(root: &json::Root, options: &Options) -> Vec<u8> {
    let Some(bits) = options.rotation_bits else {
        return Vec::new();
    };
    let overrides = options
        .rotation_accessor_bits
        .iter()
        .any(|b| (4..=16).contains(b));
    if options.rotation_falloff.is_none() && !overrides {
        return Vec::new();
    }
    let mut per = match options.rotation_falloff {
        Some(k) => rotation_bits_by_reach(root, bits, k),
        None => vec![bits; root.accessors.len()],
    };
    for (p, &b) in per.iter_mut().zip(&options.rotation_accessor_bits) {
        if (4..=16).contains(&b) {
            *p = b;
        }
    }
    per
}

/// QUATERNION bits per accessor for [`Options::rotation_falloff`] `k`: `bits` for the rotation
/// outputs of the farthest-reaching nodes (and for accessors no rotation channel uses), one bit
/// fewer for each further halving of the reach beyond `2^k`, at least 4. A node's reach is the
/// longest chain of rest translations below it.
fn rotation_bits_by_reach(root: &json::Root, bits: u8, k: u8) -> Vec<u8> {
    let n = root.nodes.len();
    // each node's parent (the first that lists it), then reach from the leaves up; a hierarchy
    // with a cycle or a link out of range gets the same bits everywhere
    let mut parents: Vec<Option<usize>> = vec![None; n];
    for (i, node) in root.nodes.iter().enumerate() {
        for c in node.children.iter().flatten() {
            if let Some(p @ None) = parents.get_mut(c.value()) {
                *p = Some(i);
            }
        }
    }
    let Some(order) = tree::topological_order(&parents) else {
        return vec![bits; root.accessors.len()];
    };
    let mut reach = vec![0.0f64; n];
    for &c in order.iter().rev() {
        if let Some(p) = parents[c] {
            let t = root.nodes[c].translation.unwrap_or([0.0; 3]);
            let len = t.iter().map(|v| (*v as f64) * (*v as f64)).sum::<f64>();
            reach[p] = reach[p].max(reach[c] + len.sqrt());
        }
    }
    let mut of_output: Vec<Option<f64>> = vec![None; root.accessors.len()];
    for anim in &root.animations {
        for ch in &anim.channels {
            if ch.target.path != Checked::Valid(json::animation::Property::Rotation) {
                continue;
            }
            let r = reach.get(ch.target.node.value()).copied();
            let s = anim.samplers.get(ch.sampler.value());
            if let (Some(r), Some(slot)) = (r, s.and_then(|s| of_output.get_mut(s.output.value())))
            {
                *slot = Some(slot.map_or(r, |o| o.max(r)));
            }
        }
    }
    let far = of_output.iter().flatten().copied().fold(0.0f64, f64::max);
    of_output
        .iter()
        .map(|r| {
            let halvings = match *r {
                Some(r) if far > 0.0 && r > 0.0 => (far / r).log2().floor().clamp(0.0, 16.0) as u8,
                Some(_) if far > 0.0 => 16, // moves nothing measured
                _ => 0,
            };
            bits.saturating_sub(halvings.saturating_sub(k)).max(4)
        })
        .collect()
}

/// One new buffer view: accessors of one role and one element layout.
struct Group {
    role: Role,
    key: (ComponentType, bool, Type),
    name: Option<String>,
    accessors: Vec<usize>,
    elem: usize,
    raw: Vec<u8>,
}

/// One way to store a group.
struct Choice {
    /// Decoded bytes of the view.
    decoded: Vec<u8>,
    /// Element size of the decoded view.
    elem: usize,
    /// Compressed bytes and filter, or `None` for an uncompressed view.
    compressed: Option<(Vec<u8>, Filter)>,
    /// New component type and normalized flag of the accessors, if they change.
    component: Option<ComponentType>,
}

impl Choice {
    fn stored(&self) -> usize {
        self.compressed
            .as_ref()
            .map_or(self.decoded.len(), |(c, _)| c.len())
    }
}

fn check_bits(name: &str, bits: Option<u8>, range: std::ops::RangeInclusive<u8>) -> Result<()> {
    match bits {
        Some(b) if !range.contains(&b) => Err(Error::Options(format!(
            "{name} is {b}, must be in {}..={}",
            range.start(),
            range.end()
        ))),
        _ => Ok(()),
    }
}

/// Compresses the animation data of a document made by our writer (see the module docs).
///
/// `root` must have exactly one buffer, without URI (the GLB chunk), whose bytes are `bin`; no
/// meshes, images or sparse accessors; and no meshopt extension yet. On success `root` is
/// rewritten in place (new buffer views, accessor views/offsets/component types and min/max,
/// fallback buffer, extension lists) and the new binary chunk is returned; on error `root` is
/// unchanged. Write the result with [`write_glb`] (or any GLB writer).
pub fn encode(root: &mut json::Root, bin: &[u8], options: &Options) -> Result<Encoded> {
    check_bits("rotation_bits", options.rotation_bits, 4..=16)?;
    check_bits("vector_bits", options.vector_bits, 1..=24)?;
    check_bits("time_bits", options.time_bits, 1..=24)?;
    let used = |e: &String| e == EXT || e == KHR;
    if root.extensions_used.iter().any(used) || root.extensions_required.iter().any(used) {
        return Err(Error::Unsupported(
            "the document is already meshopt-compressed".into(),
        ));
    }
    if root.buffers.len() != 1 || root.buffers[0].uri.is_some() {
        return Err(Error::Unsupported(
            "encode takes a document with exactly one buffer, the GLB binary chunk".into(),
        ));
    }
    if (bin.len() as u64) < root.buffers[0].byte_length.0 {
        return Err(Error::Document(format!(
            "buffer 0 declares {} bytes, the binary chunk has {}",
            root.buffers[0].byte_length.0,
            bin.len()
        )));
    }
    if !root.meshes.is_empty() {
        return Err(Error::Unsupported("documents with meshes".into()));
    }
    if root.images.iter().any(|i| i.buffer_view.is_some()) {
        return Err(Error::Unsupported("images stored in buffer views".into()));
    }
    if root.accessors.iter().any(|a| a.sparse.is_some()) {
        return Err(Error::Unsupported("sparse accessors".into()));
    }

    // Roles from how accessors are used.
    let mut roles = vec![Role::Unset; root.accessors.len()];
    for skin in &root.skins {
        if let Some(ibm) = skin.inverse_bind_matrices {
            assign(&mut roles, ibm.value(), Role::Other)?;
        }
    }
    for (ai, anim) in root.animations.iter().enumerate() {
        for s in &anim.samplers {
            assign(&mut roles, s.input.value(), Role::Time)?;
        }
        for ch in &anim.channels {
            let s = anim.samplers.get(ch.sampler.value()).ok_or_else(|| {
                Error::Document(format!(
                    "animation {ai}: sampler {} does not exist",
                    ch.sampler.value()
                ))
            })?;
            let cubic = matches!(
                s.interpolation,
                Checked::Valid(json::animation::Interpolation::CubicSpline)
            );
            use json::animation::Property as P;
            let role = match (&ch.target.path, cubic) {
                (Checked::Valid(P::Rotation), false) => Role::Rotation,
                (Checked::Valid(P::Translation), false) => Role::Translation,
                (Checked::Valid(P::Scale), false) => Role::Scale,
                _ => Role::Other,
            };
            assign(&mut roles, s.output.value(), role)?;
        }
        // Outputs of samplers no channel uses.
        for s in &anim.samplers {
            if roles.get(s.output.value()) == Some(&Role::Unset) {
                assign(&mut roles, s.output.value(), Role::Other)?;
            }
        }
    }

    // Group accessors by role and layout, gathering their bytes.
    let mut groups: Vec<Group> = Vec::new();
    let mut place: Vec<Option<(usize, usize)>> = vec![None; root.accessors.len()]; // (group, element offset)
    for (i, acc) in root.accessors.iter().enumerate() {
        let Some(view_index) = acc.buffer_view else {
            continue;
        };
        let (ct, ty) = match (&acc.component_type, &acc.type_) {
            (Checked::Valid(GenericComponentType(c)), Checked::Valid(t)) => (*c, *t),
            _ => return Err(Error::Document(format!("accessor {i}: invalid type"))),
        };
        let csize = ct.size();
        if csize < 4 && matches!(ty, Type::Mat2 | Type::Mat3 | Type::Mat4) {
            return Err(Error::Unsupported(format!(
                "accessor {i}: matrices of 1- or 2-byte components (column padding)"
            )));
        }
        let elem = csize * ty.multiplicity();
        let mut role = match roles[i] {
            Role::Unset => Role::Other,
            r => r,
        };
        let float = ct == ComponentType::F32;
        role = match role {
            Role::Time if !(float && ty == Type::Scalar) => Role::Other,
            Role::Rotation if ty != Type::Vec4 || !(float || acc.normalized) => Role::Other,
            Role::Translation | Role::Scale if !(float && ty == Type::Vec3) => Role::Other,
            r => r,
        };
        let view = root
            .buffer_views
            .get(view_index.value())
            .ok_or_else(|| Error::Document(format!("accessor {i}: bufferView does not exist")))?;
        if view.buffer.value() != 0 {
            return Err(Error::Document(format!(
                "bufferView {} reads a missing buffer",
                view_index.value()
            )));
        }
        let stride = view.byte_stride.map_or(elem, |s| s.0);
        let view_start = view.byte_offset.map_or(0, |o| o.0);
        let view_end = view_start.checked_add(view.byte_length.0);
        let start = view_start.checked_add(acc.byte_offset.map_or(0, |o| o.0));
        let count = acc.count.0;
        let end = match count {
            0 => start,
            n => (n - 1)
                .checked_mul(stride as u64)
                .and_then(|x| x.checked_add(elem as u64))
                .and_then(|x| x.checked_add(start?)),
        };
        let (start, count) = match (start, end, view_end) {
            (Some(s), Some(e), Some(ve)) if stride >= elem && e <= ve && ve <= bin.len() as u64 => {
                (s as usize, count as usize)
            }
            _ => {
                return Err(Error::Document(format!(
                    "accessor {i}: elements lie outside bufferView {}",
                    view_index.value()
                )))
            }
        };
        let key = (ct, acc.normalized, ty);
        let g = match groups.iter().position(|g| g.role == role && g.key == key) {
            Some(g) => g,
            None => {
                let name = match role {
                    Role::Time => Some("keyTimes".to_string()),
                    Role::Rotation => Some("rotations".to_string()),
                    Role::Translation => Some("translations".to_string()),
                    Role::Scale => Some("scales".to_string()),
                    _ => view.name.clone(),
                };
                groups.push(Group {
                    role,
                    key,
                    name,
                    accessors: Vec::new(),
                    elem,
                    raw: Vec::new(),
                });
                groups.len() - 1
            }
        };
        let group = &mut groups[g];
        place[i] = Some((g, group.raw.len() / elem));
        group.accessors.push(i);
        if stride == elem {
            group
                .raw
                .extend_from_slice(&bin[start..start + count * elem]);
        } else {
            for k in 0..count {
                let at = start + k * stride;
                group.raw.extend_from_slice(&bin[at..at + elem]);
            }
        }
    }

    // Choose how to store each group.
    let mut choices = Vec::with_capacity(groups.len());
    for (gi, g) in groups.iter().enumerate() {
        let mut best = Choice {
            decoded: g.raw.clone(),
            elem: g.elem,
            compressed: None,
            component: None,
        };
        let mut consider = |c: Choice| {
            if c.stored() < best.stored() {
                best = c;
            }
        };
        if let Some(c) = compress_choice(gi, &g.raw, g.elem, Filter::None, None)? {
            consider(c);
        }
        // key times that all sit on one power-of-two grid: EXPONENTIAL with that one exponent
        // stores them exactly, as small integers the codec's deltas pack well
        if g.role == Role::Time {
            let first = g.accessors.first().copied().unwrap_or(0);
            let t = group_floats(g, &root.accessors, first).unwrap_or_default();
            for e in grid_exponents(&t) {
                let words = grid_words(&t, e);
                if let Some(c) = compress_choice(gi, &words, 4, Filter::Exponential, None)? {
                    // (exact bit for bit, or not taken: -0.0 decodes as +0.0)
                    if c.decoded == g.raw {
                        consider(c);
                    }
                }
            }
        }
        let first = g.accessors.first().copied().unwrap_or(0);
        match (g.role, options) {
            (
                Role::Rotation,
                Options {
                    rotation_bits: Some(bits),
                    ..
                },
            ) => {
                let q = group_floats(g, &root.accessors, first)?;
                let per = rotation_bits(root, options);
                let enc = if per.is_empty() {
                    encode_quat(&q, *bits, first)?
                } else {
                    let mut enc = Vec::with_capacity(q.len() * 2);
                    let mut at = 0usize;
                    for &a in &g.accessors {
                        let n = root.accessors[a].count.0 as usize * 4;
                        let b = per.get(a).copied().unwrap_or(*bits);
                        enc.extend(encode_quat(&q[at..at + n], b, a)?);
                        at += n;
                    }
                    enc
                };
                if let Some(c) =
                    compress_choice(gi, &enc, 8, Filter::Quaternion, Some(ComponentType::I16))?
                {
                    consider(c);
                }
            }
            (
                Role::Translation | Role::Scale,
                Options {
                    vector_bits: Some(bits),
                    ..
                },
            ) => {
                let v = group_floats(g, &root.accessors, first)?;
                let enc = encode_exp(&v, 3, *bits, options.vector_mode);
                if let Some(c) = compress_choice(gi, &enc, 12, Filter::Exponential, None)? {
                    consider(c);
                }
            }
            (
                Role::Time,
                Options {
                    time_bits: Some(bits),
                    ..
                },
            ) => {
                let t = group_floats(g, &root.accessors, first)?;
                let enc = encode_exp(&t, 1, *bits, ExpMode::Separate);
                if let Some(c) = compress_choice(gi, &enc, 4, Filter::Exponential, None)? {
                    if times_increasing(g, &root.accessors, &c.decoded) {
                        consider(c);
                    }
                }
            }
            _ => {}
        }
        choices.push(best);
    }

    // Lay out the new document.
    let mut out = Vec::new();
    let mut fallback_len = 0usize;
    let mut views = Vec::with_capacity(groups.len());
    let mut reports = Vec::with_capacity(groups.len());
    for (g, c) in groups.iter().zip(&choices) {
        let (buffer, offset, ext, stored, filter) = match &c.compressed {
            Some((data, filter)) => {
                let at = align4(out.len());
                out.resize(at, 0);
                out.extend_from_slice(data);
                let fb = align4(fallback_len);
                fallback_len = fb + c.decoded.len();
                let mut ext = Map::new();
                ext.insert("buffer".into(), 0.into());
                ext.insert("byteOffset".into(), at.into());
                ext.insert("byteLength".into(), data.len().into());
                ext.insert("byteStride".into(), c.elem.into());
                ext.insert("mode".into(), "ATTRIBUTES".into());
                if *filter != Filter::None {
                    ext.insert("filter".into(), filter_name(*filter).into());
                }
                ext.insert("count".into(), (c.decoded.len() / c.elem).into());
                let mut others = Map::new();
                others.insert(EXT.into(), Value::Object(ext));
                (1, fb, Some(others), data.len(), Some(*filter))
            }
            None => {
                let at = align4(out.len());
                out.resize(at, 0);
                out.extend_from_slice(&c.decoded);
                (0, at, None, c.decoded.len(), None)
            }
        };
        views.push(json::buffer::View {
            buffer: json::Index::new(buffer),
            byte_length: USize64::from(c.decoded.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            // names only in the report: in the file they would only add JSON
            name: None,
            target: None,
            extensions: ext.map(|others| json::extensions::buffer::View { others }),
            extras: Default::default(),
        });
        reports.push(ViewReport {
            name: g.name.clone(),
            decoded_bytes: c.decoded.len(),
            stored_bytes: stored,
            filter,
        });
    }
    out.resize(align4(out.len()), 0);

    // Accessors: new view, offset, component type and min/max from the decoded values.
    for (i, acc) in root.accessors.iter_mut().enumerate() {
        let Some((g, first)) = place[i] else { continue };
        let c = &choices[g];
        acc.buffer_view = Some(json::Index::new(g as u32));
        acc.byte_offset = Some(USize64::from(first * c.elem));
        if let Some(ct) = c.component {
            acc.component_type = Checked::Valid(GenericComponentType(ct));
            acc.normalized = true;
        }
        if acc.min.is_some() || acc.max.is_some() {
            let ct = match acc.component_type {
                Checked::Valid(GenericComponentType(ct)) => ct,
                Checked::Invalid => unreachable!("checked above"),
            };
            let n = match acc.type_ {
                Checked::Valid(t) => t.multiplicity(),
                Checked::Invalid => unreachable!("checked above"),
            };
            let count = acc.count.0 as usize;
            let bytes = &c.decoded[first * c.elem..(first + count) * c.elem];
            let (lo, hi) = min_max(bytes, ct, n);
            if acc.min.is_some() {
                acc.min = Some(lo);
            }
            if acc.max.is_some() {
                acc.max = Some(hi);
            }
        }
    }
    root.buffer_views = views;
    root.buffers[0].byte_length = USize64::from(out.len());
    if fallback_len > 0 {
        let mut fb = Map::new();
        fb.insert("fallback".into(), true.into());
        let mut others = Map::new();
        others.insert(EXT.into(), Value::Object(fb));
        root.buffers.push(json::Buffer {
            byte_length: USize64::from(align4(fallback_len)),
            name: None,
            uri: None,
            extensions: Some(json::extensions::buffer::Buffer { others }),
            extras: Default::default(),
        });
        root.extensions_used.push(EXT.into());
        root.extensions_required.push(EXT.into());
    }
    Ok(Encoded {
        bin: out,
        views: reports,
    })
}

fn filter_name(f: Filter) -> &'static str {
    match f {
        Filter::None => "NONE",
        Filter::Octahedral => "OCTAHEDRAL",
        Filter::Quaternion => "QUATERNION",
        Filter::Exponential => "EXPONENTIAL",
        Filter::Color => "COLOR",
    }
}

fn align4(n: usize) -> usize {
    (n + 3) & !3
}

/// Compresses `data` (elements of `elem` bytes, already filter-encoded when `filter` is not
/// NONE) with the attribute codec, version 0, and decodes it back with our decoder. `None` when
/// the codec cannot take this element size.
fn compress_choice(
    group: usize,
    data: &[u8],
    elem: usize,
    filter: Filter,
    component: Option<ComponentType>,
) -> Result<Option<Choice>> {
    if elem == 0 || elem % 4 != 0 || elem > 256 || data.is_empty() {
        return Ok(None);
    }
    let count = data.len() / elem;
    // SAFETY: stride checked above; `buf` has the bound's size; `data` holds count * elem bytes.
    let compressed = unsafe {
        let bound = ffi::meshopt_encodeVertexBufferBound(count, elem);
        let mut buf = vec![0u8; bound];
        let n = ffi::meshopt_encodeVertexBufferLevel(
            buf.as_mut_ptr(),
            buf.len(),
            data.as_ptr().cast(),
            count,
            elem,
            2,
            0,
        );
        if n == 0 {
            return Err(Error::Document(format!(
                "group {group}: the vertex codec failed"
            )));
        }
        buf.truncate(n);
        buf
    };
    let ev = ExtView {
        buffer: 0,
        offset: 0,
        length: compressed.len() as u64,
        stride: elem as u64,
        count: count as u64,
        mode: Mode::Attributes,
        filter,
        khr: false,
    };
    // The decoded bytes readers get: our decoder's output on the stream we write.
    let decoded = decode_stream(usize::MAX, &ev, &compressed)?;
    Ok(Some(Choice {
        decoded,
        elem,
        compressed: Some((compressed, filter)),
        component,
    }))
}

/// The group's elements as floats (normalized integers mapped to [-1, 1] / [0, 1]).
fn group_floats(g: &Group, accessors: &[json::Accessor], first: usize) -> Result<Vec<f32>> {
    let (ct, normalized, _) = g.key;
    let csize = ct.size();
    let vals: Vec<f32> = g
        .raw
        .chunks_exact(csize)
        .map(|b| read_component(b, ct, normalized))
        .collect();
    if let Some(k) = vals.iter().position(|v| !v.is_finite()) {
        let elem = k * csize / g.elem;
        let acc = accessor_of(g, accessors, elem).unwrap_or(first);
        return Err(Error::Data {
            accessor: acc,
            reason: "value is not finite".into(),
        });
    }
    Ok(vals)
}

/// Which accessor of a group holds group element `elem`.
fn accessor_of(g: &Group, accessors: &[json::Accessor], elem: usize) -> Option<usize> {
    let mut at = 0usize;
    for &a in &g.accessors {
        let n = accessors[a].count.0 as usize;
        if elem < at + n {
            return Some(a);
        }
        at += n;
    }
    None
}

fn read_component(b: &[u8], ct: ComponentType, normalized: bool) -> f32 {
    let v = match ct {
        ComponentType::I8 => b[0] as i8 as f32,
        ComponentType::U8 => b[0] as f32,
        ComponentType::I16 => i16::from_le_bytes([b[0], b[1]]) as f32,
        ComponentType::U16 => u16::from_le_bytes([b[0], b[1]]) as f32,
        ComponentType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        ComponentType::F32 => return f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
    };
    if !normalized {
        return v;
    }
    match ct {
        ComponentType::I8 => (v / 127.0).max(-1.0),
        ComponentType::U8 => v / 255.0,
        ComponentType::I16 => (v / 32767.0).max(-1.0),
        ComponentType::U16 => v / 65535.0,
        _ => v,
    }
}

/// QUATERNION filter encoding (normalizing each quaternion first) to int16 x 4 bytes.
fn encode_quat(q: &[f32], bits: u8, first: usize) -> Result<Vec<u8>> {
    let mut unit = Vec::with_capacity(q.len());
    for quat in q.chunks_exact(4) {
        let len = quat.iter().map(|c| c * c).sum::<f32>().sqrt();
        if len < 1e-6 {
            return Err(Error::Data {
                accessor: first,
                reason: "a rotation output has zero length".into(),
            });
        }
        unit.extend(quat.iter().map(|c| c / len));
    }
    let count = unit.len() / 4;
    let mut words = vec![0u32; count * 2];
    // SAFETY: `words` holds count * 8 bytes; `unit` holds count * 4 floats; stride 8 and bits in
    // 4..=16 as the encoder requires (bits checked in `encode`).
    unsafe {
        ffi::meshopt_encodeFilterQuat(
            words.as_mut_ptr().cast(),
            count,
            8,
            bits as i32,
            unit.as_ptr(),
        );
    }
    Ok(words.iter().flat_map(|w| w.to_ne_bytes()).collect())
}

/// EXPONENTIAL filter words storing every value of `t` as an integer times `2^e` (`e` from
/// [`grid_exponents`]).
fn grid_words(t: &[f32], e: i32) -> Vec<u8> {
    let words = t.iter().map(|&v| {
        let m = (v as f64 * (-e as f64).exp2()) as i32;
        (m as u32 & 0x00ff_ffff) | ((e as u8 as u32) << 24)
    });
    words.flat_map(|w| w.to_le_bytes()).collect()
}

/// The exponents with which the EXPONENTIAL filter stores `t` exactly, one exponent for all
/// values, worth trying: the largest ([`grid_exponent`]); and where three quarters of the
/// values sit on a coarser grid (key times on a grid, a few on a finer one), the largest that
/// is a whole number of bytes below that grid, so that those values keep the codec's byte
/// deltas of the coarse grid (a finer grid 2^7 times finer puts them 7 bits up, where each
/// byte's delta wraps and costs its 8 bits). Empty where no exponent stores them all.
fn grid_exponents(t: &[f32]) -> Vec<i32> {
    let Some(all) = grid_exponent(t) else {
        return Vec::new();
    };
    let mut lows: Vec<i32> = t
        .iter()
        .filter(|&&v| v != 0.0)
        .filter_map(|&v| grid_exponent(&[v]))
        .collect();
    lows.sort_unstable();
    let mut out = vec![all];
    if let Some(&coarse) = lows.get(lows.len() / 4) {
        let aligned = coarse - 8 * (coarse - all + 7).div_euclid(8);
        let top = t.iter().fold(0f64, |m, &v| m.max((v as f64).abs()));
        if aligned != all && aligned >= -100 && top < (aligned as f64 + 23.0).exp2() {
            out.push(aligned);
        }
    }
    out
}

/// The largest exponent `e` (within -100..=100) such that every value of `t` is an integer
/// multiple of `2^e` of magnitude below `2^23`, or `None`.
fn grid_exponent(t: &[f32]) -> Option<i32> {
    let mut e = 100i32;
    let mut top = -200i32;
    let mut any = false;
    for &v in t {
        if !v.is_finite() {
            return None;
        }
        if v == 0.0 {
            continue;
        }
        let bits = v.abs().to_bits();
        let (exp, mant) = ((bits >> 23) as i32, bits & 0x007f_ffff);
        // value = full * 2^(exp - 150) for a normal float, mant * 2^-149 for a subnormal
        let (full, scale) = if exp == 0 {
            (mant, -149)
        } else {
            (mant | 0x0080_0000, exp - 150)
        };
        let low = scale + full.trailing_zeros() as i32;
        let high = scale + 32 - full.leading_zeros() as i32; // value < 2^high
        e = e.min(low);
        top = top.max(high);
        any = true;
    }
    if !any {
        return Some(0); // all zero
    }
    (e >= -100 && top - e <= 23).then_some(e)
}

/// EXPONENTIAL filter encoding of `n`-component float vectors.
fn encode_exp(v: &[f32], n: usize, bits: u8, mode: ExpMode) -> Vec<u8> {
    let count = v.len() / n;
    let mut words = vec![0u32; count * n];
    let mode = match mode {
        ExpMode::Separate => ffi::meshopt_EncodeExpMode_meshopt_EncodeExpSeparate,
        ExpMode::SharedVector => ffi::meshopt_EncodeExpMode_meshopt_EncodeExpSharedVector,
        ExpMode::SharedComponent => ffi::meshopt_EncodeExpMode_meshopt_EncodeExpSharedComponent,
    };
    // SAFETY: `words` and `v` hold count * n 32-bit values; stride n * 4 is a multiple of 4 and at
    // most 16; bits in 1..=24 (checked in `encode`); values are finite (checked by group_floats).
    unsafe {
        ffi::meshopt_encodeFilterExp(
            words.as_mut_ptr().cast(),
            count,
            n * 4,
            bits as i32,
            v.as_ptr(),
            mode,
        );
    }
    words.iter().flat_map(|w| w.to_ne_bytes()).collect()
}

/// True when every time accessor of the group stays strictly increasing in `decoded`.
fn times_increasing(g: &Group, accessors: &[json::Accessor], decoded: &[u8]) -> bool {
    let times: Vec<f32> = decoded
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let mut at = 0;
    for &a in &g.accessors {
        let n = accessors[a].count.0 as usize;
        let t = &times[at..at + n];
        if t.iter().any(|v| !v.is_finite()) || t.windows(2).any(|w| w[0] >= w[1]) {
            return false;
        }
        at += n;
    }
    true
}

/// Per-component min and max of stored elements, as glTF writes them (in component type units).
fn min_max(bytes: &[u8], ct: ComponentType, n: usize) -> (Value, Value) {
    let csize = ct.size();
    let mut lo = vec![f64::INFINITY; n];
    let mut hi = vec![f64::NEG_INFINITY; n];
    for (k, b) in bytes.chunks_exact(csize).enumerate() {
        let v = read_component(b, ct, false) as f64;
        let c = k % n;
        lo[c] = lo[c].min(v);
        hi[c] = hi[c].max(v);
    }
    let to_json = |v: Vec<f64>| -> Value {
        Value::Array(
            v.into_iter()
                .map(|x| {
                    if ct == ComponentType::F32 {
                        serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
                    } else {
                        Value::from(x as i64)
                    }
                })
                .collect(),
        )
    };
    (to_json(lo), to_json(hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use json::validation::Checked::Valid;

    use bvh2gltf_core::rng::Rng;

    fn push_view(
        root: &mut json::Root,
        bin: &mut Vec<u8>,
        bytes: &[u8],
        name: &str,
    ) -> json::Index<json::buffer::View> {
        let at = bin.len();
        bin.extend_from_slice(bytes);
        root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(at)),
            byte_stride: None,
            name: Some(name.into()),
            target: None,
            extensions: None,
            extras: Default::default(),
        })
    }

    fn accessor(
        view: json::Index<json::buffer::View>,
        offset: usize,
        count: usize,
        ty: Type,
        minmax: Option<(Value, Value)>,
    ) -> json::Accessor {
        json::Accessor {
            buffer_view: Some(view),
            byte_offset: Some(USize64::from(offset)),
            count: USize64::from(count),
            component_type: Valid(GenericComponentType(ComponentType::F32)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(ty),
            min: minmax.as_ref().map(|m| m.0.clone()),
            max: minmax.map(|m| m.1),
            name: None,
            normalized: false,
            sparse: None,
        }
    }

    fn f32s(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// A document laid out like our writer's: inverse bind matrices, one view of key-time sets,
    /// one view of mixed rotation (VEC4) and translation (VEC3) outputs, all f32.
    fn sample(keys: usize, tracks: usize, seed: u64) -> (json::Root, Vec<u8>) {
        sample_with(keys, tracks, seed, false)
    }

    /// As [`sample`]; `short` stores rotations as SHORT normalized (8 bytes per key).
    fn sample_with(keys: usize, tracks: usize, seed: u64, short: bool) -> (json::Root, Vec<u8>) {
        let mut rng = Rng::new(seed);
        let mut root = json::Root::default();
        let mut bin = Vec::new();
        let nodes = tracks.max(1);
        for k in 0..nodes {
            root.push(json::Node {
                name: Some(format!("j{k}")),
                ..Default::default()
            });
        }
        let ibm: Vec<f32> = (0..nodes)
            .flat_map(|k| {
                let mut m = [0.0f32; 16];
                m[0] = 1.0;
                m[5] = 1.0;
                m[10] = 1.0;
                m[15] = 1.0;
                m[13] = -(k as f32) * 0.37;
                m
            })
            .collect();
        let v = push_view(&mut root, &mut bin, &f32s(&ibm), "inverseBindMatrices");
        let ibm = root.push(accessor(v, 0, nodes, Type::Mat4, None));
        root.push(json::Skin {
            extensions: None,
            extras: Default::default(),
            inverse_bind_matrices: Some(ibm),
            joints: (0..nodes as u32).map(json::Index::new).collect(),
            name: None,
            skeleton: None,
        });
        // Two time sets: all keys, and every other key.
        let t_all: Vec<f32> = (0..keys).map(|i| i as f32 / 120.0).collect();
        let t_half: Vec<f32> = t_all.iter().step_by(2).copied().collect();
        let mut tb = f32s(&t_all);
        tb.extend(f32s(&t_half));
        let tv = push_view(&mut root, &mut bin, &tb, "keyTimes");
        let mm = |t: &[f32]| {
            (
                serde_json::json!([t[0]]),
                serde_json::json!([t[t.len() - 1]]),
            )
        };
        let times = [
            root.push(accessor(tv, 0, t_all.len(), Type::Scalar, Some(mm(&t_all)))),
            root.push(accessor(
                tv,
                t_all.len() * 4,
                t_half.len(),
                Type::Scalar,
                Some(mm(&t_half)),
            )),
        ];
        let mut values = Vec::new();
        let mut outs = Vec::new();
        for tr in 0..tracks {
            let n = if tr % 3 == 2 { t_half.len() } else { keys };
            let rotation = tr % 4 != 3;
            let phase = rng.unit() as f32 * 6.0;
            let at = values.len();
            for i in 0..n {
                let a = phase + i as f32 * 0.01 + rng.unit() as f32 * 1e-3;
                if rotation {
                    let (s, c) = (a * 0.5).sin_cos();
                    let ax = [0.6f32, 0.0, 0.8];
                    let mut q = [ax[0] * s, ax[1] * s, ax[2] * s, c];
                    if i % 7 == 0 {
                        q.iter_mut().for_each(|x| *x = -*x); // sign flips happen in real data
                    }
                    if short {
                        for c in q {
                            values.extend(((c * 32767.0).round() as i16).to_le_bytes());
                        }
                    } else {
                        values.extend(f32s(&q));
                    }
                } else {
                    values.extend(f32s(&[a.sin() * 30.0, 17.5 + a.cos(), -4.0 * a]));
                }
            }
            outs.push((at, n, rotation, tr % 3 == 2));
        }
        let ov = push_view(&mut root, &mut bin, &values, "keyValues");
        let mut samplers = Vec::new();
        let mut channels = Vec::new();
        for (tr, (at, n, rotation, half)) in outs.into_iter().enumerate() {
            let ty = if rotation { Type::Vec4 } else { Type::Vec3 };
            let mut acc = accessor(ov, at, n, ty, None);
            if rotation && short {
                acc.component_type = Valid(GenericComponentType(ComponentType::I16));
                acc.normalized = true;
            }
            let out = root.push(acc);
            samplers.push(json::animation::Sampler {
                extensions: None,
                extras: Default::default(),
                input: times[usize::from(half)],
                interpolation: Valid(json::animation::Interpolation::Linear),
                output: out,
            });
            channels.push(json::animation::Channel {
                sampler: json::Index::new(tr as u32),
                target: json::animation::Target {
                    extensions: None,
                    extras: Default::default(),
                    node: json::Index::new(tr as u32),
                    path: Valid(if rotation {
                        json::animation::Property::Rotation
                    } else {
                        json::animation::Property::Translation
                    }),
                },
                extensions: None,
                extras: Default::default(),
            });
        }
        root.push(json::Animation {
            extensions: None,
            extras: Default::default(),
            channels,
            name: None,
            samplers,
        });
        root.push(json::Buffer {
            byte_length: USize64::from(bin.len()),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
        (root, bin)
    }

    /// The bytes of accessor `i` (tightly packed elements).
    fn accessor_bytes(root: &json::Root, bin: &[u8], i: usize) -> Vec<u8> {
        let a = &root.accessors[i];
        let v = &root.buffer_views[a.buffer_view.unwrap().value()];
        let Valid(GenericComponentType(ct)) = a.component_type else {
            panic!()
        };
        let Valid(ty) = a.type_ else { panic!() };
        let start = (v.byte_offset.map_or(0, |o| o.0) + a.byte_offset.map_or(0, |o| o.0)) as usize;
        let len = a.count.0 as usize * ct.size() * ty.multiplicity();
        bin[start..start + len].to_vec()
    }

    fn lossless() -> Options {
        Options {
            rotation_bits: None,
            rotation_falloff: None,
            rotation_accessor_bits: Vec::new(),
            vector_bits: None,
            vector_mode: ExpMode::SharedVector,
            time_bits: None,
        }
    }

    fn encoded_glb(options: &Options) -> (json::Root, Vec<u8>, Vec<u8>) {
        let (orig, bin) = sample(600, 8, 7);
        let mut root = orig.clone();
        let enc = encode(&mut root, &bin, options).unwrap();
        (orig, bin, write_glb(&root, &enc.bin).unwrap())
    }

    #[test]
    fn lossless_roundtrip_gives_the_original_bytes() {
        let (orig, bin) = sample(500, 9, 3);
        let mut root = orig.clone();
        let enc = encode(&mut root, &bin, &lossless()).unwrap();
        assert!(
            enc.bin.len() < bin.len() * 2 / 3,
            "{} vs {}",
            enc.bin.len(),
            bin.len()
        );
        assert!(enc.views.iter().all(|v| v.filter == Some(Filter::None)));
        assert_eq!(root.extensions_required, vec![EXT.to_string()]);
        let glb = write_glb(&root, &enc.bin).unwrap();
        let dec = decode(&glb).unwrap();
        assert!(dec.root.extensions_used.is_empty() && dec.root.buffers.len() == 1);
        for i in 0..orig.accessors.len() {
            assert_eq!(
                accessor_bytes(&orig, &bin, i),
                accessor_bytes(&dec.root, &dec.bin, i),
                "accessor {i}"
            );
            assert_eq!(orig.accessors[i].min, dec.root.accessors[i].min);
            assert_eq!(orig.accessors[i].max, dec.root.accessors[i].max);
        }
    }

    /// The spec's reference formula for the QUATERNION filter (Appendix B).
    fn spec_quat(input: [i16; 4]) -> [i16; 4] {
        let range = 1.0 / 2f32.sqrt();
        let one = (input[3] | 3) as f32;
        let x = input[0] as f32 / one * range;
        let y = input[1] as f32 / one * range;
        let z = input[2] as f32 / one * range;
        let w = (1.0 - x * x - y * y - z * z).max(0.0).sqrt();
        let m = (input[3] & 3) as usize;
        let mut out = [0i16; 4];
        out[(m + 1) % 4] = (x * 32767.0).round() as i16;
        out[(m + 2) % 4] = (y * 32767.0).round() as i16;
        out[(m + 3) % 4] = (z * 32767.0).round() as i16;
        out[m] = (w * 32767.0).round() as i16;
        out
    }

    /// Reads the raw (pre-filter) integers of a compressed view straight from the GLB.
    fn raw_stream(root: &json::Root, bin: &[u8], view: usize) -> Vec<u8> {
        let ev = ExtView::parse(
            view,
            &root.buffer_views[view].extensions.as_ref().unwrap().others[EXT],
            false,
        )
        .unwrap();
        let data = &bin[ev.offset as usize..(ev.offset + ev.length) as usize];
        decode_stream(
            view,
            &ExtView {
                filter: Filter::None,
                ..ev
            },
            data,
        )
        .unwrap()
    }

    #[test]
    fn grid_exponent_finds_the_coarsest_exact_grid() {
        assert_eq!(grid_exponent(&[0.0, 0.5, 0.75, 3.0]), Some(-2));
        assert_eq!(grid_exponent(&[0.0, 1024.0, 3072.0]), Some(10));
        assert_eq!(grid_exponent(&[0.0]), Some(0));
        assert_eq!(grid_exponent(&[]), Some(0));
        // 1/3 and 1/120 need every bit of the float: no grid within the 24-bit mantissa
        assert_eq!(grid_exponent(&[0.0, 1.0 / 3.0]), None);
        assert_eq!(grid_exponent(&[1.0 / 120.0, 20.0]), None);
        // 2^23 steps of the grid do not fit the signed mantissa
        assert_eq!(grid_exponent(&[0.5, 4_194_304.0]), None);
        assert_eq!(grid_exponent(&[0.5, 4_194_303.5]), Some(-1));
        assert_eq!(grid_exponent(&[f32::NAN]), None);
        // beyond the exponent byte's range the decoder cannot build 2^e: no grid
        assert_eq!(grid_exponent(&[2f32.powi(100)]), Some(100));
        assert_eq!(grid_exponent(&[2f32.powi(101)]), Some(100));
        assert_eq!(grid_exponent(&[2f32.powi(126)]), None);
        assert_eq!(grid_exponent(&[f32::from_bits(1)]), None); // the smallest subnormal: 2^-149
        assert_eq!(grid_exponent(&[-0.0, 0.25]), Some(-2));
        // the words decode to the values: m * 2^e, m in the low 24 bits (two's complement)
        let t = [0.0f32, 0.25, 1.5, -2.0, 1024.0];
        let e = grid_exponent(&t).unwrap();
        let words = grid_words(&t, e);
        for (v, w) in t.iter().zip(words.chunks_exact(4)) {
            let w = u32::from_le_bytes(w.try_into().unwrap());
            assert_eq!((w >> 24) as u8 as i8 as i32, e);
            let m = ((w << 8) as i32) >> 8;
            assert_eq!(m as f32 * (e as f32).exp2(), *v);
        }
    }

    /// The stored view of the key times.
    fn time_view(e: &Encoded) -> ViewReport {
        e.views
            .iter()
            .find(|v| v.name.as_deref() == Some("keyTimes"))
            .cloned()
            .unwrap()
    }

    /// `sample`'s document with each key time `t`, the `k`-th of its accessor's `count`, moved
    /// to `to(k, count, t)`; and its time accessors.
    fn times_moved(
        to: impl Fn(usize, usize, f32) -> f32,
    ) -> (json::Root, Vec<u8>, std::collections::BTreeSet<usize>) {
        let (mut orig, mut bin) = sample(600, 8, 7);
        let inputs: std::collections::BTreeSet<usize> = orig.animations[0]
            .samplers
            .iter()
            .map(|s| s.input.value())
            .collect();
        for &i in &inputs {
            let a = &orig.accessors[i];
            let v = &orig.buffer_views[a.buffer_view.unwrap().value()];
            let start =
                (v.byte_offset.map_or(0, |o| o.0) + a.byte_offset.map_or(0, |o| o.0)) as usize;
            let (count, mut last) = (a.count.0 as usize, 0.0);
            for k in 0..count {
                let at = start + 4 * k;
                let t = f32::from_le_bytes(bin[at..at + 4].try_into().unwrap());
                last = to(k, count, t);
                bin[at..at + 4].copy_from_slice(&last.to_le_bytes());
            }
            orig.accessors[i].max = Some(serde_json::json!([last]));
        }
        (orig, bin, inputs)
    }

    /// Encodes `orig` losslessly, checks that every time accessor decodes to exactly its bytes,
    /// and returns the stored time view.
    fn times_round_trip(
        orig: &json::Root,
        bin: &[u8],
        inputs: &std::collections::BTreeSet<usize>,
    ) -> ViewReport {
        let mut root = orig.clone();
        let enc = encode(&mut root, bin, &lossless()).unwrap();
        let dec = decode(&write_glb(&root, &enc.bin).unwrap()).unwrap();
        for &i in inputs {
            assert_eq!(
                accessor_bytes(orig, bin, i),
                accessor_bytes(&dec.root, &dec.bin, i),
                "time accessor {i}"
            );
        }
        time_view(&enc)
    }

    /// The first multiple of `g` at or after `t`.
    fn ceil_to(t: f32, g: f64) -> f32 {
        ((t as f64 / g).ceil() * g) as f32
    }

    #[test]
    fn key_times_on_a_power_of_two_grid_are_stored_exactly_and_smaller() {
        let (orig, bin) = sample(600, 8, 7);
        let off_grid = encode(&mut orig.clone(), &bin, &lossless()).unwrap();
        assert_eq!(time_view(&off_grid).filter, Some(Filter::None));
        // every key time moved to the first 1/1024 s at or after it
        let (orig, bin, inputs) = times_moved(|_, _, t| ceil_to(t, 1.0 / 1024.0));
        let on_grid = times_round_trip(&orig, &bin, &inputs);
        assert_eq!(on_grid.filter, Some(Filter::Exponential));
        assert!(
            on_grid.stored_bytes * 10 < time_view(&off_grid).stored_bytes * 9,
            "{} vs {}",
            on_grid.stored_bytes,
            time_view(&off_grid).stored_bytes
        );
    }

    #[test]
    fn key_times_with_a_few_on_a_finer_grid_pack_almost_as_well() {
        // most keys on 1/256 s, the 17th and the last of each accessor on a grid 2^7 or 2^8
        // times finer: one exponent stores them all, the coarse ones a whole byte up
        let (orig, bin, inputs) = times_moved(|_, _, t| ceil_to(t, 1.0 / 256.0));
        let coarse = times_round_trip(&orig, &bin, &inputs);
        assert_eq!(coarse.filter, Some(Filter::Exponential));
        for fine_grid in [1.0 / 32768.0, 1.0 / 65536.0] {
            let fine = |k: usize, count: usize| k == 17 || k + 1 == count;
            let (orig, bin, inputs) = times_moved(|k, count, t| {
                ceil_to(
                    t,
                    if fine(k, count) {
                        fine_grid
                    } else {
                        1.0 / 256.0
                    },
                )
            });
            let mixed = times_round_trip(&orig, &bin, &inputs);
            assert_eq!(mixed.filter, Some(Filter::Exponential));
            assert!(
                mixed.stored_bytes * 10 <= coarse.stored_bytes * 11,
                "{fine_grid}: {} vs {}",
                mixed.stored_bytes,
                coarse.stored_bytes
            );
        }
        // the exponents tried: the largest exact one, and the one a byte below the coarse grid
        let mut t: Vec<f32> = (0..40).map(|k| k as f32 / 256.0).collect();
        t.push(3.0 / 32768.0);
        assert_eq!(grid_exponents(&t), vec![-15, -16]);
        t.push(5.0 / 65536.0);
        assert_eq!(grid_exponents(&t), vec![-16]);
        assert_eq!(grid_exponents(&[0.0, 1.0 / 3.0]), Vec::<i32>::new());
        // none a byte below where the values would not stay within the 24-bit mantissa
        let mut big: Vec<f32> = (0..40).map(|k| k as f32 * 32768.0).collect();
        big.push(0.25);
        assert_eq!(grid_exponents(&big), vec![-2]);
    }

    #[test]
    fn a_falloff_gives_fewer_bits_where_the_keyed_joint_reaches_less_far() {
        // sample(): track k keys node k; tracks 3 and 7 are translations, 2 and 5 use the
        // second time set. Chain the nodes j0 -> j1 -> ... -> j7, each 2x closer to its parent.
        let (mut orig, bin) = sample(300, 8, 5);
        for k in 0..7usize {
            orig.nodes[k].children = Some(vec![json::Index::new(k as u32 + 1)]);
            orig.nodes[k + 1].translation = Some([0.0, (64 >> k) as f32, 0.0]);
        }
        // reach: j0 127, j1 63, j2 31, j4 7, j5 3, j6 1 -> halvings below j0: 0, 1, 2, 4, 5, 6
        let want_rot = [(0, 12), (1, 12), (2, 11), (4, 9), (5, 8), (6, 7)]; // 12 bits, k = 1
        let options = Options {
            rotation_bits: Some(12),
            rotation_falloff: Some(1),
            vector_bits: None,
            time_bits: None,
            ..Options::default()
        };
        // each rotation track's stored scale (the fourth short, low two bits: the dropped
        // component), once per key, under `options`
        // the stored document and its rotation view's filtered stream under `options`
        let rotations = |options: &Options| -> (json::Root, Vec<u8>) {
            let mut root = orig.clone();
            let enc = encode(&mut root, &bin, options).unwrap();
            let glb = write_glb(&root, &enc.bin).unwrap();
            let (json_bytes, chunk) = read_glb(&glb).unwrap();
            let stored = json::Root::from_slice(json_bytes).unwrap();
            let v = enc
                .views
                .iter()
                .position(|v| v.name.as_deref() == Some("rotations"));
            let rot = raw_stream(&stored, chunk.unwrap(), v.unwrap());
            (stored, rot)
        };
        let scales = |options: &Options| -> Vec<(usize, Vec<i16>)> {
            let (stored, rot) = rotations(options);
            want_rot
                .iter()
                .map(|&(tr, _)| {
                    let a = &stored.accessors[orig.animations[0].samplers[tr].output.value()];
                    let at = a.byte_offset.unwrap().0 as usize;
                    let s = rot[at..at + a.count.0 as usize * 8]
                        .chunks_exact(8)
                        .map(|q| i16::from_le_bytes([q[6], q[7]]) | 3)
                        .collect();
                    (tr, s)
                })
                .collect()
        };
        let scale = |bits: u8| (1i16 << (bits - 1)) - 1;
        for ((tr, s), (_, bits)) in scales(&options).into_iter().zip(want_rot) {
            assert!(s.iter().all(|&s| s == scale(bits)), "track {tr}");
        }
        // Without the falloff, every rotation has the full bits.
        let uniform = Options {
            rotation_falloff: None,
            ..options.clone()
        };
        let (_, rot) = rotations(&uniform);
        assert!(rot
            .chunks_exact(8)
            .all(|q| i16::from_le_bytes([q[6], q[7]]) | 3 == scale(12)));
        // Bits given per accessor override both, where given.
        let output = |tr: usize| orig.animations[0].samplers[tr].output.value();
        let mut per = vec![0u8; output(4) + 1];
        per[output(1)] = 6;
        per[output(4)] = 10;
        for base in [options.clone(), uniform] {
            let want = |tr: usize, bits: u8| match tr {
                1 => 6,
                4 => 10,
                _ => bits,
            };
            let falloff = base.rotation_falloff.is_some();
            let over = Options {
                rotation_accessor_bits: per.clone(),
                ..base
            };
            for ((tr, s), (_, bits)) in scales(&over).into_iter().zip(want_rot) {
                let bits = want(tr, if falloff { bits } else { 12 });
                assert!(s.iter().all(|&s| s == scale(bits)), "track {tr}");
            }
        }
    }

    #[test]
    fn filtered_roundtrip_gives_exactly_the_quantized_values() {
        for bits in [4u8, 8, 12, 16] {
            let options = Options {
                rotation_bits: Some(bits),
                vector_bits: Some(14),
                time_bits: Some(23),
                ..Options::default()
            };
            let (orig, bin) = sample(700, 8, 11);
            let mut root = orig.clone();
            let enc = encode(&mut root, &bin, &options).unwrap();
            let glb = write_glb(&root, &enc.bin).unwrap();
            let (json_bytes, chunk) = read_glb(&glb).unwrap();
            let stored = json::Root::from_slice(json_bytes).unwrap();
            let dec = decode(&glb).unwrap();
            // (the report lists the views in file order; the file itself names none)
            let rot_view = enc
                .views
                .iter()
                .position(|v| v.name.as_deref() == Some("rotations"))
                .unwrap();
            let raw = raw_stream(&stored, chunk.unwrap(), rot_view);
            for (i, a) in orig.accessors.iter().enumerate() {
                let before = accessor_bytes(&orig, &bin, i);
                let after = accessor_bytes(&dec.root, &dec.bin, i);
                let s = &stored.accessors[i];
                match a.type_ {
                    Valid(Type::Vec4) => {
                        assert!(matches!(
                            s.component_type,
                            Valid(GenericComponentType(ComponentType::I16))
                        ));
                        assert!(s.normalized);
                        // The stored integers are the filter encoding of the input...
                        let q: Vec<f32> = before
                            .chunks_exact(4)
                            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                            .collect();
                        let expect = encode_quat(&q, bits, i).unwrap();
                        let first = s.byte_offset.unwrap().0 as usize;
                        assert_eq!(&raw[first..first + expect.len()], &expect[..]);
                        // ...and the decoded values are the filter's decode of them.
                        let mut words: Vec<u32> = expect
                            .chunks_exact(4)
                            .map(|b| u32::from_ne_bytes(b.try_into().unwrap()))
                            .collect();
                        unfilter(Filter::Quaternion, &mut words, q.len() / 4, 8);
                        let implied: Vec<u8> = words.iter().flat_map(|w| w.to_ne_bytes()).collect();
                        assert_eq!(after, implied, "bits {bits}");
                        // Close to the spec's formula (1 ULP allowed) and to the input rotation.
                        let step = 1.0 / (2f32.sqrt() * ((1 << (bits - 1)) - 1) as f32);
                        for (k, (enc4, dec4)) in expect
                            .chunks_exact(8)
                            .zip(after.chunks_exact(8))
                            .enumerate()
                        {
                            let e: [i16; 4] = std::array::from_fn(|c| {
                                i16::from_le_bytes([enc4[2 * c], enc4[2 * c + 1]])
                            });
                            let d: [i16; 4] = std::array::from_fn(|c| {
                                i16::from_le_bytes([dec4[2 * c], dec4[2 * c + 1]])
                            });
                            let s = spec_quat(e);
                            assert!(
                                s.iter()
                                    .zip(d)
                                    .all(|(a, b)| (*a as i32 - b as i32).abs() <= 1),
                                "{s:?} {d:?}"
                            );
                            let dot: f32 =
                                (0..4).map(|c| q[4 * k + c] * d[c] as f32 / 32767.0).sum();
                            assert!(
                                dot.abs() > 1.0 - 4.0 * step * step - 1e-4,
                                "bits {bits} dot {dot}"
                            );
                        }
                    }
                    Valid(Type::Vec3) | Valid(Type::Scalar) => {
                        // EXPONENTIAL: decoded = 2^e * m of the stored integers, exactly.
                        let view = s.buffer_view.unwrap().value();
                        let raw = raw_stream(&stored, chunk.unwrap(), view);
                        let first = s.byte_offset.unwrap().0 as usize;
                        let implied: Vec<u8> = raw[first..first + before.len()]
                            .chunks_exact(4)
                            .flat_map(|b| {
                                {
                                    let v = i32::from_le_bytes(b.try_into().unwrap());
                                    let (e, m) = (v >> 24, (v << 8) >> 8);
                                    ((m as f64) * 2f64.powi(e)) as f32
                                }
                                .to_le_bytes()
                            })
                            .collect();
                        assert_eq!(after, implied);
                        let rel: f32 = if a.type_ == Valid(Type::Scalar) {
                            2f32.powi(-22)
                        } else {
                            2f32.powi(-12)
                        };
                        for (x, y) in before
                            .chunks_exact(12.min(before.len()))
                            .zip(after.chunks_exact(12.min(before.len())))
                        {
                            let x: Vec<f32> = x
                                .chunks_exact(4)
                                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                                .collect();
                            let y: Vec<f32> = y
                                .chunks_exact(4)
                                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                                .collect();
                            let big = x.iter().fold(0f32, |m, v| m.max(v.abs()));
                            assert!(
                                x.iter().zip(&y).all(|(a, b)| (a - b).abs() <= big * rel),
                                "{x:?} {y:?}"
                            );
                        }
                        if a.type_ == Valid(Type::Scalar) {
                            // min/max follow the decoded times.
                            let t: Vec<f32> = after
                                .chunks_exact(4)
                                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                                .collect();
                            assert_eq!(
                                dec.root.accessors[i].min,
                                Some(serde_json::json!([t[0] as f64]))
                            );
                            assert_eq!(
                                dec.root.accessors[i].max,
                                Some(serde_json::json!([t[t.len() - 1] as f64]))
                            );
                        }
                    }
                    _ => assert_eq!(before, after, "accessor {i}"), // matrices: lossless
                }
            }
        }
    }

    #[test]
    fn short_rotations_lossless_or_filtered() {
        let (orig, bin) = sample_with(800, 8, 9, true);
        let mut root = orig.clone();
        let enc = encode(&mut root, &bin, &lossless()).unwrap();
        let dec = decode(&write_glb(&root, &enc.bin).unwrap()).unwrap();
        for i in 0..orig.accessors.len() {
            assert_eq!(
                accessor_bytes(&orig, &bin, i),
                accessor_bytes(&dec.root, &dec.bin, i)
            );
        }
        let lossless_rot = enc
            .views
            .iter()
            .find(|v| v.name.as_deref() == Some("rotations"))
            .unwrap()
            .stored_bytes;
        let mut root = orig.clone();
        let enc = encode(&mut root, &bin, &Options::default()).unwrap();
        let rot = enc
            .views
            .iter()
            .find(|v| v.name.as_deref() == Some("rotations"))
            .unwrap();
        assert_eq!(rot.filter, Some(Filter::Quaternion));
        assert!(rot.stored_bytes < lossless_rot);
        let dec = decode(&write_glb(&root, &enc.bin).unwrap()).unwrap();
        for (i, a) in orig.accessors.iter().enumerate() {
            if a.type_ != Valid(Type::Vec4) {
                continue;
            }
            let before = accessor_bytes(&orig, &bin, i);
            let after = accessor_bytes(&dec.root, &dec.bin, i);
            for (x, y) in before.chunks_exact(8).zip(after.chunks_exact(8)) {
                let q = |b: &[u8]| -> [f32; 4] {
                    std::array::from_fn(|c| {
                        i16::from_le_bytes([b[2 * c], b[2 * c + 1]]) as f32 / 32767.0
                    })
                };
                let (x, y) = (q(x), q(y));
                let dot: f32 = (0..4).map(|c| x[c] * y[c]).sum();
                assert!(dot.abs() > 0.9999, "{x:?} {y:?}");
            }
        }
    }

    #[test]
    fn keeps_the_smaller_form() {
        // One key per track: the codec's fixed overhead makes compression not pay for the
        // tiny views, which stay plain (and lossless).
        let (orig, bin) = sample(1, 3, 5);
        let mut root = orig.clone();
        let enc = encode(&mut root, &bin, &Options::default()).unwrap();
        let plain: Vec<_> = enc.views.iter().filter(|v| v.filter.is_none()).collect();
        assert_eq!(plain.len(), 2, "{:?}", enc.views);
        assert!(enc.views.iter().all(|v| v.stored_bytes <= v.decoded_bytes));
        let dec = decode(&write_glb(&root, &enc.bin).unwrap()).unwrap();
        for (i, _) in orig.accessors.iter().enumerate() {
            assert_eq!(
                accessor_bytes(&orig, &bin, i),
                accessor_bytes(&dec.root, &dec.bin, i)
            );
        }
        // Nothing pays at all: no extension, no fallback buffer.
        let mut root = orig.clone();
        root.skins.clear();
        root.accessors[0].buffer_view = None;
        let enc = encode(&mut root, &bin, &Options::default()).unwrap();
        assert!(
            enc.views.iter().all(|v| v.filter.is_none()),
            "{:?}",
            enc.views
        );
        assert!(root.extensions_used.is_empty() && root.buffers.len() == 1);
        // Many keys: every view compressed, each no larger than its plain form.
        let (_, _, glb) = encoded_glb(&Options::default());
        let stored = json::Root::from_slice(read_glb(&glb).unwrap().0).unwrap();
        assert_eq!(stored.buffers.len(), 2);
        assert_eq!(
            stored.buffers[1].extensions.as_ref().unwrap().others[EXT]["fallback"],
            true
        );
    }

    #[test]
    fn rejects_bad_options_and_documents() {
        let (orig, bin) = sample(10, 2, 1);
        for o in [
            Options {
                rotation_bits: Some(3),
                ..Options::default()
            },
            Options {
                rotation_bits: Some(17),
                ..Options::default()
            },
            Options {
                vector_bits: Some(0),
                ..Options::default()
            },
            Options {
                time_bits: Some(25),
                ..Options::default()
            },
        ] {
            let mut root = orig.clone();
            assert!(matches!(
                encode(&mut root, &bin, &o),
                Err(Error::Options(_))
            ));
        }
        let mut root = orig.clone();
        let enc = encode(&mut root, &bin, &Options::default()).unwrap();
        assert!(matches!(
            encode(&mut root, &enc.bin, &Options::default()),
            Err(Error::Unsupported(_))
        ));
        let mut root = orig.clone();
        assert!(matches!(
            encode(&mut root, &bin[..bin.len() - 4], &Options::default()),
            Err(Error::Document(_))
        ));
        let mut root = orig.clone();
        root.accessors[3].count = USize64(u64::MAX / 2);
        assert!(matches!(
            encode(&mut root, &bin, &Options::default()),
            Err(Error::Document(_))
        ));
    }

    #[test]
    fn decodes_index_modes_and_khr_version_1() {
        let indices: Vec<u32> = (0..300u32).map(|i| (i / 3) + i % 3).collect();
        let bound = unsafe { ffi::meshopt_encodeIndexBufferBound(indices.len(), 400) };
        let mut buf = vec![0u8; bound];
        let n = unsafe {
            ffi::meshopt_encodeIndexBuffer(
                buf.as_mut_ptr(),
                buf.len(),
                indices.as_ptr(),
                indices.len(),
            )
        };
        buf.truncate(n);
        let ev = ExtView {
            buffer: 0,
            offset: 0,
            length: n as u64,
            stride: 4,
            count: 300,
            mode: Mode::Triangles,
            filter: Filter::None,
            khr: false,
        };
        let out = decode_stream(0, &ev, &buf).unwrap();
        let back: Vec<u32> = out
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        // The triangle codec may rotate the corners of a triangle.
        for (a, b) in back.chunks_exact(3).zip(indices.chunks_exact(3)) {
            assert!(
                (0..3).any(|r| (0..3).all(|k| a[(k + r) % 3] == b[k])),
                "{a:?} {b:?}"
            );
        }
        let bound = unsafe { ffi::meshopt_encodeIndexSequenceBound(indices.len(), 400) };
        let mut buf = vec![0u8; bound];
        let n = unsafe {
            ffi::meshopt_encodeIndexSequence(
                buf.as_mut_ptr(),
                buf.len(),
                indices.as_ptr(),
                indices.len(),
            )
        };
        buf.truncate(n);
        let ev = ExtView {
            mode: Mode::Indices,
            length: n as u64,
            ..ev
        };
        let seq = decode_stream(0, &ev, &buf).unwrap();
        assert_eq!(
            seq,
            indices
                .iter()
                .flat_map(|i| i.to_le_bytes())
                .collect::<Vec<u8>>()
        );
        // Attribute codec version 1 is KHR-only.
        let data: Vec<u8> = (0..4096u32).flat_map(|i| (i * 7).to_le_bytes()).collect();
        let mut buf = vec![0u8; unsafe { ffi::meshopt_encodeVertexBufferBound(1024, 16) }];
        let n = unsafe {
            ffi::meshopt_encodeVertexBufferLevel(
                buf.as_mut_ptr(),
                buf.len(),
                data.as_ptr().cast(),
                1024,
                16,
                2,
                1,
            )
        };
        buf.truncate(n);
        assert_eq!(buf[0], 0xa1);
        let ev = ExtView {
            mode: Mode::Attributes,
            stride: 16,
            count: 1024,
            length: n as u64,
            khr: true,
            ..ev
        };
        assert_eq!(decode_stream(0, &ev, &buf).unwrap(), data);
        assert!(matches!(
            decode_stream(0, &ExtView { khr: false, ..ev }, &buf),
            Err(Error::Extension { .. })
        ));
    }

    #[test]
    fn glb_container_checks() {
        let (_, _, glb) = encoded_glb(&Options::default());
        assert!(read_glb(&glb).is_ok());
        for bad in [&b""[..], &b"glTF"[..], &glb[..19], &glb[..glb.len() - 1]] {
            assert!(matches!(decode(bad), Err(Error::Glb(_))));
        }
        let mut g = glb.clone();
        g[8..12].copy_from_slice(&3u32.to_le_bytes()); // total length below the header size
        assert!(decode(&g).is_err());
        let mut g = glb.clone();
        g[12..16].copy_from_slice(&u32::MAX.to_le_bytes()); // JSON chunk length past the end
        assert!(decode(&g).is_err());
    }

    /// Rewrites one extension field of one view of a GLB.
    fn with_ext_field(glb: &[u8], view: usize, key: &str, value: Value) -> Vec<u8> {
        let (j, b) = read_glb(glb).unwrap();
        let mut root = json::Root::from_slice(j).unwrap();
        let ext = root.buffer_views[view]
            .extensions
            .as_mut()
            .unwrap()
            .others
            .get_mut(EXT)
            .unwrap();
        ext.as_object_mut().unwrap().insert(key.into(), value);
        write_glb(&root, b.unwrap()).unwrap()
    }

    #[test]
    fn hostile_input_gives_errors_not_panics() {
        let (_, _, glb) = encoded_glb(&Options::default());
        let (j, b) = read_glb(&glb).unwrap();
        let root = json::Root::from_slice(j).unwrap();
        let bin_start = glb.len() - b.unwrap().len();
        let mut rng = Rng::new(0x9e37_79b9_7f4a_7c15);
        let mut errors = 0;
        // Random byte changes in the binary chunk, and anywhere in the file.
        // MESHOPT_FUZZ_ROUNDS raises the count for a longer local run.
        let rounds = std::env::var("MESHOPT_FUZZ_ROUNDS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(3000);
        for round in 0..rounds {
            let mut g = glb.clone();
            let flips = 1 + rng.below(8);
            for _ in 0..flips {
                let at = if round % 4 == 0 {
                    rng.below(g.len())
                } else {
                    bin_start + rng.below(g.len() - bin_start)
                };
                g[at] = rng.byte();
            }
            if let Ok(d) = decode(&g) {
                assert_eq!(
                    d.root
                        .buffers
                        .first()
                        .map_or(0, |b| b.byte_length.0 as usize),
                    d.bin.len()
                );
            } else {
                errors += 1;
            }
        }
        assert!(errors > 0);
        // Truncated files.
        for _ in 0..500 {
            let cut = rng.below(glb.len());
            assert!(decode(&glb[..cut]).is_err(), "cut at {cut}");
        }
        // Truncated or shifted compressed streams (byteLength/byteOffset no longer match the data).
        for (vi, v) in root.buffer_views.iter().enumerate() {
            let ext = &v.extensions.as_ref().unwrap().others[EXT];
            let len = ext["byteLength"].as_u64().unwrap();
            let off = ext["byteOffset"].as_u64().unwrap();
            for k in [1, 2, 7, 31, len / 2, len - 1] {
                let g = with_ext_field(&glb, vi, "byteLength", (len - k).into());
                assert!(decode(&g).is_err(), "view {vi} shortened by {k}");
            }
            let g = with_ext_field(&glb, vi, "byteOffset", (off + 4).into());
            let g2 = with_ext_field(&g, vi, "byteLength", (len - 4).into());
            assert!(decode(&g2).is_err(), "view {vi} shifted");
        }
        // Absurd extension fields.
        let values: Vec<Value> = vec![
            0.into(),
            1.into(),
            3.into(),
            6.into(),
            8.into(),
            257.into(),
            1024.into(),
            (u32::MAX as u64).into(),
            u64::MAX.into(),
            (-1).into(),
            1.5.into(),
            "8".into(),
            Value::Null,
        ];
        for vi in 0..root.buffer_views.len() {
            for key in [
                "buffer",
                "byteOffset",
                "byteLength",
                "byteStride",
                "count",
                "mode",
                "filter",
            ] {
                for v in &values {
                    let _ = decode(&with_ext_field(&glb, vi, key, v.clone()));
                }
                for m in ["TRIANGLES", "INDICES", "COLOR", "OCTAHEDRAL", "x"] {
                    let _ = decode(&with_ext_field(&glb, vi, key, m.into()));
                }
            }
        }
        // A huge declared size is refused before anything is allocated.
        let g = with_ext_field(&glb, 2, "count", (1u64 << 40).into());
        assert!(decode(&g).is_err());
    }
}

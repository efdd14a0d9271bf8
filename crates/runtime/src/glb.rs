//! The GLB container's framing: the 12-byte header and the chunk headers (glTF 2.0, section 4.4).

/// Everything of a GLB file before its binary chunk's data: the header, the JSON chunk (`json`
/// padded with spaces to 4 bytes) and, when `bin_len` > 0, the BIN chunk's header for `bin_len`
/// bytes padded with zeros to 4. The data and its padding follow. None beyond 4 GiB.
pub fn head(json: &[u8], bin_len: usize) -> Option<Vec<u8>> {
    let pad = |n: usize| n.div_ceil(4) * 4;
    let json_chunk = pad(json.len());
    let bin_chunk = pad(bin_len);
    let bin_part = if bin_len == 0 { 0 } else { 8 + bin_chunk };
    let total = u32::try_from(12 + 8 + json_chunk + bin_part).ok()?;
    let mut out = Vec::with_capacity(12 + 8 + json_chunk + 8);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total.to_le_bytes());
    out.extend_from_slice(&u32::try_from(json_chunk).ok()?.to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(json);
    out.resize(12 + 8 + json_chunk, b' ');
    if bin_len > 0 {
        out.extend_from_slice(&u32::try_from(bin_chunk).ok()?.to_le_bytes());
        out.extend_from_slice(b"BIN\0");
    }
    Some(out)
}

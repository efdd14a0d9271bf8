//! BVH text -> [`Bvh`]: the hierarchy by a small tokenizer, the motion table by a per-line fast path.
//!
//! Accepted beyond the strict format: CRLF, LF or lone-CR line endings, tabs or spaces, a UTF-8 BOM,
//! `{` glued to a joint name, names with inner spaces, keywords in any letter case, numbers with
//! exponents, blank lines between frames, and several ROOTs.
//!
//! Rules for what follows the declared frames (see the README, "Odd inputs"):
//! the `Frames:` count is authoritative. Fewer frame lines than declared is an error (the file is
//! truncated). Non-empty lines after the declared frames (an extra frame line, QAvimator's keyframe
//! index trailer) are ignored with a warning by default, and are an error with
//! [`ParseOptions::strict`].

use crate::error::{Location, ParseError};
use crate::model::{Bvh, Channel, Joint, Warning};
use crate::motion::{self, Motion};

/// How tolerant the reader is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParseOptions {
    /// Treat lines after the declared frames as an error instead of a warning.
    pub strict: bool,
}

/// Parses BVH text.
pub fn parse(text: &[u8], options: &ParseOptions) -> Result<Bvh, ParseError> {
    let mut p = Parser {
        text,
        pos: 0,
        joints: Vec::new(),
        channels: 0,
        line_mark: (0, 1),
    };
    if text.starts_with(b"\xEF\xBB\xBF") {
        p.pos = 3;
    }
    p.hierarchy()?;
    name_end_sites(&mut p.joints);
    let (frames, frame_time) = p.motion_header()?;
    let (motion, warnings) = p.frames(frames, options)?;
    Ok(Bvh {
        joints: p.joints,
        frame_time,
        frames,
        channels: p.channels,
        motion,
        warnings,
    })
}

/// Names every End Site `<parent>_end` (`<parent>_end2`, ... for a parent's later ones), skipping
/// any name a joint or an earlier End Site already has, so node names stay unique.
fn name_end_sites(joints: &mut [Joint]) {
    let mut used: std::collections::HashSet<String> = joints
        .iter()
        .filter(|j| !j.end_site)
        .map(|j| j.name.clone())
        .collect();
    let mut next: std::collections::HashMap<usize, usize> = std::collections::HashMap::new();
    for i in 0..joints.len() {
        let Some(parent) = joints[i].parent.filter(|_| joints[i].end_site) else {
            continue;
        };
        let k = next.entry(parent).or_insert(1);
        let name = loop {
            let candidate = if *k == 1 {
                format!("{}_end", joints[parent].name)
            } else {
                format!("{}_end{}", joints[parent].name, *k)
            };
            *k += 1;
            if !used.contains(&candidate) {
                break candidate;
            }
        };
        used.insert(name.clone());
        joints[i].name = name;
    }
}

/// True for a value glTF's 32-bit floats can hold.
fn fits_f32(v: f64) -> bool {
    v.is_finite() && v.abs() <= f32::MAX as f64
}

/// Deepest joint nesting accepted (real skeletons stay far below; the limit keeps hostile input cheap).
const MAX_DEPTH: usize = 1000;

struct Parser<'a> {
    text: &'a [u8],
    pos: usize,
    joints: Vec<Joint>,
    channels: usize,
    /// A byte offset and its 1-based line, so [`Parser::line_at`] counts on instead of from the start.
    line_mark: (usize, usize),
}

fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n' | 0x0b | 0x0c)
}

fn is_brace(b: u8) -> bool {
    b == b'{' || b == b'}'
}

fn show(tok: &[u8]) -> String {
    let s = String::from_utf8_lossy(tok);
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.into_owned()
    }
}

impl<'a> Parser<'a> {
    fn location(&self, pos: usize) -> Location {
        Location::of_offset(self.text, pos)
    }

    /// The line of `pos` as [`Location::of_offset`] counts it, in time proportional to the distance
    /// from the previous call (the hierarchy is read forward; a scan from the start per token made
    /// large hierarchies quadratic).
    fn line_at(&mut self, pos: usize) -> usize {
        let (from, mut line) = if pos >= self.line_mark.0 {
            self.line_mark
        } else {
            (0, 1)
        };
        for i in from..pos.min(self.text.len()) {
            match self.text[i] {
                b'\n' => line += 1,
                b'\r' if self.text.get(i + 1) != Some(&b'\n') => line += 1,
                _ => {}
            }
        }
        self.line_mark = (pos, line);
        line
    }

    fn error(&self, pos: usize, message: impl Into<String>) -> ParseError {
        ParseError {
            location: self.location(pos),
            message: message.into(),
        }
    }

    fn skip_space(&mut self) {
        while self.pos < self.text.len() && is_space(self.text[self.pos]) {
            self.pos += 1;
        }
    }

    /// Next token (a run of non-space bytes; `{` and `}` are tokens of their own) and its offset.
    fn token(&mut self) -> Option<(usize, &'a [u8])> {
        self.skip_space();
        let start = self.pos;
        let text = self.text;
        if start >= text.len() {
            return None;
        }
        if is_brace(text[start]) {
            self.pos += 1;
        } else {
            while self.pos < text.len() && !is_space(text[self.pos]) && !is_brace(text[self.pos]) {
                self.pos += 1;
            }
        }
        Some((start, &text[start..self.pos]))
    }

    fn expect_token(&mut self, what: &str) -> Result<(usize, &'a [u8]), ParseError> {
        let end = self.text.len();
        self.token()
            .ok_or_else(|| self.error(end, format!("unexpected end of file, expected {what}")))
    }

    fn expect_keyword(&mut self, keyword: &str) -> Result<usize, ParseError> {
        let (at, tok) = self.expect_token(keyword)?;
        if tok.eq_ignore_ascii_case(keyword.as_bytes()) {
            Ok(at)
        } else {
            Err(self.error(at, format!("expected {keyword}, found '{}'", show(tok))))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, ParseError> {
        let (at, tok) = self.expect_token(what)?;
        match fast_float2::parse::<f64, _>(tok) {
            Ok(v) if fits_f32(v) => Ok(v),
            Ok(_) => Err(self.error(
                at,
                format!(
                    "{what} is not a finite 32-bit float (glTF's range is +-3.4e38): '{}'",
                    show(tok)
                ),
            )),
            Err(_) => Err(self.error(at, format!("expected {what}, found '{}'", show(tok)))),
        }
    }

    fn count(&mut self, what: &str) -> Result<usize, ParseError> {
        let (at, tok) = self.expect_token(what)?;
        std::str::from_utf8(tok)
            .ok()
            .and_then(|s| s.parse::<usize>().ok())
            .ok_or_else(|| {
                self.error(
                    at,
                    format!("expected {what} (a whole number), found '{}'", show(tok)),
                )
            })
    }

    /// The joint name after ROOT/JOINT: the rest of the line up to `{`, trimmed.
    fn joint_name(&mut self, keyword_at: usize) -> Result<String, ParseError> {
        let text = self.text;
        while self.pos < text.len() && matches!(text[self.pos], b' ' | b'\t') {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < text.len() && !matches!(text[self.pos], b'\r' | b'\n' | b'{' | b'}') {
            self.pos += 1;
        }
        let raw = &text[start..self.pos];
        let trimmed = raw.trim_ascii();
        if trimmed.is_empty() {
            return Err(self.error(keyword_at, "joint has no name"));
        }
        // A NUL or other control byte (tabs aside) means binary garbage, not a name.
        if let Some(k) = trimmed
            .iter()
            .position(|&b| (b < 0x20 && b != b'\t') || b == 0x7f)
        {
            let lead = raw.len() - raw.trim_ascii_start().len();
            return Err(self.error(
                start + lead + k,
                format!("joint name contains the control byte 0x{:02x}", trimmed[k]),
            ));
        }
        match std::str::from_utf8(trimmed) {
            Ok(s) => Ok(s.to_string()),
            Err(_) => Err(self.error(start, "joint name is not valid UTF-8")),
        }
    }

    fn hierarchy(&mut self) -> Result<(), ParseError> {
        self.expect_keyword("HIERARCHY")?;
        // Open joints, innermost last: (joint index, seen a child yet).
        let mut open: Vec<(usize, bool)> = Vec::new();
        loop {
            let (at, tok) = self.expect_token(if open.is_empty() {
                "ROOT or MOTION"
            } else {
                "OFFSET, CHANNELS, JOINT, End Site or }"
            })?;
            let line = self.line_at(at);
            if open.is_empty() {
                if tok.eq_ignore_ascii_case(b"MOTION") {
                    if self.joints.is_empty() {
                        return Err(
                            self.error(at, "MOTION before any ROOT: the file has no skeleton")
                        );
                    }
                    return Ok(());
                }
                if !tok.eq_ignore_ascii_case(b"ROOT") {
                    return Err(self.error(
                        at,
                        format!("expected ROOT or MOTION, found '{}'", show(tok)),
                    ));
                }
                let name = self.joint_name(at)?;
                self.open_joint(name, None, line, false)?;
                open.push((self.joints.len() - 1, false));
                continue;
            }
            let (current, has_child) = *open.last().unwrap_or(&(0, false));
            if tok == b"}" {
                let j = &self.joints[current];
                if j.offset.iter().any(|v| v.is_nan()) {
                    return Err(self.error(at, format!("'{}' has no OFFSET", j.name)));
                }
                open.pop();
            } else if tok.eq_ignore_ascii_case(b"OFFSET") {
                if !self.joints[current].offset[0].is_nan() {
                    return Err(self.error(
                        at,
                        format!("second OFFSET in '{}'", self.joints[current].name),
                    ));
                }
                let mut o = [0.0; 3];
                for (v, axis) in o.iter_mut().zip(["OFFSET x", "OFFSET y", "OFFSET z"]) {
                    *v = self.number(axis)?;
                }
                self.joints[current].offset = o;
            } else if tok.eq_ignore_ascii_case(b"CHANNELS") {
                self.channels_of(current, at, has_child)?;
            } else if tok.eq_ignore_ascii_case(b"JOINT") {
                if self.joints[current].end_site {
                    return Err(self.error(at, "an End Site cannot have child joints"));
                }
                if open.len() >= MAX_DEPTH {
                    return Err(
                        self.error(at, format!("joints nested deeper than {MAX_DEPTH} levels"))
                    );
                }
                let name = self.joint_name(at)?;
                if let Some(last) = open.last_mut() {
                    last.1 = true;
                }
                self.open_joint(name, Some(current), line, false)?;
                open.push((self.joints.len() - 1, false));
            } else if tok.eq_ignore_ascii_case(b"End") {
                if self.joints[current].end_site {
                    return Err(self.error(at, "an End Site cannot have children"));
                }
                let save = self.pos;
                match self.token() {
                    Some((_, t)) if t.eq_ignore_ascii_case(b"Site") => {}
                    _ => self.pos = save,
                }
                if let Some(last) = open.last_mut() {
                    last.1 = true;
                }
                // provisional (for messages); made unique once the hierarchy is complete
                let name = format!("{}_end", self.joints[current].name);
                self.open_joint(name, Some(current), line, true)?;
                open.push((self.joints.len() - 1, false));
            } else if tok.eq_ignore_ascii_case(b"MOTION") {
                let j = &self.joints[current];
                return Err(self.error(
                    at,
                    format!(
                        "MOTION inside '{}' (opened on line {}): a '}}' is missing",
                        j.name, j.line
                    ),
                ));
            } else {
                return Err(self.error(
                    at,
                    format!(
                        "expected OFFSET, CHANNELS, JOINT, End Site or }} in '{}', found '{}'",
                        self.joints[current].name,
                        show(tok)
                    ),
                ));
            }
        }
    }

    fn open_joint(
        &mut self,
        name: String,
        parent: Option<usize>,
        line: usize,
        end_site: bool,
    ) -> Result<(), ParseError> {
        let (at, tok) = self.expect_token("{")?;
        if tok != b"{" {
            return Err(self.error(
                at,
                format!("expected '{{' after '{name}', found '{}'", show(tok)),
            ));
        }
        self.joints.push(Joint {
            name,
            parent,
            offset: [f64::NAN; 3],
            channels: Vec::new(),
            first_channel: self.channels,
            end_site,
            line,
        });
        Ok(())
    }

    fn channels_of(
        &mut self,
        current: usize,
        at: usize,
        has_child: bool,
    ) -> Result<(), ParseError> {
        let name = self.joints[current].name.clone();
        if self.joints[current].end_site {
            return Err(self.error(at, "an End Site cannot have CHANNELS"));
        }
        if !self.joints[current].channels.is_empty() {
            return Err(self.error(at, format!("second CHANNELS in '{name}'")));
        }
        if has_child {
            return Err(self.error(
                at,
                format!("CHANNELS of '{name}' must come before its child joints"),
            ));
        }
        self.skip_space();
        let n_at = self.pos;
        let n = self.count("the number of channels")?;
        if n > 6 {
            return Err(self.error(
                n_at,
                format!("CHANNELS {n}: a joint has at most 6 channels"),
            ));
        }
        let mut list = Vec::with_capacity(n);
        for k in 0..n {
            let (c_at, tok) = self.expect_token("a channel name")?;
            match Channel::from_name(tok) {
                Some(c) => list.push(c),
                None => {
                    return Err(self.error(
                        c_at,
                        format!(
                            "expected channel {} of {n} (Xposition ... Zrotation), found '{}'",
                            k + 1,
                            show(tok)
                        ),
                    ))
                }
            }
        }
        // Channels are numbered in file order; joints are opened in file order and CHANNELS
        // precedes children, so this joint's channels start where the count stands now.
        self.joints[current].first_channel = self.channels;
        self.channels += n;
        self.joints[current].channels = list;
        Ok(())
    }

    /// Reads `Frames: N` and `Frame Time: T` (colon optional or glued, any letter case).
    fn motion_header(&mut self) -> Result<(usize, f64), ParseError> {
        let (at, tok) = self.expect_token("Frames:")?;
        let lower = tok.to_ascii_lowercase();
        if !lower.starts_with(b"frames") {
            return Err(self.error(
                at,
                format!("expected 'Frames:' after MOTION, found '{}'", show(tok)),
            ));
        }
        let frames =
            self.value_after_label(at, &tok[6..], "the frame count after 'Frames:'", |s| {
                s.parse::<usize>().ok()
            })?;
        if frames == 0 {
            return Err(self.error(at, "Frames: 0: the clip has no frames to animate"));
        }
        let (at, tok) = self.expect_token("Frame Time:")?;
        if !tok.eq_ignore_ascii_case(b"Frame") {
            return Err(self.error(at, format!("expected 'Frame Time:', found '{}'", show(tok))));
        }
        let (at, tok) = self.expect_token("Time:")?;
        if tok.len() < 4 || !tok[..4].eq_ignore_ascii_case(b"time") {
            return Err(self.error(
                at,
                format!("expected 'Frame Time:', found 'Frame {}'", show(tok)),
            ));
        }
        let frame_time = self.value_after_label(
            at,
            &tok[4..],
            "seconds per frame after 'Frame Time:'",
            |s| fast_float2::parse::<f64, _>(s).ok(),
        )?;
        if !(frame_time.is_finite() && frame_time > 0.0) {
            return Err(self.error(
                at,
                format!("Frame Time must be a positive number of seconds, found {frame_time}"),
            ));
        }
        Ok((frames, frame_time))
    }

    /// Parses the value of `Label: value`, where `rest` is what was glued to the label token.
    fn value_after_label<T>(
        &mut self,
        label_at: usize,
        rest: &[u8],
        what: &str,
        parse: impl Fn(&str) -> Option<T>,
    ) -> Result<T, ParseError> {
        let rest = rest.strip_prefix(b":").unwrap_or(rest);
        let (at, tok) = if rest.is_empty() {
            let (at, tok) = self.expect_token(what)?;
            if tok == b":" {
                self.expect_token(what)?
            } else {
                (at, tok)
            }
        } else {
            (label_at, rest)
        };
        std::str::from_utf8(tok)
            .ok()
            .and_then(parse)
            .ok_or_else(|| self.error(at, format!("expected {what}, found '{}'", show(tok))))
    }

    /// Reads the frame lines: exactly `frames` lines of `channels` numbers, then classifies any trailer.
    fn frames(
        &mut self,
        frames: usize,
        options: &ParseOptions,
    ) -> Result<(Motion, Vec<Warning>), ParseError> {
        let text = self.text;
        let n = self.channels;
        // The rest of the Frame Time line must be empty.
        while self.pos < text.len() && matches!(text[self.pos], b' ' | b'\t') {
            self.pos += 1;
        }
        if self.pos < text.len() && !matches!(text[self.pos], b'\r' | b'\n') {
            return Err(self.error(
                self.pos,
                "unexpected text after the Frame Time value; frames start on the next line",
            ));
        }
        let mut line = self.location(self.pos).line;
        let mut pos = next_line_start(text, self.pos);
        if pos > self.pos {
            line += 1;
        }
        if let Some((motion, end, lines)) =
            frames_in_parallel(text, pos, frames, n, Motion::COMPACT_FROM)
        {
            let warnings = self.trailer(end, line + lines, frames, options)?;
            return Ok((motion, warnings));
        }
        // Never trust the header for the allocation: a hostile `Frames:` must not exhaust memory.
        let budget = (text.len() - pos) / 2 + 1;
        let cap = frames.saturating_mul(n).min(budget);
        let mut motion = Vec::with_capacity(cap);
        let mut read = 0;
        while read < frames {
            if pos >= text.len() {
                let what = if n == 0 {
                    "frame lines".to_string()
                } else {
                    format!("frame lines of {n} values")
                };
                return Err(ParseError {
                    location: self.location(text.len()),
                    message: format!(
                        "expected {frames} {what} (Frames: {frames}), found {read}: the file may be truncated"
                    ),
                });
            }
            let end = line_end(text, pos);
            let got =
                parse_values(&text[pos..end], n, &mut motion).map_err(|(col, msg)| ParseError {
                    location: Location {
                        line,
                        column: col + 1,
                    },
                    message: msg,
                })?;
            match got {
                Values::Blank => {}
                Values::Frame => read += 1,
                Values::Count(c) => {
                    return Err(ParseError {
                        location: Location { line, column: 1 },
                        message: format!(
                            "expected {n} values (the sum of all CHANNELS), found {c}"
                        ),
                    })
                }
            }
            pos = next_line_start(text, end);
            line += 1;
        }
        let warnings = self.trailer(pos, line, frames, options)?;
        let motion = Motion::new(n, motion);
        let motion = if motion.len() >= Motion::COMPACT_FROM {
            motion.compact()
        } else {
            motion
        };
        Ok((motion, warnings))
    }

    /// Looks at what follows the declared frames and turns it into warnings (or an error when strict).
    fn trailer(
        &self,
        mut pos: usize,
        mut line: usize,
        frames: usize,
        options: &ParseOptions,
    ) -> Result<Vec<Warning>, ParseError> {
        let text = self.text;
        let n = self.channels;
        let (mut frame_like, mut other, mut first_line) = (0usize, 0usize, 0usize);
        let mut scratch = Vec::new();
        while pos < text.len() {
            let end = line_end(text, pos);
            scratch.clear();
            let kind = parse_values(&text[pos..end], n, &mut scratch);
            match kind {
                Ok(Values::Blank) => {}
                Ok(Values::Frame) => frame_like += 1,
                _ => other += 1,
            }
            if first_line == 0 && !matches!(kind, Ok(Values::Blank)) {
                first_line = line;
            }
            pos = next_line_start(text, end);
            line += 1;
        }
        if frame_like + other == 0 {
            return Ok(Vec::new());
        }
        let mut parts = Vec::new();
        if frame_like > 0 {
            parts.push(format!(
                "{frame_like} more frame line{} than declared",
                if frame_like == 1 { "" } else { "s" }
            ));
        }
        if other > 0 {
            parts.push(format!(
                "{other} line{} that {} not frames (e.g. a QAvimator keyframe index)",
                if other == 1 { "" } else { "s" },
                if other == 1 { "is" } else { "are" }
            ));
        }
        let message = format!(
            "{} after the {frames} frames of 'Frames: {frames}'",
            parts.join(" and ")
        );
        if options.strict {
            return Err(ParseError {
                location: Location {
                    line: first_line,
                    column: 1,
                },
                message: format!("{message} (strict mode; without it these lines are ignored)"),
            });
        }
        Ok(vec![Warning {
            line: first_line,
            message: format!("{message}: ignored"),
        }])
    }
}

/// Frame lines per parallel chunk, about (below twice that, one chunk).
const CHUNK_LINES: usize = 512;

/// The fast path of [`Parser::frames`] for a large clip: the first `frames` lines from `pos`
/// parsed in chunks on all cores, straight into one buffer (of decimal codes from
/// `compact_from` values on, when the values can be held so: [`Motion`]). It applies only when
/// every one of those lines holds exactly `n` values; anything else (a blank line, a bad value, a
/// short file) returns `None` and the sequential reading, which locates every error, runs
/// instead. Returns the values, the offset after the last frame line and the number of lines read.
fn frames_in_parallel(
    text: &[u8],
    pos: usize,
    frames: usize,
    n: usize,
    compact_from: usize,
) -> Option<(Motion, usize, usize)> {
    if n == 0 || frames < 2 * CHUNK_LINES || rayon::current_num_threads() < 2 {
        return None;
    }
    // Start of every CHUNK_LINES-th line, found by newline (a lone CR ends a line too: the
    // check after each chunk sends such a file to the sequential reading).
    let body = &text[pos..];
    let mut starts = vec![0usize];
    let mut count = 0usize;
    let mut after = None;
    for nl in memchr::memchr_iter(b'\n', body) {
        count += 1;
        if count == frames {
            after = Some(nl + 1);
            break;
        }
        if count % CHUNK_LINES == 0 {
            starts.push(nl + 1);
        }
    }
    // the last frame line may end the file without a newline
    let after = match after {
        Some(a) => a,
        None if count + 1 == frames && *starts.last()? < body.len() => body.len(),
        None => return None,
    };
    let values = frames.checked_mul(n)?;
    // never trust the header for the allocation: the lines are there, 2 bytes a value at least
    if values > body.len() / 2 + 1 {
        return None;
    }
    let lines = Lines {
        body,
        starts: &starts,
        after,
        n,
    };
    let compact = if values >= compact_from {
        match lines.decimal(values)? {
            Some(m) => Some(m),
            None => lines.own_decimals(values)?,
        }
    } else {
        None
    };
    let motion = match compact {
        Some(m) => m,
        None => {
            let mut motion = vec![0.0f64; values];
            lines
                .each_row(&mut motion, |row, out| out.copy_from_slice(row))
                .then_some(())?;
            Motion::new(n, motion)
        }
    };
    Some((motion, pos + after, frames))
}

/// The frame lines of [`frames_in_parallel`], in chunks of [`CHUNK_LINES`].
struct Lines<'a> {
    body: &'a [u8],
    /// Offset of each chunk's first line.
    starts: &'a [usize],
    /// Offset after the last frame line.
    after: usize,
    /// Values per line.
    n: usize,
}

impl Lines<'_> {
    /// Parses every line on all cores, `store(values, out_row)` filling its row of `out`;
    /// false when a line is not a frame line of `n` values.
    fn each_row<T: Send>(&self, out: &mut [T], store: impl Fn(&[f64], &mut [T]) + Sync) -> bool {
        use rayon::prelude::*;
        let (body, n) = (self.body, self.n);
        out.par_chunks_mut(CHUNK_LINES * n)
            .enumerate()
            .all(|(c, out)| {
                let next = self.starts.get(c + 1).copied().unwrap_or(self.after);
                let mut scratch = Vec::with_capacity(n);
                let mut p = self.starts[c];
                for row in out.chunks_mut(n) {
                    if p >= next {
                        return false;
                    }
                    let e = line_end(body, p);
                    scratch.clear();
                    match parse_values(&body[p..e], n, &mut scratch) {
                        Ok(Values::Frame) => store(&scratch, row),
                        _ => return false,
                    }
                    p = next_line_start(body, e);
                }
                p == next
            })
    }

    /// The values as codes with their own decimal counts ([`motion::encode_own`]): `Some(None)`
    /// when a value cannot be held so, None when a line is not a frame line.
    fn own_decimals(&self, values: usize) -> Option<Option<Motion>> {
        use std::sync::atomic::{AtomicBool, Ordering};
        let mut m = vec![0i32; values];
        let plain = AtomicBool::new(false);
        let lines_ok = self.each_row(&mut m, |row, out| {
            for (&v, o) in row.iter().zip(out.iter_mut()) {
                match motion::encode_own(v) {
                    Some(x) => *o = x,
                    None => plain.store(true, Ordering::Relaxed),
                }
            }
        });
        if !lines_ok {
            return None;
        }
        Some(
            (!plain.into_inner())
                .then(|| Motion::from_own_codes(self.n, m))
                .flatten(),
        )
    }

    /// The values as decimal mantissas ([`Motion`]): the decimals of each column from the
    /// first chunk's lines, grown where a later value needs more (another pass); `Some(None)`
    /// when a column cannot be held so, None when a line is not a frame line.
    fn decimal(&self, values: usize) -> Option<Option<Motion>> {
        use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
        let n = self.n;
        let mut ks = vec![0u8; n];
        let first_end = self.starts.get(1).copied().unwrap_or(self.after);
        let mut p = 0;
        let mut scratch = Vec::with_capacity(n);
        while p < first_end {
            let e = line_end(self.body, p);
            scratch.clear();
            match parse_values(&self.body[p..e], n, &mut scratch) {
                Ok(Values::Frame) => {}
                _ => return None,
            }
            for (k, &v) in ks.iter_mut().zip(&scratch) {
                match motion::decimals(v) {
                    Some(d) => *k = (*k).max(d),
                    None => return Some(None),
                }
            }
            p = next_line_start(self.body, e);
        }
        let mut m = vec![0i32; values];
        // at most a few passes: each one that fails raises a column's decimals
        for _ in 0..4 {
            let need: Vec<AtomicU8> = ks.iter().map(|&k| AtomicU8::new(k)).collect();
            let (failed, plain) = (AtomicBool::new(false), AtomicBool::new(false));
            let lines_ok = self.each_row(&mut m, |row, out| {
                for (c, (&v, o)) in row.iter().zip(out.iter_mut()).enumerate() {
                    match motion::encode(v, ks[c]) {
                        Some(x) => *o = x,
                        None => {
                            failed.store(true, Ordering::Relaxed);
                            match motion::decimals(v) {
                                Some(d) => {
                                    need[c].fetch_max(d, Ordering::Relaxed);
                                }
                                None => plain.store(true, Ordering::Relaxed),
                            }
                        }
                    }
                }
            });
            if !lines_ok {
                return None;
            }
            if plain.into_inner() {
                return Some(None);
            }
            if !failed.into_inner() {
                return Some(Motion::from_mantissas(&ks, m));
            }
            let grown: Vec<u8> = need.into_iter().map(AtomicU8::into_inner).collect();
            if grown == ks {
                // more decimals did not help (the mantissas outgrow 32 bits)
                return Some(None);
            }
            ks = grown;
        }
        Some(None)
    }
}

/// What one motion line held.
enum Values {
    /// Only white space.
    Blank,
    /// Exactly the expected number of values (appended to the output).
    Frame,
    /// A different number of values.
    Count(usize),
}

/// Exact powers of ten up to 1e22 (every one is a double).
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// The common motion value (`-12.3456`: a sign, at most 19 digits with one `.`, no exponent,
/// then a blank or the end) parsed exactly, with the bytes it used; None for anything else,
/// which the general parser then reads. The digits form an integer m <= 2^53 and the value is
/// m / 10^k with k <= 22: both are doubles, so one correctly rounded division gives the
/// correctly rounded value, the same double as the general parser's.
fn short_decimal(s: &[u8]) -> Option<(f64, usize)> {
    let (neg, mut i) = match s.first() {
        Some(b'-') => (true, 1),
        Some(b'+') => (false, 1),
        _ => (false, 0),
    };
    let (mut m, mut digits, mut frac, mut dot) = (0u64, 0usize, 0usize, false);
    while let Some(&b) = s.get(i) {
        match b {
            b'0'..=b'9' => {
                digits += 1;
                if digits > 19 {
                    return None;
                }
                m = m * 10 + u64::from(b - b'0');
                frac += usize::from(dot);
            }
            b'.' if !dot => dot = true,
            b' ' | b'\t' | 0x0b | 0x0c => break,
            _ => return None,
        }
        i += 1;
    }
    if digits == 0 || m > 1 << 53 || frac >= POW10.len() {
        return None;
    }
    let v = m as f64 / POW10[frac];
    Some((if neg { -v } else { v }, i))
}

/// Parses the numbers of one line into `out`; on a bad token returns (byte column, message).
fn parse_values(line: &[u8], n: usize, out: &mut Vec<f64>) -> Result<Values, (usize, String)> {
    let mut i = 0;
    let mut count = 0;
    let start_len = out.len();
    loop {
        while i < line.len() && matches!(line[i], b' ' | b'\t' | 0x0b | 0x0c) {
            i += 1;
        }
        if i >= line.len() {
            break;
        }
        let rest = &line[i..];
        match short_decimal(rest).map_or_else(|| fast_float2::parse_partial::<f64, _>(rest), Ok) {
            Ok((v, used))
                if used > 0
                    && (used == rest.len() || matches!(rest[used], b' ' | b'\t' | 0x0b | 0x0c)) =>
            {
                if !fits_f32(v) {
                    return Err((
                        i,
                        format!(
                            "value {} is not a finite 32-bit float (glTF's range is +-3.4e38): '{}'",
                            count + 1,
                            show(&rest[..used])
                        ),
                    ));
                }
                count += 1;
                if count <= n {
                    out.push(v);
                }
                i += used;
            }
            _ => {
                let end = rest
                    .iter()
                    .position(|&b| matches!(b, b' ' | b'\t'))
                    .unwrap_or(rest.len());
                return Err((
                    i,
                    format!(
                        "value {} is not a number: '{}'",
                        count + 1,
                        show(&rest[..end])
                    ),
                ));
            }
        }
    }
    if count == 0 && n > 0 {
        return Ok(Values::Blank);
    }
    if count == n {
        Ok(Values::Frame)
    } else {
        out.truncate(start_len);
        Ok(Values::Count(count))
    }
}

/// Offset of the first line-ending byte at or after `pos` (or the end of the text).
fn line_end(text: &[u8], pos: usize) -> usize {
    text[pos..]
        .iter()
        .position(|&b| b == b'\n' || b == b'\r')
        .map_or(text.len(), |k| pos + k)
}

/// Offset just after the line ending that starts at `end` (CRLF counts as one).
fn next_line_start(text: &[u8], end: usize) -> usize {
    match text.get(end) {
        Some(b'\r') if text.get(end + 1) == Some(&b'\n') => end + 2,
        Some(b'\r') | Some(b'\n') => end + 1,
        _ => end,
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn short_decimals_parse_to_the_same_double_as_the_general_parser() {
        // Random decimals of every shape the fast path takes (signs, 1-19 digits, the dot
        // anywhere, leading zeros), and shapes it must leave to the general parser.
        let mut rng = bvh2gltf_core::rng::Rng::new(7);
        let mut fast = 0;
        for _ in 0..200_000 {
            let digits = 1 + rng.below(19);
            let mut t = String::new();
            match rng.below(3) {
                0 => t.push('-'),
                1 => t.push('+'),
                _ => {}
            }
            let dot = rng.below(digits + 2);
            for k in 0..digits {
                if k == dot {
                    t.push('.');
                }
                t.push((b'0' + rng.below(10) as u8) as char);
            }
            if dot == digits {
                t.push('.');
            }
            let want: f64 = fast_float2::parse_partial::<f64, _>(t.as_bytes())
                .unwrap()
                .0;
            if let Some((got, used)) = short_decimal(t.as_bytes()) {
                fast += 1;
                assert_eq!(used, t.len(), "{t}");
                assert_eq!(got.to_bits(), want.to_bits(), "{t}: {got} vs {want}");
            }
        }
        assert!(fast > 100_000, "the fast path took only {fast} of 200000");
        for other in [
            "1e5",
            "1.5E-3",
            "inf",
            "nan",
            ".",
            "-",
            "1.2.3",
            "0x10",
            "12345678901234567890",
        ] {
            assert_eq!(short_decimal(other.as_bytes()), None, "{other}");
        }
        // it stops at a blank, as a token ends there
        assert_eq!(short_decimal(b"-1.25 7"), Some((-1.25, 5)));
        // the edges: 2^53 and one past it, 22 and 23 decimals, signed zeros, bare dots
        for t in [
            "9007199254740992",
            "9007199254740993",
            "0.0000000000000000000001",
            "0.00000000000000000000001",
            "1.2345678901234567890",
            "-0",
            "-0.0",
            "+.5",
            "5.",
            "007.50",
        ] {
            let want: f64 = fast_float2::parse_partial::<f64, _>(t.as_bytes())
                .unwrap()
                .0;
            if let Some((got, used)) = short_decimal(t.as_bytes()) {
                assert_eq!(used, t.len(), "{t}");
                assert_eq!(got.to_bits(), want.to_bits(), "{t}");
            }
        }
        assert_eq!(short_decimal(b"+"), None);
        assert_eq!(
            short_decimal(b"-0").map(|v| v.0.to_bits()),
            Some((-0.0f64).to_bits())
        );
    }
    use super::*;

    const SMALL: &str = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n JOINT Spine_end\n {\n  OFFSET 0 1 0\n  CHANNELS 1 Zrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n End Site\n {\n  OFFSET 1 0 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 5\n";

    #[test]
    fn end_site_names_never_repeat_a_joint_name() {
        let text = SMALL.replace("JOINT Spine_end", "JOINT Hips_end");
        let bvh = parse(text.as_bytes(), &ParseOptions::default()).unwrap();
        let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["Hips", "Hips_end", "Hips_end_end", "Hips_end2"]);
    }

    #[test]
    fn values_beyond_float32_are_located_errors() {
        let text = SMALL.replace("0 0 0 5\n", "0 0 1e39 5\n");
        let e = parse(text.as_bytes(), &ParseOptions::default()).unwrap_err();
        assert_eq!(
            e.location,
            Location {
                line: 23,
                column: 5
            }
        );
        assert!(e.message.contains("32-bit"), "{}", e.message);
        let text = SMALL.replace("OFFSET 1 0 0", "OFFSET 1 -4e38 0");
        let e = parse(text.as_bytes(), &ParseOptions::default()).unwrap_err();
        assert_eq!(e.location.line, 17);
        // the largest float32 itself is fine
        let text = SMALL.replace("0 0 0 5\n", "0 0 3.4e38 5\n");
        assert!(parse(text.as_bytes(), &ParseOptions::default()).is_ok());
    }

    #[test]
    fn a_clip_without_frames_is_an_error() {
        let text = SMALL
            .replace("Frames: 1", "Frames: 0")
            .replace("0 0 0 5\n", "");
        let e = parse(text.as_bytes(), &ParseOptions::default()).unwrap_err();
        assert_eq!(e.location.line, 21);
        assert!(e.message.contains("no frames"), "{}", e.message);
    }

    /// `SMALL`'s skeleton with `frames` generated frame lines, `eol` between lines.
    fn long_clip(frames: usize, eol: &str) -> String {
        let head = SMALL.split("Frames:").next().unwrap_or_default();
        let mut t = format!("{head}Frames: {frames}{eol}Frame Time: 0.1{eol}");
        for i in 0..frames {
            let x = i as f64 * 0.37;
            t.push_str(&format!("{x:.4} {:.3} -{x} {}{eol}", x * 0.5, i % 360));
        }
        t
    }

    /// Parses on one thread (the sequential reading) and on several (the chunked one).
    fn both(text: &str) -> [Result<Bvh, ParseError>; 2] {
        [1, 3].map(|threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a thread pool");
            pool.install(|| parse(text.as_bytes(), &ParseOptions::default()))
        })
    }

    #[test]
    fn the_chunked_reading_of_frames_equals_the_sequential_one() {
        for eol in ["\n", "\r\n"] {
            let text = long_clip(5000, eol);
            let [one, many] = both(&text);
            let one = one.unwrap();
            assert_eq!(one.motion.len(), 5000 * 4);
            assert_eq!(one.motion.at(4 * 4321 + 2), -(4321.0 * 0.37));
            assert_eq!(Ok(one), many);
            // (and the chunked reading is the one that ran on several threads)
            let first = text.find("Frame Time: 0.1").unwrap_or(0) + 15 + eol.len();
            let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build();
            let fast = pool.map(|p| {
                p.install(|| {
                    frames_in_parallel(text.as_bytes(), first, 5000, 4, Motion::COMPACT_FROM)
                })
            });
            assert!(fast
                .is_ok_and(|f| f.is_some_and(|(m, end, _)| m.len() == 20000 && end == text.len())));
            // without the last newline, and with extra lines after the frames (a warning)
            let cut = text.trim_end().to_string();
            let [a, b] = both(&cut);
            assert_eq!(a.unwrap(), b.unwrap());
            let extra = format!("{text}1 2 3 4{eol}oops{eol}");
            let [a, b] = both(&extra);
            let a = a.unwrap();
            assert_eq!(a.warnings.len(), 1, "{:?}", a.warnings);
            assert_eq!(Ok(a), b);
        }
    }

    #[test]
    fn a_long_clip_held_as_decimals_reads_as_the_doubles_of_the_sequential_reading() {
        let head = SMALL.split("Frames:").next().unwrap_or_default();
        let clip = |frames: usize, odd: Option<(usize, &str)>| {
            let mut t = format!("{head}Frames: {frames}\nFrame Time: 0.1\n");
            for i in 0..frames {
                let x = i as f64;
                // one decimal, then (after the first chunk) three; -0; big; six decimals
                let a = if i < 1500 {
                    format!("{:.1}", x * 0.1 - 7.0)
                } else {
                    format!("{:.3}", x * 0.001 - 7.0)
                };
                let b = if i % 7 == 0 {
                    "-0.000".to_string()
                } else {
                    format!("{}", i % 360)
                };
                let c = format!("{:.1}", 123456.7 - x);
                let d = format!("{:.6}", (x * 0.01).sin() * 180.0);
                let line = match odd {
                    Some((at, v)) if at == i => format!("{a} {b} {c} {v}"),
                    _ => format!("{a} {b} {c} {d}"),
                };
                t.push_str(&line);
                t.push('\n');
            }
            t
        };
        let bits = |m: &Motion| m.to_vec().iter().map(|v| v.to_bits()).collect::<Vec<u64>>();
        let first = |t: &str| t.find("Frame Time: 0.1").unwrap_or(0) + 16;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .expect("a thread pool");
        let text = clip(3000, None);
        let [one, _] = both(&text);
        let one = one.expect("parses");
        assert!(!one.motion.is_compact(), "a short clip stays plain");
        let (m, end, lines) = pool
            .install(|| frames_in_parallel(text.as_bytes(), first(&text), 3000, 4, 0))
            .expect("the fast path");
        assert!(m.is_compact());
        assert_eq!((end, lines), (text.len(), 3000));
        assert_eq!(bits(&m), bits(&one.motion));
        assert!(m.at(4 * 7 + 1).is_sign_negative(), "-0 kept");
        assert_eq!(m.bytes() * 2, one.motion.bytes());
        // a value no decimal column holds (ten decimals) keeps the clip plain, same values
        let text = clip(3000, Some((2500, "0.1234567891")));
        let [one, _] = both(&text);
        let one = one.expect("parses");
        let (m, _, _) = pool
            .install(|| frames_in_parallel(text.as_bytes(), first(&text), 3000, 4, 0))
            .expect("the fast path");
        assert!(!m.is_compact());
        assert_eq!(bits(&m), bits(&one.motion));
        assert_eq!(bits(&one.motion.clone().compact()), bits(&one.motion));
        // `%g` values (six digits, tiny ones with exponents) are held with decimal counts of
        // their own
        let mut text = format!("{head}Frames: 3000\nFrame Time: 0.1\n");
        for i in 0..3000 {
            let x = i as f64 * 0.1;
            let vals: Vec<String> = (0..4)
                .map(|c| format!("{:.5e}", x.sin() * 10f64.powi(2 - 3 * c)))
                .collect();
            text.push_str(&vals.join(" "));
            text.push('\n');
        }
        let [one, _] = both(&text);
        let one = one.expect("parses");
        let (m, _, _) = pool
            .install(|| frames_in_parallel(text.as_bytes(), first(&text), 3000, 4, 0))
            .expect("the fast path");
        assert!(m.is_compact());
        assert_eq!(bits(&m), bits(&one.motion));
    }

    #[test]
    fn oddities_inside_a_long_clip_read_and_fail_as_sequentially() {
        let text = long_clip(5000, "\n");
        let lines: Vec<&str> = text.lines().collect();
        let at = 23 + 3000; // a frame line deep inside the clip
        let with = |line: &str| {
            let mut l = lines.clone();
            l[at] = line;
            l.join("\n") + "\n"
        };
        // a blank line is skipped (one frame line more is then needed: the file is short)
        let blank = format!("{text}9 9 9 9\n");
        let blank = {
            let mut l: Vec<&str> = blank.lines().collect();
            l.insert(at, "");
            l.join("\n") + "\n"
        };
        let [a, b] = both(&blank);
        assert_eq!(a.as_ref().map(|x| x.motion.len()), Ok(20000));
        assert_eq!(a, b);
        for bad in ["1 2 x 4", "1 2 3", "1 2 3 4 5", "1e39 0 0 0", "1\r2 3 4"] {
            let [a, b] = both(&with(bad));
            let e = a.expect_err(bad);
            assert_eq!(e.location.line, at + 1, "{bad}: {}", e.message);
            assert_eq!(Err(e), b, "{bad}");
        }
        // a short file: the same truncation error
        let short: String = lines[..at].join("\n") + "\n";
        let [a, b] = both(&short);
        assert!(a.as_ref().is_err_and(|e| e.message.contains("truncated")));
        assert_eq!(a, b);
    }
}

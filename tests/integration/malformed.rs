//! Malformed input never panics, always names a line and column, and never leaves an output file.
//!
//! Truncations, token flips and byte mutations run over a small BVH written here, so the targeted
//! cases always run, and over real files of `../shared/corpus/` in the tests marked
//! `#[ignore = "needs ../shared"]`. Everything random comes from the tests' fixed-seed generator ([`Rng`]).

use std::path::Path;

use bvh2gltf_bvh::Bvh;
use bvh2gltf_bvh::ParseError;
use bvh2gltf_bvh::{parse, ParseOptions};

use crate::util;
use crate::util::rng::Rng;

const DEFAULT: ParseOptions = ParseOptions { strict: false };
const STRICT: ParseOptions = ParseOptions { strict: true };

// ---------------------------------------------------------------------------------------------
// Helpers

/// A corpus file (panics when the corpus is absent).
fn corpus(rel: &str) -> Vec<u8> {
    let path = util::shared("corpus").join(rel);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// 1-based (line, column) of byte offset `pos`, computed from [`util::line_ranges`].
fn line_col(lines: &[(usize, usize)], pos: usize) -> (usize, usize) {
    let idx = lines.partition_point(|&(s, _)| s <= pos) - 1;
    (idx + 1, pos - lines[idx].0 + 1)
}

/// 1-based number of the first line containing `needle`.
fn line_with(text: &str, needle: &str) -> usize {
    let t = text.as_bytes();
    util::line_ranges(t)
        .iter()
        .position(|&(s, e)| text[s..e].contains(needle))
        .unwrap_or_else(|| panic!("no line contains {needle:?}"))
        + 1
}

/// (line, column) of the first occurrence of `needle`.
fn pos_of(text: &str, needle: &str) -> (usize, usize) {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("{needle:?} not found"));
    line_col(&util::line_ranges(text.as_bytes()), at)
}

/// The location is inside the text: line in range, column within that line (or just past its end),
/// and the message says something.
fn assert_sane(text: &[u8], e: &ParseError, what: &str) {
    let lines = util::line_ranges(text);
    let (line, col) = (e.location.line, e.location.column);
    assert!(line >= 1 && col >= 1, "{what}: location {line}:{col} ({e})");
    assert!(
        line <= lines.len(),
        "{what}: line {line} beyond the {} lines ({e})",
        lines.len()
    );
    let (s, end) = lines[line - 1];
    assert!(
        col <= end - s + 1,
        "{what}: column {col} beyond line {line} of {} bytes ({e})",
        end - s
    );
    assert!(!e.message.trim().is_empty(), "{what}: empty message");
}

/// Consistency of a successful parse, whatever the input was.
fn assert_consistent(text: &[u8], b: &Bvh, what: &str) {
    assert_eq!(b.motion.len(), b.frames * b.channels, "{what}: motion size");
    assert!(b.frame_time.is_finite() && b.frame_time > 0.0, "{what}");
    assert!(
        b.motion.to_vec().iter().all(|v| v.is_finite()),
        "{what}: finite values"
    );
    let mut next = 0;
    for (i, j) in b.joints.iter().enumerate() {
        if let Some(p) = j.parent {
            assert!(p < i, "{what}: parent order");
        }
        assert!(j.offset.iter().all(|v| v.is_finite()), "{what}: offset");
        if !j.channels.is_empty() {
            assert_eq!(j.first_channel, next, "{what}: first_channel of {}", j.name);
        }
        assert!(
            !j.end_site || j.channels.is_empty(),
            "{what}: End Site channels"
        );
        next += j.channels.len();
    }
    assert_eq!(next, b.channels, "{what}: channel count");
    let nlines = util::line_ranges(text).len();
    assert!(b.warnings.len() <= 1, "{what}: {:?}", b.warnings);
    for w in &b.warnings {
        assert!(w.line >= 1 && w.line <= nlines, "{what}: warning {w:?}");
    }
}

/// Parses in both modes and checks what holds for any input: no panic (the call returns), sane
/// errors, both modes agree except that strict turns the one trailer warning into an error there.
fn parse_both(text: &[u8], what: &str) -> Result<Bvh, ParseError> {
    let default = parse(text, &DEFAULT);
    let strict = parse(text, &STRICT);
    match (&default, &strict) {
        (Err(d), Err(s)) => {
            assert_sane(text, d, what);
            assert_eq!(d, s, "{what}: strict fails the same way");
        }
        (Ok(b), Ok(s)) => {
            assert_consistent(text, b, what);
            assert!(b.warnings.is_empty(), "{what}: strict accepted a warning");
            assert_eq!(b, s, "{what}");
        }
        (Ok(b), Err(s)) => {
            assert_consistent(text, b, what);
            assert_sane(text, s, what);
            assert_eq!(
                b.warnings.len(),
                1,
                "{what}: strict failed without a warning: {s}"
            );
            assert_eq!(s.location.line, b.warnings[0].line, "{what}");
        }
        (Err(d), Ok(_)) => panic!("{what}: strict accepted what the default rejects: {d}"),
    }
    default
}

fn must_fail(text: &[u8], options: &ParseOptions, what: &str) -> ParseError {
    match parse(text, options) {
        Ok(b) => panic!("{what}: accepted ({} frames, {:?})", b.frames, b.warnings),
        Err(e) => {
            assert_sane(text, &e, what);
            e
        }
    }
}

fn must_parse(text: &[u8], what: &str) -> Bvh {
    parse(text, &DEFAULT).unwrap_or_else(|e| panic!("{what}: {e}"))
}

fn assert_at(e: &ParseError, line: usize, column: usize, what: &str) {
    assert_eq!(
        (e.location.line, e.location.column),
        (line, column),
        "{what}: {e}"
    );
}

// ---------------------------------------------------------------------------------------------
// A small valid BVH written for these tests: 4 joints + 2 End Sites, 15 channels.

const SKELETON: &str = "HIERARCHY
ROOT Hips
{
\tOFFSET 0.0 0.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.0 10.0 0.0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0.0 8.0 1.5
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0.0 4.0 0.0
\t\t\t}
\t\t}
\t}
\tJOINT LeftLeg
\t{
\t\tOFFSET 2.0 -8.0 0.0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.0 -6.0 0.0
\t\t}
\t}
}
";

const CHANNELS: usize = 15;

fn frame_line(f: usize) -> String {
    (0..CHANNELS)
        .map(|c| format!("{:.4}", ((f * CHANNELS + c) % 37) as f64 * 0.75 - 9.0))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The test BVH with `declared` in `Frames:` and `lines` frame lines, LF endings.
fn synthetic(declared: usize, lines: usize) -> String {
    let mut s = format!("{SKELETON}MOTION\nFrames: {declared}\nFrame Time: 0.0333333\n");
    for f in 0..lines {
        s.push_str(&frame_line(f));
        s.push('\n');
    }
    s
}

/// The standard test file: 8 frames.
fn base() -> String {
    synthetic(8, 8)
}

/// 1-based line of frame `f` (0-based) in [`synthetic`] text.
fn frame_line_no(text: &str, f: usize) -> usize {
    line_with(text, "Frame Time") + 1 + f
}

fn with_eol(text: &str, eol: &str) -> String {
    text.replace('\n', eol)
}

const EOLS: [&str; 3] = ["\n", "\r\n", "\r"];

/// A mix of all three line endings, changing from line to line.
fn mixed_eol(text: &str) -> String {
    let mut out = String::new();
    for (i, line) in text.split_inclusive('\n').enumerate() {
        let eol = EOLS[i % 3];
        out.push_str(line.strip_suffix('\n').unwrap_or(line));
        if line.ends_with('\n') {
            out.push_str(eol);
        }
    }
    out
}

#[test]
fn joint_lines_are_the_lines_of_their_keywords_for_any_line_ending() {
    let lf = base();
    let keyword_lines: Vec<usize> = util::line_ranges(lf.as_bytes())
        .iter()
        .enumerate()
        .filter(|(_, &(s, e))| {
            let l = lf[s..e].trim_start();
            l.starts_with("ROOT") || l.starts_with("JOINT") || l.starts_with("End Site")
        })
        .map(|(i, _)| i + 1)
        .collect();
    assert_eq!(keyword_lines.len(), 6);
    for text in EOLS
        .iter()
        .map(|eol| with_eol(&lf, eol))
        .chain([mixed_eol(&lf)])
    {
        let b = must_parse(text.as_bytes(), "line endings");
        let lines: Vec<usize> = b.joints.iter().map(|j| j.line).collect();
        assert_eq!(lines, keyword_lines, "{text:?}");
        // An error after the hierarchy still has the right line.
        let bad = text.replacen("Frame Time: 0.0333333", "Frame Time: 0", 1);
        let e = must_fail(bad.as_bytes(), &DEFAULT, "mixed");
        assert_eq!(e.location.line, line_with(&lf, "Frame Time"), "{e}");
    }
}

#[test]
fn a_wide_hierarchy_parses_in_linear_time() {
    // 20 000 sibling joints, 1.1 MB of hierarchy: the reader must not rescan the text per token.
    let n = 20_000;
    let mut s = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
    for i in 0..n {
        s.push_str(&format!(
            "JOINT j{i}\n{{\nOFFSET 0 1 0\nEnd Site\n{{\nOFFSET 0 1 0\n}}\n}}\n"
        ));
    }
    s.push_str("}\nMOTION\nFrames: 1\nFrame Time: 0.1\n5\n");
    let start = std::time::Instant::now();
    let b = must_parse(s.as_bytes(), "wide");
    let took = start.elapsed();
    assert_eq!(b.joints.len(), 1 + 2 * n);
    assert_eq!(b.joints[2 * n].line, 5 + 8 * (n - 1) + 4);
    // Linear work is a few ms even in a debug build; a quadratic reader takes minutes.
    assert!(took.as_secs() < 5, "{took:?}");
}

#[test]
fn the_test_file_itself_parses() {
    for eol in EOLS {
        let text = with_eol(&base(), eol);
        let b = must_parse(text.as_bytes(), "base");
        assert_eq!((b.frames, b.channels, b.joints.len()), (8, CHANNELS, 6));
        assert!(b.warnings.is_empty());
        assert_eq!(b.frame(7)[0], ((7 * CHANNELS) % 37) as f64 * 0.75 - 9.0);
    }
}

// ---------------------------------------------------------------------------------------------
// 1. Truncation

/// Offsets to cut at: all of them for small files, else ~300 random ones plus both sides of every
/// line ending.
fn cut_offsets(text: &[u8], rng: &mut Rng) -> Vec<usize> {
    let n = text.len();
    if n < 4096 {
        return (0..=n).collect();
    }
    let mut cuts: Vec<usize> = (0..300).map(|_| rng.below(n + 1)).collect();
    for (i, &b) in text.iter().enumerate() {
        if b == b'\n' || b == b'\r' {
            cuts.extend([i.saturating_sub(1), i, i + 1, (i + 2).min(n)]);
        }
    }
    // Every cut in the last 64 bytes: inside the last number and its line ending.
    cuts.extend(n - 64..=n);
    cuts.push(0);
    cuts.sort_unstable();
    cuts.dedup();
    cuts
}

/// Cuts `text` at many offsets. A cut must fail on the last line of what is left, unless it only
/// removed trailing white space or cut inside the last number of the last frame line.
fn check_truncations(text: &[u8], name: &str, seed: u64) {
    let full = must_parse(text, name);
    let trimmed = text.trim_ascii_end().len();
    let last_start = text[..trimmed]
        .iter()
        .rposition(|b| b.is_ascii_whitespace())
        .map_or(0, |p| p + 1);
    let mut rng = Rng::new(seed);
    let (mut oks, mut cut_numbers) = (0, 0);
    for k in cut_offsets(text, &mut rng) {
        let cut = &text[..k];
        let what = format!("{name} cut at {k}");
        let q = cut.trim_ascii_end().len();
        let inside_last = q > last_start && q < trimmed;
        // What Rust makes of the partial last number (None when it is not a number).
        let partial = inside_last
            .then(|| {
                std::str::from_utf8(&cut[last_start..q])
                    .ok()?
                    .parse::<f64>()
                    .ok()
            })
            .flatten()
            .filter(|v| v.is_finite());
        match parse_both(cut, &what) {
            Ok(b) => {
                oks += 1;
                assert!(
                    q == trimmed || inside_last,
                    "{what}: a truncated file parsed ({} frames)",
                    b.frames
                );
                assert_eq!(b.joints, full.joints, "{what}");
                assert_eq!(b.frames, full.frames, "{what}");
                let n = b.motion.len();
                let (bm, fm) = (b.motion.to_vec(), full.motion.to_vec());
                assert_eq!(bm[..n - 1], fm[..n - 1], "{what}");
                if q == trimmed {
                    assert_eq!(bm[n - 1], fm[n - 1], "{what}");
                } else {
                    cut_numbers += 1;
                    let v = partial.unwrap_or_else(|| {
                        panic!("{what}: accepted a partial token that is no number")
                    });
                    assert_eq!(bm[n - 1], v, "{what}: the cut last number");
                }
            }
            Err(e) => {
                assert!(
                    q != trimmed,
                    "{what}: only trailing white space was cut: {e}"
                );
                assert!(
                    partial.is_none(),
                    "{what}: the cut last number {partial:?} is a number: {e}"
                );
                let nlines = util::line_ranges(cut).len();
                assert_eq!(
                    e.location.line, nlines,
                    "{what}: error on the last line: {e}"
                );
            }
        }
    }
    assert!(oks >= 1, "{name}: the full file parses");
    assert!(
        cut_numbers >= 1,
        "{name}: some cut inside the last number parsed"
    );
}

#[test]
fn truncation_small_files_at_every_offset() {
    for eol in EOLS {
        let text = with_eol(&base(), eol);
        check_truncations(text.as_bytes(), &format!("synthetic {eol:?}"), 7);
    }
}

#[test]
#[ignore = "needs ../shared"]
fn truncation_small_corpus_files_at_every_offset() {
    for rel in [
        "bvhio/example.bvh",
        "opencollar-secondlife/LockLegsHigh.bvh",
    ] {
        let text = corpus(rel);
        assert!(text.len() < 4096, "{rel} is small");
        check_truncations(&text, rel, 11);
    }
}

#[test]
#[ignore = "needs ../shared"]
fn truncation_larger_files_crlf_and_lone_cr() {
    for (rel, seed) in [
        ("pybvh/bvh_test2.bvh", 21),
        ("bvh-toolbox/walk01.bvh", 22),
        ("opencollar-secondlife/walks_run.bvh", 23),
    ] {
        let text = corpus(rel);
        check_truncations(&text, rel, seed);
    }
}

#[test]
#[ignore = "needs ../shared"]
fn corpus_line_endings_are_what_the_truncation_tests_assume() {
    let crlf = corpus("pybvh/bvh_test2.bvh");
    assert!(crlf.windows(2).any(|w| w == b"\r\n"));
    let cr = corpus("opencollar-secondlife/walks_run.bvh");
    assert!(cr.contains(&b'\r') && !cr.contains(&b'\n'), "lone-CR file");
    let b = must_parse(&cr, "walks_run");
    assert_eq!(b.frames, 31);
}

// ---------------------------------------------------------------------------------------------
// 2. Token flips

/// A whitespace-separated token: byte range and 1-based line and column.
#[derive(Clone, Copy, Debug)]
struct Tok {
    start: usize,
    end: usize,
    line: usize,
    col: usize,
}

fn tokens(text: &[u8]) -> Vec<Tok> {
    let lines = util::line_ranges(text);
    let space = |b: u8| matches!(b, b' ' | b'\t' | b'\r' | b'\n' | 0x0b | 0x0c);
    let mut out = Vec::new();
    let mut i = 0;
    while i < text.len() {
        if space(text[i]) {
            i += 1;
            continue;
        }
        let start = i;
        while i < text.len() && !space(text[i]) {
            i += 1;
        }
        let (line, col) = line_col(&lines, start);
        out.push(Tok {
            start,
            end: i,
            line,
            col,
        });
    }
    out
}

/// What a token is, as far as the mutation's expected outcome goes.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    /// Keywords, names, braces.
    Structure,
    OffsetValue {
        joint: usize,
        axis: usize,
    },
    ChannelCount,
    ChannelName,
    /// `MOTION`, `Frames:`, the count, `Frame`, `Time:`, the frame time.
    Header,
    FrameValue {
        frame: usize,
        index: usize,
    },
}

/// Classifies the tokens of a well-formed file (one statement per line, `MOTION` header as six
/// tokens).
fn classify(text: &[u8], toks: &[Tok]) -> Vec<Kind> {
    let word = |i: usize| text[toks[i].start..toks[i].end].to_ascii_lowercase();
    let mut kinds = vec![Kind::Structure; toks.len()];
    let mut joints = 0;
    let mut i = 0;
    while i < toks.len() {
        match word(i).as_slice() {
            b"root" | b"joint" | b"end" => {
                joints += 1;
                let line = toks[i].line;
                while i < toks.len() && toks[i].line == line {
                    i += 1;
                }
            }
            b"offset" => {
                for axis in 0..3 {
                    kinds[i + 1 + axis] = Kind::OffsetValue {
                        joint: joints - 1,
                        axis,
                    };
                }
                i += 4;
            }
            b"channels" => {
                kinds[i + 1] = Kind::ChannelCount;
                let n: usize = String::from_utf8(word(i + 1)).unwrap().parse().unwrap();
                for k in 0..n {
                    kinds[i + 2 + k] = Kind::ChannelName;
                }
                i += 2 + n;
            }
            b"motion" => {
                for (k, w) in [(1, "frames:"), (3, "frame"), (4, "time:")] {
                    assert_eq!(word(i + k), w.as_bytes(), "header shape");
                }
                for kind in &mut kinds[i..i + 6] {
                    *kind = Kind::Header;
                }
                let (mut frame, mut index, mut line) = (0, 0, toks[i + 6].line);
                for (t, kind) in toks[i + 6..].iter().zip(&mut kinds[i + 6..]) {
                    if t.line != line {
                        (frame, index, line) = (frame + 1, 0, t.line);
                    }
                    *kind = Kind::FrameValue { frame, index };
                    index += 1;
                }
                break;
            }
            _ => i += 1,
        }
    }
    kinds
}

fn garbage_list() -> Vec<String> {
    let mut rng = Rng::new(99);
    let mut digits = String::from("7");
    while digits.len() < 10 * 1024 {
        digits.push((b'0' + rng.below(10) as u8) as char);
    }
    [
        "abc", "1.2.3", "nan", "inf", "}", "{", "JOINT", "", "1e400", "-0",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([digits])
    .collect()
}

/// Replaces one token and checks the outcome its kind calls for.
fn check_flip(text: &[u8], full: &Bvh, tok: Tok, kind: Kind, garbage: &str, what: &str) {
    let mut m = text[..tok.start].to_vec();
    m.extend_from_slice(garbage.as_bytes());
    m.extend_from_slice(&text[tok.end..]);
    let result = parse_both(&m, what);
    let at = |e: &ParseError| (e.location.line, e.location.column);
    let n = full.channels;
    match kind {
        Kind::Structure => {}
        Kind::FrameValue { frame, index } => match (garbage, result) {
            ("-0", Ok(b)) => {
                let v = b.motion.at(frame * n + index);
                assert!(v == 0.0 && v.is_sign_negative(), "{what}: {v}");
                assert_eq!(b.frames, full.frames, "{what}");
            }
            ("", Err(e)) => {
                assert_eq!(at(&e), (tok.line, 1), "{what}: {e}");
                assert!(
                    e.message.contains(&format!("found {}", n - 1)),
                    "{what}: {e}"
                );
            }
            (g, Err(e)) if !g.is_empty() && g != "-0" => {
                assert_eq!(at(&e), (tok.line, tok.col), "{what}: {e}")
            }
            (_, r) => panic!("{what}: unexpected {:?}", r.map(|b| b.frames)),
        },
        Kind::Header => {
            let e = result.expect_err(what);
            if garbage.is_empty() {
                assert!(e.location.line >= tok.line, "{what}: {e}");
            } else {
                assert_eq!(e.location.line, tok.line, "{what}: {e}");
            }
        }
        Kind::OffsetValue { joint, axis } => match (garbage, result) {
            ("-0", Ok(b)) => {
                let v = b.joints[joint].offset[axis];
                assert!(v == 0.0 && v.is_sign_negative(), "{what}: {v}");
            }
            ("", Err(e)) => assert!(e.location.line > tok.line, "{what}: {e}"),
            (g, Err(e)) if !g.is_empty() && g != "-0" => {
                assert_eq!(at(&e), (tok.line, tok.col), "{what}: {e}")
            }
            (_, r) => panic!("{what}: unexpected {:?}", r.map(|b| b.frames)),
        },
        Kind::ChannelCount => {
            let e = result.expect_err(what);
            if garbage.is_empty() {
                // The first channel name is read as the count.
                assert_eq!(e.location.line, tok.line, "{what}: {e}");
                assert!(e.location.column > tok.col, "{what}: {e}");
            } else {
                assert_eq!(at(&e), (tok.line, tok.col), "{what}: {e}");
            }
        }
        Kind::ChannelName => {
            let e = result.expect_err(what);
            if garbage.is_empty() {
                // The next line's first token is read as the last channel name.
                assert!(e.location.line > tok.line, "{what}: {e}");
            } else {
                assert_eq!(at(&e), (tok.line, tok.col), "{what}: {e}");
            }
        }
    }
}

/// Replaces `cases` random tokens; returns how many cases fell on each kind (in `Kind` order).
fn check_flips(text: &[u8], name: &str, cases: usize, seed: u64) -> [usize; 6] {
    let full = must_parse(text, name);
    let toks = tokens(text);
    let kinds = classify(text, &toks);
    // The classification agrees with what the parser read.
    let value = |t: &Tok| -> f64 {
        std::str::from_utf8(&text[t.start..t.end])
            .unwrap()
            .parse()
            .unwrap()
    };
    for (t, k) in toks.iter().zip(&kinds) {
        match *k {
            Kind::FrameValue { frame, index } => {
                assert_eq!(full.frame(frame)[index], value(t), "{name}: token {t:?}")
            }
            Kind::OffsetValue { joint, axis } => {
                assert_eq!(full.joints[joint].offset[axis], value(t), "{name}: {t:?}")
            }
            _ => {}
        }
    }
    let pick = |rng: &mut Rng, f: &dyn Fn(&Kind) -> bool| -> usize {
        let idx: Vec<usize> = (0..toks.len()).filter(|&i| f(&kinds[i])).collect();
        idx[rng.below(idx.len())]
    };
    let garbage = garbage_list();
    let mut rng = Rng::new(seed);
    let mut seen = [0; 6];
    for case in 0..cases {
        let i = match rng.below(12) {
            0 => pick(&mut rng, &|k| *k == Kind::Structure),
            1 => pick(&mut rng, &|k| matches!(k, Kind::OffsetValue { .. })),
            2 => pick(&mut rng, &|k| *k == Kind::ChannelCount),
            3 => pick(&mut rng, &|k| *k == Kind::ChannelName),
            4 | 5 => pick(&mut rng, &|k| *k == Kind::Header),
            _ => pick(&mut rng, &|k| matches!(k, Kind::FrameValue { .. })),
        };
        let g = &garbage[case % garbage.len()];
        let shown: String = g.chars().take(12).collect();
        let what = format!(
            "{name} case {case}: token {:?} at {}:{} ({:?}) -> {shown:?}",
            String::from_utf8_lossy(&text[toks[i].start..toks[i].end]),
            toks[i].line,
            toks[i].col,
            kinds[i]
        );
        check_flip(text, &full, toks[i], kinds[i], g, &what);
        seen[match kinds[i] {
            Kind::Structure => 0,
            Kind::OffsetValue { .. } => 1,
            Kind::ChannelCount => 2,
            Kind::ChannelName => 3,
            Kind::Header => 4,
            Kind::FrameValue { .. } => 5,
        }] += 1;
    }
    seen
}

#[test]
fn token_flips_fail_at_the_mutated_token() {
    let mut seen = [0; 6];
    let mut add = |s: [usize; 6]| seen.iter_mut().zip(s).for_each(|(a, b)| *a += b);
    for (eol, seed) in EOLS.iter().zip([1, 2, 3]) {
        let text = with_eol(&base(), eol);
        add(check_flips(
            text.as_bytes(),
            &format!("synthetic {eol:?}"),
            60,
            seed,
        ));
    }
    // Every kind of token was hit several times.
    assert!(seen.iter().all(|&n| n >= 5), "cases per kind: {seen:?}");
}

#[test]
#[ignore = "needs ../shared"]
fn token_flips_in_corpus_files_fail_at_the_mutated_token() {
    for (rel, seed) in [
        ("bvhio/example.bvh", 31),
        ("opencollar-secondlife/LockLegsHigh.bvh", 32),
        ("pybvh/bvh_test2.bvh", 33),
        ("opencollar-secondlife/walks_run.bvh", 34),
    ] {
        let text = corpus(rel);
        check_flips(&text, rel, 50, seed);
    }
}

// ---------------------------------------------------------------------------------------------
// 3. Targeted malformations

#[test]
fn a_frame_line_with_one_value_less_or_more_fails_at_that_line() {
    for eol in EOLS {
        for f in [0, 3, 7] {
            let text = base();
            let line = frame_line_no(&text, f);
            let good = frame_line(f);
            let (head, _) = good.rsplit_once(' ').unwrap();
            let fewer = with_eol(&text.replacen(&good, head, 1), eol);
            let e = must_fail(fewer.as_bytes(), &DEFAULT, "one value less");
            assert_at(&e, line, 1, "one value less");
            assert!(
                e.message.contains(&format!("expected {CHANNELS} values")),
                "{e}"
            );
            assert!(
                e.message.contains(&format!("found {}", CHANNELS - 1)),
                "{e}"
            );

            let more = with_eol(&text.replacen(&good, &format!("{good} 1.0"), 1), eol);
            let e = must_fail(more.as_bytes(), &DEFAULT, "one value more");
            assert_at(&e, line, 1, "one value more");
            assert!(
                e.message.contains(&format!("expected {CHANNELS} values")),
                "{e}"
            );
            assert!(
                e.message.contains(&format!("found {}", CHANNELS + 1)),
                "{e}"
            );
        }
    }
}

#[test]
#[ignore = "needs ../shared"]
fn a_corpus_frame_line_with_one_value_less_fails_at_that_line() {
    for rel in ["bvhio/example.bvh", "pybvh/bvh_test2.bvh"] {
        let text = corpus(rel);
        let n = must_parse(&text, rel).channels;
        let toks = tokens(&text);
        let kinds = classify(&text, &toks);
        // The last value of the second frame.
        let i = kinds
            .iter()
            .rposition(|k| matches!(k, Kind::FrameValue { frame: 1, .. }))
            .unwrap();
        let mut m = text[..toks[i].start].to_vec();
        m.extend_from_slice(&text[toks[i].end..]);
        let e = must_fail(&m, &DEFAULT, rel);
        assert_at(&e, toks[i].line, 1, rel);
        assert!(e.message.contains(&format!("expected {n} values")), "{e}");
        assert!(e.message.contains(&format!("found {}", n - 1)), "{e}");
    }
}

#[test]
fn channel_counts_that_do_not_match_the_names_fail() {
    let text = base();
    let spine = "CHANNELS 3 Zrotation Xrotation Yrotation";
    // CHANNELS 2 with three names: the third name is read as a statement of the joint (or, in
    // another design, every frame line is one value too long).
    let two = text.replacen(spine, "CHANNELS 2 Zrotation Xrotation Yrotation", 1);
    let e = must_fail(two.as_bytes(), &DEFAULT, "CHANNELS 2");
    let (line, col) = pos_of(&two, "Yrotation\n\t\tJOINT Head");
    let first_frame = frame_line_no(&two, 0);
    assert!(
        (e.location.line, e.location.column) == (line, col)
            || (e.location.line == first_frame && e.message.contains("expected")),
        "CHANNELS 2: {e}"
    );

    let seven = text.replacen(spine, "CHANNELS 7 Zrotation Xrotation Yrotation", 1);
    let e = must_fail(seven.as_bytes(), &DEFAULT, "CHANNELS 7");
    assert_eq!(e.location.line, line_with(&seven, "CHANNELS 7"), "{e}");

    let seven_names = text.replacen(
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "CHANNELS 7 Xposition Yposition Zposition Zrotation Xrotation Yrotation Xrotation",
        1,
    );
    let e = must_fail(seven_names.as_bytes(), &DEFAULT, "CHANNELS 7 with 7 names");
    assert_eq!(e.location.line, 5, "{e}");

    let huge = text.replacen(spine, "CHANNELS 99999999999999999999999 Zrotation", 1);
    let e = must_fail(huge.as_bytes(), &DEFAULT, "CHANNELS huge");
    assert_eq!(e.location.line, line_with(&huge, "CHANNELS 9999"), "{e}");
}

#[test]
fn an_unknown_channel_name_fails_at_its_column() {
    for eol in EOLS {
        let text = base().replacen(
            "CHANNELS 3 Xrotation Yrotation Zrotation",
            "CHANNELS 3 Xrotation Wrotation Zrotation",
            1,
        );
        let (line, col) = pos_of(&text, "Wrotation");
        let e = must_fail(with_eol(&text, eol).as_bytes(), &DEFAULT, "Wrotation");
        assert_at(&e, line, col, "Wrotation");
        assert!(e.message.contains("Wrotation"), "{e}");
    }
}

#[test]
fn fewer_frames_declared_than_lines_warns_or_fails_when_strict() {
    for eol in EOLS {
        let text = with_eol(&synthetic(5, 8), eol);
        let first_extra = line_with(&synthetic(5, 8), "Frame Time") + 6;
        let b = must_parse(text.as_bytes(), "Frames: 5");
        assert_eq!(b.frames, 5);
        assert_eq!(b.motion.len(), 5 * CHANNELS);
        assert_eq!(b.warnings.len(), 1, "{:?}", b.warnings);
        assert_eq!(b.warnings[0].line, first_extra, "{:?}", b.warnings);
        assert!(
            b.warnings[0].message.contains("3 more frame lines"),
            "{:?}",
            b.warnings
        );
        let e = must_fail(text.as_bytes(), &STRICT, "Frames: 5 strict");
        assert_at(&e, first_extra, 1, "Frames: 5 strict");
    }
}

#[test]
fn more_frames_declared_than_lines_is_a_truncation_error_without_a_huge_allocation() {
    let start = std::time::Instant::now();
    for declared in ["9", "99999999999999", "18446744073709551615"] {
        let text = base().replacen("Frames: 8", &format!("Frames: {declared}"), 1);
        let e = must_fail(text.as_bytes(), &DEFAULT, declared);
        let lines = util::line_ranges(text.as_bytes());
        assert_at(&e, lines.len(), 1, declared);
        assert!(e.message.contains("truncated"), "{e}");
        assert!(e.message.contains("found 8"), "{e}");
    }
    // Fast: no allocation or loop proportional to the declared count (a debug build takes ms).
    assert!(start.elapsed().as_secs() < 5, "{:?}", start.elapsed());

    let text = base().replacen("Frames: 8", "Frames: 18446744073709551616", 1);
    let e = must_fail(text.as_bytes(), &DEFAULT, "Frames beyond usize");
    assert_eq!(e.location.line, line_with(&text, "Frames:"), "{e}");
}

#[test]
fn bad_frame_times_fail_on_their_line() {
    for value in [
        "0", "-1", "abc", "0.0", "-0", "nan", "inf", "1e-400", "1e400", "",
    ] {
        let text = base().replacen("Frame Time: 0.0333333", &format!("Frame Time: {value}"), 1);
        let e = must_fail(text.as_bytes(), &DEFAULT, value);
        let line = line_with(&text, "Frame Time");
        // With no value at all the first frame value is taken for it and the error is there.
        assert!(
            e.location.line == line || (value.is_empty() && e.location.line == line + 1),
            "Frame Time: {value:?}: {e}"
        );
    }
    let text = base().replacen("Frame Time: 0.0333333", "Frame Time: 0.0333333 x", 1);
    let (line, col) = pos_of(&text, " x\n");
    let e = must_fail(text.as_bytes(), &DEFAULT, "text after Frame Time");
    assert_at(&e, line, col + 1, "text after Frame Time");
}

#[test]
fn missing_sections_and_statements_fail() {
    let text = base();
    // No MOTION: the Frames: line is where the parser finds out.
    let no_motion = text.replacen("MOTION\n", "", 1);
    let e = must_fail(no_motion.as_bytes(), &DEFAULT, "no MOTION");
    assert_eq!(e.location.line, line_with(&no_motion, "Frames:"), "{e}");
    assert!(e.message.contains("MOTION"), "{e}");
    // Nothing after the hierarchy.
    let e = must_fail(SKELETON.as_bytes(), &DEFAULT, "hierarchy only");
    assert!(e.message.contains("end of file"), "{e}");
    // No Frames: line.
    let no_frames = text.replacen("Frames: 8\n", "", 1);
    let e = must_fail(no_frames.as_bytes(), &DEFAULT, "no Frames:");
    assert_eq!(e.location.line, line_with(&no_frames, "Frame Time"), "{e}");
    // No HIERARCHY keyword.
    let e = must_fail(&text.as_bytes()[10..], &DEFAULT, "no HIERARCHY");
    assert_at(&e, 1, 1, "no HIERARCHY");
}

#[test]
fn a_missing_offset_names_the_joint() {
    for (statement, joint, close_before) in [
        ("\t\tOFFSET 0.0 10.0 0.0\n", "'Spine'", "\n\tJOINT LeftLeg"),
        (
            "\t\t\t\tOFFSET 0.0 4.0 0.0\n",
            "'Head_end'",
            "\n\t\t}\n\t}\n\tJOINT LeftLeg",
        ),
    ] {
        let text = base().replacen(statement, "", 1);
        let e = must_fail(text.as_bytes(), &DEFAULT, joint);
        assert!(e.message.contains(joint), "{e}");
        assert!(e.message.contains("OFFSET"), "{e}");
        // Reported at the joint's closing brace (the line `close_before` starts at its end).
        assert_eq!(e.location.line, pos_of(&text, close_before).0, "{e}");
    }
}

/// `depth` nested joints with one channel each, an End Site, and one frame.
fn nested(depth: usize) -> String {
    let mut s = String::from("HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
    for i in 1..depth {
        s.push_str(&format!(
            "JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation\n"
        ));
    }
    s.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
    s.push_str(&"}\n".repeat(depth));
    s.push_str("MOTION\nFrames: 1\nFrame Time: 0.1\n");
    s.push_str(&vec!["1.5"; depth].join(" "));
    s.push('\n');
    s
}

#[test]
fn deep_nesting_fails_without_overflowing_the_stack() {
    let b = must_parse(nested(200).as_bytes(), "200 levels");
    assert_eq!((b.joints.len(), b.channels), (201, 200));
    assert_eq!(b.joints[200].parent, Some(199));

    let text = nested(5000);
    let e = must_fail(text.as_bytes(), &DEFAULT, "5000 levels");
    let (s, end) = util::line_ranges(text.as_bytes())[e.location.line - 1];
    assert!(text[s..end].starts_with("JOINT "), "{e}");
    assert_eq!(e.location.column, 1, "{e}");

    let braces = format!("HIERARCHY\nROOT a\n{}", "{".repeat(5000));
    let e = must_fail(braces.as_bytes(), &DEFAULT, "5000 braces");
    assert_at(&e, 3, 2, "5000 braces");
}

#[test]
fn random_bytes_and_degenerate_files_fail() {
    let mut rng = Rng::new(5);
    let noise: Vec<u8> = (0..2 << 20).map(|_| rng.byte()).collect();
    must_fail(&noise, &DEFAULT, "2 MB of random bytes");
    let mut after_header = format!("{SKELETON}MOTION\nFrames: 8\nFrame Time: 0.1\n").into_bytes();
    let header_lines = util::line_ranges(&after_header).len();
    after_header.extend_from_slice(&noise);
    let e = must_fail(&after_header, &DEFAULT, "random frames");
    assert!(e.location.line >= header_lines, "{e}");

    let e = must_fail(b"", &DEFAULT, "empty");
    assert_at(&e, 1, 1, "empty");
    let e = must_fail(b" \n\t\r\n", &DEFAULT, "white space");
    assert_at(&e, 3, 1, "white space");
    let e = must_fail(b"HIERARCHY", &DEFAULT, "HIERARCHY only");
    assert_at(&e, 1, 10, "HIERARCHY only");
    assert!(e.message.contains("end of file"), "{e}");
    let e = must_fail(b"HIERARCHY\n", &DEFAULT, "HIERARCHY line only");
    assert_at(&e, 2, 1, "HIERARCHY line only");
    let e = must_fail(b"HIERARCHY\nMOTION\n", &DEFAULT, "no ROOT");
    assert_at(&e, 2, 1, "no ROOT");
}

#[test]
fn a_utf8_bom_is_accepted() {
    for eol in EOLS {
        let text = with_eol(&base(), eol);
        let with_bom = [b"\xEF\xBB\xBF".as_slice(), text.as_bytes()].concat();
        assert_eq!(
            must_parse(&with_bom, "BOM"),
            must_parse(text.as_bytes(), "no BOM")
        );
        // Lines still count from the real first line.
        let bad = with_eol(
            &base().replacen("Frame Time: 0.0333333", "Frame Time: 0", 1),
            eol,
        );
        let bad_bom = [b"\xEF\xBB\xBF".as_slice(), bad.as_bytes()].concat();
        let e = must_fail(&bad_bom, &DEFAULT, "BOM + bad");
        assert_eq!(e.location.line, line_with(&base(), "Frame Time"), "{e}");
    }
}

#[test]
fn nul_bytes_fail_where_they_are() {
    let text = base();
    let first = frame_line(0);
    let mut nul_frame = first.clone();
    nul_frame.replace_range(first.find(' ').unwrap()..first.find(' ').unwrap() + 1, "\0");
    let cases: Vec<(String, String, usize)> = vec![
        (
            text.replacen(&first, &nul_frame, 1),
            "NUL between frame values".into(),
            frame_line_no(&text, 0),
        ),
        (
            text.replacen(&first, &format!("\0\n{first}"), 1),
            "NUL line before the frames".into(),
            frame_line_no(&text, 0),
        ),
        (
            text.replacen("OFFSET 0.0 10.0", "OFF\0SET 0.0 10.0", 1),
            "NUL in a keyword".into(),
            line_with(&text, "OFFSET 0.0 10.0"),
        ),
        (
            text.replacen("OFFSET 0.0 10.0", "OFFSET 0.0 1\x000.0", 1),
            "NUL in an OFFSET value".into(),
            line_with(&text, "OFFSET 0.0 10.0"),
        ),
        (
            text.replacen(
                "Xrotation Yrotation Zrotation",
                "Xrotation Yro\0tation Zrotation",
                1,
            ),
            "NUL in a channel name".into(),
            line_with(&text, "Xrotation Yrotation Zrotation"),
        ),
        (
            text.replacen("Frame Time: 0.0333333", "Frame Time: 0.03\0", 1),
            "NUL in the frame time".into(),
            line_with(&text, "Frame Time"),
        ),
        (
            text.replacen("JOINT Spine", "JOINT Sp\0ine", 1),
            "NUL in a joint name".into(),
            line_with(&text, "JOINT Spine"),
        ),
        (
            {
                let mut t = text.clone().into_bytes();
                let mid = t.len() / 2;
                t[mid] = 0;
                String::from_utf8(t).unwrap()
            },
            "NUL in the middle".into(),
            line_col(&util::line_ranges(text.as_bytes()), text.len() / 2).0,
        ),
    ];
    for (bad, what, line) in cases {
        for eol in EOLS {
            let bad = with_eol(&bad, eol);
            let e = must_fail(bad.as_bytes(), &DEFAULT, &what);
            assert_eq!(e.location.line, line, "{what}: {e}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// 4. Random byte mutations

const INTERESTING: &[u8] = b" \t\r\n0123456789-+.eE{}:\0\xff\xef";

fn mutate(text: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut m = text.to_vec();
    for _ in 0..1 + rng.below(3) {
        let at = rng.below(m.len() + 1);
        let b = if rng.below(2) == 0 {
            INTERESTING[rng.below(INTERESTING.len())]
        } else {
            rng.byte()
        };
        match rng.below(3) {
            0 if at < m.len() => m[at] = b,
            1 if at < m.len() => {
                m.remove(at);
            }
            _ => m.insert(at, b),
        }
    }
    m
}

/// The synthetic file with each line ending.
fn synthetic_files() -> Vec<(String, Vec<u8>)> {
    EOLS.iter()
        .map(|eol| {
            (
                format!("synthetic {eol:?}"),
                with_eol(&synthetic(3, 3), eol).into_bytes(),
            )
        })
        .collect()
}

/// 2000 mutations, taking the files in turn: none panics, every error is located, and both
/// outcomes occur.
fn check_mutations(files: &[(String, Vec<u8>)]) {
    let mut rng = Rng::new(2024);
    let (mut oks, mut errs) = (0, 0);
    for i in 0..2000 {
        let (name, text) = &files[i % files.len()];
        let m = mutate(text, &mut rng);
        match parse_both(&m, &format!("{name} mutation {i}")) {
            Ok(_) => oks += 1,
            Err(_) => errs += 1,
        }
    }
    // Both outcomes occur: the mutations are neither all harmless nor all fatal.
    assert!(oks > 100 && errs > 100, "{oks} parsed, {errs} failed");
}

#[test]
fn random_byte_mutations_never_panic_and_always_locate_errors() {
    check_mutations(&synthetic_files());
}

#[test]
#[ignore = "needs ../shared"]
fn random_byte_mutations_of_corpus_files_never_panic_and_always_locate_errors() {
    let mut files = synthetic_files();
    for rel in [
        "opencollar-secondlife/LockLegsHigh.bvh",
        "opencollar-secondlife/new_poses_StiffNeck.bvh",
        "bvhio/example.bvh",
        "opencollar-secondlife/couples_foot-top.bvh",
    ] {
        files.push((rel.to_string(), corpus(rel)));
    }
    check_mutations(&files);
}

// ---------------------------------------------------------------------------------------------
// 5. The binary never leaves an output behind on error

fn dir_listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

fn run_convert(input: &Path, output: &Path, extra: &[&str]) -> std::process::Output {
    util::bin()
        .arg("convert")
        .arg(input)
        .arg("-o")
        .arg(output)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn the_binary_writes_the_valid_test_file() {
    for out in ["OUT.glb", "OUT.gltf"] {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("GOOD.bvh");
        std::fs::write(&input, base()).unwrap();
        let run = run_convert(&input, &dir.path().join(out), &["--strict"]);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let mut expected = vec!["GOOD.bvh", out];
        let mut listing = dir_listing(dir.path());
        if out.ends_with("gltf") {
            // The .bin is named after its content.
            expected.push("OUT.bin");
            for f in listing.iter_mut() {
                if bvh2gltf_convert::write::is_bin_name_of("OUT", f) {
                    *f = "OUT.bin".into();
                }
            }
        }
        expected.sort_unstable();
        listing.sort_unstable();
        assert_eq!(listing, expected);
    }
}

/// A malformed input for the binary and where its error must point.
struct BadInput {
    what: &'static str,
    text: String,
    line: usize,
    column: usize,
    strict: bool,
}

impl BadInput {
    /// The error is at the first occurrence of `needle` in `text`.
    fn at(what: &'static str, text: String, needle: &str) -> BadInput {
        let (line, column) = pos_of(&text, needle);
        BadInput {
            what,
            text,
            line,
            column,
            strict: false,
        }
    }
}

#[test]
fn the_binary_fails_with_one_located_error_and_leaves_no_output() {
    let text = base();
    let third = frame_line(2);
    // Ends in "CHANNELS 3 ": the error is at the end of the file.
    let truncated = text[..text.find("CHANNELS 3 Xrotation").unwrap() + 11].to_string();
    let lines = util::line_ranges(truncated.as_bytes());
    let (s, e) = lines[lines.len() - 1];
    let cases = [
        BadInput {
            what: "one value less",
            text: text.replacen(&third, third.rsplit_once(' ').unwrap().0, 1),
            line: frame_line_no(&text, 2),
            column: 1,
            strict: false,
        },
        BadInput::at(
            "a word in a frame",
            text.replacen(&third, &format!("{third} abc"), 1),
            "abc",
        ),
        BadInput {
            what: "truncated",
            line: lines.len(),
            column: e - s + 1,
            text: truncated,
            strict: false,
        },
        BadInput::at(
            "unknown channel",
            text.replacen("Yrotation Zrotation", "Yrotation Qrotation", 1),
            "Qrotation",
        ),
        BadInput::at("not a BVH", "not a bvh file\n".to_string(), "not"),
        BadInput {
            what: "extra frame, strict",
            text: synthetic(7, 8),
            line: frame_line_no(&text, 7),
            column: 1,
            strict: true,
        },
    ];
    for bad in cases {
        let what = bad.what;
        for out in ["OUT.glb", "OUT.gltf"] {
            let dir = tempfile::tempdir().unwrap();
            let input = dir.path().join("BAD.bvh");
            std::fs::write(&input, &bad.text).unwrap();
            let extra: &[&str] = if bad.strict { &["--strict"] } else { &[] };
            let run = run_convert(&input, &dir.path().join(out), extra);
            let stderr = String::from_utf8_lossy(&run.stderr);
            assert_eq!(run.status.code(), Some(1), "{what} -> {out}: {stderr}");
            let errors: Vec<&str> = stderr.lines().filter(|l| l.contains("error:")).collect();
            assert_eq!(errors.len(), 1, "{what} -> {out}: {stderr}");
            let needle = format!("BAD.bvh:{}:{}:", bad.line, bad.column);
            assert!(errors[0].contains(&needle), "{what}: {needle} in {stderr}");
            // Neither the output, nor a .bin, nor a temporary file is left.
            assert_eq!(dir_listing(dir.path()), ["BAD.bvh"], "{what} -> {out}");
        }
    }
}

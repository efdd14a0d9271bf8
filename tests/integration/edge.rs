//! One test per file of `../shared/corpus-edge/` (real oddities from other projects), asserting the
//! parser's documented rules: `Frames:` is authoritative, lines after the declared frames are
//! ignored with one warning by default and are an error in strict mode.
//!
//! The corpus is third-party and lives outside the repository: every test here is
//! `#[ignore = "needs ../shared"]` and fails when run without it.

use std::path::PathBuf;

use bvh2gltf_bvh::fk as skeleton;
use bvh2gltf_bvh::ParseError;
use bvh2gltf_bvh::{parse, ParseOptions};
use bvh2gltf_bvh::{Bvh, Channel};

use crate::util;

const DEFAULT: ParseOptions = ParseOptions { strict: false };
const STRICT: ParseOptions = ParseOptions { strict: true };

/// Reads one edge file (panics when the corpus is absent).
fn read_edge(rel: &str) -> (PathBuf, Vec<u8>) {
    let path = util::shared("corpus-edge").join(rel);
    let text = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (path, text)
}

/// What the test itself reads from a file's text, independently of the parser.
struct Layout {
    /// The lines as strings (terminators excluded).
    lines: Vec<String>,
    /// 1-based line of `Frame Time:`.
    frame_time_line: usize,
    /// The `Frames:` count.
    declared: usize,
}

impl Layout {
    fn of(text: &[u8]) -> Layout {
        let lines: Vec<String> = util::line_ranges(text)
            .into_iter()
            .map(|(s, e)| String::from_utf8_lossy(&text[s..e]).into_owned())
            .collect();
        let starts = |l: &str, p: &str| l.trim().to_ascii_lowercase().starts_with(p);
        let frames_idx = lines
            .iter()
            .position(|l| starts(l, "frames"))
            .expect("a Frames: line");
        let declared = lines[frames_idx].trim()["frames:".len()..]
            .trim()
            .parse()
            .expect("a frame count");
        let ft_idx = lines
            .iter()
            .position(|l| starts(l, "frame time"))
            .expect("a Frame Time: line");
        assert_eq!(ft_idx, frames_idx + 1, "Frame Time follows Frames");
        Layout {
            lines,
            frame_time_line: ft_idx + 1,
            declared,
        }
    }

    /// 1-based line of the first line after the declared frames (no blank lines between frames).
    fn first_trailer_line(&self) -> usize {
        let line = self.frame_time_line + self.declared + 1;
        for l in self.frame_time_line + 1..line {
            assert!(
                !self.lines[l - 1].trim().is_empty(),
                "line {l} is a frame line, not blank"
            );
        }
        assert!(
            !self.lines[line - 1].trim().is_empty(),
            "line {line} (the first after the frames) is not blank"
        );
        line
    }

    /// Number of non-blank lines after the declared frames.
    fn trailer_lines(&self) -> usize {
        self.lines[self.frame_time_line + self.declared..]
            .iter()
            .filter(|l| !l.trim().is_empty())
            .count()
    }

    /// Number of whitespace-separated values on 1-based line `line`.
    fn values_on(&self, line: usize) -> usize {
        self.lines[line - 1].split_whitespace().count()
    }
}

fn ok(text: &[u8], options: &ParseOptions, what: &str) -> Bvh {
    parse(text, options).unwrap_or_else(|e| panic!("{what}: unexpected error {e}"))
}

fn err(text: &[u8], options: &ParseOptions, what: &str) -> ParseError {
    match parse(text, options) {
        Ok(b) => panic!(
            "{what}: parsed although it should fail ({} frames, warnings {:?})",
            b.frames, b.warnings
        ),
        Err(e) => e,
    }
}

/// Checks a file with lines after the declared frames: default mode parses the declared frames with
/// exactly one warning at the first trailer line, strict mode fails at that line.
/// `kind` is the phrase the warning must contain; `not_kind` one it must not contain.
fn check_trailer_rules(rel: &str, declared: usize, kind: &str, not_kind: &str, frame_like: bool) {
    let (_, text) = read_edge(rel);
    let layout = Layout::of(&text);
    assert_eq!(layout.declared, declared, "{rel}: Frames: in the text");
    let line = layout.first_trailer_line();
    let trailer = layout.trailer_lines();
    assert!(trailer >= 1, "{rel}: has a trailer");

    let bvh = ok(&text, &DEFAULT, rel);
    assert_eq!(bvh.frames, declared, "{rel}: frames is the declared count");
    assert_eq!(
        bvh.motion.len(),
        declared * bvh.channels,
        "{rel}: motion size"
    );
    // Every declared frame line has exactly `channels` values, the trailer line does not (QAvimator)
    // or does (an extra frame).
    for l in layout.frame_time_line + 1..line {
        assert_eq!(layout.values_on(l), bvh.channels, "{rel}: line {l}");
    }
    assert_eq!(
        layout.values_on(line) == bvh.channels,
        frame_like,
        "{rel}: line {line} looks like a frame: {frame_like}"
    );
    // The last declared frame was read from the last frame line, not from the trailer.
    let last: Vec<f64> = layout.lines[line - 2]
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    assert_eq!(
        &*bvh.frame(declared - 1),
        &last[..],
        "{rel}: last frame values"
    );

    assert_eq!(bvh.warnings.len(), 1, "{rel}: warnings {:?}", bvh.warnings);
    let w = &bvh.warnings[0];
    assert_eq!(w.line, line, "{rel}: warning line ({})", w.message);
    assert!(w.message.contains(kind), "{rel}: warning {:?}", w.message);
    assert!(
        !w.message.contains(not_kind),
        "{rel}: warning {:?}",
        w.message
    );
    assert!(
        w.message.starts_with(&format!("{trailer} ")),
        "{rel}: the warning counts the {trailer} trailer lines: {:?}",
        w.message
    );

    let e = err(&text, &STRICT, rel);
    assert_eq!(e.location.line, line, "{rel}: strict error line ({e})");
    assert_eq!(e.location.column, 1, "{rel}: strict error column ({e})");
    assert!(e.message.contains(kind), "{rel}: strict error {e}");
    assert!(e.message.contains("strict"), "{rel}: strict error {e}");
}

#[test]
#[ignore = "needs ../shared"]
fn boxing_toes_extra_frame_line_is_ignored_with_one_warning() {
    check_trailer_rules(
        "assimp/Boxing_Toes.bvh",
        3069,
        "1 more frame line",
        "not frames",
        true,
    );
}

#[test]
#[ignore = "needs ../shared"]
fn oc_ground01_qavimator_trailer_is_ignored_with_one_warning() {
    check_trailer_rules(
        "opencollar-qavimator/oc_ground01.bvh",
        100,
        "not frames",
        "more frame line",
        false,
    );
}

#[test]
#[ignore = "needs ../shared"]
fn scalars_00_qavimator_trailer_is_ignored_with_one_warning() {
    // The trailer here starts with `eterm##$:...` and has blank lines inside it.
    check_trailer_rules(
        "opencollar-qavimator/scalars_-00.bvh",
        2,
        "not frames",
        "more frame line",
        false,
    );
}

#[test]
#[ignore = "needs ../shared"]
fn couples_foot_bottom_qavimator_trailer_is_ignored_with_one_warning() {
    check_trailer_rules(
        "opencollar-qavimator/couples_foot-bottom.bvh",
        290,
        "not frames",
        "more frame line",
        false,
    );
}

/// Parses a file that must be clean in both modes: no warnings, same result strict or not.
fn clean(rel: &str) -> (Bvh, Vec<u8>) {
    let (_, text) = read_edge(rel);
    let bvh = ok(&text, &DEFAULT, rel);
    assert!(bvh.warnings.is_empty(), "{rel}: {:?}", bvh.warnings);
    assert_eq!(ok(&text, &STRICT, rel), bvh, "{rel}: strict mode agrees");
    let layout = Layout::of(&text);
    assert_eq!(bvh.frames, layout.declared, "{rel}: frames");
    assert_eq!(
        bvh.motion.len(),
        bvh.frames * bvh.channels,
        "{rel}: motion size"
    );
    (bvh, text)
}

/// The frame values as the test reads them from the text (frame lines follow `Frame Time:`).
fn frames_from_text(text: &[u8]) -> Vec<Vec<f64>> {
    let layout = Layout::of(text);
    (0..layout.declared)
        .map(|i| {
            layout.lines[layout.frame_time_line + i]
                .split_whitespace()
                .map(|t| t.parse().unwrap())
                .collect()
        })
        .collect()
}

#[test]
#[ignore = "needs ../shared"]
fn rotation_first_root_keeps_channel_order_and_positions_replace_offset() {
    use Channel::*;
    let (bvh, text) = clean("pybvh/rotation_first_root.bvh");
    assert_eq!(bvh.frames, 4);
    assert_eq!(bvh.channels, 15);
    let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "Hips",
            "Spine",
            "Head",
            "Head_end",
            "LeftLeg",
            "LeftLeg_end"
        ]
    );
    let root = &bvh.joints[0];
    assert_eq!(root.parent, None);
    assert_eq!(
        root.channels,
        [Zrotation, Xrotation, Yrotation, Xposition, Yposition, Zposition],
        "root channels stay in file order (rotations first)"
    );
    assert_eq!(bvh.joints[1].channels, [Zrotation, Xrotation, Yrotation]);
    assert_eq!(bvh.joints[2].channels, [Zrotation, Yrotation, Xrotation]);
    assert_eq!(bvh.joints[4].channels, [Xrotation, Yrotation, Zrotation]);
    let firsts: Vec<usize> = bvh.joints.iter().map(|j| j.first_channel).collect();
    assert_eq!(firsts[..3], [0, 6, 9]);
    assert_eq!(firsts[4], 12);

    let expected = frames_from_text(&text);
    assert_eq!(&*bvh.frame(0), &expected[0][..]);
    let world = skeleton::world_positions(&bvh);
    assert_eq!(world.len(), 4);
    for (f, values) in expected.iter().enumerate() {
        // Position channels are values 4..6 of the root (after its three rotations) and replace the
        // OFFSET: the root's world position is exactly (Xposition, Yposition, Zposition).
        let p = world[f][0];
        assert_eq!(
            [p.x, p.y, p.z],
            [values[3], values[4], values[5]],
            "root world position, frame {f}"
        );
    }
    assert_eq!(
        [world[0][0].x, world[0][0].y, world[0][0].z],
        [10.0, 50.0, -20.0]
    );

    // The file's root OFFSET is zero, which cannot tell "replace" from "add": give it a non-zero
    // OFFSET (in memory) and the root must still sit exactly at its position channels.
    let s = String::from_utf8(text.clone()).unwrap();
    let zero = "OFFSET 0.000000 0.000000 0.000000";
    assert!(s.find(zero).unwrap() < s.find("JOINT").unwrap());
    let moved = s.replacen(zero, "OFFSET 100.0 -200.0 300.0", 1);
    let bvh2 = ok(
        moved.as_bytes(),
        &DEFAULT,
        "rotation_first_root with a root OFFSET",
    );
    assert_eq!(bvh2.joints[0].offset, [100.0, -200.0, 300.0]);
    let world2 = skeleton::world_positions(&bvh2);
    for (f, values) in expected.iter().enumerate() {
        let p = world2[f][0];
        assert_eq!(
            [p.x, p.y, p.z],
            [values[3], values[4], values[5]],
            "frame {f}"
        );
        // Children do not see the OFFSET either: same world positions as the original file.
        assert_eq!(world2[f], world[f], "frame {f}");
    }
}

#[test]
#[ignore = "needs ../shared"]
fn full_precision_frame_time_is_kept_exactly() {
    let (bvh, text) = clean("pybvh/full_precision_frame_time.bvh");
    assert_eq!(bvh.frame_time, "0.0417083750417".parse::<f64>().unwrap());
    assert_eq!(bvh.frame_time.to_bits(), 0.0417083750417f64.to_bits());
    assert_eq!(bvh.frames, 3);
    assert_eq!(bvh.channels, 9);
    let expected = frames_from_text(&text);
    for (f, values) in expected.iter().enumerate() {
        assert_eq!(&*bvh.frame(f), &values[..], "frame {f}");
    }
}

#[test]
#[ignore = "needs ../shared"]
fn test_simple_has_two_joints_and_an_end_site_named_after_its_parent() {
    let (bvh, text) = clean("bvh_anim/test_simple.bvh");
    assert_eq!(bvh.joint_count(), 2);
    assert_eq!(bvh.joints.len(), 3);
    let (base, joint, end) = (&bvh.joints[0], &bvh.joints[1], &bvh.joints[2]);
    assert_eq!((base.name.as_str(), base.parent), ("Base", None));
    // The second joint is literally named "End": it must not be taken for an End Site.
    assert_eq!(
        (joint.name.as_str(), joint.parent, joint.end_site),
        ("End", Some(0), false)
    );
    assert_eq!(joint.channels.len(), 3);
    assert!(end.end_site);
    assert_eq!(end.parent, Some(1));
    assert_eq!(end.name, format!("{}_end", joint.name));
    assert!(end.channels.is_empty());
    assert_eq!(end.offset, [0.0, 0.0, 30.0]);
    assert_eq!(joint.offset, [0.0, 0.0, 15.0]);
    assert_eq!((base.line, joint.line, end.line), (2, 6, 10));
    assert_eq!(bvh.frames, 2);
    assert_eq!(bvh.channels, 9);
    assert_eq!(&*bvh.frame(0), [0.0; 9]);
    assert_eq!(&*bvh.frame(1), [1.0; 9]);
    assert_eq!(bvh.frame_time, 0.033333333);
    assert_eq!(frames_from_text(&text)[1], [1.0; 9]);
}

#[test]
#[ignore = "needs ../shared"]
fn binary_warns_on_qavimator_trailer_and_fails_in_strict_mode() {
    let rel = "opencollar-qavimator/oc_ground01.bvh";
    let (input, text) = read_edge(rel);
    let line = Layout::of(&text).first_trailer_line();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("oc_ground01.glb");

    let run = util::bin()
        .arg("convert")
        .arg(&input)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "convert failed: {stderr}");
    let warnings: Vec<&str> = stderr.lines().filter(|l| l.contains("warning:")).collect();
    assert_eq!(warnings.len(), 1, "one warning line: {stderr}");
    let needle = format!("{}:{line}:", input.display());
    assert!(warnings[0].contains(&needle), "{needle} in {stderr}");
    assert!(warnings[0].contains("not frames"), "{stderr}");
    let glb = std::fs::read(&out).expect("output written");
    assert_eq!(&glb[..4], b"glTF", "GLB magic");

    let strict_out = dir.path().join("strict.glb");
    let run = util::bin()
        .arg("convert")
        .arg(&input)
        .arg("-o")
        .arg(&strict_out)
        .arg("--strict")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "strict convert must fail: {stderr}");
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    let needle = format!("{}:{line}:1:", input.display());
    assert!(stderr.contains(&needle), "{needle} in {stderr}");
    assert!(stderr.contains("error:"), "{stderr}");
    assert!(!strict_out.exists(), "no output after a strict failure");
    let left: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        left,
        ["oc_ground01.glb"],
        "only the first output, no temporary files"
    );
}

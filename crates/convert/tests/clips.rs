//! Clip controls and source conventions, end to end through [`convert`]: each test generates a
//! small skeleton and motion, converts it, plays the GLB back with the runtime and compares the
//! world positions with forward kinematics computed here from the BVH numbers.

use std::path::Path;

use glam::DVec3;

use bvh2gltf_bvh::fk;
use bvh2gltf_convert::clip::Positions;
use bvh2gltf_convert::convert::convert;
use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::Settings;
use bvh2gltf_core::rng::Rng;
use bvh2gltf_runtime::Rig;

/// A humanoid: hips (root, 6 channels) with spine > head and two legs (hip > knee > foot) and
/// two arms (shoulder > elbow > hand), in the units the offsets are given in (`unit` = 1 for cm).
struct Body {
    /// The root's OFFSET.
    root_offset: [f64; 3],
    /// Length multiplier of every OFFSET but the root's.
    unit: f64,
    /// Root position channel values per frame.
    root: Vec<[f64; 3]>,
    /// Seconds per frame.
    frame_time: f64,
    /// Seed of the joint rotations.
    seed: u64,
}

const JOINTS: [(&str, Option<usize>, [f64; 3]); 11] = [
    ("Hips", None, [0.0, 0.0, 0.0]),
    ("Spine", Some(0), [0.0, 10.0, 0.0]),
    ("Head", Some(1), [0.0, 50.0, 0.0]),
    ("LeftUpLeg", Some(0), [10.0, -5.0, 0.0]),
    ("LeftLeg", Some(3), [0.0, -45.0, 0.0]),
    ("LeftFoot", Some(4), [0.0, -45.0, 0.0]),
    ("RightUpLeg", Some(0), [-10.0, -5.0, 0.0]),
    ("RightLeg", Some(6), [0.0, -45.0, 0.0]),
    ("RightFoot", Some(7), [0.0, -45.0, 0.0]),
    ("LeftArm", Some(1), [20.0, 40.0, 0.0]),
    ("LeftHand", Some(9), [50.0, 0.0, 0.0]),
];

impl Body {
    fn new(frames: usize) -> Body {
        Body {
            root_offset: [0.0, 0.0, 0.0],
            unit: 1.0,
            root: (0..frames)
                .map(|i| {
                    [
                        i as f64 * 2.0,
                        95.0 + (i as f64 * 0.7).sin() * 3.0,
                        i as f64 * 0.5,
                    ]
                })
                .collect(),
            frame_time: 1.0 / 30.0,
            seed: 7,
        }
    }

    fn text(&self) -> String {
        let mut s = String::from("HIERARCHY\n");
        let children = |p: usize| {
            JOINTS
                .iter()
                .enumerate()
                .filter(move |(_, j)| j.1 == Some(p))
        };
        fn write(
            b: &Body,
            s: &mut String,
            j: usize,
            depth: usize,
            children: &dyn Fn(usize) -> Vec<usize>,
        ) {
            let pad = "  ".repeat(depth);
            let (name, parent, off) = JOINTS[j];
            let off = if parent.is_none() {
                b.root_offset
            } else {
                off.map(|x| x * b.unit)
            };
            let kw = if parent.is_none() { "ROOT" } else { "JOINT" };
            s.push_str(&format!("{pad}{kw} {name}\n{pad}{{\n"));
            s.push_str(&format!("{pad}  OFFSET {} {} {}\n", off[0], off[1], off[2]));
            if parent.is_none() {
                s.push_str(&format!(
                    "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
                ));
            } else {
                s.push_str(&format!(
                    "{pad}  CHANNELS 3 Zrotation Xrotation Yrotation\n"
                ));
            }
            let kids = children(j);
            if kids.is_empty() {
                s.push_str(&format!(
                    "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 {} 0\n{pad}  }}\n",
                    -5.0 * b.unit
                ));
            }
            for k in kids {
                write(b, s, k, depth + 1, children);
            }
            s.push_str(&format!("{pad}}}\n"));
        }
        let kids = |p: usize| children(p).map(|(i, _)| i).collect::<Vec<_>>();
        write(self, &mut s, 0, 0, &kids);
        s.push_str(&format!(
            "MOTION\nFrames: {}\nFrame Time: {}\n",
            self.root.len(),
            self.frame_time
        ));
        let mut rng = Rng::new(self.seed);
        for r in &self.root {
            let mut row: Vec<String> = r.iter().map(|x| format!("{x}")).collect();
            for _ in 0..JOINTS.len() * 3 {
                row.push(format!("{:.4}", rng.range(-40.0, 40.0)));
            }
            s.push_str(&row.join(" "));
            s.push('\n');
        }
        s
    }
}

fn exact() -> Settings {
    let mut s = Settings::default();
    s.keys = KeyMode::All;
    s
}

/// World positions of every node named as a BVH joint, sampled from the GLB at time `t`, in
/// glTF units.
fn played(glb: &[u8], bvh: &bvh2gltf_bvh::Bvh, t: f64) -> Vec<DVec3> {
    let rig = Rig::from_slice(glb, Path::new("test.glb")).unwrap();
    let mut scratch = Vec::new();
    let mut world = Vec::new();
    rig.world_positions(t, &mut scratch, &mut world);
    bvh.joints
        .iter()
        .map(|j| {
            let n = rig
                .nodes
                .iter()
                .position(|n| n.name == j.name)
                .unwrap_or_else(|| panic!("no node {}", j.name));
            world[n]
        })
        .collect()
}

fn parse(text: &str) -> bvh2gltf_bvh::Bvh {
    bvh2gltf_bvh::parse(text.as_bytes(), &Default::default()).unwrap()
}

fn close(a: DVec3, b: DVec3, tol: f64) -> bool {
    (a - b).length() <= tol
}

// ---- --positions ------------------------------------------------------------------------------

/// An iClone-style file: the hips OFFSET holds the standing height and the position channels
/// only the small motion around it.
fn iclone() -> Body {
    let mut b = Body::new(12);
    b.root_offset = [0.0, 95.0, 0.0];
    for (i, r) in b.root.iter_mut().enumerate() {
        *r = [i as f64, 7.0 + (i as f64).sin(), 0.5 * i as f64];
    }
    b
}

#[test]
fn auto_positions_add_the_offset_when_replacing_sinks_the_body() {
    let b = iclone();
    let text = b.text();
    let out = convert(text.as_bytes(), "iclone", &exact()).unwrap();
    assert_eq!(
        out.report.positions,
        Positions::Add,
        "{}",
        out.report.positions_reason
    );
    assert!(
        out.report.positions_reason.contains("under the floor"),
        "{}",
        out.report.positions_reason
    );
    // Hips at OFFSET + channels, every frame; everything else follows (checked against FK of
    // the same file with the channels rewritten to absolute values).
    let bvh = parse(&text);
    let mut absolute = b;
    absolute.root_offset = [0.0, 0.0, 0.0];
    for r in &mut absolute.root {
        r[1] += 95.0;
    }
    let reference = fk::world_positions(&parse(&absolute.text()));
    for (i, want) in reference.iter().enumerate() {
        let got = played(
            &out.glb,
            &bvh,
            bvh2gltf_convert::animation::key_time(i, bvh.frame_time) as f64,
        );
        for (g, w) in got.iter().zip(want) {
            assert!(
                close(*g, *w * 0.01, 1e-5),
                "frame {i}: {g} vs {}",
                *w * 0.01
            );
        }
    }
    assert!(out.report.error.sampler.max_pct < 1e-3);
}

#[test]
fn positions_can_be_forced_either_way() {
    let text = iclone().text();
    let bvh = parse(&text);
    let mut s = exact();
    s.positions = Positions::Replace;
    let out = convert(text.as_bytes(), "iclone", &s).unwrap();
    assert_eq!(out.report.positions, Positions::Replace);
    assert_eq!(out.report.positions_reason, "given: replace");
    let hips = played(&out.glb, &bvh, 0.0)[0];
    assert!(close(hips, DVec3::new(0.0, 0.07, 0.0), 1e-6), "{hips}");
    // A CMU-style file (OFFSET 0, absolute channels) is the same both ways, and auto says so.
    let cmu = Body::new(5).text();
    let a = convert(cmu.as_bytes(), "cmu", &exact()).unwrap();
    assert_eq!(a.report.positions, Positions::Replace);
    assert!(a.report.positions_reason.contains("both conventions agree"));
    s.positions = Positions::Add;
    let b = convert(cmu.as_bytes(), "cmu", &s).unwrap();
    assert_eq!(a.glb, b.glb);
}

#[test]
fn auto_positions_keep_replace_when_channels_hold_the_offset() {
    // Every joint with position channels holding its OFFSET (Bandai Namco style) reads as replace.
    let text = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT Spine\n {\n  OFFSET 0 10 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 50 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 90 0 0 0 0 0 10 0 0 0 0\n1 90 0 0 0 0 0 10 0 5 0 0\n";
    let mut s = exact();
    s.scale = bvh2gltf_convert::units::ScaleSetting::Factor(0.01);
    let out = convert(text.as_bytes(), "b", &s).unwrap();
    assert_eq!(
        out.report.positions,
        Positions::Replace,
        "{}",
        out.report.positions_reason
    );
    assert!(out
        .report
        .positions_reason
        .contains("hold about their OFFSET"));
    // And zero channels with a non-zero OFFSET on a child read as add.
    let zeros = text
        .replace("0 10 0 0 0 0\n", "0 0 0 0 0 0\n")
        .replace("0 10 0 5 0 0\n", "0 0 0 5 0 0\n");
    let out = convert(zeros.as_bytes(), "b", &s).unwrap();
    assert_eq!(
        out.report.positions,
        Positions::Add,
        "{}",
        out.report.positions_reason
    );
    let bvh = parse(&zeros);
    let spine = played(&out.glb, &bvh, 0.0)[1];
    assert!(close(spine, DVec3::new(0.0, 1.0, 0.0), 1e-6), "{spine}");
}

#[test]
fn a_missing_position_axis_holds_the_offset_when_adding() {
    // Only Yposition: under add, x and z are the OFFSET's.
    let text = "HIERARCHY\nROOT Hips\n{\n OFFSET 3 90 4\n CHANNELS 4 Yposition Zrotation Xrotation Yrotation\n End Site\n {\n  OFFSET 0 10 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n1 0 0 0\n2 0 0 0\n";
    let bvh = parse(text);
    let mut s = exact();
    s.positions = Positions::Add;
    s.scale = bvh2gltf_convert::units::ScaleSetting::Factor(1.0);
    let out = convert(text.as_bytes(), "y", &s).unwrap();
    let t = bvh2gltf_convert::animation::key_time(1, 0.1) as f64;
    let hips = played(&out.glb, &bvh, t)[0];
    assert!(close(hips, DVec3::new(3.0, 92.0, 4.0), 1e-5), "{hips}");
}

// ---- --scale auto -----------------------------------------------------------------------------

/// The body of [`Body::new`] (1.60 m tall, rest pose) in another unit: `per_cm` units per cm.
fn body_in(per_cm: f64) -> String {
    let mut b = Body::new(4);
    b.unit = per_cm;
    for r in &mut b.root {
        *r = r.map(|x| x * per_cm);
    }
    b.text()
}

#[test]
fn auto_scale_brings_every_unit_to_metres() {
    // (units per cm, factor)
    let cases = [
        (0.01, 1.0),
        (1.0, 0.01),
        (10.0, 0.001),
        (1.0 / 2.54, 0.0254),
        (1.0 / 30.48, 0.3048),
        (0.45 / 2.54, 0.0254 / 0.45),
    ];
    for (per_cm, factor) in cases {
        let out = convert(body_in(per_cm).as_bytes(), "u", &exact()).unwrap();
        let r = &out.report;
        assert_eq!(r.scale, factor, "{per_cm}: {}", r.scale_reason);
        assert!(r.units_known);
        assert!(
            (r.height * r.scale - 1.60).abs() < 1e-9,
            "{per_cm}: {}",
            r.height * r.scale
        );
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
        assert!(
            r.summary_line().contains(" cm) mean"),
            "{}",
            r.summary_line()
        );
        // The played-back rest of frame 0 is in metres: the hips are 0.95 m up.
        let bvh = parse(&body_in(per_cm));
        let hips = played(&out.glb, &bvh, 0.0)[0];
        assert!((hips.y - 0.95).abs() < 1e-5, "{per_cm}: {hips}");
    }
}

#[test]
fn unknown_units_keep_scale_1_warn_and_are_not_reported_in_centimetres() {
    // In inches but no head or feet by name: not measured in inches.
    let text = body_in(1.0 / 2.54)
        .replace("Head", "Neck2")
        .replace("LeftFoot", "LeftShin2")
        .replace("RightFoot", "RightShin2");
    let out = convert(text.as_bytes(), "partial", &exact()).unwrap();
    let r = &out.report;
    assert_eq!((r.scale, r.units_known), (1.0, false), "{}", r.scale_reason);
    assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
    assert!(
        r.warnings[0].starts_with("partial: units unknown"),
        "{}",
        r.warnings[0]
    );
    let line = r.summary_line();
    assert!(
        line.contains(" units) mean") && !line.contains(" cm)"),
        "{line}"
    );
    // --scale stays the override, and then lengths are centimetres again.
    let mut s = exact();
    s.scale = bvh2gltf_convert::units::ScaleSetting::Factor(0.0254);
    let out = convert(text.as_bytes(), "partial", &s).unwrap();
    assert!(out.report.units_known && out.report.warnings.is_empty());
}

// ---- Frame Time and --source-fps ---------------------------------------------------------------

#[test]
fn a_placeholder_frame_time_warns_and_source_fps_replaces_it() {
    let mut b = Body::new(600);
    b.frame_time = 1.0;
    let text = b.text();
    let out = convert(text.as_bytes(), "slow", &exact()).unwrap();
    assert_eq!(out.report.duration, 599.0);
    assert_eq!(out.report.warnings.len(), 1, "{:?}", out.report.warnings);
    let w = &out.report.warnings[0];
    assert!(
        w.starts_with("slow: Frame Time 1 s (1.000 fps) makes the 600 frames last 599.0 s"),
        "{w}"
    );
    assert!(w.contains("--source-fps"), "{w}");
    let mut s = exact();
    s.source_fps = Some(30.0);
    let out = convert(text.as_bytes(), "slow", &s).unwrap();
    assert!(out.report.warnings.is_empty(), "{:?}", out.report.warnings);
    assert_eq!(out.report.fps, 30.0);
    assert!((out.report.duration - 599.0 / 30.0).abs() < 1e-12);
    // Frame 10 plays at 10/30 s.
    let bvh = parse(&text);
    let reference = fk::world_positions(&bvh);
    let t = bvh2gltf_convert::animation::key_time(10, 1.0 / 30.0) as f64;
    for (g, w) in played(&out.glb, &bvh, t).iter().zip(&reference[10]) {
        assert!(close(*g, *w * 0.01, 1e-5), "{g} vs {}", *w * 0.01);
    }
    assert!(out.report.error.sampler.max_pct < 1e-3);
    assert!(s.text().ends_with(" source_fps=30"), "{}", s.text());
}

// ---- --name, --frames, --start/--end, --fps, --root-motion --------------------------------------

use bvh2gltf_convert::clip::{FrameRange, RootMotion};

/// World positions (BVH units) of the source at fractional frame `s`, as a LINEAR player shows
/// it: local translations interpolated linearly, local rotations by slerp (shorter arc).
fn pose_at(bvh: &bvh2gltf_bvh::Bvh, s: f64) -> Vec<DVec3> {
    let i = (s.floor() as usize).min(bvh.frames - 1);
    let u = s - i as f64;
    let j1 = (i + 1).min(bvh.frames - 1);
    let mut world: Vec<fk::Transform> = Vec::new();
    for j in 0..bvh.joints.len() {
        let a = fk::local_transform(bvh, j, &bvh.frame(i));
        let b = fk::local_transform(bvh, j, &bvh.frame(j1));
        let local = fk::Transform {
            rotation: a.rotation.slerp(b.rotation, u),
            translation: a.translation.lerp(b.translation, u),
        };
        let w = match bvh.joints[j].parent {
            Some(p) => world[p].compose(&local),
            None => local,
        };
        world.push(w);
    }
    world.iter().map(|t| t.translation).collect()
}

fn animation_name(glb: &[u8]) -> String {
    let g = gltf::Gltf::from_slice(glb).unwrap();
    let a = g.animations().next().unwrap();
    a.name().unwrap_or_default().to_string()
}

#[test]
fn name_names_the_animation() {
    let text = Body::new(3).text();
    let out = convert(text.as_bytes(), "walk", &exact()).unwrap();
    assert_eq!(animation_name(&out.glb), "walk");
    let mut s = exact();
    s.name = Some("Run Forward".into());
    let out = convert(text.as_bytes(), "walk", &s).unwrap();
    assert_eq!(animation_name(&out.glb), "Run Forward");
    assert_eq!(out.report.name, "Run Forward");
    assert!(s.text().ends_with(" name=\"Run Forward\""), "{}", s.text());
}

#[test]
fn frames_trim_exactly_and_start_end_select_the_same_frames() {
    let text = Body::new(20).text();
    let bvh = parse(&text);
    let reference = fk::world_positions(&bvh);
    let mut s = exact();
    s.frames = Some("5..12".parse::<FrameRange>().unwrap());
    let out = convert(text.as_bytes(), "t", &s).unwrap();
    assert_eq!(out.report.frames, 8);
    assert!(
        out.report.clip[0].starts_with("frames 5..12 of 20"),
        "{:?}",
        out.report.clip
    );
    for k in 0..8 {
        let t = bvh2gltf_convert::animation::key_time(k, bvh.frame_time) as f64;
        for (g, w) in played(&out.glb, &bvh, t).iter().zip(&reference[5 + k]) {
            assert!(
                close(*g, *w * 0.01, 1e-5),
                "frame {k}: {g} vs {}",
                *w * 0.01
            );
        }
    }
    assert!(out.report.error.sampler.max_pct < 1e-3);
    // The same frames by time (frame 5 is at 5/30 s, frame 12 at 12/30 s).
    let mut t = exact();
    t.start = Some(5.0 / 30.0 - 0.01);
    t.end = Some(12.0 / 30.0 + 0.01);
    assert_eq!(convert(text.as_bytes(), "t", &t).unwrap().glb, out.glb);
    // Outside the clip: a usage error naming the clip's frames.
    s.frames = Some("5..20".parse().unwrap());
    let e = convert(text.as_bytes(), "t", &s).unwrap_err();
    assert!(matches!(e, bvh2gltf_convert::Error::Usage(_)), "{e}");
    assert_eq!(
        e.to_string(),
        "--frames 5..20: the clip has 20 frames (0..19)"
    );
    assert!("9..3".parse::<FrameRange>().is_err());
    assert_eq!(
        "..7".parse::<FrameRange>(),
        Ok(FrameRange {
            first: 0,
            last: Some(7)
        })
    );
}

#[test]
fn fps_resamples_exactly_as_a_linear_player_shows_the_source() {
    let text = Body::new(13).text(); // 30 fps, 0.4 s
    let bvh = parse(&text);
    for fps in [20.0, 15.0, 45.0] {
        let mut s = exact();
        s.fps = Some(fps);
        let out = convert(text.as_bytes(), "r", &s).unwrap();
        let frames = (0.4f64 * fps + 1e-9).floor() as usize + 1;
        assert_eq!(out.report.frames, frames, "{fps}");
        assert_eq!(out.report.fps, fps);
        for k in 0..frames {
            let t = bvh2gltf_convert::animation::key_time(k, 1.0 / fps) as f64;
            let want = pose_at(&bvh, k as f64 / fps * 30.0);
            for (j, (g, w)) in played(&out.glb, &bvh, t).iter().zip(&want).enumerate() {
                assert!(
                    close(*g, *w * 0.01, 2e-6),
                    "{fps} fps, frame {k}, joint {j}: {g} vs {}",
                    *w * 0.01
                );
            }
        }
        assert!(out.report.error.sampler.max_pct < 1e-3, "{fps}");
    }
    // The source's own rate changes nothing.
    let mut s = exact();
    s.fps = Some(30.0);
    let same = convert(text.as_bytes(), "r", &s).unwrap();
    assert_eq!(
        same.glb,
        convert(text.as_bytes(), "r", &exact()).unwrap().glb
    );
}

#[test]
fn root_motion_in_place_removes_horizontal_travel_only() {
    let text = Body::new(10).text();
    let bvh = parse(&text);
    let reference = fk::world_positions(&bvh);
    let mut s = exact();
    s.root_motion = RootMotion::InPlace;
    let out = convert(text.as_bytes(), "ip", &s).unwrap();
    for (i, want) in reference.iter().enumerate() {
        let t = bvh2gltf_convert::animation::key_time(i, bvh.frame_time) as f64;
        let got = played(&out.glb, &bvh, t);
        // The hips' horizontal travel, removed from every joint alike.
        let travel = DVec3::new(want[0].x, 0.0, want[0].z);
        assert!(
            close(got[0], DVec3::new(0.0, want[0].y, 0.0) * 0.01, 1e-6),
            "{}",
            got[0]
        );
        for (g, w) in got.iter().zip(want) {
            assert!(close(*g, (*w - travel) * 0.01, 1e-5), "frame {i}: {g}");
        }
    }
    // Z-up: the horizontal plane is BVH x/y.
    s.up = bvh2gltf_convert::units::UpAxis::Z;
    let out = convert(text.as_bytes(), "ip", &s).unwrap();
    let t = bvh2gltf_convert::animation::key_time(9, bvh.frame_time) as f64;
    let hips = played(&out.glb, &bvh, t)[0];
    assert!(hips.x.abs() < 1e-6 && hips.z.abs() < 1e-6, "{hips}");
    assert!((hips.y - reference[9][0].z * 0.01).abs() < 1e-6, "{hips}");
}

#[test]
fn root_motion_extract_moves_a_root_node_and_plays_the_capture_exactly() {
    let text = Body::new(10).text();
    let bvh = parse(&text);
    let reference = fk::world_positions(&bvh);
    let mut s = exact();
    s.root_motion = RootMotion::Extract;
    let out = convert(text.as_bytes(), "ex", &s).unwrap();
    let rig = Rig::from_slice(&out.glb, Path::new("ex.glb")).unwrap();
    let node = rig
        .nodes
        .iter()
        .position(|n| n.name == "root_motion")
        .unwrap();
    let hips = rig.nodes.iter().position(|n| n.name == "Hips").unwrap();
    assert_eq!(rig.nodes[hips].parent, Some(node));
    assert_eq!(rig.nodes[node].parent, None);
    let mut scratch = Vec::new();
    let mut world = Vec::new();
    for (i, want) in reference.iter().enumerate() {
        let t = bvh2gltf_convert::animation::key_time(i, bvh.frame_time) as f64;
        rig.world_positions(t, &mut scratch, &mut world);
        let travel = DVec3::new(want[0].x, 0.0, want[0].z) * 0.01;
        assert!(
            close(world[node], travel, 1e-6),
            "frame {i}: {}",
            world[node]
        );
        for (g, w) in played(&out.glb, &bvh, t).iter().zip(want) {
            assert!(
                close(*g, *w * 0.01, 1e-5),
                "frame {i}: {g} vs {}",
                *w * 0.01
            );
        }
    }
    assert!(out.report.error.sampler.max_pct < 1e-3);
    assert_eq!(out.report.joints, 12);
    assert!(s.text().ends_with(" root_motion=extract"), "{}", s.text());
}

#[test]
fn an_absurd_fps_is_a_usage_error_not_an_allocation() {
    let text = Body::new(13).text();
    let mut s = exact();
    s.fps = Some(1e9);
    let e = convert(text.as_bytes(), "r", &s).unwrap_err();
    assert!(matches!(e, bvh2gltf_convert::Error::Usage(_)), "{e}");
    assert!(
        e.to_string()
            .starts_with("--fps 1000000000: 400000001 frames"),
        "{e}"
    );
}

/// The hips' turn about +Y since frame 0 (radians), from the BVH forward kinematics.
fn heading(bvh: &bvh2gltf_bvh::Bvh, i: usize) -> f64 {
    let mut w = Vec::new();
    let yaw = |q: glam::DQuat| 2.0 * q.y.atan2(q.w);
    fk::world_transforms(bvh, &bvh.frame(0), &mut w);
    let first = yaw(w[0].rotation);
    fk::world_transforms(bvh, &bvh.frame(i), &mut w);
    yaw(w[0].rotation) - first
}

#[test]
fn remove_heading_turns_the_body_back_about_the_hips_and_extract_keeps_the_turn() {
    let text = Body::new(10).text();
    let bvh = parse(&text);
    let reference = fk::world_positions(&bvh);
    let mut s = exact();
    s.root_motion = RootMotion::InPlace;
    s.remove_heading = true;
    let out = convert(text.as_bytes(), "h", &s).unwrap();
    let mut turned = 0;
    for (i, want) in reference.iter().enumerate() {
        let t = bvh2gltf_convert::animation::key_time(i, bvh.frame_time) as f64;
        let d = heading(&bvh, i);
        turned += usize::from(d.abs() > 0.01);
        let back = glam::DQuat::from_rotation_y(-d);
        let hips = want[0];
        for (g, w) in played(&out.glb, &bvh, t).iter().zip(want) {
            let expect = DVec3::new(0.0, hips.y, 0.0) + back * (*w - hips);
            assert!(
                close(*g, expect * 0.01, 1e-5),
                "frame {i}: {g} vs {}",
                expect * 0.01
            );
        }
    }
    assert!(
        turned > 5,
        "the generated motion must turn for this test to mean anything"
    );
    // Extract: the turn and the travel are on root_motion; the joints play the capture exactly.
    s.root_motion = RootMotion::Extract;
    let out = convert(text.as_bytes(), "h", &s).unwrap();
    let rig = Rig::from_slice(&out.glb, Path::new("h.glb")).unwrap();
    let node = rig
        .nodes
        .iter()
        .position(|n| n.name == "root_motion")
        .unwrap();
    let mut pose = Vec::new();
    for (i, want) in reference.iter().enumerate() {
        let t = bvh2gltf_convert::animation::key_time(i, bvh.frame_time) as f64;
        rig.local_pose(t, &mut pose);
        let q = pose[node].transform.rotation;
        let d = heading(&bvh, i);
        assert!(
            q.angle_between(glam::DQuat::from_rotation_y(d)) < 1e-5,
            "frame {i}: {q} vs {d}"
        );
        for (g, w) in played(&out.glb, &bvh, t).iter().zip(want) {
            assert!(
                close(*g, *w * 0.01, 1e-5),
                "frame {i}: {g} vs {}",
                *w * 0.01
            );
        }
    }
    s.root_motion = RootMotion::Keep;
    let e = convert(text.as_bytes(), "h", &s).unwrap_err();
    assert_eq!(
        e.to_string(),
        "--remove-heading needs --root-motion in-place or extract"
    );
}

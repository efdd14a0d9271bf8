//! restore: plays a converted clip with the `bvh2gltf_runtime` ("restore") runtime and prints, at
//! every source frame, the error against the BVH forward kinematics without and with the IK pass.
//!
//! ```text
//! cargo run --release --example restore -- IN.bvh OUT.glb [--scale auto|FACTOR] [--up y|z] [--dump-json [--fps F]]
//! ```
//!
//! `IN.bvh` is the file `OUT.glb` was converted from, with default clip settings (no trim or
//! resampling); pass `--scale` / `--up` if the conversion had them. Errors are in % of the
//! skeleton height (the largest extent of the rest pose), matched by joint name, measured with the
//! converter's own code (`bvh2gltf_convert::measure`): the table has one line per frame (the
//! largest error over the joints, and the joint), the last two lines the summaries of
//! [`measure::compare_with`] without and with IK.
//!
//! `--dump-json` prints instead one JSON object: `height` (glTF units), `nodes` (node names),
//! `times` (seconds: every source frame's time on the float32 key timeline, or `i / F` up to the
//! clip's end with `--fps F`) and, per time, every node's world position as a flat
//! `[x0, y0, z0, x1, ...]` list without (`plain`) and with (`ik`) the pass. The three.js
//! agreement test (runtime/three/test.mjs) compares its own playback with it.

use anyhow::{bail, Context, Result};
use bvh2gltf_convert::animation::key_time;
use bvh2gltf_convert::measure::{self, match_nodes, ErrorAccumulator};
use bvh2gltf_convert::units::{choose_scale, Conversion, ScaleSetting, UpAxis};
use bvh2gltf_convert::{convert, Settings};
use bvh2gltf_runtime::Rig;
use std::io::Write as _;
use std::path::PathBuf;

const HELP: &str = "\
restore: play a bvh2gltf .glb with the Rust runtime and print per-frame errors against the BVH

Usage: cargo run --release --example restore -- IN.bvh OUT.glb [OPTIONS]

Options:
  --scale auto|FACTOR  glTF units per BVH unit, as given to convert (default: auto)
  --up y|z             the source's up axis, as given to convert (default: y)
  --dump-json          print world positions of every node per time (plain and after IK) as JSON
  --fps F              with --dump-json: sample at i / F seconds instead of at the source frames";

struct Args {
    bvh: PathBuf,
    glb: PathBuf,
    scale: ScaleSetting,
    up: UpAxis,
    dump: bool,
    fps: Option<f64>,
}

fn args() -> Result<Args> {
    let mut files = Vec::new();
    let (mut scale, mut up, mut dump, mut fps) = (ScaleSetting::Auto, UpAxis::Y, false, None);
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "-h" | "--help" => {
                println!("{HELP}");
                std::process::exit(0);
            }
            "--scale" => scale = value()?.parse().map_err(anyhow::Error::msg)?,
            "--up" => {
                up = match value()?.as_str() {
                    "y" | "Y" => UpAxis::Y,
                    "z" | "Z" => UpAxis::Z,
                    other => bail!("--up must be y or z, not {other}"),
                }
            }
            "--dump-json" => dump = true,
            "--fps" => {
                let f: f64 = value()?.parse().context("--fps")?;
                if !(f > 0.0 && f.is_finite()) {
                    bail!("--fps must be positive");
                }
                fps = Some(f);
            }
            s if s.starts_with('-') => bail!("unknown option {s}\n\n{HELP}"),
            _ => files.push(PathBuf::from(a)),
        }
    }
    if fps.is_some() && !dump {
        bail!("--fps only applies to --dump-json (the error table is at the source frames)");
    }
    let [bvh, glb]: [PathBuf; 2] = files
        .try_into()
        .map_err(|_| anyhow::anyhow!("expected IN.bvh OUT.glb\n\n{HELP}"))?;
    Ok(Args {
        bvh,
        glb,
        scale,
        up,
        dump,
        fps,
    })
}

fn main() -> Result<()> {
    let a = args()?;
    let mut settings = Settings::default();
    settings.scale = a.scale;
    settings.up = a.up;
    let bvh = convert::read_bvh(&a.bvh, false)?;
    // The clip and the conversion exactly as the converter makes them.
    let src = convert::source(&bvh, &settings)?;
    let choice = choose_scale(settings.scale, src.body_size, src.full_body);
    let conv = Conversion::new(choice.factor, settings.up);
    let clip = &*src.bvh;
    let rig = Rig::load(&a.glb).with_context(|| format!("loading {}", a.glb.display()))?;
    let times: Vec<f64> = match (a.dump, a.fps) {
        (true, Some(fps)) => {
            let n = (rig.duration() * fps + 1e-9).floor() as usize;
            (0..=n).map(|i| i as f64 / fps).collect()
        }
        _ => (0..clip.frames)
            .map(|i| key_time(i, clip.frame_time) as f64)
            .collect(),
    };
    let (mut pose, mut world) = (Vec::new(), Vec::new());
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());

    if a.dump {
        let mut plain = Vec::with_capacity(times.len());
        let mut ik = Vec::with_capacity(times.len());
        let flat =
            |w: &[glam::DVec3]| -> Vec<f64> { w.iter().flat_map(|p| p.to_array()).collect() };
        for &t in &times {
            rig.world_positions(t, &mut pose, &mut world);
            plain.push(flat(&world));
            rig.world_positions_ik(t, &mut pose, &mut world);
            ik.push(flat(&world));
        }
        let names: Vec<&str> = rig.nodes.iter().map(|n| n.name.as_str()).collect();
        let doc = serde_json::json!({
            "glb": a.glb.display().to_string(),
            "height": src.height * conv.scale,
            "scale": conv.scale,
            "chains": rig.ik.len(),
            "nodes": names,
            "times": times,
            "plain": plain,
            "ik": ik,
        });
        serde_json::to_writer(&mut out, &doc)?;
        writeln!(out)?;
        return Ok(());
    }

    let matched = match_nodes(clip, &rig);
    if let Some(j) = matched.iter().position(Option::is_none) {
        bail!("the glTF has no node named '{}'", clip.joints[j].name);
    }
    let names: Vec<String> = clip.joints.iter().map(|j| j.name.clone()).collect();
    let reference = bvh2gltf_bvh::fk::world_positions(clip);
    writeln!(
        out,
        "# {} vs {}: {} frames, {} IK chains, height {:.4} BVH units; errors in % of height",
        a.glb.display(),
        a.bvh.display(),
        times.len(),
        rig.ik.len(),
        src.height
    )?;
    writeln!(
        out,
        "frame\ttime_s\tplain_max_pct\tik_max_pct\tik_worst_joint"
    )?;
    let (mut all_plain, mut all_ik) = (0.0f64, 0.0f64);
    for (i, (&t, want)) in times.iter().zip(&reference).enumerate() {
        let mut errs = [ErrorAccumulator::default(), ErrorAccumulator::default()];
        for (with_ik, acc) in errs.iter_mut().enumerate() {
            if with_ik == 1 {
                rig.world_positions_ik(t, &mut pose, &mut world);
            } else {
                rig.world_positions(t, &mut pose, &mut world);
            }
            for (j, (&w, m)) in want.iter().zip(&matched).enumerate() {
                let got = conv.point_back(world[m.unwrap_or(0)]);
                acc.add((got - w).length(), i, j);
            }
        }
        let [p, k] = errs.map(|e| e.finish(src.height, conv.scale, &names));
        all_plain = all_plain.max(p.max_pct);
        all_ik = all_ik.max(k.max_pct);
        writeln!(
            out,
            "{i}\t{t:.6}\t{:.6}\t{:.6}\t{}",
            p.max_pct, k.max_pct, k.max_joint
        )?;
    }
    // The converter's own summaries; they cover the same frames and points as the table.
    for (label, ik, table_max) in [("plain", false, all_plain), ("ik", true, all_ik)] {
        let s = measure::compare_with(clip, &reference, &rig, &conv, src.height, ik)
            .map_err(anyhow::Error::msg)?;
        writeln!(
            out,
            "# {label}: max {:.6}% (frame {}, {}), mean {:.6}% of height, max {:.4} cm",
            s.max_pct, s.max_frame, s.max_joint, s.mean_pct, s.max_cm
        )?;
        if (s.max_pct - table_max).abs() > 1e-9 * s.max_pct.max(1.0) {
            bail!(
                "table max {table_max} differs from the summary {}",
                s.max_pct
            );
        }
    }
    Ok(())
}

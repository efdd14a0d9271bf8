//! Throughput of each pipeline stage on a large clip: parse, key selection + model, encode, measure.
//!
//! Input: `samples/walk.bvh` with its frames repeated to 20 000 (about 7 MB of text), so the
//! benchmark needs nothing outside the repository. Figures are recorded in docs/BENCHMARKS.md.

use std::path::Path;

use bvh2gltf_bvh::{parse, ParseOptions};
use bvh2gltf_convert::convert::convert_bvh;
use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::measure::measure_glb;
use bvh2gltf_convert::write;
use bvh2gltf_convert::Settings;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

const FRAMES: usize = 20_000;

/// samples/walk.bvh with its motion lines repeated to FRAMES frames.
fn big_clip() -> Vec<u8> {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/walk.bvh"))
            .unwrap();
    let (head, motion) = text.split_once("MOTION").unwrap();
    let lines: Vec<&str> = motion
        .lines()
        .filter(|l| !l.trim().is_empty())
        .skip(2)
        .collect();
    let mut out = format!("{head}MOTION\nFrames: {FRAMES}\nFrame Time: 0.0333333\n");
    for i in 0..FRAMES {
        out.push_str(lines[i % lines.len()]);
        out.push('\n');
    }
    out.into_bytes()
}

fn stages(c: &mut Criterion) {
    let text = big_clip();
    let bvh = parse(&text, &ParseOptions::default()).unwrap();
    let mut g = c.benchmark_group("walk x20000 frames");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(text.len() as u64));
    g.bench_function("parse", |b| {
        b.iter(|| parse(&text, &ParseOptions::default()).unwrap())
    });
    for (name, keys) in [
        ("model, keys all", KeyMode::All),
        ("model, keys features", KeyMode::Features),
    ] {
        let s = Settings::default().with_keys(keys);
        g.bench_function(name, |b| b.iter(|| convert_bvh(&bvh, "walk", &s).unwrap()));
    }
    let all = Settings::default().with_keys(KeyMode::All);
    let c_all = convert_bvh(&bvh, "walk", &all).unwrap();
    g.bench_function("encode glb, keys all", |b| {
        b.iter(|| write::glb_bytes(&write::encode(&c_all.model, None).unwrap()).unwrap())
    });
    let glb = write::glb_bytes(&write::encode(&c_all.model, None).unwrap()).unwrap();
    g.bench_function("measure, keys all", |b| {
        b.iter(|| {
            measure_glb(
                &bvh,
                &glb,
                &c_all.conversion,
                c_all.height,
                Path::new("walk.glb"),
                &[],
            )
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, stages);
criterion_main!(benches);

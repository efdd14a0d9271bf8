//! Throughput of each pipeline stage on a large clip: parse, key selection + model, encode, measure;
//! and whole in-memory conversions (parse, keys, encode, error measurement) with the default keys
//! and with `--keys bounded --tolerance 0.1%`.
//!
//! Input: `samples/walk.bvh` with its frames repeated to 20 000 (about 7 MB of text), so the
//! benchmark needs nothing outside the repository; the bounded keys on the same clip cut to
//! [`BOUNDED_FRAMES`]; and, when `../shared/corpus` is beside the repository, its longest clip
//! `cmu-cgspeed-via-assimp/01_03.bvh` (skipped with a note when absent). Figures are recorded in
//! docs/BENCHMARKS.md.

use std::path::Path;

use bvh2gltf_bvh::{parse, ParseOptions};
use bvh2gltf_convert::convert::{convert, convert_bvh};
use bvh2gltf_convert::keys::KeyMode;
use bvh2gltf_convert::measure::measure_glb;
use bvh2gltf_convert::settings::Tolerance;
use bvh2gltf_convert::write;
use bvh2gltf_convert::Settings;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

const FRAMES: usize = 20_000;

/// Frames of the long clip for the bounded keys. Not [`FRAMES`]: at 7883a48 a bounded conversion
/// of the 20 000-frame clip runs for minutes and then fails ("no key set meets the tolerance ...
/// with int16 rotations"), and its cost grows faster than the frame count (issue 9). Raise it to
/// FRAMES once that is fixed.
const BOUNDED_FRAMES: usize = 5_000;

/// The corpus file of the issue 9 targets, relative to the repository.
const CORPUS_CLIP: &str = "../shared/corpus/cmu-cgspeed-via-assimp/01_03.bvh";

/// `--keys bounded --tolerance 0.1%`.
fn bounded() -> Settings {
    let tolerance: Tolerance = "0.1%".parse().unwrap();
    Settings::default()
        .with_keys(KeyMode::Bounded)
        .with_tolerance(tolerance)
}

/// samples/walk.bvh with its motion lines repeated to `frames` frames.
fn big_clip(frames: usize) -> Vec<u8> {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/walk.bvh"))
            .unwrap();
    let (head, motion) = text.split_once("MOTION").unwrap();
    let lines: Vec<&str> = motion
        .lines()
        .filter(|l| !l.trim().is_empty())
        .skip(2)
        .collect();
    let mut out = format!("{head}MOTION\nFrames: {frames}\nFrame Time: 0.0333333\n");
    for i in 0..frames {
        out.push_str(lines[i % lines.len()]);
        out.push('\n');
    }
    out.into_bytes()
}

fn stages(c: &mut Criterion) {
    let text = big_clip(FRAMES);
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
    g.bench_function("convert, keys features (default)", |b| {
        b.iter(|| convert(&text, "walk", &Settings::default()).unwrap())
    });
    g.finish();

    // the bounded keys, on the same clip cut to BOUNDED_FRAMES
    let text = big_clip(BOUNDED_FRAMES);
    let bvh = parse(&text, &ParseOptions::default()).unwrap();
    let mut g = c.benchmark_group(format!("walk x{BOUNDED_FRAMES} frames"));
    g.sample_size(10);
    g.throughput(Throughput::Bytes(text.len() as u64));
    let s = bounded();
    if works("walk, model, keys bounded", convert_bvh(&bvh, "walk", &s)) {
        g.bench_function("model, keys bounded 0.1%", |b| {
            b.iter(|| convert_bvh(&bvh, "walk", &s).unwrap())
        });
    }
    whole(&mut g, &text, "walk");
    g.finish();
}

/// Whether a conversion succeeded; says why not on stderr, so its stage is skipped and the other
/// stages still run.
fn works<T>(what: &str, r: bvh2gltf_convert::Result<T>) -> bool {
    if let Err(e) = &r {
        eprintln!("warning: {what} fails, stage skipped: {e}");
    }
    r.is_ok()
}

/// Whole in-memory conversions (`convert::convert`: parse, keys, encode, error measurement; what
/// `bvh2gltf convert` does apart from reading and writing files), default keys and bounded.
fn whole<M: criterion::measurement::Measurement>(
    g: &mut criterion::BenchmarkGroup<M>,
    text: &[u8],
    name: &str,
) {
    for (label, s) in [
        ("convert, keys features (default)", Settings::default()),
        ("convert, keys bounded 0.1%", bounded()),
    ] {
        if works(&format!("{name}, {label}"), convert(text, name, &s)) {
            g.bench_function(label, |b| b.iter(|| convert(text, name, &s).unwrap()));
        }
    }
}

/// The corpus's longest clip, when ../shared/corpus is beside the repository.
fn corpus(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(CORPUS_CLIP);
    let Ok(text) = std::fs::read(&path) else {
        println!(
            "note: {} not found, the corpus benchmarks (01_03) are skipped",
            path.display()
        );
        return;
    };
    let mut g = c.benchmark_group("01_03 (corpus)");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(text.len() as u64));
    whole(&mut g, &text, "01_03");
    g.finish();
}

criterion_group!(benches, stages, corpus);
criterion_main!(benches);

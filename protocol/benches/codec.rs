//! Encode and decode of a 640x480 RGB8 + u16 depth Frame against a plain copy of the same bytes.
//! Run: `cargo bench -p acr-protocol --bench codec`.
#![allow(missing_docs)] // criterion_group! generates an undocumented public function
#![allow(clippy::unwrap_used)] // test code: an unwrap that fails is a test that fails, with its message

use acr_protocol::*;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;

fn frame() -> Frame {
    let (w, h) = (640u32, 480u32);
    let n = (w * h) as usize;
    Frame {
        v: PROTOCOL_VERSION,
        rig: RigId::from_static("r1"),
        seq: 1,
        stamp_ns: now_ns(),
        after_motion: 0,
        intrinsics: Intrinsics { fx: 554.3, fy: 554.3, cx: 319.5, cy: 239.5, width: w, height: h, distortion: vec![] },
        rgb: RgbImage { width: w, height: h, data: (0..n * 3).map(|i| (i * 31 % 251) as u8).collect() },
        depth: Some(DepthImage::from_values(w, h, 5000.0, &(0..n).map(|i| (i % 15000) as u16).collect::<Vec<_>>())),
    }
}

fn bench(c: &mut Criterion) {
    let f = frame();
    let bytes = encode(&f);
    let mut g = c.benchmark_group("frame_640x480");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("copy", |b| {
        b.iter(|| {
            let rgb = black_box(&f.rgb.data).clone();
            let depth = black_box(&f.depth.as_ref().unwrap().data).clone();
            (rgb, depth)
        })
    });
    g.bench_function("encode", |b| b.iter(|| encode(black_box(&f))));
    g.bench_function("decode", |b| b.iter(|| decode::<Frame>(black_box(&bytes)).unwrap()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

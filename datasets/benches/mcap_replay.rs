//! Replay throughput of recorded frames (issue 7): frames per second read from an MCAP file
//! (zstd chunks, or uncompressed chunks for `*_nocomp`) and decoded to `Frame`s by
//! `McapFrames`, for raw 640x480 mono8, 640x480 rgb8 and 2592x2048 mono8. Baselines in the same
//! process: a plain memcpy of the decoded pixel bytes (n frames x w x h x channels, into a
//! reused buffer: the floor of any replay that hands out owned frames) and the `mcap` crate's
//! own `MessageStream` over the same file (decompression and message framing only, no image
//! decoding); the ratios printed are ours / baseline time. Target: >= 1000 frames/s for raw VGA.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use image::{GrayImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use vservo_datasets::mcap::{
    ChunkCompression, FrameCompression, McapFile, McapFrames, McapWriteOptions, McapWriter,
};
use vservo_datasets::FrameSource;
use vservo_vision::{Frame, FrameImage};

/// A camera-like frame: smooth shading, a few bright discs, sensor noise of +-2 levels.
fn frame(k: u64, w: u32, h: u32, rgb: bool, rng: &mut ChaCha8Rng) -> Frame {
    let mut g = GrayImage::from_fn(w, h, |x, y| {
        let base = 60 + (x * 80 / w) + (y * 40 / h);
        image::Luma([base as u8])
    });
    for d in 0..4u32 {
        let (cx, cy) = ((w / 5) * (d + 1) + k as u32 % 7, h / 2);
        for y in cy.saturating_sub(12)..(cy + 12).min(h) {
            for x in cx.saturating_sub(12)..(cx + 12).min(w) {
                let (dx, dy) = (x as i64 - cx as i64, y as i64 - cy as i64);
                if dx * dx + dy * dy < 144 {
                    g.put_pixel(x, y, image::Luma([230]));
                }
            }
        }
    }
    for p in g.pixels_mut() {
        p[0] = p[0].saturating_add_signed(rng.gen_range(-2..=2));
    }
    let image = if rgb {
        FrameImage::Rgb(RgbImage::from_fn(w, h, |x, y| {
            let v = g.get_pixel(x, y)[0];
            image::Rgb([v, v.saturating_sub(10), v / 2 + 20])
        }))
    } else {
        FrameImage::Gray(g)
    };
    Frame::new(k * 33_000_000, "cam", image)
}

fn recording(w: u32, h: u32, rgb: bool, n: u64, zstd: bool) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let path = std::env::temp_dir().join(format!(
        "vservo-bench-{}-{w}x{h}-{rgb}-{zstd}.mcap",
        std::process::id()
    ));
    let opts = McapWriteOptions {
        compression: if zstd {
            ChunkCompression::Zstd
        } else {
            ChunkCompression::None
        },
        ..McapWriteOptions::default()
    };
    let mut wr = McapWriter::create_with(&path, opts).expect("bench file");
    for k in 0..n {
        wr.write_frame(
            "/cam/image_raw",
            &frame(k, w, h, rgb, &mut rng),
            FrameCompression::Raw,
        )
        .expect("write frame");
    }
    wr.finish().expect("finish");
    let bytes = std::fs::read(&path).expect("read back");
    let _ = std::fs::remove_file(&path);
    bytes
}

fn ours(file: &McapFile) -> usize {
    let mut src = McapFrames::new(file, Some("/cam/image_raw")).expect("topic");
    let mut n = 0;
    while let Some(f) = src.next_frame().expect("frame") {
        std::hint::black_box(&f.image);
        n += 1;
    }
    n
}

fn baseline(bytes: &[u8]) -> usize {
    mcap::MessageStream::new(bytes)
        .expect("valid")
        .map(|m| m.expect("message").data.len().min(1))
        .sum()
}

/// Copy `n` frames of `frame_bytes` from `src` into `dst` (the memcpy baseline).
fn memcpy(src: &[u8], dst: &mut [u8], n: u64) -> usize {
    let f = dst.len();
    for k in 0..n as usize {
        let at = (k * f) % (src.len() - f + 1);
        dst.copy_from_slice(&src[at..at + f]);
        std::hint::black_box(&dst);
    }
    n as usize
}

fn bench(c: &mut Criterion) {
    let cases = [
        ("vga_mono8", 640, 480, false, 100u64, true),
        ("vga_rgb8", 640, 480, true, 100, true),
        ("vga_rgb8_nocomp", 640, 480, true, 100, false),
        ("5mp_mono8", 2592, 2048, false, 10, true),
    ];
    let mut g = c.benchmark_group("mcap_replay");
    g.sample_size(10);
    for (name, w, h, rgb, n, zstd) in cases {
        let bytes = recording(w, h, rgb, n, zstd);
        let file = McapFile::from_bytes("bench.mcap", bytes.clone()).expect("valid");
        assert_eq!(ours(&file), n as usize);
        let frame_bytes = (w * h * if rgb { 3 } else { 1 }) as usize;
        // The decoded pixel bytes of every frame, as a source for the memcpy baseline.
        let pixels: Vec<u8> = (0..frame_bytes * n as usize)
            .map(|i| bytes[i % bytes.len()])
            .collect();
        let mut dst = vec![0u8; frame_bytes];
        g.throughput(Throughput::Elements(n));
        g.bench_function(format!("{name}/vservo"), |b| b.iter(|| ours(&file)));
        g.bench_function(format!("{name}/memcpy"), |b| {
            b.iter(|| memcpy(&pixels, &mut dst, n))
        });
        g.bench_function(format!("{name}/mcap_message_stream"), |b| {
            b.iter(|| baseline(&bytes))
        });
        // A direct measurement for the ratio line (criterion's numbers are the reference).
        let reps = if n >= 100 { 5 } else { 3 };
        let t = Instant::now();
        for _ in 0..reps {
            ours(&file);
        }
        let ours_s = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            baseline(&bytes);
        }
        let base_s = t.elapsed().as_secs_f64() / reps as f64;
        let t = Instant::now();
        for _ in 0..reps {
            memcpy(&pixels, &mut dst, n);
        }
        let copy_s = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "{name}: {:.0} frames/s decoded ({:.1} MB file); memcpy {:.0} frames/s, ratio ours/memcpy time {:.2}; mcap MessageStream {:.0} messages/s, ratio ours/MessageStream time {:.2}",
            n as f64 / ours_s,
            bytes.len() as f64 / 1e6,
            n as f64 / copy_s,
            ours_s / copy_s,
            n as f64 / base_s,
            ours_s / base_s
        );
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

//! A stable-toolchain fuzzer for the MCAP image-topic reader: seeded random mutations of valid
//! recordings (every schema, encoding, compression and layout the reader supports), each run
//! through [`vservo_datasets_fuzz::fuzz_one`] under `catch_unwind`. Inputs that panic are saved
//! under `artifacts/` and counted.
//!
//! `cargo run --bin mutate -- SECONDS [SEED]`; `cargo run --bin mutate -- --run FILE...` re-runs
//! saved inputs with panic messages; `cargo run --bin mutate -- --seeds DIR` writes the seed
//! recordings into DIR (the libFuzzer seed corpus).

use image::{GrayImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};
use vservo_datasets::mcap::foxglove::{self, CameraCalibration, CompressedImage, RawImage};
use vservo_datasets::mcap::ros2::{self, CameraInfo, Header, Image};
use vservo_datasets::mcap::{
    ChunkCompression, FrameCompression, McapWriteOptions, McapWriter, SchemaSpec,
};
use vservo_vision::{Frame, FrameImage};

fn seeds(dir: &std::path::Path) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let layouts = [
        McapWriteOptions::default(),
        McapWriteOptions {
            compression: ChunkCompression::None,
            chunk_size: 64,
            ..Default::default()
        },
        McapWriteOptions {
            compression: ChunkCompression::Lz4,
            ..Default::default()
        },
        McapWriteOptions {
            summary: false,
            chunk_size: 1,
            ..Default::default()
        },
        McapWriteOptions {
            chunked: false,
            ..Default::default()
        },
    ];
    for (k, opts) in layouts.iter().enumerate() {
        let p = dir.join(format!("seed{k}.mcap"));
        let mut w = McapWriter::create_with(&p, *opts).expect("seed file");
        let g = GrayImage::from_fn(6, 4, |x, y| image::Luma([(x * 40 + y) as u8]));
        let c = RgbImage::from_fn(5, 3, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let f = Frame::new(1, "cam", FrameImage::Gray(g.clone()));
        w.write_frame("/mono", &f, FrameCompression::Raw).unwrap();
        let f = Frame::new(2, "cam", FrameImage::Rgb(c.clone()));
        w.write_frame("/rgb", &f, FrameCompression::Raw).unwrap();
        w.write_frame("/png", &f, FrameCompression::Png).unwrap();
        if k < 2 {
            w.write_frame("/jpeg", &f, FrameCompression::Jpeg).unwrap();
        }
        let s = SchemaSpec::known(ros2::IMAGE).unwrap();
        for enc in ["bayer_rggb8", "mono16", "bgra8"] {
            let bpp = match enc {
                "mono16" => 2,
                "bgra8" => 4,
                _ => 1,
            };
            let data = vec![9u8; 6 * 4 * bpp];
            let m = Image {
                header: Header {
                    stamp_ns: 3,
                    frame_id: "cam".into(),
                },
                height: 4,
                width: 6,
                encoding: enc.into(),
                is_bigendian: false,
                step: 6 * bpp as u32,
                data: &data,
            };
            w.write(&format!("/{enc}"), &s, 3, &m.encode()).unwrap();
        }
        let raw = RawImage {
            stamp_ns: 4,
            frame_id: "fx".into(),
            width: 6,
            height: 4,
            encoding: "mono8".into(),
            step: 6,
            data: g.as_raw(),
        };
        w.write(
            "/fox/raw",
            &SchemaSpec::known(foxglove::RAW_IMAGE).unwrap(),
            4,
            &raw.encode(),
        )
        .unwrap();
        let png = vservo_datasets::mcap::pixels::encode_compressed(
            &FrameImage::Gray(g.clone()),
            FrameCompression::Png,
        )
        .unwrap();
        let ci = CompressedImage {
            stamp_ns: 5,
            frame_id: "fx".into(),
            data: &png,
            format: "png".into(),
        };
        w.write(
            "/fox/png",
            &SchemaSpec::known(foxglove::COMPRESSED_IMAGE).unwrap(),
            5,
            &ci.encode(),
        )
        .unwrap();
        let cal = CameraCalibration {
            width: 6,
            height: 4,
            k: vec![1.0; 9],
            d: vec![0.0; 5],
            ..Default::default()
        };
        w.write(
            "/fox/cal",
            &SchemaSpec::known(foxglove::CAMERA_CALIBRATION).unwrap(),
            6,
            &cal.encode(),
        )
        .unwrap();
        let info = CameraInfo {
            header: Header::default(),
            height: 4,
            width: 6,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [1.0; 9],
            r: [0.0; 9],
            p: [0.0; 12],
        };
        w.write_camera_info("/cam/info", &info, 6).unwrap();
        w.attach("a.json", "application/json", b"{}", 0).unwrap();
        w.metadata("m", [("k".to_string(), "v".to_string())].into())
            .unwrap();
        w.finish().unwrap();
        out.push(std::fs::read(&p).unwrap());
    }
    out
}

const INTERESTING_U32: [u32; 8] = [0, 1, 0x7f, 0x80, 0xffff, 0x7fff_ffff, 0x8000_0000, u32::MAX];
const INTERESTING_U64: [u64; 6] = [0, 1, 1 << 32, 1 << 40, i64::MAX as u64, u64::MAX];

fn mutate(rng: &mut ChaCha8Rng, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut d = seeds[rng.gen_range(0..seeds.len())].clone();
    let n = rng.gen_range(1..=4);
    for _ in 0..n {
        if d.is_empty() {
            d.push(rng.gen());
            continue;
        }
        let at = rng.gen_range(0..d.len());
        match rng.gen_range(0..8) {
            0 => d[at] ^= 1 << rng.gen_range(0..8),
            1 => d[at] = rng.gen(),
            2 if at + 4 <= d.len() => {
                let v = INTERESTING_U32[rng.gen_range(0..INTERESTING_U32.len())];
                d[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
            3 if at + 8 <= d.len() => {
                let v = INTERESTING_U64[rng.gen_range(0..INTERESTING_U64.len())];
                d[at..at + 8].copy_from_slice(&v.to_le_bytes());
            }
            4 => d.truncate(at),
            5 => {
                let len = rng.gen_range(1..64).min(d.len() - at);
                d.drain(at..at + len);
            }
            6 => {
                let other = &seeds[rng.gen_range(0..seeds.len())];
                let from = rng.gen_range(0..other.len());
                let len = rng.gen_range(1..256).min(other.len() - from);
                let chunk = other[from..from + len].to_vec();
                d.splice(at..at, chunk);
            }
            _ => {
                // Keep the magic at both ends so the mutation reaches the records.
                let len = d.len();
                if len > 16 {
                    d[..8].copy_from_slice(b"\x89MCAP0\r\n");
                    d[len - 8..].copy_from_slice(b"\x89MCAP0\r\n");
                }
            }
        }
    }
    d
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--run") {
        // Re-run saved inputs with the default panic hook (message and backtrace).
        for p in &args[2..] {
            let data = std::fs::read(p).expect("readable input");
            println!("{p}: {} frames", vservo_datasets_fuzz::fuzz_one(&data));
        }
        return;
    }
    if args.get(1).map(String::as_str) == Some("--seeds") {
        // Write the seed recordings (the libFuzzer seed corpus) into a directory.
        let dir = std::path::PathBuf::from(args.get(2).map(String::as_str).unwrap_or("corpus"));
        std::fs::create_dir_all(&dir).expect("corpus dir");
        let seeds = seeds(&dir);
        let total: usize = seeds.iter().map(Vec::len).sum();
        println!("{} seeds, {total} bytes in {}", seeds.len(), dir.display());
        return;
    }
    let secs: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(60);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let dir = std::env::temp_dir().join(format!("vservo-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let seeds = seeds(&dir);
    let artifacts = std::path::Path::new("artifacts");
    // Silence the panic messages; each panic is reported once below with its input file.
    std::panic::set_hook(Box::new(|_| {}));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let start = Instant::now();
    let (mut runs, mut frames, mut panics) = (0u64, 0u64, 0u64);
    for s in &seeds {
        frames += vservo_datasets_fuzz::fuzz_one(s) as u64;
    }
    println!("{} seeds decode to {frames} frames", seeds.len());
    while start.elapsed() < Duration::from_secs(secs) {
        let input = mutate(&mut rng, &seeds);
        runs += 1;
        match std::panic::catch_unwind(|| vservo_datasets_fuzz::fuzz_one(&input)) {
            Ok(n) => frames += n as u64,
            Err(_) => {
                panics += 1;
                let _ = std::fs::create_dir_all(artifacts);
                let p = artifacts.join(format!("panic-{seed}-{runs}.mcap"));
                let _ = std::fs::write(&p, &input);
                eprintln!("panic on input {} ({} bytes)", p.display(), input.len());
            }
        }
        if runs % 20_000 == 0 {
            println!(
                "{:.0} s: {runs} inputs, {frames} frames decoded, {panics} panics",
                start.elapsed().as_secs_f64()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "done: {runs} inputs in {:.0} s ({:.0}/s), {frames} frames decoded, {panics} panics",
        start.elapsed().as_secs_f64(),
        runs as f64 / start.elapsed().as_secs_f64()
    );
    if panics > 0 {
        std::process::exit(1);
    }
}

//! MCAP reading (issue 7): every supported schema and pixel encoding, indexed and linear
//! reading, topic listing, and the bad inputs of the acceptance list, each a one-line error that
//! names the file and the problem.

use image::{GrayImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use vservo_datasets::mcap::foxglove::{self, CameraCalibration, CompressedImage, RawImage};
use vservo_datasets::mcap::pixels::{encode_compressed, BayerPattern};
use vservo_datasets::mcap::ros2::{self, Header, Image};
use vservo_datasets::mcap::{
    decode_calibration, ChunkCompression, FrameCompression, McapFile, McapFrames, McapWriteOptions,
    McapWriter, ReadMode, SchemaSpec,
};
use vservo_datasets::FrameSource;
use vservo_vision::{Frame, FrameImage};

fn rgb(seed: u64, w: u32, h: u32) -> RgbImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    RgbImage::from_fn(w, h, |_, _| image::Rgb([rng.gen(), rng.gen(), rng.gen()]))
}

fn ros_image(
    stamp_ns: u64,
    w: u32,
    h: u32,
    enc: &str,
    step: u32,
    be: bool,
    data: &[u8],
) -> Vec<u8> {
    Image {
        header: Header {
            stamp_ns,
            frame_id: "cam".into(),
        },
        height: h,
        width: w,
        encoding: enc.into(),
        is_bigendian: be,
        step,
        data,
    }
    .encode()
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().expect("temp dir")
}

fn all_frames(path: &Path, topic: &str) -> Vec<Frame> {
    let f = McapFile::open(path).unwrap();
    let mut src = McapFrames::new(&f, Some(topic)).unwrap();
    let mut out = Vec::new();
    while let Some(fr) = src.next_frame().unwrap() {
        out.push(fr);
    }
    out
}

fn one_line_error(e: impl std::fmt::Display, path: &Path, needle: &str) -> String {
    let s = e.to_string();
    assert!(!s.contains('\n'), "error is not one line: {s}");
    assert!(
        s.contains(&path.display().to_string()),
        "error does not name the file: {s}"
    );
    assert!(s.contains(needle), "error `{s}` does not say `{needle}`");
    s
}

#[test]
fn every_pixel_encoding_decodes_to_the_expected_pixels() {
    let dir = tmp();
    let path = dir.path().join("enc.mcap");
    let (w, h) = (10u32, 6u32);
    let truth = rgb(1, w, h);
    let gray = GrayImage::from_fn(w, h, |x, y| image::Luma([(7 * x + 13 * y) as u8]));
    let s = SchemaSpec::known(ros2::IMAGE).unwrap();
    let mut wr = McapWriter::create(&path).unwrap();
    let px = |f: &dyn Fn(&image::Rgb<u8>) -> Vec<u8>| -> Vec<u8> {
        truth.pixels().flat_map(f).collect()
    };
    let mut cases: Vec<(&str, u32, bool, Vec<u8>, FrameImage)> = vec![
        (
            "mono8",
            w,
            false,
            gray.as_raw().clone(),
            FrameImage::Gray(gray.clone()),
        ),
        (
            "rgb8",
            3 * w,
            false,
            truth.as_raw().clone(),
            FrameImage::Rgb(truth.clone()),
        ),
        (
            "bgr8",
            3 * w,
            false,
            px(&|p| vec![p[2], p[1], p[0]]),
            FrameImage::Rgb(truth.clone()),
        ),
        (
            "rgba8",
            4 * w,
            false,
            px(&|p| vec![p[0], p[1], p[2], 99]),
            FrameImage::Rgb(truth.clone()),
        ),
        (
            "bgra8",
            4 * w,
            false,
            px(&|p| vec![p[2], p[1], p[0], 99]),
            FrameImage::Rgb(truth.clone()),
        ),
        (
            "mono16",
            2 * w,
            false,
            gray.as_raw().iter().flat_map(|v| [0x5a, *v]).collect(),
            FrameImage::Gray(gray.clone()),
        ),
        (
            "mono16",
            2 * w,
            true,
            gray.as_raw().iter().flat_map(|v| [*v, 0x5a]).collect(),
            FrameImage::Gray(gray.clone()),
        ),
    ];
    // A padded row step (2 extra bytes per row) is read too.
    let padded: Vec<u8> = gray
        .rows()
        .flat_map(|r| r.map(|p| p[0]).chain([0, 0]).collect::<Vec<_>>())
        .collect();
    cases.push((
        "mono8",
        w + 2,
        false,
        padded,
        FrameImage::Gray(gray.clone()),
    ));
    for (k, (enc, step, be, data, _)) in cases.iter().enumerate() {
        wr.write(
            "/raw",
            &s,
            k as u64 + 1,
            &ros_image(k as u64 + 1, w, h, enc, *step, *be, data),
        )
        .unwrap();
    }
    // Bayer: the sampled channel survives exactly at every pixel (demosaicing only fills the
    // two missing ones; their accuracy is tested in the pixels module).
    let patterns = [
        ("bayer_rggb8", BayerPattern::Rggb),
        ("bayer_bggr8", BayerPattern::Bggr),
        ("bayer_gbrg8", BayerPattern::Gbrg),
        ("bayer_grbg8", BayerPattern::Grbg),
    ];
    for (k, (enc, p)) in patterns.iter().enumerate() {
        let mosaic: Vec<u8> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| truth.get_pixel(x, y)[p.channel_at(x, y)])
            .collect();
        wr.write(
            "/bayer",
            &s,
            k as u64 + 1,
            &ros_image(k as u64 + 1, w, h, enc, w, false, &mosaic),
        )
        .unwrap();
    }
    wr.finish().unwrap();
    let frames = all_frames(&path, "/raw");
    assert_eq!(frames.len(), cases.len());
    for (f, (enc, _, be, _, want)) in frames.iter().zip(&cases) {
        assert_eq!(&f.image, want, "{enc} big_endian={be}");
        assert_eq!(f.camera_id, "cam");
    }
    let bayer = all_frames(&path, "/bayer");
    for (f, (enc, p)) in bayer.iter().zip(&patterns) {
        let FrameImage::Rgb(c) = &f.image else {
            panic!("{enc}: not rgb")
        };
        for (x, y, v) in c.enumerate_pixels() {
            let ch = p.channel_at(x, y);
            assert_eq!(v[ch], truth.get_pixel(x, y)[ch], "{enc} ({x},{y})");
        }
    }
}

#[test]
fn compressed_and_foxglove_images_and_calibrations() {
    let dir = tmp();
    let path = dir.path().join("fox.mcap");
    let truth = FrameImage::Rgb(rgb(2, 12, 8));
    let png = encode_compressed(&truth, FrameCompression::Png).unwrap();
    let jpg = encode_compressed(&truth, FrameCompression::Jpeg).unwrap();
    let mut wr = McapWriter::create(&path).unwrap();
    let raw = RawImage {
        stamp_ns: 5,
        frame_id: "fx".into(),
        width: 12,
        height: 8,
        encoding: "rgb8".into(),
        step: 36,
        data: match &truth {
            FrameImage::Rgb(c) => c.as_raw(),
            FrameImage::Gray(g) => g.as_raw(),
        },
    };
    let fs = SchemaSpec::known(foxglove::RAW_IMAGE).unwrap();
    wr.write("/fox/raw", &fs, 5, &raw.encode()).unwrap();
    let fc = SchemaSpec::known(foxglove::COMPRESSED_IMAGE).unwrap();
    let c = CompressedImage {
        stamp_ns: 6,
        frame_id: "fx".into(),
        data: &png,
        format: "png".into(),
    };
    wr.write("/fox/png", &fc, 6, &c.encode()).unwrap();
    let rc = SchemaSpec::known(ros2::COMPRESSED_IMAGE).unwrap();
    let rmsg = ros2::CompressedImage {
        header: Header {
            stamp_ns: 7,
            frame_id: "cam".into(),
        },
        format: "rgb8; jpeg compressed bgr8".into(),
        data: &jpg,
    };
    wr.write("/ros/jpeg", &rc, 7, &rmsg.encode()).unwrap();
    let cal = CameraCalibration {
        stamp_ns: 5,
        frame_id: "fx".into(),
        width: 12,
        height: 8,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, 0.0, 0.0, 0.0, 0.0],
        k: vec![10.0, 0.0, 6.0, 0.0, 10.0, 4.0, 0.0, 0.0, 1.0],
        r: vec![],
        p: vec![],
    };
    let cs = SchemaSpec::known(foxglove::CAMERA_CALIBRATION).unwrap();
    wr.write("/fox/calib", &cs, 5, &cal.encode()).unwrap();
    wr.finish().unwrap();

    assert_eq!(all_frames(&path, "/fox/raw")[0].image, truth);
    assert_eq!(all_frames(&path, "/fox/raw")[0].stamp_ns, 5);
    assert_eq!(all_frames(&path, "/fox/png")[0].image, truth);
    // JPEG is lossy: close, not equal.
    let j = all_frames(&path, "/ros/jpeg").remove(0);
    let (FrameImage::Rgb(a), FrameImage::Rgb(b)) = (&j.image, &truth) else {
        panic!("jpeg decoded to grey")
    };
    let mean_err: f64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .sum::<f64>()
        / a.as_raw().len() as f64;
    assert!(mean_err < 40.0, "jpeg mean error {mean_err}");
    let f = McapFile::open(&path).unwrap();
    let m = f.messages_on(&["/fox/calib"]).next().unwrap().unwrap();
    let c = decode_calibration(&m.channel, &m.data).unwrap().unwrap();
    assert_eq!(c.k[2], 6.0);
    assert_eq!(c.d.len(), 5);
}

fn write_sequence(path: &Path, n: u64, opts: McapWriteOptions) -> Vec<Frame> {
    let mut wr = McapWriter::create_with(path, opts).unwrap();
    let mut frames = Vec::new();
    for k in 0..n {
        let f = Frame::new(
            1_000 + k * 33_000_000,
            "head",
            FrameImage::Gray(GrayImage::from_fn(16, 8, |x, y| {
                image::Luma([(x * 3 + y * 5 + k as u32) as u8])
            })),
        );
        wr.write_frame("/cam/image_raw", &f, FrameCompression::Raw)
            .unwrap();
        let js = ros2::JointState {
            header: Header {
                stamp_ns: f.stamp_ns,
                frame_id: String::new(),
            },
            name: vec!["j1".into()],
            position: vec![k as f64],
            ..Default::default()
        };
        wr.write_joint_state("/joints", &js, f.stamp_ns).unwrap();
        frames.push(f);
    }
    wr.finish().unwrap();
    frames
}

#[test]
fn indexed_and_linear_reading_agree_and_topics_are_listed() {
    let dir = tmp();
    let small_chunks = McapWriteOptions {
        chunk_size: 1,
        ..Default::default()
    };
    let variants = [
        ("indexed.mcap", small_chunks, ReadMode::Indexed),
        (
            "nosummary.mcap",
            McapWriteOptions {
                summary: false,
                ..small_chunks
            },
            ReadMode::Linear,
        ),
        (
            "unchunked.mcap",
            McapWriteOptions {
                chunked: false,
                ..Default::default()
            },
            ReadMode::Linear,
        ),
        (
            "lz4.mcap",
            McapWriteOptions {
                compression: ChunkCompression::Lz4,
                ..Default::default()
            },
            ReadMode::Indexed,
        ),
    ];
    for (name, opts, mode) in variants {
        let path = dir.path().join(name);
        let written = write_sequence(&path, 5, opts);
        let f = McapFile::open(&path).unwrap();
        assert_eq!(f.mode(), mode, "{name}");
        assert_eq!(all_frames(&path, "/cam/image_raw"), written, "{name}");
        let info = f.info().unwrap();
        assert_eq!(info.topics.len(), 2, "{name}");
        let cam = info
            .topics
            .iter()
            .find(|t| t.topic == "/cam/image_raw")
            .unwrap();
        assert_eq!(cam.message_count, 5);
        assert_eq!(cam.schema_name, "sensor_msgs/msg/Image");
        assert_eq!(cam.message_encoding, "cdr");
        assert_eq!(cam.first_log_time_ns, 1_000);
        assert_eq!(cam.last_log_time_ns, 1_000 + 4 * 33_000_000);
        // Without a topic: the only image topic is chosen.
        let mut src = McapFrames::new(&f, None).unwrap();
        assert_eq!(src.topic(), "/cam/image_raw");
        assert!(src.next_frame().unwrap().is_some());
    }
}

fn expect_frames_then_error(path: &Path, topic: &str) -> (usize, String) {
    let f = match McapFile::open(path) {
        Ok(f) => f,
        Err(e) => return (0, e.to_string()),
    };
    let mut src = match McapFrames::new(&f, Some(topic)) {
        Ok(s) => s,
        Err(e) => return (0, e.to_string()),
    };
    let mut n = 0;
    loop {
        match src.next_frame() {
            Ok(Some(_)) => n += 1,
            Ok(None) => panic!("{}: no error after {n} frames", path.display()),
            Err(e) => return (n, e.to_string()),
        }
    }
}

#[test]
fn truncated_file_yields_the_complete_messages_then_says_where_it_stopped() {
    let dir = tmp();
    let path = dir.path().join("full.mcap");
    let opts = McapWriteOptions {
        chunk_size: 1,
        compression: ChunkCompression::None,
        ..Default::default()
    };
    let written = write_sequence(&path, 6, opts);
    let bytes = std::fs::read(&path).unwrap();
    // Cut inside the chunk of frame 3 (its first row is x*3 + 3, stored as it is).
    let row: Vec<u8> = (0..16u8).map(|x| x * 3 + 3).collect();
    let cut = bytes.windows(16).position(|w| w == row.as_slice()).unwrap() + 5;
    let cut_path = dir.path().join("cut.mcap");
    std::fs::write(&cut_path, &bytes[..cut]).unwrap();
    let f = McapFile::open(&cut_path).unwrap();
    assert_eq!(f.mode(), ReadMode::Linear, "no footer: no summary");
    let mut src = McapFrames::new(&f, Some("/cam/image_raw")).unwrap();
    let mut got = Vec::new();
    let err = loop {
        match src.next_frame() {
            Ok(Some(fr)) => got.push(fr),
            Ok(None) => panic!("no error"),
            Err(e) => break e,
        }
    };
    assert_eq!(got, written[..3], "every frame before the damage");
    let msg = one_line_error(&err, &cut_path, "truncated at byte");
    // Frames 0..2 and their joint states were read (the frame topic is filtered).
    assert!(msg.contains("chunk record declares"), "{msg}");
    // Cuts at many places, compressed or not, never panic.
    let zpath = dir.path().join("z.mcap");
    write_sequence(
        &zpath,
        6,
        McapWriteOptions {
            chunk_size: 1,
            ..Default::default()
        },
    );
    for b in [bytes.clone(), std::fs::read(&zpath).unwrap()] {
        for cut in (0..b.len()).step_by(5) {
            let p = dir.path().join("c.mcap");
            std::fs::write(&p, &b[..cut]).unwrap();
            if let Ok(f) = McapFile::open(&p) {
                if let Ok(mut s) = McapFrames::new(&f, Some("/cam/image_raw")) {
                    while let Ok(Some(_)) = s.next_frame() {}
                }
                let _ = f.info();
            }
        }
    }
}

#[test]
fn bad_magic() {
    let dir = tmp();
    let p = dir.path().join("notmcap.mcap");
    std::fs::write(&p, b"PK\x03\x04 definitely a zip file").unwrap();
    let e = McapFile::open(&p).err().unwrap();
    one_line_error(e, &p, "bad magic");
    let p2 = dir.path().join("short.mcap");
    std::fs::write(&p2, b"\x89MC").unwrap();
    one_line_error(McapFile::open(&p2).err().unwrap(), &p2, "bad magic");
}

#[test]
fn bad_chunk_crc() {
    let dir = tmp();
    let p = dir.path().join("crc.mcap");
    write_sequence(
        &p,
        3,
        McapWriteOptions {
            compression: ChunkCompression::None,
            ..Default::default()
        },
    );
    let mut b = std::fs::read(&p).unwrap();
    // Frame 1's pixels are (x*3 + y*5 + 1): find its first row and flip a byte in it.
    let row: Vec<u8> = (0..16u8).map(|x| x * 3 + 1).collect();
    let at = b
        .windows(16)
        .position(|w| w == row.as_slice())
        .expect("pixels stored as they are");
    b[at + 3] ^= 0xff;
    std::fs::write(&p, &b).unwrap();
    let (n, e) = expect_frames_then_error(&p, "/cam/image_raw");
    assert_eq!(n, 0, "the damaged chunk holds every frame");
    one_line_error(&e, &p, "bad CRC");
}

#[test]
fn unknown_schema_and_unsupported_encoding() {
    let dir = tmp();
    let p = dir.path().join("odd.mcap");
    let mut wr = McapWriter::create(&p).unwrap();
    let odd = SchemaSpec {
        name: "my_msgs/msg/Thing".into(),
        encoding: "ros2msg".into(),
        data: b"int32 x\n".to_vec(),
        message_encoding: "cdr".into(),
    };
    wr.write("/thing", &odd, 1, &[0, 1, 0, 0, 1, 0, 0, 0])
        .unwrap();
    let s = SchemaSpec::known(ros2::IMAGE).unwrap();
    wr.write(
        "/yuv",
        &s,
        1,
        &ros_image(1, 4, 2, "yuv422", 8, false, &[0; 16]),
    )
    .unwrap();
    wr.finish().unwrap();
    let (_, e) = expect_frames_then_error(&p, "/thing");
    one_line_error(&e, &p, "schema `my_msgs/msg/Thing`");
    let (_, e) = expect_frames_then_error(&p, "/yuv");
    one_line_error(&e, &p, "unsupported pixel encoding `yuv422`");
    let (_, e) = expect_frames_then_error(&p, "/nope");
    one_line_error(&e, &p, "no topic `/nope`");
}

#[test]
fn data_length_that_does_not_match_the_image_size() {
    let dir = tmp();
    let p = dir.path().join("len.mcap");
    let mut wr = McapWriter::create(&p).unwrap();
    let s = SchemaSpec::known(ros2::IMAGE).unwrap();
    wr.write(
        "/img",
        &s,
        1,
        &ros_image(1, 4, 3, "rgb8", 12, false, &[0; 35]),
    )
    .unwrap();
    wr.finish().unwrap();
    let (_, e) = expect_frames_then_error(&p, "/img");
    let m = one_line_error(&e, &p, "data length 35 bytes does not match 4x3 rgb8");
    assert!(m.contains("36 bytes expected"), "{m}");
}

/// Serialise a record by hand: opcode, u64 length, body.
fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![op];
    v.extend((body.len() as u64).to_le_bytes());
    v.extend(body);
    v
}

fn mcap_string(s: &str) -> Vec<u8> {
    let mut v = (s.len() as u32).to_le_bytes().to_vec();
    v.extend(s.as_bytes());
    v
}

fn crafted(records: &[Vec<u8>]) -> Vec<u8> {
    let mut f = b"\x89MCAP0\r\n".to_vec();
    let mut header = mcap_string("ros2");
    header.extend(mcap_string("crafted"));
    f.extend(record(0x01, &header));
    for r in records {
        f.extend(r);
    }
    f
}

#[test]
fn absurd_declared_lengths_are_refused_without_allocating() {
    let dir = tmp();
    // 1. A chunk that claims 1 TiB once decompressed, in a 100-byte file.
    let mut chunk = Vec::new();
    chunk.extend(0u64.to_le_bytes());
    chunk.extend(0u64.to_le_bytes());
    chunk.extend((1u64 << 40).to_le_bytes());
    chunk.extend(0u32.to_le_bytes());
    chunk.extend(mcap_string("zstd"));
    chunk.extend(8u64.to_le_bytes());
    chunk.extend([0x28, 0xb5, 0x2f, 0xfd, 0, 0, 0, 0]);
    let p = dir.path().join("bigchunk.mcap");
    std::fs::write(&p, crafted(&[record(0x06, &chunk)])).unwrap();
    let (_, e) = expect_frames_then_error(&p, "/img");
    one_line_error(&e, &p, "absurd");
    // 2. A record that declares 2^62 bytes.
    let mut f = crafted(&[]);
    f.push(0x05);
    f.extend((1u64 << 62).to_le_bytes());
    f.extend([0; 16]);
    let p = dir.path().join("bigrecord.mcap");
    std::fs::write(&p, &f).unwrap();
    let (_, e) = expect_frames_then_error(&p, "/img");
    one_line_error(&e, &p, "declares 4611686018427387904 bytes");
    // 3. An image message whose CDR byte sequence declares 4 GiB, and one that declares
    //    65535 x 65535 rgba pixels with 16 bytes of data.
    let p = dir.path().join("bigimage.mcap");
    let mut wr = McapWriter::create(&p).unwrap();
    let s = SchemaSpec::known(ros2::IMAGE).unwrap();
    let mut m = ros_image(1, 2, 2, "mono8", 2, false, &[1, 2, 3, 4]);
    let n = m.len();
    m[n - 8..n - 4].copy_from_slice(&u32::MAX.to_le_bytes());
    wr.write("/img", &s, 1, &m).unwrap();
    wr.write(
        "/img2",
        &s,
        1,
        &ros_image(1, 65535, 65535, "rgba8", 0, false, &[0; 16]),
    )
    .unwrap();
    wr.finish().unwrap();
    let (_, e) = expect_frames_then_error(&p, "/img");
    one_line_error(&e, &p, "more bytes are needed");
    let (_, e) = expect_frames_then_error(&p, "/img2");
    one_line_error(&e, &p, "does not match 65535x65535 rgba8");
}

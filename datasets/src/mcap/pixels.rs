//! Pixel encodings of recorded images → [`FrameImage`]: `mono8`/`8UC1`, `mono16`/`16UC1`
//! (the high byte is kept), `rgb8`, `bgr8`/`8UC3`, `rgba8`, `bgra8`, the four 8-bit Bayer
//! mosaics (bilinear demosaicing), and PNG/JPEG compressed images.

use super::cdr::Problem;
use image::{GrayImage, RgbImage};
use vservo_vision::FrameImage;

/// The 2x2 colour filter arrangement of a Bayer mosaic, named by its top-left 2x2 block read row
/// by row (`rggb`: R at (0,0), G at (1,0) and (0,1), B at (1,1)).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BayerPattern {
    /// R G / G B
    Rggb,
    /// B G / G R
    Bggr,
    /// G B / R G
    Gbrg,
    /// G R / B G
    Grbg,
}

impl BayerPattern {
    /// Channel (0 R, 1 G, 2 B) sampled at pixel (x, y).
    pub fn channel_at(self, x: u32, y: u32) -> usize {
        let (ox, oy) = (x % 2, y % 2);
        // Position of R in the 2x2 block; B is diagonal to it, G elsewhere.
        let (rx, ry) = match self {
            BayerPattern::Rggb => (0, 0),
            BayerPattern::Bggr => (1, 1),
            BayerPattern::Gbrg => (0, 1),
            BayerPattern::Grbg => (1, 0),
        };
        if (ox, oy) == (rx, ry) {
            0
        } else if ox != rx && oy != ry {
            2
        } else {
            1
        }
    }
}

/// Bilinear demosaicing: each missing channel is the mean of the nearest samples of that
/// channel (the 4-neighbours for G, the 2 or 4 diagonal/axial neighbours for R and B), with
/// neighbours outside the image dropped (no wrap). On an image whose channels are affine in x and
/// y the interior is reconstructed exactly (the means of symmetric neighbours of an affine
/// function are its value at the centre).
pub fn debayer(raw: &GrayImage, pattern: BayerPattern) -> RgbImage {
    let (w, h) = raw.dimensions();
    let mut out = RgbImage::new(w, h);
    let src = raw.as_raw();
    let at = |x: i64, y: i64| -> Option<u8> {
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            None
        } else {
            Some(src[(y as usize) * w as usize + x as usize])
        }
    };
    for y in 0..h {
        for x in 0..w {
            let here = pattern.channel_at(x, y);
            let mut px = [0u8; 3];
            for (c, slot) in px.iter_mut().enumerate() {
                if c == here {
                    *slot = src[(y * w + x) as usize];
                    continue;
                }
                let (mut sum, mut n) = (0u32, 0u32);
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        if dx == 0 && dy == 0 {
                            continue;
                        }
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        if nx < 0 || ny < 0 {
                            continue;
                        }
                        if pattern.channel_at(nx as u32, ny as u32) != c {
                            continue;
                        }
                        // For G only the 4-neighbours count (diagonals of a G site are G too
                        // but farther).
                        if c == 1 && dx != 0 && dy != 0 {
                            continue;
                        }
                        if let Some(v) = at(nx, ny) {
                            sum += u32::from(v);
                            n += 1;
                        }
                    }
                }
                *slot = (sum + n / 2).checked_div(n).unwrap_or(0) as u8;
            }
            out.put_pixel(x, y, image::Rgb(px));
        }
    }
    out
}

/// Bytes per pixel of a raw encoding, `None` when unsupported.
pub fn bytes_per_pixel(encoding: &str) -> Option<usize> {
    Some(match encoding {
        "mono8" | "8UC1" | "bayer_rggb8" | "bayer_bggr8" | "bayer_gbrg8" | "bayer_grbg8" => 1,
        "mono16" | "16UC1" => 2,
        "rgb8" | "bgr8" | "8UC3" => 3,
        "rgba8" | "bgra8" | "8UC4" => 4,
        _ => return None,
    })
}

/// The supported raw encodings, for error messages.
pub const SUPPORTED_RAW: &str =
    "mono8, 8UC1, mono16, 16UC1, rgb8, bgr8, 8UC3, rgba8, bgra8, 8UC4, bayer_rggb8, bayer_bggr8, bayer_gbrg8, bayer_grbg8";

/// Decode raw pixels. `step` 0 means tightly packed. The data must hold `height` rows of `step`
/// bytes (the last row may stop at `width * bytes_per_pixel`); anything else is an error naming
/// both sizes.
pub fn decode_raw(
    encoding: &str,
    width: u32,
    height: u32,
    step: u32,
    big_endian: bool,
    data: &[u8],
) -> Result<FrameImage, Problem> {
    let bpp = bytes_per_pixel(encoding).ok_or_else(|| {
        format!("unsupported pixel encoding `{encoding}` (supported: {SUPPORTED_RAW})")
    })?;
    if width == 0 || height == 0 {
        return Err(format!("image of {width}x{height} pixels is empty"));
    }
    let row = (width as u64) * bpp as u64;
    let step = if step == 0 { row } else { u64::from(step) };
    if step < row {
        return Err(format!(
            "row step {step} bytes is shorter than width {width} x {bpp} bytes"
        ));
    }
    // step (< 2^34) x height (< 2^32) can overflow u64: an overflow matches no buffer.
    let full = step.saturating_mul(u64::from(height));
    let minimal = step
        .checked_mul(u64::from(height) - 1)
        .and_then(|v| v.checked_add(row))
        .unwrap_or(u64::MAX);
    let len = data.len() as u64;
    if len != full && len != minimal {
        return Err(format!(
            "data length {len} bytes does not match {width}x{height} {encoding} (step {step}: {full} bytes expected)"
        ));
    }
    let (w, h) = (width as usize, height as usize);
    let step = step as usize;
    let rows = |f: &mut dyn FnMut(&[u8], usize)| {
        for y in 0..h {
            f(&data[y * step..y * step + w * bpp], y);
        }
    };
    let gray = |conv: &dyn Fn(&[u8]) -> u8| -> GrayImage {
        let mut buf = Vec::with_capacity(w * h);
        let mut f = |r: &[u8], _y: usize| buf.extend(r.chunks_exact(bpp).map(conv));
        rows(&mut f);
        GrayImage::from_raw(width, height, buf).unwrap_or_default()
    };
    let rgb = |order: [usize; 3]| -> RgbImage {
        let mut buf = Vec::with_capacity(w * h * 3);
        if bpp == 3 && order == [0, 1, 2] && step == w * 3 {
            // Tightly packed rgb8: one copy.
            buf.extend_from_slice(&data[..w * h * 3]);
        } else if bpp == 3 && order == [0, 1, 2] {
            let mut f = |r: &[u8], _y: usize| buf.extend_from_slice(r);
            rows(&mut f);
        } else {
            let mut f = |r: &[u8], _y: usize| {
                for p in r.chunks_exact(bpp) {
                    buf.extend_from_slice(&[p[order[0]], p[order[1]], p[order[2]]]);
                }
            };
            rows(&mut f);
        }
        RgbImage::from_raw(width, height, buf).unwrap_or_default()
    };
    Ok(match encoding {
        "mono8" | "8UC1" => {
            if step == w {
                // Tightly packed: one copy.
                let n = w * h;
                FrameImage::Gray(
                    GrayImage::from_raw(width, height, data[..n].to_vec()).unwrap_or_default(),
                )
            } else {
                FrameImage::Gray(gray(&|p| p[0]))
            }
        }
        "mono16" | "16UC1" => {
            let hi = usize::from(!big_endian);
            FrameImage::Gray(gray(&|p| p[hi]))
        }
        "rgb8" | "rgba8" => FrameImage::Rgb(rgb([0, 1, 2])),
        "bgr8" | "8UC3" | "bgra8" | "8UC4" => FrameImage::Rgb(rgb([2, 1, 0])),
        bayer => {
            let pattern = match bayer {
                "bayer_rggb8" => BayerPattern::Rggb,
                "bayer_bggr8" => BayerPattern::Bggr,
                "bayer_gbrg8" => BayerPattern::Gbrg,
                _ => BayerPattern::Grbg,
            };
            FrameImage::Rgb(debayer(&gray(&|p| p[0]), pattern))
        }
    })
}

/// Decode a PNG or JPEG image. `format` is the message's format field (`png`, `jpeg`, `jpg`,
/// or ROS image_transport's `bgr8; jpeg compressed bgr8`); the bytes' own signature must agree.
pub fn decode_compressed(format: &str, data: &[u8]) -> Result<FrameImage, Problem> {
    let f = format.to_ascii_lowercase();
    let want = if f.contains("png") {
        image::ImageFormat::Png
    } else if f.contains("jpeg") || f.contains("jpg") {
        image::ImageFormat::Jpeg
    } else {
        return Err(format!(
            "unsupported compressed format `{format}` (supported: png, jpeg)"
        ));
    };
    let img = image::load_from_memory_with_format(data, want)
        .map_err(|e| format!("{format} image of {} bytes: {e}", data.len()))?;
    Ok(match img {
        image::DynamicImage::ImageLuma8(g) => FrameImage::Gray(g),
        image::DynamicImage::ImageRgb8(c) => FrameImage::Rgb(c),
        other if other.color().has_color() => FrameImage::Rgb(other.to_rgb8()),
        other => FrameImage::Gray(other.to_luma8()),
    })
}

/// Raw encoding, row step and bytes of a frame (as written by the recorder: `mono8` or `rgb8`).
pub fn encode_raw(image: &FrameImage) -> (&'static str, u32, &[u8]) {
    match image {
        FrameImage::Gray(g) => ("mono8", g.width(), g.as_raw()),
        FrameImage::Rgb(c) => ("rgb8", 3 * c.width(), c.as_raw()),
    }
}

/// Compression of recorded frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameCompression {
    /// Raw pixels (`sensor_msgs/msg/Image`).
    #[default]
    Raw,
    /// Lossless PNG (`sensor_msgs/msg/CompressedImage`).
    Png,
    /// Lossy JPEG at the given quality (`sensor_msgs/msg/CompressedImage`).
    Jpeg,
}

/// Encode a frame as PNG or JPEG (quality 90).
pub fn encode_compressed(image: &FrameImage, kind: FrameCompression) -> Result<Vec<u8>, Problem> {
    let mut out = std::io::Cursor::new(Vec::new());
    let format = match kind {
        FrameCompression::Png => image::ImageFormat::Png,
        FrameCompression::Jpeg => image::ImageFormat::Jpeg,
        FrameCompression::Raw => return Err("raw frames are not compressed".into()),
    };
    let r = match (image, kind) {
        (FrameImage::Gray(g), FrameCompression::Jpeg) => {
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90).encode_image(g)
        }
        (FrameImage::Rgb(c), FrameCompression::Jpeg) => {
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90).encode_image(c)
        }
        (FrameImage::Gray(g), _) => g.write_to(&mut out, format),
        (FrameImage::Rgb(c), _) => c.write_to(&mut out, format),
    };
    r.map_err(|e| format!("cannot encode a frame as {kind:?}: {e}"))?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn affine_rgb(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([
                (10 + 3 * x + 2 * y) as u8,
                (200 - 2 * x + y) as u8,
                (50 + x + 4 * y) as u8,
            ])
        })
    }

    #[test]
    fn debayer_reconstructs_affine_images_in_the_interior() {
        let truth = affine_rgb(24, 20);
        for pattern in [
            BayerPattern::Rggb,
            BayerPattern::Bggr,
            BayerPattern::Gbrg,
            BayerPattern::Grbg,
        ] {
            // Mosaic by brute force from the definition of the pattern.
            let raw = GrayImage::from_fn(24, 20, |x, y| {
                image::Luma([truth.get_pixel(x, y)[pattern.channel_at(x, y)]])
            });
            let rgb = debayer(&raw, pattern);
            for y in 1..19 {
                for x in 1..23 {
                    assert_eq!(
                        rgb.get_pixel(x, y),
                        truth.get_pixel(x, y),
                        "{pattern:?} ({x},{y})"
                    );
                }
            }
        }
    }

    #[test]
    fn bayer_patterns_match_their_names() {
        let name = |p: BayerPattern| {
            let c = |x, y| ['r', 'g', 'b'][p.channel_at(x, y)];
            [c(0, 0), c(1, 0), c(0, 1), c(1, 1)]
                .iter()
                .collect::<String>()
        };
        assert_eq!(name(BayerPattern::Rggb), "rggb");
        assert_eq!(name(BayerPattern::Bggr), "bggr");
        assert_eq!(name(BayerPattern::Gbrg), "gbrg");
        assert_eq!(name(BayerPattern::Grbg), "grbg");
    }

    #[test]
    fn channel_orders_and_padding() {
        // 2x1 bgra8 with step 12 (4 bytes of padding).
        let data = [1, 2, 3, 255, 4, 5, 6, 255, 0, 0, 0, 0];
        let FrameImage::Rgb(c) = decode_raw("bgra8", 2, 1, 12, false, &data).unwrap() else {
            panic!("expected rgb")
        };
        assert_eq!(c.as_raw(), &[3, 2, 1, 6, 5, 4]);
        // mono16 little and big endian keep the high byte.
        let FrameImage::Gray(g) =
            decode_raw("mono16", 2, 1, 4, false, &[0x34, 0x12, 0xff, 0xab]).unwrap()
        else {
            panic!()
        };
        assert_eq!(g.as_raw(), &[0x12, 0xab]);
        let FrameImage::Gray(g) =
            decode_raw("mono16", 2, 1, 4, true, &[0x12, 0x34, 0xab, 0xff]).unwrap()
        else {
            panic!()
        };
        assert_eq!(g.as_raw(), &[0x12, 0xab]);
    }

    #[test]
    fn wrong_sizes_and_encodings_are_errors() {
        let e = decode_raw("rgb8", 4, 4, 12, false, &[0; 47]).unwrap_err();
        assert!(e.contains("47") && e.contains("48"), "{e}");
        assert!(decode_raw("rgb8", 4, 4, 11, false, &[0; 44]).is_err());
        assert!(decode_raw("yuv422", 4, 4, 8, false, &[0; 32])
            .unwrap_err()
            .contains("unsupported pixel encoding `yuv422`"));
        assert!(decode_raw("mono8", 0, 4, 0, false, &[]).is_err());
        // u32::MAX x u32::MAX: the size is computed in u64 and compared, nothing allocated.
        assert!(decode_raw("rgba8", u32::MAX, u32::MAX, 0, false, &[0; 16]).is_err());
    }

    #[test]
    fn png_round_trip_is_exact() {
        let img = FrameImage::Rgb(affine_rgb(16, 8));
        let png = encode_compressed(&img, FrameCompression::Png).unwrap();
        assert_eq!(decode_compressed("png", &png).unwrap(), img);
        assert!(decode_compressed("jpeg", &png).is_err());
        assert!(decode_compressed("webp", &png)
            .unwrap_err()
            .contains("unsupported"));
    }
}

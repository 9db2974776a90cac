//! GenICam pixel formats (PFNC names and codes) → [`FrameImage`].
//!
//! The conversion reuses the recorded-image decoder of [`crate::mcap::pixels`]: `Mono16` keeps
//! the high byte (a right shift by 8 bits; a 12-bit sensor packed in 16-bit words therefore
//! loses its 4 lowest bits, and one whose data sit in the low 12 bits looks 16x darker), the
//! four 8-bit Bayer mosaics are demosaiced bilinearly by [`crate::mcap::debayer`], `RGB8` and
//! `BGR8` become RGB.

use crate::error::{DatasetsError, Result};
use crate::mcap::pixels::decode_raw;
use vservo_vision::FrameImage;

/// The pixel formats a live camera can deliver to the pipeline, for error messages.
pub const SUPPORTED_PIXEL_FORMATS: &str =
    "Mono8, Mono16, BayerRG8, BayerBG8, BayerGB8, BayerGR8, RGB8, BGR8";

/// PFNC code → name of the supported formats (and of a few common unsupported ones, so errors
/// can name them).
const PFNC: &[(u32, &str)] = &[
    (0x0108_0001, "Mono8"),
    (0x0110_0007, "Mono16"),
    (0x0108_0008, "BayerGR8"),
    (0x0108_0009, "BayerRG8"),
    (0x0108_000A, "BayerGB8"),
    (0x0108_000B, "BayerBG8"),
    (0x0218_0014, "RGB8"),
    (0x0218_0015, "BGR8"),
    (0x0110_0005, "Mono12"),
    (0x010C_0006, "Mono12Packed"),
    (0x0110_0003, "Mono10"),
    (0x0210_001F, "YUV422_8_UYVY"),
    (0x0210_0032, "YUV422_8"),
];

/// The PFNC name of a pixel-format code (`0x01080001` → `Mono8`), `None` when unknown here.
pub fn pfnc_name(code: u32) -> Option<&'static str> {
    PFNC.iter().find(|(c, _)| *c == code).map(|(_, n)| *n)
}

/// The recorded-image encoding that decodes a GenICam pixel format, `None` when the pipeline
/// cannot handle it.
pub fn encoding_of(genicam: &str) -> Option<&'static str> {
    Some(match genicam {
        "Mono8" => "mono8",
        "Mono16" => "mono16",
        "BayerRG8" => "bayer_rggb8",
        "BayerBG8" => "bayer_bggr8",
        "BayerGB8" => "bayer_gbrg8",
        "BayerGR8" => "bayer_grbg8",
        "RGB8" | "RGB8Packed" => "rgb8",
        "BGR8" | "BGR8Packed" => "bgr8",
        _ => return None,
    })
}

/// Bytes per pixel of a supported GenICam format.
pub fn bytes_per_pixel(genicam: &str) -> Option<usize> {
    encoding_of(genicam).and_then(crate::mcap::pixels::bytes_per_pixel)
}

/// The error of a format the pipeline cannot handle: names the camera and the format.
pub fn unsupported(camera: &str, format: &str) -> DatasetsError {
    DatasetsError::Live {
        camera: camera.into(),
        problem: format!(
            "pixel format `{format}` is not supported (supported: {SUPPORTED_PIXEL_FORMATS})"
        ),
    }
}

/// Convert one camera buffer of `format` (GenICam name) to a frame image. `row_step` is the
/// bytes from one row to the next (0: tightly packed); GigE Vision and USB3 Vision are little
/// endian, so `Mono16` is read little endian.
pub fn convert(
    camera: &str,
    format: &str,
    width: u32,
    height: u32,
    row_step: u32,
    data: &[u8],
) -> Result<FrameImage> {
    let encoding = encoding_of(format).ok_or_else(|| unsupported(camera, format))?;
    decode_raw(encoding, width, height, row_step, false, data).map_err(|p| DatasetsError::Live {
        camera: camera.into(),
        problem: format!("{format} buffer: {p}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap::BayerPattern;

    #[test]
    fn mono_formats() {
        let FrameImage::Gray(g) = convert("c", "Mono8", 3, 2, 0, &[1, 2, 3, 4, 5, 6]).unwrap()
        else {
            panic!("gray expected")
        };
        assert_eq!(g.as_raw(), &[1, 2, 3, 4, 5, 6]);
        // Mono16 little endian: the high byte is the value shifted right by 8.
        let words: [u16; 2] = [0x1234, 0xabcd];
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        let FrameImage::Gray(g) = convert("c", "Mono16", 2, 1, 0, &bytes).unwrap() else {
            panic!("gray expected")
        };
        assert_eq!(
            g.as_raw(),
            &[(0x1234u16 >> 8) as u8, (0xabcdu16 >> 8) as u8]
        );
        // Row padding of 2 bytes.
        let FrameImage::Gray(g) =
            convert("c", "Mono8", 2, 2, 4, &[1, 2, 0, 0, 3, 4, 0, 0]).unwrap()
        else {
            panic!("gray expected")
        };
        assert_eq!(g.as_raw(), &[1, 2, 3, 4]);
    }

    #[test]
    fn colour_formats() {
        let FrameImage::Rgb(c) = convert("c", "BGR8", 1, 1, 0, &[1, 2, 3]).unwrap() else {
            panic!("rgb expected")
        };
        assert_eq!(c.as_raw(), &[3, 2, 1]);
        let FrameImage::Rgb(c) = convert("c", "RGB8", 1, 1, 0, &[1, 2, 3]).unwrap() else {
            panic!("rgb expected")
        };
        assert_eq!(c.as_raw(), &[1, 2, 3]);
        // Bayer names map onto the patterns of the same name: a uniform colour mosaicked with
        // the pattern comes back as that colour everywhere (brute force from channel_at).
        for (name, pattern) in [
            ("BayerRG8", BayerPattern::Rggb),
            ("BayerBG8", BayerPattern::Bggr),
            ("BayerGB8", BayerPattern::Gbrg),
            ("BayerGR8", BayerPattern::Grbg),
        ] {
            let colour = [200u8, 100, 30];
            let raw: Vec<u8> = (0..6 * 4)
                .map(|i| colour[pattern.channel_at(i % 6, i / 6)])
                .collect();
            let FrameImage::Rgb(c) = convert("c", name, 6, 4, 0, &raw).unwrap() else {
                panic!("rgb expected")
            };
            assert!(c.pixels().all(|p| p.0 == colour), "{name}");
        }
    }

    #[test]
    fn unsupported_formats_name_camera_and_format() {
        let e = convert("Aravis-Fake-X", "Mono12Packed", 4, 4, 0, &[0; 24])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("Aravis-Fake-X") && e.contains("`Mono12Packed`") && e.contains("Mono8"),
            "{e}"
        );
        assert!(!e.contains('\n'));
        let e = convert("cam", "Mono8", 4, 4, 0, &[0; 15])
            .unwrap_err()
            .to_string();
        assert!(e.contains("cam") && e.contains("15"), "{e}");
    }

    #[test]
    fn pfnc_codes() {
        assert_eq!(pfnc_name(0x0108_0001), Some("Mono8"));
        assert_eq!(pfnc_name(0x0218_0014), Some("RGB8"));
        assert_eq!(pfnc_name(0xdead_beef), None);
        for (_, n) in PFNC {
            if let Some(bpp) = bytes_per_pixel(n) {
                assert!(bpp == 1 || bpp == 2 || bpp == 3, "{n}");
            }
        }
    }
}

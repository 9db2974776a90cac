//! AprilTag detection (the AprilTag 3 C library through the `apriltag` crate) and the bit images
//! of the tags of every family the library has.
//!
//! Pixel convention: the library samples pixel `(x, y)` over `[x, x+1] × [y, y+1]` (centre at
//! `x + ½`: the quad fit adds ½ to the midpoints between pixel indices, the edge refinement reads
//! pixel `floor(x)`, and releases from 3.4.3 on state this convention for every decimation);
//! calib puts pixel centres at integer coordinates, so every corner (and the centre) the library
//! returns is shifted by `−½` in both axes here, once, and nowhere else (calibration targets,
//! `detect-tags`, the `track --mcap` tag tracker all read [`TagDetection`]). Checked in
//! `tests/calib_targets.rs` on rendered tags (integer centres by construction) and on ViSP's
//! `AprilTag.pgm`, whose `ground_truth_detection.txt` holds the library's raw corners (ViSP copies
//! them into `vpImagePoint` unchanged), so it is ½ px off ours in both axes.
//! Corner order is the library's: counter-clockwise in the image from the bottom-left corner of
//! the printed tag (see [`crate::opencv::LIBRARY_CORNER_TO_PRINTED`]).

use crate::error::{CalibError, Result};
use crate::geometry::ImagePoint;
use crate::opencv::target::GrayView;
pub use crate::tag_family::TagFamily;

/// The library's family of a [`TagFamily`].
fn library_family(family: TagFamily) -> apriltag::Family {
    match family {
        TagFamily::Tag16h5 => apriltag::Family::tag_16h5(),
        TagFamily::Tag25h9 => apriltag::Family::tag_25h9(),
        TagFamily::Tag36h11 => apriltag::Family::tag_36h11(),
        TagFamily::TagCircle21h7 => apriltag::Family::tag_circle_21h7(),
        TagFamily::TagCircle49h12 => apriltag::Family::tag_circle_49h12(),
        TagFamily::TagCustom48h12 => apriltag::Family::tag_custom_48h12(),
        TagFamily::TagStandard41h12 => apriltag::Family::tag_standard_41h12(),
        TagFamily::TagStandard52h13 => apriltag::Family::tag_standard_52h13(),
    }
}

/// One tag found in an image.
#[derive(Debug, Clone, PartialEq)]
pub struct TagDetection {
    /// Tag id in its family.
    pub id: u32,
    /// Corners in the library's order, pixel centres at integer coordinates.
    pub corners: [ImagePoint; 4],
    /// Centre (image of the tag centre through the homography).
    pub centre: ImagePoint,
    /// Number of corrected bit errors.
    pub hamming: u32,
    /// The library's decision margin (higher is more confident).
    pub decision_margin: f32,
}

/// An AprilTag detector for one family (building it makes the family's decode table, which for
/// the big families takes a while and some memory: keep it for many images).
pub struct TagDetector {
    family: TagFamily,
    detector: apriltag::Detector,
    min_margin: f32,
}

/// Default smallest decision margin of a kept detection: on rendered noise (σ = 1 grey level) the
/// library decodes quads of flat regions with margins up to about 6 (1-2 corrected bits), the
/// tags of ViSP-images' AprilTag pictures have margins of 74 to 227.
pub const DEFAULT_MIN_DECISION_MARGIN: f32 = 20.0;

// SAFETY: the library's detector is plain heap memory with no thread affinity (no thread-local
// state; its worker pool has no threads of its own with one thread, which `new` sets), so it may
// move to another thread; it is not `Sync` (detection mutates it), and `&mut self` keeps one user.
unsafe impl Send for TagDetector {}

impl TagDetector {
    /// A detector correcting up to 2 bit errors, one thread, full resolution, dropping
    /// detections below [`DEFAULT_MIN_DECISION_MARGIN`].
    pub fn new(family: TagFamily) -> Result<Self> {
        let bits = match family {
            // The library's own defaults for its big families (the decode table grows fast).
            TagFamily::TagCircle49h12 | TagFamily::TagCustom48h12 | TagFamily::TagStandard52h13 => {
                1
            }
            _ => 2,
        };
        let mut detector = apriltag::Detector::builder()
            .add_family_bits(library_family(family), bits)
            .build()
            .map_err(|e| CalibError::InvalidInput {
                what: format!("AprilTag detector for {}", family.name()),
                problem: e.to_string(),
            })?;
        detector.set_thread_number(1);
        detector.set_decimation(1.0);
        Ok(TagDetector {
            family,
            detector,
            min_margin: DEFAULT_MIN_DECISION_MARGIN,
        })
    }

    /// The family.
    pub fn family(&self) -> TagFamily {
        self.family
    }

    /// Quad decimation (≥ 1; 2 halves the resolution of the quad search, the decoding stays at
    /// full resolution).
    pub fn set_decimate(&mut self, decimate: f32) -> Result<()> {
        if !(decimate.is_finite() && decimate >= 1.0) {
            return Err(CalibError::InvalidInput {
                what: "AprilTag decimation".into(),
                problem: format!("{decimate} must be >= 1"),
            });
        }
        self.detector.set_decimation(decimate);
        Ok(())
    }

    /// Smallest decision margin of a kept detection (0 keeps everything the library returns).
    pub fn set_min_decision_margin(&mut self, margin: f32) -> Result<()> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(CalibError::InvalidInput {
                what: "AprilTag decision margin".into(),
                problem: format!("{margin} must be >= 0"),
            });
        }
        self.min_margin = margin;
        Ok(())
    }

    /// The tags in one grey image.
    pub fn detect(&mut self, view: &GrayView<'_>) -> Result<Vec<TagDetection>> {
        let (w, h) = (view.width_px as usize, view.height_px as usize);
        let mut img =
            apriltag::Image::zeros_with_alignment(w, h, apriltag::image_buf::DEFAULT_ALIGNMENT_U8)
                .map_err(|e| CalibError::InvalidInput {
                    what: "AprilTag image".into(),
                    problem: e.to_string(),
                })?;
        let stride = img.stride();
        {
            let buf = img.as_slice_mut();
            for (row, src) in view.pixels.chunks_exact(w).enumerate().take(h) {
                if let Some(dst) = buf.get_mut(row * stride..row * stride + w) {
                    dst.copy_from_slice(src);
                }
            }
        }
        let shift = |p: [f64; 2]| ImagePoint::new(p[0] - 0.5, p[1] - 0.5);
        Ok(self
            .detector
            .detect(&img)
            .iter()
            .filter(|d| d.decision_margin() >= self.min_margin)
            .filter_map(|d| {
                let c = d.corners();
                let corners = [shift(c[0]), shift(c[1]), shift(c[2]), shift(c[3])];
                if !corners.iter().all(|p| p.is_finite()) {
                    return None;
                }
                Some(TagDetection {
                    id: u32::try_from(d.id()).ok()?,
                    corners,
                    centre: shift(d.center()),
                    hamming: u32::try_from(d.hamming()).unwrap_or(u32::MAX),
                    decision_margin: d.decision_margin(),
                })
            })
            .collect())
    }
}

/// The bit image of a tag as the library draws it (`apriltag_to_image`).
#[derive(Debug, Clone, PartialEq)]
pub struct TagBitImage {
    /// Width of the bit image in cells.
    pub total_width: u32,
    /// Width of the black border square in cells (the tag size is its edge).
    pub width_at_border: u32,
    /// `total_width²` cells row-major, `true` = white.
    pub white: Vec<bool>,
}

/// The bit image of tag `id` of a family.
pub fn tag_bit_image(family: TagFamily, id: u32) -> Result<TagBitImage> {
    if id >= family.code_count() {
        return Err(CalibError::InvalidInput {
            what: format!("tag id {id}"),
            problem: format!("{} has ids 0..{}", family.name(), family.code_count()),
        });
    }
    use apriltag_sys as sys;
    // SAFETY: the family is created and destroyed here and not shared; apriltag_to_image reads
    // the family and returns a new image that is copied and destroyed before returning.
    unsafe {
        let (create, destroy): (
            unsafe extern "C" fn() -> *mut sys::apriltag_family_t,
            unsafe extern "C" fn(*mut sys::apriltag_family_t),
        ) = match family {
            TagFamily::Tag16h5 => (sys::tag16h5_create, sys::tag16h5_destroy),
            TagFamily::Tag25h9 => (sys::tag25h9_create, sys::tag25h9_destroy),
            TagFamily::Tag36h11 => (sys::tag36h11_create, sys::tag36h11_destroy),
            TagFamily::TagCircle21h7 => (sys::tagCircle21h7_create, sys::tagCircle21h7_destroy),
            TagFamily::TagCircle49h12 => (sys::tagCircle49h12_create, sys::tagCircle49h12_destroy),
            TagFamily::TagCustom48h12 => (sys::tagCustom48h12_create, sys::tagCustom48h12_destroy),
            TagFamily::TagStandard41h12 => {
                (sys::tagStandard41h12_create, sys::tagStandard41h12_destroy)
            }
            TagFamily::TagStandard52h13 => {
                (sys::tagStandard52h13_create, sys::tagStandard52h13_destroy)
            }
        };
        let fam = create();
        if fam.is_null() {
            return Err(CalibError::InvalidInput {
                what: family.name().into(),
                problem: "the library could not create the family".into(),
            });
        }
        let ncodes = (*fam).ncodes;
        let width_at_border = (*fam).width_at_border;
        let total_width = (*fam).total_width;
        if id >= ncodes || width_at_border <= 0 || total_width <= 0 {
            destroy(fam);
            return Err(CalibError::InvalidInput {
                what: format!("tag id {id}"),
                problem: format!("{} has {ncodes} codes in this library", family.name()),
            });
        }
        let im = sys::apriltag_to_image(fam, id as i32);
        destroy(fam);
        if im.is_null() {
            return Err(CalibError::InvalidInput {
                what: format!("tag id {id}"),
                problem: "the library drew no image".into(),
            });
        }
        let (w, h, stride) = ((*im).width, (*im).height, (*im).stride);
        let mut white = Vec::with_capacity((w * h).max(0) as usize);
        for y in 0..h {
            for x in 0..w {
                white.push(*(*im).buf.add((y * stride + x) as usize) > 127);
            }
        }
        sys::image_u8_destroy(im);
        Ok(TagBitImage {
            total_width: w as u32,
            width_at_border: width_at_border as u32,
            white,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn families_parse_and_have_bit_images() {
        for f in TagFamily::ALL {
            assert_eq!(f.name().parse::<TagFamily>().unwrap(), f);
            let b = tag_bit_image(f, 0).unwrap();
            assert_eq!(b.white.len(), (b.total_width * b.total_width) as usize);
            assert!(b.width_at_border <= b.total_width);
            // The last id exists, the next one does not.
            assert!(tag_bit_image(f, f.code_count() - 1).is_ok());
            assert!(tag_bit_image(f, f.code_count()).is_err());
        }
        assert!("tag36h10".parse::<TagFamily>().is_err());
        // tag36h11: 10x10 with a white outer ring and a black ring inside it.
        let b = tag_bit_image(TagFamily::Tag36h11, 0).unwrap();
        assert_eq!((b.total_width, b.width_at_border), (10, 8));
        assert!(b.white[0] && !b.white[11] && !b.white[18]);
    }
}

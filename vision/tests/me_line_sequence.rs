//! The moving-edge line tracker on ViSP's real `line/` sequence (visp-images-data, GPL-2, read
//! at test time): initialised from two points on the edge in the first frame, never lost, and
//! the fitted line lies on a strong grey-level edge along its whole visible length.

use std::path::Path;

use image::GrayImage;
use vservo_calib::ImagePoint;
use vservo_vision::{MeLineTracker, MeParams, PixelLine, Tracked};

const LINE_DIR: &str = "/usr/share/visp-images-data/ViSP-images/line";

/// The parameters used on `line/` (also by the bench and the CLI test).
fn line_params() -> MeParams {
    MeParams {
        sample_step_px: 5.0,
        range_px: 15,
        ..MeParams::default()
    }
}

/// The ViSP-equivalent parameters of ViSP 3.5's `line/` example (range 15 px, sample step 10 px,
/// mask 5, threshold 15000 = a 7.5 grey-level step, 3 extremity sites per frame, re-sampling
/// below 0.9 of the expected sites, lost below 3 sites; derived in `MeParams::visp_line_example`),
/// initialised from the example's two points.
fn visp_params() -> MeParams {
    MeParams::visp_line_example()
}

fn frames() -> Vec<GrayImage> {
    let dir = Path::new(LINE_DIR);
    assert!(
        dir.is_dir(),
        "{LINE_DIR} is missing: install Debian's visp-images-data (apt-get install visp-images-data)"
    );
    (1..=33)
        .map(|k| {
            let p = dir.join(format!("image.{k:04}.pgm"));
            image::open(&p)
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
                .to_luma8()
        })
        .collect()
}

/// Mean grey level of a 3x3 neighbourhood at the nearest pixel.
fn mean3(img: &GrayImage, u: f64, v: f64) -> f64 {
    let (u, v) = (u.round() as i64, v.round() as i64);
    let mut s = 0.0;
    for dv in -1..=1 {
        for du in -1..=1 {
            s += f64::from(img.get_pixel((u + du) as u32, (v + dv) as u32)[0]);
        }
    }
    s / 9.0
}

/// Contrast across the line at every pixel of its visible length (the line clipped to the
/// image with an 8 px margin): grey level 4 px on the side of the normal minus 4 px on the
/// other side. Returns (min |contrast|, fraction of points below `strong`, visible length).
fn contrast_along(img: &GrayImage, line: &PixelLine, strong: f64) -> (f64, f64, f64) {
    let (w, h) = img.dimensions();
    let Some((a, b)) = line.clip_to_image(w, h, 8.0) else {
        return (0.0, 1.0, 0.0);
    };
    let len = a.distance_px(&b);
    let n = len.floor() as usize;
    let [na, nb] = line.normal();
    let (mut min_c, mut weak) = (f64::INFINITY, 0usize);
    for i in 0..=n {
        let t = i as f64 / n.max(1) as f64;
        let p = ImagePoint::new(
            a.u_px + t * (b.u_px - a.u_px),
            a.v_px + t * (b.v_px - a.v_px),
        );
        let c = (mean3(img, p.u_px + 4.0 * na, p.v_px + 4.0 * nb)
            - mean3(img, p.u_px - 4.0 * na, p.v_px - 4.0 * nb))
        .abs();
        min_c = min_c.min(c);
        if c < strong {
            weak += 1;
        }
    }
    (min_c, weak as f64 / (n + 1) as f64, len)
}

#[test]
fn tracks_the_edge_through_every_frame_of_visp_line() {
    track_and_check(
        line_params(),
        ImagePoint::new(161.0, 60.0),
        ImagePoint::new(275.0, 200.0),
        0,
    );
}

/// The same with ViSP's parameters and ViSP's two initial points (a 33 px segment): the segment
/// grows by at most 3 sites per end and frame, so from the sixth frame on it must cover most of
/// the visible edge.
#[test]
fn tracks_the_edge_of_visp_line_with_the_visp_parameters() {
    track_and_check(
        visp_params(),
        ImagePoint::new(191.0, 96.0),
        ImagePoint::new(211.0, 122.0),
        5,
    );
}

/// Track all frames: every frame tracked, on a strong edge, and after the first `warmup` frames
/// the tracked segment covers more than half of the visible length.
fn track_and_check(params: MeParams, p1: ImagePoint, p2: ImagePoint, warmup: usize) {
    let frames = frames();
    let mut tracker = MeLineTracker::new(params).unwrap();
    let mut worst_min = f64::INFINITY;
    for (k, img) in frames.iter().enumerate() {
        let m = if k == 0 {
            tracker.init_gray(img, p1, p2).unwrap()
        } else {
            tracker.track_gray(img).unwrap()
        };
        let Tracked::Tracked(m) = m else {
            panic!("frame {}: lost: {m:?}", k + 1);
        };
        let (min_c, weak, len) = contrast_along(img, &m.line, 60.0);
        eprintln!(
            "frame {:2}: sites {:3} tracked {:6.1} px visible {:6.1} px scale {:.2} px min contrast {:5.1} weak {:.3}",
            k + 1,
            m.sites,
            m.length_px(),
            len,
            m.scale_px,
            min_c,
            weak
        );
        worst_min = worst_min.min(min_c);
        assert!(len > 20.0, "frame {}: the line leaves the image", k + 1);
        // Strong (> 60 grey levels between the two sides) along the whole visible length.
        assert!(
            min_c > 60.0,
            "frame {}: weak edge ({min_c:.1}) on the fitted line",
            k + 1
        );
        // The tracked segment covers most of the visible length.
        assert!(
            k < warmup || m.length_px() > 0.5 * len,
            "frame {}: tracked {:.1} of {len:.1} px",
            k + 1,
            m.length_px()
        );
    }
    eprintln!("worst min contrast {worst_min:.1}");
}

//! Real images: ViSP's `mire-2` sequence (Debian package `visp-images-data`, GPL-2, read at test
//! time only). The four small white dots are tracked through all 500 frames from seeds in frame 1.

use std::path::PathBuf;

use vservo_calib::ImagePoint;
use vservo_vision::{BlobParams, BlobTracker, Frame, FrameImage, Tracked};

const DIR: &str = "/usr/share/visp-images-data/ViSP-images/mire-2";

/// The four dots in image.0001.pgm (binary centroids of the > 150 components, rounded).
const SEEDS: [(f64, f64); 4] = [(215.0, 167.0), (85.0, 179.0), (242.0, 248.0), (93.0, 266.0)];

fn load(i: usize) -> Frame {
    let path = PathBuf::from(DIR).join(format!("image.{i:04}.pgm"));
    if !path.exists() {
        panic!("{} is missing: install the Debian package visp-images-data (apt-get install visp-images-data)", path.display());
    }
    let img = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma8();
    Frame::new(i as u64 * 40_000_000, "mire-2", FrameImage::Gray(img))
}

#[test]
fn four_white_dots_tracked_through_500_frames() {
    let mut tracker = BlobTracker::new(BlobParams::white_dots()).unwrap();
    let seeds: Vec<ImagePoint> = SEEDS.iter().map(|&(u, v)| ImagePoint::new(u, v)).collect();
    let first = tracker.init_from_seeds(&load(1), &seeds).unwrap();
    let mut prev: Vec<ImagePoint> = first
        .iter()
        .enumerate()
        .map(|(k, t)| {
            t.tracked()
                .unwrap_or_else(|| panic!("dot {k} not found in frame 1: {t:?}"))
                .centroid
        })
        .collect();
    for (k, p) in prev.iter().enumerate() {
        assert!(p.distance_px(&seeds[k]) < 2.0, "dot {k} at {p:?}");
    }
    let mut max_jump = 0.0f64;
    let mut min_sep = f64::INFINITY;
    let mut max_dev = 0.0f64;
    let (mut area_min, mut area_max) = (f64::INFINITY, 0.0f64);
    for i in 2..=500 {
        let res = tracker.track(&load(i)).unwrap();
        assert_eq!(res.len(), 4);
        let now: Vec<ImagePoint> = res
            .iter()
            .enumerate()
            .map(|(k, t)| match t {
                Tracked::Tracked(b) => {
                    area_min = area_min.min(b.area_px);
                    area_max = area_max.max(b.area_px);
                    b.centroid
                }
                Tracked::Lost { reason } => panic!("dot {k} lost in frame {i}: {reason}"),
            })
            .collect();
        // Deviation of each dot's displacement from the mean displacement of the four: the target
        // is rigid and nearly fronto-parallel, so a wrong association shows up here.
        let (mdu, mdv) = (0..4).fold((0.0, 0.0), |(a, b), k| {
            (
                a + (now[k].u_px - prev[k].u_px) / 4.0,
                b + (now[k].v_px - prev[k].v_px) / 4.0,
            )
        });
        for k in 0..4 {
            let dev = (now[k].u_px - prev[k].u_px - mdu).hypot(now[k].v_px - prev[k].v_px - mdv);
            max_dev = max_dev.max(dev);
            max_jump = max_jump.max(now[k].distance_px(&prev[k]));
            for j in (k + 1)..4 {
                min_sep = min_sep.min(now[k].distance_px(&now[j]));
            }
        }
        prev = now;
    }
    println!(
        "mire-2: max frame-to-frame jump {max_jump:.2} px, max deviation from the common motion \
         {max_dev:.2} px, min dot separation {min_sep:.1} px, areas {area_min}..{area_max} px"
    );
    // The sequence moves fast (up to ~15 px between frames 200 and 201), but the four dots move
    // together: no dot's displacement departs from the mean one by more than a few pixels.
    assert!(max_jump < 20.0, "max jump {max_jump} px");
    assert!(
        max_dev < 8.0,
        "a dot departs from the common motion by {max_dev} px"
    );
    assert!(
        min_sep > 30.0,
        "dots collapsed: min separation {min_sep} px"
    );
    // Final positions seen in image.0500.pgm (binary centroids), same dot order as the seeds.
    let expect = [(219.7, 51.3), (107.3, 76.4), (237.4, 108.6), (109.8, 136.8)];
    for (k, &(u, v)) in expect.iter().enumerate() {
        let d = prev[k].distance_px(&ImagePoint::new(u, v));
        assert!(
            d < 1.5,
            "dot {k} ends at {:?}, expected ({u}, {v})",
            prev[k]
        );
    }
}

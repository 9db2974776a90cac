//! Moving-edge rod features on the rendered rod scene of section V (2592x2048, f = 3125 px,
//! noise sigma = 2 grey levels): automatic Hough initialisation on the first frame, then
//! tracking over a motion sequence; edges, vanishing point and contour points against the
//! exact ground truth of `vservo_datasets::rod_truth`.

use vservo_calib::ImagePoint;
use vservo_datasets::{
    render, rod_cam_from_world, rod_camera, rod_scene, rod_sequence_pose, rod_truth, FramePoses,
    RenderOptions, RodTruth, ROD_FRAME,
};
use vservo_vision::{Frame, FrameImage, MeLine, PixelLine, RodParams, RodTracker, Tracked};

const FRAMES: usize = 8;

fn frame(k: usize) -> (Frame, RodTruth) {
    let cam = rod_camera().unwrap();
    let pose = rod_sequence_pose(k);
    let mut poses = FramePoses::new();
    poses.insert(ROD_FRAME.into(), pose);
    let opts = RenderOptions {
        supersample: 4,
        noise_sigma_grey: 2.0,
        seed: 100 + k as u64,
        ..RenderOptions::default()
    };
    let out = render(&rod_scene(), &poses, &cam, &rod_cam_from_world(), &opts).unwrap();
    let gray = image::DynamicImage::ImageRgb8(out.image).to_luma8();
    let truth = rod_truth(&cam, &rod_cam_from_world(), &pose).unwrap();
    (
        Frame::new(k as u64, "rod_cam", FrameImage::Gray(gray)),
        truth,
    )
}

/// (angle error deg, largest distance of the tracked segment's ends to the truth line px).
fn line_error(m: &MeLine, truth: &PixelLine) -> (f64, f64) {
    let d = m
        .extremities
        .iter()
        .map(|p| truth.signed_distance_px(p).abs())
        .fold(0.0, f64::max);
    (m.line.angle_to_rad(truth).to_degrees(), d)
}

#[test]
fn rod_features_match_the_ground_truth_over_a_motion_sequence() {
    let cam = rod_camera().unwrap();
    let pp = ImagePoint::new(cam.cx_px, cam.cy_px);
    let mut tracker = RodTracker::new(RodParams::default()).unwrap();
    let (mut worst_deg, mut worst_px, mut worst_vp, mut worst_cp) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for k in 0..FRAMES {
        let (f, truth) = frame(k);
        let r = if k == 0 {
            tracker.init_auto(&f).unwrap()
        } else {
            tracker.track(&f).unwrap()
        };
        let Tracked::Tracked(rod) = r else {
            panic!("frame {k}: lost: {r:?}");
        };
        // Match tracked edges to the truth edges (the order of the Hough lines is arbitrary).
        let swap = rod.edges[0]
            .line
            .signed_distance_px(&truth.contour_points[1])
            .abs()
            < rod.edges[0]
                .line
                .signed_distance_px(&truth.contour_points[0])
                .abs();
        let order = if swap { [1, 0] } else { [0, 1] };
        for (i, m) in rod.edges.iter().enumerate() {
            let (deg, px) = line_error(m, &truth.edges[order[i]]);
            eprintln!(
                "frame {k} edge {i}: {deg:.4} deg {px:.3} px, {} sites, {:.0} px long",
                m.sites,
                m.length_px()
            );
            worst_deg = worst_deg.max(deg);
            worst_px = worst_px.max(px);
            assert!(
                deg < 0.05 && px < 0.3,
                "frame {k} edge {i}: {deg} deg, {px} px"
            );
        }
        let vp_truth = truth.vanishing.unwrap();
        let vp = rod.vanishing.point.expect("finite vanishing point");
        let rel = vp.distance_px(&vp_truth) / vp_truth.distance_px(&pp);
        worst_vp = worst_vp.max(rel);
        for i in 0..2 {
            let e = rod.contour_points[i].distance_px(&truth.contour_points[order[i]]);
            worst_cp = worst_cp.max(e);
            eprintln!("frame {k} contour point {i}: {e:.3} px");
            assert!(e < 0.5, "frame {k} contour point {i}: {e} px");
        }
        eprintln!(
            "frame {k}: vanishing point {:.1},{:.1} (truth {:.1},{:.1}, {:.0} px from the principal point): {:.3} %, end face {} sites",
            vp.u_px, vp.v_px, vp_truth.u_px, vp_truth.v_px, vp_truth.distance_px(&pp), 100.0 * rel, rod.end_face.sites
        );
        assert!(
            rel < 0.01,
            "frame {k}: vanishing point off by {:.3} %",
            100.0 * rel
        );
    }
    eprintln!(
        "worst: {worst_deg:.4} deg, {worst_px:.3} px, vanishing {:.3} %, contour {worst_cp:.3} px",
        100.0 * worst_vp
    );
}

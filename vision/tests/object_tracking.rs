//! `ObjectTracker` (tracking mode of the object features) on rendered plug and socket views
//! moving through short sequences, against the analytic truth of `vservo_datasets::objects`
//! (bisector of the exact silhouette lines), with the tolerances of the full measurement's
//! clean-render test (`datasets/tests/objects.rs`: refined centerline < 0.05° and < 0.2 px,
//! tip < 0.3 px; measured there 0.026° / 0.058 px). Every frame after the first must be tracked
//! (not re-initialised), and a lost body must re-initialise rather than panic.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use vservo_calib::{Camera, ImageLine, ImagePoint};
use vservo_datasets::{
    centerline_truth, render, CenterlineTruth, FramePoses, HeldObject, RenderOptions, Scene,
};
use vservo_vision::{
    measure_object, Frame, FrameImage, ObjectParams, ObjectTrackMode, ObjectTracker,
    ObjectTrackerParams, ReinitReason, Tracked,
};

/// Body centre at `centre` (camera frame, metres), axis at `in_plane_deg` from +u, tilted
/// `tilt_deg` towards the camera, rolled `roll_deg` about the axis.
#[derive(Debug, Clone, Copy)]
struct Place {
    centre: [f64; 3],
    in_plane_deg: f64,
    tilt_deg: f64,
    roll_deg: f64,
}

fn world_from_tool(p: &Place, body_mid_z: f64) -> Isometry3<f64> {
    let (a, t) = (p.in_plane_deg.to_radians(), p.tilt_deg.to_radians());
    let d = Vector3::new(a.cos() * t.cos(), a.sin() * t.cos(), -t.sin());
    let towards = -Vector3::z();
    let x0 = (towards - towards.dot(&d) * d).normalize();
    let x =
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(d), p.roll_deg.to_radians())
            * x0;
    let y = d.cross(&x);
    let rot = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, d]));
    let c = Vector3::from(p.centre);
    Isometry3::from_parts(
        Translation3::from(c - body_mid_z * d),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// (angle error deg, distance px at the image of the axis midpoint) of `measured` against the
/// true bisector.
fn line_errors(measured: &ImageLine, truth: &CenterlineTruth) -> (f64, f64) {
    let t = &truth.bisector_px;
    let mid = ImagePoint::new(
        0.5 * (truth.axis_start_px.u_px + truth.terminal_px.u_px),
        0.5 * (truth.axis_start_px.v_px + truth.terminal_px.v_px),
    );
    let s = t.signed_distance_px(&mid);
    let foot = ImagePoint::new(
        mid.u_px - s * t.theta_rad.cos(),
        mid.v_px - s * t.theta_rad.sin(),
    );
    let mut da = (measured.theta_rad - t.theta_rad).abs() % std::f64::consts::PI;
    if da > 0.5 * std::f64::consts::PI {
        da = std::f64::consts::PI - da;
    }
    (da.to_degrees(), measured.signed_distance_px(&foot).abs())
}

struct Case {
    name: &'static str,
    width: u32,
    height: u32,
    hfov_deg: f64,
    plug: Place,
    socket: Place,
}

/// The placements of the clean-render test, as the first frame of each sequence.
fn cases() -> Vec<Case> {
    let p = |x, y, z, a, t, r| Place {
        centre: [x, y, z],
        in_plane_deg: a,
        tilt_deg: t,
        roll_deg: r,
    };
    vec![
        Case {
            name: "640 near, centred",
            width: 640,
            height: 480,
            hfov_deg: 60.0,
            plug: p(-0.09, -0.05, 0.45, 20.0, 0.0, 0.0),
            socket: p(0.09, 0.07, 0.45, 160.0, 15.0, 20.0),
        },
        Case {
            name: "640 mid, oblique",
            width: 640,
            height: 480,
            hfov_deg: 60.0,
            plug: p(-0.12, 0.05, 0.6, -35.0, 30.0, -30.0),
            socket: p(0.13, -0.06, 0.65, 200.0, -20.0, 35.0),
        },
        Case {
            name: "640 far, off-axis",
            width: 640,
            height: 480,
            hfov_deg: 60.0,
            plug: p(-0.2, -0.1, 0.8, 75.0, 10.0, 10.0),
            socket: p(0.18, 0.12, 0.75, 100.0, 25.0, -15.0),
        },
        Case {
            name: "2592 mid",
            width: 2592,
            height: 2048,
            hfov_deg: 50.0,
            plug: p(-0.1, 0.02, 0.55, 10.0, 20.0, 15.0),
            socket: p(0.11, -0.04, 0.6, 185.0, 10.0, -20.0),
        },
    ]
}

/// Frame `k` of a sequence: each object moved by k (1.5, -1.0, 2.0) mm and turned by k 0.4° in
/// the image plane and k 0.3° in tilt (2-4 px per frame at 640x480, 8-12 px at 2592x2048).
fn moved(p: &Place, k: usize, sign: f64) -> Place {
    let k = k as f64;
    Place {
        centre: [
            p.centre[0] + sign * 0.0015 * k,
            p.centre[1] - 0.0010 * k,
            p.centre[2] + 0.0020 * k,
        ],
        in_plane_deg: p.in_plane_deg + sign * 0.4 * k,
        tilt_deg: p.tilt_deg + 0.3 * k,
        roll_deg: p.roll_deg,
    }
}

struct View {
    frame: Frame,
    camera: Camera,
    plug: CenterlineTruth,
    socket: CenterlineTruth,
}

fn render_view(case: &Case, plug_at: &Place, socket_at: &Place) -> View {
    render_view_with(case, plug_at, socket_at, &RenderOptions::default())
}

fn render_view_with(case: &Case, plug_at: &Place, socket_at: &Place, opts: &RenderOptions) -> View {
    let camera = Camera::from_hfov(case.hfov_deg, case.width, case.height).unwrap();
    let plug = HeldObject::plug("right_tool", "p_");
    let socket = HeldObject::socket("left_tool", "s_");
    let mut scene = Scene::default();
    scene.primitives.extend(plug.primitives.clone());
    scene.primitives.extend(socket.primitives.clone());
    let mid = |o: &HeldObject| 0.5 * (o.axis_start_m.z + o.terminal_m.z);
    let wp = world_from_tool(plug_at, mid(&plug));
    let ws = world_from_tool(socket_at, mid(&socket));
    let mut poses = FramePoses::new();
    poses.insert("right_tool".into(), wp);
    poses.insert("left_tool".into(), ws);
    let out = render(&scene, &poses, &camera, &Isometry3::identity(), opts).unwrap();
    View {
        frame: Frame::new(0, "cam", FrameImage::Rgb(out.image)),
        plug: centerline_truth(&camera, &wp, &plug).unwrap(),
        socket: centerline_truth(&camera, &ws, &socket).unwrap(),
        camera,
    }
}

#[derive(Default, Debug)]
struct Worst {
    deg: f64,
    px: f64,
    tip_px: f64,
    terminal_px: f64,
    full_deg: f64,
    full_px: f64,
    vs_full_deg: f64,
    vs_full_px: f64,
}

/// Track both objects through `FRAMES` frames of every case (rendered with `opts(case, k)`);
/// the worst errors over the tracked frames.
fn track_sequences(opts: impl Fn(usize, usize) -> RenderOptions) -> Worst {
    const FRAMES: usize = 6;
    let mut worst = Worst::default();
    for (c, case) in cases().into_iter().enumerate() {
        // The same motion is 4x more pixels at 2592x2048: a search range of 16 px there (the
        // first tracked frame has no motion prediction yet).
        let tracking = ObjectTrackerParams {
            search_px: if case.width > 1000 { 16.0 } else { 8.0 },
            ..ObjectTrackerParams::default()
        };
        let mut trackers = [
            ObjectTracker::new(ObjectParams::plug(), tracking.clone()).unwrap(),
            ObjectTracker::new(ObjectParams::socket(), tracking).unwrap(),
        ];
        for k in 0..FRAMES {
            let view = render_view_with(
                &case,
                &moved(&case.plug, k, 1.0),
                &moved(&case.socket, k, -1.0),
                &opts(c, k),
            );
            for (i, (tracker, truth)) in trackers
                .iter_mut()
                .zip([&view.plug, &view.socket])
                .enumerate()
            {
                let name = ["plug", "socket"][i];
                let r = tracker.track(&view.frame, &view.camera).unwrap();
                if k == 0 {
                    assert_eq!(
                        r.mode,
                        ObjectTrackMode::FullFrame {
                            reason: ReinitReason::NotTracking
                        }
                    );
                } else {
                    assert_eq!(
                        r.mode,
                        ObjectTrackMode::Tracked,
                        "{} frame {k} {name}",
                        case.name
                    );
                }
                let Tracked::Tracked(m) = &r.measurement else {
                    panic!("{} frame {k} {name}: lost {:?}", case.name, r.measurement);
                };
                assert!(m.partial.is_none(), "{} frame {k} {name}: {m:?}", case.name);
                let (deg, px) = line_errors(&m.centerline, truth);
                let tip = m
                    .tip
                    .tracked()
                    .expect("tip")
                    .distance_px(&truth.tip_mark_px);
                let term = m
                    .terminal
                    .tracked()
                    .expect("terminal")
                    .distance_px(&truth.terminal_px);
                // The full measurement of the same frame, for the record.
                let params = [ObjectParams::plug(), ObjectParams::socket()];
                let full = measure_object(&view.frame, &view.camera, &params[i], None).unwrap();
                let full = full.tracked().expect("full measurement");
                let (fdeg, fpx) = line_errors(&full.centerline, truth);
                let full_term = full.terminal.tracked().expect("full terminal");
                let term_shift = m.terminal.tracked().unwrap().distance_px(full_term);
                println!(
                    "{:18} frame {k} {name:6} {:?}: centerline {deg:.4} deg {px:.3} px (full {fdeg:.4} deg {fpx:.3} px), tip {tip:.3} px, terminal {term:.2} px from the projected 3-D terminal (full {:.2} px), {term_shift:.2} px from the full one",
                    case.name,
                    r.mode,
                    full_term.distance_px(&truth.terminal_px),
                );
                if k > 0 {
                    worst.deg = worst.deg.max(deg);
                    worst.px = worst.px.max(px);
                    worst.tip_px = worst.tip_px.max(tip);
                    worst.terminal_px = worst.terminal_px.max(term_shift);
                    worst.vs_full_deg = worst.vs_full_deg.max(deg - fdeg);
                    worst.vs_full_px = worst.vs_full_px.max(px - fpx);
                    worst.full_deg = worst.full_deg.max(fdeg);
                    worst.full_px = worst.full_px.max(fpx);
                }
            }
        }
    }
    worst
}

#[test]
fn tracking_mode_keeps_the_full_measurements_accuracy_on_moving_renders() {
    let worst = track_sequences(|_, _| RenderOptions::default());
    println!("clean, tracked frames, worst: {worst:?}");
    // The tolerances of the full measurement's clean-render test.
    assert!(worst.deg < 0.05 && worst.px < 0.2, "{worst:?}");
    assert!(worst.tip_px < 0.3, "{worst:?}");
    // Never much worse than the full measurement of the same frame.
    assert!(
        worst.vs_full_deg < 0.01 && worst.vs_full_px < 0.02,
        "{worst:?}"
    );
    // The terminal point: the sub-pixel end on the centerline against the full measurement's
    // region extreme (pixel centre + 1/2 px): within a pixel and a half.
    assert!(worst.terminal_px < 1.5, "{worst:?}");
}

/// The same sequences with sensor noise (sigma 2 grey levels, a new seed every frame) and blur
/// (0.7 px), against the tolerances of the full measurement's noisy-render test (0.3° / 1 px,
/// tip 0.5 px).
#[test]
fn tracking_mode_on_noisy_blurred_moving_renders() {
    let worst = track_sequences(|c, k| RenderOptions {
        noise_sigma_grey: 2.0,
        blur_sigma_px: 0.7,
        seed: 100 * c as u64 + k as u64 + 11,
        ..RenderOptions::default()
    });
    println!("noisy, tracked frames, worst: {worst:?}");
    assert!(worst.deg < 0.3 && worst.px < 1.0, "{worst:?}");
    assert!(worst.tip_px < 0.5, "{worst:?}");
    assert!(
        worst.vs_full_deg < 0.05 && worst.vs_full_px < 0.1,
        "{worst:?}"
    );
    assert!(worst.terminal_px < 2.0, "{worst:?}");
}

/// A tracked plug that jumps out of the search range re-initialises (a full measurement of the
/// same frame, with the reason), one that leaves the image is lost, and tracking resumes once it
/// is back.
#[test]
fn a_jump_reinitialises_and_a_lost_body_is_a_value() {
    let case = &cases()[0];
    let mut t = ObjectTracker::new(ObjectParams::plug(), ObjectTrackerParams::default()).unwrap();
    let far = Place {
        centre: [5.0, 0.0, 0.45],
        ..case.plug
    };
    let jumped = Place {
        centre: [
            case.plug.centre[0],
            case.plug.centre[1] + 0.02,
            case.plug.centre[2],
        ],
        ..case.plug
    };
    let views = [
        render_view(case, &case.plug, &case.socket),
        render_view(case, &jumped, &case.socket),
        render_view(case, &far, &case.socket),
        render_view(case, &case.plug, &case.socket),
        render_view(case, &case.plug, &case.socket),
    ];
    let modes: Vec<_> = views
        .iter()
        .map(|v| {
            let r = t.track(&v.frame, &v.camera).unwrap();
            (r.mode, r.measurement.is_tracked())
        })
        .collect();
    println!("{modes:?}");
    // Frame 1: the plug jumped by ~23 px across its edges, beyond the 8 px search: re-initialised, measured.
    assert!(
        matches!(modes[1].0, ObjectTrackMode::FullFrame { ref reason } if *reason != ReinitReason::NotTracking),
        "{modes:?}"
    );
    assert!(modes[1].1);
    // Frame 2: out of view: measured in full, lost, no panic.
    assert!(!modes[2].1, "{modes:?}");
    // Frame 3: back; full measurement (nothing to track), frame 4 tracked.
    assert_eq!(
        modes[3],
        (
            ObjectTrackMode::FullFrame {
                reason: ReinitReason::NotTracking
            },
            true
        )
    );
    assert_eq!(modes[4], (ObjectTrackMode::Tracked, true));
    // Bad input is an error, not a panic.
    let grey = Frame::new(0, "cam", FrameImage::Gray(image::GrayImage::new(64, 48)));
    let e = t.track(&grey, &views[0].camera).unwrap_err().to_string();
    assert!(!e.contains('\n'), "{e}");
}

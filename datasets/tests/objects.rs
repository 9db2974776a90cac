//! Object features (vservo-vision `measure_object`) on rendered plug and socket views against
//! the analytic truth of `vservo_datasets::objects` (bisector of the exact silhouette lines).
//!
//! Error measures: angle between the measured and the true centerline (degrees), and the
//! distance from the measured line of the point of the true line nearest to the image of the
//! axis midpoint (pixels; this is the ρ error at the object, independent of where the pixel
//! origin is).

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use vservo_calib::{Camera, ImageLine, ImagePoint};
use vservo_datasets::{
    centerline_truth, render, CenterlineTruth, FramePoses, HeldObject, RenderOptions, Scene,
};
use vservo_vision::{
    measure_object, Frame, FrameImage, LostReason, ObjectMeasurement, ObjectParams, PartialReason,
    Tracked,
};

/// One object placement: body centre at (x, y, z) in the camera frame, axis at `in_plane_deg`
/// from the image's +u axis, tilted `tilt_deg` out of the image plane (towards the camera),
/// rolled `roll_deg` about its axis (0: the tip mark faces the camera).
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

struct Errors {
    angle_deg: f64,
    dist_px: f64,
}

fn line_errors(measured: &ImageLine, truth: &CenterlineTruth) -> Errors {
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
    Errors {
        angle_deg: da.to_degrees(),
        dist_px: measured.signed_distance_px(&foot).abs(),
    }
}

struct Case {
    name: &'static str,
    width: u32,
    height: u32,
    hfov_deg: f64,
    plug: Place,
    socket: Place,
}

#[derive(Default, Debug)]
struct Worst {
    refined_deg: f64,
    refined_px: f64,
    moments_deg: f64,
    moments_px: f64,
    hough_deg: f64,
    hough_px: f64,
    tip_px: f64,
    bisector_vs_axis_px: f64,
}

impl Worst {
    fn add(&mut self, m: &ObjectMeasurement, t: &CenterlineTruth) {
        let r = line_errors(&m.centerline, t);
        let mo = line_errors(&m.centerline_moments, t);
        let h = line_errors(m.centerline_hough.as_ref().expect("hough"), t);
        let tip = m.tip.tracked().expect("tip").distance_px(&t.tip_mark_px);
        self.refined_deg = self.refined_deg.max(r.angle_deg);
        self.refined_px = self.refined_px.max(r.dist_px);
        self.moments_deg = self.moments_deg.max(mo.angle_deg);
        self.moments_px = self.moments_px.max(mo.dist_px);
        self.hough_deg = self.hough_deg.max(h.angle_deg);
        self.hough_px = self.hough_px.max(h.dist_px);
        self.tip_px = self.tip_px.max(tip);
        self.bisector_vs_axis_px = self.bisector_vs_axis_px.max(t.bisector_axis_offset_px);
    }
}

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

struct Measured {
    plug: (ObjectMeasurement, CenterlineTruth),
    socket: (ObjectMeasurement, CenterlineTruth),
}

fn run_case(case: &Case, opts: &RenderOptions) -> Measured {
    let camera = Camera::from_hfov(case.hfov_deg, case.width, case.height).unwrap();
    let plug = HeldObject::plug("right_tool", "p_");
    let socket = HeldObject::socket("left_tool", "s_");
    let mut scene = Scene::default();
    scene.primitives.extend(plug.primitives.clone());
    scene.primitives.extend(socket.primitives.clone());
    let mid = |o: &HeldObject| 0.5 * (o.axis_start_m.z + o.terminal_m.z);
    let mut poses = FramePoses::new();
    let wp = world_from_tool(&case.plug, mid(&plug));
    let ws = world_from_tool(&case.socket, mid(&socket));
    poses.insert("right_tool".into(), wp);
    poses.insert("left_tool".into(), ws);
    let out = render(&scene, &poses, &camera, &Isometry3::identity(), opts).unwrap();
    let frame = Frame::new(0, "cam", FrameImage::Rgb(out.image));
    let one = |o: &HeldObject, pose: &Isometry3<f64>, params: &ObjectParams, name: &str| {
        let truth = centerline_truth(&camera, pose, o).unwrap();
        let m = measure_object(&frame, &camera, params, None).unwrap();
        let Tracked::Tracked(m) = m else {
            panic!("{}: {name} lost: {:?}", case.name, m.lost_reason());
        };
        assert!(
            m.partial.is_none(),
            "{}: {name} partial {:?}",
            case.name,
            m.partial
        );
        (m, truth)
    };
    Measured {
        plug: one(&plug, &wp, &ObjectParams::plug(), "plug"),
        socket: one(&socket, &ws, &ObjectParams::socket(), "socket"),
    }
}

fn report(label: &str, case: &Case, m: &Measured) {
    for (name, (mm, t)) in [("plug", &m.plug), ("socket", &m.socket)] {
        let r = line_errors(&mm.centerline, t);
        let mo = line_errors(&mm.centerline_moments, t);
        let h = line_errors(mm.centerline_hough.as_ref().unwrap(), t);
        let tip = mm.tip.tracked().map(|p| p.distance_px(&t.tip_mark_px));
        let term = mm.terminal.tracked().map(|p| p.distance_px(&t.terminal_px));
        let term_n = mm
            .terminal_from_tip
            .tracked()
            .map(|p| p.distance_px(&t.terminal_px));
        println!(
            "{label:5} {:18} {name:6} refined {:.4} deg {:.3} px | moments {:.4} deg {:.3} px | hough {:.4} deg {:.3} px | tip {:.3} px | terminal(region) {:.2} px terminal(from n) {:.2} px | l {:.2} vs {:.2} px | bisector-axis {:.3} px {:.4} deg",
            case.name, r.angle_deg, r.dist_px, mo.angle_deg, mo.dist_px, h.angle_deg, h.dist_px,
            tip.unwrap_or(f64::NAN), term.unwrap_or(f64::NAN), term_n.unwrap_or(f64::NAN),
            mm.end_diameter_px.unwrap_or(f64::NAN), t.end_diameter_px,
            t.bisector_axis_offset_px, t.bisector_axis_angle_rad.to_degrees()
        );
    }
}

#[test]
fn clean_renders_centerline_and_tip_accuracy() {
    let mut worst = Worst::default();
    for case in cases() {
        let m = run_case(&case, &RenderOptions::default());
        report("clean", &case, &m);
        worst.add(&m.plug.0, &m.plug.1);
        worst.add(&m.socket.0, &m.socket.1);
    }
    println!("clean worst: {worst:?}");
    assert!(
        worst.refined_deg < 0.05 && worst.refined_px < 0.2,
        "{worst:?}"
    );
    // The moments of the trimmed band alone (measured 0.024 deg / 0.110 px).
    assert!(
        worst.moments_deg < 0.05 && worst.moments_px < 0.2,
        "{worst:?}"
    );
    assert!(worst.tip_px < 0.3, "{worst:?}");
}

#[test]
fn noisy_blurred_renders_centerline_and_tip_accuracy() {
    let mut worst = Worst::default();
    for (k, case) in cases().into_iter().enumerate() {
        let opts = RenderOptions {
            noise_sigma_grey: 2.0,
            blur_sigma_px: 0.7,
            seed: 11 + k as u64,
            ..RenderOptions::default()
        };
        let m = run_case(&case, &opts);
        report("noisy", &case, &m);
        worst.add(&m.plug.0, &m.plug.1);
        worst.add(&m.socket.0, &m.socket.1);
    }
    println!("noisy worst: {worst:?}");
    assert!(
        worst.refined_deg < 0.3 && worst.refined_px < 1.0,
        "{worst:?}"
    );
    // Moments alone (measured 0.062 deg / 0.114 px).
    assert!(
        worst.moments_deg < 0.3 && worst.moments_px < 1.0,
        "{worst:?}"
    );
    assert!(worst.tip_px < 0.5, "{worst:?}");
}

/// Renders the plug alone at `place` (640x480) and measures it.
fn plug_alone(place: &Place) -> (Tracked<ObjectMeasurement>, Option<CenterlineTruth>) {
    let camera = Camera::from_hfov(60.0, 640, 480).unwrap();
    let plug = HeldObject::plug("right_tool", "p_");
    let scene = Scene {
        primitives: plug.primitives.clone(),
        ..Scene::default()
    };
    let mut poses = FramePoses::new();
    let mid = 0.5 * (plug.axis_start_m.z + plug.terminal_m.z);
    let pose = world_from_tool(place, mid);
    poses.insert("right_tool".into(), pose);
    let out = render(
        &scene,
        &poses,
        &camera,
        &Isometry3::identity(),
        &RenderOptions::default(),
    )
    .unwrap();
    let frame = Frame::new(0, "cam", FrameImage::Rgb(out.image));
    (
        measure_object(&frame, &camera, &ObjectParams::plug(), None).unwrap(),
        centerline_truth(&camera, &pose, &plug),
    )
}

#[test]
fn out_of_view_is_lost_and_half_out_is_partial() {
    let place = |x: f64| Place {
        centre: [x, 0.0, 0.5],
        in_plane_deg: 0.0,
        tilt_deg: 0.0,
        roll_deg: 0.0,
    };
    // Far to the right: not in the image at all.
    let (lost, _) = plug_alone(&place(1.0));
    assert!(
        matches!(lost.lost_reason(), Some(LostReason::NotFound { .. })),
        "{lost:?}"
    );
    // Half out on the right (the terminal end, +u, is cut): partial, terminal lost, the
    // centerline from the edges still measured (horizontal: θ = ±90°).
    let (half, truth) = plug_alone(&place(0.27));
    let m = half.tracked().expect("half out of view is still measured");
    assert_eq!(m.partial, Some(PartialReason::TouchesBorder), "{m:?}");
    assert!(!m.terminal.is_tracked());
    let e = line_errors(&m.centerline, &truth.unwrap());
    println!(
        "half out of view: refined {:.4} deg {:.3} px",
        e.angle_deg, e.dist_px
    );
    assert!(e.angle_deg < 0.1 && e.dist_px < 0.3, "{m:?}");
    // Fully in view: not partial, terminal tracked.
    let (full, _) = plug_alone(&place(0.0));
    let m = full.tracked().unwrap();
    assert!(m.partial.is_none() && m.terminal.is_tracked(), "{m:?}");
}

/// The lid (its disc grey, the body colour on the handle only): the centerline comes from the
/// handle, and its tip mark on the disc's rim, about two handle widths off that line, is found
/// only when `tip_max_offset_widths` lets the search reach it (the cup-lid scenario sets 3; the
/// default 1 is for marks on the body's side). Side view, the lid rolled 60 deg so that its mark
/// is seen about 36 mm (1.8 handle widths) off the handle's centerline.
#[test]
fn the_lids_mark_beyond_its_handle_needs_a_wider_tip_reach() {
    let camera = Camera::from_hfov(60.0, 640, 480).unwrap();
    let lid = HeldObject::lid("right_tool", "l_");
    let scene = Scene {
        primitives: lid.primitives.clone(),
        ..Scene::default()
    };
    let place = Place {
        centre: [0.0, 0.0, 0.45],
        in_plane_deg: 10.0,
        tilt_deg: 0.0,
        roll_deg: 60.0,
    };
    let mid = 0.5 * (lid.axis_start_m.z + lid.terminal_m.z);
    let pose = world_from_tool(&place, mid);
    let mut poses = FramePoses::new();
    poses.insert("right_tool".into(), pose);
    let out = render(
        &scene,
        &poses,
        &camera,
        &Isometry3::identity(),
        &RenderOptions::default(),
    )
    .unwrap();
    let frame = Frame::new(0, "cam", FrameImage::Rgb(out.image));
    let truth = centerline_truth(&camera, &pose, &lid).expect("the lid is in view");
    // The lid's colours: yellow handle (as the cup-lid scenario), magenta mark of the drawings.
    let params = |reach: f64| ObjectParams {
        body_hsv_low: [20, 120, 40],
        body_hsv_high: [34, 255, 255],
        tip_min_circularity: 0.05,
        tip_max_blend_residual: 1.0,
        tip_max_offset_widths: reach,
        ..ObjectParams::plug()
    };
    let measure = |reach: f64| match measure_object(&frame, &camera, &params(reach), None) {
        Ok(Tracked::Tracked(m)) => m,
        other => panic!("reach {reach}: the lid's handle not measured: {other:?}"),
    };
    let near = measure(1.0);
    assert!(
        matches!(near.tip, Tracked::Lost { .. }),
        "default reach: {:?}",
        near.tip
    );
    let far = measure(3.0);
    let e = line_errors(&far.centerline, &truth);
    assert!(
        e.angle_deg < 0.5 && e.dist_px < 0.5,
        "handle centerline {:.3} deg {:.3} px",
        e.angle_deg,
        e.dist_px
    );
    let Tracked::Tracked(tip) = far.tip else {
        panic!("reach 3: {:?}", far.tip)
    };
    let d = ((tip.u_px - truth.tip_mark_px.u_px).powi(2)
        + (tip.v_px - truth.tip_mark_px.v_px).powi(2))
    .sqrt();
    assert!(
        d < 0.5,
        "tip {tip:?} against {:?}: {d:.3} px",
        truth.tip_mark_px
    );
}

//! The virtual cell against independent clients, over the real protocols on loopback (each test
//! in its own network namespace, see `live_common`): `vservo virtual-cell` runs as a child
//! process; the test connects to its camera with vservo's Aravis source and to its controller
//! with the RSI or MotoROS driver, commands a joint motion, and judges what it sees against the
//! cell's truth file.

mod live_common;

use live_common::cell::{one_cell_at_a_time, CellProcess};

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use nalgebra::DVector;
use vservo_calib::opencv::{GrayView, TagDetector};
use vservo_calib::TagFamily;
use vservo_control::load_urdf_chain;
use vservo_control::robot::motoros::{MotorosConfig, MotorosDriver};
use vservo_control::robot::rsi::{RsiConfig, RsiDriver};
use vservo_control::robot::Robot;
use vservo_datasets::live::aravis::{AravisCamera, AravisSelector};
use vservo_datasets::live::{CameraSettings, LiveSource};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn truth_by_stamp(path: &Path) -> HashMap<u64, serde_json::Value> {
    vservo::cell::truth::read_truth(path)
        .unwrap()
        .into_iter()
        .map(|v| (v["stamp_ns"].as_u64().unwrap(), v))
        .collect()
}

fn features(v: &serde_json::Value) -> Vec<[f64; 2]> {
    v["features_px"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

/// Distance from each detected corner to the nearest true one, px.
fn corner_errors(detected: &[[f64; 2]], truth: &[[f64; 2]]) -> Vec<f64> {
    detected
        .iter()
        .map(|d| {
            truth
                .iter()
                .map(|t| (d[0] - t[0]).hypot(d[1] - t[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .collect()
}

/// The client asks for 15 fps through GenICam (the cell follows its registers): the cell's
/// renderer and the client's tag detection at full resolution share two cores in this test
/// (30 fps over 60 s is `soak_60_s_at_30_fps_with_the_rsi_controller`'s measurement).
fn client_settings() -> CameraSettings {
    CameraSettings {
        frame_rate_hz: Some(15.0),
        ..CameraSettings::default()
    }
}

/// What the client saw of one frame.
struct Seen {
    frame_id: u64,
    stamp_ns: u64,
    corners: Option<Vec<[f64; 2]>>,
}

/// Captures for `seconds`, calling `command(t)` each frame; detects tag `id` in each.
fn capture_and_command(
    camera: &mut AravisCamera,
    seconds: f64,
    mut command: impl FnMut(f64),
) -> Vec<Seen> {
    let mut detector = TagDetector::new(TagFamily::Tag36h11).unwrap();
    let mut seen = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        command(t0.elapsed().as_secs_f64());
        let f = camera.next_live().unwrap().expect("a frame");
        let grey = f.frame.image.to_gray();
        let view = GrayView::new(grey.width(), grey.height(), grey.as_raw()).unwrap();
        let det = detector.detect(&view).unwrap();
        seen.push(Seen {
            frame_id: f.frame_id,
            stamp_ns: f.frame.stamp_ns,
            corners: det
                .iter()
                .find(|d| d.id == 0)
                .map(|d| d.corners.iter().map(|c| [c.u_px, c.v_px]).collect()),
        });
    }
    let c = camera.counters();
    eprintln!(
        "client: {} frames, {} dropped, {} incomplete, {} underruns",
        c.frames, c.dropped, c.incomplete, c.underruns
    );
    seen
}

/// Frame ids contiguous, stamps increasing, every frame in the truth file, corners where the
/// truth says, and the features moved by more than `min_motion_px`. "Where the truth says": every
/// frame's mean corner error and the 95th percentile of all corner errors under `tol_px`, no
/// corner off by 1.5 `tol_px` (the library's corners on rendered tags: median 0.04-0.06 px, a tail
/// to 0.3 px at a few poses).
fn judge(seen: &[Seen], truth: &HashMap<u64, serde_json::Value>, tol_px: f64, min_motion_px: f64) {
    assert!(seen.len() > 20, "only {} frames", seen.len());
    for w in seen.windows(2) {
        assert_eq!(w[1].frame_id, w[0].frame_id + 1, "frame ids not contiguous");
        assert!(w[1].stamp_ns > w[0].stamp_ns, "stamps not increasing");
    }
    let mut worst_frame = 0.0f64;
    let mut all = Vec::new();
    let (mut detected, mut judged) = (0, 0);
    let (mut first, mut last) = (None, None);
    for s in seen {
        let t = truth.get(&s.stamp_ns).unwrap_or_else(|| {
            panic!(
                "frame {} (stamp {}) is not in the truth file",
                s.frame_id, s.stamp_ns
            )
        });
        assert_eq!(
            t["frame_id"].as_u64().unwrap(),
            s.frame_id & 0xffff,
            "GVSP frame id"
        );
        let tf = features(t);
        first.get_or_insert(tf.clone());
        last = Some(tf.clone());
        // (the detector fits each edge on the pixels along it: a corner within 16 px of the image
        // border, or past it, has a truncated edge and is not judged)
        let m = 16.0;
        let inside = tf
            .iter()
            .all(|p| p[0] >= m && p[1] >= m && p[0] <= 639.0 - m && p[1] <= 479.0 - m);
        if !inside {
            continue;
        }
        judged += 1;
        if let Some(c) = &s.corners {
            let e = corner_errors(c, &tf);
            worst_frame = worst_frame.max(e.iter().sum::<f64>() / e.len() as f64);
            all.extend(e);
            detected += 1;
        }
    }
    let (first, last) = (first.unwrap(), last.unwrap());
    let motion = first
        .iter()
        .zip(&last)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0, f64::max);
    all.sort_by(f64::total_cmp);
    let p95 = all.get(all.len() * 95 / 100).copied().unwrap_or(f64::NAN);
    let worst = all.last().copied().unwrap_or(f64::NAN);
    eprintln!(
        "{} frames, tag detected in {detected}, corner error median {:.3} p95 {p95:.3} max {worst:.3} px, worst frame mean {worst_frame:.3} px, features moved {motion:.1} px",
        seen.len(),
        all.get(all.len() / 2).copied().unwrap_or(f64::NAN)
    );
    assert!(
        judged * 10 >= seen.len() * 9,
        "only {judged} of {} frames show the whole tag",
        seen.len()
    );
    assert_eq!(
        detected, judged,
        "the tag was not detected in every frame that shows it"
    );
    assert!(
        worst_frame < tol_px,
        "a frame's mean corner error {worst_frame:.3} px >= {tol_px} px"
    );
    assert!(
        p95 < tol_px,
        "95th percentile corner error {p95:.3} px >= {tol_px} px"
    );
    assert!(
        worst < 1.5 * tol_px,
        "worst corner error {worst:.3} px >= {} px",
        1.5 * tol_px
    );
    assert!(motion > min_motion_px, "features moved only {motion:.1} px");
}

fn summary_violations(stdout: &str) -> usize {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("virtual-cell:"))
        .unwrap_or_else(|| panic!("no summary line in {stdout:?}"));
    let n = line
        .split(", ")
        .find(|p| p.ends_with("violations") || p.contains(" violations ("))
        .and_then(|p| p.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no violation count in {line:?}"));
    eprintln!("{line}");
    n
}

#[test]
fn kr210_eye_in_hand_apriltag_over_rsi() {
    if !live_common::isolated("kr210_eye_in_hand_apriltag_over_rsi") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let truth = dir.path().join("truth.jsonl");
    let cell_file = root().join("examples/cells/kr210_apriltag.toml");
    let chain = load_urdf_chain(
        &root().join("control/urdf/kr210l150.urdf"),
        "base_link",
        "tool0",
    )
    .unwrap();
    let mut driver = RsiDriver::bind("127.0.0.1:0", chain, RsiConfig::default()).unwrap();
    let target = driver.local_addr().to_string();
    let mut cell = CellProcess::start(&[
        "--cell",
        cell_file.to_str().unwrap(),
        "--camera-serial",
        "VCRSI",
        "--rsi-target",
        &target,
        "--truth-out",
        truth.to_str().unwrap(),
    ]);
    cell.wait_camera("Aravis-Fake-VCRSI");
    driver
        .wait_running(10.0)
        .expect("the cell's KR C4 talks RSI");
    let mut camera = AravisCamera::open(
        &AravisSelector::Id("Aravis-Fake-VCRSI".into()),
        &client_settings(),
    )
    .unwrap();
    assert_eq!(camera.frame_rate_hz().unwrap().round(), 15.0);
    // A1 and A6 turn: the tag slides and rotates in the image.
    let seen = capture_and_command(&mut camera, 2.5, |t| {
        let qd = if t < 2.0 {
            DVector::from_vec(vec![0.03, 0.0, 0.0, 0.0, 0.0, 0.25])
        } else {
            DVector::zeros(6)
        };
        driver.command_joint_velocities(&qd).unwrap();
    });
    driver.stop().unwrap();
    drop(camera);
    let (ok, stdout, stderr) = cell.stop();
    assert!(ok, "virtual-cell failed: {stderr}");
    assert_eq!(summary_violations(&stdout), 0, "{stdout}");
    judge(&seen, &truth_by_stamp(&truth), 0.3, 40.0);
}

/// A free loopback port P with P + 1 free too (the MotoROS motion and state servers).
fn free_port_pair() -> u16 {
    for _ in 0..100 {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let p = l.local_addr().unwrap().port();
        if p < u16::MAX && std::net::TcpListener::bind(("127.0.0.1", p + 1)).is_ok() {
            return p;
        }
    }
    panic!("no free port pair");
}

#[test]
fn sda5f_eye_in_hand_apriltag_over_motoros_two_groups() {
    if !live_common::isolated("sda5f_eye_in_hand_apriltag_over_motoros_two_groups") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let truth = dir.path().join("truth.jsonl");
    let cell_file = root().join("examples/cells/sda5f_apriltag.toml");
    let port = free_port_pair();
    let mut cell = CellProcess::start(&[
        "--cell",
        cell_file.to_str().unwrap(),
        "--camera-serial",
        "VCMOTO",
        "--motoros-port",
        &port.to_string(),
        "--truth-out",
        truth.to_str().unwrap(),
    ]);
    cell.wait_camera("Aravis-Fake-VCMOTO");
    let chain = load_urdf_chain(
        &root().join("control/urdf/sda5f.urdf"),
        "base_link",
        "arm_right_link_tool0",
    )
    .unwrap();
    let torso = vservo::cell::robot::sub_chain(&chain, 0, 1);
    let arm = vservo::cell::robot::sub_chain(&chain, 1, 7);
    let config = MotorosConfig {
        motion_port: port,
        state_port: port + 1,
        ..MotorosConfig::default()
    };
    let driver = MotorosDriver::connect(config, vec![(2, torso), (1, arm)]).unwrap();
    let mut arms = driver.arms();
    let mut camera = AravisCamera::open(
        &AravisSelector::Id("Aravis-Fake-VCMOTO".into()),
        &client_settings(),
    )
    .unwrap();
    assert_eq!(camera.pixel_format().unwrap(), "Mono8");
    // The torso turns (group 2) and the arm's last axis turns (group 1).
    let seen = capture_and_command(&mut camera, 2.5, |t| {
        let on = t < 2.0;
        let torso = DVector::from_vec(vec![if on { 0.06 } else { 0.0 }]);
        let mut arm = DVector::zeros(7);
        arm[6] = if on { 0.3 } else { 0.0 };
        arms[0].command_joint_velocities(&torso).unwrap();
        arms[1].command_joint_velocities(&arm).unwrap();
    });
    for a in &mut arms {
        a.stop().unwrap();
    }
    drop(arms);
    drop(driver);
    drop(camera);
    let (ok, stdout, stderr) = cell.stop();
    assert!(ok, "virtual-cell failed: {stderr}");
    assert_eq!(summary_violations(&stdout), 0, "{stdout}");
    let truth = truth_by_stamp(&truth);
    // Both groups moved.
    let q_of = |v: &serde_json::Value| -> Vec<f64> {
        v["joints_rad"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let last = seen.last().unwrap().stamp_ns;
    let (q0, q1) = (q_of(&truth[&seen[0].stamp_ns]), q_of(&truth[&last]));
    assert!(
        (q1[0] - q0[0]).abs() > 0.03,
        "torso moved {} rad",
        q1[0] - q0[0]
    );
    assert!(
        (q1[7] - q0[7]).abs() > 0.2,
        "arm axis T moved {} rad",
        q1[7] - q0[7]
    );
    judge(&seen, &truth, 0.3, 40.0);
}

/// A copy of an example cell file with absolute paths and `[scene]` lines replaced.
fn cell_copy(dir: &Path, example: &str, scene: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("examples/cells").join(example)).unwrap();
    let cells = root().join("examples/cells");
    let mut out = String::new();
    let mut in_scene = false;
    for line in text.lines() {
        if line.starts_with('[') {
            in_scene = line == "[scene]";
        }
        if in_scene {
            continue;
        }
        let line = line
            .replace(
                "\"../../control/",
                &format!("\"{}/", root().join("control").display()),
            )
            .replace(
                "\"vga.yaml\"",
                &format!("\"{}\"", cells.join("vga.yaml").display()),
            );
        out.push_str(&line);
        out.push('\n');
    }
    out.push_str("[scene]\n");
    out.push_str(scene);
    let p = dir.join(example);
    std::fs::write(&p, out).unwrap();
    p
}

/// Runs a command, returns (exit ok, stdout, stderr).
fn run(cmd: &mut Command) -> (bool, String, String) {
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn grab(id: &str, pixel_format: &str) -> vservo_vision::FrameImage {
    let mut cam = AravisCamera::open(
        &AravisSelector::Id(id.into()),
        &CameraSettings {
            pixel_format: Some(pixel_format.into()),
            ..CameraSettings::default()
        },
    )
    .unwrap();
    assert_eq!(cam.pixel_format().unwrap(), pixel_format);
    cam.next_live().unwrap().unwrap().frame.image
}

#[test]
fn any_gige_client_sees_the_camera_in_mono8_and_bayer_rg8() {
    if !live_common::isolated("any_gige_client_sees_the_camera_in_mono8_and_bayer_rg8") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // Noise off: two frames of the still robot are the same image.
    let cell_file = cell_copy(
        dir.path(),
        "sda5f_apriltag.toml",
        "noise_sigma_grey = 0.0\nblur_sigma_px = 0.8\n",
    );
    let id = "Aravis-Fake-VCPIX";
    let mut cell = CellProcess::start(&[
        "--cell",
        cell_file.to_str().unwrap(),
        "--camera-serial",
        "VCPIX",
    ]);
    cell.wait_camera(id);

    // An independent GigE Vision client: Aravis' Python binding reads the GenICam features.
    let script = format!(
        "import gi\ngi.require_version('Aravis', '0.8')\nfrom gi.repository import Aravis\n\
         c = Aravis.Camera.new('{id}')\nd = c.get_device()\n\
         print(d.get_integer_feature_value('Width'), d.get_integer_feature_value('Height'), \
         d.get_string_feature_value('PixelFormat'), round(c.get_frame_rate()))\n"
    );
    let (ok, out, err) = run(Command::new("/usr/bin/python3").args(["-c", &script]));
    assert!(
        ok,
        "python3 gi Aravis client failed (Debian packages python3-gi gir1.2-aravis-0.8): {err}"
    );
    assert_eq!(
        out.trim(),
        "640 480 Mono8 30",
        "features read by the gi client"
    );

    // `vservo cameras` lists it, `vservo capture` records it.
    let (ok, out, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).arg("cameras"));
    assert!(
        ok && out.contains(&format!("aravis:{id}")) && out.contains("VCPIX"),
        "{out} {err}"
    );
    let mcap = dir.path().join("capture.mcap");
    let (ok, out, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "capture",
        "--camera",
        &format!("aravis:{id}"),
        "--frames",
        "10",
        "--out",
        mcap.to_str().unwrap(),
    ]));
    assert!(ok, "capture: {err}");
    assert!(
        out.contains("10 frames 640x480 Mono8")
            && out.contains("stamps increasing")
            && out.contains("dropped 0"),
        "{out}"
    );
    let size = std::fs::metadata(&mcap).unwrap().len();
    assert!(size > 2_000, "recording of {size} bytes");

    // Mono8 and BayerRG8 of the same view: the mosaic carries the grey level of each pixel in
    // the channel of its site (R at even rows and columns), which the demosaiced image keeps.
    let mono = grab(id, "Mono8").to_gray();
    let bayer = match grab(id, "BayerRG8") {
        vservo_vision::FrameImage::Rgb(c) => c,
        other => panic!("BayerRG8 decoded to {other:?}"),
    };
    let mut checked = 0;
    for y in 0..480u32 {
        for x in 0..640u32 {
            let ch = match (y % 2, x % 2) {
                (0, 0) => 0,
                (1, 1) => 2,
                _ => 1,
            };
            assert_eq!(
                bayer.get_pixel(x, y).0[ch],
                mono.get_pixel(x, y).0[0],
                "pixel ({x}, {y})"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 640 * 480);

    // A second cell with the same serial, and one on the same interface: one-line errors.
    let other = cell_copy(dir.path(), "kr210_apriltag.toml", "");
    for (serial, expect) in [
        ("VCPIX", "already on the network"),
        ("VCTWO", "another GigE Vision device"),
    ] {
        let (ok, _, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
            "virtual-cell",
            "--cell",
            other.to_str().unwrap(),
            "--camera-serial",
            serial,
            "--duration-s",
            "1",
        ]));
        assert!(!ok, "a second cell ({serial}) started");
        assert!(
            err.trim().lines().count() == 1 && err.contains(expect),
            "{err}"
        );
    }
    // A MotoROS port in use.
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = busy.local_addr().unwrap().port().to_string();
    let (ok, _, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "virtual-cell",
        "--cell",
        other.to_str().unwrap(),
        "--camera-serial",
        "VCTHREE",
        "--interface",
        "127.0.0.2",
        "--motoros-port",
        &port,
        "--duration-s",
        "1",
    ]));
    assert!(
        !ok && err.trim().lines().count() == 1 && err.contains(&port),
        "{err}"
    );
    let (ok, _, _) = cell.stop();
    assert!(ok);
}

/// Runs `vservo virtual-cell --cell FILE --duration-s 1` on a bad cell: exits non-zero with one
/// line naming `expect`. (These fail while reading the file, before anything listens.)
fn bad_cell(file: &Path, expect: &str) {
    let (ok, out, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "virtual-cell",
        "--cell",
        file.to_str().unwrap(),
        "--duration-s",
        "1",
    ]));
    assert!(!ok, "{} was accepted: {out}", file.display());
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains(expect), "expected `{expect}` in {err}");
}

#[test]
fn bad_cell_files_give_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    bad_cell(
        &dir.path().join("missing.toml"),
        "missing.toml: cannot read",
    );
    let good = std::fs::read_to_string(cell_copy(dir.path(), "kr210_apriltag.toml", "")).unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        ("malformed", "[robot\nurdf = 1".into(), "line 1"),
        (
            "unknown_key",
            good.replace("[camera]", "[camera]\nexposure = 3"),
            "unknown field `exposure`",
        ),
        (
            "unknown_section",
            format!("{good}\n[lights]\nx = 1\n"),
            "unknown field `lights`",
        ),
        (
            "missing_urdf",
            good.replace("kr210l150.urdf", "nope.urdf"),
            "nope.urdf",
        ),
        (
            "unknown_link",
            good.replace("\"tool0\"", "\"tool9\""),
            "tool9",
        ),
        (
            "bad_joints",
            good.replace("start_joints_rad = [0.0, -0.5", "start_joints_rad = [-0.5"),
            "start_joints_rad: 5 values",
        ),
        (
            "missing_info",
            good.replace("vga.yaml", "nope.yaml"),
            "nope.yaml",
        ),
        (
            "no_mount_pose",
            good.replace("tip_from_cam", "world_from_cam"),
            "needs tip_from_cam",
        ),
        (
            "bad_fps",
            good.replace("fps = 30.0", "fps = -3.0"),
            "fps = -3",
        ),
        (
            "bad_tag_size",
            good.replace("size_m = 0.1", "size_m = 0.0"),
            "size_m = 0",
        ),
        ("bad_family", good.replace("tag36h11", "tag99h9"), "tag99h9"),
        (
            "unknown_fault",
            format!("{good}\n[[faults]]\nkind = \"fire\"\nat_s = 1.0\n"),
            "unknown variant `fire`",
        ),
        (
            "fault_at_negative",
            format!("{good}\n[[faults]]\nkind = \"camera_stop\"\nat_s = -1.0\n"),
            "[[faults]] 1 (camera_stop): at_s = -1",
        ),
        (
            "fault_zero_length",
            format!("{good}\n[[faults]]\nkind = \"cover_target\"\nat_s = 1.0\nfor_s = 0.0\n"),
            "for_s = 0 must be finite and > 0",
        ),
        (
            "stale_without_age",
            format!("{good}\n[[faults]]\nkind = \"stale_stamps\"\nat_s = 1.0\n"),
            "age_s is missing",
        ),
        (
            "age_on_cover",
            format!("{good}\n[[faults]]\nkind = \"cover_target\"\nat_s = 1.0\nage_s = 0.2\n"),
            "age_s is for kind = \"stale_stamps\"",
        ),
        (
            "controller_stop_without_rsi",
            format!("{good}\n[[faults]]\nkind = \"controller_stop\"\nat_s = 1.0\n"),
            "controller_stop needs the RSI controller",
        ),
    ];
    for (name, text, expect) in cases {
        let p = dir.path().join(format!("{name}.toml"));
        std::fs::write(&p, text).unwrap();
        bad_cell(&p, expect);
    }
    // A camera_info that is not one.
    let info = dir.path().join("broken.yaml");
    std::fs::write(&info, "image_width: 640\n").unwrap();
    let p = dir.path().join("broken_info.toml");
    std::fs::write(
        &p,
        good.replace(
            &root().join("examples/cells/vga.yaml").display().to_string(),
            info.to_str().unwrap(),
        ),
    )
    .unwrap();
    bad_cell(&p, "image_height");
}

#[test]
fn a_markers_target_held_by_the_robot_seen_by_a_fixed_camera() {
    use vservo::cell::{Cell, CellImage, CellView};
    let dir = tempfile::tempdir().unwrap();
    let cells = root().join("examples/cells");
    // The SDA5F holds a marker plate under a fixed camera 0.5 m above its tool (eye-to-hand).
    let text = format!(
        r#"[robot]
urdf = "{urdf}"
base_link = "base_link"
tip_link = "arm_right_link_tool0"
start_joints_rad = [0.0, -0.1795, 0.9553, 1.1365, -0.5313, -0.4587, -1.5143, 0.6482]
[camera]
info = "{info}"
mount = "eye_to_hand"
world_from_cam = [0.462664, -0.232029, 1.49, 0.0, 3.14159265358979, 0.0]
fps = 30.0
[target]
kind = "markers"
tip_from_target = [0.0, 0.0, 0.0, 3.14159265358979, 0.0, 0.0]
[scene]
noise_sigma_grey = 0.0
table_z_m = 0.0
table_square_m = 0.05
"#,
        urdf = root().join("control/urdf/sda5f.urdf").display(),
        info = cells.join("vga.yaml").display()
    );
    let p = dir.path().join("markers.toml");
    std::fs::write(&p, text).unwrap();
    let cell = Cell::load(&p).unwrap();
    let view = CellView::new(cell.clone()).unwrap();
    let q0 = DVector::from_vec(cell.start_q.clone());
    let (img, truth) = view.render(&q0, 1).unwrap();
    let CellImage::Rgb(rgb) = img else {
        panic!("markers render in colour")
    };
    assert!(truth.all_visible, "{:?}", truth.features_px);
    assert_eq!(truth.features_px.len(), 4);
    // Every true centroid shows the marker's red, and the camera is 0.5 m above the plate.
    for f in &truth.features_px {
        let [u, v] = f.unwrap();
        let px = rgb.get_pixel(u.round() as u32, v.round() as u32).0;
        assert!(
            px[0] > 150 && px[1] < 80 && px[2] < 80,
            "pixel at {u:.1},{v:.1} is {px:?}"
        );
    }
    assert!(
        (truth.cam_from_target[2] - 0.5).abs() < 0.01,
        "{:?}",
        truth.cam_from_target
    );
    // The plate moves with the tool: turning the last axis rotates the markers in the image.
    let mut q1 = q0.clone();
    q1[7] += 0.3;
    let (_, t1) = view.render(&q1, 2).unwrap();
    let moved = truth
        .features_px
        .iter()
        .zip(&t1.features_px)
        .map(|(a, b)| (a.unwrap()[0] - b.unwrap()[0]).hypot(a.unwrap()[1] - b.unwrap()[1]))
        .fold(0.0, f64::max);
    assert!(moved > 5.0, "markers moved {moved:.2} px");
}

/// A measurement, not a check (on a quiet machine):
/// `cargo test --test virtual_cell -- --ignored --nocapture soak`. The KR210 cell at
/// 640x480, 30 fps, for 60 s, while the RSI driver streams a slow joint motion to the fake KR C4
/// and the client decodes every frame; prints the cell's summary and the client's counters.
#[test]
#[ignore]
fn soak_60_s_at_30_fps_with_the_rsi_controller() {
    if !live_common::isolated("soak_60_s_at_30_fps_with_the_rsi_controller") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let cell_file = root().join("examples/cells/kr210_apriltag.toml");
    let chain = load_urdf_chain(
        &root().join("control/urdf/kr210l150.urdf"),
        "base_link",
        "tool0",
    )
    .unwrap();
    let mut driver = RsiDriver::bind("127.0.0.1:0", chain, RsiConfig::default()).unwrap();
    let target = driver.local_addr().to_string();
    let mut cell = CellProcess::start(&[
        "--cell",
        cell_file.to_str().unwrap(),
        "--camera-serial",
        "VCSOAK",
        "--rsi-target",
        &target,
    ]);
    cell.wait_camera("Aravis-Fake-VCSOAK");
    driver.wait_running(10.0).unwrap();
    let mut camera = AravisCamera::open(
        &AravisSelector::Id("Aravis-Fake-VCSOAK".into()),
        &CameraSettings::default(),
    )
    .unwrap();
    let t0 = Instant::now();
    let mut frames = 0u64;
    while t0.elapsed().as_secs_f64() < 60.0 {
        let t = t0.elapsed().as_secs_f64();
        let w = 0.02 * (t * 0.5).sin();
        driver
            .command_joint_velocities(&DVector::from_vec(vec![w, 0.0, 0.0, 0.0, 0.0, 5.0 * w]))
            .unwrap();
        let f = camera.next_live().unwrap().unwrap();
        let _ = f.frame.image.to_gray();
        frames += 1;
    }
    let wall = t0.elapsed().as_secs_f64();
    driver.stop().unwrap();
    let c = camera.counters();
    drop(camera);
    let (ok, stdout, _) = cell.stop();
    assert!(ok);
    eprintln!(
        "client: {frames} frames in {wall:.1} s ({:.2} fps), {} dropped, {} incomplete",
        frames as f64 / wall,
        c.dropped,
        c.incomplete
    );
    eprintln!("{}", stdout.trim());
}

/// The goal of the servo tests: the camera 0.35 m in front of the tag, facing it.
const GOAL: [f64; 6] = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0];

/// Start joints of the KR210 whose flange camera is `offset_deg` (about a seeded random axis
/// through the tag centre) and then `offset_mm` (seeded random direction) away from the goal pose,
/// by IK from the example cell's start.
fn kr210_start(seed: u64, offset_mm: f64, offset_deg: f64) -> Vec<f64> {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut unit = || {
        let v: Vector3<f64> = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        v / v.norm().max(1e-9)
    };
    let (dt, dr) = (unit() * offset_mm * 1e-3, unit() * offset_deg.to_radians());
    let pose = |r: [f64; 6]| {
        Isometry3::from_parts(
            Translation3::new(r[0], r[1], r[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(r[3], r[4], r[5])),
        )
    };
    let world_from_target = pose([1.25054, 0.0, 1.161974, 0.0, std::f64::consts::PI, 0.0]);
    // The camera orbits the tag centre by `dr` (so the tag stays in view), then moves by `dt`.
    let target_from_cam_goal = pose(GOAL).inverse();
    let orbit = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_scaled_axis(dr),
    );
    let start = world_from_target
        * orbit
        * target_from_cam_goal
        * Isometry3::from_parts(Translation3::from(dt), UnitQuaternion::identity());
    let chain = load_urdf_chain(
        &root().join("control/urdf/kr210l150.urdf"),
        "base_link",
        "tool0",
    )
    .unwrap();
    let seed_q = DVector::from_vec(vec![0.0, -0.5, 0.5, 0.0, 1.5708, 0.0]);
    let q = vservo_control::solve_ik(
        &chain,
        &start,
        &seed_q,
        &vservo_control::IkOptions::default(),
    )
    .unwrap();
    q.iter().copied().collect()
}

fn servo_task(dir: &Path, rsi: &str, camera_id: &str, extra_law: &str) -> PathBuf {
    let text = format!(
        r#"[robot]
urdf = "{urdf}"
base_link = "base_link"
tip_link = "tool0"
url = "rsi://{rsi}"
[camera]
source = "aravis:{camera_id}"
info = "{info}"
mount = "eye_in_hand"
tip_from_cam = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[target]
kind = "apriltag"
family = "tag36h11"
id = 0
size_m = 0.1
[goal]
cam_from_target = {goal:?}
[law]
kind = "ibvs"
gain = 1.0
depth = "current"
converge_px = 0.4
converge_frames = 60
max_joint_speed_fraction = 0.5
{extra_law}
"#,
        urdf = root().join("control/urdf/kr210l150.urdf").display(),
        info = root().join("examples/cells/vga.yaml").display(),
        goal = GOAL,
    );
    let p = dir.join("task.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Pose error of a truth line's `cam_from_target` against the goal: (mm, deg).
fn goal_error(line: &serde_json::Value) -> (f64, f64) {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    let r: Vec<f64> = line["cam_from_target"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let pose = |r: &[f64]| {
        Isometry3::from_parts(
            Translation3::new(r[0], r[1], r[2]),
            UnitQuaternion::from_scaled_axis(Vector3::new(r[3], r[4], r[5])),
        )
    };
    let e = pose(&GOAL).inverse() * pose(&r);
    (
        e.translation.vector.norm() * 1e3,
        e.rotation.angle().to_degrees(),
    )
}

/// A copy of the example KR210 cell in `dir` with `[scene]` `scene`, starting at joints `q0`.
fn kr210_cell_at(dir: &Path, q0: &[f64], scene: &str) -> PathBuf {
    cell_at(dir, "kr210_apriltag.toml", q0, scene)
}

/// A copy of example cell `example` in `dir` with `[scene]` `scene`, starting at joints `q0`.
fn cell_at(dir: &Path, example: &str, q0: &[f64], scene: &str) -> PathBuf {
    let base = cell_copy(dir, example, scene);
    let text = std::fs::read_to_string(&base).unwrap();
    let start_line = text
        .lines()
        .find(|l| l.starts_with("start_joints_rad"))
        .unwrap()
        .to_string();
    std::fs::write(
        &base,
        text.replace(&start_line, &format!("start_joints_rad = {q0:?}")),
    )
    .unwrap();
    base
}

/// What a servo session against the cell is made of.
struct Session {
    seed: u64,
    mm: f64,
    deg: f64,
    /// Appended to the cell file (`[[faults]]`).
    cell_extra: String,
    /// Appended to the task's `[law]` section.
    law_extra: String,
    /// Edits the task file text (miscalibration).
    task_edit: fn(String) -> String,
    /// The goal: `cam_from_target` (None) or a taught file.
    desired: Option<PathBuf>,
}

impl Session {
    fn new(seed: u64, mm: f64, deg: f64) -> Self {
        Self {
            seed,
            mm,
            deg,
            cell_extra: String::new(),
            law_extra: String::new(),
            task_edit: |t| t,
            desired: None,
        }
    }
}

/// What a session left: the servo's summary and run folder, the cell's output and truth.
struct SessionResult {
    ok: bool,
    stdout: String,
    stderr: String,
    summary: serde_json::Value,
    run: PathBuf,
    cell_out: String,
    truth: Vec<serde_json::Value>,
    _dir: tempfile::TempDir,
}

/// Starts the cell (KR210, RSI) at the session's start pose, runs `vservo servo` on it, stops
/// the cell.
fn servo_session(s: &Session) -> SessionResult {
    let dir = tempfile::tempdir().unwrap();
    let q0 = kr210_start(s.seed, s.mm, s.deg);
    let base = kr210_cell_at(
        dir.path(),
        &q0,
        "noise_sigma_grey = 1.0\nblur_sigma_px = 1.0\n",
    );
    let text = std::fs::read_to_string(&base).unwrap();
    std::fs::write(&base, text + &s.cell_extra).unwrap();
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let rsi = format!("127.0.0.1:{port}");
    let truth = dir.path().join("truth.jsonl");
    let serial = format!("VCS{}", s.seed);
    let id = format!("Aravis-Fake-{serial}");
    let mut cell = CellProcess::start(&[
        "--cell",
        base.to_str().unwrap(),
        "--camera-serial",
        &serial,
        "--rsi-target",
        &rsi,
        "--truth-out",
        truth.to_str().unwrap(),
    ]);
    cell.wait_camera(&id);
    let mut task_text =
        std::fs::read_to_string(servo_task(dir.path(), &rsi, &id, &s.law_extra)).unwrap();
    if let Some(d) = &s.desired {
        let goal_line = task_text
            .lines()
            .find(|l| l.starts_with("cam_from_target"))
            .unwrap()
            .to_string();
        task_text = task_text.replace(
            &goal_line,
            &format!("desired = {:?}", d.display().to_string()),
        );
    }
    let task = dir.path().join("task.toml");
    std::fs::write(&task, (s.task_edit)(task_text)).unwrap();
    let out = dir.path().join("run");
    let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "servo",
        "--task",
        task.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--duration-s",
        "40",
    ]));
    let (cell_ok, cell_out, cell_err) = cell.stop();
    assert!(cell_ok, "{cell_err}");
    let summary = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    let truth = vservo::cell::truth::read_truth(&truth).unwrap();
    SessionResult {
        ok,
        stdout,
        stderr,
        summary,
        run: out,
        cell_out,
        truth,
        _dir: dir,
    }
}

/// One servo run against the cell: (summary.json, true final error mm, deg, cell summary line).
fn servo_trial(seed: u64, mm: f64, deg: f64) -> (serde_json::Value, f64, f64, String) {
    let r = servo_session(&Session::new(seed, mm, deg));
    assert_converged(&r, seed)
}

/// The session converged: (summary.json, true final error mm, deg, cell summary line).
fn assert_converged(r: &SessionResult, seed: u64) -> (serde_json::Value, f64, f64, String) {
    assert!(r.ok, "servo failed: {} {}", r.stdout, r.stderr);
    let summary = r.summary.clone();
    if summary["converged"] != true {
        let steps = std::fs::read_to_string(r.run.join("steps.csv")).unwrap();
        let rows: Vec<&str> = steps.lines().collect();
        let every: Vec<&str> = rows
            .iter()
            .step_by((rows.len() / 40).max(1))
            .copied()
            .collect();
        panic!(
            "seed {seed} did not converge: {summary}\n{}",
            every.join("\n")
        );
    }
    let (e_mm, e_deg) = goal_error(r.truth.last().unwrap());
    eprintln!(
        "seed {seed}: converged in {} frames ({:.1} s), {:.3} px; true error {e_mm:.3} mm {e_deg:.3} deg; latency capture->command p50/p99 {:.1}/{:.1} ms; {} frames dropped",
        summary["steps"], summary["sim_time_s"].as_f64().unwrap(), summary["final_feature_error_px"].as_f64().unwrap(),
        summary["latency_capture_to_command_ms_p50"].as_f64().unwrap(), summary["latency_capture_to_command_ms_p99"].as_f64().unwrap(),
        summary["frames_dropped"]
    );
    (summary, e_mm, e_deg, r.cell_out.clone())
}

/// Eye-in-hand IBVS on an AprilTag, KR210 over RSI: converges to < 0.5 px and within 1 mm /
/// 0.2 deg of the goal (the cell's truth), without a violation at the controller. The tilt of a
/// 171 px tag traded against a translation hardly shows in its four corners (0.2 deg moves them
/// by about 0.08 px), so it settles after the image error does: the tasks ask for the error
/// under 0.4 px for 60 frames (2 s; with 20 frames the tuning seeds 901-903 ended 0.10-0.17 deg
/// off, with 60 frames 0.03-0.04 deg). Seeds 1 and 2 here (the suite's time; tuning seeds of
/// the gains); ten evaluation seeds with `servo_ten_seeded_starts`.
#[test]
fn servo_converges_on_the_kr210_over_rsi_from_seeded_starts() {
    if !live_common::isolated("servo_converges_on_the_kr210_over_rsi_from_seeded_starts") {
        return;
    }
    let _lock = one_cell_at_a_time();
    for (seed, mm, deg) in [(1u64, 45.0, 15.0), (2, 60.0, 20.0)] {
        let (summary, e_mm, e_deg, cell_out) = servo_trial(seed, mm, deg);
        let final_px = summary["final_feature_error_px"].as_f64().unwrap();
        assert!(final_px < 0.5, "{final_px} px");
        assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
        assert!(
            e_mm < 1.0 && e_deg < 0.2,
            "seed {seed}: true final error {e_mm:.3} mm {e_deg:.3} deg"
        );
    }
}

/// A measurement (ten seeded starts 30-60 mm / 10-20 deg from the goal, evaluation seeds
/// 1101-1110, never used for tuning): `cargo test --test virtual_cell -- --ignored --nocapture
/// servo_ten`.
#[test]
#[ignore]
fn servo_ten_seeded_starts() {
    if !live_common::isolated("servo_ten_seeded_starts") {
        return;
    }
    let _lock = one_cell_at_a_time();
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1101);
    let mut worst = (0.0f64, 0.0f64);
    for seed in 1101..1111u64 {
        let (mm, deg) = (rng.gen_range(30.0..60.0), rng.gen_range(10.0..20.0));
        let (summary, e_mm, e_deg, cell_out) = servo_trial(seed, mm, deg);
        assert!(summary["final_feature_error_px"].as_f64().unwrap() < 0.5);
        assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
        worst = (worst.0.max(e_mm), worst.1.max(e_deg));
    }
    assert!(worst.0 < 1.0 && worst.1 < 0.2, "worst {worst:?}");
    eprintln!(
        "worst true error over 10 starts: {:.3} mm {:.3} deg",
        worst.0, worst.1
    );
}

#[test]
fn bad_task_files_give_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read_to_string(servo_task(
        dir.path(),
        "127.0.0.1:49152",
        "Aravis-Fake-X",
        "",
    ))
    .unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "unknown_key",
            good.replace("[law]", "[law]\nspeed = 3"),
            "unknown field `speed`",
        ),
        (
            "bad_url",
            good.replace("rsi://127.0.0.1:49152", "tcp://robot"),
            "expected rsi://HOST:PORT",
        ),
        (
            "unknown_link",
            good.replace("\"tool0\"", "\"tool7\""),
            "tool7",
        ),
        (
            "missing_info",
            good.replace("vga.yaml", "nope.yaml"),
            "nope.yaml",
        ),
        (
            "hand_eye_file",
            good.replace(
                "tip_from_cam = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
                "tip_from_cam = \"he.yaml\"",
            ),
            "he.yaml",
        ),
        (
            "bad_gain",
            good.replace("gain = 1.0", "gain = -1.0"),
            "gains must be finite",
        ),
        (
            "goal_behind",
            good.replace(
                "cam_from_target = [0.0, 0.0, 0.35,",
                "cam_from_target = [0.0, 0.0, -0.35,",
            ),
            "z > 0",
        ),
        (
            "eye_to_hand_without_pose",
            good.replace("mount = \"eye_in_hand\"", "mount = \"eye_to_hand\""),
            "needs base_from_cam",
        ),
        (
            "markers_without_colour",
            good.replace(
                "kind = \"apriltag\"\nfamily = \"tag36h11\"\nid = 0\nsize_m = 0.1",
                "kind = \"markers\"\nhalf_side_m = 0.03",
            ),
            "needs hsv_low and hsv_high",
        ),
        (
            "unknown_target",
            good.replace("kind = \"apriltag\"", "kind = \"qr\""),
            "kind = \"qr\"",
        ),
        (
            "group_on_rsi",
            good.replace("[camera]", "motoros_group = 1\n[camera]"),
            "motoros_group is for motoros://",
        ),
        (
            "bad_decimate",
            good.replace("size_m = 0.1", "size_m = 0.1\ndecimate = 0.5"),
            "decimate = 0.5",
        ),
        (
            "missing_desired",
            good.replace(
                "cam_from_target = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0]",
                "desired = \"nope.json\"",
            ),
            "nope.json: cannot read",
        ),
        (
            "sim_without_start",
            good.replace("url = \"rsi://127.0.0.1:49152\"", "url = \"sim\""),
            "url = \"sim\" needs start_joints_rad",
        ),
        (
            "sim_start_wrong_length",
            good.replace(
                "url = \"rsi://127.0.0.1:49152\"",
                "url = \"sim\"\nstart_joints_rad = [0.0, 0.0]",
            ),
            "start_joints_rad has 2 values for the 6 joints",
        ),
        (
            "start_joints_on_rsi",
            good.replace(
                "url = \"rsi://127.0.0.1:49152\"",
                "url = \"rsi://127.0.0.1:49152\"\nstart_joints_rad = [0.0, 0.0]",
            ),
            "start_joints_rad is for url = \"sim\"",
        ),
        (
            "uncalibrated_bad_control",
            good.replace(
                "kind = \"ibvs\"",
                "kind = \"uncalibrated\"\ncontrol = \"transpose\"",
            )
            .replace("gain = 1.0\n", "")
            .replace("depth = \"current\"\n", ""),
            "control = \"transpose\": expected",
        ),
        (
            "ibvs_gain_on_uncalibrated",
            good.replace("kind = \"ibvs\"", "kind = \"uncalibrated\"")
                .replace("depth = \"current\"\n", ""),
            "gain is for kind = \"ibvs\"",
        ),
        (
            "ibvs_depth_on_uncalibrated",
            good.replace("kind = \"ibvs\"", "kind = \"uncalibrated\"")
                .replace("gain = 1.0\n", ""),
            "depth is for kind = \"ibvs\"",
        ),
        (
            "uncalibrated_key_on_ibvs",
            good.replace("[law]", "[law]\nk1 = 1e-6"),
            "k1 is for kind = \"uncalibrated\"",
        ),
        (
            "both_goals",
            good.replace(
                "cam_from_target = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0]",
                "cam_from_target = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0]\ndesired = \"d.json\"",
            ),
            "not both",
        ),
    ];
    for (name, text, expect) in cases {
        let p = dir.path().join(format!("{name}.toml"));
        std::fs::write(&p, text).unwrap();
        let (ok, _, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
            "servo",
            "--task",
            p.to_str().unwrap(),
        ]));
        assert!(!ok, "{name} was accepted");
        assert_eq!(err.trim().lines().count(), 1, "{name}: {err}");
        assert!(err.contains(expect), "{name}: expected `{expect}` in {err}");
    }
    // A hand-eye YAML without the key `vservo calib hand-eye` writes.
    std::fs::write(
        dir.path().join("he.yaml"),
        "base_from_cam:\n  translation_m: [0, 0, 0]\n",
    )
    .unwrap();
    let p = dir.path().join("he_key.toml");
    std::fs::write(
        &p,
        good.replace(
            "tip_from_cam = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
            "tip_from_cam = \"he.yaml\"",
        ),
    )
    .unwrap();
    let (ok, _, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "servo",
        "--task",
        p.to_str().unwrap(),
    ]));
    assert!(!ok && err.contains("gripper_from_cam"), "{err}");
    // A desired file taught on another target, and one that is not a desired file.
    let desired = dir.path().join("other.json");
    std::fs::write(
        &desired,
        r#"{"kind":"vservo.desired","target":"apriltag tag36h11 id 5 size 0.1 m","points_px":[[1,2],[3,4],[5,6],[7,8]],"spread_px":[0,0,0,0],"depths_m":[0.3,0.3,0.3,0.3],"joints_rad":[0,0,0,0,0,0],"stamp_ns":1,"frames":2}"#,
    )
    .unwrap();
    std::fs::write(dir.path().join("junk.json"), "{\"kind\": 3}").unwrap();
    for (file, expect) in [
        ("other.json", "taught on apriltag tag36h11 id 5"),
        ("junk.json", "the file of `vservo teach`"),
    ] {
        let p = dir.path().join("desired_task.toml");
        std::fs::write(
            &p,
            good.replace(
                "cam_from_target = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0]",
                &format!("desired = {file:?}"),
            ),
        )
        .unwrap();
        let (ok, _, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
            "servo",
            "--task",
            p.to_str().unwrap(),
        ]));
        assert!(!ok, "{file} was accepted");
        assert_eq!(err.trim().lines().count(), 1, "{file}: {err}");
        assert!(err.contains(expect), "{file}: expected `{expect}` in {err}");
    }
    // A task without a goal can teach, not servo.
    let p = dir.path().join("no_goal.toml");
    std::fs::write(
        &p,
        good.replace(
            "[goal]\ncam_from_target = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0]\n",
            "",
        ),
    )
    .unwrap();
    let (ok, _, err) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "servo",
        "--task",
        p.to_str().unwrap(),
    ]));
    assert!(!ok && err.contains("no [goal]"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

/// The `virtual-cell fault:` lines of the cell's output.
fn fault_reports(cell_out: &str) -> Vec<serde_json::Value> {
    cell_out
        .lines()
        .filter_map(|l| l.strip_prefix("virtual-cell fault: "))
        .map(|j| serde_json::from_str(j).unwrap())
        .collect()
}

/// steps.csv of a run folder, one map per row.
fn steps_rows(run: &Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(run.join("steps.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect()
}

/// The run folder is complete: summary, steps, plots, and a finished run.mcap (it has its
/// summary section) holding every recorded step.
fn check_run_folder(r: &SessionResult) {
    for f in [
        "summary.json",
        "steps.csv",
        "plots/error.png",
        "plots/latency.png",
        "run.mcap",
    ] {
        assert!(r.run.join(f).is_file(), "{f} is missing");
    }
    let mcap = vservo_datasets::mcap::McapFile::open(r.run.join("run.mcap")).unwrap();
    let info = mcap.info().unwrap();
    assert_eq!(
        info.mode,
        vservo_datasets::mcap::ReadMode::Indexed,
        "run.mcap was not finished"
    );
    let count = |topic: &str| {
        info.topics
            .iter()
            .find(|t| t.topic == topic)
            .map_or(0, |t| t.message_count)
    };
    let recorded = r.summary["recorded_steps"].as_u64().unwrap();
    assert!(recorded > 0);
    assert_eq!(count("/vservo/robot/joint_commands"), recorded);
    assert_eq!(count("/camera/annotations"), recorded);
    let frames = count("/camera/image_raw");
    assert!(frames > 0 && frames <= recorded, "{frames} frames");
    assert_eq!(r.summary["recording_dropped"], 0, "{}", r.summary);
}

/// The single fault report of a session, with the robot at rest within `bound_ms` of its start.
fn check_at_rest(r: &SessionResult, kind: &str, bound_ms: f64) -> serde_json::Value {
    let faults = fault_reports(&r.cell_out);
    assert_eq!(faults.len(), 1, "{}", r.cell_out);
    let f = faults[0].clone();
    assert_eq!(f["kind"], kind);
    let rest = f["at_rest_after_ms"]
        .as_f64()
        .unwrap_or_else(|| panic!("the robot did not come to rest: {f}"));
    assert!(
        rest <= bound_ms,
        "{kind}: at rest {rest:.1} ms after the fault, bound {bound_ms:.1} ms: {f}"
    );
    assert_eq!(summary_violations(&r.cell_out), 0, "{}", r.cell_out);
    eprintln!(
        "{kind}: robot at rest {rest:.1} ms after the fault (bound {bound_ms:.1} ms, {:.3} rad/s at its start); status: {}",
        f["speed_at_onset_rad_s"].as_f64().unwrap_or(f64::NAN),
        r.summary["status"]
    );
    f
}

/// The camera period the servo saw: the median interval of its frames, ms (the example cell's
/// 30 fps, or less when rendering falls behind on a loaded machine).
fn period_ms(r: &SessionResult) -> f64 {
    let t: Vec<f64> = steps_rows(&r.run)
        .iter()
        .map(|row| row["t_s"].parse::<f64>().unwrap())
        .collect();
    let mut d: Vec<f64> = t
        .windows(2)
        .map(|w| (w[1] - w[0]) * 1e3)
        .filter(|d| *d > 0.0)
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}
/// The safety layer's default acceleration limit, rad/s².
const ACCEL_RAD_S2: f64 = 5.0;

/// The bound on the time to rest after a fault the servo sees in the next frame: that frame's
/// period and latency (p99), the deceleration from the speed at the fault, and sampling (the
/// cell's motion monitor, 10 ms; two RSI cycles).
fn reaction_bound_ms(r: &SessionResult, extra_periods: f64) -> f64 {
    let f = &fault_reports(&r.cell_out)[0];
    let v = f["speed_at_onset_rad_s"].as_f64().unwrap_or(0.0);
    let p99 = r.summary["latency_capture_to_command_ms_p99"]
        .as_f64()
        .unwrap();
    (1.0 + extra_periods) * period_ms(r) + p99 + 1e3 * v / ACCEL_RAD_S2 + 30.0
}

/// A fault test's session: in its network namespace (`None` in the parent process), KR210 over
/// RSI from 50 mm / 15 deg (seed `seed`), the cell with `[[faults]]` `fault`, the task's `[law]`
/// plus `law_extra`; the servo exited cleanly with a status containing `status`.
fn fault_session(
    name: &str,
    seed: u64,
    fault: &str,
    law_extra: &str,
    status: &str,
) -> Option<SessionResult> {
    if !live_common::isolated(name) {
        return None;
    }
    let _lock = one_cell_at_a_time();
    let mut s = Session::new(seed, 50.0, 15.0);
    s.cell_extra = format!("[[faults]]\n{fault}");
    s.law_extra = law_extra.into();
    let r = servo_session(&s);
    assert!(r.ok, "{} {}", r.stdout, r.stderr);
    let got = r.summary["status"].as_str().unwrap();
    assert!(
        got.contains(status),
        "{got}: {} (cell: {})",
        r.summary,
        r.cell_out
    );
    Some(r)
}

/// Covered for 0.5 s mid-run (the task's `lost_timeout_s` 0.3 s): every covered frame the servo
/// got was answered with zero, the robot came to rest, the run ends `target lost`, and the run
/// folder is complete.
#[test]
fn servo_stops_when_the_target_is_covered() {
    // Unseen for 0.3 s is lost (0.5 s, the default, is the length of the cover).
    let Some(r) = fault_session(
        "servo_stops_when_the_target_is_covered",
        3,
        "kind = \"cover_target\"\nat_s = 1.5\nfor_s = 0.5\n",
        "lost_timeout_s = 0.3\n",
        "target lost",
    ) else {
        return;
    };
    let covered: std::collections::HashSet<u64> = r
        .truth
        .iter()
        .filter(|l| l["covered"] == true)
        .map(|l| l["frame_id"].as_u64().unwrap())
        .collect();
    let rows = steps_rows(&r.run);
    let on_covered: Vec<_> = rows
        .iter()
        .filter(|row| covered.contains(&row["frame_id"].parse::<u64>().unwrap()))
        .collect();
    assert!(!on_covered.is_empty(), "the servo got no covered frame");
    for row in &on_covered {
        assert_eq!(row["action"], "zero: target not seen", "{row:?}");
        assert_eq!(row["max_qdot_rad_s"].parse::<f64>().unwrap(), 0.0);
    }
    // No frame after the first covered one was servoed on.
    let first = rows
        .iter()
        .position(|row| covered.contains(&row["frame_id"].parse::<u64>().unwrap()))
        .unwrap();
    assert!(rows[first..].iter().all(|row| row["action"] != "servo"));
    let bound = reaction_bound_ms(&r, 0.0);
    check_at_rest(&r, "cover_target", bound);
    check_run_folder(&r);
}

/// Covered for 0.3 s with `resume_after_loss`: the robot waits, then converges.
#[test]
fn servo_resumes_after_a_short_cover_when_told_to() {
    if !live_common::isolated("servo_resumes_after_a_short_cover_when_told_to") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let mut s = Session::new(4, 50.0, 15.0);
    s.cell_extra = "[[faults]]\nkind = \"cover_target\"\nat_s = 1.5\nfor_s = 0.3\n".into();
    s.law_extra = "resume_after_loss = true\n".into();
    let r = servo_session(&s);
    let (summary, e_mm, e_deg, _) = assert_converged(&r, 4);
    let events = summary["events"].to_string();
    assert!(
        events.contains("not seen") && events.contains("seen again"),
        "{events}"
    );
    assert!(summary["frames_without_target"].as_u64().unwrap() >= 3);
    assert!(e_mm < 1.0 && e_deg < 0.5, "{e_mm} mm {e_deg} deg");
    check_run_folder(&r);
}

/// The camera stops delivering: zero is commanded when a frame is 1.5 periods late, the robot
/// comes to rest, the run ends `camera stopped`.
#[test]
fn servo_stops_when_the_camera_stops() {
    let Some(r) = fault_session(
        "servo_stops_when_the_camera_stops",
        5,
        "kind = \"camera_stop\"\nat_s = 1.5\n",
        "",
        "camera stopped",
    ) else {
        return;
    };
    let events = r.summary["events"].as_array().unwrap();
    let gap = events
        .iter()
        .find_map(|e| {
            let w = e["what"].as_str()?;
            let ms = w.strip_prefix("zero commanded: no frame for ")?;
            ms.trim_end_matches(" ms").parse::<f64>().ok()
        })
        .unwrap_or_else(|| panic!("no zero command for the gap: {events:?}"));
    let period = period_ms(&r);
    assert!(
        gap <= 2.0 * period,
        "zero commanded {gap} ms after the last frame (camera period {period:.1} ms)"
    );
    let bound = reaction_bound_ms(&r, 1.5);
    check_at_rest(&r, "camera_stop", bound);
    check_run_folder(&r);
}

/// The controller goes silent: the driver reports it, the run ends with a robot error naming it.
#[test]
fn servo_stops_when_the_controller_goes_silent() {
    let Some(r) = fault_session(
        "servo_stops_when_the_controller_goes_silent",
        6,
        "kind = \"controller_stop\"\nat_s = 1.5\n",
        "",
        "controller silent",
    ) else {
        return;
    };
    assert!(r.summary["status"]
        .as_str()
        .unwrap()
        .contains("robot error"));
    // A stopped RSI controller holds the robot where it is.
    check_at_rest(&r, "controller_stop", 30.0);
    check_run_folder(&r);
}

/// Frames stamped 0.5 s in the past: none is servoed on, the robot comes to rest, the run ends
/// `stale frames`.
#[test]
fn servo_stops_on_stale_frames() {
    let Some(r) = fault_session(
        "servo_stops_on_stale_frames",
        7,
        "kind = \"stale_stamps\"\nat_s = 1.5\nage_s = 0.5\n",
        "",
        "stale frames",
    ) else {
        return;
    };
    let stale: std::collections::HashSet<u64> = r
        .truth
        .iter()
        .filter(|l| l["stamp_offset_ns"].as_u64().unwrap() > 0)
        .map(|l| l["frame_id"].as_u64().unwrap())
        .collect();
    let rows = steps_rows(&r.run);
    let on_stale: Vec<_> = rows
        .iter()
        .filter(|row| stale.contains(&row["frame_id"].parse::<u64>().unwrap()))
        .collect();
    assert!(!on_stale.is_empty());
    for row in &on_stale {
        assert!(row["action"].starts_with("zero: frame"), "{row:?}");
        assert!(
            row["frame_age_ms"].parse::<f64>().unwrap() > 400.0,
            "{row:?}"
        );
    }
    assert!(r.summary["frames_stale"].as_u64().unwrap() >= on_stale.len() as u64);
    let bound = reaction_bound_ms(&r, 0.0);
    check_at_rest(&r, "stale_stamps", bound);
    check_run_folder(&r);
}

/// Runs `vservo teach` with the KR210 at the goal of seed `seed`; the desired file and the mean
/// true `cam_from_target` error (mm, deg) of the taught frames against GOAL.
fn teach_at_goal(
    seed: u64,
    out: &Path,
    extra: &[&str],
) -> (bool, String, String, Vec<serde_json::Value>) {
    let dir = tempfile::tempdir().unwrap();
    let q0 = kr210_start(seed, 0.0, 0.0);
    let base = kr210_cell_at(
        dir.path(),
        &q0,
        "noise_sigma_grey = 1.0\nblur_sigma_px = 1.0\n",
    );
    let port = free_udp_port();
    let rsi = format!("127.0.0.1:{port}");
    let truth = dir.path().join("truth.jsonl");
    let serial = format!("VCT{seed}");
    let id = format!("Aravis-Fake-{serial}");
    let mut cell = CellProcess::start(&[
        "--cell",
        base.to_str().unwrap(),
        "--camera-serial",
        &serial,
        "--rsi-target",
        &rsi,
        "--truth-out",
        truth.to_str().unwrap(),
    ]);
    cell.wait_camera(&id);
    let task = servo_task(dir.path(), &rsi, &id, "");
    let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args([
            "teach",
            "--task",
            task.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--frames",
            "20",
        ])
        .args(extra));
    let (cell_ok, _, cell_err) = cell.stop();
    assert!(cell_ok, "{cell_err}");
    let lines = vservo::cell::truth::read_truth(&truth).unwrap();
    (ok, stdout, stderr, lines)
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Teach at the goal, start 50 mm / 15 deg away, servo on the taught features: converges to
/// < 0.5 px, and the true final pose is that of the teaching.
#[test]
fn servo_converges_on_a_taught_goal() {
    if !live_common::isolated("servo_converges_on_a_taught_goal") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let keep = tempfile::tempdir().unwrap();
    let desired = keep.path().join("desired.json");
    let (ok, stdout, stderr, taught_truth) = teach_at_goal(8, &desired, &[]);
    assert!(ok, "teach failed: {stdout} {stderr}");
    assert!(
        stdout.contains("taught apriltag tag36h11 id 0 size 0.1 m over 20 frames"),
        "{stdout}"
    );
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&desired).unwrap()).unwrap();
    assert_eq!(d["points_px"].as_array().unwrap().len(), 4);
    assert!(d["spread_px"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s.as_f64().unwrap() < 0.5));
    // The taught pose: the truth of the frames while teaching (the robot stood still).
    let (t_mm, t_deg) = goal_error(taught_truth.last().unwrap());
    assert!(
        t_mm < 0.01 && t_deg < 0.01,
        "the cell did not stand at the goal: {t_mm} mm {t_deg} deg"
    );
    let mut s = Session::new(9, 50.0, 15.0);
    s.desired = Some(desired.clone());
    let r = servo_session(&s);
    let (summary, e_mm, e_deg, cell_out) = assert_converged(&r, 9);
    assert!(summary["final_feature_error_px"].as_f64().unwrap() < 0.5);
    assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
    eprintln!("taught goal: true final error against the taught pose {e_mm:.3} mm {e_deg:.3} deg");
    assert!(e_mm < 1.0 && e_deg < 0.5, "{e_mm} mm {e_deg} deg");
    check_run_folder(&r);
}

/// Teaching refuses corners that spread more than `--max-spread-px` (here a threshold below the
/// cell's image noise), naming the problem, and writes nothing.
#[test]
fn teach_refuses_a_spread_over_the_threshold() {
    if !live_common::isolated("teach_refuses_a_spread_over_the_threshold") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let keep = tempfile::tempdir().unwrap();
    let desired = keep.path().join("desired.json");
    let (ok, _, stderr, _) = teach_at_goal(14, &desired, &["--max-spread-px", "0.0001"]);
    assert!(!ok, "teach accepted a spread over 0.0001 px");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("the view is not steady"), "{stderr}");
    assert!(!desired.exists());
}

/// Teaching refuses a target that is not fully in view, naming the problem.
#[test]
fn teach_refuses_a_target_out_of_view() {
    if !live_common::isolated("teach_refuses_a_target_out_of_view") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let keep = tempfile::tempdir().unwrap();
    let desired = keep.path().join("desired.json");
    // Seed 10's goal shifted 0.25 m sideways: the tag is cut by the image border or gone.
    let (ok, _, stderr, _) = {
        let dir = tempfile::tempdir().unwrap();
        let q0 = kr210_start(10, 250.0, 0.0);
        let base = kr210_cell_at(dir.path(), &q0, "noise_sigma_grey = 1.0\n");
        let rsi = format!("127.0.0.1:{}", free_udp_port());
        let mut cell = CellProcess::start(&[
            "--cell",
            base.to_str().unwrap(),
            "--camera-serial",
            "VCT10",
            "--rsi-target",
            &rsi,
        ]);
        cell.wait_camera("Aravis-Fake-VCT10");
        let task = servo_task(dir.path(), &rsi, "Aravis-Fake-VCT10", "");
        let out = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
            "teach",
            "--task",
            task.to_str().unwrap(),
            "--out",
            desired.to_str().unwrap(),
        ]));
        let _ = cell.stop();
        (out.0, out.1, out.2, ())
    };
    assert!(!ok, "teach accepted a target out of view");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("the whole target must be in view"),
        "{stderr}"
    );
    assert!(!desired.exists());
}

/// The task's calibration is off (hand-eye 5 mm / 2 deg, focal lengths +3 %; the cell renders
/// with the truth): IBVS still converges in the image (< 0.5 px). The pose it reaches is off by
/// what the wrong model makes of the goal; the numbers are printed for the note.
#[test]
fn servo_converges_in_the_image_with_a_wrong_calibration() {
    if !live_common::isolated("servo_converges_in_the_image_with_a_wrong_calibration") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let mut s = Session::new(11, 50.0, 15.0);
    s.task_edit = |t| {
        kr210_task_with_calibration(
            t,
            "3pct",
            ["618.0, 0.0, 319.5", "0.0, 618.0, 239.5"],
            "[0.003, -0.004, 0.0, 0.0, 0.034907, 0.0]",
        )
    };
    let r = servo_session(&s);
    let (summary, e_mm, e_deg, cell_out) = assert_converged(&r, 11);
    assert!(summary["final_feature_error_px"].as_f64().unwrap() < 0.5);
    assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
    eprintln!("wrong calibration: converged in the image; true final pose error {e_mm:.3} mm {e_deg:.3} deg");
}

/// The SDA5F right arm as the eye-to-hand servo drives it: MotoROS group 1, the chain from the
/// torso link (the torso axis, group 2, stays at 0).
fn sda5f_arm() -> vservo_control::SerialChain {
    load_urdf_chain(
        &root().join("control/urdf/sda5f.urdf"),
        "torso_link_b1",
        "arm_right_link_tool0",
    )
    .unwrap()
}

/// The example markers cell's start joints (torso first).
const SDA5F_START: [f64; 8] = [
    0.0, -0.1795, 0.9553, 1.1365, -0.5313, -0.4587, -1.5143, 0.6482,
];

/// Cell joints (torso 0, then the arm) whose plate is `offset_deg` (seeded axis through the plate
/// centre) and `offset_mm` (seeded direction) away from its pose at [`SDA5F_START`].
fn sda5f_markers_start(seed: u64, offset_mm: f64, offset_deg: f64) -> Vec<f64> {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut unit = || {
        let v: Vector3<f64> = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        v / v.norm().max(1e-9)
    };
    let (dt, dr) = (unit() * offset_mm * 1e-3, unit() * offset_deg.to_radians());
    let arm = sda5f_arm();
    let q_goal = DVector::from_column_slice(&SDA5F_START[1..]);
    let goal = arm.forward(&q_goal).unwrap();
    let start = Translation3::from(dt)
        * goal
        * Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(dr),
        );
    let q = vservo_control::solve_ik(&arm, &start, &q_goal, &vservo_control::IkOptions::default())
        .unwrap();
    std::iter::once(0.0).chain(q.iter().copied()).collect()
}

/// `base_from_cam` of the markers cell's fixed camera in the arm chain's base (the torso link),
/// from the cell file's `world_from_cam` (the cell's world is the robot's base_link).
fn sda5f_base_from_cam() -> Vec<f64> {
    let torso = load_urdf_chain(
        &root().join("control/urdf/sda5f.urdf"),
        "base_link",
        "torso_link_b1",
    )
    .unwrap();
    let base_from_torso = torso.forward(&DVector::from_vec(vec![0.0])).unwrap();
    let world_from_cam = vservo::cell::config::pose_from_row(&[
        0.462664,
        -0.232029,
        1.49,
        0.0,
        std::f64::consts::PI,
        0.0,
    ]);
    vservo::cell::config::row_from_pose(&(base_from_torso.inverse() * world_from_cam)).to_vec()
}

/// The markers cell at `q0` (MotoROS on a free port) and an eye-to-hand task for it: (cell, task
/// file, truth file).
fn markers_cell(
    dir: &Path,
    q0: &[f64],
    serial: &str,
    goal: &str,
) -> (CellProcess, PathBuf, PathBuf) {
    markers_cell_with(dir, q0, serial, goal, &|t| t)
}

/// [`markers_cell`] with the task text edited by `edit`.
fn markers_cell_with(
    dir: &Path,
    q0: &[f64],
    serial: &str,
    goal: &str,
    edit: &dyn Fn(String) -> String,
) -> (CellProcess, PathBuf, PathBuf) {
    let base = cell_at(
        dir,
        "sda5f_markers.toml",
        q0,
        "noise_sigma_grey = 1.0\nblur_sigma_px = 1.0\nsupersample = 2\ntable_z_m = 0.0\ntable_square_m = 0.05\n",
    );
    let port = free_port_pair();
    let truth = dir.join("truth.jsonl");
    let id = format!("Aravis-Fake-{serial}");
    let mut cell = CellProcess::start(&[
        "--cell",
        base.to_str().unwrap(),
        "--camera-serial",
        serial,
        "--motoros-port",
        &port.to_string(),
        "--truth-out",
        truth.to_str().unwrap(),
    ]);
    cell.wait_camera(&id);
    let task = format!(
        r#"[robot]
urdf = "{urdf}"
base_link = "torso_link_b1"
tip_link = "arm_right_link_tool0"
url = "motoros://127.0.0.1:{port}"
motoros_group = 1
[camera]
source = "aravis:{id}"
info = "{info}"
mount = "eye_to_hand"
base_from_cam = {bfc:?}
[target]
kind = "markers"
half_side_m = 0.03
hsv_low = [170, 120, 80]
hsv_high = [10, 255, 255]
{goal}
[law]
kind = "ibvs"
gain = 1.0
depth = "current"
converge_px = 0.3
converge_frames = 60
max_joint_speed_fraction = 0.5
"#,
        urdf = root().join("control/urdf/sda5f.urdf").display(),
        info = root().join("examples/cells/vga.yaml").display(),
        bfc = sda5f_base_from_cam(),
    );
    let p = dir.join("task.toml");
    std::fs::write(&p, edit(task)).unwrap();
    (cell, p, truth)
}

/// The pose error of a truth line's `cam_from_target` against another's: (mm, deg).
fn truth_pose_error(a: &serde_json::Value, b: &serde_json::Value) -> (f64, f64) {
    let row = |v: &serde_json::Value| -> Vec<f64> {
        v["cam_from_target"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (pa, pb) = (
        vservo::cell::config::pose_from_row(&row(a).try_into().unwrap()),
        vservo::cell::config::pose_from_row(&row(b).try_into().unwrap()),
    );
    let e = pa.inverse() * pb;
    (
        e.translation.vector.norm() * 1e3,
        e.rotation.angle().to_degrees(),
    )
}

/// Eye-to-hand, four markers on the SDA5F right arm over MotoROS: teach at the goal, start 50 mm
/// / 15 deg away, servo on the taught features: converges to < 0.5 px; the true final plate pose
/// against the taught one is printed and bounded.
#[test]
fn eye_to_hand_markers_on_the_sda5f_over_motoros_taught_goal() {
    if !live_common::isolated("eye_to_hand_markers_on_the_sda5f_over_motoros_taught_goal") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let keep = tempfile::tempdir().unwrap();
    let desired = keep.path().join("desired.json");
    // Teach at the example's start.
    let taught_truth = {
        let dir = tempfile::tempdir().unwrap();
        let (cell, task, truth) = markers_cell(dir.path(), &SDA5F_START, "VCM1", "");
        let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
            "teach",
            "--task",
            task.to_str().unwrap(),
            "--out",
            desired.to_str().unwrap(),
            "--frames",
            "20",
        ]));
        let (cell_ok, _, cell_err) = cell.stop();
        assert!(cell_ok, "{cell_err}");
        assert!(ok, "teach failed: {stdout} {stderr}");
        eprintln!("{}", stdout.trim());
        vservo::cell::truth::read_truth(&truth).unwrap()
    };
    let taught = taught_truth.last().unwrap().clone();
    // Servo from 50 mm / 15 deg away.
    let dir = tempfile::tempdir().unwrap();
    let q0 = sda5f_markers_start(32, 50.0, 15.0);
    let goal = format!("[goal]\ndesired = {:?}", desired.display().to_string());
    let (cell, task, truth) = markers_cell(dir.path(), &q0, "VCM2", &goal);
    let out = dir.path().join("run");
    let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "servo",
        "--task",
        task.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--duration-s",
        "40",
    ]));
    let (cell_ok, cell_out, cell_err) = cell.stop();
    assert!(cell_ok, "{cell_err}");
    assert!(ok, "servo failed: {stdout} {stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["converged"], true, "{summary}");
    let px = summary["final_feature_error_px"].as_f64().unwrap();
    assert!(px < 0.5, "{px} px");
    assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
    let lines = vservo::cell::truth::read_truth(&truth).unwrap();
    let (start_mm, start_deg) = truth_pose_error(&taught, &lines[0]);
    let (e_mm, e_deg) = truth_pose_error(&taught, lines.last().unwrap());
    eprintln!(
        "eye-to-hand markers: from {start_mm:.1} mm {start_deg:.1} deg, converged in {} frames to {px:.3} px; true plate pose against the taught one {e_mm:.3} mm {e_deg:.3} deg; latency p50/p99 {:.1}/{:.1} ms",
        summary["steps"],
        summary["latency_capture_to_command_ms_p50"].as_f64().unwrap(),
        summary["latency_capture_to_command_ms_p99"].as_f64().unwrap()
    );
    assert!(start_mm > 30.0, "the start is {start_mm} mm from the goal");
    assert!(e_mm < 1.0 && e_deg < 0.2, "{e_mm} mm {e_deg} deg");
}

/// A measurement, not a check (on a quiet machine): capture -> command latency at 30 fps VGA with
/// AprilTag decimation 2, cell and servo on this host, over three seeded runs:
/// `cargo test --test virtual_cell -- --ignored --nocapture servo_latency`.
#[test]
#[ignore]
fn servo_latency_at_30_fps_with_decimate_2() {
    if !live_common::isolated("servo_latency_at_30_fps_with_decimate_2") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let mut all: Vec<f64> = Vec::new();
    let mut arrival: Vec<f64> = Vec::new();
    let mut dropped = 0u64;
    let mut frames = 0usize;
    for seed in [2001u64, 2002, 2003] {
        let mut s = Session::new(seed, 50.0, 15.0);
        s.task_edit = |t| t.replace("size_m = 0.1\n", "size_m = 0.1\ndecimate = 2.0\n");
        let r = servo_session(&s);
        assert_converged(&r, seed);
        for row in steps_rows(&r.run) {
            if row["action"] == "servo" {
                all.push(row["capture_to_command_ms"].parse().unwrap());
                arrival.push(row["capture_to_arrival_ms"].parse().unwrap());
            }
        }
        dropped += r.summary["frames_dropped"].as_u64().unwrap();
        frames += r.summary["frames"].as_u64().unwrap() as usize;
        eprintln!("{}", r.cell_out.lines().next().unwrap_or(""));
    }
    all.sort_by(f64::total_cmp);
    arrival.sort_by(f64::total_cmp);
    let q = |p: f64| all[((all.len() - 1) as f64 * p).round() as usize];
    let qa = |p: f64| arrival[((arrival.len() - 1) as f64 * p).round() as usize];
    eprintln!(
        "capture -> arrival (the cell's rendering and GigE Vision transport): p50 {:.1} ms, p99 {:.1} ms",
        qa(0.5),
        qa(0.99)
    );
    eprintln!(
        "capture -> command over {} servoed frames: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms; {frames} frames processed, {dropped} dropped",
        all.len(),
        q(0.5),
        q(0.99),
        all[all.len() - 1]
    );
}

/// The README's "Servo your own cell" walk-through, with the example files as they are: the KR210
/// cell and `examples/servo/kr210_apriltag.toml` (goal from the model); the SDA5F markers cell,
/// `vservo teach`, the cell restarted with `--start-joints` as the README says, then `vservo
/// servo` on the taught goal (the task's desired path pointed at a temporary file).
#[test]
fn readme_servo_walk_through_with_the_example_files() {
    if !live_common::isolated("readme_servo_walk_through_with_the_example_files") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let bin = env!("CARGO_BIN_EXE_vservo");
    let dir = tempfile::tempdir().unwrap();
    let cells = root().join("examples/cells");
    let tasks = root().join("examples/servo");
    // KR210, eye-in-hand, goal cam_from_target.
    let mut cell = CellProcess::start(&[
        "--cell",
        cells.join("kr210_apriltag.toml").to_str().unwrap(),
        "--rsi-target",
        "127.0.0.1:49152",
    ]);
    cell.wait_camera("Aravis-Fake-VC01");
    let out = dir.path().join("servo-kr210");
    let (ok, stdout, stderr) = run(Command::new(bin).args([
        "servo",
        "--task",
        tasks.join("kr210_apriltag.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--duration-s",
        "40",
    ]));
    let (cell_ok, cell_out, cell_err) = cell.stop();
    assert!(cell_ok && ok, "{stdout} {stderr} {cell_err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["converged"], true, "{summary}");
    assert!(summary["final_feature_error_px"].as_f64().unwrap() < 0.5);
    assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
    eprintln!("KR210 example: {}", stdout.lines().next().unwrap_or(""));
    // SDA5F, eye-to-hand markers, taught.
    let desired = dir.path().join("desired.json");
    let text = std::fs::read_to_string(tasks.join("sda5f_markers.toml")).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("desired = "))
        .unwrap()
        .to_string();
    // Next to the example (its paths are relative to it), removed however the test ends.
    struct Removed(PathBuf);
    impl Drop for Removed {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
    let task = tasks.join(format!("readme-test-{}.toml", std::process::id()));
    let _removed = Removed(task.clone());
    std::fs::write(
        &task,
        text.replace(
            &line,
            &format!("desired = {:?}", desired.display().to_string()),
        ),
    )
    .unwrap();
    let markers_cell = |extra: &[&str]| {
        let mut args = vec![
            "--cell",
            cells
                .join("sda5f_markers.toml")
                .to_str()
                .unwrap()
                .to_string()
                .leak() as &str,
            "--motoros-port",
            "50240",
        ];
        args.extend_from_slice(extra);
        let mut c = CellProcess::start(&args);
        c.wait_camera("Aravis-Fake-VC01");
        c
    };
    let cell = markers_cell(&[]);
    let teach = run(Command::new(bin).args([
        "teach",
        "--task",
        task.to_str().unwrap(),
        "--out",
        desired.to_str().unwrap(),
    ]));
    let _ = cell.stop();
    assert!(teach.0, "teach: {} {}", teach.1, teach.2);
    // The restart line of the example task's header comment.
    let start = text
        .lines()
        .find_map(|l| l.split("--start-joints ").nth(1))
        .unwrap()
        .trim()
        .to_string();
    let cell = markers_cell(&["--start-joints", start.leak()]);
    let out = dir.path().join("servo-sda5f");
    let servo = run(Command::new(bin).args([
        "servo",
        "--task",
        task.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--duration-s",
        "40",
    ]));
    let (cell_ok, cell_out, cell_err) = cell.stop();
    assert!(cell_ok && servo.0, "{} {} {cell_err}", servo.1, servo.2);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["converged"], true, "{summary}");
    assert!(summary["final_feature_error_px"].as_f64().unwrap() < 0.5);
    assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
    eprintln!("SDA5F example: {}", servo.1.lines().next().unwrap_or(""));
}

/// The markers task with a wrong calibration: focal lengths +10 %, principal point off by
/// (10.5, -9.5) px, and the hand-eye pose off by 20 mm / 5 deg.
fn wrong_markers_calibration(dir: &Path) -> impl Fn(String) -> String {
    let wrong = dir.join("vga_10pct.yaml");
    let yaml = std::fs::read_to_string(root().join("examples/cells/vga.yaml"))
        .unwrap()
        .replace("600.0, 0.0, 319.5", "660.0, 0.0, 330.0")
        .replace("0.0, 600.0, 239.5", "0.0, 660.0, 230.0");
    std::fs::write(&wrong, yaml).unwrap();
    let right = sda5f_base_from_cam();
    let off = vservo::cell::config::pose_from_row(&right.clone().try_into().unwrap())
        * vservo::cell::config::pose_from_row(&[0.012, -0.016, 0.0, 0.0617, -0.0617, 0.0]);
    let guess = vservo::cell::config::row_from_pose(&off).to_vec();
    move |t: String| {
        t.replace(
            &format!("\"{}\"", root().join("examples/cells/vga.yaml").display()),
            &format!("\"{}\"", wrong.display()),
        )
        .replace(
            &format!("base_from_cam = {right:?}"),
            &format!("base_from_cam = {guess:?}"),
        )
    }
}

/// Uncalibrated: the adaptive law on the SDA5F markers over MotoROS, with the intrinsics 10 % off
/// and the hand-eye guess 20 mm / 5 deg off, from a taught goal: converges to < 1 px. Plain IBVS
/// on the same wrong calibration is run beside it; both are printed for the note.
#[test]
fn uncalibrated_eye_to_hand_markers_converge_from_a_wrong_calibration() {
    if !live_common::isolated("uncalibrated_eye_to_hand_markers_converge_from_a_wrong_calibration")
    {
        return;
    }
    let _lock = one_cell_at_a_time();
    let keep = tempfile::tempdir().unwrap();
    let desired = keep.path().join("desired.json");
    let wrong = wrong_markers_calibration(keep.path());
    let taught = {
        let dir = tempfile::tempdir().unwrap();
        let (cell, task, truth) = markers_cell_with(dir.path(), &SDA5F_START, "VCU1", "", &wrong);
        let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
            "teach",
            "--task",
            task.to_str().unwrap(),
            "--out",
            desired.to_str().unwrap(),
            "--frames",
            "20",
        ]));
        let _ = cell.stop();
        assert!(ok, "teach failed: {stdout} {stderr}");
        vservo::cell::truth::read_truth(&truth)
            .unwrap()
            .last()
            .unwrap()
            .clone()
    };
    let q0 = sda5f_markers_start(13, 50.0, 15.0);
    let goal = format!("[goal]\ndesired = {:?}", desired.display().to_string());
    let mut results = Vec::new();
    for (k, uncalibrated) in [(2, true), (3, false)] {
        let dir = tempfile::tempdir().unwrap();
        let edit = |t: String| {
            let t = wrong(t);
            if uncalibrated {
                t.replace("kind = \"ibvs\"", "kind = \"uncalibrated\"")
                    .replace("gain = 1.0\n", "")
                    .replace("depth = \"current\"\n", "")
                    .replace(
                        "hsv_high = [10, 255, 255]",
                        "hsv_high = [10, 255, 255]\ntip_from_target = [0.0, 0.0, 0.0, 3.14159265358979, 0.0, 0.0]",
                    )
            } else {
                t
            }
        };
        let (cell, task, truth) =
            markers_cell_with(dir.path(), &q0, &format!("VCU{k}"), &goal, &edit);
        let out = dir.path().join("run");
        let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
            "servo",
            "--task",
            task.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--duration-s",
            "30",
        ]));
        let (cell_ok, cell_out, cell_err) = cell.stop();
        assert!(cell_ok, "{cell_err}");
        assert!(ok, "servo failed: {stdout} {stderr}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary_violations(&cell_out), 0, "{cell_out}");
        let lines = vservo::cell::truth::read_truth(&truth).unwrap();
        let (e_mm, e_deg) = truth_pose_error(&taught, lines.last().unwrap());
        let name = if uncalibrated { "uncalibrated" } else { "IBVS" };
        eprintln!(
            "{name} on the wrong calibration: converged {} in {} frames ({:.1} s), {:.3} px, status {}; true plate pose against the taught one {e_mm:.3} mm {e_deg:.3} deg",
            summary["converged"],
            summary["steps"],
            summary["sim_time_s"].as_f64().unwrap(),
            summary["final_feature_error_px"].as_f64().unwrap_or(f64::NAN),
            summary["status"]
        );
        results.push((uncalibrated, summary));
    }
    let (_, uncal) = &results[0];
    assert_eq!(uncal["converged"], true, "{uncal}");
    assert!(
        uncal["final_feature_error_px"].as_f64().unwrap() < 1.0,
        "{uncal}"
    );
}

/// The KR210 servo task `t` with a wrong calibration (the cell renders with the truth): the
/// camera matrix's first two rows as `k_rows` (YAML text of `examples/cells/vga.yaml`'s
/// `600.0, 0.0, 319.5` and `0.0, 600.0, 239.5`), written to a file named after `name`, and
/// `tip_from_cam` as the row `tip_from_cam`.
fn kr210_task_with_calibration(
    t: String,
    name: &str,
    k_rows: [&str; 2],
    tip_from_cam: &str,
) -> String {
    let wrong = std::env::temp_dir().join(format!("vservo-vga-{name}-{}.yaml", std::process::id()));
    let yaml = std::fs::read_to_string(root().join("examples/cells/vga.yaml"))
        .unwrap()
        .replace("600.0, 0.0, 319.5", k_rows[0])
        .replace("0.0, 600.0, 239.5", k_rows[1]);
    std::fs::write(&wrong, yaml).unwrap();
    t.replace(
        &format!("\"{}\"", root().join("examples/cells/vga.yaml").display()),
        &format!("\"{}\"", wrong.display()),
    )
    .replace(
        "tip_from_cam = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
        &format!("tip_from_cam = {tip_from_cam}"),
    )
}

/// Focal lengths +10 % / −10 %, principal point 10 px off, `tip_from_cam` 20 mm / 5 deg off.
fn wrong_kr210_calibration(t: String) -> String {
    kr210_task_with_calibration(
        t,
        "10pct",
        ["660.0, 0.0, 330.0", "0.0, 540.0, 230.0"],
        "[0.012, -0.016, 0.0, 0.0617, -0.0617, 0.0]",
    )
}

/// Uncalibrated eye-in-hand: the adaptive law on the KR210's AprilTag over RSI, with the
/// intrinsics 10 % off and the hand-eye guess 20 mm / 5 deg off, to a taught goal from a seeded
/// start 50 mm / 15 deg away: converges to < 1 px. Plain IBVS on the same wrong calibration, from the same
/// start, is run beside it; both are printed for the note. Seed 21 was not used for tuning (the
/// law's tuning starts are the projected-points test's in `src/servo/uncalibrated.rs`).
#[test]
fn uncalibrated_eye_in_hand_apriltag_converges_from_a_wrong_calibration() {
    if !live_common::isolated(
        "uncalibrated_eye_in_hand_apriltag_converges_from_a_wrong_calibration",
    ) {
        return;
    }
    let _lock = one_cell_at_a_time();
    // A user without a calibration teaches the goal: desired features from the wrong camera
    // model would not be reachable (a square tag does not look 22 % stretched).
    let keep = tempfile::tempdir().unwrap();
    let desired = keep.path().join("desired.json");
    let (ok, stdout, stderr, _) = teach_at_goal(22, &desired, &[]);
    assert!(ok, "teach failed: {stdout} {stderr}");
    let mut results = Vec::new();
    for uncalibrated in [true, false] {
        let mut s = Session::new(21, 50.0, 15.0);
        s.desired = Some(desired.clone());
        s.task_edit = if uncalibrated {
            |t| {
                wrong_kr210_calibration(t)
                    .replace("kind = \"ibvs\"", "kind = \"uncalibrated\"")
                    .replace("gain = 1.0\n", "")
                    .replace("depth = \"current\"\n", "")
            }
        } else {
            wrong_kr210_calibration
        };
        let r = servo_session(&s);
        assert!(r.ok, "servo failed: {} {}", r.stdout, r.stderr);
        assert_eq!(summary_violations(&r.cell_out), 0, "{}", r.cell_out);
        let (e_mm, e_deg) = goal_error(r.truth.last().unwrap());
        let name = if uncalibrated { "uncalibrated" } else { "IBVS" };
        eprintln!(
            "{name} eye-in-hand on the wrong calibration: converged {} in {} frames ({:.1} s), {:.3} px, status {}; true pose against the goal {e_mm:.3} mm {e_deg:.3} deg",
            r.summary["converged"],
            r.summary["steps"],
            r.summary["sim_time_s"].as_f64().unwrap_or(f64::NAN),
            r.summary["final_feature_error_px"].as_f64().unwrap_or(f64::NAN),
            r.summary["status"]
        );
        let steps = std::fs::read_to_string(r.run.join("steps.csv")).unwrap_or_default();
        let rows: Vec<&str> = steps.lines().collect();
        for row in rows.iter().step_by((rows.len() / 25).max(1)) {
            eprintln!("  {row}");
        }
        results.push(r.summary);
    }
    let uncal = &results[0];
    assert_eq!(uncal["converged"], true, "{uncal}");
    assert!(
        uncal["final_feature_error_px"].as_f64().unwrap() < 1.0,
        "{uncal}"
    );
}

/// `url = "sim"`, the dry run: the cell's camera, a simulated robot at the cell's start joints.
/// The loop servos (commands through the safety layer into the simulation), nothing reaches the
/// cell's controller (its camera pose does not change), and the run ends at `--duration-s`
/// with its folder written.
#[test]
fn servo_dry_run_on_a_simulated_robot() {
    if !live_common::isolated("servo_dry_run_on_a_simulated_robot") {
        return;
    }
    let _lock = one_cell_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let q0 = kr210_start(23, 50.0, 15.0);
    let base = kr210_cell_at(
        dir.path(),
        &q0,
        "noise_sigma_grey = 1.0\nblur_sigma_px = 1.0\n",
    );
    let rsi = format!("127.0.0.1:{}", free_udp_port());
    let truth = dir.path().join("truth.jsonl");
    let mut cell = CellProcess::start(&[
        "--cell",
        base.to_str().unwrap(),
        "--camera-serial",
        "VCSIM",
        "--rsi-target",
        &rsi,
        "--truth-out",
        truth.to_str().unwrap(),
    ]);
    cell.wait_camera("Aravis-Fake-VCSIM");
    let text = std::fs::read_to_string(servo_task(dir.path(), &rsi, "Aravis-Fake-VCSIM", ""))
        .unwrap()
        .replace(
            &format!("url = \"rsi://{rsi}\""),
            &format!("url = \"sim\"\nstart_joints_rad = {q0:?}"),
        );
    assert!(text.contains("url = \"sim\""));
    let task = dir.path().join("task.toml");
    std::fs::write(&task, text).unwrap();
    let out = dir.path().join("run");
    let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo")).args([
        "servo",
        "--task",
        task.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--duration-s",
        "2",
    ]));
    let (cell_ok, _, cell_err) = cell.stop();
    assert!(cell_ok, "{cell_err}");
    assert!(ok, "servo failed: {stdout} {stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["link"], "sim (dry run: no controller)", "{summary}");
    assert_eq!(summary["converged"], false);
    assert_eq!(summary["status"], "step budget exhausted", "{summary}");
    let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let header: Vec<&str> = steps.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (qd, action) = (col("max_qdot_rad_s"), col("action"));
    let servoed: Vec<f64> = steps
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[action] == "servo")
        .map(|r| r[qd].parse::<f64>().unwrap())
        .collect();
    assert!(servoed.len() >= 30, "{} frames servoed", servoed.len());
    assert!(servoed.iter().all(|v| v.is_finite() && *v > 0.0));
    // The cell's robot stood still: its camera saw the target from the same pose throughout.
    let lines = vservo::cell::truth::read_truth(&truth).unwrap();
    assert!(lines.len() > 30);
    assert_eq!(
        lines.first().unwrap()["cam_from_target"],
        lines.last().unwrap()["cam_from_target"]
    );
    let (sim_mm, _) = goal_error(lines.last().unwrap());
    assert!(
        sim_mm > 30.0,
        "the cell moved towards the goal: {sim_mm} mm"
    );
    eprintln!(
        "dry run: {} frames servoed, largest command {:.4} rad/s",
        servoed.len(),
        servoed.iter().cloned().fold(0.0, f64::max)
    );
}

//! Issue 22: the Universal Robots RTDE driver and the fake controller against independent
//! clients. The ur_rtde Python client (PyPI `ur-rtde`, Universal Robots' reference RTDE client
//! library) reads the fake's state; the virtual cell serves a UR5e (`--ur-port`) that
//! `vservo servo` drives with `ur://` to convergence. Each test runs in its own network
//! namespace (ur_rtde only connects to the real port 30004; the cell's camera is GigE Vision,
//! see `live_common`); a missing tool (python3, ur_rtde, unshare, the Aravis simulator) fails the
//! test, it does not skip.

mod live_common;

use std::path::PathBuf;
use std::process::{Command, Stdio};

use nalgebra::DVector;
use vservo_control::robot::ur::{FakeUr, FakeUrConfig, UrConfig, UrDriver};
use vservo_control::robot::{Robot, SteppedRobot};
use vservo_control::ur_arms::ur5e;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Set in the environment of a test re-run inside its network namespace.
const NETNS_ENV: &str = "VSERVO_UR_NETNS";

/// `true` inside the test's own network namespace; otherwise runs the test `name` again in a
/// new one (`unshare --net`, loopback up), panics when it fails there, and returns `false`.
fn in_own_netns(name: &str) -> bool {
    if std::env::var_os(NETNS_ENV).is_some() {
        return true;
    }
    let status = Command::new("unshare")
        .args([
            "--net",
            "--",
            "sh",
            "-c",
            "ip link set lo up && exec \"$0\" \"$@\"",
        ])
        .arg(std::env::current_exe().expect("test binary path"))
        .args(["--exact", name, "--nocapture", "--test-threads=1"])
        .env(NETNS_ENV, "1")
        .status()
        .expect("`unshare --net` (util-linux) must be installed, and the tests run as root");
    assert!(
        status.success(),
        "{name} failed in its network namespace ({status})"
    );
    false
}

fn q0() -> DVector<f64> {
    DVector::from_vec(vec![0.3, -1.1, 1.4, -1.8, -1.6, 0.4])
}

/// ur_rtde's RTDEReceiveInterface reads `getActualQ()`, `getTimestamp()` and `getRobotMode()`
/// (and the safety mode and runtime state) that match the fake's state, while vservo's driver
/// has moved the arm and its program runs.
#[test]
fn ur_rtde_receive_interface_reads_the_fake_controllers_state() {
    let probe = Command::new("python3")
        .args(["-c", "import rtde_receive"])
        .output()
        .expect("python3 must be installed (see scripts/deps.sh)");
    assert!(
        probe.status.success(),
        "the Python module rtde_receive (PyPI ur-rtde) is missing: scripts/deps.sh installs it ({})",
        String::from_utf8_lossy(&probe.stderr).trim()
    );
    if !in_own_netns("ur_rtde_receive_interface_reads_the_fake_controllers_state") {
        return;
    }
    let fake = FakeUr::start(
        ur5e(),
        q0(),
        FakeUrConfig {
            rtde_port: Some(30004),
            ..Default::default()
        },
    )
    .expect("fake UR on 127.0.0.1:30004");
    let mut driver = UrDriver::connect(ur5e(), UrConfig::default()).expect("vservo's driver");
    let v = DVector::from_vec(vec![0.05, -0.04, 0.03, 0.02, -0.05, 0.04]);
    driver.command_joint_velocities(&v).unwrap();
    driver.advance(0.1).unwrap(); // settles: the arm is at rest again
    let q = fake.q();
    assert!((&q - q0()).amax() > 0.003, "the driver moved the arm: {q}");
    let out = Command::new("python3")
        .arg(root().join("tests/python/ur_rtde_receive.py"))
        .arg("3")
        .stderr(Stdio::piped())
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "ur_rtde_receive.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let end_s = fake.report().cycles as f64 * 0.002;
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert_eq!(lines.len(), 3);
    let mut last_ts = 0.0;
    for s in &lines {
        eprintln!("ur_rtde read {s}");
        let got: Vec<f64> = s["actual_q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(got.len(), 6);
        for (a, b) in got.iter().zip(q.iter()) {
            assert!((a - b).abs() < 1e-12, "actual_q {got:?} vs the fake's {q}");
        }
        assert_eq!(s["robot_mode"], 7, "RUNNING");
        assert_eq!(s["safety_mode"], 1, "NORMAL");
        assert_eq!(s["runtime_state"], 2, "PLAYING: the driver's program runs");
        // the controller's clock: cycles of 2 ms, increasing, not beyond the fake's time
        let ts = s["timestamp"].as_f64().unwrap();
        assert!(
            ts > last_ts && ts <= end_s + 1e-9,
            "{ts} after {last_ts}, fake at {end_s}"
        );
        assert!(
            ((ts / 0.002) - (ts / 0.002).round()).abs() < 1e-6,
            "{ts} not on the 2 ms grid"
        );
        last_ts = ts;
    }
    drop(driver);
    // the driver's end-of-stream counter reaches the program at the fake's next cycle
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
    while !fake.report().ended_cleanly && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let r = fake.finish();
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    assert!(r.ended_cleanly, "{r:?}");
    // ur_rtde asked for its fields (every one of them served)
    assert!(r.requested_fields.iter().any(|f| f == "actual_q"));
    assert!(r.bad_packages.is_empty(), "{:?}", r.bad_packages);
}

// ---------------------------------------------------------------------------------------------
// The virtual cell's UR and `vservo servo` over `ur://`.

/// Runs a command, returns (exit ok, stdout, stderr).
fn run(cmd: &mut Command) -> (bool, String, String) {
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The goal of the servo test: the camera 0.35 m in front of the tag, facing it.
const GOAL: [f64; 6] = [0.0, 0.0, 0.35, 0.0, 0.0, 0.0];

fn pose(r: &[f64]) -> nalgebra::Isometry3<f64> {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    Isometry3::from_parts(
        Translation3::new(r[0], r[1], r[2]),
        UnitQuaternion::from_scaled_axis(Vector3::new(r[3], r[4], r[5])),
    )
}

/// The example cell file, with absolute paths, the given start joints and `[scene]`.
fn ur_cell(dir: &std::path::Path, q0: &[f64]) -> (PathBuf, nalgebra::Isometry3<f64>) {
    let cells = root().join("examples/cells");
    let text = std::fs::read_to_string(cells.join("ur5e_apriltag.toml")).unwrap();
    let mut out = String::new();
    let mut world_from_target = None;
    for line in text.lines() {
        if line.starts_with("[scene]") {
            break;
        }
        let line = if line.starts_with("start_joints_rad") {
            format!("start_joints_rad = {q0:?}")
        } else {
            line.replace(
                "\"../../control/",
                &format!("\"{}/", root().join("control").display()),
            )
            .replace(
                "\"vga.yaml\"",
                &format!("\"{}\"", cells.join("vga.yaml").display()),
            )
        };
        if let Some(v) = line.strip_prefix("world_from_target = ") {
            let r: Vec<f64> = serde_json::from_str(v).unwrap();
            world_from_target = Some(pose(&r));
        }
        out.push_str(&line);
        out.push('\n');
    }
    out.push_str("[scene]\nbackground_grey = 90.0\nnoise_sigma_grey = 1.0\nblur_sigma_px = 1.0\nsupersample = 2\n");
    let p = dir.join("ur5e_apriltag.toml");
    std::fs::write(&p, out).unwrap();
    (
        p,
        world_from_target.expect("world_from_target in the example cell"),
    )
}

/// Start joints of the UR5e whose flange camera is `offset_deg` (about a seeded random axis
/// through the tag centre) and then `offset_mm` (seeded direction) away from the goal, by IK
/// from the example cell's start.
fn ur5e_start(
    world_from_target: &nalgebra::Isometry3<f64>,
    seed: u64,
    offset_mm: f64,
    offset_deg: f64,
) -> Vec<f64> {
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
    let orbit = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_scaled_axis(dr),
    );
    let start = world_from_target
        * orbit
        * pose(&GOAL).inverse()
        * Isometry3::from_parts(Translation3::from(dt), UnitQuaternion::identity());
    let h = std::f64::consts::FRAC_PI_2;
    let seed_q = DVector::from_vec(vec![0.0, -h, h, -h, -h, 0.0]);
    let q = vservo_control::solve_ik(
        &ur5e(),
        &start,
        &seed_q,
        &vservo_control::IkOptions::default(),
    )
    .unwrap();
    q.iter().copied().collect()
}

/// Pose error of a truth line's `cam_from_target` against the goal: (mm, deg).
fn goal_error(line: &serde_json::Value) -> (f64, f64) {
    let r: Vec<f64> = line["cam_from_target"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let e = pose(&GOAL).inverse() * pose(&r);
    (
        e.translation.vector.norm() * 1e3,
        e.rotation.angle().to_degrees(),
    )
}

fn summary_violations(stdout: &str) -> usize {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("virtual-cell:"))
        .unwrap_or_else(|| panic!("no summary line in {stdout:?}"));
    eprintln!("{line}");
    line.split(", ")
        .find(|p| p.ends_with("violations"))
        .and_then(|p| p.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no violation count in {line:?}"))
}

/// Eye-in-hand IBVS on an AprilTag, UR5e over RTDE: `vservo servo` with `ur://127.0.0.1`
/// against `vservo virtual-cell --ur-port 30004` converges to < 0.5 px and near the goal (the
/// cell's truth), with no violation at the fake controller.
#[test]
fn servo_converges_on_the_ur5e_over_rtde() {
    if !live_common::isolated("servo_converges_on_the_ur5e_over_rtde") {
        return;
    }
    let _lock = live_common::cell::one_cell_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (_, world_from_target) = ur_cell(dir.path(), &[0.0; 6]);
    let q0 = ur5e_start(&world_from_target, 1, 45.0, 15.0);
    let (cell_file, _) = ur_cell(dir.path(), &q0);
    let truth = dir.path().join("truth.jsonl");
    let serial = "VCUR1";
    let id = format!("Aravis-Fake-{serial}");
    let mut cell = Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(["virtual-cell", "--cell"])
        .arg(&cell_file)
        .args([
            "--camera-serial",
            serial,
            "--ur-port",
            "30004",
            "--truth-out",
        ])
        .arg(&truth)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start vservo virtual-cell");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while !vservo_datasets::live::aravis::list_aravis()
        .iter()
        .any(|d| d.id == id)
    {
        if let Some(st) = cell.try_wait().unwrap() {
            let out = cell.wait_with_output().unwrap();
            panic!(
                "virtual-cell exited ({st}): {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no camera {id} within 20 s"
        );
    }
    let task = dir.path().join("task.toml");
    std::fs::write(&task, ur_task(&id, "ur://127.0.0.1")).unwrap();
    let out = dir.path().join("run");
    let (ok, stdout, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(["servo", "--task"])
        .arg(&task)
        .arg("--out")
        .arg(&out)
        .args(["--duration-s", "40"]));
    let _ = Command::new("kill")
        .args(["-INT", &cell.id().to_string()])
        .status();
    let cell_out = cell.wait_with_output().unwrap();
    let cell_stdout = String::from_utf8_lossy(&cell_out.stdout).into_owned();
    assert!(ok, "servo failed: {stdout} {stderr}");
    assert!(
        cell_out.status.success(),
        "{}",
        String::from_utf8_lossy(&cell_out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["converged"], true, "{summary}");
    let px = summary["final_feature_error_px"].as_f64().unwrap();
    assert!(px < 0.5, "{px} px");
    assert_eq!(summary_violations(&cell_stdout), 0, "{cell_stdout}");
    let lines = vservo::cell::truth::read_truth(&truth).unwrap();
    let (e_mm, e_deg) = goal_error(lines.last().unwrap());
    eprintln!(
        "UR5e over RTDE: converged in {} frames ({:.1} s), {px:.3} px; true error {e_mm:.3} mm {e_deg:.3} deg; latency capture->command p50/p99 {}/{} ms; link {}",
        summary["steps"],
        summary["sim_time_s"].as_f64().unwrap(),
        summary["latency_capture_to_command_ms_p50"],
        summary["latency_capture_to_command_ms_p99"],
        summary["link"]
    );
    assert!(
        e_mm < 1.0 && e_deg < 0.5,
        "true final error {e_mm:.3} mm {e_deg:.3} deg"
    );
}

/// A servo task for the UR5e of the example cell, camera `id`, robot `url`.
fn ur_task(id: &str, url: &str) -> String {
    format!(
        r#"[robot]
urdf = "{urdf}"
base_link = "base"
tip_link = "tool0"
url = "{url}"
[camera]
source = "aravis:{id}"
info = "{info}"
mount = "eye_in_hand"
tip_from_cam = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
[target]
kind = "apriltag"
family = "tag36h11"
id = 0
size_m = 0.1
[goal]
cam_from_target = {GOAL:?}
[law]
kind = "ibvs"
gain = 1.0
depth = "current"
converge_px = 0.4
converge_frames = 20
max_joint_speed_fraction = 0.5
"#,
        urdf = root().join("control/urdf/ur5e.urdf").display(),
        info = root().join("examples/cells/vga.yaml").display(),
    )
}

/// Bad `ur://` URLs and an unreachable controller: one-line errors naming the URL.
#[test]
fn bad_ur_urls_give_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let task = dir.path().join("task.toml");
    for (url, expect) in [
        ("ur://", "ur://HOST[:PORT] needs a host"),
        ("ur://robot:x", "bad port"),
        ("ur://robot:2", "bad port"),
        (
            "ur:/robot",
            "expected rsi://HOST:PORT, motoros://HOST[:PORT], ur://HOST[:PORT] or sim",
        ),
        // nothing listens there (the servo connects before it opens the camera)
        (
            "ur://127.0.0.1:9",
            "ur://127.0.0.1:9: UR: connect 127.0.0.1:9",
        ),
    ] {
        std::fs::write(&task, ur_task("Aravis-Fake-X", url)).unwrap();
        let (ok, _, stderr) = run(Command::new(env!("CARGO_BIN_EXE_vservo"))
            .args(["servo", "--task"])
            .arg(&task));
        assert!(!ok, "{url}");
        assert!(stderr.contains(expect), "{url}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "{url}: {stderr}");
    }
}

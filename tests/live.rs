//! The live view (`--live`): a short `demo pre-align` served over the Foxglove WebSocket
//! protocol and watched by an independent client (tests/live/client.mjs: npm
//! `@foxglove/ws-protocol`, `ws`, `protobufjs`; installed by scripts/deps.sh), which checks the
//! stream against the run.mcap of the same run; clients that stall or join mid-run change
//! nothing in summary.json and the stall is counted; bad addresses are one-line errors.
//!
//! `servo --live` against the virtual cell and `track --camera --live` on Aravis's fake camera
//! are watched the same way (each in its own network namespace, see `live_common`).
//!
//! Without `node` or the npm packages these tests fail (they never skip): run scripts/deps.sh.

mod live_common;

use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStderr, Command, Output, Stdio};
use vservo_datasets::mcap::foxglove::ImageAnnotations;
use vservo_datasets::mcap::ros2::{CameraInfo, Image};
use vservo_datasets::mcap::McapFile;

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/live")
}

/// `node` with the client's packages, or a failure saying how to get them.
fn node() -> Command {
    let modules = client_dir().join("node_modules");
    for pkg in ["@foxglove/ws-protocol", "ws", "protobufjs"] {
        assert!(
            modules.join(pkg).join("package.json").is_file(),
            "{}: npm package {pkg} is missing: run scripts/deps.sh (npm ci in tests/live)",
            modules.display()
        );
    }
    let probe = Command::new("node").arg("--version").output();
    assert!(
        probe.as_ref().is_ok_and(|o| o.status.success()),
        "node is not installed: run scripts/deps.sh (Debian packages nodejs npm)"
    );
    let mut c = Command::new("node");
    c.arg(client_dir().join("client.mjs"));
    c
}

/// A pre-align scenario with a step budget of `steps`, written to `dir/scenario.json`.
fn short_scenario(dir: &Path, steps: u64) -> PathBuf {
    let out = Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(["demo", "pre-align", "--print-scenario"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut s: Value = serde_json::from_slice(&out.stdout).unwrap();
    s["control"]["max_steps"] = json!(steps);
    let path = dir.join("scenario.json");
    std::fs::write(&path, serde_json::to_string_pretty(&s).unwrap()).unwrap();
    path
}

fn demo_args(scenario: &Path, out: &Path) -> Vec<String> {
    [
        "demo",
        "pre-align",
        "--no-planning",
        "--scenario",
        &scenario.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]
    .map(String::from)
    .to_vec()
}

/// Start the demo with `extra` flags (with `--live-wait`); read stderr up to the `live: ws://ADDR`
/// line and then to the `live: waiting` line: the loop's channels exist then, so the client gets
/// every advertisement when it connects (a channel made while a client connects can miss it:
/// seen once under load with foxglove 0.30).
#[allow(clippy::zombie_processes)] // The child is handed back: `finish_demo` waits for it.
fn start_live_demo(args: &[String], extra: &[&str]) -> (Child, String, BufReader<ChildStderr>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    let mut url = None;
    loop {
        let mut line = String::new();
        let n = err.read_line(&mut line).unwrap_or(0);
        if n == 0 {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the demo ended before it served: {seen}");
        }
        seen.push_str(&line);
        if let Some(rest) = line.strip_prefix("live: ws://") {
            url = Some(format!("ws://{}", rest.split_whitespace().next().unwrap()));
        }
        if line.starts_with("live: waiting") {
            let url = url.unwrap_or_else(|| panic!("no live: ws:// line before: {seen}"));
            return (child, url, err);
        }
    }
}

/// Wait for the demo; its stdout, and its stderr after the banner.
fn finish_demo(child: Child, mut err: BufReader<ChildStderr>) -> (String, String) {
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "demo failed:\n{stdout}\n{rest}");
    (stdout, rest)
}

fn ok_json(o: &Output, what: &str) -> Value {
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{what} failed: {}{}",
        stdout,
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("{what}: not JSON ({e}): {stdout}"))
}

/// What the client must have received, read from `run.mcap` with vservo's reader: message
/// counts per topic, the frames (their pixels in `frames_<n>.bin`), the annotations' points
/// and texts, the camera calibrations, the JSON messages.
fn write_expected(mcap: &Path, dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let file = McapFile::open(mcap).unwrap();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut frames: BTreeMap<String, (Vec<Value>, Vec<u8>)> = BTreeMap::new();
    let mut annotations: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    let mut jsons: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    let mut calibrations: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for m in file.messages() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        *counts.entry(topic.clone()).or_default() += 1;
        let schema = m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default();
        match schema.as_str() {
            "sensor_msgs/msg/Image" => {
                let img = Image::decode(&m.data).unwrap();
                let (meta, pixels) = frames.entry(topic).or_default();
                meta.push(json!({
                    "width": img.width, "height": img.height, "encoding": img.encoding,
                    "step": img.step, "frame_id": img.header.frame_id,
                    "stamp_ns": img.header.stamp_ns.to_string(), "bytes": img.data.len(),
                }));
                pixels.extend_from_slice(img.data);
            }
            "foxglove.ImageAnnotations" => {
                let a = ImageAnnotations::decode(&m.data).unwrap();
                annotations.entry(topic).or_default().push(json!({
                    "points": a.points.iter().map(|p| p.points.clone()).collect::<Vec<_>>(),
                    "texts": a.texts.iter().map(|t| t.text.clone()).collect::<Vec<_>>(),
                }));
            }
            "sensor_msgs/msg/CameraInfo" => {
                let c = CameraInfo::decode(&m.data).unwrap();
                calibrations.entry(topic).or_default().push(json!({
                    "frame_id": c.header.frame_id, "stamp_ns": c.header.stamp_ns.to_string(),
                    "width": c.width, "height": c.height, "distortion_model": c.distortion_model,
                    "d": c.d, "k": c.k, "r": c.r, "p": c.p,
                }));
            }
            _ if m.channel.message_encoding == "json" => {
                jsons
                    .entry(topic)
                    .or_default()
                    .push(serde_json::from_slice(&m.data).unwrap());
            }
            _ => {}
        }
    }
    let mut frame_index = serde_json::Map::new();
    for (k, (topic, (meta, pixels))) in frames.into_iter().enumerate() {
        let name = format!("frames_{k}.bin");
        std::fs::write(dir.join(&name), pixels).unwrap();
        frame_index.insert(topic, json!({"file": name, "frames": meta}));
    }
    let expected = json!({
        "counts": counts, "frames": frame_index, "annotations": annotations, "json": jsons,
        "calibrations": calibrations,
    });
    let mut f = std::fs::File::create(dir.join("expected.json")).unwrap();
    f.write_all(expected.to_string().as_bytes()).unwrap();
}

#[test]
fn an_independent_client_sees_what_run_mcap_records() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = short_scenario(tmp.path(), 25);
    let out = tmp.path().join("run");
    let args = demo_args(&scenario, &out);
    // The loop waits for the client; the queues hold the whole (short) run: nothing is dropped.
    let started = start_live_demo(
        &args,
        &[
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "1",
            "--live-queue",
            "64",
        ],
    );
    let (r, _, _) = watch_and_compare(tmp.path(), started, &out.join("run.mcap"));
    // A frame per step (25) and the taught frame, each compared pixel for pixel.
    assert!(r["frames"].as_u64().unwrap() >= 26, "{r}");
    assert!(r["points"].as_u64().unwrap() >= 25 * 8, "{r}");
}

#[test]
fn stalled_and_mid_run_clients_change_nothing_and_the_stall_is_counted() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = short_scenario(tmp.path(), 60);
    let plain = tmp.path().join("plain");
    let out = Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(demo_args(&scenario, &plain))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let watched = tmp.path().join("watched");
    let (child, url, err) = start_live_demo(
        &demo_args(&scenario, &watched),
        &["--live", "127.0.0.1:0", "--live-wait", "1"],
    );
    let client = node().args(["stall", &url, "3"]).output().unwrap();
    let got = ok_json(&client, "client stall");
    let (_, stderr) = finish_demo(child, err);

    // summary.json is the same with live clients, key for key and bit for bit in every number,
    // except `realtime_factor`: simulated over wall time, the one wall-clock key, which differs
    // between any two runs (it is checked to be there and positive, and then left out).
    let summary = |dir: &std::path::Path| {
        let mut v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
        let rtf = v
            .as_object_mut()
            .unwrap()
            .remove("realtime_factor")
            .and_then(|x| x.as_f64());
        assert!(
            rtf.is_some_and(|x| x > 0.0),
            "{}: realtime_factor",
            dir.display()
        );
        serde_json::to_string_pretty(&v).unwrap()
    };
    let (a, b) = (summary(&plain), summary(&watched));
    assert!(a == b, "summary.json differs with live clients:\n{a}\n{b}");
    assert_eq!(
        std::fs::read(plain.join("steps.csv")).unwrap(),
        std::fs::read(watched.join("steps.csv")).unwrap()
    );

    // The joiner saw frames; the stalled client missed some, and the server counted them.
    let steps = std::fs::read_to_string(plain.join("steps.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(got["joiner_frames"].as_u64().unwrap() >= 1, "{got}");
    assert!(
        got["stalled_frames"].as_u64().unwrap() < steps as u64,
        "{got}"
    );
    let line = stderr
        .lines()
        .find(|l| l.starts_with("live: ws://") && l.contains("served"))
        .unwrap_or_else(|| panic!("no live: report line in\n{stderr}"));
    let counted: u64 = line
        .split("dropped for clients not reading: ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no stall counted: {line}"));
    assert!(counted >= 1, "{line}");
    assert!(line.contains("served 2 clients"), "{line}");
}

/// Runs and expects failure with exactly one stderr line that contains every `needle`.
fn fails_with(args: &[&str], needles: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} succeeded");
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(
        lines.len(),
        1,
        "{args:?}: expected a one-line error, got:\n{stderr}"
    );
    for n in needles {
        assert!(
            lines[0].contains(n),
            "{args:?}: `{}` does not mention `{n}`",
            lines[0]
        );
    }
}

#[test]
fn a_port_in_use_and_bad_addresses_are_one_line_errors() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run").display().to_string();
    for (live, needles) in [
        (
            addr.as_str(),
            vec![addr.as_str(), "cannot listen", "in use"],
        ),
        ("127.0.0.1", vec!["--live 127.0.0.1:", "HOST:PORT"]),
        ("127.0.0.1:70000", vec!["--live 127.0.0.1:70000:", "port"]),
        (
            "no.such.host.invalid:8765",
            vec!["--live no.such.host.invalid:8765:", "unknown host"],
        ),
    ] {
        fails_with(
            &["demo", "pre-align", "--out", &out, "--live", live],
            &needles,
        );
    }
    for args in [
        vec!["replay", "missing.mcap", "--live", &addr],
        vec!["run", "pre-align", "--robot", "sim", "--live", "nonsense"],
    ] {
        fails_with(&args, &["--live"]);
    }
    drop(taken);
}

/// `track --mcap --live`: the frames and annotations streamed while tracking a recording are
/// what `--annotate` writes to its file in the same run (two discs moving through 8 frames).
#[test]
fn track_mcap_live_streams_what_annotate_writes() {
    use vservo_datasets::mcap::{FrameCompression, McapWriter};
    use vservo_vision::{Frame, FrameImage};
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("in.mcap");
    {
        let mut w = McapWriter::create(&rec).unwrap();
        for k in 0..8u64 {
            let mut img = image::GrayImage::from_pixel(200, 120, image::Luma([30]));
            for (x, y, p) in img.enumerate_pixels_mut() {
                let (x, y) = (x as f64, y as f64);
                let inside = |cx: f64, cy: f64| (x - cx).powi(2) + (y - cy).powi(2) <= 36.0;
                if inside(40.0 + k as f64, 40.0) || inside(60.0, 80.0 + k as f64) {
                    p[0] = 255;
                }
            }
            let f = Frame::new(k * 40_000_000, "cam", FrameImage::Gray(img));
            w.write_frame("/camera/image_raw", &f, FrameCompression::Raw)
                .unwrap();
        }
        w.finish().unwrap();
    }
    let cfg = tmp.path().join("blobs.toml");
    std::fs::write(
        &cfg,
        "kind = \"blobs\"\nseeds = [[40.0, 40.0], [60.0, 80.0]]\nthreshold = 128\n",
    )
    .unwrap();
    let ann = tmp.path().join("ann.mcap");
    let args: Vec<String> = [
        "track",
        "--mcap",
        &rec.display().to_string(),
        "--topic",
        "/camera/image_raw",
        "--config",
        &cfg.display().to_string(),
        "--out",
        &tmp.path().join("blobs.csv").display().to_string(),
        "--annotate",
        &ann.display().to_string(),
    ]
    .map(String::from)
    .to_vec();
    let started = start_live_demo(
        &args,
        &[
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "1",
            "--live-queue",
            "64",
        ],
    );
    let (r, _, _) = watch_and_compare(tmp.path(), started, &ann);
    assert_eq!(r["frames"].as_u64(), Some(8), "{r}");
    assert!(r["points"].as_u64().unwrap() >= 8 * 2, "{r}");
}

/// Record with the client while `child` runs, wait for `child`, and compare what the client got
/// with `mcap` (the recording of the same run): the compare report, the client's record report
/// and the child's stderr after the `live: waiting` line.
fn watch_and_compare(
    tmp: &Path,
    started: (Child, String, BufReader<ChildStderr>),
    mcap: &Path,
) -> (Value, Value, String) {
    let (mut child, url, err) = started;
    let received = tmp.join("received");
    let client = node()
        .args(["record", &url, &received.display().to_string()])
        .output()
        .unwrap();
    if !client.status.success() {
        // The run would wait for its client for ever.
        let _ = child.kill();
        let _ = child.wait();
        panic!(
            "client record failed: {}{}",
            String::from_utf8_lossy(&client.stdout),
            String::from_utf8_lossy(&client.stderr)
        );
    }
    let (_, stderr) = finish_demo(child, err);
    let got = ok_json(&client, "client record");
    assert_eq!(got["status"]["state"], "finished", "{got}");
    // With a queue longer than the run, the live thread cannot have dropped a step.
    assert_eq!(got["status"]["steps_dropped_busy"], 0, "{got}");
    assert!(stderr.contains("0 dropped (live thread busy)"), "{stderr}");
    let expected = tmp.join("expected");
    write_expected(mcap, &expected);
    let cmp = node()
        .args([
            "compare",
            &received.display().to_string(),
            &expected.display().to_string(),
        ])
        .output()
        .unwrap();
    (ok_json(&cmp, "client compare"), got, stderr)
}

/// The number of messages on `topic` in `mcap`.
fn count_on(mcap: &Path, topic: &str) -> u64 {
    McapFile::open(mcap)
        .unwrap()
        .messages_on(&[topic])
        .map(|m| m.unwrap())
        .count() as u64
}

/// `servo --live` on the KR210 AprilTag cell of the README (the example cell and task files): a
/// few seconds of real-time servoing (frames the pipeline drops are in neither), and the client
/// got exactly what run.mcap holds: every frame pixel for pixel, every annotation, the camera
/// calibration as `foxglove.CameraCalibration`, features, task errors, joint states and
/// commands.
#[test]
fn servo_live_streams_what_run_mcap_records() {
    if !live_common::isolated("servo_live_streams_what_run_mcap_records") {
        return;
    }
    let _lock = live_common::cell::one_cell_at_a_time();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tmp = tempfile::tempdir().unwrap();
    let mut cell = live_common::cell::CellProcess::start(&[
        "--cell",
        root.join("examples/cells/kr210_apriltag.toml")
            .to_str()
            .unwrap(),
        "--rsi-target",
        "127.0.0.1:49152",
    ]);
    cell.wait_camera("Aravis-Fake-VC01");
    let out = tmp.path().join("run");
    let args: Vec<String> = [
        "servo",
        "--task",
        root.join("examples/servo/kr210_apriltag.toml")
            .to_str()
            .unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--duration-s",
        "5",
    ]
    .map(String::from)
    .to_vec();
    // 5 s at the cell's 30 fps: at most about 150 steps (on 2 loaded cores, with the cell
    // rendering beside the loop and the client, 40 to 80), fewer than the live queue holds.
    let started = start_live_demo(
        &args,
        &[
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "1",
            "--live-queue",
            "256",
        ],
    );
    let (r, _, stderr) = watch_and_compare(tmp.path(), started, &out.join("run.mcap"));
    let (cell_ok, _, cell_err) = cell.stop();
    assert!(cell_ok, "{cell_err}");
    let mcap = out.join("run.mcap");
    let frames = count_on(&mcap, "/camera/image_raw");
    let steps = count_on(&mcap, "/vservo/features");
    // What the loop did at each recorded step (`servo`, `zero: no frame`, ...).
    let mut actions: BTreeMap<String, u64> = BTreeMap::new();
    for m in McapFile::open(&mcap)
        .unwrap()
        .messages_on(&["/vservo/task_error"])
    {
        let v: Value = serde_json::from_slice(&m.unwrap().data).unwrap();
        *actions
            .entry(v["action"].as_str().unwrap_or_default().to_string())
            .or_default() += 1;
    }
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    eprintln!(
        "servo --live: {r} ({frames} frames, {steps} steps recorded: {actions:?}; {} not recorded)\n{stderr}",
        summary["recording_dropped"]
    );
    assert!(frames >= 30, "{frames} frames recorded: {r}");
    assert!(
        actions.get("servo").copied().unwrap_or(0) >= 20,
        "{actions:?}"
    );
    assert_eq!(summary["recorded_steps"].as_u64(), Some(steps), "{summary}");
    assert_eq!(r["frames"].as_u64(), Some(frames), "{r}");
    assert_eq!(r["calibrations"].as_u64(), Some(1), "{r}");
    assert_eq!(count_on(&mcap, "/vservo/robot/joint_states"), steps);
    assert_eq!(count_on(&mcap, "/vservo/robot/joint_commands"), steps);
    // features and task_error per step; the desired corners on every step.
    assert_eq!(r["json_messages"].as_u64(), Some(2 * steps), "{r}");
    assert!(r["points"].as_u64().unwrap() >= 4 * steps, "{r}");
}

/// `track --camera --record --live` on Aravis's fake camera (the line tracker on its moving
/// edge): the client got exactly what the recording of the same run holds, frame for frame.
#[test]
fn track_camera_live_streams_what_record_writes() {
    if !live_common::isolated("track_camera_live_streams_what_record_writes") {
        return;
    }
    let Some(fake) = live_common::FakeCamera::start("W") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("edge.toml");
    std::fs::write(
        &cfg,
        "kind = \"line\"\ninit = [250.0, 450.0, 450.0, 250.0]\n[me]\nrange_px = 95\n",
    )
    .unwrap();
    let rec = tmp.path().join("run.mcap");
    let args: Vec<String> = [
        "track",
        "--camera",
        &format!("aravis:{}", fake.id()),
        "--config",
        cfg.to_str().unwrap(),
        "--frames",
        "60",
        "--fps",
        "100",
        "--record",
        rec.to_str().unwrap(),
        "--out",
        tmp.path().join("edge.csv").to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    let started = start_live_demo(
        &args,
        &[
            "--live",
            "127.0.0.1:0",
            "--live-wait",
            "1",
            "--live-queue",
            "128",
        ],
    );
    let (r, _, stderr) = watch_and_compare(tmp.path(), started, &rec);
    let file = McapFile::open(&rec).unwrap();
    let info = file.info().unwrap();
    let frames: u64 = info
        .topics
        .iter()
        .filter(|t| t.topic.ends_with("/image_raw"))
        .map(|t| t.message_count)
        .sum();
    let metrics = count_on(&rec, vservo::tools::capture::METRICS_TOPIC);
    eprintln!("track --camera --live: {r} ({frames} frames recorded)\n{stderr}");
    assert!(frames >= 60, "{frames} frames recorded: {r}");
    assert_eq!(r["frames"].as_u64(), Some(frames), "{r}");
    assert_eq!(metrics, frames);
    assert_eq!(r["json_messages"].as_u64(), Some(frames), "{r}");
    // The tracked segment's two ends on every frame.
    assert!(r["points"].as_u64().unwrap() >= 2 * frames, "{r}");
}

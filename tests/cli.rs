//! The command line: real images through `track-blobs`, and bad input everywhere giving one-line
//! errors with a non-zero exit, never a panic.

use assert_cmd::Command;
use std::path::Path;

const MIRE2: &str = "/usr/share/visp-images-data/ViSP-images/mire-2";

fn vservo() -> Command {
    Command::cargo_bin("vservo").unwrap()
}

/// Runs and expects failure with exactly one stderr line that contains every `needle`.
fn fails_with(args: &[&str], needles: &[&str]) {
    let out = vservo().args(args).output().unwrap();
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
fn track_blobs_follows_the_four_mire2_dots_through_every_frame() {
    assert!(
        Path::new(MIRE2).is_dir(),
        "{MIRE2} is missing: install the Debian package visp-images-data"
    );
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("blobs.csv");
    let pattern = format!("{MIRE2}/image.%04d.pgm");
    let out = vservo()
        .args([
            "track-blobs",
            "--images",
            &pattern,
            "--seed",
            "215,167",
            "--seed",
            "85,179",
            "--seed",
            "242,248",
            "--seed",
            "93,266",
            "--out",
        ])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,index,u,v,area,status"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let frames: std::collections::BTreeSet<u64> =
        rows.iter().map(|r| r[0].parse().unwrap()).collect();
    assert!(frames.len() >= 500, "only {} frames", frames.len());
    assert_eq!(
        frames.first(),
        Some(&1),
        "frames are numbered as in the file names"
    );
    assert_eq!(rows.len(), 4 * frames.len());
    assert!(rows.iter().all(|r| r[5] == "ok"), "a dot was lost");
    // Smooth tracks: no dot jumps far from one frame to the next.
    for index in 0..4 {
        let track: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r[1] == index.to_string())
            .map(|r| (r[2].parse().unwrap(), r[3].parse().unwrap()))
            .collect();
        let jump = track
            .windows(2)
            .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
            .fold(0.0, f64::max);
        assert!(jump < 20.0, "dot {index} jumps {jump} px");
    }
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn bad_input_gives_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().display().to_string();
    // Unreadable image.
    write(&dir.path().join("bad.0001.pgm"), b"this is not an image");
    fails_with(
        &[
            "track-blobs",
            "--images",
            &format!("{d}/bad.%04d.pgm"),
            "--seed",
            "1,1",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["bad.0001.pgm"],
    );
    // Empty (0 x 0) image.
    write(&dir.path().join("empty.0001.pgm"), b"P5\n0 0\n255\n");
    fails_with(
        &[
            "track-blobs",
            "--images",
            &format!("{d}/empty.%04d.pgm"),
            "--seed",
            "1,1",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["empty.0001.pgm"],
    );
    // Wrong patterns: no placeholder; nothing matches.
    fails_with(
        &[
            "track-blobs",
            "--images",
            &format!("{d}/image.pgm"),
            "--seed",
            "1,1",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["image.pgm"],
    );
    fails_with(
        &[
            "track-blobs",
            "--images",
            &format!("{d}/nothing.%04d.png"),
            "--seed",
            "1,1",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["nothing.%04d.png"],
    );
    fails_with(
        &[
            "track-blobs",
            "--images",
            "/nonexistent-dir/image.%04d.pgm",
            "--seed",
            "1,1",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["/nonexistent-dir"],
    );
    // Seeds: outside the image, malformed.
    let mire = format!("{MIRE2}/image.%04d.pgm");
    fails_with(
        &[
            "track-blobs",
            "--images",
            &mire,
            "--seed",
            "5000,10",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["5000"],
    );
    fails_with(
        &[
            "track-blobs",
            "--images",
            &mire,
            "--seed",
            "12;4",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["12;4"],
    );
    fails_with(
        &[
            "track-blobs",
            "--images",
            &mire,
            "--seed",
            "nan,4",
            "--out",
            &format!("{d}/o.csv"),
        ],
        &["nan"],
    );
    // Output that cannot be written.
    fails_with(
        &[
            "track-blobs",
            "--images",
            &mire,
            "--seed",
            "215,167",
            "--out",
            "/nonexistent-dir/o.csv",
        ],
        &["/nonexistent-dir/o.csv"],
    );
    // Camera files: missing, malformed.
    fails_with(
        &[
            "demo",
            "pre-align",
            "--camera",
            "/nonexistent/cam.yaml",
            "--out",
            &format!("{d}/run"),
        ],
        &["/nonexistent/cam.yaml"],
    );
    write(&dir.path().join("cam.yaml"), b"image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0]\n");
    fails_with(
        &[
            "demo",
            "pre-align",
            "--camera",
            &format!("{d}/cam.yaml"),
            "--out",
            &format!("{d}/run"),
        ],
        &["cam.yaml", "camera_matrix.data"],
    );
    // Scenario files: missing, malformed.
    fails_with(
        &["demo", "pre-align", "--scenario", "/nonexistent/s.json"],
        &["/nonexistent/s.json"],
    );
    write(&dir.path().join("s.json"), b"{\"name\": 3}");
    fails_with(
        &["demo", "pre-align", "--scenario", &format!("{d}/s.json")],
        &["s.json"],
    );
}

#[test]
fn printed_scenario_runs_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = vservo()
        .args(["demo", "pre-align", "--print-scenario"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let path = dir.path().join("s.json");
    std::fs::write(&path, &out.stdout).unwrap();
    let parsed = vservo::tasks::pre_align::scenario::PreAlignScenario::load(&path).unwrap();
    assert_eq!(
        parsed,
        vservo::tasks::pre_align::scenario::PreAlignScenario::builtin()
    );
}

/// `--paper` turns off every deviation of docs/papers.md that has a setting, in each demo's
/// scenario, and nothing else: the printed scenario equals the built-in with exactly those
/// fields changed (checked here field by field against the table's "turned off by" column).
#[test]
fn paper_flag_selects_the_printed_forms_of_every_demo() {
    use serde_json::{json, Value};
    let printed = |demo: &str, paper: bool| -> Value {
        let mut args = vec!["demo", demo, "--print-scenario"];
        if paper {
            args.push("--paper");
        }
        let out = vservo().args(&args).output().unwrap();
        assert!(out.status.success(), "{demo}: {out:?}");
        serde_json::from_slice(&out.stdout).unwrap()
    };
    // JSON pointer -> the paper's value.
    let step1 = |prefix: &str| -> Vec<(String, Value)> {
        [
            ("/law/posture_gain", json!(0.0)),
            ("/control/saturate_joint_limits", json!(false)),
            ("/control/marker_acceptance", Value::Null),
            ("/control/min_tracked_markers", json!(4)),
            ("/control/stall_s", Value::Null),
        ]
        .into_iter()
        .map(|(p, v)| (format!("{prefix}{p}"), v))
        .collect()
    };
    let mut full = step1("/step1");
    for (p, v) in [
        ("/correct_alignment_bias", json!(false)),
        ("/error_median_frames", json!(1)),
        ("/multitask/mobile_desired", json!("constant")),
        ("/multitask/projector", json!("paper")),
        ("/self_motion_posture_gain", json!(0.0)),
        ("/multitask/thresholds/co_planar_rho_px", json!(1.0)),
        ("/multitask/thresholds/co_linear_rho_px", json!(1.0)),
        ("/multitask/thresholds/co_point_mobile_k_px", json!(1.0)),
        ("/multitask/thresholds/co_point_mobile_n_px", json!(1.0)),
        ("/multitask/thresholds/co_point_fixed_k_px", json!(1.0)),
        ("/multitask/thresholds/co_point_fixed_n_px", json!(1.0)),
        ("/offset_in_measured_image", json!(false)),
    ] {
        full.push((p.into(), v));
    }
    let peg: Vec<(String, Value)> = [
        ("/servo/width_gain_per_s", json!(0.0)),
        ("/servo/width_switch_frames", json!(1)),
        ("/servo/threshold_v_px", json!(1.0)),
        ("/servo/vanishing_switch_frames", json!(1)),
        ("/servo/threshold_transl_px", json!(0.1)),
        ("/servo/threshold_longitudinal_px", json!(1.0)),
        ("/servo/estimate_tool", json!(false)),
    ]
    .into_iter()
    .map(|(p, v)| (p.to_string(), v))
    .collect();
    let mut names = vec!["/name".to_string()];
    for (demo, fields, extra_names) in [
        ("pre-align", step1(""), vec![]),
        ("plug-socket", full.clone(), vec!["/step1/name"]),
        ("cup-lid", full, vec!["/step1/name"]),
        ("peg-in-hole", peg, vec![]),
    ] {
        let (ours, paper) = (printed(demo, false), printed(demo, true));
        let mut expected = ours.clone();
        let mut changed = 0;
        for (ptr, v) in &fields {
            let slot = expected
                .pointer_mut(ptr)
                .unwrap_or_else(|| panic!("{demo}: no field {ptr}"));
            changed += usize::from(*slot != *v);
            *slot = v.clone();
        }
        names.truncate(1);
        names.extend(extra_names.iter().map(|s| s.to_string()));
        for ptr in &names {
            let name = expected.pointer_mut(ptr).unwrap();
            *name = json!(format!("{}-paper", name.as_str().unwrap()));
        }
        assert_eq!(
            paper, expected,
            "{demo}: --paper changes other fields or misses one"
        );
        // The built-ins do deviate: the flag changes something in each.
        assert!(
            changed >= 1,
            "{demo}: no deviation field differs from the paper"
        );
    }
}

/// `vservo robot` on the KR210 URDF equals the hand-written `control::kr210` chain to 1e-9
/// (forward kinematics and Jacobian), at seeded joint positions within the limits.
#[test]
fn robot_prints_the_urdf_chains_kinematics_as_the_hand_written_chain() {
    use rand::{Rng, SeedableRng};
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("control/urdf/kr210l150.urdf");
    let chain = vservo_control::kr210::kr210_l150();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    for _ in 0..3 {
        let q: Vec<f64> = chain
            .joints
            .iter()
            .map(|j| rng.gen_range(j.lower_rad.max(-3.0)..j.upper_rad.min(3.0)))
            .collect();
        let joints = q
            .iter()
            .map(|v| format!("{v:.17}"))
            .collect::<Vec<_>>()
            .join(",");
        let out = vservo()
            .args(["robot", "--urdf"])
            .arg(&urdf)
            .args([
                "--base",
                "base_link",
                "--tip",
                "tool0",
                "--joints",
                &joints,
                "--json",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let qv = nalgebra::DVector::from_vec(
            v["q_rad"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect(),
        );
        let pose = chain.forward(&qv).unwrap();
        let r = pose.rotation.to_rotation_matrix();
        let xyz = &v["base_from_tip"]["xyz_m"];
        for k in 0..3 {
            assert!((xyz[k].as_f64().unwrap() - pose.translation.vector[k]).abs() < 1e-9);
            for c in 0..3 {
                let got = v["base_from_tip"]["rotation"][k][c].as_f64().unwrap();
                assert!((got - r[(k, c)]).abs() < 1e-9, "R[{k}][{c}]");
            }
        }
        let jac = chain.jacobian(&qv).unwrap();
        for i in 0..6 {
            for c in 0..6 {
                let got = v["jacobian"][i][c].as_f64().unwrap();
                assert!((got - jac[(i, c)]).abs() < 1e-9, "J[{i}][{c}]");
            }
        }
    }
    let urdf = urdf.to_str().unwrap();
    let bad: [(&str, &str, &str, &[&str]); 5] = [
        ("no/such.urdf", "tool0", "0,0,0,0,0,0", &["no/such.urdf"]),
        (urdf, "tool9", "0,0,0,0,0,0", &["tool9"]),
        (
            urdf,
            "tool0",
            "0,0,0",
            &["--joints", "3 values", "6 joints"],
        ),
        (urdf, "tool0", "0,x,0,0,0,0", &["--joints", "`x`"]),
        (urdf, "tool0", "9,0,0,0,0,0", &["outside its limits"]),
    ];
    for (file, tip, joints, needles) in bad {
        fails_with(
            &[
                "robot",
                "--urdf",
                file,
                "--base",
                "base_link",
                "--tip",
                tip,
                "--joints",
                joints,
            ],
            needles,
        );
    }
}

/// `--shard 0/2` and `--shard 1/2` of a `--trials 5` batch write the whole batch's trials.csv
/// rows between them, in order (contiguous blocks with the batch-wide indices and seeds).
#[test]
fn shards_of_a_batch_together_write_the_whole_batchs_rows() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = vservo::tasks::pre_align::scenario::PreAlignScenario::builtin();
    s.control.max_steps = 5;
    let scenario = dir.path().join("short.json");
    std::fs::write(&scenario, serde_json::to_string(&s).unwrap()).unwrap();
    let scenario = scenario.to_str().unwrap();
    let run = |name: &str, shard: Option<&str>| -> String {
        let out = dir.path().join(name);
        let mut args = vec![
            "demo",
            "pre-align",
            "--scenario",
            scenario,
            "--trials",
            "5",
            "--seed",
            "3",
            "--no-record",
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(sh) = shard {
            args.extend(["--shard", sh]);
        }
        let o = vservo().args(&args).output().unwrap();
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        std::fs::read_to_string(out.join("trials.csv")).unwrap()
    };
    let whole = run("whole", None);
    let (a, b) = (run("s0", Some("0/2")), run("s1", Some("1/2")));
    assert_eq!(whole.lines().count(), 6, "{whole}");
    assert_eq!(a.lines().count(), 3, "{a}");
    assert_eq!(b.lines().count(), 4, "{b}");
    let header = whole.lines().next().unwrap();
    assert_eq!(a.lines().next(), Some(header));
    assert_eq!(b.lines().next(), Some(header));
    let joined: Vec<&str> = std::iter::once(header)
        .chain(a.lines().skip(1))
        .chain(b.lines().skip(1))
        .collect();
    assert_eq!(joined, whole.lines().collect::<Vec<_>>());
    assert!(b.lines().nth(1).unwrap().starts_with("2,5,"), "{b}");
    fails_with(
        &["demo", "pre-align", "--trials", "4", "--shard", "2/2"],
        &["--shard `2/2`", "I/N"],
    );
    fails_with(
        &[
            "demo",
            "pre-align",
            "--trials",
            "1",
            "--shard",
            "0/2",
            "--no-record",
        ],
        &["--shard 0/2", "--trials N"],
    );
    fails_with(
        &["demo", "peg-in-hole", "--trials", "4", "--shard", "0/2"],
        &["--shard", "pre-align"],
    );
}

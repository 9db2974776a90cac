//! `vservo track-line` on ViSP's `line/` sequence (visp-images-data, read at test time; with a
//! parameter file, and with the defaults from ViSP's own initialisation) and on
//! bad input: init outside the image or identical points, a missing frame, a uniform image, a
//! bad parameter file.

use assert_cmd::Command;
use std::path::Path;

const LINE_DIR: &str = "/usr/share/visp-images-data/ViSP-images/line";

fn line_dir() -> &'static Path {
    let d = Path::new(LINE_DIR);
    assert!(
        d.is_dir(),
        "{LINE_DIR} is missing: install Debian's visp-images-data (apt-get install visp-images-data)"
    );
    d
}

fn rows(csv: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,a,b,c,rho,theta,sites,status"));
    lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn run(images: &str, init: &str, out: &Path, params: Option<&Path>) -> assert_cmd::assert::Assert {
    let mut cmd = Command::cargo_bin("vservo").unwrap();
    cmd.args(["track-line", "--images", images, "--init", init, "--out"])
        .arg(out);
    if let Some(p) = params {
        cmd.arg("--params").arg(p);
    }
    cmd.assert()
}

fn params_file(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("me.toml");
    std::fs::write(&p, "sample_step_px = 5.0\nrange_px = 15\n").unwrap();
    p
}

#[test]
fn tracks_visp_line_with_a_params_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lines.csv");
    let pattern = format!("{}/image.%04d.pgm", line_dir().display());
    let params = params_file(tmp.path());
    run(&pattern, "161,60,275,200", &out, Some(&params)).success();
    let rows = rows(&out);
    assert_eq!(rows.len(), 33);
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], (k + 1).to_string());
        assert_eq!(r[7], "ok", "row {r:?}");
        let (a, b, c): (f64, f64, f64) = (
            r[1].parse().unwrap(),
            r[2].parse().unwrap(),
            r[3].parse().unwrap(),
        );
        let (rho, theta): (f64, f64) = (r[4].parse().unwrap(), r[5].parse().unwrap());
        assert!(a >= 0.0 && (a * a + b * b - 1.0).abs() < 1e-6);
        assert!(
            (rho + c).abs() < 1e-5
                && (theta.cos() - a).abs() < 1e-6
                && (theta.sin() - b).abs() < 1e-6
        );
        assert!(r[6].parse::<usize>().unwrap() >= 5);
    }
}

fn one_line_error(a: assert_cmd::assert::Assert, must_contain: &str) {
    let out = a.failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].starts_with("error:") && lines[0].contains(must_contain),
        "{err}"
    );
}

#[test]
fn bad_init_is_a_one_line_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lines.csv");
    let pattern = format!("{}/image.%04d.pgm", line_dir().display());
    one_line_error(run(&pattern, "161,60,900,200", &out, None), "outside");
    one_line_error(run(&pattern, "161,60,161,60", &out, None), "init points");
    one_line_error(run(&pattern, "161,60,275", &out, None), "U1,V1,U2,V2");
    one_line_error(run(&pattern, "-5,60,275,200", &out, None), "outside");
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "mask_size = 4\n").unwrap();
    one_line_error(
        run(&pattern, "161,60,275,200", &out, Some(&bad)),
        "mask_size",
    );
    std::fs::write(&bad, "range_px = \"x\"\n").unwrap();
    one_line_error(
        run(&pattern, "161,60,275,200", &out, Some(&bad)),
        "bad.toml",
    );
}

#[test]
fn a_missing_frame_is_a_lost_row_and_tracking_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("seq");
    std::fs::create_dir(&seq).unwrap();
    for k in (1..=8).filter(|k| *k != 4) {
        let name = format!("image.{k:04}.pgm");
        std::os::unix::fs::symlink(line_dir().join(&name), seq.join(&name)).unwrap();
    }
    let out = tmp.path().join("lines.csv");
    let params = params_file(tmp.path());
    run(
        &format!("{}/image.%04d.pgm", seq.display()),
        "161,60,275,200",
        &out,
        Some(&params),
    )
    .success();
    let rows = rows(&out);
    assert_eq!(rows.len(), 8);
    for r in &rows {
        let expected = if r[0] == "4" { "lost" } else { "ok" };
        assert_eq!(r[7], expected, "{r:?}");
    }
}

#[test]
fn a_uniform_image_gives_lost_rows_not_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    for k in 1..=3 {
        let img = image::GrayImage::from_pixel(64, 48, image::Luma([128]));
        img.save(tmp.path().join(format!("image.{k:04}.pgm")))
            .unwrap();
    }
    let out = tmp.path().join("lines.csv");
    run(
        &format!("{}/image.%04d.pgm", tmp.path().display()),
        "10,10,50,40",
        &out,
        None,
    )
    .success();
    let rows = rows(&out);
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|r| r[7] == "lost" && r[1].is_empty()));
}

/// `(rho, theta)` of every row, `None` for a lost one.
fn polar_rows(rows: &[Vec<String>]) -> Vec<Option<(f64, f64)>> {
    rows.iter()
        .map(|r| (r[7] == "ok").then(|| (r[4].parse().unwrap(), r[5].parse().unwrap())))
        .collect()
}

/// ViSP's own tracking of `line/` starts from (129, 20) -> (304, 236); the edge moves up to
/// 15-20 px along its normal per frame, more than the default 10 px search. With the default
/// parameters (motion prediction, a wider second search when most sites fail) every frame is
/// tracked, and the line stays where a plain 20 px search without prediction puts it (ViSP's
/// range). Measured: at most 0.05 deg and 0.05 px apart (at the foot of the image centre on the
/// range-20 line); before the prediction and the second search the defaults lost frames 23-33.
#[test]
fn tracks_visp_line_from_visp_init_with_the_defaults() {
    let tmp = tempfile::tempdir().unwrap();
    let pattern = format!("{}/image.%04d.pgm", line_dir().display());
    let init = "129,20,304,236";
    let out = tmp.path().join("defaults.csv");
    run(&pattern, init, &out, None).success();
    let got = polar_rows(&rows(&out));
    let reference = tmp.path().join("range20.toml");
    std::fs::write(
        &reference,
        "range_px = 20\npredict_motion = false\nretry_range_px = 0\n",
    )
    .unwrap();
    let out20 = tmp.path().join("range20.csv");
    run(&pattern, init, &out20, Some(&reference)).success();
    let want = polar_rows(&rows(&out20));
    assert_eq!(got.len(), 33);
    assert_eq!(want.len(), 33);
    let (mut worst_deg, mut worst_px) = (0.0f64, 0.0f64);
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        let frame = k + 1;
        let (rho, theta) = g.unwrap_or_else(|| panic!("frame {frame} lost with the defaults"));
        let (rho20, theta20) = w.unwrap_or_else(|| panic!("frame {frame} lost with range 20"));
        // Both lines have θ in (-π/2, π/2] and the edge stays near -40 deg: no wrap.
        let angle_deg = (theta - theta20).to_degrees().abs();
        // Distance of our line from the foot of the image centre on the reference line.
        let (cu, cv) = (182.0, 128.0);
        let d = cu * theta20.cos() + cv * theta20.sin() - rho20;
        let (fu, fv) = (cu - d * theta20.cos(), cv - d * theta20.sin());
        let offset_px = (fu * theta.cos() + fv * theta.sin() - rho).abs();
        assert!(
            angle_deg < 0.25 && offset_px < 0.25,
            "frame {frame}: {angle_deg} deg, {offset_px} px from the range-20 line"
        );
        worst_deg = worst_deg.max(angle_deg);
        worst_px = worst_px.max(offset_px);
    }
    println!("defaults vs range 20: at most {worst_deg:.3} deg, {worst_px:.3} px");
}

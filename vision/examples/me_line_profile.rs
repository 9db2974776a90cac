//! Tracks ViSP's `line/` sequence (visp-images-data) `reps` times with the ViSP-equivalent
//! parameters of `benches/me_lines.rs` (or ours with `ours`), for profilers (`valgrind
//! --tool=callgrind` counts instructions repeatably on a busy machine) and prints the fitted line
//! of every frame of the last run, so that two builds can be compared bit for bit, then (on
//! stderr) the median and fastest time per frame (init + 32 tracked frames, divided by 32, as in
//! `benches/me_lines.rs`).
//!
//! `cargo run --release -p vservo-vision --example me_line_profile -- [visp|ours] [reps]`

use vservo_calib::ImagePoint;
use vservo_vision::{MeLineTracker, MeParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map_or("visp", |s| s.as_str());
    let reps: usize = args.get(2).map_or(Ok(20), |s| s.parse())?;
    let dir = "/usr/share/visp-images-data/ViSP-images/line";
    let frames = (1..=33)
        .map(|k| {
            let p = format!("{dir}/image.{k:04}.pgm");
            image::open(&p)
                .map(|i| i.to_luma8())
                .map_err(|e| format!("{p}: {e} (install visp-images-data)"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let (params, p1, p2) = match which {
        "visp" => (
            MeParams::visp_line_example(),
            ImagePoint::new(191.0, 96.0),
            ImagePoint::new(211.0, 122.0),
        ),
        "ours" => (
            MeParams {
                sample_step_px: 5.0,
                range_px: 15,
                ..MeParams::default()
            },
            ImagePoint::new(161.0, 60.0),
            ImagePoint::new(275.0, 200.0),
        ),
        other => return Err(format!("parameter set {other:?}: expected visp or ours").into()),
    };
    let mut checksum = Vec::new();
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = std::time::Instant::now();
        let mut t = MeLineTracker::new(params.clone())?;
        t.init_gray(&frames[0], p1, p2)?;
        checksum.clear();
        for f in &frames[1..] {
            let m = t.track_gray(f)?;
            let m = m.tracked().ok_or("lost")?;
            checksum.push((m.line.a, m.line.b, m.line.c, m.sites));
        }
        times.push(t0.elapsed().as_secs_f64() / 32.0);
    }
    times.sort_by(f64::total_cmp);
    for (k, (a, b, c, n)) in checksum.iter().enumerate() {
        println!("{k:2} {a:.17e} {b:.17e} {c:.17e} {n}");
    }
    if let (Some(best), Some(median)) = (times.first(), times.get(times.len() / 2)) {
        eprintln!(
            "MeLineTracker line/ ({which}): median {:.1} us/frame, fastest {:.1} us/frame over {reps} runs",
            median * 1e6,
            best * 1e6
        );
    }
    Ok(())
}

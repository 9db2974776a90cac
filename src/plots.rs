//! The figures of a run: error norm per arm against time (paper Fig. 9(d)) and the feature
//! trajectories drawn over the first frame (paper Fig. 9(a)/(b)).

use crate::demo::RunOutcome;
use anyhow::{anyhow, Context, Result};
use image::{Rgb, RgbImage};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;
use vservo_vision::FrameImage;

/// Fonts tried for plot text (Debian `fonts-dejavu-core`).
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

static FONT: Once = Once::new();

fn register_font() -> Result<()> {
    let mut ok = false;
    FONT.call_once(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    break;
                }
            }
        }
    });
    for p in FONT_PATHS {
        ok |= Path::new(p).exists();
    }
    if ok {
        Ok(())
    } else {
        Err(anyhow!("no font found (install fonts-dejavu-core)"))
    }
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// One curve of a time-series plot.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// (time s, value) samples; non-finite values are skipped (and non-positive ones on a log axis).
    pub points: Vec<(f64, f64)>,
}

/// A time-series figure: one curve per series, linear or log y axis.
pub fn time_series(
    path: &Path,
    title: &str,
    y_label: &str,
    series: &[Series],
    log_y: bool,
) -> Result<()> {
    register_font()?;
    let keep = |v: f64| v.is_finite() && (!log_y || v > 0.0);
    let vals: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| keep(*v))
        .collect();
    let t_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1e-3, f64::max);
    let (lo, hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    let (lo, hi) = if vals.is_empty() {
        (0.1, 1.0)
    } else {
        (lo, hi)
    };
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70);
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart.map_err(|e| anyhow!("{e}"))?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc(y_label)
                .draw()
                .map_err(|e| anyhow!("{e}"))?;
            for (i, s) in series.iter().enumerate() {
                let c = COLORS[i % COLORS.len()];
                let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(|p| keep(p.1)).collect();
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                    .map_err(|e| anyhow!("{e}"))?
                    .label(s.label.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| anyhow!("{e}"))?;
        }};
    }
    if log_y {
        let (lo, hi) = (lo.max(1e-4) / 1.5, hi.max(lo * 10.0) * 1.5);
        draw!(builder.build_cartesian_2d(0.0..t_max, (lo..hi).log_scale()));
    } else {
        let pad = 0.05 * (hi - lo).max(1.0);
        draw!(builder.build_cartesian_2d(0.0..t_max, (lo.min(0.0) - pad)..(hi + pad)));
    }
    root.present()
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok(())
}

/// Per-arm series of one record field.
pub fn per_arm(
    outcome: &RunOutcome,
    sides: &[String],
    f: impl Fn(&crate::pre_align::ArmStepRecord) -> f64,
) -> Vec<Series> {
    sides
        .iter()
        .enumerate()
        .map(|(i, side)| Series {
            label: format!("{side} arm"),
            points: outcome
                .records
                .iter()
                .filter_map(|r| r.arms.get(i).map(|a| (r.t_s, f(a))))
                .collect(),
        })
        .collect()
}

/// Error norm ‖e‖ of each arm to its final desired features against time, log scale
/// (paper Fig. 9(d)).
pub fn error_norms(path: &Path, outcome: &RunOutcome, sides: &[String]) -> Result<()> {
    let series = per_arm(outcome, sides, |a| a.error_norm_px);
    time_series(
        path,
        "Error |s - s*| to the final features, per arm (fixed camera)",
        "|e| (px)",
        &series,
        true,
    )
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// Draw a straight segment (DDA, one pixel wide).
fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for k in 0..=n {
        let t = k as f64 / n as f64;
        put(
            img,
            (a.0 + t * (b.0 - a.0)).round() as i64,
            (a.1 + t * (b.1 - a.1)).round() as i64,
            c,
        );
    }
}

fn cross(img: &mut RgbImage, p: (f64, f64), r: f64, c: Rgb<u8>) {
    line(img, (p.0 - r, p.1), (p.0 + r, p.1), c);
    line(img, (p.0, p.1 - r), (p.0, p.1 + r), c);
}

/// The trajectory of every marker centroid over the run, drawn over the first frame: yellow
/// (first arm) / magenta (second arm) followed tracks, cyan dots at the planned waypoints when the
/// run was planned, a white cross at each desired feature (paper Fig. 9(a)-(b)).
pub fn feature_trajectories(path: &Path, outcome: &RunOutcome) -> Result<()> {
    let mut img = match &outcome.first_frame.image {
        FrameImage::Rgb(c) => c.clone(),
        FrameImage::Gray(g) => image::DynamicImage::ImageLuma8(g.clone()).to_rgb8(),
    };
    let track_colors = [Rgb([255, 220, 0]), Rgb([255, 0, 255])];
    // Planned image trajectories (cyan dots at the waypoints), under the followed ones.
    if let Some(plan) = &outcome.plan {
        for wp in plan.right.iter().chain(&plan.left) {
            for p in wp {
                let (u, v) = (p.u_px.round() as i64, p.v_px.round() as i64);
                for (du, dv) in [(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1)] {
                    put(&mut img, u + du, v + dv, Rgb([0, 230, 255]));
                }
            }
        }
    }
    let n_arms = outcome.records.first().map_or(0, |r| r.arms.len());
    for a in 0..n_arms {
        let c = track_colors[a % 2];
        for k in 0..4 {
            let pts: Vec<(f64, f64)> = outcome
                .records
                .iter()
                .filter_map(|r| r.arms.get(a))
                .map(|s| (s.s_px[2 * k], s.s_px[2 * k + 1]))
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect();
            for w in pts.windows(2) {
                line(&mut img, w[0], w[1], c);
            }
            if let Some(s) = outcome.records.first().and_then(|r| r.arms.get(a)) {
                cross(
                    &mut img,
                    (s.s_star_px[2 * k], s.s_star_px[2 * k + 1]),
                    5.0,
                    Rgb([255, 255, 255]),
                );
            }
        }
    }
    img.save(path)
        .with_context(|| format!("{}: cannot write", path.display()))
}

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

const COLORS: [RGBColor; 2] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];

/// Error norm ‖e‖ of each arm against time, log scale.
pub fn error_norms(path: &Path, outcome: &RunOutcome, sides: &[String]) -> Result<()> {
    register_font()?;
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let t_max = outcome.records.last().map_or(1.0, |r| r.t_s).max(1e-3);
    let finite = |v: f64| v.is_finite() && v > 0.0;
    let vals: Vec<f64> = outcome
        .records
        .iter()
        .flat_map(|r| r.arms.iter().map(|a| a.error_norm_px))
        .filter(|v| finite(*v))
        .collect();
    let y_max = vals.iter().copied().fold(1.0, f64::max) * 1.5;
    let y_min = vals.iter().copied().fold(y_max, f64::min).max(1e-4) / 1.5;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Feature error norm |e| per arm (fixed camera)",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, (y_min..y_max).log_scale())
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("|e| (px)")
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (i, side) in sides.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let pts: Vec<(f64, f64)> = outcome
            .records
            .iter()
            .filter_map(|r| r.arms.get(i).map(|a| (r.t_s, a.error_norm_px)))
            .filter(|p| finite(p.1))
            .collect();
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?
            .label(format!("{side} arm"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{path:?}: {e}"))?;
    Ok(())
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
/// (left arm) / magenta (right arm) tracks, a white cross at each desired feature.
pub fn feature_trajectories(path: &Path, outcome: &RunOutcome) -> Result<()> {
    let mut img = match &outcome.first_frame.image {
        FrameImage::Rgb(c) => c.clone(),
        FrameImage::Gray(g) => image::DynamicImage::ImageLuma8(g.clone()).to_rgb8(),
    };
    let track_colors = [Rgb([255, 220, 0]), Rgb([255, 0, 255])];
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

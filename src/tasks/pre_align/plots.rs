//! The figures of a pre-alignment run: error norm per arm against time (paper Fig. 9(d)) and
//! the feature trajectories drawn over the first frame (paper Fig. 9(a)/(b)).

use super::episode::RunOutcome;
#[allow(unused_imports)]
use super::*;
use crate::runtime::plots::{time_series, Series};
use anyhow::{Context, Result};
use image::{Rgb, RgbImage};
use std::path::Path;
use vservo_vision::FrameImage;

/// Per-arm series of one record field.
pub fn per_arm(
    outcome: &RunOutcome,
    sides: &[String],
    f: impl Fn(&crate::tasks::pre_align::ArmStepRecord) -> f64,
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

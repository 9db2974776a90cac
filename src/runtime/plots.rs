//! Generic figures of a run: time series of named series (the tasks' figures are built on it).

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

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

/// The series colours, in order.
pub const COLORS: [RGBColor; 4] = [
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

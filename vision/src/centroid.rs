//! Measuring one segmented component: shape moments and the sub-pixel centroid.
//!
//! The centroid is the first moment of a *soft membership* weight in [0, 1], so anti-aliased
//! edge pixels count by the fraction of the marker they hold:
//!
//! - the marker level `fg` is the mean pixel value (grey, or RGB for colour blobs) of the
//!   component's interior (pixels whose 8 neighbours are all in the component);
//! - the background level `bg` is the per-channel median of the non-component pixels on the
//!   outer ring of the moment window (the component's bounding box grown by
//!   `centroid_margin_px`);
//! - a pixel value `p` gets `w = clamp(((p - bg) · (fg - bg)) / |fg - bg|², 0, 1)`: its projection
//!   on the background → marker segment. Pixel values of an anti-aliased render are a linear mix
//!   of the two levels, so `w` is the area coverage, for grey and for any marker colour alike;
//! - weights below `soft_weight_floor` are set to 0 (background noise), and pixels of another
//!   component are excluded;
//! - for colour blobs with `max_blend_residual` set, a pixel farther than `max_blend_residual ×
//!   |fg − bg|` from the bg → fg
//!   segment in RGB is not a blend of marker and background (another object's colour inside the
//!   window: with an orange background and a magenta mark, a blue pixel projects to w = 1) and
//!   is excluded too.
//!
//! Circularity is the axis ratio `sqrt(λ_min / λ_max)` of the eigenvalues of the binary
//! component's second central moments (1 for a disc, b/a for an ellipse).

use image::{GrayImage, RgbImage};
use vservo_calib::ImagePoint;

use crate::blob::{Blob, BlobParams, PixelRect};
use crate::cv::{label_at, ComponentStat};
use crate::measurement::LostReason;

/// Pixel values as the soft membership sees them: 1 channel (grey or luma) or 3 (RGB).
#[derive(Clone, Copy)]
pub(crate) enum PixelSource<'a> {
    /// Grey frame.
    Gray(&'a GrayImage),
    /// RGB frame read as luma (grey blob kind).
    Luma(&'a RgbImage),
    /// RGB frame, all three channels (colour blob kind).
    Rgb(&'a RgbImage),
}

fn luma(p: &[u8; 3]) -> f64 {
    0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64
}

impl PixelSource<'_> {
    fn channels(&self) -> usize {
        match self {
            PixelSource::Rgb(_) => 3,
            _ => 1,
        }
    }
    /// Values of pixel (x, y); unused channels are 0. The caller keeps (x, y) in the image.
    fn value(&self, x: u32, y: u32) -> [f64; 3] {
        match self {
            PixelSource::Gray(g) => [g.get_pixel(x, y).0[0] as f64, 0.0, 0.0],
            PixelSource::Luma(c) => [luma(&c.get_pixel(x, y).0), 0.0, 0.0],
            PixelSource::Rgb(c) => {
                let p = c.get_pixel(x, y).0;
                [p[0] as f64, p[1] as f64, p[2] as f64]
            }
        }
    }
    fn intensity(&self, x: u32, y: u32) -> f64 {
        match self {
            PixelSource::Gray(g) => g.get_pixel(x, y).0[0] as f64,
            PixelSource::Luma(c) | PixelSource::Rgb(c) => luma(&c.get_pixel(x, y).0),
        }
    }
    fn dimensions(&self) -> (u32, u32) {
        match self {
            PixelSource::Gray(g) => g.dimensions(),
            PixelSource::Luma(c) | PixelSource::Rgb(c) => c.dimensions(),
        }
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Circularity (axis ratio) of the binary component from its second central moments.
pub(crate) fn circularity(labels: &[i32], roi: &PixelRect, stat: &ComponentStat) -> f64 {
    let b = stat.bbox;
    let (mut n, mut su, mut sv, mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for y in b.y..b.y_end() {
        for x in b.x..b.x_end() {
            if label_at(labels, roi, x, y) == stat.label {
                let (u, v) = ((x - b.x) as f64, (y - b.y) as f64);
                n += 1.0;
                su += u;
                sv += v;
                suu += u * u;
                svv += v * v;
                suv += u * v;
            }
        }
    }
    if n < 1.0 {
        return 0.0;
    }
    let (mu, mv) = (su / n, sv / n);
    // Pixel-square variance 1/12 added on both axes so a 1-pixel-wide line is not degenerate.
    let a = suu / n - mu * mu + 1.0 / 12.0;
    let c = svv / n - mv * mv + 1.0 / 12.0;
    let bb = suv / n - mu * mv;
    let mean = 0.5 * (a + c);
    let dev = (0.25 * (a - c) * (a - c) + bb * bb).sqrt();
    let (l_max, l_min) = (mean + dev, (mean - dev).max(0.0));
    if l_max <= 0.0 {
        return 0.0;
    }
    (l_min / l_max).sqrt()
}

/// The soft-membership centroid of one component (see the module docs), as a [`Blob`].
pub(crate) fn measure(
    src: PixelSource<'_>,
    labels: &[i32],
    roi: &PixelRect,
    stat: &ComponentStat,
    circularity: f64,
    params: &BlobParams,
) -> Result<Blob, LostReason> {
    let (w_img, h_img) = src.dimensions();
    let nch = src.channels();
    let b = stat.bbox;
    let in_comp = |x: i64, y: i64| -> bool {
        x >= 0 && y >= 0 && label_at(labels, roi, x as u32, y as u32) == stat.label
    };

    // Marker level from the interior, mean intensity over the whole component.
    let (mut fg, mut n_in) = ([0.0; 3], 0.0);
    let (mut fg_all, mut n_all, mut sum_i) = ([0.0; 3], 0.0, 0.0);
    for y in b.y..b.y_end() {
        for x in b.x..b.x_end() {
            if !in_comp(x as i64, y as i64) {
                continue;
            }
            let p = src.value(x, y);
            sum_i += src.intensity(x, y);
            n_all += 1.0;
            for c in 0..nch {
                fg_all[c] += p[c];
            }
            let interior =
                (-1..=1).all(|dy| (-1..=1).all(|dx| in_comp(x as i64 + dx, y as i64 + dy)));
            if interior {
                n_in += 1.0;
                for c in 0..nch {
                    fg[c] += p[c];
                }
            }
        }
    }
    if n_all < 1.0 {
        return Err(LostReason::NoContrast);
    }
    let (fg, n_fg) = if n_in >= 1.0 {
        (fg, n_in)
    } else {
        (fg_all, n_all)
    };
    let fg = [fg[0] / n_fg, fg[1] / n_fg, fg[2] / n_fg];

    // Background level: median of the outer ring of the window, background label only.
    let win = b.grown_clipped(params.centroid_margin_px, w_img, h_img);
    let mut ring: Vec<Vec<f64>> = vec![Vec::new(); nch];
    let push_bg = |x: u32, y: u32, ring: &mut Vec<Vec<f64>>| {
        if label_at(labels, roi, x, y) == 0 {
            let p = src.value(x, y);
            for c in 0..nch {
                ring[c].push(p[c]);
            }
        }
    };
    for x in win.x..win.x_end() {
        push_bg(x, win.y, &mut ring);
        if win.h > 1 {
            push_bg(x, win.y_end() - 1, &mut ring);
        }
    }
    for y in (win.y + 1)..win.y_end().saturating_sub(1) {
        push_bg(win.x, y, &mut ring);
        if win.w > 1 {
            push_bg(win.x_end() - 1, y, &mut ring);
        }
    }
    if ring[0].is_empty() {
        return Err(LostReason::NoContrast);
    }
    let mut bg = [0.0; 3];
    for c in 0..nch {
        bg[c] = median(&mut ring[c]);
    }
    let d = [fg[0] - bg[0], fg[1] - bg[1], fg[2] - bg[2]];
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    if dd.is_nan() || dd < 1.0 {
        return Err(LostReason::NoContrast);
    }

    // Soft-weighted first moments over the window.
    let (mut sw, mut swu, mut swv) = (0.0, 0.0, 0.0);
    for y in win.y..win.y_end() {
        for x in win.x..win.x_end() {
            let l = label_at(labels, roi, x, y);
            if l != 0 && l != stat.label {
                continue;
            }
            let p = src.value(x, y);
            let proj = (p[0] - bg[0]) * d[0] + (p[1] - bg[1]) * d[1] + (p[2] - bg[2]) * d[2];
            let t = proj / dd;
            let w = t.clamp(0.0, 1.0);
            if w < params.soft_weight_floor {
                continue;
            }
            if let (3, Some(max_r)) = (nch, params.max_blend_residual) {
                // Distance of p from the line bg → fg, relative to |fg − bg|.
                let r2: f64 = (0..3).map(|c| (p[c] - bg[c] - t * d[c]).powi(2)).sum();
                if r2 > max_r * max_r * dd {
                    continue;
                }
            }
            sw += w;
            swu += w * x as f64;
            swv += w * y as f64;
        }
    }
    if sw.is_nan() || sw <= 0.0 {
        return Err(LostReason::NoContrast);
    }
    let centroid = ImagePoint::new(swu / sw, swv / sw);
    if !centroid.is_finite() {
        return Err(LostReason::NoContrast);
    }
    Ok(Blob {
        centroid,
        area_px: stat.area_px as f64,
        soft_area_px: sw,
        bbox: b,
        circularity,
        mean_intensity: sum_i / n_all,
    })
}

//! Measuring one segmented component: shape moments and the sub-pixel centroid.
//!
//! The centroid is the first moment of a *soft membership* weight in [0, 1], so anti-aliased
//! edge pixels count by the fraction of the marker they hold:
//!
//! - the marker level `fg` is the mean pixel value (grey, or RGB for colour blobs) of the
//!   component's interior (pixels whose 8 neighbours are all in the component);
//! - the moments are taken over the *band*: the pixels within `centroid_margin_px` (chamfer
//!   distance, 8-neighbour steps 1 and √2) of the segmented component;
//! - the background level `bg(x, y)` is local (issue 18, item 7: on a textured background a
//!   single level puts the texture under the rim into the weights). It is estimated from the
//!   *annulus* just outside the band (distances `centroid_margin_px` to `centroid_margin_px +
//!   background_ring_px`, background label only), per channel, as chosen by `background_fit`:
//!   the median of the annulus ([`BackgroundFit::Median`], close to the former method, which took the
//!   outer ring of the bounding box grown by the margin); a plane fitted to it robustly
//!   (Tukey biweight IRLS from the median; the median when the fit is ill-conditioned); or
//!   (default) that plane plus the annulus residuals spread along the rim by normalised
//!   convolution with a Gaussian of 1 px, so each part of the rim gets the background just
//!   outside it. This is a simplified background model: the texture under the rim itself is
//!   not observable, and is taken as the continuation of what surrounds it;
//! - a pixel value `p` gets `w = clamp(((p - bg) · (fg - bg)) / |fg - bg|², 0, 1)` with the
//!   local `bg = bg(x, y)`: its projection on the background → marker segment. Pixel values of
//!   an anti-aliased render are a linear mix of the two levels, so `w` is the area coverage, for
//!   grey and for any marker colour alike;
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

use crate::blob::{BackgroundFit, Blob, BlobParams, PixelRect};
use crate::cv::{label_at, ComponentStat};
use crate::measurement::LostReason;

/// Standard deviation of the Gaussian that spreads the annulus residuals along the rim
/// ([`BackgroundFit::PlaneAndLocal`]), pixels.
const LOCAL_SIGMA_PX: f64 = 1.0;
/// Tukey biweight tuning constant (95 % efficiency for Gaussian residuals), robust sigmas.
const TUKEY_C: f64 = 4.685;
/// Median absolute deviation to standard deviation for Gaussian residuals.
const MAD_TO_SIGMA: f64 = 1.4826;
/// Floor of the robust scale of the background residuals: quantisation and sensor noise, grey
/// levels.
const MIN_SCALE_GREY: f64 = 1.0;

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

    // Window: the component, its weight band (chamfer distance <= margin) and the background
    // annulus (margin < distance <= margin + ring) outside it.
    let margin = params.centroid_margin_px as f64;
    let ring = params.background_ring_px.max(1) as f64;
    let win = b.grown_clipped(
        params.centroid_margin_px + params.background_ring_px.max(1),
        w_img,
        h_img,
    );
    let dist = chamfer_distance(&win, |x, y| in_comp(x as i64, y as i64));
    let at = |x: u32, y: u32| ((y - win.y) * win.w + (x - win.x)) as usize;
    let mut annulus: Vec<(f64, f64, [f64; 3])> = Vec::new();
    for y in win.y..win.y_end() {
        for x in win.x..win.x_end() {
            let dpx = dist[at(x, y)];
            if dpx > margin && dpx <= margin + ring && label_at(labels, roi, x, y) == 0 {
                annulus.push((x as f64, y as f64, src.value(x, y)));
            }
        }
    }
    if annulus.is_empty() {
        return Err(LostReason::NoContrast);
    }
    let (u0, v0) = (stat.centroid.u_px, stat.centroid.v_px);
    let mut bg_model = BackgroundModel::fit(&annulus, nch, u0, v0, params.background_fit);
    if params.background_fit == BackgroundFit::PlaneAndLocal {
        bg_model.add_local_residual(&win, &annulus, nch, LOCAL_SIGMA_PX);
    }
    let bg = bg_model.at(u0, v0);
    let d = [fg[0] - bg[0], fg[1] - bg[1], fg[2] - bg[2]];
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    if dd.is_nan() || dd < 1.0 {
        return Err(LostReason::NoContrast);
    }

    // Soft-weighted first moments over the band, against the local background.
    let (mut sw, mut swu, mut swv) = (0.0, 0.0, 0.0);
    for y in win.y..win.y_end() {
        for x in win.x..win.x_end() {
            if dist[at(x, y)] > margin {
                continue;
            }
            let l = label_at(labels, roi, x, y);
            if l != 0 && l != stat.label {
                continue;
            }
            let p = src.value(x, y);
            let bg = bg_model.at_pixel(x, y);
            let d = [fg[0] - bg[0], fg[1] - bg[1], fg[2] - bg[2]];
            let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if dd.is_nan() || dd < 1.0 {
                continue;
            }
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

/// Chamfer distance (8-neighbour, steps 1 and √2, px) from every pixel of `win` to the nearest
/// pixel where `inside` holds; row-major over `win`, infinite when there is none.
fn chamfer_distance(win: &PixelRect, inside: impl Fn(u32, u32) -> bool) -> Vec<f64> {
    let (w, h) = (win.w as usize, win.h as usize);
    let mut d = vec![f64::INFINITY; w * h];
    for y in 0..h {
        for x in 0..w {
            if inside(win.x + x as u32, win.y + y as u32) {
                d[y * w + x] = 0.0;
            }
        }
    }
    let diag = std::f64::consts::SQRT_2;
    let fwd = [
        (-1i64, 0i64, 1.0),
        (-1, -1, diag),
        (0, -1, 1.0),
        (1, -1, diag),
    ];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            relax(&mut d, w, h, x, y, &fwd);
        }
    }
    let bwd = [(1i64, 0i64, 1.0), (1, 1, diag), (0, 1, 1.0), (-1, 1, diag)];
    for y in (0..h as i64).rev() {
        for x in (0..w as i64).rev() {
            relax(&mut d, w, h, x, y, &bwd);
        }
    }
    d
}

fn relax(d: &mut [f64], w: usize, h: usize, x: i64, y: i64, steps: &[(i64, i64, f64)]) {
    let i = y as usize * w + x as usize;
    for &(dx, dy, step) in steps {
        let (nx, ny) = (x + dx, y + dy);
        if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
            let v = d[ny as usize * w + nx as usize] + step;
            if v < d[i] {
                d[i] = v;
            }
        }
    }
}

/// The background level around one blob, per channel: `a + b_u (u − u0) + b_v (v − v0)`.
struct BackgroundModel {
    coef: [[f64; 3]; 3],
    u0: f64,
    v0: f64,
    /// Local correction over a window: (window, per-pixel residual per channel).
    local: Option<(PixelRect, Vec<[f64; 3]>)>,
}

impl BackgroundModel {
    /// Fit to the annulus samples `(u, v, value)`: the per-channel median, refined to a robust
    /// plane (Tukey biweight IRLS started from that median) unless `kind` is
    /// [`BackgroundFit::Median`]; the median stays when the plane is ill-conditioned (e.g. an
    /// annulus clipped to a strip).
    fn fit(
        samples: &[(f64, f64, [f64; 3])],
        nch: usize,
        u0: f64,
        v0: f64,
        kind: BackgroundFit,
    ) -> Self {
        let mut coef = [[0.0; 3]; 3];
        for (c, coef_c) in coef.iter_mut().enumerate().take(nch) {
            let mut vals: Vec<f64> = samples.iter().map(|s| s.2[c]).collect();
            let med = median(&mut vals);
            *coef_c = [med, 0.0, 0.0];
            if kind != BackgroundFit::Median {
                if let Some(p) = robust_plane(samples, c, u0, v0, med) {
                    *coef_c = p;
                }
            }
        }
        Self {
            coef,
            u0,
            v0,
            local: None,
        }
    }

    /// Add the annulus residuals (value − model), smoothed by normalised convolution with a
    /// Gaussian of `sigma_px` over `win`: the background just outside each part of the rim.
    /// Samples that the biweight rejects on any channel (residual beyond 4.685 robust sigmas:
    /// another object in the annulus) are left out.
    fn add_local_residual(
        &mut self,
        win: &PixelRect,
        samples: &[(f64, f64, [f64; 3])],
        nch: usize,
        sigma_px: f64,
    ) {
        let (w, h) = (win.w as usize, win.h as usize);
        let residuals: Vec<[f64; 3]> = samples
            .iter()
            .map(|s| {
                let m = self.at(s.0, s.1);
                [s.2[0] - m[0], s.2[1] - m[1], s.2[2] - m[2]]
            })
            .collect();
        let mut cut = [0.0; 3];
        for (c, cut_c) in cut.iter_mut().enumerate().take(nch) {
            let mut a: Vec<f64> = residuals.iter().map(|r| r[c].abs()).collect();
            *cut_c = TUKEY_C * (MAD_TO_SIGMA * median(&mut a)).max(MIN_SCALE_GREY);
        }
        let mut num = vec![[0.0; 3]; w * h];
        let mut den = vec![0.0; w * h];
        for (s, r) in samples.iter().zip(&residuals) {
            if (0..nch).any(|c| r[c].abs() >= cut[c]) {
                continue;
            }
            let i = (s.1 as usize - win.y as usize) * w + (s.0 as usize - win.x as usize);
            num[i] = *r;
            den[i] = 1.0;
        }
        let r = (3.0 * sigma_px).ceil() as i64;
        let k: Vec<f64> = (-r..=r)
            .map(|i| (-((i * i) as f64) / (2.0 * sigma_px * sigma_px)).exp())
            .collect();
        let pass = |src_num: &[[f64; 3]], src_den: &[f64], horizontal: bool| {
            let mut on = vec![[0.0; 3]; w * h];
            let mut od = vec![0.0; w * h];
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    let o = y as usize * w + x as usize;
                    for (j, kj) in (-r..=r).zip(&k) {
                        let (sx, sy) = if horizontal { (x + j, y) } else { (x, y + j) };
                        if sx < 0 || sy < 0 || sx >= w as i64 || sy >= h as i64 {
                            continue;
                        }
                        let i = sy as usize * w + sx as usize;
                        if src_den[i] == 0.0 {
                            continue;
                        }
                        od[o] += kj * src_den[i];
                        for c in 0..3 {
                            on[o][c] += kj * src_num[i][c];
                        }
                    }
                }
            }
            (on, od)
        };
        let (n1, d1) = pass(&num, &den, true);
        let (n2, d2) = pass(&n1, &d1, false);
        let resid = n2
            .iter()
            .zip(&d2)
            .map(|(n, d)| {
                if *d > 1e-3 {
                    [n[0] / d, n[1] / d, n[2] / d]
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        self.local = Some((*win, resid));
    }

    /// The model at pixel (x, y), with the local correction when it covers the pixel.
    fn at_pixel(&self, x: u32, y: u32) -> [f64; 3] {
        let mut b = self.at(x as f64, y as f64);
        if let Some((win, resid)) = &self.local {
            if x >= win.x && y >= win.y && x < win.x_end() && y < win.y_end() {
                let r = resid[((y - win.y) * win.w + (x - win.x)) as usize];
                for c in 0..3 {
                    b[c] += r[c];
                }
            }
        }
        b
    }

    fn at(&self, u: f64, v: f64) -> [f64; 3] {
        let (du, dv) = (u - self.u0, v - self.v0);
        let f = |k: &[f64; 3]| k[0] + k[1] * du + k[2] * dv;
        [f(&self.coef[0]), f(&self.coef[1]), f(&self.coef[2])]
    }
}

/// Tukey-biweight IRLS plane `a + b_u du + b_v dv` through channel `c` of the samples, started
/// from the constant `start`; `None` when a weighted normal matrix is singular or the result is
/// not finite.
fn robust_plane(
    samples: &[(f64, f64, [f64; 3])],
    c: usize,
    u0: f64,
    v0: f64,
    start: f64,
) -> Option<[f64; 3]> {
    const ITERATIONS: usize = 4;
    let mut p = [start, 0.0, 0.0];
    let mut abs_res = Vec::with_capacity(samples.len());
    for _ in 0..ITERATIONS {
        abs_res.clear();
        abs_res.extend(
            samples
                .iter()
                .map(|s| (s.2[c] - p[0] - p[1] * (s.0 - u0) - p[2] * (s.1 - v0)).abs()),
        );
        let cut = TUKEY_C * (MAD_TO_SIGMA * median(&mut abs_res)).max(MIN_SCALE_GREY);
        let (mut m, mut r) = ([[0.0; 3]; 3], [0.0; 3]);
        for s in samples {
            let (du, dv) = (s.0 - u0, s.1 - v0);
            let res = s.2[c] - p[0] - p[1] * du - p[2] * dv;
            let q = res / cut;
            if q.abs() >= 1.0 {
                continue;
            }
            let w = (1.0 - q * q).powi(2);
            let x = [1.0, du, dv];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] += w * x[i] * x[j];
                }
                r[i] += w * x[i] * s.2[c];
            }
        }
        p = solve3(&m, &r)?;
    }
    p.iter().all(|v| v.is_finite()).then_some(p)
}

/// Solve the symmetric 3 × 3 system `m x = r` (Cramer's rule); `None` when `m` is close to
/// singular relative to its diagonal.
fn solve3(m: &[[f64; 3]; 3], r: &[f64; 3]) -> Option<[f64; 3]> {
    let det = |a: &[[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    let scale = m[0][0] * m[1][1] * m[2][2];
    if scale.is_nan() || scale <= 0.0 || d.is_nan() || d.abs() <= 1e-6 * scale {
        return None;
    }
    let mut x = [0.0; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut a = *m;
        for i in 0..3 {
            a[i][k] = r[i];
        }
        *xk = det(&a) / d;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chamfer_distance_of_a_single_pixel() {
        let win = PixelRect::new(10, 20, 7, 5);
        let d = chamfer_distance(&win, |x, y| x == 12 && y == 22);
        let at = |x: u32, y: u32| d[((y - 20) * 7 + (x - 10)) as usize];
        assert_eq!(at(12, 22), 0.0);
        assert_eq!(at(15, 22), 3.0);
        assert!((at(14, 24) - 2.0 * std::f64::consts::SQRT_2).abs() < 1e-12);
        assert!((at(16, 23) - (3.0 + std::f64::consts::SQRT_2)).abs() < 1e-12);
        assert!(chamfer_distance(&win, |_, _| false)
            .iter()
            .all(|v| v.is_infinite()));
    }

    #[test]
    fn robust_plane_ignores_another_object_in_the_annulus() {
        // A ring of samples on the plane 50 + 0.5 du − 0.25 dv, a fifth of them replaced by a
        // bright object (200).
        let (u0, v0) = (30.0, 40.0);
        let samples: Vec<(f64, f64, [f64; 3])> = (0..100)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 100.0;
                let (u, v) = (u0 + 9.0 * a.cos(), v0 + 9.0 * a.sin());
                let g = if k < 20 {
                    200.0
                } else {
                    50.0 + 0.5 * (u - u0) - 0.25 * (v - v0)
                };
                (u, v, [g, 0.0, 0.0])
            })
            .collect();
        let m = BackgroundModel::fit(&samples, 1, u0, v0, BackgroundFit::Plane);
        let p = m.coef[0];
        assert!((p[0] - 50.0).abs() < 1e-6, "{p:?}");
        assert!(
            (p[1] - 0.5).abs() < 1e-6 && (p[2] + 0.25).abs() < 1e-6,
            "{p:?}"
        );
        // All on one line: the plane is ill-conditioned and the median stays.
        let line: Vec<(f64, f64, [f64; 3])> = (0..10)
            .map(|k| (k as f64, 0.0, [k as f64, 0.0, 0.0]))
            .collect();
        let m = BackgroundModel::fit(&line, 1, 0.0, 0.0, BackgroundFit::Plane);
        assert_eq!(m.coef[0], [4.5, 0.0, 0.0]);
    }

    #[test]
    fn solve3_solves_and_refuses_singular_systems() {
        let m = [[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]];
        let x = solve3(&m, &[5.0, 5.0, 3.0]).unwrap();
        for (a, b) in x.iter().zip([1.0, 1.0, 1.0]) {
            assert!((a - b).abs() < 1e-12, "{x:?}");
        }
        let singular = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [1.0, 0.0, 1.0]];
        assert!(solve3(&singular, &[1.0, 2.0, 3.0]).is_none());
    }
}

//! Object features of a held object (plug, socket, cup, lid): centerline (ρ, θ), centroid, tip
//! point n and terminal point t (section 4.1, Eq. 9-13 of dual-arm-multicamera-ibvs).
//!
//! Pipeline of [`measure_object`], per frame and per object:
//!
//! 1. **Segmentation** of the body colour (HSV range as [`crate::BlobKind::Color`], OpenCV
//!    `inRange` + `connectedComponentsWithStats`) inside an optional region of interest; the
//!    largest component is the body, its holes (tip mark, holes of a socket) are filled.
//! 2. **Moments** (Eq. 9-10): centroid `(u_c, v_c)` and central moments μ20, μ02, μ11 of the
//!    binary region. Convention: the axis angle is `α = ½ atan2(2 μ11, μ20 − μ02)` (angle of the
//!    major axis from the u axis towards +v; the paper's `arctan` with the quadrant resolved),
//!    and the line is reported in the normal form the control side expects,
//!    `u cos θ + v sin θ = ρ` with `θ = α + π/2` (the angle of the line's NORMAL with the u axis,
//!    which is also the angle of the line with the image's vertical axis, as in the paper),
//!    direction `(−sin θ, cos θ)`, canonicalised to θ ∈ (−π/2, π/2] (ρ signed), so that
//!    ρ = u_c cos θ + v_c sin θ (Eq. 10). The moments' centerline (`centerline_moments`) is
//!    then re-computed from the same moments of the band between the region's two ends, each
//!    trimmed by `end_trim_widths` body widths (two passes): the end faces make the whole
//!    region asymmetric (0.17 deg worst on the rendered test views), the band is symmetric
//!    about the centerline (0.024 deg).
//! 3. **Hough refinement**: Canny edges of a body-colour "chroma" channel (the projection of RGB
//!    on the body's mean colour minus its grey, so grey backgrounds and the shading of the body
//!    scale but do not move it) inside the dilated region, OpenCV `HoughLines` restricted to
//!    normal angles within `hough_window_deg` of the moments' normal; the strongest line on each
//!    side of the centroid at about half the region's width is a silhouette edge.
//! 4. **Sub-pixel edges**: along each Hough edge (its ends trimmed by `end_trim_widths` region
//!    widths, which removes the end caps and the tip mark), 1-D profiles of the chroma channel
//!    (bilinear, 0.25 px steps) across the edge; the edge point is the centroid of the profile's
//!    derivative around its peak; a total-least-squares line is fitted with MAD outlier
//!    rejection, and the profiles are re-sampled around the fitted line `refine_iterations`
//!    times. The centerline is the internal angle bisector of the two fitted edges.
//! 5. **Tip point n** (Eq. 12): the soft-membership centroid (as [`crate::detect_blobs`]) of the
//!    tip-mark colour blob nearest to one end of the body; that end is the tip side.
//! 6. **Terminal point t**: the end of the body region on the tip side, put on the centerline
//!    (`terminal`); and the foot of the perpendicular from n to the centerline
//!    (`terminal_from_tip`, the geometric content of Eq. 13: t = n moved across the centerline).
//!    `l` (Eq. 13) is the distance between the two edges across the centerline at `terminal`.
//!
//! What it measures is the image of the silhouette: under perspective the bisector of the two
//! silhouette edges of a cylinder is not the image of its 3-D axis (see
//! `vservo_datasets::objects`). A body touching the image border, too short for its edges, or
//! whose edges are not found is reported with [`PartialReason`]; a body not found at all is
//! [`Tracked::Lost`].

// `!(x > y)` is used on purpose: it is also true when x is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use image::RgbImage;
use serde::{Deserialize, Serialize};
use vservo_calib::{Camera, ImageLine, ImagePoint};

use crate::blob::{BlobKind, BlobParams, PixelRect};
use crate::cv::{label_at, segment_components};
use crate::cv_lines::{canny, hough_lines};
use crate::detect::candidates;
use crate::error::{Result, VisionError};
use crate::frame::{Frame, FrameImage};
use crate::measurement::{LostReason, Tracked};

/// What an object is (colours) and how its features are extracted.
///
/// Defaults: the plug of `vservo_datasets::objects` (orange body H 5..=25, magenta tip mark
/// H 140..=170).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ObjectParams {
    /// Body colour, lower HSV bound (OpenCV: H 0..=180, S and V 0..=255, inclusive); a hue range
    /// with `low > high` wraps around 180.
    pub body_hsv_low: [u8; 3],
    /// Body colour, upper HSV bound.
    pub body_hsv_high: [u8; 3],
    /// Tip-mark colour, lower HSV bound.
    pub tip_hsv_low: [u8; 3],
    /// Tip-mark colour, upper HSV bound.
    pub tip_hsv_high: [u8; 3],
    /// Smallest body area, pixels: below it the object is lost.
    pub min_area_px: f64,
    /// Smallest tip-mark area, pixels.
    pub min_tip_area_px: f64,
    /// `max_blend_residual` of the tip mark's soft centroid ([`BlobParams`]): the mark sits on
    /// one body colour, so only blends with it count; pixels of a neighbouring object (the
    /// other object at the junction, a background behind a silhouette) are dropped. Default 0.2
    /// (at exact plug-socket alignment it lowers the tip-point bias from 2.7 to 0.7 px).
    pub tip_max_blend_residual: f64,
    /// Smallest circularity `4 pi area / perimeter^2` of a tip-mark blob, in (0, 1]. A flat mark
    /// seen at a grazing angle is a thin ellipse (circularity well below that of a disc), so
    /// this only rejects slivers and specks. Default 0.2.
    pub tip_min_circularity: f64,
    /// How far from the centerline the tip mark may be, in body widths (default 1: a mark on
    /// the body's side). A mark on a part wider than the body colour's region (a lid's rim
    /// beyond its handle) needs more.
    pub tip_max_offset_widths: f64,
    /// Smallest length / width ratio of the body (from its second moments) for the edge
    /// refinement; below it the centerline comes from the moments and the result is partial.
    pub min_elongation: f64,
    /// Canny low threshold (on the chroma channel scaled so the body's mean is 160).
    pub canny_low: f64,
    /// Canny high threshold.
    pub canny_high: f64,
    /// Hough ρ resolution, pixels.
    pub hough_rho_px: f64,
    /// Hough θ resolution, degrees.
    pub hough_theta_deg: f64,
    /// Hough θ search window around the moments' normal angle, ± degrees.
    pub hough_window_deg: f64,
    /// Hough accumulator threshold as a fraction of the body's length (from its moments).
    pub hough_threshold_fraction: f64,
    /// Half-length of the 1-D edge profiles, pixels.
    pub edge_search_px: f64,
    /// Edge points are taken along the body minus this many body widths at each end.
    pub end_trim_widths: f64,
    /// Re-sampling passes of the sub-pixel edge fit.
    pub refine_iterations: u32,
}

impl Default for ObjectParams {
    fn default() -> Self {
        Self {
            body_hsv_low: [5, 120, 40],
            body_hsv_high: [25, 255, 255],
            tip_hsv_low: [140, 100, 60],
            tip_hsv_high: [170, 255, 255],
            min_area_px: 150.0,
            min_tip_area_px: 6.0,
            tip_max_blend_residual: 0.2,
            tip_min_circularity: 0.2,
            tip_max_offset_widths: 1.0,
            min_elongation: 2.0,
            canny_low: 30.0,
            canny_high: 80.0,
            hough_rho_px: 1.0,
            hough_theta_deg: 0.25,
            hough_window_deg: 10.0,
            hough_threshold_fraction: 0.25,
            edge_search_px: 3.0,
            end_trim_widths: 1.0,
            refine_iterations: 2,
        }
    }
}

impl ObjectParams {
    /// The plug of `vservo_datasets::objects` (same as `default()`).
    pub fn plug() -> Self {
        Self::default()
    }

    /// The socket of `vservo_datasets::objects`: blue body (H 100..=128).
    pub fn socket() -> Self {
        Self {
            body_hsv_low: [100, 120, 40],
            body_hsv_high: [128, 255, 255],
            ..Self::default()
        }
    }

    /// Check that the parameters can work.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, problem: String| {
            Err(VisionError::InvalidParams { field, problem })
        };
        for (field, low, high) in [
            ("body_hsv", self.body_hsv_low, self.body_hsv_high),
            ("tip_hsv", self.tip_hsv_low, self.tip_hsv_high),
        ] {
            if low[0] > 180 || high[0] > 180 {
                return bad(
                    field,
                    format!("hue bounds {} and {} must be <= 180", low[0], high[0]),
                );
            }
            if low[1] > high[1] || low[2] > high[2] {
                return bad(field, format!("low {low:?} above high {high:?} in S or V"));
            }
        }
        let positive = [
            ("min_area_px", self.min_area_px),
            ("min_tip_area_px", self.min_tip_area_px),
            ("tip_max_blend_residual", self.tip_max_blend_residual),
            ("tip_min_circularity", self.tip_min_circularity),
            ("tip_max_offset_widths", self.tip_max_offset_widths),
            ("min_elongation", self.min_elongation),
            ("canny_high", self.canny_high),
            ("hough_rho_px", self.hough_rho_px),
            ("hough_theta_deg", self.hough_theta_deg),
            ("hough_window_deg", self.hough_window_deg),
            ("hough_threshold_fraction", self.hough_threshold_fraction),
            ("edge_search_px", self.edge_search_px),
        ];
        for (field, x) in positive {
            if !(x.is_finite() && x > 0.0) {
                return bad(field, format!("{x} must be finite and > 0"));
            }
        }
        if !(self.canny_low.is_finite()
            && self.canny_low >= 0.0
            && self.canny_low <= self.canny_high)
        {
            return bad(
                "canny_low",
                format!("{} must be in [0, canny_high]", self.canny_low),
            );
        }
        if !(self.hough_window_deg < 90.0) {
            return bad(
                "hough_window_deg",
                format!("{} must be < 90", self.hough_window_deg),
            );
        }
        if !(self.end_trim_widths.is_finite() && self.end_trim_widths >= 0.0) {
            return bad(
                "end_trim_widths",
                format!("{} must be finite and >= 0", self.end_trim_widths),
            );
        }
        Ok(())
    }
}

/// Why an object measurement is only partial (its values are measured, but some may be biased
/// or missing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum PartialReason {
    /// The body region touches the image border: centroid and moments are biased, the terminal
    /// point may be cut (it is reported lost when it is).
    TouchesBorder,
    /// The body is too short for its silhouette edges: the centerline comes from the moments.
    TooShort {
        /// Body length / width from its second moments.
        elongation: f64,
        /// Smallest accepted elongation.
        min: f64,
    },
    /// The two silhouette edges were not found by the Hough transform: the centerline comes from
    /// the moments.
    EdgesNotFound,
}

/// Object features measured in one frame (pixels, full-image coordinates, pixel centres at
/// integer coordinates).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectMeasurement {
    /// The centerline (ρ, θ) for control: the refined bisector of the silhouette edges, or the
    /// moments' line when the edges are not available (`partial` says so). Normal form
    /// `u cos θ + v sin θ = ρ`, θ ∈ (−π/2, π/2].
    pub centerline: ImageLine,
    /// The line of Eq. 9-10 from the region moments.
    pub centerline_moments: ImageLine,
    /// Bisector of the two raw Hough lines (before the sub-pixel fit), if found.
    pub centerline_hough: Option<ImageLine>,
    /// The two sub-pixel silhouette edges (side of −normal first), if found.
    pub edges: Option<[ImageLine; 2]>,
    /// Centroid of the (hole-filled) body region.
    pub centroid: ImagePoint,
    /// Tip point n (Eq. 12): centroid of the tip-mark blob.
    pub tip: Tracked<ImagePoint>,
    /// Terminal point t: the end of the body region on the tip side, on the centerline.
    pub terminal: Tracked<ImagePoint>,
    /// Terminal point from n: foot of the perpendicular from the tip point to the centerline.
    pub terminal_from_tip: Tracked<ImagePoint>,
    /// `l` of Eq. 13: distance between the two edges across the centerline at the terminal
    /// point, pixels.
    pub end_diameter_px: Option<f64>,
    /// Area of the body region, pixels.
    pub area_px: f64,
    /// Body length from its extent along the centerline, pixels.
    pub length_px: f64,
    /// Body width `sqrt(12 λ_min)` from the second moments, pixels.
    pub width_px: f64,
    /// Bounding box of the body region.
    pub bbox: PixelRect,
    /// `Some` when the measurement is partial.
    pub partial: Option<PartialReason>,
}

/// A pixel line in normal form with θ ∈ (−π/2, π/2].
fn canonical_line(camera: &Camera, nu: f64, nv: f64, rho: f64) -> ImageLine {
    let (mut nu, mut nv, mut rho) = (nu, nv, rho);
    if nu < 0.0 || (nu == 0.0 && nv < 0.0) {
        nu = -nu;
        nv = -nv;
        rho = -rho;
    }
    ImageLine::from_polar_px(
        rho,
        nv.atan2(nu),
        camera.fx_px,
        camera.fy_px,
        camera.cx_px,
        camera.cy_px,
    )
}

/// A line `n · p = rho` with unit normal `n`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Line {
    pub n: [f64; 2],
    pub rho: f64,
}

impl Line {
    pub(crate) fn dist(&self, p: [f64; 2]) -> f64 {
        self.n[0] * p[0] + self.n[1] * p[1] - self.rho
    }
    /// Same line with the normal turned to agree with `dir`.
    pub(crate) fn oriented(self, dir: [f64; 2]) -> Line {
        if self.n[0] * dir[0] + self.n[1] * dir[1] < 0.0 {
            Line {
                n: [-self.n[0], -self.n[1]],
                rho: -self.rho,
            }
        } else {
            self
        }
    }
    pub(crate) fn foot(&self, p: [f64; 2]) -> [f64; 2] {
        let d = self.dist(p);
        [p[0] - d * self.n[0], p[1] - d * self.n[1]]
    }
    pub(crate) fn to_image(self, camera: &Camera) -> ImageLine {
        canonical_line(camera, self.n[0], self.n[1], self.rho)
    }
}

/// Internal bisector of two lines whose normals agree (see `Line::oriented`).
pub(crate) fn bisector(a: &Line, b: &Line) -> Option<Line> {
    let (nu, nv) = (a.n[0] + b.n[0], a.n[1] + b.n[1]);
    let k = nu.hypot(nv);
    (k > 1e-9).then(|| Line {
        n: [nu / k, nv / k],
        rho: (a.rho + b.rho) / k,
    })
}

/// The window of the image the features are computed in, with its body mask and chroma channel.
struct Window {
    rect: PixelRect,
    mask: Vec<bool>,
    chroma: Vec<f32>,
}

/// Where the edge profiles read the body-colour chroma channel (bilinear, full-image
/// coordinates): the window of a full measurement, or the RGB frame itself (tracking mode).
pub(crate) trait ChromaSource {
    /// Bilinear chroma at full-image point (u, v); `None` outside.
    fn chroma_at(&self, u: f64, v: f64) -> Option<f64>;
}

impl ChromaSource for Window {
    #[inline]
    fn chroma_at(&self, u: f64, v: f64) -> Option<f64> {
        self.sample(u, v)
    }
}

/// The chroma channel read straight from an RGB frame: each of the four pixels around a point
/// is projected on `dir` (rounded to `f32` as in [`chroma_channel`]), then interpolated.
pub(crate) struct RgbChroma<'a> {
    rgb: &'a RgbImage,
    dir: [f64; 3],
    /// The last 2x2 block read (index of its first byte) and its four chroma values: samples
    /// 1/4 px apart along a profile mostly fall in the same block.
    last: std::cell::Cell<(usize, [f64; 4])>,
}

impl<'a> RgbChroma<'a> {
    /// The chroma channel of `rgb` along the unit RGB direction `dir`.
    pub(crate) fn new(rgb: &'a RgbImage, dir: [f64; 3]) -> Self {
        Self {
            rgb,
            dir,
            last: std::cell::Cell::new((usize::MAX, [0.0; 4])),
        }
    }
}

impl ChromaSource for RgbChroma<'_> {
    #[inline(always)]
    fn chroma_at(&self, u: f64, v: f64) -> Option<f64> {
        // The 2x2 block must be inside: 0 <= u < w - 1 (NaN fails too), and for a
        // non-negative coordinate the truncation is the floor.
        let (w, h) = (self.rgb.width() as usize, self.rgb.height() as usize);
        if !(u >= 0.0 && v >= 0.0 && u < w as f64 - 1.0 && v < h as f64 - 1.0) {
            return None;
        }
        let (x0, y0) = (u as usize, v as usize);
        let (fx, fy) = (u - x0 as f64, v - y0 as f64);
        let stride = 3 * w;
        let i = y0 * stride + 3 * x0;
        let (key, block) = self.last.get();
        let [a, b, c, e] = if key == i {
            block
        } else {
            // The two 2-pixel rows, one bounds check each.
            let raw = self.rgb.as_raw();
            let (top, bottom) = (raw.get(i..i + 6)?, raw.get(i + stride..i + stride + 6)?);
            let d = &self.dir;
            let px = |p: &[u8]| {
                (d[0] * p[0] as f64 + d[1] * p[1] as f64 + d[2] * p[2] as f64) as f32 as f64
            };
            let block = [
                px(&top[..3]),
                px(&top[3..]),
                px(&bottom[..3]),
                px(&bottom[3..]),
            ];
            self.last.set((i, block));
            block
        };
        Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + e * fx) * fy)
    }
}

impl Window {
    fn idx(&self, x: i64, y: i64) -> Option<usize> {
        let (lx, ly) = (x - self.rect.x as i64, y - self.rect.y as i64);
        (lx >= 0 && ly >= 0 && lx < self.rect.w as i64 && ly < self.rect.h as i64)
            .then(|| ly as usize * self.rect.w as usize + lx as usize)
    }
    /// Bilinear chroma at full-image point (u, v).
    fn sample(&self, u: f64, v: f64) -> Option<f64> {
        if !(u.is_finite() && v.is_finite()) {
            return None;
        }
        let (x0, y0) = (u.floor() as i64, v.floor() as i64);
        let (fx, fy) = (u - x0 as f64, v - y0 as f64);
        let a = self.chroma[self.idx(x0, y0)?] as f64;
        let b = self.chroma[self.idx(x0 + 1, y0)?] as f64;
        let c = self.chroma[self.idx(x0, y0 + 1)?] as f64;
        let d = self.chroma[self.idx(x0 + 1, y0 + 1)?] as f64;
        Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
    }
}

/// Fill the holes of a mask (pixels not reachable from the window border through non-mask).
fn fill_holes(mask: &mut [bool], w: usize, h: usize) {
    let mut outside = vec![false; w * h];
    let mut stack = Vec::new();
    for x in 0..w {
        stack.push(x);
        stack.push((h - 1) * w + x);
    }
    for y in 0..h {
        stack.push(y * w);
        stack.push(y * w + w - 1);
    }
    while let Some(i) = stack.pop() {
        if mask[i] || outside[i] {
            continue;
        }
        outside[i] = true;
        let (x, y) = (i % w, i / w);
        if x > 0 {
            stack.push(i - 1);
        }
        if x + 1 < w {
            stack.push(i + 1);
        }
        if y > 0 {
            stack.push(i - w);
        }
        if y + 1 < h {
            stack.push(i + w);
        }
    }
    for (m, o) in mask.iter_mut().zip(&outside) {
        *m = *m || !*o;
    }
}

/// Binary dilation by a (2r+1)² square.
fn dilate(mask: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    let mut rows = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            rows[y * w + x] = mask[y * w + a..=y * w + b].iter().any(|&m| m);
        }
    }
    let mut out = vec![false; w * h];
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for x in 0..w {
            out[y * w + x] = (a..=b).any(|yy| rows[yy * w + x]);
        }
    }
    out
}

/// Second-order statistics of the region.
struct Moments {
    area: f64,
    c: [f64; 2],
    /// Unit axis direction (major axis).
    axis: [f64; 2],
    /// Unit normal `axis` turned by +π/2.
    normal: [f64; 2],
    lambda_min: f64,
}

fn moments(win: &Window) -> Option<Moments> {
    let w: Vec<f64> = win.mask.iter().map(|&m| m as u8 as f64).collect();
    weighted_moments(win, &w)
}

/// Moments (Eq. 9-10) of the window's pixels, each weighted by `weights` (row-major over the
/// window); `None` when the weights sum to less than one pixel.
fn weighted_moments(win: &Window, weights: &[f64]) -> Option<Moments> {
    let (w, x0, y0) = (win.rect.w as usize, win.rect.x as f64, win.rect.y as f64);
    let (mut n, mut su, mut sv) = (0.0, 0.0, 0.0);
    for (i, &k) in weights.iter().enumerate().filter(|(_, &k)| k > 0.0) {
        n += k;
        su += k * (i % w) as f64;
        sv += k * (i / w) as f64;
    }
    if n < 1.0 {
        return None;
    }
    let (mu, mv) = (su / n, sv / n);
    let (mut m20, mut m02, mut m11) = (0.0, 0.0, 0.0);
    for (i, &k) in weights.iter().enumerate().filter(|(_, &k)| k > 0.0) {
        let (du, dv) = ((i % w) as f64 - mu, (i / w) as f64 - mv);
        m20 += k * du * du;
        m02 += k * dv * dv;
        m11 += k * du * dv;
    }
    let (m20, m02, m11) = (m20 / n, m02 / n, m11 / n);
    // Eq. 9: angle of the major axis from the u axis, quadrant from atan2.
    let alpha = 0.5 * (2.0 * m11).atan2(m20 - m02);
    let half_tr = 0.5 * (m20 + m02);
    let disc = (0.25 * (m20 - m02).powi(2) + m11 * m11).sqrt();
    let (ca, sa) = (alpha.cos(), alpha.sin());
    Some(Moments {
        area: n,
        c: [x0 + mu, y0 + mv],
        axis: [ca, sa],
        normal: [-sa, ca],
        lambda_min: (half_tr - disc).max(0.0),
    })
}

/// The centerline from the moments (Eq. 9-10) of the region's band between its two ends, each
/// end trimmed by `trim_px` along the axis: the end faces (ellipses seen obliquely, pins, a
/// mark cut into the silhouette) make the whole region asymmetric, the band between two cuts
/// across the axis is symmetric about the centerline. Two passes (the cuts follow the new
/// axis). `None` when less than one trim length remains (a short body: use the whole region).
fn band_moments_line(win: &Window, m: &Moments, ends: (f64, f64), trim_px: f64) -> Option<Line> {
    let (w, x0, y0) = (win.rect.w as usize, win.rect.x as f64, win.rect.y as f64);
    let (s_lo, s_hi) = (ends.0 + trim_px, ends.1 - trim_px);
    if !(s_hi - s_lo > trim_px.max(2.0)) {
        return None;
    }
    let (mut c, mut axis) = (m.c, m.axis);
    // The band's limits stay those measured along the first axis, around the region centroid.
    let c0 = m.c;
    for _ in 0..2 {
        let (mut n, mut su, mut sv, mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for (i, _) in win.mask.iter().enumerate().filter(|(_, &b)| b) {
            let (u, v) = (x0 + (i % w) as f64, y0 + (i / w) as f64);
            let s = (u - c0[0]) * axis[0] + (v - c0[1]) * axis[1];
            if s < s_lo || s > s_hi {
                continue;
            }
            let (du, dv) = (u - c0[0], v - c0[1]);
            n += 1.0;
            su += du;
            sv += dv;
            suu += du * du;
            svv += dv * dv;
            suv += du * dv;
        }
        if n < 3.0 {
            return None;
        }
        let (mu, mv) = (su / n, sv / n);
        let (m20, m02, m11) = (suu / n - mu * mu, svv / n - mv * mv, suv / n - mu * mv);
        let alpha = 0.5 * (2.0 * m11).atan2(m20 - m02);
        let a = [alpha.cos(), alpha.sin()];
        axis = if a[0] * m.axis[0] + a[1] * m.axis[1] < 0.0 {
            [-a[0], -a[1]]
        } else {
            a
        };
        c = [c0[0] + mu, c0[1] + mv];
    }
    let normal = [-axis[1], axis[0]];
    Some(Line {
        n: normal,
        rho: normal[0] * c[0] + normal[1] * c[1],
    })
}

/// Total-least-squares line through points; `None` for fewer than 2 distinct points.
pub(crate) fn fit_line(pts: &[[f64; 2]]) -> Option<Line> {
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return None;
    }
    let (mu, mv) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p[0] / n, b + p[1] / n));
    let (mut suu, mut svv, mut suv) = (0.0, 0.0, 0.0);
    for p in pts {
        let (du, dv) = (p[0] - mu, p[1] - mv);
        suu += du * du;
        svv += dv * dv;
        suv += du * dv;
    }
    let alpha = 0.5 * (2.0 * suv).atan2(suu - svv);
    let nrm = [-alpha.sin(), alpha.cos()];
    let rho = nrm[0] * mu + nrm[1] * mv;
    (rho.is_finite() && suu + svv > 0.0).then_some(Line { n: nrm, rho })
}

/// Sub-pixel edge position along the profile through `p0` in direction `out` (inside → outside,
/// chroma decreasing): centroid of the derivative within 1.25 px of its peak. `None` without a
/// clear drop.
pub(crate) fn edge_on_profile(
    win: &impl ChromaSource,
    p0: [f64; 2],
    out: [f64; 2],
    half: f64,
    min_drop: f64,
) -> Option<f64> {
    const STEP: f64 = 0.25;
    // The samples on the stack for the usual half lengths (up to 16 px).
    with_profile_drops::<129, _>(win, p0, out, half, STEP, |drops, k| {
        let (imax, &gmax) = drops.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
        let span = (1.25 / STEP) as usize;
        let (a, b) = (
            imax.saturating_sub(span),
            (imax + span).min(drops.len() - 1),
        );
        let total: f64 = drops[a..=b].iter().map(|g| g.max(0.0)).sum();
        if !(gmax > 0.0 && total > min_drop) {
            return None;
        }
        let moment: f64 = (a..=b)
            .map(|i| drops[i].max(0.0) * ((i as f64 + 0.5) * STEP - k as f64 * STEP))
            .sum();
        Some(moment / total)
    })
}

/// The profile through `p0` along `out`, ±`half` px sampled every `step` px (`2k + 1` samples,
/// `k = ⌈half / step⌉`), as its `2k` drops `v[i] − v[i + 1]` handed to `f` with `k` (drop `i`
/// sits at `(i + ½ − k) · step` along `out`). The samples live on the stack up to `N` of them.
/// `None` when a sample is outside the source.
pub(crate) fn with_profile_drops<const N: usize, R>(
    src: &impl ChromaSource,
    p0: [f64; 2],
    out: [f64; 2],
    half: f64,
    step: f64,
    f: impl FnOnce(&[f64], i64) -> Option<R>,
) -> Option<R> {
    let k = (half / step).ceil() as i64;
    let n = 2 * k as usize + 1;
    let (mut stack, mut heap) = ([0.0f64; N], Vec::new());
    let vals: &mut [f64] = if n <= stack.len() {
        &mut stack[..n]
    } else {
        heap.resize(n, 0.0);
        &mut heap
    };
    for (slot, i) in vals.iter_mut().zip(-k..=k) {
        let t = i as f64 * step;
        *slot = src.chroma_at(p0[0] + t * out[0], p0[1] + t * out[1])?;
    }
    // Drops in place: vals[i] becomes vals[i] - vals[i + 1] (the last one is not a drop).
    for i in 0..n - 1 {
        vals[i] -= vals[i + 1];
    }
    f(&vals[..n - 1], k)
}

/// Largest number of edge profiles per silhouette edge and pass.
const MAX_EDGE_SAMPLES: f64 = 160.0;

/// One pass of the sub-pixel edge fit: profiles across `line` (normal pointing outward) at
/// abscissae `s_range` along `axis` from `origin` (at most ~`max_profiles` of them, at least
/// one pixel apart), the edge on each by `find(p0, outward)` (offset along the normal), a
/// total-least-squares line and two passes of MAD outlier rejection. Returns the line, the number
/// of profiles that found an edge and the number of profiles; `None` when fewer than 5 points are
/// kept.
pub(crate) fn edge_pass(
    line: Line,
    origin: [f64; 2],
    axis: [f64; 2],
    s_range: (f64, f64),
    max_profiles: f64,
    find: impl Fn([f64; 2], [f64; 2]) -> Option<f64>,
) -> Option<(Line, usize, usize)> {
    let mut pts = Vec::new();
    let mut profiles = 0;
    // At most ~`max_profiles` profiles per edge, at least one per pixel.
    let step = ((s_range.1 - s_range.0) / max_profiles).max(1.0);
    let mut s = s_range.0;
    while s <= s_range.1 {
        let p = [origin[0] + s * axis[0], origin[1] + s * axis[1]];
        let p0 = line.foot(p);
        if let Some(t) = find(p0, line.n) {
            pts.push([p0[0] + t * line.n[0], p0[1] + t * line.n[1]]);
        }
        profiles += 1;
        s += step;
    }
    let mut fit = fit_line(&pts)?.oriented(line.n);
    // Two passes of MAD outlier rejection.
    for _ in 0..2 {
        let mut res: Vec<f64> = pts.iter().map(|p| fit.dist(*p).abs()).collect();
        res.sort_by(f64::total_cmp);
        let mad = res[res.len() / 2] * 1.4826;
        let cut = (3.0 * mad).max(0.3);
        let kept: Vec<[f64; 2]> = pts
            .iter()
            .copied()
            .filter(|p| fit.dist(*p).abs() <= cut)
            .collect();
        if kept.len() < 5 {
            return None;
        }
        fit = fit_line(&kept)?.oriented(line.n);
    }
    Some((fit, pts.len(), profiles))
}

/// Sub-pixel fit of one silhouette edge starting from `line` (normal pointing outward):
/// `refine_iterations` passes of [`edge_pass`] with [`edge_on_profile`] over
/// ±`edge_search_px`, each around the line of the pass before.
pub(crate) fn refine_edge(
    win: &impl ChromaSource,
    line: Line,
    origin: [f64; 2],
    axis: [f64; 2],
    s_range: (f64, f64),
    params: &ObjectParams,
    min_drop: f64,
) -> Option<Line> {
    let mut line = line;
    for _ in 0..params.refine_iterations.max(1) {
        let find = |p0, n| edge_on_profile(win, p0, n, params.edge_search_px, min_drop);
        line = edge_pass(line, origin, axis, s_range, MAX_EDGE_SAMPLES, find)?.0;
    }
    Some(line)
}

pub(crate) fn tracked_point(p: [f64; 2]) -> Tracked<ImagePoint> {
    if p[0].is_finite() && p[1].is_finite() {
        Tracked::Tracked(ImagePoint::new(p[0], p[1]))
    } else {
        Tracked::lost(LostReason::NoContrast)
    }
}

/// Measure the object features of one object in one frame (see the module docs for the method
/// and the conventions). `roi`: where to look (full frame when `None`); `camera` gives the
/// normalised form of the lines (its distortion is not removed: the lines are fitted in pixels).
///
/// Returns `Lost { NotFound }` when no body-colour region is in the window, `Lost {
/// AreaOutOfRange }` when the largest is smaller than `min_area_px`.
/// Errors: invalid `params`, empty or grey frame, OpenCV failure.
pub fn measure_object(
    frame: &Frame,
    camera: &Camera,
    params: &ObjectParams,
    roi: Option<PixelRect>,
) -> Result<Tracked<ObjectMeasurement>> {
    Ok(measure_full(frame, camera, params, roi)?.0)
}

/// What a full measurement leaves for the tracking mode ([`crate::ObjectTracker`]): only when
/// the measurement is complete (not partial, both edges, tip and terminal found).
#[derive(Debug, Clone)]
pub(crate) struct TrackSeed {
    /// The two sub-pixel silhouette edges (side of −normal first), normals along `centre`'s.
    pub edges: [Line; 2],
    /// Their bisector.
    pub centre: Line,
    /// The two ends of the body on the centerline: [far end, tip end].
    pub ends: [[f64; 2]; 2],
    /// The tip point and the bounding box of its mark's component.
    pub tip: [f64; 2],
    pub tip_bbox: PixelRect,
    /// Body width between the edges at the middle of the body, pixels.
    pub width_px: f64,
    /// Unit direction of the body-colour chroma channel in RGB.
    pub chroma_dir: [f64; 3],
    /// Mean chroma of the body region.
    pub body_chroma: f64,
}

/// Distance between two edge lines along the normal of `centre` through `p`.
pub(crate) fn edge_distance(centre: &Line, edges: &[Line; 2], p: [f64; 2]) -> Option<f64> {
    let n = centre.n;
    let cut = |e: &Line| {
        let den = n[0] * e.n[0] + n[1] * e.n[1];
        (den.abs() > 1e-9).then(|| -e.dist(p) / den)
    };
    let d = (cut(&edges[0])? - cut(&edges[1])?).abs();
    d.is_finite().then_some(d)
}

/// The tip-mark blob parameters of `params`.
pub(crate) fn tip_blob_params(params: &ObjectParams) -> BlobParams {
    BlobParams {
        kind: BlobKind::Color {
            hsv_low: params.tip_hsv_low,
            hsv_high: params.tip_hsv_high,
        },
        min_area_px: params.min_tip_area_px,
        max_area_px: f64::MAX,
        max_blend_residual: Some(params.tip_max_blend_residual),
        min_circularity: params.tip_min_circularity,
        max_bbox_px: u32::MAX,
        reject_border_blobs: true,
        ..BlobParams::default()
    }
}

/// [`measure_object`], and what the tracking mode starts from.
pub(crate) fn measure_full(
    frame: &Frame,
    camera: &Camera,
    params: &ObjectParams,
    roi: Option<PixelRect>,
) -> Result<(Tracked<ObjectMeasurement>, Option<TrackSeed>)> {
    params.validate()?;
    let body_kind = BlobKind::Color {
        hsv_low: params.body_hsv_low,
        hsv_high: params.body_hsv_high,
    };
    let check = BlobParams {
        kind: body_kind.clone(),
        ..BlobParams::default()
    };
    let (w, h) = crate::detect::check_frame(frame, &check)?;
    let FrameImage::Rgb(rgb) = &frame.image else {
        return Err(VisionError::UnsupportedImage {
            camera_id: frame.camera_id.clone(),
            problem: "object features need an RGB frame".into(),
        });
    };
    let roi = roi.unwrap_or(PixelRect::full(w, h)).grown_clipped(0, w, h);
    if roi.is_empty() {
        return Ok((Tracked::lost(LostReason::NotFound { window: roi }), None));
    }
    let comps = segment_components(&frame.image, &body_kind, roi)?;
    let Some(stat) = comps.stats.iter().max_by_key(|s| s.area_px) else {
        return Ok((Tracked::lost(LostReason::NotFound { window: roi }), None));
    };
    if (stat.area_px as f64) < params.min_area_px {
        return Ok((
            Tracked::lost(LostReason::AreaOutOfRange {
                area_px: stat.area_px as f64,
                min: params.min_area_px,
                max: f64::MAX,
            }),
            None,
        ));
    }
    let bbox = stat.bbox;
    let margin = (params.edge_search_px.ceil() as u32) + 4;
    let rect = bbox.grown_clipped(margin, w, h);
    let (ww, wh) = (rect.w as usize, rect.h as usize);
    let labels = comps.labels();
    let mut mask = vec![false; ww * wh];
    for y in 0..wh {
        for x in 0..ww {
            mask[y * ww + x] =
                label_at(labels, &comps.roi(), rect.x + x as u32, rect.y + y as u32) == stat.label;
        }
    }
    fill_holes(&mut mask, ww, wh);
    let (chroma, chroma_dir) = chroma_channel(rgb, &rect, &mask);
    let win = Window { rect, mask, chroma };
    let Some(m) = moments(&win) else {
        return Ok((Tracked::lost(LostReason::NotFound { window: roi }), None));
    };
    let width = (12.0 * m.lambda_min).sqrt();
    // Extent along the axis (pixel centres, ±0.5 px to the region's edge).
    let (mut s_min, mut s_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for (i, _) in win.mask.iter().enumerate().filter(|(_, &b)| b) {
        let (u, v) = (
            (rect.x as usize + i % ww) as f64,
            (rect.y as usize + i / ww) as f64,
        );
        let s = (u - m.c[0]) * m.axis[0] + (v - m.c[1]) * m.axis[1];
        s_min = s_min.min(s);
        s_max = s_max.max(s);
    }
    let (s_min, s_max) = (s_min - 0.5, s_max + 0.5);
    let length = s_max - s_min;
    let moments_line = band_moments_line(&win, &m, (s_min, s_max), params.end_trim_widths * width)
        .unwrap_or(Line {
            n: m.normal,
            rho: m.normal[0] * m.c[0] + m.normal[1] * m.c[1],
        });
    let touches = bbox.x == 0 || bbox.y == 0 || bbox.x_end() >= w || bbox.y_end() >= h;
    let elongation = if width > 0.0 {
        length / width
    } else {
        f64::INFINITY
    };
    let mut partial = if touches {
        Some(PartialReason::TouchesBorder)
    } else if elongation < params.min_elongation {
        Some(PartialReason::TooShort {
            elongation,
            min: params.min_elongation,
        })
    } else {
        None
    };
    // A short body's centerline is its moments' line, and the binary region's moments of a
    // nearly round blob turn in steps of several hundredths of a radian when one boundary
    // pixel flips: take them with the boundary pixels' coverage instead.
    let (moments_line, centroid) = match (&partial, soft_moments(rgb, &win)) {
        (Some(PartialReason::TooShort { .. }), Some(soft)) => (
            Line {
                n: soft.normal,
                rho: soft.normal[0] * soft.c[0] + soft.normal[1] * soft.c[1],
            },
            soft.c,
        ),
        _ => (moments_line, m.c),
    };

    // Hough + sub-pixel edges.
    let mut hough_centre = None;
    let mut edges = None;
    if !matches!(partial, Some(PartialReason::TooShort { .. })) {
        match silhouette_edges(&win, &m, width, (s_min, s_max), params)? {
            Some((hc, e)) => {
                hough_centre = Some(hc);
                edges = e;
            }
            None => {
                partial.get_or_insert(PartialReason::EdgesNotFound);
            }
        }
        if hough_centre.is_some() && edges.is_none() {
            partial.get_or_insert(PartialReason::EdgesNotFound);
        }
    }
    let centre_line = match &edges {
        Some([a, b]) => bisector(a, b).unwrap_or(moments_line),
        None => moments_line,
    }
    .oriented(m.normal);
    // Direction of the centerline agreeing with the moments' axis.
    let axis = [centre_line.n[1], -centre_line.n[0]];
    let axis = if axis[0] * m.axis[0] + axis[1] * m.axis[1] < 0.0 {
        [-axis[0], -axis[1]]
    } else {
        axis
    };

    // Tip mark: the tip-colour blob nearest one end of the body.
    let tip_params = tip_blob_params(params);
    let reach = params.tip_max_offset_widths * width;
    let search = bbox.grown_clipped(reach.ceil() as u32 + 4, w, h);
    let mut best: Option<(f64, [f64; 2], bool, PixelRect)> = None;
    for cand in candidates(frame, &tip_params, search)? {
        let Ok(blob) = cand.verdict else { continue };
        let p = [blob.centroid.u_px, blob.centroid.v_px];
        let s = (p[0] - m.c[0]) * m.axis[0] + (p[1] - m.c[1]) * m.axis[1];
        let across = moments_line.dist(p).abs();
        if across > reach {
            continue;
        }
        let (gap, plus) = if s_max - s < s - s_min {
            (s_max - s, true)
        } else {
            (s - s_min, false)
        };
        if best.is_none_or(|b| gap < b.0) {
            best = Some((gap, p, plus, blob.bbox));
        }
    }
    let (tip, terminal, terminal_from_tip, end_diameter_px) = match best {
        None => {
            let lost = || Tracked::lost(LostReason::NotFound { window: search });
            (lost(), lost(), lost(), None)
        }
        Some((_, p, plus, _)) => {
            let s_end = if plus { s_max } else { s_min };
            let end = centre_line.foot([m.c[0] + s_end * m.axis[0], m.c[1] + s_end * m.axis[1]]);
            let cut_at_border = touches && {
                let (eu, ev) = (end[0].round(), end[1].round());
                eu <= 1.0 || ev <= 1.0 || eu >= w as f64 - 2.0 || ev >= h as f64 - 2.0
            };
            let terminal = if cut_at_border || touches {
                Tracked::lost(LostReason::OutOfImage)
            } else {
                tracked_point(end)
            };
            // Distance between the edges along the centerline's normal through `end`.
            let l = edges
                .as_ref()
                .and_then(|e| edge_distance(&centre_line, e, end));
            let _ = axis;
            (
                tracked_point(p),
                terminal,
                tracked_point(centre_line.foot(p)),
                l,
            )
        }
    };
    let seed = match (&partial, &edges, &best, &terminal) {
        (None, Some(e), Some((_, p, plus, tip_bbox)), Tracked::Tracked(t)) => {
            let s_far = if *plus { s_min } else { s_max };
            let far = centre_line.foot([m.c[0] + s_far * m.axis[0], m.c[1] + s_far * m.axis[1]]);
            let tip_end = [t.u_px, t.v_px];
            let mid = [0.5 * (far[0] + tip_end[0]), 0.5 * (far[1] + tip_end[1])];
            let (mut sum, mut n) = (0.0f64, 0.0f64);
            for (c, &b) in win.chroma.iter().zip(&win.mask) {
                if b {
                    sum += *c as f64;
                    n += 1.0;
                }
            }
            edge_distance(&centre_line, e, mid).map(|width_px| TrackSeed {
                edges: [e[0].oriented(centre_line.n), e[1].oriented(centre_line.n)],
                centre: centre_line,
                ends: [far, tip_end],
                tip: *p,
                tip_bbox: *tip_bbox,
                width_px,
                chroma_dir,
                body_chroma: sum / n.max(1.0),
            })
        }
        _ => None,
    };
    let out = Tracked::Tracked(ObjectMeasurement {
        centerline: centre_line.to_image(camera),
        centerline_moments: moments_line.to_image(camera),
        centerline_hough: hough_centre.map(|l: Line| l.to_image(camera)),
        edges: edges.map(|[a, b]| [a.to_image(camera), b.to_image(camera)]),
        centroid: ImagePoint::new(centroid[0], centroid[1]),
        tip,
        terminal,
        terminal_from_tip,
        end_diameter_px,
        area_px: m.area,
        length_px: length,
        width_px: width,
        bbox,
        partial,
    });
    Ok((out, seed))
}

/// What the naive full-frame pipeline finds for one object ([`naive_full_frame_object`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NaiveObject {
    /// Binary centroid of the largest body-colour component (OpenCV statistics).
    pub centroid: ImagePoint,
    /// Its bounding box.
    pub bbox: PixelRect,
    /// The strongest Hough lines of the whole frame, `(ρ px, θ rad)`, at most 10.
    pub lines: Vec<(f64, f64)>,
}

/// The naive full-frame OpenCV pipeline for object features, the baseline of the benches:
/// `cvtColor` RGB→HSV + `inRange` + `connectedComponentsWithStats` of the whole frame (the
/// largest body-colour component, its binary centroid), then Canny (50, 150) on the whole grey
/// frame and `HoughLines` at 1 px / 1° (as [`crate::naive_full_frame_lines`]), with a threshold of a quarter of the component's
/// larger bounding-box side. No hole filling, no band moments, no sub-pixel stage, no tip.
/// `None` when there is no body-colour component.
///
/// Errors: invalid `params`, empty or grey frame, OpenCV failure.
pub fn naive_full_frame_object(
    frame: &Frame,
    params: &ObjectParams,
) -> Result<Option<NaiveObject>> {
    params.validate()?;
    let kind = BlobKind::Color {
        hsv_low: params.body_hsv_low,
        hsv_high: params.body_hsv_high,
    };
    let check = BlobParams {
        kind: kind.clone(),
        ..BlobParams::default()
    };
    let (w, h) = crate::detect::check_frame(frame, &check)?;
    let comps = segment_components(&frame.image, &kind, PixelRect::full(w, h))?;
    let Some(stat) = comps.stats.iter().max_by_key(|s| s.area_px) else {
        return Ok(None);
    };
    let gray = frame.image.to_gray();
    let edges = canny(gray.as_raw(), w, h, 50.0, 150.0)?;
    let threshold = (stat.bbox.max_side_px() / 4).max(10) as i32;
    let lines = hough_lines(
        &edges,
        w,
        h,
        1.0,
        1f64.to_radians(),
        threshold,
        0.0,
        std::f64::consts::PI,
    )?;
    Ok(Some(NaiveObject {
        centroid: stat.centroid,
        bbox: stat.bbox,
        lines: lines
            .iter()
            .take(10)
            .map(|l| (l.rho_px, l.theta_rad))
            .collect(),
    }))
}

/// Moments (Eq. 9-10) of the region with each boundary pixel weighted by its coverage: 1 inside,
/// 0 outside, and for a pixel on either side of the region's boundary the fraction `α` of the
/// body colour in the two-colour mix `p = α b + (1 − α) o`, with `b` the mean colour of the
/// region's interior and `o` the colour 2 px outwards along the boundary normal (the
/// neighbour the body is blended with: background, the other object, an occluder). A pixel
/// whose two colours are too close to separate (|b − o| < 20) keeps its binary weight.
/// Continuous in sub-pixel motions of the boundary, where the binary moments are piecewise
/// constant. `None` for an empty region.
fn soft_moments(rgb: &RgbImage, win: &Window) -> Option<Moments> {
    let (ww, wh) = (win.rect.w as i64, win.rect.h as i64);
    let (iw, ih) = (rgb.width() as i64, rgb.height() as i64);
    let inside =
        |x: i64, y: i64| x >= 0 && y >= 0 && x < ww && y < wh && win.mask[(y * ww + x) as usize];
    let colour = |x: i64, y: i64| -> Option<[f64; 3]> {
        let (gx, gy) = (x + win.rect.x as i64, y + win.rect.y as i64);
        (gx >= 0 && gy >= 0 && gx < iw && gy < ih).then(|| {
            let p = rgb.get_pixel(gx as u32, gy as u32).0;
            [p[0] as f64, p[1] as f64, p[2] as f64]
        })
    };
    let neighbours = |x: i64, y: i64| {
        let mut n = 0;
        for (dx, dy) in [
            (-1, 0),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, 1),
            (-1, 1),
            (1, -1),
        ] {
            n += inside(x + dx, y + dy) as usize;
        }
        n
    };
    let (mut body, mut nb) = ([0.0; 3], 0.0);
    for y in 0..wh {
        for x in 0..ww {
            if inside(x, y) && neighbours(x, y) == 8 {
                if let Some(c) = colour(x, y) {
                    (0..3).for_each(|k| body[k] += c[k]);
                    nb += 1.0;
                }
            }
        }
    }
    if nb < 1.0 {
        return None;
    }
    let body = body.map(|v| v / nb);
    let mut weights = vec![0.0f64; (ww * wh) as usize];
    for y in 0..wh {
        for x in 0..ww {
            let m = inside(x, y);
            let k = neighbours(x, y);
            let w = if (m && k == 8) || (!m && k == 0) {
                m as u8 as f64
            } else {
                // Outward normal: away from the mask's pixels around.
                let (mut gx, mut gy) = (0.0, 0.0);
                for dy in -1..=1i64 {
                    for dx in -1..=1i64 {
                        if inside(x + dx, y + dy) {
                            gx -= dx as f64;
                            gy -= dy as f64;
                        }
                    }
                }
                let g = gx.hypot(gy);
                let mix = (g > 0.0)
                    .then(|| {
                        let (ox, oy) = (
                            x + (2.0 * gx / g).round() as i64,
                            y + (2.0 * gy / g).round() as i64,
                        );
                        if inside(ox, oy) {
                            return None;
                        }
                        let (p, o) = (colour(x, y)?, colour(ox, oy)?);
                        let bo: Vec<f64> = (0..3).map(|k| body[k] - o[k]).collect();
                        let den: f64 = bo.iter().map(|v| v * v).sum();
                        (den >= 400.0).then(|| {
                            let num: f64 = (0..3).map(|k| (p[k] - o[k]) * bo[k]).sum();
                            (num / den).clamp(0.0, 1.0)
                        })
                    })
                    .flatten();
                mix.unwrap_or(m as u8 as f64)
            };
            weights[(y * ww + x) as usize] = w;
        }
    }
    weighted_moments(win, &weights)
}

/// The body-colour chroma channel over `rect`: RGB projected on the unit vector of the body's
/// mean colour minus its grey level (grey maps to 0; a linear mix of body and grey background
/// maps linearly).
/// Returns the channel and the unit direction.
fn chroma_channel(rgb: &RgbImage, rect: &PixelRect, mask: &[bool]) -> (Vec<f32>, [f64; 3]) {
    let (ww, wh) = (rect.w as usize, rect.h as usize);
    let raw = rgb.as_raw();
    let stride = rgb.width() as usize * 3;
    let px = |x: usize, y: usize| {
        let i = (rect.y as usize + y) * stride + (rect.x as usize + x) * 3;
        [raw[i] as f64, raw[i + 1] as f64, raw[i + 2] as f64]
    };
    let (mut sum, mut n) = ([0.0f64; 3], 0.0f64);
    for y in 0..wh {
        for x in 0..ww {
            if mask[y * ww + x] {
                let p = px(x, y);
                for c in 0..3 {
                    sum[c] += p[c];
                }
                n += 1.0;
            }
        }
    }
    let mean = sum.map(|s| s / n.max(1.0));
    let g = (mean[0] + mean[1] + mean[2]) / 3.0;
    let mut dir = mean.map(|c| c - g);
    let k = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
    if k > 1e-6 {
        dir = dir.map(|c| c / k);
    } else {
        dir = [1.0 / 3f64.sqrt(); 3];
    }
    let mut out = vec![0.0f32; ww * wh];
    for y in 0..wh {
        for x in 0..ww {
            let p = px(x, y);
            out[y * ww + x] = (dir[0] * p[0] + dir[1] * p[1] + dir[2] * p[2]) as f32;
        }
    }
    (out, dir)
}

/// Hough silhouette edges and their sub-pixel fits. `None`: no pair of edges found; `Some((hough
/// bisector, None))`: Hough found them but the sub-pixel fit failed.
#[allow(clippy::type_complexity)]
fn silhouette_edges(
    win: &Window,
    m: &Moments,
    width: f64,
    s_range: (f64, f64),
    params: &ObjectParams,
) -> Result<Option<(Line, Option<[Line; 2]>)>> {
    let rect = win.rect;
    let (ww, wh) = (rect.w as usize, rect.h as usize);
    // Chroma scaled so the body's mean is 160, for Canny.
    let (mut sum, mut n) = (0.0f64, 0.0f64);
    for (c, &b) in win.chroma.iter().zip(&win.mask) {
        if b {
            sum += *c as f64;
            n += 1.0;
        }
    }
    let fg = sum / n.max(1.0);
    if !(fg > 1.0) {
        return Ok(None);
    }
    let scale = 160.0 / fg;
    let img: Vec<u8> = win
        .chroma
        .iter()
        .map(|&c| (c as f64 * scale).round().clamp(0.0, 255.0) as u8)
        .collect();
    let mut edges = canny(&img, rect.w, rect.h, params.canny_low, params.canny_high)?;
    let near = dilate(&win.mask, ww, wh, 2);
    for (e, &k) in edges.iter_mut().zip(&near) {
        if !k {
            *e = 0;
        }
    }
    // θ window around the moments' normal, folded into OpenCV's [0, π).
    let pi = std::f64::consts::PI;
    let theta_n = m.normal[1].atan2(m.normal[0]).rem_euclid(pi);
    let win_rad = params.hough_window_deg.to_radians();
    let res = params.hough_theta_deg.to_radians();
    let threshold = (params.hough_threshold_fraction * (s_range.1 - s_range.0)).round() as i32;
    let mut ranges = vec![((theta_n - win_rad).max(0.0), (theta_n + win_rad).min(pi))];
    if theta_n - win_rad < 0.0 {
        ranges.push((pi + theta_n - win_rad, pi));
    }
    if theta_n + win_rad > pi {
        ranges.push((0.0, theta_n + win_rad - pi));
    }
    let mut lines = Vec::new();
    for (lo, hi) in ranges {
        lines.extend(hough_lines(
            &edges,
            rect.w,
            rect.h,
            params.hough_rho_px,
            res,
            threshold,
            lo,
            hi,
        )?);
    }
    lines.sort_by(|a, b| b.votes.total_cmp(&a.votes));
    let (mut neg, mut pos): (Option<Line>, Option<Line>) = (None, None);
    for l in &lines {
        let (c, s) = (l.theta_rad.cos(), l.theta_rad.sin());
        let full = Line {
            n: [c, s],
            rho: l.rho_px + rect.x as f64 * c + rect.y as f64 * s,
        }
        .oriented(m.normal);
        let off = -full.dist(m.c); // signed position of the line along the normal
        if !(off.abs() > 0.25 * width && off.abs() < 0.85 * width) {
            continue;
        }
        if off > 0.0 && pos.is_none() {
            pos = Some(full);
        } else if off < 0.0 && neg.is_none() {
            neg = Some(full);
        }
        if pos.is_some() && neg.is_some() {
            break;
        }
    }
    let (Some(neg), Some(pos)) = (neg, pos) else {
        return Ok(None);
    };
    let Some(hough_centre) = bisector(&neg, &pos) else {
        return Ok(None);
    };
    let trim = params.end_trim_widths * width;
    let s_fit = (s_range.0 + trim, s_range.1 - trim);
    if !(s_fit.1 - s_fit.0 >= 5.0) {
        return Ok(Some((hough_centre, None)));
    }
    let min_drop = 0.3 * fg;
    let flip = |l: Line| Line {
        n: [-l.n[0], -l.n[1]],
        rho: -l.rho,
    };
    // Outward normals: +normal for `pos`, −normal for `neg`.
    let e_pos = refine_edge(win, pos, m.c, m.axis, s_fit, params, min_drop);
    let e_neg = refine_edge(win, flip(neg), m.c, m.axis, s_fit, params, min_drop).map(flip);
    Ok(Some((
        hough_centre,
        match (e_neg, e_pos) {
            (Some(a), Some(b)) => Some([a.oriented(m.normal), b.oriented(m.normal)]),
            _ => None,
        },
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_validate_and_roundtrip() {
        for p in [ObjectParams::plug(), ObjectParams::socket()] {
            p.validate().unwrap();
            let s = serde_json::to_string(&p).unwrap();
            let back: ObjectParams = serde_json::from_str(&s).unwrap();
            assert_eq!(back, p);
        }
        let bad = ObjectParams {
            canny_low: 100.0,
            canny_high: 50.0,
            ..ObjectParams::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("canny_low"));
    }

    /// A short body (an ellipse, 24 x 19 px, anti-aliased by 8 x 8 supersampling) is measured as
    /// `TooShort`; its centerline and centroid, from the coverage-weighted moments, follow the
    /// ellipse's major axis and centre through sub-pixel moves and small turns (analytic truth).
    /// Binary moments of the same region step by up to ~0.02 rad (measured on the cup-lid lid).
    #[test]
    fn short_body_centerline_follows_sub_pixel_motion() {
        let (w, h) = (160u32, 120u32);
        let camera = Camera::from_hfov(70.0, w, h).unwrap();
        let params = ObjectParams {
            body_hsv_low: [20, 120, 40],
            body_hsv_high: [34, 255, 255],
            ..ObjectParams::plug()
        };
        let (a, b) = (24.0, 19.0);
        let mut worst: (f64, f64) = (0.0, 0.0);
        for (k, phi) in [0.100f64, 0.104, 0.108, 0.112, 0.30, -0.7]
            .into_iter()
            .enumerate()
        {
            let (cu, cv) = (80.3 + 0.13 * k as f64, 60.6 - 0.07 * k as f64);
            let (sp, cp) = phi.sin_cos();
            let img = RgbImage::from_fn(w, h, |x, y| {
                let mut cover = 0.0;
                for sy in 0..8 {
                    for sx in 0..8 {
                        let (du, dv) = (
                            x as f64 + (sx as f64 + 0.5) / 8.0 - 0.5 - cu,
                            y as f64 + (sy as f64 + 0.5) / 8.0 - 0.5 - cv,
                        );
                        let (p, q) = (du * cp + dv * sp, -du * sp + dv * cp);
                        if (p / a).powi(2) + (q / b).powi(2) <= 1.0 {
                            cover += 1.0 / 64.0;
                        }
                    }
                }
                let mix = |body: f64, bg: f64| (cover * body + (1.0 - cover) * bg).round() as u8;
                image::Rgb([mix(220.0, 120.0), mix(200.0, 120.0), mix(30.0, 120.0)])
            });
            let frame = Frame::new(0, "cam", FrameImage::Rgb(img));
            let Tracked::Tracked(m) = measure_object(&frame, &camera, &params, None).unwrap()
            else {
                panic!("ellipse {k} lost");
            };
            assert!(
                matches!(m.partial, Some(PartialReason::TooShort { .. })),
                "{:?}",
                m.partial
            );
            // Line direction (normal angle - pi/2) against phi, modulo pi.
            let d = m.centerline.theta_rad - std::f64::consts::FRAC_PI_2 - phi;
            let d = d - std::f64::consts::PI * (d / std::f64::consts::PI).round();
            let c = (m.centroid.u_px - cu).hypot(m.centroid.v_px - cv);
            worst = (worst.0.max(d.abs()), worst.1.max(c));
        }
        assert!(
            worst.0 < 0.003 && worst.1 < 0.03,
            "worst direction error {:.4} rad, centroid {:.3} px",
            worst.0,
            worst.1
        );
    }

    /// The frame-read chroma equals the window's chroma channel inside and is `None` outside,
    /// for non-finite and huge coordinates too.
    #[test]
    fn rgb_chroma_matches_the_window_channel_and_rejects_outside_points() {
        let rgb = RgbImage::from_fn(9, 7, |x, y| {
            image::Rgb([
                (20 * x + 3 * y) as u8,
                (7 * y + x) as u8,
                (200 - 11 * x) as u8,
            ])
        });
        let rect = PixelRect::full(9, 7);
        let mask = vec![true; 63];
        let (chroma, dir) = chroma_channel(&rgb, &rect, &mask);
        let win = Window { rect, mask, chroma };
        let src = RgbChroma::new(&rgb, dir);
        for (u, v) in [
            (0.0, 0.0),
            (3.3, 2.7),
            (7.99, 5.5),
            (4.0, 4.0),
            (3.31, 2.69),
        ] {
            assert_eq!(src.chroma_at(u, v), win.chroma_at(u, v), "({u}, {v})");
            assert!(src.chroma_at(u, v).is_some());
        }
        for (u, v) in [
            (8.0, 1.0),
            (1.0, 6.0),
            (-0.01, 1.0),
            (f64::NAN, 1.0),
            (f64::INFINITY, 1.0),
            (1e300, 2.0),
            (1.0, -1e300),
        ] {
            assert_eq!(src.chroma_at(u, v), None, "({u}, {v})");
        }
    }

    #[test]
    fn fill_holes_fills_only_enclosed() {
        let (w, h) = (7, 5);
        let mut m = vec![false; w * h];
        for y in 1..4 {
            for x in 1..6 {
                m[y * w + x] = !(y == 2 && x == 3);
            }
        }
        m[2 * w + 1] = false; // a notch open to the outside stays empty
        fill_holes(&mut m, w, h);
        assert!(m[2 * w + 3]);
        assert!(!m[2 * w + 1]);
        assert!(!m[0]);
    }

    #[test]
    fn bisector_of_symmetric_lines() {
        let a = Line {
            n: [1.0, 0.0],
            rho: 10.0,
        };
        let b = Line {
            n: [1.0, 0.0],
            rho: 20.0,
        };
        let c = bisector(&a, &b).unwrap();
        assert!((c.rho - 15.0).abs() < 1e-12);
        let t = 0.1f64;
        let a = Line {
            n: [t.cos(), t.sin()],
            rho: 0.0,
        };
        let b = Line {
            n: [t.cos(), -t.sin()],
            rho: 0.0,
        };
        let c = bisector(&a, &b).unwrap();
        assert!(c.n[1].abs() < 1e-12 && c.rho.abs() < 1e-12);
    }
}

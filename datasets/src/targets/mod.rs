//! Rendered calibration targets: chessboards, symmetric and asymmetric circle grids and AprilTag
//! grids seen by a camera with known intrinsics and distortion, with their ground truth.
//!
//! The target is a flat printed sheet in its own frame `target`: origin at the first feature
//! point (first inner chessboard corner, first circle centre, top-left outer corner of the black
//! border of the first tag), x along the columns, y along the rows, z = x × y (into the sheet, away
//! from a camera that sees the printed side). Features are numbered row-major, as OpenCV orders
//! `calcBoardCornerPositions` and as the AprilTag grid numbers its tags.
//!
//! The board is a [`vservo_calib::Pattern`], the same description the detector reads; the bit
//! images of a tag grid are those of the AprilTag library (`vservo_calib::opencv::tag_bit_image`,
//! ids row-major from `start_id`), and [`PrintedSheet`] says how far the sheet reaches.
//!
//! Rendering: every pixel `(u, v)` (centres at integer coordinates, as in calib) is covered by an
//! `n × n` sheared lattice of samples (sample `(i, j)` at offset
//! `((i n + j + ½)/n² − ½, (j n + i + ½)/n² − ½)`, so axis-aligned edges get their coverage to
//! `1/(2n²)`). The ray of a sample is the undistorted normalised point of the pixel centre plus the
//! inverse distortion Jacobian times the offset (first order in the sub-pixel offset: the second
//! order term is far below 10⁻³ px for lens distortions of real cameras); the ray meets the sheet
//! through the plane homography `n ~ [r1 r2 t] (X, Y, 1)`. Then an optional Gaussian blur and
//! Gaussian noise (`ChaCha8Rng::seed_from_u64(seed)`, raster order), rounding and clamping to 8
//! bits.

use crate::error::{DatasetsError, Result};
use image::GrayImage;
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use vservo_calib::opencv::{tag_bit_image, TagBitImage};
use vservo_calib::{Camera, ImagePoint, Pattern};

mod tiles;

/// Grey levels and sampling of a target rendering.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TargetRenderOptions {
    /// `n`: `n × n` samples per pixel, in `1..=16`.
    pub supersample: u32,
    /// Grey level of the dark print.
    pub dark_grey: f64,
    /// Grey level of the sheet.
    pub light_grey: f64,
    /// Grey level around the sheet.
    pub background_grey: f64,
    /// Standard deviation of the additive Gaussian noise, grey levels.
    pub noise_sigma_grey: f64,
    /// Standard deviation of the Gaussian blur, pixels (0 = none).
    pub blur_sigma_px: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Threads sampling the pixels (bands of rows; 0 or 1: the calling thread). The image does
    /// not depend on it: every pixel is computed the same way, the noise stays sequential.
    pub threads: usize,
}

impl Default for TargetRenderOptions {
    /// 8 × 8 samples, print 30 on sheet 220 over background 100, no noise, no blur, one thread.
    fn default() -> Self {
        TargetRenderOptions {
            supersample: 8,
            dark_grey: 30.0,
            light_grey: 220.0,
            background_grey: 100.0,
            noise_sigma_grey: 0.0,
            blur_sigma_px: 0.0,
            seed: 0,
            threads: 1,
        }
    }
}

fn invalid(problem: String) -> DatasetsError {
    DatasetsError::InvalidOptions { problem }
}

/// The printed sheet of a [`Pattern`]: how far the white paper reaches around the feature points.
pub trait PrintedSheet {
    /// The printed sheet `[x0, x1] × [y0, y1]` in the target frame, metres.
    fn sheet_m(&self) -> [f64; 4];
}

impl PrintedSheet for Pattern {
    /// The printed sheet `[x0, x1] × [y0, y1]` in the target frame, metres.
    fn sheet_m(&self) -> [f64; 4] {
        let (cols, rows) = self.grid();
        let (c, r) = (cols as f64, rows as f64);
        match self {
            Pattern::Chessboard { square_m: s, .. } => {
                [-1.75 * s, (c + 0.75) * s, -1.75 * s, (r + 0.75) * s]
            }
            Pattern::Circles { spacing_m: s, .. } => [-s, (c - 1.0) * s + s, -s, (r - 1.0) * s + s],
            Pattern::AsymmetricCircles { spacing_m: s, .. } => [
                -1.5 * s,
                (2.0 * c - 1.0) * s + 1.5 * s,
                -1.5 * s,
                r * s + 0.5 * s,
            ],
            Pattern::AprilTagGrid {
                tag_m,
                spacing_m,
                family,
                start_id,
                ..
            } => {
                // Two cells of white sheet around the bit images (which may reach past the
                // black border square).
                let m = tag_bit_image(*family, *start_id)
                    .ok()
                    .map(|t| {
                        let cell = tag_m / t.width_at_border as f64;
                        cell * ((t.total_width - t.width_at_border) as f64 / 2.0 + 2.0)
                    })
                    .unwrap_or(0.0)
                    + spacing_m;
                let p = tag_m + spacing_m;
                [-m, (c - 1.0) * p + tag_m + m, -m, (r - 1.0) * p + tag_m + m]
            }
        }
    }
}

/// A [`Pattern`] with the bit images of its tags: what the renderer prints.
struct Printed {
    pattern: Pattern,
    /// The bit images of a tag grid, row-major (empty otherwise).
    tags: Vec<TagBitImage>,
    sheet_m: [f64; 4],
}

impl Printed {
    /// Validates `pattern` and looks up the bit images of its tags.
    fn new(pattern: &Pattern) -> Result<Self> {
        pattern.validate().map_err(|e| invalid(e.to_string()))?;
        let tags = match *pattern {
            Pattern::AprilTagGrid {
                cols,
                rows,
                family,
                start_id,
                ..
            } => (start_id..start_id + cols * rows)
                .map(|id| tag_bit_image(family, id).map_err(|e| invalid(e.to_string())))
                .collect::<Result<Vec<_>>>()?,
            _ => Vec::new(),
        };
        Ok(Printed {
            pattern: pattern.clone(),
            tags,
            sheet_m: pattern.sheet_m(),
        })
    }

    /// Reflectance at a point of the target plane: 0 = dark print, 1 = sheet, `None` = off the
    /// sheet.
    fn shade(&self, x: f64, y: f64) -> Option<f64> {
        let [x0, x1, y0, y1] = self.sheet_m;
        if !(x >= x0 && x <= x1 && y >= y0 && y <= y1) {
            return None;
        }
        let tags = &self.tags;
        let (cols, rows) = self.pattern.grid();
        let dark = match &self.pattern {
            Pattern::Chessboard { square_m: s, .. } => {
                chess_dark((x / s).floor(), (y / s).floor(), cols, rows)
            }
            Pattern::Circles {
                spacing_m: s,
                radius_m,
                ..
            } => {
                let i = (x / s).round().clamp(0.0, cols as f64 - 1.0);
                let j = (y / s).round().clamp(0.0, rows as f64 - 1.0);
                (x - i * s).hypot(y - j * s) <= *radius_m
            }
            Pattern::AsymmetricCircles {
                spacing_m: s,
                radius_m,
                ..
            } => {
                let j = (y / s).round().clamp(0.0, rows as f64 - 1.0);
                let shift = (j as u32 % 2) as f64;
                let i = ((x / s - shift) / 2.0)
                    .round()
                    .clamp(0.0, cols as f64 - 1.0);
                let cx = (2.0 * i + shift) * s;
                let d = (x - cx).hypot(y - j * s) <= *radius_m;
                // The neighbouring rows may be closer than this row's circle.
                let mut near = d;
                for dj in [-1.0, 1.0] {
                    let jj = j + dj;
                    if jj < 0.0 || jj > rows as f64 - 1.0 {
                        continue;
                    }
                    let sh = (jj as u32 % 2) as f64;
                    let ii = ((x / s - sh) / 2.0).round().clamp(0.0, cols as f64 - 1.0);
                    near |= (x - (2.0 * ii + sh) * s).hypot(y - jj * s) <= *radius_m;
                }
                near
            }
            Pattern::AprilTagGrid {
                tag_m, spacing_m, ..
            } => {
                let p = tag_m + spacing_m;
                let c = tag_index(x, *tag_m, p, cols);
                let r = tag_index(y, *tag_m, p, rows);
                let idx = (r as u32 * cols + c as u32) as usize;
                let Some(t) = tags.get(idx) else {
                    return Some(1.0);
                };
                let gx = bit_index(x, c, p, *tag_m, t);
                let gy = bit_index(y, r, p, *tag_m, t);
                let w = t.total_width as f64;
                if gx < 0.0 || gy < 0.0 || gx >= w || gy >= w {
                    false
                } else {
                    !t.white[(gy as u32 * t.total_width + gx as u32) as usize]
                }
            }
        };
        Some(if dark { 0.0 } else { 1.0 })
    }
}

/// `g.round().clamp(0.0, 255.0) as u8` without the call to `round` (a library call without
/// SSE4.1) or branches: the same value for every `g`.
fn round_to_u8(g: f64) -> u8 {
    // Below 0 (and NaN) both give 0; from 255.25 up both give 255.
    let g = g.max(0.0).min(255.25);
    let t = g as u32; // towards zero
    (t + ((g - t as f64) >= 0.5) as u32) as u8 // the difference is exact
}

/// Chessboard: is square `(a, b)` (`floor` of the coordinates over the square size) dark?
fn chess_dark(a: f64, b: f64, cols: u32, rows: u32) -> bool {
    a >= -1.0
        && a <= cols as f64 - 1.0
        && b >= -1.0
        && b <= rows as f64 - 1.0
        && (a + b).rem_euclid(2.0) == 0.0
}

/// AprilTag grid: the column (of `x`) or row (of `y`) of the nearest tag centre (bit images may
/// reach past the black border square); non-decreasing in the coordinate.
fn tag_index(x: f64, tag_m: f64, pitch_m: f64, count: u32) -> f64 {
    ((x - 0.5 * tag_m) / pitch_m)
        .round()
        .clamp(0.0, count as f64 - 1.0)
}

/// AprilTag grid: the bit column (of `x`) or row (of `y`) in tag `index`'s bit image (may be
/// outside `0..total_width`); non-decreasing in the coordinate.
fn bit_index(x: f64, index: f64, pitch_m: f64, tag_m: f64, t: &TagBitImage) -> f64 {
    let cell = tag_m / t.width_at_border as f64;
    let start = (t.total_width - t.width_at_border) as f64 / 2.0;
    ((x - index * pitch_m) / cell + start).floor()
}

/// Render the target seen by `camera` at pose `cam_from_target`.
pub fn render_target(
    layout: &Pattern,
    camera: &Camera,
    cam_from_target: &Isometry3<f64>,
    options: &TargetRenderOptions,
) -> Result<GrayImage> {
    TargetRenderer::new(layout, camera, options.supersample)?.render(cam_from_target, options)
}

/// [`render_target`] for many poses of one target and camera: the rays of every pixel's samples
/// (the undistortion, the costly part) are computed once. The same images as [`render_target`],
/// bit for bit.
pub struct TargetRenderer {
    printed: Printed,
    camera: Camera,
    n: u32,
    /// Per pixel, row-major: `n²` sample rays `(x, y)` in normalised coordinates; NaN for a
    /// pixel whose centre does not undistort (it shows the background).
    rays: Vec<[f64; 2]>,
    /// The rays' bounding rectangles per block of pixels (the fast path).
    blocks: tiles::BlockRects,
    /// Sample every pixel (the reference), not only those the fast path cannot prove uniform.
    reference: bool,
}

impl TargetRenderer {
    /// Prepares `layout` seen by `camera` with `supersample × supersample` samples per pixel.
    pub fn new(layout: &Pattern, camera: &Camera, supersample: u32) -> Result<Self> {
        let printed = Printed::new(layout)?;
        camera
            .validate()
            .map_err(|e| invalid(format!("camera: {e}")))?;
        let n = supersample;
        if !(1..=16).contains(&n) {
            return Err(invalid(format!("supersample {n} is not in 1..=16")));
        }
        let (w, hgt) = (camera.width_px, camera.height_px);
        let offsets = crate::ray_table::lattice_offsets(n);
        let d = &camera.distortion;
        let mut rays = Vec::with_capacity((w * hgt * n * n) as usize);
        for v in 0..hgt {
            for u in 0..w {
                match camera.normalized_from_pixel(ImagePoint::new(u as f64, v as f64)) {
                    None => rays.extend(std::iter::repeat_n([f64::NAN; 2], (n * n) as usize)),
                    Some(n0) => {
                        // Inverse of d(pixel)/d(normalised) = diag(fx, fy) J_dist.
                        let j = d.jacobian(n0.x_norm, n0.y_norm);
                        let (a, b, c, e) = (
                            j[0] * camera.fx_px,
                            j[1] * camera.fx_px,
                            j[2] * camera.fy_px,
                            j[3] * camera.fy_px,
                        );
                        let det = a * e - b * c;
                        for &(du, dv) in &offsets {
                            rays.push(if det.abs() > 1e-12 {
                                [
                                    n0.x_norm + (e * du - b * dv) / det,
                                    n0.y_norm + (-c * du + a * dv) / det,
                                ]
                            } else {
                                [n0.x_norm, n0.y_norm]
                            });
                        }
                    }
                }
            }
        }
        let blocks = tiles::BlockRects::new(&rays, (n * n) as usize, w, hgt);
        Ok(Self {
            printed,
            camera: camera.clone(),
            n,
            rays,
            blocks,
            reference: false,
        })
    }

    /// The same renderer, sampling every pixel: the reference its fast path (regions proven to
    /// see one shade are filled without sampling, see `tiles`) is tested and benched against.
    /// Both give the same image, bit for bit.
    pub fn into_reference(mut self) -> Self {
        self.reference = true;
        self
    }

    /// Renders the target at `cam_from_target`; `options.supersample` must be the one the
    /// renderer was made for.
    ///
    /// Pixels outside the image of the printed sheet's outline (plus 2 px) are set to the
    /// background without sampling, when the whole sheet is in front of the camera and the radial
    /// distortion is monotonic out to it (else every pixel is sampled).
    pub fn render(
        &self,
        cam_from_target: &Isometry3<f64>,
        options: &TargetRenderOptions,
    ) -> Result<GrayImage> {
        let n = self.n;
        if options.supersample != n {
            return Err(invalid(format!(
                "supersample {} differs from the renderer's {n}",
                options.supersample
            )));
        }
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if !(non_negative(options.noise_sigma_grey) && non_negative(options.blur_sigma_px)) {
            return Err(invalid("noise and blur sigmas must be >= 0".into()));
        }
        if !(cam_from_target
            .translation
            .vector
            .iter()
            .all(|c| c.is_finite())
            && cam_from_target
                .rotation
                .coords
                .iter()
                .all(|c| c.is_finite()))
        {
            return Err(invalid("cam_from_target is not finite".into()));
        }
        let printed = &self.printed;
        // Homography of the plane z = 0: n ~ H (X, Y, 1); its inverse maps rays to the plane.
        let r = cam_from_target.rotation.to_rotation_matrix();
        let t = cam_from_target.translation.vector;
        let h =
            Matrix3::from_columns(&[r.matrix().column(0).into(), r.matrix().column(1).into(), t]);
        let h_inv = h
            .try_inverse()
            .ok_or_else(|| invalid("the target plane passes through the camera centre".into()))?;
        let (w, hgt) = (self.camera.width_px, self.camera.height_px);
        let nn = (n * n) as f64;
        let per = (n * n) as usize;
        // Pixels outside the image of the printed sheet only see the background: when the whole
        // sheet is in front of the camera, its outline (32 points per edge, through the lens
        // distortion) bounds the pixels that can see it, with a margin of 2 px.
        let bounds = {
            let [x0, x1, y0, y1] = printed.sheet_m;
            let mut b = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            let mut ok = true;
            for k in 0..32 {
                let f = k as f64 / 32.0;
                for (x, y) in [
                    (x0 + f * (x1 - x0), y0),
                    (x1, y0 + f * (y1 - y0)),
                    (x1 - f * (x1 - x0), y1),
                    (x0, y1 - f * (y1 - y0)),
                ] {
                    match self
                        .camera
                        .project(&(cam_from_target * nalgebra::Point3::new(x, y, 0.0)))
                    {
                        Some(p) if p.pixel.is_finite() => {
                            b[0] = b[0].min(p.pixel.u_px);
                            b[1] = b[1].min(p.pixel.v_px);
                            b[2] = b[2].max(p.pixel.u_px);
                            b[3] = b[3].max(p.pixel.v_px);
                        }
                        _ => ok = false,
                    }
                }
            }
            // Only where the radial distortion is monotonic out to the sheet's outline (no fold
            // that could bring an interior point outside the outline's image).
            let d = &self.camera.distortion;
            let radial = |r: f64| {
                let r2 = r * r;
                r * (1.0 + d.k1 * r2 + d.k2 * r2 * r2 + d.k3 * r2 * r2 * r2)
            };
            let r_max = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
                .iter()
                .filter_map(|&(x, y)| {
                    let p = cam_from_target * nalgebra::Point3::new(x, y, 0.0);
                    (p.z > 0.0).then(|| (p.x / p.z).hypot(p.y / p.z))
                })
                .fold(0.0f64, f64::max);
            let monotonic = (1..=64).all(|i| {
                let r = r_max * 1.5 * i as f64 / 64.0;
                radial(r) > radial(r - r_max * 1.5 / 64.0)
            });
            (ok && monotonic).then_some([b[0] - 2.0, b[1] - 2.0, b[2] + 2.0, b[3] + 2.0])
        };
        let mut acc = vec![0f64; (w * hgt) as usize];
        // Pixel `k`, from its samples.
        let sample = |k: usize| -> f64 {
            let samples = &self.rays[k * per..(k + 1) * per];
            let (u, v) = ((k as u32 % w) as f64, (k as u32 / w) as f64);
            let outside = bounds.is_some_and(|b| u < b[0] || v < b[1] || u > b[2] || v > b[3]);
            if outside || samples[0][0].is_nan() {
                options.background_grey
            } else {
                let mut sum = 0.0;
                for &[xn, yn] in samples {
                    let q = h_inv * Vector3::new(xn, yn, 1.0);
                    // The ray meets the plane in front of the camera when the scale is
                    // positive (third row of H maps (X, Y, 1) to the depth).
                    let shade = if q.z.abs() > 1e-15 && q.z > 0.0 {
                        printed.shade(q.x / q.z, q.y / q.z)
                    } else {
                        None
                    };
                    sum += match shade {
                        Some(s) => options.dark_grey + s * (options.light_grey - options.dark_grey),
                        None => options.background_grey,
                    };
                }
                sum / nn
            }
        };
        let fill = tiles::TileFill {
            blocks: &self.blocks,
            printed,
            h_inv,
            width: w,
            height: hgt,
            per,
            greys: [
                options.dark_grey,
                options.light_grey,
                options.background_grey,
            ],
            bounds,
        };
        // Rows `v0..` of the image.
        let sample_band = |v0: u32, band: &mut [f64]| {
            if self.reference {
                let first = (v0 * w) as usize;
                for (i, value) in band.iter_mut().enumerate() {
                    *value = sample(first + i);
                }
            } else {
                fill.band(v0, band, &sample);
            }
        };
        let threads = options.threads.clamp(1, 64).min(hgt.max(1) as usize);
        let noise = if options.noise_sigma_grey > 0.0 {
            Normal::new(0.0, options.noise_sigma_grey).ok()
        } else {
            None
        };
        // The noise, in raster order from one generator.
        let pixels = acc.len();
        let draw_noise = move |nd: Normal<f64>| -> Vec<f64> {
            let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
            (0..pixels).map(|_| nd.sample(&mut rng)).collect()
        };
        let noise_px = std::thread::scope(|scope| {
            // On more than one thread, the noise is drawn beside the sampling and the blur.
            let job = noise
                .filter(|_| threads > 1)
                .map(|nd| scope.spawn(move || draw_noise(nd)));
            if threads == 1 {
                sample_band(0, &mut acc);
            } else {
                // Bands of whole tiles.
                let rows_per = (hgt as usize)
                    .div_ceil(threads)
                    .next_multiple_of(tiles::TILE_PX as usize);
                let chunk = rows_per * w as usize;
                std::thread::scope(|scope| {
                    for (j, band) in acc.chunks_mut(chunk).enumerate() {
                        let f = &sample_band;
                        scope.spawn(move || f((j * rows_per) as u32, band));
                    }
                });
            }
            if options.blur_sigma_px > 0.0 {
                blur(
                    &mut acc,
                    w as usize,
                    hgt as usize,
                    options.blur_sigma_px,
                    threads,
                );
            }
            match job {
                Some(j) => j
                    .join()
                    .map(Some)
                    .map_err(|_| invalid("the noise thread panicked".into())),
                None => Ok(noise.map(draw_noise)),
            }
        })?;
        let mut img = GrayImage::new(w, hgt);
        match noise_px {
            Some(noise_px) => {
                for ((px, a), n) in img.pixels_mut().zip(acc.iter()).zip(noise_px) {
                    px.0[0] = round_to_u8(a + n);
                }
            }
            None => {
                for (px, a) in img.pixels_mut().zip(acc.iter()) {
                    px.0[0] = round_to_u8(a + 0.0);
                }
            }
        }
        Ok(img)
    }
}

/// Separable Gaussian blur with replicated borders, radius 3σ.
/// Separable Gaussian blur (clamped borders), each pass on `threads` bands of rows; the result
/// does not depend on `threads`.
fn blur(img: &mut [f64], w: usize, h: usize, sigma: f64, threads: usize) {
    let rad = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-rad..=rad)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let ks: f64 = k.iter().sum();
    let mut tmp = vec![0.0; img.len()];
    let rows_per = h.div_ceil(threads.clamp(1, h.max(1)));
    let chunk = rows_per * w;
    let r = rad as usize;
    // Rows `y0..` of `out` from `src` along x, then along y. Each output sums its taps in kernel
    // order from 0 (the order of a per-pixel loop), tap by tap over the whole row so the inner
    // loops run on contiguous slices; clamped (replicated) borders.
    let along_x = |y0: usize, out: &mut [f64], src: &[f64]| {
        for (j, row) in out.chunks_mut(w).enumerate() {
            let line = &src[(y0 + j) * w..(y0 + j + 1) * w];
            row.fill(0.0);
            for (t, &kv) in k.iter().enumerate() {
                // Output x reads line[x + t - r], clamped to 0..w.
                let lo = r.saturating_sub(t).min(w);
                let hi = (w + r).saturating_sub(t).min(w).max(lo);
                for o in &mut row[..lo] {
                    *o += kv * line[0];
                }
                if hi > lo {
                    let from = lo + t - r;
                    for (o, v) in row[lo..hi].iter_mut().zip(&line[from..from + (hi - lo)]) {
                        *o += kv * v;
                    }
                }
                for o in &mut row[hi..] {
                    *o += kv * line[w - 1];
                }
            }
            for o in row.iter_mut() {
                *o /= ks;
            }
        }
    };
    let along_y = |y0: usize, out: &mut [f64], src: &[f64]| {
        for (j, row) in out.chunks_mut(w).enumerate() {
            let y = y0 + j;
            row.fill(0.0);
            for (t, &kv) in k.iter().enumerate() {
                let yy = (y as isize + t as isize - rad).clamp(0, h as isize - 1) as usize;
                for (o, v) in row.iter_mut().zip(&src[yy * w..(yy + 1) * w]) {
                    *o += kv * v;
                }
            }
            for o in row.iter_mut() {
                *o /= ks;
            }
        }
    };
    if rows_per >= h {
        along_x(0, &mut tmp, img);
        along_y(0, img, &tmp);
        return;
    }
    std::thread::scope(|scope| {
        let src: &[f64] = img;
        for (j, band) in tmp.chunks_mut(chunk).enumerate() {
            let f = &along_x;
            scope.spawn(move || f(j * rows_per, band, src));
        }
    });
    std::thread::scope(|scope| {
        let src: &[f64] = &tmp;
        for (j, band) in img.chunks_mut(chunk).enumerate() {
            let f = &along_y;
            scope.spawn(move || f(j * rows_per, band, src));
        }
    });
}

/// Pixels of the feature points at a pose (`None` for a point behind the camera).
pub fn project_features(
    layout: &Pattern,
    camera: &Camera,
    cam_from_target: &Isometry3<f64>,
) -> Vec<Option<ImagePoint>> {
    layout
        .object_points_m()
        .iter()
        .map(|p| camera.project(&(cam_from_target * p)).map(|q| q.pixel))
        .collect()
}

/// `count` varied, seeded poses of the target that keep its whole sheet inside the image with a
/// margin of `margin_px`: the target centre at a depth where it fills about 45-75 % of the image
/// width, shifted across the image, tilted up to 40° about its x and y axes and rolled up to
/// ±25°. Fails when 200 tries per pose find no pose that fits.
pub fn calibration_poses(
    layout: &Pattern,
    camera: &Camera,
    count: usize,
    seed: u64,
    margin_px: f64,
) -> Result<Vec<Isometry3<f64>>> {
    let [x0, x1, y0, y1] = Printed::new(layout)?.sheet_m;
    let c = Point3::new(0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.0);
    let sheet_w = (x1 - x0).max(y1 - y0);
    let corners = [
        Point3::new(x0, y0, 0.0),
        Point3::new(x1, y0, 0.0),
        Point3::new(x1, y1, 0.0),
        Point3::new(x0, y1, 0.0),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count);
    for k in 0..count {
        let mut found = None;
        for _ in 0..200 {
            let fill: f64 = rng.gen_range(0.45..0.75);
            let depth = camera.fx_px * sheet_w / (fill * camera.width_px as f64);
            let (ax, ay) = if k < 4 {
                // The first views tilt strongly about one axis each (they fix the focal length).
                let s = if k % 2 == 0 { 1.0 } else { -1.0 };
                if k < 2 {
                    (
                        s * rng.gen_range(25.0..40.0f64),
                        rng.gen_range(-8.0..8.0f64),
                    )
                } else {
                    (
                        rng.gen_range(-8.0..8.0f64),
                        s * rng.gen_range(25.0..40.0f64),
                    )
                }
            } else {
                (rng.gen_range(-40.0..40.0f64), rng.gen_range(-40.0..40.0f64))
            };
            let roll: f64 = rng.gen_range(-25.0..25.0);
            let rot = UnitQuaternion::from_euler_angles(
                ax.to_radians(),
                ay.to_radians(),
                roll.to_radians(),
            );
            let half_w = 0.5 * camera.width_px as f64 / camera.fx_px * depth;
            let half_h = 0.5 * camera.height_px as f64 / camera.fy_px * depth;
            let sx: f64 = rng.gen_range(-0.5..0.5) * half_w;
            let sy: f64 = rng.gen_range(-0.5..0.5) * half_h;
            let pose = Translation3::new(sx, sy, depth) * rot * Translation3::from(-c.coords);
            let ok = corners.iter().all(|p| {
                camera
                    .project(&(pose * p))
                    .is_some_and(|q| camera.contains(&q.pixel, margin_px))
            });
            if ok {
                found = Some(pose);
                break;
            }
        }
        out.push(found.ok_or_else(|| {
            invalid(format!(
                "no calibration pose {k} keeps the target inside the image"
            ))
        })?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vservo_calib::Distortion;

    fn camera() -> Camera {
        Camera::new(600.0, 605.0, 322.0, 238.0, 640, 480)
            .unwrap()
            .with_distortion(Distortion {
                k1: -0.2,
                k2: 0.08,
                p1: 0.001,
                p2: -0.0005,
                k3: 0.0,
            })
    }

    /// A fronto-parallel chessboard: the grey level at each pixel centre agrees with a brute-force
    /// evaluation of the square colours at the projected pixel (away from edges).
    #[test]
    fn chessboard_pixels_match_brute_force() {
        let layout = Pattern::Chessboard {
            cols: 7,
            rows: 5,
            square_m: 0.03,
        };
        let cam = camera();
        let pose = Isometry3::translation(-0.09, -0.06, 0.5);
        let opts = TargetRenderOptions::default();
        let img = render_target(&layout, &cam, &pose, &opts).unwrap();
        let mut checked = 0;
        for v in (0..480).step_by(7) {
            for u in (0..640).step_by(7) {
                let n = cam
                    .normalized_from_pixel(ImagePoint::new(u as f64, v as f64))
                    .unwrap();
                // Point of the plane z = 0.5 (camera) on the ray, in the target frame.
                let p = pose.inverse() * Point3::new(n.x_norm * 0.5, n.y_norm * 0.5, 0.5);
                let s = 0.03;
                let fx = p.x / s - (p.x / s).floor();
                let fy = p.y / s - (p.y / s).floor();
                if fx.min(1.0 - fx) < 0.1 || fy.min(1.0 - fy) < 0.1 {
                    continue; // near an edge
                }
                let expect = match Printed::new(&layout).unwrap().shade(p.x, p.y) {
                    Some(0.0) => 30,
                    Some(_) => 220,
                    None => 100,
                };
                let got = img.get_pixel(u, v).0[0];
                if (p.x - layout.sheet_m()[0]).abs() < 0.003
                    || (p.y - layout.sheet_m()[2]).abs() < 0.003
                    || (p.x - layout.sheet_m()[1]).abs() < 0.003
                    || (p.y - layout.sheet_m()[3]).abs() < 0.003
                {
                    continue;
                }
                assert_eq!(got, expect, "pixel ({u}, {v}) target ({}, {})", p.x, p.y);
                checked += 1;
            }
        }
        assert!(checked > 1000);
    }

    /// The blur equals a per-pixel loop over clamped taps, bit for bit, on one and on several
    /// threads, images narrower and wider than the kernel.
    #[test]
    fn blur_is_the_per_pixel_sum_bit_for_bit() {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (w, h, sigma) in [
            (37usize, 23usize, 0.8f64),
            (5, 9, 1.7),
            (2, 3, 1.0),
            (64, 48, 2.2),
        ] {
            let img: Vec<f64> = (0..w * h).map(|_| rng.gen_range(0.0..255.0)).collect();
            let rad = (3.0 * sigma).ceil() as isize;
            let k: Vec<f64> = (-rad..=rad)
                .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
                .collect();
            let ks: f64 = k.iter().sum();
            let pass = |src: &[f64], dx: isize, dy: isize| -> Vec<f64> {
                let mut out = vec![0.0; w * h];
                for y in 0..h as isize {
                    for x in 0..w as isize {
                        let mut s = 0.0;
                        for (t, kv) in k.iter().enumerate() {
                            let d = t as isize - rad;
                            let xx = (x + d * dx).clamp(0, w as isize - 1);
                            let yy = (y + d * dy).clamp(0, h as isize - 1);
                            s += kv * src[(yy * w as isize + xx) as usize];
                        }
                        out[(y * w as isize + x) as usize] = s / ks;
                    }
                }
                out
            };
            let want = pass(&pass(&img, 1, 0), 0, 1);
            for threads in [1, 2, 3] {
                let mut got = img.clone();
                blur(&mut got, w, h, sigma, threads);
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{w}x{h} sigma {sigma}, {threads} threads"
                );
            }
        }
    }

    /// The rounding without `round` agrees with it, at the halves and around every grey level.
    #[test]
    fn round_to_u8_is_round_and_clamp() {
        let mut xs = vec![
            f64::MIN,
            -1e300,
            -3.0,
            -1.0,
            -0.5,
            0.0,
            1e300,
            f64::MAX,
            f64::NAN,
        ];
        for k in -4..264 {
            for d in [
                -0.5,
                -0.4999999999999999,
                0.0,
                0.49999999999999994,
                0.5,
                0.5000000000000001,
            ] {
                xs.push(k as f64 + d);
                xs.push(-(k as f64 + d));
            }
        }
        for x in xs {
            assert_eq!(round_to_u8(x), x.round().clamp(0.0, 255.0) as u8, "{x}");
        }
    }

    /// Rendering on several threads gives the same image, bit for bit, as on one (noise, blur
    /// and the sheet cull included).
    #[test]
    fn threads_do_not_change_the_image() {
        let layout = Pattern::Chessboard {
            cols: 7,
            rows: 5,
            square_m: 0.03,
        };
        let cam = camera();
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(-0.07, -0.05, 0.45),
            nalgebra::UnitQuaternion::from_euler_angles(0.2, -0.15, 0.3),
        );
        let r = TargetRenderer::new(&layout, &cam, 2).unwrap();
        let one = TargetRenderOptions {
            supersample: 2,
            noise_sigma_grey: 2.0,
            blur_sigma_px: 0.8,
            seed: 7,
            ..TargetRenderOptions::default()
        };
        let a = r.render(&pose, &one).unwrap();
        for threads in [2, 3, 7] {
            let b = r
                .render(&pose, &TargetRenderOptions { threads, ..one })
                .unwrap();
            assert_eq!(a, b, "{threads} threads");
        }
        // And it is not a constant image.
        assert!(a.pixels().any(|p| p.0[0] < 60) && a.pixels().any(|p| p.0[0] > 200));
    }

    /// The grey-level centroid of a rendered disk seen head-on (no distortion) is the projected
    /// centre to a small fraction of a pixel (the anti-aliasing is unbiased).
    #[test]
    fn disk_centroid_is_unbiased() {
        let layout = Pattern::Circles {
            cols: 1,
            rows: 1,
            spacing_m: 0.05,
            radius_m: 0.01,
        };
        let cam = Camera::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        let pose = Isometry3::translation(0.0123, -0.0071, 0.4);
        let img = render_target(&layout, &cam, &pose, &TargetRenderOptions::default()).unwrap();
        let truth = cam.project(&(pose * Point3::origin())).unwrap().pixel;
        let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
        for v in (truth.v_px as u32 - 25)..(truth.v_px as u32 + 25) {
            for u in (truth.u_px as u32 - 25)..(truth.u_px as u32 + 25) {
                let wgt = 220.0 - img.get_pixel(u, v).0[0] as f64;
                s += wgt;
                su += wgt * u as f64;
                sv += wgt * v as f64;
            }
        }
        assert!(
            (su / s - truth.u_px).abs() < 0.02,
            "{} {}",
            su / s,
            truth.u_px
        );
        assert!(
            (sv / s - truth.v_px).abs() < 0.02,
            "{} {}",
            sv / s,
            truth.v_px
        );
    }

    #[test]
    fn poses_keep_the_target_in_view_and_are_seeded() {
        let layout = Pattern::Chessboard {
            cols: 9,
            rows: 6,
            square_m: 0.025,
        };
        let cam = camera();
        let a = calibration_poses(&layout, &cam, 12, 5, 10.0).unwrap();
        let b = calibration_poses(&layout, &cam, 12, 5, 10.0).unwrap();
        assert_eq!(a, b);
        for p in &a {
            for q in project_features(&layout, &cam, p) {
                assert!(cam.contains(&q.unwrap(), 10.0));
            }
        }
    }

    #[test]
    fn bad_layouts_are_rejected() {
        let l = Pattern::Circles {
            cols: 4,
            rows: 4,
            spacing_m: 0.02,
            radius_m: 0.011,
        };
        let cam = camera();
        let pose = Isometry3::translation(0.0, 0.0, 0.5);
        let opts = TargetRenderOptions::default();
        assert!(render_target(&l, &cam, &pose, &opts).is_err());
        // More tags than the family has codes.
        let l = Pattern::AprilTagGrid {
            cols: 8,
            rows: 4,
            tag_m: 0.05,
            spacing_m: 0.01,
            family: vservo_calib::TagFamily::Tag16h5,
            start_id: 0,
        };
        assert!(render_target(&l, &cam, &pose, &opts).is_err());
        assert!(calibration_poses(&l, &cam, 1, 0, 0.0).is_err());
    }
}

//! The fast path of [`super::TargetRenderer`]: regions of the image that provably see one shade
//! of the printed sheet are filled without sampling their pixels, with the grey level every one
//! of their pixels would get from its samples, so the image is the reference's bit for bit.
//!
//! The proof, per region (a tile of 8 × 8 pixels, split into quarters down to blocks of 2 × 2
//! while it fails):
//! - Every sample ray of the region lies in the rectangle of the normalised plane that bounds
//!   them ([`BlockRects`], from the rays themselves: exact).
//! - The plane homography maps that rectangle onto the convex quadrilateral of its mapped corners
//!   when the depth scale is positive at all four corners (it is affine in the ray, so it is then
//!   positive over the rectangle), so every sample's point on the sheet lies in the bounding box
//!   of the four mapped corners. The box is widened by a margin far above the rounding of one
//!   sample's homography (10⁻⁷ of the coordinates), and the corners need a scale above 10⁻¹² where
//!   a sample needs 10⁻¹⁵.
//! - The shade is constant over the widened box when every step of [`super::Printed::shade`]
//!   gives the same answer at both ends of each axis (sheet bounds, nearest tag, chessboard
//!   square), or, for a tag's bit cells, when all the cells between those of the two ends have
//!   one colour: each step is a non-decreasing function of one coordinate, computed with
//!   correctly rounded (so monotonic) floating-point operations.
//! - A pixel in such a region gets the sum of its `n²` equal sample values divided by `n²`,
//!   added in the same order as the reference does it.
//!
//! Circle grids have no interval test (regions off the sheet are still filled); their pixels are
//! sampled as in the reference.

use super::{bit_index, chess_dark, tag_index, Printed};
use nalgebra::{Matrix3, Vector3};
use vservo_calib::Pattern;

/// Side of a block, pixels.
const BLOCK_PX: u32 = 2;
/// Side of a tile, blocks (a tile is 8 × 8 pixels).
const TILE_BLOCKS: u32 = 4;
/// Side of a tile, pixels: bands of rows are cut at multiples of it.
pub(super) const TILE_PX: u32 = BLOCK_PX * TILE_BLOCKS;

/// Per block of 2 × 2 pixels: the rectangle `[x0, x1, y0, y1]` of the normalised plane that
/// holds all the sample rays of its pixels (`x0` NaN when one of its pixels has no ray).
pub(super) struct BlockRects {
    cols: u32,
    rows: u32,
    rects: Vec<[f64; 4]>,
}

impl BlockRects {
    /// From the renderer's rays: `per` samples per pixel, row-major `w × h` pixels.
    pub(super) fn new(rays: &[[f64; 2]], per: usize, w: u32, h: u32) -> Self {
        let cols = w.div_ceil(BLOCK_PX);
        let rows = h.div_ceil(BLOCK_PX);
        let mut rects = vec![
            [
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY
            ];
            (cols * rows) as usize
        ];
        for v in 0..h {
            for u in 0..w {
                let k = (v * w + u) as usize;
                let r = &mut rects[((v / BLOCK_PX) * cols + u / BLOCK_PX) as usize];
                for &[x, y] in &rays[k * per..(k + 1) * per] {
                    if x.is_nan() || y.is_nan() || r[0].is_nan() {
                        r[0] = f64::NAN;
                        continue;
                    }
                    r[0] = r[0].min(x);
                    r[1] = r[1].max(x);
                    r[2] = r[2].min(y);
                    r[3] = r[3].max(y);
                }
            }
        }
        BlockRects { cols, rows, rects }
    }

    /// The rectangle holding the rays of blocks `bx0..bx1 × by0..by1`; `None` when one of them
    /// has a pixel without a ray.
    fn union(&self, bx: [u32; 2], by: [u32; 2]) -> Option<[f64; 4]> {
        let mut u = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for j in by[0]..by[1] {
            for i in bx[0]..bx[1] {
                let r = self.rects[(j * self.cols + i) as usize];
                if r[0].is_nan() {
                    return None;
                }
                u = [
                    u[0].min(r[0]),
                    u[1].max(r[1]),
                    u[2].min(r[2]),
                    u[3].max(r[3]),
                ];
            }
        }
        Some(u)
    }
}

impl Printed {
    /// The shade over all of `[xa, xb] × [ya, yb]` when it is provably one (see the module
    /// doc): `Some(None)` off the sheet, `Some(Some(s))` shade `s`, `None` when not proven.
    fn uniform_shade(&self, [xa, xb, ya, yb]: [f64; 4]) -> Option<Option<f64>> {
        let [x0, x1, y0, y1] = self.sheet_m;
        if xb < x0 || xa > x1 || yb < y0 || ya > y1 {
            return Some(None);
        }
        if !(xa >= x0 && xb <= x1 && ya >= y0 && yb <= y1) {
            return None;
        }
        let (cols, rows) = self.pattern.grid();
        let dark = match &self.pattern {
            Pattern::Chessboard { square_m: s, .. } => {
                let a = (xa / s).floor();
                let b = (ya / s).floor();
                if a != (xb / s).floor() || b != (yb / s).floor() {
                    return None;
                }
                chess_dark(a, b, cols, rows)
            }
            Pattern::AprilTagGrid {
                tag_m, spacing_m, ..
            } => {
                let p = tag_m + spacing_m;
                let c = tag_index(xa, *tag_m, p, cols);
                let r = tag_index(ya, *tag_m, p, rows);
                if c != tag_index(xb, *tag_m, p, cols) || r != tag_index(yb, *tag_m, p, rows) {
                    return None;
                }
                let Some(t) = self.tags.get((r as u32 * cols + c as u32) as usize) else {
                    return Some(Some(1.0));
                };
                // The bit cells the box reaches, per axis (`bit_index` is non-decreasing, so
                // the box's cells are those between its ends' cells); off the bit image is
                // white, as in `shade`.
                let (gx, gy) = (
                    [
                        bit_index(xa, c, p, *tag_m, t),
                        bit_index(xb, c, p, *tag_m, t),
                    ],
                    [
                        bit_index(ya, r, p, *tag_m, t),
                        bit_index(yb, r, p, *tag_m, t),
                    ],
                );
                let w = t.total_width as f64;
                let white_at = |x: f64, y: f64| {
                    x < 0.0
                        || y < 0.0
                        || x >= w
                        || y >= w
                        || t.white[(y as u32 * t.total_width + x as u32) as usize]
                };
                // Large boxes are left to the sub-regions (the walk over their cells is not
                // worth it).
                if gx[1] - gx[0] > 3.0 || gy[1] - gy[0] > 3.0 {
                    return None;
                }
                let first = white_at(gx[0], gy[0]);
                let mut y = gy[0];
                while y <= gy[1] {
                    let mut x = gx[0];
                    while x <= gx[1] {
                        if white_at(x, y) != first {
                            return None;
                        }
                        x += 1.0;
                    }
                    y += 1.0;
                }
                !first
            }
            Pattern::Circles { .. } | Pattern::AsymmetricCircles { .. } => return None,
        };
        Some(Some(if dark { 0.0 } else { 1.0 }))
    }
}

/// One frame's fast fill: what it needs of the renderer and the frame.
pub(super) struct TileFill<'a> {
    pub blocks: &'a BlockRects,
    pub printed: &'a Printed,
    /// Rays (x, y, 1) to the sheet plane (homogeneous).
    pub h_inv: Matrix3<f64>,
    pub width: u32,
    pub height: u32,
    /// Samples per pixel.
    pub per: usize,
    /// Grey levels: dark print, sheet, background.
    pub greys: [f64; 3],
    /// Pixels outside `[u0, v0, u1, v1]` show the background without sampling.
    pub bounds: Option<[f64; 4]>,
}

impl TileFill<'_> {
    fn outside(&self, u: u32, v: u32) -> bool {
        let (u, v) = (u as f64, v as f64);
        self.bounds
            .is_some_and(|b| u < b[0] || v < b[1] || u > b[2] || v > b[3])
    }

    /// The grey level of every pixel of blocks `bx × by` when proven uniform (not outside the
    /// bounds).
    fn uniform_grey(&self, bx: [u32; 2], by: [u32; 2]) -> Option<f64> {
        let [x0, x1, y0, y1] = self.blocks.union(bx, by)?;
        let mut b = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for (x, y) in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
            let q = self.h_inv * Vector3::new(x, y, 1.0);
            if !(q.z > 1e-12) {
                return None;
            }
            let (px, py) = (q.x / q.z, q.y / q.z);
            b = [b[0].min(px), b[1].max(px), b[2].min(py), b[3].max(py)];
        }
        if !b.iter().all(|c| c.is_finite()) {
            return None;
        }
        let m = 1e-7 * (1.0 + b.iter().fold(0.0f64, |a, c| a.max(c.abs())));
        let shade = self
            .printed
            .uniform_shade([b[0] - m, b[1] + m, b[2] - m, b[3] + m])?;
        let [dark, light, background] = self.greys;
        let value = match shade {
            Some(s) => dark + s * (light - dark),
            None => background,
        };
        // As the reference sums a pixel's samples.
        let mut sum = 0.0;
        for _ in 0..self.per {
            sum += value;
        }
        Some(sum / self.per as f64)
    }

    /// Fills `band`, the rows `v0..` (a multiple of [`TILE_PX`]) of the image, tile by tile;
    /// `sample(k)` is the reference's value of pixel `k`.
    pub(super) fn band(&self, v0: u32, band: &mut [f64], sample: &(dyn Fn(usize) -> f64 + Sync)) {
        let w = self.width as usize;
        let rows = (band.len() / w) as u32;
        let by0 = v0 / BLOCK_PX;
        let by1 = (v0 + rows).div_ceil(BLOCK_PX).min(self.blocks.rows);
        let mut by = by0;
        while by < by1 {
            let by_end = (by + TILE_BLOCKS).min(by1);
            let mut bx = 0;
            while bx < self.blocks.cols {
                let bx_end = (bx + TILE_BLOCKS).min(self.blocks.cols);
                self.region([bx, bx_end], [by, by_end], v0, band, sample);
                bx = bx_end;
            }
            by = by_end;
        }
    }

    fn region(
        &self,
        bx: [u32; 2],
        by: [u32; 2],
        v0: u32,
        band: &mut [f64],
        sample: &(dyn Fn(usize) -> f64 + Sync),
    ) {
        let w = self.width;
        let (u0, u1) = (bx[0] * BLOCK_PX, (bx[1] * BLOCK_PX).min(w));
        let (vv0, vv1) = (by[0] * BLOCK_PX, (by[1] * BLOCK_PX).min(self.height));
        let at = |u: u32, v: u32| ((v - v0) * w + u) as usize;
        let background = self.greys[2];
        // All of the region outside the bounds: background.
        if let Some(b) = self.bounds {
            let (ua, ub, va, vb) = (u0 as f64, (u1 - 1) as f64, vv0 as f64, (vv1 - 1) as f64);
            if ub < b[0] || vb < b[1] || ua > b[2] || va > b[3] {
                for v in vv0..vv1 {
                    band[at(u0, v)..at(u1, v)].fill(background);
                }
                return;
            }
        }
        if let Some(g) = self.uniform_grey(bx, by) {
            for v in vv0..vv1 {
                for u in u0..u1 {
                    band[at(u, v)] = if self.outside(u, v) { background } else { g };
                }
            }
            return;
        }
        if bx[1] - bx[0] <= 1 && by[1] - by[0] <= 1 {
            #[cfg(test)]
            SAMPLED.with(|c| c.set(c.get() + ((u1 - u0) * (vv1 - vv0)) as usize));
            for v in vv0..vv1 {
                for u in u0..u1 {
                    band[at(u, v)] = sample((v * w + u) as usize);
                }
            }
            return;
        }
        // Halves of a range of blocks (the second empty when it is one block).
        let split = |r: [u32; 2]| -> [[u32; 2]; 2] {
            let m = (r[0] + r[1]).div_ceil(2);
            [[r[0], m], [m, r[1]]]
        };
        for y in split(by) {
            for x in split(bx) {
                if x[0] < x[1] && y[0] < y[1] {
                    self.region(x, y, v0, band, sample);
                }
            }
        }
    }
}

#[cfg(test)]
thread_local! {
    /// Pixels the fast path sampled on this thread (tests).
    static SAMPLED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

#[cfg(test)]
mod tests {
    use super::super::{TargetRenderOptions, TargetRenderer};
    use super::SAMPLED;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use vservo_calib::{Camera, Distortion, Pattern, TagFamily};

    fn random_pattern(rng: &mut ChaCha8Rng) -> Pattern {
        let families = [
            TagFamily::Tag16h5,
            TagFamily::Tag36h11,
            TagFamily::TagCircle21h7,
            TagFamily::TagStandard41h12,
        ];
        match rng.gen_range(0..3) {
            0 => Pattern::AprilTagGrid {
                cols: 1,
                rows: 1,
                tag_m: rng.gen_range(0.04..0.15),
                spacing_m: rng.gen_range(0.005..0.03),
                family: families[rng.gen_range(0..families.len())],
                start_id: rng.gen_range(0..5),
            },
            1 => Pattern::AprilTagGrid {
                cols: rng.gen_range(2..4),
                rows: rng.gen_range(1..3),
                tag_m: rng.gen_range(0.02..0.05),
                spacing_m: rng.gen_range(0.004..0.015),
                family: families[rng.gen_range(0..families.len())],
                start_id: rng.gen_range(0..5),
            },
            _ => Pattern::Chessboard {
                cols: rng.gen_range(3..9),
                rows: rng.gen_range(3..7),
                square_m: rng.gen_range(0.01..0.04),
            },
        }
    }

    /// Random targets, cameras (odd sizes, strong distortion), poses (tilted up to 70 deg, grazing
    /// at 80-89.5 deg with the sheet's horizon in view, near, far, partly out of view) and options: the fast path gives the reference's image bit for
    /// bit, and skips most of the sheet's pixels.
    #[test]
    fn the_fast_path_is_the_reference_bit_for_bit_on_random_scenes() {
        let mut rng = ChaCha8Rng::seed_from_u64(19);
        let (mut sampled, mut sheet_px) = (0usize, 0usize);
        for scene in 0..40 {
            let pattern = random_pattern(&mut rng);
            let (w, h) = (rng.gen_range(97..340), rng.gen_range(71..250));
            let f = rng.gen_range(0.8..2.0) * w as f64;
            let mut camera = Camera::new(
                f,
                f * rng.gen_range(0.97..1.03),
                w as f64 / 2.0 + rng.gen_range(-5.0..5.0),
                h as f64 / 2.0 + rng.gen_range(-5.0..5.0),
                w,
                h,
            )
            .unwrap();
            if scene % 3 != 0 {
                camera = camera.with_distortion(Distortion {
                    k1: rng.gen_range(-0.4..0.2),
                    k2: rng.gen_range(-0.1..0.1),
                    p1: rng.gen_range(-0.002..0.002),
                    p2: rng.gen_range(-0.002..0.002),
                    k3: 0.0,
                });
            }
            let n = rng.gen_range(1..5);
            let fast = TargetRenderer::new(&pattern, &camera, n).unwrap();
            let reference = TargetRenderer::new(&pattern, &camera, n)
                .unwrap()
                .into_reference();
            let [x0, x1, y0, y1] = super::super::PrintedSheet::sheet_m(&pattern);
            let centre = [(x0 + x1) / 2.0, (y0 + y1) / 2.0];
            for _ in 0..3 {
                let tilt = rng.gen_range(0.0..70f64).to_radians();
                let rot = if scene % 5 == 4 {
                    // Grazing: the sheet's horizon crosses the image.
                    UnitQuaternion::from_euler_angles(
                        rng.gen_range(80.0..89.5f64).to_radians(),
                        0.0,
                        rng.gen_range(-3.1..3.1),
                    )
                } else {
                    UnitQuaternion::from_euler_angles(
                        tilt * rng.gen_range(-1.0..1.0),
                        tilt * rng.gen_range(-1.0..1.0),
                        rng.gen_range(-3.1..3.1),
                    )
                };
                let depth = rng.gen_range(0.6..3.0) * (x1 - x0).max(y1 - y0) * f / w as f64;
                let off = [
                    rng.gen_range(-0.5..0.5) * depth * w as f64 / f,
                    rng.gen_range(-0.5..0.5) * depth * h as f64 / f,
                ];
                let at = rot * nalgebra::Vector3::new(centre[0], centre[1], 0.0);
                let pose = Isometry3::from_parts(
                    Translation3::new(off[0] - at.x, off[1] - at.y, depth - at.z),
                    rot,
                );
                let opts = TargetRenderOptions {
                    supersample: n,
                    noise_sigma_grey: [0.0, 1.0, 2.5][rng.gen_range(0..3)],
                    blur_sigma_px: [0.0, 0.0, 0.7][rng.gen_range(0..3)],
                    seed: rng.gen(),
                    threads: rng.gen_range(1..4),
                    ..TargetRenderOptions::default()
                };
                let want = reference.render(&pose, &opts).unwrap();
                SAMPLED.with(|c| c.set(0));
                let one_thread = TargetRenderOptions {
                    threads: 1,
                    ..opts.clone()
                };
                let got = fast.render(&pose, &one_thread).unwrap();
                assert!(
                    got == want,
                    "scene {scene}: {pattern:?} at {pose:?}, {opts:?}"
                );
                let got = fast.render(&pose, &opts).unwrap();
                assert!(got == want, "scene {scene}, {} threads", opts.threads);
                // The sheet's pixels in the reference without noise: those not background.
                let clean = TargetRenderOptions {
                    noise_sigma_grey: 0.0,
                    blur_sigma_px: 0.0,
                    threads: 1,
                    background_grey: 0.0,
                    dark_grey: 30.0,
                    ..opts
                };
                SAMPLED.with(|c| c.set(0));
                let img = fast.render(&pose, &clean).unwrap();
                sampled += SAMPLED.with(|c| c.get());
                sheet_px += img.pixels().filter(|p| p.0[0] > 0).count();
            }
        }
        // The fast path samples a small share of the sheet (edges of cells and squares).
        let share = sampled as f64 / sheet_px as f64;
        eprintln!("sampled {sampled} of {sheet_px} sheet pixels ({share:.3})");
        assert!(sheet_px > 100_000 && share < 0.5, "{sampled} of {sheet_px}");
    }
}

//! Synthetic frames of bright discs that do not come from `datasets::render`: an independent
//! check of the blob centroid (issue 18, item 7).
//!
//! Image model, in grey levels before noise and rounding:
//! `I(x, y) = (1 − c(x, y)) · B(x, y) + c(x, y) · fg`, then a Gaussian blur of the whole image,
//! Gaussian noise, rounding and clamping to 8 bit. `c` is the fraction of the pixel square
//! covered by the disc, `B` the background, `fg` the disc's grey level.
//!
//! Pixel convention (vservo's): the centre of pixel (column `x`, row `y`) is at `(x, y)` and the
//! pixel covers `[x − 0.5, x + 0.5] × [y − 0.5, y + 0.5]`. The truth is the disc's centre, which
//! is the area centroid of the disc.
//!
//! Coverage is exact along `v` (the chord of the disc at a given `u` is intersected with the
//! pixel's rows analytically) and integrated along `u` by a 256-point midpoint rule: the area
//! error of a rim pixel is about 1e-5 pixel², far below what is measured here.

#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// The background under the discs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Background {
    /// One grey level (50).
    Flat,
    /// Dark texture: a sum of random-phase sinusoids (wavelengths 8-40 px) over a mild
    /// gradient, within about 20-80 grey levels.
    Textured,
    /// Smooth, strongly graded: a linear ramp plus a quadratic bowl, 20-80 grey levels over
    /// the frame, no texture.
    Graded,
    /// Dark texture of another kind: seeded value noise (random levels on square lattices of
    /// 24 px and 9 px, smoothstep-interpolated, amplitudes ±14 and ±6 grey levels) over a
    /// linear gradient of 30 grey levels across the frame in a random direction: about 15-85.
    /// Added after the centroid was tuned, and never used to tune it.
    ValueNoise,
}

/// One disc: centre (px, vservo's convention), radius (px), grey level.
#[derive(Debug, Clone, Copy)]
pub struct Disc {
    pub u_px: f64,
    pub v_px: f64,
    pub radius_px: f64,
    pub grey: f64,
}

/// One frame and its discs.
pub struct Scene {
    pub width_px: u32,
    pub height_px: u32,
    /// Row-major 8-bit pixels.
    pub pixels: Vec<u8>,
    pub discs: Vec<Disc>,
}

/// What a scene is made of.
#[derive(Debug, Clone, Copy)]
pub struct SceneParams {
    pub background: Background,
    /// Disc radii are drawn uniformly in this range, px.
    pub radius_px: (f64, f64),
    /// Standard deviation of the Gaussian blur, px (0: none).
    pub blur_sigma_px: f64,
    /// Standard deviation of the additive Gaussian noise, grey levels.
    pub noise_sigma_grey: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            background: Background::Textured,
            radius_px: (6.0, 14.0),
            blur_sigma_px: 0.8,
            noise_sigma_grey: 2.0,
        }
    }
}

/// Fraction of the pixel square centred on `(x, y)` covered by the disc.
fn coverage(x: f64, y: f64, d: &Disc) -> f64 {
    let (dx, dy) = (x - d.u_px, y - d.v_px);
    let r = d.radius_px;
    // Whole pixel inside or outside: the square's farthest / nearest points.
    let far = (dx.abs() + 0.5).hypot(dy.abs() + 0.5);
    if far <= r {
        return 1.0;
    }
    let near = (dx.abs() - 0.5).max(0.0).hypot((dy.abs() - 0.5).max(0.0));
    if near >= r {
        return 0.0;
    }
    const N: usize = 256;
    let (y0, y1) = (y - 0.5, y + 0.5);
    let mut area = 0.0;
    for i in 0..N {
        let u = x - 0.5 + (i as f64 + 0.5) / N as f64;
        let du = u - d.u_px;
        let h2 = r * r - du * du;
        if h2 <= 0.0 {
            continue;
        }
        let h = h2.sqrt();
        let len = (y1.min(d.v_px + h) - y0.max(d.v_px - h)).max(0.0);
        area += len;
    }
    area / N as f64
}

fn background_fn(
    kind: Background,
    rng: &mut ChaCha8Rng,
    w: f64,
    h: f64,
) -> Box<dyn Fn(f64, f64) -> f64> {
    match kind {
        Background::Flat => Box::new(|_, _| 50.0),
        Background::Textured => {
            // Four sinusoids, amplitudes 6-10 grey levels, on a gradient of 15 grey levels over
            // the frame in a random direction: 50 ± about 30.
            let waves: Vec<(f64, f64, f64, f64)> = (0..4)
                .map(|_| {
                    let dir = rng.gen_range(0.0..PI);
                    let wavelength = rng.gen_range(8.0..40.0);
                    let k = 2.0 * PI / wavelength;
                    (
                        k * dir.cos(),
                        k * dir.sin(),
                        rng.gen_range(0.0..2.0 * PI),
                        rng.gen_range(6.0..10.0),
                    )
                })
                .collect();
            let g = rng.gen_range(0.0..2.0 * PI);
            let (gx, gy) = (15.0 * g.cos() / w, 15.0 * g.sin() / w);
            let (cx, cy) = (0.5 * w, 0.5 * h);
            Box::new(move |x, y| {
                let mut b = 50.0 + gx * (x - cx) + gy * (y - cy);
                for &(kx, ky, phase, amp) in &waves {
                    b += amp * (kx * x + ky * y + phase).sin();
                }
                b
            })
        }
        Background::Graded => {
            // Ramp of 40 grey levels across the frame plus a bowl of 20 at the corners.
            let g = rng.gen_range(0.0..2.0 * PI);
            let (gx, gy) = (40.0 * g.cos() / w, 40.0 * g.sin() / w);
            let (cx, cy) = (rng.gen_range(0.3..0.7) * w, rng.gen_range(0.3..0.7) * h);
            let s = 20.0 / (0.25 * (w * w + h * h));
            Box::new(move |x, y| {
                let (dx, dy) = (x - cx, y - cy);
                50.0 + gx * dx + gy * dy - 10.0 + s * (dx * dx + dy * dy)
            })
        }
        Background::ValueNoise => {
            let coarse = Lattice::new(rng, w, h, 24.0, 14.0);
            let fine = Lattice::new(rng, w, h, 9.0, 6.0);
            let g = rng.gen_range(0.0..2.0 * PI);
            let (gx, gy) = (30.0 * g.cos() / w, 30.0 * g.sin() / w);
            let (cx, cy) = (0.5 * w, 0.5 * h);
            Box::new(move |x, y| {
                50.0 + gx * (x - cx) + gy * (y - cy) + coarse.at(x, y) + fine.at(x, y)
            })
        }
    }
}

/// One octave of value noise: uniform random levels in `[-amplitude, amplitude]` at the nodes of
/// a square lattice of `cell_px`, interpolated with a smoothstep in each axis (C¹, no texture
/// finer than the cell).
struct Lattice {
    cell_px: f64,
    cols: usize,
    levels: Vec<f64>,
}

impl Lattice {
    fn new(rng: &mut ChaCha8Rng, w: f64, h: f64, cell_px: f64, amplitude: f64) -> Self {
        let cols = (w / cell_px).ceil() as usize + 2;
        let rows = (h / cell_px).ceil() as usize + 2;
        let levels = (0..cols * rows)
            .map(|_| rng.gen_range(-amplitude..amplitude))
            .collect();
        Lattice {
            cell_px,
            cols,
            levels,
        }
    }

    /// The noise at `(x, y)`, inside the frame it was made for.
    fn at(&self, x: f64, y: f64) -> f64 {
        let (gx, gy) = (x.max(0.0) / self.cell_px, y.max(0.0) / self.cell_px);
        let (i, j) = (gx.floor() as usize, gy.floor() as usize);
        let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
        let (a, b) = (smooth(gx - i as f64), smooth(gy - j as f64));
        let l = |di: usize, dj: usize| self.levels[(j + dj) * self.cols + i + di];
        (1.0 - b) * ((1.0 - a) * l(0, 0) + a * l(1, 0)) + b * ((1.0 - a) * l(0, 1) + a * l(1, 1))
    }
}

fn blur(img: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return img.to_vec();
    }
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    let k: Vec<f64> = k.iter().map(|v| v / s).collect();
    let clamp = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = (-r..=r)
                .map(|i| k[(i + r) as usize] * img[y * w + clamp(x as i64 + i, w)])
                .sum();
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = (-r..=r)
                .map(|i| k[(i + r) as usize] * tmp[clamp(y as i64 + i, h) * w + x])
                .sum();
        }
    }
    out
}

/// A 4 × 3 grid of discs (cells of 80 px) at random sub-pixel centres, radii and grey levels
/// (190-230), on the chosen background; deterministic for a seed.
pub fn scene(params: &SceneParams, seed: u64) -> Scene {
    let (w, h) = (320usize, 240usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bg = background_fn(params.background, &mut rng, w as f64, h as f64);
    let mut discs = Vec::new();
    for cell in 0..12 {
        let (cx, cy) = (
            40.0 + 80.0 * (cell % 4) as f64,
            40.0 + 80.0 * (cell / 4) as f64,
        );
        discs.push(Disc {
            u_px: cx + rng.gen_range(-8.0..8.0),
            v_px: cy + rng.gen_range(-8.0..8.0),
            radius_px: rng.gen_range(params.radius_px.0..params.radius_px.1),
            grey: rng.gen_range(190.0..230.0),
        });
    }
    let mut img = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f64, y as f64);
            let b = bg(xf, yf);
            // Cells are 80 px apart and discs at most 14 px: at most one disc covers a pixel.
            let mut v = b;
            for d in &discs {
                if (xf - d.u_px).abs() < d.radius_px + 1.0
                    && (yf - d.v_px).abs() < d.radius_px + 1.0
                {
                    let c = coverage(xf, yf, d);
                    v = (1.0 - c) * b + c * d.grey;
                }
            }
            img[y * w + x] = v;
        }
    }
    let img = blur(&img, w, h, params.blur_sigma_px);
    let noise = rand_distr::Normal::new(0.0, params.noise_sigma_grey.max(1e-12)).unwrap();
    let pixels = img
        .iter()
        .map(|&v| {
            let n: f64 = if params.noise_sigma_grey > 0.0 {
                rng.sample(noise)
            } else {
                0.0
            };
            (v + n).round().clamp(0.0, 255.0) as u8
        })
        .collect();
    Scene {
        width_px: w as u32,
        height_px: h as u32,
        pixels,
        discs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_sums_to_the_disc_area_and_its_centroid_is_the_centre() {
        let d = Disc {
            u_px: 10.3,
            v_px: 9.71,
            radius_px: 6.2,
            grey: 200.0,
        };
        let (mut a, mut su, mut sv) = (0.0, 0.0, 0.0);
        for y in 0..21 {
            for x in 0..21 {
                let c = coverage(x as f64, y as f64, &d);
                a += c;
                su += c * x as f64;
                sv += c * y as f64;
            }
        }
        assert!((a - PI * 6.2 * 6.2).abs() < 1e-3, "area {a}");
        // Coverage-weighted pixel centres are not the area centroid exactly (the covered part of
        // a rim pixel has its own centroid): about 1e-3 px here.
        let (cu, cv) = (su / a - 10.3, sv / a - 9.71);
        assert!(
            cu.abs() < 3e-3 && cv.abs() < 3e-3,
            "centroid off by ({cu}, {cv})"
        );
    }
}

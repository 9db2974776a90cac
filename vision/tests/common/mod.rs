//! Test-only anti-aliased rasteriser (independent of the datasets renderer): filled ellipses with
//! exact-ish area coverage by 16x16 supersampling of every pixel near the edge.
#![allow(dead_code)]

use image::{GrayImage, Rgb, RgbImage};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// An ellipse: centre (pixel centres at integer coordinates), semi-axes, orientation.
#[derive(Debug, Clone, Copy)]
pub struct Ellipse {
    pub cu: f64,
    pub cv: f64,
    pub a: f64,
    pub b: f64,
    pub theta: f64,
}

impl Ellipse {
    pub fn disc(cu: f64, cv: f64, diameter: f64) -> Self {
        Self {
            cu,
            cv,
            a: diameter / 2.0,
            b: diameter / 2.0,
            theta: 0.0,
        }
    }
    fn inside(&self, u: f64, v: f64) -> bool {
        let (s, c) = self.theta.sin_cos();
        let (du, dv) = (u - self.cu, v - self.cv);
        let x = c * du + s * dv;
        let y = -s * du + c * dv;
        (x / self.a).powi(2) + (y / self.b).powi(2) <= 1.0
    }
    /// Fraction of pixel (x, y) (spanning [x-0.5, x+0.5] x [y-0.5, y+0.5]) inside.
    pub fn coverage(&self, x: u32, y: u32) -> f64 {
        const N: usize = 16;
        let (px, py) = (x as f64, y as f64);
        // Quick accept / reject from the distance to the centre.
        let r = ((px - self.cu).powi(2) + (py - self.cv).powi(2)).sqrt();
        if r > self.a.max(self.b) + 1.0 {
            return 0.0;
        }
        if r + 1.0 < self.a.min(self.b) {
            return 1.0;
        }
        let mut n = 0;
        for i in 0..N {
            for j in 0..N {
                let u = px - 0.5 + (i as f64 + 0.5) / N as f64;
                let v = py - 0.5 + (j as f64 + 0.5) / N as f64;
                if self.inside(u, v) {
                    n += 1;
                }
            }
        }
        n as f64 / (N * N) as f64
    }
    pub fn bbox(&self, w: u32, h: u32) -> (u32, u32, u32, u32) {
        let r = self.a.max(self.b) + 2.0;
        let x0 = (self.cu - r).floor().max(0.0) as u32;
        let y0 = (self.cv - r).floor().max(0.0) as u32;
        let x1 = ((self.cu + r).ceil() as u32).min(w);
        let y1 = ((self.cv + r).ceil() as u32).min(h);
        (x0, y0, x1, y1)
    }
}

fn clamp_u8(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// Grey levels: background `bg`, ellipses at `fg`, Gaussian noise `sigma`.
pub fn render_gray(
    w: u32,
    h: u32,
    bg: f64,
    fg: f64,
    shapes: &[Ellipse],
    sigma: f64,
    rng: &mut ChaCha8Rng,
) -> GrayImage {
    let mut cov = vec![0.0f64; (w * h) as usize];
    for e in shapes {
        let (x0, y0, x1, y1) = e.bbox(w, h);
        for y in y0..y1 {
            for x in x0..x1 {
                let c = &mut cov[(y * w + x) as usize];
                *c = (*c + e.coverage(x, y)).min(1.0);
            }
        }
    }
    let noise = Normal::new(0.0, sigma.max(1e-12)).unwrap();
    GrayImage::from_fn(w, h, |x, y| {
        let c = cov[(y * w + x) as usize];
        let n = if sigma > 0.0 { noise.sample(rng) } else { 0.0 };
        image::Luma([clamp_u8(bg + (fg - bg) * c + n)])
    })
}

/// RGB: background `bg` (optionally textured by `texture` amplitude, smooth sinusoids), ellipses
/// coloured `fg`, Gaussian noise `sigma` per channel.
#[allow(clippy::too_many_arguments)]
pub fn render_rgb(
    w: u32,
    h: u32,
    bg: [f64; 3],
    fg: [f64; 3],
    shapes: &[Ellipse],
    sigma: f64,
    texture: f64,
    rng: &mut ChaCha8Rng,
) -> RgbImage {
    let mut cov = vec![0.0f64; (w * h) as usize];
    for e in shapes {
        let (x0, y0, x1, y1) = e.bbox(w, h);
        for y in y0..y1 {
            for x in x0..x1 {
                let c = &mut cov[(y * w + x) as usize];
                *c = (*c + e.coverage(x, y)).min(1.0);
            }
        }
    }
    let noise = Normal::new(0.0, sigma.max(1e-12)).unwrap();
    let phase: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
    RgbImage::from_fn(w, h, |x, y| {
        let c = cov[(y * w + x) as usize];
        let t = texture
            * ((x as f64 * 0.07 + phase).sin() * (y as f64 * 0.05).cos()
                + 0.5 * (x as f64 * 0.31 + y as f64 * 0.23).sin());
        let mut p = [0u8; 3];
        for k in 0..3 {
            let n = if sigma > 0.0 { noise.sample(rng) } else { 0.0 };
            p[k] = clamp_u8((bg[k] + t) * (1.0 - c) + fg[k] * c + n);
        }
        Rgb(p)
    })
}

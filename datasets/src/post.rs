//! Post-processing of the renderer's 8-bit anti-aliased image: blur, noise, rounding (see the
//! `render` module docs).

use crate::noise::GaussianNoise;
use crate::render::{to_u8, RenderOptions};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Blur, noise and rounding of the 8-bit anti-aliased image (see the module docs).
pub(crate) fn post_process(
    mut pixels: Vec<u8>,
    wu: usize,
    hu: usize,
    opts: &RenderOptions,
) -> Vec<u8> {
    let noise = |sigma: f64| GaussianNoise::new(ChaCha8Rng::seed_from_u64(opts.seed), sigma);
    if opts.blur_sigma_px > 0.0 {
        let mut f: Vec<f32> = pixels.iter().map(|&p| p as f32).collect();
        blur(&mut f, wu, hu, opts.blur_sigma_px);
        if opts.noise_sigma_grey > 0.0 {
            let mut g = noise(opts.noise_sigma_grey);
            for x in f.iter_mut() {
                *x += g.sample();
            }
        }
        pixels = f.into_iter().map(to_u8).collect();
    } else if opts.noise_sigma_grey > 0.0 {
        let mut g = noise(opts.noise_sigma_grey);
        for x in pixels.iter_mut() {
            *x = to_u8(*x as f32 + g.sample());
        }
    }
    pixels
}

/// In-place separable Gaussian blur of an interleaved RGB f32 image, borders replicated.
pub(crate) fn blur(img: &mut [f32], w: usize, h: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as isize;
    let mut k: Vec<f32> = (-radius..=radius)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= sum);
    let mut tmp = vec![0.0f32; img.len()];
    let clampi = |x: isize, n: usize| x.clamp(0, n as isize - 1) as usize;
    for v in 0..h {
        for u in 0..w {
            let mut acc = [0.0f32; 3];
            for (t, &kt) in k.iter().enumerate() {
                let uu = clampi(u as isize + t as isize - radius, w);
                let j = 3 * (v * w + uu);
                for c in 0..3 {
                    acc[c] += kt * img[j + c];
                }
            }
            tmp[3 * (v * w + u)..3 * (v * w + u) + 3].copy_from_slice(&acc);
        }
    }
    for v in 0..h {
        for u in 0..w {
            let mut acc = [0.0f32; 3];
            for (t, &kt) in k.iter().enumerate() {
                let vv = clampi(v as isize + t as isize - radius, h);
                let j = 3 * (vv * w + u);
                for c in 0..3 {
                    acc[c] += kt * tmp[j + c];
                }
            }
            img[3 * (v * w + u)..3 * (v * w + u) + 3].copy_from_slice(&acc);
        }
    }
}

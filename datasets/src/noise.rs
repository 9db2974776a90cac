//! Fast deterministic Gaussian pixel noise.
//!
//! Each 64-bit output of `ChaCha8Rng` gives four 16-bit indices `k` (least significant first),
//! and each index gives the standard-normal quantile `Φ⁻¹((k + ½) / 2¹⁶)` from a precomputed
//! table: a Gaussian sampled by inversion on 65536 equiprobable quantiles. The tails are cut at
//! ±4.17 σ (the extreme quantiles), which 8-bit image noise never notices; the table's variance
//! is within 0.1 % of 1. Four samples per generator word make this several times cheaper than a
//! ziggurat draw per sample.

use rand::RngCore;
use rand_chacha::ChaCha8Rng;
use std::sync::OnceLock;

/// Number of quantiles in the table.
const QUANTILES: usize = 1 << 16;

/// The quantile table, built once per process.
fn table() -> &'static [f32] {
    static TABLE: OnceLock<Vec<f32>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..QUANTILES)
            .map(|k| inverse_normal_cdf((k as f64 + 0.5) / QUANTILES as f64) as f32)
            .collect()
    })
}

/// Standard-normal quantile `Φ⁻¹(p)`, `0 < p < 1`: Acklam's rational approximation (relative
/// error below 1.2e-9) polished by one Halley step with `Φ` from [`normal_cdf`].
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239e0,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838e0,
        -2.549732539343734e0,
        4.374664141464968e0,
        2.938163982698783e0,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996e0,
        3.754408661907416e0,
    ];
    let p_low = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < p_low {
        tail((-2.0 * p.ln()).sqrt())
    } else if p <= 1.0 - p_low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    };
    // One Halley step.
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (0.5 * x * x).exp();
    x - u / (1.0 + 0.5 * x * u)
}

/// Standard-normal CDF `Φ(x)` by the complementary error function (W. J. Cody's rational
/// Chebyshev form as in Numerical Recipes' `erfcc`, fractional error below 1.2e-7, enough for one
/// Halley correction of a 1e-9 quantile).
fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.26551223
            + t * (1.00002368
                + t * (0.37409196
                    + t * (0.09678418
                        + t * (-0.18628806
                            + t * (0.27886807
                                + t * (-1.13520398
                                    + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277)))))))))
            .exp();
    if x >= 0.0 {
        1.0 - 0.5 * r
    } else {
        0.5 * r
    }
}

/// A stream of `N(0, sigma²)` samples (see the module docs).
pub(crate) struct GaussianNoise<'a> {
    rng: ChaCha8Rng,
    table: &'a [f32],
    sigma: f32,
    word: u64,
    left: u32,
}

impl GaussianNoise<'static> {
    /// Samples of standard deviation `sigma` from `rng`.
    pub(crate) fn new(rng: ChaCha8Rng, sigma: f64) -> Self {
        GaussianNoise {
            rng,
            table: table(),
            sigma: sigma as f32,
            word: 0,
            left: 0,
        }
    }
}

impl GaussianNoise<'_> {
    /// The next sample.
    #[inline]
    pub(crate) fn sample(&mut self) -> f32 {
        if self.left == 0 {
            self.word = self.rng.next_u64();
            self.left = 4;
        }
        let k = (self.word & 0xffff) as usize;
        self.word >>= 16;
        self.left -= 1;
        self.sigma * self.table[k]
    }
}

impl GaussianNoise<'_> {
    /// `out[k] = round(src[k] + sample)` for the next `src.len()` samples, rounding by `round`:
    /// the values of [`GaussianNoise::sample`] one by one, four per generator word taken at once.
    #[inline]
    pub(crate) fn add_rounded<T: Copy + Into<f32>>(
        &mut self,
        src: &[T],
        out: &mut [u8],
        round: impl Fn(f32) -> u8,
    ) {
        let mut k = 0;
        // Finish the current word one sample at a time.
        while self.left > 0 && k < src.len().min(out.len()) {
            out[k] = round(src[k].into() + self.sample());
            k += 1;
        }
        let n = src.len().min(out.len());
        let sigma = self.sigma;
        // A 16-bit index into the table of 2¹⁶ entries: no bounds check in the loop.
        let table: &[f32; QUANTILES] = self.table.try_into().expect("the quantile table");
        let whole = (n - k) / 4 * 4;
        for (s, o) in src[k..k + whole]
            .chunks_exact(4)
            .zip(out[k..k + whole].chunks_exact_mut(4))
        {
            let word = self.rng.next_u64();
            for j in 0..4 {
                let q = (word >> (16 * j)) as u16 as usize;
                o[j] = round(s[j].into() + sigma * table[q]);
            }
        }
        k += whole;
        while k < n {
            out[k] = round(src[k].into() + self.sample());
            k += 1;
        }
    }
}

/// Marks a quantile whose rounded sum is computed in floating point (see [`RoundedSteps`]).
const NEAR_TIE: i16 = i16::MIN;

/// For 8-bit sources and the renderer's rounding `to_u8(c) = (clamp(c, 0, 255) + ½) as u8`:
/// per quantile `q`, with `n_q = σ · table[q]` (the f32 sample [`GaussianNoise::sample`] gives),
/// the integer step `k_q = ⌊n_q + ½⌋` (clamped to ±256), so that
/// `to_u8(s + n_q) = clamp(s + k_q, 0, 255)` for every grey level `s`; or [`NEAR_TIE`] when
/// `n_q + ½` is within 2⁻¹⁰ of an integer, and the sum is then computed as the reference does.
///
/// Why: for `-1 < s + n_q < 256` the two f32 roundings (`s + n_q`, then `+ ½` after the clamp)
/// move the value by at most 2⁻¹⁶ in all (half an ulp below 256, twice), far less than its
/// distance (> 2⁻¹⁰) to the integers, so the truncation gives `⌊s + n_q + ½⌋ = s + k_q`, and the
/// clamps agree at both ends (`s + n_q < 0` gives 0 and `s + k_q <= 0`; `s + n_q > 255` gives
/// 255 and `s + k_q >= 255`); beyond that range both are 0 or 255 (f32 rounding is monotonic
/// and -1, 256 are representable). Clamping `k_q` to ±256 changes no `clamp(s + k_q, 0, 255)`.
pub(crate) struct RoundedSteps {
    sigma: f32,
    steps: Box<[i16; QUANTILES]>,
}

impl RoundedSteps {
    fn build(sigma: f32) -> RoundedSteps {
        let table = table();
        let mut steps = Box::new([0i16; QUANTILES]);
        for (k, &t) in steps.iter_mut().zip(table) {
            // Exact in f64: an f32 plus ½.
            let x = f64::from(sigma * t) + 0.5;
            let f = x.floor();
            *k = if x - f < 1.0 / 1024.0 || f + 1.0 - x < 1.0 / 1024.0 {
                NEAR_TIE
            } else {
                f.clamp(-256.0, 256.0) as i16
            };
        }
        RoundedSteps { sigma, steps }
    }

    /// The steps of `sigma` (as f32), cached for the last sigma asked.
    pub(crate) fn of(sigma: f64) -> std::sync::Arc<RoundedSteps> {
        static LAST: std::sync::Mutex<Option<std::sync::Arc<RoundedSteps>>> =
            std::sync::Mutex::new(None);
        let sigma = sigma as f32;
        let mut last = LAST.lock().unwrap_or_else(|e| e.into_inner());
        match &*last {
            Some(r) if r.sigma.to_bits() == sigma.to_bits() => r.clone(),
            _ => {
                let r = std::sync::Arc::new(RoundedSteps::build(sigma));
                *last = Some(r.clone());
                r
            }
        }
    }
}

impl GaussianNoise<'_> {
    /// [`GaussianNoise::add_rounded`] of 8-bit pixels in place (`px` is the source and the
    /// output) with the renderer's `to_u8` rounding, bit for bit, from the integer steps of
    /// `steps` (built for this stream's sigma).
    pub(crate) fn add_rounded_u8(
        &mut self,
        px: &mut [u8],
        steps: &RoundedSteps,
        to_u8: impl Fn(f32) -> u8,
    ) {
        assert_eq!(steps.sigma.to_bits(), self.sigma.to_bits());
        let n = px.len();
        let mut k = 0;
        while self.left > 0 && k < n {
            px[k] = to_u8(px[k] as f32 + self.sample());
            k += 1;
        }
        let (sigma, table, steps) = (self.sigma, table(), &*steps.steps);
        let table: &[f32; QUANTILES] = table.try_into().expect("the quantile table");
        let whole = (n - k) / 4 * 4;
        for p in px[k..k + whole].chunks_exact_mut(4) {
            let word = self.rng.next_u64();
            for (j, p) in p.iter_mut().enumerate() {
                let q = (word >> (16 * j)) as u16 as usize;
                let step = steps[q];
                *p = if step == NEAR_TIE {
                    to_u8(*p as f32 + sigma * table[q])
                } else {
                    (i32::from(*p) + i32::from(step)).clamp(0, 255) as u8
                };
            }
        }
        k += whole;
        while k < n {
            px[k] = to_u8(px[k] as f32 + self.sample());
            k += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The integer steps give the rounded float sum of every grey level and quantile, for
    /// sigmas small, odd and large (some quantiles saturate), and `add_rounded_u8` equals
    /// `add_rounded` sample by sample at every start offset within a word.
    #[test]
    fn rounded_steps_are_the_float_sums() {
        let to_u8 = |c: f32| (c.clamp(0.0, 255.0) + 0.5) as u8;
        let t = table();
        let mut near_ties = 0;
        for sigma in [1.0f64, 0.37, 2.5, 13.0, 150.0] {
            let r = RoundedSteps::build(sigma as f32);
            for (q, (&tq, &step)) in t.iter().zip(r.steps.iter()).enumerate() {
                let n = sigma as f32 * tq;
                near_ties += usize::from(step == NEAR_TIE);
                if step == NEAR_TIE {
                    continue;
                }
                for s in 0..=255u8 {
                    let want = to_u8(s as f32 + n);
                    let got = (i32::from(s) + i32::from(step)).clamp(0, 255) as u8;
                    assert_eq!(got, want, "sigma {sigma} q {q} s {s}");
                }
            }
        }
        assert!(near_ties < 5 * QUANTILES / 100);
        let src: Vec<u8> = (0..203).map(|k| (k * 37 % 256) as u8).collect();
        let steps = RoundedSteps::of(3.0);
        for skip in 0..6 {
            for len in [0, 1, 5, 64, 203] {
                let mut a = GaussianNoise::new(ChaCha8Rng::seed_from_u64(4), 3.0);
                let mut b = GaussianNoise::new(ChaCha8Rng::seed_from_u64(4), 3.0);
                for _ in 0..skip {
                    a.sample();
                    b.sample();
                }
                let (mut got, mut want) = (src[..len].to_vec(), vec![0u8; len]);
                a.add_rounded_u8(&mut got, &steps, to_u8);
                b.add_rounded(&src[..len], &mut want, to_u8);
                assert_eq!(got, want, "skip {skip} len {len}");
                assert_eq!(a.sample(), b.sample(), "skip {skip} len {len}: stream");
            }
        }
    }

    #[test]
    fn quantiles_are_accurate_and_symmetric() {
        // Known quantiles.
        for (p, x) in [
            (0.5, 0.0),
            (0.975, 1.959963984540054),
            (0.841344746068543, 1.0),
            (1e-5, -4.264890793922825),
        ] {
            let got = inverse_normal_cdf(p);
            assert!((got - x).abs() < 1e-6, "p {p}: {got} vs {x}");
        }
        let t = table();
        for k in 0..QUANTILES / 2 {
            assert!((t[k] + t[QUANTILES - 1 - k]).abs() < 1e-5, "k {k}");
            assert!(t[k] < t[k + 1]);
        }
        let var = t.iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / QUANTILES as f64;
        assert!((var - 1.0).abs() < 1e-3, "table variance {var}");
    }

    /// `add_rounded` gives the values of `sample` one by one, from any position in a word.
    #[test]
    fn add_rounded_is_sample_by_sample() {
        let src: Vec<f32> = (0..23).map(|k| 10.0 + 9.7 * k as f32).collect();
        let round = |x: f32| (x.clamp(0.0, 255.0) + 0.5) as u8;
        for skip in 0..6 {
            for len in 0..src.len() {
                let mut a = GaussianNoise::new(ChaCha8Rng::seed_from_u64(9), 3.0);
                let mut b = GaussianNoise::new(ChaCha8Rng::seed_from_u64(9), 3.0);
                for _ in 0..skip {
                    a.sample();
                    b.sample();
                }
                let mut got = vec![0u8; len];
                a.add_rounded(&src[..len], &mut got, round);
                let want: Vec<u8> = src[..len].iter().map(|&x| round(x + b.sample())).collect();
                assert_eq!(got, want, "skip {skip} len {len}");
                assert_eq!(
                    a.sample(),
                    b.sample(),
                    "skip {skip} len {len}: stream position"
                );
            }
        }
    }

    #[test]
    fn samples_have_the_asked_moments_and_are_reproducible() {
        let draw = |seed| {
            let mut g = GaussianNoise::new(ChaCha8Rng::seed_from_u64(seed), 2.5);
            (0..200_000).map(|_| g.sample() as f64).collect::<Vec<_>>()
        };
        let a = draw(3);
        assert_eq!(a, draw(3));
        assert_ne!(a, draw(4));
        let n = a.len() as f64;
        let mean = a.iter().sum::<f64>() / n;
        let sd = (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(
            mean.abs() < 0.03 && (sd - 2.5).abs() < 0.03,
            "mean {mean} sd {sd}"
        );
        let beyond_2sd = a.iter().filter(|x| x.abs() > 5.0).count() as f64 / n;
        assert!((beyond_2sd - 0.0455).abs() < 0.003, "{beyond_2sd}");
    }
}

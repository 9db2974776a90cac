//! Oriented step-edge masks and the search of one moving-edge site along its normal.

use image::GrayImage;
use vservo_calib::ImagePoint;

use super::params::MeParams;

/// Number of distinct oriented masks: one per degree of the normal's angle in `[0°, 180°)`; the
/// angles in `[180°, 360°)` use the same masks with the opposite sign.
pub const ME_MASK_COUNT: usize = 180;

/// The bank of oriented step-edge masks (`mask_size × mask_size`, one per degree).
///
/// The mask of the normal angle `α` (quantised to the degree) lives on its own square grid of
/// `mask_size × mask_size` cells rotated by `α`: cell `(i, j)` sits at
/// `(i - h) n + (j - h) t` from the centre (`h = mask_size / 2`, `n = (cos α, sin α)` the normal,
/// `t` the tangent) and is read from the image by bilinear interpolation. Its weight is
/// `clamp(2 (i - h), -1, 1)`: +1 on the `+normal` side, -1 on the other, 0 on the centre row
/// (a linear ramp over the centre cells); weights are divided by the sum of the positive
/// weights, so the response to an ideal step of height `h` grey levels through the centre is
/// `h` (grey levels, brighter on the `+normal` side = positive). The masks of `α` and `α + 180°`
/// are each other's negatives.
///
/// Because the weight only depends on the across-edge row `i`, the candidates of one site
/// search (every pixel along the normal) share their rows: [`search_site`] samples the strip
/// once, sums each row along the tangent, and correlates that profile with the weights. This
/// is exactly the per-candidate mask response, at a fraction of the cost (measured in
/// `vision/benches/me_lines.rs`).
///
/// Earlier versions laid the masks on the image's own pixel grid (weights from the projected
/// distance of each axis-aligned cell); the rotated grid gives the same response on an
/// axis-aligned edge and a more isotropic one on oblique edges.
#[derive(Debug, Clone)]
pub struct EdgeMasks {
    size: usize,
    /// Across-edge weights `w_i / Σ positive`, divided by `size` (the row sum is a sum).
    row_weights: Vec<f32>,
    /// `(cos α, sin α)` of every degree in `[0°, 360°)`.
    directions: Vec<(f64, f64)>,
}

impl EdgeMasks {
    /// The masks for an odd `size` (validated by [`MeParams::validate`]).
    pub fn new(size: u32) -> Self {
        let size = size as usize;
        let h = (size / 2) as f64;
        let raw: Vec<f64> = (0..size)
            .map(|i| (2.0 * (i as f64 - h)).clamp(-1.0, 1.0))
            .collect();
        let pos: f64 = size as f64 * raw.iter().filter(|w| **w > 0.0).sum::<f64>();
        let row_weights = raw.iter().map(|w| (w / pos) as f32).collect();
        let directions = (0..2 * ME_MASK_COUNT)
            .map(|deg| {
                let (s, c) = (deg as f64).to_radians().sin_cos();
                (c, s)
            })
            .collect();
        EdgeMasks {
            size,
            row_weights,
            directions,
        }
    }

    /// Side of the masks, pixels.
    pub fn size(&self) -> usize {
        self.size
    }

    /// The normal `(cos α, sin α)` of the mask used for `angle_rad` (nearest degree).
    pub fn quantised_normal(&self, angle_rad: f64) -> (f64, f64) {
        let deg = angle_rad.to_degrees().round().rem_euclid(360.0) as usize % 360;
        self.directions[deg]
    }

    /// Line sums along the tangent of `rows` consecutive across-edge rows of the rotated grid,
    /// the first row at `first` rows (along `n`) from `(u, v)`: `out[r]` is `None` when a cell of
    /// row `r` falls outside the image.
    fn row_sums(
        &self,
        image: &GrayImage,
        n: (f64, f64),
        p: (f64, f64),
        first: i64,
        out: &mut [f32],
    ) {
        // The usual mask sizes with the cell count known at compile time (unrolled loops).
        match self.size {
            3 => self.row_sums_n::<3>(image, n, p, first, out),
            5 => self.row_sums_n::<5>(image, n, p, first, out),
            7 => self.row_sums_n::<7>(image, n, p, first, out),
            _ => self.row_sums_n::<0>(image, n, p, first, out),
        }
    }

    /// [`EdgeMasks::row_sums`] with `N` cells per row (`N = 0`: `self.size`, at run time).
    fn row_sums_n<const N: usize>(
        &self,
        image: &GrayImage,
        (c, s): (f64, f64),
        (u, v): (f64, f64),
        first: i64,
        out: &mut [f32],
    ) {
        let cells = if N > 0 { N } else { self.size };
        let h = (cells / 2) as f64;
        let (w, ht) = image.dimensions();
        let (wmax, hmax) = (f64::from(w) - 1.0, f64::from(ht) - 1.0);
        let stride = w as usize;
        let data = image.as_raw();
        // Cells are read by bilinear interpolation in fixed point, positions in 1/1024 px
        // (interpolation error below 0.1 grey level on the steepest 8-bit edge).
        const BITS: u32 = 10;
        const ONE: i64 = 1 << BITS;
        let fix = |x: f64| round_half_away(x * ONE as f64);
        let (step_u, step_v) = (fix(-s), fix(c));
        // One sample is at most 255 · 2^20 < 2^28 and a row sums at most 15 of them (< 2^32):
        // u32 holds the exact integer sum. The bilinear weights in the lerp form
        // `(a << 10) + (b - a) f` (the same integer as `a (1024 - f) + b f`, fewer products).
        let sample = |pu: i64, pv: i64| -> u32 {
            let (u0, v0) = ((pu >> BITS) as usize, (pv >> BITS) as usize);
            let (fu, fv) = ((pu & (ONE - 1)) as i32, (pv & (ONE - 1)) as i32);
            let i0 = v0 * stride + u0;
            // One bounds check for the four pixels.
            let Some(q) = data.get(i0..i0 + stride + 2) else {
                return 0;
            };
            let (p00, p10) = (i32::from(q[0]), i32::from(q[1]));
            let (p01, p11) = (i32::from(q[stride]), i32::from(q[stride + 1]));
            let top = (p00 << BITS) + (p10 - p00) * fu;
            let bottom = (p01 << BITS) + (p11 - p01) * fu;
            ((top << BITS) + (bottom - top) * fv) as u32
        };
        let scale = 1.0 / (ONE * ONE) as f32;
        // The strip is a rotated rectangle: when its four corners are inside the image (with a
        // margin for the fixed-point rounding), every cell is (convexity), and no cell needs a
        // test.
        let margin = 0.01;
        let (a0, a1) = (first as f64, (first + out.len() as i64 - 1) as f64);
        let all_inside = [(a0, -h), (a0, h), (a1, -h), (a1, h)]
            .iter()
            .all(|&(a, b)| {
                let (pu, pv) = (u + a * c - b * s, v + a * s + b * c);
                pu >= margin && pv >= margin && pu < wmax - margin && pv < hmax - margin
            });
        for (r, slot) in out.iter_mut().enumerate() {
            let a = (first + r as i64) as f64;
            // First cell of the row, then steps along the tangent t = (-sin α, cos α).
            let (pu, pv) = (u + a * c + h * s, v + a * s - h * c);
            let ok = all_inside
                || (0..cells).all(|j| {
                    let b = j as f64;
                    let (qu, qv) = (pu - b * s, pv + b * c);
                    qu >= margin && qv >= margin && qu < wmax - margin && qv < hmax - margin
                });
            let mut acc = 0u32;
            if ok {
                let (mut qu, mut qv) = (fix(pu), fix(pv));
                for _ in 0..cells {
                    acc += sample(qu, qv);
                    qu += step_u;
                    qv += step_v;
                }
            }
            *slot = if ok { acc as f32 * scale } else { f32::NAN };
        }
    }

    /// Responses of the mask of `angle_rad` centred at `(u, v) + k n` for every `k` in
    /// `-range..=range` (`n` the quantised normal), into `out[k + range]`; NaN where the mask
    /// does not fit in the image. Returns `n`.
    pub(crate) fn responses_along_normal(
        &self,
        image: &GrayImage,
        angle_rad: f64,
        (u, v): (f64, f64),
        range: i64,
        out: &mut [f64],
    ) -> (f64, f64) {
        let n = self.quantised_normal(angle_rad);
        let h = (self.size / 2) as i64;
        let candidates = (2 * range + 1) as usize;
        let rows = candidates + self.size - 1;
        let (mut stack, mut heap) = ([f32::NAN; SCRATCH], Vec::new());
        let sums = scratch(&mut stack, &mut heap, rows, f32::NAN);
        self.row_sums(image, n, (u, v), -range - h, sums);
        match self.size {
            5 => correlate::<5>(&self.row_weights, sums, &mut out[..candidates]),
            _ => correlate::<0>(&self.row_weights, sums, &mut out[..candidates]),
        }
        n
    }

    /// Response of the mask of `angle_rad` centred at the sub-pixel point `(u, v)` (bilinear
    /// interpolation of the image), grey levels; `None` when the mask does not fit in the image.
    pub fn response(&self, image: &GrayImage, angle_rad: f64, u: f64, v: f64) -> Option<f64> {
        let mut out = [f64::NAN];
        self.responses_along_normal(image, angle_rad, (u, v), 0, &mut out);
        out[0].is_finite().then_some(out[0])
    }
}

/// `x.round() as i64` (half away from zero) without the libm call `f64::round` compiles to on
/// baseline x86-64: the integer part by truncation, then the exact fractional part (`x - i`
/// is exact for |x| < 2^52). Same result as `x.round() as i64` for every finite |x| < 2^52.
fn round_half_away(x: f64) -> i64 {
    let i = x as i64;
    let f = x - i as f64;
    if f >= 0.5 {
        i + 1
    } else if f <= -0.5 {
        i - 1
    } else {
        i
    }
}

/// `out[k] = Σ_i weights[i] sums[k + i]` (in `f32`, summed in order; a NaN row makes the
/// response NaN), `N` weights (`N = 0`: `weights.len()`, at run time).
fn correlate<const N: usize>(weights: &[f32], sums: &[f32], out: &mut [f64]) {
    let size = if N > 0 { N } else { weights.len() };
    let weights = &weights[..size];
    for (k, slot) in out.iter_mut().enumerate() {
        let acc: f32 = weights
            .iter()
            .zip(&sums[k..k + size])
            .map(|(w, p)| w * p)
            .sum();
        *slot = f64::from(acc);
    }
}

/// Stack scratch length of a site search (candidates, rows); longer searches use the heap.
const SCRATCH: usize = 64;

/// `len` cells of `stack` when they fit, else of `heap`, all set to `fill`.
fn scratch<'a, T: Copy>(
    stack: &'a mut [T; SCRATCH],
    heap: &'a mut Vec<T>,
    len: usize,
    fill: T,
) -> &'a mut [T] {
    if len <= SCRATCH {
        &mut stack[..len]
    } else {
        heap.resize(len, fill);
        heap
    }
}

/// One moving-edge site: a point on the edge and its last mask response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeSite {
    /// Where the edge was found, pixels (sub-pixel along the normal).
    pub position: ImagePoint,
    /// Signed response at that point in the last frame, grey levels (see [`EdgeMasks`]).
    pub response_grey: f64,
}

/// What a site search compares candidates with.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Reference {
    /// Contrast test against this previous (signed) response.
    Previous(f64),
    /// No previous response: the strongest candidate of this sign (+1 / -1), or of any sign (0).
    Strongest(f64),
}

/// Search the edge along the normal (angle `normal_rad`, quantised to the degree of its mask) of
/// `from`, at integer offsets in
/// `-range..=range`: candidates whose |response| reaches the threshold and (with a previous
/// response) whose ratio to it lies in `(1 - mu1, 1 + mu2)`; the ratio closest to 1 wins (ties:
/// nearest offset). The winner is then moved to the local maximum of |response| and refined to
/// sub-pixel by the equiangular (V-shaped) fit through it and its two neighbours.
pub(crate) fn search_site(
    image: &GrayImage,
    masks: &EdgeMasks,
    params: &MeParams,
    from: &ImagePoint,
    normal_rad: f64,
    reference: Reference,
) -> Option<MeSite> {
    let range = params.range_px as i64;
    let n = (2 * range + 1) as usize;
    let (mut stack, mut heap) = ([f64::NAN; SCRATCH], Vec::new());
    let resp = scratch(&mut stack, &mut heap, n, f64::NAN);
    let (c, s) =
        masks.responses_along_normal(image, normal_rad, (from.u_px, from.v_px), range, resp);
    let resp = &*resp;
    let mut best: Option<(usize, f64)> = None;
    for (idx, &r) in resp.iter().enumerate() {
        if !(r.abs() >= params.threshold_grey) {
            continue;
        }
        let score = match reference {
            Reference::Previous(prev) => {
                let ratio = r / prev;
                if !(ratio > 1.0 - params.mu1 && ratio < 1.0 + params.mu2) {
                    continue;
                }
                (1.0 - ratio).abs()
            }
            Reference::Strongest(sign) => {
                if sign * r < 0.0 {
                    continue;
                }
                -r.abs()
            }
        };
        let dist = (idx as i64 - range).abs();
        let better = match best {
            None => true,
            Some((bi, bs)) => score < bs || (score == bs && dist < (bi as i64 - range).abs()),
        };
        if better {
            best = Some((idx, score));
        }
    }
    let (mut k, _) = best?;
    let sign = resp[k].signum();
    // Hill-climb to the local maximum of the signed response.
    loop {
        let here = sign * resp[k];
        let left = if k > 0 { sign * resp[k - 1] } else { f64::NAN };
        let right = resp.get(k + 1).map_or(f64::NAN, |r| sign * r);
        if left > here && !(right > left) {
            k -= 1;
        } else if right > here {
            k += 1;
        } else {
            break;
        }
    }
    let peak = resp[k];
    let mut delta = 0.0;
    if k > 0 && k + 1 < n {
        let (l, m, r) = (sign * resp[k - 1], sign * peak, sign * resp[k + 1]);
        if l.is_finite() && r.is_finite() {
            let lowest = l.min(r);
            let denom = m - lowest;
            if denom > 1e-9 {
                delta = (0.5 * (r - l) / denom).clamp(-0.5, 0.5);
            }
        }
    }
    let off = (k as i64 - range) as f64 + delta;
    Some(MeSite {
        position: ImagePoint::new(from.u_px + off * c, from.v_px + off * s),
        response_grey: peak,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    /// A vertical step at u = edge_u (bright on the right), with a one-pixel linear ramp.
    fn step(edge_u: f64) -> GrayImage {
        GrayImage::from_fn(60, 40, |x, _| {
            let cover = (x as f64 + 0.5 - edge_u).clamp(0.0, 1.0);
            Luma([(50.0 + 100.0 * cover).round() as u8])
        })
    }

    /// The rounding of the fixed-point positions is `f64::round` exactly: ties, values next to
    /// ties, negatives, seeded random positions in 1/1024 px.
    #[test]
    fn round_half_away_is_f64_round() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut xs = vec![0.0, -0.0, 0.5, -0.5, 1.5, -2.5, 1e15 + 0.5];
        for k in -2000..2000 {
            let t = k as f64 + 0.5;
            xs.extend([t, t.next_up(), t.next_down()]);
        }
        xs.extend((0..100_000).map(|_| rng.gen_range(-4.0e6..4.0e6)));
        for x in xs {
            assert_eq!(round_half_away(x), x.round() as i64, "{x:e}");
        }
    }

    #[test]
    fn response_is_the_step_height_in_grey_levels() {
        let masks = EdgeMasks::new(5);
        let img = step(30.5);
        let r = masks.response(&img, 0.0, 30.5, 20.0).unwrap();
        assert!((r - 100.0).abs() < 2.0, "{r}");
        let r180 = masks
            .response(&img, std::f64::consts::PI, 30.5, 20.0)
            .unwrap();
        assert!((r + r180).abs() < 1e-3);
        assert!(masks.response(&img, 0.0, 1.0, 20.0).is_none());
    }

    /// The shared-row computation of [`EdgeMasks::responses_along_normal`] against a direct
    /// evaluation of each candidate's rotated 2-D mask, cell by cell, on an oblique textured
    /// image.
    #[test]
    fn profile_responses_equal_the_direct_mask_responses() {
        let img = GrayImage::from_fn(80, 70, |x, y| {
            let (x, y) = (x as f64, y as f64);
            let edge = if 0.8 * x + 0.6 * y > 45.0 {
                170.0
            } else {
                40.0
            };
            Luma([(edge + 20.0 * (0.3 * x).sin() * (0.2 * y).cos()).round() as u8])
        });
        let bilinear = |u: f64, v: f64| {
            let (u0, v0) = (u.floor(), v.floor());
            let (fu, fv) = (u - u0, v - v0);
            let p = |du: u32, dv: u32| f64::from(img.get_pixel(u0 as u32 + du, v0 as u32 + dv)[0]);
            (1.0 - fu) * (1.0 - fv) * p(0, 0)
                + fu * (1.0 - fv) * p(1, 0)
                + (1.0 - fu) * fv * p(0, 1)
                + fu * fv * p(1, 1)
        };
        for size in [3u32, 5, 7] {
            let masks = EdgeMasks::new(size);
            let h = (size / 2) as f64;
            for angle_deg in [0.0f64, 36.9, 90.0, 143.0, 216.9, 300.4] {
                let angle = angle_deg.to_radians();
                let (c, s) = masks.quantised_normal(angle);
                let (ac, as_) = (
                    angle_deg.round().to_radians().cos(),
                    angle_deg.round().to_radians().sin(),
                );
                assert!((c - ac).abs() < 1e-12 && (s - as_).abs() < 1e-12);
                let mut out = [f64::NAN; 21];
                masks.responses_along_normal(&img, angle, (40.3, 33.7), 10, &mut out);
                for (idx, got) in out.iter().enumerate() {
                    let k = idx as f64 - 10.0;
                    let (cu, cv) = (40.3 + k * c, 33.7 + k * s);
                    let (mut acc, mut pos) = (0.0, 0.0);
                    for i in 0..size {
                        for j in 0..size {
                            let (a, b) = (i as f64 - h, j as f64 - h);
                            let w = (2.0 * a).clamp(-1.0, 1.0);
                            if w > 0.0 {
                                pos += w;
                            }
                            acc += w * bilinear(cu + a * c - b * s, cv + a * s + b * c);
                        }
                    }
                    let want = acc / pos;
                    assert!(got.is_finite(), "inside the image");
                    // Fixed-point positions (1/1024 px): within 0.05 grey level.
                    assert!(
                        (got - want).abs() < 0.05,
                        "size {size} angle {angle_deg} k {k}: {got} vs {want}"
                    );
                }
            }
        }
    }

    /// The unrolled row sums and correlation (mask sizes 3, 5, 7) give the same bits as the
    /// run-time loops every other size uses.
    #[test]
    fn unrolled_sizes_equal_the_generic_loops() {
        let img = GrayImage::from_fn(90, 80, |x, y| {
            let (x, y) = (x as f64, y as f64);
            Luma([(100.0 + 60.0 * (0.21 * x + 0.13 * y).sin() + 0.4 * x) as u8])
        });
        for size in [3u32, 5, 7] {
            let masks = EdgeMasks::new(size);
            for angle_deg in [0.0f64, 17.0, 90.0, 143.0, 251.0] {
                let n = masks.quantised_normal(angle_deg.to_radians());
                // Near the border too (rows partly outside: NaN).
                for p in [(45.3, 38.6), (3.2, 40.1), (80.7, 77.9)] {
                    let (mut a, mut b) = ([0.0f32; 31], [0.0f32; 31]);
                    match size {
                        3 => masks.row_sums_n::<3>(&img, n, p, -15, &mut a),
                        5 => masks.row_sums_n::<5>(&img, n, p, -15, &mut a),
                        _ => masks.row_sums_n::<7>(&img, n, p, -15, &mut a),
                    }
                    masks.row_sums_n::<0>(&img, n, p, -15, &mut b);
                    assert_eq!(
                        a.map(f32::to_bits),
                        b.map(f32::to_bits),
                        "{size} {angle_deg}"
                    );
                    let k = 31 - size as usize + 1;
                    let (mut ra, mut rb) = (vec![0.0; k], vec![0.0; k]);
                    correlate::<0>(&masks.row_weights, &a, &mut rb);
                    if size == 5 {
                        correlate::<5>(&masks.row_weights, &a, &mut ra);
                        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&ra), bits(&rb));
                    }
                }
            }
        }
    }

    #[test]
    fn search_finds_the_edge_to_a_tenth_of_a_pixel() {
        let masks = EdgeMasks::new(5);
        let params = MeParams::default();
        for edge in [28.0, 28.3, 28.5, 28.8] {
            let img = step(edge);
            let site = search_site(
                &img,
                &masks,
                &params,
                &ImagePoint::new(25.0, 20.0),
                0.0,
                Reference::Strongest(0.0),
            )
            .unwrap();
            // Pixel x covers [x - 0.5, x + 0.5]: the step is at u = edge exactly.
            let truth = edge;
            assert!((site.position.u_px - truth).abs() < 0.1, "{edge}: {site:?}");
            assert!((site.position.v_px - 20.0).abs() < 1e-12);
            // The contrast test rejects a previous response of the opposite sign.
            let none = search_site(
                &img,
                &masks,
                &params,
                &ImagePoint::new(25.0, 20.0),
                0.0,
                Reference::Previous(-site.response_grey),
            );
            assert!(none.is_none());
        }
        let flat = GrayImage::from_pixel(60, 40, Luma([90]));
        let p = ImagePoint::new(25.0, 20.0);
        assert!(search_site(&flat, &masks, &params, &p, 0.0, Reference::Strongest(0.0)).is_none());
    }
}

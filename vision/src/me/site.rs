//! Oriented step-edge masks and the search of one moving-edge site along its normal.

use image::GrayImage;
use vservo_calib::ImagePoint;

use super::params::MeParams;

/// Number of oriented masks: one per degree of the normal's angle in `[0°, 180°)`; the angles
/// in `[180°, 360°)` use the same masks with the opposite sign.
pub const ME_MASK_COUNT: usize = 180;

/// The bank of oriented step-edge masks (`mask_size × mask_size`, one per degree).
///
/// The weight of the cell at offset `(du, dv)` from the centre is `clamp(2 x, -1, 1)` with
/// `x = du cos α + dv sin α` its signed distance to the edge through the centre (α = the angle
/// of the normal): +1 on the `+normal` side, -1 on the other, a linear ramp over the centre
/// cells. Weights are divided by the sum of the positive weights, so the response to an ideal
/// step of height `h` grey levels through the centre is `h` (grey levels, brighter on the
/// `+normal` side = positive).
#[derive(Debug, Clone)]
pub struct EdgeMasks {
    size: usize,
    /// `ME_MASK_COUNT × size²` weights, row-major per mask.
    weights: Vec<f32>,
}

impl EdgeMasks {
    /// The masks for an odd `size` (validated by [`MeParams::validate`]).
    pub fn new(size: u32) -> Self {
        let size = size as usize;
        let h = (size / 2) as f64;
        let mut weights = Vec::with_capacity(ME_MASK_COUNT * size * size);
        for k in 0..ME_MASK_COUNT {
            let (s, c) = (k as f64).to_radians().sin_cos();
            let mask: Vec<f64> = (0..size * size)
                .map(|i| {
                    let (dv, du) = ((i / size) as f64 - h, (i % size) as f64 - h);
                    (2.0 * (du * c + dv * s)).clamp(-1.0, 1.0)
                })
                .collect();
            let pos: f64 = mask.iter().filter(|w| **w > 0.0).sum();
            weights.extend(mask.iter().map(|w| (w / pos) as f32));
        }
        EdgeMasks { size, weights }
    }

    /// Side of the masks, pixels.
    pub fn size(&self) -> usize {
        self.size
    }

    /// The mask for a normal at `angle_rad` (nearest degree) and its sign.
    fn mask_for(&self, angle_rad: f64) -> (&[f32], f32) {
        let deg = angle_rad.to_degrees().round().rem_euclid(360.0) as usize % 360;
        let (k, sign) = if deg >= ME_MASK_COUNT {
            (deg - ME_MASK_COUNT, -1.0)
        } else {
            (deg, 1.0)
        };
        let n = self.size * self.size;
        (&self.weights[k * n..(k + 1) * n], sign)
    }

    /// Response of the mask of `angle_rad` centred at the sub-pixel point `(u, v)` (bilinear
    /// interpolation of the image), grey levels; `None` when the mask does not fit in the image.
    pub fn response(&self, image: &GrayImage, angle_rad: f64, u: f64, v: f64) -> Option<f64> {
        let (mask, sign) = self.mask_for(angle_rad);
        let h = (self.size / 2) as f64;
        let (u0f, v0f) = ((u - h).floor(), (v - h).floor());
        let (w, ht) = image.dimensions();
        if !(u0f >= 0.0 && v0f >= 0.0) {
            return None;
        }
        let (u0, v0) = (u0f as usize, v0f as usize);
        if u0 + self.size >= w as usize || v0 + self.size >= ht as usize {
            return None;
        }
        let (fu, fv) = ((u - h - u0f) as f32, (v - h - v0f) as f32);
        let (w00, w10, w01, w11) = (
            (1.0 - fu) * (1.0 - fv),
            fu * (1.0 - fv),
            (1.0 - fu) * fv,
            fu * fv,
        );
        let stride = w as usize;
        let data = image.as_raw();
        let mut acc = 0.0f32;
        for i in 0..self.size {
            let r0 = (v0 + i) * stride + u0;
            let r1 = r0 + stride;
            let row0 = data.get(r0..r0 + self.size + 1)?;
            let row1 = data.get(r1..r1 + self.size + 1)?;
            let mrow = &mask[i * self.size..(i + 1) * self.size];
            for j in 0..self.size {
                let p = w00 * f32::from(row0[j])
                    + w10 * f32::from(row0[j + 1])
                    + w01 * f32::from(row1[j])
                    + w11 * f32::from(row1[j + 1]);
                acc += mrow[j] * p;
            }
        }
        Some(f64::from(sign * acc))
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

/// Search the edge along the normal (angle `normal_rad`) of `from`, at integer offsets in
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
    let (s, c) = normal_rad.sin_cos();
    let n = (2 * range + 1) as usize;
    let mut resp: [f64; 401] = [f64::NAN; 401];
    for (idx, k) in (-range..=range).enumerate() {
        let kf = k as f64;
        if let Some(r) = masks.response(image, normal_rad, from.u_px + kf * c, from.v_px + kf * s) {
            resp[idx] = r;
        }
    }
    let resp = &resp[..n];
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

//! Robust least-squares line fit: IRLS with Tukey weights on a MAD scale.

use vservo_calib::ImagePoint;

use super::pixel_line::PixelLine;

/// Result of [`robust_line_fit`].
#[derive(Debug, Clone)]
pub(crate) struct RobustFit {
    /// The fitted line.
    pub line: PixelLine,
    /// Final Tukey weight of each point (0 = outlier).
    pub weights: Vec<f64>,
    /// Robust residual scale, pixels (1.4826 × MAD, floored).
    pub scale_px: f64,
}

/// Weighted total least squares line (weighted centroid + smallest eigenvector of the 2x2
/// scatter matrix); `None` with fewer than two effective points.
fn weighted_tls(points: &[ImagePoint], weights: &[f64]) -> Option<PixelLine> {
    let sw: f64 = weights.iter().sum();
    if !(sw > 1e-12) || weights.iter().filter(|w| **w > 0.0).count() < 2 {
        return None;
    }
    let (mut mu, mut mv) = (0.0, 0.0);
    for (p, w) in points.iter().zip(weights) {
        mu += w * p.u_px;
        mv += w * p.v_px;
    }
    mu /= sw;
    mv /= sw;
    let (mut suu, mut suv, mut svv) = (0.0, 0.0, 0.0);
    for (p, w) in points.iter().zip(weights) {
        let (du, dv) = (p.u_px - mu, p.v_px - mv);
        suu += w * du * du;
        suv += w * du * dv;
        svv += w * dv * dv;
    }
    // Direction = eigenvector of the largest eigenvalue: angle 0.5 atan2(2 suv, suu - svv).
    let phi = 0.5 * (2.0 * suv).atan2(suu - svv);
    let (s, c) = phi.sin_cos();
    let (a, b) = (-s, c);
    PixelLine::from_coefficients(a, b, -(a * mu + b * mv))
}

fn median(values: &mut [f64]) -> f64 {
    let n = values.len();
    if n == 0 {
        return 0.0;
    }
    let (_, hi, _) = values.select_nth_unstable_by(n / 2, |x, y| x.total_cmp(y));
    let hi = *hi;
    if n % 2 == 1 {
        hi
    } else {
        let lo = values[..n / 2]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

/// IRLS: starting from `initial` moved by the median residual (or a plain fit), residuals `r_i` to the current line, scale
/// `σ = max(1.4826 · median|r_i - median r|, min_scale_px)`, Tukey biweight
/// `w_i = (1 - (r_i / (c σ))²)²` for `|r_i| < c σ` else 0, weighted total least squares;
/// `iterations` times or until the line moves less than 1e-6 px.
pub(crate) fn robust_line_fit(
    points: &[ImagePoint],
    initial: Option<PixelLine>,
    tukey_c: f64,
    min_scale_px: f64,
    iterations: usize,
) -> Option<RobustFit> {
    if points.len() < 2 {
        return None;
    }
    let mut line = match initial {
        // Shift the prediction onto the data first (the edge has moved since the last frame).
        Some(l) => {
            let mut r: Vec<f64> = points.iter().map(|p| l.signed_distance_px(p)).collect();
            PixelLine::from_coefficients(l.a, l.b, l.c - median(&mut r))?
        }
        None => weighted_tls(points, &vec![1.0; points.len()])?,
    };
    let mut weights = vec![1.0; points.len()];
    let mut scale = min_scale_px;
    // Buffers reused by every iteration.
    let (mut res, mut tmp) = (vec![0.0; points.len()], vec![0.0; points.len()]);
    for _ in 0..iterations {
        for (r, p) in res.iter_mut().zip(points) {
            *r = line.signed_distance_px(p);
        }
        tmp.copy_from_slice(&res);
        let med = median(&mut tmp);
        for (d, r) in tmp.iter_mut().zip(&res) {
            *d = (r - med).abs();
        }
        scale = (1.4826 * median(&mut tmp)).max(min_scale_px);
        let cut = tukey_c * scale;
        for (w, r) in weights.iter_mut().zip(&res) {
            let x = r / cut;
            *w = if x.abs() < 1.0 {
                (1.0 - x * x).powi(2)
            } else {
                0.0
            };
        }
        let Some(next) = weighted_tls(points, &weights) else {
            break;
        };
        let moved = points
            .first()
            .zip(points.last())
            .map(|(p, q)| {
                next.signed_distance_px(&line.project(p))
                    .abs()
                    .max(next.signed_distance_px(&line.project(q)).abs())
            })
            .unwrap_or(0.0);
        line = next;
        if moved < 1e-6 {
            break;
        }
    }
    // Final weights against the final line.
    let cut = tukey_c * scale;
    for (w, p) in weights.iter_mut().zip(points) {
        let x = line.signed_distance_px(p) / cut;
        *w = if x.abs() < 1.0 {
            (1.0 - x * x).powi(2)
        } else {
            0.0
        };
    }
    Some(RobustFit {
        line,
        weights,
        scale_px: scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn outliers_get_zero_weight_and_the_line_is_recovered() {
        let truth = PixelLine::from_polar(40.0, 0.3).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut pts: Vec<ImagePoint> = (0..40)
            .map(|i| {
                let p = truth.point_at(i as f64 * 5.0 - 100.0);
                let e = rng.gen_range(-0.2..0.2);
                ImagePoint::new(p.u_px + e * truth.a, p.v_px + e * truth.b)
            })
            .collect();
        for i in [3usize, 10, 25] {
            pts[i].u_px += 8.0;
        }
        let fit = robust_line_fit(&pts, None, 4.6851, 0.05, 10).unwrap();
        for i in [3usize, 10, 25] {
            assert_eq!(fit.weights[i], 0.0);
        }
        assert!(fit.line.angle_to_rad(&truth) < 2e-3);
        assert!(fit.line.signed_distance_px(&truth.point_at(0.0)).abs() < 0.1);
    }
}

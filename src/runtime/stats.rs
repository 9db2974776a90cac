//! Statistics over steps and trials: medians, per-axis worst values, percentiles.

/// Median (the mean of the two middle values for an even count); NaN for no values.
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Per axis, the signed value with the largest magnitude (0 for no values).
pub fn worst_per_axis(v: impl Iterator<Item = [f64; 3]>) -> [f64; 3] {
    let mut w = [0.0f64; 3];
    for a in v {
        for k in 0..3 {
            if a[k].abs() > w[k].abs() {
                w[k] = a[k];
            }
        }
    }
    w
}

/// Euclidean norm of a 3-vector.
pub fn norm3(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Largest magnitude of the three components.
pub fn max_abs3(a: [f64; 3]) -> f64 {
    a[0].abs().max(a[1].abs()).max(a[2].abs())
}

/// Largest value, ignoring NaN; NaN for no (non-NaN) values.
pub fn max_or_nan(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(f64::NAN, |a: f64, b| if a.is_nan() { b } else { a.max(b) })
}

/// Percentiles p50 / p99 / max of durations in nanoseconds, as microseconds (`None` for none).
pub fn percentiles_us(ns: &[u32]) -> Option<[f64; 3]> {
    if ns.is_empty() {
        return None;
    }
    let mut v = ns.to_vec();
    v.sort_unstable();
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1000.0;
    Some([at(0.5), at(0.99), *v.last().unwrap_or(&0) as f64 / 1000.0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(Vec::new()).is_nan());
    }

    #[test]
    fn worst_per_axis_keeps_the_sign_of_the_largest_magnitude() {
        let w = worst_per_axis([[1.0, -2.0, 0.5], [-3.0, 1.0, 0.25]].into_iter());
        assert_eq!(w, [-3.0, -2.0, 0.5]);
        assert_eq!(worst_per_axis(std::iter::empty()), [0.0; 3]);
    }

    #[test]
    fn max_or_nan_skips_nan_and_is_nan_when_empty() {
        assert_eq!(max_or_nan([f64::NAN, 1.0, 3.0, 2.0].into_iter()), 3.0);
        assert!(max_or_nan(std::iter::empty()).is_nan());
    }

    #[test]
    fn percentiles_of_a_ramp() {
        let ns: Vec<u32> = (1..=101).map(|k| k * 1000).collect();
        assert_eq!(percentiles_us(&ns), Some([51.0, 100.0, 101.0]));
        assert_eq!(percentiles_us(&[]), None);
    }
}

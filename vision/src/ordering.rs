//! Ordering the markers of one end-effector against their expected layout.

use vservo_calib::ImagePoint;

use crate::blob::{Blob, BlobParams};
use crate::detect::detect_blobs;
use crate::error::Result;
use crate::frame::Frame;
use crate::measurement::{LostReason, Tracked};

/// Most markers [`order_markers`] accepts (8! = 40320 assignments are tried).
pub const MAX_ORDERED_MARKERS: usize = 8;

/// [`order_markers`] calls the match ambiguous when the second-best assignment costs less than
/// this fraction of `2 d_min²` more than the best one, with `d_min` the smallest distance between
/// two expected markers (`2 d_min²` is what swapping those two costs on a perfect detection).
pub const ORDER_MIN_MARGIN_FRACTION: f64 = 0.1;

/// Match found marker positions to their expected positions: `Some(order)` with
/// `found[order[k]]` the marker expected at `expected[k]`.
///
/// The match minimises the total squared distance `Σ_k |found[π(k)] − expected[k]|²` over all
/// permutations π. That cost differs between permutations only through `Σ found[π(k)] ·
/// expected[k]`, so the match is invariant to a common translation of the found points (not to
/// rotation or scale: give expected positions close to the current view, e.g. the last frame or
/// the projected layout). `None` when the counts differ, when there are more than
/// [`MAX_ORDERED_MARKERS`], when a point is not finite, or when the match is ambiguous (second
/// best within [`ORDER_MIN_MARGIN_FRACTION`] · 2 d_min² of the best, d_min the smallest distance
/// between two expected markers).
pub fn order_markers(found: &[ImagePoint], expected: &[ImagePoint]) -> Option<Vec<usize>> {
    order_markers_with_margin(found, expected, ORDER_MIN_MARGIN_FRACTION)
}

/// [`order_markers`] with an explicit ambiguity margin (fraction of `2 d_min²`).
pub fn order_markers_with_margin(
    found: &[ImagePoint],
    expected: &[ImagePoint],
    min_margin_fraction: f64,
) -> Option<Vec<usize>> {
    let n = expected.len();
    if found.len() != n || n > MAX_ORDERED_MARKERS || !min_margin_fraction.is_finite() {
        return None;
    }
    if !found.iter().chain(expected).all(|p| p.is_finite()) {
        return None;
    }
    if n == 0 {
        return Some(Vec::new());
    }
    let cost = |i: usize, k: usize| {
        let (du, dv) = (
            found[i].u_px - expected[k].u_px,
            found[i].v_px - expected[k].v_px,
        );
        du * du + dv * dv
    };
    let mut search = Search {
        n,
        best: f64::INFINITY,
        second: f64::INFINITY,
        best_perm: Vec::new(),
    };
    let mut perm = Vec::with_capacity(n);
    let mut used = vec![false; n];
    search.run(&cost, &mut perm, &mut used, 0.0);
    let (mu, mv) = expected.iter().fold((0.0, 0.0), |(a, b), p| {
        (a + p.u_px / n as f64, b + p.v_px / n as f64)
    });
    let spread: f64 = expected
        .iter()
        .map(|p| (p.u_px - mu).powi(2) + (p.v_px - mv).powi(2))
        .sum();
    if n > 1 && search.second - search.best < min_margin_fraction * spread {
        return None;
    }
    Some(search.best_perm)
}

struct Search {
    n: usize,
    best: f64,
    second: f64,
    best_perm: Vec<usize>,
}

impl Search {
    /// Depth-first over assignments expected[k] ← found[perm[k]], keeping the two lowest costs.
    fn run(
        &mut self,
        cost: &dyn Fn(usize, usize) -> f64,
        perm: &mut Vec<usize>,
        used: &mut [bool],
        acc: f64,
    ) {
        if acc >= self.second {
            return;
        }
        let k = perm.len();
        if k == self.n {
            if acc < self.best {
                self.second = self.best;
                self.best = acc;
                self.best_perm = perm.clone();
            } else {
                self.second = acc;
            }
            return;
        }
        for i in 0..self.n {
            if !used[i] {
                used[i] = true;
                perm.push(i);
                self.run(cost, perm, used, acc + cost(i, k));
                perm.pop();
                used[i] = false;
            }
        }
    }
}

/// Detect blobs on the full frame and return them in the order of `expected` (see
/// [`order_markers`]). When the number of blobs differs from `expected.len()` every entry is
/// `Lost { CountMismatch }`; when the order is ambiguous every entry is `Lost { AmbiguousOrder }`.
pub fn detect_markers_ordered(
    frame: &Frame,
    params: &BlobParams,
    expected: &[ImagePoint],
) -> Result<Vec<Tracked<Blob>>> {
    let blobs = detect_blobs(frame, params)?;
    if blobs.len() != expected.len() {
        let reason = LostReason::CountMismatch {
            found: blobs.len(),
            expected: expected.len(),
        };
        return Ok(vec![Tracked::lost(reason); expected.len()]);
    }
    let pts: Vec<ImagePoint> = blobs.iter().map(|b| b.centroid).collect();
    Ok(match order_markers(&pts, expected) {
        Some(order) => order
            .into_iter()
            .map(|i| Tracked::Tracked(blobs[i].clone()))
            .collect(),
        None => vec![Tracked::lost(LostReason::AmbiguousOrder); expected.len()],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn square() -> Vec<ImagePoint> {
        vec![
            ImagePoint::new(100.0, 100.0),
            ImagePoint::new(200.0, 100.0),
            ImagePoint::new(200.0, 200.0),
            ImagePoint::new(100.0, 200.0),
        ]
    }

    #[test]
    fn counts_and_symmetric_layouts() {
        let e = square();
        assert_eq!(order_markers(&e[..3], &e), None);
        assert_eq!(order_markers(&e, &e), Some(vec![0, 1, 2, 3]));
        // Found points at the square's centre ring rotated by 45°: every assignment costs the same.
        let c = ImagePoint::new(150.0, 150.0);
        let r = 50.0 * 2f64.sqrt();
        let rot: Vec<ImagePoint> = (0..4)
            .map(|k| {
                let a = std::f64::consts::FRAC_PI_4 * (2 * k) as f64;
                ImagePoint::new(c.u_px + r * a.cos(), c.v_px + r * a.sin())
            })
            .collect();
        assert_eq!(order_markers(&rot, &e), None);
        let nan = vec![ImagePoint::new(f64::NAN, 0.0); 4];
        assert_eq!(order_markers(&nan, &e), None);
    }

    proptest! {
        #[test]
        fn recovers_a_shuffled_translated_noisy_layout(
            seed in 0u64..10_000, n in 2usize..=8, du in -300.0f64..300.0, dv in -300.0f64..300.0
        ) {
            // Layout: n points on a circle of radius 60 px, with a fixed irregularity.
            let expected: Vec<ImagePoint> = (0..n).map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n as f64 + 0.15 * (k as f64).sin();
                ImagePoint::new(320.0 + 60.0 * a.cos(), 240.0 + 60.0 * a.sin())
            }).collect();
            // Deterministic shuffle from the seed.
            let mut order: Vec<usize> = (0..n).collect();
            let mut s = seed;
            for i in (1..n).rev() {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                order.swap(i, (s >> 33) as usize % (i + 1));
            }
            // found[j] = expected[order[j]] translated, with ±0.5 px noise.
            let found: Vec<ImagePoint> = order.iter().enumerate().map(|(j, &k)| {
                let e = (j as f64 * 0.37).sin() * 0.5;
                ImagePoint::new(expected[k].u_px + du + e, expected[k].v_px + dv - e)
            }).collect();
            let got = order_markers(&found, &expected);
            prop_assert!(got.is_some());
            let got = got.unwrap();
            for k in 0..n {
                prop_assert_eq!(order[got[k]], k);
            }
        }
    }
}

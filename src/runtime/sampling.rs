//! Random draws shared by the tasks' trial set-ups.

use nalgebra::Vector3;
use rand::Rng;

/// A direction uniform on the unit sphere: rejection sampling in the cube `[-1, 1)³`, keeping
/// draws with norm in `(0.1, 1]` (three uniform draws per attempt).
pub fn random_unit_vector(rng: &mut impl Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn unit_length_and_no_preferred_octant() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut octants = [0usize; 8];
        for _ in 0..4000 {
            let v = random_unit_vector(&mut rng);
            assert!((v.norm() - 1.0).abs() < 1e-12);
            let k = (v.x > 0.0) as usize + 2 * (v.y > 0.0) as usize + 4 * (v.z > 0.0) as usize;
            octants[k] += 1;
        }
        for n in octants {
            assert!((400..600).contains(&n), "{octants:?}");
        }
    }
}

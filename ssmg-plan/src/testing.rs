//! Test and benchmark helpers (feature `testing`): the random instances of the quality
//! report.

use nalgebra::Point2;

use crate::{Problem, euclidean_matrix};

/// A seeded instance with `candidates` candidates plus a start: points uniform in a
/// 30 m square, beliefs uniform in [0, 10], probabilities by softmax with tau = 2,
/// straight-line distances. The same seed gives the same instance.
pub fn random_instance(candidates: usize, seed: u64) -> Problem {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let pts: Vec<Point2<f64>> = (0..=candidates)
        .map(|_| Point2::new(rnd() * 30.0, rnd() * 30.0))
        .collect();
    let beliefs: Vec<f64> = (0..=candidates).map(|_| rnd() * 10.0).collect();
    // Finite points in a square and finite beliefs always make a valid problem; the
    // fallback only satisfies the types.
    Problem::from_beliefs(0, &euclidean_matrix(&pts), &beliefs, 2.0).unwrap_or_else(|_| {
        Problem::new(0, &[vec![0.0]], &[0.0]).unwrap_or_else(|_| unreachable!())
    })
}

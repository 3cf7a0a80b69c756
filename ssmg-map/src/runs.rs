//! A compact serde form of a boolean mask: its cells as run lengths.
//!
//! A skeleton or a reachable-space mask is a few long runs; as a list of booleans it
//! is most of a saved memory and most of the time spent saving and loading it.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{Grid, GridSpec};

#[derive(Serialize)]
struct RunsRef<'a> {
    spec: &'a GridSpec,
    runs: &'a [u64],
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Repr {
    Runs { spec: GridSpec, runs: Vec<u64> },
    Cells { spec: GridSpec, data: Vec<bool> },
}

/// The lengths of the mask's runs in row-major order, the first of `false` cells
/// (zero when the first cell is `true`), then alternating.
pub fn mask_runs(mask: &Grid<bool>) -> Vec<u64> {
    let mut runs = Vec::new();
    let mut current = false;
    let mut len = 0u64;
    for &cell in mask.data() {
        if cell == current {
            len += 1;
        } else {
            runs.push(len);
            current = cell;
            len = 1;
        }
    }
    runs.push(len);
    runs
}

/// The mask of `spec` whose runs are `runs` (as [`mask_runs`] gives them); `None`
/// unless they cover its cells exactly.
pub fn mask_from_runs(spec: GridSpec, runs: &[u64]) -> Option<Grid<bool>> {
    let n = spec.len();
    let mut data = Vec::with_capacity(n);
    let mut value = false;
    for &len in runs {
        let len = usize::try_from(len).ok()?;
        if len > n - data.len() {
            return None;
        }
        data.resize(data.len() + len, value);
        value = !value;
    }
    Grid::from_vec(spec, data).ok()
}

/// Serializes a mask as `{spec, runs}`; use with `#[serde(with = "ssmg_map::runs")]`.
pub fn serialize<S: Serializer>(mask: &Grid<bool>, s: S) -> Result<S::Ok, S::Error> {
    RunsRef {
        spec: mask.spec(),
        runs: &mask_runs(mask),
    }
    .serialize(s)
}

/// Reads a mask written by [`serialize`], or written as a plain [`Grid`] of booleans
/// (`{spec, data}`), checking that its cells match its geometry.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Grid<bool>, D::Error> {
    match Repr::deserialize(d)? {
        Repr::Runs { spec, runs } => mask_from_runs(spec, &runs).ok_or_else(|| {
            D::Error::custom(format!(
                "mask runs do not cover the {} x {} cells of its grid",
                spec.width(),
                spec.height()
            ))
        }),
        Repr::Cells { spec, data } => Grid::from_vec(spec, data).map_err(D::Error::custom),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn spec(w: usize, h: usize) -> GridSpec {
        GridSpec::new(0.05, [0.0, 0.0], w, h).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn runs_start_with_false_cells() {
        let g = Grid::from_vec(spec(5, 1), vec![true, true, false, true, true])
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(mask_runs(&g), vec![0, 2, 1, 2]);
        assert_eq!(mask_from_runs(spec(5, 1), &[0, 2, 1, 2]), Some(g));
    }

    #[test]
    fn runs_that_miss_or_overrun_the_grid_are_refused() {
        assert_eq!(mask_from_runs(spec(5, 1), &[0, 2, 1]), None);
        assert_eq!(mask_from_runs(spec(5, 1), &[3, 3]), None);
        assert_eq!(mask_from_runs(spec(5, 1), &[u64::MAX, 1]), None);
    }

    proptest! {
        #[test]
        fn runs_round_trip(w in 1usize..40, h in 1usize..40, seed in any::<u64>(), density in 0u64..100) {
            let mut x = seed | 1;
            let data: Vec<bool> = (0..w * h)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x % 100 < density
                })
                .collect();
            let g = Grid::from_vec(spec(w, h), data).unwrap_or_else(|e| panic!("{e}"));
            let runs = mask_runs(&g);
            prop_assert_eq!(runs.iter().sum::<u64>(), (w * h) as u64);
            prop_assert!(runs.iter().skip(1).all(|&r| r > 0));
            prop_assert_eq!(mask_from_runs(spec(w, h), &runs), Some(g));
        }
    }
}

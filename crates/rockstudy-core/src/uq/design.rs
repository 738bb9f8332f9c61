//! Designs in the unit cube: Latin hypercube and plain Monte Carlo, seeded.

use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// How the cars of a fleet are drawn.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// Latin hypercube: each parameter's N strata hit once (lower variance of means and
    /// probabilities than random sampling for responses additive in the inputs).
    #[default]
    LatinHypercube,
    /// Independent uniform points (what the binomial intervals assume exactly).
    Random,
}

/// `n` points in `[0, 1)^d`, row-major (point i is `out[i]`).
pub fn points(sampling: Sampling, n: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = Rng::new(seed);
    match sampling {
        Sampling::Random => (0..n)
            .map(|_| (0..d).map(|_| rng.uniform()).collect())
            .collect(),
        Sampling::LatinHypercube => {
            let mut out = vec![vec![0.0; d]; n];
            for j in 0..d {
                // A random permutation of the strata (Fisher–Yates), a uniform point in each.
                let mut perm: Vec<usize> = (0..n).collect();
                for i in (1..n).rev() {
                    perm.swap(i, rng.below(i + 1));
                }
                for (i, row) in out.iter_mut().enumerate() {
                    row[j] = (perm[i] as f64 + rng.uniform()) / n as f64;
                }
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_latin_hypercube_hits_every_stratum_of_every_parameter_once() {
        let n = 50;
        let p = points(Sampling::LatinHypercube, n, 3, 7);
        for j in 0..3 {
            let mut strata: Vec<usize> = p.iter().map(|r| (r[j] * n as f64) as usize).collect();
            strata.sort();
            assert_eq!(strata, (0..n).collect::<Vec<_>>());
        }
        assert_eq!(p, points(Sampling::LatinHypercube, n, 3, 7), "seeded");
        assert_ne!(p, points(Sampling::LatinHypercube, n, 3, 8));
    }
}

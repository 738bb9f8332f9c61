//! Designs in the unit cube: Latin hypercube, Owen-scrambled Sobol' points and plain
//! Monte Carlo, seeded.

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
    /// Owen-scrambled Sobol' low-discrepancy points (Joe–Kuo direction numbers, Burley's
    /// hash-based scrambling; the seed draws the scrambles). Uniform in every projection
    /// and lower discrepancy than a Latin hypercube in the joint space: means of smooth
    /// responses converge near 1/N instead of 1/√N; best at N a power of 2.
    Sobol,
}

/// Most points of a Sobol' design (the direction numbers' length, 2^16).
pub const SOBOL_MAX_POINTS: usize = 1 << 16;
/// Most dimensions of a Sobol' design.
pub const SOBOL_MAX_DIMENSIONS: usize = sobol_burley::NUM_DIMENSIONS as usize;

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
        Sampling::Sobol => sobol(n, d, &mut rng),
    }
}

/// `n` Owen-scrambled Sobol' points in `d` dimensions, the scramble of each dimension
/// drawn from `rng`. Point i is the i-th of the sequence (no index shuffling, so the first
/// 2^m points form a (t, m, d)-net); each coordinate is the centre of its 2^-32 cell, so
/// none is 0 or 1. Beyond [`SOBOL_MAX_POINTS`] or [`SOBOL_MAX_DIMENSIONS`] (refused by the
/// specs' validation) the extra coordinates are plain uniform.
fn sobol(n: usize, d: usize, rng: &mut Rng) -> Vec<Vec<f64>> {
    use sobol_burley::parts::{hash, owen_scramble_rev, sobol_rev};
    let scrambles: Vec<u32> = (0..d).map(|_| hash(rng.next_u64() as u32)).collect();
    let cell = 1.0 / 4_294_967_296.0;
    (0..n)
        .map(|i| {
            (0..d)
                .map(|j| {
                    if i < SOBOL_MAX_POINTS && j < SOBOL_MAX_DIMENSIONS {
                        let rev = sobol_rev((i as u32).reverse_bits(), j as u32);
                        let bits = owen_scramble_rev(rev, scrambles[j]).reverse_bits();
                        (bits as f64 + 0.5) * cell
                    } else {
                        rng.uniform()
                    }
                })
                .collect()
        })
        .collect()
}

/// Check that a design of `n` points in `d` dimensions can be drawn by `sampling` (a
/// Sobol' design has at most 2^16 points and 256 dimensions).
pub fn validate(sampling: Sampling, n: usize, d: usize, v: &mut crate::error::Validator) {
    if sampling == Sampling::Sobol && (n > SOBOL_MAX_POINTS || d > SOBOL_MAX_DIMENSIONS) {
        v.error(
            "sampling",
            format!(
                "a sobol design has at most {SOBOL_MAX_POINTS} points in at most \
                 {SOBOL_MAX_DIMENSIONS} dimensions, got {n} in {d}"
            ),
        );
    }
}

/// The L2-star discrepancy of `points` in the unit cube (Warnock 1972, O(n² d)): the
/// root-mean-square over anchored boxes [0, x) of (fraction of points inside − volume).
pub fn l2_star_discrepancy(points: &[Vec<f64>]) -> f64 {
    let n = points.len() as f64;
    let Some(d) = points.first().map(Vec::len) else {
        return 0.0;
    };
    let t1 = 3f64.powi(-(d as i32));
    let t2: f64 = points
        .iter()
        .map(|x| x.iter().map(|&u| (1.0 - u * u) / 2.0).product::<f64>())
        .sum::<f64>()
        * 2.0
        / n;
    let mut t3 = 0.0;
    for a in points {
        for b in points {
            t3 += a
                .iter()
                .zip(b)
                .map(|(&u, &w)| 1.0 - u.max(w))
                .product::<f64>();
        }
    }
    (t1 - t2 + t3 / (n * n)).max(0.0).sqrt()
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

    #[test]
    fn sobol_points_are_reproducible_per_seed_and_stratified_at_powers_of_two() {
        let p = points(Sampling::Sobol, 256, 6, 11);
        assert_eq!(p, points(Sampling::Sobol, 256, 6, 11), "seeded");
        assert_ne!(p, points(Sampling::Sobol, 256, 6, 12), "the seed scrambles");
        // A (t, m, d)-net: each coordinate hits each of the 2^m strata of the first 2^m
        // points exactly once (m = 4 and 8), as a Latin hypercube would.
        for m in [16usize, 256] {
            for j in 0..6 {
                let mut strata: Vec<usize> =
                    p[..m].iter().map(|r| (r[j] * m as f64) as usize).collect();
                strata.sort();
                assert_eq!(strata, (0..m).collect::<Vec<_>>(), "dimension {j}, n {m}");
            }
        }
        assert!(p.iter().flatten().all(|&u| u > 0.0 && u < 1.0));
    }

    #[test]
    fn sobol_points_are_more_uniform_than_random_and_latin_hypercube_ones() {
        // L2-star discrepancy of 512 points in 4 dimensions, mean over 5 seeds: random
        // points about 1/√N ~ 0.01; Owen-scrambled Sobol' well below both.
        let mean_disc = |s: Sampling| {
            (1..=5)
                .map(|seed| l2_star_discrepancy(&points(s, 512, 4, seed)))
                .sum::<f64>()
                / 5.0
        };
        let (sobol, lhs, random) = (
            mean_disc(Sampling::Sobol),
            mean_disc(Sampling::LatinHypercube),
            mean_disc(Sampling::Random),
        );
        assert!(sobol < 0.5 * lhs, "sobol {sobol:.2e} vs lhs {lhs:.2e}");
        assert!(
            sobol < 0.25 * random,
            "sobol {sobol:.2e} vs random {random:.2e}"
        );
    }

    #[test]
    fn the_mean_of_a_smooth_function_converges_faster_on_sobol_points() {
        // f(u) = Π_j 2 u_j in 5 dimensions, ∫ f = 1 exactly. RMS error
        // over 10 seeds at N = 1024: random ~ √(Var f / N) = √((4/3)^5 − 1)/32 ≈ 0.04;
        // scrambled Sobol' an order of magnitude below it.
        let f = |u: &[f64]| u.iter().map(|&x| 2.0 * x).product::<f64>();
        let rms = |s: Sampling| {
            let e2: f64 = (1..=10)
                .map(|seed| {
                    let p = points(s, 1024, 5, seed);
                    let m = p.iter().map(|u| f(u)).sum::<f64>() / p.len() as f64;
                    (m - 1.0).powi(2)
                })
                .sum::<f64>()
                / 10.0;
            e2.sqrt()
        };
        let (sobol, random) = (rms(Sampling::Sobol), rms(Sampling::Random));
        assert!(
            sobol < 0.1 * random,
            "sobol {sobol:.2e} vs random {random:.2e}"
        );
        assert!(random > 0.01, "random {random:.2e}: the check has no power");
    }
}

//! Estimators of the fleet and Sobol studies: binomial intervals, quantiles, Saltelli /
//! Jansen Sobol indices and their bootstrap intervals.

use statrs::distribution::{Beta, ContinuousCDF};

use crate::rng::Rng;

/// z of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score 95 % interval of a binomial proportion k / n (Wilson 1927): keeps its
/// coverage near 0 and 1, where the normal (Wald) interval collapses to a point.
pub fn wilson(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At k = 0 (k = n) the bound is 0 (1) exactly; rounding would leave 1e-19.
    let lo = if k == 0.0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if k == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    [lo, hi]
}

/// Clopper–Pearson ("exact") 95 % interval of k / n: Beta quantiles; conservative.
pub fn clopper_pearson(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (kf, nf) = (k as f64, n as f64);
    let lo = if k == 0 {
        0.0
    } else {
        Beta::new(kf, nf - kf + 1.0).map_or(0.0, |b| b.inverse_cdf(0.025))
    };
    let hi = if k == n {
        1.0
    } else {
        Beta::new(kf + 1.0, nf - kf).map_or(1.0, |b| b.inverse_cdf(0.975))
    };
    [lo, hi]
}

/// The `p` quantile of `values` (linear interpolation between order statistics, the
/// "type 7" of R and numpy); NaN for none.
pub fn quantile(values: &[f64], p: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let h = (v.len() - 1) as f64 * p.clamp(0.0, 1.0);
    let (i, f) = (h.floor() as usize, h - h.floor());
    if i + 1 < v.len() {
        v[i] + f * (v[i + 1] - v[i])
    } else {
        v[i]
    }
}

/// First-order and total Sobol indices of each input from a Saltelli design: `fa`, `fb`
/// the responses at the N rows of A and B, `fab[i]` at A with column i taken from B.
/// First order: Saltelli et al. (2010) eq. (b), S_i = mean(f_B (f_ABi − f_A)) / V; total:
/// Jansen (1999), S_Ti = mean((f_A − f_ABi)²) / (2V); V the variance of f_A ∪ f_B.
pub fn sobol_indices(
    fa: &[f64],
    fb: &[f64],
    fab: &[Vec<f64>],
    rows: &[usize],
) -> (Vec<f64>, Vec<f64>) {
    let n = rows.len() as f64;
    let all: Vec<f64> = rows.iter().flat_map(|&r| [fa[r], fb[r]]).collect();
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let var = all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (all.len() as f64 - 1.0);
    let (mut first, mut total) = (Vec::new(), Vec::new());
    for f in fab {
        if !(var > 0.0) {
            first.push(0.0);
            total.push(0.0);
            continue;
        }
        let s: f64 = rows.iter().map(|&r| fb[r] * (f[r] - fa[r])).sum::<f64>() / n;
        let t: f64 = rows.iter().map(|&r| (fa[r] - f[r]).powi(2)).sum::<f64>() / (2.0 * n);
        first.push(s / var);
        total.push(t / var);
    }
    (first, total)
}

/// Sobol indices with percentile-bootstrap 95 % intervals over `resamples` resamplings of
/// the design's rows (seeded).
pub struct SobolEstimate {
    pub first: Vec<f64>,
    pub total: Vec<f64>,
    pub first_ci: Vec<[f64; 2]>,
    pub total_ci: Vec<[f64; 2]>,
}

pub fn sobol_with_ci(
    fa: &[f64],
    fb: &[f64],
    fab: &[Vec<f64>],
    n: usize,
    resamples: usize,
    seed: u64,
) -> SobolEstimate {
    let rows: Vec<usize> = (0..n).collect();
    let (first, total) = sobol_indices(fa, fb, fab, &rows);
    let d = fab.len();
    let mut boot_s = vec![Vec::with_capacity(resamples); d];
    let mut boot_t = vec![Vec::with_capacity(resamples); d];
    let mut rng = Rng::new(seed);
    for _ in 0..resamples {
        let pick: Vec<usize> = (0..n).map(|_| rng.below(n)).collect();
        let (s, t) = sobol_indices(fa, fb, fab, &pick);
        for i in 0..d {
            boot_s[i].push(s[i]);
            boot_t[i].push(t[i]);
        }
    }
    let ci = |b: &Vec<f64>| [quantile(b, 0.025), quantile(b, 0.975)];
    SobolEstimate {
        first_ci: boot_s.iter().map(ci).collect(),
        total_ci: boot_t.iter().map(ci).collect(),
        first,
        total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uq::design::{points, Sampling};

    #[test]
    fn wilson_and_clopper_pearson_match_published_values() {
        // Newcombe (1998), table I: 81/263 → Wilson [0.2553, 0.3662]; 0/10 → [0, 0.2775];
        // Clopper–Pearson 0/10 → [0, 0.3085].
        let w = wilson(81, 263);
        assert!(
            (w[0] - 0.2553).abs() < 5e-4 && (w[1] - 0.3662).abs() < 5e-4,
            "{w:?}"
        );
        let w = wilson(0, 10);
        assert!(w[0] == 0.0 && (w[1] - 0.2775).abs() < 5e-4, "{w:?}");
        let c = clopper_pearson(0, 10);
        assert!(c[0] == 0.0 && (c[1] - 0.3085).abs() < 5e-4, "{c:?}");
    }

    #[test]
    fn quantiles_interpolate_order_statistics() {
        let v = [3.0, 1.0, 2.0, 4.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
    }

    /// The Ishigami function (Ishigami & Homma 1990), a = 7, b = 0.1, inputs U(−π, π).
    fn ishigami(x: &[f64]) -> f64 {
        x[0].sin() + 7.0 * x[1].sin().powi(2) + 0.1 * x[2].powi(4) * x[0].sin()
    }

    #[test]
    fn sobol_indices_of_the_ishigami_function_lie_within_their_intervals() {
        // Known values (Saltelli et al. 2008): S = (0.3139, 0.4424, 0),
        // S_T = (0.5576, 0.4424, 0.2437). The interval must cover each, and be narrow.
        let (n, d) = (4096, 3);
        let pts = points(Sampling::Random, n, 2 * d, 2024);
        let map = |u: f64| std::f64::consts::PI * (2.0 * u - 1.0);
        let a: Vec<Vec<f64>> = pts
            .iter()
            .map(|r| r[..d].iter().map(|&u| map(u)).collect())
            .collect();
        let b: Vec<Vec<f64>> = pts
            .iter()
            .map(|r| r[d..].iter().map(|&u| map(u)).collect())
            .collect();
        let fa: Vec<f64> = a.iter().map(|x| ishigami(x)).collect();
        let fb: Vec<f64> = b.iter().map(|x| ishigami(x)).collect();
        let fab: Vec<Vec<f64>> = (0..d)
            .map(|i| {
                (0..n)
                    .map(|r| {
                        let mut x = a[r].clone();
                        x[i] = b[r][i];
                        ishigami(&x)
                    })
                    .collect()
            })
            .collect();
        let e = sobol_with_ci(&fa, &fb, &fab, n, 300, 9);
        let s = [0.3139, 0.4424, 0.0];
        let t = [0.5576, 0.4424, 0.2437];
        for i in 0..d {
            let (lo, hi) = (e.first_ci[i][0], e.first_ci[i][1]);
            assert!(
                lo <= s[i] && s[i] <= hi,
                "S{i} {} not in [{lo}, {hi}]",
                s[i]
            );
            assert!(hi - lo < 0.15, "S{i} interval too wide: [{lo}, {hi}]");
            let (lo, hi) = (e.total_ci[i][0], e.total_ci[i][1]);
            assert!(
                lo <= t[i] && t[i] <= hi,
                "ST{i} {} not in [{lo}, {hi}]",
                t[i]
            );
            assert!(hi - lo < 0.1, "ST{i} interval too wide: [{lo}, {hi}]");
        }
    }
}

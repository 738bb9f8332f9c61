//! Small exceedance probabilities by subset simulation (Au & Beck 2001): P(g(Z) > limit)
//! for Z standard normal in d dimensions, written as a product of conditional
//! probabilities of nested events F_1 ⊃ F_2 ⊃ … ⊃ F_m = {g > limit}, each about `p0`,
//! whose samples are grown from the previous level's by Markov chains (the modified
//! Metropolis algorithm, component by component). A probability of 1e-4 then costs about
//! N (1 + 3 (1 − p0)) evaluations instead of the ~10^6 plain Monte Carlo needs for the same
//! coefficient of variation.
//!
//! The evaluations of one step of all chains are independent: [`subset_simulation`] hands
//! them to the caller as one batch (a study's `Batches`), so every sample stays a task.
//! Deterministic in its seed and in the values the caller returns. docs/MODEL.md §14.

use serde::{Deserialize, Serialize};

use crate::error::Validator;
use crate::rng::Rng;

/// Options of a subset simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubsetOptions {
    /// N: samples of every level (level 0 plain Monte Carlo, then Markov chain states).
    #[serde(default = "default_samples_per_level")]
    pub samples_per_level: usize,
    /// Conditional probability of each intermediate level (Au & Beck: 0.1).
    #[serde(default = "default_p0")]
    pub p0: f64,
    /// Most conditional levels after level 0; the smallest probability reachable is about
    /// p0^max_levels / N.
    #[serde(default = "default_max_levels")]
    pub max_levels: usize,
}

fn default_samples_per_level() -> usize {
    1000
}

fn default_p0() -> f64 {
    0.1
}

fn default_max_levels() -> usize {
    6
}

impl Default for SubsetOptions {
    fn default() -> Self {
        Self {
            samples_per_level: default_samples_per_level(),
            p0: default_p0(),
            max_levels: default_max_levels(),
        }
    }
}

impl SubsetOptions {
    /// Seeds (chains) per level: p0 N.
    pub fn chains(&self) -> usize {
        (self.p0 * self.samples_per_level as f64).round() as usize
    }

    /// Most evaluations: N at level 0, N − p0 N per conditional level.
    pub fn max_evaluations(&self) -> u64 {
        let n = self.samples_per_level as u64;
        n + self.max_levels as u64 * (n - (self.chains() as u64).min(n))
    }

    pub fn validate(&self, v: &mut Validator) {
        let n = self.samples_per_level;
        if !(20..=20_000).contains(&n) {
            v.error(
                "samples_per_level",
                format!("must be between 20 and 20000, got {n}"),
            );
        }
        if !(self.p0.is_finite() && self.p0 >= 0.01 && self.p0 <= 0.5) {
            v.error("p0", format!("must lie in [0.01, 0.5], got {}", self.p0));
        } else {
            let nc = self.chains();
            let exact = (self.p0 * n as f64 - nc as f64).abs() < 1e-9;
            if nc < 2 || !exact || n % nc != 0 {
                v.error(
                    "p0",
                    format!(
                        "p0 × samples_per_level must be a whole number ≥ 2 of chains that \
                         divides samples_per_level ({n}), got {}",
                        self.p0 * n as f64
                    ),
                );
            }
        }
        if !(1..=20).contains(&self.max_levels) {
            v.error(
                "max_levels",
                format!("must be between 1 and 20, got {}", self.max_levels),
            );
        }
    }
}

/// One level of a subset simulation: the conditional probability of its event given the
/// previous level's.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SubsetLevel {
    /// The event's threshold on g (the last level's is the limit itself).
    pub threshold: f64,
    /// P(g > threshold | previous level), the fraction of this level's samples past it.
    pub p_conditional: f64,
    /// Coefficient of variation of `p_conditional`, with the chain-correlation factor γ.
    pub cv: f64,
    /// γ (0 for the Monte Carlo level): (1 + γ) is the variance inflation by the
    /// correlation of states along a chain.
    pub gamma: f64,
    /// Fraction of the moved Markov chain candidates that lay in the previous level's
    /// event and were accepted while generating the samples (null for level 0).
    pub acceptance: Option<f64>,
}

/// The estimate of a subset simulation.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SubsetEstimate {
    /// P(g > limit).
    pub p: f64,
    /// Coefficient of variation of `p`: √Σ δ_k², the levels taken as uncorrelated (Au &
    /// Beck's estimate; the levels' estimators are positively correlated, so this is the
    /// lower one); null when p = 0.
    pub cv: Option<f64>,
    /// Σ δ_k: the coefficient of variation for fully correlated levels (the upper one).
    pub cv_upper: Option<f64>,
    pub levels: Vec<SubsetLevel>,
    /// Evaluations of g (states repeated by a rejected chain step are not re-evaluated).
    pub evaluations: usize,
    /// Whether the last level's samples reached the limit (some lie past it). False:
    /// `max_levels` ran out with none past it (p = 0: below about p0^max_levels / N), or
    /// the response is flat at a threshold (ties), so p is only the product so far.
    pub converged: bool,
}

/// P(g(z) > limit) for z ~ N(0, I_d), by subset simulation with modified Metropolis
/// chains (Au & Beck 2001): proposal N(z_j, 1) for each component, accepted with
/// probability min(1, φ(ξ_j)/φ(z_j)); the candidate is kept if it lies in the level's
/// event, else the chain repeats its state. `eval` returns g at a batch of points (the
/// batches are level 0, then one chain step of every chain at a time).
pub fn subset_simulation<E>(
    d: usize,
    limit: f64,
    opts: &SubsetOptions,
    seed: u64,
    mut eval: impl FnMut(&[Vec<f64>]) -> Result<Vec<f64>, E>,
) -> Result<SubsetEstimate, E> {
    let n = opts.samples_per_level;
    let nc = opts.chains().clamp(1, n.max(1));
    let ns = (n / nc).max(1);
    let mut rng = Rng::new(seed ^ 0x5ab5_e751_0000_0001);
    // Level 0: plain Monte Carlo.
    let mut z: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.normal()).collect())
        .collect();
    let mut g = eval(&z)?;
    let mut evaluations = n;
    // States of the current level as chains (chain c, step s at c * len + s); level 0 is
    // n independent "chains" of length 1.
    let mut chain_len = 1;
    let mut levels: Vec<SubsetLevel> = Vec::new();
    let mut acceptance: Option<f64> = None;
    let mut p = 1.0;
    let converged;
    loop {
        let mut order: Vec<usize> = (0..g.len()).collect();
        order.sort_by(|&a, &b| g[b].total_cmp(&g[a]).then(a.cmp(&b)));
        let past_limit = g.iter().filter(|&&x| x > limit).count();
        let last = past_limit >= nc || levels.len() == opts.max_levels;
        // The next threshold: between the nc-th largest g and the next smaller value
        // (chains repeat states, so g has ties; the level then holds a few more than nc).
        // None below it at all: g is flat there and the levels cannot go on.
        let (threshold, stalled) = if last {
            (limit, false)
        } else {
            let hi = g[order[nc - 1]];
            match order[nc..].iter().map(|&i| g[i]).find(|&x| x < hi) {
                Some(lo) => (0.5 * (hi + lo), false),
                None => (hi, true),
            }
        };
        let inside: Vec<bool> = g.iter().map(|&x| x > threshold).collect();
        let k = inside.iter().filter(|&&b| b).count();
        let pk = k as f64 / g.len() as f64;
        let gamma = chain_gamma(&inside, chain_len, pk);
        let cv = if k > 0 {
            ((1.0 - pk) / (pk * g.len() as f64) * (1.0 + gamma)).sqrt()
        } else {
            f64::INFINITY
        };
        levels.push(SubsetLevel {
            threshold,
            p_conditional: pk,
            cv,
            gamma,
            acceptance,
        });
        p *= pk;
        if last || stalled {
            converged = last && past_limit > 0;
            break;
        }
        // Seeds: the nc states past the new threshold, largest g first.
        let seeds: Vec<usize> = order[..nc].to_vec();
        let mut next_z: Vec<Vec<f64>> = Vec::with_capacity(nc * ns);
        let mut next_g: Vec<f64> = Vec::with_capacity(nc * ns);
        let mut current: Vec<(Vec<f64>, f64)> =
            seeds.iter().map(|&i| (z[i].clone(), g[i])).collect();
        let mut steps: Vec<Vec<(Vec<f64>, f64)>> = vec![current.clone()];
        let (mut proposed, mut accepted) = (0usize, 0usize);
        for _ in 1..ns {
            // One step of every chain: the component-wise candidates, then one batch.
            let candidates: Vec<Option<Vec<f64>>> = current
                .iter()
                .map(|(x, _)| {
                    let mut moved = false;
                    let xi: Vec<f64> = x
                        .iter()
                        .map(|&xj| {
                            let cand = xj + rng.normal();
                            let ratio = (-0.5 * (cand * cand - xj * xj)).exp();
                            if rng.uniform() < ratio {
                                moved = true;
                                cand
                            } else {
                                xj
                            }
                        })
                        .collect();
                    moved.then_some(xi)
                })
                .collect();
            let batch: Vec<Vec<f64>> = candidates.iter().flatten().cloned().collect();
            let values = if batch.is_empty() {
                Vec::new()
            } else {
                eval(&batch)?
            };
            evaluations += batch.len();
            let mut values = values.into_iter();
            for (state, cand) in current.iter_mut().zip(candidates) {
                let Some(xi) = cand else { continue };
                proposed += 1;
                let gi = values.next().unwrap_or(f64::NEG_INFINITY);
                if gi > threshold {
                    accepted += 1;
                    *state = (xi, gi);
                }
            }
            steps.push(current.clone());
        }
        // Chain-major order: chain c's states at c * ns .. (c + 1) * ns.
        for c in 0..nc {
            for step in &steps {
                next_z.push(step[c].0.clone());
                next_g.push(step[c].1);
            }
        }
        z = next_z;
        g = next_g;
        chain_len = ns;
        acceptance = Some(if proposed > 0 {
            accepted as f64 / proposed as f64
        } else {
            0.0
        });
    }
    let cv2: f64 = levels.iter().map(|l| l.cv * l.cv).sum();
    let cv_sum: f64 = levels.iter().map(|l| l.cv).sum();
    Ok(SubsetEstimate {
        p,
        cv: (p > 0.0).then(|| cv2.sqrt()),
        cv_upper: (p > 0.0).then_some(cv_sum),
        levels,
        evaluations,
        converged,
    })
}

/// γ of Au & Beck (2001) eq. (29): 2 Σ_{τ=1}^{ns−1} (1 − τ/ns) ρ(τ), ρ the
/// autocorrelation of the indicator `inside` along chains of length `len` (chain-major),
/// estimated over all chains; 0 for chains of length 1 or a degenerate indicator.
fn chain_gamma(inside: &[bool], len: usize, p: f64) -> f64 {
    if len < 2 || !(p > 0.0 && p < 1.0) {
        return 0.0;
    }
    let chains = inside.len() / len;
    let r0 = p * (1.0 - p);
    let mut gamma = 0.0;
    for tau in 1..len {
        let mut s = 0.0;
        for c in 0..chains {
            let ch = &inside[c * len..(c + 1) * len];
            for l in 0..len - tau {
                if ch[l] && ch[l + tau] {
                    s += 1.0;
                }
            }
        }
        let r = s / (inside.len() - tau * chains) as f64 - p * p;
        gamma += 2.0 * (1.0 - tau as f64 / len as f64) * r / r0;
    }
    gamma.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uq::dist::std_normal_cdf;

    /// g(z) = Σ z_j / √d: standard normal, so P(g > β) = 1 − Φ(β) exactly.
    fn linear(z: &[Vec<f64>]) -> Result<Vec<f64>, ()> {
        Ok(z.iter()
            .map(|x| x.iter().sum::<f64>() / (x.len() as f64).sqrt())
            .collect())
    }

    #[test]
    fn subset_simulation_finds_a_1e_4_probability_within_its_reported_cv() {
        // β = 3.719: p = 1.0e-4. Over 20 seeds: the mean estimate within 3 standard errors
        // of p, the reported CV within a factor 1.6 of the CV observed across the seeds,
        // and at least 16 of the 20 estimates within 2 reported CVs of p.
        let beta = 3.719;
        let exact = 1.0 - std_normal_cdf(beta);
        let opts = SubsetOptions {
            samples_per_level: 500,
            ..Default::default()
        };
        let runs: Vec<SubsetEstimate> = (1..=20)
            .map(|seed| subset_simulation(10, beta, &opts, seed, linear).unwrap())
            .collect();
        let ps: Vec<f64> = runs.iter().map(|r| r.p).collect();
        let mean = ps.iter().sum::<f64>() / 20.0;
        let sd = (ps.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / 19.0).sqrt();
        let reported = runs.iter().map(|r| r.cv.unwrap()).sum::<f64>() / 20.0;
        let observed = sd / exact;
        assert!(
            (mean - exact).abs() < 3.0 * sd / 20f64.sqrt(),
            "mean {mean:.3e} vs exact {exact:.3e} (sd {sd:.2e})"
        );
        assert!(
            reported / observed < 1.6 && observed / reported < 1.6,
            "reported cv {reported:.3} vs observed {observed:.3}"
        );
        let within = runs
            .iter()
            .filter(|r| (r.p - exact).abs() < 2.0 * r.cv.unwrap() * exact)
            .count();
        assert!(within >= 16, "{within} of 20 within 2 cv");
        // 1e-4 = p0^4: four levels (a fifth when the fourth falls just short).
        assert!(runs
            .iter()
            .all(|r| r.converged && (4..=5).contains(&r.levels.len())));
        // The cost: ~N (1 + 3 (1 − p0)) evaluations against the ~10^5 / cv² plain Monte
        // Carlo needs for the same cv.
        assert!(runs.iter().all(|r| r.evaluations <= 500 + 4 * 450));
    }

    #[test]
    fn a_probability_that_plain_monte_carlo_resolves_is_its_level_0_fraction() {
        // P(g > 1) = 0.159 > p0: one level, the Monte Carlo fraction, cv √((1 − p)/(N p)).
        let opts = SubsetOptions {
            samples_per_level: 1000,
            ..Default::default()
        };
        let r = subset_simulation(3, 1.0, &opts, 4, linear).unwrap();
        assert_eq!(r.levels.len(), 1);
        assert_eq!(r.evaluations, 1000);
        let want = ((1.0 - r.p) / (1000.0 * r.p)).sqrt();
        assert!((r.cv.unwrap() - want).abs() < 1e-12);
        assert!((r.p - (1.0 - std_normal_cdf(1.0))).abs() < 3.0 * want * r.p);
    }

    #[test]
    fn the_same_seed_gives_the_same_estimate_and_batches() {
        let opts = SubsetOptions {
            samples_per_level: 100,
            ..Default::default()
        };
        let mut sizes = Vec::new();
        let a = subset_simulation(2, 3.0, &opts, 9, |z| {
            sizes.push(z.len());
            linear(z)
        })
        .unwrap();
        let b = subset_simulation(2, 3.0, &opts, 9, linear).unwrap();
        assert_eq!(a.p, b.p);
        assert_eq!(a.evaluations, b.evaluations);
        assert_eq!(sizes[0], 100, "level 0 is one batch");
        assert!(
            sizes[1..].iter().all(|&s| s <= 10),
            "then one chain step per batch"
        );
    }

    #[test]
    fn options_that_do_not_make_whole_chains_are_refused() {
        let mut v = Validator::new();
        SubsetOptions {
            samples_per_level: 105,
            p0: 0.1,
            max_levels: 0,
        }
        .validate(&mut v);
        let fields: Vec<String> = v.into_errors().into_iter().map(|e| e.field).collect();
        assert_eq!(fields, ["p0", "max_levels"]);
    }
}

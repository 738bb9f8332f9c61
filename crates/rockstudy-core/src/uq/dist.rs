//! Parameter distributions of a fleet (`uncertain` in a spec) and the Gaussian copula that
//! correlates them: each maps a point of the unit cube to parameter values by its inverse
//! CDF, so Latin hypercube and Saltelli designs are drawn once, in the cube.

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

use crate::error::Validator;

/// One parameter's distribution. `mean` / `mode` default to the nominal value of the
/// parameter (the spec's vehicle or track), so `{dist: "normal", sd: 2500}` is "the
/// nominal car with a spread".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "dist", rename_all = "snake_case", deny_unknown_fields)]
pub enum Distribution {
    /// Normal, truncated at the parameter's physical bound (see [`Marginal::value`]).
    Normal {
        #[serde(default)]
        mean: Option<f64>,
        sd: f64,
    },
    Uniform {
        low: f64,
        high: f64,
    },
    /// Lognormal with the given mean and standard deviation of the parameter itself.
    Lognormal {
        #[serde(default)]
        mean: Option<f64>,
        sd: f64,
    },
    Triangular {
        low: f64,
        #[serde(default)]
        mode: Option<f64>,
        high: f64,
    },
}

/// A distribution with its nominal value resolved: what turns u ∈ (0, 1) into a value.
#[derive(Debug, Clone, PartialEq)]
pub struct Marginal {
    pub dist: Distribution,
    pub nominal: f64,
    /// Lowest physical value of the parameter (0; a positive one a small fraction of its
    /// nominal value): normal deviates below it are set to it.
    pub floor: f64,
}

impl Distribution {
    /// Check the parameters; `nominal` is the parameter's nominal value.
    pub fn validate(&self, nominal: f64, v: &mut Validator) {
        let finite = |v: &mut Validator, f: &str, x: f64| {
            if !x.is_finite() {
                v.error(f, format!("must be a finite number, got {x}"));
            }
        };
        match *self {
            Distribution::Normal { mean, sd } | Distribution::Lognormal { mean, sd } => {
                if let Some(m) = mean {
                    finite(v, "mean", m);
                }
                let m = mean.unwrap_or(nominal);
                if !(sd.is_finite() && sd > 0.0) {
                    v.error("sd", format!("must be a finite number > 0, got {sd}"));
                }
                if matches!(self, Distribution::Lognormal { .. }) && !(m > 0.0) {
                    v.error("mean", format!("a lognormal needs a mean > 0, got {m}"));
                }
            }
            Distribution::Uniform { low, high } => {
                finite(v, "low", low);
                finite(v, "high", high);
                if low >= high {
                    v.error("high", format!("must be > low ({low}), got {high}"));
                }
            }
            Distribution::Triangular { low, mode, high } => {
                finite(v, "low", low);
                finite(v, "high", high);
                if low >= high {
                    v.error("high", format!("must be > low ({low}), got {high}"));
                }
                let c = mode.unwrap_or(nominal);
                if !(low..=high).contains(&c) {
                    v.error(
                        "mode",
                        format!("must lie in [low, high] = [{low}, {high}], got {c}"),
                    );
                }
            }
        }
    }

    /// The same spread about a nominal value moved by `delta` (an `optimize` candidate's
    /// fleet): explicit means, modes and bounds move with it; defaults follow the nominal
    /// value anyway.
    pub fn shifted(&self, delta: f64) -> Self {
        match *self {
            Distribution::Normal { mean, sd } => Distribution::Normal {
                mean: mean.map(|m| m + delta),
                sd,
            },
            Distribution::Lognormal { mean, sd } => Distribution::Lognormal {
                mean: mean.map(|m| m + delta),
                sd,
            },
            Distribution::Uniform { low, high } => Distribution::Uniform {
                low: low + delta,
                high: high + delta,
            },
            Distribution::Triangular { low, mode, high } => Distribution::Triangular {
                low: low + delta,
                mode: mode.map(|m| m + delta),
                high: high + delta,
            },
        }
    }

    /// The smallest and largest value the distribution can give (before the floor).
    pub fn support(&self, nominal: f64) -> (f64, f64) {
        match *self {
            Distribution::Normal { .. } => (f64::NEG_INFINITY, f64::INFINITY),
            Distribution::Lognormal { .. } => (0.0, f64::INFINITY),
            Distribution::Uniform { low, high } | Distribution::Triangular { low, high, .. } => {
                let _ = nominal;
                (low, high)
            }
        }
    }
}

impl Marginal {
    /// The value at probability `u` ∈ (0, 1) (inverse CDF), floored at the physical bound.
    pub fn value(&self, u: f64) -> f64 {
        self.raw(u).max(self.floor)
    }

    /// Whether the deviate at `u` lies below the physical bound (and was set to it).
    pub fn floored(&self, u: f64) -> bool {
        self.raw(u) < self.floor
    }

    fn raw(&self, u: f64) -> f64 {
        let u = u.clamp(1e-12, 1.0 - 1e-12);
        match self.dist {
            Distribution::Normal { mean, sd } => {
                mean.unwrap_or(self.nominal) + sd * std_normal_inv(u)
            }
            Distribution::Uniform { low, high } => low + u * (high - low),
            Distribution::Lognormal { mean, sd } => {
                // Mean m and sd s of X = e^Y: σ² = ln(1 + s²/m²), μ = ln m − σ²/2.
                let m = mean.unwrap_or(self.nominal);
                let s2 = (1.0 + (sd / m).powi(2)).ln();
                (m.ln() - 0.5 * s2 + s2.sqrt() * std_normal_inv(u)).exp()
            }
            Distribution::Triangular { low, mode, high } => {
                let c = mode.unwrap_or(self.nominal);
                let fc = (c - low) / (high - low);
                if u < fc {
                    low + (u * (high - low) * (c - low)).sqrt()
                } else {
                    high - ((1.0 - u) * (high - low) * (high - c)).sqrt()
                }
            }
        }
    }
}

/// Φ⁻¹(u) of the standard normal.
pub fn std_normal_inv(u: f64) -> f64 {
    Normal::standard().inverse_cdf(u)
}

/// Φ(z) of the standard normal.
pub fn std_normal_cdf(z: f64) -> f64 {
    Normal::standard().cdf(z)
}

/// Rank correlations of pairs of parameters (Gaussian copula): `{"f_t,k": 0.5}`-style
/// keys are awkward in JSON, so a list of `{between: [a, b], rho}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Correlation {
    pub between: [String; 2],
    /// Correlation of the normal scores (Gaussian copula), in (−1, 1).
    pub rho: f64,
}

/// The Cholesky factor of the copula's correlation matrix over `names` (in order), or
/// the error messages (field, message) that make it invalid.
pub fn copula_factor(
    names: &[&str],
    correlations: &[Correlation],
) -> Result<Option<DMatrix<f64>>, Vec<(String, String)>> {
    if correlations.is_empty() {
        return Ok(None);
    }
    let d = names.len();
    let mut r = DMatrix::<f64>::identity(d, d);
    let mut errors = Vec::new();
    for (i, c) in correlations.iter().enumerate() {
        let field = format!("correlations[{i}]");
        let idx = |n: &str| names.iter().position(|x| *x == n);
        match (idx(&c.between[0]), idx(&c.between[1])) {
            (Some(a), Some(b)) if a != b => {
                if !(c.rho.is_finite() && c.rho > -1.0 && c.rho < 1.0) {
                    errors.push((
                        format!("{field}.rho"),
                        format!("must lie strictly between -1 and 1, got {}", c.rho),
                    ));
                } else {
                    r[(a, b)] = c.rho;
                    r[(b, a)] = c.rho;
                }
            }
            (Some(_), Some(_)) => errors.push((
                format!("{field}.between"),
                "a parameter is not correlated with itself".into(),
            )),
            _ => errors.push((
                format!("{field}.between"),
                format!(
                    "both must be uncertain parameters (one of {}), got {:?}",
                    names.join(", "),
                    c.between
                ),
            )),
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    match r.clone().cholesky() {
        Some(ch) => Ok(Some(ch.l())),
        None => Err(vec![(
            "correlations".into(),
            "the correlation matrix is not positive definite".into(),
        )]),
    }
}

/// Correlate a point of the unit cube through the copula (identity without one).
pub fn correlate(u: &[f64], l: Option<&DMatrix<f64>>) -> Vec<f64> {
    let Some(l) = l else {
        return u.to_vec();
    };
    let z: Vec<f64> = u
        .iter()
        .map(|x| std_normal_inv(x.clamp(1e-12, 1.0 - 1e-12)))
        .collect();
    (0..u.len())
        .map(|i| std_normal_cdf((0..=i).map(|j| l[(i, j)] * z[j]).sum()))
        .collect()
}

/// The named marginals of a spec's `uncertain` map, in name order.
pub type Marginals = BTreeMap<String, Marginal>;

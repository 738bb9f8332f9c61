//! The PSD conventions a result can be reported in, and the factors between them.

use serde::{Deserialize, Serialize};

/// A PSD convention: sidedness, frequency unit and normalization.
///
/// The library computes every PSD in [`PsdConvention::Seed`]; the other variants are for
/// reporting. With W the white-noise intensity (E[w(t) w(t+τ)] = W δ(τ)), S a PSD in the
/// seed convention evaluated at ω [rad/s], and f = ω / 2π in Hz:
///
/// | convention | value at the same physical frequency | white-noise level | variance |
/// |---|---|---|---|
/// | `Seed` | S(ω) | W | (1/2π) ∫_{−∞}^{∞} S dω = (1/π) ∫_0^∞ S dω |
/// | `TwoSidedPerRadS` | Φ(ω) = S(ω) / 2π | W / 2π | ∫_{−∞}^{∞} Φ dω |
/// | `OneSidedPerRadS` | G(ω) = S(ω) / π | W / π | ∫_0^∞ G dω |
/// | `OneSidedPerHz` | G(f) = 2 S(2πf) | 2 W | ∫_0^∞ G df |
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum PsdConvention {
    /// Two-sided, per rad/s, S(ω) = ∫ R(τ) e^(−jωτ) dτ (the seed's eqs. 3.8–3.9); the
    /// library's own convention.
    #[default]
    Seed,
    /// Two-sided, per rad/s, normalized: Φ(ω) = (1/2π) ∫ R(τ) e^(−jωτ) dτ.
    TwoSidedPerRadS,
    /// One-sided (ω ≥ 0), per rad/s.
    OneSidedPerRadS,
    /// One-sided (f ≥ 0), per Hz.
    OneSidedPerHz,
}

impl PsdConvention {
    /// Factor that turns a seed-convention PSD value into this convention's value at the same
    /// physical frequency (for `OneSidedPerHz`, evaluate the seed PSD at ω = 2πf).
    pub fn scale_from_seed(self) -> f64 {
        match self {
            PsdConvention::Seed => 1.0,
            PsdConvention::TwoSidedPerRadS => 1.0 / (2.0 * std::f64::consts::PI),
            PsdConvention::OneSidedPerRadS => 1.0 / std::f64::consts::PI,
            PsdConvention::OneSidedPerHz => 2.0,
        }
    }

    /// Flat PSD level, in this convention, of white noise of intensity `w`
    /// (E[w(t) w(t+τ)] = w δ(τ)).
    pub fn white_noise_level(self, w: f64) -> f64 {
        w * self.scale_from_seed()
    }

    /// Frequency in rad/s at which to evaluate a seed-convention PSD for the abscissa `x` of
    /// this convention (`x` in Hz for `OneSidedPerHz`, in rad/s otherwise).
    pub fn omega_of(self, x: f64) -> f64 {
        match self {
            PsdConvention::OneSidedPerHz => 2.0 * std::f64::consts::PI * x,
            _ => x,
        }
    }
}

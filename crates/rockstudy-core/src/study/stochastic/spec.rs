//! The inputs of a `stochastic` study: the track PSD, the frequency grid, the spec and
//! what it shares with `stochastic_optimize` (model, convention, peak range).

use serde::{Deserialize, Serialize};

use crate::error::Validator;
use crate::linearize::LinearizeOptions;
use crate::lyapunov::PsdConvention;
use crate::params::VehicleParams;
use crate::spec::ModelKind;
use crate::study::sweep::SpeedRange;
use crate::track_psd::{
    PsdChannel, TrackPsd, A_PER_MPH, B_ALIGNMENT, B_CROSS_LEVEL, B_VERTICAL, OMEGA_C_PER_MPH,
    OMEGA_S_PER_MPH,
};

/// Track irregularity spectrum, eq. 3.7 with App. VIII's speed-dependent constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TrackPsdSpec {
    /// Periodicity factor h: 1 = random only (eq. 3.6), small = strong periodic peak.
    #[schemars(range(min = 1e-3, max = 10.0))]
    pub h: f64,
    /// A = a_per_mph · V [in²·rad/s].
    #[schemars(range(min = 0.0, max = 1.0))]
    pub a_per_mph: f64,
    /// Ω_C = omega_c_per_mph · V [rad/s].
    #[schemars(range(min = 1e-3, max = 10.0))]
    pub omega_c_per_mph: f64,
    /// Ω_S = omega_s_per_mph · V [rad/s].
    #[schemars(range(min = 1e-3, max = 10.0))]
    pub omega_s_per_mph: f64,
}

impl Default for TrackPsdSpec {
    fn default() -> Self {
        Self {
            h: 0.05,
            a_per_mph: A_PER_MPH,
            omega_c_per_mph: OMEGA_C_PER_MPH,
            omega_s_per_mph: OMEGA_S_PER_MPH,
        }
    }
}

impl TrackPsdSpec {
    pub fn validate(&self, v: &mut Validator) {
        v.range("h", self.h, 1e-3, 10.0);
        v.range("a_per_mph", self.a_per_mph, 0.0, 1.0);
        v.range("omega_c_per_mph", self.omega_c_per_mph, 1e-3, 10.0);
        v.range("omega_s_per_mph", self.omega_s_per_mph, 1e-3, 10.0);
    }

    /// The three channels at `speed_mph`.
    pub fn at_speed(&self, speed_mph: f64) -> TrackPsd {
        let ch = |b| PsdChannel {
            a: self.a_per_mph * speed_mph,
            b,
            omega_c: self.omega_c_per_mph * speed_mph,
            omega_s: self.omega_s_per_mph * speed_mph,
            h: self.h,
        };
        TrackPsd {
            cross_level: ch(B_CROSS_LEVEL),
            vertical: ch(B_VERTICAL),
            alignment: ch(B_ALIGNMENT),
        }
    }
}

/// Spacing of a frequency grid.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Spacing {
    #[default]
    Linear,
    Log,
}

/// Frequency grid of the response PSD [rad/s].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct FrequencyGrid {
    #[schemars(range(min = 1e-4, max = 1e4))]
    pub from_rad_s: f64,
    #[schemars(range(min = 1e-4, max = 1e4))]
    pub to_rad_s: f64,
    pub points: usize,
    pub spacing: Spacing,
}

impl Default for FrequencyGrid {
    fn default() -> Self {
        Self {
            from_rad_s: 0.05,
            to_rad_s: 25.0,
            points: 500,
            spacing: Spacing::Linear,
        }
    }
}

impl FrequencyGrid {
    fn validate(&self, v: &mut Validator) {
        v.range("from_rad_s", self.from_rad_s, 1e-4, 1e4);
        v.range("to_rad_s", self.to_rad_s, 1e-4, 1e4);
        if self.to_rad_s <= self.from_rad_s {
            v.error(
                "to_rad_s",
                format!("must be > from_rad_s ({})", self.from_rad_s),
            );
        }
        if !(2..=20_000).contains(&self.points) {
            v.error(
                "points",
                format!("must be between 2 and 20000, got {}", self.points),
            );
        }
    }

    pub fn omegas(&self) -> Vec<f64> {
        let n = self.points.max(2);
        (0..n)
            .map(|i| {
                let u = i as f64 / (n - 1) as f64;
                match self.spacing {
                    Spacing::Linear => self.from_rad_s + u * (self.to_rad_s - self.from_rad_s),
                    Spacing::Log => self.from_rad_s * (self.to_rad_s / self.from_rad_s).powf(u),
                }
            })
            .collect()
    }
}

/// `kind: "stochastic"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StochasticSpec {
    #[serde(default = "scm")]
    pub model: ModelKind,
    #[serde(default)]
    #[schemars(range(min = 0.5, max = 150.0))]
    pub speed_mph: Option<f64>,
    #[serde(default)]
    pub speeds_mph: Option<SpeedRange>,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track_psd: TrackPsdSpec,
    #[serde(default)]
    pub frequency: FrequencyGrid,
    #[serde(default = "default_convention")]
    pub convention: PsdConvention,
    /// Frequency range [rad/s] of `peak`: where the exact maximum of S_θc is sought.
    #[serde(default = "default_peak_range")]
    pub peak_range_rad_s: [f64; 2],
    #[serde(default)]
    pub linearization: LinearizeOptions,
}

pub(crate) fn scm() -> ModelKind {
    ModelKind::Scm
}

pub(super) fn default_convention() -> PsdConvention {
    PsdConvention::OneSidedPerRadS
}

/// 1–9 rad/s: the frequencies at which the App. VIII listing evaluates the response PSD
/// (subroutine ALIA, OS = 1 to 9 in steps of 0.2), around the 3.5–4 rad/s rocking mode.
/// Below it the car follows the cross level quasi-statically (S_θc → S_Zcr(0)/W_B²), which
/// is no rocking: with h = 1 that plateau would otherwise be the "peak".
pub(super) fn default_peak_range() -> [f64; 2] {
    [1.0, 9.0]
}

pub(super) fn validate_peak_range(v: &mut Validator, range: [f64; 2]) {
    let [lo, hi] = range;
    v.range("peak_range_rad_s", lo, 1e-4, 1e4);
    v.range("peak_range_rad_s", hi, 1e-4, 1e4);
    if lo.is_finite() && hi.is_finite() && lo >= hi {
        v.error(
            "peak_range_rad_s",
            format!("must be [lo, hi] with lo < hi, got [{lo}, {hi}]"),
        );
    }
}

pub(super) fn validate_common(
    v: &mut Validator,
    model: ModelKind,
    vehicle: &VehicleParams,
    track_psd: &TrackPsdSpec,
    frequency: &FrequencyGrid,
    lin: &LinearizeOptions,
) {
    if model != ModelKind::Scm {
        v.error(
            "model",
            "stochastic studies use the single configuration model: must be \"scm\"",
        );
    }
    v.nested("vehicle", |v| vehicle.validate(v));
    v.nested("track_psd", |v| track_psd.validate(v));
    v.nested("frequency", |v| frequency.validate(v));
    v.nested("linearization", |v| lin.validate(v));
}

impl StochasticSpec {
    pub fn validate(&self, v: &mut Validator) {
        validate_common(
            v,
            self.model,
            &self.vehicle,
            &self.track_psd,
            &self.frequency,
            &self.linearization,
        );
        validate_peak_range(v, self.peak_range_rad_s);
        match (self.speed_mph, &self.speeds_mph) {
            (Some(s), None) => v.range("speed_mph", s, 0.5, 150.0),
            (None, Some(r)) => v.nested("speeds_mph", |v| r.validate(v)),
            (None, None) => v.error(
                "speed_mph",
                "give speed_mph (one speed) or speeds_mph (a range)",
            ),
            (Some(_), Some(_)) => v.error(
                "speeds_mph",
                "give either speed_mph or speeds_mph, not both",
            ),
        }
    }

    pub fn total_simulations(&self) -> u64 {
        match &self.speeds_mph {
            Some(r) if self.speed_mph.is_none() => r.len() as u64,
            _ => 1,
        }
    }
}

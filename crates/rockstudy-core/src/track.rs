//! Periodic track input of the deterministic models (§3.2, eq. 5.8).
//!
//! Half-staggered jointed rails: the right rail joint falls at mid-length of the left rail.
//! A vehicle at speed v sees one rail length 2L every 2L/v seconds, so the fundamental
//! excitation frequency is ω = π v / L (§3.2; 0.2363 rad/s per mph for 39-ft rails).

use serde::{Deserialize, Serialize};

use crate::error::Validator;

/// Inches per second in one mile per hour.
pub const IN_PER_S_PER_MPH: f64 = 17.6;

/// Shape of the rail profile over one rail length.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TrackShape {
    /// Rectified sine rails, eq. 5.8.
    #[default]
    RectifiedSine,
    /// Truncated Fourier series of the rectified sine (§3.2), `harmonics` terms.
    Fourier,
    /// User samples in `profile`.
    Profile,
}

/// Samples of a measured rail profile over one rail length, equally spaced in distance,
/// periodic (the sample after the last is the first).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ProfileSamples {
    /// Right rail vertical Z_R [in].
    pub z_r_in: Vec<f64>,
    /// Left rail vertical Z_L [in].
    pub z_l_in: Vec<f64>,
    /// Alignment Y [in] (used for both rails; optional, zero if absent).
    #[serde(default)]
    pub y_in: Vec<f64>,
}

/// Alignment input added to the rails' lateral positions.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Alignment {
    /// Only `alignment_in` (eq. 5.8 form; 0 by default).
    #[default]
    None,
    /// The App. II listing's fundamental alignment Y = 0.1·(Z0/0.75)·cos ωt on both rails,
    /// opposite in sign to the fundamental of Z_R − Z_L (its garbled `+.5` read as `*.5`;
    /// docs/MODEL.md §3).
    ListingApp2,
}

impl Alignment {
    fn is_none(&self) -> bool {
        *self == Alignment::None
    }
}

/// Track input spec (`track` in a study spec).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TrackSpec {
    /// Rail length 2L [ft].
    #[schemars(range(min = 1.0, max = 1000.0))]
    pub rail_length_ft: f64,
    /// Joint dip Z_R0 = Z_L0 of eq. 5.8 [in].
    #[schemars(range(min = 0.0, max = 6.0))]
    pub cross_level_in: f64,
    /// Right rail amplitude Z_R0 [in], overriding `cross_level_in` for the right rail.
    #[schemars(range(min = 0.0, max = 6.0))]
    pub right_rail_in: Option<f64>,
    /// Left rail amplitude Z_L0 [in], overriding `cross_level_in` for the left rail.
    #[schemars(range(min = 0.0, max = 6.0))]
    pub left_rail_in: Option<f64>,
    /// Alignment amplitude Y_R0 = Y_L0 of eq. 5.8 [in].
    #[schemars(range(min = 0.0, max = 6.0))]
    pub alignment_in: f64,
    /// Profile shape.
    pub shape: TrackShape,
    /// Number of harmonics of the Fourier form (shape = fourier).
    pub harmonics: usize,
    /// Measured profile (shape = profile).
    pub profile: Option<ProfileSamples>,
    /// Extra alignment input (`"listing_app2"`: the App. II listing's); none by default.
    #[serde(skip_serializing_if = "Alignment::is_none")]
    pub alignment: Alignment,
}

impl Default for TrackSpec {
    fn default() -> Self {
        Self {
            rail_length_ft: 39.0,
            cross_level_in: 0.75,
            right_rail_in: None,
            left_rail_in: None,
            alignment_in: 0.0,
            shape: TrackShape::RectifiedSine,
            harmonics: 3,
            profile: None,
            alignment: Alignment::None,
        }
    }
}

impl TrackSpec {
    pub fn validate(&self, v: &mut Validator) {
        v.range("rail_length_ft", self.rail_length_ft, 1.0, 1000.0);
        v.range("cross_level_in", self.cross_level_in, 0.0, 6.0);
        if let Some(x) = self.right_rail_in {
            v.range("right_rail_in", x, 0.0, 6.0);
        }
        if let Some(x) = self.left_rail_in {
            v.range("left_rail_in", x, 0.0, 6.0);
        }
        v.range("alignment_in", self.alignment_in, 0.0, 6.0);
        if self.shape == TrackShape::Fourier && !(1..=200).contains(&self.harmonics) {
            v.error(
                "harmonics",
                format!("must be between 1 and 200, got {}", self.harmonics),
            );
        }
        match (&self.profile, self.shape) {
            (None, TrackShape::Profile) => {
                v.error("profile", "required when shape is \"profile\"");
            }
            (Some(p), _) => v.nested("profile", |v| {
                let n = p.z_r_in.len();
                if !(4..=100_000).contains(&n) {
                    v.error(
                        "z_r_in",
                        format!("must have between 4 and 100000 samples, got {n}"),
                    );
                }
                if p.z_l_in.len() != n {
                    v.error(
                        "z_l_in",
                        format!(
                            "must have as many samples as z_r_in ({n}), got {}",
                            p.z_l_in.len()
                        ),
                    );
                }
                if !p.y_in.is_empty() && p.y_in.len() != n {
                    v.error(
                        "y_in",
                        format!("must be empty or have {n} samples, got {}", p.y_in.len()),
                    );
                }
                for (name, s) in [
                    ("z_r_in", &p.z_r_in),
                    ("z_l_in", &p.z_l_in),
                    ("y_in", &p.y_in),
                ] {
                    if let Some(i) = s.iter().position(|x| !x.is_finite() || x.abs() > 12.0) {
                        v.error(
                            &format!("{name}[{i}]"),
                            format!("must be a finite number between -12 and 12, got {}", s[i]),
                        );
                    }
                }
            }),
            _ => {}
        }
    }

    /// Rail length 2L [in].
    pub fn rail_length_in(&self) -> f64 {
        self.rail_length_ft * 12.0
    }

    /// Fundamental excitation frequency ω = π v / L [rad/s] at `speed_mph`.
    pub fn omega(&self, speed_mph: f64) -> f64 {
        2.0 * std::f64::consts::PI * speed_mph * IN_PER_S_PER_MPH / self.rail_length_in()
    }

    /// Speed [mph] at which the fundamental frequency is `omega` [rad/s].
    pub fn speed_mph(&self, omega: f64) -> f64 {
        omega * self.rail_length_in() / (2.0 * std::f64::consts::PI * IN_PER_S_PER_MPH)
    }

    /// The input as a function of time at `speed_mph`.
    pub fn at_speed(&self, speed_mph: f64) -> RailInput {
        let omega = self.omega(speed_mph);
        let z_r0 = self.right_rail_in.unwrap_or(self.cross_level_in);
        let z_l0 = self.left_rail_in.unwrap_or(self.cross_level_in);
        let kind = match (self.shape, &self.profile) {
            (TrackShape::Profile, Some(p)) => InputKind::Profile(p.clone()),
            (TrackShape::Fourier, _) => InputKind::Fourier(self.harmonics),
            _ => InputKind::RectifiedSine,
        };
        let y_fund = match self.alignment {
            Alignment::None => 0.0,
            // App. II: XY = 0.1·cos(ωt) for ZR, ZL built on Z0 = 0.75 in.
            Alignment::ListingApp2 => 0.1 * 0.5 * (z_r0 + z_l0) / 0.75,
        };
        RailInput {
            omega,
            z_r0,
            z_l0,
            y0: self.alignment_in,
            y_fund,
            kind,
            last: std::cell::Cell::new((f64::NAN, RailState::default())),
            anchor: std::cell::Cell::new((f64::NAN, 0.0, 1.0)),
        }
    }
}

#[derive(Debug, Clone)]
enum InputKind {
    RectifiedSine,
    Fourier(usize),
    Profile(ProfileSamples),
    /// Samples in time (a realization of a random track), linearly interpolated.
    Time(std::sync::Arc<TimeSamples>),
}

/// Rail inputs sampled in time at a fixed step (random track realizations).
#[derive(Debug, Clone, PartialEq)]
pub struct TimeSamples {
    pub dt: f64,
    pub z_r: Vec<f64>,
    pub z_l: Vec<f64>,
    pub y_r: Vec<f64>,
    pub y_l: Vec<f64>,
}

/// Linear interpolation of samples at step `dt` (held at the ends), and the slope.
fn interp_time(s: &[f64], dt: f64, t: f64) -> (f64, f64) {
    if s.is_empty() {
        return (0.0, 0.0);
    }
    let mut x = (t / dt).max(0.0);
    if (x - x.round()).abs() < KINK_SNAP {
        x = x.round();
    }
    let i = (x.floor() as usize).min(s.len() - 1);
    if i + 1 >= s.len() {
        return (s[s.len() - 1], 0.0);
    }
    let frac = x - i as f64;
    (s[i] + (s[i + 1] - s[i]) * frac, (s[i + 1] - s[i]) / dt)
}

/// Rail displacements and velocities at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RailState {
    /// Right rail vertical Z_R [in] and its rate.
    pub z_r: f64,
    pub dz_r: f64,
    /// Left rail vertical Z_L [in] and its rate.
    pub z_l: f64,
    pub dz_l: f64,
    /// Right and left rail lateral Y_R, Y_L [in] and rates.
    pub y_r: f64,
    pub dy_r: f64,
    pub y_l: f64,
    pub dy_l: f64,
}

impl RailState {
    /// Alignment input Y = (Y_R + Y_L)/2 (§3.2) and its rate.
    pub fn y(&self) -> (f64, f64) {
        (0.5 * (self.y_r + self.y_l), 0.5 * (self.dy_r + self.dy_l))
    }

    /// Cross level Z_cr = (Z_R − Z_L)/2 (eq. 3.13).
    pub fn cross_level(&self) -> f64 {
        0.5 * (self.z_r - self.z_l)
    }
}

/// Rail accelerations at one instant (between kinks) [in/s²].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RailAccel {
    pub z_r: f64,
    pub z_l: f64,
    pub y_r: f64,
    pub y_l: f64,
}

/// Relative distance to a kink within which an instant counts as the kink itself.
const KINK_SNAP: f64 = 1e-9;

/// Periodic rail input at a fixed speed.
#[derive(Debug, Clone)]
pub struct RailInput {
    /// Fundamental frequency ω [rad/s].
    pub omega: f64,
    z_r0: f64,
    z_l0: f64,
    y0: f64,
    /// Amplitude of the App. II fundamental alignment input [in] (0 = none).
    y_fund: f64,
    kind: InputKind,
    /// Last evaluation: RK4 asks for each half step twice and for each step end twice
    /// (stage 4, then stage 1 of the next step), so this halves the trigonometry.
    last: std::cell::Cell<(f64, RailState)>,
    /// (φ, sin φ, cos φ) of the last directly computed phase φ = ωt/2: nearby phases are
    /// rotated from it ([`RailInput::sin_cos_half`]).
    anchor: std::cell::Cell<(f64, f64, f64)>,
}

/// Fourier series of |sin(ωt/2)| (left = false) or |cos(ωt/2)| (left = true), eqs. 3.2, 3.4.
fn rectified_fourier(omega: f64, t: f64, n_harm: usize, left: bool) -> (f64, f64) {
    let mut v = 1.0;
    let mut dv = 0.0;
    for n in 1..=n_harm {
        let nf = n as f64;
        let sign = if left && n % 2 == 1 { -1.0 } else { 1.0 };
        let a = -2.0 * sign / (4.0 * nf * nf - 1.0);
        let (s, c) = (nf * omega * t).sin_cos();
        v += a * c;
        dv -= a * nf * omega * s;
    }
    let scale = 2.0 / std::f64::consts::PI;
    (scale * v, scale * dv)
}

/// Second derivative in time of [`rectified_fourier`].
fn rectified_fourier_accel(omega: f64, t: f64, n_harm: usize, left: bool) -> f64 {
    let mut a = 0.0;
    for n in 1..=n_harm {
        let nf = n as f64;
        let sign = if left && n % 2 == 1 { -1.0 } else { 1.0 };
        let coef = -2.0 * sign / (4.0 * nf * nf - 1.0);
        a -= coef * nf * nf * omega * omega * (nf * omega * t).cos();
    }
    2.0 / std::f64::consts::PI * a
}

/// Periodic linear interpolation of `s` at phase `u` in [0, 1) of one period, and d/du.
fn interp_periodic(s: &[f64], u: f64) -> (f64, f64) {
    if s.is_empty() {
        return (0.0, 0.0);
    }
    let n = s.len();
    let mut x = u.rem_euclid(1.0) * n as f64;
    // At a sample (a kink) take the segment after it: rates are right-continuous.
    if (x - x.round()).abs() < KINK_SNAP * n as f64 {
        x = x.round() % n as f64;
    }
    let i = (x.floor() as usize).min(n - 1);
    let j = (i + 1) % n;
    let frac = x - i as f64;
    (s[i] + (s[j] - s[i]) * frac, (s[j] - s[i]) * n as f64)
}

impl RailInput {
    /// An input given by samples in time; `omega` is only a reference frequency.
    pub fn from_time_samples(samples: TimeSamples, omega: f64) -> Self {
        RailInput {
            omega,
            z_r0: 0.0,
            z_l0: 0.0,
            y0: 0.0,
            y_fund: 0.0,
            kind: InputKind::Time(std::sync::Arc::new(samples)),
            last: std::cell::Cell::new((f64::NAN, RailState::default())),
            anchor: std::cell::Cell::new((f64::NAN, 0.0, 1.0)),
        }
    }

    /// Rail state at time `t` [s]; t = 0 is a right-rail joint.
    #[inline]
    pub fn at(&self, t: f64) -> RailState {
        let (tl, state) = self.last.get();
        if tl == t {
            return state;
        }
        let state = self.eval(t);
        self.last.set((t, state));
        state
    }

    fn eval(&self, t: f64) -> RailState {
        let mut state = self.eval_profile(t);
        if self.y_fund != 0.0 {
            let (s, c) = (self.omega * t).sin_cos();
            state.y_r += self.y_fund * c;
            state.y_l += self.y_fund * c;
            state.dy_r -= self.y_fund * self.omega * s;
            state.dy_l -= self.y_fund * self.omega * s;
        }
        state
    }

    fn eval_profile(&self, t: f64) -> RailState {
        let half = 0.5 * self.omega;
        match &self.kind {
            InputKind::RectifiedSine => {
                // One sin_cos serves both rails: |cos φ| has derivative −sin φ · sgn(cos φ).
                let phi = half * t;
                let (s, c) = self.sin_cos_half(phi);
                // At a joint (φ a multiple of π/2) the kinked rail's rate is the one after
                // the joint (rising), whatever the rounding of sin_cos.
                // Nearest multiple of π/2 (φ ≥ 0 in a run: truncation is the floor, and
                // compiles to one instruction where `floor` and `round` are libm calls).
                let shifted = phi * std::f64::consts::FRAC_2_PI + 0.5;
                let q = if shifted >= 0.0 {
                    (shifted as i64) as f64
                } else {
                    shifted.floor()
                };
                let at_joint =
                    (phi - q * std::f64::consts::FRAC_PI_2).abs() <= KINK_SNAP * phi.abs().max(1.0);
                let even = (q as i64).rem_euclid(2) == 0;
                let (sr, dsr) = if at_joint && even {
                    (0.0, 1.0)
                } else {
                    (s.abs(), c * s.signum())
                };
                let (sl, dsl) = if at_joint && !even {
                    (0.0, 1.0)
                } else {
                    (c.abs(), -s * c.signum())
                };
                RailState {
                    z_r: self.z_r0 * sr,
                    dz_r: self.z_r0 * dsr * half,
                    z_l: self.z_l0 * sl,
                    dz_l: self.z_l0 * dsl * half,
                    y_r: self.y0 * sr,
                    dy_r: self.y0 * dsr * half,
                    y_l: self.y0 * sl,
                    dy_l: self.y0 * dsl * half,
                }
            }
            InputKind::Fourier(n) => {
                let (fr, dfr) = rectified_fourier(self.omega, t, *n, false);
                let (fl, dfl) = rectified_fourier(self.omega, t, *n, true);
                RailState {
                    z_r: self.z_r0 * fr,
                    dz_r: self.z_r0 * dfr,
                    z_l: self.z_l0 * fl,
                    dz_l: self.z_l0 * dfl,
                    y_r: self.y0 * fr,
                    dy_r: self.y0 * dfr,
                    y_l: self.y0 * fl,
                    dy_l: self.y0 * dfl,
                }
            }
            InputKind::Time(ts) => {
                let (z_r, dz_r) = interp_time(&ts.z_r, ts.dt, t);
                let (z_l, dz_l) = interp_time(&ts.z_l, ts.dt, t);
                let (y_r, dy_r) = interp_time(&ts.y_r, ts.dt, t);
                let (y_l, dy_l) = interp_time(&ts.y_l, ts.dt, t);
                RailState {
                    z_r,
                    dz_r,
                    z_l,
                    dz_l,
                    y_r,
                    dy_r,
                    y_l,
                    dy_l,
                }
            }
            InputKind::Profile(p) => {
                // One rail length per period 2π/ω.
                let u = t * self.omega / (2.0 * std::f64::consts::PI);
                let du = self.omega / (2.0 * std::f64::consts::PI);
                let (zr, dzr) = interp_periodic(&p.z_r_in, u);
                let (zl, dzl) = interp_periodic(&p.z_l_in, u);
                let (y, dy) = interp_periodic(&p.y_in, u);
                RailState {
                    z_r: zr,
                    dz_r: dzr * du,
                    z_l: zl,
                    dz_l: dzl * du,
                    y_r: y,
                    dy_r: dy * du,
                    y_l: y,
                    dy_l: dy * du,
                }
            }
        }
    }

    /// sin φ and cos φ, by rotating the anchor phase when φ is within 0.05 rad of it (a
    /// Taylor series to degree 8 in the difference: the error, below δ⁹/9! ≈ 5e-18, is
    /// under the rounding of sin_cos itself), else directly (and φ becomes the anchor). A
    /// run steps φ by ωh/4 at a time, so one sin_cos serves about a dozen evaluations.
    #[inline]
    fn sin_cos_half(&self, phi: f64) -> (f64, f64) {
        let (pa, sa, ca) = self.anchor.get();
        let d = phi - pa;
        if d.abs() <= 0.05 {
            let d2 = d * d;
            let sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)));
            let cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)));
            (sa * cd + ca * sd, ca * cd - sa * sd)
        } else {
            let (s, c) = phi.sin_cos();
            self.anchor.set((phi, s, c));
            (s, c)
        }
    }

    /// Rail accelerations at `t` (the second derivative between kinks; piecewise-linear
    /// inputs have none).
    pub fn accel(&self, t: f64) -> RailAccel {
        self.accel_with(t, &self.at(t))
    }

    /// [`RailInput::accel`] given the state `st` at `t` (which the rectified sine's
    /// accelerations are made of).
    #[inline]
    pub fn accel_with(&self, t: f64, st: &RailState) -> RailAccel {
        let half = 0.5 * self.omega;
        let mut a = match &self.kind {
            InputKind::RectifiedSine => {
                // Z = Z0|sin(ωt/2)| between joints: Z̈ = −(ω/2)² Z.
                let k = -half * half;
                let (fy_r, fy_l) = if self.y_fund != 0.0 {
                    let c = (self.omega * t).cos();
                    (self.y_fund * c, self.y_fund * c)
                } else {
                    (0.0, 0.0)
                };
                RailAccel {
                    z_r: k * st.z_r,
                    z_l: k * st.z_l,
                    y_r: k * (st.y_r - fy_r),
                    y_l: k * (st.y_l - fy_l),
                }
            }
            InputKind::Fourier(n) => {
                let (fr, fl) = (
                    rectified_fourier_accel(self.omega, t, *n, false),
                    rectified_fourier_accel(self.omega, t, *n, true),
                );
                RailAccel {
                    z_r: self.z_r0 * fr,
                    z_l: self.z_l0 * fl,
                    y_r: self.y0 * fr,
                    y_l: self.y0 * fl,
                }
            }
            InputKind::Profile(_) | InputKind::Time(_) => RailAccel::default(),
        };
        if self.y_fund != 0.0 {
            let c = (self.omega * t).cos();
            a.y_r -= self.y_fund * self.omega * self.omega * c;
            a.y_l -= self.y_fund * self.omega * self.omega * c;
        }
        a
    }

    /// The first kink of the rail velocities after `t` (a joint of the rectified sine, a
    /// sample of a profile); None for the smooth Fourier form and for time series.
    pub fn next_kink(&self, t: f64) -> Option<f64> {
        let spacing = match &self.kind {
            InputKind::RectifiedSine if self.z_r0 != 0.0 || self.z_l0 != 0.0 || self.y0 != 0.0 => {
                std::f64::consts::PI / self.omega
            }
            InputKind::Profile(p) => self.period() / p.z_r_in.len().max(1) as f64,
            // A sampled realization kinks at every sample, as densely as the dynamics are
            // stepped: steps straddle them (its slope changes are small by construction).
            _ => return None,
        };
        let k = (t / spacing + KINK_SNAP).floor() + 1.0;
        Some(k * spacing)
    }

    /// Period of the input [s].
    pub fn period(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.omega
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn omega_per_mph_matches_the_seed_for_39_ft_rails() {
        let t = TrackSpec::default();
        // §3.2: ω = 0.2363 v (mph).
        assert!((t.omega(1.0) - 0.2363).abs() < 5e-4, "{}", t.omega(1.0));
        assert!((t.speed_mph(t.omega(17.5)) - 17.5).abs() < 1e-12);
    }

    #[test]
    fn rectified_sine_rails_are_half_staggered() {
        let input = TrackSpec::default().at_speed(15.0);
        let s0 = input.at(0.0);
        assert!(s0.z_r.abs() < 1e-12);
        assert!((s0.z_l - 0.75).abs() < 1e-12);
        let s_half = input.at(input.period() / 2.0);
        assert!((s_half.z_r - 0.75).abs() < 1e-9);
        assert!(s_half.z_l.abs() < 1e-9);
    }

    #[test]
    fn fourier_series_converges_to_the_rectified_sine() {
        // §3.2: the cosine series of the rectified sine. Error of the truncated series
        // falls like 1/N (the rectified sine has corners), so the max error at N = 200
        // is < 0.5% of Z0, and the RMS error falls monotonically with N.
        let base = TrackSpec::default();
        let exact = base.at_speed(15.0);
        let mut last_rms = f64::INFINITY;
        for n in [1usize, 3, 10, 50, 200] {
            let four = TrackSpec {
                shape: TrackShape::Fourier,
                harmonics: n,
                ..base.clone()
            }
            .at_speed(15.0);
            let mut sum = 0.0;
            let mut max_err: f64 = 0.0;
            let m = 2000;
            for i in 0..m {
                let t = exact.period() * i as f64 / m as f64;
                let a = exact.at(t);
                let b = four.at(t);
                let err = (a.z_r - b.z_r).abs().max((a.z_l - b.z_l).abs());
                max_err = max_err.max(err);
                sum += err * err;
            }
            let rms = (sum / m as f64).sqrt();
            assert!(rms < last_rms, "rms error must fall with N: {rms} at N={n}");
            last_rms = rms;
            if n == 200 {
                assert!(max_err < 0.005 * 0.75, "max err {max_err}");
            }
        }
        // The leading coefficients printed in §3.2 (2/π, 2/3, 2/15, 2/35).
        let four = TrackSpec {
            shape: TrackShape::Fourier,
            harmonics: 3,
            ..base
        }
        .at_speed(15.0);
        let z0 = 0.75;
        let s = four.at(0.0);
        let expect_r =
            2.0 * z0 / std::f64::consts::PI * (1.0 - 2.0 / 3.0 - 2.0 / 15.0 - 2.0 / 35.0);
        let expect_l =
            2.0 * z0 / std::f64::consts::PI * (1.0 + 2.0 / 3.0 - 2.0 / 15.0 + 2.0 / 35.0);
        assert!((s.z_r - expect_r).abs() < 1e-12);
        assert!((s.z_l - expect_l).abs() < 1e-12);
    }

    #[test]
    fn velocities_are_the_derivatives_of_displacements() {
        for shape in [TrackShape::RectifiedSine, TrackShape::Fourier] {
            let input = TrackSpec {
                shape,
                alignment_in: 0.3,
                ..Default::default()
            }
            .at_speed(12.0);
            let h = 1e-6;
            for t in [0.1, 0.37, 1.3] {
                let a = input.at(t - h);
                let b = input.at(t + h);
                let s = input.at(t);
                assert!(((b.z_r - a.z_r) / (2.0 * h) - s.dz_r).abs() < 1e-5);
                assert!(((b.z_l - a.z_l) / (2.0 * h) - s.dz_l).abs() < 1e-5);
                assert!(((b.y_r - a.y_r) / (2.0 * h) - s.dy_r).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn a_sampled_profile_reproduces_its_samples() {
        let n = 64;
        let exact = TrackSpec::default().at_speed(15.0);
        let p = ProfileSamples {
            z_r_in: (0..n)
                .map(|i| exact.at(exact.period() * i as f64 / n as f64).z_r)
                .collect(),
            z_l_in: (0..n)
                .map(|i| exact.at(exact.period() * i as f64 / n as f64).z_l)
                .collect(),
            y_in: vec![],
        };
        let sampled = TrackSpec {
            shape: TrackShape::Profile,
            profile: Some(p),
            ..Default::default()
        }
        .at_speed(15.0);
        for i in 0..n {
            let t = exact.period() * i as f64 / n as f64;
            assert!((sampled.at(t).z_r - exact.at(t).z_r).abs() < 1e-9);
        }
        let t = exact.period() * 0.3;
        assert!((sampled.at(t).z_l - exact.at(t).z_l).abs() < 0.01);
    }
}

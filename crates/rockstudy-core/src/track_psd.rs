//! Stochastic track input of the seed (§3.3, eqs. 3.5–3.14; constants of App. VIII).
//!
//! Each track irregularity channel (cross level, vertical profile, alignment) has the PSD with
//! a periodic peak of eq. 3.7,
//!
//! ```text
//! S(Ω) = π B A Ω_C² (Ω_C² + Ω²) / ((Ω_S² + Ω²)(Ω⁴ − 2(1 − 2h²) Ω_C² Ω² + Ω_C⁴))
//!      = π B A Ω_C² |H(jΩ)|²,                                              (eq. 3.8)
//! H(s) = (Ω_C + s) / ((Ω_S + s)(s² + 2hΩ_C s + Ω_C²)),                       (eq. 3.10)
//! ```
//!
//! realized as a third-order filter driven by white noise w of intensity
//! E[w(t) w(t+τ)] = π B A Ω_C² δ(τ) (eq. 3.9 and the line after it). h = 1 gives the purely
//! random spectrum of eq. 3.6; small h puts a resonant peak at Ω_C for the rail-joint
//! periodicity.
//!
//! # PSD convention
//!
//! All PSDs here are in the seed convention of [`PsdConvention::Seed`]: two-sided, per rad/s,
//! S(Ω) = ∫ R(τ) e^(−jΩτ) dτ without a 1/2π. It is the only reading under which the seed's own
//! statements agree: S = S_w |H|² (eq. 3.9) with S_w equal to the intensity of
//! E[w w] = S_w δ(τ), and the covariance D of eq. 3.14 equal to that same intensity. Hence
//! [`PsdChannel::psd`] is eq. 3.7 exactly, [`PsdChannel::white_noise_intensity`] is eq. 3.14's
//! entry exactly, and the variance of a channel is
//!
//! ```text
//! σ² = (1/2π) ∫_{−∞}^{∞} S(Ω) dΩ = (1/π) ∫_0^∞ S(Ω) dΩ
//! ```
//!
//! (tested against the Lyapunov variance of the filter). Use [`PsdChannel::psd_in`] for
//! another convention (e.g. one-sided per Hz, G(f) = 2 S(2πf), whose plain integral over
//! f ≥ 0 is σ²).
//!
//! # What the App. VIII listing says, and what is used here
//!
//! * Constants (V in mph): A = 0.0015 V, Ω_C = 0.2513 V, Ω_S = 0.134 V for all three
//!   channels; h = 1 (random only) or 0.05 (with the periodic peak).
//! * Ω_C = 0.2513 V is not the rail-passing frequency π v / L of §3.2 (0.2363 V for 39-ft
//!   rails, 2L = 39 ft) but 6.3 % above it; it corresponds to a wavelength of 36.7 ft, and
//!   0.2513 ≈ 2π/25 to four digits. Ω_S = 0.134 V corresponds to a wavelength of 68.8 ft. The
//!   constants are kept as printed. (§3.2 also converts 0.2363 rad/s per mph to "0.38 v km/h";
//!   the correct figure is 0.1468 per km/h, 0.38 is the inverse conversion.)
//! * The text says the vertical and alignment spectra follow from eq. 3.6 "by simply setting
//!   Ω_S to zero"; that would put a pole at s = 0 (a non-stationary, infinite-variance
//!   filter), and the listing does use Ω_S in all three channels, so all three use eq. 3.10
//!   with the same Ω_S here.
//! * The listing's filter rows are garbled: for cross level AF(3,3) = −2hΩ_C + Ω_S and
//!   AF(3,2) = −Ω_C² + 2hΩ_SΩ_C carry sign errors against the expansion of eq. 3.10's
//!   denominator s³ + (2hΩ_C + Ω_S)s² + (Ω_C² + 2hΩ_CΩ_S)s + Ω_C²Ω_S; for vertical and
//!   alignment AF(6,4..6) and AF(9,7..9) drop the Ω_S terms of the s² and s coefficients while
//!   keeping Ω_C²Ω_S, which (Routh–Hurwitz: 2hΩ_C > Ω_S needed) is *unstable* for
//!   h < Ω_S / 2Ω_C = 0.267, e.g. the seed's h = 0.05. Here the denominator is always the
//!   expansion of eq. 3.10.
//! * Eq. 3.11 lost its derivative marks in the OCR; it reads
//!   u⃛ + (2hΩ_C + Ω_S) ü + (Ω_C² + 2hΩ_CΩ_S) u̇ + Ω_C²Ω_S u = ẇ + Ω_C w.
//!   [`PsdChannel::filter`] is the observable canonical form of eq. 3.12;
//!   [`PsdChannel::controllable_filter`] the controllable form of the App. VIII listing
//!   (CF(1,1) = Ω_C, CF(1,2) = 1, BF(3,1) = 1). Both have transfer function H(s).
//! * B is not in the listing; it is chosen so that the intensity π B A Ω_C² equals eq. 3.14:
//!   D = diag(2πA_crΩ_cr², 1.5πA_vΩ_v², 1.5πA_AΩ_A²), so B = 2 for cross level and 1.5 for
//!   vertical profile and alignment.
//!
//! The commonly used North American (FRA track class) spectra are not provided: their
//! constants could not be sourced through the reference search available when this module was
//! written, and they are not reproduced from memory. [`spatial_to_temporal_psd`] is the
//! conversion such a spectrum would need.
//!
//! Units: inch, second, radian; the irregularities u are in inches, A in in²·rad/s so that
//! S is in in²/(rad/s).

use std::f64::consts::PI;
use std::fmt;

use nalgebra::{Complex, DMatrix, Matrix3, RowVector3, Vector3};
use serde::{Deserialize, Serialize};

use crate::lyapunov::PsdConvention;

/// Roughness constant per mph of App. VIII: A = 0.0015 V (`AXY = AV = ACR = .0015*V`).
pub const A_PER_MPH: f64 = 0.0015;
/// Critical frequency per mph of App. VIII: Ω_C = 0.2513 V rad/s (`QMCR = QMXY = QMV`).
pub const OMEGA_C_PER_MPH: f64 = 0.2513;
/// Second critical frequency per mph of App. VIII: Ω_S = 0.134 V rad/s (`QMS`).
pub const OMEGA_S_PER_MPH: f64 = 0.134;
/// B of the cross-level channel, so that π B A Ω² = 2πAΩ² of eq. 3.14.
pub const B_CROSS_LEVEL: f64 = 2.0;
/// B of the vertical-profile channel, so that π B A Ω² = 1.5πAΩ² of eq. 3.14.
pub const B_VERTICAL: f64 = 1.5;
/// B of the alignment channel, so that π B A Ω² = 1.5πAΩ² of eq. 3.14.
pub const B_ALIGNMENT: f64 = 1.5;
/// h of App. VIII for the random part only (eq. 3.7 reduces to eq. 3.6).
pub const H_RANDOM_ONLY: f64 = 1.0;
/// h of App. VIII with the periodic (rail-joint) peak (`H1=.05`).
pub const H_WITH_PERIODIC: f64 = 0.05;
/// Rail-passing frequency per mph of §3.2 for 39-ft rails, π v / L with 2L = 39 ft:
/// 0.2363 rad/s per mph, for comparison with [`OMEGA_C_PER_MPH`].
pub const RAIL_PASSING_PER_MPH_39FT: f64 = PI * IN_PER_S_PER_MPH / (19.5 * 12.0);

/// Inches per second in one mile per hour.
const IN_PER_S_PER_MPH: f64 = 17.6;

/// Why a track PSD could not be built.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackPsdError {
    /// The speed must be finite and > 0, in mph.
    InvalidSpeed {
        /// The speed given, in mph.
        speed_mph: f64,
    },
    /// A channel parameter is out of range.
    InvalidParameter {
        /// Which parameter (`"a"`, `"b"`, `"omega_c"`, `"omega_s"`, `"h"`).
        name: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
}

impl fmt::Display for TrackPsdError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrackPsdError::InvalidSpeed { speed_mph } => {
                write!(f, "speed must be finite and > 0 mph, got {speed_mph}")
            }
            TrackPsdError::InvalidParameter {
                name,
                value,
                allowed,
            } => write!(
                f,
                "track PSD parameter {name} = {value} is out of range ({allowed})"
            ),
        }
    }
}

impl std::error::Error for TrackPsdError {}

/// One track irregularity channel of eq. 3.7.
///
/// Fields as in the seed: `a` = A [in²·rad/s], `b` = B (dimensionless, rail-profile type),
/// `omega_c` = Ω_C [rad/s], `omega_s` = Ω_S [rad/s], `h` (damping of the periodic peak,
/// h ≤ 1 in the seed; h = 1 is eq. 3.6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct PsdChannel {
    /// Roughness constant A [in²·rad/s].
    pub a: f64,
    /// Rail-profile constant B [-].
    pub b: f64,
    /// Critical frequency Ω_C [rad/s] (location of the periodic peak).
    pub omega_c: f64,
    /// Critical frequency Ω_S [rad/s].
    pub omega_s: f64,
    /// Periodicity factor h (0 < h; the seed uses h ≤ 1).
    pub h: f64,
}

impl PsdChannel {
    /// Checks that A, B ≥ 0 and Ω_C, Ω_S, h > 0 are finite (then the filter is stable and
    /// the PSD integrable).
    pub fn validate(&self) -> Result<(), TrackPsdError> {
        let checks: [(&'static str, f64, bool, &'static str); 5] = [
            ("a", self.a, self.a >= 0.0, "finite, >= 0"),
            ("b", self.b, self.b >= 0.0, "finite, >= 0"),
            ("omega_c", self.omega_c, self.omega_c > 0.0, "finite, > 0"),
            ("omega_s", self.omega_s, self.omega_s > 0.0, "finite, > 0"),
            ("h", self.h, self.h > 0.0, "finite, > 0"),
        ];
        for (name, value, ok, allowed) in checks {
            if !(ok && value.is_finite()) {
                return Err(TrackPsdError::InvalidParameter {
                    name,
                    value,
                    allowed,
                });
            }
        }
        Ok(())
    }

    /// White-noise intensity W = π B A Ω_C² of the filter input, E[w(t) w(t+τ)] = W δ(τ)
    /// (eqs. 3.8–3.9; the diagonal entry of D in eq. 3.14). In the seed convention it is also
    /// the flat PSD level S_w of w.
    pub fn white_noise_intensity(&self) -> f64 {
        PI * self.b * self.a * self.omega_c * self.omega_c
    }

    /// Coefficients [a0, a1, a2] of the filter denominator
    /// s³ + a2 s² + a1 s + a0 = (Ω_S + s)(s² + 2hΩ_C s + Ω_C²) (eqs. 3.10–3.11):
    /// a0 = Ω_C²Ω_S, a1 = Ω_C² + 2hΩ_CΩ_S, a2 = 2hΩ_C + Ω_S.
    pub fn denominator(&self) -> [f64; 3] {
        let (wc, ws, h) = (self.omega_c, self.omega_s, self.h);
        [wc * wc * ws, wc * wc + 2.0 * h * wc * ws, 2.0 * h * wc + ws]
    }

    /// The shaping filter's transfer function H(s) of eq. 3.10 at a complex s.
    pub fn transfer(&self, s: Complex<f64>) -> Complex<f64> {
        let (wc, ws, h) = (self.omega_c, self.omega_s, self.h);
        (s + wc) / ((s + ws) * (s * s + s * (2.0 * h * wc) + wc * wc))
    }

    /// The PSD of eq. 3.7 at Ω [rad/s], seed convention (two-sided, per rad/s, no 1/2π:
    /// σ² = (1/π) ∫_0^∞ S dΩ). Even in Ω.
    pub fn psd(&self, omega: f64) -> f64 {
        let (wc, ws, h) = (self.omega_c, self.omega_s, self.h);
        let (wc2, w2) = (wc * wc, omega * omega);
        // eq. 3.7
        PI * self.b * self.a * wc2 * (wc2 + w2)
            / ((ws * ws + w2) * (w2 * w2 - 2.0 * (1.0 - 2.0 * h * h) * wc2 * w2 + wc2 * wc2))
    }

    /// The PSD of eq. 3.7 in another convention: `x` is the frequency in that convention's
    /// unit (Hz for [`PsdConvention::OneSidedPerHz`], rad/s otherwise).
    pub fn psd_in(&self, convention: PsdConvention, x: f64) -> f64 {
        convention.scale_from_seed() * self.psd(convention.omega_of(x))
    }

    /// State-space realization (A_F, B_F, C_F) of eq. 3.12 (observable canonical form):
    ///
    /// ```text
    /// ψ̇ = [[0, 0, −a0], [1, 0, −a1], [0, 1, −a2]] ψ + [Ω_C, 1, 0]ᵀ w,   u = [0, 0, 1] ψ,
    /// ```
    ///
    /// with [a0, a1, a2] from [`PsdChannel::denominator`]. Driven by white noise of intensity
    /// [`PsdChannel::white_noise_intensity`], the PSD of u (seed convention) is
    /// [`PsdChannel::psd`] and its variance [`PsdChannel::variance`].
    pub fn filter(&self) -> (Matrix3<f64>, Vector3<f64>, RowVector3<f64>) {
        let [a0, a1, a2] = self.denominator();
        // eq. 3.12
        let a = Matrix3::new(0.0, 0.0, -a0, 1.0, 0.0, -a1, 0.0, 1.0, -a2);
        let b = Vector3::new(self.omega_c, 1.0, 0.0);
        let c = RowVector3::new(0.0, 0.0, 1.0);
        (a, b, c)
    }

    /// The controllable canonical realization used by the App. VIII listing (with the
    /// denominator of eq. 3.10, see the module docs for the listing's garbled rows):
    ///
    /// ```text
    /// ψ̇ = [[0, 1, 0], [0, 0, 1], [−a0, −a1, −a2]] ψ + [0, 0, 1]ᵀ w,   u = [Ω_C, 1, 0] ψ.
    /// ```
    pub fn controllable_filter(&self) -> (Matrix3<f64>, Vector3<f64>, RowVector3<f64>) {
        let [a0, a1, a2] = self.denominator();
        let a = Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, -a0, -a1, -a2);
        let b = Vector3::new(0.0, 0.0, 1.0);
        let c = RowVector3::new(self.omega_c, 1.0, 0.0);
        (a, b, c)
    }

    /// Closed-form variance σ² = (1/2π) ∫ S dΩ of the channel, in in²:
    /// W (a0 + Ω_C² a2) / (2 a0 (a1 a2 − a0)), the standard third-order integral for
    /// H = (s + Ω_C)/(s³ + a2 s² + a1 s + a0). For h = 1 it is
    /// π B A Ω_C / (2 Ω_S (Ω_C + Ω_S)).
    pub fn variance(&self) -> f64 {
        let [a0, a1, a2] = self.denominator();
        let wc2 = self.omega_c * self.omega_c;
        self.white_noise_intensity() * (a0 + wc2 * a2) / (2.0 * a0 * (a1 * a2 - a0))
    }
}

/// The three channels of the seed's track input, in the order of eq. 3.13:
/// u = [Z_cr, Z_v, Z_A] = [cross level (Z_R − Z_L)/2, vertical profile (Z_R + Z_L)/2,
/// alignment Y].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrackPsd {
    /// Cross level Z_cr.
    pub cross_level: PsdChannel,
    /// Vertical profile Z_v.
    pub vertical: PsdChannel,
    /// Alignment Z_A.
    pub alignment: PsdChannel,
}

/// The stacked 9-state shaping filter of eq. 3.13:
/// ψ̇ = A_F ψ + B_F w, u = C_F ψ + D_F w, E[w(t) w(t+τ)ᵀ] = D δ(τ).
#[derive(Debug, Clone, PartialEq)]
pub struct StackedFilter {
    /// A_F (9×9), block diagonal, channel blocks of eq. 3.12 in the order cr, v, A.
    pub a_f: DMatrix<f64>,
    /// B_F (9×3), block diagonal.
    pub b_f: DMatrix<f64>,
    /// C_F (3×9), block diagonal.
    pub c_f: DMatrix<f64>,
    /// D_F (3×3) = 0: no feedthrough (eq. 3.13).
    pub d_f: DMatrix<f64>,
    /// D (3×3) = diag(2πA_crΩ_cr², 1.5πA_vΩ_v², 1.5πA_AΩ_A²), the white-noise intensity of
    /// eq. 3.14 (seed convention: also the flat PSD level of w).
    pub noise_intensity: DMatrix<f64>,
}

impl TrackPsd {
    /// The seed's track input at `speed_mph` (App. VIII): for every channel A = 0.0015 V,
    /// Ω_C = 0.2513 V, Ω_S = 0.134 V, the given `h` (1 = random only, 0.05 = with the
    /// periodic peak); B = 2 for cross level and 1.5 for vertical profile and alignment.
    ///
    /// B does not appear in the listing; it is the value for which the filter's white-noise
    /// intensity π B A Ω_C² (eqs. 3.8–3.9) equals the matching entry of D in eq. 3.14,
    /// 2πA_crΩ_cr² and 1.5πA_vΩ_v², 1.5πA_AΩ_A².
    pub fn seed_at_speed(speed_mph: f64, h: f64) -> Result<Self, TrackPsdError> {
        if !(speed_mph > 0.0 && speed_mph.is_finite()) {
            return Err(TrackPsdError::InvalidSpeed { speed_mph });
        }
        let channel = |b: f64| PsdChannel {
            a: A_PER_MPH * speed_mph,
            b,
            omega_c: OMEGA_C_PER_MPH * speed_mph,
            omega_s: OMEGA_S_PER_MPH * speed_mph,
            h,
        };
        let track = Self {
            cross_level: channel(B_CROSS_LEVEL),
            vertical: channel(B_VERTICAL),
            alignment: channel(B_ALIGNMENT),
        };
        track.validate()?;
        Ok(track)
    }

    /// Validates the three channels ([`PsdChannel::validate`]).
    pub fn validate(&self) -> Result<(), TrackPsdError> {
        self.channels().iter().try_for_each(|c| c.validate())
    }

    /// The channels in the order of eq. 3.13: cross level, vertical profile, alignment.
    pub fn channels(&self) -> [PsdChannel; 3] {
        [self.cross_level, self.vertical, self.alignment]
    }

    /// The white-noise intensity D of eq. 3.14 (3×3, diagonal).
    pub fn noise_intensity(&self) -> DMatrix<f64> {
        let ch = self.channels();
        DMatrix::from_fn(3, 3, |i, j| {
            if i == j {
                ch[i].white_noise_intensity()
            } else {
                0.0
            }
        })
    }

    /// The stacked 9-state filter (A_F, B_F, C_F, D_F, D) of eqs. 3.13–3.14, each channel
    /// block the observable canonical form of eq. 3.12 ([`PsdChannel::filter`]).
    pub fn stacked_filter(&self) -> StackedFilter {
        let mut a_f = DMatrix::zeros(9, 9);
        let mut b_f = DMatrix::zeros(9, 3);
        let mut c_f = DMatrix::zeros(3, 9);
        for (k, ch) in self.channels().iter().enumerate() {
            let (a, b, c) = ch.filter();
            let o = 3 * k;
            a_f.view_mut((o, o), (3, 3)).copy_from(&a);
            b_f.view_mut((o, k), (3, 1)).copy_from(&b);
            c_f.view_mut((k, o), (1, 3)).copy_from(&c);
        }
        StackedFilter {
            a_f,
            b_f,
            c_f,
            d_f: DMatrix::zeros(3, 3),
            noise_intensity: self.noise_intensity(),
        }
    }
}

/// Time-domain PSD at Ω [rad/s] of a spatial PSD seen at speed v: S_t(Ω) = S_x(Ω / v) / v.
///
/// `spatial` is the spatial PSD as a function of the wavenumber [rad/in] (in any convention;
/// the conversion keeps it), `speed_in_per_s` the speed [in/s] (1 mph = 17.6 in/s). Returns
/// NaN for a speed that is not finite and > 0.
pub fn spatial_to_temporal_psd(
    spatial: impl Fn(f64) -> f64,
    speed_in_per_s: f64,
    omega: f64,
) -> f64 {
    if !(speed_in_per_s > 0.0 && speed_in_per_s.is_finite()) {
        return f64::NAN;
    }
    spatial(omega / speed_in_per_s) / speed_in_per_s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lyapunov::{solve_continuous_lyapunov, stationary_covariance, ResponsePsd};

    fn dyn3(m: &Matrix3<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(3, 3, |i, j| m[(i, j)])
    }

    /// (1/π) ∫_0^∞ S dΩ: flat below 1e-3 rad/s, Simpson on a log grid (u = ln Ω) to 1e4 rad/s,
    /// and the analytic tail ∫_{Ω_hi}^∞ π B A Ω_C² Ω⁻⁴ dΩ.
    fn integrated_variance(ch: &PsdChannel) -> f64 {
        let (lo, hi, n) = (1e-3f64, 1e4f64, 200_000usize);
        let (ul, uh) = (lo.ln(), hi.ln());
        let h = (uh - ul) / n as f64;
        let g = |u: f64| {
            let w = u.exp();
            ch.psd(w) * w
        };
        let mut s = g(ul) + g(uh);
        for i in 1..n {
            s += if i % 2 == 1 { 4.0 } else { 2.0 } * g(ul + h * i as f64);
        }
        let body = s * h / 3.0;
        let low = ch.psd(0.0) * lo;
        let tail = ch.white_noise_intensity() / (3.0 * hi.powi(3));
        (low + body + tail) / PI
    }

    fn lyapunov_variance(ch: &PsdChannel) -> f64 {
        let (a, b, c) = ch.filter();
        let bw = DMatrix::from_fn(3, 1, |i, _| b[i]);
        let w = DMatrix::from_element(1, 1, ch.white_noise_intensity());
        let p = stationary_covariance(&dyn3(&a), &bw, &w).expect("stable filter");
        let cd = DMatrix::from_fn(1, 3, |_, j| c[j]);
        (&cd * p * cd.transpose())[(0, 0)]
    }

    #[test]
    fn the_filter_variance_from_its_lyapunov_equation_equals_the_integral_of_eq_3_7_at_17_mph() {
        for &h in &[H_RANDOM_ONLY, H_WITH_PERIODIC] {
            let track = TrackPsd::seed_at_speed(17.0, h).expect("track");
            for ch in track.channels() {
                let lyap = lyapunov_variance(&ch);
                let integral = integrated_variance(&ch);
                let rel = (lyap - integral).abs() / lyap;
                assert!(rel < 1e-2, "h={h}: {lyap} vs {integral}");
                assert!(rel < 1e-6, "h={h}: only within {rel:e}");
                let closed = ch.variance();
                assert!(
                    (closed - lyap).abs() < 1e-10 * lyap,
                    "h={h}: {closed} vs {lyap}"
                );
            }
        }
    }

    #[test]
    fn the_h_equal_one_variance_has_the_closed_form_of_eq_3_6() {
        let track = TrackPsd::seed_at_speed(17.0, 1.0).expect("track");
        let ch = track.cross_level;
        let expected =
            PI * ch.b * ch.a * ch.omega_c / (2.0 * ch.omega_s * (ch.omega_c + ch.omega_s));
        assert!((ch.variance() - expected).abs() < 1e-12 * expected);
        // eq. 3.6 pointwise.
        for &om in &[0.0, 1.0, 4.0, 20.0] {
            let eq36 = PI * ch.b * ch.a * ch.omega_c.powi(2)
                / ((om * om + ch.omega_s.powi(2)) * (om * om + ch.omega_c.powi(2)));
            assert!((ch.psd(om) - eq36).abs() < 1e-12 * eq36);
        }
    }

    #[test]
    fn the_filter_frequency_response_times_the_intensity_equals_the_psd_pointwise() {
        for &h in &[H_RANDOM_ONLY, H_WITH_PERIODIC, 0.3] {
            let track = TrackPsd::seed_at_speed(17.0, h).expect("track");
            for ch in track.channels() {
                for realization in [ch.filter(), ch.controllable_filter()] {
                    let (a, b, c) = realization;
                    let psd = ResponsePsd::new(
                        &dyn3(&a),
                        &DMatrix::from_fn(3, 1, |i, _| b[i]),
                        &DMatrix::from_fn(1, 3, |_, j| c[j]),
                        &DMatrix::from_element(1, 1, ch.white_noise_intensity()),
                    )
                    .expect("stable");
                    for k in 0..200 {
                        let om = 1e-3 * 10f64.powf(k as f64 * 0.03);
                        let s = psd.auto_psd(om).expect("eval")[0];
                        let expected = ch.psd(om);
                        assert!(
                            (s - expected).abs() <= 1e-9 * expected,
                            "h={h} omega={om}: {s} vs {expected}"
                        );
                        // |H(jΩ)|² of eq. 3.10 too.
                        let hj = ch.transfer(Complex::new(0.0, om)).norm_sqr();
                        let via_h = ch.white_noise_intensity() * hj;
                        assert!((via_h - expected).abs() <= 1e-12 * expected);
                    }
                }
            }
        }
    }

    #[test]
    fn the_periodic_peak_sits_at_omega_c_and_grows_as_h_falls() {
        let random = TrackPsd::seed_at_speed(17.0, 1.0)
            .expect("track")
            .cross_level;
        let periodic = TrackPsd::seed_at_speed(17.0, 0.05)
            .expect("track")
            .cross_level;
        let wc = periodic.omega_c;
        assert!(periodic.psd(wc) > 50.0 * random.psd(wc));
        assert!(periodic.psd(wc) > periodic.psd(0.9 * wc));
        assert!(periodic.psd(wc) > periodic.psd(1.1 * wc));
        assert!(periodic.variance() > random.variance());
    }

    #[test]
    fn seed_constants_follow_appendix_viii_and_eq_3_14() {
        let v = 17.0;
        let t = TrackPsd::seed_at_speed(v, 0.05).expect("track");
        for ch in t.channels() {
            assert!((ch.a - 0.0015 * v).abs() < 1e-15);
            assert!((ch.omega_c - 0.2513 * v).abs() < 1e-12);
            assert!((ch.omega_s - 0.134 * v).abs() < 1e-12);
            assert_eq!(ch.h, 0.05);
        }
        let d = t.noise_intensity();
        let cr = &t.cross_level;
        let vt = &t.vertical;
        let al = &t.alignment;
        assert!((d[(0, 0)] - 2.0 * PI * cr.a * cr.omega_c.powi(2)).abs() < 1e-12);
        assert!((d[(1, 1)] - 1.5 * PI * vt.a * vt.omega_c.powi(2)).abs() < 1e-12);
        assert!((d[(2, 2)] - 1.5 * PI * al.a * al.omega_c.powi(2)).abs() < 1e-12);
        assert_eq!(d[(0, 1)], 0.0);
        // Ω_C is ~6% above the 39-ft rail-passing frequency of §3.2.
        assert!((RAIL_PASSING_PER_MPH_39FT - 0.2363).abs() < 1e-4);
        let ratio = OMEGA_C_PER_MPH / RAIL_PASSING_PER_MPH_39FT;
        assert!(ratio > 1.06 && ratio < 1.07);
    }

    #[test]
    fn the_stacked_filter_is_block_diagonal_and_its_covariance_matches_each_channel() {
        let t = TrackPsd::seed_at_speed(17.0, 0.05).expect("track");
        let f = t.stacked_filter();
        assert_eq!(f.a_f.shape(), (9, 9));
        assert_eq!(f.b_f.shape(), (9, 3));
        assert_eq!(f.c_f.shape(), (3, 9));
        assert_eq!(f.d_f, DMatrix::zeros(3, 3));
        let q = &f.b_f * &f.noise_intensity * f.b_f.transpose();
        let p = solve_continuous_lyapunov(&f.a_f, &q).expect("stable");
        let cov = &f.c_f * p * f.c_f.transpose();
        for (k, ch) in t.channels().iter().enumerate() {
            assert!((cov[(k, k)] - ch.variance()).abs() < 1e-10 * ch.variance());
            for j in 0..3 {
                if j != k {
                    assert!(cov[(k, j)].abs() < 1e-12);
                }
            }
        }
        let psd = ResponsePsd::new(&f.a_f, &f.b_f, &f.c_f, &f.noise_intensity).expect("psd");
        let s = psd.auto_psd(3.0).expect("eval");
        for (k, ch) in t.channels().iter().enumerate() {
            assert!((s[k] - ch.psd(3.0)).abs() < 1e-9 * ch.psd(3.0));
        }
    }

    #[test]
    fn other_conventions_integrate_to_the_same_variance() {
        let ch = TrackPsd::seed_at_speed(17.0, 0.05)
            .expect("track")
            .cross_level;
        // One-sided per Hz: ∫_0^∞ G(f) df with G(f) = 2 S(2πf).
        let (lo, hi, n) = (1e-4f64, 1e3f64, 100_000usize);
        let (ul, uh) = (lo.ln(), hi.ln());
        let h = (uh - ul) / n as f64;
        let g = |u: f64| {
            let f = u.exp();
            ch.psd_in(PsdConvention::OneSidedPerHz, f) * f
        };
        let mut s = g(ul) + g(uh);
        for i in 1..n {
            s += if i % 2 == 1 { 4.0 } else { 2.0 } * g(ul + h * i as f64);
        }
        let var_hz = s * h / 3.0;
        assert!((var_hz - ch.variance()).abs() < 1e-4 * ch.variance());
    }

    #[test]
    fn invalid_speeds_and_parameters_are_rejected() {
        assert!(matches!(
            TrackPsd::seed_at_speed(0.0, 1.0),
            Err(TrackPsdError::InvalidSpeed { .. })
        ));
        assert!(matches!(
            TrackPsd::seed_at_speed(f64::NAN, 1.0),
            Err(TrackPsdError::InvalidSpeed { .. })
        ));
        assert!(matches!(
            TrackPsd::seed_at_speed(17.0, 0.0),
            Err(TrackPsdError::InvalidParameter { name: "h", .. })
        ));
        assert!(matches!(
            TrackPsd::seed_at_speed(17.0, f64::INFINITY),
            Err(TrackPsdError::InvalidParameter { name: "h", .. })
        ));
    }

    #[test]
    fn a_spatial_psd_converts_to_time_at_speed() {
        // S_x(k) = 1/(1 + k²) at 10 mph: S_t(Ω) = S_x(Ω/v)/v keeps the variance.
        let v = 10.0 * IN_PER_S_PER_MPH;
        let sx = |k: f64| 1.0 / (1.0 + k * k);
        let om = 50.0;
        let st = spatial_to_temporal_psd(sx, v, om);
        assert!((st - sx(om / v) / v).abs() < 1e-15);
        assert!(spatial_to_temporal_psd(sx, 0.0, om).is_nan());
    }
}

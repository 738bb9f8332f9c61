//! The Poincaré map y₀ ↦ φ_kT(y₀) of one model at one speed, and the orbit measures
//! it accumulates on the way.

use std::sync::atomic::AtomicBool;

use crate::error::StudyError;
use crate::integrate::{integrate, Scheme};

use super::{Image, OrbitMeasures, PeriodicModel, ShootingOptions};

/// The map y₀ ↦ φ_kT(y₀) of one model at one speed.
#[derive(Debug, Clone)]
pub struct PoincareMap<M: PeriodicModel> {
    pub(super) model: M,
    /// kT [s].
    pub span_s: f64,
    pub omega: f64,
    h: f64,
}

impl<M: PeriodicModel> PoincareMap<M> {
    /// The map of `model` (on an input of frequency `omega`) over k periods.
    pub fn new(model: M, omega: f64, opts: &ShootingOptions) -> Self {
        let k = opts.period_multiple.max(1) as f64;
        let span_s = k * 2.0 * std::f64::consts::PI / omega;
        // A multiple of 2k steps puts every joint (t = jT/2) on the grid.
        let m = 2.0 * k;
        let n = ((span_s / opts.step_s / m).ceil() * m).max(m);
        Self {
            model,
            span_s,
            omega,
            h: span_s / n,
        }
    }

    pub fn model(&self) -> &M {
        &self.model
    }

    /// φ(y₀) from discrete state `d`, the discrete state at the end, and with `measure` the
    /// orbit's measures.
    pub fn apply(
        &self,
        y0: &[f64],
        d: M::Discrete,
        measure: bool,
        cancel: &AtomicBool,
    ) -> Result<Image<M::Discrete>, StudyError> {
        let mut m = self.model.clone();
        m.set_discrete(d);
        let mut y0 = y0.to_vec();
        m.neutralize(d, &mut y0);
        let static_load = m.static_wheel_load();
        let omega = self.omega;
        let mut acc = MeasureAcc::default();
        let (mut y, _) = integrate(
            &mut m,
            y0.clone(),
            0.0,
            self.span_s,
            Scheme::Rk4 { h: self.h },
            cancel,
            |t, y, sys| {
                if measure {
                    acc.observe(t, &sys.sample(t, y), omega, static_load);
                }
            },
        )?;
        if y.len() != y0.len() {
            return Err(StudyError::Numerical(format!(
                "the state changed dimension over the period ({} → {}): a configuration \
                 change at the section",
                y0.len(),
                y.len()
            )));
        }
        let d_end = m.discrete();
        m.neutralize(d_end, &mut y);
        Ok((y, d_end, measure.then(|| acc.finish(self.span_s))))
    }
}

#[derive(Debug, Default)]
struct MeasureAcc {
    last: Option<(f64, f64, usize)>,
    c: f64,
    s: f64,
    max_abs: f64,
    lo: f64,
    hi: f64,
    min_wheel: f64,
    config_time: [f64; 8],
    started: bool,
}

impl MeasureAcc {
    fn observe(&mut self, t: f64, s: &crate::model::Sample, omega: f64, static_load: f64) {
        let th = s.theta_c;
        if !self.started {
            self.started = true;
            self.lo = th;
            self.hi = th;
            self.min_wheel = f64::INFINITY;
        }
        if let Some((t0, th0, cfg)) = self.last {
            let dt = t - t0;
            let (sn, cs) = (omega * 0.5 * (t + t0)).sin_cos();
            let m = 0.5 * (th + th0);
            self.c += m * cs * dt;
            self.s += m * sn * dt;
            self.config_time[cfg.min(7)] += dt;
        }
        self.last = Some((t, th, s.config));
        self.max_abs = self.max_abs.max(th.abs());
        self.lo = self.lo.min(th);
        self.hi = self.hi.max(th);
        self.min_wheel = self.min_wheel.min(s.r_r.min(s.r_l) / static_load);
    }

    fn finish(&self, span: f64) -> OrbitMeasures {
        let k = 2.0 / span;
        OrbitMeasures {
            amplitude_deg: (self.c * k).hypot(self.s * k).to_degrees(),
            max_abs_rock_angle_deg: self.max_abs.to_degrees(),
            peak_to_peak_rock_angle_deg: (self.hi - self.lo).to_degrees(),
            min_wheel_load_fraction: if self.min_wheel.is_finite() {
                self.min_wheel
            } else {
                1.0
            },
            configuration_time: self.config_time,
        }
    }
}

//! One full evaluation of the model at (t, y), cached for the step-end bookkeeping.

use crate::config::CONFIGURATIONS;
use crate::model::Sample;
use crate::stick_slip::MAX_ELEMENTS;

use super::forces::{Aux, Rails};
use super::{Mcm, NQ};

/// What one evaluation of the dynamics gives.
pub(super) struct Dynamics {
    pub(super) x: [f64; 6],
    pub(super) xd: [f64; 6],
    /// Generalized forces including the stuck friction multipliers.
    pub(super) f: [f64; 6],
    /// Stuck friction multipliers.
    pub(super) lam: [f64; MAX_ELEMENTS],
    /// Suspension forces (without the multipliers).
    pub(super) aux: Aux,
    /// The rail input the dynamics saw.
    pub(super) rails: Rails,
}

/// Everything the step-end bookkeeping needs, from one evaluation at (t, y).
#[derive(Debug, Clone, Copy)]
pub(super) struct Evaluation {
    pub(super) x: [f64; 6],
    pub(super) xd: [f64; 6],
    /// Contact multipliers (vertical contacts, then lateral).
    pub(super) lam: [f64; 3],
    /// Stuck friction multipliers.
    pub(super) lam_fr: [f64; MAX_ELEMENTS],
    /// Friction relative velocities (rails as the dynamics see them).
    pub(super) v: [f64; MAX_ELEMENTS],
    /// Constrained accelerations.
    pub(super) qdd: [f64; 4],
    /// Wheel loads with the actual rail input (negative: the wheel would lift).
    pub(super) r_r: f64,
    pub(super) r_l: f64,
    pub(super) delta_h: f64,
    pub(super) sample: Sample,
}

impl Mcm {
    pub(super) fn clear_cache(&self) {
        *self.last.borrow_mut() = None;
    }

    /// `read` of the cached evaluation when it is of this very state.
    #[inline]
    pub(super) fn with_cached<R>(
        &self,
        t: f64,
        y: &[f64],
        read: impl FnOnce(&Evaluation) -> R,
    ) -> Option<R> {
        match &*self.last.borrow() {
            Some((tc, yc, ev)) if *tc == t && yc[..] == y[..2 * NQ] => Some(read(ev)),
            _ => None,
        }
    }

    /// Evaluate (t, y) into the cache unless it holds this very state.
    pub(super) fn ensure_evaluated(&self, t: f64, y: &[f64]) {
        if self.with_cached(t, y, |_| ()).is_none() {
            let ev = self.evaluate(t, y);
            if let Some(yc) = y.first_chunk::<{ 2 * NQ }>() {
                *self.last.borrow_mut() = Some((t, *yc, ev));
            }
        }
    }

    /// The evaluation at (t, y), from the cache when it is this very state.
    pub(super) fn evaluation(&self, t: f64, y: &[f64]) -> Evaluation {
        self.ensure_evaluated(t, y);
        match self.with_cached(t, y, |ev| *ev) {
            Some(ev) => ev,
            None => self.evaluate(t, y),
        }
    }

    pub(super) fn evaluate(&self, t: f64, y: &[f64]) -> Evaluation {
        let c = &self.cfg[self.mode];
        let cfg = &CONFIGURATIONS[self.mode];
        let mut qdd = [0.0; 4];
        // The dynamics, with the input they see (a lifted wheel gets none) ...
        let d = self.dynamics_with(c, t, y, &self.phases, &mut qdd);
        let (x, xd, f_tot, lam_fr, seen) = (d.x, d.xd, d.f, d.lam, d.rails);
        // ... and the wheel loads with the actual rail input.
        let (actual, aux_act) = if self.lift == [false, false] {
            (seen, d.aux)
        } else {
            let actual = self.rails(t, [false, false]);
            (actual, self.forces_with(&x, &xd, &actual, &self.phases).1)
        };
        let (r_r, r_l) = self.wheel_loads(&aux_act.with_multipliers(&lam_fr));
        let lam = Self::multipliers_from(&self.p, c, &f_tot, &qdd);
        let mut l = [0.0; 5];
        for (k, contact) in cfg.contacts.iter().enumerate() {
            l[*contact as usize] = lam[k];
        }
        l[4] = lam[cfg.contacts.len()];
        let delta_h = x[4] - self.p.h * x[5] - seen.ya;
        let sample = Sample {
            theta_c: x[2],
            y_c: x[1],
            z_c: x[0] - self.static_z_c(),
            theta_t: x[5],
            config: self.mode,
            l,
            r_r: r_r.max(0.0),
            r_l: r_l.max(0.0),
            gib_contact: delta_h.abs() >= self.p.gib_clearance,
            cross_level: 0.5 * (actual.z_r - actual.z_l),
        };
        Evaluation {
            x,
            xd,
            lam,
            lam_fr,
            v: self.friction_rates(&xd, &seen),
            qdd,
            r_r,
            r_l,
            delta_h,
            sample,
        }
    }
}

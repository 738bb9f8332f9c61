//! The `HybridSystem` implementation: right-hand side, events (contact kinks and
//! stick–slip) and the step-end update of the friction phases.

use crate::integrate::HybridSystem;
use crate::stick_slip::{self, MAX_ELEMENTS};

use super::Scm;

impl Scm {
    /// Friction limits F₀ of the exact law's elements.
    fn friction_limits(&self) -> [f64; MAX_ELEMENTS] {
        let mut f0 = [0.0; MAX_ELEMENTS];
        for (k, fr) in self.friction.iter().enumerate().take(MAX_ELEMENTS) {
            f0[k] = fr.f0;
        }
        f0
    }

    /// Relative velocities of the friction elements (exact law).
    pub fn friction_rates(&self, y: &[f64]) -> [f64; MAX_ELEMENTS] {
        let mut v = [0.0; MAX_ELEMENTS];
        for (k, fr) in self.friction.iter().enumerate().take(MAX_ELEMENTS) {
            v[k] = fr.row.dot(&y[9..18]);
        }
        v
    }
}

impl HybridSystem for Scm {
    #[inline]
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) {
        dy[..9].copy_from_slice(&y[9..18]);
        if let Some((tc, yc, ev)) = &*self.last.borrow() {
            if *tc == t && yc[..] == y[..18] {
                dy[9..18].copy_from_slice(&ev.a);
                return;
            }
        }
        let (a, _) = self
            .view_with(self.phases)
            .accelerations(y, &self.input.at(t));
        dy[9..18].copy_from_slice(&a);
    }

    fn events(&self, t: f64, y: &[f64], out: &mut Vec<f64>) {
        // Kinks of the bilinear springs (stepping onto them keeps the step accurate) and
        // the stick–slip transitions.
        out.clear();
        let ev = self.evaluation(t, y);
        out.extend_from_slice(&ev.kinks[..ev.n_kinks]);
        if !self.friction.is_empty() {
            let v = self.friction_rates(y);
            stick_slip::event_values(&self.phases, &self.friction_limits(), &v, &ev.lam, out);
        }
    }

    fn update(&mut self, t: f64, y: &mut Vec<f64>) -> bool {
        let Some(solves) = &self.solves else {
            return false;
        };
        let rail = self.input.at(t);
        let v = self.friction_rates(y);
        let f0 = self.friction_limits();
        let mut phases = self.phases;
        let current = self.phases;
        let lam_now = self.evaluation(t, y).lam;
        let changed = stick_slip::resolve(&mut phases, &f0, &v, |trial| {
            if *trial == current {
                lam_now
            } else {
                self.view_with(*trial).accelerations(y, &rail).1
            }
        });
        // Hold the stuck elements exactly at rest relative to their ends (RK4 and
        // Dormand–Prince keep them there to round-off; a state that left it is projected).
        let mask = phases.stuck_mask();
        if mask != 0 {
            let drift = (0..phases.n)
                .filter(|k| mask & (1 << k) != 0)
                .fold(0.0_f64, |m, k| m.max(v[k].abs()));
            if drift > 1e-12 {
                solves
                    .get(mask)
                    .project(&mut y[9..18], &[0.0; MAX_ELEMENTS]);
                self.clear_cache();
            }
        }
        if changed {
            self.friction_switches += 1;
            self.phases = phases;
            self.clear_cache();
        }
        changed
    }

    fn next_stop(&self, t: f64) -> Option<f64> {
        self.input.next_kink(t)
    }
}

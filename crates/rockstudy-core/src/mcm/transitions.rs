//! Configuration transitions and stick–slip updates (§4.1.3, Fig. 4.4): the
//! `HybridSystem` implementation with its events and step-end update.

use crate::config::{configuration_of, Contact, CONFIGURATIONS};
use crate::integrate::HybridSystem;
use crate::stick_slip::{self, MAX_ELEMENTS};

use super::evaluate::Evaluation;
use super::{Mcm, GAP_ROUND_OFF, NQ};

impl Mcm {
    /// Switch to configuration `to`, mapping the state; returns the new state.
    fn switch_to(&mut self, to: usize, y: &[f64]) -> Vec<f64> {
        let (x, xd) = self.cfg[self.mode].expand(y);
        self.mode = to;
        self.switches += 1;
        self.cfg[to].reduce(&x, &xd)
    }

    /// Friction limits F₀.
    fn friction_limits(&self) -> [f64; MAX_ELEMENTS] {
        let mut f0 = [0.0; MAX_ELEMENTS];
        for (k, (_, _, f)) in self.friction.iter().enumerate() {
            f0[k] = *f;
        }
        f0
    }

    /// Bring the friction phases in line with the state (exact law) and hold the stuck
    /// elements exactly at rest relative to the rails. Returns whether a phase changed.
    fn update_friction(&mut self, t: f64, y: &mut [f64], ev: &Evaluation) -> bool {
        if !self.coulomb() || self.friction.is_empty() {
            return false;
        }
        let c = &self.cfg[self.mode];
        let v = ev.v;
        let f0 = self.friction_limits();
        let current = self.phases;
        let mut phases = self.phases;
        let changed = stick_slip::resolve(&mut phases, &f0, &v, |trial| {
            if *trial == current {
                ev.lam_fr
            } else {
                let mut qdd = [0.0; 4];
                self.dynamics_with(c, t, y, trial, &mut qdd).lam
            }
        });
        // Hold the stuck elements exactly at rest relative to the rails (the integrator
        // keeps them there to round-off; a state that left it is projected).
        let mask = phases.stuck_mask();
        let drift = (0..phases.n)
            .filter(|k| mask & (1 << k) != 0)
            .fold(0.0_f64, |m, k| m.max(v[k].abs()));
        if drift > 1e-12 {
            let rails = self.rails(t, self.lift);
            let mut w = [0.0; MAX_ELEMENTS];
            for (k, (_, term, _)) in self.friction.iter().enumerate() {
                w[k] = term.rate(&rails);
            }
            c.solves.get(mask).project(&mut y[NQ..NQ + c.n], &w);
            self.clear_cache();
        }
        if changed {
            self.friction_switches += 1;
            self.phases = phases;
            self.clear_cache();
        }
        changed
    }
}

impl HybridSystem for Mcm {
    #[inline]
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) {
        dy[..NQ].copy_from_slice(&y[NQ..2 * NQ]);
        if let Some(qdd) = self.with_cached(t, y, |ev| ev.qdd) {
            dy[NQ..2 * NQ].copy_from_slice(&qdd);
            return;
        }
        let c = &self.cfg[self.mode];
        let (x, xd) = c.expand(y);
        let mask = if self.coulomb() {
            self.phases.stuck_mask()
        } else {
            0
        };
        let rails = self.rails(t, self.lift);
        let (f, _) = self.forces_with(&x, &xd, &rails, &self.phases);
        let l = c.lean(mask);
        let mut b = [0.0; MAX_ELEMENTS];
        if mask != 0 {
            for (k, (_, term, _)) in self.friction.iter().enumerate() {
                if mask & (1 << k) != 0 {
                    b[k] = term.accel(&rails);
                }
            }
        }
        let (qdd, _) = l.apply(&f, &b);
        dy[NQ..2 * NQ].copy_from_slice(&qdd);
    }

    fn events(&self, t: f64, y: &[f64], out: &mut Vec<f64>) {
        out.clear();
        self.ensure_evaluated(t, y);
        let last = self.last.borrow();
        let Some((_, _, ev)) = &*last else {
            return;
        };
        let cfg = &CONFIGURATIONS[self.mode];
        if !self.hold {
            out.extend_from_slice(&ev.lam[..cfg.contacts.len()]);
            for contact in Contact::ALL {
                if !cfg.contacts.contains(&contact) {
                    out.push(self.gap(contact, &ev.x));
                }
            }
            out.push(ev.r_r);
            out.push(ev.r_l);
        }
        out.push(ev.delta_h.abs() - self.p.gib_clearance);
        if self.coulomb() {
            stick_slip::event_values(
                &self.phases,
                &self.friction_limits(),
                &ev.v,
                &ev.lam_fr,
                out,
            );
        }
    }

    fn update(&mut self, t: f64, y: &mut Vec<f64>) -> bool {
        if self.hold {
            return false;
        }
        let mut changed = false;
        for _ in 0..4 {
            let mut round = false;
            let mut ev = self.evaluation(t, y);
            // Wheel lift (§4.1.2 iii): a wheel whose load computed with the actual rail input
            // is negative has left the rail.
            let lift = [ev.r_r < 0.0, ev.r_l < 0.0];
            if lift != self.lift {
                if (lift[0] && !self.lift[0]) || (lift[1] && !self.lift[1]) {
                    self.lift_events += 1;
                }
                self.lift = lift;
                self.clear_cache();
                round = true;
                ev = self.evaluation(t, y);
            }
            // Configuration search (§4.1.3): open contacts pulled apart, close contacts that
            // penetrate; a contact set that is not one of the seven keeps the configuration
            // (Fig. 4.4 vi).
            for _ in 0..3 {
                let cfg = &CONFIGURATIONS[self.mode];
                let mut mask = cfg.mask();
                for (k, contact) in cfg.contacts.iter().enumerate() {
                    if ev.lam[k] < 0.0 {
                        mask &= !contact.bit();
                    }
                }
                // A contact closes when it penetrates while approaching (a contact that has
                // just opened sits at gap 0 ± round-off and must not close again at once), or
                // when it penetrates beyond round-off.
                for contact in Contact::ALL {
                    if !cfg.contacts.contains(&contact) {
                        let gap = self.gap(contact, &ev.x);
                        let rate = self.gap_rate(contact, &ev.xd);
                        if gap < -GAP_ROUND_OFF || (gap < 0.0 && rate < 0.0) {
                            mask |= contact.bit();
                        }
                    }
                }
                if mask == cfg.mask() {
                    break;
                }
                match configuration_of(mask) {
                    Some(to) => {
                        *y = self.switch_to(to, y);
                        self.clear_cache();
                        round = true;
                        ev = self.evaluation(t, y);
                    }
                    None => break,
                }
            }
            // Stick and slip of the friction elements in the (new) configuration.
            round |= self.update_friction(t, y, &ev);
            changed |= round;
            if !round {
                break;
            }
        }
        changed
    }

    fn next_stop(&self, t: f64) -> Option<f64> {
        self.input.next_kink(t)
    }
}

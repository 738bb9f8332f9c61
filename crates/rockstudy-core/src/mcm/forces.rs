//! The forces on the car: the rail input, the friction rows, the suspension forces and
//! the constrained dynamics with their contact and friction multipliers.

use crate::config::Contact;
use crate::model::friction_sign;
use crate::params::VehicleParams;
use crate::stick_slip::{FrictionLaw, Phases, MAX_ELEMENTS};
use crate::track::{RailInput, RailState};

use super::constraint::{mass_diag, ConfigData};
use super::evaluate::Dynamics;
use super::Mcm;

/// Rail term of a friction element's relative velocity v = a·ẋ − w.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum RailTerm {
    /// Right rail Z_R (spring group s1).
    Right,
    /// Left rail Z_L (spring group s2).
    Left,
    /// Alignment Y (lateral suspension s4).
    Alignment,
    /// Z_R − Z_L (stabilizer s3 on the relative roll 2fθ_c − Z_R + Z_L).
    Roll,
}

impl RailTerm {
    #[inline]
    pub(super) fn rate(self, r: &Rails) -> f64 {
        match self {
            RailTerm::Right => r.dz_r,
            RailTerm::Left => r.dz_l,
            RailTerm::Alignment => r.dya,
            RailTerm::Roll => r.dz_r - r.dz_l,
        }
    }

    #[inline]
    pub(super) fn accel(self, r: &Rails) -> f64 {
        match self {
            RailTerm::Right => r.ddz_r,
            RailTerm::Left => r.ddz_l,
            RailTerm::Alignment => r.ddya,
            RailTerm::Roll => r.ddz_r - r.ddz_l,
        }
    }
}

/// The friction elements of §4.1.1 as (row a in x, rail term, F₀): spring groups s1, s2
/// (F_t), lateral suspension s4 (F_t), stabilizer s3 (F_c; omitted when F_c = 0).
pub(super) fn friction_rows(p: &VehicleParams) -> Vec<([f64; 6], RailTerm, f64)> {
    let mut v = vec![
        ([0.0, 0.0, 0.0, 1.0, 0.0, p.f], RailTerm::Right, p.f_t),
        ([0.0, 0.0, 0.0, 1.0, 0.0, -p.f], RailTerm::Left, p.f_t),
        ([0.0, 0.0, 0.0, 0.0, 1.0, -p.h], RailTerm::Alignment, p.f_t),
    ];
    if p.f_c > 0.0 {
        v.push(([0.0, 0.0, 2.0 * p.f, 0.0, 0.0, 0.0], RailTerm::Roll, p.f_c));
    }
    v
}

/// Rail positions, rates and accelerations the dynamics see (a lifted wheel's are zero).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Rails {
    pub(super) z_r: f64,
    dz_r: f64,
    ddz_r: f64,
    pub(super) z_l: f64,
    dz_l: f64,
    ddz_l: f64,
    pub(super) ya: f64,
    dya: f64,
    ddya: f64,
}

impl Rails {
    /// The rails at `t` (positions, rates, accelerations), without lift.
    fn of(input: &RailInput, t: f64) -> Self {
        let s = input.at(t);
        let (ya, dya) = s.y();
        let a = input.accel_with(t, &s);
        Rails {
            z_r: s.z_r,
            dz_r: s.dz_r,
            ddz_r: a.z_r,
            z_l: s.z_l,
            dz_l: s.dz_l,
            ddz_l: a.z_l,
            ya,
            dya,
            ddya: 0.5 * (a.y_r + a.y_l),
        }
    }

    /// These rails as a car with wheels `lift` sees them (a lifted wheel gets none).
    #[inline]
    fn lifted(mut self, lift: [bool; 2]) -> Self {
        if lift[0] {
            (self.z_r, self.dz_r, self.ddz_r) = (0.0, 0.0, 0.0);
        }
        if lift[1] {
            (self.z_l, self.dz_l, self.ddz_l) = (0.0, 0.0, 0.0);
        }
        self
    }

    pub(super) fn at_rest(s: &RailState) -> Self {
        let (ya, _) = s.y();
        Rails {
            z_r: s.z_r,
            z_l: s.z_l,
            ya,
            ..Default::default()
        }
    }
}

/// Suspension quantities needed besides the generalized forces (wheel loads).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Aux {
    /// Forces on the bolster from the right / left spring groups (up) and lateral suspension.
    p_r: f64,
    p_l: f64,
    p_h: f64,
    /// Stabilizer damper forces on the car body (up), right / left.
    d_r: f64,
    d_l: f64,
    /// Stabilizer friction F_c · s3.
    fc: f64,
}

impl Aux {
    /// Add the stuck elements' multipliers to the friction forces they stand for.
    pub(super) fn with_multipliers(mut self, lam: &[f64; MAX_ELEMENTS]) -> Self {
        self.p_r += lam[0];
        self.p_l += lam[1];
        self.p_h += lam[2];
        self.fc -= lam[3];
        self
    }
}

impl Mcm {
    /// The rails at `t` as a car with wheels `lift` sees them.
    #[inline]
    pub(super) fn rails(&self, t: f64, lift: [bool; 2]) -> Rails {
        let (tc, r) = self.rails_cache.get();
        let r = if tc == t {
            r
        } else {
            let r = Rails::of(&self.input, t);
            self.rails_cache.set((t, r));
            r
        };
        r.lifted(lift)
    }

    pub(super) fn coulomb(&self) -> bool {
        self.law == FrictionLaw::Coulomb
    }
}

impl Mcm {
    fn lateral_spring(&self, delta: f64) -> f64 {
        // Bilinear, force-continuous: K_h inside the gib clearance, K_h,gib beyond (App. II).
        let p = &self.p;
        let over = delta.abs() - p.gib_clearance;
        let mut f = p.k_h * delta;
        if over > 0.0 {
            f += (p.k_h_gib - p.k_h) * over * delta.signum();
        }
        f
    }

    /// Relative velocities of the friction elements.
    #[inline]
    pub(super) fn friction_rates(&self, xd: &[f64; 6], rails: &Rails) -> [f64; MAX_ELEMENTS] {
        let mut v = [0.0; MAX_ELEMENTS];
        for (k, (a, term, _)) in self.friction.iter().enumerate() {
            v[k] = a.iter().zip(xd).map(|(a, b)| a * b).sum::<f64>() - term.rate(rails);
        }
        v
    }

    /// Generalized forces (all but inertia and stuck friction) on
    /// x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t] with the friction phases `phases`.
    #[inline(always)]
    pub(super) fn forces_with(
        &self,
        x: &[f64; 6],
        xd: &[f64; 6],
        r: &Rails,
        phases: &Phases,
    ) -> ([f64; 6], Aux) {
        let p = &self.p;
        let [_, _, _, zt, yt, tht] = *x;
        let [dzc, _, dthc, dzt, _, dtht] = *xd;
        // Friction along each element's row: the regularized law, or the slip force of the
        // exact law (a stuck element's force is its multiplier, added by the caller).
        let mut fr = [0.0; MAX_ELEMENTS];
        match self.law {
            FrictionLaw::Regularized { .. } => {
                let v = self.friction_rates(xd, r);
                for (k, (_, _, f0)) in self.friction.iter().enumerate() {
                    fr[k] = -f0 * friction_sign(v[k], self.width);
                }
            }
            FrictionLaw::Coulomb => {
                for (k, (_, _, f0)) in self.friction.iter().enumerate() {
                    fr[k] = phases.slip_force(k, *f0);
                }
            }
        }
        // Vertical spring groups, bolster to rails (V and D of §4.1.1).
        let dr = zt + p.f * tht - r.z_r;
        let ddr = dzt + p.f * dtht - r.dz_r;
        let dl = zt - p.f * tht - r.z_l;
        let ddl = dzt - p.f * dtht - r.dz_l;
        let p_r = -p.k * dr - p.c_t * ddr + fr[0];
        let p_l = -p.k * dl - p.c_t * ddl + fr[1];
        // Lateral suspension with friction (s4) and the gib stop.
        let delta_h = yt - p.h * tht - r.ya;
        let p_h = -self.lateral_spring(delta_h) + fr[2];
        // Stabilizer: viscous C_c car body to side frame, friction F_c on the relative roll (s3).
        let d_r = -p.c_c * (dzc + p.f * dthc - r.dz_r);
        let d_l = -p.c_c * (dzc - p.f * dthc - r.dz_l);
        let fc = -fr[3];
        let gen = [
            -p.m_c * p.g + d_r + d_l,
            0.0,
            p.f * (d_r - d_l) - 2.0 * p.f * fc,
            -p.m_t * p.g + p_r + p_l,
            p_h,
            p.f * (p_r - p_l) - p.h * p_h,
        ];
        (
            gen,
            Aux {
                p_r,
                p_l,
                p_h,
                d_r,
                d_l,
                fc,
            },
        )
    }

    /// Wheel loads R_R, R_L from the equilibrium of the massless wheelset and side frames
    /// (§4.1.2 iii, rederived: docs/MODEL.md § Wheel loads).
    pub(super) fn wheel_loads(&self, a: &Aux) -> (f64, f64) {
        let p = &self.p;
        let v_r = a.p_r + a.d_r - a.fc;
        let v_l = a.p_l + a.d_l + a.fc;
        let h_w = -a.p_h;
        let total = v_r + v_l + p.m_w * p.g;
        let diff = (p.f * (v_r - v_l) + p.r1 * h_w) / p.w_b;
        (0.5 * (total + diff), 0.5 * (total - diff))
    }

    /// Accelerations q̈ (into `qdd`) in configuration `c` with friction phases `phases`.
    #[inline]
    pub(super) fn dynamics_with(
        &self,
        c: &ConfigData,
        t: f64,
        y: &[f64],
        phases: &Phases,
        qdd: &mut [f64; 4],
    ) -> Dynamics {
        let (x, xd) = c.expand(y);
        let mask = if self.coulomb() {
            phases.stuck_mask()
        } else {
            0
        };
        let rails = self.rails(t, self.lift);
        let (mut f, aux) = self.forces_with(&x, &xd, &rails, phases);
        let mut b = [0.0; MAX_ELEMENTS];
        if mask != 0 {
            for (k, (_, term, _)) in self.friction.iter().enumerate() {
                if mask & (1 << k) != 0 {
                    b[k] = term.accel(&rails);
                }
            }
        }
        let (q, lam) = c.lean(mask).apply(&f, &b);
        *qdd = q;
        if mask != 0 {
            for (k, (a, _, _)) in self.friction.iter().enumerate() {
                for j in 0..6 {
                    f[j] += a[j] * lam[k];
                }
            }
        }
        Dynamics {
            x,
            xd,
            f,
            lam,
            aux,
            rails,
        }
    }

    /// Multipliers for generalized forces `f` and the accelerations q̈ = P f they give
    /// (ẍ = T q̈, λ = W (Mẍ − f)).
    #[inline]
    pub(super) fn multipliers_from(
        p: &VehicleParams,
        c: &ConfigData,
        f: &[f64; 6],
        qdd: &[f64; 4],
    ) -> [f64; 3] {
        let mdiag = mass_diag(p);
        let mut r = [0.0; 6];
        for i in 0..6 {
            let xdd: f64 = (0..c.n).map(|j| c.t[i][j] * qdd[j]).sum();
            r[i] = mdiag[i] * xdd - f[i];
        }
        let mut lam = [0.0; 3];
        for k in 0..c.m {
            lam[k] = (0..6).map(|j| c.w[k][j] * r[j]).sum();
        }
        lam
    }

    /// Rate of a contact's gap.
    pub(super) fn gap_rate(&self, contact: Contact, xd: &[f64; 6]) -> f64 {
        let (row, _) = contact.gap_row(&self.p);
        row.iter().zip(xd).map(|(a, b)| a * b).sum::<f64>()
    }

    pub(super) fn gap(&self, contact: Contact, x: &[f64; 6]) -> f64 {
        let (row, g0) = contact.gap_row(&self.p);
        row.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() + g0
    }
}

//! Periodic responses by shooting, their Floquet multipliers, and pseudo-arclength
//! continuation in speed (issue 15; docs/MODEL.md §13).
//!
//! The forced car is a T-periodic hybrid system, T = 2L/v (one rail length per period,
//! `RailInput::period`). A periodic orbit is a section state y₀ at t ≡ 0 (mod kT) with
//! φ_kT(y₀) = y₀, the discrete state (friction phases) included. Newton on the shooting
//! residual r(y) = φ(y) − y uses the monodromy M = ∂φ/∂y by **forward finite differences of
//! the flow**: n + 1 runs of one period, independent, on rayon. The flow is integrated by
//! RK4 on a grid that ends exactly at kT and steps onto every joint; events (contact kinks,
//! stick–slip) are located inside the step as in every run, so the differences see the
//! saltation of each switch without modelling it (docs/MODEL.md §13 on why the location
//! error does not spoil them).
//!
//! Pure and deterministic: no I/O, no global state; `cancel` is polled inside every run.
//!
//! `map` holds the Poincaré map, `monodromy` its finite-difference Jacobian and the Floquet
//! multipliers, `shooting` Newton on the periodic orbit, `continuation` the
//! pseudo-arclength curve in speed, `bifurcation` the test functions and their location,
//! `natural` the stable branches by natural continuation, `middle` the unstable middle
//! branch between them and `edge` its edge tracking.

mod bifurcation;
mod continuation;
mod corrector;
mod edge;
mod map;
mod middle;
mod monodromy;
mod natural;
mod shooting;

pub use continuation::{
    continue_curve, Bifurcation, BifurcationKind, ContinuationOptions, Curve, CurvePoint,
    LOCKED_STEP_MPH,
};
pub use corrector::{CORRECTOR_TOL_FACTOR, KINK_TOL};
pub use edge::{
    edge_track, is_saddle, unstable_count, Edge, EdgeOptions, Fate, Tracked, SADDLE_ABOVE_SEVERE,
};
pub use map::PoincareMap;
pub use monodromy::{
    floquet, floquet_with, linearize, Floquet, Linearization, NEUTRAL_TOL, STABILITY_MARGIN,
};
pub use natural::{
    stable_branches, BasinBoundary, Direction, MiddleBranch, StableBranch, StableCurves,
    JUMP_MIN_DEG, JUMP_PERIODS, JUMP_RATIO, SETTLE_PERIODS,
};
pub use shooting::{settle_from, shoot, steady_orbit, McmAt, ModelAt, Orbit, ScmAt};

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::mcm::Mcm;
use crate::model::VehicleModel;
use crate::scm::Scm;
use crate::stick_slip::Phases;

/// A model whose periodic responses can be computed: its discrete state at the section and
/// the weights that make its state components comparable (inches of motion).
pub trait PeriodicModel: VehicleModel + Clone + Send {
    /// The discrete state carried across the section (friction phases, configuration).
    type Discrete: Copy + PartialEq + std::fmt::Debug + Send + Sync;
    fn discrete(&self) -> Self::Discrete;
    fn set_discrete(&mut self, d: Self::Discrete);
    /// Weight of each state component in the norms and finite differences: a unit change of
    /// component j counts as `w[j]` inches of motion (angles × a lever, rates / ω).
    fn weights(&self, n: usize, omega: f64) -> Vec<f64>;
    /// Put the section state on the constraints of discrete state `d` (a stuck element at
    /// rest relative to its ends). A Newton or predictor step of finite size moves the rates
    /// of stuck elements by more than the integrator tolerates before it lets them slip
    /// (`stick_slip::V_REST`); projecting keeps the step on the manifold the flow's
    /// linearization describes.
    fn project(&self, d: Self::Discrete, y: &mut [f64]);
    /// A discrete state consistent with the section state y: what a start that is no
    /// orbit's (a point between two orbits, in edge tracking) begins with.
    fn discrete_at(&self, y: &[f64]) -> Self::Discrete;
    /// Zero the components of y that are no coordinates in discrete state `d` (the MCM's
    /// padding slots of a 3-coordinate configuration), at both ends of every run of the
    /// map: they stay out of the residual, the Newton steps and the monodromy (whose rows
    /// and columns there are exactly zero, multipliers 0, not a spurious 1).
    fn neutralize(&self, _d: Self::Discrete, _y: &mut [f64]) {}
}

/// Lever [in] that turns a roll angle into inches of motion (about the half-gauge f).
const LEVER_IN: f64 = 40.0;

impl PeriodicModel for Scm {
    type Discrete = Phases;

    fn discrete(&self) -> Phases {
        self.phases()
    }

    fn set_discrete(&mut self, d: Phases) {
        *self = self.clone().with_phases(d);
    }

    fn weights(&self, n: usize, omega: f64) -> Vec<f64> {
        // x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t, Z_w, Y_w, θ_w], then the rates.
        (0..n)
            .map(|j| {
                let pos = if j % 3 == 2 { LEVER_IN } else { 1.0 };
                if j < n / 2 {
                    pos
                } else {
                    pos / omega.max(1e-3)
                }
            })
            .collect()
    }

    fn discrete_at(&self, y: &[f64]) -> Phases {
        // An element moving relative to its ends slips against its motion; one at rest
        // starts stuck (the first update of the run releases it if |λ| > F₀,
        // `stick_slip::resolve`).
        let mut d = self.phases();
        if y.len() != 18 {
            return d;
        }
        let rates = self.friction_rates(y);
        for k in 0..d.n {
            d.phase[k] = if rates[k].abs() > crate::stick_slip::V_REST {
                crate::stick_slip::Phase::Slipping {
                    dir: rates[k].signum(),
                }
            } else {
                crate::stick_slip::Phase::Stuck
            };
        }
        d
    }

    fn project(&self, d: Phases, y: &mut [f64]) {
        let mask = d.stuck_mask();
        if mask == 0 || y.len() != 18 {
            return;
        }
        // The stuck rows J from the relative rates of unit velocities; the M-orthogonal
        // projection ẋ ← ẋ − M⁻¹Jᵀ(JM⁻¹Jᵀ)⁺Jẋ (the smallest kinetic-energy change).
        let stuck: Vec<usize> = (0..d.n).filter(|k| mask & (1 << k) != 0).collect();
        let mut j = DMatrix::zeros(stuck.len(), 9);
        for c in 0..9 {
            let mut e = [0.0; 18];
            e[9 + c] = 1.0;
            let rates = self.friction_rates(&e);
            for (r, &k) in stuck.iter().enumerate() {
                j[(r, c)] = rates[k];
            }
        }
        let m_inv = DMatrix::from_diagonal(&DVector::from_iterator(
            9,
            self.mass().iter().map(|m| 1.0 / m),
        ));
        let xd = DVector::from_column_slice(&y[9..18]);
        let g = &j * &m_inv * j.transpose();
        let Ok(lam) = g.svd(true, true).solve(&(&j * &xd), 1e-12) else {
            return;
        };
        let corr = &m_inv * j.transpose() * lam;
        for i in 0..9 {
            y[9 + i] -= corr[i];
        }
    }
}

/// The MCM's discrete state at the section: its configuration (the padded reduced state
/// [q; q̇] means x = T q + x0 of this configuration), the lifted wheels and the friction
/// phases. An orbit is a fixed point only when all three agree at both ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McmDiscrete {
    /// Configuration index (`config::CONFIGURATIONS`).
    pub mode: usize,
    /// Wheels lifted: [right, left].
    pub lift: [bool; 2],
    pub phases: Phases,
}

impl PeriodicModel for Mcm {
    type Discrete = McmDiscrete;

    fn discrete(&self) -> McmDiscrete {
        McmDiscrete {
            mode: self.mode(),
            lift: self.lift(),
            phases: self.phases(),
        }
    }

    fn set_discrete(&mut self, d: McmDiscrete) {
        self.set_section_state(d.mode, d.lift, d.phases);
    }

    fn weights(&self, n: usize, omega: f64) -> Vec<f64> {
        // q = [Z_c, Y_c, θ_c, θ_t] in every configuration (θ_t a coordinate only when there
        // are 4; a padding slot otherwise), then the rates.
        (0..n)
            .map(|j| {
                let pos = if j % 4 >= 2 { LEVER_IN } else { 1.0 };
                if j < n / 2 {
                    pos
                } else {
                    pos / omega.max(1e-3)
                }
            })
            .collect()
    }

    fn discrete_at(&self, y: &[f64]) -> McmDiscrete {
        // The model's configuration and lift; friction as the SCM's (`discrete_at` there).
        let mut d = self.discrete();
        if y.len() != 8 {
            return d;
        }
        let rates = self.friction_rates_at(0.0, y);
        for (k, r) in rates.iter().enumerate().take(d.phases.n) {
            d.phases.phase[k] = if r.abs() > crate::stick_slip::V_REST {
                crate::stick_slip::Phase::Slipping { dir: r.signum() }
            } else {
                crate::stick_slip::Phase::Stuck
            };
        }
        d
    }

    fn project(&self, d: McmDiscrete, y: &mut [f64]) {
        // The section is t ≡ 0 (mod kT): the stuck rows' rail rates are those at t = 0.
        let mut m = self.clone();
        m.set_discrete(d);
        m.project_stuck(0.0, &d.phases, y);
    }

    fn neutralize(&self, d: McmDiscrete, y: &mut [f64]) {
        if y.len() != 8 {
            return;
        }
        let n = crate::config::CONFIGURATIONS[d.mode.min(6)].dof();
        for i in n..4 {
            y[i] = 0.0;
            y[4 + i] = 0.0;
        }
    }
}

/// Numerical settings of shooting and continuation.
#[derive(Debug, Clone, Copy)]
pub struct ShootingOptions {
    /// RK4 step [s] (rounded down so that a whole number of steps, a multiple of 2k, fills kT).
    pub step_s: f64,
    /// Subharmonic order k: the orbit repeats after k forcing periods.
    pub period_multiple: u32,
    /// Converged when the weighted residual ‖W(φ(y) − y)‖ is below this [in].
    pub tol_in: f64,
    /// Newton iterations per orbit.
    pub max_iter: u32,
    /// Forward-difference increment [in of weighted motion].
    pub fd_step_in: f64,
}

impl Default for ShootingOptions {
    fn default() -> Self {
        Self {
            step_s: 1e-3,
            period_multiple: 1,
            tol_in: 1e-7,
            max_iter: 20,
            fd_step_in: 1e-7,
        }
    }
}

/// What one orbit looks like (over its k periods).
#[derive(Debug, Clone, Copy, Default, Serialize, schemars::JsonSchema)]
pub struct OrbitMeasures {
    /// Amplitude of the θ_c component at the forcing frequency [deg].
    pub amplitude_deg: f64,
    pub max_abs_rock_angle_deg: f64,
    pub peak_to_peak_rock_angle_deg: f64,
    pub min_wheel_load_fraction: f64,
    /// Time in each configuration over the orbit [s], by `config::label` index.
    #[serde(skip)]
    pub configuration_time: [f64; 8],
}

/// φ(y₀), the discrete state at the end, and the orbit's measures if asked for.
pub type Image<D> = (Vec<f64>, D, Option<OrbitMeasures>);

//! The multiconfiguration model (ch. 4, App. I, App. II listing).
//!
//! Car body and bolster move in the plane of the track cross-section, wheelsets are
//! massless and follow the rails (§2.2 v). In each of the seven configurations of
//! `config::CONFIGURATIONS` the active contacts are holonomic constraints A x + g0 = 0;
//! a constraint map x = T q + x0 from the 3 or 4 independent coordinates q to
//! x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t] gives the reduced equations
//! (TᵀMT) q̈ = Tᵀ f(x, ẋ, t) — the projection of the Lagrangian of §4.1.1 — and the
//! contact forces L1–L5 are the Lagrange multipliers λ = (AAᵀ)⁻¹A(Mẍ − f) (eqs. 4.2.x).
//! Transitions (§4.1.3, Fig. 4.4): a contact whose force turns negative opens, a contact
//! whose gap closes engages with a plastic impact — the velocity is projected onto the new
//! constraint manifold conserving the generalized momentum TᵀMẋ.
//!
//! Friction (F_t on the spring groups s1, s2 and the lateral suspension s4, F_c on the
//! stabilizer s3) is exact Coulomb friction by default: a stuck element is one more
//! velocity constraint on q, solved with the contact constraints by `stick_slip`; the
//! regularized law F₀ sat(v / w) is kept as the reference.

/// Default fixed RK4 step of the MCM [s]: the largest step whose 15-s runs are
/// within 1 % of Dopri5 at rtol 1e-9 with the exact friction law (docs/MODEL.md §6).
pub const DEFAULT_STEP_S: f64 = 0.005;

mod constraint;
mod equilibrium;
mod evaluate;
mod forces;
mod transitions;

use crate::config::CONFIGURATIONS;
use crate::error::StudyError;
use crate::model::{Sample, VehicleModel};
use crate::params::VehicleParams;
use crate::stick_slip::{FrictionLaw, Phases};
use crate::track::RailInput;

use constraint::ConfigData;
use evaluate::Evaluation;
use forces::{friction_rows, RailTerm, Rails};

/// A penetration deeper than this [in] closes a contact whatever its rate (round-off of a
/// gap that sits at 0 is ~1e-16 in).
const GAP_ROUND_OFF: f64 = 1e-9;

/// Slots for independent coordinates in the state: configurations with 3 leave the
/// fourth at zero (T and P are zero-padded), so the state is always [q; q̇] of length 8
/// and the hot loops have fixed trip counts.
const NQ: usize = 4;

/// State [q; 0] padded to 2·NQ from the first coordinates `q`.
fn padded(q: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; 2 * NQ];
    y[..q.len()].copy_from_slice(q);
    y
}

/// The MCM at one speed.
#[derive(Debug, Clone)]
pub struct Mcm {
    p: VehicleParams,
    input: RailInput,
    law: FrictionLaw,
    /// Width of the regularized law [in/s] (unused by the exact law).
    width: f64,
    cfg: Vec<ConfigData>,
    /// Friction elements: row a in x, rail term, F₀.
    friction: Vec<([f64; 6], RailTerm, f64)>,
    phases: Phases,
    mode: usize,
    /// Wheel lifted: [right, left]; the lifted wheel gets no rail input (§2.1 ii, App. II).
    lift: [bool; 2],
    /// Keep the configuration fixed (for linear checks).
    hold: bool,
    /// Number of wheel-lift events so far.
    pub lift_events: u32,
    /// Number of configuration switches so far.
    pub switches: u32,
    /// Number of stick–slip transitions so far.
    pub friction_switches: u32,
    /// The last full evaluation (at a step end: shared by events, update, sample and
    /// RK4's first stage of the next step), keyed by (t, y) with the current mode,
    /// phases and lift; cleared whenever one of those changes.
    last: std::cell::RefCell<Option<(f64, [f64; 2 * NQ], Evaluation)>>,
    /// The rails at the last instant asked for (RK4's two middle stages share one).
    rails_cache: std::cell::Cell<(f64, Rails)>,
}

impl Mcm {
    /// The model for `p` on `input` with the regularized friction law of width
    /// `friction_width` [in/s] (the reference law; see [`Mcm::with_law`]).
    pub fn new(
        p: VehicleParams,
        input: RailInput,
        friction_width: f64,
    ) -> Result<Self, StudyError> {
        Self::with_law(
            p,
            input,
            FrictionLaw::Regularized {
                width: friction_width,
            },
        )
    }

    /// The model for `p` on `input` with friction law `law`.
    pub fn with_law(
        p: VehicleParams,
        input: RailInput,
        law: FrictionLaw,
    ) -> Result<Self, StudyError> {
        let cfg = (0..CONFIGURATIONS.len())
            .map(|i| ConfigData::build(&p, i))
            .collect::<Result<Vec<_>, _>>()?;
        let friction = friction_rows(&p);
        let width = match law {
            FrictionLaw::Regularized { width } => width,
            FrictionLaw::Coulomb => 0.0,
        };
        Ok(Self {
            phases: Phases::all_stuck(friction.len()),
            friction,
            p,
            input,
            law,
            width,
            cfg,
            mode: 0,
            lift: [false, false],
            hold: false,
            lift_events: 0,
            switches: 0,
            friction_switches: 0,
            last: std::cell::RefCell::new(None),
            rails_cache: std::cell::Cell::new((f64::NAN, Rails::default())),
        })
    }

    /// Hold the current configuration (no transitions, no wheel lift): the linear model.
    pub fn hold_configuration(mut self, hold: bool) -> Self {
        self.hold = hold;
        self
    }

    /// Start in configuration `index` (default 0 = configuration 1).
    pub fn in_configuration(mut self, index: usize) -> Self {
        self.mode = index.min(CONFIGURATIONS.len() - 1);
        self
    }

    /// The reduced state of full coordinates `x` and velocities `v` (zero if absent) in the
    /// current configuration (M-weighted projection onto its constraint manifold).
    pub fn state_from(&self, x: &[f64], v: &[f64]) -> Vec<f64> {
        let mut xa = [0.0; 6];
        let mut va = [0.0; 6];
        for (i, xi) in x.iter().take(6).enumerate() {
            xa[i] = *xi;
        }
        for (i, vi) in v.iter().take(6).enumerate() {
            va[i] = *vi;
        }
        self.cfg[self.mode].reduce(&xa, &va)
    }

    /// Start with friction phases `phases` (a continuation's state).
    pub fn with_phases(mut self, phases: Phases) -> Self {
        if phases.n == self.phases.n {
            self.phases = phases;
        }
        self
    }

    /// Current configuration index.
    pub fn mode(&self) -> usize {
        self.mode
    }

    /// Phases of the friction elements (exact law).
    pub fn phases(&self) -> Phases {
        self.phases
    }

    /// The friction law.
    pub fn law(&self) -> FrictionLaw {
        self.law
    }

    /// Wheels lifted: [right, left].
    pub fn lift(&self) -> [bool; 2] {
        self.lift
    }

    /// Put the model in configuration `mode` with wheels `lift` and friction phases
    /// `phases` (a periodic orbit's discrete state at its section; the state is not mapped).
    pub fn set_section_state(&mut self, mode: usize, lift: [bool; 2], phases: Phases) {
        self.mode = mode.min(CONFIGURATIONS.len() - 1);
        self.lift = lift;
        if phases.n == self.phases.n {
            self.phases = phases;
        }
        self.clear_cache();
    }

    /// Relative velocities of the friction elements at (t, y) in the current configuration,
    /// with the rails as the car with its current lift sees them.
    pub fn friction_rates_at(&self, t: f64, y: &[f64]) -> Vec<f64> {
        let (_, xd) = self.cfg[self.mode].expand(y);
        let v = self.friction_rates(&xd, &self.rails(t, self.lift));
        v[..self.friction.len()].to_vec()
    }

    /// Put the rates of y (a state of the current configuration) on the constraints of the
    /// elements stuck in `phases` at time t (the M-orthogonal projection the step-end update
    /// uses), and zero the padding slots of a 3-coordinate configuration.
    pub fn project_stuck(&self, t: f64, phases: &Phases, y: &mut [f64]) {
        let c = &self.cfg[self.mode];
        if y.len() != 2 * NQ {
            return;
        }
        for i in c.n..NQ {
            y[i] = 0.0;
            y[NQ + i] = 0.0;
        }
        let mask = if self.coulomb() {
            phases.stuck_mask()
        } else {
            0
        };
        if mask == 0 {
            return;
        }
        let rails = self.rails(t, self.lift);
        let mut w = [0.0; crate::stick_slip::MAX_ELEMENTS];
        for (k, (_, term, _)) in self.friction.iter().enumerate() {
            w[k] = term.rate(&rails);
        }
        c.solves.get(mask).project(&mut y[NQ..NQ + c.n], &w);
    }
}

impl VehicleModel for Mcm {
    fn initial_state(&self) -> Vec<f64> {
        self.track_equilibrium(0.0)
    }

    fn level_state(&self) -> Vec<f64> {
        padded(&self.static_q(self.mode, &Rails::default()))
    }

    fn unloaded_state(&self) -> Vec<f64> {
        vec![0.0; 2 * NQ]
    }

    fn sample(&self, t: f64, y: &[f64]) -> Sample {
        // `events` and `update` have just evaluated this very state; reuse it.
        self.ensure_evaluated(t, y);
        self.with_cached(t, y, |ev| ev.sample)
            .unwrap_or_else(|| self.evaluate(t, y).sample)
    }

    fn static_wheel_load(&self) -> f64 {
        self.p.static_wheel_load()
    }
}

//! The single configuration model (ch. 5, Table 5.1, eqs. 5.1–5.5).
//!
//! Nine degrees of freedom x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t, Z_w, Y_w, θ_w]: car body,
//! bolster, and wheelset with side frames. The configurations of the MCM appear through
//! bilinear contact springs that act only in compression (centre plate edges K_p, side
//! bearings K_b with clearance ε, wheel–rail vertical K_r, wheel–rail lateral K_rL, gib
//! stop K_G beyond the gib clearance). Forces are derived from the energy expressions
//! (eqs. 5.1–5.5), not from the printed accelerations of §5.3.1 (see docs/MODEL.md).

/// Default fixed RK4 step of the SCM [s]: the largest step whose 15-s runs are
/// within 1 % of Dopri5 at rtol 1e-9 with the exact friction law (docs/MODEL.md §6).
pub const DEFAULT_STEP_S: f64 = 0.001;

mod compiled;
mod elements;
mod equilibrium;
mod hybrid;

pub use compiled::Row;
pub use elements::{elements_of, Channel, Element, Elements, Law, Slot};

use crate::config::{classify, Contact};
use crate::model::{Sample, VehicleModel};
use crate::params::VehicleParams;
use crate::stick_slip::{FrictionLaw, Phases, SolveCache, MAX_DOF};
use crate::track::RailInput;

use compiled::{Compiled, Evaluation};
use elements::FrictionRow;

/// Generalized coordinate indices.
const ZC: usize = 0;
const YC: usize = 1;
const THC: usize = 2;
const ZT: usize = 3;
const YT: usize = 4;
const THT: usize = 5;
const ZW: usize = 6;
const YW: usize = 7;
const THW: usize = 8;

/// The SCM at one speed.
#[derive(Debug, Clone)]
pub struct Scm {
    p: VehicleParams,
    input: RailInput,
    law: FrictionLaw,
    /// Width of the regularized law [in/s] (unused by the exact law).
    width: f64,
    /// Force elements; with the exact law the friction elements are in `friction` instead.
    elements: Vec<Element>,
    friction: Vec<FrictionRow>,
    solves: Option<SolveCache>,
    phases: Phases,
    mass: [f64; 9],
    /// Static equilibrium coordinates on level track (the reference of the outputs).
    x_static: [f64; 9],
    /// Stick–slip transitions so far.
    pub friction_switches: u32,
    /// The elements sorted by law for the right-hand side.
    compiled: Compiled,
    /// The last full evaluation with the current phases (at a step end: shared by events,
    /// update, sample and RK4's first stage of the next step).
    last: std::cell::RefCell<Option<(f64, [f64; 18], Evaluation)>>,
}

impl Scm {
    /// The model for `p` on `input` with the regularized friction law of width
    /// `friction_width` [in/s] (the reference law; see [`Scm::with_law`]).
    pub fn new(p: VehicleParams, input: RailInput, friction_width: f64) -> Self {
        Self::with_law(
            p,
            input,
            FrictionLaw::Regularized {
                width: friction_width,
            },
        )
    }

    /// The model for `p` on `input` with friction law `law`.
    pub fn with_law(p: VehicleParams, input: RailInput, law: FrictionLaw) -> Self {
        let mass = [
            p.m_c, p.m_c, p.i_c, p.m_t, p.m_t, p.i_t, p.m_w, p.m_w, p.i_w,
        ];
        let mut elements = elements_of(&p);
        let mut friction = Vec::new();
        let width = match law {
            FrictionLaw::Regularized { width } => width,
            FrictionLaw::Coulomb => {
                elements.retain(|e| match e.law {
                    Law::Friction { f } => {
                        friction.push(FrictionRow { row: e.row, f0: f });
                        false
                    }
                    _ => true,
                });
                0.0
            }
        };
        let solves = (!friction.is_empty()).then(|| {
            let rows = friction
                .iter()
                .map(|fr| {
                    let mut r = [0.0; MAX_DOF];
                    r.copy_from_slice(&fr.row.dense());
                    r
                })
                .collect();
            let m_inv = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
                9,
                mass.iter().map(|m| 1.0 / m),
            ));
            SolveCache::new(rows, m_inv)
        });
        let mut scm = Self {
            phases: Phases::all_stuck(friction.len()),
            elements,
            friction,
            solves,
            p,
            input,
            law,
            width,
            mass,
            x_static: [0.0; 9],
            friction_switches: 0,
            compiled: Compiled::default(),
            last: std::cell::RefCell::new(None),
        };
        scm.compiled = Compiled::of(&scm.elements);
        scm.x_static = scm.level_equilibrium();
        scm
    }

    /// The force elements (with the exact law, without the friction elements).
    pub fn elements_list(&self) -> &[Element] {
        &self.elements
    }

    /// The friction law.
    pub fn law(&self) -> FrictionLaw {
        self.law
    }

    /// Phases of the friction elements (exact law).
    pub fn phases(&self) -> Phases {
        self.phases
    }

    /// Start with friction phases `phases` (a continuation's state).
    pub fn with_phases(mut self, phases: Phases) -> Self {
        if phases.n == self.phases.n {
            self.phases = phases;
        }
        self
    }

    /// Diagonal mass matrix.
    pub fn mass(&self) -> [f64; 9] {
        self.mass
    }

    /// Gravity as generalized forces.
    pub fn gravity(&self) -> [f64; 9] {
        let p = &self.p;
        let mut f = [0.0; 9];
        f[ZC] = -p.m_c * p.g;
        f[ZT] = -p.m_t * p.g;
        f[ZW] = -p.m_w * p.g;
        f
    }
}

impl Scm {
    /// Element forces at (t, y).
    pub fn elements(&self, t: f64, y: &[f64]) -> Elements {
        self.forces(y, &self.input.at(t)).1
    }
}

impl VehicleModel for Scm {
    fn initial_state(&self) -> Vec<f64> {
        self.track_equilibrium(0.0)
    }

    fn level_state(&self) -> Vec<f64> {
        let mut y = vec![0.0; 18];
        y[..9].copy_from_slice(&self.x_static);
        y
    }

    fn unloaded_state(&self) -> Vec<f64> {
        vec![0.0; 18]
    }

    fn sample(&self, t: f64, y: &[f64]) -> Sample {
        let rail = self.input.at(t);
        let el = self.evaluation(t, y).el;
        let mask = Contact::ALL
            .iter()
            .enumerate()
            .filter(|(k, _)| el.l[*k] > 0.0)
            .fold(0u8, |m, (_, c)| m | c.bit());
        Sample {
            theta_c: y[THC],
            y_c: y[YC] - self.x_static[YC],
            z_c: y[ZC] - self.x_static[ZC],
            theta_t: y[THT],
            config: classify(mask),
            l: el.l,
            r_r: el.r_r,
            r_l: el.r_l,
            gib_contact: el.delta_h.abs() >= self.p.gib_clearance,
            cross_level: rail.cross_level(),
        }
    }

    fn static_wheel_load(&self) -> f64 {
        self.p.static_wheel_load()
    }
}

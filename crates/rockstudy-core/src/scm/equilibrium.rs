//! Static equilibria (level and on the track), the linearization at a state and the
//! energy and power checks.

use crate::model::newton;
use crate::stick_slip::Phases;
use crate::track::RailState;

use super::elements::{Channel, Elements, Law};
use super::Scm;

impl Scm {
    /// Static equilibrium coordinates on level track, friction carrying nothing (Newton
    /// from every contact compressed).
    pub(super) fn level_equilibrium(&self) -> [f64; 9] {
        let p = &self.p;
        let zw = -(p.m_c + p.m_t + p.m_w) * p.g / (2.0 * p.k_r);
        let zt = zw - (p.m_c + p.m_t) * p.g / (2.0 * p.k);
        let zc = zt - p.m_c * p.g / (2.0 * p.k_p);
        self.equilibrium_from(
            &[zc, 0.0, 0.0, zt, 0.0, 0.0, zw, 0.0, 0.0],
            &RailState::default(),
        )
    }

    /// Static equilibrium on the rails in state `rail` (positions only), by Newton from
    /// `guess`. From the level equilibrium the first step is exact for a rail change that
    /// moves the car rigidly (no contact changes state: the model is piecewise linear).
    fn equilibrium_from(&self, guess: &[f64; 9], rail: &RailState) -> [f64; 9] {
        let q = newton(
            guess,
            |x| {
                let mut y = [0.0; 18];
                y[..9].copy_from_slice(x);
                let (f, _) = self.static_forces(&y, rail);
                f.iter().map(|v| v / 1e4).collect()
            },
            1e-10,
            50,
        );
        let mut out = [0.0; 9];
        out.copy_from_slice(&q);
        out
    }

    /// Generalized forces with every friction element carrying nothing.
    fn static_forces(&self, y: &[f64], rail: &RailState) -> ([f64; 9], Elements) {
        self.view_with(Phases::all_stuck(self.phases.n))
            .forces(y, rail)
    }
}

impl Scm {
    /// The state consistent with the track at `t`: static equilibrium on the rails as they
    /// are at `t`, moving with them — every element at its static deflection and at rest
    /// relative to its ends. For a rail state that moves the track rigidly (vertical,
    /// roll, lateral) that is the level equilibrium moved rigidly with it: the least-squares
    /// solution of a·Δx = s·Δu over every element's row is exact, and so is the one for
    /// the velocities. Newton polishes the positions (for a rail state that is not rigid,
    /// e.g. a gauge change, it finds the nearby equilibrium).
    pub fn track_equilibrium(&self, t: f64) -> Vec<f64> {
        let rail = self.input.at(t);
        let rows: Vec<([f64; 9], Channel, f64)> = self
            .elements
            .iter()
            .map(|e| (e.row.dense(), e.input, e.input_sign))
            .chain(
                self.friction
                    .iter()
                    .map(|f| (f.row.dense(), Channel::None, 0.0)),
            )
            .collect();
        let a = nalgebra::DMatrix::from_fn(rows.len(), 9, |i, j| rows[i].0[j]);
        let svd = a.svd(true, true);
        let follow = |pos: bool| -> [f64; 9] {
            let b = nalgebra::DVector::from_iterator(
                rows.len(),
                rows.iter().map(|(_, ch, sign)| {
                    let (u, du) = ch.of(&rail);
                    sign * if pos { u } else { du }
                }),
            );
            let mut out = [0.0; 9];
            if let Ok(x) = svd.solve(&b, 1e-12) {
                out.copy_from_slice(x.as_slice());
            }
            out
        };
        let shift = follow(true);
        let mut guess = self.x_static;
        for i in 0..9 {
            guess[i] += shift[i];
        }
        let at_rest = RailState {
            dz_r: 0.0,
            dz_l: 0.0,
            dy_r: 0.0,
            dy_l: 0.0,
            ..rail
        };
        let x = self.equilibrium_from(&guess, &at_rest);
        let mut y = vec![0.0; 18];
        y[..9].copy_from_slice(&x);
        y[9..].copy_from_slice(&follow(false));
        y
    }

    /// Static equilibrium coordinates on level track.
    pub fn static_state(&self) -> [f64; 9] {
        self.x_static
    }
}

impl Scm {
    /// Stiffness −∂f/∂x at x (friction carrying nothing), with f.
    fn stiffness_at(&self, x: &[f64; 9], rail: &RailState) -> ([f64; 9], nalgebra::DMatrix<f64>) {
        let mut y0 = [0.0; 18];
        y0[..9].copy_from_slice(x);
        let (f0, _) = self.static_forces(&y0, rail);
        let k = nalgebra::DMatrix::from_fn(9, 9, |i, j| {
            let h = 1e-7;
            let mut y = y0;
            y[j] += h;
            let (f, _) = self.static_forces(&y, rail);
            -(f[i] - f0[i]) / h
        });
        (f0, k)
    }

    /// Total mechanical energy on level track (kinetic + gravity + elastic) [lbf·in].
    pub fn energy(&self, y: &[f64]) -> f64 {
        let (x, xd) = y.split_at(9);
        let level = RailState::default();
        let kinetic: f64 = (0..9).map(|i| 0.5 * self.mass[i] * xd[i] * xd[i]).sum();
        let gravity: f64 = -self
            .gravity()
            .iter()
            .zip(x)
            .map(|(g, q)| g * q)
            .sum::<f64>();
        let elastic: f64 = self
            .elements
            .iter()
            .map(|e| e.energy(e.deflection(x, xd, &level).0))
            .sum();
        kinetic + gravity + elastic
    }

    /// Power dissipated by the viscous dampers [lbf·in/s] (friction excluded).
    pub fn viscous_power(&self, y: &[f64]) -> f64 {
        let xd = &y[9..];
        self.elements
            .iter()
            .map(|e| match e.law {
                Law::Viscous { c } => c * e.row.dot(xd).powi(2),
                _ => 0.0,
            })
            .sum()
    }
}

impl Scm {
    /// Linear mass and stiffness about static equilibrium (contacts as they are there,
    /// friction off), for modal checks.
    pub fn linear_mk(&self) -> (nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>) {
        let (_, k) = self.stiffness_at(&self.x_static, &RailState::default());
        let m = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&self.mass));
        (m, k)
    }
}

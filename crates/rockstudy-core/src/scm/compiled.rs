//! The compiled rows of the element deflections and their evaluation: the generalized
//! forces, the constrained accelerations with stuck friction, one full evaluation.

use crate::model::friction_sign;
use crate::stick_slip::{Phases, MAX_ELEMENTS};
use crate::track::RailState;

use super::elements::{Channel, Element, Elements, Law, Slot};
use super::Scm;

/// Sparse deflection row: δ = row·x over the nine coordinates.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    idx: [usize; 4],
    coef: [f64; 4],
    len: usize,
}

impl Row {
    pub(super) fn new(pairs: &[(usize, f64)]) -> Self {
        let mut r = Row {
            idx: [0; 4],
            coef: [0.0; 4],
            len: 0,
        };
        for (i, c) in pairs {
            if *c != 0.0 && r.len < 4 {
                r.idx[r.len] = *i;
                r.coef[r.len] = *c;
                r.len += 1;
            }
        }
        r
    }

    pub(super) fn from6(row: [f64; 6]) -> Self {
        let pairs: Vec<(usize, f64)> = row.iter().copied().enumerate().collect();
        Row::new(&pairs)
    }

    pub(super) fn scaled(self, s: f64) -> Self {
        let mut r = self;
        for c in &mut r.coef[..r.len] {
            *c *= s;
        }
        r
    }

    /// row·x
    #[inline]
    pub fn dot(&self, x: &[f64]) -> f64 {
        let mut s = 0.0;
        for k in 0..self.len {
            s += self.coef[k] * x[self.idx[k]];
        }
        s
    }

    /// f += row · force
    #[inline]
    pub fn add(&self, f: &mut [f64], force: f64) {
        for k in 0..self.len {
            f[self.idx[k]] += self.coef[k] * force;
        }
    }

    /// The row as a dense 9-vector.
    pub fn dense(&self) -> [f64; 9] {
        let mut d = [0.0; 9];
        for k in 0..self.len {
            d[self.idx[k]] += self.coef[k];
        }
        d
    }
}

/// A row padded to four entries (unused ones with coefficient 0 on coordinate 0), so the
/// hot loops have fixed trip counts.
#[derive(Debug, Clone, Copy)]
struct Row4 {
    idx: [usize; 4],
    coef: [f64; 4],
}

impl Row4 {
    pub(super) fn of(r: &Row) -> Self {
        let mut out = Row4 {
            idx: [0; 4],
            coef: [0.0; 4],
        };
        out.idx[..r.len].copy_from_slice(&r.idx[..r.len]);
        out.coef[..r.len].copy_from_slice(&r.coef[..r.len]);
        out
    }

    #[inline(always)]
    fn dot(&self, x: &[f64; 9]) -> f64 {
        self.coef[0] * x[self.idx[0]]
            + self.coef[1] * x[self.idx[1]]
            + self.coef[2] * x[self.idx[2]]
            + self.coef[3] * x[self.idx[3]]
    }

    #[inline(always)]
    fn add(&self, f: &mut [f64; 9], force: f64) {
        for k in 0..4 {
            f[self.idx[k]] += self.coef[k] * force;
        }
    }
}

/// The force elements sorted by law, for the right-hand side (no per-element dispatch).
#[derive(Debug, Clone, Default)]
pub(super) struct Compiled {
    /// Linear springs (k, slot: L5 for K_pL).
    linear: Vec<(Row4, f64, Slot)>,
    viscous: Vec<(Row4, f64)>,
    /// Regularized friction (the reference law only).
    friction: Vec<(Row4, f64)>,
    /// Compression-only contacts: row, k, clearance, input channel, input sign, slot.
    compression: Vec<(Row4, f64, f64, Channel, f64, Slot)>,
    /// Symmetric stops: row, k, clearance, slot.
    gap: Vec<(Row4, f64, f64, Slot)>,
}

impl Compiled {
    pub(super) fn of(elements: &[Element]) -> Self {
        let mut c = Compiled::default();
        for e in elements {
            let r = Row4::of(&e.row);
            match e.law {
                Law::Linear { k } => c.linear.push((r, k, e.slot)),
                Law::Viscous { c: cv } => c.viscous.push((r, cv)),
                Law::Friction { f } => c.friction.push((r, f)),
                Law::Compression { k, clearance } => {
                    c.compression
                        .push((r, k, clearance, e.input, e.input_sign, e.slot))
                }
                Law::Gap { k, clearance } => c.gap.push((r, k, clearance, e.slot)),
            }
        }
        c
    }
}

/// Everything known at one (t, y) with the model's current phases.
#[derive(Debug, Clone, Copy)]
pub(super) struct Evaluation {
    pub(super) a: [f64; 9],
    pub(super) lam: [f64; MAX_ELEMENTS],
    pub(super) el: Elements,
    /// Kink values of the bilinear springs (compression contacts, then stops).
    pub(super) kinks: [f64; 12],
    pub(super) n_kinks: usize,
}

impl Scm {
    /// The model seen with friction phases `phases`.
    pub(super) fn view_with(&self, phases: Phases) -> ScmView<'_> {
        ScmView { scm: self, phases }
    }
}

impl Scm {
    /// Generalized forces (all but inertia and stuck friction) and element forces at state
    /// y = [x, ẋ].
    #[inline]
    pub(super) fn forces(&self, y: &[f64], rail: &RailState) -> ([f64; 9], Elements) {
        self.view_with(self.phases).forces(y, rail)
    }

    /// The full evaluation at (t, y) with the current phases, cached.
    pub(super) fn evaluation(&self, t: f64, y: &[f64]) -> Evaluation {
        if let Some((tc, yc, ev)) = &*self.last.borrow() {
            if *tc == t && yc[..] == y[..18] {
                return *ev;
            }
        }
        let ev = self.view_with(self.phases).evaluate(y, &self.input.at(t));
        if let Some(yc) = y.first_chunk::<18>() {
            *self.last.borrow_mut() = Some((t, *yc, ev));
        }
        ev
    }

    pub(super) fn clear_cache(&self) {
        *self.last.borrow_mut() = None;
    }
}

impl Scm {
    /// Generalized forces (all but inertia) at state y = [x, ẋ] for a given rail state, for
    /// analysis (e.g. linearization by finite differences).
    pub fn generalized_forces(&self, y: &[f64], rail: &RailState) -> [f64; 9] {
        self.forces(y, rail).0
    }
}

/// The model with a given set of friction phases (to test a phase assignment).
pub(super) struct ScmView<'a> {
    scm: &'a Scm,
    phases: Phases,
}

impl ScmView<'_> {
    /// Generalized forces (all but inertia and stuck friction) and the element outputs, by
    /// the generic element list (analysis paths).
    pub(super) fn forces(&self, y: &[f64], rail: &RailState) -> ([f64; 9], Elements) {
        let mut x = [0.0; 9];
        let mut xd = [0.0; 9];
        x.copy_from_slice(&y[..9]);
        xd.copy_from_slice(&y[9..18]);
        let (f, el, _, _) = self.compiled_forces::<true>(&x, &xd, rail);
        (f, el)
    }

    /// Forces by the compiled element lists; with `OUT`, also the element outputs and the
    /// kink values of the bilinear springs.
    #[inline(always)]
    fn compiled_forces<const OUT: bool>(
        &self,
        x: &[f64; 9],
        xd: &[f64; 9],
        rail: &RailState,
    ) -> ([f64; 9], Elements, [f64; 12], usize) {
        let m = self.scm;
        let c = &m.compiled;
        let mut f = m.gravity();
        let mut out = Elements::default();
        let mut kinks = [0.0; 12];
        let mut nk = 0;
        let put = |slot: Slot, force: f64, d: f64, out: &mut Elements| match slot {
            Slot::None => {}
            Slot::L(k) => out.l[k] = force,
            Slot::WheelRight => out.r_r = force,
            Slot::WheelLeft => out.r_l = force,
            Slot::LateralDeflection => out.delta_h = d,
        };
        for (r, k, slot) in &c.linear {
            let d = r.dot(x);
            let force = -k * d;
            r.add(&mut f, force);
            if OUT {
                put(*slot, force, d, &mut out);
            }
        }
        for (r, cv) in &c.viscous {
            r.add(&mut f, -cv * r.dot(xd));
        }
        for (r, f0) in &c.friction {
            r.add(&mut f, -f0 * friction_sign(r.dot(xd), m.width));
        }
        for (r, k, clearance, ch, sign, slot) in &c.compression {
            let (u, _) = ch.of(rail);
            let d = r.dot(x) - sign * u;
            let pen = d + clearance;
            let force = if pen < 0.0 { -k * pen } else { 0.0 };
            if force != 0.0 {
                r.add(&mut f, force);
            }
            if OUT {
                put(*slot, force, d, &mut out);
                if nk < kinks.len() {
                    kinks[nk] = pen;
                    nk += 1;
                }
            }
        }
        for (r, k, clearance, slot) in &c.gap {
            let d = r.dot(x);
            let over = d.abs() - clearance;
            let force = if over > 0.0 {
                -k * over * d.signum()
            } else {
                0.0
            };
            if force != 0.0 {
                r.add(&mut f, force);
            }
            if OUT {
                put(*slot, force, d, &mut out);
                if nk < kinks.len() {
                    kinks[nk] = over;
                    nk += 1;
                }
            }
        }
        for (k, fr) in m.friction.iter().enumerate() {
            let force = self.phases.slip_force(k, fr.f0);
            if force != 0.0 {
                fr.row.add(&mut f, force);
            }
        }
        (f, out, kinks, nk)
    }

    /// Accelerations from forces `f`, constrained by the stuck elements; returns λ.
    #[inline(always)]
    fn constrained(&self, f: &[f64; 9], a: &mut [f64; 9]) -> [f64; MAX_ELEMENTS] {
        let m = self.scm;
        for i in 0..9 {
            a[i] = f[i] / m.mass[i];
        }
        if let Some(solves) = &m.solves {
            let mask = self.phases.stuck_mask();
            if mask != 0 {
                return solves.get(mask).constrain(a, &[0.0; MAX_ELEMENTS]);
            }
        }
        [0.0; MAX_ELEMENTS]
    }

    #[inline]
    pub(super) fn accelerations(
        &self,
        y: &[f64],
        rail: &RailState,
    ) -> ([f64; 9], [f64; MAX_ELEMENTS]) {
        let mut x = [0.0; 9];
        let mut xd = [0.0; 9];
        x.copy_from_slice(&y[..9]);
        xd.copy_from_slice(&y[9..18]);
        let (f, _, _, _) = self.compiled_forces::<false>(&x, &xd, rail);
        let mut a = [0.0; 9];
        let lam = self.constrained(&f, &mut a);
        (a, lam)
    }

    fn evaluate(&self, y: &[f64], rail: &RailState) -> Evaluation {
        let mut x = [0.0; 9];
        let mut xd = [0.0; 9];
        x.copy_from_slice(&y[..9]);
        xd.copy_from_slice(&y[9..18]);
        let (f, el, kinks, n_kinks) = self.compiled_forces::<true>(&x, &xd, rail);
        let mut a = [0.0; 9];
        let lam = self.constrained(&f, &mut a);
        Evaluation {
            a,
            lam,
            el,
            kinks,
            n_kinks,
        }
    }
}

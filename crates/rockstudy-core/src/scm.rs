//! The single configuration model (ch. 5, Table 5.1, eqs. 5.1–5.5).
//!
//! Nine degrees of freedom x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t, Z_w, Y_w, θ_w]: car body,
//! bolster, and wheelset with side frames. The configurations of the MCM appear through
//! bilinear contact springs that act only in compression (centre plate edges K_p, side
//! bearings K_b with clearance ε, wheel–rail vertical K_r, wheel–rail lateral K_rL, gib
//! stop K_G beyond the gib clearance). Forces are derived from the energy expressions
//! (eqs. 5.1–5.5), not from the printed accelerations of §5.3.1 (see docs/MODEL.md).

use crate::config::{classify, Contact, LateralLevel};
use crate::integrate::HybridSystem;
use crate::model::{friction_sign, newton, Sample, VehicleModel};
use crate::params::{ScmGib, VehicleParams};
use crate::stick_slip::{self, FrictionLaw, Phases, SolveCache, MAX_DOF, MAX_ELEMENTS};
use crate::track::{RailInput, RailState};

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

/// Sparse deflection row: δ = row·x over the nine coordinates.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    idx: [usize; 4],
    coef: [f64; 4],
    len: usize,
}

impl Row {
    fn new(pairs: &[(usize, f64)]) -> Self {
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

    fn from6(row: [f64; 6]) -> Self {
        let pairs: Vec<(usize, f64)> = row.iter().copied().enumerate().collect();
        Row::new(&pairs)
    }

    fn scaled(self, s: f64) -> Self {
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
    fn of(r: &Row) -> Self {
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
struct Compiled {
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
    fn of(elements: &[Element]) -> Self {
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

/// Rail input an element's deflection is measured against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    None,
    /// Right rail vertical Z_R.
    ZR,
    /// Left rail vertical Z_L.
    ZL,
    /// Right rail lateral Y_R.
    YR,
    /// Left rail lateral Y_L.
    YL,
}

impl Channel {
    #[inline]
    fn of(self, rail: &RailState) -> (f64, f64) {
        match self {
            Channel::None => (0.0, 0.0),
            Channel::ZR => (rail.z_r, rail.dz_r),
            Channel::ZL => (rail.z_l, rail.dz_l),
            Channel::YR => (rail.y_r, rail.dy_r),
            Channel::YL => (rail.y_l, rail.dy_l),
        }
    }
}

/// Force law of an element along its row (positive force pushes δ up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Law {
    /// F = −k δ.
    Linear { k: f64 },
    /// F = −c δ̇.
    Viscous { c: f64 },
    /// Coulomb friction F = −F₀ sgn δ̇, regularized as −F₀ sat(δ̇ / width).
    Friction { f: f64 },
    /// Contact acting in compression only: F = −k (δ + clearance) when δ + clearance < 0.
    Compression { k: f64, clearance: f64 },
    /// Symmetric stop beyond a clearance: F = −k (|δ| − clearance) sgn δ when |δ| > clearance.
    Gap { k: f64, clearance: f64 },
}

/// Where an element's force is reported in [`Elements`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    None,
    /// L1..L5 by index.
    L(usize),
    WheelRight,
    WheelLeft,
    /// The lateral suspension deflection (reported as δ, not a force).
    LateralDeflection,
}

/// One force element of the SCM (Table 5.1 / 7.1, eqs. 5.3–5.5): δ = row·x − sign·input.
#[derive(Debug, Clone, Copy)]
pub struct Element {
    pub name: &'static str,
    pub row: Row,
    pub input: Channel,
    pub input_sign: f64,
    pub law: Law,
    pub slot: Slot,
}

impl Element {
    /// Deflection and its rate.
    #[inline]
    pub fn deflection(&self, x: &[f64], xd: &[f64], rail: &RailState) -> (f64, f64) {
        let (u, du) = self.input.of(rail);
        (
            self.row.dot(x) - self.input_sign * u,
            self.row.dot(xd) - self.input_sign * du,
        )
    }

    /// Force along the row for deflection δ and rate v.
    #[inline]
    pub fn force(&self, d: f64, v: f64, width: f64) -> f64 {
        match self.law {
            Law::Linear { k } => -k * d,
            Law::Viscous { c } => -c * v,
            Law::Friction { f } => -f * friction_sign(v, width),
            Law::Compression { k, clearance } => {
                let u = d + clearance;
                if u < 0.0 {
                    -k * u
                } else {
                    0.0
                }
            }
            Law::Gap { k, clearance } => {
                let over = d.abs() - clearance;
                if over > 0.0 {
                    -k * over * d.signum()
                } else {
                    0.0
                }
            }
        }
    }

    /// Elastic energy stored at deflection δ.
    pub fn energy(&self, d: f64) -> f64 {
        match self.law {
            Law::Linear { k } => 0.5 * k * d * d,
            Law::Compression { k, clearance } => {
                let u = (d + clearance).min(0.0);
                0.5 * k * u * u
            }
            Law::Gap { k, clearance } => {
                let over = (d.abs() - clearance).max(0.0);
                0.5 * k * over * over
            }
            Law::Viscous { .. } | Law::Friction { .. } => 0.0,
        }
    }
}

/// Element forces at one instant (for outputs and energy checks).
#[derive(Debug, Clone, Copy, Default)]
pub struct Elements {
    /// Contact forces L1–L4 (compression positive) and lateral centre plate force L5.
    pub l: [f64; 5],
    /// Wheel loads (compression positive).
    pub r_r: f64,
    pub r_l: f64,
    /// Lateral suspension deflection.
    pub delta_h: f64,
}

/// The SCM's elements for a parameter set (zero-coefficient dampers and frictions omitted).
pub fn elements_of(p: &VehicleParams) -> Vec<Element> {
    let f = p.f;
    let el = |name, row, law, slot| Element {
        name,
        row,
        input: Channel::None,
        input_sign: 0.0,
        law,
        slot,
    };
    let mut v = Vec::new();
    for (k, c) in Contact::ALL.iter().enumerate() {
        let (row, clearance) = c.gap_row(p);
        let (name, stiff) = match c {
            Contact::CentrePlateRight => ("centre_plate_right", p.k_p),
            Contact::CentrePlateLeft => ("centre_plate_left", p.k_p),
            Contact::SideBearingRight => ("side_bearing_right", p.k_b),
            Contact::SideBearingLeft => ("side_bearing_left", p.k_b),
        };
        // Table 5.1 springs 1–4.
        v.push(el(
            name,
            Row::from6(row),
            Law::Compression {
                k: stiff,
                clearance,
            },
            Slot::L(k),
        ));
    }
    // Spring 5: lateral centre plate.
    v.push(el(
        "centre_plate_lateral",
        Row::from6(LateralLevel::CentrePlate.row(p)),
        Law::Linear { k: p.k_pl },
        Slot::L(4),
    ));
    // eq. 5.3: spring groups between bolster and side frames (on the wheelset), C_t, F_t (s1, s2).
    let spring_r = Row::new(&[(ZT, 1.0), (THT, f), (ZW, -1.0), (THW, -f)]);
    let spring_l = Row::new(&[(ZT, 1.0), (THT, -f), (ZW, -1.0), (THW, f)]);
    for (name, row) in [("spring_right", spring_r), ("spring_left", spring_l)] {
        v.push(el(name, row, Law::Linear { k: p.k }, Slot::None));
        v.push(el(name, row, Law::Viscous { c: p.c_t }, Slot::None));
        v.push(el(name, row, Law::Friction { f: p.f_t }, Slot::None));
    }
    // Lateral suspension K_h and its friction s4; the gib stop (spring 6) either between car
    // body and bolster at the b2/C2 level (Table 5.1, eq. 7.24) or on this deflection (App. II).
    let lateral = Row::new(&[(YT, 1.0), (THT, -p.h), (YW, -1.0), (THW, p.r2)]);
    v.push(el(
        "lateral_suspension",
        lateral,
        Law::Linear { k: p.k_h },
        Slot::None,
    ));
    let gib_row = match p.scm_gib {
        ScmGib::CarBolster => Row::from6(LateralLevel::SideBearing.row(p)),
        ScmGib::Suspension => lateral,
    };
    v.push(el(
        "gib_stop",
        gib_row,
        Law::Gap {
            k: p.k_g,
            clearance: p.gib_clearance,
        },
        Slot::LateralDeflection,
    ));
    v.push(el(
        "lateral_suspension",
        lateral,
        Law::Friction { f: p.f_t },
        Slot::None,
    ));
    // eq. 5.4: stabilizer dampers car body to side frame; F_c on their relative roll (s3).
    v.push(el(
        "stabilizer_right",
        Row::new(&[(ZC, 1.0), (THC, f), (ZW, -1.0), (THW, -f)]),
        Law::Viscous { c: p.c_c },
        Slot::None,
    ));
    v.push(el(
        "stabilizer_left",
        Row::new(&[(ZC, 1.0), (THC, -f), (ZW, -1.0), (THW, f)]),
        Law::Viscous { c: p.c_c },
        Slot::None,
    ));
    v.push(el(
        "stabilizer_friction",
        Row::new(&[(THC, 2.0 * f), (THW, -2.0 * f)]),
        Law::Friction { f: p.f_c },
        Slot::None,
    ));
    // Springs 7, 8: wheel–rail vertical, compression only (wheel lift).
    let mut w = el(
        "wheel_right",
        Row::new(&[(ZW, 1.0), (THW, p.w_b)]),
        Law::Compression {
            k: p.k_r,
            clearance: 0.0,
        },
        Slot::WheelRight,
    );
    w.input = Channel::ZR;
    w.input_sign = 1.0;
    v.push(w);
    let mut w = el(
        "wheel_left",
        Row::new(&[(ZW, 1.0), (THW, -p.w_b)]),
        Law::Compression {
            k: p.k_r,
            clearance: 0.0,
        },
        Slot::WheelLeft,
    );
    w.input = Channel::ZL;
    w.input_sign = 1.0;
    v.push(w);
    // Springs 9, 10: each rail resists the flange (r1 below the axle) moving onto it.
    let flange = Row::new(&[(YW, 1.0), (THW, p.r1)]);
    let rail_law = Law::Compression {
        k: p.k_rl,
        clearance: p.flangeway_clearance,
    };
    let mut r = el(
        "rail_lateral_right",
        flange.scaled(-1.0),
        rail_law,
        Slot::None,
    );
    r.input = Channel::YR;
    r.input_sign = -1.0;
    v.push(r);
    let mut r = el("rail_lateral_left", flange, rail_law, Slot::None);
    r.input = Channel::YL;
    r.input_sign = 1.0;
    v.push(r);
    v.retain(|e| match e.law {
        Law::Viscous { c } => c != 0.0,
        Law::Friction { f } => f != 0.0,
        _ => true,
    });
    v
}

/// A friction element handled by the stick–slip layer (exact Coulomb law).
#[derive(Debug, Clone, Copy)]
struct FrictionRow {
    row: Row,
    f0: f64,
}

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

/// Everything known at one (t, y) with the model's current phases.
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    a: [f64; 9],
    lam: [f64; MAX_ELEMENTS],
    el: Elements,
    /// Kink values of the bilinear springs (compression contacts, then stops).
    kinks: [f64; 12],
    n_kinks: usize,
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

    /// Static equilibrium coordinates on level track, friction carrying nothing (Newton
    /// from every contact compressed).
    fn level_equilibrium(&self) -> [f64; 9] {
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

    /// The model seen with friction phases `phases`.
    fn view_with(&self, phases: Phases) -> ScmView<'_> {
        ScmView { scm: self, phases }
    }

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

    /// Generalized forces (all but inertia and stuck friction) and element forces at state
    /// y = [x, ẋ].
    #[inline]
    fn forces(&self, y: &[f64], rail: &RailState) -> ([f64; 9], Elements) {
        self.view_with(self.phases).forces(y, rail)
    }

    /// The full evaluation at (t, y) with the current phases, cached.
    fn evaluation(&self, t: f64, y: &[f64]) -> Evaluation {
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

    fn clear_cache(&self) {
        *self.last.borrow_mut() = None;
    }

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

    /// Linear mass and stiffness about static equilibrium (contacts as they are there,
    /// friction off), for modal checks.
    pub fn linear_mk(&self) -> (nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>) {
        let (_, k) = self.stiffness_at(&self.x_static, &RailState::default());
        let m = nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&self.mass));
        (m, k)
    }

    /// Generalized forces (all but inertia) at state y = [x, ẋ] for a given rail state, for
    /// analysis (e.g. linearization by finite differences).
    pub fn generalized_forces(&self, y: &[f64], rail: &RailState) -> [f64; 9] {
        self.forces(y, rail).0
    }

    /// Element forces at (t, y).
    pub fn elements(&self, t: f64, y: &[f64]) -> Elements {
        self.forces(y, &self.input.at(t)).1
    }
}

/// The model with a given set of friction phases (to test a phase assignment).
struct ScmView<'a> {
    scm: &'a Scm,
    phases: Phases,
}

impl ScmView<'_> {
    /// Generalized forces (all but inertia and stuck friction) and the element outputs, by
    /// the generic element list (analysis paths).
    fn forces(&self, y: &[f64], rail: &RailState) -> ([f64; 9], Elements) {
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
    fn accelerations(&self, y: &[f64], rail: &RailState) -> ([f64; 9], [f64; MAX_ELEMENTS]) {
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

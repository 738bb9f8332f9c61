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

use nalgebra::DMatrix;

use crate::config::{configuration_of, Contact, CONFIGURATIONS};
use crate::error::StudyError;
use crate::integrate::HybridSystem;
use crate::model::{friction_sign, newton, Sample, VehicleModel};
use crate::params::VehicleParams;
use crate::stick_slip::{self, FrictionLaw, Phases, SolveCache, MAX_DOF, MAX_ELEMENTS};
use crate::track::{RailInput, RailState};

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

/// Reduced matrices of one configuration.
#[derive(Debug, Clone)]
struct ConfigData {
    /// Independent coordinates.
    n: usize,
    /// Constraint map x = T q + x0 (6 × n, row-major).
    t: [[f64; 4]; 6],
    x0: [f64; 6],
    /// q̈ = P f with P = (TᵀMT)⁻¹Tᵀ (n × 6).
    p: [[f64; 6]; 4],
    /// State projection q = Π (x − x0), Π = (TᵀMT)⁻¹TᵀM (n × 6).
    proj: [[f64; 6]; 4],
    /// Multipliers λ = W (Mẍ − f), W = (AAᵀ)⁻¹A (rows: vertical contacts, then lateral).
    w: [[f64; 6]; 3],
    m: usize,
    /// Reduced mass and stiffness (TᵀMT, TᵀKT of the linear part) for analysis.
    mass: DMatrix<f64>,
    /// Stuck-friction solves in this configuration's coordinates.
    solves: SolveCache,
    /// Per stuck set, q̈ = P' f + R b folded into one map (built on first use).
    lean: Vec<std::cell::OnceCell<Lean>>,
}

/// The constrained accelerations of one stuck set as one linear map of the generalized
/// forces f and the rail accelerations b of the stuck elements: q̈ = P' f + R b, with
/// P' = (I − R J) P (the right-hand side's hot path).
#[derive(Debug, Clone)]
struct Lean {
    pp: [[f64; 6]; NQ],
    rb: [[f64; MAX_ELEMENTS]; NQ],
    /// The stuck multipliers λ = Λf f + Λb b (per element index; 0 for elements not stuck).
    lf: [[f64; 6]; MAX_ELEMENTS],
    lb: [[f64; MAX_ELEMENTS]; MAX_ELEMENTS],
}

impl Lean {
    /// q̈ and λ for forces `f` and rail accelerations `b`.
    #[inline(always)]
    fn apply(&self, f: &[f64; 6], b: &[f64; MAX_ELEMENTS]) -> ([f64; NQ], [f64; MAX_ELEMENTS]) {
        let mut qdd = [0.0; NQ];
        for i in 0..NQ {
            let (pp, rb) = (&self.pp[i], &self.rb[i]);
            qdd[i] = pp[0] * f[0]
                + pp[1] * f[1]
                + pp[2] * f[2]
                + pp[3] * f[3]
                + pp[4] * f[4]
                + pp[5] * f[5]
                + rb[0] * b[0]
                + rb[1] * b[1]
                + rb[2] * b[2]
                + rb[3] * b[3];
        }
        let mut lam = [0.0; MAX_ELEMENTS];
        for k in 0..MAX_ELEMENTS {
            let (lf, lb) = (&self.lf[k], &self.lb[k]);
            lam[k] = lf[0] * f[0]
                + lf[1] * f[1]
                + lf[2] * f[2]
                + lf[3] * f[3]
                + lf[4] * f[4]
                + lf[5] * f[5]
                + lb[0] * b[0]
                + lb[1] * b[1]
                + lb[2] * b[2]
                + lb[3] * b[3];
        }
        (qdd, lam)
    }
}

impl ConfigData {
    fn build(p: &VehicleParams, index: usize) -> Result<Self, StudyError> {
        let cfg = &CONFIGURATIONS[index];
        let rows = cfg.constraint_rows(p);
        let m = rows.len();
        let n = 6 - m;
        let a = DMatrix::from_fn(m, 6, |i, j| rows[i].0[j]);
        let g0 = nalgebra::DVector::from_fn(m, |i, _| rows[i].1);
        // Independent coordinates: the car body's, plus the bolster roll when n = 4.
        let ind: Vec<usize> = if n == 3 {
            vec![0, 1, 2]
        } else {
            vec![0, 1, 2, 5]
        };
        let dep: Vec<usize> = (0..6).filter(|j| !ind.contains(j)).collect();
        let a_i = DMatrix::from_fn(m, n, |i, j| a[(i, ind[j])]);
        let a_d = DMatrix::from_fn(m, m, |i, j| a[(i, dep[j])]);
        let singular = |what: &str| {
            StudyError::Numerical(format!(
                "configuration {}: {what} is singular for this vehicle (check d, e, b1, b2, c1, c2 \
                 and the masses)",
                cfg.label
            ))
        };
        let a_d_inv = a_d
            .try_inverse()
            .ok_or_else(|| singular("the constraint matrix"))?;
        let t_d = -&a_d_inv * &a_i;
        let x0_d = -&a_d_inv * &g0;
        let mut t = DMatrix::<f64>::zeros(6, n);
        let mut x0 = [0.0; 6];
        for (k, &j) in ind.iter().enumerate() {
            t[(j, k)] = 1.0;
        }
        for (k, &j) in dep.iter().enumerate() {
            for c in 0..n {
                t[(j, c)] = t_d[(k, c)];
            }
            x0[j] = x0_d[k];
        }
        let mdiag = mass_diag(p);
        let mm = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&mdiag));
        let mass = t.transpose() * &mm * &t;
        let mass_inv = mass
            .clone()
            .try_inverse()
            .ok_or_else(|| singular("the reduced mass matrix"))?;
        let pm = &mass_inv * t.transpose();
        let proj = &pm * &mm;
        let aat_inv = (&a * a.transpose())
            .try_inverse()
            .ok_or_else(|| singular("the contact force matrix"))?;
        let w = aat_inv * &a;
        // Friction rows in q: J = a T.
        let rows = friction_rows(p)
            .iter()
            .map(|(a_x, _, _)| {
                let mut r = [0.0; MAX_DOF];
                for c in 0..n {
                    r[c] = (0..6).map(|j| a_x[j] * t[(j, c)]).sum();
                }
                r
            })
            .collect();
        let solves = SolveCache::new(rows, mass_inv.clone());
        let mut out = ConfigData {
            n,
            t: [[0.0; 4]; 6],
            x0,
            p: [[0.0; 6]; 4],
            proj: [[0.0; 6]; 4],
            w: [[0.0; 6]; 3],
            m,
            mass,
            solves,
            lean: (0..1 << MAX_ELEMENTS)
                .map(|_| std::cell::OnceCell::new())
                .collect(),
        };
        for i in 0..6 {
            for j in 0..n {
                out.t[i][j] = t[(i, j)];
            }
        }
        for i in 0..n {
            for j in 0..6 {
                out.p[i][j] = pm[(i, j)];
                out.proj[i][j] = proj[(i, j)];
            }
        }
        for i in 0..m {
            for j in 0..6 {
                out.w[i][j] = w[(i, j)];
            }
        }
        Ok(out)
    }

    /// Full coordinates and velocities from the reduced state y = [q, q̇] (padded to NQ).
    #[inline(always)]
    fn expand(&self, y: &[f64]) -> ([f64; 6], [f64; 6]) {
        let Some((q, qd)) = y
            .first_chunk::<NQ>()
            .zip(y.get(NQ..).and_then(|r| r.first_chunk::<NQ>()))
        else {
            return (self.x0, [0.0; 6]);
        };
        let mut x = self.x0;
        let mut xd = [0.0; 6];
        for i in 0..6 {
            let row = &self.t[i];
            x[i] += row[0] * q[0] + row[1] * q[1] + row[2] * q[2] + row[3] * q[3];
            xd[i] = row[0] * qd[0] + row[1] * qd[1] + row[2] * qd[2] + row[3] * qd[3];
        }
        (x, xd)
    }

    /// The folded map of stuck set `mask` (by constraining the columns of P and unit
    /// rail accelerations).
    fn lean(&self, mask: u8) -> &Lean {
        self.lean[mask as usize].get_or_init(|| {
            let solve = self.solves.get(mask);
            let mut l = Lean {
                pp: [[0.0; 6]; NQ],
                rb: [[0.0; MAX_ELEMENTS]; NQ],
                lf: [[0.0; 6]; MAX_ELEMENTS],
                lb: [[0.0; MAX_ELEMENTS]; MAX_ELEMENTS],
            };
            for j in 0..6 {
                let mut a = [0.0; NQ];
                for i in 0..self.n {
                    a[i] = self.p[i][j];
                }
                let lam = solve.constrain(&mut a[..self.n], &[0.0; MAX_ELEMENTS]);
                for i in 0..self.n {
                    l.pp[i][j] = a[i];
                }
                for k in 0..MAX_ELEMENTS {
                    l.lf[k][j] = lam[k];
                }
            }
            for e in 0..MAX_ELEMENTS {
                let mut b = [0.0; MAX_ELEMENTS];
                b[e] = 1.0;
                let mut a = [0.0; NQ];
                let lam = solve.constrain(&mut a[..self.n], &b);
                for i in 0..self.n {
                    l.rb[i][e] = a[i];
                }
                for k in 0..MAX_ELEMENTS {
                    l.lb[k][e] = lam[k];
                }
            }
            l
        })
    }

    /// Reduced state from full coordinates (M-weighted projection).
    fn reduce(&self, x: &[f64; 6], xd: &[f64; 6]) -> Vec<f64> {
        let mut y = vec![0.0; 2 * NQ];
        for i in 0..self.n {
            for j in 0..6 {
                y[i] += self.proj[i][j] * (x[j] - self.x0[j]);
                y[NQ + i] += self.proj[i][j] * xd[j];
            }
        }
        y
    }
}

fn mass_diag(p: &VehicleParams) -> [f64; 6] {
    [p.m_c, p.m_c, p.i_c, p.m_t, p.m_t, p.i_t]
}

/// Rail term of a friction element's relative velocity v = a·ẋ − w.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RailTerm {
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
    fn rate(self, r: &Rails) -> f64 {
        match self {
            RailTerm::Right => r.dz_r,
            RailTerm::Left => r.dz_l,
            RailTerm::Alignment => r.dya,
            RailTerm::Roll => r.dz_r - r.dz_l,
        }
    }

    #[inline]
    fn accel(self, r: &Rails) -> f64 {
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
fn friction_rows(p: &VehicleParams) -> Vec<([f64; 6], RailTerm, f64)> {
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
struct Rails {
    z_r: f64,
    dz_r: f64,
    ddz_r: f64,
    z_l: f64,
    dz_l: f64,
    ddz_l: f64,
    ya: f64,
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

    fn at_rest(s: &RailState) -> Self {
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
struct Aux {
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
    fn with_multipliers(mut self, lam: &[f64; MAX_ELEMENTS]) -> Self {
        self.p_r += lam[0];
        self.p_l += lam[1];
        self.p_h += lam[2];
        self.fc -= lam[3];
        self
    }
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

    /// The rails at `t` as a car with wheels `lift` sees them.
    #[inline]
    fn rails(&self, t: f64, lift: [bool; 2]) -> Rails {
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

    fn coulomb(&self) -> bool {
        self.law == FrictionLaw::Coulomb
    }

    /// Reduced mass matrix TᵀMT of configuration `index`.
    pub fn reduced_mass(&self, index: usize) -> DMatrix<f64> {
        self.cfg[index].mass.clone()
    }

    /// Reduced stiffness of configuration `index` about static equilibrium (contacts held,
    /// friction off), by differentiating the reduced forces.
    pub fn reduced_stiffness(&self, index: usize) -> DMatrix<f64> {
        let q0 = self.static_q(index, &Rails::default());
        self.reduced_stiffness_at(index, &q0, &Rails::default())
    }

    fn reduced_stiffness_at(&self, index: usize, q0: &[f64], rails: &Rails) -> DMatrix<f64> {
        let c = &self.cfg[index];
        let n = c.n;
        let f0 = self.reduced_static_forces(index, q0, rails);
        DMatrix::from_fn(n, n, |i, j| {
            let h = 1e-6;
            let mut q = q0.to_vec();
            q[j] += h;
            -(self.reduced_static_forces(index, &q, rails)[i] - f0[i]) / h
        })
    }

    /// Reduced generalized forces Tᵀf at rest (velocities zero, friction carrying nothing).
    fn reduced_static_forces(&self, index: usize, q: &[f64], rails: &Rails) -> Vec<f64> {
        let c = &self.cfg[index];
        let y = padded(q);
        let (x, _) = c.expand(&y);
        let (f, _) = self.forces_with(&x, &[0.0; 6], rails, &Phases::all_stuck(self.phases.n));
        (0..c.n)
            .map(|i| (0..6).map(|j| c.t[j][i] * f[j]).sum())
            .collect()
    }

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
    fn friction_rates(&self, xd: &[f64; 6], rails: &Rails) -> [f64; MAX_ELEMENTS] {
        let mut v = [0.0; MAX_ELEMENTS];
        for (k, (a, term, _)) in self.friction.iter().enumerate() {
            v[k] = a.iter().zip(xd).map(|(a, b)| a * b).sum::<f64>() - term.rate(rails);
        }
        v
    }

    /// Generalized forces (all but inertia and stuck friction) on
    /// x = [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t] with the friction phases `phases`.
    #[inline(always)]
    fn forces_with(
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
    fn wheel_loads(&self, a: &Aux) -> (f64, f64) {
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
    fn dynamics_with(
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
    fn multipliers_from(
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
    fn gap_rate(&self, contact: Contact, xd: &[f64; 6]) -> f64 {
        let (row, _) = contact.gap_row(&self.p);
        row.iter().zip(xd).map(|(a, b)| a * b).sum::<f64>()
    }

    fn gap(&self, contact: Contact, x: &[f64; 6]) -> f64 {
        let (row, g0) = contact.gap_row(&self.p);
        row.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() + g0
    }

    /// Static equilibrium in configuration `index` on rails at rest in position `rails`.
    fn static_q(&self, index: usize, rails: &Rails) -> Vec<f64> {
        let n = self.cfg[index].n;
        newton(
            &vec![0.0; n],
            |q| {
                self.reduced_static_forces(index, q, rails)
                    .iter()
                    .map(|v| v / 1e4)
                    .collect()
            },
            1e-12,
            20,
        )
    }

    /// The state consistent with the track at `t` in the current configuration: static
    /// equilibrium on the rails as they are at `t`, moving with them (q̇ from the
    /// equilibrium's sensitivity to the rails: K_q q̇ = ∂(Tᵀf)/∂u · u̇).
    pub fn track_equilibrium(&self, t: f64) -> Vec<f64> {
        let s = self.input.at(t);
        let rails = Rails::at_rest(&s);
        let q = self.static_q(self.mode, &rails);
        let eps = 1e-6;
        let mut moved = rails;
        moved.z_r += eps * s.dz_r;
        moved.z_l += eps * s.dz_l;
        moved.ya += eps * s.y().1;
        let f0 = self.reduced_static_forces(self.mode, &q, &rails);
        let f1 = self.reduced_static_forces(self.mode, &q, &moved);
        let k = self.reduced_stiffness_at(self.mode, &q, &rails);
        let n = q.len();
        let rhs = nalgebra::DVector::from_iterator(n, (0..n).map(|i| (f1[i] - f0[i]) / eps));
        let mut y = padded(&q);
        if let Some(qd) = k.lu().solve(&rhs) {
            for i in 0..n {
                y[NQ + i] = qd[i];
            }
        }
        y
    }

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

/// What one evaluation of the dynamics gives.
struct Dynamics {
    x: [f64; 6],
    xd: [f64; 6],
    /// Generalized forces including the stuck friction multipliers.
    f: [f64; 6],
    /// Stuck friction multipliers.
    lam: [f64; MAX_ELEMENTS],
    /// Suspension forces (without the multipliers).
    aux: Aux,
    /// The rail input the dynamics saw.
    rails: Rails,
}

/// Everything the step-end bookkeeping needs, from one evaluation at (t, y).
#[derive(Debug, Clone, Copy)]
struct Evaluation {
    x: [f64; 6],
    xd: [f64; 6],
    /// Contact multipliers (vertical contacts, then lateral).
    lam: [f64; 3],
    /// Stuck friction multipliers.
    lam_fr: [f64; MAX_ELEMENTS],
    /// Friction relative velocities (rails as the dynamics see them).
    v: [f64; MAX_ELEMENTS],
    /// Constrained accelerations.
    qdd: [f64; 4],
    /// Wheel loads with the actual rail input (negative: the wheel would lift).
    r_r: f64,
    r_l: f64,
    delta_h: f64,
    sample: Sample,
}

impl Mcm {
    fn clear_cache(&self) {
        *self.last.borrow_mut() = None;
    }

    /// `read` of the cached evaluation when it is of this very state.
    #[inline]
    fn with_cached<R>(&self, t: f64, y: &[f64], read: impl FnOnce(&Evaluation) -> R) -> Option<R> {
        match &*self.last.borrow() {
            Some((tc, yc, ev)) if *tc == t && yc[..] == y[..2 * NQ] => Some(read(ev)),
            _ => None,
        }
    }

    /// Evaluate (t, y) into the cache unless it holds this very state.
    fn ensure_evaluated(&self, t: f64, y: &[f64]) {
        if self.with_cached(t, y, |_| ()).is_none() {
            let ev = self.evaluate(t, y);
            if let Some(yc) = y.first_chunk::<{ 2 * NQ }>() {
                *self.last.borrow_mut() = Some((t, *yc, ev));
            }
        }
    }

    /// The evaluation at (t, y), from the cache when it is this very state.
    fn evaluation(&self, t: f64, y: &[f64]) -> Evaluation {
        self.ensure_evaluated(t, y);
        match self.with_cached(t, y, |ev| *ev) {
            Some(ev) => ev,
            None => self.evaluate(t, y),
        }
    }

    fn evaluate(&self, t: f64, y: &[f64]) -> Evaluation {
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

impl Mcm {
    fn static_z_c(&self) -> f64 {
        -(self.p.m_c + self.p.m_t) * self.p.g / (2.0 * self.p.k)
    }
}

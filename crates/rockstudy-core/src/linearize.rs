//! Statistical (equivalent) linearization of the SCM under filtered white-noise track input
//! (ch. 7): the nonlinear elements are replaced by Gaussian-equivalent stiffness η and
//! damping γ, the 27-state system (18 vehicle + 9 shaping filter, eq. 7.49) is solved for its
//! stationary covariance by a Lyapunov equation (eq. 7.56), and the mean response
//! (App. VII) is solved with the expected element forces. The two are iterated to a fixed
//! point (Fig. 7.1).
//!
//! For an element force F(δ) with δ ~ N(μ, σ²) the equivalent stiffness is
//! η = −E[F′(δ)] = −E[F(δ)(δ − μ)]/σ² (Gaussian integration by parts), which for the
//! seed's zero-mean case reduces to eqs. 7.39–7.40; here the static preload of the contacts
//! is kept in μ. Coulomb friction F₀ sgn(v), v ~ N(0, σ_v²), gives γ = √(2/π) F₀/σ_v (eq. 7.32).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::Validator;
use crate::lyapunov::{solve_continuous_lyapunov, LyapunovError, ResponsePsd};
use crate::params::VehicleParams;
use crate::scm::{elements_of, Channel, Element, Law};
use crate::track_psd::TrackPsd;

/// Standard normal CDF Φ.
pub fn phi_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// Standard normal density φ.
pub fn phi_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Gaussian expectation of an element's force and its equivalent coefficient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equivalent {
    /// E[F(δ)] (0 for rate laws, whose rates have zero mean).
    pub mean_force: f64,
    /// η (displacement laws) or γ (rate laws), ≥ 0.
    pub coefficient: f64,
    /// Probability that the element acts (contact closed / stop engaged); 1 for linear laws.
    pub p_active: f64,
}

/// Equivalent linearization of one law for δ ~ N(μ, σ²) (displacement laws) or
/// δ̇ ~ N(0, σ_v²) (rate laws). Friction is the time-domain model's F₀ sat(v/w); `width`
/// w = 0 is pure Coulomb (the seed's eq. 7.32).
pub fn equivalent(law: Law, mu: f64, sigma: f64, sigma_v: f64, width: f64) -> Equivalent {
    let s = sigma.max(1e-15);
    match law {
        Law::Linear { k } => Equivalent {
            mean_force: -k * mu,
            coefficient: k,
            p_active: 1.0,
        },
        Law::Viscous { c } => Equivalent {
            mean_force: 0.0,
            coefficient: c,
            p_active: 1.0,
        },
        Law::Friction { f } => {
            let sv = sigma_v.max(1e-12);
            // γ = E[F₀ sat(v/w) v]/σ_v² = F₀[(2Φ(a) − 1 − 2aφ(a))/w + 2φ(a)/σ_v], a = w/σ_v;
            // → √(2/π) F₀/σ_v as w → 0 (eq. 7.32) and → F₀/w when the element sticks.
            let coefficient = if width <= 0.0 {
                (2.0 / std::f64::consts::PI).sqrt() * f / sv
            } else {
                let a = width / sv;
                f * ((2.0 * phi_cdf(a) - 1.0 - 2.0 * a * phi_pdf(a)) / width
                    + 2.0 * phi_pdf(a) / sv)
            };
            Equivalent {
                mean_force: 0.0,
                coefficient,
                p_active: 1.0,
            }
        }
        Law::Compression { k, clearance } => {
            // F = −k min(u, 0), u = δ + clearance ~ N(m, σ²).
            let m = mu + clearance;
            let a = -m / s;
            let e_min = m * phi_cdf(a) - s * phi_pdf(a);
            Equivalent {
                mean_force: -k * e_min,
                coefficient: k * phi_cdf(a),
                p_active: phi_cdf(a),
            }
        }
        Law::Gap { k, clearance } => {
            // F = −k (|δ| − c)₊ sgn δ.
            let up = (mu - clearance) / s;
            let dn = (-mu - clearance) / s;
            let e_up = (mu - clearance) * phi_cdf(up) + s * phi_pdf(up);
            let e_dn = (-mu - clearance) * phi_cdf(dn) + s * phi_pdf(dn);
            let p = phi_cdf(up) + phi_cdf(dn);
            Equivalent {
                mean_force: -k * (e_up - e_dn),
                coefficient: k * p,
                p_active: p,
            }
        }
    }
}

/// Iteration settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinearizeOptions {
    /// Converged when every element's σ agrees with the σ its equivalent system implies
    /// to this fraction (plus 1e-3 of the largest σ of its kind).
    pub tolerance: f64,
    /// Budget of evaluations of the fixed-point map (each a mean solve and a Lyapunov solve).
    pub max_iterations: usize,
    /// Relaxation β of the σ update (1 = none): the first and largest one; the adaptive
    /// iteration halves it on growth or an unusable iterate and doubles it back.
    pub relaxation: f64,
    /// Adapt β (default); `false` keeps it fixed and stops at the first unusable iterate.
    pub adaptive: bool,
    /// Anderson acceleration depth (previous iterates used); 0 = plain relaxed iteration.
    pub anderson_depth: usize,
    /// Width of the friction regularization [in/s], as in the time-domain solver (so the
    /// Monte Carlo check compares like with like); 0 = pure Coulomb, eq. 7.32.
    pub friction_width_in_s: f64,
}

impl Default for LinearizeOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-7,
            max_iterations: 300,
            relaxation: 1.0,
            adaptive: true,
            anderson_depth: 5,
            friction_width_in_s: 0.05,
        }
    }
}

impl LinearizeOptions {
    pub fn validate(&self, v: &mut Validator) {
        v.range("tolerance", self.tolerance, 1e-12, 0.1);
        if !(1..=10_000).contains(&self.max_iterations) {
            v.error(
                "max_iterations",
                format!("must be between 1 and 10000, got {}", self.max_iterations),
            );
        }
        v.range("relaxation", self.relaxation, 0.01, 1.0);
        if self.anderson_depth > 20 {
            v.error(
                "anderson_depth",
                format!("must be between 0 and 20, got {}", self.anderson_depth),
            );
        }
        v.range("friction_width_in_s", self.friction_width_in_s, 0.0, 10.0);
    }
}

/// Why the stochastic solution failed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum StochasticError {
    #[error("the equivalent linear system is unstable (max Re λ = {0:e}); no stationary response")]
    Unstable(f64),
    #[error("Lyapunov solve failed: {0}")]
    Lyapunov(String),
    #[error("track PSD: {0}")]
    Track(String),
    #[error("{0}")]
    Mean(String),
}

impl From<LyapunovError> for StochasticError {
    fn from(e: LyapunovError) -> Self {
        match e {
            LyapunovError::Unstable { max_real_part } => StochasticError::Unstable(max_real_part),
            other => StochasticError::Lyapunov(format!("{other:?}")),
        }
    }
}

/// Statistics of one element at the solution.
#[derive(Debug, Clone, Serialize)]
pub struct ElementStats {
    pub name: &'static str,
    pub law: &'static str,
    /// Mean deflection μ [in] (displacement laws).
    pub mean: f64,
    /// Standard deviation of the deflection [in] or of its rate [in/s] (rate laws).
    pub sigma: f64,
    /// Equivalent η [lbf/in] or γ [lbf·s/in].
    pub coefficient: f64,
    /// Probability the element acts.
    pub p_active: f64,
}

/// The converged equivalent linear system and its stationary response.
#[derive(Debug, Clone)]
pub struct Solution {
    /// A0 (27×27) and B0 (27×3) of eq. 7.49, white-noise intensity D (3×3, eq. 3.14).
    pub a0: DMatrix<f64>,
    pub b0: DMatrix<f64>,
    pub d: DMatrix<f64>,
    /// Stationary covariance P (27×27): [x̃, x̃̇, ψ].
    pub p: DMatrix<f64>,
    /// Mean coordinates (App. VII) and the deterministic static equilibrium.
    pub mean_x: [f64; 9],
    pub static_x: [f64; 9],
    pub elements: Vec<ElementStats>,
    /// Evaluations of the fixed-point map (accepted and rejected iterates).
    pub iterations: usize,
    /// Iterates rejected (unstable, no mean, or no progress) and retried with a smaller β.
    pub rejected: usize,
    /// Starts abandoned before the one that converged (see [`solve`]).
    pub restarts: usize,
    pub converged: bool,
    /// Why the iteration stopped unconverged.
    pub reason: Option<String>,
    /// The relaxation β in use at the end.
    pub relaxation: f64,
    /// Fixed-point σ residual of the solution (max over the elements, relative).
    pub last_change: f64,
    /// ‖A0 P + P A0ᵀ + B0 D B0ᵀ‖ / ‖B0 D B0ᵀ‖ at the solution.
    pub lyapunov_residual: f64,
    /// The same residual in balanced coordinates (states scaled by √P_ii), free of the
    /// cancellation that the stiff A0 (entries up to ~1e6 s⁻²) causes in the raw form.
    pub balanced_residual: f64,
}

/// Map of an input channel onto the filter outputs u = [Z_cr, Z_v, Z_A] (eq. 3.13):
/// Z_R = Z_v + Z_cr, Z_L = Z_v − Z_cr, Y_R = Y_L = Z_A.
fn channel_row(c: Channel) -> [f64; 3] {
    match c {
        Channel::None => [0.0; 3],
        Channel::ZR => [1.0, 1.0, 0.0],
        Channel::ZL => [-1.0, 1.0, 0.0],
        Channel::YR | Channel::YL => [0.0, 0.0, 1.0],
    }
}

fn is_rate(law: Law) -> bool {
    matches!(law, Law::Viscous { .. } | Law::Friction { .. })
}

fn law_name(law: Law) -> &'static str {
    match law {
        Law::Linear { .. } => "linear",
        Law::Viscous { .. } => "viscous",
        Law::Friction { .. } => "friction",
        Law::Compression { .. } => "compression",
        Law::Gap { .. } => "gap",
    }
}

/// Output rows over the 27-state vector: deflection and rate of element `e`.
fn element_rows(
    e: &Element,
    c_f: &DMatrix<f64>,
    a_f: &DMatrix<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let a = e.row.dense();
    let cr = channel_row(e.input);
    let mut d = DVector::zeros(27);
    let mut v = DVector::zeros(27);
    for i in 0..9 {
        d[i] = a[i];
        v[9 + i] = a[i];
    }
    // −s · c_k · C_F ψ, and for the rate −s · c_k · C_F A_F ψ (C_F B_F = 0: no noise feedthrough).
    let cf_a = c_f * a_f;
    for j in 0..9 {
        let mut sd = 0.0;
        let mut sv = 0.0;
        for (ch, coef) in cr.iter().enumerate() {
            sd += coef * c_f[(ch, j)];
            sv += coef * cf_a[(ch, j)];
        }
        d[18 + j] = -e.input_sign * sd;
        v[18 + j] = -e.input_sign * sv;
    }
    (d, v)
}

/// What the iteration holds fixed: the elements, their output rows, the mass, gravity and
/// the shaping filter.
struct Setup {
    elements: Vec<Element>,
    /// Deflection and rate rows over the 27 states (eq. 7.24 with the filter outputs).
    rows: Vec<(DVector<f64>, DVector<f64>)>,
    /// Dense deflection rows over the 9 coordinates.
    dense: Vec<[f64; 9]>,
    mass: [f64; 9],
    gravity: [f64; 9],
    filter: crate::track_psd::StackedFilter,
    b0: DMatrix<f64>,
    q: DMatrix<f64>,
    width: f64,
}

/// One evaluation of the fixed-point map σ ↦ g(σ) (Fig. 7.1): the mean at σ, the
/// equivalent system, its covariance and the σ's it implies.
struct Eval {
    mean: [f64; 9],
    eqs: Vec<Equivalent>,
    a0: DMatrix<f64>,
    p: DMatrix<f64>,
    g: Vec<f64>,
}

/// Why one evaluation of the fixed-point map failed.
enum EvalFailure {
    /// The equivalent system has no stationary response (or its Lyapunov solve failed).
    System(StochasticError),
    /// The mean equation (App. VII) has no solution the Newton iteration could find.
    Mean(f64),
}

impl EvalFailure {
    fn describe(&self) -> String {
        match self {
            EvalFailure::System(e) => e.to_string(),
            EvalFailure::Mean(r) => {
                format!("the mean response (App. VII) did not converge (relative residual {r:e})")
            }
        }
    }
}

impl Setup {
    fn mu(&self, k: usize, mean: &[f64; 9]) -> f64 {
        (0..9).map(|i| self.dense[k][i] * mean[i]).sum()
    }

    /// Residual Σ a E[F] + gravity of the mean equation (App. VII) and K_eq = Σ η a aᵀ (the
    /// residual's Jacobian is −K_eq).
    fn mean_residual(&self, sigma: &[f64], mean: &[f64; 9]) -> (DVector<f64>, DMatrix<f64>) {
        let mut resid = DVector::from_row_slice(&self.gravity);
        let mut k_eq = DMatrix::<f64>::zeros(9, 9);
        for (k, e) in self.elements.iter().enumerate() {
            if is_rate(e.law) {
                continue;
            }
            let eq = equivalent(e.law, self.mu(k, mean), sigma[k], sigma[k], self.width);
            let a = &self.dense[k];
            for i in 0..9 {
                resid[i] += a[i] * eq.mean_force;
                for j in 0..9 {
                    k_eq[(i, j)] += eq.coefficient * a[i] * a[j];
                }
            }
        }
        (resid, k_eq)
    }

    /// Newton on the mean equation from `start`, with a backtracking line search on the
    /// residual norm and, where K_eq is singular, the Levenberg–Marquardt step
    /// (K_eq + λ diag)⁻¹. Returns the mean and its residual relative to the weight.
    fn mean(&self, sigma: &[f64], start: [f64; 9]) -> ([f64; 9], f64) {
        let scale = DVector::from_row_slice(&self.gravity).norm().max(1e-300);
        let mut m = start;
        let (mut r, mut k) = self.mean_residual(sigma, &m);
        let mut rn = r.norm();
        for _ in 0..60 {
            if rn <= 1e-13 * scale {
                break;
            }
            let Some(dm) = regularized_solve(&k, &r) else {
                break;
            };
            // Armijo backtracking: the Newton direction descends ‖R‖² (dR/dα = −R).
            let mut alpha = 1.0;
            let mut accepted = None;
            while alpha >= 1.0 / 1024.0 {
                let mut trial = m;
                for i in 0..9 {
                    trial[i] += alpha * dm[i];
                }
                let (rt, kt) = self.mean_residual(sigma, &trial);
                let rtn = rt.norm();
                if rtn.is_finite() && rtn <= (1.0 - 1e-4 * alpha) * rn {
                    accepted = Some((trial, rt, kt, rtn));
                    break;
                }
                alpha *= 0.5;
            }
            let Some((trial, rt, kt, rtn)) = accepted else {
                break;
            };
            m = trial;
            r = rt;
            k = kt;
            rn = rtn;
        }
        (m, rn / scale)
    }

    /// The fixed-point map at σ: mean (warm-started at `mean0`), equivalents, A0 (eq. 7.49),
    /// covariance (eq. 7.56) and the element σ's of that covariance.
    fn evaluate(&self, sigma: &[f64], mean0: [f64; 9]) -> Result<Eval, EvalFailure> {
        let (mean, mean_res) = self.mean(sigma, mean0);
        if !(mean_res <= 1e-8) {
            return Err(EvalFailure::Mean(mean_res));
        }
        let eqs: Vec<Equivalent> = self
            .elements
            .iter()
            .enumerate()
            .map(|(k, e)| equivalent(e.law, self.mu(k, &mean), sigma[k], sigma[k], self.width))
            .collect();
        // The 27-state system (eqs. 7.43–7.49).
        let mut k_eq = DMatrix::<f64>::zeros(9, 9);
        let mut c_eq = DMatrix::<f64>::zeros(9, 9);
        let mut b_u = DMatrix::<f64>::zeros(9, 3);
        for (k, e) in self.elements.iter().enumerate() {
            let a = &self.dense[k];
            let coef = eqs[k].coefficient;
            let target = if is_rate(e.law) { &mut c_eq } else { &mut k_eq };
            for i in 0..9 {
                for j in 0..9 {
                    target[(i, j)] += coef * a[i] * a[j];
                }
            }
            if !is_rate(e.law) && e.input != Channel::None {
                let cr = channel_row(e.input);
                for i in 0..9 {
                    for ch in 0..3 {
                        b_u[(i, ch)] += coef * e.input_sign * a[i] * cr[ch];
                    }
                }
            }
        }
        let mut a0 = DMatrix::<f64>::zeros(27, 27);
        let bu_cf = &b_u * &self.filter.c_f;
        for i in 0..9 {
            a0[(i, 9 + i)] = 1.0;
            for j in 0..9 {
                a0[(9 + i, j)] = -k_eq[(i, j)] / self.mass[i];
                a0[(9 + i, 9 + j)] = -c_eq[(i, j)] / self.mass[i];
                a0[(9 + i, 18 + j)] = bu_cf[(i, j)] / self.mass[i];
                a0[(18 + i, 18 + j)] = self.filter.a_f[(i, j)];
            }
        }
        // Covariance, eq. 7.56 (the solver checks the stability of A0), with one step of
        // iterative refinement: relative deflections such as the stabilizer's (car body
        // against side frame, which move almost together) cancel in aᵀPa and amplify the
        // solver's ~1e-7 residual to ~1e-5 in σ, a noise floor above the tolerance.
        let p =
            solve_continuous_lyapunov(&a0, &self.q).map_err(|e| EvalFailure::System(e.into()))?;
        let p = refine_once(&a0, p, &self.q);
        let g = (0..self.elements.len())
            .map(|k| {
                let r = if is_rate(self.elements[k].law) {
                    &self.rows[k].1
                } else {
                    &self.rows[k].0
                };
                (r.transpose() * &p * r)[(0, 0)].max(0.0).sqrt()
            })
            .collect();
        Ok(Eval {
            mean,
            eqs,
            a0,
            p,
            g,
        })
    }

    /// Fixed-point residual max_k |g_k − σ_k| / (g_k + floor), the floor being 1e-3 of the
    /// largest σ of the same kind (deflection or rate): tiny σ's of elements that hardly
    /// move carry Lyapunov round-off, not information.
    fn residual(&self, sigma: &[f64], g: &[f64]) -> f64 {
        let floor = |rate: bool| {
            let m = self
                .elements
                .iter()
                .zip(g)
                .filter(|(e, _)| is_rate(e.law) == rate)
                .fold(0.0f64, |m, (_, s)| m.max(*s));
            (1e-3 * m).max(1e-12)
        };
        let (floor_d, floor_v) = (floor(false), floor(true));
        (0..sigma.len())
            .map(|k| {
                let fl = if is_rate(self.elements[k].law) {
                    floor_v
                } else {
                    floor_d
                };
                (g[k] - sigma[k]).abs() / (g[k] + fl)
            })
            .fold(
                0.0f64,
                |m, v| if v.is_nan() { f64::INFINITY } else { m.max(v) },
            )
    }
}

/// One step of iterative refinement of a Lyapunov solution P (kept when it lowers the
/// accurately evaluated residual).
fn refine_once(a0: &DMatrix<f64>, p: DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let r = accurate_residual(a0, &p, q);
    let r_sym = (&r + r.transpose()) * 0.5;
    let Ok(dp) = crate::lyapunov::bartels_stewart(a0, &r_sym) else {
        return p;
    };
    let candidate = &p + dp;
    if accurate_residual(a0, &candidate, q).norm() < r.norm() {
        candidate
    } else {
        p
    }
}

/// Solve K x = r; where K is numerically singular, (K + λ D) x = r with D = diag(K) (or
/// the identity where a diagonal is 0) and λ raised from 1e-10 by decades.
fn regularized_solve(k: &DMatrix<f64>, r: &DVector<f64>) -> Option<DVector<f64>> {
    let ok = |x: &DVector<f64>| x.iter().all(|v| v.is_finite());
    let kmax = k.diagonal().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // Reject pivots below ~1e-13 of the largest diagonal: a mode without stiffness.
    let lu = k.clone().lu();
    let min_pivot = lu
        .u()
        .diagonal()
        .iter()
        .fold(f64::INFINITY, |m, v| m.min(v.abs()));
    if min_pivot > 1e-13 * kmax {
        if let Some(x) = lu.solve(r).filter(ok) {
            return Some(x);
        }
    }
    let mut lambda = 1e-10;
    while lambda <= 1.0 {
        let mut kr = k.clone();
        for i in 0..k.nrows() {
            let d = k[(i, i)].abs();
            kr[(i, i)] += lambda * if d > 0.0 { d } else { kmax.max(1.0) };
        }
        if let Some(x) = kr.lu().solve(r).filter(ok) {
            return Some(x);
        }
        lambda *= 10.0;
    }
    None
}

/// Smallest relaxation the adaptive iteration halves to when the residual grows.
const MIN_RELAXATION: f64 = 1.0 / 4096.0;

/// Largest change of one log σ in one step (a factor e² ≈ 7.4).
const MAX_LOG_STEP: f64 = 2.0;

/// Relaxation below which a rejected step hands over to Newton's method.
const NEWTON_SWITCH: f64 = 1.0 / 64.0;

/// The iterate Newton's method works on.
struct NewtonState {
    sigma: Vec<f64>,
    cur: Eval,
    residual: f64,
    evaluations: usize,
}

/// Newton's method on F(x) = (g − σ)/(g + floor), x = log σ, with a forward-difference
/// Jacobian (one evaluation per element), a least-squares step (SVD, so that directions the
/// σ's do not influence drop out) and an Armijo line search on ‖F‖₂ that also rejects
/// unusable iterates. Returns once the residual of [`Setup::residual`] is below the
/// tolerance.
fn newton(setup: &Setup, opts: &LinearizeOptions, st: &mut NewtonState) -> Result<(), String> {
    let n = st.sigma.len();
    // Floors as in Setup::residual, frozen so that F is smooth.
    let floor_of = |g: &[f64]| -> Vec<f64> {
        let mut m = [0.0f64; 2];
        for (e, s) in setup.elements.iter().zip(g) {
            let i = usize::from(is_rate(e.law));
            m[i] = m[i].max(*s);
        }
        setup
            .elements
            .iter()
            .map(|e| (1e-3 * m[usize::from(is_rate(e.law))]).max(1e-12))
            .collect()
    };
    let floors = floor_of(&st.cur.g);
    let f_of = |sigma: &[f64], g: &[f64]| -> DVector<f64> {
        DVector::from_fn(n, |k, _| (g[k] - sigma[k]) / (g[k] + floors[k]))
    };
    let mut f = f_of(&st.sigma, &st.cur.g);
    let eps = 1e-6;
    while st.residual >= opts.tolerance {
        if st.evaluations + n + 1 > opts.max_iterations {
            return Err(format!(
                "max_iterations ({}) would be exceeded by another Jacobian",
                opts.max_iterations
            ));
        }
        let x: Vec<f64> = st.sigma.iter().map(|s| s.max(1e-15).ln()).collect();
        let mut jac = DMatrix::<f64>::zeros(n, n);
        for j in 0..n {
            let mut sp = st.sigma.clone();
            sp[j] = (x[j] + eps).exp();
            st.evaluations += 1;
            let e = setup
                .evaluate(&sp, st.cur.mean)
                .map_err(|e| format!("a Jacobian column is unusable: {}", e.describe()))?;
            let fj = f_of(&sp, &e.g);
            for i in 0..n {
                jac[(i, j)] = (fj[i] - f[i]) / eps;
            }
        }
        let dx = jac
            .svd(true, true)
            .solve(&(-&f), 1e-12)
            .map_err(|e| format!("the Jacobian could not be factored: {e}"))?;
        let scale = dx.amax().max(1e-300);
        let dx = if scale > MAX_LOG_STEP {
            dx * (MAX_LOG_STEP / scale)
        } else {
            dx
        };
        let f_norm = f.norm();
        let mut alpha = 1.0;
        let mut accepted = false;
        while alpha >= 1.0 / 64.0 {
            let trial: Vec<f64> = (0..n).map(|k| (x[k] + alpha * dx[k]).exp()).collect();
            st.evaluations += 1;
            if let Ok(e) = setup.evaluate(&trial, st.cur.mean) {
                let ft = f_of(&trial, &e.g);
                if ft.norm() <= (1.0 - 1e-4 * alpha) * f_norm {
                    st.residual = setup.residual(&trial, &e.g);
                    st.sigma = trial;
                    st.cur = e;
                    f = ft;
                    accepted = true;
                    break;
                }
            }
            alpha *= 0.5;
        }
        if !accepted {
            return Err("the line search found no step that lowers the residual".into());
        }
    }
    Ok(())
}

/// Linearize the SCM for `vehicle` on `track` and solve its stationary response.
///
/// The iteration of Fig. 7.1 runs on the element σ's (in log σ, so they stay positive) with
/// Anderson acceleration and an adaptive relaxation β: it starts at `opts.relaxation`, is
/// halved (and the Anderson history restarted) when the fixed-point residual grows, and a
/// step is retried with half the relaxation when its iterate is unstable, has no mean
/// solution, or does not lower the residual below the largest of the last five accepted
/// ones; after a step that lowers the residual β is doubled again, up to
/// `opts.relaxation`. When a step is still rejected at β = 1/64, Newton's method on the
/// residual takes over; when that fails, the iteration restarts from larger and smaller
/// σ's (two solutions coexist where the RMS jumps with speed, docs/MODEL.md §11).
/// Non-convergence (`converged: false`, with the reason) is reported only when every start
/// fails or its budget of `max_iterations` evaluations ends.
pub fn solve(
    vehicle: &VehicleParams,
    track: &TrackPsd,
    opts: &LinearizeOptions,
) -> Result<Solution, StochasticError> {
    solve_from(vehicle, track, opts, None)
}

/// [`solve`] started from the element σ's and the mean of `start` (a solution for the same
/// vehicle, e.g. at a neighbouring speed: continuation) instead of the default start.
pub fn solve_from(
    vehicle: &VehicleParams,
    track: &TrackPsd,
    opts: &LinearizeOptions,
    start: Option<&Solution>,
) -> Result<Solution, StochasticError> {
    let elements = elements_of(vehicle);
    let filter = track.stacked_filter();
    let scm = crate::scm::Scm::new(
        vehicle.clone(),
        crate::track::TrackSpec {
            cross_level_in: 0.0,
            ..Default::default()
        }
        .at_speed(10.0),
        0.05,
    );
    let static_x = scm.static_state();
    let mut b0 = DMatrix::<f64>::zeros(27, 3);
    for i in 0..9 {
        for j in 0..3 {
            b0[(18 + i, j)] = filter.b_f[(i, j)];
        }
    }
    let q = &b0 * &filter.noise_intensity * b0.transpose();
    let setup = Setup {
        rows: elements
            .iter()
            .map(|e| element_rows(e, &filter.c_f, &filter.a_f))
            .collect(),
        dense: elements.iter().map(|e| e.row.dense()).collect(),
        mass: scm.mass(),
        gravity: scm.gravity(),
        elements,
        filter,
        b0,
        q,
        width: opts.friction_width_in_s,
    };

    // Starts: the given one, then σ = 0.1 in (deflections), 1 in/s (rates) at static
    // equilibrium, then that scaled ×3, ×10 and ×0.1. Where the RMS jumps with speed two
    // solutions coexist (docs/MODEL.md §11) and the default start can lie in the basin of
    // one that has just ceased to exist; a larger start finds the other.
    let default_sigma: Vec<f64> = setup
        .elements
        .iter()
        .map(|e| if is_rate(e.law) { 1.0 } else { 0.1 })
        .collect();
    let mut starts: Vec<(Vec<f64>, [f64; 9])> = Vec::new();
    if let Some(s) = start.filter(|s| s.elements.len() == setup.elements.len()) {
        starts.push((
            s.elements.iter().map(|e| e.sigma.max(1e-12)).collect(),
            s.mean_x,
        ));
    }
    for factor in [1.0, 3.0, 10.0, 0.1] {
        starts.push((default_sigma.iter().map(|v| v * factor).collect(), static_x));
    }
    // The first unconverged attempt (for its reason) or, failing any, the first error.
    let mut fallback: Option<(Eval, Progress)> = None;
    let mut first_err: Option<StochasticError> = None;
    let mut evaluations = 0;
    for (restarts, (sigma0, mean0)) in starts.into_iter().enumerate() {
        match iterate(&setup, opts, sigma0, mean0) {
            Ok((cur, mut p)) => {
                evaluations += p.evaluations;
                if p.converged {
                    p.evaluations = evaluations;
                    p.restarts = restarts;
                    return finish(&setup, cur, static_x, p);
                }
                if fallback.is_none() {
                    fallback = Some((cur, p));
                }
            }
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
        if !opts.adaptive {
            break;
        }
    }
    match (fallback, first_err) {
        (Some((cur, mut p)), _) => {
            p.evaluations = evaluations;
            finish(&setup, cur, static_x, p)
        }
        (None, Some(e)) => Err(e),
        (None, None) => Err(StochasticError::Lyapunov("no start was tried".into())),
    }
}

/// The iteration of Fig. 7.1 from one start (see [`solve`]).
fn iterate(
    setup: &Setup,
    opts: &LinearizeOptions,
    start_sigma: Vec<f64>,
    start_mean: [f64; 9],
) -> Result<(Eval, Progress), StochasticError> {
    let n_el = setup.elements.len();
    // If the start has no stationary response, smaller σ's (closer to the static
    // stiffnesses).
    let mut start_sigma = start_sigma;
    let mut first = setup.evaluate(&start_sigma, start_mean);
    for _ in 0..3 {
        if first.is_ok() {
            break;
        }
        start_sigma.iter_mut().for_each(|s| *s *= 0.1);
        first = setup.evaluate(&start_sigma, start_mean);
    }
    let mut cur = match first {
        Ok(e) => e,
        Err(EvalFailure::System(e)) => return Err(e),
        Err(f) => return Err(StochasticError::Mean(f.describe())),
    };
    let mut sigma = start_sigma;
    let mut r = setup.residual(&sigma, &cur.g);
    let max_relax = opts.relaxation;
    let mut relax = max_relax;
    let logs = |v: &[f64]| -> Vec<f64> { v.iter().map(|s| s.max(1e-15).ln()).collect() };
    let mut history: Vec<(Vec<f64>, Vec<f64>)> = vec![(logs(&sigma), logs(&cur.g))];
    let mut recent: Vec<f64> = vec![r];
    let mut evaluations = 1usize;
    let mut rejected = 0usize;
    let mut converged = r < opts.tolerance;
    let mut reason: Option<String> = None;
    let mut stalled: Option<String> = None;
    while !converged {
        if evaluations >= opts.max_iterations {
            reason = Some(format!(
                "max_iterations ({}) reached with the σ residual at {r:e} (tolerance {:e})",
                opts.max_iterations, opts.tolerance
            ));
            break;
        }
        // Propose: Anderson on the history (plain relaxed step while it is one point long),
        // each log σ moved by at most MAX_LOG_STEP.
        let (x, _) = &history[history.len() - 1];
        let mut next = if opts.anderson_depth > 0 {
            anderson(&history, relax)
        } else {
            let (x, gx) = &history[history.len() - 1];
            (0..n_el).map(|i| x[i] + relax * (gx[i] - x[i])).collect()
        };
        for (nx, xv) in next.iter_mut().zip(x) {
            *nx = xv + (*nx - xv).clamp(-MAX_LOG_STEP, MAX_LOG_STEP);
        }
        let trial_sigma: Vec<f64> = next.iter().map(|v| v.exp()).collect();
        evaluations += 1;
        let step: Result<(Eval, f64), String> = match setup.evaluate(&trial_sigma, cur.mean) {
            Ok(e) => {
                let rt = setup.residual(&trial_sigma, &e.g);
                let worst = recent.iter().fold(0.0f64, |m, v| m.max(*v));
                if rt < worst || (!opts.adaptive && rt.is_finite()) {
                    Ok((e, rt))
                } else {
                    Err(format!("the σ residual grew from {r:e} to {rt:e}"))
                }
            }
            Err(f) => Err(f.describe()),
        };
        match step {
            Ok((e, rt)) => {
                if opts.adaptive {
                    if rt > r {
                        // The update grew: damp more, restart the acceleration from here.
                        relax = (relax * 0.5).max(MIN_RELAXATION);
                        history.clear();
                    } else {
                        relax = (relax * 2.0).min(max_relax);
                    }
                }
                sigma = trial_sigma;
                cur = e;
                r = rt;
                history.push((logs(&sigma), logs(&cur.g)));
                let keep = opts.anderson_depth.max(1) + 1;
                if history.len() > keep {
                    history.drain(..history.len() - keep);
                }
                recent.push(r);
                if recent.len() > 5 {
                    recent.remove(0);
                }
                converged = r < opts.tolerance;
            }
            Err(why) if !opts.adaptive => {
                reason = Some(format!("at the fixed relaxation {relax}: {why}"));
                break;
            }
            Err(why) => {
                rejected += 1;
                history = vec![(logs(&sigma), logs(&cur.g))];
                if relax <= NEWTON_SWITCH {
                    stalled = Some(why);
                    break;
                }
                relax = (relax * 0.5).max(MIN_RELAXATION);
            }
        }
    }
    if let Some(why) = stalled {
        // No relaxation makes progress: the fixed point repels the iteration along some
        // direction (e.g. near a jump of the RMS with speed). Newton's method on the residual
        // does not care.
        let mut state = NewtonState {
            sigma,
            cur,
            residual: r,
            evaluations,
        };
        match newton(setup, opts, &mut state) {
            Ok(()) => converged = true,
            Err(newton_why) => {
                reason = Some(format!(
                    "no relaxation down to {NEWTON_SWITCH} made progress from the σ residual \
                     {r:e} (last attempt: {why}), and Newton's method stopped at the residual \
                     {:e}: {newton_why}",
                    state.residual
                ))
            }
        }
        NewtonState {
            sigma: _,
            cur,
            residual: r,
            evaluations,
        } = state;
    }
    Ok((
        cur,
        Progress {
            evaluations,
            rejected,
            restarts: 0,
            converged,
            residual: r,
            relaxation: relax,
            reason,
        },
    ))
}

/// How the iteration ended.
struct Progress {
    evaluations: usize,
    rejected: usize,
    restarts: usize,
    converged: bool,
    residual: f64,
    relaxation: f64,
    reason: Option<String>,
}

/// Refine the covariance of the last accepted iterate and assemble the solution.
fn finish(
    setup: &Setup,
    cur: Eval,
    static_x: [f64; 9],
    progress: Progress,
) -> Result<Solution, StochasticError> {
    let Eval {
        mean, eqs, a0, p, ..
    } = cur;
    let q = &setup.q;
    // Iterative refinement: solve for the correction of the residual (each solve is cheap
    // next to the iteration) until ‖A P + P Aᵀ + Q‖/‖Q‖ < 1e-12 or it stops improving.
    // The residual is evaluated with error-free products and compensated sums: in plain
    // floating point, ‖A0‖‖P‖ ≫ ‖Q‖ buries it under cancellation.
    let mut p = p;
    let mut r = accurate_residual(&a0, &p, q);
    let q_norm = q.norm();
    let mut lyapunov_residual = r.norm() / q_norm;
    for _ in 0..3 {
        if lyapunov_residual < 1e-13 {
            break;
        }
        let r_sym = (&r + r.transpose()) * 0.5;
        let Ok(dp) = crate::lyapunov::bartels_stewart(&a0, &r_sym) else {
            break;
        };
        let candidate = &p + dp;
        let rc = accurate_residual(&a0, &candidate, q);
        let res = rc.norm() / q_norm;
        if res >= lyapunov_residual {
            break;
        }
        p = candidate;
        r = rc;
        lyapunov_residual = res;
    }
    let balanced_residual = {
        let sc: Vec<f64> = (0..27).map(|i| p[(i, i)].max(1e-300).sqrt()).collect();
        let ab = DMatrix::from_fn(27, 27, |i, j| a0[(i, j)] * sc[j] / sc[i]);
        let pb = DMatrix::from_fn(27, 27, |i, j| p[(i, j)] / (sc[i] * sc[j]));
        let qb = DMatrix::from_fn(27, 27, |i, j| q[(i, j)] / (sc[i] * sc[j]));
        crate::lyapunov::relative_residual(&ab, &pb, &qb)
    };
    let stats = setup
        .elements
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let r = if is_rate(e.law) {
                &setup.rows[k].1
            } else {
                &setup.rows[k].0
            };
            ElementStats {
                name: e.name,
                law: law_name(e.law),
                mean: if is_rate(e.law) {
                    0.0
                } else {
                    setup.mu(k, &mean)
                },
                sigma: (r.transpose() * &p * r)[(0, 0)].max(0.0).sqrt(),
                coefficient: eqs[k].coefficient,
                p_active: eqs[k].p_active,
            }
        })
        .collect();
    Ok(Solution {
        a0,
        b0: setup.b0.clone(),
        d: setup.filter.noise_intensity.clone(),
        p,
        mean_x: mean,
        static_x,
        elements: stats,
        iterations: progress.evaluations,
        rejected: progress.rejected,
        restarts: progress.restarts,
        converged: progress.converged,
        reason: progress.reason,
        relaxation: progress.relaxation,
        last_change: progress.residual,
        lyapunov_residual,
        balanced_residual,
    })
}

/// A P + Pᵀ... = A P + P Aᵀ + Q with every product split exactly (FMA) and the sums
/// compensated (Neumaier), so the result is accurate to rounding of the residual itself.
pub fn accurate_residual(a: &DMatrix<f64>, p: &DMatrix<f64>, q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    // A0 is sparse (identity block, filter blocks): only its nonzeros enter the sums, which
    // is exact and ~3× cheaper.
    let nz: Vec<Vec<(usize, f64)>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&k| a[(i, k)] != 0.0)
                .map(|k| (k, a[(i, k)]))
                .collect()
        })
        .collect();
    DMatrix::from_fn(n, n, |i, j| {
        let (mut sum, mut comp) = (q[(i, j)], 0.0);
        let mut add = |x: f64| {
            let t = sum + x;
            comp += if sum.abs() >= x.abs() {
                (sum - t) + x
            } else {
                (x - t) + sum
            };
            sum = t;
        };
        let mut term = |u: f64, v: f64| {
            let prod = u * v;
            add(prod);
            add(u.mul_add(v, -prod));
        };
        for &(k, aik) in &nz[i] {
            term(aik, p[(k, j)]);
        }
        for &(k, ajk) in &nz[j] {
            term(p[(i, k)], ajk);
        }
        sum + comp
    })
}

/// One Anderson step from the history of (x_i, g(x_i)): minimize the mixed residual over the
/// last differences and damp by `relax`.
fn anderson(history: &[(Vec<f64>, Vec<f64>)], relax: f64) -> Vec<f64> {
    let (x, gx) = history
        .last()
        .map(|(a, b)| (a.clone(), b.clone()))
        .unwrap_or_default();
    let n = x.len();
    let f: Vec<f64> = (0..n).map(|i| gx[i] - x[i]).collect();
    let m = history.len().saturating_sub(1);
    let plain: Vec<f64> = (0..n).map(|i| x[i] + relax * f[i]).collect();
    if m == 0 {
        return plain;
    }
    let mut df = DMatrix::<f64>::zeros(n, m);
    let mut dg = DMatrix::<f64>::zeros(n, m);
    for j in 0..m {
        let (x0, g0) = &history[j];
        let (x1, g1) = &history[j + 1];
        for i in 0..n {
            df[(i, j)] = (g1[i] - x1[i]) - (g0[i] - x0[i]);
            dg[(i, j)] = g1[i] - g0[i];
        }
    }
    let fv = DVector::from_row_slice(&f);
    let Ok(gamma) = df.clone().svd(true, true).solve(&fv, 1e-10) else {
        return plain;
    };
    let dx = &df * &gamma;
    let dgg = &dg * &gamma;
    let out: Vec<f64> = (0..n)
        .map(|i| {
            let xg = gx[i] - dgg[i];
            let xa = x[i] - (dgg[i] - dx[i]);
            // Damped Anderson: (1−β)·(x − ΔXγ) + β·(g − ΔGγ), with ΔX = ΔG − ΔF.
            (1.0 - relax) * xa + relax * xg
        })
        .collect();
    if out.iter().all(|v| v.is_finite()) {
        out
    } else {
        plain
    }
}

impl Solution {
    /// Variance of x_i (i < 9).
    pub fn variance(&self, i: usize) -> f64 {
        self.p[(i, i)].max(0.0)
    }

    /// Response PSDs (seed convention, two-sided per rad/s) of the coordinates `outputs`
    /// over `omegas`; column j holds output j.
    pub fn psd(&self, outputs: &[usize], omegas: &[f64]) -> Result<DMatrix<f64>, StochasticError> {
        Ok(self.response(outputs)?.auto_psd_grid(omegas)?)
    }

    /// The response PSD evaluator (seed convention) of the coordinates `outputs`.
    pub fn response(&self, outputs: &[usize]) -> Result<ResponsePsd, StochasticError> {
        let mut c = DMatrix::<f64>::zeros(outputs.len(), 27);
        for (r, &i) in outputs.iter().enumerate() {
            c[(r, i)] = 1.0;
        }
        Ok(ResponsePsd::new(&self.a0, &self.b0, &c, &self.d)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Numerical Gaussian expectation of g(δ) for δ ~ N(μ, σ²).
    fn expect(mu: f64, sigma: f64, g: impl Fn(f64) -> f64) -> f64 {
        let n = 20_000;
        let (lo, hi) = (mu - 10.0 * sigma, mu + 10.0 * sigma);
        let h = (hi - lo) / n as f64;
        (0..=n)
            .map(|i| {
                let x = lo + i as f64 * h;
                let w = if i == 0 || i == n { 0.5 } else { 1.0 };
                w * g(x) * phi_pdf((x - mu) / sigma) / sigma * h
            })
            .sum()
    }

    #[test]
    fn equivalent_stiffness_matches_numerical_gaussian_integrals_of_the_actual_forces() {
        // η = −E[F(δ)(δ − μ)]/σ² and E[F] against quadrature (tolerance 1e-6 relative).
        let e = Element {
            name: "t",
            row: crate::scm::elements_of(&VehicleParams::default())[0].row,
            input: Channel::None,
            input_sign: 0.0,
            law: Law::Compression {
                k: 1e6,
                clearance: 0.25,
            },
            slot: crate::scm::Slot::None,
        };
        for law in [
            Law::Compression {
                k: 1e6,
                clearance: 0.25,
            },
            Law::Compression {
                k: 1e6,
                clearance: 0.0,
            },
            Law::Gap {
                k: 2e5,
                clearance: 0.375,
            },
            Law::Linear { k: 4e4 },
        ] {
            let el = Element { law, ..e };
            for (mu, sigma) in [(-0.09, 0.05), (0.1, 0.3), (-0.3, 0.2), (0.5, 0.1)] {
                let eq = equivalent(law, mu, sigma, 1.0, 0.0);
                let f = |d: f64| el.force(d, 0.0, 1.0);
                let mean = expect(mu, sigma, f);
                let eta = -expect(mu, sigma, |d| f(d) * (d - mu)) / (sigma * sigma);
                let scale = 1e6 * sigma;
                assert!(
                    (eq.mean_force - mean).abs() < 1e-6 * scale,
                    "{law:?} {mu} {sigma}: {} vs {mean}",
                    eq.mean_force
                );
                assert!(
                    (eq.coefficient - eta).abs() < 1e-6 * 1e6,
                    "{law:?} {mu} {sigma}: {} vs {eta}",
                    eq.coefficient
                );
            }
        }
    }

    #[test]
    fn coulomb_friction_gives_the_seed_equivalent_damping() {
        // eq. 7.32 against quadrature of F₀ sgn(v) v.
        let (f0, s) = (8000.0, 2.5);
        let gamma = equivalent(Law::Friction { f: f0 }, 0.0, 0.0, s, 0.0).coefficient;
        // With a regularization width the exact Gaussian expectation of F₀ sat(v/w) v.
        let w = 0.7;
        let gw = equivalent(Law::Friction { f: f0 }, 0.0, 0.0, s, w).coefficient;
        let numw = expect(0.0, s, |v| f0 * (v / w).clamp(-1.0, 1.0) * v) / (s * s);
        assert!((gw - numw).abs() / numw < 1e-6, "{gw} vs {numw}");
        let num = expect(0.0, s, |v| f0 * v.signum() * v) / (s * s);
        assert!((gamma - num).abs() / num < 1e-6);
        assert!((gamma - (2.0 / std::f64::consts::PI).sqrt() * f0 / s).abs() < 1e-9);
    }

    #[test]
    fn zero_mean_contacts_reduce_to_the_seed_eq_7_40() {
        // η = K/2 [1 + erf(−z0/(√2 σ))] for μ = 0.
        let (k, z0, s) = (1.32e6, 0.25, 0.2);
        let eta = equivalent(Law::Compression { k, clearance: z0 }, 0.0, s, 1.0, 0.0).coefficient;
        let seed = k / 2.0 * (1.0 + libm::erf(-z0 / (std::f64::consts::SQRT_2 * s)));
        assert!((eta - seed).abs() / seed < 1e-12);
    }
}

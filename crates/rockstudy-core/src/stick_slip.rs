//! Exact Coulomb friction by a switch model (Karnopp 1985; Leine, van Campen, de Kraker &
//! van den Steen 1998): a friction element either *slips*, carrying its full force
//! −F₀ sgn v against its relative velocity v, or *sticks*, when it becomes a bilateral
//! velocity constraint v = 0 whose force λ is a Lagrange multiplier, allowed while
//! |λ| ≤ F₀. Sticking is exact (v stays 0 to round-off: RK4 and Dormand–Prince preserve
//! linear invariants) and costs nothing in step size, unlike the regularized law
//! F₀ sat(v / w), whose friction band is a stiff damper c = F₀ / w (docs/MODEL.md §6).
//!
//! The layer knows no vehicle: a model gives the friction rows J (relative velocity
//! v = J q̇ − w(t), w the rail term), the inverse mass matrix of its coordinates and, per
//! instant, the unconstrained accelerations; the layer solves for the multipliers of the
//! stuck set and decides phase changes. Transitions (§ events in `integrate`):
//! slip → stick when v reaches 0 and the force needed to hold it is within ±F₀; stick →
//! slip when |λ| reaches F₀ or when the relative velocity is made non-zero from outside
//! (a rail-velocity kink at a joint, an impact).

use nalgebra::DMatrix;

/// Largest number of coordinates a model hands to the layer (the SCM's nine).
pub const MAX_DOF: usize = 9;
/// Largest number of friction elements (suspension right / left, lateral, stabilizer).
pub const MAX_ELEMENTS: usize = 4;

/// Relative velocity [in/s] below which a slipping element is considered at rest and is
/// tested for sticking. A slipping element passing slowly through |v| < V_REST is stuck at
/// most this much early.
pub const V_REST: f64 = 1e-4;

/// Largest relative velocity [in/s] of a slipping element whose velocity has reversed
/// (its located reversal lands up to event tolerance × relative acceleration past zero:
/// ~1e-4 in/s with RK4, up to ~1e-3 with Dopri5's 1e-7-s tolerance) that is still tested
/// for sticking; the projection that then zeroes it is a negligible impulse. A larger
/// reversal is a missed one: the element slips the other way.
pub const V_CATCH: f64 = 1e-2;

/// How a friction element acts now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Held by a multiplier, |λ| ≤ F₀, v = 0.
    Stuck,
    /// Sliding with relative velocity of sign `dir` (±1), force −F₀·dir.
    Slipping { dir: f64 },
}

/// Friction law of a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrictionLaw {
    /// Exact Coulomb friction, event-driven stick and slip (this module).
    Coulomb,
    /// F₀ sat(v / width): the regularized law, kept as a reference.
    Regularized { width: f64 },
}

/// Phases of a model's friction elements (only the first `n` are used).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phases {
    pub phase: [Phase; MAX_ELEMENTS],
    pub n: usize,
}

impl Phases {
    /// Every element stuck: a body at rest relative to its supports.
    pub fn all_stuck(n: usize) -> Self {
        Self {
            phase: [Phase::Stuck; MAX_ELEMENTS],
            n: n.min(MAX_ELEMENTS),
        }
    }

    /// Bit mask of the stuck elements.
    #[inline]
    pub fn stuck_mask(&self) -> u8 {
        let mut m = 0u8;
        for k in 0..self.n {
            if self.phase[k] == Phase::Stuck {
                m |= 1 << k;
            }
        }
        m
    }

    /// Force of a slipping element along its row (0 for stuck ones, which carry λ).
    #[inline]
    pub fn slip_force(&self, k: usize, f0: f64) -> f64 {
        match self.phase[k] {
            Phase::Stuck => 0.0,
            Phase::Slipping { dir } => -f0 * dir,
        }
    }

    /// Number of elements stuck.
    pub fn stuck_count(&self) -> usize {
        self.stuck_mask().count_ones() as usize
    }
}

/// The solve of one stuck set in one coordinate space, precomputed:
/// λ = G (b − J a), a ← a + R (b − J a) with G = (J M⁻¹ Jᵀ)⁺ and R = M⁻¹ Jᵀ G.
/// G is a pseudo-inverse: a stuck set may be redundant (e.g. a stabilizer friction whose
/// relative roll the suspension frictions already hold); λ is then the minimum-norm split.
#[derive(Debug, Clone)]
pub struct StuckSolve {
    /// Element index of each stuck row.
    idx: [usize; MAX_ELEMENTS],
    k: usize,
    /// Rows J (k × n).
    j: [[f64; MAX_DOF]; MAX_ELEMENTS],
    /// R = M⁻¹ Jᵀ G (n × k).
    r: [[f64; MAX_ELEMENTS]; MAX_DOF],
    /// G (k × k).
    g: [[f64; MAX_ELEMENTS]; MAX_ELEMENTS],
    n: usize,
}

impl StuckSolve {
    /// The solve for the elements in `mask`, with friction rows `rows` (J, one per element,
    /// in the model's coordinates) and inverse mass matrix `m_inv` (n × n).
    pub fn new(rows: &[[f64; MAX_DOF]], mask: u8, m_inv: &DMatrix<f64>) -> Self {
        let n = m_inv.nrows();
        let mut s = StuckSolve {
            idx: [0; MAX_ELEMENTS],
            k: 0,
            j: [[0.0; MAX_DOF]; MAX_ELEMENTS],
            r: [[0.0; MAX_ELEMENTS]; MAX_DOF],
            g: [[0.0; MAX_ELEMENTS]; MAX_ELEMENTS],
            n,
        };
        for (e, row) in rows.iter().enumerate().take(MAX_ELEMENTS) {
            if mask & (1 << e) != 0 {
                s.idx[s.k] = e;
                s.j[s.k] = *row;
                s.k += 1;
            }
        }
        if s.k == 0 {
            return s;
        }
        let j = DMatrix::from_fn(s.k, n, |i, c| s.j[i][c]);
        let mj = m_inv * j.transpose();
        let a = &j * &mj;
        // Pseudo-inverse with a relative cut-off: exact for independent rows, the
        // minimum-norm multipliers for redundant ones.
        let scale = a.diagonal().iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let g = a
            .clone()
            .pseudo_inverse(1e-10 * scale.max(f64::MIN_POSITIVE))
            .unwrap_or_else(|_| DMatrix::zeros(s.k, s.k));
        let r = &mj * &g;
        for i in 0..s.k {
            for c in 0..s.k {
                s.g[i][c] = g[(i, c)];
            }
        }
        for i in 0..n {
            for c in 0..s.k {
                s.r[i][c] = r[(i, c)];
            }
        }
        s
    }

    /// Number of stuck rows.
    #[inline]
    pub fn len(&self) -> usize {
        self.k
    }

    /// Whether nothing is stuck.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.k == 0
    }

    /// Constrain accelerations `a` (the model's q̈ without the stuck forces) so that every
    /// stuck row has J q̈ = b (b: the rail term's acceleration, per element index);
    /// returns λ per element index (0 for elements not in the set).
    #[inline]
    pub fn constrain(&self, a: &mut [f64], b: &[f64; MAX_ELEMENTS]) -> [f64; MAX_ELEMENTS] {
        let mut lam = [0.0; MAX_ELEMENTS];
        if self.k == 0 {
            return lam;
        }
        let (k, n) = (self.k, self.n.min(a.len()));
        let a = &mut a[..n];
        let mut res = [0.0; MAX_ELEMENTS];
        for ((r, row), idx) in res.iter_mut().zip(&self.j[..k]).zip(&self.idx[..k]) {
            *r = b[*idx]
                - row[..n]
                    .iter()
                    .zip(a.iter())
                    .map(|(j, a)| j * a)
                    .sum::<f64>();
        }
        for (g, idx) in self.g[..k].iter().zip(&self.idx[..k]) {
            lam[*idx] = g[..k].iter().zip(&res[..k]).map(|(g, r)| g * r).sum();
        }
        for (ac, r) in a.iter_mut().zip(&self.r[..n]) {
            *ac += r[..k]
                .iter()
                .zip(&res[..k])
                .map(|(r, s)| r * s)
                .sum::<f64>();
        }
        lam
    }

    /// Project velocities `qd` onto the stuck manifold J q̇ = w (M-orthogonally: the
    /// smallest kinetic-energy change), w per element index.
    pub fn project(&self, qd: &mut [f64], w: &[f64; MAX_ELEMENTS]) {
        // Same algebra as `constrain`, with velocities for accelerations.
        self.constrain(qd, w);
    }
}

/// The stuck-set solves of one coordinate space, built on first use.
#[derive(Debug, Clone)]
pub struct SolveCache {
    rows: Vec<[f64; MAX_DOF]>,
    m_inv: DMatrix<f64>,
    solves: Vec<std::cell::OnceCell<StuckSolve>>,
}

impl SolveCache {
    /// A cache for friction rows `rows` (one per element) and inverse mass `m_inv`.
    pub fn new(rows: Vec<[f64; MAX_DOF]>, m_inv: DMatrix<f64>) -> Self {
        let sets = 1usize << rows.len().min(MAX_ELEMENTS);
        Self {
            rows,
            m_inv,
            solves: (0..sets).map(|_| std::cell::OnceCell::new()).collect(),
        }
    }

    /// The solve of the stuck set `mask`.
    #[inline]
    pub fn get(&self, mask: u8) -> &StuckSolve {
        self.solves[mask as usize].get_or_init(|| StuckSolve::new(&self.rows, mask, &self.m_inv))
    }

    /// Relative velocity of element `k` for coordinate velocities `qd` (without rail term).
    #[inline]
    pub fn rate(&self, k: usize, qd: &[f64]) -> f64 {
        self.rows[k].iter().zip(qd).map(|(a, b)| a * b).sum()
    }
}

/// Bring the phases in line with the state after a step or at a located event. `v` are
/// the relative velocities, `f0` the friction limits; `lambda(phases)` returns the
/// multipliers the stuck elements of `phases` would carry now. Returns whether any phase
/// changed. Greedy resolution of the (small) complementarity problem: releases one
/// element at a time, the most overloaded first, and re-tests the rest.
pub fn resolve(
    phases: &mut Phases,
    f0: &[f64],
    v: &[f64],
    mut lambda: impl FnMut(&Phases) -> [f64; MAX_ELEMENTS],
) -> bool {
    let n = phases.n;
    let mut changed = false;
    // Relative velocity made non-zero from outside (a kink of the rail velocity, an impact):
    // a finite friction force cannot stop it at once, so the element slips.
    for k in 0..n {
        match phases.phase[k] {
            Phase::Stuck if v[k].abs() > V_REST => {
                phases.phase[k] = Phase::Slipping { dir: v[k].signum() };
                changed = true;
            }
            Phase::Slipping { dir } if dir * v[k] < -V_CATCH => {
                // A reversal the step did not locate: slip the other way.
                phases.phase[k] = Phase::Slipping { dir: v[k].signum() };
                changed = true;
            }
            _ => {}
        }
    }
    for _ in 0..4 * MAX_ELEMENTS {
        let mut any = false;
        // Slipping elements at rest, or whose velocity has just reversed: stick if the force
        // needed to hold them is available, else slip in the direction the excess force
        // drives them (the only consistent one).
        for k in 0..n {
            if let Phase::Slipping { dir } = phases.phase[k] {
                let reversed = dir * v[k] < 0.0 && v[k].abs() <= V_CATCH;
                if v[k].abs() <= V_REST || reversed {
                    let mut trial = *phases;
                    trial.phase[k] = Phase::Stuck;
                    let lam = lambda(&trial);
                    if f0[k] - lam[k].abs() >= 0.0 {
                        *phases = trial;
                        any = true;
                    } else {
                        let new_dir = -lam[k].signum();
                        if new_dir != dir && new_dir != 0.0 {
                            phases.phase[k] = Phase::Slipping { dir: new_dir };
                            any = true;
                        }
                    }
                }
            }
        }
        // Stuck elements asked for more than F₀ (by any amount: the same test as their event
        // function F₀ − |λ| < 0, whose located crossing lands just past the root): release
        // the most overloaded one.
        let lam = lambda(phases);
        let mut worst = None;
        let mut worst_ratio = 1.0;
        for k in 0..n {
            if phases.phase[k] == Phase::Stuck && f0[k] - lam[k].abs() < 0.0 {
                let ratio = lam[k].abs() / f0[k].max(f64::MIN_POSITIVE);
                if worst.is_none() || ratio > worst_ratio {
                    worst_ratio = ratio;
                    worst = Some(k);
                }
            }
        }
        if let Some(k) = worst {
            phases.phase[k] = Phase::Slipping {
                dir: -lam[k].signum(),
            };
            any = true;
        }
        changed |= any;
        if !any {
            break;
        }
    }
    changed
}

/// Event functions of the friction elements (positive while the phase is valid):
/// stuck F₀ − |λ|, slipping dir·v + V_REST/2 (so the crossing lands at |v| ≤ V_REST/2).
pub fn event_values(phases: &Phases, f0: &[f64], v: &[f64], lam: &[f64], out: &mut Vec<f64>) {
    for k in 0..phases.n {
        out.push(match phases.phase[k] {
            Phase::Stuck => f0[k] - lam[k].abs(),
            Phase::Slipping { dir } => dir * v[k] + 0.5 * V_REST,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stuck_row_holds_its_relative_acceleration_at_the_rail_term() {
        // Two unit masses, friction between them: row [1, −1].
        let mut row = [0.0; MAX_DOF];
        row[0] = 1.0;
        row[1] = -1.0;
        let cache = SolveCache::new(vec![row], DMatrix::identity(2, 2));
        let mut a = [3.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let lam = cache.get(1).constrain(&mut a[..2], &[0.0; MAX_ELEMENTS]);
        assert!((a[0] - a[1]).abs() < 1e-15);
        // Momentum is conserved: the common acceleration is the mean.
        assert!((a[0] - 1.0).abs() < 1e-15);
        // λ along the row: −2 (it pulls body 0 back, body 1 forward).
        assert!((lam[0] + 2.0).abs() < 1e-15);
    }

    #[test]
    fn a_redundant_stuck_set_gets_the_minimum_norm_split() {
        let mut r1 = [0.0; MAX_DOF];
        r1[0] = 1.0;
        let r2 = r1;
        let cache = SolveCache::new(vec![r1, r2], DMatrix::identity(1, 1));
        let mut a = [2.0; MAX_DOF];
        let lam = cache.get(3).constrain(&mut a[..1], &[0.0; MAX_ELEMENTS]);
        assert!(a[0].abs() < 1e-12);
        assert!((lam[0] - lam[1]).abs() < 1e-12 && (lam[0] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn an_overloaded_stuck_element_slips_in_the_direction_of_the_excess_force() {
        let mut phases = Phases::all_stuck(1);
        // Holding needs λ = +5 > F₀ = 2: friction pushes δ up with at most 2, so δ moves down.
        let changed = resolve(&mut phases, &[2.0], &[0.0], |_| [5.0, 0.0, 0.0, 0.0]);
        assert!(changed);
        assert_eq!(phases.phase[0], Phase::Slipping { dir: -1.0 });
    }

    #[test]
    fn a_slipping_element_at_rest_sticks_when_the_force_suffices() {
        let mut phases = Phases {
            phase: [Phase::Slipping { dir: 1.0 }; MAX_ELEMENTS],
            n: 1,
        };
        let changed = resolve(&mut phases, &[2.0], &[1e-6], |p| {
            if p.phase[0] == Phase::Stuck {
                [1.5, 0.0, 0.0, 0.0]
            } else {
                [0.0; 4]
            }
        });
        assert!(changed);
        assert_eq!(phases.phase[0], Phase::Stuck);
    }
}

//! Output PSDs S_y(ω) = G(jω) W G(jω)ᴴ of a linear system driven by white noise, evaluated on
//! the Schur form by a Hessenberg solve per frequency.

use nalgebra::{Complex, DMatrix};

use super::error::{check_finite, check_shape, check_square, symmetric_part, LyapunovError};
use super::schur::RealSchur;

/// Output PSDs of y = C x for ẋ = A x + B w, E[w(t) w(t+τ)ᵀ] = W δ(τ), over frequency.
///
/// In the seed convention ([`Seed`](super::PsdConvention::Seed): two-sided, per rad/s, no
/// 1/2π),
///
/// ```text
/// S_y(ω) = G(jω) W G(jω)ᴴ,   G(jω) = C (jωI − A)⁻¹ B,
/// ```
///
/// equal to C (jωI − A)⁻¹ B W Bᵀ (−jωI − Aᵀ)⁻¹ Cᵀ, so that
/// (1/π) ∫_0^∞ Re S_y(ω) dω = C P Cᵀ with P from
/// [`stationary_covariance`](super::stationary_covariance). Multiply by
/// [`PsdConvention::scale_from_seed`](super::PsdConvention::scale_from_seed) to report in
/// another convention.
///
/// Construction computes the real Schur form A = U T Uᵀ once (it also checks stability);
/// each frequency then solves the upper-Hessenberg system (jωI − T) X = Uᵀ B by Gaussian
/// elimination with adjacent-row pivoting in O(n² m), so a 27-state, 3-input system costs a
/// few microseconds per frequency.
#[derive(Debug, Clone)]
pub struct ResponsePsd {
    n: usize,
    m: usize,
    p: usize,
    /// Quasi-triangular Schur factor T, row-major n×n.
    t: Vec<f64>,
    /// Uᵀ B, row-major n×m.
    ub: Vec<f64>,
    /// C U, row-major p×n.
    cu: Vec<f64>,
    /// Symmetric part of W, row-major m×m.
    w: Vec<f64>,
}

/// Reusable buffers of one frequency evaluation.
struct Work {
    mat: Vec<Complex<f64>>,
    rhs: Vec<Complex<f64>>,
    g: Vec<Complex<f64>>,
    gw: Vec<Complex<f64>>,
}

impl ResponsePsd {
    /// Prepares the evaluation for A (n×n, stable), B (n×m), C (p×n) and the white-noise
    /// intensity W (m×m, used through its symmetric part).
    ///
    /// Errors on shapes, non-finite entries, a failed Schur decomposition, or an unstable A
    /// (a stationary PSD needs a stable system).
    pub fn new(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        c: &DMatrix<f64>,
        w: &DMatrix<f64>,
    ) -> Result<Self, LyapunovError> {
        let n = check_square(a, "A")?;
        let m = check_square(w, "W")?;
        check_shape(b, "B", n, m)?;
        let p = c.nrows();
        check_shape(c, "C", p, n)?;
        check_finite(a, "A")?;
        check_finite(b, "B")?;
        check_finite(c, "C")?;
        check_finite(w, "W")?;
        let ws = symmetric_part(w);
        let w_rm: Vec<f64> = (0..m)
            .flat_map(|i| (0..m).map(move |j| (i, j)))
            .map(|(i, j)| ws[(i, j)])
            .collect();
        if n == 0 {
            return Ok(Self {
                n,
                m,
                p,
                t: Vec::new(),
                ub: Vec::new(),
                cu: Vec::new(),
                w: w_rm,
            });
        }
        let schur = RealSchur::new(a)?;
        schur.check_stable()?;
        let ub = schur.u.transpose() * b;
        let cu = c * &schur.u;
        let row_major = |mat: &DMatrix<f64>| -> Vec<f64> {
            let (r, cc) = mat.shape();
            (0..r)
                .flat_map(|i| (0..cc).map(move |j| (i, j)))
                .map(|(i, j)| mat[(i, j)])
                .collect()
        };
        Ok(Self {
            n,
            m,
            p,
            t: row_major(&schur.t),
            ub: row_major(&ub),
            cu: row_major(&cu),
            w: w_rm,
        })
    }

    /// Number of states n.
    pub fn states(&self) -> usize {
        self.n
    }

    /// The eigenvalues of A (poles of the response), from the 1×1 and 2×2 diagonal blocks of
    /// the Schur factor; a response peak lies near |Im λ| of a lightly damped pair.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        let (n, t) = (self.n, &self.t);
        let mut out = Vec::with_capacity(n);
        let mut k = 0;
        while k < n {
            if k + 1 < n && t[(k + 1) * n + k] != 0.0 {
                let (a, b, c, d) = (
                    t[k * n + k],
                    t[k * n + k + 1],
                    t[(k + 1) * n + k],
                    t[(k + 1) * n + k + 1],
                );
                let half_trace = 0.5 * (a + d);
                let half_diff = 0.5 * (a - d);
                let disc = half_diff * half_diff + b * c;
                if disc >= 0.0 {
                    out.push(Complex::new(half_trace + disc.sqrt(), 0.0));
                    out.push(Complex::new(half_trace - disc.sqrt(), 0.0));
                } else {
                    out.push(Complex::new(half_trace, (-disc).sqrt()));
                    out.push(Complex::new(half_trace, -(-disc).sqrt()));
                }
                k += 2;
            } else {
                out.push(Complex::new(t[k * n + k], 0.0));
                k += 1;
            }
        }
        out
    }

    /// Number of noise inputs m.
    pub fn inputs(&self) -> usize {
        self.m
    }

    /// Number of outputs p.
    pub fn outputs(&self) -> usize {
        self.p
    }

    fn work(&self) -> Work {
        let zero = Complex::new(0.0, 0.0);
        Work {
            mat: vec![zero; self.n * self.n],
            rhs: vec![zero; self.n * self.m],
            g: vec![zero; self.p * self.m],
            gw: vec![zero; self.p * self.m],
        }
    }

    /// G(jω) = C (jωI − A)⁻¹ B into `work.g` (row-major p×m).
    fn transfer_into(&self, omega: f64, work: &mut Work) -> Result<(), LyapunovError> {
        let (n, m, p) = (self.n, self.m, self.p);
        let zero = Complex::new(0.0, 0.0);
        if n == 0 {
            work.g.iter_mut().for_each(|g| *g = zero);
            return Ok(());
        }
        let mat = &mut work.mat;
        let rhs = &mut work.rhs;
        // M = jωI − T (upper Hessenberg), RHS = Uᵀ B.
        for i in 0..n {
            let lo = i.saturating_sub(1);
            for j in lo..n {
                mat[i * n + j] = Complex::new(-self.t[i * n + j], 0.0);
            }
            mat[i * n + i].im += omega;
        }
        for (r, v) in rhs.iter_mut().zip(self.ub.iter()) {
            *r = Complex::new(*v, 0.0);
        }
        // Elimination with partial pivoting between rows k and k+1.
        for k in 0..n.saturating_sub(1) {
            let below = mat[(k + 1) * n + k];
            if below.norm_sqr() > mat[k * n + k].norm_sqr() {
                for j in k..n {
                    mat.swap(k * n + j, (k + 1) * n + j);
                }
                for j in 0..m {
                    rhs.swap(k * m + j, (k + 1) * m + j);
                }
            }
            let piv = mat[k * n + k];
            if piv.norm_sqr() == 0.0 {
                return Err(LyapunovError::SingularResolvent { omega });
            }
            let l = mat[(k + 1) * n + k] / piv;
            if l != zero {
                for j in (k + 1)..n {
                    let v = mat[k * n + j];
                    mat[(k + 1) * n + j] -= l * v;
                }
                for j in 0..m {
                    let v = rhs[k * m + j];
                    rhs[(k + 1) * m + j] -= l * v;
                }
            }
        }
        // Back substitution on the upper triangle, row i of X from rows k > i.
        for i in (0..n).rev() {
            let d = mat[i * n + i];
            if d.norm_sqr() == 0.0 || !d.re.is_finite() || !d.im.is_finite() {
                return Err(LyapunovError::SingularResolvent { omega });
            }
            let (head, tail) = rhs.split_at_mut((i + 1) * m);
            let row = &mut head[i * m..];
            for k in (i + 1)..n {
                let mik = mat[i * n + k];
                let xk = &tail[(k - i - 1) * m..(k - i) * m];
                for (r, x) in row.iter_mut().zip(xk) {
                    *r -= mik * x;
                }
            }
            let inv = Complex::new(1.0, 0.0) / d;
            for r in row.iter_mut() {
                *r *= inv;
            }
        }
        // G = (C U) X.
        for r in 0..p {
            let g = &mut work.g[r * m..(r + 1) * m];
            g.iter_mut().for_each(|v| *v = zero);
            for k in 0..n {
                let cuk = self.cu[r * n + k];
                if cuk != 0.0 {
                    for (gv, x) in g.iter_mut().zip(&rhs[k * m..(k + 1) * m]) {
                        *gv += x * cuk;
                    }
                }
            }
        }
        Ok(())
    }

    /// G W into `work.gw` (needs `work.g`).
    fn gw_into(&self, work: &mut Work) {
        let (m, p) = (self.m, self.p);
        for r in 0..p {
            for j in 0..m {
                let mut s = Complex::new(0.0, 0.0);
                for k in 0..m {
                    s += work.g[r * m + k] * self.w[k * m + j];
                }
                work.gw[r * m + j] = s;
            }
        }
    }

    /// The frequency response G(jω) = C (jωI − A)⁻¹ B (p×m) at ω [rad/s].
    pub fn transfer(&self, omega: f64) -> Result<DMatrix<Complex<f64>>, LyapunovError> {
        let mut work = self.work();
        self.transfer_into(omega, &mut work)?;
        Ok(DMatrix::from_row_slice(self.p, self.m, &work.g))
    }

    /// The output PSD matrix S_y(ω) = G W Gᴴ (p×p, Hermitian) at ω [rad/s], seed convention.
    pub fn psd_matrix(&self, omega: f64) -> Result<DMatrix<Complex<f64>>, LyapunovError> {
        let mut work = self.work();
        self.psd_matrix_with(omega, &mut work)
    }

    fn psd_matrix_with(
        &self,
        omega: f64,
        work: &mut Work,
    ) -> Result<DMatrix<Complex<f64>>, LyapunovError> {
        let (m, p) = (self.m, self.p);
        self.transfer_into(omega, work)?;
        self.gw_into(work);
        let mut s = DMatrix::from_element(p, p, Complex::new(0.0, 0.0));
        // Hermitian: compute the upper triangle and mirror it.
        for r in 0..p {
            for c in r..p {
                let mut v = Complex::new(0.0, 0.0);
                for k in 0..m {
                    v += work.gw[r * m + k] * work.g[c * m + k].conj();
                }
                if r == c {
                    v.im = 0.0;
                }
                s[(r, c)] = v;
                s[(c, r)] = v.conj();
            }
        }
        Ok(s)
    }

    /// The auto PSDs (diagonal of S_y, real and ≥ 0) at ω [rad/s], seed convention.
    pub fn auto_psd(&self, omega: f64) -> Result<Vec<f64>, LyapunovError> {
        let mut work = self.work();
        let mut out = vec![0.0; self.p];
        self.auto_psd_with(omega, &mut work, &mut out)?;
        Ok(out)
    }

    fn auto_psd_with(
        &self,
        omega: f64,
        work: &mut Work,
        out: &mut [f64],
    ) -> Result<(), LyapunovError> {
        let m = self.m;
        self.transfer_into(omega, work)?;
        self.gw_into(work);
        for (r, o) in out.iter_mut().enumerate() {
            let mut v = 0.0;
            for k in 0..m {
                v += (work.gw[r * m + k] * work.g[r * m + k].conj()).re;
            }
            *o = v.max(0.0);
        }
        Ok(())
    }

    /// Auto PSDs over a grid: row i holds the p auto PSDs at `omegas[i]` [rad/s], seed
    /// convention. Buffers are reused across frequencies.
    pub fn auto_psd_grid(&self, omegas: &[f64]) -> Result<DMatrix<f64>, LyapunovError> {
        let mut work = self.work();
        let mut out = DMatrix::zeros(omegas.len(), self.p);
        let mut row = vec![0.0; self.p];
        for (i, &w) in omegas.iter().enumerate() {
            self.auto_psd_with(w, &mut work, &mut row)?;
            for (j, v) in row.iter().enumerate() {
                out[(i, j)] = *v;
            }
        }
        Ok(out)
    }

    /// Full PSD matrices S_y(ω) (p×p, Hermitian) over a grid of ω [rad/s], seed convention.
    pub fn psd_matrix_grid(
        &self,
        omegas: &[f64],
    ) -> Result<Vec<DMatrix<Complex<f64>>>, LyapunovError> {
        let mut work = self.work();
        omegas
            .iter()
            .map(|&w| self.psd_matrix_with(w, &mut work))
            .collect()
    }
}

/// Output PSD matrices S_y(ω) = C (jωI − A)⁻¹ B W Bᵀ (−jωI − Aᵀ)⁻¹ Cᵀ over a grid of ω
/// [rad/s], in the seed convention (two-sided, per rad/s, no 1/2π; see the module docs).
///
/// Shorthand for [`ResponsePsd::new`] then [`ResponsePsd::psd_matrix_grid`].
pub fn response_psd(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: &DMatrix<f64>,
    omegas: &[f64],
) -> Result<Vec<DMatrix<Complex<f64>>>, LyapunovError> {
    ResponsePsd::new(a, b, c, w)?.psd_matrix_grid(omegas)
}

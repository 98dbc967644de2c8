//! Multiclass linear discriminant analysis with posterior probabilities, reproducing
//! scikit-learn 1.9.1's `LinearDiscriminantAnalysis`.
//!
//! # Solvers
//!
//! - [`Solver::Svd`] (**the default**): sklearn's default `solver='svd'`, which the paper's
//!   decoder used. Its semantics, as of 1.9.1 (the within-class scaling changed between
//!   releases; 1.9.1 scales by `1/n_samples`):
//!   1. `std` = per-feature standard deviation of the class-centred data (0 replaced by 1);
//!   2. `X = sqrt(1/n) * Xc / std`, thin SVD `X = U S Vt`, keep the `rank = #(S > tol)`
//!      components (`tol = 1e-4`), `scalings = (Vt[:rank] / std).T / S[:rank]`;
//!   3. between-class step: SVD of `sqrt(n p_k / (K-1)) (mu_k - xbar) @ scalings`, keep the
//!      components with `S > tol * S[0]`;
//!   4. `decision_k = (x - xbar) @ scalings_ @ coef_k - |coef_k|^2 / 2 + ln p_k`, posterior =
//!      softmax of the decisions.
//!
//!   We never form the SVD of the `n x d` data matrix. `S^2` and `V` are the eigenpairs of the
//!   within-class correlation matrix `R = Vt.T S^2 Vt` (`d x d`), and when every eigenvalue
//!   is clearly above `tol^2` (Cholesky succeeds and inverse iteration puts the smallest
//!   eigenvalue above `100 tol^2`),
//!   `scalings scalings.T = D^-1 R^-1 D^-1`, so one Cholesky solve gives the same decisions. Only
//!   a rank-deficient `R` takes the eigendecomposition path. When there are more features than
//!   trials we work on the `n x n` Gram matrix instead (the dual). The between-class step only
//!   needs the `K x K` matrix `B = M M^T`. This is what makes 10-fold CV cheap: the scatter
//!   matrix of each training fold is the total minus the held-out fold's (see `cv`).
//! - [`Solver::LsqrLedoitWolf`]: `solver='lsqr', shrinkage='auto'`. Per class, the features
//!   are standardised, the Ledoit-Wolf shrunk covariance is computed and scaled back; the
//!   prior-weighted sum is the pooled covariance `C`; `coef = lstsq(C, means.T).T`,
//!   `intercept_k = -mu_k . coef_k / 2 + ln p_k`.
//!
//! Why svd is the default: it is the method of the paper and of the peer implementation,
//! so our posteriors can be checked against it to 1e-6. Shrinkage is the better choice when
//! features outnumber training trials (FC on 22+ channels with ~260 trials); then svd
//! overfits and its posteriors are overconfident. It is there as an option
//! (`DecoderConfig::solver`).

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why an LDA cannot be trained on the rows given.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LdaError {
    #[error("need at least 2 classes to train, got {0}")]
    TooFewClasses(usize),
    #[error("class {class} has {trials} training trial(s); the covariance needs at least 2")]
    TooFewTrials { class: u8, trials: usize },
    #[error("the number of trials must exceed the number of classes")]
    TooFewRows,
    #[error("{rows} rows but {labels} labels")]
    LabelCount { rows: usize, labels: usize },
    #[error("least squares failed: {0}")]
    LeastSquares(String),
}

/// sklearn's default `tol` for the svd solver.
pub const SVD_TOL: f64 = 1e-4;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Solver {
    /// scikit-learn `solver='svd'` (default).
    #[default]
    Svd,
    /// scikit-learn `solver='lsqr', shrinkage='auto'` (Ledoit-Wolf).
    LsqrLedoitWolf,
}

impl Solver {
    pub fn name(self) -> &'static str {
        match self {
            Solver::Svd => "svd",
            Solver::LsqrLedoitWolf => "lsqr-lw",
        }
    }
}

/// A fitted LDA in the form every solver reduces to:
/// `decision_k(x) = (x - center) . coef[:, k] + bias[k]`, posterior = softmax over `k`.
#[derive(Debug, Clone)]
pub struct LinearModel {
    /// The class labels, ascending; column `k` of `coef` belongs to `classes[k]`.
    pub classes: Vec<u8>,
    pub center: DVector<f64>,
    pub coef: DMatrix<f64>,
    pub bias: DVector<f64>,
}

impl LinearModel {
    /// Posterior per class (in the order of `classes`).
    pub fn predict_proba(&self, x: &[f64]) -> Vec<f64> {
        let k = self.classes.len();
        let mut dec = vec![0.0; k];
        for (j, (&xj, &cj)) in x.iter().zip(self.center.iter()).enumerate() {
            let y = xj - cj;
            for (c, dv) in dec.iter_mut().enumerate() {
                *dv += y * self.coef[(j, c)];
            }
        }
        for (c, dv) in dec.iter_mut().enumerate() {
            *dv += self.bias[c];
        }
        softmax(&mut dec);
        dec
    }
}

/// In-place softmax, sklearn style (subtract the max before exponentiating).
pub fn softmax(v: &mut [f64]) {
    let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut s = 0.0;
    for x in v.iter_mut() {
        *x = (*x - m).exp();
        s += *x;
    }
    for x in v.iter_mut() {
        *x /= s;
    }
}

/// Per-class counts and means of a training set, with its class labels ascending.
#[derive(Debug, Clone)]
pub struct ClassMeans {
    pub classes: Vec<u8>,
    pub counts: Vec<usize>,
    /// `K x d`.
    pub means: DMatrix<f64>,
}

impl ClassMeans {
    pub fn n(&self) -> usize {
        self.counts.iter().sum()
    }

    pub fn priors(&self) -> Vec<f64> {
        let n = self.n() as f64;
        self.counts.iter().map(|&c| c as f64 / n).collect()
    }

    /// `xbar = priors @ means`.
    pub fn xbar(&self) -> DVector<f64> {
        let p = self.priors();
        let d = self.means.ncols();
        DVector::from_fn(d, |j, _| {
            p.iter()
                .enumerate()
                .map(|(k, pk)| pk * self.means[(k, j)])
                .sum()
        })
    }

    /// Compute from rows `x` (`n x d`) and their labels.
    pub fn from_rows(x: &DMatrix<f64>, y: &[u8]) -> Result<ClassMeans, LdaError> {
        let mut classes: Vec<u8> = y.to_vec();
        classes.sort_unstable();
        classes.dedup();
        if classes.len() < 2 {
            return Err(LdaError::TooFewClasses(classes.len()));
        }
        let d = x.ncols();
        let mut means = DMatrix::zeros(classes.len(), d);
        let mut counts = vec![0usize; classes.len()];
        for (i, &lab) in y.iter().enumerate() {
            let k = classes.binary_search(&lab).unwrap_or(0);
            counts[k] += 1;
            for j in 0..d {
                means[(k, j)] += x[(i, j)];
            }
        }
        for (k, &c) in counts.iter().enumerate() {
            for j in 0..d {
                means[(k, j)] /= c as f64;
            }
        }
        Ok(ClassMeans {
            classes,
            counts,
            means,
        })
    }

    fn check(&self) -> Result<(), LdaError> {
        if let Some(k) = self.counts.iter().position(|&c| c < 2) {
            return Err(LdaError::TooFewTrials {
                class: self.classes[k],
                trials: self.counts[k],
            });
        }
        if self.n() <= self.classes.len() {
            return Err(LdaError::TooFewRows);
        }
        Ok(())
    }
}

/// Rows of `x` minus their class means.
fn class_centered(x: &DMatrix<f64>, y: &[u8], cm: &ClassMeans) -> DMatrix<f64> {
    let mut xc = x.clone();
    for (i, &lab) in y.iter().enumerate() {
        let k = cm.classes.binary_search(&lab).unwrap_or(0);
        for j in 0..x.ncols() {
            xc[(i, j)] -= cm.means[(k, j)];
        }
    }
    xc
}

/// Fit an LDA on rows `x` (`n x d`) with labels `y`.
pub fn fit(x: &DMatrix<f64>, y: &[u8], solver: Solver) -> Result<LinearModel, LdaError> {
    if x.nrows() != y.len() {
        return Err(LdaError::LabelCount {
            rows: x.nrows(),
            labels: y.len(),
        });
    }
    let cm = ClassMeans::from_rows(x, y)?;
    cm.check()?;
    match solver {
        Solver::Svd => {
            let xc = class_centered(x, y, &cm);
            if x.ncols() < x.nrows() {
                let scatter = xc.transpose() * &xc;
                svd_from_scatter(&cm, &scatter)
            } else {
                svd_from_centered_rows(&cm, &xc)
            }
        }
        Solver::LsqrLedoitWolf => lsqr_ledoit_wolf(x, y, &cm),
    }
}

/// The svd solver from the within-class scatter `sum (x - mu_c)(x - mu_c)^T` (`d x d`).
pub fn svd_from_scatter(cm: &ClassMeans, scatter: &DMatrix<f64>) -> Result<LinearModel, LdaError> {
    let n = cm.n() as f64;
    let d = scatter.nrows();
    let std: Vec<f64> = (0..d)
        .map(|j| {
            let s = (scatter[(j, j)].max(0.0) / n).sqrt();
            if s == 0.0 {
                1.0
            } else {
                s
            }
        })
        .collect();
    let r = DMatrix::from_fn(d, d, |i, j| scatter[(i, j)] / (n * std[i] * std[j]));
    let xbar = cm.xbar();
    let mt = scaled_centered_means(cm, &xbar, &std);
    let tol2 = SVD_TOL * SVD_TOL;
    let chol = Chol::new(r.clone());
    let q = if let Some(ch) = chol.filter(|ch| smallest_eigenvalue(ch, d) > 100.0 * tol2) {
        ch.solve(&mt)
    } else {
        let eig = SymmetricEigen::new(r);
        let mut q = DMatrix::zeros(d, mt.ncols());
        for (i, &lam) in eig.eigenvalues.iter().enumerate() {
            if lam > 0.0 && lam.sqrt() > SVD_TOL {
                let v = eig.eigenvectors.column(i);
                let proj = v.transpose() * &mt;
                q += v * (proj / lam);
            }
        }
        q
    };
    finish_svd(cm, xbar, std, &mt, q)
}

/// Estimate of the smallest eigenvalue of `R = L L^T` by inverse iteration. It converges
/// fastest exactly when that eigenvalue is tiny (the case that matters), and the caller keeps
/// a factor-100 margin above `tol^2`, so a full-rank verdict never hides a component sklearn
/// would drop. The start vector is fixed, so the result is deterministic.
fn smallest_eigenvalue(ch: &Chol, d: usize) -> f64 {
    let mut x: Vec<f64> = (0..d)
        .map(|j| 1.0 + 0.37 * ((j * 7919) % 13) as f64)
        .collect();
    let n0 = dot4(&x, &x).sqrt();
    x.iter_mut().for_each(|v| *v /= n0);
    let mut y = vec![0.0; d];
    let mut lam = f64::INFINITY;
    for _ in 0..12 {
        y.copy_from_slice(&x);
        ch.solve_in_place(&mut y);
        let ry = dot4(&x, &y);
        if !(ry.is_finite() && ry > 0.0) {
            return 0.0;
        }
        lam = 1.0 / ry;
        let n = dot4(&y, &y).sqrt();
        for (xi, &yi) in x.iter_mut().zip(&y) {
            *xi = yi / n;
        }
    }
    lam
}

/// The svd solver on class-centred rows when features outnumber trials: eigenpairs of the
/// `n x n` Gram matrix give the same singular values and right singular vectors.
pub fn svd_from_centered_rows(cm: &ClassMeans, xc: &DMatrix<f64>) -> Result<LinearModel, LdaError> {
    let n = cm.n() as f64;
    let d = xc.ncols();
    let std: Vec<f64> = (0..d)
        .map(|j| {
            let s = (xc.column(j).norm_squared() / n).sqrt();
            if s == 0.0 {
                1.0
            } else {
                s
            }
        })
        .collect();
    let sn = (1.0 / n).sqrt();
    let xs = DMatrix::from_fn(xc.nrows(), d, |i, j| sn * xc[(i, j)] / std[j]);
    let g = &xs * xs.transpose();
    let eig = SymmetricEigen::new(g);
    let xbar = cm.xbar();
    let mt = scaled_centered_means(cm, &xbar, &std);
    let mut q = DMatrix::zeros(d, mt.ncols());
    for (i, &lam) in eig.eigenvalues.iter().enumerate() {
        if lam > 0.0 && lam.sqrt() > SVD_TOL {
            // Right singular vector v = X^T u / s; it contributes v v^T / s^2.
            let v = xs.transpose() * eig.eigenvectors.column(i) / lam.sqrt();
            let proj = v.transpose() * &mt;
            q += &v * (proj / lam);
        }
    }
    finish_svd(cm, xbar, std, &mt, q)
}

/// `((mu_k - xbar) / std)^T`, `d x K`.
fn scaled_centered_means(cm: &ClassMeans, xbar: &DVector<f64>, std: &[f64]) -> DMatrix<f64> {
    let k = cm.classes.len();
    DMatrix::from_fn(std.len(), k, |j, c| (cm.means[(c, j)] - xbar[j]) / std[j])
}

/// Steps 3 and 4 of the svd solver, given `q = R^+ mt` (`d x K`, in standardised units).
fn finish_svd(
    cm: &ClassMeans,
    xbar: DVector<f64>,
    std: Vec<f64>,
    mt: &DMatrix<f64>,
    q: DMatrix<f64>,
) -> Result<LinearModel, LdaError> {
    let k = cm.classes.len();
    let n = cm.n() as f64;
    let priors = cm.priors();
    let b = {
        let b = mt.transpose() * &q;
        (&b + b.transpose()) * 0.5
    };
    let fac = if k == 1 { 1.0 } else { 1.0 / (k as f64 - 1.0) };
    let a: Vec<f64> = priors.iter().map(|p| (n * p * fac).sqrt()).collect();
    let mbb = DMatrix::from_fn(k, k, |i, j| a[i] * b[(i, j)] * a[j]);
    let eig = SymmetricEigen::new(mbb);
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let s: Vec<f64> = order
        .iter()
        .map(|&i| eig.eigenvalues[i].max(0.0).sqrt())
        .collect();
    let s0 = s.first().copied().unwrap_or(0.0);
    // decision_k = sum_i (h . w_i) coef_i[k] - |coef_k|^2/2 + ln p_k, with h = q^T y~,
    // w_i = (a o u_i) / s_i, coef_i = B w_i.
    let mut l = DMatrix::<f64>::zeros(k, k);
    let mut bias: DVector<f64> = DVector::from_iterator(k, priors.iter().map(|p| p.ln()));
    for (rank, &i) in order.iter().enumerate() {
        // sklearn keeps S > tol * S[0]; a NaN must not count as kept.
        if s[rank].partial_cmp(&(SVD_TOL * s0)) != Some(std::cmp::Ordering::Greater) {
            continue;
        }
        let u = eig.eigenvectors.column(i);
        let w = DVector::from_fn(k, |c, _| a[c] * u[c] / s[rank]);
        let coef = &b * &w;
        l += &w * coef.transpose();
        for c in 0..k {
            bias[c] -= 0.5 * coef[c] * coef[c];
        }
    }
    let mut coef = q * l;
    for (j, sd) in std.iter().enumerate() {
        for c in 0..k {
            coef[(j, c)] /= sd;
        }
    }
    Ok(LinearModel {
        classes: cm.classes.clone(),
        center: xbar,
        coef,
        bias,
    })
}

/// sklearn's `solver='lsqr', shrinkage='auto'`.
fn lsqr_ledoit_wolf(x: &DMatrix<f64>, y: &[u8], cm: &ClassMeans) -> Result<LinearModel, LdaError> {
    let d = x.ncols();
    let priors = cm.priors();
    let mut cov = DMatrix::<f64>::zeros(d, d);
    for (k, &lab) in cm.classes.iter().enumerate() {
        let rows: Vec<usize> = (0..y.len()).filter(|&i| y[i] == lab).collect();
        let nc = rows.len() as f64;
        // StandardScaler: centre, divide by the population std (constant features keep 1).
        let mut z = x.select_rows(&rows);
        let mut scale = vec![1.0; d];
        #[allow(clippy::needless_range_loop)] // j indexes z's columns, the means and scale
        for j in 0..d {
            let mean = cm.means[(k, j)];
            let mut col = z.column_mut(j);
            col.add_scalar_mut(-mean);
            let var = col.norm_squared() / nc;
            let eps = f64::EPSILON;
            let bound = nc * eps * var + (nc * mean * eps).powi(2);
            if var > bound {
                scale[j] = var.sqrt();
                col /= scale[j];
            } else {
                col.fill(0.0);
            }
        }
        // Everything Ledoit-Wolf needs from emp = z^T z / nc without forming that d x d
        // matrix: trace(emp) = |z|_F^2 / nc and |emp|_F^2 = |z z^T|_F^2 / nc^2 (nc x nc).
        let trace = z.norm_squared() / nc;
        let mu = trace / d as f64;
        let beta_sum: f64 = z.row_iter().map(|r| r.norm_squared().powi(2)).sum();
        let delta_sum = (&z * z.transpose()).norm_squared() / (nc * nc);
        let shrinkage = if d == 1 {
            0.0
        } else {
            let beta = (beta_sum / nc - delta_sum) / (d as f64 * nc);
            let delta = (delta_sum - 2.0 * mu * trace + d as f64 * mu * mu) / d as f64;
            let beta = beta.min(delta);
            if beta == 0.0 {
                0.0
            } else {
                beta / delta
            }
        };
        // cov += p_k S ((1 - s) emp + s mu I) S with S = diag(scale): one GEMM of the
        // rescaled rows plus the diagonal.
        for (j, &sc) in scale.iter().enumerate() {
            let mut col = z.column_mut(j);
            col *= sc;
        }
        let zt = z.transpose();
        cov.gemm(priors[k] * (1.0 - shrinkage) / nc, &zt, &z, 1.0);
        for (j, &sc) in scale.iter().enumerate() {
            cov[(j, j)] += priors[k] * shrinkage * mu * sc * sc;
        }
    }
    // Exactly symmetric, as the d x d sum it replaces.
    for j in 1..d {
        for i in 0..j {
            let v = 0.5 * (cov[(i, j)] + cov[(j, i)]);
            cov[(i, j)] = v;
            cov[(j, i)] = v;
        }
    }
    let mt = cm.means.transpose();
    let coef = match Chol::new(cov.clone()) {
        Some(ch) => ch.solve(&mt),
        None => {
            let svd = cov.svd(true, true);
            let smax = svd.singular_values.max();
            svd.solve(&mt, f64::EPSILON * smax)
                .map_err(|e| LdaError::LeastSquares(e.to_string()))?
        }
    };
    let bias = DVector::from_fn(cm.classes.len(), |k, _| {
        -0.5 * cm.means.row(k).dot(&coef.column(k).transpose()) + priors[k].ln()
    });
    Ok(LinearModel {
        classes: cm.classes.clone(),
        center: DVector::zeros(d),
        coef,
        bias,
    })
}

/// Lower Cholesky factor `A = L L^T` of a symmetric positive definite matrix, computed
/// blocked: the diagonal block and the panel below it are factored column by column
/// (contiguous axpys), the trailing lower triangle is updated with GEMMs (matrixmultiply, via
/// nalgebra). nalgebra's own factorisation is unblocked (one axpy per pair of columns) and
/// was most of the LDA time at a few hundred features and impractical at a few thousand.
struct Chol {
    /// Column-major `n x n`; the lower triangle holds `L`, the strict upper part is zero.
    l: DMatrix<f64>,
}

/// Columns per block: the panel work is `n^2 NB / 4`, the GEMM share grows with `NB`; 32
/// measured best across 231 (FC, 22 channels) and 2016 (FC, 64 channels) features.
const CHOL_BLOCK: usize = 32;

impl Chol {
    /// `None` when a pivot is not positive and finite (the matrix is not numerically SPD).
    fn new(mut a: DMatrix<f64>) -> Option<Chol> {
        let n = a.nrows();
        if a.ncols() != n {
            return None;
        }
        let mut k0 = 0;
        while k0 < n {
            let k1 = (k0 + CHOL_BLOCK).min(n);
            if !panel(a.as_mut_slice(), n, k0, k1) {
                return None;
            }
            if k1 < n {
                // A22 -= P P^T, lower block columns only; P = L[k1.., k0..k1].
                let m = n - k1;
                let p = a.view((k1, k0), (m, k1 - k0)).into_owned();
                let pt = p.transpose();
                let mut j0 = 0;
                while j0 < m {
                    let j1 = (j0 + CHOL_BLOCK).min(m);
                    let mut target = a.view_mut((k1 + j0, k1 + j0), (m - j0, j1 - j0));
                    target.gemm(
                        -1.0,
                        &p.view((j0, 0), (m - j0, k1 - k0)),
                        &pt.view((0, j0), (k1 - k0, j1 - j0)),
                        1.0,
                    );
                    j0 = j1;
                }
            }
            k0 = k1;
        }
        for j in 1..n {
            for i in 0..j {
                a[(i, j)] = 0.0;
            }
        }
        Some(Chol { l: a })
    }

    /// Solve `A x = b` in place.
    fn solve_in_place(&self, x: &mut [f64]) {
        let (n, l) = (self.l.nrows(), self.l.as_slice());
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, the one feature the function is compiled for.
            unsafe { solve_avx2(l, n, x) };
            return;
        }
        solve_body(l, n, x);
    }

    fn solve(&self, b: &DMatrix<f64>) -> DMatrix<f64> {
        let mut x = b.clone();
        let n = x.nrows().max(1);
        for col in x.as_mut_slice().chunks_exact_mut(n) {
            self.solve_in_place(col);
        }
        x
    }
}

// The two hot loops of the Cholesky path (the panel factorisation and the triangular solves of
// the inverse iteration) are compiled a second time for AVX2 and picked at run time. AVX2
// without FMA only widens the vectors: every lane does the same operations in the same order
// (Rust never contracts a * b + c), so both versions give the same bits on every x86-64 CPU.

/// The columns `k0..k1` of the blocked Cholesky factorisation of the column-major `n x n`
/// matrix `data` (lower triangle), after the updates from the columns before `k0`. `false`
/// when a pivot is not positive and finite.
fn panel(data: &mut [f64], n: usize, k0: usize, k1: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, the one feature the function is compiled for.
        return unsafe { panel_avx2(data, n, k0, k1) };
    }
    panel_body(data, n, k0, k1)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn panel_avx2(data: &mut [f64], n: usize, k0: usize, k1: usize) -> bool {
    panel_body(data, n, k0, k1)
}

#[inline(always)]
fn panel_body(data: &mut [f64], n: usize, k0: usize, k1: usize) -> bool {
    for j in k0..k1 {
        let (left, right) = data.split_at_mut(j * n);
        let col_j = &mut right[j..n];
        for p in k0..j {
            let col_p = &left[p * n + j..p * n + n];
            let f = col_p[0];
            for (y, &x) in col_j.iter_mut().zip(col_p) {
                *y -= f * x;
            }
        }
        let piv = col_j[0];
        if !(piv > 0.0 && piv.is_finite()) {
            return false;
        }
        let dj = piv.sqrt();
        col_j[0] = dj;
        let inv = 1.0 / dj;
        for y in &mut col_j[1..] {
            *y *= inv;
        }
    }
    true
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn solve_avx2(l: &[f64], n: usize, x: &mut [f64]) {
    solve_body(l, n, x);
}

/// `L L^T x = b` in place, `l` the column-major `n x n` factor.
#[inline(always)]
fn solve_body(l: &[f64], n: usize, x: &mut [f64]) {
    // L y = b: column-oriented, one contiguous axpy per column.
    for j in 0..n {
        let col = &l[j * n + j..(j + 1) * n];
        let (head, tail) = x.split_at_mut(j + 1);
        let yj = head[j] / col[0];
        head[j] = yj;
        for (t, &c) in tail.iter_mut().zip(&col[1..]) {
            *t -= yj * c;
        }
    }
    // L^T x = y: one contiguous dot product per column.
    for j in (0..n).rev() {
        let col = &l[j * n + j..(j + 1) * n];
        let dot = dot4(&col[1..], &x[j + 1..]);
        x[j] = (x[j] - dot) / col[0];
    }
}

/// Dot product with four independent accumulators (it vectorises; one running sum does not).
#[inline(always)]
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let ca = a.chunks_exact(4);
    let cb = b.chunks_exact(4);
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

#[cfg(test)]
mod tests;

#[cfg(all(test, target_arch = "x86_64"))]
mod avx2_tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn avx2_paths_give_the_same_bits_as_the_portable_ones() {
        if !std::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut r = copilot_protocol::seed::rng(11);
        let n = 75;
        let b = DMatrix::<f64>::from_fn(n, n + 9, |_, _| r.random::<f64>() - 0.5);
        let a = &b * b.transpose();
        let (mut p1, mut p2) = (a.clone(), a.clone());
        for k0 in (0..n).step_by(CHOL_BLOCK) {
            let k1 = (k0 + CHOL_BLOCK).min(n);
            assert!(panel_body(p1.as_mut_slice(), n, k0, k1));
            // SAFETY: AVX2 is present (checked above).
            assert!(unsafe { panel_avx2(p2.as_mut_slice(), n, k0, k1) });
        }
        let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(p1.as_slice()), bits(p2.as_slice()));
        let ch = Chol::new(a).unwrap();
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let (mut x1, mut x2) = (rhs.clone(), rhs);
        solve_body(ch.l.as_slice(), n, &mut x1);
        // SAFETY: as above.
        unsafe { solve_avx2(ch.l.as_slice(), n, &mut x2) };
        assert_eq!(bits(&x1), bits(&x2));
    }
}

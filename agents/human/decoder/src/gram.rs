//! The channel cross-products of one trial, `g[i][j] = x_i . x_j` for `i < j`: the kernel of
//! the FC features.
//!
//! A general GEMM (`X X^T`) computes both triangles and pads 22 channels to its register
//! tiles. On x86-64 CPUs with AVX2 and FMA (checked at run time) this kernel computes 3 x 3
//! tiles of channel pairs on or above the diagonal only, each tile accumulating four samples
//! per step in nine independent vector registers: a little over half the multiply-adds, no
//! packing. Elsewhere the GEMM of `matrixmultiply` (which picks its own kernels at run time)
//! does the work. The two differ in rounding only.

/// `g[i * n_ch + j] = x_i . x_j` for every `i < j`, `x` channel-major (`n_ch` rows of `s`
/// samples). Other entries of `g` may be overwritten.
pub fn upper_cross_products(x: &[f64], n_ch: usize, s: usize, g: &mut [f64]) {
    assert!(x.len() >= n_ch * s && g.len() >= n_ch * n_ch);
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has both features the function is compiled for (checked above),
        // and the sizes it relies on are asserted above.
        unsafe { upper_fma(x, n_ch, s, g) };
        return;
    }
    gemm(x, n_ch, s, g);
}

/// `g = X X^T` (both triangles) as one GEMM straight on the buffer, the second operand being
/// the same memory read with swapped strides. matrixmultiply is called directly because
/// nalgebra's small-matrix fallback mishandles views with a non-unit row stride.
fn gemm(x: &[f64], n_ch: usize, s: usize, g: &mut [f64]) {
    assert!(x.len() >= n_ch * s && g.len() >= n_ch * n_ch);
    // SAFETY: A = x as n_ch x s (row stride s, column stride 1) and B = x^T as s x n_ch (row
    // stride 1, column stride s) read at most x[(n_ch - 1) * s + s - 1] < n_ch * s <= x.len();
    // C = g as n_ch x n_ch (row stride n_ch) writes at most g[n_ch^2 - 1]; both bounds are
    // asserted above, and C does not overlap A/B (distinct borrows).
    unsafe {
        matrixmultiply::dgemm(
            n_ch,
            s,
            n_ch,
            1.0,
            x.as_ptr(),
            s as isize,
            1,
            x.as_ptr(),
            1,
            s as isize,
            0.0,
            g.as_mut_ptr(),
            n_ch as isize,
            1,
        );
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA; `x.len() >= n_ch * s` and `g.len() >= n_ch * n_ch`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn upper_fma(x: &[f64], n_ch: usize, s: usize, g: &mut [f64]) {
    use std::arch::x86_64::{
        _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    const T: usize = 3;
    let blocks = n_ch.div_ceil(T);
    let body = s - s % 4;
    let p = x.as_ptr();
    for bi in 0..blocks {
        for bj in bi..blocks {
            // A partial last block repeats its last channel; the repeats are not written.
            let ci: [usize; T] = std::array::from_fn(|t| (bi * T + t).min(n_ch - 1));
            let cj: [usize; T] = std::array::from_fn(|t| (bj * T + t).min(n_ch - 1));
            // SAFETY: every row start c * s with c < n_ch, and every load reads 4 values at
            // offsets k..k+4 <= body <= s inside that row, so all reads stay in x.
            let acc = unsafe {
                let (a0, a1, a2) = (p.add(ci[0] * s), p.add(ci[1] * s), p.add(ci[2] * s));
                let (b0, b1, b2) = (p.add(cj[0] * s), p.add(cj[1] * s), p.add(cj[2] * s));
                let mut c = [_mm256_setzero_pd(); T * T];
                let mut k = 0;
                while k < body {
                    let (x0, x1, x2) = (
                        _mm256_loadu_pd(a0.add(k)),
                        _mm256_loadu_pd(a1.add(k)),
                        _mm256_loadu_pd(a2.add(k)),
                    );
                    let (y0, y1, y2) = (
                        _mm256_loadu_pd(b0.add(k)),
                        _mm256_loadu_pd(b1.add(k)),
                        _mm256_loadu_pd(b2.add(k)),
                    );
                    c[0] = _mm256_fmadd_pd(x0, y0, c[0]);
                    c[1] = _mm256_fmadd_pd(x0, y1, c[1]);
                    c[2] = _mm256_fmadd_pd(x0, y2, c[2]);
                    c[3] = _mm256_fmadd_pd(x1, y0, c[3]);
                    c[4] = _mm256_fmadd_pd(x1, y1, c[4]);
                    c[5] = _mm256_fmadd_pd(x1, y2, c[5]);
                    c[6] = _mm256_fmadd_pd(x2, y0, c[6]);
                    c[7] = _mm256_fmadd_pd(x2, y1, c[7]);
                    c[8] = _mm256_fmadd_pd(x2, y2, c[8]);
                    k += 4;
                }
                let mut out = [[0.0f64; 4]; T * T];
                for (o, v) in out.iter_mut().zip(c) {
                    _mm256_storeu_pd(o.as_mut_ptr(), v);
                }
                out
            };
            for ii in 0..T {
                for jj in 0..T {
                    let (i, j) = (ci[ii], cj[jj]);
                    if bi * T + ii >= n_ch || bj * T + jj >= n_ch || i >= j {
                        continue;
                    }
                    let v = &acc[ii * T + jj];
                    let mut sum = (v[0] + v[2]) + (v[1] + v[3]);
                    let (ra, rb) = (&x[i * s..(i + 1) * s], &x[j * s..(j + 1) * s]);
                    for kk in body..s {
                        sum = ra[kk].mul_add(rb[kk], sum);
                    }
                    g[i * n_ch + j] = sum;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f64], n_ch: usize, s: usize) -> Vec<f64> {
        let mut g = vec![0.0; n_ch * n_ch];
        for i in 0..n_ch {
            for j in 0..n_ch {
                g[i * n_ch + j] = (0..s).map(|k| x[i * s + k] * x[j * s + k]).sum();
            }
        }
        g
    }

    #[test]
    fn matches_the_naive_sums_for_every_tile_shape_and_tail() {
        let mut r = copilot_protocol::seed::rng(3);
        for n_ch in [2usize, 3, 4, 5, 7, 22] {
            for s in [1usize, 3, 4, 9, 750] {
                let x: Vec<f64> = (0..n_ch * s)
                    .map(|_| rand::Rng::random::<f64>(&mut r) - 0.5)
                    .collect();
                let want = naive(&x, n_ch, s);
                let mut g = vec![f64::NAN; n_ch * n_ch];
                upper_cross_products(&x, n_ch, s, &mut g);
                let mut fallback = vec![f64::NAN; n_ch * n_ch];
                gemm(&x, n_ch, s, &mut fallback);
                for i in 0..n_ch {
                    for j in 0..n_ch {
                        let k = i * n_ch + j;
                        let tol = 1e-12 * s as f64;
                        assert!((fallback[k] - want[k]).abs() < tol);
                        if i < j {
                            assert!((g[k] - want[k]).abs() < tol, "{n_ch}x{s} ({i},{j})");
                        }
                    }
                }
            }
        }
    }
}

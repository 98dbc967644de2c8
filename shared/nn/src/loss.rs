//! Losses: each returns the batch-mean loss and writes its gradient with respect to the
//! network output into `grad` (same shape as the output, `batch x outputs`).

use nalgebra::DMatrix;

/// Mean squared error of a one-output network: `mean_j (y_j - t_j)^2`.
pub fn mse(y: &DMatrix<f32>, target: &[f32], grad: &mut DMatrix<f32>) -> f32 {
    let n = y.nrows();
    debug_assert_eq!(y.ncols(), 1);
    let scale = 2.0 / n as f32;
    let mut loss = 0.0;
    for ((g, &p), &t) in grad.as_mut_slice().iter_mut().zip(y.as_slice()).zip(target) {
        let e = p - t;
        loss += e * e;
        *g = scale * e;
    }
    loss / n as f32
}

/// Mean squared error on one chosen output per sample (a Q-network's taken action):
/// `mean_j (y[j, a_j] - t_j)^2`; the other outputs get zero gradient.
pub fn mse_selected(
    y: &DMatrix<f32>,
    chosen: &[usize],
    target: &[f32],
    grad: &mut DMatrix<f32>,
) -> f32 {
    selected(y, chosen, target, grad, |e| (e * e, 2.0 * e))
}

/// Huber loss (smooth L1 with threshold `delta`) on one chosen output per sample.
pub fn huber_selected(
    y: &DMatrix<f32>,
    chosen: &[usize],
    target: &[f32],
    delta: f32,
    grad: &mut DMatrix<f32>,
) -> f32 {
    selected(y, chosen, target, grad, |e| {
        if e.abs() <= delta {
            (0.5 * e * e, e)
        } else {
            (delta * (e.abs() - 0.5 * delta), delta * e.signum())
        }
    })
}

fn selected(
    y: &DMatrix<f32>,
    chosen: &[usize],
    target: &[f32],
    grad: &mut DMatrix<f32>,
    f: impl Fn(f32) -> (f32, f32),
) -> f32 {
    let n = y.nrows();
    let inv = 1.0 / n as f32;
    grad.fill(0.0);
    let g = grad.as_mut_slice();
    let ys = y.as_slice();
    let mut loss = 0.0;
    for j in 0..n {
        let idx = chosen[j] * n + j;
        let (l, d) = f(ys[idx] - target[j]);
        loss += l;
        g[idx] = d * inv;
    }
    loss * inv
}

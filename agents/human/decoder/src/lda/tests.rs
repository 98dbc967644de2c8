use super::*;
use rand::Rng;
use rand_distr_free::normal;

/// Box-Muller without an extra dependency.
mod rand_distr_free {
    use rand::Rng;
    pub fn normal(r: &mut impl Rng) -> f64 {
        let u1: f64 = r.random_range(1e-12..1.0);
        let u2: f64 = r.random();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

fn blobs(n_per: usize, d: usize, sep: f64, seed: u64) -> (DMatrix<f64>, Vec<u8>) {
    let mut r = copilot_protocol::seed::rng(seed);
    let n = 4 * n_per;
    let mut x = DMatrix::zeros(n, d);
    let mut y = Vec::new();
    for i in 0..n {
        let c = (i % 4) as u8;
        y.push(c);
        for j in 0..d {
            let shift = if j % 4 == c as usize { sep } else { 0.0 };
            x[(i, j)] = normal(&mut r) + shift + 0.3 * j as f64;
        }
    }
    // Correlate features a little so the covariance is not diagonal.
    for i in 0..n {
        for j in 1..d {
            x[(i, j)] += 0.5 * x[(i, j - 1)];
        }
    }
    let _ = r.random::<u8>();
    (x, y)
}

#[test]
fn primal_and_dual_svd_paths_agree() {
    let (x, y) = blobs(30, 12, 1.5, 1);
    let cm = ClassMeans::from_rows(&x, &y).unwrap();
    let xc = class_centered(&x, &y, &cm);
    let a = svd_from_scatter(&cm, &(xc.transpose() * &xc)).unwrap();
    let b = svd_from_centered_rows(&cm, &xc).unwrap();
    for i in 0..x.nrows() {
        let row: Vec<f64> = x.row(i).iter().copied().collect();
        let (pa, pb) = (a.predict_proba(&row), b.predict_proba(&row));
        for k in 0..4 {
            assert!((pa[k] - pb[k]).abs() < 1e-9, "{pa:?} {pb:?}");
        }
    }
}

#[test]
fn rank_deficient_within_class_takes_the_eigen_path() {
    // A duplicated feature makes R singular: the Cholesky test fails and the
    // pseudo-inverse must give the same posteriors as without the duplicate.
    let (x, y) = blobs(25, 6, 1.0, 2);
    let dup = DMatrix::from_fn(x.nrows(), 7, |i, j| x[(i, j.min(5))]);
    let a = fit(&x, &y, Solver::Svd).unwrap();
    let b = fit(&dup, &y, Solver::Svd).unwrap();
    for i in 0..x.nrows() {
        let r1: Vec<f64> = x.row(i).iter().copied().collect();
        let r2: Vec<f64> = dup.row(i).iter().copied().collect();
        let (pa, pb) = (a.predict_proba(&r1), b.predict_proba(&r2));
        for k in 0..4 {
            assert!((pa[k] - pb[k]).abs() < 1e-7, "{pa:?} {pb:?}");
        }
    }
}

#[test]
fn separable_blobs_are_classified_and_posteriors_sum_to_one() {
    let (x, y) = blobs(40, 8, 4.0, 3);
    for solver in [Solver::Svd, Solver::LsqrLedoitWolf] {
        let m = fit(&x, &y, solver).unwrap();
        let mut correct = 0;
        for (i, &yi) in y.iter().enumerate() {
            let row: Vec<f64> = x.row(i).iter().copied().collect();
            let p = m.predict_proba(&row);
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let arg = (0..4).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap();
            correct += usize::from(arg == yi as usize);
        }
        assert!(
            correct as f64 > 0.95 * x.nrows() as f64,
            "{solver:?} {correct}"
        );
    }
}

#[test]
fn blocked_cholesky_matches_nalgebra_across_block_edges() {
    let mut r = copilot_protocol::seed::rng(11);
    for n in [1, 5, 31, 32, 33, 150] {
        let b = DMatrix::from_fn(n, n + 3, |_, _| normal(&mut r));
        let a = &b * b.transpose() + DMatrix::identity(n, n) * 0.1;
        let ch = Chol::new(a.clone()).unwrap();
        let reference = a.clone().cholesky().unwrap();
        let diff = (&ch.l - reference.l()).abs().max();
        assert!(diff < 1e-10 * a.abs().max(), "{n}: {diff}");
        let rhs = DMatrix::from_fn(n, 3, |_, _| normal(&mut r));
        let x = ch.solve(&rhs);
        assert!((&a * &x - &rhs).abs().max() < 1e-9, "{n}");
    }
    let mut indefinite = DMatrix::<f64>::identity(70, 70);
    indefinite[(68, 68)] = -1.0;
    assert!(Chol::new(indefinite).is_none());
    assert!(Chol::new(DMatrix::from_element(3, 3, f64::NAN)).is_none());
}

#[test]
fn invalid_training_sets_are_errors() {
    let x = DMatrix::from_row_slice(3, 1, &[1.0, 2.0, 3.0]);
    assert!(fit(&x, &[0, 0, 0], Solver::Svd).is_err());
    assert!(fit(&x, &[0, 0, 1], Solver::Svd)
        .unwrap_err()
        .to_string()
        .contains("class 1"));
    assert_eq!(
        fit(&x, &[0, 0], Solver::Svd).err(),
        Some(LdaError::LabelCount { rows: 3, labels: 2 })
    );
    assert_eq!(
        fit(&x, &[0, 0, 0], Solver::Svd).err(),
        Some(LdaError::TooFewClasses(1))
    );
}

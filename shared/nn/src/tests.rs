use super::loss::{huber_selected, mse, mse_selected};
use super::*;
use nalgebra::DMatrix;
use rand::Rng;

fn rng(seed: u64) -> copilot_protocol::seed::ChaCha8Rng {
    copilot_protocol::seed::rng(seed)
}

/// `features` x `batch` random inputs, laid out as the networks take them (`batch x features`).
fn random_batch(features: usize, batch: usize, seed: u64) -> DMatrix<f32> {
    let mut r = rng(seed);
    DMatrix::from_fn(batch, features, |_, _| r.random_range(-1.0..1.0))
}

/// Loss and its analytic gradients (parameters and input) for `net` on `x`.
fn analytic(
    net: &Mlp,
    x: &DMatrix<f32>,
    loss: &dyn Fn(&DMatrix<f32>, &mut DMatrix<f32>) -> f32,
) -> (f32, MlpGrads, DMatrix<f32>) {
    let mut ws = Workspace::new(net, x.nrows());
    ws.input_mut().copy_from(x);
    net.forward(&mut ws);
    let (y, g) = ws.output_and_grad();
    let l = loss(y, g);
    let mut grads = MlpGrads::zeros_like(net);
    net.backward(&mut ws, &mut grads, true);
    (l, grads, ws.d_input().clone())
}

fn loss_value(
    net: &Mlp,
    x: &DMatrix<f32>,
    loss: &dyn Fn(&DMatrix<f32>, &mut DMatrix<f32>) -> f32,
) -> f64 {
    let mut ws = Workspace::new(net, x.nrows());
    ws.input_mut().copy_from(x);
    net.forward(&mut ws);
    let (y, g) = ws.output_and_grad();
    f64::from(loss(y, g))
}

fn close(num: f64, ana: f64, what: &str) {
    let tol = 2e-2 * num.abs().max(ana.abs()) + 1e-3;
    assert!(
        (num - ana).abs() <= tol,
        "{what}: numeric {num} vs analytic {ana}"
    );
}

/// Compare a central difference with the analytic value, unless the two one-sided differences
/// disagree (a ReLU kink lies within `eps`, where no finite difference is meaningful).
/// Returns whether the entry was compared.
fn check_entry(base: f64, up: f64, down: f64, eps: f64, ana: f64, what: &str) -> bool {
    let (fwd, bwd) = ((up - base) / eps, (base - down) / eps);
    if (fwd - bwd).abs() > 0.05 * fwd.abs().max(bwd.abs()) + 2e-3 {
        return false;
    }
    close((up - down) / (2.0 * eps), ana, what);
    true
}

/// Central finite differences for every weight, bias and input entry.
fn check_gradients(
    mut net: Mlp,
    x: DMatrix<f32>,
    loss: &dyn Fn(&DMatrix<f32>, &mut DMatrix<f32>) -> f32,
) {
    let eps = 1e-3f32;
    let (_, grads, dx) = analytic(&net, &x, loss);
    let base = loss_value(&net, &x, loss);
    let e = f64::from(eps);
    let (mut checked, mut compared) = (0, 0);
    for l in 0..net.layers().len() {
        for i in 0..net.layers()[l].w.len() {
            let orig = net.layers()[l].w.as_slice()[i];
            net.layers_mut()[l].w.as_mut_slice()[i] = orig + eps;
            let up = loss_value(&net, &x, loss);
            net.layers_mut()[l].w.as_mut_slice()[i] = orig - eps;
            let down = loss_value(&net, &x, loss);
            net.layers_mut()[l].w.as_mut_slice()[i] = orig;
            compared += usize::from(check_entry(
                base,
                up,
                down,
                e,
                f64::from(grads.w[l].as_slice()[i]),
                &format!("layer {l} w[{i}]"),
            ));
            checked += 1;
        }
        for i in 0..net.layers()[l].b.len() {
            let orig = net.layers()[l].b[i];
            net.layers_mut()[l].b[i] = orig + eps;
            let up = loss_value(&net, &x, loss);
            net.layers_mut()[l].b[i] = orig - eps;
            let down = loss_value(&net, &x, loss);
            net.layers_mut()[l].b[i] = orig;
            compared += usize::from(check_entry(
                base,
                up,
                down,
                e,
                f64::from(grads.b[l][i]),
                &format!("layer {l} b[{i}]"),
            ));
            checked += 1;
        }
    }
    let mut xp = x.clone();
    for i in 0..x.len() {
        let orig = x.as_slice()[i];
        xp.as_mut_slice()[i] = orig + eps;
        let up = loss_value(&net, &xp, loss);
        xp.as_mut_slice()[i] = orig - eps;
        let down = loss_value(&net, &xp, loss);
        xp.as_mut_slice()[i] = orig;
        compared += usize::from(check_entry(
            base,
            up,
            down,
            e,
            f64::from(dx.as_slice()[i]),
            &format!("input[{i}]"),
        ));
        checked += 1;
    }
    assert_eq!(checked, net.num_params() + x.len());
    // Only the rare entries straddling a kink may be skipped.
    assert!(
        compared * 20 >= checked * 19,
        "compared {compared} of {checked}"
    );
    // The check must have looked at non-trivial gradients.
    assert!(grads.w.iter().any(|g| g.amax() > 1e-3));
}

#[test]
fn gradients_of_every_output_activation_under_mse() {
    for (k, act) in [Activation::Identity, Activation::Tanh, Activation::Relu]
        .into_iter()
        .enumerate()
    {
        let net = Mlp::new(
            &[3, 5, 4, 1],
            Activation::Relu,
            act,
            &mut rng(10 + k as u64),
        )
        .unwrap();
        let x = random_batch(3, 6, 20 + k as u64);
        // A positive bias keeps the ReLU output unit active so its gradient is exercised.
        let mut net = net;
        if act == Activation::Relu {
            net.layers_mut()[2].b[0] = 1.0;
        }
        let t: Vec<f32> = (0..6).map(|j| 0.3 * j as f32 - 0.7).collect();
        check_gradients(net, x, &move |y, g| mse(y, &t, g));
    }
}

#[test]
fn gradients_of_tanh_hidden_layers() {
    let net = Mlp::new(
        &[4, 6, 3, 2],
        Activation::Tanh,
        Activation::Identity,
        &mut rng(3),
    )
    .unwrap();
    let x = random_batch(4, 5, 4);
    let chosen = vec![0, 1, 1, 0, 1];
    let t = vec![0.5, -0.5, 0.2, 1.0, 0.0];
    check_gradients(net, x, &move |y, g| mse_selected(y, &chosen, &t, g));
}

#[test]
fn gradients_of_selected_losses() {
    let net = Mlp::new(
        &[4, 16, 8, 4],
        Activation::Relu,
        Activation::Identity,
        &mut rng(5),
    )
    .unwrap();
    let x = random_batch(4, 7, 6);
    let chosen = vec![0, 3, 2, 1, 1, 0, 3];
    // Targets both near and far from the outputs so the Huber loss uses both of its pieces.
    let t = vec![0.1, -2.0, 0.05, 3.0, -0.1, 0.0, 1.5];
    let (c2, t2) = (chosen.clone(), t.clone());
    check_gradients(net.clone(), x.clone(), &move |y, g| {
        mse_selected(y, &c2, &t2, g)
    });
    check_gradients(net, x, &move |y, g| huber_selected(y, &chosen, &t, 0.5, g));
}

#[test]
fn gradient_through_a_chained_critic_reaches_the_actor() {
    // TD3's actor loss: -mean Q(s, mu(s)), back-propagated through the critic's input.
    let actor = Mlp::new(
        &[4, 16, 8, 4],
        Activation::Relu,
        Activation::Tanh,
        &mut rng(7),
    )
    .unwrap();
    let critic = Mlp::new(
        &[8, 16, 8, 1],
        Activation::Relu,
        Activation::Identity,
        &mut rng(8),
    )
    .unwrap();
    let s = random_batch(4, 5, 9);
    let q_of = |actor: &Mlp| -> (f64, MlpGrads) {
        let mut wa = Workspace::new(actor, 5);
        wa.input_mut().copy_from(&s);
        actor.forward(&mut wa);
        let mut wc = Workspace::new(&critic, 5);
        for j in 0..5 {
            for i in 0..4 {
                wc.input_mut()[(j, i)] = s[(j, i)];
                wc.input_mut()[(j, 4 + i)] = wa.output()[(j, i)];
            }
        }
        critic.forward(&mut wc);
        let loss = -wc.output().sum() / 5.0;
        wc.d_output_mut().fill(-1.0 / 5.0);
        let mut gc = MlpGrads::zeros_like(&critic);
        critic.backward(&mut wc, &mut gc, true);
        for j in 0..5 {
            for i in 0..4 {
                wa.d_output_mut()[(j, i)] = wc.d_input()[(j, 4 + i)];
            }
        }
        let mut ga = MlpGrads::zeros_like(actor);
        actor.backward(&mut wa, &mut ga, false);
        (f64::from(loss), ga)
    };
    let (_, ga) = q_of(&actor);
    let eps = 1e-3;
    let mut a = actor.clone();
    for l in 0..3 {
        for i in 0..a.layers()[l].w.len() {
            let orig = a.layers()[l].w.as_slice()[i];
            a.layers_mut()[l].w.as_mut_slice()[i] = orig + eps;
            let up = q_of(&a).0;
            a.layers_mut()[l].w.as_mut_slice()[i] = orig - eps;
            let down = q_of(&a).0;
            a.layers_mut()[l].w.as_mut_slice()[i] = orig;
            close(
                (up - down) / (2.0 * f64::from(eps)),
                f64::from(ga.w[l].as_slice()[i]),
                "actor w",
            );
        }
    }
}

#[test]
fn adam_matches_hand_computed_steps() {
    let mut net = Mlp::new(
        &[1, 1],
        Activation::Identity,
        Activation::Identity,
        &mut rng(0),
    )
    .unwrap();
    net.layers_mut()[0].w[(0, 0)] = 0.5;
    net.layers_mut()[0].b[0] = -0.2;
    let cfg = AdamConfig {
        lr: 0.01,
        ..AdamConfig::default()
    };
    let mut adam = Adam::new(&net, cfg);
    let mut g = MlpGrads::zeros_like(&net);
    g.w[0][(0, 0)] = 0.1;
    g.b[0][0] = -0.3;
    adam.step(&mut net, &g);
    // Step 1: m_hat = g, v_hat = g^2, so each parameter moves by lr * sign(g).
    assert!((net.layers()[0].w[(0, 0)] - 0.49).abs() < 1e-6);
    assert!((net.layers()[0].b[0] - (-0.19)).abs() < 1e-6);
    g.w[0][(0, 0)] = 0.2;
    adam.step(&mut net, &g);
    // Step 2 by hand: m = 0.9*0.01 + 0.1*0.2 = 0.029, v = 0.999*1e-5 + 0.001*0.04 = 4.999e-5,
    // m_hat = 0.029 / 0.19, v_hat = 4.999e-5 / 0.001999.
    let m_hat = 0.029f64 / 0.19;
    let v_hat = 4.999e-5f64 / (1.0 - 0.999f64 * 0.999);
    let expected = 0.49 - 0.01 * m_hat / (v_hat.sqrt() + 1e-8);
    assert!(
        (f64::from(net.layers()[0].w[(0, 0)]) - expected).abs() < 1e-6,
        "{expected}"
    );
    assert_eq!(adam.steps(), 2);
}

#[test]
fn tiny_regression_converges() {
    let mut r = rng(11);
    let n = 64;
    let x = DMatrix::from_fn(n, 2, |_, _| r.random_range(-1.0f32..1.0));
    let t: Vec<f32> = (0..n)
        .map(|j| 0.5 * x[(j, 0)] - x[(j, 1)] * x[(j, 1)] + 0.3)
        .collect();
    let mut net = Mlp::new(
        &[2, 16, 8, 1],
        Activation::Relu,
        Activation::Identity,
        &mut rng(12),
    )
    .unwrap();
    let mut adam = Adam::new(
        &net,
        AdamConfig {
            lr: 1e-2,
            ..AdamConfig::default()
        },
    );
    let mut ws = Workspace::new(&net, n);
    ws.input_mut().copy_from(&x);
    let mut grads = MlpGrads::zeros_like(&net);
    let mut first = None;
    let mut last = 0.0;
    for _ in 0..1500 {
        net.forward(&mut ws);
        let (y, g) = ws.output_and_grad();
        last = mse(y, &t, g);
        first.get_or_insert(last);
        net.backward(&mut ws, &mut grads, false);
        adam.step(&mut net, &grads);
    }
    let first = first.unwrap();
    assert!(first > 0.05, "{first}");
    assert!(last < 3e-3, "loss {first} -> {last}");
}

#[test]
fn params_round_trip_and_bad_params_are_rejected() {
    let net = Mlp::new(
        &[4, 16, 8, 4],
        Activation::Relu,
        Activation::Tanh,
        &mut rng(1),
    )
    .unwrap();
    let p = net.to_params();
    assert_eq!(Mlp::from_params(&p).unwrap(), net);
    assert_eq!(net.sizes(), vec![4, 16, 8, 4]);
    let mut bad = p.clone();
    bad.layers[1].w.pop();
    assert!(matches!(Mlp::from_params(&bad), Err(NnError::Shape(_))));
    let mut bad = p.clone();
    bad.layers[2].inputs = 7;
    bad.layers[2].w = vec![0.0; 28];
    assert!(Mlp::from_params(&bad).is_err());
    let mut bad = p;
    bad.layers[0].b[0] = f32::NAN;
    assert_eq!(Mlp::from_params(&bad), Err(NnError::NonFinite { layer: 0 }));
    assert!(Mlp::new(&[4], Activation::Relu, Activation::Tanh, &mut rng(1)).is_err());
}

#[test]
fn soft_update_moves_towards_the_source() {
    let src = Mlp::new(
        &[2, 3, 1],
        Activation::Relu,
        Activation::Identity,
        &mut rng(1),
    )
    .unwrap();
    let mut dst = Mlp::new(
        &[2, 3, 1],
        Activation::Relu,
        Activation::Identity,
        &mut rng(2),
    )
    .unwrap();
    let before = dst.layers()[0].w[(1, 1)];
    dst.soft_update_from(&src, 0.25);
    let expect = 0.75 * before + 0.25 * src.layers()[0].w[(1, 1)];
    assert!((dst.layers()[0].w[(1, 1)] - expect).abs() < 1e-7);
    dst.soft_update_from(&src, 1.0);
    for (a, b) in dst.layers().iter().zip(src.layers()) {
        assert!((&a.w - &b.w).amax() < 1e-6 && (&a.b - &b.b).amax() < 1e-6);
    }
}

#[test]
fn weights_whose_dimensions_overflow_are_a_decode_error() {
    // Regression: `Mlp`'s checked deserialisation (the TD3, DQN and blocker weight
    // payloads) computed `inputs * outputs` of the stored layer unchecked: 2^32 x 2^32
    // overflowed ("attempt to multiply with overflow") instead of failing the decode.
    use copilot_protocol::artifact::{decode, encode, ArtifactError};
    use std::path::Path;
    let p = MlpParams {
        layers: vec![LayerParams {
            inputs: 1 << 32,
            outputs: 1 << 32,
            act: Activation::Relu,
            w: vec![],
            b: vec![0.0],
        }],
    };
    let bytes = encode(*b"TD3W", 1, &p).unwrap();
    let e = decode::<Mlp>(Path::new("w.bin"), *b"TD3W", 1, &bytes).unwrap_err();
    assert!(
        matches!(&e, ArtifactError::Decode { detail, .. } if detail.contains("more than 2^64")),
        "{e}"
    );
}

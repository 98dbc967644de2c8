//! Adam (Kingma & Ba 2015) with PyTorch's update rule and defaults.

use super::mlp::{Mlp, MlpGrads};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 3e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Optimiser state for one network: first and second moments and the step count.
#[derive(Debug, Clone)]
pub struct Adam {
    pub cfg: AdamConfig,
    m: MlpGrads,
    v: MlpGrads,
    t: u64,
    // beta^t, kept as running products so no powf per step.
    b1t: f64,
    b2t: f64,
}

impl Adam {
    pub fn new(net: &Mlp, cfg: AdamConfig) -> Adam {
        Adam {
            cfg,
            m: MlpGrads::zeros_like(net),
            v: MlpGrads::zeros_like(net),
            t: 0,
            b1t: 1.0,
            b2t: 1.0,
        }
    }

    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One step: `p -= lr * m_hat / (sqrt(v_hat) + eps)`.
    pub fn step(&mut self, net: &mut Mlp, g: &MlpGrads) {
        self.t += 1;
        self.b1t *= f64::from(self.cfg.beta1);
        self.b2t *= f64::from(self.cfg.beta2);
        let c = self.cfg;
        let bc1 = (1.0 - self.b1t) as f32;
        let bc2_sqrt = ((1.0 - self.b2t) as f32).sqrt();
        // PyTorch: step = lr / bc1; denom = sqrt(v) / sqrt(bc2) + eps.
        let step = c.lr / bc1;
        for (l, layer) in net.layers_mut().iter_mut().enumerate() {
            update(
                layer.w.as_mut_slice(),
                g.w[l].as_slice(),
                self.m.w[l].as_mut_slice(),
                self.v.w[l].as_mut_slice(),
                c,
                step,
                bc2_sqrt,
            );
            update(
                layer.b.as_mut_slice(),
                g.b[l].as_slice(),
                self.m.b[l].as_mut_slice(),
                self.v.b[l].as_mut_slice(),
                c,
                step,
                bc2_sqrt,
            );
        }
    }
}

#[inline]
fn update(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    c: AdamConfig,
    step: f32,
    bc2_sqrt: f32,
) {
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = c.beta1 * *m + (1.0 - c.beta1) * g;
        *v = c.beta2 * *v + (1.0 - c.beta2) * g * g;
        *p -= step * *m / (v.sqrt() / bc2_sqrt + c.eps);
    }
}

//! A small fully connected network with batched forward and backward passes.
//!
//! Batches are column-major `batch x features` nalgebra matrices: each feature is one contiguous
//! column over the batch. The nets here are tiny (16 and 8 units), where a general GEMM spends
//! more time packing than multiplying and a per-sample loop over 8 or 16 outputs vectorises
//! poorly; with feature columns every kernel (`X W^T + b`, `D W`, `D^T X`) is a sequence of
//! batch-long axpys and dot products that vectorise fully whatever the layer shape.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    Identity,
    Relu,
    Tanh,
}

impl Activation {
    #[inline]
    fn apply(self, v: &mut [f32]) {
        match self {
            Activation::Identity => {}
            Activation::Relu => v.iter_mut().for_each(|x| *x = x.max(0.0)),
            Activation::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
        }
    }

    /// Multiply `d` (a gradient with respect to the activation's output `y`) by the derivative,
    /// written in terms of the output so the pre-activations need not be kept.
    #[inline]
    fn backprop(self, y: &[f32], d: &mut [f32]) {
        match self {
            Activation::Identity => {}
            Activation::Relu => d.iter_mut().zip(y).for_each(|(g, &v)| {
                if v <= 0.0 {
                    *g = 0.0;
                }
            }),
            Activation::Tanh => d.iter_mut().zip(y).for_each(|(g, &v)| *g *= 1.0 - v * v),
        }
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum NnError {
    #[error("network parameters are inconsistent: {0}")]
    Shape(String),
    #[error("network parameters contain a non-finite value in layer {layer}")]
    NonFinite { layer: usize },
}

/// One dense layer `y = act(W x + b)`, `W` is `out x in`.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub w: DMatrix<f32>,
    pub b: DVector<f32>,
    pub act: Activation,
}

impl Layer {
    pub fn inputs(&self) -> usize {
        self.w.ncols()
    }
    pub fn outputs(&self) -> usize {
        self.w.nrows()
    }
}

/// A multilayer perceptron. It serialises as [`MlpParams`] and is checked when deserialised,
/// so a stored network that decodes is a valid one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpParams", into = "MlpParams")]
pub struct Mlp {
    layers: Vec<Layer>,
}

/// Gradients (or Adam moments) with the shapes of an [`Mlp`]'s parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpGrads {
    pub w: Vec<DMatrix<f32>>,
    pub b: Vec<DVector<f32>>,
}

impl MlpGrads {
    pub fn zeros_like(net: &Mlp) -> MlpGrads {
        MlpGrads {
            w: net
                .layers
                .iter()
                .map(|l| DMatrix::zeros(l.outputs(), l.inputs()))
                .collect(),
            b: net
                .layers
                .iter()
                .map(|l| DVector::zeros(l.outputs()))
                .collect(),
        }
    }
}

/// Buffers for one batch size: the activations of every layer, the back-propagated deltas and
/// the gradient with respect to the input. Allocated once, reused every step.
#[derive(Debug, Clone)]
pub struct Workspace {
    batch: usize,
    /// `acts[0]` is the input; `acts[l + 1]` the output of layer `l`.
    acts: Vec<DMatrix<f32>>,
    /// `delta[l]`: loss gradient with respect to the output of layer `l` (then, in place, with
    /// respect to its pre-activation).
    delta: Vec<DMatrix<f32>>,
    d_input: DMatrix<f32>,
}

impl Workspace {
    pub fn new(net: &Mlp, batch: usize) -> Workspace {
        let mut acts = vec![DMatrix::zeros(batch, net.input_dim())];
        let mut delta = Vec::with_capacity(net.layers.len());
        for l in &net.layers {
            acts.push(DMatrix::zeros(batch, l.outputs()));
            delta.push(DMatrix::zeros(batch, l.outputs()));
        }
        Workspace {
            batch,
            acts,
            delta,
            d_input: DMatrix::zeros(batch, net.input_dim()),
        }
    }

    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The input batch (`batch x inputs`), to be filled before [`Mlp::forward`].
    pub fn input_mut(&mut self) -> &mut DMatrix<f32> {
        &mut self.acts[0]
    }

    pub fn input(&self) -> &DMatrix<f32> {
        &self.acts[0]
    }

    pub fn output(&self) -> &DMatrix<f32> {
        &self.acts[self.acts.len() - 1]
    }

    /// Where the loss writes its gradient with respect to the network's output before
    /// [`Mlp::backward`].
    pub fn d_output_mut(&mut self) -> &mut DMatrix<f32> {
        let n = self.delta.len();
        &mut self.delta[n - 1]
    }

    /// The output and the output-gradient buffer at once (what a loss needs).
    pub fn output_and_grad(&mut self) -> (&DMatrix<f32>, &mut DMatrix<f32>) {
        let n = self.delta.len();
        (&self.acts[n], &mut self.delta[n - 1])
    }

    /// The loss gradient with respect to the input, valid after `backward(.., true)`.
    pub fn d_input(&self) -> &DMatrix<f32> {
        &self.d_input
    }
}

/// Serialisable parameters of one layer (column-major weights).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LayerParams {
    pub inputs: usize,
    pub outputs: usize,
    pub act: Activation,
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

/// Serialisable parameters of an [`Mlp`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MlpParams {
    pub layers: Vec<LayerParams>,
}

impl Mlp {
    /// A network with layer widths `sizes` (input first), `hidden` after every layer but the
    /// last, `output` after the last. Weights and biases are drawn uniformly from
    /// `±1/sqrt(fan_in)`, PyTorch's default for `nn.Linear`.
    pub fn new<R: Rng>(
        sizes: &[usize],
        hidden: Activation,
        output: Activation,
        rng: &mut R,
    ) -> Result<Mlp, NnError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(NnError::Shape(format!(
                "layer sizes {sizes:?}: need at least an input and an output size, all positive"
            )));
        }
        let n = sizes.len() - 1;
        let layers = (0..n)
            .map(|i| {
                let (fan_in, fan_out) = (sizes[i], sizes[i + 1]);
                let bound = 1.0 / (fan_in as f32).sqrt();
                let w = DMatrix::from_fn(fan_out, fan_in, |_, _| rng.random_range(-bound..bound));
                let b = DVector::from_fn(fan_out, |_, _| rng.random_range(-bound..bound));
                let act = if i + 1 == n { output } else { hidden };
                Layer { w, b, act }
            })
            .collect();
        Ok(Mlp { layers })
    }

    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    pub fn layers_mut(&mut self) -> &mut [Layer] {
        &mut self.layers
    }

    pub fn input_dim(&self) -> usize {
        self.layers[0].inputs()
    }

    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs()
    }

    /// Layer widths, input first.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = vec![self.input_dim()];
        s.extend(self.layers.iter().map(Layer::outputs));
        s
    }

    pub fn num_params(&self) -> usize {
        self.layers.iter().map(|l| l.w.len() + l.b.len()).sum()
    }

    /// Forward the batch in `ws.input_mut()`; results in `ws.output()`.
    pub fn forward(&self, ws: &mut Workspace) {
        let b = ws.batch;
        for (l, layer) in self.layers.iter().enumerate() {
            let (lo, hi) = ws.acts.split_at_mut(l + 1);
            let x = lo[l].as_slice();
            let z = hi[0].as_mut_slice();
            dense_forward(layer, x, z, b);
        }
    }

    /// Back-propagate `ws.d_output_mut()` (the loss gradient with respect to the output, set by
    /// the caller after [`Mlp::forward`]); writes the parameter gradients into `grads`
    /// (overwriting them) and, when `input_grad`, the input gradient into `ws.d_input()`.
    pub fn backward(&self, ws: &mut Workspace, grads: &mut MlpGrads, input_grad: bool) {
        let b = ws.batch;
        let n = self.layers.len();
        for l in (0..n).rev() {
            let layer = &self.layers[l];
            let y = ws.acts[l + 1].as_slice();
            let (dlo, dhi) = ws.delta.split_at_mut(l);
            let d = dhi[0].as_mut_slice();
            layer.act.backprop(y, d);
            let x = ws.acts[l].as_slice();
            dense_param_grads(layer, x, d, b, &mut grads.w[l], &mut grads.b[l]);
            if l > 0 {
                dense_input_grad(layer, d, dlo[l - 1].as_mut_slice(), b);
            } else if input_grad {
                dense_input_grad(layer, d, ws.d_input.as_mut_slice(), b);
            }
        }
    }

    /// `self = (1 - tau) self + tau src` (Polyak averaging of target networks).
    pub fn soft_update_from(&mut self, src: &Mlp, tau: f32) {
        for (t, s) in self.layers.iter_mut().zip(&src.layers) {
            for (a, &b) in t.w.as_mut_slice().iter_mut().zip(s.w.as_slice()) {
                *a += tau * (b - *a);
            }
            for (a, &b) in t.b.as_mut_slice().iter_mut().zip(s.b.as_slice()) {
                *a += tau * (b - *a);
            }
        }
    }

    pub fn to_params(&self) -> MlpParams {
        MlpParams {
            layers: self
                .layers
                .iter()
                .map(|l| LayerParams {
                    inputs: l.inputs(),
                    outputs: l.outputs(),
                    act: l.act,
                    w: l.w.as_slice().to_vec(),
                    b: l.b.as_slice().to_vec(),
                })
                .collect(),
        }
    }

    /// Rebuild a network from stored parameters, checking every shape and value.
    pub fn from_params(p: &MlpParams) -> Result<Mlp, NnError> {
        if p.layers.is_empty() {
            return Err(NnError::Shape("no layers".into()));
        }
        let mut layers = Vec::with_capacity(p.layers.len());
        for (i, l) in p.layers.iter().enumerate() {
            if l.inputs == 0 || l.outputs == 0 {
                return Err(NnError::Shape(format!("layer {i} has a zero dimension")));
            }
            // The dimensions come from the file: their product may overflow (then no weight
            // vector can match it).
            let weights = l.inputs.checked_mul(l.outputs);
            if weights != Some(l.w.len()) || l.b.len() != l.outputs {
                return Err(NnError::Shape(format!(
                    "layer {i}: {}x{} needs {} weights and {} biases, found {} and {}",
                    l.outputs,
                    l.inputs,
                    weights.map_or_else(|| "more than 2^64".into(), |n| n.to_string()),
                    l.outputs,
                    l.w.len(),
                    l.b.len()
                )));
            }
            if i > 0 && p.layers[i - 1].outputs != l.inputs {
                return Err(NnError::Shape(format!(
                    "layer {i} takes {} inputs but layer {} gives {}",
                    l.inputs,
                    i - 1,
                    p.layers[i - 1].outputs
                )));
            }
            if l.w.iter().chain(&l.b).any(|v| !v.is_finite()) {
                return Err(NnError::NonFinite { layer: i });
            }
            layers.push(Layer {
                w: DMatrix::from_column_slice(l.outputs, l.inputs, &l.w),
                b: DVector::from_column_slice(&l.b),
                act: l.act,
            });
        }
        Ok(Mlp { layers })
    }
}

impl TryFrom<MlpParams> for Mlp {
    type Error = NnError;
    fn try_from(p: MlpParams) -> Result<Mlp, NnError> {
        Mlp::from_params(&p)
    }
}

impl From<Mlp> for MlpParams {
    fn from(m: Mlp) -> MlpParams {
        m.to_params()
    }
}

/// `z = act(x W^T + b)`: for each output, a bias fill and one batch-long axpy per input.
fn dense_forward(layer: &Layer, x: &[f32], z: &mut [f32], n: usize) {
    let (o, i) = (layer.outputs(), layer.inputs());
    let w = layer.w.as_slice();
    for (oo, zc) in z.chunks_exact_mut(n).enumerate().take(o) {
        zc.fill(layer.b[oo]);
        for (k, xc) in x.chunks_exact(n).enumerate().take(i) {
            axpy(zc, w[k * o + oo], xc);
        }
    }
    layer.act.apply(&mut z[..o * n]);
}

/// `dW = D^T X`, `db = column sums of D` (overwriting).
fn dense_param_grads(
    layer: &Layer,
    x: &[f32],
    d: &[f32],
    n: usize,
    dw: &mut DMatrix<f32>,
    db: &mut DVector<f32>,
) {
    let (o, i) = (layer.outputs(), layer.inputs());
    let dw = dw.as_mut_slice();
    let db = db.as_mut_slice();
    for (oo, dc) in d.chunks_exact(n).enumerate().take(o) {
        db[oo] = sum(dc);
        for (k, xc) in x.chunks_exact(n).enumerate().take(i) {
            dw[k * o + oo] = dot(dc, xc);
        }
    }
}

/// `dX = D W`.
fn dense_input_grad(layer: &Layer, d: &[f32], dx: &mut [f32], n: usize) {
    let (o, i) = (layer.outputs(), layer.inputs());
    let w = layer.w.as_slice();
    for (k, dxc) in dx.chunks_exact_mut(n).enumerate().take(i) {
        dxc.fill(0.0);
        for (oo, dc) in d.chunks_exact(n).enumerate().take(o) {
            axpy(dxc, w[k * o + oo], dc);
        }
    }
}

#[inline(always)]
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (yy, &xx) in y.iter_mut().zip(x) {
        *yy += a * xx;
    }
}

// Reductions with eight independent partial sums, which the compiler keeps in one vector
// register (a single running sum would serialise on the add latency). The summation order is
// fixed, so results stay bit-for-bit reproducible.
const LANES: usize = 8;

#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let ca = a.chunks_exact(LANES);
    let cb = b.chunks_exact(LANES);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline(always)]
fn sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let ca = a.chunks_exact(LANES);
    let r = ca.remainder();
    for x in ca {
        for l in 0..LANES {
            acc[l] += x[l];
        }
    }
    acc.iter().sum::<f32>() + r.iter().sum::<f32>()
}

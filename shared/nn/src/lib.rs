//! A small neural-network toolkit on nalgebra: dense ReLU/tanh MLPs with batched
//! back-propagation, Adam, and the losses the TD3, DQN and blocker agents train with.
//!
//! Everything is `f32` and single-threaded, so a seeded training run is bit-for-bit
//! reproducible.

pub(crate) mod adam;
pub mod loss;
pub(crate) mod mlp;

#[cfg(test)]
mod tests;

pub use adam::{Adam, AdamConfig};
pub use mlp::{Activation, Layer, LayerParams, Mlp, MlpGrads, MlpParams, NnError, Workspace};

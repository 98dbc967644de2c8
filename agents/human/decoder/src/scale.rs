//! The column-wise z-score the calibration fits ([`crate::cv`]) and every stored decoder
//! applies ([`crate::model`]): its own module, so that cross-validation and the stored models
//! both use it and neither depends on the other for it.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A column-wise z-score: the mean and population SD of each feature over the calibration
/// trials (an SD of 0 marks a constant or non-finite column, which is only centred).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardiser {
    pub mean: Vec<f64>,
    pub sd: Vec<f64>,
}

impl Standardiser {
    /// Standardise the rows of `z` in place, with the same operations (and so the same bits)
    /// as the calibration's own z-score.
    pub fn apply(&self, z: &mut DMatrix<f64>) {
        for (j, (&mean, &sd)) in self.mean.iter().zip(&self.sd).enumerate().take(z.ncols()) {
            let mut col = z.column_mut(j);
            col.add_scalar_mut(-mean);
            if sd > 0.0 {
                col /= sd;
            }
        }
    }
}

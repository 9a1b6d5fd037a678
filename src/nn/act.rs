//! Element-wise activations. Backward passes use the activation's *output* `y`.

use faer::{Mat, MatRef};

use super::{fastmath, ops};

/// Activation applied after a dense layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Identity,
    Relu,
    Tanh,
}

impl Activation {
    /// Applies the activation in place.
    pub fn forward_inplace(self, y: &mut Mat<f32>) {
        match self {
            Activation::Identity => {}
            Activation::Relu => {
                for j in 0..y.ncols() {
                    let c = y.col_as_slice_mut(j);
                    fastmath::dispatch(|| c.iter_mut().for_each(|v| *v = v.max(0.0)));
                }
            }
            Activation::Tanh => {
                for j in 0..y.ncols() {
                    for v in y.col_as_slice_mut(j) {
                        *v = v.tanh();
                    }
                }
            }
        }
    }

    /// Applies the activation to a slice in place.
    pub fn forward_slice(self, y: &mut [f32]) {
        match self {
            Activation::Identity => {}
            Activation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Tanh => y.iter_mut().for_each(|v| *v = v.tanh()),
        }
    }

    /// `g ← g ⊙ f'(x)`, where `y = f(x)` is the cached output (same shape as `g`).
    pub fn backward_inplace(self, y: MatRef<'_, f32>, g: &mut Mat<f32>) {
        match self {
            Activation::Identity => {}
            Activation::Relu => {
                for j in 0..g.ncols() {
                    let yc = ops::col(y, j);
                    let gc = g.col_as_slice_mut(j);
                    fastmath::dispatch(|| {
                        for (gv, &yv) in gc.iter_mut().zip(yc) {
                            *gv = if yv > 0.0 { *gv } else { 0.0 };
                        }
                    });
                }
            }
            Activation::Tanh => {
                for j in 0..g.ncols() {
                    let yc = ops::col(y, j);
                    for (gv, &yv) in g.col_as_slice_mut(j).iter_mut().zip(yc) {
                        *gv *= 1.0 - yv * yv;
                    }
                }
            }
        }
    }
}

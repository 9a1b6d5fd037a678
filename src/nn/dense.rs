//! Fully connected layer `y = x·W + b` on batches of rows.

use faer::{Mat, MatRef};
use rand::Rng;

use super::ops::{self, ensure_shape, mm};
use super::param::{Module, Param};

/// Dense (PyTorch `nn.Linear`) layer.
///
/// Shapes: input `x` `[B, in]`, output `y` `[B, out]`; `weight` is stored `[in, out]`
/// (= PyTorch `[out, in]`), `bias` `[out]`. The layer caches nothing: the caller passes the
/// forward input again to [`Dense::backward`].
#[derive(Clone, Debug)]
pub struct Dense {
    pub weight: Param,
    pub bias: Param,
}

impl Dense {
    /// PyTorch's default initialisation: weight and bias ~ U(−1/√in, 1/√in).
    pub fn new<R: Rng + ?Sized>(in_dim: usize, out_dim: usize, rng: &mut R) -> Self {
        let bound = 1.0 / (in_dim as f32).sqrt();
        let w = Mat::from_fn(in_dim, out_dim, |_, _| rng.random_range(-bound..bound));
        let b: Vec<f32> = (0..out_dim)
            .map(|_| rng.random_range(-bound..bound))
            .collect();
        Self {
            weight: Param::matrix(w),
            bias: Param::vector(&b),
        }
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.weight.value.nrows()
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.weight.value.ncols()
    }

    /// `y ← x·W + b` (`y` is resized to `[B, out]` if needed).
    pub fn forward(&self, x: MatRef<'_, f32>, y: &mut Mat<f32>) {
        assert_eq!(x.ncols(), self.in_dim(), "Dense::forward: input width");
        ensure_shape(y, x.nrows(), self.out_dim());
        mm(y.as_mut(), false, x, self.weight.value.as_ref());
        ops::add_row_bias(y, &self.bias.value);
    }

    /// Backward pass for upstream gradient `g = ∂L/∂y` (`[B, out]`) at forward input `x`.
    /// With `param_grads`, adds `xᵀg` to the weight gradient and the column sums of `g` to the
    /// bias gradient. If `dx` is given it is overwritten with `∂L/∂x = g·Wᵀ` (`[B, in]`).
    pub fn backward(
        &mut self,
        x: MatRef<'_, f32>,
        g: MatRef<'_, f32>,
        dx: Option<&mut Mat<f32>>,
        param_grads: bool,
    ) {
        if param_grads {
            mm(self.weight.grad.as_mut(), true, x.transpose(), g);
            ops::add_col_sums(&mut self.bias.grad, g);
        }
        if let Some(dx) = dx {
            ensure_shape(dx, g.nrows(), self.in_dim());
            mm(dx.as_mut(), false, g, self.weight.value.transpose());
        }
    }

    /// Single-sample inference: `y ← x·W + b` with `x.len() == in`, `y.len() == out`.
    pub fn forward_vec(&self, x: &[f32], y: &mut [f32]) {
        let b = self.bias.value.col_as_slice(0);
        for (o, yo) in y.iter_mut().enumerate() {
            let w = self.weight.value.col_as_slice(o);
            let mut s = b[o];
            for (xi, wi) in x.iter().zip(w) {
                s += xi * wi;
            }
            *yo = s;
        }
    }
}

impl Module for Dense {
    fn params(&self) -> Vec<&Param> {
        vec![&self.weight, &self.bias]
    }
    fn params_mut(&mut self) -> Vec<&mut Param> {
        vec![&mut self.weight, &mut self.bias]
    }
    fn param_names(&self) -> Vec<String> {
        vec!["weight".into(), "bias".into()]
    }
}

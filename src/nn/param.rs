//! Parameters, the [`Module`] trait and the optimiser-side helpers that act on any module:
//! gradient zeroing, global gradient-norm clipping and Polyak (soft target) averaging.

use faer::Mat;

/// How a parameter maps to a PyTorch tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    /// 1-D tensor of `nrows` elements (stored as an `[n, 1]` column), e.g. a bias.
    Vector,
    /// 2-D tensor stored `[in, out]` column-major = PyTorch `[out, in]` row-major.
    Matrix,
}

/// One trainable tensor: its value and the gradient accumulated by backward passes.
#[derive(Clone, Debug)]
pub struct Param {
    pub value: Mat<f32>,
    /// Same shape as `value`; backward passes **add** to it, [`zero_grad`] clears it.
    pub grad: Mat<f32>,
    pub kind: ParamKind,
}

impl Param {
    /// A matrix parameter of storage shape `[rows, cols]` (PyTorch shape `[cols, rows]`).
    pub fn matrix(value: Mat<f32>) -> Self {
        let grad = Mat::zeros(value.nrows(), value.ncols());
        Self {
            value,
            grad,
            kind: ParamKind::Matrix,
        }
    }

    /// A vector parameter of `values.len()` elements.
    pub fn vector(values: &[f32]) -> Self {
        let value = Mat::from_fn(values.len(), 1, |i, _| values[i]);
        let grad = Mat::zeros(values.len(), 1);
        Self {
            value,
            grad,
            kind: ParamKind::Vector,
        }
    }

    /// Number of scalar elements.
    pub fn len(&self) -> usize {
        self.value.nrows() * self.value.ncols()
    }

    /// True if the parameter has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Shape of the equivalent PyTorch tensor.
    pub fn torch_shape(&self) -> Vec<usize> {
        match self.kind {
            ParamKind::Vector => vec![self.len()],
            ParamKind::Matrix => vec![self.value.ncols(), self.value.nrows()],
        }
    }

    /// Values flattened column by column (= PyTorch row-major order of [`Self::torch_shape`]).
    pub fn to_flat(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.len());
        for j in 0..self.value.ncols() {
            out.extend_from_slice(self.value.col_as_slice(j));
        }
        out
    }

    /// Overwrites the values from a flat column-by-column slice of exactly [`Self::len`] items.
    pub fn set_flat(&mut self, flat: &[f32]) {
        assert_eq!(flat.len(), self.len(), "Param::set_flat: length mismatch");
        let n = self.value.nrows();
        for j in 0..self.value.ncols() {
            self.value
                .col_as_slice_mut(j)
                .copy_from_slice(&flat[j * n..(j + 1) * n]);
        }
    }

    /// Sets the gradient to zero.
    pub fn zero_grad(&mut self) {
        self.grad.fill(0.0);
    }
}

/// Anything with parameters. The three methods list the same parameters in the same order.
pub trait Module {
    /// Parameters, read-only.
    fn params(&self) -> Vec<&Param>;
    /// Parameters, mutable (for optimisers and loading).
    fn params_mut(&mut self) -> Vec<&mut Param>;
    /// PyTorch-style names relative to the module (`"0.weight"`, `"weight_ih_l0"`, ...).
    fn param_names(&self) -> Vec<String>;

    /// Total number of scalar parameters.
    fn num_params(&self) -> usize {
        self.params().iter().map(|p| p.len()).sum()
    }
}

/// Clears every gradient of `module`.
pub fn zero_grad(module: &mut dyn Module) {
    for p in module.params_mut() {
        p.zero_grad();
    }
}

/// Global L2 norm of all gradients of `params` (accumulated in f64).
pub fn grad_norm(params: &[&Param]) -> f32 {
    let mut s = 0.0f64;
    for p in params {
        for j in 0..p.grad.ncols() {
            for &g in p.grad.col_as_slice(j) {
                s += (g as f64) * (g as f64);
            }
        }
    }
    s.sqrt() as f32
}

/// Scales all gradients so that their global L2 norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`). Returns the norm before clipping.
pub fn clip_grad_norm(params: &mut [&mut Param], max_norm: f32) -> f32 {
    let norm = {
        let refs: Vec<&Param> = params.iter().map(|p| &**p).collect();
        grad_norm(&refs)
    };
    let scale = max_norm / (norm + 1e-6);
    if scale < 1.0 {
        for p in params.iter_mut() {
            for j in 0..p.grad.ncols() {
                for g in p.grad.col_as_slice_mut(j) {
                    *g *= scale;
                }
            }
        }
    }
    norm
}

/// Polyak averaging: `target ← (1 − τ)·target + τ·source`, parameter by parameter.
/// Panics if the two modules do not have the same architecture (a programming error).
pub fn polyak_update(target: &mut dyn Module, source: &dyn Module, tau: f32) {
    let src = source.params();
    let mut dst = target.params_mut();
    assert_eq!(
        src.len(),
        dst.len(),
        "polyak_update: different number of parameters"
    );
    for (d, s) in dst.iter_mut().zip(src.iter()) {
        assert_eq!(
            d.value.shape(),
            s.value.shape(),
            "polyak_update: shape mismatch"
        );
        for j in 0..d.value.ncols() {
            let sc = s.value.col_as_slice(j);
            for (x, &y) in d.value.col_as_slice_mut(j).iter_mut().zip(sc) {
                *x += tau * (y - *x);
            }
        }
    }
}

/// Copies all parameter values from `source` into `target` (hard target update).
pub fn copy_params(target: &mut dyn Module, source: &dyn Module) {
    let src = source.params();
    let mut dst = target.params_mut();
    assert_eq!(
        src.len(),
        dst.len(),
        "copy_params: different number of parameters"
    );
    for (d, s) in dst.iter_mut().zip(src.iter()) {
        assert_eq!(
            d.value.shape(),
            s.value.shape(),
            "copy_params: shape mismatch"
        );
        d.value.copy_from(&s.value);
    }
}

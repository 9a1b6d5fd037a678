//! Multi-layer perceptron: `Dense → act → … → Dense → out_act`, with cached activations for
//! one backward pass.

use faer::{Mat, MatRef};
use rand::Rng;

use super::act::Activation;
use super::dense::Dense;
use super::ops::ensure_shape;
use super::param::{Module, Param};

/// MLP with sizes `[in, h1, …, out]`. Parameter names follow a PyTorch `nn.Sequential` of
/// `Linear, act, Linear, act, …, Linear`: `"0.weight"`, `"0.bias"`, `"2.weight"`, ….
#[derive(Clone, Debug)]
pub struct Mlp {
    pub layers: Vec<Dense>,
    pub hidden_act: Activation,
    pub out_act: Activation,
    /// `acts[0]` = forward input, `acts[l + 1]` = output of layer `l` (after activation).
    acts: Vec<Mat<f32>>,
    /// `grads[l]` = ∂L/∂(input of layer l); `grads[L]` holds the upstream gradient.
    grads: Vec<Mat<f32>>,
    /// Layer normalisation of every hidden layer's pre-activation (no learned scale or
    /// shift; Ba et al. 2016), as in critics with LayerNorm (Ball et al. 2023, RLPD).
    layer_norm: bool,
    /// With `layer_norm`: per hidden layer, the normalised pre-activation `[B, h]` and each
    /// row's 1 / σ.
    normed: Vec<(Mat<f32>, Vec<f32>)>,
}

/// Variance floor of the layer normalisation.
const LN_EPS: f32 = 1e-5;

/// Normalises each row of `z` `[B, h]` in place to zero mean and unit variance; stores the
/// result and each row's 1 / σ in `cache`.
fn layer_norm_rows(z: &mut Mat<f32>, cache: &mut (Mat<f32>, Vec<f32>)) {
    let (b, h) = z.shape();
    let mut mean = vec![0.0f32; b];
    for j in 0..h {
        for (m, v) in mean.iter_mut().zip(z.col_as_slice(j)) {
            *m += v;
        }
    }
    mean.iter_mut().for_each(|m| *m /= h as f32);
    // The row variances, then 1 / σ, in the cache's buffer.
    let inv = &mut cache.1;
    inv.clear();
    inv.resize(b, 0.0);
    for j in 0..h {
        for ((s, v), m) in inv.iter_mut().zip(z.col_as_slice(j)).zip(&mean) {
            *s += (v - m) * (v - m);
        }
    }
    inv.iter_mut()
        .for_each(|s| *s = 1.0 / (*s / h as f32 + LN_EPS).sqrt());
    for j in 0..h {
        for ((v, m), i) in z.col_as_slice_mut(j).iter_mut().zip(&mean).zip(inv.iter()) {
            *v = (*v - m) * i;
        }
    }
    ensure_shape(&mut cache.0, b, h);
    cache.0.copy_from(z.as_ref());
}

/// Backward of [`layer_norm_rows`]: `g` = ∂L/∂ẑ becomes ∂L/∂z =
/// (1/σ)·(g − mean(g) − ẑ·mean(g ⊙ ẑ)), means over each row.
fn layer_norm_backward(g: &mut Mat<f32>, cache: &(Mat<f32>, Vec<f32>)) {
    let (b, h) = g.shape();
    let (zhat, inv) = cache;
    let (mut mg, mut mgz) = (vec![0.0f32; b], vec![0.0f32; b]);
    for j in 0..h {
        let zc = zhat.col_as_slice(j);
        for (((a, c), gv), zv) in mg
            .iter_mut()
            .zip(mgz.iter_mut())
            .zip(g.col_as_slice(j))
            .zip(zc)
        {
            *a += gv;
            *c += gv * zv;
        }
    }
    for j in 0..h {
        let zc = zhat.col_as_slice(j);
        for ((((gv, zv), a), c), i) in g
            .col_as_slice_mut(j)
            .iter_mut()
            .zip(zc)
            .zip(&mg)
            .zip(&mgz)
            .zip(inv)
        {
            *gv = i * (*gv - a / h as f32 - zv * c / h as f32);
        }
    }
}

impl Mlp {
    /// Builds an MLP with layer widths `sizes` (at least `[in, out]`).
    pub fn new<R: Rng + ?Sized>(
        sizes: &[usize],
        hidden_act: Activation,
        out_act: Activation,
        rng: &mut R,
    ) -> Self {
        assert!(sizes.len() >= 2, "Mlp::new needs at least [in, out]");
        let layers: Vec<Dense> = sizes
            .windows(2)
            .map(|w| Dense::new(w[0], w[1], rng))
            .collect();
        let n = layers.len();
        Self {
            layers,
            hidden_act,
            out_act,
            acts: (0..=n).map(|_| Mat::zeros(0, 0)).collect(),
            grads: (0..=n).map(|_| Mat::zeros(0, 0)).collect(),
            layer_norm: false,
            normed: Vec::new(),
        }
    }

    /// The same network with every hidden layer's pre-activation layer-normalised.
    pub fn with_layer_norm(mut self) -> Self {
        self.layer_norm = true;
        self.normed = (1..self.layers.len())
            .map(|_| (Mat::zeros(0, 0), Vec::new()))
            .collect();
        self
    }

    /// Whether hidden layers are layer-normalised ([`Mlp::with_layer_norm`]).
    pub fn layer_norm(&self) -> bool {
        self.layer_norm
    }

    fn normalised(&self, l: usize) -> bool {
        self.layer_norm && l + 1 < self.layers.len()
    }

    /// Layer widths `[in, h1, …, out]`.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = vec![self.in_dim()];
        s.extend(self.layers.iter().map(|l| l.out_dim()));
        s
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.layers[0].in_dim()
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].out_dim()
    }

    fn act_of(&self, l: usize) -> Activation {
        if l + 1 == self.layers.len() {
            self.out_act
        } else {
            self.hidden_act
        }
    }

    /// Forward pass on `x` `[B, in]`; caches activations and returns the output `[B, out]`.
    pub fn forward(&mut self, x: MatRef<'_, f32>) -> MatRef<'_, f32> {
        ensure_shape(&mut self.acts[0], x.nrows(), x.ncols());
        self.acts[0].copy_from(x);
        self.forward_cached_input()
    }

    /// Mutable access to the input buffer, resized to `[rows, in]`: fill it, then call
    /// [`Mlp::forward_cached_input`] (saves one copy when the caller assembles the input).
    pub fn input_buffer(&mut self, rows: usize) -> &mut Mat<f32> {
        let d = self.in_dim();
        ensure_shape(&mut self.acts[0], rows, d);
        &mut self.acts[0]
    }

    /// Forward pass on the input already in [`Mlp::input_buffer`].
    pub fn forward_cached_input(&mut self) -> MatRef<'_, f32> {
        for l in 0..self.layers.len() {
            let act = self.act_of(l);
            let norm = self.normalised(l);
            let (lo, hi) = self.acts.split_at_mut(l + 1);
            self.layers[l].forward(lo[l].as_ref(), &mut hi[0]);
            if norm {
                layer_norm_rows(&mut hi[0], &mut self.normed[l]);
            }
            act.forward_inplace(&mut hi[0]);
        }
        self.output()
    }

    /// Input of the last forward pass `[B, in]`.
    pub fn input(&self) -> MatRef<'_, f32> {
        self.acts[0].as_ref()
    }

    /// Output of the last forward pass `[B, out]`.
    pub fn output(&self) -> MatRef<'_, f32> {
        self.acts[self.layers.len()].as_ref()
    }

    /// Backward pass for `dy = ∂L/∂output` (`[B, out]`) of the last forward pass.
    /// `param_grads`: accumulate parameter gradients. `input_grad`: compute and return
    /// `∂L/∂input` (`[B, in]`); otherwise returns `None` and skips that product.
    pub fn backward(
        &mut self,
        dy: MatRef<'_, f32>,
        param_grads: bool,
        input_grad: bool,
    ) -> Option<MatRef<'_, f32>> {
        let n = self.layers.len();
        ensure_shape(&mut self.grads[n], dy.nrows(), dy.ncols());
        self.grads[n].copy_from(dy);
        for l in (0..n).rev() {
            let act = self.act_of(l);
            let norm = self.normalised(l);
            let (glo, ghi) = self.grads.split_at_mut(l + 1);
            act.backward_inplace(self.acts[l + 1].as_ref(), &mut ghi[0]);
            if norm {
                layer_norm_backward(&mut ghi[0], &self.normed[l]);
            }
            let dx = if l > 0 || input_grad {
                Some(&mut glo[l])
            } else {
                None
            };
            self.layers[l].backward(self.acts[l].as_ref(), ghi[0].as_ref(), dx, param_grads);
        }
        if input_grad {
            Some(self.grads[0].as_ref())
        } else {
            None
        }
    }

    /// Single-sample inference without touching the caches (allocates two small buffers).
    pub fn forward_vec(&self, x: &[f32]) -> Vec<f32> {
        let mut cur = x.to_vec();
        for (l, layer) in self.layers.iter().enumerate() {
            let mut next = vec![0.0f32; layer.out_dim()];
            layer.forward_vec(&cur, &mut next);
            if self.normalised(l) {
                let h = next.len() as f32;
                let mean = next.iter().sum::<f32>() / h;
                let var = next.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / h;
                let inv = 1.0 / (var + LN_EPS).sqrt();
                next.iter_mut().for_each(|v| *v = (*v - mean) * inv);
            }
            self.act_of(l).forward_slice(&mut next);
            cur = next;
        }
        cur
    }
}

impl Module for Mlp {
    fn params(&self) -> Vec<&Param> {
        self.layers
            .iter()
            .flat_map(|l| [&l.weight, &l.bias])
            .collect()
    }
    fn params_mut(&mut self) -> Vec<&mut Param> {
        self.layers
            .iter_mut()
            .flat_map(|l| [&mut l.weight, &mut l.bias])
            .collect()
    }
    fn param_names(&self) -> Vec<String> {
        (0..self.layers.len())
            .flat_map(|l| [format!("{}.weight", 2 * l), format!("{}.bias", 2 * l)])
            .collect()
    }
}

//! Single-layer LSTM (PyTorch gate order i, f, g, o) over masked, time-major stacked
//! sequences, with full backpropagation through time.
//!
//! Layout: a batch of `B` sequences of `T` steps is one `[T·B, D]` matrix, row `t·B + b` =
//! step `t` of sequence `b` (use [`stack_batch_first`] to convert from `[B, T, D]`). The mask
//! has the same row order (`1.0` = real step, `0.0` = padding). At a masked step the state
//! `(h, c)` is carried through unchanged and the output is zero, so padding before the start
//! (or after the end) of an episode has no effect on real steps and receives no gradient.
//! The initial state is zero.

use faer::{Mat, MatRef};
use rand::Rng;

use super::fastmath;
use super::ops::{self, ensure_shape, mm};
use super::param::{Module, Param};

/// LSTM layer. Parameters (PyTorch names and shapes): `weight_ih_l0` `[4H, D]`,
/// `weight_hh_l0` `[4H, H]`, `bias_ih_l0` `[4H]`, `bias_hh_l0` `[4H]` (stored transposed,
/// `[D, 4H]` and `[H, 4H]`, like [`super::Dense`]).
#[derive(Clone, Debug)]
pub struct Lstm {
    pub w_ih: Param,
    pub w_hh: Param,
    pub b_ih: Param,
    pub b_hh: Param,
    cache: Cache,
}

#[derive(Clone, Debug)]
struct Cache {
    batch: usize,
    x: Mat<f32>,
    mask: Vec<f32>,
    /// Post-activation gates `[T·B, 4H]`: i, f, g, o blocks of H columns.
    gates: Mat<f32>,
    /// Cell state after each step (masked carry) `[T·B, H]`.
    c: Mat<f32>,
    /// tanh of the candidate cell state `[T·B, H]`.
    tc: Mat<f32>,
    /// Hidden state after each step (masked carry) `[T·B, H]`.
    h: Mat<f32>,
    /// Outputs `m · h̃` `[T·B, H]`.
    y: Mat<f32>,
    dz: Mat<f32>,
    dh: Mat<f32>,
    dc: Mat<f32>,
    dx: Mat<f32>,
    zeros: Vec<f32>,
    tmp_dh: Vec<f32>,
    tmp_dc: Vec<f32>,
}

impl Default for Cache {
    fn default() -> Self {
        let z = || Mat::zeros(0, 0);
        Self {
            batch: 0,
            x: z(),
            mask: Vec::new(),
            gates: z(),
            c: z(),
            tc: z(),
            h: z(),
            y: z(),
            dz: z(),
            dh: z(),
            dc: z(),
            dx: z(),
            zeros: Vec::new(),
            tmp_dh: Vec::new(),
            tmp_dc: Vec::new(),
        }
    }
}

/// Recurrent state of one sequence for step-by-step inference.
#[derive(Clone, Debug)]
pub struct LstmState {
    pub h: Vec<f32>,
    pub c: Vec<f32>,
    z: Vec<f32>,
}

impl LstmState {
    /// Zero state for hidden size `hidden`.
    pub fn zeros(hidden: usize) -> Self {
        Self {
            h: vec![0.0; hidden],
            c: vec![0.0; hidden],
            z: vec![0.0; 4 * hidden],
        }
    }

    /// Resets to zero (start of an episode).
    pub fn reset(&mut self) {
        self.h.fill(0.0);
        self.c.fill(0.0);
    }
}

/// Converts batch-first data `[B, T, D]` (row-major, `data[(b·T + t)·D + k]`) and a `[B, T]`
/// mask into the time-major stacked layout `[T·B, D]` + mask of length `T·B`.
pub fn stack_batch_first(
    data: &[f32],
    mask: &[f32],
    b: usize,
    t: usize,
    d: usize,
) -> (Mat<f32>, Vec<f32>) {
    assert_eq!(data.len(), b * t * d, "stack_batch_first: data length");
    assert_eq!(mask.len(), b * t, "stack_batch_first: mask length");
    let x = Mat::from_fn(t * b, d, |r, k| {
        let (tt, bb) = (r / b, r % b);
        data[(bb * t + tt) * d + k]
    });
    let m = (0..t * b).map(|r| mask[(r % b) * t + r / b]).collect();
    (x, m)
}

impl Lstm {
    /// PyTorch initialisation: all parameters ~ U(−1/√H, 1/√H).
    pub fn new<R: Rng + ?Sized>(input: usize, hidden: usize, rng: &mut R) -> Self {
        let k = 1.0 / (hidden as f32).sqrt();
        let mut u = |r: usize, c: usize| Mat::from_fn(r, c, |_, _| rng.random_range(-k..k));
        let w_ih = Param::matrix(u(input, 4 * hidden));
        let w_hh = Param::matrix(u(hidden, 4 * hidden));
        let bi: Vec<f32> = u(4 * hidden, 1).col_as_slice(0).to_vec();
        let bh: Vec<f32> = u(4 * hidden, 1).col_as_slice(0).to_vec();
        Self {
            w_ih,
            w_hh,
            b_ih: Param::vector(&bi),
            b_hh: Param::vector(&bh),
            cache: Cache::default(),
        }
    }

    /// Input width D.
    pub fn input_dim(&self) -> usize {
        self.w_ih.value.nrows()
    }

    /// Hidden size H (= output width).
    pub fn hidden(&self) -> usize {
        self.w_hh.value.nrows()
    }

    /// Forward over `x` `[T·B, D]` with `mask` (`T·B` entries) and `batch` = B sequences.
    /// Caches everything for [`Lstm::backward`] and returns the outputs `[T·B, H]`.
    pub fn forward(&mut self, x: MatRef<'_, f32>, mask: &[f32], batch: usize) -> MatRef<'_, f32> {
        let rows = x.nrows();
        assert!(
            batch > 0 && rows % batch == 0,
            "Lstm::forward: rows not a multiple of batch"
        );
        assert_eq!(mask.len(), rows, "Lstm::forward: mask length");
        assert_eq!(x.ncols(), self.input_dim(), "Lstm::forward: input width");
        let h = self.hidden();
        let steps = rows / batch;
        let c = &mut self.cache;
        c.batch = batch;
        ensure_shape(&mut c.x, rows, x.ncols());
        c.x.copy_from(x);
        c.mask.clear();
        c.mask.extend_from_slice(mask);
        for m in [&mut c.c, &mut c.tc, &mut c.h, &mut c.y] {
            ensure_shape(m, rows, h);
        }
        ensure_shape(&mut c.gates, rows, 4 * h);
        // Input contribution for all steps at once, plus both biases.
        mm(c.gates.as_mut(), false, x, self.w_ih.value.as_ref());
        let bi = self.b_ih.value.col_as_slice(0);
        let bh = self.b_hh.value.col_as_slice(0);
        for j in 0..4 * h {
            let bj = bi[j] + bh[j];
            c.gates
                .col_as_slice_mut(j)
                .iter_mut()
                .for_each(|v| *v += bj);
        }
        if c.zeros.len() != batch {
            c.zeros = vec![0.0; batch];
        }
        for t in 0..steps {
            let r0 = t * batch;
            let blk = r0..r0 + batch;
            if t > 0 {
                let hp = c.h.as_ref().subrows(r0 - batch, batch);
                mm(
                    c.gates.as_mut().subrows_mut(r0, batch),
                    true,
                    hp,
                    self.w_hh.value.as_ref(),
                );
            }
            for j in 0..4 * h {
                let col = &mut c.gates.col_as_slice_mut(j)[blk.clone()];
                if (2 * h..3 * h).contains(&j) {
                    fastmath::dispatch(|| fastmath::tanh_slice(col))
                } else {
                    fastmath::dispatch(|| fastmath::sigmoid_slice(col))
                }
            }
            let m = &c.mask[blk.clone()];
            for j in 0..h {
                let gi = &c.gates.col_as_slice(j)[blk.clone()];
                let gf = &c.gates.col_as_slice(h + j)[blk.clone()];
                let gg = &c.gates.col_as_slice(2 * h + j)[blk.clone()];
                let go = &c.gates.col_as_slice(3 * h + j)[blk.clone()];
                let (cprev, ccur) = c.c.col_as_slice_mut(j).split_at_mut(r0);
                let cp = if t > 0 {
                    &cprev[r0 - batch..]
                } else {
                    &c.zeros[..]
                };
                let (hprev, hcur) = c.h.col_as_slice_mut(j).split_at_mut(r0);
                let hp = if t > 0 {
                    &hprev[r0 - batch..]
                } else {
                    &c.zeros[..]
                };
                let tc = &mut c.tc.col_as_slice_mut(j)[blk.clone()];
                let y = &mut c.y.col_as_slice_mut(j)[blk.clone()];
                let (ccur, hcur) = (&mut ccur[..batch], &mut hcur[..batch]);
                fastmath::dispatch(|| {
                    for b in 0..batch {
                        let ct = gf[b] * cp[b] + gi[b] * gg[b];
                        let tct = fastmath::tanh(ct);
                        let ht = go[b] * tct;
                        let mk = m[b];
                        tc[b] = tct;
                        ccur[b] = mk * ct + (1.0 - mk) * cp[b];
                        hcur[b] = mk * ht + (1.0 - mk) * hp[b];
                        y[b] = mk * ht;
                    }
                });
            }
        }
        self.cache.y.as_ref()
    }

    /// Outputs of the last forward pass `[T·B, H]`.
    pub fn output(&self) -> MatRef<'_, f32> {
        self.cache.y.as_ref()
    }

    /// Hidden state after the last step of the last forward pass `[B, H]`.
    pub fn last_hidden(&self) -> MatRef<'_, f32> {
        let b = self.cache.batch;
        let rows = self.cache.h.nrows();
        self.cache.h.as_ref().subrows(rows - b, b)
    }

    /// BPTT for `dy = ∂L/∂outputs` (`[T·B, H]`) of the last forward pass. Accumulates all
    /// parameter gradients; with `input_grad` returns `∂L/∂x` (`[T·B, D]`).
    pub fn backward(&mut self, dy: MatRef<'_, f32>, input_grad: bool) -> Option<MatRef<'_, f32>> {
        let h = self.hidden();
        let c = &mut self.cache;
        let batch = c.batch;
        let rows = c.y.nrows();
        assert_eq!(dy.shape(), (rows, h), "Lstm::backward: dy shape");
        let steps = rows / batch;
        ensure_shape(&mut c.dz, rows, 4 * h);
        ensure_shape(&mut c.dh, batch, h);
        ensure_shape(&mut c.dc, batch, h);
        c.dh.fill(0.0);
        c.dc.fill(0.0);
        c.tmp_dh.resize(batch, 0.0);
        c.tmp_dc.resize(batch, 0.0);
        for t in (0..steps).rev() {
            let r0 = t * batch;
            let blk = r0..r0 + batch;
            let m = &c.mask[blk.clone()];
            for j in 0..h {
                let gi = &c.gates.col_as_slice(j)[blk.clone()];
                let gf = &c.gates.col_as_slice(h + j)[blk.clone()];
                let gg = &c.gates.col_as_slice(2 * h + j)[blk.clone()];
                let go = &c.gates.col_as_slice(3 * h + j)[blk.clone()];
                let tc = &c.tc.col_as_slice(j)[blk.clone()];
                let cp = if t > 0 {
                    &c.c.col_as_slice(j)[r0 - batch..r0]
                } else {
                    &c.zeros[..]
                };
                let dyc = &ops::col(dy, j)[blk.clone()];
                let dh = c.dh.col_as_slice_mut(j);
                let dc = c.dc.col_as_slice_mut(j);
                let (dhn, dcn) = (&mut c.tmp_dh[..], &mut c.tmp_dc[..]);
                let (dzi, rest) = c.dz.as_mut().split_at_col_mut(h + j);
                let (dzf, rest) = rest.split_at_col_mut(h);
                let (dzg, dzo) = rest.split_at_col_mut(h);
                let dzi = &mut ops::col_mut(dzi, j)[blk.clone()];
                let dzf = &mut ops::col_mut(dzf, 0)[blk.clone()];
                let dzg = &mut ops::col_mut(dzg, 0)[blk.clone()];
                let dzo = &mut ops::col_mut(dzo, 0)[blk.clone()];
                fastmath::dispatch(|| {
                    for b in 0..batch {
                        let mk = m[b];
                        let dh_new = mk * (dh[b] + dyc[b]);
                        let dc_new = mk * dc[b] + dh_new * go[b] * (1.0 - tc[b] * tc[b]);
                        dhn[b] = dh_new;
                        dcn[b] = dc_new;
                        dc[b] = (1.0 - mk) * dc[b] + dc_new * gf[b];
                        dh[b] *= 1.0 - mk;
                    }
                    for b in 0..batch {
                        dzi[b] = dcn[b] * gg[b] * gi[b] * (1.0 - gi[b]);
                        dzf[b] = dcn[b] * cp[b] * gf[b] * (1.0 - gf[b]);
                        dzg[b] = dcn[b] * gi[b] * (1.0 - gg[b] * gg[b]);
                        dzo[b] = dhn[b] * tc[b] * go[b] * (1.0 - go[b]);
                    }
                });
            }
            if t > 0 {
                let dzt = c.dz.as_ref().subrows(r0, batch);
                mm(c.dh.as_mut(), true, dzt, self.w_hh.value.transpose());
            }
        }
        // Parameter gradients in three large products.
        mm(
            self.w_ih.grad.as_mut(),
            true,
            c.x.transpose(),
            c.dz.as_ref(),
        );
        if steps > 1 {
            let hp = c.h.as_ref().subrows(0, rows - batch);
            let dz = c.dz.as_ref().subrows(batch, rows - batch);
            mm(self.w_hh.grad.as_mut(), true, hp.transpose(), dz);
        }
        ops::add_col_sums(&mut self.b_ih.grad, c.dz.as_ref());
        ops::add_col_sums(&mut self.b_hh.grad, c.dz.as_ref());
        if input_grad {
            ensure_shape(&mut c.dx, rows, self.w_ih.value.nrows());
            mm(
                c.dx.as_mut(),
                false,
                c.dz.as_ref(),
                self.w_ih.value.transpose(),
            );
            Some(self.cache.dx.as_ref())
        } else {
            None
        }
    }

    /// One inference step for a single sequence: updates `state` in place with input `x`
    /// (`D` values) and leaves the output in `state.h`.
    pub fn step(&self, x: &[f32], state: &mut LstmState) {
        let h = self.hidden();
        assert_eq!(x.len(), self.input_dim(), "Lstm::step: input width");
        let bi = self.b_ih.value.col_as_slice(0);
        let bh = self.b_hh.value.col_as_slice(0);
        for (g, z) in state.z.iter_mut().enumerate() {
            let wi = self.w_ih.value.col_as_slice(g);
            let wh = self.w_hh.value.col_as_slice(g);
            let mut s = bi[g] + bh[g];
            for (a, w) in x.iter().zip(wi) {
                s += a * w;
            }
            for (a, w) in state.h.iter().zip(wh) {
                s += a * w;
            }
            *z = s;
        }
        for j in 0..h {
            let gi = fastmath::sigmoid(state.z[j]);
            let gf = fastmath::sigmoid(state.z[h + j]);
            let gg = fastmath::tanh(state.z[2 * h + j]);
            let go = fastmath::sigmoid(state.z[3 * h + j]);
            let ct = gf * state.c[j] + gi * gg;
            state.c[j] = ct;
            state.h[j] = go * fastmath::tanh(ct);
        }
    }
}

impl Module for Lstm {
    fn params(&self) -> Vec<&Param> {
        vec![&self.w_ih, &self.w_hh, &self.b_ih, &self.b_hh]
    }
    fn params_mut(&mut self) -> Vec<&mut Param> {
        vec![
            &mut self.w_ih,
            &mut self.w_hh,
            &mut self.b_ih,
            &mut self.b_hh,
        ]
    }
    fn param_names(&self) -> Vec<String> {
        ["weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }
}

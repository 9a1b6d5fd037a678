//! Observation embedder in front of both critics and the policy.

use faer::{Mat, MatRef};
use rand::Rng;

use crate::nn::ops::ensure_shape;
use crate::nn::{Activation, Lstm, LstmState, Mlp, Module, Param};

/// Maps observation windows `[L·B, obs_dim]` (time-major stacked, with mask) to embeddings
/// `[L·B, out_dim]`. Only the LSTM uses the history; the others act row by row.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)] // one per agent; boxing buys nothing
pub enum Embedder {
    /// Embedding = observation (plain SAC).
    Identity { dim: usize, out: Mat<f32> },
    /// One dense ReLU layer.
    Dense(Mlp),
    /// One LSTM layer over the window (state from zero at the window start).
    Lstm(Lstm),
}

/// Per-episode recurrent state used when acting.
#[derive(Clone, Debug)]
pub enum EmbedderState {
    Stateless,
    Lstm(LstmState),
}

impl Embedder {
    /// Identity embedder for `obs_dim` observations.
    pub fn identity(obs_dim: usize) -> Self {
        Embedder::Identity {
            dim: obs_dim,
            out: Mat::zeros(0, 0),
        }
    }

    /// One dense ReLU layer `obs_dim → size`.
    pub fn dense<R: Rng + ?Sized>(obs_dim: usize, size: usize, rng: &mut R) -> Self {
        Embedder::Dense(Mlp::new(
            &[obs_dim, size],
            Activation::Relu,
            Activation::Relu,
            rng,
        ))
    }

    /// LSTM `obs_dim → size`.
    pub fn lstm<R: Rng + ?Sized>(obs_dim: usize, size: usize, rng: &mut R) -> Self {
        Embedder::Lstm(Lstm::new(obs_dim, size, rng))
    }

    /// Embedding width.
    pub fn out_dim(&self) -> usize {
        match self {
            Embedder::Identity { dim, .. } => *dim,
            Embedder::Dense(m) => m.out_dim(),
            Embedder::Lstm(l) => l.hidden(),
        }
    }

    /// Forward over a window batch; `mask` and `batch` are used by the LSTM only.
    pub fn forward(&mut self, obs: MatRef<'_, f32>, mask: &[f32], batch: usize) -> MatRef<'_, f32> {
        match self {
            Embedder::Identity { out, .. } => {
                ensure_shape(out, obs.nrows(), obs.ncols());
                out.copy_from(obs);
                out.as_ref()
            }
            Embedder::Dense(m) => m.forward(obs),
            Embedder::Lstm(l) => l.forward(obs, mask, batch),
        }
    }

    /// Output of the last forward pass `[L·B, out_dim]`.
    pub fn output(&self) -> MatRef<'_, f32> {
        match self {
            Embedder::Identity { out, .. } => out.as_ref(),
            Embedder::Dense(m) => m.output(),
            Embedder::Lstm(l) => l.output(),
        }
    }

    /// Backward for `d_emb` `[L·B, out_dim]` of the last forward; accumulates parameter grads.
    pub fn backward(&mut self, d_emb: MatRef<'_, f32>) {
        match self {
            Embedder::Identity { .. } => {}
            Embedder::Dense(m) => {
                m.backward(d_emb, true, false);
            }
            Embedder::Lstm(l) => {
                l.backward(d_emb, false);
            }
        }
    }

    /// Whether this embedder has trainable parameters.
    pub fn has_params(&self) -> bool {
        !matches!(self, Embedder::Identity { .. })
    }

    /// Fresh per-episode state for acting.
    pub fn initial_state(&self) -> EmbedderState {
        match self {
            Embedder::Lstm(l) => EmbedderState::Lstm(LstmState::zeros(l.hidden())),
            _ => EmbedderState::Stateless,
        }
    }

    /// Embeds one observation while acting, advancing the recurrent state.
    pub fn step(&self, obs: &[f32], state: &mut EmbedderState) -> Vec<f32> {
        match (self, state) {
            (Embedder::Identity { .. }, _) => obs.to_vec(),
            (Embedder::Dense(m), _) => m.forward_vec(obs),
            (Embedder::Lstm(l), EmbedderState::Lstm(s)) => {
                l.step(obs, s);
                s.h.clone()
            }
            (Embedder::Lstm(l), st) => {
                let mut s = LstmState::zeros(l.hidden());
                l.step(obs, &mut s);
                let h = s.h.clone();
                *st = EmbedderState::Lstm(s);
                h
            }
        }
    }
}

impl Module for Embedder {
    fn params(&self) -> Vec<&Param> {
        match self {
            Embedder::Identity { .. } => Vec::new(),
            Embedder::Dense(m) => m.params(),
            Embedder::Lstm(l) => l.params(),
        }
    }
    fn params_mut(&mut self) -> Vec<&mut Param> {
        match self {
            Embedder::Identity { .. } => Vec::new(),
            Embedder::Dense(m) => m.params_mut(),
            Embedder::Lstm(l) => l.params_mut(),
        }
    }
    fn param_names(&self) -> Vec<String> {
        match self {
            Embedder::Identity { .. } => Vec::new(),
            Embedder::Dense(m) => m.param_names(),
            Embedder::Lstm(l) => l.param_names(),
        }
    }
}

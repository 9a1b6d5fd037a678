//! Neural-network core on faer (f32, single-threaded `Par::Seq`).
//!
//! Conventions used throughout:
//! - A batch is a `faer::Mat<f32>` with **one sample per row**: shape `[B, features]`.
//! - Sequences (LSTM) are stored *time-major stacked*: `[T·B, D]` with row `t·B + b` holding
//!   step `t` of sequence `b`; [`lstm::stack_batch_first`] converts from batch-first `[B, T, D]`.
//! - Layers do not own optimisers: each parameter is a [`Param`] (value + accumulated gradient),
//!   visited through the [`Module`] trait by [`Adam`], [`polyak_update`], [`clip_grad_norm`] and
//!   the safetensors [`io`].
//! - Weights are stored as `[in, out]` column-major, which is byte-for-byte PyTorch's
//!   `[out, in]` row-major `nn.Linear.weight`, so saving is a plain copy.
//!
//! This module knows nothing about SAC (see `crate::rl`).

pub mod act;
pub mod adam;
pub mod dense;
pub mod error;
pub mod fastmath;
pub mod io;
pub mod lstm;
pub mod mlp;
pub mod ops;
pub mod param;

pub use act::Activation;
pub use adam::Adam;
pub use dense::Dense;
pub use error::NnError;
pub use lstm::{Lstm, LstmState};
pub use mlp::Mlp;
pub use param::{Module, Param, ParamKind, clip_grad_norm, grad_norm, polyak_update, zero_grad};

//! Soft actor-critic with an LSTM observation embedder (Robertshaw et al. 2024, after
//! Karstensen et al. 2023 / stEVE_rl), generic over a Gymnasium-like [`Env`].
//!
//! Read in this order: [`env`] (the environment trait), [`config`] (every hyperparameter),
//! [`replay`] (episode buffer, window sampling), [`embedder`], [`sac`] (networks, acting and
//! one update, top to bottom), [`train`] (the single-threaded loop and evaluation),
//! [`pendulum`] (the verification task) and [`bench`].

pub mod bench;
pub mod config;
pub mod embedder;
pub mod env;
pub mod error;
pub mod pendulum;
pub mod replay;
pub mod sac;
pub mod train;

pub use config::{EmbedderKind, STEVE_UPDATE_TO_DATA, SacConfig};
pub use embedder::Embedder;
pub use env::{Env, Step};
pub use error::RlError;
pub use pendulum::Pendulum;
pub use replay::{EpisodeReplay, SeqBatch};
pub use sac::{Act, ActorState, AveragedPolicy, Losses, PolicyArch, PolicyModel, Sac};
pub use train::{Control, EvalResult, Progress, TrainSummary, evaluate, train};

//! Training and evaluation on the MT task (issue 7): SAC (LSTM embedder trained through Q1)
//! on the navigation environment with the dense (R1), IRL (R2) or shaped (R3) reward, single
//! or dual tracking; periodic deterministic evaluation on the 20 held-out targets with the
//! paper's metrics; run directories with CSV logs, atomic checkpoints, best / final policy
//! weights and evaluation trajectories; resume after a kill.
//!
//! Read in this order: [`config`] (`configs/train.toml`), [`reward`] (the one place that
//! builds the reward), [`expert`] (scripted-expert transitions in the replay), [`eval`] (held-out evaluation), [`rundir`] (files of a run),
//! [`trainer`] (the loop, the workers, resume — its module docs say what is kept).

pub mod anatomies;
pub mod config;
mod error;
pub mod eval;
pub mod expert;
pub mod reward;
pub mod rundir;
pub mod trainer;

pub use anatomies::AnatomiesConfig;
pub use config::{RewardKind, TrainConfig};
pub use error::TrainError;
pub use eval::{
    Acting, EvalEpisode, EvalSummary, eval_targets, evaluate_heldout, evaluate_set,
    evaluate_set_acting,
};
pub use expert::{ExpertConfig, ExpertStats, expert_replay, expert_replay_set};
pub use reward::{SHAPING_ALPHA, load_irl, make_reward, make_reward_with};
pub use rundir::{BestEval, CheckpointState};
pub use trainer::{EvalRecord, Event, ProgressInfo, TrainReport, policy_snapshot, train_run};

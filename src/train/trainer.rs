//! The training run: SAC on the MT environment with held-out evaluation, checkpoints and
//! resume.
//!
//! **Parallelism.** `workers = W ≥ 1`: W rollout threads each step their own clone of the
//! environment with a snapshot of the policy (embedder + head, refreshed at every episode
//! start) and send whole episodes to the learner (this thread), which stores them in the
//! replay and performs `update_to_data` gradient updates per stored exploration step. The
//! channel holds one finished episode per worker, so when the learner falls behind the
//! workers block (the update-to-data ratio is exact; a worker's policy is at most about two
//! episodes old). During an evaluation the workers pause and the episodes run on
//! `eval_threads` threads. Threaded runs are not bit-reproducible (thread timing decides the
//! episode order). `workers = 0`: one thread alternates acting (with the live networks) and
//! updating, step by step, like `rl::train` — reproducible bit for bit.
//!
//! **Anatomies** (`[anatomies]`, [`super::anatomies`]): each episode's training anatomy is
//! drawn from its reset seed (the worker's or, with `workers = 0`, the learner's seed stream),
//! so a resumed `workers = 0` run draws the same anatomies; evaluations run over the held-out
//! set. Generated anatomies are written once to `RUN/anatomies/` and reloaded on resume.
//!
//! **Counting.** Exploration steps are counted when an episode is stored; evaluation,
//! checkpoint and the end of the run are checked at episode boundaries (a run may overshoot
//! `total_steps` by less than one episode; in-progress worker episodes at the end are
//! dropped).
//!
//! **Resume** (`--resume` after a kill -9): restored from `checkpoint.json` + the files it
//! names: every network (online and target critics, embedder, target embedder, policy), log α
//! and Adam's moments; the replay buffer; step, episode, update and evaluation counters and
//! the update-to-data bookkeeping; wall time; the best evaluation and the validation
//! selection, and the next evaluation / checkpoint steps. The Polyak-averaged acting networks
//! (`sac.polyak_policy_tau > 0`) are in the checkpoint's weights.
//!
//! **Evaluation and selection.** Every evaluation runs the held-out episodes and the
//! validation episodes on training targets ([`super::eval::validation_schedule`]) with the
//! evaluated policy (the averaged one with `polyak_policy_tau > 0`, else the online one).
//! Two models are kept: `best.safetensors`, the best held-out evaluation (the paper's
//! selection), and `selected.safetensors`, the best validation (the honest one: chosen
//! without the held-out targets; `selection.json` holds both with their held-out metrics). The RNG streams are not saved: they are re-seeded from (`seed`, step) at
//! the start of every session and after every checkpoint, so with `workers = 0` a resumed run
//! is the uninterrupted run, update for update. The scripted-expert replay (`[expert]`) is
//! rebuilt, identically, and its build time is added to the wall time of every session. CSV
//! rows logged after the checkpoint are removed before appending. A checkpoint of an older
//! version (no moments or replay) resumes as those did: Adam from zero and the learner waiting
//! for `heatup_steps` new transitions of the restored policy. A run directory without a
//! checkpoint is started again from step 0.

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::anatomies::{self, draw_anatomy};
use super::error::io;
use super::eval::{EvalSummary, evaluate_set, evaluate_validation};
use super::expert::{ExpertStats, expert_replay_set};
use super::rundir::{self, BestEval, CheckpointState, Logs, SelectedEval, Selection};
use super::{TrainConfig, TrainError, make_reward};
use crate::anatomy::Split;
use crate::env::{ACT_DIM, EnvConfig, MtEnv, TargetRef};
use crate::rl::{Env, EpisodeReplay, Losses, PolicyModel, Sac, SeqBatch};

/// What the caller (progress bar) is told.
#[derive(Clone, Debug)]
pub enum Event {
    /// After every stored episode.
    Progress(ProgressInfo),
    /// An evaluation starts at `step`.
    EvalStarted { step: u64 },
    /// An evaluation finished.
    Eval(EvalRecord),
    /// The scripted-expert replay is about to be built (`episodes` episodes) ...
    ExpertStarted { episodes: usize },
    /// ... and is ready.
    Expert(ExpertStats),
    /// Something the user should know (one line), e.g. a `--resume` that starts from zero.
    Note(String),
}

#[derive(Clone, Debug)]
pub struct ProgressInfo {
    pub step: u64,
    pub total_steps: u64,
    pub episodes: u64,
    pub updates: u64,
    /// Exploration steps per wall second over the last ~20 episodes.
    pub steps_per_s: f64,
    pub last_success_rate_pct: Option<f64>,
    pub best_success_rate_pct: Option<f64>,
}

#[derive(Clone, Debug)]
pub struct EvalRecord {
    pub eval: u64,
    pub step: u64,
    pub wall_s: f64,
    pub success_rate_pct: f64,
    pub procedure_time_s: Option<f64>,
    pub path_ratio_pct: f64,
    pub eval_wall_s: f64,
    pub best: bool,
    /// Validation success rate (%) on the training targets (`None` without validation).
    pub val_success_rate_pct: Option<f64>,
    /// This evaluation's checkpoint is the best on validation so far.
    pub selected: bool,
}

/// Totals of a training session.
#[derive(Clone, Debug)]
pub struct TrainReport {
    pub run_dir: PathBuf,
    /// Exploration steps of the run (all sessions).
    pub steps: u64,
    /// Exploration steps of this session and their rate (training only, evaluations excluded).
    pub session_steps: u64,
    pub session_train_s: f64,
    pub steps_per_s: f64,
    pub episodes: u64,
    pub updates: u64,
    pub best: Option<BestEval>,
    /// The checkpoint chosen on validation (training targets), with its held-out metrics.
    pub selected: Option<SelectedEval>,
    pub resumed_from: Option<u64>,
}

/// Starts or resumes a run. `cfg` must be resolved (see [`TrainConfig::load`]); on resume the
/// caller passes the run's own `config.toml` (possibly with a new `total_steps` / `workers`).
pub fn train_run(
    cfg: &TrainConfig,
    run_dir: &Path,
    resume: bool,
    observer: &mut dyn FnMut(&Event),
) -> Result<TrainReport, TrainError> {
    let rd_err = |msg: String| TrainError::RunDir {
        path: run_dir.to_path_buf(),
        msg,
    };
    let ckpt_path = run_dir.join(rundir::CHECKPOINT_JSON);
    let state = if resume && !ckpt_path.exists() {
        // Killed before its first checkpoint: nothing to continue, so the run starts again.
        observer(&Event::Note(format!(
            "{} has no checkpoint yet (the run stopped before its first one): starting it again from step 0",
            run_dir.display()
        )));
        rundir::clear_for_restart(run_dir)?;
        None
    } else if resume {
        Some(rundir::read_checkpoint(run_dir)?)
    } else {
        if ckpt_path.exists() || run_dir.join(rundir::TRAIN_CSV).exists() {
            return Err(rd_err(
                "already holds a run: pass --resume to continue it, or choose another --run-dir"
                    .into(),
            ));
        }
        None
    };

    // Environment with the requested tracking and reward; training targets at reset.
    let mut env_cfg = EnvConfig::load(&cfg.env)?;
    env_cfg.tracking = cfg.tracking;
    let mut env = MtEnv::from_config(env_cfg.clone())?;
    let reward = make_reward(cfg.reward, &cfg.irl_models, &env)?;
    env.set_reward(reward);
    env.set_reset_split(Split::Train)?;

    std::fs::create_dir_all(run_dir.join("checkpoints"))
        .map_err(io(run_dir, "cannot create the run directory"))?;
    if let Some(st) = &state {
        rundir::truncate_after(run_dir, st.step, &env.anatomy().id)?;
    } else {
        rundir::write_atomic(
            &run_dir.join(rundir::CONFIG_TOML),
            config_text(cfg).as_bytes(),
        )?;
        let env_text = toml::to_string(&env_cfg).unwrap_or_default();
        rundir::write_atomic(&run_dir.join("env.toml"), env_text.as_bytes())?;
    }
    // The anatomy sets (one environment each; the env config's anatomy alone by default).
    let env_anatomy = env.anatomy().id.clone();
    let sets = anatomies::run_sets(
        cfg.anatomies.as_ref(),
        env,
        &run_dir.join("anatomies"),
        &run_dir.join(rundir::CONFIG_TOML),
    )?;
    if cfg.anatomies.is_some() {
        let same = sets.eval.len() == sets.train.len()
            && sets
                .eval
                .iter()
                .zip(&sets.train)
                .all(|(a, b)| a.anatomy().id == b.anatomy().id);
        observer(&Event::Note(format!(
            "training on {}; evaluating on {} [{:.1} s to generate and build]",
            anatomies::describe(&sets.train),
            if same {
                "their held-out targets".to_string()
            } else {
                format!("the held-out {}", anatomies::describe(&sets.eval))
            },
            sets.build_s
        )));
        for n in &sets.notes {
            observer(&Event::Note(n.clone()));
        }
        let mut others: Vec<&str> = sets
            .train
            .iter()
            .chain(&sets.eval)
            .map(|e| e.anatomy().id.as_str())
            .filter(|id| *id != env_anatomy)
            .collect();
        others.sort_unstable();
        others.dedup();
        if cfg.reward != super::RewardKind::Dense && !others.is_empty() {
            observer(&Event::Note(format!(
                "the {} reward's IRL networks were fitted on demonstrations in `{env_anatomy}`: on the {} other {} they are used as-is (their input is the observation, which means other vessels there)",
                cfg.reward,
                others.len(),
                if others.len() == 1 {
                    "anatomy"
                } else {
                    "anatomies"
                }
            )));
        }
    }
    let mut envs = sets.train;
    let eval_envs = sets.eval;
    let env = &envs[0];
    let logs = Logs::open(run_dir)?;

    // Building the expert replay is part of the run's wall time (every session).
    let setup = Instant::now();
    let expert = if cfg.expert.windows_of(cfg.sac.batch_size) > 0 {
        observer(&Event::ExpertStarted {
            episodes: cfg.expert.episodes,
        });
        let (replay, stats) = expert_replay_set(&envs, &cfg.expert, cfg.eval_threads)?;
        let json = serde_json::to_string_pretty(&stats).unwrap_or_default();
        rundir::write_atomic(&run_dir.join("expert.json"), json.as_bytes())?;
        observer(&Event::Expert(stats));
        Some(replay)
    } else {
        None
    };

    let step0 = state.as_ref().map_or(0, |s| s.step);
    let mut sac_cfg = cfg.sac.clone();
    sac_cfg.reward_scale = cfg.reward_scale.of(cfg.reward);
    let mut sac = Sac::new(&sac_cfg, env.obs_dim(), env.act_dim());
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let mut replay = EpisodeReplay::new(od, ad, cfg.sac.buffer_size);
    // With the checkpoint's replay and Adam moments the run continues exactly as if it had
    // not been stopped (`workers = 0`); checkpoints of older versions lack them.
    let mut exact = false;
    if let Some(st) = &state {
        let moments = sac.load_checkpoint(&run_dir.join(&st.weights), st.updates)?;
        if let Some(rel) = &st.replay {
            replay = EpisodeReplay::load(&run_dir.join(rel), od, ad, cfg.sac.buffer_size)?;
        }
        exact = moments && st.replay.is_some();
        if !exact {
            observer(&Event::Note(format!(
                "the checkpoint at step {} holds no {} (an older mtnav wrote it): resuming without, so the run continues but not exactly as it would have",
                st.step,
                if moments {
                    "replay buffer"
                } else {
                    "Adam moments"
                }
            )));
        }
    }
    let train_ids = envs.iter().map(|e| e.anatomy().id.clone()).collect();
    let mut learner = Learner {
        cfg: cfg.clone(),
        train_ids,
        run_dir: run_dir.to_path_buf(),
        replay,
        expert,
        batch: SeqBatch::new(),
        sample_rng: StdRng::seed_from_u64(0),
        explore_rng: StdRng::seed_from_u64(0),
        seed_rng: StdRng::seed_from_u64(0),
        step: step0,
        episodes: state.as_ref().map_or(0, |s| s.episodes),
        evals: state.as_ref().map_or(0, |s| s.evals),
        wall0: state.as_ref().map_or(0.0, |s| s.wall_s) + setup.elapsed().as_secs_f64(),
        start: Instant::now(),
        eval_time: 0.0,
        next_eval: state.as_ref().map_or(cfg.sac.eval_every, |s| s.next_eval),
        next_checkpoint: state
            .as_ref()
            .map_or(cfg.checkpoint_every, |s| s.next_checkpoint),
        best: state.as_ref().and_then(|s| s.best.clone()),
        selected: state.as_ref().and_then(|s| s.selected.clone()),
        last_success: state.as_ref().and_then(|s| s.last_success_rate_pct),
        last_eval_step: state.as_ref().and_then(|s| s.last_eval_step),
        sessions: state.as_ref().map_or(1, |s| s.sessions + 1),
        learn_from: state.as_ref().filter(|_| exact).and_then(|s| s.learn_from),
        session_updates: state
            .as_ref()
            .filter(|_| exact)
            .map_or(0, |s| s.learned_updates),
        losses: LossAcc::default(),
        window: VecDeque::new(),
        logs,
        eval_envs,
        val_envs: envs.clone(),
        sac,
    };
    learner.window.push_back((0.0, step0));
    learner.reseed();
    // An inexact resume (no replay) refills the replay with the restored policy's actions.
    let random_until = if state.is_some() && !exact {
        0
    } else {
        cfg.sac.heatup_steps
    };

    if learner.step < cfg.sac.total_steps {
        if cfg.workers == 0 {
            learner.run_sync(&mut envs, random_until, observer)?;
        } else {
            learner.run_threaded(&envs, random_until, observer)?;
        }
    }
    learner.finish(observer)?;
    let train_s = (learner.start.elapsed().as_secs_f64() - learner.eval_time).max(1e-9);
    Ok(TrainReport {
        run_dir: run_dir.to_path_buf(),
        steps: learner.step,
        session_steps: learner.step - step0,
        session_train_s: train_s,
        steps_per_s: (learner.step - step0) as f64 / train_s,
        episodes: learner.episodes,
        updates: learner.sac.updates,
        best: learner.best.clone(),
        selected: learner.selected.clone(),
        resumed_from: state.map(|s| s.step),
    })
}

fn config_text(cfg: &TrainConfig) -> String {
    let abs = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let mut resolved = TrainConfig {
        env: abs(&cfg.env),
        irl_models: abs(&cfg.irl_models),
        ..cfg.clone()
    };
    if let Some(a) = &mut resolved.anatomies {
        for it in a.train.iter_mut().chain(a.heldout.iter_mut()) {
            if it.ends_with(".toml") {
                *it = abs(Path::new(it.as_str())).display().to_string();
            }
        }
    }
    // The scale this run's SAC uses.
    resolved.sac.reward_scale = cfg.reward_scale.of(cfg.reward);
    format!(
        "# Resolved training config of this run (mtnav {}); `mtnav train --resume` reads it.\n{}",
        env!("CARGO_PKG_VERSION"),
        resolved.to_toml()
    )
}

/// The online acting part of `sac` (the rollout workers' snapshot).
pub fn policy_snapshot(sac: &Sac) -> PolicyModel {
    sac.online_policy()
}

/// One finished training episode (from a worker, or from the synchronous loop).
struct EpisodeData {
    worker: usize,
    /// Index of the training anatomy.
    anatomy: usize,
    /// `(n + 1) · obs_dim` observations, `n · act_dim` actions, `n` rewards.
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    terminated: bool,
    target: TargetRef,
    success: bool,
    path_ratio: f64,
}

impl EpisodeData {
    fn len(&self) -> usize {
        self.rew.len()
    }
}

#[derive(Default)]
struct LossAcc {
    n: u32,
    sum: [f64; 8],
}

impl LossAcc {
    fn add(&mut self, l: &Losses) {
        let v = [
            l.q1_loss,
            l.q2_loss,
            l.policy_loss,
            l.alpha_loss,
            l.alpha,
            l.entropy,
            l.q_mean,
            l.bc_loss,
        ];
        for (s, x) in self.sum.iter_mut().zip(v) {
            *s += f64::from(x);
        }
        self.n += 1;
    }
    fn take_csv(&mut self) -> String {
        let out = if self.n == 0 {
            ",".repeat(self.sum.len() - 1)
        } else {
            let n = f64::from(self.n);
            self.sum
                .iter()
                .map(|s| format!("{:.6}", s / n))
                .collect::<Vec<_>>()
                .join(",")
        };
        *self = LossAcc::default();
        out
    }
}

struct Learner {
    cfg: TrainConfig,
    /// Ids of the training anatomies (the `anatomy` column of `train.csv`).
    train_ids: Vec<String>,
    run_dir: PathBuf,
    sac: Sac,
    replay: EpisodeReplay,
    /// Scripted-expert transitions (`[expert]`), sampled beside `replay`.
    expert: Option<EpisodeReplay>,
    batch: SeqBatch,
    /// Replay sampling, exploration noise and reset seeds (`workers = 0`); re-seeded from
    /// (`seed`, step) at the start of a session and after every checkpoint ([`Learner::reseed`]).
    sample_rng: StdRng,
    explore_rng: StdRng,
    seed_rng: StdRng,
    step: u64,
    episodes: u64,
    evals: u64,
    wall0: f64,
    start: Instant,
    /// Seconds of this session spent evaluating.
    eval_time: f64,
    next_eval: u64,
    next_checkpoint: u64,
    best: Option<BestEval>,
    /// The best checkpoint on validation so far.
    selected: Option<SelectedEval>,
    last_success: Option<f64>,
    last_eval_step: Option<u64>,
    sessions: u64,
    /// Step at which updates began in this session (replay ≥ heatup).
    learn_from: Option<u64>,
    session_updates: u64,
    losses: LossAcc,
    /// (session seconds, step) of recent episode ends, for steps/s.
    window: VecDeque<(f64, u64)>,
    logs: Logs,
    /// The evaluation environments (one per held-out anatomy).
    eval_envs: Vec<MtEnv>,
    /// The training environments (one per training anatomy) for validation episodes.
    val_envs: Vec<MtEnv>,
}

impl Learner {
    fn wall_s(&self) -> f64 {
        self.wall0 + self.start.elapsed().as_secs_f64()
    }

    /// Re-seeds every random stream of the learner from (`seed`, current step): at the start
    /// of a session and after each checkpoint, so a run resumed from a checkpoint draws the
    /// same numbers as the uninterrupted run (no RNG state needs saving).
    fn reseed(&mut self) {
        let (seed, step) = (self.cfg.sac.seed, self.step);
        self.sac.reseed_updates(
            seed.wrapping_add(step.wrapping_mul(0x9E37_79B9))
                .wrapping_add(0x5AC0_5AC0),
        );
        self.sample_rng = StdRng::seed_from_u64(seed ^ 0x0BA7_C400 ^ step);
        self.explore_rng = StdRng::seed_from_u64(seed ^ 0x00E1_9A0E ^ step);
        self.seed_rng = StdRng::seed_from_u64(seed ^ 0x5EED_0000 ^ step);
    }

    /// Updates owed by the update-to-data ratio.
    fn owed_updates(&mut self) -> u64 {
        let heat = self.cfg.sac.heatup_steps.max(1) as usize;
        if self.learn_from.is_none() {
            if self.replay.len() < heat.max(self.cfg.sac.batch_size.min(heat)) {
                return 0;
            }
            self.learn_from = Some(self.step);
        }
        let from = self.learn_from.unwrap_or(self.step);
        let target = (self.cfg.sac.update_to_data * (self.step - from) as f64).floor() as u64;
        target.saturating_sub(self.session_updates)
    }

    /// One SAC update; a non-finite loss, α or Q stops the run ([`TrainError::Diverged`])
    /// before it reaches the logs or a saved file.
    fn update_once(&mut self) -> Result<(), TrainError> {
        let c = &self.cfg.sac;
        let (other, n_other) = match &self.expert {
            Some(e) => (e, self.cfg.expert.windows_of(c.batch_size)),
            None => (&self.replay, 0),
        };
        self.replay.sample_with(
            other,
            n_other,
            c.batch_size,
            c.seq_len,
            c.burn_in,
            &mut self.sample_rng,
            &mut self.batch,
        );
        let l = self.sac.update(&self.batch);
        if let Some(what) = l.non_finite() {
            return Err(TrainError::Diverged {
                step: self.step,
                update: self.sac.updates,
                what,
            });
        }
        self.losses.add(&l);
        self.session_updates += 1;
        Ok(())
    }

    /// `Err` if a stored reward is not finite.
    fn check_rewards(&self, rew: &[f32], target: &TargetRef) -> Result<(), TrainError> {
        match rew.iter().position(|r| !r.is_finite()) {
            None => Ok(()),
            Some(i) => Err(TrainError::NonFiniteReward {
                reward: self.cfg.reward.to_string(),
                value: f64::from(rew[i]),
                step: self.step + i as u64 + 1,
                target: target.to_string(),
            }),
        }
    }

    /// Stores a finished episode's transitions (threaded mode).
    fn store(&mut self, ep: &EpisodeData) {
        self.replay
            .push_episode(&ep.obs, &ep.act, &ep.rew, ep.terminated);
        self.step += ep.len() as u64;
    }

    /// Bookkeeping after an episode's steps are counted: log, evaluate, checkpoint. Returns
    /// `true` when the run is complete.
    fn episode_done(
        &mut self,
        ep: &EpisodeData,
        pause: Option<&AtomicBool>,
        observer: &mut dyn FnMut(&Event),
    ) -> Result<bool, TrainError> {
        self.episodes += 1;
        let t = self.start.elapsed().as_secs_f64() - self.eval_time;
        self.window.push_back((t, self.step));
        while self.window.len() > 21 {
            self.window.pop_front();
        }
        let sps = match (self.window.front(), self.window.back()) {
            (Some(a), Some(b)) if b.0 > a.0 => (b.1 - a.1) as f64 / (b.0 - a.0),
            _ => 0.0,
        };
        let ret: f64 = ep.rew.iter().map(|&r| f64::from(r)).sum();
        let losses = self.losses.take_csv();
        let wall = self.wall_s();
        writeln!(
            self.logs.train,
            "{},{},{},{},{:.5},{},{},{:.2},{},{losses},{},{sps:.2},{wall:.1}",
            self.step,
            self.episodes,
            ep.worker,
            ep.target,
            ret,
            ep.len(),
            u8::from(ep.success),
            100.0 * ep.path_ratio,
            self.sac.updates,
            self.train_ids.get(ep.anatomy).map_or("?", String::as_str),
        )
        .map_err(io(&self.run_dir.join(rundir::TRAIN_CSV), "cannot write"))?;
        // One row per few seconds: flush so `tail -f train.csv` follows the run.
        self.logs
            .train
            .flush()
            .map_err(io(&self.run_dir.join(rundir::TRAIN_CSV), "cannot write"))?;
        observer(&Event::Progress(ProgressInfo {
            step: self.step,
            total_steps: self.cfg.sac.total_steps,
            episodes: self.episodes,
            updates: self.sac.updates,
            steps_per_s: sps,
            last_success_rate_pct: self.last_success,
            best_success_rate_pct: self.best.as_ref().map(|b| b.success_rate_pct),
        }));
        let done = self.step >= self.cfg.sac.total_steps;
        if self.step >= self.next_eval && !done {
            if let Some(p) = pause {
                p.store(true, Ordering::SeqCst);
            }
            let r = self.evaluate(observer);
            if let Some(p) = pause {
                p.store(false, Ordering::SeqCst);
            }
            r?;
            self.checkpoint()?;
        } else if self.step >= self.next_checkpoint && !done {
            self.checkpoint()?;
        }
        Ok(done)
    }

    fn evaluate(&mut self, observer: &mut dyn FnMut(&Event)) -> Result<(), TrainError> {
        observer(&Event::EvalStarted { step: self.step });
        while self.next_eval <= self.step {
            self.next_eval += self.cfg.sac.eval_every;
        }
        let t0 = Instant::now();
        // The averaged policy with `polyak_policy_tau > 0`, else the online one.
        let policy = self.sac.eval_policy();
        let kept = rundir::eval_policy_path(&self.run_dir, self.step);
        if let Some(dir) = kept.parent() {
            std::fs::create_dir_all(dir).map_err(io(dir, "cannot create directory"))?;
        }
        policy.save(&kept)?;
        let s: EvalSummary = evaluate_set(
            &policy,
            &self.eval_envs,
            self.cfg.sac.eval_episodes,
            self.cfg.eval_threads,
            self.cfg.trajectories,
        )?;
        let v = evaluate_validation(
            &policy,
            &self.val_envs,
            self.cfg.validation_targets,
            self.cfg.eval_threads,
        )?;
        self.evals += 1;
        let wall = self.wall_s();
        // The paper's selection: the best held-out evaluation.
        let is_best = self
            .best
            .as_ref()
            .is_none_or(|b| s.better_than(b.success_rate_pct, b.procedure_time_s));
        if is_best {
            policy.save(&self.run_dir.join("best.safetensors"))?;
            let b = BestEval {
                step: self.step,
                success_rate_pct: s.success_rate_pct,
                procedure_time_s: s.procedure_time_s,
                path_ratio_pct: s.path_ratio_pct,
                wall_s: wall,
            };
            let json = serde_json::to_string_pretty(&b).unwrap_or_default();
            rundir::write_atomic(&self.run_dir.join("best_eval.json"), json.as_bytes())?;
            self.best = Some(b);
        }
        // The honest one: the best on the validation (training) targets.
        let is_selected = v.as_ref().is_some_and(|v| {
            self.selected.as_ref().is_none_or(|b| {
                v.better_or_higher_return(
                    b.val_success_rate_pct,
                    b.val_procedure_time_s,
                    b.val_mean_return,
                )
            })
        });
        if let Some(v) = v.as_ref().filter(|_| is_selected) {
            policy.save(&self.run_dir.join("selected.safetensors"))?;
            self.selected = Some(SelectedEval {
                step: self.step,
                val_episodes: v.episodes.len(),
                val_success_rate_pct: v.success_rate_pct,
                val_procedure_time_s: v.procedure_time_s,
                val_mean_return: v.mean_return,
                success_rate_pct: s.success_rate_pct,
                procedure_time_s: s.procedure_time_s,
                path_ratio_pct: s.path_ratio_pct,
                wall_s: wall,
            });
        }
        if is_best || is_selected {
            let sel = Selection {
                paper: self.best.clone(),
                validation: self.selected.clone(),
            };
            let json = serde_json::to_string_pretty(&sel).unwrap_or_default();
            rundir::write_atomic(&self.run_dir.join(rundir::SELECTION_JSON), json.as_bytes())?;
        }
        rundir::log_eval(
            &mut self.logs,
            &self.run_dir,
            self.evals,
            self.step,
            wall,
            self.sac.updates,
            &s,
            is_best,
            v.as_ref(),
            is_selected,
        )?;
        if self.cfg.trajectories {
            let hz = self.eval_envs[0].sim().config().control_hz;
            let anatomies: Vec<_> = self.eval_envs.iter().map(|e| e.anatomy().clone()).collect();
            let p = rundir::trajectory_path(&self.run_dir, self.step);
            rundir::write_trajectories(&p, &s, &anatomies, hz)?;
            if is_best {
                rundir::write_trajectories(
                    &self.run_dir.join("best_trajectories.csv"),
                    &s,
                    &anatomies,
                    hz,
                )?;
            }
        }
        self.last_success = Some(s.success_rate_pct);
        self.last_eval_step = Some(self.step);
        self.eval_time += t0.elapsed().as_secs_f64();
        observer(&Event::Eval(EvalRecord {
            eval: self.evals,
            step: self.step,
            wall_s: wall,
            success_rate_pct: s.success_rate_pct,
            procedure_time_s: s.procedure_time_s,
            path_ratio_pct: s.path_ratio_pct,
            eval_wall_s: s.wall_s + v.as_ref().map_or(0.0, |v| v.wall_s),
            best: is_best,
            val_success_rate_pct: v.as_ref().map(|v| v.success_rate_pct),
            selected: is_selected,
        }));
        Ok(())
    }

    /// Writes `checkpoints/ckpt-STEP.safetensors`, then `checkpoint.json` naming it (both
    /// atomic; the CSVs are flushed first), then deletes older checkpoint weights.
    fn checkpoint(&mut self) -> Result<(), TrainError> {
        while self.next_checkpoint <= self.step {
            self.next_checkpoint += self.cfg.checkpoint_every;
        }
        self.logs.flush(&self.run_dir)?;
        let stem = format!("ckpt-{:09}", self.step);
        let rel = format!("checkpoints/{stem}.safetensors");
        let replay_rel = format!("checkpoints/{stem}.replay.safetensors");
        self.sac.save_checkpoint(&self.run_dir.join(&rel))?;
        self.replay.save(&self.run_dir.join(&replay_rel))?;
        let st = CheckpointState {
            format: rundir::CHECKPOINT_FORMAT.into(),
            step: self.step,
            episodes: self.episodes,
            updates: self.sac.updates,
            evals: self.evals,
            wall_s: self.wall_s(),
            next_eval: self.next_eval,
            next_checkpoint: self.next_checkpoint,
            best: self.best.clone(),
            selected: self.selected.clone(),
            last_success_rate_pct: self.last_success,
            last_eval_step: self.last_eval_step,
            weights: rel.clone(),
            sessions: self.sessions,
            replay: Some(replay_rel),
            learn_from: self.learn_from,
            learned_updates: self.session_updates,
        };
        let json = serde_json::to_string_pretty(&st).unwrap_or_default();
        rundir::write_atomic(&self.run_dir.join(rundir::CHECKPOINT_JSON), json.as_bytes())?;
        if let Ok(rd) = std::fs::read_dir(self.run_dir.join("checkpoints")) {
            let keep = format!("{stem}.");
            for e in rd.flatten() {
                if !e.file_name().to_string_lossy().starts_with(&keep) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        self.reseed();
        Ok(())
    }

    /// End of the session: a last evaluation (unless one ran at this step), final weights and
    /// checkpoint.
    fn finish(&mut self, observer: &mut dyn FnMut(&Event)) -> Result<(), TrainError> {
        if self.last_eval_step != Some(self.step) {
            self.evaluate(observer)?;
        }
        self.sac
            .eval_policy()
            .save(&self.run_dir.join("final.safetensors"))?;
        self.checkpoint()
    }

    /// `workers = 0`: act and update in one thread, step by step.
    fn run_sync(
        &mut self,
        envs: &mut [MtEnv],
        random_until: u64,
        observer: &mut dyn FnMut(&Event),
    ) -> Result<(), TrainError> {
        let ad = self.sac.act_dim;
        loop {
            let seed: u64 = self.seed_rng.random();
            let a = draw_anatomy(seed, envs.len());
            let env = &mut envs[a];
            let obs0 = env.reset(seed);
            let target = env.target().clone();
            let mut ep = EpisodeData {
                worker: 0,
                anatomy: a,
                obs: obs0.clone(),
                act: Vec::new(),
                rew: Vec::new(),
                terminated: false,
                target,
                success: false,
                path_ratio: 0.0,
            };
            self.replay.start_episode(&obs0);
            let mut state = self.sac.initial_state();
            let mut obs = obs0;
            loop {
                let pa = self.sac.act(&obs, &mut state, false, &mut self.explore_rng);
                let a: Vec<f32> = if self.step < random_until {
                    (0..ad)
                        .map(|_| self.explore_rng.random_range(-1.0f32..=1.0))
                        .collect()
                } else {
                    pa
                };
                let st = env.step(&a);
                self.check_rewards(&[st.reward as f32], &ep.target)?;
                self.replay
                    .push(&a, st.reward as f32, &st.obs, st.terminated, st.truncated);
                self.step += 1;
                ep.act.extend_from_slice(&a);
                ep.rew.push(st.reward as f32);
                for _ in 0..self.owed_updates() {
                    self.update_once()?;
                }
                obs = st.obs;
                if st.terminated || st.truncated {
                    ep.terminated = st.terminated;
                    break;
                }
            }
            ep.success = env.info().success;
            ep.path_ratio = env.info().path_ratio;
            if self.episode_done(&ep, None, observer)? {
                return Ok(());
            }
        }
    }

    /// `workers ≥ 1`: rollout threads + this learner thread.
    fn run_threaded(
        &mut self,
        envs: &[MtEnv],
        random_until: u64,
        observer: &mut dyn FnMut(&Event),
    ) -> Result<(), TrainError> {
        let w = self.cfg.workers;
        let shared = Shared {
            policy: Mutex::new(Arc::new(policy_snapshot(&self.sac))),
            stop: AtomicBool::new(false),
            pause: AtomicBool::new(false),
            started: AtomicU64::new(self.step),
            random_until,
        };
        let (tx, rx) = sync_channel::<EpisodeData>(w);
        let seed = self.cfg.sac.seed;
        let step0 = self.step;
        std::thread::scope(|s| {
            for k in 0..w {
                let tx = tx.clone();
                let mut envs = envs.to_vec();
                let shared = &shared;
                s.spawn(move || {
                    let rng =
                        StdRng::seed_from_u64(seed ^ 0x00E1_9A0E ^ step0 ^ ((k as u64 + 1) << 40));
                    worker(k, &mut envs, shared, tx, rng);
                });
            }
            drop(tx);
            let r = self.learn(&rx, &shared, observer);
            shared.stop.store(true, Ordering::SeqCst);
            drop(rx);
            r
        })
    }

    fn learn(
        &mut self,
        rx: &Receiver<EpisodeData>,
        shared: &Shared,
        observer: &mut dyn FnMut(&Event),
    ) -> Result<(), TrainError> {
        // The learner may lag the update-to-data ratio by at most one episode's worth of
        // updates before it stops taking episodes (the workers then block on the channel).
        let lag = (self.eval_envs[0].config().max_steps as f64 * self.cfg.sac.update_to_data).ceil()
            as u64;
        loop {
            let owed = self.owed_updates();
            let msg = if owed > lag {
                self.update_once()?;
                None
            } else if owed > 0 {
                self.update_once()?;
                match rx.try_recv() {
                    Ok(ep) => Some(ep),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => return Ok(()),
                }
            } else {
                match rx.recv_timeout(Duration::from_secs(1)) {
                    Ok(ep) => Some(ep),
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
                    Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
                }
            };
            if let Some(ep) = msg {
                self.check_rewards(&ep.rew, &ep.target)?;
                self.store(&ep);
                let done = self.episode_done(&ep, Some(&shared.pause), observer)?;
                if let Ok(mut p) = shared.policy.lock() {
                    *p = Arc::new(policy_snapshot(&self.sac));
                }
                if done {
                    return Ok(());
                }
            }
        }
    }
}

struct Shared {
    policy: Mutex<Arc<PolicyModel>>,
    stop: AtomicBool,
    pause: AtomicBool,
    /// Exploration steps started by all workers (for the random-action heat-up).
    started: AtomicU64,
    random_until: u64,
}

/// A rollout worker: whole episodes with the latest policy snapshot, until `stop`.
fn worker(
    k: usize,
    envs: &mut [MtEnv],
    shared: &Shared,
    tx: SyncSender<EpisodeData>,
    mut rng: StdRng,
) {
    let ad = ACT_DIM;
    while !shared.stop.load(Ordering::Relaxed) {
        let policy = match shared.policy.lock() {
            Ok(p) => p.clone(),
            Err(_) => return,
        };
        let seed: u64 = rng.random();
        let a = draw_anatomy(seed, envs.len());
        let env = &mut envs[a];
        let obs0 = env.reset(seed);
        let mut ep = EpisodeData {
            worker: k,
            anatomy: a,
            obs: obs0.clone(),
            act: Vec::new(),
            rew: Vec::new(),
            terminated: false,
            target: env.target().clone(),
            success: false,
            path_ratio: 0.0,
        };
        let mut state = policy.initial_state();
        let mut obs = obs0;
        loop {
            while shared.pause.load(Ordering::Relaxed) {
                if shared.stop.load(Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            if shared.stop.load(Ordering::Relaxed) {
                return;
            }
            let pa = policy.act(&obs, &mut state, false, &mut rng);
            let a: Vec<f32> =
                if shared.started.fetch_add(1, Ordering::Relaxed) < shared.random_until {
                    (0..ad).map(|_| rng.random_range(-1.0f32..=1.0)).collect()
                } else {
                    pa
                };
            let st = env.step(&a);
            ep.act.extend_from_slice(&a);
            ep.rew.push(st.reward as f32);
            ep.obs.extend_from_slice(&st.obs);
            obs = st.obs;
            if st.terminated || st.truncated {
                ep.terminated = st.terminated;
                break;
            }
        }
        ep.success = env.info().success;
        ep.path_ratio = env.info().path_ratio;
        if tx.send(ep).is_err() {
            return;
        }
    }
}

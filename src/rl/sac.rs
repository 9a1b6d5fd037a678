//! Soft actor-critic (CleanRL-style, top to bottom) with a shared observation embedder.
//!
//! Networks: embedder `E` (LSTM, dense or identity), twin critics `Q1, Q2` on `[E(o), a]`,
//! target critics `Q1', Q2'` and a target embedder `E'` (Polyak τ), and a tanh-squashed
//! Gaussian policy `π` on `E(o)` that outputs mean and log-std (clamped to
//! `[log_std_min, log_std_max]`). As in the paper and stEVE_rl, **the embedder is trained only
//! through the Q1 loss**: Q2 and the policy read `E(o)` detached. Entropy coefficient α is
//! tuned automatically towards the target entropy −dim(A). Evaluation acts with `tanh(mean)`.
//!
//! One [`Sac::update`] on a [`SeqBatch`]:
//! 1. target `y = r + γ(1 − done)(min(Q1', Q2')(E'(o'), a') − α log π(a'|E(o')))`, `a' ~ π`;
//! 2. critics: mean-squared error of Q1 and Q2 to `y`; gradients of Q1 flow into `E`;
//! 3. policy: minimise `α log π(ã|E(o)) − min(Q1, Q2)(E(o), ã)`, `ã ~ π` reparameterised,
//!    with the updated critics but the embedding `E(o)` computed in step 1 (saves one LSTM
//!    pass; the embedder moved by only one Adam step since);
//! 4. α: minimise `−α (log π + target_entropy)` in log α;
//! 5. Polyak update of `Q1', Q2', E'`;
//! 6. with `polyak_policy_tau = r > 0`: the averaged acting networks `Ē, π̄ ← (1 − r)·(Ē, π̄) +
//!    r·(E, π)` (Polyak–Ruppert iterate averaging as an exponential moving average; not in the
//!    paper), which evaluation acts with ([`Sac::eval_policy`]).
//!
//! All losses are averaged over real transitions (padding has weight 0).

use std::path::Path;

use faer::{Mat, MatRef};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::config::{EmbedderKind, SacConfig};
use super::embedder::{Embedder, EmbedderState};
use super::error::RlError;
use super::replay::SeqBatch;
use crate::nn::adam::AdamMoments;
use crate::nn::ops::ensure_shape;
use crate::nn::param::copy_params;
use crate::nn::{
    Activation, Adam, Mlp, Module, Param, clip_grad_norm, io, polyak_update, zero_grad,
};

const LN_2: f32 = std::f32::consts::LN_2;
const HALF_LN_2PI: f32 = 0.918_938_5;

/// Scalar diagnostics of one update (means over real transitions).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Losses {
    pub q1_loss: f32,
    pub q2_loss: f32,
    pub policy_loss: f32,
    pub alpha_loss: f32,
    /// Entropy coefficient after the update.
    pub alpha: f32,
    /// −mean log π of the policy's actions (a Monte-Carlo entropy estimate).
    pub entropy: f32,
    /// Mean ‖tanh μ − a‖² over the demonstration transitions (0 without behaviour cloning).
    pub bc_loss: f32,
    /// Mean Q1 of the replayed transitions.
    pub q_mean: f32,
}

impl Losses {
    /// The first NaN or infinite diagnostic, named (`None` if all are finite). A non-finite
    /// loss or Q means the networks diverged (their parameters are then non-finite too).
    pub fn non_finite(&self) -> Option<String> {
        [
            ("Q1 loss", self.q1_loss),
            ("Q2 loss", self.q2_loss),
            ("policy loss", self.policy_loss),
            ("alpha loss", self.alpha_loss),
            ("alpha", self.alpha),
            ("entropy", self.entropy),
            ("behaviour-cloning loss", self.bc_loss),
            ("mean Q", self.q_mean),
        ]
        .into_iter()
        .find(|(_, v)| !v.is_finite())
        .map(|(name, v)| format!("{name} is {v}"))
    }
}

/// Architecture description stored next to policy / checkpoint weights (JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyArch {
    /// `"mtnav-sac-policy-v1"` or `"mtnav-sac-checkpoint-v1"`.
    pub format: String,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Hidden widths of the policy (and critic) heads.
    pub hidden: Vec<usize>,
    pub embedder: EmbedderKind,
    pub embedder_size: usize,
    pub log_std_min: f32,
    pub log_std_max: f32,
}

/// Per-episode acting state (the embedder's recurrent state). Create one per environment
/// and call [`ActorState::reset`] at every episode start.
#[derive(Clone, Debug)]
pub struct ActorState {
    emb: EmbedderState,
    fresh: EmbedderState,
}

impl ActorState {
    fn new(e: &Embedder) -> Self {
        let s = e.initial_state();
        Self {
            emb: s.clone(),
            fresh: s,
        }
    }

    /// Forget the history (new episode).
    pub fn reset(&mut self) {
        self.emb = self.fresh.clone();
    }
}

fn build_embedder(kind: EmbedderKind, size: usize, obs_dim: usize, rng: &mut StdRng) -> Embedder {
    match (kind, size) {
        (EmbedderKind::Mlp, 0) => Embedder::identity(obs_dim),
        (EmbedderKind::Mlp, s) => Embedder::dense(obs_dim, s, rng),
        (EmbedderKind::Lstm, s) => Embedder::lstm(obs_dim, s, rng),
    }
}

fn build_policy(emb_dim: usize, hidden: &[usize], act_dim: usize, rng: &mut StdRng) -> Mlp {
    let mut sizes = vec![emb_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(2 * act_dim);
    Mlp::new(&sizes, Activation::Relu, Activation::Identity, rng)
}

fn build_critic(in_dim: usize, hidden: &[usize], layer_norm: bool, rng: &mut StdRng) -> Mlp {
    let mut sizes = vec![in_dim];
    sizes.extend_from_slice(hidden);
    sizes.push(1);
    let q = Mlp::new(&sizes, Activation::Relu, Activation::Identity, rng);
    if layer_norm { q.with_layer_norm() } else { q }
}

/// One action from embedder + policy head (shared by [`Sac`] and [`PolicyModel`]).
#[allow(clippy::too_many_arguments)]
fn act_with(
    embedder: &Embedder,
    policy: &Mlp,
    act_dim: usize,
    log_std: (f32, f32),
    obs: &[f32],
    state: &mut ActorState,
    deterministic: bool,
    rng: &mut StdRng,
) -> Vec<f32> {
    let z = embedder.step(obs, &mut state.emb);
    let out = policy.forward_vec(&z);
    (0..act_dim)
        .map(|j| {
            let mean = out[j];
            if deterministic {
                mean.tanh()
            } else {
                let std = out[act_dim + j].clamp(log_std.0, log_std.1).exp();
                let eps: f32 = rng.sample(StandardNormal);
                (mean + std * eps).tanh()
            }
        })
        .collect()
}

/// Reparameterised tanh-Gaussian samples for a batch of policy outputs.
#[derive(Clone, Debug)]
struct Sample {
    /// Noise ε `[N, A]`.
    eps: Mat<f32>,
    /// Squashed actions `tanh(μ + σε)` `[N, A]`.
    act: Mat<f32>,
    /// σ `[N, A]` (0 marks a clamped log-std, whose gradient is zero).
    std: Mat<f32>,
    /// log π per row.
    logp: Vec<f32>,
}

impl Sample {
    fn new() -> Self {
        Self {
            eps: Mat::zeros(0, 0),
            act: Mat::zeros(0, 0),
            std: Mat::zeros(0, 0),
            logp: Vec::new(),
        }
    }

    /// Samples from policy outputs `out` `[N, 2A]` (mean, raw log-std).
    fn draw(&mut self, out: MatRef<'_, f32>, act_dim: usize, ls: (f32, f32), rng: &mut StdRng) {
        let n = out.nrows();
        ensure_shape(&mut self.eps, n, act_dim);
        ensure_shape(&mut self.act, n, act_dim);
        ensure_shape(&mut self.std, n, act_dim);
        self.logp.clear();
        self.logp.resize(n, 0.0);
        for j in 0..act_dim {
            for r in 0..n {
                let mean = out[(r, j)];
                let raw = out[(r, act_dim + j)];
                let log_std = raw.clamp(ls.0, ls.1);
                let std = log_std.exp();
                let eps: f32 = rng.sample(StandardNormal);
                let u = mean + std * eps;
                let a = u.tanh();
                // log(1 − tanh²u) = 2(ln 2 − u − softplus(−2u)), numerically stable.
                let x = -2.0 * u;
                let softplus = x.max(0.0) + (-x.abs()).exp().ln_1p();
                let log_det = 2.0 * (LN_2 - u - softplus);
                self.logp[r] += -0.5 * eps * eps - log_std - HALF_LN_2PI - log_det;
                self.eps[(r, j)] = eps;
                self.act[(r, j)] = a;
                self.std[(r, j)] = if raw > ls.0 && raw < ls.1 { std } else { 0.0 };
            }
        }
    }
}

/// A trained policy for acting only: embedder + Gaussian policy head, loaded from a file
/// written by [`Sac::save_policy`].
#[derive(Clone, Debug)]
pub struct PolicyModel {
    pub arch: PolicyArch,
    pub embedder: Embedder,
    pub policy: Mlp,
}

impl PolicyModel {
    /// Loads `path` (safetensors) and its architecture JSON (`path.with_extension("json")`).
    pub fn load(path: &Path) -> Result<Self, RlError> {
        let arch: PolicyArch = io::load_arch(path)?;
        let mut rng = StdRng::seed_from_u64(0);
        let mut embedder =
            build_embedder(arch.embedder, arch.embedder_size, arch.obs_dim, &mut rng);
        let mut policy = build_policy(embedder.out_dim(), &arch.hidden, arch.act_dim, &mut rng);
        io::load(
            path,
            &mut [("embedder", &mut embedder), ("policy", &mut policy)],
        )?;
        Ok(Self {
            arch,
            embedder,
            policy,
        })
    }

    /// Saves it as [`Sac::save_policy`] does (safetensors + architecture JSON, atomic).
    pub fn save(&self, path: &Path) -> Result<(), RlError> {
        io::save(
            path,
            &[("embedder", &self.embedder), ("policy", &self.policy)],
            &self.arch,
        )?;
        Ok(())
    }

    /// Fresh acting state.
    pub fn initial_state(&self) -> ActorState {
        ActorState::new(&self.embedder)
    }

    /// Action in `[−1, 1]^A` for observation `obs`; `deterministic` = `tanh(mean)`.
    pub fn act(
        &self,
        obs: &[f32],
        state: &mut ActorState,
        deterministic: bool,
        rng: &mut StdRng,
    ) -> Vec<f32> {
        let ls = (self.arch.log_std_min, self.arch.log_std_max);
        act_with(
            &self.embedder,
            &self.policy,
            self.arch.act_dim,
            ls,
            obs,
            state,
            deterministic,
            rng,
        )
    }
}

/// Anything that maps an observation history to an action ([`Sac`], [`PolicyModel`]).
pub trait Act {
    /// Fresh per-episode state.
    fn initial_state(&self) -> ActorState;
    /// Action in `[−1, 1]^A` for the newest observation, advancing `state`.
    fn act(
        &self,
        obs: &[f32],
        state: &mut ActorState,
        deterministic: bool,
        rng: &mut StdRng,
    ) -> Vec<f32>;
}

impl Act for PolicyModel {
    fn initial_state(&self) -> ActorState {
        PolicyModel::initial_state(self)
    }
    fn act(
        &self,
        obs: &[f32],
        state: &mut ActorState,
        deterministic: bool,
        rng: &mut StdRng,
    ) -> Vec<f32> {
        PolicyModel::act(self, obs, state, deterministic, rng)
    }
}

impl Act for Sac {
    fn initial_state(&self) -> ActorState {
        Sac::initial_state(self)
    }
    fn act(
        &self,
        obs: &[f32],
        state: &mut ActorState,
        deterministic: bool,
        rng: &mut StdRng,
    ) -> Vec<f32> {
        Sac::act(self, obs, state, deterministic, rng)
    }
}

/// Reusable buffers of [`Sac::update`].
#[derive(Clone, Debug)]
struct Scratch {
    next: Sample,
    cur: Sample,
    y: Vec<f32>,
    dq1: Mat<f32>,
    dq2: Mat<f32>,
    d_emb: Mat<f32>,
    d_act: Mat<f32>,
    d_pol: Mat<f32>,
    min_is_q1: Vec<bool>,
    minq: Vec<f32>,
}

/// The SAC agent: all networks, optimisers and the update noise RNG.
#[derive(Clone, Debug)]
pub struct Sac {
    pub cfg: SacConfig,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub embedder: Embedder,
    pub embedder_target: Embedder,
    pub q1: Mlp,
    pub q2: Mlp,
    pub q1_target: Mlp,
    pub q2_target: Mlp,
    pub policy: Mlp,
    /// The exponential moving average of `embedder` and `policy` (`polyak_policy_tau > 0`).
    pub averaged: Option<AveragedPolicy>,
    /// log α, a `[1]` vector parameter.
    pub log_alpha: Param,
    pub target_entropy: f32,
    q_opt: Adam,
    policy_opt: Adam,
    alpha_opt: Adam,
    rng: StdRng,
    /// Updates done so far.
    pub updates: u64,
    s: Scratch,
}

impl Sac {
    /// New agent for `obs_dim` observations and `act_dim` actions; all initial weights and
    /// the update noise come from `cfg.seed`.
    pub fn new(cfg: &SacConfig, obs_dim: usize, act_dim: usize) -> Self {
        let mut rng = StdRng::seed_from_u64(cfg.seed);
        let embedder = build_embedder(cfg.embedder, cfg.embedder_size, obs_dim, &mut rng);
        let e = embedder.out_dim();
        let q1 = build_critic(e + act_dim, &cfg.hidden, cfg.critic_layer_norm, &mut rng);
        let q2 = build_critic(e + act_dim, &cfg.hidden, cfg.critic_layer_norm, &mut rng);
        let policy = build_policy(e, &cfg.hidden, act_dim, &mut rng);
        let z = || Mat::zeros(0, 0);
        let averaged = (cfg.polyak_policy_tau > 0.0).then(|| AveragedPolicy {
            embedder: embedder.clone(),
            policy: policy.clone(),
        });
        Self {
            averaged,
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            embedder_target: embedder.clone(),
            embedder,
            q1_target: q1.clone(),
            q2_target: q2.clone(),
            q1,
            q2,
            policy,
            log_alpha: Param::vector(&[cfg.init_alpha.ln()]),
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f32)),
            q_opt: Adam::new(cfg.q_lr),
            policy_opt: Adam::new(cfg.policy_lr),
            alpha_opt: Adam::new(cfg.alpha_lr),
            rng: StdRng::seed_from_u64(cfg.seed.wrapping_add(0x5AC0_5AC0)),
            updates: 0,
            s: Scratch {
                next: Sample::new(),
                cur: Sample::new(),
                y: Vec::new(),
                dq1: z(),
                dq2: z(),
                d_emb: z(),
                d_act: z(),
                d_pol: z(),
                min_is_q1: Vec::new(),
                minq: Vec::new(),
            },
        }
    }

    /// Current entropy coefficient α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.value[(0, 0)].exp()
    }

    fn log_std_bounds(&self) -> (f32, f32) {
        (self.cfg.log_std_min, self.cfg.log_std_max)
    }

    /// Fresh acting state (reset it at each episode start).
    pub fn initial_state(&self) -> ActorState {
        ActorState::new(&self.embedder)
    }

    /// Action in `[−1, 1]^A` for the newest observation of an episode, advancing `state`.
    /// `deterministic`: `tanh(mean)` (evaluation); otherwise a sample drawn with `rng`.
    pub fn act(
        &self,
        obs: &[f32],
        state: &mut ActorState,
        deterministic: bool,
        rng: &mut StdRng,
    ) -> Vec<f32> {
        act_with(
            &self.embedder,
            &self.policy,
            self.act_dim,
            self.log_std_bounds(),
            obs,
            state,
            deterministic,
            rng,
        )
    }

    /// One full SAC update (critics, policy, α, targets) on `batch`.
    #[allow(clippy::needless_range_loop)] // per-row arrays (weights, log π, min Q) in parallel
    pub fn update(&mut self, batch: &SeqBatch) -> Losses {
        let b = batch.batch;
        let n = b * batch.seq_len;
        let e = self.embedder.out_dim();
        let ad = self.act_dim;
        let cur0 = batch.burn_in * b;
        let nxt0 = cur0 + b;
        let ls = self.log_std_bounds();
        let (gamma, scale) = (self.cfg.gamma, self.cfg.reward_scale);
        let w = &batch.weight;
        let wsum = w.iter().sum::<f32>().max(1.0);
        let alpha = self.alpha();
        let s = &mut self.s;

        // ---- 1. critic target (no gradients) ----
        let emb = self
            .embedder
            .forward(batch.obs.as_ref(), &batch.obs_mask, b);
        let pol_next = self.policy.forward(emb.subrows(nxt0, n));
        s.next.draw(pol_next, ad, ls, &mut self.rng);
        let temb = self
            .embedder_target
            .forward(batch.obs.as_ref(), &batch.obs_mask, b);
        let inp = self.q1_target.input_buffer(n);
        inp.as_mut()
            .subcols_mut(0, e)
            .copy_from(temb.subrows(nxt0, n));
        inp.as_mut()
            .subcols_mut(e, ad)
            .copy_from(s.next.act.as_ref());
        self.q1_target.forward_cached_input();
        self.q2_target
            .input_buffer(n)
            .copy_from(self.q1_target.input());
        let q2t = self.q2_target.forward_cached_input();
        let q1t = self.q1_target.output();
        s.y.clear();
        for r in 0..n {
            let soft_v = q1t[(r, 0)].min(q2t[(r, 0)]) - alpha * s.next.logp[r];
            s.y.push(scale * batch.rew[r] + gamma * (1.0 - batch.done[r]) * soft_v);
        }

        // ---- 2. critics (Q1 also trains the embedder) ----
        let emb = self.embedder.output();
        let inp = self.q1.input_buffer(n);
        inp.as_mut()
            .subcols_mut(0, e)
            .copy_from(emb.subrows(cur0, n));
        inp.as_mut()
            .subcols_mut(e, ad)
            .copy_from(batch.act.as_ref());
        self.q1.forward_cached_input();
        self.q2.input_buffer(n).copy_from(self.q1.input());
        self.q2.forward_cached_input();
        ensure_shape(&mut s.dq1, n, 1);
        ensure_shape(&mut s.dq2, n, 1);
        let (mut l1, mut l2, mut qsum) = (0.0f32, 0.0f32, 0.0f32);
        {
            let (q1v, q2v) = (self.q1.output(), self.q2.output());
            for r in 0..n {
                let (d1, d2) = (q1v[(r, 0)] - s.y[r], q2v[(r, 0)] - s.y[r]);
                l1 += w[r] * d1 * d1;
                l2 += w[r] * d2 * d2;
                qsum += w[r] * q1v[(r, 0)];
                s.dq1[(r, 0)] = 2.0 * w[r] * d1 / wsum;
                s.dq2[(r, 0)] = 2.0 * w[r] * d2 / wsum;
            }
        }
        zero_grad(&mut self.q1);
        zero_grad(&mut self.q2);
        zero_grad(&mut self.embedder);
        let train_emb = self.embedder.has_params();
        if let Some(dx) = self.q1.backward(s.dq1.as_ref(), true, train_emb) {
            let rows = batch.obs.nrows();
            ensure_shape(&mut s.d_emb, rows, e);
            s.d_emb.fill(0.0);
            s.d_emb
                .as_mut()
                .subrows_mut(cur0, n)
                .copy_from(dx.subcols(0, e));
            self.embedder.backward(s.d_emb.as_ref());
        }
        self.q2.backward(s.dq2.as_ref(), true, false);
        {
            let mut params = self.q1.params_mut();
            params.extend(self.q2.params_mut());
            params.extend(self.embedder.params_mut());
            if self.cfg.grad_clip > 0.0 {
                clip_grad_norm(&mut params, self.cfg.grad_clip);
            }
            self.q_opt.step(&mut params);
        }

        // ---- 3. policy (embedding detached; the one computed before the critic step) ----
        let emb = self.embedder.output();
        let pol = self.policy.forward(emb.subrows(cur0, n));
        s.cur.draw(pol, ad, ls, &mut self.rng);
        let inp = self.q1.input_buffer(n);
        inp.as_mut()
            .subcols_mut(0, e)
            .copy_from(emb.subrows(cur0, n));
        inp.as_mut()
            .subcols_mut(e, ad)
            .copy_from(s.cur.act.as_ref());
        self.q1.forward_cached_input();
        self.q2.input_buffer(n).copy_from(self.q1.input());
        self.q2.forward_cached_input();
        s.minq.clear();
        s.min_is_q1.clear();
        {
            let (q1v, q2v) = (self.q1.output(), self.q2.output());
            for r in 0..n {
                let is1 = q1v[(r, 0)] <= q2v[(r, 0)];
                s.min_is_q1.push(is1);
                s.minq.push(if is1 { q1v[(r, 0)] } else { q2v[(r, 0)] });
                s.dq1[(r, 0)] = if is1 { -w[r] / wsum } else { 0.0 };
                s.dq2[(r, 0)] = if is1 { 0.0 } else { -w[r] / wsum };
            }
        }
        ensure_shape(&mut s.d_act, n, ad);
        if let Some(dx) = self.q1.backward(s.dq1.as_ref(), false, true) {
            s.d_act.copy_from(dx.subcols(e, ad));
        }
        if let Some(dx) = self.q2.backward(s.dq2.as_ref(), false, true) {
            for j in 0..ad {
                for r in 0..n {
                    s.d_act[(r, j)] += dx[(r, e + j)];
                }
            }
        }
        ensure_shape(&mut s.d_pol, n, 2 * ad);
        let (mut pl, mut logp_sum) = (0.0f32, 0.0f32);
        for r in 0..n {
            pl += w[r] * (alpha * s.cur.logp[r] - s.minq[r]);
            logp_sum += w[r] * s.cur.logp[r];
        }
        for j in 0..ad {
            for r in 0..n {
                let wr = w[r] / wsum;
                let a = s.cur.act[(r, j)];
                // ∂L/∂u with u = μ + σε: through the critics and through log π's tanh term.
                let du = s.d_act[(r, j)] * (1.0 - a * a) + wr * alpha * 2.0 * a;
                s.d_pol[(r, j)] = du;
                let std = s.cur.std[(r, j)];
                s.d_pol[(r, ad + j)] = if std > 0.0 {
                    du * std * s.cur.eps[(r, j)] - wr * alpha
                } else {
                    0.0
                };
            }
        }
        // Behaviour cloning on the demonstration windows (`bc_weight`, TD3+BC weighting).
        let mut bc_loss = 0.0f32;
        if self.cfg.bc_weight > 0.0 && batch.demo_windows > 0 {
            let qabs = ((0..n).map(|r| w[r] * s.minq[r].abs()).sum::<f32>() / wsum).max(1.0);
            let is_demo = |r: usize| r % b < batch.demo_windows && w[r] > 0.0;
            let count = (0..n).filter(|&r| is_demo(r)).count();
            let lam = self.cfg.bc_weight * qabs / count.max(1) as f32;
            let pol = self.policy.output();
            for r in (0..n).filter(|&r| is_demo(r)) {
                for j in 0..ad {
                    let m = pol[(r, j)].tanh();
                    let d = m - batch.act[(r, j)];
                    bc_loss += d * d / count as f32;
                    s.d_pol[(r, j)] += lam * 2.0 * d * (1.0 - m * m);
                }
            }
        }
        zero_grad(&mut self.policy);
        self.policy.backward(s.d_pol.as_ref(), true, false);
        {
            let mut params = self.policy.params_mut();
            if self.cfg.grad_clip > 0.0 {
                clip_grad_norm(&mut params, self.cfg.grad_clip);
            }
            self.policy_opt.step(&mut params);
        }

        // ---- 4. entropy coefficient ----
        let mean_logp = logp_sum / wsum;
        let alpha_loss = -alpha * (mean_logp + self.target_entropy);
        self.log_alpha.grad[(0, 0)] = -alpha * (mean_logp + self.target_entropy);
        self.alpha_opt.step(&mut [&mut self.log_alpha]);
        if self.cfg.alpha_max > 0.0 {
            let cap = self.cfg.alpha_max.ln();
            let la = &mut self.log_alpha.value[(0, 0)];
            *la = la.min(cap);
        }

        // ---- 5. target networks ----
        let tau = self.cfg.tau;
        polyak_update(&mut self.q1_target, &self.q1, tau);
        polyak_update(&mut self.q2_target, &self.q2, tau);
        polyak_update(&mut self.embedder_target, &self.embedder, tau);
        if let Some(avg) = &mut self.averaged {
            let r = self.cfg.polyak_policy_tau;
            polyak_update(&mut avg.embedder, &self.embedder, r);
            polyak_update(&mut avg.policy, &self.policy, r);
        }
        self.updates += 1;

        Losses {
            q1_loss: l1 / wsum,
            q2_loss: l2 / wsum,
            policy_loss: pl / wsum,
            alpha_loss,
            alpha: self.alpha(),
            entropy: -mean_logp,
            q_mean: qsum / wsum,
            bc_loss,
        }
    }

    fn arch(&self, format: &str) -> PolicyArch {
        PolicyArch {
            format: format.to_string(),
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            hidden: self.cfg.hidden.clone(),
            embedder: self.cfg.embedder,
            embedder_size: self.cfg.embedder_size,
            log_std_min: self.cfg.log_std_min,
            log_std_max: self.cfg.log_std_max,
        }
    }

    /// Saves the acting part (embedder + policy) to `path` (safetensors, tensors
    /// `embedder.*` and `policy.*`) plus the architecture JSON; read it with
    /// [`PolicyModel::load`]. Atomic.
    pub fn save_policy(&self, path: &Path) -> Result<(), RlError> {
        let arch = self.arch("mtnav-sac-policy-v1");
        io::save(
            path,
            &[("embedder", &self.embedder), ("policy", &self.policy)],
            &arch,
        )?;
        Ok(())
    }

    /// The networks evaluation acts with: the averaged ones with `polyak_policy_tau > 0`,
    /// otherwise the online embedder and policy (as a [`PolicyModel`] snapshot).
    pub fn eval_policy(&self) -> PolicyModel {
        let (embedder, policy) = match &self.averaged {
            Some(a) => (&a.embedder, &a.policy),
            None => (&self.embedder, &self.policy),
        };
        PolicyModel {
            arch: self.arch("mtnav-sac-policy-v1"),
            embedder: embedder.clone(),
            policy: policy.clone(),
        }
    }

    /// The online acting networks (what exploration uses) as a [`PolicyModel`] snapshot.
    pub fn online_policy(&self) -> PolicyModel {
        PolicyModel {
            arch: self.arch("mtnav-sac-policy-v1"),
            embedder: self.embedder.clone(),
            policy: self.policy.clone(),
        }
    }

    /// Adam's parameter lists in optimiser order, for initialising moments.
    fn init_moments(&mut self) {
        let mut q: Vec<&Param> = self.q1.params();
        q.extend(self.q2.params());
        q.extend(self.embedder.params());
        self.q_opt.init_moments(&q);
        self.policy_opt.init_moments(&self.policy.params());
        self.alpha_opt.init_moments(&[&self.log_alpha]);
    }

    /// Re-seeds the update noise (the tanh-Gaussian samples of [`Sac::update`]).
    pub fn reseed_updates(&mut self, seed: u64) {
        self.rng = StdRng::seed_from_u64(seed);
    }

    /// Saves every network (online and target), log α and the three Adam optimisers' moments
    /// (tensors `adam_q.*`, `adam_policy.*`, `adam_alpha.*`) to `path` + architecture JSON.
    /// Adam's step count equals [`Sac::updates`] (every update steps each optimiser once),
    /// which the caller keeps. The update-noise RNG is not saved: the trainer re-seeds it at
    /// every checkpoint ([`Sac::reseed_updates`]).
    pub fn save_checkpoint(&mut self, path: &Path) -> Result<(), RlError> {
        let arch = self.arch("mtnav-sac-checkpoint-v1");
        self.init_moments();
        let la = LogAlpha(self.log_alpha.clone());
        let moments = self.moments();
        let mut modules: Vec<(&str, &dyn Module)> = vec![
            ("embedder", &self.embedder),
            ("embedder_target", &self.embedder_target),
            ("q1", &self.q1),
            ("q2", &self.q2),
            ("q1_target", &self.q1_target),
            ("q2_target", &self.q2_target),
            ("policy", &self.policy),
            ("log_alpha", &la),
        ];
        if let Some(a) = &self.averaged {
            modules.push((AVG_EMBEDDER, &a.embedder));
            modules.push((AVG_POLICY, &a.policy));
        }
        for (name, m) in ADAM_PREFIXES.iter().zip(&moments) {
            modules.push((name, m));
        }
        io::save(path, &modules, &arch)?;
        Ok(())
    }

    /// The moments of the critic, policy and α optimisers (in [`ADAM_PREFIXES`] order).
    fn moments(&self) -> [AdamMoments; 3] {
        [
            self.q_opt.moments(),
            self.policy_opt.moments(),
            self.alpha_opt.moments(),
        ]
    }

    /// The networks and log α to load into, by tensor prefix (with `averaged`: the averaged
    /// acting networks too).
    fn networks_mut<'a>(
        &'a mut self,
        la: &'a mut LogAlpha,
        averaged: bool,
    ) -> Vec<(&'a str, &'a mut dyn Module)> {
        let mut out: Vec<(&'a str, &'a mut dyn Module)> = vec![
            ("embedder", &mut self.embedder),
            ("embedder_target", &mut self.embedder_target),
            ("q1", &mut self.q1),
            ("q2", &mut self.q2),
            ("q1_target", &mut self.q1_target),
            ("q2_target", &mut self.q2_target),
            ("policy", &mut self.policy),
            ("log_alpha", la),
        ];
        if let Some(a) = self.averaged.as_mut().filter(|_| averaged) {
            out.push((AVG_EMBEDDER, &mut a.embedder));
            out.push((AVG_POLICY, &mut a.policy));
        }
        out
    }

    /// Loads a checkpoint written by [`Sac::save_checkpoint`] into this agent; its
    /// architecture must match this agent's config. `updates` (the run's update count) is
    /// Adam's step count. Returns `false` for a checkpoint without Adam's moments (written
    /// before mtnav saved them): the networks are restored and Adam restarts from zero
    /// moments, as such runs always resumed. A checkpoint without the averaged policy (of a
    /// run without `polyak_policy_tau`) starts the average at the restored online networks.
    pub fn load_checkpoint(&mut self, path: &Path, updates: u64) -> Result<bool, RlError> {
        let arch: PolicyArch = io::load_arch(path)?;
        let mine = self.arch("mtnav-sac-checkpoint-v1");
        if arch != mine {
            return Err(RlError::Mismatch {
                path: io::arch_path(path),
                msg: format!("architecture {arch:?} does not match this agent's {mine:?}"),
            });
        }
        self.init_moments();
        let mut la = LogAlpha(self.log_alpha.clone());
        // Checkpoints of older mtnav lack Adam's moments and / or the averaged policy: those
        // parts are then left as they are (zero moments; the averaged policy = the online one).
        let (mut with_avg, mut with_moments) = (self.averaged.is_some(), true);
        loop {
            let mut moments = self.moments();
            let r = {
                let mut modules = self.networks_mut(&mut la, with_avg);
                if with_moments {
                    for (name, m) in ADAM_PREFIXES.iter().zip(moments.iter_mut()) {
                        modules.push((name, m));
                    }
                }
                io::load(path, &mut modules)
            };
            match r {
                Ok(()) => {
                    if with_moments {
                        let [mq, mp, ma] = moments;
                        self.q_opt.set_moments(mq, updates);
                        self.policy_opt.set_moments(mp, updates);
                        self.alpha_opt.set_moments(ma, updates);
                    }
                    break;
                }
                Err(crate::nn::NnError::MissingTensor { name, .. })
                    if with_moments && name.starts_with("adam_") =>
                {
                    with_moments = false;
                }
                Err(crate::nn::NnError::MissingTensor { name, .. })
                    if with_avg
                        && (name.starts_with(AVG_EMBEDDER) || name.starts_with(AVG_POLICY)) =>
                {
                    with_avg = false;
                }
                Err(e) => return Err(e.into()),
            }
        }
        if let Some(a) = self.averaged.as_mut().filter(|_| !with_avg) {
            copy_params(&mut a.embedder, &self.embedder);
            copy_params(&mut a.policy, &self.policy);
        }
        let restored = with_moments;
        self.log_alpha = la.0;
        self.updates = updates;
        Ok(restored)
    }

    /// Hard-copies the online critics and embedder into their targets.
    pub fn sync_targets(&mut self) {
        copy_params(&mut self.q1_target, &self.q1);
        copy_params(&mut self.q2_target, &self.q2);
        copy_params(&mut self.embedder_target, &self.embedder);
    }
}

/// The exponential moving average of the acting networks ([`SacConfig::polyak_policy_tau`]).
#[derive(Clone, Debug)]
pub struct AveragedPolicy {
    pub embedder: Embedder,
    pub policy: Mlp,
}

/// Tensor prefixes of the averaged embedder and policy head in a checkpoint.
const AVG_EMBEDDER: &str = "avg_embedder";
const AVG_POLICY: &str = "avg_policy";

/// Tensor prefixes of the critic, policy and α optimisers' moments in a checkpoint.
const ADAM_PREFIXES: [&str; 3] = ["adam_q", "adam_policy", "adam_alpha"];

/// log α as a module for (de)serialisation (tensor `log_alpha.value`, shape `[1]`).
struct LogAlpha(Param);

impl Module for LogAlpha {
    fn params(&self) -> Vec<&Param> {
        vec![&self.0]
    }
    fn params_mut(&mut self) -> Vec<&mut Param> {
        vec![&mut self.0]
    }
    fn param_names(&self) -> Vec<String> {
        vec!["value".into()]
    }
}

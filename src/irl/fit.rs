//! Fitting one reward network per branch: maximum-entropy IRL in its per-state form.
//!
//! # What is optimised
//! The reward of a state–action pair is one output of a feed-forward network over the
//! normalised observation, `R(s, a) = net(s)[a]` with `net: R^dim → R^81` (four fully
//! connected layers, ReLU between them, linear output — one value per discrete action).
//! The demonstrator is modelled by the Boltzmann policy of paper Eq. 3,
//! `π(a|s) = exp R(s,a) / Σ_a' exp R(s,a')`. Without a dynamics model the trajectory
//! partition function of MaxEnt IRL (Ziebart 2008) factorises over the demonstrated states,
//! and maximising the demonstrations' likelihood under the maximum-entropy distribution
//! (paper Eqs. 1–2) becomes maximum likelihood of this Boltzmann policy. The loss minimised
//! is, over the `N` demonstrated pairs `(s_i, a_i)` of one branch,
//!
//! ```text
//! L = (1/N) Σ_i −log π(a_i|s_i)  −  λ_H · (1/N) Σ_i H(π(·|s_i))
//!     +  (λ_R/2) · (1/N) Σ_i Σ_a R̄(s_i, a)²  +  (λ_w/2) Σ ‖W‖²
//! ```
//!
//! with `H(p) = −Σ_a p_a log p_a` (paper Eq. 2's entropy; `λ_H` = [`FitConfig::entropy_weight`],
//! 0 gives plain maximum likelihood), `R̄(s, a) = R(s, a) − mean_a' R(s, a')` the centred
//! reward (`λ_R` = [`FitConfig::reward_penalty`]: the scripted demonstrations are nearly
//! deterministic, and without it the likelihood keeps pushing the other actions' rewards
//! down without bound — centred rewards of several hundred, more off the demonstrated paths —
//! while it keeps them O(10) at almost the same likelihood) and an L2 penalty on the weight
//! matrices (not the biases, `λ_w` = [`FitConfig::weight_decay`]). Gradient steps are Adam (paper Eq. 1's
//! ascent on `−L`), **full batch**: one iteration = one Adam step on the gradient over all
//! of the branch's demonstrated pairs (≈ 1,700 per branch for the shipped demos). The paper's
//! 10⁶ iterations are not specified further (batch size unknown); the default 4,000
//! full-batch steps evaluate ≈ 7·10⁶ per-sample gradients per fit, i.e. as many as 10⁶
//! iterations with mini-batches of ~7.
//!
//! The network is initialised from `StdRng::seed_from_u64(seed)` (PyTorch's default uniform
//! init), so with the same seed every branch — and every held-out fold — starts from the
//! same weights ("initialized randomly, with the same random seed across experiments").
//! Everything is single-threaded f32 and deterministic.
//!
//! # Held-out metric
//! Leave-demos-out k-fold cross-validation: the branch's demonstrations (in file-name order)
//! are dealt into `k` folds (demonstration `j` goes to fold `j mod k`); for each fold a net
//! is fitted on the other folds' pairs and scored on the fold's. The held-out negative
//! log-likelihood (mean nats per step) and action accuracy (argmax of `R(s,·)` equals the
//! demonstrated action) are pooled over all folds' steps. The uniform policy scores
//! `ln 81 ≈ 4.394` nats and `1/81 ≈ 1.2 %`. The shipped model is then fitted on all of the
//! branch's demonstrations; its training NLL/accuracy are reported too.

use faer::Mat;
use rand::SeedableRng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::nn::{Activation, Adam, Mlp, Module, ParamKind, clip_grad_norm, zero_grad};

use super::{Dataset, IrlError};

/// Hyperparameters of one branch's fit (one struct, names as logged in the model JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitConfig {
    /// Full-batch Adam steps per fit (each held-out fold and the final fit).
    pub iterations: usize,
    /// Hidden widths; three hidden layers = four fully connected layers (paper).
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub learning_rate: f32,
    /// Weight `λ_H` of the mean policy entropy (MaxEnt bonus; 0 = plain maximum likelihood).
    pub entropy_weight: f32,
    /// L2 weight `λ_w` on the weight matrices.
    pub weight_decay: f32,
    /// Weight `λ_R` of the mean squared centred reward (bounds the reward scale).
    #[serde(default)]
    pub reward_penalty: f32,
    /// Global gradient-norm clip before each Adam step.
    pub max_grad_norm: f32,
    /// Folds of the leave-demos-out evaluation (at least 2; capped at the number of
    /// demonstrations with steps).
    pub folds: usize,
    /// Seed of the weight initialisation (the same for every branch and fold).
    pub seed: u64,
}

/// Default full-batch iterations: one branch (5 folds + the final fit, ≈ 1,700 pairs, i.e.
/// 24,000 Adam steps of ≈ 3 ms) fits in ≈ 75 s on one core (measured on the shipped demos).
pub const DEFAULT_ITERATIONS: usize = 4000;

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            iterations: DEFAULT_ITERATIONS,
            hidden: vec![64, 64, 64],
            learning_rate: 1e-3,
            entropy_weight: 0.0,
            weight_decay: 1e-4,
            reward_penalty: 1e-3,
            max_grad_norm: 10.0,
            folds: 5,
            seed: 0,
        }
    }
}

impl FitConfig {
    /// Checks the settings (errors name the field).
    pub fn validate(&self) -> Result<(), IrlError> {
        let bad = |field: &str, cause: String| {
            Err(IrlError::Config {
                field: field.into(),
                cause,
            })
        };
        if self.iterations == 0 {
            return bad("iterations", "must be at least 1".into());
        }
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h == 0 || h > 65_536) {
            return bad(
                "hidden",
                format!("{:?}: need at least one width in 1..=65536", self.hidden),
            );
        }
        for (field, v) in [
            ("learning_rate", self.learning_rate),
            ("entropy_weight", self.entropy_weight),
            ("weight_decay", self.weight_decay),
            ("reward_penalty", self.reward_penalty),
            ("max_grad_norm", self.max_grad_norm),
        ] {
            if !v.is_finite() || v < 0.0 {
                return bad(field, format!("{v}: must be finite and ≥ 0"));
            }
        }
        if self.learning_rate == 0.0 || self.max_grad_norm == 0.0 {
            return bad("learning_rate / max_grad_norm", "must be > 0".into());
        }
        if self.folds < 2 {
            return bad(
                "folds",
                format!("{}: leave-demos-out needs at least 2 folds", self.folds),
            );
        }
        Ok(())
    }

    /// Layer widths `[dim, hidden…, n_actions]`.
    pub fn sizes(&self, dim: usize, n_actions: usize) -> Vec<usize> {
        let mut s = vec![dim];
        s.extend_from_slice(&self.hidden);
        s.push(n_actions);
        s
    }

    /// A freshly initialised reward net (the same weights for the same seed and sizes).
    pub fn init_net(&self, dim: usize, n_actions: usize) -> Mlp {
        let mut rng = StdRng::seed_from_u64(self.seed);
        Mlp::new(
            &self.sizes(dim, n_actions),
            Activation::Relu,
            Activation::Identity,
            &mut rng,
        )
    }
}

/// Negative log-likelihood (mean nats per step) and accuracy of a policy on some pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Mean `−log π(a_i|s_i)` (nats).
    pub nll: f64,
    /// Fraction of pairs whose demonstrated action is the argmax of `R(s,·)`.
    pub accuracy: f64,
    /// Number of pairs.
    pub samples: usize,
}

/// NLL of the uniform policy over `n` actions: `ln n`.
pub fn uniform_nll(n_actions: usize) -> f64 {
    (n_actions as f64).ln()
}

/// Accuracy of the uniform policy over `n` actions: `1/n`.
pub fn uniform_accuracy(n_actions: usize) -> f64 {
    1.0 / n_actions as f64
}

/// The result of fitting one branch.
#[derive(Debug, Clone)]
pub struct BranchFit {
    /// Fitted on all of the branch's pairs.
    pub net: Mlp,
    /// The final net on its own training pairs.
    pub train: Metrics,
    /// Pooled over the leave-demos-out folds.
    pub heldout: Metrics,
    /// Mean training NLL/accuracy of the fold nets on their training pairs.
    pub fold_train: Metrics,
    /// Number of folds used.
    pub folds: usize,
    /// Final training loss `L` of the all-data fit.
    pub final_loss: f64,
}

/// Full-batch steps [`fit_branch`] takes for `data` with `cfg` (folds + final fit), for
/// progress bars.
pub fn total_steps(data: &Dataset, cfg: &FitConfig) -> u64 {
    let groups = nonempty_groups(data).len();
    let k = cfg.folds.min(groups).max(1);
    ((k + 1) * cfg.iterations) as u64
}

fn nonempty_groups(data: &Dataset) -> Vec<usize> {
    let mut seen = vec![false; data.n_groups];
    for &g in &data.group {
        seen[g] = true;
    }
    (0..data.n_groups).filter(|&g| seen[g]).collect()
}

/// Leave-demos-out folds followed by the fit on all pairs (see the module docs). `label`
/// names the branch in errors; `progress` is called with the number of steps just taken.
pub fn fit_branch(
    data: &Dataset,
    cfg: &FitConfig,
    label: &str,
    progress: &mut dyn FnMut(u64),
) -> Result<BranchFit, IrlError> {
    cfg.validate()?;
    let groups = nonempty_groups(data);
    if groups.len() < 2 {
        return Err(IrlError::TooFewDemos {
            branch: label.to_string(),
            found: groups.len(),
        });
    }
    let k = cfg.folds.min(groups.len());
    let mut held = Accum::default();
    let mut fold_train = Accum::default();
    for f in 0..k {
        let test_groups: Vec<usize> = groups
            .iter()
            .enumerate()
            .filter(|(j, _)| j % k == f)
            .map(|(_, &g)| g)
            .collect();
        let train_rows = data.rows_where(&test_groups, false);
        let test_rows = data.rows_where(&test_groups, true);
        let (mut net, _) = fit_net(data, &train_rows, cfg, label, progress)?;
        held.add(&evaluate(&mut net, data, &test_rows));
        fold_train.add(&evaluate(&mut net, data, &train_rows));
    }
    let all: Vec<usize> = (0..data.len()).collect();
    let (mut net, final_loss) = fit_net(data, &all, cfg, label, progress)?;
    let train = evaluate(&mut net, data, &all);
    Ok(BranchFit {
        net,
        train,
        heldout: held.metrics(),
        fold_train: fold_train.metrics(),
        folds: k,
        final_loss,
    })
}

#[derive(Default)]
struct Accum {
    nll: f64,
    correct: f64,
    n: usize,
}

impl Accum {
    fn add(&mut self, m: &Metrics) {
        self.nll += m.nll * m.samples as f64;
        self.correct += m.accuracy * m.samples as f64;
        self.n += m.samples;
    }
    fn metrics(&self) -> Metrics {
        let n = self.n.max(1) as f64;
        Metrics {
            nll: self.nll / n,
            accuracy: self.correct / n,
            samples: self.n,
        }
    }
}

/// `[rows, dim]` matrix of the selected observations.
fn gather(data: &Dataset, rows: &[usize]) -> Mat<f32> {
    Mat::from_fn(rows.len(), data.dim, |i, j| {
        data.obs[rows[i] * data.dim + j]
    })
}

/// Per row of `z` (`[n, A]`, column-major): `(max, log Σ exp)`.
fn row_lse(z: faer::MatRef<'_, f32>) -> Vec<(f32, f64)> {
    let n = z.nrows();
    let mut mx = vec![f32::NEG_INFINITY; n];
    for j in 0..z.ncols() {
        for (m, &v) in mx.iter_mut().zip(crate::nn::ops::col(z, j)) {
            *m = m.max(v);
        }
    }
    let mut s = vec![0.0f64; n];
    for j in 0..z.ncols() {
        for ((acc, &v), &m) in s.iter_mut().zip(crate::nn::ops::col(z, j)).zip(&mx) {
            *acc += f64::from(v - m).exp();
        }
    }
    mx.iter()
        .zip(&s)
        .map(|(&m, &acc)| (m, f64::from(m) + acc.ln()))
        .collect()
}

/// Fits a fresh net (seeded by `cfg.seed`) on `rows` of `data` by `cfg.iterations`
/// full-batch Adam steps on the loss of the module docs. Returns the net and its last loss.
pub fn fit_net(
    data: &Dataset,
    rows: &[usize],
    cfg: &FitConfig,
    label: &str,
    progress: &mut dyn FnMut(u64),
) -> Result<(Mlp, f64), IrlError> {
    cfg.validate()?;
    let _ftz = FlushDenormals::new();
    let mut net = cfg.init_net(data.dim, data.n_actions);
    if rows.is_empty() {
        return Ok((net, f64::NAN));
    }
    let x = gather(data, rows);
    let acts: Vec<usize> = rows.iter().map(|&r| data.actions[r]).collect();
    let n = rows.len();
    let inv_n = 1.0 / n as f32;
    let lam = cfg.entropy_weight;
    let mu = cfg.reward_penalty;
    let mut adam = Adam::new(cfg.learning_rate);
    let mut dz = Mat::<f32>::zeros(n, data.n_actions);
    let mut loss = f64::NAN;
    let report_every = 10usize;
    for it in 0..cfg.iterations {
        zero_grad(&mut net);
        {
            net.input_buffer(n).copy_from(&x);
            let z = net.forward_cached_input();
            let lse = row_lse(z);
            let mut nll = 0.0f64;
            let mut ent = vec![0.0f64; n];
            // p_ij = exp(z_ij − lse_i); H_i = lse_i − Σ_j p_ij z_ij.
            for j in 0..z.ncols() {
                let zc = crate::nn::ops::col(z, j);
                for i in 0..n {
                    let p = (f64::from(zc[i]) - lse[i].1).exp();
                    ent[i] -= p * (f64::from(zc[i]) - lse[i].1);
                }
            }
            for (i, &a) in acts.iter().enumerate() {
                nll += lse[i].1 - f64::from(z[(i, a)]);
            }
            let mean_h = ent.iter().sum::<f64>() / n as f64;
            // Per-row mean of the outputs, for the centred-reward penalty.
            let mut zmean = vec![0.0f64; n];
            let mut sq = 0.0f64;
            if mu > 0.0 {
                for j in 0..z.ncols() {
                    for (m, &v) in zmean.iter_mut().zip(crate::nn::ops::col(z, j)) {
                        *m += f64::from(v);
                    }
                }
                zmean.iter_mut().for_each(|m| *m /= z.ncols() as f64);
                for j in 0..z.ncols() {
                    for (m, &v) in zmean.iter().zip(crate::nn::ops::col(z, j)) {
                        sq += (f64::from(v) - m).powi(2);
                    }
                }
            }
            loss = nll / n as f64 - f64::from(lam) * mean_h + 0.5 * f64::from(mu) * sq / n as f64;
            if !loss.is_finite() {
                return Err(IrlError::Diverged {
                    branch: label.to_string(),
                    iteration: it + 1,
                    loss,
                });
            }
            for j in 0..z.ncols() {
                let zc = crate::nn::ops::col(z, j);
                let dc = dz.col_as_slice_mut(j);
                for i in 0..n {
                    let logp = f64::from(zc[i]) - lse[i].1;
                    let p = logp.exp();
                    let y = if acts[i] == j { 1.0 } else { 0.0 };
                    // ∂/∂z of ½ Σ_a (z_a − z̄)² is (z_j − z̄) (the centring sums to zero).
                    let g = (p - y)
                        + f64::from(lam) * p * (logp + ent[i])
                        + f64::from(mu) * (f64::from(zc[i]) - zmean[i]);
                    dc[i] = g as f32 * inv_n;
                }
            }
        }
        net.backward(dz.as_ref(), true, false);
        if cfg.weight_decay > 0.0 {
            for p in net.params_mut() {
                if p.kind == ParamKind::Matrix {
                    let wd = cfg.weight_decay;
                    for j in 0..p.value.ncols() {
                        let v = p.value.col_as_slice(j).to_vec();
                        for (g, w) in p.grad.col_as_slice_mut(j).iter_mut().zip(v) {
                            *g += wd * w;
                        }
                    }
                }
            }
        }
        let mut params = net.params_mut();
        clip_grad_norm(&mut params, cfg.max_grad_norm);
        adam.step(&mut params);
        if (it + 1) % report_every == 0 {
            progress(report_every as u64);
        }
    }
    progress((cfg.iterations % report_every) as u64);
    Ok((net, loss))
}

/// Flush-to-zero and denormals-are-zero on this thread while alive (x86_64 SSE; a no-op
/// elsewhere); the previous mode is restored on drop. Once the policy is confident, the
/// probabilities of unlikely actions (and their gradients) fall below f32's normal range,
/// and subnormal arithmetic slowed the matrix products several-fold. Results stay
/// deterministic (only values below ~1.2e-38 are affected).
struct FlushDenormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushDenormals {
    #[allow(deprecated)]
    fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: reading and writing MXCSR only changes this thread's SSE rounding
            // flags; FTZ (bit 15) and DAZ (bit 6) are supported by every x86_64 CPU.
            let saved = unsafe { std::arch::x86_64::_mm_getcsr() };
            unsafe { std::arch::x86_64::_mm_setcsr(saved | 0x8040) };
            FlushDenormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushDenormals {}
    }
}

impl Drop for FlushDenormals {
    #[allow(deprecated)]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: restores the value read in `new`.
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.saved)
        };
    }
}

/// NLL and accuracy of the Boltzmann policy of `net` on `rows` of `data` (zero samples:
/// NaN NLL, accuracy 0).
pub fn evaluate(net: &mut Mlp, data: &Dataset, rows: &[usize]) -> Metrics {
    if rows.is_empty() {
        return Metrics {
            nll: f64::NAN,
            accuracy: 0.0,
            samples: 0,
        };
    }
    let x = gather(data, rows);
    let z = net.forward(x.as_ref());
    let lse = row_lse(z);
    let mut nll = 0.0;
    let mut correct = 0usize;
    for (i, &r) in rows.iter().enumerate() {
        let a = data.actions[r];
        nll += lse[i].1 - f64::from(z[(i, a)]);
        let best = argmax((0..z.ncols()).map(|j| z[(i, j)]));
        correct += usize::from(best == a);
    }
    Metrics {
        nll: nll / rows.len() as f64,
        accuracy: correct as f64 / rows.len() as f64,
        samples: rows.len(),
    }
}

/// Index of the largest value (the first on ties; NaN never wins).
pub fn argmax(values: impl IntoIterator<Item = f32>) -> usize {
    let mut best = (0usize, f32::NEG_INFINITY);
    for (i, v) in values.into_iter().enumerate() {
        if v > best.1 {
            best = (i, v);
        }
    }
    best.0
}

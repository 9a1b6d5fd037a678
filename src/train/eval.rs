//! Deterministic evaluation on the held-out targets (paper: every 2.5e5 exploration steps,
//! 100 episodes over the 20 targets unused in training, `μ` as the action).
//!
//! Episode `i` navigates to held-out target `i mod 20` (the test targets in anatomy order:
//! LICA 0–9, then RICA 0–9) and is reset with seed `EVAL_SEED + i`. Over a set of anatomies
//! ([`evaluate_set`]) episode `i` goes to the anatomy and target of
//! [`super::anatomies::schedule`]. The policy is deterministic, so the result does not depend
//! on how episodes are split over threads.
//!
//! **Validation** (not in the paper): the same deterministic episodes on a fixed subset of the
//! *training* targets ([`validation_schedule`]), run beside every held-out evaluation, so the
//! checkpoint reported as "selected on validation" is chosen without looking at the held-out
//! targets it is then reported on. The paper picks its best model on the evaluation itself
//! (the "paper" selection, kept beside it). Validation targets are trained on like every
//! training target: they measure the policy on the training distribution, from the
//! deterministic start of every evaluation episode.

use serde::Serialize;

use super::TrainError;
use super::anatomies::interleave;
use crate::anatomy::Split;
use crate::env::{ACT_DIM, MtEnv, TargetRef, list_targets};
use crate::rl::Act;

/// Reset seed of evaluation episode 0.
pub const EVAL_SEED: u64 = 1_000_000;
/// Reset seed of validation episode 0 (recorded in the info; the start is deterministic).
pub const VALIDATION_SEED: u64 = 2_000_000;

/// One evaluation episode's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct EvalEpisode {
    pub index: usize,
    /// Id of the anatomy the episode ran in.
    pub anatomy: String,
    pub target: TargetRef,
    pub success: bool,
    pub steps: usize,
    /// `steps / control_hz` (s).
    pub procedure_time_s: f64,
    /// `1 − remaining / initial` path length (fraction).
    pub path_ratio: f64,
    /// Undiscounted return under the training reward.
    pub ret: f64,
    pub max_contact_force_n: f64,
    pub sim_error: bool,
    /// Substeps not brought to equilibrium ([`crate::env::Info::unconverged_substeps`]).
    pub unconverged_substeps: usize,
    /// Mean and largest tip force, largest total wall force of the episode (N,
    /// [`crate::env::Info`]).
    pub tip_force_mean_n: f64,
    pub tip_force_max_n: f64,
    pub wall_force_max_n: f64,
    /// Guidewire and catheter tip after reset and after every step (mm, simulation frame).
    #[serde(skip)]
    pub trajectory: Vec<[[f64; 3]; 2]>,
}

/// The paper's metrics over one evaluation.
#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    pub episodes: Vec<EvalEpisode>,
    /// Success rate (%).
    pub success_rate_pct: f64,
    /// Procedure time (s), mean over successful episodes (`None` without a success).
    pub procedure_time_s: Option<f64>,
    /// Path ratio (%), mean over all episodes.
    pub path_ratio_pct: f64,
    pub mean_return: f64,
    /// Wall-clock seconds the evaluation took.
    pub wall_s: f64,
}

impl EvalSummary {
    /// `true` if `self` is a better model than `other` by the paper's criterion: higher
    /// success rate; ties broken by the lower procedure time.
    pub fn better_than(&self, success_rate_pct: f64, procedure_time_s: Option<f64>) -> bool {
        if self.success_rate_pct != success_rate_pct {
            return self.success_rate_pct > success_rate_pct;
        }
        let pt = |p: Option<f64>| p.unwrap_or(f64::INFINITY);
        pt(self.procedure_time_s) < pt(procedure_time_s)
    }

    /// [`EvalSummary::better_than`], a full tie broken by the higher mean return (the
    /// validation selection's rule: early on no validation episode succeeds).
    pub fn better_or_higher_return(
        &self,
        success_rate_pct: f64,
        procedure_time_s: Option<f64>,
        mean_return: f64,
    ) -> bool {
        let pt = |p: Option<f64>| p.unwrap_or(f64::INFINITY);
        if self.success_rate_pct != success_rate_pct
            || pt(self.procedure_time_s) != pt(procedure_time_s)
        {
            return self.better_than(success_rate_pct, procedure_time_s);
        }
        self.mean_return > mean_return
    }
}

/// The 20 held-out targets in evaluation order.
pub fn eval_targets(env: &MtEnv) -> Vec<TargetRef> {
    list_targets(env.anatomy(), Split::Test)
}

/// Runs `episodes` deterministic episodes on the held-out targets on `threads` threads (each
/// with its own clone of `env`; 0 = one per core) and returns the paper's metrics.
pub fn evaluate_heldout<A: Act + Sync + ?Sized>(
    policy: &A,
    env: &MtEnv,
    episodes: usize,
    threads: usize,
    record_trajectories: bool,
) -> Result<EvalSummary, TrainError> {
    evaluate_set(
        policy,
        std::slice::from_ref(env),
        episodes,
        threads,
        record_trajectories,
    )
}

/// [`evaluate_heldout`] over the held-out targets of several anatomies (one environment
/// each), episode `i` to the anatomy and target of [`super::anatomies::schedule`].
pub fn evaluate_set<A: Act + Sync + ?Sized>(
    policy: &A,
    envs: &[MtEnv],
    episodes: usize,
    threads: usize,
    record_trajectories: bool,
) -> Result<EvalSummary, TrainError> {
    evaluate_set_acting(
        policy,
        envs,
        episodes,
        threads,
        record_trajectories,
        Acting::Deterministic,
    )
}

/// How evaluation episodes choose actions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Acting {
    /// `tanh(μ)`, the paper's evaluation.
    Deterministic,
    /// Sampled from the policy (tanh-squashed Gaussian), as in exploration; episode `i` draws
    /// from a generator seeded with `seed + i`, so the result does not depend on threads.
    Sampled { seed: u64 },
}

/// [`evaluate_set`] with deterministic or sampled actions.
pub fn evaluate_set_acting<A: Act + Sync + ?Sized>(
    policy: &A,
    envs: &[MtEnv],
    episodes: usize,
    threads: usize,
    record_trajectories: bool,
    acting: Acting,
) -> Result<EvalSummary, TrainError> {
    let t0 = std::time::Instant::now();
    let plan = super::anatomies::schedule(envs, Split::Test, episodes);
    if plan.is_empty() {
        return Err(TrainError::Env(crate::env::EnvError::AnatomyContent {
            anatomy: envs
                .iter()
                .map(|e| e.anatomy().id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            cause: "no held-out (test) targets to evaluate on".into(),
        }));
    }
    evaluate_plan(
        policy,
        envs,
        &plan,
        EVAL_SEED,
        threads,
        record_trajectories,
        acting,
        t0,
    )
}

/// Runs episode `i` of `plan` (anatomy index, target) with reset seed `seed0 + i`.
#[allow(clippy::too_many_arguments)]
fn evaluate_plan<A: Act + Sync + ?Sized>(
    policy: &A,
    envs: &[MtEnv],
    plan: &[(usize, TargetRef)],
    seed0: u64,
    threads: usize,
    record_trajectories: bool,
    acting: Acting,
    t0: std::time::Instant,
) -> Result<EvalSummary, TrainError> {
    let eps = parallel_episodes(envs, plan.len(), threads, |envs, i| {
        let (a, target) = &plan[i];
        run_eval_episode(
            policy,
            &mut envs[*a],
            target,
            i,
            seed0,
            record_trajectories,
            acting,
        )
    })?;
    Ok(summarise(eps, t0.elapsed().as_secs_f64()))
}

/// The validation plan: up to `n` episodes on distinct *training* targets of `envs` (the
/// training anatomies), deterministic. Anatomy `a` gets every `A`-th episode; within an
/// anatomy the episodes alternate between its regions (LICA, RICA, …) and a region's `k`
/// episodes go to training targets spread evenly over its `c` training targets (index
/// `⌊(j + ½)·c / k⌋`, `j < k ≤ c`; `k` is capped at `c`, so the plan may be shorter than `n`).
/// Never a held-out (test) target.
pub fn validation_schedule(envs: &[MtEnv], n: usize) -> Vec<(usize, TargetRef)> {
    let n_anat = envs.len().max(1);
    let per: Vec<Vec<(usize, TargetRef)>> = envs
        .iter()
        .enumerate()
        .map(|(a, env)| {
            let n_a = n / n_anat + usize::from(a < n % n_anat);
            let regions: Vec<(&str, usize)> = env
                .anatomy()
                .regions
                .iter()
                .map(|r| (r.name.as_str(), r.split(Split::Train).count()))
                .filter(|&(_, c)| c > 0)
                .collect();
            let nr = regions.len().max(1);
            let lists: Vec<Vec<TargetRef>> = regions
                .iter()
                .enumerate()
                .map(|(r, &(name, c))| {
                    let k = (n_a / nr + usize::from(r < n_a % nr)).min(c);
                    (0..k)
                        .map(|j| TargetRef::new(name, Split::Train, (2 * j + 1) * c / (2 * k)))
                        .collect()
                })
                .collect();
            interleave(&lists).into_iter().map(|t| (a, t)).collect()
        })
        .collect();
    interleave(&per)
}

/// Runs the [`validation_schedule`] of `n` episodes over the training anatomies `envs`
/// (deterministic, reset seeds from [`VALIDATION_SEED`]); `None` if `n = 0` or there is no
/// training target.
pub fn evaluate_validation<A: Act + Sync + ?Sized>(
    policy: &A,
    envs: &[MtEnv],
    n: usize,
    threads: usize,
) -> Result<Option<EvalSummary>, TrainError> {
    let t0 = std::time::Instant::now();
    let plan = validation_schedule(envs, n);
    if plan.is_empty() {
        return Ok(None);
    }
    evaluate_plan(
        policy,
        envs,
        &plan,
        VALIDATION_SEED,
        threads,
        false,
        Acting::Deterministic,
        t0,
    )
    .map(Some)
}

/// Runs episodes `0..n` split over `threads` threads (0 = one per core), each thread with its
/// own clone of `envs` (episode `i` on thread `i mod threads`); results in episode order, so
/// they do not depend on the thread count when each episode is a function of `i`.
pub(crate) fn parallel_episodes<T, F>(
    envs: &[MtEnv],
    n: usize,
    threads: usize,
    episode: F,
) -> Result<Vec<T>, TrainError>
where
    T: Send,
    F: Fn(&mut [MtEnv], usize) -> Result<T, TrainError> + Sync,
{
    let threads = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    }
    .clamp(1, n.max(1));
    let results: Vec<Result<Vec<(usize, T)>, TrainError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                let mut envs = envs.to_vec();
                let episode = &episode;
                s.spawn(move || {
                    (k..n)
                        .step_by(threads)
                        .map(|i| episode(&mut envs, i).map(|r| (i, r)))
                        .collect()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("episode thread panicked"))
            .collect()
    });
    let mut out = Vec::with_capacity(n);
    for r in results {
        out.extend(r?);
    }
    out.sort_by_key(|(i, _)| *i);
    Ok(out.into_iter().map(|(_, r)| r).collect())
}

/// The paper's metrics of a set of episodes.
pub fn summarise(episodes: Vec<EvalEpisode>, wall_s: f64) -> EvalSummary {
    let n = episodes.len().max(1) as f64;
    let succ: Vec<&EvalEpisode> = episodes.iter().filter(|e| e.success).collect();
    EvalSummary {
        success_rate_pct: 100.0 * succ.len() as f64 / n,
        procedure_time_s: (!succ.is_empty())
            .then(|| succ.iter().map(|e| e.procedure_time_s).sum::<f64>() / succ.len() as f64),
        path_ratio_pct: 100.0 * episodes.iter().map(|e| e.path_ratio).sum::<f64>() / n,
        mean_return: episodes.iter().map(|e| e.ret).sum::<f64>() / n,
        wall_s,
        episodes,
    }
}

fn run_eval_episode<A: Act + ?Sized>(
    policy: &A,
    env: &mut MtEnv,
    target: &TargetRef,
    index: usize,
    seed0: u64,
    record: bool,
    acting: Acting,
) -> Result<EvalEpisode, TrainError> {
    use rand::SeedableRng;
    let (deterministic, rng_seed) = match acting {
        Acting::Deterministic => (true, 0), // the generator is then unused
        Acting::Sampled { seed } => (false, seed.wrapping_add(index as u64)),
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(rng_seed);
    let obs0 = env.reset_to(target, seed0 + index as u64)?;
    let mut obs: Vec<f32> = obs0.iter().map(|&x| x as f32).collect();
    let mut state = policy.initial_state();
    let mut trajectory = Vec::new();
    let tips = |env: &MtEnv| [env.info().guidewire_tip, env.info().catheter_tip];
    if record {
        trajectory.push(tips(env));
    }
    let mut ret = 0.0;
    loop {
        let a = policy.act(&obs, &mut state, deterministic, &mut rng);
        let mut act = [0.0f64; ACT_DIM];
        for (x, y) in act.iter_mut().zip(&a) {
            *x = f64::from(*y);
        }
        // A non-finite action (a diverged policy) is an error, not a failed episode.
        if act.iter().any(|x| !x.is_finite()) {
            return Err(TrainError::NonFiniteAction {
                episode: index,
                step: env.info().steps,
                target: target.to_string(),
            });
        }
        let tr = env.step_checked(&act)?;
        if !tr.reward.is_finite() {
            return Err(TrainError::NonFiniteReward {
                reward: "evaluation".into(),
                value: tr.reward,
                step: tr.info.steps as u64,
                target: target.to_string(),
            });
        }
        ret += tr.reward;
        if record {
            trajectory.push(tips(env));
        }
        obs = tr.obs.iter().map(|&x| x as f32).collect();
        if tr.terminated || tr.truncated {
            break;
        }
    }
    let info = env.info();
    Ok(EvalEpisode {
        index,
        anatomy: env.anatomy().id.clone(),
        target: target.clone(),
        success: info.success,
        steps: info.steps,
        procedure_time_s: info.procedure_time_s,
        path_ratio: info.path_ratio,
        ret,
        max_contact_force_n: info.max_contact_force_n,
        sim_error: info.sim_error.is_some() || !env.is_done(),
        unconverged_substeps: info.unconverged_substeps,
        tip_force_mean_n: info.tip_force_mean_n,
        tip_force_max_n: info.tip_force_max_n,
        wall_force_max_n: info.wall_force_max_n,
        trajectory,
    })
}

/// The paper's metrics of one group of an evaluation's episodes (e.g. one anatomy).
#[derive(Clone, Debug, Serialize)]
pub struct GroupSummary {
    /// The anatomy id or arch type.
    pub name: String,
    pub episodes: usize,
    pub success_rate_pct: f64,
    pub procedure_time_s: Option<f64>,
    pub path_ratio_pct: f64,
}

/// Per-group metrics of `episodes`, groups in first-appearance order; `key` names an
/// episode's group (`None`: left out).
pub fn group_summaries(
    episodes: &[EvalEpisode],
    key: impl Fn(&EvalEpisode) -> Option<String>,
) -> Vec<GroupSummary> {
    let mut names: Vec<String> = Vec::new();
    for e in episodes {
        if let Some(k) = key(e).filter(|k| !names.contains(k)) {
            names.push(k);
        }
    }
    names
        .into_iter()
        .map(|name| {
            let eps: Vec<EvalEpisode> = episodes
                .iter()
                .filter(|e| key(e).as_deref() == Some(name.as_str()))
                .cloned()
                .collect();
            let s = summarise(eps, 0.0);
            GroupSummary {
                name,
                episodes: s.episodes.len(),
                success_rate_pct: s.success_rate_pct,
                procedure_time_s: s.procedure_time_s,
                path_ratio_pct: s.path_ratio_pct,
            }
        })
        .collect()
}

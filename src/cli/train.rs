//! `mtnav train` and `mtnav eval`: wiring of `mtnav::train` with a progress bar.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use super::out;
use mtnav::env::{EnvConfig, MtEnv, ObsLayout, Tracking};
use mtnav::plot::{self, Line, Markers, Scene, Shape, colours};
use mtnav::rl::PolicyModel;
use mtnav::train::anatomies;
use mtnav::train::config::MAX_WORKERS;
use mtnav::train::{
    Acting, AnatomiesConfig, Event, RewardKind, TrainConfig, evaluate_set_acting, train_run,
};

/// Arguments of `mtnav train`.
pub struct TrainArgs<'a> {
    pub config: &'a Path,
    pub reward: Option<RewardKind>,
    pub tracking: Option<Tracking>,
    pub steps: Option<u64>,
    pub seed: Option<u64>,
    pub workers: Option<usize>,
    pub run_dir: Option<&'a Path>,
    pub paper_sac: bool,
    pub resume: bool,
    pub anatomies: Option<&'a str>,
    pub heldout: Option<&'a str>,
}

pub fn train(a: &TrainArgs) -> anyhow::Result<()> {
    // Flags are checked as flags (a bad value names the flag, not the TOML field it sets).
    if let Some(w) = a.workers.filter(|&w| w > MAX_WORKERS) {
        anyhow::bail!("--workers {w}: at most {MAX_WORKERS} rollout threads");
    }
    let (cfg, run_dir) = if a.resume {
        let dir = a
            .run_dir
            .context("--resume needs --run-dir runs/NAME (the run to continue)")?
            .to_path_buf();
        let path = dir.join(mtnav::train::rundir::CONFIG_TOML);
        let mut cfg = TrainConfig::load(&path)?;
        for (flag, set) in [
            ("--reward", a.reward.is_some()),
            ("--tracking", a.tracking.is_some()),
            ("--seed", a.seed.is_some()),
            ("--paper-sac", a.paper_sac),
            ("--anatomies", a.anatomies.is_some()),
            ("--heldout", a.heldout.is_some()),
        ] {
            if set {
                errln!("note: {flag} is ignored with --resume (the run's config.toml decides)")?;
            }
        }
        if let Some(s) = a.steps {
            cfg.sac.total_steps = s;
        }
        if let Some(w) = a.workers {
            cfg.workers = w;
        }
        (cfg, dir)
    } else {
        let mut cfg = TrainConfig::load(a.config)?;
        if let Some(r) = a.reward {
            cfg.reward = r;
        }
        if let Some(t) = a.tracking {
            cfg.tracking = t;
        }
        if let Some(s) = a.steps {
            if s <= cfg.sac.heatup_steps {
                anyhow::bail!(
                    "--steps {s}: must be more than sac.heatup_steps = {} of {} (the random-action heat-up before the first update)",
                    cfg.sac.heatup_steps,
                    a.config.display()
                );
            }
            cfg.sac.total_steps = s;
        }
        if let Some(s) = a.seed {
            cfg.sac.seed = s;
        }
        if let Some(w) = a.workers {
            cfg.workers = w;
        }
        if a.paper_sac {
            cfg.use_paper_sac();
        }
        if a.anatomies.is_some() || a.heldout.is_some() {
            let set = cfg.anatomies.get_or_insert_with(|| AnatomiesConfig {
                train: vec!["env".into()],
                heldout: Vec::new(),
            });
            // Flag paths are relative to the working directory.
            if let Some(s) = a.anatomies {
                set.train = anatomies::split_spec(s);
            }
            if let Some(s) = a.heldout {
                set.heldout = anatomies::split_spec(s);
            }
            // Its notes are repeated by the run itself.
            set.check()
                .map_err(|e| anyhow::anyhow!("--anatomies / --heldout: {e}"))?;
        }
        cfg.validate(a.config)?;
        let dir = a.run_dir.map(Path::to_path_buf).unwrap_or_else(|| {
            PathBuf::from(format!(
                "runs/{}-{}-seed{}",
                cfg.reward, cfg.tracking, cfg.sac.seed
            ))
        });
        (cfg, dir)
    };
    errln!(
        "train: reward {}, {} tracking, {} exploration steps, {} worker(s), eval every {} steps over {} episodes -> {}",
        cfg.reward,
        cfg.tracking,
        cfg.sac.total_steps,
        cfg.workers,
        cfg.sac.eval_every,
        cfg.sac.eval_episodes,
        run_dir.display()
    )?;
    let bar = ProgressBar::new(cfg.sac.total_steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}  ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    // Lines above the bar; on a non-terminal (a log file) the bar is hidden, so to stderr.
    // A log line that cannot be written (a full log disk) does not stop the run: the run
    // directory holds everything the log says; the lost lines are reported at the end.
    let mut log = out::Log::default();
    let mut say = |line: String| {
        if bar.is_hidden() {
            log.record(errln!("{line}"));
        } else {
            bar.println(line);
        }
    };
    let mut observer = |e: &Event| match e {
        Event::Progress(p) => {
            bar.set_position(p.step.min(p.total_steps));
            let last = p
                .last_success_rate_pct
                .map_or("-".into(), |s| format!("{s:.0} %"));
            bar.set_message(format!(
                "{:.0} steps/s  ep {}  upd {}  last success {last}",
                p.steps_per_s, p.episodes, p.updates
            ));
        }
        Event::EvalStarted { step } => bar.set_message(format!("evaluating at step {step} ...")),
        Event::ExpertStarted { episodes } => bar.set_message(format!(
            "scripted expert: {episodes} episodes for the replay ..."
        )),
        Event::Note(n) => say(format!("note: {n}")),
        Event::Expert(x) => say(format!(
            "expert replay: {} scripted-expert episodes on the training targets, {} reached the target, {} transitions [{:.0} s]",
            x.episodes, x.successes, x.transitions, x.wall_s
        )),
        Event::Eval(r) => say(format!(
            "eval {} @ {} steps ({:.0} s wall): success rate {:.1} %, procedure time {}, path ratio {:.1} %{}{}{} [{:.0} s]",
            r.eval,
            r.step,
            r.wall_s,
            r.success_rate_pct,
            r.procedure_time_s
                .map_or("-".into(), |p| format!("{p:.1} s")),
            r.path_ratio_pct,
            r.val_success_rate_pct
                .map_or(String::new(), |v| format!(", validation {v:.1} %")),
            if r.best { "  (best held-out)" } else { "" },
            if r.selected {
                "  (selected on validation)"
            } else {
                ""
            },
            r.eval_wall_s
        )),
    };
    let rep = train_run(&cfg, &run_dir, a.resume, &mut observer)?;
    bar.finish_and_clear();
    outln!(
        "trained {} exploration steps ({} this session{}, {:.1} steps/s excl. evaluation), {} episodes, {} updates",
        rep.steps,
        rep.session_steps,
        rep.resumed_from
            .map_or(String::new(), |s| format!(", resumed from {s}")),
        rep.steps_per_s,
        rep.episodes,
        rep.updates
    )?;
    let selection = mtnav::train::rundir::Selection {
        paper: rep.best.clone(),
        validation: rep.selected.clone(),
    };
    for line in selection.describe() {
        outln!("{line}")?;
    }
    outln!("run directory: {}", rep.run_dir.display())?;
    log.finish(&format!(
        "the run itself is complete (its CSVs in {} hold the evaluations)",
        rep.run_dir.display()
    ))
}

/// Arguments of `mtnav eval`.
pub struct EvalArgs<'a> {
    pub policy: &'a Path,
    /// `None`: 100, or with `anatomies` every held-out target of every anatomy once.
    pub episodes: Option<usize>,
    /// A set of anatomies (`--anatomies SPEC`) instead of the env config's.
    pub anatomies: Option<&'a str>,
    pub env: &'a Path,
    pub threads: usize,
    pub plot: Option<&'a Path>,
    /// Every episode's tip positions per step, as a run's `trajectories/eval-STEP.csv`.
    pub trajectories: Option<&'a Path>,
    pub json: bool,
    /// The paper's deterministic actions, or sampled ones (`--stochastic`).
    pub acting: Acting,
}

/// How the evaluation acted, for the summary line.
fn acting_label(acting: Acting) -> String {
    match acting {
        Acting::Deterministic => "deterministic policy".into(),
        Acting::Sampled { seed } => format!("stochastic policy (sampled actions, seed {seed})"),
    }
}

/// Re-evaluates a saved policy on the held-out targets and prints the paper's metrics; the
/// tracking mode follows from the policy's observation width. `--plot`: the guidewire and
/// catheter tip trajectories of the episode(s) to the first held-out target.
pub fn eval(a: &EvalArgs) -> anyhow::Result<()> {
    if let Some(p) = a.plot {
        plot::check_format(p).context("--plot")?;
    }
    let policy = PolicyModel::load(a.policy)
        .with_context(|| format!("loading the policy {}", a.policy.display()))?;
    let mut cfg = EnvConfig::load(a.env)?;
    let tracking = [Tracking::Single, Tracking::Dual]
        .into_iter()
        .find(|t| ObsLayout::new(*t, cfg.tracking_points).dim() == policy.arch.obs_dim)
        .with_context(|| {
            format!(
                "{}: observation width {} fits neither single nor dual tracking of {}",
                a.policy.display(),
                policy.arch.obs_dim,
                a.env.display()
            )
        })?;
    cfg.tracking = tracking;
    // The set is checked (syntax, arch types, seeds) before any anatomy is built.
    let items = a
        .anatomies
        .map(|spec| {
            anatomies::parse_set(&anatomies::split_spec(spec))
                .map_err(|e| anyhow::anyhow!("--anatomies: {e}"))
        })
        .transpose()?;
    let env = MtEnv::from_config(cfg)?;
    if let Some(items) = items {
        return eval_set(a, &policy, env, &items, tracking);
    }
    let s = evaluate_set_acting(
        &policy,
        std::slice::from_ref(&env),
        a.episodes.unwrap_or(100),
        a.threads,
        a.plot.is_some() || a.trajectories.is_some(),
        a.acting,
    )?;
    write_trajectories(a.trajectories, &s, std::slice::from_ref(&env))?;
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&s)?)?;
    } else {
        outln!(
            "{}: {} episodes on the {} held-out targets, {tracking} tracking, {} ({:.1} s)",
            a.policy.display(),
            s.episodes.len(),
            mtnav::train::eval_targets(&env).len(),
            acting_label(a.acting),
            s.wall_s
        )?;
        print_metrics(&s)?;
        print_selection(a.policy)?;
        outln!("  per target (successes / episodes, mean path ratio):")?;
        for t in mtnav::train::eval_targets(&env) {
            let eps: Vec<_> = s.episodes.iter().filter(|e| e.target == t).collect();
            if eps.is_empty() {
                continue;
            }
            let ok = eps.iter().filter(|e| e.success).count();
            let pr = eps.iter().map(|e| e.path_ratio).sum::<f64>() / eps.len() as f64;
            outln!(
                "    {:<12} {ok}/{}  {:.1} %",
                t.to_string(),
                eps.len(),
                100.0 * pr
            )?;
        }
    }
    if let Some(path) = a.plot {
        let anatomy = env.anatomy().clone();
        let first = &s.episodes[0].target;
        let mut scene = Scene::anatomy(&anatomy);
        let name = a
            .policy
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned());
        scene.title = format!("{name}: tips to {first}");
        for e in s.episodes.iter().filter(|e| &e.target == first) {
            for (d, c, name, width) in [
                (1usize, colours::CATHETER, "catheter tip", 3),
                (0usize, colours::GUIDEWIRE, "guidewire tip", 2),
            ] {
                scene.lines.push(Line {
                    points: e
                        .trajectory
                        .iter()
                        .map(|tips| anatomy.fluoro.project(&mtnav::anatomy::Vec3::from(tips[d])))
                        .collect(),
                    colour: c,
                    width_px: width,
                    label: (e.index == s.episodes[0].index).then(|| name.to_string()),
                });
            }
        }
        if let Ok((_, t)) = first.resolve(&anatomy) {
            scene.markers.push(Markers {
                points: vec![anatomy.fluoro.project(&t.point)],
                colour: colours::TEST,
                size_px: 6,
                shape: Shape::Cross,
                label: Some("target".into()),
            });
        }
        plot::save(&scene, path, 1100)
            .with_context(|| format!("writing the plot {}", path.display()))?;
        if !a.json {
            outln!("wrote {}", path.display())?;
        }
    }
    Ok(())
}

/// A temporary directory removed when dropped (generated anatomies of `eval --anatomies`).
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `--trajectories FILE`: the evaluation's tip paths over `envs`' anatomies, as the trainer
/// writes `trajectories/eval-STEP.csv`.
fn write_trajectories(
    path: Option<&Path>,
    s: &mtnav::train::EvalSummary,
    envs: &[MtEnv],
) -> anyhow::Result<()> {
    let (Some(path), Some(first)) = (path, envs.first()) else {
        return Ok(());
    };
    let hz = first.sim().config().control_hz;
    let anatomies: Vec<_> = envs.iter().map(|e| e.anatomy().clone()).collect();
    mtnav::train::rundir::write_trajectories(path, s, &anatomies, hz)
        .with_context(|| format!("--trajectories {}", path.display()))
}

/// `mtnav eval --anatomies SPEC`: the policy over a set of anatomies, per anatomy and per
/// arch type.
fn eval_set(
    a: &EvalArgs,
    policy: &PolicyModel,
    base: MtEnv,
    items: &[anatomies::SetItem],
    tracking: Tracking,
) -> anyhow::Result<()> {
    if a.plot.is_some() {
        anyhow::bail!("--plot draws one anatomy: use it without --anatomies");
    }
    let tmp =
        TempDir(std::env::temp_dir().join(format!("mtnav-eval-anatomies-{}", std::process::id())));
    let t0 = std::time::Instant::now();
    let tomls = anatomies::resolve(items, &base.config().anatomy, &tmp.0)?;
    let envs = anatomies::build_envs(&base, &tomls)?;
    let build_s = t0.elapsed().as_secs_f64();
    let per_anatomy: Vec<usize> = envs
        .iter()
        .map(|e| mtnav::train::eval_targets(e).len())
        .collect();
    let episodes = a.episodes.unwrap_or(per_anatomy.iter().sum());
    let s = evaluate_set_acting(
        policy,
        &envs,
        episodes,
        a.threads,
        a.trajectories.is_some(),
        a.acting,
    )?;
    write_trajectories(a.trajectories, &s, &envs)?;
    let by_anatomy = mtnav::train::eval::group_summaries(&s.episodes, |e| Some(e.anatomy.clone()));
    let by_type = mtnav::train::eval::group_summaries(&s.episodes, |e| {
        Some(anatomies::type_label(&e.anatomy))
    });
    // Per arch type and side: whether a type's losses are one side's (e.g. the bovine LICA
    // route through the brachiocephalic trunk).
    let by_type_side = mtnav::train::eval::group_summaries(&s.episodes, |e| {
        Some(format!(
            "{} {}",
            anatomies::type_label(&e.anatomy),
            e.target.region
        ))
    });
    if a.json {
        let v = serde_json::json!({
            "summary": s,
            "per_anatomy": by_anatomy,
            "per_arch_type": by_type,
            "per_arch_type_and_side": by_type_side,
        });
        return outln!("{}", serde_json::to_string_pretty(&v)?).map_err(Into::into);
    }
    outln!(
        "{}: {} episodes over {}, {tracking} tracking, {} ({:.1} s; anatomies built in {build_s:.1} s)",
        a.policy.display(),
        s.episodes.len(),
        anatomies::describe(&envs),
        acting_label(a.acting),
        s.wall_s
    )?;
    print_metrics(&s)?;
    print_selection(a.policy)?;
    for (title, groups) in [
        ("anatomy", &by_anatomy),
        ("arch type", &by_type),
        ("arch type and side", &by_type_side),
    ] {
        outln!("  per {title} (episodes, success rate, procedure time, path ratio):")?;
        for g in groups.iter() {
            outln!(
                "    {:<16} {:>4}  {:>5.1} %  {:>7}  {:>5.1} %",
                g.name,
                g.episodes,
                g.success_rate_pct,
                g.procedure_time_s
                    .map_or("-".into(), |p| format!("{p:.1} s")),
                g.path_ratio_pct
            )?;
        }
    }
    Ok(())
}

/// The two selections of the run the policy file is in (its `selection.json`), if any.
fn print_selection(policy: &Path) -> anyhow::Result<()> {
    let dir = policy.parent().unwrap_or(Path::new("."));
    if let Some(sel) = mtnav::train::rundir::Selection::read(dir) {
        outln!(
            "  the run's selections ({}):",
            dir.join(mtnav::train::rundir::SELECTION_JSON).display()
        )?;
        for line in sel.describe() {
            outln!("    {line}")?;
        }
    }
    Ok(())
}

/// The paper's three metrics of an evaluation, one per line.
fn print_metrics(s: &mtnav::train::EvalSummary) -> anyhow::Result<()> {
    outln!("  success rate    {:.1} %", s.success_rate_pct)?;
    outln!(
        "  procedure time  {}",
        s.procedure_time_s
            .map_or("- (no success)".into(), |p| format!(
                "{p:.1} s (mean over successes)"
            ))
    )?;
    outln!(
        "  path ratio      {:.1} % (mean over all episodes)",
        s.path_ratio_pct
    )?;
    Ok(())
}

//! `mtnav` command line: clap definitions and wiring only; logic lives in the library.

mod cli;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Autonomous guidewire + catheter navigation for mechanical thrombectomy
/// (Robertshaw, Karstensen, Jackson et al., IJCARS 2024), end to end on one machine.
#[derive(Parser)]
#[command(name = "mtnav", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The default anatomy config shipped with the project (kcl-mt, the paper's vessel model).
pub const DEFAULT_ANATOMY: &str = "configs/anatomy/kcl-mt.toml";

/// The default environment config (anatomy, devices, simulator, tracking, timeout).
pub const DEFAULT_ENV: &str = "configs/env.toml";

#[derive(Subcommand)]
enum Command {
    /// Describe the vessel anatomy: branches, insertion point, LICA/RICA targets, path
    /// lengths and the anatomy checks; optionally plot the fluoroscopy projection.
    /// `mtnav anatomy generate` draws a new patient (arch type I, II, III or bovine).
    #[command(args_conflicts_with_subcommands = true)]
    Anatomy {
        #[command(subcommand)]
        what: Option<AnatomyCommand>,
        /// Anatomy config (TOML).
        #[arg(long, default_value = DEFAULT_ANATOMY)]
        config: PathBuf,
        /// Print one JSON object instead of tables.
        #[arg(long)]
        json: bool,
        /// Draw the 2D projection (x', z') with lumen outline and targets (.png or .svg).
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
    /// The guidewire + catheter simulator: benchmark, a scripted run to a target, and
    /// validation against beam theory.
    Sim {
        #[command(subcommand)]
        what: SimCommand,
    },
    /// Maximum-entropy IRL: fit one reward network per target branch from demonstrations,
    /// or draw a fitted reward over the anatomy.
    Irl {
        #[command(subcommand)]
        what: IrlCommand,
    },
    /// The recording studio: drive the guidewire (arrows) and catheter (W/A/S/D) from the
    /// keyboard in a full-screen terminal app, one MCAP demonstration per target; `--auto`
    /// records the scripted expert instead (no terminal needed).
    Record {
        /// Target branch: lica | rica.
        #[arg(long)]
        branch: String,
        /// First training target (index within the branch's 20 training targets).
        #[arg(long, default_value_t = 0)]
        target: usize,
        /// Visit every STRIDE-th training target from there (2: ten spread over twenty).
        #[arg(long, default_value_t = 2)]
        stride: usize,
        /// Directory for the demonstrations (created if missing).
        #[arg(long, default_value = "demos")]
        out: PathBuf,
        /// Record the scripted demonstrator instead of the keyboard.
        #[arg(long)]
        auto: bool,
        /// Demonstrations to record (the paper: 10 per branch).
        #[arg(long, default_value_t = 10)]
        count: usize,
        /// Observed devices in the recorded observations (overrides the env config).
        #[arg(long)]
        tracking: Option<mtnav::env::Tracking>,
        /// Environment config (TOML).
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
    },
    /// Demonstration files: list a directory, plot one.
    Demos {
        #[command(subcommand)]
        what: DemosCommand,
    },
    /// Train a SAC agent (LSTM embedder) on the training targets with periodic held-out
    /// evaluation; writes a run directory (configs, CSVs, checkpoints, best/final weights).
    Train {
        /// Reward: dense (R1) | irl (R2) | shaped (R3 = R1 + 0.001 R2). Default: the config's.
        #[arg(long)]
        reward: Option<mtnav::train::RewardKind>,
        /// Observed devices: single | dual. Default: the config's.
        #[arg(long)]
        tracking: Option<mtnav::env::Tracking>,
        /// Training config (TOML).
        #[arg(long, default_value = "configs/train.toml")]
        config: PathBuf,
        /// Total exploration steps (overrides sac.total_steps; with --resume: the new total).
        #[arg(long)]
        steps: Option<u64>,
        /// Seed (overrides sac.seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Rollout worker threads (0 = single-threaded, reproducible).
        #[arg(long)]
        workers: Option<usize>,
        /// Run directory (default runs/REWARD-TRACKING-seedS).
        #[arg(long)]
        run_dir: Option<PathBuf>,
        /// The paper's SAC: learn from own exploration only (sets `[expert] episodes = 0` and
        /// `sac.bc_weight = 0`; the shipped config learns from the scripted expert too) at
        /// stEVE's update-to-data ratio (`sac.update_to_data = 0.05`: 1 update per 20 steps).
        #[arg(long)]
        paper_sac: bool,
        /// Continue the run in --run-dir from its last checkpoint.
        #[arg(long)]
        resume: bool,
        /// Training anatomies, one drawn per episode (overrides `[anatomies] train`),
        /// comma-separated: `env`, an anatomy TOML, or TYPES:SEEDS of generated ones (TYPES =
        /// I, II, III, bovine joined by +, or all; SEEDS = S or A-B), e.g. `env,I+II+III:0-6`.
        /// Generated ones are written to RUN/anatomies/. The IRL networks (irl, shaped) were
        /// fitted on kcl-mt demonstrations and are used as-is on other anatomies.
        #[arg(long, value_name = "SPEC")]
        anatomies: Option<String>,
        /// Held-out anatomies for the periodic evaluation (overrides `[anatomies] heldout`;
        /// same SPEC; default: the training anatomies' held-out targets). An anatomy in both
        /// sets is an error.
        #[arg(long, value_name = "SPEC")]
        heldout: Option<String>,
    },
    /// Re-evaluate a saved policy on the held-out targets (deterministic) and print the
    /// paper's metrics: success rate, procedure time, path ratio, per-target outcomes; with
    /// --anatomies, over a set of anatomies, per anatomy and per arch type.
    Eval {
        /// Policy weights (e.g. runs/NAME/best.safetensors).
        #[arg(long)]
        policy: PathBuf,
        /// Episodes, cycling the 20 held-out targets (paper: 100; default 100, with
        /// --anatomies every held-out target of every anatomy once).
        #[arg(long)]
        episodes: Option<usize>,
        /// Evaluate on these anatomies instead of the env config's, comma-separated: `env`
        /// (the env config's anatomy), an anatomy TOML, or TYPES:SEEDS of generated ones
        /// (TYPES = I, II, III, bovine joined by +, or all; SEEDS = S or A-B), e.g.
        /// `bovine:100-104,I+II+III:100-101`. Generated anatomies go to a temporary directory.
        #[arg(long, value_name = "SPEC")]
        anatomies: Option<String>,
        /// Environment config (TOML); tracking follows from the policy.
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
        /// Threads (0 = one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Plot the guidewire and catheter tip trajectories to the first held-out target.
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
        /// Write every episode's guidewire and catheter tip positions per step to FILE (CSV,
        /// the format of a training run's `trajectories/eval-STEP.csv`).
        #[arg(long, value_name = "FILE")]
        trajectories: Option<PathBuf>,
        /// Print the episodes and metrics as JSON.
        #[arg(long)]
        json: bool,
        /// Sample actions from the policy (as in exploration) instead of the paper's
        /// deterministic tanh(mean); episode i draws with seed --seed + i.
        #[arg(long)]
        stochastic: bool,
        /// Seed of the sampled actions (with --stochastic).
        #[arg(long, default_value_t = 0, requires = "stochastic")]
        seed: u64,
    },
    /// The paper's Tables 1 and 2 (with the paper's numbers beside ours, mean ± 95 % CI over
    /// seeds, paired t-tests per held-out target) and Figs. 2-4 from run directories; writes
    /// OUT/report.md and the figures. Incomplete or unreadable runs are listed and skipped.
    Report {
        /// A directory of run directories (e.g. runs/), or one run directory.
        #[arg(default_value = "runs")]
        runs: PathBuf,
        /// Output directory.
        #[arg(long, default_value = "report")]
        out: PathBuf,
        /// Figure format: png | svg.
        #[arg(long, default_value = "png")]
        format: String,
        /// Held-out target of the trajectory figure (Fig. 3), region:test:index.
        #[arg(long, default_value = "lica:test:0")]
        target: String,
        /// Environment config: anatomy and the demonstrator's environment (TOML).
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
        /// Label the report as a quick run (not results).
        #[arg(long)]
        quick: bool,
    },
    /// The main job in one command: IRL fit on the demonstrations, training of single-dense,
    /// dual-dense, dual-irl and dual-shaped per seed, re-evaluation of each best policy on
    /// the held-out targets, and the report. Re-running resumes / skips finished stages.
    ///
    /// The training grid (configuration x seed) runs as independent, resumable tasks: on this
    /// machine (`--executor local`, `--jobs` at once) or as a Slurm job array with a dependent
    /// report job (`--executor slurm`; scripts in DIR/slurm/, follow with `--status DIR`).
    /// Wall time on the shipped defaults (250k steps per run): ~65-80 min per run alone on 2
    /// cores, 1.2-2.3 h with a second run beside it (docs/results/campaign), so ~4-5 h per
    /// seed on one 2-core machine. `--quick` finishes in minutes (tiny step counts and small
    /// networks; a first look, not results).
    Pipeline {
        /// Tiny step counts and small networks (a few minutes; labelled as not results).
        #[arg(long)]
        quick: bool,
        /// Output directory (default runs/pipeline, with --quick runs/pipeline-quick).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Seeds per configuration, comma-separated (several give 95 % CIs).
        #[arg(long, value_delimiter = ',', default_value = "0")]
        seeds: Vec<u64>,
        /// Exploration steps per run (overrides the config's, and --quick's).
        #[arg(long)]
        steps: Option<u64>,
        /// Training config (TOML).
        #[arg(long, default_value = "configs/train.toml")]
        config: PathBuf,
        /// Every run with the paper's SAC protocol, as `mtnav train --paper-sac` (no
        /// scripted-expert replay or behaviour cloning; stEVE's 1 update per 20 steps).
        #[arg(long)]
        paper_sac: bool,
        /// Environment config (TOML).
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
        /// Demonstrations for the IRL fit.
        #[arg(long, default_value = "demos")]
        demos: PathBuf,
        /// Episodes of each best policy's re-evaluation (default 100 as the paper; --quick 20).
        #[arg(long)]
        eval_episodes: Option<usize>,
        /// Where the grid's runs run: local (child processes on this machine) | slurm (an
        /// sbatch job array + a dependent report job; returns after submitting).
        #[arg(long, value_enum, default_value = "local")]
        executor: cli::pipeline::Executor,
        /// Local executor: runs at once (default: the cores / (workers + 1)).
        #[arg(long)]
        jobs: Option<usize>,
        /// Rollout worker threads per run (overrides the training config's `workers`).
        #[arg(long)]
        workers: Option<usize>,
        /// Slurm options file (partition, time_limit, cpus_per_task, sbatch_options).
        #[arg(long, default_value = cli::pipeline::DEFAULT_SLURM_CONFIG)]
        slurm_config: PathBuf,
        /// Slurm partition of every job.
        #[arg(long)]
        partition: Option<String>,
        /// Slurm time limit of each job, training task or report (e.g. 4:00:00); a task
        /// stopped by it resumes when resubmitted.
        #[arg(long)]
        time_limit: Option<String>,
        /// Slurm CPUs per task (default: workers + 1).
        #[arg(long)]
        cpus_per_task: Option<usize>,
        /// Extra #SBATCH option (repeatable), e.g. --sbatch-option=--mem=4G.
        #[arg(long = "sbatch-option", allow_hyphen_values = true)]
        sbatch_options: Vec<String>,
        /// Print the state of the pipeline in DIR (queued, running, finished, failed per run,
        /// from squeue/sacct and the run directories) and exit.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["task", "finish"])]
        status: Option<PathBuf>,
        /// Train only task I of the plan in --out DIR (what each executor runs per run).
        #[arg(long, value_name = "I", conflicts_with = "finish")]
        task: Option<usize>,
        /// Only re-evaluate and report the pipeline in --out DIR (the Slurm report job).
        #[arg(long)]
        finish: bool,
    },
    /// Release-mode benchmarks (measured numbers; run with `cargo run --release`).
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Subcommand)]
enum AnatomyCommand {
    /// Generate a patient: iliac access, aorta, an arch of the given clinical type with its
    /// branches, carotid bifurcations (ICA + ECA) and intracranial stubs, drawn from
    /// published morphometric ranges (src/anatomy/generate.rs). Writes OUT/<id>.toml,
    /// OUT/centerlines/*.mrk.json (as kcl-mt) and OUT/generated.json (the drawn numbers),
    /// after loading them back and passing the anatomy checks.
    Generate {
        /// Clinical arch type: I | II | III | bovine (vertical drop from the arch top to the
        /// brachiocephalic origin < 1, 1-2, > 2 left-CCA diameters; bovine: LCCA from the BCT).
        #[arg(long)]
        arch_type: mtnav::anatomy::generate::ArchType,
        /// Seed: the same type and seed give the same files.
        #[arg(long)]
        seed: u64,
        /// Output directory (must not exist, or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Also draw the fluoroscopy projection (.png or .svg).
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum DemosCommand {
    /// One row per demonstration: file, branch, target, steps, success, procedure time,
    /// demonstrator; unreadable files are reported as warnings.
    Ls {
        /// Directory of .mcap demonstrations.
        dir: PathBuf,
    },
    /// Both tips' 2D paths over the anatomy (like the paper's Fig. 3a).
    Plot {
        /// A demonstration (.mcap).
        file: PathBuf,
        /// Figure to write (.png or .svg).
        #[arg(long)]
        out: PathBuf,
        /// Environment config naming the anatomy (TOML).
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
    },
}

#[derive(Subcommand)]
enum IrlCommand {
    /// Fit the LICA and RICA reward networks (Boltzmann policy over the 81 discrete actions,
    /// full-batch Adam) with leave-demos-out metrics; writes models/irl-{lica,rica}.* .
    Fit {
        /// Directory of .mcap demonstrations (both branches).
        dir: PathBuf,
        /// Output directory for irl-<branch>.safetensors + irl-<branch>.json.
        #[arg(long, default_value = "models")]
        out: PathBuf,
        /// Full-batch Adam iterations per fit (each held-out fold and the final fit).
        #[arg(long, default_value_t = mtnav::irl::DEFAULT_ITERATIONS)]
        iterations: usize,
        /// Seed of the weight initialisation (the same for every branch).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Leave-demos-out folds for the held-out metric.
        #[arg(long, default_value_t = 5)]
        folds: usize,
        /// Weight of the policy-entropy bonus (0 = maximum likelihood).
        #[arg(long, default_value_t = 0.0)]
        entropy_weight: f32,
    },
    /// Draw a fitted reward over the 2D anatomy (max over actions at tip positions along all
    /// branches) with the branch's demonstrated tip paths on top.
    Show {
        /// Model weights (e.g. models/irl-lica.safetensors).
        model: PathBuf,
        /// Figure to write (.png or .svg).
        #[arg(long)]
        out: PathBuf,
        /// Environment config naming the anatomy (TOML).
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
        /// Demonstrations whose tip paths are drawn.
        #[arg(long, default_value = "demos")]
        demos: PathBuf,
        /// Target in the observations, region:split:index (default: the branch's middle
        /// training target).
        #[arg(long)]
        target: Option<String>,
    },
}

#[derive(Subcommand)]
enum SimCommand {
    /// Simulator speed and equilibrium on one thread. `--workload navigation` (default): the
    /// scripted expert to all 20 held-out targets (steps/s, converged fraction of substeps,
    /// iterations, targets reached, end-of-step wall force, nodes, sim_errors); `--workload
    /// random`: random actions with both devices on the training targets.
    Bench {
        /// navigation | random.
        #[arg(long, default_value = "navigation", value_parser = ["navigation", "random"])]
        workload: String,
        /// Control steps to run (random workload).
        #[arg(long, default_value_t = 2000)]
        steps: usize,
        /// Navigation workload: after the timed pass, N untimed passes with Gaussian noise of
        /// 1e-6 on every normalised action (seeded per pass), counting per target how often
        /// the expert still reaches it (JSON `perturbed_reached` of `perturbed_episodes`).
        #[arg(long, default_value_t = 0)]
        perturbed: usize,
        /// Observed devices (overrides the env config): single | dual.
        #[arg(long)]
        tracking: Option<mtnav::env::Tracking>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Environment config (TOML).
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
        /// Print one JSON object (keys `steps_per_second`, `sim_errors`, ...).
        #[arg(long)]
        json: bool,
    },
    /// Drive both devices to one target with a policy and print the outcome (success,
    /// procedure time, path ratio, wall force); optionally plot the anatomy with both devices'
    /// final shapes and tip paths.
    Run {
        /// Target as region:split:index, e.g. lica:test:0 (index within the split).
        #[arg(long)]
        target: String,
        /// Who drives: `scripted` (the privileged expert of src/scripted.rs).
        #[arg(long, default_value = "scripted")]
        policy: String,
        /// Environment config (TOML).
        #[arg(long, default_value = DEFAULT_ENV)]
        env: PathBuf,
        /// Write a figure (.png or .svg).
        #[arg(long, value_name = "FILE")]
        plot: Option<PathBuf>,
        /// Print the final info as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run the validation cases (beam theory; the shipped devices in a straight tube) and
    /// print a table: case, inputs, reference, simulated value, error %. Exits non-zero if a
    /// case is outside its tolerance.
    Validate {
        /// Print the cases as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Lumen wall queries per second, single thread, for points near the kcl-mt wall.
    Lumen {
        /// Anatomy config (TOML).
        #[arg(long, default_value = DEFAULT_ANATOMY)]
        config: PathBuf,
        /// Print one JSON object (key `queries_per_second`).
        #[arg(long)]
        json: bool,
    },
    /// SAC update time (MLP and LSTM embedder) and Pendulum training-loop throughput.
    Nn {
        /// Print one JSON object (keys `sac_update_us`, `sac_lstm_update_us`,
        /// `train_steps_per_second`).
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    // Behave like a Unix tool when piped into `head`: exit quietly instead of panicking.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Anatomy {
            what: None,
            config,
            json,
            plot,
        } => cli::anatomy::run(&config, json, plot.as_deref()),
        Command::Anatomy {
            what:
                Some(AnatomyCommand::Generate {
                    arch_type,
                    seed,
                    out,
                    plot,
                }),
            ..
        } => cli::anatomy::generate(arch_type, seed, &out, plot.as_deref()),
        Command::Sim { what } => match what {
            SimCommand::Bench {
                workload,
                steps,
                perturbed,
                tracking,
                seed,
                env,
                json,
            } => match workload.as_str() {
                "random" if perturbed > 0 => Err(anyhow::anyhow!(
                    "--perturbed applies to the navigation workload only (the random workload has no expert to perturb)"
                )),
                "random" => cli::sim::bench(&env, tracking, steps, seed, json),
                _ => cli::sim::bench_navigation(&env, tracking, perturbed, json),
            },
            SimCommand::Run {
                target,
                policy,
                env,
                plot,
                json,
            } => cli::sim::run(&env, &target, &policy, plot.as_deref(), json),
            SimCommand::Validate { json } => cli::sim_validate::run(
                json,
                Path::new("configs/devices/guidewire.toml"),
                Path::new("configs/devices/catheter.toml"),
            ),
        },
        Command::Irl { what } => match what {
            IrlCommand::Fit {
                dir,
                out,
                iterations,
                seed,
                folds,
                entropy_weight,
            } => cli::irl::fit(&cli::irl::FitArgs {
                dir: &dir,
                out: &out,
                iterations,
                seed,
                folds,
                entropy_weight,
            }),
            IrlCommand::Show {
                model,
                out,
                env,
                demos,
                target,
            } => cli::irl::show(&cli::irl::ShowArgs {
                model: &model,
                out: &out,
                env: &env,
                demos: &demos,
                target: target.as_deref(),
            }),
        },
        Command::Record {
            branch,
            target,
            stride,
            out,
            auto,
            count,
            tracking,
            env,
        } => cli::record::record(&cli::record::RecordArgs {
            env: &env,
            branch: &branch,
            target,
            stride,
            out: &out,
            auto,
            count,
            tracking,
        }),
        Command::Demos { what } => match what {
            DemosCommand::Ls { dir } => cli::record::ls(&dir),
            DemosCommand::Plot { file, out, env } => cli::record::plot_demo(&file, &out, &env),
        },
        Command::Train {
            reward,
            tracking,
            config,
            steps,
            seed,
            workers,
            run_dir,
            paper_sac,
            resume,
            anatomies,
            heldout,
        } => cli::train::train(&cli::train::TrainArgs {
            anatomies: anatomies.as_deref(),
            heldout: heldout.as_deref(),
            config: &config,
            reward,
            tracking,
            steps,
            seed,
            workers,
            run_dir: run_dir.as_deref(),
            paper_sac,
            resume,
        }),
        Command::Eval {
            policy,
            episodes,
            env,
            threads,
            plot,
            trajectories,
            json,
            anatomies,
            stochastic,
            seed,
        } => cli::train::eval(&cli::train::EvalArgs {
            policy: &policy,
            episodes,
            anatomies: anatomies.as_deref(),
            env: &env,
            threads,
            plot: plot.as_deref(),
            trajectories: trajectories.as_deref(),
            json,
            acting: if stochastic {
                mtnav::train::Acting::Sampled { seed }
            } else {
                mtnav::train::Acting::Deterministic
            },
        }),
        Command::Report {
            runs,
            out,
            format,
            target,
            env,
            quick,
        } => cli::report::run(&cli::report::ReportArgs {
            runs: &runs,
            out: &out,
            env: &env,
            format: &format,
            target: &target,
            quick,
        }),
        Command::Pipeline {
            quick,
            out,
            seeds,
            steps,
            config,
            paper_sac,
            env,
            demos,
            eval_episodes,
            executor,
            jobs,
            workers,
            slurm_config,
            partition,
            time_limit,
            cpus_per_task,
            sbatch_options,
            status,
            task,
            finish,
        } => {
            let dir = cli::pipeline::out_dir(quick, out.as_deref());
            if let Some(d) = status {
                cli::pipeline::status(&d)
            } else if let Some(i) = task {
                cli::pipeline::task(&dir, i)
            } else if finish {
                cli::pipeline::finish(&dir)
            } else {
                cli::pipeline::run(&cli::pipeline::PipelineArgs {
                    quick,
                    out: out.as_deref(),
                    seeds: &seeds,
                    steps,
                    config: &config,
                    paper_sac,
                    env: &env,
                    demos: &demos,
                    eval_episodes,
                    executor,
                    jobs,
                    workers,
                    slurm_config: &slurm_config,
                    slurm: mtnav::pipeline::slurm::SlurmConfig {
                        partition,
                        time_limit,
                        cpus_per_task,
                        sbatch_options,
                    },
                })
            }
        }
        Command::Bench { what } => match what {
            BenchCommand::Lumen { config, json } => cli::anatomy::bench_lumen(&config, json),
            BenchCommand::Nn { json } => cli::bench_nn::run(json),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => ExitCode::from(cli::out::exit_code_for(&e, &one_line(&e))),
    }
}

/// The error and its causes on one line, skipping a cause whose text the message already
/// contains (library errors include their source in their own message).
fn one_line(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        // One line even when a cause's text spans several (a parser's excerpt).
        let text = cause
            .to_string()
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

//! The report (issue 8): the paper's Tables 1 and 2 from run directories, mean ± 95 % CI over
//! seeds, paired t-tests on per-target outcomes, and Figs. 2–4 (training curves and tip
//! trajectories), written as `report.md` plus PNG or SVG figures.
//!
//! Read in this order: [`stats`] (t distribution, CI, paired t-test), [`csv`] and [`runs`]
//! (reading run directories), [`paper`] (the paper's numbers), [`tables`] (aggregation and
//! comparisons), [`curves`] and [`trajectories`] (figures), [`endpoints`] (where failed
//! episodes end), [`reeval`] (the pipeline's re-evaluation file); [`write`] assembles
//! everything.

pub mod csv;
pub mod curves;
pub mod endpoints;
mod error;
pub mod paper;
pub mod reeval;
pub mod runs;
pub mod stats;
pub mod tables;
pub mod trajectories;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub use error::ReportError;
pub use runs::{Run, Skipped, load_run, scan};

use crate::env::{EnvConfig, MtEnv, TargetRef, Tracking};
use crate::train::RewardKind;
use endpoints::FailureEnds;
use tables::{Group, TABLE1, TABLE2, compare, label, markdown_comparison, markdown_table};

/// Written by `mtnav pipeline` into its runs directory: `{"quick": true, ...}` labels the
/// report as a quick run.
pub const PIPELINE_JSON: &str = "pipeline.json";

/// What to report and where.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// A directory of run directories (or one run directory).
    pub runs_dir: PathBuf,
    /// Output directory (created): `report.md` and the figures.
    pub out_dir: PathBuf,
    /// Environment config: the anatomy for Fig. 3 and the demonstrator's environment.
    pub env_config: PathBuf,
    /// Figure format: `png` or `svg`.
    pub format: String,
    /// The held-out target of Fig. 3 (paper: one in the LICA).
    pub target: TargetRef,
    /// Label the report as a quick run (also set by `pipeline.json` with `"quick": true`).
    pub quick: bool,
}

/// What was written.
#[derive(Clone, Debug)]
pub struct ReportOutcome {
    pub report: PathBuf,
    pub figures: Vec<PathBuf>,
    /// Runs used.
    pub runs: usize,
    pub skipped: Vec<Skipped>,
    /// Figures not drawn and why (one line each).
    pub notes: Vec<String>,
}

fn is_quick(runs_dir: &Path) -> bool {
    std::fs::read_to_string(runs_dir.join(PIPELINE_JSON))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("quick").and_then(|q| q.as_bool()))
        .unwrap_or(false)
}

/// Reads the runs, writes `out_dir/report.md` and the figures (atomically).
pub fn write(opts: &ReportOptions) -> Result<ReportOutcome, ReportError> {
    let format = opts.format.to_ascii_lowercase();
    if format != "png" && format != "svg" {
        return Err(ReportError::File {
            path: opts.out_dir.clone(),
            msg: format!("figure format `{}` (use png or svg)", opts.format),
        });
    }
    let (runs, skipped) = scan(&opts.runs_dir)?;
    std::fs::create_dir_all(&opts.out_dir).map_err(error::io(
        &opts.out_dir,
        "cannot create the report directory",
    ))?;
    let quick = opts.quick || is_quick(&opts.runs_dir);
    let mut figures = Vec::new();
    let mut notes = Vec::new();
    let fig = |name: &str| opts.out_dir.join(format!("{name}.{format}"));

    // Two directories with one configuration and seed would count as two seeds.
    for (i, a) in runs.iter().enumerate() {
        for b in &runs[i + 1..] {
            if (a.reward, a.tracking, a.seed) == (b.reward, b.tracking, b.seed) {
                notes.push(format!(
                    "{} and {} share reward, tracking and seed {}: both are counted",
                    a.name, b.name, a.seed
                ));
            }
        }
    }
    let with_expert = runs.iter().filter(|r| r.expert_active).count();
    if with_expert > 0 {
        notes.push(format!(
            "{with_expert} of {} runs learned from the scripted expert (expert replay and/or \
             behaviour cloning; not in the paper, see the Runs table): their rows measure more \
             than the paper's reward comparison",
            runs.len()
        ));
    }
    // A pipeline's runs sit one level deeper.
    if let Ok(rd) = std::fs::read_dir(&opts.runs_dir) {
        let mut nested: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path().join("runs"))
            .filter(|p| p.join(PIPELINE_JSON).is_file())
            .collect();
        nested.sort();
        for p in nested {
            notes.push(format!(
                "{} holds a pipeline's runs (not included): `mtnav report {}`",
                p.display(),
                p.display()
            ));
        }
    }

    let t1: Vec<Group> = TABLE1.iter().map(|&k| Group::of(k, &runs)).collect();
    let t2: Vec<Group> = TABLE2.iter().map(|&k| Group::of(k, &runs)).collect();

    // Figs. 2 and 4: curves.
    for (name, title, groups) in [
        (
            "fig2-tracking",
            "Single vs dual device tracking (dense reward)",
            &t1,
        ),
        (
            "fig4-rewards",
            "Dense vs IRL vs shaped reward (dual tracking)",
            &t2,
        ),
    ] {
        let series: Vec<curves::Series> = groups
            .iter()
            .enumerate()
            .flat_map(|(i, g)| {
                g.runs.iter().map(move |r| curves::Series {
                    label: label(g.key, name == "fig4-rewards"),
                    colour: curves::PALETTE[i % curves::PALETTE.len()],
                    points: r
                        .evals
                        .iter()
                        .map(|e| (e.step as f64, e.success_rate_pct, e.path_ratio_pct))
                        .collect(),
                })
            })
            .collect();
        let p = fig(name);
        curves::save(&p, title, &series)?;
        figures.push(p);
    }

    // Fig. 3: trajectories; and where the failed episodes end.
    let mut fig3: Vec<(String, PathBuf)> = Vec::new();
    let mut ends: Vec<(String, usize, FailureEnds)> = Vec::new();
    match EnvConfig::load(&opts.env_config).and_then(MtEnv::from_config) {
        Err(e) => {
            notes.push(format!("Fig. 3 not drawn: {e}"));
            notes.push(format!("Where failed episodes end not given: {e}"));
        }
        Ok(mut env) => {
            let anatomy = env.anatomy().clone();
            ends = failure_ends(&runs, &anatomy, &mut notes)?;
            let t = &opts.target;
            match trajectories::demonstrator(&mut env, t) {
                Ok(tips) => {
                    let p = fig("fig3a-demonstrator");
                    let outcome = if tips.success {
                        "reached"
                    } else {
                        "not reached"
                    };
                    let title = format!("a  Demonstrator: {t}, {outcome}");
                    trajectories::save(&anatomy, t, &title, &tips, &p)?;
                    fig3.push(("a. Demonstrator (scripted expert)".into(), p.clone()));
                    figures.push(p);
                }
                Err(e) => notes.push(format!("Fig. 3a not drawn: {e}")),
            }
            for (tag, key, what) in [
                ("b-single", TABLE1[0], "Single-tracking"),
                ("c-dual", TABLE1[1], "Dual-tracking"),
                ("d-irl", TABLE2[1], "IRL"),
            ] {
                let g = Group::of(key, &runs);
                let mut drawn = false;
                let mut why = format!("no {}-{} run", key.0, key.1);
                for r in &g.runs {
                    match runs::best_trajectory(r, &t.to_string(), &anatomy.id) {
                        Ok(Some(tips)) => {
                            let p = fig(&format!("fig3{tag}"));
                            let outcome = if tips.success {
                                "reached"
                            } else {
                                "not reached"
                            };
                            let title = format!("{}  {what}: {t}, {outcome}", &tag[..1]);
                            trajectories::save(&anatomy, t, &title, &tips, &p)?;
                            fig3.push((
                                format!(
                                    "{}. {what} ({}, best evaluation at {} steps)",
                                    &tag[..1],
                                    r.name,
                                    r.best_eval().step
                                ),
                                p.clone(),
                            ));
                            figures.push(p);
                            drawn = true;
                            break;
                        }
                        Ok(None) => {
                            why = format!(
                                "{}: the best evaluation has no episode to {t} in {}",
                                r.name, anatomy.id
                            )
                        }
                        Err(e) => why = e.to_string(),
                    }
                }
                if !drawn {
                    notes.push(format!("Fig. 3{} ({what}) not drawn: {why}", &tag[..1]));
                }
            }
        }
    }

    let md = markdown(
        opts, quick, &runs, &skipped, &t1, &t2, &figures, &fig3, &ends, &notes,
    );
    let report = opts.out_dir.join("report.md");
    crate::atomic::write(&report, md.as_bytes()).map_err(error::io(&report, "cannot write"))?;
    Ok(ReportOutcome {
        report,
        figures,
        runs: runs.len(),
        skipped,
        notes,
    })
}

/// Per configuration that ran (sorted as the Safety table): a label, the runs whose best
/// evaluation has tip trajectories, and their failed episodes by final guidewire branch. Runs
/// without that file get a note (trajectories are off or the file was not kept).
fn failure_ends(
    runs: &[Run],
    anatomy: &crate::anatomy::Anatomy,
    notes: &mut Vec<String>,
) -> Result<Vec<(String, usize, FailureEnds)>, ReportError> {
    let mut namer = endpoints::BranchNamer::new(anatomy);
    let mut out = Vec::new();
    for key in ran_configurations(runs) {
        let mut tally = FailureEnds::default();
        let mut with = 0;
        for r in runs.iter().filter(|r| (r.reward, r.tracking) == key) {
            let path = crate::train::rundir::trajectory_path(&r.dir, r.best_eval().step);
            if !path.is_file() {
                notes.push(format!(
                    "{}: no tip trajectories of the best evaluation ({}), not in \"Where the failed episodes end\"",
                    r.name,
                    path.display()
                ));
                continue;
            }
            for e in endpoints::read(&path)? {
                let (gw, _) = namer.name(&r.dir, &e)?;
                tally.add(&e, &gw);
            }
            with += 1;
        }
        if with > 0 {
            out.push((tables::config_label(key), with, tally));
        }
    }
    Ok(out)
}

/// Every configuration among `runs`, sorted by name.
fn ran_configurations(runs: &[Run]) -> Vec<(RewardKind, Tracking)> {
    let mut ran: Vec<(RewardKind, Tracking)> =
        runs.iter().map(|r| (r.reward, r.tracking)).collect();
    ran.sort_by_key(|k| (k.0.to_string(), k.1.to_string()));
    ran.dedup();
    ran
}

fn rel(p: &Path) -> String {
    p.file_name()
        .map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into())
}

#[allow(clippy::too_many_arguments)]
fn markdown(
    opts: &ReportOptions,
    quick: bool,
    runs: &[Run],
    skipped: &[Skipped],
    t1: &[Group],
    t2: &[Group],
    figures: &[PathBuf],
    fig3: &[(String, PathBuf)],
    ends: &[(String, usize, FailureEnds)],
    notes: &[String],
) -> String {
    let mut s = String::from("# mtnav report\n\n");
    if quick {
        s.push_str(
            "> **QUICK RUN — not results.** Made by `mtnav pipeline --quick`: tiny step counts \
             and small networks, for a first look at the pipeline's outputs only. The numbers \
             below say nothing about the method.\n\n",
        );
    }
    let _ = writeln!(
        s,
        "Runs from `{}` (mtnav {}): {} used, {} skipped. Reproduction of Robertshaw et al., \
         IJCARS 2024; the paper's numbers are in the rows marked *(paper)*.\n",
        opts.runs_dir.display(),
        env!("CARGO_PKG_VERSION"),
        runs.len(),
        skipped.len()
    );
    s.push_str(
        "Each run is compared at its **best evaluation** (highest success rate on the held-out \
         targets; ties: lower procedure time), as in the paper. Success rate (%) over the \
         evaluation's episodes; procedure time (s) is the mean over successful episodes; path \
         ratio (%) the mean of 1 − remaining / initial path length over all episodes; \
         exploration steps are those at the best evaluation. With several seeds a cell is the \
         mean ± the 95 % confidence interval (Student t, n − 1 df) over seeds. p-values: \
         two-tailed paired Student's t-tests between two configurations over the held-out \
         targets (per target: the outcome pooled over the configuration's seeds at their best \
         evaluations; procedure time only over targets both reached).\n\n",
    );
    let eps: Vec<usize> = runs.iter().map(|r| r.best_eval().episodes).collect();
    if let (Some(lo), Some(hi)) = (eps.iter().min(), eps.iter().max()) {
        let _ = writeln!(
            s,
            "Evaluation episodes per evaluation: {} (paper: 100).\n",
            if lo == hi {
                lo.to_string()
            } else {
                format!("{lo}–{hi}")
            }
        );
    }

    let figure_md = |s: &mut String, name: &str, caption: &str| {
        if let Some(p) = figures.iter().find(|p| rel(p).starts_with(name)) {
            let _ = writeln!(s, "![{caption}]({})\n\n*{caption}*\n", rel(p));
        }
    };

    s.push_str("## Table 1: device tracking (dense reward)\n\n");
    s.push_str(&markdown_table(t1, false));
    s.push('\n');
    s.push_str(&markdown_comparison(&compare(&t1[0], &t1[1]), false));
    s.push('\n');
    figure_md(
        &mut s,
        "fig2-tracking",
        "Fig. 2: a success rate (%), b path ratio (%) during training for single vs dual device tracking.",
    );

    s.push_str("## Fig. 3: tip trajectories to one held-out LICA target\n\n");
    let _ = writeln!(
        s,
        "Guidewire (blue) and catheter (red) tip paths to `{}`, with the catheter's final \
         position highlighted. The demonstrator is the scripted expert driven on this held-out \
         target (the shipped demonstrations are on training targets); the agents' paths are \
         from their best evaluation.\n",
        opts.target
    );
    for (caption, p) in fig3 {
        let _ = writeln!(s, "![{caption}]({})\n\n*{caption}*\n", rel(p));
    }

    s.push_str("## Table 2: reward functions (dual tracking)\n\n");
    s.push_str(&markdown_table(t2, true));
    s.push('\n');
    for (a, b) in [(2, 0), (1, 0), (2, 1)] {
        s.push_str(&markdown_comparison(&compare(&t2[a], &t2[b]), true));
        s.push('\n');
    }
    figure_md(
        &mut s,
        "fig4-rewards",
        "Fig. 4: a success rate, b path ratio during training for the dense, IRL and shaped rewards.",
    );

    // Every configuration that ran (sorted by name); those outside the paper's tables.
    let ran = ran_configurations(runs);
    let known: Vec<(RewardKind, Tracking)> = TABLE1.iter().chain(&TABLE2).copied().collect();
    let others: Vec<Group> = ran
        .iter()
        .filter(|k| !known.contains(k))
        .map(|&k| Group::of(k, runs))
        .collect();
    if !others.is_empty() {
        s.push_str("## Other configurations\n\n");
        s.push_str(&markdown_table(&others, false));
        s.push('\n');
    }

    // Safety: wall forces of every configuration that ran.
    let g: Vec<Group> = ran.iter().map(|&k| Group::of(k, runs)).collect();
    s.push_str("## Safety: wall forces at the best evaluation\n\n");
    s.push_str(&tables::markdown_forces(&g));
    s.push_str(
        "\nTip force: the wall load within the distal `tip_force_length_mm` (10 mm) of a device's tip, \
         the larger of the two devices, at the end of each step (a sum over nodes, so independent of the node \
         spacing); whole-wall force: the load along both devices. For scale: 0.15 N mean tip force and a 1.5 N \
         vessel-rupture figure are reported by the paper's 2026 follow-up (TD-MPC2 vs SAC).\n\n",
    );

    if !ends.is_empty() {
        s.push_str("## Where the failed episodes end\n\n");
        s.push_str(
            "At each run's best evaluation (the episodes of the tables above), pooled over a \
             configuration's seeds: the vessel branch holding the final guidewire tip of every \
             failed episode, per side, from the runs' tip trajectories. The paper reports that \
             its IRL agent's failures end in the left vertebral artery.\n\n\
             | Configuration | Runs | Episodes | Failed | Final guidewire branch of the failed episodes |\n\
             |---|---|---|---|---|\n",
        );
        for (label, n, t) in ends {
            let episodes: usize = t.episodes.values().sum();
            let _ = writeln!(
                s,
                "| {label} | {n} | {episodes} | {} | {} |",
                t.failures(),
                t.lines().join("; ")
            );
        }
        s.push('\n');
    }

    let sets: Vec<&Run> = runs
        .iter()
        .filter(|r| r.anatomy_sets.is_some() || r.anatomies().len() > 1)
        .collect();
    if !sets.is_empty() {
        s.push_str("## Held-out anatomies\n\n");
        s.push_str(
            "Runs trained or evaluated over a set of anatomies (`[anatomies]`, issue 18), at \
             their best evaluation: success rate, procedure time and path ratio per arch type \
             (generated anatomies; others by name) and per anatomy. The best evaluation is \
             chosen on these same episodes, as the paper chooses it on its held-out targets.\n\n",
        );
        for r in sets {
            let spec = |v: &[String]| {
                if v.is_empty() {
                    "the training anatomies' held-out targets".to_string()
                } else {
                    format!("`{}`", v.join(","))
                }
            };
            let _ = writeln!(
                s,
                "### {} (best evaluation at {} steps)\n",
                r.name,
                r.best_eval().step
            );
            if let Some(a) = &r.anatomy_sets {
                let _ = writeln!(
                    s,
                    "Training set `{}`; evaluated on {}.\n",
                    a.train.join(","),
                    spec(&a.heldout)
                );
            }
            s.push_str(&tables::markdown_anatomies(r));
            s.push('\n');
        }
    }

    let re: Vec<&Run> = runs.iter().filter(|r| r.reeval.is_some()).collect();
    if !re.is_empty() {
        s.push_str("## Best policies re-evaluated (`mtnav pipeline`)\n\n");
        s.push_str(
            "| Run | Episodes | Success rate (%) | Procedure time (s) | Path ratio (%) |\n|---|---|---|---|---|\n",
        );
        for r in re {
            let eps = r.reeval.as_deref().unwrap_or_default();
            let n = eps.len().max(1) as f64;
            let succ: Vec<f64> = eps
                .iter()
                .filter(|e| e.success)
                .map(|e| e.procedure_time_s)
                .collect();
            let pt = if succ.is_empty() {
                "–".into()
            } else {
                format!("{:.1}", succ.iter().sum::<f64>() / succ.len() as f64)
            };
            let _ = writeln!(
                s,
                "| {} | {} | {:.1} | {pt} | {:.1} |",
                r.name,
                eps.len(),
                100.0 * succ.len() as f64 / n,
                eps.iter().map(|e| e.path_ratio_pct).sum::<f64>() / n
            );
        }
        s.push('\n');
    }

    s.push_str("## Runs\n\n");
    s.push_str(
        "Best at / Success rate / Procedure time / Path ratio: the paper's selection, the best \
         held-out evaluation (chosen on the targets it is reported on, so biased upward). \
         Selected on validation: the evaluation with the best success on the validation \
         targets (training targets, `validation_targets` of the config), and its held-out \
         success rate (%), the honest figure.\n\n\
         | Run | Reward | Tracking | Seed | Expert replay | Trained / total steps | Evaluations | Best at | Success rate (%) | Procedure time (s) | Path ratio (%) | Selected on validation at (validation %) | Its held-out success rate (%) | Wall time (h) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in runs {
        let b = r.best_eval();
        let (sel_at, sel_success) = match r.selected_eval() {
            Some(e) => (
                format!("{} ({:.1})", e.step, e.val_success_rate_pct.unwrap_or(0.0)),
                format!("{:.1}", e.success_rate_pct),
            ),
            None => ("– (no validation)".to_string(), "–".to_string()),
        };
        let trained = r.trained_steps.map_or("?".into(), |t| t.to_string());
        let state = if r.trained_steps.is_some_and(|t| t >= r.total_steps) {
            ""
        } else {
            " (unfinished)"
        };
        // Learning from the scripted expert is not in the paper: say so per run.
        let expert = if !r.expert_active {
            "– (paper's SAC)".to_string()
        } else {
            format!("{} episodes, BC {}", r.expert_episodes, r.bc_weight)
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {expert} | {trained} / {}{state} | {} | {} | {:.1} | {} | {:.1} | {sel_at} | {sel_success} | {} |",
            r.name,
            r.reward,
            r.tracking,
            r.seed,
            r.total_steps,
            r.evals.len(),
            b.step,
            b.success_rate_pct,
            b.procedure_time_s.map_or("–".into(), |p| format!("{p:.1}")),
            b.path_ratio_pct,
            r.wall_s
                .map_or("?".into(), |w| format!("{:.2}", w / 3600.0)),
        );
    }
    s.push('\n');
    if !skipped.is_empty() {
        s.push_str("## Skipped (incomplete or unreadable)\n\n");
        for k in skipped {
            let _ = writeln!(s, "- `{}`: {}", k.dir.display(), k.reason);
        }
        s.push('\n');
    }
    if !notes.is_empty() {
        s.push_str("## Notes\n\n");
        for n in notes {
            let _ = writeln!(s, "- {n}");
        }
        s.push('\n');
    }
    s
}

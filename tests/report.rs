//! `mtnav::report`: the paired t-test and the CI against known values, the t distribution
//! against tabulated quantiles, a report over the fixture run directories (both tables and
//! every figure file), an incomplete run skipped with a note, and a bad CSV as a one-line
//! error naming the file.
//!
//! The fixture (`tests/fixtures/report-runs/`) is the output of real tiny training runs
//! (`mtnav::train::train_run`, LSTM 8 + [16, 16], 300 exploration steps, evaluations every
//! 150 steps over 4 held-out targets, 60-step episodes), without the weight files. Regenerate
//! it with `cargo test --release --test report -- --ignored regenerate_fixture`.

use std::path::Path;

use mtnav::report::stats::{format_p, inc_beta, mean_ci, paired_t_test, t_quantile};
use mtnav::report::{self, ReportError, ReportOptions, load_run};

mod common;
use common::TestDir;

const FIXTURE: &str = "tests/fixtures/report-runs";

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

fn options(runs: &Path, out: &Path) -> ReportOptions {
    ReportOptions {
        runs_dir: runs.to_path_buf(),
        out_dir: out.to_path_buf(),
        env_config: "configs/env.toml".into(),
        format: "png".into(),
        target: "lica:test:0".parse().unwrap(),
        quick: false,
    }
}

#[test]
fn the_validation_selection_ignores_the_held_out_success() {
    use mtnav::report::runs::{EvalPoint, best_index, selected_index};
    let e = |step, held: f64, val: Option<f64>, val_t: Option<f64>| EvalPoint {
        val_mean_return: val.map(|_| 1.0),
        step,
        episodes: 20,
        success_rate_pct: held,
        procedure_time_s: Some(20.0),
        path_ratio_pct: 90.0,
        val_success_rate_pct: val,
        val_procedure_time_s: val_t,
    };
    let evals = [
        e(1, 50.0, Some(60.0), Some(30.0)),
        e(2, 95.0, Some(70.0), Some(25.0)), // the paper's pick (best held-out)
        e(3, 80.0, Some(90.0), Some(28.0)),
        e(4, 85.0, Some(90.0), Some(24.0)), // validation tie, faster: the honest pick
        e(5, 90.0, Some(90.0), Some(24.0)), // full tie: the earlier one stays
    ];
    assert_eq!(best_index(&evals), 1);
    assert_eq!(selected_index(&evals), Some(3));
    let old = [e(1, 50.0, None, None), e(2, 60.0, None, None)];
    assert_eq!(
        selected_index(&old),
        None,
        "no validation columns, no selection"
    );
    // No validation success at all: the higher validation return decides.
    let mut early = [
        e(1, 0.0, Some(0.0), None),
        e(2, 5.0, Some(0.0), None),
        e(3, 0.0, Some(0.0), None),
    ];
    early[1].val_mean_return = Some(-2.0);
    early[2].val_mean_return = Some(3.0);
    assert_eq!(selected_index(&early), Some(2));
}

#[test]
fn paired_t_test_matches_known_values() {
    let a = [0.62, 0.70, 0.55, 0.81, 0.66, 0.74, 0.59, 0.68];
    let b = [0.71, 0.78, 0.60, 0.85, 0.75, 0.80, 0.58, 0.77];
    let t = paired_t_test(&a, &b).unwrap();
    // scipy.stats.ttest_rel(a, b): t = -4.9752 (mean of a - b is negative), p = 0.00161.
    assert!((t.t + 4.9752).abs() < 1e-4, "t = {}", t.t);
    assert_eq!(t.df, 7.0);
    assert_eq!(t.n, 8);
    assert!((t.p - 0.00161).abs() < 5e-6, "p = {}", t.p);
    let r = paired_t_test(&b, &a).unwrap();
    assert!((r.t - 4.9752).abs() < 1e-4 && (r.p - t.p).abs() < 1e-12);
    assert_eq!(format_p(t.p), "p = 0.0016");
    assert_eq!(format_p(0.741), "p = 0.741");
    assert_eq!(format_p(0.00001), "p < 0.0001");
    // Nothing to test: one pair, or no difference at all.
    assert!(paired_t_test(&[1.0], &[2.0]).is_none());
    assert!(paired_t_test(&[1.0, 2.0], &[1.0, 2.0]).is_none());
    // A constant non-zero difference: t = ±∞, p = 0.
    let c = paired_t_test(&[2.0, 3.0, 4.0], &[1.0, 2.0, 3.0]).unwrap();
    assert!(c.t.is_infinite() && c.t > 0.0 && c.p == 0.0);
}

#[test]
fn t_distribution_and_ci_match_hand_values() {
    // Tabulated two-sided 95 % quantiles t_{0.975, df}.
    for (df, q) in [
        (1.0, 12.706_205),
        (2.0, 4.302_653),
        (4.0, 2.776_445),
        (7.0, 2.364_624),
        (30.0, 2.042_272),
    ] {
        let t = t_quantile(0.975, df);
        assert!((t - q).abs() < 1e-5, "df {df}: {t} vs {q}");
    }
    // I_x(a, b) closed forms: I_x(1, b) = 1 − (1 − x)^b, I_x(a, 1) = x^a, I_0.5(a, a) = 0.5.
    assert!((inc_beta(1.0, 3.0, 0.2) - (1.0 - 0.8f64.powi(3))).abs() < 1e-12);
    assert!((inc_beta(2.5, 1.0, 0.3) - 0.3f64.powf(2.5)).abs() < 1e-12);
    assert!((inc_beta(7.0, 7.0, 0.5) - 0.5).abs() < 1e-12);
    // By hand: [1, 2, 3, 4, 5]: mean 3, s = sqrt(2.5), half-width = 2.776445 * s / sqrt(5).
    let c = mean_ci(&[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
    assert_eq!(c.mean, 3.0);
    assert_eq!(c.n, 5);
    let h = c.half_width.unwrap();
    assert!((h - 1.963_243).abs() < 1e-5, "half-width {h}");
    let one = mean_ci(&[42.0]).unwrap();
    assert_eq!((one.mean, one.half_width), (42.0, None));
    assert!(mean_ci(&[]).is_none());
}

#[test]
fn report_over_the_fixture_writes_both_tables_and_all_figures() {
    let out = TestDir::new("full");
    let r = report::write(&options(Path::new(FIXTURE), &out)).unwrap();
    assert!(r.skipped.is_empty(), "skipped: {:?}", r.skipped);
    assert!(r.notes.is_empty(), "notes: {:?}", r.notes);
    assert_eq!(r.runs, 5);
    for f in [
        "report.md",
        "fig2-tracking.png",
        "fig4-rewards.png",
        "fig3a-demonstrator.png",
        "fig3b-single.png",
        "fig3c-dual.png",
        "fig3d-irl.png",
    ] {
        let p = out.join(f);
        let len = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        assert!(len > 1000, "{f}: {len} bytes");
    }
    assert_eq!(r.figures.len(), 6);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for s in [
        "## Table 1: device tracking (dense reward)",
        "## Table 2: reward functions (dual tracking)",
        "| Single-tracking (paper) | | 95 | 22.5 | 98.7 | 4.26 × 10⁶ |",
        "| Dual-tracking (paper) | | 96 | 24.9 | 98.9 | 4.75 × 10⁶ |",
        "| IRL (paper) | | 48 | 59.2 | 67.3 | 7.60 × 10⁵ |",
        "| Reward Shaping (paper) | | 100 | 22.6 | 100 | 5.51 × 10⁶ |",
        "paper: p = 0.741",
        "paper: p = 0.047",
        "paper: p = 0.045",
        "paper: p = 0.0001",
        "![Fig. 2",
        "fig3d-irl.png",
        "Single-tracking vs Dual-tracking",
        "Reward Shaping vs Dense",
    ] {
        assert!(md.contains(s), "report.md lacks `{s}`:\n{md}");
    }
    // Two dense-dual seeds: mean ± CI in that row.
    let dual = md
        .lines()
        .find(|l| l.starts_with("| Dual-tracking (ours) | 2 (0, 1) |"))
        .unwrap_or_else(|| panic!("no two-seed dual row:\n{md}"));
    assert!(dual.contains(" ± "), "{dual}");
    assert!(!md.contains("QUICK RUN"));
    // The fixture's values are what the table shows (single-tracking, one seed).
    let single = load_run(&Path::new(FIXTURE).join("dense-single-seed0")).unwrap();
    let b = single.best_eval();
    let row = format!(
        "| Single-tracking (ours) | 1 (0) | {:.1} |",
        b.success_rate_pct
    );
    assert!(md.contains(&row), "{row}\n{md}");
    // SVG works too.
    let out_svg = TestDir::new("svg");
    let mut o = options(Path::new(FIXTURE), &out_svg);
    o.format = "svg".into();
    o.quick = true;
    report::write(&o).unwrap();
    assert!(out_svg.join("fig2-tracking.svg").is_file());
    assert!(out_svg.join("fig3c-dual.svg").is_file());
    let md = std::fs::read_to_string(out_svg.join("report.md")).unwrap();
    assert!(md.contains("QUICK RUN — not results"));
}

#[test]
fn incomplete_and_bad_runs_are_skipped_with_a_note() {
    let dir = TestDir::new("incomplete");
    let runs = dir.join("runs");
    copy_dir(Path::new(FIXTURE), &runs);
    // A run that has not evaluated yet (killed before its first evaluation).
    std::fs::remove_file(runs.join("dense-single-seed0/eval.csv")).unwrap();
    // A run whose eval.csv is corrupt.
    let bad = runs.join("shaped-dual-seed0/eval.csv");
    let text = std::fs::read_to_string(&bad).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[1] = lines[1].replacen(',', ",x", 2);
    std::fs::write(&bad, lines.join("\n") + "\n").unwrap();
    // A run with a config that names an unknown reward.
    let cfg = runs.join("irl-dual-seed0/config.toml");
    let t = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, t.replace("reward = \"irl\"", "reward = \"magic\"")).unwrap();
    // A directory that is not a run at all is ignored.
    std::fs::create_dir_all(runs.join("notes")).unwrap();

    let out = dir.join("report");
    let r = report::write(&options(&runs, &out)).unwrap();
    assert_eq!(r.runs, 2, "the two dense-dual seeds remain");
    assert_eq!(r.skipped.len(), 3, "{:?}", r.skipped);
    let reason = |name: &str| {
        r.skipped
            .iter()
            .find(|s| s.dir.ends_with(name))
            .map(|s| s.reason.clone())
            .unwrap_or_else(|| panic!("{name} not skipped"))
    };
    let no_eval = reason("dense-single-seed0");
    assert!(
        no_eval.contains("eval.csv") && no_eval.contains("no evaluation yet"),
        "{no_eval}"
    );
    let corrupt = reason("shaped-dual-seed0");
    assert!(corrupt.contains("eval.csv: line 2"), "{corrupt}");
    let cfg_err = reason("irl-dual-seed0");
    assert!(
        cfg_err.contains("config.toml") && cfg_err.contains("magic"),
        "{cfg_err}"
    );
    for s in &r.skipped {
        assert!(!s.reason.contains('\n'), "one line: {}", s.reason);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Skipped (incomplete or unreadable)"));
    assert!(md.contains("dense-single-seed0"));
    assert!(md.contains("| Single-tracking (ours) | 0 | no run |"));
    // Figures of missing configurations are notes, not failures.
    assert!(
        r.notes.iter().any(|n| n.contains("Fig. 3b")),
        "{:?}",
        r.notes
    );
}

#[test]
fn bad_csv_is_a_one_line_error_naming_the_file() {
    let dir = TestDir::new("badcsv");
    let run = dir.join("run");
    copy_dir(&Path::new(FIXTURE).join("dense-dual-seed0"), &run);
    let p = run.join("eval_targets.csv");
    std::fs::write(&p, "step,episode,target\n1,2\n").unwrap();
    let e = load_run(&run).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, ReportError::Csv { .. }), "{e:?}");
    assert!(
        msg.contains("eval_targets.csv") && msg.contains("line 1"),
        "{msg}"
    );
    assert!(!msg.contains('\n'));
    std::fs::write(&p, "").unwrap();
    let msg = load_run(&run).unwrap_err().to_string();
    assert!(
        msg.contains("eval_targets.csv") && msg.contains("empty"),
        "{msg}"
    );
    // A row with the wrong number of fields, and a value that is no number.
    let good =
        std::fs::read_to_string(Path::new(FIXTURE).join("dense-dual-seed0/eval_targets.csv"))
            .unwrap();
    std::fs::write(&p, good.clone() + "1,2,3\n").unwrap();
    let msg = load_run(&run).unwrap_err().to_string();
    assert!(
        msg.contains("eval_targets.csv: line") && msg.contains("fields"),
        "{msg}"
    );
    // A last row cut off by a kill (no newline) is ignored.
    std::fs::write(&p, good + "150,3,lica:te").unwrap();
    load_run(&run).unwrap();
    // A missing runs directory is an error naming it.
    let msg = report::write(&options(&dir.join("nope"), &dir.join("out")))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("nope") && msg.contains("cannot list"), "{msg}");
}

/// Regenerates tests/fixtures/report-runs from real tiny training runs (ignored by default).
#[test]
#[ignore]
fn regenerate_fixture() {
    use mtnav::env::Tracking;
    use mtnav::train::{RewardKind, TrainConfig, train_run};
    let configs = std::fs::canonicalize("configs").unwrap();
    let work = TestDir::new("fixture");
    let env_toml = format!(
        "anatomy = \"{0}/anatomy/kcl-mt.toml\"\nguidewire = \"{0}/devices/guidewire.toml\"\n\
         catheter = \"{0}/devices/catheter.toml\"\nsim = \"{0}/sim.toml\"\nmax_steps = 60\n",
        configs.display()
    );
    std::fs::write(work.join("env.toml"), env_toml).unwrap();
    let models = std::fs::canonicalize("models").unwrap();
    let train_toml = format!(
        "env = \"env.toml\"\nirl_models = \"{}\"\nworkers = 0\ncheckpoint_every = 150\n\
         [sac]\ntotal_steps = 300\nheatup_steps = 100\neval_every = 150\neval_episodes = 4\n\
         embedder = \"lstm\"\nembedder_size = 8\nhidden = [16, 16]\nbatch_size = 8\nseq_len = 4\n\
         burn_in = 2\nbuffer_size = 10000\n",
        models.display()
    );
    let p = work.join("train.toml");
    std::fs::write(&p, train_toml).unwrap();
    let base = TrainConfig::load(&p).unwrap();
    let dest = Path::new(FIXTURE);
    let _ = std::fs::remove_dir_all(dest);
    for (reward, tracking, seed) in [
        (RewardKind::Dense, Tracking::Single, 0),
        (RewardKind::Dense, Tracking::Dual, 0),
        (RewardKind::Dense, Tracking::Dual, 1),
        (RewardKind::Irl, Tracking::Dual, 0),
        (RewardKind::Shaped, Tracking::Dual, 0),
    ] {
        let mut cfg = base.clone();
        cfg.reward = reward;
        cfg.tracking = tracking;
        cfg.sac.seed = seed;
        let name = format!("{reward}-{tracking}-seed{seed}");
        let run = work.join(&name);
        train_run(&cfg, &run, false, &mut |_| {}).unwrap();
        // Keep the small files the report reads; drop the weights.
        let to = dest.join(&name);
        std::fs::create_dir_all(to.join("trajectories")).unwrap();
        for f in [
            "config.toml",
            "env.toml",
            "train.csv",
            "eval.csv",
            "eval_targets.csv",
            "checkpoint.json",
            "best_eval.json",
        ] {
            std::fs::copy(run.join(f), to.join(f)).unwrap();
        }
        for e in std::fs::read_dir(run.join("trajectories"))
            .unwrap()
            .flatten()
        {
            std::fs::copy(e.path(), to.join("trajectories").join(e.file_name())).unwrap();
        }
    }
}

#[test]
fn the_safety_table_gives_tip_and_wall_forces_per_configuration() {
    // The fixture predates the force columns: its runs say "not recorded". One copied run gets
    // the columns (as `mtnav train` now writes them) with known values per episode.
    let runs = TestDir::new("forces-runs");
    copy_dir(Path::new(FIXTURE), &runs);
    let p = runs.join("shaped-dual-seed0/eval_targets.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            out.push_str(&format!(
                "{line},tip_force_mean_n,tip_force_max_n,wall_force_max_n\n"
            ));
        } else {
            // Episode k: mean 0.01·k, max 0.1·k, wall 0.2·k (N).
            let k: f64 = line.split(',').nth(1).unwrap().parse().unwrap();
            out.push_str(&format!("{line},{},{},{}\n", 0.01 * k, 0.1 * k, 0.2 * k));
        }
    }
    std::fs::write(&p, out).unwrap();
    let run = load_run(&runs.join("shaped-dual-seed0")).unwrap();
    let ks: Vec<f64> = (0..run.best_episodes.len()).map(|k| k as f64).collect();
    let n = ks.len() as f64;
    let last = ks.last().copied().unwrap();
    let dir = TestDir::new("forces-out");
    report::write(&options(&runs, &dir)).unwrap();
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        md.contains("## Safety: wall forces at the best evaluation"),
        "{md}"
    );
    let row = format!(
        "| shaped, dual tracking | {} | {:.3} | {:.3} | {:.3} |",
        ks.len(),
        0.01 * ks.iter().sum::<f64>() / n,
        0.1 * last,
        0.2 * last
    );
    assert!(md.contains(&row), "no `{row}` in\n{md}");
    assert!(
        md.contains("| dense, single tracking | 4 | not recorded | | |"),
        "{md}"
    );
}

#[test]
fn a_run_kept_without_its_checkpoint_takes_its_progress_from_train_csv() {
    // The small files of a finished run (as committed under docs/) have no checkpoint.json:
    // the trained steps and wall time are those of train.csv's last row, not "unknown".
    let runs = TestDir::new("no-checkpoint");
    copy_dir(Path::new(FIXTURE), &runs);
    let run = runs.join("dense-dual-seed0");
    let with = load_run(&run).unwrap();
    std::fs::remove_file(run.join("checkpoint.json")).unwrap();
    let without = load_run(&run).unwrap();
    let text = std::fs::read_to_string(run.join("train.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let last: Vec<&str> = text.lines().last().unwrap().split(',').collect();
    let col = |name: &str| last[header.iter().position(|h| *h == name).unwrap()];
    assert_eq!(without.trained_steps, Some(col("step").parse().unwrap()));
    assert_eq!(without.wall_s, Some(col("wall_s").parse().unwrap()));
    assert!(with.trained_steps.is_some());
    // Neither file: unknown, as before.
    std::fs::remove_file(run.join("train.csv")).unwrap();
    assert_eq!(load_run(&run).unwrap().trained_steps, None);
}

/// "Where the failed episodes end": per configuration the failed episodes of the best
/// evaluation counted by the branch of the final guidewire tip. Over the fixture the counts
/// agree with `eval_targets.csv` (another file written by the same evaluation); a run whose
/// failed episode ends on a known centreline point is named by that branch.
#[test]
fn the_failed_episodes_are_counted_by_the_branch_where_the_guidewire_ended() {
    use mtnav::report::endpoints::{self, BranchNamer, FailureEnds};
    let out = TestDir::new("ends");
    report::write(&options(Path::new(FIXTURE), &out)).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Where the failed episodes end"), "{md}");
    let single = load_run(&Path::new(FIXTURE).join("dense-single-seed0")).unwrap();
    let failed = single.best_episodes.iter().filter(|e| !e.success).count();
    let row = md
        .lines()
        .find(|l| l.starts_with("| dense, single tracking | 1 |"))
        .unwrap_or_else(|| panic!("no single-tracking row:\n{md}"));
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert_eq!(cells[3], single.best_episodes.len().to_string(), "{row}");
    assert_eq!(cells[4], failed.to_string(), "{row}");

    // One failed episode ending on the 30th point of the anatomy's 4th branch.
    let anatomy = mtnav::anatomy::Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    let b = &anatomy.branches[3];
    let p = b.points[b.points.len().min(30) - 1];
    let dir = TestDir::new("ends-known");
    let file = dir.join("eval-000000100.csv");
    let start = anatomy.branches[0].points[0];
    let row = |ep: u32, t: &str, ok: u8, s: f64, x: &mtnav::anatomy::Vec3| {
        format!(
            "{ep},{t},{ok},{s},{},{},{},{},{},{},0,0,0,0\n",
            x.x, x.y, x.z, start.x, start.y, start.z
        )
    };
    let text = format!(
        "episode,target,success,t_s,gw_x,gw_y,gw_z,cath_x,cath_y,cath_z,gw_xp,gw_zp,cath_xp,cath_zp\n{}{}{}",
        row(0, "lica:test:0", 0, 0.0, &start),
        row(0, "lica:test:0", 0, 0.1, &p),
        row(1, "rica:test:0", 1, 0.0, &start),
    );
    std::fs::write(&file, text).unwrap();
    let ends = endpoints::read(&file).unwrap();
    assert_eq!(ends.len(), 2);
    let mut namer = BranchNamer::new(&anatomy);
    let mut tally = FailureEnds::default();
    for e in &ends {
        let (gw, _) = namer.name(&dir, e).unwrap();
        tally.add(e, &gw);
    }
    assert_eq!(
        tally.lines(),
        vec![
            format!("lica: 1 of 1 failed — {} 1", b.name),
            "rica: 0 of 1 failed".to_string()
        ]
    );
}

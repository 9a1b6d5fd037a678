//! Anatomy sets in training and evaluation (issue 18, part 3): bad specs are one-line errors
//! before any work; the per-episode anatomy draw is uniform and independent of the target
//! draw; a short run over generated training anatomies evaluates per held-out anatomy in the
//! documented order, is reproducible with `workers = 0`, resumes on the same anatomy files,
//! and the report gives per-arch-type and per-anatomy tables; CSVs of older runs get the
//! anatomy column on resume. Runs are tiny (60-step episodes, a few hundred steps).

mod common;
use common::TestDir;

use std::path::{Path, PathBuf};

use mtnav::anatomy::{Anatomy, Split};
use mtnav::env::draw_target;
use mtnav::train::anatomies::{AnatomiesConfig, draw_anatomy, parse_item};
use mtnav::train::rundir;
use mtnav::train::{Event, TrainConfig, TrainError, train_run};

/// A 60-step env config (absolute paths) and a tiny training config with `extra` appended.
fn tiny_config(dir: &Path, total: u64, extra: &str) -> PathBuf {
    common::write_short_env(dir);
    let train_toml = format!(
        "env = \"env.toml\"\nworkers = 0\ncheckpoint_every = 150\ntracking = \"dual\"\n{extra}\n\
         [sac]\ntotal_steps = {total}\nheatup_steps = 100\neval_every = 200\neval_episodes = 4\n\
         embedder = \"lstm\"\nembedder_size = 8\nhidden = [16, 16]\nbatch_size = 8\nseq_len = 4\n\
         burn_in = 2\nbuffer_size = 10000\n"
    );
    let p = dir.join("train.toml");
    std::fs::write(&p, train_toml).unwrap();
    p
}

/// Rows of a CSV as maps column → value.
fn rows(p: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

fn set(train: &[&str], heldout: &[&str]) -> AnatomiesConfig {
    AnatomiesConfig {
        train: train.iter().map(|s| s.to_string()).collect(),
        heldout: heldout.iter().map(|s| s.to_string()).collect(),
    }
}

#[test]
fn bad_specs_are_one_line_errors_naming_the_field() {
    for (item, want) in [
        ("IV:0", "unknown arch type `IV`"),
        ("I+II:7-3", "empty seed range 7-3"),
        ("I:x", "seed `x` is not a non-negative integer"),
        ("kcl-mt", "expected `env`, an anatomy TOML"),
    ] {
        let e = parse_item(item).unwrap_err();
        assert!(e.contains(want) && !e.contains('\n'), "{item}: {e}");
    }
    assert_eq!(
        parse_item("all:3").unwrap(),
        parse_item("I+II+III+bovine:3").unwrap()
    );
    let cases = [
        (set(&[], &[]), "field `anatomies.train`: empty anatomy set"),
        (set(&["I:0", "I:0-1"], &[]), "gen-I-s0 is listed twice"),
        (
            set(&["env", "I+II:0-9"], &["II:5"]),
            "field `anatomies.heldout`: gen-II-s5 is also in `anatomies.train`",
        ),
        (
            set(&["env"], &["env"]),
            "`env` is also in `anatomies.train`",
        ),
    ];
    for (cfg, want) in cases {
        let e = cfg.check().unwrap_err();
        assert!(e.contains(want), "{cfg:?}: {e}");
    }
    // The same seed number with another arch type is another patient: a note, not an error.
    let notes = set(&["I:0-4"], &["bovine:3-9"]).check().unwrap();
    assert!(
        notes.len() == 1 && notes[0].contains("seed(s) 3, 4"),
        "{notes:?}"
    );
    assert!(set(&["I:0-4"], &["bovine:5-9"]).check().unwrap().is_empty());

    // Through the config file: the error names the file and the field.
    let dir = TestDir::new("badspec");
    let p = tiny_config(&dir, 400, "[anatomies]\ntrain = [\"env\", \"I+IV:0\"]\n");
    let e = TrainConfig::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("train.toml") && e.contains("anatomies.train") && e.contains("`IV`"),
        "{e}"
    );
    // Through the CLI flag: one line on stderr, exit 1, no run directory.
    let p = tiny_config(&dir, 400, "");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args(["train", "--config"])
        .arg(&p)
        .args(["--anatomies", "env,I:0-3", "--heldout", "III:9,I:2"])
        .arg("--run-dir")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("gen-I-s2 is also in `anatomies.train`") && err.trim().lines().count() == 1,
        "{err}"
    );
    assert!(!dir.join("run").exists());
}

#[test]
fn the_anatomy_draw_is_uniform_and_independent_of_the_target_draw() {
    let kcl = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    let n_seeds = 60_000u64;
    for n in [2usize, 3, 7] {
        let mut joint = vec![[0u64; 2]; n];
        for seed in 0..n_seeds {
            let a = draw_anatomy(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15), n);
            let side =
                draw_target(&kcl, Split::Train, seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)).unwrap();
            joint[a][usize::from(side.region == "rica")] += 1;
        }
        // Every (anatomy, side) cell within 5 standard deviations of N / (2n).
        let p = 1.0 / (2 * n) as f64;
        let (mean, sd) = (n_seeds as f64 * p, (n_seeds as f64 * p * (1.0 - p)).sqrt());
        for (a, cells) in joint.iter().enumerate() {
            for (s, &c) in cells.iter().enumerate() {
                assert!(
                    (c as f64 - mean).abs() < 5.0 * sd,
                    "n = {n}: anatomy {a} side {s}: {c} draws, expected {mean:.0} ± {sd:.0}"
                );
            }
        }
    }
    assert_eq!(draw_anatomy(12345, 1), 0);
}

fn anatomy_files(run: &Path) -> Vec<(PathBuf, std::time::SystemTime, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(run.join("anatomies")).unwrap().flatten() {
        for f in std::fs::read_dir(e.path()).unwrap().flatten() {
            let p = f.path();
            if p.extension().is_some_and(|x| x == "toml") {
                let m = std::fs::metadata(&p).unwrap().modified().unwrap();
                out.push((p.clone(), m, std::fs::read_to_string(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn a_run_over_anatomy_sets_draws_evaluates_per_anatomy_resumes_and_reports() {
    let dir = TestDir::new("run");
    let extra = "[anatomies]\ntrain = [\"env\", \"I+bovine:0\"]\nheldout = [\"II+III:100\"]\n\
                 [expert]\nepisodes = 4\n";
    let p = tiny_config(&dir, 600, extra);
    let cfg = TrainConfig::load(&p).unwrap();
    let run = dir.join("run");
    let mut notes = Vec::new();
    let rep = train_run(&cfg, &run, false, &mut |e| {
        if let Event::Note(n) = e {
            notes.push(n.clone())
        }
    })
    .unwrap();
    assert!(
        notes.iter().any(
            |n| n.contains("training on 3 anatomies (kcl-mt + 1 × I + 1 × bovine)")
                && n.contains("held-out 2 anatomies (1 × II + 1 × III)")
        ),
        "{notes:?}"
    );
    let mut ids: Vec<String> = std::fs::read_dir(run.join("anatomies"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    ids.sort();
    assert_eq!(
        ids,
        ["gen-I-s0", "gen-II-s100", "gen-III-s100", "gen-bovine-s0"]
    );

    // Training episodes: only training anatomies, all three drawn (deterministic at seed 0).
    let train = rows(&run.join("train.csv"));
    let drawn: std::collections::BTreeSet<&str> =
        train.iter().map(|r| r["anatomy"].as_str()).collect();
    assert_eq!(
        drawn.into_iter().collect::<Vec<_>>(),
        ["gen-I-s0", "gen-bovine-s0", "kcl-mt"],
        "{} episodes",
        train.len()
    );
    // Evaluation: anatomies in turn, each one's held-out targets alternating sides.
    let ev = rows(&run.join("eval_targets.csv"));
    let first: Vec<(&str, &str)> = ev[..4]
        .iter()
        .map(|r| (r["anatomy"].as_str(), r["target"].as_str()))
        .collect();
    assert_eq!(
        first,
        [
            ("gen-II-s100", "lica:test:0"),
            ("gen-III-s100", "rica:test:0"),
            ("gen-II-s100", "rica:test:0"),
            ("gen-III-s100", "lica:test:1"),
        ]
    );
    assert_eq!(ev.len() % 4, 0);
    let traj = rows(&run.join("best_trajectories.csv"));
    assert!(traj.iter().any(|r| r["anatomy"] == "gen-III-s100"));
    assert!(traj.iter().all(|r| r["anatomy"].starts_with("gen-II")));

    // workers = 0: the same run again gives the same episodes, anatomy for anatomy.
    let run_b = dir.join("run-b");
    train_run(&cfg, &run_b, false, &mut |_| {}).unwrap();
    let key = |rs: &[std::collections::HashMap<String, String>]| -> Vec<String> {
        rs.iter()
            .map(|r| {
                format!(
                    "{} {} {} {}",
                    r["step"], r["anatomy"], r["target"], r["return"]
                )
            })
            .collect()
    };
    assert_eq!(key(&rows(&run_b.join("train.csv"))), key(&train));

    // Resume: the generated files are reused, not rewritten; the sets stay the same.
    let before = anatomy_files(&run);
    let mut resumed = TrainConfig::load(&run.join("config.toml")).unwrap();
    assert_eq!(
        resumed.anatomies, cfg.anatomies,
        "config.toml holds the sets"
    );
    resumed.sac.total_steps = 900;
    let rep2 = train_run(&resumed, &run, true, &mut |_| {}).unwrap();
    assert_eq!(rep2.resumed_from, Some(rep.steps));
    assert_eq!(
        anatomy_files(&run),
        before,
        "anatomy files untouched by the resume"
    );
    let train2 = rows(&run.join("train.csv"));
    assert!(train2.len() > train.len());
    assert_eq!(key(&train2[..train.len()]), key(&train));
    assert!(
        train2
            .iter()
            .all(|r| ["kcl-mt", "gen-I-s0", "gen-bovine-s0"].contains(&r["anatomy"].as_str()))
    );
    let ev2 = rows(&run.join("eval_targets.csv"));
    assert!(ev2.len() > ev.len());
    assert!(ev2.iter().all(|r| r["anatomy"].starts_with("gen-II")));

    // The report: per arch type and per anatomy at the best evaluation.
    let out = dir.join("report");
    mtnav::report::write(&mtnav::report::ReportOptions {
        runs_dir: run.clone(),
        out_dir: out.clone(),
        env_config: dir.join("env.toml"),
        format: "svg".into(),
        target: "lica:test:0".parse().unwrap(),
        quick: false,
    })
    .unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let section = md
        .split("## Held-out anatomies")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .unwrap_or_else(|| panic!("no Held-out anatomies section:\n{md}"));
    for want in [
        "Training set `env,I+bovine:0`; evaluated on `II+III:100`.",
        "| II | 1 | 2 |",
        "| III | 1 | 2 |",
        "| gen-II-s100 | II | 2 |",
        "| gen-III-s100 | III | 2 |",
    ] {
        assert!(section.contains(want), "missing `{want}` in:\n{section}");
    }
    // Fig. 3 is drawn on the report's anatomy (kcl-mt): not from episodes in other anatomies.
    assert!(
        md.contains("the best evaluation has no episode to lica:test:0 in kcl-mt")
            && !out.join("fig3c-dual.svg").exists(),
        "{md}"
    );
}

#[test]
fn a_held_out_anatomy_that_is_also_trained_on_is_an_error_before_training() {
    let dir = TestDir::new("overlap");
    let kcl = std::fs::canonicalize("configs/anatomy/kcl-mt.toml").unwrap();
    let extra = format!(
        "[anatomies]\ntrain = [\"env\"]\nheldout = [\"{}\"]\n",
        kcl.display()
    );
    let cfg = TrainConfig::load(&tiny_config(&dir, 400, &extra)).unwrap();
    let run = dir.join("run");
    let e = match train_run(&cfg, &run, false, &mut |_| {}) {
        Err(e @ TrainError::Config { .. }) => e.to_string(),
        other => panic!("expected a config error, got {:?}", other.map(|r| r.steps)),
    };
    assert!(
        e.contains("anatomy `kcl-mt`") && e.contains("also in the training set"),
        "{e}"
    );
    assert!(!run.join("train.csv").exists(), "no training started");
}

#[test]
fn csvs_of_older_runs_get_the_anatomy_column_on_resume() {
    let dir = TestDir::new("migrate");
    let old = |h: &str| {
        let c: Vec<&str> = h.split(',').filter(|c| *c != "anatomy").collect();
        c.join(",")
    };
    let train_old = old(rundir::TRAIN_HEADER);
    let n = train_old.split(',').count();
    // The timing columns (last two) are 7 and 8; the anatomy goes before them.
    let row = |step: u64| format!("{step}{},7,8", ",0".repeat(n - 3));
    std::fs::write(
        dir.join("train.csv"),
        format!("{train_old}\n{}\n{}\n", row(60), row(900)),
    )
    .unwrap();
    let targets_old = old(rundir::EVAL_TARGETS_HEADER);
    std::fs::write(
        dir.join("eval_targets.csv"),
        format!("{targets_old}\n60,0,lica:test:0,0,60,8.000,4.01,-0.28,0.01,0,0,0.01,0.02,0.03\n"),
    )
    .unwrap();
    // eval.csv before the validation columns (issue 16): they are appended, empty.
    let eval_old = rundir::EVAL_HEADER
        .strip_suffix(&format!(",{}", rundir::VALIDATION_COLUMNS))
        .unwrap();
    std::fs::write(
        dir.join("eval.csv"),
        format!("{eval_old}\n1,60,10.0,50,2,50.00,8.000,40.00,-0.2,1.0,1\n"),
    )
    .unwrap();
    rundir::truncate_after(&dir, 100, "kcl-mt").unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.join("eval.csv")).unwrap(),
        format!(
            "{}\n1,60,10.0,50,2,50.00,8.000,40.00,-0.2,1.0,1,,,,,\n",
            rundir::EVAL_HEADER
        )
    );
    let t = std::fs::read_to_string(dir.join("train.csv")).unwrap();
    let want = format!("60{},kcl-mt,7,8", ",0".repeat(n - 3));
    assert_eq!(t, format!("{}\n{want}\n", rundir::TRAIN_HEADER));
    let e = std::fs::read_to_string(dir.join("eval_targets.csv")).unwrap();
    assert!(
        e.starts_with(rundir::EVAL_TARGETS_HEADER) && e.ends_with(",0.02,0.03,kcl-mt\n"),
        "{e}"
    );
    let fields = |l: &str| l.split(',').count();
    assert!(
        e.lines()
            .all(|l| fields(l) == fields(rundir::EVAL_TARGETS_HEADER)),
        "{e}"
    );
    // Now the logs open for appending.
    rundir::Logs::open(&dir).unwrap();
}

#[test]
fn a_threaded_shaped_run_over_a_set_uses_the_irl_networks_as_is_and_says_so() {
    let dir = TestDir::new("threaded");
    let models = std::fs::canonicalize("models").unwrap();
    let extra = format!(
        "reward = \"shaped\"\nirl_models = \"{}\"\n[anatomies]\ntrain = [\"env\", \"bovine:1\"]\n",
        models.display()
    );
    let p = tiny_config(&dir, 300, &extra);
    let text = std::fs::read_to_string(&p)
        .unwrap()
        .replace("workers = 0", "workers = 1");
    std::fs::write(&p, text).unwrap();
    let cfg = TrainConfig::load(&p).unwrap();
    let run = dir.join("run");
    let mut notes = Vec::new();
    train_run(&cfg, &run, false, &mut |e| {
        if let Event::Note(n) = e {
            notes.push(n.clone())
        }
    })
    .unwrap();
    assert!(
        notes
            .iter()
            .any(|n| n.contains("fitted on demonstrations in `kcl-mt`")
                && n.contains("on the 1 other anatomy they are used as-is")),
        "{notes:?}"
    );
    let train = rows(&run.join("train.csv"));
    assert!(!train.is_empty());
    assert!(
        train
            .iter()
            .all(|r| r["worker"] == "0"
                && ["kcl-mt", "gen-bovine-s1"].contains(&r["anatomy"].as_str())),
        "{train:?}"
    );
    // Without `heldout` the evaluation runs on the training anatomies' held-out targets.
    let ev = rows(&run.join("eval_targets.csv"));
    let first: Vec<&str> = ev[..2].iter().map(|r| r["anatomy"].as_str()).collect();
    assert_eq!(first, ["kcl-mt", "gen-bovine-s1"]);
}

/// `mtnav eval --anatomies`: per arch type and per side as well as per anatomy and per type,
/// the groups consistent with each other (a committed campaign policy on one generated
/// anatomy's 20 held-out targets).
#[test]
fn eval_over_a_set_reports_per_arch_type_and_side() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args([
            "eval",
            "--policy",
            "docs/results/campaign/runs/dense-dual-seed0/best.safetensors",
            "--anatomies",
            "I:101",
            "--threads",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let groups = |k: &str| -> Vec<(String, u64, f64)> {
        j[k].as_array()
            .unwrap_or_else(|| panic!("no {k}"))
            .iter()
            .map(|g| {
                (
                    g["name"].as_str().unwrap().to_string(),
                    g["episodes"].as_u64().unwrap(),
                    g["success_rate_pct"].as_f64().unwrap(),
                )
            })
            .collect()
    };
    let sides = groups("per_arch_type_and_side");
    let names: Vec<&str> = sides.iter().map(|g| g.0.as_str()).collect();
    assert_eq!(names, ["I lica", "I rica"]);
    assert!(sides.iter().all(|g| g.1 == 10), "{sides:?}");
    let types = groups("per_arch_type");
    assert_eq!(types.len(), 1);
    assert_eq!(types[0].1, 20);
    let mean = (sides[0].2 + sides[1].2) / 2.0;
    assert!((types[0].2 - mean).abs() < 1e-9, "{types:?} vs {sides:?}");
}

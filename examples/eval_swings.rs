//! How much a training run's held-out success swings between evaluations, and how much of it a
//! 20-episode evaluation's sampling noise explains (issue 16).
//!
//! For each `eval_targets.csv` (one row per evaluation episode: `step`, `target`, `success`;
//! written by `mtnav train`, copies in `docs/training/`): the success series, the mean and
//! largest change between consecutive evaluations (percentage points), the per-target flip
//! rate between consecutive evaluations beside the rate that independent outcomes with the same
//! per-evaluation success rates would give (Σ p·(1 − p′) + p′·(1 − p), averaged over pairs), how
//! many targets are ever / always / never reached, and whether the failures concentrate on some
//! targets (variance of the per-target failure counts over the variance independent outcomes
//! would give, Σ p·(1 − p): ≈ 1 spread at random, ≫ 1 concentrated). `--from STEP` adds the same
//! figures over the evaluations at or after STEP. Then the binomial noise of an N-episode
//! success estimate for a few true rates (exact binomial probabilities).
//!
//! `cargo run --release --example eval_swings -- [--from 200000] docs/training/*eval_targets.csv`

use std::collections::BTreeMap;

/// One evaluation: its exploration step and the outcome (reached or not) per held-out target.
struct Eval {
    step: u64,
    reached: BTreeMap<String, bool>,
    /// Per episode: (reached, control steps, substeps not brought to equilibrium), when the
    /// file has the `unconverged_substeps` column (runs since 2026-12-16).
    unconverged: Vec<(bool, u64, u64)>,
}

fn read_run(path: &str) -> Result<Vec<Eval>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: cannot read: {e}"))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or(format!("{path}: empty file"))?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or(format!("{path}: no column `{name}`"))
    };
    let (c_step, c_target, c_success) = (col("step")?, col("target")?, col("success")?);
    let c_unconverged = col("unconverged_substeps").ok().zip(col("steps").ok());
    let mut evals: Vec<Eval> = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let at = |c: usize| {
            f.get(c)
                .copied()
                .ok_or(format!("{path}:{}: too few columns", i + 2))
        };
        let step: u64 = at(c_step)?
            .parse()
            .map_err(|_| format!("{path}:{}: `step` is not an integer", i + 2))?;
        let reached = match at(c_success)? {
            "1" => true,
            "0" => false,
            other => return Err(format!("{path}:{}: `success` is {other:?}, not 0/1", i + 2)),
        };
        if evals.last().is_none_or(|e| e.step != step) {
            evals.push(Eval {
                step,
                reached: BTreeMap::new(),
                unconverged: Vec::new(),
            });
        }
        let int = |c: usize, name: &str| -> Result<u64, String> {
            at(c)?
                .parse()
                .map_err(|_| format!("{path}:{}: `{name}` is not an integer", i + 2))
        };
        let unconverged = match c_unconverged {
            Some((cu, cs)) => Some((reached, int(cs, "steps")?, int(cu, "unconverged_substeps")?)),
            None => None,
        };
        let target = at(c_target)?.to_string();
        let eval = evals.last_mut().expect("pushed above");
        eval.unconverged.extend(unconverged);
        if eval.reached.insert(target.clone(), reached).is_some() {
            return Err(format!(
                "{path}:{}: target {target} twice in the evaluation at step {step} (expects one episode per target)",
                i + 2
            ));
        }
    }
    if evals.len() < 2 {
        return Err(format!("{path}: fewer than two evaluations"));
    }
    let targets: Vec<&String> = evals[0].reached.keys().collect();
    for e in &evals {
        if e.reached.keys().collect::<Vec<_>>() != targets {
            return Err(format!(
                "{path}: the evaluation at step {} has other targets than the first",
                e.step
            ));
        }
    }
    Ok(evals)
}

fn rate(e: &Eval) -> f64 {
    e.reached.values().filter(|r| **r).count() as f64 / e.reached.len() as f64
}

/// The swing and concentration figures over a run of consecutive evaluations.
fn describe(label: &str, evals: &[Eval]) {
    let n = evals.len();
    let k = evals[0].reached.len();
    let rates: Vec<f64> = evals.iter().map(rate).collect();
    let deltas: Vec<f64> = rates
        .windows(2)
        .map(|w| 100.0 * (w[1] - w[0]).abs())
        .collect();
    let (mut gains, mut losses) = (0usize, 0usize);
    for w in evals.windows(2) {
        for (t, r) in &w[0].reached {
            match (*r, w[1].reached[t]) {
                (false, true) => gains += 1,
                (true, false) => losses += 1,
                _ => {}
            }
        }
    }
    let pairs = (n - 1) as f64;
    let flip = (gains + losses) as f64 / (k as f64 * pairs);
    let flip_indep = rates
        .windows(2)
        .map(|w| w[0] * (1.0 - w[1]) + w[1] * (1.0 - w[0]))
        .sum::<f64>()
        / pairs;
    let mut fails: BTreeMap<&String, usize> = BTreeMap::new();
    for e in evals {
        for (t, r) in &e.reached {
            *fails.entry(t).or_default() += usize::from(!*r);
        }
    }
    let always = fails.values().filter(|f| **f == 0).count();
    let never = fails.values().filter(|f| **f == n).count();
    let mean_fail = fails.values().sum::<usize>() as f64 / k as f64;
    let var_fail = fails
        .values()
        .map(|f| (*f as f64 - mean_fail).powi(2))
        .sum::<f64>()
        / k as f64;
    let var_indep: f64 = rates.iter().map(|p| p * (1.0 - p)).sum();
    let mut worst: Vec<(&String, usize)> = fails.iter().map(|(t, f)| (*t, *f)).collect();
    worst.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let worst: Vec<String> = worst
        .iter()
        .take_while(|(_, f)| *f > 0)
        .take(6)
        .map(|(t, f)| format!("{t} {f}"))
        .collect();
    println!(
        "  {label}: {n} evaluations at {}..{} k, success {:.0}..{:.0} % (mean {:.1} %)",
        evals[0].step / 1000,
        evals[n - 1].step / 1000,
        100.0 * rates.iter().cloned().fold(f64::INFINITY, f64::min),
        100.0 * rates.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        100.0 * rates.iter().sum::<f64>() / n as f64
    );
    let mean_rate = rates.iter().sum::<f64>() / n as f64;
    println!(
        "    change between consecutive evaluations: mean {:.1}, max {:.0} points; two independent {k}-episode estimates at the mean rate: mean {:.1}",
        deltas.iter().sum::<f64>() / pairs,
        deltas.iter().cloned().fold(0.0, f64::max),
        mean_abs_difference(k, mean_rate)
    );
    println!(
        "    per-target flips: {:.1} % of target-pairs ({gains} gains, {losses} losses over {} pairs x {k} targets); independent outcomes: {:.1} %",
        100.0 * flip,
        n - 1,
        100.0 * flip_indep
    );
    println!(
        "    targets reached: ever {} / {k}, always {always}, never {never}; failures per target: variance {:.2} vs {:.2} if independent (ratio {:.2})",
        k - never,
        var_fail,
        var_indep,
        var_fail / var_indep.max(f64::MIN_POSITIVE)
    );
    println!("    most failures (of {n}): {}", worst.join(", "));
    // Failures by branch (the target id's part before the first `:`).
    let mut by_branch: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
    for (t, f) in &fails {
        let b = by_branch
            .entry(t.split(':').next().unwrap_or(t))
            .or_default();
        b.0 += f;
        b.1 += n;
    }
    let by_branch: Vec<String> = by_branch
        .iter()
        .map(|(b, (f, all))| format!("{b} {f} of {all}"))
        .collect();
    println!("    failures by branch: {}", by_branch.join(", "));
    // Unconverged substeps per 100 control steps, in reached and in failed episodes.
    let per_100 = |want: bool| {
        let (steps, unconv) = evals
            .iter()
            .flat_map(|e| &e.unconverged)
            .filter(|(r, _, _)| *r == want)
            .fold((0u64, 0u64), |(s, u), (_, es, eu)| (s + es, u + eu));
        (steps > 0).then(|| 100.0 * unconv as f64 / steps as f64)
    };
    if let (Some(ok), Some(failed)) = (per_100(true), per_100(false)) {
        println!(
            "    unconverged substeps per 100 control steps: {ok:.2} in reached episodes, {failed:.2} in failed ones"
        );
    }
}

/// P(X = x) for X ~ Binomial(n, p), for x = 0..=n.
fn binomial_pmf(n: usize, p: f64) -> Vec<f64> {
    let mut pmf = vec![0.0; n + 1];
    let mut log_choose = 0.0f64;
    for (x, slot) in pmf.iter_mut().enumerate() {
        if x > 0 {
            log_choose += ((n + 1 - x) as f64).ln() - (x as f64).ln();
        }
        *slot = (log_choose + x as f64 * p.ln() + (n - x) as f64 * (1.0 - p).ln()).exp();
    }
    pmf
}

/// E|X − Y| in percentage points for two independent success rates over `n` episodes at rate `p`.
fn mean_abs_difference(n: usize, p: f64) -> f64 {
    let pmf = binomial_pmf(n, p);
    let mut sum = 0.0;
    for (a, pa) in pmf.iter().enumerate() {
        for (b, pb) in pmf.iter().enumerate() {
            sum += pa * pb * a.abs_diff(b) as f64;
        }
    }
    100.0 * sum / n as f64
}

fn binomial_noise(n: usize) {
    println!("binomial noise of an {n}-episode success estimate (independent episodes):");
    for p in [0.5, 0.75, 0.85, 0.95, 0.97, 0.99] {
        let pmf = binomial_pmf(n, p);
        let quantile = |q: f64| {
            let mut acc = 0.0;
            for (x, m) in pmf.iter().enumerate() {
                acc += m;
                if acc >= q {
                    return 100.0 * x as f64 / n as f64;
                }
            }
            100.0
        };
        // Two independent evaluations of the same policy differing by >= 20 points.
        let gap = (0.2 * n as f64).ceil() as usize;
        let mut differ = 0.0;
        for (a, pa) in pmf.iter().enumerate() {
            for (b, pb) in pmf.iter().enumerate() {
                if a.abs_diff(b) >= gap {
                    differ += pa * pb;
                }
            }
        }
        let at_least_95: f64 = pmf[(0.95 * n as f64).ceil() as usize..].iter().sum();
        let below_90: f64 = pmf[..(0.9 * n as f64).ceil() as usize].iter().sum();
        println!(
            "  true {:.0} %: sd {:.1} points, 95 % of estimates in {:.0}..{:.0} %, two estimates differ by {:.1} points on average and by >= 20 with P {:.2}; P(estimate >= 95 %) {:.3}, P(best of 10 estimates >= 95 %) {:.2}; P(estimate < 90 %) {:.3}, P(10 estimates all >= 90 %) {:.2}",
            100.0 * p,
            100.0 * (p * (1.0 - p) / n as f64).sqrt(),
            quantile(0.025),
            quantile(0.975),
            mean_abs_difference(n, p),
            differ,
            at_least_95,
            1.0 - (1.0 - at_least_95).powi(10),
            below_90,
            (1.0 - below_90).powi(10)
        );
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut from: Option<u64> = None;
    let mut files = Vec::new();
    while let Some(a) = args.next() {
        if a == "--from" {
            match args.next().and_then(|s| s.parse().ok()) {
                Some(s) => from = Some(s),
                None => {
                    eprintln!("eval_swings: --from needs a step count");
                    std::process::exit(2);
                }
            }
        } else {
            files.push(a);
        }
    }
    if files.is_empty() {
        eprintln!("usage: eval_swings [--from STEP] RUN-eval_targets.csv ...");
        std::process::exit(2);
    }
    for path in &files {
        match read_run(path) {
            Ok(evals) => {
                println!("{path}");
                describe("all", &evals);
                if let Some(from) = from {
                    let late: Vec<Eval> = evals.into_iter().filter(|e| e.step >= from).collect();
                    if late.len() >= 2 {
                        describe(&format!("from {} k", from / 1000), &late);
                    }
                }
            }
            Err(e) => {
                eprintln!("eval_swings: {e}");
                std::process::exit(1);
            }
        }
    }
    binomial_noise(20);
    binomial_noise(100);
}

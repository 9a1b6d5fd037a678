//! What the learner did between evaluations (issue 16): a run's `train.csv` (one row per
//! exploration episode, written by `mtnav train`) in bins of `--bin` exploration steps
//! (default 25,000, the evaluation interval): episodes, exploration success, and the means
//! of the entropy temperature α, the policy entropy (nats), the critics' mean Q, the first
//! critic's loss and the behaviour-cloning loss at the episodes' ends. Beside the held-out
//! series of `eval.csv` it separates a policy that got worse (exploration success falls too)
//! from a 20-episode evaluation's sampling noise.
//!
//! `cargo run --release --example train_phases -- [--bin 25000] docs/training/*-train.csv`

/// Mean of the present values.
fn mean(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let (sum, n) = values
        .flatten()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut bin = 25_000u64;
    let mut files = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--bin" {
            bin = it
                .next()
                .and_then(|v| v.parse().ok())
                .filter(|&b| b > 0)
                .ok_or("--bin needs a positive number of steps")?;
        } else {
            files.push(a.clone());
        }
    }
    if files.is_empty() {
        return Err("usage: train_phases [--bin STEPS] RUN/train.csv ...".into());
    }
    let cols = [
        "step", "success", "alpha", "entropy", "q_mean", "q1_loss", "bc_loss",
    ];
    for path in &files {
        let csv = mtnav::report::csv::Csv::read(std::path::Path::new(path), &cols)
            .map_err(|e| e.to_string())?;
        // Per bin: rows of [success, alpha, entropy, q_mean, q1_loss, bc_loss].
        let mut bins: std::collections::BTreeMap<u64, Vec<[Option<f64>; 6]>> = Default::default();
        for row in csv.rows() {
            let step: u64 = row.get("step").map_err(|e| e.to_string())?;
            // Rows logged before the first update leave the loss columns empty (None).
            let mut values = [None; 6];
            for (v, c) in values.iter_mut().zip(&cols[1..]) {
                *v = row.opt_f64(c).map_err(|e| e.to_string())?;
            }
            bins.entry(step / bin).or_default().push(values);
        }
        println!("{path}");
        println!(
            "  {:>13}  {:>8}  {:>8}  {:>7}  {:>8}  {:>7}  {:>8}  {:>7}",
            "steps (k)", "episodes", "success", "alpha", "entropy", "Q mean", "Q1 loss", "BC loss"
        );
        for (b, rows) in &bins {
            let m = |i: usize| mean(rows.iter().map(|r| r[i]));
            let show =
                |x: Option<f64>, prec: usize| x.map_or("-".to_string(), |x| format!("{x:.prec$}"));
            println!(
                "  {:>13}  {:>8}  {:>7}%  {:>7}  {:>8}  {:>7}  {:>8}  {:>7}",
                format!("{}-{}", b * bin / 1000, (b + 1) * bin / 1000),
                rows.len(),
                show(m(0).map(|s| 100.0 * s), 1),
                show(m(1), 3),
                show(m(2), 2),
                show(m(3), 1),
                show(m(4), 1),
                show(m(5), 3)
            );
        }
    }
    Ok(())
}

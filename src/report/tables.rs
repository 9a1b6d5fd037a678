//! The paper's tables from runs: per configuration (reward, tracking) the metrics at each
//! run's best evaluation, mean ± 95 % CI over seeds, and paired t-tests between
//! configurations on per-target outcomes (pairs = the same held-out target).

use std::collections::BTreeMap;

use super::paper::{self, PaperRow};
use super::runs::{Episode, EpisodeForces, Run};
use super::stats::{MeanCi, TTest, format_p, mean_ci, paired_t_test};
use crate::env::Tracking;
use crate::train::RewardKind;

/// A configuration: reward and tracking mode.
pub type ConfigKey = (RewardKind, Tracking);

/// The configurations of Table 1 (dense reward; single vs dual tracking).
pub const TABLE1: [ConfigKey; 2] = [
    (RewardKind::Dense, Tracking::Single),
    (RewardKind::Dense, Tracking::Dual),
];

/// The configurations of Table 2 (dual tracking; dense vs IRL vs shaped).
pub const TABLE2: [ConfigKey; 3] = [
    (RewardKind::Dense, Tracking::Dual),
    (RewardKind::Irl, Tracking::Dual),
    (RewardKind::Shaped, Tracking::Dual),
];

/// The paper's name of a configuration in a table.
pub fn label(key: ConfigKey, table2: bool) -> String {
    match (key, table2) {
        ((RewardKind::Dense, Tracking::Single), false) => "Single-tracking".into(),
        ((RewardKind::Dense, Tracking::Dual), false) => "Dual-tracking".into(),
        ((RewardKind::Dense, _), true) => "Dense".into(),
        ((RewardKind::Irl, _), true) => "IRL".into(),
        ((RewardKind::Shaped, _), true) => "Reward Shaping".into(),
        ((r, t), _) => format!("{r}, {t} tracking"),
    }
}

/// The runs of one configuration (one per seed) and their aggregated best evaluations.
pub struct Group<'a> {
    pub key: ConfigKey,
    pub runs: Vec<&'a Run>,
    pub success: Option<MeanCi>,
    pub time: Option<MeanCi>,
    pub path: Option<MeanCi>,
    pub steps: Option<MeanCi>,
}

impl<'a> Group<'a> {
    /// The runs of `key` among `runs` (possibly none).
    pub fn of(key: ConfigKey, runs: &'a [Run]) -> Group<'a> {
        let runs: Vec<&Run> = runs
            .iter()
            .filter(|r| (r.reward, r.tracking) == key)
            .collect();
        let col = |f: &dyn Fn(&Run) -> Option<f64>| {
            mean_ci(&runs.iter().filter_map(|r| f(r)).collect::<Vec<_>>())
        };
        Group {
            key,
            success: col(&|r| Some(r.best_eval().success_rate_pct)),
            time: col(&|r| r.best_eval().procedure_time_s),
            path: col(&|r| Some(r.best_eval().path_ratio_pct)),
            steps: col(&|r| Some(r.best_eval().step as f64)),
            runs,
        }
    }

    /// Per held-out target, pooled over the group's best evaluations: success rate (%),
    /// mean procedure time of the successes (s), mean path ratio (%).
    pub fn per_target(&self) -> BTreeMap<String, TargetOutcome> {
        per_target(self.runs.iter().flat_map(|r| {
            let multi = r.anatomies().len() > 1;
            r.best_episodes.iter().map(move |e| (e.pair_key(multi), e))
        }))
    }
}

/// A configuration's outcome on one held-out target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetOutcome {
    pub episodes: usize,
    pub success_rate_pct: f64,
    pub procedure_time_s: Option<f64>,
    pub path_ratio_pct: f64,
}

/// Pools episodes by key (the target, or `anatomy/target` over several anatomies:
/// [`Episode::pair_key`]).
pub fn per_target<'a>(
    eps: impl IntoIterator<Item = (String, &'a Episode)>,
) -> BTreeMap<String, TargetOutcome> {
    let mut by: BTreeMap<String, Vec<&Episode>> = BTreeMap::new();
    for (k, e) in eps {
        by.entry(k).or_default().push(e);
    }
    by.into_iter()
        .map(|(t, v)| {
            let n = v.len() as f64;
            let succ: Vec<f64> = v
                .iter()
                .filter(|e| e.success)
                .map(|e| e.procedure_time_s)
                .collect();
            let o = TargetOutcome {
                episodes: v.len(),
                success_rate_pct: 100.0 * succ.len() as f64 / n,
                procedure_time_s: (!succ.is_empty())
                    .then(|| succ.iter().sum::<f64>() / succ.len() as f64),
                path_ratio_pct: v.iter().map(|e| e.path_ratio_pct).sum::<f64>() / n,
            };
            (t, o)
        })
        .collect()
}

/// Paired t-tests of two configurations on their per-target outcomes.
pub struct Comparison {
    pub a: ConfigKey,
    pub b: ConfigKey,
    /// Held-out targets both configurations were evaluated on.
    pub targets: usize,
    pub success: Paired,
    /// Over the targets both reached at least once.
    pub time: Paired,
    pub path: Paired,
}

/// One paired test: the number of pairs and the test (`None`: fewer than 2 pairs or no
/// difference on any pair).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Paired {
    pub pairs: usize,
    pub test: Option<TTest>,
}

pub fn compare(a: &Group, b: &Group) -> Comparison {
    let (ta, tb) = (a.per_target(), b.per_target());
    let both: Vec<(&TargetOutcome, &TargetOutcome)> = ta
        .iter()
        .filter_map(|(t, x)| tb.get(t).map(|y| (x, y)))
        .collect();
    let test = |f: &dyn Fn(&TargetOutcome) -> Option<f64>| {
        let (xs, ys): (Vec<f64>, Vec<f64>) = both
            .iter()
            .filter_map(|(x, y)| Some((f(x)?, f(y)?)))
            .unzip();
        Paired {
            pairs: xs.len(),
            test: paired_t_test(&xs, &ys),
        }
    };
    Comparison {
        a: a.key,
        b: b.key,
        targets: both.len(),
        success: test(&|o| Some(o.success_rate_pct)),
        time: test(&|o| o.procedure_time_s),
        path: test(&|o| Some(o.path_ratio_pct)),
    }
}

/// `mean` or `mean ± half` with `digits` decimals; "–" without a value.
pub fn fmt_ci(v: Option<MeanCi>, digits: usize) -> String {
    match v {
        None => "–".into(),
        Some(MeanCi {
            mean,
            half_width: Some(h),
            ..
        }) => format!("{mean:.digits$} ± {h:.digits$}"),
        Some(m) => format!("{:.digits$}", m.mean),
    }
}

/// Exploration steps as the paper prints them: `4.75 × 10⁶`.
pub fn fmt_steps(v: f64) -> String {
    if v <= 0.0 || !v.is_finite() {
        return format!("{v:.0}");
    }
    let k = v.log10().floor() as i32;
    let m = v / 10f64.powi(k);
    let sup: String = k
        .to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            d => "⁰¹²³⁴⁵⁶⁷⁸⁹"
                .chars()
                .nth(d.to_digit(10).unwrap_or(0) as usize)
                .unwrap_or('?'),
        })
        .collect();
    format!("{m:.2} × 10{sup}")
}

fn fmt_steps_ci(v: Option<MeanCi>) -> String {
    match v {
        None => "–".into(),
        Some(m) => match m.half_width {
            Some(h) => format!("{} ± {}", fmt_steps(m.mean), fmt_steps(h)),
            None => fmt_steps(m.mean),
        },
    }
}

/// A markdown table of `keys` with the paper's row beneath each of ours.
pub fn markdown_table(groups: &[Group], table2: bool) -> String {
    let mut s = String::from(
        "| Configuration | Seeds | Success rate (%) | Procedure time (s) | Path ratio (%) | Exploration steps |\n\
         |---|---|---|---|---|---|\n",
    );
    for g in groups {
        let name = label(g.key, table2);
        if g.runs.is_empty() {
            s.push_str(&format!("| {name} (ours) | 0 | no run | | | |\n"));
        } else {
            let seeds: Vec<String> = g.runs.iter().map(|r| r.seed.to_string()).collect();
            s.push_str(&format!(
                "| {name} (ours) | {} ({}) | {} | {} | {} | {} |\n",
                g.runs.len(),
                seeds.join(", "),
                fmt_ci(g.success, 1),
                fmt_ci(g.time, 1),
                fmt_ci(g.path, 1),
                fmt_steps_ci(g.steps)
            ));
        }
        if let Some(PaperRow {
            success_rate_pct,
            procedure_time_s,
            path_ratio_pct,
            steps,
        }) = paper::row(g.key.0, g.key.1)
        {
            s.push_str(&format!(
                "| {name} (paper) | | {success_rate_pct} | {procedure_time_s} | {path_ratio_pct} | {} |\n",
                fmt_steps(steps)
            ));
        }
    }
    s
}

/// A configuration as the tables outside the paper's name it: `dense, dual tracking`.
pub fn config_label(key: ConfigKey) -> String {
    format!("{}, {} tracking", key.0, key.1)
}

/// Wall forces at the best evaluations of each configuration: the mean of the episodes'
/// mean tip force, the largest tip force and the largest whole-wall force (N), over the
/// episodes that recorded them (runs older than these columns are counted apart).
pub fn markdown_forces(groups: &[Group]) -> String {
    let mut s = String::from(
        "| Configuration | Episodes | Mean tip force (N) | Max tip force (N) | Max whole-wall force (N) |\n\
         |---|---|---|---|---|\n",
    );
    for g in groups.iter().filter(|g| !g.runs.is_empty()) {
        let eps: Vec<&Episode> = g.runs.iter().flat_map(|r| &r.best_episodes).collect();
        let f: Vec<_> = eps.iter().filter_map(|e| e.forces).collect();
        let name = config_label(g.key);
        if f.is_empty() {
            s.push_str(&format!("| {name} | {} | not recorded | | |\n", eps.len()));
            continue;
        }
        let missing = eps.len() - f.len();
        let max = |v: fn(&EpisodeForces) -> f64| f.iter().map(v).fold(0.0, f64::max);
        s.push_str(&format!(
            "| {name} | {}{} | {:.3} | {:.3} | {:.3} |\n",
            f.len(),
            if missing > 0 {
                format!(" (+{missing} not recorded)")
            } else {
                String::new()
            },
            f.iter().map(|x| x.tip_mean_n).sum::<f64>() / f.len() as f64,
            max(|x| x.tip_max_n),
            max(|x| x.wall_max_n)
        ));
    }
    s
}

fn fmt_test(t: &Paired) -> String {
    match t.test {
        None if t.pairs < 2 => format!("no test ({} paired target(s))", t.pairs),
        None => format!("no test (identical on all {} targets)", t.pairs),
        Some(t) => format!(
            "{} (t = {:.3}, {} df, {} targets)",
            format_p(t.p),
            t.t,
            t.df,
            t.n
        ),
    }
}

/// The comparison as markdown bullet lines, with the paper's p-values where it gives them.
pub fn markdown_comparison(c: &Comparison, table2: bool) -> String {
    let (pa, pb) = paper::p_values(c.a, c.b);
    let paper = |p: Option<f64>| p.map_or(String::new(), |p| format!("; paper: {}", format_p(p)));
    format!(
        "**{} vs {}** ({} held-out targets in common):\n\
         - success rate: {}{}\n\
         - procedure time: {}{}\n\
         - path ratio: {}\n",
        label(c.a, table2),
        label(c.b, table2),
        c.targets,
        fmt_test(&c.success),
        paper(pa),
        fmt_test(&c.time),
        paper(pb),
        fmt_test(&c.path),
    )
}

/// The per-anatomy tables of a run evaluated over a set of anatomies (at its best
/// evaluation): by arch type (generated anatomies; others by id) and by anatomy, each with
/// episodes, success rate (%), procedure time (s, mean over successes) and path ratio (%).
pub fn markdown_anatomies(run: &Run) -> String {
    use crate::train::anatomies::type_label;
    use std::fmt::Write as _;
    let eps = &run.best_episodes;
    let name = |e: &Episode| e.anatomy.clone().unwrap_or_else(|| "?".into());
    let row = |o: &TargetOutcome| {
        format!(
            "{} | {:.1} | {} | {:.1}",
            o.episodes,
            o.success_rate_pct,
            o.procedure_time_s.map_or("–".into(), |p| format!("{p:.1}")),
            o.path_ratio_pct
        )
    };
    let mut s = String::from(
        "| Arch type | Anatomies | Episodes | Success rate (%) | Procedure time (s) | Path ratio (%) |\n|---|---|---|---|---|---|\n",
    );
    let by_type = per_target(eps.iter().map(|e| (type_label(&name(e)), e)));
    for (t, o) in &by_type {
        let mut ids: Vec<String> = eps
            .iter()
            .filter(|e| &type_label(&name(e)) == t)
            .map(name)
            .collect();
        ids.sort();
        ids.dedup();
        let _ = writeln!(s, "| {t} | {} | {} |", ids.len(), row(o));
    }
    s.push_str(
        "\n| Anatomy | Arch type | Episodes | Success rate (%) | Procedure time (s) | Path ratio (%) |\n|---|---|---|---|---|---|\n",
    );
    for (a, o) in per_target(eps.iter().map(|e| (name(e), e))) {
        let _ = writeln!(s, "| {a} | {} | {} |", type_label(&a), row(&o));
    }
    s
}

//! The paper's reported numbers (Robertshaw et al. 2024, Tables 1 and 2 and the text's
//! p-values), printed beside ours.

use crate::env::Tracking;
use crate::train::RewardKind;

/// One row of the paper's tables.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperRow {
    /// Success rate (%).
    pub success_rate_pct: f64,
    /// Procedure time (s).
    pub procedure_time_s: f64,
    /// Path ratio (%).
    pub path_ratio_pct: f64,
    /// Exploration steps at the best evaluation.
    pub steps: f64,
}

/// The paper's row for a configuration, if it has one (Table 1: dense single / dual;
/// Table 2: dense / IRL / shaped, dual).
pub fn row(reward: RewardKind, tracking: Tracking) -> Option<PaperRow> {
    let r = |s, t, p, n| {
        Some(PaperRow {
            success_rate_pct: s,
            procedure_time_s: t,
            path_ratio_pct: p,
            steps: n,
        })
    };
    match (reward, tracking) {
        (RewardKind::Dense, Tracking::Single) => r(95.0, 22.5, 98.7, 4.26e6),
        (RewardKind::Dense, Tracking::Dual) => r(96.0, 24.9, 98.9, 4.75e6),
        (RewardKind::Irl, Tracking::Dual) => r(48.0, 59.2, 67.3, 0.76e6),
        (RewardKind::Shaped, Tracking::Dual) => r(100.0, 22.6, 100.0, 5.51e6),
        _ => None,
    }
}

/// The paper's p-values for a comparison: (success rate, procedure time); `None` where the
/// paper reports none.
pub fn p_values(
    a: (RewardKind, Tracking),
    b: (RewardKind, Tracking),
) -> (Option<f64>, Option<f64>) {
    use RewardKind::*;
    use Tracking::*;
    let key =
        |x: (RewardKind, Tracking), y: (RewardKind, Tracking)| [(x, y), (y, x)].contains(&(a, b));
    if key((Dense, Single), (Dense, Dual)) {
        (Some(0.741), Some(0.047))
    } else if key((Shaped, Dual), (Dense, Dual)) {
        (Some(0.045), Some(0.0001))
    } else {
        (None, None)
    }
}

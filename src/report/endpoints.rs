//! Where episodes end: the vessel branch holding each episode's final guidewire and catheter
//! tips, from a run's tip trajectories (`trajectories/eval-STEP.csv`). It tells a failure in a
//! wrong branch (the paper: its IRL agent's failures end in the left vertebral artery) from a
//! stall short of the target.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::ReportError;
use super::csv::Csv;
use crate::anatomy::{Anatomy, Vec3};
use crate::train::rundir;

/// The last recorded state of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Endpoint {
    pub episode: u64,
    /// Target reference (`lica:test:3`).
    pub target: String,
    pub success: bool,
    /// Anatomy id (the file's `anatomy` column; files before anatomy sets have none).
    pub anatomy: Option<String>,
    /// Final tip positions (mm, anatomy frame).
    pub guidewire: Vec3,
    pub catheter: Vec3,
}

/// The last row of every episode of a trajectories file, in episode order.
pub fn read(path: &Path) -> Result<Vec<Endpoint>, ReportError> {
    let csv = Csv::read(
        path,
        &[
            "episode", "target", "success", "gw_x", "gw_y", "gw_z", "cath_x", "cath_y", "cath_z",
        ],
    )?;
    let with_anatomy = csv.has(rundir::ANATOMY_COLUMN);
    let mut last: BTreeMap<u64, Endpoint> = BTreeMap::new();
    for r in csv.rows() {
        let v = |a: &str, b: &str, c: &str| -> Result<Vec3, ReportError> {
            Ok(Vec3::new(r.f64(a)?, r.f64(b)?, r.f64(c)?))
        };
        let e = Endpoint {
            episode: r.get("episode")?,
            target: r.str("target")?.to_string(),
            success: r.flag("success")?,
            anatomy: if with_anatomy {
                Some(r.str(rundir::ANATOMY_COLUMN)?.to_string())
            } else {
                None
            },
            guidewire: v("gw_x", "gw_y", "gw_z")?,
            catheter: v("cath_x", "cath_y", "cath_z")?,
        };
        last.insert(e.episode, e);
    }
    Ok(last.into_values().collect())
}

/// Names the branch nearest a point, per anatomy: `default` for episodes naming none or its
/// own id, others loaded once from `RUN/anatomies/ID/ID.toml` (where a run over anatomy sets
/// writes them).
pub struct BranchNamer<'a> {
    default: &'a Anatomy,
    loaded: BTreeMap<PathBuf, Anatomy>,
}

impl<'a> BranchNamer<'a> {
    pub fn new(default: &'a Anatomy) -> Self {
        BranchNamer {
            default,
            loaded: BTreeMap::new(),
        }
    }

    /// The final guidewire and catheter branches of `e`, an episode of the run in `run_dir`.
    pub fn name(&mut self, run_dir: &Path, e: &Endpoint) -> Result<(String, String), ReportError> {
        let anatomy = match e.anatomy.as_deref() {
            None => self.default,
            Some(id) if id == self.default.id => self.default,
            Some(id) => {
                let toml = run_dir
                    .join("anatomies")
                    .join(id)
                    .join(format!("{id}.toml"));
                if !self.loaded.contains_key(&toml) {
                    let a = Anatomy::load(&toml).map_err(|err| ReportError::File {
                        path: toml.clone(),
                        msg: format!("anatomy of the episodes' end points: {err}"),
                    })?;
                    self.loaded.insert(toml.clone(), a);
                }
                &self.loaded[&toml]
            }
        };
        let name = |p: &Vec3| anatomy.branches[anatomy.snap(p).branch].name.clone();
        Ok((name(&e.guidewire), name(&e.catheter)))
    }
}

/// Failed episodes counted by side (the target's first field: `lica`, `rica`) and the branch
/// holding the final guidewire tip; and the episodes per side.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FailureEnds {
    pub failed: BTreeMap<(String, String), usize>,
    pub episodes: BTreeMap<String, usize>,
}

impl FailureEnds {
    pub fn add(&mut self, e: &Endpoint, guidewire_branch: &str) {
        let side = e.target.split(':').next().unwrap_or("").to_string();
        *self.episodes.entry(side.clone()).or_default() += 1;
        if !e.success {
            *self
                .failed
                .entry((side, guidewire_branch.to_string()))
                .or_default() += 1;
        }
    }

    pub fn failures(&self) -> usize {
        self.failed.values().sum()
    }

    /// One line per side: `lica: 5 of 50 failed — LVA 3, aorta_arch 2`, branches by count.
    pub fn lines(&self) -> Vec<String> {
        self.episodes
            .iter()
            .map(|(side, n)| {
                let mut ends: Vec<(&String, usize)> = self
                    .failed
                    .iter()
                    .filter(|((s, _), _)| s == side)
                    .map(|((_, b), k)| (b, *k))
                    .collect();
                ends.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
                let f: usize = ends.iter().map(|e| e.1).sum();
                let list: Vec<String> = ends.iter().map(|(b, k)| format!("{b} {k}")).collect();
                if f == 0 {
                    format!("{side}: 0 of {n} failed")
                } else {
                    format!("{side}: {f} of {n} failed — {}", list.join(", "))
                }
            })
            .collect()
    }
}

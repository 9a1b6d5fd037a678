//! Anatomy sets (issue 18): training on several vessel trees and evaluating on held-out ones.
//!
//! `[anatomies]` in `configs/train.toml` (absent = the env config's anatomy only, the paper's
//! setting) lists a **training set** and optionally a **held-out set**, each a list of items:
//!
//! | item | meaning |
//! |---|---|
//! | `env` | the env config's anatomy (kcl-mt with the shipped configs) |
//! | `PATH.toml` | an anatomy TOML (relative to the train TOML), e.g. one written by `mtnav anatomy generate` |
//! | `TYPES:SEEDS` | generated anatomies ([`crate::anatomy::generate`]): `TYPES` = `I`, `II`, `III`, `bovine`, joined by `+`, or `all`; `SEEDS` = `S` or `A-B` (inclusive) — `I+II+III:0-19` is 60 patients |
//!
//! Generated anatomies are written (once) to `RUN/anatomies/gen-TYPE-sSEED/` and loaded from
//! there by every later session, so a resumed run trains on exactly the files it started with.
//! Each anatomy gets its own environment (anatomy, lumen grid, distance fields; the devices,
//! simulator settings, tracking and reward are the run's); the observation is the paper's,
//! normalised by each anatomy's projected extent, with no vessel geometry in it.
//!
//! **Training.** Each episode draws one training anatomy uniformly from its reset seed
//! ([`draw_anatomy`]; independent of the target draw), then a side and a training target of
//! that anatomy as with one anatomy. With `workers = 0` a run is reproducible bit for bit.
//!
//! **Evaluation.** Over the held-out set if given, else over the training set (its held-out
//! targets): episode `i` → anatomy `i mod A`, its held-out targets in alternating side order
//! (LICA 0, RICA 0, LICA 1, …) starting at the anatomy's index ([`schedule`]); with one
//! anatomy, the targets in anatomy order as before. `eval_episodes = A · 20` visits every
//! held-out target of every anatomy once.
//!
//! **Checks before any long work**: an unknown arch type, a malformed seed range, an empty
//! set, the same anatomy twice in a set, and an anatomy in both sets (the same generated
//! (type, seed) or the same anatomy id) are errors; a seed number used in both sets with
//! different arch types is a note (the generator mixes the type into its seed, so those are
//! different patients).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::TrainError;
use crate::anatomy::generate::{ArchType, generate};
use crate::anatomy::{Anatomy, Split};
use crate::env::{EnvConfig, MtEnv, TargetRef, list_targets};
use crate::lumen::Lumen;
use crate::sim::{DeviceConfig, SimConfig};

/// Most anatomies in one set (a lumen grid and distance fields each, ~1 s to build).
pub const MAX_SET: usize = 500;

/// `[anatomies]` of the training config.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnatomiesConfig {
    /// Training set (items: `env`, `PATH.toml`, `TYPES:SEEDS`); one is drawn per episode.
    pub train: Vec<String>,
    /// Held-out set for the periodic evaluation (empty: the training anatomies' held-out
    /// targets).
    #[serde(default)]
    pub heldout: Vec<String>,
}

/// One parsed item of a set.
#[derive(Clone, Debug, PartialEq)]
pub enum SetItem {
    /// The env config's anatomy.
    Env,
    /// An anatomy TOML.
    File(PathBuf),
    /// Generated anatomies: every type × every seed (type-major).
    Generated {
        types: Vec<ArchType>,
        seeds: std::ops::RangeInclusive<u64>,
    },
}

/// Parses one item (see the module docs); the error is one line naming the item.
pub fn parse_item(s: &str) -> Result<SetItem, String> {
    let s = s.trim();
    if s == "env" {
        return Ok(SetItem::Env);
    }
    if s.ends_with(".toml") {
        return Ok(SetItem::File(PathBuf::from(s)));
    }
    let Some((types, seeds)) = s.rsplit_once(':') else {
        return Err(format!(
            "`{s}`: expected `env`, an anatomy TOML (PATH.toml) or TYPES:SEEDS such as `I+II+III:0-19`"
        ));
    };
    let types: Vec<ArchType> = if types == "all" {
        ArchType::ALL.to_vec()
    } else {
        types
            .split('+')
            .map(|t| t.parse::<ArchType>().map_err(|e| format!("`{s}`: {e}")))
            .collect::<Result<_, _>>()?
    };
    let seed = |x: &str| {
        x.trim().parse::<u64>().map_err(|_| {
            format!("`{s}`: seed `{x}` is not a non-negative integer (SEEDS: `S` or `A-B`)")
        })
    };
    let (a, b) = match seeds.split_once('-') {
        Some((a, b)) => (seed(a)?, seed(b)?),
        None => {
            let v = seed(seeds)?;
            (v, v)
        }
    };
    if b < a {
        return Err(format!("`{s}`: empty seed range {a}-{b}"));
    }
    if (b - a) as usize >= MAX_SET {
        return Err(format!("`{s}`: more than {MAX_SET} seeds"));
    }
    Ok(SetItem::Generated {
        types,
        seeds: a..=b,
    })
}

/// Parses a list of items (a config list, or a comma-separated `--anatomies` value).
pub fn parse_set(items: &[String]) -> Result<Vec<SetItem>, String> {
    if items.is_empty() {
        return Err(
            "empty anatomy set (give at least one item: `env`, PATH.toml or TYPES:SEEDS)".into(),
        );
    }
    items.iter().map(|s| parse_item(s)).collect()
}

/// A comma-separated `--anatomies` value as items.
pub fn split_spec(spec: &str) -> Vec<String> {
    spec.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(String::from)
        .collect()
}

/// The generated (type, seed) pairs of a parsed set, in set order.
fn generated(items: &[SetItem]) -> Vec<(ArchType, u64)> {
    let mut out = Vec::new();
    for it in items {
        if let SetItem::Generated { types, seeds } = it {
            for &t in types {
                for s in seeds.clone() {
                    out.push((t, s));
                }
            }
        }
    }
    out
}

impl AnatomiesConfig {
    /// Resolves relative `PATH.toml` items against `base` (the train TOML's directory).
    pub fn resolve_paths(&mut self, base: &Path) {
        for list in [&mut self.train, &mut self.heldout] {
            for it in list.iter_mut() {
                if it.trim().ends_with(".toml") && Path::new(it.trim()).is_relative() {
                    *it = base.join(it.trim()).display().to_string();
                }
            }
        }
    }

    /// Checks both sets without reading files: syntax, sizes, duplicates and the generated
    /// anatomies they share. Returns notes (a seed number used in both sets with other arch
    /// types). The message of an error names the field.
    pub fn check(&self) -> Result<Vec<String>, String> {
        let train = parse_set(&self.train).map_err(|e| format!("field `anatomies.train`: {e}"))?;
        let heldout = if self.heldout.is_empty() {
            Vec::new()
        } else {
            parse_set(&self.heldout).map_err(|e| format!("field `anatomies.heldout`: {e}"))?
        };
        let (gt, gh) = (generated(&train), generated(&heldout));
        for (field, items, g) in [("train", &train, &gt), ("heldout", &heldout, &gh)] {
            let n = items
                .iter()
                .filter(|i| !matches!(i, SetItem::Generated { .. }))
                .count()
                + g.len();
            if n > MAX_SET {
                return Err(format!(
                    "field `anatomies.{field}`: {n} anatomies (at most {MAX_SET})"
                ));
            }
            let mut seen = std::collections::HashSet::new();
            for p in g {
                if !seen.insert(*p) {
                    return Err(format!(
                        "field `anatomies.{field}`: gen-{}-s{} is listed twice",
                        p.0, p.1
                    ));
                }
            }
            if items.iter().filter(|i| **i == SetItem::Env).count() > 1 {
                return Err(format!("field `anatomies.{field}`: `env` is listed twice"));
            }
        }
        if let Some(p) = gh.iter().find(|p| gt.contains(p)) {
            return Err(format!(
                "field `anatomies.heldout`: gen-{}-s{} is also in `anatomies.train` (held-out anatomies must be unseen)",
                p.0, p.1
            ));
        }
        if heldout.contains(&SetItem::Env) && train.contains(&SetItem::Env) {
            return Err(
                "field `anatomies.heldout`: `env` is also in `anatomies.train` (held-out anatomies must be unseen)"
                    .into(),
            );
        }
        let mut notes = Vec::new();
        let mut shared: Vec<u64> = gh
            .iter()
            .filter(|(_, s)| gt.iter().any(|(_, s2)| s2 == s))
            .map(|&(_, s)| s)
            .collect();
        shared.sort_unstable();
        shared.dedup();
        if !shared.is_empty() {
            notes.push(format!(
                "held-out seed(s) {} also appear in the training set with other arch types: \
                 different patients (the generator mixes the type into its seed), but not \
                 \"unseen seeds\" in the strict sense",
                shared
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        Ok(notes)
    }
}

/// One anatomy of a set: where its TOML is and what it is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AnatomyEntry {
    pub id: String,
    /// Arch type and seed of a generated anatomy (parsed from its id `gen-TYPE-sSEED`).
    pub arch_type: Option<ArchType>,
    pub seed: Option<u64>,
    pub toml: PathBuf,
}

/// Arch type and seed of a generated anatomy's id (`gen-II-s7` → (II, 7)); `None` for others.
pub fn generated_id(id: &str) -> Option<(ArchType, u64)> {
    let rest = id.strip_prefix("gen-")?;
    let (t, s) = rest.rsplit_once("-s")?;
    Some((t.parse().ok()?, s.parse().ok()?))
}

/// The arch-type group of an anatomy in per-type tables: `I`, `II`, `III`, `bovine` for a
/// generated anatomy, else its id (e.g. `kcl-mt`, a patient model).
pub fn type_label(id: &str) -> String {
    generated_id(id).map_or_else(|| id.to_string(), |(t, _)| t.name().to_string())
}

/// The anatomy TOMLs of a parsed set; generated anatomies are written to `gen_dir/ID/` unless
/// already there (then the existing files are used). `env_anatomy` is the env config's.
pub fn resolve(
    items: &[SetItem],
    env_anatomy: &Path,
    gen_dir: &Path,
) -> Result<Vec<PathBuf>, TrainError> {
    let mut out = Vec::new();
    for it in items {
        match it {
            SetItem::Env => out.push(env_anatomy.to_path_buf()),
            SetItem::File(p) => out.push(p.clone()),
            SetItem::Generated { .. } => {}
        }
    }
    for (t, s) in generated(items) {
        let g = generate(t, s);
        let dir = gen_dir.join(&g.id);
        let toml = dir.join(format!("{}.toml", g.id));
        if !toml.is_file() {
            g.write(&dir).map_err(|e| TrainError::Config {
                path: dir.clone(),
                msg: format!("cannot generate {} (choose other seeds): {e}", g.id),
            })?;
        }
        out.push(toml);
    }
    Ok(out)
}

/// Environments of a set: one per anatomy TOML, with `base`'s devices, simulator settings,
/// tracking, limits and (cloned) reward. Errors name the anatomy file; the same anatomy id
/// twice is an error.
pub fn build_envs(base: &MtEnv, tomls: &[PathBuf]) -> Result<Vec<MtEnv>, TrainError> {
    let cfg = base.config();
    let gw = DeviceConfig::load(&cfg.guidewire).map_err(crate::env::EnvError::from)?;
    let cath = DeviceConfig::load(&cfg.catheter).map_err(crate::env::EnvError::from)?;
    let sim = SimConfig::load(&cfg.sim).map_err(crate::env::EnvError::from)?;
    let mut envs: Vec<MtEnv> = Vec::with_capacity(tomls.len());
    for toml in tomls {
        let same = |p: &Path| {
            std::fs::canonicalize(p).ok() == std::fs::canonicalize(&base.anatomy().config_path).ok()
        };
        let env = if same(toml) {
            base.clone()
        } else {
            let anatomy = Arc::new(Anatomy::load(toml).map_err(crate::env::EnvError::from)?);
            let lumen = Arc::new(Lumen::new(&anatomy));
            let cfg = EnvConfig {
                anatomy: toml.clone(),
                ..cfg.clone()
            };
            let mut env = MtEnv::new(cfg, anatomy, lumen, gw.clone(), cath.clone(), sim.clone())?
                .with_reward(base.clone_reward());
            env.set_reset_split(base.reset_split())?;
            env
        };
        if let Some(prev) = envs.iter().find(|e| e.anatomy().id == env.anatomy().id) {
            return Err(TrainError::Config {
                path: toml.clone(),
                msg: format!(
                    "anatomy id `{}` is already in the set (from {})",
                    env.anatomy().id,
                    prev.anatomy().config_path.display()
                ),
            });
        }
        envs.push(env);
    }
    Ok(envs)
}

/// The entries (id, arch type, seed, file) of built environments.
pub fn entries(envs: &[MtEnv]) -> Vec<AnatomyEntry> {
    envs.iter()
        .map(|e| {
            let a = e.anatomy();
            let g = generated_id(&a.id);
            AnatomyEntry {
                id: a.id.clone(),
                arch_type: g.map(|g| g.0),
                seed: g.map(|g| g.1),
                toml: a.config_path.clone(),
            }
        })
        .collect()
}

/// The training and evaluation environments of a run.
pub struct RunSets {
    pub train: Vec<MtEnv>,
    pub eval: Vec<MtEnv>,
    /// Seconds spent generating and building them.
    pub build_s: f64,
    pub notes: Vec<String>,
}

/// The sets of a run from `base` (the env config's environment, reward and reset split set):
/// without `[anatomies]`, `base` for both. Held-out anatomies that are also training
/// anatomies (same id) are an error.
pub fn run_sets(
    cfg: Option<&AnatomiesConfig>,
    base: MtEnv,
    gen_dir: &Path,
    config_path: &Path,
) -> Result<RunSets, TrainError> {
    let Some(a) = cfg else {
        return Ok(RunSets {
            eval: vec![base.clone()],
            train: vec![base],
            build_s: 0.0,
            notes: Vec::new(),
        });
    };
    let t0 = Instant::now();
    let bad = |msg: String| TrainError::Config {
        path: config_path.to_path_buf(),
        msg,
    };
    let notes = a.check().map_err(bad)?;
    let env_anatomy = base.config().anatomy.clone();
    // Every anatomy is generated (and checked) before any lumen grid is built.
    let train_tomls = resolve(&parse_set(&a.train).map_err(bad)?, &env_anatomy, gen_dir)?;
    let heldout_tomls = if a.heldout.is_empty() {
        Vec::new()
    } else {
        resolve(&parse_set(&a.heldout).map_err(bad)?, &env_anatomy, gen_dir)?
    };
    let train = build_envs(&base, &train_tomls)?;
    let eval = if a.heldout.is_empty() {
        train.clone()
    } else {
        let eval = build_envs(&base, &heldout_tomls)?;
        if let Some(e) = eval
            .iter()
            .find(|e| train.iter().any(|t| t.anatomy().id == e.anatomy().id))
        {
            return Err(bad(format!(
                "field `anatomies.heldout`: anatomy `{}` ({}) is also in the training set (held-out anatomies must be unseen)",
                e.anatomy().id,
                e.anatomy().config_path.display()
            )));
        }
        eval
    };
    Ok(RunSets {
        train,
        eval,
        build_s: t0.elapsed().as_secs_f64(),
        notes,
    })
}

/// Only the evaluation environments of a run's sets (e.g. to re-evaluate a policy): the
/// held-out set, or the training set when there is none; `base` without `[anatomies]`.
pub fn eval_envs(
    cfg: Option<&AnatomiesConfig>,
    base: MtEnv,
    gen_dir: &Path,
    config_path: &Path,
) -> Result<Vec<MtEnv>, TrainError> {
    let Some(a) = cfg else {
        return Ok(vec![base]);
    };
    let list = if a.heldout.is_empty() {
        &a.train
    } else {
        &a.heldout
    };
    let items = parse_set(list).map_err(|msg| TrainError::Config {
        path: config_path.to_path_buf(),
        msg,
    })?;
    let env_anatomy = base.config().anatomy.clone();
    build_envs(&base, &resolve(&items, &env_anatomy, gen_dir)?)
}

/// The training anatomy of the episode reset with `seed`: uniform over `n`, from a stream
/// independent of the target draw ([`crate::env::draw_target`] uses `seed` itself).
pub fn draw_anatomy(seed: u64, n: usize) -> usize {
    if n <= 1 {
        return 0;
    }
    StdRng::seed_from_u64(seed ^ 0xA7A7_0A17_5E7D_0000).random_range(0..n)
}

/// The targets of `split`, alternating between the regions (LICA 0, RICA 0, LICA 1, …).
pub fn alternating_targets(anatomy: &Anatomy, split: Split) -> Vec<TargetRef> {
    let per: Vec<Vec<TargetRef>> = anatomy
        .regions
        .iter()
        .map(|r| {
            (0..r.split(split).count())
                .map(|i| TargetRef::new(&r.name, split, i))
                .collect()
        })
        .collect();
    interleave(&per)
}

/// The items of `lists` taken in turn: the first of each list, then the second of each, …
/// (shorter lists drop out).
pub fn interleave<T: Clone>(lists: &[Vec<T>]) -> Vec<T> {
    let longest = lists.iter().map(Vec::len).max().unwrap_or(0);
    (0..longest)
        .flat_map(|i| lists.iter().filter_map(move |v| v.get(i).cloned()))
        .collect()
}

/// Episode `i`'s (anatomy index, target) for `n` episodes over `envs` on `split`. One
/// anatomy: its targets in anatomy order, cycled. Several: anatomy `i mod A`, and that
/// anatomy's `j`-th visit (`j = i div A`) goes to its alternating-order target `(j + a) mod T`.
/// Anatomies without targets of `split` are skipped; empty if none has any.
pub fn schedule(envs: &[MtEnv], split: Split, n: usize) -> Vec<(usize, TargetRef)> {
    if envs.len() == 1 {
        let t = list_targets(envs[0].anatomy(), split);
        if t.is_empty() {
            return Vec::new();
        }
        return (0..n).map(|i| (0, t[i % t.len()].clone())).collect();
    }
    let per: Vec<(usize, Vec<TargetRef>)> = envs
        .iter()
        .enumerate()
        .map(|(a, e)| (a, alternating_targets(e.anatomy(), split)))
        .filter(|(_, t)| !t.is_empty())
        .collect();
    if per.is_empty() {
        return Vec::new();
    }
    (0..n)
        .map(|i| {
            let (a, t) = &per[i % per.len()];
            let j = i / per.len();
            (*a, t[(j + a) % t.len()].clone())
        })
        .collect()
}

/// Counts of the arch types of a set, e.g. `kcl-mt + 5 × I + 5 × II`.
pub fn describe(envs: &[MtEnv]) -> String {
    let es = entries(envs);
    let mut parts: Vec<String> = es
        .iter()
        .filter(|e| e.arch_type.is_none())
        .map(|e| e.id.clone())
        .collect();
    for t in ArchType::ALL {
        let n = es.iter().filter(|e| e.arch_type == Some(t)).count();
        if n > 0 {
            parts.push(format!("{n} × {t}"));
        }
    }
    let noun = if envs.len() == 1 {
        "anatomy"
    } else {
        "anatomies"
    };
    format!("{} {noun} ({})", envs.len(), parts.join(" + "))
}

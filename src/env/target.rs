//! Navigation targets: a typed reference (`"lica:test:0"`), listing per split and the seeded
//! draw of a training target at reset.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::anatomy::{Anatomy, Split, Target, TargetRegion};

use super::EnvError;

/// One target: region name, split and the index *within that split* (0-based, proximal to
/// distal). `"lica:test:0"` is the most proximal held-out LICA target.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct TargetRef {
    pub region: String,
    pub split: Split,
    pub index: usize,
}

impl TargetRef {
    pub fn new(region: impl Into<String>, split: Split, index: usize) -> Self {
        TargetRef {
            region: region.into(),
            split,
            index,
        }
    }

    /// The region and target this reference names in `anatomy`.
    pub fn resolve<'a>(
        &self,
        anatomy: &'a Anatomy,
    ) -> Result<(&'a TargetRegion, &'a Target), EnvError> {
        let region = anatomy
            .region(&self.region)
            .ok_or_else(|| EnvError::Target {
                target: self.to_string(),
                cause: format!(
                    "anatomy `{}` has no region `{}` (regions: {})",
                    anatomy.id,
                    self.region,
                    anatomy
                        .regions
                        .iter()
                        .map(|r| r.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            })?;
        let n = region.split(self.split).count();
        let target = region
            .split(self.split)
            .nth(self.index)
            .ok_or_else(|| EnvError::Target {
                target: self.to_string(),
                cause: format!(
                    "index {} out of range: `{}` has {n} {} targets (0..{n})",
                    self.index,
                    self.region,
                    split_name(self.split)
                ),
            })?;
        Ok((region, target))
    }
}

fn split_name(s: Split) -> &'static str {
    match s {
        Split::Train => "train",
        Split::Test => "test",
    }
}

impl std::fmt::Display for TargetRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}:{}",
            self.region,
            split_name(self.split),
            self.index
        )
    }
}

impl std::str::FromStr for TargetRef {
    type Err = EnvError;

    /// Parses `region:split:index`, e.g. `lica:test:0` (split `train` or `test`). Whether the
    /// target exists is checked by [`TargetRef::resolve`].
    fn from_str(s: &str) -> Result<Self, EnvError> {
        let err = |cause: String| EnvError::Target {
            target: s.to_string(),
            cause,
        };
        let parts: Vec<&str> = s.split(':').collect();
        let [region, split, index] = parts[..] else {
            return Err(err(
                "expected `region:split:index`, e.g. `lica:test:0`".into()
            ));
        };
        if region.is_empty() {
            return Err(err("empty region name".into()));
        }
        let split = match split {
            "train" => Split::Train,
            "test" => Split::Test,
            other => {
                return Err(err(format!(
                    "unknown split `{other}` (expected `train` or `test`)"
                )));
            }
        };
        let index = index
            .parse::<usize>()
            .map_err(|_| err(format!("index `{index}` is not a non-negative integer")))?;
        Ok(TargetRef::new(region, split, index))
    }
}

/// Every target of one split, region by region (anatomy order), index order within each.
pub fn list_targets(anatomy: &Anatomy, split: Split) -> Vec<TargetRef> {
    anatomy
        .regions
        .iter()
        .flat_map(|r| (0..r.split(split).count()).map(move |i| TargetRef::new(&r.name, split, i)))
        .collect()
}

/// The target of an episode started with `seed`: a region (side) uniformly, then one of its
/// targets of `split` uniformly, from `StdRng::seed_from_u64(seed)`. Same seed, same target.
/// Regions without targets of `split` are skipped; `None` if there are none at all.
pub fn draw_target(anatomy: &Anatomy, split: Split, seed: u64) -> Option<TargetRef> {
    let regions: Vec<(&str, usize)> = anatomy
        .regions
        .iter()
        .map(|r| (r.name.as_str(), r.split(split).count()))
        .filter(|&(_, n)| n > 0)
        .collect();
    if regions.is_empty() {
        return None;
    }
    let mut rng = StdRng::seed_from_u64(seed);
    let (name, n) = regions[rng.random_range(0..regions.len())];
    Some(TargetRef::new(name, split, rng.random_range(0..n)))
}

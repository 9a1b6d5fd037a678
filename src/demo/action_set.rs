//! The discrete action set: what the keyboard can express and what the IRL policy ranges over.
//!
//! Per device (guidewire, catheter) the translation and the rotation each take one of three
//! levels, `−1`, `0` or `+1`, as fractions of the simulator's speed limits (paper: 40 mm/s
//! and 180°/s, see [`MAX_TRANSLATION_MM_S`], [`MAX_ROTATION_DEG_S`]): 3 × 3 = 9 actions per
//! device, 9 × 9 = [`N_ACTIONS`] = 81 joint actions.
//!
//! # Id formula (stable: recorded demonstrations depend on it)
//! The four levels are written in the environment's action order
//! `[gw_trans, gw_rot, cath_trans, cath_rot]` as base-3 digits (level + 1 ∈ {0, 1, 2}), most
//! significant first:
//!
//! ```text
//! id = 27·(gw_trans+1) + 9·(gw_rot+1) + 3·(cath_trans+1) + (cath_rot+1)      ∈ 0..81
//! ```
//!
//! So id 0 is "everything −1", [`ZERO_ACTION`] = 40 is "no motion", id 80 is "everything +1";
//! `id / 9` is the guidewire's 9-way code and `id % 9` the catheter's. The set is named by
//! [`ACTION_SET_ID`], recorded in every demonstration; the reader rejects demonstrations
//! recorded with another set.

use std::fmt;

/// Identifier of this action set (id formula, levels). Change it whenever either changes.
pub const ACTION_SET_ID: &str = "mtnav.ternary81.v1";

/// Number of joint actions.
pub const N_ACTIONS: usize = 81;

/// Translation speed limit the levels are fractions of (paper: 40 mm/s). The environment
/// applies the limits from the simulator config; this constant documents the paper's value.
pub const MAX_TRANSLATION_MM_S: f64 = 40.0;

/// Rotation speed limit the levels are fractions of (paper: 180°/s = π rad/s).
pub const MAX_ROTATION_DEG_S: f64 = 180.0;

/// The joint action "no motion" (all levels 0).
pub const ZERO_ACTION: ActionId = ActionId(40);

/// The id of one of the [`N_ACTIONS`] discrete joint actions. Always `< 81`: construct it
/// with [`ActionId::new`], [`ActionId::from_levels`], [`nearest`] or [`ActionId::all`]. In
/// JSON it is the bare integer id; deserialising an out-of-range id fails.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(try_from = "u32", into = "u32")]
pub struct ActionId(u8);

impl ActionId {
    /// The action with this id, or `None` when `id >= 81`.
    pub fn new(id: usize) -> Option<ActionId> {
        (id < N_ACTIONS).then_some(ActionId(id as u8))
    }

    /// The id as an index `0..81`.
    pub fn index(self) -> usize {
        self.0 as usize
    }

    /// All 81 actions in id order.
    pub fn all() -> impl Iterator<Item = ActionId> {
        (0..N_ACTIONS as u8).map(ActionId)
    }

    /// The action of four levels in env order (`[gw_trans, gw_rot, cath_trans, cath_rot]`),
    /// each `−1`, `0` or `+1`; `None` for any other value.
    pub fn from_levels(levels: [i8; 4]) -> Option<ActionId> {
        let mut id = 0usize;
        for l in levels {
            if !(-1..=1).contains(&l) {
                return None;
            }
            id = 3 * id + (l + 1) as usize;
        }
        Some(ActionId(id as u8))
    }

    /// The four levels in env order, each `−1`, `0` or `+1`.
    pub fn levels(self) -> [i8; 4] {
        let id = self.0;
        [id / 27, (id / 9) % 3, (id / 3) % 3, id % 3].map(|d| d as i8 - 1)
    }

    /// The normalised continuous action (env order, each in `[−1, 1]`).
    pub fn action(self) -> [f64; 4] {
        self.levels().map(f64::from)
    }

    /// A short name, e.g. `"gw+ rot- cath0 rot0"` (translation then rotation per device).
    pub fn name(self) -> String {
        let [gt, gr, ct, cr] = self.levels().map(sign);
        format!("gw{gt} rot{gr} cath{ct} rot{cr}")
    }
}

fn sign(l: i8) -> char {
    match l {
        l if l > 0 => '+',
        l if l < 0 => '-',
        _ => '0',
    }
}

impl fmt::Display for ActionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.0, self.name())
    }
}

impl From<ActionId> for u32 {
    fn from(a: ActionId) -> u32 {
        a.0 as u32
    }
}

impl TryFrom<u32> for ActionId {
    type Error = String;
    fn try_from(v: u32) -> Result<Self, String> {
        ActionId::new(v as usize).ok_or_else(|| {
            format!("action id {v} is out of range (the action set {ACTION_SET_ID} has ids 0..{N_ACTIONS})")
        })
    }
}

/// The normalised continuous action of `id` (env order `[gw_trans, gw_rot, cath_trans,
/// cath_rot]`, each `−1`, `0` or `+1`).
pub fn action(id: ActionId) -> [f64; 4] {
    id.action()
}

/// The name of `id`, e.g. `"gw+ rot- cath0 rot0"`.
pub fn name(id: ActionId) -> String {
    id.name()
}

/// The level (`−1`, `0`, `+1`) nearest to one continuous action value: `+1` above `0.5`,
/// `−1` below `−0.5`, otherwise (ties at ±0.5 included, and NaN) `0`.
pub fn nearest_level(v: f64) -> i8 {
    if v > 0.5 {
        1
    } else if v < -0.5 {
        -1
    } else {
        0
    }
}

/// The discrete action nearest (Euclidean) to a continuous one, as used by the IRL reward
/// `R2 = R(obs, nearest(a))`. The set is a product grid, so this is the nearest level per
/// component ([`nearest_level`]; ties go towards 0, NaN maps to 0). Values outside `[−1, 1]`
/// map to the nearest end, as the environment clamps them.
pub fn nearest(a: &[f64; 4]) -> ActionId {
    let levels = a.map(nearest_level);
    let mut id = 0u8;
    for l in levels {
        id = 3 * id + (l + 1) as u8;
    }
    ActionId(id)
}

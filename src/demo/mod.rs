//! Demonstrations: the discrete action set, the data model, and one MCAP file per
//! demonstration (writer, reader).
//!
//! # File format (`demos/*.mcap`, format [`FORMAT`])
//! MCAP with zstd-compressed chunks; every message is JSON (`json` message encoding) with a
//! `jsonschema` schema:
//!
//! | topic | schema | messages | log time |
//! |---|---|---|---|
//! | [`TOPIC_META`] `/demo/meta` | `mtnav.DemoMeta` | one, [`DemoMeta`] | 0 |
//! | [`TOPIC_STEP`] `/demo/step` | `mtnav.DemoStep` | one per control step, [`DemoStep`] | `step / control_hz` |
//! | [`TOPIC_SUMMARY`] `/demo/summary` | `mtnav.DemoSummary` | one, last, [`DemoSummary`] | last step's |
//! | [`TOPIC_SCENE`] `/scene` | `foxglove.SceneUpdate` (Foxglove's published schema) | the static centreline tree + target at 0, then both devices per step | as the step |
//!
//! Plus an MCAP `Metadata` record named [`METADATA_NAME`] (`mtnav.demo`) with keys `format`,
//! `action_set`, `mtnav_version` and `meta` (the [`DemoMeta`] JSON): the reader's source of
//! truth for the metadata. Log times are simulated time in ns. `/scene` is in metres
//! (Foxglove's unit), everything else in mm.
//!
//! # Lifecycle
//! [`DemoWriter::create`] writes `DIR/{branch}-t{NN}-{demonstrator}-{UTC stamp}.mcap.partial`;
//! [`DemoWriter::finish`] (or the drop guard) finalises and renames it to `….mcap`;
//! [`DemoWriter::discard`] deletes it. [`read_demo`] / [`read_dir`] read them back.

pub mod action_set;
mod error;
pub mod model;
mod reader;
pub mod scene;
mod writer;

pub use action_set::{
    ACTION_SET_ID, ActionId, N_ACTIONS, ZERO_ACTION, action, name as action_name, nearest,
};
pub use error::DemoError;
pub use model::{
    Demo, DemoMeta, DemoStep, DemoSummary, Demonstrator, ObsLayoutMeta, device_json, now_rfc3339,
    rfc3339_utc,
};
pub use reader::{DemoRow, read_demo, read_dir, summary_row};
pub use writer::{DemoWriter, PARTIAL_SUFFIX, demo_file_stem};

/// Format identifier in the metadata record; the reader rejects any other.
pub const FORMAT: &str = "mtnav.demo.v1";
/// Name of the MCAP metadata record holding the [`DemoMeta`].
pub const METADATA_NAME: &str = "mtnav.demo";

pub const TOPIC_META: &str = "/demo/meta";
pub const TOPIC_STEP: &str = "/demo/step";
pub const TOPIC_SUMMARY: &str = "/demo/summary";
pub const TOPIC_SCENE: &str = "/scene";

/// (schema name, JSON Schema text) of each topic.
pub const SCHEMA_META: (&str, &str) = (
    "mtnav.DemoMeta",
    include_str!("schemas/mtnav.DemoMeta.json"),
);
pub const SCHEMA_STEP: (&str, &str) = (
    "mtnav.DemoStep",
    include_str!("schemas/mtnav.DemoStep.json"),
);
pub const SCHEMA_SUMMARY: (&str, &str) = (
    "mtnav.DemoSummary",
    include_str!("schemas/mtnav.DemoSummary.json"),
);
pub const SCHEMA_SCENE: (&str, &str) = ("foxglove.SceneUpdate", scene::SCENE_UPDATE_SCHEMA);

/// A description of an observation layout for [`ObsLayoutMeta::description`], e.g.
/// `"0..6 tracking now | 6..12 tracking one step ago | 12..14 target (x', z') | 14..18 last action"`.
pub fn describe_obs_layout(layout: &crate::env::ObsLayout) -> String {
    let r = |r: std::ops::Range<usize>| format!("{}..{}", r.start, r.end);
    format!(
        "{} tracking now | {} tracking one step ago | {} target (x', z') | {} last action \
         [gw_trans, gw_rot, cath_trans, cath_rot]; devices {:?}, {} points each, (x', z') per point",
        r(layout.current()),
        r(layout.previous()),
        r(layout.target()),
        r(layout.action()),
        layout.devices,
        layout.points
    )
}

//! The `/scene` topic: `foxglove.SceneUpdate` messages (JSON) so a demonstration replays in
//! 3D in Foxglove.
//!
//! The schema text, [`SCENE_UPDATE_SCHEMA`], is Foxglove's published JSON Schema for
//! `foxglove.SceneUpdate` (foxglove/schemas, `schemas/jsonschema/SceneUpdate.json`, MIT
//! licence), reproduced unchanged. The serde types here are the subset of it mtnav writes.
//!
//! Units: Foxglove's 3D panel works in metres, so scene positions are the simulation-frame
//! millimetres × 1e-3 ([`MM_TO_M`]), in the frame [`SCENE_FRAME`]. The `/demo/*` topics stay
//! in millimetres.

use serde::{Deserialize, Serialize};

use crate::anatomy::Anatomy;

/// Foxglove's JSON Schema of `foxglove.SceneUpdate`, unchanged.
pub const SCENE_UPDATE_SCHEMA: &str = include_str!("schemas/foxglove.SceneUpdate.json");

/// Frame id of every scene entity (the simulation frame, in metres).
pub const SCENE_FRAME: &str = "mtnav_sim";

/// Scene positions are millimetres × this.
pub const MM_TO_M: f64 = 1e-3;

/// `time` / `duration` of the Foxglove schemas.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    /// A log time in ns as `{sec, nsec}`.
    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: (ns / 1_000_000_000).min(u32::MAX as u64) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// `foxglove.LineType`.
pub const LINE_STRIP: u8 = 0;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinePrimitive {
    /// [`LINE_STRIP`] (0), `LINE_LOOP` (1) or `LINE_LIST` (2).
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vector3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpherePrimitive {
    pub pose: Pose,
    /// Diameter along each axis.
    pub size: Vector3,
    pub color: Color,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

/// `foxglove.SceneEntity` (the primitive lists mtnav does not use are left out; every field
/// of the schema is optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    /// Zero: stays until replaced.
    pub lifetime: Time,
    pub frame_locked: bool,
    #[serde(default)]
    pub metadata: Vec<KeyValuePair>,
    #[serde(default)]
    pub lines: Vec<LinePrimitive>,
    #[serde(default)]
    pub spheres: Vec<SpherePrimitive>,
}

/// `foxglove.SceneUpdate` (no deletions: entities are replaced by id).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneUpdate {
    #[serde(default)]
    pub deletions: Vec<serde_json::Value>,
    pub entities: Vec<SceneEntity>,
}

const VESSEL: Color = Color {
    r: 0.85,
    g: 0.3,
    b: 0.3,
    a: 0.6,
};
const GUIDEWIRE: Color = Color {
    r: 0.2,
    g: 0.6,
    b: 1.0,
    a: 1.0,
};
const CATHETER: Color = Color {
    r: 1.0,
    g: 0.8,
    b: 0.1,
    a: 1.0,
};
const TARGET: Color = Color {
    r: 0.1,
    g: 0.9,
    b: 0.3,
    a: 0.9,
};

fn point(p: &[f64; 3]) -> Vector3 {
    Vector3 {
        x: p[0] * MM_TO_M,
        y: p[1] * MM_TO_M,
        z: p[2] * MM_TO_M,
    }
}

fn strip(points: &[[f64; 3]], thickness_mm: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        kind: LINE_STRIP,
        pose: Pose::default(),
        thickness: thickness_mm * MM_TO_M,
        scale_invariant: false,
        points: points.iter().map(point).collect(),
        color,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn entity(
    id: &str,
    time: Time,
    lines: Vec<LinePrimitive>,
    spheres: Vec<SpherePrimitive>,
) -> SceneEntity {
    SceneEntity {
        timestamp: time,
        frame_id: SCENE_FRAME.to_string(),
        id: id.to_string(),
        lifetime: Time::default(),
        frame_locked: false,
        metadata: Vec::new(),
        lines,
        spheres,
    }
}

fn target_sphere(target_mm: &[f64; 3]) -> SpherePrimitive {
    // Diameter 10 mm: the paper's 5 mm success threshold as a radius.
    let d = 10.0 * MM_TO_M;
    SpherePrimitive {
        pose: Pose {
            position: point(target_mm),
            orientation: Quaternion::default(),
        },
        size: Vector3 { x: d, y: d, z: d },
        color: TARGET,
    }
}

/// The static scene (first `/scene` message): the centreline tree, one line strip per
/// branch (thickness = the branch's mean lumen diameter, so it reads as the vessel), entity
/// id `"vessels"` with each branch's name in the metadata, and the target as a sphere.
pub fn static_scene(anatomy: &Anatomy, target_mm: &[f64; 3], time: Time) -> SceneUpdate {
    let mut lines = Vec::with_capacity(anatomy.branches.len());
    let mut metadata = Vec::new();
    for (i, b) in anatomy.branches.iter().enumerate() {
        let pts: Vec<[f64; 3]> = b.points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let mean_r = if b.radii.is_empty() {
            1.0
        } else {
            b.radii.iter().sum::<f64>() / b.radii.len() as f64
        };
        let mean_r = if mean_r.is_finite() { mean_r } else { 1.0 };
        lines.push(strip(&pts, 2.0 * mean_r, VESSEL));
        metadata.push(KeyValuePair {
            key: format!("line{i}"),
            value: b.name.clone(),
        });
    }
    metadata.push(KeyValuePair {
        key: "anatomy".into(),
        value: anatomy.id.clone(),
    });
    let mut vessels = entity("vessels", time, lines, Vec::new());
    vessels.metadata = metadata;
    let target = entity("target", time, Vec::new(), vec![target_sphere(target_mm)]);
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![vessels, target],
    }
}

/// The per-step scene: both devices as line strips (entity ids `"guidewire"`, `"catheter"`,
/// each replacing the previous step's), drawn with the devices' outer diameters (mm).
pub fn devices_scene(
    guidewire: &[[f64; 3]],
    catheter: &[[f64; 3]],
    diameters_mm: [f64; 2],
    time: Time,
) -> SceneUpdate {
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![
            entity(
                "guidewire",
                time,
                vec![strip(guidewire, diameters_mm[0], GUIDEWIRE)],
                Vec::new(),
            ),
            entity(
                "catheter",
                time,
                vec![strip(catheter, diameters_mm[1], CATHETER)],
                Vec::new(),
            ),
        ],
    }
}

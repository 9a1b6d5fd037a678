//! The learned reward over the 2D anatomy (`mtnav irl show`).
//!
//! Tip positions are sampled every [`MapOptions::step_mm`] along every branch's centreline.
//! For each, an observation is built as the environment would see a device lying on the
//! centreline with its tip there:
//! - tracking points: the tip and the points `k · spacing` (k = 1, 2, …) behind it along the
//!   same branch's centreline — "behind" is the direction towards the insertion point (the
//!   centreline distance from the insertion decreases), clamped at the branch end; with dual
//!   tracking the catheter's points are put on the guidewire's (a catheter right behind the
//!   wire tip);
//! - the previous tracking block equals the current one (a device at rest, as at reset);
//! - the target is the model branch's middle training target (or the one given);
//! - the last action is zero;
//!
//! normalised by the anatomy's [`Normaliser`]. The value drawn is `max_a R̄(s, a)`, the
//! largest centred reward over the 81 actions ([`super::IrlModel::rewards`]): how strongly the
//! model prefers some action at that place (a high value where the demonstrator's behaviour
//! is confidently predicted). The demonstrated guidewire tip paths of the branch are drawn on
//! top.

use crate::anatomy::{Anatomy, Split, Vec3};
use crate::demo::Demo;
use crate::env::{Normaliser, ObsLayout, TargetRef};
use crate::plot::{Line, Markers, Rgb, Scene, Shape, colours};

use super::{IrlError, IrlModel};

/// Options of the reward map.
#[derive(Debug, Clone)]
pub struct MapOptions {
    /// Spacing of the sampled tip positions along the centrelines (mm).
    pub step_mm: f64,
    /// Target in the observation; `None`: the model branch's middle training target.
    pub target: Option<TargetRef>,
    /// Colour classes of the legend.
    pub classes: usize,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            step_mm: 2.0,
            target: None,
            classes: 8,
        }
    }
}

/// One sampled tip position and its value.
#[derive(Debug, Clone)]
pub struct MapSample {
    pub branch: usize,
    /// Image coordinates (mm).
    pub xz: [f64; 2],
    /// `max_a R̄(s, a)`.
    pub value: f64,
}

/// The map's samples and per-branch means.
#[derive(Debug, Clone)]
pub struct RewardMap {
    pub samples: Vec<MapSample>,
    pub target: TargetRef,
    /// Mean value over the samples of each target region's branch: (region, mean).
    pub region_means: Vec<(String, f64)>,
}

/// The observation of a device on the centreline with its tip at arc `s` of `branch`.
#[allow(clippy::too_many_arguments)]
fn observation(
    anatomy: &Anatomy,
    norm: &Normaliser,
    layout: &ObsLayout,
    spacing_mm: f64,
    branch: usize,
    s: f64,
    behind: f64,
    target_n: [f64; 2],
) -> Vec<f32> {
    let b = &anatomy.branches[branch];
    let mut track = Vec::with_capacity(layout.tracking_len());
    for _ in &layout.devices {
        for k in 0..layout.points {
            let pos = b.at_arc(branch, s + behind * k as f64 * spacing_mm);
            let p = anatomy.position(&pos);
            track.extend(norm.apply(anatomy.fluoro.project(&p)));
        }
    }
    let mut obs = Vec::with_capacity(layout.dim());
    obs.extend_from_slice(&track);
    obs.extend_from_slice(&track);
    obs.extend_from_slice(&target_n);
    obs.extend_from_slice(&[0.0; crate::env::ACT_DIM]);
    obs.into_iter().map(|v| v as f32).collect()
}

/// Samples the model's reward along every branch of `anatomy` (module docs). Errors if the
/// model was fitted in another anatomy or its branch/target is not in this one.
pub fn reward_map(
    anatomy: &Anatomy,
    model: &IrlModel,
    opts: &MapOptions,
) -> Result<RewardMap, IrlError> {
    let path = model
        .path
        .clone()
        .unwrap_or_else(|| super::weights_file(&model.meta.branch).into());
    if model.meta.anatomy_id != anatomy.id {
        return Err(IrlError::EnvMismatch {
            path,
            field: "anatomy".into(),
            model: model.meta.anatomy_id.clone(),
            env: anatomy.id.clone(),
        });
    }
    let o = &model.meta.observation;
    let layout = ObsLayout::new(o.tracking, o.tracking_points);
    let target = match &opts.target {
        Some(t) => t.clone(),
        None => {
            let region =
                anatomy
                    .region(&model.meta.branch)
                    .ok_or_else(|| IrlError::EnvMismatch {
                        path: path.clone(),
                        field: "branch".into(),
                        model: model.meta.branch.clone(),
                        env: format!("anatomy `{}` without that target region", anatomy.id),
                    })?;
            let n = region.split(Split::Train).count();
            TargetRef::new(&model.meta.branch, Split::Train, n / 2)
        }
    };
    let (_, t) = target.resolve(anatomy).map_err(|e| IrlError::Config {
        field: "target".into(),
        cause: e.to_string(),
    })?;
    let norm = Normaliser::new(anatomy);
    let target_n = norm.apply(anatomy.fluoro.project(&t.point));
    let field = anatomy.distance_field(anatomy.insertion.pos);
    let step = if opts.step_mm.is_finite() && opts.step_mm > 0.1 {
        opts.step_mm
    } else {
        2.0
    };
    let mut samples = Vec::new();
    for (bi, b) in anatomy.branches.iter().enumerate() {
        let len = b.length();
        let n = (len / step).floor() as usize;
        for k in 0..=n {
            let s = k as f64 * step;
            let d = |ds: f64| field.path_length(&anatomy.branches, &b.at_arc(bi, s + ds));
            let (dm, dp) = (d(-1.0), d(1.0));
            // Towards the insertion: the side whose centreline distance is smaller.
            let behind = if dp < dm { 1.0 } else { -1.0 };
            let obs = observation(
                anatomy,
                &norm,
                &layout,
                o.tracking_spacing_mm,
                bi,
                s,
                behind,
                target_n,
            );
            let Some(r) = model.rewards(&obs) else {
                continue;
            };
            let value = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let p: Vec3 = anatomy.position(&b.at_arc(bi, s));
            samples.push(MapSample {
                branch: bi,
                xz: anatomy.fluoro.project(&p),
                value,
            });
        }
    }
    let region_means = anatomy
        .regions
        .iter()
        .map(|r| {
            let v: Vec<f64> = samples
                .iter()
                .filter(|m| m.branch == r.branch)
                .map(|m| m.value)
                .collect();
            (
                r.name.clone(),
                v.iter().sum::<f64>() / v.len().max(1) as f64,
            )
        })
        .collect();
    Ok(RewardMap {
        samples,
        target,
        region_means,
    })
}

/// Viridis at `t ∈ [0, 1]` (8 anchor colours, linear in between).
pub fn viridis(t: f64) -> Rgb {
    const C: [Rgb; 8] = [
        (68, 1, 84),
        (70, 50, 126),
        (54, 92, 141),
        (39, 127, 142),
        (31, 161, 135),
        (74, 193, 109),
        (160, 218, 57),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    } * (C.len() - 1) as f64;
    let i = (t.floor() as usize).min(C.len() - 2);
    let f = t - i as f64;
    let mix = |a: u8, b: u8| (f64::from(a) * (1.0 - f) + f64::from(b) * f).round() as u8;
    (
        mix(C[i].0, C[i + 1].0),
        mix(C[i].1, C[i + 1].1),
        mix(C[i].2, C[i + 1].2),
    )
}

/// The figure: anatomy, the map's samples as coloured dots (one legend class per value
/// range), the branch's demonstrated guidewire tip paths and the target.
pub fn map_scene(anatomy: &Anatomy, model: &IrlModel, map: &RewardMap, demos: &[Demo]) -> Scene {
    let mut scene = Scene::anatomy(anatomy);
    scene.title = format!(
        "IRL reward ({}): max over actions of R(s,a)",
        model.meta.branch.to_uppercase()
    );
    let (lo, hi) = map
        .samples
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), m| {
            (a.min(m.value), b.max(m.value))
        });
    let classes = 8usize;
    let span = (hi - lo).max(1e-9);
    for c in 0..classes {
        let (a, b) = (
            lo + span * c as f64 / classes as f64,
            lo + span * (c + 1) as f64 / classes as f64,
        );
        let pts: Vec<[f64; 2]> = map
            .samples
            .iter()
            .filter(|m| {
                let k = (((m.value - lo) / span) * classes as f64).floor() as usize;
                k.min(classes - 1) == c
            })
            .map(|m| m.xz)
            .collect();
        scene.markers.push(Markers {
            points: pts,
            colour: viridis((c as f64 + 0.5) / classes as f64),
            size_px: 3,
            shape: Shape::Dot,
            label: Some(format!("R {a:.2} .. {b:.2}")),
        });
    }
    let mut first = true;
    for d in demos.iter().filter(|d| d.meta.branch == model.meta.branch) {
        let pts: Vec<[f64; 2]> = d
            .steps
            .iter()
            .filter_map(|s| s.guidewire_nodes.last())
            .map(|p| anatomy.fluoro.project(&Vec3::from(*p)))
            .collect();
        scene.lines.push(Line {
            points: pts,
            colour: colours::CATHETER,
            width_px: 1,
            label: first.then(|| {
                format!(
                    "demonstrated guidewire tip paths ({})",
                    model.meta.branch.to_uppercase()
                )
            }),
        });
        first = false;
    }
    if let Ok((_, t)) = map.target.resolve(anatomy) {
        scene.markers.push(Markers {
            points: vec![anatomy.fluoro.project(&t.point)],
            colour: colours::TEST,
            size_px: 7,
            shape: Shape::Cross,
            label: Some(format!("target in the observation ({})", map.target)),
        });
    }
    scene
}

//! Paper Fig. 3: guidewire and catheter tip trajectories to one held-out LICA target on the
//! projected anatomy (the `Scene` of `mtnav sim run --plot`), with the catheter's final
//! position highlighted. The demonstrator is the scripted expert (`crate::scripted`) driven
//! on that held-out target; the agents' paths come from their best evaluation.

use std::path::Path;

use super::ReportError;
use super::runs::TipPaths;
use crate::anatomy::Anatomy;
use crate::env::{MtEnv, TargetRef};
use crate::plot::{self, Line, Markers, Scene, Shape, colours};

/// The scripted expert's tip paths to `target` (x', z') (mm).
pub fn demonstrator(env: &mut MtEnv, target: &TargetRef) -> Result<TipPaths, ReportError> {
    let ep = crate::scripted::run_episode(env, target, 0)?;
    let fl = &env.anatomy().fluoro;
    Ok(TipPaths {
        guidewire: ep.tips.iter().map(|t| fl.project(&t[0])).collect(),
        catheter: ep.tips.iter().map(|t| fl.project(&t[1])).collect(),
        success: ep.info.success,
    })
}

/// Draws `tips` to `target` over the anatomy and writes `path` (.png or .svg).
pub fn save(
    anatomy: &Anatomy,
    target: &TargetRef,
    title: &str,
    tips: &TipPaths,
    path: &Path,
) -> Result<(), ReportError> {
    let mut scene = Scene::anatomy(anatomy);
    scene.title = title.to_string();
    // The catheter first and wider, so the wire inside it stays visible.
    for (pts, c, name, width) in [
        (&tips.catheter, colours::CATHETER, "catheter tip", 3),
        (&tips.guidewire, colours::GUIDEWIRE, "guidewire tip", 2),
    ] {
        scene.lines.push(Line {
            points: pts.clone(),
            colour: c,
            width_px: width,
            label: Some(name.into()),
        });
    }
    if let Some(last) = tips.catheter.last() {
        scene.markers.push(Markers {
            points: vec![*last],
            colour: colours::CATHETER,
            size_px: 9,
            shape: Shape::Dot,
            label: Some("catheter final position".into()),
        });
    }
    if let Ok((_, t)) = target.resolve(anatomy) {
        scene.markers.push(Markers {
            points: vec![anatomy.fluoro.project(&t.point)],
            colour: colours::TEST,
            size_px: 7,
            shape: Shape::Cross,
            label: Some(format!("target {target}")),
        });
    }
    plot::save(&scene, path, 1100)?;
    Ok(())
}

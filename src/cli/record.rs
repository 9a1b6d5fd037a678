//! `mtnav record` and `mtnav demos`.

use std::path::Path;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use mtnav::demo::{self, Demonstrator};
use mtnav::env::{EnvConfig, MtEnv, Tracking};
use mtnav::plot::{self, Line, Markers, Scene, Shape, colours};
use mtnav::record::{self, App, Outcome, Session};
use mtnav::scripted::ATTEMPTS;

/// Options of `mtnav record`.
pub struct RecordArgs<'a> {
    pub env: &'a Path,
    pub branch: &'a str,
    pub target: usize,
    pub stride: usize,
    pub out: &'a Path,
    pub auto: bool,
    pub count: usize,
    pub tracking: Option<Tracking>,
}

pub fn record(a: &RecordArgs) -> anyhow::Result<()> {
    let mut cfg = EnvConfig::load(a.env)?;
    if let Some(t) = a.tracking {
        cfg.tracking = t;
    }
    let env = MtEnv::from_config(cfg)?;
    if env.anatomy().region(a.branch).is_none() {
        let names: Vec<&str> = env
            .anatomy()
            .regions
            .iter()
            .map(|r| r.name.as_str())
            .collect();
        anyhow::bail!(
            "unknown branch `{}` (this anatomy has: {})",
            a.branch,
            names.join(", ")
        );
    }
    if !a.auto {
        record::terminal::check()?;
    }
    let who = if a.auto {
        Demonstrator::Scripted
    } else {
        Demonstrator::Human
    };
    let session = Session::new(env, a.branch, a.target, a.stride, a.out, who)?;
    if a.auto {
        return record_auto(session, a.count);
    }
    let app = record::terminal::run(App::new(session, a.count))?;
    let mut session = app.session;
    let unfinished = session.close("quit")?;
    outln!(
        "kept {} demonstration(s) in {}",
        session.kept().len(),
        a.out.display()
    )?;
    for p in session.kept() {
        outln!("  {}", p.display())?;
    }
    if let Some(p) = unfinished {
        outln!("  {} (unfinished, marked incomplete)", p.display())?;
    }
    Ok(())
}

/// Scripted demonstrations: up to [`ATTEMPTS`] attempts per target, each with other expert
/// parameters ([`mtnav::scripted::ScriptedParams::varied`]); an unsuccessful one
/// is discarded.
fn record_auto(mut session: Session, count: usize) -> anyhow::Result<()> {
    let bar = ProgressBar::new(count as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} demos  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut kept = 0;
    let mut skipped = Vec::new();
    let mut visited = 0;
    while kept < count && visited < 3 * count.max(1) {
        visited += 1;
        let target = session.target().clone();
        bar.set_message(format!("target {target}"));
        let mut done = false;
        for attempt in 0..ATTEMPTS {
            match record::auto::drive_one(&mut session, attempt)? {
                Outcome::Reached => {
                    let path = session.keep()?;
                    let steps = demo::read_demo(&path).map(|d| d.summary.steps).unwrap_or(0);
                    bar.suspend(|| {
                        outln!(
                            "  {target}: reached in {steps} steps (attempt {}) -> {}",
                            attempt + 1,
                            path.display()
                        )
                    })?;
                    kept += 1;
                    bar.inc(1);
                    done = true;
                    break;
                }
                other => {
                    bar.suspend(|| {
                        outln!(
                            "  {target}: {other:?} (attempt {}); discarded, retrying",
                            attempt + 1
                        )
                    })?;
                    session.discard()?;
                }
            }
        }
        if !done {
            skipped.push(target.to_string());
            session.skip()?;
        }
    }
    session.close("finished")?;
    bar.finish_and_clear();
    outln!("{kept} scripted demonstration(s) kept")?;
    if !skipped.is_empty() {
        outln!(
            "not reached after {ATTEMPTS} attempts (skipped): {}",
            skipped.join(", ")
        )?;
    }
    Ok(())
}

/// `mtnav demos ls DIR`: one row per demonstration; unreadable files are listed as warnings.
pub fn ls(dir: &Path) -> anyhow::Result<()> {
    if !dir.is_dir() {
        anyhow::bail!("{}: not a directory", dir.display());
    }
    let (demos, failures) = demo::read_dir(dir);
    let rows: Vec<[String; 7]> = demos.iter().map(|d| demo::summary_row(d).cells()).collect();
    let headers = demo::DemoRow::HEADERS;
    let widths: Vec<usize> = (0..7)
        .map(|c| {
            rows.iter()
                .map(|r| r[c].chars().count())
                .chain([headers[c].len()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let line = |cells: Vec<String>| {
        cells
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c:<w$}"))
            .collect::<Vec<_>>()
            .join("  ")
    };
    outln!("{}", line(headers.iter().map(|s| s.to_string()).collect()))?;
    for r in &rows {
        outln!("{}", line(r.to_vec()))?;
    }
    outln!("{} demonstration(s)", rows.len())?;
    for (p, e) in &failures {
        errln!("warning: skipped {}: {e}", p.display())?;
    }
    Ok(())
}

/// `mtnav demos plot FILE --out x.png`: both tips' 2D paths over the anatomy (Fig. 3a).
pub fn plot_demo(file: &Path, out: &Path, env_config: &Path) -> anyhow::Result<()> {
    plot::check_format(out).context("--out")?;
    let d = demo::read_demo(file)?;
    let cfg = EnvConfig::load(env_config)?;
    let anatomy = mtnav::anatomy::Anatomy::load(&cfg.anatomy)?;
    if anatomy.id != d.meta.anatomy_id {
        anyhow::bail!(
            "{}: recorded in anatomy `{}`, but {} loads `{}`",
            file.display(),
            d.meta.anatomy_id,
            env_config.display(),
            anatomy.id
        );
    }
    let f = &anatomy.fluoro;
    let tip = |nodes: &Vec<[f64; 3]>| {
        nodes
            .last()
            .map(|p| f.project(&mtnav::anatomy::Vec3::from(*p)))
    };
    let wire: Vec<[f64; 2]> = d
        .steps
        .iter()
        .filter_map(|s| tip(&s.guidewire_nodes))
        .collect();
    let cath: Vec<[f64; 2]> = d
        .steps
        .iter()
        .filter_map(|s| tip(&s.catheter_nodes))
        .collect();
    let mut scene = Scene::anatomy(&anatomy);
    scene.title = format!(
        "{} target {} ({}): {} steps, {}",
        d.meta.branch.to_uppercase(),
        d.meta.target_index,
        d.meta.demonstrator,
        d.summary.steps,
        if d.summary.success {
            "reached"
        } else {
            "not reached"
        }
    );
    scene.lines.push(Line {
        points: cath,
        colour: colours::CATHETER,
        width_px: 2,
        label: Some("catheter tip".into()),
    });
    scene.lines.push(Line {
        points: wire,
        colour: colours::GUIDEWIRE,
        width_px: 2,
        label: Some("guidewire tip".into()),
    });
    if let Some(last) = d.steps.last() {
        scene.markers.push(Markers {
            points: tip(&last.catheter_nodes).into_iter().collect(),
            colour: colours::CATHETER,
            size_px: 6,
            shape: Shape::Dot,
            label: Some("catheter final tip".into()),
        });
    }
    let t = mtnav::anatomy::Vec3::from(d.meta.target_mm);
    scene.markers.push(Markers {
        points: vec![f.project(&t)],
        colour: colours::TEST,
        size_px: 6,
        shape: Shape::Cross,
        label: Some("target".into()),
    });
    plot::save(&scene, out, 1100).with_context(|| format!("writing {}", out.display()))?;
    outln!("wrote {}", out.display())?;
    Ok(())
}

//! Where the evaluation episodes of a training run end: for each episode of a trajectories
//! file (`runs/NAME/trajectories/eval-STEP.csv`), the branch holding the final guidewire and
//! catheter tips and whether the target was reached — to tell wrong-branch failures from
//! stalls short of the target (`mtnav report` gives the failed episodes' tally per
//! configuration). Episodes in another anatomy than kcl-mt (the `anatomy` column of a run
//! over anatomy sets) are snapped onto `RUN/anatomies/ID/ID.toml`.
//!
//! `cargo run --release --example eval_endpoints -- runs/NAME/trajectories/eval-STEP.csv`

use std::path::Path;

use mtnav::anatomy::Anatomy;
use mtnav::report::endpoints::{self, BranchNamer, FailureEnds};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: eval_endpoints TRAJECTORIES.csv")?;
    let kcl = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml"))?;
    // trajectories/eval-STEP.csv -> the run directory.
    let run = Path::new(&path)
        .parent()
        .and_then(Path::parent)
        .ok_or_else(|| format!("{path}: not inside a run directory"))?;
    let mut namer = BranchNamer::new(&kcl);
    let mut tally = FailureEnds::default();
    for e in endpoints::read(Path::new(&path))? {
        let (g, c) = namer.name(run, &e)?;
        println!(
            "{:3} {:16} {:12} success {}  guidewire tip in {g:16} catheter tip in {c}",
            e.episode,
            e.anatomy.as_deref().unwrap_or(&kcl.id),
            e.target,
            e.success as u8
        );
        tally.add(&e, &g);
    }
    println!("\nfailed episodes by final guidewire branch:");
    for line in tally.lines() {
        println!("  {line}");
    }
    Ok(())
}

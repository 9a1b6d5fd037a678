//! Where the evaluation episodes of a training run end: for each episode of a trajectories
//! file (`runs/NAME/trajectories/eval-STEP.csv`), the branch holding the final guidewire and
//! catheter tips and whether the target was reached — to tell wrong-branch failures from
//! stalls short of the target. Episodes in another anatomy than kcl-mt (the `anatomy` column
//! of a run over anatomy sets) are snapped onto `RUN/anatomies/ID/ID.toml`.
//!
//! `cargo run --release --example eval_endpoints -- runs/NAME/trajectories/eval-STEP.csv`

use std::collections::BTreeMap;
use std::path::Path;

use mtnav::anatomy::{Anatomy, Vec3};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: eval_endpoints TRAJECTORIES.csv")?;
    let kcl = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml"))?;
    // trajectories/eval-STEP.csv -> the run directory.
    let run = Path::new(&path).parent().and_then(Path::parent);
    let mut anatomies: BTreeMap<String, Anatomy> = BTreeMap::new();
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: cannot read: {e}"))?;
    // episode -> (target, success, last row's tips, anatomy id)
    let mut last: BTreeMap<usize, (String, String, Vec3, Vec3, String)> = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 10 {
            return Err(format!("{path}:{}: expected at least 10 columns", i + 1).into());
        }
        let num = |k: usize| -> Result<f64, String> {
            f[k].parse::<f64>()
                .map_err(|_| format!("{path}:{}: column {} is not a number", i + 1, k + 1))
        };
        let ep: usize = f[0]
            .parse()
            .map_err(|_| format!("{path}:{}: bad episode", i + 1))?;
        let gw = Vec3::new(num(4)?, num(5)?, num(6)?);
        let cath = Vec3::new(num(7)?, num(8)?, num(9)?);
        let id = f.get(14).map_or(kcl.id.clone(), |s| s.to_string());
        if id != kcl.id && !anatomies.contains_key(&id) {
            let toml = run
                .map(|r| r.join("anatomies").join(&id).join(format!("{id}.toml")))
                .ok_or_else(|| format!("{path}: no run directory for anatomy {id}"))?;
            anatomies.insert(id.clone(), Anatomy::load(&toml)?);
        }
        last.insert(ep, (f[1].to_string(), f[2].to_string(), gw, cath, id));
    }
    let mut tally: BTreeMap<String, usize> = BTreeMap::new();
    for (ep, (target, success, gw, cath, id)) in &last {
        let anatomy = anatomies.get(id).unwrap_or(&kcl);
        let name = |p: &Vec3| anatomy.branches[anatomy.snap(p).branch].name.clone();
        let (g, c) = (name(gw), name(cath));
        println!(
            "{ep:3} {id:16} {target:12} success {success}  guidewire tip in {g:16} catheter tip in {c}"
        );
        *tally
            .entry(format!(
                "{} {}",
                &target[..4],
                if success == "1" {
                    "reached".to_string()
                } else {
                    g
                }
            ))
            .or_default() += 1;
    }
    println!("\nfinal guidewire branch of each side's episodes:");
    for (k, n) in tally {
        println!("  {k}: {n}");
    }
    Ok(())
}

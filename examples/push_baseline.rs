//! A blind baseline over the held-out targets: both devices pushed with a constant action
//! (default: full speed forward, no rotation). A trained policy must beat it; in kcl-mt the
//! blind push follows the first branch off the arch (left subclavian → vertebral) instead of
//! turning into a carotid.
//!
//! `cargo run --release --example push_baseline -- [GW_TRANS GW_ROT CATH_TRANS CATH_ROT]`
//! (normalised actions in [−1, 1]).

use std::path::Path;

use mtnav::anatomy::Split;
use mtnav::env::{MtEnv, list_targets};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse::<f64>())
        .collect::<Result<_, _>>()?;
    let a = match args.len() {
        0 => [1.0, 0.0, 1.0, 0.0],
        4 => [args[0], args[1], args[2], args[3]],
        n => return Err(format!("expected 0 or 4 action values, got {n}").into()),
    };
    let mut env = MtEnv::load(Path::new("configs/env.toml"))?;
    let targets = list_targets(env.anatomy(), Split::Test);
    let t0 = std::time::Instant::now();
    let (mut steps, mut successes, mut ratio) = (0usize, 0usize, 0.0);
    println!("action {a:?}");
    for t in &targets {
        env.reset_to(t, 0)?;
        while !env.is_done() {
            env.step_checked(&a)?;
        }
        let i = env.info();
        let tip = mtnav::anatomy::Vec3::from(i.guidewire_tip);
        let at = &env.anatomy().branches[env.anatomy().snap(&tip).branch].name;
        println!(
            "{t}: success {} in {} steps, path ratio {:.1} %, guidewire tip in {at}",
            i.success,
            i.steps,
            100.0 * i.path_ratio
        );
        steps += i.steps;
        successes += i.success as usize;
        ratio += i.path_ratio;
    }
    let n = targets.len();
    println!(
        "success {:.0} %, mean path ratio {:.1} % over {n} held-out targets ({:.0} control steps/s)",
        100.0 * successes as f64 / n as f64,
        100.0 * ratio / n as f64,
        steps as f64 / t0.elapsed().as_secs_f64()
    );
    Ok(())
}

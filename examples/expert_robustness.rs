//! How robust the scripted expert is on the env config's anatomy: drives it to a branch's
//! targets with its speeds either continuous (as in `mtnav sim bench` and the training's
//! expert replay) or snapped to the 81-action set (as `mtnav record --auto` records them),
//! optionally with Gaussian noise on the first actions and with the parameters of a given
//! retry attempt (`ScriptedParams::varied`), and prints how many episodes reached.
//!
//! `cargo run --release --example expert_robustness -- [snap|cont] [lica|rica] [train|test]
//! [--env FILE] [--attempt K] [--noise SD --noise-steps N --seeds S] [--lead-min MM
//! --lead-max MM --look-ahead MM --retract MM --backoff MM --junction-wait STEPS --cath-off MM
//! --pull-back-loops 0|1 --aim-past-ostium 0|1 --hold-engaged-catheter 0|1 --twisting-catheter 0|1]
//! [--trace [--trace-every N]]` (the last eleven override
//! the attempt's parameters; --trace prints the devices and the expert's state every N = 10
//! steps)
//!
//! Without noise every target of the split is driven once (training targets: every other
//! one, as `record` visits them). With noise, seed s drives every fourth target starting at
//! s mod 4 (5 per seed), the noise drawn from s.

use std::path::Path;

use mtnav::anatomy::{Split, Vec3};
use mtnav::env::{MtEnv, list_targets};
use mtnav::scripted::{ScriptedController, ScriptedParams};
use mtnav::sim::DeviceId;
use rand::{Rng, SeedableRng};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str, default: f64| -> Result<f64, String> {
        match args.iter().position(|a| a == name) {
            Some(i) => args
                .get(i + 1)
                .ok_or(format!("{name} needs a value"))?
                .parse()
                .map_err(|e| format!("{name}: {e}")),
            None => Ok(default),
        }
    };
    let snap = args.first().is_none_or(|s| s == "snap");
    let branch = args.get(1).cloned().unwrap_or_else(|| "lica".into());
    let split = if args.get(2).is_none_or(|s| s == "train") {
        Split::Train
    } else {
        Split::Test
    };
    let attempt = flag("--attempt", 0.0)? as u32;
    let noise = flag("--noise", 0.0)?;
    let noise_steps = flag("--noise-steps", 20.0)? as usize;
    let seeds = if noise > 0.0 {
        flag("--seeds", 8.0)? as u64
    } else {
        1
    };
    let mut params = ScriptedParams::varied(attempt);
    params.lead_min_mm = flag("--lead-min", params.lead_min_mm)?;
    params.lead_max_mm = flag("--lead-max", params.lead_max_mm)?;
    params.look_ahead_mm = flag("--look-ahead", params.look_ahead_mm)?;
    params.retract_mm = flag("--retract", params.retract_mm)?;
    params.backoff_mm = flag("--backoff", params.backoff_mm)?;
    params.junction_wait = flag("--junction-wait", params.junction_wait as f64)? as u32;
    params.catheter_off_mm = flag("--cath-off", params.catheter_off_mm)?;
    params.pull_back_loops = flag("--pull-back-loops", params.pull_back_loops as u8 as f64)? > 0.0;
    params.aim_past_ostium = flag("--aim-past-ostium", params.aim_past_ostium as u8 as f64)? > 0.0;
    params.hold_engaged_catheter = flag(
        "--hold-engaged-catheter",
        params.hold_engaged_catheter as u8 as f64,
    )? > 0.0;
    if let Some(i) = args.iter().position(|a| a == "--twisting-catheter") {
        params.twisting_catheter =
            Some(args.get(i + 1).ok_or("--twisting-catheter needs 0 or 1")? != "0");
    }
    let env_path = match args.iter().position(|a| a == "--env") {
        Some(i) => args.get(i + 1).ok_or("--env needs a value")?.clone(),
        None => "configs/env.toml".into(),
    };
    let trace = args.iter().any(|a| a == "--trace");
    let trace_every = flag("--trace-every", 10.0)?.max(1.0) as usize;
    let mut env = MtEnv::load(Path::new(&env_path))?;
    let anatomy = env.anatomy().clone();
    let (mut reached, mut episodes) = (0, 0);
    for seed in 0..seeds {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        for t in list_targets(&anatomy, split) {
            let picked = if noise > 0.0 {
                t.index % 4 == (seed % 4) as usize
            } else {
                split == Split::Test || t.index % 2 == 0
            };
            if !t.to_string().starts_with(&branch) || !picked {
                continue;
            }
            env.reset_to(&t, seed)?;
            let (_, target) = t.resolve(&anatomy)?;
            let mut ctl = ScriptedController::new(&anatomy, target.pos, params);
            let mut steps = 0;
            let info = loop {
                let mut a = ctl.act_normalised(&anatomy, env.sim());
                if noise > 0.0 && steps < noise_steps {
                    for x in a.iter_mut() {
                        let e: f64 = noise * rng.sample::<f64, _>(rand_distr::StandardNormal);
                        *x = (*x + e).clamp(-1.0, 1.0);
                    }
                }
                if snap {
                    a = mtnav::demo::action(mtnav::demo::nearest(&a));
                }
                let tr = env.step_checked(&a)?;
                steps += 1;
                if trace && steps % trace_every == 0 {
                    let sim = env.sim();
                    let name = |d| {
                        let p = sim.tip(d);
                        let q = anatomy.snap(&p);
                        format!("{} @{:.0}", anatomy.branches[q.branch].name, p.z)
                    };
                    println!(
                        "  step {steps}: wire {:.0} mm in, tip {}; catheter {:.0} mm in, tip {}; action {:?}; {}",
                        sim.inserted(DeviceId::Guidewire),
                        name(DeviceId::Guidewire),
                        sim.inserted(DeviceId::Catheter),
                        name(DeviceId::Catheter),
                        a.map(|x| (x * 100.0).round() / 100.0),
                        ctl.state()
                    );
                }
                if tr.terminated || tr.truncated {
                    break tr.info;
                }
            };
            episodes += 1;
            reached += info.success as usize;
            let tip = Vec3::from(info.guidewire_tip);
            println!(
                "{t} seed {seed}: {} in {steps} steps, ends in {}",
                if info.success {
                    "reached"
                } else {
                    "not reached"
                },
                anatomy.branches[anatomy.snap(&tip).branch].name
            );
        }
    }
    println!(
        "{} expert, {branch} {split:?}, attempt {attempt}, noise {noise} on the first {noise_steps} actions: {reached}/{episodes} reached ({params:?})",
        if snap { "snapped" } else { "continuous" }
    );
    Ok(())
}

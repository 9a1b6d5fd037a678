//! The scripted expert under rounding-size perturbations (1e-6 noise on every normalised
//! action, as `mtnav sim bench --perturbed` applies): with `hold_engaged_catheter` its LICA
//! approach on kcl-mt no longer depends on one chaotic trajectory, and with the torsion model
//! the catheter's twisting tip is steered (`ScriptedParams::twisting_catheter`).

use std::path::Path;

use mtnav::anatomy::Split;
use mtnav::env::{MtEnv, list_targets};
use mtnav::scripted::{ScriptedParams, run_episode_with};
use mtnav::sim::DeviceId;

#[test]
fn a_held_engaged_catheter_reaches_lica_targets_under_rounding_size_noise() {
    let mut env = MtEnv::load(Path::new("configs/env.toml")).unwrap();
    let targets: Vec<_> = list_targets(env.anatomy(), Split::Test)
        .into_iter()
        .filter(|t| t.to_string().starts_with("lica"))
        .collect();
    let params = ScriptedParams {
        hold_engaged_catheter: true,
        ..Default::default()
    };
    let mut reached = 0;
    for (k, t) in targets.iter().enumerate() {
        // The seeds of `sim bench --perturbed`'s first pass (pass · 20 + target index).
        let ep = run_episode_with(&mut env, t, 20 + k as u64, 1e-6, params, &mut |_| {}).unwrap();
        assert!(ep.info.sim_error.is_none(), "{t}: {:?}", ep.info.sim_error);
        reached += usize::from(ep.info.success);
    }
    println!(
        "held engaged catheter: {reached}/{} LICA targets reached",
        targets.len()
    );
    // Measured 10/10 here (without the hold 8/10), 49/50 over five such passes (27/50).
    assert!(reached >= 9, "{reached}/{} reached", targets.len());
}

#[test]
fn the_expert_steers_a_twisting_catheter_under_rounding_size_noise() {
    let rigid = MtEnv::load(Path::new("configs/env.toml")).unwrap();
    let mut sim = rigid.sim().config().clone();
    sim.torsion = true;
    let mut env = MtEnv::new(
        rigid.config().clone(),
        rigid.anatomy().clone(),
        rigid.lumen().clone(),
        rigid.sim().device(DeviceId::Guidewire).clone(),
        rigid.sim().device(DeviceId::Catheter).clone(),
        sim,
    )
    .unwrap();
    let targets = list_targets(env.anatomy(), Split::Test);
    let (mut reached, mut steps, mut unconverged) = (0, 0, 0);
    for (k, t) in targets.iter().enumerate() {
        // The first pass of `sim bench --perturbed` (seed pass · 20 + target index).
        let ep = run_episode_with(
            &mut env,
            t,
            20 + k as u64,
            1e-6,
            ScriptedParams::default(),
            &mut |_| {},
        )
        .unwrap();
        assert!(ep.info.sim_error.is_none(), "{t}: {:?}", ep.info.sim_error);
        reached += usize::from(ep.info.success);
        steps += ep.info.steps;
        unconverged += ep.info.unconverged_substeps;
    }
    println!(
        "torsion, twisting catheter: {reached}/{} targets reached; {unconverged} substeps not in equilibrium over {steps} control steps",
        targets.len()
    );
    // Measured 20/20 on this pass (97/100 over the five of `sim bench --perturbed 5`); with
    // `twisting_catheter: Some(false)`, the expert before it, 10/20.
    assert!(reached >= 16, "{reached}/{} reached", targets.len());
    // 67 substeps of 3,223 steps measured (2.1 %; the rigid model's bench: 0).
    assert!(
        unconverged * 20 <= steps,
        "{unconverged} unconverged substeps in {steps} steps"
    );
}

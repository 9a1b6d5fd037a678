//! `mtnav bench nn`: SAC update and training-loop throughput (owned by the nn/rl work).

use std::path::Path;

use anyhow::Context;
use mtnav::rl::SacConfig;

/// SAC config whose defaults the benchmark uses (network sizes are fixed by the benchmark).
pub const SAC_CONFIG: &str = "configs/sac.toml";

/// Runs the nn/SAC benchmark and prints its figures (`--json`: one object with keys
/// `sac_update_us`, `sac_lstm_update_us`, `train_steps_per_second`,
/// `train_steps_per_second_utd_0_05`, `cores`, `lstm_setting`).
pub fn run(json: bool) -> anyhow::Result<()> {
    let path = Path::new(SAC_CONFIG);
    let cfg = if path.exists() {
        SacConfig::load(path).with_context(|| format!("loading {SAC_CONFIG}"))?
    } else {
        SacConfig::default()
    };
    if cfg!(debug_assertions) && !json {
        errln!("warning: debug build; run `cargo run --release -- bench nn` for real figures")?;
    }
    let r = mtnav::rl::bench::run(&cfg);
    if json {
        outln!("{}", serde_json::to_string(&r)?)?;
    } else {
        outln!(
            "SAC update, MLP [256, 256], batch 256:   {:>9.0} µs",
            r.sac_update_us
        )?;
        outln!("SAC update, {}:", r.lstm_setting)?;
        outln!(
            "                                          {:>9.0} µs",
            r.sac_lstm_update_us
        )?;
        outln!(
            "Pendulum training loop (MLP, UTD 1):      {:>9.0} steps/s",
            r.train_steps_per_second
        )?;
        outln!(
            "Pendulum training loop (MLP, UTD 0.05):   {:>9.0} steps/s (stEVE's 1 update per 20 steps)",
            r.train_steps_per_second_utd_0_05
        )?;
        outln!("(single thread; machine has {} logical cores)", r.cores)?;
    }
    Ok(())
}

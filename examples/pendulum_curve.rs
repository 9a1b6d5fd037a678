//! Pendulum-v1 learning curve for SAC, written as CSV (`step,mean_return,std_return`).
//!
//! ```text
//! cargo run --release --example pendulum_curve -- [--embedder mlp|lstm] [--no-velocity]
//!     [--steps N] [--seed S] [--config configs/sac.toml] [--out FILE.csv]
//! ```
//! `--embedder lstm` uses the windowed setting of `mtnav::rl::bench::lstm_bench_config`
//! (LSTM 64, 32 windows × (8 burn-in + 8 trained)). Evaluation: 10 deterministic episodes
//! (seeds 1_000_000..) every `eval_every` steps.

use std::path::PathBuf;

use anyhow::{Context, bail};
use mtnav::rl::bench::{lstm_bench_config, pendulum_curve};
use mtnav::rl::{EmbedderKind, SacConfig};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut embedder, mut no_vel, mut steps, mut seed) = ("mlp".to_string(), false, None, None);
    let mut config = PathBuf::from("configs/sac.toml");
    let mut out: Option<PathBuf> = None;
    let mut eval_every = 1_000u64;
    while let Some(a) = args.next() {
        let mut val = || args.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--embedder" => embedder = val()?,
            "--no-velocity" => no_vel = true,
            "--steps" => steps = Some(val()?.parse::<u64>()?),
            "--seed" => seed = Some(val()?.parse::<u64>()?),
            "--config" => config = PathBuf::from(val()?),
            "--out" => out = Some(PathBuf::from(val()?)),
            "--eval-every" => eval_every = val()?.parse()?,
            other => bail!("unknown argument {other}"),
        }
    }
    let base = SacConfig::load(&config)?;
    let mut cfg = match embedder.as_str() {
        "mlp" => SacConfig {
            embedder: EmbedderKind::Mlp,
            ..base
        },
        "lstm" => lstm_bench_config(&base),
        other => bail!("--embedder must be mlp or lstm, not {other}"),
    };
    cfg.eval_every = eval_every;
    if let Some(s) = steps {
        cfg.total_steps = s;
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    let t = std::time::Instant::now();
    let curve = pendulum_curve(&cfg, no_vel, 10);
    let mut csv = String::from("step,mean_return,std_return\n");
    for p in &curve {
        csv.push_str(&format!(
            "{},{:.2},{:.2}\n",
            p.step, p.mean_return, p.std_return
        ));
    }
    eprintln!(
        "embedder={embedder} no_velocity={no_vel} seed={} steps={} wall={:.0}s final={:.1}",
        cfg.seed,
        cfg.total_steps,
        t.elapsed().as_secs_f64(),
        curve.last().map_or(f64::NAN, |p| p.mean_return)
    );
    match out {
        Some(p) => mtnav::nn::io::write_atomic(&p, csv.as_bytes())?,
        None => print!("{csv}"),
    }
    Ok(())
}

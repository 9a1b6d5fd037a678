//! `mtnav report`: wiring of `mtnav::report`.

use std::path::Path;

use mtnav::report::{self, ReportOptions};

/// Options of `mtnav report`.
pub struct ReportArgs<'a> {
    pub runs: &'a Path,
    pub out: &'a Path,
    pub env: &'a Path,
    pub format: &'a str,
    pub target: &'a str,
    pub quick: bool,
}

pub fn run(a: &ReportArgs) -> anyhow::Result<()> {
    let out = report::write(&ReportOptions {
        runs_dir: a.runs.to_path_buf(),
        out_dir: a.out.to_path_buf(),
        env_config: a.env.to_path_buf(),
        format: a.format.to_string(),
        target: a.target.parse()?,
        quick: a.quick,
    })?;
    print_outcome(&out);
    Ok(())
}

/// Prints what the report used and wrote; skipped runs and notes go to stderr.
pub fn print_outcome(out: &report::ReportOutcome) {
    for k in &out.skipped {
        eprintln!("note: skipped {}: {}", k.dir.display(), k.reason);
    }
    for n in &out.notes {
        eprintln!("note: {n}");
    }
    println!(
        "report: {} run(s) used, {} skipped, {} figure(s)",
        out.runs,
        out.skipped.len(),
        out.figures.len()
    );
    println!("wrote {}", out.report.display());
}

//! `mtnav sim validate`: validation table (beam theory, the devices in a straight tube, torsion).

use std::path::Path;

use mtnav::sim::{DeviceConfig, validate};

/// A value with about six significant digits: fixed notation for 0.01 ≤ |v| < 1e5,
/// scientific otherwise (forces of a few 1e-4 N would print as 0.00033 with fixed digits).
fn sig(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || !a.is_finite() || (1e-2..1e5).contains(&a) {
        format!("{v:.5}")
    } else {
        format!("{v:.5e}")
    }
}

/// Prints every validation case: inputs, reference, simulated, error %.
pub fn run(json: bool, guidewire: &Path, catheter: &Path) -> anyhow::Result<()> {
    let gw = DeviceConfig::load(guidewire)?;
    let cath = DeviceConfig::load(catheter)?;
    let mut cases = validate::beam_cases();
    cases.extend(validate::device_cases(&gw, &cath));
    cases.extend(validate::torsion_cases(&gw, &cath));
    if json {
        outln!("{}", serde_json::to_string_pretty(&cases)?)?;
        return Ok(());
    }
    outln!(
        "{:<40} {:<44} {:>12} {:>12} {:>8}",
        "case",
        "inputs",
        "reference",
        "simulated",
        "error %"
    )?;
    for c in &cases {
        outln!(
            "{:<40} {:<44} {:>12} {:>12} {:>8.3}{}",
            c.name,
            c.inputs,
            sig(c.reference),
            sig(c.simulated),
            c.error_pct(),
            if c.passed() { "" } else { "  FAIL" }
        )?;
    }
    let failed = cases.iter().filter(|c| !c.passed()).count();
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} validation cases outside tolerance",
            cases.len()
        );
    }
    Ok(())
}

//! `mtnav sim validate`: beam-theory validation table.

use mtnav::sim::validate;

/// Prints every validation case: inputs, reference, simulated, error %.
pub fn run(json: bool) -> anyhow::Result<()> {
    let cases = validate::beam_cases();
    if json {
        println!("{}", serde_json::to_string_pretty(&cases)?);
        return Ok(());
    }
    println!(
        "{:<36} {:<44} {:>12} {:>12} {:>8}",
        "case", "inputs", "reference", "simulated", "error %"
    );
    for c in &cases {
        println!(
            "{:<36} {:<44} {:>12.5} {:>12.5} {:>8.3}{}",
            c.name,
            c.inputs,
            c.reference,
            c.simulated,
            c.error_pct(),
            if c.passed() { "" } else { "  FAIL" }
        );
    }
    Ok(())
}

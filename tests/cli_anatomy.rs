//! `mtnav anatomy` end to end: the JSON keys and a plot file.

use std::process::Command;

mod common;
use common::TestDir;

#[test]
fn anatomy_json_has_the_documented_keys() {
    let out = Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args(["anatomy", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let branches = j["branches"].as_array().unwrap();
    assert_eq!(branches.len(), 25);
    for b in branches {
        for k in ["name", "length_mm", "radius_min_mm", "radius_max_mm"] {
            assert!(!b[k].is_null(), "branch key {k}");
        }
    }
    assert_eq!(j["insertion"]["point_mm"].as_array().unwrap().len(), 3);
    for side in ["lica", "rica"] {
        assert_eq!(j["targets"][side]["train"].as_array().unwrap().len(), 20);
        assert_eq!(j["targets"][side]["test"].as_array().unwrap().len(), 10);
        let lens = j["path_length_mm"][side]["test"].as_array().unwrap();
        assert_eq!(lens.len(), 10);
        assert!(lens.iter().all(|l| l.as_f64().unwrap() > 400.0));
    }
}

#[test]
fn anatomy_plot_writes_png_and_svg_and_rejects_other_formats() {
    let dir = TestDir::new("cli-anatomy");
    for ext in ["png", "svg"] {
        let f = dir.join(format!("a.{ext}"));
        let out = Command::new(env!("CARGO_BIN_EXE_mtnav"))
            .args(["anatomy", "--plot"])
            .arg(&f)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(std::fs::metadata(&f).unwrap().len() > 1000);
    }
    let out = Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args(["anatomy", "--plot"])
        .arg(dir.join("a.gif"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("a.gif") && err.contains("png"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_mtnav"))
        .args(["anatomy", "--config", "nope.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope.toml"));
}

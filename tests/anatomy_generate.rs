//! Generated anatomies (`mtnav anatomy generate`): the files load through the same
//! `Anatomy::load` as kcl-mt, are reproducible from the seed, pass the anatomy checks on 20
//! seeds across the four arch types and measure as the type they were drawn as; the scripted
//! expert drives to held-out targets in them; the command's errors.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use mtnav::anatomy::check::{CheckLimits, arch_measure, check};
use mtnav::anatomy::generate::{ArchType, generate};
use mtnav::anatomy::{Anatomy, Split};
use mtnav::env::{EnvConfig, MtEnv, TargetRef};
use mtnav::lumen::Lumen;
use mtnav::sim::{DeviceConfig, SimConfig};

mod common;
use common::TestDir;

/// 20 anatomies: seeds 0..5 of each type, written under a directory named after the
/// caller (tests run in parallel) and loaded back.
fn twenty(caller: &str) -> Vec<(ArchType, u64, Anatomy)> {
    let root = TestDir::absent(caller);
    let mut out = Vec::new();
    for t in ArchType::ALL {
        for seed in 0..5 {
            let g = generate(t, seed);
            let toml = g.write(&root.join(&g.id)).unwrap();
            out.push((t, seed, Anatomy::load(&toml).unwrap()));
        }
    }
    out
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = walk(dir)
        .into_iter()
        .map(|p| {
            (
                p.strip_prefix(dir).unwrap().display().to_string(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn the_same_type_and_seed_give_the_same_files_and_a_kcl_mt_like_tree() {
    let root = TestDir::absent("determinism");
    let write = |t, seed, name: &str| {
        let dir = root.join(name);
        generate(t, seed).write(&dir).unwrap();
        files(&dir)
    };
    let a = write(ArchType::II, 3, "a");
    assert_eq!(a, write(ArchType::II, 3, "b"), "same seed, different files");
    assert_ne!(
        a,
        write(ArchType::II, 4, "c"),
        "another seed gave the same files"
    );
    assert_ne!(
        a,
        write(ArchType::III, 3, "d"),
        "another type gave the same files"
    );
    let names: Vec<&str> = a.iter().map(|f| f.0.as_str()).collect();
    assert!(names.contains(&"gen-II-s3.toml") && names.contains(&"generated.json"));
    let anatomy = Anatomy::load(&root.join("a/gen-II-s3.toml")).unwrap();
    let parent = |b: &str| {
        let i = anatomy.branch_index(b).unwrap();
        anatomy.parent[i].map(|p| anatomy.branches[p].name.clone())
    };
    for side in ["L", "R"] {
        let cca = format!("{side}CCA");
        assert_eq!(parent(&format!("{side}ICA")).as_deref(), Some(cca.as_str()));
        assert_eq!(parent(&format!("{side}ECA")).as_deref(), Some(cca.as_str()));
        assert_eq!(
            parent(&format!("{side}ICA_intracranial")),
            Some(format!("{side}ICA"))
        );
    }
    assert_eq!(parent("RCCA").as_deref(), Some("bct"));
    assert_eq!(
        anatomy.branches[anatomy.insertion.pos.branch].name,
        "iliac_access"
    );
    for r in ["lica", "rica"] {
        let region = anatomy.region(r).unwrap();
        assert_eq!(region.split(Split::Train).count(), 20);
        assert_eq!(region.split(Split::Test).count(), 10);
    }
}

#[test]
fn twenty_seeds_pass_the_checks_and_measure_as_their_arch_type() {
    for (t, seed, a) in twenty("checks") {
        for c in check(&a, &CheckLimits::default()) {
            assert!(c.passed, "{t} seed {seed}: {}: {}", c.name, c.detail);
        }
        let m = arch_measure(&a).unwrap();
        assert_eq!(m.class(), t.name(), "{t} seed {seed}: {m:?}");
        let lcca = a.branch_index("LCCA").unwrap();
        let parent = &a.branches[a.parent[lcca].unwrap()].name;
        if t == ArchType::Bovine {
            assert_eq!(parent, "bct");
        } else {
            assert!(
                parent.starts_with("aorta_arch_zone"),
                "{t}: LCCA from {parent}"
            );
        }
        // Lumen radii are lumen radii: the carotids a few mm, the aorta well over 10 mm.
        let (lo, hi) = a.branches[a.branch_index("LICA").unwrap()].radius_range();
        assert!(
            lo > 1.0 && hi < 6.0,
            "{t} seed {seed}: LICA radii {lo}-{hi}"
        );
    }
}

#[test]
fn kcl_mt_fails_only_the_shortcut_check_and_only_between_intracranial_vessels() {
    let a = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    for c in check(&a, &CheckLimits::default()) {
        if c.name == "no lumen shortcut" {
            // The left and right intracranial terminal branches touch (no junction in the data).
            assert!(!c.passed);
            assert!(
                c.detail.contains("lcca_terminal") && c.detail.contains("rcca_terminal"),
                "{}",
                c.detail
            );
        } else {
            assert!(c.passed, "kcl-mt: {}: {}", c.name, c.detail);
        }
    }
}

#[test]
fn scripted_expert_on_twenty_generated_anatomies() {
    // One held-out target per anatomy (sides and indices alternate), driven as `mtnav record
    // --auto` drives the expert: a missed target is approached again from the insertion with
    // the next attempt's parameters, up to `scripted::ATTEMPTS`. The full count per anatomy is
    // `cargo run --release --example generated_expert -- 5 0 2 --attempts=8`.
    let gw = DeviceConfig::load(Path::new("configs/devices/guidewire.toml")).unwrap();
    let cath = DeviceConfig::load(Path::new("configs/devices/catheter.toml")).unwrap();
    let sim = SimConfig::load(Path::new("configs/sim.toml")).unwrap();
    let mut reached = std::collections::BTreeMap::new();
    let (mut lines, mut first) = (Vec::new(), 0);
    let all = twenty("expert");
    for (k, (t, seed, a)) in all.iter().enumerate() {
        let a = Arc::new(a.clone());
        let lumen = Arc::new(Lumen::new(&a));
        let mut env = MtEnv::new(
            EnvConfig::default(),
            a.clone(),
            lumen,
            gw.clone(),
            cath.clone(),
            sim.clone(),
        )
        .unwrap();
        let target = TargetRef::new(["lica", "rica"][k % 2], Split::Test, (3 * k) % 10);
        let (ep, attempts) = mtnav::scripted::run_with_retries(
            &mut env,
            &target,
            mtnav::scripted::ATTEMPTS,
            Default::default(),
        )
        .unwrap();
        assert!(
            ep.info.sim_error.is_none(),
            "{t} seed {seed}: {:?}",
            ep.info.sim_error
        );
        *reached.entry(t.name()).or_insert(0) += usize::from(ep.info.success);
        first += usize::from(ep.info.success && attempts == 1);
        lines.push(format!(
            "{t} seed {seed} {target}: {} in {} steps (attempt {attempts})",
            if ep.info.success {
                "reached"
            } else {
                "not reached"
            },
            ep.info.steps
        ));
    }
    let total: usize = reached.values().sum();
    println!("{}", lines.join("\n"));
    println!(
        "scripted expert: {total}/{} held-out targets reached within {} attempts, {first} on \
         the first ({reached:?})",
        all.len(),
        mtnav::scripted::ATTEMPTS
    );
    // The goal: >= 95 % of the held-out targets, with the expert as the recording
    // drives it. Measured with examples/generated_expert on fresh seeds 10-39 (1,200 episodes,
    // on which the expert was never tuned; docs/results/README.md), with the contact
    // configuration shipped since 2026-12-21: 1,180/1,200 (98.3 %) within 8 attempts,
    // 1,065/1,200 (88.8 %) at the first. These 20 episodes: 20/20 within the attempts, 18/20 at
    // the first (before 2026-12-21, with the previous contact configuration, 20/20 at the
    // first). Failures are whole sides of single anatomies, so one lost side costs one of 20.
    assert!(
        total * 100 >= 95 * all.len(),
        "scripted expert reached {total}/{}:\n{}",
        all.len(),
        lines.join("\n")
    );
    // And the first approach alone, below its measured 88.8 % (1,065/1,200 on seeds 10-39):
    // a change that costs more than a side or two of these first approaches fails here even
    // when the retries make up for it.
    assert!(
        first * 100 >= 85 * all.len(),
        "scripted expert reached only {first}/{} on the first approach:\n{}",
        all.len(),
        lines.join("\n")
    );
    for t in ArchType::ALL {
        assert!(
            reached.get(t.name()).copied().unwrap_or(0) >= 1,
            "no target reached in any type {t} anatomy:\n{}",
            lines.join("\n")
        );
    }
}

#[test]
fn generate_refuses_a_non_empty_out_and_unknown_types_with_one_line() {
    let dir = TestDir::absent("cli");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("keep.txt"), "x").unwrap();
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_mtnav"))
            .args(args)
            .output()
            .unwrap()
    };
    let d = dir.display().to_string();
    let out = run(&[
        "anatomy",
        "generate",
        "--arch-type",
        "I",
        "--seed",
        "1",
        "--out",
        &d,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&d) && err.contains("not an empty directory"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        1,
        "wrote into a non-empty --out"
    );
    let out = run(&[
        "anatomy",
        "generate",
        "--arch-type",
        "IV",
        "--seed",
        "1",
        "--out",
        "x",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected I, II, III or bovine"));
    let help = run(&["anatomy", "generate", "--help"]);
    assert!(String::from_utf8_lossy(&help.stdout).contains("bovine"));
    // An empty directory is fine, and `mtnav anatomy --config` reads the result.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = empty.display().to_string();
    let out = run(&[
        "anatomy",
        "generate",
        "--arch-type",
        "bovine",
        "--seed",
        "2",
        "--out",
        &e,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let toml = empty.join("gen-bovine-s2.toml").display().to_string();
    let out = run(&["anatomy", "--config", &toml, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["arch"]["class"], "bovine");
    assert!(
        j["checks"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["passed"] == true)
    );
}

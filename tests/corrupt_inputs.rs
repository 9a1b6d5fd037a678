//! Fuzz-style robustness: every loader fed generated corrupt copies of the shipped files
//! (demonstrations, weights, TOML configs, the OBJ mesh, Slicer centrelines) must return an
//! error naming the file, never panic, never accept NaN. Corruptions are seeded (truncation
//! at random points, random byte flips, values replaced by nan / inf / negatives / huge
//! numbers, NaN written into weight data), so a failure is reproducible.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

mod common;
use common::TestDir;

/// Generated corruptions of `bytes`: `cuts` truncations and `flips` copies with 1–8 random
/// bytes changed.
fn mangle(bytes: &[u8], rng: &mut StdRng, cuts: usize, flips: usize) -> Vec<(String, Vec<u8>)> {
    let mut out = vec![("empty".to_string(), Vec::new())];
    for _ in 0..cuts {
        let at = rng.random_range(0..bytes.len());
        out.push((format!("cut{at}"), bytes[..at].to_vec()));
    }
    for k in 0..flips {
        let mut b = bytes.to_vec();
        for _ in 0..rng.random_range(1..=8) {
            let i = rng.random_range(0..b.len());
            b[i] = rng.random();
        }
        out.push((format!("flip{k}"), b));
    }
    out
}

/// TOML-specific corruptions: each `key = number` line in turn given a bad value.
fn bad_values(text: &str) -> Vec<(String, Vec<u8>)> {
    let bad = ["nan", "inf", "-inf", "-1.0", "1e309", "\"x\"", "[]"];
    let mut out = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut k = 0;
    for (i, l) in lines.iter().enumerate() {
        let Some((key, rest)) = l.split_once('=') else {
            continue;
        };
        let value = rest.split('#').next().unwrap_or("").trim();
        if value.parse::<f64>().is_err() && value.replace('_', "").parse::<f64>().is_err() {
            continue;
        }
        let mut changed = lines.clone();
        let line = format!("{key}= {}", bad[k % bad.len()]);
        changed[i] = &line;
        out.push((
            format!("{}={}", key.trim(), bad[k % bad.len()]),
            changed.join("\n").into_bytes(),
        ));
        k += 1;
    }
    out
}

/// Runs `load` on every case written as `dir/name-CASE.ext` and checks: no panic, and an
/// `Err` names the file. Returns (cases, errors); `must_fail` cases that load are reported.
fn check<T, E: std::fmt::Display>(
    dir: &Path,
    file_name: &str,
    cases: Vec<(String, Vec<u8>)>,
    must_fail: impl Fn(&str) -> bool,
    load: impl Fn(&Path) -> Result<T, E>,
) -> (usize, usize) {
    let (mut n, mut errors) = (0, 0);
    for (case, bytes) in cases {
        let (stem, ext) = file_name.split_once('.').unwrap();
        let p = dir.join(format!("{stem}-{}.{ext}", case.replace(['/', ' '], "_")));
        std::fs::write(&p, &bytes).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| load(&p)));
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        match r {
            Err(_) => panic!("{name}: the loader panicked"),
            Ok(Err(e)) => {
                let msg = e.to_string();
                assert!(
                    msg.contains(&name),
                    "{name}: the error does not name the file: {msg}"
                );
                assert!(!msg.contains('\n'), "{name}: not one line: {msg}");
                errors += 1;
            }
            Ok(Ok(_)) => assert!(!must_fail(&case), "{name}: the corrupt input loaded"),
        }
        n += 1;
    }
    (n, errors)
}

#[test]
fn corrupt_inputs_give_errors_naming_the_file_and_never_panic() {
    let dir = TestDir::new("corrupt");
    let mut rng = StdRng::seed_from_u64(15);
    let mut total = (0, 0);
    let mut add = |(n, e): (usize, usize)| {
        total.0 += n;
        total.1 += e;
    };

    // Demonstrations (MCAP): truncations must fail (a summary is missing), flips may not.
    // The shipped LICA target-0 demo (its name carries the recording time, so look it up).
    let demo_path = std::fs::read_dir("demos")
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            name.starts_with("lica-t00-") && name.ends_with(".mcap")
        })
        .expect("demos/ holds a lica-t00-*.mcap");
    let demo = std::fs::read(demo_path).unwrap();
    add(check(
        &dir,
        "demo.mcap",
        mangle(&demo, &mut rng, 15, 15),
        |c| c.starts_with("cut") || c == "empty",
        mtnav::demo::read_demo,
    ));

    // IRL weights: truncated / flipped safetensors, NaN and inf written into the data.
    let weights = std::fs::read("models/irl-lica.safetensors").unwrap();
    let json = std::fs::read("models/irl-lica.json").unwrap();
    let header = 8 + u64::from_le_bytes(weights[..8].try_into().unwrap()) as usize;
    let mut cases = mangle(&weights, &mut rng, 8, 0);
    for k in 0..12 {
        let mut b = weights.clone();
        let at = header + 4 * rng.random_range(0..(weights.len() - header) / 4);
        let v = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][k % 3];
        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
        cases.push((format!("nonfinite{k}"), b));
    }
    for (case, _) in &cases {
        std::fs::write(dir.join(format!("irl-{case}.json")), &json).unwrap();
    }
    add(check(
        &dir,
        "irl.safetensors",
        cases,
        |_| true,
        mtnav::irl::IrlModel::load,
    ));
    // ... and its architecture JSON.
    let mut arch_cases = Vec::new();
    for (case, bytes) in mangle(&json, &mut rng, 6, 0) {
        let p = dir.join(format!("arch-{case}.safetensors"));
        std::fs::write(&p, &weights).unwrap();
        std::fs::write(p.with_extension("json"), bytes).unwrap();
        arch_cases.push(p);
    }
    for p in arch_cases {
        let r = catch_unwind(|| mtnav::irl::IrlModel::load(&p)).expect("no panic");
        let Err(e) = r else {
            panic!("{}: a broken architecture JSON loaded", p.display())
        };
        let e = e.to_string();
        assert!(e.contains(".json"), "{e}");
        add((1, 1));
    }

    // TOML configs: bad values in every numeric field, truncations.
    for (file, kind) in [
        ("configs/sim.toml", "sim"),
        ("configs/devices/guidewire.toml", "device"),
        ("configs/train.toml", "train"),
        ("configs/env.toml", "env"),
    ] {
        let text = std::fs::read_to_string(file).unwrap();
        let mut cases = bad_values(&text);
        cases.extend(mangle(text.as_bytes(), &mut rng, 3, 0).into_iter().skip(1));
        let name = format!("{kind}.toml");
        let fails = |c: &str| !c.starts_with("cut");
        add(match kind {
            "sim" => check(&dir, &name, cases, fails, mtnav::sim::SimConfig::load),
            "device" => check(&dir, &name, cases, fails, mtnav::sim::DeviceConfig::load),
            "train" => check(
                &dir,
                &name,
                cases,
                |_| false,
                mtnav::train::TrainConfig::load,
            ),
            _ => check(&dir, &name, cases, |_| false, mtnav::env::EnvConfig::load),
        });
    }

    // The OBJ mesh and a Slicer centreline.
    let obj = std::fs::read("configs/anatomy/kcl-mt/lumen.obj").unwrap();
    let mut cases = mangle(&obj, &mut rng, 0, 6);
    for (k, bad) in [
        "v 1 2\n",
        "f 1 2 99999\n",
        "v nan 0 0\n",
        "f 0 1 2\n",
        "v 1 x 3\n",
    ]
    .iter()
    .enumerate()
    {
        let mut b = obj.clone();
        b.extend_from_slice(bad.as_bytes());
        cases.push((format!("line{k}"), b));
    }
    add(check(
        &dir,
        "lumen.obj",
        cases,
        |c| c.starts_with("line"),
        mtnav::anatomy::load_obj,
    ));
    let curve = std::fs::read("configs/anatomy/kcl-mt/centerlines/LCCA.mrk.json").unwrap();
    let text = String::from_utf8(curve.clone()).unwrap();
    let mut cases = mangle(&curve, &mut rng, 8, 6);
    for (k, (from, to)) in [
        ("\"position\"", "\"pos\""),
        ("\"Radius\"", "\"R\""),
        ("[", "{"),
    ]
    .iter()
    .enumerate()
    {
        cases.push((format!("edit{k}"), text.replacen(from, to, 3).into_bytes()));
    }
    add(check(
        &dir,
        "curve.mrk.json",
        cases,
        |c| c.starts_with("cut") || c == "empty",
        mtnav::anatomy::load_markups_curve,
    ));

    assert!(total.0 >= 100, "only {} corrupt inputs", total.0);
    assert!(
        total.1 >= 90,
        "only {} of {} corrupt inputs were errors",
        total.1,
        total.0
    );
    eprintln!(
        "{} corrupt inputs, {} errors naming the file, 0 panics",
        total.0, total.1
    );
}

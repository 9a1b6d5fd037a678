//! The demonstration layer: action set, MCAP writer/reader round trip, damaged files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use mtnav::anatomy::{Anatomy, Split};
use mtnav::demo::{
    self, ACTION_SET_ID, ActionId, DemoError, DemoMeta, DemoStep, DemoSummary, DemoWriter,
    Demonstrator, N_ACTIONS, ObsLayoutMeta, ZERO_ACTION, read_demo, read_dir, summary_row,
};
use mtnav::env::{ObsLayout, Tracking};
use mtnav::sim::DeviceConfig;

fn anatomy() -> &'static Anatomy {
    static A: OnceLock<Anatomy> = OnceLock::new();
    A.get_or_init(|| Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).expect("kcl-mt loads"))
}

/// A fresh, empty directory under the target dir for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("demo-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn device(name: &str, od: f64) -> serde_json::Value {
    demo::device_json(&DeviceConfig {
        name: name.into(),
        outer_diameter_mm: od,
        inner_diameter_mm: 0.0,
        youngs_modulus_mpa: 60_000.0,
        length_mm: 1500.0,
        tip_radius_mm: 4.0,
        tip_angle_rad: 1.2,
        poisson_ratio: 0.33,
    })
}

fn meta(branch: &str, target: usize, who: Demonstrator) -> DemoMeta {
    let layout = ObsLayout::new(Tracking::Single, 3);
    DemoMeta {
        anatomy_id: "kcl-mt".into(),
        branch: branch.into(),
        target_index: target,
        target_split: Split::Train,
        target_mm: [12.5, -3.25, 210.0],
        guidewire: device("guidewire", 0.89),
        catheter: device("catheter", 1.67),
        sim: serde_json::json!({ "control_hz": 7.5, "substeps": 3 }),
        control_hz: 7.5,
        max_translation_mm_s: 40.0,
        max_rotation_rad_s: std::f64::consts::PI,
        mtnav_version: env!("CARGO_PKG_VERSION").into(),
        demonstrator: who,
        action_set: ACTION_SET_ID.into(),
        tracking: Tracking::Single,
        obs_layout: ObsLayoutMeta {
            dim: layout.dim(),
            tracking_points: 3,
            tracking_spacing_mm: 2.0,
            description: demo::describe_obs_layout(&layout),
        },
        started_at: demo::rfc3339_utc(1_714_564_800 + target as u64),
        seed: 42,
    }
}

/// Realistic synthetic steps: devices advance along +z with a wiggle, obs in [−1, 1].
fn steps(n: usize) -> Vec<DemoStep> {
    let obs_at = |k: usize| -> Vec<f32> {
        (0..18)
            .map(|i| ((k as f32) * 0.05 + i as f32 * 0.1).sin() * 0.9)
            .collect()
    };
    (1..=n)
        .map(|k| {
            let id = ActionId::new((k * 7) % N_ACTIONS).unwrap();
            let gw: Vec<[f64; 3]> = (0..40)
                .map(|j| {
                    let s = j as f64 * 2.5 + k as f64;
                    [65.0 - 0.3 * s, -5.0 + (s * 0.1).sin(), 35.0 + s]
                })
                .collect();
            let cath: Vec<[f64; 3]> = gw
                .iter()
                .take(30)
                .map(|p| [p[0], p[1], p[2] - 0.5])
                .collect();
            let mut comps = BTreeMap::new();
            comps.insert("path_delta_mm".to_string(), 0.3 * k as f64);
            comps.insert("step_penalty".to_string(), -0.005);
            let last = k == n;
            DemoStep {
                step: k,
                time_s: k as f64 / 7.5,
                action_id: id,
                action: id.action(),
                obs: obs_at(k - 1),
                next_obs: obs_at(k),
                guidewire_nodes: gw,
                catheter_nodes: cath,
                target_mm: [12.5, -3.25, 210.0],
                target_2d: [11.0, 209.5],
                reward: 0.3 * k as f64 - 0.005,
                reward_components: comps,
                terminated: last,
                truncated: false,
                success: last,
            }
        })
        .collect()
}

fn summary(n: usize) -> DemoSummary {
    DemoSummary {
        steps: n,
        success: true,
        procedure_time_s: n as f64 / 7.5,
        path_ratio: Some(0.97),
        max_contact_force_n: Some(0.042),
        end_reason: "target".into(),
        complete: true,
    }
}

fn write_demo(dir: &Path, target: usize, n: usize) -> (PathBuf, DemoMeta, Vec<DemoStep>) {
    let m = meta("lica", target, Demonstrator::Scripted);
    let s = steps(n);
    let mut w = DemoWriter::create(dir, m.clone(), anatomy()).unwrap();
    assert!(w.partial_path().exists());
    assert!(
        w.partial_path()
            .to_string_lossy()
            .ends_with(".mcap.partial")
    );
    for st in &s {
        w.write_step(st).unwrap();
    }
    let path = w.finish(summary(n)).unwrap();
    (path, m, s)
}

// ---------------------------------------------------------------------------------------
// Action set

#[test]
fn action_set_has_81_stable_ids() {
    assert_eq!(N_ACTIONS, 81);
    assert_eq!(ActionId::all().count(), 81);
    assert!(ActionId::new(80).is_some());
    assert!(ActionId::new(81).is_none());
    // id = 27(gt+1) + 9(gr+1) + 3(ct+1) + (cr+1)
    for gt in -1i8..=1 {
        for gr in -1i8..=1 {
            for ct in -1i8..=1 {
                for cr in -1i8..=1 {
                    let id = ActionId::from_levels([gt, gr, ct, cr]).unwrap();
                    let want = 27 * (gt + 1) as usize
                        + 9 * (gr + 1) as usize
                        + 3 * (ct + 1) as usize
                        + (cr + 1) as usize;
                    assert_eq!(id.index(), want);
                    assert_eq!(id.levels(), [gt, gr, ct, cr]);
                    assert_eq!(demo::action(id), [gt, gr, ct, cr].map(f64::from));
                }
            }
        }
    }
    assert_eq!(ZERO_ACTION.action(), [0.0; 4]);
    assert_eq!(ZERO_ACTION.index(), 40);
    assert_eq!(ActionId::new(0).unwrap().action(), [-1.0; 4]);
    assert_eq!(ActionId::new(80).unwrap().action(), [1.0; 4]);
    // gw+ rot- cath0 rot0 = 27·2 + 0 + 3 + 1
    let a = ActionId::new(58).unwrap();
    assert_eq!(a.action(), [1.0, -1.0, 0.0, 0.0]);
    assert_eq!(a.name(), "gw+ rot- cath0 rot0");
    assert_eq!(ZERO_ACTION.name(), "gw0 rot0 cath0 rot0");
    let names: std::collections::HashSet<String> = ActionId::all().map(|a| a.name()).collect();
    assert_eq!(names.len(), 81, "names are unique");
    assert!(ActionId::from_levels([2, 0, 0, 0]).is_none());
    assert_eq!(ACTION_SET_ID, "mtnav.ternary81.v1");
}

#[test]
fn nearest_inverts_action_and_picks_the_closest() {
    for id in ActionId::all() {
        assert_eq!(demo::nearest(&demo::action(id)), id);
    }
    let a = [0.7, -0.2, -0.9, 0.51];
    let n = demo::nearest(&a);
    assert_eq!(n.action(), [1.0, 0.0, -1.0, 1.0]);
    // Brute force: no discrete action is closer.
    let d2 = |b: [f64; 4]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
    let best = ActionId::all()
        .map(|i| d2(i.action()))
        .fold(f64::INFINITY, f64::min);
    assert_eq!(d2(n.action()), best);
    // Out of range clamps to the end; ties and NaN go to 0.
    assert_eq!(
        demo::nearest(&[5.0, -7.0, 0.5, f64::NAN]).action(),
        [1.0, -1.0, 0.0, 0.0]
    );
    // Serde: bare integer, out-of-range rejected.
    assert_eq!(serde_json::to_string(&a_id(58)).unwrap(), "58");
    assert_eq!(serde_json::from_str::<ActionId>("58").unwrap(), a_id(58));
    assert!(serde_json::from_str::<ActionId>("81").is_err());
}

fn a_id(i: usize) -> ActionId {
    ActionId::new(i).unwrap()
}

// ---------------------------------------------------------------------------------------
// Writer / reader

#[test]
fn round_trip_is_equal() {
    let dir = scratch("roundtrip");
    let (path, m, s) = write_demo(&dir, 3, 25);
    assert_eq!(
        path.file_name().unwrap().to_string_lossy(),
        "lica-t03-scripted-20240501T120003Z.mcap"
    );
    assert!(
        !dir.join("lica-t03-scripted-20240501T120003Z.mcap.partial")
            .exists()
    );
    let d = read_demo(&path).unwrap();
    assert_eq!(d.meta, m);
    assert_eq!(d.steps, s);
    assert_eq!(d.summary, summary(25));
    assert_eq!(d.path, path);
    let row = summary_row(&d);
    assert_eq!(row.file, "lica-t03-scripted-20240501T120003Z.mcap");
    assert_eq!(row.branch, "lica");
    assert_eq!(row.target_index, 3);
    assert_eq!(row.steps, 25);
    assert!(row.success);
    assert_eq!(row.demonstrator, Demonstrator::Scripted);
    assert_eq!(row.cells()[2], "3 (train)");
    assert_eq!(row.cells()[4], "yes");
    // A second demo with the same name gets a suffix instead of clobbering the first.
    let (path2, _, _) = write_demo(&dir, 3, 2);
    assert_eq!(
        path2.file_name().unwrap().to_string_lossy(),
        "lica-t03-scripted-20240501T120003Z-2.mcap"
    );
    assert_eq!(read_demo(&path).unwrap().steps.len(), 25);
}

#[test]
fn file_has_zstd_chunks_json_schemas_and_foxglove_scene() {
    let dir = scratch("layout");
    let (path, _, _) = write_demo(&dir, 1, 10);
    let bytes = std::fs::read(&path).unwrap();
    let mut zstd_chunks = 0;
    let mut metadata_names = Vec::new();
    for r in mcap::read::LinearReader::new(&bytes).unwrap() {
        match r.unwrap() {
            mcap::records::Record::Chunk { header, .. } => {
                assert_eq!(header.compression, "zstd");
                zstd_chunks += 1;
            }
            mcap::records::Record::Metadata(m) => metadata_names.push(m.name),
            _ => {}
        }
    }
    assert!(zstd_chunks >= 1);
    assert_eq!(metadata_names, vec!["mtnav.demo".to_string()]);

    let summary = mcap::read::Summary::read(&bytes).unwrap().unwrap();
    let by_topic: BTreeMap<String, _> = summary
        .channels
        .values()
        .map(|c| (c.topic.clone(), c.clone()))
        .collect();
    for (topic, schema) in [
        ("/demo/meta", "mtnav.DemoMeta"),
        ("/demo/step", "mtnav.DemoStep"),
        ("/demo/summary", "mtnav.DemoSummary"),
        ("/scene", "foxglove.SceneUpdate"),
    ] {
        let c = by_topic
            .get(topic)
            .unwrap_or_else(|| panic!("topic {topic}"));
        let s = c.schema.as_ref().unwrap();
        assert_eq!(s.name, schema);
        assert_eq!(s.encoding, "jsonschema");
        assert_eq!(c.message_encoding, "json");
        let js: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
        assert_eq!(js["title"], schema);
        if schema == "foxglove.SceneUpdate" {
            assert_eq!(s.data.as_ref(), demo::scene::SCENE_UPDATE_SCHEMA.as_bytes());
            assert_eq!(
                js["$comment"],
                "Generated by https://github.com/foxglove/schemas"
            );
            let entity = &js["properties"]["entities"]["items"];
            assert_eq!(entity["title"], "foxglove.SceneEntity");
            let line = &entity["properties"]["lines"]["items"];
            assert_eq!(line["title"], "foxglove.LinePrimitive");
            assert_eq!(
                line["properties"]["type"]["oneOf"][0]["title"],
                "LINE_STRIP"
            );
            assert_eq!(
                line["properties"]["points"]["items"]["title"],
                "foxglove.Point3"
            );
            assert_eq!(
                js["properties"]["deletions"]["items"]["properties"]["type"]["title"],
                "foxglove.SceneEntityDeletionType"
            );
        }
    }

    // Messages: one meta, 10 steps, one summary, 1 + 10 scene updates; log times simulated.
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut scenes = Vec::new();
    let mut step_times = Vec::new();
    for m in mcap::read::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        match m.channel.topic.as_str() {
            "/scene" => scenes.push(serde_json::from_slice::<serde_json::Value>(&m.data).unwrap()),
            "/demo/step" => step_times.push(m.log_time),
            _ => {}
        }
    }
    assert_eq!(counts["/demo/meta"], 1);
    assert_eq!(counts["/demo/step"], 10);
    assert_eq!(counts["/demo/summary"], 1);
    assert_eq!(counts["/scene"], 11);
    assert_eq!(step_times[0], 133_333_333); // 1 / 7.5 s
    assert_eq!(step_times[9], 1_333_333_333);
    let vessels = &scenes[0]["entities"][0];
    assert_eq!(vessels["id"], "vessels");
    assert_eq!(
        vessels["lines"].as_array().unwrap().len(),
        anatomy().branches.len()
    );
    assert_eq!(vessels["lines"][0]["type"], 0);
    assert_eq!(
        vessels["lines"][0]["points"].as_array().unwrap().len(),
        anatomy().branches[0].points.len()
    );
    let ids: Vec<&str> = scenes[1]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["guidewire", "catheter"]);
    // mm → m for Foxglove.
    let p0 = &scenes[1]["entities"][0]["lines"][0]["points"][0];
    assert!((p0["z"].as_f64().unwrap() - 0.036).abs() < 1e-12);
}

#[test]
fn our_schemas_describe_our_messages() {
    // Every serialised field is a schema property and every required property is present.
    let s = &steps(1)[0];
    let m = meta("rica", 0, Demonstrator::Human);
    let cases = [
        (demo::SCHEMA_STEP.1, serde_json::to_value(s).unwrap()),
        (demo::SCHEMA_META.1, serde_json::to_value(&m).unwrap()),
        (
            demo::SCHEMA_SUMMARY.1,
            serde_json::to_value(summary(1)).unwrap(),
        ),
    ];
    for (schema, value) in cases {
        let schema: serde_json::Value = serde_json::from_str(schema).unwrap();
        let props = schema["properties"].as_object().unwrap();
        let obj = value.as_object().unwrap();
        for k in obj.keys() {
            assert!(
                props.contains_key(k),
                "{}: field {k} not in schema",
                schema["title"]
            );
        }
        for r in schema["required"].as_array().unwrap() {
            assert!(
                obj.contains_key(r.as_str().unwrap()),
                "{}: required {r} missing",
                schema["title"]
            );
        }
    }
}

#[test]
fn truncated_file_is_an_error_naming_the_file() {
    let dir = scratch("truncated");
    let (path, _, _) = write_demo(&dir, 2, 30);
    let bytes = std::fs::read(&path).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 1, 20, 0] {
        let bad = dir.join(format!("cut-{cut}.mcap"));
        std::fs::write(&bad, &bytes[..cut]).unwrap();
        let err = read_demo(&bad).unwrap_err();
        assert!(matches!(err, DemoError::Mcap { .. }), "{err}");
        assert_eq!(err.path(), bad);
        assert!(
            err.to_string().contains(&format!("cut-{cut}.mcap")),
            "{err}"
        );
    }
}

#[test]
fn garbage_and_corrupt_files_are_errors() {
    let dir = scratch("garbage");
    let g = dir.join("garbage.mcap");
    std::fs::write(&g, b"this is not an mcap file at all, just some text.....").unwrap();
    let err = read_demo(&g).unwrap_err();
    assert!(matches!(err, DemoError::Mcap { .. }), "{err}");
    assert!(err.to_string().contains("garbage.mcap"));
    // Valid magic and footer, scrambled middle.
    let (path, _, _) = write_demo(&dir, 0, 20);
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    for b in &mut bytes[40..n / 2] {
        *b = b.wrapping_mul(31).wrapping_add(7);
    }
    let c = dir.join("corrupt.mcap");
    std::fs::write(&c, &bytes).unwrap();
    let err = read_demo(&c).unwrap_err();
    assert_eq!(err.path(), c);
    assert!(err.to_string().contains("corrupt.mcap"), "{err}");
    assert!(read_demo(&dir.join("missing.mcap")).is_err());
}

/// Writes an MCAP by hand: `/demo/step` with `step_schema`, optional metadata record.
fn handmade(path: &Path, step_schema: &str, with_metadata: bool, with_summary: bool) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let none = BTreeMap::new();
    let s = w
        .add_schema(step_schema, "jsonschema", demo::SCHEMA_STEP.1.as_bytes())
        .unwrap();
    let c = w.add_channel(s, "/demo/step", "json", &none).unwrap();
    let ss = w
        .add_schema(
            demo::SCHEMA_SUMMARY.0,
            "jsonschema",
            demo::SCHEMA_SUMMARY.1.as_bytes(),
        )
        .unwrap();
    let cs = w.add_channel(ss, "/demo/summary", "json", &none).unwrap();
    if with_metadata {
        let mut md = BTreeMap::new();
        md.insert("format".to_string(), demo::FORMAT.to_string());
        md.insert("action_set".to_string(), ACTION_SET_ID.to_string());
        md.insert("mtnav_version".to_string(), "0".to_string());
        md.insert(
            "meta".to_string(),
            serde_json::to_string(&meta("lica", 0, Demonstrator::Human)).unwrap(),
        );
        w.write_metadata(&mcap::records::Metadata {
            name: demo::METADATA_NAME.into(),
            metadata: md,
        })
        .unwrap();
    }
    let st = &steps(1)[0];
    let header = |channel_id, sequence| mcap::records::MessageHeader {
        channel_id,
        sequence,
        log_time: 1,
        publish_time: 1,
    };
    w.write_to_known_channel(&header(c, 1), &serde_json::to_vec(st).unwrap())
        .unwrap();
    if with_summary {
        w.write_to_known_channel(&header(cs, 2), &serde_json::to_vec(&summary(1)).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn wrong_schema_missing_metadata_and_missing_topic_are_errors() {
    let dir = scratch("schema");
    let ok = dir.join("ok.mcap");
    handmade(&ok, "mtnav.DemoStep", true, true);
    assert_eq!(read_demo(&ok).unwrap().steps.len(), 1);

    let wrong = dir.join("wrong.mcap");
    handmade(&wrong, "geometry_msgs/Pose", true, true);
    let err = read_demo(&wrong).unwrap_err();
    match &err {
        DemoError::WrongSchema { topic, found, .. } => {
            assert_eq!(topic, "/demo/step");
            assert!(found.contains("geometry_msgs/Pose"));
        }
        other => panic!("expected WrongSchema, got {other}"),
    }
    assert!(err.to_string().contains("wrong.mcap"));

    let nometa = dir.join("nometa.mcap");
    handmade(&nometa, "mtnav.DemoStep", false, true);
    let err = read_demo(&nometa).unwrap_err();
    assert!(matches!(err, DemoError::MissingMetadata { .. }), "{err}");
    assert!(err.to_string().contains("nometa.mcap"));

    let nosum = dir.join("nosummary.mcap");
    handmade(&nosum, "mtnav.DemoStep", true, false);
    let err = read_demo(&nosum).unwrap_err();
    assert!(
        matches!(&err, DemoError::MissingTopic { topic, .. } if topic == "/demo/summary"),
        "{err}"
    );
}

#[test]
fn other_action_set_is_rejected() {
    let dir = scratch("actionset");
    let mut m = meta("lica", 0, Demonstrator::Human);
    m.action_set = "someone.else.v9".into();
    let err = DemoWriter::create(&dir, m, anatomy())
        .err()
        .expect("rejected");
    assert!(matches!(err, DemoError::ActionSet { .. }), "{err}");
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "no file left behind"
    );
}

#[test]
fn read_dir_loads_the_good_and_reports_the_bad() {
    let dir = scratch("readdir");
    let (a, _, _) = write_demo(&dir, 0, 5);
    let (b, _, _) = write_demo(&dir, 1, 7);
    let bad = dir.join("zz-broken.mcap");
    let bytes = std::fs::read(&a).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::write(dir.join("notes.txt"), "ignored").unwrap();
    // An unfinished writer (its process "killed"): the partial file stays and is reported.
    let w = DemoWriter::create(&dir, meta("rica", 4, Demonstrator::Human), anatomy()).unwrap();
    let partial = w.partial_path().to_path_buf();
    std::mem::forget(w);
    let (demos, failures) = read_dir(&dir);
    let paths: Vec<_> = demos.iter().map(|d| d.path.clone()).collect();
    assert_eq!(paths, vec![a, b]);
    assert_eq!(demos[1].steps.len(), 7);
    assert_eq!(failures.len(), 2, "{failures:?}");
    let (p0, e0) = &failures[0];
    assert_eq!(p0, &partial);
    assert!(matches!(e0, DemoError::Partial { .. }));
    let (p1, e1) = &failures[1];
    assert_eq!(p1, &bad);
    assert!(matches!(e1, DemoError::Mcap { .. }));
    assert!(e1.to_string().contains("zz-broken.mcap"));
    // read_demo on a .partial says so.
    assert!(matches!(
        read_demo(&partial),
        Err(DemoError::Partial { .. })
    ));
    // A missing directory is one error, not a panic.
    let (d, f) = read_dir(&dir.join("nope"));
    assert!(d.is_empty());
    assert_eq!(f.len(), 1);
}

#[test]
fn dropped_writer_leaves_a_readable_file() {
    let dir = scratch("drop");
    let s = steps(6);
    let final_path;
    {
        let mut w =
            DemoWriter::create(&dir, meta("lica", 5, Demonstrator::Human), anatomy()).unwrap();
        for st in &s[..4] {
            w.write_step(st).unwrap();
        }
        final_path = w.final_path().to_path_buf();
        // dropped here, as on quit or a `?` early return
    }
    let d = read_demo(&final_path).unwrap();
    assert_eq!(d.steps, s[..4].to_vec());
    assert_eq!(d.summary.steps, 4);
    assert!(!d.summary.complete);
    assert_eq!(d.summary.end_reason, "interrupted");
    assert!((d.summary.procedure_time_s - 4.0 / 7.5).abs() < 1e-12);
    assert!(!summary_row(&d).complete);

    // A panic while recording: the guard finalises during unwinding.
    let dir2 = scratch("panic");
    let d2 = dir2.clone();
    let s2 = s.clone();
    let r = std::panic::catch_unwind(move || {
        let mut w =
            DemoWriter::create(&d2, meta("rica", 1, Demonstrator::Human), anatomy()).unwrap();
        w.write_step(&s2[0]).unwrap();
        w.write_step(&s2[1]).unwrap();
        panic!("simulated crash");
    });
    assert!(r.is_err());
    let (demos, failures) = read_dir(&dir2);
    assert!(failures.is_empty(), "{failures:?}");
    assert_eq!(demos.len(), 1);
    assert_eq!(demos[0].steps.len(), 2);

    // finish_incomplete: the explicit form, with a reason.
    let dir3 = scratch("quit");
    let mut w = DemoWriter::create(&dir3, meta("lica", 2, Demonstrator::Human), anatomy()).unwrap();
    w.write_step(&s[0]).unwrap();
    let p = w.finish_incomplete("quit").unwrap();
    let d = read_demo(&p).unwrap();
    assert_eq!(d.summary.end_reason, "quit");
    assert_eq!(d.steps.len(), 1);
}

#[test]
fn discard_deletes_and_bad_steps_are_rejected() {
    let dir = scratch("discard");
    let mut w = DemoWriter::create(&dir, meta("lica", 6, Demonstrator::Human), anatomy()).unwrap();
    let s = steps(3);
    w.write_step(&s[0]).unwrap();
    // Out of order, wrong obs length, NaN: typed errors, the writer stays usable.
    let err = w.write_step(&s[2]).unwrap_err();
    assert!(matches!(err, DemoError::Invalid { .. }), "{err}");
    let mut short = s[1].clone();
    short.obs.pop();
    assert!(
        w.write_step(&short)
            .unwrap_err()
            .to_string()
            .contains("obs")
    );
    let mut nan = s[1].clone();
    nan.reward = f64::NAN;
    assert!(
        w.write_step(&nan)
            .unwrap_err()
            .to_string()
            .contains("reward")
    );
    w.write_step(&s[1]).unwrap();
    assert_eq!(w.steps_written(), 2);
    // A summary that disagrees is refused (and the guard would still keep the data).
    let partial = w.partial_path().to_path_buf();
    w.discard().unwrap();
    assert!(!partial.exists());
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);

    let mut w = DemoWriter::create(&dir, meta("lica", 7, Demonstrator::Human), anatomy()).unwrap();
    w.write_step(&s[0]).unwrap();
    let fp = w.final_path().to_path_buf();
    let err = w.finish(summary(5)).unwrap_err();
    assert!(err.to_string().contains("summary.steps"), "{err}");
    // finish consumed the writer; its guard finalised the file anyway.
    let d = read_demo(&fp).unwrap();
    assert_eq!(d.steps.len(), 1);
    assert!(!d.summary.complete);
}

#[test]
fn damaged_files_never_panic_and_flipped_chunk_bytes_are_caught() {
    let dir = scratch("fuzz");
    let (path, _, _) = write_demo(&dir, 8, 40);
    let bytes = std::fs::read(&path).unwrap();
    let bad = dir.join("damaged.mcap");
    // Every truncation point on a coarse grid is an error.
    for i in 0..60 {
        let cut = i * bytes.len() / 60;
        std::fs::write(&bad, &bytes[..cut]).unwrap();
        assert!(read_demo(&bad).is_err(), "cut at {cut} of {}", bytes.len());
    }
    // Single-byte flips anywhere: never a panic or an abort, always an error.
    let mut caught = 0;
    for i in 0..200 {
        let pos = 8 + i * (bytes.len() - 16) / 200;
        let mut b = bytes.clone();
        b[pos] ^= 0x5a;
        std::fs::write(&bad, &b).unwrap();
        if read_demo(&bad).is_err() {
            caught += 1;
        }
    }
    // Chunk, data-section and summary-section CRCs plus the structure catch every flip.
    assert_eq!(caught, 200, "only {caught} of 200 flips detected");
}

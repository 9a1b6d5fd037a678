//! MaxEnt IRL: recovery of a known Boltzmann expert, the shipped demonstrations, the R2 / R3
//! rewards through the environment's reward trait, model files and bad input.

use std::path::{Path, PathBuf};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use mtnav::anatomy::Split;
use mtnav::demo::{self, ActionId, Demo, nearest};
use mtnav::env::{DenseReward, MtEnv, ObsLayout, Reward, RewardContext, TargetRef, Tracking};
use mtnav::irl::fit::{self, argmax, evaluate, fit_net, uniform_nll};
use mtnav::irl::{
    BRANCHES, Dataset, DemoSet, FitConfig, IrlError, IrlModel, IrlReward, SHAPING_ALPHA,
    ShapedReward, fit_branch, fit_demos, load_demos, save_models,
};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("irl-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn shipped() -> Vec<Demo> {
    let (demos, failures) = demo::read_dir(Path::new("demos"));
    assert!(failures.is_empty(), "{failures:?}");
    assert_eq!(demos.len(), 20);
    demos
}

// ---------------------------------------------------------------------------------------
// A known Boltzmann expert

/// States uniform in [−1, 1]^d, true reward R*(s, a) = β θ_a · s, actions ~ softmax(R*).
struct Expert {
    theta: Vec<Vec<f64>>,
    beta: f64,
}

impl Expert {
    fn new(d: usize, k: usize, beta: f64, rng: &mut StdRng) -> Self {
        let theta = (0..k)
            .map(|_| {
                let v: Vec<f64> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
                let n = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-9);
                v.into_iter().map(|x| x / n).collect()
            })
            .collect();
        Expert { theta, beta }
    }
    fn rewards(&self, s: &[f32]) -> Vec<f64> {
        self.theta
            .iter()
            .map(|t| self.beta * t.iter().zip(s).map(|(a, &b)| a * f64::from(b)).sum::<f64>())
            .collect()
    }
    fn best(&self, s: &[f32]) -> usize {
        argmax(self.rewards(s).into_iter().map(|v| v as f32))
    }
    fn sample(&self, s: &[f32], rng: &mut StdRng) -> usize {
        let r = self.rewards(s);
        let m = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = r.iter().map(|v| (v - m).exp()).collect();
        let mut u = rng.random_range(0.0..e.iter().sum::<f64>());
        for (a, w) in e.iter().enumerate() {
            if u < *w {
                return a;
            }
            u -= w;
        }
        e.len() - 1
    }
    /// `n` states in `groups` demonstrations.
    fn dataset(&self, n: usize, groups: usize, rng: &mut StdRng) -> Dataset {
        let d = self.theta[0].len();
        let mut data = Dataset::new(d, self.theta.len());
        for i in 0..n {
            let s: Vec<f32> = (0..d).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let a = self.sample(&s, rng);
            data.push(&s, a, i * groups / n);
        }
        data
    }
}

fn synthetic_cfg() -> FitConfig {
    FitConfig {
        iterations: 1500,
        hidden: vec![32, 32, 32],
        learning_rate: 3e-3,
        // Demonstrations are noisy (sampled from a Boltzmann policy): without the L2 penalty
        // the net starts to fit the noise (agreement falls as iterations grow).
        weight_decay: 1e-2,
        ..FitConfig::default()
    }
}

#[test]
fn recovers_the_preferences_of_a_known_boltzmann_expert() {
    let mut rng = StdRng::seed_from_u64(8);
    let expert = Expert::new(3, 5, 5.0, &mut rng);
    let data = expert.dataset(4000, 10, &mut rng);
    let rows: Vec<usize> = (0..data.len()).collect();
    let cfg = synthetic_cfg();
    let (net, loss) = fit_net(&data, &rows, &cfg, "synthetic", &mut |_| {}).unwrap();
    assert!(loss.is_finite());
    let model_best = |s: &[f32]| argmax(net.forward_vec(s));
    // Fresh states: the expert's best action is the argmax of the learned reward.
    let n = 2000;
    let mut agree = 0;
    for _ in 0..n {
        let s: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        agree += usize::from(model_best(&s) == expert.best(&s));
    }
    let frac = agree as f64 / n as f64;
    assert!(frac >= 0.95, "argmax agreement {frac:.3} < 0.95");
}

#[test]
fn synthetic_heldout_metrics_beat_uniform_and_approach_the_expert() {
    let mut rng = StdRng::seed_from_u64(11);
    let expert = Expert::new(3, 5, 5.0, &mut rng);
    let data = expert.dataset(2000, 8, &mut rng);
    let cfg = FitConfig {
        iterations: 400,
        folds: 4,
        ..synthetic_cfg()
    };
    let f = fit_branch(&data, &cfg, "synthetic", &mut |_| {}).unwrap();
    assert_eq!(f.folds, 4);
    assert_eq!(f.heldout.samples, data.len());
    // The expert's own NLL on the same data (the best any model can do in expectation).
    let mut expert_nll = 0.0;
    for i in 0..data.len() {
        let r = expert.rewards(data.row(i));
        let m = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lse = m + r.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
        expert_nll += lse - r[data.actions[i]];
    }
    expert_nll /= data.len() as f64;
    assert!(f.heldout.nll < uniform_nll(5) - 0.5, "{:?}", f.heldout);
    assert!(
        f.heldout.nll < expert_nll + 0.15,
        "held-out {} vs expert {expert_nll}",
        f.heldout.nll
    );
    assert!(f.heldout.accuracy > 1.0 / 5.0 + 0.3, "{:?}", f.heldout);
}

#[test]
fn same_seed_same_weights_for_every_branch() {
    let cfg = FitConfig::default();
    let a = cfg.init_net(18, 81);
    let b = cfg.init_net(18, 81);
    let x = vec![0.25f32; 18];
    assert_eq!(a.forward_vec(&x), b.forward_vec(&x));
    let c = FitConfig { seed: 1, ..cfg }.init_net(18, 81);
    assert_ne!(a.forward_vec(&x), c.forward_vec(&x));
}

#[test]
fn entropy_bonus_raises_policy_entropy() {
    let mut rng = StdRng::seed_from_u64(3);
    let expert = Expert::new(3, 4, 8.0, &mut rng);
    let data = expert.dataset(1000, 4, &mut rng);
    let rows: Vec<usize> = (0..data.len()).collect();
    let entropy = |lam: f32| {
        let cfg = FitConfig {
            iterations: 300,
            entropy_weight: lam,
            ..synthetic_cfg()
        };
        let (net, _) = fit_net(&data, &rows, &cfg, "s", &mut |_| {}).unwrap();
        let mut h = 0.0;
        for i in 0..data.len() {
            let z = net.forward_vec(data.row(i));
            let m = z.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
            let e: Vec<f64> = z.iter().map(|&v| f64::from(v - m).exp()).collect();
            let s: f64 = e.iter().sum();
            h -= e.iter().map(|v| v / s * (v / s).ln()).sum::<f64>();
        }
        h / data.len() as f64
    };
    let (h0, h1) = (entropy(0.0), entropy(1.0));
    assert!(h1 > h0 + 0.1, "entropy with bonus {h1} vs without {h0}");
}

// ---------------------------------------------------------------------------------------
// The shipped demonstrations

#[test]
fn shipped_demos_heldout_nll_beats_uniform() {
    let set = load_demos(Path::new("demos"), &BRANCHES).unwrap();
    assert_eq!(set.branches.len(), 2);
    assert_eq!(set.anatomy_id, "kcl-mt");
    assert_eq!(set.obs_layout.dim, 18);
    assert_eq!(set.hash.len(), 16);
    let cfg = FitConfig {
        iterations: 150,
        folds: 2,
        ..FitConfig::default()
    };
    for b in &set.branches {
        assert_eq!(b.files.len(), 10, "{}", b.branch);
        let f = fit_branch(&b.data, &cfg, &b.branch, &mut |_| {}).unwrap();
        let u = uniform_nll(81);
        assert!(
            f.heldout.nll < u - 1.0,
            "{}: held-out NLL {} vs uniform {u}",
            b.branch,
            f.heldout.nll
        );
        assert!(f.heldout.accuracy > 0.2, "{}: {:?}", b.branch, f.heldout);
        assert!(f.train.nll < u - 1.0);
    }
}

#[test]
fn content_hash_is_stable_and_order_free() {
    let set = load_demos(Path::new("demos"), &BRANCHES).unwrap();
    let mut files: Vec<PathBuf> = set.branches.iter().flat_map(|b| b.files.clone()).collect();
    let h1 = mtnav::irl::content_hash(&files).unwrap();
    files.reverse();
    assert_eq!(mtnav::irl::content_hash(&files).unwrap(), h1);
    assert_eq!(h1, set.hash);
    files.pop();
    assert_ne!(mtnav::irl::content_hash(&files).unwrap(), h1);
}

// ---------------------------------------------------------------------------------------
// Models, R2 and R3

/// Short fits of both branches on the shipped demos, saved to `dir`.
fn quick_models(dir: &Path) -> Vec<IrlModel> {
    let set = load_demos(Path::new("demos"), &BRANCHES).unwrap();
    let cfg = FitConfig {
        iterations: 40,
        folds: 2,
        ..FitConfig::default()
    };
    let mut models = fit_demos(&set, &cfg, &mut |_, _| {}).unwrap();
    save_models(&mut models, dir).unwrap();
    models
}

#[test]
fn save_load_round_trip_gives_identical_rewards() {
    let dir = scratch("roundtrip");
    let models = quick_models(&dir);
    for b in BRANCHES {
        assert!(dir.join(format!("irl-{b}.safetensors")).exists());
        assert!(dir.join(format!("irl-{b}.json")).exists());
    }
    let loaded = IrlReward::load(&dir).unwrap();
    for m in &models {
        let l = loaded.model(&m.meta.branch).unwrap();
        assert_eq!(l.meta, m.meta);
        for d in shipped().iter().take(3) {
            for s in &d.steps {
                assert_eq!(m.rewards(&s.obs), l.rewards(&s.obs));
                assert_eq!(m.logits(&s.obs), l.logits(&s.obs));
            }
        }
    }
    // The JSON carries what the issue asks for.
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("irl-lica.json")).unwrap()).unwrap();
    for key in [
        "architecture",
        "observation",
        "action_set",
        "demos",
        "metrics",
        "fit",
        "reward_normalisation",
    ] {
        assert!(json.get(key).is_some(), "missing {key}");
    }
    assert_eq!(
        json["architecture"]["sizes"],
        serde_json::json!([18, 64, 64, 64, 81])
    );
    assert_eq!(json["action_set"], demo::ACTION_SET_ID);
    assert_eq!(json["observation"]["tracking"], "single");
    // Centred per state.
    let obs = &shipped()[0].steps[0].obs;
    let r = models[0].rewards(obs).unwrap();
    assert!(r.iter().sum::<f64>().abs() < 1e-4);
    assert!(models[0].logits(&obs[..17]).is_none());
}

#[test]
fn damaged_or_mismatched_model_files_are_errors_naming_the_file() {
    let dir = scratch("damaged");
    quick_models(&dir);
    let json = dir.join("irl-rica.json");
    let text = std::fs::read_to_string(&json).unwrap();
    std::fs::write(&json, text.replace("mtnav.ternary81.v1", "other.v2")).unwrap();
    let e = IrlReward::load(&dir).unwrap_err();
    assert!(matches!(e, IrlError::Model { .. }), "{e}");
    assert!(e.to_string().contains("irl-rica.json") && e.to_string().contains("action_set"));
    std::fs::write(&json, "{ not json").unwrap();
    let e = IrlReward::load(&dir).unwrap_err();
    assert!(e.to_string().contains("irl-rica.json"), "{e}");
    std::fs::remove_file(dir.join("irl-rica.safetensors")).unwrap();
    std::fs::write(&json, text).unwrap();
    let e = IrlReward::load(&dir).unwrap_err();
    assert!(e.to_string().contains("irl-rica.safetensors"), "{e}");
}

#[test]
fn irl_reward_checks_the_environment_layout() {
    let dir = scratch("layout");
    let models = quick_models(&dir);
    let r = IrlReward::from_models(models).unwrap();
    r.check(
        "kcl-mt",
        &ObsLayout::new(Tracking::Single, 3),
        2.0,
        ["lica", "rica"],
    )
    .unwrap();
    // A guidewire (single) model reads the guidewire part of a dual observation ...
    r.check("kcl-mt", &ObsLayout::new(Tracking::Dual, 3), 2.0, ["lica"])
        .unwrap();
    // ... but not another number of points per device.
    let e = r
        .check("kcl-mt", &ObsLayout::new(Tracking::Dual, 2), 2.0, ["lica"])
        .unwrap_err();
    assert!(
        matches!(&e, IrlError::EnvMismatch { field, .. } if field == "tracking_points"),
        "{e}"
    );
    let e = r
        .check("other", &ObsLayout::new(Tracking::Single, 3), 2.0, ["lica"])
        .unwrap_err();
    assert!(e.to_string().contains("anatomy"), "{e}");
    let e = r
        .check("kcl-mt", &ObsLayout::new(Tracking::Single, 3), 2.0, ["lva"])
        .unwrap_err();
    assert!(e.to_string().contains("lva"), "{e}");
}

#[test]
fn a_guidewire_model_rewards_the_guidewire_part_of_a_dual_observation() {
    let dir = scratch("dual");
    let r = IrlReward::from_models(quick_models(&dir)).unwrap();
    let (single, dual) = (
        ObsLayout::new(Tracking::Single, 3),
        ObsLayout::new(Tracking::Dual, 3),
    );
    let obs: Vec<f64> = (0..dual.dim())
        .map(|i| ((i * 37 % 23) as f64 / 11.5) - 1.0)
        .collect();
    let gw = dual.project(&obs, &single).unwrap();
    let a = [0.9, -0.2, 0.5, 0.0];
    let v = r.value_in("lica", &dual, &obs, &a);
    assert_eq!(v, r.value("lica", &gw, &a));
    assert_ne!(v, 0.0);
    // Changing only catheter values leaves R2 unchanged; changing the guidewire's does not.
    let mut cath = obs.clone();
    for i in dual.device(1, false) {
        cath[i] = -cath[i];
    }
    assert_eq!(r.value_in("lica", &dual, &cath, &a), v);
    let mut wire = obs.clone();
    wire[dual.device(0, false).start] += 0.5;
    assert_ne!(r.value_in("lica", &dual, &wire, &a), v);
}

#[test]
fn shaped_reward_is_dense_plus_alpha_irl_on_a_known_transition() {
    let dir = scratch("shaped");
    let models = quick_models(&dir);
    let irl = IrlReward::from_models(models).unwrap();
    let mut env = MtEnv::load(Path::new("configs/env.toml")).unwrap();
    irl.check_env(&env).unwrap();
    let anatomy = env.anatomy().clone();
    let layout = env.layout().clone();
    let target = TargetRef::new("rica", Split::Train, 3);
    let (region, t) = target.resolve(&anatomy).unwrap();
    let d = &shipped()[15];
    assert_eq!(d.meta.branch, "rica");
    let step = &d.steps[20];
    let before: Vec<f64> = step.obs.iter().map(|&v| f64::from(v)).collect();
    let after: Vec<f64> = step.next_obs.iter().map(|&v| f64::from(v)).collect();
    let action = [0.7, -0.2, 0.4, -0.9];
    let ctx = RewardContext {
        anatomy: &anatomy,
        target: &target,
        region,
        target_point: t.point,
        obs_before: &before,
        obs_after: &after,
        layout: &layout,
        action: &action,
        path_length_before: 120.0,
        path_length_after: 117.5,
        target_reached: false,
        step: 21,
    };
    let a = nearest(&action);
    assert_eq!(a, ActionId::from_levels([1, 0, 0, -1]).unwrap());
    let rica = irl.model("rica").unwrap();
    let expected_r2 = rica.reward(&step.obs, a).unwrap();
    let mut r2 = irl.clone();
    let got_r2 = r2.reward(&ctx);
    assert!(
        (got_r2 - expected_r2).abs() < 1e-9,
        "{got_r2} vs {expected_r2}"
    );
    // R2 reads the observation the action was taken from, with the target region's model.
    let lica = irl.model("lica").unwrap();
    assert_ne!(got_r2, lica.reward(&step.obs, a).unwrap());
    assert_ne!(got_r2, rica.reward(&step.next_obs, a).unwrap());
    let dense = DenseReward::default().reward(&ctx);
    assert!((dense - (-0.005 + 0.001 * 2.5)).abs() < 1e-12);
    let mut shaped = ShapedReward::new(irl.clone());
    assert_eq!(shaped.alpha, 0.001);
    assert_eq!(SHAPING_ALPHA, 0.001);
    shaped.reset(&ctx);
    let r3 = shaped.reward(&ctx);
    assert!((r3 - (dense + 0.001 * expected_r2)).abs() < 1e-12, "{r3}");

    // Through the environment: the same transition with R1 and with R3.
    let mut dense_env = env.clone();
    env.set_reward(Box::new(ShapedReward::new(irl.clone())));
    let target = TargetRef::new("lica", Split::Train, 0);
    let o0 = env.reset_to(&target, 0).unwrap();
    dense_env.reset_to(&target, 0).unwrap();
    let act = [1.0, 0.0, 1.0, 0.0];
    let t3 = env.step_checked(&act).unwrap();
    let t1 = dense_env.step_checked(&act).unwrap();
    let obs0: Vec<f32> = o0.iter().map(|&v| v as f32).collect();
    let r2 = irl
        .model("lica")
        .unwrap()
        .reward(&obs0, nearest(&act))
        .unwrap();
    assert!(
        (t3.reward - (t1.reward + 0.001 * r2)).abs() < 1e-12,
        "{} vs {} + 0.001·{r2}",
        t3.reward,
        t1.reward
    );
}

// ---------------------------------------------------------------------------------------
// Bad input

#[test]
fn empty_directory_is_an_error() {
    let dir = scratch("empty");
    let e = load_demos(&dir, &BRANCHES).unwrap_err();
    assert!(matches!(e, IrlError::NoDemos { .. }), "{e}");
    assert!(e.to_string().contains("no demonstrations"), "{e}");
    let e = load_demos(&dir.join("missing"), &BRANCHES).unwrap_err();
    assert!(e.to_string().contains("missing"), "{e}");
}

#[test]
fn one_branch_only_is_an_error() {
    let dir = scratch("one-branch");
    for d in shipped().iter().filter(|d| d.meta.branch == "lica") {
        std::fs::copy(&d.path, dir.join(d.path.file_name().unwrap())).unwrap();
    }
    let e = load_demos(&dir, &BRANCHES).unwrap_err();
    assert!(
        matches!(&e, IrlError::MissingBranch { branch, .. } if branch == "rica"),
        "{e}"
    );
    let msg = e.to_string();
    assert!(msg.contains("rica") && msg.contains("10 × lica"), "{msg}");
}

fn from_demos(demos: &[Demo]) -> Result<DemoSet, IrlError> {
    DemoSet::from_demos(Path::new("demos"), demos, &BRANCHES, "0".into())
}

#[test]
fn another_action_set_anatomy_or_obs_dim_is_an_error_naming_the_file() {
    let good = shipped();
    from_demos(&good).unwrap();

    let mut demos = good.clone();
    demos[3].meta.action_set = "someone.else.v9".into();
    let e = from_demos(&demos).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("action_set") && msg.contains("someone.else.v9"),
        "{msg}"
    );
    assert!(msg.contains(&demos[3].path.display().to_string()), "{msg}");

    let mut demos = good.clone();
    demos[12].meta.anatomy_id = "other-anatomy".into();
    let msg = from_demos(&demos).unwrap_err().to_string();
    assert!(
        msg.contains("anatomy_id") && msg.contains("other-anatomy"),
        "{msg}"
    );
    assert!(msg.contains(&demos[12].path.display().to_string()), "{msg}");

    let mut demos = good.clone();
    demos[5].meta.tracking = Tracking::Dual;
    demos[5].meta.obs_layout.dim = 30;
    let msg = from_demos(&demos).unwrap_err().to_string();
    assert!(msg.contains(&demos[5].path.display().to_string()), "{msg}");
    assert!(msg.contains("tracking"), "{msg}");

    let mut demos = good.clone();
    demos[7].steps[4].obs.pop();
    let msg = from_demos(&demos).unwrap_err().to_string();
    assert!(
        msg.contains("step 5: obs") && msg.contains("17 values"),
        "{msg}"
    );

    let mut demos = good.clone();
    demos[7].steps[2].obs[0] = f32::NAN;
    let msg = from_demos(&demos).unwrap_err().to_string();
    assert!(msg.contains("not finite"), "{msg}");

    let mut demos = good.clone();
    demos[0].meta.branch = "lva".into();
    let msg = from_demos(&demos).unwrap_err().to_string();
    assert!(msg.contains("`lva` is not one of"), "{msg}");
}

/// Writes `d` as a minimal MCAP demonstration (metadata record, `/demo/step`,
/// `/demo/summary`) with `action_set` in its metadata.
fn write_with_action_set(path: &Path, d: &Demo, action_set: &str) {
    use std::collections::BTreeMap;
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let none = BTreeMap::new();
    let s = w
        .add_schema(
            demo::SCHEMA_STEP.0,
            "jsonschema",
            demo::SCHEMA_STEP.1.as_bytes(),
        )
        .unwrap();
    let c = w.add_channel(s, demo::TOPIC_STEP, "json", &none).unwrap();
    let ss = w
        .add_schema(
            demo::SCHEMA_SUMMARY.0,
            "jsonschema",
            demo::SCHEMA_SUMMARY.1.as_bytes(),
        )
        .unwrap();
    let cs = w
        .add_channel(ss, demo::TOPIC_SUMMARY, "json", &none)
        .unwrap();
    let mut meta = d.meta.clone();
    meta.action_set = action_set.into();
    let mut md = BTreeMap::new();
    md.insert("format".to_string(), demo::FORMAT.to_string());
    md.insert("action_set".to_string(), action_set.to_string());
    md.insert("mtnav_version".to_string(), "0".to_string());
    md.insert("meta".to_string(), serde_json::to_string(&meta).unwrap());
    w.write_metadata(&mcap::records::Metadata {
        name: demo::METADATA_NAME.into(),
        metadata: md,
    })
    .unwrap();
    let header = |channel_id, sequence: u32| mcap::records::MessageHeader {
        channel_id,
        sequence,
        log_time: u64::from(sequence),
        publish_time: u64::from(sequence),
    };
    for (i, st) in d.steps.iter().enumerate() {
        w.write_to_known_channel(&header(c, i as u32 + 1), &serde_json::to_vec(st).unwrap())
            .unwrap();
    }
    let n = d.steps.len() as u32 + 1;
    w.write_to_known_channel(&header(cs, n), &serde_json::to_vec(&d.summary).unwrap())
        .unwrap();
    w.finish().unwrap();
}

#[test]
fn a_demo_file_with_another_action_set_is_rejected_with_its_name() {
    let dir = scratch("action-set");
    let demos = shipped();
    for d in &demos[1..] {
        std::fs::copy(&d.path, dir.join(d.path.file_name().unwrap())).unwrap();
    }
    // Control: the same writer with the right id gives a readable demonstration.
    let ok = dir.join("lica-t00-rewritten.mcap");
    write_with_action_set(&ok, &demos[0], demo::ACTION_SET_ID);
    load_demos(&dir, &BRANCHES).unwrap();
    write_with_action_set(&ok, &demos[0], "someone.else.v9");
    let e = load_demos(&dir, &BRANCHES).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("lica-t00-rewritten.mcap"), "{msg}");
    assert!(msg.contains("someone.else.v9"), "{msg}");
}

#[test]
fn too_few_demos_or_bad_settings_are_errors() {
    let mut rng = StdRng::seed_from_u64(1);
    let expert = Expert::new(3, 4, 2.0, &mut rng);
    let data = expert.dataset(50, 1, &mut rng);
    let e = fit_branch(&data, &FitConfig::default(), "x", &mut |_| {}).unwrap_err();
    assert!(matches!(e, IrlError::TooFewDemos { found: 1, .. }), "{e}");
    for cfg in [
        FitConfig {
            iterations: 0,
            ..FitConfig::default()
        },
        FitConfig {
            folds: 1,
            ..FitConfig::default()
        },
        FitConfig {
            learning_rate: f32::NAN,
            ..FitConfig::default()
        },
        FitConfig {
            hidden: vec![],
            ..FitConfig::default()
        },
    ] {
        assert!(matches!(cfg.validate(), Err(IrlError::Config { .. })));
    }
    let mut net = FitConfig::default().init_net(3, 4);
    let m = evaluate(&mut net, &data, &[]);
    assert_eq!(m.samples, 0);
    assert_eq!(fit::uniform_accuracy(81), 1.0 / 81.0);
}

#[test]
fn reward_map_covers_every_branch_and_draws() {
    let dir = scratch("map");
    let models = quick_models(&dir);
    let anatomy = mtnav::anatomy::Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    let m = &models[0];
    let map = mtnav::irl::show::reward_map(&anatomy, m, &Default::default()).unwrap();
    assert!(
        map.samples
            .iter()
            .all(|s| s.value.is_finite() && s.value >= 0.0)
    );
    for b in 0..anatomy.branches.len() {
        assert!(
            map.samples.iter().any(|s| s.branch == b),
            "branch {b} not sampled"
        );
    }
    assert_eq!(map.target.region, m.meta.branch);
    assert_eq!(map.region_means.len(), 2);
    let scene = mtnav::irl::show::map_scene(&anatomy, m, &map, &shipped());
    let out = dir.join("map.png");
    mtnav::plot::save(&scene, &out, 600).unwrap();
    assert!(std::fs::metadata(&out).unwrap().len() > 1000);
    // Another anatomy's model is refused.
    let mut other = m.clone();
    other.meta.anatomy_id = "elsewhere".into();
    assert!(mtnav::irl::show::reward_map(&anatomy, &other, &Default::default()).is_err());
}

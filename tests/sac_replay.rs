//! Episode replay: window sampling layout, masks, terminal flags, eviction; Pendulum port.

use mtnav::rl::{Env, EpisodeReplay, Pendulum, SeqBatch};
use rand::SeedableRng;
use rand::rngs::StdRng;

/// Observation of step `i` of episode `e` is `[e, i]`, action `[i]`, reward `i`.
fn fill(rp: &mut EpisodeReplay, e: usize, n: usize, terminated: bool) {
    rp.start_episode(&[e as f32, 0.0]);
    for i in 0..n {
        let last = i + 1 == n;
        rp.push(
            &[i as f32],
            i as f32,
            &[e as f32, (i + 1) as f32],
            terminated && last,
            !terminated && last,
        );
    }
}

#[test]
fn windows_have_consistent_layout_masks_and_done() {
    let mut rp = EpisodeReplay::new(2, 1, 1000);
    fill(&mut rp, 0, 5, true);
    fill(&mut rp, 1, 7, false);
    assert_eq!(rp.len(), 12);
    let mut rng = StdRng::seed_from_u64(0);
    let mut b = SeqBatch::new();
    let (bs, k, burn) = (64, 3, 2);
    rp.sample(bs, k, burn, &mut rng, &mut b);
    assert_eq!(b.obs.nrows(), (burn + k + 1) * bs);
    let mut saw_done = false;
    for s in 0..bs {
        // Find the first trained transition index from its action.
        let t0 = b.act[(s, 0)] as i64;
        let ep = b.obs[(burn * bs + s, 0)];
        assert!(
            b.weight[s] == 1.0,
            "first trained transition is always real"
        );
        let n = if ep == 0.0 { 5 } else { 7 };
        for p in 0..burn + k + 1 {
            let idx = t0 - burn as i64 + p as i64;
            let row = p * bs + s;
            let valid = idx >= 0 && idx <= n;
            assert_eq!(b.obs_mask[row], if valid { 1.0 } else { 0.0 });
            if valid {
                assert_eq!(b.obs[(row, 0)], ep);
                assert_eq!(b.obs[(row, 1)], idx as f32);
            } else {
                assert_eq!(b.obs[(row, 1)], 0.0);
            }
        }
        for kk in 0..k {
            let t = t0 + kk as i64;
            let row = kk * bs + s;
            let valid = t < n;
            assert_eq!(b.weight[row], if valid { 1.0 } else { 0.0 });
            if valid {
                assert_eq!(b.act[(row, 0)], t as f32);
                assert_eq!(b.rew[row], t as f32);
                let done = ep == 0.0 && t == n - 1;
                assert_eq!(b.done[row], if done { 1.0 } else { 0.0 });
                saw_done |= done;
            } else {
                assert_eq!(b.done[row], 0.0);
            }
        }
    }
    assert!(
        saw_done,
        "64 samples from 12 transitions should hit the terminal one"
    );
}

#[test]
fn oldest_episodes_are_evicted_whole() {
    let mut rp = EpisodeReplay::new(2, 1, 10);
    fill(&mut rp, 0, 4, false);
    fill(&mut rp, 1, 4, false);
    fill(&mut rp, 2, 4, false);
    assert_eq!(rp.len(), 8);
    assert_eq!(rp.num_episodes(), 2);
    let mut rng = StdRng::seed_from_u64(1);
    let mut b = SeqBatch::new();
    rp.sample(100, 1, 0, &mut rng, &mut b);
    for s in 0..100 {
        assert!(b.obs[(s, 0)] >= 1.0, "episode 0 was evicted");
    }
}

#[test]
fn open_episode_is_sampled() {
    let mut rp = EpisodeReplay::new(2, 1, 100);
    rp.start_episode(&[9.0, 0.0]);
    rp.push(&[0.5], 1.0, &[9.0, 1.0], false, false);
    let mut rng = StdRng::seed_from_u64(2);
    let mut b = SeqBatch::new();
    rp.sample(4, 1, 0, &mut rng, &mut b);
    assert_eq!(b.obs[(0, 0)], 9.0);
    assert_eq!(b.obs[(4, 1)], 1.0, "next observation row");
}

#[test]
fn pendulum_matches_gymnasium_step() {
    let mut env = Pendulum::new();
    let obs = env.set_state(0.5, 0.1);
    assert_eq!(obs.len(), 3);
    let st = env.step(&[0.5]); // u = 1 N·m
    let thdot = 0.1 + (3.0 * 10.0 / 2.0 * 0.5f64.sin() + 3.0 * 1.0) * 0.05;
    let th = 0.5 + thdot * 0.05;
    let (t, td) = env.state();
    assert!((td - thdot).abs() < 1e-12 && (t - th).abs() < 1e-12);
    assert!((st.reward - -(0.25 + 0.1 * 0.01 + 0.001)).abs() < 1e-12);
    assert!((st.obs[0] - th.cos() as f32).abs() < 1e-6 && (st.obs[2] - thdot as f32).abs() < 1e-6);
    // Torque saturates at ±2, speed at ±8; angle normalised in the cost.
    env.set_state(3.0 * std::f64::consts::PI, 7.99);
    let st = env.step(&[5.0]);
    assert!(env.state().1 <= 8.0);
    let cost = std::f64::consts::PI.powi(2) + 0.1 * 7.99f64.powi(2) + 0.001 * 4.0;
    assert!((st.reward + cost).abs() < 1e-6, "{}", st.reward);
    // 200-step truncation, never terminates.
    let mut env = Pendulum::no_velocity();
    assert_eq!(env.reset(3).len(), 2);
    for i in 0..200 {
        let st = env.step(&[0.0]);
        assert!(!st.terminated);
        assert_eq!(st.truncated, i == 199);
    }
    // Reset is deterministic per seed.
    assert_eq!(Pendulum::new().reset(42), Pendulum::new().reset(42));
}

#[test]
fn sample_with_draws_the_first_windows_from_the_other_buffer() {
    // Online episodes have observation[0] = 0 or 1, the "demonstration" episode 9.
    let mut online = EpisodeReplay::new(2, 1, 1000);
    fill(&mut online, 0, 6, false);
    fill(&mut online, 1, 6, true);
    let mut demo = EpisodeReplay::new(2, 1, 1000);
    fill(&mut demo, 9, 8, true);
    let mut rng = StdRng::seed_from_u64(3);
    let mut b = SeqBatch::new();
    let (bs, k, burn, n_demo) = (16, 2, 1, 5);
    online.sample_with(&demo, n_demo, bs, k, burn, &mut rng, &mut b);
    assert_eq!(b.demo_windows, n_demo);
    for s in 0..bs {
        // The first trained transition is always real; its observation names the episode.
        let ep = b.obs[(burn * bs + s, 0)];
        if s < n_demo {
            assert_eq!(ep, 9.0, "window {s} should come from the demonstrations");
        } else {
            assert!(
                ep == 0.0 || ep == 1.0,
                "window {s} should be online, got {ep}"
            );
        }
    }
    online.sample(bs, k, burn, &mut rng, &mut b);
    assert_eq!(b.demo_windows, 0);
}

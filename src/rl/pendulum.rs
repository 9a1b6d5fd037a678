//! Pendulum-v1, ported from Gymnasium (classic_control/pendulum.py), as the SAC check task.
//!
//! Dynamics: `θ̈ = 3g/(2l)·sin θ + 3/(m l²)·u`, semi-implicit Euler with dt = 0.05 s,
//! g = 10 m/s², m = 1 kg, l = 1 m, |θ̇| ≤ 8 rad/s, |u| ≤ 2 N·m. Reward
//! `−(angle_normalize(θ)² + 0.1 θ̇² + 0.001 u²)`, never terminates, truncated after 200 steps.
//! Start: θ ~ U[−π, π], θ̇ ~ U[−1, 1]. Observation `[cos θ, sin θ, θ̇]`; with
//! `no_velocity` it is `[cos θ, sin θ]` only (the memory test: velocity must be inferred
//! from the history). Actions in `[−1, 1]` are scaled to ±2 N·m.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::env::{Env, Step};

/// Pendulum-v1 environment.
#[derive(Clone, Debug)]
pub struct Pendulum {
    /// Drop θ̇ from the observation.
    pub no_velocity: bool,
    /// Time limit in steps (Gymnasium: 200).
    pub max_steps: usize,
    theta: f64,
    theta_dot: f64,
    t: usize,
}

pub const MAX_SPEED: f64 = 8.0;
pub const MAX_TORQUE: f64 = 2.0;
pub const DT: f64 = 0.05;
pub const G: f64 = 10.0;
pub const M: f64 = 1.0;
pub const L: f64 = 1.0;

fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl Pendulum {
    /// Full observation `[cos θ, sin θ, θ̇]`.
    pub fn new() -> Self {
        Self {
            no_velocity: false,
            max_steps: 200,
            theta: 0.0,
            theta_dot: 0.0,
            t: 0,
        }
    }

    /// Observation `[cos θ, sin θ]` (no angular velocity).
    pub fn no_velocity() -> Self {
        Self {
            no_velocity: true,
            ..Self::new()
        }
    }

    fn obs(&self) -> Vec<f32> {
        let mut o = vec![self.theta.cos() as f32, self.theta.sin() as f32];
        if !self.no_velocity {
            o.push(self.theta_dot as f32);
        }
        o
    }

    /// Sets `(θ, θ̇)` (rad, rad/s) and the step counter to zero; returns the observation.
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) -> Vec<f32> {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.t = 0;
        self.obs()
    }

    /// Current `(θ, θ̇)` in rad, rad/s.
    pub fn state(&self) -> (f64, f64) {
        (self.theta, self.theta_dot)
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for Pendulum {
    fn obs_dim(&self) -> usize {
        if self.no_velocity { 2 } else { 3 }
    }

    fn act_dim(&self) -> usize {
        1
    }

    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = StdRng::seed_from_u64(seed);
        self.theta = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
        self.t = 0;
        self.obs()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let u = (action[0] as f64 * MAX_TORQUE).clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + new_thdot * DT;
        self.theta_dot = new_thdot;
        self.t += 1;
        Step {
            obs: self.obs(),
            reward: -cost,
            terminated: false,
            truncated: self.t >= self.max_steps,
        }
    }
}

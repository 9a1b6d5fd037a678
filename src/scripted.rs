//! A scripted expert with privileged path knowledge: drives both devices to a target the way
//! an interventionalist does, using the centreline route that the agent never sees.
//!
//! Strategy (per control step):
//! - **Lead with the wire.** The guidewire advances while it is at most `lead_max_mm` ahead of
//!   the catheter; the catheter follows up over the arch while the wire leads by more than
//!   `lead_min_mm`, and stops `catheter_stop_mm` of path before the target (the access
//!   catheter does not enter the distal ICA).
//! - **Steer the J tip.** The tip's bending direction (tip relative to the wire 12 mm
//!   behind, perpendicular to the wire there) is turned toward the route point
//!   `look_ahead_mm` further along the centreline path, at up to the speed limit. Where that
//!   point lies in the next branch of the route (a junction ahead), the wire waits while the
//!   tip is turned away from it (up to `junction_wait` steps), so it does not pass the
//!   ostium with the tip pointing elsewhere.
//! - **Back out of wrong turns.** If the wire tip enters a branch off the route, or the path
//!   length to the target has grown `backoff_mm` beyond the best so far, the wire is pulled
//!   back `retract_mm` while rotating (always the same way, so retries probe new angles),
//!   then advances again. A catheter whose tip goes into a branch off the route backs out
//!   too, once it is `catheter_off_mm` deep or wedged (its tip dips into each ostium it
//!   rides past), and a wire that has looped back out of the catheter is pulled back to it.
//!
//! Actions are continuous speeds here; the recording studio maps them to its discrete set.

use crate::anatomy::{Anatomy, BranchPos, DistanceField, Vec3};
use crate::sim::{Actuation, DeviceId, Simulator};

/// Tuning of the scripted expert (mm, rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptedParams {
    pub lead_max_mm: f64,
    pub lead_min_mm: f64,
    pub catheter_stop_mm: f64,
    pub look_ahead_mm: f64,
    pub backoff_mm: f64,
    pub retract_mm: f64,
    /// Control steps the wire may wait at a junction for the tip to turn into the branch.
    pub junction_wait: u32,
    /// A catheter tip in a branch off the route backs out once it is this far (mm of path)
    /// beyond its best position (0 = at once). Riding the outer wall of the arch, the
    /// catheter's shaped tip dips a few millimetres into each ostium it passes (the left
    /// subclavian's on the way to the LCCA); backing out at once kept it there, 40–60 mm
    /// behind the wire, which then could not enter the LCCA without support.
    pub catheter_off_mm: f64,
    /// Pull a wire that has turned back out of the catheter (its tip more than 5 mm of path
    /// farther from the target than the catheter's: a loop in the arch) back to 5 mm ahead
    /// of the catheter tip, instead of pushing the loop on.
    pub pull_back_loops: bool,
    /// At a junction ahead, aim the J tip at the route's next branch `look_ahead_mm` past
    /// the point where its centreline leaves the parent's lumen (its ostium), instead of at
    /// the route point `look_ahead_mm` ahead: in a wide arch (30–40 mm) the centreline
    /// look-ahead lies in the middle of the aorta, below an ostium the wire rides past on
    /// the outer wall. Only after [`OSTIUM_AIM_AFTER`] back-outs without progress. On by
    /// default since 2026-12-20 (generated anatomies, seeds 0–9, every other held-out
    /// target: 394 / 400 reached with it, 372 without; kcl-mt's demonstrations unchanged).
    pub aim_past_ostium: bool,
    /// A catheter whose shaped tip has engaged a branch of the route beyond the wire's tip
    /// (the wire rode past that ostium: the catheter tip in the LCCA, the wire in the arch
    /// towards the brachiocephalic trunk) holds while the wire backs out, instead of backing
    /// out with it once the wire leads by less than half `lead_min_mm`; the wire then comes
    /// out through the catheter into the branch, as a clinician engages an ostium with the
    /// catheter first (not where the wire ran out through the catheter into a wrong branch
    /// below it). Measured on kcl-mt (`mtnav sim bench --perturbed 5`, this set to true):
    /// 98 / 100 perturbed navigations reached with it, 81 / 100 without (LICA 49 vs 27 of
    /// 50), the unperturbed ones unchanged (3,036 steps); generated anatomies
    /// (`examples/generated_expert.rs -- 5 0 2` and `-- 5 5 2`) 394 / 400 either way. On by
    /// default since 2026-12-21, with the contact configuration of that day (which without
    /// it reaches only the 10 RICA targets of `mtnav sim bench`; the shipped demos, models
    /// and training runs were redone with both). With `torsion = true` too since 2026-12-21
    /// (nineteenth session): with the contact configuration of that day the torsion model's
    /// navigation bench reaches 20 / 20 with it, 10 / 20 without (every LICA target lost;
    /// traced on lica:test:0: the catheter, engaged in the LCCA, backed out with the
    /// retracting wire); with the configuration of 2026-12-20 it had lost LICA targets
    /// there (0 / 10 against 10 / 10).
    pub hold_engaged_catheter: bool,
    /// Drive the catheter as a device whose tip plane twists (`None`: exactly when the
    /// simulator models torsion, `SimConfig::torsion`). With a rigid-torsion catheter its
    /// shaped tip keeps the plane the parallel-transported frame gives it, and the rules above
    /// were tuned (and the shipped demos recorded) so; a twisting catheter's tip settles in
    /// the plane of the vessel's bend — at the top of the arch, toward the outer wall and the
    /// ostia there — and the expert without these rules reached 39 of 100 perturbed
    /// navigations (`mtnav sim bench --perturbed 5` with `torsion = true`). With them:
    /// - its tip is turned toward the route [`CATHETER_LOOK_AHEAD_MM`] ahead of it while it
    ///   moves, as the wire's J tip is (without the retry offsets);
    /// - it counts as off the route only once its tip is [`CATHETER_OFF_DEPTH_MM`] outside
    ///   the lumen of every route branch (or it is stuck), not when its snapped position
    ///   flickers into a side branch at an ostium it rides past (a tip at the left
    ///   subclavian's ostium backed out and advanced in turn for 300 steps);
    /// - engaged in a route branch beyond the wire's tip (as for `hold_engaged_catheter`) it
    ///   advances into it instead of holding, so the wire comes out of it into that branch.
    pub twisting_catheter: Option<bool>,
}

impl Default for ScriptedParams {
    fn default() -> Self {
        ScriptedParams {
            lead_max_mm: 50.0,
            lead_min_mm: 25.0,
            catheter_stop_mm: 60.0,
            look_ahead_mm: 10.0,
            backoff_mm: 10.0,
            retract_mm: 20.0,
            junction_wait: 8,
            catheter_off_mm: 10.0,
            pull_back_loops: true,
            aim_past_ostium: true,
            hold_engaged_catheter: true,
            twisting_catheter: None,
        }
    }
}

impl ScriptedParams {
    /// The parameters of attempt `attempt` at one target: the defaults first, then the
    /// look-ahead drawn from 8–14 mm and the retraction from 15–30 mm (seeded by `attempt`,
    /// so reproducible). The expert's branch entry is sensitive to small differences of
    /// state (e.g. its rotation snapped to the recording studio's ±24° per step), so a retry
    /// should not repeat the failed approach exactly.
    pub fn varied(attempt: u32) -> Self {
        ScriptedParams::default().for_attempt(attempt)
    }

    /// These parameters for attempt `attempt` ([`Self::varied`] from them): unchanged for
    /// attempt 0, otherwise the look-ahead and retraction drawn as there.
    pub fn for_attempt(self, attempt: u32) -> Self {
        use rand::{Rng, SeedableRng};
        if attempt == 0 {
            return self;
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(0x5eed_0000 + attempt as u64);
        ScriptedParams {
            look_ahead_mm: rng.random_range(8.0..14.0),
            retract_mm: rng.random_range(15.0..30.0),
            ..self
        }
    }
}

/// Episodes the scripted expert may drive at one target before giving it up, each from the
/// insertion with the parameters of the next attempt ([`ScriptedParams::for_attempt`]): a
/// clinician whose approach fails withdraws and approaches again differently. `mtnav record
/// --auto` records so; [`run_with_retries`] drives so.
pub const ATTEMPTS: u32 = 8;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Advance,
    /// Pulling the wire back until its inserted length is below this (mm).
    Retract {
        until_mm: f64,
    },
}

/// A wire leading the catheter by more than `LOOP_LEAD_MM` whose tip is `LOOP_MARGIN_MM` of
/// path farther from the target than the catheter's has looped back out of it; it is
/// pulled back to `LOOP_MARGIN_MM` ahead of the catheter tip (mm).
const LOOP_LEAD_MM: f64 = 15.0;
const LOOP_MARGIN_MM: f64 = 5.0;
/// A catheter pushed this much further (mm) since its tip last got nearer the target is
/// stuck: in an off-route branch it is wedged there and backs out; on the route its body is
/// looping in the aorta and it holds.
const WEDGED_PUSH_MM: f64 = 30.0;

/// With `aim_past_ostium`, the back-outs (without progress) after which the J tip aims past
/// the ostium; the first approaches aim along the centreline as without it. (Alternating
/// the two aims in series of two back-outs reached 181 instead of 186 of 200 generated
/// targets, `examples/generated_expert.rs`.)
const OSTIUM_AIM_AFTER: u32 = 2;

/// With `twisting_catheter`: how far ahead along the route the catheter's tip is aimed (mm;
/// with the steering alone, the wire's 10 mm reached 0 of the 20 unperturbed navigations,
/// 20 mm 41 and 30 mm 48 of the 100 perturbed ones), and how far outside the route's lumen
/// its tip must be to count as off the route (mm).
const CATHETER_LOOK_AHEAD_MM: f64 = 30.0;
const CATHETER_OFF_DEPTH_MM: f64 = 5.0;

/// The scripted expert for one target.
#[derive(Debug, Clone)]
pub struct ScriptedController {
    params: ScriptedParams,
    /// Path lengths to the target from every centreline point.
    field: DistanceField,
    /// Branches on the route from the insertion point to the target.
    route: Vec<usize>,
    phase: Phase,
    best_path_mm: f64,
    /// Back-outs since the last real progress; each retry aims the tip at a new angle.
    retries: u32,
    /// Best path length (mm) when progress was last counted.
    progress_mm: f64,
    /// Consecutive steps that looked like a wrong turn.
    strikes: u32,
    /// Steps in a row the J tip has been turned more than 0.6 rad away from the branch of
    /// a junction ahead.
    waited: u32,
    /// The catheter tip's best path length to the target so far (mm), and the catheter's
    /// inserted length when it was reached (mm).
    cath_best_mm: f64,
    cath_best_at_mm: f64,
    /// With `aim_past_ostium`: for each branch of the route after the first, its aim point
    /// past the ostium (mm).
    ostium_aims: Vec<(usize, Vec3)>,
}

/// The point `beyond` mm (of centreline arc) past where branch `child`'s centreline leaves
/// the lumen of `parent` (its first point, walking from the end at the junction, farther
/// from every parent segment than the parent's radius there), or the child's far end.
fn past_ostium(anatomy: &Anatomy, parent: usize, child: usize, beyond: f64) -> Vec3 {
    let (pb, cb) = (&anatomy.branches[parent], &anatomy.branches[child]);
    // Distance from p to the parent's lumen (mm; < 0 inside).
    let clearance = |p: &Vec3| pb.nearest_lumen(p).0;
    let n = cb.points.len();
    // Walk the child from its end at the parent: point k of the walk is `at(k)`.
    let forward = clearance(&cb.points[0]) <= clearance(&cb.points[n - 1]);
    let at = |k: usize| if forward { k } else { n - 1 - k };
    let exit = at((0..n)
        .find(|&k| clearance(&cb.points[at(k)]) > 0.0)
        .unwrap_or(n - 1));
    let s = cb.arc[exit] + if forward { beyond } else { -beyond };
    anatomy.position(&cb.at_arc(child, s))
}

impl ScriptedController {
    /// A controller heading for `target` (a centreline position).
    pub fn new(anatomy: &Anatomy, target: BranchPos, params: ScriptedParams) -> Self {
        let (_, route) = anatomy.route(anatomy.insertion.pos, target);
        let ostium_aims = if params.aim_past_ostium {
            route
                .windows(2)
                .map(|w| (w[1], past_ostium(anatomy, w[0], w[1], params.look_ahead_mm)))
                .collect()
        } else {
            Vec::new()
        };
        ScriptedController {
            ostium_aims,
            params,
            field: anatomy.distance_field(target),
            route,
            phase: Phase::Advance,
            best_path_mm: f64::INFINITY,
            retries: 0,
            progress_mm: f64::INFINITY,
            strikes: 0,
            waited: 0,
            cath_best_mm: f64::INFINITY,
            cath_best_at_mm: 0.0,
        }
    }

    /// Path length (mm) from a point, snapped to the centreline, to the target.
    pub fn path_to_target(&self, anatomy: &Anatomy, p: &Vec3) -> f64 {
        self.field.path_length(&anatomy.branches, &anatomy.snap(p))
    }

    /// The route point `ahead` mm closer to the target than the centreline position `from`.
    fn look_ahead(&self, anatomy: &Anatomy, from: &BranchPos, ahead: f64) -> Vec3 {
        let here = self.field.path_length(&anatomy.branches, from);
        let goal = (here - ahead).max(0.0);
        // The centreline point on the route whose path length is closest to `goal`, among
        // points reachable within `ahead` + a margin of the current position.
        let start = anatomy.position(from);
        let mut best = (f64::INFINITY, start);
        for &b in &self.route {
            let br = &anatomy.branches[b];
            for (i, p) in br.points.iter().enumerate() {
                if (p - start).norm() > ahead * 2.0 + 5.0 {
                    continue;
                }
                let pos = if i < br.segments() {
                    BranchPos {
                        branch: b,
                        segment: i,
                        t: 0.0,
                    }
                } else {
                    BranchPos {
                        branch: b,
                        segment: i - 1,
                        t: 1.0,
                    }
                };
                let d = (self.field.path_length(&anatomy.branches, &pos) - goal).abs();
                if d < best.0 {
                    best = (d, *p);
                }
            }
        }
        best.1
    }

    /// The expert's state in one line (phase, back-outs since progress, best path lengths to
    /// the target in mm), for traces.
    pub fn state(&self) -> String {
        format!(
            "{:?}, retries {}, best wire path {:.0} mm, best catheter path {:.0} mm",
            self.phase, self.retries, self.best_path_mm, self.cath_best_mm
        )
    }

    /// Speeds for [guidewire, catheter] this control step.
    pub fn act(&mut self, anatomy: &Anatomy, sim: &Simulator) -> [Actuation; 2] {
        let p = self.params;
        let vmax = sim.config().max_translation_mm_s;
        let wmax = sim.config().max_rotation_rad_s;
        let tip = sim.tip(DeviceId::Guidewire);
        let tip_pos = anatomy.snap(&tip);
        let path = self.field.path_length(&anatomy.branches, &tip_pos);
        let off_route = !self.route.contains(&tip_pos.branch);
        let lw = sim.inserted(DeviceId::Guidewire);
        let lc = sim.inserted(DeviceId::Catheter);
        let lead = lw - lc;
        let twisting = p.twisting_catheter.unwrap_or(sim.config().torsion);
        let cath_tip = sim.tip(DeviceId::Catheter);
        let cath_pos = anatomy.snap(&cath_tip);
        let cath_path = self.field.path_length(&anatomy.branches, &cath_pos);
        // The wire has left the catheter and turned back (a loop in the arch).
        let looped = p.pull_back_loops && lead > LOOP_LEAD_MM && path > cath_path + LOOP_MARGIN_MM;

        if let Phase::Retract { until_mm } = self.phase {
            if lw <= until_mm {
                self.phase = Phase::Advance;
                self.best_path_mm = path;
            }
        } else if looped {
            self.retract_until(lc + LOOP_MARGIN_MM);
        } else if off_route || path > self.best_path_mm + p.backoff_mm {
            // Two steps in a row, so one flicker of the snapped position at a branch ostium
            // does not start a retry.
            self.strikes += 1;
            if self.strikes >= 2 {
                self.retract_until((lw - p.retract_mm).max(0.0));
            }
        } else {
            self.strikes = 0;
        }
        self.best_path_mm = self.best_path_mm.min(path);
        // Real progress (a new best by more than the back-off margin) ends the retry series.
        if path < self.progress_mm - p.backoff_mm {
            self.progress_mm = path;
            self.retries = 0;
        }

        // The catheter follows the wire while both tips are on the route and the catheter is
        // far enough from the target; off the route it backs out. The wire leads by
        // lead_min..lead_max, or further while the catheter cannot follow.
        // A new best counts when it is 1 mm better, so the inserted length it was reached at
        // marks real progress, not the tip's jitter.
        if cath_path < self.cath_best_mm - 1.0 {
            self.cath_best_mm = cath_path;
            self.cath_best_at_mm = lc;
        }
        // Pushed WEDGED_PUSH_MM further without its tip getting on.
        let cath_stuck = lc > self.cath_best_at_mm + WEDGED_PUSH_MM;
        // Off the route: deeper than `catheter_off_mm` beyond its best, or stuck (wedged in
        // an ostium, its body buckling): it backs out. Stuck on the route, its body is looping
        // in the aorta (the wire loses its support, the pushed length is lost): it holds
        // until its tip moves on again.
        let cath_off = !self.route.contains(&cath_pos.branch)
            && (cath_stuck
                || if twisting {
                    let outside = self
                        .route
                        .iter()
                        .map(|&b| anatomy.branches[b].nearest_lumen(&cath_tip).0)
                        .fold(f64::INFINITY, f64::min);
                    outside > CATHETER_OFF_DEPTH_MM
                } else {
                    cath_path > self.cath_best_mm + p.catheter_off_mm
                });
        let cath_may_follow =
            !cath_off && !cath_stuck && !off_route && cath_path > p.catheter_stop_mm;
        let mut wire = Actuation::default();
        let mut cath = Actuation::default();
        match self.phase {
            Phase::Retract { .. } => {
                wire.translation_mm_s = -vmax;
                // Turning while backing out: each retry meets the junction at a new angle.
                wire.rotation_rad_s = wmax;
            }
            Phase::Advance => {
                let mut ahead = self.look_ahead(anatomy, &tip_pos, p.look_ahead_mm);
                if self.retries >= OSTIUM_AIM_AFTER && !self.ostium_aims.is_empty() {
                    let next = anatomy.snap(&ahead).branch;
                    if next != tip_pos.branch
                        && let Some(&(_, aim)) = self.ostium_aims.iter().find(|(b, _)| *b == next)
                    {
                        ahead = aim;
                    }
                }
                let aim = self.aim_error(sim, &ahead);
                wire.rotation_rad_s = turn_speed(sim, aim);
                if lead < p.lead_max_mm || !cath_may_follow {
                    let turned_away = aim.is_some_and(|a| a.abs() > 0.6)
                        && anatomy.snap(&ahead).branch != tip_pos.branch;
                    let wait = turned_away && self.waited < p.junction_wait;
                    // The count restarts once the tip is aligned or past the junction.
                    self.waited = if turned_away { self.waited + 1 } else { 0 };
                    if !wait {
                        wire.translation_mm_s = vmax;
                    }
                }
            }
        }
        let retracting = matches!(self.phase, Phase::Retract { .. });
        // The catheter's tip has engaged a branch of the route beyond the wire's tip (its
        // shaped tip in the ostium the wire rode past): the wire backs into it and comes out
        // there, so it holds — but not where the wire ran out through the catheter into a
        // wrong branch below it (the catheter in the CCA, the wire in the ECA), where its tip
        // would aim the wire there again.
        let cath_engaged = p.hold_engaged_catheter
            && self.route.contains(&cath_pos.branch)
            && !anatomy.is_within(tip_pos.branch, cath_pos.branch)
            && cath_path + p.backoff_mm < path;
        if cath_off || (retracting && lead < 0.5 * p.lead_min_mm && !cath_engaged) {
            // Off the route, or the retracting wire would slip back into the catheter (whose
            // shaped tip would then aim it): the catheter backs out too.
            cath.translation_mm_s = -vmax;
        } else if cath_may_follow && !retracting && lead > p.lead_min_mm {
            cath.translation_mm_s = vmax;
        } else if twisting
            && cath_engaged
            && !cath_off
            && !cath_stuck
            && cath_path > p.catheter_stop_mm
        {
            // Engaged in the route's next branch: in, so the wire comes out there.
            cath.translation_mm_s = vmax;
        }
        if twisting && cath.translation_mm_s != 0.0 {
            let ahead = self.look_ahead(anatomy, &cath_pos, CATHETER_LOOK_AHEAD_MM);
            cath.rotation_rad_s = turn_speed(
                sim,
                bend_error(sim, DeviceId::Catheter, CATHETER_BEND_MM, &ahead),
            );
        }
        [wire, cath]
    }

    /// [`Self::act`] as the environment's normalised action `[gw_trans, gw_rot, cath_trans,
    /// cath_rot]` (each speed over its limit in the simulator's config, in [−1, 1]).
    pub fn act_normalised(&mut self, anatomy: &Anatomy, sim: &Simulator) -> [f64; 4] {
        let act = self.act(anatomy, sim);
        let cfg = sim.config();
        [
            act[0].translation_mm_s / cfg.max_translation_mm_s,
            act[0].rotation_rad_s / cfg.max_rotation_rad_s,
            act[1].translation_mm_s / cfg.max_translation_mm_s,
            act[1].rotation_rad_s / cfg.max_rotation_rad_s,
        ]
    }

    /// Starts pulling the wire back until its inserted length is `until_mm`, as a new retry
    /// (the next approach aims at a new angle).
    fn retract_until(&mut self, until_mm: f64) {
        self.strikes = 0;
        self.phase = Phase::Retract { until_mm };
        self.retries += 1;
    }

    /// Signed angle (rad, in (−π, π]) from the wire's J-tip bending direction to the route
    /// point `ahead` ([`bend_error`]), offset after back-outs by ±0.5, ±1.0, … rad in turn,
    /// so a retry never repeats the failed approach. Turning the device by it at up to the
    /// speed limit steers the tip; within ±0.35 rad the expert does not turn.
    fn aim_error(&self, sim: &Simulator, ahead: &Vec3) -> Option<f64> {
        let mag = 0.5 * self.retries.div_ceil(2) as f64;
        let offset = if self.retries % 2 == 1 { mag } else { -mag };
        let angle = bend_error(sim, DeviceId::Guidewire, WIRE_BEND_MM, ahead)? + offset;
        Some(
            (angle + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI,
        )
    }
}

/// Where the shaped tips' bending direction is measured (mm from the tip): the tip relative
/// to the device this far behind it, perpendicular to the device there. The wire's J (12.1 mm
/// radius, 72°) bends within its last ~15 mm, the catheter's (20 mm, 45°) within ~16 mm.
const WIRE_BEND_MM: f64 = 12.0;
const CATHETER_BEND_MM: f64 = 16.0;

/// The rotation speed (rad/s) that turns a tip by its aim error `aim` (rad) within one control
/// step, at most the speed limit; none within ±0.35 rad or without an aim.
fn turn_speed(sim: &Simulator, aim: Option<f64>) -> f64 {
    let wmax = sim.config().max_rotation_rad_s;
    match aim {
        Some(a) if a.abs() >= 0.35 => (a * sim.config().control_hz).clamp(-wmax, wmax),
        _ => 0.0,
    }
}

/// Signed angle (rad, in (−π, π]) from device `d`'s tip bending direction to the point
/// `ahead`, about the device `base_mm` behind its tip (None where either direction is
/// undefined); rotating the device by +θ turns its bending direction by +θ about the
/// tangent (right-handed).
fn bend_error(sim: &Simulator, d: DeviceId, base_mm: f64, ahead: &Vec3) -> Option<f64> {
    let tip = sim.tip(d);
    let base = sim.point_from_tip(d, base_mm);
    let behind = sim.point_from_tip(d, base_mm + 2.0);
    let t = (base - behind).try_normalize(1e-9)?;
    let perp = |v: Vec3| (v - t * t.dot(&v)).try_normalize(1e-9);
    let (bend, want) = (perp(tip - base)?, perp(ahead - base)?);
    Some(bend.cross(&want).dot(&t).atan2(bend.dot(&want)))
}

/// One scripted episode through the environment: the final info, both tips after reset
/// and after every control step ([guidewire, catheter], mm, simulation frame), and the
/// environment's transitions (observations o₀…oₙ, normalised actions, rewards of the
/// environment's reward) for learning from the expert.
#[derive(Debug, Clone)]
pub struct ScriptedEpisode {
    pub info: crate::env::Info,
    pub tips: Vec<[Vec3; 2]>,
    pub obs: Vec<crate::env::Obs>,
    pub actions: Vec<[f64; crate::env::ACT_DIM]>,
    pub rewards: Vec<f64>,
    /// The episode ended at the target (no bootstrapping from the last observation).
    pub terminated: bool,
}

/// Resets `env` to `target` with `seed` and lets the scripted expert (default parameters)
/// drive both devices until the episode ends (`mtnav sim run`, the report's demonstrator).
pub fn run_episode(
    env: &mut crate::env::MtEnv,
    target: &crate::env::TargetRef,
    seed: u64,
) -> Result<ScriptedEpisode, crate::env::EnvError> {
    run_episode_noisy(env, target, seed, 0.0)
}

/// [`run_episode`] with Gaussian noise of standard deviation `noise` added to every
/// normalised action component (then clamped to [−1, 1]; the stored action is the applied
/// one), drawn from `seed`: the expert then also shows how it recovers from states off its
/// own path (noise injection as in DART, Laskey et al. 2017, which however labels with the
/// clean action). The expert transitions of `mtnav train`.
pub fn run_episode_noisy(
    env: &mut crate::env::MtEnv,
    target: &crate::env::TargetRef,
    seed: u64,
    noise: f64,
) -> Result<ScriptedEpisode, crate::env::EnvError> {
    run_episode_observed(env, target, seed, noise, &mut |_| {})
}

/// [`run_episode_noisy`], calling `after_step` with the environment after every control step
/// (the navigation benchmark reads the simulator there).
pub fn run_episode_observed(
    env: &mut crate::env::MtEnv,
    target: &crate::env::TargetRef,
    seed: u64,
    noise: f64,
    after_step: &mut dyn FnMut(&crate::env::MtEnv),
) -> Result<ScriptedEpisode, crate::env::EnvError> {
    run_episode_with(
        env,
        target,
        seed,
        noise,
        ScriptedParams::default(),
        after_step,
    )
}

/// The expert at `target` as `mtnav record --auto` drives it: up to `attempts` episodes (seed
/// 0, no noise), attempt k with `params.for_attempt(k)`, until one reaches the target. Returns
/// the last episode and how many were driven.
pub fn run_with_retries(
    env: &mut crate::env::MtEnv,
    target: &crate::env::TargetRef,
    attempts: u32,
    params: ScriptedParams,
) -> Result<(ScriptedEpisode, u32), crate::env::EnvError> {
    let mut attempt = 0;
    loop {
        let ep = run_episode_with(
            env,
            target,
            0,
            0.0,
            params.for_attempt(attempt),
            &mut |_| {},
        )?;
        attempt += 1;
        if ep.info.success || attempt >= attempts {
            return Ok((ep, attempt));
        }
    }
}

/// [`run_episode_observed`] with the expert's parameters `params`.
pub fn run_episode_with(
    env: &mut crate::env::MtEnv,
    target: &crate::env::TargetRef,
    seed: u64,
    noise: f64,
    params: ScriptedParams,
    after_step: &mut dyn FnMut(&crate::env::MtEnv),
) -> Result<ScriptedEpisode, crate::env::EnvError> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let obs0 = env.reset_to(target, seed)?;
    let anatomy = env.anatomy().clone();
    let (_, t) = target.resolve(&anatomy)?;
    let mut ctl = ScriptedController::new(&anatomy, t.pos, params);
    let tips = |env: &crate::env::MtEnv| {
        [
            env.sim().tip(DeviceId::Guidewire),
            env.sim().tip(DeviceId::Catheter),
        ]
    };
    let mut ep = ScriptedEpisode {
        info: env.info().clone(),
        tips: vec![tips(env)],
        obs: vec![obs0],
        actions: Vec::new(),
        rewards: Vec::new(),
        terminated: false,
    };
    loop {
        let a = ctl.act_normalised(&anatomy, env.sim()).map(|x| {
            let e: f64 = if noise > 0.0 {
                noise * rng.sample::<f64, _>(rand_distr::StandardNormal)
            } else {
                0.0
            };
            (x + e).clamp(-1.0, 1.0)
        });
        let tr = env.step_checked(&a)?;
        after_step(env);
        ep.tips.push(tips(env));
        ep.actions.push(a);
        ep.rewards.push(tr.reward);
        ep.obs.push(tr.obs);
        if tr.terminated || tr.truncated {
            ep.info = tr.info;
            ep.terminated = tr.terminated;
            return Ok(ep);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varied_parameters_start_at_the_defaults_and_stay_in_their_ranges() {
        let d = ScriptedParams::default();
        assert_eq!(ScriptedParams::varied(0), d);
        let draws: Vec<_> = (1..8).map(ScriptedParams::varied).collect();
        for p in &draws {
            assert!((8.0..14.0).contains(&p.look_ahead_mm), "{p:?}");
            assert!((15.0..30.0).contains(&p.retract_mm), "{p:?}");
            assert_eq!(p.junction_wait, d.junction_wait);
        }
        // Reproducible, and no two attempts alike.
        assert_eq!(
            ScriptedParams::varied(3).look_ahead_mm,
            draws[2].look_ahead_mm
        );
        for (i, a) in draws.iter().enumerate() {
            for b in &draws[i + 1..] {
                assert_ne!(a.look_ahead_mm, b.look_ahead_mm);
            }
        }
    }
}

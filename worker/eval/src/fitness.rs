//! Fitness functions and episode metrics, as pure functions of a [`Trajectory`], so each
//! formula is unit-tested on synthetic trajectories.

use crate::episode::{StepRecord, Trajectory};
use neatwalk_shared::biped::{StandConfig, WalkConfig, WalkDistanceConfig};
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// The reference's standing fitness (SEED-SPEC §9, code form):
/// `base - hw*sum|z - h0|/(h0 N) - pw*sum|pitch/pi|/N - vw*|sum v|/N`, N = steps survived.
/// With `full_episode`, N is the episode's full length and only survived steps earn
/// `base`, so an early fall scores low instead of averaging a few good steps.
pub fn stand(t: &Trajectory, c: &StandConfig) -> f64 {
    let survived = t.records.len() as f64;
    if survived == 0.0 {
        return 0.0;
    }
    let height: f64 = t.records.iter().map(|r| (r.torso_z - c.target_height).abs()).sum();
    let pitch: f64 = t.records.iter().map(|r| (r.pitch / PI).abs()).sum();
    let velocity: f64 = t.records.iter().map(|r| r.vx).sum::<f64>().abs();
    let penalties = c.height_weight * height / c.target_height + c.pitch_weight * pitch + c.velocity_weight * velocity;
    if c.full_episode {
        let n = t.total_steps.max(1) as f64;
        (c.base * survived - penalties) / n
    } else {
        c.base - penalties / survived
    }
}

/// The per-leg checkpoint sweep of the reference's walking fitness.
struct Sweep {
    checkpoints: Vec<f64>,
    next: usize,
    up: bool,
}

impl Sweep {
    fn new(c: &WalkConfig) -> Sweep {
        let n = c.checkpoints;
        let checkpoints = (0..n).map(|k| -c.sweep + 2.0 * c.sweep * k as f64 / (n - 1) as f64).collect();
        Sweep { checkpoints, next: 0, up: true }
    }

    /// Checkpoints passed at this leg angle; `reversed` is set when the sweep flips.
    fn advance(&mut self, angle: f64, reversed: &mut bool) -> u32 {
        let mut passed = 0;
        loop {
            let cp = self.checkpoints[self.next];
            let crossed = if self.up { angle >= cp } else { angle <= cp };
            if !crossed {
                return passed;
            }
            passed += 1;
            let last = self.checkpoints.len() - 1;
            if self.up && self.next == last {
                self.up = false;
                self.next = last - 1;
                *reversed = true;
            } else if !self.up && self.next == 0 {
                self.up = true;
                self.next = 1;
                *reversed = true;
            } else if self.up {
                self.next += 1;
            } else {
                self.next -= 1;
            }
        }
    }
}

/// The reference's walking fitness (SEED-SPEC §9, code form): `base + cw*C/N + dw*D`.
/// Each leg (angle = hip + pitch) sweeps the checkpoints from the bottom, so the ones
/// below the starting angle are "passed" at step 0: the reference's free points, kept
/// here on purpose (`biped-walk-distance` is the clean objective).
pub fn walk(t: &Trajectory, c: &WalkConfig) -> f64 {
    let n = t.records.len();
    if n == 0 {
        return 0.0;
    }
    let mut sweeps = [Sweep::new(c), Sweep::new(c)];
    let mut score = 0.0;
    let mut distance = 0.0;
    let mut since_reversal = u32::MAX;
    let mut prev: Option<&StepRecord> = None;
    for r in &t.records {
        for (leg, sweep) in sweeps.iter_mut().enumerate() {
            let mut reversed = false;
            score += c.checkpoint_reward * f64::from(sweep.advance(r.leg_angle[leg], &mut reversed));
            if reversed && leg == 0 {
                since_reversal = 0;
            }
        }
        if let Some(p) = prev {
            let (dr, dl) = (r.leg_angle[0] - p.leg_angle[0], r.leg_angle[1] - p.leg_angle[1]);
            if dr * dl > 0.0 {
                score -= c.same_direction_penalty;
            }
            if since_reversal < c.switch_window {
                distance += r.torso_x - p.torso_x;
            }
        }
        if since_reversal >= c.switch_window {
            score -= c.idle_penalty;
        }
        if r.pitch.abs() > PI / 2.0 {
            score -= c.tilt_penalty;
        }
        since_reversal = since_reversal.saturating_add(1);
        prev = Some(r);
    }
    c.base + c.checkpoint_weight * score / n as f64 + c.distance_weight * distance
}

/// Alternating steps per leg (right, left): a touchdown ahead of the other foot counts
/// only if the last counted step was the other leg's, so shuffling one foot forward
/// again and again (a gait NEAT finds early) is one step, not many.
pub fn steps_per_leg(t: &Trajectory) -> [u32; 2] {
    steps_in(&t.records)
}

/// [`steps_per_leg`] over a stretch of records (which starts on both feet).
fn steps_in(records: &[StepRecord]) -> [u32; 2] {
    let mut steps = [0u32; 2];
    for (_, leg) in alternating_steps(records) {
        steps[leg] += 1;
    }
    steps
}

/// The alternating steps of a stretch of records (which starts on both feet), in order:
/// the record at which each counted touchdown happened, and the leg (0 right, 1 left).
fn alternating_steps(records: &[StepRecord]) -> impl Iterator<Item = (usize, usize)> + '_ {
    // The robot starts on both feet: the first landing is not a step.
    let mut was = [true, true];
    let mut last: Option<usize> = None;
    records.iter().enumerate().flat_map(move |(i, r)| {
        let mut taken = [None, None];
        for leg in 0..2 {
            if r.contact[leg] && !was[leg] && r.foot_x[leg] > r.foot_x[1 - leg] && last != Some(leg) {
                taken[leg] = Some((i, leg));
                last = Some(leg);
            }
            was[leg] = r.contact[leg];
        }
        taken.into_iter().flatten()
    })
}

/// Upright, as the walking objective counts it: |pitch| and torso height within bounds.
fn is_upright(r: &StepRecord, c: &WalkDistanceConfig) -> bool {
    r.pitch.abs() < c.upright_pitch && r.torso_z > c.upright_height
}

/// Step records in one whole second: the seconds that the survival gates and the speed
/// cap count are the same ones.
fn records_per_second(t: &Trajectory) -> usize {
    (1.0 / t.dt).round().max(1.0) as usize
}

/// Forward distance of the torso at the last step the robot was upright.
pub fn upright_distance(t: &Trajectory, c: &WalkDistanceConfig) -> f64 {
    t.records.iter().rev().find(|r| is_upright(r, c)).map_or(0.0, |r| r.torso_x - t.start_x)
}

/// [`upright_distance`] with each whole second's progress counted up to `speed_cap` m/s
/// (the last, partial second up to its share); backward seconds count in full. With no
/// second over the cap it is the upright distance (up to rounding).
pub fn speed_capped_distance(t: &Trajectory, c: &WalkDistanceConfig) -> f64 {
    let Some(last) = t.records.iter().rposition(|r| is_upright(r, c)) else {
        return 0.0;
    };
    let per_second = records_per_second(t);
    let mut from = t.start_x;
    let mut distance = 0.0;
    for second in t.records[..=last].chunks(per_second) {
        let to = second[second.len() - 1].torso_x;
        distance += (to - from).min(c.speed_cap * second.len() as f64 * t.dt);
        from = to;
    }
    distance
}

/// Our walking objective (see `WalkDistanceConfig`): distance at the last upright moment
/// (at most `stride_cap` per alternating step, plus one stride, and with `speed_cap` at
/// most that much a second), a bonus for alternating steps, a penalty for a tilted torso,
/// survival, and a fixed price for a fall.
pub fn walk_distance(t: &Trajectory, c: &WalkDistanceConfig) -> f64 {
    if t.records.is_empty() {
        return 0.0;
    }
    let steps = steps_per_leg(t);
    let alternating = steps[0].min(steps[1]).min(c.max_bonus_steps);
    let distance = if c.speed_cap > 0.0 { speed_capped_distance(t, c) } else { upright_distance(t, c) };
    let distance =
        if c.stride_cap > 0.0 { distance.min(c.stride_cap * f64::from(steps[0] + steps[1] + 1)) } else { distance };
    let mean_pitch = t.records.iter().map(|r| r.pitch.abs()).sum::<f64>() / t.records.len() as f64;
    let survival = if c.survival_speed > 0.0 || c.survival_steps > 0 {
        moving_seconds(t, c.survival_speed, c.survival_steps) / (t.total_steps.max(1) as f64 * t.dt)
    } else {
        t.records.len() as f64 / t.total_steps.max(1) as f64
    };
    c.distance_weight * distance + c.step_bonus * f64::from(alternating) - c.pitch_penalty * mean_pitch
        + c.survival_weight * survival
        - if t.fell { c.fall_penalty } else { 0.0 }
}

/// The whole seconds of an episode (from its start, each complete) in which the torso
/// went at least `speed` m forward and at least `steps` alternating steps (as
/// [`steps_per_leg`] counts them) were taken: the survival a walking objective counts
/// when standing, or shuffling one foot, must not pay.
pub fn moving_seconds(t: &Trajectory, speed: f64, steps: u32) -> f64 {
    let per_second = records_per_second(t);
    let mut taken = vec![0u32; t.records.len() / per_second + 1];
    for (i, _) in alternating_steps(&t.records) {
        taken[i / per_second] += 1;
    }
    let mut from = t.start_x;
    let mut seconds = 0.0;
    for (second, &stepped) in t.records.chunks_exact(per_second).zip(&taken) {
        let to = second[per_second - 1].torso_x;
        if to - from >= speed && stepped >= steps {
            seconds += per_second as f64 * t.dt;
        }
        from = to;
    }
    seconds
}

/// Length of the window the walking criterion is judged on (s).
pub const WALK_WINDOW_SECONDS: f64 = 8.0;
/// Largest mean |torso pitch| (rad, about 20 degrees) of a gait that counts as walking.
pub const WALK_MAX_MEAN_PITCH: f64 = 0.35;

/// Whether a stretch of an episode is walking: at least 2 m forward, 3 alternating steps
/// per leg, and a mean |torso pitch| within [`WALK_MAX_MEAN_PITCH`].
fn walks(records: &[StepRecord], start_x: f64) -> bool {
    let Some(last) = records.last() else { return false };
    let steps = steps_in(records);
    let pitch = records.iter().map(|r| r.pitch.abs()).sum::<f64>() / records.len() as f64;
    last.torso_x - start_x >= 2.0 && steps[0] >= 3 && steps[1] >= 3 && pitch <= WALK_MAX_MEAN_PITCH
}

/// The walking criterion held in every window of [`WALK_WINDOW_SECONDS`]: the episode
/// is cut into consecutive windows (the last one ends at the episode's end and may
/// overlap the one before), and the robot never fell. For an 8 s episode this is the
/// walking tasks' `solved`.
pub fn walked_every_window(t: &Trajectory) -> bool {
    if t.fell || t.records.is_empty() {
        return false;
    }
    let n = t.records.len();
    let w = ((WALK_WINDOW_SECONDS / t.dt).round() as usize).clamp(1, n);
    let mut starts: Vec<usize> = (0..n / w).map(|k| k * w).collect();
    if !n.is_multiple_of(w) {
        starts.push(n - w);
    }
    starts.iter().all(|&s| {
        let x0 = if s == 0 { t.start_x } else { t.records[s - 1].torso_x };
        walks(&t.records[s..s + w], x0)
    })
}

/// The metrics every biped episode reports.
pub fn metrics(t: &Trajectory) -> BTreeMap<String, f64> {
    let mut m = BTreeMap::new();
    let n = t.records.len();
    let last = t.records.last().copied().unwrap_or_default();
    let steps = steps_per_leg(t);
    let mean = |f: fn(&StepRecord) -> f64| if n == 0 { 0.0 } else { t.records.iter().map(f).sum::<f64>() / n as f64 };
    m.insert("distance".into(), if n == 0 { 0.0 } else { last.torso_x - t.start_x });
    m.insert("steps_survived".into(), n as f64);
    m.insert("seconds_survived".into(), n as f64 * t.dt);
    m.insert("fell".into(), f64::from(u8::from(t.fell)));
    m.insert("mean_abs_pitch".into(), mean(|r| r.pitch.abs()));
    m.insert("steps_right".into(), f64::from(steps[0]));
    m.insert("steps_left".into(), f64::from(steps[1]));
    m.insert("effort".into(), mean(|r| r.effort));
    m.insert("walked".into(), f64::from(u8::from(walked_every_window(t))));
    m
}

#[cfg(test)]
mod window_tests {
    use super::*;

    /// 20 s: walking at 0.5 m/s, except standing still from `stop` s on.
    fn walk_then_stand(stop: f64) -> Trajectory {
        let dt = 1.0 / 120.0;
        let mut x = 0.0;
        let records = (0..2400)
            .map(|i| {
                let t = i as f64 * dt;
                let moving = t < stop;
                let phase = 2.0 * PI * t;
                let a = if moving { 0.35 * phase.sin() } else { 0.0 };
                if moving {
                    x += 0.5 * dt;
                }
                StepRecord {
                    torso_x: x,
                    torso_z: 1.05,
                    contact: if moving { [phase.sin() > 0.0, phase.sin() <= 0.0] } else { [true, true] },
                    foot_x: [x + a, x - a],
                    ..StepRecord::default()
                }
            })
            .collect();
        Trajectory { records, total_steps: 2400, dt, ..Trajectory::default() }
    }

    #[test]
    fn every_window_must_walk() {
        assert!(walked_every_window(&walk_then_stand(99.0)));
        // Standing still for the last 6 s: the last window (12-20 s) walks 2 s only.
        assert!(!walked_every_window(&walk_then_stand(14.0)));
        let mut fell = walk_then_stand(99.0);
        fell.fell = true;
        assert!(!walked_every_window(&fell));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(n: usize, total: u64, f: impl Fn(usize) -> StepRecord) -> Trajectory {
        Trajectory { records: (0..n).map(f).collect(), total_steps: total, dt: 1.0 / 120.0, ..Trajectory::default() }
    }

    fn standing(_: usize) -> StepRecord {
        StepRecord { torso_z: 1.1, contact: [true, true], ..StepRecord::default() }
    }

    #[test]
    fn standing_still_scores_the_base() {
        let t = trajectory(960, 960, standing);
        assert_eq!(stand(&t, &StandConfig::default()), 50.0);
        let full = StandConfig { full_episode: true, ..StandConfig::default() };
        assert_eq!(stand(&t, &full), 50.0);
    }

    #[test]
    fn falling_at_step_100() {
        // Sinking linearly from 1.1 to 0.5 m over 100 steps, then the episode ends.
        let t = trajectory(100, 960, |i| StepRecord { torso_z: 1.1 - 0.006 * i as f64, ..StepRecord::default() });
        let c = StandConfig::default();
        let mean_drop: f64 = (0..100).map(|i| 0.006 * i as f64).sum::<f64>() / 100.0;
        let expected = 50.0 - 60.0 * mean_drop / 1.1;
        assert!((stand(&t, &c) - expected).abs() < 1e-9);
        // The reference averages over the steps survived: a fall still scores ~34.
        assert!(stand(&t, &c) > 30.0);
        // Over the whole episode the early fall is worth little.
        let full = StandConfig { full_episode: true, ..c };
        assert!(stand(&t, &full) < 5.5);
    }

    #[test]
    fn moving_and_leaning_are_penalised() {
        let t =
            trajectory(100, 100, |_| StepRecord { torso_z: 1.1, pitch: PI / 10.0, vx: 0.2, ..StepRecord::default() });
        let expected = 50.0 - 30.0 * 0.1 - 15.0 * 0.2;
        assert!((stand(&t, &StandConfig::default()) - expected).abs() < 1e-9);
    }

    /// A synthetic gait: legs swing in antiphase at `hz` with amplitude 0.35 rad, the
    /// torso moves forward at `speed`, feet touch down alternately.
    fn walking(speed: f64, hz: f64) -> Trajectory {
        let dt = 1.0 / 120.0;
        trajectory(960, 960, |i| {
            let phase = 2.0 * PI * hz * i as f64 * dt;
            let a = 0.35 * phase.sin();
            let x = speed * i as f64 * dt;
            StepRecord {
                torso_x: x,
                torso_z: 1.05,
                leg_angle: [a, -a],
                contact: [phase.sin() > 0.0, phase.sin() <= 0.0],
                foot_x: [x + a, x - a],
                ..StepRecord::default()
            }
        })
    }

    #[test]
    fn walking_forward_beats_standing() {
        let c = WalkConfig::default();
        let still = walk(&trajectory(960, 960, standing), &c);
        let gait = walk(&walking(0.5, 1.0), &c);
        assert!(gait > still + 10.0, "gait {gait} vs still {still}");
        // The reference's free points at step 0: legs at 0 pass the 10 lower checkpoints.
        let one = trajectory(1, 960, standing);
        assert!((walk(&one, &c) - (50.0 + 45.0 * (2.0 * 10.0 * 3.0 - 3.0))).abs() < 1e-9, "{}", walk(&one, &c));
        let d = walk_distance(&walking(0.5, 1.0), &WalkDistanceConfig::default());
        let s = walk_distance(&trajectory(960, 960, standing), &WalkDistanceConfig::default());
        assert!(d > s + 3.0, "{d} vs {s}");
        let steps = steps_per_leg(&walking(0.5, 1.0));
        assert!(steps[0] >= 7 && steps[1] >= 7, "{steps:?}");
        assert!(walked_every_window(&walking(0.5, 1.0)));
        assert!(!walked_every_window(&walking(0.2, 1.0)), "1.6 m in 8 s is not walking");
    }

    #[test]
    fn with_a_survival_speed_only_the_seconds_spent_moving_count() {
        let c = WalkDistanceConfig { survival_weight: 6.0, ..WalkDistanceConfig::default() };
        let gated = WalkDistanceConfig { survival_speed: 0.2, ..c.clone() };
        let still = trajectory(960, 960, standing);
        // Standing the whole 8 s earns the survival term, unless it must be earned moving.
        assert!((walk_distance(&still, &c) - walk_distance(&still, &gated) - 6.0).abs() < 1e-9);
        assert_eq!(moving_seconds(&still, 0.2, 0), 0.0);
        // Walking at 0.5 m/s: every second counts, and the two objectives agree.
        let gait = walking(0.5, 1.0);
        assert!((moving_seconds(&gait, 0.2, 0) - 8.0).abs() < 1e-9);
        assert_eq!(walk_distance(&gait, &c).to_bits(), walk_distance(&gait, &gated).to_bits());
        // Walking 3 s, then standing: 3 of 8 seconds.
        let stop = trajectory(960, 960, |i| StepRecord { torso_x: (i.min(360) as f64) * 0.5 / 120.0, ..standing(i) });
        assert!((moving_seconds(&stop, 0.2, 0) - 3.0).abs() < 1e-9, "{}", moving_seconds(&stop, 0.2, 0));
        // A fall after 2.5 s of walking: the unfinished third second does not count.
        let fell = trajectory(300, 960, |i| StepRecord { torso_x: i as f64 * 0.5 / 120.0, ..standing(i) });
        assert!((moving_seconds(&fell, 0.2, 0) - 2.0).abs() < 1e-9);
    }

    #[test]
    fn with_a_fall_penalty_a_late_fall_costs_more_than_speed_earns() {
        // walk-mirrored-20s.toml's objective over 20 s, with stepping at 1 Hz.
        let c = WalkDistanceConfig {
            distance_weight: 3.0,
            step_bonus: 0.3,
            max_bonus_steps: 15,
            survival_weight: 6.0,
            survival_speed: 0.2,
            survival_steps: 1,
            ..WalkDistanceConfig::default()
        };
        let priced = WalkDistanceConfig { fall_penalty: 15.0, ..c.clone() };
        let gait = |speed: f64, n: usize| {
            let dt = 1.0 / 120.0;
            let mut t = trajectory(n, 2400, |i| {
                let phase = 2.0 * PI * i as f64 * dt;
                let a = 0.35 * phase.sin();
                let x = speed * i as f64 * dt;
                StepRecord {
                    torso_x: x,
                    torso_z: 1.05,
                    contact: [phase.sin() > 0.0, phase.sin() <= 0.0],
                    foot_x: [x + a, x - a],
                    ..StepRecord::default()
                }
            });
            t.fell = n < 2400;
            t
        };
        let slow = gait(0.5, 2400);
        let fast_fell = gait(0.75, 1800);
        // Survival alone prices the fall at 15 s by the quarter of the episode left: the
        // walker half again as fast wins.
        assert!(walk_distance(&fast_fell, &c) > walk_distance(&slow, &c));
        // A fixed price of 15 points (5 m) reverses that, and costs a walker that never
        // falls nothing.
        assert!(walk_distance(&fast_fell, &priced) < walk_distance(&slow, &priced));
        assert_eq!(walk_distance(&slow, &c).to_bits(), walk_distance(&slow, &priced).to_bits());
        let cost = walk_distance(&fast_fell, &c) - walk_distance(&fast_fell, &priced);
        assert!((cost - 15.0).abs() < 1e-9, "{cost}");
    }

    #[test]
    fn with_survival_steps_a_shuffle_earns_no_survival() {
        let c = WalkDistanceConfig { survival_weight: 6.0, survival_speed: 0.2, ..WalkDistanceConfig::default() };
        let stepped = WalkDistanceConfig { survival_steps: 1, ..c.clone() };
        // The right foot lands ahead once a second while the left one slides behind, at
        // 0.24 m/s: the speed gate pays every second, the step gate only the first one,
        // which holds the shuffle's only counted step.
        let shuffle = trajectory(960, 960, |i| StepRecord {
            torso_x: i as f64 * 0.002,
            torso_z: 1.05,
            contact: [i % 120 >= 30, true],
            foot_x: [i as f64 * 0.002 + 0.1, i as f64 * 0.002 - 0.1],
            ..StepRecord::default()
        });
        assert!((moving_seconds(&shuffle, 0.2, 0) - 8.0).abs() < 1e-9);
        assert!((moving_seconds(&shuffle, 0.2, 1) - 1.0).abs() < 1e-9);
        assert!((walk_distance(&shuffle, &c) - walk_distance(&shuffle, &stepped) - 6.0 * 7.0 / 8.0).abs() < 1e-9);
        // A 1 Hz alternating gait steps twice a second (each foot lands once): every
        // second holds two steps, none three.
        let gait = walking(0.5, 1.0);
        assert!((moving_seconds(&gait, 0.2, 1) - 8.0).abs() < 1e-9);
        assert!((moving_seconds(&gait, 0.0, 2) - 8.0).abs() < 1e-9);
        assert_eq!(moving_seconds(&gait, 0.0, 3), 0.0);
        assert_eq!(walk_distance(&gait, &c).to_bits(), walk_distance(&gait, &stepped).to_bits());
        // Steps alone, with no speed asked: the gate still refuses standing.
        assert_eq!(moving_seconds(&trajectory(960, 960, standing), 0.0, 1), 0.0);
    }

    #[test]
    fn with_a_speed_cap_a_sprint_cannot_make_up_for_a_slow_start() {
        let c = WalkDistanceConfig { stride_cap: 0.0, ..WalkDistanceConfig::default() };
        let capped = WalkDistanceConfig { speed_cap: 0.6, ..c.clone() };
        // Under the cap all run: the capped distance is the upright one.
        let steady = walking(0.5, 1.0);
        assert!((speed_capped_distance(&steady, &capped) - upright_distance(&steady, &c)).abs() < 1e-9);
        // Standing 4 s, then 2 m/s for 4 s: 7.98 m, of which 0.6 m a second count.
        let late = trajectory(960, 960, |i| StepRecord {
            torso_x: i.saturating_sub(480) as f64 * 2.0 / 120.0,
            torso_z: 1.05,
            ..StepRecord::default()
        });
        let upright = upright_distance(&late, &c);
        assert!((upright - 479.0 * 2.0 / 120.0).abs() < 1e-9, "{upright}");
        let counted = speed_capped_distance(&late, &capped);
        assert!((counted - 0.6 * 4.0).abs() < 1e-9, "{counted}");
        assert!((walk_distance(&late, &c) - walk_distance(&late, &capped) - (upright - counted)).abs() < 1e-9);
        // So the steady walker, 4 m in all, now scores above the late sprinter, not below.
        assert!(walk_distance(&steady, &capped) > walk_distance(&late, &capped));
        assert!(walk_distance(&steady, &c) < walk_distance(&late, &c));
        // A fall after 2.5 s at 1.2 m/s: two whole seconds and half a second's share.
        let fell = trajectory(300, 960, |i| StepRecord {
            torso_x: i as f64 * 1.2 / 120.0,
            torso_z: 1.05,
            ..StepRecord::default()
        });
        assert!((speed_capped_distance(&fell, &capped) - 0.6 * 2.5).abs() < 1e-9);
        // Backward seconds count in full.
        let back = trajectory(240, 960, |i| StepRecord {
            torso_x: -(i as f64) * 0.3 / 120.0,
            torso_z: 1.05,
            ..StepRecord::default()
        });
        assert!((speed_capped_distance(&back, &capped) - upright_distance(&back, &c)).abs() < 1e-9);
    }

    #[test]
    fn shuffling_one_foot_is_one_step() {
        // The right foot lifts and lands ahead 8 times while the left one slides behind.
        let t = trajectory(960, 960, |i| {
            let phase = i % 120;
            StepRecord {
                torso_x: i as f64 * 0.002,
                torso_z: 1.05,
                contact: [phase >= 30, true],
                foot_x: [i as f64 * 0.002 + 0.1, i as f64 * 0.002 - 0.1],
                ..StepRecord::default()
            }
        });
        assert_eq!(steps_per_leg(&t), [1, 0]);
    }

    #[test]
    fn sliding_without_steps_earns_one_stride() {
        // Both feet on the ground the whole time while the torso moves 2 m.
        let t = trajectory(960, 960, |i| StepRecord {
            torso_x: i as f64 * 2.0 / 960.0,
            torso_z: 1.05,
            contact: [true, true],
            ..StepRecord::default()
        });
        let c = WalkDistanceConfig::default();
        let uncapped = WalkDistanceConfig { stride_cap: 0.0, ..c.clone() };
        let d = upright_distance(&t, &c);
        assert!(d > 1.9);
        let lost = walk_distance(&t, &uncapped) - walk_distance(&t, &c);
        assert!((lost - c.distance_weight * (d - c.stride_cap)).abs() < 1e-9, "{lost}");
    }

    #[test]
    fn diving_forward_earns_nothing_in_walk_distance() {
        // Upright and still for 100 steps, then pitching forward while the torso flies 1 m.
        let t = trajectory(200, 960, |i| {
            let dive = i.saturating_sub(100) as f64 / 100.0;
            StepRecord { torso_x: dive, torso_z: 1.1 - 0.5 * dive, pitch: -1.5 * dive, ..StepRecord::default() }
        });
        let c = WalkDistanceConfig::default();
        assert!(upright_distance(&t, &c) < 0.45, "{}", upright_distance(&t, &c));
        let m = metrics(&t);
        assert!((m["distance"] - 0.99).abs() < 1e-9);
    }
}

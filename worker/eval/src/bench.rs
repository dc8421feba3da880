//! The `sim-bench` benchmark: cost and stability of the simulator.

use crate::conditions::EpisodeConditions;
use crate::controller::{Controller, HoldController, NetworkController, RandomController};
use crate::episode::{EpisodeOptions, Trajectory, run_episode, run_episode_in};
use crate::robot::RobotModel;
use crate::sim::BipedSim;
use neatwalk_shared::biped::BipedConfig;
use neatwalk_shared::{Activation, ConnectionGene, Genome, Network, NodeGene, NodeId, NodeKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Median of a list.
pub fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// A random evolved-sized genome: 15 inputs, 6 outputs, `hidden` hidden nodes each fed by
/// 4 inputs and feeding 2 outputs, plus the 90 direct genes; `2*tanh` everywhere.
pub fn evolved_sized_genome(hidden: u32, seed: u64) -> Genome {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut g = Genome::empty(15, 6, Activation::TwoTanh);
    let mut innovation = 0;
    let mut add = |g: &mut Genome, a: u32, b: u32, rng: &mut ChaCha8Rng| {
        g.insert_connection(ConnectionGene {
            innovation,
            input: NodeId(a),
            output: NodeId(b),
            weight: rng.random_range(-1.0..1.0),
            enabled: true,
        });
        innovation += 1;
    };
    for o in 15..21 {
        for i in 0..15 {
            add(&mut g, i, o, &mut rng);
        }
    }
    for h in 0..hidden {
        let id = 21 + h;
        g.insert_node(NodeGene { id: NodeId(id), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::TwoTanh });
        for k in 0..4 {
            add(&mut g, (h * 4 + k) % 15, id, &mut rng);
        }
        add(&mut g, id, 15 + h % 6, &mut rng);
        add(&mut g, id, 15 + (h + 3) % 6, &mut rng);
    }
    g
}

/// Times `episodes` episodes; returns (median ms per episode, median us per step, trajectories).
pub fn time_episodes(
    sim: &BipedSim,
    episodes: usize,
    mut make: impl FnMut(usize) -> Box<dyn Controller>,
) -> (f64, f64, Vec<Trajectory>) {
    let mut ms = Vec::new();
    let mut us = Vec::new();
    let mut all = Vec::new();
    for i in 0..episodes {
        let mut c = make(i);
        let start = Instant::now();
        let t = run_episode(sim, c.as_mut(), i as u64, EpisodeOptions::default());
        let e = start.elapsed().as_secs_f64();
        ms.push(e * 1e3);
        us.push(e * 1e6 / t.records.len().max(1) as f64);
        all.push(t);
    }
    (median(&ms), median(&us), all)
}

/// How far two held-pose episodes drift apart whose conditions `a` and `b` differ only in
/// where they start (e.g. the nominal start against `start_pose` with zero offsets, which
/// sets the pose through the multibody's kinematics and moves the links by a few 1e-7 m
/// of rounding). At each of `at_seconds`: the largest difference of any link's x, z (m)
/// or pitch (rad), from the last recorded pose if an episode ended earlier. Evolved gaits
/// are only as repeatable as this: a controller selected from one start meets another.
pub fn start_divergence(sim: &BipedSim, a: &EpisodeConditions, b: &EpisodeConditions, at_seconds: &[f64]) -> Vec<f64> {
    let run = |c: &EpisodeConditions| {
        let options = EpisodeOptions { frame_every: Some(1), ..EpisodeOptions::default() };
        run_episode_in(sim, &mut HoldController([0.0; 6]), c, &mut ChaCha8Rng::seed_from_u64(0), 0, options).frames
    };
    let (fa, fb) = (run(a), run(b));
    at_seconds
        .iter()
        .map(|&s| {
            let k = ((s * sim.config().physics_hz).round() as usize).min(fa.len().min(fb.len()) - 1);
            fa[k]
                .iter()
                .zip(&fb[k])
                .map(|(p, q)| (p.x - q.x).abs().max((p.z - q.z).abs()).max((p.pitch - q.pitch).abs()))
                .fold(0.0f32, f32::max)
                .into()
        })
        .collect()
}

/// Runs the whole benchmark and returns its JSON summary (the table goes to stdout).
pub fn run(config: &BipedConfig, random_episodes: usize) -> serde_json::Value {
    let robot = RobotModel::builtin();
    let sim = BipedSim::new(robot.clone(), config.clone());

    // Stability: hold the standing pose for 60 s simulated, checking the joints.
    let long = BipedSim::new(robot.clone(), BipedConfig { episode_seconds: 60.0, ..config.clone() });
    let stand = run_episode(
        &long,
        &mut HoldController([0.0; 6]),
        0,
        EpisodeOptions { check_joints: true, ..Default::default() },
    );
    let last = stand.records.last().copied().unwrap_or_default();
    let stood_60s = !stand.fell && last.torso_z > 0.9 && last.pitch.abs() < 0.2;

    let time_hold = |sim: &BipedSim| time_episodes(sim, 9, |_| Box::new(HoldController([0.0; 6])));
    let (ms_hold, us_hold, _) = time_hold(&sim);
    // What the robust experiments pay for an episode: their converged contact solve
    // (eight PGS passes), on the plane and on +-1 cm ground (the triangle mesh), so the
    // ground's own cost shows beside the solver's.
    let converged = BipedConfig { solver_pgs_iterations: 8, ..config.clone() };
    let mut uneven = converged.clone();
    uneven.perturbation.ground_roughness = 0.01;
    let (ms_hold_pgs8, _, _) = time_hold(&BipedSim::new(robot.clone(), converged));
    let (ms_hold_pgs8_uneven, _, _) = time_hold(&BipedSim::new(robot.clone(), uneven));
    // Random targets redrawn every 0.2 s, and no early end on a fall: every episode
    // simulates the full 8 s, flailing on the ground included (the stress test).
    let hold_steps = ((0.2 * config.physics_hz) as u32).max(1);
    let flailing = BipedSim::new(robot.clone(), BipedConfig { fall_height: 0.0, ..config.clone() });
    let (ms_random, us_random, random) =
        time_episodes(&flailing, random_episodes, |i| Box::new(RandomController::new(1000 + i as u64, hold_steps)));
    let nan_seen = random.iter().any(|t| t.nan_seen) || stand.nan_seen;
    let max_speed = random.iter().map(|t| t.max_speed).fold(stand.max_speed, f64::max);
    let genome = evolved_sized_genome(20, 7);
    let mut net = Network::compile(&genome).expect("valid");
    let start = Instant::now();
    let mut net_steps = 0;
    let mut net_ms = Vec::new();
    for i in 0..9 {
        let s = Instant::now();
        let t = run_episode(&sim, &mut NetworkController::new(&mut net, sim.config()), i, EpisodeOptions::default());
        net_ms.push(s.elapsed().as_secs_f64() * 1e3);
        net_steps += t.records.len();
    }
    let us_net = start.elapsed().as_secs_f64() * 1e6 / net_steps.max(1) as f64;

    // The controller alone: ns per activation of the 20-hidden walker network.
    let mut inputs = [0.0f64; 15];
    let mut outputs = [0.0f64; 6];
    let activations = 1_000_000;
    let start = Instant::now();
    for k in 0..activations {
        inputs[k % 15] = (k % 7) as f64 * 0.1 - 0.3;
        net.activate(std::hint::black_box(&inputs), &mut outputs);
        std::hint::black_box(&outputs);
    }
    let ns_per_activation = start.elapsed().as_secs_f64() * 1e9 / activations as f64;

    let nominal = EpisodeConditions::nominal(robot.links.len());
    let rounded = EpisodeConditions { start_pose: Some([0.0; 7]), ..nominal.clone() };
    let divergence = start_divergence(&sim, &nominal, &rounded, &[0.0, 1.0, 4.0]);

    // Scaling: the same random episodes on one thread, then split over two.
    let batch = 16;
    let one = Instant::now();
    for i in 0..batch {
        run_episode(&flailing, &mut RandomController::new(i, hold_steps), i, EpisodeOptions::default());
    }
    let one = one.elapsed().as_secs_f64();
    let two = Instant::now();
    std::thread::scope(|s| {
        for half in 0..2u64 {
            let sim = &flailing;
            s.spawn(move || {
                for i in (half..batch).step_by(2) {
                    run_episode(sim, &mut RandomController::new(i, hold_steps), i, EpisodeOptions::default());
                }
            });
        }
    });
    let two = two.elapsed().as_secs_f64();

    println!(
        "physics {} Hz, {} solver iterations, control every {} step(s)",
        config.physics_hz, config.solver_iterations, config.control_every
    );
    println!("{:<28} {:>10} {:>12}", "controller", "us/step", "ms/episode");
    println!("{:<28} {:>10.2} {:>12.2}", "hold standing pose", us_hold, ms_hold);
    println!("{:<28} {:>10} {:>12.2}", "hold, 8 PGS passes", "", ms_hold_pgs8);
    println!("{:<28} {:>10} {:>12.2}", "hold, 8 passes, +-1 cm", "", ms_hold_pgs8_uneven);
    println!("{:<28} {:>10.2} {:>12.2}", "random targets", us_random, ms_random);
    println!("{:<28} {:>10.2} {:>12.2}", "network 15-6, 20 hidden", us_net, median(&net_ms));
    println!("network activation (15-6, 20 hidden, {} genes): {ns_per_activation:.1} ns", genome.enabled_count());
    println!(
        "stood 60 s: {stood_60s} (final torso z {:.3} m, pitch {:.3} rad), max joint error {:.2e} m",
        last.torso_z, last.pitch, stand.max_joint_error
    );
    println!(
        "{random_episodes} random episodes: NaN {nan_seen}, max link speed {max_speed:.2} m/s; two threads {:.2}x one",
        one / two
    );
    println!(
        "two held-pose starts {:.1e} m apart (rounding): {:.1e} apart after 1 s, {:.1e} after 4 s",
        divergence[0], divergence[1], divergence[2]
    );
    serde_json::json!({
        "physics_hz": config.physics_hz,
        "solver_iterations": config.solver_iterations,
        "us_per_step_hold": us_hold,
        "us_per_step_random": us_random,
        "us_per_step_network": us_net,
        "ms_per_episode_hold": ms_hold,
        "ms_per_episode_hold_pgs8": ms_hold_pgs8,
        "ms_per_episode_hold_pgs8_uneven": ms_hold_pgs8_uneven,
        "ms_per_episode_random": ms_random,
        "ms_per_episode_network": median(&net_ms),
        "stood_60s": stood_60s,
        "max_joint_error_m": stand.max_joint_error,
        "nan_seen": nan_seen,
        "max_link_speed": max_speed,
        "random_episodes": random_episodes,
        "two_thread_speedup": one / two,
        "ns_per_network_activation": ns_per_activation,
        "start_divergence_0s": divergence[0],
        "start_divergence_1s": divergence[1],
        "start_divergence_4s": divergence[2],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_starts_differ_by_rounding_and_one_start_repeats_exactly() {
        let sim = BipedSim::new(RobotModel::builtin(), BipedConfig::default());
        let nominal = EpisodeConditions::nominal(sim.robot().links.len());
        let rounded = EpisodeConditions { start_pose: Some([0.0; 7]), ..nominal.clone() };
        // The same start twice: the same episode, bit for bit.
        assert_eq!(start_divergence(&sim, &nominal, &nominal, &[0.0, 1.0, 4.0]), vec![0.0; 3]);
        // Through the kinematics with zero offsets: apart by rounding at the start, and
        // farther later (the figure sim-bench prints).
        let d = start_divergence(&sim, &nominal, &rounded, &[0.0, 1.0]);
        assert!(d[0] > 0.0 && d[0] < 1e-6, "{d:?}");
        assert!(d[1] > d[0], "{d:?}");
    }
}

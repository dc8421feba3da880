//! The biped through the evaluation library's public API: standing, falling, determinism, ground.

use neatwalk_eval::bench::{evolved_sized_genome, median};
use neatwalk_eval::controller::{Controller, HoldController, RandomController};
use neatwalk_eval::episode::{EpisodeOptions, Trajectory, run_episode};
use neatwalk_eval::robot::RobotModel;
use neatwalk_eval::sim::BipedSim;
use neatwalk_eval::task::{BipedTask, Objective};
use neatwalk_shared::biped::BipedConfig;
use neatwalk_shared::{Network, Task};
use std::hash::{Hash, Hasher};

fn sim(config: BipedConfig) -> BipedSim {
    BipedSim::new(RobotModel::builtin(), config)
}

fn hash(t: &Trajectory) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for r in &t.records {
        for v in [r.torso_x, r.torso_z, r.pitch, r.vx, r.leg_angle[0], r.leg_angle[1], r.effort] {
            v.to_bits().hash(&mut h);
        }
        r.contact.hash(&mut h);
    }
    h.finish()
}

#[test]
fn holding_the_pose_stands_for_the_whole_episode() {
    let s = sim(BipedConfig::default());
    let t =
        run_episode(&s, &mut HoldController([0.0; 6]), 1, EpisodeOptions { check_joints: true, ..Default::default() });
    assert!(!t.fell);
    assert_eq!(t.records.len() as u64, t.total_steps);
    assert_eq!(t.total_steps, 960, "8 s at 120 Hz");
    let last = t.records.last().unwrap();
    assert!(last.torso_z > 1.0 && last.pitch.abs() < 0.2, "{last:?}");
    assert!(last.contact[0] && last.contact[1], "both feet on the ground");
    assert!(t.max_joint_error < 1e-3, "{}", t.max_joint_error);
}

#[test]
fn without_torque_it_falls_and_the_episode_ends() {
    let s = sim(BipedConfig { kp: 1e-6, kd: 0.0, ..BipedConfig::default() });
    let t = run_episode(&s, &mut HoldController([0.0; 6]), 1, EpisodeOptions::default());
    assert!(t.fell);
    assert!((t.records.len() as u64) < t.total_steps / 2, "{}", t.records.len());
    assert!(t.records.last().unwrap().torso_z < 0.5);
}

#[test]
fn the_same_seed_gives_the_same_trajectory() {
    let mut config = BipedConfig::default();
    config.perturbation.push_rate_hz = 2.0;
    config.perturbation.push_impulse = 5.0;
    config.perturbation.ground_roughness = 0.03;
    config.perturbation.mass_scale = [0.9, 1.1];
    config.perturbation.sensor_noise = 0.01;
    let s = sim(config);
    let run = |seed| run_episode(&s, &mut HoldController([0.0; 6]), seed, EpisodeOptions::default());
    assert_eq!(hash(&run(5)), hash(&run(5)));
    assert_ne!(hash(&run(5)), hash(&run(6)), "another seed: other pushes, masses and ground");
    assert_ne!(run(5).ground, run(6).ground);
    // A clone of the simulator (what each worker thread gets) agrees too.
    let clone = s.clone();
    let t = run_episode(&clone, &mut HoldController([0.0; 6]), 5, EpisodeOptions::default());
    assert_eq!(hash(&t), hash(&run(5)));
}

#[test]
fn a_task_evaluates_networks_with_finite_fitness_and_metrics() {
    let task = BipedTask::new(Objective::WalkDistance, BipedConfig::default()).unwrap();
    let mut net = Network::compile(&evolved_sized_genome(10, 3)).unwrap();
    let a = task.evaluate(&mut net, 9);
    let b = task.evaluate(&mut net, 9);
    assert_eq!(a, b);
    assert!(a.fitness.is_finite());
    for key in ["distance", "steps_survived", "fell", "mean_abs_pitch", "steps_right", "steps_left", "effort"] {
        assert!(a.metrics.contains_key(key), "{key}");
    }
    let stand = BipedTask::new(Objective::Stand, BipedConfig::default()).unwrap();
    assert!(stand.evaluate(&mut net, 9).fitness < 50.0);
}

#[test]
fn a_bad_task_config_is_refused_with_its_key() {
    let e = BipedTask::new(Objective::Stand, BipedConfig { physics_hz: 1.0, ..BipedConfig::default() }).err().unwrap();
    assert!(e.to_string().contains("task.physics_hz"), "{e}");
    let e =
        BipedTask::new(Objective::Stand, BipedConfig { urdf: "/nonexistent.urdf".into(), ..BipedConfig::default() })
            .err()
            .unwrap();
    assert!(e.to_string().contains("task.urdf"), "{e}");
}

/// Records what a controller is shown, and holds the pose.
struct Recorder(Vec<Vec<f64>>);

impl neatwalk_eval::controller::Controller for Recorder {
    fn targets(&mut self, inputs: &[f64], _robot: &RobotModel) -> [f64; 6] {
        self.0.push(inputs.to_vec());
        [0.0; 6]
    }
}

#[test]
fn the_gait_clock_adds_two_inputs_and_the_standing_pose_reads_zero() {
    let mut plain = Recorder(Vec::new());
    run_episode(&sim(BipedConfig::default()), &mut plain, 1, EpisodeOptions::default());
    assert!(plain.0.iter().all(|i| i.len() == 15));
    // At the first step the robot is in its zero pose: every joint angle reads 0.
    assert!(plain.0[0][3..9].iter().all(|a| *a == 0.0), "{:?}", &plain.0[0][3..9]);

    let clocked = BipedConfig { gait_clock_hz: 1.5, ..BipedConfig::default() };
    let mut r = Recorder(Vec::new());
    run_episode(&sim(clocked), &mut r, 1, EpisodeOptions::default());
    assert!(r.0.iter().all(|i| i.len() == 17));
    for step in [0usize, 20, 333, 900] {
        let phase = 2.0 * std::f64::consts::PI * 1.5 * step as f64 / 120.0;
        assert!((r.0[step][15] - phase.sin()).abs() < 1e-12 && (r.0[step][16] - phase.cos()).abs() < 1e-12);
    }
    // The body inputs are the same with or without the clock.
    assert_eq!(r.0[100][..15], plain.0[100][..]);
}

/// Records what a controller is shown, holds the pose, and asks for the clock rate of
/// each of its calls in turn.
struct PacedRecorder {
    seen: Vec<Vec<f64>>,
    rates: fn(usize) -> f64,
}

impl neatwalk_eval::controller::Controller for PacedRecorder {
    fn targets(&mut self, inputs: &[f64], _robot: &RobotModel) -> [f64; 6] {
        self.seen.push(inputs.to_vec());
        [0.0; 6]
    }

    fn clock_rate(&self) -> Option<f64> {
        Some((self.rates)(self.seen.len() - 1))
    }
}

#[test]
fn a_paced_clock_runs_at_the_rate_the_controller_last_set() {
    let config = BipedConfig { gait_clock_hz: 1.0, gait_clock_span: 2.0, ..BipedConfig::default() };
    // r = 1 for the first second (2 Hz), then r = -1 (0.5 Hz).
    let mut r = PacedRecorder { seen: Vec::new(), rates: |call| if call < 120 { 1.0 } else { -1.0 } };
    let t = run_episode(&sim(config.clone()), &mut r, 1, EpisodeOptions::default());
    // The pace it chose: 2 Hz for 120 steps, 0.5 Hz for the rest.
    let n = t.records.len() as f64;
    assert!(n > 600.0, "the held pose stood: {n} steps");
    let mean = (120.0 * 2.0 + (n - 120.0) * 0.5) / n;
    assert!((t.clock_hz.unwrap() - mean).abs() < 1e-12, "{:?} against {mean}", t.clock_hz);
    for (step, cycles) in [(0usize, 0.0), (60, 1.0), (120, 2.0), (240, 2.5), (600, 4.0)] {
        let phase = 2.0 * std::f64::consts::PI * cycles;
        let (sin, cos) = (r.seen[step][15], r.seen[step][16]);
        assert!((sin - phase.sin()).abs() < 1e-9 && (cos - phase.cos()).abs() < 1e-9, "step {step}: {sin}, {cos}");
    }
    // A controller that leaves the rate alone, or a span of 1, keeps the fixed clock.
    let mut fixed = PacedRecorder { seen: Vec::new(), rates: |_| 1.0 };
    let t = run_episode(&sim(BipedConfig { gait_clock_span: 1.0, ..config }), &mut fixed, 1, EpisodeOptions::default());
    assert_eq!(t.clock_hz, None);
    let phase = 2.0 * std::f64::consts::PI * 0.5;
    assert!((fixed.seen[60][15] - phase.sin()).abs() < 1e-12 && (fixed.seen[60][16] - phase.cos()).abs() < 1e-12);
}

/// Pearson's correlation of two equally long series: how well an input tracks the motion
/// it should read, where the two differ by a step's lag and by contact corrections.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / n;
    let (ma, mb) = (mean(a), mean(b));
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let var = |v: &[f64], m: f64| v.iter().map(|x| (x - m).powi(2)).sum::<f64>();
    cov / (var(a, ma) * var(b, mb)).sqrt()
}

/// Records the inputs of a random flailing controller.
struct FlailRecorder(RandomController, Vec<Vec<f64>>);

impl Controller for FlailRecorder {
    fn targets(&mut self, inputs: &[f64], robot: &RobotModel) -> [f64; 6] {
        self.1.push(inputs.to_vec());
        self.0.targets(inputs, robot)
    }
}

#[test]
fn the_balance_inputs_read_the_pitch_rate_and_the_contacts_the_episode_records() {
    // Flailing, never ended by a fall: the torso turns and the feet lift and land.
    let base = BipedConfig { fall_height: 0.0, gait_clock_hz: 1.5, ..BipedConfig::default() };
    let mut plain = FlailRecorder(RandomController::new(5, 24), Vec::new());
    run_episode(&sim(base.clone()), &mut plain, 1, EpisodeOptions::default());
    let mut r = FlailRecorder(RandomController::new(5, 24), Vec::new());
    let t = run_episode(&sim(BipedConfig { balance_inputs: true, ..base }), &mut r, 1, EpisodeOptions::default());
    assert!(r.1.iter().all(|i| i.len() == 20));
    let dt = 1.0 / 120.0;
    let (mut lifted, mut landed) = (0, 0);
    let (mut rates, mut moved) = (Vec::new(), Vec::new());
    for s in 3..r.1.len() {
        let inputs = &r.1[s];
        // The body inputs and the clock are the same as without the balance inputs: the
        // three new ones only read the state.
        assert_eq!(inputs[..15], plain.1[s][..15], "step {s}");
        assert_eq!(inputs[18..], plain.1[s][15..], "step {s}");
        // Observed before step s: the state after step s - 1.
        let seen = &t.records[s - 1];
        assert_eq!(inputs[16..18], seen.contact.map(|c| if c { 1.0 } else { 0.0 })[..], "step {s}");
        lifted += seen.contact.iter().filter(|c| !**c).count();
        landed += seen.contact.iter().filter(|c| **c).count();
        // A multibody link's velocity read after step s - 1 tracks its change of pitch
        // over step s - 2, one step behind (seen here, in rapier's multibody), and
        // contact and limit corrections move the pitch too: compare the two series.
        rates.push(5.0 * inputs[15]);
        moved.push((t.records[s - 2].pitch - t.records[s - 3].pitch) / dt);
    }
    let correlation = correlation(&rates, &moved);
    let max_rate = rates.iter().fold(0.0f64, |a, r| a.max(r.abs()));
    assert!(correlation > 0.95, "pitch rate against the pitch's change: correlation {correlation}");
    assert!(max_rate > 1.0 && lifted > 0 && landed > 0, "{max_rate} {lifted} {landed}: the test exercised nothing");
}

#[test]
fn a_resetting_clock_restarts_at_each_landing_the_episode_records() {
    // The flailing robot's feet lift and land; the clock (inputs 15, 16) must read
    // phase 0 (sin 0, cos 1) at the step after the right foot lands, 1/2 (sin 0, cos -1)
    // after the left one, and run at 1.5 Hz from there.
    let base = BipedConfig { fall_height: 0.0, gait_clock_hz: 1.5, ..BipedConfig::default() };
    let mut r = FlailRecorder(RandomController::new(5, 24), Vec::new());
    let t = run_episode(&sim(BipedConfig { gait_clock_reset: true, ..base.clone() }), &mut r, 1, Default::default());
    let mut blind = FlailRecorder(RandomController::new(5, 24), Vec::new());
    run_episode(&sim(base), &mut blind, 1, EpisodeOptions::default());
    let dt = 1.0 / 120.0;
    let swing = 6; // 0.05 s at 120 Hz
    let (mut off, mut touched) = ([0usize; 2], [false; 2]);
    let mut phase: Option<(f64, usize)> = None;
    let mut landings = 0;
    for (s, record) in t.records.iter().enumerate() {
        for (k, &c) in record.contact.iter().enumerate() {
            if c {
                if touched[k] && off[k] >= swing {
                    phase = Some((0.5 * k as f64, s + 1));
                    landings += 1;
                }
                off[k] = 0;
                touched[k] = true;
            } else if touched[k] {
                off[k] += 1;
            }
        }
        let Some(inputs) = r.1.get(s + 1) else { break };
        // The body inputs match the unreset run's until the first landing moves the
        // controller's view of time.
        let angle = match phase {
            Some((p, from)) => 2.0 * std::f64::consts::PI * (p + 1.5 * (s + 1 - from) as f64 * dt),
            None => {
                assert_eq!(inputs[..], blind.1[s + 1][..], "step {}", s + 1);
                2.0 * std::f64::consts::PI * 1.5 * (s + 1) as f64 * dt
            }
        };
        assert!((inputs[15] - angle.sin()).abs() < 1e-9, "step {}: sin {} against {}", s + 1, inputs[15], angle.sin());
        assert!((inputs[16] - angle.cos()).abs() < 1e-9, "step {}: cos {} against {}", s + 1, inputs[16], angle.cos());
    }
    assert!(landings >= 4, "{landings} landings: the test exercised nothing");
}

#[test]
fn a_clocked_task_builds_17_input_networks() {
    let clocked = BipedConfig { gait_clock_hz: 1.0, ..BipedConfig::default() };
    let task = BipedTask::new(Objective::WalkDistance, clocked).unwrap();
    assert_eq!(task.input_names().len(), 17);
    assert_eq!(task.input_names()[16], "clock cos");
}

#[test]
fn a_push_moves_the_robot_the_way_it_points() {
    // Pushes once did nothing: an impulse on a multibody link's body is overwritten.
    let s = sim(BipedConfig { start_height: 1.07, ..BipedConfig::default() });
    let run = |impulse: f64| {
        let mut e = s.episode(&neatwalk_eval::conditions::EpisodeConditions::nominal(s.robot().links.len()));
        let mut fastest = 0.0f32;
        for step in 0..120 {
            if step == 30 {
                e.push_torso(impulse);
            }
            e.step();
            fastest = if impulse > 0.0 { fastest.max(e.torso_velocity().0) } else { fastest.min(e.torso_velocity().0) };
        }
        fastest
    };
    let (calm, forward, backward) = (run(0.0), run(20.0), run(-20.0));
    assert!(calm.abs() < 0.1, "{calm}");
    assert!(forward > 0.2, "a +20 N s push: {forward} m/s");
    assert!(backward < -0.2, "a -20 N s push: {backward} m/s");
}

#[test]
fn a_flat_uneven_ground_gives_the_flat_grounds_trajectory() {
    // The uneven-ground path (one triangle mesh) with every height 0 against the flat box,
    // holding the pose 8 s with the converged contact solve (eight PGS passes). The contact
    // geometry differs (a mesh's triangles against a box's face: other contact points,
    // other solver order), so the two agree to a tolerance, not bit for bit. Measured: 0.5
    // mm and 0.005 rad apart in the first second, 5.4 mm after 8 s as both creep. (With
    // two passes, whose solve never settles, the creep differs: 4.5 cm and 0.11 rad over
    // 8 s; on the height field this ground was until 2026-12-22, 3.0 cm.) Checked: 1 cm
    // of torso position and 0.01 rad of pitch at every step, and both standing at the end.
    use neatwalk_eval::conditions::{EpisodeConditions, Ground};
    let s = sim(BipedConfig { start_height: 1.07, solver_pgs_iterations: 8, ..BipedConfig::default() });
    let flat = EpisodeConditions::nominal(s.robot().links.len());
    let heights = vec![0.0; 60];
    let field = EpisodeConditions { ground: Ground::Profile { start_x: -1.0, spacing: 0.1, heights }, ..flat.clone() };
    let run = |conditions: &EpisodeConditions| {
        let mut e = s.episode(conditions);
        (0..960)
            .map(|_| {
                e.step();
                e.link_pose(0)
            })
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(&flat), run(&field));
    let (position, pitch) = a.iter().zip(&b).fold((0.0f32, 0.0f32), |(dx, dp), (p, q)| {
        (dx.max((p.x - q.x).abs()).max((p.z - q.z).abs()), dp.max((p.pitch - q.pitch).abs()))
    });
    assert!(position < 0.01 && pitch < 0.01, "8 s: {position} m, {pitch} rad");
    assert!(a[959].z > 1.0 && b[959].z > 1.0, "both stand: {:?} {:?}", a[959], b[959]);
}

#[test]
fn holding_the_pose_on_uneven_ground_stands_for_the_whole_episode() {
    // The old ground (one box per 0.5 m) threw a held pose down within about a second on
    // 0.1 mm of roughness; one continuous ground of +-1 cm holds it the whole 8 s.
    let mut config = BipedConfig { start_height: 1.07, ..BipedConfig::default() };
    config.perturbation.ground_roughness = 0.01;
    let s = sim(config);
    for seed in 1..=5 {
        let t = run_episode(&s, &mut HoldController([0.0; 6]), seed, EpisodeOptions::default());
        assert!(!t.fell, "seed {seed}: fell after {} steps", t.records.len());
        assert_eq!(t.records.len(), 960);
        assert!(t.ground.vertices().iter().any(|&(_, z)| z.abs() > 0.005), "seed {seed}: the ground is uneven");
    }
}

#[test]
fn a_held_pose_pushed_about_on_flat_uneven_ground_falls_no_more_often_than_on_the_plane() {
    // Hard pushes (0.5 Hz x 30 N s) walk a held pose about, some of it more than a metre
    // back. The uneven-ground path with heights of +-1 nm must be the plane to the robot:
    // it was not while the ground ended 1 m behind the start (20 falls in 100 against 4:
    // the robot went off its end; docs/RESULTS.md, "The end of the ground").
    let run = |roughness: f64| {
        let mut config = BipedConfig { start_height: 1.07, solver_pgs_iterations: 8, ..BipedConfig::default() };
        config.perturbation.push_rate_hz = 0.5;
        config.perturbation.push_impulse = 30.0;
        config.perturbation.ground_roughness = roughness;
        let s = sim(config);
        let episodes: Vec<_> = (1..=40)
            .map(|seed| run_episode(&s, &mut HoldController([0.0; 6]), seed, EpisodeOptions::default()))
            .collect();
        let fell = episodes.iter().filter(|t| t.fell).count();
        let went_back = episodes.iter().filter(|t| t.records.iter().any(|r| r.torso_x < -1.2)).count();
        (fell, went_back)
    };
    let (plane, _) = run(0.0);
    let (field, went_back) = run(1e-9);
    assert!(went_back >= 3, "only {went_back} of 40 episodes pushed the robot 1.2 m back");
    assert!(field <= plane + 2, "falls in 40: {field} on the nanometre-flat ground against {plane} on the plane");
}

#[test]
fn a_longer_episode_begins_as_the_shorter_one_with_the_same_seed() {
    // Pushes and uneven ground: the 20 s episode's first 8 s are the 8 s episode, step for
    // step, bit for bit. (It once was not: the ground's heights came from the pushes'
    // stream, so a longer ground meant other pushes, and the height field's length, which
    // parry places its vertices from, followed the episode's.)
    let mut config = BipedConfig { start_height: 1.07, ..BipedConfig::default() };
    config.perturbation.push_rate_hz = 0.5;
    config.perturbation.push_impulse = 15.0;
    config.perturbation.ground_roughness = 0.01;
    let run = |seconds: f64, seed: u64| {
        let s = sim(BipedConfig { episode_seconds: seconds, ..config.clone() });
        run_episode(&s, &mut HoldController([0.0; 6]), seed, EpisodeOptions::default())
    };
    for seed in 1..=3 {
        let (short, long) = (run(8.0, seed), run(20.0, seed));
        let n = short.records.len();
        assert!(n > 480, "seed {seed}: the held pose stands at least 4 s ({n} steps)");
        assert!(long.records.len() >= n, "seed {seed}");
        assert!(short.records[..] == long.records[..n], "seed {seed}: the first {n} steps differ");
        assert_eq!(short.ground, long.ground);
    }
}

/// An evolved walker and the `[task]` table of the run it came from (the fixture's
/// `source` says which run; docs/RESULTS.md has its figures).
#[derive(serde::Deserialize)]
struct WalkerFixture {
    task: BipedConfig,
    genome: neatwalk_shared::Genome,
}

#[test]
fn an_evolved_walker_walks_as_far_on_0_1_mm_ground_as_on_nanometre_flat_ground() {
    // Issue 12's check of the ground: 0.1 mm of roughness, which no robot of this size feels,
    // must not change how far a walker gets. The walker was trained on +-1 cm of the triangle
    // mesh with pushes; here the pushes are off and it is judged on the 100 held-out episodes
    // of `coordinator evaluate` (its own varied starts, 12 s) on each ground. "Flat" is the
    // same mesh at +-1 nm, not the box of roughness 0: the check is about roughness, and the
    // box is another contact (on it this walker falls in 40 of 100, docs/RESULTS.md). Median
    // distance within 5 %, and it walks (>= 2 m; alternating steps in every 8 s window in at
    // least 10 episodes) on both.
    let f: WalkerFixture = serde_json::from_str(include_str!("fixtures/walker-0.1mm.json")).unwrap();
    let judge = |roughness: f64| {
        let mut config = f.task.clone();
        config.perturbation.push_rate_hz = 0.0;
        config.perturbation.ground_roughness = roughness;
        let task = BipedTask::new(Objective::WalkDistance, config).unwrap();
        let mut net = Network::compile(&f.genome).unwrap();
        let episodes: Vec<_> = (0..100).map(|i| task.evaluate(&mut net, neatwalk_shared::seed::test_seed(i))).collect();
        let distances: Vec<f64> = episodes.iter().map(|e| e.metrics["distance"]).collect();
        let walked = episodes.iter().filter(|e| e.metrics["walked"] > 0.5).count();
        (median(&distances), walked)
    };
    let (flat, flat_walked) = judge(1e-9);
    let (rough, rough_walked) = judge(1e-4);
    println!("median distance: flat {flat:.3} m ({flat_walked} of 100 walked), 0.1 mm {rough:.3} m ({rough_walked})");
    assert!(flat >= 2.0 && flat_walked >= 10, "not a walker on flat ground: {flat} m, {flat_walked} of 100 walked");
    assert!(rough_walked >= 10, "does not walk on 0.1 mm: {rough_walked} of 100 walked");
    assert!(rough >= 0.95 * flat, "0.1 mm: {rough} m against {flat} m flat");
}

#[test]
fn smoothed_targets_turn_a_flailing_controller_into_smooth_joint_motion() {
    // Random targets across each joint's whole range, redrawn every 0.2 s: without the
    // filter every jump hits the stiff servos at once; with a 0.1 s lag the legs follow
    // slowly, so the largest change of a leg's angle in one step is a few times smaller.
    let base = BipedConfig { fall_height: 0.0, ..BipedConfig::default() };
    let flail = |config: BipedConfig| {
        let t = run_episode(&sim(config), &mut RandomController::new(3, 24), 1, EpisodeOptions::default());
        let fastest = t
            .records
            .windows(2)
            .flat_map(|w| (0..2).map(move |k| (w[1].leg_angle[k] - w[0].leg_angle[k]).abs()))
            .fold(0.0f64, f64::max);
        (t.records.len(), fastest)
    };
    let (steps, sharp) = flail(base.clone());
    let (smoothed_steps, smooth) = flail(BipedConfig { target_smoothing: 0.1, ..base });
    assert_eq!((steps, smoothed_steps), (960, 960), "both run the whole 8 s");
    assert!(smooth < sharp / 2.0, "fastest leg swing per step: {smooth} smoothed against {sharp}");
}

#[test]
fn eight_solver_passes_bring_a_held_pose_to_rest_where_two_leave_it_rocking() {
    // The robot holding its standing pose on the +-1 nm height field the walkers train
    // on. With two velocity-solver passes the contact solve never settles: the torso
    // rocks by about 0.01 rad for the whole episode (docs/RESULTS.md, "A held pose that
    // rocks"); with eight it comes to rest, as a held pose on flat ground must.
    let rocking = |passes: usize| {
        let mut config = BipedConfig { start_height: 1.07, solver_pgs_iterations: passes, ..BipedConfig::default() };
        config.perturbation.ground_roughness = 1e-9;
        let options = EpisodeOptions { frame_every: Some(1), ..EpisodeOptions::default() };
        let t = run_episode(&sim(config), &mut HoldController([0.0; 6]), 7, options);
        assert!(!t.fell && t.frames.len() > 480, "{passes} passes: the held pose fell");
        let last = &t.frames[t.frames.len() - 480..];
        let (lo, hi) = last.iter().fold((f32::MAX, f32::MIN), |(lo, hi), f| (lo.min(f[0].pitch), hi.max(f[0].pitch)));
        hi - lo
    };
    let (two, eight) = (rocking(2), rocking(8));
    assert!(two > 1e-3, "two passes: torso pitch range {two} rad over the last 4 s");
    assert!(eight < 1e-5, "eight passes: torso pitch range {eight} rad over the last 4 s");
}

#[test]
fn the_placement_inputs_read_the_body_over_the_stance_foot_while_a_foot_swings() {
    // Flailing, never ended by a fall, with every option on: the placement inputs sit
    // between the balance inputs and the clock and change neither.
    let base = BipedConfig { fall_height: 0.0, gait_clock_hz: 1.5, balance_inputs: true, ..BipedConfig::default() };
    let mut plain = FlailRecorder(RandomController::new(5, 24), Vec::new());
    run_episode(&sim(base.clone()), &mut plain, 1, EpisodeOptions::default());
    let s = sim(BipedConfig { placement_inputs: true, ..base });
    let robot = s.robot().clone();
    let mut r = FlailRecorder(RandomController::new(5, 24), Vec::new());
    let options = EpisodeOptions { frame_every: Some(1), ..Default::default() };
    let t = run_episode(&s, &mut r, 1, options);
    assert!(r.1.iter().all(|i| i.len() == 24));
    // The centre of mass from the recorded link poses and the model's boxes, apart from
    // the physics engine's own bookkeeping that the inputs read.
    let mass: f64 = robot.links.iter().map(|l| l.mass).sum();
    let com_x = |poses: &[neatwalk_eval::sim::LinkPose]| {
        let moment: f64 = robot
            .links
            .iter()
            .zip(poses)
            .map(|(l, p)| {
                let (sin, cos) = f64::from(p.pitch).sin_cos();
                // Pitch turns about -y: a point above the frame moves back as it grows.
                l.mass * (f64::from(p.x) + cos * l.box_center[0] - sin * l.box_center[2])
            })
            .sum();
        moment / mass
    };
    let dt = 1.0 / 120.0;
    let (mut gated, mut open) = ([0; 2], [0; 2]);
    let (mut reads, mut moved) = (Vec::new(), Vec::new());
    for step in 2..r.1.len() {
        let inputs = &r.1[step];
        assert_eq!(inputs[..18], plain.1[step][..18], "step {step}");
        assert_eq!(inputs[22..], plain.1[step][18..], "step {step}");
        // Observed before step `step`: the state after step - 1, which frame `step` drew.
        let seen = &t.records[step - 1];
        let com = com_x(&t.frames[step]);
        for k in 0..2 {
            let (v, lead) = (inputs[18 + 2 * k], inputs[19 + 2 * k]);
            if seen.contact[k] {
                assert_eq!((v, lead), (0.0, 0.0), "step {step}, leg {k} stands: its inputs are shut");
                gated[k] += 1;
            } else {
                let other = seen.foot_x[1 - k];
                assert!(
                    (0.5 * lead - (com - other)).abs() < 2e-3,
                    "step {step}, leg {k}: lead {lead}, com {com}, foot {other}"
                );
                reads.push(2.0 * v);
                moved.push((com - com_x(&t.frames[step - 1])) / dt);
                open[k] += 1;
            }
        }
    }
    assert!(
        gated.iter().chain(&open).all(|&n| n > 20),
        "gated {gated:?}, open {open:?}: the test exercised too little"
    );
    let correlation = correlation(&reads, &moved);
    assert!(correlation > 0.9, "the body's velocity against its centre's motion: correlation {correlation}");
}

/// Drives a flailing robot for 600 control steps under `config`: each step, `adjust`
/// gets the episode and the flailing targets and returns the targets to set.
fn flail_with(
    config: &BipedConfig,
    mut adjust: impl FnMut(&neatwalk_eval::sim::Episode<'_>, &RobotModel, [f64; 6]) -> [f64; 6],
) {
    use neatwalk_eval::conditions::EpisodeConditions;
    let s = sim(config.clone());
    let robot = s.robot().clone();
    let mut episode = s.episode(&EpisodeConditions::draw(config, robot.links.len(), 1));
    let mut flail = RandomController::new(5, 24);
    for _ in 0..600 {
        let targets = adjust(&episode, &robot, flail.targets(&[], &robot));
        episode.set_targets(&targets);
        episode.step();
    }
}

#[test]
fn the_placement_reflex_moves_only_a_swinging_legs_hip_by_the_law() {
    use neatwalk_eval::controller::{PlacementReflex, swing_state};
    let config = BipedConfig {
        fall_height: 0.0,
        placement_lead_gain: 0.5,
        placement_velocity_gain: 0.3,
        placement_target_speed: 0.4,
        ..BipedConfig::default()
    };
    assert!(PlacementReflex::new(&BipedConfig::default()).is_none(), "off by default");
    let reflex = PlacementReflex::new(&config).unwrap();
    let (mut swung, mut stood) = (0, 0);
    flail_with(&config, |episode, robot, before| {
        let mut targets = before;
        let swing = swing_state(episode);
        reflex.apply(episode, robot, &mut targets);
        for (k, leg) in swing.iter().enumerate() {
            let hip = 3 * k;
            match leg {
                Some((v, d)) => {
                    let j = &robot.joints[hip];
                    let expected = (before[hip] + 0.5 * d + 0.3 * (v - 0.4)).clamp(j.lower, j.upper);
                    assert_eq!(targets[hip], expected);
                    swung += usize::from(targets[hip] != before[hip]);
                }
                None => {
                    assert_eq!(targets[hip], before[hip], "a standing leg's hip is the controller's");
                    stood += 1;
                }
            }
            assert_eq!(targets[hip + 1..hip + 3], before[hip + 1..hip + 3], "knees and ankles are the controller's");
        }
        targets
    });
    assert!(swung > 50 && stood > 50, "swung {swung}, stood {stood}: the test exercised too little");
    // In an episode the reflex acts: the same flailing with it on goes elsewhere.
    let run = |c: BipedConfig| run_episode(&sim(c), &mut RandomController::new(5, 24), 1, EpisodeOptions::default());
    let base = BipedConfig { fall_height: 0.0, ..BipedConfig::default() };
    assert_eq!(hash(&run(base.clone())), hash(&run(BipedConfig { placement_lead_gain: 0.0, ..base.clone() })));
    assert_ne!(hash(&run(base)), hash(&run(config.clone())));
    // The target speed acts: without it the same gains go elsewhere again.
    assert_ne!(hash(&run(config.clone())), hash(&run(BipedConfig { placement_target_speed: 0.0, ..config })));
}

#[test]
fn the_torso_reflex_moves_only_a_standing_legs_hip_by_the_law() {
    use neatwalk_eval::controller::TorsoReflex;
    let config =
        BipedConfig { fall_height: 0.0, torso_pitch_gain: 2.0, torso_rate_gain: 0.2, ..BipedConfig::default() };
    assert!(TorsoReflex::new(&BipedConfig::default()).is_none(), "off by default");
    let reflex = TorsoReflex::new(&config).unwrap();
    let (mut moved, mut swung) = (0, 0);
    flail_with(&config, |episode, robot, before| {
        let mut targets = before;
        let correction = 2.0 * f64::from(episode.link_pose(0).pitch) + 0.2 * f64::from(episode.torso_pitch_rate());
        let contacts = episode.foot_contacts();
        reflex.apply(episode, robot, &mut targets);
        for (k, touches) in contacts.into_iter().enumerate() {
            let hip = 3 * k;
            if touches {
                let j = &robot.joints[hip];
                assert_eq!(targets[hip], (before[hip] + correction).clamp(j.lower, j.upper));
                moved += usize::from(targets[hip] != before[hip]);
            } else {
                assert_eq!(targets[hip], before[hip], "a swinging leg's hip is the controller's");
                swung += 1;
            }
            assert_eq!(targets[hip + 1..hip + 3], before[hip + 1..hip + 3], "knees and ankles are the controller's");
        }
        targets
    });
    assert!(moved > 50 && swung > 50, "moved {moved}, swung {swung}: the test exercised too little");
    // The episode applies it: the same flailing with it on goes elsewhere.
    let run = |c: BipedConfig| run_episode(&sim(c), &mut RandomController::new(5, 24), 1, EpisodeOptions::default());
    assert_ne!(hash(&run(BipedConfig { fall_height: 0.0, ..BipedConfig::default() })), hash(&run(config)));
}

#[test]
fn the_torso_reflex_straightens_a_pose_bent_at_the_hips() {
    // Both hips held at 0.1 rad with the feet flat lean the torso forward, rocking about
    // 0.18 rad on average; the reflex on the standing hips takes out about half of the bend
    // at a gain of 1 (a proportional law leaves 1 / (1 + k) of it), and the robot still
    // stands. The wrong sign bends it further and fells it. Gains of 2 and more make the
    // held pose rock until it falls: the reflex is for gains below 1.
    let run = |torso_pitch_gain: f64| {
        let config =
            BipedConfig { torso_pitch_gain, torso_rate_gain: 0.1 * torso_pitch_gain, ..BipedConfig::default() };
        run_episode(&sim(config), &mut HoldController([0.1, 0.0, 0.0, 0.1, 0.0, 0.0]), 1, EpisodeOptions::default())
    };
    let lean = |t: &Trajectory| {
        assert!(!t.fell, "fell");
        let last = &t.records[t.records.len() - 240..];
        last.iter().map(|r| r.pitch).sum::<f64>() / last.len() as f64
    };
    let (held, straightened) = (lean(&run(0.0)), lean(&run(1.0)));
    assert!(held < -0.15, "the bent pose leans forward: pitch {held}");
    assert!(straightened < 0.0 && straightened > 0.6 * held, "with the reflex: pitch {straightened} against {held}");
    assert!(run(-1.0).fell, "the wrong sign stands");
}

//! Running one episode: controller in the loop, perturbations, and the per-step record
//! that fitness functions, metrics and replays read.

use crate::conditions::{EpisodeConditions, Ground, SensorNoise};
use crate::controller::{Controller, GaitClock, PlacementReflex, TargetSmoother, TorsoReflex, observe};
use crate::sim::{BipedSim, LinkPose};
use neatwalk_shared::biped::MAX_INPUTS;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The state after one physics step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepRecord {
    /// Torso centre, forward (m).
    pub torso_x: f64,
    /// Torso centre, height (m).
    pub torso_z: f64,
    /// Torso pitch about -y (rad; positive leans back).
    pub pitch: f64,
    /// Torso forward velocity (m/s).
    pub vx: f64,
    /// Leg angles `hip + pitch` (right, left), rad: positive is forward of vertical.
    pub leg_angle: [f64; 2],
    /// Foot contact with the ground (right, left).
    pub contact: [bool; 2],
    /// Forward position of each ankle (m).
    pub foot_x: [f64; 2],
    /// Estimated servo effort: mean over joints of |PD torque| / torque limit, in [0, 1].
    pub effort: f64,
}

/// A whole episode.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// One record per physics step survived.
    pub records: Vec<StepRecord>,
    /// The episode's full length in physics steps.
    pub total_steps: u64,
    /// Physics step (s).
    pub dt: f64,
    /// Torso start position (forward, m).
    pub start_x: f64,
    /// Whether the torso dropped below the fall height (or the simulation broke).
    pub fell: bool,
    /// Whether a NaN appeared in the state.
    pub nan_seen: bool,
    /// Largest link speed seen (m/s).
    pub max_speed: f64,
    /// Largest joint anchor separation seen (m).
    pub max_joint_error: f64,
    /// Link poses every `frame_every` steps, when recording a replay.
    pub frames: Vec<Vec<LinkPose>>,
    pub frame_every: u32,
    /// The ground the episode ran on (replays draw it).
    pub ground: Ground,
    /// With a controller-set clock rate (`[task] gait_clock_span > 1`): the rate's mean
    /// over the steps run (Hz), the pace the controller chose.
    pub clock_hz: Option<f64>,
}

/// What to record besides the step records.
#[derive(Debug, Clone, Copy, Default)]
pub struct EpisodeOptions {
    /// Record link poses every this many steps (for replays).
    pub frame_every: Option<u32>,
    /// Measure joint errors every step (costs a little).
    pub check_joints: bool,
}

/// Runs one episode of `sim` under `controller`; all randomness comes from `seed`: the
/// episode's conditions ([`EpisodeConditions::draw`]), its pushes (a stream seeded with
/// `seed` itself) and its sensor noise.
pub fn run_episode(sim: &BipedSim, controller: &mut dyn Controller, seed: u64, options: EpisodeOptions) -> Trajectory {
    let conditions = EpisodeConditions::draw(sim.config(), sim.robot().links.len(), seed);
    run_episode_in(sim, controller, &conditions, &mut ChaCha8Rng::seed_from_u64(seed), seed, options)
}

/// Runs one episode under given conditions; `rng` draws the pushes, `seed` seeds the
/// sensor noise. [`run_episode`] is this with the conditions drawn from the seed.
pub fn run_episode_in(
    sim: &BipedSim,
    controller: &mut dyn Controller,
    conditions: &EpisodeConditions,
    rng: &mut ChaCha8Rng,
    seed: u64,
    options: EpisodeOptions,
) -> Trajectory {
    let config = sim.config();
    let robot = sim.robot();
    let mut episode = sim.episode(conditions);
    let mut noise = SensorNoise::new(config.perturbation.sensor_noise, seed);
    let total_steps = config.episode_steps();
    let push_probability = (config.perturbation.push_rate_hz / config.physics_hz).min(1.0);
    let mut t = Trajectory {
        records: Vec::with_capacity(total_steps as usize),
        total_steps,
        dt: 1.0 / config.physics_hz,
        start_x: f64::from(episode.link_pose(0).x),
        frame_every: options.frame_every.unwrap_or(0),
        ground: conditions.ground.clone(),
        ..Trajectory::default()
    };
    let mut inputs = [0.0; MAX_INPUTS];
    let mut clock = GaitClock::new(config);
    let reflex = PlacementReflex::new(config);
    let torso_reflex = TorsoReflex::new(config);
    let mut smoother = TargetSmoother::new(config, episode.joint_angles().map(f64::from));
    for step in 0..total_steps {
        if step % u64::from(config.control_every) == 0 {
            let n = observe(&episode, robot, clock.angle(step as f64 * t.dt), config, &mut inputs);
            if let Some(noise) = &mut noise {
                noise.apply(&mut inputs[..config.input_layout().noisy_count()]);
            }
            let mut targets = controller.targets(&inputs[..n], robot);
            if let Some(rate) = controller.clock_rate() {
                clock.set_rate(rate);
            }
            if let Some(reflex) = &reflex {
                reflex.apply(&episode, robot, &mut targets);
            }
            if let Some(reflex) = &torso_reflex {
                reflex.apply(&episode, robot, &mut targets);
            }
            if let Some(smoother) = &mut smoother {
                targets = smoother.apply(targets);
            }
            episode.set_targets(&targets);
        }
        if push_probability > 0.0 && rng.random_bool(push_probability) {
            let p = &config.perturbation;
            let impulse = p.push_impulse + p.push_growth * step as f64 * t.dt;
            episode.push_torso(rng.random_range(-impulse..=impulse));
        }
        if let Some(every) = options.frame_every
            && step % u64::from(every.max(1)) == 0
        {
            t.frames.push(episode.poses());
        }
        episode.step();

        let torso = episode.link_pose(0);
        let (vx, _) = episode.torso_velocity();
        let q = episode.joint_angles();
        let qd = episode.joint_velocities();
        if !(torso.x.is_finite() && torso.z.is_finite() && torso.pitch.is_finite()) || q.iter().any(|a| !a.is_finite())
        {
            t.nan_seen = true;
            t.fell = true;
            break;
        }
        let targets = episode.targets();
        let kp = episode.kp();
        let mut effort = 0.0;
        for (i, j) in robot.joints.iter().enumerate() {
            let tau = kp[i] * (targets[i] - f64::from(q[i])) - config.kd * f64::from(qd[i]);
            effort += tau.abs().min(j.effort) / j.effort;
        }
        let pitch = f64::from(torso.pitch);
        let feet = episode.feet();
        let contact = episode.foot_contacts();
        clock.after_step(contact, (step + 1) as f64 * t.dt);
        if let Some(rate) = clock.rate() {
            *t.clock_hz.get_or_insert(0.0) += rate;
        }
        t.records.push(StepRecord {
            torso_x: f64::from(torso.x),
            torso_z: f64::from(torso.z),
            pitch,
            vx: f64::from(vx),
            leg_angle: [f64::from(q[0]) + pitch, f64::from(q[3]) + pitch],
            contact,
            foot_x: feet.map(|f| f64::from(f.x)),
            effort: effort / robot.joints.len() as f64,
        });
        t.max_speed = t.max_speed.max(f64::from(episode.max_speed()));
        if options.check_joints {
            t.max_joint_error = t.max_joint_error.max(f64::from(episode.max_joint_error()));
        }
        if f64::from(torso.z) < config.fall_height {
            t.fell = true;
            break;
        }
    }
    if options.frame_every.is_some() {
        t.frames.push(episode.poses());
    }
    if let Some(sum) = &mut t.clock_hz {
        *sum /= t.records.len().max(1) as f64;
    }
    t
}

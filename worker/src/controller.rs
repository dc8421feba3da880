//! The controller interface: observations in, joint targets out.
//!
//! The layout and scaling of the inputs and 6 outputs are documented in
//! `neatwalk_shared::biped`; this module computes them from an episode.

use crate::robot::RobotModel;
use crate::sim::Episode;
use neatwalk_shared::Network;
use neatwalk_shared::biped::{BODY_INPUTS, BipedConfig, MAX_INPUTS, TargetMapping};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Number of controller outputs.
pub const OUTPUTS: usize = 6;

/// Builds the scaled inputs from the episode's state at time `t` (s): the 15 body inputs,
/// then the gait clock's two when `clock_hz > 0`. Returns how many were written.
pub fn observe(
    episode: &Episode<'_>,
    robot: &RobotModel,
    t: f64,
    config: &BipedConfig,
    out: &mut [f64; MAX_INPUTS],
) -> usize {
    let (vx, vz) = episode.torso_velocity();
    let pitch = episode.link_pose(0).pitch;
    let q = episode.joint_angles();
    let qd = episode.joint_velocities();
    out[0] = f64::from(vx) / 2.0;
    out[1] = f64::from(vz) / 2.0;
    out[2] = f64::from(pitch) / std::f64::consts::PI;
    for (i, j) in robot.joints.iter().enumerate() {
        out[3 + i] = config.target_mapping.normalise(f64::from(q[i]), j.lower, j.upper);
        out[9 + i] = f64::from(qd[i]) / 10.0;
    }
    if config.gait_clock_hz > 0.0 {
        let (sin, cos) = libm::sincos(2.0 * std::f64::consts::PI * config.gait_clock_hz * t);
        out[BODY_INPUTS] = sin;
        out[BODY_INPUTS + 1] = cos;
        MAX_INPUTS
    } else {
        BODY_INPUTS
    }
}

/// Maps 6 raw outputs onto joint targets, each onto its joint's own range.
pub fn targets_from_outputs(outputs: &[f64; OUTPUTS], robot: &RobotModel, mapping: TargetMapping) -> [f64; OUTPUTS] {
    std::array::from_fn(|i| {
        let j = &robot.joints[i];
        mapping.target(outputs[i], j.lower, j.upper)
    })
}

/// Anything that turns observations into joint targets (rad).
pub trait Controller {
    fn targets(&mut self, inputs: &[f64], robot: &RobotModel) -> [f64; OUTPUTS];
}

/// An evolved network.
pub struct NetworkController<'a> {
    pub network: &'a mut Network,
    pub mapping: TargetMapping,
}

impl Controller for NetworkController<'_> {
    fn targets(&mut self, inputs: &[f64], robot: &RobotModel) -> [f64; OUTPUTS] {
        let mut out = [0.0; OUTPUTS];
        self.network.activate(inputs, &mut out);
        targets_from_outputs(&out, robot, self.mapping)
    }
}

/// Holds every joint at a fixed angle (0: the standing pose).
pub struct HoldController(pub [f64; OUTPUTS]);

impl Controller for HoldController {
    fn targets(&mut self, _inputs: &[f64], _robot: &RobotModel) -> [f64; OUTPUTS] {
        self.0
    }
}

/// Random targets anywhere in each joint's range, redrawn every `hold_steps` calls:
/// the stress test of the simulator.
pub struct RandomController {
    rng: ChaCha8Rng,
    hold_steps: u32,
    calls: u32,
    current: [f64; OUTPUTS],
}

impl RandomController {
    pub fn new(seed: u64, hold_steps: u32) -> RandomController {
        RandomController {
            rng: ChaCha8Rng::seed_from_u64(seed),
            hold_steps: hold_steps.max(1),
            calls: 0,
            current: [0.0; OUTPUTS],
        }
    }
}

impl Controller for RandomController {
    fn targets(&mut self, _inputs: &[f64], robot: &RobotModel) -> [f64; OUTPUTS] {
        if self.calls.is_multiple_of(self.hold_steps) {
            for (i, j) in robot.joints.iter().enumerate() {
                self.current[i] = self.rng.random_range(j.lower..=j.upper);
            }
        }
        self.calls += 1;
        self.current
    }
}

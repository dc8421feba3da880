//! The controller interface: observations in, joint targets out.
//!
//! The layout and scaling of the inputs and 6 outputs are documented in
//! `neatwalk_shared::biped`; this module computes them from an episode.

use crate::robot::RobotModel;
use crate::sim::Episode;
use neatwalk_shared::biped::{BODY_INPUTS, BipedConfig, MAX_INPUTS, TargetMapping, signed_output};
use neatwalk_shared::{Activation, Network};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Number of controller outputs.
pub const OUTPUTS: usize = 6;

/// Builds the scaled inputs from the episode's state at time `t` (s): the 15 body inputs,
/// the balance inputs when `config.balance_inputs`, then the gait clock's two when
/// `config.gait_clock_hz > 0`. Returns how many were written.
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
    let layout = config.input_layout();
    if layout.balance {
        out[BODY_INPUTS] = f64::from(episode.torso_pitch_rate()) / 5.0;
        for (k, touches) in episode.foot_contacts().into_iter().enumerate() {
            out[BODY_INPUTS + 1 + k] = if touches { 1.0 } else { 0.0 };
        }
    }
    if layout.clock {
        let (sin, cos) = libm::sincos(2.0 * std::f64::consts::PI * config.gait_clock_hz * t);
        out[layout.clock_index()] = sin;
        out[layout.clock_index() + 1] = cos;
    }
    layout.count()
}

/// Maps 6 outputs, read on [-1, 1], onto joint targets, each onto its joint's own range.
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

/// An evolved network; its outputs are read by [`signed_output`], clipped to [-1, 1] and
/// scaled by `[task] output_scale` before the mapping.
pub struct NetworkController<'a> {
    network: &'a mut Network,
    /// The output nodes' activations, looked up once rather than every control step.
    activations: [Activation; OUTPUTS],
    mapping: TargetMapping,
    scale: f64,
}

impl<'a> NetworkController<'a> {
    /// Panics if the network does not have 6 outputs (tasks build networks of their shape).
    /// A controller drives one episode, so a recurrent network starts it from rest.
    pub fn new(network: &'a mut Network, config: &BipedConfig) -> NetworkController<'a> {
        network.reset();
        let activations = std::array::from_fn(|i| network.output_activation(i));
        NetworkController { network, activations, mapping: config.target_mapping, scale: config.output_scale }
    }
}

impl Controller for NetworkController<'_> {
    fn targets(&mut self, inputs: &[f64], robot: &RobotModel) -> [f64; OUTPUTS] {
        let mut out = [0.0; OUTPUTS];
        self.network.activate(inputs, &mut out);
        for (o, &activation) in out.iter_mut().zip(&self.activations) {
            // NaN survives the clamp; the mapping reads it as 0.
            *o = self.scale * signed_output(*o, activation).clamp(-1.0, 1.0);
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use neatwalk_shared::Genome;

    /// Targets of a connection-free network whose outputs sit at `bias` through `activation`.
    fn saturated(activation: Activation, bias: f64, output_scale: f64) -> [f64; OUTPUTS] {
        let mut genome = Genome::empty(1, OUTPUTS as u32, activation);
        for node in &mut genome.nodes[1..] {
            node.bias = bias;
        }
        let mut net = Network::compile(&genome).unwrap();
        let config = BipedConfig { output_scale, ..BipedConfig::default() };
        NetworkController::new(&mut net, &config).targets(&[0.0], &RobotModel::builtin())
    }

    #[test]
    fn sigmoid_outputs_bend_the_knees_and_the_scale_bounds_every_target() {
        let robot = RobotModel::builtin();
        let (lower, upper): (Vec<f64>, Vec<f64>) = robot.joints.iter().map(|j| (j.lower, j.upper)).unzip();
        assert_eq!(saturated(Activation::SteepSigmoid, 0.0, 1.0), [0.0; OUTPUTS], "zero input: the standing pose");
        for scale in [1.0, 0.25] {
            let low = saturated(Activation::SteepSigmoid, -10.0, scale);
            let high = saturated(Activation::TwoTanh, 10.0, scale);
            for i in 0..OUTPUTS {
                assert!((low[i] - scale * lower[i]).abs() < 1e-6, "joint {i} at scale {scale}: {}", low[i]);
                assert!((high[i] - scale * upper[i]).abs() < 1e-6, "joint {i} at scale {scale}: {}", high[i]);
            }
        }
        // A knee (range [-1.57, 0.2]) bends fully on a low sigmoid: once it could not.
        assert!(saturated(Activation::SteepSigmoid, -10.0, 1.0)[1] < -1.5);
    }
}

//! The controller interface: observations in, joint targets out.
//!
//! The layout and scaling of the inputs and 6 outputs are documented in
//! `neatwalk_shared::biped`; this module computes them from an episode.

use crate::robot::RobotModel;
use crate::sim::Episode;
use neatwalk_shared::biped::{
    BODY_INPUTS, BipedConfig, CLOCK_RESET_SWING_SECONDS, InputLayout, MAX_INPUTS, TargetMapping, mirror_outputs,
    signed_output,
};
use neatwalk_shared::{Activation, Network};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Number of controller outputs.
pub const OUTPUTS: usize = 6;

/// Builds the scaled inputs from the episode's state: the 15 body inputs, the balance
/// inputs when `config.balance_inputs`, the foot-placement inputs when
/// `config.placement_inputs`, then the gait clock's two, `sin` and `cos` of
/// `clock_angle` ([`GaitClock::angle`]), when `config.gait_clock_hz > 0`. Returns how
/// many were written.
pub fn observe(
    episode: &Episode<'_>,
    robot: &RobotModel,
    clock_angle: f64,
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
    if layout.placement {
        for (k, swing) in swing_state(episode).into_iter().enumerate() {
            let at = layout.placement_index() + 2 * k;
            (out[at], out[at + 1]) = swing.map_or((0.0, 0.0), |(v, d)| (v / 2.0, d / 0.5));
        }
    }
    if layout.clock {
        let (sin, cos) = libm::sincos(clock_angle);
        out[layout.clock_index()] = sin;
        out[layout.clock_index() + 1] = cos;
    }
    layout.count()
}

/// Per leg (right, left), while its foot is off the ground: the whole body's forward
/// velocity (m/s) and its centre of mass's lead over the other, stance, foot (m), the `v`
/// and `d` of SIMBICON's foot-placement law; `None` while the foot touches the ground.
pub fn swing_state(episode: &Episode<'_>) -> [Option<(f64, f64)>; 2] {
    let (com_x, com_vx) = episode.centre_of_mass();
    let contacts = episode.foot_contacts();
    let feet = episode.feet();
    std::array::from_fn(|k| (!contacts[k]).then(|| (f64::from(com_vx), f64::from(com_x - feet[1 - k].x))))
}

/// `[task] placement_lead_gain`, `placement_velocity_gain` and `placement_target_speed`:
/// the foot-placement reflex under the network, which adds `c_d d + c_v (v - v_t)` to a
/// swinging leg's hip target.
#[derive(Debug, Clone, Copy)]
pub struct PlacementReflex {
    lead_gain: f64,
    velocity_gain: f64,
    target_speed: f64,
}

impl PlacementReflex {
    /// The reflex of `config`; `None` when both gains are 0.
    pub fn new(config: &BipedConfig) -> Option<PlacementReflex> {
        let (lead_gain, velocity_gain) = (config.placement_lead_gain, config.placement_velocity_gain);
        let target_speed = config.placement_target_speed;
        (lead_gain != 0.0 || velocity_gain != 0.0).then_some(PlacementReflex { lead_gain, velocity_gain, target_speed })
    }

    /// Moves each swinging leg's hip target by the law, within the hip's range.
    pub fn apply(&self, episode: &Episode<'_>, robot: &RobotModel, targets: &mut [f64; OUTPUTS]) {
        for (k, swing) in swing_state(episode).into_iter().enumerate() {
            if let Some((v, d)) = swing {
                // Joints run hip, knee, ankle per leg, right then left.
                let (hip, joint) = (3 * k, &robot.joints[3 * k]);
                targets[hip] = (targets[hip] + self.lead_gain * d + self.velocity_gain * (v - self.target_speed))
                    .clamp(joint.lower, joint.upper);
            }
        }
    }
}

/// `[task] torso_pitch_gain` and `torso_rate_gain`: SIMBICON's torso control as a reflex
/// under the network, which adds `k_p pitch + k_d pitch_rate` to a standing leg's hip
/// target.
#[derive(Debug, Clone, Copy)]
pub struct TorsoReflex {
    pitch_gain: f64,
    rate_gain: f64,
}

impl TorsoReflex {
    /// The reflex of `config`; `None` when both gains are 0.
    pub fn new(config: &BipedConfig) -> Option<TorsoReflex> {
        let (pitch_gain, rate_gain) = (config.torso_pitch_gain, config.torso_rate_gain);
        (pitch_gain != 0.0 || rate_gain != 0.0).then_some(TorsoReflex { pitch_gain, rate_gain })
    }

    /// Moves each standing leg's hip target by the law, within the hip's range.
    pub fn apply(&self, episode: &Episode<'_>, robot: &RobotModel, targets: &mut [f64; OUTPUTS]) {
        let pitch = f64::from(episode.link_pose(0).pitch);
        let correction = self.pitch_gain * pitch + self.rate_gain * f64::from(episode.torso_pitch_rate());
        for (k, touches) in episode.foot_contacts().into_iter().enumerate() {
            if touches {
                let (hip, joint) = (3 * k, &robot.joints[3 * k]);
                targets[hip] = (targets[hip] + correction).clamp(joint.lower, joint.upper);
            }
        }
    }
}

/// The gait clock of one episode: its angle is `2 pi gait_clock_hz t`, or, with
/// `[task] gait_clock_reset`, `2 pi (phase + gait_clock_hz (t - landed))` after the last
/// landing at time `landed`, `phase` 0 for the right foot and 1/2 for the left. With
/// `[task] gait_clock_span > 1` the controller sets the rate ([`GaitClock::set_rate`]) and
/// the phase is summed step by step instead.
#[derive(Debug, Clone)]
pub struct GaitClock {
    hz: f64,
    reset: bool,
    /// The phase summed step by step, with a controller-set rate.
    paced: Option<PacedPhase>,
    /// Physics steps a foot must be off the ground for its touching down to count.
    swing_steps: u64,
    /// Steps each foot has been off the ground since it last touched it; `None` before
    /// its first touch (the drop at the start is no step).
    off_steps: [Option<u64>; 2],
    /// The last landing: the phase it set (cycles) and its time (s).
    anchor: Option<(f64, f64)>,
}

impl GaitClock {
    /// The clock of an episode under `config`, at phase 0 at time 0.
    pub fn new(config: &BipedConfig) -> GaitClock {
        GaitClock {
            hz: config.gait_clock_hz,
            reset: config.gait_clock_reset,
            paced: config.clock_rate_output().then_some(PacedPhase {
                span: config.gait_clock_span,
                cycles: 0.0,
                hz: config.gait_clock_hz,
                dt: 1.0 / config.physics_hz,
            }),
            swing_steps: (CLOCK_RESET_SWING_SECONDS * config.physics_hz).round() as u64,
            off_steps: [None; 2],
            anchor: None,
        }
    }

    /// The clock's angle (rad) at time `t` (s), the end of the last step passed to
    /// [`GaitClock::after_step`].
    pub fn angle(&self, t: f64) -> f64 {
        if let Some(paced) = &self.paced {
            return 2.0 * std::f64::consts::PI * paced.cycles;
        }
        match self.anchor {
            // The unreset clock's exact expression: results without resets keep their bits.
            None => 2.0 * std::f64::consts::PI * self.hz * t,
            Some((phase, landed)) => 2.0 * std::f64::consts::PI * (phase + self.hz * (t - landed)),
        }
    }

    /// With a controller-set rate, sets it from the controller's rate output `r` (read on
    /// [-1, 1]; NaN reads 0): `gait_clock_hz * gait_clock_span^r` from the next step on.
    /// Without, does nothing.
    pub fn set_rate(&mut self, r: f64) {
        if let Some(paced) = &mut self.paced {
            let r = if r.is_nan() { 0.0 } else { r.clamp(-1.0, 1.0) };
            paced.hz = self.hz * paced.span.powf(r);
        }
    }

    /// The rate (Hz) the clock runs at now, with a controller-set rate; `None` without.
    pub fn rate(&self) -> Option<f64> {
        self.paced.map(|p| p.hz)
    }

    /// Reads the foot contacts (right, left) at the end of a physics step, at time `t`.
    pub fn after_step(&mut self, contacts: [bool; 2], t: f64) {
        if let Some(paced) = &mut self.paced {
            paced.cycles += paced.hz * paced.dt;
        }
        if !self.reset {
            return;
        }
        for (k, touches) in contacts.into_iter().enumerate() {
            let off = &mut self.off_steps[k];
            match (touches, *off) {
                (true, Some(steps)) if steps >= self.swing_steps => {
                    self.anchor = Some((0.5 * k as f64, t));
                    if let Some(paced) = &mut self.paced {
                        paced.cycles = 0.5 * k as f64;
                    }
                    *off = Some(0);
                }
                (true, _) => *off = Some(0),
                (false, Some(steps)) => *off = Some(steps + 1),
                (false, None) => {}
            }
        }
    }
}

/// A gait clock's phase under a controller-set rate.
#[derive(Debug, Clone, Copy)]
struct PacedPhase {
    /// `gait_clock_span`.
    span: f64,
    /// The phase (cycles).
    cycles: f64,
    /// The rate it advances at (Hz), the controller's last.
    hz: f64,
    /// The physics step (s).
    dt: f64,
}

/// The first-order lag of `[task] target_smoothing` between a controller's targets and
/// the servos' setpoints, one per episode.
#[derive(Debug, Clone)]
pub struct TargetSmoother {
    /// The share of the old setpoint kept each control step: `exp(-dt / target_smoothing)`.
    keep: f64,
    setpoints: [f64; OUTPUTS],
}

impl TargetSmoother {
    /// The smoother of an episode under `config`, its setpoints at the joint angles the
    /// episode starts from; `None` when `target_smoothing` is 0.
    pub fn new(config: &BipedConfig, start: [f64; OUTPUTS]) -> Option<TargetSmoother> {
        (config.target_smoothing > 0.0).then(|| {
            let dt = f64::from(config.control_every) / config.physics_hz;
            TargetSmoother { keep: (-dt / config.target_smoothing).exp(), setpoints: start }
        })
    }

    /// The setpoints after one control step towards `targets`.
    pub fn apply(&mut self, targets: [f64; OUTPUTS]) -> [f64; OUTPUTS] {
        self.setpoints = std::array::from_fn(|i| self.keep * self.setpoints[i] + (1.0 - self.keep) * targets[i]);
        self.setpoints
    }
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

    /// The gait clock's rate output of the last [`Controller::targets`] call, on [-1, 1]
    /// ([`GaitClock::set_rate`]); `None`: this controller leaves the rate alone.
    fn clock_rate(&self) -> Option<f64> {
        None
    }
}

/// An evolved network; its outputs are read by [`signed_output`], clipped to [-1, 1] and
/// scaled by `[task] output_scale` before the mapping. With `[task] mirrored_legs` it
/// reads and drives the legs by role ([`InputLayout::mirror`]).
pub struct NetworkController<'a> {
    network: &'a mut Network,
    /// The output nodes' activations, looked up once rather than every control step.
    activations: [Activation; OUTPUTS],
    mapping: TargetMapping,
    scale: f64,
    /// The layout to mirror, with `mirrored_legs`.
    mirror: Option<InputLayout>,
    /// The network's view of the inputs when mirrored.
    view: [f64; MAX_INPUTS],
    /// The seventh output, the clock's rate, when the network has one
    /// (`[task] gait_clock_span > 1`): its activation and last value.
    rate: Option<(Activation, f64)>,
}

impl<'a> NetworkController<'a> {
    /// Panics if the network does not have 6 outputs, or 7 with a controller-set clock
    /// rate (tasks build networks of their shape). A controller drives one episode, so a
    /// recurrent network starts it from rest.
    pub fn new(network: &'a mut Network, config: &BipedConfig) -> NetworkController<'a> {
        assert_eq!(network.num_outputs(), config.outputs(), "a biped network's outputs");
        network.reset();
        let activations = std::array::from_fn(|i| network.output_activation(i));
        let rate = config.clock_rate_output().then(|| (network.output_activation(OUTPUTS), 0.0));
        NetworkController {
            network,
            activations,
            mapping: config.target_mapping,
            scale: config.output_scale,
            mirror: config.mirrored_legs.then(|| config.input_layout()),
            view: [0.0; MAX_INPUTS],
            rate,
        }
    }
}

impl Controller for NetworkController<'_> {
    fn targets(&mut self, inputs: &[f64], robot: &RobotModel) -> [f64; OUTPUTS] {
        let mut all = [0.0; OUTPUTS + 1];
        let n = OUTPUTS + usize::from(self.rate.is_some());
        let swapped = match self.mirror {
            Some(layout) => {
                let view = &mut self.view[..inputs.len()];
                let swapped = layout.mirror(inputs, view);
                self.network.activate(view, &mut all[..n]);
                swapped
            }
            None => {
                self.network.activate(inputs, &mut all[..n]);
                false
            }
        };
        if let Some((activation, rate)) = &mut self.rate {
            // Shared by both legs, so never mirrored, and not scaled: a rate, not an angle.
            *rate = signed_output(all[OUTPUTS], *activation);
        }
        let mut out: [f64; OUTPUTS] = std::array::from_fn(|i| all[i]);
        for (o, &activation) in out.iter_mut().zip(&self.activations) {
            // NaN survives the clamp; the mapping reads it as 0.
            *o = self.scale * signed_output(*o, activation).clamp(-1.0, 1.0);
        }
        mirror_outputs(&mut out, swapped);
        targets_from_outputs(&out, robot, self.mapping)
    }

    fn clock_rate(&self) -> Option<f64> {
        self.rate.map(|(_, r)| r)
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
    fn a_mirrored_controller_drives_each_leg_in_one_half_cycle_as_the_other_in_the_next() {
        use neatwalk_shared::{ConnectionGene, NodeId};
        use std::f64::consts::PI;
        let layout = InputLayout { balance: true, placement: true, clock: true };
        let n = layout.count();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut genome = Genome::empty(n as u32, OUTPUTS as u32, Activation::TwoTanh);
        for (innovation, (i, o)) in (0..n as u32).flat_map(|i| (0..OUTPUTS as u32).map(move |o| (i, o))).enumerate() {
            let (input, output) = (NodeId(i), NodeId(n as u32 + o));
            let weight = rng.random_range(-0.3..0.3);
            genome.insert_connection(ConnectionGene {
                innovation: innovation as u64,
                input,
                output,
                weight,
                enabled: true,
            });
        }
        let mut net = Network::compile(&genome).unwrap();
        // The oracle: each input's twin is the input of the same name on the other side.
        let names = layout.names();
        let other_side = |name: &str| {
            let swapped = name.replace("_r ", "_R ").replace("_l ", "_r ").replace("_R ", "_l ");
            swapped.replace("right", "RIGHT").replace("left", "right").replace("RIGHT", "left")
        };
        let twin: Vec<usize> = names.iter().map(|m| names.iter().position(|o| *o == other_side(m)).unwrap()).collect();
        assert_eq!((0..n).filter(|&i| twin[i] != i).count(), 18, "12 joint, 2 contact and 4 placement inputs");
        let robot = RobotModel::builtin();
        let config = |mirrored_legs| BipedConfig {
            gait_clock_hz: 1.0,
            balance_inputs: true,
            placement_inputs: true,
            mirrored_legs,
            ..BipedConfig::default()
        };
        let (mirrored, plain) = (config(true), config(false));
        let clock = layout.clock_index();
        let with_clock = |x: &[f64], angle: f64| {
            let mut x = x.to_vec();
            (x[clock], x[clock + 1]) = libm::sincos(angle);
            x
        };
        let mut plain_gap: f64 = 0.0;
        for _ in 0..200 {
            let angle = rng.random_range(0.01..PI - 0.01);
            let x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let sides_swapped: Vec<f64> = (0..n).map(|i| x[twin[i]]).collect();
            let (first, second) = (with_clock(&x, angle), with_clock(&sides_swapped, angle + PI));
            let targets =
                |c: &BipedConfig, x: &[f64], net: &mut Network| NetworkController::new(net, c).targets(x, &robot);
            let (a, b) = (targets(&mirrored, &first, &mut net), targets(&mirrored, &second, &mut net));
            for k in 0..3 {
                // What the right leg does in the first half, the left leg does in the second.
                assert!((a[k] - b[3 + k]).abs() < 1e-9 && (a[3 + k] - b[k]).abs() < 1e-9, "{a:?} against {b:?}");
            }
            // In the first half the network reads the inputs as they are, at twice the clock.
            let as_read = targets(&plain, &with_clock(&x, 2.0 * angle), &mut net);
            assert!((0..OUTPUTS).all(|k| (a[k] - as_read[k]).abs() < 1e-9), "{a:?} against {as_read:?}");
            let (c, d) = (targets(&plain, &first, &mut net), targets(&plain, &second, &mut net));
            plain_gap = plain_gap.max((0..3).map(|k| (c[k] - d[3 + k]).abs()).fold(0.0, f64::max));
        }
        assert!(plain_gap > 0.05, "the same network unmirrored has no such symmetry: {plain_gap}");
    }

    #[test]
    fn the_clock_resets_on_landings_after_a_swing_and_ignores_chatter() {
        let config = BipedConfig { gait_clock_hz: 1.5, gait_clock_reset: true, ..BipedConfig::default() };
        let dt = 1.0 / config.physics_hz;
        let mut clock = GaitClock::new(&config);
        let free = |t: f64| 2.0 * std::f64::consts::PI * 1.5 * t;
        let mut step = 0u64;
        let mut run = |clock: &mut GaitClock, contacts: [bool; 2], steps: u64| {
            for _ in 0..steps {
                step += 1;
                clock.after_step(contacts, step as f64 * dt);
            }
            step as f64 * dt
        };
        // The drop at the start: feet in the air, then both land; no reset.
        run(&mut clock, [false, false], 20);
        let t = run(&mut clock, [true, true], 1);
        assert_eq!(clock.angle(t), free(t));
        // The right foot lifts for 2 steps (chatter, under 0.05 s = 6 steps): no reset.
        run(&mut clock, [false, true], 2);
        let t = run(&mut clock, [true, true], 10);
        assert_eq!(clock.angle(t), free(t));
        // A 30-step swing of the left foot: its landing sets half a cycle.
        run(&mut clock, [true, false], 30);
        let landed = run(&mut clock, [true, true], 1);
        assert!((clock.angle(landed) - std::f64::consts::PI).abs() < 1e-12);
        let later = landed + 0.1;
        assert!((clock.angle(later) - 2.0 * std::f64::consts::PI * (0.5 + 0.15)).abs() < 1e-12);
        // Then the right one: back to 0.
        run(&mut clock, [false, true], 6);
        let landed = run(&mut clock, [true, true], 1);
        assert!(clock.angle(landed).abs() < 1e-12);
        // Without the option the same feet change nothing.
        let mut blind = GaitClock::new(&BipedConfig { gait_clock_reset: false, ..config });
        blind.after_step([false, false], 0.0);
        for k in 0..40 {
            blind.after_step([k % 10 < 5, true], k as f64 * dt);
        }
        assert_eq!(blind.angle(1.0), free(1.0));
    }

    #[test]
    fn a_controller_set_rate_speeds_the_clock_within_its_span_and_landings_still_reset_it() {
        let config = BipedConfig { gait_clock_hz: 1.0, gait_clock_span: 2.0, ..BipedConfig::default() };
        let (dt, tau) = (1.0 / config.physics_hz, 2.0 * std::f64::consts::PI);
        let mut clock = GaitClock::new(&config);
        // 120 steps (1 s) at r = 0 is one cycle, at r = 1 two, at r = -1 half of one.
        let mut t = 0.0;
        for (r, cycles) in [(0.0, 1.0), (1.0, 3.0), (-1.0, 3.5), (f64::NAN, 4.5), (7.0, 6.5)] {
            clock.set_rate(r);
            for _ in 0..120 {
                t += dt;
                clock.after_step([false, false], t);
            }
            assert!((clock.angle(t) - tau * cycles).abs() < 1e-9, "r {r}: {} cycles", clock.angle(t) / tau);
        }
        let mut reset = GaitClock::new(&BipedConfig { gait_clock_reset: true, ..config.clone() });
        reset.set_rate(1.0);
        reset.after_step([true, true], dt);
        for k in 2..40 {
            reset.after_step([true, false], k as f64 * dt);
        }
        reset.after_step([true, true], 40.0 * dt);
        assert!((reset.angle(40.0 * dt) - tau * 0.5).abs() < 1e-12, "the left foot's landing: half a cycle");
        reset.after_step([true, true], 41.0 * dt);
        assert!((reset.angle(41.0 * dt) - tau * (0.5 + 2.0 * dt)).abs() < 1e-12, "then on at the set rate");
        // Without a span the rate output changes nothing.
        let mut fixed = GaitClock::new(&BipedConfig { gait_clock_span: 1.0, ..config });
        fixed.set_rate(1.0);
        fixed.after_step([false, false], 0.5);
        assert_eq!(fixed.angle(0.5), tau * 0.5);
    }

    #[test]
    fn the_seventh_output_is_the_clock_rate_unscaled_and_the_joints_are_as_with_six() {
        let config =
            BipedConfig { gait_clock_hz: 1.0, gait_clock_span: 1.5, output_scale: 0.2, ..BipedConfig::default() };
        let mut genome = Genome::empty(1, 7, Activation::TwoTanh);
        for (k, node) in genome.nodes[1..].iter_mut().enumerate() {
            node.bias = 0.1 * k as f64 - 0.2;
        }
        let mut net = Network::compile(&genome).unwrap();
        let robot = RobotModel::builtin();
        let mut paced = NetworkController::new(&mut net, &config);
        assert_eq!(paced.clock_rate(), Some(0.0), "0 before the first step");
        let targets = paced.targets(&[0.0], &robot);
        let rate = paced.clock_rate().unwrap();
        assert!((rate - Activation::TwoTanh.apply(0.4)).abs() < 1e-12, "{rate}");
        genome.nodes.pop();
        genome.num_outputs = 6;
        let mut six = Network::compile(&genome).unwrap();
        let plain = BipedConfig { gait_clock_span: 1.0, ..config };
        let mut unpaced = NetworkController::new(&mut six, &plain);
        assert_eq!(unpaced.targets(&[0.0], &robot), targets);
        assert_eq!(unpaced.clock_rate(), None);
    }

    #[test]
    fn the_smoother_starts_at_the_joints_and_closes_on_a_step_at_its_time_constant() {
        let start = [0.1, -0.2, 0.0, 0.3, -0.1, 0.05];
        assert!(TargetSmoother::new(&BipedConfig::default(), start).is_none(), "off by default");
        let config = BipedConfig { target_smoothing: 0.1, ..BipedConfig::default() };
        let mut smoother = TargetSmoother::new(&config, start).unwrap();
        let step = [0.5; OUTPUTS];
        let first = smoother.apply(step);
        let keep = (-1.0 / (config.physics_hz * 0.1)).exp();
        for i in 0..OUTPUTS {
            assert!((first[i] - (keep * start[i] + (1.0 - keep) * step[i])).abs() < 1e-15);
        }
        // After one time constant (12 steps at 120 Hz) 1 - 1/e of the step is covered.
        let mut now = first;
        for _ in 1..12 {
            now = smoother.apply(step);
        }
        for i in 0..OUTPUTS {
            let covered = (now[i] - start[i]) / (step[i] - start[i]);
            assert!((covered - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "joint {i}: {covered}");
        }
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

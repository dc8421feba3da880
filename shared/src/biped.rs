//! What both sides know of the biped: its controller interface and its task config.
//!
//! The simulation itself lives in `neatwalk-eval`; the coordinator needs the names (to draw
//! networks and export controllers) and the config (to refuse a bad experiment at submit).
//!
//! ## Inputs (15 to 24), each scaled to about [-1, 1]
//! | # | input | unit | scaling |
//! |---|---|---|---|
//! | 0 | torso forward velocity | m/s | / 2 |
//! | 1 | torso vertical velocity | m/s | / 2 |
//! | 2 | torso pitch (about -y: positive leans back, as the reference) | rad | / pi |
//! | 3-8 | hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l angles | rad | joint range onto [-1, 1], the inverse of the output mapping |
//! | 9-14 | the same joints' angular velocities | rad/s | / 10 |
//! | 15 | torso pitch rate, same sign as the pitch (only when `balance_inputs`) | rad/s | / 5 |
//! | 16-17 | right, left foot touches the ground: 1, else 0 (only when `balance_inputs`) | - | - |
//! | next 4 | foot placement (only when `placement_inputs`), per leg, right then left, each 0 unless that leg's foot is off the ground: the whole body's forward velocity (its centre of mass's), and the centre of mass's lead over the other foot | m/s, m | / 2, / 0.5 |
//! | next 2 | gait clock `sin`, `cos` of `2 pi gait_clock_hz t` (only when `gait_clock_hz > 0`): the last two inputs | - | - |
//!
//! With `[task] mirrored_legs` the network reads these by role, not by side: in the second
//! half of each clock cycle the right and left legs trade places in the inputs and the
//! outputs, and the clock inputs run at twice the rate ([`InputLayout::mirror`]).
//!
//! The reference fed raw angles and per-step differences x 100 (1 m/s read as 0.417);
//! physical units scaled by fixed constants make a controller independent of the step.
//!
//! ## Outputs (6)
//! One target angle per joint, in the order above: the output is read on [-1, 1]
//! ([`signed_output`]: a sigmoid's (0, 1) is stretched, a signed activation is clipped),
//! scaled by `[task] output_scale` and mapped onto that joint's own range by
//! `[task] target_mapping` (`TargetMapping`): by default 0 is the standing pose (see
//! docs/DECISIONS.md); the reference mapped the knees onto the ankles' range.

use crate::activation::Activation;
use serde::{Deserialize, Serialize};

/// The six actuated joints, in input and output order.
pub const JOINT_NAMES: [&str; 6] = ["hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l"];

/// Largest URDF accepted (the built-in one is 3 KB).
pub const MAX_URDF_BYTES: usize = 1 << 20;

/// The body inputs every biped controller reads.
pub const BODY_INPUTS: usize = 15;
/// The optional balance inputs: torso pitch rate and the two foot contacts.
pub const BALANCE_INPUTS: usize = 3;
/// The optional foot-placement inputs: per leg, the body's velocity and its lead over
/// the other foot, each gated by that leg's foot being off the ground.
pub const PLACEMENT_INPUTS: usize = 4;
/// The optional gait clock's inputs.
pub const CLOCK_INPUTS: usize = 2;
/// How long (s) a foot must have been off the ground for its touching down to reset the
/// gait clock (`[task] gait_clock_reset`): a foot that chatters in stance resets nothing.
pub const CLOCK_RESET_SWING_SECONDS: f64 = 0.05;
/// Inputs with every option on.
pub const MAX_INPUTS: usize = BODY_INPUTS + BALANCE_INPUTS + PLACEMENT_INPUTS + CLOCK_INPUTS;

/// Which optional inputs a controller reads after the 15 body inputs, in this order: the
/// balance inputs, the foot-placement inputs, then the gait clock. The count alone tells
/// them apart (15, 17, 18, 19, 20, 21, 22, 24), so a genome's input count says which
/// layout its run had.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InputLayout {
    /// Torso pitch rate and foot contacts (`[task] balance_inputs`).
    pub balance: bool,
    /// The foot-placement inputs (`[task] placement_inputs`).
    pub placement: bool,
    /// The gait clock (`[task] gait_clock_hz > 0`).
    pub clock: bool,
}

impl InputLayout {
    /// Every layout, each once.
    pub fn all() -> impl Iterator<Item = InputLayout> {
        (0..8u8).map(|bits| InputLayout { balance: bits & 1 != 0, placement: bits & 2 != 0, clock: bits & 4 != 0 })
    }

    /// Number of inputs.
    pub fn count(&self) -> usize {
        self.clock_index() + usize::from(self.clock) * CLOCK_INPUTS
    }

    /// The layout with `count` inputs, if one has that many.
    pub fn from_count(count: usize) -> Option<InputLayout> {
        InputLayout::all().find(|l| l.count() == count)
    }

    /// Index of the first foot-placement input (when `placement`).
    pub fn placement_index(&self) -> usize {
        BODY_INPUTS + usize::from(self.balance) * BALANCE_INPUTS
    }

    /// Index of the first clock input (when `clock`).
    pub fn clock_index(&self) -> usize {
        self.placement_index() + usize::from(self.placement) * PLACEMENT_INPUTS
    }

    /// How many inputs, from the first, carry `[task.perturbation] sensor_noise`: the body
    /// inputs and the pitch rate; the contacts are events, the foot-placement inputs are
    /// gated by them (noise on a gated zero would be a contact's tell) and the clock is
    /// exact.
    pub fn noisy_count(&self) -> usize {
        BODY_INPUTS + usize::from(self.balance)
    }

    /// Names of the inputs, in order.
    pub fn names(&self) -> Vec<String> {
        let mut names = vec!["torso vx".to_string(), "torso vz".to_string(), "torso pitch".to_string()];
        names.extend(JOINT_NAMES.iter().map(|j| format!("{j} angle")));
        names.extend(JOINT_NAMES.iter().map(|j| format!("{j} velocity")));
        if self.balance {
            names.extend(["torso pitch rate", "right foot contact", "left foot contact"].map(String::from));
        }
        if self.placement {
            names.extend(
                ["right swing: body vx", "right swing: body lead", "left swing: body vx", "left swing: body lead"]
                    .map(String::from),
            );
        }
        if self.clock {
            names.extend(["clock sin".to_string(), "clock cos".to_string()]);
        }
        names
    }

    /// The network's view of `inputs` (this layout's, with the clock) under
    /// `[task] mirrored_legs`, written to `out`: the clock inputs `sin a`, `cos a` become
    /// `sin 2a`, `cos 2a`, and in the clock's second half (`sin a < 0`) every right-leg
    /// input trades places with its left-leg twin (angles, velocities, contacts, foot
    /// placement). Returns whether the legs traded places; if they did, the network's
    /// outputs trade places back ([`mirror_outputs`]). Panics without the clock, which
    /// [`BipedConfig::validate`] demands of `mirrored_legs`.
    pub fn mirror(&self, inputs: &[f64], out: &mut [f64]) -> bool {
        out.copy_from_slice(inputs);
        let clock = self.clock_index();
        let (sin, cos) = (inputs[clock], inputs[clock + 1]);
        (out[clock], out[clock + 1]) = (2.0 * sin * cos, cos * cos - sin * sin);
        let swapped = sin < 0.0;
        if swapped {
            // (first right-leg input, its left twin, how many): a missing group swaps none.
            let pairs = [
                (3, 6, 3),
                (9, 12, 3),
                (BODY_INPUTS + 1, BODY_INPUTS + 2, usize::from(self.balance)),
                (self.placement_index(), self.placement_index() + 2, 2 * usize::from(self.placement)),
            ];
            for (right, left, n) in pairs {
                out[right..right + n].copy_from_slice(&inputs[left..left + n]);
                out[left..left + n].copy_from_slice(&inputs[right..right + n]);
            }
        }
        swapped
    }
}

/// Under `[task] mirrored_legs`, the network's six outputs as joint order (right hip,
/// knee, ankle, then left): in the clock's second half ([`InputLayout::mirror`] returned
/// true) the network's right-leg outputs drive the left leg and its left-leg ones the
/// right leg.
pub fn mirror_outputs(outputs: &mut [f64; 6], swapped: bool) {
    if swapped {
        let (right, left) = outputs.split_at_mut(3);
        right.swap_with_slice(left);
    }
}

/// Names of the outputs: the 6 joint targets, then the clock's rate when the controller
/// sets it ([`BipedConfig::gait_clock_span`]).
pub fn output_names(clock_rate: bool) -> Vec<String> {
    let mut names: Vec<String> = JOINT_NAMES.iter().map(|j| format!("{j} target")).collect();
    if clock_rate {
        names.push("clock rate".to_string());
    }
    names
}

/// Settings of a biped episode: the `[task]` table of a biped experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BipedConfig {
    /// Path of a URDF with the six joint names; empty: the built-in `assets/biped.urdf`.
    /// The CLI reads it relative to the experiment file's folder, a coordinator relative
    /// to its `--data` folder, and either puts its content in `urdf_text`: the file is read
    /// once, and no worker or later reader needs it.
    pub urdf: String,
    /// The URDF itself (filled in from `urdf`); when set, `urdf` is only its name.
    pub urdf_text: String,
    /// Simulated seconds per episode.
    pub episode_seconds: f64,
    /// Physics steps per simulated second.
    pub physics_hz: f64,
    /// Solver iterations (substeps) per physics step.
    pub solver_iterations: usize,
    /// Velocity-solver (PGS) passes inside each substep (rapier's
    /// `num_internal_pgs_iterations`). At 120 Hz with one substep, one pass leaves the
    /// multibody marginal: holding its pose it falls after 12 s on the flat box and after
    /// about 1 s on any other ground shape (height field, mesh, hull). Two passes stand
    /// 20 s on flat and uneven ground at the same cost (docs/RESULTS.md), yet their contact
    /// solve never settles: a held pose rocks by ~0.01 rad. Eight bring it to rest for ~5 %
    /// more time. The experiments that reproduce earlier results keep 1; the default stays
    /// 2 because the robust experiments' published results came from it.
    pub solver_pgs_iterations: usize,
    /// The network runs every this many physics steps (1: every step, as the reference).
    pub control_every: u32,
    /// The episode ends when the torso centre drops below this height (m).
    pub fall_height: f64,
    /// Height of the torso centre at the start (m); the reference drops the robot from 1.1.
    pub start_height: f64,
    /// Servo stiffness (N m / rad), all joints.
    pub kp: f64,
    /// Servo damping (N m s / rad), all joints.
    pub kd: f64,
    /// Friction coefficient of robot and ground (the reference's effective mu: 10).
    pub friction: f64,
    /// How an output in [-1, 1] becomes a joint target.
    pub target_mapping: TargetMapping,
    /// The share of each joint's range, on either side of the standing pose, that the
    /// outputs reach: an output `o` in [-1, 1] asks for `target_mapping(output_scale * o)`.
    /// 1: the whole range. Lower values keep saturated (bang-bang) outputs, which steep
    /// sigmoids produce early in a run, from folding the robot up (docs/DECISIONS.md).
    pub output_scale: f64,
    /// Time constant (s) of a first-order low-pass filter between the controller and the
    /// servos: each control step a joint's setpoint moves `1 - exp(-dt / target_smoothing)`
    /// of the way to the new target (`dt` the control period), starting from the joint's
    /// angle at the episode's start. 0: off, the target is the setpoint. A network's
    /// saturated outputs jump between range ends, which stiff position servos turn into
    /// torque spikes; a setpoint that follows with a lag gives smooth joint motion, as a
    /// real servo's bandwidth does (docs/DECISIONS.md).
    pub target_smoothing: f64,
    /// Frequency (Hz) of the gait clock inputs `sin, cos(2 pi f t)`; 0: no clock, 15 inputs.
    /// Without a bias or a clock a feed-forward controller can only walk by reflexes: the
    /// clock gives it a rhythm to shape (docs/DECISIONS.md).
    pub gait_clock_hz: f64,
    /// Phase resetting: the gait clock's phase jumps to 0 when the right foot lands and to
    /// half a cycle when the left one does, and runs on at `gait_clock_hz` in between, so
    /// the rhythm follows the body when a push or the ground shifts a step. A foot lands
    /// when it touches the ground after [`CLOCK_RESET_SWING_SECONDS`] or more off it. Off:
    /// the clock is `2 pi gait_clock_hz t`, blind to the body (docs/DECISIONS.md).
    pub gait_clock_reset: bool,
    /// A clock whose rate the controller sets: above 1, the network has a seventh output,
    /// `r` (read on [-1, 1] like the others, not scaled by `output_scale`), and the clock's
    /// phase advances at `gait_clock_hz * gait_clock_span^r` Hz, `r` held between control
    /// steps (0 before the first). So with `gait_clock_hz = 1.1` and a span of 1.5 the
    /// rate is anywhere in 0.73-1.65 Hz, and each run, each moment of a run, may set its
    /// own pace rather than the one an experiment fixed (the walkers of docs/RESULTS.md
    /// settle near the centre, "A clock the controller paces"). With `gait_clock_reset` a
    /// landing still sets the phase. 1 (the default): six outputs, the clock at
    /// `gait_clock_hz` (docs/DECISIONS.md).
    pub gait_clock_span: f64,
    /// Adds three inputs after the body inputs: the torso's pitch rate and whether each
    /// foot touches the ground. Off (the report's inputs): a controller sees no contact
    /// and no torso rotation rate, which is what a balance reflex or a step in time with
    /// the ground reads (docs/DECISIONS.md).
    pub balance_inputs: bool,
    /// Adds four inputs after the balance inputs (if any) for the balance law of SIMBICON
    /// (Yin et al. 2007), which aims the swing leg at `theta_d + c_d d + c_v v`: per leg,
    /// right then left, the whole body's forward velocity `v` and its centre of mass's
    /// lead `d` over the other (stance) foot, both 0 while that leg's foot touches the
    /// ground. A network needs only two links per leg to the swing hip to express the
    /// law; without the gate it would need a product of the contact and the state, which
    /// sums of tanh nodes hardly make (docs/DECISIONS.md).
    pub placement_inputs: bool,
    /// SIMBICON's foot-placement law as a fixed reflex under the network: while a leg's
    /// foot is off the ground, `placement_lead_gain * d + placement_velocity_gain * (v -
    /// placement_target_speed)` (rad) is added to that leg's hip target (clamped to the
    /// hip's range), `d` (m) and `v` (m/s) as for [`BipedConfig::placement_inputs`]; a
    /// positive hip angle swings the leg forward, so positive gains step further ahead of
    /// a body that leads or is fast.
    /// Both 0: off. Part of the task, not of the network: an exported controller's
    /// caller applies it too (docs/DECISIONS.md).
    pub placement_lead_gain: f64,
    /// The velocity gain `c_v` (rad per m/s) of the foot-placement reflex; see
    /// [`BipedConfig::placement_lead_gain`].
    pub placement_velocity_gain: f64,
    /// The forward speed (m/s) the foot-placement reflex steers to, Raibert's desired
    /// velocity: slower than this, the swing foot lands further back, so the body tips
    /// forward over it and speeds up; faster, further ahead. 0 (SIMBICON's law as
    /// published): the reflex brakes any motion, and a walker must out-push it. Needs
    /// `placement_velocity_gain` (docs/DECISIONS.md).
    pub placement_target_speed: f64,
    /// SIMBICON's torso control as a fixed reflex under the network: while a leg's foot
    /// touches the ground, `torso_pitch_gain * pitch + torso_rate_gain * pitch_rate`
    /// (rad; the torso's pitch in rad and its rate in rad/s, both positive leaning back)
    /// is added to that leg's hip target (clamped to the hip's range). A standing leg's
    /// hip is what turns the torso against the ground: a larger hip angle moves the leg
    /// forward of the torso, so with the foot held it tips a torso that leans back
    /// forwards again, and positive gains keep the torso upright whatever the network
    /// asks of that hip. Both 0: off. Part of the task, like the placement reflex
    /// (docs/DECISIONS.md).
    pub torso_pitch_gain: f64,
    /// The rate gain (rad per rad/s) of the torso reflex; see
    /// [`BipedConfig::torso_pitch_gain`].
    pub torso_rate_gain: f64,
    /// A mirrored controller: the network drives the legs by role, not by side, and the
    /// roles swap every half clock cycle, so whatever its right leg does in one half the
    /// left leg does in the next (an alternating gait by construction). In the first half
    /// of each cycle (the clock's angle, modulo `2 pi`, below `pi`) the network's right-leg
    /// inputs and outputs are the right leg's; in the second half they are the left leg's
    /// and its left-leg ones the right leg's ([`InputLayout::mirror`]); its clock inputs
    /// are `sin`, `cos` of twice the angle, so it sees the same half cycle twice per
    /// cycle. With `gait_clock_reset` a landing starts a half cycle: the leg that just
    /// landed is the network's right leg. Needs the gait clock (docs/DECISIONS.md).
    pub mirrored_legs: bool,
    /// `biped-stand` constants.
    pub stand: StandConfig,
    /// `biped-walk` constants (the reference's walking fitness).
    pub walk: WalkConfig,
    /// `biped-walk-distance` constants (our cleaner objective).
    pub walk_distance: WalkDistanceConfig,
    /// Seeded perturbations for robustness runs (off by default).
    pub perturbation: PerturbationConfig,
}

/// An output node's value read on [-1, 1], before the [`TargetMapping`]: an activation
/// with range (0, 1) (the sigmoids) is stretched to `2y - 1`, so zero input reads 0 and
/// both halves of every joint's range are reachable; a signed activation passes as it is
/// and is clipped by the mapping (the reference's `two_tanh` saturates at +-1 that way).
/// Read raw, a sigmoid could only ask for targets on one side of the standing pose: no
/// knee flexion at all, since the knees' range is `[-1.57, 0.2]`.
pub fn signed_output(value: f64, activation: Activation) -> f64 {
    if activation.range() == Some((0.0, 1.0)) { 2.0 * value - 1.0 } else { value }
}

/// How a network output, clipped to [-1, 1], becomes a joint's target angle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetMapping {
    /// `[-1, 0]` onto `[lower, 0]` and `[0, 1]` onto `[0, upper]`: an output of 0 holds the
    /// model's zero (standing) pose for every joint, whatever the range's asymmetry.
    #[default]
    ZeroCentred,
    /// `[-1, 1]` linearly onto `[lower, upper]` (SEED-SPEC §8's words): an output of 0 is
    /// the middle of the range, which for the knees (`[-1.57, 0.2]`) is a 39-degree crouch.
    Linear,
}

impl TargetMapping {
    /// The target angle of a joint with range `[lower, upper]` for an output `o`
    /// (NaN reads as 0; anything outside [-1, 1] is clipped).
    pub fn target(self, o: f64, lower: f64, upper: f64) -> f64 {
        let o = if o.is_nan() { 0.0 } else { o.clamp(-1.0, 1.0) };
        match self {
            TargetMapping::Linear => lower + (o + 1.0) / 2.0 * (upper - lower),
            // A range that excludes 0 has no standing pose inside it: fall back to linear.
            TargetMapping::ZeroCentred if lower > 0.0 || upper < 0.0 => TargetMapping::Linear.target(o, lower, upper),
            TargetMapping::ZeroCentred if o < 0.0 => -o * lower,
            TargetMapping::ZeroCentred => o * upper,
        }
    }

    /// The inverse of [`TargetMapping::target`] on `[lower, upper]`: how a joint angle is
    /// read as an input, so that an output wired to its joint's angle input with weight 1
    /// holds the joint where it is, and the standing pose reads as 0 under `ZeroCentred`.
    pub fn normalise(self, angle: f64, lower: f64, upper: f64) -> f64 {
        match self {
            TargetMapping::Linear => 2.0 * (angle - lower) / (upper - lower) - 1.0,
            TargetMapping::ZeroCentred if lower > 0.0 || upper < 0.0 => {
                TargetMapping::Linear.normalise(angle, lower, upper)
            }
            TargetMapping::ZeroCentred if angle < 0.0 => -angle / lower,
            TargetMapping::ZeroCentred => angle / upper,
        }
    }
}

/// The reference's standing fitness: `base - height_weight*sum|z - target_height|/(target_height N)
/// - pitch_weight*sum|pitch/pi|/N - velocity_weight*|sum v_forward|/N`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StandConfig {
    pub base: f64,
    pub target_height: f64,
    pub height_weight: f64,
    pub pitch_weight: f64,
    pub velocity_weight: f64,
    /// `N` is the episode's full length instead of the steps survived, and only survived
    /// steps earn `base`: an early fall no longer scores like a full stand.
    pub full_episode: bool,
}

/// The reference's walking fitness: `base + checkpoint_weight*C/N + distance_weight*D`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkConfig {
    pub base: f64,
    pub checkpoint_weight: f64,
    pub distance_weight: f64,
    /// Checkpoints each leg sweeps, evenly spaced in `[-sweep, sweep]` (leg angle, rad).
    pub checkpoints: usize,
    pub sweep: f64,
    /// Added to C per checkpoint passed.
    pub checkpoint_reward: f64,
    /// Taken from C per step in which both legs swing the same way.
    pub same_direction_penalty: f64,
    /// Taken from C per step once the right leg has not reversed for `switch_window` steps.
    pub idle_penalty: f64,
    /// Steps after a right-leg reversal during which progress counts into D.
    pub switch_window: u32,
    /// Taken from C per step with the torso tilted past 90 degrees.
    pub tilt_penalty: f64,
}

/// Our walking objective, without the reference's exploits:
/// `distance_upright + step_bonus*min(steps_r, steps_l) - pitch_penalty*mean|pitch| +
/// survival_weight*survived/total - fall_penalty*fell` (with `survival_speed` or
/// `survival_steps`, `survived` counts only the seconds spent moving forward at that
/// speed, with that many steps; `fell` is 1 for an episode that ends in a fall), where
/// `distance_upright` is the forward distance at the last step the robot was upright (so
/// diving forward earns nothing) and steps are foot touchdowns ahead of the other foot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkDistanceConfig {
    /// Upright means |pitch| below this (rad) and the torso above `upright_height`.
    pub upright_pitch: f64,
    pub upright_height: f64,
    /// Points per metre of (capped) upright distance.
    pub distance_weight: f64,
    pub step_bonus: f64,
    /// Steps beyond this many per leg earn no further bonus.
    pub max_bonus_steps: u32,
    pub pitch_penalty: f64,
    pub survival_weight: f64,
    /// Survival that must be earned by moving (m/s; 0: off, every second stood counts):
    /// only the whole seconds of the episode in which the torso went at least this far
    /// forward count as survived. Without it a robot that stands in a split earns the
    /// survival term by standing, and under pushes standing is safer than walking.
    pub survival_speed: f64,
    /// Survival that must be earned by stepping (0: off): only the whole seconds holding
    /// at least this many alternating steps (as the step bonus counts them) count as
    /// survived; with `survival_speed`, both must hold. Without it a split stance that
    /// shuffles forward earns the survival term that the speed gate pays.
    pub survival_steps: u32,
    /// Distance counted per alternating step (m; 0: no cap). Without it NEAT's first
    /// "walkers" hop or slide on both feet: the cap makes steps the only way forward.
    pub stride_cap: f64,
    /// Distance counted per second (m/s; 0: no cap): each whole second of the upright
    /// stretch adds at most this much forward progress (a last, partial second its share).
    /// Without it a faster walk that falls can outscore a slower one that does not (the
    /// walking runs traded falls for speed); with it a second lost at the start or to a
    /// fall cannot be made up by a sprint, and speed above the cap earns nothing.
    pub speed_cap: f64,
    /// Points taken from an episode that ends in a fall (0: off). The survival term
    /// prices a fall by the share of the episode left, so a fall late in a fast walk
    /// costs less than the extra speed earned: over 20 s, a walker half again as fast that
    /// falls at 15 s outscores a slower one that never falls. A fixed price makes every
    /// fall cost the same, whenever it comes.
    pub fall_penalty: f64,
}

/// Seeded perturbations and domain randomisation, all drawn from the episode seed and
/// all off by default (a default episode is the flat, nominal one).
///
/// Each kind draws from its own random stream derived from the episode seed, so turning
/// one on never changes what another draws.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbationConfig {
    /// Mean horizontal pushes on the torso per simulated second (0: none).
    pub push_rate_hz: f64,
    /// Largest push impulse (N s), drawn uniformly in `[-push_impulse, push_impulse]`.
    pub push_impulse: f64,
    /// Growth of the largest push over the episode (N s per simulated second): at time `t`
    /// pushes reach `push_impulse + push_growth * t`. With it, the time a controller
    /// survives measures the largest push it withstands (a graded training signal).
    pub push_growth: f64,
    /// Uneven ground: one continuous triangle mesh whose vertices, every `ground_segment`
    /// metres, have heights drawn uniformly in `[-ground_roughness, ground_roughness]`
    /// (m; 0: the flat ground), 3 m/s x max(episode, 40 s) ahead of the start and as far
    /// behind it. From 1 m behind the start to 0.5 m ahead it is flat.
    pub ground_roughness: f64,
    /// Distance between two vertices of the uneven ground (m).
    pub ground_segment: f64,
    /// `[lo, hi]`: the friction of every contact is scaled by one factor drawn per episode
    /// in this range (`[1, 1]`: off).
    pub friction_scale: [f64; 2],
    /// `[lo, hi]`: each link's mass is scaled by its own factor drawn in this range.
    pub mass_scale: [f64; 2],
    /// `[lo, hi]`: each joint's servo stiffness `kp` is scaled by its own factor drawn in
    /// this range (the damping `kd` is kept).
    pub kp_scale: [f64; 2],
    /// Start-pose perturbation (rad): each joint angle and the torso pitch start offset by
    /// `U(-start_pose, start_pose)`, the robot raised or lowered so that its lowest point
    /// is where the nominal pose's is (0: off).
    pub start_pose: f64,
    /// Sensor noise: Gaussian noise of this standard deviation added to each of the 15 body
    /// inputs and the pitch rate after their scaling, every control step (the foot contacts
    /// and the gait clock are exact; 0: off).
    pub sensor_noise: f64,
}

impl Default for BipedConfig {
    fn default() -> Self {
        BipedConfig {
            urdf: String::new(),
            urdf_text: String::new(),
            episode_seconds: 8.0,
            physics_hz: 120.0,
            solver_iterations: 1,
            solver_pgs_iterations: 2,
            control_every: 1,
            fall_height: 0.5,
            start_height: 1.1,
            kp: 1500.0,
            kd: 60.0,
            friction: 10.0,
            target_mapping: TargetMapping::default(),
            output_scale: 1.0,
            target_smoothing: 0.0,
            gait_clock_hz: 0.0,
            gait_clock_reset: false,
            gait_clock_span: 1.0,
            balance_inputs: false,
            placement_inputs: false,
            placement_lead_gain: 0.0,
            placement_velocity_gain: 0.0,
            placement_target_speed: 0.0,
            torso_pitch_gain: 0.0,
            torso_rate_gain: 0.0,
            mirrored_legs: false,
            stand: StandConfig::default(),
            walk: WalkConfig::default(),
            walk_distance: WalkDistanceConfig::default(),
            perturbation: PerturbationConfig::default(),
        }
    }
}

impl Default for StandConfig {
    fn default() -> Self {
        StandConfig {
            base: 50.0,
            target_height: 1.1,
            height_weight: 60.0,
            pitch_weight: 30.0,
            velocity_weight: 15.0,
            full_episode: false,
        }
    }
}

impl Default for WalkConfig {
    fn default() -> Self {
        WalkConfig {
            base: 50.0,
            checkpoint_weight: 45.0,
            distance_weight: 120.0,
            checkpoints: 20,
            sweep: 0.3,
            checkpoint_reward: 3.0,
            same_direction_penalty: 2.0,
            idle_penalty: 3.0,
            switch_window: 150,
            tilt_penalty: 5.0,
        }
    }
}

impl Default for WalkDistanceConfig {
    fn default() -> Self {
        WalkDistanceConfig {
            upright_pitch: 0.6,
            upright_height: 0.8,
            distance_weight: 1.0,
            step_bonus: 0.2,
            max_bonus_steps: 10,
            pitch_penalty: 1.0,
            survival_weight: 1.0,
            survival_speed: 0.0,
            survival_steps: 0,
            stride_cap: 0.5,
            speed_cap: 0.0,
            fall_penalty: 0.0,
        }
    }
}

impl Default for PerturbationConfig {
    fn default() -> Self {
        PerturbationConfig {
            push_rate_hz: 0.0,
            push_impulse: 20.0,
            push_growth: 0.0,
            ground_roughness: 0.0,
            ground_segment: 0.5,
            friction_scale: [1.0, 1.0],
            mass_scale: [1.0, 1.0],
            kp_scale: [1.0, 1.0],
            start_pose: 0.0,
            sensor_noise: 0.0,
        }
    }
}

impl PerturbationConfig {
    /// These perturbations at `strength` in [0, 1] (a curriculum's early generations):
    /// push impulses, their growth, the ground's roughness, the start-pose perturbation
    /// and the sensor noise times `strength`, each randomisation range pulled towards
    /// `[1, 1]` by it; push rate and ground segment kept, so at any strength the same
    /// pushes come at the same times, only weaker. Strength 1 gives `self` bit for bit.
    pub fn scaled(&self, strength: f64) -> PerturbationConfig {
        if strength == 1.0 {
            return self.clone();
        }
        let range = |[lo, hi]: [f64; 2]| [1.0 + strength * (lo - 1.0), 1.0 + strength * (hi - 1.0)];
        PerturbationConfig {
            push_rate_hz: self.push_rate_hz,
            push_impulse: strength * self.push_impulse,
            push_growth: strength * self.push_growth,
            ground_roughness: strength * self.ground_roughness,
            ground_segment: self.ground_segment,
            friction_scale: range(self.friction_scale),
            mass_scale: range(self.mass_scale),
            kp_scale: range(self.kp_scale),
            start_pose: strength * self.start_pose,
            sensor_noise: strength * self.sensor_noise,
        }
    }
}

/// A biped config problem, naming the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {problem}")]
pub struct BipedConfigError {
    pub key: String,
    pub problem: String,
}

impl BipedConfig {
    /// The controller inputs under this config.
    pub fn input_layout(&self) -> InputLayout {
        InputLayout { balance: self.balance_inputs, placement: self.placement_inputs, clock: self.gait_clock_hz > 0.0 }
    }

    /// Number of controller inputs under this config.
    pub fn inputs(&self) -> usize {
        self.input_layout().count()
    }

    /// Whether the controller sets the gait clock's rate (a seventh output).
    pub fn clock_rate_output(&self) -> bool {
        self.gait_clock_span > 1.0
    }

    /// Number of controller outputs under this config: 6 joint targets, and the clock's
    /// rate when [`BipedConfig::clock_rate_output`].
    pub fn outputs(&self) -> usize {
        6 + usize::from(self.clock_rate_output())
    }

    /// Physics steps in one episode.
    pub fn episode_steps(&self) -> u64 {
        (self.episode_seconds * self.physics_hz).round() as u64
    }

    /// Checks every range; `prefix` is the table's key (`task`).
    pub fn validate(&self, prefix: &str) -> Result<(), BipedConfigError> {
        let check = |ok: bool, key: &str, range: &str, value: String| {
            if ok {
                Ok(())
            } else {
                Err(BipedConfigError {
                    key: format!("{prefix}.{key}"),
                    problem: format!("must be {range}, got {value}"),
                })
            }
        };
        // Every number first: NaN or an infinity in any weight would make every fitness NaN
        // (refused one by one by the workers: a run of penalties, not an error).
        if let Some(key) = first_non_finite(&serde_json::to_value(self).expect("a config serialises"), "") {
            return Err(BipedConfigError { key: format!("{prefix}.{key}"), problem: "must be a finite number".into() });
        }
        check(
            self.urdf.len() <= 4096 && self.urdf_text.len() <= MAX_URDF_BYTES,
            "urdf",
            &format!("a path of at most 4096 bytes and a file of at most {MAX_URDF_BYTES} bytes"),
            format!("{} and {} bytes", self.urdf.len(), self.urdf_text.len()),
        )?;
        let e = self;
        check(
            e.episode_seconds > 0.0 && e.episode_seconds <= 600.0,
            "episode_seconds",
            "in (0, 600]",
            e.episode_seconds.to_string(),
        )?;
        check((30.0..=2000.0).contains(&e.physics_hz), "physics_hz", "in [30, 2000]", e.physics_hz.to_string())?;
        check(
            (1..=50).contains(&e.solver_iterations),
            "solver_iterations",
            "in [1, 50]",
            e.solver_iterations.to_string(),
        )?;
        check(
            (1..=50).contains(&e.solver_pgs_iterations),
            "solver_pgs_iterations",
            "in [1, 50]",
            e.solver_pgs_iterations.to_string(),
        )?;
        check((1..=100).contains(&e.control_every), "control_every", "in [1, 100]", e.control_every.to_string())?;
        check(e.output_scale > 0.0 && e.output_scale <= 1.0, "output_scale", "in (0, 1]", e.output_scale.to_string())?;
        for (gain, key) in
            [(e.placement_lead_gain, "placement_lead_gain"), (e.placement_velocity_gain, "placement_velocity_gain")]
        {
            check((-5.0..=5.0).contains(&gain), key, "in [-5, 5] rad per m (or m/s)", gain.to_string())?;
        }
        check(
            (-2.0..=2.0).contains(&e.placement_target_speed),
            "placement_target_speed",
            "in [-2, 2] m/s",
            e.placement_target_speed.to_string(),
        )?;
        check(
            e.placement_target_speed == 0.0 || e.placement_velocity_gain != 0.0,
            "placement_target_speed",
            "0 while placement_velocity_gain is 0: the speed acts through that gain",
            e.placement_target_speed.to_string(),
        )?;
        for (gain, key) in [(e.torso_pitch_gain, "torso_pitch_gain"), (e.torso_rate_gain, "torso_rate_gain")] {
            check((-5.0..=5.0).contains(&gain), key, "in [-5, 5] rad per rad (or rad/s)", gain.to_string())?;
        }
        check(
            (0.0..=10.0).contains(&e.target_smoothing),
            "target_smoothing",
            "in [0, 10] s",
            e.target_smoothing.to_string(),
        )?;
        check((0.0..3.0).contains(&e.fall_height), "fall_height", "in [0, 3)", e.fall_height.to_string())?;
        check(
            e.start_height > 0.5 && e.start_height <= 3.0,
            "start_height",
            "in (0.5, 3]",
            e.start_height.to_string(),
        )?;
        check(e.kp > 0.0 && e.kp <= 1.0e6, "kp", "in (0, 1e6]", e.kp.to_string())?;
        check((0.0..=1.0e5).contains(&e.kd), "kd", "in [0, 1e5]", e.kd.to_string())?;
        check(e.friction > 0.0 && e.friction <= 100.0, "friction", "in (0, 100]", e.friction.to_string())?;
        check((0.0..=20.0).contains(&e.gait_clock_hz), "gait_clock_hz", "in [0, 20]", e.gait_clock_hz.to_string())?;
        check(
            !e.gait_clock_reset || e.gait_clock_hz > 0.0,
            "gait_clock_reset",
            "false without a gait clock (gait_clock_hz = 0)",
            e.gait_clock_reset.to_string(),
        )?;
        check((1.0..=4.0).contains(&e.gait_clock_span), "gait_clock_span", "in [1, 4]", e.gait_clock_span.to_string())?;
        check(
            e.gait_clock_span == 1.0 || e.gait_clock_hz > 0.0,
            "gait_clock_span",
            "1 without a gait clock (gait_clock_hz = 0)",
            e.gait_clock_span.to_string(),
        )?;
        check(
            !e.mirrored_legs || e.gait_clock_hz > 0.0,
            "mirrored_legs",
            "false without a gait clock (gait_clock_hz = 0): the clock's halves swap the legs",
            e.mirrored_legs.to_string(),
        )?;
        check(e.stand.target_height > 0.0, "stand.target_height", "positive", e.stand.target_height.to_string())?;
        check(
            (2..=1000).contains(&e.walk.checkpoints),
            "walk.checkpoints",
            "in [2, 1000]",
            e.walk.checkpoints.to_string(),
        )?;
        check(e.walk.sweep > 0.0 && e.walk.sweep < 3.2, "walk.sweep", "in (0, 3.2)", e.walk.sweep.to_string())?;
        check(
            (0.0..=10.0).contains(&e.walk_distance.stride_cap),
            "walk_distance.stride_cap",
            "in [0, 10]",
            e.walk_distance.stride_cap.to_string(),
        )?;
        check(
            (0.0..=10.0).contains(&e.walk_distance.speed_cap),
            "walk_distance.speed_cap",
            "in [0, 10] m/s",
            e.walk_distance.speed_cap.to_string(),
        )?;
        check(
            (0.0..=1.0e3).contains(&e.walk_distance.fall_penalty),
            "walk_distance.fall_penalty",
            "in [0, 1000] points",
            e.walk_distance.fall_penalty.to_string(),
        )?;
        check(
            (0.0..=10.0).contains(&e.walk_distance.survival_speed),
            "walk_distance.survival_speed",
            "in [0, 10] m/s",
            e.walk_distance.survival_speed.to_string(),
        )?;
        check(
            e.walk_distance.survival_steps <= 20,
            "walk_distance.survival_steps",
            "in [0, 20] steps per second",
            e.walk_distance.survival_steps.to_string(),
        )?;
        check(e.walk.switch_window >= 1, "walk.switch_window", "at least 1", e.walk.switch_window.to_string())?;
        let p = &e.perturbation;
        check(
            (0.0..=100.0).contains(&p.push_rate_hz),
            "perturbation.push_rate_hz",
            "in [0, 100]",
            p.push_rate_hz.to_string(),
        )?;
        check(
            (0.0..=1.0e4).contains(&p.push_impulse),
            "perturbation.push_impulse",
            "in [0, 1e4]",
            p.push_impulse.to_string(),
        )?;
        check(
            (0.0..=1.0e3).contains(&p.push_growth),
            "perturbation.push_growth",
            "in [0, 1000]",
            p.push_growth.to_string(),
        )?;
        check(
            (0.0..=0.5).contains(&p.ground_roughness),
            "perturbation.ground_roughness",
            "in [0, 0.5]",
            p.ground_roughness.to_string(),
        )?;
        check(
            p.ground_segment >= 0.05 && p.ground_segment <= 100.0,
            "perturbation.ground_segment",
            "in [0.05, 100]",
            p.ground_segment.to_string(),
        )?;
        for (key, [lo, hi]) in
            [("friction_scale", p.friction_scale), ("mass_scale", p.mass_scale), ("kp_scale", p.kp_scale)]
        {
            check(
                lo > 0.0 && lo <= hi && hi <= 10.0,
                &format!("perturbation.{key}"),
                "a range [lo, hi] with 0 < lo <= hi <= 10",
                format!("[{lo}, {hi}]"),
            )?;
        }
        check(
            (0.0..=0.5).contains(&p.start_pose),
            "perturbation.start_pose",
            "in [0, 0.5] rad",
            p.start_pose.to_string(),
        )?;
        check(
            (0.0..=1.0).contains(&p.sensor_noise),
            "perturbation.sensor_noise",
            "in [0, 1]",
            p.sensor_noise.to_string(),
        )?;
        Ok(())
    }
}

/// The dotted path of the first non-finite number in a serialised config, if any:
/// serde_json writes NaN and the infinities as `null`, and a config has no other null.
fn first_non_finite(v: &serde_json::Value, path: &str) -> Option<String> {
    let join = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
    match v {
        serde_json::Value::Null => Some(path.to_string()),
        serde_json::Value::Object(o) => o.iter().find_map(|(k, v)| first_non_finite(v, &join(k))),
        serde_json::Value::Array(a) => {
            a.iter().enumerate().find_map(|(i, v)| first_non_finite(v, &format!("{path}[{i}]")))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_have_the_right_counts() {
        for layout in InputLayout::all() {
            assert_eq!(layout.names().len(), layout.count());
            assert_eq!(InputLayout::from_count(layout.count()), Some(layout));
        }
        let counts: std::collections::BTreeSet<usize> = InputLayout::all().map(|l| l.count()).collect();
        assert_eq!(counts.len(), 8, "every layout has its own count: {counts:?}");
        assert_eq!(InputLayout::from_count(16), None);
        let all = InputLayout { balance: true, placement: true, clock: true };
        assert_eq!((all.count(), all.placement_index(), all.clock_index()), (MAX_INPUTS, 18, 22));
        assert_eq!(all.names()[15], "torso pitch rate");
        assert_eq!(all.names()[18], "right swing: body vx");
        assert_eq!(all.names()[22], "clock sin");
        let both = InputLayout { balance: true, placement: false, clock: true };
        assert_eq!((both.count(), both.clock_index()), (20, 18));
        assert_eq!(InputLayout { clock: true, ..InputLayout::default() }.clock_index(), 15);
        assert_eq!(InputLayout { placement: true, clock: true, ..InputLayout::default() }.clock_index(), 19);
        assert_eq!((InputLayout::default().noisy_count(), all.noisy_count()), (15, 16));
        assert_eq!((output_names(false).len(), output_names(true)[6].as_str()), (6, "clock rate"));
        assert_eq!(InputLayout::default().names()[3], "hip_r angle");
    }

    #[test]
    fn scaled_perturbations_weaken_towards_none_and_stay_valid() {
        let full = PerturbationConfig {
            push_rate_hz: 0.5,
            push_impulse: 15.0,
            push_growth: 2.0,
            ground_roughness: 0.01,
            friction_scale: [0.5, 1.5],
            mass_scale: [0.8, 1.1],
            start_pose: 0.1,
            sensor_noise: 0.02,
            ..PerturbationConfig::default()
        };
        assert_eq!(full.scaled(1.0), full);
        let half = full.scaled(0.5);
        assert_eq!((half.push_rate_hz, half.ground_segment), (0.5, full.ground_segment));
        assert_eq!((half.push_impulse, half.push_growth, half.ground_roughness), (7.5, 1.0, 0.005));
        assert_eq!((half.friction_scale, half.mass_scale, half.kp_scale), ([0.75, 1.25], [0.9, 1.05], [1.0, 1.0]));
        assert_eq!((half.start_pose, half.sensor_noise), (0.05, 0.01));
        let none = full.scaled(0.0);
        assert_eq!((none.push_impulse, none.ground_roughness, none.friction_scale), (0.0, 0.0, [1.0, 1.0]));
        for strength in [0.0, 0.01, 0.5, 1.0] {
            let c = BipedConfig { perturbation: full.scaled(strength), ..BipedConfig::default() };
            c.validate("task").unwrap();
        }
    }

    #[test]
    fn defaults_validate_and_bad_values_are_named() {
        BipedConfig::default().validate("task").unwrap();
        let c = BipedConfig { physics_hz: 5.0, ..BipedConfig::default() };
        let e = c.validate("task").unwrap_err();
        assert_eq!(e.key, "task.physics_hz");
        assert!(e.problem.contains("[30, 2000]"));
        for bad in [0.0, 1.5, f64::NAN] {
            let e = BipedConfig { output_scale: bad, ..BipedConfig::default() }.validate("task").unwrap_err();
            assert_eq!(e.key, "task.output_scale");
            let expected = if bad.is_nan() { "finite" } else { "(0, 1]" };
            assert!(e.problem.contains(expected), "{}", e.problem);
        }
        for bad in [-0.01, 10.5, f64::INFINITY] {
            let e = BipedConfig { target_smoothing: bad, ..BipedConfig::default() }.validate("task").unwrap_err();
            assert_eq!(e.key, "task.target_smoothing");
        }
        BipedConfig { target_smoothing: 0.05, ..BipedConfig::default() }.validate("task").unwrap();
        let e = BipedConfig { placement_velocity_gain: 7.0, ..BipedConfig::default() }.validate("task").unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.problem.as_str()),
            ("task.placement_velocity_gain", "must be in [-5, 5] rad per m (or m/s), got 7")
        );
        let e = BipedConfig { mirrored_legs: true, ..BipedConfig::default() }.validate("task").unwrap_err();
        assert_eq!(e.key, "task.mirrored_legs");
        BipedConfig { mirrored_legs: true, gait_clock_hz: 1.5, ..BipedConfig::default() }.validate("task").unwrap();
        let e = BipedConfig { placement_lead_gain: -5.5, ..BipedConfig::default() }.validate("task").unwrap_err();
        assert_eq!(e.key, "task.placement_lead_gain");
        let e = BipedConfig { torso_rate_gain: f64::NAN, ..BipedConfig::default() }.validate("task").unwrap_err();
        assert_eq!(e.key, "task.torso_rate_gain");
        let e = BipedConfig { torso_pitch_gain: 6.0, ..BipedConfig::default() }.validate("task").unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.problem.as_str()),
            ("task.torso_pitch_gain", "must be in [-5, 5] rad per rad (or rad/s), got 6")
        );
        BipedConfig { placement_lead_gain: 0.5, placement_velocity_gain: -0.2, ..BipedConfig::default() }
            .validate("task")
            .unwrap();
        let e = BipedConfig { placement_lead_gain: 0.5, placement_target_speed: 0.4, ..BipedConfig::default() }
            .validate("task")
            .unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.problem.as_str()),
            (
                "task.placement_target_speed",
                "must be 0 while placement_velocity_gain is 0: the speed acts through that gain, got 0.4"
            )
        );
        let moving = BipedConfig { placement_velocity_gain: 0.2, ..BipedConfig::default() };
        let e = BipedConfig { placement_target_speed: 2.5, ..moving.clone() }.validate("task").unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.problem.as_str()),
            ("task.placement_target_speed", "must be in [-2, 2] m/s, got 2.5")
        );
        BipedConfig { placement_target_speed: 0.4, ..moving }.validate("task").unwrap();
        // Each walk_distance bound, refused with its key and range; a non-finite value
        // by the finiteness check that comes first.
        type Set = fn(&mut WalkDistanceConfig, f64);
        let bounds: [(&str, &str, Set, [f64; 3]); 2] = [
            ("speed_cap", "[0, 10] m/s", |c, v| c.speed_cap = v, [-0.1, 12.0, f64::NAN]),
            ("fall_penalty", "[0, 1000] points", |c, v| c.fall_penalty = v, [-1.0, 1.0e4, f64::INFINITY]),
        ];
        for (key, range, set, bads) in bounds {
            for bad in bads {
                let mut walk_distance = WalkDistanceConfig::default();
                set(&mut walk_distance, bad);
                let e = BipedConfig { walk_distance, ..BipedConfig::default() }.validate("task").unwrap_err();
                let problem = if bad.is_finite() {
                    format!("must be in {range}, got {bad}")
                } else {
                    "must be a finite number".into()
                };
                assert_eq!((e.key, e.problem), (format!("task.walk_distance.{key}"), problem));
            }
        }
    }

    #[test]
    fn sigmoid_outputs_reach_both_sides_of_the_standing_pose() {
        let (lo, hi) = (-1.57, 0.2);
        let sigmoid = Activation::SteepSigmoid;
        let knee = |x: f64| TargetMapping::ZeroCentred.target(signed_output(sigmoid.apply(x), sigmoid), lo, hi);
        assert_eq!(knee(0.0), 0.0);
        assert!(knee(-3.0) < -1.5, "a saturated low sigmoid bends the knee fully: {}", knee(-3.0));
        assert!((knee(3.0) - hi).abs() < 1e-3);
        // Signed activations are read as they are; the mapping clips them.
        assert_eq!(signed_output(1.7, Activation::TwoTanh), 1.7);
        assert_eq!(signed_output(-0.4, Activation::Tanh), -0.4);
        assert_eq!(TargetMapping::ZeroCentred.target(signed_output(-1.9, Activation::TwoTanh), lo, hi), lo);
    }

    #[test]
    fn zero_centred_mapping_holds_the_standing_pose_at_zero() {
        let (lo, hi) = (-1.57, 0.2);
        let z = TargetMapping::ZeroCentred;
        assert_eq!(z.target(0.0, lo, hi), 0.0);
        assert_eq!(z.target(f64::NAN, lo, hi), 0.0);
        assert_eq!(z.target(-1.0, lo, hi), lo);
        assert_eq!(z.target(1.0, lo, hi), hi);
        assert_eq!(z.target(5.0, lo, hi), hi);
        assert!((z.target(-0.5, lo, hi) - lo / 2.0).abs() < 1e-12);
        // Monotone, so a controller's sign conventions survive the change of mapping.
        let ts: Vec<f64> = (-10..=10).map(|k| z.target(k as f64 / 10.0, lo, hi)).collect();
        assert!(ts.windows(2).all(|w| w[0] < w[1]));
        let l = TargetMapping::Linear;
        assert!((l.target(0.0, lo, hi) - (lo + hi) / 2.0).abs() < 1e-12);
        assert_eq!(l.target(-1.0, lo, hi), lo);
        // A range without 0 falls back to linear.
        assert_eq!(z.target(0.0, 0.5, 1.5), 1.0);
        // Reading an angle inverts the mapping.
        for m in [z, l] {
            for k in -10..=10 {
                let o = k as f64 / 10.0;
                assert!((m.normalise(m.target(o, lo, hi), lo, hi) - o).abs() < 1e-12, "{m:?} {o}");
            }
        }
        assert_eq!(z.normalise(0.0, lo, hi), 0.0);
    }

    #[test]
    fn every_number_must_be_finite_and_ranges_ordered() {
        let mut c = BipedConfig::default();
        c.stand.pitch_weight = f64::INFINITY;
        assert_eq!(c.validate("task").unwrap_err().key, "task.stand.pitch_weight");
        let mut c = BipedConfig::default();
        c.walk.base = f64::NAN;
        let e = c.validate("task").unwrap_err();
        assert_eq!((e.key.as_str(), e.problem.as_str()), ("task.walk.base", "must be a finite number"));
        let mut c = BipedConfig::default();
        c.perturbation.mass_scale = [1.0, f64::NAN];
        assert_eq!(c.validate("task").unwrap_err().key, "task.perturbation.mass_scale[1]");
        let mut c = BipedConfig::default();
        c.perturbation.kp_scale = [1.2, 0.8];
        let e = c.validate("task").unwrap_err();
        assert!(e.key == "task.perturbation.kp_scale" && e.problem.contains("[1.2, 0.8]"), "{e}");
        let mut c = BipedConfig::default();
        c.perturbation.sensor_noise = -0.1;
        assert_eq!(c.validate("task").unwrap_err().key, "task.perturbation.sensor_noise");
        let mut c = BipedConfig::default();
        c.perturbation.start_pose = 0.6;
        assert_eq!(c.validate("task").unwrap_err().key, "task.perturbation.start_pose");
    }

    #[test]
    fn the_clock_adds_two_inputs() {
        assert_eq!(BipedConfig::default().inputs(), 15);
        let c = BipedConfig { gait_clock_hz: 1.2, ..BipedConfig::default() };
        assert_eq!(c.inputs(), 17);
        let bad = BipedConfig { gait_clock_hz: -1.0, ..BipedConfig::default() };
        assert_eq!(bad.validate("task").unwrap_err().key, "task.gait_clock_hz");
        let reset = BipedConfig { gait_clock_reset: true, ..c.clone() };
        assert!(reset.validate("task").is_ok());
        assert_eq!(reset.inputs(), 17, "resetting the clock adds no input");
        let blind = BipedConfig { gait_clock_reset: true, ..BipedConfig::default() };
        let err = blind.validate("task").unwrap_err();
        assert_eq!(err.key, "task.gait_clock_reset");
        assert!(err.problem.contains("gait_clock_hz"), "{}", err.problem);
        assert_eq!(c.outputs(), 6);
        let paced = BipedConfig { gait_clock_span: 1.5, ..c.clone() };
        assert!(paced.validate("task").is_ok());
        assert_eq!((paced.inputs(), paced.outputs()), (17, 7), "the controller's rate is an output, not an input");
        for span in [0.5, 4.5, f64::NAN] {
            let err = BipedConfig { gait_clock_span: span, ..c.clone() }.validate("task").unwrap_err();
            assert_eq!(err.key, "task.gait_clock_span", "{span}");
        }
        let err = BipedConfig { gait_clock_span: 1.5, ..BipedConfig::default() }.validate("task").unwrap_err();
        assert!(err.key == "task.gait_clock_span" && err.problem.contains("gait_clock_hz"), "{err}");
        let both = BipedConfig { balance_inputs: true, ..c };
        assert_eq!(both.inputs(), 20);
        assert_eq!(BipedConfig { balance_inputs: true, ..BipedConfig::default() }.inputs(), 18);
        let placed = BipedConfig { placement_inputs: true, ..both };
        assert_eq!(placed.inputs(), 24);
    }
}

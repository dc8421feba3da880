//! Double pole balancing, with (DPV) and without (DPNV) velocity inputs.
//!
//! Wieland's equations with the constants of Stanley's NEAT code (see
//! `NEAT-BENCHMARKS.md`): RK4 with tau = 0.01 s, two integration steps per network
//! activation, failure at |x| > 2.4 m or either pole past 36 degrees. The start angle of
//! the long pole is 0.07 rad (about 4 degrees), the harder of the two published set-ups.
//! The single output, read on [0, 1] (rescaled from the output activation's range), is
//! the force `(out - 0.5) * 20` N.

use neatwalk_shared::activation::Activation;
use neatwalk_shared::phenotype::Network;
use neatwalk_shared::task::{Evaluation, Task};

const GRAVITY: f64 = -9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE_1: f64 = 0.1;
const MASS_POLE_2: f64 = 0.01;
const LENGTH_1: f64 = 0.5; // half-length
const LENGTH_2: f64 = 0.05;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.01;
const MU_CART: f64 = 0.0005;
const MU_POLE: f64 = 0.000002;
const FAIL_ANGLE: f64 = 0.628329;
const TRACK_LIMIT: f64 = 2.4;

/// Steps a champion must balance to be a solution.
pub const SOLVE_STEPS: u64 = 100_000;
/// Steps of one DPNV fitness evaluation and of one generalisation start.
pub const DPNV_STEPS: u64 = 1_000;
/// Generalisation starts a DPNV solution must balance (out of 625).
pub const GENERALISATION_REQUIRED: u32 = 200;

/// The cart-pole state `[x, x_dot, theta1, theta1_dot, theta2, theta2_dot]`.
type State = [f64; 6];

fn derivatives(force: f64, s: &State) -> State {
    let (sin1, cos1) = (libm::sin(s[2]), libm::cos(s[2]));
    let (sin2, cos2) = (libm::sin(s[4]), libm::cos(s[4]));
    let ml1 = LENGTH_1 * MASS_POLE_1;
    let ml2 = LENGTH_2 * MASS_POLE_2;
    let temp1 = MU_POLE * s[3] / ml1;
    let temp2 = MU_POLE * s[5] / ml2;
    let fi1 = ml1 * s[3] * s[3] * sin1 + 0.75 * MASS_POLE_1 * cos1 * (temp1 + GRAVITY * sin1);
    let fi2 = ml2 * s[5] * s[5] * sin2 + 0.75 * MASS_POLE_2 * cos2 * (temp2 + GRAVITY * sin2);
    let mi1 = MASS_POLE_1 * (1.0 - 0.75 * cos1 * cos1);
    let mi2 = MASS_POLE_2 * (1.0 - 0.75 * cos2 * cos2);
    let friction = MU_CART * s[1].signum() * f64::from(u8::from(s[1] != 0.0));
    let x_acc = (force - friction + fi1 + fi2) / (mi1 + mi2 + MASS_CART);
    let t1_acc = -0.75 * (x_acc * cos1 + GRAVITY * sin1 + temp1) / LENGTH_1;
    let t2_acc = -0.75 * (x_acc * cos2 + GRAVITY * sin2 + temp2) / LENGTH_2;
    [s[1], x_acc, s[3], t1_acc, s[5], t2_acc]
}

fn rk4(force: f64, s: &State) -> State {
    let add = |a: &State, k: &State, h: f64| -> State { std::array::from_fn(|i| a[i] + h * k[i]) };
    let k1 = derivatives(force, s);
    let k2 = derivatives(force, &add(s, &k1, TAU / 2.0));
    let k3 = derivatives(force, &add(s, &k2, TAU / 2.0));
    let k4 = derivatives(force, &add(s, &k3, TAU));
    std::array::from_fn(|i| s[i] + TAU / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

fn failed(s: &State) -> bool {
    s[0].abs() > TRACK_LIMIT || s[2].abs() > FAIL_ANGLE || s[4].abs() > FAIL_ANGLE || s.iter().any(|v| !v.is_finite())
}

/// One simulated cart with its two poles.
#[derive(Debug, Clone)]
pub struct CartPoles {
    pub state: [f64; 6],
}

impl CartPoles {
    /// The standard start: long pole at 0.07 rad, everything else at rest.
    pub fn standard() -> CartPoles {
        CartPoles { state: [0.0, 0.0, 0.07, 0.0, 0.0, 0.0] }
    }

    /// Applies the network's output for one control step (two RK4 steps).
    /// Returns false once the system has failed.
    pub fn step(&mut self, output: f64) -> bool {
        let action = if output.is_finite() { output.clamp(0.0, 1.0) } else { 0.5 };
        let force = (action - 0.5) * FORCE_MAG * 2.0;
        for _ in 0..2 {
            self.state = rk4(force, &self.state);
        }
        !failed(&self.state)
    }

    fn observe(&self, velocities: bool, out: &mut [f64]) {
        let s = &self.state;
        if velocities {
            out.copy_from_slice(&[s[0] / 4.8, s[1] / 2.0, s[2] / 0.52, s[3] / 2.0, s[4] / 0.52, s[5] / 2.0, 0.5]);
        } else {
            out.copy_from_slice(&[s[0] / 4.8, s[2] / 0.52, s[4] / 0.52, 0.5]);
        }
    }
}

/// The double pole task.
#[derive(Debug, Clone)]
pub struct DoublePole {
    /// Whether the network sees the velocities (DPV) or not (DPNV).
    pub velocities: bool,
    /// The output node's activation, whose range is mapped onto [0, 1].
    pub output_activation: Activation,
}

impl DoublePole {
    /// Runs one episode for at most `max_steps`; returns the steps balanced and the
    /// DPNV stability denominator over the last 100 steps.
    fn run(&self, network: &mut Network, mut poles: CartPoles, max_steps: u64) -> (u64, f64) {
        let mut input = [0.0; 7];
        let input = &mut input[..network.num_inputs()];
        let mut out = [0.0];
        let mut recent = [0.0f64; 100];
        let mut steps = 0;
        network.reset();
        while steps < max_steps {
            poles.observe(self.velocities, input);
            network.activate(input, &mut out);
            if !poles.step(self.output_activation.to_unit(out[0])) {
                break;
            }
            let s = &poles.state;
            recent[(steps % 100) as usize] = s[0].abs() + s[1].abs() + s[2].abs() + s[3].abs();
            steps += 1;
        }
        (steps, recent.iter().sum())
    }

    /// How many of the 625 generalisation starts the network balances for 1,000 steps.
    pub fn generalisation(&self, network: &mut Network) -> u32 {
        const V: [f64; 5] = [0.05, 0.25, 0.5, 0.75, 0.95];
        let mut balanced = 0;
        for a in V {
            for b in V {
                for c in V {
                    for d in V {
                        let start = CartPoles {
                            state: [
                                4.32 * a - 2.16,
                                2.70 * b - 1.35,
                                0.125_663_04 * c - 0.062_831_52,
                                0.300_195_04 * d - 0.150_097_52,
                                0.0,
                                0.0,
                            ],
                        };
                        if self.run(network, start, DPNV_STEPS).0 == DPNV_STEPS {
                            balanced += 1;
                        }
                    }
                }
            }
        }
        balanced
    }
}

impl Task for DoublePole {
    fn name(&self) -> &str {
        if self.velocities { "dpv" } else { "dpnv" }
    }

    fn input_names(&self) -> Vec<String> {
        let names: &[&str] = if self.velocities {
            &["cart x", "cart v", "pole1 angle", "pole1 omega", "pole2 angle", "pole2 omega", "bias"]
        } else {
            &["cart x", "pole1 angle", "pole2 angle", "bias"]
        };
        names.iter().map(|s| s.to_string()).collect()
    }

    fn output_names(&self) -> Vec<String> {
        vec!["force".into()]
    }

    fn evaluate(&self, network: &mut Network, _seed: u64) -> Evaluation {
        if self.velocities {
            let (steps, _) = self.run(network, CartPoles::standard(), SOLVE_STEPS);
            Evaluation::new(steps as f64, steps == SOLVE_STEPS).with("steps", steps as f64)
        } else {
            let (steps, wobble) = self.run(network, CartPoles::standard(), DPNV_STEPS);
            let f1 = 0.1 * steps as f64 / DPNV_STEPS as f64;
            let f2 = if steps >= 100 && wobble > 0.0 { 0.75 / wobble } else { 0.0 };
            // solved is decided by verify_solution (100,000 steps + generalisation).
            Evaluation::new(f1 + 0.9 * f2, steps == DPNV_STEPS).with("steps", steps as f64)
        }
    }

    fn verify_solution(&self, network: &mut Network, evaluation: &Evaluation) -> Evaluation {
        if self.velocities || !evaluation.solved {
            return evaluation.clone();
        }
        let (long_steps, _) = self.run(network, CartPoles::standard(), SOLVE_STEPS);
        let mut e = evaluation.clone().with("long_steps", long_steps as f64);
        e.solved = false;
        if long_steps == SOLVE_STEPS {
            let g = self.generalisation(network);
            e.solved = g >= GENERALISATION_REQUIRED;
            e = e.with("generalisation", f64::from(g));
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use neatwalk_shared::genome::Genome;

    const DPV: DoublePole = DoublePole { velocities: true, output_activation: Activation::SteepSigmoid };
    const DPNV: DoublePole = DoublePole { velocities: false, output_activation: Activation::SteepSigmoid };

    #[test]
    fn doing_nothing_fails_quickly() {
        // Constant output 0.5: no force, the long pole falls from 4 degrees.
        let mut net = Network::compile(&Genome::empty(7, 1, Activation::Identity)).unwrap();
        let mut net_out = Network::compile(&Genome::empty(7, 1, Activation::SteepSigmoid)).unwrap();
        let e = DPV.evaluate(&mut net_out, 0);
        assert!(e.fitness > 10.0 && e.fitness < 500.0, "{}", e.fitness);
        assert!(!e.solved);
        let e0 = DPV.evaluate(&mut net, 0);
        assert!(e0.fitness < 500.0);
    }

    #[test]
    fn mirrored_starts_give_mirrored_falls() {
        // Without force, mirroring the start mirrors the trajectory (a check on the signs
        // of the equations), and gravity makes the pole fall further.
        let mut a = CartPoles { state: [0.0, 0.0, 0.05, 0.0, 0.0, 0.0] };
        let mut b = CartPoles { state: [0.0, 0.0, -0.05, 0.0, 0.0, 0.0] };
        for _ in 0..20 {
            a.step(0.5);
            b.step(0.5);
        }
        assert!((a.state[2] + b.state[2]).abs() < 1e-9);
        assert!(a.state[2] > 0.05, "gravity makes the pole fall further");
    }

    #[test]
    fn dpnv_fitness_rewards_survival() {
        let mut net = Network::compile(&Genome::empty(4, 1, Activation::SteepSigmoid)).unwrap();
        let e = DPNV.evaluate(&mut net, 0);
        assert!(e.fitness > 0.0 && e.fitness < 0.1);
    }
}

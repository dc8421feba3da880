//! XOR, the first benchmark of the 2002 NEAT paper.
//!
//! Inputs `(a, b, bias = 1)`, one output read on [0, 1] (rescaled from the output
//! activation's range, so the reference's `2*tanh` is judged like a sigmoid); fitness
//! `(4 - sum |out - target|)^2`, 16 at best; solved when every output is on the right
//! side of 0.5.

use neatwalk_shared::activation::Activation;
use neatwalk_shared::phenotype::Network;
use neatwalk_shared::task::{Evaluation, Task};

/// The XOR task.
#[derive(Debug, Clone)]
pub struct Xor {
    /// The output node's activation, whose range is mapped onto [0, 1].
    pub output_activation: Activation,
}

/// The four cases, input by input (`INPUTS[i][c]`: input `i` of case `c`), as
/// [`Network::activate_static_cases`] takes them.
const INPUTS: [[f64; 4]; 3] = [[0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 1.0], [1.0; 4]];
const TARGETS: [f64; 4] = [0.0, 1.0, 1.0, 0.0];

impl Task for Xor {
    fn name(&self) -> &str {
        "xor"
    }

    fn input_names(&self) -> Vec<String> {
        vec!["a".into(), "b".into(), "bias".into()]
    }

    fn output_names(&self) -> Vec<String> {
        vec!["a xor b".into()]
    }

    fn evaluate(&self, network: &mut Network, _seed: u64) -> Evaluation {
        let mut error = 0.0;
        let mut solved = true;
        let mut out = [[0.0; 4]];
        network.activate_static_cases(&INPUTS, &mut out);
        for (&answer, target) in out[0].iter().zip(TARGETS) {
            // A NaN is the worst answer, never a NaN fitness.
            let o = if answer.is_finite() { self.output_activation.to_unit(answer) } else { 1.0 - target };
            error += (o - target).abs();
            solved &= (o > 0.5) == (target > 0.5);
        }
        Evaluation::new((4.0 - error).powi(2), solved).with("error", error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use neatwalk_shared::genome::{ConnectionGene, Genome, NodeGene, NodeId, NodeKind};

    const XOR: Xor = Xor { output_activation: Activation::SteepSigmoid };

    fn conn(innovation: u64, a: u32, b: u32, weight: f64) -> ConnectionGene {
        ConnectionGene { innovation, input: NodeId(a), output: NodeId(b), weight, enabled: true }
    }

    #[test]
    fn a_hand_built_solution_is_solved() {
        // out = step(h1 - h2 - 0.5) with h1 = OR, h2 = AND, using steep sigmoids.
        let mut g = Genome::empty(3, 1, Activation::SteepSigmoid);
        for id in [4, 5] {
            g.insert_node(NodeGene {
                id: NodeId(id),
                kind: NodeKind::Hidden,
                bias: 0.0,
                activation: Activation::SteepSigmoid,
            });
        }
        g.insert_connection(conn(0, 0, 4, 10.0));
        g.insert_connection(conn(1, 1, 4, 10.0));
        g.insert_connection(conn(2, 2, 4, -5.0));
        g.insert_connection(conn(3, 0, 5, 10.0));
        g.insert_connection(conn(4, 1, 5, 10.0));
        g.insert_connection(conn(5, 2, 5, -15.0));
        g.insert_connection(conn(6, 4, 3, 10.0));
        g.insert_connection(conn(7, 5, 3, -20.0));
        g.insert_connection(conn(8, 2, 3, -5.0));
        let mut net = Network::compile(&g).unwrap();
        let e = XOR.evaluate(&mut net, 0);
        assert!(e.solved);
        assert!(e.fitness > 15.9, "{}", e.fitness);
    }

    #[test]
    fn a_constant_network_is_not() {
        let mut net = Network::compile(&Genome::empty(3, 1, Activation::SteepSigmoid)).unwrap();
        let e = XOR.evaluate(&mut net, 0);
        assert!(!e.solved);
        assert_eq!(e.fitness, 4.0, "output 0.5 everywhere: error 2, fitness (4-2)^2");
        // 2*tanh(0) = 0 is the middle of (-2, 2): read as 0.5 too.
        let mut net = Network::compile(&Genome::empty(3, 1, Activation::TwoTanh)).unwrap();
        let e = Xor { output_activation: Activation::TwoTanh }.evaluate(&mut net, 0);
        assert_eq!(e.fitness, 4.0);
    }
}

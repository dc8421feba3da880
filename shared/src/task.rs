//! The task trait: what every evaluator (XOR, double pole, the biped) implements.
//!
//! A task knows its inputs and outputs, and turns a compiled network plus a seed into a
//! fitness and named metrics. It never sees a genome, a population or a wire: the
//! coordinator's threads, a local benchmark and a remote worker all drive it the same way.

use crate::phenotype::Network;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The outcome of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The score NEAT selects on. Always finite.
    pub fitness: f64,
    /// Whether this network meets the task's success criterion.
    pub solved: bool,
    /// Named task metrics (distance walked, steps balanced, ...), in name order.
    pub metrics: BTreeMap<String, f64>,
}

impl Evaluation {
    /// An evaluation with no metric.
    pub fn new(fitness: f64, solved: bool) -> Evaluation {
        Evaluation { fitness, solved, metrics: BTreeMap::new() }
    }

    /// Adds a metric (builder style).
    pub fn with(mut self, name: &str, value: f64) -> Evaluation {
        self.metrics.insert(name.to_string(), value);
        self
    }
}

/// Something a network can be evaluated on.
pub trait Task: Send + Sync {
    /// The task's registered name (`xor`, `dpv`, `biped-walk`...).
    fn name(&self) -> &str;

    /// One name per network input, in order (for drawings and exports).
    fn input_names(&self) -> Vec<String>;

    /// One name per network output, in order.
    fn output_names(&self) -> Vec<String>;

    /// Evaluates a network. Everything random in the episode comes from `seed`; a
    /// recurrent network is reset at the start of every episode (see `phenotype`), so an
    /// evaluation never depends on what the network saw before.
    fn evaluate(&self, network: &mut Network, seed: u64) -> Evaluation;

    /// A stricter check run on a generation's champion when it claims to be solved
    /// (the double pole without velocities tests generalisation here). The default
    /// trusts the evaluation.
    fn verify_solution(&self, _network: &mut Network, evaluation: &Evaluation) -> Evaluation {
        evaluation.clone()
    }
}

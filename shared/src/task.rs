//! The task trait: what every evaluator (XOR, double pole, the biped) implements.
//!
//! A task knows its inputs and outputs, and turns a compiled network plus a seed into a
//! fitness and named metrics. It never sees a genome, a population or a wire: the
//! coordinator's threads, a local benchmark and a remote worker all drive it the same way.

use crate::phenotype::Network;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Every task this build knows, named as experiment files and task specs name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TaskKind {
    Xor,
    /// Double pole balancing with velocities.
    Dpv,
    /// Double pole balancing without velocities.
    Dpnv,
    BipedStand,
    BipedWalk,
    BipedWalkDistance,
}

impl TaskKind {
    pub const ALL: [TaskKind; 6] = [
        TaskKind::Xor,
        TaskKind::Dpv,
        TaskKind::Dpnv,
        TaskKind::BipedStand,
        TaskKind::BipedWalk,
        TaskKind::BipedWalkDistance,
    ];

    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Xor => "xor",
            TaskKind::Dpv => "dpv",
            TaskKind::Dpnv => "dpnv",
            TaskKind::BipedStand => "biped-stand",
            TaskKind::BipedWalk => "biped-walk",
            TaskKind::BipedWalkDistance => "biped-walk-distance",
        }
    }

    /// The task of a name; `None` for a name this build does not know.
    pub fn parse(name: &str) -> Option<TaskKind> {
        TaskKind::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Whether the task simulates the biped (and takes `[task]` settings).
    pub fn is_biped(self) -> bool {
        matches!(self, TaskKind::BipedStand | TaskKind::BipedWalk | TaskKind::BipedWalkDistance)
    }

    /// Every name, for error messages: `xor, dpv, ...`.
    pub fn known() -> String {
        TaskKind::ALL.map(TaskKind::name).join(", ")
    }
}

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

#[cfg(test)]
mod tests {
    use super::TaskKind;

    #[test]
    fn every_task_parses_back_from_its_name() {
        for t in TaskKind::ALL {
            assert_eq!(TaskKind::parse(t.name()), Some(t));
            assert_eq!(t.is_biped(), t.name().starts_with("biped-"), "{t:?}");
        }
        assert_eq!(TaskKind::parse("juggle"), None);
        assert_eq!(TaskKind::known(), "xor, dpv, dpnv, biped-stand, biped-walk, biped-walk-distance");
    }
}

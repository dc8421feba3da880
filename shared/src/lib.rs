//! What the coordinator and the workers agree on.
//!
//! Everything here but [`logging`] is pure, synchronous and deterministic: no I/O, no
//! threads, no physics. Both sides of the wire depend on this crate; it depends on neither.
//!
//! | module | concept |
//! |---|---|
//! | [`activation`] | node activation functions (`2*tanh`, steepened sigmoid, ...) |
//! | [`genome`] | node and connection genes, the network kind, structural invariants (no dangling ids; acyclic unless recurrent) |
//! | [`innovation`] | the per-experiment registry giving one innovation number / node id per structural change |
//! | [`phenotype`] | a genome compiled once into a flat, allocation-free evaluator (feed-forward or recurrent), or recompiled into one network's buffers genome after genome |
//! | [`seed`] | portable seed derivation: (experiment seed, generation, genome id) -> episode seed |
//! | [`task`] | the task trait every evaluator implements, and its result type |
//! | [`biped`] | the biped's controller interface (15 inputs, 17 with the gait clock; 6 outputs) and task config |
//! | [`logging`] | the `tracing` set-up every binary shares (the one piece of process set-up here) |

pub mod activation;
pub mod biped;
pub mod genome;
pub mod innovation;
pub mod logging;
pub mod phenotype;
pub mod seed;
pub mod task;

pub use activation::Activation;
pub use genome::{ConnectionGene, Genome, GenomeError, NetworkKind, NodeGene, NodeId, NodeKind};
pub use innovation::InnovationRegistry;
pub use phenotype::Network;
pub use task::{Evaluation, Task, TaskKind};

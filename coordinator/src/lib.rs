//! The coordinator: it owns the population.
//!
//! | module | concept |
//! |---|---|
//! | [`neat`] | the pure, synchronous NEAT engine (config, mutation, crossover, speciation, reproduction, ask/tell) |
//! | [`local`] | evaluating a generation on local threads (benchmarks, tests) |
//! | [`bench`] | the `neat-bench` runs and their summary |

pub mod bench;
pub mod local;
pub mod neat;

//! The coordinator: it owns the population.
//!
//! | module | concept |
//! |---|---|
//! | [`neat`] | the pure, synchronous NEAT engine (config, mutation, crossover, speciation, reproduction, ask/tell) |

pub mod neat;

//! The NEAT engine: pure and synchronous (no I/O, no threads, no physics).
//!
//! One file per NEAT concept, as in neat-python:
//!
//! | module | concept |
//! |---|---|
//! | [`config`] | every parameter, the `reference` and `canonical` presets, strict parsing |
//! | [`mutation`] | the reference's five operators and canonical NEAT's |
//! | [`crossover`] | dominant/recessive crossover, acyclic by construction |
//! | [`distance`] | the compatibility distance, one merge walk, and a byte-code bound that refuses far pairs first |
//! | [`species`] | species and speciation (all-members or representative rule) |
//! | [`stagnation`] | which species may still reproduce |
//! | [`reproduction`] | the reference's population management and canonical NEAT's |
//! | [`population`] | the run state and its ask/tell interface |

pub mod config;
pub mod crossover;
pub mod distance;
pub mod mutation;
pub mod population;
pub mod reproduction;
pub mod species;
pub mod stagnation;

pub use config::{ConfigError, NeatConfig, Preset};
pub use population::{EngineError, GenerationStats, Member, Population, TellError};

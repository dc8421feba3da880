//! The coordinator: it owns the population.
//!
//! | module | concept |
//! |---|---|
//! | [`experiment`] | the experiment file: task, seed, budget, NEAT config, seed population, strict parsing |
//! | [`sweep`] | a sweep file: a grid of values and seeds, expanded into experiment files |
//! | [`neat`] | the pure, synchronous NEAT engine (config, mutation, crossover, speciation, reproduction, ask/tell) |
//! | [`local`] | evaluating a generation on local threads (benchmarks, tests) |
//! | [`auth`] | client and worker bearer tokens |
//! | [`service`] | the coordinator's state machine (leases, dispatch, resume) and its gRPC services |
//! | [`export`] | an evolved network as a dependency-free C99 or Rust function |
//! | [`plot`] | hand-written SVG charts that carry their data, PNG line charts, network drawings |
//! | [`results`] | the results folder written from the store |
//! | [`cli`] | the client commands and the embedded default (`coordinator run`) |
//! | [`serve`] | the gRPC server: services, health, reflection, tokens, TLS |
//! | [`store`] | the SQLite store: experiments, results, generations, engine states |
//! | [`bench`] | the `neat-bench` runs and their summary |
//! | [`service_bench`] | the `service-bench` measurements (dispatch, scaling, idle connections) |

pub mod auth;
pub mod bench;
pub mod cli;
pub mod experiment;
pub mod export;
pub mod local;
pub mod neat;
pub mod plot;
pub mod results;
pub mod serve;
pub mod service;
pub mod service_bench;
pub mod store;
pub mod sweep;

//! The coordinator: it owns the population. Below it, each a crate of its own:
//! `neatwalk-neat` (`coordinator/neat`), the NEAT engine, pure and synchronous;
//! `neatwalk-eval` (`worker/eval`), evaluation without a process, for the results
//! folder's validation and generalisation episodes and the benches; `neatwalk-render`
//! (`shared/render`), every chart, drawing and replay of the report. It links the worker
//! process (`neatwalk-worker`) only for the embedded mode: local workers over loopback.
//!
//! | module | concept |
//! |---|---|
//! | [`experiment`] | the experiment file: task, seed, budget, NEAT config, seed population, strict parsing |
//! | [`sweep`] | a sweep file: a grid of values and seeds, expanded into experiment files |
//! | [`episodes`] | several episodes per genome: aggregation and summaries |
//! | [`generalisation`] | the generalisation test: a controller on held-out episodes, and their summary |
//! | [`records`] | the records a run leaves (generation stats, best genomes), one serde type each |
//! | [`local`] | evaluating a generation on local threads (benchmarks, tests) |
//! | [`auth`] | client and worker bearer tokens |
//! | [`core`] | the coordinator's state machine (runs, jobs, leases, workers, the bench): events in, effects out, no I/O |
//! | [`rpc`] | the gRPC services around the core, its effect executor, the start-up loader |
//! | [`export`] | an evolved network as a dependency-free C99 or Rust function |
//! | [`results`] | the results folder written from the store |
//! | [`client`] | the gRPC client the client commands use: submit, watch with progress, status, best |
//! | [`embedded`] | the embedded mode (`run`, `sweep`, `evaluate`): a loopback coordinator and local workers |
//! | [`server`] | the gRPC server: services, health, reflection, tokens, TLS |
//! | [`metrics`] | Prometheus metrics on a listener of their own |
//! | [`store`] | the SQLite store and its writer thread: experiments, results, generations, engine states, the bench |
//! | [`bench`](mod@bench) | the `neat-bench` runs and their summary |
//! | [`service_bench`] | the `service-bench` measurements (dispatch, scaling, idle connections) |

pub mod auth;
pub mod bench;
pub mod client;
pub mod core;
pub mod embedded;
pub mod episodes;
pub mod experiment;
pub mod export;
pub mod generalisation;
pub mod local;
pub mod metrics;
pub mod records;
pub mod results;
pub mod rpc;
pub mod server;
pub mod service_bench;
pub mod store;
pub mod sweep;

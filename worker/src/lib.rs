//! The worker process: a stateless evaluator on the wire. It connects to a coordinator,
//! takes leases of genomes, evaluates them with `neatwalk-eval` and streams fitnesses
//! back. The evaluation itself lives in `neatwalk-eval` (`worker/eval`), the drawing of
//! replays in `neatwalk-render`: this crate is only the process around them.
//!
//! | module | concept |
//! |---|---|
//! | [`client`] | the worker process: stream, batches, reconnection, drain |

pub mod client;

//! The worker: a stateless evaluator.
//!
//! | module | concept |
//! |---|---|
//! | [`robot`] | the robot model, read from a URDF |
//! | [`sim`] | `BipedSim`: the robot in rapier3d, in the sagittal plane |
//! | [`controller`] | the inputs (15, or 17 with the gait clock) and 6 outputs, and simple controllers |
//! | [`conditions`] | what one episode draws from its seed: the ground (a continuous height field), friction, masses, servo strengths, start pose, sensor noise |
//! | [`episode`] | running an episode with perturbations, and its per-step record |
//! | [`fitness`] | the stand, walk and walk-distance fitnesses and the episode metrics |
//! | [`task`] | the biped tasks behind the shared `Task` trait |
//! | [`registry`] | every task a worker serves, built from a name and a config |
//! | [`replay`] | an episode drawn as an animated GIF |
//! | [`raster`] | the pixel buffer and 3x5 font that GIFs and PNG charts draw with |
//! | [`client`] | the worker process: stream, batches, reconnection, drain |
//! | [`bench`] | the `sim-bench` measurements |
//! | [`logging`] | the tracing set-up every binary shares |

pub mod bench;
pub mod client;
pub mod conditions;
pub mod controller;
pub mod episode;
pub mod fitness;
pub mod logging;
pub mod raster;
pub mod registry;
pub mod replay;
pub mod robot;
pub mod sim;
pub mod task;

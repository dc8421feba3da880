//! Evaluation without a process: everything a worker does to a genome between receiving
//! it and returning its fitness, as a plain library (no tokio, no tonic, no drawing). The
//! worker process, the coordinator's embedded and local evaluations, the benches and the
//! tests all evaluate through it, so there is one evaluator.
//!
//! | module | concept |
//! |---|---|
//! | [`robot`] | the robot model, read from a URDF |
//! | [`sim`] | `BipedSim`: the robot in rapier3d, in the sagittal plane |
//! | [`controller`] | the inputs (15 to 24: body, balance, foot placement, clock) and 6 outputs, the gait clock, the layers between a controller and the servos (the foot-placement reflex, target smoothing), and simple controllers |
//! | [`conditions`] | what one episode draws from its seed: the ground (one continuous triangle mesh), friction, masses, servo strengths, start pose, sensor noise |
//! | [`episode`] | running an episode with perturbations, and its per-step record |
//! | [`fitness`] | the stand, walk and walk-distance fitnesses and the episode metrics |
//! | [`task`] | the biped tasks behind the shared `Task` trait |
//! | [`xor`], [`double_pole`] | the NEAT validation tasks of the 2002 paper |
//! | [`parallel`] | evaluations on local threads, results in item order, with a state per thread (a network's buffers) where wanted |
//! | [`registry`] | every task there is, built from a name and a config; the determinism domain |
//! | [`bench`](mod@bench) | the `sim-bench` measurements, and the sized genomes other benches reuse |

pub mod bench;
pub mod conditions;
pub mod controller;
pub mod double_pole;
pub mod episode;
pub mod fitness;
pub mod parallel;
pub mod registry;
pub mod robot;
pub mod sim;
pub mod task;
pub mod xor;

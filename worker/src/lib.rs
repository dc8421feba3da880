//! The worker: a stateless evaluator.
//!
//! | module | concept |
//! |---|---|
//! | [`robot`] | the robot model, read from a URDF |
//! | [`sim`] | `BipedSim`: the robot in rapier3d, in the sagittal plane |

pub mod bench;
pub mod controller;
pub mod episode;
pub mod fitness;
pub mod replay;
pub mod robot;
pub mod sim;
pub mod task;

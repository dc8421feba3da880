//! The worker: a stateless evaluator.

//! A closed generation on its way through the engine, away from the core.
//!
//! Closing a generation costs O(population) for its statistics and stored state and
//! O(population x species) for reproduction: at 100,000 genomes, seconds. The core does
//! none of it: it hands the generation out as an [`Advance`] (an effect), the shell runs
//! [`Advance::run`] on a blocking thread outside the core's lock (the core's tests call it
//! in line), and the outcome comes back as an event ([`super::Core::advanced`]). Workers,
//! clients and other runs are served meanwhile; the run itself has no open job.

use super::JobKey;
use crate::records::{BestRecord, GenerationRecord};
use neatwalk_neat::{Member, Population};
use neatwalk_shared::Evaluation;
use std::collections::BTreeMap;

/// A generation whose every genome has its fitness, with what its records need.
#[derive(Debug, Clone, PartialEq)]
pub struct Advance {
    pub experiment: String,
    pub(super) task: String,
    pub(super) population: Population,
    /// Each genome's aggregated evaluation.
    pub(super) evaluations: BTreeMap<u64, Evaluation>,
    /// Each job's evaluation (the best genome's episodes are stored with it).
    pub(super) accepted: BTreeMap<JobKey, Evaluation>,
    pub(super) episodes: u32,
    pub(super) wall_seconds: f64,
}

/// What became of an [`Advance`].
#[derive(Debug)]
pub struct Advanced {
    pub experiment: String,
    /// The engine: advanced to the next generation, or as it was when advancing failed.
    pub(super) population: Population,
    /// The closed generation as it is stored, or why its statistics could not be taken.
    pub(super) finished: Result<Closed, String>,
    /// `Err`: the engine could not open a next generation (the run fails with it).
    pub(super) outcome: Result<(), String>,
}

/// A closed generation's records.
#[derive(Debug)]
pub(super) struct Closed {
    pub record: GenerationRecord,
    pub best: Member,
    pub best_record: BestRecord,
    /// The engine state with the generation's fitnesses (what a restart resumes from).
    pub state_json: String,
}

impl Advance {
    /// Takes the statistics and the stored state, then advances the engine.
    pub fn run(self) -> Advanced {
        let Advance { experiment, task, mut population, evaluations, accepted, episodes, wall_seconds } = self;
        let finished = population.stats().map_err(|e| e.to_string()).map(|stats| {
            let best = population.member(stats.best_id).cloned().expect("the best is a member");
            let best_eval = evaluations.get(&best.id).cloned().unwrap_or_else(|| Evaluation::new(0.0, false));
            let record = GenerationRecord {
                generation: stats.generation,
                evaluations: stats.evaluations as u64,
                min_fitness: stats.min_fitness,
                mean_fitness: stats.mean_fitness,
                median_fitness: stats.median_fitness,
                max_fitness: stats.max_fitness,
                species: stats.species.len() as u32,
                species_sizes: stats.species.iter().map(|s| s.1 as u32).collect(),
                species_ids: stats.species.iter().map(|s| s.0).collect(),
                best_hidden_nodes: stats.best_hidden_nodes as u32,
                best_enabled_connections: stats.best_enabled_connections as u32,
                mean_hidden_nodes: stats.mean_hidden_nodes,
                mean_enabled_connections: stats.mean_enabled_connections,
                evaluations_per_second: stats.evaluations as f64 / wall_seconds.max(1e-9),
                wall_ms: wall_seconds * 1e3,
                best_metrics: best_eval.metrics.clone(),
                best_genome_id: best.id,
            };
            let best_record = BestRecord {
                experiment_id: experiment.clone(),
                task,
                generation: stats.generation,
                genome_id: best.id,
                fitness: best.fitness.expect("complete"),
                metrics: best_eval.metrics,
                genome: best.genome.clone(),
                episodes: if episodes > 1 {
                    (0..episodes)
                        .filter_map(|episode| accepted.get(&JobKey { genome_id: best.id, episode }).cloned())
                        .collect()
                } else {
                    Vec::new()
                },
            };
            Closed { record, best, best_record, state_json: population.to_json() }
        });
        let outcome = match &finished {
            Ok(_) => population.advance().map(drop).map_err(|e| e.to_string()),
            Err(why) => Err(why.clone()),
        };
        Advanced { experiment, population, finished, outcome }
    }
}

//! One experiment in the core: its population, the jobs of its current generation, the
//! answers accepted so far, and its finished generations.
//!
//! A job is one episode of one genome ([`JobKey`]). Every job gets exactly one accepted
//! evaluation: the first valid one; a later one is compared bit for bit. When every
//! episode of a genome is in, the episodes are aggregated in episode order and the
//! genome's fitness is told to the engine, so the engine sees the same fitnesses whatever
//! the workers did.

use crate::episodes;
use crate::experiment::Experiment;
use crate::records::GenerationRecord;
use neatwalk_neat::config::FitnessDirection;
use neatwalk_neat::{Member, Population};
use neatwalk_shared::Evaluation;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::Instant;

/// One episode of one genome of the current generation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct JobKey {
    pub genome_id: u64,
    pub episode: u32,
}

/// Where an experiment is.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    Running,
    Finished,
    Cancelled,
    Failed(String),
}

impl RunState {
    /// The name stored and shown (`running`, `finished`, `cancelled`, `failed`).
    pub fn as_str(&self) -> &'static str {
        match self {
            RunState::Running => "running",
            RunState::Finished => "finished",
            RunState::Cancelled => "cancelled",
            RunState::Failed(_) => "failed",
        }
    }

    /// The state stored as `state` with `error`.
    pub fn from_stored(state: &str, error: &str) -> RunState {
        match state {
            "finished" => RunState::Finished,
            "cancelled" => RunState::Cancelled,
            "failed" => RunState::Failed(error.to_string()),
            _ => RunState::Running,
        }
    }

    /// The error text of a failed run (empty otherwise).
    pub fn error(&self) -> &str {
        match self {
            RunState::Failed(e) => e,
            _ => "",
        }
    }
}

/// What is known of one job's failures in this generation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JobFailures {
    /// Identities the job failed on (a failure answer, no answer, a lost single-job lease).
    pub failed_on: BTreeSet<String>,
    /// Identities that lost a batch holding this job (a closed stream, an expired lease):
    /// not counted against the job, but it is then sent alone, and not back to them while
    /// another worker can take it.
    pub lost_on: BTreeSet<String>,
}

impl JobFailures {
    /// Whether `identity` should not be given this job again while someone else can be.
    pub fn avoids(&self, identity: &str) -> bool {
        self.failed_on.contains(identity) || self.lost_on.contains(identity)
    }

    /// Whether the job is suspected of killing workers: it goes out in a lease of its own.
    pub fn suspect(&self) -> bool {
        !self.lost_on.is_empty()
    }
}

/// An experiment's summary.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    pub id: String,
    pub name: String,
    pub task: String,
    pub state: RunState,
    pub generations_done: u64,
    pub generations_budget: u64,
    pub best_fitness: Option<f64>,
    pub source: String,
    pub submitted_unix_ms: i64,
}

/// One experiment.
pub struct Run {
    pub id: String,
    pub experiment: Experiment,
    /// A hash of the task name and the open generation's task config (the same for every
    /// generation without a curriculum): workers cache built tasks by it.
    pub task_hash: String,
    pub task_toml: String,
    /// The engine; `None` while a closed generation is advanced off the core (see
    /// [`super::Advance`]): no job is open then.
    pub population: Option<Population>,
    pub state: RunState,
    /// Jobs of the current generation waiting for a worker (an answered job still queued
    /// is skipped when popped).
    pub queue: JobQueue,
    pub failures: BTreeMap<JobKey, JobFailures>,
    /// Accepted evaluations of the current generation's jobs.
    pub accepted: BTreeMap<JobKey, Evaluation>,
    /// Each genome's evaluation, once every episode is in (what was told to the engine).
    pub evaluations: BTreeMap<u64, Evaluation>,
    pub generation_started: Instant,
    /// Worker seconds per job (a moving average), for sizing batches.
    pub seconds_per_job: Option<f64>,
    pub history: Vec<GenerationRecord>,
    pub best_fitness: Option<f64>,
    /// The best genome of every finished generation (the engine's own account, kept here
    /// so that it can be read while the engine is away advancing).
    pub best: Option<(Member, f64)>,
    pub submitted_unix_ms: i64,
}

/// Jobs waiting for a worker, in order, each at most once: whether a job is queued is a
/// set lookup, not a scan (a lost lease re-queues up to 4,096 jobs into a queue of up to
/// the population's size).
#[derive(Debug, Default)]
pub struct JobQueue {
    order: VecDeque<JobKey>,
    queued: std::collections::HashSet<JobKey>,
}

impl JobQueue {
    /// Appends `key` unless it is queued already.
    pub fn push_back(&mut self, key: JobKey) {
        if self.queued.insert(key) {
            self.order.push_back(key);
        }
    }

    /// Puts `key` first unless it is queued already.
    pub fn push_front(&mut self, key: JobKey) {
        if self.queued.insert(key) {
            self.order.push_front(key);
        }
    }

    pub fn pop_front(&mut self) -> Option<JobKey> {
        let key = self.order.pop_front()?;
        self.queued.remove(&key);
        Some(key)
    }

    pub fn clear(&mut self) {
        self.order.clear();
        self.queued.clear();
    }

    pub fn len(&self) -> usize {
        self.order.len()
    }

    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    pub fn iter(&self) -> impl Iterator<Item = &JobKey> {
        self.order.iter()
    }
}

impl FromIterator<JobKey> for JobQueue {
    fn from_iter<I: IntoIterator<Item = JobKey>>(keys: I) -> JobQueue {
        let mut queue = JobQueue::default();
        for key in keys {
            queue.push_back(key);
        }
        queue
    }
}

/// FNV-1a of the task name and config: the task's cache key on workers.
fn task_hash(name: &str, toml: &str) -> String {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in name.bytes().chain([0]).chain(toml.bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Two evaluations are the same if every bit is.
pub fn same_bits(a: &Evaluation, b: &Evaluation) -> bool {
    a.fitness.to_bits() == b.fitness.to_bits()
        && a.solved == b.solved
        && a.metrics.len() == b.metrics.len()
        && a.metrics.iter().zip(&b.metrics).all(|((k, v), (l, w))| k == l && v.to_bits() == w.to_bits())
}

impl Run {
    pub fn new(
        id: String,
        experiment: Experiment,
        population: Population,
        submitted_unix_ms: i64,
        now: Instant,
    ) -> Run {
        let best = population.best().map(|(m, f)| (m.clone(), f));
        let mut run = Run {
            id,
            experiment,
            task_hash: String::new(),
            task_toml: String::new(),
            population: Some(population),
            state: RunState::Running,
            queue: JobQueue::default(),
            failures: BTreeMap::new(),
            accepted: BTreeMap::new(),
            evaluations: BTreeMap::new(),
            generation_started: now,
            seconds_per_job: None,
            history: Vec::new(),
            best_fitness: None,
            best,
            submitted_unix_ms,
        };
        run.open_generation(now);
        run
    }

    /// Episodes per genome.
    pub fn episodes(&self) -> u32 {
        self.experiment.evaluation.episodes
    }

    /// The number of the generation whose jobs are open (`None` while advancing).
    pub fn open_generation_number(&self) -> Option<u64> {
        self.population.as_ref().map(Population::generation)
    }

    /// Queues every episode of every genome still without a fitness, for the task of
    /// this generation.
    pub fn open_generation(&mut self, now: Instant) {
        let episodes = self.episodes();
        let generation = self.open_generation_number().expect("a generation opens with its population");
        let toml = self.experiment.task_toml_at(generation);
        if toml != self.task_toml {
            self.task_hash = task_hash(&self.experiment.experiment.task, &toml);
            self.task_toml = toml;
        }
        self.queue = self
            .population
            .iter()
            .flat_map(Population::pending)
            .flat_map(|m| (0..episodes).map(move |episode| JobKey { genome_id: m.id, episode }))
            .collect();
        self.failures.clear();
        self.accepted.clear();
        self.evaluations.clear();
        self.generation_started = now;
    }

    /// Jobs in the current generation.
    pub fn job_count(&self) -> usize {
        self.population.as_ref().map_or(0, |p| p.members().len()) * self.episodes() as usize
    }

    /// Whether a job belongs to the current generation.
    pub fn has_job(&self, key: JobKey) -> bool {
        key.episode < self.episodes() && self.population.as_ref().is_some_and(|p| p.member(key.genome_id).is_some())
    }

    /// Whether a job still needs an answer.
    pub fn open(&self, key: JobKey) -> bool {
        self.state == RunState::Running && self.has_job(key) && !self.accepted.contains_key(&key)
    }

    /// Records an accepted evaluation for an open job; when it completes its genome, the
    /// genome's aggregated fitness is told to the engine. The caller stores it.
    pub fn accept(&mut self, key: JobKey, evaluation: Evaluation) {
        self.accepted.insert(key, evaluation);
        let episodes = self.episodes();
        let done: Vec<Evaluation> = (0..episodes)
            .map_while(|episode| self.accepted.get(&JobKey { genome_id: key.genome_id, episode }).cloned())
            .collect();
        if done.len() == episodes as usize {
            let e = &self.experiment.evaluation;
            let minimise = self.experiment.neat.fitness_direction == FitnessDirection::Minimize;
            let genome = episodes::aggregate(&done, e.aggregate, e.quantile, minimise);
            let told = self.population.as_mut().expect("a job is open").tell(key.genome_id, genome.fitness);
            if let Err(err) = told {
                tracing::error!(%err, experiment = %self.id, "the engine refused a fitness");
            }
            self.evaluations.insert(key.genome_id, genome);
        }
    }

    /// Puts a job back at the end of the queue (unless it is queued already).
    pub fn requeue(&mut self, key: JobKey) {
        self.queue.push_back(key);
    }

    pub fn better(&self, a: f64, b: f64) -> bool {
        self.experiment.neat.fitness_direction.better(a, b)
    }

    pub fn budget_reached(&self) -> bool {
        let b = &self.experiment.budget;
        b.generations.is_some_and(|g| self.history.len() as u64 >= g)
            || b.fitness_target.zip(self.best_fitness).is_some_and(|(t, f)| f == t || self.better(f, t))
    }

    /// Appends a finished generation and updates the best fitness (and, when the
    /// generation's best genome is given, the best genome: first on ties, as the engine).
    pub fn record_generation(&mut self, record: GenerationRecord, best: (Option<Member>, f64)) {
        let (member, fitness) = best;
        if self.best_fitness.is_none_or(|b| self.better(fitness, b)) {
            self.best_fitness = Some(fitness);
            if let Some(m) = member {
                self.best = Some((m, fitness));
            }
        }
        self.history.push(record);
    }

    pub fn summary(&self) -> RunSummary {
        RunSummary {
            id: self.id.clone(),
            name: self.experiment.experiment.name.clone(),
            task: self.experiment.experiment.task.clone(),
            state: self.state.clone(),
            generations_done: self.history.len() as u64,
            generations_budget: self.experiment.budget.generations.unwrap_or(0),
            best_fitness: self.best_fitness,
            source: self.experiment.source.clone(),
            submitted_unix_ms: self.submitted_unix_ms,
        }
    }
}

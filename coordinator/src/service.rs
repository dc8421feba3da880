//! The coordinator's state machine and its two gRPC services.
//!
//! One mutex guards everything (experiments, workers, leases, the store): every event
//! (a worker's hello, credit, heartbeat or result; a lease expiring; a submission) takes
//! the lock, updates the state, writes the store, then calls [`Inner::dispatch`]. The
//! engine's work per generation is milliseconds, so one lock is not the bottleneck, and
//! it makes the ordering obvious.
//!
//! Exactly one accepted fitness per genome: results are keyed by (experiment,
//! generation, genome id), not by lease. The first valid result wins; a later one (a
//! speculative copy, a late worker) is compared bit for bit, and a mismatch quarantines
//! its worker. A genome whose evaluation fails `max_attempts` times gets the penalty
//! fitness. Since the engine only sees fitnesses, in genome-id order at the end of the
//! generation, the run is the same whatever the workers do.

use crate::experiment::Experiment;
use crate::neat::{Population, TellError};
use crate::store::{Store, StoredResult};
use neatwalk_proto::genome_to_proto;
use neatwalk_proto::v1::{self, coordinator_message, experiment_event, genome_result, worker_message};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

/// Target wall time of one batch on one worker.
const BATCH_SECONDS: f64 = 0.3;
/// A lease lasts this long without a heartbeat (default; `serve --lease-ms`).
pub const DEFAULT_LEASE: Duration = Duration::from_secs(10);

/// Where an experiment is.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    Running,
    Finished,
    Cancelled,
    Failed(String),
}

impl RunState {
    fn as_str(&self) -> &'static str {
        match self {
            RunState::Running => "running",
            RunState::Finished => "finished",
            RunState::Cancelled => "cancelled",
            RunState::Failed(_) => "failed",
        }
    }

    fn from_store(state: &str, error: &str) -> RunState {
        match state {
            "finished" => RunState::Finished,
            "cancelled" => RunState::Cancelled,
            "failed" => RunState::Failed(error.to_string()),
            _ => RunState::Running,
        }
    }

    fn proto(&self) -> v1::ExperimentState {
        match self {
            RunState::Running => v1::ExperimentState::Running,
            RunState::Finished => v1::ExperimentState::Finished,
            RunState::Cancelled => v1::ExperimentState::Cancelled,
            RunState::Failed(_) => v1::ExperimentState::Failed,
        }
    }
}

/// One experiment.
struct Run {
    id: String,
    experiment: Experiment,
    task_hash: String,
    task_toml: String,
    population: Population,
    state: RunState,
    /// Genome ids of the current generation waiting for a worker.
    queue: VecDeque<u64>,
    attempts: BTreeMap<u64, u32>,
    /// Accepted evaluations of the current generation.
    accepted: BTreeMap<u64, v1::Evaluation>,
    generation_started: Instant,
    /// Seconds of worker time per genome (moving average), for batch sizing.
    seconds_per_genome: Option<f64>,
    history: Vec<v1::GenerationStats>,
    best_fitness: Option<f64>,
    events: broadcast::Sender<v1::ExperimentEvent>,
    submitted_unix_ms: i64,
}

struct Lease {
    worker: u64,
    experiment: String,
    generation: u64,
    genomes: Vec<u64>,
    deadline: Instant,
    started: Instant,
    /// Whether a speculative copy of this lease was sent.
    copied: bool,
}

struct WorkerConn {
    name: String,
    tx: mpsc::UnboundedSender<Result<v1::CoordinatorMessage, Status>>,
    credit: u32,
    slots: u32,
    tasks: BTreeSet<String>,
    seen_tasks: BTreeSet<String>,
    draining: bool,
    quarantined: bool,
}

/// The state behind the lock.
struct Inner {
    store: Store,
    runs: BTreeMap<String, Run>,
    workers: BTreeMap<u64, WorkerConn>,
    leases: BTreeMap<u64, Lease>,
    next_lease: u64,
    next_worker: u64,
    round_robin: usize,
    domain: String,
    lease: Duration,
}

/// The coordinator: cheap to clone, shared by both services and the lease ticker.
#[derive(Clone)]
pub struct Coordinator {
    inner: Arc<Mutex<Inner>>,
}

fn now_unix_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}

fn task_hash(name: &str, toml: &str) -> String {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in name.bytes().chain([0]).chain(toml.bytes()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Two evaluations are the same if every bit is.
fn same_bits(a: &v1::Evaluation, b: &v1::Evaluation) -> bool {
    a.fitness.to_bits() == b.fitness.to_bits()
        && a.solved == b.solved
        && a.metrics.len() == b.metrics.len()
        && a.metrics.iter().all(|(k, v)| b.metrics.get(k).is_some_and(|w| w.to_bits() == v.to_bits()))
}

impl Run {
    fn new(id: String, experiment: Experiment, population: Population, submitted_unix_ms: i64) -> Run {
        let task_toml = experiment.task_toml();
        let task_hash = task_hash(&experiment.experiment.task, &task_toml);
        let mut run = Run {
            id,
            experiment,
            task_hash,
            task_toml,
            population,
            state: RunState::Running,
            queue: VecDeque::new(),
            attempts: BTreeMap::new(),
            accepted: BTreeMap::new(),
            generation_started: Instant::now(),
            seconds_per_genome: None,
            history: Vec::new(),
            best_fitness: None,
            events: broadcast::channel(1024).0,
            submitted_unix_ms,
        };
        run.open_generation();
        run
    }

    fn open_generation(&mut self) {
        self.queue = self.population.pending().map(|m| m.id).collect();
        self.attempts.clear();
        self.accepted.clear();
        self.generation_started = Instant::now();
    }

    fn summary(&self) -> v1::Experiment {
        v1::Experiment {
            experiment_id: self.id.clone(),
            name: self.experiment.experiment.name.clone(),
            task: self.experiment.experiment.task.clone(),
            state: self.state.proto() as i32,
            generations_done: self.history.len() as u64,
            generations_budget: self.experiment.budget.generations.unwrap_or(0),
            best_fitness: self.best_fitness,
            error: match &self.state {
                RunState::Failed(e) => e.clone(),
                _ => String::new(),
            },
            experiment_toml: self.experiment.source.clone(),
            submitted_unix_ms: self.submitted_unix_ms,
        }
    }

    fn better(&self, a: f64, b: f64) -> bool {
        match self.experiment.neat.fitness_direction {
            crate::neat::config::FitnessDirection::Maximize => a > b,
            crate::neat::config::FitnessDirection::Minimize => a < b,
        }
    }

    fn budget_reached(&self) -> bool {
        let b = &self.experiment.budget;
        b.generations.is_some_and(|g| self.history.len() as u64 >= g)
            || b.fitness_target.zip(self.best_fitness).is_some_and(|(t, f)| f == t || self.better(f, t))
    }
}

impl Inner {
    /// Accepts one evaluation (or records a failure) for a genome of the current
    /// generation. Returns false if the worker must be quarantined.
    fn accept(
        &mut self,
        run_id: &str,
        generation: u64,
        genome_id: u64,
        outcome: Result<v1::Evaluation, String>,
    ) -> bool {
        let Some(run) = self.runs.get_mut(run_id) else { return true };
        if run.state != RunState::Running || run.population.generation() != generation {
            return true; // a late answer for a finished generation: dropped
        }
        if run.population.member(genome_id).is_none() {
            tracing::warn!(experiment = run_id, genome_id, "result for a genome not in the generation: dropped");
            return true;
        }
        let outcome = match outcome {
            Ok(e) if !e.fitness.is_finite() => Err(format!("non-finite fitness {}", e.fitness)),
            Ok(e) if e.metrics.values().any(|v| !v.is_finite()) => Err("non-finite metric".to_string()),
            other => other,
        };
        if let Some(previous) = run.accepted.get(&genome_id) {
            return match outcome {
                Ok(e) => same_bits(previous, &e),
                Err(_) => true,
            };
        }
        match outcome {
            Ok(e) => {
                let metrics_json = serde_json::to_string(&e.metrics).expect("metrics serialise");
                let stored = StoredResult { genome_id, fitness: e.fitness, metrics_json };
                if let Err(err) = self.store.insert_result(run_id, generation, &stored) {
                    tracing::error!(%err, "store write failed; the result will be asked again");
                    return true;
                }
                match run.population.tell(genome_id, e.fitness) {
                    Ok(()) | Err(TellError::AlreadyTold(_)) => {}
                    Err(err) => tracing::error!(%err, "engine refused a result"),
                }
                // A queue entry for this genome (a re-queue, a resume) is skipped when
                // popped: nothing scans the queue here.
                run.accepted.insert(genome_id, e);
            }
            Err(reason) => {
                let attempts = run.attempts.entry(genome_id).or_insert(0);
                *attempts += 1;
                if *attempts >= run.experiment.evaluation.max_attempts {
                    tracing::warn!(experiment = run_id, generation, genome_id, %reason, attempts = *attempts,
                        "genome failed on every attempt: it gets the penalty fitness");
                    let penalty =
                        v1::Evaluation { fitness: run.experiment.evaluation.penalty_fitness, ..Default::default() };
                    return self.accept(run_id, generation, genome_id, Ok(penalty));
                }
                tracing::info!(experiment = run_id, genome_id, %reason, "evaluation failed; re-queued");
                if !run.queue.contains(&genome_id) {
                    run.queue.push_back(genome_id);
                }
            }
        }
        true
    }

    /// Puts the unfinished genomes of a lost lease back in the queue (one attempt each).
    fn release(&mut self, lease_id: u64, reason: &str) {
        let Some(lease) = self.leases.remove(&lease_id) else { return };
        for g in lease.genomes {
            let unfinished = self
                .runs
                .get(&lease.experiment)
                .is_some_and(|r| r.population.generation() == lease.generation && !r.accepted.contains_key(&g));
            // A copy of this lease may still be running elsewhere; the attempt counts anyway.
            if unfinished {
                self.accept(&lease.experiment, lease.generation, g, Err(reason.to_string()));
            }
        }
    }

    /// Closes the generation of `run_id` if complete: stats, store, advance, budget.
    fn maybe_finish_generation(&mut self, run_id: &str) {
        let Some(run) = self.runs.get_mut(run_id) else { return };
        if run.state != RunState::Running || !run.population.is_complete() {
            return;
        }
        let stats = match run.population.stats() {
            Ok(s) => s,
            Err(e) => {
                tracing::error!(%e, "stats");
                return;
            }
        };
        let wall = run.generation_started.elapsed().as_secs_f64();
        let best = run.population.member(stats.best_id).cloned().expect("best member");
        let best_eval = run.accepted.get(&best.id).cloned().unwrap_or_default();
        let proto_stats = v1::GenerationStats {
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
            evaluations_per_second: stats.evaluations as f64 / wall.max(1e-9),
            wall_ms: wall * 1e3,
            best_metrics: best_eval.metrics.clone().into_iter().collect(),
            best_genome_id: best.id,
        };
        let best_fitness = best.fitness.expect("complete");
        let best_record = serde_json::json!({
            "experiment_id": run_id,
            "task": run.experiment.experiment.task,
            "generation": stats.generation,
            "genome_id": best.id,
            "fitness": best_fitness,
            "metrics": best_eval.metrics,
            "genome": best.genome,
        });
        let stats_json = serde_json::to_string(&proto_stats_json(&proto_stats)).expect("stats serialise");
        if let Err(e) = self.store.finish_generation(
            run_id,
            stats.generation,
            &stats_json,
            &run.population.to_json(),
            &best_record.to_string(),
        ) {
            tracing::error!(%e, "could not store the generation; it will be retried");
            return;
        }
        record_generation(run, proto_stats, best_fitness);
        if let Err(e) = run.population.advance() {
            run.state = RunState::Failed(e.to_string());
            let _ = self.store.set_state(run_id, "failed", &e.to_string());
        } else if run.budget_reached() {
            run.state = RunState::Finished;
            let _ = self.store.set_state(run_id, "finished", "");
        } else {
            run.open_generation();
        }
        if run.state != RunState::Running {
            tracing::info!(experiment = run_id, state = run.state.as_str(), "experiment ended");
            let _ = run
                .events
                .send(v1::ExperimentEvent { event: Some(experiment_event::Event::StateChange(run.summary())) });
        }
        // Leases of the closed generation (speculative copies) are of no more use.
        let stale: Vec<u64> = self
            .leases
            .iter()
            .filter(|(_, l)| l.experiment == run_id && l.generation == stats.generation)
            .map(|(&id, _)| id)
            .collect();
        for id in stale {
            if let Some(l) = self.leases.remove(&id)
                && let Some(w) = self.workers.get(&l.worker)
            {
                let _ = w.tx.send(Ok(v1::CoordinatorMessage {
                    message: Some(coordinator_message::Message::Cancel(v1::CancelLease { lease_id: id })),
                }));
            }
        }
    }

    /// Hands queued genomes to workers with credit, fairly across experiments; when the
    /// queues are empty, copies the oldest unfinished lease to an idle worker.
    fn dispatch(&mut self) {
        loop {
            let Some(wid) = self
                .workers
                .iter()
                .filter(|(_, w)| w.credit > 0 && !w.draining && !w.quarantined)
                .max_by_key(|(id, w)| (w.credit, std::cmp::Reverse(**id)))
                .map(|(id, _)| *id)
            else {
                return;
            };
            let runs: Vec<String> = self
                .runs
                .values()
                .filter(|r| r.state == RunState::Running && !r.queue.is_empty())
                .filter(|r| self.workers[&wid].tasks.contains(&r.experiment.experiment.task))
                .map(|r| r.id.clone())
                .collect();
            if runs.is_empty() {
                self.speculate(wid);
                return;
            }
            self.round_robin = self.round_robin.wrapping_add(1);
            let run_id = runs[self.round_robin % runs.len()].clone();
            let active = self.workers.values().filter(|w| !w.draining && !w.quarantined).count().max(1);
            let worker = &self.workers[&wid];
            let run = &self.runs[&run_id];
            let slots = worker.slots.max(1) as f64;
            let by_time = run.seconds_per_genome.map_or(slots, |s| (BATCH_SECONDS * slots / s.max(1e-7)).max(1.0));
            let fair = (run.population.members().len() as f64 / (2 * active) as f64).ceil().max(1.0);
            let size = by_time.min(fair).min(4096.0) as usize;
            let run = self.runs.get_mut(&run_id).expect("run");
            let mut genomes = Vec::with_capacity(size.max(1));
            while genomes.len() < size.max(1)
                && let Some(g) = run.queue.pop_front()
            {
                if !run.accepted.contains_key(&g) {
                    genomes.push(g);
                }
            }
            if !genomes.is_empty() {
                self.send_lease(wid, &run_id, genomes, false);
            }
        }
    }

    fn speculate(&mut self, wid: u64) {
        let now = Instant::now();
        let candidate = self
            .leases
            .iter()
            .filter(|(_, l)| !l.copied && l.worker != wid)
            .filter(|(_, l)| self.workers[&wid].tasks.contains(&self.runs[&l.experiment].experiment.experiment.task))
            .filter(|(_, l)| now.duration_since(l.started) > Duration::from_millis(200))
            .min_by_key(|(id, l)| (l.started, **id))
            .map(|(&id, _)| id);
        let Some(lid) = candidate else { return };
        let lease = self.leases.get_mut(&lid).expect("lease");
        lease.copied = true;
        let (run_id, genomes) = (lease.experiment.clone(), lease.genomes.clone());
        let run = &self.runs[&run_id];
        let unfinished: Vec<u64> = genomes.into_iter().filter(|g| !run.accepted.contains_key(g)).collect();
        if !unfinished.is_empty() {
            tracing::debug!(lease = lid, worker = wid, "speculative copy of a slow lease");
            self.send_lease(wid, &run_id, unfinished, true);
        }
    }

    fn send_lease(&mut self, wid: u64, run_id: &str, genomes: Vec<u64>, copied: bool) {
        let run = &self.runs[run_id];
        let worker = self.workers.get_mut(&wid).expect("worker");
        let jobs = genomes
            .iter()
            .filter_map(|g| run.population.member(*g))
            .map(|m| v1::GenomeJob {
                genome_id: m.id,
                seed: run.population.evaluation_seed(m.id),
                genome: Some(genome_to_proto(&m.genome)),
            })
            .collect();
        let task = (!worker.seen_tasks.contains(&run.task_hash)).then(|| v1::TaskSpec {
            hash: run.task_hash.clone(),
            name: run.experiment.experiment.task.clone(),
            config_toml: run.task_toml.clone(),
        });
        worker.seen_tasks.insert(run.task_hash.clone());
        let lease_id = self.next_lease;
        self.next_lease += 1;
        let msg = v1::CoordinatorMessage {
            message: Some(coordinator_message::Message::Assignment(v1::Assignment {
                lease_id,
                experiment_id: run_id.to_string(),
                generation: run.population.generation(),
                task,
                task_hash: run.task_hash.clone(),
                lease_ms: self.lease.as_millis() as u64,
                genomes: jobs,
            })),
        };
        worker.credit -= 1;
        let now = Instant::now();
        let generation = run.population.generation();
        if worker.tx.send(Ok(msg)).is_err() {
            // The stream is gone; its reader will clean up. Put the genomes back.
            let run = self.runs.get_mut(run_id).expect("run");
            for g in genomes.into_iter().rev() {
                if !run.accepted.contains_key(&g) && !run.queue.contains(&g) {
                    run.queue.push_front(g);
                }
            }
            return;
        }
        self.leases.insert(
            lease_id,
            Lease {
                worker: wid,
                experiment: run_id.to_string(),
                generation,
                genomes,
                deadline: now + self.lease,
                started: now,
                copied,
            },
        );
    }

    fn worker_gone(&mut self, wid: u64) {
        if let Some(w) = self.workers.remove(&wid) {
            tracing::info!(worker = %w.name, "worker disconnected");
        }
        let lost: Vec<u64> = self.leases.iter().filter(|(_, l)| l.worker == wid).map(|(&id, _)| id).collect();
        for id in lost {
            self.release(id, "worker disconnected");
        }
        self.dispatch();
    }

    fn on_result(&mut self, wid: u64, result: v1::LeaseResult) {
        let lease = self.leases.remove(&result.lease_id);
        let (run_id, generation) = match &lease {
            Some(l) => (l.experiment.clone(), l.generation),
            None => {
                tracing::debug!(lease = result.lease_id, "result for an unknown or expired lease");
                return;
            }
        };
        if let Some(l) = &lease
            && let Some(run) = self.runs.get_mut(&run_id)
            && !result.results.is_empty()
        {
            let per = l.started.elapsed().as_secs_f64() / result.results.len() as f64
                * self.workers.get(&wid).map_or(1.0, |w| f64::from(w.slots.max(1)));
            run.seconds_per_genome = Some(run.seconds_per_genome.map_or(per, |s| 0.7 * s + 0.3 * per));
        }
        let mut answered = BTreeSet::new();
        let in_transaction = self.store.begin().is_ok();
        for r in result.results {
            answered.insert(r.genome_id);
            let outcome = match r.outcome {
                Some(genome_result::Outcome::Evaluation(e)) => Ok(e),
                Some(genome_result::Outcome::Failure(f)) => Err(f),
                None => Err("empty result".to_string()),
            };
            if !self.accept(&run_id, generation, r.genome_id, outcome) {
                let name = self.workers.get(&wid).map_or(String::new(), |w| w.name.clone());
                tracing::error!(worker = %name, experiment = %run_id, generation, genome = r.genome_id,
                    "QUARANTINE: worker returned a different result for an already evaluated genome");
                if let Some(w) = self.workers.get_mut(&wid) {
                    w.quarantined = true;
                    let _ = w
                        .tx
                        .send(Err(Status::failed_precondition("quarantined: results disagree with another worker")));
                }
                break;
            }
        }
        // Genomes of the lease the worker did not answer go back to the queue.
        if let Some(l) = lease {
            for g in l.genomes.into_iter().filter(|g| !answered.contains(g)) {
                self.accept(&run_id, generation, g, Err("missing from the worker's result".into()));
            }
        }
        if in_transaction && let Err(e) = self.store.commit() {
            tracing::error!(%e, "store commit failed");
        }
        self.maybe_finish_generation(&run_id);
        self.dispatch();
    }

    /// Re-queues the genomes of expired leases.
    fn expire_leases(&mut self) {
        let now = Instant::now();
        let expired: Vec<u64> = self.leases.iter().filter(|(_, l)| l.deadline < now).map(|(&id, _)| id).collect();
        for id in &expired {
            tracing::warn!(lease = id, "lease expired; its genomes are re-queued");
            self.release(*id, "lease expired");
        }
        if !expired.is_empty() {
            self.dispatch();
        }
    }
}

/// The stats as stored (the proto message has no serde; JSON keeps the store readable).
fn proto_stats_json(s: &v1::GenerationStats) -> serde_json::Value {
    serde_json::json!({
        "generation": s.generation, "evaluations": s.evaluations, "min_fitness": s.min_fitness,
        "mean_fitness": s.mean_fitness, "median_fitness": s.median_fitness, "max_fitness": s.max_fitness,
        "species": s.species, "species_sizes": s.species_sizes, "species_ids": s.species_ids, "best_hidden_nodes": s.best_hidden_nodes,
        "best_enabled_connections": s.best_enabled_connections, "mean_hidden_nodes": s.mean_hidden_nodes,
        "mean_enabled_connections": s.mean_enabled_connections, "evaluations_per_second": s.evaluations_per_second,
        "wall_ms": s.wall_ms, "best_metrics": s.best_metrics, "best_genome_id": s.best_genome_id,
    })
}

/// Reads stats stored by [`proto_stats_json`].
pub fn stats_from_json(v: &serde_json::Value) -> v1::GenerationStats {
    let f = |k: &str| v[k].as_f64().unwrap_or(0.0);
    let u = |k: &str| v[k].as_u64().unwrap_or(0);
    v1::GenerationStats {
        generation: u("generation"),
        evaluations: u("evaluations"),
        min_fitness: f("min_fitness"),
        mean_fitness: f("mean_fitness"),
        median_fitness: f("median_fitness"),
        max_fitness: f("max_fitness"),
        species: u("species") as u32,
        species_sizes: v["species_sizes"]
            .as_array()
            .map_or(Vec::new(), |a| a.iter().filter_map(|x| x.as_u64()).map(|x| x as u32).collect()),
        best_hidden_nodes: u("best_hidden_nodes") as u32,
        best_enabled_connections: u("best_enabled_connections") as u32,
        mean_hidden_nodes: f("mean_hidden_nodes"),
        mean_enabled_connections: f("mean_enabled_connections"),
        evaluations_per_second: f("evaluations_per_second"),
        wall_ms: f("wall_ms"),
        best_metrics: v["best_metrics"]
            .as_object()
            .map_or(Default::default(), |o| o.iter().filter_map(|(k, x)| Some((k.clone(), x.as_f64()?))).collect()),
        best_genome_id: u("best_genome_id"),
        species_ids: v["species_ids"].as_array().map_or(Vec::new(), |a| a.iter().filter_map(|x| x.as_u64()).collect()),
    }
}

/// Appends a finished generation to the run's history, updates the best fitness and
/// tells the watchers (used live and when replaying the store at start-up).
fn record_generation(run: &mut Run, stats: v1::GenerationStats, best_fitness: f64) {
    if run.best_fitness.is_none_or(|b| run.better(best_fitness, b)) {
        run.best_fitness = Some(best_fitness);
    }
    let _ = run.events.send(v1::ExperimentEvent { event: Some(experiment_event::Event::Generation(stats.clone())) });
    run.history.push(stats);
}

/// Why a submission was refused.
pub fn invalid(e: impl std::fmt::Display) -> Status {
    Status::invalid_argument(e.to_string())
}

impl Coordinator {
    /// Opens the store and resumes every running experiment exactly where it stopped.
    pub fn open(store: Store, domain: String, lease: Duration) -> anyhow::Result<Coordinator> {
        let mut inner = Inner {
            store,
            runs: BTreeMap::new(),
            workers: BTreeMap::new(),
            leases: BTreeMap::new(),
            next_lease: 1,
            next_worker: 1,
            round_robin: 0,
            domain,
            lease,
        };
        for stored in inner.store.experiments()? {
            let experiment = match Experiment::parse(&stored.source) {
                Ok(e) => e,
                Err(e) => {
                    tracing::error!(experiment = %stored.id, %e, "stored experiment no longer parses");
                    continue;
                }
            };
            let mut state = RunState::from_store(&stored.state, &stored.error);
            // Resume point: the last finished generation's state, advanced once (the
            // engine is deterministic, so this is the generation that was running).
            let population = match inner.store.last_state(&stored.id)? {
                None => experiment.first_population(),
                Some((generation, json)) => match Population::from_json(&json) {
                    Ok(mut p) if p.generation() == generation => match p.advance() {
                        Ok(_) => p,
                        Err(e) => {
                            inner.store.set_state(&stored.id, "failed", &e.to_string())?;
                            state = RunState::Failed(e.to_string());
                            p
                        }
                    },
                    _ => {
                        let msg = format!("store: the engine state of generation {generation} is corrupt");
                        tracing::error!(experiment = %stored.id, "{msg}");
                        inner.store.set_state(&stored.id, "failed", &msg)?;
                        state = RunState::Failed(msg);
                        experiment.first_population()
                    }
                },
            };
            let mut run = Run::new(stored.id.clone(), experiment, population, stored.submitted_unix_ms);
            run.state = state;
            for (_, stats_json, best_json) in inner.store.generations(&stored.id)? {
                let stats = stats_from_json(&serde_json::from_str(&stats_json).unwrap_or_default());
                let best: serde_json::Value = serde_json::from_str(&best_json).unwrap_or_default();
                record_generation(&mut run, stats, best["fitness"].as_f64().unwrap_or(f64::NAN));
            }
            if run.state == RunState::Running {
                let generation = run.population.generation();
                let results = inner.store.results(&stored.id, generation)?;
                tracing::info!(experiment = %stored.id, generation, accepted = results.len(), "resuming");
                inner.runs.insert(stored.id.clone(), run);
                for r in results {
                    let metrics: BTreeMap<String, f64> = serde_json::from_str(&r.metrics_json).unwrap_or_default();
                    let e =
                        v1::Evaluation { fitness: r.fitness, solved: false, metrics: metrics.into_iter().collect() };
                    // Re-accepting writes the same row again (INSERT OR IGNORE).
                    inner.accept(&stored.id, generation, r.genome_id, Ok(e));
                }
                inner.maybe_finish_generation(&stored.id);
            } else {
                inner.runs.insert(stored.id.clone(), run);
            }
        }
        Ok(Coordinator { inner: Arc::new(Mutex::new(inner)) })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Validates, stores and starts an experiment; returns its id.
    pub fn submit(&self, source: &str) -> Result<String, Status> {
        let experiment = Experiment::parse(source).map_err(invalid)?;
        let mut inner = self.lock();
        let id = format!("exp-{:04}", inner.runs.len() + 1);
        let submitted = now_unix_ms();
        inner.store.insert_experiment(&id, source, submitted).map_err(|e| Status::internal(e.to_string()))?;
        tracing::info!(experiment = %id, task = %experiment.experiment.task, "experiment submitted");
        let population = experiment.first_population();
        let run = Run::new(id.clone(), experiment, population, submitted);
        inner.runs.insert(id.clone(), run);
        inner.dispatch();
        Ok(id)
    }

    /// Summary of an experiment.
    pub fn get(&self, id: &str) -> Result<v1::Experiment, Status> {
        self.lock().runs.get(id).map(Run::summary).ok_or_else(|| Status::not_found(format!("no experiment {id:?}")))
    }

    /// Runs the lease ticker until the process ends.
    pub fn spawn_ticker(&self) {
        let me = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(250));
            loop {
                tick.tick().await;
                me.lock().expire_leases();
            }
        });
    }
}

type EventStream = Pin<Box<dyn Stream<Item = Result<v1::ExperimentEvent, Status>> + Send>>;
type WorkStream = Pin<Box<dyn Stream<Item = Result<v1::CoordinatorMessage, Status>> + Send>>;

#[tonic::async_trait]
impl v1::experiment_service_server::ExperimentService for Coordinator {
    async fn submit_experiment(
        &self,
        request: Request<v1::SubmitExperimentRequest>,
    ) -> Result<Response<v1::SubmitExperimentResponse>, Status> {
        let id = self.submit(&request.into_inner().experiment_toml)?;
        Ok(Response::new(v1::SubmitExperimentResponse { experiment_id: id }))
    }

    async fn get_experiment(
        &self,
        request: Request<v1::GetExperimentRequest>,
    ) -> Result<Response<v1::Experiment>, Status> {
        self.get(&request.into_inner().experiment_id).map(Response::new)
    }

    async fn list_experiments(
        &self,
        _request: Request<v1::ListExperimentsRequest>,
    ) -> Result<Response<v1::ListExperimentsResponse>, Status> {
        let inner = self.lock();
        let mut experiments: Vec<v1::Experiment> = inner.runs.values().map(Run::summary).collect();
        experiments
            .sort_by(|a, b| b.submitted_unix_ms.cmp(&a.submitted_unix_ms).then(b.experiment_id.cmp(&a.experiment_id)));
        Ok(Response::new(v1::ListExperimentsResponse { experiments }))
    }

    type WatchExperimentStream = EventStream;

    async fn watch_experiment(
        &self,
        request: Request<v1::WatchExperimentRequest>,
    ) -> Result<Response<EventStream>, Status> {
        let req = request.into_inner();
        let (past, summary, mut live) = {
            let inner = self.lock();
            let run = inner.runs.get(&req.experiment_id).ok_or_else(|| Status::not_found("no such experiment"))?;
            let past: Vec<v1::GenerationStats> =
                run.history.iter().filter(|s| s.generation >= req.from_generation).cloned().collect();
            (past, run.summary(), run.events.subscribe())
        };
        let (tx, rx) = mpsc::channel(64);
        tokio::spawn(async move {
            for s in past {
                if tx
                    .send(Ok(v1::ExperimentEvent { event: Some(experiment_event::Event::Generation(s)) }))
                    .await
                    .is_err()
                {
                    return;
                }
            }
            let ended = summary.state != v1::ExperimentState::Running as i32;
            let _ =
                tx.send(Ok(v1::ExperimentEvent { event: Some(experiment_event::Event::StateChange(summary)) })).await;
            if ended {
                return;
            }
            loop {
                match live.recv().await {
                    Ok(event) => {
                        let last = matches!(&event.event, Some(experiment_event::Event::StateChange(s)) if s.state != v1::ExperimentState::Running as i32);
                        if tx.send(Ok(event)).await.is_err() || last {
                            return;
                        }
                    }
                    Err(broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(broadcast::error::RecvError::Closed) => return,
                }
            }
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))))
    }

    async fn cancel_experiment(
        &self,
        request: Request<v1::CancelExperimentRequest>,
    ) -> Result<Response<v1::Experiment>, Status> {
        let id = request.into_inner().experiment_id;
        let mut inner = self.lock();
        let Inner { runs, store, .. } = &mut *inner;
        let run = runs.get_mut(&id).ok_or_else(|| Status::not_found(format!("no experiment {id:?}")))?;
        if run.state == RunState::Running {
            run.state = RunState::Cancelled;
            run.queue.clear();
            store.set_state(&id, "cancelled", "").map_err(|e| Status::internal(e.to_string()))?;
            let _ = run
                .events
                .send(v1::ExperimentEvent { event: Some(experiment_event::Event::StateChange(run.summary())) });
        }
        Ok(Response::new(run.summary()))
    }

    async fn get_best_genome(
        &self,
        request: Request<v1::GetBestGenomeRequest>,
    ) -> Result<Response<v1::GenomeRecord>, Status> {
        let id = request.into_inner().experiment_id;
        let inner = self.lock();
        let run = inner.runs.get(&id).ok_or_else(|| Status::not_found(format!("no experiment {id:?}")))?;
        let (member, fitness) =
            run.population.best().ok_or_else(|| Status::failed_precondition("no generation finished yet"))?;
        let generation = run.history.iter().find(|s| s.best_genome_id == member.id).map_or(0, |s| s.generation);
        let metrics = run
            .history
            .iter()
            .find(|s| s.best_genome_id == member.id)
            .map(|s| s.best_metrics.clone())
            .unwrap_or_default();
        Ok(Response::new(v1::GenomeRecord {
            experiment_id: id,
            generation,
            genome_id: member.id,
            fitness: Some(fitness),
            genome: Some(genome_to_proto(&member.genome)),
            metrics,
        }))
    }

    async fn get_generation(
        &self,
        request: Request<v1::GetGenerationRequest>,
    ) -> Result<Response<v1::Generation>, Status> {
        let req = request.into_inner();
        let inner = self.lock();
        let run = inner.runs.get(&req.experiment_id).ok_or_else(|| Status::not_found("no such experiment"))?;
        let stats = run
            .history
            .get(req.generation as usize)
            .cloned()
            .ok_or_else(|| Status::not_found(format!("generation {} is not finished", req.generation)))?;
        let state = inner
            .store
            .generation_state(&req.experiment_id, req.generation)
            .map_err(|e| Status::internal(e.to_string()))?
            .ok_or_else(|| Status::not_found("generation not stored"))?;
        let p =
            Population::from_json(&state).map_err(|e| Status::data_loss(format!("stored state is corrupt: {e}")))?;
        let members = p
            .members()
            .iter()
            .map(|m| v1::GenomeRecord {
                experiment_id: req.experiment_id.clone(),
                generation: req.generation,
                genome_id: m.id,
                fitness: m.fitness,
                genome: Some(genome_to_proto(&m.genome)),
                metrics: Default::default(),
            })
            .collect();
        Ok(Response::new(v1::Generation { stats: Some(stats), members }))
    }
}

#[tonic::async_trait]
impl v1::worker_service_server::WorkerService for Coordinator {
    type WorkStream = WorkStream;

    async fn work(&self, request: Request<Streaming<v1::WorkerMessage>>) -> Result<Response<WorkStream>, Status> {
        let mut inbound = request.into_inner();
        let hello = match inbound.message().await? {
            Some(v1::WorkerMessage { message: Some(worker_message::Message::Hello(h)) }) => h,
            _ => return Err(Status::invalid_argument("the first message must be a Hello")),
        };
        let (tx, rx) = mpsc::unbounded_channel();
        let wid = {
            let mut inner = self.lock();
            if hello.determinism_domain != inner.domain {
                return Err(Status::failed_precondition(format!(
                    "determinism domain {:?} differs from the coordinator's {:?}",
                    hello.determinism_domain, inner.domain
                )));
            }
            let wid = inner.next_worker;
            inner.next_worker += 1;
            tracing::info!(worker = %hello.worker_id, slots = hello.slots, "worker connected");
            inner.workers.insert(
                wid,
                WorkerConn {
                    name: hello.worker_id.clone(),
                    tx,
                    credit: 0,
                    slots: hello.slots.max(1),
                    tasks: hello.tasks.into_iter().collect(),
                    seen_tasks: BTreeSet::new(),
                    draining: false,
                    quarantined: false,
                },
            );
            wid
        };
        let me = self.clone();
        tokio::spawn(async move {
            loop {
                let msg = match inbound.message().await {
                    Ok(Some(m)) => m,
                    Ok(None) | Err(_) => break,
                };
                let mut inner = me.lock();
                match msg.message {
                    Some(worker_message::Message::Credit(c)) => {
                        if let Some(w) = inner.workers.get_mut(&wid) {
                            w.credit = w.credit.saturating_add(c.slots).min(64);
                        }
                        inner.dispatch();
                    }
                    Some(worker_message::Message::Heartbeat(h)) => {
                        let deadline = Instant::now() + inner.lease;
                        for id in h.lease_ids {
                            if let Some(l) = inner.leases.get_mut(&id).filter(|l| l.worker == wid) {
                                l.deadline = deadline;
                            }
                        }
                    }
                    Some(worker_message::Message::Result(r)) => inner.on_result(wid, r),
                    Some(worker_message::Message::Draining(_)) => {
                        if let Some(w) = inner.workers.get_mut(&wid) {
                            w.draining = true;
                        }
                    }
                    Some(worker_message::Message::Hello(_)) | None => {}
                }
            }
            me.lock().worker_gone(wid);
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::UnboundedReceiverStream::new(rx))))
    }
}

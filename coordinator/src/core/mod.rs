//! The coordinator's state machine: no networking, no store, no clock of its own.
//!
//! Events go in as method calls, each with the time passed in (a worker's hello, credit,
//! heartbeat, result, draining or disconnect; a tick; a new or cancelled experiment), and
//! effects come out of [`Core::take_effects`]: messages for worker streams, streams to
//! close, store writes (in order), and events for an experiment's watchers. The gRPC
//! layer (`crate::rpc`) turns messages into events and carries the effects out, so every
//! policy below is unit-tested here with a fake clock.
//!
//! | module | concept |
//! |---|---|
//! | [`runs`] | one experiment: its jobs (one per episode of a genome), accepted answers, history |
//! | [`advance`] | a closed generation through the engine, off the core (an effect out, an event back) |
//! | [`leases`] | the lease table: who holds which jobs until when |
//! | [`workers`] | connected streams, per-identity counts, the bench |
//!
//! The guarantees (docs/DECISIONS.md has the reasoning):
//! - every job gets exactly one accepted evaluation: the first valid one, from the worker
//!   holding a lease with that job; a later one is compared bit for bit and a mismatch
//!   benches its worker;
//! - the engine sees each genome's fitness aggregated in episode order, so a run is the
//!   same whatever the workers, their number, speed or failures;
//! - a job gets the penalty fitness only after failing on `max_attempts` distinct workers
//!   (or on every worker there is, when fewer are connected); a lost batch (its stream
//!   closed, or its lease expired) counts against no job, but its jobs are then sent one
//!   per lease, so a job that kills its worker is found and counted; an expired lease
//!   never counts (the worker may only be stopped), a worker whose leases keep expiring
//!   is benched instead;
//! - a generation closes as soon as its last job is in, whatever event brought it.

pub mod advance;
pub mod leases;
pub mod runs;
pub mod workers;

use crate::experiment::Experiment;
use crate::records::{BestRecord, GenerationRecord};
pub use advance::{Advance, Advanced};
use leases::{Lease, LeaseTable};
use neatwalk_neat::Population;
use neatwalk_shared::{Evaluation, Genome};
pub use runs::{JobKey, Run, RunState, RunSummary};
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};
pub use workers::ConnId;
use workers::{EXPIRY_STREAK, FAILURE_RULE, MAX_CREDIT, Worker, WorkerTable};

/// Target worker time of one batch.
const BATCH_SECONDS: f64 = 0.3;
/// Most jobs in one lease.
pub const MAX_LEASE_JOBS: usize = 4096;
/// A lease younger than this is never copied to an idle worker.
const SPECULATE_AFTER: Duration = Duration::from_millis(200);
/// ... nor one younger than this many times what its jobs should take (the run's
/// measured time per job): a lease queued behind another on its worker is not slow, and
/// at a thousand streams copying every lease past 200 ms doubled the work.
const SLOW_FACTOR: f64 = 3.0;

/// The core's settings.
#[derive(Debug, Clone)]
pub struct CoreConfig {
    /// Workers of another determinism domain are refused.
    pub domain: String,
    /// A lease lasts this long without a heartbeat.
    pub lease: Duration,
}

/// A task as workers build it: sent once per stream, then named by its hash.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskSpec {
    pub hash: String,
    pub name: String,
    pub config_toml: String,
}

/// One job as sent: an episode of a genome, with its seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    pub key: JobKey,
    pub seed: u64,
    pub genome: Genome,
}

/// Whether a live lease has taken [`SLOW_FACTOR`] times what its jobs should (the run's
/// measured time per job, over its worker's slots): then an idle stream may copy it.
fn slow(lease: &Lease, runs: &BTreeMap<String, Run>, workers: &WorkerTable, now: Instant) -> bool {
    let slots = workers.get(lease.conn).map_or(1, |w| w.slots.max(1));
    let expected = runs
        .get(&lease.experiment)
        .and_then(|r| r.seconds_per_job)
        .map_or(0.0, |s| s * lease.jobs.len() as f64 / f64::from(slots));
    now.duration_since(lease.started).as_secs_f64() > SLOW_FACTOR * expected
}

/// A batch of jobs for one worker stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    pub lease_id: u64,
    pub experiment_id: String,
    pub generation: u64,
    /// Present the first time this stream sees the task.
    pub task: Option<TaskSpec>,
    pub task_hash: String,
    pub lease_ms: u64,
    pub jobs: Vec<Job>,
}

/// A message for a worker stream.
#[derive(Debug, Clone, PartialEq)]
pub enum ToWorker {
    Assignment(Assignment),
    /// Forget this lease.
    Cancel(u64),
}

/// What a worker says when it connects.
#[derive(Debug, Clone, PartialEq)]
pub struct Hello {
    pub name: String,
    /// Its name and a fingerprint of its token: what the bench remembers.
    pub identity: String,
    pub tasks: Vec<String>,
    pub domain: String,
    pub slots: u32,
}

/// One job's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct JobResult {
    pub key: JobKey,
    pub outcome: Result<Evaluation, String>,
}

/// A worker's answer to a lease.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaseResult {
    pub lease_id: u64,
    pub results: Vec<JobResult>,
}

/// An event for an experiment's watchers.
#[derive(Debug, Clone, PartialEq)]
pub enum RunEvent {
    Generation(GenerationRecord),
    State(RunSummary),
}

/// One store write; the store applies them in the order they are emitted.
#[derive(Debug, Clone, PartialEq)]
pub enum StoreWrite {
    InsertExperiment {
        id: String,
        source: String,
        submitted_unix_ms: i64,
    },
    SetState {
        id: String,
        state: RunState,
    },
    /// Accepted evaluations of one worker message (one transaction).
    Results {
        experiment: String,
        generation: u64,
        rows: Vec<(JobKey, Evaluation)>,
    },
    /// A finished generation; its result rows are dropped in the same transaction.
    FinishGeneration(Box<FinishedGeneration>),
    Bench {
        identity: String,
        reason: String,
    },
    /// The experiment file with a new budget; the experiment runs again.
    Extend {
        id: String,
        source: String,
    },
}

/// A finished generation as stored: its record, the engine state with its fitnesses,
/// its best genome.
#[derive(Debug, Clone, PartialEq)]
pub struct FinishedGeneration {
    pub experiment: String,
    pub record: GenerationRecord,
    pub state_json: String,
    pub best: BestRecord,
}

/// What the core asks its surroundings to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    Send(ConnId, ToWorker),
    /// End a stream with this reason.
    Close(ConnId, String),
    Persist(StoreWrite),
    Publish(String, RunEvent),
    /// Run this closed generation through the engine and hand it back with
    /// [`Core::advanced`].
    Advance(Box<Advance>),
}

/// Why a call was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error("no experiment {0:?}")]
    NotFound(String),
    #[error("determinism domain {theirs:?} differs from the coordinator's {ours:?}")]
    Domain { theirs: String, ours: String },
    #[error("benched: {0}")]
    Benched(String),
    /// A call whose argument is wrong (the text names it).
    #[error("{0}")]
    Invalid(String),
    /// A call the experiment's state does not allow (the text says why).
    #[error("{0}")]
    Precondition(String),
}

/// A run as the store holds it, parsed, for [`Core::restore`].
pub struct RestoredRun {
    pub id: String,
    pub experiment: Experiment,
    /// The generation that was running (the last stored state, advanced once).
    pub population: Population,
    pub state: RunState,
    pub submitted_unix_ms: i64,
    /// Finished generations with their best fitness, in order.
    pub history: Vec<(GenerationRecord, f64)>,
    /// Accepted results of the running generation.
    pub results: Vec<(JobKey, Evaluation)>,
}

/// Counters for the metrics endpoint.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CoreCounters {
    pub leases_expired: u64,
    pub penalties: u64,
    pub jobs_accepted: u64,
}

/// The state machine.
pub struct Core {
    config: CoreConfig,
    runs: BTreeMap<String, Run>,
    workers: WorkerTable,
    leases: LeaseTable,
    next_experiment: u64,
    round_robin: usize,
    effects: Vec<Effect>,
    counters: CoreCounters,
}

impl Core {
    pub fn new(config: CoreConfig) -> Core {
        Core {
            config,
            runs: BTreeMap::new(),
            workers: WorkerTable::default(),
            leases: LeaseTable::default(),
            next_experiment: 1,
            round_robin: 0,
            effects: Vec::new(),
            counters: CoreCounters::default(),
        }
    }

    /// The effects of the calls so far, in order.
    pub fn take_effects(&mut self) -> Vec<Effect> {
        std::mem::take(&mut self.effects)
    }

    // ---------------------------------------------------------------------------------
    // Experiments

    /// Takes a run in: a new one (nothing done yet) or one from the store, with its
    /// finished generations and the accepted results of the running one (which may
    /// complete it). Its jobs are dispatched at once.
    pub fn restore(&mut self, run: RestoredRun, now: Instant) {
        let RestoredRun { id, experiment, population, state, submitted_unix_ms, history, results } = run;
        let mut r = Run::new(id.clone(), experiment, population, submitted_unix_ms, now);
        r.state = state;
        // The restored engine's best genome covers these generations already.
        for (record, best) in history {
            r.record_generation(record, (None, best));
        }
        let running = r.state == RunState::Running;
        let (task, generation) = (r.experiment.experiment.task.clone(), r.open_generation_number());
        self.runs.insert(id.clone(), r);
        if running {
            tracing::info!(experiment = %id, %task, generation, accepted = results.len(), "experiment running");
            let run = self.runs.get_mut(&id).expect("inserted");
            for (key, e) in results {
                if run.open(key) {
                    run.accept(key, e);
                }
            }
            self.maybe_finish_generation(&id, now);
            self.dispatch(now);
        }
    }

    /// Sets the next experiment number (one past the store's highest).
    pub fn set_next_experiment(&mut self, next: u64) {
        self.next_experiment = self.next_experiment.max(next);
    }

    /// Reserves the id of the next experiment (`exp-0001`...).
    pub fn reserve_experiment_id(&mut self) -> String {
        let id = format!("exp-{:04}", self.next_experiment);
        self.next_experiment += 1;
        id
    }

    /// Cancels a running experiment: its queue is emptied and its leases cancelled.
    pub fn cancel(&mut self, id: &str, now: Instant) -> Result<RunSummary, Refusal> {
        let run = self.runs.get_mut(id).ok_or_else(|| Refusal::NotFound(id.to_string()))?;
        if run.state == RunState::Running {
            run.state = RunState::Cancelled;
            run.queue.clear();
            self.end_run(id);
            self.drop_leases(|l| l.experiment == id);
            self.dispatch(now);
        }
        Ok(self.runs[id].summary())
    }

    /// Gives a finished or running run the budget of `extended` (its experiment with a
    /// new `budget.generations`, past the generations done). A finished run opens its next
    /// generation: its engine advanced past its last generation when it closed it (or, in
    /// a restored run, when it was restored), so it runs on exactly as if the budget had
    /// been this from the start.
    pub fn extend(&mut self, id: &str, extended: Experiment, now: Instant) -> Result<RunSummary, Refusal> {
        let run = self.runs.get_mut(id).ok_or_else(|| Refusal::NotFound(id.to_string()))?;
        let done = run.history.len() as u64;
        match &run.state {
            RunState::Running | RunState::Finished => {}
            other => {
                return Err(Refusal::Precondition(format!(
                    "experiment {id} is {}: only a running or finished experiment can be extended",
                    other.as_str()
                )));
            }
        }
        match extended.budget.generations {
            Some(g) if g > done => {}
            g => {
                return Err(Refusal::Invalid(format!(
                    "generations: {} is not past the {done} generations done",
                    g.map_or("none".to_string(), |g| g.to_string())
                )));
            }
        }
        let target = extended.budget.fitness_target;
        if target.zip(run.best_fitness).is_some_and(|(t, f)| f == t || run.better(f, t)) {
            return Err(Refusal::Precondition(format!(
                "experiment {id} reached its budget.fitness_target ({}): more generations would stop at once",
                target.expect("zipped")
            )));
        }
        // A running run may be advancing a closed generation off the core: `advanced`
        // checks the budget it finds then, the new one.
        let reopened = run.state == RunState::Finished;
        run.experiment = extended;
        self.effects
            .push(Effect::Persist(StoreWrite::Extend { id: id.to_string(), source: run.experiment.source.clone() }));
        if reopened {
            run.state = RunState::Running;
            run.open_generation(now);
            let generations = run.experiment.budget.generations;
            tracing::info!(experiment = id, done, generations, "experiment extended");
            self.effects.push(Effect::Publish(id.to_string(), RunEvent::State(run.summary())));
        }
        self.dispatch(now);
        Ok(self.runs[id].summary())
    }

    /// Stores and announces a run's new, final state.
    fn end_run(&mut self, id: &str) {
        let run = &self.runs[id];
        tracing::info!(experiment = id, state = run.state.as_str(), "experiment ended");
        self.effects.push(Effect::Persist(StoreWrite::SetState { id: id.to_string(), state: run.state.clone() }));
        self.effects.push(Effect::Publish(id.to_string(), RunEvent::State(run.summary())));
    }

    /// Removes the leases matching `f`, telling the live ones' owners to forget them.
    fn drop_leases(&mut self, f: impl Fn(&Lease) -> bool) {
        for id in self.leases.ids_where(f) {
            if let Some(l) = self.leases.remove(id)
                && !l.expired
                && self.workers.get(l.conn).is_some()
            {
                self.effects.push(Effect::Send(l.conn, ToWorker::Cancel(id)));
            }
        }
    }

    // ---------------------------------------------------------------------------------
    // Workers

    /// A worker stream opened with this hello.
    pub fn hello(&mut self, conn: ConnId, hello: Hello, _now: Instant) -> Result<(), Refusal> {
        if hello.domain != self.config.domain {
            return Err(Refusal::Domain { theirs: hello.domain, ours: self.config.domain.clone() });
        }
        if let Some(reason) = self.workers.bench_reason(&hello.identity) {
            return Err(Refusal::Benched(reason.to_string()));
        }
        tracing::info!(worker = %hello.name, slots = hello.slots, "worker connected");
        self.workers.insert(
            conn,
            Worker {
                identity: hello.identity,
                name: hello.name,
                credit: 0,
                slots: hello.slots.max(1),
                tasks: hello.tasks.into_iter().collect(),
                seen_tasks: Default::default(),
                draining: false,
            },
        );
        Ok(())
    }

    /// A stream has `slots` more free assignment slots.
    pub fn credit(&mut self, conn: ConnId, slots: u32, now: Instant) {
        if let Some(w) = self.workers.get_mut(conn) {
            w.credit = w.credit.saturating_add(slots).min(MAX_CREDIT);
        }
        self.dispatch(now);
    }

    /// A stream still works on these leases: their deadlines move on.
    pub fn heartbeat(&mut self, conn: ConnId, lease_ids: &[u64], now: Instant) {
        self.leases.renew(conn, lease_ids, now + self.config.lease);
    }

    /// A stream takes no new work.
    pub fn draining(&mut self, conn: ConnId) {
        if let Some(w) = self.workers.get_mut(conn) {
            w.draining = true;
        }
    }

    /// A stream closed: its live leases are lost (their jobs go back to the queue).
    pub fn disconnect(&mut self, conn: ConnId, now: Instant) {
        self.drop_stream(conn, true, now);
    }

    /// Forgets a stream and loses its live leases (`crashed`: it closed on its own, so a
    /// single job it held may be what killed it); its tombstones were lost on expiry.
    fn drop_stream(&mut self, conn: ConnId, crashed: bool, now: Instant) {
        if let Some(w) = self.workers.remove(conn) {
            tracing::info!(worker = %w.name, "worker disconnected");
        }
        for id in self.leases.ids_where(|l| l.conn == conn) {
            if let Some(lease) = self.leases.remove(id)
                && !lease.expired
            {
                self.lose(lease, crashed);
            }
        }
        self.finish_complete_generations(now);
        self.dispatch(now);
    }

    /// Benches identities from the store at start-up.
    pub fn restore_bench(&mut self, identity: &str, reason: &str) {
        self.workers.bench(identity, reason);
    }

    /// Benches an identity: stored, logged, its streams closed, its live leases lost.
    fn bench(&mut self, identity: &str, reason: String, now: Instant) {
        if self.workers.bench_reason(identity).is_some() {
            return;
        }
        tracing::error!(worker = identity, %reason, "BENCHED: the worker gets no more work");
        self.effects
            .push(Effect::Persist(StoreWrite::Bench { identity: identity.to_string(), reason: reason.clone() }));
        for conn in self.workers.bench(identity, &reason) {
            self.effects.push(Effect::Close(conn, format!("benched: {reason}")));
            self.drop_stream(conn, false, now);
        }
    }

    /// The time passed: leases past their deadline expire, and idle streams may now copy
    /// a lease that has grown slow.
    pub fn tick(&mut self, now: Instant) {
        let expired = self.leases.expire(now);
        let mut streaks = Vec::new();
        for id in &expired {
            let lease = self.leases.get(*id).expect("just expired").clone();
            tracing::warn!(lease = id, worker = %lease.identity, "lease expired; its jobs are re-queued");
            self.counters.leases_expired += 1;
            streaks.push((lease.identity.clone(), self.workers.count_expiry(&lease.identity)));
            self.lose(lease, false);
        }
        // Benched only once every expired lease is lost: a bench drops the leases it holds.
        for (identity, streak) in streaks {
            if streak >= EXPIRY_STREAK {
                self.bench(&identity, format!("{streak} of its leases in a row expired"), now);
            }
        }
        if !expired.is_empty() {
            self.finish_complete_generations(now);
        }
        self.dispatch(now);
    }

    /// A lease's jobs came back without answers. When its stream closed (`crashed`) with a
    /// single job in it, that job failed on the lease's worker: the job may be what killed
    /// it. Otherwise (a larger batch, or an expired lease: the worker may only be slow or
    /// stopped) no job is blamed, but the jobs become suspects, sent one per lease from
    /// now on and not back to that worker while another can take them.
    fn lose(&mut self, lease: Lease, crashed: bool) {
        let Some(run) = self.runs.get_mut(&lease.experiment) else { return };
        if run.open_generation_number() != Some(lease.generation) {
            return;
        }
        let open: Vec<JobKey> = lease.jobs.iter().copied().filter(|&k| run.open(k)).collect();
        if crashed && lease.jobs.len() == 1 {
            if let Some(&key) = open.first() {
                let mut rows = Vec::new();
                self.fail(&lease.experiment, key, &lease.identity, "the worker's stream closed during it", &mut rows);
                self.persist_results(&lease.experiment, lease.generation, rows);
            }
            return;
        }
        for key in open {
            run.failures.entry(key).or_default().lost_on.insert(lease.identity.clone());
            run.requeue(key);
        }
    }

    /// A job failed on `identity`: re-queued, or given the penalty once it failed on
    /// `max_attempts` distinct workers or on every worker that could take it.
    fn fail(&mut self, run_id: &str, key: JobKey, identity: &str, why: &str, rows: &mut Vec<(JobKey, Evaluation)>) {
        let serving = {
            let run = &self.runs[run_id];
            self.workers.identities_serving(&run.experiment.experiment.task)
        };
        let run = self.runs.get_mut(run_id).expect("caller checked");
        let generation = run.open_generation_number();
        let f = run.failures.entry(key).or_default();
        f.failed_on.insert(identity.to_string());
        let max = run.experiment.evaluation.max_attempts as usize;
        // With no worker left to try, the job waits for one rather than taking the penalty.
        let everyone = !serving.is_empty() && serving.iter().all(|i| f.failed_on.contains(i));
        if f.failed_on.len() >= max || everyone {
            tracing::warn!(
                experiment = run_id,
                generation,
                genome = key.genome_id,
                episode = key.episode,
                reason = why,
                workers = f.failed_on.len(),
                "the job failed on every attempt: it gets the penalty fitness"
            );
            let penalty = Evaluation::new(run.experiment.evaluation.penalty_fitness, false);
            run.accept(key, penalty.clone());
            rows.push((key, penalty));
            self.counters.penalties += 1;
        } else {
            tracing::info!(
                experiment = run_id,
                genome = key.genome_id,
                episode = key.episode,
                reason = why,
                "evaluation failed; re-queued"
            );
            run.requeue(key);
        }
    }

    fn persist_results(&mut self, experiment: &str, generation: u64, rows: Vec<(JobKey, Evaluation)>) {
        if !rows.is_empty() {
            self.effects.push(Effect::Persist(StoreWrite::Results {
                experiment: experiment.to_string(),
                generation,
                rows,
            }));
        }
    }

    /// A worker's answer to one of its leases.
    pub fn result(&mut self, conn: ConnId, result: LeaseResult, now: Instant) {
        let Some(identity) = self.workers.get(conn).map(|w| w.identity.clone()) else { return };
        let Some(lease) = self.leases.get(result.lease_id) else {
            tracing::debug!(lease = result.lease_id, "result for an unknown or finished lease");
            return;
        };
        if lease.conn != conn {
            let reason = format!("sent results for lease {}, which another worker holds", result.lease_id);
            self.bench(&identity, reason, now);
            return;
        }
        if result.results.len() > lease.jobs.len() {
            let reason = format!("sent {} results for a lease of {} jobs", result.results.len(), lease.jobs.len());
            self.bench(&identity, reason, now);
            return;
        }
        let lease = self.leases.remove(result.lease_id).expect("checked");
        let (run_id, generation) = (lease.experiment.clone(), lease.generation);
        let Some(run) = self.runs.get_mut(&run_id) else { return };
        if run.open_generation_number() != Some(generation) || run.state != RunState::Running {
            return; // a late answer for a closed generation
        }
        if !lease.expired && !result.results.is_empty() {
            let slots = self.workers.get(conn).map_or(1.0, |w| f64::from(w.slots.max(1)));
            let per = now.duration_since(lease.started).as_secs_f64() / result.results.len() as f64 * slots;
            run.seconds_per_job = Some(run.seconds_per_job.map_or(per, |s| 0.7 * s + 0.3 * per));
        }
        let mut rows = Vec::new();
        let (mut ok, mut failed) = (0, 0);
        let mut answered = std::collections::BTreeSet::new();
        for r in result.results {
            if !lease.jobs.contains(&r.key) || !answered.insert(r.key) {
                continue; // not a job of this lease, or answered twice in one message
            }
            let run = self.runs.get_mut(&run_id).expect("present");
            let outcome = match r.outcome {
                Ok(e) if !e.fitness.is_finite() => Err(format!("non-finite fitness {}", e.fitness)),
                Ok(e) if e.metrics.values().any(|v| !v.is_finite()) => Err("a non-finite metric".to_string()),
                other => other,
            };
            if let Some(previous) = run.accepted.get(&r.key) {
                match outcome {
                    Ok(e) if !runs::same_bits(previous, &e) => {
                        let reason = format!(
                            "its result for genome {} episode {} of {run_id} generation {generation} differs from an accepted one",
                            r.key.genome_id, r.key.episode
                        );
                        self.persist_results(&run_id, generation, std::mem::take(&mut rows));
                        self.bench(&identity, reason, now);
                        return;
                    }
                    Ok(_) => ok += 1,
                    Err(_) => {}
                }
                continue;
            }
            if !run.open(r.key) {
                continue;
            }
            match outcome {
                Ok(e) => {
                    run.accept(r.key, e.clone());
                    rows.push((r.key, e));
                    ok += 1;
                    self.counters.jobs_accepted += 1;
                }
                Err(reason) => {
                    failed += 1;
                    self.fail(&run_id, r.key, &identity, &reason, &mut rows);
                }
            }
        }
        // Jobs of the lease the worker did not answer failed on it.
        for key in lease.jobs.iter().copied().filter(|k| !answered.contains(k)) {
            if self.runs[&run_id].open(key) {
                failed += 1;
                self.fail(&run_id, key, &identity, "missing from the worker's result", &mut rows);
            }
        }
        self.persist_results(&run_id, generation, rows);
        self.workers.count(&identity, ok, failed);
        if failed > 0 && self.workers.fails_far_more(&identity, FAILURE_RULE) {
            let r = self.workers.record(&identity);
            let reason =
                format!("{} of its {} answers were failures, far more than other workers'", r.failed, r.ok + r.failed);
            self.bench(&identity, reason, now);
        }
        self.maybe_finish_generation(&run_id, now);
        self.dispatch(now);
    }

    // ---------------------------------------------------------------------------------
    // Generations

    fn finish_complete_generations(&mut self, now: Instant) {
        let ids: Vec<String> = self.runs.keys().cloned().collect();
        for id in ids {
            self.maybe_finish_generation(&id, now);
        }
    }

    /// Closes the generation of `run_id` if every genome has its fitness: its engine goes
    /// out as an [`Advance`] (the run has no open job until [`Core::advanced`]), and its
    /// leases (speculative copies, tombstones) are done.
    fn maybe_finish_generation(&mut self, run_id: &str, now: Instant) {
        let Some(run) = self.runs.get_mut(run_id) else { return };
        let Some(population) = run.population.as_ref() else { return };
        // Every genome told to the engine has its evaluation here: fewer evaluations than
        // members is the cheap answer to "not complete" on every result but the last.
        if run.state != RunState::Running
            || run.evaluations.len() < population.members().len()
            || !population.is_complete()
        {
            return;
        }
        let closed = population.generation();
        let advance = Advance {
            experiment: run_id.to_string(),
            task: run.experiment.experiment.task.clone(),
            population: run.population.take().expect("checked"),
            evaluations: std::mem::take(&mut run.evaluations),
            accepted: std::mem::take(&mut run.accepted),
            episodes: run.episodes(),
            wall_seconds: now.duration_since(run.generation_started).as_secs_f64(),
        };
        run.queue.clear();
        run.failures.clear();
        self.effects.push(Effect::Advance(Box::new(advance)));
        self.drop_leases(|l| l.experiment == run_id && l.generation == closed);
    }

    /// A generation's [`Advance`] is done: the closed generation is stored and published
    /// (also when the run was cancelled meanwhile: it did finish), then the budget is
    /// checked and the next generation opened.
    pub fn advanced(&mut self, done: Advanced, now: Instant) {
        let Some(run) = self.runs.get_mut(&done.experiment) else { return };
        let Advanced { experiment: run_id, population, finished, outcome } = done;
        run.population = Some(population);
        if let Ok(closed) = finished {
            let fitness = closed.best_record.fitness;
            self.effects.push(Effect::Persist(StoreWrite::FinishGeneration(Box::new(FinishedGeneration {
                experiment: run_id.clone(),
                record: closed.record.clone(),
                state_json: closed.state_json,
                best: closed.best_record,
            }))));
            self.effects.push(Effect::Publish(run_id.clone(), RunEvent::Generation(closed.record.clone())));
            run.record_generation(closed.record, (Some(closed.best), fitness));
        }
        if run.state != RunState::Running {
            return;
        }
        let ended = if let Err(why) = outcome {
            run.state = RunState::Failed(why);
            true
        } else if run.budget_reached() {
            run.state = RunState::Finished;
            true
        } else {
            run.open_generation(now);
            false
        };
        if ended {
            self.end_run(&run_id);
        }
        self.dispatch(now);
    }

    // ---------------------------------------------------------------------------------
    // Dispatch

    /// Hands queued jobs to streams with credit, fairly across experiments; when no queue
    /// has work for a stream, copies the oldest slow lease to it.
    fn dispatch(&mut self, now: Instant) {
        // A stream that could take nothing is not asked again in this call.
        let mut passed = std::collections::BTreeSet::new();
        loop {
            // Nothing queued and no lease old enough to copy: no stream can get anything.
            // Said once here, not found out stream by stream: with a thousand idle streams
            // at a generation's end that search cost a thousand lease scans per event.
            let queued = self.runs.values().any(|r| r.state == RunState::Running && !r.queue.is_empty());
            let (runs, workers) = (&self.runs, &self.workers);
            if !queued && self.leases.oldest_uncopied(now, SPECULATE_AFTER, |l| slow(l, runs, workers, now)).is_none() {
                return;
            }
            let Some(conn) = self
                .workers
                .active()
                .filter(|(c, w)| w.credit > 0 && !passed.contains(c))
                .max_by_key(|(c, w)| (w.credit, std::cmp::Reverse(*c)))
                .map(|(c, _)| c)
            else {
                return;
            };
            let worker = self.workers.get(conn).expect("listed");
            let runs: Vec<String> = self
                .runs
                .values()
                .filter(|r| r.state == RunState::Running && !r.queue.is_empty())
                .filter(|r| worker.tasks.contains(&r.experiment.experiment.task))
                .map(|r| r.id.clone())
                .collect();
            if runs.is_empty() {
                self.speculate(conn, now);
                passed.insert(conn);
                continue;
            }
            self.round_robin = self.round_robin.wrapping_add(1);
            let mut sent = false;
            for k in 0..runs.len() {
                let run_id = &runs[(self.round_robin + k) % runs.len()];
                let jobs = self.take_jobs(conn, run_id);
                if !jobs.is_empty() {
                    self.send_lease(conn, run_id, jobs, false, now);
                    sent = true;
                    break;
                }
            }
            if !sent {
                passed.insert(conn);
            }
        }
    }

    /// Pops a batch of jobs of `run_id` for stream `conn`: sized to about
    /// [`BATCH_SECONDS`] of its work and at most a fair share; a suspect job goes alone;
    /// jobs this worker failed or lost stay queued while another worker can take them.
    fn take_jobs(&mut self, conn: ConnId, run_id: &str) -> Vec<JobKey> {
        let active = self.workers.active().count().max(1);
        let worker = self.workers.get(conn).expect("connected");
        let identity = worker.identity.clone();
        let slots = f64::from(worker.slots.max(1));
        let run = &self.runs[run_id];
        // Who else could take a job matters only for jobs that failed somewhere (rare):
        // asked for then, not for every batch (a thousand streams made it the hot spot).
        let mut serving: Option<std::collections::BTreeSet<String>> = None;
        let workers = &self.workers;
        let task = run.experiment.experiment.task.clone();
        let by_time = run.seconds_per_job.map_or(slots, |s| (BATCH_SECONDS * slots / s.max(1e-7)).max(1.0));
        let fair = (run.job_count() as f64 / (2 * active) as f64).ceil().max(1.0);
        let size = (by_time.min(fair).min(MAX_LEASE_JOBS as f64) as usize).max(1);
        let run = self.runs.get_mut(run_id).expect("listed");
        let mut jobs = Vec::with_capacity(size);
        let mut skipped = VecDeque::new();
        while jobs.len() < size
            && let Some(key) = run.queue.pop_front()
        {
            if !run.open(key) {
                continue;
            }
            let failures = run.failures.get(&key);
            let mut someone_else = |f: &runs::JobFailures| {
                serving.get_or_insert_with(|| workers.identities_serving(&task)).iter().any(|i| !f.avoids(i))
            };
            if failures.is_some_and(|f| f.avoids(&identity) && someone_else(f)) {
                skipped.push_back(key);
                continue;
            }
            if failures.is_some_and(runs::JobFailures::suspect) {
                if jobs.is_empty() {
                    jobs.push(key);
                } else {
                    skipped.push_front(key);
                }
                break;
            }
            jobs.push(key);
        }
        // What was skipped goes back to the front, in its order.
        while let Some(key) = skipped.pop_back() {
            run.queue.push_front(key);
        }
        jobs
    }

    /// Sends a copy of the oldest slow live lease of another stream to an idle one.
    fn speculate(&mut self, conn: ConnId, now: Instant) {
        let worker = self.workers.get(conn).expect("connected");
        let (runs, workers) = (&self.runs, &self.workers);
        let candidate = self.leases.oldest_uncopied(now, SPECULATE_AFTER, |l| {
            l.conn != conn
                && l.identity != worker.identity
                && runs.get(&l.experiment).is_some_and(|r| worker.tasks.contains(&r.experiment.experiment.task))
                && slow(l, runs, workers, now)
        });
        let Some(lid) = candidate else { return };
        let lease = self.leases.get_mut(lid).expect("listed");
        lease.copied = true;
        let (run_id, jobs) = (lease.experiment.clone(), lease.jobs.clone());
        let run = &self.runs[&run_id];
        let open: Vec<JobKey> = jobs.into_iter().filter(|&k| run.open(k)).collect();
        if !open.is_empty() {
            tracing::debug!(lease = lid, worker = conn, "speculative copy of a slow lease");
            self.send_lease(conn, &run_id, open, true, now);
        }
    }

    fn send_lease(&mut self, conn: ConnId, run_id: &str, keys: Vec<JobKey>, copied: bool, now: Instant) {
        let run = &self.runs[run_id];
        let worker = self.workers.get_mut(conn).expect("connected");
        let population = run.population.as_ref().expect("jobs are sent only of an open generation");
        let generation = population.generation();
        let (seed, evaluation) = (run.experiment.experiment.seed, &run.experiment.evaluation);
        let jobs = keys
            .iter()
            .filter_map(|&key| {
                let m = population.member(key.genome_id)?;
                let seed = evaluation.episode_seed(seed, generation, key.genome_id, key.episode);
                Some(Job { key, seed, genome: m.genome.clone() })
            })
            .collect();
        let task = worker.seen_tasks.insert(run.task_hash.clone()).then(|| TaskSpec {
            hash: run.task_hash.clone(),
            name: run.experiment.experiment.task.clone(),
            config_toml: run.task_toml.clone(),
        });
        worker.credit -= 1;
        let lease_id = self.leases.insert(Lease {
            conn,
            identity: worker.identity.clone(),
            experiment: run_id.to_string(),
            generation,
            jobs: keys,
            started: now,
            deadline: now + self.config.lease,
            copied,
            expired: false,
        });
        self.effects.push(Effect::Send(
            conn,
            ToWorker::Assignment(Assignment {
                lease_id,
                experiment_id: run_id.to_string(),
                generation,
                task,
                task_hash: run.task_hash.clone(),
                lease_ms: self.config.lease.as_millis() as u64,
                jobs,
            }),
        ));
    }

    // ---------------------------------------------------------------------------------
    // Reads

    pub fn run(&self, id: &str) -> Option<&Run> {
        self.runs.get(id)
    }

    pub fn runs(&self) -> impl Iterator<Item = &Run> {
        self.runs.values()
    }

    /// Connected streams, benched identities, live leases, and counters.
    pub fn status(&self) -> CoreStatus {
        CoreStatus {
            workers: self.workers.len(),
            benched: self.workers.benched().clone(),
            leases: self.leases.live_count(),
            queued: self.runs.values().filter(|r| r.state == RunState::Running).map(|r| r.queue.len()).sum(),
            counters: self.counters.clone(),
        }
    }

    pub fn config(&self) -> &CoreConfig {
        &self.config
    }
}

/// What the core can say about itself.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CoreStatus {
    pub workers: usize,
    pub benched: BTreeMap<String, String>,
    pub leases: usize,
    pub queued: usize,
    pub counters: CoreCounters,
}

#[cfg(test)]
mod tests;

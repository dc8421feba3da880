//! The gRPC edge: the two services' handlers around the [`Core`], the effect executor,
//! and the start-up loader.
//!
//! Each handler turns a message into a core event under one std mutex, then carries out
//! the core's effects before letting go: messages onto worker streams (unbounded
//! channels), store writes onto the [`StoreWriter`]'s queue, events onto the watchers'
//! broadcast channels. None of these blocks, so the lock is held for microseconds; the
//! disk is written on the store's own thread. The engine's work is done without the lock,
//! on blocking threads: parsing an experiment, building (or, at start-up, restoring) its
//! population, and closing each generation (an [`Advance`] effect, whose outcome comes
//! back as an event).
//!
//! Proto messages exist only here: the core speaks its own types.

use crate::core::{
    self, Advance, Assignment, ConnId, Core, CoreConfig, Effect, Hello, JobKey, JobResult, LeaseResult, Refusal,
    RestoredRun, RunEvent, RunState, RunSummary, StoreWrite, ToWorker,
};
use crate::experiment::Experiment;
use crate::records::GenerationRecord;
use crate::store::{Store, StoreWriter};
use neatwalk_neat::Population;
use neatwalk_proto::genome_to_proto;
use neatwalk_proto::v1::{self, coordinator_message, experiment_event, genome_result, worker_message};
use neatwalk_shared::Evaluation;
use std::collections::BTreeMap;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc};
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

/// A lease lasts this long without a heartbeat (default; `serve --lease-ms`).
pub const DEFAULT_LEASE: Duration = Duration::from_secs(10);
/// Largest experiment file accepted (the seed population travels inside it).
pub const MAX_EXPERIMENT_BYTES: usize = 32 * 1024 * 1024;
/// How often leases are checked for expiry.
const TICK: Duration = Duration::from_millis(50);

type WorkerTx = mpsc::UnboundedSender<Result<v1::CoordinatorMessage, Status>>;

/// What the lock guards: the core and the channels its effects go to.
struct State {
    core: Core,
    streams: BTreeMap<ConnId, WorkerTx>,
    watchers: BTreeMap<String, broadcast::Sender<v1::ExperimentEvent>>,
    /// Stored experiments that cannot run (they no longer parse, or building their first
    /// population failed): listed, never run.
    broken: BTreeMap<String, v1::Experiment>,
    /// Accepted and stored experiments whose first population is still being built (off
    /// the runtime: a large population takes seconds to speciate), as they are shown.
    starting: BTreeMap<String, v1::Experiment>,
    next_conn: ConnId,
}

impl State {
    /// Carries out the core's effects, in order, except the engine's work: the closed
    /// generations to advance are returned, to be run once the lock is let go.
    #[must_use = "the generations to advance must be run"]
    fn run_effects(&mut self, store: &StoreWriter) -> Vec<Advance> {
        let mut advances = Vec::new();
        for effect in self.core.take_effects() {
            match effect {
                Effect::Send(conn, message) => {
                    if let Some(tx) = self.streams.get(&conn) {
                        // A closed stream's reader reports the disconnect; nothing to do here.
                        let _ = tx.send(Ok(to_worker_proto(message)));
                    }
                }
                Effect::Close(conn, reason) => {
                    if let Some(tx) = self.streams.remove(&conn) {
                        let _ = tx.send(Err(Status::failed_precondition(reason)));
                    }
                }
                Effect::Persist(write) => store.write(write),
                Effect::Publish(id, event) => {
                    if let Some(tx) = self.watchers.get(&id) {
                        let _ = tx.send(event_proto(event));
                    }
                }
                Effect::Advance(advance) => advances.push(*advance),
            }
        }
        advances
    }

    fn watcher(&mut self, id: &str) -> broadcast::Receiver<v1::ExperimentEvent> {
        self.watchers.entry(id.to_string()).or_insert_with(|| broadcast::channel(1024).0).subscribe()
    }
}

struct Shared {
    state: Mutex<State>,
    store: StoreWriter,
    /// Where a submitted experiment's relative `task.urdf` is read from (`--data`).
    urdf_base: std::path::PathBuf,
    /// First populations being built at once. A submit answers before its population
    /// exists, so without a bound a client could queue any number of 100,000-genome builds
    /// on the blocking pool; with it they wait their turn and the cores stay available.
    builds: Arc<tokio::sync::Semaphore>,
}

/// First populations built at once (see `Shared::builds`).
const CONCURRENT_BUILDS: usize = 2;

/// The coordinator: cheap to clone, shared by both services and the ticker.
#[derive(Clone)]
pub struct Coordinator {
    shared: Arc<Shared>,
}

fn now_unix_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}

/// The first `max` characters of untrusted text, for error messages.
pub fn clip(s: &str, max: usize) -> String {
    if s.chars().count() <= max { s.to_string() } else { format!("{}...", s.chars().take(max).collect::<String>()) }
}

/// Why a submission was refused.
pub fn invalid(e: impl std::fmt::Display) -> Status {
    Status::invalid_argument(clip(&e.to_string(), 2000))
}

impl Coordinator {
    /// Reads the store once and resumes every experiment exactly where it stopped. The
    /// stored runs are listed at once; their engines are rebuilt off the runtime, as a
    /// submission's is, so serving starts before a large population is back. A stored row
    /// that does not parse marks its experiment failed with the reason. Call it within a
    /// tokio runtime.
    pub fn open(
        store: Store,
        domain: String,
        lease: Duration,
        urdf_base: &std::path::Path,
    ) -> anyhow::Result<Coordinator> {
        let mut stored = store.load()?;
        let writer = StoreWriter::spawn(store);
        let mut core = Core::new(CoreConfig { domain, lease });
        core.set_next_experiment(stored.next_seq);
        for (identity, reason) in &stored.benched {
            core.restore_bench(identity, reason);
        }
        let mut broken = BTreeMap::new();
        let mut resumed = Vec::new();
        for e in stored.experiments {
            let generations = stored.generations.remove(&e.id).unwrap_or_default();
            let experiment = match Experiment::parse(&e.source) {
                Ok(x) => x,
                Err(err) => {
                    let reason = format!("the stored experiment no longer parses: {err}");
                    tracing::error!(experiment = %e.id, %reason);
                    writer.write(StoreWrite::SetState { id: e.id.clone(), state: RunState::Failed(reason.clone()) });
                    broken.insert(
                        e.id.clone(),
                        v1::Experiment {
                            experiment_id: e.id.clone(),
                            state: v1::ExperimentState::Failed as i32,
                            generations_done: generations.len() as u64,
                            error: reason,
                            experiment_toml: e.source.clone(),
                            submitted_unix_ms: e.submitted_unix_ms,
                            ..Default::default()
                        },
                    );
                    continue;
                }
            };
            let mut state = e.state.clone();
            let mut history = Vec::new();
            for g in &generations {
                match (&g.record, &g.best) {
                    (Ok(r), Ok(b)) => history.push((r.clone(), b.fitness)),
                    (Err(why), _) | (_, Err(why)) => {
                        corrupt(&e.id, why.clone(), &mut state);
                        break;
                    }
                }
            }
            let mut results = Vec::new();
            for (_, r) in stored.results.remove(&e.id).into_iter().flatten() {
                match r {
                    Ok(job) => results.push(job),
                    Err(why) => corrupt(&e.id, why, &mut state),
                }
            }
            let direction = experiment.neat.fitness_direction;
            let shown = RunSummary {
                id: e.id.clone(),
                name: experiment.experiment.name.clone(),
                task: experiment.experiment.task.clone(),
                state: state.clone(),
                generations_done: history.len() as u64,
                generations_budget: experiment.budget.generations.unwrap_or(0),
                best_fitness: history.iter().map(|h| h.1).reduce(|b, f| if direction.better(f, b) { f } else { b }),
                source: e.source.clone(),
                submitted_unix_ms: e.submitted_unix_ms,
            };
            let last_state = stored.last_states.remove(&e.id);
            let (id, stored_state, submitted_unix_ms) = (e.id, e.state, e.submitted_unix_ms);
            let build = move || {
                let mut state = state;
                let population = match last_state {
                    None => experiment.first_population(),
                    Some((generation, json)) => match Population::from_json(&json) {
                        Ok(mut p) if p.generation() == generation => {
                            if let Err(err) = p.advance() {
                                corrupt(&id, err.to_string(), &mut state);
                            }
                            p
                        }
                        _ => {
                            let why = format!("the engine state of generation {generation} is corrupt");
                            corrupt(&id, why, &mut state);
                            experiment.first_population()
                        }
                    },
                };
                RestoredRun { id, experiment, population, state, submitted_unix_ms, history, results }
            };
            resumed.push((shown, stored_state, build));
        }
        let coordinator = Coordinator {
            shared: Arc::new(Shared {
                state: Mutex::new(State {
                    core,
                    streams: BTreeMap::new(),
                    watchers: BTreeMap::new(),
                    broken,
                    starting: BTreeMap::new(),
                    next_conn: 1,
                }),
                store: writer,
                urdf_base: urdf_base.to_path_buf(),
                builds: Arc::new(tokio::sync::Semaphore::new(CONCURRENT_BUILDS)),
            }),
        };
        for (shown, stored_state, build) in resumed {
            coordinator.start_in_background(shown, stored_state, build);
        }
        Ok(coordinator)
    }

    /// Shows `shown` at once and builds its run's engine on a blocking thread (at most
    /// [`CONCURRENT_BUILDS`] at once), then hands the run to the core. A cancel meanwhile
    /// is honoured: the run joins cancelled and no worker sees a job of it. When the built
    /// run's state differs from `stored` (a corrupt row found while building), the new
    /// state is stored.
    fn start_in_background(
        &self,
        shown: RunSummary,
        stored: RunState,
        build: impl FnOnce() -> RestoredRun + Send + 'static,
    ) {
        self.lock().starting.insert(shown.id.clone(), summary_proto(&shown));
        let me = self.clone();
        tokio::spawn(async move {
            // The semaphore is never closed, so the permit always comes.
            let permit = me.shared.builds.clone().acquire_owned().await;
            let built = tokio::task::spawn_blocking(move || {
                let _permit = permit;
                build()
            })
            .await;
            let mut state = me.lock();
            let cancelled =
                state.starting.remove(&shown.id).is_some_and(|e| e.state == v1::ExperimentState::Cancelled as i32);
            match built {
                Ok(mut run) => {
                    if cancelled {
                        run.state = RunState::Cancelled;
                    } else if run.state != stored {
                        me.shared.store.write(StoreWrite::SetState { id: run.id.clone(), state: run.state.clone() });
                    }
                    state.core.restore(run, Instant::now());
                }
                Err(e) => {
                    let why = format!("building the engine failed: {e}");
                    tracing::error!(experiment = %shown.id, error = %why, "experiment failed");
                    let failed = RunState::Failed(why);
                    me.shared.store.write(StoreWrite::SetState { id: shown.id.clone(), state: failed.clone() });
                    state.broken.insert(shown.id.clone(), summary_proto(&RunSummary { state: failed, ..shown }));
                }
            }
            me.carry_out(state);
        });
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.shared.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs `f` on the core with the time, then carries out its effects.
    fn event<T>(&self, f: impl FnOnce(&mut Core, Instant) -> T) -> T {
        let mut state = self.lock();
        let out = f(&mut state.core, Instant::now());
        self.carry_out(state);
        out
    }

    /// Carries out the core's effects, lets go of the lock, then closes the generations
    /// to advance, each on a blocking thread, handing each back to the core when done.
    fn carry_out(&self, mut state: std::sync::MutexGuard<'_, State>) {
        let advances = state.run_effects(&self.shared.store);
        drop(state);
        for advance in advances {
            let me = self.clone();
            tokio::task::spawn_blocking(move || {
                let done = advance.run();
                me.event(|core, now| core.advanced(done, now));
            });
        }
    }

    /// Checks the lease deadlines every `TICK` until `stop` resolves.
    pub fn spawn_ticker(&self, stop: impl std::future::Future<Output = ()> + Send + 'static) {
        let me = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(TICK);
            tokio::pin!(stop);
            loop {
                tokio::select! {
                    _ = tick.tick() => me.event(|core, now| core.tick(now)),
                    _ = &mut stop => return,
                }
            }
        });
    }

    /// Validates and stores an experiment, and starts it as soon as its first population is
    /// built; returns its id once it is stored (the population is built off the runtime,
    /// so a submit takes milliseconds whatever the population size).
    pub async fn submit(&self, source: String) -> Result<String, Status> {
        if source.len() > MAX_EXPERIMENT_BYTES {
            return Err(Status::invalid_argument(format!(
                "experiment_toml: {} bytes, more than the {MAX_EXPERIMENT_BYTES} accepted",
                source.len()
            )));
        }
        let base = self.shared.urdf_base.clone();
        let (source, experiment) = tokio::task::spawn_blocking(move || {
            let source = crate::experiment::with_urdf_inlined(&source, crate::experiment::UrdfSource::Confined(&base))
                .map_err(invalid)?;
            let experiment = Experiment::parse(&source).map_err(invalid)?;
            Ok::<_, Status>((source, experiment))
        })
        .await
        .map_err(|e| Status::internal(format!("submit: {e}")))??;
        let id = self.lock().core.reserve_experiment_id();
        let submitted = now_unix_ms();
        self.shared
            .store
            .write_now(StoreWrite::InsertExperiment {
                id: id.clone(),
                source: source.clone(),
                submitted_unix_ms: submitted,
            })
            .await
            .map_err(|e| Status::internal(format!("the store refused the experiment: {e}")))?;
        let shown = RunSummary {
            id: id.clone(),
            name: experiment.experiment.name.clone(),
            task: experiment.experiment.task.clone(),
            state: RunState::Running,
            generations_done: 0,
            generations_budget: experiment.budget.generations.unwrap_or(0),
            best_fitness: None,
            source,
            submitted_unix_ms: submitted,
        };
        let run_id = id.clone();
        self.start_in_background(shown, RunState::Running, move || RestoredRun {
            id: run_id,
            population: experiment.first_population(),
            experiment,
            state: RunState::Running,
            submitted_unix_ms: submitted,
            history: Vec::new(),
            results: Vec::new(),
        });
        Ok(id)
    }

    /// Waits while an experiment's first population is being built; `NOT_FOUND` if there
    /// is no such experiment. Calls that need the run itself (watch) wait here.
    async fn started(&self, id: &str) -> Result<(), Status> {
        loop {
            {
                let state = self.lock();
                if state.core.run(id).is_some() || state.broken.contains_key(id) {
                    return Ok(());
                }
                if !state.starting.contains_key(id) {
                    return Err(not_found(id));
                }
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// Summary of an experiment.
    pub fn get(&self, id: &str) -> Result<v1::Experiment, Status> {
        let state = self.lock();
        match state.core.run(id) {
            Some(run) => Ok(summary_proto(&run.summary())),
            None => state.starting.get(id).or_else(|| state.broken.get(id)).cloned().ok_or_else(|| not_found(id)),
        }
    }

    /// Waits until every store write queued so far is on disk. A run's end is visible in
    /// memory as soon as the core decides it, its last writes a moment later: whoever is
    /// told "finished" waits for this first, so a results folder read from the store then
    /// has every generation.
    async fn settled(&self) {
        let _ = self.shared.store.read(|_| ()).await;
    }

    /// The core's own account (workers, bench, leases, counters) and the store's.
    pub fn status(&self) -> (core::CoreStatus, crate::store::WriterStats) {
        (self.lock().core.status(), self.shared.store.stats())
    }
}

/// Marks a stored run failed because a row of it is corrupt (an earlier failure stays).
fn corrupt(id: &str, why: String, state: &mut RunState) {
    if !matches!(state, RunState::Failed(_)) {
        tracing::error!(experiment = %id, reason = %why, "the store holds a corrupt row");
        *state = RunState::Failed(why);
    }
}

fn not_found(id: &str) -> Status {
    Status::not_found(format!("no experiment {:?}", clip(id, 80)))
}

// ---------------------------------------------------------------------------------------
// Conversions at the edge

fn state_proto(s: &RunState) -> v1::ExperimentState {
    match s {
        RunState::Running => v1::ExperimentState::Running,
        RunState::Finished => v1::ExperimentState::Finished,
        RunState::Cancelled => v1::ExperimentState::Cancelled,
        RunState::Failed(_) => v1::ExperimentState::Failed,
    }
}

fn summary_proto(s: &RunSummary) -> v1::Experiment {
    v1::Experiment {
        experiment_id: s.id.clone(),
        name: s.name.clone(),
        task: s.task.clone(),
        state: state_proto(&s.state) as i32,
        generations_done: s.generations_done,
        generations_budget: s.generations_budget,
        best_fitness: s.best_fitness,
        error: s.state.error().to_string(),
        experiment_toml: s.source.clone(),
        submitted_unix_ms: s.submitted_unix_ms,
    }
}

/// A generation record as its message.
pub fn record_proto(r: &GenerationRecord) -> v1::GenerationStats {
    v1::GenerationStats {
        generation: r.generation,
        evaluations: r.evaluations,
        min_fitness: r.min_fitness,
        mean_fitness: r.mean_fitness,
        median_fitness: r.median_fitness,
        max_fitness: r.max_fitness,
        species: r.species,
        species_sizes: r.species_sizes.clone(),
        best_hidden_nodes: r.best_hidden_nodes,
        best_enabled_connections: r.best_enabled_connections,
        mean_hidden_nodes: r.mean_hidden_nodes,
        mean_enabled_connections: r.mean_enabled_connections,
        evaluations_per_second: r.evaluations_per_second,
        wall_ms: r.wall_ms,
        best_metrics: r.best_metrics.clone().into_iter().collect(),
        best_genome_id: r.best_genome_id,
        species_ids: r.species_ids.clone(),
    }
}

fn event_proto(e: RunEvent) -> v1::ExperimentEvent {
    let event = match e {
        RunEvent::Generation(r) => experiment_event::Event::Generation(record_proto(&r)),
        RunEvent::State(s) => experiment_event::Event::StateChange(summary_proto(&s)),
    };
    v1::ExperimentEvent { event: Some(event) }
}

fn to_worker_proto(m: ToWorker) -> v1::CoordinatorMessage {
    let message = match m {
        ToWorker::Assignment(a) => coordinator_message::Message::Assignment(assignment_proto(a)),
        ToWorker::Cancel(lease_id) => coordinator_message::Message::Cancel(v1::CancelLease { lease_id }),
    };
    v1::CoordinatorMessage { message: Some(message) }
}

fn assignment_proto(a: Assignment) -> v1::Assignment {
    v1::Assignment {
        lease_id: a.lease_id,
        experiment_id: a.experiment_id,
        generation: a.generation,
        task: a.task.map(|t| v1::TaskSpec { hash: t.hash, name: t.name, config_toml: t.config_toml }),
        task_hash: a.task_hash,
        lease_ms: a.lease_ms,
        genomes: a
            .jobs
            .iter()
            .map(|j| v1::GenomeJob {
                genome_id: j.key.genome_id,
                seed: j.seed,
                genome: Some(genome_to_proto(&j.genome)),
                episode: j.key.episode,
            })
            .collect(),
    }
}

/// A worker's evaluation message as the engine's evaluation.
pub fn evaluation_from_proto(e: v1::Evaluation) -> Evaluation {
    Evaluation { fitness: e.fitness, solved: e.solved, metrics: e.metrics.into_iter().collect() }
}

fn evaluation_proto(e: Evaluation) -> v1::Evaluation {
    v1::Evaluation { fitness: e.fitness, solved: e.solved, metrics: e.metrics.into_iter().collect() }
}

fn result_from_proto(r: v1::LeaseResult) -> LeaseResult {
    LeaseResult {
        lease_id: r.lease_id,
        results: r
            .results
            .into_iter()
            .map(|g| JobResult {
                key: JobKey { genome_id: g.genome_id, episode: g.episode },
                outcome: match g.outcome {
                    Some(genome_result::Outcome::Evaluation(e)) => Ok(evaluation_from_proto(e)),
                    Some(genome_result::Outcome::Failure(f)) => Err(clip(&f, 500)),
                    None => Err("empty result".to_string()),
                },
            })
            .collect(),
    }
}

/// A worker's identity: its name and a fingerprint of its token (FNV-1a, not the token).
fn identity(name: &str, token: &str) -> String {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in token.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("{}/{:08x}", clip(name, 200), h >> 32)
}

// ---------------------------------------------------------------------------------------
// Services

type EventStream = Pin<Box<dyn Stream<Item = Result<v1::ExperimentEvent, Status>> + Send>>;
type WorkStream = Pin<Box<dyn Stream<Item = Result<v1::CoordinatorMessage, Status>> + Send>>;

#[tonic::async_trait]
impl v1::experiment_service_server::ExperimentService for Coordinator {
    async fn submit_experiment(
        &self,
        request: Request<v1::SubmitExperimentRequest>,
    ) -> Result<Response<v1::SubmitExperimentResponse>, Status> {
        let id = self.submit(request.into_inner().experiment_toml).await?;
        Ok(Response::new(v1::SubmitExperimentResponse { experiment_id: id }))
    }

    async fn get_experiment(
        &self,
        request: Request<v1::GetExperimentRequest>,
    ) -> Result<Response<v1::Experiment>, Status> {
        let experiment = self.get(&request.into_inner().experiment_id)?;
        if experiment.state != v1::ExperimentState::Running as i32 {
            self.settled().await;
        }
        Ok(Response::new(experiment))
    }

    async fn list_experiments(
        &self,
        _request: Request<v1::ListExperimentsRequest>,
    ) -> Result<Response<v1::ListExperimentsResponse>, Status> {
        let state = self.lock();
        let mut experiments: Vec<v1::Experiment> = state
            .core
            .runs()
            .map(|r| summary_proto(&r.summary()))
            .chain(state.starting.values().cloned())
            .chain(state.broken.values().cloned())
            .collect();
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
        self.started(&req.experiment_id).await?;
        // History, summary and subscription under one lock: no event falls in between.
        let (past, summary, mut live) = {
            let mut state = self.lock();
            let run = state.core.run(&req.experiment_id).ok_or_else(|| not_found(&req.experiment_id))?;
            let past: Vec<v1::GenerationStats> =
                run.history.iter().filter(|s| s.generation >= req.from_generation).map(record_proto).collect();
            let summary = summary_proto(&run.summary());
            (past, summary, state.watcher(&req.experiment_id))
        };
        let (tx, rx) = mpsc::channel(64);
        let store = self.shared.store.clone();
        tokio::spawn(async move {
            for s in past {
                let event = v1::ExperimentEvent { event: Some(experiment_event::Event::Generation(s)) };
                if tx.send(Ok(event)).await.is_err() {
                    return;
                }
            }
            let ended = summary.state != v1::ExperimentState::Running as i32;
            if ended {
                let _ = store.read(|_| ()).await;
            }
            let _ =
                tx.send(Ok(v1::ExperimentEvent { event: Some(experiment_event::Event::StateChange(summary)) })).await;
            if ended {
                return;
            }
            loop {
                match live.recv().await {
                    Ok(event) => {
                        let last = matches!(&event.event, Some(experiment_event::Event::StateChange(s)) if s.state != v1::ExperimentState::Running as i32);
                        if last {
                            // See `settled`: the end is told once the store has it.
                            let _ = store.read(|_| ()).await;
                        }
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
        // Cancelled while its population is built: it starts cancelled (a stored run
        // that had ended stays as it was).
        if let Some(shown) = self.lock().starting.get_mut(&id) {
            if shown.state == v1::ExperimentState::Running as i32 {
                shown.state = v1::ExperimentState::Cancelled as i32;
                self.shared.store.write(StoreWrite::SetState { id: id.clone(), state: RunState::Cancelled });
            }
            return Ok(Response::new(shown.clone()));
        }
        match self.event(|core, now| core.cancel(&id, now)) {
            Ok(summary) => Ok(Response::new(summary_proto(&summary))),
            Err(Refusal::NotFound(_)) => Err(not_found(&id)),
            Err(other) => Err(Status::internal(other.to_string())),
        }
    }

    async fn extend_experiment(
        &self,
        request: Request<v1::ExtendExperimentRequest>,
    ) -> Result<Response<v1::Experiment>, Status> {
        let v1::ExtendExperimentRequest { experiment_id: id, generations } = request.into_inner();
        self.started(&id).await?;
        let source = {
            let state = self.lock();
            if let Some(broken) = state.broken.get(&id) {
                return Err(Status::failed_precondition(format!(
                    "experiment {id} failed ({}): it cannot be extended",
                    broken.error
                )));
            }
            state.core.run(&id).map(|r| r.experiment.source.clone()).ok_or_else(|| not_found(&id))?
        };
        // The file is parsed again (a seed population's genomes with it): off the runtime.
        let extended = tokio::task::spawn_blocking(move || {
            let source = crate::experiment::with_generations(&source, generations).map_err(invalid)?;
            Experiment::parse(&source).map_err(invalid)
        })
        .await
        .map_err(|e| Status::internal(format!("extend: {e}")))??;
        match self.event(|core, now| core.extend(&id, extended, now)) {
            Ok(summary) => Ok(Response::new(summary_proto(&summary))),
            Err(Refusal::NotFound(_)) => Err(not_found(&id)),
            Err(Refusal::Invalid(why)) => Err(Status::invalid_argument(why)),
            Err(Refusal::Precondition(why)) => Err(Status::failed_precondition(why)),
            Err(other) => Err(Status::internal(other.to_string())),
        }
    }

    async fn get_best_genome(
        &self,
        request: Request<v1::GetBestGenomeRequest>,
    ) -> Result<Response<v1::GenomeRecord>, Status> {
        let id = request.into_inner().experiment_id;
        self.started(&id).await?;
        let mut record = {
            let state = self.lock();
            let run = state.core.run(&id).ok_or_else(|| not_found(&id))?;
            let (member, fitness) =
                run.best.as_ref().ok_or_else(|| Status::failed_precondition("no generation finished yet"))?;
            let found = run.history.iter().find(|s| s.best_genome_id == member.id);
            v1::GenomeRecord {
                experiment_id: id.clone(),
                generation: found.map_or(0, |s| s.generation),
                genome_id: member.id,
                fitness: Some(*fitness),
                genome: Some(genome_to_proto(&member.genome)),
                metrics: found.map(|s| s.best_metrics.clone().into_iter().collect()).unwrap_or_default(),
                episodes: Vec::new(),
            }
        };
        // The per-episode evaluations are kept with the generation's best record.
        let (g, genome_id) = (record.generation, record.genome_id);
        let stored =
            self.shared.store.read(move |s| s.generations(&id)).await.map_err(|e| Status::internal(e.to_string()))?;
        if let Ok(generations) = stored
            && let Some(Ok(best)) = generations.into_iter().find(|x| x.generation == g).map(|x| x.best)
            && best.genome_id == genome_id
        {
            record.episodes = best.episodes.into_iter().map(evaluation_proto).collect();
        }
        Ok(Response::new(record))
    }

    async fn get_generation(
        &self,
        request: Request<v1::GetGenerationRequest>,
    ) -> Result<Response<v1::Generation>, Status> {
        let req = request.into_inner();
        self.started(&req.experiment_id).await?;
        let stats = {
            let state = self.lock();
            let run = state.core.run(&req.experiment_id).ok_or_else(|| not_found(&req.experiment_id))?;
            run.history
                .get(req.generation as usize)
                .map(record_proto)
                .ok_or_else(|| Status::not_found(format!("generation {} is not finished", req.generation)))?
        };
        let (id, generation) = (req.experiment_id.clone(), req.generation);
        let stored = self
            .shared
            .store
            .read(move |s| s.generation_state(&id, generation).map_err(|e| e.to_string()))
            .await
            .map_err(|e| Status::internal(e.to_string()))?
            .map_err(Status::internal)?
            .ok_or_else(|| Status::not_found("generation not stored"))?;
        let p = tokio::task::spawn_blocking(move || Population::from_json(&stored))
            .await
            .map_err(|e| Status::internal(e.to_string()))?
            .map_err(|e| Status::data_loss(format!("the stored state is corrupt: {e}")))?;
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
                episodes: Vec::new(),
            })
            .collect();
        Ok(Response::new(v1::Generation { stats: Some(stats), members }))
    }
}

#[tonic::async_trait]
impl v1::worker_service_server::WorkerService for Coordinator {
    type WorkStream = WorkStream;

    async fn work(&self, request: Request<Streaming<v1::WorkerMessage>>) -> Result<Response<WorkStream>, Status> {
        let token = crate::auth::bearer(request.metadata()).unwrap_or_default().to_string();
        let mut inbound = request.into_inner();
        let hello = match inbound.message().await? {
            Some(v1::WorkerMessage { message: Some(worker_message::Message::Hello(h)) }) => h,
            _ => return Err(Status::invalid_argument("the first message must be a Hello")),
        };
        let (tx, rx) = mpsc::unbounded_channel();
        let conn = {
            let mut state = self.lock();
            let conn = state.next_conn;
            state.next_conn += 1;
            let hello = Hello {
                identity: identity(&hello.worker_id, &token),
                name: clip(&hello.worker_id, 200),
                tasks: hello.tasks.into_iter().take(64).map(|t| clip(&t, 100)).collect(),
                domain: hello.determinism_domain,
                slots: hello.slots.min(4096),
            };
            match state.core.hello(conn, hello, Instant::now()) {
                Ok(()) => {}
                Err(Refusal::Domain { theirs, ours }) => {
                    return Err(Status::failed_precondition(format!(
                        "determinism domain {:?} differs from the coordinator's {ours:?}",
                        clip(&theirs, 200)
                    )));
                }
                Err(e) => return Err(Status::permission_denied(e.to_string())),
            }
            state.streams.insert(conn, tx);
            conn
        };
        let me = self.clone();
        tokio::spawn(async move {
            loop {
                let msg = match inbound.message().await {
                    Ok(Some(m)) => m,
                    Ok(None) | Err(_) => break,
                };
                match msg.message {
                    Some(worker_message::Message::Credit(c)) => me.event(|core, now| core.credit(conn, c.slots, now)),
                    Some(worker_message::Message::Heartbeat(h)) => {
                        me.event(|core, now| core.heartbeat(conn, &h.lease_ids, now))
                    }
                    Some(worker_message::Message::Result(r)) => {
                        let result = result_from_proto(r);
                        me.event(|core, now| core.result(conn, result, now))
                    }
                    Some(worker_message::Message::Draining(_)) => me.event(|core, _| core.draining(conn)),
                    Some(worker_message::Message::Hello(_)) | None => {}
                }
            }
            let mut state = me.lock();
            state.streams.remove(&conn);
            state.core.disconnect(conn, Instant::now());
            me.carry_out(state);
        });
        Ok(Response::new(Box::pin(tokio_stream::wrappers::UnboundedReceiverStream::new(rx))))
    }
}

//! The client commands of the `coordinator` binary, and the embedded default (`run`).

use crate::auth::{Tokens, with_token};
use crate::server::{MAX_MESSAGE_BYTES, ServeOptions, serve};
use anyhow::{Context, bail};
use neatwalk_proto::v1::{self, experiment_event, experiment_service_client::ExperimentServiceClient};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tonic::transport::Channel;

/// A connected client.
pub struct Client {
    inner: ExperimentServiceClient<Channel>,
    token: String,
}

impl Client {
    /// Connects to `addr` (`http://host:port`, or `https://` trusting the system roots
    /// and the PEM roots in `ca`).
    pub async fn connect(addr: &str, token: &str, ca: Option<&Path>) -> anyhow::Result<Client> {
        let channel = neatwalk_proto::channel::connect(addr, ca).await?;
        let inner = ExperimentServiceClient::new(channel)
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES);
        Ok(Client { inner, token: token.to_string() })
    }

    fn req<T>(&self, t: T) -> tonic::Request<T> {
        with_token(tonic::Request::new(t), &self.token)
    }

    /// Submits an experiment file's content; returns its id.
    pub async fn submit(&mut self, toml: &str) -> anyhow::Result<String> {
        let r = self
            .inner
            .submit_experiment(self.req(v1::SubmitExperimentRequest { experiment_toml: toml.to_string() }))
            .await;
        match r {
            Ok(r) => Ok(r.into_inner().experiment_id),
            Err(s) => bail!("refused ({:?}): {}", s.code(), s.message()),
        }
    }

    pub async fn get(&mut self, id: &str) -> anyhow::Result<v1::Experiment> {
        Ok(self
            .inner
            .get_experiment(self.req(v1::GetExperimentRequest { experiment_id: id.into() }))
            .await?
            .into_inner())
    }

    pub async fn list(&mut self) -> anyhow::Result<Vec<v1::Experiment>> {
        Ok(self.inner.list_experiments(self.req(v1::ListExperimentsRequest {})).await?.into_inner().experiments)
    }

    pub async fn cancel(&mut self, id: &str) -> anyhow::Result<v1::Experiment> {
        Ok(self
            .inner
            .cancel_experiment(self.req(v1::CancelExperimentRequest { experiment_id: id.into() }))
            .await?
            .into_inner())
    }

    pub async fn best(&mut self, id: &str) -> anyhow::Result<v1::GenomeRecord> {
        Ok(self
            .inner
            .get_best_genome(self.req(v1::GetBestGenomeRequest { experiment_id: id.into() }))
            .await?
            .into_inner())
    }

    /// Follows an experiment to its end, printing one line per generation to stderr.
    /// Returns the final summary.
    pub async fn watch(&mut self, id: &str, quiet: bool) -> anyhow::Result<v1::Experiment> {
        let mut stream = self
            .inner
            .watch_experiment(self.req(v1::WatchExperimentRequest { experiment_id: id.into(), from_generation: 0 }))
            .await?
            .into_inner();
        let mut last = None;
        let mut progress = Progress::new(quiet);
        while let Some(event) = stream.message().await? {
            match event.event {
                Some(experiment_event::Event::Generation(s)) => progress.generation(&s),
                Some(experiment_event::Event::StateChange(e)) => {
                    progress.budget(e.generations_budget);
                    let done = e.state != v1::ExperimentState::Running as i32;
                    last = Some(e);
                    if done {
                        break;
                    }
                }
                _ => {}
            }
        }
        progress.finish();
        last.context("the stream ended without a final state")
    }
}

/// A run's progress on stderr: a generation bar with the best fitness, evals/s and an ETA
/// on a terminal; one line per generation otherwise (logs, CI), or nothing when quiet.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    budget: u64,
    started: std::time::Instant,
    seen: u64,
}

impl Progress {
    fn new(quiet: bool) -> Progress {
        use std::io::IsTerminal;
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(0);
            bar.set_style(
                indicatif::ProgressStyle::with_template("gen {pos}/{len} [{bar:30}] eta {eta}  {msg}")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            bar
        });
        Progress { bar, quiet, budget: 0, started: std::time::Instant::now(), seen: 0 }
    }

    fn budget(&mut self, generations: u64) {
        self.budget = generations;
        if let Some(bar) = &self.bar {
            if generations > 0 {
                bar.set_length(generations);
            } else {
                // No generation budget (a fitness target only): no bar, no ETA.
                bar.set_style(indicatif::ProgressStyle::with_template("gen {pos}  {msg}").expect("valid template"));
            }
        }
    }

    fn generation(&mut self, s: &v1::GenerationStats) {
        if self.quiet {
            return;
        }
        self.seen += 1;
        let line = format!(
            "best {:>10.4}  mean {:>10.4}  species {:>3}  hidden {:>2}  {:>9.0} evals/s",
            s.max_fitness, s.mean_fitness, s.species, s.best_hidden_nodes, s.evaluations_per_second
        );
        match &self.bar {
            Some(bar) => {
                bar.set_position(s.generation + 1);
                bar.set_message(line);
            }
            None => {
                let of = if self.budget > 0 { format!("/{}", self.budget) } else { String::new() };
                // The ETA counts only generations seen live (replayed ones cost nothing).
                let eta = if self.budget > s.generation + 1 && self.seen > 1 {
                    let per = self.started.elapsed().as_secs_f64() / self.seen as f64;
                    format!("  eta {:.0} s", per * (self.budget - s.generation - 1) as f64)
                } else {
                    String::new()
                };
                eprintln!("gen {:>4}{of}  {line}{eta}", s.generation);
            }
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// Prints an experiment summary (human or JSON).
pub fn print_summary(e: &v1::Experiment, json: bool) {
    let state = v1::ExperimentState::try_from(e.state).map_or("unknown", |s| s.as_str_name());
    if json {
        println!(
            "{}",
            serde_json::json!({
                "experiment_id": e.experiment_id, "name": e.name, "task": e.task, "state": state,
                "generations_done": e.generations_done, "generations_budget": e.generations_budget,
                "best_fitness": e.best_fitness, "error": e.error,
            })
        );
    } else {
        println!(
            "{}  {:<24} {:<20} {:<28} gen {:>4}/{:<4} best {}{}",
            e.experiment_id,
            e.name,
            e.task,
            state,
            e.generations_done,
            e.generations_budget,
            e.best_fitness.map_or("-".to_string(), |f| format!("{f:.4}")),
            if e.error.is_empty() { String::new() } else { format!("  error: {}", e.error) }
        );
    }
}

/// A random token for the embedded run (never leaves the process).
fn ephemeral_token(salt: u64) -> String {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    let a = neatwalk_shared::seed::splitmix64(t ^ u64::from(std::process::id()) ^ salt);
    format!("{a:016x}{:016x}", neatwalk_shared::seed::splitmix64(a))
}

/// A coordinator serving on a loopback port inside this process, with workers that
/// connect to it over gRPC like remote ones.
pub struct Embedded {
    pub addr: String,
    pub tokens: Tokens,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
    shutdown_workers: tokio::sync::watch::Sender<bool>,
    workers: Vec<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

impl Embedded {
    /// Starts a coordinator whose store is `data`.
    pub async fn start(data: &Path) -> anyhow::Result<Embedded> {
        let tokens = Tokens { client: ephemeral_token(1), worker: ephemeral_token(2) };
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = format!("http://{}", listener.local_addr()?);
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let options = ServeOptions {
            data_dir: data.to_path_buf(),
            tokens: tokens.clone(),
            tls: None,
            lease: crate::rpc::DEFAULT_LEASE,
            metrics: None,
        };
        let server = tokio::spawn(serve(listener, options, async move {
            let _ = stop_rx.await;
        }));
        let (shutdown_workers, _) = tokio::sync::watch::channel(false);
        Ok(Embedded { addr, tokens, stop: Some(stop), server: Some(server), shutdown_workers, workers: Vec::new() })
    }

    /// Starts an in-process worker with `threads` evaluation threads.
    pub fn spawn_worker(&mut self, threads: usize, name: &str) {
        let options = neatwalk_worker::client::WorkerOptions {
            url: self.addr.clone(),
            token: self.tokens.worker.clone(),
            tls_ca: None,
            threads,
            name: name.to_string(),
        };
        self.workers.push(tokio::spawn(neatwalk_worker::client::run(options, self.shutdown_workers.subscribe())));
    }

    /// A client with the client token.
    pub async fn client(&self) -> anyhow::Result<Client> {
        Client::connect(&self.addr, &self.tokens.client, None).await
    }

    /// Drains the workers and stops the coordinator.
    pub async fn shutdown(mut self) {
        let _ = self.shutdown_workers.send(true);
        for h in self.workers.drain(..) {
            let _ = tokio::time::timeout(Duration::from_secs(10), h).await;
        }
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(server) = self.server.take() {
            let _ = tokio::time::timeout(Duration::from_secs(10), server).await;
        }
    }
}

/// Runs `genome` on held-out episodes (the experiment [`generalisation::evaluation_experiment`]
/// builds): on the coordinator at `remote` (address, token) or on an embedded one with
/// `workers` local workers. Returns the per-episode evaluations, in episode order.
pub async fn evaluate(
    source: &str,
    remote: Option<(&str, &str, Option<&Path>)>,
    workers: usize,
    threads: Option<usize>,
) -> anyhow::Result<Vec<neatwalk_shared::Evaluation>> {
    async fn on(client: &mut Client, source: &str) -> anyhow::Result<Vec<neatwalk_shared::Evaluation>> {
        let id = client.submit(source).await?;
        let end = client.watch(&id, true).await?;
        if end.generations_done == 0 {
            bail!("the evaluation {id} ended without results: {}", end.error);
        }
        let best = client.best(&id).await?;
        let mut episodes: Vec<neatwalk_shared::Evaluation> =
            best.episodes.into_iter().map(crate::rpc::evaluation_from_proto).collect();
        if episodes.is_empty() {
            // One episode: the genome's own evaluation is the episode's.
            let metrics = best.metrics.into_iter().collect();
            episodes.push(neatwalk_shared::Evaluation { fitness: best.fitness.unwrap_or(0.0), solved: false, metrics });
        }
        Ok(episodes)
    }
    match remote {
        Some((addr, token, ca)) => on(&mut Client::connect(addr, token, ca).await?, source).await,
        None => {
            let data = std::env::temp_dir().join(format!("neatwalk-evaluate-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&data);
            let mut cluster = Embedded::start(&data).await?;
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            let threads = threads.unwrap_or((cores / workers.max(1)).max(1));
            for i in 0..workers {
                cluster.spawn_worker(threads, &format!("embedded-{i}"));
            }
            let episodes = on(&mut cluster.client().await?, source).await;
            cluster.shutdown().await;
            let _ = std::fs::remove_dir_all(&data);
            episodes
        }
    }
}

/// Reads an experiment file, inlines the URDF it names (relative to the file's folder)
/// and, with `population`, a `population-final.json` as its seed population
/// (`[initial_population]`).
pub fn read_experiment(experiment: &Path, population: Option<&Path>) -> anyhow::Result<String> {
    let source =
        std::fs::read_to_string(experiment).with_context(|| format!("cannot read {}", experiment.display()))?;
    let base = experiment.parent().unwrap_or(Path::new("."));
    let source = crate::experiment::with_urdf_inlined(&source, crate::experiment::UrdfSource::Local(base))
        .map_err(|e| anyhow::anyhow!("{}: {e}", experiment.display()))?;
    let Some(p) = population else { return Ok(source) };
    let json = std::fs::read_to_string(p).with_context(|| format!("--population: cannot read {}", p.display()))?;
    crate::experiment::with_initial_population(&source, &json).map_err(|e| anyhow::anyhow!("--population: {e}"))
}

/// `coordinator run`: an experiment file on an embedded cluster of `workers` in-process
/// workers; the results folder goes to `out` (its store in `out/store`).
pub async fn run_embedded(
    source: &str,
    workers: usize,
    threads: Option<usize>,
    out: &Path,
    gif_generations: Option<&[u64]>,
) -> anyhow::Result<serde_json::Value> {
    let runs = [(source.to_string(), out.to_path_buf())];
    let mut summaries = run_embedded_many(&runs, &out.join("store"), workers, threads, gif_generations).await?;
    Ok(summaries.remove(0))
}

/// Several experiments on one embedded cluster, all submitted at once so the workers
/// never wait between them; each `(source, out)` gets its results folder. The store is
/// `data` (emptied first). Callers validate the sources first (`run` parses its file,
/// `sweep::expand` every variant), so a bad one fails before the store is touched; the
/// coordinator refuses it again at submit. Fails if any experiment does not finish.
pub async fn run_embedded_many(
    runs: &[(String, PathBuf)],
    data: &Path,
    workers: usize,
    threads: Option<usize>,
    gif_generations: Option<&[u64]>,
) -> anyhow::Result<Vec<serde_json::Value>> {
    if data.exists() {
        std::fs::remove_dir_all(data)?;
    }
    let mut cluster = Embedded::start(data).await?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = threads.unwrap_or((cores / workers.max(1)).max(1));
    for i in 0..workers {
        cluster.spawn_worker(threads, &format!("embedded-{i}"));
    }
    let mut client = cluster.client().await?;
    let mut ids = Vec::new();
    for (source, _) in runs {
        ids.push(client.submit(source).await?);
    }
    tracing::info!(experiments = ids.len(), workers, threads, "running");
    let mut finals = Vec::new();
    for id in &ids {
        // One progress display at a time: the others finish while we watch this one.
        finals.push(client.watch(id, false).await?);
    }
    cluster.shutdown().await;
    let mut summaries = Vec::new();
    for ((id, (_, out)), final_state) in ids.iter().zip(runs).zip(&finals) {
        summaries.push(crate::results::write(data, id, out, gif_generations)?);
        if final_state.state != v1::ExperimentState::Finished as i32 {
            bail!(
                "experiment {id} ended as {:?}: {}",
                v1::ExperimentState::try_from(final_state.state),
                final_state.error
            );
        }
    }
    Ok(summaries)
}

//! The embedded mode: a coordinator serving on a loopback port inside this process, with
//! workers that connect to it over gRPC like remote ones (`coordinator run`, `sweep`,
//! `evaluate`). The only part of the coordinator that links the worker process.

use crate::auth::Tokens;
use crate::client::Client;
use crate::server::{ServeOptions, serve};
use anyhow::{Context, bail};
use neatwalk_proto::v1;
use std::path::{Path, PathBuf};
use std::time::Duration;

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

    /// Starts a coordinator whose store is `data` and `workers` in-process workers of
    /// `threads` evaluation threads each (default: the cores shared out, at least one).
    /// Returns the cluster and the threads per worker.
    pub async fn start_with_workers(
        data: &Path,
        workers: usize,
        threads: Option<usize>,
    ) -> anyhow::Result<(Embedded, usize)> {
        let mut cluster = Embedded::start(data).await?;
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = threads.unwrap_or((cores / workers.max(1)).max(1));
        for i in 0..workers {
            cluster.spawn_worker(threads, &format!("embedded-{i}"));
        }
        Ok((cluster, threads))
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

/// Runs `genome` on held-out episodes (the experiment [`evaluation_experiment`](crate::generalisation::evaluation_experiment)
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
            let (cluster, _) = Embedded::start_with_workers(&data, workers, threads).await?;
            let episodes = on(&mut cluster.client().await?, source).await;
            cluster.shutdown().await;
            let _ = std::fs::remove_dir_all(&data);
            episodes
        }
    }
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

/// `coordinator extend DIR`: every experiment of a `coordinator run` or `coordinator sweep`
/// output folder (its store in `dir/store`) given `generations` in all and run on by an
/// embedded cluster of `workers` in-process workers, all at once, from where they stopped;
/// each results folder is written again (a sweep's without gait GIFs unless
/// `gif_generations` asks). The same generations, bit for bit, as runs submitted with
/// that budget.
pub async fn extend_embedded(
    dir: &Path,
    generations: u64,
    workers: usize,
    threads: Option<usize>,
    gif_generations: Option<&[u64]>,
) -> anyhow::Result<Vec<ExtendedRun>> {
    let data = dir.join("store");
    if !data.join("neatwalk.sqlite").is_file() {
        bail!(
            "{}: no store there: give the output folder of `coordinator run` or `sweep` (it holds store/)",
            dir.display()
        );
    }
    let folders = results_folders(dir)?;
    let (cluster, _) = Embedded::start_with_workers(&data, workers, threads).await?;
    let ran = async {
        let mut client = cluster.client().await?;
        // Every run is extended before any is watched, so the workers never wait between them.
        for f in &folders {
            client.extend(&f.id, generations).await?;
        }
        let mut ends = Vec::new();
        for f in &folders {
            ends.push(client.watch(&f.id, false).await?);
        }
        anyhow::Ok(ends)
    }
    .await;
    cluster.shutdown().await;
    let ends = ran?;
    let mut runs = Vec::new();
    for (ResultsFolder { id, folder, sweep }, end) in folders.into_iter().zip(ends) {
        // A sweep draws no gait GIFs (see `coordinator sweep`) unless asked to.
        let gifs = if sweep.is_some() { gif_generations.or(Some(&[])) } else { gif_generations };
        let summary = crate::results::write_extended(&data, &id, &folder, gifs)?;
        if end.state != v1::ExperimentState::Finished as i32 {
            bail!("experiment {id} ended as {:?}: {}", v1::ExperimentState::try_from(end.state), end.error);
        }
        runs.push(ExtendedRun { folder, sweep, summary });
    }
    Ok(runs)
}

/// A results folder `extend` wrote again.
pub struct ExtendedRun {
    pub folder: PathBuf,
    /// A sweep's run: its setting (as its folder is named) and seed.
    pub sweep: Option<(String, u64)>,
    /// Its new `summary.json`.
    pub summary: serde_json::Value,
}

/// A results folder and the experiment whose folder it is.
struct ResultsFolder {
    id: String,
    folder: PathBuf,
    sweep: Option<(String, u64)>,
}

/// The results folders of a `run` output folder (`dir` itself) or a `sweep` one
/// (`dir/SETTING/seed-N`, in the sweep's order), each with the experiment id its
/// `summary.json` names.
fn results_folders(dir: &Path) -> anyhow::Result<Vec<ResultsFolder>> {
    let id_of = |folder: &Path| -> anyhow::Result<String> {
        let path = folder.join("summary.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        let summary: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
        summary["experiment_id"]
            .as_str()
            .map(str::to_string)
            .with_context(|| format!("{}: no experiment_id", path.display()))
    };
    if dir.join("summary.json").is_file() {
        return Ok(vec![ResultsFolder { id: id_of(dir)?, folder: dir.to_path_buf(), sweep: None }]);
    }
    let mut runs = Vec::new();
    for setting in std::fs::read_dir(dir)?.flatten().filter(|e| e.path().is_dir()) {
        let name = setting.file_name().to_string_lossy().to_string();
        for run in std::fs::read_dir(setting.path())?.flatten().map(|e| e.path()) {
            let seed = run.file_name().and_then(|n| n.to_str()?.strip_prefix("seed-")?.parse::<u64>().ok());
            if let Some(seed) = seed.filter(|_| run.join("summary.json").is_file()) {
                runs.push((name.clone(), seed, run));
            }
        }
    }
    if runs.is_empty() {
        bail!("{}: no results folder of `coordinator run` or `sweep` here (none has a summary.json)", dir.display());
    }
    let mut folders = runs
        .into_iter()
        .map(|(setting, seed, folder)| Ok(ResultsFolder { id: id_of(&folder)?, folder, sweep: Some((setting, seed)) }))
        .collect::<anyhow::Result<Vec<_>>>()?;
    // Ids are numbered in submission order, which is the sweep's own order.
    folders.sort_by(|a, b| (a.id.len(), &a.id).cmp(&(b.id.len(), &b.id)));
    Ok(folders)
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
    let (cluster, threads) = Embedded::start_with_workers(data, workers, threads).await?;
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

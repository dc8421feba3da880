//! The embedded mode: a coordinator serving on a loopback port inside this process, with
//! workers that connect to it over gRPC like remote ones (`coordinator run`, `sweep`,
//! `evaluate`). The only part of the coordinator that links the worker process.

use crate::auth::Tokens;
use crate::client::Client;
use crate::server::{ServeOptions, serve};
use anyhow::bail;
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

/// `coordinator extend DIR`: the experiment of a `coordinator run` results folder (its
/// store in `dir/store`) given `generations` in all and run on by an embedded cluster of
/// `workers` in-process workers, from where it stopped; the results folder is written
/// again. The same generations, bit for bit, as a run submitted with that budget.
pub async fn extend_embedded(
    dir: &Path,
    generations: u64,
    workers: usize,
    threads: Option<usize>,
    gif_generations: Option<&[u64]>,
) -> anyhow::Result<serde_json::Value> {
    let data = dir.join("store");
    if !data.join("neatwalk.sqlite").is_file() {
        bail!("{}: no store there: give the results folder of a `coordinator run` (it holds store/)", dir.display());
    }
    let (cluster, _) = Embedded::start_with_workers(&data, workers, threads).await?;
    let ran = async {
        let mut client = cluster.client().await?;
        let listed = client.list().await?;
        let [only] = listed.as_slice() else {
            bail!(
                "{} holds {} experiments, not one: extend one of them on a served coordinator (--addr)",
                data.display(),
                listed.len()
            );
        };
        let id = only.experiment_id.clone();
        client.extend(&id, generations).await?;
        let end = client.watch(&id, false).await?;
        Ok((id, end))
    }
    .await;
    cluster.shutdown().await;
    let (id, end) = ran?;
    // The gait GIFs are of generations chosen by the run's length: the old ones go.
    for entry in std::fs::read_dir(dir)?.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with("gait-gen-") && name.ends_with(".gif") {
            std::fs::remove_file(entry.path())?;
        }
    }
    let summary = crate::results::write(&data, &id, dir, gif_generations)?;
    if end.state != v1::ExperimentState::Finished as i32 {
        bail!("experiment {id} ended as {:?}: {}", v1::ExperimentState::try_from(end.state), end.error);
    }
    Ok(summary)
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

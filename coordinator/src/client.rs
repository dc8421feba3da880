//! The client side of the gRPC API, as the `coordinator` binary's client commands use it:
//! a connected [`Client`] (submit, watch with a progress display, status, best genome),
//! the one-experiment summary it prints, and reading an experiment file for submission.

use crate::auth::with_token;
use crate::server::MAX_MESSAGE_BYTES;
use anyhow::{Context, bail};
use neatwalk_proto::v1::{self, experiment_event, experiment_service_client::ExperimentServiceClient};
use std::path::Path;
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

    /// Sets an experiment's `budget.generations` (see `ExtendExperiment`).
    pub async fn extend(&mut self, id: &str, generations: u64) -> anyhow::Result<v1::Experiment> {
        let request = self.req(v1::ExtendExperimentRequest { experiment_id: id.into(), generations });
        match self.inner.extend_experiment(request).await {
            Ok(r) => Ok(r.into_inner()),
            Err(s) => bail!("refused ({:?}): {}", s.code(), s.message()),
        }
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

    /// The budget, from a state change: the first comes after the replayed generations, so
    /// the ETA's clock and count start there.
    fn budget(&mut self, generations: u64) {
        if self.budget == 0 {
            (self.started, self.seen) = (std::time::Instant::now(), 0);
        }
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

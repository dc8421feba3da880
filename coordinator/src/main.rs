//! `coordinator`: serve, run the embedded default, or talk to a running coordinator.

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use neatwalk_coordinator::auth::{Tokens, load_token};
use neatwalk_coordinator::client::{Client, print_summary, read_experiment};
use neatwalk_coordinator::embedded::{run_embedded, run_embedded_many};
use neatwalk_coordinator::experiment::Experiment;
use neatwalk_coordinator::generalisation::{EpisodeRow, evaluation_experiment, summarise};
use neatwalk_coordinator::records::BestRecord;
use neatwalk_coordinator::server::{ServeOptions, serve};
use std::path::PathBuf;

/// mimalloc, not glibc's malloc: see the workspace Cargo.toml.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "coordinator", version = concat!(env!("CARGO_PKG_VERSION"), " (", env!("NEATWALK_GIT_REV"), ")"), about = "neatwalk coordinator and client")]
struct Cli {
    /// Coordinator address for client commands (default http://127.0.0.1:50051); given to
    /// `evaluate` or `extend`, they run there instead of on an embedded coordinator.
    #[arg(long, global = true, env = "NEATWALK_ADDR")]
    addr: Option<String>,
    /// PEM file of CA certificates to trust for an https:// --addr (besides the system's).
    #[arg(long, global = true, env = "NEATWALK_TLS_CA")]
    tls_ca: Option<PathBuf>,
    /// Client token for client commands (or NEATWALK_CLIENT_TOKEN).
    #[arg(long, global = true, env = "NEATWALK_CLIENT_TOKEN", hide_env_values = true)]
    token: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the experiment and worker services.
    Serve {
        #[arg(long, default_value = "0.0.0.0:50051")]
        listen: String,
        #[arg(long, default_value = "data")]
        data: PathBuf,
        /// File holding the client token (else NEATWALK_CLIENT_TOKEN).
        #[arg(long)]
        client_token_file: Option<PathBuf>,
        /// File holding the worker token (else NEATWALK_WORKER_TOKEN).
        #[arg(long)]
        worker_token_file: Option<PathBuf>,
        /// PEM certificate for TLS (with --tls-key).
        #[arg(long, requires = "tls_key")]
        tls_cert: Option<PathBuf>,
        #[arg(long, requires = "tls_cert")]
        tls_key: Option<PathBuf>,
        /// Lease lifetime without a heartbeat (ms).
        #[arg(long, default_value_t = 10_000)]
        lease_ms: u64,
        /// Serve Prometheus metrics (`GET /metrics`) on this address, e.g. 0.0.0.0:9090.
        #[arg(long, env = "NEATWALK_METRICS_LISTEN")]
        metrics_listen: Option<String>,
    },
    /// The embedded default: coordinator + local workers, one experiment, results to --out.
    Run {
        experiment: PathBuf,
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Threads per worker (default: cores / workers).
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long, default_value = "runs/latest")]
        out: PathBuf,
        /// Generations drawn as gait GIFs, e.g. `20,40,60,80` (default: 4 evenly spaced and the last).
        #[arg(long, value_delimiter = ',')]
        gif_generations: Option<Vec<u64>>,
        /// Seed population: a results folder's `population-final.json` becomes generation 0.
        #[arg(long)]
        population: Option<PathBuf>,
    },
    /// Submit an experiment file; prints its id.
    Submit {
        experiment: PathBuf,
        /// Seed population: a results folder's `population-final.json` becomes generation 0.
        #[arg(long)]
        population: Option<PathBuf>,
    },
    /// Run the grid of a sweep file (`[sweep]`: values per key, and seeds): embedded, with
    /// results in OUT/SETTING/seed-N and a table; or, with --submit, sent to --addr.
    Sweep {
        experiment: PathBuf,
        /// Seed population for every variant (`population-final.json`).
        #[arg(long)]
        population: Option<PathBuf>,
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Threads per worker (default: cores / workers).
        #[arg(long)]
        threads: Option<usize>,
        #[arg(long, default_value = "runs/sweep")]
        out: PathBuf,
        /// Submit the variants to the coordinator at --addr and print their ids instead.
        #[arg(long)]
        submit: bool,
        /// Seeds per setting, overriding `sweep.seeds` (a file without `[sweep]` then runs
        /// as a sweep over seeds only).
        #[arg(long)]
        seeds: Option<u32>,
        /// Add a key to the grid: `--values neat.max_offspring=5,10,15` (TOML values).
        #[arg(long = "values")]
        values: Vec<String>,
    },
    /// Give an experiment more generations: a finished one runs on from where it stopped,
    /// exactly as if it had been submitted with that budget. Without --addr, TARGET is the
    /// output folder of `coordinator run` or `sweep`, run on here with local workers and
    /// written again; with --addr, an experiment id there.
    Extend {
        /// A `run` or `sweep` output folder (without --addr) or an experiment id (with it).
        target: String,
        /// The new `budget.generations`: the generations in all, not the number to add.
        #[arg(long)]
        generations: u64,
        /// Embedded workers (without --addr).
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Threads per embedded worker (default: cores / workers).
        #[arg(long)]
        threads: Option<usize>,
        /// Generations drawn as gait GIFs, e.g. `20,40,60,80` (default: 4 evenly spaced and the last).
        #[arg(long, value_delimiter = ',')]
        gif_generations: Option<Vec<u64>>,
    },
    /// Follow an experiment until it ends.
    Watch { id: String },
    /// One experiment's summary.
    Status {
        id: String,
        #[arg(long)]
        json: bool,
    },
    /// Every experiment.
    List,
    /// Stop an experiment.
    Cancel { id: String },
    /// Save the best genome of an experiment.
    Best {
        id: String,
        #[arg(long, default_value = "best.json")]
        out: PathBuf,
    },
    /// Check that the coordinator serves (gRPC health); exit 1 if not.
    Health,
    /// Export a genome file as a dependency-free controller: C99, Rust, or plain JSON.
    Export {
        genome: PathBuf,
        #[arg(long, default_value = "c")]
        format: String,
        /// Function name.
        #[arg(long, default_value = "neatwalk_controller")]
        name: String,
        /// Output file (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run a genome on held-out episodes and print how it did (a table, then a JSON line):
    /// on an embedded coordinator with local workers, or on the one at --addr.
    Evaluate {
        /// A genome file (`best.json`, `best/gen-NNNN.json`) or a bare genome.
        genome: PathBuf,
        /// The experiment whose task and conditions the episodes use.
        #[arg(long)]
        experiment: PathBuf,
        #[arg(long, default_value_t = 100)]
        episodes: u32,
        /// Change a condition: `--set task.episode_seconds=20.0` (a TOML value; repeatable).
        #[arg(long = "set")]
        sets: Vec<String>,
        /// Embedded workers (without --addr).
        #[arg(long, default_value_t = 2)]
        workers: usize,
        /// Threads per embedded worker (default: cores / workers).
        #[arg(long)]
        threads: Option<usize>,
        /// Also write one CSV row per episode (episode, fell, seconds_survived, distance,
        /// walked, fitness) to this file.
        #[arg(long)]
        episodes_csv: Option<PathBuf>,
    },
    /// Overlay the best-fitness curves of several results folders and print a table.
    Compare {
        dirs: Vec<PathBuf>,
        #[arg(long, default_value = "compare.svg")]
        out: PathBuf,
        /// Report the first generation whose best fitness reaches this.
        #[arg(long)]
        threshold: Option<f64>,
    },
    /// Write the results folder of an experiment from a store (`--data` of `serve`).
    Report {
        id: String,
        #[arg(long, default_value = "data")]
        data: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Generations drawn as gait GIFs, e.g. `20,40,60,80` (default: 4 evenly spaced and the last).
        #[arg(long, value_delimiter = ',')]
        gif_generations: Option<Vec<u64>>,
    },
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("signal handler");
        tokio::select! { _ = ctrl_c => {}, _ = term.recv() => {} }
    }
    #[cfg(not(unix))]
    let _ = ctrl_c.await;
    tracing::info!("shutting down");
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    neatwalk_shared::logging::init("info");
    let cli = Cli::parse();
    let token = || cli.token.clone().context("a client token is needed: --token or NEATWALK_CLIENT_TOKEN");
    let addr = cli.addr.clone().unwrap_or_else(|| "http://127.0.0.1:50051".to_string());
    match cli.command {
        Command::Serve {
            ref listen,
            ref data,
            ref client_token_file,
            ref worker_token_file,
            ref tls_cert,
            ref tls_key,
            lease_ms,
            ref metrics_listen,
        } => {
            let client = load_token(client_token_file.as_deref(), "NEATWALK_CLIENT_TOKEN")?
                .context("no client token: --client-token-file or NEATWALK_CLIENT_TOKEN")?;
            let worker = load_token(worker_token_file.as_deref(), "NEATWALK_WORKER_TOKEN")?
                .context("no worker token: --worker-token-file or NEATWALK_WORKER_TOKEN")?;
            if client == worker {
                bail!("the client and worker tokens must differ");
            }
            let listener =
                tokio::net::TcpListener::bind(listen).await.with_context(|| format!("cannot listen on {listen}"))?;
            let tls = tls_cert.clone().zip(tls_key.clone());
            let metrics = match metrics_listen {
                Some(addr) => Some(
                    tokio::net::TcpListener::bind(addr)
                        .await
                        .with_context(|| format!("--metrics-listen: cannot listen on {addr}"))?,
                ),
                None => None,
            };
            serve(
                listener,
                ServeOptions {
                    data_dir: data.clone(),
                    tokens: Tokens { client, worker },
                    tls,
                    lease: std::time::Duration::from_millis(lease_ms.max(100)),
                    metrics,
                },
                shutdown_signal(),
            )
            .await?;
        }
        Command::Run { ref experiment, workers, threads, ref out, ref gif_generations, ref population } => {
            let source = read_experiment(experiment, population.as_deref())?;
            Experiment::parse(&source).map_err(|e| anyhow::anyhow!("{}: {e}", experiment.display()))?;
            let summary = run_embedded(&source, workers, threads, out, gif_generations.as_deref()).await?;
            println!("{}", serde_json::to_string_pretty(&summary)?);
            eprintln!("results in {}; open {} to see them", out.display(), out.join("report.html").display());
        }
        Command::Submit { ref experiment, ref population } => {
            let text = read_experiment(experiment, population.as_deref())?;
            let id = Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?.submit(&text).await?;
            println!("{id}");
        }
        Command::Sweep { ref experiment, ref population, workers, threads, ref out, submit, seeds, ref values } => {
            let mut source = read_experiment(experiment, population.as_deref())?;
            let err = |e: neatwalk_neat::ConfigError| anyhow::anyhow!("{}: {e}", experiment.display());
            if let Some(n) = seeds {
                source = neatwalk_coordinator::sweep::with_seeds(&source, n).map_err(err)?;
            }
            for v in values {
                source = neatwalk_coordinator::sweep::with_values(&source, v).map_err(err)?;
            }
            let variants = neatwalk_coordinator::sweep::expand(&source)
                .map_err(|e| anyhow::anyhow!("{}: {e}", experiment.display()))?;
            if submit {
                let mut client = Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?;
                for v in &variants {
                    println!("{}  {}  seed {}", client.submit(&v.source).await?, v.setting, v.seed);
                }
            } else {
                let runs: Vec<(String, PathBuf)> =
                    variants.iter().map(|v| (v.source.clone(), out.join(v.dir()))).collect();
                // No gait GIFs: a sweep is read from its curves (`coordinator compare`).
                let summaries = run_embedded_many(&runs, &out.join("store"), workers, threads, Some(&[])).await?;
                let table: Vec<(&str, u64)> = variants.iter().map(|v| (v.setting.as_str(), v.seed)).collect();
                print!("{}", neatwalk_coordinator::sweep::summary_table(&table, &summaries));
                eprintln!("results in {}/<setting>/seed-N", out.display());
            }
        }
        Command::Extend { ref target, generations, workers, threads, ref gif_generations } => {
            if cli.addr.is_some() {
                let mut client = Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?;
                print_summary(&client.extend(target, generations).await?, false);
            } else {
                let dir = PathBuf::from(target);
                let runs = neatwalk_coordinator::embedded::extend_embedded(
                    &dir,
                    generations,
                    workers,
                    threads,
                    gif_generations.as_deref(),
                )
                .await?;
                let table: Vec<(&str, u64)> =
                    runs.iter().filter_map(|r| r.sweep.as_ref()).map(|(s, n)| (s.as_str(), *n)).collect();
                if table.is_empty() {
                    for r in &runs {
                        println!("{}", serde_json::to_string_pretty(&r.summary)?);
                    }
                    eprintln!("results in {}; open {} to see them", dir.display(), dir.join("report.html").display());
                } else {
                    let summaries: Vec<serde_json::Value> = runs.iter().map(|r| r.summary.clone()).collect();
                    print!("{}", neatwalk_coordinator::sweep::summary_table(&table, &summaries));
                    eprintln!("results in {}/<setting>/seed-N", dir.display());
                }
            }
        }
        Command::Watch { ref id } => {
            let e = Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?.watch(id, false).await?;
            print_summary(&e, false);
        }
        Command::Status { ref id, json } => {
            print_summary(&Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?.get(id).await?, json)
        }
        Command::List => {
            for e in Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?.list().await? {
                print_summary(&e, false);
            }
        }
        Command::Cancel { ref id } => {
            print_summary(&Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?.cancel(id).await?, false)
        }
        Command::Best { ref id, ref out } => {
            let mut client = Client::connect(&addr, &token()?, cli.tls_ca.as_deref()).await?;
            let task = client.get(id).await?.task;
            let r = client.best(id).await?;
            let record = BestRecord {
                experiment_id: r.experiment_id,
                task,
                generation: r.generation,
                genome_id: r.genome_id,
                fitness: r.fitness.unwrap_or(f64::NAN),
                metrics: r.metrics.into_iter().collect(),
                genome: neatwalk_proto::genome_from_proto(&r.genome.unwrap_or_default()).map_err(anyhow::Error::msg)?,
                episodes: r.episodes.into_iter().map(neatwalk_coordinator::rpc::evaluation_from_proto).collect(),
            };
            std::fs::write(out, serde_json::to_string_pretty(&record)?)?;
            eprintln!("best genome (fitness {}) written to {}", record.fitness, out.display());
        }
        Command::Evaluate { ref genome, ref experiment, episodes, ref sets, workers, threads, ref episodes_csv } => {
            let text = std::fs::read_to_string(genome).with_context(|| format!("cannot read {}", genome.display()))?;
            let g = BestRecord::read_genome(&text).map_err(|e| anyhow::anyhow!("{}: {e}", genome.display()))?;
            let source = read_experiment(experiment, None)?;
            let eval = evaluation_experiment(&source, &g, episodes, sets)
                .map_err(|e| anyhow::anyhow!("{}: {e}", experiment.display()))?;
            let token = if cli.addr.is_some() { Some(token()?) } else { None };
            let remote = token.as_deref().map(|t| (addr.as_str(), t, cli.tls_ca.as_deref()));
            let results = neatwalk_coordinator::embedded::evaluate(&eval, remote, workers, threads).await?;
            let summary = summarise(&results);
            if let Some(path) = episodes_csv {
                EpisodeRow::write_all(path, &EpisodeRow::rows(&results))
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            print!("{}", summary.table());
            println!("{}", serde_json::to_string(&summary)?);
        }
        Command::Health => {
            let channel = neatwalk_proto::channel::connect(&addr, cli.tls_ca.as_deref()).await?;
            let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
            let r = health.check(tonic_health::pb::HealthCheckRequest { service: String::new() }).await?.into_inner();
            if r.status != tonic_health::pb::health_check_response::ServingStatus::Serving as i32 {
                bail!("not serving ({})", r.status);
            }
            println!("serving");
        }
        Command::Export { ref genome, ref format, ref name, ref out } => {
            let text = neatwalk_coordinator::export::from_file(genome, format, name)?;
            match out {
                Some(path) => std::fs::write(path, text)?,
                None => print!("{text}"),
            }
        }
        Command::Compare { ref dirs, ref out, threshold } => {
            if dirs.is_empty() {
                bail!("give at least one results folder");
            }
            print!("{}", neatwalk_coordinator::results::compare(dirs, threshold, out)?);
            eprintln!("chart written to {}", out.display());
        }
        Command::Report { ref id, ref data, ref out, ref gif_generations } => {
            let summary = neatwalk_coordinator::results::write(data, id, out, gif_generations.as_deref())?;
            println!("{}", serde_json::to_string_pretty(&summary)?);
        }
    }
    Ok(())
}

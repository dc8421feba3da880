//! `worker`: evaluate genomes for a coordinator, or replay a genome as a GIF.

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use neatwalk_eval::episode::EpisodeOptions;
use neatwalk_eval::task::{BipedTask, Objective};
use neatwalk_shared::{Genome, Network};
use neatwalk_worker::client::{WorkerOptions, run};
use std::path::PathBuf;

/// mimalloc, not glibc's malloc: see the workspace Cargo.toml.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "worker", version = concat!(env!("CARGO_PKG_VERSION"), " (", env!("NEATWALK_GIT_REV"), ")"), about = "neatwalk worker")]
struct Cli {
    /// Coordinator URL, e.g. http://coordinator:50051.
    #[arg(long, env = "NEATWALK_COORDINATOR")]
    connect: Option<String>,
    /// Evaluation threads (default, or 0: all cores).
    #[arg(long, env = "NEATWALK_WORKER_THREADS")]
    threads: Option<usize>,
    /// File holding the worker token (else NEATWALK_WORKER_TOKEN).
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// PEM file of CA certificates to trust for an https:// coordinator (besides the system's).
    #[arg(long, env = "NEATWALK_TLS_CA")]
    tls_ca: Option<PathBuf>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Draw a genome's episode as an animated GIF.
    Replay {
        /// A genome file the engine writes (`best/gen-NNNN.json`, `best.json`), or a bare genome.
        #[arg(long)]
        genome: PathBuf,
        /// The experiment file (its task and `[task]` settings).
        #[arg(long)]
        experiment: PathBuf,
        #[arg(long, default_value = "replay.gif")]
        out: PathBuf,
        /// Episode seed (default: 0).
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn replay(genome: &PathBuf, experiment: &PathBuf, out: &PathBuf, seed: u64) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(genome).with_context(|| format!("cannot read {}", genome.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text).context("genome file is not JSON")?;
    let genome: Genome =
        serde_json::from_value(value.get("genome").cloned().unwrap_or(value)).context("not a genome file")?;
    let exp: toml::Table = std::fs::read_to_string(experiment)?.parse().context("experiment file is not TOML")?;
    let task = exp
        .get("experiment")
        .and_then(|e| e.get("task"))
        .and_then(|t| t.as_str())
        .context("experiment.task missing")?;
    let objective = neatwalk_shared::TaskKind::parse(task)
        .and_then(Objective::of)
        .with_context(|| format!("replays are for biped tasks, not {task:?}"))?;
    let config = match exp.get("task") {
        Some(t) => t.clone().try_into().map_err(|e: toml::de::Error| anyhow::anyhow!("task: {}", e.message()))?,
        None => Default::default(),
    };
    let task = BipedTask::new(objective, config)?;
    let mut net = Network::compile(&genome)?;
    let every = (task.sim().config().physics_hz / 25.0).round().max(1.0) as u32;
    let t = task.episode(&mut net, seed, EpisodeOptions { frame_every: Some(every), ..Default::default() });
    let e = task.score(&t);
    let frames = neatwalk_render::replay::write_gif(&t, task.sim().robot(), std::fs::File::create(out)?)?;
    let pace = t.clock_hz.map_or(String::new(), |hz| format!(", clock {hz:.3} Hz on average"));
    println!(
        "{} frames, fitness {:.3}, distance {:.2} m, fell {}{pace}",
        frames, e.fitness, e.metrics["distance"], t.fell
    );
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    neatwalk_shared::logging::init("info");
    let cli = Cli::parse();
    if let Some(Command::Replay { genome, experiment, out, seed }) = &cli.command {
        return replay(genome, experiment, out, *seed);
    }
    let Some(url) = cli.connect else { bail!("give --connect URL (or a subcommand)") };
    let token = match &cli.token_file {
        Some(f) => std::fs::read_to_string(f)?.trim().to_string(),
        None => {
            std::env::var("NEATWALK_WORKER_TOKEN").context("no worker token: --token-file or NEATWALK_WORKER_TOKEN")?
        }
    };
    let threads =
        cli.threads.filter(|&n| n > 0).unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let name = format!("{}-{}", std::env::var("HOSTNAME").unwrap_or_else(|_| "worker".into()), std::process::id());
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("signal handler");
        tokio::select! { _ = tokio::signal::ctrl_c() => {}, _ = term.recv() => {} }
        let _ = tx.send(true);
    });
    run(WorkerOptions { url, token, tls_ca: cli.tls_ca, threads, name }, rx).await
}

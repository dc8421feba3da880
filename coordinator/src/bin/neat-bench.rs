//! `neat-bench`: seeded NEAT runs on XOR / double pole, the engine's own overhead, or the
//! speed of an exported C controller beside the Rust phenotype.
//! Prints a table, then one JSON object as the last line.

use anyhow::{Context, bail};
use clap::Parser;
use neatwalk_coordinator::bench;
use neatwalk_neat::{NeatConfig, Preset};

/// mimalloc, not glibc's malloc: see the workspace Cargo.toml.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    version,
    about = "NEAT benchmarks: xor, dpv, dpnv, engine (overhead per generation), export (ns per activation)"
)]
struct Args {
    /// `xor`, `dpv`, `dpnv`, `engine`, or `export`.
    task: String,
    /// Independent seeded runs.
    #[arg(long, default_value_t = 100)]
    runs: u64,
    /// `reference` or `canonical`.
    #[arg(long, default_value = "canonical")]
    preset: String,
    /// Runs in parallel (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Seed of the first run; run i uses seed + i.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// A run fails past this many evaluations (default: xor 100,000, dpv 100,000, dpnv 400,000).
    #[arg(long)]
    max_evaluations: Option<u64>,
    /// Override a NEAT config key, TOML syntax: `--set population_size=300`.
    #[arg(long = "set")]
    overrides: Vec<String>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    neatwalk_shared::logging::init("warn");
    let preset = match args.preset.as_str() {
        "reference" => Preset::Reference,
        "canonical" => Preset::Canonical,
        other => bail!("--preset: must be reference or canonical, got {other}"),
    };
    let mut table = toml::Table::try_from(bench::paper_config(&args.task, preset))?;
    for o in &args.overrides {
        let extra: toml::Table = o.parse().with_context(|| format!("--set {o}: expected key=value in TOML syntax"))?;
        table.extend(extra);
    }
    let config = NeatConfig::from_table(&table, "neat")?;
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if args.task == "export" {
        // A typical evolved walker: 15 hidden nodes (issue 7's ceiling) on the 90 direct genes.
        println!("{}", bench::export_speed(15, 10_000_000, 5)?);
        return Ok(());
    }
    if args.task == "engine" {
        let json = bench::engine_overhead(&config, args.seed);
        println!("{json}");
        return Ok(());
    }
    let Some(task) = bench::validation_task(&args.task, config.output_activation) else {
        bail!("unknown task {:?}: expected xor, dpv, dpnv, engine or export", args.task);
    };
    config.check_inputs(task.input_names().len() as u32, "neat")?;
    let max = args.max_evaluations.unwrap_or(if args.task == "dpnv" { 400_000 } else { 100_000 });
    let outcomes = bench::run_many(&args.task, &config, args.runs, args.seed, max, threads);
    println!(
        "{:>6} {:>7} {:>11} {:>6} {:>6} {:>6} {:>9}",
        "seed", "solved", "evaluations", "gens", "hidden", "conns", "wall_ms"
    );
    for o in &outcomes {
        println!(
            "{:>6} {:>7} {:>11} {:>6} {:>6} {:>6} {:>9.2}",
            o.seed, o.solved, o.evaluations, o.generations, o.hidden_nodes, o.enabled_connections, o.wall_ms
        );
    }
    println!("{}", bench::summary(&args.task, &config, &outcomes));
    Ok(())
}

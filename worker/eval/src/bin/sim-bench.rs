//! `sim-bench`: simulator cost and stability. Prints a table, then one JSON object as
//! the last line.

use clap::Parser;
use neatwalk_shared::biped::BipedConfig;

/// mimalloc, not glibc's malloc: see the workspace Cargo.toml.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(version, about = "Biped simulator benchmark")]
struct Args {
    /// Physics steps per second (default: the task default).
    #[arg(long)]
    hz: Option<f64>,
    /// Solver iterations per step.
    #[arg(long)]
    iterations: Option<usize>,
    /// Random-target episodes for the stability check.
    #[arg(long, default_value_t = 1000)]
    episodes: usize,
}

fn main() {
    let args = Args::parse();
    let mut config = BipedConfig::default();
    if let Some(hz) = args.hz {
        config.physics_hz = hz;
    }
    if let Some(it) = args.iterations {
        config.solver_iterations = it;
    }
    println!("{}", neatwalk_eval::bench::run(&config, args.episodes));
}

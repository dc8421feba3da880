//! `service-bench`: dispatch throughput, two-worker scaling, idle connections, 1,000 busy
//! simulated worker streams, submit latency of a 100,000-genome experiment, the first answer
//! of a coordinator restarted with one stored. Prints a table,
//! then one JSON object as the last line.

use neatwalk_coordinator::service_bench;

/// mimalloc, not glibc's malloc: see the workspace Cargo.toml.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    neatwalk_shared::logging::init("warn");
    if std::env::args().nth(1).as_deref() == Some("busy") {
        // The busy-streams measurement alone (for profiling it).
        let busy = service_bench::busy_streams(1000, std::time::Duration::from_millis(20), 20_000, 6).await?;
        println!("{}", serde_json::json!(busy));
        return Ok(());
    }
    let (rate, local_us) = service_bench::dispatch(20_000, 6).await?;
    let overhead_us = 1e6 / rate - local_us;
    println!(
        "dispatch: {rate:.0} XOR evaluations/s through gRPC (one worker); local evaluation {local_us:.2} us/genome; overhead {overhead_us:.2} us/genome"
    );
    let (one, two) = service_bench::scaling().await?;
    println!("biped, 200-genome generation: 1 worker {one:.0} ms, 2 workers {two:.0} ms: {:.2}x", one / two);
    let (open, done) = service_bench::idle_connections(256).await?;
    println!("idle worker connections held: {open}/256; an experiment beside them finished: {done}");
    let busy = service_bench::busy_streams(1000, std::time::Duration::from_millis(20), 20_000, 6).await?;
    println!(
        "1,000 simulated worker streams (20 ms per job, XOR population 20,000, 6 generations): utilisation {:.1} %, \
         {} streams used, {:.1} worker-s of work ({:.1} needed, the rest speculative copies) for {:.2} CPU-s \
         of the process: CPU share {:.2} %",
        busy.utilisation * 100.0,
        busy.streams_used,
        busy.work_seconds,
        busy.unique_work_seconds,
        busy.process_cpu_seconds,
        busy.cpu_share * 100.0
    );
    let (restart_list_ms, restart_rebuilt_ms) = service_bench::restart_latency(100_000).await?;
    println!(
        "restart with a stored 100,000-genome run (reference preset): first list answered after \
         {restart_list_ms:.1} ms; the run's engine back after {:.1} s",
        restart_rebuilt_ms / 1e3
    );
    // Last: the cancelled runs' populations are still being built when the bench ends.
    let submit_ms = service_bench::submit_latency(100_000, 3).await?;
    println!("submit of a 100,000-genome experiment (reference preset): {submit_ms:.1} ms (median of 3)");
    println!(
        "{}",
        serde_json::json!({
            "dispatch_evaluations_per_second": rate,
            "local_us_per_genome": local_us,
            "overhead_us_per_genome": overhead_us,
            "biped_generation_ms_1_worker": one,
            "biped_generation_ms_2_workers": two,
            "two_worker_speedup": one / two,
            "idle_connections_open": open,
            "experiment_beside_idle_finished": done,
            "busy_streams": busy,
            "submit_ms_population_100000": submit_ms,
            "restart_first_list_ms_population_100000": restart_list_ms,
            "restart_engine_rebuilt_ms_population_100000": restart_rebuilt_ms,
        })
    );
    Ok(())
}

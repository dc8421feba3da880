//! `service-bench`: dispatch throughput, two-worker scaling, idle connections. Prints a
//! table, then one JSON object as the last line.

use neatwalk_coordinator::service_bench;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    neatwalk_worker::logging::init("warn");
    let (rate, local_us) = service_bench::dispatch(20_000, 6).await?;
    let overhead_us = 1e6 / rate - local_us;
    println!(
        "dispatch: {rate:.0} XOR evaluations/s through gRPC (one worker); local evaluation {local_us:.2} us/genome; overhead {overhead_us:.2} us/genome"
    );
    let (one, two) = service_bench::scaling().await?;
    println!("biped, 200-genome generation: 1 worker {one:.0} ms, 2 workers {two:.0} ms: {:.2}x", one / two);
    let (open, done) = service_bench::idle_connections(256).await?;
    println!("idle worker connections held: {open}/256; an experiment beside them finished: {done}");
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
        })
    );
    Ok(())
}

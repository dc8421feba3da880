//! The `service-bench` measurements: dispatch throughput through gRPC, scaling over two
//! workers, and idle worker connections held.

use crate::cli::Embedded;
use crate::local::evaluate_pending;
use crate::neat::{NeatConfig, Population, Preset};
use crate::records::GenerationRecord;
use neatwalk_proto::v1;
use std::time::{Duration, Instant};

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("neatwalk-bench-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Runs an experiment on `workers` embedded workers of `threads` threads; returns the
/// per-generation stats.
pub async fn run(text: &str, workers: usize, threads: usize, name: &str) -> anyhow::Result<Vec<GenerationRecord>> {
    let data = scratch(name);
    let mut cluster = Embedded::start(&data).await?;
    for i in 0..workers {
        cluster.spawn_worker(threads, &format!("bench-{i}"));
    }
    let mut client = cluster.client().await?;
    let id = client.submit(text).await?;
    client.watch(&id, true).await?;
    let stats = crate::store::Store::open(&data)?
        .generations(&id)?
        .into_iter()
        .map(|g| g.record.map_err(anyhow::Error::msg))
        .collect::<anyhow::Result<_>>()?;
    cluster.shutdown().await;
    let _ = std::fs::remove_dir_all(&data);
    Ok(stats)
}

/// XOR genomes through one worker: evaluations/s end to end, and the cost of the same
/// evaluations done locally, per genome.
pub async fn dispatch(population: usize, generations: u64) -> anyhow::Result<(f64, f64)> {
    let text = format!(
        "[experiment]\ntask = \"xor\"\nseed = 1\n[budget]\ngenerations = {generations}\n[neat]\npreset = \"canonical\"\npopulation_size = {population}\n"
    );
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let stats = run(&text, 1, threads, "dispatch").await?;
    // The first generation warms up the batch size; take the median of the rest.
    let rates: Vec<f64> = stats.iter().skip(1).map(|s| s.evaluations_per_second).collect();
    let rate = crate::bench::median(&rates);
    let mut config = NeatConfig::preset(Preset::Canonical);
    config.population_size = population;
    let p = Population::new(config, 3, 1, 1);
    let task = neatwalk_shared::xor::Xor { output_activation: neatwalk_shared::Activation::SteepSigmoid };
    let start = Instant::now();
    let n = evaluate_pending(&p, &task, threads).len();
    let local_us = start.elapsed().as_secs_f64() * 1e6 / n as f64;
    Ok((rate, local_us))
}

/// Median wall time (ms) of a 200-genome biped generation on 1 and on 2 one-thread workers.
pub async fn scaling() -> anyhow::Result<(f64, f64)> {
    let text = "[experiment]\ntask = \"biped-stand\"\nseed = 1\n[budget]\ngenerations = 4\n[neat]\npreset = \"canonical\"\n\
                population_size = 200\nhidden_activation = \"two_tanh\"\noutput_activation = \"two_tanh\"\n";
    let wall = |s: Vec<GenerationRecord>| crate::bench::median(&s.iter().map(|g| g.wall_ms).collect::<Vec<_>>());
    let one = wall(run(text, 1, 1, "scale1").await?);
    let two = wall(run(text, 2, 1, "scale2").await?);
    Ok((one, two))
}

/// Opens `n` worker connections (each its own TCP connection and stream) that send a
/// hello and then nothing; returns how many are still open after a second, and whether
/// an XOR run still completes beside them.
pub async fn idle_connections(n: usize) -> anyhow::Result<(usize, bool)> {
    use neatwalk_proto::v1::worker_service_client::WorkerServiceClient;
    let data = scratch("idle");
    let mut cluster = Embedded::start(&data).await?;
    let mut streams = Vec::new();
    let mut senders = Vec::new();
    for i in 0..n {
        let channel = tonic::transport::Endpoint::from_shared(cluster.addr.clone())?.connect().await?;
        let mut client = WorkerServiceClient::new(channel);
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tx.send(v1::WorkerMessage {
            message: Some(v1::worker_message::Message::Hello(v1::Hello {
                worker_id: format!("idle-{i}"),
                tasks: vec!["xor".into()],
                determinism_domain: neatwalk_worker::registry::determinism_domain(),
                slots: 1,
                ..Default::default()
            })),
        })
        .await?;
        let request = crate::auth::with_token(
            tonic::Request::new(tokio_stream::wrappers::ReceiverStream::new(rx)),
            &cluster.tokens.worker,
        );
        streams.push(client.work(request).await.map(|r| r.into_inner()));
        senders.push(tx);
    }
    tokio::time::sleep(Duration::from_secs(1)).await;
    let open = streams.iter().filter(|s| s.is_ok()).count();
    cluster.spawn_worker(1, "real");
    let mut client = cluster.client().await?;
    let id = client
        .submit("[experiment]\ntask = \"xor\"\nseed = 1\n[budget]\ngenerations = 5\n[neat]\npreset = \"canonical\"\n")
        .await?;
    let done = client.watch(&id, true).await?.state == v1::ExperimentState::Finished as i32;
    drop(senders);
    drop(streams);
    cluster.shutdown().await;
    let _ = std::fs::remove_dir_all(&data);
    Ok((open, done))
}

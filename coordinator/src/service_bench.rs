//! The `service-bench` measurements: dispatch throughput through gRPC, scaling over two
//! workers, and idle worker connections held.

use crate::embedded::Embedded;
use crate::local::evaluate_pending;
use crate::records::GenerationRecord;
use neatwalk_neat::{NeatConfig, Population, Preset};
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
    let (cluster, _) = Embedded::start_with_workers(&data, workers, Some(threads)).await?;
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
    let task = neatwalk_eval::xor::Xor { output_activation: neatwalk_shared::Activation::SteepSigmoid };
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

/// The hello of a one-slot simulated worker that evaluates XOR.
fn xor_hello(name: &str) -> v1::WorkerMessage {
    v1::WorkerMessage {
        message: Some(v1::worker_message::Message::Hello(v1::Hello {
            worker_id: name.to_string(),
            tasks: vec!["xor".into()],
            determinism_domain: neatwalk_eval::registry::determinism_domain(),
            slots: 1,
            ..Default::default()
        })),
    }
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
        tx.send(xor_hello(&format!("idle-{i}"))).await?;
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

/// What [`busy_streams`] measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BusyStreams {
    pub streams: usize,
    pub job_delay_ms: f64,
    pub generations: u64,
    pub wall_seconds: f64,
    /// Worker seconds of work handed out (jobs answered x the fixed delay), speculative
    /// copies of slow leases included.
    pub work_seconds: f64,
    /// The part of it that was needed: each genome once (population x generations x delay).
    pub unique_work_seconds: f64,
    /// `work_seconds / (streams x wall_seconds)`: how busy the streams were kept.
    pub utilisation: f64,
    /// Streams that answered at least one lease.
    pub streams_used: usize,
    /// CPU seconds of the whole process (the coordinator and the simulated workers' gRPC).
    pub process_cpu_seconds: f64,
    /// `process_cpu_seconds / work_seconds`: an upper bound of the coordinator's CPU share.
    pub cpu_share: f64,
}

/// CPU seconds (user + system) this process has used, from /proc (Linux).
fn process_cpu_seconds() -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat")?;
    // Fields after the command name (which may hold spaces, inside parentheses).
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or_default();
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of the line (11 and 12 after the name), in
    // clock ticks of 1/100 s on Linux.
    Ok((ticks(11) + ticks(12)) / 100.0)
}

/// `n` simulated worker streams (in-process, over gRPC, `n / 100` connections) that each
/// take a lease, wait `job_delay` per job as if evaluating, answer with the real XOR
/// evaluation and ask for more; one XOR run of `population` genomes over them. Measures
/// how busy the streams were kept and what the process spent to keep them so.
pub async fn busy_streams(
    n: usize,
    job_delay: Duration,
    population: usize,
    generations: u64,
) -> anyhow::Result<BusyStreams> {
    use neatwalk_proto::v1::worker_service_client::WorkerServiceClient;
    use neatwalk_shared::Task;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};
    let data = scratch("busy");
    let cluster = Embedded::start(&data).await?;
    let answered = Arc::new(AtomicU64::new(0));
    let used = Arc::new(AtomicU64::new(0));
    let mut channels = Vec::new();
    for _ in 0..n.div_ceil(100) {
        channels.push(tonic::transport::Endpoint::from_shared(cluster.addr.clone())?.connect().await?);
    }
    let mut tasks = Vec::new();
    for i in 0..n {
        let mut client = WorkerServiceClient::new(channels[i / 100].clone());
        let (tx, rx) = tokio::sync::mpsc::channel::<v1::WorkerMessage>(8);
        let send = |m| v1::WorkerMessage { message: Some(m) };
        tx.send(xor_hello(&format!("sim-{i}"))).await?;
        tx.send(send(v1::worker_message::Message::Credit(v1::Credit { slots: 2 }))).await?;
        let request = crate::auth::with_token(
            tonic::Request::new(tokio_stream::wrappers::ReceiverStream::new(rx)),
            &cluster.tokens.worker,
        );
        let mut inbound = client.work(request).await?.into_inner();
        let (answered, used) = (answered.clone(), used.clone());
        tasks.push(tokio::spawn(async move {
            let xor = neatwalk_eval::xor::Xor { output_activation: neatwalk_shared::Activation::SteepSigmoid };
            let mut first = true;
            while let Ok(Some(msg)) = inbound.message().await {
                let Some(v1::coordinator_message::Message::Assignment(a)) = msg.message else { continue };
                tokio::time::sleep(job_delay * a.genomes.len() as u32).await;
                let results = a
                    .genomes
                    .iter()
                    .map(|job| {
                        let outcome = match job.genome.as_ref().map(neatwalk_proto::genome_from_proto) {
                            Some(Ok(g)) => match neatwalk_shared::Network::compile(&g) {
                                Ok(mut net) => {
                                    let e = xor.evaluate(&mut net, job.seed);
                                    v1::genome_result::Outcome::Evaluation(v1::Evaluation {
                                        fitness: e.fitness,
                                        solved: e.solved,
                                        metrics: e.metrics.into_iter().collect(),
                                    })
                                }
                                Err(e) => v1::genome_result::Outcome::Failure(e.to_string()),
                            },
                            _ => v1::genome_result::Outcome::Failure("no genome".into()),
                        };
                        v1::GenomeResult { genome_id: job.genome_id, episode: job.episode, outcome: Some(outcome) }
                    })
                    .collect();
                answered.fetch_add(a.genomes.len() as u64, Ordering::Relaxed);
                if first {
                    used.fetch_add(1, Ordering::Relaxed);
                    first = false;
                }
                let result = v1::LeaseResult { lease_id: a.lease_id, results };
                if tx.send(send(v1::worker_message::Message::Result(result))).await.is_err()
                    || tx.send(send(v1::worker_message::Message::Credit(v1::Credit { slots: 1 }))).await.is_err()
                {
                    return;
                }
            }
        }));
    }
    let mut client = cluster.client().await?;
    let text = format!(
        "[experiment]\ntask = \"xor\"\nseed = 1\n[budget]\ngenerations = {generations}\n[neat]\npreset = \"canonical\"\npopulation_size = {population}\n"
    );
    let (cpu0, start) = (process_cpu_seconds()?, Instant::now());
    let id = client.submit(&text).await?;
    let end = client.watch(&id, true).await?;
    let (wall, cpu) = (start.elapsed().as_secs_f64(), process_cpu_seconds()? - cpu0);
    anyhow::ensure!(end.state == v1::ExperimentState::Finished as i32, "the run ended as {:?}", end.state);
    for t in &tasks {
        t.abort();
    }
    cluster.shutdown().await;
    let _ = std::fs::remove_dir_all(&data);
    let work = answered.load(Ordering::Relaxed) as f64 * job_delay.as_secs_f64();
    Ok(BusyStreams {
        streams: n,
        job_delay_ms: job_delay.as_secs_f64() * 1e3,
        generations,
        wall_seconds: wall,
        work_seconds: work,
        unique_work_seconds: (population as u64 * generations) as f64 * job_delay.as_secs_f64(),
        utilisation: work / (n as f64 * wall),
        streams_used: used.load(Ordering::Relaxed) as usize,
        process_cpu_seconds: cpu,
        cpu_share: cpu / work,
    })
}

/// Milliseconds a client waits for `SubmitExperiment` of an XOR experiment of `population`
/// genomes (reference preset, whose speciation of a first population is quadratic), the
/// median of `repeats` submissions; each run is cancelled at once.
pub async fn submit_latency(population: usize, repeats: usize) -> anyhow::Result<f64> {
    let data = scratch("submit");
    let cluster = Embedded::start(&data).await?;
    let mut client = cluster.client().await?;
    let text = format!(
        "[experiment]\ntask = \"xor\"\nseed = 1\n[budget]\ngenerations = 1\n[neat]\npreset = \"reference\"\n\
         population_size = {population}\nmax_population = {population}\n"
    );
    let mut ms = Vec::new();
    for _ in 0..repeats {
        let start = Instant::now();
        let id = client.submit(&text).await?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
        client.cancel(&id).await?;
    }
    cluster.shutdown().await;
    let _ = std::fs::remove_dir_all(&data);
    Ok(crate::bench::median(&ms))
}

/// A restart with a stored `population`-genome run (XOR, reference preset) whose engine
/// must be rebuilt: how long after the restart the first `ListExperiments` is answered,
/// and how long until the run's engine is back (its `GetBestGenome` answers), in ms.
pub async fn restart_latency(population: usize) -> anyhow::Result<(f64, f64)> {
    let data = scratch("restart");
    let text = format!(
        "[experiment]\ntask = \"xor\"\nseed = 1\n[budget]\ngenerations = 1\n[neat]\npreset = \"reference\"\n\
         population_size = {population}\nmax_population = {population}\n"
    );
    let cluster = Embedded::start(&data).await?;
    let id = cluster.client().await?.submit(&text).await?;
    // GetBestGenome waits for the run's engine ("no generation finished yet" then): once
    // it answers, the first build is done and cannot compete with the one measured.
    let _ = cluster.client().await?.best(&id).await;
    cluster.shutdown().await;
    let start = Instant::now();
    let cluster = Embedded::start(&data).await?;
    let mut client = cluster.client().await?;
    let listed = client.list().await?;
    let first_list_ms = start.elapsed().as_secs_f64() * 1e3;
    anyhow::ensure!(listed.iter().any(|e| e.experiment_id == id), "the restarted coordinator does not list {id}");
    let _ = client.best(&id).await;
    let rebuilt_ms = start.elapsed().as_secs_f64() * 1e3;
    cluster.shutdown().await;
    let _ = std::fs::remove_dir_all(&data);
    Ok((first_list_ms, rebuilt_ms))
}

//! The worker process: one stream to the coordinator, batches evaluated on local
//! threads, reconnection with backoff and jitter, and a graceful drain.
//!
//! The worker is stateless: it caches tasks by hash for the life of a stream and holds
//! nothing else. A malformed genome or a panicking evaluation becomes a failure for that
//! genome; the worker lives on.

use neatwalk_eval::registry::{self, TaskConfig};
use neatwalk_proto::genome_from_proto;
use neatwalk_proto::v1::{self, coordinator_message, worker_message, worker_service_client::WorkerServiceClient};
use neatwalk_shared::{Network, Task};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, watch};

/// How a worker connects and works.
#[derive(Clone, Debug)]
pub struct WorkerOptions {
    /// `http://host:port` (or `https://`).
    pub url: String,
    pub token: String,
    /// PEM roots to trust for an `https://` URL, besides the system's.
    pub tls_ca: Option<std::path::PathBuf>,
    pub threads: usize,
    /// A name for the coordinator's logs.
    pub name: String,
}

/// Evaluates one batch on `threads` threads; results in job order.
pub fn evaluate_batch(task: &dyn Task, jobs: &[v1::GenomeJob], threads: usize) -> Vec<v1::GenomeResult> {
    // Each thread compiles job after job into one network's buffers.
    neatwalk_eval::parallel::map_in_order_with(jobs, threads, Network::default, |network, job| v1::GenomeResult {
        genome_id: job.genome_id,
        episode: job.episode,
        outcome: Some(evaluate_job(network, task, job)),
    })
}

fn evaluate_job(network: &mut Network, task: &dyn Task, job: &v1::GenomeJob) -> v1::genome_result::Outcome {
    use v1::genome_result::Outcome;
    let genome = match job.genome.as_ref().ok_or("no genome".to_string()).and_then(genome_from_proto) {
        Ok(g) => g,
        Err(e) => return Outcome::Failure(format!("malformed genome: {e}")),
    };
    if let Err(e) = network.recompile(&genome) {
        return Outcome::Failure(format!("malformed genome: {e}"));
    }
    // A panic may leave the network half-activated; the next job recompiles all of it.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| task.evaluate(network, job.seed))) {
        Ok(e) if e.fitness.is_finite() => Outcome::Evaluation(v1::Evaluation {
            fitness: e.fitness,
            solved: e.solved,
            metrics: e.metrics.into_iter().collect(),
        }),
        Ok(e) => Outcome::Failure(format!("non-finite fitness {}", e.fitness)),
        Err(panic) => {
            let what =
                panic.downcast_ref::<String>().cloned().or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()));
            Outcome::Failure(format!("evaluation panicked: {}", what.unwrap_or_default()))
        }
    }
}

/// How often to renew leases that last `lease_ms`.
pub fn heartbeat_interval(lease_ms: u64) -> Duration {
    Duration::from_millis((lease_ms / 4).clamp(10, 1000))
}

fn message(m: worker_message::Message) -> v1::WorkerMessage {
    v1::WorkerMessage { message: Some(m) }
}

/// Works until `shutdown` turns true, reconnecting after every lost stream.
pub async fn run(options: WorkerOptions, mut shutdown: watch::Receiver<bool>) -> anyhow::Result<()> {
    let mut backoff = Duration::from_millis(100);
    let mut jitter = neatwalk_shared::seed::splitmix64(std::process::id() as u64);
    loop {
        if *shutdown.borrow() {
            return Ok(());
        }
        match session(&options, shutdown.clone()).await {
            Ok(()) if *shutdown.borrow() => return Ok(()),
            Ok(()) => backoff = Duration::from_millis(100),
            Err(e) => tracing::warn!(error = %e, "session ended"),
        }
        jitter = neatwalk_shared::seed::splitmix64(jitter);
        let wait = backoff + Duration::from_millis(jitter % (backoff.as_millis() as u64 + 1));
        tracing::info!(wait_ms = wait.as_millis() as u64, "reconnecting");
        tokio::select! {
            _ = tokio::time::sleep(wait) => {}
            _ = shutdown.changed() => {}
        }
        backoff = (backoff * 2).min(Duration::from_secs(5));
    }
}

/// One stream: hello, credit, then assignments until the stream ends or we drain.
async fn session(options: &WorkerOptions, mut shutdown: watch::Receiver<bool>) -> anyhow::Result<()> {
    let channel = neatwalk_proto::channel::connect(&options.url, options.tls_ca.as_deref()).await?;
    let token: tonic::metadata::MetadataValue<_> = format!("Bearer {}", options.token).parse()?;
    let mut client = WorkerServiceClient::with_interceptor(channel, move |mut r: tonic::Request<()>| {
        r.metadata_mut().insert("authorization", token.clone());
        Ok(r)
    })
    .max_decoding_message_size(64 * 1024 * 1024)
    .max_encoding_message_size(64 * 1024 * 1024);
    let (tx, rx) = mpsc::channel::<v1::WorkerMessage>(64);
    tx.send(message(worker_message::Message::Hello(v1::Hello {
        worker_id: options.name.clone(),
        tasks: neatwalk_shared::TaskKind::ALL.map(|t| t.name().to_string()).to_vec(),
        build: format!(
            "neatwalk {} ({})",
            env!("CARGO_PKG_VERSION"),
            option_env!("NEATWALK_GIT_REV").unwrap_or("unknown")
        ),
        determinism_domain: registry::determinism_domain(),
        slots: options.threads as u32,
    })))
    .await?;
    // One batch running, one waiting.
    tx.send(message(worker_message::Message::Credit(v1::Credit { slots: 2 }))).await?;
    let mut inbound = client.work(tokio_stream::wrappers::ReceiverStream::new(rx)).await?.into_inner();
    tracing::info!(url = %options.url, threads = options.threads, "connected");

    let active: Arc<Mutex<BTreeSet<u64>>> = Arc::default();
    let cancelled: Arc<Mutex<BTreeSet<u64>>> = Arc::default();
    // Heartbeats come four times per lease (at most once a second), so a healthy lease
    // never expires however short the coordinator makes them.
    let (lease_ms_tx, mut lease_ms) = watch::channel(10_000u64);
    let heartbeat = {
        let (tx, active) = (tx.clone(), active.clone());
        tokio::spawn(async move {
            loop {
                let every = heartbeat_interval(*lease_ms.borrow_and_update());
                tokio::select! {
                    _ = tokio::time::sleep(every) => {}
                    _ = lease_ms.changed() => continue,
                }
                let lease_ids: Vec<u64> = active.lock().unwrap_or_else(|p| p.into_inner()).iter().copied().collect();
                if tx.send(message(worker_message::Message::Heartbeat(v1::Heartbeat { lease_ids }))).await.is_err() {
                    return;
                }
            }
        })
    };
    let (work_tx, mut work_rx) = mpsc::unbounded_channel::<(v1::Assignment, Arc<dyn Task>)>();
    let evaluator = {
        let (tx, active, cancelled, threads) = (tx.clone(), active.clone(), cancelled.clone(), options.threads);
        tokio::spawn(async move {
            while let Some((a, task)) = work_rx.recv().await {
                if cancelled.lock().unwrap_or_else(|p| p.into_inner()).remove(&a.lease_id) {
                    active.lock().unwrap_or_else(|p| p.into_inner()).remove(&a.lease_id);
                    let _ = tx.send(message(worker_message::Message::Credit(v1::Credit { slots: 1 }))).await;
                    continue;
                }
                let lease_id = a.lease_id;
                let results = tokio::task::spawn_blocking(move || evaluate_batch(task.as_ref(), &a.genomes, threads))
                    .await
                    .unwrap_or_default();
                active.lock().unwrap_or_else(|p| p.into_inner()).remove(&lease_id);
                if tx
                    .send(message(worker_message::Message::Result(v1::LeaseResult { lease_id, results })))
                    .await
                    .is_err()
                    || tx.send(message(worker_message::Message::Credit(v1::Credit { slots: 1 }))).await.is_err()
                {
                    return;
                }
            }
        })
    };
    let mut tasks: BTreeMap<String, Arc<dyn Task>> = BTreeMap::new();
    let mut draining = false;
    let outcome = loop {
        tokio::select! {
            msg = inbound.message() => {
                let msg = match msg {
                    Ok(Some(m)) => m,
                    Ok(None) => break Ok(()),
                    Err(status) => break Err(anyhow::anyhow!("coordinator: {}", status.message())),
                };
                match msg.message {
                    Some(coordinator_message::Message::Assignment(a)) => {
                        if a.lease_ms > 0 && a.lease_ms < *lease_ms_tx.borrow() {
                            let _ = lease_ms_tx.send(a.lease_ms);
                        }
                        if let Some(spec) = &a.task {
                            let built = toml::from_str::<TaskConfig>(&spec.config_toml)
                                .map_err(|e| e.to_string())
                                .and_then(|c| registry::build_task(&spec.name, &c));
                            match built {
                                Ok(t) => { tasks.insert(spec.hash.clone(), Arc::from(t)); }
                                Err(e) => tracing::error!(task = %spec.name, error = %e, "cannot build task"),
                            }
                        }
                        match tasks.get(&a.task_hash) {
                            Some(task) => {
                                active.lock().unwrap_or_else(|p| p.into_inner()).insert(a.lease_id);
                                let _ = work_tx.send((a, task.clone()));
                            }
                            None => {
                                let results = a.genomes.iter().map(|g| v1::GenomeResult {
                                    genome_id: g.genome_id,
                                    episode: g.episode,
                                    outcome: Some(v1::genome_result::Outcome::Failure(format!("unknown task hash {}", a.task_hash))),
                                }).collect();
                                let _ = tx.send(message(worker_message::Message::Result(v1::LeaseResult { lease_id: a.lease_id, results }))).await;
                                let _ = tx.send(message(worker_message::Message::Credit(v1::Credit { slots: 1 }))).await;
                            }
                        }
                    }
                    Some(coordinator_message::Message::Cancel(c)) => {
                        cancelled.lock().unwrap_or_else(|p| p.into_inner()).insert(c.lease_id);
                    }
                    Some(coordinator_message::Message::Drain(_)) => draining = true,
                    None => {}
                }
            }
            _ = shutdown.changed(), if !draining => {
                draining = true;
                tracing::info!("draining: finishing the current batches");
                let _ = tx.send(message(worker_message::Message::Draining(v1::Draining {}))).await;
            }
        }
        if draining && active.lock().unwrap_or_else(|p| p.into_inner()).is_empty() {
            break Ok(());
        }
    };
    heartbeat.abort();
    drop(work_tx);
    if draining {
        // Let the last results go out before the stream closes.
        let _ = tokio::time::timeout(Duration::from_secs(8), evaluator).await;
    } else {
        evaluator.abort();
    }
    outcome
}

#[cfg(test)]
mod tests {
    use super::*;
    use neatwalk_eval::xor::Xor;
    use neatwalk_proto::genome_to_proto;
    use neatwalk_shared::{Activation, ConnectionGene, Evaluation, Genome, NodeGene, NodeId, NodeKind};

    /// XOR, but an evaluation with seed 13 panics halfway, with the network mid-use.
    struct PanicsOn13(Xor);

    impl Task for PanicsOn13 {
        fn name(&self) -> &str {
            "xor"
        }
        fn input_names(&self) -> Vec<String> {
            self.0.input_names()
        }
        fn output_names(&self) -> Vec<String> {
            self.0.output_names()
        }
        fn evaluate(&self, network: &mut Network, seed: u64) -> Evaluation {
            let mut out = [0.0];
            network.activate(&[1.0, 1.0, 1.0], &mut out);
            assert_ne!(seed, 13, "evaluation 13 fails");
            self.0.evaluate(network, seed)
        }
    }

    /// A 3-1 genome with `hidden` hidden nodes in a chain from input 0 to the output.
    fn chain(hidden: u32, weight: f64) -> Genome {
        let mut g = Genome::empty(3, 1, Activation::SteepSigmoid);
        let mut from = 0;
        for k in 0..hidden {
            let id = 4 + k;
            g.insert_node(NodeGene { id: NodeId(id), kind: NodeKind::Hidden, bias: 0.1, activation: Activation::Tanh });
            let c = ConnectionGene {
                innovation: u64::from(k),
                input: NodeId(from),
                output: NodeId(id),
                weight,
                enabled: true,
            };
            g.insert_connection(c);
            from = id;
        }
        let c =
            ConnectionGene { innovation: 100, input: NodeId(from), output: NodeId(3), weight: -weight, enabled: true };
        g.insert_connection(c);
        g.insert_connection(ConnectionGene {
            innovation: 101,
            input: NodeId(1),
            output: NodeId(3),
            weight,
            enabled: true,
        });
        g
    }

    fn job(genome_id: u64, seed: u64, genome: &Genome) -> v1::GenomeJob {
        v1::GenomeJob { genome_id, seed, genome: Some(genome_to_proto(genome)), episode: 0 }
    }

    #[test]
    fn a_failed_job_leaves_nothing_behind_for_the_next_on_the_same_thread() {
        let task = PanicsOn13(Xor { output_activation: Activation::SteepSigmoid });
        let (small, large) = (chain(1, 2.0), chain(6, -1.5));
        // A cycle: valid on the wire, refused when compiled.
        let mut cyclic = chain(2, 1.0);
        cyclic.insert_connection(ConnectionGene {
            innovation: 102,
            input: NodeId(5),
            output: NodeId(4),
            weight: 1.0,
            enabled: true,
        });
        let jobs = [
            job(1, 1, &small),
            job(2, 2, &large),
            job(3, 3, &cyclic),
            job(4, 4, &small),
            job(5, 13, &large),
            job(6, 6, &small),
            job(7, 7, &large),
        ];
        // One thread: every job is compiled into the same network, after whatever the
        // previous job left there.
        let batch = evaluate_batch(&task, &jobs, 1);
        let alone = |j: &v1::GenomeJob| evaluate_batch(&task, std::slice::from_ref(j), 1).remove(0);
        for (r, j) in batch.iter().zip(&jobs) {
            assert_eq!(r, &alone(j), "job {} differs from the same job on a fresh thread", j.genome_id);
        }
        let failure = |i: usize| match &batch[i].outcome {
            Some(v1::genome_result::Outcome::Failure(f)) => f.clone(),
            other => panic!("job {} should fail: {other:?}", i + 1),
        };
        assert!(failure(2).starts_with("malformed genome"), "{}", failure(2));
        assert!(failure(4).starts_with("evaluation panicked"), "{}", failure(4));
        assert!(
            batch
                .iter()
                .enumerate()
                .filter(|(i, _)| ![2, 4].contains(i))
                .all(|(_, r)| matches!(r.outcome, Some(v1::genome_result::Outcome::Evaluation(_))))
        );
    }
}

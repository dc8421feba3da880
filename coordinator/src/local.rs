//! Evaluating a generation on local threads.
//!
//! The same ask/tell loop the service runs over gRPC, without the wire: used by the
//! benchmarks and by tests. Results are told in genome-id order, so the run is the same
//! whatever the thread count.

use neatwalk_neat::Population;
use neatwalk_shared::{Evaluation, Genome, Network, Task};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Evaluates every pending genome of the current generation with `threads` threads and
/// returns `(genome id, evaluation)` in id order. Does not tell the population.
pub fn evaluate_pending(population: &Population, task: &dyn Task, threads: usize) -> Vec<(u64, Evaluation)> {
    let jobs: Vec<_> = population.pending().map(|m| (m.id, &m.genome, population.evaluation_seed(m.id))).collect();
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<Evaluation>> = vec![None; jobs.len()];
    let threads = threads.clamp(1, jobs.len().max(1));
    if threads == 1 {
        // No thread to spawn: the benchmarks run one population per core this way.
        return jobs.iter().map(|(id, genome, seed)| (*id, evaluate_one(task, genome, *seed))).collect();
    }
    let chunks: Vec<Vec<(usize, Evaluation)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some((_, genome, seed)) = jobs.get(i) else { break };
                        done.push((i, evaluate_one(task, genome, *seed)));
                    }
                    done
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("evaluation thread")).collect()
    });
    for (i, e) in chunks.into_iter().flatten() {
        results[i] = Some(e);
    }
    jobs.iter().zip(results).map(|((id, _, _), e)| (*id, e.expect("every job evaluated"))).collect()
}

fn evaluate_one(task: &dyn Task, genome: &Genome, seed: u64) -> Evaluation {
    // The engine only produces valid genomes (property-tested).
    let mut net = Network::compile(genome).expect("engine genome is valid");
    task.evaluate(&mut net, seed)
}

/// Evaluates and tells the whole current generation; returns the evaluations in id order.
pub fn evaluate_generation(population: &mut Population, task: &dyn Task, threads: usize) -> Vec<(u64, Evaluation)> {
    let results = evaluate_pending(population, task, threads);
    for (id, e) in &results {
        population.tell(*id, e.fitness).expect("a fresh fitness for a pending genome");
    }
    results
}

/// Evaluates one genome on the episodes `seeds` with `threads` threads; evaluations in
/// seed order (the report's generalisation table).
pub fn evaluate_episodes(task: &dyn Task, genome: &Genome, seeds: &[u64], threads: usize) -> Vec<Evaluation> {
    let next = AtomicUsize::new(0);
    let threads = threads.clamp(1, seeds.len().max(1));
    let mut done: Vec<(usize, Evaluation)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&seed) = seeds.get(i) else { break };
                        out.push((i, evaluate_one(task, genome, seed)));
                    }
                    out
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("evaluation thread")).collect()
    });
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, e)| e).collect()
}

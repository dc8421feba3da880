//! Evaluating a generation on local threads.
//!
//! The same ask/tell loop the service runs over gRPC, without the wire: used by the
//! benchmarks and by tests. Results are told in genome-id order, so the run is the same
//! whatever the thread count.

use neatwalk_eval::parallel::map_in_order_with;
use neatwalk_neat::Population;
use neatwalk_shared::{Evaluation, Genome, GenomeError, Network, Task};

/// Evaluates every pending genome of the current generation with `threads` threads and
/// returns `(genome id, evaluation)` in id order. Does not tell the population.
pub fn evaluate_pending(population: &Population, task: &dyn Task, threads: usize) -> Vec<(u64, Evaluation)> {
    // Sized up front: collected from a filter, the list would grow by reallocation.
    let mut jobs = Vec::with_capacity(population.members().len());
    jobs.extend(population.pending().map(|m| (m.id, &m.genome, population.evaluation_seed(m.id))));
    // One thread runs in line: the benchmarks run one population per core this way. Each
    // thread compiles genome after genome into one network's buffers.
    map_in_order_with(&jobs, threads, Network::default, |net, &(id, genome, seed)| {
        (id, evaluate_into(net, task, genome, seed))
    })
}

/// Compiles `genome`, valid, into `net`, reusing its buffers, and evaluates it.
fn evaluate_into(net: &mut Network, task: &dyn Task, genome: &Genome, seed: u64) -> Evaluation {
    // The genome comes from this process's engine, which only breeds valid genomes
    // (property-tested); debug builds check it anyway.
    net.recompile_trusted(genome);
    task.evaluate(net, seed)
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
/// seed order (the report's generalisation table). The genome may come from the store or
/// a file, so it is checked first, once for all the episodes.
pub fn evaluate_episodes(
    task: &dyn Task,
    genome: &Genome,
    seeds: &[u64],
    threads: usize,
) -> Result<Vec<Evaluation>, GenomeError> {
    genome.validate()?;
    Ok(map_in_order_with(seeds, threads, Network::default, |net, &seed| evaluate_into(net, task, genome, seed)))
}

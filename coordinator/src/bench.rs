//! The `neat-bench` benchmark: seeded NEAT runs on the validation tasks, and the engine's
//! own overhead per generation.

use crate::local::evaluate_generation;
pub use neatwalk_eval::bench::median;
use neatwalk_eval::double_pole::DoublePole;
use neatwalk_eval::parallel::map_in_order;
use neatwalk_eval::xor::Xor;
use neatwalk_neat::{NeatConfig, Population, Preset};
use neatwalk_shared::{Activation, Evaluation, Network, Task};
use std::time::Instant;

/// The outcome of one seeded run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunOutcome {
    pub seed: u64,
    pub solved: bool,
    pub evaluations: u64,
    pub generations: u64,
    pub hidden_nodes: usize,
    pub enabled_connections: usize,
    pub generalisation: Option<f64>,
    pub wall_ms: f64,
}

/// A validation task by name, reading its output on the range of `output_activation`.
pub fn validation_task(name: &str, output_activation: Activation) -> Option<Box<dyn Task>> {
    match name {
        "xor" => Some(Box::new(Xor { output_activation })),
        "dpv" => Some(Box::new(DoublePole { velocities: true, output_activation })),
        "dpnv" => Some(Box::new(DoublePole { velocities: false, output_activation })),
        _ => None,
    }
}

/// The paper's settings for a task on top of a preset (DPNV: population 1,000,
/// c3 = 3.0, delta_t = 4.0, as NEAT-BENCHMARKS.md gives them, recurrent networks, which
/// carry the velocities the inputs lack, and from Stanley's code, which the paper's runs
/// had: the delta coding after 20 generations without a better best, its mating mix,
/// 40 % of crossovers averaging matching weights and 20 % of their children unmutated,
/// and the weight steps of its non-Markov runs, at most 2.5 where the preset takes 4.0
/// (goNEAT's port of that code; over seeds 1-100 half the evaluations, docs/RESULTS.md,
/// "Smaller weight steps").
pub fn paper_config(task: &str, preset: Preset) -> NeatConfig {
    let mut c = NeatConfig::preset(preset);
    if task == "dpnv" && preset == Preset::Canonical {
        c.population_size = 1000;
        c.weight_coefficient = 3.0;
        c.compatibility_threshold = 4.0;
        c.network = neatwalk_shared::NetworkKind::Recurrent;
        c.population_stagnation_generations = 20;
        c.crossover_average_prob = 0.4;
        c.mate_only_prob = 0.2;
        c.weight_perturb_power = 2.5;
    }
    c
}

/// Runs NEAT on `task` until a verified solution or `max_evaluations`.
pub fn run_once(task: &dyn Task, config: &NeatConfig, seed: u64, max_evaluations: u64) -> RunOutcome {
    let start = Instant::now();
    let inputs = task.input_names().len() as u32;
    let outputs = task.output_names().len() as u32;
    let mut population = Population::new(config.clone(), inputs, outputs, seed);
    let mut evaluations = 0u64;
    loop {
        let results = evaluate_generation(&mut population, task, 1);
        evaluations += results.len() as u64;
        let candidate = if task.name() == "dpnv" {
            species_champion_to_check(&population, &results)
        } else {
            fittest_claiming_solution(&results)
        };
        if let Some((id, e)) = candidate.filter(|(_, e)| e.solved) {
            let member = population.member(*id).expect("member");
            let mut net = Network::compile(&member.genome).expect("valid");
            let verified = task.verify_solution(&mut net, e);
            tracing::debug!(
                seed,
                generation = population.generation(),
                solved = verified.solved,
                metrics = ?verified.metrics,
                "candidate checked"
            );
            if verified.solved {
                return RunOutcome {
                    seed,
                    solved: true,
                    evaluations,
                    generations: population.generation() + 1,
                    hidden_nodes: member.genome.hidden_count(),
                    enabled_connections: member.genome.enabled_count(),
                    generalisation: verified.metrics.get("generalisation").copied(),
                    wall_ms: start.elapsed().as_secs_f64() * 1e3,
                };
            }
        }
        if evaluations >= max_evaluations {
            return RunOutcome {
                seed,
                solved: false,
                evaluations,
                generations: population.generation() + 1,
                hidden_nodes: 0,
                enabled_connections: 0,
                generalisation: None,
                wall_ms: start.elapsed().as_secs_f64() * 1e3,
            };
        }
        let stats = population.advance().expect("engine advances");
        tracing::debug!(
            seed,
            generation = stats.generation,
            max = stats.max_fitness,
            mean = stats.mean_fitness,
            species = stats.species.len(),
            best_hidden = stats.best_hidden_nodes,
            evaluations,
            "generation"
        );
    }
}

/// The candidate checked on XOR and DPV: the fittest member that claims a solution (their
/// claims need no further check).
pub fn fittest_claiming_solution(results: &[(u64, Evaluation)]) -> Option<&(u64, Evaluation)> {
    results.iter().filter(|(_, e)| e.solved).max_by(|a, b| a.1.fitness.total_cmp(&b.1.fitness).then(b.0.cmp(&a.0)))
}

/// The one genome per generation that Stanley's DPNV code puts to the 100,000-step and
/// generalisation tests: the champion of the fittest species whose best rose this
/// generation, or of the fittest species when none rose. Checking the top genome alone
/// tests the same lineage again and again once it balances without generalising; this
/// rule moves on to other species, at one check per generation all the same.
pub fn species_champion_to_check<'r>(
    population: &Population,
    results: &'r [(u64, Evaluation)],
) -> Option<&'r (u64, Evaluation)> {
    let fitness_of = |index: usize| {
        let id = population.members()[index].id;
        results.binary_search_by_key(&id, |(i, _)| *i).ok().map(|r| &results[r])
    };
    let mut champions: Vec<(&(u64, Evaluation), bool)> = population
        .species()
        .iter()
        .filter_map(|s| {
            let champion = s
                .members
                .iter()
                .filter_map(|&m| fitness_of(m))
                .max_by(|a, b| a.1.fitness.total_cmp(&b.1.fitness).then(b.0.cmp(&a.0)))?;
            let rose = s.best_score.is_none_or(|best| population.score(champion.1.fitness) > best);
            Some((champion, rose))
        })
        .collect();
    champions.sort_by(|a, b| b.0.1.fitness.total_cmp(&a.0.1.fitness).then(a.0.0.cmp(&b.0.0)));
    champions.iter().find(|(_, rose)| *rose).or(champions.first()).map(|(c, _)| *c)
}

/// Runs `runs` seeded runs (seeds `first_seed..`) on `threads` threads; outcomes in seed order.
pub fn run_many(
    task_name: &str,
    config: &NeatConfig,
    runs: u64,
    first_seed: u64,
    max_evaluations: u64,
    threads: usize,
) -> Vec<RunOutcome> {
    let task = validation_task(task_name, config.output_activation).expect("known task");
    let seeds: Vec<u64> = (first_seed..first_seed + runs).collect();
    map_in_order(&seeds, threads, |&seed| run_once(task.as_ref(), config, seed, max_evaluations))
}

/// The summary line `neat-bench` prints last.
pub fn summary(task: &str, config: &NeatConfig, outcomes: &[RunOutcome]) -> serde_json::Value {
    let preset = config.preset;
    let solved: Vec<&RunOutcome> = outcomes.iter().filter(|o| o.solved).collect();
    let evals: Vec<f64> = solved.iter().map(|o| o.evaluations as f64).collect();
    let mean = |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
    let hidden: Vec<f64> = solved.iter().map(|o| o.hidden_nodes as f64).collect();
    let conns: Vec<f64> = solved.iter().map(|o| o.enabled_connections as f64).collect();
    let walls: Vec<f64> = outcomes.iter().map(|o| o.wall_ms).collect();
    let mut json = serde_json::json!({
        "task": task,
        "preset": match preset { Preset::Reference => "reference", Preset::Canonical => "canonical" },
        "network": config.network.name(),
        "runs": outcomes.len(),
        "solved": solved.len(),
        "mean_evaluations": mean(&evals),
        "median_evaluations": median(&evals),
        "worst_evaluations": evals.iter().copied().fold(f64::NAN, f64::max),
        "mean_hidden_nodes": mean(&hidden),
        "mean_enabled_connections": mean(&conns),
        "median_wall_ms": median(&walls),
    });
    if task == "dpnv" {
        let g: Vec<f64> = solved.iter().filter_map(|o| o.generalisation).collect();
        json["mean_generalization"] = serde_json::json!(mean(&g));
    }
    json
}

/// Times `Population::advance` (speciation + reproduction) on biped-sized genomes
/// (15 inputs, 6 outputs, ~100 genes) with made-up fitnesses; median of 20 generations
/// after 10 generations of growth.
pub fn engine_overhead(config: &NeatConfig, seed: u64) -> serde_json::Value {
    let mut population = Population::new(config.clone(), 15, 6, seed);
    let mut times = Vec::new();
    let mut genes = 0.0;
    for g in 0..30u64 {
        let ids: Vec<u64> = population.pending().map(|m| m.id).collect();
        for id in ids {
            let f = (neatwalk_shared::seed::evaluation_seed(seed, g, id) >> 11) as f64 / (1u64 << 53) as f64;
            population.tell(id, f).expect("tell");
        }
        genes = population.members().iter().map(|m| m.genome.connections.len()).sum::<usize>() as f64
            / population.members().len() as f64;
        let start = Instant::now();
        population.advance().expect("advance");
        if g >= 10 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    let json = serde_json::json!({
        "bench": "engine",
        "population": config.population_size,
        "mean_genes": genes,
        "species": population.species().len(),
        "median_ms_per_generation": median(&times),
    });
    println!("{:>10} {:>10} {:>8} {:>12}", "population", "mean_genes", "species", "ms/gen");
    println!(
        "{:>10} {:>10.1} {:>8} {:>12.3}",
        config.population_size,
        genes,
        population.species().len(),
        median(&times)
    );
    json
}

/// ns per activation of an exported C controller (gcc -O2) beside the Rust phenotype, on
/// the same walker-sized genome (`hidden` hidden nodes, 15 inputs, 6 outputs) and the same
/// input sequence; medians of `repeats` timings of `activations` calls each.
pub fn export_speed(hidden: u32, activations: u64, repeats: usize) -> anyhow::Result<serde_json::Value> {
    use anyhow::Context;
    let genome = neatwalk_eval::bench::evolved_sized_genome(hidden, 1);
    let names: Vec<String> = (0..15).map(|i| format!("input {i}")).collect();
    let outs: Vec<String> = (0..6).map(|i| format!("output {i}")).collect();
    let code =
        crate::export::to_c(&genome, "walker", "neat-bench export", &names, &outs).map_err(anyhow::Error::msg)?;
    let dir = std::env::temp_dir().join(format!("neatwalk-export-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    // The inputs change every call and the outputs are summed, so gcc cannot hoist or
    // drop the calls; the harness prints ns per call.
    let harness = format!(
        "#define _POSIX_C_SOURCE 199309L\n{code}\n#include <stdio.h>\n#include <stdlib.h>\n#include <time.h>\n\
         int main(int argc, char **argv) {{\n  long n = atol(argv[1]); double in[15] = {{0}}, out[6], sum = 0;\n  \
         struct timespec a, b; clock_gettime(CLOCK_MONOTONIC, &a);\n  \
         for (long k = 0; k < n; k++) {{ in[k % 15] = (double)(k % 7) * 0.1 - 0.3; walker(in, out); sum += out[k % 6]; }}\n  \
         clock_gettime(CLOCK_MONOTONIC, &b);\n  \
         printf(\"%.3f %g\\n\", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / n, sum);\n  return 0;\n}}\n"
    );
    std::fs::write(dir.join("walker.c"), harness)?;
    let exe = dir.join("walker");
    let status = std::process::Command::new("gcc")
        .args(["-std=c99", "-O2", "-o"])
        .arg(&exe)
        .arg(dir.join("walker.c"))
        .arg("-lm")
        .status()
        .context("running gcc")?;
    anyhow::ensure!(status.success(), "gcc failed on the exported controller");
    let mut net = Network::compile(&genome)?;
    let (mut c_ns, mut rust_ns) = (Vec::new(), Vec::new());
    for _ in 0..repeats {
        let out = std::process::Command::new(&exe).arg(activations.to_string()).output()?;
        let text = String::from_utf8_lossy(&out.stdout);
        c_ns.push(text.split_whitespace().next().context("harness output")?.parse::<f64>()?);
        let (mut inputs, mut outputs, mut sum) = ([0.0f64; 15], [0.0f64; 6], 0.0);
        let start = Instant::now();
        for k in 0..activations as usize {
            inputs[k % 15] = (k % 7) as f64 * 0.1 - 0.3;
            net.activate(std::hint::black_box(&inputs), &mut outputs);
            sum += outputs[k % 6];
        }
        std::hint::black_box(sum);
        rust_ns.push(start.elapsed().as_secs_f64() * 1e9 / activations as f64);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let enabled = genome.connections.iter().filter(|c| c.enabled).count();
    let (c, rust) = (median(&c_ns), median(&rust_ns));
    println!(
        "walker genome: {hidden} hidden nodes, {enabled} enabled connections; {repeats} x {activations} activations"
    );
    println!("{:>24} {:>10}", "", "ns/call");
    println!("{:>24} {c:>10.1}", "exported C (gcc -O2)");
    println!("{:>24} {rust:>10.1}", "Rust phenotype");
    Ok(serde_json::json!({
        "bench": "export", "hidden": hidden, "enabled_connections": enabled,
        "c_ns_per_activation": c, "rust_ns_per_activation": rust, "rust_over_c": rust / c,
    }))
}

//! The results folder of an experiment, written from the store.
//!
//! `experiment.toml` (as submitted), `stats.csv` (one row per generation),
//! `best/gen-NNNN.json` (each generation's best genome, with fitness and metrics: the
//! format `worker replay` and `coordinator export` read), `population-final.json` (the
//! last finished generation's genomes, re-loadable as a seed population),
//! `fitness.svg` (max / mean / min per generation), `network.svg` (the best genome in
//! layers), for biped tasks `gait-gen-NNNN.gif` (the best genome of four evenly spaced
//! generations and the last, replayed with its evaluation seed) and `summary.json`.

use crate::service::stats_from_json;
use crate::store::Store;
use anyhow::Context;
use std::fmt::Write as _;
use std::path::Path;

/// The metric columns of `stats.csv` (the best genome's task metrics), when present.
const METRICS: [&str; 8] =
    ["distance", "steps_survived", "fell", "mean_abs_pitch", "steps_right", "steps_left", "effort", "error"];

/// Writes the results folder of `experiment_id` from the store in `data_dir`.
pub fn write(data_dir: &Path, experiment_id: &str, out: &Path) -> anyhow::Result<serde_json::Value> {
    let store = Store::open(data_dir)?;
    let stored = store
        .experiments()?
        .into_iter()
        .find(|e| e.id == experiment_id)
        .with_context(|| format!("no experiment {experiment_id} in {}", data_dir.display()))?;
    std::fs::create_dir_all(out.join("best"))?;
    std::fs::write(out.join("experiment.toml"), &stored.source)?;
    let generations = store.generations(experiment_id)?;
    let mut csv = String::from(
        "generation,evaluations,min_fitness,mean_fitness,median_fitness,max_fitness,species,best_hidden_nodes,best_enabled_connections,mean_hidden_nodes,mean_enabled_connections,evaluations_per_second,wall_ms",
    );
    for m in METRICS {
        write!(csv, ",best_{m}")?;
    }
    csv.push('\n');
    let mut best_overall: Option<serde_json::Value> = None;
    for (generation, stats_json, best_json) in &generations {
        let s = stats_from_json(&serde_json::from_str(stats_json)?);
        write!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{:.1},{:.3}",
            s.generation,
            s.evaluations,
            s.min_fitness,
            s.mean_fitness,
            s.median_fitness,
            s.max_fitness,
            s.species,
            s.best_hidden_nodes,
            s.best_enabled_connections,
            s.mean_hidden_nodes,
            s.mean_enabled_connections,
            s.evaluations_per_second,
            s.wall_ms
        )?;
        for m in METRICS {
            match s.best_metrics.get(m) {
                Some(v) => write!(csv, ",{v}")?,
                None => csv.push(','),
            }
        }
        csv.push('\n');
        let best: serde_json::Value = serde_json::from_str(best_json)?;
        std::fs::write(out.join(format!("best/gen-{generation:04}.json")), serde_json::to_string_pretty(&best)?)?;
        if best_overall.as_ref().is_none_or(|b| best["fitness"].as_f64() > b["fitness"].as_f64()) {
            best_overall = Some(best);
        }
    }
    std::fs::write(out.join("stats.csv"), csv)?;
    let stats: Vec<_> = generations
        .iter()
        .map(|(_, s, _)| serde_json::from_str(s).map(|v| stats_from_json(&v)))
        .collect::<Result<_, _>>()?;
    let curve = |name, colour, f: fn(&neatwalk_proto::v1::GenerationStats) -> f64| crate::plot::Series {
        name,
        colour,
        values: stats.iter().map(f).collect(),
    };
    let title = format!("{experiment_id}: fitness per generation");
    let chart = crate::plot::line_chart(
        &title,
        "fitness",
        &[
            curve("max", "#c0392b", |s| s.max_fitness),
            curve("mean", "#2471a3", |s| s.mean_fitness),
            curve("min", "#7f8c8d", |s| s.min_fitness),
        ],
    );
    std::fs::write(out.join("fitness.svg"), chart)?;
    if let Some((_, state)) = store.last_state(experiment_id)? {
        let p = crate::neat::Population::from_json(&state).context("the stored engine state is corrupt")?;
        let genomes: Vec<_> = p.members().iter().map(|m| &m.genome).collect();
        std::fs::write(out.join("population-final.json"), serde_json::to_string(&genomes)?)?;
    }
    if let Some(b) = &best_overall {
        std::fs::write(out.join("best.json"), serde_json::to_string_pretty(b)?)?;
        if let Ok(genome) = serde_json::from_value::<neatwalk_shared::Genome>(b["genome"].clone()) {
            let (inputs, outputs) = crate::export::io_names(b["task"].as_str(), &genome);
            std::fs::write(out.join("network.svg"), crate::plot::network(&genome, &inputs, &outputs))?;
        }
    }
    let gifs = write_gaits(&stored.source, &generations, out)?;
    let summary = serde_json::json!({
        "experiment_id": experiment_id,
        "state": stored.state,
        "error": stored.error,
        "generations": generations.len(),
        "best_fitness": best_overall.as_ref().map(|b| b["fitness"].clone()),
        "best_generation": best_overall.as_ref().map(|b| b["generation"].clone()),
        "best_metrics": best_overall.as_ref().map(|b| b["metrics"].clone()),
        "gait_gifs": gifs,
    });
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    Ok(summary)
}

/// Generations whose best genome gets a gait GIF: four evenly spaced and the last.
pub fn gait_generations(count: u64) -> Vec<u64> {
    if count == 0 {
        return Vec::new();
    }
    let mut g: Vec<u64> = (0..4).map(|k| k * count / 4).chain([count - 1]).collect();
    g.dedup();
    g
}

/// For biped tasks, `gait-gen-NNNN.gif` of the best genome of the chosen generations,
/// replayed with the seed it was evaluated with. Returns the file names.
fn write_gaits(source: &str, generations: &[(u64, String, String)], out: &Path) -> anyhow::Result<Vec<String>> {
    let experiment = crate::experiment::Experiment::parse(source).map_err(|e| anyhow::anyhow!("{e}"))?;
    let Some(objective) = neatwalk_worker::task::Objective::from_task_name(&experiment.experiment.task) else {
        return Ok(Vec::new());
    };
    let task = neatwalk_worker::task::BipedTask::new(objective, experiment.task.biped.clone().unwrap_or_default())?;
    let every = (task.sim().config().physics_hz / 25.0).round().max(1.0) as u32;
    let mut names = Vec::new();
    for g in gait_generations(generations.len() as u64) {
        let best: serde_json::Value = serde_json::from_str(&generations[g as usize].2)?;
        let genome: neatwalk_shared::Genome = serde_json::from_value(best["genome"].clone())?;
        let mut net = neatwalk_shared::Network::compile(&genome)?;
        let seed = neatwalk_shared::seed::evaluation_seed(
            experiment.experiment.seed,
            g,
            best["genome_id"].as_u64().unwrap_or(0),
        );
        let options = neatwalk_worker::episode::EpisodeOptions { frame_every: Some(every), ..Default::default() };
        let trajectory = task.episode(&mut net, seed, options);
        let name = format!("gait-gen-{g:04}.gif");
        neatwalk_worker::replay::write_gif(&trajectory, task.sim().robot(), std::fs::File::create(out.join(&name))?)?;
        names.push(name);
    }
    Ok(names)
}

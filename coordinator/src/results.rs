//! The results folder of an experiment, written from the store.
//!
//! `experiment.toml` (as submitted), `stats.csv` (one row per generation),
//! `best/gen-NNNN.json` (each generation's best genome, with fitness and metrics: the
//! format `worker replay` and `coordinator export` read), `population-final.json` (the
//! last finished generation's genomes, re-loadable as a seed population),
//! `fitness.svg` and `fitness.png` (max / mean / min per generation), `species.svg` (species sizes
//! stacked), `network.svg` (the best genome in
//! layers), for biped tasks `gait-gen-NNNN.gif` (the best genome of four evenly spaced
//! generations and the last, replayed with its evaluation seed), `summary.json`, and
//! `report.html` (all of the above on one self-contained page).

use crate::generalisation::Summary;
use crate::records::{BestRecord, GenerationRecord, StatsRow};
use crate::store::Store;
use anyhow::{Context, bail};
use std::fmt::Write as _;
use std::path::Path;

/// Writes the results folder of `experiment_id` from the store in `data_dir`.
///
/// `gif_generations` chooses the generations drawn as gait GIFs (default:
/// [`gait_generations`]); a generation the run does not have is an error.
pub fn write(
    data_dir: &Path,
    experiment_id: &str,
    out: &Path,
    gif_generations: Option<&[u64]>,
) -> anyhow::Result<serde_json::Value> {
    write_folder(data_dir, experiment_id, out, gif_generations, false)
}

/// [`write`] for a run made longer (`coordinator extend`) into its own results folder: the
/// generations validated there before keep their rows (see [`previous_validation`]), and
/// only the new ones are validated. Only here: a folder written by another build, or from
/// another store, is validated again by [`write`].
pub fn write_extended(
    data_dir: &Path,
    experiment_id: &str,
    out: &Path,
    gif_generations: Option<&[u64]>,
) -> anyhow::Result<serde_json::Value> {
    write_folder(data_dir, experiment_id, out, gif_generations, true)
}

fn write_folder(
    data_dir: &Path,
    experiment_id: &str,
    out: &Path,
    gif_generations: Option<&[u64]>,
    keep_validation: bool,
) -> anyhow::Result<serde_json::Value> {
    let store = Store::open(data_dir)?;
    let stored = store
        .experiments()?
        .into_iter()
        .find(|e| e.id == experiment_id)
        .with_context(|| format!("no experiment {experiment_id} in {}", data_dir.display()))?;
    // Parsed once here; the generalisation and gait episodes share one task (validation
    // builds its own: it may have conditions of its own).
    let experiment = crate::experiment::Experiment::parse(&stored.source).map_err(|e| anyhow::anyhow!("{e}"))?;
    let task = biped_task(&experiment, &experiment.task)?;
    let previous = if keep_validation { previous_validation(out, &experiment) } else { Vec::new() };
    std::fs::create_dir_all(out.join("best"))?;
    std::fs::write(out.join("experiment.toml"), &stored.source)?;
    let generations: Vec<(GenerationRecord, BestRecord)> = store
        .generations(experiment_id)?
        .into_iter()
        .map(|g| Ok((g.record.map_err(anyhow::Error::msg)?, g.best.map_err(anyhow::Error::msg)?)))
        .collect::<anyhow::Result<_>>()?;
    let mut best_overall: Option<&BestRecord> = None;
    for (s, best) in &generations {
        std::fs::write(out.join(format!("best/gen-{:04}.json", s.generation)), serde_json::to_string_pretty(best)?)?;
        if best_overall.is_none_or(|b| best.fitness > b.fitness) {
            best_overall = Some(best);
        }
    }
    let rows: Vec<StatsRow> = generations.iter().map(|(s, _)| StatsRow::from(s)).collect();
    StatsRow::write_all(&out.join("stats.csv"), &rows)?;
    let stats: Vec<&GenerationRecord> = generations.iter().map(|(s, _)| s).collect();
    let curve = |name, colour, f: fn(&GenerationRecord) -> f64| neatwalk_render::plot::Series {
        name,
        colour,
        values: stats.iter().map(|s| f(s)).collect(),
    };
    // Titles name the experiment as its author did, and its task.
    let heading = match experiment.experiment.name.as_str() {
        "" => format!("{experiment_id} ({})", experiment.experiment.task),
        name => format!("{name} ({}, {experiment_id})", experiment.experiment.task),
    };
    let title = format!("{heading}: fitness");
    let curves = [
        curve("max", "#c0392b", |s| s.max_fitness),
        curve("mean", "#2471a3", |s| s.mean_fitness),
        curve("min", "#7f8c8d", |s| s.min_fitness),
    ];
    let chart = neatwalk_render::plot::line_chart(&title, "fitness", &curves);
    std::fs::write(out.join("fitness.png"), neatwalk_render::plot::line_chart_png(&title, "fitness", &curves))?;
    std::fs::write(out.join("fitness.svg"), chart)?;
    let species: Vec<Vec<(u64, u32)>> =
        stats.iter().map(|s| s.species_ids.iter().copied().zip(s.species_sizes.iter().copied()).collect()).collect();
    std::fs::write(
        out.join("species.svg"),
        neatwalk_render::plot::species_stack(&format!("{heading}: species"), &species),
    )?;
    if let Some((_, state)) = store.last_state(experiment_id)? {
        let p = neatwalk_neat::Population::from_json(&state).context("the stored engine state is corrupt")?;
        let genomes: Vec<_> = p.members().iter().map(|m| &m.genome).collect();
        std::fs::write(out.join("population-final.json"), serde_json::to_string(&genomes)?)?;
    }
    let candidates = validation_candidates(&store, experiment_id, &experiment, &generations)?;
    let validation = validate(&experiment, &candidates, &previous)?;
    if let Some(v) = &validation {
        std::fs::write(out.join("validation.json"), serde_json::to_string_pretty(v)?)?;
        best_overall = candidates
            .iter()
            .flatten()
            .find(|b| (b.generation, b.genome_id) == (v.chosen_generation, v.chosen_genome_id));
    }
    if let Some(b) = best_overall {
        std::fs::write(out.join("best.json"), serde_json::to_string_pretty(b)?)?;
        let (inputs, outputs) = crate::export::io_names(Some(&b.task), &b.genome);
        std::fs::write(out.join("network.svg"), neatwalk_render::plot::network(&b.genome, &inputs, &outputs))?;
    }
    let count = generations.len() as u64;
    let chosen = gif_generations.map_or_else(|| gait_generations(count), <[u64]>::to_vec);
    if let Some(g) = chosen.iter().find(|&&g| g >= count) {
        bail!(
            "--gif-generations: generation {g} does not exist (the run has generations 0 to {})",
            count.saturating_sub(1)
        );
    }
    // A folder written again (an extended run, a second report) may hold the GIFs of
    // other generations: they go, so the folder shows this writing's only.
    for entry in std::fs::read_dir(out)?.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with("gait-gen-") && name.ends_with(".gif") {
            std::fs::remove_file(entry.path())?;
        }
    }
    let gifs = match &task {
        Some(task) => write_gaits(&experiment, task, &generations, &chosen, out)?,
        None => Vec::new(),
    };
    let generalisation = match (&task, best_overall) {
        (Some(task), Some(b)) => Some(generalise(task, &b.genome)?),
        _ => None,
    };
    if let Some(g) = &generalisation {
        std::fs::write(out.join("generalisation.json"), serde_json::to_string_pretty(g)?)?;
    }
    let summary = serde_json::json!({
        "experiment_id": experiment_id,
        "state": stored.state.as_str(),
        "error": stored.state.error(),
        "generations": generations.len(),
        "best_fitness": best_overall.map(|b| b.fitness),
        "best_generation": best_overall.map(|b| b.generation),
        "best_metrics": best_overall.map(|b| &b.metrics),
        "gait_gifs": gifs,
        "generalisation": generalisation,
        "validation": validation.as_ref().map(|v| serde_json::json!({
            "episodes": v.episodes,
            "candidates": v.candidates,
            "chosen_generation": v.chosen_generation,
            "chosen_genome_id": v.chosen_genome_id,
            "chosen_fitness": v.chosen().validation_fitness,
        })),
    });
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    write_report(out, &heading, &stored.source, &summary, &gifs, generalisation.as_ref())?;
    Ok(summary)
}

/// The validation rows a results folder holds already, when they are this experiment's:
/// its `experiment.toml` is `experiment` but for the budget (the run before it was
/// extended), so the same candidate on the same episodes scores the same, bit for bit
/// (JSON keeps every float exactly). Anything else, a missing or unreadable file
/// included, gives none: they are validated again.
fn previous_validation(out: &Path, experiment: &crate::experiment::Experiment) -> Vec<ValidationRow> {
    let read = || -> anyhow::Result<Vec<ValidationRow>> {
        let source = std::fs::read_to_string(out.join("experiment.toml"))?;
        let mut old = crate::experiment::Experiment::parse(&source).map_err(|e| anyhow::anyhow!("{e}"))?;
        (old.budget, old.source) = (experiment.budget.clone(), experiment.source.clone());
        // The falls limit decides only which row is chosen, not what the rows hold.
        old.evaluation.validation_max_fell = experiment.evaluation.validation_max_fell;
        let v: Validation = serde_json::from_str(&std::fs::read_to_string(out.join("validation.json"))?)?;
        Ok(if old == *experiment { v.rows } else { Vec::new() })
    };
    read().unwrap_or_default()
}

/// Every generation's candidates on the run's validation episodes, and the one chosen.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Validation {
    pub episodes: u32,
    /// Candidates a generation (`validation_candidates`; fewer if its population is smaller).
    pub candidates: u32,
    /// The candidate with the highest validation fitness (the earliest generation, then
    /// the fittest in training, on a tie) among those within `validation_max_fell`: its
    /// generation and genome.
    pub chosen_generation: u64,
    pub chosen_genome_id: u64,
    /// Generation by generation, each generation's candidates fittest first.
    pub rows: Vec<ValidationRow>,
}

impl Validation {
    /// The chosen candidate's row.
    pub fn chosen(&self) -> &ValidationRow {
        let chosen = (self.chosen_generation, self.chosen_genome_id);
        self.rows.iter().find(|r| (r.generation, r.genome_id) == chosen).expect("the chosen row is a row")
    }
}

/// One candidate, scored on the validation episodes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ValidationRow {
    pub generation: u64,
    /// Its place in its generation by training fitness (0: the generation's best).
    pub rank: u32,
    pub genome_id: u64,
    pub training_fitness: f64,
    /// The experiment's aggregate of the validation episodes' fitnesses.
    pub validation_fitness: f64,
    /// Share of the validation episodes that fell.
    pub fell: f64,
    /// Median distance walked over the validation episodes (m).
    pub distance_median: f64,
    /// Share of the validation episodes that met the walking criterion.
    pub walked: f64,
}

/// The biped task of `config`, one of a biped experiment's (its own, built once for every
/// episode the results folder runs, or a curriculum generation's); None for XOR and
/// double pole.
fn biped_task(
    experiment: &crate::experiment::Experiment,
    config: &neatwalk_eval::registry::TaskConfig,
) -> anyhow::Result<Option<neatwalk_eval::task::BipedTask>> {
    let Some(objective) = neatwalk_eval::task::Objective::of(experiment.kind) else {
        return Ok(None);
    };
    Ok(Some(neatwalk_eval::task::BipedTask::new(objective, config.biped.clone().unwrap_or_default())?))
}

/// Each generation's validation candidates, fittest first: its best (the record the run
/// stored) and, with `[evaluation] validation_candidates = K > 1` and validation on, the
/// next `K - 1` members of the generation's stored engine state by training score (on a
/// tie, the engine's member order, as it picks the best). A runner-up's record has its
/// training fitness but no training metrics: the store keeps a generation's episode
/// results only while it runs.
fn validation_candidates(
    store: &Store,
    experiment_id: &str,
    experiment: &crate::experiment::Experiment,
    generations: &[(GenerationRecord, BestRecord)],
) -> anyhow::Result<Vec<Vec<BestRecord>>> {
    let e = &experiment.evaluation;
    let validated = e.validation_episodes > 0 && experiment.kind.is_biped();
    let runners_up = if validated { e.validation_candidates as usize - 1 } else { 0 };
    let mut candidates = Vec::with_capacity(generations.len());
    for (record, best) in generations {
        let mut these = vec![best.clone()];
        if runners_up > 0 {
            let state = store
                .generation_state(experiment_id, record.generation)?
                .with_context(|| format!("generation {} has no stored engine state", record.generation))?;
            let population = neatwalk_neat::Population::from_json(&state)
                .with_context(|| format!("generation {}'s stored engine state is corrupt", record.generation))?;
            let mut ranked: Vec<(f64, &neatwalk_neat::Member)> = population
                .members()
                .iter()
                .filter(|m| m.id != best.genome_id)
                .filter_map(|m| Some((m.fitness?, m)))
                .collect();
            // Stable: equal scores keep the member order.
            ranked.sort_by(|a, b| population.score(b.0).total_cmp(&population.score(a.0)));
            these.extend(ranked.into_iter().take(runners_up).map(|(fitness, m)| BestRecord {
                experiment_id: best.experiment_id.clone(),
                task: best.task.clone(),
                generation: record.generation,
                genome_id: m.id,
                fitness,
                metrics: Default::default(),
                genome: m.genome.clone(),
                episodes: Vec::new(),
            }));
        }
        candidates.push(these);
    }
    Ok(candidates)
}

/// With `[evaluation] validation_episodes = V > 0` and a biped task: each generation's
/// candidates (`validation_candidates`: its best first) on V validation episodes
/// (`seed::validation_seed`) under the experiment's `validation_task` conditions, the
/// highest aggregate chosen. A genome met more than once (kept unchanged over
/// generations) is run once, and a candidate found in `previous` (the same generation,
/// rank, genome and training fitness: see [`previous_validation`]) is not run again.
pub fn validate(
    experiment: &crate::experiment::Experiment,
    candidates: &[Vec<BestRecord>],
    previous: &[ValidationRow],
) -> anyhow::Result<Option<Validation>> {
    let episodes = experiment.evaluation.validation_episodes;
    if episodes == 0 || candidates.is_empty() {
        return Ok(None);
    }
    let Some(task) = biped_task(experiment, &experiment.validation_task)? else { return Ok(None) };
    let seeds: Vec<u64> = (0..u64::from(episodes))
        .map(|k| neatwalk_shared::seed::validation_seed(experiment.experiment.seed, k))
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    // The validation fitness and summary of each genome run.
    let mut seen: std::collections::HashMap<String, (f64, Summary)> = std::collections::HashMap::new();
    let mut rows = Vec::with_capacity(candidates.iter().map(Vec::len).sum());
    let known: std::collections::HashMap<(u64, u32, u64), &ValidationRow> =
        previous.iter().map(|r| ((r.generation, r.rank, r.genome_id), r)).collect();
    for these in candidates {
        let mut reused = 0;
        for (rank, best) in these.iter().enumerate() {
            if let Some(&old) = known.get(&(best.generation, rank as u32, best.genome_id))
                && old.training_fitness.to_bits() == best.fitness.to_bits()
            {
                rows.push(old.clone());
                reused += 1;
                continue;
            }
            let key = serde_json::to_string(&best.genome)?;
            let (validation_fitness, summary) = match seen.get(&key) {
                Some(scored) => scored.clone(),
                None => {
                    let runs = crate::local::evaluate_episodes(&task, &best.genome, &seeds, threads)
                        .with_context(|| format!("generation {}'s genome {}", best.generation, best.genome_id))?;
                    let e = &experiment.evaluation;
                    let fitness = crate::episodes::aggregate(&runs, e.aggregate, e.quantile, false).fitness;
                    seen.entry(key).or_insert((fitness, crate::generalisation::summarise(&runs))).clone()
                }
            };
            let share = |n: usize| n as f64 / summary.episodes as f64;
            rows.push(ValidationRow {
                generation: best.generation,
                rank: rank as u32,
                genome_id: best.genome_id,
                training_fitness: best.fitness,
                validation_fitness,
                fell: share(summary.fell),
                distance_median: summary.distance_median,
                walked: share(summary.walked),
            });
        }
        // Validation can take many minutes (candidates x episodes x generations): one line
        // a generation shows how far it is, and `reused` which rows an earlier write had.
        let top =
            rows[rows.len() - these.len()..].iter().map(|r| r.validation_fitness).fold(f64::NEG_INFINITY, f64::max);
        tracing::info!(
            generation = these[0].generation,
            of = candidates.len(),
            validation_fitness = top,
            reused,
            "validated"
        );
    }
    let chosen = choose(&rows, experiment.evaluation.validation_max_fell);
    let (chosen_generation, chosen_genome_id) = (chosen.generation, chosen.genome_id);
    let candidates = candidates.iter().map(Vec::len).max().unwrap_or(0) as u32;
    Ok(Some(Validation { episodes, candidates, chosen_generation, chosen_genome_id, rows }))
}

/// The run's best among validated candidates: the highest validation aggregate (the
/// earliest on a tie) among those that fell in at most `max_fell` of the episodes, or
/// among all when none did (`[evaluation] validation_max_fell`). `rows` is not empty.
fn choose(rows: &[ValidationRow], max_fell: f64) -> &ValidationRow {
    let limited = rows.iter().any(|r| r.fell <= max_fell);
    let mut pool = rows.iter().filter(|r| !limited || r.fell <= max_fell);
    let first = pool.next().expect("rows is not empty");
    pool.fold(first, |b, r| if r.validation_fitness > b.validation_fitness { r } else { b })
}

/// Episodes of the generalisation table in every biped results folder.
pub const GENERALISATION_EPISODES: u64 = 100;

/// The best genome on [`GENERALISATION_EPISODES`] held-out episodes of the run's own
/// biped `task` (`coordinator evaluate` with no `--set`, run locally).
fn generalise(task: &neatwalk_eval::task::BipedTask, genome: &neatwalk_shared::Genome) -> anyhow::Result<Summary> {
    let seeds: Vec<u64> = (0..GENERALISATION_EPISODES).map(neatwalk_shared::seed::test_seed).collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let runs = crate::local::evaluate_episodes(task, genome, &seeds, threads).context("the best genome")?;
    Ok(crate::generalisation::summarise(&runs))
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

/// `gait-gen-NNNN.gif` of the best genome of the chosen generations, replayed on the
/// experiment's biped `task` (the generation's, under a curriculum) with the seed it was
/// evaluated with. Returns the file names.
fn write_gaits(
    experiment: &crate::experiment::Experiment,
    task: &neatwalk_eval::task::BipedTask,
    generations: &[(GenerationRecord, BestRecord)],
    chosen: &[u64],
    out: &Path,
) -> anyhow::Result<Vec<String>> {
    let every = (task.sim().config().physics_hz / 25.0).round().max(1.0) as u32;
    let mut names = Vec::new();
    for &g in chosen {
        let best = &generations[g as usize].1;
        // Under a curriculum a generation trained on weaker perturbations: replay those.
        let trained_on = if experiment.curriculum_strength(g) < 1.0 {
            biped_task(experiment, &experiment.task_at(g))?
        } else {
            None
        };
        let task = trained_on.as_ref().unwrap_or(task);
        let mut net = neatwalk_shared::Network::compile(&best.genome)?;
        // Episode 0 of the genome: the episode every run has.
        let seed = experiment.evaluation.episode_seed(experiment.experiment.seed, g, best.genome_id, 0);
        let options = neatwalk_eval::episode::EpisodeOptions { frame_every: Some(every), ..Default::default() };
        let trajectory = task.episode(&mut net, seed, options);
        let name = format!("gait-gen-{g:04}.gif");
        neatwalk_render::replay::write_gif(&trajectory, task.sim().robot(), std::fs::File::create(out.join(&name))?)?;
        names.push(name);
    }
    Ok(names)
}

/// Standard base64 (for embedding GIFs in the report).
fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

/// A figure for a table people read: whole numbers as they are, others to 4 significant
/// digits (0.0001235, 12.35, 43.82), never in exponent form.
fn round_for_people(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        return format!("{v:.0}");
    }
    let magnitude = v.abs().log10().floor() as i32;
    let decimals = (3 - magnitude).clamp(0, 12) as usize;
    format!("{v:.decimals$}")
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// `report.html`: one self-contained page (SVGs inline, GIFs as data URLs) with the
/// settings, the summary, the plots, the gaits and the per-generation table.
fn write_report(
    out: &Path,
    heading: &str,
    source: &str,
    summary: &serde_json::Value,
    gifs: &[String],
    generalisation: Option<&Summary>,
) -> anyhow::Result<()> {
    let read = |name: &str| std::fs::read_to_string(out.join(name)).unwrap_or_default();
    let mut html = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>neatwalk report</title>\n<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto}table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}pre{background:#f6f6f6;padding:1em}svg{max-width:100%;height:auto}</style></head><body>\n",
    );
    writeln!(html, "<h1>{}</h1>", html_escape(heading))?;
    // The summary as a table of its fields (nested values as compact JSON).
    html.push_str("<h2>Summary</h2>\n<table class=\"summary\">\n");
    for (key, value) in summary.as_object().into_iter().flatten() {
        let plain = |v: &serde_json::Value| match v {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Number(n) => n.as_f64().map_or_else(|| n.to_string(), round_for_people),
            other => other.to_string(),
        };
        let shown = match value {
            // A nested record (the best's metrics, the generalisation table) as
            // `key value` pairs that wrap, rather than one line of JSON off the page.
            serde_json::Value::Object(fields) => {
                fields.iter().map(|(k, v)| format!("{k} {}", plain(v))).collect::<Vec<_>>().join("; ")
            }
            serde_json::Value::Array(items) => items.iter().map(plain).collect::<Vec<_>>().join(", "),
            other => plain(other),
        };
        writeln!(
            html,
            "<tr><th style=\"text-align:left\">{}</th><td style=\"text-align:left\">{}</td></tr>",
            html_escape(key),
            html_escape(&shown)
        )?;
    }
    html.push_str("</table>\n");
    writeln!(
        html,
        "<h2>Fitness</h2>\n{}\n<h2>Species</h2>\n{}\n<h2>Best network</h2>\n{}",
        read("fitness.svg"),
        read("species.svg"),
        read("network.svg")
    )?;
    if let Some(g) = generalisation {
        writeln!(
            html,
            "<h2>Off the training episodes</h2>\n<p>The best genome on {GENERALISATION_EPISODES} held-out episodes of the run's own conditions (<code>coordinator evaluate</code>).</p>\n{}",
            g.html()
        )?;
    }
    if !gifs.is_empty() {
        html.push_str(
            "<h2>Gaits</h2>\n<p>Torso dark, right leg blue, left leg orange; the grey band is the ground \
             (its relief drawn to scale), the red line marks the start.</p>\n",
        );
        // Identical replays (an elite carried over under a new id) are shown once, with
        // every generation they stand for.
        let mut shown: Vec<(Vec<u8>, Vec<&str>)> = Vec::new();
        for g in gifs {
            let bytes = std::fs::read(out.join(g))?;
            match shown.iter_mut().find(|(b, _)| *b == bytes) {
                Some((_, names)) => names.push(g),
                None => shown.push((bytes, vec![g])),
            }
        }
        for (bytes, names) in &shown {
            let caption: Vec<&str> =
                names.iter().map(|n| n.trim_start_matches("gait-").trim_end_matches(".gif")).collect();
            writeln!(
                html,
                "<figure style=\"display:inline-block\"><img alt=\"{}\" src=\"data:image/gif;base64,{}\"><figcaption>{}</figcaption></figure>",
                names[0],
                base64(bytes),
                html_escape(&caption.join(", "))
            )?;
        }
    }
    // Every generation, figures rounded for reading (stats.csv has them in full), in a
    // box that scrolls rather than widening the page.
    html.push_str("<h2>Generations</h2>\n<div style=\"overflow:auto;max-height:30em\">\n<table>\n");
    let mut table = csv::Reader::from_path(out.join("stats.csv"))?;
    let header = table.headers()?.clone();
    for (i, record) in std::iter::once(Ok(header)).chain(table.records()).enumerate() {
        let cell = if i == 0 { "th" } else { "td" };
        html.push_str("<tr>");
        for c in &record? {
            let text = match c.parse::<f64>() {
                Ok(v) if i > 0 => round_for_people(v),
                _ => c.to_string(),
            };
            write!(html, "<{cell}>{}</{cell}>", html_escape(&text))?;
        }
        html.push_str("</tr>\n");
    }
    writeln!(html, "</table>\n</div>\n<h2>Experiment file</h2><pre>{}</pre>\n</body></html>", html_escape(source))?;
    std::fs::write(out.join("report.html"), html)?;
    Ok(())
}

/// One run of a comparison: its folder's name and per-generation columns.
#[derive(Debug, Clone, PartialEq)]
pub struct RunCurve {
    pub name: String,
    pub max_fitness: Vec<f64>,
    pub best_hidden: Vec<f64>,
    pub best_connections: Vec<f64>,
    /// Sum of the generations' wall times (s).
    pub wall_s: f64,
}

/// Reads `stats.csv` of a results folder.
pub fn read_curve(dir: &Path) -> anyhow::Result<RunCurve> {
    let path = dir.join("stats.csv");
    if !path.is_file() {
        bail!("{}: no stats.csv", dir.display());
    }
    let rows = StatsRow::read_all(&path).map_err(anyhow::Error::msg)?;
    let file = dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
    // A sweep's folders are `<setting>/seed-N`: the setting is part of the name.
    let name = match dir.parent().and_then(Path::file_name) {
        Some(parent) if file.starts_with("seed-") => format!("{}/{file}", parent.to_string_lossy()),
        _ => file,
    };
    Ok(RunCurve {
        name,
        max_fitness: rows.iter().map(|r| r.max_fitness).collect(),
        best_hidden: rows.iter().map(|r| f64::from(r.best_hidden_nodes)).collect(),
        best_connections: rows.iter().map(|r| f64::from(r.best_enabled_connections)).collect(),
        wall_s: rows.iter().map(|r| r.wall_ms / 1000.0).sum(),
    })
}

/// `coordinator compare`: the best-fitness curves of several runs on one chart (runs of
/// different lengths are fine) and a table of final fitness, first generation at or
/// above `threshold`, and the final best network's size.
pub fn compare(dirs: &[std::path::PathBuf], threshold: Option<f64>, out: &Path) -> anyhow::Result<String> {
    let curves: Vec<RunCurve> = dirs.iter().map(|d| read_curve(d)).collect::<anyhow::Result<_>>()?;
    let palette = ["#c0392b", "#2471a3", "#27ae60", "#8e44ad", "#d35400", "#16a085", "#7f8c8d", "#f1c40f"];
    let series: Vec<neatwalk_render::plot::Series> = curves
        .iter()
        .enumerate()
        .map(|(i, c)| neatwalk_render::plot::Series {
            name: &c.name,
            colour: palette[i % palette.len()],
            values: c.max_fitness.clone(),
        })
        .collect();
    std::fs::write(out, neatwalk_render::plot::line_chart("best fitness per generation", "best fitness", &series))?;
    let mut table = format!(
        "{:<32} {:>6} {:>12} {:>12} {:>8} {:>8} {:>8}\n",
        "run", "gens", "final best", "reached at", "hidden", "conns", "wall s"
    );
    for c in &curves {
        let reached = threshold
            .and_then(|t| c.max_fitness.iter().position(|f| *f >= t))
            .map_or_else(|| "-".to_string(), |g| g.to_string());
        let last = |v: &[f64]| v.last().copied().unwrap_or(f64::NAN);
        writeln!(
            table,
            "{:<32} {:>6} {:>12.4} {:>12} {:>8} {:>8} {:>8.1}",
            c.name,
            c.max_fitness.len(),
            last(&c.max_fitness),
            reached,
            last(&c.best_hidden),
            last(&c.best_connections),
            c.wall_s
        )?;
    }
    let finals: Vec<f64> = curves.iter().filter_map(|c| c.max_fitness.last().copied()).collect();
    writeln!(table, "median final best over {} runs: {:.4}", curves.len(), crate::bench::median(&finals))?;
    if let Some(t) = threshold {
        let reached: Vec<f64> =
            curves.iter().filter_map(|c| c.max_fitness.iter().position(|f| *f >= t)).map(|g| g as f64).collect();
        writeln!(
            table,
            "reached {t}: {}/{} runs, median generation {}",
            reached.len(),
            curves.len(),
            if reached.is_empty() { "-".to_string() } else { crate::bench::median(&reached).to_string() }
        )?;
    }
    Ok(table)
}

#[cfg(test)]
mod compare_tests {
    use super::*;

    #[test]
    fn runs_of_different_lengths_are_compared() {
        let root = std::env::temp_dir().join(format!("neatwalk-compare-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let header = "generation,evaluations,min_fitness,mean_fitness,median_fitness,max_fitness,species,best_hidden_nodes,best_enabled_connections\n";
        for (name, rows) in [("a", 3), ("b", 5)] {
            std::fs::create_dir_all(root.join(name)).unwrap();
            let mut csv = header.to_string();
            for g in 0..rows {
                csv.push_str(&format!("{g},10,0,1,1,{},1,{g},7\n", g as f64 * 2.0));
            }
            std::fs::write(root.join(name).join("stats.csv"), csv).unwrap();
        }
        let out = root.join("compare.svg");
        let table = compare(&[root.join("a"), root.join("b")], Some(5.0), &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.contains("data-name=\"a\" data-values=\"0.0 2.0 4.0\""));
        assert!(svg.contains("data-name=\"b\" data-values=\"0.0 2.0 4.0 6.0 8.0\""));
        let rows: Vec<&str> = table.lines().collect();
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[3], "median final best over 2 runs: 6.0000");
        assert_eq!(rows[4], "reached 5: 1/2 runs, median generation 3");
        assert!(rows[1].starts_with('a') && rows[1].contains(" - "), "a never reaches 5: {}", rows[1]);
        assert!(rows[2].split_whitespace().nth(3) == Some("3"), "b reaches 5 at generation 3: {}", rows[2]);
        // A sweep's `<setting>/seed-N` folders keep their setting in the name.
        std::fs::create_dir_all(root.join("k=1")).unwrap();
        std::fs::rename(root.join("a"), root.join("k=1").join("seed-3")).unwrap();
        assert_eq!(read_curve(&root.join("k=1").join("seed-3")).unwrap().name, "k=1/seed-3");
        let _ = std::fs::remove_dir_all(&root);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_rounded_for_people() {
        assert_eq!(round_for_people(43.81503120), "43.82");
        assert_eq!(round_for_people(0.000123456), "0.0001235");
        assert_eq!(round_for_people(16051.7), "16052");
        assert_eq!(round_for_people(150.0), "150");
        assert_eq!(round_for_people(-0.5), "-0.5000");
    }

    #[test]
    fn base64_reference_values() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    #[test]
    fn validation_runs_under_its_own_conditions() {
        let stand = "[experiment]\ntask = \"biped-stand\"\nseed = 2\n[budget]\ngenerations = 2\n\
                     [neat]\npreset = \"reference\"\n[evaluation]\nvalidation_episodes = 3\n\
                     [task]\nepisode_seconds = 2.0\nstart_height = 1.07\n";
        // No connection: every output is 0, which holds the standing pose; generation 1
        // keeps the genome, so it is run once and scored the same.
        let hold = neatwalk_shared::Genome::empty(15, 6, neatwalk_shared::Activation::TwoTanh);
        let candidates: Vec<Vec<BestRecord>> = (0..2)
            .map(|generation| {
                vec![BestRecord {
                    experiment_id: "exp-0001".into(),
                    task: "biped-stand".into(),
                    generation,
                    genome_id: 0,
                    fitness: 1.0,
                    metrics: Default::default(),
                    genome: hold.clone(),
                    episodes: Vec::new(),
                }]
            })
            .collect();
        let run = |text: &str| {
            let e = crate::experiment::Experiment::parse(text).unwrap();
            validate(&e, &candidates, &[]).unwrap().unwrap()
        };
        let own = run(stand);
        assert_eq!(own.rows.iter().map(|r| r.fell).collect::<Vec<_>>(), [0.0, 0.0], "it stands");
        assert_eq!(own.rows[0].validation_fitness, own.rows[1].validation_fitness);
        // Servos without strength, for validation alone: it falls in every episode.
        let limp = run(&stand.replace(
            "validation_episodes = 3\n",
            "validation_episodes = 3\nvalidation_set = [\"task.kp=0.001\", \"task.kd=0.0\"]\n",
        ));
        assert_eq!(limp.rows.iter().map(|r| r.fell).collect::<Vec<_>>(), [1.0, 1.0]);
        assert_eq!((own.rows[0].walked, limp.rows[0].walked), (0.0, 0.0), "standing is no walk");
        assert!(own.rows[0].distance_median.abs() < 0.05, "{}", own.rows[0].distance_median);
        assert!(limp.rows[0].validation_fitness < own.rows[0].validation_fitness);
        assert_eq!((limp.episodes, limp.chosen_generation), (3, 0), "the earliest on a tie");
        // Rows known from before are taken as they are; a row whose training fitness
        // differs is not the same candidate and is run again.
        let e = crate::experiment::Experiment::parse(stand).unwrap();
        let mut known = own.rows.clone();
        known[1].validation_fitness = 1e9;
        let again = validate(&e, &candidates, &known).unwrap().unwrap();
        assert_eq!((again.rows[1].validation_fitness, again.chosen_generation), (1e9, 1));
        known[1].training_fitness = 2.0;
        assert_eq!(validate(&e, &candidates, &known).unwrap().unwrap().rows, own.rows);
    }

    #[test]
    fn the_pick_keeps_within_the_falls_limit() {
        let row = |generation: u64, validation_fitness: f64, fell: f64| ValidationRow {
            generation,
            rank: 0,
            genome_id: generation * 100,
            training_fitness: 1.0,
            validation_fitness,
            fell,
            distance_median: 0.0,
            walked: 0.0,
        };
        // The fittest falls in 12 %; the next two in 5 % and 8 %, the last in 10 %.
        let rows = [row(0, 40.0, 0.05), row(1, 44.0, 0.12), row(2, 43.0, 0.08), row(3, 43.0, 0.10)];
        let pick = |max_fell| choose(&rows, max_fell).generation;
        assert_eq!(pick(1.0), 1, "no limit: the highest aggregate");
        assert_eq!(pick(0.10), 2, "the highest within 10 %, the earliest of a tie");
        assert_eq!(pick(0.05), 0);
        assert_eq!(pick(0.0), 1, "none within: the highest of all");
    }

    #[test]
    fn gait_generations_are_spread_and_end_with_the_last() {
        assert_eq!(gait_generations(40), vec![0, 10, 20, 30, 39]);
        assert_eq!(gait_generations(2), vec![0, 1]);
        assert!(gait_generations(0).is_empty());
    }
}

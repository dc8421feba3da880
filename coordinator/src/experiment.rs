//! The experiment file: what a researcher submits.
//!
//! ```toml
//! [experiment]
//! name = "xor"        # optional, for humans
//! task = "xor"        # required: xor, dpv, dpnv, biped-stand, biped-walk, biped-walk-distance
//! seed = 1            # required: the whole run is a function of this seed
//!
//! [budget]            # at least one of the two
//! generations = 100
//! fitness_target = 15.9
//!
//! [neat]              # required: preset + overrides (see neatwalk_neat::config)
//! preset = "canonical"
//!
//! [task]              # biped tasks only: BipedConfig keys
//! episode_seconds = 8.0
//!
//! [evaluation]        # optional
//! penalty_fitness = 0.0   # given to an episode that failed on 3 distinct workers
//! episodes = 1            # episodes per genome, each its own seed and its own job
//! aggregate = "mean"      # mean, min or quantile (with quantile = q)
//! seeds = "training"      # training, shared or held_out
//! validation_episodes = 0 # pick the run's best on this many validation episodes
//! validation_set = []     # ... under these task.KEY=VALUE conditions (default: the training ones)
//! validation_candidates = 1 # ... judging this many of each generation's fittest members
//! validation_max_fell = 1.0 # ... among those falling in at most this share of them
//! curriculum_generations = 0 # perturbations grow to full over this many generations
//!
//! [initial_population]   # optional: generation 0 from saved genomes instead of fresh ones
//! genomes_json = '[...]' # a results folder's population-final.json, inlined by the
//!                        # CLI's `--population FILE`, so the file stays self-contained
//! ```
//!
//! Parsing is strict: every error names its key.

use crate::episodes::Aggregate;
use neatwalk_eval::registry::{self, TaskConfig};
use neatwalk_neat::{ConfigError, NeatConfig};
use neatwalk_shared::TaskKind;
use neatwalk_shared::biped::BipedConfig;
use serde::{Deserialize, Serialize};

/// Longest experiment name: names are listed by `ListExperiments`, whose reply must fit
/// one message whatever the names are.
pub const MAX_NAME_BYTES: usize = 200;

/// `[experiment]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSection {
    /// A name for humans.
    #[serde(default)]
    pub name: String,
    /// The task name.
    pub task: String,
    /// The experiment seed.
    pub seed: u64,
}

/// `[budget]`: the run stops at the first limit reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    /// Generations to run.
    pub generations: Option<u64>,
    /// Stop once the best fitness reaches this (by the fitness direction).
    pub fitness_target: Option<f64>,
}

/// `[evaluation]`: how each genome is evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationSection {
    /// Fitness of an episode whose evaluation failed on `max_attempts` distinct workers.
    pub penalty_fitness: f64,
    /// Distinct workers an episode must fail on before it gets the penalty (fewer when
    /// fewer workers are connected).
    pub max_attempts: u32,
    /// Episodes per genome, each with its own seed; each is a job of its own, so the
    /// episodes of a generation spread over every worker.
    pub episodes: u32,
    /// How the episodes' fitnesses become the genome's (`mean`, `min`, `quantile`).
    pub aggregate: Aggregate,
    /// The quantile taken when `aggregate = "quantile"` (0: the worst, 0.5: the median).
    pub quantile: f64,
    /// Which seeds the episodes use: `training` (from the experiment seed, generation,
    /// genome and episode), `shared` (from the experiment seed, generation and episode:
    /// every genome of a generation meets the same episodes, so they are compared on
    /// equal terms), or `held_out` (episode `k` of every genome uses the `k`-th held-out
    /// test seed, the set `coordinator evaluate` measures on; never train on it).
    pub seeds: SeedSet,
    /// Validation episodes (0: off). With randomised episodes the highest training score
    /// is the luckiest draw, not the best controller: when this is set, the results folder
    /// runs every generation's best on this many validation episodes (seeds of their own,
    /// neither training nor held-out) and the one with the highest aggregate becomes the
    /// run's best (`best.json`, `network.svg`, the generalisation table).
    pub validation_episodes: u32,
    /// The validation episodes' conditions: `task.KEY=VALUE` settings (TOML values, the
    /// syntax of `coordinator evaluate --set`) applied to `[task]` for them alone, so the
    /// run's best is picked on the conditions it is meant for (say, the target's longer
    /// episodes from the nominal start) while it trains on others. Empty: the training
    /// conditions. Refused without `validation_episodes`, and when a setting would change
    /// the network's inputs or outputs.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub validation_set: Vec<String>,
    /// How many of each generation's fittest members the validation episodes judge (1:
    /// its best alone). The training score of a generation's best is the top of a hundred
    /// noisy estimates; its runners-up are often the same controller a mutation apart, and
    /// may hold up better off the training episodes. Refused above 1 without
    /// `validation_episodes`.
    pub validation_candidates: u32,
    /// The most falls a candidate may have on the validation episodes, as a share of them
    /// (1: no limit). The pick is the highest validation aggregate among the candidates
    /// within it, or among all of them when none is: a target that counts falls (at most
    /// 10 of 100, say) is then not handed a pick whose higher score came from going further
    /// and falling more. Refused outside [0, 1] and below 1 without `validation_episodes`.
    pub validation_max_fell: f64,
    /// A curriculum (0: off): generation `g` trains on `[task.perturbation]` at strength
    /// `min(1, (g + 1) / curriculum_generations)` (`PerturbationConfig::scaled`), so the
    /// first generations meet weak pushes and nearly flat ground and the full ones arrive
    /// gradually. Validation, the results folder's tables and `coordinator evaluate` judge
    /// on the full perturbations. Biped tasks only.
    pub curriculum_generations: u64,
}

/// The seeds of a run's episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedSet {
    #[default]
    Training,
    Shared,
    HeldOut,
}

impl EvaluationSection {
    /// The seed of an episode under this section.
    pub fn episode_seed(&self, experiment_seed: u64, generation: u64, genome_id: u64, episode: u32) -> u64 {
        match self.seeds {
            SeedSet::Training => neatwalk_shared::seed::episode_seed(experiment_seed, generation, genome_id, episode),
            // Genome ids start at 0 and only grow: "genome" u64::MAX is nobody's.
            SeedSet::Shared => neatwalk_shared::seed::episode_seed(experiment_seed, generation, u64::MAX, episode),
            SeedSet::HeldOut => neatwalk_shared::seed::test_seed(u64::from(episode)),
        }
    }
}

impl Default for EvaluationSection {
    fn default() -> Self {
        EvaluationSection {
            penalty_fitness: 0.0,
            max_attempts: 3,
            episodes: 1,
            validation_episodes: 0,
            validation_set: Vec::new(),
            validation_candidates: 1,
            validation_max_fell: 1.0,
            curriculum_generations: 0,
            aggregate: Aggregate::Mean,
            quantile: 0.5,
            seeds: SeedSet::Training,
        }
    }
}

/// Most episodes per genome.
pub const MAX_EPISODES: u32 = 1000;
/// Most validation candidates per generation.
pub const MAX_VALIDATION_CANDIDATES: u32 = 100;
/// Longest curriculum: the strength step per generation stays above 1e-6.
pub const MAX_CURRICULUM_GENERATIONS: u64 = 1_000_000;

/// A parsed, validated experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    pub experiment: ExperimentSection,
    /// `experiment.task`, parsed.
    pub kind: TaskKind,
    pub budget: Budget,
    pub neat: NeatConfig,
    pub task: TaskConfig,
    /// The conditions of the validation episodes: [`Self::task`] with
    /// `evaluation.validation_set` applied (the task itself when that is empty).
    pub validation_task: TaskConfig,
    pub evaluation: EvaluationSection,
    /// Generation 0's genomes, when the run is seeded from a saved population.
    pub initial_population: Option<Vec<neatwalk_shared::Genome>>,
    /// The file as submitted.
    pub source: String,
}

/// `[initial_population]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct InitialPopulationSection {
    /// A JSON array of genomes (the format of `population-final.json`).
    genomes_json: String,
}

/// The tables an experiment file may have.
const TABLES: [&str; 6] = ["experiment", "budget", "neat", "task", "evaluation", "initial_population"];

/// An experiment (or sweep) file as a TOML table; a syntax error is an error of `(file)`.
pub fn parse_table(text: &str) -> Result<toml::Table, ConfigError> {
    text.parse().map_err(|e: toml::de::Error| ConfigError::new("(file)", format!("not valid TOML: {}", e.message())))
}

/// Applies `KEY=VALUE` settings (TOML values, dotted keys) to a file's table; a setting
/// that is not `KEY=VALUE` or whose value is not TOML is an error of `flag`.
pub fn apply_settings(table: &mut toml::Table, settings: &[String], flag: &str) -> Result<(), ConfigError> {
    for s in settings {
        let (key, value) = s
            .split_once('=')
            .ok_or_else(|| ConfigError::new(flag, format!("expected KEY=VALUE, got {:?}", crate::rpc::clip(s, 80))))?;
        let parsed: toml::Table = format!("v = {value}").parse().map_err(|e: toml::de::Error| {
            ConfigError::new(flag, format!("{key}: {value:?} is not a TOML value: {}", e.message()))
        })?;
        crate::sweep::set_path(table, key.trim(), parsed["v"].clone())?;
    }
    Ok(())
}

/// Sets `[initial_population] genomes_json` of an experiment file to the genomes of a
/// `population-final.json`, keeping every other key (comments and layout are not kept:
/// the file is written anew).
pub fn with_initial_population(source: &str, population_json: &str) -> Result<String, ConfigError> {
    let mut table = parse_table(source)?;
    let genomes: Vec<neatwalk_shared::Genome> = serde_json::from_str(population_json).map_err(|e| {
        ConfigError::new("initial_population.genomes_json", format!("not a JSON array of genomes: {e}"))
    })?;
    let mut section = toml::Table::new();
    section.insert("genomes_json".into(), toml::Value::String(serde_json::to_string(&genomes).expect("genomes")));
    table.insert("initial_population".into(), toml::Value::Table(section));
    Ok(toml::to_string(&table).expect("a TOML table serialises"))
}

/// An experiment file with `budget.generations` set, every other key kept (comments and
/// layout are not kept: the file is written anew). `generations` names the error of a
/// value TOML cannot hold; the budget's own checks name `budget.generations`.
pub fn with_generations(source: &str, generations: u64) -> Result<String, ConfigError> {
    let n = i64::try_from(generations)
        .map_err(|_| ConfigError::new("generations", format!("{generations} is more than a TOML integer holds")))?;
    let mut table = parse_table(source)?;
    crate::sweep::set_path(&mut table, "budget.generations", toml::Value::Integer(n))?;
    Ok(toml::to_string(&table).expect("a TOML table serialises"))
}

/// Where a relative `task.urdf` is read from, and which paths are allowed.
#[derive(Debug, Clone, Copy)]
pub enum UrdfSource<'a> {
    /// The CLI: the user's own files, a relative path taken from the experiment file's folder.
    Local(&'a std::path::Path),
    /// A coordinator reading for a remote client: only relative paths inside this folder
    /// (its `--data`), so a client cannot make it read `/dev/zero`, a FIFO or `/etc/passwd`.
    Confined(&'a std::path::Path),
}

/// Puts the content of the file `[task] urdf` names into `[task] urdf_text`, so the
/// experiment is self-contained: no worker, no resume and no report needs the file again.
/// A source without `task.urdf`, or with `urdf_text` already, is returned unchanged.
pub fn with_urdf_inlined(source: &str, from: UrdfSource<'_>) -> Result<String, ConfigError> {
    use std::path::{Component, Path};
    let mut table = parse_table(source)?;
    let Some(task) = table.get_mut("task").and_then(toml::Value::as_table_mut) else { return Ok(source.to_string()) };
    let path = match task.get("urdf") {
        Some(toml::Value::String(p)) if !p.is_empty() && !task.contains_key("urdf_text") => p.clone(),
        _ => return Ok(source.to_string()),
    };
    let relative = Path::new(&path);
    let full = match from {
        UrdfSource::Local(_) if relative.is_absolute() => relative.to_path_buf(),
        UrdfSource::Local(base) => base.join(relative),
        UrdfSource::Confined(base) => {
            if !relative.components().all(|c| matches!(c, Component::Normal(_))) {
                return Err(ConfigError::new(
                    "task.urdf",
                    "a coordinator reads only relative paths inside its --data folder (no `/`, `..`); \
                     send the file's content as task.urdf_text (the CLI does)",
                ));
            }
            base.join(relative)
        }
    };
    let text = neatwalk_eval::task::read_urdf(&full).map_err(|e| ConfigError::new("task.urdf", e.problem()))?;
    task.insert("urdf_text".into(), toml::Value::String(text));
    Ok(toml::to_string(&table).expect("a TOML table serialises"))
}

fn section<T: serde::de::DeserializeOwned>(table: &toml::Table, key: &str) -> Result<Option<T>, ConfigError> {
    match table.get(key) {
        None => Ok(None),
        Some(toml::Value::Table(_)) => {
            let v = table[key].clone();
            v.try_into().map(Some).map_err(|e: toml::de::Error| ConfigError::new(key, e.message().trim().to_string()))
        }
        Some(other) => Err(ConfigError::new(key, format!("must be a table, got {}", other.type_str()))),
    }
}

/// The task of a file's table: `[task]` for task `name`, built once so that an unknown
/// task or an unreadable URDF is refused with its key.
fn task_of(table: &toml::Table, name: &str, kind: TaskKind, neat: &NeatConfig) -> Result<TaskConfig, ConfigError> {
    let biped: Option<BipedConfig> = section(table, "task")?;
    let task = TaskConfig {
        output_activation: neat.output_activation,
        biped: if kind.is_biped() { Some(biped.unwrap_or_default()) } else { biped },
    };
    registry::build_task(name, &task).map_err(|e| match e.split_once(": ") {
        Some((key, problem)) if key.starts_with('`') || key.starts_with("task") || key.starts_with("experiment") => {
            ConfigError::new(key.trim_matches('`'), problem)
        }
        _ => ConfigError::new("task", e),
    })?;
    Ok(task)
}

/// The validation episodes' task: `[task]` with `evaluation.validation_set` applied. Every
/// problem is an error of `evaluation.validation_set`, naming the setting's own key.
fn validation_task_of(
    table: &toml::Table,
    name: &str,
    kind: TaskKind,
    neat: &NeatConfig,
    evaluation: &EvaluationSection,
    shape: (u32, u32),
) -> Result<TaskConfig, ConfigError> {
    const KEY: &str = "evaluation.validation_set";
    if evaluation.validation_episodes == 0 {
        return Err(ConfigError::new(KEY, "sets the validation episodes' conditions, but validation_episodes is 0"));
    }
    if !kind.is_biped() {
        return Err(ConfigError::new(KEY, format!("changes `[task]`, which task {name:?} does not have")));
    }
    if let Some(s) = evaluation.validation_set.iter().find(|s| !s.trim_start().starts_with("task.")) {
        return Err(ConfigError::new(
            KEY,
            format!("{:?}: only task.KEY=VALUE settings change the conditions", crate::rpc::clip(s, 80)),
        ));
    }
    let within = |e: ConfigError| {
        if e.key == KEY { e } else { ConfigError::new(KEY, format!("`{}`: {}", e.key, e.problem)) }
    };
    let mut changed = table.clone();
    apply_settings(&mut changed, &evaluation.validation_set, KEY).map_err(within)?;
    // The robot is not a condition, and a coordinator must not open a path a client names
    // after its URDF was inlined (`with_urdf_inlined`): compared before anything is read.
    let robot = |t: &toml::Table, key: &str| t.get("task").and_then(|task| task.get(key)).cloned();
    if ["urdf", "urdf_text"].iter().any(|key| robot(&changed, key) != robot(table, key)) {
        return Err(ConfigError::new(KEY, "changes the robot (task.urdf, task.urdf_text), which is not a condition"));
    }
    let task = task_of(&changed, name, kind, neat).map_err(within)?;
    let changed_shape = registry::task_shape(name, &task).expect("the task was just built");
    if changed_shape != shape {
        return Err(ConfigError::new(
            KEY,
            format!(
                "changes the network's inputs and outputs ({} and {} against {} and {}): \
                 a validated genome must fit both",
                changed_shape.0, changed_shape.1, shape.0, shape.1
            ),
        ));
    }
    Ok(task)
}

impl Experiment {
    /// Parses and validates an experiment file. The task is built once, so an unknown
    /// task or an unreadable URDF is refused here.
    pub fn parse(text: &str) -> Result<Experiment, ConfigError> {
        if text.trim().is_empty() {
            return Err(ConfigError::new("experiment", "the experiment file is empty"));
        }
        let table = parse_table(text)?;
        for key in table.keys() {
            if key == "sweep" {
                return Err(ConfigError::new("sweep", "a sweep file is run by `coordinator sweep`, not submitted"));
            }
            if !TABLES.contains(&key.as_str()) {
                return Err(ConfigError::new(key.clone(), format!("unknown table; expected {}", TABLES.join(", "))));
            }
        }
        let experiment: ExperimentSection =
            section(&table, "experiment")?.ok_or_else(|| ConfigError::new("experiment", "missing required table"))?;
        let budget: Budget = section(&table, "budget")?.unwrap_or_default();
        if budget.generations.is_none() && budget.fitness_target.is_none() {
            return Err(ConfigError::new("budget", "give budget.generations and/or budget.fitness_target"));
        }
        if experiment.name.len() > MAX_NAME_BYTES || experiment.name.chars().any(char::is_control) {
            return Err(ConfigError::new(
                "experiment.name",
                format!(
                    "must be at most {MAX_NAME_BYTES} bytes without control characters, got {} bytes",
                    experiment.name.len()
                ),
            ));
        }
        if budget.generations == Some(0) {
            return Err(ConfigError::new("budget.generations", "must be at least 1"));
        }
        if budget.fitness_target.is_some_and(|t| !t.is_finite()) {
            return Err(ConfigError::new("budget.fitness_target", "must be finite"));
        }
        let neat_table = match table.get("neat") {
            Some(toml::Value::Table(t)) => t.clone(),
            Some(_) => return Err(ConfigError::new("neat", "must be a table")),
            None => return Err(ConfigError::new("neat", "missing required table (at least `preset`)")),
        };
        let neat = NeatConfig::from_table(&neat_table, "neat")?;
        let evaluation: EvaluationSection = section(&table, "evaluation")?.unwrap_or_default();
        if !evaluation.penalty_fitness.is_finite() {
            return Err(ConfigError::new("evaluation.penalty_fitness", "must be finite"));
        }
        if !(1..=100).contains(&evaluation.max_attempts) {
            return Err(ConfigError::new(
                "evaluation.max_attempts",
                format!("must be in [1, 100], got {}", evaluation.max_attempts),
            ));
        }
        if evaluation.validation_episodes > MAX_EPISODES {
            return Err(ConfigError::new(
                "evaluation.validation_episodes",
                format!("must be at most {MAX_EPISODES}, got {}", evaluation.validation_episodes),
            ));
        }
        if !(1..=MAX_VALIDATION_CANDIDATES).contains(&evaluation.validation_candidates) {
            return Err(ConfigError::new(
                "evaluation.validation_candidates",
                format!("must be in [1, {MAX_VALIDATION_CANDIDATES}], got {}", evaluation.validation_candidates),
            ));
        }
        if evaluation.validation_candidates > 1 && evaluation.validation_episodes == 0 {
            return Err(ConfigError::new(
                "evaluation.validation_candidates",
                "picks among validated members, but validation_episodes is 0",
            ));
        }
        if !(0.0..=1.0).contains(&evaluation.validation_max_fell) {
            return Err(ConfigError::new(
                "evaluation.validation_max_fell",
                format!("must be a share in [0, 1], got {}", evaluation.validation_max_fell),
            ));
        }
        if evaluation.validation_max_fell < 1.0 && evaluation.validation_episodes == 0 {
            return Err(ConfigError::new(
                "evaluation.validation_max_fell",
                "limits the falls of validated members, but validation_episodes is 0",
            ));
        }
        if !(1..=MAX_EPISODES).contains(&evaluation.episodes) {
            return Err(ConfigError::new(
                "evaluation.episodes",
                format!("must be in [1, {MAX_EPISODES}], got {}", evaluation.episodes),
            ));
        }
        if !(0.0..=1.0).contains(&evaluation.quantile) {
            return Err(ConfigError::new(
                "evaluation.quantile",
                format!("must be in [0, 1], got {}", evaluation.quantile),
            ));
        }
        let kind = TaskKind::parse(&experiment.task).ok_or_else(|| {
            ConfigError::new(
                "experiment.task",
                format!("unknown task {:?}; known: {}", experiment.task, TaskKind::known()),
            )
        })?;
        let is_biped = kind.is_biped();
        let task = task_of(&table, &experiment.task, kind, &neat)?;
        let shape = registry::task_shape(&experiment.task, &task).expect("the task was just built");
        neat.check_inputs(shape.0, "neat")?;
        let validation_task = if evaluation.validation_set.is_empty() {
            task.clone()
        } else {
            validation_task_of(&table, &experiment.task, kind, &neat, &evaluation, shape)?
        };
        if evaluation.curriculum_generations > 0 && !is_biped {
            return Err(ConfigError::new(
                "evaluation.curriculum_generations",
                format!("scales `[task.perturbation]`, which task {:?} does not have", experiment.task),
            ));
        }
        if evaluation.curriculum_generations > MAX_CURRICULUM_GENERATIONS {
            return Err(ConfigError::new(
                "evaluation.curriculum_generations",
                format!("must be at most {MAX_CURRICULUM_GENERATIONS}, got {}", evaluation.curriculum_generations),
            ));
        }
        let mut parsed = Experiment {
            experiment,
            kind,
            budget,
            neat,
            task,
            validation_task,
            evaluation,
            initial_population: None,
            source: text.to_string(),
        };
        if let Some(section) = section::<InitialPopulationSection>(&table, "initial_population")? {
            let key = "initial_population.genomes_json";
            let genomes: Vec<neatwalk_shared::Genome> = serde_json::from_str(&section.genomes_json)
                .map_err(|e| ConfigError::new(key, format!("not a JSON array of genomes: {e}")))?;
            let (inputs, outputs) = parsed.shape();
            if let Some(i) = genomes.iter().position(|g| (g.num_inputs, g.num_outputs) != (inputs, outputs)) {
                return Err(ConfigError::new(
                    key,
                    format!(
                        "genome {i} has {} inputs and {} outputs; the task has {inputs} and {outputs}",
                        genomes[i].num_inputs, genomes[i].num_outputs
                    ),
                ));
            }
            // Built once here so a bad seed population is refused at submit, not at start.
            neatwalk_neat::Population::from_genomes(parsed.neat.clone(), genomes.clone(), parsed.experiment.seed)
                .map_err(|e| ConfigError::new(key, e.to_string()))?;
            parsed.initial_population = Some(genomes);
        }
        Ok(parsed)
    }

    /// Generation 0: fresh genomes from the seed, or the saved ones.
    pub fn first_population(&self) -> neatwalk_neat::Population {
        match &self.initial_population {
            Some(genomes) => {
                neatwalk_neat::Population::from_genomes(self.neat.clone(), genomes.clone(), self.experiment.seed)
                    .expect("checked at parse")
            }
            None => {
                let (inputs, outputs) = self.shape();
                neatwalk_neat::Population::new(self.neat.clone(), inputs, outputs, self.experiment.seed)
            }
        }
    }

    /// Input and output counts of the task.
    pub fn shape(&self) -> (u32, u32) {
        registry::task_shape(&self.experiment.task, &self.task).expect("validated task")
    }

    /// The strength of the perturbations generation `generation` trains on: 1 without a
    /// curriculum (`[evaluation] curriculum_generations`).
    pub fn curriculum_strength(&self, generation: u64) -> f64 {
        match self.evaluation.curriculum_generations {
            0 => 1.0,
            g => ((generation + 1) as f64 / g as f64).min(1.0),
        }
    }

    /// The task generation `generation` trains on: [`Self::task`] with its perturbations
    /// at the curriculum's strength (the task itself, bit for bit, without one).
    pub fn task_at(&self, generation: u64) -> TaskConfig {
        let strength = self.curriculum_strength(generation);
        let mut task = self.task.clone();
        if let Some(b) = task.biped.as_mut() {
            b.perturbation = b.perturbation.scaled(strength);
        }
        task
    }

    /// [`Self::task_at`] as TOML: the spec workers get for that generation's jobs.
    pub fn task_toml_at(&self, generation: u64) -> String {
        toml::to_string(&self.task_at(generation)).expect("task config serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const XOR: &str =
        "[experiment]\ntask = \"xor\"\nseed = 1\n[budget]\ngenerations = 10\n[neat]\npreset = \"canonical\"\n";

    #[test]
    fn with_generations_changes_the_budget_and_nothing_else() {
        let walk = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../assets/experiments/walk-mirrored-ep8.toml"
        ))
        .unwrap();
        let before = Experiment::parse(&walk).unwrap();
        let mut after = Experiment::parse(&with_generations(&walk, 57).unwrap()).unwrap();
        assert_eq!(after.budget.generations, Some(57));
        assert_ne!(after.source, before.source, "the file is written anew");
        after.budget = before.budget.clone();
        after.source = before.source.clone();
        assert_eq!(after, before, "every other key, floats to the bit, is kept");
        let key = |n: u64| Experiment::parse(&with_generations(XOR, n).unwrap()).unwrap_err().key;
        assert_eq!(key(0), "budget.generations");
        assert_eq!(with_generations(XOR, u64::MAX).unwrap_err().key, "generations");
    }

    /// A temporary folder removed when the test ends.
    struct TempDir(std::path::PathBuf);
    impl TempDir {
        fn path(&self) -> &std::path::Path {
            &self.0
        }
    }
    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn a_urdf_is_read_once_from_a_regular_file() {
        let dir = std::env::temp_dir().join(format!("neatwalk-urdf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let dir = TempDir(dir);
        let urdf = include_str!("../../assets/biped.urdf");
        std::fs::write(dir.path().join("robot.urdf"), urdf).unwrap();
        let source = "[experiment]\ntask = \"biped-stand\"\nseed = 1\n[budget]\ngenerations = 1\n\
                      [neat]\npreset = \"reference\"\n[task]\nurdf = \"robot.urdf\"\n";
        // Relative to the experiment's folder (CLI) or to --data (coordinator): same result.
        let local = with_urdf_inlined(source, UrdfSource::Local(dir.path())).unwrap();
        let confined = with_urdf_inlined(source, UrdfSource::Confined(dir.path())).unwrap();
        assert_eq!(local, confined);
        let parsed = Experiment::parse(&local).unwrap();
        assert_eq!(parsed.task.biped.as_ref().unwrap().urdf_text, urdf);
        // Inlined once: a second pass changes nothing, even where the file no longer exists.
        assert_eq!(with_urdf_inlined(&local, UrdfSource::Local(std::path::Path::new("/nonexistent"))).unwrap(), local);

        let refused = |path: &str, from: UrdfSource<'_>| {
            let e = with_urdf_inlined(&source.replace("robot.urdf", path), from).unwrap_err();
            assert_eq!(e.key, "task.urdf", "{path}: {e}");
            e.problem
        };
        assert!(refused("/dev/zero", UrdfSource::Local(dir.path())).contains("not a regular file"));
        assert!(refused("/dev/zero", UrdfSource::Confined(dir.path())).contains("--data"));
        assert!(refused("../robot.urdf", UrdfSource::Confined(dir.path())).contains("--data"));
        assert!(refused("missing.urdf", UrdfSource::Local(dir.path())).contains("missing.urdf"));
        std::fs::write(dir.path().join("big.urdf"), vec![b' '; neatwalk_shared::biped::MAX_URDF_BYTES + 1]).unwrap();
        assert!(refused("big.urdf", UrdfSource::Confined(dir.path())).contains("bytes"));
        // A FIFO is refused from its metadata: reading it would block until written.
        let fifo = dir.path().join("fifo.urdf");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
        if made {
            assert!(refused("fifo.urdf", UrdfSource::Confined(dir.path())).contains("not a regular file"));
        }
    }

    #[test]
    fn mirrored_legs_on_a_robot_whose_legs_differ_is_refused() {
        // The built-in robot with the left knee's range changed (its second knee limit).
        let urdf = include_str!("../../assets/biped.urdf");
        let knee = "lower=\"-1.57\" upper=\"0.2\"";
        let at = urdf.rfind(knee).unwrap();
        let lopsided = format!("{}lower=\"-1.0\" upper=\"0.2\"{}", &urdf[..at], &urdf[at + knee.len()..]);
        let source = |mirrored: bool| {
            let mut table: toml::Table = toml::from_str(
                "[experiment]\ntask = \"biped-walk-distance\"\nseed = 1\n[budget]\ngenerations = 1\n\
                 [neat]\npreset = \"canonical\"\n[task]\ngait_clock_hz = 1.5\n",
            )
            .unwrap();
            let task = table["task"].as_table_mut().unwrap();
            task.insert("mirrored_legs".into(), mirrored.into());
            task.insert("urdf_text".into(), lopsided.clone().into());
            toml::to_string(&table).unwrap()
        };
        Experiment::parse(&source(false)).expect("unmirrored, the legs may differ");
        let e = Experiment::parse(&source(true)).unwrap_err();
        assert_eq!(e.key, "task.mirrored_legs", "{e}");
        assert!(e.problem.contains("`knee_r` and `knee_l`"), "{e}");
    }

    #[test]
    fn a_good_file_parses() {
        let e = Experiment::parse(XOR).unwrap();
        assert_eq!(e.shape(), (3, 1));
        assert_eq!(e.budget.generations, Some(10));
        let spec: TaskConfig = toml::from_str(&e.task_toml_at(0)).unwrap();
        assert_eq!(spec, e.task);
    }

    #[test]
    fn a_curriculum_weakens_only_the_first_generations_and_only_on_biped_tasks() {
        let walk = "[experiment]\ntask = \"biped-walk-distance\"\nseed = 1\n[budget]\ngenerations = 10\n\
                    [neat]\npreset = \"canonical\"\n[evaluation]\ncurriculum_generations = 4\n\
                    [task.perturbation]\npush_rate_hz = 0.5\npush_impulse = 8.0\n";
        let e = Experiment::parse(walk).unwrap();
        let impulse = |g: u64| e.task_at(g).biped.unwrap().perturbation.push_impulse;
        assert_eq!([impulse(0), impulse(1), impulse(3), impulse(9)], [2.0, 4.0, 8.0, 8.0]);
        assert_eq!(e.task_at(3), e.task, "full strength is the task itself");
        let off = Experiment::parse(&walk.replace("curriculum_generations = 4", "curriculum_generations = 0")).unwrap();
        assert_eq!((off.task_at(0), off.curriculum_strength(0)), (off.task.clone(), 1.0));
        let err = Experiment::parse(&format!("{XOR}[evaluation]\ncurriculum_generations = 3\n")).unwrap_err();
        assert_eq!(err.key, "evaluation.curriculum_generations");
        assert!(err.problem.contains("xor"), "{}", err.problem);
        let err = Experiment::parse(&walk.replace("= 4", "= 2000000")).unwrap_err();
        assert_eq!(err.key, "evaluation.curriculum_generations");
    }

    #[test]
    fn validation_options_are_bounded_and_need_validation() {
        let walk = "[experiment]\ntask = \"biped-walk-distance\"\nseed = 1\n[budget]\ngenerations = 10\n\
                    [neat]\npreset = \"canonical\"\n[evaluation]\nvalidation_episodes = 5\nvalidation_candidates = 4\n";
        let parsed = Experiment::parse(walk).unwrap().evaluation;
        assert_eq!((parsed.validation_candidates, parsed.validation_max_fell), (4, 1.0));
        assert_eq!(Experiment::parse(XOR).unwrap().evaluation.validation_candidates, 1, "the default");
        let limited = walk.replace("candidates = 4", "candidates = 4\nvalidation_max_fell = 0.1");
        assert_eq!(Experiment::parse(&limited).unwrap().evaluation.validation_max_fell, 0.1);
        let unvalidated = |text: &str| text.replace("validation_episodes = 5", "validation_episodes = 0");
        for (text, key, problem) in [
            (walk.replace("candidates = 4", "candidates = 0"), "candidates", "must be in [1, 100], got 0"),
            (walk.replace("candidates = 4", "candidates = 101"), "candidates", "must be in [1, 100], got 101"),
            (unvalidated(walk), "candidates", "validation_episodes is 0"),
            (limited.replace("= 0.1", "= 1.5"), "max_fell", "must be a share in [0, 1], got 1.5"),
            (limited.replace("= 0.1", "= nan"), "max_fell", "must be a share in [0, 1], got NaN"),
            (unvalidated(&limited.replace("validation_candidates = 4\n", "")), "max_fell", "validation_episodes is 0"),
        ] {
            let err = Experiment::parse(&text).unwrap_err();
            assert_eq!(err.key, format!("evaluation.validation_{key}"), "{err}");
            assert!(err.problem.contains(problem), "{}", err.problem);
        }
        // One candidate without validation is the default spelt out.
        let one = walk
            .replace("validation_episodes = 5", "validation_episodes = 0")
            .replace("candidates = 4", "candidates = 1");
        assert!(Experiment::parse(&one).is_ok());
    }

    #[test]
    fn validation_episodes_may_have_conditions_of_their_own() {
        let walk = "[experiment]\ntask = \"biped-walk-distance\"\nseed = 1\n[budget]\ngenerations = 10\n\
                    [neat]\npreset = \"canonical\"\n[evaluation]\nvalidation_episodes = 5\n\
                    [task]\nepisode_seconds = 8.0\n[task.perturbation]\nstart_pose = 0.01\n";
        let e = Experiment::parse(walk).unwrap();
        assert_eq!(e.validation_task, e.task, "no settings: the training conditions");
        let with = |sets: &str| {
            walk.replace("validation_episodes = 5\n", &format!("validation_episodes = 5\nvalidation_set = {sets}\n"))
        };
        let e =
            Experiment::parse(&with(r#"["task.episode_seconds=20.0", "task.perturbation.start_pose = 0.0"]"#)).unwrap();
        let (trained, validated) = (e.task.biped.clone().unwrap(), e.validation_task.biped.clone().unwrap());
        assert_eq!((trained.episode_seconds, trained.perturbation.start_pose), (8.0, 0.01));
        assert_eq!((validated.episode_seconds, validated.perturbation.start_pose), (20.0, 0.0));
        assert_eq!(
            BipedConfig { episode_seconds: 8.0, perturbation: trained.perturbation.clone(), ..validated },
            trained
        );
        // Each problem is an error of the key, naming what is wrong.
        let problem = |text: &str| {
            let err = Experiment::parse(text).unwrap_err();
            assert_eq!(err.key, "evaluation.validation_set", "{err}");
            err.problem
        };
        assert!(problem(&with(r#"["task.kp=-1.0"]"#)).contains("task.kp"));
        assert!(problem(&with(r#"["budget.generations=3"]"#)).contains("only task."));
        assert!(problem(&with(r#"["task.episode_seconds"]"#)).contains("KEY=VALUE"));
        assert!(problem(&with(r#"["task.balance_inputs=true"]"#)).contains("inputs and outputs"));
        assert!(problem(&with(r#"["task.urdf='/dev/zero'"]"#)).contains("robot"));
        assert!(
            problem(
                &with(r#"["task.episode_seconds=20.0"]"#).replace("validation_episodes = 5", "validation_episodes = 0")
            )
            .contains("validation_episodes is 0")
        );
        assert!(
            problem(&format!("{XOR}[evaluation]\nvalidation_episodes = 2\nvalidation_set = [\"task.kp=1.0\"]\n"))
                .contains("xor")
        );
    }

    #[test]
    fn bad_files_name_the_field() {
        let key = |text: &str| Experiment::parse(text).unwrap_err().key;
        assert_eq!(key(""), "experiment");
        assert_eq!(key(&XOR.replace("task = \"xor\"", "task = \"juggle\"")), "experiment.task");
        assert_eq!(key(&XOR.replace("seed = 1\n", "")), "experiment");
        assert!(Experiment::parse(&XOR.replace("seed = 1\n", "")).unwrap_err().problem.contains("seed"));
        assert_eq!(
            key(&XOR.replace("preset = \"canonical\"", "preset = \"canonical\"\npopulation_size = -5")),
            "neat.population_size"
        );
        assert_eq!(
            key(&XOR.replace("preset = \"canonical\"", "preset = \"canonical\"\npopulaton = 5")),
            "neat.populaton"
        );
        assert_eq!(key(&XOR.replace("generations = 10", "generations = 0")), "budget.generations");
        let long =
            format!("[experiment]\nname = \"{}\"\n{}", "n".repeat(MAX_NAME_BYTES + 1), &XOR["[experiment]\n".len()..]);
        assert_eq!(key(&long), "experiment.name");
        assert_eq!(key(&XOR.replace("seed = 1", "seed = 1\nname = \"a\\u0007b\"")), "experiment.name");
        assert_eq!(key(&format!("{XOR}[extra]\na = 1\n")), "extra");
        assert_eq!(key(&format!("{XOR}[task]\nepisode_seconds = 3.0\n")), "task");
        let walk = XOR.replace("\"xor\"", "\"biped-walk\"");
        assert_eq!(key(&format!("{walk}[task]\nphysics_hz = 5.0\n")), "task.physics_hz");
        assert!(Experiment::parse(&format!("{walk}[task]\nphysics_hz = 240.0\n")).is_ok());
        // Input indices are checked against the task's inputs (XOR has 3).
        let unconnected = |list: &str| {
            XOR.replace("preset = \"canonical\"", &format!("preset = \"canonical\"\nunconnected_inputs = {list}"))
        };
        assert!(Experiment::parse(&unconnected("[2]")).is_ok());
        let e = Experiment::parse(&unconnected("[0, 3]")).unwrap_err();
        assert!(e.key == "neat.unconnected_inputs[1]" && e.problem.contains("3 inputs"), "{e}");
        assert_eq!(key(&unconnected("[1, 1]")), "neat.unconnected_inputs[1]");
        assert_eq!(key(&unconnected("[-1]")), "neat.unconnected_inputs");
    }

    #[test]
    fn a_saved_population_seeds_generation_zero() {
        let saved = Experiment::parse(XOR).unwrap().first_population();
        let genomes: Vec<&neatwalk_shared::Genome> = saved.members().iter().map(|m| &m.genome).collect();
        let json = serde_json::to_string(&genomes).unwrap();
        let seeded = with_initial_population(&XOR.replace("seed = 1", "seed = 99"), &json).unwrap();
        let e = Experiment::parse(&seeded).unwrap();
        assert_eq!(e.experiment.seed, 99, "the rest of the file is kept");
        let first = e.first_population();
        let again: Vec<&neatwalk_shared::Genome> = first.members().iter().map(|m| &m.genome).collect();
        assert_eq!(again, genomes, "generation 0 is the saved genomes, not fresh ones from seed 99");

        let key = |text: &str| Experiment::parse(text).unwrap_err();
        let e = key(&format!("{XOR}[initial_population]\ngenomes_json = 'not json'\n"));
        assert_eq!(e.key, "initial_population.genomes_json");
        // A population of another task's shape is refused by name.
        let walk = XOR.replace("\"xor\"", "\"biped-walk\"");
        let e = key(&with_initial_population(&walk, &json).unwrap());
        assert!(e.key == "initial_population.genomes_json" && e.problem.contains("3 inputs"), "{e}");
        assert_eq!(
            key(&format!("{XOR}[initial_population]\ngenomes_json = '[]'\n")).key,
            "initial_population.genomes_json"
        );
    }
}

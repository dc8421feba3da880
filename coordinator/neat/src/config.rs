//! NEAT parameters: two presets, one strict config.
//!
//! An experiment's `[neat]` table names a `preset` (`"reference"`: the report's method,
//! SEED-SPEC §2-§5, bugs fixed; `"canonical"`: Stanley & Miikkulainen 2002, §6) and may
//! override any other field. Parsing is strict: an unknown key, a value of the wrong
//! type or a value out of range is an error that names the key and the allowed range.

use neatwalk_shared::{Activation, NetworkKind};
use serde::{Deserialize, Serialize};

/// Where the defaults come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The report's own NEAT variant (SEED-SPEC §2-§5), with its bugs fixed.
    Reference,
    /// Canonical NEAT as published in 2002 (SEED-SPEC §6).
    Canonical,
}

/// Whether a larger fitness is better.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FitnessDirection {
    Maximize,
    Minimize,
}

impl FitnessDirection {
    /// Whether fitness `a` is strictly better than `b`.
    pub fn better(self, a: f64, b: f64) -> bool {
        match self {
            FitnessDirection::Maximize => a > b,
            FitnessDirection::Minimize => a < b,
        }
    }
}

/// How genomes are mutated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MutationScheme {
    /// `randint(1, max_mutations)` operators per offspring, each drawn by the `op_*` weights.
    Reference,
    /// Independent probabilities per operator (`weight_mutate_prob`, `add_node_prob`, ...).
    Canonical,
}

/// How the canonical scheme's weight mutation treats a genome's genes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WeightMutation {
    /// Every gene on its own: perturbed with `weight_perturb_prob`, else replaced by
    /// `U(-weight_replace_range, weight_replace_range)`.
    #[default]
    Independent,
    /// Stanley's code (`Genome::mutate_link_weights` with rate 1): half the calls are
    /// severe, each gene then perturbed (70 %), replaced by `U(-weight_perturb_power,
    /// weight_perturb_power)` (20 %) or kept (10 %); in the other half every gene is
    /// perturbed, except that in a genome of ten or more genes the newest fifth (in
    /// innovation order) is perturbed (50 %), replaced (20 %) or kept (30 %). A child's
    /// weights are thus either refined as a whole or shaken up as a whole.
    /// `weight_perturb_prob` and `weight_replace_range` are not used.
    Stanley,
}

/// Weights of the two genes that replace a split connection of weight `w`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitWeights {
    /// Incoming 1.0, outgoing `w` (canonical NEAT: the split changes nothing at first).
    OneThenOld,
    /// Incoming random, outgoing `w` (what the reference code does).
    RandomThenOld,
    /// Incoming `w`, outgoing 1.0 (what the report's text says).
    OldThenOne,
}

/// How a genome is assigned to a species.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeciationRule {
    /// First species all of whose current members are within the threshold (the reference).
    AllMembers,
    /// First species whose representative (a member of the previous generation) is within
    /// the threshold (canonical NEAT).
    Representative,
}

/// How the next generation is produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReproductionScheme {
    /// Offspring quota linear in species mean score between `min_offspring` and
    /// `max_offspring`; the dominant crosses with the others; parents survive; worst
    /// species dropped above `max_population`.
    Reference,
    /// Explicit fitness sharing, proportional offspring, stagnation, elitism, survival
    /// threshold, interspecies mating (canonical NEAT).
    Canonical,
}

/// How the canonical scheme turns each species' exact share of the next generation into
/// whole children.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OffspringRounding {
    /// Every share floored, the children left over to the largest fractions (ties: the
    /// older species).
    #[default]
    LargestRemainder,
    /// Stanley's code: species in order, each floored with the fraction carried into the
    /// next, so a run of species with shares under one gets one child every so many
    /// species instead of none; a child the floating-point carry falls short of goes to
    /// the species with the largest share.
    Carried,
}

/// Every NEAT parameter. See the README's experiment reference for the presets' values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeatConfig {
    /// The preset the defaults came from.
    pub preset: Preset,

    // ---- population
    /// Genomes in the first generation (and, for canonical reproduction, in every one).
    pub population_size: usize,
    /// Whether the task's fitness is to be maximised or minimised.
    pub fitness_direction: FitnessDirection,

    // ---- genes
    /// Initial connection weights are uniform in `[-initial_weight_range, initial_weight_range]`.
    pub initial_weight_range: f64,
    /// Inputs (0-based indices) that generation 0 leaves unconnected; every other input is
    /// connected to every output as usual. "Add connection" may connect them later, so
    /// selection decides whether they are used (as FS-NEAT does for all inputs). Empty: the
    /// fully connected start. (Absent from states saved before it existed: empty.)
    #[serde(default)]
    pub unconnected_inputs: Vec<u32>,
    /// Weights are clamped to `[-weight_max, weight_max]` after every mutation.
    pub weight_max: f64,
    /// Activation of hidden nodes.
    pub hidden_activation: Activation,
    /// Activation of output nodes.
    pub output_activation: Activation,
    /// `feed_forward` (acyclic genomes) or `recurrent` (cycles and self loops allowed,
    /// state kept across a task's steps; see `neatwalk_shared::phenotype`).
    pub network: NetworkKind,

    // ---- mutation
    /// Which mutation scheme applies.
    pub mutation_scheme: MutationScheme,
    /// Reference scheme: each offspring gets `randint(1, max_mutations)` operators.
    pub max_mutations: u32,
    /// Reference scheme: relative weight of "add connection".
    pub op_add_connection: f64,
    /// Reference scheme: relative weight of "add node".
    pub op_add_node: f64,
    /// Reference scheme: relative weight of "remove node".
    pub op_remove_node: f64,
    /// Reference scheme: relative weight of "toggle a gene".
    pub op_toggle: f64,
    /// Reference scheme: relative weight of "perturb a weight".
    pub op_perturb_weight: f64,
    /// Reference scheme: a perturbation is `w += U(-1, 1) * perturb_fraction * w`.
    pub perturb_fraction: f64,
    /// Canonical scheme: probability that an offspring's weights are mutated.
    pub weight_mutate_prob: f64,
    /// Canonical scheme: how the genes of a mutated genome are treated, `independent` or
    /// `stanley`. (Absent from states saved before it existed: `independent`.)
    #[serde(default)]
    pub weight_mutation: WeightMutation,
    /// Canonical scheme: per gene, probability of a perturbation (else a replacement).
    pub weight_perturb_prob: f64,
    /// Canonical scheme: a perturbation adds `U(-weight_perturb_power, weight_perturb_power)`.
    pub weight_perturb_power: f64,
    /// Canonical scheme: a replacement draws `U(-weight_replace_range, weight_replace_range)`.
    pub weight_replace_range: f64,
    /// Canonical scheme: probability that an offspring's node biases are mutated.
    pub bias_mutate_prob: f64,
    /// Canonical scheme: a bias perturbation adds `U(-bias_perturb_power, bias_perturb_power)`.
    pub bias_perturb_power: f64,
    /// Canonical scheme: probability of adding a node.
    pub add_node_prob: f64,
    /// Canonical scheme: probability of adding a connection.
    pub add_connection_prob: f64,
    /// Canonical scheme: probability of deleting a connection gene.
    pub delete_connection_prob: f64,
    /// Canonical scheme: probability of toggling a gene's enabled flag.
    pub toggle_prob: f64,
    /// Weights of the two genes that replace a split connection.
    pub split_weights: SplitWeights,
    /// Random node pairs tried by "add connection" before it gives up.
    pub add_connection_attempts: u32,

    // ---- speciation
    /// `c1`: weight of excess genes in the compatibility distance.
    pub excess_coefficient: f64,
    /// `c2`: weight of disjoint genes.
    pub disjoint_coefficient: f64,
    /// `c3`: weight of the mean absolute weight difference of matching genes.
    pub weight_coefficient: f64,
    /// `E` and `D` are divided by the larger genome's gene count `N`, except that `N` is
    /// taken as 1 while that genome has fewer genes than this (the 2002 paper: 20; the
    /// reference always divides: 0).
    pub normalize_min_genes: usize,
    /// `delta_t` (canonical) / `delta_max` (reference): the species radius (the first
    /// generation's, when `target_species` adapts it).
    pub compatibility_threshold: f64,
    /// Adaptive speciation: after each speciation the threshold is multiplied by
    /// `1 + threshold_step` when there are more species than this, by
    /// `1 / (1 + threshold_step)` when there are fewer (0: a fixed threshold).
    pub target_species: usize,
    /// The relative step of adaptive speciation (see `target_species`).
    pub threshold_step: f64,
    /// How a genome is matched against a species.
    pub speciation: SpeciationRule,

    // ---- reproduction
    /// Which reproduction scheme applies.
    pub reproduction: ReproductionScheme,
    /// Reference scheme: offspring of the worst species.
    pub min_offspring: usize,
    /// Reference scheme: offspring of the best species; a species keeps its best
    /// `max_offspring + 1` members.
    pub max_offspring: usize,
    /// Reference scheme: species whose best is worst are dropped while the surviving
    /// parents outnumber this.
    pub max_population: usize,
    /// Canonical scheme: divide each fitness by its species' size.
    pub fitness_sharing: bool,
    /// Canonical scheme: a species whose best has not improved for this many generations
    /// stops reproducing.
    pub stagnation_generations: u32,
    /// Canonical scheme: this many best species are never removed for stagnation.
    pub species_elitism: usize,
    /// Canonical scheme, Stanley's "delta coding": when the population's best has not
    /// improved for this many generations, the next generation is bred from the two
    /// species with the best champions only, half each, every child a mutant of its
    /// species' champion (one copied unchanged), and the count starts again. Stanley's
    /// code uses `dropoff_age + 5` = 20. 0: off. (Absent from states saved before it
    /// existed: off.)
    #[serde(default)]
    pub population_stagnation_generations: u32,
    /// The best genome of a generation is copied unchanged into the next (both schemes;
    /// the reference scheme always keeps it among its survivors). Canonical NEAT's
    /// per-species elitism alone loses it when its species is small.
    pub keep_champion: bool,
    /// Canonical scheme: champions copied unchanged from each large enough species.
    pub elitism: usize,
    /// Canonical scheme: a species needs at least this many members for its champions
    /// to be copied (the paper: more than five).
    pub elitism_min_species_size: usize,
    /// Canonical scheme: how species' shares become whole children. (Absent from states
    /// saved before it existed: `largest_remainder`.)
    #[serde(default)]
    pub offspring_rounding: OffspringRounding,
    /// Canonical scheme: fraction of each species (best first) allowed to be parents.
    pub survival_threshold: f64,
    /// Canonical scheme: fraction of offspring made by mutation alone.
    pub mutation_only_prob: f64,
    /// Canonical scheme: probability that a crossover takes its second parent from
    /// another species.
    pub interspecies_mating_prob: f64,
    /// Probability that a crossover averages the weights (and biases) of
    /// matching genes instead of taking each from either parent. Stanley's code: 0.4.
    /// (Absent from states saved before it existed: 0.)
    #[serde(default)]
    pub crossover_average_prob: f64,
    /// Canonical scheme: probability that a child of crossover is left unmutated.
    /// Stanley's code: 0.2. (Absent from states saved before it existed: 0.)
    #[serde(default)]
    pub mate_only_prob: f64,
    /// A gene disabled in either parent is disabled in the child with this probability.
    pub disable_inherit_prob: f64,
    /// Canonical scheme: restart from a fresh population if every species goes extinct
    /// (otherwise the run stops with an error).
    pub reset_on_extinction: bool,
}

/// A config problem, naming the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {problem}")]
pub struct ConfigError {
    /// The full key, e.g. `neat.max_offspring`.
    pub key: String,
    /// What is wrong and what is allowed.
    pub problem: String,
}

impl ConfigError {
    pub fn new(key: impl Into<String>, problem: impl Into<String>) -> ConfigError {
        ConfigError { key: key.into(), problem: problem.into() }
    }
}

impl NeatConfig {
    /// The defaults of a preset.
    pub fn preset(preset: Preset) -> NeatConfig {
        match preset {
            Preset::Reference => NeatConfig {
                preset,
                population_size: 40,
                fitness_direction: FitnessDirection::Maximize,
                initial_weight_range: 1.0,
                unconnected_inputs: Vec::new(),
                weight_max: 1.0e6,
                hidden_activation: Activation::TwoTanh,
                output_activation: Activation::TwoTanh,
                network: NetworkKind::FeedForward,
                mutation_scheme: MutationScheme::Reference,
                max_mutations: 5,
                op_add_connection: 1.0,
                op_add_node: 1.0,
                op_remove_node: 1.0,
                op_toggle: 1.0,
                op_perturb_weight: 1.0,
                perturb_fraction: 0.5,
                weight_mutate_prob: 0.8,
                weight_mutation: WeightMutation::Independent,
                weight_perturb_prob: 0.9,
                weight_perturb_power: 0.5,
                weight_replace_range: 1.0,
                bias_mutate_prob: 0.0,
                bias_perturb_power: 0.5,
                add_node_prob: 0.03,
                add_connection_prob: 0.05,
                delete_connection_prob: 0.0,
                toggle_prob: 0.0,
                split_weights: SplitWeights::RandomThenOld,
                add_connection_attempts: 30,
                excess_coefficient: 1.5,
                disjoint_coefficient: 1.5,
                weight_coefficient: 0.4,
                normalize_min_genes: 0,
                compatibility_threshold: 0.25,
                target_species: 0,
                threshold_step: 0.1,
                speciation: SpeciationRule::AllMembers,
                reproduction: ReproductionScheme::Reference,
                min_offspring: 1,
                max_offspring: 8,
                max_population: 40,
                fitness_sharing: false,
                stagnation_generations: 15,
                species_elitism: 1,
                population_stagnation_generations: 0,
                keep_champion: true,
                elitism: 1,
                elitism_min_species_size: 6,
                offspring_rounding: OffspringRounding::LargestRemainder,
                survival_threshold: 0.2,
                mutation_only_prob: 0.25,
                interspecies_mating_prob: 0.0,
                crossover_average_prob: 0.0,
                mate_only_prob: 0.0,
                disable_inherit_prob: 0.5,
                reset_on_extinction: true,
            },
            Preset::Canonical => NeatConfig {
                preset,
                population_size: 150,
                fitness_direction: FitnessDirection::Maximize,
                initial_weight_range: 1.0,
                unconnected_inputs: Vec::new(),
                weight_max: 8.0,
                hidden_activation: Activation::SteepSigmoid,
                output_activation: Activation::SteepSigmoid,
                network: NetworkKind::FeedForward,
                mutation_scheme: MutationScheme::Canonical,
                max_mutations: 1,
                op_add_connection: 1.0,
                op_add_node: 1.0,
                op_remove_node: 1.0,
                op_toggle: 1.0,
                op_perturb_weight: 1.0,
                perturb_fraction: 0.5,
                weight_mutate_prob: 0.8,
                weight_mutation: WeightMutation::Independent,
                weight_perturb_prob: 0.9,
                weight_perturb_power: 4.0,
                weight_replace_range: 2.5,
                bias_mutate_prob: 0.0,
                bias_perturb_power: 0.5,
                add_node_prob: 0.03,
                add_connection_prob: 0.05,
                delete_connection_prob: 0.0,
                toggle_prob: 0.0,
                split_weights: SplitWeights::OneThenOld,
                add_connection_attempts: 30,
                excess_coefficient: 1.0,
                disjoint_coefficient: 1.0,
                weight_coefficient: 0.4,
                normalize_min_genes: 20,
                compatibility_threshold: 3.0,
                target_species: 0,
                threshold_step: 0.1,
                speciation: SpeciationRule::Representative,
                reproduction: ReproductionScheme::Canonical,
                min_offspring: 1,
                max_offspring: 8,
                max_population: 150,
                fitness_sharing: true,
                stagnation_generations: 15,
                species_elitism: 1,
                population_stagnation_generations: 0,
                keep_champion: true,
                elitism: 1,
                elitism_min_species_size: 6,
                offspring_rounding: OffspringRounding::LargestRemainder,
                survival_threshold: 0.2,
                mutation_only_prob: 0.25,
                interspecies_mating_prob: 0.001,
                crossover_average_prob: 0.0,
                mate_only_prob: 0.0,
                disable_inherit_prob: 0.75,
                reset_on_extinction: true,
            },
        }
    }

    /// Parses a `[neat]` table. `prefix` is the table's own key (`neat`), used in errors.
    pub fn from_table(table: &toml::Table, prefix: &str) -> Result<NeatConfig, ConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        let preset_value = table.get("preset").ok_or_else(|| {
            ConfigError::new(key("preset"), "missing required key; one of \"reference\", \"canonical\"")
        })?;
        let preset: Preset = preset_value.clone().try_into().map_err(|_| {
            ConfigError::new(key("preset"), format!("must be \"reference\" or \"canonical\", got {preset_value}"))
        })?;
        let defaults = toml::Table::try_from(NeatConfig::preset(preset)).expect("config serialises");
        let mut merged = defaults.clone();
        for (k, v) in table {
            if !defaults.contains_key(k) {
                return Err(ConfigError::new(key(k), "unknown key"));
            }
            // Deserialise with this key alone overridden, so a type error names its key.
            let mut probe = defaults.clone();
            probe.insert(k.clone(), v.clone());
            if let Err(e) = toml::Value::Table(probe).try_into::<NeatConfig>() {
                return Err(ConfigError::new(key(k), format!("invalid value {v}: {}", e.message())));
            }
            merged.insert(k.clone(), v.clone());
        }
        let config: NeatConfig = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::new(prefix, e.message().to_string()))?;
        config.validate(prefix)?;
        Ok(config)
    }

    /// Checks every range; the error names the key and the allowed range.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let key = |k: &str| format!("{prefix}.{k}");
        let prob = |k: &str, v: f64| -> Result<(), ConfigError> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(ConfigError::new(key(k), format!("must be a probability in [0, 1], got {v}")))
            }
        };
        let positive = |k: &str, v: f64, max: f64| -> Result<(), ConfigError> {
            if v > 0.0 && v <= max {
                Ok(())
            } else {
                Err(ConfigError::new(key(k), format!("must be in (0, {max}], got {v}")))
            }
        };
        let non_negative = |k: &str, v: f64, max: f64| -> Result<(), ConfigError> {
            if (0.0..=max).contains(&v) {
                Ok(())
            } else {
                Err(ConfigError::new(key(k), format!("must be in [0, {max}], got {v}")))
            }
        };
        let count = |k: &str, v: usize, min: usize, max: usize| -> Result<(), ConfigError> {
            if (min..=max).contains(&v) {
                Ok(())
            } else {
                Err(ConfigError::new(key(k), format!("must be an integer in [{min}, {max}], got {v}")))
            }
        };
        count("population_size", self.population_size, 2, 100_000)?;
        positive("initial_weight_range", self.initial_weight_range, 1.0e3)?;
        positive("weight_max", self.weight_max, 1.0e9)?;
        count("max_mutations", self.max_mutations as usize, 1, 1000)?;
        for (k, v) in [
            ("op_add_connection", self.op_add_connection),
            ("op_add_node", self.op_add_node),
            ("op_remove_node", self.op_remove_node),
            ("op_toggle", self.op_toggle),
            ("op_perturb_weight", self.op_perturb_weight),
        ] {
            non_negative(k, v, 1.0e6)?;
        }
        if self.mutation_scheme == MutationScheme::Reference
            && self.op_add_connection + self.op_add_node + self.op_remove_node + self.op_toggle + self.op_perturb_weight
                <= 0.0
        {
            return Err(ConfigError::new(key("op_add_connection"), "the five op_* weights must not all be 0"));
        }
        positive("perturb_fraction", self.perturb_fraction, 1.0e3)?;
        for (k, v) in [
            ("weight_mutate_prob", self.weight_mutate_prob),
            ("weight_perturb_prob", self.weight_perturb_prob),
            ("bias_mutate_prob", self.bias_mutate_prob),
            ("add_node_prob", self.add_node_prob),
            ("add_connection_prob", self.add_connection_prob),
            ("delete_connection_prob", self.delete_connection_prob),
            ("toggle_prob", self.toggle_prob),
            ("survival_threshold", self.survival_threshold),
            ("mutation_only_prob", self.mutation_only_prob),
            ("interspecies_mating_prob", self.interspecies_mating_prob),
            ("crossover_average_prob", self.crossover_average_prob),
            ("mate_only_prob", self.mate_only_prob),
            ("disable_inherit_prob", self.disable_inherit_prob),
        ] {
            prob(k, v)?;
        }
        if self.survival_threshold == 0.0 {
            return Err(ConfigError::new(key("survival_threshold"), "must be in (0, 1], got 0"));
        }
        non_negative("weight_perturb_power", self.weight_perturb_power, 1.0e3)?;
        non_negative("weight_replace_range", self.weight_replace_range, 1.0e3)?;
        non_negative("bias_perturb_power", self.bias_perturb_power, 1.0e3)?;
        count("add_connection_attempts", self.add_connection_attempts as usize, 1, 10_000)?;
        non_negative("excess_coefficient", self.excess_coefficient, 1.0e3)?;
        non_negative("disjoint_coefficient", self.disjoint_coefficient, 1.0e3)?;
        non_negative("weight_coefficient", self.weight_coefficient, 1.0e3)?;
        count("normalize_min_genes", self.normalize_min_genes, 0, 1_000_000)?;
        non_negative("compatibility_threshold", self.compatibility_threshold, 1.0e6)?;
        count("target_species", self.target_species, 0, 100_000)?;
        if !(self.threshold_step > 0.0 && self.threshold_step <= 1.0) {
            return Err(ConfigError::new(
                key("threshold_step"),
                format!("must be in (0, 1], got {}", self.threshold_step),
            ));
        }
        count("min_offspring", self.min_offspring, 0, 10_000)?;
        count("max_offspring", self.max_offspring, 1, 10_000)?;
        if self.min_offspring > self.max_offspring {
            return Err(ConfigError::new(
                key("min_offspring"),
                format!("must be at most max_offspring ({}), got {}", self.max_offspring, self.min_offspring),
            ));
        }
        count("max_population", self.max_population, 1, 100_000)?;
        count("stagnation_generations", self.stagnation_generations as usize, 1, 1_000_000)?;
        count("species_elitism", self.species_elitism, 0, 100_000)?;
        count("population_stagnation_generations", self.population_stagnation_generations as usize, 0, 1_000_000)?;
        count("elitism", self.elitism, 0, 100_000)?;
        count("elitism_min_species_size", self.elitism_min_species_size, 1, 100_000)?;
        Ok(())
    }

    /// Checks the keys that depend on the task's input count (`unconnected_inputs`): every
    /// index names an input, none twice.
    pub fn check_inputs(&self, num_inputs: u32, prefix: &str) -> Result<(), ConfigError> {
        let key = format!("{prefix}.unconnected_inputs");
        for (i, &input) in self.unconnected_inputs.iter().enumerate() {
            if input >= num_inputs {
                return Err(ConfigError::new(
                    format!("{key}[{i}]"),
                    format!(
                        "must be an input index in [0, {}], got {input} (the task has {num_inputs} inputs)",
                        num_inputs.saturating_sub(1)
                    ),
                ));
            }
            if self.unconnected_inputs[..i].contains(&input) {
                return Err(ConfigError::new(format!("{key}[{i}]"), format!("input {input} is listed twice")));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<NeatConfig, ConfigError> {
        NeatConfig::from_table(&text.parse::<toml::Table>().unwrap(), "neat")
    }

    #[test]
    fn presets_are_valid_and_overridable() {
        for p in [Preset::Reference, Preset::Canonical] {
            NeatConfig::preset(p).validate("neat").unwrap();
        }
        let c = parse("preset = \"reference\"\nmax_offspring = 5\n").unwrap();
        assert_eq!(c.max_offspring, 5);
        assert_eq!(c.population_size, 40);
        let c = parse("preset = \"canonical\"").unwrap();
        assert_eq!(c, NeatConfig::preset(Preset::Canonical));
    }

    #[test]
    fn bad_configs_name_the_key() {
        let e = parse("max_offspring = 5").unwrap_err();
        assert_eq!(e.key, "neat.preset");
        assert!(e.problem.contains("missing"));
        let e = parse("preset = \"fancy\"").unwrap_err();
        assert_eq!(e.key, "neat.preset");
        let e = parse("preset = \"reference\"\nmax_ofspring = 5").unwrap_err();
        assert_eq!(e.to_string(), "`neat.max_ofspring`: unknown key");
        let e = parse("preset = \"reference\"\nmax_offspring = \"five\"").unwrap_err();
        assert_eq!(e.key, "neat.max_offspring");
        let e = parse("preset = \"canonical\"\nadd_node_prob = 1.5").unwrap_err();
        assert_eq!(e.key, "neat.add_node_prob");
        assert!(e.problem.contains("[0, 1]"), "{}", e.problem);
        let e = parse("preset = \"canonical\"\npopulation_size = -3").unwrap_err();
        assert_eq!(e.key, "neat.population_size");
        let e = parse("preset = \"canonical\"\npopulation_size = 1").unwrap_err();
        assert!(e.problem.contains("[2, 100000]"), "{}", e.problem);
        let e = parse("preset = \"reference\"\nmin_offspring = 9").unwrap_err();
        assert_eq!(e.key, "neat.min_offspring");
        let e = parse("preset = \"reference\"\nhidden_activation = \"swish\"").unwrap_err();
        assert_eq!(e.key, "neat.hidden_activation");
        let e = parse("preset = \"canonical\"\noffspring_rounding = \"stochastic\"").unwrap_err();
        assert_eq!(e.key, "neat.offspring_rounding");
    }

    #[test]
    fn offspring_rounding_parses_and_a_state_saved_before_it_reads_as_the_largest_remainder() {
        let c = parse("preset = \"canonical\"\noffspring_rounding = \"carried\"").unwrap();
        assert_eq!(c.offspring_rounding, OffspringRounding::Carried);
        let mut saved = toml::Table::try_from(NeatConfig::preset(Preset::Canonical)).unwrap();
        assert!(saved.remove("offspring_rounding").is_some());
        let old: NeatConfig = toml::Value::Table(saved).try_into().unwrap();
        assert_eq!(old.offspring_rounding, OffspringRounding::LargestRemainder);
    }

    #[test]
    fn weight_mutation_parses_names_its_key_and_a_state_saved_before_it_reads_as_independent() {
        let c = parse("preset = \"canonical\"\nweight_mutation = \"stanley\"").unwrap();
        assert_eq!(c.weight_mutation, WeightMutation::Stanley);
        let e = parse("preset = \"canonical\"\nweight_mutation = \"gaussian\"").unwrap_err();
        assert_eq!(e.key, "neat.weight_mutation");
        let mut saved = toml::Table::try_from(NeatConfig::preset(Preset::Canonical)).unwrap();
        assert!(saved.remove("weight_mutation").is_some());
        let old: NeatConfig = toml::Value::Table(saved).try_into().unwrap();
        assert_eq!(old.weight_mutation, WeightMutation::Independent);
    }
}

//! The population and its ask/tell interface.
//!
//! The engine never evaluates anything. It hands out the genomes of the current
//! generation with stable ids ([`Population::pending`]), takes back one fitness per id
//! ([`Population::tell`]), and when every genome has its fitness,
//! [`Population::advance`] speciates, reproduces and opens the next generation. Local
//! threads, a benchmark and remote workers all drive it the same way.
//!
//! All randomness comes from one seeded ChaCha8 generator (portable, serialisable), and
//! the whole state derives `Serialize`: saving after generation k and resuming gives a run
//! bit-identical to an uninterrupted one.

use super::config::{FitnessDirection, NeatConfig, ReproductionScheme};
use super::mutation::symmetric;
use super::reproduction::{self, Extinction};
use super::species::{Species, adapt_threshold, speciate};
use neatwalk_shared::{ConnectionGene, Genome, InnovationRegistry, seed::evaluation_seed};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One genome of the current generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Member {
    /// Unique within the experiment; strictly increasing across generations.
    pub id: u64,
    pub genome: Genome,
    /// Id of the species the genome was placed in.
    pub species: u64,
    /// The fitness told for this genome, once told.
    pub fitness: Option<f64>,
}

/// Why a fitness was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TellError {
    #[error("genome {0} is not in generation {1}")]
    UnknownGenome(u64, u64),
    #[error("genome {0} already has a fitness")]
    AlreadyTold(u64),
    #[error("fitness of genome {0} is not finite ({1})")]
    NotFinite(u64, f64),
}

/// Why the engine cannot go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error("generation {generation} still has {pending} genomes without fitness")]
    Incomplete { generation: u64, pending: usize },
    #[error("every species went extinct in generation {0} and reset_on_extinction is off")]
    Extinct(u64),
    #[error("seed population: {0}")]
    BadSeedPopulation(String),
}

/// Summary of one evaluated generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenerationStats {
    pub generation: u64,
    pub evaluations: usize,
    pub min_fitness: f64,
    pub mean_fitness: f64,
    pub median_fitness: f64,
    pub max_fitness: f64,
    /// Id of the generation's best genome (by the fitness direction).
    pub best_id: u64,
    pub best_hidden_nodes: usize,
    pub best_enabled_connections: usize,
    pub mean_hidden_nodes: f64,
    pub mean_enabled_connections: f64,
    /// `(species id, members)` in species order.
    pub species: Vec<(u64, usize)>,
}

/// The whole state of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Population {
    config: NeatConfig,
    seed: u64,
    generation: u64,
    members: Vec<Member>,
    species: Vec<Species>,
    registry: InnovationRegistry,
    rng: ChaCha8Rng,
    next_genome_id: u64,
    next_species_id: u64,
    /// The best genome of any finished generation, with its fitness.
    best: Option<(Member, f64)>,
    /// The species radius of the next speciation when it adapts (`target_species`);
    /// `None`: the configured one (states saved before adaptive speciation read so).
    #[serde(default)]
    threshold: Option<f64>,
    /// The generation in which `best` last improved, or in which delta coding last ran
    /// (`population_stagnation_generations`; states saved before it existed read 0).
    #[serde(default)]
    best_improved: u64,
}

/// Node ids and innovation numbers of a seed genome must stay below this (2^24: far above
/// anything a run makes, far below where the registry's counters would wrap).
pub const MAX_SEED_ID: u64 = 1 << 24;

impl Population {
    /// A fresh run: `population_size` fully connected genomes (every input but the
    /// config's `unconnected_inputs` to every output, weights uniform in
    /// `±initial_weight_range`), generation 0. The config must have passed
    /// [`NeatConfig::check_inputs`] for `num_inputs`.
    pub fn new(config: NeatConfig, num_inputs: u32, num_outputs: u32, seed: u64) -> Population {
        let registry = InnovationRegistry::new(num_inputs, num_outputs);
        let mut p = Population {
            config,
            seed,
            generation: 0,
            members: Vec::new(),
            species: Vec::new(),
            registry,
            rng: ChaCha8Rng::seed_from_u64(seed),
            next_genome_id: 0,
            next_species_id: 0,
            best: None,
            threshold: None,
            best_improved: 0,
        };
        let genomes = p.fresh_genomes(num_inputs, num_outputs);
        p.open_generation(genomes);
        p
    }

    /// A run seeded from a saved population (the report's "same reference population"
    /// study): the genomes are validated, their innovations absorbed into the registry so
    /// numbering continues, and they form generation 0.
    /// Every genome takes the config's network kind (a feed-forward genome is a valid
    /// recurrent one; a cyclic genome in a feed-forward experiment is refused).
    pub fn from_genomes(config: NeatConfig, mut genomes: Vec<Genome>, seed: u64) -> Result<Population, EngineError> {
        for g in &mut genomes {
            g.network = config.network;
        }
        let first = genomes.first().ok_or_else(|| EngineError::BadSeedPopulation("no genome".into()))?;
        let (ni, no) = (first.num_inputs, first.num_outputs);
        let mut registry = InnovationRegistry::new(ni, no);
        for (i, g) in genomes.iter().enumerate() {
            if (g.num_inputs, g.num_outputs) != (ni, no) {
                return Err(EngineError::BadSeedPopulation(format!("genome {i} has a different input/output layout")));
            }
            g.validate().map_err(|e| EngineError::BadSeedPopulation(format!("genome {i}: {e}")))?;
            // The registry hands out ids above the largest it has seen: an id near u32::MAX
            // would leave it none to give (and wrap).
            let largest =
                g.nodes.iter().map(|n| u64::from(n.id.0)).chain(g.connections.iter().map(|c| c.innovation)).max();
            if largest.is_some_and(|id| id >= MAX_SEED_ID) {
                return Err(EngineError::BadSeedPopulation(format!(
                    "genome {i}: node ids and innovation numbers must be below {MAX_SEED_ID}"
                )));
            }
            registry.absorb(g);
        }
        let mut p = Population {
            config,
            seed,
            generation: 0,
            members: Vec::new(),
            species: Vec::new(),
            registry,
            rng: ChaCha8Rng::seed_from_u64(seed),
            next_genome_id: 0,
            next_species_id: 0,
            best: None,
            threshold: None,
            best_improved: 0,
        };
        p.open_generation(genomes);
        Ok(p)
    }

    fn fresh_genomes(&mut self, num_inputs: u32, num_outputs: u32) -> Vec<Genome> {
        let mut genomes = Vec::with_capacity(self.config.population_size);
        for _ in 0..self.config.population_size {
            let mut g = Genome::empty(num_inputs, num_outputs, self.config.output_activation);
            g.network = self.config.network;
            for o in g.output_ids() {
                for i in (0..num_inputs).filter(|i| !self.config.unconnected_inputs.contains(i)) {
                    let input = neatwalk_shared::NodeId(i);
                    let innovation = self.registry.connection(input, o);
                    let weight = symmetric(&mut self.rng, self.config.initial_weight_range);
                    g.insert_connection(ConnectionGene { innovation, input, output: o, weight, enabled: true });
                }
            }
            genomes.push(g);
        }
        genomes
    }

    fn open_generation(&mut self, genomes: Vec<Genome>) {
        let refs: Vec<&Genome> = genomes.iter().collect();
        let threshold = self.threshold();
        speciate(&refs, &mut self.species, &self.config, threshold, self.generation, &mut self.next_species_id);
        if self.config.target_species > 0 {
            self.threshold = Some(adapt_threshold(threshold, self.species.len(), &self.config));
        }
        let mut species_of = vec![0u64; genomes.len()];
        for s in &self.species {
            for &m in &s.members {
                species_of[m] = s.id;
            }
        }
        self.members = genomes
            .into_iter()
            .zip(species_of)
            .map(|(genome, species)| {
                let id = self.next_genome_id;
                self.next_genome_id += 1;
                Member { id, genome, species, fitness: None }
            })
            .collect();
    }

    /// The species radius the next speciation uses.
    pub fn threshold(&self) -> f64 {
        self.threshold.unwrap_or(self.config.compatibility_threshold)
    }

    /// The current generation number (0 for the first).
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// The config the run uses.
    pub fn config(&self) -> &NeatConfig {
        &self.config
    }

    /// The experiment seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Every member of the current generation, in id order.
    pub fn members(&self) -> &[Member] {
        &self.members
    }

    /// The member with this id (ids are sorted: a binary search).
    pub fn member(&self, genome_id: u64) -> Option<&Member> {
        self.members.binary_search_by_key(&genome_id, |m| m.id).ok().map(|i| &self.members[i])
    }

    /// The species of the current generation.
    pub fn species(&self) -> &[Species] {
        &self.species
    }

    /// The innovation registry.
    pub fn registry(&self) -> &InnovationRegistry {
        &self.registry
    }

    /// Members still waiting for a fitness.
    pub fn pending(&self) -> impl Iterator<Item = &Member> {
        self.members.iter().filter(|m| m.fitness.is_none())
    }

    /// The evaluation seed of a genome of the current generation.
    pub fn evaluation_seed(&self, genome_id: u64) -> u64 {
        evaluation_seed(self.seed, self.generation, genome_id)
    }

    /// The best genome of all finished generations, with its fitness.
    pub fn best(&self) -> Option<(&Member, f64)> {
        self.best.as_ref().map(|(m, f)| (m, *f))
    }

    /// Records the fitness of one genome. NaN, infinities, unknown ids and second answers
    /// are refused and change nothing.
    pub fn tell(&mut self, genome_id: u64, fitness: f64) -> Result<(), TellError> {
        if !fitness.is_finite() {
            return Err(TellError::NotFinite(genome_id, fitness));
        }
        // Ids are strictly increasing in `members`.
        let i = self
            .members
            .binary_search_by_key(&genome_id, |m| m.id)
            .map_err(|_| TellError::UnknownGenome(genome_id, self.generation))?;
        let m = &mut self.members[i];
        if m.fitness.is_some() {
            return Err(TellError::AlreadyTold(genome_id));
        }
        m.fitness = Some(fitness);
        Ok(())
    }

    /// Whether every member has its fitness.
    pub fn is_complete(&self) -> bool {
        self.members.iter().all(|m| m.fitness.is_some())
    }

    /// A fitness as the engine's internal score, larger is better (negated when the
    /// fitness is minimised): what `Species::best_score` holds.
    pub fn score(&self, fitness: f64) -> f64 {
        match self.config.fitness_direction {
            FitnessDirection::Maximize => fitness,
            FitnessDirection::Minimize => -fitness,
        }
    }

    /// Statistics of the current generation (all fitnesses must be told).
    pub fn stats(&self) -> Result<GenerationStats, EngineError> {
        let pending = self.pending().count();
        if pending > 0 {
            return Err(EngineError::Incomplete { generation: self.generation, pending });
        }
        let fits: Vec<f64> = self.members.iter().map(|m| m.fitness.expect("complete")).collect();
        let n = fits.len();
        let [min_fitness, median, max_fitness] = order_statistics(&fits);
        let best = self.best_index();
        let bm = &self.members[best];
        Ok(GenerationStats {
            generation: self.generation,
            evaluations: n,
            min_fitness,
            mean_fitness: fits.iter().sum::<f64>() / n as f64,
            median_fitness: median,
            max_fitness,
            best_id: bm.id,
            best_hidden_nodes: bm.genome.hidden_count(),
            best_enabled_connections: bm.genome.enabled_count(),
            mean_hidden_nodes: self.members.iter().map(|m| m.genome.hidden_count()).sum::<usize>() as f64 / n as f64,
            mean_enabled_connections: self.members.iter().map(|m| m.genome.enabled_count()).sum::<usize>() as f64
                / n as f64,
            species: self.species.iter().map(|s| (s.id, s.members.len())).collect(),
        })
    }

    /// Index of the best member (first on ties).
    fn best_index(&self) -> usize {
        let mut best = 0;
        for (i, m) in self.members.iter().enumerate() {
            if self.score(m.fitness.unwrap_or(f64::NAN)) > self.score(self.members[best].fitness.unwrap_or(f64::NAN)) {
                best = i;
            }
        }
        best
    }

    /// Closes the current generation: speciation-aware reproduction, then the next
    /// generation is opened. Returns the closed generation's statistics.
    pub fn advance(&mut self) -> Result<GenerationStats, EngineError> {
        let stats = self.stats()?;
        let best = self.members[self.best_index()].clone();
        let best_fitness = best.fitness.expect("complete");
        if self.best.as_ref().is_none_or(|(_, f)| self.score(best_fitness) > self.score(*f)) {
            self.best = Some((best, best_fitness));
            self.best_improved = self.generation;
        }
        let stalled = self.config.reproduction == ReproductionScheme::Canonical
            && self.config.population_stagnation_generations > 0
            // Saturating: a stored state whose count lies ahead of its generation is not stalled.
            && self.generation.saturating_sub(self.best_improved)
                >= u64::from(self.config.population_stagnation_generations);
        let scores: Vec<f64> = self.members.iter().map(|m| self.score(m.fitness.expect("complete"))).collect();
        let members = std::mem::take(&mut self.members);
        let genomes: Vec<&Genome> = members.iter().map(|m| &m.genome).collect();
        let next = match self.config.reproduction {
            ReproductionScheme::Reference => Ok(reproduction::reference(
                &genomes,
                &scores,
                &mut self.species,
                &self.config,
                &mut self.registry,
                &mut self.rng,
            )),
            ReproductionScheme::Canonical if stalled => {
                tracing::info!(
                    generation = self.generation,
                    since = self.best_improved,
                    "the population's best has stalled: breeding from the two best species (delta coding)"
                );
                self.best_improved = self.generation;
                Ok(reproduction::delta_coding(
                    &genomes,
                    &scores,
                    &mut self.species,
                    &self.config,
                    &mut self.registry,
                    &mut self.rng,
                    self.generation,
                ))
            }
            ReproductionScheme::Canonical => reproduction::canonical(
                &genomes,
                &scores,
                &mut self.species,
                &self.config,
                &mut self.registry,
                &mut self.rng,
                self.generation,
            ),
        };
        let next = match next {
            Ok(next) => next,
            Err(Extinction) if self.config.reset_on_extinction => {
                tracing::warn!(
                    generation = self.generation,
                    "every species went extinct: restarting from a fresh population"
                );
                self.species.clear();
                let first = &members[0].genome;
                self.fresh_genomes(first.num_inputs, first.num_outputs)
            }
            Err(Extinction) => {
                self.members = members;
                return Err(EngineError::Extinct(self.generation));
            }
        };
        self.generation += 1;
        self.open_generation(next);
        Ok(stats)
    }

    /// Serialises the whole run state (JSON, floats round-trip exactly).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("population serialises")
    }

    /// Restores a run state written by [`Population::to_json`].
    pub fn from_json(text: &str) -> Result<Population, serde_json::Error> {
        serde_json::from_str(text)
    }
}

/// `[min, median, max]` of a non-empty list (the median of an even count: the mean of the
/// two middle values), in the order `f64::total_cmp` sorts them. By selection, not a sort:
/// the same values (equal under `total_cmp` means the same bits) in linear time; the sort
/// was 1 % of an XOR run's instructions.
fn order_statistics(values: &[f64]) -> [f64; 3] {
    let n = values.len();
    assert!(n > 0, "order statistics of an empty list");
    let mut ranked = values.to_vec();
    let (below, &mut middle, _) = ranked.select_nth_unstable_by(n / 2, f64::total_cmp);
    let median = match below.iter().copied().max_by(f64::total_cmp) {
        Some(lower) if n.is_multiple_of(2) => 0.5 * (lower + middle),
        _ => middle,
    };
    let min = values.iter().copied().min_by(f64::total_cmp).expect("non-empty");
    let max = values.iter().copied().max_by(f64::total_cmp).expect("non-empty");
    [min, median, max]
}

#[cfg(test)]
mod tests {
    use super::order_statistics;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn order_statistics_are_those_of_the_sorted_list() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for n in 1..60 {
            // Few distinct values, so that ties and equal middles occur; signed zeros too.
            let values: Vec<f64> =
                (0..n).map(|_| [-0.0, 0.0, 1.5, -2.0, 3.25, 1e300][rng.random_range(0..6)]).collect();
            let mut sorted = values.clone();
            sorted.sort_by(f64::total_cmp);
            let median = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
            let expected = [sorted[0], median, sorted[n - 1]];
            assert_eq!(order_statistics(&values).map(f64::to_bits), expected.map(f64::to_bits), "{values:?}");
        }
    }
}

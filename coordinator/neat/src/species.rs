//! Species and speciation.
//!
//! A species keeps a representative genome from the previous generation. A new genome
//! joins the first species (in creation order) that accepts it, or founds a new one:
//! - `representative` rule (canonical NEAT): within the threshold of the representative;
//! - `all_members` rule (the reference): within the threshold of the representative and of
//!   every member already placed this generation.

use super::config::{NeatConfig, SpeciationRule};
use super::distance::{Coding, GenePack, within};
use neatwalk_shared::Genome;
use serde::{Deserialize, Serialize};

/// One species.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Species {
    /// Stable id, in creation order.
    pub id: u64,
    /// Generation in which the species appeared.
    pub created: u64,
    /// The genome new genomes are compared with (from the previous generation).
    pub representative: Genome,
    /// Indices into the current generation's members.
    pub members: Vec<usize>,
    /// Best score (internal, larger is better) any member ever reached; `None` before
    /// the species' first evaluation (an infinity would not survive JSON).
    pub best_score: Option<f64>,
    /// Generation in which `best_score` last improved.
    pub last_improved: u64,
}

/// The next generation's species radius under adaptive speciation: one relative step
/// towards `target` species (more species than wanted: a wider radius), unchanged at the
/// target or when the target is 0.
pub fn adapt_threshold(threshold: f64, species: usize, config: &NeatConfig) -> f64 {
    let step = 1.0 + config.threshold_step;
    match species.cmp(&config.target_species) {
        _ if config.target_species == 0 => threshold,
        std::cmp::Ordering::Greater => threshold * step,
        std::cmp::Ordering::Less => threshold / step,
        std::cmp::Ordering::Equal => threshold,
    }
}

/// Places every genome of a new generation into `species` with the species radius
/// `threshold`, creating species as needed and dropping the ones left empty.
/// Deterministic: genomes and species in order.
pub fn speciate(
    genomes: &[&Genome],
    species: &mut Vec<Species>,
    config: &NeatConfig,
    threshold: f64,
    generation: u64,
    next_species_id: &mut u64,
) {
    for s in species.iter_mut() {
        s.members.clear();
    }
    // The representatives in species order (a species founded in this generation is
    // represented by its founder); under the all-members rule also every genome placed
    // so far (`placed[g]` is genome `g`'s index there).
    let coding = Coding::fit(species.iter().map(|s| &s.representative).chain(genomes.iter().copied()));
    let mut representatives = GenePack::new(species.iter().map(|s| &s.representative), genomes.len() / 8, coding);
    let all_members = config.speciation == SpeciationRule::AllMembers;
    let mut placed = GenePack::new(std::iter::empty(), if all_members { genomes.len() } else { 0 }, coding);
    let mut probe = GenePack::new(std::iter::empty(), 1, coding);
    for (index, genome) in genomes.iter().enumerate() {
        probe.clear();
        probe.push(genome);
        let me = probe.get(0);
        let found = representatives.first_within(me, config, threshold, |k| {
            !all_members || species[k].members.iter().all(|&m| within(me, placed.get(m), config, threshold))
        });
        if all_members {
            placed.push(genome);
        }
        match found {
            Some(si) => species[si].members.push(index),
            None => {
                species.push(Species {
                    id: *next_species_id,
                    created: generation,
                    representative: (*genome).clone(),
                    members: vec![index],
                    best_score: None,
                    last_improved: generation,
                });
                representatives.push(genome);
                *next_species_id += 1;
            }
        }
    }
    species.retain(|s| !s.members.is_empty());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use neatwalk_shared::{Activation, ConnectionGene, NodeId};

    fn genome(weight: f64) -> Genome {
        let mut g = Genome::empty(1, 1, Activation::Sigmoid);
        g.insert_connection(ConnectionGene {
            innovation: 0,
            input: NodeId(0),
            output: NodeId(1),
            weight,
            enabled: true,
        });
        g
    }

    #[test]
    fn all_members_rule_is_stricter_than_representative() {
        // Weights 0, 0.5, 1.0 with c3 = 1 and threshold 0.6: the representative (0) accepts
        // 0.5 but not 1.0; 1.0 is within 0.6 of 0.5, yet founds its own species.
        let mut config = NeatConfig::preset(Preset::Reference);
        config.weight_coefficient = 1.0;
        config.compatibility_threshold = 0.6;
        let gs = [genome(0.0), genome(0.5), genome(1.0)];
        let refs: Vec<&Genome> = gs.iter().collect();
        let mut species = Vec::new();
        let mut next = 0;
        speciate(&refs, &mut species, &config, config.compatibility_threshold, 0, &mut next);
        assert_eq!(species.len(), 2);
        assert_eq!(species[0].members, vec![0, 1]);
        // Representative rule with threshold 0.6: 0.5 joins species 0 and so would 1.0
        // if the representative were 0.5; with representative 0 it founds a new one.
        config.speciation = SpeciationRule::Representative;
        config.compatibility_threshold = 1.0;
        let mut species = Vec::new();
        speciate(&refs, &mut species, &config, config.compatibility_threshold, 0, &mut next);
        assert_eq!(species.len(), 1);
        assert_eq!(species[0].members, vec![0, 1, 2]);
    }

    #[test]
    fn empty_species_are_dropped_and_ids_are_kept() {
        let config = NeatConfig::preset(Preset::Canonical);
        let gs = [genome(0.0)];
        let refs: Vec<&Genome> = gs.iter().collect();
        let mut next = 0;
        let mut species = Vec::new();
        speciate(&refs, &mut species, &config, config.compatibility_threshold, 0, &mut next);
        let far = [genome(100.0)];
        let refs: Vec<&Genome> = far.iter().collect();
        speciate(&refs, &mut species, &config, config.compatibility_threshold, 1, &mut next);
        assert_eq!(species.len(), 1);
        assert_eq!(species[0].id, 1);
        assert_eq!(species[0].created, 1);
    }
}

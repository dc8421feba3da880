//! Stagnation: species that stop improving stop reproducing (canonical NEAT).

use super::config::NeatConfig;
use super::species::Species;

/// Records each species' best score of this generation (`scores` indexed by member).
pub fn update(species: &mut [Species], scores: &[f64], generation: u64) {
    for s in species.iter_mut() {
        let best = s.members.iter().map(|&m| scores[m]).fold(f64::NEG_INFINITY, f64::max);
        if s.best_score.is_none_or(|b| best > b) {
            s.best_score = Some(best);
            s.last_improved = generation;
        }
    }
}

/// Which species may still reproduce: the non-stagnant ones, plus the
/// `species_elitism` species with the best current scores whatever their age.
pub fn survivors(species: &[Species], scores: &[f64], generation: u64, config: &NeatConfig) -> Vec<bool> {
    let current_best: Vec<f64> =
        species.iter().map(|s| s.members.iter().map(|&m| scores[m]).fold(f64::NEG_INFINITY, f64::max)).collect();
    let mut order: Vec<usize> = (0..species.len()).collect();
    // Best current score first; ties broken by the older species. A total order, so the
    // first `species_elitism` after a selection are the same set a full sort puts first.
    let by_score = |a: &usize, b: &usize| current_best[*b].total_cmp(&current_best[*a]).then(a.cmp(b));
    let elite = config.species_elitism.min(order.len());
    if elite > 0 && elite < order.len() {
        order.select_nth_unstable_by(elite - 1, by_score);
    }
    let mut keep: Vec<bool> =
        species.iter().map(|s| generation - s.last_improved < u64::from(config.stagnation_generations)).collect();
    for &i in &order[..elite] {
        keep[i] = true;
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use neatwalk_shared::{Activation, Genome};

    fn species(id: u64, members: Vec<usize>) -> Species {
        Species {
            id,
            created: 0,
            representative: Genome::empty(1, 1, Activation::Sigmoid),
            members,
            best_score: None,
            last_improved: 0,
        }
    }

    #[test]
    fn stagnant_species_stop_unless_protected() {
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.stagnation_generations = 3;
        config.species_elitism = 1;
        let mut s = vec![species(0, vec![0]), species(1, vec![1]), species(2, vec![2])];
        let scores = [5.0, 1.0, 3.0];
        update(&mut s, &scores, 0);
        // No improvement for 3 generations.
        for g in 1..=3 {
            update(&mut s, &scores, g);
        }
        let keep = survivors(&s, &scores, 3, &config);
        assert_eq!(keep, vec![true, false, false], "only the best species is protected");
        // Species 1 improves: it is no longer stagnant.
        update(&mut s, &[5.0, 9.0, 3.0], 4);
        let keep = survivors(&s, &[5.0, 9.0, 3.0], 4, &config);
        assert_eq!(keep, vec![false, true, false]);
    }

    #[test]
    fn the_protected_species_are_the_best_under_a_full_sort() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.stagnation_generations = 1;
        for n in 1..25 {
            // One member a species, few distinct scores: ties between species are common.
            let s: Vec<Species> = (0..n).map(|k| species(k as u64, vec![k])).collect();
            let scores: Vec<f64> = (0..n).map(|_| f64::from(rng.random_range(0..4u8))).collect();
            for elitism in 0..=n + 1 {
                config.species_elitism = elitism;
                let mut order: Vec<usize> = (0..n).collect();
                order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
                let mut expected = vec![false; n];
                for &i in order.iter().take(elitism) {
                    expected[i] = true;
                }
                // Every species is stagnant at generation 5: only the protected ones stay.
                assert_eq!(survivors(&s, &scores, 5, &config), expected, "{scores:?}, elitism {elitism}");
            }
        }
    }
}

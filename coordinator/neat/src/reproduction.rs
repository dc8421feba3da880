//! Producing the next generation from an evaluated one.
//!
//! Both schemes read `scores` (one per member, larger is better: a minimised fitness is
//! negated before it gets here) and the species of the evaluated generation, and return
//! the genomes of the next generation in a deterministic order. Ties are always broken by
//! member order, never by hash-map order or address.

use super::config::{NeatConfig, OffspringRounding};
use super::crossover::crossover;
use super::mutation::Mutator;
use super::species::Species;
use super::stagnation;
use neatwalk_shared::{Genome, InnovationRegistry};
use rand::Rng;

/// Every species of the evaluated generation went extinct (canonical stagnation removed
/// them all); the caller decides whether to restart from a fresh population.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Extinction;

/// Members of a species, best first (ties: earlier member first).
fn ranked(s: &Species, scores: &[f64]) -> Vec<usize> {
    let mut m = s.members.clone();
    m.sort_unstable_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    m
}

/// Mean score of a species' members.
fn mean_score(s: &Species, scores: &[f64]) -> f64 {
    s.members.iter().map(|&m| scores[m]).sum::<f64>() / s.members.len() as f64
}

/// The reference's population management (SEED-SPEC §5).
///
/// 1. each species keeps its best `max_offspring + 1` members;
/// 2. while the survivors outnumber `max_population`, the species whose best is worst
///    is dropped (never the last one);
/// 3. each species gets an offspring quota linear in its mean score, from
///    `min_offspring` (worst) to `max_offspring` (best; every species when all tie);
/// 4. the dominant crosses with each of the others in turn (with itself in a species of
///    one), each child is mutated, and the survivors are carried over unchanged.
///
/// Returns the next generation: survivors first (by species), then the children.
pub fn reference(
    genomes: &[&Genome],
    scores: &[f64],
    species: &mut Vec<Species>,
    config: &NeatConfig,
    registry: &mut InnovationRegistry,
    rng: &mut impl Rng,
) -> Vec<Genome> {
    let means: Vec<f64> = species.iter().map(|s| mean_score(s, scores)).collect();
    let mut kept: Vec<(usize, Vec<usize>)> = species
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mut r = ranked(s, scores);
            r.truncate(config.max_offspring + 1);
            (i, r)
        })
        .collect();
    let total = |k: &[(usize, Vec<usize>)]| k.iter().map(|(_, m)| m.len()).sum::<usize>();
    while total(&kept) > config.max_population && kept.len() > 1 {
        // Worst best score; ties drop the younger species (later in order).
        let worst = (0..kept.len())
            .min_by(|&a, &b| scores[kept[a].1[0]].total_cmp(&scores[kept[b].1[0]]).then(b.cmp(&a)))
            .expect("non-empty");
        kept.remove(worst);
    }
    let (lo, hi) = kept
        .iter()
        .map(|(i, _)| means[*i])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), m| (lo.min(m), hi.max(m)));
    let mut next: Vec<Genome> = Vec::new();
    let mut children: Vec<Genome> = Vec::new();
    let mut mutator = Mutator { config, registry, rng };
    for (si, members) in &kept {
        let quota = if hi > lo {
            let t = (means[*si] - lo) / (hi - lo);
            (config.min_offspring as f64 + t * (config.max_offspring - config.min_offspring) as f64).round() as usize
        } else {
            config.max_offspring
        };
        let dominant = genomes[members[0]];
        for q in 0..quota {
            let partner = if members.len() > 1 { genomes[members[1 + q % (members.len() - 1)]] } else { dominant };
            let mut child = crossover(dominant, partner, config, mutator.rng);
            mutator.mutate(&mut child);
            children.push(child);
        }
        next.extend(members.iter().map(|&m| genomes[m].clone()));
    }
    // The next speciation compares with each kept species' dominant.
    let kept_species: Vec<Species> = kept
        .iter()
        .map(|(si, members)| {
            let mut s = species[*si].clone();
            s.representative = genomes[members[0]].clone();
            s
        })
        .collect();
    *species = kept_species;
    next.extend(children);
    next
}

/// Each species' exact share of `total` (an equal split when every share is zero).
fn exact_shares(shares: &[f64], total: usize) -> Vec<f64> {
    let sum: f64 = shares.iter().sum();
    if sum > 0.0 && sum.is_finite() {
        shares.iter().map(|s| s / sum * total as f64).collect()
    } else {
        vec![total as f64 / shares.len() as f64; shares.len()]
    }
}

/// Splits `total` offspring among species in proportion to `shares` by `rounding`. The
/// result sums to `total` exactly.
pub fn apportion_by(rounding: OffspringRounding, shares: &[f64], total: usize) -> Vec<usize> {
    match rounding {
        OffspringRounding::LargestRemainder => apportion(shares, total),
        OffspringRounding::Carried => apportion_carried(shares, total),
    }
}

/// Stanley's rounding: in species order, each share floored and its fraction carried
/// into the next species' (a whole carried child goes to the species where the carry
/// reaches one); what rounding leaves over goes to the species with the largest share
/// (ties: the older). Shares under one then give a child to every so many species, where
/// the largest remainder gives them to the few whose fractions are largest.
pub fn apportion_carried(shares: &[f64], total: usize) -> Vec<usize> {
    if shares.is_empty() {
        return Vec::new();
    }
    let exact = exact_shares(shares, total);
    let mut carry = 0.0;
    let mut counts: Vec<usize> = exact
        .iter()
        .map(|&e| {
            let whole = e.floor();
            carry += e - whole;
            let carried = carry.floor();
            carry -= carried;
            (whole + carried) as usize
        })
        .collect();
    let largest = (0..exact.len()).reduce(|best, i| if exact[i] > exact[best] { i } else { best }).expect("non-empty");
    // Floors and whole carries never add up past `total`; the fraction still carried at
    // the end (and any rounding error of the sum) is what is short.
    let given: usize = counts.iter().sum();
    debug_assert!(given <= total, "{given} children of {total}");
    counts[largest] += total.saturating_sub(given);
    counts
}

/// Splits `total` offspring among species in proportion to `shares` (largest remainder;
/// equal split when every share is zero). The result sums to `total` exactly.
pub fn apportion(shares: &[f64], total: usize) -> Vec<usize> {
    if shares.is_empty() {
        return Vec::new();
    }
    let exact = exact_shares(shares, total);
    let mut counts: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut left = total - counts.iter().sum::<usize>().min(total);
    // Remainders computed once: the sort compares each many times, and `floor` is a call.
    let remainders: Vec<f64> = exact.iter().map(|e| e - e.floor()).collect();
    let mut order: Vec<usize> = (0..shares.len()).collect();
    order.sort_unstable_by(|&a, &b| remainders[b].total_cmp(&remainders[a]).then(a.cmp(&b)));
    for &i in order.iter().cycle() {
        if left == 0 {
            break;
        }
        counts[i] += 1;
        left -= 1;
    }
    counts
}

/// Canonical NEAT reproduction (SEED-SPEC §6).
///
/// Stagnant species are removed (the best `species_elitism` are protected); scores are
/// shifted so the worst is 0 (so zero and negative fitness work) and, with
/// `fitness_sharing`, divided by species size; offspring are apportioned by the summed
/// shares; champions of large species are copied unchanged, and so is the population's
/// champion with `keep_champion` (whatever its species' size); parents come from the best
/// `survival_threshold` of each species; `mutation_only_prob` of the children are
/// mutated clones, the rest crossovers (with `interspecies_mating_prob` taking the second
/// parent from another species), then mutated.
#[allow(clippy::too_many_arguments)]
pub fn canonical(
    genomes: &[&Genome],
    scores: &[f64],
    species: &mut Vec<Species>,
    config: &NeatConfig,
    registry: &mut InnovationRegistry,
    rng: &mut impl Rng,
    generation: u64,
) -> Result<Vec<Genome>, Extinction> {
    stagnation::update(species, scores, generation);
    let keep = stagnation::survivors(species, scores, generation, config);
    // Checked before the species are moved out, so an extinction leaves them in place.
    if !keep.contains(&true) {
        return Err(Extinction);
    }
    let mut alive: Vec<Species> =
        std::mem::take(species).into_iter().zip(&keep).filter(|(_, k)| **k).map(|(s, _)| s).collect();
    let floor = alive.iter().flat_map(|s| s.members.iter().map(|&m| scores[m])).fold(f64::INFINITY, f64::min);
    let shares: Vec<f64> = alive
        .iter()
        .map(|s| {
            let sum: f64 = s.members.iter().map(|&m| scores[m] - floor).sum();
            if config.fitness_sharing { sum / s.members.len() as f64 } else { sum }
        })
        .collect();
    let quotas = apportion_by(config.offspring_rounding, &shares, config.population_size);
    // Members best first; a species' parents are the best `survival_threshold` of them.
    let rankings: Vec<Vec<usize>> = alive.iter().map(|s| ranked(s, scores)).collect();
    let pools: Vec<&[usize]> = rankings
        .iter()
        .map(|r| &r[..((r.len() as f64 * config.survival_threshold).ceil() as usize).clamp(1, r.len())])
        .collect();
    let mut next = Vec::with_capacity(config.population_size);
    let mut mutator = Mutator { config, registry, rng };
    // The population's champion (the first best): copied as its species' first elite.
    let champion = (0..scores.len()).reduce(|best, m| if scores[m] > scores[best] { m } else { best });
    let mut champion_kept = false;
    for (si, s) in alive.iter().enumerate() {
        let quota = quotas[si];
        if quota == 0 {
            continue;
        }
        let pool = pools[si];
        let mut elites = if s.members.len() >= config.elitism_min_species_size { config.elitism.min(quota) } else { 0 };
        if config.keep_champion && champion.is_some_and(|c| s.members.contains(&c)) {
            elites = elites.max(1);
            champion_kept = true;
        }
        next.extend(rankings[si].iter().take(elites).map(|&m| genomes[m].clone()));
        for _ in elites..quota {
            let a = pool[mutator.rng.random_range(0..pool.len())];
            let mut child = if pool.len() == 1 && alive.len() == 1 || mutator.rng.random_bool(config.mutation_only_prob)
            {
                genomes[a].clone()
            } else {
                let b = if alive.len() > 1 && mutator.rng.random_bool(config.interspecies_mating_prob) {
                    let mut other = mutator.rng.random_range(0..alive.len() - 1);
                    if other >= si {
                        other += 1;
                    }
                    pools[other][mutator.rng.random_range(0..pools[other].len())]
                } else {
                    pool[mutator.rng.random_range(0..pool.len())]
                };
                // The fitter parent dominates; on a tie the smaller genome does.
                let a_first = scores[a] > scores[b]
                    || (scores[a] == scores[b] && genomes[a].connections.len() <= genomes[b].connections.len());
                let (dom, rec) = if a_first { (a, b) } else { (b, a) };
                let child = crossover(genomes[dom], genomes[rec], config, mutator.rng);
                // Stanley's "mate only": no draw when off, so runs before it stay bit for bit.
                if config.mate_only_prob > 0.0 && mutator.rng.random_bool(config.mate_only_prob) {
                    next.push(child);
                    continue;
                }
                child
            };
            mutator.mutate(&mut child);
            next.push(child);
        }
    }
    // Its species got no offspring (or went): the champion takes the last child's place.
    if config.keep_champion
        && !champion_kept
        && let Some(c) = champion
    {
        next.pop();
        next.push(genomes[c].clone());
    }
    // Representatives for the next speciation: a random member of this generation.
    for s in alive.iter_mut() {
        let m = s.members[mutator.rng.random_range(0..s.members.len())];
        s.representative = genomes[m].clone();
    }
    *species = alive;
    Ok(next)
}

/// Stanley's delta coding, for a population whose best has stalled
/// (`population_stagnation_generations`): the two species with the best champions (ties:
/// the older) get the whole next generation, `population_size - population_size / 2` and
/// `population_size / 2` children (a lone species gets all), every child a copy of its
/// species' champion: the first unchanged, the others with every weight mutated or, one
/// in five when `add_connection_prob > 0`, a new connection instead (the biases mutated
/// with `bias_mutate_prob`, as in [`Mutator`]'s canonical step). The two species' stagnation
/// clocks restart; every other species ends.
pub fn delta_coding(
    genomes: &[&Genome],
    scores: &[f64],
    species: &mut Vec<Species>,
    config: &NeatConfig,
    registry: &mut InnovationRegistry,
    rng: &mut impl Rng,
    generation: u64,
) -> Vec<Genome> {
    stagnation::update(species, scores, generation);
    let champions: Vec<usize> = species.iter().map(|s| ranked(s, scores)[0]).collect();
    let mut order: Vec<usize> = (0..species.len()).collect();
    order.sort_unstable_by(|&a, &b| scores[champions[b]].total_cmp(&scores[champions[a]]).then(a.cmp(&b)));
    order.truncate(2);
    let half = config.population_size / 2;
    let quotas = if order.len() == 2 { [config.population_size - half, half] } else { [config.population_size, 0] };
    let mut next = Vec::with_capacity(config.population_size);
    let mut mutator = Mutator { config, registry, rng };
    for (&si, &quota) in order.iter().zip(&quotas) {
        let champion = genomes[champions[si]];
        for k in 0..quota {
            let mut child = champion.clone();
            if k > 0 {
                if config.add_connection_prob > 0.0 && mutator.rng.random_bool(0.2) {
                    mutator.add_connection(&mut child);
                } else {
                    mutator.mutate_all_weights(&mut child);
                    if mutator.rng.random_bool(config.bias_mutate_prob) {
                        mutator.mutate_biases(&mut child);
                    }
                }
            }
            next.push(child);
        }
    }
    let mut old: Vec<Option<Species>> = std::mem::take(species).into_iter().map(Some).collect();
    let mut kept: Vec<Species> = Vec::with_capacity(order.len());
    for &si in &order {
        let mut s = old[si].take().expect("each species once");
        s.last_improved = generation;
        let m = s.members[mutator.rng.random_range(0..s.members.len())];
        s.representative = genomes[m].clone();
        kept.push(s);
    }
    *species = kept;
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apportion_sums_exactly() {
        assert_eq!(apportion(&[1.0, 1.0, 1.0], 10).iter().sum::<usize>(), 10);
        assert_eq!(apportion(&[1.0, 1.0, 1.0], 10), vec![4, 3, 3]);
        assert_eq!(apportion(&[0.0, 0.0], 5), vec![3, 2], "all zero: equal split");
        assert_eq!(apportion(&[3.0, 1.0], 8), vec![6, 2]);
        assert_eq!(apportion(&[1.0], 7), vec![7]);
        assert!(apportion(&[], 7).is_empty());
    }

    #[test]
    fn carried_rounding_spreads_small_shares_along_the_species() {
        // Ten species of share 0.3: the largest remainder gives the three children to the
        // first three (ties: the older); the carry gives one to every third or fourth.
        let small = [1.0; 10];
        assert_eq!(apportion(&small, 3), vec![1, 1, 1, 0, 0, 0, 0, 0, 0, 0]);
        let carried = apportion_carried(&small, 3);
        assert_eq!(carried.iter().sum::<usize>(), 3);
        let with_child: Vec<usize> = (0..10).filter(|&i| carried[i] == 1).collect();
        assert!(with_child.windows(2).all(|w| w[1] - w[0] >= 3), "{carried:?}");
        // Whole shares are kept whole.
        assert_eq!(apportion_carried(&[3.0, 1.0], 8), vec![6, 2]);
        // Thirds: the last third's carry reaches one, or falls short of it by a rounding
        // and the child goes to the largest share; either way ten children, 3 or 4 each.
        let thirds = apportion_carried(&[1.0, 1.0, 1.0], 10);
        assert_eq!(thirds.iter().sum::<usize>(), 10);
        assert!(thirds.iter().all(|&n| n == 3 || n == 4), "{thirds:?}");
        assert_eq!(apportion_carried(&[1.0, 2.0, 1.0], 10).iter().sum::<usize>(), 10);
        assert_eq!(apportion_carried(&[0.0, 0.0], 5).iter().sum::<usize>(), 5);
        assert_eq!(apportion_carried(&[1.0], 7), vec![7]);
        assert!(apportion_carried(&[], 7).is_empty());
    }
}

//! The NEAT engine through its public API: invariants (property tests), corner cases of
//! reproduction, determinism and exact resume, and a short XOR run that solves.

use neatwalk_coordinator::local::{evaluate_episodes, evaluate_generation};
use neatwalk_eval::xor::Xor;
use neatwalk_neat::config::{FitnessDirection, OffspringRounding, ReproductionScheme};
use neatwalk_neat::distance::distance;
use neatwalk_neat::{EngineError, NeatConfig, Population, Preset, TellError};
use neatwalk_shared::{Activation, Genome, Network, NetworkKind, seed::splitmix64};
use proptest::prelude::*;
use std::collections::BTreeMap;

/// Tells every pending genome a made-up fitness from `f(id)`.
fn tell_all(p: &mut Population, f: impl Fn(u64, &Genome) -> f64) {
    let answers: Vec<(u64, f64)> = p.pending().map(|m| (m.id, f(m.id, &m.genome))).collect();
    for (id, fit) in answers {
        p.tell(id, fit).unwrap();
    }
}

fn noisy(seed: u64) -> impl Fn(u64, &Genome) -> f64 {
    move |id, g| (splitmix64(seed ^ id) % 1000) as f64 / 10.0 + g.hidden_count() as f64
}

/// A config that grows structure quickly so the invariants get exercised.
fn busy_config(preset: Preset) -> NeatConfig {
    let mut c = NeatConfig::preset(preset);
    c.population_size = 30;
    c.max_population = 30;
    c.add_node_prob = 0.3;
    c.add_connection_prob = 0.4;
    c.toggle_prob = 0.2;
    c.delete_connection_prob = 0.1;
    c
}

/// Genomes of both kinds (feed-forward first) and of growing sizes: every `step`-th member
/// of six generations of a busy 3-input, 2-output run.
fn bred_genomes(preset: Preset, seed: u64, step: usize) -> Vec<Genome> {
    let mut genomes = Vec::new();
    for network in [NetworkKind::FeedForward, NetworkKind::Recurrent] {
        let mut config = busy_config(preset);
        config.network = network;
        let mut p = Population::new(config, 3, 2, seed);
        for _ in 0..6 {
            tell_all(&mut p, noisy(seed));
            p.advance().unwrap();
            genomes.extend(p.members().iter().step_by(step).map(|m| m.genome.clone()));
        }
    }
    genomes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]

    #[test]
    fn offspring_are_valid_and_innovations_agree(seed in any::<u64>(), reference in any::<bool>(), gens in 3u64..12) {
        let preset = if reference { Preset::Reference } else { Preset::Canonical };
        let mut p = Population::new(busy_config(preset), 4, 2, seed);
        for _ in 0..gens {
            tell_all(&mut p, noisy(seed));
            p.advance().unwrap();
            let mut by_pair: BTreeMap<(u32, u32), u64> = BTreeMap::new();
            let mut by_innovation: BTreeMap<u64, (u32, u32)> = BTreeMap::new();
            for m in p.members() {
                // Acyclic, no dangling reference, no duplicate gene.
                prop_assert_eq!(m.genome.validate(), Ok(()));
                for c in &m.genome.connections {
                    let pair = (c.input.0, c.output.0);
                    prop_assert_eq!(*by_pair.entry(pair).or_insert(c.innovation), c.innovation);
                    prop_assert_eq!(*by_innovation.entry(c.innovation).or_insert(pair), pair);
                }
            }
        }
    }

    #[test]
    fn the_champion_is_never_lost(seed in any::<u64>(), reference in any::<bool>()) {
        // A fitness that is a function of the genome alone: the best can only stay or rise.
        let preset = if reference { Preset::Reference } else { Preset::Canonical };
        let fitness = |g: &Genome| g.connections.iter().map(|c| c.weight.abs().min(3.0)).sum::<f64>() - g.hidden_count() as f64;
        let mut config = busy_config(preset);
        // Half the cases also breed a stalled population from its two best champions.
        config.population_stagnation_generations = if seed % 2 == 0 { 2 } else { 0 };
        // A third of the canonical ones round the species' shares as Stanley's code does,
        // most with species of one or two (threshold 0.5), where the rounding decides who
        // breeds.
        if !reference && seed % 3 == 0 {
            config.offspring_rounding = OffspringRounding::Carried;
            config.compatibility_threshold = 0.5;
        }
        let size = config.population_size;
        let mut p = Population::new(config, 3, 2, seed);
        let mut best = f64::NEG_INFINITY;
        for _ in 0..12 {
            tell_all(&mut p, |_, g| fitness(g));
            let s = p.advance().unwrap();
            prop_assert!(s.max_fitness >= best, "{} then {}", best, s.max_fitness);
            best = s.max_fitness;
            if !reference {
                prop_assert_eq!(p.members().len(), size);
            }
        }
    }

    #[test]
    fn distance_is_symmetric_and_zero_on_self(seed in any::<u64>()) {
        let config = busy_config(Preset::Canonical);
        let mut p = Population::new(config.clone(), 3, 2, seed);
        for _ in 0..5 {
            tell_all(&mut p, noisy(seed));
            p.advance().unwrap();
        }
        let ms = p.members();
        for a in ms.iter().take(10) {
            prop_assert_eq!(distance(&a.genome, &a.genome, &config), 0.0);
            for b in ms.iter().take(10) {
                let (d1, d2) = (distance(&a.genome, &b.genome, &config), distance(&b.genome, &a.genome, &config));
                prop_assert!(d1 >= 0.0 && d1 == d2);
            }
        }
    }

    #[test]
    fn population_size_stays_within_bounds(seed in any::<u64>(), reference in any::<bool>()) {
        let preset = if reference { Preset::Reference } else { Preset::Canonical };
        let config = busy_config(preset);
        let mut p = Population::new(config.clone(), 3, 1, seed);
        for _ in 0..8 {
            tell_all(&mut p, noisy(seed));
            let species_before = p.species().len();
            p.advance().unwrap();
            let n = p.members().len();
            match config.reproduction {
                ReproductionScheme::Canonical => prop_assert_eq!(n, config.population_size),
                ReproductionScheme::Reference => {
                    let parents = config.max_population.max(config.max_offspring + 1);
                    prop_assert!(n >= 1 && n <= parents + species_before * config.max_offspring, "{n}");
                }
            }
        }
    }

    #[test]
    fn recurrent_offspring_are_valid_hold_cycles_and_cross_the_wire_unchanged(seed in any::<u64>(), reference in any::<bool>()) {
        let preset = if reference { Preset::Reference } else { Preset::Canonical };
        let mut config = busy_config(preset);
        config.network = NetworkKind::Recurrent;
        let mut p = Population::new(config, 3, 2, seed);
        let names: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let outputs: Vec<String> = ["x", "y"].map(String::from).to_vec();
        let mut cyclic = 0;
        let mut fed_back = 0;
        for _ in 0..10 {
            tell_all(&mut p, noisy(seed));
            p.advance().unwrap();
            for m in p.members() {
                // Crossover and every mutation keep a recurrent genome valid and recurrent.
                prop_assert_eq!(m.genome.network, NetworkKind::Recurrent);
                prop_assert_eq!(m.genome.validate(), Ok(()));
                if (Genome { network: NetworkKind::FeedForward, ..m.genome.clone() }).validate().is_err() {
                    cyclic += 1;
                }
                // Ids 3 and 4 are the outputs: recurrent genomes may feed them back.
                if m.genome.connections.iter().any(|c| (3..5).contains(&c.input.0)) {
                    fed_back += 1;
                }
                let json: Genome = serde_json::from_str(&serde_json::to_string(&m.genome).unwrap()).unwrap();
                prop_assert_eq!(&json, &m.genome);
                let wire = neatwalk_proto::genome_from_proto(&neatwalk_proto::genome_to_proto(&m.genome)).unwrap();
                prop_assert_eq!(&wire, &m.genome);
                // Every one can be drawn (results folders draw the best), each node once.
                let svg = neatwalk_render::plot::network(&m.genome, &names, &outputs);
                prop_assert_eq!(svg.matches("class=\"node\"").count(), m.genome.nodes.len());
                let mut net = Network::compile(&m.genome).unwrap();
                let mut out = [0.0; 2];
                for step in 0..5 {
                    net.activate(&[1.0, -0.5, step as f64], &mut out);
                    prop_assert!(out.iter().all(|v| v.is_finite()));
                }
            }
        }
        prop_assert!(cyclic > 0, "structural mutation made no cycle or self loop in 10 generations");
        prop_assert!(fed_back > 0, "no gene leaves an output in 10 generations");
    }

    #[test]
    fn a_network_recompiled_over_others_is_the_freshly_compiled_one(seed in any::<u64>(), reference in any::<bool>()) {
        // Genomes of both kinds and of growing sizes, compiled one after another into
        // one network's buffers (what workers and local runs do), in an order that
        // shrinks and grows the buffers and switches the kind.
        let preset = if reference { Preset::Reference } else { Preset::Canonical };
        let mut genomes = bred_genomes(preset, seed, 7);
        genomes.sort_by_key(|g| splitmix64(seed ^ g.connections.len() as u64 ^ g.nodes.len() as u64));
        // `trusted` compiles the same genomes without their check, as the local runs do.
        let (mut reused, mut trusted) = (Network::default(), Network::default());
        for g in &genomes {
            reused.recompile(g).unwrap();
            trusted.recompile_trusted(g);
            for net in [&mut reused, &mut trusted] {
                let mut fresh = Network::compile(g).unwrap();
                prop_assert_eq!(net.kind(), fresh.kind());
                prop_assert_eq!(net.nodes(), fresh.nodes());
                prop_assert_eq!(net.sources(), fresh.sources());
                prop_assert_eq!(net.weights(), fresh.weights());
                prop_assert_eq!(net.output_slots(), fresh.output_slots());
                let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
                for step in 0..4 {
                    let inputs = [1.0, -0.5, step as f64];
                    net.activate(&inputs, &mut a);
                    fresh.activate(&inputs, &mut b);
                    prop_assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
                }
            }
            // A broken genome is refused as `compile` refuses it, and the buffers still
            // take the next genome.
            let mut broken = g.clone();
            if let Some(c) = broken.connections.first_mut() {
                c.weight = f64::NAN;
                prop_assert_eq!(reused.recompile(&broken).unwrap_err(), Network::compile(&broken).unwrap_err());
                prop_assert_eq!(reused.num_outputs(), 0);
            }
        }
    }

    #[test]
    fn static_cases_at_once_are_the_cases_in_turn(seed in any::<u64>(), reference in any::<bool>()) {
        // What XOR's evaluation asks of every genome, on engine genomes of both kinds,
        // reusing one network's buffers (the case values shrink and grow too).
        let preset = if reference { Preset::Reference } else { Preset::Canonical };
        let cases: [[f64; 4]; 3] = [[0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 1.0], [1.0, -0.5, 3.0, 1e3]];
        let mut together = Network::default();
        for g in bred_genomes(preset, seed, 5) {
            together.recompile(&g).unwrap();
            let mut outputs = [[f64::NAN; 4]; 2];
            together.activate_static_cases(&cases, &mut outputs);
            let mut in_turn = Network::compile(&g).unwrap();
            for c in 0..4 {
                let mut out = [0.0; 2];
                in_turn.activate_static(&[cases[0][c], cases[1][c], cases[2][c]], &mut out);
                prop_assert_eq!([outputs[0][c].to_bits(), outputs[1][c].to_bits()], out.map(f64::to_bits));
            }
        }
    }

    #[test]
    fn serialisation_is_identity(seed in any::<u64>(), reference in any::<bool>()) {
        let preset = if reference { Preset::Reference } else { Preset::Canonical };
        let mut p = Population::new(busy_config(preset), 3, 2, seed);
        for _ in 0..3 {
            tell_all(&mut p, noisy(seed));
            p.advance().unwrap();
        }
        tell_all(&mut p, |id, _| id as f64 * 0.1 + 1.0 / 3.0);
        let back = Population::from_json(&p.to_json()).unwrap();
        prop_assert_eq!(&back, &p);
        for m in p.members() {
            let g: Genome = serde_json::from_str(&serde_json::to_string(&m.genome).unwrap()).unwrap();
            prop_assert_eq!(&g, &m.genome);
        }
    }
}

#[test]
fn same_seed_same_run_and_resume_is_exact() {
    for preset in [Preset::Reference, Preset::Canonical] {
        let config = NeatConfig::preset(preset);
        let run = |p: &mut Population, gens: u64| {
            for _ in 0..gens {
                evaluate_generation(p, &Xor { output_activation: config.output_activation }, 2);
                p.advance().unwrap();
            }
        };
        let mut a = Population::new(config.clone(), 3, 1, 42);
        let mut b = Population::new(config.clone(), 3, 1, 42);
        run(&mut a, 12);
        run(&mut b, 5);
        let saved = b.to_json();
        drop(b);
        let mut resumed = Population::from_json(&saved).unwrap();
        run(&mut resumed, 7);
        assert_eq!(a.to_json(), resumed.to_json(), "{preset:?}: resumed run differs");
        let mut c = Population::new(config.clone(), 3, 1, 43);
        run(&mut c, 12);
        assert_ne!(a.to_json(), c.to_json(), "another seed gives another run");
    }
}

#[test]
fn thread_count_does_not_change_the_run() {
    let config = NeatConfig::preset(Preset::Canonical);
    let mut one = Population::new(config.clone(), 3, 1, 9);
    let mut two = Population::new(config, 3, 1, 9);
    for _ in 0..8 {
        let xor = Xor { output_activation: Activation::SteepSigmoid };
        evaluate_generation(&mut one, &xor, 1);
        evaluate_generation(&mut two, &xor, 2);
        assert_eq!(one.advance().unwrap(), two.advance().unwrap());
    }
    assert_eq!(one.to_json(), two.to_json());
}

#[test]
fn episodes_of_a_stored_genome_are_refused_if_it_is_broken() {
    // A genome from the store or a file is checked before its episodes run (the engine's
    // own are compiled without the check); a broken one is an error naming the gene.
    let xor = Xor { output_activation: Activation::SteepSigmoid };
    let mut genome = Population::new(NeatConfig::preset(Preset::Canonical), 3, 1, 4).members()[0].genome.clone();
    assert_eq!(evaluate_episodes(&xor, &genome, &[1, 2], 1).unwrap().len(), 2);
    genome.connections[1].weight = f64::INFINITY;
    let err = evaluate_episodes(&xor, &genome, &[1, 2], 1).unwrap_err().to_string();
    assert!(err.contains("connections[1]") && err.contains("non-finite weight"), "{err}");
}

#[test]
fn a_short_xor_run_solves() {
    let task = Xor { output_activation: Activation::SteepSigmoid };
    let outcome = neatwalk_coordinator::bench::run_once(&task, &NeatConfig::preset(Preset::Canonical), 1, 60_000);
    assert!(outcome.solved, "{outcome:?}");
    assert!(outcome.hidden_nodes >= 1, "XOR needs a hidden node: {outcome:?}");
}

#[test]
fn a_short_recurrent_xor_run_solves() {
    // XOR has no time: a recurrent network is reset and settled per case, so hidden nodes
    // count (read once, every hidden value would still be the reset's zero).
    let task = Xor { output_activation: Activation::SteepSigmoid };
    let mut config = NeatConfig::preset(Preset::Canonical);
    config.network = NetworkKind::Recurrent;
    let outcome = neatwalk_coordinator::bench::run_once(&task, &config, 1, 60_000);
    assert!(outcome.solved && outcome.hidden_nodes >= 1, "{outcome:?}");
}

#[test]
fn dpnv_checks_the_champion_of_the_fittest_species_that_rose() {
    use neatwalk_coordinator::bench::{fittest_claiming_solution, species_champion_to_check};
    use neatwalk_shared::Evaluation;
    let mut c = NeatConfig::preset(Preset::Canonical);
    c.population_size = 60;
    c.compatibility_threshold = 0.3;
    let mut p = Population::new(c, 3, 1, 4);
    let answer = |p: &Population, f: &dyn Fn(u64) -> f64| -> Vec<(u64, Evaluation)> {
        p.members().iter().map(|m| (m.id, Evaluation::new(f(m.id), true))).collect()
    };
    // Generation 0: no species has a best yet, so every one rose: the fittest genome. The
    // scores are near-equal so that every species of generation 0 breeds into the next.
    let first = answer(&p, &|id| 100.0 + id as f64 * 1e-3);
    let top = first.iter().map(|(id, _)| *id).max().unwrap();
    assert_eq!(species_champion_to_check(&p, &first).unwrap().0, top);
    for (id, e) in &first {
        p.tell(*id, e.fitness).unwrap();
    }
    p.advance().unwrap();
    // Generation 1: the species with the highest best repeats it (the fittest genome, but
    // no rise); another old species beats its own best, below it; the rest score 0.
    let mut old: Vec<(u64, f64)> = p.species().iter().filter_map(|s| Some((s.id, s.best_score?))).collect();
    old.sort_by(|a, b| b.1.total_cmp(&a.1));
    assert!(old.len() >= 2, "the test needs two species that lived through generation 0: {old:?}");
    let ((flat, flat_best), (rising, rising_best)) = (old[0], old[1]);
    let rising_score = (flat_best + rising_best) / 2.0;
    let first_of = |species: u64| p.members().iter().find(|m| m.species == species).unwrap().id;
    let (flat_champion, rising_champion) = (first_of(flat), first_of(rising));
    let second = answer(&p, &|id| match id {
        _ if id == flat_champion => flat_best,
        _ if id == rising_champion => rising_score,
        _ => 0.0,
    });
    assert_eq!(fittest_claiming_solution(&second).unwrap().0, flat_champion);
    assert_eq!(species_champion_to_check(&p, &second).unwrap().0, rising_champion);
}

#[test]
fn mate_only_children_carry_their_parents_weights_unmutated() {
    let mut c = NeatConfig::preset(Preset::Canonical);
    c.population_size = 30;
    c.mutation_only_prob = 0.0;
    c.interspecies_mating_prob = 0.0;
    let weights = |p: &Population| -> Vec<(u64, f64)> {
        p.members().iter().flat_map(|m| m.genome.connections.iter().map(|g| (g.innovation, g.weight))).collect()
    };
    for (mate_only, unmutated) in [(1.0, true), (0.0, false)] {
        c.mate_only_prob = mate_only;
        let mut p = Population::new(c.clone(), 3, 1, 2);
        let parents = weights(&p);
        tell_all(&mut p, noisy(2));
        p.advance().unwrap();
        let all_inherited = weights(&p).iter().all(|g| parents.contains(g));
        assert_eq!(all_inherited, unmutated, "mate_only_prob = {mate_only}");
    }
}

#[test]
fn tell_refuses_bad_answers_without_side_effects() {
    let mut p = Population::new(NeatConfig::preset(Preset::Reference), 2, 1, 1);
    let id = p.members()[0].id;
    assert!(matches!(p.tell(id, f64::NAN), Err(TellError::NotFinite(i, _)) if i == id));
    assert!(matches!(p.tell(id, f64::INFINITY), Err(TellError::NotFinite(..))));
    assert!(matches!(p.tell(9999, 1.0), Err(TellError::UnknownGenome(9999, 0))));
    p.tell(id, 1.0).unwrap();
    assert!(matches!(p.tell(id, 2.0), Err(TellError::AlreadyTold(_))));
    assert_eq!(p.members()[0].fitness, Some(1.0));
    assert!(matches!(p.advance(), Err(EngineError::Incomplete { pending: 39, .. })));
}

#[test]
fn reference_all_species_tie_and_species_of_one() {
    // Threshold 0: every genome founds its own species (40 species of one).
    let mut c = NeatConfig::preset(Preset::Reference);
    c.compatibility_threshold = 0.0;
    c.max_population = 10;
    let mut p = Population::new(c.clone(), 3, 1, 5);
    assert_eq!(p.species().len(), 40);
    tell_all(&mut p, |_, _| 1.0);
    p.advance().unwrap();
    // Ties: 10 species survive the max_population cut, each gets max_offspring children
    // by crossing its single member with itself.
    assert_eq!(p.members().len(), 10 + 10 * c.max_offspring);
    for m in p.members() {
        m.genome.validate().unwrap();
    }
}

#[test]
fn reference_quota_is_linear_in_species_score() {
    let mut c = NeatConfig::preset(Preset::Reference);
    c.compatibility_threshold = 0.0;
    c.population_size = 3;
    c.max_population = 3;
    c.min_offspring = 1;
    c.max_offspring = 5;
    let mut p = Population::new(c, 3, 1, 5);
    let ids: Vec<u64> = p.members().iter().map(|m| m.id).collect();
    for (id, f) in ids.iter().zip([0.0, 5.0, 10.0]) {
        p.tell(*id, f).unwrap();
    }
    p.advance().unwrap();
    // Survivors 3, children 1 + 3 + 5.
    assert_eq!(p.members().len(), 3 + 9);
}

#[test]
fn canonical_handles_negative_zero_and_tied_fitness() {
    for f in [|_: u64| -5.0, |_: u64| 0.0, |id: u64| -(id as f64)] {
        let mut p = Population::new(NeatConfig::preset(Preset::Canonical), 3, 1, 3);
        for _ in 0..4 {
            tell_all(&mut p, |id, _| f(id));
            p.advance().unwrap();
            assert_eq!(p.members().len(), 150);
        }
    }
}

#[test]
fn complete_extinction_resets_or_errors() {
    let mut c = NeatConfig::preset(Preset::Canonical);
    c.stagnation_generations = 1;
    c.species_elitism = 0;
    c.population_size = 20;
    let mut p = Population::new(c.clone(), 3, 1, 3);
    tell_all(&mut p, |_, _| 1.0);
    p.advance().unwrap();
    tell_all(&mut p, |_, _| 1.0);
    // No species improved for one generation: all stagnant, none protected.
    p.advance().unwrap();
    assert_eq!(p.members().len(), 20);
    assert!(p.members().iter().all(|m| m.genome.hidden_count() == 0), "a fresh population");

    c.reset_on_extinction = false;
    let mut p = Population::new(c, 3, 1, 3);
    tell_all(&mut p, |_, _| 1.0);
    p.advance().unwrap();
    tell_all(&mut p, |_, _| 1.0);
    assert!(matches!(p.advance(), Err(EngineError::Extinct(1))));
    assert!(p.is_complete(), "the refused generation is kept, not lost");
    assert!(!p.species().is_empty(), "and so are its species");
}

#[test]
fn minimised_fitness_selects_the_smallest() {
    let mut c = NeatConfig::preset(Preset::Canonical);
    c.fitness_direction = FitnessDirection::Minimize;
    let mut p = Population::new(c, 3, 1, 3);
    tell_all(&mut p, |id, _| 100.0 + id as f64);
    let first = p.members()[0].id;
    let stats = p.advance().unwrap();
    assert_eq!(stats.best_id, first);
    assert_eq!(p.best().unwrap().1, 100.0 + first as f64);
}

#[test]
fn a_saved_population_seeds_new_runs() {
    let mut p = Population::new(busy_config(Preset::Reference), 3, 1, 11);
    for _ in 0..4 {
        tell_all(&mut p, noisy(1));
        p.advance().unwrap();
    }
    let genomes: Vec<Genome> = p.members().iter().map(|m| m.genome.clone()).collect();
    let max_innovation = genomes.iter().flat_map(|g| g.connections.iter().map(|c| c.innovation)).max().unwrap();
    let mut a = Population::from_genomes(busy_config(Preset::Reference), genomes.clone(), 1).unwrap();
    let b = Population::from_genomes(busy_config(Preset::Reference), genomes.clone(), 2).unwrap();
    assert_eq!(a.members().len(), genomes.len());
    assert_eq!(b.members().len(), genomes.len());
    // The numbering continues, it does not restart (the reference's bug).
    assert!(a.registry().innovation_count() > max_innovation);
    tell_all(&mut a, noisy(2));
    a.advance().unwrap();
    for m in a.members() {
        m.genome.validate().unwrap();
    }
    let mut broken = genomes.clone();
    broken[0].connections[0].weight = f64::NAN;
    assert!(matches!(
        Population::from_genomes(busy_config(Preset::Reference), broken, 1),
        Err(EngineError::BadSeedPopulation(_))
    ));
    // An innovation number near u32::MAX would leave the registry no ids to give.
    let mut huge = genomes;
    huge[0].connections.last_mut().unwrap().innovation = u64::from(u32::MAX);
    let Err(e) = Population::from_genomes(busy_config(Preset::Reference), huge, 1) else { panic!("accepted") };
    assert!(e.to_string().contains("below"), "{e}");
}

#[test]
fn target_species_holds_the_count_near_its_target() {
    let mut config = busy_config(Preset::Canonical);
    config.population_size = 150;
    config.target_species = 10;
    let mut counts = Vec::new();
    let mut p = Population::new(config, 3, 2, 11);
    for _ in 0..60 {
        tell_all(&mut p, noisy(11));
        counts.push(p.advance().unwrap().species.len());
    }
    // After a burn-in (the radius moves by 10 % a generation from 3.0), within +-40 %.
    let settled = &counts[30..];
    assert!(settled.iter().all(|&n| (6..=14).contains(&n)), "{counts:?}");
    let mean = settled.iter().sum::<usize>() as f64 / settled.len() as f64;
    assert!((mean - 10.0).abs() <= 2.0, "mean {mean}: {counts:?}");
    // Without a target the same run keeps its fixed radius.
    let mut fixed = busy_config(Preset::Canonical);
    fixed.population_size = 150;
    let mut q = Population::new(fixed, 3, 2, 11);
    tell_all(&mut q, noisy(11));
    q.advance().unwrap();
    assert_eq!(q.threshold(), 3.0);
}

#[test]
fn a_stalled_population_is_bred_from_its_two_best_champions() {
    use std::collections::BTreeSet;
    let mut config = busy_config(Preset::Canonical);
    config.compatibility_threshold = 0.5; // several species
    config.population_stagnation_generations = 3;
    let mut p = Population::new(config, 4, 2, 5);
    // Generation 0 holds the best ever; every later one scores below it.
    let lower = |id: u64, g: &Genome| noisy(5)(id, g) - 1000.0;
    tell_all(&mut p, noisy(5));
    p.advance().unwrap();
    for _ in 1..3 {
        tell_all(&mut p, lower);
        p.advance().unwrap();
    }
    // Generation 3: three generations without a better best.
    tell_all(&mut p, lower);
    assert!(p.species().len() >= 2, "{}", p.species().len());
    let fit = |i: usize| p.members()[i].fitness.unwrap();
    let mut champions: Vec<(f64, Genome)> = p
        .species()
        .iter()
        .map(|s| {
            let best = s.members.iter().copied().reduce(|b, m| if fit(m) > fit(b) { m } else { b }).unwrap();
            (fit(best), p.members()[best].genome.clone())
        })
        .collect();
    champions.sort_by(|a, b| b.0.total_cmp(&a.0));
    p.advance().unwrap();
    let next: Vec<&Genome> = p.members().iter().map(|m| &m.genome).collect();
    assert_eq!(next.len(), 30);
    let innovations = |g: &Genome| g.connections.iter().map(|c| c.innovation).collect::<BTreeSet<_>>();
    for (block, champion) in [(0..15, &champions[0].1), (15..30, &champions[1].1)] {
        // Each half opens with its champion unchanged, then mutants of it alone: the same
        // nodes, its genes (weights mutated) and at most one new one.
        assert_eq!(next[block.start], champion);
        assert!(next[block.clone()].iter().skip(1).any(|g| *g != champion), "only copies");
        for g in &next[block] {
            assert_eq!(g.nodes, champion.nodes);
            assert!(innovations(champion).is_subset(&innovations(g)));
            assert!(innovations(g).len() <= innovations(champion).len() + 1);
        }
    }
    // The count starts again: the next generation is bred as usual, and its new nodes
    // (add node is 0.3 here) are something no champion's mutant has.
    tell_all(&mut p, lower);
    p.advance().unwrap();
    let most = champions[0].1.nodes.len().max(champions[1].1.nodes.len());
    assert!(p.members().iter().any(|m| m.genome.nodes.len() > most));
}

#[test]
fn a_stored_state_with_a_stagnation_count_ahead_of_its_generation_still_advances() {
    let mut config = busy_config(Preset::Canonical);
    config.population_stagnation_generations = 2;
    let mut p = Population::new(config, 3, 2, 4);
    tell_all(&mut p, noisy(4));
    p.advance().unwrap();
    let json = p.to_json();
    assert!(json.contains(r#""best_improved":0"#), "{json}");
    let mut forged = Population::from_json(&json.replace(r#""best_improved":0"#, r#""best_improved":999"#)).unwrap();
    // Below generation 0's best, so the count is not reset before it is read.
    tell_all(&mut forged, |_, _| -1000.0);
    assert_eq!(forged.advance().unwrap().generation, 1);
}

#[test]
fn unconnected_inputs_start_unconnected_and_selection_may_connect_them() {
    let mut config = busy_config(Preset::Canonical);
    config.unconnected_inputs = vec![1, 3];
    let mut p = Population::new(config.clone(), 4, 2, 7);
    let feeds = |g: &Genome, input: u32| g.connections.iter().any(|c| c.input.0 == input);
    for m in p.members() {
        assert_eq!(m.genome.connections.len(), 4, "inputs 0 and 2 to both outputs");
        assert!(!feeds(&m.genome, 1) && !feeds(&m.genome, 3) && feeds(&m.genome, 0) && feeds(&m.genome, 2));
    }
    // A fitness that pays for a gene from input 3: add-connection finds one, selection keeps it.
    for _ in 0..15 {
        tell_all(&mut p, |_, g| g.connections.iter().filter(|c| c.enabled && c.input.0 == 3).count() as f64);
        p.advance().unwrap();
    }
    assert!(p.members().iter().any(|m| feeds(&m.genome, 3)), "no genome ever connected input 3");
    // The default start is the fully connected one.
    config.unconnected_inputs.clear();
    assert!(Population::new(config, 4, 2, 7).members().iter().all(|m| m.genome.connections.len() == 8));
}

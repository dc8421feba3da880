//! Mutation operators: the reference's five and canonical NEAT's.
//!
//! Every operator keeps the genome's invariants (see `Genome::validate`): "add
//! connection" refuses existing pairs and, in a feed-forward genome, self loops, reverse
//! pairs and cycles; enabling a gene is refused if it would close a cycle of a feed-forward
//! genome (a recurrent genome takes any of these); splitting a connection takes its node
//! id from the innovation registry.
//! An operator that finds nothing to do (no hidden node to remove, no free pair) leaves
//! the genome unchanged.

use super::config::{MutationScheme, NeatConfig, SplitWeights, WeightMutation};
use neatwalk_shared::{ConnectionGene, Genome, InnovationRegistry, NetworkKind, NodeGene, NodeKind};
use rand::Rng;

/// A draw from `U(-range, range)`; 0 if `range` is 0.
pub(crate) fn symmetric(rng: &mut impl Rng, range: f64) -> f64 {
    range * (2.0 * rng.random::<f64>() - 1.0)
}

/// Everything a mutation needs besides the genome.
pub struct Mutator<'a, R: Rng> {
    pub config: &'a NeatConfig,
    pub registry: &'a mut InnovationRegistry,
    pub rng: &'a mut R,
}

impl<R: Rng> Mutator<'_, R> {
    /// Mutates an offspring once, by the configured scheme.
    pub fn mutate(&mut self, genome: &mut Genome) {
        match self.config.mutation_scheme {
            MutationScheme::Reference => {
                let count = self.rng.random_range(1..=self.config.max_mutations);
                for _ in 0..count {
                    self.reference_operator(genome);
                }
            }
            MutationScheme::Canonical => self.canonical(genome),
        }
    }

    /// One of the reference's five operators, drawn by the `op_*` weights.
    fn reference_operator(&mut self, genome: &mut Genome) {
        let c = self.config;
        let weights = [c.op_add_connection, c.op_add_node, c.op_remove_node, c.op_toggle, c.op_perturb_weight];
        let total: f64 = weights.iter().sum();
        let mut pick = self.rng.random::<f64>() * total;
        let mut op = weights.len() - 1;
        for (i, w) in weights.iter().enumerate() {
            if pick < *w {
                op = i;
                break;
            }
            pick -= w;
        }
        match op {
            0 => {
                self.add_connection(genome);
            }
            1 => {
                self.add_node(genome);
            }
            2 => {
                self.remove_node(genome);
            }
            3 => {
                self.toggle(genome);
            }
            _ => self.perturb_one_weight(genome),
        }
    }

    /// Canonical NEAT's structure (Stanley's code): a structural mutation, or else weight,
    /// bias and toggle mutations.
    fn canonical(&mut self, genome: &mut Genome) {
        let c = self.config;
        if self.rng.random_bool(c.add_node_prob) {
            self.add_node(genome);
        } else if self.rng.random_bool(c.add_connection_prob) {
            self.add_connection(genome);
        } else {
            if self.rng.random_bool(c.weight_mutate_prob) {
                self.mutate_all_weights(genome);
            }
            if self.rng.random_bool(c.bias_mutate_prob) {
                self.mutate_biases(genome);
            }
            if self.rng.random_bool(c.toggle_prob) {
                self.toggle(genome);
            }
            if self.rng.random_bool(c.delete_connection_prob) {
                self.delete_connection(genome);
            }
        }
    }

    /// Adds an enabled gene between two unconnected nodes (source: input or hidden, or
    /// also an output in a recurrent genome; target: hidden or output; the same node, a
    /// self loop, only if recurrent). A recurrent genome's outputs are sources because
    /// that is where recurrent NEAT's first memory grows: a loop on the output, or the
    /// output fed back to a hidden node (Stanley's DPNV solutions have hardly any hidden
    /// nodes). A disabled gene for the drawn pair is re-enabled instead (not a new
    /// innovation). Returns whether the genome changed.
    pub fn add_connection(&mut self, genome: &mut Genome) -> bool {
        let recurrent = genome.network == NetworkKind::Recurrent;
        // A valid genome lists its inputs, then its outputs, then its hidden nodes, so the
        // k-th possible source and target are found by arithmetic, not collected (this
        // runs for a fifth of all children on XOR).
        let (n, inputs) = (genome.nodes.len(), genome.num_inputs as usize);
        // Outputs are no source in a feed-forward genome.
        let skipped = if recurrent { 0 } else { genome.num_outputs as usize };
        debug_assert_eq!(genome.validate(), Ok(()), "add-connection needs a valid genome's node layout");
        let (source_count, target_count) = (n - skipped, n - inputs);
        if source_count == 0 || target_count == 0 {
            return false;
        }
        let source = |k: usize| if k < inputs { k } else { k + skipped };
        for _ in 0..self.config.add_connection_attempts {
            let from = genome.nodes[source(self.rng.random_range(0..source_count))].id;
            let to = genome.nodes[inputs + self.rng.random_range(0..target_count)].id;
            let feed_forward = !recurrent;
            if from == to && feed_forward {
                continue;
            }
            if let Some(existing) = genome.connections.iter().position(|c| c.input == from && c.output == to) {
                if genome.connections[existing].enabled || genome.forbids_cycle(from, to) {
                    continue;
                }
                genome.connections[existing].enabled = true;
                return true;
            }
            if feed_forward && (genome.has_connection(to, from) || genome.creates_cycle(from, to)) {
                continue;
            }
            let innovation = self.registry.connection(from, to);
            let weight = symmetric(self.rng, self.config.initial_weight_range);
            genome.insert_connection(ConnectionGene { innovation, input: from, output: to, weight, enabled: true });
            return true;
        }
        false
    }

    /// Splits an enabled connection `a -> b` into `a -> new -> b` and disables it.
    pub fn add_node(&mut self, genome: &mut Genome) -> bool {
        let enabled: Vec<usize> = (0..genome.connections.len()).filter(|&i| genome.connections[i].enabled).collect();
        if enabled.is_empty() {
            return false;
        }
        let index = enabled[self.rng.random_range(0..enabled.len())];
        genome.connections[index].enabled = false;
        let old = genome.connections[index].clone();
        let node = self.registry.split_node(old.innovation, genome);
        let (w_in, w_out) = match self.config.split_weights {
            SplitWeights::OneThenOld => (1.0, old.weight),
            SplitWeights::RandomThenOld => (symmetric(self.rng, self.config.initial_weight_range), old.weight),
            SplitWeights::OldThenOne => (old.weight, 1.0),
        };
        genome.insert_node(NodeGene {
            id: node,
            kind: NodeKind::Hidden,
            bias: 0.0,
            activation: self.config.hidden_activation,
        });
        let first = self.registry.connection(old.input, node);
        genome.insert_connection(ConnectionGene {
            innovation: first,
            input: old.input,
            output: node,
            weight: w_in,
            enabled: true,
        });
        let second = self.registry.connection(node, old.output);
        genome.insert_connection(ConnectionGene {
            innovation: second,
            input: node,
            output: old.output,
            weight: w_out,
            enabled: true,
        });
        true
    }

    /// Deletes a random hidden node and every gene touching it.
    pub fn remove_node(&mut self, genome: &mut Genome) -> bool {
        let hidden: Vec<_> = genome.nodes.iter().filter(|n| n.kind == NodeKind::Hidden).map(|n| n.id).collect();
        if hidden.is_empty() {
            return false;
        }
        let id = hidden[self.rng.random_range(0..hidden.len())];
        genome.remove_hidden_node(id)
    }

    /// Flips a random gene's enabled flag; enabling is refused if it would close a cycle of
    /// a feed-forward genome.
    pub fn toggle(&mut self, genome: &mut Genome) -> bool {
        if genome.connections.is_empty() {
            return false;
        }
        let i = self.rng.random_range(0..genome.connections.len());
        let (from, to, enabled) = {
            let c = &genome.connections[i];
            (c.input, c.output, c.enabled)
        };
        if !enabled && genome.forbids_cycle(from, to) {
            return false;
        }
        genome.connections[i].enabled = !enabled;
        true
    }

    /// Deletes a random connection gene (nodes stay; a node left without genes is inert).
    pub fn delete_connection(&mut self, genome: &mut Genome) -> bool {
        if genome.connections.is_empty() {
            return false;
        }
        let i = self.rng.random_range(0..genome.connections.len());
        genome.connections.remove(i);
        true
    }

    /// The reference's perturbation: one gene, `w += U(-1, 1) * perturb_fraction * w`.
    pub fn perturb_one_weight(&mut self, genome: &mut Genome) {
        if genome.connections.is_empty() {
            return;
        }
        let i = self.rng.random_range(0..genome.connections.len());
        let w = genome.connections[i].weight;
        let max = self.config.weight_max;
        genome.connections[i].weight =
            (w + symmetric(self.rng, 1.0) * self.config.perturb_fraction * w).clamp(-max, max);
    }

    /// Canonical weight mutation: every gene perturbed (or, rarely, replaced).
    pub fn mutate_all_weights(&mut self, genome: &mut Genome) {
        let c = self.config;
        match c.weight_mutation {
            WeightMutation::Independent => {
                for gene in &mut genome.connections {
                    gene.weight = if self.rng.random_bool(c.weight_perturb_prob) {
                        gene.weight + symmetric(self.rng, c.weight_perturb_power)
                    } else {
                        symmetric(self.rng, c.weight_replace_range)
                    }
                    .clamp(-c.weight_max, c.weight_max);
                }
            }
            WeightMutation::Stanley => {
                let severe = self.rng.random_bool(0.5);
                let genes = genome.connections.len();
                // Stanley's "num > endpart": the genes after the first 80 %, in a genome of ten or more.
                let tail_from = if genes >= 10 { (genes as f64 * 0.8).floor() as usize + 1 } else { genes };
                for (i, gene) in genome.connections.iter_mut().enumerate() {
                    // (perturbed, replaced) probabilities; the rest is kept.
                    let (perturb, replace) = match (severe, i >= tail_from) {
                        (true, _) => (0.7, 0.2),
                        (false, true) => (0.5, 0.2),
                        (false, false) => (1.0, 0.0),
                    };
                    let u: f64 = self.rng.random();
                    let step = symmetric(self.rng, c.weight_perturb_power);
                    if u < perturb {
                        gene.weight += step;
                    } else if u < perturb + replace {
                        gene.weight = step;
                    }
                    gene.weight = gene.weight.clamp(-c.weight_max, c.weight_max);
                }
            }
        }
    }

    /// Canonical bias mutation: every non-input node's bias perturbed.
    pub fn mutate_biases(&mut self, genome: &mut Genome) {
        let c = self.config;
        for node in genome.nodes.iter_mut().filter(|n| n.kind != NodeKind::Input) {
            node.bias = (node.bias + symmetric(self.rng, c.bias_perturb_power)).clamp(-c.weight_max, c.weight_max);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use neatwalk_shared::{Activation, NodeId};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn start(registry: &mut InnovationRegistry) -> Genome {
        inputs_to_output(registry, 2, 0.5)
    }

    /// `inputs` inputs, each joined to the one output by a gene of `weight`.
    fn inputs_to_output(registry: &mut InnovationRegistry, inputs: u32, weight: f64) -> Genome {
        let mut g = Genome::empty(inputs, 1, Activation::TwoTanh);
        for i in 0..inputs {
            let innovation = registry.connection(NodeId(i), NodeId(inputs));
            g.insert_connection(ConnectionGene {
                innovation,
                input: NodeId(i),
                output: NodeId(inputs),
                weight,
                enabled: true,
            });
        }
        g
    }

    #[test]
    fn add_node_splits_and_registers() {
        let config = NeatConfig::preset(Preset::Canonical);
        let mut registry = InnovationRegistry::new(2, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut g = start(&mut registry);
        let mut h = g.clone();
        let mut m = Mutator { config: &config, registry: &mut registry, rng: &mut rng };
        assert!(m.add_node(&mut g));
        assert_eq!(g.hidden_count(), 1);
        assert_eq!(g.connections.len(), 4);
        assert_eq!(g.enabled_count(), 3);
        let split = g.connections.iter().find(|c| !c.enabled).unwrap().clone();
        let incoming = g.connections.iter().find(|c| c.output == NodeId(3)).unwrap();
        assert_eq!(incoming.weight, 1.0, "canonical split: incoming weight 1");
        let outgoing = g.connections.iter().find(|c| c.input == NodeId(3)).unwrap();
        assert_eq!(outgoing.weight, split.weight);
        g.validate().unwrap();
        // Another genome splitting the same gene gets the same node and innovations.
        let mut tries = 0;
        while !h.connections.iter().any(|c| !c.enabled && c.innovation == split.innovation) {
            h = start(m.registry);
            m.add_node(&mut h);
            tries += 1;
            assert!(tries < 100);
        }
        assert_eq!(h.nodes, g.nodes);
        let inn = |x: &Genome| x.connections.iter().map(|c| c.innovation).collect::<Vec<_>>();
        assert_eq!(inn(&h), inn(&g));
    }

    #[test]
    fn add_connection_never_duplicates_or_cycles() {
        let config = NeatConfig::preset(Preset::Reference);
        let mut registry = InnovationRegistry::new(2, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut g = start(&mut registry);
        let mut m = Mutator { config: &config, registry: &mut registry, rng: &mut rng };
        for _ in 0..30 {
            m.add_node(&mut g);
            m.add_connection(&mut g);
            m.toggle(&mut g);
            g.validate().unwrap();
        }
        // Fully connected 2-in 1-out genome: no free pair, nothing added.
        let mut full = Genome::empty(2, 1, Activation::TwoTanh);
        for i in 0..2 {
            full.insert_connection(ConnectionGene {
                innovation: i as u64,
                input: NodeId(i),
                output: NodeId(2),
                weight: 1.0,
                enabled: true,
            });
        }
        let before = full.clone();
        assert!(!m.add_connection(&mut full));
        assert_eq!(full, before);
        // Recurrent, the same genome has one free pair: the output's loop onto itself.
        full.network = NetworkKind::Recurrent;
        assert!(m.add_connection(&mut full));
        let added = full.connections.last().unwrap();
        assert_eq!((added.input, added.output), (NodeId(2), NodeId(2)));
        assert_eq!(full.validate(), Ok(()));
    }

    #[test]
    fn reference_perturbation_keeps_sign_and_bound() {
        let config = NeatConfig::preset(Preset::Reference);
        let mut registry = InnovationRegistry::new(2, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut g = start(&mut registry);
        let mut m = Mutator { config: &config, registry: &mut registry, rng: &mut rng };
        for _ in 0..100 {
            let before: Vec<f64> = g.connections.iter().map(|c| c.weight).collect();
            m.perturb_one_weight(&mut g);
            for (b, c) in before.iter().zip(&g.connections) {
                assert!(c.weight > 0.0);
                assert!((c.weight - b).abs() <= 0.5 * b.abs() + 1e-12);
            }
        }
    }

    #[test]
    fn remove_node_and_toggle_corners() {
        let config = NeatConfig::preset(Preset::Reference);
        let mut registry = InnovationRegistry::new(2, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut g = Genome::empty(2, 1, Activation::TwoTanh);
        let mut m = Mutator { config: &config, registry: &mut registry, rng: &mut rng };
        assert!(!m.remove_node(&mut g), "no hidden node: nothing to remove");
        assert!(!m.toggle(&mut g));
        assert!(!m.add_node(&mut g), "no enabled gene to split");
        let mut g = start(m.registry);
        m.add_node(&mut g);
        assert!(m.remove_node(&mut g));
        assert_eq!(g.hidden_count(), 0);
        g.validate().unwrap();
    }

    #[test]
    fn stanleys_weight_mutation_refines_or_shakes_a_genome_as_a_whole() {
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.weight_mutation = WeightMutation::Stanley;
        config.weight_perturb_power = 1.0;
        config.weight_max = 1_000.0;
        let mut registry = InnovationRegistry::new(20, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let g = inputs_to_output(&mut registry, 20, 100.0);
        // From 100: a perturbed gene lands in [99, 101], a replaced one in [-1, 1], a kept one stays.
        #[derive(PartialEq)]
        enum Fate {
            Perturbed,
            Replaced,
            Kept,
        }
        let fate = |w: f64| match w {
            100.0 => Fate::Kept,
            w if (99.0..=101.0).contains(&w) => Fate::Perturbed,
            w => {
                assert!((-1.0..=1.0).contains(&w), "a replacement is drawn within the step: {w}");
                Fate::Replaced
            }
        };
        let mut m = Mutator { config: &config, registry: &mut registry, rng: &mut rng };
        let calls = 4_000;
        let (mut severe, mut severe_head, mut mild_tail) = (0, [0usize; 3], [0usize; 3]);
        for _ in 0..calls {
            let mut child = g.clone();
            m.mutate_all_weights(&mut child);
            let fates: Vec<Fate> = child.connections.iter().map(|c| fate(c.weight)).collect();
            let count = |genes: &[Fate], f: Fate| genes.iter().filter(|&x| *x == f).count();
            // Genes 0-16 are the head (the tail is gene 17 on: index > 0.8 x 20).
            let (head, tail) = fates.split_at(17);
            if head.iter().all(|f| *f == Fate::Perturbed) {
                for (k, f) in [Fate::Perturbed, Fate::Replaced, Fate::Kept].into_iter().enumerate() {
                    mild_tail[k] += count(tail, f);
                }
            } else {
                severe += 1;
                for (k, f) in [Fate::Perturbed, Fate::Replaced, Fate::Kept].into_iter().enumerate() {
                    severe_head[k] += count(head, f);
                }
            }
        }
        let share = |n: usize, of: usize| n as f64 / of as f64;
        // Half the calls are severe (a severe call leaves all 17 head genes perturbed with 0.7^17).
        assert!((share(severe, calls) - 0.5).abs() < 0.03, "severe calls: {severe} of {calls}");
        let head_genes = 17 * severe;
        for (k, want) in [0.7, 0.2, 0.1].into_iter().enumerate() {
            let got = share(severe_head[k], head_genes);
            assert!((got - want).abs() < 0.02, "severe call, head gene fate {k}: {got}, want {want}");
        }
        let tail_genes = 3 * (calls - severe);
        for (k, want) in [0.5, 0.2, 0.3].into_iter().enumerate() {
            let got = share(mild_tail[k], tail_genes);
            assert!((got - want).abs() < 0.03, "mild call, tail gene fate {k}: {got}, want {want}");
        }
        // A genome of fewer than ten genes has no tail: a mild call perturbs every gene.
        let mut small = start(m.registry);
        let mut mild_all = 0;
        for _ in 0..200 {
            let before = small.clone();
            m.mutate_all_weights(&mut small);
            let changed =
                small.connections.iter().zip(&before.connections).filter(|(a, b)| a.weight != b.weight).count();
            mild_all += usize::from(changed == 2);
        }
        assert!(mild_all > 100, "at least the mild half perturbs both genes: {mild_all} of 200");
    }
}

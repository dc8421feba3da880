//! Dominant/recessive crossover.
//!
//! The fitter parent (dominant) fixes the structure: its disjoint and excess genes are
//! inherited, the recessive parent's are not; matching genes (same innovation) take their
//! weight from either parent with p = 0.5, or, in `crossover_average_prob` of crossovers
//! (Stanley's "multipoint average"), the mean of the two. A gene disabled in either
//! parent is disabled in the child with `disable_inherit_prob`. Because the child's genes
//! are exactly the dominant's, the only way to get a cycle is to enable a gene the
//! dominant had disabled; such genes are enabled one at a time and, in a feed-forward
//! genome, only when that keeps the graph acyclic. The child has the dominant's network
//! kind.

use super::config::NeatConfig;
use neatwalk_shared::Genome;
use rand::Rng;

/// The child of `dominant` (the fitter parent) and `recessive`.
pub fn crossover(dominant: &Genome, recessive: &Genome, config: &NeatConfig, rng: &mut impl Rng) -> Genome {
    let mut child = dominant.clone();
    // No draw when averaging is off: the runs before the option stay bit for bit.
    let average = config.crossover_average_prob > 0.0 && rng.random_bool(config.crossover_average_prob);
    let mut newly_enabled = Vec::new();
    let mut j = 0;
    for (i, gene) in child.connections.iter_mut().enumerate() {
        while j < recessive.connections.len() && recessive.connections[j].innovation < gene.innovation {
            j += 1;
        }
        let Some(other) = recessive.connections.get(j).filter(|o| o.innovation == gene.innovation) else {
            continue;
        };
        if average {
            gene.weight = (gene.weight + other.weight) / 2.0;
        } else if rng.random_bool(0.5) {
            gene.weight = other.weight;
        }
        let enabled =
            if !gene.enabled || !other.enabled { !rng.random_bool(config.disable_inherit_prob) } else { true };
        if enabled && !dominant.connections[i].enabled {
            newly_enabled.push(i);
        } else {
            gene.enabled = enabled;
        }
    }
    for i in newly_enabled {
        let (from, to) = (child.connections[i].input, child.connections[i].output);
        if !child.forbids_cycle(from, to) {
            child.connections[i].enabled = true;
        }
    }
    let mut k = 0;
    for node in child.nodes.iter_mut() {
        while k < recessive.nodes.len() && recessive.nodes[k].id < node.id {
            k += 1;
        }
        if let Some(other) = recessive.nodes.get(k).filter(|o| o.id == node.id) {
            if average {
                node.bias = (node.bias + other.bias) / 2.0;
            } else if rng.random_bool(0.5) {
                node.bias = other.bias;
            }
        }
    }
    child
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use neatwalk_shared::{Activation, ConnectionGene, NodeGene, NodeId, NodeKind};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn conn(innovation: u64, a: u32, b: u32, weight: f64, enabled: bool) -> ConnectionGene {
        ConnectionGene { innovation, input: NodeId(a), output: NodeId(b), weight, enabled }
    }

    #[test]
    fn structure_comes_from_the_dominant() {
        let config = NeatConfig::preset(Preset::Canonical);
        let mut a = Genome::empty(2, 1, Activation::Sigmoid);
        a.insert_node(NodeGene { id: NodeId(3), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Sigmoid });
        a.insert_connection(conn(0, 0, 2, 1.0, false));
        a.insert_connection(conn(1, 1, 2, 1.0, true));
        a.insert_connection(conn(2, 0, 3, 1.0, true));
        a.insert_connection(conn(3, 3, 2, 1.0, true));
        let mut b = Genome::empty(2, 1, Activation::Sigmoid);
        b.insert_connection(conn(0, 0, 2, -1.0, true));
        b.insert_connection(conn(1, 1, 2, -1.0, true));
        b.insert_connection(conn(9, 1, 2, -1.0, true));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut took_recessive_weight = false;
        for _ in 0..50 {
            let child = crossover(&a, &b, &config, &mut rng);
            child.validate().unwrap();
            let inn: Vec<u64> = child.connections.iter().map(|c| c.innovation).collect();
            assert_eq!(inn, vec![0, 1, 2, 3], "excess gene 9 of the recessive is not inherited");
            assert_eq!(child.connections[2].weight, 1.0, "disjoint genes from the dominant");
            took_recessive_weight |= child.connections[1].weight == -1.0;
        }
        assert!(took_recessive_weight);
    }

    #[test]
    fn re_enabling_never_makes_a_cycle() {
        // Dominant has 3->4 enabled and 4->3 disabled; the recessive has 4->3 enabled.
        let mut config = NeatConfig::preset(Preset::Canonical);
        config.disable_inherit_prob = 0.0; // always re-enable when allowed
        let mut a = Genome::empty(1, 1, Activation::Sigmoid);
        for id in [2, 3] {
            a.insert_node(NodeGene {
                id: NodeId(id),
                kind: NodeKind::Hidden,
                bias: 0.0,
                activation: Activation::Sigmoid,
            });
        }
        a.insert_connection(conn(0, 2, 3, 1.0, true));
        a.insert_connection(conn(1, 3, 2, 1.0, false));
        let mut b = a.clone();
        b.connections[0].enabled = false;
        b.connections[1].enabled = true;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let child = crossover(&a, &b, &config, &mut rng);
            child.validate().unwrap();
            assert!(child.connections[0].enabled);
            assert!(!child.connections[1].enabled);
        }
    }

    #[test]
    fn averaging_crossover_takes_the_mean_of_matching_genes() {
        let mut a = Genome::empty(2, 1, Activation::Sigmoid);
        a.insert_connection(conn(0, 0, 2, 1.0, true));
        a.insert_connection(conn(1, 1, 2, 0.5, true));
        a.nodes[2].bias = 0.4;
        let mut b = Genome::empty(2, 1, Activation::Sigmoid);
        b.insert_connection(conn(0, 0, 2, -2.0, true));
        b.nodes[2].bias = -0.2;
        let mut config = NeatConfig::preset(Preset::Canonical);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        config.crossover_average_prob = 1.0;
        for _ in 0..10 {
            let child = crossover(&a, &b, &config, &mut rng);
            assert_eq!(child.connections[0].weight, -0.5, "the mean of a matching gene");
            assert_eq!(child.connections[1].weight, 0.5, "a disjoint gene as the dominant's");
            assert!((child.nodes[2].bias - 0.1).abs() < 1e-15);
        }
        // Off, no draw is made for it: the stream of random numbers is the one before.
        config.crossover_average_prob = 0.0;
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(8), ChaCha8Rng::seed_from_u64(8));
        let child = crossover(&a, &b, &config, &mut r1);
        assert!([1.0, -2.0].contains(&child.connections[0].weight));
        // One draw per matching gene and per matching node, none more.
        for _ in 0..1 + a.nodes.len() {
            r2.random_bool(0.5);
        }
        assert_eq!(r1.random::<u64>(), r2.random::<u64>());
    }
}

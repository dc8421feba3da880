//! The per-experiment innovation registry.
//!
//! NEAT aligns genes by their historical marking, so the same structural change must get
//! the same marking in every genome of a run, in every generation. The reference keyed
//! its registry on genome-local node ids and restarted the counter on a loaded
//! population; here both keys are global:
//! - a connection `a -> b` has one innovation number for the whole experiment;
//! - the node created by splitting connection `k` gets the same id in every genome that
//!   splits `k`. A genome that splits `k` a second time (after re-enabling it) while it
//!   still has the first node gets the next node registered for `k`, so ids never clash
//!   within a genome and still agree across genomes.
//!
//! The registry is part of the serialised run state, so a resumed run continues the same
//! numbering and a population saved from one run can seed another.

use crate::genome::{Genome, NodeId};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Innovation numbers and node ids of one experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InnovationRegistry {
    next_innovation: u64,
    next_node_id: u32,
    /// `(input << 32) | output` -> innovation. A BTreeMap (never a HashMap) so that the
    /// serialised state is canonical.
    connections: BTreeMap<u64, u64>,
    /// Split innovation -> node ids created by splitting it, in order of creation.
    splits: BTreeMap<u64, Vec<u32>>,
}

impl InnovationRegistry {
    /// A registry whose first free node id follows the inputs and outputs.
    pub fn new(num_inputs: u32, num_outputs: u32) -> InnovationRegistry {
        InnovationRegistry {
            next_innovation: 0,
            next_node_id: num_inputs + num_outputs,
            connections: BTreeMap::new(),
            splits: BTreeMap::new(),
        }
    }

    /// The innovation number of connection `input -> output`, registering it if new.
    pub fn connection(&mut self, input: NodeId, output: NodeId) -> u64 {
        let key = (u64::from(input.0) << 32) | u64::from(output.0);
        *self.connections.entry(key).or_insert_with(|| {
            let n = self.next_innovation;
            self.next_innovation += 1;
            n
        })
    }

    /// The id of the node that splitting connection `innovation` creates in `genome`.
    pub fn split_node(&mut self, innovation: u64, genome: &Genome) -> NodeId {
        let ids = self.splits.entry(innovation).or_default();
        if let Some(&id) = ids.iter().find(|&&id| genome.node_index(NodeId(id)).is_none()) {
            return NodeId(id);
        }
        let id = self.next_node_id;
        self.next_node_id += 1;
        ids.push(id);
        NodeId(id)
    }

    /// Number of innovation numbers handed out.
    pub fn innovation_count(&self) -> u64 {
        self.next_innovation
    }

    /// The next node id that would be created.
    pub fn next_node_id(&self) -> u32 {
        self.next_node_id
    }

    /// Makes the registry account for every gene and node of `genome` (used when a
    /// saved population seeds a new run: its numbering continues, never restarts).
    pub fn absorb(&mut self, genome: &Genome) {
        for c in &genome.connections {
            let key = (u64::from(c.input.0) << 32) | u64::from(c.output.0);
            self.connections.entry(key).or_insert(c.innovation);
            self.next_innovation = self.next_innovation.max(c.innovation + 1);
        }
        if let Some(last) = genome.nodes.last() {
            self.next_node_id = self.next_node_id.max(last.id.0 + 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Activation, NodeGene, NodeKind};

    #[test]
    fn same_pair_same_number() {
        let mut r = InnovationRegistry::new(2, 1);
        let a = r.connection(NodeId(0), NodeId(2));
        let b = r.connection(NodeId(1), NodeId(2));
        assert_ne!(a, b);
        assert_eq!(r.connection(NodeId(0), NodeId(2)), a);
        assert_eq!(r.innovation_count(), 2);
    }

    #[test]
    fn same_split_same_node_unless_taken() {
        let mut r = InnovationRegistry::new(2, 1);
        let g = Genome::empty(2, 1, Activation::Sigmoid);
        let first = r.split_node(0, &g);
        assert_eq!(first, NodeId(3));
        assert_eq!(r.split_node(0, &g), first, "another genome splitting 0 gets the same id");
        let mut g2 = g.clone();
        g2.insert_node(NodeGene { id: first, kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Tanh });
        let second = r.split_node(0, &g2);
        assert_eq!(second, NodeId(4), "a genome that already has node 3 gets a fresh one");
        assert_eq!(r.split_node(5, &g), NodeId(5));
    }
}

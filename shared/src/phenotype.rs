//! A genome compiled once into a flat evaluator, feed-forward or recurrent.
//!
//! Compilation validates the genome, drops nodes that cannot influence an output, orders
//! the rest by a depth-first post-order from the outputs (a function of the genome alone;
//! for a feed-forward genome a topological order) and lays out every node's incoming
//! weights contiguously. [`Network::activate`] then walks two flat arrays and never
//! allocates: the biped calls it at every control step.
//! [`Network::recompile`] does the same into an existing network, reusing its buffers: the
//! workers and the local runs compile genome after genome that way, without allocating;
//! the local runs, whose genomes their own engine bred, skip the check
//! ([`Network::recompile_trusted`]).
//!
//! The two kinds differ only in which values a node reads:
//! - feed-forward: node `k` reads the values computed earlier in the same activation
//!   (its sources come first in the order), so one activation maps inputs to outputs;
//! - recurrent (as neat-python's `RecurrentNetwork`): every computed node reads the inputs
//!   of this activation and the other nodes' values of the *previous* activation, then all
//!   are replaced at once. A path through `h` hidden nodes takes `h + 1` activations; the
//!   values are the network's state, zero after [`Network::reset`], which every task calls
//!   at the start of an episode. Node order therefore does not change a recurrent result.
//!
//! In both, a node's sum starts at its bias and adds `weight * value` gene by gene in
//! innovation order, so a result is bit-identical wherever it is computed.

use crate::activation::Activation;
use crate::genome::{CheckBuffers, Genome, GenomeError, NetworkKind};

/// One computed node: `value[slot] = activation(bias + sum(weights[e] * value[sources[e]]))`
/// over `e` in `first_edge .. first_edge + edge_count`.
#[derive(Debug, Clone, PartialEq)]
pub struct CompiledNode {
    /// The node's id in the genome (for drawings and exports).
    pub node_id: u32,
    /// Index of this node's value in the value buffer.
    pub slot: u32,
    pub bias: f64,
    pub activation: Activation,
    pub first_edge: u32,
    pub edge_count: u32,
}

/// An allocation-free evaluator for one genome. The default is the empty network (no
/// inputs, no outputs): buffers for [`Network::recompile`] to fill.
#[derive(Debug, Clone, Default)]
pub struct Network {
    kind: NetworkKind,
    num_inputs: usize,
    nodes: Vec<CompiledNode>,
    sources: Vec<u32>,
    weights: Vec<f64>,
    output_slots: Vec<u32>,
    values: Vec<f64>,
    /// Recurrent only: this activation's node values, copied into `values` once all are
    /// computed.
    next: Vec<f64>,
    /// [`Network::activate_static_cases`]'s values, slot by slot, each slot's cases
    /// side by side (recurrent: one case's inputs and outputs); kept so that it does not
    /// allocate.
    case_values: Vec<f64>,
    /// Compilation's working memory, kept so that [`Network::recompile`] does not allocate.
    scratch: CompileScratch,
}

/// What compiling needs besides the result: the check's buffers and the walk's.
#[derive(Debug, Clone, Default)]
struct CompileScratch {
    check: CheckBuffers,
    slot_of: Vec<u32>,
    order: Vec<usize>,
    stack: Vec<(usize, u32)>,
}

impl Network {
    /// Compiles a genome, refusing one that breaks an invariant.
    pub fn compile(genome: &Genome) -> Result<Network, GenomeError> {
        let mut network = Network::default();
        network.recompile(genome)?;
        Ok(network)
    }

    /// Compiles `genome` into this network, reusing its allocations: the network
    /// [`Network::compile`] would give, bit for bit, without allocating once the buffers
    /// have grown to the genome's size (a worker or a local run compiles genome after
    /// genome, and for XOR-sized networks the allocations cost as much as the check). On
    /// an error the network has no nodes and no outputs: compile again before use.
    pub fn recompile(&mut self, genome: &Genome) -> Result<(), GenomeError> {
        self.clear();
        genome.validate_into(&mut self.scratch.check)?;
        self.build(genome);
        Ok(())
    }

    /// [`Network::recompile`] for a genome this process's engine bred, without the
    /// genome's check (its operators keep every invariant, property-tested; debug builds
    /// still check and panic): the same network bit for bit. For XOR-sized genomes the
    /// check is a sixth of a local run. A genome from the wire or a file must go through
    /// [`Network::recompile`].
    pub fn recompile_trusted(&mut self, genome: &Genome) {
        self.clear();
        genome.group_trusted_into(&mut self.scratch.check);
        self.build(genome);
    }

    /// Empties the network (no nodes, no outputs) before a compile.
    fn clear(&mut self) {
        self.nodes.clear();
        self.sources.clear();
        self.weights.clear();
        self.output_slots.clear();
        self.num_inputs = 0;
    }

    /// Builds the network from `genome`'s enabled genes grouped by target, which the
    /// scratch's check buffers hold.
    fn build(&mut self, genome: &Genome) {
        let CompileScratch { check, slot_of, order, stack } = &mut self.scratch;
        let (offsets, incoming) = (&check.offsets, &check.sources);
        let n = genome.nodes.len();
        let num_inputs = genome.num_inputs as usize;

        // Depth-first from each output along incoming genes: the post-order lists every
        // node that can influence an output after all of its sources, and nothing else.
        // Marking a node when it is pushed keeps a cycle of a recurrent genome from being
        // walked twice; in a feed-forward genome no node is met while on the stack.
        // A node's slot is `UNSEEN` until it is pushed, `ON_STACK` until it is popped.
        const UNSEEN: u32 = u32::MAX;
        const ON_STACK: u32 = u32::MAX - 1;
        slot_of.clear();
        slot_of.resize(n, UNSEEN);
        for (i, slot) in slot_of.iter_mut().enumerate().take(num_inputs) {
            *slot = i as u32;
        }
        order.clear();
        stack.clear();
        for out in num_inputs..num_inputs + genome.num_outputs as usize {
            if slot_of[out] != UNSEEN {
                continue;
            }
            slot_of[out] = ON_STACK;
            stack.push((out, offsets[out]));
            while let Some(&mut (node, ref mut next)) = stack.last_mut() {
                if *next < offsets[node + 1] {
                    let src = incoming[*next as usize].0 as usize;
                    *next += 1;
                    if slot_of[src] == UNSEEN {
                        slot_of[src] = ON_STACK;
                        stack.push((src, offsets[src]));
                    }
                } else {
                    slot_of[node] = (num_inputs + order.len()) as u32;
                    order.push(node);
                    stack.pop();
                }
            }
        }

        for &i in order.iter() {
            let first_edge = self.sources.len() as u32;
            for &(src, w) in &incoming[offsets[i] as usize..offsets[i + 1] as usize] {
                self.sources.push(slot_of[src as usize]);
                self.weights.push(w);
            }
            let gene = &genome.nodes[i];
            self.nodes.push(CompiledNode {
                node_id: gene.id.0,
                slot: slot_of[i],
                bias: gene.bias,
                activation: gene.activation,
                first_edge,
                edge_count: self.sources.len() as u32 - first_edge,
            });
        }
        self.output_slots.extend((num_inputs..num_inputs + genome.num_outputs as usize).map(|o| slot_of[o]));
        self.kind = genome.network;
        self.num_inputs = num_inputs;
        self.values.clear();
        self.values.resize(num_inputs + order.len(), 0.0);
        self.next.clear();
        if genome.network == NetworkKind::Recurrent {
            self.next.resize(order.len(), 0.0);
        }
    }

    /// Which kind of network this is.
    pub fn kind(&self) -> NetworkKind {
        self.kind
    }

    /// Forgets the state of a recurrent network (every value back to 0); tasks call it at
    /// the start of each episode. A feed-forward network has no state: a no-op in effect.
    pub fn reset(&mut self) {
        self.values.fill(0.0);
    }

    /// Number of inputs the network reads.
    pub fn num_inputs(&self) -> usize {
        self.num_inputs
    }

    /// Number of outputs the network writes.
    pub fn num_outputs(&self) -> usize {
        self.output_slots.len()
    }

    /// The computed nodes in evaluation order (for exports and drawings).
    pub fn nodes(&self) -> &[CompiledNode] {
        &self.nodes
    }

    /// Source slot of every edge, grouped by target node.
    pub fn sources(&self) -> &[u32] {
        &self.sources
    }

    /// Weight of every edge, aligned with [`Network::sources`].
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Value slot of each output, in output order.
    pub fn output_slots(&self) -> &[u32] {
        &self.output_slots
    }

    /// Activation of output `i` (every output is a computed node, connected or not).
    pub fn output_activation(&self, i: usize) -> Activation {
        self.nodes[self.output_slots[i] as usize - self.num_inputs].activation
    }

    /// Computes the outputs from the inputs. Panics if a slice has the wrong length
    /// (a programming error: tasks know their sizes).
    #[inline]
    pub fn activate(&mut self, inputs: &[f64], outputs: &mut [f64]) {
        assert_eq!(inputs.len(), self.num_inputs, "network input count");
        assert_eq!(outputs.len(), self.output_slots.len(), "network output count");
        self.values[..self.num_inputs].copy_from_slice(inputs);
        match self.kind {
            NetworkKind::FeedForward => {
                for node in &self.nodes {
                    let sum = node_sum(node, &self.sources, &self.weights, &self.values);
                    self.values[node.slot as usize] = node.activation.apply(sum);
                }
            }
            NetworkKind::Recurrent => {
                for (node, next) in self.nodes.iter().zip(&mut self.next) {
                    *next = node.activation.apply(node_sum(node, &self.sources, &self.weights, &self.values));
                }
                // Slots of computed nodes follow the inputs in node order.
                self.values[self.num_inputs..].copy_from_slice(&self.next);
            }
        }
        for (out, &slot) in outputs.iter_mut().zip(&self.output_slots) {
            *out = self.values[slot as usize];
        }
    }

    /// [`Network::activate_static`] on `N` inputs at once: `inputs[i][c]` is input `i` of
    /// case `c`, `outputs[o][c]` receives output `o` of case `c`, the same bits as `N`
    /// calls in turn. A feed-forward network computes each node for all cases before the
    /// next node: the cases' exponentials, independent, overlap, where one case's chain
    /// of them waits on each in turn (on XOR the exponential's latency, not its
    /// instructions, was a sixth of a run's time), and [`Activation::apply_lanes`] computes
    /// a node's cases side by side. A recurrent network takes the cases in turn.
    pub fn activate_static_cases<const N: usize>(&mut self, inputs: &[[f64; N]], outputs: &mut [[f64; N]]) {
        assert_eq!(inputs.len(), self.num_inputs, "network input count");
        assert_eq!(outputs.len(), self.output_slots.len(), "network output count");
        if self.kind == NetworkKind::Recurrent {
            // One case's inputs and outputs in the case buffer, taken out while the
            // network activates, so that this path does not allocate either.
            let mut case = std::mem::take(&mut self.case_values);
            case.clear();
            case.resize(inputs.len() + outputs.len(), 0.0);
            let (case_in, case_out) = case.split_at_mut(inputs.len());
            for c in 0..N {
                for (x, input) in case_in.iter_mut().zip(inputs) {
                    *x = input[c];
                }
                self.activate_static(case_in, case_out);
                for (output, y) in outputs.iter_mut().zip(case_out.iter()) {
                    output[c] = *y;
                }
            }
            self.case_values = case;
            return;
        }
        let values = &mut self.case_values;
        values.clear();
        values.resize(self.values.len() * N, 0.0);
        for (slot, input) in inputs.iter().enumerate() {
            values[slot * N..(slot + 1) * N].copy_from_slice(input);
        }
        for node in &self.nodes {
            let start = node.first_edge as usize;
            let end = start + node.edge_count as usize;
            let mut sums = [node.bias; N];
            for (&s, &w) in self.sources[start..end].iter().zip(&self.weights[start..end]) {
                let from = &values[s as usize * N..(s as usize + 1) * N];
                for (sum, v) in sums.iter_mut().zip(from) {
                    *sum += w * v;
                }
            }
            let slot = node.slot as usize;
            values[slot * N..(slot + 1) * N].copy_from_slice(&node.activation.apply_lanes(sums));
        }
        for (output, &slot) in outputs.iter_mut().zip(&self.output_slots) {
            output.copy_from_slice(&values[slot as usize * N..(slot as usize + 1) * N]);
        }
    }

    /// The outputs for a static input (a task with no time, such as XOR): a feed-forward
    /// network is activated once; a recurrent one is reset and activated once per computed
    /// node, enough for a signal to cross every acyclic path, so on an acyclic genome both
    /// kinds give the same outputs.
    pub fn activate_static(&mut self, inputs: &[f64], outputs: &mut [f64]) {
        match self.kind {
            NetworkKind::FeedForward => self.activate(inputs, outputs),
            NetworkKind::Recurrent => {
                self.reset();
                for _ in 0..self.nodes.len().max(1) {
                    self.activate(inputs, outputs);
                }
            }
        }
    }
}

/// `bias + sum(weight * value)` over a node's genes, in gene order.
#[inline]
fn node_sum(node: &CompiledNode, sources: &[u32], weights: &[f64], values: &[f64]) -> f64 {
    let start = node.first_edge as usize;
    let end = start + node.edge_count as usize;
    let mut sum = node.bias;
    for (&s, &w) in sources[start..end].iter().zip(&weights[start..end]) {
        sum += w * values[s as usize];
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::genome::{ConnectionGene, NodeGene, NodeId, NodeKind};

    fn conn(innovation: u64, a: u32, b: u32, weight: f64) -> ConnectionGene {
        ConnectionGene { innovation, input: NodeId(a), output: NodeId(b), weight, enabled: true }
    }

    #[test]
    fn hand_computed_network() {
        // in0, in1 -> hidden 3 -> out 2, plus in1 -> out 2 directly.
        let mut g = Genome::empty(2, 1, Activation::Identity);
        g.insert_node(NodeGene { id: NodeId(3), kind: NodeKind::Hidden, bias: 0.5, activation: Activation::Relu });
        g.insert_connection(conn(0, 0, 3, 2.0));
        g.insert_connection(conn(1, 1, 3, -1.0));
        g.insert_connection(conn(2, 3, 2, 3.0));
        g.insert_connection(conn(3, 1, 2, 0.25));
        let mut net = Network::compile(&g).unwrap();
        let mut out = [0.0];
        net.activate(&[1.0, 2.0], &mut out);
        // hidden = relu(0.5 + 2 - 2) = 0.5; out = 3 * 0.5 + 0.25 * 2 = 2.0
        assert_eq!(out[0], 2.0);
        net.activate(&[0.0, 4.0], &mut out);
        // hidden = relu(0.5 - 4) = 0; out = 1.0
        assert_eq!(out[0], 1.0);
        assert_eq!(net.output_activation(0), Activation::Identity);
    }

    #[test]
    #[cfg(debug_assertions)]
    #[should_panic(expected = "a trusted genome breaks an invariant")]
    fn a_debug_build_still_checks_a_trusted_genome() {
        let mut g = Genome::empty(1, 1, Activation::Identity);
        g.insert_connection(conn(0, 0, 1, f64::NAN));
        Network::default().recompile_trusted(&g);
    }

    #[test]
    fn disabled_genes_and_dead_ends_are_ignored() {
        let mut g = Genome::empty(1, 1, Activation::Identity);
        g.insert_node(NodeGene { id: NodeId(2), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Identity });
        g.insert_connection(conn(0, 0, 1, 1.0));
        let mut disabled = conn(1, 0, 2, 5.0);
        disabled.enabled = false;
        g.insert_connection(disabled);
        let net = Network::compile(&g).unwrap();
        assert_eq!(net.nodes().len(), 1, "the hidden node reaches no output");
    }

    #[test]
    fn unconnected_output_is_activation_of_bias() {
        let mut g = Genome::empty(2, 1, Activation::TwoTanh);
        g.nodes[2].bias = 0.0;
        let mut net = Network::compile(&g).unwrap();
        let mut out = [9.0];
        net.activate(&[1.0, 1.0], &mut out);
        assert_eq!(out[0], 0.0, "the reference: a node with no input is 0");
    }

    #[test]
    fn a_recurrent_network_reads_the_previous_activation() {
        // in0 -> hidden 2 -> out 1, and a self loop on hidden 2 (weight 0.5).
        let mut g = Genome::empty(1, 1, Activation::Identity);
        g.network = NetworkKind::Recurrent;
        g.insert_node(NodeGene { id: NodeId(2), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Identity });
        g.insert_connection(conn(0, 0, 2, 1.0));
        g.insert_connection(conn(1, 2, 1, 2.0));
        g.insert_connection(conn(2, 2, 2, 0.5));
        let mut net = Network::compile(&g).unwrap();
        let mut out = [0.0];
        let mut seen = Vec::new();
        for _ in 0..4 {
            net.activate(&[1.0], &mut out);
            seen.push(out[0]);
        }
        // h: 1, 1.5, 1.75, ...; out reads the previous h: 0, 2, 3, 3.5.
        assert_eq!(seen, [0.0, 2.0, 3.0, 3.5]);
        net.reset();
        net.activate(&[1.0], &mut out);
        assert_eq!(out[0], 0.0, "reset forgets the state");
    }

    #[test]
    fn a_static_activation_of_an_acyclic_recurrent_genome_equals_the_feed_forward_one() {
        let mut g = Genome::empty(2, 1, Activation::Sigmoid);
        for id in [3, 4] {
            g.insert_node(NodeGene { id: NodeId(id), kind: NodeKind::Hidden, bias: 0.1, activation: Activation::Tanh });
        }
        for (i, (a, b, w)) in [(0, 3, 1.5), (1, 3, -0.7), (3, 4, 2.0), (4, 2, 1.1), (1, 2, 0.3)].into_iter().enumerate()
        {
            g.insert_connection(conn(i as u64, a, b, w));
        }
        let mut ff = Network::compile(&g).unwrap();
        g.network = NetworkKind::Recurrent;
        let mut rec = Network::compile(&g).unwrap();
        for inputs in [[0.0, 1.0], [1.0, 1.0], [-2.0, 0.5]] {
            let (mut a, mut b) = ([0.0], [0.0]);
            ff.activate_static(&inputs, &mut a);
            rec.activate_static(&inputs, &mut b);
            assert_eq!(a, b);
        }
    }

    #[test]
    fn corrupt_genome_is_refused() {
        let mut g = Genome::empty(1, 1, Activation::Identity);
        g.insert_connection(conn(0, 0, 7, 1.0));
        assert!(Network::compile(&g).is_err());
    }
}

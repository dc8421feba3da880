//! Genes and the structural invariants every genome keeps.
//!
//! A genome lists its node genes sorted by id and its connection genes sorted by
//! innovation number. Node ids `0..num_inputs` are the inputs, the next `num_outputs`
//! ids the outputs, anything above is hidden. The invariants checked by
//! [`Genome::validate`] are the ones every operator must keep: no dangling reference and
//! no duplicate (parallel) gene, no gene into an input; a feed-forward genome also has
//! no self loop, no gene leaving an output and an acyclic graph of enabled genes, while a
//! recurrent one ([`NetworkKind::Recurrent`]) may hold all three.
//! Workers call `validate` on every genome they receive, so a corrupt genome is a
//! clear error instead of a hung or wrong evaluation.

use crate::activation::Activation;
use serde::{Deserialize, Serialize};

/// A node's id, stable across every genome of an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct NodeId(pub u32);

impl std::fmt::Display for NodeId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// What a node is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeKind {
    /// Set from the task's observation; never the target of a connection.
    Input,
    /// Read by the task as an action; never the source of a connection.
    Output,
    /// Added by structural mutation.
    Hidden,
}

/// How a genome's network is evaluated (see `phenotype` for the exact arithmetic).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetworkKind {
    /// Acyclic: every node is computed once per activation, after all of its sources.
    #[default]
    FeedForward,
    /// Cycles and self loops allowed: every node is computed once per activation from the
    /// previous activation's values; the state lives in the network until it is reset.
    Recurrent,
}

impl NetworkKind {
    /// The name used in configs and files (`feed_forward`, `recurrent`).
    pub fn name(self) -> &'static str {
        match self {
            NetworkKind::FeedForward => "feed_forward",
            NetworkKind::Recurrent => "recurrent",
        }
    }

    fn is_feed_forward(&self) -> bool {
        *self == NetworkKind::FeedForward
    }
}

/// A node gene. Inputs ignore `bias` and `activation`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeGene {
    pub id: NodeId,
    pub kind: NodeKind,
    pub bias: f64,
    pub activation: Activation,
}

/// A connection gene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConnectionGene {
    /// Historical marking: equal in every genome for the same `(input, output)` pair.
    pub innovation: u64,
    pub input: NodeId,
    pub output: NodeId,
    pub weight: f64,
    pub enabled: bool,
}

/// A genome: the genotype of one network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Genome {
    pub num_inputs: u32,
    pub num_outputs: u32,
    /// Sorted by id, strictly.
    pub nodes: Vec<NodeGene>,
    /// Sorted by innovation, strictly.
    pub connections: Vec<ConnectionGene>,
    /// Which invariants hold and how the network is evaluated. Absent in files of
    /// feed-forward genomes, so those read and write exactly as before recurrent networks.
    #[serde(default, skip_serializing_if = "NetworkKind::is_feed_forward")]
    pub network: NetworkKind,
}

/// Why a genome is not well formed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenomeError {
    #[error("genome has {found} input/output nodes, expected {inputs} inputs and {outputs} outputs")]
    Layout { inputs: u32, outputs: u32, found: usize },
    #[error("nodes[{index}]: {problem}")]
    BadNode { index: usize, problem: String },
    #[error("connections[{index}] (innovation {innovation}): {problem}")]
    BadConnection { index: usize, innovation: u64, problem: String },
    #[error("enabled connections form a cycle through node {0} (allowed only in a recurrent genome)")]
    Cycle(NodeId),
}

/// A genome's enabled genes grouped by target, in node-index space: `(offsets, sources)`,
/// the sources of node `i` (index, weight) being `sources[offsets[i]..offsets[i + 1]]`.
pub type Incoming = (Vec<u32>, Vec<(u32, f64)>);

/// Buffers for checking genomes one after another ([`Genome::validate_into`]): every
/// allocation is reused by the next genome, and after a successful check the two public
/// arrays hold the genome's enabled genes grouped by target, as [`Incoming`] does.
#[derive(Debug, Clone, Default)]
pub struct CheckBuffers {
    /// Node `i`'s genes are `sources[offsets[i]..offsets[i + 1]]`.
    pub offsets: Vec<u32>,
    /// (source node index, weight) of each enabled gene, grouped by target, in gene order.
    pub sources: Vec<(u32, f64)>,
    ends: Vec<u64>,
    cycle_state: Vec<u8>,
    cycle_stack: Vec<(u32, u32)>,
}

impl Genome {
    /// A genome with only input and output nodes and no connection.
    pub fn empty(num_inputs: u32, num_outputs: u32, output_activation: Activation) -> Genome {
        let mut nodes = Vec::with_capacity((num_inputs + num_outputs) as usize);
        for i in 0..num_inputs {
            nodes.push(NodeGene { id: NodeId(i), kind: NodeKind::Input, bias: 0.0, activation: Activation::Identity });
        }
        for o in 0..num_outputs {
            nodes.push(NodeGene {
                id: NodeId(num_inputs + o),
                kind: NodeKind::Output,
                bias: 0.0,
                activation: output_activation,
            });
        }
        Genome { num_inputs, num_outputs, nodes, connections: Vec::new(), network: NetworkKind::FeedForward }
    }

    /// Ids of the output nodes.
    pub fn output_ids(&self) -> impl Iterator<Item = NodeId> + use<> {
        let start = self.num_inputs;
        (start..start + self.num_outputs).map(NodeId)
    }

    /// Index of a node gene by id.
    pub fn node_index(&self, id: NodeId) -> Option<usize> {
        self.nodes.binary_search_by_key(&id, |n| n.id).ok()
    }

    /// The node gene with this id.
    pub fn node(&self, id: NodeId) -> Option<&NodeGene> {
        self.node_index(id).map(|i| &self.nodes[i])
    }

    /// Index of the connection gene with this innovation number.
    pub fn connection_index(&self, innovation: u64) -> Option<usize> {
        self.connections.binary_search_by_key(&innovation, |c| c.innovation).ok()
    }

    /// Whether any gene (enabled or not) links `input` to `output`.
    pub fn has_connection(&self, input: NodeId, output: NodeId) -> bool {
        self.connections.iter().any(|c| c.input == input && c.output == output)
    }

    /// Number of hidden nodes.
    pub fn hidden_count(&self) -> usize {
        self.nodes.iter().filter(|n| n.kind == NodeKind::Hidden).count()
    }

    /// Number of enabled connection genes.
    pub fn enabled_count(&self) -> usize {
        self.connections.iter().filter(|c| c.enabled).count()
    }

    /// Whether enabling a connection `from -> to` would close a cycle of enabled genes,
    /// i.e. whether `from` is reachable from `to` (or they are the same node).
    pub fn creates_cycle(&self, from: NodeId, to: NodeId) -> bool {
        if from == to {
            return true;
        }
        let mut stack = vec![to];
        let mut seen = vec![to];
        while let Some(node) = stack.pop() {
            for c in self.connections.iter().filter(|c| c.enabled && c.input == node) {
                if c.output == from {
                    return true;
                }
                if !seen.contains(&c.output) {
                    seen.push(c.output);
                    stack.push(c.output);
                }
            }
        }
        false
    }

    /// Whether enabling a gene `from -> to` would break this genome's invariants by closing
    /// a cycle: never for a recurrent genome, [`Genome::creates_cycle`] for a feed-forward one.
    pub fn forbids_cycle(&self, from: NodeId, to: NodeId) -> bool {
        self.network == NetworkKind::FeedForward && self.creates_cycle(from, to)
    }

    /// Inserts a connection gene, keeping innovation order. The caller guarantees the
    /// invariants (the mutation operators check them before calling).
    pub fn insert_connection(&mut self, gene: ConnectionGene) {
        let at = self.connections.partition_point(|c| c.innovation < gene.innovation);
        debug_assert!(self.connections.get(at).is_none_or(|c| c.innovation != gene.innovation));
        self.connections.insert(at, gene);
    }

    /// Inserts a node gene, keeping id order.
    pub fn insert_node(&mut self, gene: NodeGene) {
        let at = self.nodes.partition_point(|n| n.id < gene.id);
        debug_assert!(self.nodes.get(at).is_none_or(|n| n.id != gene.id));
        self.nodes.insert(at, gene);
    }

    /// Removes a hidden node and every connection gene touching it.
    /// Returns false (and changes nothing) if the node is absent or not hidden.
    pub fn remove_hidden_node(&mut self, id: NodeId) -> bool {
        match self.node_index(id) {
            Some(i) if self.nodes[i].kind == NodeKind::Hidden => {
                self.nodes.remove(i);
                self.connections.retain(|c| c.input != id && c.output != id);
                true
            }
            _ => false,
        }
    }

    /// Checks every structural invariant. `Ok` means the genome can be compiled and
    /// evaluated safely.
    pub fn validate(&self) -> Result<(), GenomeError> {
        self.validated_incoming().map(drop)
    }

    /// [`Genome::validate`], returning on success the enabled genes grouped by target
    /// ([`Incoming`]): compiling a genome needs both, and the cycle check of a feed-forward
    /// genome reads the same lists, so they are built once. Every gene's endpoints are
    /// looked up once; workers compile every genome they receive, and for small networks
    /// (XOR's) this check costs as much as the evaluation.
    pub fn validated_incoming(&self) -> Result<Incoming, GenomeError> {
        let mut buffers = CheckBuffers::default();
        self.validate_into(&mut buffers)?;
        Ok((buffers.offsets, buffers.sources))
    }

    /// [`Genome::validated_incoming`] into reused buffers: the same checks, errors and
    /// grouping, without allocating once the buffers have grown to the genome's size.
    pub fn validate_into(&self, buffers: &mut CheckBuffers) -> Result<(), GenomeError> {
        self.check_nodes()?;
        self.group_enabled::<true>(buffers)?;
        let CheckBuffers { offsets, sources, ends, cycle_state, cycle_stack } = buffers;
        ends.sort_unstable();
        if let Some(pair) = ends.windows(2).find(|w| w[0] == w[1]) {
            return Err(self.duplicate_error(pair[0]));
        }
        if self.network == NetworkKind::FeedForward
            && let Some(node) = self.find_cycle(offsets, sources, cycle_state, cycle_stack)
        {
            return Err(GenomeError::Cycle(node));
        }
        Ok(())
    }

    /// The grouping of [`Genome::validate_into`] without its checks, for a genome this
    /// process's engine bred: its operators keep every invariant (property-tested), and
    /// for XOR-sized genomes the checks cost a sixth of a run. Debug builds still check.
    /// A genome from the wire or a file must go through [`Genome::validate_into`].
    pub(crate) fn group_trusted_into(&self, buffers: &mut CheckBuffers) {
        debug_assert_eq!(self.validate(), Ok(()), "a trusted genome breaks an invariant");
        // Without the checks only a gene naming a missing node fails, which the engine
        // never breeds; failing loudly costs one branch.
        self.group_enabled::<false>(buffers).expect("a trusted genome's genes name its nodes");
    }

    /// Groups the enabled genes by target into `buffers.offsets` and `buffers.sources`
    /// and leaves each gene's endpoints in `buffers.ends`; with `CHECK`, refuses the
    /// first gene that breaks a per-gene invariant. The node genes must be well formed.
    /// `CHECK` is a constant so that the trusted grouping is compiled without the checks.
    fn group_enabled<const CHECK: bool>(&self, buffers: &mut CheckBuffers) -> Result<(), GenomeError> {
        let n = self.nodes.len();
        // The node genes are well formed (`check_nodes` passed, or the genome is trusted):
        // inputs and outputs sit at the index of their id.
        let io = (self.num_inputs + self.num_outputs) as usize;
        let index_of = |id: NodeId| match id.0 as usize {
            i if i < io => Some(i),
            _ => self.nodes[io..].binary_search_by_key(&id, |n| n.id).ok().map(|i| i + io),
        };
        // Per gene, its endpoints' node indices as one key `from << 32 | to`: the grouping
        // below reads them in gene order, the duplicate check then sorts them.
        let CheckBuffers { offsets, sources, ends, .. } = buffers;
        ends.clear();
        // `offsets[i]`: first the number of enabled genes into node `i`.
        offsets.clear();
        offsets.resize(n + 1, 0);
        for (index, c) in self.connections.iter().enumerate() {
            let bad = |problem: String| Err(GenomeError::BadConnection { index, innovation: c.innovation, problem });
            if CHECK && index > 0 && self.connections[index - 1].innovation >= c.innovation {
                return bad("innovation numbers not strictly increasing".into());
            }
            let (Some(a), Some(b)) = (index_of(c.input), index_of(c.output)) else {
                return bad(format!("refers to a missing node ({} -> {})", c.input, c.output));
            };
            if CHECK {
                self.check_gene(index, a, b)?;
            }
            ends.push((a as u64) << 32 | b as u64);
            offsets[b] += u32::from(c.enabled);
        }
        // Counting sort by target, stable: prefix sums make `offsets[i]` the end of node
        // `i`'s group; walking the genes backwards and stepping each end down leaves it at
        // the group's start, with the genes in innovation order.
        for i in 1..n {
            offsets[i] += offsets[i - 1];
        }
        let total = if n > 0 { offsets[n - 1] } else { 0 };
        offsets[n] = total;
        sources.clear();
        sources.resize(total as usize, (0, 0.0));
        for (c, &key) in self.connections.iter().zip(ends.iter()).rev().filter(|(c, _)| c.enabled) {
            let end = &mut offsets[(key & u64::from(u32::MAX)) as usize];
            *end -= 1;
            sources[*end as usize] = ((key >> 32) as u32, c.weight);
        }
        Ok(())
    }

    /// The invariants of gene `index` past its innovation order and its endpoints' being
    /// there (the nodes at indices `a` and `b`).
    fn check_gene(&self, index: usize, a: usize, b: usize) -> Result<(), GenomeError> {
        let c = &self.connections[index];
        let bad = |problem: String| Err(GenomeError::BadConnection { index, innovation: c.innovation, problem });
        let feed_forward = self.network == NetworkKind::FeedForward;
        if self.nodes[a].kind == NodeKind::Output && feed_forward {
            return bad(format!("starts at output node {} (allowed only in a recurrent genome)", c.input));
        }
        if self.nodes[b].kind == NodeKind::Input {
            return bad(format!("ends at input node {}", c.output));
        }
        if a == b && feed_forward {
            return bad(format!("self loop on node {} (allowed only in a recurrent genome)", c.input));
        }
        if !c.weight.is_finite() {
            return bad(format!("non-finite weight {}", c.weight));
        }
        Ok(())
    }

    /// The error for the genes that link the node indices of `key` (`from << 32 | to`):
    /// named at the second of them.
    fn duplicate_error(&self, key: u64) -> GenomeError {
        let (from, to) = (self.nodes[(key >> 32) as usize].id, self.nodes[(key & u64::from(u32::MAX)) as usize].id);
        let index = self
            .connections
            .iter()
            .enumerate()
            .filter(|(_, c)| (c.input, c.output) == (from, to))
            .nth(1)
            .expect("a duplicated key comes from two genes")
            .0;
        GenomeError::BadConnection {
            index,
            innovation: self.connections[index].innovation,
            problem: format!("duplicates an earlier gene {from} -> {to}"),
        }
    }

    /// The invariants of the node genes.
    fn check_nodes(&self) -> Result<(), GenomeError> {
        let io = (self.num_inputs + self.num_outputs) as usize;
        let io_found = self.nodes.iter().filter(|n| n.kind != NodeKind::Hidden).count();
        if self.nodes.len() < io || io_found != io {
            return Err(GenomeError::Layout { inputs: self.num_inputs, outputs: self.num_outputs, found: io_found });
        }
        for (index, node) in self.nodes.iter().enumerate() {
            let bad = |problem: String| Err(GenomeError::BadNode { index, problem });
            let expected_kind = if node.id.0 < self.num_inputs {
                NodeKind::Input
            } else if (node.id.0 as usize) < io {
                NodeKind::Output
            } else {
                NodeKind::Hidden
            };
            if index < io && node.id.0 as usize != index {
                return bad(format!("expected node id {index}, found {}", node.id));
            }
            if index > 0 && self.nodes[index - 1].id >= node.id {
                return bad(format!("node ids not strictly increasing at id {}", node.id));
            }
            if node.kind != expected_kind {
                return bad(format!("node {} has kind {:?}, expected {:?}", node.id, node.kind, expected_kind));
            }
            if !node.bias.is_finite() {
                return bad(format!("node {} has a non-finite bias {}", node.id, node.bias));
            }
        }
        Ok(())
    }

    /// A node on a cycle of enabled connections (given as [`Incoming`]'s arrays), if there
    /// is one (iterative DFS on the reused `state` and `stack`).
    fn find_cycle(
        &self,
        offsets: &[u32],
        sources: &[(u32, f64)],
        state: &mut Vec<u8>,
        stack: &mut Vec<(u32, u32)>,
    ) -> Option<NodeId> {
        let n = self.nodes.len();
        // 0: unvisited, 1: on the DFS stack, 2: done.
        state.clear();
        state.resize(n, 0);
        stack.clear();
        for root in 0..n {
            if state[root] != 0 {
                continue;
            }
            state[root] = 1;
            stack.push((root as u32, offsets[root]));
            while let Some(&mut (node, ref mut next)) = stack.last_mut() {
                if *next < offsets[node as usize + 1] {
                    let (src, _) = sources[*next as usize];
                    *next += 1;
                    match state[src as usize] {
                        0 => {
                            state[src as usize] = 1;
                            stack.push((src, offsets[src as usize]));
                        }
                        1 => return Some(self.nodes[src as usize].id),
                        _ => {}
                    }
                } else {
                    state[node as usize] = 2;
                    stack.pop();
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conn(innovation: u64, a: u32, b: u32) -> ConnectionGene {
        ConnectionGene { innovation, input: NodeId(a), output: NodeId(b), weight: 0.5, enabled: true }
    }

    fn with_hidden() -> Genome {
        // 2 inputs (0, 1), 1 output (2), hidden 3.
        let mut g = Genome::empty(2, 1, Activation::Sigmoid);
        g.insert_node(NodeGene { id: NodeId(3), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Tanh });
        g.insert_connection(conn(0, 0, 3));
        g.insert_connection(conn(1, 3, 2));
        g.insert_connection(conn(2, 1, 2));
        g
    }

    #[test]
    fn valid_genome_passes() {
        assert_eq!(with_hidden().validate(), Ok(()));
    }

    #[test]
    fn cycle_detection() {
        let mut g = with_hidden();
        g.insert_node(NodeGene { id: NodeId(4), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Tanh });
        g.insert_connection(conn(3, 3, 4));
        assert!(g.creates_cycle(NodeId(4), NodeId(3)));
        assert!(!g.creates_cycle(NodeId(0), NodeId(4)));
        assert!(g.creates_cycle(NodeId(3), NodeId(3)));
        g.insert_connection(conn(4, 4, 3));
        assert!(matches!(g.validate(), Err(GenomeError::Cycle(_))));
        // A disabled gene does not close the cycle.
        let last = g.connections.len() - 1;
        g.connections[last].enabled = false;
        assert_eq!(g.validate(), Ok(()));
    }

    #[test]
    fn a_recurrent_genome_may_hold_cycles_and_self_loops() {
        let mut g = with_hidden();
        g.insert_node(NodeGene { id: NodeId(4), kind: NodeKind::Hidden, bias: 0.0, activation: Activation::Tanh });
        // A self loop on 3 and a cycle 3 -> 4 -> 3.
        g.insert_connection(conn(3, 3, 3));
        g.insert_connection(conn(4, 3, 4));
        g.insert_connection(conn(5, 4, 3));
        assert!(g.validate().unwrap_err().to_string().contains("self loop"));
        assert!(g.forbids_cycle(NodeId(3), NodeId(3)) && g.forbids_cycle(NodeId(4), NodeId(3)));
        g.network = NetworkKind::Recurrent;
        assert_eq!(g.validate(), Ok(()));
        assert!(!g.forbids_cycle(NodeId(3), NodeId(3)) && !g.forbids_cycle(NodeId(4), NodeId(3)));
        // An output may feed back too (to a hidden node, or to itself), only when recurrent.
        let mut fed_back = g.clone();
        fed_back.insert_connection(conn(6, 2, 3));
        fed_back.insert_connection(conn(7, 2, 2));
        assert_eq!(fed_back.validate(), Ok(()));
        let mut ff = with_hidden();
        ff.insert_connection(conn(6, 2, 3));
        assert!(ff.validate().unwrap_err().to_string().contains("starts at output"));
        // The kind is written only when it is not the default.
        let json = serde_json::to_string(&g).unwrap();
        assert!(json.contains(r#""network":"recurrent""#), "{json}");
        assert_eq!(serde_json::from_str::<Genome>(&json).unwrap(), g);
        let ff = serde_json::to_string(&with_hidden()).unwrap();
        assert!(!ff.contains("network"), "{ff}");
    }

    #[test]
    fn corrupt_genomes_are_named() {
        let mut g = with_hidden();
        g.connections[0].output = NodeId(9);
        let err = g.validate().unwrap_err().to_string();
        assert!(err.contains("connections[0]") && err.contains("missing node"), "{err}");

        // A duplicate is named at its second gene, a disabled one included.
        let mut g = with_hidden();
        g.insert_connection(conn(7, 0, 3));
        g.connections[3].enabled = false;
        assert_eq!(
            g.validate().unwrap_err().to_string(),
            "connections[3] (innovation 7): duplicates an earlier gene 0 -> 3"
        );

        let mut g = with_hidden();
        g.connections[1].weight = f64::NAN;
        assert!(g.validate().unwrap_err().to_string().contains("non-finite weight"));

        let mut g = with_hidden();
        g.insert_connection(conn(8, 2, 3));
        assert!(g.validate().unwrap_err().to_string().contains("starts at output"));

        let mut g = with_hidden();
        g.nodes.remove(2);
        assert!(matches!(g.validate(), Err(GenomeError::Layout { .. })));
    }

    #[test]
    fn enabled_genes_are_grouped_by_target_in_innovation_order() {
        let mut g = with_hidden();
        g.insert_connection(conn(5, 0, 2));
        g.connections[2].enabled = false; // innovation 2: 1 -> 2
        let (offsets, sources) = g.validated_incoming().unwrap();
        assert_eq!(offsets, [0, 0, 0, 2, 3]);
        // Node 2 (index 2) reads 3 (innovation 1) then 0 (innovation 5); node 3 reads 0.
        assert_eq!(sources, [(3, 0.5), (0, 0.5), (0, 0.5)]);
    }

    #[test]
    fn removing_a_node_removes_its_genes() {
        let mut g = with_hidden();
        assert!(!g.remove_hidden_node(NodeId(0)));
        assert!(g.remove_hidden_node(NodeId(3)));
        assert_eq!(g.connections.len(), 1);
        assert_eq!(g.validate(), Ok(()));
    }
}

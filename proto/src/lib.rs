//! neatwalk's gRPC API, generated from `neatwalk/v1/neatwalk.proto`, and the conversions
//! between its genome messages and the engine's genomes.
//!
//! | item | what |
//! |---|---|
//! | [`v1`] | the generated messages, clients and servers |
//! | [`FILE_DESCRIPTOR_SET`] | the descriptor set served by gRPC reflection |
//! | [`genome_to_proto`], [`genome_from_proto`] | genome conversions |
//! | [`channel`] | reaching a coordinator, plainly or over TLS with a private CA |

#[allow(clippy::all, missing_docs)]
pub mod v1 {
    tonic::include_proto!("neatwalk.v1");
}

pub mod channel;

/// The encoded descriptor set of the API, for tonic-reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("neatwalk_descriptor");

use neatwalk_shared::{Activation, ConnectionGene, Genome, NetworkKind, NodeGene, NodeId, NodeKind};

/// An engine genome as a message.
pub fn genome_to_proto(g: &Genome) -> v1::Genome {
    v1::Genome {
        num_inputs: g.num_inputs,
        num_outputs: g.num_outputs,
        nodes: g
            .nodes
            .iter()
            .map(|n| v1::NodeGene {
                id: n.id.0,
                kind: match n.kind {
                    NodeKind::Input => v1::NodeKind::Input,
                    NodeKind::Output => v1::NodeKind::Output,
                    NodeKind::Hidden => v1::NodeKind::Hidden,
                } as i32,
                bias: n.bias,
                activation: n.activation.name().to_string(),
            })
            .collect(),
        connections: g
            .connections
            .iter()
            .map(|c| v1::ConnectionGene {
                innovation: c.innovation,
                input: c.input.0,
                output: c.output.0,
                weight: c.weight,
                enabled: c.enabled,
            })
            .collect(),
        network: match g.network {
            NetworkKind::FeedForward => v1::NetworkKind::FeedForward,
            NetworkKind::Recurrent => v1::NetworkKind::Recurrent,
        } as i32,
    }
}

/// A message as an engine genome; the result is validated (a corrupt genome is an error
/// naming the gene, never a panic later).
pub fn genome_from_proto(g: &v1::Genome) -> Result<Genome, String> {
    let mut nodes = Vec::with_capacity(g.nodes.len());
    for (i, n) in g.nodes.iter().enumerate() {
        let kind = match v1::NodeKind::try_from(n.kind) {
            Ok(v1::NodeKind::Input) => NodeKind::Input,
            Ok(v1::NodeKind::Output) => NodeKind::Output,
            Ok(v1::NodeKind::Hidden) => NodeKind::Hidden,
            _ => return Err(format!("nodes[{i}].kind: unknown node kind {}", n.kind)),
        };
        let activation = Activation::ALL
            .into_iter()
            .find(|a| a.name() == n.activation)
            .ok_or_else(|| format!("nodes[{i}].activation: unknown activation {:?}", n.activation))?;
        nodes.push(NodeGene { id: NodeId(n.id), kind, bias: n.bias, activation });
    }
    let connections = g
        .connections
        .iter()
        .map(|c| ConnectionGene {
            innovation: c.innovation,
            input: NodeId(c.input),
            output: NodeId(c.output),
            weight: c.weight,
            enabled: c.enabled,
        })
        .collect();
    let network = match v1::NetworkKind::try_from(g.network) {
        Ok(v1::NetworkKind::FeedForward) => NetworkKind::FeedForward,
        Ok(v1::NetworkKind::Recurrent) => NetworkKind::Recurrent,
        Err(_) => return Err(format!("network: unknown network kind {}", g.network)),
    };
    let genome = Genome { num_inputs: g.num_inputs, num_outputs: g.num_outputs, nodes, connections, network };
    genome.validate().map_err(|e| e.to_string())?;
    Ok(genome)
}

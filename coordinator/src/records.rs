//! The records a run leaves behind, one serde type each, written and read by this module's
//! types only: the store keeps them as JSON, the results folder writes them as CSV and
//! JSON, the gRPC edge converts them to its messages.

use neatwalk_shared::{Evaluation, Genome};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Statistics of one finished generation: a row of `stats.csv`, the store's stats JSON,
/// and (at the gRPC edge) a `GenerationStats` message.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct GenerationRecord {
    pub generation: u64,
    /// Genomes evaluated.
    pub evaluations: u64,
    pub min_fitness: f64,
    pub mean_fitness: f64,
    pub median_fitness: f64,
    pub max_fitness: f64,
    /// Number of species.
    pub species: u32,
    /// Members of each species, in species order.
    pub species_sizes: Vec<u32>,
    /// Id of each species, aligned with `species_sizes`.
    pub species_ids: Vec<u64>,
    pub best_hidden_nodes: u32,
    pub best_enabled_connections: u32,
    pub mean_hidden_nodes: f64,
    pub mean_enabled_connections: f64,
    /// Genomes per second of wall time in this generation.
    pub evaluations_per_second: f64,
    /// Wall time of the generation (ms).
    pub wall_ms: f64,
    /// The task metrics of the generation's best genome (aggregated over its episodes).
    pub best_metrics: BTreeMap<String, f64>,
    pub best_genome_id: u64,
}

/// The best genome of a generation: `best/gen-NNNN.json` and `best.json`, the format
/// `worker replay`, `coordinator export` and `coordinator evaluate` read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestRecord {
    pub experiment_id: String,
    pub task: String,
    pub generation: u64,
    pub genome_id: u64,
    pub fitness: f64,
    pub metrics: BTreeMap<String, f64>,
    pub genome: Genome,
    /// Each episode's evaluation, in episode order, when the genome had more than one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub episodes: Vec<Evaluation>,
}

impl BestRecord {
    /// Reads a genome file: a `BestRecord`, or a bare genome (fitness and ids then zero).
    pub fn read_genome(text: &str) -> Result<Genome, String> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        let genome = value.get("genome").cloned().unwrap_or(value);
        serde_json::from_value(genome).map_err(|e| format!("not a genome file: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_and_old_rows_read() {
        let r = GenerationRecord {
            generation: 3,
            max_fitness: 0.1 + 0.2,
            best_metrics: [("distance".to_string(), 1.5)].into(),
            ..GenerationRecord::default()
        };
        let json = serde_json::to_string(&r).unwrap();
        assert_eq!(serde_json::from_str::<GenerationRecord>(&json).unwrap(), r);
        // A row written before species_ids existed still reads.
        let old: GenerationRecord = serde_json::from_str(r#"{"generation":2,"max_fitness":1.0}"#).unwrap();
        assert_eq!((old.generation, old.max_fitness, old.species_ids.len()), (2, 1.0, 0));
    }

    #[test]
    fn a_genome_file_is_a_record_or_a_bare_genome() {
        let genome = Genome::empty(2, 1, neatwalk_shared::Activation::Sigmoid);
        let record = BestRecord {
            experiment_id: "e".into(),
            task: "xor".into(),
            generation: 0,
            genome_id: 4,
            fitness: 1.0,
            metrics: BTreeMap::new(),
            genome: genome.clone(),
            episodes: Vec::new(),
        };
        assert_eq!(BestRecord::read_genome(&serde_json::to_string(&record).unwrap()).unwrap(), genome);
        assert_eq!(BestRecord::read_genome(&serde_json::to_string(&genome).unwrap()).unwrap(), genome);
        assert!(BestRecord::read_genome("{}").unwrap_err().contains("not a genome"));
    }
}

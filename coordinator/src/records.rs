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

/// A row of `stats.csv`: a [`GenerationRecord`] without its species lists, and the best
/// genome's task metrics as columns `best_<metric>` (empty when the task has no such
/// metric; with several episodes per genome, `fell` is the share that fell and the spread
/// of distance and seconds survived follows). Written and read with the `csv` crate by
/// [`StatsRow::write_all`] and [`StatsRow::read_all`] only; a column missing from an older
/// file reads as its default.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct StatsRow {
    pub generation: u64,
    pub evaluations: u64,
    pub min_fitness: f64,
    pub mean_fitness: f64,
    pub median_fitness: f64,
    pub max_fitness: f64,
    pub species: u32,
    pub best_hidden_nodes: u32,
    pub best_enabled_connections: u32,
    pub mean_hidden_nodes: f64,
    pub mean_enabled_connections: f64,
    /// Rounded to 0.1.
    pub evaluations_per_second: f64,
    /// Rounded to 0.001 ms; NaN (unknown) when an older file has no such column.
    #[serde(default = "unknown")]
    pub wall_ms: f64,
    pub best_distance: Option<f64>,
    pub best_steps_survived: Option<f64>,
    pub best_fell: Option<f64>,
    pub best_mean_abs_pitch: Option<f64>,
    pub best_steps_right: Option<f64>,
    pub best_steps_left: Option<f64>,
    pub best_effort: Option<f64>,
    pub best_error: Option<f64>,
    pub best_episodes: Option<f64>,
    pub best_seconds_survived: Option<f64>,
    pub best_seconds_survived_min: Option<f64>,
    pub best_seconds_survived_median: Option<f64>,
    pub best_seconds_survived_max: Option<f64>,
    pub best_distance_min: Option<f64>,
    pub best_distance_median: Option<f64>,
    pub best_distance_max: Option<f64>,
}

fn unknown() -> f64 {
    f64::NAN
}

impl From<&GenerationRecord> for StatsRow {
    fn from(r: &GenerationRecord) -> StatsRow {
        let metric = |name: &str| r.best_metrics.get(name).copied();
        StatsRow {
            generation: r.generation,
            evaluations: r.evaluations,
            min_fitness: r.min_fitness,
            mean_fitness: r.mean_fitness,
            median_fitness: r.median_fitness,
            max_fitness: r.max_fitness,
            species: r.species,
            best_hidden_nodes: r.best_hidden_nodes,
            best_enabled_connections: r.best_enabled_connections,
            mean_hidden_nodes: r.mean_hidden_nodes,
            mean_enabled_connections: r.mean_enabled_connections,
            evaluations_per_second: (r.evaluations_per_second * 10.0).round() / 10.0,
            wall_ms: (r.wall_ms * 1000.0).round() / 1000.0,
            best_distance: metric("distance"),
            best_steps_survived: metric("steps_survived"),
            best_fell: metric("fell"),
            best_mean_abs_pitch: metric("mean_abs_pitch"),
            best_steps_right: metric("steps_right"),
            best_steps_left: metric("steps_left"),
            best_effort: metric("effort"),
            best_error: metric("error"),
            best_episodes: metric("episodes"),
            best_seconds_survived: metric("seconds_survived"),
            best_seconds_survived_min: metric("seconds_survived_min"),
            best_seconds_survived_median: metric("seconds_survived_median"),
            best_seconds_survived_max: metric("seconds_survived_max"),
            best_distance_min: metric("distance_min"),
            best_distance_median: metric("distance_median"),
            best_distance_max: metric("distance_max"),
        }
    }
}

/// Writes `rows` as CSV: a header from the record type's fields, then one line per row.
/// Every CSV file of the project is written here.
pub fn write_csv<T: Serialize>(path: &std::path::Path, rows: &[T]) -> Result<(), csv::Error> {
    let mut out = csv::Writer::from_path(path)?;
    for row in rows {
        out.serialize(row)?;
    }
    out.flush()?;
    Ok(())
}

impl StatsRow {
    /// Writes `stats.csv`: a header, then one row per generation.
    pub fn write_all(path: &std::path::Path, rows: &[StatsRow]) -> Result<(), csv::Error> {
        write_csv(path, rows)
    }

    /// Reads a `stats.csv`; an error names the file, the row and the column.
    pub fn read_all(path: &std::path::Path) -> Result<Vec<StatsRow>, String> {
        let at = |e: csv::Error| format!("{}: {e}", path.display());
        let mut input = csv::Reader::from_path(path).map_err(at)?;
        let header = input.headers().map_err(at)?.clone();
        input
            .deserialize()
            .map(|row| {
                row.map_err(|e| {
                    let column = match e.kind() {
                        csv::ErrorKind::Deserialize { err, .. } => err.field().and_then(|i| header.get(i as usize)),
                        _ => None,
                    };
                    match column {
                        Some(c) => format!("{}: column {c}: {e}", path.display()),
                        None => at(e),
                    }
                })
            })
            .collect()
    }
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
    fn stats_rows_round_trip_exactly_and_old_files_read() {
        let record = GenerationRecord {
            generation: 7,
            max_fitness: 0.1 + 0.2,
            mean_fitness: 1e-300,
            wall_ms: 12.345_678,
            best_metrics: [("distance".to_string(), -1.25), ("fell".to_string(), 0.3)].into(),
            ..GenerationRecord::default()
        };
        let row = StatsRow::from(&record);
        assert_eq!(
            (row.best_distance, row.best_fell, row.best_effort, row.wall_ms),
            (Some(-1.25), Some(0.3), None, 12.346)
        );
        let dir = std::env::temp_dir().join(format!("neatwalk-stats-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("stats.csv");
        StatsRow::write_all(&path, &[row.clone(), StatsRow::default()]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("generation,evaluations,min_fitness,"), "{text}");
        assert_eq!(StatsRow::read_all(&path).unwrap(), vec![row, StatsRow::default()]);
        // A file of an earlier version without the timing and metric columns still reads.
        std::fs::write(&path, "generation,max_fitness\n3,2.5\n").unwrap();
        let old = StatsRow::read_all(&path).unwrap();
        assert_eq!((old[0].generation, old[0].max_fitness, old[0].best_distance), (3, 2.5, None));
        assert!(old[0].wall_ms.is_nan(), "an unknown time is not zero");
        std::fs::write(&path, "generation,max_fitness\n3,many\n").unwrap();
        let err = StatsRow::read_all(&path).unwrap_err();
        assert!(err.contains("stats.csv") && err.contains("max_fitness"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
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

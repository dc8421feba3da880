//! The store: an embedded SQLite database (rusqlite, bundled) in `--data DIR`.
//!
//! SQLite because it gives transactions, crash safety (WAL), an integrity check and a
//! schema anyone can inspect with the `sqlite3` shell; redb would give the first two
//! but not the last two.
//!
//! What is written, each in one transaction:
//! - on submit: the experiment and its file;
//! - on every accepted result: `(experiment, generation, genome, fitness, metrics)`;
//! - on every finished generation: its stats, the engine state *with* the generation's
//!   fitnesses (resume = load it, `advance()`, replay the accepted results of the next
//!   generation), its best genome, and the deletion of its per-result rows.
//!
//! WAL with `synchronous=NORMAL`: a committed transaction survives the process being
//! killed (the guarantee we test); only an OS crash or power loss can drop the last
//! commits, which then are simply evaluated again.
//!
//! Kill -9 at any moment loses at most the results being written; everything else is
//! replayed bit-identically. A store that fails SQLite's integrity check, or whose
//! schema is not ours, is refused at open with the reason.

use rusqlite::{Connection, OptionalExtension, params};
use std::path::Path;

/// Schema version written in `meta`.
const SCHEMA_VERSION: i64 = 1;

/// One stored experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredExperiment {
    pub id: String,
    pub source: String,
    /// `running`, `finished`, `cancelled` or `failed`.
    pub state: String,
    pub error: String,
    pub submitted_unix_ms: i64,
}

/// One accepted result of a running generation.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredResult {
    pub genome_id: u64,
    pub fitness: f64,
    pub metrics_json: String,
}

/// The database.
pub struct Store {
    conn: Connection,
}

/// A store problem.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("store {path}: {problem}")]
    Corrupt { path: String, problem: String },
    #[error("store: {0}")]
    Sqlite(#[from] rusqlite::Error),
}

impl Store {
    /// Opens (or creates) the store in `dir`, checking its integrity.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        std::fs::create_dir_all(dir).map_err(|e| StoreError::Corrupt {
            path: dir.display().to_string(),
            problem: format!("cannot create the data dir: {e}"),
        })?;
        let path = dir.join("neatwalk.sqlite");
        let corrupt = |problem: String| StoreError::Corrupt { path: path.display().to_string(), problem };
        let conn = Connection::open(&path).map_err(|e| corrupt(e.to_string()))?;
        let check: String = conn
            .query_row("PRAGMA quick_check", [], |r| r.get(0))
            .map_err(|e| corrupt(format!("integrity check failed: {e}")))?;
        if check != "ok" {
            return Err(corrupt(format!("integrity check: {check}")));
        }
        conn.execute_batch(
            "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;
             CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
             CREATE TABLE IF NOT EXISTS experiments (
                id TEXT PRIMARY KEY, source TEXT NOT NULL, state TEXT NOT NULL,
                error TEXT NOT NULL DEFAULT '', submitted_unix_ms INTEGER NOT NULL, seq INTEGER NOT NULL);
             CREATE TABLE IF NOT EXISTS generations (
                experiment_id TEXT NOT NULL, generation INTEGER NOT NULL, stats_json TEXT NOT NULL,
                state_json TEXT NOT NULL, best_json TEXT NOT NULL,
                PRIMARY KEY (experiment_id, generation));
             CREATE TABLE IF NOT EXISTS results (
                experiment_id TEXT NOT NULL, generation INTEGER NOT NULL, genome_id INTEGER NOT NULL,
                fitness REAL NOT NULL, metrics_json TEXT NOT NULL,
                PRIMARY KEY (experiment_id, generation, genome_id));",
        )
        .map_err(|e| corrupt(format!("cannot initialise the schema: {e}")))?;
        let version: Option<i64> =
            conn.query_row("SELECT value FROM meta WHERE key = 'schema'", [], |r| r.get(0)).optional()?;
        match version {
            None => {
                conn.execute("INSERT INTO meta (key, value) VALUES ('schema', ?1)", [SCHEMA_VERSION])?;
            }
            Some(SCHEMA_VERSION) => {}
            Some(v) => return Err(corrupt(format!("schema version {v}, this build reads {SCHEMA_VERSION}"))),
        }
        Ok(Store { conn })
    }

    /// Groups the writes until [`Store::commit`] into one transaction (the results of one
    /// worker message).
    pub fn begin(&self) -> Result<(), StoreError> {
        self.conn.execute_batch("BEGIN")?;
        Ok(())
    }

    /// Ends the transaction opened by [`Store::begin`].
    pub fn commit(&self) -> Result<(), StoreError> {
        self.conn.execute_batch("COMMIT")?;
        Ok(())
    }

    /// Records a new experiment.
    pub fn insert_experiment(&self, id: &str, source: &str, submitted_unix_ms: i64) -> Result<(), StoreError> {
        self.conn.execute(
            "INSERT INTO experiments (id, source, state, submitted_unix_ms, seq)
             VALUES (?1, ?2, 'running', ?3, (SELECT COALESCE(MAX(seq), 0) + 1 FROM experiments))",
            params![id, source, submitted_unix_ms],
        )?;
        Ok(())
    }

    /// Every experiment, in submission order.
    pub fn experiments(&self) -> Result<Vec<StoredExperiment>, StoreError> {
        let mut stmt =
            self.conn.prepare("SELECT id, source, state, error, submitted_unix_ms FROM experiments ORDER BY seq")?;
        let rows = stmt.query_map([], |r| {
            Ok(StoredExperiment {
                id: r.get(0)?,
                source: r.get(1)?,
                state: r.get(2)?,
                error: r.get(3)?,
                submitted_unix_ms: r.get(4)?,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Sets an experiment's state (and error text).
    pub fn set_state(&self, id: &str, state: &str, error: &str) -> Result<(), StoreError> {
        self.conn.execute("UPDATE experiments SET state = ?2, error = ?3 WHERE id = ?1", params![id, state, error])?;
        Ok(())
    }

    /// Records one accepted result of the running generation.
    pub fn insert_result(&self, id: &str, generation: u64, r: &StoredResult) -> Result<(), StoreError> {
        self.conn.execute(
            "INSERT OR IGNORE INTO results (experiment_id, generation, genome_id, fitness, metrics_json)
             VALUES (?1, ?2, ?3, ?4, ?5)",
            params![id, generation as i64, r.genome_id as i64, r.fitness, r.metrics_json],
        )?;
        Ok(())
    }

    /// The accepted results of one generation, in genome-id order.
    pub fn results(&self, id: &str, generation: u64) -> Result<Vec<StoredResult>, StoreError> {
        let mut stmt = self.conn.prepare(
            "SELECT genome_id, fitness, metrics_json FROM results
             WHERE experiment_id = ?1 AND generation = ?2 ORDER BY genome_id",
        )?;
        let rows = stmt.query_map(params![id, generation as i64], |r| {
            Ok(StoredResult { genome_id: r.get::<_, i64>(0)? as u64, fitness: r.get(1)?, metrics_json: r.get(2)? })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Records a finished generation and drops its per-result rows, atomically.
    pub fn finish_generation(
        &mut self,
        id: &str,
        generation: u64,
        stats_json: &str,
        state_json: &str,
        best_json: &str,
    ) -> Result<(), StoreError> {
        let tx = self.conn.transaction()?;
        tx.execute(
            "INSERT OR REPLACE INTO generations (experiment_id, generation, stats_json, state_json, best_json)
             VALUES (?1, ?2, ?3, ?4, ?5)",
            params![id, generation as i64, stats_json, state_json, best_json],
        )?;
        tx.execute("DELETE FROM results WHERE experiment_id = ?1 AND generation = ?2", params![id, generation as i64])?;
        tx.commit()?;
        Ok(())
    }

    /// `(generation, stats_json, best_json)` of every finished generation, in order.
    pub fn generations(&self, id: &str) -> Result<Vec<(u64, String, String)>, StoreError> {
        let mut stmt = self.conn.prepare(
            "SELECT generation, stats_json, best_json FROM generations WHERE experiment_id = ?1 ORDER BY generation",
        )?;
        let rows = stmt.query_map([id], |r| Ok((r.get::<_, i64>(0)? as u64, r.get(1)?, r.get(2)?)))?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// The engine state saved with a finished generation.
    pub fn generation_state(&self, id: &str, generation: u64) -> Result<Option<String>, StoreError> {
        Ok(self
            .conn
            .query_row(
                "SELECT state_json FROM generations WHERE experiment_id = ?1 AND generation = ?2",
                params![id, generation as i64],
                |r| r.get(0),
            )
            .optional()?)
    }

    /// The last finished generation and its engine state.
    pub fn last_state(&self, id: &str) -> Result<Option<(u64, String)>, StoreError> {
        Ok(self
            .conn
            .query_row(
                "SELECT generation, state_json FROM generations WHERE experiment_id = ?1
                 ORDER BY generation DESC LIMIT 1",
                [id],
                |r| Ok((r.get::<_, i64>(0)? as u64, r.get(1)?)),
            )
            .optional()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_corruption_is_detected() {
        let dir = std::env::temp_dir().join(format!("neatwalk-store-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        {
            let mut s = Store::open(&dir).unwrap();
            s.insert_experiment("e1", "src", 5).unwrap();
            let r = StoredResult { genome_id: 3, fitness: 0.1 + 0.2, metrics_json: "{}".into() };
            s.insert_result("e1", 0, &r).unwrap();
            assert_eq!(s.results("e1", 0).unwrap(), vec![r]);
            s.finish_generation("e1", 0, "{}", "state", "best").unwrap();
            assert!(s.results("e1", 0).unwrap().is_empty());
            assert_eq!(s.last_state("e1").unwrap(), Some((0, "state".to_string())));
            assert_eq!(s.experiments().unwrap()[0].state, "running");
        }
        // Truncate the database file: the next open must refuse it, not use it.
        let file = dir.join("neatwalk.sqlite");
        let _ = std::fs::remove_file(dir.join("neatwalk.sqlite-wal"));
        let _ = std::fs::remove_file(dir.join("neatwalk.sqlite-shm"));
        let bytes = std::fs::read(&file).unwrap();
        std::fs::write(&file, &bytes[..bytes.len() / 2 + 100]).unwrap();
        let e = Store::open(&dir).err().expect("a truncated store is refused");
        assert!(e.to_string().contains("neatwalk.sqlite"), "{e}");
        std::fs::write(&file, b"this is not a database at all, just some text padding it out").unwrap();
        assert!(Store::open(&dir).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

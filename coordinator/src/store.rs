//! The store: an embedded SQLite database (rusqlite, bundled) in `--data DIR`.
//!
//! SQLite because it gives transactions, crash safety (WAL), an integrity check and a
//! schema anyone can inspect with the `sqlite3` shell; redb would give the first two
//! but not the last two.
//!
//! What is written ([`StoreWrite`], each in one transaction):
//! - on submit: the experiment and its file (before the run starts);
//! - per worker message: its accepted results `(experiment, generation, genome, episode,
//!   fitness, metrics)`;
//! - per finished generation: its record, the engine state *with* the generation's
//!   fitnesses (resume = load it, `advance()`, replay the accepted results of the next
//!   generation), its best genome, and the deletion of its result rows;
//! - state changes, and benched workers.
//!
//! WAL with `synchronous=NORMAL`: a committed transaction survives the process being
//! killed (the guarantee we test); only an OS crash or power loss can drop the last
//! commits, which then are simply evaluated again.
//!
//! The store refuses to lie: at open, an empty file, a database that is not a neatwalk
//! store, a schema version this build does not read, or a failed `PRAGMA
//! integrity_check` is an error naming the file and the problem, never a fresh start
//! over it. Schema 1 (before episodes) is migrated in place.
//!
//! [`StoreWriter`] owns the connection on a thread of its own: the async runtime and the
//! coordinator's lock never wait for the disk.

use crate::core::{FinishedGeneration, JobKey, RunState, StoreWrite};
use crate::records::{BestRecord, GenerationRecord};
use neatwalk_shared::Evaluation;
use rusqlite::{Connection, OptionalExtension, params};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Schema version written in `meta`.
const SCHEMA_VERSION: i64 = 2;
/// `PRAGMA application_id` of a neatwalk store ("nwak").
const APPLICATION_ID: i64 = 0x6e77_616b;

/// One stored experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredExperiment {
    pub id: String,
    pub source: String,
    pub state: RunState,
    pub submitted_unix_ms: i64,
    /// Submission order (`exp-0007` has 7 unless the store was edited).
    pub seq: u64,
}

/// One finished generation as stored; each part parses on its own, so one bad row names
/// itself instead of hiding the others.
#[derive(Debug, Clone)]
pub struct StoredGeneration {
    pub generation: u64,
    pub record: Result<GenerationRecord, String>,
    pub best: Result<BestRecord, String>,
}

/// One stored result row: the job and its evaluation, or why the row does not parse.
pub type ResultRow = Result<(JobKey, Evaluation), String>;

/// Everything a coordinator needs to resume, read in one pass.
#[derive(Debug, Default)]
pub struct StoredState {
    pub experiments: Vec<StoredExperiment>,
    /// Finished generations per experiment, in order.
    pub generations: BTreeMap<String, Vec<StoredGeneration>>,
    /// The last finished generation's engine state per experiment.
    pub last_states: BTreeMap<String, (u64, String)>,
    /// Accepted results of the running generation, per experiment; a row that does not
    /// parse is an error naming it.
    pub results: BTreeMap<String, Vec<(u64, ResultRow)>>,
    /// Benched worker identities and why.
    pub benched: BTreeMap<String, String>,
    /// One past the highest experiment number.
    pub next_seq: u64,
}

/// The database.
pub struct Store {
    conn: Connection,
    path: PathBuf,
}

/// A store problem.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("store {path}: {problem}")]
    Refused { path: String, problem: String },
    #[error("store: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error("store: the writer thread is gone")]
    WriterGone,
}

const SCHEMA: &str = "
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
        episode INTEGER NOT NULL, fitness REAL NOT NULL, metrics_json TEXT NOT NULL,
        solved INTEGER NOT NULL DEFAULT 0,
        PRIMARY KEY (experiment_id, generation, genome_id, episode));
    CREATE TABLE IF NOT EXISTS benched (identity TEXT PRIMARY KEY, reason TEXT NOT NULL);";

impl Store {
    /// Opens (or creates) the store in `dir`, refusing anything that is not a sound
    /// neatwalk store.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        let path = dir.join("neatwalk.sqlite");
        let refuse = |problem: String| StoreError::Refused { path: path.display().to_string(), problem };
        // `run` and `sweep` keep their store in OUT/store; handed OUT itself, a new empty
        // store would be made beside the real one and every experiment would seem gone.
        let inner = dir.join("store").join("neatwalk.sqlite");
        if !path.exists() && inner.is_file() {
            return Err(refuse(format!(
                "no store here, but {} is one: {} looks like a results folder of `run` or `sweep`; \
                 give --data {}",
                inner.display(),
                dir.display(),
                dir.join("store").display()
            )));
        }
        std::fs::create_dir_all(dir).map_err(|e| refuse(format!("cannot create the data dir: {e}")))?;
        let existed = match std::fs::metadata(&path) {
            Ok(m) if m.len() == 0 => {
                return Err(refuse("the file is empty (truncated?); move it away to start a new store".into()));
            }
            Ok(m) if !m.is_file() => return Err(refuse("not a regular file".into())),
            Ok(_) => true,
            Err(_) => false,
        };
        let conn = Connection::open(&path).map_err(|e| refuse(e.to_string()))?;
        let mut store = Store { conn, path: path.clone() };
        if existed {
            store.check_existing().map_err(|e| match e {
                StoreError::Sqlite(s) => refuse(format!("not a readable SQLite database: {s}")),
                other => other,
            })?;
        }
        store
            .conn
            .execute_batch(&format!(
                "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL; PRAGMA application_id={APPLICATION_ID}; {SCHEMA}"
            ))
            .map_err(|e| refuse(format!("cannot initialise the schema: {e}")))?;
        store.conn.execute("INSERT OR IGNORE INTO meta (key, value) VALUES ('schema', ?1)", [SCHEMA_VERSION])?;
        Ok(store)
    }

    /// An existing file must pass the integrity check, be ours, and have a schema we read
    /// (schema 1 is migrated).
    fn check_existing(&mut self) -> Result<(), StoreError> {
        let refuse = |problem: String| StoreError::Refused { path: self.path.display().to_string(), problem };
        let check: String = self.conn.query_row("PRAGMA integrity_check", [], |r| r.get(0))?;
        if check != "ok" {
            return Err(refuse(format!("integrity check failed: {check}")));
        }
        let tables: Vec<String> = self
            .conn
            .prepare("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")?
            .query_map([], |r| r.get(0))?
            .collect::<Result<_, _>>()?;
        if tables.is_empty() {
            return Ok(()); // an empty database: ours to initialise
        }
        let app: i64 = self.conn.query_row("PRAGMA application_id", [], |r| r.get(0))?;
        let version: Option<i64> = if tables.iter().any(|t| t == "meta") {
            self.conn.query_row("SELECT value FROM meta WHERE key = 'schema'", [], |r| r.get(0)).optional()?
        } else {
            None
        };
        let Some(version) = version.filter(|_| app == APPLICATION_ID || app == 0) else {
            return Err(refuse(format!(
                "not a neatwalk store (application id {app:#x}, tables: {}); give another --data",
                tables.join(", ")
            )));
        };
        match version {
            SCHEMA_VERSION => Ok(()),
            1 => self.migrate_from_1(),
            v => Err(refuse(format!("schema version {v}; this build reads {SCHEMA_VERSION} (and migrates 1)"))),
        }
    }

    /// Schema 1 had no episode column: its result rows are episode 0.
    fn migrate_from_1(&mut self) -> Result<(), StoreError> {
        let tx = self.conn.transaction()?;
        tx.execute_batch(
            "ALTER TABLE results RENAME TO results_v1;
             CREATE TABLE results (
                experiment_id TEXT NOT NULL, generation INTEGER NOT NULL, genome_id INTEGER NOT NULL,
                episode INTEGER NOT NULL, fitness REAL NOT NULL, metrics_json TEXT NOT NULL,
                solved INTEGER NOT NULL DEFAULT 0,
                PRIMARY KEY (experiment_id, generation, genome_id, episode));
             INSERT INTO results (experiment_id, generation, genome_id, episode, fitness, metrics_json)
                SELECT experiment_id, generation, genome_id, 0, fitness, metrics_json FROM results_v1;
             DROP TABLE results_v1;
             UPDATE meta SET value = 2 WHERE key = 'schema';",
        )?;
        tx.commit()?;
        tracing::info!(path = %self.path.display(), "store migrated from schema 1 to 2");
        Ok(())
    }

    /// Applies one write in one transaction.
    pub fn apply(&mut self, write: &StoreWrite) -> Result<(), StoreError> {
        let tx = self.conn.transaction()?;
        match write {
            StoreWrite::InsertExperiment { id, source, submitted_unix_ms } => {
                let seq: u64 = id.strip_prefix("exp-").and_then(|n| n.parse().ok()).unwrap_or(0);
                tx.execute(
                    "INSERT INTO experiments (id, source, state, submitted_unix_ms, seq)
                     VALUES (?1, ?2, 'running', ?3, MAX(?4, (SELECT COALESCE(MAX(seq), 0) + 1 FROM experiments)))",
                    params![id, source, submitted_unix_ms, seq as i64],
                )?;
            }
            StoreWrite::SetState { id, state } => {
                tx.execute(
                    "UPDATE experiments SET state = ?2, error = ?3 WHERE id = ?1",
                    params![id, state.as_str(), state.error()],
                )?;
            }
            StoreWrite::Results { experiment, generation, rows } => {
                let mut stmt = tx.prepare_cached(
                    "INSERT OR IGNORE INTO results
                     (experiment_id, generation, genome_id, episode, fitness, metrics_json, solved)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                )?;
                for (key, e) in rows {
                    let metrics = serde_json::to_string(&e.metrics).expect("finite metrics serialise");
                    stmt.execute(params![
                        experiment,
                        *generation as i64,
                        key.genome_id as i64,
                        key.episode,
                        e.fitness,
                        metrics,
                        e.solved
                    ])?;
                }
            }
            StoreWrite::FinishGeneration(f) => {
                let FinishedGeneration { experiment, record, state_json, best } = f.as_ref();
                let g = record.generation as i64;
                tx.execute(
                    "INSERT OR REPLACE INTO generations (experiment_id, generation, stats_json, state_json, best_json)
                     VALUES (?1, ?2, ?3, ?4, ?5)",
                    params![
                        experiment,
                        g,
                        serde_json::to_string(record).expect("record serialises"),
                        state_json,
                        serde_json::to_string(best).expect("best serialises")
                    ],
                )?;
                // The generation's results and any older ones (a generation whose record
                // failed to write) are of no more use.
                tx.execute(
                    "DELETE FROM results WHERE experiment_id = ?1 AND generation <= ?2",
                    params![experiment, g],
                )?;
            }
            StoreWrite::Extend { id, source } => {
                tx.execute(
                    "UPDATE experiments SET source = ?2, state = 'running', error = '' WHERE id = ?1",
                    params![id, source],
                )?;
            }
            StoreWrite::Bench { identity, reason } => {
                tx.execute(
                    "INSERT OR IGNORE INTO benched (identity, reason) VALUES (?1, ?2)",
                    params![identity, reason],
                )?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// Every experiment, in submission order.
    pub fn experiments(&self) -> Result<Vec<StoredExperiment>, StoreError> {
        let mut stmt = self
            .conn
            .prepare("SELECT id, source, state, error, submitted_unix_ms, seq FROM experiments ORDER BY seq")?;
        let rows = stmt.query_map([], |r| {
            let (state, error): (String, String) = (r.get(2)?, r.get(3)?);
            Ok(StoredExperiment {
                id: r.get(0)?,
                source: r.get(1)?,
                state: RunState::from_stored(&state, &error),
                submitted_unix_ms: r.get(4)?,
                seq: r.get::<_, i64>(5)?.max(0) as u64,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Every finished generation of an experiment, in order.
    pub fn generations(&self, id: &str) -> Result<Vec<StoredGeneration>, StoreError> {
        let mut stmt = self.conn.prepare(
            "SELECT generation, stats_json, best_json FROM generations WHERE experiment_id = ?1 ORDER BY generation",
        )?;
        let rows =
            stmt.query_map([id], |r| Ok((r.get::<_, i64>(0)? as u64, r.get::<_, String>(1)?, r.get::<_, String>(2)?)))?;
        let mut out = Vec::new();
        for row in rows {
            let (generation, stats, best) = row?;
            let parse =
                |what: &str, e: serde_json::Error| format!("generation {generation}: its {what} does not parse: {e}");
            out.push(StoredGeneration {
                generation,
                record: serde_json::from_str(&stats).map_err(|e| parse("stats", e)),
                best: serde_json::from_str(&best).map_err(|e| parse("best genome", e)),
            });
        }
        Ok(out)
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

    /// The accepted results of one generation, in job order.
    pub fn results(&self, id: &str, generation: u64) -> Result<Vec<ResultRow>, StoreError> {
        let mut stmt = self.conn.prepare(
            "SELECT genome_id, episode, fitness, metrics_json, solved FROM results
             WHERE experiment_id = ?1 AND generation = ?2 ORDER BY genome_id, episode",
        )?;
        let rows = stmt.query_map(params![id, generation as i64], |r| {
            Ok((
                r.get::<_, i64>(0)? as u64,
                r.get::<_, i64>(1)?,
                r.get::<_, f64>(2)?,
                r.get::<_, String>(3)?,
                r.get::<_, bool>(4)?,
            ))
        })?;
        let mut out = Vec::new();
        for row in rows {
            let (genome_id, episode, fitness, metrics, solved) = row?;
            let parsed = serde_json::from_str::<BTreeMap<String, f64>>(&metrics)
                .map_err(|e| format!("result of genome {genome_id} episode {episode}: metrics do not parse: {e}"))
                .and_then(|metrics| {
                    let episode = u32::try_from(episode)
                        .map_err(|_| format!("result of genome {genome_id}: episode {episode} out of range"))?;
                    Ok((JobKey { genome_id, episode }, Evaluation { fitness, solved, metrics }))
                });
            out.push(parsed);
        }
        Ok(out)
    }

    /// Everything a coordinator resumes from, read once.
    pub fn load(&self) -> Result<StoredState, StoreError> {
        let mut state = StoredState { experiments: self.experiments()?, next_seq: 1, ..StoredState::default() };
        for e in &state.experiments {
            state.next_seq = state.next_seq.max(e.seq + 1);
            state.generations.insert(e.id.clone(), self.generations(&e.id)?);
            if let Some(last) = self.last_state(&e.id)? {
                let running = last.0 + 1;
                let results = self.results(&e.id, running)?.into_iter().map(|r| (running, r)).collect();
                state.results.insert(e.id.clone(), results);
                state.last_states.insert(e.id.clone(), last);
            } else {
                let results = self.results(&e.id, 0)?.into_iter().map(|r| (0, r)).collect();
                state.results.insert(e.id.clone(), results);
            }
        }
        let mut stmt = self.conn.prepare("SELECT identity, reason FROM benched ORDER BY identity")?;
        state.benched = stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?.collect::<Result<_, _>>()?;
        Ok(state)
    }
}

/// A store read run on the writer's thread.
type Query = Box<dyn FnOnce(&Store) + Send>;

enum Command {
    Write(Box<StoreWrite>, Option<tokio::sync::oneshot::Sender<Result<(), String>>>),
    Read(Query),
}

/// The store on a thread of its own: writes are queued and applied in order; reads see
/// every write queued before them.
#[derive(Clone)]
pub struct StoreWriter {
    tx: std::sync::mpsc::Sender<Command>,
    stats: std::sync::Arc<std::sync::Mutex<WriterStats>>,
}

/// What the writer has done, for the metrics endpoint.
#[derive(Debug, Clone, Default)]
pub struct WriterStats {
    pub writes: u64,
    pub failures: u64,
    /// Seconds spent writing, in all.
    pub write_seconds: f64,
    /// The slowest write (s).
    pub max_write_seconds: f64,
}

impl StoreWriter {
    /// Starts the thread; it ends when every handle is dropped.
    pub fn spawn(mut store: Store) -> StoreWriter {
        let (tx, rx) = std::sync::mpsc::channel::<Command>();
        let stats: std::sync::Arc<std::sync::Mutex<WriterStats>> = Default::default();
        let s = stats.clone();
        std::thread::Builder::new()
            .name("store".into())
            .spawn(move || {
                for command in rx {
                    match command {
                        Command::Write(write, ack) => {
                            let start = std::time::Instant::now();
                            let result = store.apply(&write).map_err(|e| e.to_string());
                            let took = start.elapsed().as_secs_f64();
                            if let Ok(mut st) = s.lock() {
                                st.writes += 1;
                                st.failures += u64::from(result.is_err());
                                st.write_seconds += took;
                                st.max_write_seconds = st.max_write_seconds.max(took);
                            }
                            if let Err(e) = &result {
                                tracing::error!(error = %e, "store write failed (the work will be redone after a restart)");
                            }
                            if let Some(ack) = ack {
                                let _ = ack.send(result);
                            }
                        }
                        Command::Read(query) => query(&store),
                    }
                }
            })
            .expect("store thread");
        StoreWriter { tx, stats }
    }

    /// Queues a write.
    pub fn write(&self, write: StoreWrite) {
        let _ = self.tx.send(Command::Write(Box::new(write), None));
    }

    /// Writes and waits until it is committed.
    pub async fn write_now(&self, write: StoreWrite) -> Result<(), String> {
        let (ack, done) = tokio::sync::oneshot::channel();
        self.tx.send(Command::Write(Box::new(write), Some(ack))).map_err(|_| "the store thread is gone".to_string())?;
        done.await.map_err(|_| "the store thread is gone".to_string())?
    }

    /// Runs a read on the store's thread and returns its result.
    pub async fn read<T: Send + 'static>(&self, f: impl FnOnce(&Store) -> T + Send + 'static) -> Result<T, StoreError> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        self.tx
            .send(Command::Read(Box::new(move |s| {
                let _ = tx.send(f(s));
            })))
            .map_err(|_| StoreError::WriterGone)?;
        rx.await.map_err(|_| StoreError::WriterGone)
    }

    pub fn stats(&self) -> WriterStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("neatwalk-store-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn eval(f: f64) -> Evaluation {
        Evaluation::new(f, false).with("distance", 1.5)
    }

    #[test]
    fn writes_round_trip() {
        let d = dir("rt");
        {
            let mut s = Store::open(&d).unwrap();
            s.apply(&StoreWrite::InsertExperiment {
                id: "exp-0001".into(),
                source: "src".into(),
                submitted_unix_ms: 5,
            })
            .unwrap();
            let key = JobKey { genome_id: 3, episode: 1 };
            s.apply(&StoreWrite::Results {
                experiment: "exp-0001".into(),
                generation: 0,
                rows: vec![(key, eval(0.1 + 0.2))],
            })
            .unwrap();
            assert_eq!(s.results("exp-0001", 0).unwrap(), vec![Ok((key, eval(0.1 + 0.2)))]);
            s.apply(&StoreWrite::Bench { identity: "w".into(), reason: "lied".into() }).unwrap();
        }
        let s = Store::open(&d).unwrap();
        let st = s.load().unwrap();
        assert_eq!(st.experiments[0].id, "exp-0001");
        assert_eq!(st.experiments[0].state, RunState::Running);
        assert_eq!(st.next_seq, 2);
        assert_eq!(st.results["exp-0001"].len(), 1);
        assert_eq!(st.benched["w"], "lied");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_results_folder_given_for_its_store_is_refused_and_left_untouched() {
        let d = dir("outer");
        drop(Store::open(&d.join("store")).unwrap());
        let e = Store::open(&d).err().unwrap().to_string();
        assert!(e.contains("results folder") && e.contains(&format!("--data {}", d.join("store").display())), "{e}");
        assert!(!d.join("neatwalk.sqlite").exists(), "no empty store is made beside the real one");
        assert!(Store::open(&d.join("store")).is_ok());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn what_is_not_a_sound_neatwalk_store_is_refused() {
        // Truncated to nothing.
        let d = dir("empty");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("neatwalk.sqlite"), b"").unwrap();
        let e = Store::open(&d).err().unwrap().to_string();
        assert!(e.contains("neatwalk.sqlite") && e.contains("empty"), "{e}");
        // Not a database at all.
        std::fs::write(d.join("neatwalk.sqlite"), b"this is not a database at all, just some text padding it out")
            .unwrap();
        assert!(Store::open(&d).err().unwrap().to_string().contains("not a readable SQLite database"));
        // Another application's database.
        std::fs::remove_file(d.join("neatwalk.sqlite")).unwrap();
        {
            let c = Connection::open(d.join("neatwalk.sqlite")).unwrap();
            c.execute_batch("CREATE TABLE invoices (id INTEGER PRIMARY KEY, total REAL);").unwrap();
        }
        let e = Store::open(&d).err().unwrap().to_string();
        assert!(e.contains("not a neatwalk store") && e.contains("invoices"), "{e}");
        // A schema from the future.
        std::fs::remove_file(d.join("neatwalk.sqlite")).unwrap();
        drop(Store::open(&d).unwrap());
        Connection::open(d.join("neatwalk.sqlite")).unwrap().execute("UPDATE meta SET value = 9", []).unwrap();
        assert!(Store::open(&d).err().unwrap().to_string().contains("schema version 9"));
        // Truncated in the middle.
        std::fs::remove_file(d.join("neatwalk.sqlite")).unwrap();
        {
            let mut s = Store::open(&d).unwrap();
            for i in 1..200 {
                let id = format!("exp-{i:04}");
                s.apply(&StoreWrite::InsertExperiment { id, source: "x".repeat(500), submitted_unix_ms: 0 }).unwrap();
            }
        }
        let _ = std::fs::remove_file(d.join("neatwalk.sqlite-wal"));
        let _ = std::fs::remove_file(d.join("neatwalk.sqlite-shm"));
        let bytes = std::fs::read(d.join("neatwalk.sqlite")).unwrap();
        std::fs::write(d.join("neatwalk.sqlite"), &bytes[..bytes.len() / 2 + 100]).unwrap();
        assert!(Store::open(&d).is_err(), "a truncated store is refused");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_schema_1_store_is_migrated_and_its_results_are_episode_0() {
        let d = dir("v1");
        std::fs::create_dir_all(&d).unwrap();
        {
            let c = Connection::open(d.join("neatwalk.sqlite")).unwrap();
            c.execute_batch(
                "CREATE TABLE meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
                 INSERT INTO meta VALUES ('schema', 1);
                 CREATE TABLE experiments (id TEXT PRIMARY KEY, source TEXT NOT NULL, state TEXT NOT NULL,
                    error TEXT NOT NULL DEFAULT '', submitted_unix_ms INTEGER NOT NULL, seq INTEGER NOT NULL);
                 CREATE TABLE generations (experiment_id TEXT NOT NULL, generation INTEGER NOT NULL,
                    stats_json TEXT NOT NULL, state_json TEXT NOT NULL, best_json TEXT NOT NULL,
                    PRIMARY KEY (experiment_id, generation));
                 CREATE TABLE results (experiment_id TEXT NOT NULL, generation INTEGER NOT NULL,
                    genome_id INTEGER NOT NULL, fitness REAL NOT NULL, metrics_json TEXT NOT NULL,
                    PRIMARY KEY (experiment_id, generation, genome_id));
                 INSERT INTO experiments VALUES ('exp-0001', 's', 'running', '', 1, 1);
                 INSERT INTO results VALUES ('exp-0001', 0, 4, 2.5, '{\"distance\":1.0}');",
            )
            .unwrap();
        }
        let s = Store::open(&d).unwrap();
        let r = s.results("exp-0001", 0).unwrap();
        assert_eq!(r[0].as_ref().unwrap().0, JobKey { genome_id: 4, episode: 0 });
        assert_eq!(r[0].as_ref().unwrap().1.fitness, 2.5);
        let _ = std::fs::remove_dir_all(&d);
    }
}

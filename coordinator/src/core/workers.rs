//! The worker table: connected streams, and what is known of each worker identity.
//!
//! A stream is one connection (`ConnId`); an identity is a worker's name and token
//! (`identity`), which outlives its streams. Policies count per identity, and a benched
//! identity stays benched when it reconnects (and across restarts: the bench is stored).
//!
//! A worker is benched (its streams closed, its hello refused) when:
//! - it returned a result that differs, bit for bit, from an accepted one (quarantine);
//! - it broke the protocol (results for a lease it does not hold, more results than its
//!   lease has jobs);
//! - [`EXPIRY_STREAK`] of its leases in a row expired with no accepted result between;
//! - its failure rate is far above the others' ([`FailureRule`]).

use std::collections::{BTreeMap, BTreeSet};

/// One worker stream.
pub type ConnId = u64;

/// Most credit (assignments in flight) a stream may hold.
pub const MAX_CREDIT: u32 = 64;
/// Expired leases in a row, with no accepted result between, that bench a worker. A
/// network partition of one lease length expires at most the two leases a stock worker
/// holds, so it does not bench.
pub const EXPIRY_STREAK: u32 = 3;

/// When a failure rate is "far above the others'": at least `min_failures` failed jobs,
/// a rate of at least `min_rate`, and at least `ratio` times the rate of every other
/// identity together (which must have answered `min_failures` jobs itself).
#[derive(Debug, Clone, Copy)]
pub struct FailureRule {
    pub min_failures: u64,
    pub min_rate: f64,
    pub ratio: f64,
}

/// The rule the coordinator applies.
pub const FAILURE_RULE: FailureRule = FailureRule { min_failures: 10, min_rate: 0.5, ratio: 4.0 };

/// One connected stream.
#[derive(Debug, Clone)]
pub struct Worker {
    pub identity: String,
    pub name: String,
    pub credit: u32,
    pub slots: u32,
    pub tasks: BTreeSet<String>,
    /// Task hashes already sent on this stream.
    pub seen_tasks: BTreeSet<String>,
    pub draining: bool,
}

/// What is known of one identity.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WorkerRecord {
    /// Jobs answered with an evaluation that was accepted (or matched).
    pub ok: u64,
    /// Jobs failed (a failure answer, a missing answer, a lost single-job lease).
    pub failed: u64,
    /// Leases in a row that expired.
    pub expiry_streak: u32,
}

/// Streams, records and the bench.
#[derive(Debug, Default)]
pub struct WorkerTable {
    conns: BTreeMap<ConnId, Worker>,
    records: BTreeMap<String, WorkerRecord>,
    benched: BTreeMap<String, String>,
}

impl WorkerTable {
    pub fn insert(&mut self, conn: ConnId, worker: Worker) {
        self.records.entry(worker.identity.clone()).or_default();
        self.conns.insert(conn, worker);
    }

    pub fn remove(&mut self, conn: ConnId) -> Option<Worker> {
        self.conns.remove(&conn)
    }

    pub fn get(&self, conn: ConnId) -> Option<&Worker> {
        self.conns.get(&conn)
    }

    pub fn get_mut(&mut self, conn: ConnId) -> Option<&mut Worker> {
        self.conns.get_mut(&conn)
    }

    /// Connected streams.
    pub fn iter(&self) -> impl Iterator<Item = (ConnId, &Worker)> {
        self.conns.iter().map(|(&c, w)| (c, w))
    }

    pub fn len(&self) -> usize {
        self.conns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.conns.is_empty()
    }

    /// Streams that may take work: not draining (benched ones are never connected).
    pub fn active(&self) -> impl Iterator<Item = (ConnId, &Worker)> {
        self.iter().filter(|(_, w)| !w.draining)
    }

    /// Identities of the active streams serving `task`.
    pub fn identities_serving(&self, task: &str) -> BTreeSet<String> {
        self.active().filter(|(_, w)| w.tasks.contains(task)).map(|(_, w)| w.identity.clone()).collect()
    }

    /// The stream to give work to next: the one with the most credit (the oldest on ties).
    pub fn next_with_credit(&self) -> Option<ConnId> {
        self.active()
            .filter(|(_, w)| w.credit > 0)
            .max_by_key(|(c, w)| (w.credit, std::cmp::Reverse(*c)))
            .map(|(c, _)| c)
    }

    /// Why an identity is benched, if it is.
    pub fn bench_reason(&self, identity: &str) -> Option<&str> {
        self.benched.get(identity).map(String::as_str)
    }

    /// Every benched identity and why.
    pub fn benched(&self) -> &BTreeMap<String, String> {
        &self.benched
    }

    /// Benches an identity; returns its connected streams (to close). Benching twice keeps
    /// the first reason.
    pub fn bench(&mut self, identity: &str, reason: &str) -> Vec<ConnId> {
        self.benched.entry(identity.to_string()).or_insert_with(|| reason.to_string());
        self.conns.iter().filter(|(_, w)| w.identity == identity).map(|(&c, _)| c).collect()
    }

    pub fn record(&self, identity: &str) -> WorkerRecord {
        self.records.get(identity).cloned().unwrap_or_default()
    }

    /// Counts `ok` accepted and `failed` failed jobs for an identity; an accepted job ends
    /// its expiry streak.
    pub fn count(&mut self, identity: &str, ok: u64, failed: u64) {
        let r = self.records.entry(identity.to_string()).or_default();
        r.ok += ok;
        r.failed += failed;
        if ok > 0 {
            r.expiry_streak = 0;
        }
    }

    /// Counts an expired lease; returns the identity's streak.
    pub fn count_expiry(&mut self, identity: &str) -> u32 {
        let r = self.records.entry(identity.to_string()).or_default();
        r.expiry_streak += 1;
        r.expiry_streak
    }

    /// Whether an identity's failure rate is far above the others' under `rule`.
    pub fn fails_far_more(&self, identity: &str, rule: FailureRule) -> bool {
        let Some(r) = self.records.get(identity) else { return false };
        let answered = r.ok + r.failed;
        if r.failed < rule.min_failures || (r.failed as f64) < rule.min_rate * answered as f64 {
            return false;
        }
        let (ok, failed) = self
            .records
            .iter()
            .filter(|(i, _)| i.as_str() != identity)
            .fold((0, 0), |(ok, failed), (_, r)| (ok + r.ok, failed + r.failed));
        if ok + failed < rule.min_failures {
            return false; // nobody to compare with
        }
        let mine = r.failed as f64 / answered as f64;
        let theirs = failed as f64 / (ok + failed) as f64;
        mine >= rule.ratio * theirs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn worker(identity: &str) -> Worker {
        Worker {
            identity: identity.into(),
            name: identity.into(),
            credit: 0,
            slots: 1,
            tasks: ["xor".to_string()].into(),
            seen_tasks: BTreeSet::new(),
            draining: false,
        }
    }

    #[test]
    fn a_failing_worker_is_told_apart_from_a_failing_task() {
        let mut t = WorkerTable::default();
        t.insert(1, worker("bad"));
        t.insert(2, worker("good"));
        t.count("bad", 0, 9);
        t.count("good", 50, 0);
        assert!(!t.fails_far_more("bad", FAILURE_RULE), "9 failures are not enough");
        t.count("bad", 0, 1);
        assert!(t.fails_far_more("bad", FAILURE_RULE));
        assert!(!t.fails_far_more("good", FAILURE_RULE));
        // When everybody fails alike it is the task, not a worker.
        let mut t = WorkerTable::default();
        t.count("a", 5, 20);
        t.count("b", 6, 19);
        assert!(!t.fails_far_more("a", FAILURE_RULE));
        // Alone, nobody to compare with.
        let mut t = WorkerTable::default();
        t.count("a", 0, 50);
        assert!(!t.fails_far_more("a", FAILURE_RULE));
    }

    #[test]
    fn the_bench_is_by_identity_and_an_accepted_job_ends_a_streak() {
        let mut t = WorkerTable::default();
        t.insert(1, worker("w"));
        t.insert(2, worker("w"));
        t.insert(3, worker("other"));
        assert_eq!(t.count_expiry("w"), 1);
        t.count("w", 1, 0);
        assert_eq!(t.count_expiry("w"), 1);
        assert_eq!(t.count_expiry("w"), 2);
        assert_eq!(t.bench("w", "first"), vec![1, 2], "every stream of the identity");
        t.bench("w", "second");
        assert_eq!(t.bench_reason("w"), Some("first"));
        assert_eq!(t.bench_reason("other"), None);
    }

    #[test]
    fn credit_goes_to_the_richest_active_stream() {
        let mut t = WorkerTable::default();
        t.insert(1, worker("a"));
        t.insert(2, worker("b"));
        assert_eq!(t.next_with_credit(), None);
        t.get_mut(1).unwrap().credit = 2;
        t.get_mut(2).unwrap().credit = 2;
        assert_eq!(t.next_with_credit(), Some(1), "the oldest on ties");
        t.get_mut(1).unwrap().draining = true;
        assert_eq!(t.next_with_credit(), Some(2));
    }
}

//! The lease table: which worker holds which jobs, until when.
//!
//! A lease is a batch of jobs sent to one worker stream. It ends when its result arrives,
//! its stream closes, its generation closes, or its deadline passes without a heartbeat.
//! An expired lease stays as a tombstone until its generation closes, so that its owner's
//! late answer is still accepted (it is honest work, and identical to any other answer);
//! a tombstone holds no job and renews on no heartbeat.

use super::runs::JobKey;
use super::workers::ConnId;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// One batch of jobs on one worker stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Lease {
    pub conn: ConnId,
    /// The worker's identity (name and token), for counting its failures.
    pub identity: String,
    pub experiment: String,
    pub generation: u64,
    pub jobs: Vec<JobKey>,
    pub started: Instant,
    pub deadline: Instant,
    /// Whether an idle worker was sent a speculative copy of this lease.
    pub copied: bool,
    /// Whether the deadline passed (the lease is then a tombstone).
    pub expired: bool,
}

/// Every lease, by id.
#[derive(Debug, Default)]
pub struct LeaseTable {
    leases: BTreeMap<u64, Lease>,
    next: u64,
}

impl LeaseTable {
    /// Adds a lease; returns its id (ids start at 1 and never repeat).
    pub fn insert(&mut self, lease: Lease) -> u64 {
        self.next += 1;
        self.leases.insert(self.next, lease);
        self.next
    }

    pub fn get(&self, id: u64) -> Option<&Lease> {
        self.leases.get(&id)
    }

    pub fn get_mut(&mut self, id: u64) -> Option<&mut Lease> {
        self.leases.get_mut(&id)
    }

    pub fn remove(&mut self, id: u64) -> Option<Lease> {
        self.leases.remove(&id)
    }

    /// Live (not expired) leases, by id.
    pub fn live(&self) -> impl Iterator<Item = (u64, &Lease)> {
        self.leases.iter().filter(|(_, l)| !l.expired).map(|(&id, l)| (id, l))
    }

    /// Ids of the leases (live or not) matching `f`.
    pub fn ids_where(&self, f: impl Fn(&Lease) -> bool) -> Vec<u64> {
        self.leases.iter().filter(|(_, l)| f(l)).map(|(&id, _)| id).collect()
    }

    /// Renews the deadline of the live leases `ids` that `conn` holds.
    pub fn renew(&mut self, conn: ConnId, ids: &[u64], deadline: Instant) {
        for id in ids {
            if let Some(l) = self.leases.get_mut(id).filter(|l| l.conn == conn && !l.expired) {
                l.deadline = deadline;
            }
        }
    }

    /// Marks every live lease whose deadline has passed as expired; returns their ids.
    pub fn expire(&mut self, now: Instant) -> Vec<u64> {
        let mut expired = Vec::new();
        for (&id, l) in self.leases.iter_mut().filter(|(_, l)| !l.expired && l.deadline < now) {
            l.expired = true;
            expired.push(id);
        }
        expired
    }

    /// Live leases outstanding.
    pub fn live_count(&self) -> usize {
        self.live().count()
    }

    /// The oldest live lease not yet copied that `eligible` accepts and that has run for
    /// at least `min_age`: the one an idle worker should duplicate.
    pub fn oldest_uncopied(&self, now: Instant, min_age: Duration, eligible: impl Fn(&Lease) -> bool) -> Option<u64> {
        self.live()
            .filter(|(_, l)| !l.copied && now.duration_since(l.started) > min_age && eligible(l))
            .min_by_key(|(id, l)| (l.started, *id))
            .map(|(id, _)| id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lease(conn: ConnId, started: Instant, lease: Duration) -> Lease {
        Lease {
            conn,
            identity: format!("w{conn}"),
            experiment: "e".into(),
            generation: 0,
            jobs: vec![JobKey { genome_id: 1, episode: 0 }],
            started,
            deadline: started + lease,
            copied: false,
            expired: false,
        }
    }

    #[test]
    fn leases_expire_unless_their_owner_renews_them() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut table = LeaseTable::default();
        let a = table.insert(lease(1, t0, ms(500)));
        let b = table.insert(lease(2, t0, ms(500)));
        // Worker 2 renews a's lease: not its own, nothing happens; worker 1 renews b: same.
        table.renew(2, &[a], t0 + ms(2000));
        table.renew(1, &[b], t0 + ms(2000));
        table.renew(2, &[b], t0 + ms(2000));
        assert_eq!(table.expire(t0 + ms(400)), Vec::<u64>::new());
        assert_eq!(table.expire(t0 + ms(600)), vec![a]);
        assert!(table.get(a).unwrap().expired, "a tombstone stays");
        assert_eq!(table.live_count(), 1);
        // A tombstone renews on no heartbeat and expires only once.
        table.renew(1, &[a], t0 + ms(9000));
        assert_eq!(table.expire(t0 + ms(10_000)), vec![b]);
    }

    #[test]
    fn the_oldest_uncopied_lease_is_the_one_to_copy() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut table = LeaseTable::default();
        let old = table.insert(lease(1, t0, ms(10_000)));
        let young = table.insert(lease(2, t0 + ms(300), ms(10_000)));
        assert_eq!(table.oldest_uncopied(t0 + ms(100), ms(200), |_| true), None, "too young");
        assert_eq!(table.oldest_uncopied(t0 + ms(600), ms(200), |_| true), Some(old));
        table.get_mut(old).unwrap().copied = true;
        assert_eq!(table.oldest_uncopied(t0 + ms(600), ms(200), |_| true), Some(young));
        assert_eq!(table.oldest_uncopied(t0 + ms(600), ms(200), |l| l.conn != 2), None);
    }
}

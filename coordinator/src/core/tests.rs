//! Every policy of the core, driven with a fake clock and fake workers.

use super::*;
use neatwalk_neat::Population;
use neatwalk_shared::{Network, Task};

const XOR: &str = "[experiment]\ntask = \"xor\"\nseed = 5\n[budget]\ngenerations = 6\n\
                   [neat]\npreset = \"canonical\"\npopulation_size = 30\n";

fn experiment(extra: &str) -> Experiment {
    Experiment::parse(&format!("{XOR}{extra}")).unwrap()
}

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// How a fake worker behaves.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Policy {
    /// Answers every lease at once, correctly.
    Honest,
    /// Takes leases and never answers nor heartbeats.
    Hoard,
    /// Answers every job with a failure.
    FailAll,
    /// Answers with a wrong fitness.
    Lie,
    /// Answers correctly, but only after this many ticks (heartbeating meanwhile).
    Slow(u32),
    /// Answers every job with fitness 1 (for tasks other than XOR).
    Constant,
}

/// The honest answer to a job: XOR's fitness, plus a seed-dependent part when `noisy`,
/// so that episodes differ.
fn honest(job: &Job, noisy: bool) -> Evaluation {
    let task = neatwalk_eval::xor::Xor { output_activation: neatwalk_shared::Activation::SteepSigmoid };
    let mut net = Network::compile(&job.genome).unwrap();
    let mut e = task.evaluate(&mut net, job.seed);
    if noisy {
        e.fitness += (job.seed % 1000) as f64 * 1e-4;
    }
    e
}

struct Fake {
    policy: Policy,
    held: Vec<(Assignment, u32)>,
    alive: bool,
}

/// A core with fake workers on a fake clock.
struct Harness {
    core: Core,
    now: Instant,
    workers: BTreeMap<ConnId, Fake>,
    closed: Vec<(ConnId, String)>,
    cancels: Vec<(ConnId, u64)>,
    writes: Vec<StoreWrite>,
    noisy: bool,
    /// Every assignment sent: its generation, task hash and task spec (if it had one).
    sent: Vec<(u64, String, Option<TaskSpec>)>,
    /// Closed generations not yet advanced (while `hold_advances`).
    held_advances: Vec<Advance>,
    hold_advances: bool,
}

impl Harness {
    fn new(lease_ms: u64) -> Harness {
        let core = Core::new(CoreConfig { domain: "d".into(), lease: ms(lease_ms) });
        Harness {
            core,
            now: Instant::now(),
            workers: BTreeMap::new(),
            closed: Vec::new(),
            cancels: Vec::new(),
            writes: Vec::new(),
            noisy: false,
            sent: Vec::new(),
            held_advances: Vec::new(),
            hold_advances: false,
        }
    }

    fn connect(&mut self, conn: ConnId, name: &str, policy: Policy) -> Result<(), Refusal> {
        let tasks = neatwalk_shared::TaskKind::ALL.map(|t| t.name().to_string()).to_vec();
        let hello = Hello { name: name.into(), identity: name.into(), tasks, domain: "d".into(), slots: 1 };
        self.core.hello(conn, hello, self.now)?;
        self.workers.insert(conn, Fake { policy, held: Vec::new(), alive: true });
        self.core.credit(conn, 2, self.now);
        self.collect();
        Ok(())
    }

    /// Lets the next leases of `id` hold several jobs (as after a few measured batches).
    fn big_batches(&mut self, id: &str) {
        self.core.runs.get_mut(id).unwrap().seconds_per_job = Some(1e-3);
    }

    fn submit(&mut self, experiment: Experiment) -> String {
        let id = self.core.reserve_experiment_id();
        let population = experiment.first_population();
        let run = RestoredRun {
            id: id.clone(),
            experiment,
            population,
            state: RunState::Running,
            submitted_unix_ms: 0,
            history: Vec::new(),
            results: Vec::new(),
        };
        self.core.restore(run, self.now);
        self.collect();
        id
    }

    /// Moves the core's effects to the fake workers and the logs; closed generations are
    /// advanced in line (or held back, when `hold_advances`).
    fn collect(&mut self) {
        loop {
            let effects = self.core.take_effects();
            if effects.is_empty() {
                return;
            }
            for e in effects {
                self.effect(e);
            }
        }
    }

    fn effect(&mut self, e: Effect) {
        match e {
            Effect::Send(conn, ToWorker::Assignment(a)) => {
                self.sent.push((a.generation, a.task_hash.clone(), a.task.clone()));
                if let Some(w) = self.workers.get_mut(&conn).filter(|w| w.alive) {
                    w.held.push((a, 0));
                }
            }
            Effect::Send(conn, ToWorker::Cancel(id)) => {
                self.cancels.push((conn, id));
                if let Some(w) = self.workers.get_mut(&conn) {
                    w.held.retain(|(a, _)| a.lease_id != id);
                }
            }
            Effect::Close(conn, reason) => {
                self.closed.push((conn, reason));
                if let Some(w) = self.workers.get_mut(&conn) {
                    w.alive = false;
                }
            }
            Effect::Persist(w) => self.writes.push(w),
            Effect::Publish(..) => {}
            Effect::Advance(a) if self.hold_advances => self.held_advances.push(*a),
            Effect::Advance(a) => {
                let done = a.run();
                self.core.advanced(done, self.now);
            }
        }
    }

    /// One round: every worker acts on what it holds, then 10 ms pass.
    fn step(&mut self) {
        let conns: Vec<ConnId> = self.workers.keys().copied().collect();
        for conn in conns {
            let w = self.workers.get_mut(&conn).unwrap();
            if !w.alive {
                continue;
            }
            let policy = w.policy;
            let mut answer = Vec::new();
            let mut beat = Vec::new();
            let mut fresh = 0;
            for (a, age) in &mut w.held {
                *age += 1;
                match policy {
                    // A hoarder asks for more work as soon as it has some.
                    Policy::Hoard if *age == 1 => fresh += 1,
                    Policy::Hoard => {}
                    Policy::Slow(n) if *age < n => beat.push(a.lease_id),
                    _ => answer.push(a.clone()),
                }
            }
            w.held.retain(|(a, _)| !answer.iter().any(|b| b.lease_id == a.lease_id));
            if !beat.is_empty() {
                self.core.heartbeat(conn, &beat, self.now);
            }
            if fresh > 0 {
                self.core.credit(conn, fresh, self.now);
                self.collect();
            }
            for a in answer {
                let noisy = self.noisy;
                let results = a
                    .jobs
                    .iter()
                    .map(|j| JobResult {
                        key: j.key,
                        outcome: match policy {
                            Policy::FailAll => Err("broken".into()),
                            Policy::Lie => Ok(Evaluation::new(999.0, true)),
                            Policy::Constant => Ok(Evaluation::new(1.0, false)),
                            _ => Ok(honest(j, noisy)),
                        },
                    })
                    .collect();
                self.core.result(conn, LeaseResult { lease_id: a.lease_id, results }, self.now);
                self.core.credit(conn, 1, self.now);
                self.collect();
            }
        }
        self.now += ms(10);
        self.core.tick(self.now);
        self.collect();
    }

    fn run(&self, id: &str) -> &Run {
        self.core.run(id).unwrap()
    }

    /// Steps until the run ends (or panics after `max` steps).
    fn finish(&mut self, id: &str, max: usize) {
        for _ in 0..max {
            if self.run(id).state != RunState::Running {
                return;
            }
            self.step();
        }
        panic!("the run did not finish in {max} steps: {:?}", self.run(id).history.len());
    }

    /// What must not change: each generation's best fitness and best genome.
    fn outcome(&self, id: &str) -> Vec<(u64, u64, u64)> {
        self.run(id).history.iter().map(|r| (r.generation, r.max_fitness.to_bits(), r.best_genome_id)).collect()
    }

    fn penalties(&self) -> u64 {
        self.core.status().counters.penalties
    }
}

/// The run the engine makes on its own, without any worker.
fn engine_outcome(experiment: &Experiment) -> Vec<(u64, u64, u64)> {
    let mut p: Population = experiment.first_population();
    let task = neatwalk_eval::xor::Xor { output_activation: neatwalk_shared::Activation::SteepSigmoid };
    let mut out = Vec::new();
    for _ in 0..experiment.budget.generations.unwrap() {
        crate::local::evaluate_generation(&mut p, &task, 1);
        let s = p.advance().unwrap();
        out.push((s.generation, s.max_fitness.to_bits(), s.best_id));
    }
    out
}

fn clean(workers: usize) -> Vec<(u64, u64, u64)> {
    let mut h = Harness::new(500);
    for c in 0..workers as u64 {
        h.connect(c + 1, &format!("w{c}"), Policy::Honest).unwrap();
    }
    let id = h.submit(experiment(""));
    h.finish(&id, 10_000);
    assert_eq!(h.run(&id).state, RunState::Finished);
    h.outcome(&id)
}

#[test]
fn the_core_makes_the_engines_run_whatever_the_number_of_workers() {
    let reference = engine_outcome(&experiment(""));
    assert_eq!(reference.len(), 6);
    assert_eq!(clean(1), reference);
    assert_eq!(clean(3), reference);
}

#[test]
fn a_hoarder_is_benched_and_the_run_finishes_unchanged() {
    let mut h = Harness::new(200);
    h.connect(1, "hoarder", Policy::Hoard).unwrap();
    h.connect(2, "honest", Policy::Honest).unwrap();
    let id = h.submit(experiment(""));
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
    assert_eq!(h.penalties(), 0, "lost batches count against no genome");
    assert!(h.core.status().benched["hoarder"].contains("leases in a row expired"));
    assert!(h.closed.iter().any(|(c, r)| *c == 1 && r.starts_with("benched")));
    // Benched by identity: a new stream under the same name is refused.
    assert!(matches!(h.connect(3, "hoarder", Policy::Honest), Err(Refusal::Benched(_))));
}

#[test]
fn a_worker_that_fails_everything_changes_nothing_and_is_benched() {
    let mut h = Harness::new(500);
    h.connect(1, "broken", Policy::FailAll).unwrap();
    h.connect(2, "honest", Policy::Honest).unwrap();
    let id = h.submit(experiment(""));
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
    assert_eq!(h.penalties(), 0, "one worker's failures never penalise a genome");
    assert!(h.core.status().benched["broken"].contains("failures"));
}

#[test]
fn a_genome_gets_the_penalty_only_after_failing_on_distinct_workers() {
    // Three workers that all fail: each job fails on 3 distinct workers, then ends.
    let mut h = Harness::new(500);
    for c in 1..=3 {
        h.connect(c, &format!("broken-{c}"), Policy::FailAll).unwrap();
    }
    let id = h.submit(experiment(""));
    h.finish(&id, 10_000);
    assert_eq!(h.penalties(), 30 * 6, "every job of every generation");
    let fails = h.core.workers.record("broken-1").failed;
    assert!(fails > 0);
    // One worker only: a job that fails on it fails on every worker there is.
    let mut h = Harness::new(500);
    h.connect(1, "alone", Policy::FailAll).unwrap();
    let id = h.submit(experiment(""));
    h.finish(&id, 10_000);
    assert_eq!(h.penalties(), 30 * 6);
}

#[test]
fn results_for_another_workers_lease_are_refused_and_their_sender_benched() {
    let mut h = Harness::new(10_000);
    h.connect(1, "victim", Policy::Slow(1000)).unwrap();
    h.connect(2, "thief", Policy::Honest).unwrap();
    let id = h.submit(experiment(""));
    let (lease, jobs) = {
        let w = &h.workers[&1];
        (w.held[0].0.lease_id, w.held[0].0.jobs.clone())
    };
    let forged = jobs.iter().map(|j| JobResult { key: j.key, outcome: Ok(Evaluation::new(777.0, true)) }).collect();
    h.core.result(2, LeaseResult { lease_id: lease, results: forged }, h.now);
    h.collect();
    assert!(h.core.status().benched["thief"].contains("another worker holds"));
    assert!(h.run(&id).accepted.values().all(|e| e.fitness != 777.0), "nothing forged was accepted");
    // The victim still holds its lease and finishes the run honestly.
    h.workers.get_mut(&1).unwrap().policy = Policy::Honest;
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
}

#[test]
fn a_result_larger_than_its_lease_is_refused_and_unknown_jobs_ignored() {
    let mut h = Harness::new(10_000);
    let id = h.submit(experiment(""));
    h.big_batches(&id);
    h.connect(1, "flooder", Policy::Slow(1000)).unwrap();
    h.connect(2, "bystander", Policy::Slow(1000)).unwrap();
    let a = h.workers[&1].held[0].0.clone();
    assert!(a.jobs.len() > 1);
    let mut results: Vec<JobResult> =
        a.jobs.iter().map(|j| JobResult { key: j.key, outcome: Ok(honest(j, false)) }).collect();
    // A job that is not in the lease is ignored; the others are accepted.
    let other = JobKey { genome_id: 10_000, episode: 0 };
    results[0] = JobResult { key: other, outcome: Ok(Evaluation::new(5.0, false)) };
    let accepted_before = h.run(&id).accepted.len();
    h.core.result(1, LeaseResult { lease_id: a.lease_id, results: results.clone() }, h.now);
    h.collect();
    assert_eq!(h.run(&id).accepted.len(), accepted_before + a.jobs.len() - 1);
    // The next lease answered with more results than it has jobs: benched.
    h.core.credit(1, 1, h.now);
    h.collect();
    let b = h.workers[&1].held.last().unwrap().0.clone();
    let mut flood: Vec<JobResult> =
        b.jobs.iter().map(|j| JobResult { key: j.key, outcome: Ok(honest(j, false)) }).collect();
    flood.extend((0..600).map(|g| JobResult { key: JobKey { genome_id: g, episode: 0 }, outcome: Err("x".into()) }));
    h.core.result(1, LeaseResult { lease_id: b.lease_id, results: flood }, h.now);
    h.collect();
    assert!(h.core.status().benched["flooder"].contains("results for a lease of"));
}

#[test]
fn a_late_answer_after_expiry_is_still_the_answer_and_the_generation_closes() {
    // A worker that goes quiet past its lease (no heartbeat), and nobody else.
    let mut h = Harness::new(50);
    h.connect(1, "late", Policy::Slow(u32::MAX)).unwrap();
    let id = h.submit(experiment(""));
    let held: Vec<Assignment> = h.workers[&1].held.iter().map(|(a, _)| a.clone()).collect();
    // No heartbeat: silence the worker for 70 ms.
    h.workers.get_mut(&1).unwrap().held.clear();
    h.now += ms(70);
    h.core.tick(h.now);
    h.collect();
    assert_eq!(h.core.status().counters.leases_expired, 2);
    assert_eq!(h.core.status().leases, 0);
    // Its late answers are accepted: the jobs were still open.
    let before = h.run(&id).accepted.len();
    for a in &held {
        let results = a.jobs.iter().map(|j| JobResult { key: j.key, outcome: Ok(honest(j, false)) }).collect();
        h.core.result(1, LeaseResult { lease_id: a.lease_id, results }, h.now);
    }
    h.collect();
    assert_eq!(h.run(&id).accepted.len(), before + 2);
    assert_eq!(h.penalties(), 0);
    h.workers.get_mut(&1).unwrap().policy = Policy::Honest;
    h.core.credit(1, 2, h.now);
    h.collect();
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
}

#[test]
fn a_lone_mute_worker_is_benched_and_penalises_nothing() {
    let mut h = Harness::new(50);
    h.connect(1, "mute", Policy::Hoard).unwrap();
    let id = h.submit(experiment(""));
    for _ in 0..100 {
        h.step();
    }
    assert!(h.core.status().benched["mute"].contains("expired"));
    assert_eq!(h.penalties(), 0, "a stopped worker blames no genome");
    assert_eq!(h.run(&id).queue.len(), 30, "every job waits for a worker");
}

#[test]
fn a_genome_that_kills_every_worker_ends_with_the_penalty_and_the_generation_closes() {
    // Each worker process crashes as soon as it has work: its stream closes with its
    // single-job leases. Restarted (a new identity each time), the jobs fail on three
    // distinct workers, take the penalty, and the generation closes on a disconnect.
    let mut h = Harness::new(10_000);
    let id = h.submit(experiment(""));
    for k in 0..200u64 {
        h.connect(k + 1, &format!("crasher-{k}"), Policy::Slow(u32::MAX)).unwrap();
        h.core.disconnect(k + 1, h.now);
        h.workers.get_mut(&(k + 1)).unwrap().alive = false;
        h.collect();
        if !h.run(&id).history.is_empty() {
            break;
        }
    }
    assert_eq!(h.run(&id).history.len(), 1, "generation 0 closed");
    assert_eq!(h.penalties(), 30);
}

#[test]
fn a_worker_that_heartbeats_but_never_answers_is_overtaken_by_speculation() {
    let mut h = Harness::new(100);
    h.connect(1, "stuck", Policy::Slow(u32::MAX)).unwrap();
    h.connect(2, "honest", Policy::Honest).unwrap();
    let id = h.submit(experiment(""));
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
    assert_eq!(h.penalties(), 0);
}

#[test]
fn a_lying_worker_is_quarantined_when_its_answer_differs() {
    let mut h = Harness::new(10_000);
    h.connect(1, "honest", Policy::Honest).unwrap();
    let id = h.submit(experiment(""));
    h.step();
    // The liar connects without credit, so it gets only what speculation would give it:
    // a copy of a job another worker has answered.
    let hello =
        Hello { name: "liar".into(), identity: "liar".into(), tasks: vec!["xor".into()], domain: "d".into(), slots: 1 };
    h.core.hello(2, hello, h.now).unwrap();
    h.workers.insert(2, Fake { policy: Policy::Lie, held: Vec::new(), alive: true });
    h.core.workers.get_mut(2).unwrap().credit = 1;
    let answered: Vec<JobKey> = h.run(&id).accepted.keys().copied().take(1).collect();
    h.core.send_lease(2, &id, answered, true, h.now);
    h.collect();
    let (copy, _) = h.workers.get_mut(&2).unwrap().held.pop().unwrap();
    let lie = copy.jobs.iter().map(|j| JobResult { key: j.key, outcome: Ok(Evaluation::new(999.0, true)) }).collect();
    h.core.result(2, LeaseResult { lease_id: copy.lease_id, results: lie }, h.now);
    h.collect();
    assert!(h.core.status().benched["liar"].contains("differs from an accepted one"));
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
}

#[test]
fn cancelling_tells_the_workers_to_forget_their_leases() {
    let mut h = Harness::new(10_000);
    h.connect(1, "slow", Policy::Slow(1000)).unwrap();
    let id = h.submit(experiment(""));
    let held: Vec<u64> = h.workers[&1].held.iter().map(|(a, _)| a.lease_id).collect();
    assert!(!held.is_empty());
    h.core.cancel(&id, h.now).unwrap();
    h.collect();
    let cancelled: Vec<u64> = h.cancels.iter().map(|(_, l)| *l).collect();
    assert_eq!(cancelled, held);
    assert_eq!(h.run(&id).state, RunState::Cancelled);
    assert!(h.writes.contains(&StoreWrite::SetState { id: id.clone(), state: RunState::Cancelled }));
    assert_eq!(h.core.status().leases, 0);
}

#[test]
fn heartbeats_keep_a_slow_lease_alive_and_an_idle_worker_copies_it() {
    let mut h = Harness::new(100);
    h.connect(1, "slow", Policy::Slow(40)).unwrap();
    let id = h.submit(experiment(""));
    for _ in 0..30 {
        h.step();
    }
    assert_eq!(h.core.status().counters.leases_expired, 0, "heartbeats renewed them");
    // An idle honest worker joins: it gets copies of the slow leases and the run ends.
    h.connect(2, "fast", Policy::Honest).unwrap();
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
}

#[test]
fn a_lost_batch_is_sent_again_one_job_per_lease_and_penalises_nothing() {
    let mut h = Harness::new(10_000);
    let id = h.submit(experiment(""));
    h.big_batches(&id);
    h.connect(1, "doomed", Policy::Slow(u32::MAX)).unwrap();
    h.connect(2, "other", Policy::Slow(u32::MAX)).unwrap();
    let lost: Vec<JobKey> = h.workers[&1].held.iter().flat_map(|(a, _)| a.jobs.iter().map(|j| j.key)).collect();
    assert!(lost.len() > 1);
    h.core.disconnect(1, h.now);
    h.workers.get_mut(&1).unwrap().alive = false;
    h.collect();
    assert_eq!(h.penalties(), 0);
    // The suspects go out alone.
    h.connect(3, "new", Policy::Slow(u32::MAX)).unwrap();
    let leases: Vec<usize> = h.workers[&3].held.iter().map(|(a, _)| a.jobs.len()).collect();
    assert_eq!(leases, vec![1, 1]);
    for c in [2, 3] {
        h.workers.get_mut(&c).unwrap().policy = Policy::Honest;
    }
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
}

#[test]
fn episodes_are_separate_jobs_with_their_own_seeds_and_aggregate_in_order() {
    let exp = |extra: &str| experiment(&format!("[evaluation]\nepisodes = 3\naggregate = \"min\"\n{extra}"));
    let outcome = |workers: u64| {
        let mut h = Harness::new(500);
        h.noisy = true;
        for c in 1..=workers {
            h.connect(c, &format!("w{c}"), Policy::Honest).unwrap();
        }
        let id = h.submit(exp(""));
        // The first leases carry distinct seeds for the episodes of one genome.
        let jobs: Vec<Job> = h.workers.values().flat_map(|w| w.held.iter().flat_map(|(a, _)| a.jobs.clone())).collect();
        let g = jobs[0].key.genome_id;
        let seeds: std::collections::BTreeSet<u64> =
            jobs.iter().filter(|j| j.key.genome_id == g).map(|j| j.seed).collect();
        assert_eq!(seeds.len(), jobs.iter().filter(|j| j.key.genome_id == g).count());
        h.finish(&id, 20_000);
        let best = h.run(&id).history[0].best_metrics.clone();
        (h.outcome(&id), best)
    };
    let (one, metrics) = outcome(1);
    assert_eq!(outcome(3).0, one, "the same for any worker count");
    assert_eq!(metrics["episodes"], 3.0);
    // The min of three noisy episodes is not the single-episode fitness.
    assert_ne!(one, engine_outcome(&experiment("")));
}

#[test]
fn a_bench_survives_in_the_store_writes() {
    let mut h = Harness::new(50);
    h.connect(1, "hoarder", Policy::Hoard).unwrap();
    let _ = h.submit(experiment(""));
    for _ in 0..100 {
        h.step();
    }
    assert!(h.writes.iter().any(|w| matches!(w, StoreWrite::Bench { identity, .. } if identity == "hoarder")));
    // A new core restored with that bench refuses the identity.
    let mut c = Core::new(CoreConfig { domain: "d".into(), lease: ms(50) });
    c.restore_bench("hoarder", "earlier");
    let hello = Hello { name: "x".into(), identity: "hoarder".into(), tasks: vec![], domain: "d".into(), slots: 1 };
    assert_eq!(c.hello(1, hello, h.now), Err(Refusal::Benched("earlier".into())));
}

#[test]
fn a_worker_of_another_domain_is_refused() {
    let mut c = Core::new(CoreConfig { domain: "d".into(), lease: ms(50) });
    let hello = Hello { name: "x".into(), identity: "x".into(), tasks: vec![], domain: "e".into(), slots: 1 };
    assert!(matches!(c.hello(1, hello, Instant::now()), Err(Refusal::Domain { .. })));
}

#[test]
fn a_lease_is_copied_only_once_it_is_slow_for_its_size() {
    let mut h = Harness::new(10_000);
    let t0 = h.now;
    h.connect(1, "slow", Policy::Slow(u32::MAX)).unwrap();
    let id = h.submit(experiment(""));
    h.connect(2, "spare", Policy::Honest).unwrap();
    let held: Vec<(u64, usize)> = h.workers[&1].held.iter().map(|(a, _)| (a.lease_id, a.jobs.len())).collect();
    assert!(!held.is_empty());
    // The spare empties the queue; from then on it is idle, with credit.
    for _ in 0..10 {
        h.step();
    }
    assert!(h.run(&id).queue.iter().all(|&k| !h.run(&id).open(k)));
    // A measured 100 ms per job: the slow worker's leases are slow after 3 x 100 ms per
    // job, not after the 200 ms floor.
    h.core.runs.get_mut(&id).unwrap().seconds_per_job = Some(0.1);
    let most = held.iter().map(|&(_, n)| n).max().unwrap() as u64;
    let copied = |h: &Harness| held.iter().filter(|(l, _)| h.core.leases.get(*l).is_some_and(|l| l.copied)).count();
    while h.now < t0 + ms(250) {
        h.step();
    }
    assert_eq!(copied(&h), 0, "copied at 250 ms although not slow");
    while h.now < t0 + ms(300 * most + 20) {
        h.step();
    }
    assert_eq!(copied(&h), held.len(), "not copied once slow");
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
}

impl Harness {
    /// Steps, holding closed generations back, until one is held.
    fn step_until_a_generation_closes(&mut self) -> Advance {
        self.hold_advances = true;
        for _ in 0..1000 {
            if let Some(a) = self.held_advances.pop() {
                return a;
            }
            self.step();
        }
        panic!("no generation closed");
    }

    fn assignments_held(&self) -> usize {
        self.workers.values().map(|w| w.held.len()).sum()
    }

    fn generations_stored(&self) -> usize {
        self.writes.iter().filter(|w| matches!(w, StoreWrite::FinishGeneration(_))).count()
    }
}

#[test]
fn a_closed_generation_advances_off_the_core_and_the_run_waits_for_it() {
    let mut h = Harness::new(500);
    h.connect(1, "a", Policy::Honest).unwrap();
    h.connect(2, "b", Policy::Honest).unwrap();
    let id = h.submit(experiment(""));
    let advance = h.step_until_a_generation_closes();
    assert_eq!(advance.experiment, id);
    // While the engine is away the run has nothing to hand out, and nothing is recorded yet.
    for _ in 0..20 {
        h.step();
    }
    assert!(h.run(&id).population.is_none());
    assert_eq!((h.core.status().queued, h.core.status().leases, h.assignments_held()), (0, 0, 0));
    assert_eq!((h.run(&id).history.len(), h.generations_stored()), (0, 0));
    // Back: generation 0 is stored and recorded, and generation 1's jobs go out.
    h.hold_advances = false;
    let done = advance.run();
    h.core.advanced(done, h.now);
    h.collect();
    assert_eq!((h.run(&id).history.len(), h.generations_stored()), (1, 1));
    assert!(h.assignments_held() > 0);
    assert!(h.run(&id).best.as_ref().is_some_and(|(m, _)| m.id == h.run(&id).history[0].best_genome_id));
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), engine_outcome(&experiment("")));
}

#[test]
fn a_run_cancelled_while_its_generation_advances_stores_that_generation_and_stops() {
    let mut h = Harness::new(500);
    h.connect(1, "a", Policy::Honest).unwrap();
    let id = h.submit(experiment(""));
    let advance = h.step_until_a_generation_closes();
    h.core.cancel(&id, h.now).unwrap();
    h.collect();
    let done = advance.run();
    h.core.advanced(done, h.now);
    h.collect();
    for _ in 0..20 {
        h.step();
    }
    let run = h.run(&id);
    assert_eq!((run.state.clone(), run.history.len(), h.generations_stored()), (RunState::Cancelled, 1, 1));
    assert_eq!((h.core.status().queued, h.assignments_held()), (0, 0), "no job of generation 1 is sent");
    assert!(run.population.as_ref().is_some_and(|p| p.generation() == 1), "the engine is back, advanced");
}

#[test]
fn a_job_queue_holds_each_job_once_in_order() {
    let key = |genome_id| JobKey { genome_id, episode: 0 };
    let mut q: runs::JobQueue = [1, 2, 3].into_iter().map(key).collect();
    q.push_back(key(2));
    q.push_front(key(3));
    q.push_back(key(4));
    assert_eq!(q.len(), 4);
    assert_eq!(q.pop_front(), Some(key(1)));
    // Popped, a job can be queued again (at either end).
    q.push_front(key(1));
    let order: Vec<u64> = std::iter::from_fn(|| q.pop_front()).map(|k| k.genome_id).collect();
    assert_eq!(order, vec![1, 2, 3, 4]);
    assert!(q.is_empty());
}

#[test]
fn a_curriculum_sends_each_generation_its_task_weakest_first_then_the_full_one() {
    let text = "[experiment]\ntask = \"biped-walk-distance\"\nseed = 5\n[budget]\ngenerations = 4\n\
                [neat]\npreset = \"canonical\"\npopulation_size = 6\n\
                [evaluation]\ncurriculum_generations = 2\n\
                [task.perturbation]\npush_rate_hz = 0.5\npush_impulse = 10.0\nground_roughness = 0.01\n";
    let mut h = Harness::new(500);
    h.connect(1, "a", Policy::Constant).unwrap();
    h.connect(2, "b", Policy::Constant).unwrap();
    let id = h.submit(Experiment::parse(text).unwrap());
    h.finish(&id, 10_000);
    assert_eq!(h.run(&id).state, RunState::Finished);
    // Each stream gets a spec the first time it meets a hash; the hash of a generation's
    // assignments is the one of that generation's task.
    let mut specs: BTreeMap<String, neatwalk_eval::registry::TaskConfig> = BTreeMap::new();
    for spec in h.sent.iter().filter_map(|(.., spec)| spec.as_ref()) {
        specs.entry(spec.hash.clone()).or_insert_with(|| toml::from_str(&spec.config_toml).unwrap());
    }
    let strength = |g: u64| {
        let hashes: std::collections::BTreeSet<&String> =
            h.sent.iter().filter(|(generation, ..)| *generation == g).map(|(_, hash, _)| hash).collect();
        assert_eq!(hashes.len(), 1, "generation {g} has one task");
        let p = &specs[*hashes.first().unwrap()].biped.as_ref().unwrap().perturbation;
        (p.push_impulse, p.ground_roughness, p.push_rate_hz)
    };
    assert_eq!(strength(0), (5.0, 0.005, 0.5));
    assert_eq!(strength(1), (10.0, 0.01, 0.5));
    assert_eq!(strength(3), strength(1), "full strength from generation 1 on");
    assert_eq!(specs.len(), 2, "the full task is sent once per stream, not once per generation");
    let full: neatwalk_eval::registry::TaskConfig = toml::from_str(&h.run(&id).task_toml).unwrap();
    assert_eq!(full, h.run(&id).experiment.task);
}

/// The XOR experiment with `generations` in its budget.
fn budget(generations: u64) -> Experiment {
    Experiment::parse(&crate::experiment::with_generations(XOR, generations).unwrap()).unwrap()
}

#[test]
fn an_extended_run_runs_on_as_if_its_budget_had_been_that_from_the_start() {
    let straight = engine_outcome(&experiment(""));
    assert_eq!(straight.len(), 6);
    let mut h = Harness::new(500);
    h.connect(1, "w1", Policy::Honest).unwrap();
    h.connect(2, "w2", Policy::Honest).unwrap();
    let id = h.submit(budget(3));
    h.finish(&id, 10_000);
    assert_eq!(h.run(&id).state, RunState::Finished);
    assert_eq!(h.outcome(&id), straight[..3]);
    let summary = h.core.extend(&id, budget(6), h.now).unwrap();
    assert_eq!((summary.state, summary.generations_done, summary.generations_budget), (RunState::Running, 3, 6));
    h.collect();
    h.finish(&id, 10_000);
    assert_eq!(h.run(&id).state, RunState::Finished);
    assert_eq!(h.outcome(&id), straight, "generations 3-5 are the straight run's, bit for bit");
    // The new budget is stored before the generations it pays for.
    let extend = h
        .writes
        .iter()
        .position(|w| matches!(w, StoreWrite::Extend { source, .. } if source.contains("generations = 6")));
    let fourth = h.writes.iter().position(|w| matches!(w, StoreWrite::FinishGeneration(f) if f.record.generation == 3));
    assert!(extend.unwrap() < fourth.unwrap());
    // Extending a running run only moves its end.
    let id = h.submit(budget(2));
    h.core.extend(&id, budget(4), h.now).unwrap();
    h.collect();
    h.finish(&id, 10_000);
    assert_eq!(h.outcome(&id), straight[..4]);
}

#[test]
fn an_extension_is_refused_with_the_reason() {
    let mut h = Harness::new(500);
    h.connect(1, "w1", Policy::Honest).unwrap();
    let id = h.submit(budget(2));
    h.finish(&id, 10_000);
    let refused = |h: &mut Harness, id: &str, e: Experiment| h.core.extend(id, e, h.now).unwrap_err();
    assert_eq!(refused(&mut h, "exp-9999", budget(5)), Refusal::NotFound("exp-9999".into()));
    for g in [1, 2] {
        let why = refused(&mut h, &id, budget(g));
        assert_eq!(why, Refusal::Invalid(format!("generations: {g} is not past the 2 generations done")));
    }
    // A target the run reached (XOR's fitness is never below 0): it would stop at once.
    let with_target = XOR.replace("[neat]", "fitness_target = -1e9\n[neat]");
    let reached = Experiment::parse(&crate::experiment::with_generations(&with_target, 5).unwrap()).unwrap();
    assert!(matches!(refused(&mut h, &id, reached), Refusal::Precondition(w) if w.contains("budget.fitness_target")));
    let cancelled = h.submit(budget(4));
    h.core.cancel(&cancelled, h.now).unwrap();
    h.collect();
    let why = refused(&mut h, &cancelled, budget(8));
    assert!(matches!(&why, Refusal::Precondition(w) if w.contains("is cancelled")), "{why}");
    assert_eq!(h.run(&id).state, RunState::Finished, "a refusal changes nothing");
    assert!(!h.writes.iter().any(|w| matches!(w, StoreWrite::Extend { .. })));
}

//! A network partition: a worker on its own host (a network namespace joined to this one by
//! a veth pair) loses its link for longer than its lease in the middle of a run, gets it
//! back, and the run ends identical to a clean one.
//!
//! The namespace needs root and iproute2; where either is missing the test says so and
//! passes without running (CI runs as root and has `ip`).

use neatwalk_tests::{Cluster, bin, outcome};
use std::process::Command;
use std::time::Duration;

/// A standing run long enough (tens of generations of a few hundred ms each) to be cut in
/// the middle and still have work for the partitioned worker once it is back.
const PARTITIONED: &str = "[experiment]\nname = \"partition\"\ntask = \"biped-stand\"\nseed = 11\n\
[budget]\ngenerations = 150\n[neat]\npreset = \"reference\"\npopulation_size = 32\nmax_population = 32\n\
[task]\nepisode_seconds = 4.0\n";

const LEASE_MS: u64 = 1000;

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// A namespace with one end of a veth pair; this side is `host_ip`, the namespace's side
/// `worker_ip`. Removed when dropped.
struct Partitionable {
    namespace: String,
    host_link: String,
    host_ip: String,
}

impl Partitionable {
    fn new() -> Result<Partitionable, String> {
        let id = std::process::id();
        let (namespace, host_link, far_link) = (format!("nwp{id}"), format!("nwh{id}"), format!("nww{id}"));
        // A /30 of its own per test process, so parallel CI jobs on one host do not meet.
        let (a, b) = ((id >> 6) % 250, (id & 63) * 4);
        let (host_ip, worker_ip) =
            (format!("10.{}.{a}.{}", 200 + (id % 50), b + 1), format!("10.{}.{a}.{}", 200 + (id % 50), b + 2));
        ip(&["netns", "add", &namespace])?;
        let made =
            Partitionable { namespace: namespace.clone(), host_link: host_link.clone(), host_ip: host_ip.clone() };
        ip(&["link", "add", &host_link, "type", "veth", "peer", "name", &far_link])?;
        ip(&["link", "set", &far_link, "netns", &namespace])?;
        ip(&["addr", "add", &format!("{host_ip}/30"), "dev", &host_link])?;
        ip(&["link", "set", &host_link, "up"])?;
        for args in [
            vec!["addr", "add", &*format!("{worker_ip}/30"), "dev", &far_link],
            vec!["link", "set", &far_link, "up"],
            vec!["link", "set", "lo", "up"],
        ] {
            let mut full = vec!["netns", "exec", &namespace, "ip"];
            full.extend(args);
            ip(&full)?;
        }
        Ok(made)
    }

    /// Cuts (`false`) or restores (`true`) the link.
    fn link(&self, up: bool) {
        ip(&["link", "set", &self.host_link, if up { "up" } else { "down" }]).expect("ip link set");
    }
}

impl Drop for Partitionable {
    fn drop(&mut self) {
        let _ = ip(&["link", "del", &self.host_link]);
        let _ = ip(&["netns", "del", &self.namespace]);
    }
}

#[test]
fn a_worker_cut_off_past_its_lease_rejoins_and_the_run_is_unchanged() {
    let net = match Partitionable::new() {
        Ok(n) => n,
        Err(why) => {
            eprintln!(
                "SKIPPED a_worker_cut_off_past_its_lease_rejoins_and_the_run_is_unchanged: no network namespace ({why})"
            );
            return;
        }
    };
    let reference = {
        let mut c = Cluster::new("partition-ref");
        c.start_coordinator().unwrap();
        c.add_worker(1).unwrap();
        let id = c.submit(PARTITIONED).unwrap();
        c.wait_finished(&id, Duration::from_secs(300)).unwrap();
        outcome(&c.report(&id).unwrap()).unwrap()
    };

    let mut c = Cluster::new("partition");
    c.lease_ms = LEASE_MS;
    c.listen_ip = "0.0.0.0".to_string();
    c.start_coordinator().unwrap();
    c.add_worker(1).unwrap(); // on this host: carries the run while the other is cut off
    let mut far = Command::new("ip");
    far.args(["netns", "exec", &net.namespace]).arg(bin("worker"));
    let far_addr = format!("http://{}:{}", net.host_ip, c.port);
    c.add_worker_via(far, &far_addr, 1).unwrap();
    let id = c.submit(PARTITIONED).unwrap();
    c.wait_generations(&id, 3, Duration::from_secs(120)).unwrap();

    net.link(false);
    std::thread::sleep(Duration::from_millis(3 * LEASE_MS));
    let during = c.status(&id).unwrap();
    assert_eq!(during["state"], "EXPERIMENT_STATE_RUNNING", "the cut must fall inside the run: {during}");
    net.link(true);
    // The worker on this host goes: the run can now only end if the one that was cut off
    // is back and working.
    drop(c.workers.remove(0));
    c.wait_finished(&id, Duration::from_secs(300)).unwrap();
    assert_eq!(outcome(&c.report(&id).unwrap()).unwrap(), reference);
}

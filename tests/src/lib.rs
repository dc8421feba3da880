//! Helpers for the cross-process tests in `tests/tests/`: the built `coordinator` and
//! `worker` binaries run as real processes on loopback ports, killed when dropped.
//!
//! The binaries are the ones `cargo test --workspace` builds next to the test
//! executables (`target/<profile>/`).

use anyhow::{Context, bail};
use neatwalk_coordinator::records::StatsRow;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

pub const CLIENT_TOKEN: &str = "client-token-for-tests";
pub const WORKER_TOKEN: &str = "worker-token-for-tests";

/// A built binary of the workspace.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe.parent().and_then(Path::parent).expect("target dir");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --workspace` (or `cargo test --workspace`)",
        path.display()
    );
    path
}

/// A fresh directory under the target dir.
pub fn scratch(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .join("test-scratch")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// A child process killed (SIGKILL) when dropped.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    /// Sends a signal (`-STOP`, `-CONT`, `-TERM`, `-KILL`) with kill(1).
    pub fn signal(&self, sig: &str) {
        let _ = Command::new("kill").arg(sig).arg(self.0.id().to_string()).status();
    }
}

/// A free loopback port.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("port")
}

/// A coordinator on a loopback port with its data dir, and any number of workers.
pub struct Cluster {
    pub port: u16,
    pub data: PathBuf,
    pub coordinator: Option<Proc>,
    pub workers: Vec<Proc>,
    pub lease_ms: u64,
    /// `(certificate, key)` for `serve --tls-cert --tls-key`: the cluster then speaks https.
    pub tls: Option<(PathBuf, PathBuf)>,
    /// The CA clients and workers trust (`--tls-ca`).
    pub ca: Option<PathBuf>,
    /// The port of `serve --metrics-listen`, when set.
    pub metrics_port: Option<u16>,
    /// The address `serve --listen` binds (loopback unless a test needs other hosts).
    pub listen_ip: String,
}

impl Cluster {
    pub fn new(name: &str) -> Cluster {
        Cluster {
            port: free_port(),
            data: scratch(name),
            coordinator: None,
            workers: Vec::new(),
            lease_ms: 10_000,
            tls: None,
            ca: None,
            metrics_port: None,
            listen_ip: "127.0.0.1".to_string(),
        }
    }

    pub fn addr(&self) -> String {
        match self.tls {
            // The certificate names localhost.
            Some(_) => format!("https://localhost:{}", self.port),
            None => format!("http://127.0.0.1:{}", self.port),
        }
    }

    /// Starts (or restarts) the coordinator and waits until it serves.
    pub fn start_coordinator(&mut self) -> anyhow::Result<()> {
        let mut serve = Command::new(bin("coordinator"));
        serve
            .args(["serve", "--listen", &format!("{}:{}", self.listen_ip, self.port), "--data"])
            .arg(self.data.join("store"))
            .args(["--lease-ms", &self.lease_ms.to_string()]);
        if let Some(port) = self.metrics_port {
            serve.args(["--metrics-listen", &format!("127.0.0.1:{port}")]);
        }
        if let Some((cert, key)) = &self.tls {
            serve.arg("--tls-cert").arg(cert).arg("--tls-key").arg(key);
        }
        let child = serve
            .env("NEATWALK_CLIENT_TOKEN", CLIENT_TOKEN)
            .env("NEATWALK_WORKER_TOKEN", WORKER_TOKEN)
            // Workers log a lost stream at warn level, which the crash tests cause on purpose.
            .env("RUST_LOG", "error")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(self.data.join("coordinator.log"))?)
            .spawn()?;
        self.coordinator = Some(Proc(child));
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) {
            if let Some(status) = self.coordinator.as_mut().and_then(|c| c.0.try_wait().ok().flatten()) {
                let log = std::fs::read_to_string(self.data.join("coordinator.log")).unwrap_or_default();
                bail!("the coordinator exited ({status}): {log}");
            }
            if self.cli(&["health"])?.status.success() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        bail!("the coordinator did not become healthy")
    }

    /// Starts one worker process.
    pub fn add_worker(&mut self, threads: usize) -> anyhow::Result<()> {
        self.add_worker_via(Command::new(bin("worker")), &self.addr(), threads)
    }

    /// Starts one worker process from `command` (the worker binary, or a wrapper such as
    /// `ip netns exec NS worker`), connecting to `addr`.
    pub fn add_worker_via(&mut self, mut worker: Command, addr: &str, threads: usize) -> anyhow::Result<()> {
        if let Some(ca) = &self.ca {
            worker.arg("--tls-ca").arg(ca);
        }
        let child = worker
            .args(["--connect", addr, "--threads", &threads.to_string()])
            .env("NEATWALK_WORKER_TOKEN", WORKER_TOKEN)
            // Workers log a lost stream at warn level, which the crash tests cause on purpose.
            .env("RUST_LOG", "error")
            .stdout(Stdio::null())
            .spawn()?;
        self.workers.push(Proc(child));
        Ok(())
    }

    /// Runs a client command of the coordinator binary.
    pub fn cli(&self, args: &[&str]) -> anyhow::Result<Output> {
        let mut c = Command::new(bin("coordinator"));
        if let Some(ca) = &self.ca {
            c.arg("--tls-ca").arg(ca);
        }
        Ok(c.args(["--addr", &self.addr()])
            .args(args)
            .env("NEATWALK_CLIENT_TOKEN", CLIENT_TOKEN)
            .env("RUST_LOG", "error")
            .output()?)
    }

    /// Submits an experiment's text; returns its id.
    pub fn submit(&self, text: &str) -> anyhow::Result<String> {
        let file = self.data.join(format!("exp-{}.toml", Instant::now().elapsed().as_nanos()));
        std::fs::write(&file, text)?;
        let out = self.cli(&["submit", file.to_str().context("path")?])?;
        if !out.status.success() {
            bail!("submit failed: {}", String::from_utf8_lossy(&out.stderr));
        }
        Ok(String::from_utf8(out.stdout)?.trim().to_string())
    }

    /// The experiment's status as JSON.
    pub fn status(&self, id: &str) -> anyhow::Result<serde_json::Value> {
        let out = self.cli(&["status", id, "--json"])?;
        if !out.status.success() {
            bail!("status failed: {}", String::from_utf8_lossy(&out.stderr));
        }
        Ok(serde_json::from_slice(&out.stdout)?)
    }

    /// Waits until the experiment has finished at least `generations` generations (or ended).
    pub fn wait_generations(&self, id: &str, generations: u64, timeout: Duration) -> anyhow::Result<serde_json::Value> {
        let start = Instant::now();
        loop {
            if let Ok(s) = self.status(id)
                && (s["generations_done"].as_u64() >= Some(generations) || s["state"] != "EXPERIMENT_STATE_RUNNING")
            {
                return Ok(s);
            }
            if start.elapsed() > timeout {
                bail!("experiment {id} did not reach generation {generations} in {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits for the experiment to finish; fails if it ends otherwise.
    pub fn wait_finished(&self, id: &str, timeout: Duration) -> anyhow::Result<()> {
        let s = self.wait_generations(id, u64::MAX, timeout)?;
        if s["state"] != "EXPERIMENT_STATE_FINISHED" {
            bail!("experiment ended as {s}");
        }
        Ok(())
    }

    /// Writes the results folder of an experiment and returns its path.
    pub fn report(&self, id: &str) -> anyhow::Result<PathBuf> {
        let out = self.data.join(format!("report-{id}"));
        let o = self.cli(&[
            "report",
            id,
            "--data",
            self.data.join("store").to_str().context("path")?,
            "--out",
            out.to_str().context("path")?,
        ])?;
        if !o.status.success() {
            bail!("report failed: {}", String::from_utf8_lossy(&o.stderr));
        }
        Ok(out)
    }
}

/// What must be identical between two runs of one experiment: `stats.csv` without the
/// timings, and the best genome of every generation.
pub fn outcome(results: &Path) -> anyhow::Result<String> {
    let mut out = String::new();
    for mut row in StatsRow::read_all(&results.join("stats.csv")).map_err(anyhow::Error::msg)? {
        (row.evaluations_per_second, row.wall_ms) = (0.0, 0.0);
        // Debug prints every float exactly (shortest round trip).
        out.push_str(&format!("{row:?}\n"));
    }
    let mut names: Vec<_> = std::fs::read_dir(results.join("best"))?.filter_map(|e| e.ok()).map(|e| e.path()).collect();
    names.sort();
    for p in names {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p)?)?;
        out.push_str(&format!("{} {} {}\n", v["genome_id"], v["fitness"], v["genome"]));
    }
    Ok(out)
}

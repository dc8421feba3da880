//! Prometheus metrics: `GET /metrics` on a listener of its own (`serve --metrics-listen`).
//!
//! The page is rendered from one snapshot of the core and the store writer
//! ([`crate::rpc::Coordinator::status`]); the HTTP side reads at most one small request
//! per connection, with a deadline, so a slow or hostile scraper holds nothing.

use crate::core::CoreStatus;
use crate::store::WriterStats;
use std::fmt::Write as _;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpListener;

/// Largest request read (a scrape is a few hundred bytes).
const MAX_REQUEST_BYTES: usize = 8 * 1024;
/// A connection that has not sent its request by then is closed.
const REQUEST_DEADLINE: Duration = Duration::from_secs(5);
/// Connections served at once; more wait in the kernel's backlog.
const MAX_CONNECTIONS: usize = 32;

/// The metrics page, in Prometheus' text format (version 0.0.4).
pub fn render(core: &CoreStatus, writer: &WriterStats) -> String {
    let mut page = String::new();
    let mut metric = |name: &str, kind: &str, help: &str, value: f64| {
        let _ = writeln!(page, "# HELP neatwalk_{name} {help}\n# TYPE neatwalk_{name} {kind}\nneatwalk_{name} {value}");
    };
    metric("workers", "gauge", "Workers connected.", core.workers as f64);
    metric("workers_benched", "gauge", "Worker identities benched (kept out of dispatch).", core.benched.len() as f64);
    metric("leases", "gauge", "Leases outstanding.", core.leases as f64);
    metric("jobs_queued", "gauge", "Episode jobs waiting for a worker.", core.queued as f64);
    metric("jobs_accepted_total", "counter", "Episode results accepted.", core.counters.jobs_accepted as f64);
    metric(
        "leases_expired_total",
        "counter",
        "Leases that expired without their results.",
        core.counters.leases_expired as f64,
    );
    metric("penalties_total", "counter", "Episodes given the penalty fitness.", core.counters.penalties as f64);
    metric("store_writes_total", "counter", "Store transactions written.", writer.writes as f64);
    metric("store_write_failures_total", "counter", "Store transactions that failed.", writer.failures as f64);
    metric("store_write_seconds_total", "counter", "Seconds spent writing the store.", writer.write_seconds);
    metric("store_write_seconds_max", "gauge", "The slowest store transaction (s).", writer.max_write_seconds);
    page
}

/// Serves `GET /metrics` on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    coordinator: crate::rpc::Coordinator,
    shutdown: impl std::future::Future<Output = ()>,
) {
    let slots = std::sync::Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    tokio::pin!(shutdown);
    loop {
        let permit = tokio::select! {
            _ = &mut shutdown => return,
            permit = slots.clone().acquire_owned() => permit.expect("the semaphore is never closed"),
        };
        let (stream, _) = tokio::select! {
            _ = &mut shutdown => return,
            accepted = listener.accept() => match accepted {
                Ok(accepted) => accepted,
                Err(e) => {
                    tracing::warn!(error = %e, "metrics: accept failed");
                    continue;
                }
            },
        };
        let coordinator = coordinator.clone();
        tokio::spawn(async move {
            let _permit = permit;
            let _ = tokio::time::timeout(REQUEST_DEADLINE, answer(stream, coordinator)).await;
        });
    }
}

async fn answer(mut stream: tokio::net::TcpStream, coordinator: crate::rpc::Coordinator) -> std::io::Result<()> {
    let mut request = Vec::with_capacity(512);
    let mut buf = [0u8; 1024];
    while !request.windows(4).any(|w| w == b"\r\n\r\n") {
        let n = stream.read(&mut buf).await?;
        if n == 0 || request.len() + n > MAX_REQUEST_BYTES {
            return Ok(());
        }
        request.extend_from_slice(&buf[..n]);
    }
    let line = request.split(|&b| b == b'\r').next().unwrap_or_default();
    let (status, kind, body) = if line.starts_with(b"GET /metrics ") || line.starts_with(b"GET /metrics?") {
        let (core, writer) = coordinator.status();
        ("200 OK", "text/plain; version=0.0.4; charset=utf-8", render(&core, &writer))
    } else {
        ("404 Not Found", "text/plain; charset=utf-8", "only GET /metrics is served here\n".to_string())
    };
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes()).await?;
    stream.write_all(body.as_bytes()).await?;
    stream.shutdown().await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_is_prometheus_text_with_every_figure() {
        let mut core = CoreStatus { workers: 3, queued: 17, ..Default::default() };
        core.counters.jobs_accepted = 1234;
        core.benched.insert("liar".into(), "results for genomes not leased to it".into());
        let writer = WriterStats { writes: 9, failures: 0, write_seconds: 0.25, max_write_seconds: 0.05 };
        let page = render(&core, &writer);
        for line in [
            "neatwalk_workers 3",
            "neatwalk_jobs_queued 17",
            "neatwalk_jobs_accepted_total 1234",
            "neatwalk_workers_benched 1",
            "neatwalk_store_writes_total 9",
            "neatwalk_store_write_seconds_total 0.25",
            "# TYPE neatwalk_penalties_total counter",
        ] {
            assert!(page.lines().any(|l| l == line), "{line:?} missing from\n{page}");
        }
        // Every sample line is `name value` with a number; every name has HELP and TYPE.
        for l in page.lines().filter(|l| !l.starts_with('#')) {
            let (name, value) = l.split_once(' ').unwrap();
            assert!(value.parse::<f64>().is_ok(), "{l}");
            assert!(page.contains(&format!("# TYPE {name} ")), "{name}");
        }
    }
}

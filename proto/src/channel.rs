//! Reaching a coordinator: `http://` plainly, `https://` over TLS trusting the system's
//! roots (and `SSL_CERT_FILE`) plus, when given, a private CA (`--tls-ca`), so a
//! self-signed coordinator is reachable without touching the system's trust store.

use std::time::Duration;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

/// Why a coordinator cannot be reached.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    #[error("{0:?} is not a coordinator URL (http://host:port or https://host:port)")]
    Url(String),
    #[error("--tls-ca {path}: {problem}")]
    Ca { path: String, problem: String },
    #[error("cannot reach the coordinator at {url}: {source}")]
    Transport { url: String, source: tonic::transport::Error },
}

/// The endpoint of `url`; `ca` is a PEM file of extra trusted roots.
pub fn endpoint(url: &str, ca: Option<&std::path::Path>) -> Result<Endpoint, ConnectError> {
    let mut e = Endpoint::from_shared(url.to_string())
        .map_err(|_| ConnectError::Url(url.to_string()))?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true)
        .http2_keep_alive_interval(Duration::from_secs(10));
    if url.starts_with("https://") {
        let mut tls = ClientTlsConfig::new().with_native_roots();
        if let Some(path) = ca {
            let problem = |problem: String| ConnectError::Ca { path: path.display().to_string(), problem };
            let pem = std::fs::read(path).map_err(|e| problem(e.to_string()))?;
            if !String::from_utf8_lossy(&pem).contains("-----BEGIN CERTIFICATE-----") {
                return Err(problem("no PEM certificate in the file".into()));
            }
            tls = tls.ca_certificate(Certificate::from_pem(pem));
        }
        e = e.tls_config(tls).map_err(|source| ConnectError::Transport { url: url.to_string(), source })?;
    } else if ca.is_some() {
        tracing::warn!(url, "--tls-ca is ignored for a plain http:// URL");
    }
    Ok(e)
}

/// Connects to `url` (see [`endpoint`]).
pub async fn connect(url: &str, ca: Option<&std::path::Path>) -> Result<Channel, ConnectError> {
    endpoint(url, ca)?.connect().await.map_err(|source| ConnectError::Transport { url: url.to_string(), source })
}

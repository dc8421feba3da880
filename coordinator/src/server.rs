//! Serving: both services, gRPC health and reflection, tokens, optional TLS, message
//! size limits, and a clean shutdown.

use crate::auth::{Role, Tokens};
use crate::rpc::Coordinator;
use crate::store::Store;
use anyhow::{Context, bail};
use neatwalk_proto::v1::experiment_service_server::ExperimentServiceServer;
use neatwalk_proto::v1::worker_service_server::WorkerServiceServer;
use rustls_pki_types::pem::PemObject;
use std::path::{Path, PathBuf};
use tokio::net::TcpListener;
use tonic::service::interceptor::InterceptedService;

/// Largest message either side accepts (a generation of large genomes fits easily).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// How to serve.
pub struct ServeOptions {
    pub data_dir: PathBuf,
    pub tokens: Tokens,
    /// PEM certificate and key, for TLS.
    pub tls: Option<(PathBuf, PathBuf)>,
    /// How long a lease lives without a heartbeat.
    pub lease: std::time::Duration,
    /// Where `GET /metrics` (Prometheus) is served; `None`: nowhere.
    pub metrics: Option<TcpListener>,
}

/// Accepted connections with Nagle's algorithm off: small result messages would
/// otherwise wait for a delayed ACK (40 ms a generation on loopback).
fn incoming(listener: TcpListener) -> impl tokio_stream::Stream<Item = std::io::Result<tokio::net::TcpStream>> {
    use tokio_stream::StreamExt;
    tokio_stream::wrappers::TcpListenerStream::new(listener).map(|s| {
        let s = s?;
        s.set_nodelay(true)?;
        Ok(s)
    })
}

/// Reads and checks a PEM certificate chain and its private key, so that a garbage or
/// mismatched pair is refused at start-up, naming the file, not at the first handshake.
pub fn tls_identity(cert: &Path, key: &Path) -> anyhow::Result<tonic::transport::ServerTlsConfig> {
    let read = |p: &Path, what: &str, marker: &str| -> anyhow::Result<Vec<u8>> {
        let bytes = std::fs::read(p).with_context(|| format!("--tls-{what} {}: cannot read", p.display()))?;
        if !String::from_utf8_lossy(&bytes).contains(marker) {
            bail!("--tls-{what} {}: no PEM {what} in the file", p.display());
        }
        Ok(bytes)
    };
    let (c, k) = (read(cert, "cert", "-----BEGIN CERTIFICATE-----")?, read(key, "key", "PRIVATE KEY-----")?);
    // rustls checks that the key is the certificate's and that both parse. The provider is
    // ring's, the one tonic's `tls-ring` serves with (deprecated in rustls 0.23.48 for its
    // lack of post-quantum key exchange, which a check of a key pair does not use).
    let certs: Vec<_> = rustls_pki_types::CertificateDer::pem_slice_iter(&c)
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("--tls-cert {}: {e}", cert.display()))?;
    let private = rustls_pki_types::PrivateKeyDer::from_pem_slice(&k)
        .map_err(|e| anyhow::anyhow!("--tls-key {}: {e}", key.display()))?;
    #[allow(deprecated)]
    let provider = tokio_rustls::rustls::crypto::ring::default_provider();
    tokio_rustls::rustls::ServerConfig::builder_with_provider(std::sync::Arc::new(provider))
        .with_safe_default_protocol_versions()?
        .with_no_client_auth()
        .with_single_cert(certs, private)
        .map_err(|e| anyhow::anyhow!("--tls-cert {} / --tls-key {}: {e}", cert.display(), key.display()))?;
    Ok(tonic::transport::ServerTlsConfig::new().identity(tonic::transport::Identity::from_pem(c, k)))
}

/// Opens the store, resumes its experiments, and serves on `listener` until `shutdown`
/// resolves.
pub async fn serve(
    listener: TcpListener,
    options: ServeOptions,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let store = Store::open(&options.data_dir)?;
    let domain = neatwalk_eval::registry::determinism_domain();
    let coordinator = Coordinator::open(store, domain, options.lease, &options.data_dir)?;
    // The ticker stops with the server.
    // Dropped when the server ends, which ends the ticker and the metrics listener.
    let (stopped, _) = tokio::sync::watch::channel(());
    let mut stop = stopped.subscribe();
    coordinator.spawn_ticker(async move {
        let _ = stop.changed().await;
    });
    if let Some(metrics) = options.metrics {
        tracing::info!(addr = %metrics.local_addr()?, "metrics serving");
        let mut stop = stopped.subscribe();
        tokio::spawn(crate::metrics::serve(metrics, coordinator.clone(), async move {
            let _ = stop.changed().await;
        }));
    }
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<ExperimentServiceServer<Coordinator>>().await;
    health_reporter.set_serving::<WorkerServiceServer<Coordinator>>().await;
    // Both reflection versions: grpcurl speaks v1, grpcio-reflection and older tools v1alpha.
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(neatwalk_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection().build_v1()?;
    let reflection_v1alpha = reflection().build_v1alpha()?;
    let (client_tokens, worker_tokens) = (options.tokens.clone(), options.tokens.clone());
    let experiments = InterceptedService::new(
        ExperimentServiceServer::new(coordinator.clone())
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES),
        move |r| client_tokens.check(Role::Client, r),
    );
    let workers = InterceptedService::new(
        WorkerServiceServer::new(coordinator)
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES),
        move |r| worker_tokens.check(Role::Worker, r),
    );
    let mut builder = tonic::transport::Server::builder();
    if let Some((cert, key)) = &options.tls {
        builder = builder.tls_config(tls_identity(cert, key)?)?;
    }
    tracing::info!(addr = %listener.local_addr()?, data = %options.data_dir.display(), "coordinator serving");
    builder
        .add_service(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(workers)
        .add_service(experiments)
        .serve_with_incoming_shutdown(incoming(listener), shutdown)
        .await?;
    drop(stopped);
    Ok(())
}

//! Serving: both services, gRPC health and reflection, tokens, optional TLS, message
//! size limits, and a clean shutdown.

use crate::auth::{Role, Tokens};
use crate::rpc::Coordinator;
use crate::store::Store;
use neatwalk_proto::v1::experiment_service_server::ExperimentServiceServer;
use neatwalk_proto::v1::worker_service_server::WorkerServiceServer;
use std::path::PathBuf;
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

/// Opens the store, resumes its experiments, and serves on `listener` until `shutdown`
/// resolves.
pub async fn serve(
    listener: TcpListener,
    options: ServeOptions,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let store = Store::open(&options.data_dir)?;
    let coordinator = Coordinator::open(store, neatwalk_worker::registry::determinism_domain(), options.lease)?;
    // The ticker stops with the server.
    let (stopped, stop) = tokio::sync::oneshot::channel::<()>();
    coordinator.spawn_ticker(async move {
        let _ = stop.await;
    });
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter.set_serving::<ExperimentServiceServer<Coordinator>>().await;
    health_reporter.set_serving::<WorkerServiceServer<Coordinator>>().await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(neatwalk_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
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
        let identity = tonic::transport::Identity::from_pem(std::fs::read(cert)?, std::fs::read(key)?);
        builder = builder.tls_config(tonic::transport::ServerTlsConfig::new().identity(identity))?;
    }
    tracing::info!(addr = %listener.local_addr()?, data = %options.data_dir.display(), "coordinator serving");
    builder
        .add_service(health)
        .add_service(reflection)
        .add_service(workers)
        .add_service(experiments)
        .serve_with_incoming_shutdown(incoming(listener), shutdown)
        .await?;
    drop(stopped);
    Ok(())
}

//! Logging set-up shared by every binary: `tracing` to stderr, filtered by `RUST_LOG`,
//! with colours only when stderr is a terminal (log files and collectors get plain text).

/// Installs the subscriber; `default` is the filter used when `RUST_LOG` is unset.
pub fn init(default: &str) {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| default.into()))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}

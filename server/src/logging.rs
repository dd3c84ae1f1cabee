//! The server's log, as every binary that runs it sets it up: to stderr, `RUST_LOG` filtering,
//! Zenoh's and sqlx's chatter at `warn` unless asked for, colour only on a terminal.

/// Installs the log for the process (once, first thing in `main`).
pub fn init() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn,zenoh_ext=warn,sqlx=warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

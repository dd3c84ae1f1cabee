//! The log, as both binaries write it: to stderr (journald takes it from there under systemd),
//! filtered as `RUST_LOG` says, as text for a terminal or as one JSON object a line for journald
//! and Loki. The JSON fields are stable: `timestamp` (RFC 3339, UTC), `level` (`ERROR` ...
//! `TRACE`), `target` (the module), `message`, then the event's own fields by name (README,
//! "Logs").

use std::io::IsTerminal as _;

/// How log lines are written.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines, coloured on a terminal.
    #[default]
    Text,
    /// One JSON object a line.
    Json,
}

/// The log's settings, as flags of every subcommand (and so keys of a configuration file).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LogArgs {
    /// How log lines are written to stderr: `text`, or `json` (one object a line, for journald
    /// or Loki).
    #[arg(long, global = true, env = "FLEET_LOG_FORMAT", value_enum, default_value_t)]
    pub log_format: LogFormat,
    /// What is logged, as `RUST_LOG` spells it (`info`, `warn,server::ingest=debug`, ...).
    #[arg(long, global = true, env = "RUST_LOG", value_parser = filter)]
    pub log_filter: Option<String>,
}

impl LogArgs {
    /// The log's settings from the environment alone, for a binary without these flags.
    pub fn from_env() -> Self {
        let format = match std::env::var("FLEET_LOG_FORMAT").as_deref() {
            Ok("json") => LogFormat::Json,
            _ => LogFormat::Text,
        };
        LogArgs { log_format: format, log_filter: std::env::var("RUST_LOG").ok() }
    }
}

/// A filter as `RUST_LOG` spells it, refused with the reason if it is not one (an empty one
/// would log nothing, warnings included).
fn filter(s: &str) -> Result<String, String> {
    if s.trim().is_empty() {
        return Err("an empty filter logs nothing: give a level such as `info`".into());
    }
    tracing_subscriber::EnvFilter::builder().parse(s).map(|_| s.to_owned()).map_err(|e| e.to_string())
}

/// Installs the log for the process (once, as soon as the arguments are parsed); `default_filter`
/// applies when none is given.
pub fn init(args: &LogArgs, default_filter: &str) {
    let filter = args
        .log_filter
        .as_deref()
        .and_then(|f| tracing_subscriber::EnvFilter::try_new(f).ok())
        .unwrap_or_else(|| default_filter.into());
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr);
    match args.log_format {
        LogFormat::Text => builder.with_ansi(std::io::stderr().is_terminal()).init(),
        LogFormat::Json => builder.json().flatten_event(true).with_current_span(false).with_span_list(false).init(),
    }
}

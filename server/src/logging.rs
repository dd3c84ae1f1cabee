//! The server's log, as every binary that runs it sets it up (`settings::log`): Zenoh's and
//! sqlx's chatter at `warn` unless asked for.

use settings::log::LogArgs;

/// What is logged when neither `--log-filter` nor `RUST_LOG` says.
pub const DEFAULT_FILTER: &str = "info,zenoh=warn,zenoh_ext=warn,sqlx=warn";

/// Installs the log for the process (once, first thing in `main`).
pub fn init(args: &LogArgs) {
    settings::log::init(args, DEFAULT_FILTER);
}

//! How the fleet's binaries take their settings: flags (clap), their environment variables, one
//! TOML file below both ([`file`]), and the log they set up ([`log`]).

pub mod file;
pub mod log;

use std::path::PathBuf;

pub use file::{Error, parse};

/// The flags of a command that reads a configuration file.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ConfigArgs {
    /// A TOML file of this command's settings, each key a flag without its dashes
    /// (`retain-raw = 14`); a flag or an environment variable overrides it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print every setting as a configuration file would hold it, and exit: `settings` (the
    /// default) with where each value came from (flag, environment, file, default), `example`
    /// as a commented file.
    #[arg(long, value_enum, num_args = 0..=1, require_equals = true, default_missing_value = "settings")]
    pub print_config: Option<file::Print>,
}

/// The manual page (roff) of the command `C`, as the packages install it in section 1.
pub fn manual_page<C: clap::CommandFactory>() -> std::io::Result<Vec<u8>> {
    let mut page = Vec::new();
    clap_mangen::Man::new(C::command()).render(&mut page)?;
    Ok(page)
}

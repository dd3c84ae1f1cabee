//! How a fleet peer joins the Zenoh network: the options and command-line flags both binaries
//! share, and the error of a Zenoh call. Sessions are opened here; what travels on them is
//! [`crate::wire`].

use std::path::PathBuf;
use zenoh::{Config, Session};

/// A Zenoh failure, with what was being done.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The configuration was refused.
    #[error("zenoh configuration: {0}")]
    Config(String),
    /// A Zenoh call failed.
    #[error("zenoh: {what}: {reason}")]
    Zenoh { what: String, reason: String },
}

/// Maps a Zenoh error to a [`BusError`] saying what was being done.
pub fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> BusError {
    let what = what.into();
    move |e| BusError::Zenoh { what, reason: e.to_string() }
}

/// How to join the Zenoh network. Shared by the agent and the server.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ZenohOptions {
    /// Endpoints to connect to (`tcp/host:port`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// A json5 Zenoh configuration file, passed through (routers, TLS, user/password auth).
    pub config_file: Option<PathBuf>,
    /// Whether to discover peers by UDP multicast (off unless asked: fleets name their routers).
    pub multicast_scouting: bool,
}

/// The command-line flags that make [`ZenohOptions`], shared by `fleet-agent` and `fleet-server`.
#[derive(Debug, Clone, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh endpoint to connect to, e.g. `tcp/192.168.1.10:7447` (repeatable).
    #[arg(long, env = "FLEET_ZENOH_CONNECT", value_delimiter = ',')]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on, e.g. `tcp/0.0.0.0:7448` (repeatable).
    #[arg(long, env = "FLEET_ZENOH_LISTEN", value_delimiter = ',')]
    pub listen: Vec<String>,
    /// Zenoh json5 configuration file, passed through (routers, TLS, user/password auth).
    #[arg(long, env = "FLEET_ZENOH_CONFIG")]
    pub zenoh_config: Option<PathBuf>,
    /// Discover peers by UDP multicast.
    #[arg(long)]
    pub multicast_scouting: bool,
}

impl ZenohArgs {
    /// The options these flags describe.
    pub fn options(&self) -> ZenohOptions {
        ZenohOptions {
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            config_file: self.zenoh_config.clone(),
            multicast_scouting: self.multicast_scouting,
        }
    }
}

impl ZenohOptions {
    /// The Zenoh configuration: the file (if any), then the endpoints and scouting given here.
    pub fn to_config(&self) -> Result<Config, BusError> {
        let mut c = match &self.config_file {
            Some(path) => {
                Config::from_file(path).map_err(|e| BusError::Config(format!("cannot use {}: {e}", path.display())))?
            }
            None => Config::default(),
        };
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        let set = |c: &mut Config, key: &str, value: String| {
            c.insert_json5(key, &value).map_err(|e| BusError::Config(format!("{key} = {value}: {e}")))
        };
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", list(&self.listen))?;
        }
        if self.config_file.is_none() || self.multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        }
        Ok(c)
    }

    /// Opens a session.
    pub async fn open(&self) -> Result<Session, BusError> {
        zenoh::open(self.to_config()?).await.map_err(zerr("opening the session"))
    }
}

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

/// How long (µs) a message that must not be dropped waits for room in a congested link before
/// Zenoh gives the transport up: a minute (Zenoh's default is 5 s).
pub const BLOCK_WAIT_US: u64 = 60_000_000;

/// The largest message Zenoh reassembles (bytes): a fleet message is at most
/// [`crate::wire::MAX_MESSAGE_BYTES`], so a peer cannot make a session buffer more than this
/// (Zenoh's default is 1 GiB); larger fragmented messages are dropped by Zenoh before any copy.
pub const MAX_REASSEMBLED_BYTES: usize = 1024 * 1024;

/// How to join the Zenoh network. Shared by the agent and the server.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ZenohOptions {
    /// Endpoints to connect to (`tcp/host:port`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// A json5 Zenoh configuration file, passed through (routers, mutual TLS, access control).
    pub config_file: Option<PathBuf>,
    /// Whether to discover peers by UDP multicast (off unless asked: fleets name their routers).
    pub multicast_scouting: bool,
    /// Zenoh's mode; `None` keeps the file's, else [`Self::fallback_mode`].
    pub mode: Option<ZenohMode>,
    /// The mode when neither [`Self::mode`] nor the file names one; `None` is Zenoh's `peer`.
    /// The server's bus falls back to `router`: it is the hub the robots connect to.
    pub fallback_mode: Option<ZenohMode>,
}

/// How a session takes part in the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZenohMode {
    /// Talks to the peers it reaches (the agents).
    Peer,
    /// Routes for the sessions that connect to it (the server: robots connect to it).
    Router,
    /// Talks only through the one router or peer it connects to.
    Client,
}

impl ZenohMode {
    /// Zenoh's name of the mode.
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Router => "router",
            ZenohMode::Client => "client",
        }
    }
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
    /// Zenoh json5 configuration file, passed through (routers, mutual TLS, access control).
    #[arg(long, env = "FLEET_ZENOH_CONFIG")]
    pub zenoh_config: Option<PathBuf>,
    /// Discover peers by UDP multicast.
    #[arg(long)]
    pub multicast_scouting: bool,
    /// Zenoh mode (peer, client, router); default the file's, else peer for a robot and router for
    /// the server. A client needs what it
    /// connects to to be up when it starts.
    #[arg(long, env = "FLEET_ZENOH_MODE", value_parser = parse_mode)]
    pub zenoh_mode: Option<ZenohMode>,
}

fn parse_mode(s: &str) -> Result<ZenohMode, String> {
    match s {
        "peer" => Ok(ZenohMode::Peer),
        "client" => Ok(ZenohMode::Client),
        "router" => Ok(ZenohMode::Router),
        other => Err(format!("must be peer, client or router, got {other:?}")),
    }
}

impl ZenohArgs {
    /// The options these flags describe.
    pub fn options(&self) -> ZenohOptions {
        ZenohOptions {
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            config_file: self.zenoh_config.clone(),
            multicast_scouting: self.multicast_scouting,
            mode: self.zenoh_mode,
            fallback_mode: None,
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
        let file_names_a_mode = c.get_json("mode").is_ok_and(|m| m != "null");
        match (self.mode, self.fallback_mode) {
            (Some(mode), _) => set(&mut c, "mode", format!("\"{}\"", mode.as_str()))?,
            (None, Some(fallback)) if !file_names_a_mode => set(&mut c, "mode", format!("\"{}\"", fallback.as_str()))?,
            _ => {}
        }
        if self.config_file.is_none() || self.multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        }
        if self.config_file.is_none() {
            // Zenoh closes a transport when a blocking message waits longer than this for room in
            // the link's queue (5 s by default). A server that is busy writing is slow, not gone:
            // its peers wait for it (back-pressure) rather than drop the link and lose what is
            // queued. A gone peer is found by the link's lease, not by this.
            set(
                &mut c,
                "transport/link/tx/queue/congestion_control/block/wait_before_close",
                BLOCK_WAIT_US.to_string(),
            )?;
            set(&mut c, "transport/link/rx/max_message_size", MAX_REASSEMBLED_BYTES.to_string())?;
        }
        Ok(c)
    }

    /// Opens a session.
    pub async fn open(&self) -> Result<Session, BusError> {
        zenoh::open(self.to_config()?).await.map_err(zerr("opening the session"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode_of(opts: &ZenohOptions) -> String {
        opts.to_config().expect("config").get_json("mode").expect("mode")
    }

    #[test]
    fn the_mode_is_the_flag_then_the_file_then_the_fallback() {
        let dir = tempfile::tempdir().expect("dir");
        let file = dir.path().join("peer.json5");
        std::fs::write(&file, r#"{ mode: "peer" }"#).expect("write");
        let router = Some(ZenohMode::Router);
        // (flag, file, fallback, expected mode)
        let table = [
            (None, None, None, "null"),
            (None, None, router, "\"router\""),
            (Some(ZenohMode::Client), None, router, "\"client\""),
            (None, Some(file.clone()), router, "\"peer\""),
            (Some(ZenohMode::Router), Some(file.clone()), None, "\"router\""),
        ];
        for (mode, config_file, fallback_mode, expected) in table {
            let opts =
                ZenohOptions { mode, config_file: config_file.clone(), fallback_mode, ..ZenohOptions::default() };
            assert_eq!(mode_of(&opts), expected, "flag {mode:?}, file {config_file:?}, fallback {fallback_mode:?}");
        }
    }
}

//! How a fleet peer joins the Zenoh network: the options and command-line flags both binaries
//! share, and the error of a Zenoh call. Sessions are opened here; what travels on them is
//! `proto::wire`, the protocol, which knows nothing of Zenoh.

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

/// The priority of everything that may wait for room in a congested link (congestion control
/// `Block`): robots' samples and info, their caches' replies, and the server's queries to robots
/// (an answer travels at its query's priority). Zenoh's own periodic messages (an advanced
/// publisher's heartbeat) go at the default priority from a task on its one network thread, and a
/// message waits for the lock of its priority's queue while a blocked one holds it
/// (eclipse-zenoh/zenoh#2584). A heartbeat behind a blocked sample held that thread, and with it
/// the tasks of the QUIC links Zenoh connected from it (quinn spawns them where a link is opened):
/// the link could not drain, so nothing unblocked until Zenoh closed the transport
/// (BENCHMARKS.md). On a queue of its own, a blocked sample holds only its own publishers.
pub const BLOCKING_PRIORITY: zenoh::qos::Priority = zenoh::qos::Priority::DataHigh;

/// A robot's cache of its last `samples` messages, its replies (what a server recovers from it)
/// at [`BLOCKING_PRIORITY`] like the samples themselves: they block as the samples do.
pub fn cache(samples: usize) -> zenoh_ext::CacheConfig {
    zenoh_ext::CacheConfig::default()
        .max_samples(samples)
        .replies_config(zenoh_ext::RepliesConfig::default().priority(BLOCKING_PRIORITY))
}

/// The largest message Zenoh reassembles (bytes): a fleet message is at most
/// [`proto::wire::MAX_MESSAGE_BYTES`], so a peer cannot make a session buffer more than this
/// (Zenoh's default is 1 GiB); larger fragmented messages are dropped by Zenoh before any copy.
pub const MAX_REASSEMBLED_BYTES: usize = 1024 * 1024;

/// Where a router listens when nobody said: loopback, Zenoh's port.
pub const DEFAULT_ROUTER_LISTEN: &str = "tcp/127.0.0.1:7447";
/// Where a peer listens when nobody said: loopback, any free port.
pub const DEFAULT_PEER_LISTEN: &str = "tcp/127.0.0.1:0";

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
        // Zenoh's own default listens on every interface (a router on tcp/[::]:7447, a peer on
        // tcp/[::]:0): nobody asked for that. Unless the flags or the file name endpoints, a
        // router that connects nowhere listens on loopback, a peer on a loopback port of the
        // system's choosing (so the peers of one machine still reach each other directly, as
        // ROS 2's rmw_zenoh does), and anything else not at all. A peer that scouts by multicast
        // keeps Zenoh's, since the peers it finds must reach it.
        let default_listen = Config::default().get_json("listen/endpoints").ok();
        if c.get_json("listen/endpoints").ok() == default_listen && !self.multicast_scouting {
            let endpoints = match mode_of(&c) {
                ZenohMode::Router if self.connect.is_empty() => format!("[\"{DEFAULT_ROUTER_LISTEN}\"]"),
                ZenohMode::Peer => format!("[\"{DEFAULT_PEER_LISTEN}\"]"),
                _ => "[]".to_owned(),
            };
            set(&mut c, "listen/endpoints", endpoints)?;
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

/// The mode a configuration runs in (Zenoh's default is peer).
pub fn mode_of(c: &Config) -> ZenohMode {
    match c.get_json("mode").as_deref() {
        Ok("\"router\"") => ZenohMode::Router,
        Ok("\"client\"") => ZenohMode::Client,
        _ => ZenohMode::Peer,
    }
}

/// The endpoints a configuration listens on, for its mode.
pub fn listen_endpoints(c: &Config) -> Vec<String> {
    let Ok(json) = c.get_json("listen/endpoints") else { return Vec::new() };
    let Ok(value) = serde_json::from_str::<serde_json::Value>(&json) else { return Vec::new() };
    // Either a list, or one list per mode.
    let list = match &value {
        serde_json::Value::Object(by_mode) => by_mode.get(mode_of(c).as_str()).cloned().unwrap_or_default(),
        other => other.clone(),
    };
    list.as_array().into_iter().flatten().filter_map(|e| e.as_str().map(str::to_owned)).collect()
}

/// The endpoints of `c` that accept anyone who can reach them: off loopback, and neither mutual
/// TLS (client certificates required) nor access control stands in the way. TLS that does not
/// ask for client certificates encrypts, but admits anyone: it is as open as plain TCP.
pub fn open_listeners(c: &Config) -> Vec<String> {
    // Access control stands in the way only when what it does not name is denied: without client
    // certificates no rule's subject matches, so the default is all that applies.
    let acl = json_is_true(c, "access_control/enabled")
        && c.get_json("access_control/default_permission").is_ok_and(|v| v.trim() == "\"deny\"");
    let checked = Checks { mtls: json_is_true(c, "transport/link/tls/enable_mtls"), acl };
    listen_endpoints(c).into_iter().filter(|e| !is_private_endpoint(e, checked)).collect()
}

/// What a configuration checks of every peer.
#[derive(Debug, Clone, Copy, Default)]
struct Checks {
    /// Client certificates required of TLS and QUIC peers.
    mtls: bool,
    /// Zenoh's access control on.
    acl: bool,
}

fn json_is_true(c: &Config, key: &str) -> bool {
    c.get_json(key).is_ok_and(|v| v.trim() == "true")
}

/// An endpoint that authenticates its peers (TLS or QUIC with client certificates required, in
/// the configuration or the endpoint's own `#enable_mtls=true`; or any TLS under access
/// control), or that only this machine reaches (loopback).
fn is_private_endpoint(endpoint: &str, checks: Checks) -> bool {
    let Some((protocol, rest)) = endpoint.split_once('/') else { return false };
    if matches!(protocol, "tls" | "quic") {
        // The endpoint's own `enable_mtls` overrides the configuration's (as Zenoh reads them).
        let own = rest.split_once('#').map(|(_, config)| config).unwrap_or_default();
        let own_mtls = own.split(';').find_map(|kv| {
            let (k, v) = kv.split_once('=')?;
            k.trim().eq_ignore_ascii_case("enable_mtls").then(|| v.trim().eq_ignore_ascii_case("true"))
        });
        if own_mtls.unwrap_or(checks.mtls) || checks.acl {
            return true;
        }
    }
    let address = rest.split(['#', '?']).next().unwrap_or_default();
    let host = address.rsplit_once(':').map_or(address, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_what_was_asked_for_is_listened_on() {
        let dir = tempfile::tempdir().expect("dir");
        let file = dir.path().join("listens.json5");
        std::fs::write(&file, r#"{ listen: { endpoints: ["tls/0.0.0.0:7448"] } }"#).expect("write");
        let router = Some(ZenohMode::Router);
        let flags = vec!["tcp/127.0.0.1:9000".to_owned()];
        let robot = vec!["tcp/127.0.0.1:9001".to_owned()];
        // (connect, listen flags, file, fallback mode, multicast, expected endpoints)
        type Row = (Vec<String>, Vec<String>, Option<PathBuf>, Option<ZenohMode>, bool, Vec<&'static str>);
        let table: [Row; 9] = [
            (vec![], vec![], None, None, false, vec![DEFAULT_PEER_LISTEN]),
            (robot.clone(), vec![], None, None, false, vec![DEFAULT_PEER_LISTEN]),
            (robot.clone(), vec![], None, Some(ZenohMode::Client), false, vec![]),
            (vec![], vec![], None, router, false, vec![DEFAULT_ROUTER_LISTEN]),
            (robot.clone(), vec![], None, router, false, vec![]),
            (vec![], flags.clone(), None, router, false, vec!["tcp/127.0.0.1:9000"]),
            (robot.clone(), flags.clone(), None, None, false, vec!["tcp/127.0.0.1:9000"]),
            (vec![], vec![], Some(file.clone()), router, false, vec!["tls/0.0.0.0:7448"]),
            (vec![], vec![], None, None, true, vec!["tcp/[::]:0"]),
        ];
        for (connect, listen, config_file, fallback_mode, multicast_scouting, expected) in table {
            let opts = ZenohOptions {
                connect: connect.clone(),
                listen: listen.clone(),
                config_file: config_file.clone(),
                fallback_mode,
                multicast_scouting,
                ..ZenohOptions::default()
            };
            let c = opts.to_config().expect("config");
            assert_eq!(
                listen_endpoints(&c),
                expected,
                "connect {connect:?}, listen {listen:?}, file {config_file:?}, fallback {fallback_mode:?}, \
                 multicast {multicast_scouting}"
            );
        }
    }

    #[test]
    fn open_listeners_are_plain_ones_off_loopback() {
        let mutual = Checks { mtls: true, acl: false };
        // (endpoint, open to anyone who reaches it, under mutual TLS)
        let table = [
            ("tcp/127.0.0.1:7447", false),
            ("tcp/127.9.9.9:7447", false),
            ("tcp/[::1]:7447", false),
            ("tcp/localhost:7447", false),
            ("tcp/0.0.0.0:7447", true),
            ("tcp/[::]:7447", true),
            ("tcp/192.168.1.10:7447#iface=eth0", true),
            ("tcp/robots.example:7447", true),
            ("tls/0.0.0.0:7448", false),
            ("udp/127.0.0.1:7447", false),
            ("udp/10.0.0.1:7447", true),
            ("garbage", true),
        ];
        for (endpoint, open) in table {
            assert_eq!(!is_private_endpoint(endpoint, mutual), open, "{endpoint}");
        }
    }

    #[test]
    fn tls_without_client_certificates_or_access_control_is_open() {
        let none = Checks::default();
        // (endpoint, checks, open)
        let table = [
            ("quic/0.0.0.0:7448", none, true),
            ("tls/0.0.0.0:7448", none, true),
            ("tls/[::]:7448", none, true),
            ("quic/127.0.0.1:7448", none, false),
            ("quic/0.0.0.0:7448", Checks { mtls: true, acl: false }, false),
            ("quic/0.0.0.0:7448", Checks { mtls: false, acl: true }, false),
            ("tls/0.0.0.0:7448#enable_mtls=true", none, false),
            ("tls/0.0.0.0:7448#root_ca_certificate=ca.pem;enable_mtls=true", none, false),
            ("tls/0.0.0.0:7448#enable_mtls=false", none, true),
            ("quic/0.0.0.0:7448#enable_mtls=false", Checks { mtls: true, acl: false }, true),
            ("tcp/0.0.0.0:7447", Checks { mtls: true, acl: true }, true),
        ];
        for (endpoint, checks, open) in table {
            assert_eq!(!is_private_endpoint(endpoint, checks), open, "{endpoint} {checks:?}");
        }
    }

    #[test]
    fn a_file_without_mutual_tls_has_open_quic_listeners() {
        let dir = tempfile::tempdir().expect("dir");
        // (file, open listeners)
        let table = [
            (r#"{ listen: { endpoints: ["quic/0.0.0.0:7448"] } }"#, vec!["quic/0.0.0.0:7448"]),
            (
                r#"{ listen: { endpoints: ["quic/0.0.0.0:7448"] }, transport: { link: { tls: { enable_mtls: true } } } }"#,
                vec![],
            ),
            (
                r#"{ listen: { endpoints: ["quic/0.0.0.0:7448"] }, access_control: { enabled: true, default_permission: "deny" } }"#,
                vec![],
            ),
            (
                r#"{ listen: { endpoints: ["quic/0.0.0.0:7448"] }, access_control: { enabled: true, default_permission: "allow" } }"#,
                vec!["quic/0.0.0.0:7448"],
            ),
            (
                r#"{ listen: { endpoints: ["quic/0.0.0.0:7448"] }, transport: { link: { tls: { enable_mtls: false } } } }"#,
                vec!["quic/0.0.0.0:7448"],
            ),
        ];
        for (i, (text, open)) in table.into_iter().enumerate() {
            let file = dir.path().join(format!("{i}.json5"));
            std::fs::write(&file, text).expect("write");
            let opts = ZenohOptions { config_file: Some(file), ..ZenohOptions::default() };
            assert_eq!(open_listeners(&opts.to_config().expect("config")), open, "{text}");
        }
    }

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

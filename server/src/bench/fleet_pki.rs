//! The secure ingest bench's fleet: a PKI made in the bench's directory as `pki init`, `pki
//! router` and `robot enroll` make one, and, with sites, their routers running in this process.
//! A publishing session carries many robots, which the access control would refuse (an identity
//! may publish only as itself), so the rules that admit a load identity's own keys, and a
//! router's robots' keys, are widened to the bench's robots: the same rules, checked the same
//! way, for every sample.

use super::{BenchError, err};
use crate::bus::router::Router;
use session::ZenohOptions;
use std::path::{Path, PathBuf};

/// The bench's fleet: the server's options, each publishing session's identity file and the
/// endpoint it connects to (`None`: the server's, once it listens), and the routers running.
pub(super) struct Fleet {
    pub server: ZenohOptions,
    pub sessions: Vec<(Option<PathBuf>, Option<String>)>,
    routers: Vec<(tokio::sync::oneshot::Sender<()>, tokio::task::JoinHandle<()>)>,
}

impl Fleet {
    /// Stops the routers.
    pub async fn stop(self) {
        for (stop, task) in self.routers {
            let _ = stop.send(());
            let _ = task.await;
        }
    }
}

/// A free loopback port for `protocol`'s socket kind, found by binding one and letting it go
/// (the routers' files and the server's name each other's ports before anything listens).
fn free_port(protocol: &str) -> Result<u16, BenchError> {
    let port = match protocol {
        "quic" => std::net::UdpSocket::bind("127.0.0.1:0").and_then(|s| s.local_addr()),
        _ => std::net::TcpListener::bind("127.0.0.1:0").and_then(|s| s.local_addr()),
    };
    Ok(port.map_err(err)?.port())
}

/// Makes the fleet in `dir`: `sessions` load identities over `protocol` (`tls`, `quic`), enrolled
/// at `routers` sites in turn (none: straight at the server), whose routers it starts.
pub(super) async fn make(dir: &Path, sessions: usize, protocol: &str, routers: usize) -> Result<Fleet, BenchError> {
    let pki = crate::pki::PkiDir::new(dir.join("pki"));
    // Without sites the server binds port 0 and the publishers are handed the one it bound.
    let server_endpoint = match routers {
        0 => format!("{protocol}/127.0.0.1:0"),
        _ => format!("{protocol}/127.0.0.1:{}", free_port(protocol)?),
    };
    pki.init(&["127.0.0.1".into()], &server_endpoint).map_err(err)?;
    let mut sites = Vec::new();
    for k in 0..routers {
        let (site, file) = (format!("bench-site-{k}"), dir.join(format!("router-{k}.json5")));
        let listen = format!("{protocol}/127.0.0.1:{}", free_port(protocol)?);
        pki.router(&site, (&listen, &server_endpoint), &["127.0.0.1".into()], &file, false).map_err(err)?;
        sites.push((site, file, listen));
    }
    let mut out = Vec::new();
    for s in 0..sessions {
        let file = dir.join(format!("load-{s}.json5"));
        let name = format!("bench-load-{s}");
        match sites.get(s % routers.max(1)).filter(|_| routers > 0) {
            Some((site, _, listen)) => {
                pki.enroll_at(&name, Some(site), listen, &file, 1).map_err(err)?;
                out.push((Some(file), Some(listen.clone())));
            }
            None => {
                pki.enroll(&name, &server_endpoint, &file).map_err(err)?;
                out.push((Some(file), None));
            }
        }
    }
    let widen = |rule: &str| rule.starts_with("own-bench-load-") || rule.starts_with("site-") || rule == "to-server";
    let server_file = dir.join("bench-server.json5");
    widened(&pki.server_config(), &server_file, widen)?;
    let mut running = Vec::new();
    for (site, file, _) in &sites {
        widened(file, file, widen)?;
        let router = Router::open(site, file).await.map_err(err)?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            if let Err(e) = router.run(async { stopped.await.unwrap_or_default() }).await {
                tracing::error!(error = %e, "a bench router failed");
            }
        });
        running.push((stop, task));
    }
    Ok(Fleet {
        server: ZenohOptions { config_file: Some(server_file), ..ZenohOptions::default() },
        sessions: out,
        routers: running,
    })
}

/// Writes the Zenoh file `from` to `to` with the keys of the rules `widen` names opened to every
/// robot's own keys.
fn widened(from: &Path, to: &Path, widen: impl Fn(&str) -> bool) -> Result<(), BenchError> {
    let text = std::fs::read_to_string(from).map_err(err)?;
    let mut config: serde_json::Value = serde_json::from_str(&text).map_err(err)?;
    for rule in config["access_control"]["rules"].as_array_mut().into_iter().flatten() {
        if rule["id"].as_str().is_some_and(&widen) {
            rule["key_exprs"] = serde_json::json!(["fleet/*/**", "fleet/*/*/@adv/**"]);
        }
    }
    std::fs::write(to, config.to_string()).map_err(err)
}

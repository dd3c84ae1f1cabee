//! The secure ingest bench's fleet: a PKI made in the bench's directory as `pki init`, `pki
//! router` and `robot enroll` make one, and, with sites, their routers, each a `fleet-server
//! router` process of its own (as a site's gateway runs one).
//! A publishing session carries many robots, which the access control would refuse (an identity
//! may publish only as itself), so the rules that admit a load identity's own keys, and a
//! router's robots' keys, are widened to the bench's robots: the same rules, checked the same
//! way, for every sample.

use super::{BenchError, err};
use session::ZenohOptions;
use std::path::{Path, PathBuf};

/// The bench's fleet: the server's options, each publishing session's identity file and the
/// endpoint it connects to (`None`: the server's, once it listens), and the router processes.
pub(super) struct Fleet {
    pub server: ZenohOptions,
    pub sessions: Vec<(Option<PathBuf>, Option<String>)>,
    routers: Vec<std::process::Child>,
}

impl Fleet {
    /// Stops the routers: SIGTERM, waited for at most 10 s, then killed.
    pub async fn stop(mut self) {
        for mut child in std::mem::take(&mut self.routers) {
            let _ = std::process::Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
            while matches!(child.try_wait(), Ok(None)) && std::time::Instant::now() < deadline {
                tokio::time::sleep(std::time::Duration::from_millis(20)).await;
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// The CPU time each router process has used so far, in seconds, from `/proc/PID/stat`.
    pub fn router_cpu_s(&self) -> Vec<f64> {
        self.routers.iter().filter_map(|child| cpu_s(&format!("/proc/{}/stat", child.id()))).collect()
    }
}

/// A bench that ends early (an error, a panic) leaves no router behind.
impl Drop for Fleet {
    fn drop(&mut self) {
        for child in &mut self.routers {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// User and system CPU time of the process whose `stat` file is `path`, in seconds (the kernel
/// counts them in USER_HZ, 100 a second on Linux).
pub(super) fn cpu_s(path: &str) -> Option<f64> {
    let text = std::fs::read_to_string(path).ok()?;
    // After the command's name, which may hold spaces, in parentheses.
    let fields: Vec<&str> = text.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i)?.parse::<f64>().ok();
    Some((ticks(11)? + ticks(12)?) / 100.0)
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
/// at `routers` sites in turn (none: straight at the server), whose routers it starts as
/// processes of `router_exe` (`fleet-server`).
pub(super) async fn make(
    dir: &Path,
    sessions: usize,
    protocol: &str,
    routers: usize,
    router_exe: Option<&Path>,
) -> Result<Fleet, BenchError> {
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
    // Made before the routers start, so that one that fails to start stops those started.
    let mut fleet = Fleet {
        server: ZenohOptions { config_file: Some(server_file), ..ZenohOptions::default() },
        sessions: out,
        routers: Vec::new(),
    };
    for (site, file, _) in &sites {
        let exe = router_exe.ok_or_else(|| BenchError::Setup("site routers need the fleet-server binary".into()))?;
        widened(file, file, widen)?;
        let log = std::fs::File::create(dir.join(format!("{site}.log"))).map_err(err)?;
        let child = std::process::Command::new(exe)
            .args(["router", "--site", site, "--zenoh-config"])
            .arg(file)
            .stdout(std::process::Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(err)?;
        fleet.routers.push(child);
    }
    Ok(fleet)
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

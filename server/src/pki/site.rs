//! Sites: a warehouse's robots connect to that site's Zenoh router, and the router to the server.
//! `pki router SITE` gives the router two certificates, both named `router.SITE` (a name no robot
//! id can take: ids have no dot): one of the server's CA, which it shows the robots (they trust
//! that CA alone, as they do the server), and one of the robots' CA, which it shows the server
//! (the server admits that CA alone). The router's Zenoh file embeds both, and its access control
//! admits, on each robot's link, only that robot's own keys and, on the server's link, the
//! server; the server's admits from the router only the site's robots' keys. Least privilege at
//! both hops: a router holding valid credentials can speak for its own robots and no others.
//!
//! What a site knows is kept in `DIR/sites/SITE/`: its certificates and keys, the endpoint it
//! listens on, the server's endpoint it connects to, its robots (`robots.txt`) and where its
//! Zenoh file is written (`out`). Enrolling a robot at a site, moving it to another or revoking
//! it rewrites that file and the server's; a router watching its file reopens its session, so
//! its robots reconnect (seconds, and what they published meanwhile comes back from their caches).

use super::{
    ALL_MESSAGES, Acl, LEAF_VALIDITY_DAYS, OWN_MESSAGES, fleet_keys, leaf, own_keys, write_private, write_public,
};
use super::{PkiDir, PkiError, SERVER_NAME, abs, check_endpoint, file_error, pretty, read, read_ids, write_ids};
use base64::Engine as _;
use rcgen::{Issuer, KeyPair};
use session::{BLOCK_WAIT_US, MAX_REASSEMBLED_BYTES};
use std::path::{Path, PathBuf};
use time::{Duration, OffsetDateTime};

/// Sessions a site's router takes at once: a site of several thousand robots, each one session,
/// with room to spare (Zenoh's default is 1,000).
pub const ROUTER_MAX_SESSIONS: usize = 10_000;
/// Sessions a router lets be half-open at once (Zenoh's default is 100): after a router's
/// restart its robots reconnect together, and one past this waits for its next retry.
pub const ROUTER_ACCEPT_PENDING: usize = 1_000;

/// The common name of `site`'s router: `router.SITE`, which no robot id can be.
pub fn router_name(site: &str) -> String {
    format!("router.{site}")
}

/// A site's name: what a robot id may be (`[a-z0-9-]{1,64}`).
fn check_site(site: &str) -> Result<(), PkiError> {
    if proto::wire::valid_robot_id(site) { Ok(()) } else { Err(PkiError::Site(site.to_owned())) }
}

impl PkiDir {
    fn site_dir(&self, site: &str) -> PathBuf {
        self.dir.join("sites").join(site)
    }

    /// The sites made by [`PkiDir::router`], by name.
    pub fn sites(&self) -> Result<Vec<String>, PkiError> {
        let dir = self.dir.join("sites");
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(file_error(&dir, e)),
        };
        let mut sites: Vec<String> = entries
            .filter_map(Result::ok)
            .filter(|e| e.path().join("listen").exists())
            .filter_map(|e| e.file_name().to_str().map(str::to_owned))
            .collect();
        sites.sort();
        Ok(sites)
    }

    /// The robots enrolled at `site`.
    pub fn site_robots(&self, site: &str) -> Result<Vec<String>, PkiError> {
        read_ids(&self.site_dir(site).join("robots.txt"))
    }

    /// The site `robot` is enrolled at, if any.
    pub fn site_of(&self, robot: &str) -> Result<Option<String>, PkiError> {
        for site in self.sites()? {
            if self.site_robots(&site)?.iter().any(|r| r == robot) {
                return Ok(Some(site));
            }
        }
        Ok(None)
    }

    /// Where `site`'s robots connect: the endpoint its router listens on.
    pub fn router_endpoint(&self, site: &str) -> Result<String, PkiError> {
        if !self.sites()?.iter().any(|s| s == site) {
            return Err(PkiError::NoSite(site.to_owned()));
        }
        Ok(read(&self.site_dir(site).join("listen"))?.trim().to_owned())
    }

    /// Makes `site`'s router: its two certificates (valid for `names`, the host names or IP
    /// addresses its robots reach it by), and its Zenoh file at `out`, listening on `listen` for
    /// the site's robots and connecting to the server at `server`. Run again, it keeps the
    /// certificates (unless `renew`) and writes the file with the new endpoints.
    pub fn router(
        &self,
        site: &str,
        (listen, server): (&str, &str),
        names: &[String],
        out: &Path,
        renew: bool,
    ) -> Result<(), PkiError> {
        check_site(site)?;
        check_endpoint(listen)?;
        check_endpoint(server)?;
        let dir = self.site_dir(site);
        std::fs::create_dir_all(&dir).map_err(|e| file_error(&dir, e))?;
        if renew || !dir.join("connect.key").exists() {
            let now = OffsetDateTime::now_utc();
            let validity = (now - Duration::minutes(5), now + Duration::days(LEAF_VALIDITY_DAYS.into()));
            let name = router_name(site);
            let issuer = |cert: &Path, key: &Path| -> Result<Issuer<'static, KeyPair>, PkiError> {
                let key = KeyPair::from_pem(&read(key)?)
                    .map_err(|e| PkiError::File { path: key.to_owned(), reason: e.to_string() })?;
                Issuer::from_ca_cert_pem(&read(cert)?, key)
                    .map_err(|e| PkiError::File { path: cert.to_owned(), reason: e.to_string() })
            };
            // To the robots, the server's CA's certificate (what they trust); to the server, the
            // robots' CA's (what it admits).
            let shown_to_robots = issuer(&self.server_ca_cert(), &self.server_ca_key())?;
            let (cert, key) = leaf(&shown_to_robots, &name, names.to_vec(), validity)?;
            write_private(&dir.join("listen.key"), key.as_bytes())?;
            write_public(&dir.join("listen.pem"), cert.as_bytes())?;
            let shown_to_server = issuer(&self.ca_cert(), &self.ca_key())?;
            let (cert, key) = leaf(&shown_to_server, &name, vec![name.clone()], validity)?;
            write_private(&dir.join("connect.key"), key.as_bytes())?;
            write_public(&dir.join("connect.pem"), cert.as_bytes())?;
        }
        std::fs::write(dir.join("server"), server).map_err(|e| file_error(&dir, e))?;
        std::fs::write(dir.join("out"), abs(out)).map_err(|e| file_error(&dir, e))?;
        // Written last: it makes the site one of [`PkiDir::sites`].
        std::fs::write(dir.join("listen"), listen).map_err(|e| file_error(&dir, e))?;
        self.write_router_config(site)?;
        self.write_server_config()
    }

    /// Puts `robot` at `site` (`None`: connecting to the server itself), leaving any other site,
    /// and rewrites the Zenoh files whose access control that changes.
    pub(super) fn place(&self, robot: &str, site: Option<&str>) -> Result<(), PkiError> {
        for other in self.sites()? {
            let mut robots = self.site_robots(&other)?;
            let here = robots.iter().any(|r| r == robot);
            let belongs = site == Some(other.as_str());
            if here != belongs {
                if belongs {
                    robots.push(robot.to_owned());
                } else {
                    robots.retain(|r| r != robot);
                }
                write_ids(&self.site_dir(&other).join("robots.txt"), &robots)?;
                self.write_router_config(&other)?;
            }
        }
        Ok(())
    }

    /// Writes `site`'s router's Zenoh file where [`PkiDir::router`] was told, from what the site
    /// keeps.
    fn write_router_config(&self, site: &str) -> Result<(), PkiError> {
        let dir = self.site_dir(site);
        let text = |name: &str| read(&dir.join(name)).map(|t| t.trim().to_owned());
        let b64 = |s: &str| base64::engine::general_purpose::STANDARD.encode(s);
        // It checks the robots (the robots' CA) and the server (the server's CA).
        let roots = format!("{}{}", read(&self.ca_cert())?, read(&self.server_ca_cert())?);
        let config = serde_json::json!({
            "mode": "router",
            "listen": { "endpoints": [text("listen")?] },
            "connect": { "endpoints": [text("server")?] },
            "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
            "transport": {
                "unicast": { "max_sessions": ROUTER_MAX_SESSIONS, "accept_pending": ROUTER_ACCEPT_PENDING },
                "link": {
                    "rx": { "max_message_size": MAX_REASSEMBLED_BYTES },
                    "tx": { "queue": { "congestion_control": { "block": { "wait_before_close": BLOCK_WAIT_US } } } },
                    "tls": {
                        "root_ca_certificate_base64": b64(&roots),
                        "listen_certificate_base64": b64(&read(&dir.join("listen.pem"))?),
                        "listen_private_key_base64": b64(&read(&dir.join("listen.key"))?),
                        "connect_certificate_base64": b64(&read(&dir.join("connect.pem"))?),
                        "connect_private_key_base64": b64(&read(&dir.join("connect.key"))?),
                        "enable_mtls": true,
                        "close_link_on_expiration": true,
                    },
                },
            },
            "access_control": router_acl(&self.site_robots(site)?),
        });
        let out = PathBuf::from(text("out")?);
        if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| file_error(parent, e))?;
        }
        write_private(&out, pretty(&config).as_bytes())
    }
}

/// A site router's access control: each of the site's robots may only put, declare queryables
/// and tokens, and reply, on its own keys; the robots may receive anything on the fleet's keys;
/// the server may send anything on them, and receives only the site's robots' own messages.
/// Everything else, and everyone else (another site's robots, another router), is denied.
fn router_acl(robots: &[String]) -> serde_json::Value {
    let mut acl = Acl::default();
    for r in robots {
        acl.own(r);
    }
    acl.allow("from-server", (&ALL_MESSAGES, &["ingress"]), &fleet_keys(), &[SERVER_NAME]);
    if !robots.is_empty() {
        let names: Vec<&str> = robots.iter().map(String::as_str).collect();
        acl.allow("to-robots", (&ALL_MESSAGES, &["egress"]), &fleet_keys(), &names);
        let own: Vec<String> = robots.iter().flat_map(|r| own_keys(r)).collect();
        acl.allow("to-server", (&OWN_MESSAGES, &["egress"]), &own, &[SERVER_NAME]);
    }
    acl.json()
}

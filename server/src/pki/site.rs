//! Sites: a warehouse's robots connect to that site's Zenoh router, and the router to the server.
//! `pki router SITE` gives the router two certificates, both named `router.SITE.N` (N their
//! generation; a name no robot id can take: ids have no dot): one of the server's CA, which it
//! shows the robots (they trust that CA alone, as they do the server), and one of the robots'
//! CA, which it shows the server (the server admits that CA alone). The router's Zenoh file
//! embeds both, and its access control admits, on each robot's link, only that robot's own keys
//! and, on the server's link, the server; the server's admits from the router only the site's
//! robots' keys. Least privilege at both hops: a router holding valid credentials can speak for
//! its own robots and no others.
//!
//! What a site knows is kept in `DIR/sites/SITE/`: its certificates and keys and their
//! generation, the endpoint it listens on, the server's endpoint it connects to and where its
//! Zenoh file is written (`out`); which robots are at it, beside each robot in `DIR/robots.txt`.
//! Enrolling a robot at a site, moving it to another or revoking it rewrites that file and the
//! server's; a router watching its file reopens its session, so its robots reconnect (seconds,
//! and what they published meanwhile comes back from their caches).

use super::{ALL_MESSAGES, Acl, LEAF_VALIDITY_DAYS, OWN_MESSAGES, fleet_keys, issuer, leaf, link, own_keys};
use super::{PkiDir, PkiError, SERVER_NAME, abs, check_endpoint, file_error, reachable, read, write_config};
use super::{write_private, write_public};
use base64::Engine as _;
use std::path::{Path, PathBuf};
use time::{Duration, OffsetDateTime};

/// Sessions a site's router takes at once: a site of several thousand robots, each one session,
/// with room to spare (Zenoh's default is 1,000).
pub const ROUTER_MAX_SESSIONS: usize = 10_000;
/// Sessions a router lets be half-open at once (Zenoh's default is 100): after a router's
/// restart its robots reconnect together, and one past this waits for its next retry.
pub const ROUTER_ACCEPT_PENDING: usize = 1_000;

/// The common name of `site`'s router's certificates of `generation`: `router.SITE.N`, which no
/// robot id can be. Renewing them (`pki router --renew`) makes the next generation, and the
/// access control names only the newest: the old certificates, wherever they are, are shut out.
pub fn router_name(site: &str, generation: u32) -> String {
    format!("router.{site}.{generation}")
}

/// Whether `name` is one of `site`'s routers' names, of any generation.
pub fn is_router_of(name: &str, site: &str) -> bool {
    name.strip_prefix("router.")
        .and_then(|rest| rest.strip_prefix(site))
        .and_then(|rest| rest.strip_prefix('.'))
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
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
        let placed = self.placements()?.into_iter();
        Ok(placed.filter(|(_, at)| at.as_deref() == Some(site)).map(|(robot, _)| robot).collect())
    }

    /// The name `site`'s router's certificates carry now.
    pub fn router_name_of(&self, site: &str) -> Result<String, PkiError> {
        Ok(router_name(site, self.generation(site)?))
    }

    /// The generation of `site`'s router's certificates (1 until renewed).
    fn generation(&self, site: &str) -> Result<u32, PkiError> {
        let path = self.site_dir(site).join("generation");
        match std::fs::read_to_string(&path) {
            Ok(text) => text.trim().parse().map_err(|e| PkiError::File { path, reason: format!("{e}") }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(1),
            Err(e) => Err(file_error(&path, e)),
        }
    }

    /// The site `robot` is enrolled at, if any.
    pub fn site_of(&self, robot: &str) -> Result<Option<String>, PkiError> {
        Ok(self.placements()?.into_iter().find(|(r, _)| r == robot).and_then(|(_, site)| site))
    }

    /// Where `site`'s robots connect: the endpoint its router listens on, unless that is a
    /// wildcard address (then the robots must be told).
    pub fn router_endpoint(&self, site: &str) -> Result<String, PkiError> {
        if !self.sites()?.iter().any(|s| s == site) {
            return Err(PkiError::NoSite(site.to_owned()));
        }
        let path = self.site_dir(site).join("listen");
        reachable(read(&path)?.trim().to_owned(), path)
    }

    /// Makes `site`'s router: its two certificates (valid for `names`, the host names or IP
    /// addresses its robots reach it by), and its Zenoh file at `out`, listening on `listen` for
    /// the site's robots and connecting to the server at `server`. Run again, it keeps the
    /// certificates and writes the file with the new endpoints; with `renew` it issues the next
    /// generation's (new names, or a gateway's keys lost): the server and its robots then admit
    /// only those, so the site's robots are enrolled again (their files name the router).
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
        let made = dir.join("connect.key").exists();
        if renew || !made {
            let generation = if made { self.generation(site)? + 1 } else { 1 };
            let now = OffsetDateTime::now_utc();
            let validity = (now - Duration::minutes(5), now + Duration::days(LEAF_VALIDITY_DAYS.into()));
            let name = router_name(site, generation);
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
            // Last: until it is written, the access control names the generation before.
            std::fs::write(dir.join("generation"), generation.to_string()).map_err(|e| file_error(&dir, e))?;
        }
        std::fs::write(dir.join("server"), server).map_err(|e| file_error(&dir, e))?;
        std::fs::write(dir.join("out"), abs(out)).map_err(|e| file_error(&dir, e))?;
        // Written last: it makes the site one of [`PkiDir::sites`].
        std::fs::write(dir.join("listen"), listen).map_err(|e| file_error(&dir, e))?;
        self.write_router_config(site)?;
        self.write_server_config()
    }

    /// Writes `site`'s router's Zenoh file where [`PkiDir::router`] was told, from what the site
    /// keeps.
    pub(super) fn write_router_config(&self, site: &str) -> Result<(), PkiError> {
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
                "link": link(serde_json::json!({
                    "root_ca_certificate_base64": b64(&roots),
                    "listen_certificate_base64": b64(&read(&dir.join("listen.pem"))?),
                    "listen_private_key_base64": b64(&read(&dir.join("listen.key"))?),
                    "connect_certificate_base64": b64(&read(&dir.join("connect.pem"))?),
                    "connect_private_key_base64": b64(&read(&dir.join("connect.key"))?),
                })),
            },
            "access_control": router_acl(&self.site_robots(site)?),
        });
        write_config(&PathBuf::from(text("out")?), &config)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The access control of a file: each rule going in, with its id, its subjects' names and its
    /// keys.
    fn acl_of(path: &Path) -> Vec<(String, Vec<String>, Vec<String>)> {
        let v: serde_json::Value = serde_json::from_str(&read(path).expect("file")).expect("json");
        let acl = &v["access_control"];
        let strings = |v: &serde_json::Value| -> Vec<String> {
            v.as_array().into_iter().flatten().filter_map(|s| s.as_str().map(str::to_owned)).collect()
        };
        acl["rules"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|rule| strings(&rule["flows"]).iter().any(|f| f == "ingress"))
            .map(|rule| {
                let id = rule["id"].as_str().unwrap_or_default().to_owned();
                let subject = acl["subjects"].as_array().into_iter().flatten().find(|s| s["id"] == id.as_str());
                (id, subject.map(|s| strings(&s["cert_common_names"])).unwrap_or_default(), strings(&rule["key_exprs"]))
            })
            .collect()
    }

    /// Who may send a robot's own messages through `path`'s access control, going in.
    fn admitted_for(path: &Path, robot: &str) -> Vec<String> {
        let own = format!("fleet/{robot}/**");
        let mut names: Vec<String> = acl_of(path)
            .into_iter()
            .filter(|(_, _, keys)| keys.contains(&own))
            .flat_map(|(_, names, _)| names)
            .collect();
        names.sort();
        names
    }

    /// A robot, and who is admitted for it going in at the server, at north's router and at
    /// south's.
    type Admitted<'a> = (&'a str, &'a [&'a str], &'a [&'a str], &'a [&'a str]);

    #[test]
    fn a_robot_is_admitted_at_one_place_through_enrolment_moves_renewal_and_revocation() {
        let t = tempfile::tempdir().expect("dir");
        let pki = PkiDir::new(t.path().join("pki"));
        pki.init(&["127.0.0.1".into()], "quic/127.0.0.1:7448").expect("init");
        let router = |site: &str| t.path().join(format!("{site}.json5"));
        for (site, port) in [("north", 7449), ("south", 7450)] {
            let listen = format!("quic/127.0.0.1:{port}");
            pki.router(site, (&listen, "quic/127.0.0.1:7448"), &[], &router(site), false).expect("router");
        }
        let file = |r: &str| t.path().join(format!("{r}.json5"));
        pki.enroll_at("r1", Some("north"), "quic/127.0.0.1:7449", &file("r1"), 30).expect("r1 at north");
        pki.enroll("r2", "quic/127.0.0.1:7448", &file("r2")).expect("r2 direct");
        let server = pki.server_config();
        let table = |rows: &[Admitted<'_>]| {
            for (robot, at_server, at_north, at_south) in rows {
                for (file, want) in [(&server, at_server), (&router("north"), at_north), (&router("south"), at_south)] {
                    assert_eq!(admitted_for(file, robot), *want, "{robot} at {}", file.display());
                }
            }
        };
        table(&[("r1", &["router.north.1"], &["r1"], &[]), ("r2", &["r2"], &[], &[])]);
        // Moved to south: north's router and name no longer speak for it.
        pki.enroll_at("r1", Some("south"), "quic/127.0.0.1:7450", &file("r1"), 30).expect("r1 to south");
        table(&[("r1", &["router.south.1"], &[], &["r1"])]);
        // South's certificates renewed: only the new generation speaks for its robots, and a
        // robot enrolled after it admits only that one.
        let listen = "quic/127.0.0.1:7450";
        pki.router("south", (listen, "quic/127.0.0.1:7448"), &[], &router("south"), true).expect("renew");
        table(&[("r1", &["router.south.2"], &[], &["r1"])]);
        pki.enroll_at("r1", Some("south"), listen, &file("r1"), 30).expect("r1 again");
        let robot = read(&file("r1")).expect("robot file");
        assert!(robot.contains("router.south.2") && !robot.contains("router.south.1"), "{robot}");
        // Revoked: nowhere.
        pki.revoke("r1").expect("revoke");
        table(&[("r1", &[], &[], &[]), ("r2", &["r2"], &[], &[])]);
        // A robot whose site's files are gone is not admitted straight instead.
        pki.enroll_at("r3", Some("north"), "quic/127.0.0.1:7449", &file("r3"), 30).expect("r3");
        std::fs::remove_dir_all(t.path().join("pki").join("sites").join("north")).expect("north gone");
        pki.enroll("r4", "quic/127.0.0.1:7448", &file("r4")).expect("r4 rewrites the server's file");
        assert_eq!(admitted_for(&server, "r3"), Vec::<String>::new(), "r3 at the server");
        assert_eq!(admitted_for(&server, "r4"), ["r4"], "r4 at the server");
    }

    #[test]
    fn router_names_are_of_one_site_and_a_generation() {
        // (name, site, is its router's)
        for (name, site, want) in [
            ("router.north.1", "north", true),
            ("router.north.12", "north", true),
            ("router.north", "north", false),
            ("router.north.", "north", false),
            ("router.north.x", "north", false),
            ("router.northwest.1", "north", false),
            ("router.north.1", "nort", false),
            ("north", "north", false),
        ] {
            assert_eq!(is_router_of(name, site), want, "{name} of {site}");
        }
    }
}

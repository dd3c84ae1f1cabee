//! The fleet's PKI: two CAs, the server's certificate, one certificate per robot whose common name
//! is the robot's id (what Zenoh's mutual TLS authenticates and its access control matches), and
//! the Zenoh configuration files that use them. Keys are written 0600 and never overwritten.
//!
//! The robots' CA (`ca.pem`) issues the robots' certificates and is what the server trusts; the
//! server's CA (`server-ca.pem`) issues the server's certificate alone and is what the robots
//! trust. So no robot's certificate, whatever it names, passes for the server at a robot, and the
//! server's key admits nothing at the server. (A directory made before the split has only
//! `ca.pem`, which then plays both parts; robot ids never take the server's names either way.)

pub mod site;

use base64::Engine as _;
use proto::wire;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};
use session::{BLOCK_WAIT_US, MAX_REASSEMBLED_BYTES};
use std::path::{Path, PathBuf};
use time::{Duration, OffsetDateTime};

/// The common name of the server's certificate.
pub const SERVER_NAME: &str = "fleet-server";
/// Where the server listens unless told: mutual TLS over QUIC on loopback. QUIC, not `tls/`
/// (TLS over TCP): Zenoh 1.10's TLS link reads and writes one rustls stream from two tasks at
/// once (eclipse-zenoh/zenoh#2557), and under load that corrupted memory here (BENCHMARKS.md).
pub const DEFAULT_LISTEN: &str = "quic/127.0.0.1:7448";
/// How long the CA is valid.
const CA_VALIDITY: Duration = Duration::days(10 * 365);
/// How long the server's certificate is valid, and a robot's unless told: enrolling again renews.
pub const LEAF_VALIDITY_DAYS: u32 = 365;

/// A PKI operation that failed, naming the file or the value at fault.
#[derive(Debug, thiserror::Error)]
pub enum PkiError {
    #[error("{0} exists: a fleet CA is never overwritten (use another --dir)")]
    Exists(PathBuf),
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("robot id must match [a-z0-9-]{{1,64}}, got {0:?}")]
    RobotId(String),
    #[error("endpoint must be tls/<host>:<port> or quic/<host>:<port>, got {0:?}")]
    Endpoint(String),
    #[error("certificate: {0}")]
    Certificate(#[from] rcgen::Error),
    #[error(
        "{0} was revoked: a revoked id is never enrolled again (its old certificates name it too); enroll the robot under a new id"
    )]
    Revoked(String),
    #[error("{0} is not enrolled")]
    NotEnrolled(String),
    #[error(
        "{0:?} is one of the server's names: a robot's certificate must never be able to pass for the server; choose another id"
    )]
    Reserved(String),
    #[error("site name must match [a-z0-9-]{{1,64}}, got {0:?}")]
    Site(String),
    #[error("no site {0:?}: make its router first (fleet-server pki router {0} ...)")]
    NoSite(String),
}

/// The files of a fleet PKI directory.
#[derive(Debug, Clone)]
pub struct PkiDir {
    dir: PathBuf,
}

impl PkiDir {
    /// The PKI kept in `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The robots' CA's certificate: what issues robots' certificates, and what the server trusts.
    pub fn ca_cert(&self) -> PathBuf {
        self.dir.join("ca.pem")
    }

    fn ca_key(&self) -> PathBuf {
        self.dir.join("ca.key")
    }

    /// The server's CA's certificate: it issued the server's certificate alone, and it is what the
    /// robots trust. In a directory made before the split, the one CA.
    pub fn server_ca_cert(&self) -> PathBuf {
        let split = self.dir.join("server-ca.pem");
        if split.exists() { split } else { self.ca_cert() }
    }

    fn server_ca_key(&self) -> PathBuf {
        self.dir.join("server-ca.key")
    }

    /// The server's certificate.
    pub fn server_cert(&self) -> PathBuf {
        self.dir.join("server.pem")
    }

    fn server_key(&self) -> PathBuf {
        self.dir.join("server.key")
    }

    /// The server's Zenoh configuration (`fleet-server serve --zenoh-config`).
    pub fn server_config(&self) -> PathBuf {
        self.dir.join("server.json5")
    }

    /// The enrolled robots, one a line: its id, then its site if it has one (`r1 north`). What
    /// the server's and the routers' access control are made from: one file, written whole, so a
    /// robot is at one site or none whatever fails.
    fn robots_file(&self) -> PathBuf {
        self.dir.join("robots.txt")
    }

    /// The revoked robots, one id a line: never admitted again.
    fn revoked_file(&self) -> PathBuf {
        self.dir.join("revoked.txt")
    }

    /// What no robot may be called: the server's common name, `localhost`, and every name its
    /// certificate carries. A robot's certificate names the robot (common name and subject
    /// alternative name), so none can pass for the server, to a robot checking the server's
    /// name or to a robot's access control admitting [`SERVER_NAME`].
    pub fn reserved_names(&self) -> Result<Vec<String>, PkiError> {
        let mut names = vec![SERVER_NAME.to_owned(), "localhost".to_owned()];
        // The names are read from the certificate itself, so a directory made before they were
        // reserved is covered too.
        let path = self.server_cert();
        let pem = read(&path)?;
        let bad = |e: String| PkiError::File { path: path.clone(), reason: e };
        let (_, pem) = x509_parser::pem::parse_x509_pem(pem.as_bytes()).map_err(|e| bad(e.to_string()))?;
        let cert = pem.parse_x509().map_err(|e| bad(e.to_string()))?;
        if let Ok(Some(san)) = cert.subject_alternative_name() {
            for name in &san.value.general_names {
                if let x509_parser::extensions::GeneralName::DNSName(dns) = name {
                    names.push((*dns).to_owned());
                }
            }
        }
        Ok(names)
    }

    /// The enrolled robots.
    pub fn robots(&self) -> Result<Vec<String>, PkiError> {
        Ok(self.placements()?.into_iter().map(|(robot, _)| robot).collect())
    }

    /// The enrolled robots, each with its site (`None`: it connects to the server itself).
    fn placements(&self) -> Result<Vec<(String, Option<String>)>, PkiError> {
        let lines = read_ids(&self.robots_file())?;
        Ok(lines
            .into_iter()
            .map(|line| match line.split_once(char::is_whitespace) {
                Some((robot, site)) => (robot.to_owned(), Some(site.trim().to_owned())),
                None => (line, None),
            })
            .collect())
    }

    fn write_placements(&self, placed: &[(String, Option<String>)]) -> Result<(), PkiError> {
        let lines: Vec<String> = placed
            .iter()
            .map(|(robot, site)| match site {
                Some(site) => format!("{robot} {site}"),
                None => robot.clone(),
            })
            .collect();
        write_ids(&self.robots_file(), &lines)
    }

    /// The revoked robots.
    pub fn revoked(&self) -> Result<Vec<String>, PkiError> {
        read_ids(&self.revoked_file())
    }

    /// Revokes `robot`: its id leaves the server's access control, so every certificate that
    /// names it (they all do: Zenoh matches the common name) may still complete a TLS handshake
    /// but can neither publish nor query anything. A running server takes the rewritten
    /// `server.json5` within a second (it watches the file; SIGHUP at once), without a restart.
    pub fn revoke(&self, robot: &str) -> Result<(), PkiError> {
        let mut placed = self.placements()?;
        let Some(at) = placed.iter().position(|(r, _)| r == robot) else {
            return Err(PkiError::NotEnrolled(robot.to_owned()));
        };
        let (_, site) = placed.remove(at);
        let mut revoked = self.revoked()?;
        revoked.push(robot.to_owned());
        // Revoked first: a failure after it leaves the id revoked, never admitted again; then
        // out of the list, then out of the server's file and its site router's.
        write_ids(&self.revoked_file(), &revoked)?;
        self.write_placements(&placed)?;
        self.write_server_config()?;
        match site {
            Some(site) if self.sites()?.contains(&site) => self.write_router_config(&site),
            _ => Ok(()),
        }
    }

    /// Makes the CA and the server's certificate (valid for `names`: host names or IP addresses
    /// robots connect to) and a Zenoh configuration that listens on `listen` with mutual TLS.
    pub fn init(&self, names: &[String], listen: &str) -> Result<(), PkiError> {
        check_endpoint(listen)?;
        for key in [self.ca_key(), self.server_ca_key()] {
            if key.exists() {
                return Err(PkiError::Exists(key));
            }
        }
        std::fs::create_dir_all(&self.dir).map_err(|e| file_error(&self.dir, e))?;
        let now = OffsetDateTime::now_utc();
        let make_ca = |name: &str, cert: &Path, key: &Path| -> Result<Issuer<'static, KeyPair>, PkiError> {
            let mut ca = CertificateParams::new(Vec::<String>::new())?;
            ca.distinguished_name.push(DnType::CommonName, name);
            ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
            ca.key_usages =
                vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
            ca.not_before = now - Duration::minutes(5);
            ca.not_after = now + CA_VALIDITY;
            let ca_key = KeyPair::generate()?;
            let ca_cert = ca.self_signed(&ca_key)?;
            write_private(key, ca_key.serialize_pem().as_bytes())?;
            write_public(cert, ca_cert.pem().as_bytes())?;
            Ok(Issuer::new(ca, ca_key))
        };
        // The server's CA first: a directory with the robots' CA is never initialised again.
        let issuer = make_ca("fleet-energy server CA", &self.dir.join("server-ca.pem"), &self.server_ca_key())?;
        make_ca("fleet-energy robot CA", &self.ca_cert(), &self.ca_key())?;

        let validity = (now - Duration::minutes(5), now + Duration::days(LEAF_VALIDITY_DAYS.into()));
        let (cert, key) = leaf(&issuer, SERVER_NAME, names.to_vec(), validity)?;
        write_private(&self.server_key(), key.as_bytes())?;
        write_public(&self.server_cert(), cert.as_bytes())?;
        std::fs::write(self.dir.join("listen"), listen).map_err(|e| file_error(&self.dir, e))?;
        self.write_server_config()
    }

    /// Writes the server's Zenoh configuration: its TLS identity, and access control made from
    /// the enrolled robots. Zenoh reads it when a session opens; a running server reopens its
    /// session when the file changes, so an enrolment or a revocation takes effect within seconds.
    fn write_server_config(&self) -> Result<(), PkiError> {
        let listen = read(&self.dir.join("listen"))?;
        let config = serde_json::json!({
            "mode": "router",
            "listen": { "endpoints": [listen.trim()] },
            "scouting": { "multicast": { "enabled": false }, "gossip": { "enabled": false } },
            "transport": {
                "unicast": { "max_sessions": site::ROUTER_MAX_SESSIONS, "accept_pending": site::ROUTER_ACCEPT_PENDING },
                "link": link(serde_json::json!({
                    // The robots' CA: only robots' (and sites' routers') certificates are admitted.
                    "root_ca_certificate": abs(&self.ca_cert()),
                    "listen_certificate": abs(&self.server_cert()),
                    "listen_private_key": abs(&self.server_key()),
                    "connect_certificate": abs(&self.server_cert()),
                    "connect_private_key": abs(&self.server_key()),
                })),
            },
            "access_control": server_acl(&self.direct_robots()?, &self.sites_and_robots()?),
        });
        write_private(&self.server_config(), pretty(&config).as_bytes())
    }

    /// Where robots connect by default: the endpoint the server's configuration listens on,
    /// unless that is a wildcard address (then the robots must be told).
    pub fn server_endpoint(&self) -> Result<String, PkiError> {
        let path = self.server_config();
        let v: serde_json::Value = serde_json::from_str(&read(&path)?)
            .map_err(|e| PkiError::File { path: path.clone(), reason: e.to_string() })?;
        let listen = v["listen"]["endpoints"][0].as_str().unwrap_or_default().to_owned();
        reachable(listen, path)
    }

    /// Issues `robot`'s certificate and writes to `out` a Zenoh configuration with everything a
    /// robot needs to join the fleet at `connect` over mutual TLS (certificates embedded, so it is
    /// one file to copy; it holds the robot's key, so it is written 0600).
    pub fn enroll(&self, robot: &str, connect: &str, out: &Path) -> Result<(), PkiError> {
        self.enroll_for_days(robot, connect, out, LEAF_VALIDITY_DAYS)
    }

    /// [`Self::enroll`] with a certificate valid for `days` from now.
    pub fn enroll_for_days(&self, robot: &str, connect: &str, out: &Path, days: u32) -> Result<(), PkiError> {
        self.enroll_at(robot, None, connect, out, days)
    }

    /// [`Self::enroll_for_days`] at `site` (`None`: the server itself): the robot connects to the
    /// site's router at `connect` and admits only that router; it leaves any other site.
    pub fn enroll_at(
        &self,
        robot: &str,
        site: Option<&str>,
        connect: &str,
        out: &Path,
        days: u32,
    ) -> Result<(), PkiError> {
        let now = std::time::SystemTime::now();
        let valid = std::time::Duration::from_secs(86_400 * u64::from(days));
        let validity = (now - std::time::Duration::from_secs(300), now + valid);
        self.enroll_inner(robot, site, connect, out, validity)
    }

    /// [`Self::enroll`] with a certificate valid from `not_before` to `not_after` (rotation on a
    /// shorter period; a test's expired certificate).
    pub fn enroll_valid(
        &self,
        robot: &str,
        connect: &str,
        out: &Path,
        not_before: std::time::SystemTime,
        not_after: std::time::SystemTime,
    ) -> Result<(), PkiError> {
        self.enroll_inner(robot, None, connect, out, (not_before, not_after))
    }

    fn enroll_inner(
        &self,
        robot: &str,
        site: Option<&str>,
        connect: &str,
        out: &Path,
        (not_before, not_after): (std::time::SystemTime, std::time::SystemTime),
    ) -> Result<(), PkiError> {
        if let Some(site) = site
            && !self.sites()?.iter().any(|s| s == site)
        {
            return Err(PkiError::NoSite(site.to_owned()));
        }
        if !wire::valid_robot_id(robot) {
            return Err(PkiError::RobotId(robot.to_owned()));
        }
        if self.reserved_names()?.iter().any(|n| n.eq_ignore_ascii_case(robot)) {
            return Err(PkiError::Reserved(robot.to_owned()));
        }
        if self.revoked()?.iter().any(|r| r == robot) {
            return Err(PkiError::Revoked(robot.to_owned()));
        }
        check_endpoint(connect)?;
        let issuer = issuer(&self.ca_cert(), &self.ca_key())?;
        let (cert, key) = leaf(&issuer, robot, vec![robot.to_owned()], (not_before.into(), not_after.into()))?;
        // What the robot trusts: the CA that issued the server's certificate, and only it.
        let server_ca_pem = read(&self.server_ca_cert())?;
        let b64 = |s: &str| base64::engine::general_purpose::STANDARD.encode(s);
        let config = serde_json::json!({
            "mode": "peer",
            "connect": { "endpoints": [connect] },
            "listen": { "endpoints": [] },
            "scouting": { "multicast": { "enabled": false } },
            "transport": { "link": link(serde_json::json!({
                "root_ca_certificate_base64": b64(&server_ca_pem),
                "connect_certificate_base64": b64(&cert),
                "connect_private_key_base64": b64(&key),
                // Only used if the robot is also told to listen (a local tool, a robot-side
                // router): only the server's CA's certificates complete the handshake, and its
                // access control then admits only the server's identity.
                "listen_certificate_base64": b64(&cert),
                "listen_private_key_base64": b64(&key),
            })) },
            "access_control": robot_acl(&match site {
                Some(site) => self.router_name_of(site)?,
                None => SERVER_NAME.to_owned(),
            }),
        });
        write_config(out, &config)?;
        // One write places it: at its site, or none; then the files whose access control that
        // changes (the server's, its site router's and the one it left).
        let mut placed = self.placements()?;
        let left = match placed.iter_mut().find(|(r, _)| r == robot) {
            Some((_, was)) => std::mem::replace(was, site.map(str::to_owned)),
            None => {
                placed.push((robot.to_owned(), site.map(str::to_owned)));
                None
            }
        };
        self.write_placements(&placed)?;
        self.write_server_config()?;
        let sites = self.sites()?;
        for changed in [left.as_deref(), site].into_iter().flatten() {
            if sites.iter().any(|s| s == changed) {
                self.write_router_config(changed)?;
            }
        }
        Ok(())
    }

    /// Each site with its robots, by its router's name.
    fn sites_and_robots(&self) -> Result<Vec<(String, Vec<String>)>, PkiError> {
        self.sites()?.into_iter().map(|s| Ok((self.router_name_of(&s)?, self.site_robots(&s)?))).collect()
    }

    /// The robots that connect to the server itself: at no site.
    fn direct_robots(&self) -> Result<Vec<String>, PkiError> {
        Ok(self.placements()?.into_iter().filter(|(_, site)| site.is_none()).map(|(r, _)| r).collect())
    }
}

/// Every message kind Zenoh's access control knows.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// What a robot may send on its own keys: samples, queryables (its caches, its configuration),
/// their replies, and its liveliness token.
const OWN_MESSAGES: [&str; 5] = ["put", "delete", "declare_queryable", "reply", "liveliness_token"];

/// A robot's own keys (`**` does not reach `@`-chunks, hence the second: its caches).
fn own_keys(robot: &str) -> [String; 2] {
    [format!("fleet/{robot}/**"), format!("fleet/{robot}/*/@adv/**")]
}

/// An access control being made: its rules, each with the one subject it is for.
#[derive(Debug, Default)]
struct Acl {
    rules: Vec<serde_json::Value>,
    subjects: Vec<serde_json::Value>,
    policies: Vec<serde_json::Value>,
}

impl Acl {
    /// Allows `messages` flowing `flows` on `keys` to the certificates named `names`, as rule and
    /// subject `id` (unique among the rules).
    fn allow(&mut self, id: &str, (messages, flows): (&[&str], &[&str]), keys: &[String], names: &[&str]) {
        // Rules and subjects are apart in Zenoh's configuration: one id names both.
        self.rules.push(serde_json::json!({
            "id": id, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": keys,
        }));
        self.subjects.push(serde_json::json!({ "id": id, "cert_common_names": names }));
        self.policies.push(serde_json::json!({ "rules": [id], "subjects": [id] }));
    }

    /// Allows `robot` to send on its own keys alone ([`OWN_MESSAGES`]).
    fn own(&mut self, robot: &str) {
        self.allow(&format!("own-{robot}"), (&OWN_MESSAGES, &["ingress"]), &own_keys(robot), &[robot]);
    }

    /// The access control: what it allows, and everything else denied.
    fn json(self) -> serde_json::Value {
        serde_json::json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": self.rules,
            "subjects": self.subjects,
            "policies": self.policies,
        })
    }
}

/// The fleet's keys, all of them (`**` does not reach `@`-chunks, hence the second: caches).
fn fleet_keys() -> [String; 2] {
    ["fleet/**".to_owned(), "fleet/*/*/@adv/**".to_owned()]
}

/// The server's access control: each robot connected to it may only put, declare queryables and
/// tokens, and reply, on its own keys; each site's router (by its name, with its robots) the same
/// on its robots' keys alone; robots and routers may receive anything on the fleet's keys (it
/// comes from the server or from another robot's own keys); everything else, and everyone else,
/// is denied. A robot at a site (even one whose router is not made yet, or gone) is admitted only
/// through its router: `direct` are the robots at none.
fn server_acl(direct: &[String], sites: &[(String, Vec<String>)]) -> serde_json::Value {
    let mut acl = Acl::default();
    let direct: Vec<&str> = direct.iter().map(String::as_str).collect();
    for r in &direct {
        acl.own(r);
    }
    let sites: Vec<&(String, Vec<String>)> = sites.iter().filter(|(_, r)| !r.is_empty()).collect();
    for (router, site_robots) in &sites {
        let keys: Vec<String> = site_robots.iter().flat_map(|r| own_keys(r)).collect();
        acl.allow(&format!("site-{router}"), (&OWN_MESSAGES, &["ingress"]), &keys, &[router]);
    }
    let peers: Vec<&str> = direct.iter().copied().chain(sites.iter().map(|(router, _)| router.as_str())).collect();
    if !peers.is_empty() {
        acl.allow("to-robots", (&ALL_MESSAGES, &["egress"]), &fleet_keys(), &peers);
    }
    acl.json()
}

/// A robot's access control: only `peer`'s identity (the server's, or its site's router's) may
/// exchange anything with it.
fn robot_acl(peer: &str) -> serde_json::Value {
    let mut acl = Acl::default();
    acl.allow("server", (&ALL_MESSAGES, &["ingress", "egress"]), &fleet_keys(), &[peer]);
    acl.json()
}

/// A certificate and key (PEM) for `name`, signed by the CA, usable as client and server.
fn leaf(
    issuer: &Issuer<'_, KeyPair>,
    name: &str,
    alt_names: Vec<String>,
    (not_before, not_after): (OffsetDateTime, OffsetDateTime),
) -> Result<(String, String), PkiError> {
    let mut p = CertificateParams::new(alt_names)?;
    p.distinguished_name.push(DnType::CommonName, name);
    p.use_authority_key_identifier_extension = true;
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth, ExtendedKeyUsagePurpose::ServerAuth];
    p.not_before = not_before;
    p.not_after = not_after;
    let key = KeyPair::generate()?;
    let cert = p.signed_by(&key, issuer)?;
    Ok((cert.pem(), key.serialize_pem()))
}

fn read_ids(path: &Path) -> Result<Vec<String>, PkiError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(text.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::to_owned).collect()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(file_error(path, e)),
    }
}

fn write_ids(path: &Path, ids: &[String]) -> Result<(), PkiError> {
    let text: String = ids.iter().map(|id| format!("{id}\n")).collect();
    crate::files::write_private(path, text.as_bytes()).map_err(|e| file_error(path, e))
}

/// The CA whose certificate and key are the files `cert` and `key`, to issue with.
fn issuer(cert: &Path, key: &Path) -> Result<Issuer<'static, KeyPair>, PkiError> {
    let pair =
        KeyPair::from_pem(&read(key)?).map_err(|e| PkiError::File { path: key.to_owned(), reason: e.to_string() })?;
    Issuer::from_ca_cert_pem(&read(cert)?, pair)
        .map_err(|e| PkiError::File { path: cert.to_owned(), reason: e.to_string() })
}

/// A Zenoh file's `transport/link`: `tls` with mutual TLS and the link closed when a certificate
/// expires, and the limits every fleet file carries (the largest message reassembled, how long a
/// blocked message waits for a congested link).
fn link(mut tls: serde_json::Value) -> serde_json::Value {
    tls["enable_mtls"] = true.into();
    tls["close_link_on_expiration"] = true.into();
    serde_json::json!({
        "rx": { "max_message_size": MAX_REASSEMBLED_BYTES },
        "tx": { "queue": { "congestion_control": { "block": { "wait_before_close": BLOCK_WAIT_US } } } },
        "tls": tls,
    })
}

/// `listen`, the endpoint the file at `path` listens on, as one to connect to: refused when it
/// is a wildcard address (or none), which no robot can connect to.
fn reachable(listen: String, path: PathBuf) -> Result<String, PkiError> {
    if listen.contains("0.0.0.0") || listen.contains("[::]") || listen.is_empty() {
        return Err(PkiError::File {
            path,
            reason: format!("listens on {listen:?}, which is not an address a robot can connect to: give --connect"),
        });
    }
    Ok(listen)
}

/// Writes a Zenoh file holding keys to `out` (0600), its directory made if need be.
fn write_config(out: &Path, config: &serde_json::Value) -> Result<(), PkiError> {
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| file_error(parent, e))?;
    }
    write_private(out, pretty(config).as_bytes())
}

fn check_endpoint(endpoint: &str) -> Result<(), PkiError> {
    let ok = endpoint
        .strip_prefix("tls/")
        .or_else(|| endpoint.strip_prefix("quic/"))
        .and_then(|a| a.rsplit_once(':'))
        .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
    if ok { Ok(()) } else { Err(PkiError::Endpoint(endpoint.to_owned())) }
}

fn abs(path: &Path) -> String {
    std::path::absolute(path).unwrap_or_else(|_| path.to_owned()).display().to_string()
}

fn pretty(v: &serde_json::Value) -> String {
    serde_json::to_string_pretty(v).unwrap_or_default() + "\n"
}

fn file_error(path: &Path, e: std::io::Error) -> PkiError {
    PkiError::File { path: path.to_owned(), reason: e.to_string() }
}

fn read(path: &Path) -> Result<String, PkiError> {
    std::fs::read_to_string(path).map_err(|e| file_error(path, e))
}

fn write_private(path: &Path, bytes: &[u8]) -> Result<(), PkiError> {
    crate::files::write_private(path, bytes).map_err(|e| file_error(path, e))
}

fn write_public(path: &Path, bytes: &[u8]) -> Result<(), PkiError> {
    std::fs::write(path, bytes).map_err(|e| file_error(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn init_writes_private_keys_and_refuses_to_overwrite_a_ca() {
        let t = tempfile::tempdir().expect("dir");
        let pki = PkiDir::new(t.path().join("pki"));
        pki.init(&["localhost".into(), "127.0.0.1".into()], "tls/127.0.0.1:7448").expect("init");
        for (file, mode) in
            [("ca.key", 0o600), ("server-ca.key", 0o600), ("server.key", 0o600), ("server.json5", 0o600)]
        {
            let m = std::fs::metadata(t.path().join("pki").join(file)).expect(file).permissions().mode() & 0o777;
            assert_eq!(m, mode, "{file}");
        }
        let again = pki.init(&[], "tls/127.0.0.1:7448").expect_err("second init");
        assert!(again.to_string().contains("ca.key exists"), "{again}");
        // Two CAs: the server trusts the robots' one, a robot the server's one, and they differ.
        let (robots_ca, server_ca) =
            (read(&pki.ca_cert()).expect("ca"), read(&pki.server_ca_cert()).expect("server ca"));
        assert_ne!(robots_ca, server_ca);
        assert!(pki.server_ca_cert().ends_with("server-ca.pem"));
        let server: serde_json::Value =
            serde_json::from_str(&read(&pki.server_config()).expect("config")).expect("json");
        let trusted = server["transport"]["link"]["tls"]["root_ca_certificate"].as_str().expect("root");
        assert_eq!(read(Path::new(trusted)).expect("root"), robots_ca, "the server trusts the robots' CA");
        let out = t.path().join("robots").join("r1.json5");
        pki.enroll("r1", "tls/127.0.0.1:7448", &out).expect("enroll");
        assert_eq!(std::fs::metadata(&out).expect("out").permissions().mode() & 0o777, 0o600);
        let robot: serde_json::Value = serde_json::from_str(&read(&out).expect("robot")).expect("json");
        let root = robot["transport"]["link"]["tls"]["root_ca_certificate_base64"].as_str().expect("root");
        let root = base64::engine::general_purpose::STANDARD.decode(root).expect("base64");
        assert_eq!(String::from_utf8_lossy(&root), server_ca, "a robot trusts the server's CA alone");
        let text = std::fs::read_to_string(&out).expect("read");
        assert!(text.contains("connect_private_key_base64") && text.contains("tls/127.0.0.1:7448"), "{text}");
    }

    #[test]
    fn a_revoked_robot_leaves_the_access_control_and_is_never_enrolled_again() {
        let t = tempfile::tempdir().expect("dir");
        let pki = PkiDir::new(t.path());
        pki.init(&[], "tls/127.0.0.1:7448").expect("init");
        for r in ["r1", "r2"] {
            pki.enroll(r, "tls/127.0.0.1:7448", &t.path().join(format!("{r}.json5"))).expect(r);
        }
        let subjects = |pki: &PkiDir| {
            let text = std::fs::read_to_string(pki.server_config()).expect("server.json5");
            let v: serde_json::Value = serde_json::from_str(&text).expect("json");
            v["access_control"]["subjects"].to_string()
        };
        assert!(subjects(&pki).contains("\"r1\""), "{}", subjects(&pki));
        pki.revoke("r1").expect("revoke");
        assert_eq!(pki.robots().expect("robots"), ["r2"]);
        assert!(!subjects(&pki).contains("\"r1\"") && subjects(&pki).contains("\"r2\""), "{}", subjects(&pki));
        let again = pki.enroll("r1", "tls/127.0.0.1:7448", &t.path().join("again.json5")).expect_err("re-enrol");
        assert!(again.to_string().contains("r1 was revoked"), "{again}");
        assert!(!t.path().join("again.json5").exists());
        let twice = pki.revoke("r1").expect_err("twice");
        assert!(twice.to_string().contains("r1 is not enrolled"), "{twice}");
    }

    #[test]
    fn bad_input_is_refused_by_name_and_writes_nothing() {
        let t = tempfile::tempdir().expect("dir");
        let pki = PkiDir::new(t.path());
        // (what, error expected to contain)
        let bad_listen = pki.init(&[], "tcp/127.0.0.1:7448").expect_err("tcp");
        assert!(bad_listen.to_string().contains("tls/<host>:<port>"), "{bad_listen}");
        assert!(!pki.ca_cert().exists(), "nothing written");
        pki.init(&["fleet-gw".into(), "10.0.0.5".into()], "tls/127.0.0.1:7448").expect("init");
        let out = t.path().join("x.json5");
        for (robot, connect, expected) in [
            ("Robot_1", "tls/127.0.0.1:7448", "robot id must match"),
            (SERVER_NAME, "tls/127.0.0.1:7448", "one of the server's names"),
            ("localhost", "tls/127.0.0.1:7448", "one of the server's names"),
            ("fleet-gw", "tls/127.0.0.1:7448", "one of the server's names"),
            ("r1", "tls/127.0.0.1", "endpoint must be"),
            ("r1", "tcp/127.0.0.1:7448", "endpoint must be"),
        ] {
            let e = pki.enroll(robot, connect, &out).expect_err(robot);
            assert!(e.to_string().contains(expected), "{robot} {connect}: {e}");
            assert!(!out.exists());
        }
    }
}

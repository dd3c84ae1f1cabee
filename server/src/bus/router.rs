//! A site's Zenoh router (`fleet-server router --site SITE --zenoh-config FILE`): the engine
//! `zenohd` wraps, a `mode: "router"` session, on the file `pki router` wrote. The site's robots
//! connect to it and it connects to the server; its file carries its mutual TLS and the access
//! control for the site's robots (`crate::pki::site`). It reopens its session when the file
//! changes (checked every [`crate::reload::RELOAD_EVERY`]) or on SIGHUP, so an enrolment, a move
//! or a revocation reaches it as a new file, without a restart; the site's robots then reconnect.

use session::{BusError, ZenohMode, zerr};
use std::path::{Path, PathBuf};
use zenoh::{Config, Session};

/// A router's file that cannot be used, naming what is wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum RouterError {
    #[error("{file}: {reason}")]
    File { file: PathBuf, reason: String },
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// A site's router, running.
pub struct Router {
    session: Session,
    site: String,
    file: PathBuf,
    /// The file as the session in force read it, and its configuration.
    bytes: Vec<u8>,
    config: Config,
    /// A file refused as it is now: not tried again until it changes (or a SIGHUP).
    refused: Option<Vec<u8>>,
    /// Whether the session is closed: a new file was refused and the one in force could not
    /// open again either, so it is tried again at every look.
    down: bool,
}

impl std::fmt::Debug for Router {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Router").field("site", &self.site).field("zid", &self.session.zid()).finish()
    }
}

impl Router {
    /// Opens `site`'s router on `file`, checked first: a router, with mutual TLS and access
    /// control on every listener, whose certificate is `site`'s router's.
    pub async fn open(site: &str, file: &Path) -> Result<Router, RouterError> {
        let (bytes, config) = read_checked(site, file)?;
        let session = super::open_retrying(config.clone()).await?;
        Ok(Router { session, site: site.to_owned(), file: file.to_owned(), bytes, config, refused: None, down: false })
    }

    /// The endpoints it listens on, as bound.
    pub async fn locators(&self) -> Vec<String> {
        self.session.info().locators().await.iter().map(ToString::to_string).collect()
    }

    /// Reopens the session when the file changed (`force`: even if not). A file that is refused,
    /// or whose session cannot open, leaves the one in force (opened again as it was), and is not
    /// tried again until it changes.
    pub async fn reload(&mut self, force: bool) -> Result<bool, RouterError> {
        // A SIGHUP tries a refused file again.
        if force {
            self.refused = None;
        }
        let bytes = std::fs::read(&self.file).map_err(|e| self.error(e.to_string()));
        let bytes = match (bytes, self.down) {
            (Ok(bytes), _) => bytes,
            // No session and no file to read: the one in force is opened again.
            (Err(_), true) => self.bytes.clone(),
            (Err(e), false) => return Err(e),
        };
        let seen = bytes == self.bytes || self.refused.as_ref() == Some(&bytes);
        // Down (no session open), the file or the one in force is tried at every look.
        if seen && !force && !self.down {
            return Ok(false);
        }
        let config = match read_checked(&self.site, &self.file) {
            Ok((_, config)) if self.refused.as_ref() != Some(&bytes) => config,
            Ok(_) => self.config.clone(),
            Err(e) if !self.down => {
                self.refused = Some(bytes);
                return Err(e);
            }
            Err(_) => self.config.clone(),
        };
        if !self.down {
            self.session.close().await.map_err(zerr("closing the session"))?;
        }
        match super::open_retrying(config.clone()).await {
            Ok(session) => {
                (self.session, self.config, self.down) = (session, config, false);
                if self.refused.as_ref() != Some(&bytes) {
                    (self.bytes, self.refused) = (bytes, None);
                }
                Ok(true)
            }
            Err(refused) => {
                self.refused = Some(bytes);
                match super::open_retrying(self.config.clone()).await {
                    Ok(session) => {
                        (self.session, self.down) = (session, false);
                        Err(refused.into())
                    }
                    Err(again) => {
                        self.down = true;
                        Err(self.error(format!("{refused}; and the previous one: {again}")))
                    }
                }
            }
        }
    }

    /// Runs until `shutdown`, reloading as the file changes or on SIGHUP.
    pub async fn run(mut self, shutdown: impl std::future::Future<Output = ()>) -> Result<(), RouterError> {
        let mut looks = crate::reload::Looks::new();
        tokio::pin!(shutdown);
        loop {
            let force = tokio::select! {
                () = &mut shutdown => break,
                force = looks.next() => force,
            };
            let started = std::time::Instant::now();
            let reloaded = tokio::select! {
                () = &mut shutdown => break,
                r = self.reload(force) => r,
            };
            match reloaded {
                Ok(false) => {}
                Ok(true) => tracing::info!(
                    site = %self.site,
                    ms = started.elapsed().as_millis() as u64,
                    "router file reloaded: session reopened, the site's robots reconnect"
                ),
                Err(e) => {
                    tracing::error!(site = %self.site, error = %e, "router file not reloaded: the one in force stays")
                }
            }
        }
        self.close().await;
        Ok(())
    }

    /// Closes the session.
    pub async fn close(self) {
        if let Err(e) = self.session.close().await {
            tracing::warn!(error = %e, "closing the router's session");
        }
    }

    fn error(&self, reason: String) -> RouterError {
        RouterError::File { file: self.file.clone(), reason }
    }
}

/// The file's bytes and its configuration, refused unless it is `site`'s router's.
fn read_checked(site: &str, file: &Path) -> Result<(Vec<u8>, Config), RouterError> {
    let bad = |reason: String| RouterError::File { file: file.to_owned(), reason };
    let bytes = std::fs::read(file).map_err(|e| bad(e.to_string()))?;
    let config = Config::from_file(file).map_err(|e| bad(e.to_string()))?;
    if session::mode_of(&config) != ZenohMode::Router {
        return Err(bad(
            "not a router's file (its mode is not \"router\"): write it with `fleet-server pki router`".into()
        ));
    }
    let open = session::open_listeners(&config);
    if !open.is_empty() {
        return Err(bad(format!("listens without mutual TLS and access control on {}", open.join(", "))));
    }
    let name = certificate_name(&config).map_err(bad)?;
    if !crate::pki::site::is_router_of(&name, site) {
        return Err(bad(format!("its certificate is {name:?}'s, not site {site:?}'s (router.{site}.N)")));
    }
    Ok((bytes, config))
}

/// The common name of the certificate the file listens with.
fn certificate_name(config: &Config) -> Result<String, String> {
    use crate::bus::certificates::{self as expiry, Certificate};
    let pem = expiry::pem_of(config, Certificate::Listen)?.ok_or("it names no listen certificate")?;
    let (cn, _) = expiry::read(&pem).map_err(|e| format!("its listen certificate: {e}"))?;
    cn.ok_or_else(|| "its listen certificate has no common name".into())
}

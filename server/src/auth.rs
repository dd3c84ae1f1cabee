//! Bearer tokens with roles. The tokens file keeps only SHA-256 hashes (one JSON object a line),
//! is written with mode 0600, and a token is shown once, when it is made. Comparison is
//! constant-time. A running server reloads the file when it changes (or on SIGHUP), so
//! `fleet-server token remove` revokes without a restart.

use sha2::{Digest, Sha256};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::RwLock;
use subtle::ConstantTimeEq;

/// What a token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Reads everything.
    Viewer,
    /// Reads, and changes configuration.
    Operator,
}

impl std::str::FromStr for Role {
    type Err = AuthError;
    fn from_str(s: &str) -> Result<Self, AuthError> {
        match s {
            "viewer" => Ok(Role::Viewer),
            "operator" => Ok(Role::Operator),
            other => Err(AuthError::Role(other.to_owned())),
        }
    }
}

/// A token store failure.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    #[error("role must be viewer or operator, got {0:?}")]
    Role(String),
    #[error("token name must be 1 to 64 characters of [A-Za-z0-9_.-], got {0:?}")]
    Name(String),
    #[error("a token named {0:?} exists already")]
    Exists(String),
    #[error("no token named {0:?}")]
    Unknown(String),
    #[error("tokens file {path}: {reason}")]
    File { path: String, reason: String },
}

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Entry {
    name: String,
    role: Role,
    sha256: String,
}

/// Who a request is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal {
    pub name: String,
    pub role: Role,
}

/// The known tokens.
#[derive(Debug, Default)]
pub struct Tokens {
    entries: RwLock<Vec<(Entry, [u8; 32])>>,
    path: Option<PathBuf>,
    /// The file's identity when last read (inode, size, mtime in ns), to notice a change.
    seen: RwLock<Option<(u64, u64, i128)>>,
    /// Bumped whenever the tokens in force change, so what holds a token open (a live stream)
    /// checks it again at once.
    changed: tokio::sync::watch::Sender<u64>,
}

/// How often a running server looks at the tokens file.
pub use crate::reload::RELOAD_EVERY;

fn identity(path: &Path) -> Option<(u64, u64, i128)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.ino(), m.size(), i128::from(m.mtime()) * 1_000_000_000 + i128::from(m.mtime_nsec())))
}

fn parse(path: &Path) -> Result<Vec<(Entry, [u8; 32])>, AuthError> {
    let err = |reason: String| AuthError::File { path: path.display().to_string(), reason };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(err(e.to_string())),
    };
    let mut entries = Vec::new();
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let e: Entry = serde_json::from_str(line).map_err(|e| err(format!("line {}: {e}", n + 1)))?;
        let h = unhex(&e.sha256).ok_or_else(|| err(format!("line {}: sha256 is not 64 hex digits", n + 1)))?;
        entries.push((e, h));
    }
    Ok(entries)
}

fn hash(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<[u8; 32]> {
    if s.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

impl Tokens {
    /// Loads a tokens file (missing: empty, created on the first `add`).
    pub fn load(path: &Path) -> Result<Tokens, AuthError> {
        let seen = identity(path);
        let entries = parse(path)?;
        if let Ok(m) = std::fs::metadata(path)
            && m.permissions().mode() & 0o077 != 0
        {
            tracing::warn!(file = %path.display(), mode = format!("{:o}", m.permissions().mode() & 0o777), "the tokens file is readable by others: chmod 600 it");
        }
        Ok(Tokens {
            entries: RwLock::new(entries),
            path: Some(path.to_owned()),
            seen: RwLock::new(seen),
            changed: Default::default(),
        })
    }

    /// An in-memory store (tests, the demo).
    pub fn in_memory() -> Tokens {
        Tokens::default()
    }

    fn file_error(&self, e: std::io::Error) -> AuthError {
        let path = self.path.as_deref().unwrap_or(Path::new("?")).display().to_string();
        AuthError::File { path, reason: e.to_string() }
    }

    /// Makes a new token for `name` with `role`, saves its hash, and returns the token.
    pub fn add(&mut self, name: &str, role: Role) -> Result<String, AuthError> {
        let valid = (1..=64).contains(&name.len())
            && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
        if !valid {
            return Err(AuthError::Name(name.to_owned()));
        }
        let entries = self.entries.get_mut().unwrap_or_else(std::sync::PoisonError::into_inner);
        if entries.iter().any(|(e, _)| e.name == name) {
            return Err(AuthError::Exists(name.to_owned()));
        }
        // Two version-4 UUIDs: 244 bits from the operating system's random source.
        let token = format!("fe_{}{}", uuid::Uuid::new_v4().simple(), uuid::Uuid::new_v4().simple());
        let h = hash(&token);
        entries.push((Entry { name: name.to_owned(), role, sha256: hex(&h) }, h));
        self.save()?;
        Ok(token)
    }

    /// Removes `name`'s token from the file (a running server notices within [`RELOAD_EVERY`]).
    pub fn remove(&mut self, name: &str) -> Result<(), AuthError> {
        let entries = self.entries.get_mut().unwrap_or_else(std::sync::PoisonError::into_inner);
        let before = entries.len();
        entries.retain(|(e, _)| e.name != name);
        if entries.len() == before {
            return Err(AuthError::Unknown(name.to_owned()));
        }
        self.save()
    }

    /// Every token's name and role.
    pub fn list(&self) -> Vec<(String, Role)> {
        self.read().iter().map(|(e, _)| (e.name.clone(), e.role)).collect()
    }

    /// Writes the whole file anew (mode 0600, then renamed over the old one, so a reader never
    /// sees half of it).
    fn save(&self) -> Result<(), AuthError> {
        let Some(path) = &self.path else { return Ok(()) };
        let mut text = String::new();
        for (e, _) in self.read().iter() {
            text.push_str(&serde_json::to_string(e).unwrap_or_default());
            text.push('\n');
        }
        crate::files::write_private(path, text.as_bytes()).map_err(|e| self.file_error(e))?;
        Ok(())
    }

    /// Reads the file again if it changed since it was last read; `Ok(true)` when it did. A file
    /// that does not parse leaves the tokens as they were (and is reported).
    pub fn reload_if_changed(&self) -> Result<bool, AuthError> {
        let Some(path) = &self.path else { return Ok(false) };
        let now = identity(path);
        if *self.seen.read().unwrap_or_else(std::sync::PoisonError::into_inner) == now {
            return Ok(false);
        }
        // Marked as seen first: a broken file is reported once, not at every look.
        *self.seen.write().unwrap_or_else(std::sync::PoisonError::into_inner) = now;
        let entries = parse(path)?;
        *self.entries.write().unwrap_or_else(std::sync::PoisonError::into_inner) = entries;
        self.changed.send_modify(|generation| *generation += 1);
        Ok(true)
    }

    /// Reloads the file whenever it changes (checked every [`RELOAD_EVERY`]) or on SIGHUP, for as
    /// long as the server runs.
    pub async fn watch(self: std::sync::Arc<Self>) {
        let mut looks = crate::reload::Looks::new();
        loop {
            if looks.next().await {
                // A SIGHUP reloads even if the file looks the same.
                *self.seen.write().unwrap_or_else(std::sync::PoisonError::into_inner) = None;
            }
            match self.reload_if_changed() {
                Ok(true) => tracing::info!(tokens = self.read().len(), "tokens file reloaded"),
                Ok(false) => {}
                Err(e) => tracing::error!(error = %e, "tokens file not reloaded: the tokens in force stay"),
            }
        }
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Vec<(Entry, [u8; 32])>> {
        self.entries.read().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Who holds `token`, comparing every hash in constant time.
    pub fn verify(&self, token: &str) -> Option<Principal> {
        let h = hash(token);
        let mut found = None;
        for (e, stored) in self.read().iter() {
            if bool::from(stored.ct_eq(&h)) {
                found = Some(Principal { name: e.name.clone(), role: e.role });
            }
        }
        found
    }

    /// Signals each change of the tokens in force (a reload that read the file anew).
    pub fn changes(&self) -> tokio::sync::watch::Receiver<u64> {
        self.changed.subscribe()
    }

    /// Whether any token exists.
    pub fn is_empty(&self) -> bool {
        self.read().is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_stored_hashed_and_verified() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("tokens.jsonl");
        let mut t = Tokens::load(&path).expect("empty");
        let op = t.add("alice", Role::Operator).expect("add");
        let view = t.add("bob", Role::Viewer).expect("add");
        let text = std::fs::read_to_string(&path).expect("file");
        assert!(!text.contains(&op) && !text.contains(&view), "only hashes are stored");
        let t = Tokens::load(&path).expect("reload");
        assert_eq!(t.verify(&op), Some(Principal { name: "alice".into(), role: Role::Operator }));
        assert_eq!(t.verify(&view).map(|p| p.role), Some(Role::Viewer));
        assert_eq!(t.verify("fe_nope"), None);
        let mut t = t;
        assert!(matches!(t.add("alice", Role::Viewer), Err(AuthError::Exists(_))));
        assert!(matches!(t.add("bad name", Role::Viewer), Err(AuthError::Name(_))));
        assert!("admin".parse::<Role>().is_err());
        let mode = std::fs::metadata(&path).expect("file").permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "the tokens file is private");
    }

    #[test]
    fn a_removed_token_is_refused_after_a_reload() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("tokens.jsonl");
        let mut cli = Tokens::load(&path).expect("empty");
        let alice = cli.add("alice", Role::Operator).expect("add");
        let bob = cli.add("bob", Role::Viewer).expect("add");
        let server = Tokens::load(&path).expect("load");
        assert!(server.verify(&alice).is_some());
        assert!(!server.reload_if_changed().expect("reload"), "nothing changed");
        cli.remove("alice").expect("remove");
        assert!(matches!(cli.remove("alice"), Err(AuthError::Unknown(_))));
        assert!(server.reload_if_changed().expect("reload"), "the removal is seen");
        assert_eq!(server.verify(&alice), None, "revoked");
        assert!(server.verify(&bob).is_some(), "the others stay");
        // A broken file keeps the tokens in force.
        std::fs::write(&path, "not json\n").expect("write");
        assert!(server.reload_if_changed().is_err());
        assert!(server.verify(&bob).is_some());
    }
}

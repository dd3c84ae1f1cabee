//! Bearer tokens with roles. The tokens file keeps only SHA-256 hashes (one JSON object a line);
//! a token is shown once, when it is made. Comparison is constant-time.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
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
#[derive(Debug, Clone, Default)]
pub struct Tokens {
    entries: Vec<(Entry, [u8; 32])>,
    path: Option<PathBuf>,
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
        Ok(Tokens { entries, path: Some(path.to_owned()) })
    }

    /// An in-memory store (tests, the demo).
    pub fn in_memory() -> Tokens {
        Tokens::default()
    }

    /// Makes a new token for `name` with `role`, saves its hash, and returns the token.
    pub fn add(&mut self, name: &str, role: Role) -> Result<String, AuthError> {
        let valid = (1..=64).contains(&name.len())
            && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
        if !valid {
            return Err(AuthError::Name(name.to_owned()));
        }
        if self.entries.iter().any(|(e, _)| e.name == name) {
            return Err(AuthError::Exists(name.to_owned()));
        }
        // Two version-4 UUIDs: 244 bits from the operating system's random source.
        let token = format!("fe_{}{}", uuid::Uuid::new_v4().simple(), uuid::Uuid::new_v4().simple());
        let h = hash(&token);
        let entry = Entry { name: name.to_owned(), role, sha256: hex(&h) };
        if let Some(path) = &self.path {
            use std::io::Write;
            let err = |e: std::io::Error| AuthError::File { path: path.display().to_string(), reason: e.to_string() };
            let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(err)?;
            let line = serde_json::to_string(&entry).unwrap_or_default();
            writeln!(f, "{line}").map_err(err)?;
        }
        self.entries.push((entry, h));
        Ok(token)
    }

    /// Who holds `token`, comparing every hash in constant time.
    pub fn verify(&self, token: &str) -> Option<Principal> {
        let h = hash(token);
        let mut found = None;
        for (e, stored) in &self.entries {
            if bool::from(stored.ct_eq(&h)) {
                found = Some(Principal { name: e.name.clone(), role: e.role });
            }
        }
        found
    }

    /// Whether any token exists.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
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
    }
}

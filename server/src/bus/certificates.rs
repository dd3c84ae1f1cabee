//! The TLS certificates a Zenoh file uses, read back: the one it listens with (its common name,
//! its expiry) and the fleet CA it trusts, for the router's checks and for `/metrics`
//! (`fleet_certificate_expiry_timestamp_seconds`, which the shipped alerts watch).

use zenoh::Config;

/// Which of a Zenoh file's certificates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Certificate {
    /// The one the session listens (and, with mutual TLS, connects) with.
    Listen,
    /// The CA it trusts.
    RootCa,
}

impl Certificate {
    pub const ALL: [Certificate; 2] = [Certificate::Listen, Certificate::RootCa];

    /// Its field in the file (`transport/link/tls/...`), also its metric label.
    pub fn field(self) -> &'static str {
        match self {
            Certificate::Listen => "listen_certificate",
            Certificate::RootCa => "root_ca_certificate",
        }
    }
}

/// The PEM bytes of `which` in `config`, inline (`..._base64`) or from the file it names; `None`
/// when the file sets neither.
pub fn pem_of(config: &Config, which: Certificate) -> Result<Option<Vec<u8>>, String> {
    use base64::Engine as _;
    let field = |key: String| config.get_json(&key).ok().and_then(|j| serde_json::from_str::<String>(&j).ok());
    let name = which.field();
    match (field(format!("transport/link/tls/{name}_base64")), field(format!("transport/link/tls/{name}"))) {
        (Some(b64), _) => base64::engine::general_purpose::STANDARD
            .decode(b64.trim())
            .map(Some)
            .map_err(|e| format!("{name}_base64: {e}")),
        (None, Some(path)) => std::fs::read(&path).map(Some).map_err(|e| format!("{path}: {e}")),
        (None, None) => Ok(None),
    }
}

/// The first certificate of `pem`: its common name and when it expires (Unix seconds).
pub fn read(pem: &[u8]) -> Result<(Option<String>, i64), String> {
    let (_, pem) = x509_parser::pem::parse_x509_pem(pem).map_err(|e| e.to_string())?;
    let cert = pem.parse_x509().map_err(|e| e.to_string())?;
    let cn = cert.subject().iter_common_name().next().and_then(|cn| cn.as_str().ok()).map(str::to_owned);
    Ok((cn, cert.validity().not_after.timestamp()))
}

/// When each certificate of the Zenoh file at `path` expires (Unix seconds); one that cannot be
/// read is logged and left out, so its alert sees no series rather than a wrong date.
pub fn expiries(path: &std::path::Path) -> Vec<(Certificate, i64)> {
    let config = match Config::from_file(path) {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(file = %path.display(), error = %e, "metrics: the zenoh file's certificates not read");
            return Vec::new();
        }
    };
    Certificate::ALL
        .into_iter()
        .filter_map(|which| match pem_of(&config, which).and_then(|pem| pem.map(|p| read(&p)).transpose()) {
            Ok(Some((_, not_after))) => Some((which, not_after)),
            Ok(None) => None,
            Err(e) => {
                tracing::warn!(file = %path.display(), certificate = which.field(), error = %e, "metrics: certificate not read");
                None
            }
        })
        .collect()
}

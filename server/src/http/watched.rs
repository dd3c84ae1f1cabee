//! What `/metrics` reports besides the fleet, for the alerts an operations team loads
//! (`packaging/prometheus/alerts.yml`): the database's size, the free space of its disk and the
//! size it may reach, and when the Zenoh file's TLS certificates expire. Read at each scrape, so
//! a renewed certificate or a cleaned disk shows at once.

use std::fmt::Write as _;
use std::path::PathBuf;

/// Where the watched figures come from.
#[derive(Debug, Clone, Default)]
pub struct Watched {
    /// The SQLite file (its `-wal` beside it counts too).
    pub db_file: Option<PathBuf>,
    /// `--max-db-bytes`: past it the ingest waits.
    pub max_db_bytes: Option<u64>,
    /// The Zenoh file, whose certificates' expiry is reported.
    pub zenoh_file: Option<PathBuf>,
}

impl Watched {
    /// Appends the figures, in Prometheus text format, to `out`.
    pub fn write(&self, out: &mut String) {
        let mut gauge = |name: &str, help: &str, samples: &[(&str, f64)]| {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge");
            for (labels, v) in samples {
                let _ = writeln!(out, "{name}{labels} {v}");
            }
        };
        if let Some(db) = &self.db_file {
            let wal = PathBuf::from(format!("{}-wal", db.display()));
            let size = |p: &std::path::Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
            gauge(
                "fleet_database_size_bytes",
                "Size of the database file and its write-ahead log.",
                &[("", (size(db) + size(&wal)) as f64)],
            );
            match rustix::fs::statvfs(db) {
                Ok(fs) => {
                    let block = fs.f_frsize as f64;
                    gauge(
                        "fleet_database_disk_available_bytes",
                        "Space left to the server on the database's file system.",
                        &[("", fs.f_bavail as f64 * block)],
                    );
                    gauge(
                        "fleet_database_disk_size_bytes",
                        "Size of the database's file system.",
                        &[("", fs.f_blocks as f64 * block)],
                    );
                }
                Err(e) => tracing::warn!(file = %db.display(), error = %e, "metrics: the database's disk not read"),
            }
        }
        if let Some(max) = self.max_db_bytes {
            gauge(
                "fleet_database_max_bytes",
                "--max-db-bytes: the size past which the ingest waits.",
                &[("", max as f64)],
            );
        }
        if let Some(zenoh) = &self.zenoh_file {
            let expiries = crate::bus::certificates::expiries(zenoh);
            let labels: Vec<(String, f64)> =
                expiries.iter().map(|(c, t)| (format!("{{certificate=\"{}\"}}", c.field()), *t as f64)).collect();
            let samples: Vec<(&str, f64)> = labels.iter().map(|(l, v)| (l.as_str(), *v)).collect();
            gauge(
                "fleet_certificate_expiry_timestamp_seconds",
                "When a TLS certificate of the server's Zenoh file expires (Unix time).",
                &samples,
            );
        }
    }
}

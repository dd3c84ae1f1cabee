//! The server's layering, checked on its source: only `bus` names Zenoh, only `db` holds SQL,
//! only `http` knows axum. A line that breaks a rule fails this test with its file and text.

use std::path::{Path, PathBuf};

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("read src") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// (what, the module it belongs to, words that give it away)
const RULES: [(&str, &str, &[&str]); 3] = [
    ("Zenoh", "bus", &["zenoh::", "zenoh_ext::", "use zenoh"]),
    ("SQL", "db", &["sqlx::", "rusqlite::", "SELECT ", "INSERT ", "UPDATE ", "DELETE FROM", "CREATE TABLE"]),
    ("axum", "http", &["axum::", "use axum", "tower_http::"]),
];

#[test]
fn zenoh_only_in_bus_sql_only_in_db_axum_only_in_http() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    assert!(files.len() > 20, "found the sources: {files:?}");
    let mut broken = Vec::new();
    for file in &files {
        let rel = file.strip_prefix(&src).expect("under src");
        let module = rel.components().next().and_then(|c| c.as_os_str().to_str()).unwrap_or("");
        let module = module.trim_end_matches(".rs");
        let text = std::fs::read_to_string(file).expect("read");
        for (n, line) in text.lines().enumerate() {
            let code = line.trim_start();
            if code.starts_with("//") {
                continue;
            }
            for (what, home, words) in RULES {
                if module != home && words.iter().any(|w| code.contains(w)) {
                    broken.push(format!("{}:{}: {what} outside {home}: {}", rel.display(), n + 1, code));
                }
            }
        }
    }
    assert!(broken.is_empty(), "layering broken:\n{}", broken.join("\n"));
}

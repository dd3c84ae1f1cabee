//! The server's layering, read from the crate graph (`cargo metadata`) and from the modules'
//! parsed source (syn): what each crate may depend on, and what each module may name. Only `bus`
//! names Zenoh, only `db` names the SQL drivers or writes SQL, only `http` names axum, and `http`
//! reaches the store only through the service (it names nothing of `db`). A path that breaks a
//! rule fails the test with its file, line and path.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use syn::visit::Visit;

/// (crate, crates it must not depend on, why)
const CRATE_RULES: &[(&str, &[&str], &str)] = &[
    ("proto", &["agent", "server", "zenoh", "sqlx", "axum"], "the protocol is data and its validation only"),
    ("agent", &["server", "sqlx", "axum"], "a robot runs without the server's code"),
];

/// The normal (not dev, not build) dependencies of each workspace package.
fn normal_dependencies() -> Vec<(String, BTreeSet<String>)> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline", "--manifest-path"])
        .arg(&manifest)
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata is JSON");
    let packages = meta["packages"].as_array().expect("packages");
    packages
        .iter()
        .map(|p| {
            let deps = p["dependencies"].as_array().expect("dependencies");
            let normal = deps
                .iter()
                .filter(|d| d["kind"].is_null())
                .map(|d| d["name"].as_str().unwrap_or_default().to_owned())
                .collect();
            (p["name"].as_str().unwrap_or_default().to_owned(), normal)
        })
        .collect()
}

#[test]
fn crates_depend_only_on_what_their_job_needs() {
    let graph = normal_dependencies();
    assert!(graph.len() >= 3, "the workspace's packages: {graph:?}");
    let mut broken = Vec::new();
    for (krate, forbidden, why) in CRATE_RULES {
        let (_, deps) = graph.iter().find(|(n, _)| n == krate).unwrap_or_else(|| panic!("no package {krate}"));
        for f in *forbidden {
            if deps.contains(*f) {
                broken.push(format!("{krate} depends on {f}: {why}"));
            }
        }
    }
    assert!(broken.is_empty(), "crate graph broken:\n{}", broken.join("\n"));
}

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

/// The module path of a source file under `src/` (`http/page/mod.rs` is `http::page`).
fn module_of(rel: &Path) -> Vec<String> {
    let mut parts: Vec<String> = rel.iter().map(|c| c.to_string_lossy().into_owned()).collect();
    let file = parts.pop().unwrap_or_default();
    let stem = file.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        parts.push(stem.to_owned());
    }
    parts
}

/// A path named in a file: its segments made absolute where it starts with `crate`, `super` or
/// `self` (an external crate's path keeps its first segment), and the line it is on.
#[derive(Debug)]
struct Named {
    path: Vec<String>,
    line: usize,
}

struct Collector<'a> {
    module: &'a [String],
    named: Vec<Named>,
    /// String literals (outside and inside macros) with their line: where SQL would be.
    strings: Vec<(String, usize)>,
}

impl Collector<'_> {
    fn resolve(&self, segments: Vec<String>) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        let mut iter = segments.into_iter().peekable();
        match iter.peek().map(String::as_str) {
            Some("crate") => {
                iter.next();
            }
            Some("self") => {
                out.extend(self.module.iter().cloned());
                iter.next();
            }
            Some("super") => {
                out.extend(self.module.iter().cloned());
                while iter.peek().map(String::as_str) == Some("super") {
                    out.pop();
                    iter.next();
                }
            }
            _ => return segments_or(iter),
        }
        out.extend(iter);
        out
    }

    fn add(&mut self, segments: Vec<String>, line: usize) {
        let path = self.resolve(segments);
        self.named.push(Named { path, line });
    }

    fn use_tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree, line: usize) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.use_tree(prefix, &p.tree, line);
                prefix.pop();
            }
            syn::UseTree::Name(n) => {
                let mut full = prefix.clone();
                if n.ident != "self" {
                    full.push(n.ident.to_string());
                }
                self.add(full, line);
            }
            syn::UseTree::Rename(r) => {
                let mut full = prefix.clone();
                full.push(r.ident.to_string());
                self.add(full, line);
            }
            syn::UseTree::Glob(_) => self.add(prefix.clone(), line),
            syn::UseTree::Group(g) => {
                for t in &g.items {
                    self.use_tree(prefix, t, line);
                }
            }
        }
    }

    fn tokens(&mut self, tokens: proc_macro2::TokenStream) {
        let mut previous: Vec<String> = Vec::new();
        for tt in tokens {
            match tt {
                proc_macro2::TokenTree::Group(g) => self.tokens(g.stream()),
                proc_macro2::TokenTree::Literal(l) => {
                    let line = l.span().start().line;
                    self.strings.push((l.to_string(), line));
                }
                proc_macro2::TokenTree::Ident(i) => {
                    // `crate::db::x` inside a macro's arguments.
                    previous.push(i.to_string());
                    if previous.len() > 1 && previous[0] == "crate" {
                        let line = i.span().start().line;
                        self.add(previous.clone(), line);
                    }
                    continue;
                }
                proc_macro2::TokenTree::Punct(p) if p.as_char() == ':' => continue,
                proc_macro2::TokenTree::Punct(_) => {}
            }
            previous.clear();
        }
    }
}

fn segments_or(iter: impl Iterator<Item = String>) -> Vec<String> {
    iter.collect()
}

impl<'ast> Visit<'ast> for Collector<'_> {
    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        let line = u.use_token.span.start().line;
        self.use_tree(&mut Vec::new(), &u.tree, line);
    }

    fn visit_path(&mut self, p: &'ast syn::Path) {
        let segments: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
        // One segment is a local name (a variable may be called `zenoh`); an item is reached by
        // a longer path or through a `use`, which is read above.
        if let Some(first) = p.segments.first().filter(|_| segments.len() > 1) {
            let line = first.ident.span().start().line;
            self.add(segments, line);
        }
        syn::visit::visit_path(self, p);
    }

    fn visit_macro(&mut self, m: &'ast syn::Macro) {
        self.tokens(m.tokens.clone());
        syn::visit::visit_macro(self, m);
    }

    // Doc comments are attributes: prose may name SQL.
    fn visit_attribute(&mut self, _: &'ast syn::Attribute) {}

    fn visit_lit_str(&mut self, s: &'ast syn::LitStr) {
        self.strings.push((s.value(), s.span().start().line));
    }
}

/// (what, the module it belongs to, the paths' first segments that give it away)
const PATH_RULES: [(&str, &str, &[&str]); 3] = [
    ("Zenoh", "bus", &["zenoh", "zenoh_ext"]),
    ("a SQL driver", "db", &["sqlx", "rusqlite"]),
    ("axum", "http", &["axum", "tower_http", "askama_web"]),
];

/// Words of SQL that only `db` writes.
const SQL: [&str; 6] = ["SELECT ", "INSERT ", "UPDATE ", "DELETE FROM", "CREATE TABLE", "PRAGMA "];

#[test]
fn each_module_names_only_what_its_layer_may() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    assert!(files.len() > 20, "found the sources: {files:?}");
    let mut broken = Vec::new();
    let mut http_paths = 0;
    for file in &files {
        let rel = file.strip_prefix(&src).expect("under src");
        let module = module_of(rel);
        let top = module.first().map(String::as_str).unwrap_or("");
        let text = std::fs::read_to_string(file).expect("read");
        let ast = syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", rel.display()));
        let mut c = Collector { module: &module, named: Vec::new(), strings: Vec::new() };
        c.visit_file(&ast);
        for n in &c.named {
            let first = n.path.first().map(String::as_str).unwrap_or("");
            for (what, home, words) in PATH_RULES {
                if top != home && words.contains(&first) {
                    broken.push(format!("{}:{}: {what} outside {home}: {}", rel.display(), n.line, n.path.join("::")));
                }
            }
            if top == "http" {
                http_paths += 1;
                if first == "db" {
                    broken.push(format!(
                        "{}:{}: http names the store (ask the service): {}",
                        rel.display(),
                        n.line,
                        n.path.join("::")
                    ));
                }
            }
        }
        if top != "db" {
            for (s, line) in &c.strings {
                if let Some(word) = SQL.iter().find(|w| s.contains(**w)) {
                    broken.push(format!("{}:{line}: SQL ({}) outside db", rel.display(), word.trim()));
                }
            }
        }
    }
    assert!(http_paths > 100, "the http modules' paths were read ({http_paths})");
    assert!(broken.is_empty(), "layering broken:\n{}", broken.join("\n"));
}

/// The checker finds what it is for: a use of the store from http, relative or absolute, and
/// SQL in a macro.
#[test]
fn the_checker_sees_relative_and_absolute_paths() {
    let module = vec!["http".to_owned(), "page".to_owned()];
    let text = r#"
        use super::super::db::Db;
        use crate::{db::queries::Robot, service::Fleet};
        fn f() { let _ = format!("SELECT {}", crate::db::DEFAULT_URL); }
    "#;
    let ast = syn::parse_file(text).expect("parses");
    let mut c = Collector { module: &module, named: Vec::new(), strings: Vec::new() };
    c.visit_file(&ast);
    let paths: Vec<String> = c.named.iter().map(|n| n.path.join("::")).collect();
    for want in ["db::Db", "db::queries::Robot", "service::Fleet", "db::DEFAULT_URL"] {
        assert!(paths.iter().any(|p| p == want), "{want} in {paths:?}");
    }
    assert!(c.strings.iter().any(|(s, _)| s.contains("SELECT ")), "{:?}", c.strings);
}

//! The server's layering, read from the crate graph (`cargo metadata`) and from the modules'
//! parsed source (syn): what each crate may depend on, and what each module may name. Only `bus`
//! names Zenoh, only `db` names the SQL drivers or writes SQL, only `http` names axum, and `http`
//! reaches the store only through the service (it names nothing of `db`). A path that breaks a
//! rule fails the test with its file, line and path.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use syn::visit::Visit;

/// (crate, crates it must not link, directly or through another, and why)
const CRATE_RULES: &[(&str, &[&str], &str)] = &[
    ("proto", &["agent", "server", "zenoh", "sqlx", "axum", "clap"], "the protocol is data and its validation only"),
    ("session", &["agent", "server", "sqlx", "axum"], "opening a Zenoh session is all it does"),
    ("agent", &["server", "sqlx", "axum"], "a robot runs without the server's code"),
    (
        "server",
        &["agent", "plotters", "aedat", "demo"],
        "the production server links no controller, figure or recording code (the demo's robots are the demo crate's)",
    ),
];

/// Every package each workspace package links in a normal build (not dev, not build
/// dependencies), through any path: the closure of the resolved graph, as `cargo tree -e normal`.
fn normal_dependencies() -> Vec<(String, BTreeSet<String>)> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    // This machine's platform only: the others' dependencies are neither linked nor downloaded.
    let rustc = std::process::Command::new(std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into()))
        .arg("-vV")
        .output()
        .expect("rustc -vV runs");
    let host = String::from_utf8_lossy(&rustc.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(str::to_owned))
        .expect("rustc -vV names the host");
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--offline", "--locked", "--filter-platform", &host])
        .arg("--manifest-path")
        .arg(&manifest)
        .output()
        .expect("cargo metadata runs");
    assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata is JSON");
    let name_of = |id: &str| -> String {
        meta["packages"]
            .as_array()
            .expect("packages")
            .iter()
            .find(|p| p["id"] == id)
            .and_then(|p| p["name"].as_str())
            .unwrap_or(id)
            .to_owned()
    };
    let nodes = meta["resolve"]["nodes"].as_array().expect("resolve nodes");
    // id -> ids it depends on normally (a dependency that is a normal one on some target).
    let edges: std::collections::BTreeMap<&str, Vec<&str>> = nodes
        .iter()
        .map(|n| {
            let deps = n["deps"]
                .as_array()
                .expect("deps")
                .iter()
                .filter(|d| d["dep_kinds"].as_array().is_some_and(|k| k.iter().any(|k| k["kind"].is_null())))
                .filter_map(|d| d["pkg"].as_str())
                .collect();
            (n["id"].as_str().expect("id"), deps)
        })
        .collect();
    let members = meta["workspace_members"].as_array().expect("members");
    members
        .iter()
        .filter_map(|m| m.as_str())
        .map(|root| {
            let mut seen = BTreeSet::new();
            let mut todo = vec![root];
            while let Some(id) = todo.pop() {
                for dep in edges.get(id).into_iter().flatten() {
                    if seen.insert(*dep) {
                        todo.push(dep);
                    }
                }
            }
            (name_of(root), seen.into_iter().map(name_of).collect())
        })
        .collect()
}

#[test]
fn crates_depend_only_on_what_their_job_needs() {
    let graph = normal_dependencies();
    assert!(graph.len() >= 5, "the workspace's packages: {graph:?}");
    // The closure is real: the server links hyper through axum and Zenoh's transport through zenoh.
    let links = |krate: &str, dep: &str| graph.iter().any(|(n, deps)| n == krate && deps.contains(dep));
    assert!(links("server", "hyper") && links("server", "zenoh-transport") && links("agent", "plotters"), "{graph:?}");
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

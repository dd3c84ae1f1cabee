//! Helpers for the end-to-end tests under `tests/tests/`: they run whole missions and explain a
//! failure with the full table, not just the number that missed.

use agent::bench::{self, BenchOptions, BenchReport, RunReport};
use agent::control::ControllerKind;
use agent::plant::sim::{self, Profile};
use std::path::PathBuf;

/// The repository root (the tests crate lives one level below it).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// A fixture profile from `tests/fixtures/profiles/`.
pub fn fixture_profile(name: &str) -> Profile {
    let path = repo_root().join("tests/fixtures/profiles").join(name);
    Profile::load(path.to_str().expect("utf-8 path")).unwrap_or_else(|e| panic!("fixture {name}: {e}"))
}

/// Runs the bench on `profile` over every built-in environment and app.
pub fn bench_all(profile: Profile, controllers: &[ControllerKind], noise: Option<f64>, seed: u64) -> BenchReport {
    let apps = profile.apps.iter().map(|a| a.name.clone()).collect();
    let opts = BenchOptions {
        profile,
        environments: sim::builtin_environments(),
        apps,
        controllers: controllers.to_vec(),
        seed,
        noise,
        trace: false,
    };
    bench::run(&opts).expect("bench runs")
}

/// The run of `controller` on `environment` x `app`.
pub fn find<'a>(report: &'a BenchReport, controller: &str, environment: &str, app: &str) -> &'a RunReport {
    report
        .runs
        .iter()
        .find(|r| r.controller == controller && r.environment == environment && r.app == app)
        .unwrap_or_else(|| panic!("no run {controller} {environment} {app}\n{}", bench::table(report)))
}

/// Checks `ok` for every run of `controller`, collecting every failure with the table.
pub fn check_runs(report: &BenchReport, controller: &str, what: &str, ok: impl Fn(&RunReport) -> bool) {
    let bad: Vec<String> = report
        .runs
        .iter()
        .filter(|r| r.controller == controller && !ok(r))
        .map(|r| format!("{} {}: {r:?}", r.environment, r.app))
        .collect();
    assert!(bad.is_empty(), "{controller}: {what} fails on\n{}\n\n{}", bad.join("\n"), bench::table(report));
}

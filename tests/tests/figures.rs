//! The figures committed under `docs/figures/` are the ones `fleet-agent figures` makes today: a
//! change to the simulator or a controller that moves a figure fails here until they are remade.

use agent::plant::sim::Profile;
use fleet_tests::repo_root;

const REGENERATE: &str = "cargo run --release -p agent --bin fleet-agent -- figures --out docs/figures";

#[test]
fn the_committed_figures_are_current() {
    let files = agent::figures::render_all(&Profile::tx2()).expect("the figures render");
    let dir = repo_root().join("docs/figures");
    let mut stale = Vec::new();
    for (name, contents) in &files {
        match std::fs::read_to_string(dir.join(name)) {
            Ok(committed) if committed == *contents => {}
            Ok(committed) => {
                stale.push(format!("{name}: differs ({} bytes committed, {} made)", committed.len(), contents.len()))
            }
            Err(e) => stale.push(format!("{name}: {e}")),
        }
    }
    let made: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let name = entry.expect("a directory entry").file_name().to_string_lossy().into_owned();
        if !made.contains(&name.as_str()) {
            stale.push(format!("{name}: committed but no longer made"));
        }
    }
    assert!(stale.is_empty(), "stale figures; regenerate with `{REGENERATE}`:\n{}", stale.join("\n"));
}

#[test]
fn the_shipped_paper_fit_profile_is_what_calibrate_makes() {
    let base = Profile::tx2();
    let fit = agent::calibrate::paper::fit(&base);
    let made = agent::calibrate::paper::profile_file(&base, &fit);
    let path = repo_root().join("agent/profiles/paper-fit.toml");
    let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        committed == made,
        "agent/profiles/paper-fit.toml is stale; regenerate with \
         `cargo run --release -p agent --bin fleet-agent -- calibrate --to-paper --out agent/profiles`"
    );
    let loaded = Profile::load("paper-fit").expect("built in");
    assert_eq!(loaded.motor.b, fit.profile.motor.b);
}

#[test]
fn every_figure_is_well_formed_svg_with_its_parts() {
    let files = agent::figures::render_all(&Profile::tx2()).expect("the figures render");
    // (file, text it must contain)
    let table = [
        ("space-medium-corners.svg", "frontier (lowest feasible frequency per speed)"),
        ("space-medium-corners.svg", "optimum: "),
        ("frontier-low.svg", "reconstruction"),
        ("throughput.svg", "as-star"),
        ("energy.svg", "frontier saves"),
        ("mission.svg", "motor"),
        ("savings.md", "| the paper's reported result | 50.5 % | 41.0 % | 31.0 % |"),
        ("paper-fit.md", "| low: energy saved | 50.5 % |"),
    ];
    for (name, needle) in table {
        let (_, contents) = files.iter().find(|(n, _)| n == name).unwrap_or_else(|| panic!("{name} is made"));
        assert!(contents.contains(needle), "{name} lacks {needle:?}");
    }
    for (name, contents) in files.iter().filter(|(n, _)| n.ends_with(".svg")) {
        assert!(contents.starts_with("<svg") && contents.trim_end().ends_with("</svg>"), "{name}");
    }
}

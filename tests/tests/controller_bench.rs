//! The controller's targets, on whole simulated missions (seeded, so deterministic).

use agent::control::ControllerKind::{Frontier, Paper};
use agent::plant::sim::Profile;
use fleet_tests::{bench_all, check_runs, find, fixture_profile};

const STATIONARY: [&str; 3] = ["low", "medium", "high"];

#[test]
fn frontier_is_within_3_percent_of_the_oracle_with_half_the_probes_of_paper() {
    let report = bench_all(Profile::tx2(), &[Frontier, Paper], Some(0.0), 1);
    check_runs(&report, "frontier", "ratio <= 1.03 stationary, <= 1.06 mixed", |r| {
        r.ratio_to_oracle <= if r.environment == "mixed" { 1.06 } else { 1.03 }
    });
    check_runs(&report, "frontier", "below_throughput_fraction <= 0.005 stationary", |r| {
        r.environment == "mixed" || r.below_throughput_fraction <= 0.005
    });
    for env in STATIONARY {
        for app in ["reconstruction", "filtered-corners", "corners"] {
            let ours = find(&report, "frontier", env, app);
            let theirs = find(&report, "paper", env, app);
            assert!(
                2 * ours.probes <= theirs.probes,
                "{env} {app}: frontier {} probes, paper {}\n{}",
                ours.probes,
                theirs.probes,
                agent::bench::table(&report)
            );
            assert!(ours.ratio_to_oracle < theirs.ratio_to_oracle, "{env} {app}: frontier beats paper");
        }
    }
}

#[test]
fn frontier_holds_under_5_percent_noise_without_oscillating() {
    for seed in [1, 2, 3] {
        let report = bench_all(Profile::tx2(), &[Frontier], Some(0.05), seed);
        check_runs(&report, "frontier", "ratio <= 1.06 at noise 0.05", |r| r.ratio_to_oracle <= 1.06);
        check_runs(&report, "frontier", "<= 2 changes per 100 m after converging (stationary)", |r| {
            r.environment == "mixed" || f64::from(r.config_changes_after_converge) <= 2.0 * r.distance_m / 100.0
        });
    }
}

#[test]
fn frontier_holds_on_profiles_it_was_not_tuned_on() {
    for name in ["memory-bound-8x15.toml", "emc-coupled-16x7.toml"] {
        let profile = fixture_profile(name);
        assert_ne!(profile.grid.freqs.len(), 12, "{name}: another grid");
        let report = bench_all(profile, &[Frontier], Some(0.0), 1);
        check_runs(&report, "frontier", &format!("{name}: ratio <= 1.05"), |r| r.ratio_to_oracle <= 1.05);
    }
}

#[test]
fn baselines_behave_as_the_paper_found() {
    let report = bench_all(Profile::tx2(), &[agent::control::ControllerKind::Hs], Some(0.0), 1);
    // HS loses events in every environment.
    check_runs(&report, "hs", "loses events", |r| r.below_throughput_fraction > 0.5);
}

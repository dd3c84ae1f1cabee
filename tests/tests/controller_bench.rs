//! The controller's targets, on whole simulated missions (seeded, so deterministic).

use agent::control::ControllerKind::{Frontier, Paper};
use agent::plant::sim::{Profile, UtilisationReading};
use agent::units::Bits;
use fleet_tests::{
    bench_all, bench_on, check_frontier_beats_paper, check_runs, find, fixture_environments, fixture_profile,
    print_worst,
};

const STATIONARY: [&str; 3] = ["low", "medium", "high"];

#[test]
fn frontier_is_within_3_percent_of_the_oracle_with_half_the_probes_of_paper() {
    let report = bench_all(Profile::tx2(), &[Frontier, Paper], Some(0.0), 1);
    print_worst(&report, "frontier", "tx2, noiseless");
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
        print_worst(&report, "frontier", &format!("tx2, noise 0.05, seed {seed}"));
        check_runs(&report, "frontier", "ratio <= 1.06 at noise 0.05", |r| r.ratio_to_oracle <= 1.06);
        check_runs(&report, "frontier", "<= 2 changes per 100 m after converging (stationary)", |r| {
            r.environment == "mixed" || f64::from(r.config_changes_after_converge) <= 2.0 * r.distance_m / 100.0
        });
    }
}

#[test]
fn frontier_holds_at_10_percent_noise_without_oscillating() {
    for seed in 1..=5 {
        let report = bench_all(Profile::tx2(), &[Frontier, Paper], Some(0.1), seed);
        print_worst(&report, "frontier", &format!("tx2, noise 0.1, seed {seed}"));
        let what = |target: &str| format!("seed {seed}, noise 0.1: {target}");
        check_runs(&report, "frontier", &what("ratio <= 1.05"), |r| r.ratio_to_oracle <= 1.05);
        check_runs(&report, "frontier", &what("<= 2 changes per 100 m after converging (stationary)"), |r| {
            r.environment == "mixed" || f64::from(r.config_changes_after_converge) <= 2.0 * r.distance_m / 100.0
        });
        check_runs(&report, "frontier", &what("below_throughput_fraction <= 0.005"), |r| {
            r.below_throughput_fraction <= 0.005
        });
        check_frontier_beats_paper(&report, &what("every case"));
    }
}

#[test]
fn frontier_needs_no_utilisation_reading() {
    let mut profile = Profile::tx2();
    profile.sensors.utilisation = UtilisationReading::Absent;
    let report = bench_all(profile, &[Frontier, Paper], Some(0.0), 1);
    print_worst(&report, "frontier", "tx2 without a utilisation reading");
    check_runs(&report, "frontier", "no utilisation reading: ratio <= 1.02", |r| r.ratio_to_oracle <= 1.02);
    check_frontier_beats_paper(&report, "no utilisation reading");
}

#[test]
fn frontier_holds_when_the_robot_departs_from_its_model() {
    // (what departs, how): each of the simulator's options alone, on the built-in robot, noiseless.
    type Change = fn(&mut Profile);
    let options: [(&str, Change); 7] = [
        ("capacity saturating with frequency (4 us stall per event)", |p| p.cpu.stall_s = 4e-6),
        ("acceleration energy (5 kg)", |p| p.motor.mass_kg = 5.0),
        ("events sublinear in speed, camera bus saturating", |p| {
            p.camera.speed_exponent = 0.9;
            p.camera.max_rate = Some(3e6);
        }),
        ("events superlinear in speed (motion blur)", |p| p.camera.speed_exponent = 1.3),
        ("entropy scattered around the density (0.3 bits)", |p| p.sensors.entropy_scatter = Bits(0.3)),
        ("noisy utilisation reading", |p| p.sensors.utilisation = UtilisationReading::Noisy),
        ("no utilisation reading", |p| p.sensors.utilisation = UtilisationReading::Absent),
    ];
    for (what, change) in options {
        let mut profile = Profile::tx2();
        change(&mut profile);
        assert_ne!(profile, Profile::tx2(), "{what}: the option changes the robot");
        let report = bench_all(profile, &[Frontier, Paper], Some(0.0), 1);
        print_worst(&report, "frontier", what);
        check_runs(&report, "frontier", &format!("{what}: ratio <= 1.03"), |r| r.ratio_to_oracle <= 1.03);
        check_runs(&report, "frontier", &format!("{what}: below <= 0.005 stationary"), |r| {
            r.environment == "mixed" || r.below_throughput_fraction <= 0.005
        });
        check_frontier_beats_paper(&report, what);
    }
    // Correlated noise needs noise to correlate.
    let mut profile = Profile::tx2();
    profile.sensors.noise_correlation = 0.8;
    let report = bench_all(profile, &[Frontier, Paper], Some(0.05), 1);
    print_worst(&report, "frontier", "AR(1) noise 0.05, coefficient 0.8");
    check_runs(&report, "frontier", "AR(1) noise 0.05, 0.8: ratio <= 1.05", |r| r.ratio_to_oracle <= 1.05);
    check_frontier_beats_paper(&report, "AR(1) noise");
}

#[test]
fn frontier_holds_on_profiles_it_was_not_tuned_on() {
    for name in
        ["memory-bound-8x15.toml", "emc-coupled-16x7.toml", "rough-rover-10x11.toml", "drifting-sensors-12x9.toml"]
    {
        let profile = fixture_profile(name);
        assert_ne!(profile.grid.freqs.len() * profile.grid.speeds.len(), 12 * 13, "{name}: another grid");
        let report = bench_all(profile, &[Frontier, Paper], None, 1);
        print_worst(&report, "frontier", name);
        check_runs(&report, "frontier", &format!("{name}: ratio <= 1.05"), |r| r.ratio_to_oracle <= 1.05);
        check_runs(&report, "frontier", &format!("{name}: below <= 0.005 stationary"), |r| {
            r.environment == "mixed" || r.below_throughput_fraction <= 0.005
        });
        check_frontier_beats_paper(&report, name);
    }
}

#[test]
fn frontier_holds_on_short_paths_and_on_a_path_that_changes_every_5_m() {
    let environments = fixture_environments("short-and-changing.toml");
    let report = bench_on(Profile::tx2(), environments.clone(), &[Frontier, Paper], Some(0.0), 1);
    print_worst(&report, "frontier", "10 m paths and every 5 m, noiseless");
    check_runs(&report, "frontier", "noiseless: ratio <= 1.05", |r| r.ratio_to_oracle <= 1.05);
    // Every change to a busier scene loses events until it is seen (a tick) and the robot has
    // slowed (braking on the slowest level and the maximum frequency).
    check_runs(&report, "frontier", "noiseless: below <= 0.005", |r| r.below_throughput_fraction <= 0.005);
    check_frontier_beats_paper(&report, "short and changing paths, noiseless");
    // Noisy readings need longer measurements (the window grows until J/m is known to 1 %), and on
    // 10 m the search is a large part of the mission.
    let report = bench_on(Profile::tx2(), environments, &[Frontier, Paper], Some(0.05), 1);
    print_worst(&report, "frontier", "10 m paths and every 5 m, noise 0.05");
    check_runs(&report, "frontier", "noise 0.05: ratio <= 1.10 on 10 m", |r| {
        r.environment == "every-5m" || r.ratio_to_oracle <= 1.10
    });
    check_runs(&report, "frontier", "noise 0.05: below <= 0.01 on 10 m", |r| {
        r.environment == "every-5m" || r.below_throughput_fraction <= 0.01
    });
    check_frontier_beats_paper(&report, "short and changing paths, noise 0.05");
}

#[test]
fn baselines_behave_as_the_paper_found() {
    let report = bench_all(Profile::tx2(), &[agent::control::ControllerKind::Hs], Some(0.0), 1);
    // HS loses events in every environment.
    check_runs(&report, "hs", "loses events", |r| r.below_throughput_fraction > 0.5);
}

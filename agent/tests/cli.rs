//! The `fleet-agent` command line: the bench's JSON shape and clear errors for bad input.

use std::process::Command;

fn agent_cmd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fleet-agent"))
}

#[test]
fn bench_writes_the_documented_json() {
    let dir = tempfile::tempdir().expect("temp dir");
    let json = dir.path().join("bench.json");
    let out = agent_cmd()
        .args(["bench", "--environment", "low", "--app", "corners", "--controller", "frontier", "--json"])
        .arg(&json)
        .output()
        .expect("runs");
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("frontier"), "{table}");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("json written")).expect("valid json");
    assert_eq!(v["profile"], "tx2");
    let runs = v["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 1, "only the controller asked for is reported: {v}");
    let r = &runs[0];
    for key in [
        "controller",
        "environment",
        "app",
        "energy_j",
        "distance_m",
        "j_per_m",
        "ratio_to_oracle",
        "probes",
        "converge_s",
        "below_throughput_fraction",
        "config_changes_after_converge",
    ] {
        assert!(!r[key].is_null(), "{key} missing in {r}");
    }
    for key in ["hs", "as", "as-star"] {
        assert!(r["savings_vs"][key].is_f64(), "savings_vs.{key} missing in {r}");
    }
    let e = r["energy_j"].as_f64().expect("number");
    let d = r["distance_m"].as_f64().expect("number");
    assert!((r["j_per_m"].as_f64().expect("number") - e / d).abs() < 1e-9);
    assert!(d >= 100.0, "the whole path is driven: {d}");
}

#[test]
fn bad_input_is_refused_with_a_message_naming_it() {
    // (arguments, text the error must contain)
    let table: [(&[&str], &str); 6] = [
        (&["bench", "--controller", "fastest"], "controller must be one of"),
        (&["bench", "--app", "slam"], "unknown app \"slam\""),
        (&["bench", "--environment", "moon"], "unknown environment \"moon\""),
        (&["bench", "--noise", "2"], "--noise must be in [0, 0.5]"),
        (&["run", "--robot-id", "Robot_1"], "--robot-id must match"),
        (&["run", "--robot-id", "r1", "--state-dir", "/proc/fleet-agent"], "give --state-dir DIR"),
    ];
    for (args, expected) in table {
        let out = agent_cmd().args(args).output().expect("runs");
        assert!(!out.status.success(), "{args:?} must fail");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
}

#[test]
fn a_broken_profile_file_names_the_file_and_the_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("bad.toml");
    let broken = include_str!("../profiles/tx2.toml").replace("idle_w = 0.25", "idle_w = -0.25");
    std::fs::write(&path, broken).expect("write");
    let out = agent_cmd().args(["bench", "--profile"]).arg(&path).output().expect("runs");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.toml") && stderr.contains("cpu.idle_w"), "{stderr}");
}

/// Runs `fleet-agent run` for r1 (low entropy, 50x) keeping its state in `state`, until a log
/// line holds `until` or 30 s pass; (whether it did, the whole log).
fn run_until(state: &std::path::Path, until: &str) -> (bool, String) {
    use std::io::{BufRead, BufReader};
    use std::sync::mpsc;
    use std::time::Duration;
    let mut child = agent_cmd()
        .args(["run", "--robot-id", "r1", "--environment", "low", "--speedup", "50", "--state-dir"])
        .arg(state)
        .env("RUST_LOG", "info")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawns");
    let stderr = child.stderr.take().expect("piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut seen = Vec::new();
    let reached = loop {
        match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(line) => {
                let done = line.contains(until);
                seen.push(line);
                if done {
                    break true;
                }
            }
            Err(_) => break false,
        }
    };
    let _ = child.kill();
    let _ = child.wait();
    (reached, seen.join("\n"))
}

#[test]
fn run_logs_what_the_controller_decides_and_why() {
    let state = tempfile::tempdir().expect("state dir");
    let (converged, log) = run_until(state.path(), "converged");
    assert!(converged, "no convergence logged within 30 s:\n{log}");
    assert!(log.contains("retune_started") && log.contains("probe"), "{log}");
}

#[test]
fn a_bad_state_file_is_refused_once_and_the_robot_runs_on_its_safe_values() {
    let good = r#"{"schema": 2, "robot": "r1", "config": {"controller": "frontier", "entropy_threshold": 0.4,
        "energy_threshold": 0.02, "settle_ms": 500, "measure_ms": 1000, "grace_ms": 2000, "throughput_min": 1.0,
        "safe_freq_khz": 2035200, "safe_speed_mps": 0.1, "pinned": null}}"#;
    // (file contents, what the refusal says)
    let table = [
        (good[..good.len() / 2].to_owned(), "not a stored configuration"),
        ("{{{ not json".to_owned(), "not a stored configuration"),
        (good.replace("\"r1\"", "\"r9\""), "belongs to robot \"r9\", not \"r1\""),
        (good.replace("2035200", "2035201"), "does not fit this robot's grid"),
    ];
    for (contents, reason) in table {
        let state = tempfile::tempdir().expect("state dir");
        std::fs::write(state.path().join("config.json"), &contents).expect("write");
        let (converged, log) = run_until(state.path(), "converged");
        assert!(converged, "{reason}: the robot did not run on (no convergence within 30 s):\n{log}");
        let refusals: Vec<&str> = log.lines().filter(|l| l.contains("stored configuration refused")).collect();
        assert_eq!(refusals.len(), 1, "{reason}: logged once:\n{log}");
        assert!(refusals[0].contains(reason), "{reason}: {}", refusals[0]);
    }
    // The good file is taken: the robot starts on what it last applied.
    let state = tempfile::tempdir().expect("state dir");
    std::fs::write(state.path().join("config.json"), good).expect("write");
    let (started, log) = run_until(state.path(), "starting on the configuration this robot last applied");
    assert!(started, "{log}");
}

#[test]
fn probe_hw_reports_policies_and_rails_of_a_fake_tree() {
    let t = tempfile::tempdir().expect("dir");
    let root = t.path();
    let put = |rel: &str, v: &str| {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().expect("parent")).expect("dir");
        std::fs::write(p, format!("{v}\n")).expect("write");
    };
    let pol = "sys/devices/system/cpu/cpufreq/policy0";
    for (f, v) in [
        ("scaling_available_frequencies", "345600 1267200 2035200"),
        ("related_cpus", "0-3"),
        ("affected_cpus", "0 1 2 3"),
        ("scaling_available_governors", "schedutil userspace"),
        ("scaling_governor", "schedutil"),
    ] {
        put(&format!("{pol}/{f}"), v);
    }
    put("sys/bus/i2c/drivers/ina3221x/0-0040/iio:device0/rail_name_1", "VDD_SYS_CPU");
    put("sys/bus/i2c/drivers/ina3221x/0-0040/iio:device0/in_power1_input", "1250");
    let out = agent_cmd().args(["probe-hw", "--json", "--sysfs-root"]).arg(root).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["cpu_policies"][0]["policy"], 0);
    assert_eq!(v["cpu_policies"][0]["cpus"], serde_json::json!([0, 1, 2, 3]));
    assert_eq!(v["cpu_policies"][0]["frequencies_khz"], serde_json::json!([345600, 1267200, 2035200]));
    assert_eq!(v["cpu_policies"][0]["userspace"], true);
    assert_eq!(v["power_rails"][0]["label"], "VDD_SYS_CPU");
    assert_eq!(v["power_rails"][0]["source"], "iio-ina3221");
    assert_eq!(v["power_rails"][0]["power_w"], 1.25);
}

#[test]
fn calibrate_fits_a_surface_file_and_refuses_a_broken_one_without_writing() {
    let dir = tempfile::tempdir().expect("temp dir");
    // A surface in the server's shape, from a survey of the built-in robot.
    let p = agent::plant::sim::Profile::tx2();
    let env = &agent::plant::sim::builtin_environments()[1];
    let space = agent::figures::survey(&p, "corners", env, 0.0).expect("surveyed");
    let cells: Vec<serde_json::Value> = space
        .cells
        .iter()
        .map(|c| {
            serde_json::json!({
                "freq_khz": p.grid.freqs[c.cell.freq].0, "speed_mps": p.grid.speeds[c.cell.level].0,
                "j_per_m": c.j_per_m, "throughput": c.throughput, "samples": 1, "feasible": c.feasible,
                "frontier": false, "optimum": false,
            })
        })
        .collect();
    let surface = serde_json::json!({
        "robot": "r1", "app": "corners", "entropy_from": 6.5, "entropy_to": 7.0, "throughput_min": 1.0,
        "freqs_khz": p.grid.freqs.iter().map(|f| f.0).collect::<Vec<_>>(),
        "speeds_mps": p.grid.speeds.iter().map(|v| v.0).collect::<Vec<_>>(),
        "cells": cells, "optimum": null, "scenes": [{"from": 6.5, "to": 7.0, "probes": 1}],
    });
    let file = dir.path().join("surface.json");
    std::fs::write(&file, surface.to_string()).expect("written");
    let out_dir = dir.path().join("fitted");
    let out =
        agent_cmd().args(["calibrate", "--surface"]).arg(&file).arg("--out").arg(&out_dir).output().expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("residuals: J/m rms 0.00 %"), "{stdout}");
    let fitted =
        agent::plant::sim::Profile::load(out_dir.join("profile.toml").to_str().expect("utf-8")).expect("loads");
    assert!((fitted.motor.b - 6.0).abs() < 0.01, "the motor's b comes back: {}", fitted.motor.b);
    let envs =
        agent::plant::sim::load_environments(out_dir.join("environment.toml").to_str().expect("utf-8")).expect("loads");
    assert_eq!(envs.len(), 1);
    // A frequency table the base profile does not have: refused by name, nothing written.
    let mut other = surface.clone();
    other["freqs_khz"] = serde_json::json!([100, 200]);
    std::fs::write(&file, other.to_string()).expect("written");
    let refused = dir.path().join("refused");
    let out =
        agent_cmd().args(["calibrate", "--surface"]).arg(&file).arg("--out").arg(&refused).output().expect("runs");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("frequencies"), "{stderr}");
    assert!(!refused.exists(), "nothing written for a refused surface");
}

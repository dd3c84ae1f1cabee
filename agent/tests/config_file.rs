//! `fleet-agent run --config FILE` through the real binary: the packaged example is current and
//! taken, precedence flag > environment > file > default, and refusals name the key and line.

use std::path::Path;
use std::process::{Command, Output};

fn agent(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_fleet-agent"));
    cmd.current_dir(dir).arg("run").args(args);
    for var in ["FLEET_ROBOT_ID", "FLEET_TELEMETRY_PERIOD_MS", "FLEET_STATE_DIR", "FLEET_ZENOH_CONFIG", "RUST_LOG"] {
        cmd.env_remove(var);
    }
    cmd.envs(env.iter().copied()).output().expect("fleet-agent runs")
}

fn printed(out: &Output, key: &str) -> String {
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "--print-config failed: {}", String::from_utf8_lossy(&out.stderr));
    text.lines()
        .find_map(|l| l.strip_prefix(&format!("{key} = ")))
        .unwrap_or_else(|| panic!("no line for {key} in:\n{text}"))
        .to_owned()
}

#[test]
fn the_packaged_example_is_current_and_needs_only_the_robot_id() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../packaging/agent/agent.toml");
    testkit::assert_example_current(env!("CARGO_BIN_EXE_fleet-agent"), &example);
    let dir = tempfile::tempdir().expect("dir");
    let path = example.to_str().expect("utf-8");
    // As installed, before the robot's id is filled in: refused, and the message says what to set.
    let out = agent(dir.path(), &["--config", path], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("agent.toml sets no `robot-id`, and no flag or environment variable gives it"), "{err}");
    let out = agent(dir.path(), &["--config", path, "--print-config"], &[("FLEET_ROBOT_ID", "r7")]);
    assert_eq!(printed(&out, "robot-id"), "\"r7\"  # environment");
    assert_eq!(printed(&out, "plant"), "\"linux\"  # file");
}

#[test]
fn precedence_and_refusals() {
    let dir = tempfile::tempdir().expect("dir");
    std::fs::write(dir.path().join("agent.toml"), "robot-id = \"from-file\"\ntelemetry-period-ms = 500\n")
        .expect("file");
    // (flags, environment, key, what --print-config says of it)
    type Case<'a> = (&'a [&'a str], &'a [(&'a str, &'a str)], &'a str, &'a str);
    let cases: &[Case] = &[
        (&[], &[], "robot-id", "\"from-file\"  # file"),
        (&[], &[("FLEET_ROBOT_ID", "from-env")], "robot-id", "\"from-env\"  # environment"),
        (&["--robot-id", "from-flag"], &[("FLEET_ROBOT_ID", "from-env")], "robot-id", "\"from-flag\"  # flag"),
        (&[], &[], "telemetry-period-ms", "500  # file"),
        (&[], &[("FLEET_TELEMETRY_PERIOD_MS", "250")], "telemetry-period-ms", "250  # environment"),
        (&[], &[], "stale-ms", "1000  # default"),
    ];
    for (args, env, key, expected) in cases {
        let mut all = vec!["--config", "agent.toml", "--print-config"];
        all.extend_from_slice(args);
        assert_eq!(printed(&agent(dir.path(), &all, env), key), *expected, "args {args:?}, environment {env:?}");
    }
    std::fs::write(dir.path().join("agent.toml"), "robot-id = \"r1\"\n\nsped = [0.1]\n").expect("file");
    let out = agent(dir.path(), &["--config", "agent.toml"], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("agent.toml:3: unknown key `sped`: `fleet-agent run` has no flag --sped"), "{err}");
}

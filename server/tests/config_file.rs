//! `serve --config FILE` through the real binary: precedence flag > environment > file > default,
//! setting by setting; a refused file names its key and line and starts nothing; a server run
//! from a file alone serves, logging JSON when the file says so.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;
use testkit::{Killed, http_until};

/// Every environment variable `serve` reads, cleared so the runner's own cannot leak in.
const SERVE_ENV: &[&str] = &[
    "FLEET_DB",
    "FLEET_HTTP",
    "FLEET_TOKENS",
    "FLEET_PUBLIC_READ",
    "FLEET_RETAIN_RAW",
    "FLEET_RETAIN_EVENTS",
    "FLEET_ZENOH_CONNECT",
    "FLEET_ZENOH_LISTEN",
    "FLEET_ZENOH_CONFIG",
    "FLEET_LOG_FORMAT",
    "RUST_LOG",
];

fn serve(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_fleet-server"));
    cmd.current_dir(dir).arg("serve").args(args);
    for var in SERVE_ENV {
        cmd.env_remove(var);
    }
    cmd.envs(env.iter().copied());
    cmd
}

/// Runs `cmd` to its end, killing it (and failing) if it has not ended within 30 s: a file that
/// should have been refused would otherwise leave a server running.
fn run(mut cmd: Command) -> Output {
    let child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("fleet-server runs");
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || tx.send(child.wait_with_output()));
    match rx.recv_timeout(Duration::from_secs(30)) {
        Ok(out) => out.expect("fleet-server's output"),
        Err(_) => {
            let _ = Command::new("kill").arg(pid.to_string()).status();
            panic!("{cmd:?} did not end within 30 s");
        }
    }
}

/// The value and source `--print-config` gives `key`, e.g. ("30", "file").
fn printed(out: &Output, key: &str) -> (String, String) {
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "--print-config failed: {}", String::from_utf8_lossy(&out.stderr));
    let line = text
        .lines()
        .find(|l| l.starts_with(&format!("{key} = ")))
        .unwrap_or_else(|| panic!("no line for {key} in:\n{text}"));
    let (value, source) = line[key.len() + 3..].split_once("  # ").expect("value  # source");
    (value.trim_matches('"').to_owned(), source.to_owned())
}

#[test]
fn precedence_is_flag_then_environment_then_file_then_default() {
    let dir = tempfile::tempdir().expect("dir");
    std::fs::write(dir.path().join("server.toml"), "retain-raw = 30\nhttp = \"127.0.0.1:9001\"\n").expect("file");
    // (flag, environment, file?) -> (retain-raw, its source)
    type Case<'a> = (Option<&'a str>, Option<&'a str>, bool, &'a str, &'a str);
    let cases: &[Case] = &[
        (None, None, false, "14", "default"),
        (None, None, true, "30", "file"),
        (None, Some("20"), true, "20", "environment"),
        (Some("10"), Some("20"), true, "10", "flag"),
        (Some("10"), None, true, "10", "flag"),
        (None, Some("forever"), false, "forever", "environment"),
        // Set to nothing (`FLEET_RETAIN_RAW=` in a unit file): the file still counts.
        (None, Some(""), true, "30", "file"),
    ];
    for &(flag, env, file, value, source) in cases {
        let mut args = vec!["--print-config"];
        if file {
            args.extend(["--config", "server.toml"]);
        }
        if let Some(f) = flag {
            args.extend(["--retain-raw", f]);
        }
        let env: Vec<(&str, &str)> = env.map(|e| ("FLEET_RETAIN_RAW", e)).into_iter().collect();
        let out = run(serve(dir.path(), &args, &env));
        let case = format!("flag {flag:?}, environment {env:?}, file {file}");
        assert_eq!(printed(&out, "retain-raw"), (value.to_owned(), source.to_owned()), "{case}");
        // The file's other setting is the file's whatever overrides retain-raw.
        let http = if file { ("127.0.0.1:9001", "file") } else { ("127.0.0.1:8080", "default") };
        assert_eq!(printed(&out, "http"), (http.0.to_owned(), http.1.to_owned()), "{case}");
    }
}

#[test]
fn a_refused_file_names_its_key_and_line_and_starts_nothing() {
    let dir = tempfile::tempdir().expect("dir");
    let cases: &[(&str, &str)] = &[
        ("db = \"sqlite://made.db?mode=rwc\"\nretain-raws = 3\n", "server.toml:2: unknown key `retain-raws`"),
        ("db = \"sqlite://made.db?mode=rwc\"\nretain_raw = 3\n", "(did you mean `retain-raw`?)"),
        ("db = \"sqlite://made.db?mode=rwc\"\nhttp = \"not an address\"\n", "server.toml:2: key `http`: invalid value"),
        ("db = \"sqlite://made.db?mode=rwc\"\nretain-raw = 0\n", "server.toml:2: key `retain-raw`"),
        (
            "db = \"sqlite://made.db?mode=rwc\"\n[retention]\nretain-raw = 3\n",
            "server.toml:2: unknown key `retention`: `fleet-server serve` has no flag --retention (settings are top-level keys, not tables)",
        ),
        (
            "db = \"sqlite://made.db?mode=rwc\"\npublic-read = 1\n",
            "server.toml:2: key `public-read`: expected true or false",
        ),
        ("db = \"sqlite://made.db?mode=rwc\"\nhttp = \n", "not TOML"),
        (
            "db = \"sqlite://made.db?mode=rwc\"\nlog-filter = \"info,[[[bad\"\n",
            "server.toml:2: key `log-filter`: invalid value",
        ),
        (
            "db = \"sqlite://made.db?mode=rwc\"\nmax-db-bytes = 1.5e9\n",
            "server.toml:2: key `max-db-bytes`: expected an integer, found a float",
        ),
        ("db = \"sqlite://made.db?mode=rwc\"\nconnect = []\n", "server.toml:2: key `connect`: an empty list"),
    ];
    for (text, expected) in cases {
        std::fs::write(dir.path().join("server.toml"), text).expect("file");
        let out = run(serve(dir.path(), &["--config", "server.toml"], &[]));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "file {text:?}: {err}");
        assert!(err.contains(expected), "file {text:?}: expected {expected:?} in: {err}");
        assert!(!dir.path().join("made.db").exists(), "file {text:?}: a refused file created the database");
    }
    let out = run(serve(dir.path(), &["--config", "missing.toml"], &[]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot read the configuration file missing.toml"), "{err}");
}

#[test]
fn serve_runs_from_a_file_alone_and_logs_json_when_it_says_so() {
    let dir = tempfile::tempdir().expect("dir");
    let (http, zenoh) = (testkit::port(), testkit::port());
    let file = format!(
        "# everything serve needs, from the file\n\
         db = \"sqlite://{db}?mode=rwc\"\n\
         http = \"127.0.0.1:{http}\"\n\
         listen = [\"tcp/127.0.0.1:{zenoh}\"]\n\
         tokens = \"{tokens}\"\n\
         public-read = true\n\
         log-format = \"json\"\n\
         log-filter = \"info\"\n",
        db = dir.path().join("fleet.db").display(),
        tokens = dir.path().join("tokens.jsonl").display(),
    );
    std::fs::write(dir.path().join("server.toml"), file).expect("file");
    let mut cmd = serve(dir.path(), &["--config", "server.toml"], &[]);
    let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("serve starts");
    let stderr = child.stderr.take().expect("stderr");
    let child = Killed(child);
    let lines = std::thread::spawn(move || BufReader::new(stderr).lines().map_while(Result::ok).collect::<Vec<_>>());
    http_until(http, Duration::from_secs(60), "/readyz", "serve from its file ready", |status, _| status == 200);
    drop(child);
    let lines = lines.join().expect("stderr reader");
    assert!(!lines.is_empty(), "serve logged nothing");
    for line in &lines {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("a log line is not JSON ({e}): {line}"));
        for field in ["timestamp", "level", "target", "message"] {
            assert!(v.get(field).is_some_and(|f| f.is_string()), "no {field} in {line}");
        }
    }
    assert!(
        lines.iter().any(|l| l.contains("\"level\":\"INFO\"") && l.contains("\"target\":\"server")),
        "no info line of the server's own in: {lines:#?}"
    );
}

#[test]
fn the_packaged_example_is_what_serve_writes() {
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../packaging/server/server.toml");
    testkit::assert_example_current(env!("CARGO_BIN_EXE_fleet-server"), &example);
    // And it is a file serve takes.
    let dir = tempfile::tempdir().expect("dir");
    let out = run(serve(dir.path(), &["--config", example.to_str().expect("utf-8"), "--print-config"], &[]));
    assert_eq!(printed(&out, "tokens"), ("/var/lib/fleet-energy/tokens.jsonl".to_owned(), "file".to_owned()));
}

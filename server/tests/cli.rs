//! The `fleet-server` command line: tokens are printed once and stored hashed; bad input is named.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use testkit::{Killed, http_until};

const T: Duration = Duration::from_secs(60);

fn server_cmd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fleet-server"))
}

#[test]
fn token_add_prints_a_token_once_and_stores_only_its_hash() {
    let dir = tempfile::tempdir().expect("dir");
    let file = dir.path().join("tokens.jsonl");
    let out = server_cmd()
        .args(["token", "add", "alice", "--role", "operator", "--tokens"])
        .arg(&file)
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let token = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    assert!(token.starts_with("fe_") && token.len() > 40, "{token}");
    let stored = std::fs::read_to_string(&file).expect("file");
    assert!(!stored.contains(&token), "the token itself is not stored");
    let tokens = server::auth::Tokens::load(&file).expect("loads");
    assert_eq!(tokens.verify(&token).map(|p| p.name), Some("alice".to_owned()));
    // (arguments, error text)
    let table: [(&[&str], &str); 3] = [
        (&["token", "add", "alice", "--role", "viewer"], "exists already"),
        (&["token", "add", "bob", "--role", "admin"], "role must be viewer or operator"),
        (&["token", "add", "b o b", "--role", "viewer"], "token name must be"),
    ];
    for (args, text) in table {
        let out = server_cmd().args(args).arg("--tokens").arg(&file).output().expect("runs");
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(text), "{args:?}: {stderr}");
    }
}

#[test]
fn pki_init_and_robot_enroll_make_private_files_and_name_bad_input() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().expect("dir");
    let pki = dir.path().join("pki");
    let out = server_cmd().args(["pki", "init", "--dir"]).arg(&pki).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("serve with: fleet-server serve --zenoh-config"));
    let robot = dir.path().join("r1.json5");
    let out = server_cmd()
        .args(["robot", "enroll", "r1", "--dir"])
        .arg(&pki)
        .arg("--out")
        .arg(&robot)
        .output()
        .expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::metadata(&robot).expect("file").permissions().mode() & 0o777, 0o600);
    let acl = std::fs::read_to_string(pki.join("server.json5")).expect("server config");
    assert!(acl.contains("fleet/r1/**"), "the enrolled robot is in the server's access control: {acl}");
    // (arguments, error text)
    let table: [(Vec<&str>, &str); 5] = [
        (vec!["pki", "init", "--dir"], "a fleet CA is never overwritten"),
        (vec!["robot", "enroll", "fleet-server", "--out", "/dev/null", "--dir"], "one of the server's names"),
        (vec!["robot", "enroll", "localhost", "--out", "/dev/null", "--dir"], "one of the server's names"),
        (vec!["robot", "enroll", "R 1", "--out", "/dev/null", "--dir"], "robot id must match"),
        (
            vec!["robot", "enroll", "r2", "--connect", "tcp/10.0.0.1:7447", "--out", "/dev/null", "--dir"],
            "endpoint must be tls/",
        ),
    ];
    for (args, text) in table {
        let out = server_cmd().args(&args).arg(&pki).output().expect("runs");
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(text), "{args:?}: {stderr}");
    }
    // Revoked: out of the access control, and never enrolled again.
    let out = server_cmd().args(["robot", "revoke", "r1", "--dir"]).arg(&pki).output().expect("runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let acl = std::fs::read_to_string(pki.join("server.json5")).expect("server config");
    assert!(!acl.contains("fleet/r1/**"), "a revoked robot is out of the access control: {acl}");
    let table: [(Vec<&str>, &str); 3] = [
        (vec!["robot", "revoke", "r1", "--dir"], "r1 is not enrolled"),
        (vec!["robot", "revoke", "r9", "--dir"], "r9 is not enrolled"),
        (vec!["robot", "enroll", "r1", "--out", "/dev/null", "--dir"], "r1 was revoked"),
    ];
    for (args, text) in table {
        let out = server_cmd().args(&args).arg(&pki).output().expect("runs");
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(text), "{args:?}: {stderr}");
    }
}

#[test]
fn pki_router_and_robot_enroll_at_a_site_make_private_files_and_name_bad_input() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().expect("dir");
    let pki = dir.path().join("pki");
    let run = |args: &[&str]| server_cmd().args(args).arg("--dir").arg(&pki).output().expect("runs");
    // Where a refused command would have written: it must not exist after.
    let nowhere = dir.path().join("nowhere.json5").display().to_string();
    assert!(run(&["pki", "init"]).status.success());
    let router = dir.path().join("north.json5");
    let router_arg = router.display().to_string();
    let out = run(&["pki", "router", "north", "--listen", "quic/127.0.0.1:7449", "--out", &router_arg]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("fleet-server router --site north --zenoh-config"));
    assert_eq!(std::fs::metadata(&router).expect("file").permissions().mode() & 0o777, 0o600);
    let robot = dir.path().join("r1.json5").display().to_string();
    let out = run(&["robot", "enroll", "r1", "--site", "north", "--out", &robot]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let robot_file = std::fs::read_to_string(&robot).expect("robot file");
    assert!(robot_file.contains("quic/127.0.0.1:7449") && robot_file.contains("router.north"), "{robot_file}");
    let router_file = std::fs::read_to_string(&router).expect("router file");
    assert!(router_file.contains("fleet/r1/**"), "the site's robot is in its router's access control");
    // (arguments, error text)
    let table: [(Vec<&str>, &str); 4] = [
        (
            vec!["pki", "router", "North 1", "--listen", "quic/127.0.0.1:7449", "--out", &nowhere],
            "site name must match",
        ),
        (vec!["pki", "router", "south", "--listen", "tcp/127.0.0.1:7449", "--out", &nowhere], "endpoint must be tls/"),
        (vec!["robot", "enroll", "r2", "--site", "east", "--out", &nowhere], "no site \"east\""),
        (vec!["robot", "enroll", "r2", "--site", "south", "--out", &nowhere], "no site \"south\""),
    ];
    for (args, text) in table {
        let out = run(&args);
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(text), "{args:?}: {stderr}");
        assert!(!Path::new(&nowhere).exists(), "{args:?} wrote its file");
    }
    // A router refuses a file that is not its site's, by name, before it listens.
    let out = server_cmd().args(["router", "--site", "south", "--zenoh-config", &router_arg]).output().expect("runs");
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("not site \"south\"'s"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn serve_refuses_a_plain_listener_off_loopback_unless_insecure() {
    let dir = tempfile::tempdir().expect("dir");
    let db = format!("sqlite://{}?mode=rwc", dir.path().join("fleet.db").display());
    let (http, zenoh) = (testkit::port(), testkit::port());
    let serve = |extra: &[&str]| {
        let mut c = server_cmd();
        c.args(["serve", "--public-read", "--db", &db, "--http", &format!("127.0.0.1:{http}")])
            .args(["--listen", &format!("tcp/0.0.0.0:{zenoh}")])
            .args(extra)
            .env("FLEET_TOKENS", "/nonexistent/fleet-tokens.jsonl")
            .env("RUST_LOG", "warn");
        c
    };
    let out = serve(&[]).output().expect("runs");
    assert!(!out.status.success(), "served a plain listener on every interface");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&format!("refusing to listen without mutual TLS on tcp/0.0.0.0:{zenoh}")), "{stderr}");
    assert!(stderr.contains("--insecure"), "{stderr}");
    assert!(!dir.path().join("fleet.db").exists(), "a refused start created the database");
    let child = serve(&["--insecure"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("serve starts");
    let _serve = Killed(child);
    let ready = http_until(http, T, "/readyz", "readiness", |s, _| s == 200);
    assert!(ready.contains("warning: --insecure") && ready.contains(&format!("tcp/0.0.0.0:{zenoh}")), "{ready}");
}

#[test]
fn serve_refuses_tls_without_client_certificates_off_loopback() {
    let dir = tempfile::tempdir().expect("dir");
    let db = format!("sqlite://{}?mode=rwc", dir.path().join("fleet.db").display());
    let (http, zenoh) = (testkit::port(), testkit::port());
    let pki = dir.path().join("pki");
    let init = server_cmd()
        .args(["pki", "init", "--dir"])
        .arg(&pki)
        .args(["--listen", &format!("quic/0.0.0.0:{zenoh}")])
        .output()
        .expect("runs");
    assert!(init.status.success(), "{}", String::from_utf8_lossy(&init.stderr));
    // The fleet's file without what makes it mutual: TLS that asks no client certificate, no access control.
    let mut config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pki.join("server.json5")).expect("read")).expect("json");
    config["transport"]["link"]["tls"].as_object_mut().expect("tls").remove("enable_mtls");
    config.as_object_mut().expect("object").remove("access_control");
    let one_way = dir.path().join("one-way.json5");
    std::fs::write(&one_way, config.to_string()).expect("write");
    let serve = |extra: &[&str]| {
        server_cmd()
            .args(["serve", "--public-read", "--db", &db, "--http", &format!("127.0.0.1:{http}"), "--zenoh-config"])
            .arg(&one_way)
            .args(extra)
            .env("FLEET_TOKENS", "/nonexistent/fleet-tokens.jsonl")
            .env("RUST_LOG", "warn")
            .output()
            .expect("runs")
    };
    for extra in [vec![], vec!["--listen".to_owned(), format!("quic/0.0.0.0:{zenoh}")]] {
        let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
        let out = serve(&extra);
        assert!(!out.status.success(), "served one-way TLS on every interface ({extra:?})");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let named = format!("refusing to listen without mutual TLS on quic/0.0.0.0:{zenoh}");
        assert!(stderr.contains(&named), "{extra:?}: {stderr}");
        assert!(!dir.path().join("fleet.db").exists(), "a refused start created the database");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_reload_into_one_way_tls_off_loopback_is_refused_and_the_session_stays() {
    let dir = tempfile::tempdir().expect("dir");
    let pki = server::pki::PkiDir::new(dir.path().join("pki"));
    pki.init(&["127.0.0.1".into()], &format!("quic/127.0.0.1:{}", testkit::port())).expect("pki");
    let opts = session::ZenohOptions { config_file: Some(pki.server_config()), ..Default::default() };
    let mut bus = tokio::time::timeout(T, server::bus::Bus::open(&opts)).await.expect("in time").expect("bus opens");
    let before = bus.locators().await;
    let mut config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pki.server_config()).expect("read")).expect("json");
    config["listen"]["endpoints"] = serde_json::json!([format!("quic/0.0.0.0:{}", testkit::port())]);
    config["transport"]["link"]["tls"].as_object_mut().expect("tls").remove("enable_mtls");
    config.as_object_mut().expect("object").remove("access_control");
    std::fs::write(pki.server_config(), config.to_string()).expect("rewrite");
    let refused = tokio::time::timeout(T, bus.reload(true, false)).await.expect("in time");
    let error = refused.expect_err("a one-way TLS listener on every interface was reloaded").to_string();
    assert!(error.contains("without mutual TLS on quic/0.0.0.0:"), "{error}");
    assert_eq!(bus.locators().await, before, "the session in force stays");
    bus.close().await;
}

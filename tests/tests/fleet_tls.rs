//! The fleet over mutual TLS with the fleet's own PKI: `pki init` makes the CA and the server's
//! configuration, `robot enroll` a robot's; an enrolled robot's telemetry is stored, and a peer
//! without a certificate, with one from another CA, or on plain TCP cannot join; an enrolled
//! robot's identity can neither publish as another robot nor query another robot's configuration
//! (Zenoh's access control, made from the enrolled robots, refuses it where it enters), and a robot
//! reached directly admits only the server's identity (of the server's own CA, which no robot's
//! certificate is); robots enrolled or revoked while the server
//! runs are admitted or shut out without a restart; every change a robot applies is audited.

use agent::bus::ZenohOptions;
use fleet_tests::fleet::{
    db_url, eventually, fast, forged_telemetry, identity_of, port, robot, seqs, server_zenoh, tls_client as client,
    within,
};
use server::pki::PkiDir;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_enrolled_robot_joins_over_quic_and_strangers_cannot() {
    enrolled_robot_joins_and_strangers_cannot("quic").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_enrolled_robot_joins_over_tls_and_strangers_cannot() {
    enrolled_robot_joins_and_strangers_cannot("tls").await;
}

async fn enrolled_robot_joins_and_strangers_cannot(protocol: &str) {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, endpoint) = pki_on(dir.path(), protocol);
    let port = endpoint.rsplit(':').next().expect("port").to_owned();
    let enrolled = dir.path().join("r-tls.json5");
    pki.enroll("r-tls", &pki.server_endpoint().expect("endpoint"), &enrolled).expect("enroll");
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    let r = robot(fast("r-tls"), joins(&enrolled)).await;
    stored(&srv.db, "r-tls", 3).await;

    // The same client with a robot's certificate of this fleet joins: what fails below is the identity.
    let robot_identity = identity_of(&enrolled, dir.path());
    let member = within(
        T,
        "a client with this fleet's certificate",
        zenoh::open(client(&endpoint, &pki.server_ca_cert(), Some((&robot_identity.0, &robot_identity.1))))
            .into_future(),
    )
    .await
    .expect("a client with this fleet's certificate joins");
    member.close().await.expect("close");

    // A stranger trusting the CA but presenting no certificate: the handshake is refused.
    let no_cert = within(
        T,
        "a client without a certificate",
        zenoh::open(client(&endpoint, &pki.server_ca_cert(), None)).into_future(),
    )
    .await;
    assert!(no_cert.is_err(), "a client without a certificate joined");

    // The server's own certificate is not a robot's: the server's CA issued it, and the server
    // admits only what the robots' CA issued.
    let server_identity = (pki.server_cert(), dir.path().join("pki").join("server.key"));
    let as_server = within(
        T,
        "a client with the server's certificate",
        zenoh::open(client(&endpoint, &pki.server_ca_cert(), Some((&server_identity.0, &server_identity.1))))
            .into_future(),
    )
    .await;
    assert!(as_server.is_err(), "a client holding the server's key joined the server");

    // A certificate from another fleet's CA.
    let other = PkiDir::new(dir.path().join("other"));
    other.init(&["127.0.0.1".into()], &endpoint).expect("other pki");
    let other_identity = (other.server_cert(), dir.path().join("other").join("server.key"));
    let foreign = within(
        T,
        "a client with another CA's certificate",
        zenoh::open(client(&endpoint, &pki.server_ca_cert(), Some((&other_identity.0, &other_identity.1))))
            .into_future(),
    )
    .await;
    assert!(foreign.is_err(), "a client with another CA's certificate joined");

    // This fleet's CA, but a certificate that expired an hour ago: the robot's own session with
    // it never reaches the server (as a client, opening fails).
    let as_client = |file: std::path::PathBuf| ZenohOptions {
        config_file: Some(file),
        mode: Some(session::ZenohMode::Client),
        ..ZenohOptions::default()
    };
    let valid = within(T, "a client with a valid enrolled file", as_client(enrolled).open()).await;
    valid.expect("the same kind of file with a valid certificate joins as a client").close().await.expect("close");
    let expired = dir.path().join("r-expired.json5");
    let now = std::time::SystemTime::now();
    let hour = Duration::from_secs(3600);
    pki.enroll_valid("r-expired", &endpoint, &expired, now - 2 * hour, now - hour).expect("enroll expired");
    let expired_open = within(T, "a client with an expired certificate", as_client(expired).open()).await;
    assert!(expired_open.is_err(), "a client with an expired certificate joined");

    // Plain TCP on the port (for QUIC, a UDP port: nothing listens for TCP there at all).
    let mut tcp = zenoh::Config::default();
    tcp.insert_json5("mode", "\"client\"").expect("mode");
    tcp.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]")).expect("endpoint");
    let plain = within(T, "a plain TCP client", zenoh::open(tcp).into_future()).await;
    assert!(plain.is_err(), "a plain TCP client joined the {protocol} listener");

    // The enrolled robot kept flowing throughout.
    let before = seqs(&srv.db, "r-tls").await.len();
    eventually(T, "the robot still stored after the strangers", || async {
        let n = seqs(&srv.db, "r-tls").await.len();
        if n > before { Ok(()) } else { Err(n) }
    })
    .await;
    r.stop().await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_identity_reaches_only_its_own_keys() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, endpoint) = pki_in(dir.path());
    let (one, two) = (dir.path().join("r-one.json5"), dir.path().join("r-two.json5"));
    pki.enroll("r-one", &endpoint, &one).expect("enroll one");
    pki.enroll("r-two", &endpoint, &two).expect("enroll two");
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    let r2 = robot(fast("r-two"), joins(two)).await;
    stored(&srv.db, "r-two", 2).await;

    // A session holding r-one's identity (its enrolled file), as a compromised robot would.
    let mallory = within(T, "r-one's session", joins(one).open()).await.expect("r-one's identity joins");
    // Its own key works: the session is connected and admitted.
    mallory.put(agent::wire::key("r-one", "telemetry"), forged_telemetry("r-one", 0)).await.expect("put");
    stored(&srv.db, "r-one", 1).await;
    // As r-two: refused by Zenoh where it enters; then one more own sample, to know the forged
    // ones had their chance to arrive first.
    for seq in 0..20 {
        mallory.put(agent::wire::key("r-two", "telemetry"), forged_telemetry("r-two", seq)).await.expect("put");
    }
    mallory.put(agent::wire::key("r-one", "telemetry"), forged_telemetry("r-one", 1)).await.expect("put");
    stored(&srv.db, "r-one", 2).await;
    let forged = seqs(&srv.db, "r-two").await.into_iter().filter(|(boot, _)| boot == "forged").count();
    assert_eq!(forged, 0, "samples forged as r-two were stored");

    // r-one's identity asks r-two to change its configuration: nothing answers, nothing changes.
    let answered = answers(
        &mallory,
        agent::wire::key("r-two", "config"),
        r#"{"schema":1,"actor":"mallory","controller":"paper"}"#,
    )
    .await;
    assert_eq!(answered, 0, "r-two answered a configuration query from r-one's identity");
    // The server's own change goes through: the refusal above is the identity, not the path.
    let proposal: agent::wire::ConfigProposal =
        serde_json::from_str(r#"{"schema":1,"controller":"paper"}"#).expect("proposal");
    info_known(&srv.db, "r-two").await;
    let outcome = srv.fleet.change_config("r-two", "operator", &proposal, None).await.expect("change");
    match outcome {
        server::service::config::ChangeOutcome::Applied { config, .. } => {
            assert_eq!(config.controller, proto::params::ControllerKind::Paper)
        }
        other => panic!("the server's change did not apply: {other:?}"),
    }
    // The robot publishes every change it applies, in order: the operator's is there, and no
    // change by mallory came before it.
    let events = eventually(T, "the operator's change published by r-two", || async {
        let events = srv.db.event_kinds_of("r-two").await.expect("events");
        if events.iter().any(|(k, d)| k == "config_applied" && d.contains("operator")) {
            Ok(events)
        } else {
            Err(events)
        }
    })
    .await;
    assert!(!events.iter().any(|(_, d)| d.contains("mallory")), "r-one's identity changed r-two: {events:?}");
    mallory.close().await.expect("close");
    r2.stop().await;
    srv.stop().await;
}

/// Waits until the server has reopened its Zenoh session `n` times in all.
async fn reloads(srv: &server::serve::Running, n: u64) -> Duration {
    let started = std::time::Instant::now();
    eventually(T, &format!("zenoh reload {n}"), || async {
        let bus = srv.stats().bus();
        if bus.reloads >= n { Ok(()) } else { Err(bus) }
    })
    .await;
    started.elapsed()
}

/// Waits until `robot` has at least `n` rows.
async fn stored(db: &server::db::Db, robot: &str, n: usize) {
    eventually(T, &format!("{n} rows of {robot} stored"), || async {
        let have = seqs(db, robot).await.len();
        if have >= n { Ok(()) } else { Err(have) }
    })
    .await;
}

/// Waits until the server has stored `robot`'s info (its grid and configuration).
async fn info_known(db: &server::db::Db, robot: &str) {
    eventually(T, &format!("the info of {robot} stored"), || async {
        match db.robot(robot).await {
            Ok(Some(r)) if r.info_json.is_some() => Ok(()),
            other => Err(format!("{other:?}")),
        }
    })
    .await;
}

/// Asks `key` with `payload` and counts the answers (not the errors) until the query ends.
async fn answers(session: &zenoh::Session, key: String, payload: &str) -> usize {
    let replies = session.get(key).payload(payload).timeout(Duration::from_secs(3)).await.expect("get");
    within(T, "the query ends", async {
        let mut n = 0;
        while let Ok(reply) = replies.recv_async().await {
            n += usize::from(reply.result().is_ok());
        }
        n
    })
    .await
}

/// A fleet PKI in `dir/pki` whose server listens with mutual TLS over QUIC (the default) on a
/// free loopback port.
fn pki_in(dir: &std::path::Path) -> (PkiDir, String) {
    pki_on(dir, "quic")
}

/// [`pki_in`] on `protocol` (`quic`, `tls`).
fn pki_on(dir: &std::path::Path, protocol: &str) -> (PkiDir, String) {
    let endpoint = format!("{protocol}/127.0.0.1:{}", port());
    let pki = PkiDir::new(dir.join("pki"));
    pki.init(&["localhost".into(), "127.0.0.1".into()], &endpoint).expect("pki init");
    (pki, endpoint)
}

/// Options that join with a Zenoh file (an enrolled robot's, the server's).
fn joins(file: impl Into<std::path::PathBuf>) -> ZenohOptions {
    ZenohOptions { config_file: Some(file.into()), ..ZenohOptions::default() }
}

/// Waits until `robot` has at least `n` rows and they are its seqs from 0 on, each once.
async fn contiguous(db: &server::db::Db, robot: &str, n: usize) {
    eventually(T, &format!("{n} rows of {robot}, every seq from 0 once"), || async {
        let s = seqs(db, robot).await;
        if s.len() >= n && s.iter().map(|(_, q)| *q).eq(0..s.len() as i64) { Ok(()) } else { Err(s) }
    })
    .await;
}

/// Waits for five more of `robot`'s rows than it has now.
async fn five_more(db: &server::db::Db, robot: &str) {
    let from = seqs(db, robot).await.len();
    eventually(T, &format!("five more rows of {robot}"), || async {
        let n = seqs(db, robot).await.len();
        if n >= from + 5 { Ok(()) } else { Err(n) }
    })
    .await;
}

/// The audit rows of `robot` with `outcome`, over HTTP.
async fn audit(srv: &server::serve::Running, robot: &str, outcome: &str) -> Vec<serde_json::Value> {
    let path = format!("/api/v1/audit?robot={robot}");
    let r = fleet_tests::http::request(srv.http_addr, "GET", &path, None, None).await;
    r.json()["items"].as_array().into_iter().flatten().filter(|a| a["outcome"] == outcome).cloned().collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn enrolment_revocation_changes_and_restarts_over_quic_without_restarting_the_fleet() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, endpoint) = pki_in(dir.path());
    let file = |r: &str| dir.path().join(format!("{r}.json5"));
    pki.enroll("r-early", &endpoint, &file("r-early")).expect("enroll early");
    let url = db_url(dir.path());
    let server_opts = joins(pki.server_config());
    let srv = server_zenoh(&url, server_opts.clone()).await;
    let early = robot(fast("r-early"), joins(file("r-early"))).await;
    stored(&srv.db, "r-early", 2).await;

    // Enrolled while the server runs: admitted without a restart, and what it published before
    // it was admitted comes back from its cache.
    let enrolled_at = std::time::Instant::now();
    pki.enroll("r-late", &endpoint, &file("r-late")).expect("enroll late");
    let late = robot(fast("r-late"), joins(file("r-late"))).await;
    let reload = reloads(&srv, 1).await;
    stored(&srv.db, "r-late", 3).await;
    println!(
        "enrolment: session reopened {} ms after the file changed, first rows {} ms after enrolling",
        reload.as_millis(),
        enrolled_at.elapsed().as_millis()
    );
    // Live samples may be stored before the cache's replay of the earlier ones: wait for it.
    contiguous(&srv.db, "r-late", 3).await;
    // Rows may also come before the robot's answer to the server's info query (its grid), and a
    // change needs the grid.
    info_known(&srv.db, "r-late").await;

    // Changes over TLS: the server's own (audited as asked and as applied on the robot) and a
    // survey command. A second process holding the server's key is not the server: the server
    // admits only certificates of the robots' CA, so it cannot even join.
    let proposal: agent::wire::ConfigProposal =
        serde_json::from_str(r#"{"schema":1,"settle_ms":700}"#).expect("proposal");
    let outcome = srv.fleet.change_config("r-late", "operator", &proposal, None).await.expect("change");
    assert!(matches!(outcome, server::service::config::ChangeOutcome::Applied { .. }), "{outcome:?}");
    srv.fleet.survey("r-late", "operator").await.expect("survey accepted");
    let script = within(
        T,
        "a session with the server's identity",
        zenoh::open(client(
            &endpoint,
            &pki.server_ca_cert(),
            Some((&pki.server_cert(), &dir.path().join("pki").join("server.key"))),
        ))
        .into_future(),
    )
    .await;
    assert!(script.is_err(), "a second holder of the server's key joined the server");
    let applied = eventually(T, "both changes applied on r-late in the audit", || async {
        let rows = audit(&srv, "r-late", "applied").await;
        if rows.len() >= 2 { Ok(rows) } else { Err(rows) }
    })
    .await;
    let detail: Vec<(&str, &str)> =
        applied.iter().filter_map(|a| Some((a["claimed_actor"].as_str()?, a["detail"].as_str()?))).collect();
    // The robot the bus authenticated acted; who asked is its claim.
    assert!(applied.iter().all(|a| a["actor"] == "r-late" && a["source"] == "robot"), "{applied:?}");
    assert!(detail.iter().all(|(claimed, _)| *claimed == "operator"), "{applied:?}");
    assert!(detail.iter().any(|(_, d)| d.starts_with("config_applied")), "{applied:?}");
    assert!(detail.iter().any(|(_, d)| d.starts_with("survey_started")), "{applied:?}");
    assert_eq!(applied.len(), 2, "one row per change, from the robot's own account: {applied:?}");
    eventually(T, "r-late's probes stored", || async {
        let n = srv.db.probe_count_of("r-late").await.expect("probes");
        if n > 0 { Ok(()) } else { Err(n) }
    })
    .await;

    // Revoked while the server runs: nothing of r-early is stored once the session reopened,
    // while r-late flows on.
    let revoked_at = std::time::Instant::now();
    pki.revoke("r-early").expect("revoke");
    let reload = reloads(&srv, 2).await;
    // The queue is written in order: once rows of r-late that arrived after the reload are
    // stored, so is everything of r-early that arrived before it.
    five_more(&srv.db, "r-late").await;
    let early_rows = seqs(&srv.db, "r-early").await.len();
    five_more(&srv.db, "r-late").await;
    five_more(&srv.db, "r-late").await;
    assert_eq!(seqs(&srv.db, "r-early").await.len(), early_rows, "a revoked robot's samples were stored");
    println!(
        "revocation: session reopened {} ms after the file changed ({} ms after revoking)",
        reload.as_millis(),
        revoked_at.elapsed().as_millis()
    );
    early.stop().await;

    // A server restart over TLS loses and duplicates nothing of r-late.
    srv.stop().await;
    let srv = server_zenoh(&url, server_opts).await;
    let before = seqs(&srv.db, "r-late").await.len();
    contiguous(&srv.db, "r-late", before + 5).await;
    late.stop().await;
    srv.stop().await;
}

/// The Python interpreter that has `eclipse-zenoh` (`FLEET_PYTHON`, set by `.ci/run` to its
/// virtual environment's), or `None` when there is none and `FLEET_REQUIRE_PYTHON` is not `1`.
fn python_with_zenoh() -> Option<String> {
    let python = std::env::var("FLEET_PYTHON").unwrap_or_else(|_| "python3".into());
    let has_zenoh = std::process::Command::new(&python)
        .args(["-c", "import zenoh"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !has_zenoh {
        assert!(
            std::env::var("FLEET_REQUIRE_PYTHON").as_deref() != Ok("1"),
            "FLEET_REQUIRE_PYTHON=1 but {python} cannot import zenoh (pip install eclipse-zenoh)"
        );
        eprintln!("skipped: {python} cannot import zenoh");
        return None;
    }
    Some(python)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_python_client_with_an_enrolled_file_reaches_only_its_own_keys() {
    let Some(python) = python_with_zenoh() else { return };
    let dir = tempfile::tempdir().expect("dir");
    let (pki, endpoint) = pki_in(dir.path());
    let (mine, other) = (dir.path().join("py-robot.json5"), dir.path().join("r-other.json5"));
    pki.enroll("py-robot", &endpoint, &mine).expect("enroll");
    pki.enroll("r-other", &endpoint, &other).expect("enroll other");
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    let r = robot(fast("r-other"), joins(other)).await;
    stored(&srv.db, "r-other", 2).await;
    let script = fleet_tests::repo_root().join("tests/python/fleet_client.py");
    let mut run = tokio::process::Command::new(&python);
    run.arg(&script).arg(&mine).args(["py-robot", "r-other"]).kill_on_drop(true);
    let out = within(T, "the Python client", run.output()).await.expect("python runs");
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the Python client failed:\n{stdout}\n{stderr}");
    let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(seen["config_answers"], 0, "r-other answered a query from py-robot's identity: {seen}");
    stored(&srv.db, "py-robot", 6).await;
    // The forged samples were put before the client's last own one, so they had their chance.
    let forged = seqs(&srv.db, "r-other").await.into_iter().filter(|(boot, _)| boot == "python").count();
    assert_eq!(forged, 0, "samples the Python client forged as r-other were stored");
    r.stop().await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_reached_directly_admits_only_the_servers_identity() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, endpoint) = pki_in(dir.path());
    let (direct, one) = (dir.path().join("r-direct.json5"), dir.path().join("r-one.json5"));
    pki.enroll("r-direct", &endpoint, &direct).expect("enroll");
    pki.enroll("r-one", &endpoint, &one).expect("enroll one");
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    // The robot also listens (its enrolled file carries a listening identity too), so a peer can
    // reach it without going through the server: its own access control is all that guards it.
    let robot_ep = format!("quic/127.0.0.1:{}", port());
    let r = robot(fast("r-direct"), ZenohOptions { listen: vec![robot_ep.clone()], ..joins(&direct) }).await;
    stored(&srv.db, "r-direct", 2).await;
    // The robot's certificate names the robot, not 127.0.0.1.
    let unverified = |mut c: zenoh::Config| {
        c.insert_json5("transport/link/tls/verify_name_on_connect", "false").expect("verify");
        c
    };
    let as_one =
        ZenohOptions { connect: vec![robot_ep.clone()], mode: Some(session::ZenohMode::Client), ..joins(&one) };
    // Another robot's identity does not complete the handshake: the robot admits only what the
    // server's CA issued (and its access control only the server's name beyond that).
    let mallory = within(
        T,
        "r-one's identity at the robot",
        zenoh::open(unverified(as_one.to_config().expect("config"))).into_future(),
    )
    .await;
    assert!(mallory.is_err(), "r-one's identity joined r-direct directly");
    let server_identity = (pki.server_cert(), dir.path().join("pki").join("server.key"));
    let ops = within(
        T,
        "the server's identity at the robot",
        zenoh::open(unverified(client(&robot_ep, &pki.ca_cert(), Some((&server_identity.0, &server_identity.1)))))
            .into_future(),
    )
    .await
    .expect("the server's identity joins the robot");
    let applied =
        answers(&ops, agent::wire::key("r-direct", "config"), r#"{"schema":1,"actor":"ops-direct","settle_ms":650}"#)
            .await;
    assert_eq!(applied, 1, "the robot did not answer the server's identity");
    ops.close().await.expect("close");
    // That change did not come through the server, and the audit holds it; mallory's did not happen.
    let rows = eventually(T, "the direct change in the audit", || async {
        let rows = audit(&srv, "r-direct", "applied").await;
        if rows.iter().any(|a| a["claimed_actor"] == "ops-direct") { Ok(rows) } else { Err(rows) }
    })
    .await;
    assert!(rows.iter().all(|a| a["actor"] == "r-direct" && a["claimed_actor"] != "mallory"), "{rows:?}");
    let events = srv.db.event_kinds_of("r-direct").await.expect("events");
    assert!(!events.iter().any(|(_, d)| d.contains("mallory")), "{events:?}");
    r.stop().await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robots_certificate_presented_as_the_server_is_refused_by_a_robot() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, endpoint) = pki_in(dir.path());
    let (victim, other) = (dir.path().join("r-victim.json5"), dir.path().join("r-other.json5"));
    pki.enroll("r-victim", &endpoint, &victim).expect("enroll");
    pki.enroll("r-other", &endpoint, &other).expect("enroll other");
    // No robot can be enrolled under the server's names in the first place.
    let reserved = pki.enroll(server::pki::SERVER_NAME, &endpoint, &dir.path().join("x.json5"));
    assert!(matches!(reserved, Err(server::pki::PkiError::Reserved(_))), "{reserved:?}");
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    // The robot's own file, with the server's name left unchecked: what refuses an impostor below
    // is the CA that issued its certificate, not the name in it.
    let as_client_of = |ep: &str| {
        let opts = ZenohOptions {
            config_file: Some(victim.clone()),
            connect: vec![ep.to_owned()],
            mode: Some(session::ZenohMode::Client),
            ..ZenohOptions::default()
        };
        let mut config = opts.to_config().expect("config");
        config.insert_json5("transport/link/tls/verify_name_on_connect", "false").expect("verify");
        zenoh::open(config).into_future()
    };
    let real = within(T, "the robot's file, at the server", as_client_of(&endpoint)).await;
    real.expect("the robot's file joins the real server").close().await.expect("close");
    // A listener where the robot expects the server, presenting `identity`: with the server's
    // own certificate the robot joins it (what differs below is the certificate alone); with
    // r-other's (valid, of the robots' CA) it does not: a robot trusts only the server's CA.
    let listener = |(cert, key): (std::path::PathBuf, std::path::PathBuf), ep: String| {
        let config = serde_json::json!({
            "mode": "router",
            "listen": { "endpoints": [ep] },
            "scouting": { "multicast": { "enabled": false } },
            "transport": { "link": { "tls": {
                "root_ca_certificate": pki.ca_cert().display().to_string(),
                "listen_certificate": cert.display().to_string(),
                "listen_private_key": key.display().to_string(),
                "enable_mtls": true,
            } } },
        });
        zenoh::open(zenoh::Config::from_json5(&config.to_string()).expect("config")).into_future()
    };
    let server_identity = (pki.server_cert(), dir.path().join("pki").join("server.key"));
    let (genuine_ep, impostor_ep) = (format!("quic/127.0.0.1:{}", port()), format!("quic/127.0.0.1:{}", port()));
    let genuine = within(T, "a listener with the server's identity", listener(server_identity, genuine_ep.clone()))
        .await
        .expect("it opens");
    let joined = within(T, "the robot's file, at the server's identity", as_client_of(&genuine_ep)).await;
    joined.expect("the robot joins the server's certificate wherever it is").close().await.expect("close");
    genuine.close().await.expect("close");
    let impostor = within(T, "the impostor listens", listener(identity_of(&other, dir.path()), impostor_ep.clone()))
        .await
        .expect("the impostor opens");
    let fooled = within(T, "the robot's file, at the impostor", as_client_of(&impostor_ep)).await;
    assert!(fooled.is_err(), "the robot took r-other's certificate for the server's");
    impostor.close().await.expect("close");
    srv.stop().await;
}

//! The fleet over mutual TLS with the fleet's own PKI: `pki init` makes the CA and the server's
//! configuration, `robot enroll` a robot's; an enrolled robot's telemetry is stored, and a peer
//! without a certificate, with one from another CA, or on plain TCP cannot join; an enrolled
//! robot's identity can neither publish as another robot nor query another robot's configuration
//! (Zenoh's access control, made from the enrolled robots, refuses it where it enters).

use agent::bus::ZenohOptions;
use fleet_tests::fleet::{db_url, eventually, fast, free_port, robot, seqs, server_zenoh, within};
use server::pki::PkiDir;
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

/// A Zenoh client of `endpoint` that trusts the fleet's CA and presents `identity` (certificate
/// and key files), if any.
fn client(
    endpoint: &str,
    ca: &std::path::Path,
    identity: Option<(&std::path::Path, &std::path::Path)>,
) -> zenoh::Config {
    let mut tls = serde_json::json!({ "root_ca_certificate": ca.display().to_string() });
    if let Some((cert, key)) = identity {
        tls["connect_certificate"] = cert.display().to_string().into();
        tls["connect_private_key"] = key.display().to_string().into();
        tls["enable_mtls"] = true.into();
    }
    let text = serde_json::json!({
        "mode": "client",
        "connect": { "endpoints": [endpoint] },
        "scouting": { "multicast": { "enabled": false } },
        "transport": { "link": { "tls": tls } },
    });
    zenoh::Config::from_json5(&text.to_string()).expect("client config")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_enrolled_robot_joins_over_mutual_tls_and_strangers_cannot() {
    let dir = tempfile::tempdir().expect("dir");
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let pki = PkiDir::new(dir.path().join("pki"));
    pki.init(&["localhost".into(), "127.0.0.1".into()], &endpoint).expect("pki init");
    let enrolled = dir.path().join("r-tls.json5");
    pki.enroll("r-tls", &pki.server_endpoint().expect("endpoint"), &enrolled).expect("enroll");
    let srv = server_zenoh(
        &db_url(dir.path()),
        ZenohOptions { config_file: Some(pki.server_config()), ..ZenohOptions::default() },
    )
    .await;
    let r = robot(fast("r-tls"), ZenohOptions { config_file: Some(enrolled.clone()), ..ZenohOptions::default() }).await;
    eventually(T, "the enrolled robot's telemetry stored", || async {
        let n = seqs(&srv.db, "r-tls").await.len();
        if n >= 3 { Ok(()) } else { Err(n) }
    })
    .await;

    // The same client with a certificate of this fleet's CA joins: what fails below is the identity.
    let fleet_identity = (pki.server_cert(), dir.path().join("pki").join("server.key"));
    let member = within(
        T,
        "a client with this fleet's certificate",
        zenoh::open(client(&endpoint, &pki.ca_cert(), Some((&fleet_identity.0, &fleet_identity.1)))).into_future(),
    )
    .await
    .expect("a client with this fleet's certificate joins");
    member.close().await.expect("close");

    // A stranger trusting the CA but presenting no certificate: the handshake is refused.
    let no_cert =
        within(T, "a client without a certificate", zenoh::open(client(&endpoint, &pki.ca_cert(), None)).into_future())
            .await;
    assert!(no_cert.is_err(), "a client without a certificate joined");

    // A certificate from another fleet's CA.
    let other = PkiDir::new(dir.path().join("other"));
    other.init(&["127.0.0.1".into()], &endpoint).expect("other pki");
    let other_identity = (other.server_cert(), dir.path().join("other").join("server.key"));
    let foreign = within(
        T,
        "a client with another CA's certificate",
        zenoh::open(client(&endpoint, &pki.ca_cert(), Some((&other_identity.0, &other_identity.1)))).into_future(),
    )
    .await;
    assert!(foreign.is_err(), "a client with another CA's certificate joined");

    // This fleet's CA, but a certificate that expired an hour ago: the robot's own session with
    // it never reaches the server (as a client, opening fails).
    let as_client = |file: std::path::PathBuf| ZenohOptions {
        config_file: Some(file),
        mode: Some(proto::zenoh_options::ZenohMode::Client),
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

    // Plain TCP on the TLS port.
    let mut tcp = zenoh::Config::default();
    tcp.insert_json5("mode", "\"client\"").expect("mode");
    tcp.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]")).expect("endpoint");
    let plain = within(T, "a plain TCP client", zenoh::open(tcp).into_future()).await;
    assert!(plain.is_err(), "a plain TCP client joined the TLS listener");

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

fn telemetry(robot: &str, seq: u64) -> Vec<u8> {
    agent::wire::encode(&agent::wire::Telemetry {
        schema: agent::wire::SCHEMA_VERSION,
        robot: robot.into(),
        boot: "forged".into(),
        seq,
        t_ms: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).expect("clock").as_millis() as i64,
        period_ms: 100,
        freq_khz: 960_000,
        speed_target_mps: 0.3,
        cpu_w: Some(1.0),
        motor_w: Some(1.0),
        base_w: Some(0.5),
        speed_mps: Some(0.3),
        throughput_mean: Some(1.0),
        throughput_min: Some(1.0),
        entropy_bits: Some(6.0),
        event_rate: Some(10_000.0),
        controller: "frontier".into(),
        phase: agent::wire::Phase::Converged,
        energy_j: Some(0.1),
        distance_m: 0.03,
        energy_total_j: 0.1,
        distance_total_m: 0.03,
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_identity_reaches_only_its_own_keys() {
    let dir = tempfile::tempdir().expect("dir");
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let pki = PkiDir::new(dir.path().join("pki"));
    pki.init(&["127.0.0.1".into()], &endpoint).expect("pki init");
    let (one, two) = (dir.path().join("r-one.json5"), dir.path().join("r-two.json5"));
    pki.enroll("r-one", &endpoint, &one).expect("enroll one");
    pki.enroll("r-two", &endpoint, &two).expect("enroll two");
    let srv = server_zenoh(
        &db_url(dir.path()),
        ZenohOptions { config_file: Some(pki.server_config()), ..ZenohOptions::default() },
    )
    .await;
    let r2 = robot(fast("r-two"), ZenohOptions { config_file: Some(two), ..ZenohOptions::default() }).await;
    eventually(T, "r-two's telemetry stored", || async {
        let n = seqs(&srv.db, "r-two").await.len();
        if n >= 2 { Ok(()) } else { Err(n) }
    })
    .await;

    // A session holding r-one's identity (its enrolled file), as a compromised robot would.
    let mallory =
        within(T, "r-one's session", ZenohOptions { config_file: Some(one), ..ZenohOptions::default() }.open())
            .await
            .expect("r-one's identity joins");
    // Its own key works: the session is connected and admitted.
    mallory.put(agent::wire::key("r-one", "telemetry"), telemetry("r-one", 0)).await.expect("put");
    eventually(T, "r-one's own sample stored", || async {
        let n = seqs(&srv.db, "r-one").await.len();
        if n >= 1 { Ok(()) } else { Err(n) }
    })
    .await;
    // As r-two: refused by Zenoh where it enters; then one more own sample, to know the forged
    // ones had their chance to arrive first.
    for seq in 0..20 {
        mallory.put(agent::wire::key("r-two", "telemetry"), telemetry("r-two", seq)).await.expect("put");
    }
    mallory.put(agent::wire::key("r-one", "telemetry"), telemetry("r-one", 1)).await.expect("put");
    eventually(T, "r-one's second sample stored", || async {
        let n = seqs(&srv.db, "r-one").await.len();
        if n >= 2 { Ok(()) } else { Err(n) }
    })
    .await;
    let forged = seqs(&srv.db, "r-two").await.into_iter().filter(|(boot, _)| boot == "forged").count();
    assert_eq!(forged, 0, "samples forged as r-two were stored");

    // r-one's identity asks r-two to change its configuration: nothing answers, nothing changes.
    let replies = mallory
        .get(agent::wire::key("r-two", "config"))
        .payload(r#"{"schema":1,"actor":"mallory","controller":"paper"}"#)
        .timeout(Duration::from_secs(3))
        .await
        .expect("get");
    let answered = within(T, "the query ends", async {
        let mut n = 0;
        while let Ok(reply) = replies.recv_async().await {
            if reply.result().is_ok() {
                n += 1;
            }
        }
        n
    })
    .await;
    assert_eq!(answered, 0, "r-two answered a configuration query from r-one's identity");
    // The server's own change goes through: the refusal above is the identity, not the path.
    let proposal: agent::wire::ConfigProposal =
        serde_json::from_str(r#"{"schema":1,"controller":"paper"}"#).expect("proposal");
    let outcome = srv.fleet.change_config("r-two", "operator", &proposal, None).await.expect("change");
    match outcome {
        server::service::config::ChangeOutcome::Applied { config, .. } => assert_eq!(config.controller, "paper"),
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

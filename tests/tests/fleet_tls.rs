//! The fleet over mutual TLS with the fleet's own PKI: `pki init` makes the CA and the server's
//! configuration, `robot enroll` a robot's; an enrolled robot's telemetry is stored, and a peer
//! without a certificate, with one from another CA, or on plain TCP cannot join.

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
    let srv = server_zenoh(
        &db_url(dir.path()),
        ZenohOptions { config_file: Some(pki.server_config()), ..ZenohOptions::default() },
    )
    .await;

    let enrolled = dir.path().join("r-tls.json5");
    pki.enroll("r-tls", &pki.server_endpoint().expect("endpoint"), &enrolled).expect("enroll");
    let r = robot(fast("r-tls"), ZenohOptions { config_file: Some(enrolled), ..ZenohOptions::default() }).await;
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

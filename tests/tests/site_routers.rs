//! Sites joined by Zenoh routers, over mutual TLS with the fleet's PKI: `pki router SITE` makes a
//! site's router and its file, `robot enroll --site SITE` a robot of it. A site's robots reach the
//! server through their router (real sessions: robot, router and server, QUIC on loopback); a
//! router admits only its own site's robots, and the server admits a site's robots only through
//! their router; a robot moved to another site keeps one history; a router's restart loses
//! nothing (the robots' caches refill what it missed); a revoked robot is shut out; a router's
//! file that cannot open leaves the site up; a router's renewed certificates shut the old ones out.

use agent::bus::ZenohOptions;
use fleet_tests::fleet::{
    db_url, eventually, fast, forged_telemetry, identity_of, port, robot, seqs, server_zenoh, tls_client, within,
};
use server::bus::router::Router;
use server::pki::PkiDir;
use std::path::{Path, PathBuf};
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

/// A fleet PKI in `dir/pki` whose server listens over QUIC on a reserved loopback port, and two
/// sites, `north` and `south`, whose routers listen on ports of their own. Returns the PKI and
/// each site's router file.
fn fleet(dir: &Path) -> (PkiDir, [(String, PathBuf); 2]) {
    let pki = PkiDir::new(dir.join("pki"));
    let server = format!("quic/127.0.0.1:{}", port());
    pki.init(&["localhost".into(), "127.0.0.1".into()], &server).expect("pki init");
    let sites = ["north", "south"].map(|site| {
        let file = dir.join(format!("router-{site}.json5"));
        let listen = format!("quic/127.0.0.1:{}", port());
        pki.router(site, (&listen, &server), &["127.0.0.1".into()], &file, false).expect("pki router");
        (site.to_owned(), file)
    });
    (pki, sites)
}

/// A router running in this process until [`Running::stop`].
struct Running {
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<()>,
}

async fn start(site: &str, file: &Path) -> Running {
    let router = within(T, "a site router opens", Router::open(site, file)).await.expect("router opens");
    let (stop, stopped) = tokio::sync::oneshot::channel();
    let task = tokio::spawn(async move {
        router.run(async { stopped.await.unwrap_or_default() }).await.expect("router runs");
    });
    Running { stop, task }
}

impl Running {
    async fn stop(self) {
        let _ = self.stop.send(());
        within(T, "a site router stops", self.task).await.expect("router task");
    }
}

/// Enrols `robot` at `site` (its router's endpoint) into `dir/ROBOT.json5`.
fn enrol(pki: &PkiDir, dir: &Path, robot: &str, site: &str) -> PathBuf {
    let file = dir.join(format!("{robot}-{site}.json5"));
    let endpoint = pki.router_endpoint(site).expect("router endpoint");
    pki.enroll_at(robot, Some(site), &endpoint, &file, 30).expect("enroll at site");
    file
}

fn joins(file: impl Into<PathBuf>) -> ZenohOptions {
    ZenohOptions { config_file: Some(file.into()), ..ZenohOptions::default() }
}

/// Waits until `robot` has at least `n` rows.
async fn stored(db: &server::db::Db, robot: &str, n: usize) {
    eventually(T, &format!("{n} rows of {robot} stored"), || async {
        let have = seqs(db, robot).await.len();
        if have >= n { Ok(()) } else { Err(have) }
    })
    .await;
}

/// Waits until `robot` has `n` more rows than now.
async fn more(db: &server::db::Db, robot: &str, n: usize) {
    let from = seqs(db, robot).await.len();
    stored(db, robot, from + n).await;
}

/// Waits until the server has reopened its Zenoh session more than `reloads` times in all (a
/// rewritten file taken); returns how many times it has.
async fn reloaded_after(srv: &server::serve::Running, reloads: u64) -> u64 {
    eventually(T, &format!("the server's zenoh file taken after reload {reloads}"), || async {
        let bus = srv.stats().bus();
        if bus.reloads > reloads { Ok(bus.reloads) } else { Err(bus) }
    })
    .await
}

/// A session of a Zenoh client of `endpoint` trusting the server's CA and presenting `identity`.
async fn client(endpoint: &str, pki: &PkiDir, (cert, key): &(PathBuf, PathBuf)) -> zenoh::Session {
    let config = tls_client(endpoint, &pki.server_ca_cert(), Some((cert, key)));
    within(T, "a client with a robot's identity", zenoh::open(config).into_future()).await.expect("client joins")
}

/// Rows of `robot` of the forged boot.
async fn forged_rows(db: &server::db::Db, robot: &str) -> usize {
    seqs(db, robot).await.into_iter().filter(|(boot, _)| boot == "forged").count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sites_robots_reach_the_server_through_their_router_and_no_one_else_does() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, [(north, north_file), (south, south_file)]) = fleet(dir.path());
    let (rn, rs) = (enrol(&pki, dir.path(), "r-north", &north), enrol(&pki, dir.path(), "r-south", &south));
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    let (router_n, router_s) = (start(&north, &north_file).await, start(&south, &south_file).await);
    let (robot_n, robot_s) = (robot(fast("r-north"), joins(&rn)).await, robot(fast("r-south"), joins(&rs)).await);
    stored(&srv.db, "r-north", 3).await;
    stored(&srv.db, "r-south", 3).await;

    // The same kind of client with r-north's own identity at north's router is admitted: one
    // forged-boot sample of r-north is stored (what the refusals below are measured against).
    let north_identity = identity_of(&rn, dir.path());
    let north_ep = pki.router_endpoint(&north).expect("endpoint");
    let own = client(&north_ep, &pki, &north_identity).await;
    own.put(agent::wire::key("r-north", "telemetry"), forged_telemetry("r-north", 1_000)).await.expect("put");
    eventually(T, "r-north's own client admitted through north", || async {
        match forged_rows(&srv.db, "r-north").await {
            1 => Ok(()),
            n => Err(n),
        }
    })
    .await;
    own.close().await.expect("close");
    // r-south's identity at north's router: the handshake passes (this fleet's CA), but the
    // router admits none of it, neither as itself nor as north's robot.
    let south_identity = identity_of(&rs, dir.path());
    let at_north = client(&north_ep, &pki, &south_identity).await;
    for seq in 0..10 {
        for who in ["r-south", "r-north"] {
            at_north.put(agent::wire::key(who, "telemetry"), forged_telemetry(who, seq)).await.expect("put");
        }
    }
    // r-north's identity straight at the server: a site's robot is admitted only through its router.
    let direct = client(&pki.server_endpoint().expect("endpoint"), &pki, &north_identity).await;
    for seq in 0..10 {
        direct.put(agent::wire::key("r-north", "telemetry"), forged_telemetry("r-north", seq)).await.expect("put");
    }
    // The real robots keep flowing through both routers meanwhile: the forged samples had their
    // chance to arrive.
    more(&srv.db, "r-north", 10).await;
    more(&srv.db, "r-south", 10).await;
    // (robot, forged rows expected: r-north's one from its own client)
    for (who, expected) in [("r-north", 1), ("r-south", 0)] {
        assert_eq!(forged_rows(&srv.db, who).await, expected, "forged samples of {who} were stored");
    }
    // Revoked: north's router (its file rewritten, reloaded within a second) shuts r-north out.
    // Once it has (the next try after the reload), r-south's rows grow and r-north's do not.
    pki.revoke("r-north").expect("revoke");
    let revoked = std::time::Instant::now();
    eventually(T, "r-north shut out while r-south flows", || async {
        let north_before = seqs(&srv.db, "r-north").await.len();
        more(&srv.db, "r-south", 30).await;
        let north_after = seqs(&srv.db, "r-north").await.len();
        if north_after == north_before { Ok(()) } else { Err((north_before, north_after)) }
    })
    .await;
    println!("r-north shut out within {:?} of its revocation", revoked.elapsed());

    for s in [at_north, direct] {
        s.close().await.expect("close");
    }
    robot_n.stop().await;
    robot_s.stop().await;
    router_n.stop().await;
    router_s.stop().await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_keeps_one_history_across_a_router_restart_and_a_move_to_another_site() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, [(north, north_file), (south, south_file)]) = fleet(dir.path());
    let at_north = enrol(&pki, dir.path(), "r-mover", &north);
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    let router_s = start(&south, &south_file).await;
    let router_n = start(&north, &north_file).await;
    let mover = robot(fast("r-mover"), joins(&at_north)).await;
    stored(&srv.db, "r-mover", 5).await;

    // North's router restarts under the running robot: what it published meanwhile comes back
    // from its cache, so its samples stay every seq from 0, once.
    router_n.stop().await;
    let restarted = std::time::Instant::now();
    let router_n = start(&north, &north_file).await;
    let before = seqs(&srv.db, "r-mover").await.len();
    let first = eventually(T, "r-mover's seqs from 0, each once, past the restart", || async {
        let s = seqs(&srv.db, "r-mover").await;
        let contiguous = s.iter().map(|(_, q)| *q).eq(0..s.len() as i64);
        if contiguous && s.len() >= before + 10 { Ok(s) } else { Err(s) }
    })
    .await;
    println!("r-mover's history whole again {:?} after its router restarted", restarted.elapsed());
    let boot = first[0].0.clone();
    mover.stop().await;

    // Moved to south: its file now names south's router, north's router stops admitting it, and
    // its next boot is stored beside the first under the same robot.
    let at_south = enrol(&pki, dir.path(), "r-mover", &south);
    let north_acl = std::fs::read_to_string(&north_file).expect("north file");
    assert!(!north_acl.contains("\"r-mover\""), "north's router still admits r-mover");
    let moved = robot(fast("r-mover"), joins(&at_south)).await;
    let rows = eventually(T, "r-mover's second boot stored through south", || async {
        let s = seqs(&srv.db, "r-mover").await;
        if s.iter().filter(|(b, _)| *b != boot).count() >= 5 { Ok(s) } else { Err(s) }
    })
    .await;
    let kept = rows.iter().filter(|(b, _)| *b == boot).count();
    assert!(kept >= first.len(), "the first boot's rows were lost: {kept} of {}", first.len());

    moved.stop().await;
    router_n.stop().await;
    router_s.stop().await;
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_router_refuses_a_file_that_is_not_its_sites() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, [(_, north_file), _]) = fleet(dir.path());
    // (site asked for, file, what the error names)
    let robot_file = enrol(&pki, dir.path(), "r-one", "north");
    for (site, file, expected) in [
        ("south", &north_file, "not site \"south\"'s"),
        ("north", &robot_file, "not a router's file"),
        ("north", &dir.path().join("missing.json5"), "missing.json5"),
    ] {
        let e = Router::open(site, file).await.expect_err(site);
        assert!(e.to_string().contains(expected), "{site} {}: {e}", file.display());
    }
    let e = pki.enroll_at("r-two", Some("east"), "quic/127.0.0.1:1", &dir.path().join("x.json5"), 30);
    assert!(e.expect_err("no such site").to_string().contains("no site \"east\""));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_router_file_leaves_the_site_up_and_renewal_shuts_the_old_certificates_out() {
    let dir = tempfile::tempdir().expect("dir");
    let (pki, [(north, north_file), _]) = fleet(dir.path());
    let at_north = enrol(&pki, dir.path(), "r-stay", &north);
    let srv = server_zenoh(&db_url(dir.path()), joins(pki.server_config())).await;
    let mut router = within(T, "north's router opens", Router::open(&north, &north_file)).await.expect("router");
    let stay = robot(fast("r-stay"), joins(&at_north)).await;
    stored(&srv.db, "r-stay", 3).await;

    // A file whose listener cannot open (an address not on this machine): refused, the session
    // in force is opened again, and the same file is not tried again at the next look.
    let good = std::fs::read_to_string(&north_file).expect("file");
    let listen = pki.router_endpoint(&north).expect("endpoint");
    std::fs::write(&north_file, good.replace(&listen, "quic/192.0.2.1:7449")).expect("write");
    let refused = within(T, "the refused reload", router.reload(false)).await;
    assert!(refused.is_err(), "a file that cannot listen was taken");
    let again = within(T, "the next look", router.reload(false)).await.expect("next look");
    assert!(!again, "the refused file was tried again though it did not change");
    more(&srv.db, "r-stay", 10).await;

    // A copy of the first generation's file, as a gateway's stolen keys would be; then renewed.
    std::fs::write(&north_file, &good).expect("restore");
    let stolen = dir.path().join("stolen.json5");
    std::fs::copy(&north_file, &stolen).expect("copy");
    stay.stop().await;
    router.close().await;
    let server_ep = pki.server_endpoint().expect("server endpoint");
    // Each rewrite of the server's file is waited for until the server has taken it: the old
    // generation must meet the renewed file, not the one it replaced.
    let taken = srv.stats().bus().reloads;
    pki.router(&north, (&listen, &server_ep), &["127.0.0.1".into()], &north_file, true).expect("renew");
    let taken = reloaded_after(&srv, taken).await;
    // The old generation at the site, with the robot enrolled before (which admits it): the
    // server admits nothing from it, while a robot straight at the server flows meanwhile.
    let direct_file = dir.path().join("r-direct.json5");
    pki.enroll("r-direct", &server_ep, &direct_file).expect("enroll direct");
    reloaded_after(&srv, taken).await;
    let direct = robot(fast("r-direct"), joins(&direct_file)).await;
    let old = start(&north, &stolen).await;
    let before = seqs(&srv.db, "r-stay").await.len();
    let old_robot = robot(fast("r-stay"), joins(&at_north)).await;
    more(&srv.db, "r-direct", 30).await;
    let through_old = seqs(&srv.db, "r-stay").await.len() - before;
    assert_eq!(through_old, 0, "the renewed-away generation still speaks for its robots");
    old_robot.stop().await;
    old.stop().await;
    // Enrolled again, the robot reaches the server through the new generation's router.
    let renewed = enrol(&pki, dir.path(), "r-stay", &north);
    let new = start(&north, &north_file).await;
    let stay = robot(fast("r-stay"), joins(&renewed)).await;
    more(&srv.db, "r-stay", 5).await;
    stay.stop().await;
    direct.stop().await;
    new.stop().await;
    srv.stop().await;
}

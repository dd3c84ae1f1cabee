//! A robot whose server stops reading: the link congests (tiny socket buffers, a subscriber that
//! blocks Zenoh's receive thread), the robot's puts block in its outbox thread, and its control
//! loop keeps its clock all the same; what could not wait in the outbox is dropped and counted.

use agent::bus::ZenohOptions;
use fleet_tests::fleet::{endpoint, fast, robot, within};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(30);
/// How long the robot runs against the stuck server: well under Zenoh's 10 s lease, after which
/// the stuck side (whose receive thread is blocked and reads no keep-alive) would close the link.
const STUCK_FOR: Duration = Duration::from_secs(6);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stuck_server_never_holds_up_the_control_loop() {
    let ep = endpoint();
    // Small socket buffers on both ends, so the link congests within seconds, not megabytes.
    let listen = format!("{ep}#so_rcvbuf=4096");
    let connect = format!("{ep}#so_sndbuf=4096");
    let stuck = within(
        T,
        "the stuck server's session",
        ZenohOptions { listen: vec![listen], ..ZenohOptions::default() }.open(),
    )
    .await
    .expect("stuck session");
    let (entered_tx, entered_rx) = mpsc::sync_channel::<()>(1);
    let (release_tx, release_rx) = mpsc::channel::<()>();
    let release_rx = std::sync::Mutex::new(release_rx);
    let _sub = stuck
        .declare_subscriber("fleet/**")
        .callback(move |_| {
            let _ = entered_tx.try_send(());
            // Blocks Zenoh's receive thread for this link until the test releases it (or T).
            let _ = release_rx.lock().expect("lock").recv_timeout(T);
        })
        .await
        .expect("subscriber");

    let mut setup = fast("r-stuck");
    setup.speedup = 40.0; // a 100 ms tick every 2.5 ms: the outbox fills within seconds
    let tick_wall = Duration::from_secs_f64(agent::plant::sim::Profile::tx2().tick_s).div_f64(setup.speedup);
    let started = Instant::now();
    let r = robot(setup, ZenohOptions { connect: vec![connect], ..ZenohOptions::default() }).await;
    within(T, "the server's subscriber is reached and stuck", async {
        tokio::task::spawn_blocking(move || entered_rx.recv_timeout(T)).await.expect("join").expect("entered")
    })
    .await;
    tokio::time::sleep(STUCK_FOR).await; // the robot runs against the stuck server meanwhile
    let ran_for = started.elapsed();
    for _ in 0..10_000 {
        if release_tx.send(()).is_err() {
            break;
        }
    }
    drop(release_tx);
    let summary = r.stop().await;

    let expected = ran_for.as_secs_f64() / tick_wall.as_secs_f64();
    eprintln!(
        "ran {ran_for:?}: {} control ticks of {expected:.0} expected, {} telemetry windows sent, {} messages dropped in the outbox",
        summary.ticks, summary.telemetry_sent, summary.outbox_dropped
    );
    assert!(
        summary.outbox_dropped > 0,
        "the link never congested, so this test showed nothing: {} sent, 0 dropped",
        summary.telemetry_sent
    );
    // A loop that waited for the network would have stopped when the outbox filled, seconds in.
    assert!(
        summary.ticks as f64 >= 0.8 * expected,
        "the control loop fell behind: {} ticks in {ran_for:?}, {expected:.0} expected",
        summary.ticks
    );
}

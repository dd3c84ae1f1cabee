//! The Linux plant end to end on a fake sysfs tree: `fleet-agent run --plant linux` with
//! `fleet-agent sim-peripherals` over Zenoh on 127.0.0.1. The controller's frequencies land in
//! `scaling_setspeed`, the power written into the fake rail appears in the published telemetry, a
//! silent peripheral is a sensor fault the agent survives, and SIGTERM restores the governor.

mod common;

use agent::wire::{EventMsg, Telemetry};
use common::{FREQS, POLICY, Proc, collect, fake_tree, hub, read};
use std::collections::BTreeSet;
use std::time::Duration;

const T: Duration = Duration::from_secs(60);

async fn until<T>(what: &str, f: impl FnMut() -> Option<T>) -> T {
    common::until(what, T, String::new, f).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_linux_plant_runs_end_to_end_on_a_fake_tree() {
    let dir = tempfile::tempdir().expect("dir");
    let root = dir.path();
    let (pol, freqs) = (POLICY, FREQS);
    fake_tree(root, 1234);
    let (hub, ep) = hub().await;
    let (telemetry, _t) = collect::<Telemetry>(&hub, "fleet/lx/telemetry").await;
    let (events, _e) = collect::<EventMsg>(&hub, "fleet/lx/event").await;
    let root_s = root.to_str().expect("utf-8 path");
    let peripherals = Proc::agent(
        "peripherals",
        root,
        &["sim-peripherals", "--robot-id", "lx", "--connect", &ep, "--sysfs-root", root_s],
    );
    let mut agent = Proc::linux_agent(root, "lx", &ep, &[]);

    // While it runs, the governor is userspace and the controller's choices land in setspeed.
    let mut seen = BTreeSet::new();
    until("userspace governor and several frequencies set", || {
        if let Ok(f) = read(root, &format!("{pol}/scaling_setspeed")).parse::<u32>() {
            seen.insert(f);
        }
        (read(root, &format!("{pol}/scaling_governor")) == "userspace" && seen.len() >= 2).then_some(())
    })
    .await;
    assert!(seen.iter().all(|f| freqs.split(' ').any(|x| x == f.to_string())), "only table frequencies: {seen:?}");

    // The rail's 1234 mW is the telemetry's CPU power; the robot drives and sees.
    let sample = until("telemetry with the rail's power", || {
        telemetry
            .lock()
            .expect("lock")
            .iter()
            .rev()
            .find(|t| t.cpu_w == Some(1.234) && t.speed_mps > Some(0.0))
            .cloned()
    })
    .await;
    assert!(sample.throughput_mean > Some(0.0) && sample.entropy_bits > Some(5.0), "{sample:?}");
    assert!(seen.contains(&sample.freq_khz) || sample.freq_khz == 2_035_200, "{sample:?}");

    // A silent peripheral is a sensor fault: safe values, an event, and the agent keeps running.
    drop(peripherals);
    until("a safety fallback for the silent sensors", || {
        events
            .lock()
            .expect("lock")
            .iter()
            .find(|e| e.kind == agent::wire::EventKind::SafetyFallback && e.detail.contains("SensorFault"))
            .cloned()
    })
    .await;
    let n = telemetry.lock().expect("lock").len();
    until("telemetry goes on", || (telemetry.lock().expect("lock").len() >= n + 3).then_some(())).await;
    // What the silent peripherals no longer measure arrives as null over Zenoh, never as 0; the
    // rail still measures the CPU.
    let silent = telemetry.lock().expect("lock").last().cloned().expect("telemetry");
    assert_eq!(
        (silent.throughput_mean, silent.throughput_min, silent.entropy_bits, silent.motor_w, silent.energy_j),
        (None, None, None, None, None),
        "{silent:?}"
    );
    assert_eq!(silent.cpu_w, Some(1.234), "{silent:?}");
    assert_eq!(read(root, &format!("{pol}/scaling_setspeed")), "2035200", "back on the safe frequency");

    // SIGTERM: the original governor and limits are back.
    agent.terminate(T).await;
    assert_eq!(read(root, &format!("{pol}/scaling_governor")), "schedutil");
    assert_eq!(read(root, &format!("{pol}/scaling_min_freq")), "345600");
    assert_eq!(read(root, &format!("{pol}/scaling_max_freq")), "2035200");
    let _ = common::within("the hub closes", hub.close()).await;
}

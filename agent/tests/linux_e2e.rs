//! The Linux plant end to end on a fake sysfs tree: `fleet-agent run --plant linux` with
//! `fleet-agent sim-peripherals` over Zenoh on 127.0.0.1. The controller's frequencies land in
//! `scaling_setspeed`, the power written into the fake rail appears in the published telemetry, a
//! silent peripheral is a sensor fault the agent survives, and SIGTERM restores the governor.

use agent::bus::ZenohOptions;
use agent::wire::{self, EventMsg, Telemetry};
use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(60);

struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn put(root: &Path, rel: &str, v: &str) {
    let p = root.join(rel);
    std::fs::create_dir_all(p.parent().expect("parent")).expect("dir");
    std::fs::write(p, format!("{v}\n")).expect("write");
}

fn read(root: &Path, rel: &str) -> String {
    std::fs::read_to_string(root.join(rel)).unwrap_or_default().trim().to_owned()
}

async fn until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < T, "timed out after {T:?} waiting for: {what}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_linux_plant_runs_end_to_end_on_a_fake_tree() {
    let dir = tempfile::tempdir().expect("dir");
    let root = dir.path();
    let pol = "sys/devices/system/cpu/cpufreq/policy0";
    let freqs = "345600 499200 652800 806400 960000 1113600 1267200 1420800 1574400 1728000 1881600 2035200";
    for (f, v) in [
        ("scaling_available_frequencies", freqs),
        ("related_cpus", "0-3"),
        ("affected_cpus", "0 1 2 3"),
        ("scaling_available_governors", "schedutil userspace performance"),
        ("scaling_governor", "schedutil"),
        ("scaling_min_freq", "345600"),
        ("scaling_max_freq", "2035200"),
        ("scaling_cur_freq", "2035200"),
        ("scaling_setspeed", "<unsupported>"),
    ] {
        put(root, &format!("{pol}/{f}"), v);
    }
    let rail = "sys/bus/i2c/drivers/ina3221x/0-0040/iio:device0";
    put(root, &format!("{rail}/rail_name_1"), "VDD_SYS_CPU");
    put(root, &format!("{rail}/in_power1_input"), "1234");

    let port = std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let hub = ZenohOptions { listen: vec![ep.clone()], ..ZenohOptions::default() }.open().await.expect("hub");
    let telemetry: Arc<Mutex<Vec<Telemetry>>> = Arc::default();
    let events: Arc<Mutex<Vec<EventMsg>>> = Arc::default();
    let (t, e) = (telemetry.clone(), events.clone());
    let _t = hub
        .declare_subscriber("fleet/lx/telemetry")
        .callback(move |s| {
            if let Ok(m) = wire::decode::<Telemetry>(&s.payload().to_bytes()) {
                t.lock().expect("lock").push(m);
            }
        })
        .await
        .expect("sub");
    let _e = hub
        .declare_subscriber("fleet/lx/event")
        .callback(move |s| {
            if let Ok(m) = wire::decode::<EventMsg>(&s.payload().to_bytes()) {
                e.lock().expect("lock").push(m);
            }
        })
        .await
        .expect("sub");

    let bin = env!("CARGO_BIN_EXE_fleet-agent");
    let peripherals = Proc(
        Command::new(bin)
            .args(["sim-peripherals", "--robot-id", "lx", "--connect", &ep, "--sysfs-root"])
            .arg(root)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("peripherals"),
    );
    let mut agent = Proc(
        Command::new(bin)
            .args([
                "run",
                "--robot-id",
                "lx",
                "--plant",
                "linux",
                "--cpu-rail",
                "VDD_SYS_CPU",
                "--telemetry-period-ms",
                "200",
                "--connect",
                &ep,
                "--sysfs-root",
            ])
            .arg(root)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("agent"),
    );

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
    let pid = agent.0.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().expect("kill").success());
    let start = Instant::now();
    while agent.0.try_wait().expect("wait").is_none() {
        assert!(start.elapsed() < T, "the agent did not stop on SIGTERM");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(read(root, &format!("{pol}/scaling_governor")), "schedutil");
    assert_eq!(read(root, &format!("{pol}/scaling_min_freq")), "345600");
    assert_eq!(read(root, &format!("{pol}/scaling_max_freq")), "2035200");
    let _ = hub.close().await;
}

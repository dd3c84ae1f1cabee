//! Real event vision closing the loop: `fleet-agent vision run` replays the DAVIS346 recording at
//! the speed `fleet-agent sim-peripherals --no-vision` drives, on an emulated CPU paced by the fake
//! tree's frequency, and `fleet-agent run --plant linux` tunes frequency and speed on what it
//! publishes, all over Zenoh on 127.0.0.1.

mod common;

use agent::wire::{EventKind, EventMsg, ProbeMsg, Telemetry, VisionState};
use common::{Proc, collect, fake_tree, hub, read, recording_path, until};
use std::time::Duration;

const CONVERGE: Duration = Duration::from_secs(240);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_vision_closes_the_loop_on_the_linux_plant() {
    let dir = tempfile::tempdir().expect("dir");
    let root = dir.path();
    fake_tree(root, 6000);
    let (hub, ep) = hub().await;
    let (telemetry, _t) = collect::<Telemetry>(&hub, "fleet/vx/telemetry").await;
    let (events, _e) = collect::<EventMsg>(&hub, "fleet/vx/event").await;
    let (probes, _p) = collect::<ProbeMsg>(&hub, "fleet/vx/probe").await;
    let (vision, _v) = collect::<VisionState>(&hub, "robot/vx/vision/state").await;

    let root_s = root.to_str().expect("utf-8 path");
    let rec = recording_path();
    let rec_s = rec.to_str().expect("utf-8 path");
    let vision_args = |cycles: &'static str| {
        [
            "vision",
            "run",
            "--robot-id",
            "vx",
            "--recording",
            rec_s,
            "--app",
            "reconstruction",
            "--recorded-speed-mps",
            "0.5",
            "--cycles-per-event",
            cycles,
            "--connect",
            &ep,
            "--sysfs-root",
            root_s,
        ]
        .map(str::to_owned)
    };
    let vision_proc = |name: &str, cycles: &'static str| {
        let args = vision_args(cycles);
        Proc::agent(name, root, &args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let peripherals = Proc::agent(
        "peripherals",
        root,
        &["sim-peripherals", "--robot-id", "vx", "--no-vision", "--connect", &ep, "--sysfs-root", root_s],
    );
    let mut vision_a = vision_proc("vision-22k", "22000");
    let robot = Proc::linux_agent(root, "vx", &ep, &["--app", "reconstruction"]);
    let logs = ["peripherals", "vision-22k", "vision-44k", "agent"].map(|n| root.join(format!("{n}.log")));
    let context = || {
        let ev: Vec<String> =
            events.lock().expect("lock").iter().map(|e| format!("{:?} {}", e.kind, e.detail)).collect();
        let pr: Vec<String> = probes
            .lock()
            .expect("lock")
            .iter()
            .map(|p| {
                format!(
                    "{} kHz {:.2} m/s thr {:?} J/m {:?} feasible {}",
                    p.freq_khz, p.speed_mps, p.throughput, p.j_per_m, p.feasible
                )
            })
            .collect();
        let tl: Vec<String> = telemetry
            .lock()
            .expect("lock")
            .iter()
            .rev()
            .take(10)
            .map(|t| {
                format!(
                    "{} kHz target {:.2} speed {:?} thr {:?}/{:?} rate {:?} phase {:?}",
                    t.freq_khz,
                    t.speed_target_mps,
                    t.speed_mps,
                    t.throughput_mean,
                    t.throughput_min,
                    t.event_rate,
                    t.phase
                )
            })
            .collect();
        let tails: Vec<String> = logs.iter().map(|l| common::tail(l)).collect();
        format!(
            "events:\n{}\nprobes:\n{}\nlast telemetry (newest first):\n{}\nsetspeed {}\n{}",
            ev.join("\n"),
            pr.join("\n"),
            tl.join("\n"),
            read(root, &format!("{}/scaling_setspeed", common::POLICY)),
            tails.join("\n")
        )
    };
    let converged = |skip: usize| {
        let ev = events.lock().expect("lock");
        ev.iter().skip(skip).find(|e| e.kind == EventKind::Converged).map(|e| (ev.len(), cell_of(&e.detail)))
    };

    // 1. The controller converges on what real processing of the recording reports.
    let (_, first) = until("the controller converges", CONVERGE, &context, || converged(0)).await;
    eprintln!("converged on {first:?}\n{}", context());
    let (f1, s1) = first.unwrap_or_else(|| panic!("a cell in the converged event\n{}", context()));

    // Driving faster, the camera sees more events per second: the same scene per metre.
    let by_speed = rate_by_speed(&telemetry.lock().expect("lock"));
    let shown: Vec<String> = by_speed.iter().map(|(v, r)| format!("{v} m/s: {r:.0}/s")).collect();
    eprintln!("event rate by settled speed: {}", shown.join(", "));
    assert!(by_speed.len() >= 3, "periods settled at three speeds or more: {by_speed:?}\n{}", context());
    for (i, &(a, ra)) in by_speed.iter().enumerate() {
        for &(b, rb) in &by_speed[i + 1..] {
            if b >= 1.4 * a {
                assert!(rb > ra, "faster {b} m/s sees more events/s than {a} m/s: {rb:.0} vs {ra:.0}");
            }
        }
        let density = ra / a;
        assert!((40_000.0..100_000.0).contains(&density), "{density:.0} events/m at {a} m/s: the recording's ~68,000");
    }
    // What a too-low frequency for the speed loses was measured and left behind.
    let lossy: Vec<ProbeMsg> =
        probes.lock().expect("lock").iter().filter(|p| p.throughput.is_some_and(|t| t < 1.0)).cloned().collect();
    assert!(!lossy.is_empty(), "the search met a configuration that loses events\n{}", context());
    assert!(lossy.iter().all(|p| !p.feasible), "a lossy probe is infeasible: {lossy:?}");
    assert!(
        lossy.iter().all(|p| (p.freq_khz, p.speed_mps) != (f1, s1)),
        "converged on a measured lossy cell {f1} kHz {s1} m/s: {lossy:?}"
    );
    let entropies: Vec<f64> = vision.lock().expect("lock").iter().map(|v| v.entropy_bits).collect();
    assert!(entropies.iter().all(|h| (7.2..7.3).contains(h)), "the recording's frame entropy: {entropies:?}");

    // 2. The app costs twice as much per event (a heavier pipeline on the same CPU): the speed
    // converged on is too high for any frequency, throughput falls below 1, and the controller
    // backs off to a slower speed that loses nothing.
    vision_a.terminate(Duration::from_secs(10)).await;
    let (at_switch, s_before) = {
        let ev = events.lock().expect("lock");
        let last = ev.iter().rev().find(|e| e.kind == EventKind::Converged).and_then(|e| cell_of(&e.detail));
        (ev.len(), last.map_or(s1, |c| c.1))
    };
    let since_change = vision.lock().expect("lock").len();
    let _vision_b = vision_proc("vision-44k", "44000");
    until("the heavier app loses events at the converged speed", CONVERGE, &context, || {
        vision.lock().expect("lock").iter().skip(since_change).find(|v| v.throughput < 0.9).cloned()
    })
    .await;
    let (_, second) = until("the controller converges again", CONVERGE, &context, || converged(at_switch)).await;
    eprintln!("converged again on {second:?}\n{}", context());
    let (_, s2) = second.unwrap_or_else(|| panic!("a cell in the converged event\n{}", context()));
    assert!(s2 < s_before, "backed off from {s_before} m/s: now {s2} m/s");
    // Capacity at the top frequency is 2,035,200 kHz / 44,000 cycles = 46,000 events/s: at the
    // recording's ~68,000 events/m, 0.68 m/s on average (a measurement in a sparse stretch of the
    // loop may accept 0.75, the next dense one then sends it lower).
    assert!(s2 <= 0.75, "{s2} m/s cannot keep up at any frequency");
    // And it holds without loss (a burst of the recording may still send it a step further down).
    let n = vision.lock().expect("lock").len();
    until("ten lossless vision windows in a row", CONVERGE, &context, || {
        let v = vision.lock().expect("lock");
        let run = v[n..].iter().rev().take_while(|w| w.throughput == 1.0).count();
        (run >= 10).then_some(())
    })
    .await;
    drop((robot, peripherals));
    let _ = common::within("the hub closes", hub.close()).await;
}

/// The cell of a "converged" event's detail, "<MHz> MHz, <m/s> m/s at ...", in kHz and m/s.
fn cell_of(detail: &str) -> Option<(u32, f64)> {
    let (mhz, rest) = detail.split_once(" MHz, ")?;
    let (mps, _) = rest.split_once(" m/s")?;
    Some(((mhz.parse::<f64>().ok()? * 1e3).round() as u32, mps.parse().ok()?))
}

/// Mean event rate of the telemetry periods that ran wholly at their target speed, by speed.
fn rate_by_speed(telemetry: &[Telemetry]) -> Vec<(f64, f64)> {
    let mut by: std::collections::BTreeMap<u64, (f64, f64, u32)> = Default::default();
    for t in telemetry {
        let (Some(v), Some(rate)) = (t.speed_mps, t.event_rate) else { continue };
        if t.speed_target_mps > 0.0 && (v / t.speed_target_mps - 1.0).abs() < 0.01 {
            let e = by.entry((t.speed_target_mps * 1000.0).round() as u64).or_insert((t.speed_target_mps, 0.0, 0));
            e.1 += rate;
            e.2 += 1;
        }
    }
    by.into_values().map(|(v, sum, n)| (v, sum / f64::from(n))).collect()
}

//! The vision apps on a real DAVIS346 recording: `test_data.aedat4`, shipped in the `aedat` crate's
//! package (MIT, International Centre for Neuromorphic Systems) and read from the cargo registry
//! where `cargo fetch` put it.

use agent::recording::Recording;
use agent::vision::entropy::frame_entropy;
use agent::vision::{AppKind, EventApp};
use common::recording_path;

mod common;

#[test]
fn the_davis346_recording_decodes_and_every_app_runs_on_it() {
    let rec = Recording::read(&recording_path()).expect("the recording decodes");
    let (n, frames) = (rec.events.len(), rec.frames.len());
    let span_s = rec.span_us() as f64 * 1e-6;
    eprintln!(
        "{} x {} sensor, {n} events over {span_s:.2} s ({:.0} events/s), {frames} frames",
        rec.sensor.width,
        rec.sensor.height,
        n as f64 / span_s
    );
    assert_eq!((rec.sensor.width, rec.sensor.height), (346, 260), "a DAVIS346");
    assert!((50_000..150_000).contains(&n), "{n} events");
    assert!((1.0..5.0).contains(&span_s), "{span_s} s");
    assert!((30..100).contains(&frames), "{frames} frames");
    assert!(rec.events.windows(2).all(|w| w[0].t_us <= w[1].t_us), "events in time order");
    assert!(rec.events.iter().all(|e| e.x < 346 && e.y < 260), "events on the sensor");

    let entropies: Vec<f64> = rec.frames.iter().map(|f| frame_entropy(f).0).collect();
    assert!(entropies.iter().all(|h| (0.0..=8.0).contains(h)), "{entropies:?}");
    let (lo, hi) = entropies.iter().fold((f64::MAX, f64::MIN), |(a, b), &h| (a.min(h), b.max(h)));
    eprintln!("frame entropy {lo:.3} to {hi:.3} bits");
    assert!(hi - lo > 0.01, "entropy varies from frame to frame: {lo} to {hi}");
    assert!(rec.frames.iter().all(|f| f.pixels.len() == usize::from(f.width) * usize::from(f.height)));

    for kind in AppKind::ALL {
        let mut app = kind.build(rec.sensor);
        let outputs = rec.events.iter().filter(|e| app.process(e)).count();
        eprintln!("{}: {outputs} outputs of {n} events", kind.as_str());
        match kind {
            AppKind::Reconstruction => assert_eq!(outputs, n, "every event updates its pixel"),
            // A corner rate of 1 to 20 % of the event rate; the filter keeps fewer.
            AppKind::Corners => assert!(outputs > n / 100 && outputs < n / 5, "{outputs} corners"),
            AppKind::FilteredCorners => assert!(outputs > n / 200 && outputs < n / 10, "{outputs} filtered corners"),
        }
    }
    // Reconstruction is not trivial: the image at the end has both brighter and darker pixels.
    let mut rec_app = agent::vision::reconstruction::HighPass::new(rec.sensor, 5.0);
    for e in &rec.events {
        rec_app.process(e);
    }
    let image = rec_app.image_at(rec.events.last().map_or(0, |e| e.t_us));
    let (bright, dark) = (image.iter().filter(|v| **v > 0.05).count(), image.iter().filter(|v| **v < -0.05).count());
    eprintln!("reconstruction: {bright} brighter and {dark} darker pixels of {}", image.len());
    assert!(bright > 100 && dark > 100, "{bright} {dark}");
}

#[test]
fn vision_bench_prints_and_writes_its_figures_and_names_a_missing_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let json = dir.path().join("vision.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fleet-agent"))
        .args(["vision", "bench", "--recording"])
        .arg(recording_path())
        .arg("--json")
        .arg(&json)
        .output()
        .expect("runs");
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("filtered-corners") && table.contains("346 x 260"), "{table}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).expect("json")).expect("valid json");
    let apps = v["apps"].as_array().expect("apps");
    assert_eq!(apps.len(), 3, "{v}");
    for a in apps {
        assert!(
            a["events_per_s"].as_f64() > Some(0.0) && a["ns_per_event_p99"].as_f64() >= a["ns_per_event_p50"].as_f64(),
            "{a}"
        );
    }
    assert_eq!(v["frame_entropy_bits"].as_array().map(Vec::len), v["frames"].as_u64().map(|n| n as usize));
    let missing = std::process::Command::new(env!("CARGO_BIN_EXE_fleet-agent"))
        .args(["vision", "bench", "--recording", "/nonexistent/x.aedat4"])
        .output()
        .expect("runs");
    assert!(!missing.status.success());
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(err.contains("/nonexistent/x.aedat4"), "{err}");
}

/// The vision process's pipeline on the recording at the recorded speed: the camera replays the
/// recording in real time and reconstruction keeps up, so every window's throughput is 1 and the
/// event rate is the recording's.
#[tokio::test]
async fn at_the_recorded_speed_reconstruction_keeps_up_with_the_replay() {
    use agent::units::MetresPerSecond;
    use agent::vision_process::{Pipeline, ProcessConfig};
    let rec = Recording::read(&recording_path()).expect("the recording decodes");
    let recorded_rate = rec.events.len() as f64 / (rec.span_us() as f64 * 1e-6);
    let cfg = ProcessConfig {
        app: AppKind::Reconstruction,
        recorded_speed: MetresPerSecond(0.5),
        queue_events: 4096,
        window: std::time::Duration::from_millis(100),
        max_speed_factor: 20.0,
        cpu: None,
    };
    let mut p = Pipeline::start(&rec, cfg).expect("starts");
    p.speed().set(MetresPerSecond(0.5));
    let start = std::time::Instant::now();
    let mut windows = Vec::new();
    while start.elapsed() < std::time::Duration::from_secs(3) {
        let w = tokio::time::timeout(std::time::Duration::from_secs(10), p.next_window()).await;
        windows.push(w.expect("a window within 10 s").expect("the replay runs"));
    }
    let (captured, lost, processed): (u64, u64, u64) =
        windows.iter().fold((0, 0, 0), |a, w| (a.0 + w.captured, a.1 + w.lost, a.2 + w.processed));
    let seconds: f64 = windows.iter().map(|w| w.seconds).sum();
    let rates: Vec<f64> = windows.iter().map(|w| w.event_rate().0).collect();
    eprintln!(
        "{} windows over {seconds:.2} s: {captured} captured, {lost} lost, {processed} processed; rates {rates:.0?}",
        windows.len()
    );
    assert_eq!(lost, 0, "nothing lost");
    assert!(windows.iter().all(|w| w.throughput() == 1.0), "{windows:?}");
    let mean = captured as f64 / seconds;
    assert!(
        (mean / recorded_rate - 1.0).abs() < 0.15,
        "mean rate {mean:.0}/s against the recording's {recorded_rate:.0}/s"
    );
}

#[test]
fn vision_run_refuses_bad_flags_naming_them_before_it_joins_the_network() {
    let rec = recording_path();
    let rec = rec.to_str().expect("utf-8 path");
    // (arguments after `vision run --robot-id r1`, text the error must contain)
    let table: [(&[&str], &str); 7] = [
        (&["--recording", "/nonexistent/x.aedat4"], "/nonexistent/x.aedat4"),
        (&["--recording", rec, "--app", "slam"], "unknown app \"slam\""),
        (&["--recording", rec, "--recorded-speed-mps", "0"], "--recorded-speed-mps must be a positive number, got 0"),
        (&["--recording", rec, "--queue-events", "0"], "--queue-events must be at least 1"),
        (&["--recording", rec, "--window-ms", "5"], "--window-ms must be at least 10, got 5"),
        (&["--recording", rec, "--max-speed-factor", "0.5"], "--max-speed-factor must be at least 1"),
        (
            &["--recording", rec, "--cycles-per-event=-3", "--sysfs-root", "/nonexistent"],
            "--cycles-per-event must be a positive number",
        ),
    ];
    for (args, expected) in table {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_fleet-agent"))
            .args(["vision", "run", "--robot-id", "r1"])
            .args(args)
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} must fail: {stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
    // An emulated CPU needs a frequency to read: a missing policy is named.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fleet-agent"))
        .args(["vision", "run", "--robot-id", "r1", "--recording", rec, "--cycles-per-event", "22000"])
        .args(["--sysfs-root", "/nonexistent"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && stderr.contains("/nonexistent/sys/devices/system/cpu/cpufreq/policy0/scaling_cur_freq"),
        "{stderr}"
    );
}

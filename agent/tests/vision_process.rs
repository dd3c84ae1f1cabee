//! The vision process on Zenoh with a hostile or broken motor driver: it follows the speed it is
//! told, refuses and counts what is not a speed, caps a speed beyond its largest replay factor,
//! stops the replay when the driver falls silent, and publishes every window throughout.

mod common;

use agent::recording::Recording;
use agent::units::MetresPerSecond;
use agent::vision::AppKind;
use agent::vision_process::{Pipeline, ProcessConfig};
use agent::wire::{self, MotorState, SCHEMA_VERSION, VisionState};
use common::{collect, hub, until, within};
use std::time::Duration;

const T: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_vision_process_follows_the_motor_and_refuses_what_is_not_a_speed() {
    let rec = Recording::read(&common::recording_path()).expect("the recording decodes");
    let recorded_rate = rec.events.len() as f64 / (rec.span_us() as f64 * 1e-6);
    let cfg = ProcessConfig {
        app: AppKind::Reconstruction,
        recorded_speed: MetresPerSecond(0.5),
        queue_events: 4096,
        window: Duration::from_millis(50),
        max_speed_factor: 4.0,
        cpu: None,
    };
    let pipeline = Pipeline::start(&rec, cfg).expect("starts");
    let (hub, ep) = hub().await;
    let (states, _s) = collect::<VisionState>(&hub, "robot/vp/vision/state").await;
    let client =
        within("the client opens", agent::bus::ZenohOptions { connect: vec![ep], ..Default::default() }.open())
            .await
            .expect("client");
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let process = tokio::spawn(async move {
        let summary = agent::vision_process::run(&client, "vp", pipeline, Duration::from_millis(2000), async {
            let _ = stop_rx.await;
        })
        .await;
        let _ = client.close().await;
        summary
    });
    let motor =
        within("a publisher is declared", hub.declare_publisher("robot/vp/motor/state")).await.expect("publisher");
    let say = |speed: f64| wire::encode(&MotorState { schema: SCHEMA_VERSION, speed_mps: speed, power_w: 1.0 });
    let context = || {
        let s = states.lock().expect("lock");
        let rates: Vec<String> = s.iter().rev().take(20).map(|v| format!("{:.0}", v.event_rate)).collect();
        format!("{} states, newest rates first: {}", s.len(), rates.join(" "))
    };
    // The mean event rate of the next `n` windows, while `speed` is said every 50 ms (or nothing).
    let mean_rate = |n: usize, speed: Option<f64>| {
        let (states, motor, say, context) = (&states, &motor, &say, &context);
        async move {
            let from = states.lock().expect("lock").len();
            until(&format!("{n} windows at {speed:?} m/s"), T, context, || {
                if let Some(v) = speed {
                    let _ = put_now(motor, say(v));
                }
                let s = states.lock().expect("lock");
                (s.len() >= from + n).then(|| s[from..from + n].iter().map(|v| v.event_rate).sum::<f64>() / n as f64)
            })
            .await
        }
    };

    // Nobody said a speed yet: the camera stands, sees nothing and loses nothing.
    let still = mean_rate(5, None).await;
    assert_eq!(still, 0.0, "{}", context());
    assert!(states.lock().expect("lock").iter().all(|v| v.throughput == 1.0 && v.window_ms.is_some()));

    // At the recorded speed, the recording's rate (after the motor's first word reaches it).
    let _ = mean_rate(4, Some(0.5)).await;
    let at_recorded = mean_rate(20, Some(0.5)).await;
    assert!(
        (at_recorded / recorded_rate - 1.0).abs() < 0.25,
        "{at_recorded:.0}/s vs {recorded_rate:.0}/s\n{}",
        context()
    );

    // What is not a speed is refused and counted, and changes nothing.
    for bad in [b"{not json".to_vec(), say(-1.0), br#"{"schema":2,"speed_mps":"fast","power_w":1}"#.to_vec()] {
        within("a put", motor.put(bad)).await.expect("put");
    }
    let after_bad = mean_rate(20, None).await;
    assert!(
        (after_bad / at_recorded - 1.0).abs() < 0.3,
        "{after_bad:.0} after refusals vs {at_recorded:.0}\n{}",
        context()
    );

    // A speed 200 times the recorded one replays at the cap, 4 times.
    let _ = mean_rate(4, Some(100.0)).await;
    let capped = mean_rate(20, Some(100.0)).await;
    assert!(
        capped > 2.5 * recorded_rate && capped < 5.5 * recorded_rate,
        "{capped:.0}/s at the cap of 4 x {recorded_rate:.0}/s\n{}",
        context()
    );

    // A silent driver stops the replay.
    until("the replay stops when the motor falls silent", T, &context, || {
        states.lock().expect("lock").iter().rev().take(3).all(|v| v.event_rate == 0.0).then_some(())
    })
    .await;

    stop_tx.send(()).expect("stop");
    let summary = tokio::time::timeout(T, process).await.expect("stops in time").expect("joins").expect("runs");
    assert_eq!(summary.motor_refused, 3, "{summary:?}");
    assert!(summary.windows > 0 && summary.captured > 0 && summary.lost == 0, "{summary:?}");
    let _ = common::within("the hub closes", hub.close()).await;
}

/// Puts from the synchronous poll closure (`wait` is Zenoh's blocking form of the put).
fn put_now(p: &zenoh::pubsub::Publisher<'_>, bytes: Vec<u8>) -> zenoh::Result<()> {
    use zenoh::Wait;
    p.put(bytes).wait()
}

//! `fleet-agent sim-peripherals`: a motor driver and a vision app in one small process, speaking the
//! `robot/<id>/...` keys, and the fake kernel of a fake sysfs tree (it makes `scaling_cur_freq`
//! follow `scaling_setspeed`), so that the Linux plant runs end to end without a robot.

use crate::bus::BusError;
use crate::plant::sim::{Profile, physics};
use crate::wire::{self, MotorCommand, MotorState, SCHEMA_VERSION, VisionState, peripheral_key};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Session;

/// What to simulate.
#[derive(Debug, Clone)]
pub struct SimPeripherals {
    pub robot: String,
    /// The policy directory whose `scaling_setspeed` gives the CPU frequency.
    pub policy_dir: PathBuf,
    pub app: String,
    pub entropy_bits: f64,
    pub events_per_metre: f64,
    /// Publish the simulated vision state too (off when a real vision process runs).
    pub vision: bool,
}

/// Runs until `shutdown` resolves.
pub async fn run(
    session: &Session,
    cfg: SimPeripherals,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<(), BusError> {
    let profile = Profile::tx2();
    let app = profile.app(&cfg.app).map_err(|e| BusError::Config(e.to_string()))?.clone();
    let target = Arc::new(Mutex::new(0.0f64));
    let t = target.clone();
    let _cmd = session
        .declare_subscriber(peripheral_key(&cfg.robot, "motor/cmd"))
        .callback(move |s| {
            if let Ok(c) = wire::decode::<MotorCommand>(&s.payload().to_bytes()) {
                *t.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = c.speed_mps.max(0.0);
            }
        })
        .await
        .map_err(|e| BusError::Zenoh { what: "subscribing to motor commands".into(), reason: e.to_string() })?;
    let motor = session
        .declare_publisher(peripheral_key(&cfg.robot, "motor/state"))
        .await
        .map_err(|e| BusError::Zenoh { what: "declaring the motor state".into(), reason: e.to_string() })?;
    let vision = if cfg.vision {
        let p = session
            .declare_publisher(peripheral_key(&cfg.robot, "vision/state"))
            .await
            .map_err(|e| BusError::Zenoh { what: "declaring the vision state".into(), reason: e.to_string() })?;
        Some(p)
    } else {
        None
    };
    let tick = Duration::from_millis(100);
    // The fake kernel switches frequency within this; a real one within microseconds.
    let kernel_tick = Duration::from_millis(5);
    let mut interval = tokio::time::interval(kernel_tick);
    let mut next_publish = tokio::time::Instant::now();
    let mut speed = 0.0f64;
    let mut freq_khz = 2_035_200;
    let mut written = None;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => return Ok(()),
            _ = interval.tick() => {}
        }
        // The fake kernel: the frequency asked for is the frequency run.
        let setspeed = crate::plant::linux::read(&cfg.policy_dir.join("scaling_setspeed"))
            .ok()
            .and_then(|s| s.parse::<u32>().ok());
        freq_khz = match setspeed {
            Some(f) => {
                if written != Some(f) {
                    written = Some(f);
                    write_whole(&cfg.policy_dir.join("scaling_cur_freq"), &format!("{f}\n"));
                }
                f
            }
            None => crate::plant::linux::read(&cfg.policy_dir.join("scaling_cur_freq"))
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(freq_khz),
        };
        if tokio::time::Instant::now() < next_publish {
            continue;
        }
        next_publish += tick;
        let goal = *target.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let lag = profile.motor.lag_s;
        speed = goal + (speed - goal) * (-tick.as_secs_f64() / lag).exp();
        let idx = profile.grid.freqs.iter().position(|f| f.0 >= freq_khz).unwrap_or(profile.grid.max_freq());
        let st = physics::state(&profile, &app, idx, speed, cfg.events_per_metre);
        let m = MotorState { schema: SCHEMA_VERSION, speed_mps: speed, power_w: st.motor_w };
        let v = VisionState {
            schema: SCHEMA_VERSION,
            throughput: st.throughput,
            entropy_bits: cfg.entropy_bits,
            event_rate: st.event_rate,
            window_ms: None,
        };
        let _ = motor.put(wire::encode(&m)).await;
        if let Some(vision) = &vision {
            let _ = vision.put(wire::encode(&v)).await;
        }
    }
}

/// Replaces a file's contents at once (a reader never sees it empty, as it would between a
/// truncating write's two steps).
fn write_whole(path: &std::path::Path, text: &str) {
    let tmp = path.with_extension("tmp");
    if std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, path)).is_err() {
        let _ = std::fs::write(path, text);
    }
}

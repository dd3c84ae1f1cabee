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
    let vision = session
        .declare_publisher(peripheral_key(&cfg.robot, "vision/state"))
        .await
        .map_err(|e| BusError::Zenoh { what: "declaring the vision state".into(), reason: e.to_string() })?;
    let tick = Duration::from_millis(100);
    let mut interval = tokio::time::interval(tick);
    let mut speed = 0.0f64;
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
        let freq_khz = match setspeed {
            Some(f) => {
                let _ = std::fs::write(cfg.policy_dir.join("scaling_cur_freq"), format!("{f}\n"));
                f
            }
            None => crate::plant::linux::read(&cfg.policy_dir.join("scaling_cur_freq"))
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(2_035_200),
        };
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
        };
        let _ = motor.put(wire::encode(&m)).await;
        let _ = vision.put(wire::encode(&v)).await;
    }
}

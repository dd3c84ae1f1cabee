//! `fleet-agent vision run`: a robot's vision process for the Linux plant. It replays an AEDAT4
//! recording in real time, looping, at the robot's speed (read from `robot/<id>/motor/state`)
//! over the speed it was recorded at, runs one app behind a bounded queue, and publishes on
//! `robot/<id>/vision/state` each window's throughput, the scene's entropy and the event rate.
//!
//! Two threads: the replay owns the clock (it captures the events the camera would have seen since
//! its last tick and offers them to the queue; an event that finds the queue full is lost, as the
//! paper's middleware counts it) and the app processes what the queue holds. On a fake cpufreq tree
//! the CPU does not slow down, so the app can be paced as a CPU spending a number of cycles per
//! event at the policy's `scaling_cur_freq` would be ([`EmulatedCpu`]).

use crate::bus::BusError;
use crate::recording::Recording;
use crate::units::{Bits, EventsPerSecond, Khz, MetresPerSecond};
use crate::vision::replay::{Replay, ReplayError};
use crate::vision::{AppKind, Event};
use crate::wire::{self, MotorState, SCHEMA_VERSION, VisionState, peripheral_key};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The replay's tick: events are captured in batches this long.
const TICK: Duration = Duration::from_millis(1);
/// How often the emulated CPU's frequency is read again.
const FREQ_REFRESH: Duration = Duration::from_millis(5);
/// Idle time an emulated CPU may bank: a burst after an empty queue is processed no faster than this
/// much time at full speed allows.
const BURST: Duration = Duration::from_millis(2);
/// Windows waiting to be published; a publisher this far behind drops the oldest news.
const WINDOWS_QUEUED: usize = 16;

/// What the process runs.
#[derive(Debug, Clone)]
pub struct ProcessConfig {
    pub app: AppKind,
    /// The speed the camera moved at when the recording was made.
    pub recorded_speed: MetresPerSecond,
    /// Events the queue between the camera and the app holds.
    pub queue_events: usize,
    /// The period of each published state.
    pub window: Duration,
    /// The fastest replay, as a multiple of the recorded speed (a speed reading beyond it is
    /// replayed at it: a hostile or broken driver cannot make the replay spin without bound).
    pub max_speed_factor: f64,
    pub cpu: Option<EmulatedCpu>,
}

/// A CPU that spends `cycles_per_event` on each event at the frequency in `cur_freq` (a cpufreq
/// policy's `scaling_cur_freq`, kHz): the app never processes faster than that, nor faster than
/// this machine can.
#[derive(Debug, Clone)]
pub struct EmulatedCpu {
    pub cycles_per_event: f64,
    pub cur_freq: PathBuf,
}

/// Why the process cannot start.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error("{0}")]
    Config(String),
    #[error("the emulated CPU's frequency: {0}")]
    Frequency(#[from] crate::plant::linux::SysfsError),
    #[error("starting the {what} thread: {reason}")]
    Thread { what: &'static str, reason: String },
}

/// One window of the replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    pub seconds: f64,
    /// Events the camera produced in the window.
    pub captured: u64,
    /// Of those, events that found the queue full.
    pub lost: u64,
    /// Events the app finished in the window (from this window's or an earlier one's capture).
    pub processed: u64,
    pub entropy: Bits,
    /// The speed replayed at the window's end.
    pub speed: MetresPerSecond,
}

impl Window {
    /// The fraction of the window's events taken for processing (1 when the camera saw nothing).
    /// Every event taken is processed, within the queue's length of delay, so over a run this is
    /// processed over captured; per window it does not count the backlog of the window before.
    pub fn throughput(&self) -> f64 {
        if self.captured == 0 { 1.0 } else { (self.captured - self.lost) as f64 / self.captured as f64 }
    }

    pub fn event_rate(&self) -> EventsPerSecond {
        EventsPerSecond(if self.seconds > 0.0 { self.captured as f64 / self.seconds } else { 0.0 })
    }

    /// The message published for this window.
    pub fn state(&self) -> VisionState {
        VisionState {
            schema: SCHEMA_VERSION,
            throughput: self.throughput(),
            entropy_bits: self.entropy.0,
            event_rate: self.event_rate().0,
            window_ms: Some((self.seconds * 1e3).round().min(f64::from(u32::MAX)) as u32),
        }
    }
}

/// Sets the speed the replay runs at; clones share it.
#[derive(Debug, Clone)]
pub struct SpeedHandle(Arc<AtomicU64>);

impl SpeedHandle {
    /// A negative or non-finite speed is stopped.
    pub fn set(&self, speed: MetresPerSecond) {
        let v = if speed.0.is_finite() && speed.0 > 0.0 { speed.0 } else { 0.0 };
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }

    fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// The running replay and app; dropping it stops both threads.
pub struct Pipeline {
    speed: SpeedHandle,
    stop: Arc<AtomicBool>,
    windows: tokio::sync::mpsc::Receiver<Window>,
    threads: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline").field("speed", &self.speed.get()).finish()
    }
}

impl Pipeline {
    /// Starts the replay (stopped until a speed is set) and the app.
    pub fn start(recording: &Recording, cfg: ProcessConfig) -> Result<Pipeline, VisionError> {
        if !(cfg.recorded_speed.0.is_finite() && cfg.recorded_speed.0 > 0.0) {
            return Err(VisionError::Config(format!(
                "the recorded speed must be positive, got {} m/s",
                cfg.recorded_speed.0
            )));
        }
        if cfg.queue_events == 0 {
            return Err(VisionError::Config("the queue must hold at least one event".into()));
        }
        if cfg.window < Duration::from_millis(10) {
            return Err(VisionError::Config(format!("the window must be at least 10 ms, got {:?}", cfg.window)));
        }
        if !(cfg.max_speed_factor.is_finite() && cfg.max_speed_factor >= 1.0) {
            return Err(VisionError::Config(format!(
                "the largest speed factor must be at least 1, got {}",
                cfg.max_speed_factor
            )));
        }
        let freq_khz = Arc::new(AtomicU32::new(0));
        if let Some(cpu) = &cfg.cpu {
            if !(cpu.cycles_per_event.is_finite() && cpu.cycles_per_event > 0.0) {
                return Err(VisionError::Config(format!(
                    "cycles per event must be positive, got {}",
                    cpu.cycles_per_event
                )));
            }
            freq_khz.store(read_khz(&cpu.cur_freq)?.0, Ordering::Relaxed);
        }
        let replay = Replay::new(&recording.events, &recording.frames)?;
        let app = cfg.app.build(recording.sensor);
        let speed = SpeedHandle(Arc::new(AtomicU64::new(0f64.to_bits())));
        let stop = Arc::new(AtomicBool::new(false));
        let processed = Arc::new(AtomicU64::new(0));
        let (queue_tx, queue_rx) = std::sync::mpsc::sync_channel::<Event>(cfg.queue_events);
        let (windows_tx, windows) = tokio::sync::mpsc::channel(WINDOWS_QUEUED);
        let pacer = cfg.cpu.as_ref().map(|c| Pacer::new(c.cycles_per_event, freq_khz.clone()));
        let worker = Worker { app, queue: queue_rx, pacer, processed: processed.clone(), stop: stop.clone() };
        let camera = Camera {
            replay,
            queue: queue_tx,
            windows: windows_tx,
            speed: speed.clone(),
            processed,
            stop: stop.clone(),
            recorded_speed: cfg.recorded_speed.0,
            max_speed_factor: cfg.max_speed_factor,
            window: cfg.window,
            cpu: cfg.cpu.map(|c| (c.cur_freq, freq_khz)),
        };
        let spawn = |what: &'static str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(format!("vision-{what}"))
                .spawn(f)
                .map_err(|e| VisionError::Thread { what, reason: e.to_string() })
        };
        let mut threads = vec![spawn("app", Box::new(move || worker.run()))?];
        match spawn("replay", Box::new(move || camera.run())) {
            Ok(t) => threads.push(t),
            Err(e) => {
                stop.store(true, Ordering::Relaxed);
                return Err(e);
            }
        }
        Ok(Pipeline { speed, stop, windows, threads })
    }

    pub fn speed(&self) -> SpeedHandle {
        self.speed.clone()
    }

    /// The next window, `None` once the replay has stopped.
    pub async fn next_window(&mut self) -> Option<Window> {
        self.windows.recv().await
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.windows.close();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn read_khz(path: &std::path::Path) -> Result<Khz, crate::plant::linux::SysfsError> {
    crate::plant::linux::read_num::<u32>(path).map(Khz)
}

/// The replay thread: the camera, and the clock of the windows.
struct Camera {
    replay: Replay,
    queue: SyncSender<Event>,
    windows: tokio::sync::mpsc::Sender<Window>,
    speed: SpeedHandle,
    processed: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    recorded_speed: f64,
    max_speed_factor: f64,
    window: Duration,
    cpu: Option<(PathBuf, Arc<AtomicU32>)>,
}

impl Camera {
    fn run(mut self) {
        let start = Instant::now();
        let (mut last, mut window_start, mut freq_read) = (start, start, start);
        let (mut captured, mut lost, mut processed_before) = (0u64, 0u64, 0u64);
        let mut next_tick = start + TICK;
        while !self.stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            if next_tick > now {
                std::thread::sleep(next_tick - now);
            }
            next_tick += TICK;
            let now = Instant::now();
            if next_tick < now {
                // Fell behind (a busy machine): the next tick catches up in one batch.
                next_tick = now + TICK;
            }
            let speed = self.speed.get();
            let factor = (speed / self.recorded_speed).min(self.max_speed_factor);
            let replayed_us = (now - last).as_secs_f64() * 1e6 * factor;
            last = now;
            let queue = &self.queue;
            self.replay.advance(replayed_us, |e| {
                captured += 1;
                match queue.try_send(*e) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => lost += 1,
                }
            });
            if let Some((path, khz)) = &self.cpu
                && now - freq_read >= FREQ_REFRESH
            {
                freq_read = now;
                match read_khz(path) {
                    Ok(f) => khz.store(f.0, Ordering::Relaxed),
                    Err(e) => tracing::warn!(error = %e, "the emulated CPU keeps its last frequency"),
                }
            }
            if now - window_start >= self.window {
                let processed = self.processed.load(Ordering::Relaxed);
                let w = Window {
                    seconds: (now - window_start).as_secs_f64(),
                    captured,
                    lost,
                    processed: processed - processed_before,
                    entropy: self.replay.entropy(),
                    speed: MetresPerSecond(speed.min(self.recorded_speed * self.max_speed_factor)),
                };
                (captured, lost, processed_before, window_start) = (0, 0, processed, now);
                match self.windows.try_send(w) {
                    Ok(()) | Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => {}
                    Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => return,
                }
            }
        }
    }
}

/// The app thread.
struct Worker {
    app: Box<dyn crate::vision::EventApp + Send>,
    queue: Receiver<Event>,
    pacer: Option<Pacer>,
    processed: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

impl Worker {
    fn run(mut self) {
        while !self.stop.load(Ordering::Relaxed) {
            let e = match self.queue.recv_timeout(Duration::from_millis(50)) {
                Ok(e) => e,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => return,
            };
            if let Some(p) = &mut self.pacer {
                p.take_one(&self.stop);
            }
            self.app.process(&e);
            self.processed.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Paces the app as a CPU of a given frequency and cost per event: a credit of events that grows
/// with wall time (this machine's own processing time included) at frequency / cycles per event.
struct Pacer {
    cycles_per_event: f64,
    freq_khz: Arc<AtomicU32>,
    credit: f64,
    last: Instant,
}

impl Pacer {
    fn new(cycles_per_event: f64, freq_khz: Arc<AtomicU32>) -> Pacer {
        Pacer { cycles_per_event, freq_khz, credit: 0.0, last: Instant::now() }
    }

    fn take_one(&mut self, stop: &AtomicBool) {
        loop {
            let rate = f64::from(self.freq_khz.load(Ordering::Relaxed)).max(1.0) * 1e3 / self.cycles_per_event;
            let now = Instant::now();
            let burst = (rate * BURST.as_secs_f64()).max(1.0);
            self.credit = (self.credit + (now - self.last).as_secs_f64() * rate).min(burst);
            self.last = now;
            if self.credit >= 1.0 {
                self.credit -= 1.0;
                return;
            }
            if stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(Duration::from_secs_f64(((1.0 - self.credit) / rate).min(0.01)));
        }
    }
}

/// What a run of the process did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    pub windows: u64,
    pub captured: u64,
    pub lost: u64,
    /// Motor states refused (undecodable, or a speed that is not a finite non-negative number).
    pub motor_refused: u64,
}

/// Runs the pipeline on the Zenoh keys of `robot` until `shutdown` resolves: the replay follows
/// `robot/<id>/motor/state` (a driver silent for `stale` is stopped) and each window is published
/// on `robot/<id>/vision/state`.
pub async fn run(
    session: &zenoh::Session,
    robot: &str,
    mut pipeline: Pipeline,
    stale: Duration,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<RunSummary, BusError> {
    let heard: Arc<Mutex<Option<Instant>>> = Arc::default();
    let refused = Arc::new(AtomicU64::new(0));
    let (h, r, speed) = (heard.clone(), refused.clone(), pipeline.speed());
    let _motor = session
        .declare_subscriber(peripheral_key(robot, "motor/state"))
        .callback(move |s| match wire::decode::<MotorState>(&s.payload().to_bytes()) {
            Ok(m) if m.speed_mps.is_finite() && m.speed_mps >= 0.0 => {
                speed.set(MetresPerSecond(m.speed_mps));
                *h.lock().unwrap_or_else(PoisonError::into_inner) = Some(Instant::now());
            }
            other => {
                // Counted, and logged only at powers of two: a flood must not flood the log.
                let n = r.fetch_add(1, Ordering::Relaxed) + 1;
                if n.is_power_of_two() {
                    tracing::warn!(refused = n, ?other, "motor state refused");
                }
            }
        })
        .await
        .map_err(session::zerr("subscribing to the motor state"))?;
    let publisher = session
        .declare_publisher(peripheral_key(robot, "vision/state"))
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .await
        .map_err(session::zerr("declaring the vision state"))?;
    let speed = pipeline.speed();
    let mut summary = RunSummary::default();
    let mut was_stale = false;
    tokio::pin!(shutdown);
    loop {
        let w = tokio::select! {
            _ = &mut shutdown => break,
            w = pipeline.next_window() => match w { Some(w) => w, None => break },
        };
        let last = *heard.lock().unwrap_or_else(PoisonError::into_inner);
        let stale_now = last.is_none_or(|t| t.elapsed() > stale);
        if stale_now {
            speed.set(MetresPerSecond::ZERO);
            if !was_stale {
                tracing::warn!(robot, "no motor state: the replay is stopped until the driver speaks");
            }
        }
        was_stale = stale_now;
        summary.windows += 1;
        summary.captured += w.captured;
        summary.lost += w.lost;
        if let Err(e) = publisher.put(wire::encode(&w.state())).await {
            tracing::warn!(%e, "vision state not published");
        }
    }
    summary.motor_refused = refused.load(Ordering::Relaxed);
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(seconds: f64, captured: u64, lost: u64) -> Window {
        Window { seconds, captured, lost, processed: 0, entropy: Bits(6.0), speed: MetresPerSecond(0.5) }
    }

    /// (seconds, captured, lost, throughput, events/s)
    #[test]
    fn a_window_says_what_was_taken_of_what_was_produced() {
        for (seconds, captured, lost, throughput, rate) in [
            (0.1, 0, 0, 1.0, 0.0),
            (0.1, 1000, 0, 1.0, 10_000.0),
            (0.1, 1000, 250, 0.75, 10_000.0),
            (0.1, 1000, 1000, 0.0, 10_000.0),
            (0.0, 0, 0, 1.0, 0.0),
        ] {
            let w = window(seconds, captured, lost);
            assert_eq!((w.throughput(), w.event_rate().0), (throughput, rate), "{w:?}");
            let s = w.state();
            assert_eq!((s.throughput, s.event_rate, s.entropy_bits), (throughput, rate, 6.0));
            assert_eq!(s.window_ms, Some((seconds * 1e3).round() as u32));
        }
    }

    #[test]
    fn a_speed_that_is_not_one_stops_the_replay() {
        let h = SpeedHandle(Arc::new(AtomicU64::new(0)));
        for (said, kept) in [(0.5, 0.5), (-1.0, 0.0), (f64::NAN, 0.0), (f64::INFINITY, 0.0), (1.5, 1.5)] {
            h.set(MetresPerSecond(said));
            assert_eq!(h.get(), kept, "{said}");
        }
    }

    #[tokio::test]
    async fn a_bad_configuration_is_refused_naming_what_is_wrong() {
        use crate::vision::{Frame, Sensor};
        let sensor = Sensor { width: 4, height: 4 };
        let events = (0..10).map(|i| Event { t_us: i * 100, x: 1, y: 1, on: true }).collect();
        let frames = vec![Frame { t_us: 0, width: 4, height: 4, pixels: vec![7; 16] }];
        let rec = Recording { sensor, events, frames };
        let good = ProcessConfig {
            app: AppKind::Reconstruction,
            recorded_speed: MetresPerSecond(0.5),
            queue_events: 16,
            window: Duration::from_millis(100),
            max_speed_factor: 20.0,
            cpu: None,
        };
        let cpu =
            |cycles: f64, path: &str| Some(EmulatedCpu { cycles_per_event: cycles, cur_freq: PathBuf::from(path) });
        for (cfg, expected) in [
            (ProcessConfig { recorded_speed: MetresPerSecond(0.0), ..good.clone() }, "recorded speed must be positive"),
            (ProcessConfig { queue_events: 0, ..good.clone() }, "at least one event"),
            (ProcessConfig { window: Duration::from_millis(5), ..good.clone() }, "at least 10 ms"),
            (ProcessConfig { max_speed_factor: f64::NAN, ..good.clone() }, "speed factor must be at least 1"),
            (ProcessConfig { cpu: cpu(0.0, "/nonexistent"), ..good.clone() }, "cycles per event must be positive"),
            (
                ProcessConfig { cpu: cpu(1e4, "/nonexistent/scaling_cur_freq"), ..good.clone() },
                "/nonexistent/scaling_cur_freq",
            ),
        ] {
            let err = Pipeline::start(&rec, cfg).expect_err(expected).to_string();
            assert!(err.contains(expected), "{err}");
        }
        let no_frames = Recording { frames: Vec::new(), ..rec.clone() };
        let err = Pipeline::start(&no_frames, good.clone()).expect_err("no frames").to_string();
        assert!(err.contains("no intensity frames"), "{err}");
        let mut p = Pipeline::start(&rec, good).expect("a good configuration starts");
        let first = tokio::time::timeout(Duration::from_secs(10), p.next_window()).await.expect("a window within 10 s");
        assert!(first.is_some_and(|w| w.captured == 0), "stopped until a speed is set");
    }
}

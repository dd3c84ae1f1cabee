//! `fleet-agent vision bench`: the vision apps timed on one core over a recording's events (looped
//! until a second has passed), with the sanity figures that show each did its work: the corner
//! rate against the event rate, the reconstruction's non-trivial output, the entropy per frame.

use crate::recording::Recording;
use crate::vision::entropy::frame_entropy;
use crate::vision::reconstruction::HighPass;
use crate::vision::{AppKind, EventApp};
use serde::Serialize;
use std::time::{Duration, Instant};

/// Events timed together: one `Instant` pair per batch, so the clock costs nothing per event.
const BATCH: usize = 1024;
/// Least time each app runs for.
const MIN_RUN: Duration = Duration::from_secs(1);

/// One app's figures.
#[derive(Debug, Clone, Serialize)]
pub struct AppFigures {
    pub app: String,
    pub events: u64,
    pub events_per_s: f64,
    /// Per event, from the batches' times (a batch of 1,024 events over its count).
    pub ns_per_event_p50: f64,
    pub ns_per_event_p99: f64,
    /// Outputs in one pass over the recording (corners found; pixel updates for reconstruction).
    pub outputs_per_pass: u64,
    /// Outputs per second of the recording against its events per second.
    pub output_rate_per_s: f64,
}

/// The bench's report.
#[derive(Debug, Clone, Serialize)]
pub struct VisionReport {
    pub recording: String,
    pub sensor: (u16, u16),
    pub events: usize,
    pub duration_s: f64,
    pub event_rate_per_s: f64,
    pub frames: usize,
    /// Entropy per frame (bits), in order.
    pub frame_entropy_bits: Vec<f64>,
    pub apps: Vec<AppFigures>,
    /// Pixels brighter and darker than ±0.05 (log units) in the reconstruction at the end.
    pub reconstruction_bright_dark: (usize, usize),
}

fn time_app(kind: AppKind, rec: &Recording) -> AppFigures {
    let mut app = kind.build(rec.sensor);
    let outputs_per_pass = rec.events.iter().filter(|e| app.process(e)).count() as u64;
    let mut app = kind.build(rec.sensor);
    let (mut per_event_ns, mut events, mut sink) = (Vec::new(), 0u64, 0u64);
    let started = Instant::now();
    // Each pass shifts time forward so the apps see one continuous stream.
    let mut offset = 0i64;
    while started.elapsed() < MIN_RUN {
        for chunk in rec.events.chunks(BATCH) {
            let t = Instant::now();
            for e in chunk {
                let e = crate::vision::Event { t_us: e.t_us + offset, ..*e };
                sink += u64::from(app.process(&e));
            }
            per_event_ns.push(t.elapsed().as_nanos() as f64 / chunk.len() as f64);
            events += chunk.len() as u64;
        }
        offset += rec.span_us() + 1;
    }
    let elapsed = started.elapsed().as_secs_f64();
    std::hint::black_box(sink);
    per_event_ns.sort_by(f64::total_cmp);
    let q = |x: f64| per_event_ns[((per_event_ns.len() - 1) as f64 * x).round() as usize];
    let span_s = rec.span_us() as f64 * 1e-6;
    AppFigures {
        app: kind.as_str().to_owned(),
        events,
        events_per_s: events as f64 / elapsed,
        ns_per_event_p50: q(0.5),
        ns_per_event_p99: q(0.99),
        outputs_per_pass,
        output_rate_per_s: outputs_per_pass as f64 / span_s.max(1e-9),
    }
}

/// Times every app on `rec`.
pub fn run(rec: &Recording, name: &str) -> VisionReport {
    let apps = AppKind::ALL.iter().map(|k| time_app(*k, rec)).collect();
    let mut hp = HighPass::new(rec.sensor, crate::vision::reconstruction::DEFAULT_CUTOFF_HZ);
    for e in &rec.events {
        hp.process(e);
    }
    let image = hp.image_at(rec.events.last().map_or(0, |e| e.t_us));
    let span_s = rec.span_us() as f64 * 1e-6;
    VisionReport {
        recording: name.to_owned(),
        sensor: (rec.sensor.width, rec.sensor.height),
        events: rec.events.len(),
        duration_s: span_s,
        event_rate_per_s: rec.events.len() as f64 / span_s.max(1e-9),
        frames: rec.frames.len(),
        frame_entropy_bits: rec.frames.iter().map(|f| frame_entropy(f).0).collect(),
        apps,
        reconstruction_bright_dark: (
            image.iter().filter(|v| **v > 0.05).count(),
            image.iter().filter(|v| **v < -0.05).count(),
        ),
    }
}

/// The report as a table.
pub fn table(r: &VisionReport) -> String {
    let mut out = format!(
        "{}: {} x {} sensor, {} events over {:.2} s ({:.0} events/s), {} frames\n",
        r.recording, r.sensor.0, r.sensor.1, r.events, r.duration_s, r.event_rate_per_s, r.frames
    );
    let (lo, hi) = r.frame_entropy_bits.iter().fold((f64::MAX, f64::MIN), |(a, b), &h| (a.min(h), b.max(h)));
    if !r.frame_entropy_bits.is_empty() {
        out.push_str(&format!("frame entropy {lo:.3} to {hi:.3} bits\n"));
    }
    out.push_str("app                 events/s   ns/event p50   p99   outputs/pass   output rate / event rate\n");
    for a in &r.apps {
        out.push_str(&format!(
            "{:<18} {:>10.0} {:>12.1} {:>6.1} {:>13} {:>12.4}\n",
            a.app,
            a.events_per_s,
            a.ns_per_event_p50,
            a.ns_per_event_p99,
            a.outputs_per_pass,
            a.output_rate_per_s / r.event_rate_per_s.max(1e-9)
        ));
    }
    out.push_str(&format!(
        "reconstruction at the end: {} brighter and {} darker pixels of {}\n",
        r.reconstruction_bright_dark.0,
        r.reconstruction_bright_dark.1,
        usize::from(r.sensor.0) * usize::from(r.sensor.1)
    ));
    out
}

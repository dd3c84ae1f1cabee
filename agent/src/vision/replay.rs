//! A recording replayed as if the camera moved at another speed, looping: replaying `k` times
//! faster is driving `k` times faster through the same scene (the same events per metre, `k` times
//! the events per second). Pure: the caller owns the clock and says how much recording time passed.

use super::entropy::frame_entropy;
use super::{Event, Frame};
use crate::units::Bits;

/// Why a recording cannot be replayed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplayError {
    #[error("the recording has fewer than two events: nothing to replay")]
    TooFewEvents,
    #[error("the recording has no intensity frames: the scene's entropy is measured on frames (record with frames on)")]
    NoFrames,
}

/// The replay's position in a looping recording.
#[derive(Debug, Clone)]
pub struct Replay {
    /// Event times relative to the first event, µs.
    events: Vec<Event>,
    /// Frame times relative to the first event and each frame's entropy, in time order.
    frames: Vec<(i64, Bits)>,
    /// One loop: the span of the events plus one mean gap between them, so that the last event of
    /// a loop and the first of the next do not coincide.
    period_us: i64,
    /// Recording time replayed since the start, across loops, µs.
    position_us: f64,
    next: usize,
    loops: i64,
}

impl Replay {
    /// A replay from the recording's first event; events must be in time order (as a camera writes
    /// them; `Recording::read` keeps the file's order).
    pub fn new(events: &[Event], frames: &[Frame]) -> Result<Replay, ReplayError> {
        let (Some(first), Some(last)) = (events.first(), events.last()) else {
            return Err(ReplayError::TooFewEvents);
        };
        if events.len() < 2 {
            return Err(ReplayError::TooFewEvents);
        }
        if frames.is_empty() {
            return Err(ReplayError::NoFrames);
        }
        let t0 = first.t_us;
        let span = (last.t_us - t0).max(1);
        let gap = (span / (events.len() as i64 - 1)).max(1);
        let events = events.iter().map(|e| Event { t_us: e.t_us - t0, ..*e }).collect();
        let mut frames: Vec<(i64, Bits)> = frames.iter().map(|f| (f.t_us - t0, frame_entropy(f))).collect();
        frames.sort_by_key(|f| f.0);
        Ok(Replay { events, frames, period_us: span + gap, position_us: 0.0, next: 0, loops: 0 })
    }

    /// One loop of the recording, µs.
    pub fn period_us(&self) -> i64 {
        self.period_us
    }

    /// Events in one loop.
    pub fn events_per_loop(&self) -> usize {
        self.events.len()
    }

    /// Replays `recording_us` more of the recording (negative or non-finite: none), handing each
    /// event to `each` with its time in replay time, which only grows across loops (the apps'
    /// surfaces and filters age by it). Returns how many events were handed.
    pub fn advance(&mut self, recording_us: f64, mut each: impl FnMut(&Event)) -> usize {
        if !(recording_us.is_finite() && recording_us > 0.0) {
            return 0;
        }
        self.position_us += recording_us;
        let mut handed = 0;
        loop {
            if self.next == self.events.len() {
                self.next = 0;
                self.loops += 1;
            }
            let e = self.events[self.next];
            let t = self.loops * self.period_us + e.t_us;
            if t as f64 >= self.position_us {
                return handed;
            }
            each(&Event { t_us: t, ..e });
            handed += 1;
            self.next += 1;
        }
    }

    /// The entropy of the newest frame at the position replayed (before a loop's first frame, the
    /// loop before's last).
    pub fn entropy(&self) -> Bits {
        let within = self.position_us.rem_euclid(self.period_us as f64);
        let shown = self.frames.partition_point(|f| (f.0 as f64) <= within);
        let i = if shown == 0 { self.frames.len() - 1 } else { shown - 1 };
        self.frames[i].1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_us: i64) -> Event {
        Event { t_us, x: 1, y: 2, on: true }
    }

    fn frame(t_us: i64, levels: u16) -> Frame {
        let pixels: Vec<u8> = (0..256u16).map(|i| (i % levels) as u8).collect();
        Frame { t_us, width: 256, height: 1, pixels }
    }

    fn replay() -> Replay {
        // Events at 1000, 1100, ..., 1900 µs: span 900, one mean gap 100, a loop of 1000 µs.
        let events: Vec<Event> = (0..10).map(|i| ev(1000 + 100 * i)).collect();
        Replay::new(&events, &[frame(1000, 1), frame(1500, 256)]).expect("replay")
    }

    #[test]
    fn a_recording_without_events_or_frames_is_refused() {
        assert_eq!(Replay::new(&[], &[frame(0, 1)]).err(), Some(ReplayError::TooFewEvents));
        assert_eq!(Replay::new(&[ev(0)], &[frame(0, 1)]).err(), Some(ReplayError::TooFewEvents));
        assert_eq!(Replay::new(&[ev(0), ev(5)], &[]).err(), Some(ReplayError::NoFrames));
    }

    /// (recording µs advanced in steps, events handed in total)
    #[test]
    fn events_are_handed_by_recording_time_and_loop() {
        for (steps, expected) in [
            (vec![0.0], 0),
            (vec![50.0], 1),
            (vec![100.0], 1),
            (vec![100.5], 2),
            (vec![1000.0], 10),
            (vec![2500.0], 25),
            (vec![250.0; 10], 25),
            (vec![-5.0, f64::NAN, f64::INFINITY], 0),
        ] {
            let mut r = replay();
            let handed: usize = steps.iter().map(|&d| r.advance(d, |_| {})).sum();
            assert_eq!(handed, expected, "steps {steps:?}");
        }
    }

    #[test]
    fn replay_time_grows_across_loops() {
        let mut r = replay();
        let mut times = Vec::new();
        r.advance(3000.0, |e| times.push(e.t_us));
        assert_eq!(times.len(), 30);
        assert!(times.windows(2).all(|w| w[1] - w[0] == 100), "{times:?}");
        assert_eq!((times[0], times[10], times[29]), (0, 1000, 2900));
    }

    #[test]
    fn the_entropy_is_the_newest_frames() {
        let mut r = replay();
        assert_eq!(r.entropy(), Bits(0.0), "the first frame (constant) is shown from the start");
        r.advance(600.0, |_| {});
        assert_eq!(r.entropy(), Bits(8.0), "the second frame (256 levels) from 500 µs");
        r.advance(450.0, |_| {});
        assert_eq!(r.entropy(), Bits(0.0), "the next loop starts on the first frame again");
    }
}

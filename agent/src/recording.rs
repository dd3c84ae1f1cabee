//! Event recordings on disk: an AEDAT4 file (what DV and jAER write for DAVIS and DVS cameras) read
//! whole into events and intensity frames with the `aedat` crate. The I/O edge of `vision`.

use crate::vision::{Event, Frame, Sensor};
use std::path::Path;

/// A recording read whole.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub sensor: Sensor,
    pub events: Vec<Event>,
    pub frames: Vec<Frame>,
}

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {reason}")]
    Decode { path: String, reason: String },
    #[error("{path}: no event stream")]
    NoEvents { path: String },
}

impl Recording {
    /// Reads an AEDAT4 file: its event and frame streams (IMU and trigger packets are skipped).
    pub fn read(path: &Path) -> Result<Recording, RecordingError> {
        use aedat::base::{Decoder, StreamContent};
        let name = path.display().to_string();
        let fail = |reason: String| RecordingError::Decode { path: name.clone(), reason };
        let decoder = Decoder::new_from_file(path).map_err(|e| fail(e.to_string()))?;
        // The streams this reads, by id; the sensor is the event stream's.
        let kinds: std::collections::HashMap<u32, StreamContent> = decoder
            .id_to_stream
            .iter()
            .filter(|(_, s)| matches!(s.content, StreamContent::Events | StreamContent::Frame))
            .map(|(id, s)| (*id, s.content))
            .collect();
        let sensor = decoder
            .id_to_stream
            .values()
            .find(|s| matches!(s.content, StreamContent::Events))
            .map(|s| Sensor { width: s.width, height: s.height });
        let sensor = sensor.ok_or_else(|| RecordingError::NoEvents { path: name.clone() })?;
        let (mut events, mut frames) = (Vec::new(), Vec::new());
        for packet in decoder {
            let packet = packet.map_err(|e| fail(e.to_string()))?;
            match kinds.get(&packet.stream_id) {
                Some(StreamContent::Events) => {
                    let p = aedat::events_generated::size_prefixed_root_as_event_packet(&packet.buffer)
                        .map_err(|e| fail(format!("event packet: {e}")))?;
                    for e in p.elements().unwrap_or_default() {
                        if e.x() >= 0 && e.y() >= 0 {
                            events.push(Event { t_us: e.t(), x: e.x() as u16, y: e.y() as u16, on: e.on() });
                        }
                    }
                }
                Some(StreamContent::Frame) => {
                    let f = aedat::frame_generated::size_prefixed_root_as_frame(&packet.buffer)
                        .map_err(|e| fail(format!("frame: {e}")))?;
                    let (w, h) = (f.width().max(0) as u16, f.height().max(0) as u16);
                    let raw = f.pixels().unwrap_or_default();
                    let channels = match f.format() {
                        aedat::frame_generated::FrameFormat::Bgr => 3,
                        aedat::frame_generated::FrameFormat::Bgra => 4,
                        _ => 1,
                    };
                    // Colour frames become their channel mean: the entropy is of intensity.
                    let pixels = raw
                        .chunks(channels)
                        .map(|c| (c.iter().take(3).map(|&v| u32::from(v)).sum::<u32>() / c.len().min(3) as u32) as u8)
                        .collect();
                    frames.push(Frame { t_us: f.t(), width: w, height: h, pixels });
                }
                _ => {}
            }
        }
        Ok(Recording { sensor, events, frames })
    }

    /// The recording's duration from its first to its last event, µs.
    pub fn span_us(&self) -> i64 {
        match (self.events.first(), self.events.last()) {
            (Some(a), Some(b)) => b.t_us - a.t_us,
            _ => 0,
        }
    }
}

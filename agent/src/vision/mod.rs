//! Event vision, pure (events and frames in, results out; no I/O, no clock): the paper's three apps
//! and its complexity signal. `reconstruction` is the per-pixel high-pass filter of Scheerlinck,
//! Barnes and Mahony (ACCV 2018), `corners` event-based Harris (Vasco, Glover and Bartolozzi, IROS
//! 2016), `filter` the three stages the filtered-corners app puts before Harris, `entropy` the
//! Shannon entropy of an intensity frame. A recording is read at the edge (`crate::recording`).

pub mod corners;
pub mod entropy;
pub mod filter;
pub mod reconstruction;
pub mod replay;

/// One camera event: time (µs), pixel, polarity (`on`: brighter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    pub t_us: i64,
    pub x: u16,
    pub y: u16,
    pub on: bool,
}

/// An 8-bit intensity frame, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub t_us: i64,
    pub width: u16,
    pub height: u16,
    pub pixels: Vec<u8>,
}

/// A sensor's size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sensor {
    pub width: u16,
    pub height: u16,
}

impl Sensor {
    /// The index of a pixel in row-major per-pixel state, `None` off the sensor.
    pub fn index(&self, x: u16, y: u16) -> Option<usize> {
        (x < self.width && y < self.height).then(|| usize::from(y) * usize::from(self.width) + usize::from(x))
    }

    pub fn pixels(&self) -> usize {
        usize::from(self.width) * usize::from(self.height)
    }
}

/// An app that processes events one at a time.
pub trait EventApp {
    /// Processes one event; `true` when it produced an output (a corner, a pixel update).
    fn process(&mut self, e: &Event) -> bool;
}

/// Which app, by the names the profiles use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AppKind {
    Reconstruction,
    Corners,
    FilteredCorners,
}

impl AppKind {
    pub const ALL: [AppKind; 3] = [AppKind::Reconstruction, AppKind::Corners, AppKind::FilteredCorners];

    pub fn as_str(self) -> &'static str {
        match self {
            AppKind::Reconstruction => "reconstruction",
            AppKind::Corners => "corners",
            AppKind::FilteredCorners => "filtered-corners",
        }
    }

    /// The app with its default parameters, for a sensor.
    pub fn build(self, sensor: Sensor) -> Box<dyn EventApp + Send> {
        match self {
            AppKind::Reconstruction => {
                Box::new(reconstruction::HighPass::new(sensor, reconstruction::DEFAULT_CUTOFF_HZ))
            }
            AppKind::Corners => Box::new(corners::Harris::new(sensor, corners::HarrisParams::default())),
            AppKind::FilteredCorners => Box::new(filter::FilteredCorners::new(sensor, filter::FilterParams::default())),
        }
    }
}

impl std::str::FromStr for AppKind {
    type Err = String;
    fn from_str(s: &str) -> Result<AppKind, String> {
        AppKind::ALL
            .into_iter()
            .find(|a| a.as_str() == s)
            .ok_or_else(|| format!("unknown app {s:?} (reconstruction, corners, filtered-corners)"))
    }
}

//! Filtered corners: event-based Harris behind three stages that discard most events first (the
//! paper does not spell its filter out; these are ours): (1) a refractory period, an event at a
//! pixel that fired less than `refractory_us` ago is dropped; (2) a background-activity filter, an
//! event none of whose 8 neighbours fired within `support_us` is dropped as noise; (3) a cheap
//! corner pre-test on the surface of active events, FAST's circle of 16 pixels at radius 3: only an
//! event whose circle has one contiguous active arc of 3 to 6 pixels (a corner, not the inside of
//! a blob, an isolated point or, mostly, a straight edge) reaches Harris.

use super::corners::{Harris, HarrisParams};
use super::{Event, EventApp, Sensor};

/// The filter's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterParams {
    pub refractory_us: i64,
    pub support_us: i64,
    /// Shortest and longest active arc (of 16) that passes the pre-test.
    pub arc: (u32, u32),
    pub harris: HarrisParams,
}

impl Default for FilterParams {
    fn default() -> Self {
        FilterParams { refractory_us: 1000, support_us: 5000, arc: (3, 6), harris: HarrisParams::default() }
    }
}

/// FAST's Bresenham circle of radius 3.
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// What each stage let through, for the bench's sanity figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageCounts {
    pub seen: u64,
    pub after_refractory: u64,
    pub after_support: u64,
    pub after_pretest: u64,
    pub corners: u64,
}

/// The filter and the detector behind it.
#[derive(Debug, Clone)]
pub struct FilteredCorners {
    sensor: Sensor,
    params: FilterParams,
    /// Newest event time per pixel, any polarity (`i64::MIN`: none).
    last_us: Vec<i64>,
    harris: Harris,
    pub counts: StageCounts,
}

impl FilteredCorners {
    pub fn new(sensor: Sensor, params: FilterParams) -> FilteredCorners {
        FilteredCorners {
            sensor,
            params,
            last_us: vec![i64::MIN; sensor.pixels()],
            harris: Harris::new(sensor, params.harris),
            counts: StageCounts::default(),
        }
    }

    /// Stages 1 and 2: whether the event is signal (and it is remembered either way).
    pub fn passes_noise_filter(&mut self, e: &Event) -> bool {
        let Some(i) = self.sensor.index(e.x, e.y) else { return false };
        let refractory = self.last_us[i] != i64::MIN && e.t_us - self.last_us[i] < self.params.refractory_us;
        self.last_us[i] = e.t_us;
        if refractory {
            return false;
        }
        self.counts.after_refractory += 1;
        let (x, y) = (i32::from(e.x), i32::from(e.y));
        let supported = (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (dx, dy))).any(|(dx, dy)| {
            (dx, dy) != (0, 0)
                && x + dx >= 0
                && y + dy >= 0
                && self
                    .sensor
                    .index((x + dx) as u16, (y + dy) as u16)
                    .is_some_and(|j| self.last_us[j] != i64::MIN && e.t_us - self.last_us[j] <= self.params.support_us)
        });
        if supported {
            self.counts.after_support += 1;
        }
        supported
    }

    /// Stage 3: the longest contiguous active arc of the circle around the event.
    fn arc(&self, e: &Event) -> u32 {
        let (x, y) = (i32::from(e.x), i32::from(e.y));
        let on: Vec<bool> = CIRCLE.iter().map(|(dx, dy)| self.harris.active(e.on, x + dx, y + dy)).collect();
        if on.iter().all(|a| *a) {
            return 16;
        }
        let (mut best, mut run) = (0, 0);
        for k in 0..32 {
            if on[k % 16] {
                run += 1;
                best = best.max(run);
            } else {
                run = 0;
            }
        }
        best
    }
}

impl EventApp for FilteredCorners {
    fn process(&mut self, e: &Event) -> bool {
        self.counts.seen += 1;
        if !self.passes_noise_filter(e) {
            return false;
        }
        self.harris.add(e);
        let arc = self.arc(e);
        if arc < self.params.arc.0 || arc > self.params.arc.1 {
            return false;
        }
        self.counts.after_pretest += 1;
        let corner = self.harris.score(e.on, i32::from(e.x), i32::from(e.y)) > self.params.harris.threshold;
        if corner {
            self.counts.corners += 1;
        }
        corner
    }
}

#[cfg(test)]
mod tests {
    use super::super::corners::tests::{l_corner, straight_edge, sweep};
    use super::*;

    #[test]
    fn the_filter_drops_isolated_noise_and_keeps_a_dense_edge() {
        let sensor = Sensor { width: 100, height: 100 };
        let mut f = FilteredCorners::new(sensor, FilterParams::default());
        // Isolated events, each far from the others in space: noise.
        let noise: Vec<Event> = (0..50)
            .map(|k| Event { t_us: k * 100, x: (k * 7 % 90) as u16, y: (k * 13 % 90) as u16, on: true })
            .collect();
        let kept = noise.iter().filter(|e| f.passes_noise_filter(e)).count();
        assert!(kept <= 2, "{kept} of 50 isolated events kept");
        // A dense edge: each pixel has a neighbour that fired just before.
        let mut f = FilteredCorners::new(sensor, FilterParams::default());
        let edge = sweep(straight_edge, 5);
        let kept = edge.iter().filter(|e| f.passes_noise_filter(e)).count();
        assert!(kept as f64 >= 0.95 * edge.len() as f64, "{kept} of {} edge events kept", edge.len());
        // The same pixel again within the refractory period is dropped.
        let e = Event { t_us: 1_000_000, x: 50, y: 50, on: true };
        f.passes_noise_filter(&e);
        assert!(!f.passes_noise_filter(&Event { t_us: e.t_us + 10, ..e }));
    }

    #[test]
    fn filtered_corners_find_the_l_and_discard_most_events_before_harris() {
        let sensor = Sensor { width: 100, height: 100 };
        let mut f = FilteredCorners::new(sensor, FilterParams::default());
        let events = sweep(l_corner, 10);
        let corners = events.iter().filter(|e| f.process(e)).count();
        assert!(corners > 0, "{:?}", f.counts);
        assert!(f.counts.after_pretest * 3 < f.counts.seen, "the pre-test let most through: {:?}", f.counts);
    }
}

//! What the frontier controller knows of the physics: how many events per second the vision app can
//! process at each CPU frequency, learned from measurements, and how many events a metre of the
//! current path produces. Together they predict a configuration's throughput before it is applied.

use super::{Cell, Grid, Measurement};
use crate::units::EventsPerSecond;

/// One frequency's learned capacity, in events per second per Hz (capacity scales with frequency).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Known {
    /// Measured from utilisation below saturation or from saturated throughput.
    Exact(f64),
    /// Throughput was full with no utilisation reading: capacity is at least this.
    AtLeast(f64),
}

/// Per-frequency capacity estimates for one app.
#[derive(Debug, Clone)]
pub struct CapacityModel {
    known: Vec<Option<Known>>,
    freqs_hz: Vec<f64>,
}

impl CapacityModel {
    /// An empty model for `grid`.
    pub fn new(grid: &Grid) -> Self {
        Self { known: vec![None; grid.freqs.len()], freqs_hz: grid.freqs.iter().map(|f| f.hz()).collect() }
    }

    /// Learns from a measurement taken at frequency index `freq`.
    pub fn learn(&mut self, freq: usize, m: &Measurement) {
        let Some(EventsPerSecond(rate)) = m.event_rate else { return };
        if rate.is_nan() || rate <= 0.0 {
            return;
        }
        let f = self.freqs_hz[freq];
        let k = if m.throughput < 0.999 {
            // Saturated: the processed rate is the capacity.
            Known::Exact(m.throughput * rate / f)
        } else {
            match m.utilisation {
                Some(u) if u > 0.02 && u < 0.995 => Known::Exact(rate / u / f),
                _ => Known::AtLeast(rate / f),
            }
        };
        self.known[freq] = match (self.known[freq], k) {
            (Some(Known::Exact(old)), Known::Exact(new)) => Some(Known::Exact(0.5 * (old + new))),
            (Some(Known::Exact(old)), Known::AtLeast(lb)) => Some(Known::Exact(old.max(lb))),
            (Some(Known::AtLeast(old)), Known::AtLeast(lb)) => Some(Known::AtLeast(old.max(lb))),
            (_, new) => Some(new),
        };
    }

    /// Whether anything is known.
    pub fn is_empty(&self) -> bool {
        self.known.iter().all(Option::is_none)
    }

    /// Whether measured frequencies lie on both sides of index `i` (or at it), so that its capacity is
    /// interpolated rather than extrapolated.
    pub fn is_bracketed(&self, i: usize) -> bool {
        (0..=i).any(|j| self.exact(j).is_some()) && (i..self.known.len()).any(|j| self.exact(j).is_some())
    }

    fn exact(&self, i: usize) -> Option<f64> {
        match self.known[i] {
            Some(Known::Exact(k)) => Some(k),
            _ => None,
        }
    }

    /// Predicted capacity (events/s) at frequency index `i`: exact where measured; elsewhere from
    /// the time an event takes, `t = c / f + s` (cycles, and a stall that does not shrink with the
    /// clock), which is linear in `1 / f`: interpolated between measured frequencies, extrapolated
    /// below them along the line through the two lowest (when it has `c > 0` and `s >= 0`), and
    /// proportional to frequency otherwise; never below a lower bound seen at that frequency.
    /// `None` when nothing is known.
    pub fn capacity(&self, i: usize) -> Option<f64> {
        let point = |j: usize| self.exact(j).map(|k| (1.0 / self.freqs_hz[j], 1.0 / (k * self.freqs_hz[j])));
        let x = 1.0 / self.freqs_hz[i];
        let below = (0..=i).rev().find_map(|j| point(j).map(|p| (j, p)));
        let above = (i..self.known.len()).find_map(|j| point(j).map(|p| (j, p)));
        let proportional = |(xa, ta): (f64, f64)| ta * x / xa;
        let seconds = match (below, above) {
            (Some((a, pa)), Some((b, pb))) if a != b => Some(pa.1 + (x - pa.0) / (pb.0 - pa.0) * (pb.1 - pa.1)),
            (Some((_, p)), _) => Some(proportional(p)),
            (None, Some((a, pa))) => {
                let next = (a + 1..self.known.len()).find_map(point);
                Some(match next {
                    Some(pb) => {
                        let c = (pa.1 - pb.1) / (pa.0 - pb.0);
                        let stall = pa.1 - c * pa.0;
                        if c > 0.0 && stall >= 0.0 { c * x + stall } else { proportional(pa) }
                    }
                    None => proportional(pa),
                })
            }
            (None, None) => None,
        };
        let from_exact = seconds.filter(|t| *t > 0.0).map(|t| 1.0 / t);
        let lower = match self.known[i] {
            Some(Known::AtLeast(k)) => Some(k * self.freqs_hz[i]),
            _ => None,
        };
        match (from_exact, lower) {
            (Some(p), Some(l)) => Some(p.max(l)),
            (p, l) => p.or(l),
        }
    }

    /// Predicted throughput of `cell` given the path's events per metre, or `None` if unknown.
    pub fn throughput(&self, grid: &Grid, cell: Cell, events_per_metre: f64) -> Option<f64> {
        let rate = events_per_metre * grid.speed(cell).0;
        if rate <= 0.0 {
            return Some(1.0);
        }
        Some((self.capacity(cell.freq)? / rate).min(1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::testkit::grid_4x4;
    use crate::units::{JoulesPerMetre, MetresPerSecond, Watts};

    fn m(rate: f64, throughput: f64, utilisation: Option<f64>) -> Measurement {
        Measurement {
            j_per_m: JoulesPerMetre(1.0),
            throughput,
            throughput_min: throughput,
            speed: MetresPerSecond(0.2),
            cpu_power: Watts(1.0),
            motor_power: Watts(1.0),
            event_rate: Some(EventsPerSecond(rate)),
            utilisation,
            samples: 10,
            density_error: None,
        }
    }

    #[test]
    fn learns_exact_capacity_from_utilisation_or_saturation_and_scales_with_frequency() {
        let g = grid_4x4(); // 1..4 MHz
        // (frequency index, measurement, predicted capacity at index 0 and 3)
        let table = [
            (3, m(1000.0, 1.0, Some(0.5)), 500.0, 2000.0),
            (3, m(4000.0, 0.5, Some(1.0)), 500.0, 2000.0),
            (0, m(250.0, 1.0, Some(0.5)), 500.0, 2000.0),
        ];
        for (freq, meas, at0, at3) in table {
            let mut c = CapacityModel::new(&g);
            assert!(c.is_empty());
            c.learn(freq, &meas);
            assert!((c.capacity(0).expect("known") - at0).abs() < 1e-6);
            assert!((c.capacity(3).expect("known") - at3).abs() < 1e-6);
        }
    }

    #[test]
    fn interpolates_between_measured_frequencies_and_respects_lower_bounds() {
        let g = grid_4x4();
        let mut c = CapacityModel::new(&g);
        c.learn(0, &m(100.0, 1.0, Some(0.5))); // 200 ev/s at 1 MHz: 2e-4 per Hz
        c.learn(3, &m(400.0, 1.0, Some(0.5))); // 800 ev/s at 4 MHz: same per Hz
        assert!((c.capacity(1).expect("known") - 400.0).abs() < 1e-6);
        c.learn(2, &m(5000.0, 1.0, None)); // at least 5000 ev/s at 3 MHz
        assert!((c.capacity(2).expect("known") - 5000.0).abs() < 1e-6);
        assert_eq!(c.throughput(&g, Cell::new(3, 3), 1000.0), Some(1.0)); // 400 ev/s needed, 800 possible
        assert_eq!(c.throughput(&g, Cell::new(0, 3), 1000.0), Some(0.5));
    }

    #[test]
    fn a_stall_per_event_is_learned_from_two_frequencies_and_extrapolated_down() {
        let g = grid_4x4(); // 1..4 MHz
        // An event takes 1000 cycles plus a 0.25 ms stall: 800, 1142.9, 1333.3, 1454.5 ev/s.
        let truth = |i: usize| 1.0 / (1000.0 / (1e6 * (i + 1) as f64) + 0.25e-3);
        let mut c = CapacityModel::new(&g);
        for i in [2, 3] {
            c.learn(i, &m(0.5 * truth(i), 1.0, Some(0.5)));
        }
        for i in 0..4 {
            let got = c.capacity(i).expect("known");
            assert!((got / truth(i) - 1.0).abs() < 1e-9, "index {i}: {got} vs {}", truth(i));
        }
        // A capacity that grows faster than the clock (s < 0) is not extrapolated down that way.
        let mut c = CapacityModel::new(&g);
        c.learn(2, &m(0.5 * 300.0, 1.0, Some(0.5)));
        c.learn(3, &m(0.5 * 800.0, 1.0, Some(0.5)));
        assert!((c.capacity(0).expect("known") - 100.0).abs() < 1e-9, "proportional to the lowest measured");
    }

    #[test]
    fn no_event_rate_teaches_nothing() {
        let g = grid_4x4();
        let mut c = CapacityModel::new(&g);
        c.learn(1, &Measurement { event_rate: None, ..m(1.0, 1.0, None) });
        assert!(c.is_empty());
        assert_eq!(c.capacity(1), None);
    }
}

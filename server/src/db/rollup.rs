//! The rollups that sum the telemetry rows (per minute, hour and UTC day): what one stored row adds ([`Rollup::add`], the one
//! definition of the formula), and the columns of the rollup tables. The writer (`super::writer`)
//! adds exactly the rows SQLite stored, in the transaction that stored them.

use proto::params::ControllerKind;
use proto::vocab::Phase;
use std::collections::HashMap;

/// A telemetry row the writer stored (a duplicate is not one).
#[derive(Debug, Clone, PartialEq)]
pub struct Inserted {
    pub robot_id: i64,
    pub boot_id: i64,
    pub seq: u64,
    pub t_ms: i64,
    pub period_ms: i64,
    pub energy_j: Option<f64>,
    pub distance_m: f64,
    pub throughput_mean: Option<f64>,
    pub throughput_min: Option<f64>,
    pub entropy_bits: Option<f64>,
    /// Events per second the camera produced in the period.
    pub event_rate: Option<f64>,
    pub controller: ControllerKind,
    pub phase: Phase,
}

/// The sums of one (minute or hour, robot, app) of the rollup tables. A reading a row did not
/// measure (NULL) adds to neither its sum nor its count.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Rollup {
    pub samples: i64,
    pub distance_m: f64,
    pub duration_ms: i64,
    /// Energy of the rows that measured it, and their distance (J/m divides the two).
    pub energy_j: f64,
    pub energy_distance_m: f64,
    pub throughput_sum: f64,
    pub throughput_samples: i64,
    /// Time below the minimum throughput, out of the time that measured it.
    pub below_ms: i64,
    pub throughput_ms: i64,
    pub entropy_sum: f64,
    pub entropy_samples: i64,
    /// Events captured and processed (captured x mean throughput) in the rows that measured both
    /// the event rate and the throughput, and those rows' distance: the work done per metre.
    pub events_captured: f64,
    pub events_processed: f64,
    pub events_distance_m: f64,
}

impl Rollup {
    /// Adds one stored row: the one definition of what a rollup sums.
    pub fn add(&mut self, row: &Inserted) {
        self.samples += 1;
        self.distance_m += row.distance_m;
        self.duration_ms += row.period_ms;
        if let Some(e) = row.energy_j {
            self.energy_j += e;
            self.energy_distance_m += row.distance_m;
        }
        if let Some(t) = row.throughput_mean {
            self.throughput_sum += t;
            self.throughput_samples += 1;
        }
        if let Some(min) = row.throughput_min {
            self.throughput_ms += row.period_ms;
            // A period counts as below the minimum when some of it lost events.
            if min < 1.0 {
                self.below_ms += row.period_ms;
            }
        }
        if let Some(h) = row.entropy_bits {
            self.entropy_sum += h;
            self.entropy_samples += 1;
        }
        if let (Some(rate), Some(t)) = (row.event_rate, row.throughput_mean) {
            let captured = rate * row.period_ms as f64 / 1000.0;
            self.events_captured += captured;
            self.events_processed += captured * t;
            self.events_distance_m += row.distance_m;
        }
    }

    /// Adds another rollup's sums.
    pub fn merge(&mut self, o: &Rollup) {
        self.samples += o.samples;
        self.distance_m += o.distance_m;
        self.duration_ms += o.duration_ms;
        self.energy_j += o.energy_j;
        self.energy_distance_m += o.energy_distance_m;
        self.throughput_sum += o.throughput_sum;
        self.throughput_samples += o.throughput_samples;
        self.below_ms += o.below_ms;
        self.throughput_ms += o.throughput_ms;
        self.entropy_sum += o.entropy_sum;
        self.entropy_samples += o.entropy_samples;
        self.events_captured += o.events_captured;
        self.events_processed += o.events_processed;
        self.events_distance_m += o.events_distance_m;
    }
}

impl Rollup {
    /// The sums of a row whose [`ROLLUP_COLUMNS`] start at column `i`.
    pub fn read(r: &rusqlite::Row<'_>, i: usize) -> rusqlite::Result<Rollup> {
        Ok(Rollup {
            samples: r.get(i)?,
            distance_m: r.get(i + 1)?,
            duration_ms: r.get(i + 2)?,
            energy_j: r.get(i + 3)?,
            energy_distance_m: r.get(i + 4)?,
            throughput_sum: r.get(i + 5)?,
            throughput_samples: r.get(i + 6)?,
            below_ms: r.get(i + 7)?,
            throughput_ms: r.get(i + 8)?,
            entropy_sum: r.get(i + 9)?,
            entropy_samples: r.get(i + 10)?,
            events_captured: r.get(i + 11)?,
            events_processed: r.get(i + 12)?,
            events_distance_m: r.get(i + 13)?,
        })
    }

    /// These sums less `o`'s, column by column: what was added after `o` was summed.
    pub fn less(&self, o: &Rollup) -> Rollup {
        Rollup {
            samples: self.samples - o.samples,
            distance_m: self.distance_m - o.distance_m,
            duration_ms: self.duration_ms - o.duration_ms,
            energy_j: self.energy_j - o.energy_j,
            energy_distance_m: self.energy_distance_m - o.energy_distance_m,
            throughput_sum: self.throughput_sum - o.throughput_sum,
            throughput_samples: self.throughput_samples - o.throughput_samples,
            below_ms: self.below_ms - o.below_ms,
            throughput_ms: self.throughput_ms - o.throughput_ms,
            entropy_sum: self.entropy_sum - o.entropy_sum,
            entropy_samples: self.entropy_samples - o.entropy_samples,
            events_captured: self.events_captured - o.events_captured,
            events_processed: self.events_processed - o.events_processed,
            events_distance_m: self.events_distance_m - o.events_distance_m,
        }
    }
}

/// The rollup tables' sum columns, in the order [`Rollup::row`] gives them (after the key).
pub const ROLLUP_COLUMNS: [&str; 14] = [
    "samples",
    "distance_m",
    "duration_ms",
    "energy_j",
    "energy_distance_m",
    "throughput_sum",
    "throughput_samples",
    "below_ms",
    "throughput_ms",
    "entropy_sum",
    "entropy_samples",
    "events_captured",
    "events_processed",
    "events_distance_m",
];

/// The rollup tables' key columns after the time bucket, in the order [`Rollup::row`] gives them.
pub const ROLLUP_KEY: [&str; 5] = ["robot_id", "app", "controller", "phase", "environment"];

/// Entropy bounds between the paper's environments (midpoints of 5.73, 6.54, 7.39 bits).
pub const ENV_BOUNDS: (f64, f64) = (6.135, 6.965);

/// The scene a period or a probe was measured in: its entropy's bin (see [`ENV_BOUNDS`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Environment {
    Low,
    Medium,
    High,
    /// No entropy measured.
    Unknown,
}

impl Environment {
    /// The bin of `entropy_bits` (none measured: unknown).
    pub fn of(entropy_bits: Option<f64>) -> Environment {
        let (lo, hi) = ENV_BOUNDS;
        match entropy_bits {
            None => Environment::Unknown,
            Some(h) if h < lo => Environment::Low,
            Some(h) if h < hi => Environment::Medium,
            Some(_) => Environment::High,
        }
    }

    /// Its name in the tables and the reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Environment::Low => "low",
            Environment::Medium => "medium",
            Environment::High => "high",
            Environment::Unknown => "unknown",
        }
    }
}

impl Rollup {
    /// One row of a rollup table: the key (minute, hour or day, then [`ROLLUP_KEY`]), then
    /// [`ROLLUP_COLUMNS`].
    pub fn row(&self, k: &RollupKey) -> [rusqlite::types::Value; 20] {
        use rusqlite::types::Value::{Integer, Text};
        let key = [
            Integer(k.bucket),
            Integer(k.robot_id),
            Text(k.app.clone()),
            Text(k.controller.as_str().to_owned()),
            Text(k.phase.as_str().to_owned()),
            Text(k.environment.as_str().to_owned()),
        ];
        let mut row = key.into_iter().chain(self.sums());
        std::array::from_fn(|_| row.next().unwrap_or(rusqlite::types::Value::Null))
    }

    /// The sums alone, in [`ROLLUP_COLUMNS`]' order.
    pub fn sums(&self) -> [rusqlite::types::Value; 14] {
        use rusqlite::types::Value::{Integer, Real};
        [
            Integer(self.samples),
            Real(self.distance_m),
            Integer(self.duration_ms),
            Real(self.energy_j),
            Real(self.energy_distance_m),
            Real(self.throughput_sum),
            Integer(self.throughput_samples),
            Integer(self.below_ms),
            Integer(self.throughput_ms),
            Real(self.entropy_sum),
            Integer(self.entropy_samples),
            Real(self.events_captured),
            Real(self.events_processed),
            Real(self.events_distance_m),
        ]
    }
}

/// What one rollup row sums: a time bucket (minute, hour or day), a robot, the app it ran, what
/// it was doing (its configured controller and the phase: a survey's periods are `surveying`)
/// and where (each period's own environment).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RollupKey {
    pub bucket: i64,
    pub robot_id: i64,
    pub app: String,
    pub controller: ControllerKind,
    pub phase: Phase,
    pub environment: Environment,
}

impl RollupKey {
    /// The minute key of a stored row run under `app`.
    pub fn minute_of(row: &Inserted, app: &str) -> RollupKey {
        RollupKey {
            bucket: row.t_ms.div_euclid(60_000),
            robot_id: row.robot_id,
            app: app.to_owned(),
            controller: row.controller,
            phase: row.phase,
            environment: Environment::of(row.entropy_bits),
        }
    }
}

/// The hourly rollups of per-minute ones.
pub fn hours_of(minutes: &HashMap<RollupKey, Rollup>) -> HashMap<RollupKey, Rollup> {
    coarser(minutes, 60)
}

/// The daily rollups of per-minute ones (UTC days).
pub fn days_of(minutes: &HashMap<RollupKey, Rollup>) -> HashMap<RollupKey, Rollup> {
    coarser(minutes, 1440)
}

/// Rollups of buckets `per` times as long.
fn coarser(fine: &HashMap<RollupKey, Rollup>, per: i64) -> HashMap<RollupKey, Rollup> {
    let mut out: HashMap<RollupKey, Rollup> = HashMap::new();
    for (k, r) in fine {
        out.entry(RollupKey { bucket: k.bucket.div_euclid(per), ..k.clone() }).or_default().merge(r);
    }
    out
}

/// The rollup rows a range of whole minutes `[m0, m1)` is read from: whole UTC days inside it,
/// whole hours in what is left, minutes at the edges. Each range is `[lo, hi)` in its own unit.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tiers {
    pub days: Vec<(i64, i64)>,
    pub hours: Vec<(i64, i64)>,
    pub minutes: Vec<(i64, i64)>,
}

impl Tiers {
    /// The tiers of `[m0, m1)` (empty when `m1 <= m0`): at most one day range, two hour ranges
    /// and four minute ranges, which tile it exactly.
    pub fn of(m0: i64, m1: i64) -> Tiers {
        let mut t = Tiers::default();
        if m1 <= m0 {
            return t;
        }
        let (d0, d1) = (div_ceil(m0, 1440), m1.div_euclid(1440));
        if d0 < d1 {
            t.days.push((d0, d1));
            t.hours_and_minutes(m0, d0 * 1440);
            t.hours_and_minutes(d1 * 1440, m1);
        } else {
            t.hours_and_minutes(m0, m1);
        }
        t
    }

    fn hours_and_minutes(&mut self, m0: i64, m1: i64) {
        if m1 <= m0 {
            return;
        }
        let (h0, h1) = (div_ceil(m0, 60), m1.div_euclid(60));
        if h0 < h1 {
            self.hours.push((h0, h1));
            for (a, b) in [(m0, h0 * 60), (h1 * 60, m1)] {
                if a < b {
                    self.minutes.push((a, b));
                }
            }
        } else {
            self.minutes.push((m0, m1));
        }
    }
}

/// A range of whole minutes `[m0, m1)` by UTC day: the whole days inside it (`[d0, d1)`, empty
/// when none) and the parts of days at its edges, each `[lo, hi)` minutes within one day.
pub fn by_day(m0: i64, m1: i64) -> ((i64, i64), Vec<(i64, i64)>) {
    if m1 <= m0 {
        return ((0, 0), Vec::new());
    }
    let (d0, d1) = (div_ceil(m0, 1440), m1.div_euclid(1440));
    if d0 > d1 {
        // Inside one day.
        return ((0, 0), vec![(m0, m1)]);
    }
    let edges = [(m0, d0 * 1440), (d1 * 1440, m1)].into_iter().filter(|(lo, hi)| lo < hi).collect();
    ((d0, d1.max(d0)), edges)
}

fn div_ceil(a: i64, b: i64) -> i64 {
    -((-a).div_euclid(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_by_day_is_whole_days_and_edges_within_a_day() {
        const D: i64 = 1440;
        for (m0, m1, days, edges) in [
            (0, D, (0, 1), vec![]),
            (10, 20, (0, 0), vec![(10, 20)]),
            (D - 5, D + 5, (1, 1), vec![(D - 5, D), (D, D + 5)]),
            (D - 5, 3 * D + 7, (1, 3), vec![(D - 5, D), (3 * D, 3 * D + 7)]),
            (D, 2 * D + 1, (1, 2), vec![(2 * D, 2 * D + 1)]),
            (-7, 3, (0, 0), vec![(-7, 0), (0, 3)]),
            (5, 5, (0, 0), vec![]),
        ] {
            let got = by_day(m0, m1);
            assert_eq!(got, (days, edges.clone()), "[{m0}, {m1})");
            // Every minute once, and each edge within one day.
            let whole = (got.0.1 - got.0.0) * D;
            let edge_minutes: i64 = edges.iter().map(|(lo, hi)| hi - lo).sum();
            assert_eq!(whole + edge_minutes, (m1 - m0).max(0), "[{m0}, {m1})");
            assert!(edges.iter().all(|(lo, hi)| lo.div_euclid(D) == (hi - 1).div_euclid(D)), "{edges:?}");
        }
    }

    /// The minutes a tiling covers, each once.
    fn covered(t: &Tiers) -> Vec<i64> {
        let mut m: Vec<i64> = t.days.iter().flat_map(|&(a, b)| a * 1440..b * 1440).collect();
        m.extend(t.hours.iter().flat_map(|&(a, b)| a * 60..b * 60));
        m.extend(t.minutes.iter().flat_map(|&(a, b)| a..b));
        m.sort_unstable();
        m
    }

    #[test]
    fn tiers_tile_the_range_exactly_with_the_fewest_rows() {
        let day = 1440;
        let cases: [(i64, i64, usize, usize, usize); 9] = [
            (0, 0, 0, 0, 0),
            (10, 5, 0, 0, 0),
            (5, 59, 0, 0, 1),
            (5, 130, 0, 1, 2),
            (0, day, 1, 0, 0),
            (day + 17, 3 * day + 61, 1, 2, 2),
            (-day - 5, 2 * day, 1, 0, 1),
            (-day - 65, 2 * day, 1, 1, 1),
            (7, day + 3, 0, 1, 2),
        ];
        for (m0, m1, days, hours, minutes) in cases {
            let t = Tiers::of(m0, m1);
            assert_eq!((t.days.len(), t.hours.len(), t.minutes.len()), (days, hours, minutes), "[{m0}, {m1}): {t:?}");
            assert_eq!(covered(&t), (m0..m1.max(m0)).collect::<Vec<_>>(), "[{m0}, {m1}): {t:?}");
        }
    }

    #[test]
    fn an_environment_is_its_entropy_bin() {
        let cases = [
            (None, "unknown"),
            (Some(0.0), "low"),
            (Some(6.134), "low"),
            (Some(6.135), "medium"),
            (Some(6.964), "medium"),
            (Some(6.965), "high"),
            (Some(64.0), "high"),
        ];
        for (h, want) in cases {
            assert_eq!(Environment::of(h).as_str(), want, "{h:?}");
        }
    }
}

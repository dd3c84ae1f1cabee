//! Telemetry rows and the rollups that sum them, written together: the insert returns the rows
//! SQLite actually stored (`INSERT OR IGNORE ... RETURNING`), and only those are added to the
//! per-minute and per-hour rollups, so a report equals the rows by construction (after duplicates,
//! reordering, gaps and restarts) and nothing is decided from the writer's memory.
//!
//! The rollup formula lives here once: [`Rollup::add`].

use super::{DbError, Writer};
use proto::wire::Telemetry;
use sqlx::{QueryBuilder, Sqlite};
use std::collections::HashMap;

/// Columns of one telemetry row, in insert order.
const TELEMETRY_COLUMNS: &str = "robot_id, boot_id, seq, t_ms, period_ms, freq_khz, speed_target_mps, cpu_w, motor_w, \
     base_w, speed_mps, throughput_mean, throughput_min, entropy_bits, event_rate, controller, phase, energy_j, \
     distance_m, energy_total_j, distance_total_m";
const TELEMETRY_COLUMN_COUNT: usize = 21;
/// What the insert hands back of each row it stored: the key and what the rollups sum.
const RETURNED: &str =
    "robot_id, boot_id, seq, t_ms, period_ms, energy_j, distance_m, throughput_mean, throughput_min, entropy_bits";
/// Rows per insert statement, largest first; 1024 x 21 stays under SQLite's 32,766 bound parameters.
const STATEMENT_SIZES: [usize; 6] = [1024, 256, 64, 16, 4, 1];
const _: () = assert!(STATEMENT_SIZES[0] * TELEMETRY_COLUMN_COUNT <= 32_766);
/// Rollup rows per upsert statement (14 parameters each).
const ROLLUP_CHUNK: usize = 2000;

/// A telemetry row as the insert returned it: only rows that were new come back.
#[derive(Debug, Clone, PartialEq, sqlx::FromRow)]
pub struct Inserted {
    pub robot_id: i64,
    pub boot_id: i64,
    pub seq: i64,
    pub t_ms: i64,
    pub period_ms: i64,
    pub energy_j: Option<f64>,
    pub distance_m: f64,
    pub throughput_mean: Option<f64>,
    pub throughput_min: Option<f64>,
    pub entropy_bits: Option<f64>,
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
    }
}

/// The rollup tables' sum columns, in the order [`Rollup::binds`] gives them.
pub const ROLLUP_COLUMNS: [&str; 11] = [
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
];

/// One rollup column's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RollupValue {
    Int(i64),
    Real(f64),
}

impl Rollup {
    /// The values of [`ROLLUP_COLUMNS`].
    pub fn binds(&self) -> [RollupValue; 11] {
        use RollupValue::{Int, Real};
        [
            Int(self.samples),
            Real(self.distance_m),
            Int(self.duration_ms),
            Real(self.energy_j),
            Real(self.energy_distance_m),
            Real(self.throughput_sum),
            Int(self.throughput_samples),
            Int(self.below_ms),
            Int(self.throughput_ms),
            Real(self.entropy_sum),
            Int(self.entropy_samples),
        ]
    }
}

/// (minute or hour, robot id, app).
pub type RollupKey = (i64, i64, String);

/// The hourly rollups of per-minute ones.
pub fn hours_of(minutes: &HashMap<RollupKey, Rollup>) -> HashMap<RollupKey, Rollup> {
    let mut hours: HashMap<RollupKey, Rollup> = HashMap::new();
    for ((minute, robot, app), r) in minutes {
        hours.entry((minute.div_euclid(60), *robot, app.clone())).or_default().merge(r);
    }
    hours
}

/// A row to insert: robot id, boot id, the sample.
pub type NewRow<'a> = (i64, i64, &'a Telemetry);

impl Writer<'_> {
    /// Inserts telemetry rows, ignoring ones already stored, and adds exactly the rows stored to
    /// the rollups under their robot's app (`app_of`). Returns the rows stored.
    pub async fn insert_telemetry(
        &mut self,
        rows: &[NewRow<'_>],
        app_of: impl Fn(i64) -> String,
    ) -> Result<Vec<Inserted>, DbError> {
        let mut inserted = Vec::with_capacity(rows.len());
        // Statements of a few fixed sizes only, so each is prepared once and then cached: a new
        // row count would be a new statement for SQLite to parse and plan.
        let mut rest = rows;
        while !rest.is_empty() {
            let size = STATEMENT_SIZES.iter().copied().find(|&s| s <= rest.len()).unwrap_or(1);
            let (chunk, tail) = rest.split_at(size);
            rest = tail;
            let mut qb: QueryBuilder<Sqlite> =
                QueryBuilder::new(format!("INSERT OR IGNORE INTO telemetry ({TELEMETRY_COLUMNS}) "));
            qb.push_values(chunk, |mut b, (robot_id, boot_id, t)| {
                b.push_bind(*robot_id)
                    .push_bind(*boot_id)
                    .push_bind(t.seq as i64)
                    .push_bind(t.t_ms)
                    .push_bind(i64::from(t.period_ms))
                    .push_bind(i64::from(t.freq_khz))
                    .push_bind(t.speed_target_mps)
                    .push_bind(t.cpu_w)
                    .push_bind(t.motor_w)
                    .push_bind(t.base_w)
                    .push_bind(t.speed_mps)
                    .push_bind(t.throughput_mean)
                    .push_bind(t.throughput_min)
                    .push_bind(t.entropy_bits)
                    .push_bind(t.event_rate)
                    .push_bind(t.controller.clone())
                    .push_bind(t.phase.as_str())
                    .push_bind(t.energy_j)
                    .push_bind(t.distance_m)
                    .push_bind(t.energy_total_j)
                    .push_bind(t.distance_total_m);
            });
            qb.push(format!(" RETURNING {RETURNED}"));
            inserted.extend(qb.build_query_as::<Inserted>().fetch_all(&mut *self.conn).await?);
        }
        let mut minutes: HashMap<RollupKey, Rollup> = HashMap::new();
        let mut apps: HashMap<i64, String> = HashMap::new();
        for row in &inserted {
            let app = apps.entry(row.robot_id).or_insert_with(|| app_of(row.robot_id)).clone();
            minutes.entry((row.t_ms.div_euclid(60_000), row.robot_id, app)).or_default().add(row);
        }
        self.upsert_rollups(&minutes).await?;
        Ok(inserted)
    }

    /// Adds sums to the per-minute rollups, `(minute, robot_id, app) -> sums`, and to the hourly
    /// ones.
    async fn upsert_rollups(&mut self, minutes: &HashMap<RollupKey, Rollup>) -> Result<(), DbError> {
        let hours = hours_of(minutes);
        for (table, key, rows) in [("rollup_minute", "minute", minutes), ("rollup_hour", "hour", &hours)] {
            let rows: Vec<_> = rows.iter().collect();
            let columns = ROLLUP_COLUMNS.join(", ");
            let updates = ROLLUP_COLUMNS.map(|c| format!("{c} = {c} + excluded.{c}")).join(", ");
            for chunk in rows.chunks(ROLLUP_CHUNK) {
                let mut qb: QueryBuilder<Sqlite> =
                    QueryBuilder::new(format!("INSERT INTO {table} ({key}, robot_id, app, {columns}) "));
                qb.push_values(chunk, |mut b, ((k, robot, app), r)| {
                    b.push_bind(*k).push_bind(*robot).push_bind(app.clone());
                    for v in r.binds() {
                        match v {
                            RollupValue::Int(i) => b.push_bind(i),
                            RollupValue::Real(x) => b.push_bind(x),
                        };
                    }
                });
                qb.push(format!(" ON CONFLICT ({key}, robot_id, app) DO UPDATE SET {updates}"));
                qb.build().execute(&mut *self.conn).await?;
            }
        }
        Ok(())
    }
}

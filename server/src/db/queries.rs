//! Reads and writes of the REST API: robot state, series, the surface, configuration and audit,
//! reports over the rollups.

use super::{Db, DbError};
use proto::params::ControllerKind;
use proto::vocab::Phase;
use sqlx::FromRow;
use std::sync::Arc;

/// A robot with its id.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct Robot {
    pub id: i64,
    pub name: String,
    pub online: bool,
    pub last_seen_ms: Option<i64>,
    pub app: Option<String>,
    pub profile: Option<String>,
    pub info_json: Option<String>,
}

/// The newest sample of a robot.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct Latest {
    pub t_ms: i64,
    pub freq_khz: i64,
    pub speed_target_mps: f64,
    /// Readings are `None` when the robot did not measure them.
    pub speed_mps: Option<f64>,
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub base_w: Option<f64>,
    pub throughput_mean: Option<f64>,
    pub entropy_bits: Option<f64>,
    pub controller: String,
    pub phase: String,
    pub energy_total_j: f64,
    pub distance_total_m: f64,
}

/// One point of a downsampled series.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct SeriesPoint {
    pub t_ms: i64,
    pub samples: i64,
    /// Means of the samples that measured them; `None` when none of the bucket did.
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub base_w: Option<f64>,
    pub speed_mps: Option<f64>,
    pub throughput: Option<f64>,
    pub throughput_min: Option<f64>,
    pub entropy_bits: Option<f64>,
    /// `None` from the rollups, which do not keep it.
    pub freq_khz: Option<f64>,
    /// Energy of the samples that measured it, and their distance.
    pub energy_j: Option<f64>,
    pub energy_distance_m: Option<f64>,
    pub distance_m: f64,
}

/// A stored event with its row id (the live stream's cursor).
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct EventAfter {
    pub id: i64,
    pub t_ms: i64,
    pub kind: String,
    pub detail: String,
}

/// A stored probe with its row id (a page's cursor).
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct ProbeRow {
    pub id: i64,
    pub t_ms: i64,
    pub app: String,
    pub freq_khz: i64,
    pub speed_mps: f64,
    /// `None` when the probe did not measure it.
    pub entropy_bits: Option<f64>,
    pub j_per_m: Option<f64>,
    pub throughput: Option<f64>,
    pub feasible: bool,
    pub accepted: bool,
}

/// A stored event with its row id (a page's cursor).
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct EventRow {
    pub id: i64,
    pub t_ms: i64,
    pub kind: String,
    pub detail: String,
}

/// One cell of the measured surface.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct CellRow {
    pub freq_khz: i64,
    pub speed_mps: f64,
    pub j_per_m: f64,
    /// Mean of the squared J/m (their scatter).
    pub j_per_m_sq: f64,
    pub throughput: f64,
    pub samples: i64,
}

/// A configuration audit row with its row id (a page's cursor).
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct AuditRow {
    pub id: i64,
    pub robot: Option<String>,
    pub t_ms: i64,
    pub actor: String,
    pub old: Option<String>,
    pub new: String,
    pub outcome: super::config::AuditOutcome,
    pub detail: String,
    pub source: super::config::AuditSource,
    pub claimed_actor: Option<String>,
}

/// Stored desired configuration.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct Desired {
    pub proposal: String,
    pub actor: String,
    pub t_ms: i64,
    pub pending: bool,
}

/// The sums of an energy report's group (a part, a group of parts, or the total).
#[derive(Debug, Clone, Default, PartialEq, FromRow)]
pub struct ReportRow {
    pub key: String,
    pub samples: i64,
    pub distance_m: f64,
    pub duration_ms: i64,
    /// Energy of the samples that measured it, and their distance.
    pub energy_j: f64,
    pub energy_distance_m: f64,
    pub throughput_sum: f64,
    pub throughput_samples: i64,
    /// Time below the minimum throughput, out of the time that measured throughput.
    pub below_ms: i64,
    pub throughput_ms: i64,
    /// Events captured and processed in the samples that measured both, and their distance.
    pub events_captured: f64,
    pub events_processed: f64,
    pub events_distance_m: f64,
}

impl ReportRow {
    /// Adds another row's sums.
    pub fn add(&mut self, r: &ReportRow) {
        self.samples += r.samples;
        self.distance_m += r.distance_m;
        self.duration_ms += r.duration_ms;
        self.energy_j += r.energy_j;
        self.energy_distance_m += r.energy_distance_m;
        self.throughput_sum += r.throughput_sum;
        self.throughput_samples += r.throughput_samples;
        self.below_ms += r.below_ms;
        self.throughput_ms += r.throughput_ms;
        self.events_captured += r.events_captured;
        self.events_processed += r.events_processed;
        self.events_distance_m += r.events_distance_m;
    }

    /// The sums of `rows` under `key` (a report's total).
    pub fn total(key: &str, rows: &[ReportRow]) -> ReportRow {
        let mut t = ReportRow { key: key.to_owned(), ..ReportRow::default() };
        for r in rows {
            t.add(r);
        }
        t
    }
}

impl From<&super::rollup::Rollup> for ReportRow {
    fn from(s: &super::rollup::Rollup) -> ReportRow {
        ReportRow {
            key: String::new(),
            samples: s.samples,
            distance_m: s.distance_m,
            duration_ms: s.duration_ms,
            energy_j: s.energy_j,
            energy_distance_m: s.energy_distance_m,
            throughput_sum: s.throughput_sum,
            throughput_samples: s.throughput_samples,
            below_ms: s.below_ms,
            throughput_ms: s.throughput_ms,
            events_captured: s.events_captured,
            events_processed: s.events_processed,
            events_distance_m: s.events_distance_m,
        }
    }
}

/// The finest slice of a report: one robot, app, environment, controller, phase and day. Every
/// grouping, the baselines and the split of surveys from operation are made of these. The names
/// are shared (a month by day is 93,000 parts at 1,000 robots: each its own copy of four names
/// cost more than reading its row).
#[derive(Debug, Clone, PartialEq)]
pub struct ReportPart {
    pub robot: Arc<str>,
    pub app: Arc<str>,
    /// `low`, `medium`, `high` (see [`ENV_BOUNDS`]) or `unknown` (no entropy measured).
    pub environment: Arc<str>,
    pub controller: ControllerKind,
    pub phase: Phase,
    /// `YYYY-MM-DD`, UTC.
    pub day: Arc<str>,
    pub sums: ReportRow,
}

pub use super::rollup::ENV_BOUNDS;

/// Where a newest-first page continues: rows strictly older than this row (time, then id).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Before {
    pub t_ms: i64,
    pub id: i64,
}

impl Db {
    /// A robot by its wire id.
    pub async fn robot(&self, name: &str) -> Result<Option<Robot>, DbError> {
        Ok(sqlx::query_as("SELECT id, name, online, last_seen_ms, app, profile, info_json FROM robots WHERE name = ?")
            .bind(name)
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Every robot.
    pub async fn robots_full(&self) -> Result<Vec<Robot>, DbError> {
        Ok(sqlx::query_as("SELECT id, name, online, last_seen_ms, app, profile, info_json FROM robots ORDER BY name")
            .fetch_all(&self.pool)
            .await?)
    }

    /// At most `limit` names of robots with a stored boot (a sample or an info of theirs was
    /// stored; a liveliness token alone makes a robot's row, not a boot), the most recently seen
    /// first.
    pub async fn robot_names_by_recency(&self, limit: usize) -> Result<Vec<String>, DbError> {
        Ok(sqlx::query_scalar(
            "SELECT name FROM robots r WHERE EXISTS (SELECT 1 FROM boots b WHERE b.robot_id = r.id) \
             ORDER BY last_seen_ms IS NULL, last_seen_ms DESC, name LIMIT ?",
        )
        .bind(i64::try_from(limit).unwrap_or(i64::MAX))
        .fetch_all(&self.pool)
        .await?)
    }

    /// Each robot with a stored boot seen (a sample, or its presence changing) at or after
    /// `since_ms`, and when it was last seen.
    pub async fn robots_seen_since(&self, since_ms: i64) -> Result<Vec<(String, i64)>, DbError> {
        Ok(sqlx::query_as(
            "SELECT name, last_seen_ms FROM robots r WHERE last_seen_ms >= ? \
             AND EXISTS (SELECT 1 FROM boots b WHERE b.robot_id = r.id) ORDER BY name",
        )
        .bind(since_ms)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The newest sample of a robot.
    pub async fn latest(&self, robot_id: i64) -> Result<Option<Latest>, DbError> {
        Ok(sqlx::query_as(
            "SELECT t_ms, freq_khz, speed_target_mps, speed_mps, cpu_w, motor_w, base_w, throughput_mean, \
             entropy_bits, controller, phase, energy_total_j, distance_total_m FROM telemetry \
             WHERE robot_id = ? ORDER BY t_ms DESC LIMIT 1",
        )
        .bind(robot_id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Energy of a robot since `from_ms` and the distance of the samples that measured it.
    pub async fn energy_since(&self, robot_id: i64, from_ms: i64) -> Result<(f64, f64), DbError> {
        let (e, d): (Option<f64>, Option<f64>) = sqlx::query_as(
            "SELECT SUM(energy_j), SUM(CASE WHEN energy_j IS NOT NULL THEN distance_m END) FROM telemetry \
             WHERE robot_id = ? AND t_ms >= ?",
        )
        .bind(robot_id)
        .bind(from_ms)
        .fetch_one(&self.pool)
        .await?;
        Ok((e.unwrap_or(0.0), d.unwrap_or(0.0)))
    }

    /// A robot's telemetry in `[from, to)`, averaged over buckets of `step_ms`.
    pub async fn series(&self, robot_id: i64, from: i64, to: i64, step_ms: i64) -> Result<Vec<SeriesPoint>, DbError> {
        Ok(sqlx::query_as(
            "SELECT ? + ((t_ms - ?) / ?) * ? AS t_ms, COUNT(*) AS samples, AVG(cpu_w) AS cpu_w, \
             AVG(motor_w) AS motor_w, AVG(base_w) AS base_w, AVG(speed_mps) AS speed_mps, \
             AVG(throughput_mean) AS throughput, MIN(throughput_min) AS throughput_min, \
             AVG(entropy_bits) AS entropy_bits, AVG(freq_khz) AS freq_khz, SUM(energy_j) AS energy_j, \
             SUM(CASE WHEN energy_j IS NOT NULL THEN distance_m END) AS energy_distance_m, SUM(distance_m) AS distance_m \
             FROM telemetry WHERE robot_id = ? AND t_ms >= ? AND t_ms < ? GROUP BY (t_ms - ?) / ? ORDER BY 1",
        )
        .bind(from)
        .bind(from)
        .bind(step_ms)
        .bind(step_ms)
        .bind(robot_id)
        .bind(from)
        .bind(to)
        .bind(from)
        .bind(step_ms)
        .fetch_all(&self.pool)
        .await?)
    }

    /// A robot's series in `[from, to)` from its minute rollups (where the raw rows were pruned):
    /// buckets of `step_ms` (a whole number of minutes) from `from` (a whole minute). Powers and
    /// frequency are not in the rollups (`None`); speed is distance over time, the lowest
    /// throughput is unknown.
    pub async fn series_from_rollups(
        &self,
        robot_id: i64,
        from: i64,
        to: i64,
        step_ms: i64,
    ) -> Result<Vec<SeriesPoint>, DbError> {
        Ok(sqlx::query_as(
            "SELECT ?1 + ((minute * 60000 - ?1) / ?2) * ?2 AS t_ms, SUM(samples) AS samples, NULL AS cpu_w, \
             NULL AS motor_w, NULL AS base_w, \
             CASE WHEN SUM(duration_ms) > 0 THEN SUM(distance_m) * 1000.0 / SUM(duration_ms) END AS speed_mps, \
             CASE WHEN SUM(throughput_samples) > 0 THEN SUM(throughput_sum) / SUM(throughput_samples) END AS throughput, \
             NULL AS throughput_min, \
             CASE WHEN SUM(entropy_samples) > 0 THEN SUM(entropy_sum) / SUM(entropy_samples) END AS entropy_bits, \
             NULL AS freq_khz, \
             CASE WHEN SUM(energy_distance_m) > 0 OR SUM(energy_j) <> 0 THEN SUM(energy_j) END AS energy_j, \
             CASE WHEN SUM(energy_distance_m) > 0 OR SUM(energy_j) <> 0 THEN SUM(energy_distance_m) END AS energy_distance_m, \
             SUM(distance_m) AS distance_m \
             FROM rollup_minute WHERE robot_id = ?3 AND minute >= ?1 / 60000 AND minute < (?4 + 59999) / 60000 \
             GROUP BY 1 ORDER BY 1",
        )
        .bind(from)
        .bind(step_ms)
        .bind(robot_id)
        .bind(to)
        .fetch_all(&self.pool)
        .await?)
    }

    /// A robot's samples after `after_ms`, oldest first, at most `limit`, as one-sample points.
    pub async fn telemetry_after(&self, robot_id: i64, after_ms: i64, limit: i64) -> Result<Vec<SeriesPoint>, DbError> {
        Ok(sqlx::query_as(
            "SELECT t_ms, 1 AS samples, cpu_w, motor_w, base_w, speed_mps, throughput_mean AS throughput, \
             throughput_min, entropy_bits, CAST(freq_khz AS REAL) AS freq_khz, energy_j, \
             CASE WHEN energy_j IS NOT NULL THEN distance_m END AS energy_distance_m, distance_m \
             FROM telemetry WHERE robot_id = ? AND t_ms > ? ORDER BY t_ms LIMIT ?",
        )
        .bind(robot_id)
        .bind(after_ms)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// A robot's events after row `after_id`, oldest first, at most `limit`; `after_id` None: the
    /// newest row's id only (where a live stream starts).
    pub async fn events_after(&self, robot_id: i64, after_id: i64, limit: i64) -> Result<Vec<EventAfter>, DbError> {
        Ok(sqlx::query_as(
            "SELECT id, t_ms, kind, detail FROM events WHERE robot_id = ? AND id > ? ORDER BY id LIMIT ?",
        )
        .bind(robot_id)
        .bind(after_id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The id of a robot's newest event (0 when none).
    pub async fn last_event_id(&self, robot_id: i64) -> Result<i64, DbError> {
        let id: Option<i64> = sqlx::query_scalar("SELECT MAX(id) FROM events WHERE robot_id = ?")
            .bind(robot_id)
            .fetch_one(&self.pool)
            .await?;
        Ok(id.unwrap_or(0))
    }

    /// A robot's probes in `[from, to)`, newest first, from before `before` (a row's time and id),
    /// at most `limit`.
    pub async fn probes(
        &self,
        robot_id: i64,
        (from, to): (i64, i64),
        before: Option<Before>,
        limit: i64,
    ) -> Result<Vec<ProbeRow>, DbError> {
        let (bt, bid) = before.map_or((i64::MAX, i64::MAX), |b| (b.t_ms, b.id));
        Ok(sqlx::query_as(
            "SELECT id, t_ms, app, freq_khz, speed_mps, entropy_bits, j_per_m, throughput, feasible, accepted \
             FROM probes WHERE robot_id = ? AND t_ms >= ? AND t_ms < ? AND (t_ms, id) < (?, ?) \
             ORDER BY t_ms DESC, id DESC LIMIT ?",
        )
        .bind(robot_id)
        .bind(from)
        .bind(to)
        .bind(bt)
        .bind(bid)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// A robot's events in `[from, to)`, newest first, from before `before`, at most `limit`.
    pub async fn events(
        &self,
        robot_id: i64,
        (from, to): (i64, i64),
        before: Option<Before>,
        limit: i64,
    ) -> Result<Vec<EventRow>, DbError> {
        let (bt, bid) = before.map_or((i64::MAX, i64::MAX), |b| (b.t_ms, b.id));
        Ok(sqlx::query_as(
            "SELECT id, t_ms, kind, detail FROM events WHERE robot_id = ? AND t_ms >= ? AND t_ms < ? \
             AND (t_ms, id) < (?, ?) ORDER BY t_ms DESC, id DESC LIMIT ?",
        )
        .bind(robot_id)
        .bind(from)
        .bind(to)
        .bind(bt)
        .bind(bid)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// A robot's newest event since `since_ms` of one of `kinds`.
    pub async fn newest_event_of(
        &self,
        robot_id: i64,
        since_ms: i64,
        kinds: &[&str],
    ) -> Result<Option<EventRow>, DbError> {
        // The kinds are a closed vocabulary's names, bound as one JSON array.
        let kinds = serde_json::to_string(kinds).unwrap_or_else(|_| "[]".into());
        Ok(sqlx::query_as(
            "SELECT id, t_ms, kind, detail FROM events WHERE robot_id = ? AND t_ms >= ? \
             AND kind IN (SELECT value FROM json_each(?)) ORDER BY t_ms DESC, id DESC LIMIT 1",
        )
        .bind(robot_id)
        .bind(since_ms)
        .bind(kinds)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Mean J/m and throughput per (frequency, speed) of the probes of `app` with entropy in
    /// `[lo, hi)` since `since_ms`. A probe that did not measure its J/m or throughput says
    /// nothing of the cell's cost, and one without entropy belongs to no scene: neither counts.
    pub async fn surface(
        &self,
        robot_id: i64,
        app: &str,
        (lo, hi): (f64, f64),
        since_ms: i64,
    ) -> Result<Vec<CellRow>, DbError> {
        Ok(sqlx::query_as(
            "SELECT freq_khz, speed_mps, AVG(j_per_m) AS j_per_m, AVG(j_per_m * j_per_m) AS j_per_m_sq, \
             AVG(throughput) AS throughput, COUNT(*) AS samples \
             FROM probes WHERE robot_id = ? AND app = ? AND entropy_bits >= ? AND entropy_bits < ? AND t_ms >= ? \
             AND j_per_m IS NOT NULL AND throughput IS NOT NULL \
             GROUP BY freq_khz, speed_mps ORDER BY freq_khz, speed_mps",
        )
        .bind(robot_id)
        .bind(app)
        .bind(lo)
        .bind(hi)
        .bind(since_ms)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Mean entropy of a robot's probes per app, to know which bins have data.
    pub async fn probe_entropies(&self, robot_id: i64, app: &str) -> Result<Vec<f64>, DbError> {
        let rows: Vec<(f64,)> = sqlx::query_as(
            "SELECT entropy_bits FROM probes WHERE robot_id = ? AND app = ? AND entropy_bits IS NOT NULL \
             ORDER BY t_ms DESC LIMIT 5000",
        )
        .bind(robot_id)
        .bind(app)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    /// Robots with a configuration waiting to be pushed.
    pub async fn pending_robots(&self) -> Result<Vec<String>, DbError> {
        let rows: Vec<(String,)> = sqlx::query_as(
            "SELECT r.name FROM desired_config d JOIN robots r ON r.id = d.robot_id WHERE d.pending = 1 AND r.online = 1",
        )
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    /// Fleet defaults.
    pub async fn fleet_config(&self) -> Result<Option<Desired>, DbError> {
        Ok(sqlx::query_as("SELECT proposal, actor, t_ms, 0 AS pending FROM fleet_config WHERE id = 1")
            .fetch_optional(&self.pool)
            .await?)
    }

    /// Stores fleet defaults.
    pub async fn set_fleet_config(&self, proposal: &str, actor: &str, t_ms: i64) -> Result<(), DbError> {
        sqlx::query(
            "INSERT INTO fleet_config (id, proposal, actor, t_ms) VALUES (1, ?, ?, ?) ON CONFLICT (id) DO UPDATE SET \
             proposal = excluded.proposal, actor = excluded.actor, t_ms = excluded.t_ms",
        )
        .bind(proposal)
        .bind(actor)
        .bind(t_ms)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// The audit in `[from, to)`, for one robot or all, newest first, from before `before`, at
    /// most `limit`.
    pub async fn audit_rows(
        &self,
        robot: Option<&str>,
        (from, to): (i64, i64),
        before: Option<Before>,
        limit: i64,
    ) -> Result<Vec<AuditRow>, DbError> {
        let (bt, bid) = before.map_or((i64::MAX, i64::MAX), |b| (b.t_ms, b.id));
        // The robot's id is looked up once; a name no robot has matches no row.
        Ok(sqlx::query_as(
            "SELECT a.id, r.name AS robot, a.t_ms, a.actor, a.old, a.new, a.outcome, a.detail, a.source, a.claimed_actor \
             FROM config_audit a \
             LEFT JOIN robots r ON r.id = a.robot_id \
             WHERE (?1 IS NULL OR a.robot_id = (SELECT id FROM robots WHERE name = ?1)) \
             AND a.t_ms >= ?2 AND a.t_ms < ?3 AND (a.t_ms, a.id) < (?4, ?5) \
             ORDER BY a.t_ms DESC, a.id DESC LIMIT ?6",
        )
        .bind(robot)
        .bind(from)
        .bind(to)
        .bind(bt)
        .bind(bid)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Every robot's probes at its HS cell (its grid's top frequency and speed, from its info) per
    /// app and environment: robot, app, environment, mean J/m, mean throughput, count. Read from
    /// the probe rollups (`probe_cells`), which pruning does not touch.
    pub async fn hs_probes_by_scene(&self) -> Result<Vec<(String, String, String, f64, f64, i64)>, DbError> {
        Ok(sqlx::query_as(
            "WITH hs AS (SELECT id, name, \
               CASE WHEN json_valid(info_json) THEN json_extract(info_json, '$.freqs_khz[#-1]') END AS f, \
               CASE WHEN json_valid(info_json) THEN json_extract(info_json, '$.speeds_mps[#-1]') END AS v \
               FROM robots WHERE info_json IS NOT NULL) \
             SELECT hs.name, p.app, p.environment, SUM(p.j_per_m_sum) / SUM(p.probes), \
             SUM(p.throughput_sum) / SUM(p.probes), SUM(p.probes) FROM hs \
             JOIN probe_cells p ON p.robot_id = hs.id AND p.freq_khz = hs.f AND ABS(p.speed_mps - hs.v) < 1e-6 \
             WHERE p.probes > 0 GROUP BY 1, 2, 3 ORDER BY 1, 2, 3",
        )
        .fetch_all(&self.pool)
        .await?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn robot_names_are_of_robots_with_a_boot_most_recently_seen_first_and_bounded() {
        let dir = tempfile::tempdir().expect("dir");
        let db = Db::open(&format!("sqlite://{}?mode=rwc", dir.path().join("a.db").display())).await.expect("db");
        let rows = "INSERT INTO robots (id, name, last_seen_ms) VALUES \
                    (1, 'old', 1000), (2, 'never', NULL), (3, 'new', 9000), (4, 'mid', 5000), (5, 'b-tie', 5000), \
                    (6, 'token-only', 9999)";
        sqlx::query(rows).execute(db.pool()).await.expect("robots");
        let boots = "INSERT INTO boots (robot_id, boot, first_ms) VALUES (1, 'a', 0), (2, 'a', 0), (3, 'a', 0), (4, 'a', 0), (5, 'a', 0)";
        sqlx::query(boots).execute(db.pool()).await.expect("boots");
        let names = db.robot_names_by_recency(10).await.expect("names");
        assert_eq!(names, ["new", "b-tie", "mid", "old", "never"], "no stored boot, not known: token-only");
        assert_eq!(db.robot_names_by_recency(2).await.expect("names"), ["new", "b-tie"]);
    }
}

//! The fleet overview in one query: each robot with its newest sample, the energy and distance of
//! its last minute, and of today (from the day rollups). REST (`GET /robots`) and the fleet
//! page are both views of it.

use super::queries::Robot;
use super::{Db, DbError};
use sqlx::FromRow;

/// One robot of the overview; sample fields are `None` when it never sent one, readings also
/// when they were not measured.
#[derive(Debug, Clone, PartialEq, FromRow)]
pub struct OverviewRow {
    #[sqlx(flatten)]
    pub robot: Robot,
    pub t_ms: Option<i64>,
    pub freq_khz: Option<i64>,
    pub speed_target_mps: Option<f64>,
    pub speed_mps: Option<f64>,
    pub cpu_w: Option<f64>,
    pub motor_w: Option<f64>,
    pub base_w: Option<f64>,
    pub throughput_mean: Option<f64>,
    pub entropy_bits: Option<f64>,
    pub controller: Option<String>,
    pub phase: Option<String>,
    pub energy_total_j: Option<f64>,
    pub distance_total_m: Option<f64>,
    /// Energy since `minute_from` and the distance of the samples that measured it.
    pub minute_energy_j: Option<f64>,
    pub minute_energy_distance_m: Option<f64>,
    /// Energy since `day_from` (whole minutes, from the rollups) and its distances.
    pub day_energy_j: Option<f64>,
    pub day_energy_distance_m: Option<f64>,
    pub day_distance_m: Option<f64>,
    /// The desired state, and what the robot confirmed in which boot (for its drift).
    pub desired_expected: Option<String>,
    pub desired_confirmed: Option<String>,
    pub desired_confirmed_boot: Option<String>,
}

/// Which robots an overview holds, in name order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Robots<'a> {
    /// Only the robot of this name.
    pub name: Option<&'a str>,
    /// Only robots whose name sorts after this one (a page's cursor).
    pub after: Option<&'a str>,
    /// At most this many (`None`: all).
    pub limit: Option<i64>,
}

impl Db {
    /// The robots `which` names, each with its newest sample and its energy since `minute_from`
    /// (raw rows, through the (robot, time) index) and of the UTC day `day_from` falls in (the
    /// day rollups: a few rows a robot, found by key for the robots of the page only).
    pub async fn overview(
        &self,
        which: Robots<'_>,
        minute_from: i64,
        day_from: i64,
    ) -> Result<Vec<OverviewRow>, DbError> {
        Ok(sqlx::query_as(
            "SELECT r.id, r.name, r.online, r.last_seen_ms, r.app, r.profile, r.info_json, \
             l.t_ms, l.freq_khz, l.speed_target_mps, l.speed_mps, l.cpu_w, l.motor_w, l.base_w, l.throughput_mean, \
             l.entropy_bits, l.controller, l.phase, l.energy_total_j, l.distance_total_m, \
             (SELECT SUM(energy_j) FROM telemetry WHERE robot_id = r.id AND t_ms >= ?1) AS minute_energy_j, \
             (SELECT SUM(distance_m) FROM telemetry WHERE robot_id = r.id AND t_ms >= ?1 AND energy_j IS NOT NULL) \
               AS minute_energy_distance_m, \
             (SELECT SUM(energy_j) FROM rollup_day WHERE day = ?2 AND robot_id = r.id) AS day_energy_j, \
             (SELECT SUM(energy_distance_m) FROM rollup_day WHERE day = ?2 AND robot_id = r.id) AS day_energy_distance_m, \
             (SELECT SUM(distance_m) FROM rollup_day WHERE day = ?2 AND robot_id = r.id) AS day_distance_m, \
             c.expected AS desired_expected, c.confirmed AS desired_confirmed, \
             c.confirmed_boot AS desired_confirmed_boot \
             FROM robots r \
             LEFT JOIN desired_config c ON c.robot_id = r.id \
             LEFT JOIN telemetry l ON l.robot_id = r.id AND (l.boot_id, l.seq) = \
               (SELECT boot_id, seq FROM telemetry WHERE robot_id = r.id ORDER BY t_ms DESC LIMIT 1) \
             WHERE (?3 IS NULL OR r.name = ?3) AND (?4 IS NULL OR r.name > ?4) ORDER BY r.name LIMIT ?5",
        )
        .bind(minute_from)
        .bind(day_from.div_euclid(86_400_000))
        .bind(which.name)
        .bind(which.after)
        .bind(which.limit.unwrap_or(-1))
        .fetch_all(&self.pool)
        .await?)
    }
}

//! An operator's repair: a robot's telemetry and probes over a time range are moved out of the
//! tables reports read into `ingest_set_aside` (whole, as JSON, with who did it and why), and the
//! rollups of every minute, hour and day they were in are summed again from the rows that are left
//! (and the cumulative ones given the difference),
//! with [`Rollup::add`] as the ingest sums them. One transaction: all of it or none.

use super::rollup::{Inserted, ROLLUP_COLUMNS, Rollup, RollupKey};
use super::writer::WriteTx;
use super::{DbError, seq_from_sql};
use proto::params::ControllerKind;
use proto::vocab::Phase;
use rusqlite::params;
use std::collections::{BTreeSet, HashMap};

/// What a set-aside moved.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct SetAsideCounts {
    pub telemetry: u64,
    pub probes: u64,
    /// Minutes whose rollups were summed again from the rows left.
    pub minutes: u64,
}

/// The telemetry columns a rollup reads, in [`inserted`]'s order.
const ROW: &str = "robot_id, boot_id, seq, t_ms, period_ms, energy_j, distance_m, throughput_mean, throughput_min, \
                   entropy_bits, event_rate, controller, phase";

fn inserted(r: &rusqlite::Row<'_>) -> rusqlite::Result<Inserted> {
    let text = |i: usize| r.get::<_, String>(i);
    Ok(Inserted {
        robot_id: r.get(0)?,
        boot_id: r.get(1)?,
        seq: seq_from_sql(r.get(2)?),
        t_ms: r.get(3)?,
        period_ms: r.get(4)?,
        energy_j: r.get(5)?,
        distance_m: r.get(6)?,
        throughput_mean: r.get(7)?,
        throughput_min: r.get(8)?,
        entropy_bits: r.get(9)?,
        event_rate: r.get(10)?,
        // A name this build does not know was refused at ingest; a stored one always parses.
        controller: text(11)?.parse().unwrap_or(ControllerKind::Frontier),
        phase: text(12)?.parse().unwrap_or(Phase::Starting),
    })
}

impl WriteTx<'_> {
    /// Sets aside `robot_id`'s (named `robot`) telemetry and probes with `from <= t_ms < to`,
    /// noting `note`, at `now_ms`.
    pub fn set_aside_range(
        &self,
        robot_id: i64,
        robot: &str,
        (from, to): (i64, i64),
        note: &str,
        now_ms: i64,
    ) -> Result<SetAsideCounts, DbError> {
        let tx = &self.tx;
        let minutes: BTreeSet<i64> = {
            let mut st = tx
                .prepare("SELECT DISTINCT t_ms / 60000 FROM telemetry WHERE robot_id = ? AND t_ms >= ? AND t_ms < ?")?;
            st.query_map(params![robot_id, from, to], |r| r.get(0))?.collect::<Result<_, _>>()?
        };
        // The app each (minute, controller, phase) was summed under: rows do not carry it.
        let mut apps: HashMap<(i64, String, String), (String, i64)> = HashMap::new();
        {
            let mut st = tx.prepare(
                "SELECT controller, phase, app, samples FROM rollup_minute WHERE robot_id = ? AND minute = ?",
            )?;
            for &m in &minutes {
                let rows = st.query_map(params![robot_id, m], |r| {
                    Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?, r.get::<_, String>(2)?, r.get::<_, i64>(3)?))
                })?;
                for row in rows {
                    let (controller, phase, app, samples) = row?;
                    let e = apps.entry((m, controller, phase)).or_insert((app.clone(), samples));
                    if samples > e.1 {
                        *e = (app, samples);
                    }
                }
            }
        }
        let telemetry = tx.execute(
            "INSERT INTO ingest_set_aside (t_ms, kind, robot, payload, error) \
             SELECT ?1, 'telemetry', ?2, json_object('robot', ?2, 'boot', b.boot, 'seq', t.seq, 't_ms', t.t_ms, \
               'period_ms', t.period_ms, 'freq_khz', t.freq_khz, 'speed_target_mps', t.speed_target_mps, \
               'cpu_w', t.cpu_w, 'motor_w', t.motor_w, 'base_w', t.base_w, 'speed_mps', t.speed_mps, \
               'throughput_mean', t.throughput_mean, 'throughput_min', t.throughput_min, \
               'entropy_bits', t.entropy_bits, 'event_rate', t.event_rate, 'controller', t.controller, \
               'phase', t.phase, 'energy_j', t.energy_j, 'distance_m', t.distance_m, \
               'energy_total_j', t.energy_total_j, 'distance_total_m', t.distance_total_m), ?3 \
             FROM telemetry t JOIN boots b ON b.id = t.boot_id \
             WHERE t.robot_id = ?4 AND t.t_ms >= ?5 AND t.t_ms < ?6",
            params![now_ms, robot, note, robot_id, from, to],
        )?;
        tx.execute("DELETE FROM telemetry WHERE robot_id = ? AND t_ms >= ? AND t_ms < ?", params![robot_id, from, to])?;
        let probes = tx.execute(
            "INSERT INTO ingest_set_aside (t_ms, kind, robot, payload, error) \
             SELECT ?1, 'probe', ?2, json_object('robot', ?2, 'boot', b.boot, 'seq', p.seq, 't_ms', p.t_ms, \
               'app', p.app, 'freq_khz', p.freq_khz, 'speed_mps', p.speed_mps, 'entropy_bits', p.entropy_bits, \
               'j_per_m', p.j_per_m, 'throughput', p.throughput, 'feasible', p.feasible, 'accepted', p.accepted), ?3 \
             FROM probes p JOIN boots b ON b.id = p.boot_id \
             WHERE p.robot_id = ?4 AND p.t_ms >= ?5 AND p.t_ms < ?6",
            params![now_ms, robot, note, robot_id, from, to],
        )?;
        // Their part of the probe rollups goes with them.
        let (lo, hi) = super::queries::ENV_BOUNDS;
        tx.execute(
            "INSERT INTO probe_cells (robot_id, app, freq_khz, speed_mps, environment, probes, j_per_m_sum, throughput_sum) \
             SELECT robot_id, app, freq_khz, speed_mps, \
             CASE WHEN entropy_bits < ?4 THEN 'low' WHEN entropy_bits < ?5 THEN 'medium' ELSE 'high' END, \
             -COUNT(*), -SUM(j_per_m), -SUM(throughput) FROM probes \
             WHERE robot_id = ?1 AND t_ms >= ?2 AND t_ms < ?3 \
             AND entropy_bits IS NOT NULL AND j_per_m IS NOT NULL AND throughput IS NOT NULL \
             GROUP BY 1, 2, 3, 4, 5 ORDER BY 1, 2, 3, 4, 5 \
             ON CONFLICT DO UPDATE SET probes = probes + excluded.probes, \
             j_per_m_sum = j_per_m_sum + excluded.j_per_m_sum, throughput_sum = throughput_sum + excluded.throughput_sum",
            params![robot_id, from, to, lo, hi],
        )?;
        tx.execute("DELETE FROM probe_cells WHERE robot_id = ? AND probes <= 0", [robot_id])?;
        tx.execute("DELETE FROM probes WHERE robot_id = ? AND t_ms >= ? AND t_ms < ?", params![robot_id, from, to])?;
        self.resum(robot_id, &minutes, &apps)?;
        Ok(SetAsideCounts { telemetry: telemetry as u64, probes: probes as u64, minutes: minutes.len() as u64 })
    }

    /// Audits a set-aside: who, when, the range and what it moved.
    pub fn audit_set_aside(
        &self,
        robot_id: i64,
        actor: &str,
        now_ms: i64,
        (from, to): (i64, i64),
        counts: &SetAsideCounts,
        reason: &str,
    ) -> Result<(), DbError> {
        let new = serde_json::json!({ "from_ms": from, "to_ms": to, "reason": reason, "moved": counts }).to_string();
        let detail = format!(
            "set aside {} telemetry rows and {} probes of [{from}, {to}): {reason}",
            counts.telemetry, counts.probes
        );
        self.tx.execute(
            "INSERT INTO config_audit (robot_id, t_ms, actor, old, new, outcome, detail, source) \
             VALUES (?, ?, ?, NULL, ?, ?, ?, ?)",
            params![
                robot_id,
                now_ms,
                actor,
                new,
                super::config::AuditOutcome::SetAside.as_str(),
                detail,
                super::config::AuditSource::Server.as_str()
            ],
        )?;
        Ok(())
    }

    /// Sums `minutes` of `robot_id` again from the telemetry rows left, and the hours they are in
    /// from their minutes.
    fn resum(
        &self,
        robot_id: i64,
        minutes: &BTreeSet<i64>,
        apps: &HashMap<(i64, String, String), (String, i64)>,
    ) -> Result<(), DbError> {
        let tx = &self.tx;
        let mut sums: HashMap<RollupKey, Rollup> = HashMap::new();
        // What the minutes held, as stored, so the cumulative rollups can be given the change.
        let mut before: HashMap<(i64, [String; 4]), Rollup> = HashMap::new();
        {
            let cols = ROLLUP_COLUMNS.join(", ");
            let mut old = tx.prepare(&format!(
                "SELECT app, controller, phase, environment, {cols} FROM rollup_minute WHERE robot_id = ? AND minute = ?"
            ))?;
            for &m in minutes {
                let rows = old.query_map(params![robot_id, m], |r| {
                    let text = |i: usize| r.get::<_, String>(i);
                    Ok(((m, [text(0)?, text(1)?, text(2)?, text(3)?]), Rollup::read(r, 4)?))
                })?;
                for row in rows {
                    let (key, r) = row?;
                    before.entry(key).or_default().merge(&r);
                }
            }
        }
        {
            let mut delete = tx.prepare("DELETE FROM rollup_minute WHERE robot_id = ? AND minute = ?")?;
            let mut rows =
                tx.prepare(&format!("SELECT {ROW} FROM telemetry WHERE robot_id = ? AND t_ms >= ? AND t_ms < ?"))?;
            for &m in minutes {
                delete.execute(params![robot_id, m])?;
                for row in rows.query_map(params![robot_id, m * 60_000, (m + 1) * 60_000], inserted)? {
                    let row = row?;
                    let key = (m, row.controller.as_str().to_owned(), row.phase.as_str().to_owned());
                    let app = apps.get(&key).map_or("unknown", |(a, _)| a.as_str());
                    sums.entry(RollupKey::minute_of(&row, app)).or_default().add(&row);
                }
            }
        }
        let mut st = tx.prepare_cached(&self.rollup_sql[0])?;
        for (key, sum) in &sums {
            st.execute(rusqlite::params_from_iter(sum.row(key)))?;
        }
        // Each minute's change, new less old (a minute left empty: all of it taken away).
        let mut change = before.into_iter().map(|(k, r)| (k, Rollup::default().less(&r))).collect::<HashMap<_, _>>();
        for (k, r) in &sums {
            let names = [
                k.app.clone(),
                k.controller.as_str().to_owned(),
                k.phase.as_str().to_owned(),
                k.environment.as_str().to_owned(),
            ];
            change.entry((k.bucket, names)).or_default().merge(r);
        }
        change.retain(|_, r| *r != Rollup::default());
        // A minute that held an absurd or non-finite sum left its mark on every later cumulative
        // row (a difference cannot take back an infinity, nor the digits 1e300 swamped): those
        // are summed again from the minutes instead.
        if change.values().all(Rollup::mendable) {
            super::cumulative::add_all(
                tx,
                change.iter().map(|((m, [a, c, p, e]), r)| {
                    ((robot_id, [a.as_str(), c.as_str(), p.as_str(), e.as_str()], *m), r)
                }),
            )?;
        } else if let Some(&first) = minutes.first() {
            super::cumulative::rebuild(tx, robot_id, first)?;
        }
        // Each hour anew from all of its minutes: an hour is the sum of its minutes, column by
        // column (what `Rollup::merge` does), whatever they hold (rows summed before phases were
        // recorded included).
        let columns = ROLLUP_COLUMNS.join(", ");
        let sums_of = ROLLUP_COLUMNS.map(|c| format!("SUM({c})")).join(", ");
        // Then each day from all of its hours, the same way.
        let mut buckets = minutes.clone();
        for (table, key, finer, finer_key, per) in
            [("rollup_hour", "hour", "rollup_minute", "minute", 60), ("rollup_day", "day", "rollup_hour", "hour", 24)]
        {
            buckets = buckets.iter().map(|b| b.div_euclid(per)).collect();
            let mut delete = tx.prepare(&format!("DELETE FROM {table} WHERE robot_id = ? AND {key} = ?"))?;
            let mut insert = tx.prepare(&format!(
                "INSERT INTO {table} ({key}, robot_id, app, controller, phase, environment, {columns}) \
                 SELECT ?1, robot_id, app, controller, phase, environment, {sums_of} FROM {finer} \
                 WHERE robot_id = ?2 AND {finer_key} >= ?1 * {per} AND {finer_key} < (?1 + 1) * {per} \
                 GROUP BY robot_id, app, controller, phase, environment"
            ))?;
            for &b in &buckets {
                delete.execute(params![robot_id, b])?;
                insert.execute(params![b, robot_id])?;
            }
        }
        // And the fleet's sums of those days, and the robot's weights of them, from their day
        // rollups.
        super::day_weights::sum_again(tx, robot_id, buckets.iter().copied())?;
        super::fleet_day::sum_again(tx, buckets)?;
        Ok(())
    }
}

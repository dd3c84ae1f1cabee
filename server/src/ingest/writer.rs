//! The single writer: one thread owns the database writes (its own connection), so robot and boot
//! ids are assigned without races and batches stay large under load. A batch is one transaction;
//! whether a sample counts is what SQLite stored (the rows `insert_telemetry` returns), so the
//! rollups equal the rows.

use super::Item;
use super::gaps::Gaps;
use super::stats::Stats;
use crate::db::rollup::Inserted;
use crate::db::writer::{WriteConn, WriteTx};
use crate::db::{Db, DbError};
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// What the writer remembers between batches: ids (a cache of what the database holds) and the
/// gaps of each robot's newest boot (for counters only).
#[derive(Debug)]
pub struct BatchWriter {
    conn: WriteConn,
    apps: HashMap<i64, String>,
    robots: HashMap<String, i64>,
    boots: HashMap<(i64, String), i64>,
    /// robot id -> (boot id, its gaps): only the newest boot of each robot.
    gaps: HashMap<i64, (i64, Gaps)>,
}

/// What one committed batch stored.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Committed {
    pub telemetry: Vec<Inserted>,
    /// Telemetry samples in the batch already stored (a recovered or repeated sample).
    pub duplicates: u64,
}

impl BatchWriter {
    /// A writer on `db` (its own connection to the same file), with the robots' apps loaded.
    pub fn new(db: &Db) -> Result<Self, DbError> {
        let conn = WriteConn::open(db)?;
        let apps = conn.robot_apps()?;
        Ok(Self { conn, apps, robots: HashMap::new(), boots: HashMap::new(), gaps: HashMap::new() })
    }
}

/// Ids cached across batches: robots by name, boots by (robot, boot), and each robot's newest boot
/// with its gaps.
#[derive(Debug)]
struct Ids<'a> {
    robots: &'a mut HashMap<String, i64>,
    boots: &'a mut HashMap<(i64, String), i64>,
    gaps: &'a mut HashMap<i64, (i64, Gaps)>,
}

impl Ids<'_> {
    fn robot_id(&mut self, w: &WriteTx<'_>, name: &str) -> Result<i64, DbError> {
        if let Some(&id) = self.robots.get(name) {
            return Ok(id);
        }
        let id = w.robot_id(name)?;
        self.robots.insert(name.to_owned(), id);
        Ok(id)
    }

    fn boot_id(&mut self, w: &WriteTx<'_>, robot: i64, boot: &str, t_ms: i64) -> Result<i64, DbError> {
        if let Some(&id) = self.boots.get(&(robot, boot.to_owned())) {
            return Ok(id);
        }
        let (id, max) = w.boot_id(robot, boot, t_ms)?;
        self.boots.insert((robot, boot.to_owned()), id);
        // A new boot of a robot replaces the gaps of its previous one; an older boot seen again
        // (recovered from a cache) is not tracked.
        if self.gaps.get(&robot).is_none_or(|(b, _)| *b < id) {
            self.gaps.insert(robot, (id, Gaps::starting_at(max.map(|m| m as u64))));
        }
        Ok(id)
    }
}

impl BatchWriter {
    /// Writes `batch` in one transaction. On error nothing of it is stored and the writer's memory
    /// is as before, apart from ids (which are only a cache), so the batch can be retried.
    pub fn write(&mut self, batch: &[Item]) -> Result<Committed, DbError> {
        let result = self.try_write(batch);
        if result.is_err() {
            // Ids cached during a rolled-back transaction may name rows that do not exist.
            self.robots.clear();
            self.boots.clear();
            self.gaps.clear();
        }
        result
    }

    fn try_write(&mut self, batch: &[Item]) -> Result<Committed, DbError> {
        let w = self.conn.transaction()?;
        let mut ids = Ids { robots: &mut self.robots, boots: &mut self.boots, gaps: &mut self.gaps };
        let mut rows = Vec::new();
        let mut last_seen: HashMap<i64, i64> = HashMap::new();
        for item in batch {
            match item {
                Item::Telemetry(t) => {
                    let r = ids.robot_id(&w, &t.robot)?;
                    let b = ids.boot_id(&w, r, &t.boot, t.t_ms)?;
                    rows.push((r, b, t));
                    let seen = last_seen.entry(r).or_insert(t.t_ms);
                    *seen = (*seen).max(t.t_ms);
                }
                Item::Probe(p) => {
                    let r = ids.robot_id(&w, &p.robot)?;
                    let b = ids.boot_id(&w, r, &p.boot, p.t_ms)?;
                    w.insert_probe(r, b, p)?;
                }
                Item::Event(e) => {
                    let r = ids.robot_id(&w, &e.robot)?;
                    let b = ids.boot_id(&w, r, &e.boot, e.t_ms)?;
                    w.insert_event(r, b, e)?;
                }
                Item::Info(i, json) => {
                    let r = ids.robot_id(&w, &i.robot)?;
                    ids.boot_id(&w, r, &i.boot, i.t_ms)?;
                    w.set_info(r, json, &i.app, &i.profile)?;
                }
                Item::Presence { robot, online, t_ms } => {
                    let r = ids.robot_id(&w, robot)?;
                    w.set_presence(r, *online, *t_ms)?;
                }
            }
        }
        // Sorted by key, which keeps the B-tree writes local.
        rows.sort_unstable_by_key(|(r, b, t)| (*r, *b, t.seq));
        // The app a sample is rolled up under is its robot's app as of this batch's info.
        let mut apps = self.apps.clone();
        for item in batch {
            if let Item::Info(i, _) = item
                && let Some(&r) = ids.robots.get(&i.robot)
            {
                apps.insert(r, i.app.clone());
            }
        }
        let inserted = w.insert_telemetry(&rows, |r| apps.get(&r).cloned().unwrap_or_else(|| "unknown".into()))?;
        let seen: Vec<(i64, i64)> = last_seen.into_iter().collect();
        w.touch(&seen)?;
        w.commit()?;
        self.apps = apps;
        Ok(Committed { duplicates: (rows.len() - inserted.len()) as u64, telemetry: inserted })
    }

    /// Updates the counters after a commit: stored, duplicates, gaps, latency, the newest sample.
    pub fn count(&mut self, batch: &[Item], committed: &Committed, stats: &Stats) {
        let committed_at = proto::clock::now_ms();
        stats.batches.fetch_add(1, Ordering::Relaxed);
        stats.stored.fetch_add(committed.telemetry.len() as u64, Ordering::Relaxed);
        stats.duplicates.fetch_add(committed.duplicates, Ordering::Relaxed);
        let names: HashMap<i64, &str> = self.robots.iter().map(|(n, id)| (*id, n.as_str())).collect();
        let mut per_robot: HashMap<i64, super::stats::Delta> = HashMap::new();
        for row in &committed.telemetry {
            stats.latency.record(committed_at - row.t_ms);
            let d = per_robot.entry(row.robot_id).or_default();
            d.stored += 1;
            d.energy_j += row.energy_j.unwrap_or(0.0);
            d.distance_m += row.distance_m;
            if let Some((boot, gaps)) = self.gaps.get_mut(&row.robot_id)
                && *boot == row.boot_id
            {
                let ch = gaps.stored(row.seq as u64);
                d.gaps_opened += ch.opened;
                d.gaps_open = Some(gaps.open());
            }
        }
        let boots: HashMap<i64, &str> = self.boots.iter().map(|((_, name), id)| (*id, name.as_str())).collect();
        for row in &committed.telemetry {
            let d = per_robot.entry(row.robot_id).or_default();
            if d.last.as_ref().is_none_or(|(b, s, _)| (row.boot_id, row.seq) >= (*b, *s)) {
                d.last = Some((row.boot_id, row.seq, boots.get(&row.boot_id).copied().unwrap_or("?").to_owned()));
            }
        }
        for (robot_id, delta) in per_robot {
            if let Some(name) = names.get(&robot_id) {
                stats.apply(name, delta);
            }
        }
        stats.note_latest(batch);
    }
}

/// Options of the loop.
#[derive(Debug, Clone)]
pub struct LoopOptions {
    pub batch_max: usize,
    pub batch_age: Duration,
}

/// Takes batches from the queue and writes them until the queue closes and is empty. Runs on its
/// own thread: the writer never waits for an async runtime that publishers or HTTP may keep busy.
pub fn write_loop(mut writer: BatchWriter, rx: flume::Receiver<Item>, stats: std::sync::Arc<Stats>, opts: LoopOptions) {
    let mut batch = Vec::with_capacity(opts.batch_max);
    while let Ok(first) = rx.recv() {
        batch.push(first);
        if rx.is_empty() && !opts.batch_age.is_zero() {
            std::thread::sleep(opts.batch_age);
        }
        batch.extend(rx.try_iter().take(opts.batch_max.saturating_sub(1)));
        // A failed batch is retried (the database may be busy); it is never dropped silently.
        let mut attempt = 0;
        let started = Instant::now();
        loop {
            match writer.write(&batch) {
                Ok(committed) => {
                    writer.count(&batch, &committed, &stats);
                    tracing::debug!(
                        rows = batch.len(),
                        ms = started.elapsed().as_millis() as u64,
                        queued = rx.len(),
                        "batch written"
                    );
                    break;
                }
                Err(e) => {
                    stats.write_errors.fetch_add(1, Ordering::Relaxed);
                    attempt += 1;
                    tracing::error!(error = %e, attempt, rows = batch.len(), "batch not written, retrying");
                    std::thread::sleep(Duration::from_millis(100 * attempt.min(50)));
                }
            }
        }
        batch.clear();
    }
}

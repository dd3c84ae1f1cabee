//! The single writer: one thread owns the database writes (its own connection), so robot and boot
//! ids are assigned without races and batches stay large under load. A batch is one transaction;
//! whether a sample counts is what SQLite stored (the rows `insert_telemetry` returns), so the
//! rollups equal the rows.

use super::Item;
use super::gaps::Gaps;
use super::stats::Stats;
use crate::db::retention::PruneWrite;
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
    /// boot id -> the highest sequence stored before this writer first saw it.
    boot_max: HashMap<i64, Option<u64>>,
    /// robot id -> (boot id, its gaps): only the newest boot of each robot.
    gaps: HashMap<i64, (i64, Gaps)>,
}

/// Boots remembered by id before the cache is emptied (it is only a cache: a boot seen again is
/// looked up), so a peer minting boot ids cannot grow the writer's memory.
const BOOT_CACHE: usize = 65_536;

/// What one committed batch stored.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Committed {
    pub telemetry: Vec<Inserted>,
    /// Telemetry samples in the batch already stored (a recovered or repeated sample), or older
    /// than the telemetry horizon (they may have been stored and pruned).
    pub duplicates: u64,
}

impl BatchWriter {
    /// A writer on `db` (its own connection to the same file), with the robots' apps loaded.
    pub fn new(db: &Db) -> Result<Self, DbError> {
        let conn = WriteConn::open(db)?;
        let apps = conn.robot_apps()?;
        Ok(Self {
            conn,
            apps,
            robots: HashMap::new(),
            boots: HashMap::new(),
            boot_max: HashMap::new(),
            gaps: HashMap::new(),
        })
    }

    /// Writes one statement of pruning's, in a transaction of its own.
    pub fn prune(&mut self, write: PruneWrite) {
        write.write(&mut self.conn);
    }

    /// Caps the database at `bytes` for this writer (see [`WriteConn::limit_size`]).
    pub fn limit_size(&self, bytes: u64) -> Result<(), DbError> {
        self.conn.limit_size(bytes)
    }

    /// Keeps `item`, which cannot be stored because of what it holds, with the reason.
    pub fn set_aside(&mut self, item: &Item, error: &DbError, t_ms: i64) -> Result<(), DbError> {
        let (kind, robot, payload) = describe(item);
        self.conn.set_aside(kind, robot, &payload, &error.to_string(), t_ms)
    }
}

/// An item as the set-aside table keeps it: its kind, its robot and its wire form.
fn describe(item: &Item) -> (&'static str, &str, String) {
    use proto::wire::encode;
    let text = |v: Vec<u8>| String::from_utf8(v).unwrap_or_default();
    match item {
        Item::Telemetry(t) => ("telemetry", &t.robot, text(encode(t))),
        Item::Probe(p) => ("probe", &p.robot, text(encode(p))),
        Item::Event(e) => ("event", &e.robot, text(encode(e))),
        Item::Info(i, json) => ("info", &i.robot, json.clone()),
        Item::Presence { robot, online, t_ms } => {
            ("presence", robot, serde_json::json!({ "robot": robot, "online": online, "t_ms": t_ms }).to_string())
        }
    }
}

/// Ids cached across batches: robots by name, boots by (robot, boot) with the highest sequence
/// stored before.
#[derive(Debug)]
struct Ids<'a> {
    robots: &'a mut HashMap<String, i64>,
    boots: &'a mut HashMap<(i64, String), i64>,
    boot_max: &'a mut HashMap<i64, Option<u64>>,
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
        if self.boots.len() >= BOOT_CACHE {
            self.boots.clear();
            self.boot_max.clear();
        }
        self.boots.insert((robot, boot.to_owned()), id);
        self.boot_max.entry(id).or_insert(max);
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
            self.boot_max.clear();
            self.gaps.clear();
        }
        result
    }

    fn try_write(&mut self, batch: &[Item]) -> Result<Committed, DbError> {
        let w = self.conn.transaction()?;
        let mut ids = Ids { robots: &mut self.robots, boots: &mut self.boots, boot_max: &mut self.boot_max };
        let mut rows = Vec::new();
        let mut rows_refused = 0u64;
        let mut last_seen: HashMap<i64, i64> = HashMap::new();
        // Rows older than a horizon may have been stored and pruned: taken again, a sample would
        // be summed twice. They count as duplicates.
        let horizons = w.horizons()?;
        let kept = |t_ms: i64, horizon: Option<i64>| horizon.is_none_or(|h| t_ms >= h);
        for item in batch {
            match item {
                Item::Telemetry(t) if !kept(t.t_ms, horizons.telemetry) => rows_refused += 1,
                Item::Probe(p) if !kept(p.t_ms, horizons.events) => {}
                Item::Event(e) if !kept(e.t_ms, horizons.events) => {}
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
        Ok(Committed { duplicates: (rows.len() - inserted.len()) as u64 + rows_refused, telemetry: inserted })
    }

    /// Updates the counters after a commit: stored, duplicates, gaps, latency, the newest sample.
    pub fn count(&mut self, batch: &[Item], committed: &Committed, stats: &Stats) {
        let committed_at = stats.now_ms();
        stats.note_latest(batch);
        let names: HashMap<i64, &str> = self.robots.iter().map(|(n, id)| (*id, n.as_str())).collect();
        let mut per_robot: HashMap<i64, super::stats::Delta> = HashMap::new();
        for row in &committed.telemetry {
            stats.latency.record(committed_at - row.t_ms);
            let d = per_robot.entry(row.robot_id).or_default();
            d.stored += 1;
            d.energy_j += row.energy_j.unwrap_or(0.0);
            d.distance_m += row.distance_m;
            // Rows come sorted by (robot, boot, seq). A newer boot of a robot replaces the gaps of
            // its previous one; an older boot seen again (recovered from a cache) is not tracked.
            let start = || Gaps::starting_at(self.boot_max.get(&row.boot_id).copied().flatten());
            let tracked = self.gaps.entry(row.robot_id).or_insert_with(|| (row.boot_id, start()));
            if row.boot_id > tracked.0 {
                *tracked = (row.boot_id, start());
            }
            if let Some((boot, gaps)) = self.gaps.get_mut(&row.robot_id)
                && *boot == row.boot_id
            {
                let ch = gaps.stored(row.seq);
                d.gaps_opened = d.gaps_opened.saturating_add(ch.opened);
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
        // The totals last: whoever sees `stored` move sees the robots' counters and newest
        // samples of the same rows.
        stats.batches.fetch_add(1, Ordering::Relaxed);
        stats.duplicates.fetch_add(committed.duplicates, Ordering::Relaxed);
        stats.stored.fetch_add(committed.telemetry.len() as u64, Ordering::Release);
    }
}

/// Options of the loop.
#[derive(Debug, Clone)]
pub struct LoopOptions {
    pub batch_max: usize,
    pub batch_age: Duration,
}

/// Queued messages above which pruning's writes wait (a hundredth of a second of 1,000 robots at
/// 10 Hz), and for how long at most: pruning never waits for ever behind an ingest that cannot
/// catch up.
pub const YIELD_BACKLOG: usize = 100;
pub const YIELD_AT_MOST: Duration = Duration::from_secs(1);

/// What the writer takes next.
#[expect(clippy::large_enum_variant, reason = "one value at a time, on the loop's stack")]
enum Next {
    Item(Item),
    Prune(PruneWrite),
    /// Pruning's lane closed (nothing prunes through this writer any more).
    NoPruning,
    Closed,
}

/// Takes batches from the queue and writes them until the queue closes and is empty; between
/// batches, pruning's writes from `prunes`, once the queue is short (see [`YIELD_BACKLOG`]). Runs on
/// its own thread: the writer never waits for an async runtime that publishers or HTTP may keep
/// busy.
pub fn write_loop(
    mut writer: BatchWriter,
    rx: flume::Receiver<Item>,
    prunes: flume::Receiver<PruneWrite>,
    stats: std::sync::Arc<Stats>,
    opts: LoopOptions,
) {
    let mut batch = Vec::with_capacity(opts.batch_max);
    let mut prunes = Some(prunes);
    let mut pending: Option<PruneWrite> = None;
    loop {
        if pending.is_none() {
            pending = prunes.as_ref().and_then(|p| p.try_recv().ok());
        }
        if let Some(mut write) = pending.take() {
            if rx.len() <= YIELD_BACKLOG || write.waited() >= YIELD_AT_MOST {
                writer.prune(write);
                continue;
            }
            write.defer();
            pending = Some(write);
        }
        // With a write of pruning's held back, the queue is long: the next batch at once.
        let next = match (&pending, &prunes) {
            (None, Some(lane)) => flume::Selector::new()
                .recv(&rx, |r| r.map_or(Next::Closed, Next::Item))
                .recv(lane, |r| r.map_or(Next::NoPruning, Next::Prune))
                .wait(),
            _ => rx.recv().map_or(Next::Closed, Next::Item),
        };
        let first = match next {
            Next::Item(item) => item,
            Next::Prune(write) => {
                pending = Some(write);
                continue;
            }
            Next::NoPruning => {
                prunes = None;
                continue;
            }
            Next::Closed => break,
        };
        batch.push(first);
        if rx.is_empty() && !opts.batch_age.is_zero() {
            std::thread::sleep(opts.batch_age);
        }
        batch.extend(rx.try_iter().take(opts.batch_max.saturating_sub(1)));
        let started = Instant::now();
        match write_retrying(&mut writer, &batch, &stats) {
            Ok(()) => tracing::debug!(
                rows = batch.len(),
                ms = started.elapsed().as_millis() as u64,
                queued = rx.len(),
                "batch written"
            ),
            // Something in the batch cannot be stored: each item on its own, so the rest is
            // stored and only what fails by itself is set aside.
            Err(e) => {
                tracing::warn!(error = %e, rows = batch.len(), "a batch holds what cannot be stored: writing it item by item");
                for item in &batch {
                    if let Err(e) = write_retrying(&mut writer, std::slice::from_ref(item), &stats) {
                        set_aside(&mut writer, item, &e, &stats);
                    }
                }
            }
        }
        batch.clear();
    }
}

/// Writes `batch`, retrying while the database fails (busy, full, I/O: never dropped, and
/// `/readyz` says why meanwhile); returns the error when it comes from the data itself.
fn write_retrying(writer: &mut BatchWriter, batch: &[Item], stats: &Stats) -> Result<(), DbError> {
    let mut attempt: u64 = 0;
    loop {
        match writer.write(batch) {
            Ok(committed) => {
                writer.count(batch, &committed, stats);
                stats.writer_recovered();
                return Ok(());
            }
            Err(e) => {
                stats.write_errors.fetch_add(1, Ordering::Relaxed);
                if e.is_data_error() {
                    return Err(e);
                }
                attempt += 1;
                stats.writer_failing(&e.to_string());
                tracing::error!(error = %e, attempt, rows = batch.len(), "batch not written, retrying");
                std::thread::sleep(Duration::from_millis(100 * attempt.min(50)));
            }
        }
    }
}

fn set_aside(writer: &mut BatchWriter, item: &Item, error: &DbError, stats: &Stats) {
    let mut attempt: u64 = 0;
    loop {
        match writer.set_aside(item, error, stats.now_ms()) {
            Ok(()) => {
                stats.set_aside.fetch_add(1, Ordering::Relaxed);
                tracing::error!(%error, "a message that cannot be stored was set aside (see /api/v1/ingest)");
                return;
            }
            Err(e) => {
                attempt += 1;
                stats.writer_failing(&e.to_string());
                tracing::error!(error = %e, attempt, "could not set a message aside, retrying");
                std::thread::sleep(Duration::from_millis(100 * attempt.min(50)));
            }
        }
    }
}

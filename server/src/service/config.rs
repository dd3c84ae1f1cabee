//! Remote configuration as one state machine per robot: validate the whole change, push it, then
//! store the desired configuration with its new version, what the robot confirmed and the audit row
//! in one transaction; every step for one robot under that robot's lock, so concurrent changes
//! apply one at a time and the audit's `old` is always the configuration the change replaced.
//!
//! The desired state is a whole configuration (`expected`), as a Kubernetes spec is: what the
//! robot must run once the operator's change is in force. What it reports instead is drift, and
//! an answer is checked against it, not believed. The reconciler shares the same steps: it gives
//! robots that join the fleet defaults, finds drift (a robot that rebooted without its settings)
//! and re-applies the desired state, and pushes what is pending to robots that are online,
//! concurrently, each failure audited and backed off.

use super::Fleet;
use crate::db::DbError;
use crate::db::config::{AuditOutcome, AuditRecord, ConfigRow, DesiredRecord};
use crate::db::queries::Robot;
use futures::StreamExt;
use proto::grid::Grid;
use proto::params::{ControlParams, ControllerKind, ParamError, ParamsInput};
use proto::units::{Khz, MetresPerSecond};
use proto::wire::{ConfigProposal, ConfigReply, ConfigWire, Info, SCHEMA_VERSION};
use std::collections::HashMap;
use std::sync::Mutex;
use std::time::Duration;

/// One refused field.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldProblem {
    pub field: String,
    pub message: String,
}

/// Why a change did not apply.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("no robot {0:?}")]
    UnknownRobot(String),
    #[error("the robot has not reported its grid yet")]
    NoGrid,
    #[error("invalid configuration")]
    Invalid(Vec<FieldProblem>),
    #[error("the configuration is at version {current}, not {expected}: read it again")]
    Stale { expected: i64, current: i64 },
    #[error("the robot refused {field}: {reason}")]
    Rejected { field: String, reason: String },
    #[error("the robot's reported configuration is unusable: {0}")]
    Reported(String),
    #[error(transparent)]
    Db(#[from] DbError),
}

/// A change that was accepted.
#[derive(Debug, Clone, PartialEq)]
pub enum ChangeOutcome {
    /// The robot confirmed, and runs what was asked; the configuration now in force.
    Applied { config: ConfigWire, version: i64 },
    /// The robot is offline or did not answer; kept, and pushed by the reconciler until it
    /// answers. `detail` says which.
    Pending { version: i64, detail: String },
    /// The robot answered "applied" but runs other values (`fields`): kept as pending and
    /// pushed again; `config` is what it says it runs.
    Drift { version: i64, config: ConfigWire, fields: Vec<&'static str>, detail: String },
}

/// A robot's configuration as the API shows it: desired beside reported, and where they differ.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct ConfigView {
    pub robot: String,
    /// What the robot runs as the server knows it: its answer to the last push, or its info
    /// since it rebooted.
    #[schema(value_type = Option<Object>)]
    pub reported: Option<ConfigWire>,
    /// What an operator asked for last (a proposal: the fields they set).
    #[schema(value_type = Option<Object>)]
    pub desired: Option<serde_json::Value>,
    /// The whole configuration the robot must run: the desired state.
    #[schema(value_type = Option<Object>)]
    pub expected: Option<ConfigWire>,
    /// Fields on which `reported` differs from `expected` (empty: in force, or nothing desired).
    pub drift: Vec<&'static str>,
    /// Asked for and not yet confirmed (the robot is offline, did not answer, or drifted).
    pub pending: bool,
    pub desired_by: Option<String>,
    pub desired_at_ms: Option<i64>,
    /// +1 per accepted change; also the `ETag` header, to send back as `If-Match`.
    pub version: i64,
}

/// Longest wait between two pushes of a pending change to a robot that does not answer.
const MAX_BACKOFF: Duration = Duration::from_secs(60);
/// The audit's actor for what the reconciler does by itself.
pub const RECONCILER: &str = "reconciler";
/// Robots pushed to at once by the reconciler.
const PUSH_CONCURRENCY: usize = 32;

/// When the reconciler may next try each robot (robot id -> (failures, not before ms)), and what
/// it already said of each, so that a robot that keeps refusing or keeps answering with other
/// values is retried without an audit row per attempt. Bounded by the robots (rows) there are.
#[derive(Debug, Default)]
pub struct Backoff {
    next: Mutex<HashMap<i64, (u32, i64)>>,
    /// Robot id -> the desired state (and boot) it refused: not re-applied until either changes.
    refused: Mutex<HashMap<i64, String>>,
    /// Robot id -> the last (desired, reported) pair audited as drift.
    drift: Mutex<HashMap<i64, String>>,
}

fn locked<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Backoff {
    fn refuse(&self, robot_id: i64, what: String) {
        locked(&self.refused).insert(robot_id, what);
    }

    fn was_refused(&self, robot_id: i64, what: &str) -> bool {
        locked(&self.refused).get(&robot_id).is_some_and(|w| w == what)
    }

    /// Whether this drift is new for the robot (and remembers it).
    fn new_drift(&self, robot_id: i64, what: String) -> bool {
        locked(&self.drift).insert(robot_id, what.clone()).as_ref() != Some(&what)
    }

    fn ready(&self, robot_id: i64, now: i64) -> bool {
        self.map().get(&robot_id).is_none_or(|(_, t)| *t <= now)
    }

    fn failed(&self, robot_id: i64, now: i64) -> u32 {
        let mut map = self.map();
        let e = map.entry(robot_id).or_insert((0, now));
        e.0 += 1;
        let wait = Duration::from_secs(1 << e.0.min(6)).min(MAX_BACKOFF);
        e.1 = now + wait.as_millis() as i64;
        e.0
    }

    fn settled(&self, robot_id: i64) {
        self.map().remove(&robot_id);
        locked(&self.drift).remove(&robot_id);
    }

    fn map(&self) -> std::sync::MutexGuard<'_, HashMap<i64, (u32, i64)>> {
        self.next.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

fn info_of(r: &Robot) -> Option<Info> {
    r.info_json.as_deref().and_then(|j| serde_json::from_str(j).ok())
}

/// The configuration in force as the server knows it: what the robot confirmed to a push, unless
/// it has restarted since (another boot), then what its info reports.
fn in_force(info: &Info, row: Option<&ConfigRow>) -> ConfigWire {
    running(info, row.and_then(|c| c.confirmed.as_deref()), row.and_then(|c| c.confirmed_boot.as_deref()))
}

/// [`in_force`] from the stored columns: the confirmed configuration if it is of this boot.
fn running(info: &Info, confirmed: Option<&str>, confirmed_boot: Option<&str>) -> ConfigWire {
    confirmed
        .filter(|_| confirmed_boot == Some(info.boot.as_str()))
        .and_then(|j| serde_json::from_str(j).ok())
        .unwrap_or_else(|| info.config.clone())
}

/// The fields on which a robot (its `info` and what it confirmed) runs other values than its
/// desired state `expected` (stored JSON); none without a desired state.
pub(crate) fn drift(
    info: &Info,
    expected: Option<&str>,
    confirmed: Option<&str>,
    confirmed_boot: Option<&str>,
) -> Vec<&'static str> {
    match expected.and_then(|j| serde_json::from_str::<ConfigWire>(j).ok()) {
        Some(e) => e.differing(&running(info, confirmed, confirmed_boot)),
        None => Vec::new(),
    }
}

/// The desired state as stored, when there is one (rows from before it was stored have none).
fn expected_of(row: Option<&ConfigRow>) -> Option<ConfigWire> {
    row.and_then(|c| c.expected.as_deref()).and_then(|j| serde_json::from_str(j).ok())
}

/// The whole configuration `input` leads to from `base` on `grid` (none when it does not apply).
fn after(base: &ConfigWire, input: &ParamsInput, grid: &Grid) -> Option<ConfigWire> {
    let next = base.to_params(grid).ok()?.with(input, grid).ok()?;
    Some(ConfigWire::from_params(&next, grid))
}

/// Every value of `c` as a change, its controller included: pushed, it makes a robot run `c`
/// whatever it ran before (a survey is a command, never a desired controller).
fn whole(c: &ConfigWire) -> ParamsInput {
    let controller = (c.controller != ControllerKind::Survey).then(|| c.controller.as_str().to_owned());
    ParamsInput { controller, ..c.to_input() }
}

/// What a refusal is remembered by: the desired state and the boot that refused it.
fn refusal(expected: &ConfigWire, info: &Info) -> String {
    format!("{}|{}", info.boot, json(expected))
}

/// The values of `c` named in `names` as a change (the controller too when named).
fn only(c: &ConfigWire, names: &[&str]) -> ParamsInput {
    let serde_json::Value::Object(mut all) = serde_json::to_value(whole(c)).unwrap_or_default() else {
        return ParamsInput::default();
    };
    all.retain(|k, _| names.contains(&k.as_str()));
    serde_json::from_value(serde_json::Value::Object(all)).unwrap_or_default()
}

/// `field: reported (desired ...)` for each drifting field.
fn drift_detail(expected: &ConfigWire, reported: &ConfigWire, fields: &[&str]) -> String {
    let (e, r) =
        (serde_json::to_value(expected).unwrap_or_default(), serde_json::to_value(reported).unwrap_or_default());
    fields.iter().map(|f| format!("{f}: runs {} (desired {})", r[*f], e[*f])).collect::<Vec<_>>().join("; ")
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

fn problems(errors: Vec<ParamError>) -> Vec<FieldProblem> {
    errors.into_iter().map(|e| FieldProblem { field: e.field().to_owned(), message: e.to_string() }).collect()
}

/// Validates a change whole against the robot's grid and the configuration in force: every bad
/// field at once. Choosing `oracle` remotely is refused: it reads the simulator's model.
pub fn validate(input: &ParamsInput, base: &ConfigWire, grid: &Grid) -> Result<(), ConfigError> {
    let params = base.to_params(grid).map_err(|e| ConfigError::Reported(e.to_string()))?;
    let mut found = match params.with_all(input, grid) {
        Ok(_) => Vec::new(),
        Err(errors) => problems(errors),
    };
    if input.controller.as_deref() == Some(ControllerKind::Oracle.as_str()) {
        found.push(FieldProblem {
            field: "controller".into(),
            message: "oracle reads the simulator's model and cannot be chosen remotely".into(),
        });
    }
    if found.is_empty() { Ok(()) } else { Err(ConfigError::Invalid(found)) }
}

/// Validates fleet defaults against every grid they will be pushed to (`grids`: the known robots'
/// grids, by robot): a pin or a safe value must lie on each of them. With no robot known, the
/// grid-bound fields are checked for what holds on any grid (a positive frequency, a finite
/// non-negative speed); each robot that joins checks them again.
pub fn validate_defaults(input: &ParamsInput, grids: &[(String, Grid)]) -> Result<(), ConfigError> {
    let any = Grid { freqs: vec![Khz(1)], speeds: vec![MetresPerSecond(1.0)] };
    let grid_free = ParamsInput { safe_freq_khz: None, safe_speed_mps: None, pinned: None, ..input.clone() };
    let base = ConfigWire::from_params(&ControlParams::defaults(&any, ControllerKind::Frontier), &any);
    let mut found = match validate(&grid_free, &base, &any) {
        Ok(()) => Vec::new(),
        Err(ConfigError::Invalid(found)) => found,
        Err(e) => return Err(e),
    };
    let freqs = [input.safe_freq_khz, input.pinned.flatten().map(|p| p.freq_khz)];
    let speeds = [input.safe_speed_mps, input.pinned.flatten().map(|p| p.speed_mps)];
    let names = [("safe_freq_khz", "safe_speed_mps"), ("pinned.freq_khz", "pinned.speed_mps")];
    for ((f, v), (f_name, v_name)) in freqs.iter().zip(speeds).zip(names) {
        if *f == Some(0) {
            found.push(FieldProblem { field: f_name.into(), message: "must be above 0 kHz".into() });
        }
        if let Some(v) = v.filter(|v| !(v.is_finite() && *v >= 0.0)) {
            found.push(FieldProblem { field: v_name.into(), message: format!("must be a speed >= 0 m/s, got {v}") });
        }
    }
    let grid_bound = ParamsInput {
        safe_freq_khz: input.safe_freq_khz,
        safe_speed_mps: input.safe_speed_mps,
        pinned: input.pinned,
        ..ParamsInput::default()
    };
    if found.is_empty() {
        for (robot, grid) in grids {
            let base = ConfigWire::from_params(&ControlParams::defaults(grid, ControllerKind::Frontier), grid);
            if let Err(ConfigError::Invalid(problems)) = validate(&grid_bound, &base, grid) {
                found.extend(
                    problems
                        .into_iter()
                        .map(|p| FieldProblem { message: format!("not on robot {robot}'s grid: {}", p.message), ..p }),
                );
            }
        }
    }
    if found.is_empty() { Ok(()) } else { Err(ConfigError::Invalid(found)) }
}

/// A robot's configuration read under its lock, which is held while this lives.
struct Locked {
    _serialised: tokio::sync::OwnedMutexGuard<()>,
    robot: Robot,
    info: Info,
    row: Option<ConfigRow>,
    version: i64,
    /// What the robot runs as the server knows it.
    current: ConfigWire,
}

impl Fleet {
    /// Takes the robot's lock, then reads its state: the change before may have moved all of it.
    async fn locked(&self, name: &str) -> Result<Locked, ConfigError> {
        let id = self.config_robot(name).await?.id;
        let _serialised = self.locks.of(id).lock_owned().await;
        let robot = self.config_robot(name).await?;
        let info = info_of(&robot).ok_or(ConfigError::NoGrid)?;
        let row = self.db.config_row(robot.id).await?;
        let version = row.as_ref().map_or(0, |d| d.version);
        let current = in_force(&info, row.as_ref());
        Ok(Locked { _serialised, robot, info, row, version, current })
    }

    /// Each robot with a desired state and how many of its fields drift (0: in force), by name:
    /// from the stored rows, for `/metrics`.
    pub async fn drift_by_robot(&self) -> Result<Vec<(String, usize)>, DbError> {
        Ok(self
            .db
            .drift_inputs()
            .await?
            .into_iter()
            .filter_map(|(name, info, expected, confirmed, boot)| {
                let info: Info = serde_json::from_str(info.as_deref()?).ok()?;
                Some((name, drift(&info, Some(&expected), confirmed.as_deref(), boot.as_deref()).len()))
            })
            .collect())
    }

    async fn config_robot(&self, name: &str) -> Result<Robot, ConfigError> {
        self.db.robot(name).await?.ok_or_else(|| ConfigError::UnknownRobot(name.to_owned()))
    }

    /// A robot's configuration: reported, desired, pending, version.
    pub async fn config_of(&self, name: &str) -> Result<ConfigView, ConfigError> {
        let r = self.config_robot(name).await?;
        let row = self.db.config_row(r.id).await?;
        let info = info_of(&r);
        let reported = info.as_ref().map(|i| in_force(i, row.as_ref()));
        let expected = expected_of(row.as_ref());
        let drift = match (&expected, &reported) {
            (Some(e), Some(r)) => e.differing(r),
            _ => Vec::new(),
        };
        Ok(ConfigView {
            robot: r.name.clone(),
            reported,
            expected,
            drift,
            desired: row.as_ref().and_then(|d| serde_json::from_str(&d.proposal).ok()),
            pending: row.as_ref().is_some_and(|d| d.pending),
            desired_by: row.as_ref().map(|d| d.actor.clone()),
            desired_at_ms: row.as_ref().map(|d| d.t_ms),
            version: row.as_ref().map_or(0, |d| d.version),
        })
    }

    /// Changes a robot's configuration for `actor`; `if_match` is the version the caller read.
    pub async fn change_config(
        &self,
        name: &str,
        actor: &str,
        proposal: &ConfigProposal,
        if_match: Option<i64>,
    ) -> Result<ChangeOutcome, ConfigError> {
        let Locked { _serialised, robot: r, info, row, version, current } = self.locked(name).await?;
        let old = json(&current);
        // Who asked is the audit's actor column, not a value of the change.
        let new = json(&ConfigProposal { actor: None, ..proposal.clone() });
        let proposal = ConfigProposal { actor: Some(actor.to_owned()), ..proposal.clone() };
        let now = self.clock.now_ms();
        let base = AuditRecord {
            robot_id: Some(r.id),
            t_ms: now,
            actor,
            old: Some(old.as_str()),
            new: &new,
            outcome: AuditOutcome::Invalid,
            detail: "",
        };
        let audit = |outcome, new, detail| AuditRecord { outcome, new, detail, ..base.clone() };
        let grid = info.grid();
        if let Err(e) = validate(&proposal.to_input(), &current, &grid) {
            let detail = match &e {
                ConfigError::Invalid(f) => f.iter().map(|f| f.message.clone()).collect::<Vec<_>>().join("; "),
                other => other.to_string(),
            };
            self.db.audit(&audit(AuditOutcome::Invalid, &new, &detail)).await?;
            return Err(e);
        }
        // Checked after the change itself: an invalid change is refused as such whatever version
        // it names.
        if let Some(expected) = if_match
            && expected != version
        {
            return Err(ConfigError::Stale { expected, current: version });
        }
        // On top of the desired state, not of what the robot runs: an earlier change still
        // pending (or drifted away) stays desired. Where it no longer applies (another grid),
        // on what the robot runs.
        let expected = expected_of(row.as_ref())
            .and_then(|base| after(&base, &proposal.to_input(), &grid))
            .or_else(|| after(&current, &proposal.to_input(), &grid))
            .ok_or_else(|| ConfigError::Reported("the change does not apply to what the robot reports".into()))?;
        let expected_json = json(&expected);
        let desired = |pending| DesiredRecord {
            proposal: &new,
            actor,
            t_ms: now,
            pending,
            version: version + 1,
            expected: Some(&expected_json),
        };
        if !r.online {
            let detail = "robot offline: pushed when it returns";
            self.db
                .record_change(
                    r.id,
                    Some(&desired(true)),
                    None,
                    None,
                    Some(&audit(AuditOutcome::Pending, &new, detail)),
                )
                .await?;
            return Ok(ChangeOutcome::Pending { version: version + 1, detail: detail.to_owned() });
        }
        match self.link.push_config(&r.name, &proposal).await {
            Ok(ConfigReply::Applied { config, .. }) => {
                let applied = json(&config);
                let confirmed = Some((applied.as_str(), info.boot.as_str()));
                let fields = expected.differing(&config);
                if fields.is_empty() {
                    // The robot's `config_applied` event is the audit row (written by the ingest).
                    self.db.record_change(r.id, Some(&desired(false)), confirmed, None, None).await?;
                    self.backoff.settled(r.id);
                    return Ok(ChangeOutcome::Applied { config, version: version + 1 });
                }
                // Not believed: kept as pending, and the reconciler pushes it again (backed off).
                let detail = format!("answered applied, {}", drift_detail(&expected, &config, &fields));
                let record = AuditRecord { old: Some(&expected_json), ..audit(AuditOutcome::Drift, &applied, &detail) };
                self.db.record_change(r.id, Some(&desired(true)), confirmed, None, Some(&record)).await?;
                self.backoff.failed(r.id, self.clock.now_ms());
                Ok(ChangeOutcome::Drift { version: version + 1, config, fields, detail })
            }
            Ok(ConfigReply::Rejected { field, reason, .. }) => {
                let detail = format!("{field}: {reason}");
                self.db.audit(&audit(AuditOutcome::Rejected, &new, &detail)).await?;
                Err(ConfigError::Rejected { field, reason })
            }
            Err(e) => {
                // Kept as desired and pending: the reconciler retries.
                let detail = format!("{e}; the change is kept and retried");
                self.db
                    .record_change(
                        r.id,
                        Some(&desired(true)),
                        None,
                        None,
                        Some(&audit(AuditOutcome::Pending, &new, &detail)),
                    )
                    .await?;
                Ok(ChangeOutcome::Pending { version: version + 1, detail })
            }
        }
    }

    /// Makes what the robot runs now its desired configuration (an operator's "accept what the
    /// robot runs"): drift ends without a push. `if_match` as for a change.
    pub async fn accept_reported(
        &self,
        name: &str,
        actor: &str,
        if_match: Option<i64>,
    ) -> Result<ConfigView, ConfigError> {
        {
            let Locked { _serialised, robot: r, row, version, current, .. } = self.locked(name).await?;
            if let Some(expected) = if_match
                && expected != version
            {
                return Err(ConfigError::Stale { expected, current: version });
            }
            let current_json = json(&current);
            let previous = row.as_ref().and_then(|c| c.expected.clone());
            let proposal = json(&ConfigProposal { schema: SCHEMA_VERSION, actor: None, change: whole(&current) });
            let now = self.clock.now_ms();
            let desired = DesiredRecord {
                proposal: &proposal,
                actor,
                t_ms: now,
                pending: false,
                version: version + 1,
                expected: Some(&current_json),
            };
            let record = AuditRecord {
                robot_id: Some(r.id),
                t_ms: now,
                actor,
                old: previous.as_deref(),
                new: &current_json,
                outcome: AuditOutcome::AcceptedReported,
                detail: "what the robot runs is now its desired configuration",
            };
            self.db.record_change(r.id, Some(&desired), None, None, Some(&record)).await?;
            self.backoff.settled(r.id);
        }
        self.config_of(name).await
    }

    /// Sets the defaults robots get when they join.
    pub async fn set_defaults(&self, actor: &str, proposal: &ConfigProposal) -> Result<(), ConfigError> {
        let proposal = ConfigProposal { actor: Some(actor.to_owned()), ..proposal.clone() };
        let new = json(&proposal);
        let now = self.clock.now_ms();
        let record =
            |outcome, detail| AuditRecord { robot_id: None, t_ms: now, actor, old: None, new: &new, outcome, detail };
        let grids: Vec<(String, Grid)> = self
            .db
            .robots_full()
            .await?
            .iter()
            .filter_map(|r| info_of(r).map(|i| (r.name.clone(), i.grid())))
            .collect();
        if let Err(e) = validate_defaults(&proposal.to_input(), &grids) {
            self.db.audit(&record(AuditOutcome::Invalid, "fleet defaults")).await?;
            return Err(e);
        }
        self.db.set_fleet_config(&new, actor, now).await?;
        self.db.audit(&record(AuditOutcome::FleetDefault, "defaults for robots that join")).await?;
        Ok(())
    }

    /// Pushes one robot's pending change, under its lock; records the outcome (failures included).
    /// With a desired state the whole of it is pushed, so that a robot that lost more than the
    /// last change gets it all back.
    async fn push_pending(&self, name: String) -> Result<(), DbError> {
        let Some(id) = self.db.robot(&name).await?.map(|r| r.id) else { return Ok(()) };
        let lock = self.locks.of(id);
        let _serialised = lock.lock().await;
        // Read under the lock: its info (and boot) may have moved while the lock was held.
        let Some(r) = self.db.robot(&name).await? else { return Ok(()) };
        let Some(row) = self.db.config_row(r.id).await? else { return Ok(()) };
        let now = self.clock.now_ms();
        if !row.pending || !self.backoff.ready(r.id, now) {
            return Ok(());
        }
        let Some(info) = info_of(&r) else { return Ok(()) };
        let old = json(&in_force(&info, Some(&row)));
        let base = AuditRecord {
            robot_id: Some(r.id),
            t_ms: now,
            actor: &row.actor,
            old: Some(old.as_str()),
            new: &row.proposal,
            outcome: AuditOutcome::Invalid,
            detail: "",
        };
        let record = |outcome, new, detail| AuditRecord { outcome, new, detail, ..base.clone() };
        let expected = expected_of(Some(&row));
        let change = match (&expected, serde_json::from_str::<ConfigProposal>(&row.proposal)) {
            // What the robot does not run as desired, at the desired values: never the whole
            // configuration, which a robot of an older build would refuse for the parameters it
            // does not know. Nothing of it: the robot runs it already (its answer was lost).
            (Some(e), _) => {
                let names = e.differing(&in_force(&info, Some(&row)));
                if names.is_empty() {
                    self.backoff.settled(r.id);
                    return self.db.record_change(r.id, None, None, Some(false), None).await;
                }
                only(e, &names)
            }
            (None, Ok(p)) => p.change,
            (None, Err(e)) => {
                let detail = format!("the stored change is unreadable ({e}); dropped");
                return self
                    .db
                    .record_change(
                        r.id,
                        None,
                        None,
                        Some(false),
                        Some(&record(AuditOutcome::Invalid, &row.proposal, &detail)),
                    )
                    .await;
            }
        };
        let proposal = ConfigProposal { schema: SCHEMA_VERSION, actor: Some(row.actor.clone()), change };
        // The audit says what was pushed.
        let pushed = json(&ConfigProposal { actor: None, ..proposal.clone() });
        let record = |outcome, detail| record(outcome, &pushed, detail);
        match self.link.push_config(&r.name, &proposal).await {
            Ok(ConfigReply::Applied { config, .. }) => {
                let applied = json(&config);
                let confirmed = Some((applied.as_str(), info.boot.as_str()));
                let fields = expected.as_ref().map(|e| e.differing(&config)).unwrap_or_default();
                if fields.is_empty() {
                    self.backoff.settled(r.id);
                    return self.db.record_change(r.id, None, confirmed, Some(false), None).await;
                }
                let attempt = self.backoff.failed(r.id, self.clock.now_ms());
                let expected = expected.unwrap_or_else(|| config.clone());
                let detail = format!(
                    "attempt {attempt}: answered applied, {}; retried",
                    drift_detail(&expected, &config, &fields)
                );
                let expected_json = json(&expected);
                let rec =
                    AuditRecord { old: Some(&expected_json), new: &applied, ..record(AuditOutcome::Drift, &detail) };
                // Audited when it is news; the same answer again is only retried (backed off).
                let news = self.backoff.new_drift(r.id, format!("{expected_json}|{applied}"));
                self.db.record_change(r.id, None, confirmed, None, news.then_some(&rec)).await
            }
            Ok(ConfigReply::Rejected { field, reason, .. }) => {
                // Not pushed again while the desired state and the robot's boot stay as they are:
                // its drift stays shown, and an operator changes the desired state or accepts
                // what the robot runs.
                self.backoff.settled(r.id);
                if let Some(e) = &expected {
                    self.backoff.refuse(r.id, refusal(e, &info));
                }
                let detail = format!("{field}: {reason}");
                self.db
                    .record_change(r.id, None, None, Some(false), Some(&record(AuditOutcome::Rejected, &detail)))
                    .await
            }
            Err(e) => {
                let attempt = self.backoff.failed(r.id, self.clock.now_ms());
                let detail = format!("attempt {attempt}: {e}; retried");
                tracing::warn!(robot = %r.name, error = %e, attempt, "pending configuration not pushed yet");
                self.db.audit(&record(AuditOutcome::PushFailed, &detail)).await
            }
        }
    }

    /// Gives fleet defaults to online robots that never had a configuration asked for.
    async fn defaults_for_new_robots(&self) -> Result<(), DbError> {
        let Some(fleet) = self.db.fleet_config().await? else { return Ok(()) };
        for r in self.db.robots_full().await?.into_iter().filter(|r| r.online) {
            let lock = self.locks.of(r.id);
            let _serialised = lock.lock().await;
            if self.db.config_row(r.id).await?.is_some() {
                continue;
            }
            let now = self.clock.now_ms();
            let expected = info_of(&r).and_then(|info| {
                let proposal = serde_json::from_str::<ConfigProposal>(&fleet.proposal).ok()?;
                after(&info.config, &proposal.change, &info.grid()).map(|e| json(&e))
            });
            let desired = DesiredRecord {
                proposal: &fleet.proposal,
                actor: &fleet.actor,
                t_ms: now,
                pending: true,
                version: 1,
                expected: expected.as_deref(),
            };
            let audit = AuditRecord {
                robot_id: Some(r.id),
                t_ms: now,
                actor: &fleet.actor,
                old: None,
                new: &fleet.proposal,
                outcome: AuditOutcome::Pending,
                detail: "fleet defaults for a new robot",
            };
            self.db.record_change(r.id, Some(&desired), None, None, Some(&audit)).await?;
        }
        Ok(())
    }

    /// Finds online robots that run other values than their desired state (rebooted without
    /// them, or changed by another path) and marks each pending, audited once as drift: the
    /// pushes that follow re-apply it.
    async fn mark_drift(&self) -> Result<(), DbError> {
        for (r, row) in self.db.desired_online().await? {
            if row.pending || !self.backoff.ready(r.id, self.clock.now_ms()) {
                continue;
            }
            let (Some(info), Some(expected)) = (info_of(&r), expected_of(Some(&row))) else { continue };
            if expected.differing(&in_force(&info, Some(&row))).is_empty()
                || self.backoff.was_refused(r.id, &refusal(&expected, &info))
            {
                continue;
            }
            let lock = self.locks.of(r.id);
            let _serialised = lock.lock().await;
            // Again under the lock: a change, a push or a new info may have landed meanwhile.
            let (Some(r), Some(row)) = (self.db.robot(&r.name).await?, self.db.config_row(r.id).await?) else {
                continue;
            };
            let (Some(info), Some(expected)) = (info_of(&r), expected_of(Some(&row))) else { continue };
            let running = in_force(&info, Some(&row));
            let fields = expected.differing(&running);
            if row.pending || fields.is_empty() {
                continue;
            }
            let (running_json, expected_json) = (json(&running), json(&expected));
            let detail =
                format!("{}; re-applying the desired configuration", drift_detail(&expected, &running, &fields));
            tracing::info!(robot = %r.name, %detail, "configuration drift");
            let record = AuditRecord {
                robot_id: Some(r.id),
                t_ms: self.clock.now_ms(),
                actor: RECONCILER,
                old: Some(&expected_json),
                new: &running_json,
                outcome: AuditOutcome::Drift,
                detail: &detail,
            };
            self.db.record_change(r.id, None, None, Some(true), Some(&record)).await?;
        }
        Ok(())
    }

    /// One round of the reconciler: defaults for new robots, then every pending push at once
    /// (bounded concurrency, each with the link's timeout), failures audited and logged.
    pub async fn reconcile_once(&self) {
        if let Err(e) = self.defaults_for_new_robots().await {
            tracing::error!(error = %e, "reconciler: fleet defaults not given");
        }
        if let Err(e) = self.mark_drift().await {
            tracing::error!(error = %e, "reconciler: drift not checked");
        }
        let pending = match self.db.pending_robots().await {
            Ok(p) => p,
            Err(e) => {
                tracing::error!(error = %e, "reconciler: cannot list pending robots");
                return;
            }
        };
        futures::stream::iter(pending)
            .for_each_concurrent(PUSH_CONCURRENCY, |name| async move {
                if let Err(e) = self.push_pending(name.clone()).await {
                    tracing::error!(robot = %name, error = %e, "reconciler: outcome not recorded");
                }
            })
            .await;
    }

    /// Runs the reconciler every second until dropped.
    pub async fn reconcile(self) {
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tick.tick().await;
            self.reconcile_once().await;
        }
    }
}

//! The read side of the energy surface: one scene's measured grid with its frontier and optimum,
//! and the mission planner's estimates from the same app and scene. REST and the surface page
//! ask the same questions with the same arguments, so they validate alike.

use super::bounds::{self, Check};
use super::robots::info_of;
use super::{Fleet, ReadError};
use crate::analysis::{self, Estimate, Scene, SurfaceCell};
use crate::db::queries::Robot;
use proto::vocab::EventKind;
use serde::Serialize;
use utoipa::ToSchema;

/// Which part of a robot's surface.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceArgs {
    /// The scene holding this entropy (bits); default the robot's current entropy.
    pub entropy: Option<f64>,
    /// Or an entropy range of the client's own (both ends, inclusive).
    pub entropy_from: Option<f64>,
    pub entropy_to: Option<f64>,
    /// App; default the robot's.
    pub app: Option<String>,
    /// Only probes since this Unix ms.
    pub since: Option<i64>,
}

impl SurfaceArgs {
    fn check(&self) -> Result<(), ReadError> {
        let max = bounds::MAX_ENTROPY_BITS;
        let mut check = Check::default();
        check
            .number("entropy", self.entropy, 0.0, max, false, "bits")
            .number("entropy_from", self.entropy_from, 0.0, max, false, "bits")
            .number("entropy_to", self.entropy_to, 0.0, max, false, "bits")
            .text("app", self.app.as_deref(), proto::wire::MAX_NAME_LEN)
            .time("since", self.since);
        match (self.entropy_from, self.entropy_to) {
            (Some(a), Some(b)) if a > b => {
                check.fail("entropy_from", format!("must not be above entropy_to ({a} > {b})"));
            }
            (Some(_), None) => {
                check.fail("entropy_to", "must be given with entropy_from".into());
            }
            (None, Some(_)) => {
                check.fail("entropy_from", "must be given with entropy_to".into());
            }
            _ => {}
        }
        check.done()
    }
}

/// The measured energy surface of one scene (or entropy range).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct Surface {
    pub robot: String,
    pub app: String,
    pub entropy_from: f64,
    pub entropy_to: f64,
    /// Whether the range is the client's own (`entropy_from`, `entropy_to`) rather than a scene.
    pub custom: bool,
    /// The entropy the scene was chosen by (the one asked, or the robot's current one).
    pub entropy: f64,
    pub throughput_min: f64,
    pub freqs_khz: Vec<u32>,
    pub speeds_mps: Vec<f64>,
    pub cells: Vec<SurfaceCell>,
    pub optimum: Option<SurfaceCell>,
    /// The scenes the robot's probes of this app saw, for a selector.
    pub scenes: Vec<Scene>,
}

/// A mission leg.
#[derive(Debug, Clone, PartialEq)]
pub struct Leg {
    /// Expected entropy of the leg (bits): only probes of the scene that holds it count.
    pub entropy: f64,
    /// Length of the leg (m).
    pub distance_m: f64,
    /// App the robot will run; default its current one.
    pub app: Option<String>,
    /// Rank offline robots too (fleet estimate).
    pub include_offline: bool,
}

impl Leg {
    fn check(&self) -> Result<(), ReadError> {
        Check::default()
            .number("entropy", Some(self.entropy), 0.0, bounds::MAX_ENTROPY_BITS, false, "bits")
            .number("distance_m", Some(self.distance_m), 0.0, bounds::MAX_LEG_M, true, "m")
            .text("app", self.app.as_deref(), proto::wire::MAX_NAME_LEN)
            .done()
    }
}

/// A robot's estimate for a leg.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct RobotEstimate {
    pub robot: String,
    pub app: String,
    pub online: bool,
    pub estimate: Estimate,
}

/// A robot without an estimate, and why.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct NoEstimate {
    pub robot: String,
    pub reason: String,
}

/// Robots ranked for a leg, and those left out with the reason.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FleetEstimate {
    /// Cheapest first.
    pub ranked: Vec<RobotEstimate>,
    pub unavailable: Vec<NoEstimate>,
}

/// How far back the surface page looks for a survey's progress.
const SURVEY_PROGRESS_MS: i64 = 3_600_000;

/// The entropy range a surface question asks for: a range of the client's, the scene holding the
/// entropy asked (or the current one), or, in no scene, an empty range around it.
fn surface_range(scenes: &[Scene], entropy: f64, from: Option<f64>, to: Option<f64>) -> (f64, f64) {
    match (from, to) {
        (Some(a), Some(b)) => (a, b + 1e-9),
        _ => analysis::scene_of(scenes, entropy).map_or((entropy, entropy), |s| s.range()),
    }
}

impl Fleet {
    /// The energy surface of one of a robot's scenes: every grid cell with mean J/m, throughput
    /// and samples, the frontier and the optimum.
    pub async fn surface(&self, name: &str, args: &SurfaceArgs) -> Result<Surface, ReadError> {
        args.check()?;
        let r = self.robot_row(name).await?;
        let info = info_of(&r).ok_or_else(|| ReadError::NoGrid(r.name.clone()))?;
        let entropy = match args.entropy {
            Some(e) => e,
            None => self.db.latest(r.id).await?.and_then(|l| l.entropy_bits).unwrap_or(0.0),
        };
        let app = args.app.clone().unwrap_or(info.app.clone());
        let scenes = analysis::scenes(&self.db.probe_entropies(r.id, &app).await?);
        let range = surface_range(&scenes, entropy, args.entropy_from, args.entropy_to);
        let rows = self.db.surface(r.id, &app, range, args.since.unwrap_or(0)).await?;
        let tmin = info.config.throughput_min;
        let cells = analysis::surface(&info.freqs_khz, &info.speeds_mps, &rows, tmin);
        Ok(Surface {
            robot: r.name.clone(),
            app,
            entropy_from: range.0,
            entropy_to: range.1 - 1e-9,
            custom: args.entropy_from.is_some(),
            entropy,
            throughput_min: tmin,
            freqs_khz: info.freqs_khz.clone(),
            speeds_mps: info.speeds_mps.clone(),
            optimum: cells.iter().find(|c| c.optimum).cloned(),
            cells,
            scenes,
        })
    }

    /// The newest survey event of the last hour (`survey_progress`, `survey_done`, ...), as
    /// "kind: detail", if any.
    pub async fn survey_progress(&self, name: &str) -> Result<Option<String>, ReadError> {
        let r = self.robot_row(name).await?;
        let since = self.now_ms() - SURVEY_PROGRESS_MS;
        let survey: Vec<&str> = EventKind::ALL.iter().filter(|k| k.is_survey()).map(|k| k.as_str()).collect();
        let newest = self.db.newest_event_of(r.id, since, &survey).await?;
        Ok(newest.map(|e| format!("{}: {}", e.kind.replace('_', " "), e.detail)))
    }

    /// A robot's estimate from its own probes of the same app and scene, or why there is none.
    async fn estimate_for(&self, r: &Robot, leg: &Leg) -> Result<Result<RobotEstimate, String>, ReadError> {
        let Some(info) = info_of(r) else { return Ok(Err("has not reported its grid yet".into())) };
        let app = leg.app.clone().unwrap_or_else(|| info.app.clone());
        let scenes = analysis::scenes(&self.db.probe_entropies(r.id, &app).await?);
        let seen = || {
            let list: Vec<String> = scenes.iter().map(|c| format!("{:.2}-{:.2}", c.from, c.to)).collect();
            if list.is_empty() { "none".to_owned() } else { list.join(", ") }
        };
        let Some(scene) = analysis::scene_of(&scenes, leg.entropy) else {
            return Ok(Err(format!(
                "no probes of app {app:?} within {} bits of {} bits (scenes measured: {})",
                analysis::SCENE_MARGIN,
                leg.entropy,
                seen()
            )));
        };
        let rows = self.db.surface(r.id, &app, scene.range(), 0).await?;
        // A pinned robot holds its pin whatever is cheaper: the pin is what it will spend.
        let pin = info.config.pinned.map(|p| (p.freq_khz, p.speed_mps));
        match analysis::estimate(leg.distance_m, scene, &rows, info.config.throughput_min, pin) {
            Some(estimate) => Ok(Ok(RobotEstimate { robot: r.name.clone(), app, online: r.online, estimate })),
            None => Ok(Err(match pin {
                Some((f, v)) => format!(
                    "pinned at {f} kHz, {v} m/s, a cell never measured for app {app:?} in the scene {:.2}-{:.2} bits",
                    scene.from, scene.to
                ),
                None => format!(
                    "no configuration of app {app:?} measured without loss in the scene {:.2}-{:.2} bits",
                    scene.from, scene.to
                ),
            })),
        }
    }

    /// One robot's estimate for a leg; refused (naming `entropy`) with the reason when it
    /// measured nothing that applies.
    pub async fn estimate(&self, name: &str, leg: &Leg) -> Result<RobotEstimate, ReadError> {
        leg.check()?;
        let r = self.robot_row(name).await?;
        self.estimate_for(&r, leg)
            .await?
            .map_err(|reason| ReadError::invalid("entropy", format!("robot {name}: {reason}")))
    }

    /// Robots ranked for a leg, cheapest first; those without an estimate apart with the reason;
    /// refused when no robot has one.
    pub async fn fleet_estimate(&self, leg: &Leg) -> Result<FleetEstimate, ReadError> {
        leg.check()?;
        let (mut ranked, mut unavailable) = (Vec::new(), Vec::new());
        for r in self.db.robots_full().await? {
            if !r.online && !leg.include_offline {
                unavailable.push(NoEstimate {
                    robot: r.name.clone(),
                    reason: "offline (include_offline=true ranks it)".into(),
                });
                continue;
            }
            match self.estimate_for(&r, leg).await? {
                Ok(e) => ranked.push(e),
                Err(reason) => unavailable.push(NoEstimate { robot: r.name.clone(), reason }),
            }
        }
        if ranked.is_empty() {
            let why: Vec<String> = unavailable.iter().take(5).map(|u| format!("{}: {}", u.robot, u.reason)).collect();
            let why = if why.is_empty() { "no robot has reported".to_owned() } else { why.join("; ") };
            return Err(ReadError::invalid("entropy", format!("no robot has an estimate for this leg ({why})")));
        }
        ranked.sort_by(|a, b| a.estimate.energy_j.total_cmp(&b.estimate.energy_j));
        Ok(FleetEstimate { ranked, unavailable })
    }
}

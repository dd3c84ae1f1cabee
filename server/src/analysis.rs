//! The numbers the API serves that are more than a query: the energy surface with its frontier and
//! optimum, mission estimates, and report savings against the HS baseline. Pure functions.

use crate::db::day_weights::Weights;
use crate::db::queries::{CellRow, ReportPart, ReportRow};
use proto::vocab::Phase;

/// Probes of one scene: entropies closer than this to their neighbours (bits) are the same
/// scene; the paper's environments are 0.8 bits apart, a scene's own scatter a few hundredths.
pub const SCENE_GAP: f64 = 0.3;
/// Widest a scene may grow (bits): entropy that drifts on without a gap is cut into scenes this wide.
pub const SCENE_MAX_WIDTH: f64 = 0.6;
/// How far outside a scene's entropies (bits) a query still belongs to it.
pub const SCENE_MARGIN: f64 = 0.15;

/// A range of entropies a robot saw, from its probes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Scene {
    /// Lowest and highest probe entropy in it, bits.
    pub from: f64,
    pub to: f64,
    pub probes: usize,
}

impl Scene {
    /// Whether `entropy` belongs to this scene (within [`SCENE_MARGIN`] of its entropies).
    pub fn holds(&self, entropy: f64) -> bool {
        entropy >= self.from - SCENE_MARGIN && entropy <= self.to + SCENE_MARGIN
    }

    /// The entropy range to read its probes with (`[lo, hi)`).
    pub fn range(&self) -> (f64, f64) {
        (self.from, self.to + 1e-9)
    }

    /// How far `entropy` is from the scene's entropies.
    fn distance(&self, entropy: f64) -> f64 {
        (self.from - entropy).max(entropy - self.to).max(0.0)
    }
}

/// The scenes of a robot's probe entropies: sorted, cut where two neighbours are more than
/// [`SCENE_GAP`] apart or the scene would grow wider than [`SCENE_MAX_WIDTH`].
pub fn scenes(entropies: &[f64]) -> Vec<Scene> {
    let mut sorted: Vec<f64> = entropies.iter().copied().filter(|e| e.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let mut out: Vec<Scene> = Vec::new();
    for e in sorted {
        match out.last_mut() {
            Some(s) if e - s.to <= SCENE_GAP && e - s.from <= SCENE_MAX_WIDTH => {
                s.to = e;
                s.probes += 1;
            }
            _ => out.push(Scene { from: e, to: e, probes: 1 }),
        }
    }
    out
}

/// The scene `entropy` belongs to (the nearest when two do).
pub fn scene_of(scenes: &[Scene], entropy: f64) -> Option<Scene> {
    scenes
        .iter()
        .filter(|s| s.holds(entropy))
        .min_by(|a, b| a.distance(entropy).total_cmp(&b.distance(entropy)))
        .copied()
}

/// A cell of the surface as served.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct SurfaceCell {
    pub freq_khz: u32,
    pub speed_mps: f64,
    pub j_per_m: Option<f64>,
    pub throughput: Option<f64>,
    pub samples: i64,
    pub feasible: Option<bool>,
    pub frontier: bool,
    pub optimum: bool,
}

/// The whole grid with what was measured, the frontier and the optimum (the cheapest feasible
/// measured cell). A speed's frontier cell is its lowest feasible measured frequency, and only where
/// the row was searched down to it: the next lower frequency was measured losing events, or there is
/// none. A row measured only higher up has no frontier (its edge is not known).
pub fn surface(freqs: &[u32], speeds: &[f64], rows: &[CellRow], throughput_min: f64) -> Vec<SurfaceCell> {
    let find = |f: u32, s: f64| rows.iter().find(|r| r.freq_khz == i64::from(f) && (r.speed_mps - s).abs() < 1e-6);
    let mut cells: Vec<SurfaceCell> = Vec::with_capacity(freqs.len() * speeds.len());
    for &s in speeds {
        for &f in freqs {
            let r = find(f, s);
            cells.push(SurfaceCell {
                freq_khz: f,
                speed_mps: s,
                j_per_m: r.map(|r| r.j_per_m),
                throughput: r.map(|r| r.throughput),
                samples: r.map_or(0, |r| r.samples),
                feasible: r.map(|r| r.throughput >= throughput_min - 1e-9),
                frontier: false,
                optimum: false,
            });
        }
    }
    for (row, _) in speeds.iter().enumerate() {
        let row = &mut cells[row * freqs.len()..(row + 1) * freqs.len()];
        if let Some(k) = row.iter().position(|c| c.feasible == Some(true))
            && (k == 0 || row[k - 1].feasible == Some(false))
        {
            row[k].frontier = true;
        }
    }
    if let Some(best) = cells
        .iter_mut()
        .filter(|c| c.feasible == Some(true))
        .min_by(|a, b| a.j_per_m.unwrap_or(f64::MAX).total_cmp(&b.j_per_m.unwrap_or(f64::MAX)))
    {
        best.optimum = true;
    }
    cells
}

/// Where an estimate comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EstimateSource {
    /// The cheapest configuration measured without loss in the same app and scene.
    MeasuredOptimum,
    /// The robot is pinned: the pinned cell as measured in the same app and scene, whatever it
    /// costs or loses (the robot will hold it).
    PinnedCell,
}

/// How far an estimate can be trusted, from its samples and their scatter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Confidence {
    /// At least 3 probes of the cell, J/m known to 2 %.
    High,
    /// At least 2 probes, J/m known to 5 %.
    Medium,
    /// One probe, or more scatter.
    Low,
}

/// A mission-leg estimate.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Estimate {
    pub freq_khz: u32,
    pub speed_mps: f64,
    pub j_per_m: f64,
    pub energy_j: f64,
    pub duration_s: f64,
    pub source: EstimateSource,
    /// The scene (entropy range of the probes) it comes from.
    pub entropy_from: f64,
    pub entropy_to: f64,
    /// Probes of the chosen cell, of the whole scene, and the standard error of the cell's J/m.
    pub samples: i64,
    pub scene_probes: usize,
    pub j_per_m_stderr: Option<f64>,
    pub confidence: Confidence,
    /// The robot holds a pinned configuration and this is it.
    pub pinned: bool,
    /// The cell's measured throughput (below 1: it loses events).
    pub throughput: f64,
}

/// Estimates a leg of `distance_m` from the cells measured in one scene: the pinned cell when the
/// robot is pinned (`pin`: frequency, speed), else the cheapest one measured without loss.
pub fn estimate(
    distance_m: f64,
    scene: Scene,
    rows: &[CellRow],
    throughput_min: f64,
    pin: Option<(u32, f64)>,
) -> Option<Estimate> {
    let measured = |c: &&CellRow| c.speed_mps > 0.0 && c.j_per_m.is_finite();
    let (best, source) = match pin {
        Some((freq, speed)) => (
            rows.iter()
                .filter(measured)
                .find(|c| c.freq_khz == i64::from(freq) && (c.speed_mps - speed).abs() < 1e-9)?,
            EstimateSource::PinnedCell,
        ),
        None => (
            rows.iter()
                .filter(measured)
                .filter(|c| c.throughput >= throughput_min - 1e-9)
                .min_by(|a, b| a.j_per_m.total_cmp(&b.j_per_m))?,
            EstimateSource::MeasuredOptimum,
        ),
    };
    let n = best.samples as f64;
    let stderr = (best.samples > 1).then(|| {
        let var = (best.j_per_m_sq - best.j_per_m * best.j_per_m).max(0.0) * n / (n - 1.0);
        (var / n).sqrt()
    });
    let rel = stderr.map_or(f64::INFINITY, |se| se / best.j_per_m.abs().max(1e-12));
    let confidence = match best.samples {
        s if s >= 3 && rel <= 0.02 => Confidence::High,
        s if s >= 2 && rel <= 0.05 => Confidence::Medium,
        _ => Confidence::Low,
    };
    Some(Estimate {
        freq_khz: u32::try_from(best.freq_khz).unwrap_or(0),
        speed_mps: best.speed_mps,
        j_per_m: best.j_per_m,
        energy_j: best.j_per_m * distance_m,
        duration_s: distance_m / best.speed_mps,
        source,
        entropy_from: scene.from,
        entropy_to: scene.to,
        samples: best.samples,
        scene_probes: scene.probes,
        j_per_m_stderr: stderr,
        confidence,
        pinned: pin.is_some(),
        throughput: best.throughput,
    })
}

/// A robot's own HS measurement (max frequency, max speed) for one app and environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Baseline {
    pub j_per_m: f64,
    pub throughput: f64,
    pub probes: i64,
}

/// Baselines by (robot, app, environment).
pub type Baselines = std::collections::HashMap<(String, String, String), Baseline>;

/// What the HS baseline would have done on a group's distance, from each robot's own HS
/// measurements in the same app and environment.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct BaselineFigures {
    /// Energy over the distance whose energy was measured, and per metre.
    pub energy_j: f64,
    pub j_per_m: f64,
    /// HS's measured throughput (distance-weighted): below 1 it drops events, which is what makes
    /// it cheap.
    pub throughput: f64,
    /// Events HS would process per metre: the group's captured events per metre x HS's throughput.
    pub events_processed_per_m: Option<f64>,
    /// HS probes behind it.
    pub probes: i64,
}

/// A report group as served.
#[derive(Debug, Clone, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct ReportGroup {
    pub key: String,
    pub energy_j: f64,
    pub distance_m: f64,
    pub duration_s: f64,
    pub j_per_m: Option<f64>,
    pub mean_throughput: Option<f64>,
    pub time_below_throughput_s: f64,
    /// The work done: events the camera produced and the app processed, per metre (over the
    /// periods that measured both the event rate and the throughput).
    pub events_captured_per_m: Option<f64>,
    pub events_processed_per_m: Option<f64>,
    /// Seconds per activity (`searching`, `converged`, `fallback`, `fixed`, `starting`,
    /// `surveying`; `unrecorded` before activities were stored).
    pub activity_s: std::collections::BTreeMap<String, f64>,
    /// HS on the same distance; absent unless every robot, app and environment in the group has
    /// its own HS measurement.
    pub baseline_hs: Option<BaselineFigures>,
    pub savings_pct: Option<f64>,
    /// Without a baseline, why: "no baseline: survey ..." naming what lacks one.
    pub no_baseline: Option<String>,
}

impl ReportGroup {
    /// Every figure of the group, to check they are all finite.
    pub fn figures(&self) -> Vec<f64> {
        let mut all = vec![self.energy_j, self.distance_m, self.duration_s, self.time_below_throughput_s];
        all.extend(
            [
                self.j_per_m,
                self.mean_throughput,
                self.events_captured_per_m,
                self.events_processed_per_m,
                self.savings_pct,
            ]
            .into_iter()
            .flatten(),
        );
        all.extend(self.activity_s.values());
        if let Some(b) = &self.baseline_hs {
            all.extend([b.energy_j, b.j_per_m, b.throughput]);
            all.extend(b.events_processed_per_m);
        }
        all
    }
}

/// Slices named in a "no baseline" reason before "and N more".
const MISSING_NAMED: usize = 5;

/// A report group of `parts` under `key`, with the HS baseline from `baselines`. J/m, the baseline
/// and the savings are over the distance whose energy was measured; the mean throughput over the
/// samples that measured it (an unmeasured reading is unknown, never 0).
pub fn report_group(key: &str, parts: &[&ReportPart], baselines: &Baselines) -> ReportGroup {
    report_group_indexed(key, parts, &baseline_index(baselines))
}

/// Baselines by reference to their key, for [`report_group_indexed`]: built once per report.
pub type BaselineIndex<'a> = std::collections::HashMap<(&'a str, &'a str, &'a str), &'a Baseline>;

/// The index of `baselines`.
pub fn baseline_index(baselines: &Baselines) -> BaselineIndex<'_> {
    baselines.iter().map(|((r, a, e), b)| ((r.as_str(), a.as_str(), e.as_str()), b)).collect()
}

/// Whether two parts are of one robot, app and environment (`Arc`'s equality compares the
/// pointers first: a report's parts share their names).
fn same_slice(a: &ReportPart, b: &ReportPart) -> bool {
    a.robot == b.robot && a.app == b.app && a.environment == b.environment
}

/// [`report_group`] with its baselines indexed (a report of thousands of groups builds it once).
pub fn report_group_indexed(key: &str, parts: &[&ReportPart], baseline_of: &BaselineIndex<'_>) -> ReportGroup {
    report_group_from(key, parts, Weighed::parts(parts, baseline_of))
}

/// What the HS baselines of a group's periods add up to: each period's measured distance, events
/// and their distance, weighed by its robot's own baseline in its app and environment, and the
/// slices (robot, app, environment) without one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Weighed<'a> {
    energy: f64,
    thr_distance: f64,
    processed: f64,
    events_distance: f64,
    probes: i64,
    /// Kept once per run of one slice, sorted and deduplicated when reported.
    missing: Vec<(&'a str, &'a str, &'a str)>,
}

impl<'a> Weighed<'a> {
    /// Adds a period of `slice` (robot, app, environment) whose baseline is `found` (`None`: it
    /// has none). A period that measured no energy weighs nothing.
    pub fn add(&mut self, slice: (&'a str, &'a str, &'a str), sums: Weights, found: Option<&Baseline>) {
        // NaN included: a period that measured nothing weighs nothing.
        if sums.energy_distance_m.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return;
        }
        match found {
            Some(b) => {
                self.energy += b.j_per_m * sums.energy_distance_m;
                self.thr_distance += b.throughput * sums.energy_distance_m;
                self.processed += b.throughput * sums.events_captured;
                self.events_distance += sums.events_distance_m;
                self.probes += b.probes;
            }
            None => self.lacks(slice),
        }
    }

    /// Adds that `slice` (robot, app, environment) has no baseline.
    pub fn lacks(&mut self, slice: (&'a str, &'a str, &'a str)) {
        if self.missing.last() != Some(&slice) {
            self.missing.push(slice);
        }
    }

    /// Adds what `other` weighed.
    pub fn merge(&mut self, other: Weighed<'a>) {
        self.energy += other.energy;
        self.thr_distance += other.thr_distance;
        self.processed += other.processed;
        self.events_distance += other.events_distance;
        self.probes += other.probes;
        self.missing.extend(other.missing);
    }

    /// What `parts` weigh, each by its own slice's baseline.
    pub fn parts(parts: &[&'a ReportPart], baseline_of: &BaselineIndex<'_>) -> Weighed<'a> {
        let mut weighed = Weighed::default();
        // Parts come sorted by robot, app and environment (`report_parts`), and consecutive parts
        // of one slice share its names: its baseline is looked up once.
        let mut last: Option<(&ReportPart, Option<&Baseline>)> = None;
        for p in parts.iter().filter(|p| p.sums.energy_distance_m > 0.0) {
            let slice = (&*p.robot, &*p.app, &*p.environment);
            let found = match last {
                Some((q, found)) if same_slice(p, q) => found,
                _ => baseline_of.get(&slice).copied(),
            };
            last = Some((p, found));
            let sums = Weights {
                energy_distance_m: p.sums.energy_distance_m,
                events_captured: p.sums.events_captured,
                events_distance_m: p.sums.events_distance_m,
            };
            weighed.add(slice, sums, found);
        }
        weighed
    }
}

/// A report group of the sums of `parts` with the baseline `weighed`.
pub fn report_group_from(key: &str, parts: &[&ReportPart], weighed: Weighed<'_>) -> ReportGroup {
    let mut sums = ReportRow::default();
    for p in parts {
        sums.add(&p.sums);
    }
    // Seconds per phase, in `Phase::ALL`'s order; `None` for a phase no part is in.
    let mut seconds: [Option<f64>; Phase::ALL.len()] = [None; Phase::ALL.len()];
    for p in parts {
        let at = Phase::ALL.iter().position(|q| *q == p.phase).unwrap_or_default();
        *seconds[at].get_or_insert(0.0) += p.sums.duration_ms as f64 / 1000.0;
    }
    let activity: std::collections::BTreeMap<&'static str, f64> =
        Phase::ALL.iter().zip(seconds).filter_map(|(phase, s)| Some((phase.as_str(), s?))).collect();
    let Weighed { energy, thr_distance, processed, events_distance, probes, mut missing } = weighed;
    missing.sort_unstable();
    missing.dedup();
    let measured = sums.energy_distance_m;
    let baseline = (missing.is_empty() && measured > 0.0).then(|| BaselineFigures {
        energy_j: energy,
        j_per_m: energy / measured,
        throughput: thr_distance / measured,
        events_processed_per_m: (events_distance > 0.0).then(|| processed / events_distance),
        probes,
    });
    let no_baseline = (!missing.is_empty()).then(|| {
        let more = missing.len().saturating_sub(MISSING_NAMED);
        let named = missing
            .iter()
            .take(MISSING_NAMED)
            .map(|(robot, app, env)| format!("{robot} ({app}, {env})"))
            .collect::<Vec<_>>()
            .join(", ");
        if more > 0 {
            format!("no baseline: survey {named} and {more} more")
        } else {
            format!("no baseline: survey {named}")
        }
    });
    // A ratio that overflows (a distance of a few ULPs) is unknown, never `inf`.
    let per_m = |x: f64, d: f64| (d > 0.0).then(|| x / d).filter(|r| r.is_finite());
    ReportGroup {
        key: key.to_owned(),
        energy_j: sums.energy_j,
        distance_m: sums.distance_m,
        duration_s: sums.duration_ms as f64 / 1000.0,
        j_per_m: per_m(sums.energy_j, measured),
        mean_throughput: (sums.throughput_samples > 0).then(|| sums.throughput_sum / sums.throughput_samples as f64),
        time_below_throughput_s: sums.below_ms as f64 / 1000.0,
        events_captured_per_m: per_m(sums.events_captured, sums.events_distance_m),
        events_processed_per_m: per_m(sums.events_processed, sums.events_distance_m),
        activity_s: activity.into_iter().map(|(phase, s)| (phase.to_owned(), s)).collect(),
        savings_pct: baseline
            .as_ref()
            .filter(|b| b.energy_j > 0.0)
            .map(|b| 100.0 * (1.0 - sums.energy_j / b.energy_j))
            .filter(|s| s.is_finite()),
        baseline_hs: baseline,
        no_baseline,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(f: i64, s: f64, j: f64, thr: f64) -> CellRow {
        CellRow { freq_khz: f, speed_mps: s, j_per_m: j, j_per_m_sq: j * j, throughput: thr, samples: 2 }
    }

    #[test]
    fn the_surface_marks_the_frontier_only_on_searched_rows_and_the_optimum() {
        let rows = [
            cell(100, 0.1, 30.0, 1.0),
            cell(200, 0.1, 32.0, 1.0),
            cell(100, 0.2, 20.0, 0.8),
            cell(200, 0.2, 22.0, 1.0),
            // Speed 0.3: only the top frequency measured, the row's edge is unknown.
            cell(300, 0.3, 25.0, 1.0),
        ];
        let s = surface(&[100, 200, 300], &[0.1, 0.2, 0.3], &rows, 1.0);
        assert_eq!(s.len(), 9);
        let get = |f: u32, v: f64| s.iter().find(|c| c.freq_khz == f && c.speed_mps == v).expect("cell");
        assert!(get(100, 0.1).frontier && !get(200, 0.1).frontier, "the lowest frequency needs no lossy neighbour");
        assert!(get(200, 0.2).frontier && get(100, 0.2).feasible == Some(false));
        assert!(!get(300, 0.3).frontier, "unsearched row: no frontier");
        assert!(get(200, 0.2).optimum, "cheapest feasible");
        assert!(!get(100, 0.2).optimum, "cheaper but loses events");
    }

    /// A scene as (from, to, probes).
    type SceneRow = (f64, f64, usize);

    /// (entropies, scenes)
    #[test]
    fn scenes_follow_the_entropies_seen() {
        let cases: [(&[f64], &[SceneRow]); 4] = [
            (&[], &[]),
            // One environment that a fixed 0.5-bit grid would split at 6.5.
            (&[6.48, 6.55, 6.61, 6.52], &[(6.48, 6.61, 4)]),
            (&[5.73, 6.54, 7.39, 5.70], &[(5.70, 5.73, 2), (6.54, 6.54, 1), (7.39, 7.39, 1)]),
            // Drifting without a gap: cut at the widest scene.
            (&[5.0, 5.2, 5.4, 5.6, 5.8], &[(5.0, 5.6, 4), (5.8, 5.8, 1)]),
        ];
        for (entropies, want) in cases {
            let got: Vec<SceneRow> = scenes(entropies).iter().map(|s| (s.from, s.to, s.probes)).collect();
            assert_eq!(got, want, "{entropies:?}");
        }
        let seen = scenes(&[5.73, 5.75, 6.54, 6.56]);
        assert_eq!(scene_of(&seen, 6.5).map(|s| s.from), Some(6.54));
        assert_eq!(scene_of(&seen, 5.9).map(|s| s.from), Some(5.73), "within the margin");
        assert_eq!(scene_of(&seen, 6.1), None, "between scenes: neither");
    }

    #[test]
    fn estimates_are_the_scenes_measured_optimum_with_a_confidence() {
        let scene = Scene { from: 5.7, to: 5.8, probes: 9 };
        let rows = [
            CellRow {
                freq_khz: 600,
                speed_mps: 0.5,
                j_per_m: 8.0,
                j_per_m_sq: 64.0 + 0.01,
                throughput: 1.0,
                samples: 4,
            },
            cell(400, 0.5, 6.0, 0.9),
        ];
        let e = estimate(100.0, scene, &rows, 1.0, None).expect("measured");
        assert_eq!((e.freq_khz, e.energy_j, e.duration_s), (600, 800.0, 200.0));
        assert_eq!(e.source, EstimateSource::MeasuredOptimum);
        let se = e.j_per_m_stderr.expect("four samples");
        assert!((se - (0.01f64 * 4.0 / 3.0 / 4.0).sqrt()).abs() < 1e-9, "{se}");
        assert_eq!(e.confidence, Confidence::High);
        let one = [CellRow { samples: 1, ..rows[0].clone() }];
        assert_eq!(estimate(1.0, scene, &one, 1.0, None).expect("one").confidence, Confidence::Low);
        assert!(estimate(1.0, scene, &rows[1..], 1.0, None).is_none(), "only a lossy cell: nothing to estimate from");
        // Pinned: the pinned cell, lossy or dearer, is what the robot will spend; a pin never
        // measured in the scene has no estimate.
        let pinned = estimate(100.0, scene, &rows, 1.0, Some((400, 0.5))).expect("the pinned cell");
        assert_eq!((pinned.freq_khz, pinned.j_per_m, pinned.throughput), (400, 6.0, 0.9));
        assert_eq!((pinned.source, pinned.pinned), (EstimateSource::PinnedCell, true));
        assert!(!e.pinned);
        assert!(estimate(100.0, scene, &rows, 1.0, Some((600, 1.0))).is_none(), "never measured");
    }

    fn part(robot: &str, env: &str, phase: &str, sums: ReportRow) -> ReportPart {
        ReportPart {
            robot: robot.into(),
            app: "corners".into(),
            environment: env.into(),
            controller: proto::params::ControllerKind::Frontier,
            phase: phase.parse().expect("a phase"),
            day: "2026-12-16".into(),
            sums,
        }
    }

    #[test]
    fn savings_follow_from_each_robots_own_baseline() {
        let sums = ReportRow {
            key: String::new(),
            energy_j: 600.0,
            distance_m: 60.0,
            energy_distance_m: 50.0,
            samples: 5,
            throughput_sum: 3.8,
            throughput_samples: 4,
            below_ms: 1000,
            throughput_ms: 4000,
            duration_ms: 5000,
            events_captured: 10_000.0,
            events_processed: 9_500.0,
            events_distance_m: 40.0,
        };
        let a = part("a", "low", "converged", sums.clone());
        let b = part("b", "medium", "searching", sums);
        let mut baselines = Baselines::new();
        baselines.insert(
            ("a".into(), "corners".into(), "low".into()),
            Baseline { j_per_m: 20.0, throughput: 0.5, probes: 2 },
        );
        // One sample measured neither energy nor throughput: J/m and the mean leave it out.
        let g = report_group("a", &[&a], &baselines);
        assert_eq!(g.j_per_m, Some(12.0));
        let hs = g.baseline_hs.clone().expect("a's own baseline");
        assert_eq!((hs.energy_j, hs.j_per_m, hs.throughput, hs.probes), (1000.0, 20.0, 0.5, 2));
        assert_eq!(hs.events_processed_per_m, Some(125.0), "10,000 events over 40 m, half processed");
        assert_eq!(g.events_processed_per_m, Some(237.5));
        assert!((g.savings_pct.expect("savings") - 40.0).abs() < 1e-9);
        assert_eq!(g.time_below_throughput_s, 1.0);
        assert!((g.mean_throughput.expect("mean") - 0.95).abs() < 1e-9);
        assert_eq!(g.no_baseline, None);
        // b has no HS of its own: it borrows none, and a group with it has none either.
        let g = report_group("b", &[&b], &baselines);
        assert_eq!((g.baseline_hs, g.savings_pct), (None, None));
        assert_eq!(g.no_baseline.as_deref(), Some("no baseline: survey b (corners, medium)"));
        let g = report_group("all", &[&a, &b], &baselines);
        assert!(g.baseline_hs.is_none() && g.no_baseline.is_some_and(|n| n.contains("b (corners, medium)")));
        assert_eq!(g.activity_s.get("searching"), Some(&5.0));
    }
}

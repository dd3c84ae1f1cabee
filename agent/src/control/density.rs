//! What the frontier controller knows of the scene: events per metre of the current path, how
//! noisy its estimate is, and whether two measurements saw the same scene.

use super::{Measurement, Reading};

/// Least headroom kept above the predicted event rate.
pub const MARGIN_FLOOR: f64 = 0.002;
/// Most headroom, however noisy the readings.
const MARGIN_CAP: f64 = 0.10;
/// Events per metre within this fraction are the same scene, however quiet the readings.
const SAME_SCENE: f64 = 0.05;

/// Events per metre of the current path: the last measurement's, or the mean of the last ticks right
/// after a change; plus how noisy the per-tick estimate is, which sets the safety margin.
#[derive(Debug, Clone, Default)]
pub struct EventDensity {
    /// The estimate, once anything was measured.
    pub value: Option<f64>,
    recent: [f64; 5],
    seen: usize,
    /// Relative differences between consecutive ticks: their median measures the reading noise,
    /// and a scene change (one big difference) does not move it.
    diffs: [f64; 20],
    last: Option<f64>,
    /// Ticks behind `value`.
    samples: u32,
}

impl EventDensity {
    pub fn update(&mut self, r: &Reading) {
        let (Some(rate), Some(v)) = (r.event_rate, r.speed) else { return };
        if v.0 < 0.02 {
            return;
        }
        let x = rate.0 / v.0;
        if let Some(prev) = self.last
            && prev > 0.0
        {
            self.diffs[self.seen % self.diffs.len()] = ((x - prev) / prev).abs();
        }
        self.recent[self.seen % self.recent.len()] = x;
        self.seen += 1;
        self.last = Some(x);
    }

    /// Re-estimates from the last `n` ticks (after the scene changed).
    pub fn refresh(&mut self, n: usize) {
        let n = self.seen.min(self.recent.len()).min(n);
        if n > 0 {
            let len = self.recent.len();
            let sum: f64 = (1..=n).map(|k| self.recent[(self.seen - k) % len]).sum();
            self.value = Some(sum / n as f64);
            self.samples = n as u32;
        }
    }

    pub fn set(&mut self, m: &Measurement) {
        if let Some(rate) = m.event_rate
            && m.speed.0 > 0.02
        {
            self.value = Some(rate.0 / m.speed.0);
            self.samples = m.samples;
        }
    }

    /// Whether two measurements saw the same events per metre, within what their noise allows
    /// (four standard errors of the difference, correlated noise included) and at least within
    /// [`SAME_SCENE`].
    pub fn same_scene(&self, a: &Measurement, b: &Measurement) -> bool {
        let density = |m: &Measurement| m.event_rate.filter(|_| m.speed.0 > 0.02).map(|r| r.0 / m.speed.0);
        let (Some(da), Some(db)) = (density(a), density(b)) else { return false };
        if da <= 0.0 {
            return false;
        }
        // Without the window's own error, the per-tick noise over the samples (white noise).
        let error =
            |m: &Measurement| m.density_error.unwrap_or_else(|| self.rel_sd() / f64::from(m.samples.max(1)).sqrt());
        let tolerance = SAME_SCENE.max(4.0 * error(a).hypot(error(b)));
        (db / da - 1.0).abs() <= tolerance
    }

    /// Relative standard deviation of one tick's estimate (0 until three ticks are seen).
    fn rel_sd(&self) -> f64 {
        let n = self.seen.saturating_sub(1).min(self.diffs.len());
        if n < 3 {
            return 0.0;
        }
        let mut d = self.diffs;
        let d = &mut d[..n];
        d.sort_unstable_by(f64::total_cmp);
        // For Gaussian noise the median |x_t - x_{t-1}| is 0.954 sigma.
        d[n / 2] / 0.954
    }

    /// Relative headroom kept above the predicted rate: a floor for rounding, plus twice the
    /// standard error of the estimate (a mean of `samples` noisy ticks).
    pub fn margin(&self) -> f64 {
        if self.seen.saturating_sub(1).min(self.diffs.len()) < 3 {
            return MARGIN_CAP;
        }
        let rel_sd = self.rel_sd();
        (MARGIN_FLOOR + 2.0 * rel_sd / f64::from(self.samples.max(1)).sqrt()).min(MARGIN_CAP)
    }
}

//! Image reconstruction by the per-pixel high-pass filter of Scheerlinck, Barnes and Mahony (ACCV
//! 2018, "Continuous-time intensity estimation using event cameras"): each pixel keeps a
//! log-intensity state that decays towards 0 at the cutoff and steps by the contrast threshold on
//! each event, `L(t) = exp(-2π f_c (t - t_last)) L(t_last) ± c`. Without frames this is their pure
//! high-pass form: static scene content fades, edges that move stay.

use super::{Event, EventApp, Sensor};

/// The filter's cutoff by default (Hz): edges persist for a few tenths of a second.
pub const DEFAULT_CUTOFF_HZ: f64 = 5.0;
/// The contrast threshold of a DAVIS346 (log intensity per event), typical.
pub const CONTRAST: f32 = 0.2;

/// The per-pixel high-pass filter.
#[derive(Debug, Clone)]
pub struct HighPass {
    sensor: Sensor,
    /// 2π f_c in 1/µs.
    rate_per_us: f64,
    state: Vec<f32>,
    last_us: Vec<i64>,
}

impl HighPass {
    pub fn new(sensor: Sensor, cutoff_hz: f64) -> HighPass {
        HighPass {
            sensor,
            rate_per_us: 2.0 * std::f64::consts::PI * cutoff_hz.max(0.0) * 1e-6,
            state: vec![0.0; sensor.pixels()],
            last_us: vec![0; sensor.pixels()],
        }
    }

    /// The log intensity of pixel (x, y) at `t_us` (0 off the sensor).
    pub fn value_at(&self, x: u16, y: u16, t_us: i64) -> f32 {
        match self.sensor.index(x, y) {
            Some(i) => self.state[i] * self.decay(t_us - self.last_us[i]),
            None => 0.0,
        }
    }

    /// The whole image at `t_us`, row-major.
    pub fn image_at(&self, t_us: i64) -> Vec<f32> {
        self.state.iter().zip(&self.last_us).map(|(s, &t)| s * self.decay(t_us - t)).collect()
    }

    fn decay(&self, dt_us: i64) -> f32 {
        (-(self.rate_per_us * dt_us.max(0) as f64)).exp() as f32
    }
}

impl EventApp for HighPass {
    fn process(&mut self, e: &Event) -> bool {
        let Some(i) = self.sensor.index(e.x, e.y) else { return false };
        let decayed = self.state[i] * self.decay(e.t_us - self.last_us[i]);
        self.state[i] = decayed + if e.on { CONTRAST } else { -CONTRAST };
        self.last_us[i] = e.t_us;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_moving_edge_reconstructs_to_a_step() {
        let sensor = Sensor { width: 40, height: 10 };
        let mut f = HighPass::new(sensor, 0.5);
        // A bright edge sweeps right one column per millisecond, to column 19.
        for x in 0..20u16 {
            for y in 0..10u16 {
                assert!(f.process(&Event { t_us: i64::from(x) * 1000, x, y, on: true }));
            }
        }
        let t = 20_000;
        for y in 0..10 {
            for x in 0..40 {
                let v = f.value_at(x, y, t);
                if x < 20 {
                    // The step, decayed at the cutoff since the edge passed the column.
                    let age_s = (t - i64::from(x) * 1000) as f32 * 1e-6;
                    let expected = CONTRAST * (-2.0 * std::f32::consts::PI * 0.5 * age_s).exp();
                    assert!((v - expected).abs() < 1e-4, "behind the edge ({x}, {y}): {v}, expected {expected}");
                    assert!(v > 0.9 * CONTRAST, "still a step ({x}, {y}): {v}");
                } else {
                    assert_eq!(v, 0.0, "ahead of the edge ({x}, {y})");
                }
            }
        }
        // A high-pass filter: the step fades at the cutoff (0.5 Hz: e^-π after a second).
        let later = f.value_at(0, 0, 1_000_000);
        assert!((later / CONTRAST - (-std::f32::consts::PI).exp()).abs() < 0.01, "{later}");
        // An OFF event steps down; an event off the sensor changes nothing.
        let before = f.value_at(5, 5, t);
        f.process(&Event { t_us: t, x: 5, y: 5, on: false });
        assert!((f.value_at(5, 5, t) - (before - CONTRAST)).abs() < 1e-6);
        assert!(!f.process(&Event { t_us: t, x: 40, y: 0, on: true }));
    }
}

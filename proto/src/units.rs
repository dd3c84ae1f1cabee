//! Typed physical units that cross module edges: kHz, watts, joules, metres, metres per second, bits.
//!
//! They are thin `f64`/`u32` newtypes so that a power can never be passed where a speed is expected;
//! arithmetic is implemented only where the physics makes sense (W x s = J, m / s = m/s, J / m = J/m).

use std::fmt;
use std::ops::{Add, AddAssign, Div, Mul, Sub};
use std::time::Duration;

/// A CPU frequency in kHz, the unit of Linux cpufreq.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Khz(pub u32);

impl Khz {
    /// The frequency in hertz.
    pub fn hz(self) -> f64 {
        f64::from(self.0) * 1e3
    }
}

impl fmt::Display for Khz {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} kHz", self.0)
    }
}

macro_rules! float_unit {
    ($(#[$doc:meta])* $name:ident, $suffix:literal) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Default)]
        pub struct $name(pub f64);

        impl $name {
            /// The zero quantity.
            pub const ZERO: Self = Self(0.0);

            /// True when the value is a finite number (not NaN, not infinite).
            pub fn is_finite(self) -> bool {
                self.0.is_finite()
            }
        }

        impl Add for $name {
            type Output = Self;
            fn add(self, rhs: Self) -> Self {
                Self(self.0 + rhs.0)
            }
        }

        impl AddAssign for $name {
            fn add_assign(&mut self, rhs: Self) {
                self.0 += rhs.0;
            }
        }

        impl Sub for $name {
            type Output = Self;
            fn sub(self, rhs: Self) -> Self {
                Self(self.0 - rhs.0)
            }
        }

        impl Mul<f64> for $name {
            type Output = Self;
            fn mul(self, rhs: f64) -> Self {
                Self(self.0 * rhs)
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "{:.3} {}", self.0, $suffix)
            }
        }
    };
}

float_unit!(
    /// Power in watts.
    Watts,
    "W"
);
float_unit!(
    /// Energy in joules.
    Joules,
    "J"
);
float_unit!(
    /// Distance in metres.
    Metres,
    "m"
);
float_unit!(
    /// Speed in metres per second.
    MetresPerSecond,
    "m/s"
);
float_unit!(
    /// Energy per distance in joules per metre, the objective the controllers minimise.
    JoulesPerMetre,
    "J/m"
);
float_unit!(
    /// Shannon entropy of the camera's intensity frame, in bits.
    Bits,
    "bit"
);
float_unit!(
    /// Camera events per second.
    EventsPerSecond,
    "ev/s"
);

impl Mul<Duration> for Watts {
    type Output = Joules;
    fn mul(self, dt: Duration) -> Joules {
        Joules(self.0 * dt.as_secs_f64())
    }
}

impl Mul<Duration> for MetresPerSecond {
    type Output = Metres;
    fn mul(self, dt: Duration) -> Metres {
        Metres(self.0 * dt.as_secs_f64())
    }
}

impl Div<Metres> for Joules {
    type Output = JoulesPerMetre;
    fn div(self, d: Metres) -> JoulesPerMetre {
        JoulesPerMetre(self.0 / d.0)
    }
}

impl Div<MetresPerSecond> for Watts {
    type Output = JoulesPerMetre;
    fn div(self, v: MetresPerSecond) -> JoulesPerMetre {
        JoulesPerMetre(self.0 / v.0)
    }
}

impl Mul<Metres> for JoulesPerMetre {
    type Output = Joules;
    fn mul(self, d: Metres) -> Joules {
        Joules(self.0 * d.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn power_over_time_is_energy_and_energy_over_distance_is_cost() {
        let e = Watts(4.0) * Duration::from_millis(500);
        assert_eq!(e, Joules(2.0));
        let d = MetresPerSecond(0.5) * Duration::from_secs(4);
        assert_eq!(d, Metres(2.0));
        assert_eq!(e / d, JoulesPerMetre(1.0));
        assert_eq!(Watts(3.0) / MetresPerSecond(1.5), JoulesPerMetre(2.0));
        assert_eq!(Khz(345_600).hz(), 345_600_000.0);
    }
}

//! The protocol's closed vocabularies: controller phases, event kinds and commands, as enums on
//! both ends (serde names them on the wire). A name this build does not know is refused when the
//! message is decoded, never mapped to something else.

use serde::{Deserialize, Serialize};

/// Where a controller is in its work.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Applying the safe values and waiting for the first valid readings.
    Starting,
    /// Trying configurations.
    Searching,
    /// Holding the best configuration found.
    Converged,
    /// Back on the safe values after a safety condition.
    Fallback,
    /// Holding a configuration by design (baselines) or by operator pin.
    Fixed,
    /// Sweeping the grid for an operator's survey: not operation, so reports keep it apart.
    Surveying,
}

impl Phase {
    /// Every phase.
    pub const ALL: [Phase; 6] =
        [Phase::Starting, Phase::Searching, Phase::Converged, Phase::Fallback, Phase::Fixed, Phase::Surveying];

    /// Stable lower-case name, used in logs and on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Starting => "starting",
            Phase::Searching => "searching",
            Phase::Converged => "converged",
            Phase::Fallback => "fallback",
            Phase::Fixed => "fixed",
            Phase::Surveying => "surveying",
        }
    }
}

/// What an agent event reports (`fleet/<robot>/event`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A search started (the trigger in the detail).
    RetuneStarted,
    /// A search ended on a configuration.
    Converged,
    /// Back on the safe values after a safety condition.
    SafetyFallback,
    /// A cell was not tried because it is predicted to lose events.
    SkippedInfeasible,
    /// A sensor gave no valid reading.
    SensorError,
    /// The plant refused a frequency or a speed.
    ActuationError,
    /// A configuration change was applied.
    ConfigApplied,
    /// A configuration change was refused.
    ConfigRejected,
    /// An operator's survey started.
    SurveyStarted,
    /// A survey measured more cells.
    SurveyProgress,
    /// A survey ended; the configured controller is back.
    SurveyDone,
}

impl EventKind {
    /// Every kind.
    pub const ALL: [EventKind; 11] = [
        EventKind::RetuneStarted,
        EventKind::Converged,
        EventKind::SafetyFallback,
        EventKind::SkippedInfeasible,
        EventKind::SensorError,
        EventKind::ActuationError,
        EventKind::ConfigApplied,
        EventKind::ConfigRejected,
        EventKind::SurveyStarted,
        EventKind::SurveyProgress,
        EventKind::SurveyDone,
    ];

    /// The name on the wire and in the database.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::RetuneStarted => "retune_started",
            EventKind::Converged => "converged",
            EventKind::SafetyFallback => "safety_fallback",
            EventKind::SkippedInfeasible => "skipped_infeasible",
            EventKind::SensorError => "sensor_error",
            EventKind::ActuationError => "actuation_error",
            EventKind::ConfigApplied => "config_applied",
            EventKind::ConfigRejected => "config_rejected",
            EventKind::SurveyStarted => "survey_started",
            EventKind::SurveyProgress => "survey_progress",
            EventKind::SurveyDone => "survey_done",
        }
    }

    /// Whether the event tells of an operator's survey (its start, progress or end).
    pub fn is_survey(self) -> bool {
        matches!(self, EventKind::SurveyStarted | EventKind::SurveyProgress | EventKind::SurveyDone)
    }
}

/// A name of a closed vocabulary this build does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{vocabulary} must be one of {allowed}, got {name:?}")]
pub struct UnknownName {
    pub vocabulary: &'static str,
    pub name: String,
    pub allowed: String,
}

/// Parses a name of `all` (by `as_str`), or says which names there are.
fn parse_name<T: Copy>(
    vocabulary: &'static str,
    all: &[T],
    as_str: fn(T) -> &'static str,
    s: &str,
) -> Result<T, UnknownName> {
    all.iter().copied().find(|k| as_str(*k) == s).ok_or_else(|| UnknownName {
        vocabulary,
        name: s.chars().take(64).collect(),
        allowed: all.iter().map(|k| as_str(*k)).collect::<Vec<_>>().join(", "),
    })
}

impl std::str::FromStr for Phase {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, UnknownName> {
        parse_name("phase", &Phase::ALL, Phase::as_str, s)
    }
}

/// A phase as stored (the database's text column): the name, or the vocabulary's refusal.
impl TryFrom<String> for Phase {
    type Error = UnknownName;
    fn try_from(s: String) -> Result<Self, UnknownName> {
        s.parse()
    }
}

impl std::str::FromStr for EventKind {
    type Err = UnknownName;
    fn from_str(s: &str) -> Result<Self, UnknownName> {
        parse_name("event kind", &EventKind::ALL, EventKind::as_str, s)
    }
}

/// A command to a robot (`fleet/<robot>/command`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandKind {
    /// Measure every cell of the grid once, then return to the configured controller.
    Survey,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_on_the_wire_are_the_as_str_names() {
        for k in EventKind::ALL {
            assert_eq!(serde_json::to_string(&k).expect("json"), format!("\"{}\"", k.as_str()));
        }
        for p in Phase::ALL {
            assert_eq!(serde_json::to_string(&p).expect("json"), format!("\"{}\"", p.as_str()));
        }
        assert!(serde_json::from_str::<EventKind>("\"retuned\"").is_err(), "an unknown kind is refused");
        for k in EventKind::ALL {
            assert_eq!(k.as_str().parse::<EventKind>(), Ok(k));
        }
        for p in Phase::ALL {
            assert_eq!(p.as_str().parse::<Phase>(), Ok(p));
        }
        assert!("retuned".parse::<EventKind>().is_err_and(|e| e.to_string().contains("retune_started")));
    }
}

//! The configuration page: the form of the protocol's parameters, the pin, and the history with
//! what each change changed (old -> new).

use super::{PageError, Visitor};
use crate::http::AppState;
use crate::service::ReadError;
use crate::service::page::PageArgs;
use askama::Template;
use askama_web::WebTemplate;
use axum::extract::{Path, State};

/// One option of a select: the value sent, and what the operator reads.
struct Choice {
    value: String,
    label: String,
}

struct FieldView {
    name: &'static str,
    label: &'static str,
    value: String,
    range: String,
    choices: Vec<Choice>,
    /// How the page's script sends the value: `text`, `integer` or `number`.
    kind: &'static str,
}

/// Changes the page's history shows, newest first.
const HISTORY_SHOWN: u32 = 50;

struct AuditView {
    t_ms: i64,
    /// Who is known to have acted, and for a robot's row who it says asked.
    actor: String,
    claimed: Option<String>,
    outcome: String,
    changes: Vec<String>,
    detail: String,
}

/// One value, desired beside reported.
struct CompareView {
    label: &'static str,
    desired: String,
    reported: String,
    drift: bool,
}

#[derive(Template, WebTemplate)]
#[template(path = "config.html")]
pub(super) struct ConfigPage {
    signed_in: bool,
    user: String,
    operator: bool,
    id: String,
    state: String,
    /// Desired beside reported, per value (empty while nothing is desired).
    compare: Vec<CompareView>,
    drift: bool,
    /// The configuration's version, sent back as `If-Match` by "accept what the robot runs".
    version: i64,
    fields: Vec<FieldView>,
    pin_freqs: Vec<Choice>,
    pin_speeds: Vec<Choice>,
    pinned_freq: String,
    pinned_speed: String,
    audit: Vec<AuditView>,
}

/// A frequency as the dashboard shows it.
fn mhz(khz: u64) -> String {
    if khz.is_multiple_of(1000) { format!("{} MHz", khz / 1000) } else { format!("{:.1} MHz", khz as f64 / 1000.0) }
}

/// A configuration value as the history shows it (frequencies in MHz).
fn shown(name: &str, v: Option<&serde_json::Value>) -> String {
    match v {
        None | Some(serde_json::Value::Null) => "none".into(),
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(serde_json::Value::Number(n)) if name.ends_with("freq_khz") => n.as_u64().map_or(n.to_string(), mhz),
        Some(serde_json::Value::Object(o)) if name == "pinned" => format!(
            "{}, {} m/s",
            o.get("freq_khz").and_then(|f| f.as_u64()).map_or("?".into(), mhz),
            o.get("speed_mps").map_or("?".into(), |s| s.to_string())
        ),
        Some(other) => other.to_string(),
    }
}

/// What changed between two configurations (JSON objects): `name: old -> new` per field `new`
/// names (a proposal names what it changes; a whole configuration names everything).
fn changes(old: Option<&str>, new: &str) -> Vec<String> {
    let parse = |s: &str| serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(s).ok();
    let (Some(new), old) = (parse(new), old.and_then(parse)) else { return vec![] };
    let old = old.unwrap_or_default();
    let mut names: Vec<&String> = new.keys().collect();
    names.sort();
    names
        .into_iter()
        .filter(|n| !matches!(n.as_str(), "schema" | "actor") && old.get(*n) != new.get(*n))
        .map(|n| format!("{n}: {} → {}", shown(n, old.get(n)), shown(n, new.get(n))))
        .collect()
}

pub(super) async fn config(
    State(s): State<AppState>,
    v: Visitor,
    Path(id): Path<String>,
) -> Result<ConfigPage, PageError> {
    use proto::params::{ControllerKind, FieldKind, fields};
    let r = s.fleet.robot(&id).await?;
    let c = r.config.as_ref().ok_or_else(|| ReadError::NoGrid(r.id.clone()))?;
    let view = s.fleet.config_of(&r.id).await?;
    let state = match (view.drift.is_empty(), view.pending, view.desired.is_some()) {
        (false, _, _) => "drift",
        (true, true, _) => "pending",
        (true, false, true) => "applied",
        (true, false, false) => "reported",
    };
    // The form is the parameter list of the protocol crate: a new parameter appears here by itself.
    // It holds what the operator set (the desired state) where there is one, what the robot
    // reports otherwise; the comparison shows both.
    let reported = serde_json::to_value(view.reported.as_ref().unwrap_or(c)).unwrap_or_default();
    let desired = view.expected.as_ref().map(|e| serde_json::to_value(e).unwrap_or_default());
    let shown_values = desired.clone().unwrap_or_else(|| reported.clone());
    let compare = match &desired {
        None => Vec::new(),
        Some(d) => fields()
            .iter()
            .map(|f| (f.name, f.label))
            .chain(std::iter::once(("pinned", "Pinned configuration")))
            .map(|(name, label)| CompareView {
                label,
                desired: shown(name, d.get(name)),
                reported: shown(name, reported.get(name)),
                drift: view.drift.contains(&name),
            })
            .collect(),
    };
    let text = |v: &serde_json::Value| match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let same = |v: String| Choice { label: v.clone(), value: v };
    let freqs = || r.freqs_khz.iter().map(|k| Choice { value: k.to_string(), label: mhz(u64::from(*k)) });
    let speeds = || r.speeds_mps.iter().map(|v| Choice { value: v.to_string(), label: format!("{v} m/s") });
    let fields = fields()
        .into_iter()
        .map(|f| {
            let value = text(&shown_values[f.name]);
            let (choices, kind): (Vec<Choice>, &'static str) = match f.kind {
                FieldKind::Controller => (
                    ControllerKind::ALL
                        .iter()
                        .filter(|k| **k != ControllerKind::Oracle)
                        .map(|k| same(k.as_str().to_owned()))
                        .collect(),
                    "text",
                ),
                FieldKind::Frequency => (freqs().collect(), "integer"),
                FieldKind::Speed => (speeds().collect(), "number"),
                FieldKind::Integer => (vec![], "integer"),
                FieldKind::Number => (vec![], "number"),
            };
            FieldView { name: f.name, label: f.label, value, range: f.range, choices, kind }
        })
        .collect();
    let none = || std::iter::once(Choice { value: String::new(), label: "not pinned".into() });
    let pinned = view.expected.as_ref().map_or(c.pinned.as_ref(), |e| e.pinned.as_ref());
    // The newest changes, however long the history.
    let all = s.fleet.span(Some(0), Some(crate::service::bounds::MAX_UNIX_MS), 0)?;
    let audit = s
        .fleet
        .audit(Some(&r.id), all, &PageArgs::newest(HISTORY_SHOWN))
        .await?
        .items
        .into_iter()
        .map(|a| AuditView {
            t_ms: a.t_ms,
            actor: a.actor,
            claimed: a.claimed_actor,
            outcome: a.outcome.as_str().to_owned(),
            changes: changes(a.old.as_deref(), &a.new),
            detail: a.detail,
        })
        .collect();
    Ok(ConfigPage {
        signed_in: v.0.is_some(),
        user: v.name(),
        operator: v.operator(),
        id: r.id.clone(),
        state: state.into(),
        drift: !view.drift.is_empty(),
        version: view.version,
        compare,
        fields,
        pin_freqs: none().chain(freqs()).collect(),
        pin_speeds: none().chain(speeds()).collect(),
        pinned_freq: pinned.map(|p| p.freq_khz.to_string()).unwrap_or_default(),
        pinned_speed: pinned.map(|p| p.speed_mps.to_string()).unwrap_or_default(),
        audit,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_shows_what_changed_old_to_new() {
        let old = r#"{"schema":2,"entropy_threshold":0.25,"safe_freq_khz":2035200,"pinned":null,"controller":"paper"}"#;
        let new = r#"{"schema":2,"entropy_threshold":0.5,"safe_freq_khz":1267200,"pinned":{"freq_khz":345600,"speed_mps":0.2},"controller":"paper"}"#;
        assert_eq!(
            changes(Some(old), new),
            [
                "entropy_threshold: 0.25 → 0.5",
                "pinned: none → 345.6 MHz, 0.2 m/s",
                "safe_freq_khz: 2035.2 MHz → 1267.2 MHz",
            ]
        );
        assert_eq!(changes(None, r#"{"controller":"hs"}"#), ["controller: none → hs"]);
        // A proposal names only what it changes: the rest of the old configuration is not
        // shown as removed, and who asked is no value.
        assert_eq!(
            changes(Some(old), r#"{"schema":2,"actor":"ann","entropy_threshold":0.5}"#),
            ["entropy_threshold: 0.25 → 0.5"]
        );
        assert!(changes(Some(old), "not json").is_empty());
    }
}

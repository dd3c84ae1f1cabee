//! The fleet page at fleet scale: which robots need attention (offline, drifted, losing events, in
//! safety fallback), and a page of the fleet filtered, sorted (those needing attention first by
//! default) and cut, as the page renders it and its live stream pushes it. Pure: it orders views
//! the overview already made.

use super::robots::{FleetTotals, RobotView};
use super::{Fleet, ReadError};
use proto::vocab::Phase;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

/// Why a robot needs an operator's attention, most urgent first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Attention {
    /// Its liveliness is gone.
    Offline,
    /// On its safety configuration after a safety condition.
    Fallback,
    /// Its newest period lost camera events (throughput below 1).
    LosingEvents,
    /// It runs other values than its desired configuration.
    Drift,
}

impl Attention {
    pub const ALL: [Attention; 4] =
        [Attention::Offline, Attention::Fallback, Attention::LosingEvents, Attention::Drift];

    pub fn as_str(self) -> &'static str {
        match self {
            Attention::Offline => "offline",
            Attention::Fallback => "fallback",
            Attention::LosingEvents => "losing_events",
            Attention::Drift => "drift",
        }
    }

    /// What the page calls it.
    pub fn label(self) -> &'static str {
        match self {
            Attention::Offline => "offline",
            Attention::Fallback => "in fallback",
            Attention::LosingEvents => "losing events",
            Attention::Drift => "drifted",
        }
    }

    /// Why `r` needs attention (empty: it does not).
    pub fn of(r: &RobotView) -> Vec<Attention> {
        let mut out = Vec::new();
        if !r.online {
            out.push(Attention::Offline);
        }
        if r.phase == Some(Phase::Fallback) {
            out.push(Attention::Fallback);
        }
        if r.throughput.is_some_and(|t| t < 1.0) {
            out.push(Attention::LosingEvents);
        }
        if !r.drift.is_empty() {
            out.push(Attention::Drift);
        }
        out
    }
}

/// Which robots a fleet page shows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Show {
    #[default]
    All,
    /// Those needing attention for any reason.
    Attention,
    Online,
    Offline,
    Fallback,
    LosingEvents,
    Drift,
}

impl Show {
    pub const ALL: [Show; 7] =
        [Show::All, Show::Attention, Show::Online, Show::Offline, Show::Fallback, Show::LosingEvents, Show::Drift];

    /// Its name in a query string.
    pub fn as_str(self) -> &'static str {
        match self {
            Show::All => "all",
            Show::Attention => "attention",
            Show::Online => "online",
            Show::Offline => "offline",
            Show::Fallback => "fallback",
            Show::LosingEvents => "losing_events",
            Show::Drift => "drift",
        }
    }

    /// What the page's filter calls it.
    pub fn label(self) -> &'static str {
        match self {
            Show::All => "all robots",
            Show::Attention => "needing attention",
            Show::Online => "online",
            Show::Offline => "offline",
            Show::Fallback => "in fallback",
            Show::LosingEvents => "losing events",
            Show::Drift => "drifted",
        }
    }
}

/// How a fleet page is ordered.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Sort {
    /// Most urgent first (offline, fallback, losing events, drift), then by name.
    #[default]
    Attention,
    Name,
    /// Highest J/m of the last minute first (unknown last).
    #[serde(rename = "j_per_m")]
    JPerM,
    /// Most energy today first.
    Energy,
    /// Longest silent first.
    Seen,
}

impl Sort {
    pub const ALL: [Sort; 5] = [Sort::Attention, Sort::Name, Sort::JPerM, Sort::Energy, Sort::Seen];

    /// Its name in a query string.
    pub fn as_str(self) -> &'static str {
        match self {
            Sort::Attention => "attention",
            Sort::Name => "name",
            Sort::JPerM => "j_per_m",
            Sort::Energy => "energy",
            Sort::Seen => "seen",
        }
    }

    /// What the page's order menu calls it.
    pub fn label(self) -> &'static str {
        match self {
            Sort::Attention => "attention first",
            Sort::Name => "name",
            Sort::JPerM => "J/m (1 min), highest first",
            Sort::Energy => "energy today, most first",
            Sort::Seen => "longest silent first",
        }
    }
}

/// Robots a fleet page shows by default, and at most.
pub const PER_PAGE: u32 = 50;
pub const MAX_PER_PAGE: u32 = 500;
/// Highest page number asked for (the OpenAPI document's bound, `page`'s `maximum`: a fleet of
/// 500 million robots).
pub const MAX_PAGE_NUMBER: u32 = 1_000_000;
/// Longest name filter.
pub const MAX_QUERY: usize = 64;

/// A fleet page's question (the page's query string and its stream's).
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct FleetQuery {
    /// Robots whose id contains this (any case).
    #[param(max_length = 64)]
    pub q: Option<String>,
    /// Which robots (default all).
    #[param(inline)]
    pub show: Option<Show>,
    /// Their order (default: those needing attention first).
    #[param(inline)]
    pub sort: Option<Sort>,
    /// Page, from 1 (a page past the last gives the last).
    #[param(minimum = 1, maximum = 1_000_000)]
    pub page: Option<u32>,
    /// Robots a page (default 50, at most 500).
    #[param(minimum = 1, maximum = 500)]
    pub per_page: Option<u32>,
}

/// Robots needing attention, by reason (a robot counts under each of its reasons).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, ToSchema)]
pub struct AttentionCounts {
    pub any: usize,
    pub offline: usize,
    pub fallback: usize,
    pub losing_events: usize,
    pub drift: usize,
}

/// A page of the fleet: the whole fleet's totals and attention, the robots the query matched and
/// the page of them.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct FleetPageView {
    pub totals: FleetTotals,
    pub attention: AttentionCounts,
    /// Robots the filter matched, and the pages they fill.
    pub matched: usize,
    pub page: u32,
    pub pages: u32,
    pub per_page: u32,
    pub robots: Vec<RobotView>,
}

impl FleetQuery {
    /// The query checked: every bad argument named.
    pub fn check(&self) -> Result<(), ReadError> {
        let mut check = super::bounds::Check::default();
        check.text("q", self.q.as_deref(), MAX_QUERY);
        if self.page == Some(0) {
            check.fail("page", "pages start at 1".into());
        }
        if let Some(n) = self.page
            && n > MAX_PAGE_NUMBER
        {
            check.fail("page", format!("must be at most {MAX_PAGE_NUMBER}, got {n}"));
        }
        if let Some(n) = self.per_page
            && !(1..=MAX_PER_PAGE).contains(&n)
        {
            check.fail("per_page", format!("must be 1 to {MAX_PER_PAGE}, got {n}"));
        }
        check.done()
    }

    fn matches(&self, r: &RobotView, why: &[Attention]) -> bool {
        let shown = match self.show.unwrap_or_default() {
            Show::All => true,
            Show::Attention => !why.is_empty(),
            Show::Online => r.online,
            Show::Offline => why.contains(&Attention::Offline),
            Show::Fallback => why.contains(&Attention::Fallback),
            Show::LosingEvents => why.contains(&Attention::LosingEvents),
            Show::Drift => why.contains(&Attention::Drift),
        };
        let named = self.q.as_deref().is_none_or(|q| r.id.to_lowercase().contains(&q.to_lowercase()));
        shown && named
    }

    /// The page of `robots` (the whole fleet, by name) this query asks for.
    pub fn select(&self, robots: Vec<RobotView>) -> FleetPageView {
        let totals = FleetTotals::of(&robots);
        let mut attention = AttentionCounts::default();
        let mut rows: Vec<(Vec<Attention>, RobotView)> = Vec::new();
        for r in robots {
            let why = Attention::of(&r);
            attention.any += usize::from(!why.is_empty());
            for a in &why {
                *match a {
                    Attention::Offline => &mut attention.offline,
                    Attention::Fallback => &mut attention.fallback,
                    Attention::LosingEvents => &mut attention.losing_events,
                    Attention::Drift => &mut attention.drift,
                } += 1;
            }
            if self.matches(&r, &why) {
                rows.push((why, r));
            }
        }
        let desc = |x: Option<f64>| std::cmp::Reverse(x.map(ordered));
        match self.sort.unwrap_or_default() {
            // Fewer than four reasons sort after more urgent ones: compare the reasons as lists.
            Sort::Attention => rows.sort_by(|(a, x), (b, y)| {
                (a.is_empty(), a.as_slice()).cmp(&(b.is_empty(), b.as_slice())).then_with(|| x.id.cmp(&y.id))
            }),
            Sort::Name => rows.sort_by(|(_, x), (_, y)| x.id.cmp(&y.id)),
            Sort::JPerM => rows.sort_by(|(_, x), (_, y)| {
                (x.j_per_m_last_minute.is_none(), desc(x.j_per_m_last_minute), &x.id).cmp(&(
                    y.j_per_m_last_minute.is_none(),
                    desc(y.j_per_m_last_minute),
                    &y.id,
                ))
            }),
            Sort::Energy => rows.sort_by(|(_, x), (_, y)| {
                (desc(Some(x.energy_today_j)), &x.id).cmp(&(desc(Some(y.energy_today_j)), &y.id))
            }),
            Sort::Seen => rows.sort_by(|(_, x), (_, y)| (x.last_seen_ms, &x.id).cmp(&(y.last_seen_ms, &y.id))),
        }
        let per_page = self.per_page.unwrap_or(PER_PAGE).clamp(1, MAX_PER_PAGE);
        let matched = rows.len();
        let pages = (matched as u32).div_ceil(per_page).max(1);
        let page = self.page.unwrap_or(1).clamp(1, pages);
        let robots =
            rows.into_iter().skip(((page - 1) * per_page) as usize).take(per_page as usize).map(|(_, r)| r).collect();
        FleetPageView { totals, attention, matched, page, pages, per_page, robots }
    }

    /// The query string of this query on another page (for the page's links).
    pub fn on_page(&self, page: u32) -> String {
        let mut args = form_urlencoded::Serializer::new(String::new());
        if let Some(q) = self.q.as_deref().filter(|q| !q.is_empty()) {
            args.append_pair("q", q);
        }
        if let Some(s) = self.show.filter(|s| *s != Show::All) {
            args.append_pair("show", s.as_str());
        }
        if let Some(s) = self.sort.filter(|s| *s != Sort::Attention) {
            args.append_pair("sort", s.as_str());
        }
        if page > 1 {
            args.append_pair("page", &page.to_string());
        }
        if let Some(n) = self.per_page.filter(|n| *n != PER_PAGE) {
            args.append_pair("per_page", &n.to_string());
        }
        args.finish()
    }
}

/// An f64 that orders (NaN never reaches here: views hold finite figures or none).
fn ordered(x: f64) -> i64 {
    let bits = x.to_bits() as i64;
    if bits < 0 { bits ^ i64::MAX } else { bits }
}

impl Fleet {
    /// The page of the fleet `q` asks for.
    pub async fn fleet_page(&self, q: &FleetQuery) -> Result<FleetPageView, ReadError> {
        q.check()?;
        Ok(q.select(self.fleet_overview().await?.robots))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot: (id, online, phase, throughput, drifted, J/m, energy today, last seen).
    fn robot(
        id: &str,
        online: bool,
        phase: Phase,
        throughput: f64,
        drift: bool,
        jpm: Option<f64>,
        seen: i64,
    ) -> RobotView {
        RobotView {
            id: id.into(),
            online,
            phase: Some(phase),
            throughput: Some(throughput),
            drift: if drift { vec!["entropy_threshold"] } else { vec![] },
            j_per_m_last_minute: jpm,
            energy_today_j: jpm.unwrap_or(0.0) * 100.0,
            last_seen_ms: Some(seen),
            ..RobotView::default()
        }
    }

    fn fleet() -> Vec<RobotView> {
        vec![
            robot("a-ok", true, Phase::Converged, 1.0, false, Some(3.0), 50),
            robot("b-drift", true, Phase::Converged, 1.0, true, Some(9.0), 40),
            robot("c-off", false, Phase::Converged, 1.0, false, None, 10),
            robot("d-lossy", true, Phase::Searching, 0.7, false, Some(5.0), 30),
            robot("e-fallback", true, Phase::Fallback, 1.0, true, Some(4.0), 20),
            robot("f-ok", true, Phase::Converged, 1.0, false, Some(1.0), 60),
        ]
    }

    fn ids(v: &FleetPageView) -> Vec<&str> {
        v.robots.iter().map(|r| r.id.as_str()).collect()
    }

    #[test]
    fn pages_filter_sort_and_put_attention_first() {
        let q = |show, sort, text: Option<&str>, page, per_page| FleetQuery {
            q: text.map(str::to_owned),
            show,
            sort,
            page,
            per_page,
        };
        let cases: Vec<(FleetQuery, Vec<&str>, usize, u32)> = vec![
            // Default: offline, then fallback (with drift), losing events, drift, then the rest by name.
            (FleetQuery::default(), vec!["c-off", "e-fallback", "d-lossy", "b-drift", "a-ok", "f-ok"], 6, 1),
            (q(Some(Show::Attention), None, None, None, None), vec!["c-off", "e-fallback", "d-lossy", "b-drift"], 4, 1),
            (q(Some(Show::Drift), Some(Sort::Name), None, None, None), vec!["b-drift", "e-fallback"], 2, 1),
            (
                q(Some(Show::Online), Some(Sort::JPerM), None, None, None),
                vec!["b-drift", "d-lossy", "e-fallback", "a-ok", "f-ok"],
                5,
                1,
            ),
            // Unknown J/m last whatever the order.
            (
                q(None, Some(Sort::JPerM), None, None, None),
                vec!["b-drift", "d-lossy", "e-fallback", "a-ok", "f-ok", "c-off"],
                6,
                1,
            ),
            (q(None, Some(Sort::Energy), None, Some(2), Some(4)), vec!["f-ok", "c-off"], 6, 2),
            (q(None, Some(Sort::Seen), None, Some(1), Some(2)), vec!["c-off", "e-fallback"], 6, 3),
            (q(None, None, Some("OK"), None, None), vec!["a-ok", "f-ok"], 2, 1),
            // A page past the end shows the last one.
            (q(None, Some(Sort::Name), None, Some(9), Some(4)), vec!["e-fallback", "f-ok"], 6, 2),
            (q(Some(Show::Fallback), None, Some("zzz"), None, None), vec![], 0, 1),
        ];
        for (query, want, matched, pages) in cases {
            let got = query.select(fleet());
            assert_eq!(ids(&got), want, "{query:?}");
            assert_eq!((got.matched, got.pages), (matched, pages), "{query:?}");
            assert_eq!(got.totals.robots, 6, "the totals are the whole fleet's: {query:?}");
        }
    }

    #[test]
    fn attention_is_counted_over_the_whole_fleet_by_reason() {
        let v = FleetQuery { q: Some("a-".into()), ..FleetQuery::default() }.select(fleet());
        assert_eq!(v.attention, AttentionCounts { any: 4, offline: 1, fallback: 1, losing_events: 1, drift: 2 });
        assert_eq!(Attention::of(&fleet()[4]), [Attention::Fallback, Attention::Drift]);
    }

    #[test]
    fn a_bad_query_names_each_argument() {
        let bad = FleetQuery { q: Some("x".repeat(65)), page: Some(0), per_page: Some(501), ..FleetQuery::default() };
        let Err(ReadError::Invalid(problems)) = bad.check() else { panic!("refused") };
        let fields: Vec<&str> = problems.iter().map(|p| p.field.as_str()).collect();
        assert_eq!(fields, ["q", "page", "per_page"]);
        assert!(FleetQuery::default().check().is_ok());
    }

    #[test]
    fn links_keep_the_query_and_leave_out_defaults() {
        let q = FleetQuery {
            q: Some("rob ot".into()),
            show: Some(Show::Drift),
            sort: Some(Sort::Attention),
            page: Some(3),
            per_page: Some(50),
        };
        assert_eq!(q.on_page(2), "q=rob+ot&show=drift&page=2");
        assert_eq!(FleetQuery::default().on_page(1), "");
        let names: Vec<String> = Sort::ALL
            .iter()
            .map(|s| serde_json::to_value(s).expect("json").as_str().unwrap_or("").to_owned())
            .collect();
        assert_eq!(names, Sort::ALL.map(Sort::as_str), "the query string's names are serde's");
        let names: Vec<String> = Show::ALL
            .iter()
            .map(|s| serde_json::to_value(s).expect("json").as_str().unwrap_or("").to_owned())
            .collect();
        assert_eq!(names, Show::ALL.map(Show::as_str));
    }
}

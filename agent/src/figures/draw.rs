//! The figures as SVG text (plotters' SVG backend; text is laid out by the viewer's sans-serif).

use super::{FiguresError, POLICIES, Space, TracePoint, savings};
use crate::bench::BenchReport;
use crate::plant::sim::Profile;
use plotters::coord::CoordTranslate;
use plotters::coord::ranged1d::SegmentValue;
use plotters::drawing::DrawingAreaErrorKind;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

const FONT: &str = "sans-serif";

fn fail<E: std::fmt::Display>(figure: &str) -> impl Fn(E) -> FiguresError + '_ {
    move |e| FiguresError::Draw { figure: figure.to_owned(), reason: e.to_string() }
}

/// The series' legend, boxed, at `position`.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    e: &impl Fn(DrawingAreaErrorKind<DB::ErrorType>) -> FiguresError,
) -> Result<(), FiguresError> {
    chart
        .configure_series_labels()
        .position(position)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .label_font((FONT, 13))
        .draw()
        .map_err(e)
}

/// Cell colour: green on the plateau, from yellow to red as events are lost.
fn throughput_colour(throughput: f64, feasible: bool) -> RGBColor {
    if feasible {
        return RGBColor(198, 232, 196);
    }
    let t = throughput.clamp(0.0, 1.0);
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * t).round() as u8;
    RGBColor(mix(214, 250), mix(64, 224), mix(52, 120))
}

fn policy_colour(i: usize) -> RGBColor {
    [
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(255, 127, 14),
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
    ][i % 6]
}

/// The configuration space: cells coloured by throughput, J/m printed in feasible ones, the
/// frontier boxed, the optimum ringed.
pub fn space(profile: &Profile, space: &Space) -> Result<String, FiguresError> {
    let name = format!("space-{}-{}", space.environment, space.app);
    let e = fail(&name);
    let grid = &profile.grid;
    let (levels, freqs) = (grid.speeds.len(), grid.freqs.len());
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let caption =
            format!("{} / {}: throughput over the grid, J/m in cells that lose no event", space.environment, space.app);
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, (FONT, 18))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(70)
            .build_cartesian_2d((0..levels).into_segmented(), (0..freqs).into_segmented())
            .map_err(&e)?;
        let speed = |v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(i) if *i < levels => format!("{:.2}", grid.speeds[*i].0),
            _ => String::new(),
        };
        let mhz = |v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(i) if *i < freqs => format!("{}", grid.freqs[*i].0 / 1000),
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(levels)
            .y_labels(freqs)
            .x_label_formatter(&speed)
            .y_label_formatter(&mhz)
            .x_desc("speed (m/s)")
            .y_desc("CPU frequency (MHz)")
            .draw()
            .map_err(&e)?;
        let corners = |c: crate::control::Cell| {
            [
                (SegmentValue::Exact(c.level), SegmentValue::Exact(c.freq)),
                (SegmentValue::Exact(c.level + 1), SegmentValue::Exact(c.freq + 1)),
            ]
        };
        chart
            .draw_series(
                space
                    .cells
                    .iter()
                    .map(|c| Rectangle::new(corners(c.cell), throughput_colour(c.throughput, c.feasible).filled())),
            )
            .map_err(&e)?;
        let centred = TextStyle::from((FONT, 11).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
        chart
            .draw_series(space.cells.iter().map(|c| {
                let at = (SegmentValue::CenterOf(c.cell.level), SegmentValue::CenterOf(c.cell.freq));
                let label =
                    if c.feasible { format!("{:.1}", c.j_per_m) } else { format!("{:.0}%", 100.0 * c.throughput) };
                Text::new(label, at, centred.clone())
            }))
            .map_err(&e)?;
        chart
            .draw_series(space.frontier().iter().map(|c| Rectangle::new(corners(c.cell), BLACK.stroke_width(2))))
            .map_err(&e)?
            .label("frontier (lowest feasible frequency per speed)")
            .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], BLACK.stroke_width(2)));
        if let Some(opt) = space.optimum() {
            chart
                .draw_series(std::iter::once(Rectangle::new(corners(opt.cell), RGBColor(31, 119, 180).stroke_width(5))))
                .map_err(&e)?
                .label(format!("optimum: {:.2} J/m", opt.j_per_m))
                .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], RGBColor(31, 119, 180).stroke_width(4)));
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, &e)?;
        root.present().map_err(&e)?;
    }
    Ok(svg)
}

/// J/m along the frontier against speed, one line per app: one interior minimum each.
pub fn frontier(profile: &Profile, environment: &str, spaces: &[&Space]) -> Result<String, FiguresError> {
    let name = format!("frontier-{environment}");
    let e = fail(&name);
    let lines: Vec<(String, Vec<(f64, f64)>)> = spaces
        .iter()
        .map(|s| {
            let points = s.frontier().iter().map(|c| (profile.grid.speeds[c.cell.level].0, c.j_per_m)).collect();
            (s.app.clone(), points)
        })
        .collect();
    let all: Vec<(f64, f64)> = lines.iter().flat_map(|(_, p)| p.iter().copied()).collect();
    let x_max = all.iter().map(|p| p.0).fold(0.0, f64::max) * 1.05;
    let y_max = all.iter().map(|p| p.1).fold(0.0, f64::max) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{environment}: J/m along the frontier (each app at its lowest feasible frequency)"),
                (FONT, 16),
            )
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..x_max.max(0.1), 0.0..y_max.max(1.0))
            .map_err(&e)?;
        chart.configure_mesh().x_desc("speed (m/s)").y_desc("J/m").draw().map_err(&e)?;
        for (i, (app, points)) in lines.iter().enumerate() {
            let colour = policy_colour(i + 3);
            chart
                .draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2)))
                .map_err(&e)?
                .label(app.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled()))).map_err(&e)?;
            if let Some(&best) = points.iter().min_by(|a, b| a.1.total_cmp(&b.1)) {
                chart.draw_series(std::iter::once(Circle::new(best, 7, colour.stroke_width(2)))).map_err(&e)?;
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, &e)?;
        root.present().map_err(&e)?;
    }
    Ok(svg)
}

/// A panel of grouped bars: its title, and one label per group.
struct Panel {
    title: String,
    groups: Vec<String>,
}

/// Panels side by side of grouped bars, one bar per policy; `value(panel, group, policy)`.
fn bars(
    name: &str,
    caption: &str,
    y_desc: &str,
    panels: &[Panel],
    value: &dyn Fn(usize, usize, usize) -> Option<f64>,
) -> Result<String, FiguresError> {
    let e = fail(name);
    let n = POLICIES.len();
    let y_max = panels
        .iter()
        .enumerate()
        .flat_map(|(k, panel)| (0..panel.groups.len()).flat_map(move |g| (0..n).filter_map(move |p| value(k, g, p))))
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.25;
    // Room under the bars for the group labels.
    let y_min = -0.07 * y_max;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (320 * panels.len().max(2) as u32, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let root = root.titled(caption, (FONT, 16)).map_err(&e)?;
        let areas = root.split_evenly((1, panels.len()));
        for (k, (panel, area)) in panels.iter().zip(&areas).enumerate() {
            let groups = panel.groups.len().max(1);
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, (FONT, 14))
                .margin(8)
                .x_label_area_size(8)
                .y_label_area_size(if k == 0 { 56 } else { 40 })
                .build_cartesian_2d(0.0..groups as f64, y_min..y_max)
                .map_err(&e)?;
            let mut mesh = chart.configure_mesh();
            mesh.disable_x_mesh()
                .x_labels(0)
                .y_label_formatter(&|y| if *y < 0.0 { String::new() } else { format!("{y:.1}") });
            if k == 0 {
                mesh.y_desc(y_desc);
            }
            mesh.draw().map_err(&e)?;
            let width = 0.8 / n as f64;
            for (p, policy) in POLICIES.iter().enumerate() {
                let colour = policy_colour(p);
                let series = chart
                    .draw_series((0..panel.groups.len()).filter_map(|g| {
                        let v = value(k, g, p)?;
                        let x0 = g as f64 + 0.1 + p as f64 * width;
                        Some(Rectangle::new([(x0, 0.0), (x0 + 0.9 * width, v)], colour.filled()))
                    }))
                    .map_err(&e)?;
                if k == 0 {
                    series
                        .label(policy.as_str())
                        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], colour.filled()));
                }
            }
            let centred = TextStyle::from((FONT, 12).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
            chart
                .draw_series(
                    panel
                        .groups
                        .iter()
                        .enumerate()
                        .map(|(g, label)| Text::new(label.clone(), (g as f64 + 0.5, y_min / 2.0), centred.clone())),
                )
                .map_err(&e)?;
            if k == 0 {
                legend(&mut chart, SeriesLabelPosition::UpperLeft, &e)?;
            }
        }
        root.present().map_err(&e)?;
    }
    Ok(svg)
}

fn environments(report: &BenchReport) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in &report.runs {
        if !out.contains(&r.environment) {
            out.push(r.environment.clone());
        }
    }
    out
}

/// Mean throughput per policy per environment (over the apps).
pub fn throughput(report: &BenchReport) -> Result<String, FiguresError> {
    let envs = environments(report);
    let value = |_: usize, g: usize, p: usize| {
        let runs: Vec<f64> = report
            .runs
            .iter()
            .filter(|r| r.environment == envs[g] && r.controller == POLICIES[p].as_str())
            .map(|r| r.throughput_mean)
            .collect();
        (!runs.is_empty()).then(|| runs.iter().sum::<f64>() / runs.len() as f64)
    };
    let panels = [Panel { title: "mean over the apps".to_owned(), groups: envs.clone() }];
    bars("throughput", "Throughput per policy and environment (1: no event lost)", "throughput", &panels, &value)
}

/// Mission J/m per policy, app and environment (a panel per environment, with the frontier's
/// savings in its title).
pub fn energy(report: &BenchReport) -> Result<String, FiguresError> {
    let envs = environments(report);
    let ours = savings(report, "frontier");
    let panels: Vec<Panel> = envs
        .iter()
        .map(|env| {
            let mut groups: Vec<String> = Vec::new();
            for r in report.runs.iter().filter(|r| &r.environment == env) {
                if !groups.contains(&r.app) {
                    groups.push(r.app.clone());
                }
            }
            let saved = ours.iter().find(|(e, _)| e == env).map_or(0.0, |(_, s)| *s);
            Panel { title: format!("{env}: frontier saves {saved:+.1} %"), groups }
        })
        .collect();
    let value = |k: usize, g: usize, p: usize| {
        report
            .runs
            .iter()
            .find(|r| r.environment == envs[k] && r.app == panels[k].groups[g] && r.controller == POLICIES[p].as_str())
            .map(|r| r.j_per_m)
    };
    bars("energy", "Mission J/m per policy, app and environment (saved: mean vs HS, AS, AS*)", "J/m", &panels, &value)
}

/// CPU and motor power and speed over one mission: the climb, then steady operation.
pub fn mission(points: &[TracePoint], app: &str, environment: &str) -> Result<String, FiguresError> {
    let e = fail("mission");
    let t_max = points.last().map_or(1.0, |p| p.t_s).max(1.0);
    let p_max = points.iter().map(|p| p.cpu_w.max(p.motor_w)).fold(0.0, f64::max).max(0.1) * 1.1;
    let v_max = points.iter().map(|p| p.speed_mps).fold(0.0, f64::max).max(0.1) * 1.1;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (960, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let (top, bottom) = root.split_vertically(300);
        let mut power = ChartBuilder::on(&top)
            .caption(format!("frontier on {environment} / {app}: power and speed over the mission"), (FONT, 16))
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..t_max, 0.0..p_max)
            .map_err(&e)?;
        power.configure_mesh().y_desc("power (W)").draw().map_err(&e)?;
        for (label, colour, get) in [
            ("CPU", RGBColor(31, 119, 180), (|p: &TracePoint| p.cpu_w) as fn(&TracePoint) -> f64),
            ("motor", RGBColor(214, 39, 40), |p: &TracePoint| p.motor_w),
        ] {
            power
                .draw_series(LineSeries::new(points.iter().map(|p| (p.t_s, get(p))), colour.stroke_width(1)))
                .map_err(&e)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
        }
        legend(&mut power, SeriesLabelPosition::UpperRight, &e)?;
        let mut speed = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0.0..t_max, 0.0..v_max)
            .map_err(&e)?;
        speed.configure_mesh().x_desc("time (s)").y_desc("speed (m/s)").draw().map_err(&e)?;
        speed
            .draw_series(LineSeries::new(points.iter().map(|p| (p.t_s, p.speed_mps)), BLACK.stroke_width(1)))
            .map_err(&e)?;
        root.present().map_err(&e)?;
    }
    Ok(svg)
}

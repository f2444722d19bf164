//! `tlroa plot`: the paper's figures as PNG and SVG.
//!
//! - `PREFIX-phase-plane.{png,svg}` (Fig. 9): the TLRoA of every ramp rate
//!   in the (δ, ω) plane, δ wrapped to (−π, π] (with the polygons' ±2π
//!   images), and the post-clearing fault trajectory of each ramp (the
//!   fault-on state through the clearing jump) with its crossings of the
//!   boundary, the critical clearing times, marked.
//! - `PREFIX-clearing.{png,svg}` (Fig. 8): fault-on δ and ω against the
//!   clearing time, without the jump (fault-on) and with it (post-clearing),
//!   and the stable clearing windows per ramp as bands.
//!
//! - `PREFIX-answer.{png,svg}`: what the tool answers, in one picture (the
//!   README's): per ramp rate, the clearing times after inception that are
//!   stable (green) and not (red), with the critical clearing times, over
//!   the phase plane that explains them.
//!
//! Text is drawn with a bundled DejaVu Sans through `ab_glyph`, so no system
//! font (fontconfig) is needed: plots render the same headless and in CI.

use super::engine::compute_table;
use super::params::ParamArgs;
use anyhow::{anyhow, Context, Result};
use clap::Args;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use tlroa::assessment::{all_windows, FaultOnPrediction, RampWindows};
use tlroa::model::pll::wrap_angle;
use tlroa::table::TlroaTable;

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

#[derive(Debug, Args)]
pub struct PlotArgs {
    #[command(flatten)]
    pub params: ParamArgs,
    /// Directory for the figures (created if missing).
    #[arg(long = "out-dir", default_value = ".")]
    pub out_dir: PathBuf,
    /// File name prefix of the figures.
    #[arg(long, default_value = "tlroa")]
    pub prefix: String,
    /// Figure width [px].
    #[arg(long, default_value_t = 1200)]
    pub width: u32,
    /// Figure height [px].
    #[arg(long, default_value_t = 900)]
    pub height: u32,
    /// Clearing-time samples along the trajectory.
    #[arg(long, default_value_t = 4000)]
    pub samples: usize,
    /// Only these figures (repeatable; default all three).
    #[arg(long = "figure", value_enum)]
    pub figures: Vec<Figure>,
}

/// The colour of the `k`-th ramp rate: the palette the viewer uses too
/// (`tlroa::style`: no green, no red, so no ramp reads as a verdict).
fn ramp_color(k: usize) -> RGBColor {
    let [r, g, b] = tlroa::style::ramp(k);
    RGBColor(r, g, b)
}

/// Everything the figures show, computed once.
struct Figures {
    /// The converter and fault, in a line.
    what: String,
    table: TlroaTable,
    windows: Vec<RampWindows>,
    /// Clearing times [s since inception].
    t: Vec<f64>,
    /// Fault-on (δ, ω) at each clearing time (no jump).
    fault_on: Vec<[f64; 2]>,
    /// Post-clearing (δ, ω) per ramp rate at each clearing time.
    post: Vec<Vec<[f64; 2]>>,
    /// Post-clearing (δ, ω) at each critical clearing time, per ramp.
    crossings: Vec<Vec<(f64, [f64; 2])>>,
}

impl Figures {
    /// The jump and the plane at t = 0+ depend only on the currents, not on
    /// the ramp rate, so the ramps usually share one post-clearing curve.
    fn shared_post(&self) -> bool {
        self.post.iter().all(|c| {
            c.iter()
                .zip(&self.post[0])
                .all(|(a, b)| (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9)
        })
    }

    fn compute(args: &PlotArgs) -> Result<Figures> {
        let settings = args.params.resolve()?;
        let table = compute_table(&settings)?;
        let horizon = settings.horizon_s;
        let pred = FaultOnPrediction::from_pre_fault(&table.params, &table.scenario, horizon)?;
        let windows = all_windows(&pred, &table);
        let n = args.samples.max(10);
        let t: Vec<f64> = (0..n)
            .map(|i| horizon * i as f64 / (n - 1) as f64)
            .collect();
        let xy = |v: tlroa::model::Vec2| [v[0], v[1]];
        let fault_on = t.iter().map(|&s| xy(pred.plane_at(s))).collect();
        let post = table
            .entries
            .iter()
            .map(|e| {
                t.iter()
                    .map(|&s| xy(pred.post_clearing_point(e, s)))
                    .collect()
            })
            .collect();
        let crossings = table
            .entries
            .iter()
            .zip(&windows)
            .map(|(e, w)| {
                w.critical_clearing_times_s
                    .iter()
                    .map(|&c| (c, xy(pred.post_clearing_point(e, c))))
                    .collect()
            })
            .collect();
        let what = format!(
            "SCR {:.2}, X/R {:.1}, PLL kp {} ki {}; fault V_g = {} pu, i_q = {} pu",
            settings.scr,
            settings.x_over_r,
            settings.kp,
            settings.ki,
            settings.fault_vg_pu,
            settings.fault_iq_pu
        );
        Ok(Figures {
            what,
            table,
            windows,
            t,
            fault_on,
            post,
            crossings,
        })
    }
}

fn label(ramp_a_per_s: f64) -> String {
    format!("{:.1} kA/s", ramp_a_per_s / 1e3)
}

/// Split a wrapped-angle curve where it jumps by more than π, so that no
/// line is drawn across the plot at a wrap.
fn wrapped_segments(points: &[[f64; 2]]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    let mut prev: Option<f64> = None;
    for p in points {
        let d = wrap_angle(p[0]);
        if prev.is_some_and(|q| (d - q).abs() > PI) {
            out.push(Vec::new());
        }
        prev = Some(d);
        if let Some(seg) = out.last_mut() {
            seg.push((d, p[1]));
        }
    }
    out.retain(|s| s.len() > 1);
    out
}

/// Clip a closed polygon to `lo ≤ x ≤ hi` (Sutherland–Hodgman on two
/// edges): plotters clamps out-of-range points onto the border instead.
fn clip_polygon_x(poly: &[(f64, f64)], lo: f64, hi: f64) -> Vec<(f64, f64)> {
    let mut pts = poly.to_vec();
    for (edge, keep_above) in [(lo, true), (hi, false)] {
        let inside = |p: &(f64, f64)| if keep_above { p.0 >= edge } else { p.0 <= edge };
        let mut out = Vec::with_capacity(pts.len());
        for i in 0..pts.len() {
            let a = pts[i];
            let b = pts[(i + 1) % pts.len()];
            let cut = |a: (f64, f64), b: (f64, f64)| {
                let s = (edge - a.0) / (b.0 - a.0);
                (edge, a.1 + s * (b.1 - a.1))
            };
            match (inside(&a), inside(&b)) {
                (true, true) => out.push(b),
                (true, false) => out.push(cut(a, b)),
                (false, true) => {
                    out.push(cut(a, b));
                    out.push(b);
                }
                (false, false) => {}
            }
        }
        pts = out;
        if pts.is_empty() {
            break;
        }
    }
    pts
}

/// The parts of a closed outline inside `lo ≤ x ≤ hi`, as open polylines.
fn clip_outline_x(poly: &[(f64, f64)], lo: f64, hi: f64) -> Vec<Vec<(f64, f64)>> {
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut run: Vec<(f64, f64)> = Vec::new();
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        // Parametric clip of the segment a→b to the slab.
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        let dx = b.0 - a.0;
        if dx.abs() < 1e-300 {
            if a.0 < lo || a.0 > hi {
                t0 = 1.0;
                t1 = 0.0;
            }
        } else {
            let (ta, tb) = ((lo - a.0) / dx, (hi - a.0) / dx);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        if t0 > t1 {
            if run.len() > 1 {
                runs.push(std::mem::take(&mut run));
            }
            run.clear();
            continue;
        }
        let at = |t: f64| (a.0 + t * dx, a.1 + t * (b.1 - a.1));
        if t0 > 0.0 || run.is_empty() {
            if run.len() > 1 {
                runs.push(std::mem::take(&mut run));
            }
            run = vec![at(t0)];
        }
        run.push(at(t1));
        if t1 < 1.0 {
            runs.push(std::mem::take(&mut run));
        }
    }
    if run.len() > 1 {
        runs.push(run);
    }
    runs
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

fn draw_phase_plane<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figures) -> Result<()> {
    root.fill(&WHITE).map_err(err)?;
    // ω range: the TLRoAs, with room; the trajectory leaves it late in a
    // long fault and is clipped there.
    let (mut wmin, mut wmax) = (f64::INFINITY, f64::NEG_INFINITY);
    for e in &f.table.entries {
        for p in e.tlroa.vertices() {
            wmin = wmin.min(p[1]);
            wmax = wmax.max(p[1]);
        }
    }
    let pad = 0.15 * (wmax - wmin);
    let (wmin, wmax) = (wmin - pad, wmax + pad);
    let mut chart = ChartBuilder::on(root)
        .caption(
            "TLRoA per ramp rate and the post-clearing fault trajectory",
            ("sans-serif", 26),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(65)
        .build_cartesian_2d(-PI..PI, wmin..wmax)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("δ [rad], wrapped to (−π, π]")
        .y_desc("ω [rad/s]")
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for (k, e) in f.table.entries.iter().enumerate() {
        let c = ramp_color(k);
        // The region repeats every 2π in δ: draw the images that reach into view.
        for shift in [-2.0 * PI, 0.0, 2.0 * PI] {
            let poly: Vec<(f64, f64)> = e
                .tlroa
                .vertices()
                .iter()
                .map(|p| (p[0] + shift, p[1]))
                .collect();
            let fill = clip_polygon_x(&poly, -PI, PI);
            if fill.len() < 3 {
                continue;
            }
            chart
                .draw_series(std::iter::once(Polygon::new(fill, c.mix(0.12))))
                .map_err(err)?;
            for (n, run) in clip_outline_x(&poly, -PI, PI).into_iter().enumerate() {
                let s = chart
                    .draw_series(LineSeries::new(run, c.stroke_width(2)))
                    .map_err(err)?;
                if shift == 0.0 && n == 0 {
                    s.label(format!("TLRoA {}", label(e.ramp_a_per_s)))
                        .legend(move |(x, y)| {
                            Rectangle::new([(x, y - 6), (x + 20, y + 6)], c.mix(0.5).filled())
                        });
                }
            }
        }
    }
    let grey = RGBColor(160, 160, 160);
    for (n, seg) in wrapped_segments(&f.fault_on).into_iter().enumerate() {
        let s = chart
            .draw_series(LineSeries::new(seg, grey.stroke_width(2)))
            .map_err(err)?;
        if n == 0 {
            s.label("fault-on trajectory (no jump)")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], grey));
        }
    }
    let shared = f.shared_post();
    let dark = RGBColor(30, 30, 30);
    for (k, curve) in f.post.iter().enumerate() {
        let c = ramp_color(k);
        if !shared || k == 0 {
            let (line, name) = if shared {
                (dark, "post-clearing state (every ramp rate)".to_string())
            } else {
                (
                    c,
                    format!(
                        "post-clearing state, {}",
                        label(f.table.entries[k].ramp_a_per_s)
                    ),
                )
            };
            for (n, seg) in wrapped_segments(curve).into_iter().enumerate() {
                let s = chart
                    .draw_series(LineSeries::new(seg, line.stroke_width(2)))
                    .map_err(err)?;
                if n == 0 {
                    s.label(name.clone()).legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], line.stroke_width(2))
                    });
                }
            }
        }
        for (tc, p) in &f.crossings[k] {
            let at = (wrap_angle(p[0]), p[1]);
            chart
                .draw_series([
                    Circle::new(at, 6, BLACK.filled()),
                    Circle::new(at, 4, c.filled()),
                ])
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{tc:.3} s ({})", label(f.table.entries[k].ramp_a_per_s)),
                    (at.0 + 0.05, at.1),
                    ("sans-serif", 15).into_font().color(&c),
                )))
                .map_err(err)?;
        }
    }
    // Clearing at inception: where every trajectory starts.
    if let Some(p) = f.post.first().and_then(|c| c.first()) {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (wrap_angle(p[0]), p[1]),
                8,
                BLACK.filled(),
            )))
            .map_err(err)?
            .label("cleared at inception (t = 0)")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// (legend, colour, δ(t_c) unwrapped, ω(t_c)).
type Curve = (String, RGBColor, Vec<(f64, f64)>, Vec<(f64, f64)>);

fn draw_clearing<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figures) -> Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            "Fault-on δ and ω against the clearing time (stable windows shaded)",
            ("sans-serif", 24),
        )
        .map_err(err)?;
    let (top, bottom) = root.split_vertically(root.dim_in_pixel().1 / 2);
    let horizon = f.t.last().copied().unwrap_or(1.0);
    // δ unwrapped: the fault-on angle runs down through −π several times.
    let unwrapped = |c: &[[f64; 2]]| -> Vec<(f64, f64)> {
        let mut acc = Vec::with_capacity(c.len());
        let mut prev: Option<f64> = None;
        let mut off = 0.0;
        for (t, p) in f.t.iter().zip(c) {
            if let Some(q) = prev {
                off += wrap_angle(p[0] - q) - (p[0] - q);
            }
            prev = Some(p[0]);
            acc.push((*t, p[0] + off));
        }
        acc
    };
    let series: Vec<Curve> = std::iter::once((
        "fault-on (no jump)".to_string(),
        RGBColor(170, 170, 170),
        unwrapped(&f.fault_on),
        f.t.iter()
            .zip(&f.fault_on)
            .map(|(t, p)| (*t, p[1]))
            .collect(),
    ))
    .chain(f.post.iter().enumerate().filter_map(|(k, c)| {
        let shared = f.shared_post();
        if shared && k > 0 {
            return None;
        }
        let (name, color) = if shared {
            (
                "with the clearing jump (every ramp rate)".to_string(),
                RGBColor(30, 30, 30),
            )
        } else {
            (
                format!(
                    "with the clearing jump, {}",
                    label(f.table.entries[k].ramp_a_per_s)
                ),
                ramp_color(k),
            )
        };
        Some((
            name,
            color,
            unwrapped(c),
            f.t.iter().zip(c).map(|(t, p)| (*t, p[1])).collect(),
        ))
    }))
    .collect();
    for (panel, area, desc) in [(0, &top, "δ [rad], unwrapped"), (1, &bottom, "ω [rad/s]")] {
        let pick = |s: &Curve| {
            if panel == 0 {
                s.2.clone()
            } else {
                s.3.clone()
            }
        };
        let (lo, hi) = series
            .iter()
            .flat_map(pick)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, y)| {
                (lo.min(y), hi.max(y))
            });
        let pad = 0.08 * (hi - lo).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(0.0..horizon, (lo - pad)..(hi + pad))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("clearing time [s after fault inception]")
            .y_desc(desc)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(err)?;
        // Stable windows: one band per ramp, stacked in the panel's height.
        let n = f.windows.len().max(1) as f64;
        let band = (hi + pad - (lo - pad)) / n;
        for (k, w) in f.windows.iter().enumerate() {
            let y0 = lo - pad + band * k as f64;
            let c = ramp_color(k);
            chart
                .draw_series(w.stable_intervals_s.iter().map(|iv| {
                    Rectangle::new([(iv[0], y0), (iv[1], y0 + band)], c.mix(0.12).filled())
                }))
                .map_err(err)?
                .label(format!("stable if cleared here, {}", label(w.ramp_a_per_s)))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 6), (x + 20, y + 6)], c.mix(0.4).filled())
                });
        }
        for (name, c, d, o) in &series {
            let pts = if panel == 0 { d.clone() } else { o.clone() };
            let c = *c;
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(err)?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        for (k, w) in f.windows.iter().enumerate() {
            let c = ramp_color(k);
            for &tc in &w.critical_clearing_times_s {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        [(tc, lo - pad), (tc, hi + pad)],
                        c.mix(0.6).stroke_width(1),
                    )))
                    .map_err(err)?;
            }
        }
        chart
            .configure_series_labels()
            .position(if panel == 0 {
                SeriesLabelPosition::LowerLeft
            } else {
                SeriesLabelPosition::UpperLeft
            })
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// The figures `tlroa plot` draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Figure {
    /// Fig. 9: the TLRoAs and the post-clearing trajectory.
    PhasePlane,
    /// Fig. 8: δ and ω against the clearing time.
    Clearing,
    /// The windows per ramp rate over the phase plane (the README's picture).
    Answer,
}

impl Figure {
    fn stem(self) -> &'static str {
        match self {
            Figure::PhasePlane => "phase-plane",
            Figure::Clearing => "clearing",
            Figure::Answer => "answer",
        }
    }
}

/// Per ramp rate, a lane over the clearing time: green where clearing is
/// stable, red where not, the critical clearing times written at the edges.
fn draw_windows<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, f: &Figures) -> Result<()> {
    let green = {
        let [r, g, b] = tlroa::style::STABLE_GREEN;
        RGBColor(r, g, b)
    };
    let red = {
        let [r, g, b] = tlroa::style::UNSTABLE_RED;
        RGBColor(r, g, b)
    };
    let n = f.windows.len();
    let horizon = f.t.last().copied().unwrap_or(1.0);
    let labels: Vec<String> = f.windows.iter().map(|w| label(w.ramp_a_per_s)).collect();
    let mut chart = ChartBuilder::on(area)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(95)
        .build_cartesian_2d(0.0..horizon, -0.6..(n as f64 - 0.4))
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(n.max(1))
        .y_label_formatter(&|y| {
            // Lane k (from the top) sits at y = n − 1 − k.
            let k = n as f64 - 1.0 - y.round();
            if (y - y.round()).abs() < 1e-6 && k >= 0.0 && (k as usize) < labels.len() {
                labels[k as usize].clone()
            } else {
                String::new()
            }
        })
        .x_desc("fault cleared this long after it began [s]")
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for (k, w) in f.windows.iter().enumerate() {
        let y = (n - 1 - k) as f64;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(0.0, y - 0.28), (horizon, y + 0.28)],
                red.filled(),
            )))
            .map_err(err)?;
        chart
            .draw_series(
                w.stable_intervals_s.iter().map(|iv| {
                    Rectangle::new([(iv[0], y - 0.28), (iv[1], y + 0.28)], green.filled())
                }),
            )
            .map_err(err)?;
        for &tc in &w.critical_clearing_times_s {
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{tc:.3}"),
                    (tc, y + 0.3),
                    ("sans-serif", 14).into_font().color(&BLACK).pos(
                        plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Bottom,
                        ),
                    ),
                )))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// The README's picture: the windows per ramp rate, then the phase plane.
fn draw_answer<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figures) -> Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            "When may the fault be cleared so that the converter stays in sync? Per post-fault ramp rate:",
            ("sans-serif", 24),
        )
        .map_err(err)?;
    let (_, h) = root.dim_in_pixel();
    let lanes_h = (110 + 60 * f.windows.len() as u32).min(h / 2);
    let (top, bottom) = root.split_vertically(lanes_h);
    let (top, note) = top.split_vertically(lanes_h - 24);
    draw_windows(&top, f)?;
    note.draw(&Text::new(
        format!(
            "green: cleared then, the PLL re-synchronises; red: it slips poles.   {}",
            f.what
        ),
        (110, 2),
        ("sans-serif", 15).into_font().color(&RGBColor(70, 70, 70)),
    ))
    .map_err(err)?;
    draw_phase_plane(&bottom, f)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    f: &Figures,
    which: Figure,
) -> Result<()> {
    match which {
        Figure::PhasePlane => draw_phase_plane(root, f),
        Figure::Clearing => draw_clearing(root, f),
        Figure::Answer => draw_answer(root, f),
    }
}

/// Write one figure as PNG and SVG.
fn write_both(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    f: &Figures,
    which: Figure,
) -> Result<Vec<PathBuf>> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw(&root, f, which).with_context(|| png.display().to_string())?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw(&root, f, which).with_context(|| svg.display().to_string())?;
    }
    Ok(vec![png, svg])
}

pub fn plot(args: &PlotArgs) -> Result<()> {
    if args.width < 200 || args.height < 200 || args.width > 10_000 || args.height > 10_000 {
        anyhow::bail!(
            "figure size {}×{} px is outside 200…10000",
            args.width,
            args.height
        );
    }
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("the bundled font does not load"))?;
    let f = Figures::compute(args)?;
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("cannot create {}", args.out_dir.display()))?;
    let size = (args.width, args.height);
    let which = if args.figures.is_empty() {
        vec![Figure::PhasePlane, Figure::Clearing, Figure::Answer]
    } else {
        args.figures.clone()
    };
    let mut written = Vec::new();
    for fig in which {
        let stem = format!("{}-{}", args.prefix, fig.stem());
        written.extend(write_both(&args.out_dir, &stem, size, &f, fig)?);
    }
    for p in written {
        println!("{}", p.display());
    }
    // The figures show the ramp rates that have a TLRoA; say which do not.
    for r in f.table.ramps().filter_map(|r| r.err()) {
        eprintln!(
            "tlroa: ramp {:.1} kA/s is not in the figures, its TLRoA is NOT KNOWN: {}",
            r.ramp_a_per_s / 1e3,
            r.reason
        );
    }
    Ok(())
}

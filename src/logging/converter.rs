//! What the viewer shows of one converter, for the eye: measurements and
//! estimate, the phase and verdict lanes, the margin lines, the phase-plane
//! markers and trajectories, the clearing-window lanes and the event log.
//! One [`ConverterView`] per converter id remembers what changed; the logger
//! routes each push to its converter's view (a farm overview can sit beside
//! them, reading the same verdicts).
//!
//! Colours come from [`crate::style`]: a verdict is green (stable if cleared
//! now), red (not) or grey (not known) wherever it is drawn; ramp rates are
//! told apart by colours that are none of these.

use super::paths;
use super::rejections::RejectionTally;
use super::{predicted_trajectory, TRAJECTORY_PERIOD_S};
use crate::assessment::post_clearing_point;
use crate::model::pll::{wrap_angle, Inputs, PllModel};
use crate::monitor::{BadInput, Output};
use crate::style::{self, Rgb, Verdict};
use crate::table::TlroaTable;
use crate::wire::{ClearingWindows, ConverterMeasurement, Phase, StabilityMargin};
use rerun::RecordingStream;
use std::time::Instant;

/// What every converter's view draws with.
pub(super) struct Scene {
    pub rec: RecordingStream,
    pub table: Option<TlroaTable>,
    pub model: Option<PllModel>,
    /// y of the phase plane is −ω / this (see [`paths`]).
    pub omega_scale_rad_s: f64,
    /// The region of the phase plane worth drawing: the TLRoAs' bounding
    /// box with a margin of half its size ([min, max] plane coordinates);
    /// trajectories are cut where they leave it, so that a run-away does
    /// not zoom the view out of the picture.
    pub plane_box: Option<[[f32; 2]; 2]>,
}

impl Scene {
    /// (δ, ω) → the 2D view's coordinates.
    pub fn plane_xy(&self, delta: f64, omega: f64) -> [f32; 2] {
        [delta as f32, (-omega / self.omega_scale_rad_s) as f32]
    }

    fn in_box(&self, p: [f32; 2]) -> bool {
        self.plane_box.is_none_or(|[lo, hi]| {
            (lo[0]..=hi[0]).contains(&p[0]) && (lo[1]..=hi[1]).contains(&p[1])
        })
    }

    /// The bounding box of `table`'s TLRoAs, see [`Self::plane_box`].
    pub fn box_of(&self, table: &TlroaTable) -> Option<[[f32; 2]; 2]> {
        let mut lo = [f32::INFINITY; 2];
        let mut hi = [f32::NEG_INFINITY; 2];
        for e in &table.entries {
            for v in e.tlroa.vertices() {
                let p = self.plane_xy(v[0], v[1]);
                for i in 0..2 {
                    lo[i] = lo[i].min(p[i]);
                    hi[i] = hi[i].max(p[i]);
                }
            }
        }
        if !(lo[0] < hi[0] && lo[1] < hi[1]) {
            return None;
        }
        let pad = [0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1])];
        Some([
            [lo[0] - pad[0], lo[1] - pad[1]],
            [hi[0] + pad[0], hi[1] + pad[1]],
        ])
    }

    /// A logging failure never stops the monitor.
    pub fn ok<E: std::fmt::Display>(&self, r: Result<(), E>) {
        if let Err(e) = r {
            log::warn!("rerun: {e}");
        }
    }
}

pub(super) fn color(rgb: Rgb) -> rerun::Color {
    let [r, g, b] = rgb;
    rerun::Color::from_rgb(r, g, b)
}

/// The phase lane's states and colours (none of them green, the red of
/// [`style::UNSTABLE_RED`] or its grey, except a phase not known).
const PHASES: [(Option<Phase>, &str, Rgb); 5] = [
    (Some(Phase::Normal), "NORMAL", [90, 130, 190]),
    (Some(Phase::Fault), "FAULT", [255, 127, 14]),
    (Some(Phase::Recovery), "RECOVERY", [230, 200, 40]),
    (Some(Phase::LostSync), "LOST SYNC", [130, 0, 60]),
    (None, "UNKNOWN", style::UNKNOWN_GREY),
];

pub(super) fn phase_name(p: u8) -> &'static str {
    let known = Phase::try_from(p).ok();
    PHASES
        .iter()
        .find(|(ph, _, _)| *ph == known)
        .map_or("UNKNOWN", |x| x.1)
}

/// Widths of the margin lines per ramp, in table order: the lines share
/// their verdict's colours, so the width tells them apart (with the legend).
const MARGIN_WIDTHS_PT: [f32; 3] = [1.5, 3.0, 4.5];

/// One converter's view.
#[derive(Debug, Default)]
pub(super) struct ConverterView {
    named: bool,
    /// Ramp rates whose lanes and lines are configured [A/s].
    ramps: Vec<f64>,
    phase: Option<u8>,
    /// The last verdict drawn per ramp rate [A/s].
    verdicts: Vec<(f64, Verdict)>,
    last_trajectory_s: f64,
    /// Rejections not summarised yet.
    rejections: Option<RejectionTally>,
}

impl ConverterView {
    /// Everything for the eye of one push of this converter (the events
    /// apart: [`Self::event_line`], [`Self::reject`]).
    pub fn log(&mut self, s: &Scene, m: &ConverterMeasurement, out: &Output) {
        let id = m.converter_id.as_str();
        self.name(s, id);
        let scalar = |what: &str, v: &[f64]| {
            s.rec.log(
                paths::measurement(id, what),
                &rerun::Scalars::new(v.to_vec()),
            )
        };
        s.ok(scalar("voltage", &[m.v_d, m.v_q]));
        s.ok(scalar("current", &[m.i_d, m.i_q]));
        s.ok(scalar("pll_angle", &[m.pll_angle]));
        s.ok(scalar("pll_frequency", &[m.pll_frequency]));
        if let Some(est) = &out.estimate {
            let delta = wrap_angle(est.delta_rad);
            for (what, v) in [
                ("delta", delta),
                ("omega", est.omega_rad_s),
                ("v_g", est.v_g_v),
            ] {
                s.ok(s
                    .rec
                    .log(paths::estimate(id, what), &rerun::Scalars::single(v)));
            }
            // Unlabelled: the label would sit on the post-clearing markers'.
            let state = rerun::Points2D::new([s.plane_xy(delta, est.omega_rad_s)])
                .with_colors([rerun::Color::from_rgb(230, 230, 230)])
                .with_radii([rerun::Radius::new_ui_points(3.0)]);
            s.ok(s.rec.log(paths::fault_on_state(id), &state));
        }
        if let Some(margin) = &out.margin {
            self.margin(s, margin, out);
        }
        if !out.windows.is_empty() {
            window_lanes(s, id, &out.windows, out.margin.as_ref());
        }
        if let Some(t) = &mut self.rejections {
            t.saw(m.stamp.as_secs_f64());
        }
        let cleared = out
            .events
            .iter()
            .any(|e| matches!(e, crate::monitor::Event::FaultCleared { .. }));
        if cleared {
            // The trajectory of the actual clearing instant stays on screen.
            self.trajectories(s, m, out, true);
        } else if out
            .margin
            .as_ref()
            .is_some_and(|mg| mg.phase == Phase::Fault as u8)
        {
            self.trajectories(s, m, out, false);
        }
    }

    /// What the node decided between measurements (a stale margin: grey,
    /// the distance NaN).
    pub fn status(&mut self, s: &Scene, out: &Output) {
        if let Some(margin) = &out.margin {
            self.name(s, &margin.converter_id);
            self.margin(s, margin, out);
        }
    }

    /// Series names and the phase lane's colours, once (static).
    fn name(&mut self, s: &Scene, id: &str) {
        if self.named {
            return;
        }
        self.named = true;
        let lines = |names: &[&str]| rerun::SeriesLines::new().with_names(names.to_vec());
        for (path, names) in [
            (
                paths::measurement(id, "voltage"),
                &["v_d [V]", "v_q [V]"][..],
            ),
            (paths::measurement(id, "current"), &["i_d [A]", "i_q [A]"]),
            (paths::measurement(id, "pll_angle"), &["θ_pll [rad]"]),
            (paths::measurement(id, "pll_frequency"), &["ω_pll [rad/s]"]),
            (paths::estimate(id, "delta"), &["δ [rad]"]),
            (paths::estimate(id, "omega"), &["ω [rad/s]"]),
            (paths::estimate(id, "v_g"), &["|v_g| [V]"]),
        ] {
            s.ok(s.rec.log_static(path, &lines(names)));
        }
        let phases = rerun::StateConfiguration::new()
            .with_values(PHASES.map(|p| p.1))
            .with_colors(PHASES.map(|p| color(p.2)));
        s.ok(s.rec.log_static(paths::phase_lane(id), &phases));
    }

    /// The verdict lane's states and the margin line's name of a ramp rate,
    /// once per ramp rate (static).
    fn name_ramp(&mut self, s: &Scene, id: &str, k: usize, ramp_a_per_s: f64) {
        if self.ramps.contains(&ramp_a_per_s) {
            return;
        }
        self.ramps.push(ramp_a_per_s);
        let label = paths::ramp_label(ramp_a_per_s);
        let lane = rerun::StateConfiguration::new()
            .with_values(Verdict::ALL.map(Verdict::word))
            .with_labels(Verdict::ALL.map(|v| format!("{label}: {}", v.word())))
            .with_colors(Verdict::ALL.map(|v| color(v.color())));
        s.ok(s
            .rec
            .log_static(paths::stable_lane(id, ramp_a_per_s), &lane));
        // Name and width only: the colour is temporal (the verdict's), and
        // a static colour would hide it.
        let line = rerun::SeriesLines::new()
            .with_names([format!("{label} [rad]")])
            .with_widths([MARGIN_WIDTHS_PT[k % MARGIN_WIDTHS_PT.len()]]);
        s.ok(s
            .rec
            .log_static(paths::margin_distance(id, ramp_a_per_s), &line));
    }

    fn margin(&mut self, s: &Scene, margin: &StabilityMargin, out: &Output) {
        let id = margin.converter_id.as_str();
        if self.phase != Some(margin.phase) {
            self.phase = Some(margin.phase);
            let st = rerun::StateChange::single(phase_name(margin.phase));
            s.ok(s.rec.log(paths::phase_lane(id), &st));
        }
        for (k, r) in margin.ramps.iter().enumerate() {
            self.name_ramp(s, id, k, r.ramp_rate);
            let v = Verdict::of(margin, r);
            let path = paths::margin_distance(id, r.ramp_rate);
            let last = self.verdicts.iter_mut().find(|x| x.0 == r.ramp_rate);
            let changed = match last {
                Some(x) if x.1 == v => false,
                Some(x) => {
                    x.1 = v;
                    true
                }
                None => {
                    self.verdicts.push((r.ramp_rate, v));
                    true
                }
            };
            if changed {
                let st = rerun::StateChange::single(v.word());
                s.ok(s.rec.log(paths::stable_lane(id, r.ramp_rate), &st));
                let c = rerun::SeriesLines::update_fields().with_colors([color(v.color())]);
                s.ok(s.rec.log(path.clone(), &c));
            }
            s.ok(s
                .rec
                .log(path, &rerun::Scalars::single(r.boundary_distance)));
        }
        // The post-clearing state of each ramp if cleared now, in its
        // verdict's colour: one disc per ramp, the first ramp's the largest
        // (the ramps usually share the point: concentric rings), and one
        // label that says them all.
        let (Some(table), Some(model), Some(est)) = (&s.table, &s.model, &out.estimate) else {
            return;
        };
        let fault = fault_inputs(table, margin, est.inputs());
        let n = table.entries.len();
        let mut points = Vec::with_capacity(n);
        let mut colors = Vec::with_capacity(n);
        let mut radii = Vec::with_capacity(n);
        let mut words = Vec::with_capacity(n);
        for (k, e) in table.entries.iter().enumerate() {
            let v = margin
                .ramps
                .iter()
                .find(|r| (r.ramp_rate - e.ramp_a_per_s).abs() < 0.5)
                .map_or(Verdict::Unknown, |r| Verdict::of(margin, r));
            let p = post_clearing_point(model, &fault, e, &est.state());
            points.push(s.plane_xy(wrap_angle(p[0]), p[1]));
            colors.push(color(v.color()));
            radii.push(rerun::Radius::new_ui_points(4.0 + 3.0 * (n - k) as f32));
            words.push(format!(
                "{} {}",
                paths::ramp_label(e.ramp_a_per_s),
                v.word()
            ));
        }
        let mut labels = vec![String::new(); n];
        if let Some(first) = labels.first_mut() {
            *first = format!("cleared now: {}", words.join(", "));
        }
        let arch = rerun::Points2D::new(points)
            .with_colors(colors)
            .with_radii(radii)
            .with_labels(labels);
        s.ok(s.rec.log(paths::post_clearing(id), &arch));
    }

    /// The predicted post-clearing trajectory per ramp, in the ramp's
    /// colour (its TLRoA's), at most every [`TRAJECTORY_PERIOD_S`] (always
    /// when `force`).
    fn trajectories(&mut self, s: &Scene, m: &ConverterMeasurement, out: &Output, force: bool) {
        let (Some(table), Some(model), Some(est)) = (&s.table, &s.model, &out.estimate) else {
            return;
        };
        let t = m.stamp.as_secs_f64();
        if !force && t - self.last_trajectory_s < TRAJECTORY_PERIOD_S {
            return;
        }
        self.last_trajectory_s = t;
        let Some(margin) = &out.margin else { return };
        let fault = fault_inputs(table, margin, est.inputs());
        for (k, e) in table.entries.iter().enumerate() {
            let p = post_clearing_point(model, &fault, e, &est.state());
            let strip = predicted_trajectory(&e.system, &p, table.scenario.settle_s);
            let shift = wrap_angle(p[0]) - p[0];
            let mut xy = strip.iter().map(|q| s.plane_xy(q[0] + shift, q[1]));
            let first = xy.next();
            let xy: Vec<[f32; 2]> = first
                .into_iter()
                .chain(xy.take_while(|p| s.in_box(*p)))
                .collect();
            let arch = rerun::LineStrips2D::new([xy])
                .with_colors([color(style::ramp(k))])
                .with_radii([rerun::Radius::new_ui_points(0.75)]);
            s.ok(s
                .rec
                .log(paths::trajectory(&m.converter_id, e.ramp_a_per_s), &arch));
        }
    }

    /// One line of the event log (everything but rejections).
    pub fn event_line(&self, s: &Scene, id: &str, text: &str, level: &str) {
        let arch = rerun::TextLog::new(text).with_level(level);
        s.ok(s.rec.log(paths::events(id), &arch));
    }

    /// Count a rejected input; true when this opened a new summary period.
    pub fn reject(&mut self, reason: BadInput, stamp_s: f64, now: Instant) -> bool {
        let opened = self.rejections.is_none();
        self.rejections
            .get_or_insert_with(|| RejectionTally::new(stamp_s, now))
            .add(reason);
        opened
    }

    /// Write the rejection summary if its period is over (or `force`);
    /// true when nothing is left to summarise.
    pub fn summarise_rejections(&mut self, s: &Scene, id: &str, now: Instant, force: bool) -> bool {
        let Some(t) = &self.rejections else {
            return true;
        };
        if !force && !t.due(now) {
            return false;
        }
        self.event_line(s, id, &t.summary(), rerun::TextLogLevel::WARN);
        self.rejections = None;
        true
    }
}

/// The fault inputs behind a post-clearing point: measured during a fault,
/// the table's fault otherwise (as the monitor does for NORMAL margins).
fn fault_inputs(table: &TlroaTable, margin: &StabilityMargin, measured: Inputs) -> Inputs {
    if margin.phase == Phase::Fault as u8 {
        measured
    } else {
        Inputs::from(table.scenario.fault)
    }
}

/// Lanes of the predicted clearing windows (x = s since inception), one
/// per ramp rate: red where clearing would not be stable, green over the
/// stable windows, and a dark marker at now.
fn window_lanes(
    s: &Scene,
    id: &str,
    windows: &[ClearingWindows],
    margin: Option<&StabilityMargin>,
) {
    // y points down in the 2D view: the first ramp's lane on top.
    // Lanes close together: the view fits the data by its width (a 4:1 view).
    let gap = 0.06_f32;
    let mut strips: Vec<Vec<[f32; 2]>> = Vec::new();
    let mut colors = Vec::new();
    let mut radii = Vec::new();
    let mut labels = Vec::new();
    let mut names = Vec::new();
    for (k, w) in windows.iter().enumerate() {
        let y = gap * (k as f32 + 1.0);
        strips.push(vec![[0.0, y], [w.horizon as f32, y]]);
        colors.push(color(style::UNSTABLE_RED));
        radii.push(rerun::Radius::new_ui_points(2.0));
        labels.push(String::new());
        // Above the lane's middle, where the whole name is in view.
        names.push((
            [0.5 * w.horizon as f32, y - 0.4 * gap],
            paths::ramp_label(w.ramp_rate),
        ));
        for (a, b) in w.window_start.iter().zip(&w.window_end) {
            strips.push(vec![[*a as f32, y], [*b as f32, y]]);
            colors.push(color(style::STABLE_GREEN));
            radii.push(rerun::Radius::new_ui_points(4.0));
            labels.push(String::new());
        }
    }
    // The lanes' names at their start, apart from the lines.
    let names_arch = rerun::Points2D::new(names.iter().map(|n| n.0))
        .with_labels(names.iter().map(|n| n.1.clone()))
        .with_radii([rerun::Radius::new_ui_points(0.5)])
        .with_colors([rerun::Color::from_rgb(230, 230, 230)]);
    s.ok(s.rec.log(paths::window_lane_names(id), &names_arch));
    if let Some(mg) = margin {
        let x = mg.fault_elapsed as f32;
        strips.push(vec![
            [x, gap * 0.5],
            [x, gap * (windows.len() as f32 + 0.5)],
        ]);
        colors.push(rerun::Color::from_rgb(230, 230, 230));
        radii.push(rerun::Radius::new_ui_points(1.5));
        labels.push("now".to_string());
    }
    let arch = rerun::LineStrips2D::new(strips)
        .with_colors(colors)
        .with_labels(labels)
        .with_radii(radii);
    s.ok(s.rec.log(paths::window_lanes(id), &arch));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_by_name() {
        assert_eq!(phase_name(200), "UNKNOWN");
        assert_eq!(phase_name(Phase::LostSync as u8), "LOST SYNC");
        assert_eq!(phase_name(Phase::Normal as u8), "NORMAL");
    }
}

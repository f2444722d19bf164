//! Rerun logging (feature `rerun`): an observer of the monitor.
//!
//! [`RerunLogger::log`] takes what [`crate::monitor::Monitor::push`] took and
//! returned and logs it twice: for the eye (scalars, the phase plane with
//! every TLRoA, lanes, the event log, laid out by [`blueprint`]) and for the
//! machine (`replay/…` rows, [`record`]), so `tlroa replay` can read the
//! inputs back ([`readback`]), run the monitor again and compare. The core
//! never imports this module; entity paths live in [`paths`].
//!
//! Sinks: a file, a live viewer (gRPC), a spawned viewer, any of them at
//! once ([`Sinks`]). Dropping the logger flushes; call [`RerunLogger::flush`]
//! before exiting on a signal so that the file is complete.

pub mod blueprint;
pub mod paths;
pub mod readback;
pub mod record;

use crate::assessment::post_clearing_point;
use crate::integration::{Tolerances, Trajectory};
use crate::model::pll::{wrap_angle, Inputs, PllModel};
use crate::model::{PlanarSystem, Settings, Vec2};
use crate::monitor::{Event, MonitorConfig, Output};
use crate::table::TlroaTable;
use crate::wire::{ClearingWindows, ConverterMeasurement, Phase, StabilityMargin};
use paths::ReplayKind;
use record::{stamp_ns, EventLine};
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeCell};
use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::PathBuf;

/// Application id of every `tlroa` recording (the viewer groups by it).
pub const APP_ID: &str = "tlroa";

/// How often the predicted post-clearing trajectory is recomputed during a
/// fault [s of stamp time]: each one is a forward integration of
/// ramp + settle seconds, and 40 Hz is smooth enough to watch.
pub const TRAJECTORY_PERIOD_S: f64 = 0.025;
/// Points per predicted trajectory.
pub const TRAJECTORY_POINTS: usize = 300;

/// Where the recording goes; any combination.
#[derive(Debug, Clone, Default)]
pub struct Sinks {
    /// Write an `.rrd` file.
    pub save: Option<PathBuf>,
    /// Stream to a running viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    pub connect: Option<String>,
    /// Start a viewer (the `rerun` executable on PATH) and stream to it.
    pub spawn: bool,
}

impl Sinks {
    pub fn any(&self) -> bool {
        self.save.is_some() || self.connect.is_some() || self.spawn
    }
}

/// Why the logger could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum LoggingError {
    #[error("cannot write the recording {path}: {message}")]
    File { path: String, message: String },
    #[error("bad viewer URL {url:?}: {message} (want e.g. rerun+http://127.0.0.1:9876/proxy)")]
    Url { url: String, message: String },
    #[error("cannot spawn the Rerun viewer: {0}")]
    Spawn(String),
    #[error("rerun: {0}")]
    Stream(String),
}

/// Per-converter state of the logger (what changed since the last sample).
#[derive(Debug, Default)]
struct ConverterView {
    phase: Option<u8>,
    stable: Vec<Option<&'static str>>,
    last_trajectory_s: f64,
    named: bool,
}

/// The Rerun observer of a monitor.
pub struct RerunLogger {
    rec: RecordingStream,
    table: Option<TlroaTable>,
    model: Option<PllModel>,
    omega_scale_rad_s: f64,
    seq: u64,
    /// Stamps are epoch time (timestamps) rather than run time (durations);
    /// fixed by the first measurement so the timeline keeps one type.
    epoch_stamps: Option<bool>,
    converters: HashMap<String, ConverterView>,
}

/// Colours of the ramp rates, in table order (and of their TLRoAs).
const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
];

fn ramp_color(k: usize) -> rerun::Color {
    let [r, g, b] = PALETTE[k % PALETTE.len()];
    rerun::Color::from_rgb(r, g, b)
}

fn phase_name(p: u8) -> &'static str {
    match Phase::try_from(p) {
        Ok(Phase::Normal) => "NORMAL",
        Ok(Phase::Fault) => "FAULT",
        Ok(Phase::Recovery) => "RECOVERY",
        Ok(Phase::LostSync) => "LOST SYNC",
        Err(_) => "UNKNOWN",
    }
}

impl RerunLogger {
    /// Open the sinks and send the default blueprint.
    pub fn new(recording_name: &str, sinks: &Sinks) -> Result<Self, LoggingError> {
        let mut out: Vec<Box<dyn LogSink>> = Vec::new();
        if let Some(path) = &sinks.save {
            let sink = FileSink::new(path).map_err(|e| LoggingError::File {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
            out.push(Box::new(sink));
        }
        let mut urls = Vec::new();
        if let Some(url) = &sinks.connect {
            urls.push(url.clone());
        }
        if sinks.spawn {
            let info = rerun::spawn(&rerun::SpawnOptions::default())
                .map_err(|e| LoggingError::Spawn(e.to_string()))?;
            urls.push(format!("rerun+http://127.0.0.1:{}/proxy", info.port));
        }
        for url in urls {
            let uri = match url.parse::<rerun::external::re_uri::RedapUri>() {
                Ok(rerun::external::re_uri::RedapUri::Proxy(u)) => u,
                Ok(_) => {
                    return Err(LoggingError::Url {
                        url,
                        message: "not a /proxy endpoint".into(),
                    })
                }
                Err(e) => {
                    return Err(LoggingError::Url {
                        url,
                        message: e.to_string(),
                    })
                }
            };
            out.push(Box::new(GrpcSink::new(uri)));
        }
        let rec = RecordingStreamBuilder::new(APP_ID)
            .recording_name(recording_name)
            .with_default_blueprint(blueprint::default_blueprint())
            .set_sinks(out)
            .map_err(|e| LoggingError::Stream(e.to_string()))?;
        Ok(Self::from_stream(rec))
    }

    /// Wrap a stream made elsewhere (tests use a memory sink).
    pub fn from_stream(rec: RecordingStream) -> Self {
        // Our own wall-clock timeline replaces the SDK's implicit ones.
        rec.set_log_tick_enabled(false);
        rec.set_log_time_enabled(false);
        RerunLogger {
            rec,
            table: None,
            model: None,
            omega_scale_rad_s: 10.0,
            seq: 0,
            epoch_stamps: None,
            converters: HashMap::new(),
        }
    }

    pub fn stream(&self) -> &RecordingStream {
        &self.rec
    }

    /// Record the parameters the run used, so replay can use them too.
    pub fn log_settings(&self, settings: &Settings, monitor: &MonitorConfig) {
        let json = serde_json::to_string_pretty(settings).unwrap_or_default();
        self.static_text(paths::SETTINGS, &json, "application/json");
        let cfg = serde_json::to_string_pretty(&monitor_config_json(monitor)).unwrap_or_default();
        self.static_text(paths::MONITOR_CONFIG, &cfg, "application/json");
    }

    /// Record the bench scenario a run came from.
    pub fn log_scenario(&self, toml: &str) {
        self.static_text(paths::SCENARIO, toml, "text/plain");
    }

    fn static_text(&self, path: &str, text: &str, media: &str) {
        let doc = rerun::TextDocument::new(text).with_media_type(media);
        self.ok(self.rec.log_static(path, &doc));
    }

    /// The TLRoA polygons of every ramp rate (static), in the phase plane.
    pub fn log_table(&mut self, table: &TlroaTable) {
        self.omega_scale_rad_s = table.scenario.omega_scale_rad_s;
        for (k, e) in table.entries.iter().enumerate() {
            let mut strip: Vec<[f32; 2]> = e
                .tlroa
                .vertices()
                .iter()
                .map(|p| self.plane_xy(p[0], p[1]))
                .collect();
            if let Some(first) = strip.first().copied() {
                strip.push(first);
            }
            let arch = rerun::LineStrips2D::new([strip])
                .with_colors([ramp_color(k)])
                .with_radii([rerun::Radius::new_ui_points(1.5)])
                .with_labels([format!("TLRoA {}", paths::ramp_label(e.ramp_a_per_s))]);
            self.ok(self.rec.log_static(paths::tlroa(e.ramp_a_per_s), &arch));
        }
        self.model = Some(PllModel::new(&table.params));
        self.table = Some(table.clone());
        // Configuration and polygons first in the file, before any sample.
        self.ok(self.rec.flush_blocking());
    }

    /// (δ, ω) → the 2D view's coordinates (see [`paths`]).
    fn plane_xy(&self, delta: f64, omega: f64) -> [f32; 2] {
        [delta as f32, (-omega / self.omega_scale_rad_s) as f32]
    }

    /// Log one push: its measurement and everything it produced.
    pub fn log(&mut self, m: &ConverterMeasurement, out: &Output) {
        self.seq += 1;
        let seq = self.seq;
        let id = m.converter_id.as_str();
        let ns = stamp_ns(m.stamp);
        let epoch = *self
            .epoch_stamps
            .get_or_insert(m.stamp.sec as i64 >= paths::EPOCH_STAMP_MIN_S);
        let rec = self.rec.clone();
        rec.set_time_sequence(paths::TIMELINE_SAMPLE, seq as i64);
        rec.set_time(
            paths::TIMELINE_STAMP,
            if epoch {
                TimeCell::from_timestamp_nanos_since_epoch(ns)
            } else {
                TimeCell::from_duration_nanos(ns)
            },
        );
        rec.set_time(paths::TIMELINE_WALL_CLOCK, TimeCell::timestamp_now());

        self.name_series(id);
        self.ok(rec.log(
            paths::replay(id, ReplayKind::Measurement),
            &record::measurement_values(seq, m),
        ));
        let scalar = |what: &str, v: &[f64]| {
            rec.log(
                paths::measurement(id, what),
                &rerun::Scalars::new(v.to_vec()),
            )
        };
        self.ok(scalar("voltage", &[m.v_d, m.v_q]));
        self.ok(scalar("current", &[m.i_d, m.i_q]));
        self.ok(scalar("pll_angle", &[m.pll_angle]));
        self.ok(scalar("pll_frequency", &[m.pll_frequency]));

        if let Some(est) = &out.estimate {
            let delta = wrap_angle(est.delta_rad);
            for (what, v) in [
                ("delta", delta),
                ("omega", est.omega_rad_s),
                ("v_g", est.v_g_v),
            ] {
                self.ok(rec.log(paths::estimate(id, what), &rerun::Scalars::single(v)));
            }
            let state = rerun::Points2D::new([self.plane_xy(delta, est.omega_rad_s)])
                .with_colors([rerun::Color::from_rgb(40, 40, 40)])
                .with_radii([rerun::Radius::new_ui_points(4.0)])
                .with_labels(["fault-on state"]);
            self.ok(rec.log(paths::fault_on_state(id), &state));
        }
        if let Some(margin) = &out.margin {
            self.log_margin(seq, margin, out);
        }
        for w in &out.windows {
            self.ok(rec.log(
                paths::replay(id, ReplayKind::Windows),
                &record::windows_values(seq, w),
            ));
        }
        if !out.windows.is_empty() {
            self.log_window_lanes(id, &out.windows, out.margin.as_ref());
        }
        self.log_events(seq, &out.events);
        let cleared = out
            .events
            .iter()
            .any(|e| matches!(e, Event::FaultCleared { .. }));
        if cleared {
            // The trajectory of the actual clearing instant stays on screen.
            self.log_trajectories(m, out, true);
        } else if out
            .margin
            .as_ref()
            .is_some_and(|mg| mg.phase == Phase::Fault as u8)
        {
            self.log_trajectories(m, out, false);
        }
    }

    /// Series names and colours, once per converter (static).
    fn name_series(&mut self, id: &str) {
        let view = self.converters.entry(id.to_string()).or_default();
        if view.named {
            return;
        }
        view.named = true;
        let rec = &self.rec;
        let lines = |names: &[&str]| rerun::SeriesLines::new().with_names(names.to_vec());
        let res = [
            rec.log_static(
                paths::measurement(id, "voltage"),
                &lines(&["v_d [V]", "v_q [V]"]),
            ),
            rec.log_static(
                paths::measurement(id, "current"),
                &lines(&["i_d [A]", "i_q [A]"]),
            ),
            rec.log_static(
                paths::measurement(id, "pll_angle"),
                &lines(&["θ_pll [rad]"]),
            ),
            rec.log_static(
                paths::measurement(id, "pll_frequency"),
                &lines(&["ω_pll [rad/s]"]),
            ),
            rec.log_static(paths::estimate(id, "delta"), &lines(&["δ [rad]"])),
            rec.log_static(paths::estimate(id, "omega"), &lines(&["ω [rad/s]"])),
            rec.log_static(paths::estimate(id, "v_g"), &lines(&["|v_g| [V]"])),
        ];
        for r in res {
            self.ok(r);
        }
        if let Some(t) = &self.table {
            let names: Vec<String> = t
                .entries
                .iter()
                .map(|e| paths::ramp_label(e.ramp_a_per_s))
                .collect();
            let colors: Vec<rerun::Color> = (0..names.len()).map(ramp_color).collect();
            let arch = rerun::SeriesLines::new()
                .with_names(names)
                .with_colors(colors);
            self.ok(self.rec.log_static(paths::margin_distance(id), &arch));
        }
    }

    fn log_margin(&mut self, seq: u64, margin: &StabilityMargin, out: &Output) {
        let id = margin.converter_id.as_str();
        let rec = &self.rec;
        self.ok(rec.log(
            paths::replay(id, ReplayKind::Margin),
            &record::margin_values(seq, margin),
        ));
        let dist: Vec<f64> = margin.ramps.iter().map(|r| r.boundary_distance).collect();
        self.ok(rec.log(paths::margin_distance(id), &rerun::Scalars::new(dist)));
        let view = self.converters.entry(id.to_string()).or_default();
        if view.phase != Some(margin.phase) {
            view.phase = Some(margin.phase);
            let s = rerun::StateChange::single(phase_name(margin.phase));
            if let Err(e) = rec.log(paths::phase_lane(id), &s) {
                log::warn!("rerun: {e}");
            }
        }
        view.stable.resize(margin.ramps.len(), None);
        for (k, r) in margin.ramps.iter().enumerate() {
            let state = if r.boundary_distance.is_nan() {
                "untrusted"
            } else if r.stable_if_cleared_now {
                "stable"
            } else {
                "unstable"
            };
            if view.stable[k] != Some(state) {
                view.stable[k] = Some(state);
                let s = rerun::StateChange::single(state);
                if let Err(e) = rec.log(paths::stable_lane(id, r.ramp_rate), &s) {
                    log::warn!("rerun: {e}");
                }
            }
        }
        // The post-clearing state of each ramp, if cleared now.
        let (Some(table), Some(model), Some(est)) = (&self.table, &self.model, &out.estimate)
        else {
            return;
        };
        let fault = fault_inputs(table, margin, est.inputs());
        for (k, e) in table.entries.iter().enumerate() {
            let p = post_clearing_point(model, &fault, e, &est.state());
            let pt = rerun::Points2D::new([self.plane_xy(wrap_angle(p[0]), p[1])])
                .with_colors([ramp_color(k)])
                .with_radii([rerun::Radius::new_ui_points(5.0)])
                .with_labels([format!(
                    "cleared now, {}",
                    paths::ramp_label(e.ramp_a_per_s)
                )]);
            self.ok(self.rec.log(paths::post_clearing(id, e.ramp_a_per_s), &pt));
        }
    }

    /// The predicted post-clearing trajectory per ramp, at most every
    /// [`TRAJECTORY_PERIOD_S`] (always when `force`).
    fn log_trajectories(&mut self, m: &ConverterMeasurement, out: &Output, force: bool) {
        let (Some(table), Some(model), Some(est)) = (&self.table, &self.model, &out.estimate)
        else {
            return;
        };
        let t = m.stamp.as_secs_f64();
        let view = self.converters.entry(m.converter_id.clone()).or_default();
        if !force && t - view.last_trajectory_s < TRAJECTORY_PERIOD_S {
            return;
        }
        view.last_trajectory_s = t;
        let Some(margin) = &out.margin else { return };
        let fault = fault_inputs(table, margin, est.inputs());
        for (k, e) in table.entries.iter().enumerate() {
            let p = post_clearing_point(model, &fault, e, &est.state());
            let strip = predicted_trajectory(&e.system, &p, table.scenario.settle_s);
            let shift = wrap_angle(p[0]) - p[0];
            let xy: Vec<[f32; 2]> = strip
                .iter()
                .map(|q| self.plane_xy(q[0] + shift, q[1]))
                .collect();
            let arch = rerun::LineStrips2D::new([xy])
                .with_colors([ramp_color(k)])
                .with_radii([rerun::Radius::new_ui_points(0.75)]);
            self.ok(self
                .rec
                .log(paths::trajectory(&m.converter_id, e.ramp_a_per_s), &arch));
        }
    }

    /// Lanes: one horizontal line per ramp rate over its stable clearing
    /// windows (x = s since inception), with a vertical marker at now.
    fn log_window_lanes(
        &self,
        id: &str,
        windows: &[ClearingWindows],
        margin: Option<&StabilityMargin>,
    ) {
        let gap = 0.05_f32;
        let mut strips: Vec<Vec<[f32; 2]>> = Vec::new();
        let mut colors = Vec::new();
        let mut labels = Vec::new();
        let horizon = windows.iter().map(|w| w.horizon).fold(0.0, f64::max) as f32;
        strips.push(vec![[0.0, 0.0], [horizon, 0.0]]);
        colors.push(rerun::Color::from_rgb(150, 150, 150));
        labels.push("clearing time axis".to_string());
        for (k, w) in windows.iter().enumerate() {
            let y = -gap * (k as f32 + 1.0);
            for (s, e) in w.window_start.iter().zip(&w.window_end) {
                strips.push(vec![[*s as f32, y], [*e as f32, y]]);
                colors.push(ramp_color(k));
                labels.push(paths::ramp_label(w.ramp_rate));
            }
        }
        if let Some(mg) = margin {
            let x = mg.fault_elapsed as f32;
            strips.push(vec![
                [x, gap * 0.5],
                [x, -gap * (windows.len() as f32 + 0.5)],
            ]);
            colors.push(rerun::Color::from_rgb(40, 40, 40));
            labels.push("now".to_string());
        }
        let arch = rerun::LineStrips2D::new(strips)
            .with_colors(colors)
            .with_labels(labels)
            .with_radii([rerun::Radius::new_ui_points(3.0)]);
        self.ok(self.rec.log(paths::window_lanes(id), &arch));
    }

    fn log_events(&self, seq: u64, events: &[Event]) {
        if events.is_empty() {
            return;
        }
        let lines: Vec<EventLine> = events.iter().map(record::event_line).collect();
        let mut ids: Vec<&str> = lines.iter().map(|l| l.converter_id.as_str()).collect();
        ids.dedup();
        for id in ids {
            let mine: Vec<&EventLine> = lines.iter().filter(|l| l.converter_id == id).collect();
            self.ok(self.rec.log(
                paths::replay(id, ReplayKind::Events),
                &record::events_values(seq, &mine),
            ));
        }
        for (e, l) in events.iter().zip(&lines) {
            let level = match e {
                Event::LostSync { .. } => rerun::TextLogLevel::ERROR,
                Event::Rejected { .. } | Event::TableRequested { .. } => rerun::TextLogLevel::WARN,
                _ => rerun::TextLogLevel::INFO,
            };
            let arch = rerun::TextLog::new(l.text.clone()).with_level(level);
            self.ok(self.rec.log(paths::events(&l.converter_id), &arch));
        }
    }

    /// Flush every sink and wait for it (call before exit, e.g. on SIGINT).
    pub fn flush(&self) -> Result<(), LoggingError> {
        self.rec
            .flush_blocking()
            .map_err(|e| LoggingError::Stream(e.to_string()))
    }

    /// A logging failure never stops the monitor; it is reported once per kind.
    fn ok<E: std::fmt::Display>(&self, r: Result<(), E>) {
        if let Err(e) = r {
            log::warn!("rerun: {e}");
        }
    }
}

impl Drop for RerunLogger {
    fn drop(&mut self) {
        if let Err(e) = self.rec.flush_blocking() {
            log::warn!("rerun: flushing at exit: {e}");
        }
    }
}

/// The `MonitorConfig` as recorded: JSON, so that replay runs with the
/// recorded values even after the defaults change. Destructured field by
/// field so that a new field fails to compile here until it is recorded.
pub fn monitor_config_json(cfg: &MonitorConfig) -> serde_json::Value {
    let MonitorConfig {
        fault_enter_pu,
        fault_exit_pu,
        observable_min_pu,
        debounce_samples,
        normal_margin_rate_hz,
        windows_period_s,
        windows_delay_s,
        horizon_ahead_s,
        max_gap_s,
        trust_after_samples,
        max_magnitude_pu,
        max_frequency_deviation_rad_s,
        max_converters,
        retable_drift_pu,
    } = cfg;
    serde_json::json!({
        "fault_enter_pu": fault_enter_pu,
        "fault_exit_pu": fault_exit_pu,
        "observable_min_pu": observable_min_pu,
        "debounce_samples": debounce_samples,
        "normal_margin_rate_hz": normal_margin_rate_hz,
        "windows_period_s": windows_period_s,
        "windows_delay_s": windows_delay_s,
        "horizon_ahead_s": horizon_ahead_s,
        "max_gap_s": max_gap_s,
        "trust_after_samples": trust_after_samples,
        "max_magnitude_pu": max_magnitude_pu,
        "max_frequency_deviation_rad_s": max_frequency_deviation_rad_s,
        "max_converters": max_converters,
        "retable_drift_pu": retable_drift_pu,
    })
}

/// Inverse of [`monitor_config_json`]. Fields the recording lacks (it is
/// older than they are) keep today's default, except `windows_delay_s`:
/// recordings older than it applied windows at once (0); unknown fields are
/// an error.
pub fn monitor_config_from_json(text: &str) -> Result<MonitorConfig, String> {
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| format!("config/monitor is not JSON: {e}"))?;
    let obj = v.as_object().ok_or("config/monitor is not a JSON object")?;
    let mut c = MonitorConfig {
        windows_delay_s: 0.0,
        ..MonitorConfig::default()
    };
    for (k, val) in obj {
        let f = || {
            val.as_f64()
                .filter(|x| x.is_finite())
                .ok_or(format!("config/monitor.{k}: not a finite number"))
        };
        let n = || {
            val.as_u64()
                .ok_or(format!("config/monitor.{k}: not a non-negative integer"))
        };
        match k.as_str() {
            "fault_enter_pu" => c.fault_enter_pu = f()?,
            "fault_exit_pu" => c.fault_exit_pu = f()?,
            "observable_min_pu" => c.observable_min_pu = f()?,
            "debounce_samples" => c.debounce_samples = n()?.try_into().map_err(|_| k.clone())?,
            "normal_margin_rate_hz" => c.normal_margin_rate_hz = f()?,
            "windows_period_s" => c.windows_period_s = f()?,
            "windows_delay_s" => c.windows_delay_s = f()?,
            "horizon_ahead_s" => c.horizon_ahead_s = f()?,
            "max_gap_s" => c.max_gap_s = f()?,
            "trust_after_samples" => {
                c.trust_after_samples = n()?.try_into().map_err(|_| k.clone())?
            }
            "max_magnitude_pu" => c.max_magnitude_pu = f()?,
            "max_frequency_deviation_rad_s" => c.max_frequency_deviation_rad_s = f()?,
            "max_converters" => c.max_converters = n()?.try_into().map_err(|_| k.clone())?,
            "retable_drift_pu" => c.retable_drift_pu = f()?,
            other => return Err(format!("config/monitor: unknown field {other:?}")),
        }
    }
    Ok(c)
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

/// The post-clearing trajectory from plane point `p` at the clearing
/// instant over ramp + `settle_s`, in plane coordinates; cut short where the
/// integration fails (a run-away after a slip).
pub fn predicted_trajectory<S: PlanarSystem>(sys: &S, p: &Vec2, settle_s: f64) -> Vec<Vec2> {
    let ramp_s = sys.breakpoints().first().copied().unwrap_or(0.0);
    let t1 = ramp_s + settle_s;
    let x0 = sys.from_plane(0.0, p);
    let tol = Tolerances {
        rtol: 1e-6,
        atol: 1e-8,
        h_max: 0.01,
        max_steps: 20_000,
    };
    let Ok(traj) = Trajectory::forward(
        |t, x| sys.derivative(t, x),
        0.0,
        x0,
        t1.max(1e-3),
        sys.breakpoints(),
        &tol,
    ) else {
        return vec![*p];
    };
    let (_, end) = traj.span();
    (0..TRAJECTORY_POINTS)
        .map(|i| {
            let t = end * i as f64 / (TRAJECTORY_POINTS - 1) as f64;
            sys.to_plane(t, &traj.at(t))
        })
        // A slipping PLL winds up without bound; the plot needs only the start.
        .take_while(|q| q[0].abs() < 8.0 * PI && q[1].abs() < 1e3)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monitor_config_round_trips_through_json() {
        let cfg = MonitorConfig {
            debounce_samples: 7,
            windows_period_s: 0.1 + 0.2,
            ..MonitorConfig::default()
        };
        let text = monitor_config_json(&cfg).to_string();
        assert_eq!(monitor_config_from_json(&text), Ok(cfg));
        // Older recordings applied their windows at once.
        assert_eq!(
            monitor_config_from_json("{}"),
            Ok(MonitorConfig {
                windows_delay_s: 0.0,
                ..MonitorConfig::default()
            })
        );
        assert!(monitor_config_from_json(r#"{"nope": 1}"#).is_err());
        assert!(monitor_config_from_json(r#"{"debounce_samples": -1}"#).is_err());
        assert!(monitor_config_from_json("[").is_err());
    }
}

//! Rerun logging (feature `rerun`): an observer of the monitor.
//!
//! [`RerunLogger::log`] takes what [`crate::monitor::Monitor::push`] took and
//! returned and logs it twice: for the eye (scalars, the phase plane with
//! every TLRoA, lanes, the event log, laid out by [`blueprint`]; one
//! [`converter`] view per converter, coloured by [`crate::style`]: green =
//! stable if cleared now, red = not, grey = not known) and for the machine
//! (`replay/…` rows, [`record`]), so `tlroa replay` can read the inputs back
//! ([`readback`]), run the monitor again and compare. The core never imports
//! this module; entity paths live in [`paths`].
//!
//! Sinks: a file, a live viewer (gRPC), a spawned viewer, any of them at
//! once ([`Sinks`]). Dropping the logger flushes; call [`RerunLogger::flush`]
//! before exiting on a signal so that the file is complete.

pub mod blueprint;
pub mod converter;
pub mod farm;
pub mod paths;
pub mod readback;
pub mod record;
pub mod rejections;

use crate::integration::{Tolerances, Trajectory};
use crate::model::pll::PllModel;
use crate::model::{PlanarSystem, Settings, Vec2};
use crate::monitor::{Event, MonitorConfig, Output};
use crate::style;
use crate::table::TlroaTable;
use crate::wire::ConverterMeasurement;
use converter::{ConverterView, Scene};
use paths::ReplayKind;
use record::{stamp_ns, EventLine};
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeCell};
use std::collections::{BTreeSet, HashMap};
use std::f64::consts::PI;
use std::path::PathBuf;
use std::time::Instant;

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

/// The Rerun observer of a monitor.
pub struct RerunLogger {
    scene: Scene,
    seq: u64,
    /// Stamps are epoch time (timestamps) rather than run time (durations);
    /// fixed by the first measurement so the timeline keeps one type.
    epoch_stamps: Option<bool>,
    converters: HashMap<String, ConverterView>,
    /// Views kept at most: the monitor's `max_converters` (set by
    /// [`RerunLogger::log_settings`]). The measurements of converters the
    /// monitor turned away for want of room still go into the replay rows,
    /// but get no view once this many exist: a feed of ever new ids must
    /// not grow the logger without bound.
    max_views: usize,
    /// Converters with rejections not summarised yet.
    rejecting: BTreeSet<String>,
    /// The farm overview ([`Layout::Farm`] only).
    farm: Option<farm::FarmView>,
}

/// What a recording is laid out for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Layout {
    /// One converter (or a few): its detail fills the window.
    #[default]
    Converter,
    /// A farm: the overview of every turbine on top, the detail below.
    Farm,
}

impl RerunLogger {
    /// Open the sinks and send the default blueprint.
    pub fn new(recording_name: &str, sinks: &Sinks) -> Result<Self, LoggingError> {
        Self::with_layout(recording_name, sinks, Layout::Converter)
    }

    /// Open the sinks and send the blueprint of `layout`.
    pub fn with_layout(
        recording_name: &str,
        sinks: &Sinks,
        layout: Layout,
    ) -> Result<Self, LoggingError> {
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
            .with_default_blueprint(match layout {
                Layout::Converter => blueprint::default_blueprint(),
                Layout::Farm => blueprint::farm_blueprint(),
            })
            .set_sinks(out)
            .map_err(|e| LoggingError::Stream(e.to_string()))?;
        let mut logger = Self::from_stream(rec);
        if layout == Layout::Farm {
            logger.farm = Some(farm::FarmView::new(logger.max_views));
            farm::FarmView::log_styles(&logger.scene);
        }
        Ok(logger)
    }

    /// Wrap a stream made elsewhere (tests use a memory sink).
    pub fn from_stream(rec: RecordingStream) -> Self {
        // No implicit timelines: the measurement time is the one to look at
        // (the viewer would open on a wall-clock one), the push order the
        // one replay feeds by.
        rec.set_log_tick_enabled(false);
        rec.set_log_time_enabled(false);
        RerunLogger {
            scene: Scene {
                rec,
                table: None,
                model: None,
                omega_scale_rad_s: 10.0,
                plane_box: None,
            },
            seq: 0,
            epoch_stamps: None,
            converters: HashMap::new(),
            max_views: MonitorConfig::default().max_converters,
            rejecting: BTreeSet::new(),
            farm: None,
        }
    }

    /// The view of `id`, if it has one or there is room for it.
    fn view<'a>(
        converters: &'a mut HashMap<String, ConverterView>,
        max_views: usize,
        id: &str,
    ) -> Option<&'a mut ConverterView> {
        if !converters.contains_key(id) && converters.len() >= max_views {
            return None;
        }
        Some(converters.entry(id.to_string()).or_default())
    }

    pub fn stream(&self) -> &RecordingStream {
        &self.scene.rec
    }

    /// Record the parameters the run used, so replay can use them too.
    pub fn log_settings(&mut self, settings: &Settings, monitor: &MonitorConfig) {
        self.max_views = monitor.max_converters;
        if let Some(f) = &mut self.farm {
            f.set_max(monitor.max_converters);
        }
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
        self.scene.ok(self.scene.rec.log_static(path, &doc));
    }

    /// The TLRoA polygons of every ramp rate (static), in the phase plane,
    /// in the ramps' colours.
    pub fn log_table(&mut self, table: &TlroaTable) {
        let s = &mut self.scene;
        s.omega_scale_rad_s = table.scenario.omega_scale_rad_s;
        for (k, e) in table.entries.iter().enumerate() {
            let mut strip: Vec<[f32; 2]> = e
                .tlroa
                .vertices()
                .iter()
                .map(|p| s.plane_xy(p[0], p[1]))
                .collect();
            if let Some(first) = strip.first().copied() {
                strip.push(first);
            }
            let arch = rerun::LineStrips2D::new([strip])
                .with_colors([converter::color(style::ramp(k))])
                .with_radii([rerun::Radius::new_ui_points(1.5)])
                .with_labels([format!("TLRoA {}", paths::ramp_label(e.ramp_a_per_s))]);
            s.ok(s.rec.log_static(paths::tlroa(e.ramp_a_per_s), &arch));
        }
        s.plane_box = s.box_of(table);
        s.model = Some(PllModel::new(&table.params));
        s.table = Some(table.clone());
        // Configuration and polygons first in the file, before any sample.
        s.ok(s.rec.flush_blocking());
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
        let s = &self.scene;
        s.rec.set_time_sequence(paths::TIMELINE_SAMPLE, seq as i64);
        s.rec.set_time(
            paths::TIMELINE_MEASUREMENT,
            if epoch {
                TimeCell::from_timestamp_nanos_since_epoch(ns)
            } else {
                TimeCell::from_duration_nanos(ns)
            },
        );

        // For the machine: every input and output, exactly.
        s.ok(s.rec.log(
            paths::replay(id, ReplayKind::Measurement),
            &record::measurement_values(seq, m),
        ));
        if let Some(margin) = &out.margin {
            s.ok(s.rec.log(
                paths::replay(&margin.converter_id, ReplayKind::Margin),
                &record::margin_values(seq, margin),
            ));
            if let Some(f) = &mut self.farm {
                f.margin(s, margin);
            }
        }
        for w in &out.windows {
            s.ok(s.rec.log(
                paths::replay(&w.converter_id, ReplayKind::Windows),
                &record::windows_values(seq, w),
            ));
        }
        let lines: Vec<EventLine> = out.events.iter().map(record::event_line).collect();
        let mut ids: Vec<&str> = lines.iter().map(|l| l.converter_id.as_str()).collect();
        ids.dedup();
        for eid in ids {
            let mine: Vec<&EventLine> = lines.iter().filter(|l| l.converter_id == eid).collect();
            s.ok(s.rec.log(
                paths::replay(eid, ReplayKind::Events),
                &record::events_values(seq, &mine),
            ));
        }

        // For the eye.
        if let Some(view) = Self::view(&mut self.converters, self.max_views, id) {
            view.log(s, m, out);
        }
        self.log_events(m.stamp.as_secs_f64(), &out.events, &lines);
    }

    /// What the node decided between measurements (a converter went stale,
    /// resumed, was forgotten) and its stale margins: for the eye only, not
    /// in the replay rows (it comes from the node's clock, which a replay
    /// does not have).
    pub fn log_status(&mut self, out: &Output) {
        let stamp_s = out.margin.as_ref().map_or(0.0, |m| m.stamp.as_secs_f64());
        if let Some(margin) = &out.margin {
            let ns = stamp_ns(margin.stamp);
            let epoch = *self
                .epoch_stamps
                .get_or_insert(margin.stamp.sec as i64 >= paths::EPOCH_STAMP_MIN_S);
            self.scene.rec.set_time(
                paths::TIMELINE_MEASUREMENT,
                if epoch {
                    TimeCell::from_timestamp_nanos_since_epoch(ns)
                } else {
                    TimeCell::from_duration_nanos(ns)
                },
            );
            if let Some(view) =
                Self::view(&mut self.converters, self.max_views, &margin.converter_id)
            {
                view.status(&self.scene, out);
            }
            if let Some(f) = &mut self.farm {
                f.margin(&self.scene, margin);
            }
        }
        let lines: Vec<EventLine> = out.events.iter().map(record::event_line).collect();
        self.log_events(stamp_s, &out.events, &lines);
        for e in &out.events {
            if let Event::Evicted { converter_id, .. } = e {
                self.converters.remove(converter_id);
                if let Some(f) = &mut self.farm {
                    f.forget(&self.scene, converter_id);
                }
            }
        }
    }

    /// The event log: a line per event, rejections counted and summarised
    /// per converter per [`rejections::SUMMARY_PERIOD_S`].
    fn log_events(&mut self, stamp_s: f64, events: &[Event], lines: &[EventLine]) {
        if events.is_empty() && self.rejecting.is_empty() {
            return;
        }
        let now = Instant::now();
        let s = &self.scene;
        for (e, l) in events.iter().zip(lines) {
            let Some(view) = Self::view(&mut self.converters, self.max_views, &l.converter_id)
            else {
                continue;
            };
            let level = match e {
                Event::Rejected { reason, .. } => {
                    if view.reject(*reason, stamp_s, now) {
                        self.rejecting.insert(l.converter_id.clone());
                    }
                    continue;
                }
                Event::LostSync { .. } => rerun::TextLogLevel::ERROR,
                Event::Stale { .. } => rerun::TextLogLevel::WARN,
                Event::TableRequested { .. } => rerun::TextLogLevel::WARN,
                _ => rerun::TextLogLevel::INFO,
            };
            // In words for people; the replay rows keep the exact numbers.
            view.event_line(s, &l.converter_id, &e.to_string(), level);
        }
        self.summarise_rejections(now, false);
    }

    /// Write the rejection summaries that are due (all when `force`).
    fn summarise_rejections(&mut self, now: Instant, force: bool) {
        let s = &self.scene;
        let converters = &mut self.converters;
        self.rejecting.retain(|id| {
            converters
                .get_mut(id)
                .is_some_and(|v| !v.summarise_rejections(s, id, now, force))
        });
    }

    /// Hand what has been logged to the sinks and wait until they have
    /// written it (the file sink writes straight to its file, so it
    /// survives a kill of the process from then on). Rejection summaries
    /// still pending stay pending.
    pub fn checkpoint(&mut self) -> Result<(), LoggingError> {
        self.scene
            .rec
            .flush_blocking()
            .map_err(|e| LoggingError::Stream(e.to_string()))
    }

    /// Write what is pending, then flush every sink and wait for it (call
    /// before exit, e.g. on SIGINT).
    pub fn flush(&mut self) -> Result<(), LoggingError> {
        self.summarise_rejections(Instant::now(), true);
        self.scene
            .rec
            .flush_blocking()
            .map_err(|e| LoggingError::Stream(e.to_string()))
    }
}

impl Drop for RerunLogger {
    fn drop(&mut self) {
        if let Err(e) = self.flush() {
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
        dedup_window_s,
        dedup_window_samples,
        clock_resync_samples,
        stale_after_intervals,
        stale_min_s,
        evict_after_s,
        trust_after_samples,
        max_magnitude_pu,
        max_frequency_deviation_rad_s,
        max_converters,
        retable_drift_pu,
        max_tables,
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
        "dedup_window_s": dedup_window_s,
        "dedup_window_samples": dedup_window_samples,
        "clock_resync_samples": clock_resync_samples,
        "stale_after_intervals": stale_after_intervals,
        "stale_min_s": stale_min_s,
        "evict_after_s": evict_after_s,
        "trust_after_samples": trust_after_samples,
        "max_magnitude_pu": max_magnitude_pu,
        "max_frequency_deviation_rad_s": max_frequency_deviation_rad_s,
        "max_converters": max_converters,
        "retable_drift_pu": retable_drift_pu,
        "max_tables": max_tables,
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
            "dedup_window_s" => c.dedup_window_s = f()?,
            "dedup_window_samples" => {
                c.dedup_window_samples = n()?.try_into().map_err(|_| k.clone())?
            }
            "stale_after_intervals" => c.stale_after_intervals = f()?,
            "stale_min_s" => c.stale_min_s = f()?,
            "evict_after_s" => c.evict_after_s = f()?,
            "clock_resync_samples" => {
                c.clock_resync_samples = n()?.try_into().map_err(|_| k.clone())?
            }
            "trust_after_samples" => {
                c.trust_after_samples = n()?.try_into().map_err(|_| k.clone())?
            }
            "max_magnitude_pu" => c.max_magnitude_pu = f()?,
            "max_frequency_deviation_rad_s" => c.max_frequency_deviation_rad_s = f()?,
            "max_converters" => c.max_converters = n()?.try_into().map_err(|_| k.clone())?,
            "retable_drift_pu" => c.retable_drift_pu = f()?,
            "max_tables" => c.max_tables = n()?.try_into().map_err(|_| k.clone())?,
            other => return Err(format!("config/monitor: unknown field {other:?}")),
        }
    }
    Ok(c)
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

    /// A feed of ever new converter ids (beyond what the monitor admits)
    /// grows the logger's views only up to the monitor's limit; every
    /// measurement still goes into the replay rows.
    #[test]
    fn views_are_bounded_by_the_monitors_converter_limit() {
        let (rec, _storage) = RecordingStreamBuilder::new("bounded").memory().unwrap();
        let mut logger = RerunLogger::from_stream(rec);
        let settings = Settings::preset("paper-eq19").unwrap();
        let cfg = MonitorConfig {
            max_converters: 4,
            ..MonitorConfig::default()
        };
        logger.log_settings(&settings, &cfg);
        for k in 0..50 {
            let m = ConverterMeasurement {
                converter_id: format!("wt-{k}"),
                ..Default::default()
            };
            let out = Output {
                events: vec![Event::Rejected {
                    converter_id: m.converter_id.clone(),
                    reason: crate::monitor::BadInput::TooManyConverters,
                }],
                ..Default::default()
            };
            logger.log(&m, &out);
        }
        assert_eq!(logger.converters.len(), 4);
        assert_eq!(logger.seq, 50);
        assert!(logger.rejecting.len() <= 4);
    }
}

//! The monitor: measurement → state estimate → fault phase → TLRoA lookup.
//!
//! Push-driven and pure: [`Monitor::push`] takes one decoded measurement and
//! returns what to publish ([`Output`]); it never blocks, allocates little,
//! and does no I/O, so tests drive it synchronously and the transports only
//! adapt. It is a router by `converter_id` ([`Monitor`]) around one state
//! machine per converter ([`converter`]: intake → estimate → phase →
//! assessment), each with its own profile ([`profile`], matched by id or
//! glob in a [`farm::Farm`]) and its own table handle; identical converters
//! share a table, keyed by a hash of settings + operating point
//! ([`tables`]). A converter whose table is not ready is not known
//! (`DATA_NOT_KNOWN`), never stable.
//!
//! Clearing windows are pipelined: a prediction started from the state at
//! one measurement is applied (merged, published, used by the margins) at
//! the first measurement `windows_delay_s` later. It costs ~0.25 ms per ramp
//! rate, 100 times a margin; computed in line it held up every margin queued
//! behind it (the node's p99 residence 0.7 ms instead of 0.1 ms). With
//! [`Monitor::defer_windows`] the prediction is handed out as a
//! [`WindowsJob`] for another thread, and the caller gives the result back
//! ([`Monitor::windows_ready`]) whenever it is done, never waiting for it: in
//! before the measurement that applies it, the outputs are the in-line ones;
//! late ([`Monitor::waiting_for`] says so), it is applied at the first
//! measurement after it came, and replay applies it at the same measurement
//! as the recording did (`logging::record::recompute`), so a recording of
//! the live node replays exactly.
//!
//! Before the estimator, each converter's [`intake::Intake`] sorts what
//! arrives (over one transport or two): copies of a sample already used are
//! counted as duplicates and cost no trust, late samples are not used,
//! missing ones are counted from the gaps in the stamps, and a clock that
//! stepped back re-synchronises the converter ([`Event::ClockStepped`]).
//!
//! Bad input never panics: each class is counted ([`Stats`]), reported as an
//! [`Event::Rejected`], and a converter whose data cannot be trusted is
//! published as *not* stable (`stable_if_cleared_now = false`, NaN distance
//! and recommendation, `data_status` UNTRUSTED) until enough good samples
//! have arrived.

mod converter;
pub mod estimate;
pub mod farm;
pub mod intake;
pub mod liveness;
pub mod phase;
pub mod profile;
pub mod tables;

use crate::assessment::{clearing_windows, FaultOnPrediction, RampWindows};
use crate::model::pll::{Inputs, PllModel};
use crate::model::{OperatingPoint, Settings};
use crate::table::TlroaTable;
use crate::wire::{
    ClearingWindows, ConverterMeasurement, FarmSummary, StabilityMargin, Time, TlroaBoundary,
};
use converter::{ConverterMonitor, Liveliness};
use estimate::Estimate;
use farm::Farm;
use intake::{SourceCounts, MAX_SOURCES};
use liveness::StaleCause;
use profile::Profile;
use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use tables::{TableKey, TableRequest, TableSet};

/// Monitor settings. Voltages are given per-unit of the table's base here
/// (the edge) and converted to SI once in [`Monitor::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorConfig {
    /// Estimated |v_g| below this starts a fault [pu]; raised per converter
    /// where its configured fault would not cross it
    /// (`profile::fault_thresholds_pu`).
    pub fault_enter_pu: f64,
    /// … above this ends it [pu].
    pub fault_exit_pu: f64,
    /// Below this |v_g| δ is propagated, not read from the voltage [pu].
    pub observable_min_pu: f64,
    pub debounce_samples: u32,
    /// Margin rate outside faults [Hz] (every sample during FAULT and RECOVERY).
    pub normal_margin_rate_hz: f64,
    /// Clearing-window refresh period during a fault [s] (0 = every sample).
    pub windows_period_s: f64,
    /// A window prediction is applied this long after the measurement it
    /// starts from [s] (0 = at once, in line): time for another thread to
    /// compute it off the margins' path. At most `windows_period_s`.
    pub windows_delay_s: f64,
    /// Prediction horizon ahead of the current instant [s].
    pub horizon_ahead_s: f64,
    /// Gap between samples that breaks trust [s].
    pub max_gap_s: f64,
    /// A copy of a sample (over a second transport) is recognised this far
    /// behind the newest one [s] …
    pub dedup_window_s: f64,
    /// … and among at most this many of a converter's latest samples.
    pub dedup_window_samples: usize,
    /// Consistent samples below the newest one that prove the converter's
    /// clock stepped back: the converter is re-synchronised there.
    pub clock_resync_samples: u32,
    /// A converter is stale after this many of its measured intervals
    /// between arrivals without a usable sample …
    pub stale_after_intervals: f64,
    /// … and never sooner than this [s] (on the node's clock).
    pub stale_min_s: f64,
    /// A converter from which nothing at all arrived for this long is
    /// forgotten [s].
    pub evict_after_s: f64,
    /// Good samples needed to trust a converter again.
    pub trust_after_samples: u32,
    /// Largest |v|, |i| accepted [pu]; larger is absurd.
    pub max_magnitude_pu: f64,
    /// Largest |pll_frequency − ω_g| accepted [rad/s].
    pub max_frequency_deviation_rad_s: f64,
    /// Converters tracked at most; measurements of others are rejected.
    pub max_converters: usize,
    /// Pre-fault (i_d, i_q) drift that asks for a new table [pu].
    pub retable_drift_pu: f64,
    /// Tables kept in memory at most, beyond those in use (farm-wide).
    pub max_tables: usize,
}

impl MonitorConfig {
    /// Reject thresholds the monitor cannot work with, naming them.
    pub fn validate(&self) -> Result<(), crate::Error> {
        let c = self;
        let checks = [
            (c.fault_enter_pu > 0.0, "0 < fault_enter_pu"),
            (
                c.fault_exit_pu >= c.fault_enter_pu,
                "fault_enter_pu ≤ fault_exit_pu",
            ),
            (c.observable_min_pu >= 0.0, "observable_min_pu ≥ 0"),
            (c.normal_margin_rate_hz > 0.0, "normal_margin_rate_hz > 0"),
            (c.windows_period_s >= 0.0, "windows_period_s ≥ 0"),
            (
                (0.0..=c.windows_period_s.max(0.0)).contains(&c.windows_delay_s),
                "0 ≤ windows_delay_s ≤ windows_period_s",
            ),
            (c.horizon_ahead_s > 0.0, "horizon_ahead_s > 0"),
            (c.max_gap_s > 0.0, "max_gap_s > 0"),
            (c.max_converters > 0, "max_converters > 0"),
            (c.stale_after_intervals > 0.0, "stale_after_intervals > 0"),
            (
                c.stale_min_s.is_finite() && c.stale_min_s > 0.0 && c.evict_after_s > c.stale_min_s,
                "0 < stale_min_s < evict_after_s (finite)",
            ),
            (c.max_magnitude_pu > 0.0, "max_magnitude_pu > 0"),
            (
                c.max_frequency_deviation_rad_s > 0.0,
                "max_frequency_deviation_rad_s > 0",
            ),
            (c.retable_drift_pu > 0.0, "retable_drift_pu > 0"),
            (c.max_tables > 0, "max_tables > 0"),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            None => Ok(()),
            Some((_, need)) => Err(crate::Error::Config(format!(
                "monitor thresholds: need {need}"
            ))),
        }
    }
}

impl Default for MonitorConfig {
    fn default() -> Self {
        MonitorConfig {
            fault_enter_pu: 0.8,
            fault_exit_pu: 0.85,
            observable_min_pu: 0.2,
            debounce_samples: 10,
            normal_margin_rate_hz: 10.0,
            windows_period_s: 0.005,
            windows_delay_s: 0.0025,
            horizon_ahead_s: 1.0,
            max_gap_s: 0.005,
            // Half a second of a 10 kHz stream (40 kB per converter): far
            // more than two transports drift apart on a busy machine.
            dedup_window_s: 0.5,
            dedup_window_samples: 8192,
            clock_resync_samples: 50,
            // 20 ms at 10 kHz: a busy machine's scheduling hiccups are
            // shorter, a dead feed is seen well within 50 ms.
            stale_after_intervals: 200.0,
            stale_min_s: 0.02,
            evict_after_s: 120.0,
            trust_after_samples: 20,
            // A current step of a few-hundred-Hz loop puts ~7 pu of L di/dt on
            // the PCC voltage for a fraction of a millisecond: real, not absurd.
            max_magnitude_pu: 10.0,
            // A PLL that lost synchronism can run tens of Hz off; beyond a
            // full ω_g either way the frame is nonsense.
            max_frequency_deviation_rad_s: 2.0 * std::f64::consts::PI * 50.0,
            max_converters: 1024,
            retable_drift_pu: 0.05,
            max_tables: 32,
        }
    }
}

/// Why a measurement was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BadInput {
    NotFinite,
    /// Older than the newest sample used and not a copy of one: too late
    /// (it costs no trust).
    TimeBackwards,
    /// Accepted, but the gap breaks trust.
    Gap,
    /// The PLL angle moved by more than its frequency allows since the
    /// previous sample (a glitch: δ would be read from it).
    AngleJump,
    AbsurdMagnitude,
    TooManyConverters,
    /// An id that matches no entry of the farm, which has no default.
    UnknownConverter,
    /// A payload that did not decode (counted by the transport adapter).
    Undecodable,
}

/// Counters of everything the monitor saw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    pub accepted: u64,
    pub not_finite: u64,
    /// Late samples (older than the newest used, not copies).
    pub time_backwards: u64,
    /// Copies of a sample already used (the same measurement over a second
    /// transport): not a rejection, they cost no trust.
    pub duplicates: u64,
    /// Gaps that broke trust.
    pub gaps: u64,
    /// PLL angles inconsistent with the PLL frequency.
    pub angle_jumps: u64,
    /// Samples that never arrived, from the gaps in each converter's stamps
    /// and its measured interval (after merging the transports).
    pub missing: u64,
    /// Clocks that stepped back and were re-synchronised.
    pub clock_steps: u64,
    /// Converters that went stale.
    pub stale: u64,
    /// Converters forgotten after a silence.
    pub evicted: u64,
    pub absurd: u64,
    pub too_many_converters: u64,
    pub unknown_converters: u64,
    pub undecodable: u64,
    /// Per source (transport index, see [`Received::source`]): what arrived
    /// and the gaps in that source's own sequence.
    pub sources: [SourceCounts; MAX_SOURCES],
}

impl Stats {
    fn count(&mut self, b: BadInput) {
        match b {
            BadInput::NotFinite => self.not_finite += 1,
            BadInput::TimeBackwards => self.time_backwards += 1,
            BadInput::Gap => self.gaps += 1,
            BadInput::AngleJump => self.angle_jumps += 1,
            BadInput::AbsurdMagnitude => self.absurd += 1,
            BadInput::TooManyConverters => self.too_many_converters += 1,
            BadInput::UnknownConverter => self.unknown_converters += 1,
            BadInput::Undecodable => self.undecodable += 1,
        }
    }
    /// Everything rejected (duplicates are not: the sample was used once).
    pub fn rejected(&self) -> u64 {
        self.not_finite
            + self.time_backwards
            + self.angle_jumps
            + self.absurd
            + self.too_many_converters
            + self.unknown_converters
            + self.undecodable
    }

    /// A sample came from `source`, `missing` samples of that source's own
    /// sequence before it never did.
    fn came(&mut self, source: usize, missing: u64) {
        self.sources[source].received += 1;
        self.sources[source].missing += missing;
    }

    /// Count a bad input and say so in the output: every class, every path.
    fn reject(&mut self, out: &mut Output, id: &str, b: BadInput) {
        self.count(b);
        out.events.push(Event::Rejected {
            converter_id: id.to_string(),
            reason: b,
        });
    }
}

/// Something worth a line in the event log.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    FaultDetected {
        converter_id: String,
        inception_s: f64,
    },
    FaultCleared {
        converter_id: String,
        clearing_s: f64,
        fault_duration_s: f64,
        predicted_stable_ramps_a_per_s: Vec<f64>,
    },
    Settled {
        converter_id: String,
        t_s: f64,
    },
    LostSync {
        converter_id: String,
        t_s: f64,
    },
    /// Settled again after a loss of synchronism, `pole_slips` 2π images
    /// from where it was at clearing.
    Resynchronised {
        converter_id: String,
        t_s: f64,
        pole_slips: u32,
    },
    /// The converter's clock stepped by `step_s` (< 0: back); its samples
    /// are used again from the new timeline on, after re-earning trust.
    ClockStepped {
        converter_id: String,
        step_s: f64,
    },
    /// No usable data for `silent_s`: margins say DATA_STALE from now on.
    Stale {
        converter_id: String,
        cause: StaleCause,
        silent_s: f64,
    },
    /// Usable data again after `stale_s` of staleness.
    Resumed {
        converter_id: String,
        stale_s: f64,
    },
    /// Nothing arrived for `idle_s`: the converter is forgotten.
    Evicted {
        converter_id: String,
        idle_s: f64,
    },
    Rejected {
        converter_id: String,
        reason: BadInput,
    },
    /// The measured operating point drifted; a new table is wanted for it.
    TableRequested {
        converter_id: String,
        pre_fault: OperatingPoint,
    },
}

/// One line for people (the node's status lines, the viewer's event log).
impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Event::FaultDetected {
                converter_id,
                inception_s,
            } => write!(
                f,
                "{converter_id}: FAULT detected at t = {inception_s:.4} s"
            ),
            Event::FaultCleared {
                converter_id,
                clearing_s,
                fault_duration_s,
                predicted_stable_ramps_a_per_s,
            } => {
                let ramps: Vec<String> = predicted_stable_ramps_a_per_s
                    .iter()
                    .map(|r| format!("{:.1} kA/s", r / 1e3))
                    .collect();
                write!(
                    f,
                    "{converter_id}: fault CLEARED at t = {clearing_s:.4} s after {:.1} ms; predicted stable with: {}",
                    fault_duration_s * 1e3,
                    if ramps.is_empty() { "no ramp rate".to_string() } else { ramps.join(", ") }
                )
            }
            Event::Settled { converter_id, t_s } => {
                write!(f, "{converter_id}: SETTLED at t = {t_s:.4} s")
            }
            Event::LostSync { converter_id, t_s } => {
                write!(f, "{converter_id}: LOSS OF SYNCHRONISM at t = {t_s:.4} s")
            }
            Event::Resynchronised {
                converter_id,
                t_s,
                pole_slips,
            } => write!(
                f,
                "{converter_id}: RE-SYNCHRONISED at t = {t_s:.4} s after {pole_slips} pole slip{}",
                if *pole_slips == 1 { "" } else { "s" }
            ),
            Event::ClockStepped {
                converter_id,
                step_s,
            } => write!(
                f,
                "{converter_id}: clock stepped by {step_s:+.3} s; re-synchronised to the new timeline"
            ),
            Event::Stale {
                converter_id,
                cause,
                silent_s,
            } => write!(
                f,
                "{converter_id}: STALE: {} for {:.0} ms; not assessed until data resumes",
                cause.words(),
                silent_s * 1e3
            ),
            Event::Resumed {
                converter_id,
                stale_s,
            } => write!(
                f,
                "{converter_id}: data resumed after {:.3} s stale",
                stale_s
            ),
            Event::Evicted {
                converter_id,
                idle_s,
            } => write!(
                f,
                "{converter_id}: forgotten after {:.0} s without data",
                idle_s
            ),
            Event::Rejected {
                converter_id,
                reason,
            } => write!(f, "{converter_id}: rejected input ({reason:?})"),
            Event::TableRequested { converter_id, .. } => {
                write!(f, "{converter_id}: operating point drifted")
            }
        }
    }
}

/// Where and when a measurement arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    /// On the node's monotonic clock [s]; NaN when not known (in-line use:
    /// tests, `record`, `replay`).
    pub at_s: f64,
    /// Which transport it came over (an index below [`MAX_SOURCES`]).
    pub source: usize,
}

impl Default for Received {
    fn default() -> Self {
        Received {
            at_s: f64::NAN,
            source: 0,
        }
    }
}

/// What one measurement produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Output {
    pub margin: Option<StabilityMargin>,
    pub windows: Vec<ClearingWindows>,
    pub events: Vec<Event>,
    /// The estimate behind the margin (for logging), if the sample was used.
    pub estimate: Option<Estimate>,
    /// The converter was seen for the first time (announce its boundaries).
    pub new_converter: bool,
    /// The converter's table changed at this measurement (announce its
    /// boundaries again).
    pub table_changed: bool,
    /// Tables the monitor needs and does not have: compute them, give them
    /// back with [`Monitor::table_ready`] (each key asked for once).
    pub table_requests: Vec<TableRequest>,
    /// A window prediction was due at this measurement and is not back
    /// (deferred, the machine is short of CPU): it goes out late.
    pub windows_late: bool,
    /// A window prediction to run elsewhere (only with
    /// [`Monitor::defer_windows`]). Boxed: rare, and an `Output` is made per
    /// measurement (unboxed, NORMAL went from 0.94 to 2.05 µs).
    pub windows_job: Option<Box<WindowsJob>>,
}

/// One clearing-window prediction, with everything it needs, owned, so that
/// it can run on any thread.
#[derive(Debug, Clone)]
pub struct WindowsJob {
    pub converter_id: String,
    /// Which prediction of this converter it is.
    pub seq: u64,
    table: Arc<TlroaTable>,
    model: PllModel,
    inputs: Inputs,
    elapsed_s: f64,
    state: crate::model::Vec2,
    horizon_s: f64,
}

impl PartialEq for WindowsJob {
    fn eq(&self, other: &Self) -> bool {
        self.converter_id == other.converter_id && self.seq == other.seq
    }
}

impl WindowsJob {
    /// The prediction: windows of every ramp rate, [s since inception].
    pub fn run(&self) -> WindowsResult {
        let windows = FaultOnPrediction::from_state(
            self.model,
            self.inputs,
            self.elapsed_s,
            self.state,
            self.horizon_s,
        )
        .ok()
        .map(|pred| {
            self.table
                .entries
                .iter()
                .map(|e| clearing_windows(&pred, e))
                .collect()
        });
        WindowsResult {
            converter_id: self.converter_id.clone(),
            seq: self.seq,
            windows,
        }
    }
}

/// What a [`WindowsJob`] produced.
#[derive(Debug, Clone)]
pub struct WindowsResult {
    pub converter_id: String,
    pub seq: u64,
    /// `None`: no prediction (it failed, or never came back).
    windows: Option<Vec<RampWindows>>,
}

impl WindowsResult {
    /// A prediction that will not come (its thread died): the converter
    /// keeps its windows and starts a new prediction.
    pub fn abandoned(converter_id: &str, seq: u64) -> Self {
        WindowsResult {
            converter_id: converter_id.to_string(),
            seq,
            windows: None,
        }
    }
}

/// A prediction started and not applied yet.
#[derive(Debug, Clone)]
struct PendingWindows {
    seq: u64,
    /// Of the measurement it starts from.
    stamp: Time,
    elapsed_s: f64,
    horizon_s: f64,
    apply_at_s: f64,
    table: Arc<TlroaTable>,
    /// `None` while the deferred job runs.
    result: Option<Option<Vec<RampWindows>>>,
    /// Its time came before it was back.
    late: bool,
}

/// Largest difference between a PLL angle step and its frequency's
/// integral over one sample interval [rad] (the trapezoid rule's error is
/// micro-radians at 10 kHz, even in a pole slip).
const MAX_ANGLE_ERROR_RAD: f64 = 0.5;

/// How long after inception the measured currents are still in their step
/// transient [s] (a current loop of a few hundred Hz settles in ~2 ms).
const FAULT_TRANSIENT_S: f64 = 0.002;

/// Watches the monitor's work, e.g. to log it (the Rerun logger is one).
/// The node calls it on a thread of its own, in order; a slow observer
/// makes the node wait once its queue is full.
pub trait Observer: Send {
    /// A (new) TLRoA table is in use.
    fn table(&mut self, _table: &TlroaTable) {}
    /// One measurement and what the monitor made of it.
    fn measurement(&mut self, _m: &ConverterMeasurement, _out: &Output) {}
    /// What the node decided between measurements ([`Monitor::liveness`]:
    /// stale margins, a converter stale, resumed, forgotten).
    fn status(&mut self, _out: &Output) {}
    /// Make everything observed so far durable (called at shutdown).
    fn flush(&mut self) {}
    /// Write what has been observed so far where it survives a crash of
    /// the process (the node calls it at least once a second while it
    /// runs); unlike [`Observer::flush`] it ends nothing that is pending.
    fn checkpoint(&mut self) {}
}

/// The monitor of a farm: routes each measurement by converter id to that
/// converter's state machine ([`converter`]), and keeps the tables they
/// share ([`tables`]).
pub struct Monitor {
    farm: Farm,
    /// Farm-wide limits (converters tracked, tables kept).
    cfg: MonitorConfig,
    converters: HashMap<String, ConverterMonitor>,
    tables: TableSet,
    /// Keys asked for and not back yet.
    requested: HashSet<TableKey>,
    /// Keys whose table failed, and why (not asked for again).
    failed: HashMap<TableKey, String>,
    stats: Stats,
    defer_windows: bool,
}

impl Monitor {
    /// Every converter assessed with `table` (no settings: never recomputed;
    /// a drift is reported as [`Event::TableRequested`] only).
    pub fn new(table: Arc<TlroaTable>, cfg: MonitorConfig) -> Self {
        let mut m = Monitor::farm(Farm::uniform(Profile::of_table(&table, cfg.clone())), cfg);
        m.tables.insert(TableKey::given(), table);
        m
    }

    /// Converters configured by `farm`; tables are asked for
    /// ([`Output::table_request`], [`Monitor::prefetch`]) and given back with
    /// [`Monitor::table_ready`]. `cfg` holds the farm-wide limits.
    pub fn farm(farm: Farm, cfg: MonitorConfig) -> Self {
        Monitor {
            farm,
            tables: TableSet::new(cfg.max_tables),
            cfg,
            converters: HashMap::new(),
            requested: HashSet::new(),
            failed: HashMap::new(),
            stats: Stats::default(),
            defer_windows: false,
        }
    }

    /// Hand window predictions out as [`Output::windows_job`] instead of
    /// computing them in [`Monitor::push`] (needs `windows_delay_s > 0`).
    pub fn defer_windows(&mut self) {
        self.defer_windows = self.cfg.windows_delay_s > 0.0;
    }

    /// Process one measurement (in-line use: no arrival time, one source).
    pub fn push(&mut self, m: &ConverterMeasurement) -> Output {
        self.receive(m, Received::default())
    }

    /// Process one measurement that arrived as `at` says: route it to its
    /// converter, run that converter's machine, ask for a table it drifted to.
    pub fn receive(&mut self, m: &ConverterMeasurement, at: Received) -> Output {
        let mut out = Output::default();
        if !self.route(m, at, &mut out) {
            return out;
        }
        let c = self
            .converters
            .get_mut(&m.converter_id)
            .expect("routed above");
        c.push(m, at, self.defer_windows, &mut self.stats, &mut out);
        if let Some(margin) = &out.margin {
            c.summarise(margin);
        }
        let drifted = out.events.iter().find_map(|e| match e {
            Event::TableRequested { pre_fault, .. } => Some(*pre_fault),
            _ => None,
        });
        if let Some(pre_fault) = drifted {
            self.retable(&m.converter_id, pre_fault, &mut out);
        }
        out
    }

    /// The converter of `m` (admitted if new and there is a profile and
    /// room for it) if `m` is well-formed for it; rejections are counted.
    fn route(&mut self, m: &ConverterMeasurement, at: Received, out: &mut Output) -> bool {
        let id = &m.converter_id;
        let profile = match (self.converters.get(id), self.farm.profile(id)) {
            (Some(c), _) => Arc::clone(&c.profile),
            (None, Some(p)) => Arc::clone(p),
            (None, None) => {
                self.stats.reject(out, id, BadInput::UnknownConverter);
                return false;
            }
        };
        if let Err(b) = ConverterMonitor::check(&profile, m) {
            self.stats.reject(out, id, b);
            if let Some(c) = self.converters.get_mut(id) {
                c.garbage(m, at, &mut self.stats);
            }
            return false;
        }
        if self.converters.contains_key(id) {
            return true;
        }
        if self.converters.len() >= self.cfg.max_converters {
            self.stats.reject(out, id, BadInput::TooManyConverters);
            return false;
        }
        let key = profile
            .settings
            .as_ref()
            .map_or_else(TableKey::given, TableKey::of);
        let table = self.tables.get(&key);
        if let (None, Some(settings)) = (&table, &profile.settings) {
            self.request(key.clone(), settings.clone(), false, out);
        }
        let c = ConverterMonitor::new(profile, key, table);
        self.converters.insert(id.clone(), c);
        out.new_converter = true;
        true
    }

    /// The converter `id` drifted to `pre_fault`: its table for that point
    /// (the configured post-fault target stays), from memory or asked for.
    /// Pre-fault currents are rounded to 0.01 pu, so that turbines at
    /// nearly the same point share a table.
    fn retable(&mut self, id: &str, pre_fault: OperatingPoint, out: &mut Output) {
        let Some(c) = self.converters.get_mut(id) else {
            return;
        };
        let Some(mut s) = c.profile.settings.clone() else {
            return;
        };
        let ib = c.profile.model.params.base.current_peak_a;
        let round = |x: f64| (x * 100.0).round() / 100.0;
        s.pre_id_pu = round(pre_fault.i_d_a / ib);
        s.pre_iq_pu = round(pre_fault.i_q_a / ib);
        let key = TableKey::of(&s);
        if key == c.table_key {
            return;
        }
        match self.tables.get(&key) {
            Some(t) => {
                out.table_changed |= c.offer_table(key, t);
            }
            None => {
                c.wanted = Some(key.clone());
                self.request(key, s, true, out);
            }
        }
    }

    /// Ask for the table of `key` unless it was asked for already.
    fn request(&mut self, key: TableKey, settings: Settings, drift: bool, out: &mut Output) {
        if self.failed.contains_key(&key) || !self.requested.insert(key.clone()) {
            return;
        }
        out.table_requests.push(TableRequest {
            key,
            settings,
            drift,
        });
    }

    /// The tables of every profile of the farm at its configured point that
    /// are not in memory: ask for them at start-up, before any measurement.
    pub fn prefetch(&mut self) -> Vec<TableRequest> {
        let mut out = Output::default();
        let settings: Vec<Settings> = self
            .farm
            .profiles()
            .filter_map(|p| p.settings.clone())
            .collect();
        for s in settings {
            let key = TableKey::of(&s);
            if self.tables.get(&key).is_none() {
                self.request(key, s, false, &mut out);
            }
        }
        out.table_requests
    }

    /// The table of `key` is computed (or failed, with the reason): every
    /// converter waiting for it takes it (at once in NORMAL, else at its next
    /// NORMAL measurement). A table may come again for the same key, more
    /// complete (a partial one first, [`crate::table::STILL_COMPUTING`]):
    /// the converters holding the earlier one take it the same way.
    /// Returns the converters whose table changed now (announce their
    /// boundaries).
    pub fn table_ready(
        &mut self,
        key: &TableKey,
        result: Result<Arc<TlroaTable>, String>,
    ) -> Vec<String> {
        self.requested.remove(key);
        let table = match result {
            Ok(t) => t,
            Err(why) => {
                self.failed.insert(key.clone(), why);
                return Vec::new();
            }
        };
        self.tables.insert(key.clone(), Arc::clone(&table));
        let mut changed = Vec::new();
        for (id, c) in &mut self.converters {
            let waits = c.wanted.as_ref() == Some(key) || c.takes_update_of(key);
            if waits {
                c.wanted = None;
                if c.offer_table(key.clone(), Arc::clone(&table)) {
                    changed.push(id.clone());
                }
            }
        }
        changed.sort();
        changed
    }

    /// Every converter at a glance: its latest margin, condensed; publish
    /// it every [`FarmSummary::period_s`].
    pub fn summary(&self) -> FarmSummary {
        let lines = self
            .converters
            .values()
            .map(|c| c.summary.clone())
            .collect();
        let mut s = FarmSummary::of_lines(lines);
        s.stamp = self
            .converters
            .values()
            .map(|c| c.summary_stamp)
            .max_by_key(|t| t.as_nanos())
            .unwrap_or_default();
        s
    }

    /// Why the table of `key` failed, if it did.
    pub fn table_failure(&self, key: &TableKey) -> Option<&str> {
        self.failed.get(key).map(String::as_str)
    }

    /// Tables in memory now (at most [`MonitorConfig::max_tables`] unless
    /// more are in use).
    pub fn tables_in_memory(&self) -> usize {
        self.tables.len()
    }

    /// The table converter `id` is assessed with (`None`: not known).
    pub fn table_of(&self, id: &str) -> Option<&Arc<TlroaTable>> {
        self.converters.get(id)?.table()
    }

    /// The key of the table converter `id` uses (or waits for at start).
    pub fn table_key_of(&self, id: &str) -> Option<&TableKey> {
        self.converters.get(id).map(|c| &c.table_key)
    }

    /// The result of a deferred [`WindowsJob`]; stale ones are dropped.
    pub fn windows_ready(&mut self, r: WindowsResult) {
        if let Some(c) = self.converters.get_mut(&r.converter_id) {
            c.windows_ready(r);
        }
    }

    /// The deferred prediction that pushing `m` would apply and that has not
    /// come back yet: it is late, and will be applied at the first
    /// measurement after [`Monitor::windows_ready`] got it.
    pub fn waiting_for(&self, m: &ConverterMeasurement) -> Option<u64> {
        self.converters
            .get(&m.converter_id)?
            .waiting_for(m.stamp.as_secs_f64())
    }

    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Count a payload that a transport could not decode.
    pub fn count_undecodable(&mut self) {
        self.stats.count(BadInput::Undecodable);
    }

    /// The converters tracked so far.
    pub fn converter_ids(&self) -> impl Iterator<Item = &str> {
        self.converters.keys().map(String::as_str)
    }

    /// The boundary messages of `converter_id`'s table (none while it has none).
    pub fn boundaries(&self, converter_id: &str) -> Vec<TlroaBoundary> {
        self.converters
            .get(converter_id)
            .map_or_else(Vec::new, |c| c.boundaries(converter_id))
    }

    /// Staleness and eviction at `now_s` on the node's clock (the clock of
    /// [`Received::at_s`]): the stale margins and events due, for every
    /// converter. Call it on a timer (the node: every few ms).
    pub fn liveness(&mut self, now_s: f64) -> Vec<Output> {
        let mut outs = Vec::new();
        let mut evict = Vec::new();
        for (id, c) in &mut self.converters {
            match c.liveness(id, now_s, &mut self.stats) {
                Liveliness::Quiet => {}
                Liveliness::Out(o) => {
                    if let Some(margin) = &o.margin {
                        c.summarise(margin);
                    }
                    outs.push(o)
                }
                Liveliness::Evict { idle_s } => evict.push((id.clone(), idle_s)),
            }
        }
        for (id, idle_s) in evict {
            self.converters.remove(&id);
            self.stats.evicted += 1;
            outs.push(Output {
                events: vec![Event::Evicted {
                    converter_id: id,
                    idle_s,
                }],
                ..Output::default()
            });
        }
        outs
    }

    /// Mark `converter_id` stale at once (its feed said it is gone, e.g. a
    /// vanished liveliness token); `None` if unknown or already stale.
    pub fn mark_stale(&mut self, converter_id: &str, now_s: f64) -> Option<Output> {
        let c = self.converters.get_mut(converter_id)?;
        if !c.liveness.mark(now_s) {
            return None;
        }
        self.stats.stale += 1;
        let silent_s = now_s - c.liveness.last_used_s();
        let margin = c.stale_margin(converter_id, now_s);
        c.summarise(&margin);
        Some(Output {
            margin: Some(margin),
            events: vec![Event::Stale {
                converter_id: converter_id.to_string(),
                cause: StaleCause::FeedGone,
                silent_s,
            }],
            ..Output::default()
        })
    }
}

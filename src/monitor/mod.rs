//! The monitor: measurement → state estimate → fault phase → TLRoA lookup.
//!
//! Push-driven and pure: [`Monitor::push`] takes one decoded measurement and
//! returns what to publish ([`Output`]); it never blocks, allocates little,
//! and does no I/O, so tests drive it synchronously and the transports only
//! adapt. Many converters share one TLRoA table, keyed by `converter_id`.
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

pub mod estimate;
pub mod intake;
pub mod liveness;
pub mod phase;

use crate::assessment::{clearing_windows, post_clearing_point, FaultOnPrediction, RampWindows};
use crate::model::pll::{wrap_angle, Inputs, PllModel};
use crate::model::OperatingPoint;
use crate::table::TlroaTable;
use crate::wire::{
    ClearingWindows, ConverterMeasurement, DataStatus, Phase, RampMargin, StabilityMargin, Time,
    TlroaBoundary,
};
use estimate::{Estimate, StateEstimator};
use intake::{Arrival, Intake, IntakeConfig, SourceCounts, MAX_SOURCES};
use liveness::{Change, Liveness, StaleCause};
use phase::{PhaseConfig, PhaseMachine, Transition};
use std::collections::HashMap;
use std::sync::Arc;

/// Monitor settings. Voltages are given per-unit of the table's base here
/// (the edge) and converted to SI once in [`Monitor::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorConfig {
    /// Estimated |v_g| below this starts a fault [pu].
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
            + self.undecodable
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

/// What is known about the current fault.
#[derive(Debug, Clone)]
struct FaultContext {
    inception_s: f64,
    /// Filtered fault inputs (measured V_g, i_d, i_q).
    inputs: Inputs,
    /// Windows per ramp rate, [s since inception].
    windows: Vec<RampWindows>,
    /// End of the last prediction [s since inception].
    horizon_s: f64,
    last_windows_s: f64,
    pending: Option<PendingWindows>,
    /// Per-ramp margins frozen at clearing (published during RECOVERY).
    at_clearing: Option<Vec<RampMargin>>,
}

/// Everything the monitor keeps about one converter.
#[derive(Debug, Clone)]
struct Converter {
    /// Sorts what arrives before the estimator sees it.
    intake: Intake,
    estimator: StateEstimator,
    phase: PhaseMachine,
    good_streak: u32,
    last_margin_s: f64,
    fault: Option<FaultContext>,
    /// Filtered pre-fault (i_d, i_q) [A].
    pre_fault: Option<(f64, f64)>,
    table_requested: bool,
    /// Start of the current NORMAL stretch [s].
    normal_since_s: Option<f64>,
    /// Window predictions started so far.
    windows_seq: u64,
    /// When its samples arrive, on the node's clock.
    liveness: Liveness,
    /// The last estimate (for stale margins).
    last_estimate: Option<Estimate>,
    /// PLL angle [rad] and frequency [rad/s] of the last sample used.
    last_pll: Option<(f64, f64)>,
}

impl Converter {
    /// The converter's clock stepped by `step_s`: every time kept in its
    /// old timeline moves with it (a prediction under way is dropped: it
    /// was made in the old one).
    fn shift_clock(&mut self, step_s: f64) {
        self.phase.shift_clock(step_s);
        self.last_margin_s += step_s;
        if let Some(s) = self.normal_since_s.as_mut() {
            *s += step_s;
        }
        if let Some(f) = self.fault.as_mut() {
            f.inception_s += step_s;
            f.last_windows_s += step_s;
            f.pending = None;
        }
        self.estimator.reset();
        self.good_streak = 0;
    }
}

/// The monitor of many converters.
pub struct Monitor {
    table: Arc<TlroaTable>,
    model: PllModel,
    cfg: MonitorConfig,
    phase_cfg: PhaseConfig,
    observable_min_v: f64,
    max_v: f64,
    max_i: f64,
    converters: HashMap<String, Converter>,
    stats: Stats,
    defer_windows: bool,
}

impl Monitor {
    pub fn new(table: Arc<TlroaTable>, cfg: MonitorConfig) -> Self {
        let base = table.params.base;
        let v = base.voltage_peak_v;
        let max_ramp = table
            .scenario
            .ramp_rates_a_per_s
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        let ramp_s =
            (table.scenario.post_fault.i_d_a - table.scenario.fault.i_d_a).abs() / max_ramp;
        let phase_cfg = PhaseConfig {
            fault_enter_v: cfg.fault_enter_pu * v,
            fault_exit_v: cfg.fault_exit_pu * v,
            debounce_samples: cfg.debounce_samples.max(1),
            settle_delta_rad: 0.05,
            settle_omega_rad_s: 1.0,
            settle_hold_s: 0.05,
            recovery_timeout_s: ramp_s + table.scenario.settle_s + 2.0,
            saddle_delta_rad: std::f64::consts::PI - table.entries[0].system.stable_delta_rad(),
        };
        Monitor {
            model: PllModel::new(&table.params),
            observable_min_v: cfg.observable_min_pu * v,
            max_v: cfg.max_magnitude_pu * v,
            max_i: cfg.max_magnitude_pu * base.current_peak_a,
            table,
            cfg,
            phase_cfg,
            converters: HashMap::new(),
            stats: Stats::default(),
            defer_windows: false,
        }
    }

    /// Hand window predictions out as [`Output::windows_job`] instead of
    /// computing them in [`Monitor::push`] (needs `windows_delay_s > 0`).
    pub fn defer_windows(&mut self) {
        self.defer_windows = self.cfg.windows_delay_s > 0.0;
    }

    /// The result of a deferred [`WindowsJob`]; stale ones are dropped.
    pub fn windows_ready(&mut self, r: WindowsResult) {
        let pending = self
            .converters
            .get_mut(&r.converter_id)
            .and_then(|c| c.fault.as_mut())
            .and_then(|f| f.pending.as_mut())
            .filter(|p| p.seq == r.seq && p.result.is_none());
        if let Some(p) = pending {
            p.result = Some(r.windows);
        }
    }

    /// The deferred prediction that pushing `m` would apply and that has not
    /// come back yet: it is late, and will be applied at the first
    /// measurement after [`Monitor::windows_ready`] got it.
    pub fn waiting_for(&self, m: &ConverterMeasurement) -> Option<u64> {
        let p = self
            .converters
            .get(&m.converter_id)?
            .fault
            .as_ref()?
            .pending
            .as_ref()?;
        (p.result.is_none() && m.stamp.as_secs_f64() >= p.apply_at_s).then_some(p.seq)
    }

    pub fn table(&self) -> &Arc<TlroaTable> {
        &self.table
    }

    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Count a payload that a transport could not decode.
    pub fn count_undecodable(&mut self) {
        self.stats.count(BadInput::Undecodable);
    }

    /// Swap in a table computed in the background (same ramp rates or not).
    pub fn swap_table(&mut self, table: Arc<TlroaTable>) {
        let cfg = self.cfg.clone();
        let converters = std::mem::take(&mut self.converters);
        let stats = self.stats.clone();
        let defer = self.defer_windows;
        *self = Monitor::new(table, cfg);
        self.converters = converters;
        self.stats = stats;
        self.defer_windows = defer;
        for c in self.converters.values_mut() {
            c.table_requested = false;
        }
    }

    /// The converters tracked so far.
    pub fn converter_ids(&self) -> impl Iterator<Item = &str> {
        self.converters.keys().map(String::as_str)
    }

    /// The boundary messages of the current table, for `converter_id`.
    pub fn boundaries(&self, converter_id: &str) -> Vec<TlroaBoundary> {
        self.table
            .entries
            .iter()
            .map(|e| TlroaBoundary {
                converter_id: converter_id.to_string(),
                ramp_rate: e.ramp_a_per_s,
                settle_time: e.tlroa.settle_s,
                level: e.tlroa.level,
                delta: e.tlroa.vertices().iter().map(|p| p[0]).collect(),
                omega: e.tlroa.vertices().iter().map(|p| p[1]).collect(),
            })
            .collect()
    }

    /// A known converter, or a new one if there is room; `false` when it
    /// is rejected.
    fn admit(&mut self, m: &ConverterMeasurement, out: &mut Output) -> bool {
        if self.converters.contains_key(&m.converter_id) {
            return true;
        }
        if self.converters.len() >= self.cfg.max_converters {
            reject(
                &mut self.stats,
                out,
                &m.converter_id,
                BadInput::TooManyConverters,
            );
            return false;
        }
        let c = Converter {
            intake: Intake::new(self.intake_config()),
            estimator: StateEstimator::new(self.model, self.observable_min_v),
            phase: PhaseMachine::new(self.phase_cfg),
            good_streak: 0,
            last_margin_s: f64::NEG_INFINITY,
            fault: None,
            pre_fault: None,
            table_requested: false,
            normal_since_s: None,
            windows_seq: 0,
            liveness: Liveness::default(),
            last_estimate: None,
            last_pll: None,
        };
        self.converters.insert(m.converter_id.clone(), c);
        out.new_converter = true;
        true
    }

    /// Staleness and eviction at `now_s` on the node's clock (the clock of
    /// [`Received::at_s`]): the stale margins and events due, for every
    /// converter. Call it on a timer (the node: every few ms).
    pub fn liveness(&mut self, now_s: f64) -> Vec<Output> {
        let period = 1.0 / self.cfg.normal_margin_rate_hz;
        let mut outs = Vec::new();
        let mut evict = Vec::new();
        for (id, c) in &mut self.converters {
            // NaN (interval not known yet) gives the floor.
            let stale_after = (self.cfg.stale_after_intervals * c.liveness.interval_s())
                .max(self.cfg.stale_min_s);
            match c
                .liveness
                .check(now_s, stale_after, period, self.cfg.evict_after_s)
            {
                Change::Nothing => {}
                Change::BecameStale { cause, silent_s } => {
                    self.stats.stale += 1;
                    outs.push(Output {
                        margin: Some(stale_margin(&self.table, id, c, now_s)),
                        events: vec![Event::Stale {
                            converter_id: id.clone(),
                            cause,
                            silent_s,
                        }],
                        ..Output::default()
                    });
                }
                Change::StillStale => outs.push(Output {
                    margin: Some(stale_margin(&self.table, id, c, now_s)),
                    ..Output::default()
                }),
                Change::Resumed { stale_s } => outs.push(Output {
                    events: vec![Event::Resumed {
                        converter_id: id.clone(),
                        stale_s,
                    }],
                    ..Output::default()
                }),
                Change::Evict { idle_s } => evict.push((id.clone(), idle_s)),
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
        let c = &self.converters[converter_id];
        Some(Output {
            margin: Some(stale_margin(&self.table, converter_id, c, now_s)),
            events: vec![Event::Stale {
                converter_id: converter_id.to_string(),
                cause: StaleCause::FeedGone,
                silent_s,
            }],
            ..Output::default()
        })
    }

    fn intake_config(&self) -> IntakeConfig {
        IntakeConfig {
            dedup_window_s: self.cfg.dedup_window_s,
            dedup_window_samples: self.cfg.dedup_window_samples,
            resync_samples: self.cfg.clock_resync_samples,
            max_gap_s: self.cfg.max_gap_s,
        }
    }

    fn check(&self, m: &ConverterMeasurement) -> Result<(), BadInput> {
        let vals = [m.v_d, m.v_q, m.i_d, m.i_q, m.pll_angle, m.pll_frequency];
        if !vals.iter().all(|v| v.is_finite()) {
            return Err(BadInput::NotFinite);
        }
        if m.v_d.hypot(m.v_q) > self.max_v
            || m.i_d.hypot(m.i_q) > self.max_i
            || (m.pll_frequency - self.model.omega_g_rad_s).abs()
                > self.cfg.max_frequency_deviation_rad_s
            || m.pll_angle.abs() > 1e12
        {
            return Err(BadInput::AbsurdMagnitude);
        }
        Ok(())
    }

    /// Process one measurement (in-line use: no arrival time, one source).
    pub fn push(&mut self, m: &ConverterMeasurement) -> Output {
        self.receive(m, Received::default())
    }

    /// Process one measurement that arrived as `at` says.
    pub fn receive(&mut self, m: &ConverterMeasurement, at: Received) -> Output {
        let mut out = Output::default();
        let t = m.stamp.as_secs_f64();
        if let Err(b) = self.check(m) {
            reject(&mut self.stats, &mut out, &m.converter_id, b);
            // A converter sending garbage is not trusted for a while.
            if let Some(c) = self.converters.get_mut(&m.converter_id) {
                c.good_streak = 0;
                c.liveness.arrived(at.at_s);
            }
            return out;
        }
        if !self.admit(m, &mut out) {
            return out;
        }
        let c = self
            .converters
            .get_mut(&m.converter_id)
            .expect("admitted above");
        c.liveness.arrived(at.at_s);
        let source = at.source.min(MAX_SOURCES - 1);
        let (arrival, source_missing) = c.intake.classify(m.stamp.as_nanos(), source);
        self.stats.sources[source].received += 1;
        self.stats.sources[source].missing += source_missing;
        // Time since the previous sample used [s] (0 for the first).
        let dt = match arrival {
            Arrival::Duplicate => {
                self.stats.duplicates += 1;
                return out;
            }
            Arrival::Late => {
                reject(
                    &mut self.stats,
                    &mut out,
                    &m.converter_id,
                    BadInput::TimeBackwards,
                );
                return out;
            }
            Arrival::ClockStep { step_s } => {
                self.stats.clock_steps += 1;
                c.shift_clock(step_s);
                c.last_pll = Some((m.pll_angle, m.pll_frequency));
                out.events.push(Event::ClockStepped {
                    converter_id: m.converter_id.clone(),
                    step_s,
                });
                0.0
            }
            Arrival::New { dt_s, missing } => {
                self.stats.missing += missing;
                let dt = dt_s.unwrap_or(0.0);
                // The PLL integrates its frequency into its angle: an angle
                // that moved otherwise is a glitch (the next sample, measured
                // from it, is not used either).
                let jump = c.last_pll.is_some_and(|(a0, f0)| {
                    dt <= self.cfg.max_gap_s
                        && wrap_angle(m.pll_angle - a0 - 0.5 * (f0 + m.pll_frequency) * dt).abs()
                            > MAX_ANGLE_ERROR_RAD
                });
                c.last_pll = Some((m.pll_angle, m.pll_frequency));
                if jump {
                    reject(
                        &mut self.stats,
                        &mut out,
                        &m.converter_id,
                        BadInput::AngleJump,
                    );
                    c.good_streak = 0;
                    return out;
                }
                if dt > self.cfg.max_gap_s {
                    reject(&mut self.stats, &mut out, &m.converter_id, BadInput::Gap);
                    c.good_streak = 0;
                    // Across a gap during a dip the grid angle cannot be
                    // propagated, and a verdict at clearing not known yet.
                    let in_fault = c.phase.phase() == Phase::Fault;
                    if let Some(f) = c.fault.as_mut() {
                        c.estimator.reset();
                        if in_fault {
                            f.at_clearing = None;
                        }
                    }
                }
                dt
            }
        };
        c.good_streak = c.good_streak.saturating_add(1);
        c.liveness.used(at.at_s);
        self.stats.accepted += 1;
        let est = c.estimator.update(m, t);
        c.last_estimate = Some(est);
        out.estimate = Some(est);
        let trusted = c.good_streak >= self.cfg.trust_after_samples && est.delta_observed;
        let delta_s = self.table.entries[0].system.stable_delta_rad();
        let transition = c
            .phase
            .push(t, est.v_g_v, est.delta_rad, est.omega_rad_s, delta_s);
        let id = &m.converter_id;
        match transition {
            Some(Transition::FaultDetected { inception_s }) => {
                c.fault = Some(FaultContext {
                    inception_s,
                    inputs: Inputs::from(self.table.scenario.fault),
                    windows: Vec::new(),
                    horizon_s: 0.0,
                    last_windows_s: f64::NEG_INFINITY,
                    pending: None,
                    at_clearing: None,
                });
                out.events.push(Event::FaultDetected {
                    converter_id: id.clone(),
                    inception_s,
                });
            }
            Some(Transition::Cleared { clearing_s }) => {
                let inception = c.fault.as_ref().map_or(clearing_s, |f| f.inception_s);
                let stable: Vec<f64> = c
                    .fault
                    .as_ref()
                    .and_then(|f| f.at_clearing.as_ref())
                    .map(|r| {
                        r.iter()
                            .filter(|m| m.stable_if_cleared_now)
                            .map(|m| m.ramp_rate)
                            .collect()
                    })
                    .unwrap_or_default();
                out.events.push(Event::FaultCleared {
                    converter_id: id.clone(),
                    clearing_s,
                    fault_duration_s: clearing_s - inception,
                    predicted_stable_ramps_a_per_s: stable,
                });
            }
            Some(Transition::Settled { t_s }) => {
                // A prediction of the fault still under way is published
                // when it comes (late); the context goes with it.
                if c.fault.as_ref().is_some_and(|f| f.pending.is_none()) {
                    c.fault = None;
                }
                out.events.push(Event::Settled {
                    converter_id: id.clone(),
                    t_s,
                });
            }
            Some(Transition::LostSync { t_s }) => out.events.push(Event::LostSync {
                converter_id: id.clone(),
                t_s,
            }),
            Some(Transition::Resynchronised { t_s, pole_slips }) => {
                if c.fault.as_ref().is_some_and(|f| f.pending.is_none()) {
                    c.fault = None;
                }
                out.events.push(Event::Resynchronised {
                    converter_id: id.clone(),
                    t_s,
                    pole_slips,
                });
            }
            None => {}
        }
        let phase = c.phase.phase();
        if phase != Phase::Normal {
            c.normal_since_s = None;
        }
        let table = &self.table;
        let model = &self.model;
        match phase {
            Phase::Fault => {
                let f = c.fault.as_mut().expect("a fault context exists in FAULT");
                // The fault inputs: the configured ones while the current
                // step's transient lasts, then the measured ones, smoothed.
                let elapsed = t - f.inception_s;
                if elapsed > FAULT_TRANSIENT_S {
                    let u = est.inputs();
                    let a = 0.05;
                    f.inputs.v_g += a * (u.v_g - f.inputs.v_g);
                    f.inputs.i_d += a * (u.i_d - f.inputs.i_d);
                    f.inputs.i_q += a * (u.i_q - f.inputs.i_q);
                }
                refresh_windows(
                    f,
                    &mut c.windows_seq,
                    Refresh {
                        table,
                        model,
                        cfg: &self.cfg,
                        defer: self.defer_windows,
                        m,
                        t,
                        elapsed,
                        state: est.state(),
                    },
                    &mut out,
                );
                let ramps = ramp_margins(
                    model,
                    &f.inputs,
                    table,
                    &est,
                    &f.windows,
                    elapsed,
                    f.horizon_s,
                    trusted,
                );
                // The verdict at clearing is the one of the last sample that
                // still saw the dip: the debounce samples after the voltage
                // returned already carry the real clearing jump.
                if est.v_g_v < self.phase_cfg.fault_exit_v {
                    f.at_clearing = Some(ramps.clone());
                }
                out.margin = Some(margin_msg(
                    m,
                    Phase::Fault,
                    status(trusted),
                    elapsed,
                    &est,
                    ramps,
                ));
                c.last_margin_s = t;
            }
            Phase::Recovery | Phase::LostSync => {
                // A prediction of the fault that came back after clearing
                // still goes out (late), for the record.
                if let Some(f) = c.fault.as_mut() {
                    apply_windows(f, table, id, t, &mut out);
                }
                let (elapsed, ramps) = match &c.fault {
                    Some(f) => (t - f.inception_s, f.at_clearing.clone().unwrap_or_default()),
                    None => (0.0, Vec::new()),
                };
                let ramps = ramps
                    .into_iter()
                    .map(|r| RampMargin {
                        stable_if_cleared_now: r.stable_if_cleared_now && phase == Phase::Recovery,
                        ..r
                    })
                    .collect();
                out.margin = Some(margin_msg(m, phase, status(trusted), elapsed, &est, ramps));
                c.last_margin_s = t;
            }
            Phase::Normal => {
                if let Some(f) = c.fault.as_mut() {
                    apply_windows(f, table, id, t, &mut out);
                    if f.pending.is_none() {
                        c.fault = None;
                    }
                }
                // Track the operating point (a 0.5 s average, from 2 s after
                // the last settling on) and ask for a new table when it drifts.
                let since = *c.normal_since_s.get_or_insert(t);
                if t - since > 2.0 {
                    let a = dt.clamp(0.0, 0.1) / 0.5;
                    let pf = c.pre_fault.get_or_insert((est.i_d_a, est.i_q_a));
                    pf.0 += a * (est.i_d_a - pf.0);
                    pf.1 += a * (est.i_q_a - pf.1);
                    let ib = table.params.base.current_peak_a;
                    let drift = ((pf.0 - table.scenario.post_fault.i_d_a) / ib)
                        .hypot((pf.1 - table.scenario.pre_fault.i_q_a) / ib);
                    if drift > self.cfg.retable_drift_pu && !c.table_requested && t - since > 4.0 {
                        c.table_requested = true;
                        out.events.push(Event::TableRequested {
                            converter_id: id.clone(),
                            pre_fault: OperatingPoint {
                                v_g_v: table.scenario.pre_fault.v_g_v,
                                i_d_a: pf.0,
                                i_q_a: pf.1,
                            },
                        });
                    }
                }
                if t - c.last_margin_s >= 1.0 / self.cfg.normal_margin_rate_hz {
                    c.last_margin_s = t;
                    // As if a fault with the configured currents began and was cleared now.
                    let fault = Inputs::from(table.scenario.fault);
                    let ramps = ramp_margins(model, &fault, table, &est, &[], 0.0, 0.0, trusted);
                    out.margin = Some(margin_msg(
                        m,
                        Phase::Normal,
                        status(trusted),
                        0.0,
                        &est,
                        ramps,
                    ));
                }
            }
        }
        out
    }
}

/// What [`refresh_windows`] reads.
struct Refresh<'a> {
    table: &'a Arc<TlroaTable>,
    model: &'a PllModel,
    cfg: &'a MonitorConfig,
    defer: bool,
    m: &'a ConverterMeasurement,
    t: f64,
    elapsed: f64,
    state: crate::model::Vec2,
}

/// The windows' pipeline during a fault: start a prediction when one is
/// due, apply the one whose time has come. Out of line: rare work, kept off
/// the code of every measurement.
#[inline(never)]
fn refresh_windows(f: &mut FaultContext, windows_seq: &mut u64, r: Refresh<'_>, out: &mut Output) {
    // Start a prediction when one is due (and none runs) …
    let due = r.t - f.last_windows_s >= r.cfg.windows_period_s
        || (f.windows.is_empty() && f.pending.is_none());
    if due && f.pending.is_none() {
        f.last_windows_s = r.t;
        *windows_seq += 1;
        let job = WindowsJob {
            converter_id: r.m.converter_id.clone(),
            seq: *windows_seq,
            table: Arc::clone(r.table),
            model: *r.model,
            inputs: f.inputs,
            elapsed_s: r.elapsed,
            state: r.state,
            horizon_s: r.elapsed + r.cfg.horizon_ahead_s,
        };
        let pending = PendingWindows {
            seq: job.seq,
            stamp: r.m.stamp,
            elapsed_s: r.elapsed,
            horizon_s: job.horizon_s,
            apply_at_s: r.t + r.cfg.windows_delay_s.max(0.0),
            table: Arc::clone(r.table),
            result: None,
            late: false,
        };
        let result = if r.defer {
            out.windows_job = Some(Box::new(job));
            None
        } else {
            Some(job.run().windows)
        };
        f.pending = Some(PendingWindows { result, ..pending });
    }
    // … and apply the one whose time has come.
    apply_windows(f, r.table, &r.m.converter_id, r.t, out);
}

/// Apply the pending prediction if its time has come and it is back (a
/// deferred one that is not back yet stays pending: it is late, and
/// applied at the first measurement after it came; counted once in
/// [`Output::windows_late`]).
fn apply_windows(
    f: &mut FaultContext,
    table: &Arc<TlroaTable>,
    converter_id: &str,
    t: f64,
    out: &mut Output,
) {
    let Some(p) = f.pending.as_mut().filter(|p| t >= p.apply_at_s) else {
        return;
    };
    if p.result.is_none() {
        out.windows_late |= !p.late;
        p.late = true;
        return;
    }
    let p = f.pending.take().expect("checked");
    {
        match p.result {
            Some(Some(fresh)) if Arc::ptr_eq(&p.table, table) => {
                f.windows = if f.windows.is_empty() {
                    fresh
                } else {
                    merge_windows(&f.windows, fresh, p.elapsed_s)
                };
                f.horizon_s = p.horizon_s;
                for w in &f.windows {
                    out.windows.push(ClearingWindows {
                        stamp: p.stamp,
                        converter_id: converter_id.to_string(),
                        fault_inception: Time::from_secs_f64(f.inception_s),
                        horizon: p.horizon_s,
                        ramp_rate: w.ramp_a_per_s,
                        window_start: w.stable_intervals_s.iter().map(|i| i[0]).collect(),
                        window_end: w.stable_intervals_s.iter().map(|i| i[1]).collect(),
                    });
                }
            }
            // No prediction (it failed), or a table swapped since.
            _ => {}
        }
    }
}

/// Count a bad input and say so in the output: every class, every path.
fn reject(stats: &mut Stats, out: &mut Output, id: &str, b: BadInput) {
    stats.count(b);
    out.events.push(Event::Rejected {
        converter_id: id.to_string(),
        reason: b,
    });
}

/// Keep the windows already lived through from `old` (up to `now`) and take
/// the fresh prediction from `now` on; intervals that meet at `now` join.
fn merge_windows(old: &[RampWindows], fresh: Vec<RampWindows>, now: f64) -> Vec<RampWindows> {
    fresh
        .into_iter()
        .map(|mut f| {
            let Some(o) = old.iter().find(|o| o.ramp_a_per_s == f.ramp_a_per_s) else {
                return f;
            };
            let mut iv: Vec<[f64; 2]> = o
                .stable_intervals_s
                .iter()
                .filter(|w| w[0] < now)
                .map(|w| [w[0], w[1].min(now)])
                .collect();
            for w in f.stable_intervals_s {
                match iv.last_mut() {
                    Some(last) if (w[0] - last[1]).abs() < 1e-9 => last[1] = w[1],
                    _ => iv.push(w),
                }
            }
            let mut edges: Vec<f64> = o
                .critical_clearing_times_s
                .iter()
                .copied()
                .filter(|&e| e < now)
                .collect();
            edges.extend(
                f.critical_clearing_times_s
                    .iter()
                    .copied()
                    .filter(|&e| e >= now),
            );
            f.stable_intervals_s = iv;
            f.critical_clearing_times_s = edges;
            f
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn ramp_margins(
    model: &PllModel,
    fault: &Inputs,
    table: &TlroaTable,
    est: &Estimate,
    windows: &[RampWindows],
    elapsed: f64,
    horizon: f64,
    trusted: bool,
) -> Vec<RampMargin> {
    let x = est.state();
    table
        .entries
        .iter()
        .map(|e| {
            let p = post_clearing_point(model, fault, e, &x);
            let d = e.tlroa.signed_distance(&p);
            let w = windows.iter().find(|w| w.ramp_a_per_s == e.ramp_a_per_s);
            let (close, next) = match w {
                Some(w) => {
                    let current = w
                        .stable_intervals_s
                        .iter()
                        .find(|i| elapsed >= i[0] && elapsed <= i[1]);
                    // A window that reaches the horizon is open: no closing time known.
                    let close = match current {
                        Some(i) if i[1] < horizon - 1e-9 => i[1] - elapsed,
                        _ => f64::NAN,
                    };
                    let next = if current.is_some() {
                        f64::NAN
                    } else {
                        w.stable_intervals_s
                            .iter()
                            .find(|i| i[0] > elapsed)
                            .map_or(f64::NAN, |i| i[0] - elapsed)
                    };
                    (close, next)
                }
                None => (f64::NAN, f64::NAN),
            };
            RampMargin {
                ramp_rate: e.ramp_a_per_s,
                stable_if_cleared_now: trusted && d > 0.0,
                boundary_distance: if trusted { d } else { f64::NAN },
                time_to_window_close: if trusted { close } else { f64::NAN },
                time_to_next_window: if trusted { next } else { f64::NAN },
            }
        })
        .collect()
}

/// The margin of a converter whose data is stale: the phase as last known,
/// nothing stable, stamped on the converter's clock as if it had gone on
/// (its newest stamp plus the silence since, so stamps keep increasing).
fn stale_margin(table: &TlroaTable, id: &str, c: &Converter, now_s: f64) -> StabilityMargin {
    let silent_s = now_s - c.liveness.last_used_s();
    let silent_ns = if silent_s.is_finite() {
        (silent_s.clamp(0.0, 1e9) * 1e9) as i64
    } else {
        0
    };
    let stamp = Time::from_nanos(c.intake.newest_ns().unwrap_or(0).saturating_add(silent_ns));
    let phase = c.phase.phase();
    let fault_elapsed = match (&c.fault, phase) {
        (Some(f), Phase::Fault | Phase::Recovery | Phase::LostSync) => {
            stamp.as_secs_f64() - f.inception_s
        }
        _ => 0.0,
    };
    let (delta, omega) = c.last_estimate.map_or((f64::NAN, f64::NAN), |e| {
        (wrap_angle(e.delta_rad), e.omega_rad_s)
    });
    StabilityMargin {
        stamp,
        converter_id: id.to_string(),
        phase: phase.into(),
        data_status: DataStatus::Stale.into(),
        fault_elapsed,
        delta,
        omega,
        recommended_ramp_rate: f64::NAN,
        ramps: table
            .entries
            .iter()
            .map(|e| RampMargin {
                ramp_rate: e.ramp_a_per_s,
                stable_if_cleared_now: false,
                boundary_distance: f64::NAN,
                time_to_window_close: f64::NAN,
                time_to_next_window: f64::NAN,
            })
            .collect(),
    }
}

/// The status of margins from data that is `trusted` or not.
fn status(trusted: bool) -> DataStatus {
    if trusted {
        DataStatus::Ok
    } else {
        DataStatus::Untrusted
    }
}

/// The margin message; nothing is stable unless the data is [`DataStatus::Ok`].
fn margin_msg(
    m: &ConverterMeasurement,
    phase: Phase,
    status: DataStatus,
    elapsed: f64,
    est: &Estimate,
    mut ramps: Vec<RampMargin>,
) -> StabilityMargin {
    if status != DataStatus::Ok {
        for r in &mut ramps {
            r.stable_if_cleared_now = false;
        }
    }
    let recommended = ramps
        .iter()
        .filter(|r| r.stable_if_cleared_now)
        .map(|r| r.ramp_rate)
        .fold(f64::NAN, f64::max);
    StabilityMargin {
        stamp: m.stamp,
        converter_id: m.converter_id.clone(),
        phase: phase.into(),
        data_status: status.into(),
        fault_elapsed: elapsed,
        delta: wrap_angle(est.delta_rad),
        omega: est.omega_rad_s,
        recommended_ramp_rate: recommended,
        ramps,
    }
}

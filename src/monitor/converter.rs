//! One converter's monitor: intake → estimate → phase → assessment, against
//! the converter's own TLRoA table.
//!
//! The converter owns its table handle (an `Arc` shared with the converters
//! of the same key). Without one (not computed yet, or it failed) it is
//! still estimated and phased, and its margins say `DATA_NOT_KNOWN`, never
//! stable. A new table replaces the old one atomically for this converter
//! only: at once when it is in NORMAL or had none, else at its next NORMAL
//! measurement; the windows of the old table go with it.

use super::estimate::{Estimate, StateEstimator};
use super::intake::{Arrival, Intake, IntakeConfig, MAX_SOURCES};
use super::liveness::{Change, Liveness};
use super::phase::{PhaseMachine, Transition};
use super::profile::Profile;
use super::tables::TableKey;
use super::{
    BadInput, Event, Output, PendingWindows, Received, Stats, WindowsJob, WindowsResult,
    FAULT_TRANSIENT_S, MAX_ANGLE_ERROR_RAD,
};
use crate::assessment::{post_clearing_point, RampWindows};
use crate::model::pll::{wrap_angle, Inputs, PllModel};
use crate::model::{OperatingPoint, Vec2};
use crate::table::TlroaTable;
use crate::wire::{
    ClearingWindows, ConverterMeasurement, ConverterSummary, DataStatus, Phase, RampMargin,
    StabilityMargin, Time, TlroaBoundary,
};
use std::sync::Arc;

/// What is known about the current fault.
#[derive(Debug, Clone)]
struct FaultContext {
    inception_s: f64,
    /// Filtered fault inputs (measured V_g, i_d, i_q).
    inputs: Inputs,
    /// Windows per ramp rate of the converter's table, [s since inception].
    windows: Vec<RampWindows>,
    /// End of the last prediction [s since inception].
    horizon_s: f64,
    last_windows_s: f64,
    pending: Option<PendingWindows>,
    /// Per-ramp margins frozen at clearing (published during RECOVERY).
    at_clearing: Option<Vec<RampMargin>>,
}

/// The per-converter state machine.
#[derive(Debug, Clone)]
pub(super) struct ConverterMonitor {
    pub(super) profile: Arc<Profile>,
    /// `None`: not ready (or failed): not known.
    table: Option<Arc<TlroaTable>>,
    /// The key of `table`, or of the one it waits for.
    pub(super) table_key: TableKey,
    /// A new table waiting for the converter's next NORMAL measurement.
    staged: Option<(TableKey, Arc<TlroaTable>)>,
    /// A drift was reported and its table not installed yet.
    pub(super) drift_reported: bool,
    /// The key of a table it drifted to, asked for and not ready.
    pub(super) wanted: Option<TableKey>,
    /// Its line of the farm summary: its latest margin, condensed (updated
    /// in place, no allocation per margin).
    pub(super) summary: ConverterSummary,
    /// The stamp of its latest margin.
    pub(super) summary_stamp: Time,
    intake: Intake,
    estimator: StateEstimator,
    phase: PhaseMachine,
    good_streak: u32,
    last_margin_s: f64,
    fault: Option<FaultContext>,
    /// Filtered pre-fault (i_d, i_q) [A].
    pre_fault: Option<(f64, f64)>,
    /// Start of the current NORMAL stretch [s].
    normal_since_s: Option<f64>,
    /// Window predictions started so far.
    windows_seq: u64,
    /// When its samples arrive, on the node's clock.
    pub(super) liveness: Liveness,
    /// The last estimate (for stale margins).
    last_estimate: Option<Estimate>,
    /// PLL angle [rad] and frequency [rad/s] of the last sample used.
    last_pll: Option<(f64, f64)>,
}

impl ConverterMonitor {
    pub(super) fn new(
        profile: Arc<Profile>,
        table_key: TableKey,
        table: Option<Arc<TlroaTable>>,
    ) -> Self {
        let cfg = &profile.model.cfg;
        let intake = Intake::new(IntakeConfig {
            dedup_window_s: cfg.dedup_window_s,
            dedup_window_samples: cfg.dedup_window_samples,
            resync_samples: cfg.clock_resync_samples,
            max_gap_s: cfg.max_gap_s,
        });
        let m = &profile.model;
        ConverterMonitor {
            estimator: StateEstimator::new(m.pll, m.observable_min_v),
            phase: PhaseMachine::new(m.phase),
            intake,
            profile,
            table,
            table_key,
            staged: None,
            drift_reported: false,
            wanted: None,
            summary: ConverterSummary::default(),
            summary_stamp: Time::default(),
            good_streak: 0,
            last_margin_s: f64::NEG_INFINITY,
            fault: None,
            pre_fault: None,
            normal_since_s: None,
            windows_seq: 0,
            liveness: Liveness::default(),
            last_estimate: None,
            last_pll: None,
        }
    }

    /// Take `m` (its latest margin) into its summary line.
    pub(super) fn summarise(&mut self, m: &StabilityMargin) {
        self.summary.update(m);
        self.summary_stamp = m.stamp;
    }

    pub(super) fn table(&self) -> Option<&Arc<TlroaTable>> {
        self.table.as_ref()
    }

    /// Use `table` (of `key`) from now on, or from the next NORMAL
    /// measurement if a fault is under way; `true` if it is in use now.
    pub(super) fn offer_table(&mut self, key: TableKey, table: Arc<TlroaTable>) -> bool {
        if self.table.is_some() && self.phase.phase() != Phase::Normal {
            self.staged = Some((key, table));
            return false;
        }
        self.install(key, table);
        true
    }

    /// Whether a newer table of `key` (a partial table's whole one) is for
    /// this converter: it holds `key`'s table, or waits for it at start,
    /// and is not moving to another key (a drift's table wanted or staged).
    pub(super) fn takes_update_of(&self, key: &TableKey) -> bool {
        &self.table_key == key
            && self.wanted.is_none()
            && self.staged.as_ref().is_none_or(|(k, _)| k == key)
    }

    /// Swap the table in; nothing of the old one stays (its windows, a
    /// prediction under way with it).
    fn install(&mut self, key: TableKey, table: Arc<TlroaTable>) {
        self.table = Some(table);
        self.table_key = key;
        self.staged = None;
        self.drift_reported = false;
        if let Some(f) = self.fault.as_mut() {
            f.windows.clear();
            f.pending = None;
            f.horizon_s = 0.0;
        }
    }

    /// Not a well-formed sample for this converter's ratings.
    pub(super) fn check(profile: &Profile, m: &ConverterMeasurement) -> Result<(), BadInput> {
        let vals = [m.v_d, m.v_q, m.i_d, m.i_q, m.pll_angle, m.pll_frequency];
        if !vals.iter().all(|v| v.is_finite()) {
            return Err(BadInput::NotFinite);
        }
        let model = &profile.model;
        if m.v_d.hypot(m.v_q) > model.max_v
            || m.i_d.hypot(m.i_q) > model.max_i
            || (m.pll_frequency - model.pll.omega_g_rad_s).abs()
                > model.cfg.max_frequency_deviation_rad_s
            || m.pll_angle.abs() > 1e12
        {
            return Err(BadInput::AbsurdMagnitude);
        }
        Ok(())
    }

    /// A sample that failed [`ConverterMonitor::check`]: not trusted for a while.
    /// It came, so it is counted as received (and not as missing).
    pub(super) fn garbage(&mut self, m: &ConverterMeasurement, at: Received, stats: &mut Stats) {
        self.good_streak = 0;
        self.liveness.arrived(at.at_s);
        let source = at.source.min(MAX_SOURCES - 1);
        let (source_missing, missing) = self.intake.rejected(m.stamp.as_nanos(), source);
        stats.came(source, source_missing);
        stats.missing += missing;
    }

    /// One checked measurement, top to bottom.
    pub(super) fn push(
        &mut self,
        m: &ConverterMeasurement,
        at: Received,
        defer: bool,
        stats: &mut Stats,
        out: &mut Output,
    ) {
        let Some(dt) = self.intake(m, at, stats, out) else {
            return;
        };
        let t = m.stamp.as_secs_f64();
        self.good_streak = self.good_streak.saturating_add(1);
        self.liveness.used(at.at_s);
        stats.accepted += 1;
        let est = self.estimator.update(m, t);
        self.last_estimate = Some(est);
        out.estimate = Some(est);
        let trusted = self.good_streak >= self.profile.model.cfg.trust_after_samples
            && est.delta_observed
            && est.xi_known;
        self.advance_phase(&m.converter_id, t, &est, out);
        let phase = self.phase.phase();
        if phase != Phase::Normal {
            self.normal_since_s = None;
        }
        match phase {
            Phase::Fault => self.assess_fault(m, t, &est, trusted, defer, out),
            Phase::Recovery | Phase::LostSync => {
                self.assess_after_clearing(m, t, &est, trusted, out)
            }
            Phase::Normal => self.assess_normal(m, t, dt, &est, trusted, out),
        }
    }

    /// Sort the sample (duplicate, late, clock step, gap, glitch); the time
    /// since the previous sample used [s], or `None` if it is not used.
    fn intake(
        &mut self,
        m: &ConverterMeasurement,
        at: Received,
        stats: &mut Stats,
        out: &mut Output,
    ) -> Option<f64> {
        self.liveness.arrived(at.at_s);
        let source = at.source.min(MAX_SOURCES - 1);
        let (arrival, source_missing) = self.intake.classify(m.stamp.as_nanos(), source);
        stats.came(source, source_missing);
        let id = &m.converter_id;
        match arrival {
            Arrival::Duplicate => {
                stats.duplicates += 1;
                None
            }
            Arrival::Late => {
                stats.reject(out, id, BadInput::TimeBackwards);
                None
            }
            Arrival::ClockStep { step_s } => {
                stats.clock_steps += 1;
                self.shift_clock(step_s);
                self.last_pll = Some((m.pll_angle, m.pll_frequency));
                out.events.push(Event::ClockStepped {
                    converter_id: id.clone(),
                    step_s,
                });
                Some(0.0)
            }
            Arrival::New { dt_s, missing } => {
                stats.missing += missing;
                let dt = dt_s.unwrap_or(0.0);
                let max_gap_s = self.profile.model.cfg.max_gap_s;
                // The PLL integrates its frequency into its angle: an angle
                // that moved otherwise is a glitch (the next sample, measured
                // from it, is not used either).
                let jump = self.last_pll.is_some_and(|(a0, f0)| {
                    dt <= max_gap_s
                        && wrap_angle(m.pll_angle - a0 - 0.5 * (f0 + m.pll_frequency) * dt).abs()
                            > MAX_ANGLE_ERROR_RAD
                });
                self.last_pll = Some((m.pll_angle, m.pll_frequency));
                if jump {
                    stats.reject(out, id, BadInput::AngleJump);
                    self.good_streak = 0;
                    return None;
                }
                if dt > max_gap_s {
                    stats.reject(out, id, BadInput::Gap);
                    self.good_streak = 0;
                    // Across a gap during a dip the grid angle cannot be
                    // propagated, and a verdict at clearing not known yet.
                    let in_fault = self.phase.phase() == Phase::Fault;
                    if let Some(f) = self.fault.as_mut() {
                        self.estimator.reset();
                        if in_fault {
                            f.at_clearing = None;
                        }
                    }
                }
                Some(dt)
            }
        }
    }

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

    /// The phase machine's step, and the events of its transitions.
    fn advance_phase(&mut self, id: &str, t: f64, est: &Estimate, out: &mut Output) {
        let model = &self.profile.model;
        let transition = self.phase.push(
            t,
            est.v_g_v,
            est.delta_rad,
            est.omega_rad_s,
            model.stable_delta_rad,
        );
        let converter_id = id.to_string();
        let event = match transition {
            None => return,
            Some(Transition::FaultDetected { inception_s }) => {
                self.fault = Some(FaultContext {
                    inception_s,
                    inputs: Inputs::from(model.scenario.fault),
                    windows: Vec::new(),
                    horizon_s: 0.0,
                    last_windows_s: f64::NEG_INFINITY,
                    pending: None,
                    at_clearing: None,
                });
                Event::FaultDetected {
                    converter_id,
                    inception_s,
                }
            }
            Some(Transition::Cleared { clearing_s }) => {
                let f = self.fault.as_ref();
                let inception = f.map_or(clearing_s, |f| f.inception_s);
                let stable = f
                    .and_then(|f| f.at_clearing.as_ref())
                    .map(|r| {
                        r.iter()
                            .filter(|m| m.stable_if_cleared_now)
                            .map(|m| m.ramp_rate)
                            .collect()
                    })
                    .unwrap_or_default();
                Event::FaultCleared {
                    converter_id,
                    clearing_s,
                    fault_duration_s: clearing_s - inception,
                    predicted_stable_ramps_a_per_s: stable,
                }
            }
            Some(Transition::Settled { t_s }) => {
                self.end_fault_context();
                Event::Settled { converter_id, t_s }
            }
            Some(Transition::LostSync { t_s }) => Event::LostSync { converter_id, t_s },
            Some(Transition::Resynchronised { t_s, pole_slips }) => {
                self.end_fault_context();
                Event::Resynchronised {
                    converter_id,
                    t_s,
                    pole_slips,
                }
            }
        };
        out.events.push(event);
    }

    /// The fault is over: its context goes, unless a prediction of it is
    /// still under way (published when it comes, late).
    fn end_fault_context(&mut self) {
        if self.fault.as_ref().is_some_and(|f| f.pending.is_none()) {
            self.fault = None;
        }
    }

    /// FAULT: follow the fault inputs, refresh the windows, the margin of
    /// clearing now.
    fn assess_fault(
        &mut self,
        m: &ConverterMeasurement,
        t: f64,
        est: &Estimate,
        trusted: bool,
        defer: bool,
        out: &mut Output,
    ) {
        let model = &self.profile.model;
        let f = self
            .fault
            .as_mut()
            .expect("a fault context exists in FAULT");
        // The fault inputs: the configured ones while the current step's
        // transient lasts, then the measured ones, smoothed.
        let elapsed = t - f.inception_s;
        if elapsed > FAULT_TRANSIENT_S {
            let u = est.inputs();
            let a = 0.05;
            f.inputs.v_g += a * (u.v_g - f.inputs.v_g);
            f.inputs.i_d += a * (u.i_d - f.inputs.i_d);
            f.inputs.i_q += a * (u.i_q - f.inputs.i_q);
        }
        let Some(table) = self.table.as_ref() else {
            out.margin = Some(not_known_margin(
                &self.profile,
                m,
                Phase::Fault,
                elapsed,
                est,
            ));
            self.last_margin_s = t;
            return;
        };
        self.windows_seq += refresh_windows(
            f,
            self.windows_seq,
            Refresh {
                table,
                model,
                defer,
                m,
                t,
                elapsed,
                state: est.state(),
                state_known: est.xi_known,
            },
            out,
        );
        let ramps = ramp_margins(
            &model.pll,
            &f.inputs,
            table,
            est,
            &f.windows,
            elapsed,
            f.horizon_s,
            trusted,
        );
        // The verdict at clearing is the one of the last sample that still
        // saw the dip: the debounce samples after the voltage returned
        // already carry the real clearing jump.
        if est.v_g_v < model.phase.fault_exit_v {
            f.at_clearing = Some(ramps.clone());
        }
        out.margin = Some(margin_msg(
            m,
            Phase::Fault,
            status(trusted),
            elapsed,
            est,
            ramps,
        ));
        self.last_margin_s = t;
    }

    /// RECOVERY, LOST_SYNC: the verdict at clearing (stable only while
    /// recovering), and a late prediction of the fault, for the record.
    fn assess_after_clearing(
        &mut self,
        m: &ConverterMeasurement,
        t: f64,
        est: &Estimate,
        trusted: bool,
        out: &mut Output,
    ) {
        let phase = self.phase.phase();
        if let (Some(f), Some(table)) = (self.fault.as_mut(), self.table.as_ref()) {
            apply_windows(f, table, &m.converter_id, t, out);
        }
        let elapsed = self.fault.as_ref().map_or(0.0, |f| t - f.inception_s);
        self.last_margin_s = t;
        if self.table.is_none() {
            out.margin = Some(not_known_margin(&self.profile, m, phase, elapsed, est));
            return;
        }
        let ramps = self
            .fault
            .as_ref()
            .and_then(|f| f.at_clearing.clone())
            .unwrap_or_default()
            .into_iter()
            .map(|r| RampMargin {
                stable_if_cleared_now: r.stable_if_cleared_now && phase == Phase::Recovery,
                ..r
            })
            .collect();
        out.margin = Some(margin_msg(m, phase, status(trusted), elapsed, est, ramps));
    }

    /// NORMAL: a staged table goes in, the operating point is followed, and
    /// at the normal rate the margin of a configured fault cleared now.
    fn assess_normal(
        &mut self,
        m: &ConverterMeasurement,
        t: f64,
        dt: f64,
        est: &Estimate,
        trusted: bool,
        out: &mut Output,
    ) {
        if let Some((key, table)) = self.staged.take() {
            self.install(key, table);
            out.table_changed = true;
        }
        if let (Some(f), Some(table)) = (self.fault.as_mut(), self.table.as_ref()) {
            apply_windows(f, table, &m.converter_id, t, out);
            if f.pending.is_none() {
                self.fault = None;
            }
        }
        self.follow_operating_point(&m.converter_id, t, dt, est, out);
        let cfg = &self.profile.model.cfg;
        if t - self.last_margin_s < 1.0 / cfg.normal_margin_rate_hz {
            return;
        }
        self.last_margin_s = t;
        out.margin = Some(match self.table.as_ref() {
            None => not_known_margin(&self.profile, m, Phase::Normal, 0.0, est),
            Some(table) => {
                // As if a fault with the configured currents began and was cleared now.
                let fault = Inputs::from(self.profile.model.scenario.fault);
                let pll = &self.profile.model.pll;
                let ramps = ramp_margins(pll, &fault, table, est, &[], 0.0, 0.0, trusted);
                margin_msg(m, Phase::Normal, status(trusted), 0.0, est, ramps)
            }
        });
    }

    /// Track the operating point (a 0.5 s average, from 2 s after the last
    /// settling on) against the pre-fault point of the table in use (i_d
    /// with i_d, i_q with i_q), and say so once when it drifted.
    fn follow_operating_point(
        &mut self,
        id: &str,
        t: f64,
        dt: f64,
        est: &Estimate,
        out: &mut Output,
    ) {
        let since = *self.normal_since_s.get_or_insert(t);
        if t - since <= 2.0 {
            return;
        }
        let a = dt.clamp(0.0, 0.1) / 0.5;
        let pf = self.pre_fault.get_or_insert((est.i_d_a, est.i_q_a));
        pf.0 += a * (est.i_d_a - pf.0);
        pf.1 += a * (est.i_q_a - pf.1);
        let model = &self.profile.model;
        let reference = self
            .table
            .as_ref()
            .map_or(model.scenario.pre_fault, |t| t.scenario.pre_fault);
        let ib = model.params.base.current_peak_a;
        let drift = ((pf.0 - reference.i_d_a) / ib).hypot((pf.1 - reference.i_q_a) / ib);
        if drift > model.cfg.retable_drift_pu && !self.drift_reported && t - since > 4.0 {
            self.drift_reported = true;
            out.events.push(Event::TableRequested {
                converter_id: id.to_string(),
                pre_fault: OperatingPoint {
                    v_g_v: reference.v_g_v,
                    i_d_a: pf.0,
                    i_q_a: pf.1,
                },
            });
        }
    }

    /// The result of a deferred prediction, if it is the one pending.
    pub(super) fn windows_ready(&mut self, r: WindowsResult) {
        let pending = self
            .fault
            .as_mut()
            .and_then(|f| f.pending.as_mut())
            .filter(|p| p.seq == r.seq && p.result.is_none());
        if let Some(p) = pending {
            p.result = Some(r.windows);
        }
    }

    /// The deferred prediction that a measurement at `t` would apply and
    /// that is not back.
    pub(super) fn waiting_for(&self, t: f64) -> Option<u64> {
        let p = self.fault.as_ref()?.pending.as_ref()?;
        (p.result.is_none() && t >= p.apply_at_s).then_some(p.seq)
    }

    /// Staleness and eviction: the output due at `now_s`, or eviction.
    pub(super) fn liveness(&mut self, id: &str, now_s: f64, stats: &mut Stats) -> Liveliness {
        let cfg = &self.profile.model.cfg;
        // NaN (interval not known yet) gives the floor.
        let stale_after =
            (cfg.stale_after_intervals * self.liveness.interval_s()).max(cfg.stale_min_s);
        let period = 1.0 / cfg.normal_margin_rate_hz;
        match self
            .liveness
            .check(now_s, stale_after, period, cfg.evict_after_s)
        {
            Change::Nothing => Liveliness::Quiet,
            Change::BecameStale { cause, silent_s } => {
                stats.stale += 1;
                Liveliness::Out(Output {
                    margin: Some(self.stale_margin(id, now_s)),
                    events: vec![Event::Stale {
                        converter_id: id.to_string(),
                        cause,
                        silent_s,
                    }],
                    ..Output::default()
                })
            }
            Change::StillStale => Liveliness::Out(Output {
                margin: Some(self.stale_margin(id, now_s)),
                ..Output::default()
            }),
            Change::Resumed { stale_s } => Liveliness::Out(Output {
                events: vec![Event::Resumed {
                    converter_id: id.to_string(),
                    stale_s,
                }],
                ..Output::default()
            }),
            Change::Evict { idle_s } => Liveliness::Evict { idle_s },
        }
    }

    /// The margin of a converter whose data is stale: the phase as last
    /// known, nothing stable, stamped on the converter's clock as if it had
    /// gone on (its newest stamp plus the silence since, so stamps keep
    /// increasing).
    pub(super) fn stale_margin(&self, id: &str, now_s: f64) -> StabilityMargin {
        let silent_s = now_s - self.liveness.last_used_s();
        let silent_ns = if silent_s.is_finite() {
            (silent_s.clamp(0.0, 1e9) * 1e9) as i64
        } else {
            0
        };
        let stamp = Time::from_nanos(
            self.intake
                .newest_ns()
                .unwrap_or(0)
                .saturating_add(silent_ns),
        );
        let phase = self.phase.phase();
        let fault_elapsed = match (&self.fault, phase) {
            (Some(f), Phase::Fault | Phase::Recovery | Phase::LostSync) => {
                stamp.as_secs_f64() - f.inception_s
            }
            _ => 0.0,
        };
        let (delta, omega) = self.last_estimate.map_or((f64::NAN, f64::NAN), |e| {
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
            ramps: self.ramp_rates().map(not_known_ramp).collect(),
        }
    }

    /// The ramp rates of the converter (its table's, or the configured ones).
    fn ramp_rates(&self) -> impl Iterator<Item = f64> + '_ {
        let scenario = match &self.table {
            Some(t) => &t.scenario,
            None => &self.profile.model.scenario,
        };
        scenario.ramp_rates_a_per_s.iter().copied()
    }

    /// The boundary messages of the converter's table (none without one).
    pub(super) fn boundaries(&self, id: &str) -> Vec<TlroaBoundary> {
        let Some(table) = &self.table else {
            return Vec::new();
        };
        table
            .entries
            .iter()
            .map(|e| TlroaBoundary {
                converter_id: id.to_string(),
                ramp_rate: e.ramp_a_per_s,
                settle_time: e.tlroa.settle_s,
                level: e.tlroa.level,
                delta: e.tlroa.vertices().iter().map(|p| p[0]).collect(),
                omega: e.tlroa.vertices().iter().map(|p| p[1]).collect(),
            })
            .collect()
    }
}

/// What the converter's liveness check decided (made and taken apart at
/// once, every few ms: not worth a box).
#[allow(clippy::large_enum_variant)]
pub(super) enum Liveliness {
    Quiet,
    Out(Output),
    Evict { idle_s: f64 },
}

/// What [`refresh_windows`] reads.
struct Refresh<'a> {
    table: &'a Arc<TlroaTable>,
    model: &'a super::profile::ConverterModel,
    defer: bool,
    m: &'a ConverterMeasurement,
    t: f64,
    elapsed: f64,
    state: Vec2,
    /// Whether `state` is known (see [`super::estimate::Estimate::xi_known`]).
    state_known: bool,
}

/// The windows' pipeline during a fault: start a prediction when one is
/// due, apply the one whose time has come; returns how many were started.
/// Out of line: rare work, kept off the code of every measurement.
#[inline(never)]
fn refresh_windows(f: &mut FaultContext, seq: u64, r: Refresh<'_>, out: &mut Output) -> u64 {
    let cfg = &r.model.cfg;
    let due = r.t - f.last_windows_s >= cfg.windows_period_s
        || (f.windows.is_empty() && f.pending.is_none());
    let mut started = 0;
    // No prediction from a state the estimator could not determine (ξ at the
    // PLL's frequency limit with nothing to carry it from).
    if due && f.pending.is_none() && r.state_known {
        started = 1;
        f.last_windows_s = r.t;
        let job = WindowsJob {
            converter_id: r.m.converter_id.clone(),
            seq: seq + 1,
            table: Arc::clone(r.table),
            model: r.model.pll,
            inputs: f.inputs,
            elapsed_s: r.elapsed,
            state: r.state,
            horizon_s: r.elapsed + cfg.horizon_ahead_s,
        };
        let pending = PendingWindows {
            seq: job.seq,
            stamp: r.m.stamp,
            elapsed_s: r.elapsed,
            horizon_s: job.horizon_s,
            apply_at_s: r.t + cfg.windows_delay_s.max(0.0),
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
    apply_windows(f, r.table, &r.m.converter_id, r.t, out);
    started
}

/// Apply the pending prediction if its time has come and it is back (a
/// deferred one that is not back yet stays pending: it is late, and
/// applied at the first measurement after it came; counted once in
/// [`Output::windows_late`]). A prediction made with another table than
/// the one in use is dropped: windows never mix two tables.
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
    let Some(Some(fresh)) = p.result.filter(|_| Arc::ptr_eq(&p.table, table)) else {
        // No prediction (it failed), or a table swapped since.
        return;
    };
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

/// The margin of every ramp rate of `table` if cleared now; a ramp rate
/// whose TLRoA failed is not known.
#[allow(clippy::too_many_arguments)]
fn ramp_margins(
    pll: &PllModel,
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
        .ramps()
        .map(|slot| {
            let e = match slot {
                Ok(e) => e,
                Err(failed) => return not_known_ramp(failed.ramp_a_per_s),
            };
            let p = post_clearing_point(pll, fault, e, &x);
            let d = e.tlroa.signed_distance(&p);
            let (close, next) = match windows.iter().find(|w| w.ramp_a_per_s == e.ramp_a_per_s) {
                Some(w) => window_times(w, elapsed, horizon),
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

/// Time until the current window closes and until the next opens [s]
/// (NaN: none, or a window that reaches the horizon: no closing known).
fn window_times(w: &RampWindows, elapsed: f64, horizon: f64) -> (f64, f64) {
    let current = w
        .stable_intervals_s
        .iter()
        .find(|i| elapsed >= i[0] && elapsed <= i[1]);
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

/// A ramp rate nothing is known of: not stable, no distance, no times.
fn not_known_ramp(ramp_a_per_s: f64) -> RampMargin {
    RampMargin {
        ramp_rate: ramp_a_per_s,
        stable_if_cleared_now: false,
        boundary_distance: f64::NAN,
        time_to_window_close: f64::NAN,
        time_to_next_window: f64::NAN,
    }
}

/// The margin of a converter without a table: `DATA_NOT_KNOWN`.
fn not_known_margin(
    profile: &Profile,
    m: &ConverterMeasurement,
    phase: Phase,
    elapsed: f64,
    est: &Estimate,
) -> StabilityMargin {
    let ramps = profile
        .model
        .scenario
        .ramp_rates_a_per_s
        .iter()
        .map(|&r| not_known_ramp(r))
        .collect();
    margin_msg(m, phase, DataStatus::NotKnown, elapsed, est, ramps)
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

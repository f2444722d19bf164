//! The machine-readable part of a recording: what went into the monitor and
//! what came out, per push, as `AnyValues` rows under `replay/{id}/…`.
//!
//! The same [`Capture`] is built by the logger (from the live outputs) and by
//! replay (from re-running the monitor), so comparing two recordings is
//! comparing two captures ([`Capture::diff`]).

use super::paths::{self, field, ReplayKind};
use crate::monitor::{Event, Output};
use crate::wire::{ClearingWindows, ConverterMeasurement, RampMargin, StabilityMargin, Time};
use rerun::external::arrow::array::{ArrayRef, Float64Array, Int64Array, StringArray};
use rerun::AnyValues;
use std::sync::Arc;

/// Default float tolerance of [`Capture::diff`]: fields agree when
/// `|a − b| ≤ tol · max(1, |a|, |b|)` (or both NaN). Replay with the same
/// build is the same code on the same f64 inputs, so this only absorbs a
/// different CPU's libm; anything larger is a change in behaviour (a
/// recording made by an older engine differs by its TLRoA polygon, about
/// the boundary tolerance in distance: compare with a larger `tol` then).
pub const FLOAT_TOL: f64 = 1e-9;

/// One event as a line of the event log (stable text: replay compares it).
#[derive(Debug, Clone, PartialEq)]
pub struct EventLine {
    pub converter_id: String,
    pub text: String,
}

/// Everything a recording holds for replay, in push order (`seq`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Capture {
    pub measurements: Vec<(u64, ConverterMeasurement)>,
    pub margins: Vec<(u64, StabilityMargin)>,
    pub windows: Vec<(u64, ClearingWindows)>,
    pub events: Vec<(u64, EventLine)>,
}

impl Capture {
    /// Add what the `seq`-th push took and produced.
    pub fn push(&mut self, seq: u64, m: &ConverterMeasurement, out: &Output) {
        self.measurements.push((seq, m.clone()));
        if let Some(margin) = &out.margin {
            self.margins.push((seq, margin.clone()));
        }
        for w in &out.windows {
            self.windows.push((seq, w.clone()));
        }
        for e in &out.events {
            self.events.push((seq, event_line(e)));
        }
    }

    /// Sort every list by `seq` (chunks of a file come in any order).
    pub fn sort(&mut self) {
        self.measurements.sort_by_key(|x| x.0);
        self.margins.sort_by_key(|x| x.0);
        self.windows.sort_by_key(|x| x.0);
        self.events.sort_by_key(|x| x.0);
    }

    /// Differences between `self` (recorded) and `other` (recomputed), at
    /// most `max` lines; empty when they agree within `tol` (relative, see
    /// [`FLOAT_TOL`]).
    pub fn diff(&self, other: &Capture, max: usize, tol: f64) -> Vec<String> {
        let mut d = Vec::new();
        diff_list(&mut d, "margin", &self.margins, &other.margins, |a, b| {
            diff_margin(a, b, tol)
        });
        diff_list(&mut d, "windows", &self.windows, &other.windows, |a, b| {
            diff_windows(a, b, tol)
        });
        diff_list(&mut d, "event", &self.events, &other.events, |a, b| {
            (a != b).then(|| format!("{:?} vs {:?}", a.text, b.text))
        });
        d.truncate(max);
        d
    }
}

fn diff_list<T>(
    out: &mut Vec<String>,
    what: &str,
    a: &[(u64, T)],
    b: &[(u64, T)],
    f: impl Fn(&T, &T) -> Option<String>,
) {
    if a.len() != b.len() {
        out.push(format!(
            "{what}: {} recorded, {} recomputed",
            a.len(),
            b.len()
        ));
    }
    for ((sa, xa), (sb, xb)) in a.iter().zip(b) {
        if sa != sb {
            out.push(format!(
                "{what}: recorded at sample {sa}, recomputed at {sb}"
            ));
            // Everything after a shift differs; one line says it.
            return;
        }
        if let Some(msg) = f(xa, xb) {
            out.push(format!("{what} at sample {sa}: {msg}"));
        }
    }
}

/// Within `tol` (relative, absolute below 1); NaN equals NaN (NaN means
/// "none" in these messages).
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a.is_nan() && b.is_nan()) || a == b || (a - b).abs() <= tol * 1f64.max(a.abs()).max(b.abs())
}

fn diff_margin(a: &StabilityMargin, b: &StabilityMargin, tol: f64) -> Option<String> {
    let mut p = Vec::new();
    if a.stamp != b.stamp || a.converter_id != b.converter_id {
        p.push(format!(
            "stamp/id {:?}/{} vs {:?}/{}",
            a.stamp, a.converter_id, b.stamp, b.converter_id
        ));
    }
    if a.phase != b.phase {
        p.push(format!("phase {} vs {}", a.phase, b.phase));
    }
    if a.data_status != b.data_status {
        p.push(format!(
            "data status {} vs {}",
            a.data_status, b.data_status
        ));
    }
    for (name, x, y) in [
        ("fault_elapsed", a.fault_elapsed, b.fault_elapsed),
        ("delta", a.delta, b.delta),
        ("omega", a.omega, b.omega),
        (
            "recommended_ramp_rate",
            a.recommended_ramp_rate,
            b.recommended_ramp_rate,
        ),
    ] {
        if !close(x, y, tol) {
            p.push(format!("{name} {x} vs {y}"));
        }
    }
    if a.ramps.len() != b.ramps.len() {
        p.push(format!("{} vs {} ramps", a.ramps.len(), b.ramps.len()));
    }
    for (ra, rb) in a.ramps.iter().zip(&b.ramps) {
        let label = paths::ramp_label(ra.ramp_rate);
        if ra.stable_if_cleared_now != rb.stable_if_cleared_now {
            p.push(format!(
                "{label} stable {} vs {}",
                ra.stable_if_cleared_now, rb.stable_if_cleared_now
            ));
        }
        for (name, x, y) in [
            ("ramp_rate", ra.ramp_rate, rb.ramp_rate),
            (
                "boundary_distance",
                ra.boundary_distance,
                rb.boundary_distance,
            ),
            (
                "time_to_window_close",
                ra.time_to_window_close,
                rb.time_to_window_close,
            ),
            (
                "time_to_next_window",
                ra.time_to_next_window,
                rb.time_to_next_window,
            ),
        ] {
            if !close(x, y, tol) {
                p.push(format!("{label} {name} {x} vs {y}"));
            }
        }
    }
    (!p.is_empty()).then(|| p.join(", "))
}

fn diff_windows(a: &ClearingWindows, b: &ClearingWindows, tol: f64) -> Option<String> {
    let fmt = |w: &ClearingWindows| {
        w.window_start
            .iter()
            .zip(&w.window_end)
            .map(|(s, e)| format!("[{s:.6}, {e:.6}]"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let same = a.stamp == b.stamp
        && a.converter_id == b.converter_id
        && a.fault_inception == b.fault_inception
        && close(a.horizon, b.horizon, tol)
        && close(a.ramp_rate, b.ramp_rate, tol)
        && a.window_start.len() == b.window_start.len()
        && a.window_end.len() == b.window_end.len()
        && a.window_start
            .iter()
            .zip(&b.window_start)
            .all(|(x, y)| close(*x, *y, tol))
        && a.window_end
            .iter()
            .zip(&b.window_end)
            .all(|(x, y)| close(*x, *y, tol));
    (!same).then(|| {
        format!(
            "{} windows {} vs {}",
            paths::ramp_label(a.ramp_rate),
            fmt(a),
            fmt(b)
        )
    })
}

/// The event log's line for an event. Numbers are printed in full
/// (shortest round-trip form) so replay can compare the text exactly.
pub fn event_line(e: &Event) -> EventLine {
    let (id, text) = match e {
        Event::FaultDetected {
            converter_id,
            inception_s,
        } => (
            converter_id,
            format!("fault detected: inception {inception_s} s"),
        ),
        Event::FaultCleared {
            converter_id,
            clearing_s,
            fault_duration_s,
            predicted_stable_ramps_a_per_s,
        } => {
            let ramps: Vec<String> = predicted_stable_ramps_a_per_s
                .iter()
                .map(|r| paths::ramp_label(*r))
                .collect();
            (
                converter_id,
                format!(
                    "fault cleared: at {clearing_s} s after {fault_duration_s} s; predicted stable ramps: [{}]",
                    ramps.join(", ")
                ),
            )
        }
        Event::Settled { converter_id, t_s } => (converter_id, format!("settled: at {t_s} s")),
        Event::LostSync { converter_id, t_s } => {
            (converter_id, format!("lost synchronism: at {t_s} s"))
        }
        Event::Resynchronised {
            converter_id,
            t_s,
            pole_slips,
        } => (
            converter_id,
            format!("re-synchronised: at {t_s} s after {pole_slips} pole slips"),
        ),
        Event::ClockStepped {
            converter_id,
            step_s,
        } => (converter_id, format!("clock stepped: by {step_s} s")),
        Event::Stale {
            converter_id,
            cause,
            silent_s,
        } => (
            converter_id,
            format!("stale: {} for {silent_s} s", cause.words()),
        ),
        Event::Resumed {
            converter_id,
            stale_s,
        } => (converter_id, format!("resumed: after {stale_s} s stale")),
        Event::Evicted {
            converter_id,
            idle_s,
        } => (converter_id, format!("evicted: after {idle_s} s idle")),
        Event::Rejected {
            converter_id,
            reason,
        } => (converter_id, format!("rejected input: {reason:?}")),
        Event::TableRequested {
            converter_id,
            pre_fault,
        } => (
            converter_id,
            format!(
                "table requested: pre-fault i_d {} A, i_q {} A",
                pre_fault.i_d_a, pre_fault.i_q_a
            ),
        ),
    };
    EventLine {
        converter_id: id.clone(),
        text,
    }
}

/// Nanoseconds of a stamp (exact: `Time` has nanosecond resolution).
pub fn stamp_ns(t: Time) -> i64 {
    t.sec as i64 * 1_000_000_000 + t.nanosec as i64
}

/// Inverse of [`stamp_ns`] (saturating outside `Time`'s range).
pub fn time_from_ns(ns: i64) -> Time {
    let sec = ns.div_euclid(1_000_000_000);
    Time {
        sec: sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
        nanosec: ns.rem_euclid(1_000_000_000) as u32,
    }
}

fn f64s(v: impl IntoIterator<Item = f64>) -> ArrayRef {
    Arc::new(Float64Array::from_iter_values(v))
}

fn i64s(v: impl IntoIterator<Item = i64>) -> ArrayRef {
    Arc::new(Int64Array::from_iter_values(v))
}

/// The `replay/{id}/measurement` row.
pub fn measurement_values(seq: u64, m: &ConverterMeasurement) -> AnyValues {
    AnyValues::default()
        .with_component_from_data(field::SEQ, i64s([seq as i64]))
        .with_component_from_data(field::STAMP_NS, i64s([stamp_ns(m.stamp)]))
        .with_component_from_data(field::V_D, f64s([m.v_d]))
        .with_component_from_data(field::V_Q, f64s([m.v_q]))
        .with_component_from_data(field::I_D, f64s([m.i_d]))
        .with_component_from_data(field::I_Q, f64s([m.i_q]))
        .with_component_from_data(field::PLL_ANGLE, f64s([m.pll_angle]))
        .with_component_from_data(field::PLL_FREQUENCY, f64s([m.pll_frequency]))
}

/// The `replay/{id}/margin` row: one instance per ramp in the list fields.
pub fn margin_values(seq: u64, m: &StabilityMargin) -> AnyValues {
    let r = &m.ramps;
    let col = |f: fn(&RampMargin) -> f64| f64s(r.iter().map(f));
    AnyValues::default()
        .with_component_from_data(field::SEQ, i64s([seq as i64]))
        .with_component_from_data(field::STAMP_NS, i64s([stamp_ns(m.stamp)]))
        .with_component_from_data(field::PHASE, i64s([m.phase as i64]))
        .with_component_from_data(field::DATA_STATUS, i64s([m.data_status as i64]))
        .with_component_from_data(field::FAULT_ELAPSED, f64s([m.fault_elapsed]))
        .with_component_from_data(field::DELTA, f64s([m.delta]))
        .with_component_from_data(field::OMEGA, f64s([m.omega]))
        .with_component_from_data(field::RECOMMENDED, f64s([m.recommended_ramp_rate]))
        .with_component_from_data(field::RAMP_RATE, col(|x| x.ramp_rate))
        .with_component_from_data(
            field::STABLE,
            i64s(r.iter().map(|x| x.stable_if_cleared_now as i64)),
        )
        .with_component_from_data(field::DISTANCE, col(|x| x.boundary_distance))
        .with_component_from_data(field::TIME_TO_CLOSE, col(|x| x.time_to_window_close))
        .with_component_from_data(field::TIME_TO_NEXT, col(|x| x.time_to_next_window))
}

/// The `replay/{id}/windows` row of one ramp rate.
pub fn windows_values(seq: u64, w: &ClearingWindows) -> AnyValues {
    AnyValues::default()
        .with_component_from_data(field::SEQ, i64s([seq as i64]))
        .with_component_from_data(field::STAMP_NS, i64s([stamp_ns(w.stamp)]))
        .with_component_from_data(field::INCEPTION_NS, i64s([stamp_ns(w.fault_inception)]))
        .with_component_from_data(field::HORIZON, f64s([w.horizon]))
        .with_component_from_data(field::RAMP_RATE, f64s([w.ramp_rate]))
        .with_component_from_data(field::WINDOW_START, f64s(w.window_start.iter().copied()))
        .with_component_from_data(field::WINDOW_END, f64s(w.window_end.iter().copied()))
}

/// The `replay/{id}/events` row: every event of one push.
pub fn events_values(seq: u64, lines: &[&EventLine]) -> AnyValues {
    let text: ArrayRef = Arc::new(StringArray::from_iter_values(
        lines.iter().map(|l| l.text.as_str()),
    ));
    AnyValues::default()
        .with_component_from_data(field::SEQ, i64s([seq as i64]))
        .with_component_from_data(field::TEXT, text)
}

/// Run `monitor` on the recorded measurements, in the recorded order, and
/// capture what it produces (the same `seq` numbers as the recording).
///
/// Window predictions are applied at the measurement where the recording
/// shows them applied: a live node applies a prediction that came back late
/// at the first measurement after it. Each is computed at once and handed
/// back just before that measurement; one the recording does not show is
/// handed back at once (applied when due, as in line).
pub fn recompute(recorded: &Capture, monitor: &mut crate::monitor::Monitor) -> Capture {
    monitor.defer_windows();
    // (converter, stamp the prediction starts from) → where it was applied.
    let mut applied: std::collections::HashMap<(&str, i64), u64> = Default::default();
    for (seq, w) in &recorded.windows {
        let at = applied
            .entry((w.converter_id.as_str(), stamp_ns(w.stamp)))
            .or_insert(*seq);
        *at = (*at).min(*seq);
    }
    let mut held: Vec<(u64, crate::monitor::WindowsResult)> = Vec::new();
    let mut cap = Capture::default();
    for (seq, m) in &recorded.measurements {
        let (due, later): (Vec<_>, Vec<_>) = held.drain(..).partition(|(at, _)| at <= seq);
        held = later;
        for (_, r) in due {
            monitor.windows_ready(r);
        }
        let mut out = monitor.push(m);
        if let Some(job) = out.windows_job.take() {
            let result = job.run();
            match applied.get(&(m.converter_id.as_str(), stamp_ns(m.stamp))) {
                Some(&at) if at > *seq => held.push((at, result)),
                _ => monitor.windows_ready(result),
            }
        }
        cap.push(*seq, m, &out);
    }
    cap
}

/// Which entity a kind's row goes to.
pub fn replay_path(id: &str, kind: ReplayKind) -> rerun::EntityPath {
    paths::replay(id, kind)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_round_trip() {
        for t in [
            Time { sec: 0, nanosec: 1 },
            Time {
                sec: -3,
                nanosec: 999_999_999,
            },
            Time {
                sec: i32::MAX,
                nanosec: 5,
            },
        ] {
            assert_eq!(time_from_ns(stamp_ns(t)), t);
        }
    }

    #[test]
    fn close_treats_nan_as_none() {
        assert!(close(f64::NAN, f64::NAN, FLOAT_TOL));
        assert!(!close(f64::NAN, 0.0, FLOAT_TOL));
        assert!(close(1e6, 1e6 + 1e-4, FLOAT_TOL));
        assert!(!close(1.0, 1.0 + 1e-6, FLOAT_TOL));
        assert!(close(1.0, 1.0 + 1e-6, 1e-3));
    }
}

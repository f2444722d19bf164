//! The demo's one updating status line (indicatif, on stderr when it is a
//! terminal): per converter, the phase and, per ramp rate, the verdict if
//! cleared now (green / red / grey as in the viewer), the boundary distance
//! and when the current stable window closes or the next one opens. Event
//! lines print above it. Hidden when stderr is not a terminal; the event
//! lines then go to stdout as plain lines.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::time::{Duration, Instant};
use tlroa::monitor::{Observer, Output};
use tlroa::style::Verdict;
use tlroa::wire::{ConverterMeasurement, Phase, RampMargin, StabilityMargin};

/// Redraw at most this often (a margin arrives every 100 µs in a fault).
const REDRAW: Duration = Duration::from_millis(50);

/// The line, shared by the observer thread (margins) and the node's status
/// callback (event lines).
#[derive(Clone)]
pub struct StatusLine {
    bar: ProgressBar,
}

impl StatusLine {
    pub fn new() -> Self {
        let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
        bar.set_style(ProgressStyle::with_template("{msg}").expect("static template"));
        StatusLine { bar }
    }

    /// A line above the status line (on stdout).
    pub fn println(&self, line: &str) {
        if self.bar.is_hidden() {
            println!("{line}");
        } else {
            self.bar.suspend(|| println!("{line}"));
        }
    }

    /// The observer that keeps the line up to date.
    pub fn observer(&self) -> Box<dyn Observer> {
        Box::new(StatusObserver {
            bar: self.bar.clone(),
            last: None,
            phase: None,
        })
    }

    /// Remove the line (before the final report).
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

struct StatusObserver {
    bar: ProgressBar,
    last: Option<Instant>,
    phase: Option<u8>,
}

impl Observer for StatusObserver {
    fn measurement(&mut self, _m: &ConverterMeasurement, out: &Output) {
        let Some(margin) = &out.margin else { return };
        let now = Instant::now();
        let due = self.last.is_none_or(|t| now.duration_since(t) >= REDRAW)
            || self.phase != Some(margin.phase);
        if !due || self.bar.is_hidden() {
            return;
        }
        self.last = Some(now);
        self.phase = Some(margin.phase);
        self.bar.set_message(status_text(margin, true));
    }
}

/// `wt-demo FAULT 0.123 s │ 28.4 kA/s stable +0.412 rad, window closes in
/// 0.260 s │ 42.6 kA/s unstable −0.120 rad, next window in 0.050 s`;
/// `colour` paints each verdict in its viewer colour.
pub fn status_text(margin: &StabilityMargin, colour: bool) -> String {
    let phase = margin.phase();
    let head = match phase {
        Some(Phase::Normal) => "NORMAL".to_string(),
        Some(Phase::Fault) => format!("FAULT {:.3} s", margin.fault_elapsed),
        Some(Phase::Recovery) => "RECOVERY".to_string(),
        Some(Phase::LostSync) => "LOST SYNC".to_string(),
        None => format!("phase {} (not known)", margin.phase),
    };
    let mut parts = vec![format!("{} {head}", margin.converter_id)];
    for r in &margin.ramps {
        parts.push(ramp_text(margin, r, phase == Some(Phase::Fault), colour));
    }
    parts.join(" │ ")
}

fn ramp_text(margin: &StabilityMargin, r: &RampMargin, in_fault: bool, colour: bool) -> String {
    let v = Verdict::of(margin, r);
    let word = if colour {
        let s = console::style(v.word());
        match v {
            Verdict::Stable => s.green().bold(),
            Verdict::Unstable => s.red().bold(),
            Verdict::Unknown => s.dim(),
        }
        .to_string()
    } else {
        v.word().to_string()
    };
    let label = format!("{:.1} kA/s", r.ramp_rate / 1e3);
    // The windows are those of the fault in progress.
    let when = match v {
        Verdict::Unknown => return format!("{label} {word} (data not trusted)"),
        _ if !in_fault => String::new(),
        Verdict::Stable if r.time_to_window_close.is_finite() => {
            format!(", window closes in {:.3} s", r.time_to_window_close)
        }
        // Open to the horizon, or not predicted yet (the first samples).
        Verdict::Stable => String::new(),
        Verdict::Unstable if r.time_to_next_window.is_finite() => {
            format!(", next window in {:.3} s", r.time_to_next_window)
        }
        Verdict::Unstable => ", no window predicted ahead".to_string(),
    };
    format!("{label} {word} {:+.3} rad{when}", r.boundary_distance)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(rate: f64, stable: bool, d: f64, close: f64, next: f64) -> RampMargin {
        RampMargin {
            ramp_rate: rate,
            stable_if_cleared_now: stable,
            boundary_distance: d,
            time_to_window_close: close,
            time_to_next_window: next,
        }
    }

    #[test]
    fn the_line_reads_per_ramp() {
        let m = StabilityMargin {
            converter_id: "wt-demo".into(),
            phase: Phase::Fault as u8,
            fault_elapsed: 0.1234,
            ramps: vec![
                ramp(28_400.0, true, 0.4123, 0.26, f64::NAN),
                ramp(42_600.0, false, -0.12, f64::NAN, 0.05),
                ramp(49_700.0, false, -0.5, f64::NAN, f64::NAN),
            ],
            ..StabilityMargin::default()
        };
        assert_eq!(
            status_text(&m, false),
            "wt-demo FAULT 0.123 s │ 28.4 kA/s stable +0.412 rad, window closes in 0.260 s \
             │ 42.6 kA/s unstable -0.120 rad, next window in 0.050 s \
             │ 49.7 kA/s unstable -0.500 rad, no window predicted ahead"
        );
        let untrusted = StabilityMargin {
            converter_id: "wt-1".into(),
            phase: Phase::Normal as u8,
            ramps: vec![ramp(28_400.0, false, f64::NAN, f64::NAN, f64::NAN)],
            ..StabilityMargin::default()
        };
        assert_eq!(
            status_text(&untrusted, false),
            "wt-1 NORMAL │ 28.4 kA/s unknown (data not trusted)"
        );
    }
}

//! Rejected measurements for the eye: counted per kind and summarised in one
//! event-log line per converter per second, instead of a WARN line per
//! sample (a feed that sends every sample twice would otherwise bury the
//! fault's events under thousands of lines a second). The machine-readable
//! copy (`replay/{id}/events`) keeps every event.

use crate::monitor::BadInput;
use std::time::{Duration, Instant};

/// How long one summary covers, in measurement time and in wall-clock time
/// (whichever passes first: stamps of rejected samples may stand still).
pub const SUMMARY_PERIOD_S: f64 = 1.0;

/// Rejections of one converter since its last summary.
#[derive(Debug, Clone)]
pub struct RejectionTally {
    /// Measurement time [s] and wall-clock instant of the first rejection
    /// counted.
    opened_s: f64,
    opened: Instant,
    /// Latest measurement time seen [s].
    latest_s: f64,
    /// Count per kind, in the order kinds first appeared.
    counts: Vec<(BadInput, u64)>,
}

impl RejectionTally {
    pub fn new(stamp_s: f64, now: Instant) -> Self {
        RejectionTally {
            opened_s: stamp_s,
            opened: now,
            latest_s: stamp_s,
            counts: Vec::new(),
        }
    }

    pub fn add(&mut self, reason: BadInput) {
        match self.counts.iter_mut().find(|(k, _)| *k == reason) {
            Some((_, n)) => *n += 1,
            None => self.counts.push((reason, 1)),
        }
    }

    /// A sample of this converter at measurement time `stamp_s` was logged.
    pub fn saw(&mut self, stamp_s: f64) {
        self.latest_s = self.latest_s.max(stamp_s);
    }

    /// The period is over: summarise now.
    pub fn due(&self, now: Instant) -> bool {
        self.latest_s - self.opened_s >= SUMMARY_PERIOD_S
            || now.duration_since(self.opened) >= Duration::from_secs_f64(SUMMARY_PERIOD_S)
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().map(|(_, n)| n).sum()
    }

    /// `rejected 1200 inputs in 1.0 s: 1150 time backwards, 50 duplicate`
    /// (the span is measurement time, at least the one sample).
    pub fn summary(&self) -> String {
        let kinds: Vec<String> = self
            .counts
            .iter()
            .map(|(k, n)| format!("{n} {}", kind_words(*k)))
            .collect();
        let total = self.total();
        format!(
            "rejected {total} input{} in {:.1} s: {}",
            if total == 1 { "" } else { "s" },
            (self.latest_s - self.opened_s).max(0.0),
            kinds.join(", ")
        )
    }
}

/// `TimeBackwards` → `time backwards`: the kind's name in plain words (a
/// kind added to [`BadInput`] gets its words without a change here).
pub fn kind_words(kind: BadInput) -> String {
    let name = format!("{kind:?}");
    let mut out = String::with_capacity(name.len() + 4);
    for (i, c) in name.chars().enumerate() {
        if c.is_uppercase() {
            if i > 0 {
                out.push(' ');
            }
            out.extend(c.to_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_per_kind_in_one_line() {
        let t0 = Instant::now();
        let mut t = RejectionTally::new(2.0, t0);
        for _ in 0..1150 {
            t.add(BadInput::TimeBackwards);
        }
        for _ in 0..50 {
            t.add(BadInput::NotFinite);
        }
        t.add(BadInput::TimeBackwards);
        t.saw(2.5);
        assert!(!t.due(t0));
        assert_eq!(t.total(), 1201);
        assert_eq!(
            t.summary(),
            "rejected 1201 inputs in 0.5 s: 1151 time backwards, 50 not finite"
        );
        t.saw(3.0);
        assert!(t.due(t0));
        // Stamps that stand still: the wall clock ends the period.
        let mut s = RejectionTally::new(5.0, t0);
        s.add(BadInput::NotFinite);
        assert!(!s.due(t0 + Duration::from_millis(999)));
        assert!(s.due(t0 + Duration::from_millis(1000)));
        assert_eq!(s.summary(), "rejected 1 input in 0.0 s: 1 not finite");
    }

    #[test]
    fn kinds_in_plain_words() {
        assert_eq!(kind_words(BadInput::AbsurdMagnitude), "absurd magnitude");
        assert_eq!(kind_words(BadInput::Gap), "gap");
        assert_eq!(
            kind_words(BadInput::TooManyConverters),
            "too many converters"
        );
    }
}

//! One converter's stream as it arrives, before the estimator sees it.
//!
//! A converter's samples can come over two transports at once (Zenoh and
//! ROS 2 DDS), each in order but not in step with the other, and either can
//! lose some. [`Intake::classify`] decides, from the stamps alone, what a
//! sample is:
//! - **new**: newer than every sample used so far; the gap to the previous
//!   one says how many never came (`missing`, from the measured interval);
//! - a **duplicate**: a copy of a sample already used (the same stamp, from
//!   the other transport, earlier or later): counted, costs no trust;
//! - **late**: older than the newest one used and not a copy (lost on the
//!   faster transport, delivered by the slower one after its successor):
//!   too late to use, costs no trust;
//! - a **clock step**: a streak of samples below the newest one, consistent
//!   among themselves, from sources whose own sequence went back (the
//!   converter rebooted, or NTP stepped its clock back): after
//!   `resync_samples` of them the converter's timeline restarts there,
//!   instead of rejecting it until its clock passes the old maximum. A
//!   transport that only lags behind the other never goes back in its own
//!   sequence, so however far behind it is, its samples are late, never a
//!   clock step (a lagging DDS reader taken for a clock step re-synchronised
//!   a converter 85 times in one fault under a CPU hog).
//!
//! A sample that fails the input check is not used, but it came
//! ([`Intake::rejected`]): the gap it leaves is not counted as missing.
//!
//! Per source (transport) it also counts what arrived and the gaps in that
//! source's own sequence, so that a transport that loses samples is seen
//! even while the other one covers for it.
//!
//! Copies are recognised however far one transport lags the other. Within
//! the dedup window the stamps used are compared exactly. Beyond it, each
//! source's own sequence says it: a source that delivers in order delivered
//! every stamp of its span but those in the gaps it had (kept, bounded, per
//! source), and a stamp some source delivered in order was new when it came.
//! So an older sample that another source's span covers outside its gaps is
//! a copy; one inside the gaps of all of them is late (a DDS reader 1 s
//! behind Zenoh at 2 kHz, ten converters, was counted as thousands of late
//! samples while it only delivered copies).

use std::collections::VecDeque;

/// Sources (transports) told apart in the counts; more share the last one.
pub const MAX_SOURCES: usize = 4;

/// Settings of the intake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntakeConfig {
    /// Copies are recognised this far behind the newest sample [s] …
    pub dedup_window_s: f64,
    /// … and among at most this many of the latest samples.
    pub dedup_window_samples: usize,
    /// Consistent samples below the newest one that prove a clock step.
    pub resync_samples: u32,
    /// Largest spacing of two samples of one streak [s].
    pub max_gap_s: f64,
}

/// What a sample is (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arrival {
    /// Newer than every sample so far; `dt_s` since the previous one
    /// (`None` for the first), `missing` samples between them never came.
    New {
        dt_s: Option<f64>,
        missing: u64,
    },
    Duplicate,
    Late,
    /// The clock stepped by `step_s` (negative: back); this sample starts
    /// the new timeline.
    ClockStep {
        step_s: f64,
    },
}

/// Counts of one source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SourceCounts {
    pub received: u64,
    /// Gaps in this source's own sequence, in samples (from the stamps and
    /// the converter's interval).
    pub missing: u64,
}

#[derive(Debug, Clone, Default)]
struct SourceSeq {
    /// The first stamp of its current (in-order) sequence.
    first_ns: Option<i64>,
    last_ns: Option<i64>,
    /// Its own sequence went back since it last delivered a new sample.
    stepped_back: bool,
    /// The newest stamp it delivered after `last_ns` that failed the input
    /// check ([`Intake::rejected`]).
    rejected_ns: Option<i64>,
    /// The gaps of its current sequence (stamps before and after each),
    /// ascending, at most [`MAX_GAPS`]; complete from `gaps_from_ns` on.
    gaps: VecDeque<(i64, i64)>,
    gaps_from_ns: i64,
    counts: SourceCounts,
}

impl SourceSeq {
    /// It delivered `stamp_ns` (as far as its gaps tell).
    fn covers(&self, stamp_ns: i64) -> bool {
        let (Some(first), Some(last)) = (self.first_ns, self.last_ns) else {
            return false;
        };
        if stamp_ns < first.max(self.gaps_from_ns) || stamp_ns > last {
            return false;
        }
        // The last gap that opens before the stamp.
        let k = self.gaps.partition_point(|&(a, _)| a < stamp_ns);
        !(k > 0 && stamp_ns < self.gaps[k - 1].1)
    }

    fn start_at(&mut self, stamp_ns: i64) {
        self.first_ns = Some(stamp_ns);
        self.last_ns = Some(stamp_ns);
        self.gaps.clear();
        self.gaps_from_ns = stamp_ns;
    }
}

/// Gaps remembered per source (older ones forgotten: copies from before
/// them are then counted late).
const MAX_GAPS: usize = 256;

/// Samples below the newest one, consistent among themselves.
#[derive(Debug, Clone, Copy)]
struct Streak {
    first_ns: i64,
    last_ns: i64,
    count: u32,
}

/// Intervals this much longer than the estimate are gaps, not the interval.
const GAP_FACTOR: f64 = 1.5;
/// Consecutive longer intervals that mean the rate went down.
const SLOWER_AFTER: u32 = 8;

/// The intake of one converter.
#[derive(Debug, Clone)]
pub struct Intake {
    cfg: IntakeConfig,
    /// Stamps [ns] of the samples used recently, ascending.
    seen: VecDeque<i64>,
    /// Measured sample interval [s]; NaN until two samples.
    interval_s: f64,
    /// Longer intervals in a row (the rate may have gone down).
    slower: u32,
    streak: Option<Streak>,
    /// The newest stamp before the newest one, when the newest came after a
    /// gap (it may be a lone stamp far ahead: a glitch, or a clock stepped
    /// forward and back).
    jumped_from_ns: Option<i64>,
    /// The newest stamp after the newest one used that came and failed the
    /// input check ([`Intake::rejected`]).
    rejected_ns: Option<i64>,
    sources: [SourceSeq; MAX_SOURCES],
}

/// Where the gap before a sample stamped `stamp_ns` starts: the last one
/// used, or a rejected one after it (a rejected sample came: the gap it
/// leaves is not samples that never came).
fn gap_from(last_ns: i64, rejected_ns: Option<i64>, stamp_ns: i64) -> i64 {
    match rejected_ns {
        Some(r) if r > last_ns && r < stamp_ns => r,
        _ => last_ns,
    }
}

/// Samples lost in a gap of `gap_ns` at a sample interval of `interval_s`
/// (0 while the interval is unknown).
fn lost_in(interval_s: f64, gap_ns: i64) -> u64 {
    let iv = interval_s * 1e9;
    let gap = gap_ns as f64;
    if iv.is_finite() && iv > 0.0 && gap > GAP_FACTOR * iv {
        // Saturating float → int: a gap of years stays a number.
        ((gap / iv).round() - 1.0).max(0.0) as u64
    } else {
        0
    }
}

/// The samples missing before a rejected one stamped `stamp_ns`, from the
/// last one that came (`last_ns`, or the rejected one `*rejected` after
/// it), which it then is. None for a copy of one rejected already (over
/// the other transport); none, and not marked, for a stamp far off the
/// timeline (as absurd as the values: the gap to it is counted at the next
/// sample used).
fn missing_before_rejected(
    interval_s: f64,
    max_gap_ns: i64,
    last_ns: i64,
    rejected: &mut Option<i64>,
    stamp_ns: i64,
) -> u64 {
    let from = rejected.map_or(last_ns, |r| r.max(last_ns));
    if stamp_ns <= from || stamp_ns - from > max_gap_ns {
        return 0;
    }
    *rejected = Some(stamp_ns);
    lost_in(interval_s, stamp_ns - from)
}

impl Intake {
    pub fn new(cfg: IntakeConfig) -> Self {
        Intake {
            cfg,
            seen: VecDeque::new(),
            interval_s: f64::NAN,
            slower: 0,
            streak: None,
            jumped_from_ns: None,
            rejected_ns: None,
            sources: Default::default(),
        }
    }

    /// A sample stamped `stamp_ns` came from `source` and failed the input
    /// check (the caller counts it as rejected): not used, and not missing
    /// either: the gap it leaves before the next sample used is not counted
    /// as samples that never came (a converter that lost synchronism sends
    /// absurd frequencies; each run of them was counted twice, rejected and
    /// missing). Its stamp moves nothing else: it may be as bad as its
    /// values. Returns the samples missing just before it, for its source
    /// and for the converter.
    pub fn rejected(&mut self, stamp_ns: i64, source: usize) -> (u64, u64) {
        let (interval_s, newest) = (self.interval_s, self.newest_ns());
        let max_gap_ns = (self.cfg.max_gap_s * 1e9) as i64;
        let before = |last_ns: Option<i64>, rejected: &mut Option<i64>| {
            last_ns.map_or(0, |last| {
                missing_before_rejected(interval_s, max_gap_ns, last, rejected, stamp_ns)
            })
        };
        let s = &mut self.sources[source.min(MAX_SOURCES - 1)];
        s.counts.received += 1;
        let source_missing = before(s.last_ns, &mut s.rejected_ns);
        s.counts.missing += source_missing;
        let missing = before(newest, &mut self.rejected_ns);
        (source_missing, missing)
    }

    /// The measured sample interval [s] (NaN until two samples).
    pub fn interval_s(&self) -> f64 {
        self.interval_s
    }

    /// The newest stamp used [ns].
    pub fn newest_ns(&self) -> Option<i64> {
        self.seen.back().copied()
    }

    /// Counts per source.
    pub fn sources(&self) -> impl Iterator<Item = &SourceCounts> {
        self.sources.iter().map(|s| &s.counts)
    }

    /// Samples lost in a gap of `gap_ns` (0 while the interval is unknown).
    fn lost_in(&self, gap_ns: i64) -> u64 {
        lost_in(self.interval_s, gap_ns)
    }

    /// Counts the sample for its source; returns the samples that
    /// source missed before it.
    fn count_source(&mut self, stamp_ns: i64, source: usize) -> u64 {
        let k = source.min(MAX_SOURCES - 1);
        let lost = match self.sources[k].last_ns {
            Some(last) if stamp_ns > last => {
                self.lost_in(stamp_ns - gap_from(last, self.sources[k].rejected_ns, stamp_ns))
            }
            _ => 0,
        };
        let s = &mut self.sources[k];
        s.rejected_ns = None;
        s.counts.received += 1;
        s.counts.missing += lost;
        match s.last_ns {
            Some(last) if stamp_ns == last => {}
            Some(last) if stamp_ns < last => {
                // Its own sequence went back: it goes on from here.
                s.stepped_back = true;
                s.start_at(stamp_ns);
            }
            Some(last) => {
                if lost > 0 {
                    if s.gaps.len() == MAX_GAPS {
                        if let Some((_, b)) = s.gaps.pop_front() {
                            s.gaps_from_ns = b;
                        }
                    }
                    s.gaps.push_back((last, stamp_ns));
                }
                s.last_ns = Some(stamp_ns);
            }
            None => s.start_at(stamp_ns),
        }
        lost
    }

    /// Decide what the sample stamped `stamp_ns` [ns] from `source` is, and
    /// remember it; also returns how many samples that source missed just
    /// before it.
    pub fn classify(&mut self, stamp_ns: i64, source: usize) -> (Arrival, u64) {
        let source_missing = self.count_source(stamp_ns, source);
        (
            self.arrival(stamp_ns, source.min(MAX_SOURCES - 1)),
            source_missing,
        )
    }

    fn arrival(&mut self, stamp_ns: i64, source: usize) -> Arrival {
        let Some(newest) = self.newest_ns() else {
            self.seen.push_back(stamp_ns);
            return Arrival::New {
                dt_s: None,
                missing: 0,
            };
        };
        if stamp_ns > newest {
            let gap = stamp_ns - newest;
            // The interval and what is missing from the last sample that
            // came, used or rejected.
            let came = stamp_ns - gap_from(newest, self.rejected_ns.take(), stamp_ns);
            let missing = self.lost_in(came);
            self.learn_interval(came as f64 * 1e-9);
            self.streak = None;
            self.jumped_from_ns = (gap as f64 * 1e-9 > self.cfg.max_gap_s).then_some(newest);
            self.sources[source].stepped_back = false;
            self.remember(stamp_ns);
            return Arrival::New {
                dt_s: Some(gap as f64 * 1e-9),
                missing,
            };
        }
        let in_streak = self
            .streak
            .is_some_and(|s| (s.first_ns..=s.last_ns).contains(&stamp_ns));
        if in_streak || self.seen.binary_search(&stamp_ns).is_ok() {
            // A copy (over the other transport) of a sample used, or of one
            // of the streak of a clock that stepped back.
            return Arrival::Duplicate;
        }
        // A sample that goes on from before a jump ahead: the jump may have
        // been a lone stamp, or a step forward and back.
        let goes_on = self.jumped_from_ns.is_some_and(|j| stamp_ns > j);
        if !self.sources[source].stepped_back && !goes_on {
            // In order on its own: a source lagging behind another, with a
            // copy of what another one delivered, or with one it lost.
            let copy = self
                .sources
                .iter()
                .enumerate()
                .any(|(j, s)| j != source && s.covers(stamp_ns));
            return if copy {
                Arrival::Duplicate
            } else {
                Arrival::Late
            };
        }
        self.below(stamp_ns, newest)
    }

    /// A sample below the newest one that is not a copy of one used.
    fn below(&mut self, stamp_ns: i64, newest: i64) -> Arrival {
        let max_gap_ns = (self.cfg.max_gap_s * 1e9) as i64;
        match &mut self.streak {
            Some(s) if stamp_ns > s.last_ns && stamp_ns - s.last_ns <= max_gap_ns => {
                s.last_ns = stamp_ns;
                s.count += 1;
            }
            _ => {
                self.streak = Some(Streak {
                    first_ns: stamp_ns,
                    last_ns: stamp_ns,
                    count: 1,
                })
            }
        }
        let Some(streak) = self
            .streak
            .filter(|s| s.count >= self.cfg.resync_samples.max(1))
        else {
            return Arrival::Late;
        };
        // The converter's clock is here now. Its first sample on the new
        // timeline came one interval after the newest on the old one: that
        // is the step by which the old timeline's times move.
        let interval_ns = if self.interval_s > 0.0 {
            (self.interval_s * 1e9) as i64
        } else {
            0
        };
        let step_ns = streak.first_ns - newest - interval_ns;
        self.streak = None;
        self.jumped_from_ns = None;
        self.seen.clear();
        self.seen.push_back(stamp_ns);
        for s in &mut self.sources {
            s.stepped_back = false;
        }
        Arrival::ClockStep {
            step_s: step_ns as f64 * 1e-9,
        }
    }

    fn learn_interval(&mut self, dt_s: f64) {
        if !(self.interval_s > 0.0) {
            self.interval_s = dt_s;
        } else if dt_s < 2.0 * self.interval_s {
            self.slower = 0;
            self.interval_s += 0.05 * (dt_s - self.interval_s);
        } else {
            self.slower += 1;
            if self.slower >= SLOWER_AFTER {
                self.slower = 0;
                self.interval_s = dt_s;
            }
        }
    }

    fn remember(&mut self, stamp_ns: i64) {
        self.seen.push_back(stamp_ns);
        let window_ns = (self.cfg.dedup_window_s * 1e9) as i64;
        let max = self.cfg.dedup_window_samples.max(1);
        while self.seen.len() > max
            || self
                .seen
                .front()
                .is_some_and(|&f| stamp_ns - f > window_ns && self.seen.len() > 1)
        {
            self.seen.pop_front();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intake() -> Intake {
        Intake::new(IntakeConfig {
            dedup_window_s: 0.5,
            dedup_window_samples: 8192,
            resync_samples: 20,
            max_gap_s: 0.005,
        })
    }

    const US100: i64 = 100_000;

    impl Intake {
        fn classify_(&mut self, stamp_ns: i64, source: usize) -> Arrival {
            self.classify(stamp_ns, source).0
        }
    }

    /// Classifies the stamps `k · 100 µs` of `ks` as used, those of
    /// `rejected` as rejected; the total missing (converter, source 0).
    fn missing_with_rejections(
        ks: impl Iterator<Item = i64>,
        rejected: impl Fn(i64) -> bool,
    ) -> (u64, u64) {
        let mut a = intake();
        let mut missing = 0;
        for k in ks {
            if rejected(k) {
                missing += a.rejected(k * US100, 0).1;
            } else {
                match a.classify(k * US100, 0).0 {
                    Arrival::New { missing: m, .. } => missing += m,
                    other => panic!("{other:?} at {k}"),
                }
            }
        }
        let source = a.sources().next().unwrap().missing;
        (missing, source)
    }

    #[test]
    fn rejected_samples_came_and_are_not_missing() {
        // Samples 100..300 fail the input check: none missing.
        assert_eq!(
            missing_with_rejections(0..1000, |k| (100..300).contains(&k)),
            (0, 0)
        );
        // One lost among the rejected and one among the used: two missing.
        assert_eq!(
            missing_with_rejections((0..1000).filter(|&k| k != 150 && k != 500), |k| {
                (100..300).contains(&k)
            }),
            (2, 2)
        );
        // Received counts them.
        let mut a = intake();
        a.classify(0, 0);
        a.rejected(US100, 0);
        a.classify(2 * US100, 0);
        assert_eq!(a.sources().next().unwrap().received, 3);
    }

    #[test]
    fn a_rejected_sample_over_two_transports_is_not_missing_either() {
        let mut a = intake();
        let mut missing = 0;
        for k in 0..1000i64 {
            for src in [0, 1] {
                if (100..300).contains(&k) {
                    missing += a.rejected(k * US100, src).1;
                } else if let Arrival::New { missing: m, .. } = a.classify(k * US100, src).0 {
                    missing += m;
                }
            }
        }
        assert_eq!(missing, 0);
        assert!(a
            .sources()
            .take(2)
            .all(|s| s.missing == 0 && s.received == 1000));
    }

    #[test]
    fn a_rejected_stamp_far_ahead_moves_nothing() {
        let mut a = intake();
        for k in 0..100i64 {
            a.classify(k * US100, 0);
        }
        // A sample with absurd values and an absurd stamp: nothing missing.
        assert_eq!(a.rejected(1_000_000 * US100, 0), (0, 0));
        for k in 100..200i64 {
            assert_eq!(
                a.classify(k * US100, 0).0,
                Arrival::New {
                    dt_s: Some(1e-4),
                    missing: 0
                },
                "at {k}"
            );
        }
        assert_eq!(a.newest_ns(), Some(199 * US100));
    }

    #[test]
    fn copies_from_a_second_source_are_duplicates_in_any_order() {
        let mut a = intake();
        // The same stream on two sources, source 1 five samples behind, then
        // ahead by a burst: every copy is a duplicate, whichever comes first.
        let mut sent: Vec<(usize, i64)> = Vec::new();
        for k in 0..1000i64 {
            sent.push((0, k));
            if k >= 5 {
                sent.push((1, k - 5));
            }
        }
        sent.extend((995..1000).map(|k| (1, k)));
        for k in 1000..1100i64 {
            sent.push((1, k));
        }
        for k in 1000..1100i64 {
            sent.push((0, k));
        }
        let (mut new, mut dup) = (0, 0);
        for (src, k) in sent {
            match a.classify_(k * US100, src) {
                Arrival::New { missing, .. } => {
                    assert_eq!(missing, 0);
                    new += 1
                }
                Arrival::Duplicate => dup += 1,
                other => panic!("{other:?} at {k} from {src}"),
            }
        }
        assert_eq!((new, dup), (1100, 1100));
        assert!((a.interval_s() - 1e-4).abs() < 1e-9);
    }

    #[test]
    fn gaps_are_counted_per_source_and_in_the_merged_stream() {
        let mut a = intake();
        for k in 0..100i64 {
            // Source 0 loses every tenth sample, source 1 has it.
            if k % 10 != 5 {
                a.classify_(k * US100, 0);
            }
            a.classify_(k * US100, 1);
        }
        let c: Vec<_> = a.sources().take(2).copied().collect();
        assert_eq!(c[0].missing, 10);
        assert_eq!(c[1].missing, 0);
        // A gap in both: 9 missing.
        assert!(matches!(
            a.classify_(109 * US100, 0),
            Arrival::New { missing: 9, .. }
        ));
    }

    #[test]
    fn a_sample_lost_on_one_source_and_late_on_the_other_is_late() {
        let mut a = intake();
        for k in 0..50i64 {
            a.classify_(k * US100, 0);
        }
        a.classify_(52 * US100, 0);
        assert_eq!(a.classify_(51 * US100, 1), Arrival::Late);
        assert_eq!(a.classify_(52 * US100, 1), Arrival::Duplicate);
    }

    #[test]
    fn a_clock_stepped_back_resynchronises_after_the_streak() {
        let mut a = intake();
        for k in 0..100i64 {
            a.classify_(1_000_000 * US100 + k * US100, 0);
        }
        // Back by ~100 s: late until the streak is long enough, copies over
        // the second source do not break it.
        for k in 0..19i64 {
            assert_eq!(a.classify_(k * US100, 0), Arrival::Late, "{k}");
            assert_eq!(a.classify_(k * US100, 1), Arrival::Duplicate, "{k}");
        }
        match a.classify_(19 * US100, 0) {
            // The first sample of the new timeline follows the last of the old one.
            Arrival::ClockStep { step_s } => assert!((step_s + 100.01).abs() < 1e-6, "{step_s}"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            a.classify_(20 * US100, 0),
            Arrival::New {
                missing: 0,
                dt_s: Some(_)
            }
        ));
        assert_eq!(a.classify_(20 * US100, 1), Arrival::Duplicate);
    }

    #[test]
    fn a_source_lagging_far_behind_delivers_copies_never_a_clock_step() {
        let mut a = intake();
        // Source 1 delivers the same stream a whole second behind source 0
        // (twice the dedup window); source 0 lost 3 samples once and 1 later,
        // which source 1 brings too late.
        let lost0 = |k: i64| (12_000..12_003).contains(&k) || k == 25_000;
        let (mut late, mut dup) = (0, 0);
        for k in 0..30_000i64 {
            if !lost0(k) {
                assert!(matches!(a.classify_(k * US100, 0), Arrival::New { .. }));
            }
            if k >= 10_000 {
                let j = k - 10_000;
                match a.classify_(j * US100, 1) {
                    Arrival::Late => {
                        assert!(lost0(j), "{j}");
                        late += 1
                    }
                    Arrival::Duplicate => dup += 1,
                    other => panic!("{other:?} at {k}"),
                }
            }
        }
        assert_eq!((late, dup), (3, 20_000 - 3));
    }

    #[test]
    fn copies_beyond_the_window_are_told_from_late_ones_after_many_gaps() {
        let mut a = intake();
        // Source 0 loses one sample in every 100, source 1 lags 2 s behind
        // with every sample (200 of source 0's gaps in between).
        let lost0 = |k: i64| k % 100 == 3;
        let (mut late, mut dup, mut lost) = (0, 0, 0);
        for k in 0..40_000i64 {
            if !lost0(k) {
                a.classify_(k * US100, 0);
            }
            if k >= 20_000 {
                let j = k - 20_000;
                lost += u64::from(lost0(j));
                match a.classify_(j * US100, 1) {
                    Arrival::Late => late += 1,
                    Arrival::Duplicate => {
                        assert!(!lost0(j), "{j}: lost on source 0, not a copy");
                        dup += 1
                    }
                    other => panic!("{other:?} at {k}"),
                }
            }
        }
        assert_eq!((late, dup), (lost, 20_000 - lost));
        // Far more gaps than remembered: the oldest are forgotten, and the
        // copies from before them count as late (never as new).
        for k in 40_000..100_000i64 {
            if !lost0(k) {
                a.classify_(k * US100, 0);
            }
        }
        assert_eq!(a.sources[0].gaps.len(), MAX_GAPS);
        assert_eq!(a.classify_(21_000 * US100, 1), Arrival::Late);
        assert_eq!(a.classify_(99_000 * US100, 1), Arrival::Duplicate);
    }

    #[test]
    fn a_lone_stamp_far_ahead_does_not_lock_the_converter_out() {
        let mut a = intake();
        for k in 0..100i64 {
            a.classify_(k * US100, 0);
        }
        // One stamp a day ahead (a flipped bit), then the stream goes on.
        a.classify_(864_000_000 * US100, 0);
        let mut arrivals = Vec::new();
        for k in 100..200i64 {
            arrivals.push(a.classify_(k * US100, 1));
        }
        let step = arrivals
            .iter()
            .position(|x| matches!(x, Arrival::ClockStep { .. }))
            .expect("re-synchronised");
        assert_eq!(step, 19, "{arrivals:?}");
        assert!(arrivals[20..]
            .iter()
            .all(|x| matches!(x, Arrival::New { .. })));
    }

    #[test]
    fn the_window_is_bounded() {
        let mut a = intake();
        for k in 0..100_000i64 {
            a.classify_(k * US100, 0);
        }
        assert!(a.seen.len() <= 5001, "{}", a.seen.len());
        // Older than the window, source 0's gap-free sequence still says
        // it is a copy.
        assert_eq!(a.classify_(10 * US100, 1), Arrival::Duplicate);
    }
}

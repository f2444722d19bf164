//! Whether a converter's data still comes, on the node's clock.
//!
//! Silence must never read as "stable": a converter from which no usable
//! sample has arrived for `stale_after` (a multiple of the measured
//! interval between its arrivals, with a floor) is *stale*. The monitor then publishes, at the
//! normal margin rate, margins that say so (`DATA_STALE`, never stable, the
//! phase as last known) and an event; the first usable sample after it
//! ends the staleness (another event). A converter that has sent nothing at
//! all for `evict_after` is forgotten.
//!
//! Staleness is decided from arrival times on the node's monotonic clock,
//! never from the converter's stamps (its clock may be off or stepped), by
//! [`Liveness::check`] on a timer. Something that knows sooner that a feed
//! is gone (a Zenoh liveliness token that vanished, later) marks it stale at
//! once with [`Liveness::mark`]; the timer stays for links that die
//! silently. In-line use (tests, `record`, `replay`) has no arrival times
//! (NaN) and nothing is ever stale there, so replay stays exact.

/// Why a converter's data is stale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StaleCause {
    /// Nothing arrived.
    Silent,
    /// Samples arrive, but none can be used (rejected, late, duplicates).
    Unusable,
    /// The feed said it is gone (e.g. its liveliness token vanished).
    FeedGone,
}

impl StaleCause {
    pub fn words(self) -> &'static str {
        match self {
            StaleCause::Silent => "no data",
            StaleCause::Unusable => "no usable data",
            StaleCause::FeedGone => "the feed is gone",
        }
    }
}

/// What a [`Liveness::check`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    Nothing,
    /// Stale from now on; `silent_s` since the last usable sample.
    BecameStale {
        cause: StaleCause,
        silent_s: f64,
    },
    /// Still stale, and another stale margin is due.
    StillStale,
    /// Usable data again, after `stale_s` of staleness.
    Resumed {
        stale_s: f64,
    },
    /// Nothing at all for `idle_s`: forget the converter.
    Evict {
        idle_s: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct Stale {
    since_s: f64,
    last_margin_s: f64,
}

/// Usable arrivals per block of the interval estimate: long enough to
/// average over a transport's batches (Zenoh delivers ~10 at once).
const BLOCK: u32 = 64;

/// One converter's arrival times [s, node clock]; NaN when not known.
#[derive(Debug, Clone, Copy)]
pub struct Liveness {
    last_arrival_s: f64,
    last_used_s: f64,
    stale: Option<Stale>,
    /// Mean interval between usable arrivals [s]; NaN until a block is in.
    interval_s: f64,
    block_start_s: f64,
    block_n: u32,
}

impl Default for Liveness {
    fn default() -> Self {
        Liveness {
            last_arrival_s: f64::NAN,
            last_used_s: f64::NAN,
            stale: None,
            interval_s: f64::NAN,
            block_start_s: f64::NAN,
            block_n: 0,
        }
    }
}

impl Liveness {
    /// A sample arrived at `at_s` (used or not).
    pub fn arrived(&mut self, at_s: f64) {
        if at_s.is_finite() {
            self.last_arrival_s = at_s;
        }
    }

    /// A sample that arrived at `at_s` was used.
    pub fn used(&mut self, at_s: f64) {
        if !at_s.is_finite() {
            return;
        }
        self.last_used_s = at_s;
        // The arrival interval, block by block: the rate the feed actually
        // delivers at (a replay slower than real time is not stale), a
        // block with a gap in it counted as the gap's share.
        if self.block_n == 0 {
            self.block_start_s = at_s;
        }
        self.block_n += 1;
        if self.block_n > BLOCK {
            let block = (at_s - self.block_start_s) / f64::from(BLOCK);
            self.interval_s = if self.interval_s.is_finite() {
                self.interval_s + 0.25 * (block - self.interval_s)
            } else {
                block
            };
            self.block_start_s = at_s;
            self.block_n = 1;
        }
    }

    /// Mean interval between usable arrivals [s] (NaN until known).
    pub fn interval_s(&self) -> f64 {
        self.interval_s
    }

    pub fn is_stale(&self) -> bool {
        self.stale.is_some()
    }

    /// The last usable sample's arrival [s, node clock].
    pub fn last_used_s(&self) -> f64 {
        self.last_used_s
    }

    /// Mark the converter stale at `now_s` (if it is not already);
    /// `true` when it became stale.
    pub fn mark(&mut self, now_s: f64) -> bool {
        if self.stale.is_some() {
            return false;
        }
        self.stale = Some(Stale {
            since_s: now_s,
            last_margin_s: now_s,
        });
        true
    }

    /// What changed by `now_s`: stale after `stale_after_s` without a
    /// usable sample, a stale margin every `margin_period_s`, forgotten
    /// after `evict_after_s` without any sample.
    pub fn check(
        &mut self,
        now_s: f64,
        stale_after_s: f64,
        margin_period_s: f64,
        evict_after_s: f64,
    ) -> Change {
        if !self.last_arrival_s.is_finite() {
            return Change::Nothing;
        }
        let idle_s = now_s - self.last_arrival_s;
        if idle_s > evict_after_s {
            return Change::Evict { idle_s };
        }
        // Never used: silent since it first arrived.
        let last_used = if self.last_used_s.is_finite() {
            self.last_used_s
        } else {
            self.last_arrival_s
        };
        match self.stale.as_mut() {
            Some(st) if self.last_used_s > st.since_s => {
                let stale_s = now_s - st.since_s;
                self.stale = None;
                Change::Resumed { stale_s }
            }
            Some(st) if now_s - st.last_margin_s >= margin_period_s => {
                st.last_margin_s = now_s;
                Change::StillStale
            }
            Some(_) => Change::Nothing,
            None if now_s - last_used > stale_after_s => {
                let cause = if self.last_arrival_s - last_used > stale_after_s {
                    StaleCause::Unusable
                } else {
                    StaleCause::Silent
                };
                self.mark(now_s);
                Change::BecameStale {
                    cause,
                    silent_s: now_s - last_used,
                }
            }
            None => Change::Nothing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(l: &mut Liveness, now: f64) -> Change {
        l.check(now, 0.02, 0.1, 60.0)
    }

    #[test]
    fn silence_makes_stale_and_data_resumes() {
        let mut l = Liveness::default();
        assert_eq!(check(&mut l, 1.0), Change::Nothing, "nothing known yet");
        for k in 0..100 {
            let t = 1.0 + k as f64 * 1e-4;
            l.arrived(t);
            l.used(t);
        }
        assert_eq!(check(&mut l, 1.02), Change::Nothing);
        assert!(matches!(
            check(&mut l, 1.04),
            Change::BecameStale {
                cause: StaleCause::Silent,
                ..
            }
        ));
        assert_eq!(check(&mut l, 1.05), Change::Nothing);
        assert_eq!(check(&mut l, 1.15), Change::StillStale);
        l.arrived(1.2);
        l.used(1.2);
        assert!(
            matches!(check(&mut l, 1.2), Change::Resumed { stale_s } if (stale_s - 0.16).abs() < 1e-9)
        );
        assert!(!l.is_stale());
    }

    #[test]
    fn samples_that_cannot_be_used_are_no_data_and_silence_evicts() {
        let mut l = Liveness::default();
        l.arrived(0.0);
        l.used(0.0);
        for k in 1..1000 {
            l.arrived(k as f64 * 1e-4);
        }
        assert!(matches!(
            check(&mut l, 0.1),
            Change::BecameStale {
                cause: StaleCause::Unusable,
                ..
            }
        ));
        assert!(matches!(check(&mut l, 61.0), Change::Evict { .. }));
    }

    #[test]
    fn without_arrival_times_nothing_is_ever_stale() {
        let mut l = Liveness::default();
        l.arrived(f64::NAN);
        l.used(f64::NAN);
        assert_eq!(check(&mut l, 1e9), Change::Nothing);
    }
}

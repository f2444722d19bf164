//! The true outcome of a run, per fault, from the noise-free δ and ω.
//!
//! After fault `k` clears, its window runs to the next inception (or the
//! end). The post-fault stable equilibria are `δ_s + 2πn`, the saddles
//! `δ_u + 2πn` with `δ_u = π − asin γ`; the saddles cut the δ axis into
//! cells, each holding one stable image. A *pole slip* is δ leaving the cell
//! it was in at clearing. The TLRoA is drawn modulo 2π, so a run that slips
//! and then settles in a neighbouring image still counts as settled
//! (with `pole_slips > 0`); it is lost when it slipped and never settled.
//!
//! Two verdicts, on purpose: *settled* is the bench's band test (δ and ω in
//! bands for a while: what a lab engineer reads off a scope), and
//! *time-limited stable* is the engine's definition, `V ≤ c` of the true
//! (δ, ω) at clearing + ramp + settle. They differ near the edges: a run can
//! enter the bands before the deadline and still be outside `V ≤ c` there
//! (seen: SCR 1.1097, k_p 0.02, k_i 1.5 cleared 0.27 s after inception,
//! "settled" at 2.90 s, deadline 3.215 s, V > c; brute force agrees with
//! the engine). Whoever compares with the engine uses the second.

use serde::Serialize;
use std::f64::consts::PI;

use super::scenario::OutcomeCriteria;

/// |δ̇| beyond which a post-fault PLL has run away [rad/s]: an unlimited
/// SRF-PLL that slipped winds up exponentially (the `δ̇·L i_d` term in v_q
/// feeds ξ) and never resynchronises, so [`super::run`] stops there.
pub const RUNAWAY_RAD_S: f64 = 1000.0;
use super::schedule::FaultTargets;

/// What became of the converter after one fault.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "verdict", rename_all = "kebab-case")]
pub enum Verdict {
    /// In both bands around `equilibrium_delta_rad` from `at_s` to the window's end.
    Settled {
        /// [s from the start of the run]
        at_s: f64,
        /// The 2π image it settled to [rad].
        equilibrium_delta_rad: f64,
        /// Cells crossed since clearing (net).
        pole_slips: u32,
    },
    /// Slipped out of its clearing cell at `at_s` and did not settle in the window.
    LostSynchronism {
        /// First slip [s from the start of the run].
        at_s: f64,
        /// Cells crossed from clearing to the window's end (net; to the
        /// runaway, [`RUNAWAY_RAD_S`], when [`super::run`] stopped there).
        pole_slips: u32,
    },
    /// Neither: still swinging when the window ended (make the run longer).
    Undecided,
}

/// The outcome of one fault.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FaultOutcome {
    pub fault: usize,
    /// [s]
    pub inception_s: f64,
    /// [s]
    pub clearing_s: f64,
    /// Clearing + ramp + the settings' settle time: the engine's TLRoA horizon [s].
    pub deadline_s: f64,
    /// Post-fault stable equilibrium δ_s (principal image) [rad].
    pub stable_delta_rad: f64,
    /// Post-fault saddle π − asin γ (principal image) [rad].
    pub saddle_delta_rad: f64,
    /// `V` of the true (δ, ω) at the deadline (∞ after a runaway); `None`
    /// when the run (or the fault's window) ended before it, or the fault
    /// has no target set.
    pub v_at_deadline: Option<f64>,
    /// The level `c` of the target set `V ≤ c`.
    pub level: Option<f64>,
    #[serde(flatten)]
    pub verdict: Verdict,
}

impl FaultOutcome {
    /// Settled at all within the window.
    pub fn settled(&self) -> bool {
        matches!(self.verdict, Verdict::Settled { .. })
    }

    /// Settled no later than `t_s` [s from the start of the run].
    pub fn settled_by(&self, t_s: f64) -> bool {
        matches!(self.verdict, Verdict::Settled { at_s, .. } if at_s <= t_s)
    }

    /// Time-limited stable in the engine's sense: `V ≤ c` at
    /// [`Self::deadline_s`]; `None` when the run did not reach it.
    pub fn time_limited_stable(&self) -> Option<bool> {
        Some(self.v_at_deadline? <= self.level?)
    }

    /// The band verdict by the deadline: settled no later than it.
    pub fn settled_by_deadline(&self) -> bool {
        self.settled_by(self.deadline_s)
    }
}

/// The outcome of a run: one entry per fault, in order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    pub faults: Vec<FaultOutcome>,
}

impl Outcome {
    /// Every fault settled.
    pub fn all_settled(&self) -> bool {
        self.faults.iter().all(FaultOutcome::settled)
    }
}

#[derive(Debug, Clone, Copy)]
struct Track {
    target: FaultTargets,
    clear_cell: Option<i64>,
    last_cell: i64,
    first_slip_s: Option<f64>,
    in_band_since: Option<f64>,
    last_t: f64,
    runaway: bool,
    /// The last sample before the deadline (t, δ, ω).
    before_deadline: Option<(f64, f64, f64)>,
    v_at_deadline: Option<f64>,
}

/// Push-driven: fed every sample's truth in time order.
#[derive(Debug, Clone)]
pub(crate) struct OutcomeTracker {
    tracks: Vec<Track>,
    crit: OutcomeCriteria,
    active: usize,
}

impl OutcomeTracker {
    pub fn new(targets: &[FaultTargets], crit: OutcomeCriteria) -> Self {
        OutcomeTracker {
            tracks: targets
                .iter()
                .map(|&target| Track {
                    target,
                    clear_cell: None,
                    last_cell: 0,
                    first_slip_s: None,
                    in_band_since: None,
                    last_t: target.clearing_s,
                    runaway: false,
                    before_deadline: None,
                    v_at_deadline: None,
                })
                .collect(),
            crit,
            active: 0,
        }
    }

    /// Feed the true δ [rad] and ω [rad/s] at `t` [s].
    pub fn push(&mut self, t: f64, delta_rad: f64, omega_rad_s: f64) {
        let n = self.tracks.len();
        while self.active + 1 < n && t >= self.tracks[self.active].target.window_end_s {
            self.active += 1;
        }
        let Some(tr) = self.tracks.get_mut(self.active) else {
            return;
        };
        let g = &tr.target;
        let last = self.active + 1 == n;
        if t < g.clearing_s || (!last && t >= g.window_end_s) {
            return;
        }
        let two_pi = 2.0 * PI;
        let cell = ((delta_rad - g.saddle_delta_rad) / two_pi).floor() as i64 + 1;
        let clear = *tr.clear_cell.get_or_insert(cell);
        if cell != clear && tr.first_slip_s.is_none() {
            tr.first_slip_s = Some(t);
        }
        let dev = delta_rad - g.stable_delta_rad;
        let dev = dev - two_pi * (dev / two_pi).round();
        let inside =
            dev.abs() < self.crit.delta_band_rad && omega_rad_s.abs() < self.crit.omega_band_rad_s;
        if inside {
            tr.in_band_since.get_or_insert(t);
        } else {
            tr.in_band_since = None;
        }
        tr.last_cell = cell;
        tr.last_t = t;
        tr.runaway |= tr.first_slip_s.is_some() && omega_rad_s.abs() > RUNAWAY_RAD_S;
        if let (Some(set), None) = (&g.target_set, tr.v_at_deadline) {
            if tr.runaway {
                tr.v_at_deadline = Some(f64::INFINITY);
            } else if t >= g.deadline_s {
                // Interpolated to the deadline between the samples around it.
                let (d, w) = match tr.before_deadline {
                    Some((t0, d0, w0)) if t > t0 => {
                        let s = (g.deadline_s - t0) / (t - t0);
                        (d0 + s * (delta_rad - d0), w0 + s * (omega_rad_s - w0))
                    }
                    _ => (delta_rad, omega_rad_s),
                };
                tr.v_at_deadline = Some(set.value(d, w));
            } else {
                tr.before_deadline = Some((t, delta_rad, omega_rad_s));
            }
        }
    }

    /// The last fault's PLL slipped and ran away: nothing later can change the outcome.
    pub fn decided(&self) -> bool {
        self.active + 1 == self.tracks.len() && self.tracks[self.active].runaway
    }

    /// The outcome of what has been pushed so far.
    pub fn outcome(&self) -> Outcome {
        let faults = self
            .tracks
            .iter()
            .enumerate()
            .map(|(k, tr)| {
                let g = &tr.target;
                let slips = tr
                    .clear_cell
                    .map_or(0, |c| (tr.last_cell - c).unsigned_abs() as u32);
                let verdict = match (tr.in_band_since, tr.first_slip_s) {
                    (Some(at), _) if tr.last_t - at >= self.crit.min_hold_s && !tr.runaway => {
                        Verdict::Settled {
                            at_s: at,
                            equilibrium_delta_rad: g.stable_delta_rad
                                + 2.0 * PI * tr.last_cell as f64,
                            pole_slips: slips,
                        }
                    }
                    (_, Some(at)) => Verdict::LostSynchronism {
                        at_s: at,
                        pole_slips: slips,
                    },
                    _ => Verdict::Undecided,
                };
                FaultOutcome {
                    fault: k,
                    inception_s: g.inception_s,
                    clearing_s: g.clearing_s,
                    deadline_s: g.deadline_s,
                    stable_delta_rad: g.stable_delta_rad,
                    saddle_delta_rad: g.saddle_delta_rad,
                    v_at_deadline: tr.v_at_deadline,
                    level: g.target_set.map(|s| s.level),
                    verdict,
                }
            })
            .collect();
        Outcome { faults }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target() -> FaultTargets {
        FaultTargets {
            inception_s: 0.1,
            clearing_s: 0.2,
            window_end_s: 2.0,
            deadline_s: 1.0,
            stable_delta_rad: 1.0,
            saddle_delta_rad: PI - 1.0,
            target_set: None,
        }
    }

    #[test]
    fn settling_in_the_next_image_counts_one_slip() {
        let mut tr = OutcomeTracker::new(&[target()], OutcomeCriteria::default());
        // At clearing in cell 0, then slips upwards and settles at δ_s + 2π.
        tr.push(0.2, 1.5, 5.0);
        tr.push(0.3, PI - 1.0 + 0.1, 5.0);
        for k in 0..100 {
            tr.push(0.5 + 0.01 * k as f64, 1.0 + 2.0 * PI, 0.0);
        }
        let o = tr.outcome();
        match o.faults[0].verdict {
            Verdict::Settled {
                at_s, pole_slips, ..
            } => {
                assert_eq!(pole_slips, 1);
                assert!((at_s - 0.5).abs() < 1e-12);
            }
            v => panic!("{v:?}"),
        }
        assert!(o.faults[0].settled_by_deadline());
        assert_eq!(o.faults[0].time_limited_stable(), None, "no target set");
    }

    #[test]
    fn slipping_forever_is_lost_and_swinging_is_undecided() {
        let mut tr = OutcomeTracker::new(&[target()], OutcomeCriteria::default());
        for k in 0..200 {
            tr.push(0.2 + 0.01 * k as f64, 1.0 - 0.3 * k as f64, -30.0);
        }
        assert!(matches!(
            tr.outcome().faults[0].verdict,
            Verdict::LostSynchronism { pole_slips: 9, .. }
        ));
        let mut tr = OutcomeTracker::new(&[target()], OutcomeCriteria::default());
        for k in 0..200 {
            tr.push(0.2 + 0.01 * k as f64, 1.0 + 0.5 * (k as f64).sin(), 3.0);
        }
        assert_eq!(tr.outcome().faults[0].verdict, Verdict::Undecided);
    }
}

//! Assessment: the fault-on trajectory against the TLRoAs.
//!
//! Clearing at `t_c` applies the PLL jump of the current step (i_q back to
//! its post-fault value; i_d does not step, its ramp starts from the fault
//! value) to the fault-on state, and asks whether the post-clearing point
//! lies in a TLRoA. Following `t_c` along the fault-on trajectory, the point
//! enters and leaves the TLRoA: the stable clearing intervals, whose edges
//! are the (multiple) critical clearing times.
//!
//! Pure functions of (model, state, TLRoA): no I/O, clock or logging.

use crate::integration::{Tolerances, Trajectory};
use crate::model::pll::{Inputs, PllModel};
use crate::model::{Scenario, SystemParams, Vec2};
use crate::table::{RampEntry, TlroaTable};
use crate::Error;

/// Edges are located to this accuracy [s] (the issue asks ≤ 0.1 ms).
pub const EDGE_TOL_S: f64 = 1e-6;
/// Shortest scan step [s]. A window or gap shorter than this is found
/// where the point grazes the boundary (the dip of |g| between samples is
/// searched); one crossed and left again at speed within a step is not.
pub const MIN_SCAN_STEP_S: f64 = 1e-4;
/// Longest scan step [s].
pub const MAX_SCAN_STEP_S: f64 = 5e-3;

/// The fault-on trajectory of (δ, ξ) under constant fault inputs.
#[derive(Debug, Clone)]
pub struct FaultOnPrediction {
    pub model: PllModel,
    /// Inputs during the fault (SI).
    pub fault: Inputs,
    /// Time of the trajectory's start [s since fault inception].
    pub start_s: f64,
    /// Last time covered [s since fault inception].
    pub horizon_s: f64,
    trajectory: Trajectory<2>,
}

/// Tolerances of the fault-on integration: tight, because window edges are
/// read off its dense output to microseconds.
pub fn fault_on_tolerances() -> Tolerances {
    Tolerances {
        rtol: 1e-9,
        atol: 1e-10,
        h_max: 0.02,
        max_steps: 1_000_000,
    }
}

impl FaultOnPrediction {
    /// From the pre-fault stable equilibrium, through the inception jump
    /// (pre-fault → fault currents), over `[0, horizon_s]`.
    pub fn from_pre_fault(
        params: &SystemParams,
        scenario: &Scenario,
        horizon_s: f64,
    ) -> Result<Self, Error> {
        let model = PllModel::new(params);
        let pre = Inputs::from(scenario.pre_fault);
        let eq = model.equilibria(&pre).map_err(|e| match e {
            Error::NoEquilibrium(m) => Error::NoEquilibrium(format!("pre-fault: {m}")),
            other => other,
        })?;
        let x_pre = Vec2::new(eq.stable_delta_rad, 0.0);
        let fault = Inputs::from(scenario.fault);
        let x0 = model.jump(&x_pre, (pre.i_d, pre.i_q), (fault.i_d, fault.i_q));
        Self::from_state(model, fault, 0.0, x0, horizon_s)
    }

    /// From a fault-on state (δ, ξ) at `start_s` after inception (what the
    /// monitor has), over `[start_s, horizon_s]`.
    pub fn from_state(
        model: PllModel,
        fault: Inputs,
        start_s: f64,
        x: Vec2,
        horizon_s: f64,
    ) -> Result<Self, Error> {
        if !(horizon_s > start_s) {
            return Err(Error::Config(format!(
                "horizon {horizon_s} s must be after the start {start_s} s"
            )));
        }
        if model.inertia(fault.i_d) <= 0.0 {
            return Err(Error::Config(format!(
                "fault i_d = {:.1} A makes 1 − k_p L i_d ≤ 0",
                fault.i_d
            )));
        }
        let trajectory = Trajectory::forward(
            |_t, x| model.derivative(x, &fault),
            start_s,
            x,
            horizon_s,
            &[],
            &fault_on_tolerances(),
        )?;
        Ok(FaultOnPrediction {
            model,
            fault,
            start_s,
            horizon_s,
            trajectory,
        })
    }

    /// Fault-on state (δ, ξ) at `t` [s since inception], before any jump.
    #[inline]
    pub fn state_at(&self, t: f64) -> Vec2 {
        self.trajectory.at(t)
    }

    /// The largest unlimited PLL frequency deviation |ω_u| [rad/s] over the
    /// fault-on trajectory, at 1001 instants from its start to the horizon:
    /// how far the fault drives the PLL, which is what a limiter would cut.
    pub fn peak_omega_rad_s(&self) -> f64 {
        let span = self.horizon_s - self.start_s;
        (0..=1000)
            .map(|j| {
                let x = self.state_at(self.start_s + j as f64 * 1e-3 * span);
                self.model.omega(&x, &self.fault).abs()
            })
            .fold(0.0, f64::max)
    }

    /// Fault-on (δ, ω) at `t`, for plots (Fig. 8's blue curve).
    pub fn plane_at(&self, t: f64) -> Vec2 {
        self.model.plane(&self.state_at(t), &self.fault)
    }

    /// The post-clearing point of `entry`'s TLRoA plane if cleared at `t`
    /// (Fig. 8's red curve).
    #[inline]
    pub fn post_clearing_point(&self, entry: &RampEntry, t: f64) -> Vec2 {
        post_clearing_point(&self.model, &self.fault, entry, &self.state_at(t))
    }
}

/// Apply the clearing jump to a fault-on state and express it in the TLRoA's
/// plane (δ, ω) at t = 0+. The current path goes from the fault currents to
/// (ramp start i_d, post-fault i_q) — the straight-path convention of
/// [`PllModel::jump`], so a measured fault i_d that differs from the table's
/// ramp start is handled too.
#[inline]
pub fn post_clearing_point(model: &PllModel, fault: &Inputs, entry: &RampEntry, x: &Vec2) -> Vec2 {
    let sys = &entry.system;
    let xj = model.jump(x, (fault.i_d, fault.i_q), (sys.i_d_start, sys.i_q));
    use crate::model::PlanarSystem;
    sys.to_plane(0.0, &xj)
}

/// Step of the scan that bounds the clearing band [s].
const BAND_SCAN_STEP_S: f64 = 5e-4;
/// The band is widened by this share of its span each side, at least
/// [`BAND_MIN_WIDENING_RAD_S`]: measured fault-on states differ from the
/// configured fault's (depth, noise, estimator lag).
const BAND_WIDENING: f64 = 0.5;
const BAND_MIN_WIDENING_RAD_S: f64 = 20.0;

/// The band of ω [rad/s] that `post`'s post-clearing point reaches when the
/// configured fault is cleared anywhere in `[0, horizon]`, widened (it
/// always holds ω = 0, the equilibria's). Only there does a TLRoA need to
/// be resolved and indexed; the monitor claims nothing beyond it.
pub fn clearing_band(
    params: &SystemParams,
    scenario: &Scenario,
    post: &crate::model::pll::PostFault,
) -> Result<(f64, f64), Error> {
    use crate::model::PlanarSystem;
    let pred = FaultOnPrediction::from_pre_fault(params, scenario, scenario.horizon_s)?;
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    let n = (scenario.horizon_s / BAND_SCAN_STEP_S).ceil() as usize;
    for k in 0..=n {
        let t = (k as f64 * BAND_SCAN_STEP_S).min(scenario.horizon_s);
        let x = pred.state_at(t);
        let xj = pred.model.jump(
            &x,
            (pred.fault.i_d, pred.fault.i_q),
            (post.i_d_start, post.i_q),
        );
        let w = post.to_plane(0.0, &xj)[1];
        if !w.is_finite() {
            return Err(Error::Config(format!(
                "post-clearing ω not finite at {t} s"
            )));
        }
        lo = lo.min(w);
        hi = hi.max(w);
    }
    let widen = (BAND_WIDENING * (hi - lo)).max(BAND_MIN_WIDENING_RAD_S);
    Ok((lo - widen, hi + widen))
}

/// Stable clearing intervals of one ramp rate.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RampWindows {
    /// [A/s]
    pub ramp_a_per_s: f64,
    /// `[start, end]` [s since inception]; an interval open at the horizon ends there.
    pub stable_intervals_s: Vec<[f64; 2]>,
    /// Every instant where stability changes, inside the covered span [s].
    pub critical_clearing_times_s: Vec<f64>,
}

impl RampWindows {
    /// Whether clearing at `t` is inside a stable interval.
    pub fn stable_at(&self, t: f64) -> bool {
        self.stable_intervals_s
            .iter()
            .any(|w| t >= w[0] && t <= w[1])
    }
}

/// The stable clearing intervals of `entry` over the prediction's span.
pub fn clearing_windows(pred: &FaultOnPrediction, entry: &RampEntry) -> RampWindows {
    let tl = &entry.tlroa;
    let g = |t: f64| tl.signed_distance(&pred.post_clearing_point(entry, t));
    // The edge between `a` and `b`, where g is `ga` and `gb` on either side
    // of it (`ga > 0` inside, or `gb > 0`): false position with the
    // Illinois halving, the bracket kept. Near the boundary g is the exact
    // distance to a polyline, nearly linear in t, so it takes 4–6
    // evaluations where bisection to the same 1 µs took 10–13.
    let edge = |mut a: f64, mut ga: f64, mut b: f64, mut gb: f64| {
        let inside_a = ga > 0.0;
        let mut last_side = 0i8;
        while b - a > EDGE_TOL_S {
            // The secant where the ends straddle the boundary, else (g = 0
            // exactly at an end, counted outside) the midpoint: the bracket
            // then halves instead of creeping by a quarter tolerance.
            let q = 0.25 * EDGE_TOL_S;
            let m = if (gb > 0.0) != inside_a {
                (a + (b - a) * ga / (ga - gb)).clamp(a + q, b - q)
            } else {
                0.5 * (a + b)
            };
            let gm = g(m);
            if (gm > 0.0) == inside_a {
                (a, ga) = (m, gm);
                if last_side == -1 {
                    gb *= 0.5;
                }
                last_side = -1;
            } else {
                (b, gb) = (m, gm);
                if last_side == 1 {
                    ga *= 0.5;
                }
                last_side = 1;
            }
        }
        0.5 * (a + b)
    };
    let (t0, t1) = (pred.start_s, pred.horizon_s);
    let mut intervals: Vec<[f64; 2]> = Vec::new();
    let mut edges = Vec::new();
    let mut t = t0;
    let mut p_prev = pred.post_clearing_point(entry, t);
    let (mut gt, mut err) = tl.signed_distance_graded(&p_prev);
    let mut open = if gt > 0.0 { Some(t0) } else { None };
    let mut toggle = |e: f64, edges: &mut Vec<f64>| {
        edges.push(e);
        match open.take() {
            Some(s) => intervals.push([s, e]),
            None => open = Some(e),
        }
    };
    // The sample before (t, gt), on the same side, and whether the step
    // from it to t was too short for sphere tracing to rule out a crossing.
    let mut before: Option<(f64, f64, bool)> = None;
    // Measured over the last step; none before the first.
    let mut speed: Option<f64> = None;
    while t < t1 {
        // Sphere tracing: the point cannot reach the boundary before it has
        // travelled |g| (less what the index may overstate it by: nothing
        // near the boundary, where it is exact), at about the last speed.
        // A point that did not move (the fault-on state at an equilibrium)
        // takes the longest step.
        let safe = (gt.abs() - err).max(0.0);
        let (dt, unsafe_step) = match speed {
            Some(v) if v > 0.0 => {
                let dt = 0.5 * safe / v;
                (
                    dt.clamp(MIN_SCAN_STEP_S, MAX_SCAN_STEP_S),
                    dt < MIN_SCAN_STEP_S,
                )
            }
            Some(_) if safe > 0.0 => (MAX_SCAN_STEP_S, false),
            _ => (MIN_SCAN_STEP_S, true),
        };
        let tn = (t + dt).min(t1);
        let pn = pred.post_clearing_point(entry, tn);
        let gn;
        (gn, err) = tl.signed_distance_graded(&pn);
        let v = tl.metric.distance(&pn, &p_prev) / (tn - t);
        speed = Some(v);
        let inside = gt > 0.0;
        if (gn > 0.0) != inside {
            toggle(edge(t, gt, tn, gn), &mut edges);
            before = None;
        } else {
            // A grazing pass: |g| has a minimum at t between samples on the
            // same side, so close to the boundary that the point could have
            // crossed it and come back between them (a step next to t was
            // held at the shortest, longer than sphere tracing allowed).
            // The minimum of the side's distance over the two steps is
            // sought (golden section); if it lies across the boundary, that
            // is a sliver, and both its edges are located.
            if let Some((ta, ga, unsafe_before)) = before {
                if (unsafe_before || unsafe_step) && gt.abs() < ga.abs() && gt.abs() <= gn.abs() {
                    let side = if inside { 1.0 } else { -1.0 };
                    if let Some((tm, hm)) = dip_across(|s| side * g(s), ta, tn, t, gt * side) {
                        toggle(edge(ta, ga, tm, side * hm), &mut edges);
                        toggle(edge(tm, side * hm, tn, gn), &mut edges);
                    }
                }
            }
            before = Some((t, gt, unsafe_step));
        }
        t = tn;
        gt = gn;
        p_prev = pn;
    }
    if let Some(s) = open {
        intervals.push([s, t1]);
    }
    RampWindows {
        ramp_a_per_s: entry.ramp_a_per_s,
        stable_intervals_s: intervals,
        critical_clearing_times_s: edges,
    }
}

/// Golden-section search for the minimum of `h` on `[a, b]` (given its
/// value `hm` at `m` inside), stopping at the first point where `h` ≤ 0 (or
/// when the bracket is [`EDGE_TOL_S`] wide): that point and `h` there, if any.
fn dip_across(h: impl Fn(f64) -> f64, a: f64, b: f64, m: f64, hm: f64) -> Option<(f64, f64)> {
    const R: f64 = 0.381_966_011_250_105_1; // 2 − φ
    let (mut a, mut b) = (a, b);
    let (mut x, mut hx) = (m, hm);
    while b - a > EDGE_TOL_S {
        // Probe the larger side of the best point so far.
        let u = if x - a > b - x {
            x - R * (x - a)
        } else {
            x + R * (b - x)
        };
        let hu = h(u);
        if hu <= 0.0 {
            return Some((u, hu));
        }
        if hu < hx {
            if u < x {
                b = x;
            } else {
                a = x;
            }
            (x, hx) = (u, hu);
        } else if u < x {
            a = u;
        } else {
            b = u;
        }
    }
    None
}

/// Windows of every ramp rate of the table.
pub fn all_windows(pred: &FaultOnPrediction, table: &TlroaTable) -> Vec<RampWindows> {
    table
        .entries
        .iter()
        .map(|e| clearing_windows(pred, e))
        .collect()
}

/// The fastest ramp rate [A/s] whose TLRoA contains the post-clearing point
/// of fault-on state `x`; `None` if no ramp rate is stable.
pub fn recommended_ramp(
    model: &PllModel,
    fault: &Inputs,
    table: &TlroaTable,
    x: &Vec2,
) -> Option<f64> {
    table
        .entries
        .iter()
        .filter(|e| e.tlroa.contains(&post_clearing_point(model, fault, e, x)))
        .map(|e| e.ramp_a_per_s)
        .fold(None, |best: Option<f64>, r| {
            Some(best.map_or(r, |b| b.max(r)))
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Settings;

    #[test]
    fn paper_eq19_has_several_windows_at_28_4_ka_per_s() {
        let s = Settings::preset("paper-eq19").unwrap();
        let (p, sc) = (s.system(), s.scenario());
        let table = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
        let pred = FaultOnPrediction::from_pre_fault(&p, &sc, 1.0).unwrap();
        let w = all_windows(&pred, &table);
        eprintln!("{w:#?}");
        assert!(w[0].stable_intervals_s.len() >= 2, "{w:?}");
        // Cleared at once, both ramp rates are stable.
        assert!(w.iter().all(|r| r.stable_at(0.0)));
        // The faster ramp's first window closes earlier.
        assert!(w[1].stable_intervals_s[0][1] < w[0].stable_intervals_s[0][1]);
        let x = pred.state_at(0.01);
        assert_eq!(
            recommended_ramp(&pred.model, &pred.fault, &table, &x),
            Some(42.6e3)
        );
    }
}

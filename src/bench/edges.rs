//! The lab bench against the TLRoA's clearing windows (`tlroa bench
//! validate`): one plant run judged as the TLRoA judges (`V ≤ c` at
//! clearing + ramp + settle, [`observe`]), every predicted edge checked
//! from both sides ([`check_edges`]), the observed edges located by a scan
//! and bisection ([`observed_edges`]) and paired with the predicted ones.

use super::{BenchError, Scenario, Simulation, RUNAWAY_RAD_S};
use crate::assessment::RampWindows;
use crate::model::{Overrides, Settings};
use crate::table::TlroaTable;
use rayon::prelude::*;
use serde::Serialize;

/// Fault inception in the validation runs [s from the start of the run].
pub const INCEPTION_S: f64 = 0.1;

/// What one plant run says about one clearing time.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Observation {
    /// Clearing time [s since fault inception].
    pub clearing_s: f64,
    /// `V` of the true (δ, ω) at clearing + ramp + settle (∞ after a runaway).
    pub v_at_deadline: f64,
    /// `V ≤ c` at the deadline: the TLRoA's definition.
    pub time_limited_stable: bool,
    /// The bench's band verdict, settled by the deadline (when the run went on past it).
    pub band_settled_by_deadline: Option<bool>,
    /// The bench's band verdict over the extended run.
    pub eventually_settled: Option<bool>,
}

/// Every field of `s` as an override (so the bench resolves to exactly `s`).
pub fn overrides_of(s: &Settings) -> Overrides {
    Overrides {
        preset: None,
        rated_mva: Some(s.rated_mva),
        grid_kv_ll: Some(s.grid_kv_ll),
        freq_hz: Some(s.freq_hz),
        scr: Some(s.scr),
        x_over_r: Some(s.x_over_r),
        kp: Some(s.kp),
        ki: Some(s.ki),
        pre_vg_pu: Some(s.pre_vg_pu),
        pre_id_pu: Some(s.pre_id_pu),
        pre_iq_pu: Some(s.pre_iq_pu),
        fault_vg_pu: Some(s.fault_vg_pu),
        fault_id_pu: Some(s.fault_id_pu),
        fault_iq_pu: Some(s.fault_iq_pu),
        post_vg_pu: Some(s.post_vg_pu),
        post_id_pu: Some(s.post_id_pu),
        post_iq_pu: Some(s.post_iq_pu),
        ramp_ka_per_s: Some(s.ramp_ka_per_s.clone()),
        settle_s: Some(s.settle_s),
        level: Some(s.level),
        q: Some(s.q),
        horizon_s: Some(s.horizon_s),
        boundary_tol: Some(s.boundary_tol),
        omega_scale_rad_s: Some(s.omega_scale_rad_s),
        pll_freq_limit_hz: s.pll_freq_limit_hz,
    }
}

/// Run the plant cleared `clearing_s` after inception at `ramp_a_per_s` and
/// judge it. `extra_s = None` stops at the deadline (enough for the TLRoA
/// verdict, for bisection); `Some(x)` runs `x` longer for the band verdicts.
pub fn observe(
    template: &Scenario,
    table: &TlroaTable,
    ramp_a_per_s: f64,
    clearing_s: f64,
    extra_s: Option<f64>,
) -> Result<Observation, BenchError> {
    let mut sc = template.clone();
    let f = &mut sc.faults[0];
    f.clearing_s = f.inception_s + clearing_s;
    f.ramp_a_per_s = ramp_a_per_s;
    let ramp_s = (f.post.i_d_a - f.during.i_d_a).abs() / ramp_a_per_s;
    let t_clear = f.clearing_s;
    let deadline = t_clear + ramp_s + sc.settle_s;
    let period = sc.output_period_s();
    sc.duration_s = deadline + extra_s.unwrap_or(2.0 * period);
    let mut sim = Simulation::new(&sc)?;
    let mut prev: Option<(f64, f64, f64)> = None;
    let mut at_deadline: Option<(f64, f64)> = None;
    let mut runaway = false;
    for r in sim.by_ref() {
        let t = r?.truth;
        if t.time_s > t_clear && t.omega_rad_s.abs() > RUNAWAY_RAD_S {
            runaway = true;
            break;
        }
        if t.time_s >= deadline {
            let (d, w) = match prev {
                Some((t0, d0, w0)) if t.time_s > t0 => {
                    let s = (deadline - t0) / (t.time_s - t0);
                    (d0 + s * (t.delta_rad - d0), w0 + s * (t.omega_rad_s - w0))
                }
                _ => (t.delta_rad, t.omega_rad_s),
            };
            at_deadline = Some((d, w));
            break;
        }
        prev = Some((t.time_s, t.delta_rad, t.omega_rad_s));
    }
    let v = match (runaway, at_deadline) {
        (false, Some((d, w))) => table.lyapunov.value_periodic(
            &crate::model::Vec2::new(d, w),
            Some(2.0 * std::f64::consts::PI),
        ),
        _ => f64::INFINITY,
    };
    let (band, eventually) = match extra_s {
        None => (None, None),
        Some(_) => {
            let o = sim.finish()?;
            let fo = &o.faults[0];
            (Some(fo.settled_by_deadline()), Some(fo.settled()))
        }
    };
    Ok(Observation {
        clearing_s,
        v_at_deadline: v,
        time_limited_stable: v <= table.level,
        band_settled_by_deadline: band,
        eventually_settled: eventually,
    })
}

/// Shortest clearing time a plant run takes [s since inception] (a run needs clearing > inception).
pub const MIN_CLEARING_S: f64 = 1e-4;

/// One predicted window edge and what the plant does around it.
#[derive(Debug, Clone, Serialize)]
pub struct EdgeCheck {
    pub ramp_ka_per_s: f64,
    /// Predicted critical clearing time [s since inception].
    pub edge_s: f64,
    /// A stable window closes here (else one opens).
    pub closing: bool,
    /// Predicted stability at `edge − offset` and `edge + offset`.
    pub expected_before: bool,
    pub expected_after: bool,
    pub before: Observation,
    pub after: Observation,
    /// Observed time-limited stability equals the prediction on both sides.
    pub agree: bool,
    /// The observed critical clearing time paired with this edge [s since inception].
    pub observed_edge_s: Option<f64>,
    /// `observed_edge_s − edge_s` [s].
    pub difference_s: Option<f64>,
}

/// Observed critical clearing times of one ramp rate.
#[derive(Debug, Clone, Serialize)]
pub struct ObservedEdges {
    pub ramp_ka_per_s: f64,
    /// Located by bisection between scan points; `true` = a window closes.
    pub edges: Vec<ObservedEdge>,
    /// The predicted and observed edges pair up in order (same count, same directions).
    pub paired_in_order: bool,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct ObservedEdge {
    /// [s since inception]
    pub edge_s: f64,
    pub closing: bool,
}

/// Settings of one validation.
#[derive(Debug, Clone, Copy)]
pub struct CheckOptions {
    pub offset_s: f64,
    /// `Some((scan step, tolerance))`: locate the observed edges [s].
    pub bisect: Option<(f64, f64)>,
    /// Largest distance of a nearest-edge pairing, when the order pairing fails [s].
    pub search_s: f64,
    pub extra_s: f64,
}

/// Check every predicted edge of every ramp rate: the plant cleared
/// `offset` before and after each (in parallel), and, if asked, the
/// observed edges paired with the predicted ones.
pub fn check_edges(
    template: &Scenario,
    table: &TlroaTable,
    windows: &[RampWindows],
    opts: &CheckOptions,
    on_done: &(dyn Fn() + Sync),
) -> Result<(Vec<EdgeCheck>, Vec<ObservedEdges>), BenchError> {
    let cases: Vec<(&RampWindows, f64)> = windows
        .iter()
        .flat_map(|w| w.critical_clearing_times_s.iter().map(move |&e| (w, e)))
        .collect();
    let mut checks: Vec<EdgeCheck> = cases
        .par_iter()
        .map(|&(w, edge)| {
            let r = check_sides(template, table, w, edge, opts);
            on_done();
            r
        })
        .collect::<Result<_, _>>()?;
    let mut observed = Vec::new();
    if let Some((step, tol)) = opts.bisect {
        let horizon = table.scenario.horizon_s;
        for w in windows {
            let edges = observed_edges(template, table, w.ramp_a_per_s, horizon, step, tol)?;
            let mine: Vec<bool> = checks
                .iter()
                .filter(|c| c.ramp_ka_per_s == w.ramp_a_per_s / 1e3)
                .map(|c| c.closing)
                .collect();
            let in_order =
                mine.len() == edges.len() && mine.iter().zip(&edges).all(|(&c, o)| c == o.closing);
            observed.push(ObservedEdges {
                ramp_ka_per_s: w.ramp_a_per_s / 1e3,
                edges,
                paired_in_order: in_order,
            });
        }
        pair(&mut checks, &observed, opts.search_s);
    }
    Ok((checks, observed))
}

/// Pair each predicted edge with an observed one: in order where the two
/// sequences match, else the nearest observed edge of the same direction
/// within `search_s`.
fn pair(checks: &mut [EdgeCheck], observed: &[ObservedEdges], search_s: f64) {
    for o in observed {
        for (k, c) in checks
            .iter_mut()
            .filter(|c| c.ramp_ka_per_s == o.ramp_ka_per_s)
            .enumerate()
        {
            let hit = if o.paired_in_order {
                o.edges.get(k).copied()
            } else {
                o.edges
                    .iter()
                    .filter(|e| e.closing == c.closing && (e.edge_s - c.edge_s).abs() <= search_s)
                    .min_by(|a, b| {
                        (a.edge_s - c.edge_s)
                            .abs()
                            .total_cmp(&(b.edge_s - c.edge_s).abs())
                    })
                    .copied()
            };
            c.observed_edge_s = hit.map(|e| e.edge_s);
            c.difference_s = hit.map(|e| e.edge_s - c.edge_s);
        }
    }
}

fn check_sides(
    template: &Scenario,
    table: &TlroaTable,
    w: &RampWindows,
    edge: f64,
    opts: &CheckOptions,
) -> Result<EdgeCheck, BenchError> {
    let ramp = w.ramp_a_per_s;
    let (t_b, t_a) = (
        (edge - opts.offset_s).max(MIN_CLEARING_S),
        edge + opts.offset_s,
    );
    let (before, after) = rayon::join(
        || observe(template, table, ramp, t_b, Some(opts.extra_s)),
        || observe(template, table, ramp, t_a, Some(opts.extra_s)),
    );
    let (before, after) = (before?, after?);
    let (expected_before, expected_after) = (w.stable_at(t_b), w.stable_at(t_a));
    Ok(EdgeCheck {
        ramp_ka_per_s: ramp / 1e3,
        edge_s: edge,
        closing: w.stable_intervals_s.iter().any(|iv| iv[1] == edge),
        expected_before,
        expected_after,
        agree: before.time_limited_stable == expected_before
            && after.time_limited_stable == expected_after,
        before,
        after,
        observed_edge_s: None,
        difference_s: None,
    })
}

/// Every observed edge in `(0, horizon]`: the TLRoA verdict on a clearing-time
/// grid of `step` (in parallel), each change bisected to `tol`. Windows or
/// gaps narrower than `step` can be missed.
pub fn observed_edges(
    template: &Scenario,
    table: &TlroaTable,
    ramp_a_per_s: f64,
    horizon_s: f64,
    step_s: f64,
    tol_s: f64,
) -> Result<Vec<ObservedEdge>, BenchError> {
    let stable = |t: f64| -> Result<bool, BenchError> {
        Ok(observe(template, table, ramp_a_per_s, t, None)?.time_limited_stable)
    };
    let n = (horizon_s / step_s).floor() as usize;
    let mut grid: Vec<f64> = vec![MIN_CLEARING_S];
    grid.extend(
        (1..=n)
            .map(|k| k as f64 * step_s)
            .filter(|&t| t > MIN_CLEARING_S),
    );
    let flags: Vec<bool> = grid
        .par_iter()
        .map(|&t| stable(t))
        .collect::<Result<_, _>>()?;
    let changes: Vec<(f64, f64, bool)> = grid
        .windows(2)
        .zip(flags.windows(2))
        .filter(|(_, f)| f[0] != f[1])
        .map(|(g, f)| (g[0], g[1], f[0]))
        .collect();
    changes
        .par_iter()
        .map(|&(mut a, mut b, left)| {
            while b - a > tol_s {
                let m = 0.5 * (a + b);
                if stable(m)? == left {
                    a = m;
                } else {
                    b = m;
                }
            }
            Ok(ObservedEdge {
                edge_s: 0.5 * (a + b),
                closing: left,
            })
        })
        .collect()
}

//! Brute force: decide stability by simulating the whole post-clearing
//! ramp and settling forward, and compare with the TLRoA answer.
//!
//! The time-limited criterion is the TLRoA's own definition: the solution
//! from the post-clearing state is inside `V ≤ c` at `ramp + settle`,
//! measured from the nearest 2π image of the equilibrium. The "eventually
//! stable" answer integrates much longer; it must contain the time-limited one.

use crate::assessment::{clearing_windows, FaultOnPrediction, RampWindows};
use crate::integration::{integrate, Tolerances};
use crate::model::{PlanarSystem, Vec2};
use crate::table::{RampEntry, TlroaTable};
use crate::Error;
use rayon::prelude::*;

/// Extra time after `ramp + settle` for the "eventually stable" answer [s].
pub const EVENTUAL_EXTRA_S: f64 = 30.0;

fn forward_tolerances() -> Tolerances {
    Tolerances {
        rtol: 1e-10,
        atol: 1e-12,
        h_max: 0.05,
        max_steps: 2_000_000,
    }
}

/// State (δ, ξ) at `t` after clearing, from the post-jump state `x0`.
fn post_state(entry: &RampEntry, x0: &Vec2, t: f64) -> Result<Vec2, Error> {
    let sys = &entry.system;
    Ok(integrate(
        |t, x| sys.derivative(t, x),
        0.0,
        *x0,
        t,
        sys.breakpoints(),
        &forward_tolerances(),
    )?)
}

/// Whether the post-jump state `x0` (δ, ξ) is inside `V ≤ c` at `ramp + settle`.
pub fn time_limited_stable(
    table: &TlroaTable,
    entry: &RampEntry,
    x0: &Vec2,
) -> Result<bool, Error> {
    let t_end = entry.tlroa.duration_s;
    let x = post_state(entry, x0, t_end)?;
    let p = entry.system.to_plane(t_end, &x);
    Ok(table.lyapunov.value_periodic(&p, entry.system.period()) <= table.level)
}

/// Whether the post-jump state `x0` is inside `V ≤ c` after a long horizon.
pub fn eventually_stable(table: &TlroaTable, entry: &RampEntry, x0: &Vec2) -> Result<bool, Error> {
    let t_end = entry.tlroa.duration_s + EVENTUAL_EXTRA_S;
    match post_state(entry, x0, t_end) {
        Ok(x) => {
            let p = entry.system.to_plane(t_end, &x);
            Ok(table.lyapunov.value_periodic(&p, entry.system.period()) <= table.level)
        }
        // A solution that escapes is not stable.
        Err(Error::Integration(_)) => Ok(false),
        Err(e) => Err(e),
    }
}

/// TLRoA and brute force side by side for one ramp rate.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RampValidation {
    pub ramp_a_per_s: f64,
    pub tlroa: RampWindows,
    /// Intervals of the grid points the brute force found time-limited stable.
    pub brute_force_intervals_s: Vec<[f64; 2]>,
    /// Intervals of the grid points that are eventually stable.
    pub eventually_stable_intervals_s: Vec<[f64; 2]>,
    pub grid_points: usize,
    /// Grid points where TLRoA and brute force disagree, all of them.
    pub disagreements: usize,
    /// Those farther than `edge_margin_s` from every TLRoA edge.
    pub disagreements_away_from_edges: usize,
    /// Grid points time-limited stable but not eventually stable (must be 0).
    pub eventual_violations: usize,
    /// TLRoA windows whose midpoint the brute force finds unstable (must be 0;
    /// catches windows narrower than the grid).
    pub window_midpoints_unstable: usize,
}

/// Compare on the clearing-time grid `start + k·step` up to the horizon.
pub fn validate(
    table: &TlroaTable,
    pred: &FaultOnPrediction,
    step_s: f64,
    edge_margin_s: f64,
    on_point: &(dyn Fn() + Sync),
) -> Result<Vec<RampValidation>, Error> {
    if !(step_s > 0.0) {
        return Err(Error::Config(format!(
            "grid step must be positive, got {step_s}"
        )));
    }
    let grid = clearing_grid(pred.start_s, pred.horizon_s, step_s);
    let n = grid.len();
    table
        .entries
        .iter()
        .map(|entry| {
            let windows = clearing_windows(pred, entry);
            let post_jump = |t: f64| {
                let sys = &entry.system;
                let x = pred.state_at(t);
                pred.model.jump(
                    &x,
                    (pred.fault.i_d, pred.fault.i_q),
                    (sys.i_d_start, sys.i_q),
                )
            };
            let mut window_midpoints_unstable = 0;
            for w in &windows.stable_intervals_s {
                if !time_limited_stable(table, entry, &post_jump(0.5 * (w[0] + w[1])))? {
                    window_midpoints_unstable += 1;
                }
            }
            let answers: Vec<(bool, bool)> = grid
                .par_iter()
                .map(|&t| {
                    let x0 = post_jump(t);
                    let r = (
                        time_limited_stable(table, entry, &x0)?,
                        eventually_stable(table, entry, &x0)?,
                    );
                    on_point();
                    Ok(r)
                })
                .collect::<Result<_, Error>>()?;
            let mut disagreements = 0;
            let mut away = 0;
            let mut eventual_violations = 0;
            for (k, &t) in grid.iter().enumerate() {
                let (brute, eventual) = answers[k];
                if brute != windows.stable_at(t) {
                    disagreements += 1;
                    let near = windows
                        .critical_clearing_times_s
                        .iter()
                        .any(|e| (e - t).abs() <= edge_margin_s);
                    if !near {
                        away += 1;
                    }
                }
                if brute && !eventual {
                    eventual_violations += 1;
                }
            }
            Ok(RampValidation {
                ramp_a_per_s: entry.ramp_a_per_s,
                brute_force_intervals_s: runs(&grid, answers.iter().map(|a| a.0)),
                eventually_stable_intervals_s: runs(&grid, answers.iter().map(|a| a.1)),
                tlroa: windows,
                grid_points: n,
                disagreements,
                disagreements_away_from_edges: away,
                eventual_violations,
                window_midpoints_unstable,
            })
        })
        .collect()
}

/// The TLRoA's boundary against brute force across the whole covered band,
/// not only where one fault trajectory crosses it: see [`validate_boundary`].
#[derive(Debug, Clone, serde::Serialize)]
pub struct BoundaryValidation {
    pub ramp_a_per_s: f64,
    /// How far off the boundary the probes sit, in tolerances (scaled metric).
    pub offset_tols: f64,
    /// Probes simulated.
    pub probes: usize,
    /// Probes left out: another branch of the boundary within half the
    /// offset and the piece between them thinner than [`TONGUE_MIN_WIDTH`]
    /// offsets, or outside the covered band.
    pub skipped: usize,
    /// Of the probes, those put in the middle of a thin tongue or sliver
    /// instead (another branch within half the offset): a tongue that is
    /// not there, or is displaced by more than half its width, shows as a
    /// disagreement there.
    #[serde(default)]
    pub tongue_probes: usize,
    /// Probes the TLRoA calls stable that brute force finds unstable.
    pub false_stable: usize,
    /// Probes the TLRoA calls unstable that brute force finds stable.
    pub false_unstable: usize,
    /// Of the wrong probes, those in tongues (stable, unstable).
    #[serde(default)]
    pub tongue_false: (usize, usize),
    /// The first few disagreeing probes: plane point (δ [rad], ω [rad/s])
    /// and the TLRoA's signed distance there (scaled).
    pub examples: Vec<([f64; 2], f64)>,
}

/// Probe the boundary of `entry`'s TLRoA: at the midpoints of up to
/// `segments` of its in-band segments (evenly spread), a point
/// `offset_tols` tolerances to either side, normal to the segment in the
/// scaled metric, is simulated forward (the TLRoA's own criterion, as
/// [`time_limited_stable`]) and compared with what the TLRoA says there.
/// With the boundary within a small fraction of its tolerance of the true
/// one, a probe one tolerance off is on the side the TLRoA says: each
/// disagreement is a piece of boundary that is not where the region's edge
/// is (a spurious branch, a missed one, or an error beyond the bound).
/// A tongue (the piece between a segment and another branch of the
/// boundary along its normal) at least this many probe offsets wide gets a
/// probe in its middle: narrower ones are within the boundary's own error
/// bound (≈ 0.1 tolerance) of vanishing, and their probe would say nothing.
pub const TONGUE_MIN_WIDTH: f64 = 0.2;

pub fn validate_boundary(
    table: &TlroaTable,
    entry: &RampEntry,
    segments: usize,
    offset_tols: f64,
) -> Result<BoundaryValidation, Error> {
    let tl = &entry.tlroa;
    let v = tl.vertices();
    let n = v.len();
    let m = tl.metric;
    let r = offset_tols * tl.boundary_tol;
    let stride = n.div_ceil(segments.max(1)).max(1);
    let mut probes = Vec::new();
    let (mut skipped, mut tongue_probes) = (0, 0);
    let mut in_tongue = Vec::new();
    let plane = |q: Vec2| Vec2::new(q[0], q[1] * m.x2_scale);
    for i in (0..n).step_by(stride) {
        let (a, b) = (m.scale(&v[i]), m.scale(&v[(i + 1) % n]));
        let d = b - a;
        if d.norm() == 0.0 {
            continue;
        }
        let normal = Vec2::new(-d[1], d[0]) / d.norm();
        let mid = 0.5 * (a + b);
        for side in [-1.0, 1.0] {
            let p = plane(mid + normal * (side * r));
            let sd = tl.signed_distance(&p);
            if !tl.covers(&p) {
                skipped += 1;
            } else if sd.abs() >= 0.5 * r {
                probes.push((p, sd));
                in_tongue.push(false);
            } else {
                // Another branch near: the middle of the piece between
                // them, found as the largest distance along the normal
                // before the sign changes (crossing the other branch).
                match tl.normal_scan(mid, normal * (side * r)).widest {
                    Some((p, sd)) if sd.abs() >= 0.5 * TONGUE_MIN_WIDTH * r => {
                        tongue_probes += 1;
                        probes.push((p, sd));
                        in_tongue.push(true);
                    }
                    _ => skipped += 1,
                }
            }
        }
    }
    let brute: Vec<bool> = probes
        .par_iter()
        .map(|(p, _)| time_limited_stable(table, entry, &entry.system.from_plane(0.0, p)))
        .collect::<Result<_, Error>>()?;
    let (mut false_stable, mut false_unstable) = (0, 0);
    let mut tongue_false = (0, 0);
    let mut examples = Vec::new();
    for (((p, sd), stable), in_tongue) in probes.iter().zip(&brute).zip(&in_tongue) {
        let claimed = *sd > 0.0;
        if claimed != *stable {
            if claimed {
                false_stable += 1;
                tongue_false.0 += usize::from(*in_tongue);
            } else {
                false_unstable += 1;
                tongue_false.1 += usize::from(*in_tongue);
            }
            if examples.len() < 8 {
                examples.push(([p[0], p[1]], *sd));
            }
        }
    }
    Ok(BoundaryValidation {
        ramp_a_per_s: entry.ramp_a_per_s,
        offset_tols,
        probes: probes.len(),
        skipped,
        tongue_probes,
        false_stable,
        false_unstable,
        tongue_false,
        examples,
    })
}

/// `start + k·step` for every k that stays within the horizon (to one part
/// in 10⁹ of a step), the last point exactly `horizon` when it is one:
/// a grid whose last point overshoots the horizon by rounding compares a
/// window that ends there with a point beyond it.
pub fn clearing_grid(start: f64, horizon: f64, step: f64) -> Vec<f64> {
    let n = ((horizon - start) / step + 1e-9).floor() as usize;
    (0..=n)
        .map(|k| (start + k as f64 * step).min(horizon))
        .collect()
}

/// Maximal runs of `true` on the grid, as `[first, last]` grid times.
fn runs(grid: &[f64], flags: impl Iterator<Item = bool>) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    let mut start: Option<f64> = None;
    let mut last = 0.0;
    for (&t, f) in grid.iter().zip(flags) {
        match (f, start) {
            (true, None) => start = Some(t),
            (false, Some(s)) => {
                out.push([s, last]);
                start = None;
            }
            _ => {}
        }
        last = t;
    }
    if let Some(s) = start {
        out.push([s, last]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_ends_exactly_at_the_horizon() {
        let g = clearing_grid(0.0, 0.42, 0.0002);
        assert_eq!(g.len(), 2101);
        assert_eq!(*g.last().unwrap(), 0.42);
        assert!(g.windows(2).all(|w| w[1] > w[0]));
        let g = clearing_grid(0.1, 0.35, 0.1);
        assert_eq!(g, vec![0.1, 0.2, 0.30000000000000004]);
    }

    #[test]
    fn runs_of_flags() {
        let g = [0.0, 1.0, 2.0, 3.0, 4.0];
        let r = runs(&g, [true, true, false, true, true].into_iter());
        assert_eq!(r, vec![[0.0, 1.0], [3.0, 4.0]]);
    }
}

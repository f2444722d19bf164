//! Front tracking: the ellipse's boundary carried backwards in time as one
//! curve, refined on the *current* front where it stretches.
//!
//! Every interval, all points are integrated from `t_a` back to `t_b`; a
//! segment longer than the tolerance then gets a new point, placed on the
//! current curve by centripetal Catmull–Rom interpolation through its four
//! neighbours (no ellipse parameter: θ-sampling cannot resolve a front that
//! the backward flow has stretched by e^(σT) ≫ 1/ε_machine). The error of a
//! new point is normal to the front a small fraction of the tolerance; near
//! a region of attraction's boundary the backward flow contracts normal to
//! it, so such errors do not grow (ARCHITECTURE.md, "error bound").
//!
//! Three things keep the work bounded on strongly damped converters:
//!
//! * **The band.** Only post-clearing states with ω in the reachable band
//!   matter. Beyond it (by more than a margin) the tolerance grows with the
//!   distance, and a run of such points becomes a *family*: its polyline is
//!   kept as it was when it left, and a point needed later (when the run
//!   swings back into the band) is interpolated on that kept polyline and
//!   integrated from the family's time, not guessed from coarse neighbours.
//! * **Adaptive intervals.** The interval shrinks where the front stretches
//!   fast (an interval that stretched a resolved segment past
//!   [`REDO_STRETCH`] tolerances is redone shorter) and grows where it does
//!   not.
//! * **Convergence in the settling phase.** After the ramp the system is
//!   autonomous; once the in-band front stops moving (checked every
//!   [`CHECK_EVERY_S`]), more backward time only adds stretch, so the rest of
//!   the settling time is skipped. If a point that was beyond the band at the
//!   skip ends up in it, the skip could have mattered: the TLRoA is traced
//!   again with a wider margin, the last time without skipping.

use super::{Metric, TlroaOptions, TraceStats};
use crate::integration::{integrate_many, runs_at, Lanes, Run};
use crate::lyapunov::QuadraticLyapunov;
use crate::model::{PlanarSystem, Vec2};
use crate::Error;
use std::cell::Cell;
use std::f64::consts::TAU;
use std::hash::{BuildHasherDefault, Hasher};
use std::rc::Rc;

/// Longest backward interval between refinements [s].
const MAX_INTERVAL_S: f64 = 0.05;
/// Shortest interval [s]; below it the stretch is accepted as it is.
const MIN_INTERVAL_S: f64 = 1e-5;
/// Stretch of the longest resolved segment per interval that the interval
/// length is adapted to.
const TARGET_STRETCH: f64 = 1.6;
/// A resolved segment longer than this many tolerances after an interval:
/// the interval is redone shorter (interpolating across it would guess).
const REDO_STRETCH: f64 = 3.0;
/// Beyond the band by more than this (scaled units), points are far.
const NEAR_MARGIN: f64 = 0.25;
/// Far points' tolerance grows by this much per unit of distance. (0.25
/// until 2026-12-17: 1.0 takes 17–42 % fewer vector-field evaluations on
/// five of the nine benchmark sets, the in-band boundaries within 0.05 ε
/// and every window edge of the presets the same; the points that matter
/// come back from far out through their families' kept polylines.)
const FAR_TOL_SLOPE: f64 = 1.0;
/// Segments farther beyond the band than this many band heights (and at
/// least [`FREEZE_MIN`] scaled units) are no longer refined: the backward
/// flow carries them outwards, and their count would grow as e^(σt).
const FREEZE_BANDS: f64 = 1.0;
const FREEZE_MIN: f64 = 4.0;
/// Far family points closer than this fraction of the local tolerance to
/// their neighbours' chord are dropped.
const THIN_FRACTION: f64 = 0.2;
/// Crowded points near the band: the longest chord dropped points may sit
/// under, and how close to it they must lie, as fractions of the tolerance.
const CROWDED_CHORD: f64 = 0.25;
const CROWDED_DEVIATION: f64 = 1e-3;
/// Fewest consecutive far points that form a family.
const MIN_FAMILY: usize = 3;
/// Settling-phase convergence check period [s], the fewest earlier
/// checks' fronts a skip is judged on, and the most kept.
const CHECK_EVERY_S: f64 = 0.05;
const CONVERGED_CHECKS: usize = 3;
const KEPT_FRONTS: usize = 8;
/// Convergence threshold as a fraction of the tolerance.
const CONVERGED_FRACTION: f64 = 0.05;
/// ... and as a fraction of the in-band front's extent.
const STILL_RELATIVE: f64 = 2e-3;
/// Traces with a wider margin after a skip that may have mattered.
const NEAR_RETRIES: usize = 2;
/// After a skip that mattered, the compared region reaches this many times
/// as far beyond the band as the farthest point that mattered.
const SKIP_REACH_FACTOR: f64 = 1.5;
/// Near the band, a segment up to this many tolerances long is not split
/// while the front is straight over it (its Catmull–Rom midpoint within
/// [`STRAIGHT_BEND`] tolerances of the chord's): the points are integrated,
/// and at t = 0 such segments are split on the curve to the tolerance.
const SPARSE_CHORD: f64 = 2.0;
const STRAIGHT_BEND: f64 = 0.05;
/// Neighbours on each side of a point in the compared region whose exact
/// place matters (Catmull–Rom reads two on each side).
const ACCURATE_REACH: usize = 2;
/// A point integrated from a family's kept polyline is trusted wherever it
/// lands while the integration error amplified by the stretch since then
/// stays below this fraction of the tolerance ([`Tracer::family_conditioned`]).
/// Beyond, it is trusted near the segment it splits only.
const FAMILY_CONDITION: f64 = 0.1;
/// The band is covered when, at every point of the front in the compared
/// region, both sides this many tolerances off along the normal are inside
/// the region on the cylinder at least half as deep ([`Tracer::band_covered`]).
const COVER_OFFSET: f64 = 0.25;
/// Points of the initial set's boundary where V̇ < 0 is checked.
const ELLIPSE_VDOT_SAMPLES: usize = 256;
/// Refinement passes per interval before giving up.
const MAX_PASSES: usize = 48;

/// A run of far points as it was when it left the band: state deviations
/// at time `t_s` (retimed when the settling phase is skipped).
#[derive(Debug)]
struct Family {
    t_s: Cell<f64>,
    ys: Vec<Vec2>,
    /// Its points' next step sizes then: the first step of a point taken
    /// from the polyline.
    hs: Vec<Option<f64>>,
}

/// One point of the front: state deviation from the final equilibrium,
/// the integrator's last step, its family and place in it, and whether it
/// was far when the settling phase was skipped.
/// (`Default`: a slot about to be overwritten, in-place insertion.)
#[derive(Debug, Clone, Default)]
struct Point {
    y: Vec2,
    /// `y` in scaled plane coordinates at the current time (kept with `y`:
    /// every pass over the front reads it).
    q: Vec2,
    h: Option<f64>,
    /// The integrator's own run ahead of `y` (its steps do not end at the
    /// intervals' ends); `None` when `y` was just placed. (Boxed: the
    /// points are moved about on every insertion, and the run is two
    /// thirds of a point.)
    run: Option<Box<Run<2>>>,
    fam: Option<(Rc<Family>, f64)>,
    /// How far beyond the compared region it was when the settling phase
    /// was skipped (0: inside it, or no skip).
    far_at_skip: f64,
    /// Placed by interpolation on the current far curve of its family, not
    /// integrated from the family's kept polyline: recomputed from there
    /// (at its parameter) before it is used near the band.
    guessed: bool,
}

/// The front at a settling-phase skip and its families' times then, to
/// resume from should the skip matter.
struct AtSkip {
    t: f64,
    front: Vec<Point>,
    families: Vec<(Rc<Family>, f64)>,
}

/// The reachable ω band in scaled units and the tolerance that goes with it.
#[derive(Debug, Clone, Copy)]
struct Band {
    lo: f64,
    hi: f64,
    margin: f64,
    /// Beyond the band by at most this, the front must be still before the
    /// settling phase is skipped (at least the margin).
    compare: f64,
    tol: f64,
    /// Beyond the band by more than this, segments are not refined.
    freeze: f64,
}

impl Band {
    /// Scaled distance of a (scaled) plane point beyond the band, 0 inside.
    #[inline]
    fn excess(&self, p: &Vec2) -> f64 {
        (self.lo - p[1]).max(p[1] - self.hi).max(0.0)
    }
    /// Tolerance for a segment whose nearer end is `d` beyond the band.
    #[inline]
    fn tol_at(&self, d: f64) -> f64 {
        if d <= self.margin {
            self.tol
        } else {
            self.tol.max(FAR_TOL_SLOPE * (d - self.margin))
        }
    }
    #[inline]
    fn far(&self, d: f64) -> bool {
        d > self.margin
    }
}

struct Tracer<'a, S: PlanarSystem + ?Sized> {
    sys: &'a S,
    opts: &'a TlroaOptions,
    metric: Metric,
    x_eq: Vec2,
    band: Band,
    /// Counted as it goes (`work` too: the cap is checked against it, and
    /// it is the statistics' however the trace ends).
    stats: TraceStats,
    /// Vector-field evaluations (what the time goes into).
    rhs: Cell<usize>,
    /// Where the trace starts (the end of the settling time) [s].
    t_end: f64,
}

/// Outcome of one trace: the curve at t = 0 (plane units) or a retry.
enum Trace {
    Done(Vec<Vec2>),
    /// ... how far beyond the band the farthest point that mattered was.
    SkipMattered(f64),
}

/// The closed boundary curve at t = 0 in plane coordinates, and statistics.
pub(super) fn trace<S: PlanarSystem + ?Sized>(
    sys: &S,
    lyap: &QuadraticLyapunov,
    opts: &TlroaOptions,
    t_end: f64,
) -> Result<(Vec<Vec2>, TraceStats), Error> {
    let metric = opts.metric;
    let x_eq = sys.from_plane(t_end, &sys.equilibrium_plane());
    let (lo, hi) = match opts.band_x2 {
        Some((lo, hi)) => (lo / metric.x2_scale, hi / metric.x2_scale),
        None => (f64::NEG_INFINITY, f64::INFINITY),
    };
    let mut stats = TraceStats::default();
    let mut compare = NEAR_MARGIN;
    for attempt in 0..=NEAR_RETRIES {
        let margin = NEAR_MARGIN * 3f64.powi(attempt as i32);
        compare = compare.max(margin);
        let band = Band {
            lo,
            hi,
            margin,
            compare,
            tol: opts.boundary_tol,
            freeze: if hi - lo < f64::INFINITY {
                (FREEZE_BANDS * (hi - lo)).max(FREEZE_MIN)
            } else {
                f64::INFINITY
            },
        };
        let mut tr = Tracer {
            sys,
            opts,
            metric,
            x_eq,
            band,
            stats: TraceStats {
                convergence_retries: attempt,
                // Retries add to the work of the tries before.
                work: stats.work,
                rhs_family_splits: stats.rhs_family_splits,
                ..TraceStats::default()
            },
            rhs: Cell::new(stats.rhs_evaluations),
            t_end,
        };
        let allow_skip = attempt < NEAR_RETRIES;
        let out = tr.run(lyap, allow_skip)?;
        stats = tr.stats;
        stats.rhs_evaluations = tr.rhs.get();
        match out {
            Trace::Done(curve) => return Ok((curve, stats)),
            // Compare, next time, as far out as the farthest point that
            // the ramp carried into the band, and a half more.
            Trace::SkipMattered(d) => compare = compare.max(SKIP_REACH_FACTOR * d),
        }
    }
    unreachable!("the last attempt does not skip")
}

impl<S: PlanarSystem + ?Sized> Tracer<'_, S> {
    #[inline]
    fn scaled(&self, t: f64, y: &Vec2) -> Vec2 {
        self.metric.scale(&self.sys.to_plane(t, &(y + self.x_eq)))
    }

    /// Carry the points from `t` back to `t_b` (no breakpoint strictly
    /// between), four abreast, each on its own run, started afresh where it
    /// has none or its run ended at a breakpoint.
    fn advance_points(&self, pts: &mut [Point], t: f64, t_b: f64) -> Result<(), Error> {
        let bps = self.sys.breakpoints();
        let lo = bps
            .iter()
            .copied()
            .filter(|&b| b <= t_b)
            .fold(0.0, f64::max);
        let hi = bps
            .iter()
            .copied()
            .filter(|&b| b >= t)
            .fold(self.t_end, f64::min);
        let f = |t: f64, y: &Vec2| {
            self.rhs.set(self.rhs.get() + 1);
            self.sys.derivative(t, &(y + self.x_eq))
        };
        let tol = &self.opts.integration;
        for p in pts.iter_mut() {
            if !p.run.as_ref().is_some_and(|r| r.stop() == lo) {
                let run = Run::start(f, t, p.y, lo, hi, p.h, tol);
                match &mut p.run {
                    Some(b) => **b = run,
                    None => p.run = Some(Box::new(run)),
                }
            }
        }
        let (e0, e1) = (Lanes::splat(self.x_eq[0]), Lanes::splat(self.x_eq[1]));
        let g = |t: Lanes, y: [Lanes; 2]| self.sys.derivative_lanes(t, [y[0] + e0, y[1] + e1]);
        let mut runs: Vec<&mut Run<2>> = pts
            .iter_mut()
            .map(|p| &mut **p.run.as_mut().expect("started above"))
            .collect();
        let (ys, evaluations) = runs_at(g, &mut runs, t_b, tol)?;
        self.rhs.set(self.rhs.get() + evaluations);
        for (p, y) in pts.iter_mut().zip(ys) {
            p.y = y;
            p.h = p.run.as_ref().map(|r| r.step_size());
            p.q = self.scaled(t_b, &p.y);
        }
        Ok(())
    }

    fn run(&mut self, lyap: &QuadraticLyapunov, mut allow_skip: bool) -> Result<Trace, Error> {
        let t_end = self.t_end;
        let n0 = self.opts.initial_samples.max(8);
        // The ellipse itself, resolved exactly (its points are exact).
        let mut pts = self.refine_ellipse(lyap, n0)?;
        let ramp_end = self
            .sys
            .breakpoints()
            .last()
            .copied()
            .unwrap_or(0.0)
            .max(0.0);
        let mut t = t_end;
        let mut dt = MAX_INTERVAL_S;
        let mut next_check = t_end - CHECK_EVERY_S;
        let mut fronts: std::collections::VecDeque<(f64, NearFront)> =
            std::collections::VecDeque::new();
        // The front as it was at the skip (none: nothing skipped), with its
        // families' times then:
        // should the skip turn out to matter, the trace resumes from there
        // without skipping when the rest of the settling time is shorter
        // than what was traced before it (cheaper than a trace from the
        // start with a wider margin).
        let mut at_skip: Option<AtSkip> = None;
        // The initial set is forward invariant under the final dynamics
        // (V̇ < 0 on its boundary): the region then only grows with the
        // settling time, which the covered band's skip relies on.
        let invariant = self.opts.skip_when_covered
            && (0..ELLIPSE_VDOT_SAMPLES).all(|k| {
                let th = TAU * k as f64 / ELLIPSE_VDOT_SAMPLES as f64;
                lyap.derivative(self.sys, &lyap.level_point(self.opts.level, th)) < 0.0
            });
        let mut before: Vec<(Vec2, Vec2, Option<f64>)> = Vec::new();
        let mut runs_before: Vec<Option<Run<2>>> = Vec::new();
        loop {
            while t > 0.0 {
                let mut t_b = (t - dt).max(0.0);
                if let Some(&b) = self
                    .sys
                    .breakpoints()
                    .iter()
                    .rev()
                    .find(|&&b| b < t && b > t_b)
                {
                    t_b = b;
                }
                // Where the points and their runs were, to redo the
                // interval from. (A clone of the whole front each interval
                // and a new vector per insertion pass were together ~20 %
                // of a `paper-table1` trace: copies and the page faults of
                // fresh memory.)
                before.clear();
                before.extend(pts.iter().map(|p| (p.y, p.q, p.h)));
                runs_before.clear();
                runs_before.extend(pts.iter().map(|p| p.run.as_deref().copied()));
                self.advance_points(&mut pts, t, t_b)?;
                self.stats.work += pts.len();
                // The longest resolved segment, in tolerances, after the interval.
                let stretch = self.worst_resolved(&before, &pts);
                if stretch > REDO_STRETCH && t - t_b > MIN_INTERVAL_S {
                    for ((p, &(y, q, h)), run) in pts.iter_mut().zip(&before).zip(&runs_before) {
                        (p.y, p.q, p.h) = (y, q, h);
                        match (&mut p.run, run) {
                            (Some(b), Some(r)) => **b = *r,
                            (slot, r) => *slot = r.map(Box::new),
                        }
                    }
                    self.stats.redone += 1;
                    dt = (t - t_b) * (0.9 * REDO_STRETCH.ln() / stretch.ln()).clamp(0.1, 0.5);
                    continue;
                }
                self.stats.intervals += 1;
                if (t > ramp_end) && at_skip.is_none() {
                    self.stats.settle_integrated_s += t - t_b;
                }
                dt = if stretch > 1.0 {
                    (t - t_b) * (TARGET_STRETCH.ln() / stretch.ln()).clamp(0.5, 1.5)
                } else {
                    (t - t_b) * 1.5
                }
                .clamp(MIN_INTERVAL_S, MAX_INTERVAL_S);
                t = t_b;
                self.refine(&mut pts, t, t == 0.0)?;
                self.make_families(&mut pts, t);
                self.thin(&mut pts);
                self.coarsen(&mut pts);
                self.stats.points_max = self.stats.points_max.max(pts.len());
                if log::log_enabled!(log::Level::Trace) {
                    let near = pts
                        .iter()
                        .filter(|p| !self.band.far(self.band.excess(&p.q)))
                        .count();
                    log::trace!(
                    "t {t:.4} s, next interval {dt:.5} s: {} points ({near} near the band), work {}",
                    pts.len(),
                    self.stats.work
                );
                }
                self.check_caps(pts.len(), t)?;
                // Settling phase: skip the rest once the in-band front is still.
                if allow_skip
                    && at_skip.is_none()
                    && t > ramp_end + CHECK_EVERY_S
                    && t <= next_check
                {
                    // How far the in-band front moved, as a set (Hausdorff,
                    // against a finely interpolated copy of the other front).
                    // Not the normal speed f·n: where the flow runs fast along
                    // the front (hundreds of units/s at high ω) a chord's
                    // tangent error alone makes f·n look far from zero.
                    let front = NearFront::new(self, &pts);
                    next_check = t - CHECK_EVERY_S;
                    let remaining = t - ramp_end;
                    let allowed =
                        (CONVERGED_FRACTION * self.band.tol).min(STILL_RELATIVE * front.extent);
                    // Still if, at its pace over a span of earlier checks, the
                    // front would move less than `allowed` in the skipped time:
                    // over the longest span kept (the points' integration
                    // error, which does not add up, then weighs little) or a
                    // shorter one (a transient has just left the band).
                    let n = fronts.len();
                    let mut still = n >= CONVERGED_CHECKS
                        && [CONVERGED_CHECKS, (CONVERGED_CHECKS + n) / 2, n]
                            .iter()
                            .any(|&back| {
                                let (t_old, old) = &fronts[n - back];
                                front.within(old, allowed * (t_old - t) / remaining)
                            });
                    // Or the front covers the band (as good as still for
                    // what the band holds).
                    if !still && invariant && self.band_covered(&pts) {
                        self.stats.covered_skips += 1;
                        still = true;
                    }
                    log::trace!(
                        "t {t:.3} s: {} points, in-band front still: {still}",
                        pts.len()
                    );
                    if fronts.len() == KEPT_FRONTS {
                        fronts.pop_front();
                    }
                    fronts.push_back((t, front));
                    if still {
                        // Autonomous after the ramp: the front at backward time
                        // t_end − t is, in the band, the front at the ramp's end.
                        let shift = t - ramp_end;
                        // Each family once, with its time before the shift.
                        let mut seen = std::collections::HashSet::new();
                        let families: Vec<(Rc<Family>, f64)> = pts
                            .iter()
                            .filter_map(|p| p.fam.as_ref())
                            .filter(|(f, _)| seen.insert(Rc::as_ptr(f)))
                            .map(|(f, _)| (f.clone(), f.t_s.get()))
                            .collect();
                        for (f, t_s) in &families {
                            f.t_s.set(t_s - shift);
                        }
                        at_skip = Some(AtSkip {
                            t,
                            front: pts.clone(),
                            families,
                        });
                        for p in pts.iter_mut() {
                            // Its run is ahead in time that is now skipped.
                            p.run = None;
                            // (The plane is the same at ramp_end: the inputs
                            // are final there.)
                            let d = self.band.excess(&p.q);
                            p.far_at_skip = if d > self.band.compare { d } else { 0.0 };
                        }
                        t = ramp_end;
                        dt = MAX_INTERVAL_S;
                    }
                }
            }
            // To the tolerance everywhere near the band at t = 0 (already so
            // unless the settling phase was skipped straight to t = 0).
            self.refine(&mut pts, 0.0, true)?;
            log::debug!("front tracking: {:?}", self.stats);
            let curve: Vec<Vec2> = pts
                .iter()
                .map(|p| self.sys.to_plane(0.0, &(p.y + self.x_eq)))
                .collect();
            if at_skip.is_some() {
                let tol = self.band.tol;
                let mattered = pts
                    .iter()
                    .zip(&curve)
                    .filter(|(p, c)| {
                        p.far_at_skip > 0.0 && self.band.excess(&self.metric.scale(c)) < tol
                    })
                    .map(|(p, _)| p.far_at_skip)
                    .fold(0.0f64, f64::max);
                if mattered > 0.0 {
                    match at_skip.take() {
                        Some(AtSkip {
                            t: t_skip,
                            front,
                            families,
                        }) if t_skip - ramp_end < t_end - t_skip => {
                            log::debug!(
                            "front tracking: the skip at t = {t_skip:.3} s mattered; resumed there"
                        );
                            for (f, t_s) in families {
                                f.t_s.set(t_s);
                            }
                            (t, pts, allow_skip) = (t_skip, front, false);
                            dt = MAX_INTERVAL_S;
                            continue;
                        }
                        _ => return Ok(Trace::SkipMattered(mattered)),
                    }
                }
            }
            return Ok(Trace::Done(curve));
        }
    }

    /// The ellipse at `t_end`, halved in θ until every segment is within
    /// the tolerance (exact points: the ellipse is known in closed form).
    fn refine_ellipse(&mut self, lyap: &QuadraticLyapunov, n0: usize) -> Result<Vec<Point>, Error> {
        let t_end = self.t_end;
        let at = |theta: f64| {
            let p = lyap.level_point(self.opts.level, theta);
            self.sys.from_plane(t_end, &p) - self.x_eq
        };
        let mut thetas: Vec<f64> = (0..n0).map(|k| TAU * k as f64 / n0 as f64).collect();
        loop {
            let n = thetas.len();
            let ys: Vec<Vec2> = thetas.iter().map(|&th| at(th)).collect();
            let mut next = Vec::with_capacity(2 * n);
            for i in 0..n {
                next.push(thetas[i]);
                let j = (i + 1) % n;
                let d = self.metric.distance(
                    &self.sys.to_plane(t_end, &(ys[i] + self.x_eq)),
                    &self.sys.to_plane(t_end, &(ys[j] + self.x_eq)),
                );
                if d > self.band.tol {
                    let tj = if j == 0 { TAU } else { thetas[j] };
                    next.push(0.5 * (thetas[i] + tj));
                }
            }
            if next.len() == n {
                self.stats.points_created += n;
                return Ok(ys
                    .into_iter()
                    .map(|y| Point {
                        y,
                        q: self.scaled(t_end, &y),
                        h: None,
                        run: None,
                        fam: None,
                        far_at_skip: 0.0,
                        guessed: false,
                    })
                    .collect());
            }
            thetas = next;
            self.check_caps(thetas.len(), t_end)?;
        }
    }

    /// Longest segment between two non-family points near the band, in
    /// units of its tolerance.
    /// (A sparse segment, longer than the tolerance before the interval,
    /// counts in units of its length then: its stretch.)
    /// (`before`: each point's place, scaled place and step before it.)
    fn worst_resolved(&self, before: &[(Vec2, Vec2, Option<f64>)], pts: &[Point]) -> f64 {
        let n = pts.len();
        let plane: Vec<Vec2> = pts.iter().map(|p| p.q).collect();
        let was: Vec<Vec2> = before.iter().map(|b| b.1).collect();
        let mut worst = 0.0f64;
        for i in 0..n {
            let j = (i + 1) % n;
            if pts[i].fam.is_some() && pts[j].fam.is_some() {
                continue;
            }
            let d = self.band.excess(&plane[i]).min(self.band.excess(&plane[j]));
            if self.band.far(d) {
                continue;
            }
            let unit = self.band.tol_at(d).max((was[i] - was[j]).norm());
            worst = worst.max((plane[i] - plane[j]).norm() / unit);
        }
        worst
    }

    /// Which points need an honest place at `t`: those within
    /// [`ACCURATE_REACH`] points of one in the compared region (the margin,
    /// or wider after a retry: the convergence test reads them).
    fn needs_honest(&self, excess: &[f64]) -> Vec<bool> {
        let n = excess.len();
        let mut need = vec![false; n];
        // (Indices wrapped by a compare, not `%`: the division was 5–8 % of
        // a trace.)
        for i in (0..n).filter(|&i| excess[i] <= self.band.compare) {
            let mut k = (i + n - ACCURATE_REACH % n) % n;
            for _ in 0..(2 * ACCURATE_REACH + 1).min(n) {
                if k >= n {
                    k -= n;
                }
                need[k] = true;
                k += 1;
            }
        }
        need
    }

    /// The points at parameters `s` of families `f`, integrated from the
    /// families' kept polylines to `t` (four abreast).
    fn integrate_from_families(
        &mut self,
        wanted: &[(Rc<Family>, f64)],
        t: f64,
    ) -> Result<Vec<(Vec2, f64)>, Error> {
        if wanted.is_empty() {
            return Ok(Vec::new());
        }
        let r0 = self.rhs.get();
        let jobs: Vec<(f64, Vec2, Option<f64>)> = wanted
            .iter()
            .map(|(f, s)| {
                let n = f.hs.len();
                let (a, b) = (
                    (s.floor() as usize).min(n - 1),
                    (s.ceil() as usize).min(n - 1),
                );
                (
                    f.t_s.get(),
                    on_polyline(&f.ys, *s),
                    min_step(f.hs[a], f.hs[b]),
                )
            })
            .collect();
        let f = |t: f64, y: &Vec2| {
            self.rhs.set(self.rhs.get() + 1);
            self.sys.derivative(t, &(y + self.x_eq))
        };
        let (e0, e1) = (Lanes::splat(self.x_eq[0]), Lanes::splat(self.x_eq[1]));
        let g = |t: Lanes, y: [Lanes; 2]| self.sys.derivative_lanes(t, [y[0] + e0, y[1] + e1]);
        let (out, evaluations) = integrate_many(
            f,
            g,
            &jobs,
            t,
            self.sys.breakpoints(),
            &self.opts.integration,
        )?;
        self.rhs.set(self.rhs.get() + evaluations);
        self.stats.rhs_family_splits += self.rhs.get() - r0;
        self.stats.family_splits += wanted.len();
        for (t_s, _, _) in &jobs {
            self.stats.work += ((t_s - t) / MAX_INTERVAL_S).ceil() as usize + 1;
        }
        Ok(out)
    }

    /// The family a new point between `i` and `i + 1` would be taken from,
    /// and the two ends' parameters in it: both in the same family, at
    /// distinct parameters (the new point's is their midpoint).
    fn family_split_of(pts: &[Point], i: usize) -> Option<(&Rc<Family>, f64, f64)> {
        let j = (i + 1) % pts.len();
        match (&pts[i].fam, &pts[j].fam) {
            (Some((fa, sa)), Some((fb, sb))) if Rc::ptr_eq(fa, fb) && (sb - sa).abs() > 1e-9 => {
                Some((fa, *sa, *sb))
            }
            _ => None,
        }
    }

    /// Guessed points that now need an honest place get it from their
    /// family's kept polyline.
    /// Returns the indices of the points that moved.
    /// (`need`: [`Self::needs_honest`] of the points as they are.)
    fn settle_guessed(
        &mut self,
        pts: &mut [Point],
        need: &[bool],
        t: f64,
    ) -> Result<Vec<usize>, Error> {
        if !pts.iter().any(|p| p.guessed) {
            return Ok(Vec::new());
        }
        let moved: Vec<usize> = (0..pts.len())
            .filter(|&k| pts[k].guessed && need[k])
            .collect();
        let wanted: Vec<(Rc<Family>, f64)> = moved
            .iter()
            .map(|&k| {
                pts[k]
                    .fam
                    .clone()
                    .expect("guessed points belong to a family")
            })
            .collect();
        for (&k, (y, h)) in moved.iter().zip(self.integrate_from_families(&wanted, t)?) {
            let p = &mut pts[k];
            (p.y, p.h) = (y, Some(h));
            p.q = self.scaled(t, &p.y);
            p.run = None;
            p.guessed = false;
        }
        Ok(moved)
    }

    /// Insert points until every segment is within its tolerance at `t`.
    /// Near the band, straight segments up to [`SPARSE_CHORD`] tolerances
    /// are left as they are unless `dense` (at t = 0).
    /// Only segments whose four points changed since a pass are looked at
    /// again (whether a segment is split depends on them alone).
    fn refine(&mut self, pts: &mut Vec<Point>, t: f64, dense: bool) -> Result<(), Error> {
        // The segment starting at each point needs a look.
        let mut look = vec![true; pts.len()];
        for _ in 0..MAX_PASSES {
            // Guesses now near the band (or next to it) first get their
            // honest place.
            let n = pts.len();
            let mut excess: Vec<f64> = pts.iter().map(|p| self.band.excess(&p.q)).collect();
            let mut need = self.needs_honest(&excess);
            let settled = self.settle_guessed(pts, &need, t)?;
            for &k in &settled {
                // The segments whose four points hold k.
                for d in [n - 2, n - 1, 0, 1] {
                    look[(k + d) % n] = true;
                }
                excess[k] = self.band.excess(&pts[k].q);
            }
            if !settled.is_empty() {
                need = self.needs_honest(&excess);
            }
            let plane: Vec<Vec2> = pts.iter().map(|p| p.q).collect();
            let mut wanted: Vec<(usize, bool)> = Vec::new();
            for i in (0..n).filter(|&i| look[i]) {
                let j = (i + 1) % n;
                let tol = self.band.tol_at(excess[i].min(excess[j]));
                // Both ends far out on the same side: left unresolved (it
                // is split from its family if it ever swings back).
                let frozen = excess[i].min(excess[j]) > self.band.freeze
                    && (plane[i][1] > self.band.hi) == (plane[j][1] > self.band.hi);
                let d = (plane[i] - plane[j]).norm();
                let split = !frozen
                    && d > tol
                    && (dense
                        || tol > self.band.tol
                        || d > SPARSE_CHORD * tol
                        || self.bend(&plane, i) > STRAIGHT_BEND * tol);
                if split {
                    // Honest between honest points only: a guess is not where
                    // its parameter on the kept polyline would put it.
                    let honest = (need[i] || need[j]) && !pts[i].guessed && !pts[j].guessed;
                    wanted.push((i, honest));
                }
            }
            // The honest splits of families, integrated four abreast first.
            let from: Vec<(usize, (Rc<Family>, f64))> = wanted
                .iter()
                .filter(|(_, honest)| *honest)
                .filter_map(|&(i, _)| {
                    Self::family_split_of(pts, i)
                        .map(|(f, sa, sb)| (i, (f.clone(), 0.5 * (sa + sb))))
                })
                .collect();
            let fams: Vec<(Rc<Family>, f64)> = from.iter().map(|(_, fs)| fs.clone()).collect();
            let mut integrated = from
                .iter()
                .map(|(i, _)| *i)
                .zip(self.integrate_from_families(&fams, t)?)
                .peekable();
            let mut splits: Vec<(usize, Point)> = Vec::with_capacity(wanted.len());
            for (i, honest) in wanted {
                let landed = integrated.next_if(|(k, _)| *k == i).map(|(_, yh)| yh);
                splits.push((i, self.split(pts, &plane, i, t, honest, landed)));
            }
            if splits.is_empty() {
                return Ok(());
            }
            let inserted = splits.len();
            let m = n + inserted;
            let mut next_look = vec![false; m];
            // The new points go in place, from the back: the points before
            // the first split do not move, and no fresh memory is touched.
            let first = splits[0].0;
            pts.resize_with(m, Point::default);
            let mut dst = m;
            let mut splits = splits.into_iter().rev().peekable();
            for i in (first..n).rev() {
                if let Some((_, q)) = splits.next_if(|(k, _)| *k == i) {
                    dst -= 1;
                    pts[dst] = q;
                    // Segments (i−1, i), (i, c), (c, j), (j, j+1) changed.
                    for d in [m - 2, m - 1, 0, 1] {
                        next_look[(dst + d) % m] = true;
                    }
                }
                dst -= 1;
                if dst != i {
                    pts.swap(dst, i);
                }
            }
            debug_assert_eq!(dst, first);
            look = next_look;
            self.stats.points_created += inserted;
            self.check_caps(pts.len(), t)?;
        }
        Err(Error::Boundary(format!(
            "front tracking: a segment could not be resolved to {} in {MAX_PASSES} halvings at t = {t:.4} s",
            self.band.tol
        )))
    }

    /// How far the front bends away from the chord `i`–`i + 1`: the
    /// distance of its Catmull–Rom midpoint from the chord's line (normal
    /// to it: with unequal neighbouring chords the midpoint also slides
    /// along a straight front, and that is no bend).
    fn bend(&self, plane: &[Vec2], i: usize) -> f64 {
        let n = plane.len();
        let k = |d: isize| plane[(i as isize + d).rem_euclid(n as isize) as usize];
        let quad = [k(-1), k(0), k(1), k(2)];
        let (a, b) = (quad[1], quad[2]);
        let m = centripetal_mid(quad, quad) - a;
        let c = b - a;
        (m[0] * c[1] - m[1] * c[0]).abs() / c.norm().max(1e-300)
    }

    /// A new point between `i` and `i + 1`: on the kept polyline of their
    /// family when both belong to the same one (unless it scattered: see
    /// [`Self::family_conditioned`]), else on the current curve.
    /// Far from the band (`honest` false) a family's new point is placed on
    /// the current curve too, and only marked as guessed: integrating it
    /// from the family's time was 40–60 % of the vector-field evaluations
    /// on draws of the space (most of those points were thinned away again
    /// as the run moved out), and it is put on the kept polyline should it
    /// ever come back near the band ([`Self::settle_guessed`]).
    fn split(
        &mut self,
        pts: &[Point],
        plane: &[Vec2],
        i: usize,
        t: f64,
        honest: bool,
        landed: Option<(Vec2, f64)>,
    ) -> Point {
        let n = pts.len();
        let j = (i + 1) % n;
        let far_at_skip = pts[i].far_at_skip.min(pts[j].far_at_skip);
        let mut fam = None;
        if let Some((fa, sa, sb)) = Self::family_split_of(pts, i) {
            let s = 0.5 * (sa + sb);
            if let (true, Some((y, h))) = (honest, landed) {
                let q = self.scaled(t, &y);
                let chord = (plane[i] - plane[j]).norm();
                // (The landing, a distance, is cheaper to check first.)
                if super::index::point_segment_distance(q, plane[i], plane[j]) <= chord
                    || self.family_conditioned(fa, sa, sb, plane[i], plane[j])
                {
                    return Point {
                        y,
                        q,
                        h: Some(h),
                        run: None,
                        fam: Some((fa.clone(), s)),
                        far_at_skip,
                        guessed: false,
                    };
                }
                // Scattered: a piece of the family straddling the
                // stable manifold of a saddle, stretched 10⁹ times
                // since it was kept, put its points anywhere along
                // the front, and the halvings never resolved (seed 7
                // draw 2 of the space: 200,000 points in one
                // interval). The current curve is the better source.
                self.stats.family_scattered += 1;
            } else {
                fam = Some((fa.clone(), s));
            }
        }
        let k = |d: isize| (i as isize + d).rem_euclid(n as isize) as usize;
        let idx = [k(-1), i, j, k(2)];
        let y = centripetal_mid(
            [pts[idx[0]].y, pts[idx[1]].y, pts[idx[2]].y, pts[idx[3]].y],
            [plane[idx[0]], plane[idx[1]], plane[idx[2]], plane[idx[3]]],
        );
        let h = min_step(pts[i].h, pts[j].h);
        // (A guess that lands near the band gets its honest place at the
        // next pass.)
        let guessed = fam.is_some();
        Point {
            y,
            q: self.scaled(t, &y),
            h,
            run: None,
            fam,
            far_at_skip,
            guessed,
        }
    }

    /// Whether the family's kept polyline is still a sound source for a
    /// point between parameters `sa` and `sb`, now at `qa`, `qb` (scaled):
    /// the integration error (≈ rtol) is amplified by the stretch of that
    /// piece since the family was kept, and while that stays below
    /// [`FAMILY_CONDITION`] of the tolerance the point is trusted wherever it
    /// lands. Beyond, a point that lands farther from the segment than its
    /// length has scattered ([`Tracer::split`]).
    fn family_conditioned(&self, f: &Family, sa: f64, sb: f64, qa: Vec2, qb: Vec2) -> bool {
        let t_s = f.t_s.get();
        let was =
            self.scaled(t_s, &on_polyline(&f.ys, sa)) - self.scaled(t_s, &on_polyline(&f.ys, sb));
        let stretch = (qa - qb).norm() / was.norm();
        stretch <= FAMILY_CONDITION * self.band.tol / self.opts.integration.rtol
    }

    /// Whether every point of the front in the compared region lies, but
    /// for a gap narrower than half [`COVER_OFFSET`] tolerances, inside the
    /// region on the cylinder: both sides of it are then inside some period
    /// copy of the region (the copies never overlap, so what lies between
    /// them and the point is such a gap: the thickened stable manifold of a
    /// saddle, thinning as the backward time grows). With a forward-invariant
    /// initial set the region only grows in the settling phase, so it holds
    /// the compared region for the rest of the settling time as well: the
    /// front now stands in for the front at the ramp's end, wrong by at most
    /// those gaps (states in them that would settle, inside the rest of the
    /// settling time, are reported unstable).
    fn band_covered(&self, pts: &[Point]) -> bool {
        let Some(period) = self.sys.period() else {
            return false;
        };
        let n = pts.len();
        let (lo, hi) = (self.band.lo, self.band.hi);
        let reach = self.band.compare + 4.0 * self.band.tol;
        if n < 3 || !(hi - lo + reach).is_finite() {
            return false;
        }
        // Another winding must be there to cover the front (a fold of the
        // region's own that does is rare, and missing it costs only time):
        // the compared region's front spans a period, or no index is built.
        let (x_lo, x_hi) = pts
            .iter()
            .filter(|p| self.band.excess(&p.q) <= self.band.compare)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p.q[0]), h.max(p.q[0]))
            });
        if !(x_hi - x_lo >= period) {
            return false;
        }
        let qs: Vec<Vec2> = pts.iter().map(|p| p.q).collect();
        let ccw = super::signed_area(&qs) > 0.0;
        let Ok(index) = super::index::BandIndex::near_only(
            qs.clone(),
            ccw,
            Some(period),
            (lo - reach, hi + reach),
        ) else {
            return false;
        };
        let o = COVER_OFFSET * self.band.tol;
        (0..n)
            .filter(|&i| self.band.excess(&qs[i]) <= self.band.compare)
            .all(|i| {
                let d = qs[if i + 1 == n { 0 } else { i + 1 }] - qs[if i == 0 { n - 1 } else { i - 1 }];
                let len = d.norm();
                len > 0.0
                    && [o, -o].iter().all(|&side| {
                        let q = qs[i] + Vec2::new(-d[1], d[0]) * (side / len);
                        matches!(index.lookup_graded(q), (super::index::Lookup::Known(sd), false) if sd >= 0.5 * o)
                    })
            })
    }

    /// Runs of far points that belong to no family become one.
    fn make_families(&mut self, pts: &mut [Point], t: f64) {
        let n = pts.len();
        let free_far: Vec<bool> = pts
            .iter()
            .map(|p| p.fam.is_none() && self.band.far(self.band.excess(&p.q)))
            .collect();
        // Start the scan at a point that is not free and far, so no run wraps.
        let Some(start) = (0..n).find(|&i| !free_far[i]) else {
            return;
        };
        let mut k = 0;
        while k < n {
            let i = (start + k) % n;
            if !free_far[i] {
                k += 1;
                continue;
            }
            let mut run = Vec::new();
            while k < n && free_far[(start + k) % n] {
                run.push((start + k) % n);
                k += 1;
            }
            if run.len() >= MIN_FAMILY {
                let fam = Rc::new(Family {
                    t_s: Cell::new(t),
                    ys: run.iter().map(|&r| pts[r].y).collect(),
                    hs: run.iter().map(|&r| pts[r].h).collect(),
                });
                for (s, &r) in run.iter().enumerate() {
                    pts[r].fam = Some((fam.clone(), s as f64));
                }
                self.stats.families += 1;
            }
        }
    }

    /// Far runs of one family are held sparse: a point whose neighbours'
    /// chord is within [`THIN_FRACTION`] of the local tolerance, and which
    /// lies that close to it, is dropped. It is not lost: should the run
    /// swing back, the points it needs are taken from the family's polyline.
    fn thin(&mut self, pts: &mut Vec<Point>) {
        let n = pts.len();
        let plane: Vec<Vec2> = pts.iter().map(|p| p.q).collect();
        let excess: Vec<f64> = plane.iter().map(|p| self.band.excess(p)).collect();
        let same_far = |a: usize, b: usize| match (&pts[a].fam, &pts[b].fam) {
            (Some((fa, _)), Some((fb, _))) => {
                Rc::ptr_eq(fa, fb) && self.band.far(excess[a]) && self.band.far(excess[b])
            }
            _ => false,
        };
        let mut keep = vec![true; n];
        let mut anchor = 0usize;
        for k in 1..n.saturating_sub(1) {
            if !(same_far(anchor, k) && same_far(k, k + 1)) {
                anchor = k;
                continue;
            }
            let tol = THIN_FRACTION * self.band.tol_at(excess[anchor].min(excess[k + 1]));
            let (a, b) = (plane[anchor], plane[k + 1]);
            if (b - a).norm() <= tol && super::index::point_segment_distance(plane[k], a, b) <= tol
            {
                keep[k] = false;
            } else {
                anchor = k;
            }
        }
        let before = pts.len();
        let mut it = keep.iter();
        pts.retain(|_| *it.next().unwrap());
        self.stats.points_thinned += before - pts.len();
    }

    /// Near the band, points that the flow has crowded together (it
    /// compresses the front along itself where it slows down, e.g. towards
    /// a saddle) are dropped while the chord over them stays within
    /// [`CROWDED_CHORD`] of the tolerance and each lies within
    /// [`CROWDED_DEVIATION`] of it, about the points' own integration
    /// error: should the front stretch there again, Catmull–Rom puts the
    /// point back as closely. Measured: 17 times the points the tolerance
    /// needs on a fast, overdamped PLL, all integrated every interval.
    fn coarsen(&mut self, pts: &mut Vec<Point>) {
        let n = pts.len();
        if n < 8 {
            return;
        }
        let plane: Vec<Vec2> = pts.iter().map(|p| p.q).collect();
        let near: Vec<bool> = plane
            .iter()
            .zip(pts.iter())
            .map(|(q, p)| p.far_at_skip == 0.0 && !self.band.far(self.band.excess(q)))
            .collect();
        let chord = CROWDED_CHORD * self.band.tol;
        let deviation = CROWDED_DEVIATION * self.band.tol;
        let mut keep = vec![true; n];
        let mut anchor = 0usize;
        for k in 1..n - 1 {
            let next = k + 1;
            let (a, b) = (plane[anchor], plane[next]);
            if near[anchor]
                && near[k]
                && near[next]
                && (b - a).norm() <= chord
                && super::index::point_segment_distance(plane[k], a, b) <= deviation
            {
                keep[k] = false;
            } else {
                anchor = k;
            }
        }
        let before = pts.len();
        let mut it = keep.iter();
        pts.retain(|_| *it.next().expect("one flag per point"));
        self.stats.points_coarsened += before - pts.len();
    }

    /// The caps, at time `t` of the trace: the error says how far back
    /// it got, which tells the user what settling time is affordable.
    fn check_caps(&self, points: usize, t: f64) -> Result<(), Error> {
        let over = if points > self.opts.max_samples {
            format!(
                "more than {} boundary points needed for tolerance {}",
                self.opts.max_samples, self.opts.boundary_tol
            )
        } else if self.stats.work > self.opts.max_work {
            format!(
                "more than {} point-intervals of backward integration for tolerance {}",
                self.opts.max_work, self.opts.boundary_tol
            )
        } else {
            return Ok(());
        };
        Err(Error::Boundary(format!(
            "{over}, {:.2} s into the {:.2} s traced back from the end of the settling time ({points} points)",
            self.t_end - t,
            self.t_end
        )))
    }
}

/// The front near the band at one instant, as a fine polyline (each
/// segment subdivided on its Catmull–Rom curve, so the chord's sagitta
/// does not pass for movement), bucketed for nearest-distance queries.
struct NearFront {
    /// Vertices inside the band and the compared region beyond it.
    inside: Vec<Vec2>,
    /// Fine segments within twice the compared region of the band.
    segs: Vec<(Vec2, Vec2)>,
    cell: f64,
    grid: CellMap,
    /// Diagonal of the compared vertices' bounding box.
    extent: f64,
}

/// A [`NearFront`]'s cells: keyed by two small integers, hashed by one
/// multiply (SipHash was most of the convergence checks' time).
type CellMap = std::collections::HashMap<(i64, i64), Vec<u32>, BuildHasherDefault<CellHasher>>;

#[derive(Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    #[inline]
    fn write_i64(&mut self, i: i64) {
        self.write_u64(i as u64);
    }
    #[inline]
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(26) ^ i).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
    #[inline]
    fn finish(&self) -> u64 {
        self.0 ^ (self.0 >> 29)
    }
}

/// ⌊x⌋ for |x| < 2⁶³ (`f64::floor` is a libm call without SSE4.1).
#[inline]
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x {
        i - 1
    } else {
        i
    }
}

/// Subdivisions of each segment of a [`NearFront`].
const FRONT_SUBDIVISIONS: usize = 4;
/// A [`NearFront`] query's limit is at most this many cells.
const NEAR_MAX_RINGS: f64 = 8.0;

impl NearFront {
    fn new<S: PlanarSystem + ?Sized>(tr: &Tracer<'_, S>, pts: &[Point]) -> NearFront {
        let n = pts.len();
        let plane: Vec<Vec2> = pts.iter().map(|p| p.q).collect();
        let excess: Vec<f64> = plane.iter().map(|p| tr.band.excess(p)).collect();
        // The band and beyond it the compared region: a point beyond that
        // at the skip that the ramp then carries into the band makes the
        // trace retry with the region widened to reach it.
        // x₁ folded onto [0, period), vertices and segments: on the cylinder
        // a front that winds onto a rotating periodic orbit adds windings
        // within a hair of the last ones, still as a set there, though it
        // grows without end in the unrolled plane.
        let period = tr.sys.period();
        let inside: Vec<Vec2> = (0..n)
            .filter(|&k| excess[k] <= tr.band.compare)
            .map(|k| super::index::fold(plane[k], period))
            .collect();
        let (mut lo, mut hi) = (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY));
        for p in &inside {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let extent = if inside.is_empty() {
            0.0
        } else {
            (hi - lo).norm()
        };
        let k = |i: usize, d: isize| (i as isize + d).rem_euclid(n as isize) as usize;
        let mut segs = Vec::new();
        for i in 0..n {
            let j = k(i, 1);
            if excess[i].min(excess[j]) > 2.0 * tr.band.compare {
                continue;
            }
            let quad = [plane[k(i, -1)], plane[i], plane[j], plane[k(i, 2)]];
            let mut a = plane[i];
            for s in 1..=FRONT_SUBDIVISIONS {
                let b = if s == FRONT_SUBDIVISIONS {
                    plane[j]
                } else {
                    catmull_rom(quad, quad, s as f64 / FRONT_SUBDIVISIONS as f64)
                };
                segs.push((a, b));
                a = b;
            }
        }
        let cell = tr.band.tol.max(1e-12);
        if let Some(p) = period {
            // Each segment folded, and copied one period either way where
            // it comes within the queries' reach of the fold.
            let reach = (NEAR_MAX_RINGS + 2.0) * cell;
            let mut folded = Vec::with_capacity(segs.len());
            for (a, b) in segs {
                let shift = Vec2::new(p * (a[0] / p).floor(), 0.0);
                let (a, b) = (a - shift, b - shift);
                folded.push((a, b));
                let (lo, hi) = (a[0].min(b[0]), a[0].max(b[0]));
                for d in [-p, p] {
                    if hi + d > -reach && lo + d < p + reach {
                        let d = Vec2::new(d, 0.0);
                        folded.push((a + d, b + d));
                    }
                }
            }
            segs = folded;
        }
        let mut grid = CellMap::default();
        let at = |v: f64| floor_i64(v / cell);
        for (e, (a, b)) in segs.iter().enumerate() {
            for i in at(a[0].min(b[0]))..=at(a[0].max(b[0])) {
                for j in at(a[1].min(b[1]))..=at(a[1].max(b[1])) {
                    grid.entry((i, j)).or_default().push(e as u32);
                }
            }
        }
        NearFront {
            inside,
            segs,
            cell,
            grid,
            extent,
        }
    }

    /// Whether `q` (folded, as the vertices of [`Self::within`]) is within
    /// `limit` of the fine polyline (a limit beyond eight cells is taken as
    /// that).
    fn near(&self, q: Vec2, limit: f64) -> bool {
        let limit = limit.min(NEAR_MAX_RINGS * self.cell);
        let rings = (limit / self.cell).ceil() as i64 + 1;
        let (ci, cj) = (floor_i64(q[0] / self.cell), floor_i64(q[1] / self.cell));
        (ci - rings..=ci + rings).any(|i| {
            (cj - rings..=cj + rings).any(|j| {
                self.grid.get(&(i, j)).is_some_and(|list| {
                    list.iter().any(|&e| {
                        let (a, b) = self.segs[e as usize];
                        super::index::point_segment_distance(q, a, b) <= limit
                    })
                })
            })
        })
    }

    /// Whether the two fronts' in-band vertices are within `limit` of the
    /// other front (Hausdorff distance ≤ `limit`).
    fn within(&self, other: &NearFront, limit: f64) -> bool {
        self.inside.iter().all(|&q| other.near(q, limit))
            && other.inside.iter().all(|&q| self.near(q, limit))
    }
}

/// The point at parameter `s` (vertex index, fractional) of a polyline, by
/// centripetal Catmull–Rom through the neighbouring vertices.
fn on_polyline(ys: &[Vec2], s: f64) -> Vec2 {
    let n = ys.len();
    let i = (s.floor() as usize).min(n.saturating_sub(2));
    let f = s - i as f64;
    if n < 2 || f <= 0.0 {
        return ys[i.min(n - 1)];
    }
    let p0 = ys[i.saturating_sub(1)];
    let p3 = ys[(i + 2).min(n - 1)];
    catmull_rom([p0, ys[i], ys[i + 1], p3], [p0, ys[i], ys[i + 1], p3], f)
}

/// The smaller of two step sizes, either one if only it is known.
fn min_step(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// The midpoint of the middle segment of four points.
fn centripetal_mid(ys: [Vec2; 4], plane: [Vec2; 4]) -> Vec2 {
    catmull_rom(ys, plane, 0.5)
}

/// Centripetal Catmull–Rom (Barry–Goldman) through `ys`, knots spaced by
/// the square root of the chord lengths of `plane` (the metric the
/// tolerance is in), evaluated at fraction `f` of the middle segment.
/// Centripetal knots neither overshoot nor cusp where neighbouring chords
/// differ greatly in length, which they do at a family's edge.
fn catmull_rom(ys: [Vec2; 4], plane: [Vec2; 4], f: f64) -> Vec2 {
    let knot = |a: Vec2, b: Vec2| (a - b).norm().sqrt().max(1e-12);
    let t0 = 0.0;
    let t1 = t0 + knot(plane[0], plane[1]);
    let t2 = t1 + knot(plane[1], plane[2]);
    let t3 = t2 + knot(plane[2], plane[3]);
    let t = t1 + f * (t2 - t1);
    let lerp = |a: Vec2, b: Vec2, ta: f64, tb: f64| {
        a * ((tb - t) / (tb - ta)) + b * ((t - ta) / (tb - ta))
    };
    let a1 = lerp(ys[0], ys[1], t0, t1);
    let a2 = lerp(ys[1], ys[2], t1, t2);
    let a3 = lerp(ys[2], ys[3], t2, t3);
    let b1 = lerp(a1, a2, t0, t2);
    let b2 = lerp(a2, a3, t1, t3);
    lerp(b1, b2, t1, t2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catmull_rom_reproduces_a_circle_closely() {
        let at = |a: f64| Vec2::new(a.cos(), a.sin());
        let h = 0.1;
        let ys = [at(-h), at(0.0), at(h), at(2.0 * h)];
        let m = centripetal_mid(ys, ys);
        // The true midpoint is at(h / 2); the sagitta of the chord is h²/8.
        assert!((m - at(0.5 * h)).norm() < 1e-3 * h * h / 8.0 * 100.0);
        assert!((m.norm() - 1.0).abs() < 1e-4);
    }

    #[test]
    fn polyline_parameter_hits_vertices_and_stays_between_them() {
        let ys: Vec<Vec2> = (0..5)
            .map(|k| Vec2::new(k as f64, (k * k) as f64))
            .collect();
        assert_eq!(on_polyline(&ys, 2.0), ys[2]);
        let m = on_polyline(&ys, 2.5);
        assert!(m[0] > 2.0 && m[0] < 3.0 && m[1] > 4.0 && m[1] < 9.0);
    }
}

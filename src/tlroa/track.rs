//! Front tracking: the ellipse boundary carried backwards as one curve.
//!
//! Instead of shooting every sample from `T` to 0, the whole curve steps
//! backwards interval by interval; after each interval every segment longer
//! than the tolerance (in the plane metric at that instant) gets a new point,
//! placed by cubic interpolation in the ellipse parameter θ between its
//! neighbours while they are still close. A point inserted late is
//! integrated only over the time that remains, and the curve is resolved
//! geometrically where it runs into a saddle's corner, which θ alone cannot
//! resolve in double precision. Interpolation errors are a small fraction
//! of a segment when made, and in backward time the boundary of a region of
//! attraction attracts, so they do not grow relative to the curve.

use super::{Metric, TlroaOptions};
use crate::integration::integrate_resuming;
use crate::lyapunov::QuadraticLyapunov;
use crate::model::{PlanarSystem, Vec2};
use crate::Error;
use std::f64::consts::TAU;

/// Length of one backward interval between insertion checks [s].
const INTERVAL_S: f64 = 0.04;

/// One point of the front: ellipse parameter, state deviation, step hint.
#[derive(Debug, Clone, Copy)]
struct Point {
    theta: f64,
    y: Vec2,
    h: Option<f64>,
}

/// The curve at t = 0 in plane coordinates with its θ, and integrations done.
pub(super) fn track<S: PlanarSystem + ?Sized>(
    sys: &S,
    lyap: &QuadraticLyapunov,
    opts: &TlroaOptions,
    t_end: f64,
) -> Result<(Vec<Vec2>, Vec<f64>, usize), Error> {
    let x_eq = sys.from_plane(t_end, &sys.equilibrium_plane());
    let n0 = opts.initial_samples.max(8);
    let mut pts: Vec<Point> = (0..n0)
        .map(|k| {
            let theta = TAU * k as f64 / n0 as f64;
            let y = sys.from_plane(t_end, &lyap.level_point(opts.level, theta)) - x_eq;
            Point { theta, y, h: None }
        })
        .collect();
    // Interval ends: uniform steps, and every breakpoint exactly.
    let mut times: Vec<f64> = Vec::new();
    let mut t = t_end;
    while t > 0.0 {
        let mut next = (t - INTERVAL_S).max(0.0);
        if let Some(&b) = sys.breakpoints().iter().rev().find(|&&b| b < t && b > next) {
            next = b;
        }
        times.push(next);
        t = next;
    }
    let mut integrations = n0;
    let mut t_a = t_end;
    for &t_b in &times {
        for p in pts.iter_mut() {
            let (y, h) = integrate_resuming(
                |t, y| sys.derivative(t, &(y + x_eq)),
                t_a,
                p.y,
                t_b,
                sys.breakpoints(),
                &opts.integration,
                p.h,
            )?;
            p.y = y;
            p.h = Some(h);
        }
        t_a = t_b;
        refine(
            &mut pts,
            sys,
            &opts.metric,
            opts.boundary_tol,
            t_b,
            &x_eq,
            &mut integrations,
        )?;
        if pts.len() > opts.max_samples {
            return Err(Error::Boundary(format!(
                "more than {} samples needed for tolerance {} (raise --boundary-tol or the cap)",
                opts.max_samples, opts.boundary_tol
            )));
        }
    }
    let plane = pts
        .iter()
        .map(|p| sys.to_plane(0.0, &(p.y + x_eq)))
        .collect();
    let thetas = pts.iter().map(|p| p.theta).collect();
    Ok((plane, thetas, integrations))
}

/// Insert points until no segment is longer than `tol` at time `t`.
fn refine<S: PlanarSystem + ?Sized>(
    pts: &mut Vec<Point>,
    sys: &S,
    metric: &Metric,
    tol: f64,
    t: f64,
    x_eq: &Vec2,
    inserted: &mut usize,
) -> Result<(), Error> {
    loop {
        let n = pts.len();
        let plane: Vec<Vec2> = pts.iter().map(|p| sys.to_plane(t, &(p.y + x_eq))).collect();
        let mut out = Vec::with_capacity(n + n / 4);
        let mut any = false;
        for i in 0..n {
            out.push(pts[i]);
            let j = (i + 1) % n;
            if metric.distance(&plane[i], &plane[j]) > tol {
                out.push(midpoint(pts, i)?);
                *inserted += 1;
                any = true;
            }
        }
        *pts = out;
        if !any {
            return Ok(());
        }
    }
}

/// The point halfway in θ between `i` and `i + 1`, by cubic Lagrange
/// interpolation through `i − 1 … i + 2` (θ unwrapped around the curve).
fn midpoint(pts: &[Point], i: usize) -> Result<Point, Error> {
    let n = pts.len();
    let at = |k: isize| {
        let idx = k.rem_euclid(n as isize) as usize;
        let wraps = k.div_euclid(n as isize) as f64;
        (pts[idx].theta + wraps * TAU, pts[idx])
    };
    let i = i as isize;
    let (t0, p0) = at(i - 1);
    let (t1, p1) = at(i);
    let (t2, p2) = at(i + 1);
    let (t3, p3) = at(i + 2);
    let theta = 0.5 * (t1 + t2);
    if !(t2 - t1 > 1e-15) {
        return Err(Error::Boundary(format!(
            "front tracking: neighbouring points at θ = {t1:.15} cannot be split further"
        )));
    }
    let l = |tk: f64, a: f64, b: f64, c: f64| {
        (theta - a) * (theta - b) * (theta - c) / ((tk - a) * (tk - b) * (tk - c))
    };
    let y = p0.y * l(t0, t1, t2, t3)
        + p1.y * l(t1, t0, t2, t3)
        + p2.y * l(t2, t0, t1, t3)
        + p3.y * l(t3, t0, t1, t2);
    let h = match (p1.h, p2.h) {
        (Some(a), Some(b)) => Some(a.min(b)),
        _ => None,
    };
    Ok(Point {
        theta: theta.rem_euclid(TAU),
        y,
        h,
    })
}

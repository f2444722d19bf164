//! The time-limited region of attraction (TLRoA).
//!
//! Take the Lyapunov ellipse `V ≤ c` around the final equilibrium at time
//! `T = ramp + settle` and map its boundary backwards through the time-varying
//! system to t = 0 (the clearing instant). By uniqueness of solutions the
//! image of the boundary is the boundary of the image (the paper's eq. 14):
//! the set of states at t = 0 whose solution is inside `V ≤ c` at `T`.
//!
//! The backward flow stretches the boundary by orders of magnitude near the
//! saddles' stable manifolds, so the boundary is sampled *adaptively*: a
//! segment of the image polygon is split until it is shorter than the
//! tolerance in the scaled metric [`Metric`]; a hard cap on the samples fails
//! loudly instead of returning a polygon that is simply wrong. Two methods:
//! front tracking (the default, `track.rs`) and shooting (the reference).

pub mod index;
mod track;

use crate::integration::{integrate, Tolerances};
use crate::lyapunov::QuadraticLyapunov;
use crate::model::{PlanarSystem, Vec2};
use crate::Error;
use index::PolygonIndex;
use std::f64::consts::TAU;

fn check_options(opts: &TlroaOptions) -> Result<(), Error> {
    if !(opts.boundary_tol > 0.0) || !(opts.level > 0.0) || !(opts.settle_s >= 0.0) {
        return Err(Error::Config(format!(
            "TLRoA needs level > 0, settle ≥ 0, tolerance > 0 (got {}, {}, {})",
            opts.level, opts.settle_s, opts.boundary_tol
        )));
    }
    Ok(())
}

/// (rtol, atol) of a precision tier: the configured ones, then at most 1e-9
/// and 1e-12 (the last is near what double precision can integrate).
fn tier_tolerances(base: &Tolerances, tier: u8) -> (f64, f64) {
    match tier {
        0 => (base.rtol, base.atol),
        1 => (base.rtol.min(1e-9), base.atol.min(1e-12)),
        _ => (base.rtol.min(1e-12), base.atol.min(1e-15)),
    }
}

/// The plane metric `sqrt(Δx₁² + (Δx₂ / x2_scale)²)`: for the PLL x₁ = δ
/// [rad] and x₂ = ω [rad/s], so distances are in rad-equivalents.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metric {
    /// The x₂ value that counts as one unit of x₁ (20 rad/s for the PLL by
    /// default, about its natural frequency, so a linear swing is a circle).
    pub x2_scale: f64,
}

impl Metric {
    #[inline]
    pub fn scale(&self, p: &Vec2) -> Vec2 {
        Vec2::new(p[0], p[1] / self.x2_scale)
    }
    #[inline]
    pub fn distance(&self, a: &Vec2, b: &Vec2) -> f64 {
        self.scale(&(a - b)).norm()
    }
}

/// A TLRoA as stored on disk (plane units: δ [rad], ω [rad/s]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StoredTlroa {
    pub delta_rad: Vec<f64>,
    pub omega_rad_s: Vec<f64>,
    pub thetas: Vec<f64>,
    pub duration_s: f64,
    pub level: f64,
    pub settle_s: f64,
    pub boundary_tol: f64,
    pub metric: Metric,
    pub period: Option<f64>,
    pub compute_ms: f64,
    pub integrations_per_tier: [usize; 3],
    #[serde(default)]
    pub unresolved: Vec<(f64, f64)>,
}

/// How a TLRoA is computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TlroaOptions {
    /// Lyapunov level c of the initial set `V ≤ c`.
    pub level: f64,
    /// Settling time after the last breakpoint [s].
    pub settle_s: f64,
    /// Longest allowed polygon segment in [`Metric`] units.
    pub boundary_tol: f64,
    pub metric: Metric,
    /// Uniform samples before refinement.
    pub initial_samples: usize,
    /// Hard cap on samples; exceeding it is an error.
    pub max_samples: usize,
    /// Integrator settings of each backward trajectory.
    pub integration: Tolerances,
}

impl TlroaOptions {
    pub fn new(level: f64, settle_s: f64, boundary_tol: f64, x2_scale: f64) -> Self {
        TlroaOptions {
            level,
            settle_s,
            boundary_tol,
            metric: Metric { x2_scale },
            initial_samples: 64,
            max_samples: 200_000,
            // rtol 1e-5 puts the samples within ~1e-3 (metric units) of a
            // rtol 1e-12 reference on paper-eq19 (examples/probe.rs): the
            // post-clearing point moves that far in about 0.1 ms, well inside
            // the 0.5 ms that brute force is compared to. 1e-6 costs 1.4×,
            // 1e-8 3.5×; precision escalates where samples stay apart.
            integration: Tolerances {
                rtol: 1e-5,
                atol: 1e-9,
                h_max: f64::INFINITY,
                max_steps: 100_000,
            },
        }
    }
}

/// A TLRoA: the closed image polygon at t = 0 in plane coordinates, and its index.
#[derive(Debug, Clone)]
pub struct Tlroa {
    /// Polygon vertices (x₁, x₂) in plane units, first vertex not repeated.
    vertices: Vec<Vec2>,
    /// The ellipse parameter θ of each vertex.
    thetas: Vec<f64>,
    /// Backward time `T` [s] (ramp + settle).
    pub duration_s: f64,
    pub level: f64,
    pub settle_s: f64,
    pub boundary_tol: f64,
    pub metric: Metric,
    pub period: Option<f64>,
    /// Wall time of the computation, boundary and index [ms], for reports.
    pub compute_ms: f64,
    /// Backward trajectories integrated, per precision tier (configured rtol,
    /// 1e-9, 1e-12; shooting only, front tracking uses the first).
    pub integrations_per_tier: [usize; 3],
    /// Segments left longer than the tolerance because θ could not be split
    /// further (θ, length in metric units): where the boundary runs into a
    /// saddle's stable manifold. Empty for the paper's eq. (19) parameters.
    pub unresolved: Vec<(f64, f64)>,
    index: PolygonIndex,
    /// Extent of the polygon in x₁ (for the periodic copies).
    x1_range: (f64, f64),
}

impl Tlroa {
    /// The TLRoA by shooting: every sample integrated on its own from `T`
    /// to 0, refined by halving in θ. Exact per sample; kept as the
    /// reference that front tracking ([`Tlroa::compute`]) is tested against.
    pub fn compute_shooting<S: PlanarSystem + ?Sized>(
        sys: &S,
        lyap: &QuadraticLyapunov,
        opts: &TlroaOptions,
    ) -> Result<Tlroa, Error> {
        let started = std::time::Instant::now();
        check_options(opts)?;
        let t_end = sys.breakpoints().last().copied().unwrap_or(0.0).max(0.0) + opts.settle_s;
        // Integrate the deviation from the final equilibrium, so the error
        // control is relative to the tiny initial ellipse and not to |δ_s|:
        // errors made near T are the ones the backward flow amplifies most.
        let x_eq = sys.from_plane(t_end, &sys.equilibrium_plane());
        // Precision tiers: near the saddles' stable manifolds the backward map
        // stretches so much that integration error looks like a jump between
        // samples 1e-9 apart in θ; there the samples are recomputed with
        // tolerances 1e-3 and then 1e-6 times tighter before giving up.
        const TIERS: u8 = 3;
        // Gaps in θ below which a tier is not trusted; the last one is the
        // resolution of θ itself (a few ulps of 2π).
        const ESCALATE_BELOW_DTHETA: [f64; 3] = [1e-9, 1e-11, 1e-14];
        let counts = std::cell::Cell::new([0usize; 3]);
        let map = |theta: f64, tier: u8| -> Result<Vec2, Error> {
            let mut c = counts.get();
            c[tier as usize] += 1;
            counts.set(c);
            let p_end = lyap.level_point(opts.level, theta);
            let y_end = sys.from_plane(t_end, &p_end) - x_eq;
            let (rtol, atol) = tier_tolerances(&opts.integration, tier);
            let tol = Tolerances {
                rtol,
                atol,
                max_steps: opts.integration.max_steps * (1 + 4 * tier as usize),
                ..opts.integration
            };
            let y0 = integrate(
                |t, y| sys.derivative(t, &(y + x_eq)),
                t_end,
                y_end,
                0.0,
                sys.breakpoints(),
                &tol,
            )?;
            Ok(sys.to_plane(0.0, &(y0 + x_eq)))
        };
        let mut unresolved: Vec<(f64, f64)> = Vec::new();
        let n0 = opts.initial_samples.max(8);
        let mut thetas: Vec<f64> = (0..n0).map(|k| TAU * k as f64 / n0 as f64).collect();
        let mut points: Vec<Vec2> = thetas
            .iter()
            .map(|&t| map(t, 0))
            .collect::<Result<_, _>>()?;
        let mut tiers: Vec<u8> = vec![0; n0];
        loop {
            let n = thetas.len();
            // Where neighbours stay apart at the θ-resolution of their tier,
            // recompute them at the next tier first.
            for i in 0..n {
                let j = (i + 1) % n;
                let t_next = if j == 0 { TAU } else { thetas[j] };
                let far = opts.metric.distance(&points[i], &points[j]) > opts.boundary_tol;
                let tier = tiers[i].max(tiers[j]);
                if far && t_next - thetas[i] < ESCALATE_BELOW_DTHETA[tier as usize] {
                    if tier + 1 >= TIERS {
                        // θ itself cannot be split further: the backward orbit
                        // of θ* ends on a saddle's stable manifold, and the
                        // image runs along both of its branches. The chord
                        // cuts the corner at the saddle; it is kept, counted
                        // and reported (`unresolved`), not hidden.
                        unresolved.push((thetas[i], opts.metric.distance(&points[i], &points[j])));
                        continue;
                    }
                    for k in [i, j] {
                        if tiers[k] <= tier {
                            points[k] = map(thetas[k], tier + 1)?;
                            tiers[k] = tier + 1;
                        }
                    }
                }
            }
            // Halve every segment that is still too long. (Halving, not
            // splitting by the chord's length: where the map stretches it is
            // far from linear in θ, and a chord-based split overshoots into
            // the unresolvable neighbourhood of a saddle manifold.)
            let mut mids: Vec<(usize, f64, u8)> = Vec::new();
            for i in 0..n {
                let j = (i + 1) % n;
                let t_next = if j == 0 { TAU } else { thetas[j] };
                let at_resolution = t_next - thetas[i] < ESCALATE_BELOW_DTHETA[TIERS as usize - 1];
                if opts.metric.distance(&points[i], &points[j]) > opts.boundary_tol
                    && !at_resolution
                {
                    mids.push((i, 0.5 * (thetas[i] + t_next), tiers[i].max(tiers[j])));
                }
            }
            if mids.is_empty() {
                break;
            }
            let mid_points = mids
                .iter()
                .map(|&(_, th, tier)| map(th, tier))
                .collect::<Result<Vec<_>, _>>()?;
            let mut new_t = Vec::with_capacity(n + mids.len());
            let mut new_p = Vec::with_capacity(n + mids.len());
            let mut new_tier = Vec::with_capacity(n + mids.len());
            let mut next_mid = mids.iter().zip(mid_points).peekable();
            for i in 0..n {
                new_t.push(thetas[i]);
                new_p.push(points[i]);
                new_tier.push(tiers[i]);
                if let Some(((_, th, tier), p)) = next_mid.next_if(|((k, _, _), _)| *k == i) {
                    new_t.push(*th);
                    new_p.push(p);
                    new_tier.push(*tier);
                }
            }
            thetas = new_t;
            points = new_p;
            tiers = new_tier;
            if thetas.len() > opts.max_samples {
                return Err(Error::Boundary(format!(
                    "more than {} samples needed for tolerance {} (raise --boundary-tol or the cap)",
                    opts.max_samples, opts.boundary_tol
                )));
            }
        }
        let mut tl = Self::from_polygon(points, thetas, t_end, opts, sys.period(), 0.0);
        tl.compute_ms = started.elapsed().as_secs_f64() * 1e3;
        tl.integrations_per_tier = counts.get();
        unresolved.sort_by(|a, b| a.0.total_cmp(&b.0));
        unresolved.dedup_by(|a, b| a.0 == b.0);
        tl.unresolved = unresolved;
        Ok(tl)
    }

    /// Compute the TLRoA of `sys` for the initial set `V ≤ level` of `lyap`,
    /// by front tracking (see [`track`]): the curve is carried backwards as a
    /// whole and refined as it stretches. On `paper-eq19` it is 4× faster
    /// than [`Tlroa::compute_shooting`] and agrees with it (tested).
    pub fn compute<S: PlanarSystem + ?Sized>(
        sys: &S,
        lyap: &QuadraticLyapunov,
        opts: &TlroaOptions,
    ) -> Result<Tlroa, Error> {
        let started = std::time::Instant::now();
        check_options(opts)?;
        let t_end = sys.breakpoints().last().copied().unwrap_or(0.0).max(0.0) + opts.settle_s;
        let (points, thetas, integrations) = track::track(sys, lyap, opts, t_end)?;
        let mut tl = Self::from_polygon(points, thetas, t_end, opts, sys.period(), 0.0);
        // Boundary and index together: what a caller waits for.
        tl.compute_ms = started.elapsed().as_secs_f64() * 1e3;
        tl.integrations_per_tier = [integrations, 0, 0];
        Ok(tl)
    }

    /// Rebuild a TLRoA from a stored polygon (the on-disk cache): the index
    /// is rebuilt, nothing is integrated.
    pub fn from_stored(stored: StoredTlroa) -> Tlroa {
        let opts = TlroaOptions::new(
            stored.level,
            stored.settle_s,
            stored.boundary_tol,
            stored.metric.x2_scale,
        );
        let vertices = stored
            .delta_rad
            .iter()
            .zip(&stored.omega_rad_s)
            .map(|(&d, &w)| Vec2::new(d, w))
            .collect();
        let mut t = Self::from_polygon(
            vertices,
            stored.thetas,
            stored.duration_s,
            &opts,
            stored.period,
            stored.compute_ms,
        );
        t.integrations_per_tier = stored.integrations_per_tier;
        t.unresolved = stored.unresolved;
        t
    }

    /// The polygon and its provenance, for storing.
    pub fn to_stored(&self) -> StoredTlroa {
        StoredTlroa {
            delta_rad: self.vertices.iter().map(|p| p[0]).collect(),
            omega_rad_s: self.vertices.iter().map(|p| p[1]).collect(),
            thetas: self.thetas.clone(),
            duration_s: self.duration_s,
            level: self.level,
            settle_s: self.settle_s,
            boundary_tol: self.boundary_tol,
            metric: self.metric,
            period: self.period,
            compute_ms: self.compute_ms,
            integrations_per_tier: self.integrations_per_tier,
            unresolved: self.unresolved.clone(),
        }
    }

    fn from_polygon(
        vertices: Vec<Vec2>,
        thetas: Vec<f64>,
        duration_s: f64,
        opts: &TlroaOptions,
        period: Option<f64>,
        compute_ms: f64,
    ) -> Tlroa {
        let scaled: Vec<Vec2> = vertices.iter().map(|v| opts.metric.scale(v)).collect();
        let index = PolygonIndex::new(scaled);
        let x1_range = vertices
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v[0]), hi.max(v[0]))
            });
        Tlroa {
            vertices,
            thetas,
            duration_s,
            level: opts.level,
            settle_s: opts.settle_s,
            boundary_tol: opts.boundary_tol,
            metric: opts.metric,
            period,
            compute_ms,
            integrations_per_tier: [0; 3],
            unresolved: Vec::new(),
            index,
            x1_range,
        }
    }

    /// Polygon vertices in plane units (δ [rad], ω [rad/s] for the PLL).
    pub fn vertices(&self) -> &[Vec2] {
        &self.vertices
    }

    /// Ellipse parameter of each vertex.
    pub fn thetas(&self) -> &[f64] {
        &self.thetas
    }

    /// Number of boundary samples.
    pub fn samples(&self) -> usize {
        self.vertices.len()
    }

    /// Polygon area in plane units (rad·rad/s for the PLL), one copy.
    pub fn area(&self) -> f64 {
        let v = &self.vertices;
        let n = v.len();
        0.5 * (0..n)
            .map(|i| {
                let j = (i + 1) % n;
                v[i][0] * v[j][1] - v[j][0] * v[i][1]
            })
            .sum::<f64>()
            .abs()
    }

    /// Signed distance to the boundary in [`Metric`] units, > 0 inside, over
    /// all 2π copies when x₁ is an angle (the largest over the copies, which
    /// is the distance to the union's boundary wherever copies do not overlap).
    #[inline]
    pub fn signed_distance(&self, p: &Vec2) -> f64 {
        match self.period {
            None => self.index.signed_distance(self.metric.scale(p)),
            Some(period) => {
                let (lo, hi) = self.x1_range;
                let mid = 0.5 * (lo + hi);
                // The copy whose centre is nearest, and its neighbours if the polygon is wide.
                let k0 = ((p[0] - mid) / period).round();
                let reach = ((hi - lo) / period * 0.5).ceil() + 1.0;
                let mut best = f64::NEG_INFINITY;
                let mut k = -reach;
                while k <= reach {
                    let q = Vec2::new(p[0] - (k0 + k) * period, p[1]);
                    if q[0] > lo - period && q[0] < hi + period {
                        best = best.max(self.index.signed_distance(self.metric.scale(&q)));
                    }
                    k += 1.0;
                }
                best
            }
        }
    }

    /// Whether `p` is inside (any 2π copy of) the TLRoA.
    #[inline]
    pub fn contains(&self, p: &Vec2) -> bool {
        self.signed_distance(p) > 0.0
    }

    /// Far-field distance error bound (half a grid cell diagonal), [`Metric`] units.
    pub fn distance_error_bound(&self) -> f64 {
        self.index.cell_size() * std::f64::consts::FRAC_1_SQRT_2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Mat2, ReversedVanDerPol};

    #[test]
    fn front_tracking_agrees_with_shooting_on_the_paper_system() {
        use crate::model::pll::PostFault;
        use crate::model::Settings;
        let s = Settings::preset("paper-eq19").unwrap();
        let sys = PostFault::new(&s.system(), &s.scenario(), 28.4e3).unwrap();
        let v = QuadraticLyapunov::for_system(&sys, &Mat2::identity()).unwrap();
        let opts = TlroaOptions::new(0.001, 2.25, 0.02, 20.0);
        let shot = Tlroa::compute_shooting(&sys, &v, &opts).unwrap();
        let tracked = Tlroa::compute(&sys, &v, &opts).unwrap();
        assert!((shot.area() - tracked.area()).abs() < 1e-3 * shot.area());
        // Every tracked vertex lies on the shot polygon, within the sagitta
        // of its 0.02-long chords at the sharpest tips (measured 2.0e-3).
        for p in tracked.vertices() {
            assert!(
                shot.signed_distance(p).abs() < 4e-3,
                "{p}: {}",
                shot.signed_distance(p)
            );
        }
        let n = tracked.samples();
        for i in 0..n {
            let d = opts
                .metric
                .distance(&tracked.vertices()[i], &tracked.vertices()[(i + 1) % n]);
            assert!(d <= opts.boundary_tol);
        }
    }

    #[test]
    fn reversed_van_der_pol_tlroa_approaches_the_limit_cycle() {
        let sys = ReversedVanDerPol;
        let v = QuadraticLyapunov::for_system(&sys, &Mat2::new(1.0, -0.5, -0.5, 1.0)).unwrap();
        let mut opts = TlroaOptions::new(0.5, 40.0, 0.01, 1.0);
        opts.integration.rtol = 1e-10;
        opts.integration.atol = 1e-12;
        let r = Tlroa::compute(&sys, &v, &opts).unwrap();
        let max_x1 = r.vertices().iter().map(|p| p[0].abs()).fold(0.0, f64::max);
        let max_x2 = r.vertices().iter().map(|p| p[1].abs()).fold(0.0, f64::max);
        assert!((max_x1 - 2.00862).abs() < 1e-3, "max|x1| = {max_x1}");
        assert!((max_x2 - 2.67844).abs() < 2e-3, "max|x2| = {max_x2}");
        assert!(r.contains(&Vec2::new(0.0, 0.0)));
        // Just inside and just outside the limit cycle's x₁ = 2.0086 at x₂ = 0.
        assert!(r.contains(&Vec2::new(1.9, 0.0)));
        assert!(!r.contains(&Vec2::new(2.1, 0.0)) && !r.contains(&Vec2::new(0.0, 2.8)));
        // every segment below the tolerance
        let n = r.samples();
        for i in 0..n {
            assert!(
                opts.metric
                    .distance(&r.vertices()[i], &r.vertices()[(i + 1) % n])
                    <= opts.boundary_tol
            );
        }
    }
}

//! The time-limited region of attraction (TLRoA).
//!
//! Take the Lyapunov ellipse `V ≤ c` around the final equilibrium at time
//! `T = ramp + settle` and map its boundary backwards through the time-varying
//! system to t = 0 (the clearing instant). By uniqueness of solutions the
//! image of the boundary is the boundary of the image (the paper's eq. 14):
//! the set of states at t = 0 whose solution is inside `V ≤ c` at `T`.
//!
//! The backward flow stretches the boundary by e^(σT), far past what any
//! sampling of the initial ellipse can resolve, so the boundary is carried
//! backwards as one curve and refined on the current front (`front.rs`);
//! only the band of ω that post-clearing states reach is resolved to the
//! tolerance and indexed, folded onto one period of δ (`index.rs`). A cap on
//! points and on work fails loudly instead of returning a boundary that is
//! simply wrong. ARCHITECTURE.md states the design and its error bound.

mod front;
pub mod index;

use crate::integration::Tolerances;
use crate::lyapunov::QuadraticLyapunov;
use crate::model::{PlanarSystem, Vec2};
use crate::Error;
use index::{BandIndex, Lookup};

fn check_options(opts: &TlroaOptions) -> Result<(), Error> {
    if !(opts.boundary_tol > 0.0) || !(opts.level > 0.0) || !(opts.settle_s >= 0.0) {
        return Err(Error::Config(format!(
            "TLRoA needs level > 0, settle ≥ 0, tolerance > 0 (got {}, {}, {})",
            opts.level, opts.settle_s, opts.boundary_tol
        )));
    }
    if let Some((lo, hi)) = opts.band_x2 {
        if !(lo < hi) {
            return Err(Error::Config(format!(
                "TLRoA band needs lo < hi (got {lo}, {hi})"
            )));
        }
    }
    Ok(())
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

/// What the front tracking did, for reports and benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceStats {
    /// Backward intervals integrated, and intervals redone shorter.
    pub intervals: usize,
    pub redone: usize,
    /// Points placed (ellipse and insertions), and the most held at once.
    pub points_created: usize,
    pub points_max: usize,
    /// Far runs kept as families, and points taken from their polylines.
    pub families: usize,
    pub family_splits: usize,
    /// ... and points that a family's polyline placed far from the segment
    /// they were to split, put on the current curve instead.
    #[serde(default)]
    pub family_scattered: usize,
    /// Far family points dropped (recomputed from the family when needed).
    pub points_thinned: usize,
    /// Crowded points near the band dropped (put back by interpolation
    /// should the front stretch there again).
    #[serde(default)]
    pub points_coarsened: usize,
    /// Settling time actually integrated [s] (the rest skipped once converged).
    pub settle_integrated_s: f64,
    /// Traces redone with a wider margin because a skip may have mattered.
    pub convergence_retries: usize,
    /// Point-intervals of integration (the work cap's unit).
    pub work: usize,
    /// Vector-field evaluations of the backward integration.
    #[serde(default)]
    pub rhs_evaluations: usize,
    /// ... of them, those of points taken from their families' polylines.
    #[serde(default)]
    pub rhs_family_splits: usize,
    /// Traced at [`RETRY_RTOL`] because the first try was over the caps
    /// (the counts above are the second try's).
    #[serde(default)]
    pub retried: bool,
    /// Traced again at [`RETRY_RTOL`] because the first trace had thin
    /// tongues ([`Tlroa::has_thin_tongue`]); the counts are the second's.
    #[serde(default)]
    pub tongues_retraced: bool,
    /// Settling-phase skips taken because the front covered the compared
    /// region on the cylinder (`front.rs`, `band_covered`).
    #[serde(default)]
    pub covered_skips: usize,
}

/// A TLRoA as stored on disk (plane units: δ [rad], ω [rad/s]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StoredTlroa {
    pub delta_rad: Vec<f64>,
    pub omega_rad_s: Vec<f64>,
    pub ccw: bool,
    pub duration_s: f64,
    pub level: f64,
    pub settle_s: f64,
    pub boundary_tol: f64,
    pub metric: Metric,
    pub period: Option<f64>,
    /// Covered ω band [rad/s]; `None`: unbounded.
    pub covered_omega_rad_s: Option<(f64, f64)>,
    pub compute_ms: f64,
    pub stats: TraceStats,
}

/// The integration tolerance of the second try of a TLRoA that the first
/// could not trace within the caps ([`Tlroa::compute`]).
pub const RETRY_RTOL: f64 = 1e-7;

/// The second try's work cap, as a multiple of [`TlroaOptions::max_work`]:
/// at [`RETRY_RTOL`] the points' integration error is too small to wind
/// the front into windings that are not there, which is what a larger
/// cap at rtol 10⁻⁵ served (seed 7 draw 7, 0.7 ε off). Measured
/// (2026-12-18, release): seed 7 draw 7 at 35.2 kA/s needs 5.3·10⁶
/// point-intervals at 10⁻⁷ (13 s), draw 10 7.8·10⁶ and 2.1·10⁷ (14 s,
/// 46 s), brute force agreeing with all three (windows, and 2,614 to 3,820
/// boundary probes of 2,000 segments); seed 92026 draw 71 is not traced
/// within 4·10⁷ and fails after 23 s at this cap (both ramp rates, two cores).
pub const RETRY_WORK_FACTOR: usize = 6;

/// How far along a segment's normal another branch makes a thin tongue
/// ([`Tlroa::has_thin_tongue`]), in tolerances.
pub const TONGUE_REACH: f64 = 1.0;
/// The least half-width of a thin tongue that is traced again, in
/// tolerances: narrower ones are within the boundary's own error bound of
/// vanishing (`validate::TONGUE_MIN_WIDTH` probes none of them).
pub const TONGUE_HALF_WIDTH: f64 = 0.1;

/// Steps of a [`Tlroa::normal_scan`].
pub const NORMAL_SCAN_STEPS: usize = 32;

/// What a [`Tlroa::normal_scan`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalScan {
    /// The point farthest from the boundary before the scan stopped (plane
    /// units) and its signed distance.
    pub widest: Option<(Vec2, f64)>,
    /// It stopped because another branch of the boundary was crossed.
    pub crossed: bool,
}

/// How a TLRoA is computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TlroaOptions {
    /// Lyapunov level c of the initial set `V ≤ c`.
    pub level: f64,
    /// Settling time after the last breakpoint [s].
    pub settle_s: f64,
    /// Longest allowed boundary segment inside the band, [`Metric`] units.
    pub boundary_tol: f64,
    pub metric: Metric,
    /// The x₂ band (plane units, rad/s for the PLL) that queries can come
    /// from: resolved to the tolerance and indexed; beyond it nothing is
    /// claimed. `None`: the whole plane.
    pub band_x2: Option<(f64, f64)>,
    /// Samples of the initial ellipse before refinement.
    pub initial_samples: usize,
    /// Hard cap on boundary points held at once; exceeding it is an error.
    pub max_samples: usize,
    /// Hard cap on point-intervals integrated; exceeding it is an error.
    /// 4·10⁶ is 3–5 s of one core here: draw 2 of the space's seed 92026
    /// needs 3.7·10⁶ (4.9 s; brute force agrees); seed 7's draw 7 needs
    /// 1.47·10⁷ per ramp rate at rtol 10⁻⁵. (2·10⁷ served draw 7, whose
    /// boundary where its front never stills, at the band's top edge, is
    /// 0.7 tolerances off at 10⁻⁵, stable slivers included: not raised.)
    /// A trace over the caps is tried once more at [`RETRY_RTOL`] with
    /// [`RETRY_WORK_FACTOR`] times this cap: draw 7 then needs 1.9·10⁶
    /// and 5.3·10⁶, and brute force agrees.
    pub max_work: usize,
    /// Integrator settings of each backward trajectory.
    pub integration: Tolerances,
    /// Skip the rest of the settling time once the front covers the
    /// compared band on the cylinder (`front.rs`, `band_covered`); off only
    /// to compare with the trace without it.
    pub skip_when_covered: bool,
}

impl TlroaOptions {
    /// These options integrated at [`RETRY_RTOL`], with `work_factor`
    /// times the work cap: the second trace of [`Tlroa::compute`].
    fn tighter(&self, work_factor: usize) -> TlroaOptions {
        let mut tight = *self;
        tight.integration.rtol = RETRY_RTOL;
        tight.max_work = self.max_work.saturating_mul(work_factor);
        tight
    }

    pub fn new(level: f64, settle_s: f64, boundary_tol: f64, x2_scale: f64) -> Self {
        TlroaOptions {
            level,
            settle_s,
            boundary_tol,
            metric: Metric { x2_scale },
            band_x2: None,
            initial_samples: 64,
            max_samples: 200_000,
            max_work: 4_000_000,
            // rtol 1e-5 puts the points within ~1e-3 (metric units) of a
            // rtol 1e-12 reference on paper-eq19: the post-clearing point
            // moves that far in about 0.1 ms, well inside the 0.5 ms that
            // brute force is compared to.
            integration: Tolerances {
                rtol: 1e-5,
                atol: 1e-9,
                h_max: f64::INFINITY,
                max_steps: 100_000,
            },
            skip_when_covered: true,
        }
    }
}

/// A TLRoA: the closed boundary at t = 0 in plane coordinates and its
/// band index.
#[derive(Debug, Clone)]
pub struct Tlroa {
    /// The whole boundary (x₁, x₂) in plane units, first vertex not
    /// repeated; resolved to the tolerance inside the covered band only.
    boundary: Vec<Vec2>,
    /// The boundary clipped to the covered band (a closed polygon, for
    /// display and messages).
    display: Vec<Vec2>,
    ccw: bool,
    /// Backward time `T` [s] (ramp + settle).
    pub duration_s: f64,
    pub level: f64,
    pub settle_s: f64,
    pub boundary_tol: f64,
    pub metric: Metric,
    pub period: Option<f64>,
    /// Covered x₂ band, plane units (±∞ when unbounded).
    pub covered_x2: (f64, f64),
    /// Wall time of the computation, boundary and index [ms], for reports.
    pub compute_ms: f64,
    pub stats: TraceStats,
    index: BandIndex,
}

impl Tlroa {
    /// Compute the TLRoA of `sys` for the initial set `V ≤ level` of `lyap`
    /// by front tracking (see `front.rs`).
    pub fn compute<S: PlanarSystem + ?Sized>(
        sys: &S,
        lyap: &QuadraticLyapunov,
        opts: &TlroaOptions,
    ) -> Result<Tlroa, Error> {
        let started = std::time::Instant::now();
        check_options(opts)?;
        let t_end = sys.breakpoints().last().copied().unwrap_or(0.0).max(0.0) + opts.settle_s;
        // The flow and the state → plane map preserve orientation, so the
        // boundary at t = 0 runs round the way the ellipse does at T.
        let ellipse: Vec<Vec2> = (0..8)
            .map(|k| lyap.level_point(opts.level, std::f64::consts::TAU * k as f64 / 8.0))
            .collect();
        let ccw = signed_area(&ellipse) > 0.0;
        // What a user can change when the engine cannot trace it, said once.
        let advise = |e: Error| match e {
            Error::Boundary(why) => {
                Error::Boundary(format!("{why}; shorten --settle-s or raise --boundary-tol"))
            }
            e => e,
        };
        let (boundary, stats) = match front::trace(sys, lyap, opts, t_end) {
            // Over a cap, or a segment unresolved: traced long, the points'
            // integration error amplified into windings that are not there
            // can be what it ran into (seed 7 draw 7 of the space: 14.7 M
            // point-intervals at rtol 10⁻⁵ and a boundary 0.7 ε off at the
            // band's edge; 1.9 M at 10⁻⁷ and brute force agrees). Once more,
            // integrated 100× tighter, within the same caps.
            Err(Error::Boundary(why)) if opts.integration.rtol > RETRY_RTOL => {
                let tight = opts.tighter(RETRY_WORK_FACTOR);
                let (b, mut stats) =
                    front::trace(sys, lyap, &tight, t_end).map_err(|e| match e {
                        Error::Boundary(again) => advise(Error::Boundary(format!(
                            "{again} at rtol {RETRY_RTOL:e} (at rtol {:e}: {why})",
                            opts.integration.rtol
                        ))),
                        e => e,
                    })?;
                stats.retried = true;
                (b, stats)
            }
            r => r.map_err(advise)?,
        };
        let band = opts.band_x2.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        let mut tl = Self::from_boundary(boundary, ccw, t_end, opts, sys.period(), band, stats)?;
        // A tongue a fraction of a tolerance wide is where the points'
        // integration error (up to ~0.7 ε at rtol 10⁻⁵, README) decides
        // the sign: of 121 ramp rates of three seeds, the five whose tongue
        // probes brute force contradicts had all theirs right at 10⁻⁷
        // (one of them a false stable). Traced again that tight; kept if
        // that trace stays within the caps, else the first one stands.
        if opts.integration.rtol > RETRY_RTOL && !tl.stats.retried && tl.has_thin_tongue() {
            if let Ok((b, mut stats)) = front::trace(sys, lyap, &opts.tighter(1), t_end) {
                stats.tongues_retraced = true;
                tl = Self::from_boundary(b, ccw, t_end, opts, sys.period(), band, stats)?;
            }
        }
        tl.compute_ms = started.elapsed().as_secs_f64() * 1e3;
        Ok(tl)
    }

    /// Rebuild a TLRoA from a stored boundary (the on-disk cache): the index
    /// is rebuilt, nothing is integrated; a boundary that cannot be one is
    /// refused.
    pub fn from_stored(stored: StoredTlroa) -> Result<Tlroa, Error> {
        if stored.delta_rad.len() != stored.omega_rad_s.len() {
            return Err(Error::Boundary(
                "stored TLRoA: δ and ω differ in length".into(),
            ));
        }
        if !(stored.metric.x2_scale > 0.0 && stored.duration_s.is_finite()) {
            return Err(Error::Boundary(
                "stored TLRoA: bad metric or duration".into(),
            ));
        }
        let mut opts = TlroaOptions::new(
            stored.level,
            stored.settle_s,
            stored.boundary_tol,
            stored.metric.x2_scale,
        );
        opts.band_x2 = stored.covered_omega_rad_s;
        check_options(&opts)?;
        let boundary = stored
            .delta_rad
            .iter()
            .zip(&stored.omega_rad_s)
            .map(|(&d, &w)| Vec2::new(d, w))
            .collect();
        let band = stored
            .covered_omega_rad_s
            .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        let mut t = Self::from_boundary(
            boundary,
            stored.ccw,
            stored.duration_s,
            &opts,
            stored.period,
            band,
            stored.stats,
        )?;
        t.compute_ms = stored.compute_ms;
        Ok(t)
    }

    /// The boundary and its provenance, for storing.
    pub fn to_stored(&self) -> StoredTlroa {
        let (lo, hi) = self.covered_x2;
        StoredTlroa {
            delta_rad: self.boundary.iter().map(|p| p[0]).collect(),
            omega_rad_s: self.boundary.iter().map(|p| p[1]).collect(),
            ccw: self.ccw,
            duration_s: self.duration_s,
            level: self.level,
            settle_s: self.settle_s,
            boundary_tol: self.boundary_tol,
            metric: self.metric,
            period: self.period,
            covered_omega_rad_s: (lo.is_finite() && hi.is_finite()).then_some((lo, hi)),
            compute_ms: self.compute_ms,
            stats: self.stats,
        }
    }

    fn from_boundary(
        boundary: Vec<Vec2>,
        ccw: bool,
        duration_s: f64,
        opts: &TlroaOptions,
        period: Option<f64>,
        band: (f64, f64),
        stats: TraceStats,
    ) -> Result<Tlroa, Error> {
        let m = opts.metric;
        let scaled: Vec<Vec2> = boundary.iter().map(|v| m.scale(v)).collect();
        let index = BandIndex::new(
            scaled,
            ccw,
            period,
            (band.0 / m.x2_scale, band.1 / m.x2_scale),
        )?;
        let display = clip_to_band(&boundary, band);
        Ok(Tlroa {
            boundary,
            display,
            ccw,
            duration_s,
            level: opts.level,
            settle_s: opts.settle_s,
            boundary_tol: opts.boundary_tol,
            metric: m,
            period,
            covered_x2: band,
            compute_ms: 0.0,
            stats,
            index,
        })
    }

    /// The boundary inside the covered band, as a closed polygon in plane
    /// units (δ [rad], ω [rad/s] for the PLL): what plots, the viewer and
    /// boundary messages show.
    pub fn vertices(&self) -> &[Vec2] {
        &self.display
    }

    /// The whole traced boundary, plane units (coarse beyond the band).
    pub fn boundary(&self) -> &[Vec2] {
        &self.boundary
    }

    /// Number of boundary points traced.
    pub fn samples(&self) -> usize {
        self.boundary.len()
    }

    /// Segment copies in the query index (what a query's cost depends on).
    pub fn indexed_segments(&self) -> usize {
        self.index.indexed_segments()
    }

    /// Area inside the covered band in plane units (rad·rad/s for the PLL).
    pub fn area(&self) -> f64 {
        signed_area(&self.display).abs()
    }

    /// Whether `p`'s x₂ lies in the covered band (only there is anything claimed).
    #[inline]
    pub fn covers(&self, p: &Vec2) -> bool {
        p[1] >= self.covered_x2.0 && p[1] <= self.covered_x2.1
    }

    /// Signed distance to the boundary in [`Metric`] units, > 0 inside (any
    /// period copy). Outside the covered band it is negative (minus the
    /// distance to the band): nothing there is claimed stable.
    #[inline]
    pub fn signed_distance(&self, p: &Vec2) -> f64 {
        self.signed_distance_graded(p).0
    }

    /// As [`Self::signed_distance`], and how much its magnitude may exceed
    /// the true distance: 0 near the boundary (exact there) and outside
    /// the band, [`Self::distance_error_bound`] in the far field.
    #[inline]
    pub fn signed_distance_graded(&self, p: &Vec2) -> (f64, f64) {
        let (l, over) = self.index.lookup_graded(self.metric.scale(p));
        let d = match l {
            Lookup::Known(d) => d,
            Lookup::Unknown(d) => d.min(-f64::MIN_POSITIVE),
        };
        (
            d,
            if over {
                self.distance_error_bound()
            } else {
                0.0
            },
        )
    }

    /// Whether `p` is inside (any period copy of) the TLRoA.
    #[inline]
    pub fn contains(&self, p: &Vec2) -> bool {
        self.signed_distance(p) > 0.0
    }

    /// Far-field distance error bound (half a grid cell diagonal), [`Metric`] units.
    pub fn distance_error_bound(&self) -> f64 {
        self.index.cell_size() * std::f64::consts::FRAC_1_SQRT_2
    }

    /// From `from` (scaled) along `step` (scaled; its length is the reach)
    /// in [`NORMAL_SCAN_STEPS`] steps: the point farthest from the boundary
    /// (plane units, with its signed distance) before the sign of the first
    /// step's distance changes (another branch crossed) or the scan leaves
    /// the covered band. What a thin tongue is found and probed by
    /// ([`Self::has_thin_tongue`], `validate::validate_boundary`).
    pub fn normal_scan(&self, from: Vec2, step: Vec2) -> NormalScan {
        self.normal_scan_from(
            from,
            step,
            self.signed_distance(&self.scan_point(from, step, 1)),
        )
    }

    /// The plane point of step `j` of a [`Self::normal_scan`].
    fn scan_point(&self, from: Vec2, step: Vec2, j: usize) -> Vec2 {
        let q = from + step * (j as f64 / NORMAL_SCAN_STEPS as f64);
        Vec2::new(q[0], q[1] * self.metric.x2_scale)
    }

    /// A [`Self::normal_scan`] whose first step's signed distance, `first`,
    /// is known already.
    fn normal_scan_from(&self, from: Vec2, step: Vec2, first: f64) -> NormalScan {
        let at = |j: usize| self.scan_point(from, step, j);
        let mut scan = NormalScan {
            widest: None,
            crossed: false,
        };
        for j in 1..=NORMAL_SCAN_STEPS {
            let p = at(j);
            if !self.covers(&p) {
                break;
            }
            let sd = self.signed_distance(&p);
            if sd.signum() != first.signum() {
                scan.crossed = true;
                break;
            }
            if scan.widest.is_none_or(|(_, w)| sd.abs() > w.abs()) {
                scan.widest = Some((p, sd));
            }
        }
        scan
    }

    /// Whether the in-band boundary has a thin tongue or sliver: along the
    /// normal of some segment, another branch within [`TONGUE_REACH`]
    /// tolerances and the piece between them at least
    /// [`TONGUE_HALF_WIDTH`] tolerances from both (what
    /// `validate::validate_boundary` probes in its middle). The band's
    /// edges, put in by the clip, are not boundary and are passed over.
    pub fn has_thin_tongue(&self) -> bool {
        let (m, eps) = (self.metric, self.boundary_tol);
        let (lo, hi) = self.covered_x2;
        let v = &self.display;
        let n = v.len();
        for i in 0..n {
            let (pa, pb) = (v[i], v[(i + 1) % n]);
            if (pa[1] == lo && pb[1] == lo) || (pa[1] == hi && pb[1] == hi) {
                continue;
            }
            let (a, b) = (m.scale(&pa), m.scale(&pb));
            let d = b - a;
            if d.norm() == 0.0 {
                continue;
            }
            let normal = Vec2::new(-d[1], d[0]) / d.norm();
            let mid = 0.5 * (a + b);
            let reach = TONGUE_REACH * eps;
            for side in [-1.0, 1.0] {
                let step = normal * (side * reach);
                // Nothing else near on this side, the common case: one
                // lookup (the region is to the left of a counter-clockwise
                // boundary). Measured: 0.36–1.3 ms on the benchmark's sets
                // without tongues with a second lookup for this side's sign.
                let far = self.signed_distance(&self.scan_point(mid, step, NORMAL_SCAN_STEPS));
                let this_side = if self.ccw { side } else { -side };
                if far.signum() == this_side && far.abs() >= 0.5 * reach {
                    continue;
                }
                let first = self.signed_distance(&self.scan_point(mid, step, 1));
                if far.signum() == first.signum() && far.abs() >= 0.5 * reach {
                    continue;
                }
                let scan = self.normal_scan_from(mid, step, first);
                if scan.crossed
                    && scan
                        .widest
                        .is_some_and(|(_, sd)| sd.abs() >= TONGUE_HALF_WIDTH * eps)
                {
                    return true;
                }
            }
        }
        false
    }
}

/// Shoelace area, positive when counter-clockwise.
pub(super) fn signed_area(v: &[Vec2]) -> f64 {
    let n = v.len();
    0.5 * (0..n)
        .map(|i| {
            let j = (i + 1) % n;
            v[i][0] * v[j][1] - v[j][0] * v[i][1]
        })
        .sum::<f64>()
}

/// Sutherland–Hodgman clip of a closed polygon to `lo ≤ x₂ ≤ hi`.
fn clip_to_band(v: &[Vec2], (lo, hi): (f64, f64)) -> Vec<Vec2> {
    let clip = |poly: Vec<Vec2>, keep: &dyn Fn(&Vec2) -> bool, y: f64| -> Vec<Vec2> {
        let n = poly.len();
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let (ka, kb) = (keep(&a), keep(&b));
            if ka {
                out.push(a);
            }
            if ka != kb {
                let f = (y - a[1]) / (b[1] - a[1]);
                out.push(Vec2::new(a[0] + f * (b[0] - a[0]), y));
            }
        }
        out
    };
    let mut p = v.to_vec();
    if lo.is_finite() {
        p = clip(p, &|q| q[1] >= lo, lo);
    }
    if hi.is_finite() && !p.is_empty() {
        p = clip(p, &|q| q[1] <= hi, hi);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integration::integrate;
    use crate::model::{Mat2, ReversedVanDerPol};
    use rand::{Rng, SeedableRng};

    /// Forward from `p` (plane, t = 0) to `T`: inside `V ≤ c` there?
    fn settles<S: PlanarSystem>(
        sys: &S,
        v: &QuadraticLyapunov,
        level: f64,
        t_end: f64,
        p: &Vec2,
    ) -> Option<bool> {
        let tol = Tolerances {
            rtol: 1e-10,
            atol: 1e-12,
            h_max: 0.01,
            max_steps: 1_000_000,
        };
        let x = integrate(
            |t, x| sys.derivative(t, x),
            0.0,
            sys.from_plane(0.0, p),
            t_end,
            sys.breakpoints(),
            &tol,
        )
        .ok()?;
        Some(v.value_periodic(&sys.to_plane(t_end, &x), sys.period()) <= level)
    }

    #[test]
    fn membership_agrees_with_forward_simulation_on_the_paper_system() {
        use crate::model::pll::PostFault;
        use crate::model::Settings;
        let s = Settings::preset("paper-eq19").unwrap();
        let sys = PostFault::new(&s.system(), &s.scenario(), 28.4e3).unwrap();
        let v = QuadraticLyapunov::for_system(&sys, &Mat2::identity()).unwrap();
        let mut opts = TlroaOptions::new(0.001, 2.25, 0.02, 20.0);
        opts.band_x2 = Some((-120.0, 120.0));
        let tl = Tlroa::compute(&sys, &v, &opts).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(19);
        let (mut inside, mut outside) = (0, 0);
        for _ in 0..400 {
            let p = Vec2::new(rng.random_range(-4.0..8.0), rng.random_range(-110.0..110.0));
            let d = tl.signed_distance(&p);
            // Away from the boundary (5 tolerances): the sign is the truth.
            if d.abs() < 0.1 {
                continue;
            }
            let truth = settles(&sys, &v, 0.001, tl.duration_s, &p).unwrap();
            assert_eq!(truth, d > 0.0, "{p}: distance {d}");
            if truth {
                inside += 1
            } else {
                outside += 1
            }
        }
        assert!(
            inside > 20 && outside > 20,
            "{inside} inside, {outside} outside"
        );
        // Outside the band nothing is claimed.
        assert!(!tl.contains(&Vec2::new(0.0, 200.0)) && !tl.covers(&Vec2::new(0.0, 200.0)));
        assert!(tl.stats.settle_integrated_s <= 2.25 + 1e-9);
        // Stored and read back, the same answers.
        let back = Tlroa::from_stored(tl.to_stored()).unwrap();
        for k in 0..200 {
            let p = Vec2::new(-4.0 + 0.06 * k as f64, -100.0 + k as f64);
            assert_eq!(back.signed_distance(&p), tl.signed_distance(&p));
        }
    }

    #[test]
    fn a_stored_boundary_that_cannot_be_one_is_refused() {
        let sys = ReversedVanDerPol;
        let v = QuadraticLyapunov::for_system(&sys, &Mat2::new(1.0, -0.5, -0.5, 1.0)).unwrap();
        let opts = TlroaOptions::new(0.5, 2.0, 0.05, 1.0);
        let good = Tlroa::compute(&sys, &v, &opts).unwrap().to_stored();
        let mut s = good.clone();
        s.omega_rad_s.pop();
        assert!(Tlroa::from_stored(s).is_err());
        let mut s = good.clone();
        s.delta_rad[1] = f64::NAN;
        assert!(Tlroa::from_stored(s).is_err());
        let mut s = good.clone();
        s.delta_rad.truncate(2);
        s.omega_rad_s.truncate(2);
        assert!(Tlroa::from_stored(s).is_err());
        let mut s = good;
        s.covered_omega_rad_s = Some((1.0, -1.0));
        assert!(Tlroa::from_stored(s).is_err());
    }

    #[test]
    fn reversed_van_der_pol_tlroa_approaches_the_limit_cycle() {
        let sys = ReversedVanDerPol;
        let v = QuadraticLyapunov::for_system(&sys, &Mat2::new(1.0, -0.5, -0.5, 1.0)).unwrap();
        let mut opts = TlroaOptions::new(0.5, 40.0, 0.01, 1.0);
        opts.integration.rtol = 1e-10;
        opts.integration.atol = 1e-12;
        // 40 s around a slowly attracting cycle: more work than the default cap.
        opts.max_work = 20_000_000;
        let r = Tlroa::compute(&sys, &v, &opts).unwrap();
        let max_x1 = r.vertices().iter().map(|p| p[0].abs()).fold(0.0, f64::max);
        let max_x2 = r.vertices().iter().map(|p| p[1].abs()).fold(0.0, f64::max);
        assert!((max_x1 - 2.00862).abs() < 1e-3, "max|x1| = {max_x1}");
        assert!((max_x2 - 2.67844).abs() < 2e-3, "max|x2| = {max_x2}");
        assert!(r.contains(&Vec2::new(0.0, 0.0)));
        // Just inside and just outside the limit cycle's x₁ = 2.0086 at x₂ = 0.
        assert!(r.contains(&Vec2::new(1.9, 0.0)));
        assert!(!r.contains(&Vec2::new(2.1, 0.0)) && !r.contains(&Vec2::new(0.0, 2.8)));
        // The front converged long before 40 s: the rest was skipped.
        assert!(r.stats.settle_integrated_s < 40.0, "{:?}", r.stats);
        let n = r.samples();
        for i in 0..n {
            assert!(
                opts.metric
                    .distance(&r.boundary()[i], &r.boundary()[(i + 1) % n])
                    <= opts.boundary_tol
            );
        }
    }
}

//! Signed distance to a TLRoA's boundary, fast enough to call per measurement.
//!
//! Only the band of ω that post-clearing states can reach is indexed, and
//! on the cylinder: δ is folded into one period, so a boundary that winds
//! two dozen times around the cylinder costs the same per query as one
//! that does not. A uniform grid over [0, period) × band keeps, per cell,
//! the boundary segments that touch it (each with the multiple of the
//! period that moves it there) and the signed distance at the cell centre.
//!
//! Signs: a cell centre is inside if a period copy of it has an odd number
//! of crossings of the whole (lifted) boundary to its left; a query's sign
//! is its cell centre's, flipped by each crossing of [centre, query].
//! Distances are exact near the boundary (within [`EXACT_RINGS`] cells) and
//! within half a cell diagonal beyond. The backward image of the Lyapunov
//! ellipse is an embedded disk on the cylinder (the flow is a
//! diffeomorphism there), so the period copies never overlap and folding
//! loses nothing.
//!
//! Coordinates here are *scaled* plane coordinates (see [`super::Metric`]).

use crate::model::Vec2;
use crate::Error;

/// Rings of cells searched exactly around a query.
pub const EXACT_RINGS: usize = 2;
/// Cells in the grid: about one per segment, within these bounds. (4096
/// at the low end made the grid's distance transform 1.2 of the 8.1 ms of
/// a `paper-eq19` TLRoA; with 2048 the monitor's medians and the windows
/// stayed as they were, within the benches' noise.)
const MIN_CELLS: f64 = 2048.0;
const MAX_CELLS: f64 = 65536.0;

/// What a query found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lookup {
    /// Signed distance (> 0 inside), scaled units.
    Known(f64),
    /// Outside the covered band: nothing is claimed; the value is minus
    /// the distance to the band.
    Unknown(f64),
}

#[derive(Debug, Clone)]
pub struct BandIndex {
    /// The whole closed boundary, counter-clockwise, scaled, lifted (δ not folded).
    verts: Vec<Vec2>,
    period: Option<f64>,
    /// Covered band of scaled x₂.
    band: (f64, f64),
    lo: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    cell_start: Vec<u32>,
    /// Segment `i` (from vertex i to i + 1) shifted by `dx` along x₁.
    entries: Vec<(u32, f64)>,
    /// Signed distance at each cell centre, > 0 inside.
    center_sd: Vec<f64>,
    /// Scaled x₂ range whose every nearby segment is indexed, and the pad
    /// beyond the band that it reaches.
    indexed_x2: (f64, f64),
    #[cfg_attr(not(test), allow(dead_code))]
    pad: f64,
}

impl BandIndex {
    /// Index a closed boundary (first vertex not repeated) in scaled
    /// coordinates; `ccw` says which way round it runs; `band` the covered
    /// scaled x₂ range (infinite ends allowed).
    pub fn new(
        verts: Vec<Vec2>,
        ccw: bool,
        period: Option<f64>,
        band: (f64, f64),
    ) -> Result<Self, Error> {
        Self::build(verts, ccw, period, band, true)
    }

    /// As [`Self::new`] without the far field: only lookups near the
    /// boundary (exact, [`Self::lookup_graded`] says so) have a distance;
    /// the others only the sign. (The far field is most of the cost.)
    pub fn near_only(
        verts: Vec<Vec2>,
        ccw: bool,
        period: Option<f64>,
        band: (f64, f64),
    ) -> Result<Self, Error> {
        Self::build(verts, ccw, period, band, false)
    }

    fn build(
        mut verts: Vec<Vec2>,
        ccw: bool,
        period: Option<f64>,
        band: (f64, f64),
        far_field: bool,
    ) -> Result<Self, Error> {
        if verts.len() < 3
            || verts
                .iter()
                .any(|v| !(v[0].is_finite() && v[1].is_finite()))
        {
            return Err(Error::Boundary(
                "a TLRoA boundary needs three or more finite vertices".into(),
            ));
        }
        if !(band.0 < band.1) || period.is_some_and(|p| !(p > 0.0 && p.is_finite())) {
            return Err(Error::Boundary(format!(
                "empty band {band:?} or bad period"
            )));
        }
        if !ccw {
            verts.reverse();
        }
        let (mut blo, mut bhi) = (verts[0], verts[0]);
        for v in &verts {
            blo = blo.inf(v);
            bhi = bhi.sup(v);
        }
        // The y range indexed: the band where it is finite, the box where not.
        let y0 = band.0.max(blo[1] - 1e-9 * (1.0 + blo[1].abs()));
        let y1 = band.1.min(bhi[1] + 1e-9 * (1.0 + bhi[1].abs()));
        let (y0, y1) = if y0 < y1 {
            (y0, y1)
        } else {
            (band.0.max(blo[1]), band.0.max(blo[1]) + 1e-6)
        };
        let (x0, width) = match period {
            Some(p) => (0.0, p),
            None => (blo[0], (bhi[0] - blo[0]).max(1e-9)),
        };
        let height = y1 - y0;
        let target = (verts.len() as f64).clamp(MIN_CELLS, MAX_CELLS);
        let cell = (width * height / target)
            .sqrt()
            .max(1e-9 * width.max(height));
        // Beyond the edges, enough cells that a query inside the band finds
        // every segment within its exact rings (also those beyond the band).
        let pad = (EXACT_RINGS + 2) as f64 * cell;
        let lo = Vec2::new(x0 - pad, y0 - pad);
        let nx = ((width + 2.0 * pad) / cell).ceil() as usize + 1;
        let ny = ((height + 2.0 * pad) / cell).ceil() as usize + 1;
        let (gx0, gx1) = (lo[0], lo[0] + nx as f64 * cell);
        let (gy0, gy1) = (lo[1], lo[1] + ny as f64 * cell);
        let n = verts.len();
        let cell_of =
            |p: f64, o: f64, m: usize| (((p - o) / cell).floor().max(0.0) as usize).min(m - 1);
        let mut entries: Vec<(u32, f64)> = Vec::new();
        let mut boxes: Vec<(usize, usize, usize, usize)> = Vec::new();
        for i in 0..n {
            let (a, b) = (verts[i], verts[(i + 1) % n]);
            let (ylo, yhi) = (a[1].min(b[1]), a[1].max(b[1]));
            if yhi < gy0 || ylo > gy1 {
                continue;
            }
            let (xlo, xhi) = (a[0].min(b[0]), a[0].max(b[0]));
            let shifts: Vec<f64> = match period {
                Some(p) => {
                    let k0 = ((gx0 - xhi) / p).ceil() as i64;
                    let k1 = ((gx1 - xlo) / p).floor() as i64;
                    (k0..=k1).map(|k| k as f64 * p).collect()
                }
                None => vec![0.0],
            };
            for dx in shifts {
                let (i0, i1) = (cell_of(xlo + dx, gx0, nx), cell_of(xhi + dx, gx0, nx));
                let (j0, j1) = (cell_of(ylo, gy0, ny), cell_of(yhi, gy0, ny));
                entries.push((i as u32, dx));
                boxes.push((i0, i1, j0, j1));
            }
        }
        let mut counts = vec![0u32; nx * ny + 1];
        for &(i0, i1, j0, j1) in &boxes {
            for j in j0..=j1 {
                for ii in i0..=i1 {
                    counts[j * nx + ii + 1] += 1;
                }
            }
        }
        for k in 1..counts.len() {
            counts[k] += counts[k - 1];
        }
        let mut fill = counts.clone();
        let mut ids = vec![0u32; counts[nx * ny] as usize];
        for (e, &(i0, i1, j0, j1)) in boxes.iter().enumerate() {
            for j in j0..=j1 {
                for ii in i0..=i1 {
                    let c = j * nx + ii;
                    ids[fill[c] as usize] = e as u32;
                    fill[c] += 1;
                }
            }
        }
        // Cell lists hold entry ids; resolve them to (segment, shift) now.
        let mut idx = BandIndex {
            verts,
            period,
            band,
            lo,
            cell,
            nx,
            ny,
            cell_start: counts,
            entries: ids.iter().map(|&e| entries[e as usize]).collect(),
            center_sd: vec![0.0; nx * ny],
            indexed_x2: (gy0, gy1),
            pad,
        };
        idx.fill_center_distances(far_field);
        Ok(idx)
    }

    #[inline]
    fn cell_entries(&self, i: usize, j: usize) -> &[(u32, f64)] {
        let c = j * self.nx + i;
        &self.entries[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
    }

    #[inline]
    fn seg(&self, (s, dx): (u32, f64)) -> (Vec2, Vec2) {
        let s = s as usize;
        let d = Vec2::new(dx, 0.0);
        // (A branch, not `%`: no integer division per segment read, on the
        // lookup's path.)
        let next = if s + 1 == self.verts.len() { 0 } else { s + 1 };
        (self.verts[s] + d, self.verts[next] + d)
    }

    #[inline]
    fn center(&self, i: usize, j: usize) -> Vec2 {
        self.lo + Vec2::new((i as f64 + 0.5) * self.cell, (j as f64 + 0.5) * self.cell)
    }

    /// Nearest segment to `q` within `max_rings` rings of cell (i, j), its
    /// distance, and whether no segment outside could be nearer.
    fn ring_nearest(
        &self,
        q: Vec2,
        i: usize,
        j: usize,
        max_rings: usize,
    ) -> (f64, Option<(u32, f64)>, bool) {
        let mut best = (f64::INFINITY, None);
        let max_r = self.nx.max(self.ny);
        // How far q is inside its own cell: ring r's box reaches at least
        // r cells plus this beyond q on every side, so a segment not yet
        // seen is at least that far.
        let own = {
            let (cx, cy) = (
                self.lo[0] + i as f64 * self.cell,
                self.lo[1] + j as f64 * self.cell,
            );
            let (dx, dy) = (q[0] - cx, q[1] - cy);
            dx.min(self.cell - dx).min(dy).min(self.cell - dy).max(0.0)
        };
        for r in 0..=max_rings.min(max_r) {
            let (i0, i1) = (i.saturating_sub(r), (i + r).min(self.nx - 1));
            let (j0, j1) = (j.saturating_sub(r), (j + r).min(self.ny - 1));
            for jj in j0..=j1 {
                for ii in i0..=i1 {
                    if r > 0 && jj != j0 && jj != j1 && ii != i0 && ii != i1 {
                        continue;
                    }
                    for &e in self.cell_entries(ii, jj) {
                        let (a, b) = self.seg(e);
                        let d = point_segment_distance(q, a, b);
                        if d < best.0 {
                            best = (d, Some(e));
                        }
                    }
                }
            }
            if best.0 <= r as f64 * self.cell + own {
                return (best.0, best.1, true);
            }
        }
        (best.0, best.1, max_rings >= max_r)
    }

    /// Signed distances at cell centres; without the far field only their
    /// signs (the magnitudes ∞: lookups that need them are not exact).
    fn fill_center_distances(&mut self, far_field: bool) {
        let dist = if far_field {
            self.center_distances()
        } else {
            vec![f64::INFINITY; self.nx * self.ny]
        };
        self.fill_signs(&dist);
    }

    /// Distances at cell centres: exact in cells that hold segments, then
    /// propagated with the nearest segment by a forward and a backward
    /// raster sweep (a vector distance transform), walking along the
    /// boundary while that gets nearer.
    fn center_distances(&self) -> Vec<f64> {
        let n = self.verts.len() as u32;
        let (nx, ny) = (self.nx, self.ny);
        const NONE: (u32, f64) = (u32::MAX, 0.0);
        let mut nearest = vec![NONE; nx * ny];
        let mut dist = vec![f64::INFINITY; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let c = self.center(i, j);
                for &e in self.cell_entries(i, j) {
                    let (a, b) = self.seg(e);
                    let d = point_segment_distance(c, a, b);
                    if d < dist[j * nx + i] {
                        dist[j * nx + i] = d;
                        nearest[j * nx + i] = e;
                    }
                }
            }
        }
        // Each segment's start, direction and 1/length² (the walks below
        // read thousands of segments each; no division per read).
        let segs: Vec<(Vec2, Vec2, f64)> = (0..self.verts.len())
            .map(|k| {
                let (a, b) = self.seg((k as u32, 0.0));
                let ab = b - a;
                let len2 = ab.norm_squared();
                (a, ab, if len2 > 0.0 { 1.0 / len2 } else { 0.0 })
            })
            .collect();
        // A neighbour's nearest segment `s`, and the walk along the boundary
        // from it while that gets nearer (squared distances: the order is
        // the same without the roots).
        let relax = |me: &Self,
                     i: usize,
                     j: usize,
                     s: (u32, f64),
                     nearest: &mut Vec<(u32, f64)>,
                     dist: &mut Vec<f64>| {
            if s.0 == u32::MAX || s == nearest[j * nx + i] {
                return;
            }
            let c = me.center(i, j);
            let seg_d = |(k, dx): (u32, f64)| {
                let (a, ab, inv) = segs[k as usize];
                let ca = c - Vec2::new(a[0] + dx, a[1]);
                let t = (ca.dot(&ab) * inv).clamp(0.0, 1.0);
                (ca - ab * t).norm_squared()
            };
            let (mut best_s, mut best_d) = (s, seg_d(s));
            for forward in [true, false] {
                // Back from where the walk forwards got to is where it came
                // from, and farther.
                if !forward && best_s != s {
                    break;
                }
                let mut k = best_s;
                loop {
                    let next = if forward {
                        (if k.0 + 1 == n { 0 } else { k.0 + 1 }, k.1)
                    } else {
                        (if k.0 == 0 { n - 1 } else { k.0 - 1 }, k.1)
                    };
                    let d = seg_d(next);
                    if d < best_d {
                        best_d = d;
                        best_s = next;
                        k = next;
                    } else {
                        break;
                    }
                }
            }
            let best_d = best_d.sqrt();
            if best_d < dist[j * nx + i] {
                dist[j * nx + i] = best_d;
                nearest[j * nx + i] = best_s;
            }
        };
        let at = |nearest: &Vec<(u32, f64)>, ni: isize, nj: isize| {
            if ni < 0 || nj < 0 || ni as usize >= nx || nj as usize >= ny {
                NONE
            } else {
                nearest[nj as usize * nx + ni as usize]
            }
        };
        // Forward (rows up, s = 1) then backward (rows down, s = −1): each
        // row first from the row before and the cell behind, then from the
        // cell ahead on the way back.
        for s in [1isize, -1] {
            let rows: Vec<usize> = if s > 0 {
                (0..ny).collect()
            } else {
                (0..ny).rev().collect()
            };
            let ahead = |i: usize| if s > 0 { i } else { nx - 1 - i };
            for &j in &rows {
                for i in (0..nx).map(ahead) {
                    // Neighbours often share their nearest segment; the walk
                    // from one is the same each time, so each is tried once.
                    let mut tried = [NONE; 4];
                    for (k, (di, dj)) in [(-s, 0), (-s, -s), (0, -s), (s, -s)]
                        .into_iter()
                        .enumerate()
                    {
                        let cand = at(&nearest, i as isize + di, j as isize + dj);
                        if tried[..k].contains(&cand) {
                            continue;
                        }
                        tried[k] = cand;
                        relax(self, i, j, cand, &mut nearest, &mut dist);
                    }
                }
                for i in (0..nx).rev().map(ahead) {
                    let cand = at(&nearest, i as isize + s, j as isize);
                    relax(self, i, j, cand, &mut nearest, &mut dist);
                }
            }
        }
        dist
    }

    /// Signs at cell centres, on the distances `dist`: per row, the
    /// crossings of the whole lifted boundary with the row's line.
    fn fill_signs(&mut self, dist: &[f64]) {
        let (nx, ny) = (self.nx, self.ny);
        // Signs: per row, the crossings of the whole lifted boundary with
        // the row's line; a centre is inside if any period copy of it has
        // an odd number of crossings to its left (the copies never overlap).
        // The crossings of each row, found from each segment's rows (not
        // every segment tested against every row).
        let row_y = |j: usize| self.lo[1] + (j as f64 + 0.5) * self.cell;
        let mut rows: Vec<Vec<f64>> = vec![Vec::new(); ny];
        let nv = self.verts.len();
        for k in 0..nv {
            let (a, b) = (
                self.verts[k],
                self.verts[if k + 1 == nv { 0 } else { k + 1 }],
            );
            let (ylo, yhi) = (a[1].min(b[1]), a[1].max(b[1]));
            // Rows whose centre line may lie in [ylo, yhi), one either side
            // for rounding; the test below is the exact one.
            let at = |y: f64| ((y - self.lo[1]) / self.cell - 0.5).floor();
            let j0 = at(ylo).max(0.0) as usize;
            let j1 = (at(yhi) + 1.0).clamp(0.0, (ny - 1) as f64) as usize;
            if !(ylo <= yhi) || j0 >= ny {
                continue;
            }
            for (j, row) in rows.iter_mut().enumerate().take(j1 + 1).skip(j0) {
                let y = row_y(j);
                if (a[1] > y) != (b[1] > y) {
                    row.push(a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
                }
            }
        }
        for (j, xs) in rows.iter_mut().enumerate() {
            xs.sort_by(f64::total_cmp);
            let xs = &*xs;
            let odd = |x: f64| xs.partition_point(|&c| c < x) % 2 == 1;
            for i in 0..nx {
                let x = self.center(i, j)[0];
                let inside = match (self.period, xs.first(), xs.last()) {
                    (_, None, _) | (_, _, None) => false,
                    (None, _, _) => odd(x),
                    (Some(p), Some(&lo), Some(&hi)) => {
                        let k0 = ((lo - x) / p).floor() as i64;
                        let k1 = ((hi - x) / p).ceil() as i64;
                        (k0..=k1).any(|k| odd(x + k as f64 * p))
                    }
                };
                let d = dist[j * nx + i];
                self.center_sd[j * nx + i] = if inside { d } else { -d };
            }
        }
    }

    /// Signed distance (> 0 inside) of a scaled plane point, or
    /// [`Lookup::Unknown`] outside the covered band.
    pub fn lookup(&self, q: Vec2) -> Lookup {
        self.lookup_graded(q).0
    }

    /// As [`Self::lookup`], and whether the distance may exceed the true
    /// one (by up to half a cell diagonal: a far-field value, read off the
    /// cell centre); when not, it is exact or a lower bound.
    pub fn lookup_graded(&self, q: Vec2) -> (Lookup, bool) {
        if !(q[0].is_finite() && q[1].is_finite()) {
            return (Lookup::Unknown(f64::NEG_INFINITY), false);
        }
        if q[1] < self.band.0 || q[1] > self.band.1 {
            return (
                Lookup::Unknown(-(self.band.0 - q[1]).max(q[1] - self.band.1)),
                false,
            );
        }
        let q = fold(q, self.period);
        let fx = (q[0] - self.lo[0]) / self.cell;
        let fy = (q[1] - self.lo[1]) / self.cell;
        if fx < 0.0 || fy < 0.0 || fx >= self.nx as f64 || fy >= self.ny as f64 {
            return (Lookup::Known(self.outside_distance(q)), false);
        }
        let (i, j) = (fx as usize, fy as usize);
        let c = j * self.nx + i;
        let center = self.center(i, j);
        let mut inside = self.center_sd[c] > 0.0;
        for &e in self.cell_entries(i, j) {
            let (a, b) = self.seg(e);
            if segments_cross(center, q, a, b) {
                inside = !inside;
            }
        }
        let (d, _, exact) = self.ring_nearest(q, i, j, EXACT_RINGS);
        let d = if exact {
            d
        } else {
            d.min(self.center_sd[c].abs())
        };
        // Segments beyond the indexed x₂ range are not seen; they are at
        // least this far, so the distance stays a lower bound there.
        let below = if self.band.0.is_finite() {
            q[1] - self.indexed_x2.0
        } else {
            f64::INFINITY
        };
        let above = if self.band.1.is_finite() {
            self.indexed_x2.1 - q[1]
        } else {
            f64::INFINITY
        };
        let d = d.min(below.min(above).max(0.0));
        (Lookup::Known(if inside { d } else { -d }), !exact)
    }

    /// Beyond the grid (and so outside the boundary): a lower bound on the
    /// distance (never farther than the truth, so a scan that steps by the
    /// distance cannot step over the boundary).
    fn outside_distance(&self, q: Vec2) -> f64 {
        let hi = self.lo + Vec2::new(self.nx as f64, self.ny as f64) * self.cell;
        let eps = 1e-9 * self.cell;
        let clamped = Vec2::new(
            q[0].clamp(self.lo[0] + eps, hi[0] - eps),
            q[1].clamp(self.lo[1] + eps, hi[1] - eps),
        );
        let inner = match self.lookup(clamped) {
            Lookup::Known(d) | Lookup::Unknown(d) => d.abs(),
        };
        let gap = (q - clamped).norm();
        let far_err = self.cell * std::f64::consts::FRAC_1_SQRT_2;
        -gap.max(inner - far_err - gap)
    }

    /// The grid's box (lo, hi), scaled units (for tests).
    #[cfg(test)]
    fn bounds(&self) -> (Vec2, Vec2) {
        (
            self.lo,
            self.lo + Vec2::new(self.nx as f64, self.ny as f64) * self.cell,
        )
    }

    /// Cell size in scaled units: the far-field distance error is ≤ half its diagonal.
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    /// Number of indexed segment copies (the cost of the index, not of a query).
    pub fn indexed_segments(&self) -> usize {
        self.entries.len()
    }
}

/// `q` with x₁ in [0, period), if there is a period.
#[inline]
pub fn fold(q: Vec2, period: Option<f64>) -> Vec2 {
    match period {
        Some(p) => Vec2::new(q[0].rem_euclid(p), q[1]),
        None => q,
    }
}

#[inline]
pub fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Proper crossing of segments [p, q] and [a, b] (half-open on a's side so a
/// shared vertex is counted once).
#[inline]
fn segments_cross(p: Vec2, q: Vec2, a: Vec2, b: Vec2) -> bool {
    let orient =
        |u: Vec2, v: Vec2, w: Vec2| (v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]);
    let d1 = orient(a, b, p);
    let d2 = orient(a, b, q);
    let d3 = orient(p, q, a);
    let d4 = orient(p, q, b);
    ((d1 > 0.0) != (d2 > 0.0)) && ((d3 > 0.0) != (d4 > 0.0))
}

/// Crossing-number point-in-polygon test, brute force (for tests and checks).
pub fn contains_brute(verts: &[Vec2], q: Vec2) -> bool {
    let n = verts.len();
    let mut inside = false;
    for i in 0..n {
        let a = verts[i];
        let b = verts[(i + 1) % n];
        if (a[1] > q[1]) != (b[1] > q[1]) {
            let x = a[0] + (q[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if q[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Brute-force signed distance (for tests and checks).
pub fn signed_distance_brute(verts: &[Vec2], q: Vec2) -> f64 {
    let n = verts.len();
    let d = (0..n)
        .map(|i| point_segment_distance(q, verts[i], verts[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min);
    if contains_brute(verts, q) {
        d
    } else {
        -d
    }
}

/// Brute-force signed distance over the period copies (for tests).
pub fn signed_distance_periodic_brute(verts: &[Vec2], q: Vec2, period: Option<f64>) -> f64 {
    let Some(p) = period else {
        return signed_distance_brute(verts, q);
    };
    let (lo, hi) = verts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v[0]), b.max(v[0]))
        });
    let mut best = f64::NEG_INFINITY;
    let k0 = ((lo - q[0]) / p).floor() as i64 - 1;
    let k1 = ((hi - q[0]) / p).ceil() as i64 + 1;
    let mut inside = false;
    let mut dmin = f64::INFINITY;
    for k in k0..=k1 {
        let s = signed_distance_brute(verts, Vec2::new(q[0] + k as f64 * p, q[1]));
        inside |= s > 0.0;
        dmin = dmin.min(s.abs());
        best = best.max(s);
    }
    if inside {
        best
    } else {
        -dmin
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn star(n: usize) -> Vec<Vec2> {
        (0..n)
            .map(|k| {
                let t = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                let r = 1.0 + 0.5 * (5.0 * t).sin() + 0.2 * (17.0 * t).cos();
                Vec2::new(3.0 * r * t.cos(), r * t.sin())
            })
            .collect()
    }

    /// A strip that winds `turns` times around a cylinder of period 2π:
    /// out along a helix-like band and back just above it.
    fn winding_strip(turns: f64, n: usize) -> Vec<Vec2> {
        let len = turns * std::f64::consts::TAU;
        let mut v: Vec<Vec2> = (0..n)
            .map(|k| {
                let x = len * k as f64 / (n - 1) as f64;
                Vec2::new(x, 0.25 * x + 0.3 * (3.0 * x).sin())
            })
            .collect();
        let back: Vec<Vec2> = v
            .iter()
            .rev()
            .map(|p| Vec2::new(p[0], p[1] + 0.6))
            .collect();
        v.extend(back);
        v
    }

    fn check(v: &[Vec2], period: Option<f64>, band: (f64, f64), queries: &[Vec2]) {
        let idx = BandIndex::new(v.to_vec(), true, period, band).unwrap();
        let far_err = idx.cell_size() * std::f64::consts::FRAC_1_SQRT_2 + 1e-12;
        for &q in queries {
            let want = signed_distance_periodic_brute(v, q, period);
            match idx.lookup(q) {
                Lookup::Unknown(_) => assert!(q[1] < band.0 || q[1] > band.1, "{q}"),
                Lookup::Known(got) => {
                    assert_eq!(want > 0.0, got > 0.0, "sign at {q}: {want} vs {got}");
                    let (lo, hi) = idx.bounds();
                    let folded = period.map_or(q[0], |p| q[0].rem_euclid(p));
                    if folded < lo[0] || q[1] < lo[1] || folded >= hi[0] || q[1] >= hi[1] {
                        assert!(
                            got.abs() <= want.abs() + 1e-12,
                            "outside {q}: {want} vs {got}"
                        );
                    } else if (q[1] - band.0).min(band.1 - q[1]) < want.abs() + idx.pad {
                        // Near the band's edge the boundary beyond it is not
                        // indexed: a lower bound.
                        assert!(
                            got.abs() <= want.abs() + far_err,
                            "edge {q}: {want} vs {got}"
                        );
                    } else if want.abs() < EXACT_RINGS as f64 * idx.cell_size() {
                        assert!((want - got).abs() < 1e-9, "near {q}: {want} vs {got}");
                    } else {
                        assert!((want - got).abs() <= far_err, "far {q}: {want} vs {got}");
                    }
                }
            }
        }
    }

    #[test]
    fn plane_index_agrees_with_brute_force() {
        let v = star(1500);
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let qs: Vec<Vec2> = (0..20_000)
            .map(|_| Vec2::new(rng.random_range(-6.0..6.0), rng.random_range(-2.5..2.5)))
            .collect();
        check(&v, None, (f64::NEG_INFINITY, f64::INFINITY), &qs);
        let idx =
            BandIndex::new(v.clone(), true, None, (f64::NEG_INFINITY, f64::INFINITY)).unwrap();
        assert!(matches!(idx.lookup(Vec2::new(40.0, 1.0)), Lookup::Known(d) if d < -30.0));
        assert!(matches!(
            idx.lookup(Vec2::new(f64::NAN, 0.0)),
            Lookup::Unknown(_)
        ));
        // The same polygon the other way round, told so, reads the same.
        let mut r = v.clone();
        r.reverse();
        let idx_r = BandIndex::new(r, false, None, (f64::NEG_INFINITY, f64::INFINITY)).unwrap();
        for q in qs.iter().take(500) {
            assert_eq!(idx.lookup(*q), idx_r.lookup(*q));
        }
    }

    #[test]
    fn without_the_far_field_the_signs_and_the_exact_distances_are_the_same() {
        let v = winding_strip(6.0, 4000);
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        let (p, band) = (Some(std::f64::consts::TAU), (1.0, 7.0));
        let full = BandIndex::new(v.clone(), true, p, band).unwrap();
        let near = BandIndex::near_only(v, true, p, band).unwrap();
        let mut exact = 0;
        for _ in 0..3000 {
            let q = Vec2::new(rng.random_range(-20.0..60.0), rng.random_range(0.0..8.0));
            let (a, b) = (full.lookup_graded(q), near.lookup_graded(q));
            match (a.0, b.0) {
                (Lookup::Known(x), Lookup::Known(y)) => {
                    assert_eq!(x > 0.0, y > 0.0, "sign at {q}");
                    // Exact ones are equal; the others are not claimed.
                    if !b.1 {
                        assert_eq!((x, a.1), (y, false), "at {q}");
                        exact += 1;
                    }
                }
                (x, y) => assert_eq!(x, y, "at {q}"),
            }
        }
        assert!(exact > 1000, "{exact}");
    }

    #[test]
    fn a_strip_winding_around_the_cylinder_folds_onto_one_period() {
        let v = winding_strip(6.0, 4000);
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let band = (1.0, 7.0);
        let qs: Vec<Vec2> = (0..3000)
            .map(|_| Vec2::new(rng.random_range(-20.0..60.0), rng.random_range(0.0..8.0)))
            .collect();
        check(&v, Some(std::f64::consts::TAU), band, &qs);
        let idx = BandIndex::new(v, true, Some(std::f64::consts::TAU), band).unwrap();
        // One period wide, whatever the strip's length.
        assert!(idx.nx as f64 * idx.cell < std::f64::consts::TAU + 10.0 * idx.cell);
    }

    #[test]
    fn degenerate_input_is_refused() {
        let band = (f64::NEG_INFINITY, f64::INFINITY);
        assert!(BandIndex::new(vec![Vec2::zeros(); 2], true, None, band).is_err());
        let mut v = star(10);
        v[3][0] = f64::NAN;
        assert!(BandIndex::new(v, true, None, band).is_err());
        assert!(BandIndex::new(star(10), true, None, (1.0, 0.0)).is_err());
    }
}

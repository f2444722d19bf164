//! Signed distance to a closed polygon, fast enough to call per measurement.
//!
//! A uniform grid over the polygon's bounding box keeps, per cell, the
//! segments that touch it (CSR arrays) and the exact signed distance at the
//! cell centre. A query near the boundary is exact: its sign comes from the
//! centre's sign and the parity of crossings between centre and query with
//! the cell's own segments, its distance from a ring search of nearby cells.
//! Far from the boundary (beyond [`EXACT_RINGS`] cells) the distance is the
//! centre's, within half a cell diagonal; the sign is always exact.
//!
//! Coordinates here are *scaled* plane coordinates (see [`super::Metric`]).

use crate::model::Vec2;

/// Rings of cells searched exactly around a query.
pub const EXACT_RINGS: usize = 2;
/// Cells along the longer side of the box.
const CELLS_LONG_SIDE: usize = 96;

#[derive(Debug, Clone)]
pub struct PolygonIndex {
    verts: Vec<Vec2>,
    lo: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    cell_start: Vec<u32>,
    seg_ids: Vec<u32>,
    /// Signed distance at each cell centre, > 0 inside.
    center_sd: Vec<f64>,
}

impl PolygonIndex {
    /// Index a closed polygon (first vertex not repeated), in scaled coordinates.
    pub fn new(verts: Vec<Vec2>) -> Self {
        assert!(verts.len() >= 3, "a polygon needs three vertices");
        let mut lo = verts[0];
        let mut hi = verts[0];
        for v in &verts {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        let ext = hi - lo;
        let long = ext.max().max(1e-9);
        let cell = long / CELLS_LONG_SIDE as f64;
        // One cell of margin each side so the boundary never touches the grid edge.
        let lo = lo - Vec2::new(cell, cell);
        let nx = (ext[0] / cell).ceil() as usize + 2;
        let ny = (ext[1] / cell).ceil() as usize + 2;
        let n = verts.len();
        // Bin segments by the cells their bounding box touches.
        let cell_of =
            |p: f64, o: f64, m: usize| (((p - o) / cell).floor().max(0.0) as usize).min(m - 1);
        let mut counts = vec![0u32; nx * ny + 1];
        let mut ranges = Vec::with_capacity(n);
        for i in 0..n {
            let a = verts[i];
            let b = verts[(i + 1) % n];
            let (i0, i1) = (
                cell_of(a[0].min(b[0]), lo[0], nx),
                cell_of(a[0].max(b[0]), lo[0], nx),
            );
            let (j0, j1) = (
                cell_of(a[1].min(b[1]), lo[1], ny),
                cell_of(a[1].max(b[1]), lo[1], ny),
            );
            ranges.push((i0, i1, j0, j1));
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
        let mut seg_ids = vec![0u32; counts[nx * ny] as usize];
        for (s, &(i0, i1, j0, j1)) in ranges.iter().enumerate() {
            for j in j0..=j1 {
                for ii in i0..=i1 {
                    let c = j * nx + ii;
                    seg_ids[fill[c] as usize] = s as u32;
                    fill[c] += 1;
                }
            }
        }
        let mut idx = PolygonIndex {
            verts,
            lo,
            cell,
            nx,
            ny,
            cell_start: counts,
            seg_ids,
            center_sd: vec![0.0; nx * ny],
        };
        idx.fill_center_distances();
        idx
    }

    /// Exact signs by scanline per row. Distances: exact in cells that hold
    /// segments, then propagated with the nearest segment's id by a forward
    /// and a backward raster sweep (a vector distance transform): O(cells),
    /// within half a cell diagonal of the true distance (tested; a second
    /// pair of sweeps cost 2× and changed nothing the test sees).
    fn fill_center_distances(&mut self) {
        let n = self.verts.len();
        let (nx, ny) = (self.nx, self.ny);
        let center = |i: usize, j: usize| {
            self.lo + Vec2::new((i as f64 + 0.5) * self.cell, (j as f64 + 0.5) * self.cell)
        };
        let mut nearest = vec![u32::MAX; nx * ny];
        let mut dist = vec![f64::INFINITY; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let c = center(i, j);
                for &s in self.cell_segments(i, j) {
                    let (a, b) = self.seg(s);
                    let d = point_segment_distance(c, a, b);
                    if d < dist[j * nx + i] {
                        dist[j * nx + i] = d;
                        nearest[j * nx + i] = s;
                    }
                }
            }
        }
        let relax = |i: usize,
                     j: usize,
                     ni: isize,
                     nj: isize,
                     nearest: &mut Vec<u32>,
                     dist: &mut Vec<f64>| {
            if ni < 0 || nj < 0 || ni as usize >= nx || nj as usize >= ny {
                return;
            }
            let s = nearest[nj as usize * nx + ni as usize];
            // Nothing new to learn from a neighbour with the same nearest segment.
            if s == u32::MAX || s == nearest[j * nx + i] {
                return;
            }
            // The neighbour's nearest segment, then walk along the polygon
            // while that gets nearer: the nearest point moves continuously.
            let c = center(i, j);
            let seg_d = |k: u32| {
                let (a, b) = self.seg(k);
                point_segment_distance(c, a, b)
            };
            let (mut best_s, mut best_d) = (s, seg_d(s));
            for step in [1, n as u32 - 1] {
                let mut k = best_s;
                loop {
                    let next = (k + step) % n as u32;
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
            if best_d < dist[j * nx + i] {
                dist[j * nx + i] = best_d;
                nearest[j * nx + i] = best_s;
            }
        };
        {
            for j in 0..ny {
                for i in 0..nx {
                    let (ii, jj) = (i as isize, j as isize);
                    for (di, dj) in [(-1, 0), (-1, -1), (0, -1), (1, -1)] {
                        relax(i, j, ii + di, jj + dj, &mut nearest, &mut dist);
                    }
                }
                for i in (0..nx).rev() {
                    relax(i, j, i as isize + 1, j as isize, &mut nearest, &mut dist);
                }
            }
            for j in (0..ny).rev() {
                for i in (0..nx).rev() {
                    let (ii, jj) = (i as isize, j as isize);
                    for (di, dj) in [(1, 0), (1, 1), (0, 1), (-1, 1)] {
                        relax(i, j, ii + di, jj + dj, &mut nearest, &mut dist);
                    }
                }
                for i in 0..nx {
                    relax(i, j, i as isize - 1, j as isize, &mut nearest, &mut dist);
                }
            }
        }
        let mut xs: Vec<f64> = Vec::new();
        for j in 0..ny {
            let y = self.lo[1] + (j as f64 + 0.5) * self.cell;
            xs.clear();
            for i in 0..n {
                let a = self.verts[i];
                let b = self.verts[(i + 1) % n];
                if (a[1] > y) != (b[1] > y) {
                    xs.push(a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
                }
            }
            xs.sort_by(f64::total_cmp);
            for i in 0..nx {
                let x = self.lo[0] + (i as f64 + 0.5) * self.cell;
                let inside = xs.partition_point(|&c| c < x) % 2 == 1;
                let d = dist[j * nx + i];
                self.center_sd[j * nx + i] = if inside { d } else { -d };
            }
        }
    }

    #[inline]
    fn cell_segments(&self, i: usize, j: usize) -> &[u32] {
        let c = j * self.nx + i;
        &self.seg_ids[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
    }

    #[inline]
    fn seg(&self, s: u32) -> (Vec2, Vec2) {
        let s = s as usize;
        (self.verts[s], self.verts[(s + 1) % self.verts.len()])
    }

    /// Distance to the nearest segment found within `max_rings` rings of
    /// cell (i, j), and whether it is exact (no segment outside could be nearer).
    fn ring_distance(&self, q: Vec2, i: usize, j: usize, max_rings: usize) -> (f64, bool) {
        let mut best = f64::INFINITY;
        let max_r = self.nx.max(self.ny);
        for r in 0..=max_rings.min(max_r) {
            let (i0, i1) = (i.saturating_sub(r), (i + r).min(self.nx - 1));
            let (j0, j1) = (j.saturating_sub(r), (j + r).min(self.ny - 1));
            for jj in j0..=j1 {
                for ii in i0..=i1 {
                    // Only the ring's border cells are new.
                    if r > 0 && jj != j0 && jj != j1 && ii != i0 && ii != i1 {
                        continue;
                    }
                    for &s in self.cell_segments(ii, jj) {
                        let (a, b) = self.seg(s);
                        best = best.min(point_segment_distance(q, a, b));
                    }
                }
            }
            if best <= r as f64 * self.cell {
                return (best, true);
            }
        }
        (best, false)
    }

    /// Signed distance (> 0 inside) in scaled units.
    pub fn signed_distance(&self, q: Vec2) -> f64 {
        let fx = (q[0] - self.lo[0]) / self.cell;
        let fy = (q[1] - self.lo[1]) / self.cell;
        if fx < 0.0
            || fy < 0.0
            || fx >= self.nx as f64
            || fy >= self.ny as f64
            || !fx.is_finite()
            || !fy.is_finite()
        {
            return self.outside_distance(q);
        }
        let (i, j) = (fx as usize, fy as usize);
        let c = j * self.nx + i;
        let center =
            self.lo + Vec2::new((i as f64 + 0.5) * self.cell, (j as f64 + 0.5) * self.cell);
        // Sign: centre's sign flipped by each crossing of [centre, q].
        let mut inside = self.center_sd[c] > 0.0;
        for &s in self.cell_segments(i, j) {
            let (a, b) = self.seg(s);
            if segments_cross(center, q, a, b) {
                inside = !inside;
            }
        }
        let (d, exact) = self.ring_distance(q, i, j, EXACT_RINGS);
        let d = if exact {
            d
        } else {
            d.min(self.center_sd[c].abs())
        };
        if inside {
            d
        } else {
            -d
        }
    }

    /// Outside the grid (and so outside the polygon): a lower bound on the
    /// distance from the box, plus the distance at the nearest grid point.
    fn outside_distance(&self, q: Vec2) -> f64 {
        if !q[0].is_finite() || !q[1].is_finite() {
            return f64::NEG_INFINITY;
        }
        let hi = self.lo + Vec2::new(self.nx as f64, self.ny as f64) * self.cell;
        let eps = 1e-9 * self.cell;
        let clamped = Vec2::new(
            q[0].clamp(self.lo[0] + eps, hi[0] - eps),
            q[1].clamp(self.lo[1] + eps, hi[1] - eps),
        );
        -((q - clamped).norm() + self.signed_distance(clamped).abs())
    }

    /// Cell size in scaled units: the far-field distance error is ≤ half its diagonal.
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    /// Bounding box (lo, hi) of the indexed grid, scaled units.
    pub fn bounds(&self) -> (Vec2, Vec2) {
        (
            self.lo,
            self.lo + Vec2::new(self.nx as f64, self.ny as f64) * self.cell,
        )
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

    #[test]
    fn index_agrees_with_brute_force() {
        let v = star(1500);
        let idx = PolygonIndex::new(v.clone());
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let far_err = idx.cell_size() * std::f64::consts::FRAC_1_SQRT_2 + 1e-12;
        for _ in 0..20_000 {
            let q = Vec2::new(rng.random_range(-6.0..6.0), rng.random_range(-2.5..2.5));
            let want = signed_distance_brute(&v, q);
            let got = idx.signed_distance(q);
            assert_eq!(want > 0.0, got > 0.0, "sign at {q}: {want} vs {got}");
            let (lo, hi) = idx.bounds();
            if q[0] < lo[0] || q[1] < lo[1] || q[0] >= hi[0] || q[1] >= hi[1] {
                // Outside the grid: a bound from the triangle inequality, never too close.
                assert!(got <= want + far_err, "outside {q}: {want} vs {got}");
            } else if want.abs() < EXACT_RINGS as f64 * idx.cell_size() {
                assert!((want - got).abs() < 1e-12, "near {q}: {want} vs {got}");
            } else {
                assert!((want - got).abs() <= far_err, "far {q}: {want} vs {got}");
            }
        }
        // Far outside the grid: negative, and a true lower bound in magnitude.
        let q = Vec2::new(40.0, 1.0);
        assert!(idx.signed_distance(q) < -30.0);
        assert!(idx.signed_distance(Vec2::new(f64::NAN, 0.0)) < 0.0);
    }
}

//! What lies between a TLRoA's windings on the cylinder, by brute force.
//!
//! `examples/cylinder_cover` counts the vertices whose both sides, two
//! tolerances off along the normal, are inside the region on the cylinder.
//! The region is the backward image of an embedded disk (the ellipse) under
//! a diffeomorphism of the cylinder, so its period copies cannot overlap:
//! between such a vertex and the copy beyond it there must be a gap of
//! states that do *not* settle in time, narrower than two tolerances. This
//! scans the normal of a sample of those vertices finely on the polygon,
//! measures the gaps and the strips it shows, and simulates the middle of
//! every run forward (rtol 10⁻¹⁰, `validate::time_limited_stable`): are the
//! gaps real, and how wide are they?
//!
//!     cargo run --release --no-default-features --example thin_gaps [-- SET...]
//!
//! SET: names of the benchmark's sets (default: `space-1 space-4 space-6`).

use rayon::prelude::*;
use tlroa::model::{PlanarSystem, Vec2};
use tlroa::table::TlroaTable;
use tlroa::validate::time_limited_stable;

#[path = "../benches/common/parameter_sets.rs"]
mod parameter_sets;

/// Covered vertices looked at per TLRoA.
const SAMPLE: usize = 16;
/// The normal scanned from −REACH to +REACH tolerances in STEPS steps.
const REACH: f64 = 2.0;
const STEPS: usize = 8000;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let wanted: Vec<String> = if args.is_empty() {
        ["space-1", "space-4", "space-6"].map(String::from).to_vec()
    } else {
        args
    };
    for (name, s) in parameter_sets::parameter_sets()
        .into_iter()
        .filter(|(n, _)| wanted.contains(n))
    {
        let table = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).expect("table");
        for e in &table.entries {
            let tl = &e.tlroa;
            let (v, m, tol) = (tl.vertices(), tl.metric, tl.boundary_tol);
            let n = v.len();
            let plane = |q: Vec2| Vec2::new(q[0], q[1] * m.x2_scale);
            let normal_at = |i: usize| {
                let d = m.scale(&v[(i + 1) % n]) - m.scale(&v[(i + n - 1) % n]);
                (d.norm() > 0.0).then(|| Vec2::new(-d[1], d[0]) / d.norm())
            };
            let covered: Vec<(usize, Vec2)> = (0..n)
                .filter_map(|i| normal_at(i).map(|nrm| (i, nrm)))
                .filter(|&(i, nrm)| {
                    let q = m.scale(&v[i]);
                    let off = nrm * (2.0 * tol);
                    tl.contains(&plane(q + off)) && tl.contains(&plane(q - off))
                })
                .collect();
            // The others: how many are by the band's edges (the display
            // polygon is clipped there) or not.
            let (blo, bhi) = (tl.covered_x2.0 / m.x2_scale, tl.covered_x2.1 / m.x2_scale);
            let mut by_edge = 0;
            let mut elsewhere = Vec::new();
            let mut c = covered.iter().peekable();
            for (i, vi) in v.iter().enumerate() {
                if c.peek().is_some_and(|&&(k, _)| k == i) {
                    c.next();
                    continue;
                }
                let y = m.scale(vi)[1];
                if (y - blo).abs().min((bhi - y).abs()) <= 3.0 * tol {
                    by_edge += 1;
                } else {
                    elsewhere.push(i);
                }
            }
            let stride = covered.len().div_ceil(SAMPLE).max(1);
            // Per sampled vertex: the polygon's runs along its normal
            // (offset of the middle in tolerances, width in tolerances,
            // stable?), then each run's middle simulated.
            let mut runs: Vec<(f64, f64, bool, Vec2)> = Vec::new();
            for &(i, nrm) in covered.iter().step_by(stride) {
                let q = m.scale(&v[i]);
                let at = |k: usize| -REACH + 2.0 * REACH * k as f64 / STEPS as f64;
                let inside: Vec<bool> = (0..=STEPS)
                    .map(|k| tl.contains(&plane(q + nrm * (at(k) * tol))))
                    .collect();
                let mut start = 0;
                for k in 1..=STEPS + 1 {
                    if k == STEPS + 1 || inside[k] != inside[start] {
                        // Runs cut by the scan's ends are not measured.
                        if start > 0 && k <= STEPS {
                            let (a, b) = (at(start), at(k - 1));
                            let mid = 0.5 * (a + b);
                            runs.push((mid, b - a, inside[start], plane(q + nrm * (mid * tol))));
                        }
                        start = k;
                    }
                }
            }
            let brute: Vec<bool> = runs
                .par_iter()
                .map(|r| time_limited_stable(&table, e, &e.system.from_plane(0.0, &r.3)))
                .collect::<Result<_, _>>()
                .expect("simulated");
            let mut gaps: Vec<f64> = Vec::new();
            let mut strips: Vec<f64> = Vec::new();
            let (mut gaps_real, mut strips_real) = (0, 0);
            for (r, ok) in runs.iter().zip(&brute) {
                if r.2 {
                    strips.push(r.1);
                    strips_real += usize::from(*ok);
                } else {
                    gaps.push(r.1);
                    gaps_real += usize::from(!*ok);
                }
            }
            let summary = |w: &mut Vec<f64>| {
                w.sort_by(f64::total_cmp);
                if w.is_empty() {
                    return "none".to_string();
                }
                format!(
                    "{} widths {:.4} / {:.4} / {:.4} tol (min / median / max)",
                    w.len(),
                    w[0],
                    w[w.len() / 2],
                    w[w.len() - 1]
                )
            };
            println!(
                "{name} {:.1} kA/s: {} of {n} vertices covered, {} sampled; \
                 gaps (polygon outside) {}, brute force unstable in the middle of {gaps_real}; \
                 strips (inside) {}, brute force stable in {strips_real}",
                e.ramp_a_per_s / 1e3,
                covered.len(),
                covered.len().div_ceil(stride),
                summary(&mut gaps),
                summary(&mut strips),
            );
            println!(
                "  not covered: {} by the band's edges (3 tol), {} elsewhere: {:?}",
                by_edge,
                elsewhere.len(),
                elsewhere
                    .iter()
                    .take(8)
                    .map(|&i| (v[i][0], v[i][1]))
                    .collect::<Vec<_>>()
            );
        }
    }
}

//! How much of each TLRoA's traced (unrolled) boundary is a double line on
//! the cylinder: a vertex with both sides inside (any 2π copy of) the
//! region, K tolerances off along its normal, has another winding lying
//! against it (or a fold of the region's own: the public membership test,
//! folded on the cylinder, does not tell them apart). The copies never
//! overlap (the region is an embedded disk on the cylinder), so between the
//! vertex and that winding is a gap narrower than K tolerances;
//! `examples/thin_gaps` measures it (on the benchmark's sets < 0.001 ε):
//!
//!     cargo run --release --no-default-features --example cylinder_cover [-- --draw24]
//!
//! `--draw24`: seed 1218's draw 24 (over the caps at its own settling time)
//! at 0.3 and 0.6 s of settling instead of the benchmark's nine sets.

use tlroa::model::{Settings, Vec2};
use tlroa::table::TlroaTable;

#[path = "../benches/common/parameter_sets.rs"]
mod parameter_sets;

fn draw24() -> Vec<(String, Settings)> {
    let mut s = Settings::preset("paper-table1").expect("preset");
    (s.scr, s.x_over_r, s.kp, s.ki) = (1.0680, 6.634, 0.136636, 2.14871);
    (s.pre_id_pu, s.post_id_pu) = (0.1691, 0.1691);
    (s.fault_vg_pu, s.fault_id_pu, s.fault_iq_pu) = (0.0350, 0.2764, -0.3251);
    s.ramp_ka_per_s = vec![52.5601];
    [0.3, 0.6]
        .iter()
        .map(|&settle| {
            let mut s = s.clone();
            s.settle_s = settle;
            (format!("seed-1218-draw-24 settle {settle} s"), s)
        })
        .collect()
}

fn main() {
    let sets = if std::env::args().any(|a| a == "--draw24") {
        draw24()
    } else {
        parameter_sets::parameter_sets()
    };
    for (name, s) in sets {
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).expect("table");
        for e in &t.entries {
            let tl = &e.tlroa;
            let (v, m, tol) = (tl.vertices(), tl.metric, tl.boundary_tol);
            let n = v.len();
            let plane = |q: Vec2| Vec2::new(q[0], q[1] * m.x2_scale);
            let mut covered = [0usize; 2];
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..n {
                (lo, hi) = (lo.min(v[i][0]), hi.max(v[i][0]));
                let d = m.scale(&v[(i + 1) % n]) - m.scale(&v[(i + n - 1) % n]);
                if d.norm() == 0.0 {
                    continue;
                }
                let normal = Vec2::new(-d[1], d[0]) / d.norm();
                let q = m.scale(&v[i]);
                for (c, k) in covered.iter_mut().zip([2.0, 5.0]) {
                    let off = normal * (k * tol);
                    if tl.contains(&plane(q + off)) && tl.contains(&plane(q - off)) {
                        *c += 1;
                    }
                }
            }
            let pct = |c: usize| 100.0 * c as f64 / n.max(1) as f64;
            println!(
                "{name} {:.1} kA/s: {n} vertices, δ {lo:.1}…{hi:.1} rad ({:.1} turns); \
                 inside the other windings at 2 tol: {} ({:.0} %), at 5 tol: {} ({:.0} %)",
                e.ramp_a_per_s / 1e3,
                (hi - lo) / std::f64::consts::TAU,
                covered[0],
                pct(covered[0]),
                covered[1],
                pct(covered[1]),
            );
        }
    }
}

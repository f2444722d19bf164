use tlroa::lyapunov::QuadraticLyapunov;
use tlroa::model::pll::PostFault;
use tlroa::model::{Mat2, Settings, Vec2};
use tlroa::tlroa::{Tlroa, TlroaOptions};
fn main() {
    for preset in ["paper-eq19", "paper-table1"] {
        let s = Settings::preset(preset).unwrap();
        for ramp in [28.4e3, 42.6e3] {
            let sys = PostFault::new(&s.system(), &s.scenario(), ramp).unwrap();
            let v = QuadraticLyapunov::for_system(&sys, &Mat2::identity()).unwrap();
            let opts = TlroaOptions::new(0.001, 2.25, 0.02, 20.0);
            let a = Tlroa::compute(&sys, &v, &opts).unwrap();
            let b = Tlroa::compute_tracking(&sys, &v, &opts).unwrap();
            // compare membership on a grid
            let mut dis = 0; let mut near = 0; let mut tot = 0;
            for i in 0..400 { for j in 0..400 {
                let p = Vec2::new(-3.3 + 6.6 * i as f64 / 400.0, -80.0 + 160.0 * j as f64 / 400.0);
                tot += 1;
                let (da, db) = (a.signed_distance(&p), b.signed_distance(&p));
                if (da > 0.0) != (db > 0.0) { dis += 1; if da.abs() < 0.01 { near += 1; } }
            }}
            println!("{preset} {ramp}: shoot {} samples {:.1} ms area {:.2} | track {} samples ({} integrations) {:.1} ms area {:.2} | membership differs at {dis}/{tot} ({near} within 0.01 of the shot boundary)",
                a.samples(), a.compute_ms, a.area(), b.samples(), b.integrations_per_tier[0], b.compute_ms, b.area());
        }
    }
}

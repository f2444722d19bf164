use tlroa::integration::Tolerances;
use tlroa::lyapunov::QuadraticLyapunov;
use tlroa::model::pll::PostFault;
use tlroa::model::{Mat2, PlanarSystem, Settings};
use tlroa::tlroa::index::PolygonIndex;
use tlroa::tlroa::{Tlroa, TlroaOptions};
fn main() {
    let s = Settings::preset("paper-eq19").unwrap();
    let (p, sc) = (s.system(), s.scenario());
    let sys = PostFault::new(&p, &sc, 28.4e3).unwrap();
    let v = QuadraticLyapunov::for_system(&sys, &Mat2::identity()).unwrap();
    let opts = TlroaOptions::new(0.001, 2.25, 0.02, sc.omega_scale_rad_s);
    let r = Tlroa::compute(&sys, &v, &opts).unwrap();
    let scaled: Vec<_> = r.vertices().iter().map(|x| opts.metric.scale(x)).collect();
    let t = std::time::Instant::now();
    let _i = PolygonIndex::new(scaled);
    println!("index {:?}", t.elapsed());
    let t_end = sys.ramp_s() + 2.25;
    let xeq = sys.from_plane(t_end, &sys.equilibrium_plane());
    let mut reference: Vec<tlroa::model::Vec2> = vec![];
    for (rtol, atol) in [
        (1e-12, 1e-15),
        (1e-8, 1e-9),
        (1e-7, 1e-8),
        (1e-6, 1e-7),
        (1e-6, 1e-10),
        (1e-5, 1e-9),
        (1e-5, 1e-11),
        (1e-4, 1e-10),
        (1e-4, 1e-12),
    ] {
        let tol = Tolerances {
            rtol,
            atol,
            ..Default::default()
        };
        let t = std::time::Instant::now();
        let mut steps = 0;
        let mut pts = vec![];
        for &th in r.thetas().iter().step_by(10) {
            let x_end = sys.from_plane(t_end, &v.level_point(0.001, th)) - xeq;
            let x0 = tlroa::integration::integrate_dense(
                |t, x| sys.derivative(t, &(x + xeq)),
                t_end,
                x_end,
                0.0,
                sys.breakpoints(),
                &tol,
                |_| steps += 1,
            )
            .unwrap();
            pts.push(sys.to_plane(0.0, &(x0 + xeq)));
        }
        let n = pts.len();
        if reference.is_empty() {
            reference = pts.clone();
        }
        let err = pts
            .iter()
            .zip(reference.iter())
            .map(|(a, b)| opts.metric.distance(a, b))
            .fold(0.0, f64::max);
        println!("rtol {rtol:e} atol {atol:e}: {:?} per traj, {} steps/traj, max dev from 1e-8 run {err:.2e}", t.elapsed() / n as u32, steps / n);
    }
    let ext = r
        .vertices()
        .iter()
        .fold((f64::MAX, f64::MIN, f64::MAX, f64::MIN), |a, v| {
            (a.0.min(v[0]), a.1.max(v[0]), a.2.min(v[1]), a.3.max(v[1]))
        });
    println!("extent {ext:?}");
}

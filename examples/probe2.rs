use tlroa::integration::{integrate, Tolerances};
use tlroa::model::pll::PostFault;
use tlroa::model::{PlanarSystem, Settings, Vec2};
fn main() {
    let s = Settings::preset("paper-eq19").unwrap();
    let sys = PostFault::new(&s.system(), &s.scenario(), 28.4e3).unwrap();
    let tol = Tolerances {
        rtol: 1e-6,
        atol: 1e-9,
        ..Default::default()
    };
    let a = sys.jacobian_plane();
    let n = 2000;
    let t = std::time::Instant::now();
    let mut acc = 0.0;
    for k in 0..n {
        let x0 = Vec2::new(0.001 * (k as f64).cos(), 0.01 * (k as f64).sin());
        let x = integrate(|_t, x| a * x, 2.75, x0, 0.0, &[0.5], &tol).unwrap();
        acc += x[0];
    }
    println!("linear f: {:?} per traj ({acc})", t.elapsed() / n);
    let xeq = sys.from_plane(2.75, &sys.equilibrium_plane());
    let t = std::time::Instant::now();
    for k in 0..n {
        let x0 = Vec2::new(0.001 * (k as f64).cos(), 0.01 * (k as f64).sin());
        let x = integrate(
            |t, y| sys.derivative(t, &(y + xeq)),
            2.75,
            x0,
            0.0,
            sys.breakpoints(),
            &tol,
        )
        .unwrap();
        acc += x[0];
    }
    println!("pll f: {:?} per traj ({acc})", t.elapsed() / n);
    let t = std::time::Instant::now();
    let mut v = Vec2::new(0.1, 0.2);
    for k in 0..1_000_000 {
        v = sys.derivative(k as f64 * 1e-6, &(v * 1e-3 + xeq));
    }
    println!("one pll f eval: {:?} ({v})", t.elapsed() / 1_000_000);
}

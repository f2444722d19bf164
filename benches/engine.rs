//! Speed targets of the engine (release, one core unless stated):
//! one TLRoA (paper-eq19, 28.4 kA/s, tolerance 0.02) ≤ 20 ms; clearing
//! windows over 1 s for two ramp rates given the TLRoAs ≤ 0.5 ms.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use tlroa::lyapunov::QuadraticLyapunov;
use tlroa::model::pll::PostFault;
use tlroa::model::{Mat2, Settings};
use tlroa::tlroa::{Tlroa, TlroaOptions};

fn one_tlroa(c: &mut Criterion) {
    let s = Settings::preset("paper-eq19").unwrap();
    let (p, sc) = (s.system(), s.scenario());
    let sys = PostFault::new(&p, &sc, 28.4e3).unwrap();
    let v = QuadraticLyapunov::for_system(&sys, &Mat2::identity()).unwrap();
    let opts = TlroaOptions::new(0.001, 2.25, 0.02, sc.omega_scale_rad_s);
    let r = Tlroa::compute(&sys, &v, &opts).unwrap();
    eprintln!("samples: {}", r.samples());
    let mut g = c.benchmark_group("tlroa");
    g.sample_size(10);
    g.bench_function("paper_eq19_28.4kA_per_s_tol_0.02", |b| {
        b.iter(|| Tlroa::compute(black_box(&sys), &v, &opts).unwrap())
    });
    g.finish();
}

criterion_group!(benches, one_tlroa);
criterion_main!(benches);

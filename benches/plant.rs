//! Speed target of the bench plants (release, one core): the averaged
//! converter model streaming 10 kHz samples runs ≥ 50× faster than real
//! time. Each benchmark simulates the paper's fault for 3.5 s of plant time;
//! the real-time factor is 3.5 s divided by the time per iteration.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use tlroa::bench::{self, Scenario, Simulation};

const PLANT_SECONDS: f64 = 3.5;

fn scenario(plant: &str) -> Scenario {
    let text = format!(
        "duration_s = {PLANT_SECONDS}\noutput_rate_hz = 10000\n\
         [system]\npreset = \"paper-table1\"\n\
         [[fault]]\ninception_s = 0.2\nclearing_s = 0.45\n\
         [plant]\n{plant}\n"
    );
    Scenario::from_toml_str(&text).expect("benchmark scenario")
}

/// Every sample built, as a transport consumes them.
fn stream(sc: &Scenario) -> f64 {
    let mut acc = 0.0;
    for r in Simulation::new(sc).expect("valid") {
        acc += r.expect("runs").sample.v_q;
    }
    acc
}

fn plants(c: &mut Criterion) {
    let cases = [
        ("averaged_dopri5_rtol1e-9_default", "kind = \"averaged\""),
        (
            "averaged_dopri5_noise_limiter_ff",
            "kind = \"averaged\"\npll_frequency_limit_hz = 10\nvoltage_feedforward_hz = 2000",
        ),
        ("averaged_rk4_25us", "kind = \"averaged\"\nsolver = \"rk4\""),
        (
            "averaged_rk4_50us",
            "kind = \"averaged\"\nsolver = \"rk4\"\nrk4_step_us = 50",
        ),
        ("reduced_order", "kind = \"reduced-order\""),
    ];
    let mut g = c.benchmark_group("plant_3.5s_at_10kHz");
    g.sample_size(10);
    for (name, plant) in cases {
        let mut sc = scenario(plant);
        if name.contains("noise") {
            sc.noise = Some(bench::Noise {
                seed: 1,
                voltage_std_v: 1.0,
                current_std_a: 10.0,
                jitter_std_s: 2e-6,
            });
        }
        // One timed run up front, so the figure shows without criterion's report.
        let t = std::time::Instant::now();
        black_box(stream(&sc));
        let dt = t.elapsed().as_secs_f64();
        eprintln!(
            "{name}: {:.1} ms per run, {:.0}× real time",
            dt * 1e3,
            PLANT_SECONDS / dt
        );
        g.bench_function(name, |b| b.iter(|| stream(black_box(&sc))));
    }
    let sc = scenario("kind = \"averaged\"");
    g.bench_function("averaged_outcome_only_run", |b| {
        b.iter(|| bench::run(black_box(&sc)).expect("runs"))
    });
    g.finish();
}

criterion_group!(benches, plants);
criterion_main!(benches);

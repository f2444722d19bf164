//! Speed targets of the engine and the monitor (release, this 2-core machine):
//! - one TLRoA (tolerance 0.02), one core: ≤ 20 ms on paper-eq19, paper-table1
//!   and seven draws of the realistic space (`per_set`), median ≤ 10 ms;
//! - clearing windows over a 1 s horizon for two ramp rates, given the TLRoAs:
//!   ≤ 0.5 ms on each of them;
//! - a table over many ramp rates uses both cores (rayon);
//! - monitor cost per measurement, transport excluded: ≤ 2 µs median, on
//!   every set of `per_set`;
//! - sustained ≥ 200 000 measurements/s across many converters.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use std::hint::black_box;
use std::sync::Arc;
use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::bench::edges::overrides_of;
use tlroa::bench::{FaultFile, ScenarioFile, Simulation};
use tlroa::lyapunov::QuadraticLyapunov;
use tlroa::model::pll::PostFault;
use tlroa::model::{Mat2, Settings};
use tlroa::monitor::{Monitor, MonitorConfig};
use tlroa::table::TlroaTable;
use tlroa::tlroa::{Tlroa, TlroaOptions};
use tlroa::wire::{ConverterMeasurement, Phase};

fn paper() -> Settings {
    Settings::preset("paper-eq19").unwrap()
}

#[path = "common/parameter_sets.rs"]
mod parameter_sets;
use parameter_sets::parameter_sets;

fn one_tlroa(c: &mut Criterion) {
    let s = paper();
    let (p, sc) = (s.system(), s.scenario());
    let sys = PostFault::new(&p, &sc, 28.4e3).unwrap();
    let v = QuadraticLyapunov::for_system(&sys, &Mat2::identity()).unwrap();
    let opts = TlroaOptions::new(0.001, 2.25, 0.02, sc.omega_scale_rad_s);
    let mut g = c.benchmark_group("tlroa");
    g.sample_size(10);
    g.bench_function("one_paper_eq19_28.4kA_per_s_tol_0.02_whole_plane", |b| {
        b.iter(|| Tlroa::compute(black_box(&sys), &v, &opts).unwrap())
    });
    let mut many = sc.clone();
    many.ramp_rates_a_per_s = (2..=7).map(|k| k as f64 * 7.1e3).collect();
    g.bench_function("table_6_ramp_rates_14_to_50_kA_per_s_both_cores", |b| {
        b.iter(|| TlroaTable::compute(&p, black_box(&many), &|_| {}).unwrap())
    });
    g.finish();
}

/// Per parameter set: one TLRoA as the monitor computes it (its first ramp
/// rate, its settle time and covered band, tolerance 0.02, one core: a
/// table of one ramp rate), and the clearing windows of both ramp rates
/// over a 1 s horizon from the pre-fault state.
fn per_parameter_set(c: &mut Criterion) {
    let mut g = c.benchmark_group("per_set");
    g.sample_size(10);
    for (name, s) in parameter_sets() {
        let (p, mut sc) = (s.system(), s.scenario());
        sc.boundary_tol = 0.02;
        let mut one = sc.clone();
        one.ramp_rates_a_per_s.truncate(1);
        g.bench_function(format!("{name}/one_tlroa_tol_0.02"), |b| {
            b.iter(|| TlroaTable::compute(&p, black_box(&one), &|_| {}).unwrap())
        });
        let table = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
        g.bench_function(format!("{name}/windows_2_ramps_1s_horizon"), |b| {
            b.iter(|| {
                let pred = FaultOnPrediction::from_pre_fault(&p, &sc, 1.0).unwrap();
                all_windows(black_box(&pred), &table)
            })
        });
    }
    g.finish();
}

fn windows(c: &mut Criterion) {
    let s = paper();
    let (p, sc) = (s.system(), s.scenario());
    let table = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
    let mut g = c.benchmark_group("windows");
    g.bench_function("two_ramp_rates_1s_horizon_from_pre_fault", |b| {
        b.iter(|| {
            let pred = FaultOnPrediction::from_pre_fault(&p, &sc, 1.0).unwrap();
            all_windows(black_box(&pred), &table)
        })
    });
    g.finish();
}

/// The bench plant's stream of one fault on converter `s` (fault at 0.1 s,
/// cleared at 0.4 s, its first ramp rate, 10 kHz), copied for
/// `converters` converters.
fn samples(s: &Settings, converters: usize) -> Vec<ConverterMeasurement> {
    let file = ScenarioFile {
        converter_id: Some("wt".into()),
        duration_s: 1.2,
        output_rate_hz: Some(10_000.0),
        system: overrides_of(s),
        faults: vec![FaultFile {
            inception_s: 0.1,
            clearing_s: 0.4,
            ramp_ka_per_s: Some(s.ramp_ka_per_s[0]),
            ..FaultFile::default()
        }],
        ..ScenarioFile::default()
    };
    let sc = file.resolve().unwrap();
    let base: Vec<_> = Simulation::new(&sc)
        .unwrap()
        .map(|r| r.unwrap().sample)
        .collect();
    let mut out = Vec::with_capacity(base.len() * converters);
    for s in &base {
        for k in 0..converters {
            out.push(ConverterMeasurement {
                converter_id: format!("wt-{k:03}"),
                ..s.to_measurement()
            });
        }
    }
    out
}

/// Per measurement in each phase, on every parameter set of `per_set`
/// (the median over a whole fault event is what the target speaks of;
/// NORMAL dominates a real stream), and 50 converters through a whole
/// event on `paper-eq19`.
fn monitor(c: &mut Criterion) {
    let mut g = c.benchmark_group("monitor");
    for (set, s) in parameter_sets() {
        let table = Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap());
        let stream = samples(&s, 1);
        // A monitor that has seen the stream up to `k`.
        let primed = |k: usize| {
            let mut m = Monitor::new(table.clone(), MonitorConfig::default());
            for x in &stream[..k] {
                m.push(x);
            }
            m
        };
        for (name, phase, range) in [
            ("normal", Phase::Normal, 0..900),
            ("fault", Phase::Fault, 1100..3900),
            ("recovery", Phase::Recovery, 4200..7000),
        ] {
            // Which share of these samples the monitor spends in that phase
            // (a set whose converter is back in NORMAL early is timed in
            // NORMAL there). Outside NORMAL every sample has a margin; in
            // NORMAL, only 10 a second.
            let share = {
                let mut m = primed(range.start);
                let n = range.len();
                let within = stream[range.clone()]
                    .iter()
                    .filter(|x| {
                        let p = m.push(x).margin.map_or(Phase::Normal as u8, |g| g.phase);
                        p == phase as u8
                    })
                    .count();
                within as f64 / n as f64
            };
            // The target is a median: criterion reports means, which in
            // FAULT carry the in-line window refresh of every 50th sample
            // (the node runs it on its pool). Each push timed alone, five
            // runs, the median of their medians.
            let mut medians: Vec<f64> = (0..5)
                .map(|_| {
                    let mut m = primed(range.start);
                    let mut ns: Vec<u128> = stream[range.clone()]
                        .iter()
                        .map(|x| {
                            let t0 = std::time::Instant::now();
                            black_box(m.push(x));
                            t0.elapsed().as_nanos()
                        })
                        .collect();
                    ns.sort_unstable();
                    ns[ns.len() / 2] as f64 * 1e-3
                })
                .collect();
            medians.sort_by(f64::total_cmp);
            println!(
                "monitor/{set}/per_measurement_{name}: median {:.2} µs (per-push timing, median of 5 runs; {:.0} % of the samples in {name})",
                medians[2],
                100.0 * share
            );
            g.bench_function(format!("{set}/per_measurement_{name}"), |b| {
                b.iter_batched_ref(
                    || (primed(range.start), range.start),
                    // The output is dropped inside, as the node does:
                    // returning it made criterion keep 900 of them per
                    // batch, and glibc's heap trimming then faulted fresh
                    // pages in for the next batch (measured: NORMAL 1.1 µs
                    // or 2.1 µs depending on an unrelated 8-byte change of
                    // `Output`).
                    |(m, k)| {
                        std::hint::black_box(m.push(&stream[*k]));
                        *k = (*k + 1).min(range.end);
                    },
                    BatchSize::NumIterations(range.len() as u64),
                )
            });
        }
    }
    let s = paper();
    let table = Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap());
    let many = samples(&s, 50);
    g.throughput(Throughput::Elements(many.len() as u64));
    g.sample_size(10);
    g.bench_function("sustained_50_converters_whole_event", |b| {
        b.iter(|| {
            let mut m = Monitor::new(table.clone(), MonitorConfig::default());
            for x in &many {
                black_box(m.push(x));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, one_tlroa, per_parameter_set, windows, monitor);
criterion_main!(benches);

//! The farm's figures: a new key's table (6 ramp rates) on both cores, and
//! 100 converters from 10 parameter sets at 1 kHz through one grid fault in
//! one monitor (the margins' path; window predictions handed out as the
//! node does, to its pool, and not run here).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use std::sync::Arc;
use tlroa::bench::farm::{FarmScenario, FarmSimulation};
use tlroa::model::Settings;
use tlroa::monitor::farm::Farm;
use tlroa::monitor::{Monitor, MonitorConfig};
use tlroa::table::TlroaTable;
use tlroa::wire::ConverterMeasurement;

#[path = "../tests/common/farm_sets.rs"]
mod farm_sets;
use farm_sets::FARM_SETS as SETS;

fn new_key_table(c: &mut Criterion) {
    let mut g = c.benchmark_group("farm");
    g.sample_size(10);
    let mut s = Settings::preset("paper-eq19").unwrap();
    s.ramp_ka_per_s = vec![14.2, 21.3, 28.4, 35.5, 42.6, 56.8];
    g.bench_function("new_key_table_6_ramps", |b| {
        b.iter(|| black_box(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap()))
    });
    g.finish();
}

/// 100 converters (10 of each set), 1 kHz, 0.6 s: 0.1 s normal, a 0.27 s
/// fault, recovery.
fn stream() -> (Farm, Vec<ConverterMeasurement>) {
    let mut text = String::from(
        "duration_s = 0.6\noutput_rate_hz = 1000\n[system]\npreset = \"paper-eq19\"\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.37\nramp_ka_per_s = 28.4\n",
    );
    let mut farm = String::new();
    for (k, (scr, kp, ki)) in SETS.iter().enumerate() {
        let fields = format!("scr = {scr}\nkp = {kp}\nki = {ki}\n");
        text +=
            &format!("[[converter]]\nid = \"wt-{k}\"\ncount = 10\n[converter.system]\n{fields}");
        farm += &format!("[[converter]]\nid = \"wt-{k}-*\"\n{fields}");
    }
    let base = Settings::preset("paper-eq19").unwrap();
    let farm = Farm::from_toml_str(&farm, &base, &MonitorConfig::default()).unwrap();
    let sc = FarmScenario::from_toml_str(&text).unwrap();
    let samples = FarmSimulation::new(&sc)
        .unwrap()
        .map(|(_, r)| r.unwrap().sample.to_measurement())
        .collect();
    (farm, samples)
}

fn hundred_converters(c: &mut Criterion) {
    let (farm, samples) = stream();
    // Every table the farm asks for, computed once, given to each run.
    let tables: Vec<_> = Monitor::farm(farm.clone(), MonitorConfig::default())
        .prefetch()
        .into_iter()
        .map(|r| {
            let s = &r.settings;
            let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
            (r.key, Arc::new(t))
        })
        .collect();
    let ready = || {
        let mut m = Monitor::farm(farm.clone(), MonitorConfig::default());
        m.defer_windows();
        for (key, t) in &tables {
            m.table_ready(key, Ok(Arc::clone(t)));
        }
        m
    };
    let mut g = c.benchmark_group("farm");
    g.sample_size(10);
    g.throughput(Throughput::Elements(samples.len() as u64));
    g.bench_function("100_converters_1khz_through_a_fault", |b| {
        b.iter(|| {
            let mut m = ready();
            for x in &samples {
                black_box(m.push(x));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, new_key_table, hundred_converters);
criterion_main!(benches);

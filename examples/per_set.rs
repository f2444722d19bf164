//! One TLRoA per parameter set of `benches/engine.rs` (`per_set`), timed
//! and counted, for profiling (`perf record`) without criterion:
//!
//!     cargo run --release --no-default-features --example per_set -- [SET] [REPEATS] [--windows [--print]]
//!
//! SET is `paper-eq19`, `paper-table1`, `space-K` (draw K of seed 20261215)
//! or `all` (the benchmark's eight).

use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::model::Settings;
use tlroa::table::TlroaTable;

#[path = "../benches/common/parameter_sets.rs"]
mod parameter_sets;

fn set(name: &str) -> Settings {
    match name.strip_prefix("space-") {
        Some(k) => parameter_sets::space_draw(k.parse().expect("space-K")),
        None => Settings::preset(name).expect("a preset"),
    }
}

/// CPU time of all the process's threads [ms] (the machine is shared: wall
/// time measures the neighbours too).
fn cpu_ms() -> f64 {
    let mut ns = 0u64;
    for t in std::fs::read_dir("/proc/self/task")
        .into_iter()
        .flatten()
        .flatten()
    {
        if let Ok(s) = std::fs::read_to_string(t.path().join("schedstat")) {
            ns += s
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
        }
    }
    ns as f64 * 1e-6
}

fn main() {
    env_logger::init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let name = args.first().map_or("all", |s| s.as_str());
    let repeats: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let windows = args.iter().any(|a| a == "--windows");
    // --dump=DIR stores each boundary; --compare=DIR measures the distance
    // of each in-band vertex to the stored boundary, both ways.
    let opt = |k: &str| {
        args.iter()
            .find_map(|a| a.strip_prefix(k).map(str::to_string))
    };
    let dump = opt("--dump=");
    let compare = opt("--compare=");
    let names: Vec<String> = if name == "all" {
        parameter_sets::parameter_sets()
            .into_iter()
            .map(|(n, _)| n)
            .collect()
    } else {
        vec![name.to_string()]
    };
    for name in names {
        let s = set(&name);
        let (p, mut sc) = (s.system(), s.scenario());
        sc.boundary_tol = 0.02;
        let mut one = sc.clone();
        one.ramp_rates_a_per_s.truncate(1);
        let mut ms = Vec::new();
        // Wall time too: this kernel counts CPU time in 4 ms ticks.
        let mut wall = Vec::new();
        let mut last = None;
        for _ in 0..repeats.max(1) {
            let (c0, w0) = (cpu_ms(), std::time::Instant::now());
            let t = TlroaTable::compute(&p, &one, &|_| {}).unwrap();
            ms.push(cpu_ms() - c0);
            wall.push(w0.elapsed().as_secs_f64() * 1e3);
            last = Some(t);
        }
        ms.sort_by(f64::total_cmp);
        wall.sort_by(f64::total_cmp);
        let t = last.unwrap();
        let e = &t.entries[0];
        let st = &e.tlroa.stats;
        let mut line = format!(
            "{name}: {:.1} ms CPU (min {:.1}, wall min {:.2}) {} pts (max {}, {} families, {} splits, {} thinned, {} coarsened), intervals {} (+{} redone), work {}, rhs {} ({} in family splits), settle {:.2}/{:.2}",
            ms[ms.len() / 2],
            ms[0],
            wall[0],
            e.tlroa.samples(),
            st.points_max,
            st.families,
            st.family_splits,
            st.points_thinned,
            st.points_coarsened,
            st.intervals,
            st.redone,
            st.work,
            st.rhs_evaluations,
            st.rhs_family_splits,
            st.settle_integrated_s,
            sc.settle_s
        );
        {
            // The index build alone: rebuilding from the stored boundary.
            let stored = e.tlroa.to_stored();
            let w0 = std::time::Instant::now();
            for _ in 0..5 {
                std::hint::black_box(tlroa::tlroa::Tlroa::from_stored(stored.clone()).unwrap());
            }
            line += &format!("; index {:.2} ms", w0.elapsed().as_secs_f64() * 1e3 / 5.0);
        }
        if let Some(dir) = &dump {
            std::fs::create_dir_all(dir).unwrap();
            let text = serde_json::to_string(&e.tlroa.to_stored()).unwrap();
            std::fs::write(format!("{dir}/{name}.json"), text).unwrap();
        }
        if let Some(dir) = &compare {
            let text = std::fs::read_to_string(format!("{dir}/{name}.json")).unwrap();
            let old =
                tlroa::tlroa::Tlroa::from_stored(serde_json::from_str(&text).unwrap()).unwrap();
            let worst = |a: &tlroa::tlroa::Tlroa, b: &tlroa::tlroa::Tlroa| {
                let (lo, hi) = b.covered_x2;
                let mut d: Vec<f64> = a
                    .boundary()
                    .iter()
                    .filter(|v| v[1] >= lo && v[1] <= hi)
                    .map(|v| b.signed_distance(v).abs())
                    .collect();
                d.sort_by(f64::total_cmp);
                (
                    d.last().copied().unwrap_or(0.0),
                    d.get(d.len() * 99 / 100).copied().unwrap_or(0.0),
                )
            };
            let (a, b) = (worst(&e.tlroa, &old), worst(&old, &e.tlroa));
            line += &format!(
                "; vs stored: new→old max {:.4} p99 {:.4}, old→new max {:.4} p99 {:.4}",
                a.0, a.1, b.0, b.1
            );
        }
        if windows {
            let table = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
            let n = 50;
            let w0 = std::time::Instant::now();
            for _ in 0..n {
                let pred = FaultOnPrediction::from_pre_fault(&p, &sc, 1.0).unwrap();
                std::hint::black_box(all_windows(&pred, &table));
            }
            line += &format!(
                "; windows {:.3} ms",
                w0.elapsed().as_secs_f64() * 1e3 / n as f64
            );
            if args.iter().any(|a| a == "--print") {
                let pred = FaultOnPrediction::from_pre_fault(&p, &sc, 1.0).unwrap();
                for w in all_windows(&pred, &table) {
                    let iv: Vec<String> = w
                        .stable_intervals_s
                        .iter()
                        .map(|[a, b]| format!("[{a:.6}, {b:.6}]"))
                        .collect();
                    line += &format!("\n  {:.1} kA/s: {}", w.ramp_a_per_s / 1e3, iv.join(" "));
                }
            }
        }
        println!("{line}");
    }
}

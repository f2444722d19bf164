//! Sweep the engine over random converters of the realistic space
//! (`tlroa::model::space`) and the presets: time, points, refusals, and
//! optionally brute-force agreement. Release build recommended:
//!
//!     cargo run --release --no-default-features --example survey -- 20 [seed] [--validate] [--boundary [--probe-offset-tols=K]] [--no-presets] [--limiter] [--tight] [--rtol=X]
//!
//! `--boundary`: probes one tolerance (K) to either side of 400 in-band
//! boundary segments per ramp rate (`--probe-segments=N`), simulated (`validate::validate_boundary`).
//! `--limiter`: each draw with a PLL frequency limit at 60 % of its
//! fault-on peak (`model::space::sweep_limit_hz`, as `tests/engine_limiter.rs`),
//! and only the draws that such a limit engages (≥ 1.2 Hz).
//! `--tight`: each table traced again at `tlroa::RETRY_RTOL`, and how far
//! apart the two in-band boundaries are (the integration error's share).
//! `--rtol=X`: the first trace's integration tolerance (default the engine's).

use rand::SeedableRng;
use tlroa::assessment::FaultOnPrediction;
use tlroa::model::space::{as_flags, random_settings, sweep_limit_hz};
use tlroa::model::Settings;
use tlroa::table::TlroaTable;
use tlroa::validate::validate;

/// The value of a `--name=value` argument, if given and well formed.
fn value<T: std::str::FromStr>(args: &[String], name: &str) -> Option<T> {
    args.iter()
        .find_map(|a| a.strip_prefix(name).and_then(|v| v.parse().ok()))
}

fn main() {
    env_logger::init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |f: &str| args.iter().any(|a| a == f);
    let nums: Vec<u64> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let n = nums.first().copied().unwrap_or(20) as usize;
    let seed = nums.get(1).copied().unwrap_or(20261215);
    let only: Option<usize> = value(&args, "--only=");
    let offset_tols: f64 = value(&args, "--probe-offset-tols=").unwrap_or(1.0);
    let probe_segments: usize = value(&args, "--probe-segments=").unwrap_or(400);
    let rtol: Option<f64> = value(&args, "--rtol=");
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut sets: Vec<(String, Settings)> = Vec::new();
    if !flag("--no-presets") {
        for p in ["paper-eq19", "paper-table1"] {
            sets.push((p.into(), Settings::preset(p).unwrap()));
        }
    }
    for k in 0..n {
        let mut s = random_settings(&mut rng);
        if only.is_some_and(|o| o != k) {
            continue;
        }
        if flag("--limiter") {
            let limit = FaultOnPrediction::from_pre_fault(&s.system(), &s.scenario(), s.horizon_s)
                .ok()
                .and_then(|pred| sweep_limit_hz(pred.peak_omega_rad_s()));
            let Some(hz) = limit else {
                continue;
            };
            s.pll_freq_limit_hz = Some(hz);
        }
        sets.push((format!("random-{k}"), s));
    }
    let (mut ok, mut refused, mut failed, mut disagree) = (0, 0, 0, 0);
    let mut boundary_bad = 0;
    for (name, s) in &sets {
        let started = std::time::Instant::now();
        let r = TlroaTable::compute_with(
            &s.system(),
            &s.scenario(),
            &|o| {
                if let Some(rtol) = rtol {
                    o.integration.rtol = rtol;
                }
            },
            &|_| {},
        );
        let ms = started.elapsed().as_secs_f64() * 1e3;
        match r {
            Err(e @ (tlroa::Error::NoEquilibrium(_) | tlroa::Error::NotHurwitz(_))) => {
                refused += 1;
                println!("{name}: refused ({e}) [{ms:.0} ms]");
            }
            Err(e) => {
                failed += 1;
                let limit = s
                    .pll_freq_limit_hz
                    .map_or(String::new(), |hz| format!(" --pll-freq-limit-hz {hz:.4}"));
                println!(
                    "{name}: FAILED {e} [{ms:.0} ms]\n    {}{limit}",
                    as_flags(s)
                );
            }
            Ok(t) => {
                ok += 1;
                let per: Vec<String> = t
                    .entries
                    .iter()
                    .map(|e| {
                        let st = &e.tlroa.stats;
                        format!(
                            "{:.1} kA/s {:.0} ms {} pts (max {}, {} fam, {} splits, {} coarsened, settle {:.2}/{:.2} s, retries {}, retried {}, tongues {}, idx {}, work {}, rhs {})",
                            e.ramp_a_per_s / 1e3,
                            e.tlroa.compute_ms,
                            e.tlroa.samples(),
                            st.points_max,
                            st.families,
                            st.family_splits,
                            st.points_coarsened,
                            st.settle_integrated_s,
                            s.settle_s,
                            st.convergence_retries,
                            st.retried,
                            st.tongues_retraced,
                            e.tlroa.indexed_segments(),
                            st.work,
                            st.rhs_evaluations,
                        )
                    })
                    .collect();
                let limit = s
                    .pll_freq_limit_hz
                    .map_or(String::new(), |hz| format!(" (limit {hz:.2} Hz)"));
                let mut line = format!("{name}{limit}: {ms:.0} ms; {}", per.join("; "));
                for f in &t.failed {
                    line += &format!("; {:.1} kA/s NOT KNOWN: {}", f.ramp_a_per_s / 1e3, f.reason);
                }
                if flag("--windows") {
                    let pred =
                        FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, s.horizon_s)
                            .unwrap();
                    for w in tlroa::assessment::all_windows(&pred, &t) {
                        println!(
                            "  {:.1} kA/s: {:?}",
                            w.ramp_a_per_s / 1e3,
                            w.critical_clearing_times_s
                        );
                    }
                }
                if flag("--diag") {
                    let pred =
                        FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, s.horizon_s)
                            .unwrap();
                    for e in &t.entries {
                        let m = e.tlroa.metric;
                        let verts: Vec<_> = e.tlroa.boundary().iter().map(|v| m.scale(v)).collect();
                        let mut bad = 0;
                        for k in 0..=200 {
                            let tc = k as f64 * 0.005;
                            let p = pred.post_clearing_point(e, tc);
                            let got = e.tlroa.signed_distance(&p);
                            let want = tlroa::tlroa::index::signed_distance_periodic_brute(
                                &verts,
                                m.scale(&p),
                                e.tlroa.period,
                            );
                            let x = pred.state_at(tc);
                            let xj = pred.model.jump(
                                &x,
                                (pred.fault.i_d, pred.fault.i_q),
                                (e.system.i_d_start, e.system.i_q),
                            );
                            let truth = tlroa::validate::time_limited_stable(&t, e, &xj).unwrap();
                            if (got > 0.0) != truth {
                                bad += 1;
                                if bad < 5 {
                                    println!("  {:.1} kA/s t {tc:.3} p {:.3},{:.2} index {got:.4} polygon-brute {want:.4} truth {truth} band {:?}", e.ramp_a_per_s / 1e3, p[0], p[1], e.tlroa.covered_x2);
                                }
                            }
                        }
                        println!("  {:.1} kA/s: {bad} index mismatches", e.ramp_a_per_s / 1e3);
                    }
                }
                if flag("--validate") {
                    let pred =
                        FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, s.horizon_s)
                            .unwrap();
                    match validate(&t, &pred, 2e-3, 0.5e-3, &|| {}) {
                        Ok(rep) => {
                            let bad: usize = rep
                                .iter()
                                .map(|r| {
                                    r.disagreements_away_from_edges
                                        + r.window_midpoints_unstable
                                        + r.eventual_violations
                                })
                                .sum();
                            let windows: usize =
                                rep.iter().map(|r| r.tlroa.stable_intervals_s.len()).sum();
                            line += &format!(" | validate: {windows} windows, {bad} disagreements");
                            if bad > 0 {
                                disagree += 1;
                                line += &format!("\n    {}", as_flags(s));
                                for r in &rep {
                                    line += &format!(
                                        "\n    tlroa {:?}\n    brute {:?}",
                                        r.tlroa.stable_intervals_s, r.brute_force_intervals_s
                                    );
                                }
                            }
                        }
                        Err(e) => line += &format!(" | validate error {e}"),
                    }
                }
                if flag("--tight") {
                    // The same table traced at the retry's tolerance: how far
                    // apart the two boundaries are inside the band.
                    let tight = TlroaTable::compute_with(
                        &s.system(),
                        &s.scenario(),
                        &|o| o.integration.rtol = tlroa::tlroa::RETRY_RTOL,
                        &|_| {},
                    );
                    for e in &t.entries {
                        let other = tight.as_ref().ok().and_then(|tt| {
                            tt.entries.iter().find(|x| x.ramp_a_per_s == e.ramp_a_per_s)
                        });
                        let Some(o) = other else {
                            line +=
                                &format!(" | tight {:.1} kA/s: not computed", e.ramp_a_per_s / 1e3);
                            continue;
                        };
                        let far = |a: &tlroa::tlroa::Tlroa, b: &tlroa::tlroa::Tlroa| {
                            a.vertices()
                                .iter()
                                .filter(|v| b.covers(v))
                                .map(|v| b.signed_distance(v).abs())
                                .fold(0.0, f64::max)
                        };
                        let h = far(&e.tlroa, &o.tlroa).max(far(&o.tlroa, &e.tlroa));
                        let still = e.tlroa.stats.settle_integrated_s < s.settle_s - 1e-9;
                        line += &format!(
                            " | tight {:.1} kA/s: {:.2} tol apart (stilled {still}, tight settle {:.2} s, work {} vs {})",
                            e.ramp_a_per_s / 1e3,
                            h / e.tlroa.boundary_tol,
                            o.tlroa.stats.settle_integrated_s,
                            e.tlroa.stats.work,
                            o.tlroa.stats.work
                        );
                    }
                }
                if flag("--boundary") {
                    for e in &t.entries {
                        match tlroa::validate::validate_boundary(&t, e, probe_segments, offset_tols)
                        {
                            Ok(b) => {
                                line += &format!(
                                    " | boundary {:.1} kA/s: {} probes ({} in tongues, {} skipped), {} false stable, {} false unstable",
                                    e.ramp_a_per_s / 1e3,
                                    b.probes,
                                    b.tongue_probes,
                                    b.skipped,
                                    b.false_stable,
                                    b.false_unstable
                                );
                                if b.false_stable + b.false_unstable > 0 {
                                    boundary_bad += 1;
                                    line += &format!(" {:?}\n    {}", b.examples, as_flags(s));
                                }
                            }
                            Err(err) => line += &format!(" | boundary error {err}"),
                        }
                    }
                }
                println!("{line}");
            }
        }
    }
    if flag("--boundary") {
        println!("{boundary_bad} ramp rates with boundary probes that disagree with brute force");
    }
    println!("{ok} computed, {refused} refused (no TLRoA exists), {failed} failed, {disagree} disagree with brute force");
}

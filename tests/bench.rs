//! The lab test-bench simulator: plants against the engine's model, the
//! bandwidth limit, scenario errors, noise, outputs.

use tlroa::bench::{self, BenchError, PhaseKind, Record, Scenario, Verdict};
use tlroa::integration::{integrate, Tolerances};
use tlroa::model::{Inputs, PllModel, PostFault, Settings, Vec2};

/// The paper's fault on `preset`, cleared at `clear_s` (inception 0.1 s).
fn paper(preset: &str, ramp_ka_s: f64, clear_s: f64, extra: &str) -> String {
    format!(
        "duration_s = {dur}\n\
         [system]\npreset = \"{preset}\"\n\
         [[fault]]\ninception_s = 0.1\nclearing_s = {clear_s}\nramp_ka_per_s = {ramp_ka_s}\n\
         {extra}\n",
        dur = clear_s + 3.0
    )
}

fn scenario(text: &str) -> Scenario {
    Scenario::from_toml_str(text).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

fn records(sc: &Scenario) -> Vec<Record> {
    bench::Simulation::new(sc)
        .unwrap()
        .collect::<Result<Vec<_>, _>>()
        .unwrap()
}

fn tight() -> Tolerances {
    Tolerances {
        rtol: 1e-11,
        atol: 1e-12,
        ..Tolerances::default()
    }
}

#[test]
fn rom_reproduces_the_engine_model_through_fault_and_ramp() {
    let (t_f, t_c) = (0.1, 0.35);
    let sc = scenario(&format!(
        "{}\n[outcome]\nmin_hold_s = 0.2\n",
        paper("paper-table1", 28.4, t_c, "")
    ));
    let recs = records(&sc);
    let s = Settings::preset("paper-table1").unwrap();
    let (p, es) = (s.system(), s.scenario());
    let m = PllModel::new(&p);
    // Independent: the pre-fault equilibrium, the inception jump, the fault-on ODE.
    let pre = m.equilibria(&es.pre_fault.into()).unwrap();
    let x0 = m.jump(
        &Vec2::new(pre.stable_delta_rad, 0.0),
        (es.pre_fault.i_d_a, es.pre_fault.i_q_a),
        (es.fault.i_d_a, es.fault.i_q_a),
    );
    let fault: Inputs = es.fault.into();
    let last_on = recs
        .iter()
        .rev()
        .find(|r| r.truth.phase == PhaseKind::FaultOn(0))
        .unwrap();
    let x_on = integrate(
        |_, x| m.derivative(x, &fault),
        t_f,
        x0,
        last_on.truth.time_s,
        &[],
        &tight(),
    )
    .unwrap();
    assert!(
        (last_on.truth.delta_rad - x_on[0]).abs() < 1e-7,
        "δ just before clearing: bench {} vs fault-on ODE {}",
        last_on.truth.delta_rad,
        x_on[0]
    );
    // Through the clearing jump and the ramp: the engine's PostFault system.
    let x_c = integrate(|_, x| m.derivative(x, &fault), t_f, x0, t_c, &[], &tight()).unwrap();
    let post = PostFault::new(&p, &es, 28.4e3).unwrap();
    let x_c = m.jump(
        &x_c,
        (es.fault.i_d_a, es.fault.i_q_a),
        (es.fault.i_d_a, es.post_fault.i_q_a),
    );
    use tlroa::model::PlanarSystem;
    for dt in [0.2, 0.6, 1.5] {
        let r = recs
            .iter()
            .find(|r| r.truth.time_s >= t_c + dt - 1e-12)
            .unwrap();
        let x = integrate(
            |t, x| post.derivative(t, x),
            0.0,
            x_c,
            r.truth.time_s - t_c,
            post.breakpoints(),
            &tight(),
        )
        .unwrap();
        let omega = post.to_plane(r.truth.time_s - t_c, &x)[1];
        assert!(
            (r.truth.delta_rad - x[0]).abs() < 1e-6 && (r.truth.omega_rad_s - omega).abs() < 1e-5,
            "t_c + {dt}: bench ({}, {}) vs PostFault ({}, {omega})",
            r.truth.delta_rad,
            r.truth.omega_rad_s,
            x[0]
        );
    }
    // Ideal current control: the measured currents are the references.
    let mid = recs.iter().find(|r| r.truth.time_s >= 0.2).unwrap();
    assert!((mid.sample.i_q + s.base().current_peak_a).abs() < 1e-6);
    assert_eq!(
        bench::run(&sc).unwrap().faults[0].time_limited_stable(),
        Some(true)
    );
}

/// max |δ_avg − δ_rom| over the run, leaving out samples taken exactly at a
/// current step (where the ROM has already jumped and the averaged plant not).
fn delta_error(rom: &[Record], avg: &[Record]) -> f64 {
    rom.iter()
        .zip(avg)
        .skip(1)
        .zip(rom)
        .filter(|((a, _), prev)| a.truth.phase == prev.truth.phase)
        .map(|((a, b), _)| {
            assert_eq!(a.truth.time_s, b.truth.time_s);
            (a.truth.delta_rad - b.truth.delta_rad).abs()
        })
        .fold(0.0, f64::max)
}

#[test]
fn averaged_plant_converges_to_the_rom_as_the_current_loop_gets_faster() {
    // A settled case (table1, 3 pu/s, cleared 0.3 s after inception) and a
    // lost one (10 pu/s, cleared 0.5 s after inception) on the same grid.
    let base_at = |ramp: f64, clear: f64, plant: &str| {
        scenario(&format!(
            "output_rate_hz = 1000\n{}",
            paper("paper-table1", ramp, clear, plant)
        ))
    };
    let base = |clear: f64, plant: &str| base_at(42.6, clear, plant);
    let rom_ok = records(&base(0.4, ""));
    let mut errors = vec![];
    for bw in [100.0, 300.0, 1000.0, 3000.0] {
        let plant = format!("[plant]\nkind = \"averaged\"\ncurrent_bandwidth_hz = {bw}\n");
        let avg = base(0.4, &plant);
        errors.push(delta_error(&rom_ok, &records(&avg)));
        let rom_v = bench::run(&base(0.4, "")).unwrap().faults[0].verdict;
        let avg_v = bench::run(&avg).unwrap().faults[0].verdict;
        assert!(
            matches!(rom_v, Verdict::Settled { .. }) && matches!(avg_v, Verdict::Settled { .. }),
            "bw {bw}: {rom_v:?} vs {avg_v:?}"
        );
        if bw >= 1000.0 {
            let lost_rom = bench::run(&base_at(142.0, 0.6, "")).unwrap().faults[0].verdict;
            let lost_avg = bench::run(&base_at(142.0, 0.6, &plant)).unwrap().faults[0].verdict;
            assert!(
                matches!(lost_rom, Verdict::LostSynchronism { .. })
                    && matches!(lost_avg, Verdict::LostSynchronism { .. }),
                "bw {bw}: {lost_rom:?} vs {lost_avg:?}"
            );
        }
    }
    println!("max |δ_avg − δ_rom| at 100, 300, 1000, 3000 Hz: {errors:?} rad");
    // First order in 1/α: ×3 (×3.3) in bandwidth gives about ÷3 in error.
    for w in errors.windows(2) {
        assert!(w[1] < 0.45 * w[0], "δ error must fall as 1/α: {errors:?}");
    }
    assert!(errors[3] < 0.02, "{errors:?}");
}

#[test]
fn rk4_at_its_default_step_matches_dormand_prince() {
    let text = |solver: &str| {
        paper(
            "paper-table1",
            28.4,
            0.35,
            &format!("[plant]\nkind = \"averaged\"\n{solver}"),
        )
    };
    let rk4 = records(&scenario(&text("solver = \"rk4\"\n")));
    let dp5 = records(&scenario(&text("solver = \"dopri5\"\n")));
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for (a, b) in rk4.iter().zip(&dp5) {
        worst.0 = worst.0.max((a.truth.delta_rad - b.truth.delta_rad).abs());
        worst.1 = worst
            .1
            .max((a.truth.omega_rad_s - b.truth.omega_rad_s).abs());
        worst.2 = worst.2.max((a.sample.i_q - b.sample.i_q).abs());
    }
    assert!(
        worst.0 < 1e-6 && worst.1 < 1e-3 && worst.2 < 0.5,
        "RK4 vs DP5: |Δδ| {:.2e} rad, |Δω| {:.2e} rad/s, |Δi_q| {:.2e} A",
        worst.0,
        worst.1,
        worst.2
    );
}

#[test]
fn averaged_plant_rests_at_the_pre_fault_equilibrium() {
    let sc = scenario(
        "duration_s = 0.5\n[system]\npreset = \"paper-eq19\"\n\
         [plant]\nkind = \"averaged\"\nvoltage_feedforward_hz = 2000\nsolver = \"rk4\"\nrk4_step_us = 10\n",
    );
    for r in records(&sc) {
        assert!(r.truth.omega_rad_s.abs() < 1e-9, "{r:?}");
        assert!(r.sample.v_q.abs() < 1e-7, "{r:?}");
        assert!((r.sample.pll_frequency - 2.0 * std::f64::consts::PI * 50.0).abs() < 1e-9);
    }
}

#[test]
fn filtered_feed_forward_approaches_the_ideal_one() {
    let text = |ff: &str| {
        paper(
            "paper-table1",
            28.4,
            0.3,
            &format!("[plant]\nkind = \"averaged\"\nsolver = \"rk4\"\nrk4_step_us = 5\n{ff}"),
        )
    };
    let ideal = records(&scenario(&text("")));
    let mut errs = vec![];
    for f in [1000.0, 10_000.0] {
        let r = records(&scenario(&text(&format!("voltage_feedforward_hz = {f}\n"))));
        errs.push(delta_error(&ideal, &r));
    }
    assert!(errs[1] < errs[0] && errs[1] < 0.02, "{errs:?}");
}

#[test]
fn pll_frequency_limiter_bounds_the_frequency() {
    let sc = scenario(&paper(
        "paper-table1",
        42.6,
        0.8,
        "[plant]\nkind = \"averaged\"\npll_frequency_limit_hz = 5\n",
    ));
    let wg = sc.system.grid.omega_rad_s;
    let lim = 2.0 * std::f64::consts::PI * 5.0;
    let mut hit = false;
    for r in records(&sc) {
        let dev = r.sample.pll_frequency - wg;
        assert!(dev.abs() <= lim * (1.0 + 1e-12), "{dev}");
        hit |= dev.abs() > 0.999 * lim;
    }
    assert!(hit, "the limiter should act on this fault");
}

#[test]
fn bad_scenarios_give_one_clear_error() {
    let ok = "duration_s = 2\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\n";
    assert!(Scenario::from_toml_str(ok).is_ok());
    let cases: &[(&str, &str)] = &[
        ("[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\n", "duration_s"),
        ("duration_s = 2\n[[fault]]\ninception_s = 0.1\n", "clearing_s"),
        ("duration_s = 2\nbogus = 1\n", "bogus"),
        ("duration_s = 2\n[plant]\nkind = \"spice\"\n", "spice"),
        ("duration_s = 2\n[[fault]]\ninception_s = 0.3\nclearing_s = 0.1\n", "not after its inception"),
        (
            "duration_s = 2\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\n\
             [[fault]]\ninception_s = 0.2\nclearing_s = 0.5\n",
            "overlap",
        ),
        ("duration_s = 0.2\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\n", "ends before"),
        (
            "duration_s = 2\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\npost_scr = 0.7\n",
            "after fault[0]",
        ),
        ("duration_s = 2\n[system]\npre_id_pu = 1.5\n", "pre-fault"),
        ("duration_s = 2\n[system]\npreset = \"nope\"\n", "unknown preset"),
        (
            "duration_s = 2\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\nramp_ka_per_s = -1\n",
            "ramp_ka_per_s",
        ),
        (
            "duration_s = 2\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\niq_pu = -1\ngrid_code_k = 2\n",
            "exclusive",
        ),
        ("duration_s = 2\n[plant]\ncurrent_bandwidth_hz = 500\n", "only applies"),
        ("duration_s = 2\n[plant]\nkind = \"averaged\"\nsolver = \"rk4\"\nrk4_step_us = 400\n", "too long"),
        ("duration_s = 2\noutput_rate_hz = 0\n", "output_rate_hz"),
        ("duration_s = 2\n[noise]\nseed = 1\njitter_std_us = -3\n", "jitter"),
    ];
    for (text, needle) in cases {
        let e = Scenario::from_toml_str(text).expect_err(text);
        let msg = e.to_string();
        assert!(msg.contains(needle), "{text:?}: {msg}");
        let kind_ok = match needle {
            &"after fault[0]" | &"pre-fault" => matches!(e, BenchError::NoEquilibrium(_)),
            &"duration_s" | &"clearing_s" | &"bogus" | &"spice" => {
                matches!(e, BenchError::Parse { .. })
            }
            _ => matches!(e, BenchError::Invalid(_)),
        };
        assert!(kind_ok, "{text:?}: {e:?}");
    }
    // An edited SI scenario is checked again by `run`.
    let mut sc = scenario(ok);
    sc.faults[0].clearing_s = 0.05;
    assert!(matches!(bench::run(&sc), Err(BenchError::Invalid(_))));
}

#[test]
fn noise_and_jitter_are_reproducible_by_seed() {
    let text = |seed: u64| {
        format!(
            "{}[noise]\nseed = {seed}\nvoltage_std_pu = 0.01\ncurrent_std_pu = 0.01\njitter_std_us = 10\n",
            paper("paper-table1", 28.4, 0.3, "[plant]\nkind = \"averaged\"\n")
        )
    };
    let a = records(&scenario(&text(7)));
    let b = records(&scenario(&text(7)));
    let c = records(&scenario(&text(8)));
    assert_eq!(a, b);
    assert_ne!(a[10].sample, c[10].sample);
    // Jitter moves the instants but keeps them ordered; the truth is noise-free.
    let period = 1e-4;
    let mut moved = 0;
    for (k, w) in a.windows(2).enumerate() {
        assert!(w[1].sample.time > w[0].sample.time);
        assert!((w[0].sample.time - k as f64 * period).abs() <= 0.45 * period + 1e-15);
        moved += usize::from(w[0].sample.time != k as f64 * period);
        assert_eq!(w[0].sample.time, w[0].truth.time_s);
    }
    assert!(moved > a.len() / 2);
    let diffs: Vec<f64> = a.iter().map(|r| r.sample.v_d - r.truth.v_d_v).collect();
    let rms = (diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64).sqrt();
    let vb = 690.0 * (2.0f64 / 3.0).sqrt();
    assert!((rms / (0.01 * vb) - 1.0).abs() < 0.05, "rms {rms}");
}

#[test]
fn fault_sequence_with_a_weaker_grid_afterwards() {
    let sc = scenario(
        "duration_s = 6\n[system]\npreset = \"paper-table1\"\n\
         [[fault]]\ninception_s = 0.1\nclearing_s = 0.25\n\
         [[fault]]\ninception_s = 3.0\nclearing_s = 3.1\npost_scr = 1.1\npost_id_pu = 0.8\n\
         residual_vg_pu = 0.2\ngrid_code_k = 2\n",
    );
    assert_eq!(sc.faults[1].during.i_q_a, -sc.system.base.current_peak_a);
    for plant in [
        bench::PlantConfig::ReducedOrder,
        scenario("duration_s = 1\n[plant]\nkind = \"averaged\"\ncurrent_bandwidth_hz = 500\n")
            .plant,
    ] {
        let sc = Scenario {
            plant,
            ..sc.clone()
        };
        let o = bench::run(&sc).unwrap();
        assert_eq!(o.faults.len(), 2);
        assert!(o.all_settled(), "{o:?}");
        // The second fault settles at the weaker grid's equilibrium.
        let g = sc.grid_after(1);
        let gamma = g.omega_rad_s * g.l_h * sc.faults[1].post.i_d_a / sc.faults[1].post.v_g_v;
        assert!((o.faults[1].stable_delta_rad - gamma.asin()).abs() < 1e-3);
        let Verdict::Settled { at_s, .. } = o.faults[1].verdict else {
            unreachable!()
        };
        assert!(at_s > 3.1 && at_s < 6.0);
    }
}

#[test]
fn files_round_trip_and_the_examples_run() {
    let dir = std::env::temp_dir().join(format!("tlroa-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sc = scenario(&format!(
        "converter_id = \"wt-07\"\noutput_rate_hz = 2000\n{}",
        paper("paper-eq19", 28.4, 0.3, "[plant]\nkind = \"averaged\"\n")
    ));
    let recs = records(&sc);
    let jsonl = dir.join("run.jsonl");
    let o = bench::write_samples_to_file(&sc, &jsonl, false).unwrap();
    assert_eq!(o, bench::run(&sc).unwrap());
    let text = std::fs::read_to_string(&jsonl).unwrap();
    let back: Vec<bench::Sample> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(back.len(), recs.len());
    // serde_json's default float parser may be off by one ulp.
    let close = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * a.abs().max(b.abs());
    for (a, r) in back.iter().zip(&recs) {
        let b = &r.sample;
        assert_eq!(a.converter_id, b.converter_id);
        for (x, y) in [
            (a.time, b.time),
            (a.v_d, b.v_d),
            (a.v_q, b.v_q),
            (a.i_d, b.i_d),
            (a.i_q, b.i_q),
            (a.pll_angle, b.pll_angle),
            (a.pll_frequency, b.pll_frequency),
        ] {
            assert!(close(x, y), "{a:?} vs {b:?}");
        }
    }
    let csv = dir.join("run.csv");
    bench::write_samples_to_file(&sc, &csv, true).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with(bench::CSV_HEADER));
    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(first[1], "wt-07");
    assert_eq!(first[2].parse::<f64>().unwrap(), recs[0].sample.v_d);
    assert!(bench::write_samples_to_file(&sc, &dir.join("run.txt"), false).is_err());
    std::fs::remove_dir_all(&dir).ok();

    let examples =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch-scripts/scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(&examples).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) == Some("toml") {
            // A farm scenario resolves here; tests/farm.rs runs it.
            let text = std::fs::read_to_string(&path).unwrap();
            if bench::farm::is_farm(&text) {
                bench::farm::FarmScenario::from_toml_str(&text)
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                continue;
            }
            let sc = Scenario::from_toml_file(&path).unwrap_or_else(|e| panic!("{e}"));
            let o = bench::run(&sc).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(o.faults.len(), sc.faults.len());
            n += 1;
        }
    }
    assert!(
        n >= 3,
        "expected the documented examples in {}",
        examples.display()
    );
}

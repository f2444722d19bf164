//! The TLRoA's clearing windows against the lab test-bench plants, and the
//! `tlroa bench` command line.
//!
//! "Stable" is the TLRoA's own definition throughout: inside `V ≤ c` at
//! clearing + ramp + settle, from the nearest 2π image of the post-fault
//! equilibrium, evaluated on the plant's *true* (δ, ω). The bench's band
//! verdict (|Δδ| < 0.02 rad, |ω| < 0.5 rad/s) is 4–6 times wider than the
//! ellipse (|Δδ| ≲ 4.5 mrad, |ω| ≲ 0.09 rad/s for c = 0.001), so "in the
//! bands by the deadline" is reached earlier and its window edges lie
//! later than the TLRoA's; it may only be implied by TLRoA-stability.

use std::f64::consts::PI;
use std::process::Command;
use tlroa::assessment::{all_windows, FaultOnPrediction, RampWindows};
use tlroa::bench::{self, Scenario, Simulation};
use tlroa::model::{Settings, Vec2};
use tlroa::table::TlroaTable;

const INCEPTION_S: f64 = 0.1;

fn engine(preset: &str) -> (TlroaTable, Vec<RampWindows>) {
    let s = Settings::preset(preset).unwrap();
    let (p, sc) = (s.system(), s.scenario());
    let table = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
    let pred = FaultOnPrediction::from_pre_fault(&p, &sc, sc.horizon_s).unwrap();
    let w = all_windows(&pred, &table);
    (table, w)
}

/// The preset's fault on the reduced-order plant, cleared `t_c` after inception.
fn rom_scenario(preset: &str, ramp_a_per_s: f64, t_c: f64) -> Scenario {
    let mut sc = Scenario::from_toml_str(&format!(
        "duration_s = 5\n[system]\npreset = \"{preset}\"\n\
         [[fault]]\ninception_s = {INCEPTION_S}\nclearing_s = 0.2\nramp_ka_per_s = {}\n",
        ramp_a_per_s / 1e3
    ))
    .unwrap();
    sc.faults[0].clearing_s = INCEPTION_S + t_c;
    sc
}

/// V at the deadline (interpolated between the samples around it) and the
/// bench's band verdict, the run going on 1 s past the deadline.
fn observe(table: &TlroaTable, mut sc: Scenario) -> (f64, bool, f64) {
    let f = &sc.faults[0];
    let deadline =
        f.clearing_s + (f.post.i_d_a - f.during.i_d_a).abs() / f.ramp_a_per_s + sc.settle_s;
    sc.duration_s = deadline + 1.0;
    let mut sim = Simulation::new(&sc).unwrap();
    let mut prev: Option<(f64, f64, f64)> = None;
    let mut v = f64::INFINITY;
    for r in sim.by_ref() {
        let t = r.unwrap().truth;
        if t.time_s >= deadline {
            let (t0, d0, w0) = prev.unwrap();
            let s = (deadline - t0) / (t.time_s - t0);
            let p = Vec2::new(d0 + s * (t.delta_rad - d0), w0 + s * (t.omega_rad_s - w0));
            v = table.lyapunov.value_periodic(&p, Some(2.0 * PI));
            break;
        }
        prev = Some((t.time_s, t.delta_rad, t.omega_rad_s));
    }
    let o = sim.finish().unwrap();
    (v, o.faults[0].settled_by_deadline(), deadline)
}

/// Clearing times to test: 2 ms either side of every predicted edge and the
/// middle of every window and gap within the horizon.
fn test_points(w: &RampWindows, horizon_s: f64) -> Vec<f64> {
    let mut cuts = vec![0.0];
    cuts.extend(&w.critical_clearing_times_s);
    cuts.push(horizon_s);
    let mut pts: Vec<f64> = cuts.windows(2).map(|c| 0.5 * (c[0] + c[1])).collect();
    for e in &w.critical_clearing_times_s {
        pts.extend([e - 2e-3, e + 2e-3]);
    }
    pts.sort_by(f64::total_cmp);
    pts
}

#[test]
fn rom_plant_outcomes_equal_the_tlroa_prediction() {
    let (table, windows) = engine("paper-eq19");
    let horizon = table.scenario.horizon_s;
    let mut tested = 0;
    let mut band_disagreements = vec![];
    for w in &windows {
        assert!(!w.critical_clearing_times_s.is_empty(), "{w:?}");
        for t_c in test_points(w, horizon) {
            let (v, band_stable, _) =
                observe(&table, rom_scenario("paper-eq19", w.ramp_a_per_s, t_c));
            let expected = w.stable_at(t_c);
            let observed = v <= table.level;
            assert_eq!(
                observed,
                expected,
                "{:.1} kA/s cleared {t_c:.4} s after inception: V at the deadline {v:.3e} vs level {}, TLRoA says {}",
                w.ramp_a_per_s / 1e3,
                table.level,
                if expected { "stable" } else { "unstable" }
            );
            // The bands contain the ellipse: TLRoA-stable implies settled in the bands.
            if observed {
                assert!(band_stable, "{t_c}: inside V ≤ c but not in the bands");
            }
            if band_stable != expected {
                band_disagreements.push((w.ramp_a_per_s / 1e3, t_c));
            }
            tested += 1;
        }
    }
    // 7 edges (6 at 28.4 kA/s, 1 at 42.6 kA/s) ±2 ms, and 7 + 2 window/gap middles.
    assert_eq!(tested, 2 * 7 + 9, "edges ±2 ms and window/gap middles");
    // For the record: where the band verdict alone differs from the TLRoA.
    eprintln!("band verdict differs from the TLRoA at {band_disagreements:?}");
}

fn tlroa_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tlroa"))
}

/// `tlroa bench validate --json` on paper-eq19.
fn validate_json(extra: &[&str]) -> serde_json::Value {
    let out = tlroa_bin()
        // paper-eq19's windows and gaps are ≥ 70 ms wide: a 5 ms scan finds every edge.
        .args([
            "bench",
            "validate",
            "--preset",
            "paper-eq19",
            "--bisect",
            "--scan-step-s",
            "0.005",
            "--json",
        ])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// (ramp kA/s, predicted edge s, observed − predicted s) per edge.
fn differences(doc: &serde_json::Value) -> Vec<(f64, f64, f64)> {
    doc["edges"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["ramp_ka_per_s"].as_f64().unwrap(),
                e["edge_s"].as_f64().unwrap(),
                e["difference_s"]
                    .as_f64()
                    .unwrap_or_else(|| panic!("no observed edge near {e}")),
            )
        })
        .collect()
}

/// Averaged plant, default 300 Hz current loop: observed critical clearing
/// times (scan, then bisection to 0.1 ms; paired in order) are LATER than the TLRoA's by, as measured,
///
/// | kA/s | predicted s | observed − predicted |
/// |------|-------------|----------------------|
/// | 28.4 | 0.3827 | +11.2 ms |
/// | 28.4 | 0.4724 | +10.7 ms |
/// | 28.4 | 0.6740 | +11.8 ms |
/// | 28.4 | 0.7452 | +11.4 ms |
/// | 28.4 | 0.8822 | +12.0 ms |
/// | 28.4 | 0.9499 | +11.7 ms |
/// | 42.6 | 0.1615 | +9.0 ms  |
///
/// so the tolerance is 0 < Δ ≤ 13 ms. Cause: at inception i_d falls from
/// 1 pu to 0.01 pu through the loop's lag 1/α instead of stepping, and the
/// ω_g·L·i_d term of v_q (≈ 500 V at 1 pu) feeds the PLL integrator an extra
/// k_i·ω_g·L·Δi_d/α ≈ 0.4 rad/s; with ξ̇ ≈ −33 rad/s² on the fault-on
/// trajectory (V_g = 0) that is ~12 ms of drift. The shift scales as 1/α
/// (measured +3.3 ms at 1 kHz, +1.1 ms at 3 kHz, +0.34 ms at 10 kHz). For the
/// closing edges the TLRoA is conservative; for the re-opening edges it is
/// not: 2 ms after a predicted re-opening the 300 Hz plant is still unstable.
#[test]
fn averaged_plant_critical_clearing_times_agree_within_the_measured_tolerance() {
    let doc = validate_json(&[]);
    let diffs = differences(&doc);
    eprintln!("300 Hz: {diffs:?}");
    assert_eq!(diffs.len(), 7);
    for &(ramp, edge, d) in &diffs {
        assert!(
            d > 0.0 && d <= 13e-3,
            "{ramp} kA/s edge {edge}: Δ = {:.2} ms",
            d * 1e3
        );
    }
    // Every closing edge still holds 2 ms before it (the conservative side).
    for e in doc["edges"].as_array().unwrap() {
        if e["expected_before"].as_bool().unwrap() {
            assert!(e["before"]["time_limited_stable"].as_bool().unwrap(), "{e}");
        }
    }
    // The discrepancy is the current loop's: ten times the bandwidth, a tenth of the shift.
    let fast = differences(&validate_json(&["--current-bandwidth-hz", "3000"]));
    for (&(_, edge, slow), &(_, _, fast)) in diffs.iter().zip(&fast) {
        assert!(
            fast > 0.0 && fast < 0.15 * slow,
            "edge {edge}: {slow} at 300 Hz, {fast} at 3 kHz"
        );
    }
    let rom_doc = validate_json(&["--plant", "reduced-order"]);
    assert_eq!(rom_doc["all_agree"], true);
    assert!(doc["observed"]
        .as_array()
        .unwrap()
        .iter()
        .all(|o| o["paired_in_order"] == true));
    let rom = differences(&rom_doc);
    for &(_, edge, d) in &rom {
        assert!(d.abs() <= 0.1e-3, "ROM edge {edge}: Δ = {d}");
    }
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_scenarios_give_one_error_line_and_exit_code_2() {
    let dir = std::env::temp_dir().join(format!("tlroa-bench-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ok = "duration_s = 1\n[[fault]]\ninception_s = 0.1\nclearing_s = 0.3\n";
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![write(&dir, "unknown.toml", "duration_s = 1\nbogus = 1\n")
                .display()
                .to_string()],
            "unknown field `bogus`",
        ),
        (
            vec![write(&dir, "syntax.toml", "duration_s = = 1\n")
                .display()
                .to_string()],
            "line 1",
        ),
        (
            vec![write(
                &dir,
                "timing.toml",
                "duration_s = 1\n[[fault]]\ninception_s = 0.3\nclearing_s = 0.1\n",
            )
            .display()
            .to_string()],
            "not after its inception",
        ),
        (
            vec![dir.join("missing.toml").display().to_string()],
            "cannot read",
        ),
    ];
    let good = write(&dir, "ok.toml", ok);
    let mut all = cases
        .into_iter()
        .map(|(a, needle)| {
            (
                vec![
                    "--scenario".to_string(),
                    a[0].clone(),
                    "--out".into(),
                    dir.join("o.csv").display().to_string(),
                ],
                needle,
            )
        })
        .collect::<Vec<_>>();
    all.push((
        vec![
            "--scenario".into(),
            good.display().to_string(),
            "--out".into(),
            dir.join("o.txt").display().to_string(),
        ],
        ".csv or .jsonl",
    ));
    all.push((
        vec!["--out".into(), dir.join("o.csv").display().to_string()],
        "--scenario",
    ));
    for (args, needle) in &all {
        let out = tlroa_bin().arg("bench").args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
        assert_eq!(err.lines().count(), 1, "{args:?}: one line, got {err:?}");
        assert!(
            err.starts_with("tlroa: ") && err.contains(needle),
            "{args:?}: {err}"
        );
    }
    // A bad validate flag, too.
    let out = tlroa_bin()
        .args(["bench", "validate", "--offset-s", "-1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err:?}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_run_writes_the_file_and_prints_the_true_outcome() {
    let dir = std::env::temp_dir().join(format!("tlroa-bench-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("launch-scripts/scenarios/paper-fault-rom.toml");
    let csv = dir.join("run.csv");
    let out = tlroa_bin()
        .arg("bench")
        .arg("--scenario")
        .arg(&scenario)
        .arg("--out")
        .arg(&csv)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sc = Scenario::from_toml_file(&scenario).unwrap();
    let truth = bench::run(&sc).unwrap();
    // serde_json's default float parser may be off by an ulp: compare field by field.
    let want = serde_json::to_value(&truth).unwrap();
    let (got, want) = (&doc["outcome"]["faults"][0], &want["faults"][0]);
    for (k, w) in want.as_object().unwrap() {
        match (w.as_f64(), got[k].as_f64()) {
            (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0), "{k}"),
            _ => assert_eq!(&got[k], w, "{k}"),
        }
    }
    let lines = std::fs::read_to_string(&csv).unwrap().lines().count() as u64;
    assert_eq!(lines, doc["samples"].as_u64().unwrap() + 1);
    // The words say what happened.
    let out = tlroa_bin()
        .arg("bench")
        .arg("--scenario")
        .arg(&scenario)
        .arg("--out")
        .arg(dir.join("run.jsonl"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("resynchronised") && text.contains("without a pole slip"),
        "{text}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `tlroa bench` without `--out` publishes every sample, in real time, to the
/// monitor's own Zenoh receive path (`transport::start`), equal to the file output.
#[cfg(feature = "zenoh")]
#[test]
fn bench_publishes_every_sample_to_the_monitors_zenoh_receiver() {
    use std::time::{Duration, Instant};
    use tlroa::transport::{self, Inbound};
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let scenario = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("launch-scripts/scenarios/paper-fault-averaged.toml");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let (tx, mut rx) = tokio::sync::mpsc::channel(100_000);
    let config = transport::Config::zenoh_only(vec![endpoint.clone()], vec![]);
    let publisher = rt.block_on(transport::start(&config, tx)).unwrap();
    let started = Instant::now();
    let out = tlroa_bin()
        .arg("bench")
        .arg("--scenario")
        .arg(&scenario)
        .args(["--no-dds", "--zenoh-connect", &endpoint, "--rate-hz", "500"])
        .args(["--start-delay-s", "0.5", "--json"])
        .output()
        .unwrap();
    let wall = started.elapsed().as_secs_f64();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut got = vec![];
    rt.block_on(async {
        while let Ok(Some(m)) = tokio::time::timeout(Duration::from_secs(1), rx.recv()).await {
            if let Inbound::Measurement(m) = m {
                got.push(m);
            }
        }
    });
    rt.block_on(publisher.close());
    // Paced in real time: 3.5 s of plant, after the 0.5 s start delay.
    assert!(wall > 3.9, "{wall} s");
    let mut sc = Scenario::from_toml_file(&scenario).unwrap();
    sc.output_rate_hz = 500.0;
    let want: Vec<_> = Simulation::new(&sc)
        .unwrap()
        .map(|r| r.unwrap().sample)
        .collect();
    assert_eq!(doc["samples"].as_u64().unwrap(), want.len() as u64);
    assert_eq!(got.len(), want.len(), "every sample arrives");
    let t0 = f64::from(got[0].stamp);
    for (m, s) in got.iter().zip(&want) {
        assert_eq!(m.converter_id, s.converter_id);
        assert_eq!((m.v_d, m.v_q, m.i_d, m.i_q), (s.v_d, s.v_q, s.i_d, s.i_q));
        assert_eq!(
            (m.pll_angle, m.pll_frequency),
            (s.pll_angle, s.pll_frequency)
        );
        // Stamps: the start's wall clock plus the sample time.
        assert!(
            (f64::from(m.stamp) - t0 - s.time).abs() < 1e-5,
            "{m:?} vs {s:?}"
        );
    }
}

/// With a 3 Hz PLL frequency limiter (engine and plant: `--pll-freq-limit-hz`
/// sets both), on paper-eq19.
///
/// The reduced-order plant is the engine's limited model: every edge
/// agrees on both sides and every edge the 5 ms scan can resolve is found
/// within 0.1 ms (28.4 kA/s has two 0.2 ms windows the scan steps over).
///
/// The averaged plant's edges are EARLIER than predicted, measured at 42.6 kA/s:
///
/// | current loop | observed − predicted |
/// |--------------|----------------------|
/// | 300 Hz  | −16.3 … −36.6 ms |
/// | 1 kHz   | −7.3 … −17.7 ms  |
/// | 3 kHz   | −3.0 … −7.8 ms   |
/// | 10 kHz  | −1.1 … −3.0 ms   |
///
/// The engine's limited jump is the limit of a current loop whose τ → 0 (no
/// jump: the step's v_q spike saturates the PLL); a finite τ lets the PLL
/// move while the spike is below the limit, an error O(τ ln 1/τ), slower
/// than the unlimited model's O(τ) (+11 ms at 300 Hz, +1.1 ms at 3 kHz).
#[test]
fn with_a_frequency_limiter_the_plants_converge_on_the_engine() {
    let limited = ["--pll-freq-limit-hz", "3"];
    let rom = validate_json(&[&limited[..], &["--plant", "reduced-order"]].concat());
    assert_eq!(rom["all_agree"], true);
    assert_eq!(rom["settings"]["pll_freq_limit_hz"], 3.0);
    let edges = rom["edges"].as_array().unwrap();
    assert!(edges.len() >= 15, "{}", edges.len());
    let edge = |e: &serde_json::Value| {
        (
            e["ramp_ka_per_s"].as_f64().unwrap(),
            e["edge_s"].as_f64().unwrap(),
        )
    };
    let mut resolved = 0;
    for e in edges {
        let (ramp, t) = edge(e);
        // Edges with a neighbour closer than the scan step cannot all be found.
        if edges
            .iter()
            .map(edge)
            .any(|(r, u)| r == ramp && u != t && (u - t).abs() < 5e-3)
        {
            continue;
        }
        let d = e["difference_s"].as_f64().unwrap();
        assert!(d.abs() <= 0.1e-3, "ROM edge {t}: Δ = {d}");
        resolved += 1;
    }
    assert!(resolved >= 15, "{resolved}");
    let averaged = |hz: &str| {
        let doc = validate_json(
            &[
                &limited[..],
                &["--ramp-ka-per-s", "42.6", "--current-bandwidth-hz", hz],
            ]
            .concat(),
        );
        assert!(
            doc["observed"][0]["paired_in_order"] == true,
            "{hz} Hz: {doc}"
        );
        differences(&doc)
    };
    let slow = averaged("300");
    let fast = averaged("3000");
    eprintln!("limited, 300 Hz: {slow:?}\nlimited, 3 kHz: {fast:?}");
    assert_eq!(slow.len(), 9);
    assert_eq!(fast.len(), slow.len());
    for (&(_, edge, s), &(_, _, f)) in slow.iter().zip(&fast) {
        assert!(s < 0.0 && s > -40e-3, "edge {edge}: {s} at 300 Hz");
        assert!(
            f < 0.0 && f > 0.4 * s,
            "edge {edge}: {s} at 300 Hz, {f} at 3 kHz"
        );
    }
}

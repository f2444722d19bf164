//! The engine against brute force and against the paper's claims.

use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::model::Settings;
use tlroa::table::TlroaTable;
use tlroa::validate::validate;

#[path = "common/boundary.rs"]
mod boundary;

fn table(preset: &str) -> (TlroaTable, FaultOnPrediction) {
    table_of(&Settings::preset(preset).unwrap()).unwrap()
}

fn table_of(s: &Settings) -> Result<(TlroaTable, FaultOnPrediction), tlroa::Error> {
    let (p, sc) = (s.system(), s.scenario());
    let t = TlroaTable::compute(&p, &sc, &|_| {})?;
    let pred = FaultOnPrediction::from_pre_fault(&p, &sc, sc.horizon_s)?;
    Ok((t, pred))
}

/// TLRoA windows equal brute force on a 1 ms clearing-time grid, except
/// within 0.5 ms of an edge; and time-limited stable implies eventually stable.
fn agrees_with_brute_force(preset: &str) {
    let (t, pred) = table(preset);
    let report = validate(&t, &pred, 1e-3, 0.5e-3, &|| {}).unwrap();
    for r in &report {
        eprintln!(
            "{preset} {:.1} kA/s: tlroa {:?}\n  brute {:?}\n  eventually {:?}\n  disagreements {} (away from edges {}), samples {}",
            r.ramp_a_per_s / 1e3,
            r.tlroa.stable_intervals_s,
            r.brute_force_intervals_s,
            r.eventually_stable_intervals_s,
            r.disagreements,
            r.disagreements_away_from_edges,
            t.entries.iter().find(|e| e.ramp_a_per_s == r.ramp_a_per_s).unwrap().tlroa.samples()
        );
        assert_eq!(r.grid_points, 1001);
        assert_eq!(
            r.disagreements_away_from_edges, 0,
            "{preset} {}",
            r.ramp_a_per_s
        );
        assert_eq!(r.eventual_violations, 0, "{preset} {}", r.ramp_a_per_s);
        // Every TLRoA window, also those narrower than the grid (paper-table1
        // has one of 8 µs near 0.923 s), is stable by brute force at its middle.
        assert_eq!(
            r.window_midpoints_unstable, 0,
            "{preset} {}",
            r.ramp_a_per_s
        );
    }
}

/// The boundary itself, not only where the fault trajectory crosses it: a
/// point one tolerance to either side of the midpoints of 400 in-band
/// segments per ramp rate is on the side the TLRoA says (brute force).
fn boundary_separates_settling_from_not(preset: &str) {
    let (t, _) = table(preset);
    boundary::boundary_agrees(preset, &t, 400, 400, "");
}

#[test]
fn paper_eq19_boundary_separates_settling_from_not() {
    boundary_separates_settling_from_not("paper-eq19");
}

#[test]
fn paper_table1_boundary_separates_settling_from_not() {
    boundary_separates_settling_from_not("paper-table1");
}

#[test]
fn paper_eq19_windows_equal_brute_force() {
    agrees_with_brute_force("paper-eq19");
}

#[test]
fn paper_table1_windows_equal_brute_force() {
    agrees_with_brute_force("paper-table1");
}

#[test]
fn paper_claims_hold_on_paper_eq19() {
    let (t, pred) = table("paper-eq19");
    // The faster ramp has the smaller TLRoA.
    assert!(t.entries[1].tlroa.area() < t.entries[0].tlroa.area());
    // At 28.4 kA/s the post-clearing trajectory leaves and re-enters: ≥ 2 windows in 1 s.
    let w = all_windows(&pred, &t);
    assert!(w[0].stable_intervals_s.len() >= 2, "{:?}", w[0]);
    // The first 28.4 kA/s window closes near the 0.38 s, after the 42.6 kA/s one.
    let first_slow = w[0].stable_intervals_s[0][1];
    let first_fast = w[1].stable_intervals_s[0][1];
    assert!((first_slow - 0.38).abs() < 0.01, "{first_slow}");
    assert!(first_fast < first_slow);
}

/// The scan finds every window a dense scan of the same TLRoAs finds (one
/// clearing time every 2 µs): also the slivers of a few µs where the
/// post-clearing point grazes the boundary (paper-table1 has one of 12 µs
/// at 0.405 s), each within 3 µs of the dense scan's edges.
fn windows_equal_a_dense_scan((t, pred): (TlroaTable, FaultOnPrediction)) -> usize {
    let mut edges = 0;
    let pred = FaultOnPrediction::from_state(pred.model, pred.fault, 0.0, pred.state_at(0.0), 1.0)
        .unwrap();
    let w = all_windows(&pred, &t);
    let step = 2e-6;
    let n = (1.0 / step) as usize;
    for (e, w) in t.entries.iter().zip(&w) {
        // Runs of stable samples of the dense scan.
        let mut runs: Vec<[f64; 2]> = Vec::new();
        let mut start = None;
        for k in 0..=n {
            let tc = k as f64 * step;
            let stable = e.tlroa.contains(&pred.post_clearing_point(e, tc));
            match (stable, start) {
                (true, None) => start = Some(tc),
                (false, Some(s)) => {
                    runs.push([s, tc - step]);
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            runs.push([s, 1.0]);
        }
        eprintln!(
            "{:.1} kA/s: scan {:?}\n  dense {:?}",
            e.ramp_a_per_s / 1e3,
            w.stable_intervals_s,
            runs
        );
        for r in &runs {
            assert!(
                w.stable_intervals_s
                    .iter()
                    .any(|s| (s[0] - r[0]).abs() <= 3e-6 && (s[1] - r[1]).abs() <= 3e-6),
                "dense run {r:?} not found by the scan: {:?}",
                w.stable_intervals_s
            );
        }
        edges += w.critical_clearing_times_s.len();
        // And the scan claims nothing the dense scan does not see (windows
        // narrower than its step aside).
        for s in &w.stable_intervals_s {
            assert!(
                s[1] - s[0] < step
                    || runs
                        .iter()
                        .any(|r| (s[0] - r[0]).abs() <= 3e-6 && (s[1] - r[1]).abs() <= 3e-6),
                "scan window {s:?} not in the dense scan {runs:?}"
            );
        }
    }
    edges
}

#[test]
fn paper_table1_windows_and_slivers_equal_a_dense_scan() {
    windows_equal_a_dense_scan(table("paper-table1"));
}

#[test]
fn paper_eq19_windows_equal_a_dense_scan() {
    windows_equal_a_dense_scan(table("paper-eq19"));
}

/// The same on converters of the realistic space: the first six draws of
/// tests/engine_space.rs's seed (all get a TLRoA, draw 2 since the
/// convergence test folds δ; over the 1 s horizon from the pre-fault state
/// only draw 3 has edges, 4 of them: of the first 20 draws the only one).
#[test]
fn windows_of_converters_of_the_space_equal_a_dense_scan() {
    use rand::SeedableRng;
    let mut rng = rand::rngs::StdRng::seed_from_u64(20261215);
    let (mut scanned, mut edges) = (0, 0);
    for k in 0..6 {
        let s = tlroa::model::space::random_settings(&mut rng);
        let Ok(tp) = table_of(&s) else { continue };
        let e = windows_equal_a_dense_scan(tp);
        eprintln!("space draw {k}: {e} edges");
        scanned += 1;
        edges += e;
    }
    assert!(scanned == 6 && edges > 0, "{scanned} draws, {edges} edges");
}

/// A ramp rate whose TLRoA cannot be had (0.2 kA/s on `paper-eq19`: a
/// 70 s ramp, over the work cap at both tolerances, 24 s to fail in release) is said to be not
/// known, beside the other ramp rate's answer, and the command exits 2:
/// never a silent omission. Text and `--json`, run side by side.
#[test]
fn a_ramp_rate_without_a_tlroa_is_reported_not_known_and_fails_the_command() {
    let run = |json: bool| {
        let mut args = vec![
            "windows",
            "--preset",
            "paper-eq19",
            "--ramp-ka-per-s",
            "28.4",
            "--ramp-ka-per-s",
            "0.2",
        ];
        if json {
            args.push("--json");
        }
        std::process::Command::new(env!("CARGO_BIN_EXE_tlroa"))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (text, json) = (run(false), run(true));
    for (child, is_json) in [(text, false), (json, true)] {
        let out = child.wait_with_output().unwrap();
        let (stdout, stderr) = (
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr),
        );
        assert_eq!(out.status.code(), Some(2), "{stdout}\n{stderr}");
        let errors: Vec<&str> = stderr
            .lines()
            .filter(|l| l.starts_with("tlroa: "))
            .collect();
        assert_eq!(
            errors,
            ["tlroa: the TLRoA of 1 of 2 ramp rate(s) is not known: 0.2 kA/s (reasons above)"],
            "{stderr}"
        );
        if is_json {
            let doc: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
            assert_eq!(doc["ramp_rates"].as_array().unwrap().len(), 1);
            assert_eq!(doc["ramp_rates"][0]["ramp_ka_per_s"], 28.4);
            let nk = doc["not_known"].as_array().unwrap();
            assert_eq!(nk.len(), 1);
            assert_eq!(nk[0]["ramp_ka_per_s"], 0.2);
            assert!(nk[0]["not_known"]
                .as_str()
                .unwrap()
                .contains("point-intervals"));
        } else {
            assert!(stdout.contains("ramp 28.4 kA/s  (TLRoA:"), "{stdout}");
            assert!(
                stdout.contains("ramp 0.2 kA/s  NOT KNOWN (no TLRoA; never read as stable): TLRoA boundary did not converge"),
                "{stdout}"
            );
        }
    }
}

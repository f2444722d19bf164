//! The engine with a PLL frequency limiter (`pll_freq_limit_hz`): the
//! limited reduced-order model's TLRoA against brute force on the same
//! limited model, with limits that the fault-on trajectory runs into; the
//! limiter off changes nothing; bad limits are refused in one line.

use rand::SeedableRng;
use std::process::Command;
use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::model::space::{as_flags, random_settings, sweep_limit_hz};
use tlroa::model::Settings;
use tlroa::table::{cache, TlroaTable};
use tlroa::validate::validate;

#[path = "common/boundary.rs"]
mod boundary;

/// How long [s] and how hard (max |ω_u| / ω_max) the fault-on trajectory of
/// `s` presses on the limiter within the horizon (1 ms grid).
fn engagement(s: &Settings) -> (f64, f64) {
    let pred = FaultOnPrediction::from_pre_fault(&s.system(), &s.scenario(), s.horizon_s).unwrap();
    let lim = pred.model.omega_limit_rad_s.expect("a limiter");
    let n = (s.horizon_s / 1e-3).round() as usize;
    let (mut saturated, mut peak) = (0, 0.0f64);
    for k in 0..=n {
        let x = pred.state_at(k as f64 * 1e-3);
        let w = pred.model.omega(&x, &pred.fault).abs();
        saturated += usize::from(w > lim);
        peak = peak.max(w / lim);
    }
    (saturated as f64 * 1e-3, peak)
}

/// Brute force on `grid_s` agrees with the TLRoA windows away from edges
/// (±0.5 ms), every TLRoA window is stable at its middle, and time-limited
/// stable implies eventually stable. Returns the windows' edges per ramp rate.
fn agrees_with_brute_force(name: &str, s: &Settings, grid_s: f64) -> Vec<Vec<f64>> {
    let (p, sc) = (s.system(), s.scenario());
    let t = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
    let pred = FaultOnPrediction::from_pre_fault(&p, &sc, sc.horizon_s).unwrap();
    let report = validate(&t, &pred, grid_s, 0.5e-3, &|| {}).unwrap();
    for r in &report {
        eprintln!(
            "{name} {:.1} kA/s: tlroa {:?}\n  brute {:?}\n  disagreements {} (away from edges {})",
            r.ramp_a_per_s / 1e3,
            r.tlroa.stable_intervals_s,
            r.brute_force_intervals_s,
            r.disagreements,
            r.disagreements_away_from_edges,
        );
        assert_eq!(
            (
                r.disagreements_away_from_edges,
                r.window_midpoints_unstable,
                r.eventual_violations
            ),
            (0, 0, 0),
            "{name} {} A/s",
            r.ramp_a_per_s
        );
    }
    report
        .into_iter()
        .map(|r| r.tlroa.critical_clearing_times_s)
        .collect()
}

fn limited(preset: &str, hz: f64) -> Settings {
    Settings {
        pll_freq_limit_hz: Some(hz),
        ..Settings::preset(preset).unwrap()
    }
}

/// With the 3 Hz limiter the presets' boundaries are where brute force
/// has the edge: a point one tolerance to either side of 400 in-band
/// segments per ramp rate is on the side the TLRoA says. (Not so on every
/// limited converter: README, "The boundary itself against brute force".)
#[test]
fn presets_with_a_3_hz_limiter_have_their_boundary_where_brute_force_has_the_edge() {
    for preset in ["paper-eq19", "paper-table1"] {
        let s = limited(preset, 3.0);
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
        boundary::boundary_agrees(&format!("{preset} 3 Hz"), &t, 400, 400, "");
    }
}

/// Unlimited windows' edges, for comparison.
fn unlimited_edges(preset: &str) -> Vec<Vec<f64>> {
    let s = Settings::preset(preset).unwrap();
    let (p, sc) = (s.system(), s.scenario());
    let t = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
    let pred = FaultOnPrediction::from_pre_fault(&p, &sc, sc.horizon_s).unwrap();
    all_windows(&pred, &t)
        .into_iter()
        .map(|w| w.critical_clearing_times_s)
        .collect()
}

/// Whether two edge lists differ by more than 1 ms anywhere.
fn differ(a: &[Vec<f64>], b: &[Vec<f64>]) -> bool {
    a.iter()
        .zip(b)
        .any(|(x, y)| x.len() != y.len() || x.iter().zip(y).any(|(p, q)| (p - q).abs() > 1e-3))
}

/// 3 Hz on both presets: the fault-on PLL sits at the limit for hundreds of
/// milliseconds of the 1 s horizon (measured: 0.37 s on paper-eq19), the
/// windows move, and brute force on the limited model agrees on a 1 ms grid,
/// including paper-eq19's two 0.2 ms windows at 28.4 kA/s.
#[test]
fn presets_with_a_3_hz_limiter_agree_with_brute_force() {
    for preset in ["paper-eq19", "paper-table1"] {
        let s = limited(preset, 3.0);
        let (saturated_s, peak) = engagement(&s);
        eprintln!("{preset}: at the limit {saturated_s:.3} s of the fault-on horizon, peak |ω_u| {peak:.2} × the limit");
        // ω_u stays near the limit once there: the anti-windup winds ξ back.
        assert!(
            saturated_s > 0.2 && peak > 1.0,
            "{preset}: {saturated_s} s, {peak}"
        );
        let edges = agrees_with_brute_force(preset, &s, 1e-3);
        assert!(edges.iter().any(|e| !e.is_empty()), "{preset}: {edges:?}");
        assert!(
            differ(&edges, &unlimited_edges(preset)),
            "{preset}: the limiter changed nothing"
        );
    }
}

/// Converters of the space (`model::space`, this test's own seed) that
/// lose synchronism within the horizon for some clearing times, each with a
/// limit at 60 % of the peak |ω_u| of its fault-on trajectory (so it
/// engages, and at ≥ 1.2 Hz, as real limiters are): brute force agrees with
/// the limited TLRoA on a 2 ms grid (0.5 ms from edges excepted).
#[test]
fn converters_of_the_space_with_an_engaged_limiter_agree_with_brute_force() {
    const SEED: u64 = 9_2026;
    // Set 12 (17.8 Hz, at the limit 0.36 s, 6 edges); 2, 5, 7 before it are
    // stable throughout (2 needs 3.7 M point-intervals: over the work cap
    // until it was raised to 4 M). Later draws that engage a limit: 67 and
    // 77 computed, 38 and 52 since the retry at rtol 1e-7; 71 exceeds the
    // caps with it (and without it): README, "The engine in detail", known gap.
    const WANTED: usize = 1;
    let mut rng = rand::rngs::StdRng::seed_from_u64(SEED);
    let mut checked = 0;
    let mut over_cap = Vec::new();
    let mut untrusted = Vec::new();
    for k in 0..80 {
        if checked == WANTED {
            break;
        }
        let mut s = random_settings(&mut rng);
        let flags = as_flags(&s);
        // Sets with no TLRoA at all are not this test's business.
        let Ok(pred) = FaultOnPrediction::from_pre_fault(&s.system(), &s.scenario(), s.horizon_s)
        else {
            continue;
        };
        let post = s.scenario().ramp_rates_a_per_s[0];
        if tlroa::model::PostFault::new(&s.system(), &s.scenario(), post).is_err() {
            continue;
        }
        let Some(hz) = sweep_limit_hz(pred.peak_omega_rad_s()) else {
            continue;
        };
        s.pll_freq_limit_hz = Some(hz);
        let table = match TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}) {
            Ok(t) => t,
            Err(e @ (tlroa::Error::NotHurwitz(_) | tlroa::Error::NoEquilibrium(_))) => {
                eprintln!("set {k}: refused: {e}");
                continue;
            }
            // Set 5 (1.24 Hz, k_i/k_p 44 /s): its limited TLRoA is not
            // served, its boundary probes call states stable that do not
            // settle (`TlroaTable::checked`); loud, not known. Any
            // other set so rejected is this test's failure.
            Err(tlroa::Error::Boundary(why)) if why.contains("not trusted") => {
                eprintln!("set {k}: {why}\n  tlroa windows {flags} --pll-freq-limit-hz {hz}");
                if k != 5 {
                    untrusted.push(k);
                }
                continue;
            }
            // Known gap: a limited TLRoA can exceed the work cap where the
            // unlimited one does too (52 and 71). Loud, never wrong; what the
            // limiter alone makes fail is this test's failure.
            Err(e @ tlroa::Error::Boundary(_)) => {
                let unlimited = Settings {
                    pll_freq_limit_hz: None,
                    ..s.clone()
                };
                let also = matches!(
                    TlroaTable::compute(&unlimited.system(), &unlimited.scenario(), &|_| {}),
                    Err(tlroa::Error::Boundary(_))
                );
                eprintln!(
                    "set {k}: over the caps{}: {e}\n  tlroa windows {flags} --pll-freq-limit-hz {hz}",
                    if also { ", without the limiter too" } else { "" }
                );
                if !also {
                    over_cap.push(k);
                }
                continue;
            }
            Err(e) => panic!("set {k}: {e}\n  tlroa windows {flags} --pll-freq-limit-hz {hz}"),
        };
        let pred =
            FaultOnPrediction::from_pre_fault(&table.params, &table.scenario, s.horizon_s).unwrap();
        let edges: usize = all_windows(&pred, &table)
            .iter()
            .map(|w| w.critical_clearing_times_s.len())
            .sum();
        let (saturated_s, _) = engagement(&s);
        eprintln!(
            "set {k}: limit {hz:.2} Hz, at it {saturated_s:.3} s, {edges} edges\n  tlroa validate {flags} --pll-freq-limit-hz {hz}"
        );
        if edges == 0 {
            continue;
        }
        assert!(saturated_s > 0.0);
        agrees_with_brute_force(&format!("set {k}"), &s, 2e-3);
        checked += 1;
    }
    assert_eq!(checked, WANTED, "sets of the space with windows checked");
    assert!(over_cap.is_empty(), "sets {over_cap:?} over the caps");
    assert!(untrusted.is_empty(), "sets {untrusted:?} not trusted");
}

/// Set 5 of the sweep above (1.24 Hz, k_i/k_p = 44 /s): the limited TLRoA
/// of its 43.6 kA/s ramp rate puts states inside it that brute force finds
/// do not settle (its boundary probes); it is refused in one line, so the
/// monitor reports that ramp rate not known instead of a wrong "stable".
#[test]
fn a_limited_tlroa_that_brute_force_contradicts_is_not_served() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(9_2026);
    let mut s = random_settings(&mut rng);
    for _ in 0..5 {
        s = random_settings(&mut rng);
    }
    let pred = FaultOnPrediction::from_pre_fault(&s.system(), &s.scenario(), s.horizon_s).unwrap();
    s.pll_freq_limit_hz = Some(sweep_limit_hz(pred.peak_omega_rad_s()).unwrap());
    s.ramp_ka_per_s.truncate(1);
    match TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}) {
        Err(tlroa::Error::Boundary(why)) => {
            assert!(why.contains("not trusted") && !why.contains('\n'), "{why}")
        }
        other => panic!("{}: {:?}", as_flags(&s), other.map(|t| t.entries.len())),
    }
}

/// Without a limit nothing changes: the settings hash (the table cache's
/// key) is the one of settings that never heard of the field, and the
/// serialised settings do not mention it; with one it is a new key.
#[test]
fn no_limiter_is_todays_engine() {
    let s = Settings::preset("paper-eq19").unwrap();
    let json = serde_json::to_string(&s).unwrap();
    assert!(!json.contains("pll_freq_limit"), "{json}");
    let from_old_file: Settings = serde_json::from_str(&json).unwrap();
    assert_eq!(from_old_file, s);
    assert_eq!(cache::key(&from_old_file), cache::key(&s));
    assert_ne!(cache::key(&limited("paper-eq19", 3.0)), cache::key(&s));
    assert_ne!(
        cache::key(&limited("paper-eq19", 3.0)),
        cache::key(&limited("paper-eq19", 4.0))
    );
    assert_eq!(s.system().pll.freq_limit_rad_s, None);
}

fn tlroa_bin(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tlroa"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// `--pll-freq-limit-hz` with a non-positive or non-finite value, or one
/// that the initial ellipse already reaches: one error line, exit code 2.
/// A config file's `pll_freq_limit_hz` works as the flag does.
#[test]
fn bad_limits_are_refused_in_one_line() {
    for (v, needle) in [
        ("0", "pll_freq_limit_hz must be a positive number"),
        ("-3", "pll_freq_limit_hz must be a positive number"),
        ("nan", "pll_freq_limit_hz must be a positive number"),
        ("inf", "pll_freq_limit_hz must be a positive number"),
        // |ω| ≤ 0.088 rad/s on the paper's ellipse V ≤ 0.001: 0.01 Hz is inside it.
        (
            "0.01",
            "limiter must be inactive around the post-fault equilibrium",
        ),
    ] {
        let flag = format!("--pll-freq-limit-hz={v}");
        let (code, stdout, stderr) = tlroa_bin(&["windows", "--preset", "paper-eq19", &flag]);
        assert_eq!(code, Some(2), "{v}: {stderr}");
        assert!(stdout.is_empty(), "{v}");
        assert_eq!(stderr.lines().count(), 1, "{v}: {stderr:?}");
        assert!(
            stderr.starts_with("tlroa: ") && stderr.contains(needle),
            "{v}: {stderr}"
        );
    }
    let dir = std::env::temp_dir().join(format!("tlroa-limiter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, "pll_freq_limit_hz = 3.0\nramp_ka_per_s = [42.6]\n").unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["windows", "--preset", "paper-eq19", "--json"];
        args.extend(extra);
        let (code, stdout, stderr) = tlroa_bin(&args);
        assert_eq!(code, Some(0), "{stderr}");
        let doc: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        doc
    };
    let by_file = run(&["--config", cfg.to_str().unwrap()]);
    let by_flag = run(&["--pll-freq-limit-hz", "3", "--ramp-ka-per-s", "42.6"]);
    assert_eq!(by_file["settings"]["pll_freq_limit_hz"], 3.0);
    let iv = |d: &serde_json::Value| d["ramp_rates"][0]["stable_intervals_s"].clone();
    assert!(iv(&by_flag).is_array());
    assert_eq!(iv(&by_file), iv(&by_flag));
    let unlimited = run(&["--ramp-ka-per-s", "42.6"]);
    assert_ne!(iv(&unlimited), iv(&by_flag));
    std::fs::remove_dir_all(&dir).ok();
}

//! The engine over the realistic space of converters (`model::space`), not
//! only the paper's: every TLRoA computed agrees with brute force away from
//! edges, and refusals are rare and say why.
//!
//! Set 2 of this seed is the hard one: its backward front winds onto a
//! rotating periodic orbit that dips into the band (a new winding every
//! ~70 ms of backward time, each a few 10⁻⁴ from the last); it exceeded the
//! work cap until the convergence test compared fronts folded onto one
//! period of δ. No set may exceed the caps now. Draws 2, 7 and 19 of
//! seed 7 have their own tests below (a family stretched past its
//! precision; a trace over the caps retried with tighter integration; thin
//! tongues traced again tighter).

use rand::SeedableRng;
use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::model::space::{as_flags, random_settings};
use tlroa::table::TlroaTable;
use tlroa::validate::validate;

#[path = "common/boundary.rs"]
mod boundary;

/// The test's own seed: the same 20 converters on every run.
const SEED: u64 = 20261215;
const SETS: usize = 20;

#[test]
fn random_converters_get_tlroas_that_agree_with_brute_force() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(SEED);
    let mut checked = 0;
    let mut over_cap = Vec::new();
    for k in 0..SETS {
        let s = random_settings(&mut rng);
        let flags = as_flags(&s);
        let table = match TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}) {
            Ok(t) => t,
            // No TLRoA exists: a refusal with its one-line reason.
            Err(e @ (tlroa::Error::NoEquilibrium(_) | tlroa::Error::NotHurwitz(_))) => {
                let why = e.to_string();
                assert!(!why.is_empty() && !why.contains('\n'), "{why}");
                eprintln!("set {k}: refused: {why}");
                continue;
            }
            Err(e @ tlroa::Error::Boundary(_)) => {
                eprintln!("set {k}: no TLRoA within the caps: {e}\n  tlroa windows {flags}");
                over_cap.push(k);
                continue;
            }
            Err(e) => panic!("set {k} failed: {e}\n  tlroa windows {flags}"),
        };
        agrees_with_brute_force(&format!("set {k}"), &table, s.horizon_s, &flags);
        checked += 1;
    }
    // The space is mostly solvable: most draws were checked, not refused.
    assert!(
        checked >= SETS / 2,
        "only {checked} of {SETS} sets had a TLRoA"
    );
    assert!(over_cap.is_empty(), "sets {over_cap:?} exceeded the caps");
}

/// Draw 2 of seed 7 (SCR 8, X/R 3.2, ω_n 84 rad/s, ζ 0.6): a family's kept
/// piece straddled the stable manifold of a saddle and was stretched 10⁹
/// times by the time it swung back into the band, so points integrated from
/// it scattered along the front and their halvings went past 200,000 points
/// in one interval. Now computed, and brute force agrees.
#[test]
fn a_family_stretched_past_its_precision_does_not_scatter_the_front() {
    let (s, flags, table) = seed_7_draw(2);
    agrees_with_brute_force("seed 7 draw 2", &table, s.horizon_s, &flags);
}

/// Draw 7 of seed 7 (SCR 1.15, X/R 22, ω_n ≈ 10 rad/s, settle 4.6 s): at
/// rtol 10⁻⁵ its backward front never stills and runs over the work cap
/// (raised to 20 M, it got there and was 0.7 ε off at the band's edge: its
/// own integration error, amplified). Traced once more at
/// `tlroa::tlroa::RETRY_RTOL` (with `RETRY_WORK_FACTOR` times the cap) its
/// 24.6 kA/s front stills after 1.9 s of settling, its 35.2 kA/s one needs
/// 5.3 M point-intervals, and brute force agrees with both. With a cap
/// too small for that, 35.2 kA/s is not known, with both tries in its
/// reason, and 24.6 kA/s is still served.
#[test]
fn a_trace_over_the_caps_is_retried_with_tighter_integration() {
    let (s, flags, table) = seed_7_draw(7);
    assert_eq!(table.entries.len(), 2, "{:?}", table.failed);
    for e in &table.entries {
        assert!(
            e.tlroa.stats.retried && e.tlroa.stats.settle_integrated_s < 0.5 * s.settle_s,
            "the tighter trace stills: {:?}",
            e.tlroa.stats
        );
    }
    agrees_with_brute_force("seed 7 draw 7", &table, s.horizon_s, &flags);
    // An eighth of the cap: the retry gets 3 M, enough for 24.6 kA/s only.
    let small = TlroaTable::compute_with(&s.system(), &s.scenario(), &|o| o.max_work /= 8, &|_| {})
        .unwrap();
    assert_eq!(small.entries.len(), 1, "{:?}", small.failed);
    assert!(small.entries[0].tlroa.stats.retried);
    let f = &small.failed[0];
    let r = &f.reason;
    assert!(
        r.contains("rtol 1e-7") && r.contains("rtol 1e-5") && !r.contains('\n'),
        "{r}"
    );
    assert_eq!(r.matches("--settle-s").count(), 1, "the advice once: {r}");
}

/// Draw 19 of seed 7: at rtol 10⁻⁵ its TLRoA has a stable sliver a
/// fraction of a tolerance wide that brute force does not have (states
/// called stable that do not settle: the points' integration error decides
/// a piece that thin). It has thin tongues, so it is traced again at
/// `tlroa::tlroa::RETRY_RTOL`, and every probe, those in the middle of the
/// tongues included, is on its side.
#[test]
fn a_tlroa_with_thin_tongues_is_traced_again_tighter() {
    let (_, flags, table) = seed_7_draw(19);
    assert!(
        table.entries.iter().any(|e| e.tlroa.stats.tongues_retraced),
        "{:?}",
        table
            .entries
            .iter()
            .map(|e| e.tlroa.stats)
            .collect::<Vec<_>>()
    );
    boundary::boundary_agrees(
        "seed 7 draw 19",
        &table,
        400,
        200,
        &format!("\n  tlroa validate {flags}"),
    );
}

/// Draw 4 of this seed (`space-4` of the benchmarks): 0.2 s into its
/// settling time every point of its backward front near the band has the
/// region on both sides on the cylinder (its other windings lie against it,
/// the gap between them narrower than an eighth of a tolerance), so the rest
/// of the settling time is skipped. The windows and the band's membership
/// are those of the trace without the skip, and brute force agrees.
#[test]
fn a_front_that_covers_the_band_skips_the_rest_of_the_settling_time() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(SEED);
    let s = (0..=4).map(|_| random_settings(&mut rng)).last().unwrap();
    let flags = as_flags(&s);
    let table = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
    let without = TlroaTable::compute_with(
        &s.system(),
        &s.scenario(),
        &|o| o.skip_when_covered = false,
        &|_| {},
    )
    .unwrap();
    assert_eq!(table.entries.len(), 2, "{:?}", table.failed);
    for (e, w) in table.entries.iter().zip(&without.entries) {
        let (a, b) = (&e.tlroa, &w.tlroa);
        assert!(
            a.stats.covered_skips >= 1
                && b.stats.covered_skips == 0
                && a.stats.settle_integrated_s < 0.7 * b.stats.settle_integrated_s
                && (a.stats.rhs_evaluations as f64) < 0.7 * b.stats.rhs_evaluations as f64,
            "{:?}\n{:?}",
            a.stats,
            b.stats
        );
        // Membership over the band, one period of δ, where either is
        // more than a tolerance from its boundary.
        let (lo, hi) = a.covered_x2;
        let tol_plane = a.boundary_tol * a.metric.x2_scale;
        let mut compared = 0;
        for i in 0..400 {
            for j in 0..100 {
                let p = tlroa::model::Vec2::new(
                    std::f64::consts::TAU * (i as f64 + 0.5) / 400.0,
                    lo + (hi - lo) * (j as f64 + 0.5) / 100.0,
                );
                let (da, db) = (a.signed_distance(&p), b.signed_distance(&p));
                if da.abs().max(db.abs()) > a.boundary_tol {
                    compared += 1;
                    assert_eq!(
                        da > 0.0,
                        db > 0.0,
                        "at {p:?}: {da} vs {db} ({tol_plane} rad/s)"
                    );
                }
            }
        }
        eprintln!(
            "space-4 {:.1} kA/s: membership compared at {compared} of 40000 grid points",
            e.ramp_a_per_s / 1e3
        );
        assert!(compared > 30_000, "{compared}");
    }
    let pred =
        FaultOnPrediction::from_pre_fault(&table.params, &table.scenario, s.horizon_s).unwrap();
    for (a, b) in all_windows(&pred, &table)
        .iter()
        .zip(&all_windows(&pred, &without))
    {
        assert_eq!(
            a.stable_intervals_s.len(),
            b.stable_intervals_s.len(),
            "{a:?} {b:?}"
        );
        for (x, y) in a.stable_intervals_s.iter().zip(&b.stable_intervals_s) {
            assert!(
                (x[0] - y[0]).abs() < 1e-4 && (x[1] - y[1]).abs() < 1e-4,
                "{a:?} {b:?}"
            );
        }
    }
    agrees_with_brute_force("space-4", &table, s.horizon_s, &flags);
}

/// Draw `k` of seed 7, its flags (printed, to rerun it) and its table.
fn seed_7_draw(k: usize) -> (tlroa::model::Settings, String, TlroaTable) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let s = (0..=k).map(|_| random_settings(&mut rng)).last().unwrap();
    let flags = as_flags(&s);
    eprintln!("tlroa windows {flags}");
    let table = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {})
        .unwrap_or_else(|e| panic!("{e}\n  tlroa windows {flags}"));
    (s, flags, table)
}

/// Brute force on a 2 ms grid agrees with `table`'s windows away from edges
/// (±0.5 ms), every window is stable at its middle, and time-limited stable
/// implies eventually stable.
fn agrees_with_brute_force(name: &str, table: &TlroaTable, horizon_s: f64, flags: &str) {
    let pred =
        FaultOnPrediction::from_pre_fault(&table.params, &table.scenario, horizon_s).unwrap();
    for r in validate(table, &pred, 2e-3, 0.5e-3, &|| {}).unwrap() {
        eprintln!(
            "{name} {:.1} kA/s: tlroa {:?} brute {:?}",
            r.ramp_a_per_s / 1e3,
            r.tlroa.stable_intervals_s,
            r.brute_force_intervals_s
        );
        assert_eq!(
            (r.disagreements_away_from_edges, r.window_midpoints_unstable, r.eventual_violations),
            (0, 0, 0),
            "{name}, {} A/s disagrees with brute force\n  tlroa validate {flags} --grid-step-s 0.002",
            r.ramp_a_per_s
        );
    }
    // And the boundary across the band: probes one tolerance to either side
    // of 200 in-band segments per ramp rate are where the TLRoA says (at
    // least 200 of the 400 simulated: the fewest measured is 265).
    boundary::boundary_agrees(
        name,
        table,
        200,
        200,
        &format!("\n  tlroa validate {flags}"),
    );
}

//! A wind farm in one monitor, in process: converters with their own
//! parameters and operating points, tables per key shared where identical,
//! one grid fault seen by all (the bench's farm scenarios, reduced-order
//! plant: exactly the engine's model).

#[path = "common/farm_sets.rs"]
mod farm_sets;

use farm_sets::FARM_SETS;
use std::collections::HashMap;
use std::sync::Arc;
use tlroa::assessment::{all_windows, FaultOnPrediction, RampWindows};
use tlroa::bench::farm::{FarmScenario, FarmSimulation};
use tlroa::model::Settings;
use tlroa::monitor::farm::Farm;
use tlroa::monitor::profile::Profile;
use tlroa::monitor::tables::{TableKey, TableRequest};
use tlroa::monitor::{Event, Monitor, MonitorConfig, Output};
use tlroa::table::{FailedRamp, TlroaTable, STILL_COMPUTING};
use tlroa::wire::{DataStatus, StabilityMargin};

/// The tables asked for, computed as the node would, counted per key.
#[derive(Default)]
struct Tables {
    computed: HashMap<TableKey, usize>,
    keep: HashMap<TableKey, Arc<TlroaTable>>,
}

impl Tables {
    fn serve(&mut self, monitor: &mut Monitor, requests: Vec<TableRequest>) {
        for r in requests {
            let t = Arc::new(
                TlroaTable::compute(&r.settings.system(), &r.settings.scenario(), &|_| {}).unwrap(),
            );
            *self.computed.entry(r.key.clone()).or_default() += 1;
            self.keep.insert(r.key.clone(), Arc::clone(&t));
            monitor.table_ready(&r.key, Ok(t));
        }
    }
}

fn profile(preset: &str, f: impl FnOnce(&mut Settings)) -> Arc<Profile> {
    let mut s = Settings::preset(preset).unwrap();
    f(&mut s);
    Arc::new(Profile::new(s, MonitorConfig::default()).unwrap())
}

/// A farm monitor whose one entry, `pattern`, is `paper-eq19` (no defaults).
fn paper_eq19_farm(pattern: &str) -> Monitor {
    let farm = Farm {
        default: None,
        entries: vec![(pattern.into(), profile("paper-eq19", |_| {}))],
    };
    Monitor::farm(farm, MonitorConfig::default())
}

/// Stream the farm through the monitor, serving every table request at
/// once (in line, as if computed in no time); each converter's outputs.
fn stream(
    monitor: &mut Monitor,
    tables: &mut Tables,
    farm: &FarmScenario,
) -> (HashMap<String, Vec<Output>>, Vec<tlroa::bench::Outcome>) {
    let mut outs: HashMap<String, Vec<Output>> = HashMap::new();
    let mut sim = FarmSimulation::new(farm).unwrap();
    for (_, r) in sim.by_ref() {
        let m = r.unwrap().sample.to_measurement();
        let mut out = monitor.push(&m);
        tables.serve(monitor, std::mem::take(&mut out.table_requests));
        outs.entry(m.converter_id.clone()).or_default().push(out);
    }
    (outs, sim.outcomes())
}

fn offline(t: &TlroaTable) -> Vec<RampWindows> {
    let pred = FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, 1.0).unwrap();
    all_windows(&pred, t)
}

fn margins(outs: &[Output]) -> Vec<&StabilityMargin> {
    outs.iter().filter_map(|o| o.margin.as_ref()).collect()
}

/// Two converters on feeders of different SCR through one monitor: each
/// one's windows agree with `tlroa windows` for its own parameters within
/// 1 ms; then one drifts and the other's table and margins stay as they
/// were.
#[test]
fn two_converters_of_different_scr_each_get_their_own_windows() {
    let farm = Farm {
        default: None,
        entries: vec![
            ("wt-a".into(), profile("paper-eq19", |_| {})),
            ("wt-b".into(), profile("paper-eq19", |s| s.scr = 1.08)),
        ],
    };
    let mut monitor = Monitor::farm(farm, MonitorConfig::default());
    let mut tables = Tables::default();
    let startup = monitor.prefetch();
    assert_eq!(startup.len(), 2);
    tables.serve(&mut monitor, startup);
    let scenario = FarmScenario::from_toml_str(
        r#"
        duration_s = 1.2
        [system]
        preset = "paper-eq19"
        [[fault]]
        inception_s = 0.1
        clearing_s = 1.0
        ramp_ka_per_s = 28.4
        [[converter]]
        id = "wt-a"
        [[converter]]
        id = "wt-b"
        [converter.system]
        scr = 1.08
        "#,
    )
    .unwrap();
    let (outs, _) = stream(&mut monitor, &mut tables, &scenario);
    let mut first_edges = Vec::new();
    for id in ["wt-a", "wt-b"] {
        let t = monitor.table_of(id).unwrap();
        let off = offline(t);
        let first: Vec<_> = outs[id]
            .iter()
            .flat_map(|o| o.windows.iter())
            .take(t.entries.len())
            .collect();
        assert_eq!(first.len(), 2, "{id}");
        first_edges.push(off[0].stable_intervals_s[0][0]);
        for (w, off) in first.iter().zip(&off) {
            assert_eq!(w.converter_id, id);
            assert_eq!(
                w.window_start.len(),
                off.stable_intervals_s.len(),
                "{id}: {w:?} vs {off:?}"
            );
            for (k, iv) in off.stable_intervals_s.iter().enumerate() {
                if iv[0] > 0.0 {
                    assert!((w.window_start[k] - iv[0]).abs() < 1e-3, "{id} start {k}");
                }
                if iv[1] < 0.99 {
                    assert!((w.window_end[k] - iv[1]).abs() < 1e-3, "{id} end {k}");
                }
            }
        }
    }
    // Different grids, different answers: the test would not see a shared table.
    assert!(
        (first_edges[0] - first_edges[1]).abs() > 0.01,
        "{first_edges:?}"
    );
    assert_eq!(tables.computed.len(), 2);
    assert!(tables.computed.values().all(|&n| n == 1));
}

/// A converter whose operating point drifts asks for its own table (the
/// pre-fault point measured, the configured post-fault target kept); the
/// other converter's table is the same `Arc` and its margins are exactly
/// those of a monitor that never saw the drifting one. A configured
/// post-fault target that differs from the pre-fault point is no drift
/// (i_d is compared with the pre-fault i_d).
#[test]
fn a_drift_retables_that_converter_only() {
    let entries = || {
        vec![
            (
                "wt-a".to_string(),
                profile("paper-eq19", |s| s.post_id_pu = 0.9),
            ),
            ("wt-b".to_string(), profile("paper-eq19", |_| {})),
        ]
    };
    let scenario = |ids: &str| {
        let mut text = String::from(
            "duration_s = 6.5\noutput_rate_hz = 2000\n[system]\npreset = \"paper-eq19\"\n",
        );
        if ids.contains('a') {
            text += "[[converter]]\nid = \"wt-a\"\n";
        }
        if ids.contains('b') {
            // Runs at 0.8 pu where the farm file says 1.0.
            text += "[[converter]]\nid = \"wt-b\"\n[converter.system]\npre_id_pu = 0.8\npost_id_pu = 0.8\n";
        }
        FarmScenario::from_toml_str(&text).unwrap()
    };
    let run = |ids: &str| {
        let farm = Farm {
            default: None,
            entries: entries(),
        };
        let mut monitor = Monitor::farm(farm, MonitorConfig::default());
        let mut tables = Tables::default();
        let startup = monitor.prefetch();
        tables.serve(&mut monitor, startup);
        let a_key = TableKey::of(entries()[0].1.settings.as_ref().unwrap());
        let before = Arc::clone(&tables.keep[&a_key]);
        let (outs, _) = stream(&mut monitor, &mut tables, &scenario(ids));
        (monitor, tables, outs, before)
    };
    let (monitor, tables, outs, a_before) = run("ab");
    let drifts: Vec<&str> = outs
        .values()
        .flatten()
        .flat_map(|o| &o.events)
        .filter_map(|e| match e {
            Event::TableRequested { converter_id, .. } => Some(converter_id.as_str()),
            _ => None,
        })
        .collect();
    assert_eq!(drifts, ["wt-b"], "wt-a runs at its configured point");
    let b_key = monitor.table_key_of("wt-b").unwrap();
    let b_table = monitor.table_of("wt-b").unwrap();
    let drifted = tables
        .computed
        .keys()
        .find(|k| *k == b_key)
        .expect("wt-b's new table was computed");
    assert_eq!(tables.computed[drifted], 1);
    assert!(
        (b_table.scenario.pre_fault.i_d_a / b_table.params.base.current_peak_a - 0.8).abs() < 0.011,
        "the measured pre-fault point"
    );
    assert!(
        (b_table.scenario.post_fault.i_d_a / b_table.params.base.current_peak_a - 1.0).abs()
            < 1e-12,
        "the configured post-fault target stays"
    );
    assert_eq!(
        tables.computed.len(),
        3,
        "wt-a, wt-b configured, wt-b drifted"
    );
    assert!(Arc::ptr_eq(monitor.table_of("wt-a").unwrap(), &a_before));
    let (_, _, alone, _) = run("a");
    let (with_b, without_b) = (margins(&outs["wt-a"]), margins(&alone["wt-a"]));
    assert!(!without_b.is_empty());
    assert_eq!(with_b.len(), without_b.len());
    // Debug strings: NaN distances compare equal as text.
    let text = |m: &StabilityMargin| format!("{m:?}");
    if let Some(k) = (0..with_b.len()).find(|&k| text(with_b[k]) != text(without_b[k])) {
        panic!(
            "wt-a's margin {k} differs:\n{:?}\n{:?}",
            with_b[k], without_b[k]
        );
    }
}

/// 100 converters from 10 parameter sets, one grid fault hitting all with
/// the residual voltage of their feeder: every converter's verdict at
/// clearing matches the bench's truth; one table per distinct key.
#[test]
fn a_hundred_converters_from_ten_sets_share_ten_tables() {
    // Ten sets (SCR, kp, ki) on five feeders (two with a residual voltage).
    let sets = FARM_SETS;
    let (inception_s, clearing_s) = (0.1, 0.37);
    let mut text = format!(
        "duration_s = 3.6\noutput_rate_hz = 2000\n[system]\npreset = \"paper-eq19\"\n[[fault]]\ninception_s = {inception_s}\nclearing_s = {clearing_s}\nramp_ka_per_s = 28.4\n"
    );
    let mut farm_file = String::new();
    for f in 0..5 {
        let residual = if f % 3 == 1 { 0.1 } else { 0.0 };
        text += &format!("[[feeder]]\nname = \"f{f}\"\nresidual_vg_pu = {residual}\n");
    }
    for (k, (scr, kp, ki)) in sets.iter().enumerate() {
        let f = k / 2;
        let residual = if f % 3 == 1 { 0.1 } else { 0.0 };
        let id = format!("wt-{k}");
        let fields = format!("scr = {scr}\nkp = {kp}\nki = {ki}\n");
        text += &format!(
            "[[converter]]\nid = \"{id}\"\ncount = 10\nfeeder = \"f{f}\"\n[converter.system]\n{fields}"
        );
        farm_file += &format!("[[converter]]\nid = \"{id}-*\"\n{fields}fault_vg_pu = {residual}\n");
        // The clearing time is well away from every critical clearing time
        // (else the test would hang on a millisecond either way).
        let mut s = Settings::preset("paper-eq19").unwrap();
        (s.scr, s.kp, s.ki, s.fault_vg_pu) = (*scr, *kp, *ki, residual);
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
        let after = clearing_s - inception_s;
        for e in &offline(&t)[0].critical_clearing_times_s {
            assert!((e - after).abs() > 3e-3, "set {k}: an edge at {e} s");
        }
    }
    let scenario = FarmScenario::from_toml_str(&text).unwrap();
    assert_eq!(scenario.converters.len(), 100);
    let base = Settings::preset("paper-eq19").unwrap();
    let farm = Farm::from_toml_str(
        &format!("unmatched = \"reject\"\n{farm_file}"),
        &base,
        &MonitorConfig::default(),
    )
    .unwrap();
    let mut monitor = Monitor::farm(farm, MonitorConfig::default());
    let mut tables = Tables::default();
    let (outs, truths) = stream(&mut monitor, &mut tables, &scenario);
    assert_eq!(tables.computed.len(), 10, "one table per distinct key");
    assert!(
        tables.computed.values().all(|&n| n == 1),
        "each computed once"
    );
    let mut verdicts = [0, 0];
    for (sc, truth) in scenario.converters.iter().zip(&truths) {
        let id = &sc.converter_id;
        let cleared = outs[id]
            .iter()
            .flat_map(|o| &o.events)
            .find_map(|e| match e {
                Event::FaultCleared {
                    predicted_stable_ramps_a_per_s,
                    ..
                } => Some(predicted_stable_ramps_a_per_s.contains(&28.4e3)),
                _ => None,
            })
            .unwrap_or_else(|| panic!("{id}: no clearing seen"));
        let stable = truth.faults[0]
            .time_limited_stable()
            .unwrap_or_else(|| panic!("{id}: the run ends before the TLRoA horizon"));
        assert_eq!(cleared, stable, "{id}: predicted {cleared}, truth {stable}");
        verdicts[usize::from(stable)] += 1;
        // Before its table came it was not known, never stable.
        for m in margins(&outs[id]) {
            if m.data_status == DataStatus::NotKnown as u8 {
                assert!(m.ramps.iter().all(|r| !r.stable_if_cleared_now));
            }
        }
    }
    eprintln!("verdicts: {} stable, {} not", verdicts[1], verdicts[0]);
    let summary = monitor.summary();
    assert_eq!(summary.converters.len(), 100);
    assert_eq!((summary.in_fault, summary.not_known), (0, 0));
    assert!(
        verdicts[0] > 0 && verdicts[1] > 0,
        "both verdicts occur: {verdicts:?}"
    );
}

/// A converter whose table is not ready is not known, and one that matches
/// no entry of a farm without defaults is rejected (counted).
#[test]
fn no_table_is_not_known_and_an_unknown_id_is_rejected() {
    let mut monitor = paper_eq19_farm("wt-*");
    let scenario = FarmScenario::from_toml_str(
        "duration_s = 0.5\noutput_rate_hz = 2000\n[system]\npreset = \"paper-eq19\"\n[[converter]]\nid = \"wt-1\"\n[[converter]]\nid = \"pv-1\"\n",
    )
    .unwrap();
    let mut asked = Vec::new();
    let mut margins = Vec::new();
    for (_, r) in FarmSimulation::new(&scenario).unwrap() {
        let mut out = monitor.push(&r.unwrap().sample.to_measurement());
        asked.append(&mut out.table_requests);
        margins.extend(out.margin);
    }
    assert_eq!(asked.len(), 1, "asked once, not per sample");
    assert!(margins.len() >= 4);
    for m in &margins {
        assert_eq!(m.converter_id, "wt-1");
        assert_eq!(m.data_status, DataStatus::NotKnown as u8);
        assert!(m
            .ramps
            .iter()
            .all(|r| !r.stable_if_cleared_now && r.boundary_distance.is_nan()));
        assert_eq!(m.ramps.len(), 2);
    }
    assert_eq!(monitor.stats().unknown_converters, 1001);
    let summary = monitor.summary();
    assert_eq!((summary.not_known, summary.converters.len()), (1, 1));
    assert!(summary.converters[0]
        .stable_if_cleared_now
        .iter()
        .all(|s| !s));
    // A failed table: its converters stay not known, it is not asked again.
    monitor.table_ready(&asked[0].key, Err("no ramp rate converged".into()));
    assert_eq!(
        monitor.table_failure(&asked[0].key),
        Some("no ramp rate converged")
    );
    assert!(monitor.prefetch().is_empty());
}

/// `table` as the node serves it while its second ramp rate is still
/// being computed.
fn partial_of(table: &TlroaTable) -> Arc<TlroaTable> {
    let mut partial = table.clone();
    let pending = partial.entries.remove(1);
    partial.failed.push(FailedRamp {
        ramp_a_per_s: pending.ramp_a_per_s,
        system: pending.system,
        reason: STILL_COMPUTING.into(),
    });
    Arc::new(partial)
}

/// A converter that drifts while its table is still partial: the whole
/// table of its old key, coming after the drift asked for a new one, is
/// not swapped in (it would reset the drift, reported a second time) and
/// does not make it forget the new key: it takes that table when it comes.
#[test]
fn a_drift_while_the_table_is_partial_still_takes_the_new_table() {
    let mut monitor = paper_eq19_farm("wt-b");
    let startup = monitor.prefetch();
    let key = startup[0].key.clone();
    let s = &startup[0].settings;
    let full = Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap());
    monitor.table_ready(&key, Ok(partial_of(&full)));
    // Runs at 0.8 pu where its profile says 1.0: a drift after 4 s of NORMAL.
    let scenario = FarmScenario::from_toml_str(
        "duration_s = 6.5\noutput_rate_hz = 2000\n[system]\npreset = \"paper-eq19\"\n\
         [[converter]]\nid = \"wt-b\"\n[converter.system]\npre_id_pu = 0.8\npost_id_pu = 0.8\n",
    )
    .unwrap();
    let (mut drift, mut reported): (Option<TableRequest>, usize) = (None, 0);
    for (_, r) in FarmSimulation::new(&scenario).unwrap() {
        let out = monitor.push(&r.unwrap().sample.to_measurement());
        reported += out
            .events
            .iter()
            .filter(|e| matches!(e, Event::TableRequested { .. }))
            .count();
        for req in out.table_requests {
            assert!(req.drift && drift.is_none(), "{req:?}");
            // The old key's whole table comes right after the drift.
            monitor.table_ready(&key, Ok(Arc::clone(&full)));
            drift = Some(req);
        }
    }
    let req = drift.expect("the drift asked for its own table");
    assert_ne!(req.key, key);
    assert_eq!(
        reported, 1,
        "the drift is reported once, not again after the update"
    );
    assert_eq!(monitor.table_key_of("wt-b"), Some(&key));
    let t = TlroaTable::compute(&req.settings.system(), &req.settings.scenario(), &|_| {});
    assert_eq!(
        monitor.table_ready(&req.key, Ok(Arc::new(t.unwrap()))),
        ["wt-b"],
        "taken at once (NORMAL)"
    );
    assert_eq!(monitor.table_key_of("wt-b"), Some(&req.key));
}

/// A table served in part (one ramp rate still being computed, as the
/// node serves a table whose last ramp rate is slow to trace or to fail):
/// that ramp rate is not known (never stable), the other is served; the
/// whole table, arriving mid-fault, is taken at the next NORMAL
/// measurement, and in the next fault both ramp rates are known.
#[test]
fn a_partial_table_serves_its_ready_ramp_rates_until_the_whole_one_comes() {
    let mut monitor = paper_eq19_farm("wt-a");
    let startup = monitor.prefetch();
    assert_eq!(startup.len(), 1);
    let key = startup[0].key.clone();
    let s = &startup[0].settings;
    let full = Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap());
    // (Before its first measurement: no converter to announce yet.)
    monitor.table_ready(&key, Ok(partial_of(&full)));
    let scenario = FarmScenario::from_toml_str(
        r#"
        duration_s = 5.0
        output_rate_hz = 2000
        [system]
        preset = "paper-eq19"
        [[fault]]
        inception_s = 0.1
        clearing_s = 0.25
        ramp_ka_per_s = 28.4
        [[fault]]
        inception_s = 4.0
        clearing_s = 4.15
        ramp_ka_per_s = 28.4
        [[converter]]
        id = "wt-a"
        "#,
    )
    .unwrap();
    // (stamp, in the first fault, both ramp rates' distances known)
    let mut seen: Vec<(f64, bool, [bool; 2])> = Vec::new();
    let mut delivered_at = None;
    for (_, r) in FarmSimulation::new(&scenario).unwrap() {
        let out = monitor.push(&r.unwrap().sample.to_measurement());
        assert!(out.table_requests.is_empty(), "nothing asked again");
        let Some(m) = out.margin else { continue };
        if m.phase != StabilityMargin::PHASE_FAULT {
            continue;
        }
        let t = m.stamp.as_secs_f64();
        let known = [0, 1].map(|k| m.ramps[k].boundary_distance.is_finite());
        assert!(
            known[1] || !m.ramps[1].stable_if_cleared_now,
            "not known is never stable"
        );
        seen.push((t, t < 2.0, known));
        if delivered_at.is_none() && t > 0.15 {
            // Mid-fault: staged, not swapped in.
            assert!(monitor.table_ready(&key, Ok(Arc::clone(&full))).is_empty());
            delivered_at = Some(t);
        }
    }
    let first: Vec<_> = seen.iter().filter(|s| s.1).collect();
    let second: Vec<_> = seen.iter().filter(|s| !s.1).collect();
    assert!(
        first.len() > 100 && second.len() > 100,
        "{} {}",
        first.len(),
        second.len()
    );
    assert!(
        first.iter().all(|s| s.2 == [true, false]),
        "the first fault on the partial table, before and after the whole one came"
    );
    assert!(
        second.iter().all(|s| s.2 == [true, true]),
        "the second fault on the whole table"
    );
    assert!(Arc::ptr_eq(monitor.table_of("wt-a").unwrap(), &full));
}

/// The commented example farm file reads as it says.
#[test]
fn the_example_farm_file_reads_as_documented() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch-scripts/farm.example.toml");
    let base = Settings::preset("paper-table1").unwrap();
    let farm = Farm::from_toml_file(&path, &base, &MonitorConfig::default()).unwrap();
    let s = |id: &str| farm.profile(id).unwrap().settings.clone().unwrap();
    assert_eq!(s("wt-a3").scr, 1.08);
    assert_eq!(
        (s("wt-b07").ki, s("wt-b07").kp),
        (1.2, 0.025),
        "the exact id first"
    );
    assert_eq!(s("wt-b01").kp, 0.02);
    assert_eq!(s("wt-c01").post_id_pu, 0.8);
    let other = s("wt-z9");
    assert_eq!(
        other.scr,
        tlroa::model::params::PAPER_EQ19_SCR,
        "the defaults' preset"
    );
    let c = &farm.profile("wt-c01").unwrap().model.cfg;
    assert_eq!((c.fault_enter_pu, c.fault_exit_pu), (0.75, 0.8));
    // Identical turbines share a key; the others have their own.
    let key = |id: &str| TableKey::of(&s(id));
    assert_eq!(key("wt-a1"), key("wt-a2"));
    assert_ne!(key("wt-a1"), key("wt-b01"));
    assert_ne!(key("wt-b01"), key("wt-b07"));
}

/// The documented farm scenario reads as it says and runs (a short stretch).
#[test]
fn the_farm_scenario_example_runs() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("launch-scripts/scenarios/farm-feeders.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(tlroa::bench::farm::is_farm(&text));
    let mut farm = FarmScenario::from_toml_str(&text).unwrap();
    assert_eq!(farm.converters.len(), 20);
    let vb = farm.converters[0].system.base.voltage_peak_v;
    let residual: Vec<f64> = [0, 8, 16]
        .iter()
        .map(|&k| farm.converters[k].faults[0].during.v_g_v / vb)
        .collect();
    assert!((residual[1] - 0.1).abs() < 1e-12 && (residual[2] - 0.05).abs() < 1e-12);
    assert_eq!(residual[0], 0.0);
    for sc in &mut farm.converters {
        (sc.duration_s, sc.output_rate_hz) = (0.8, 100.0);
    }
    let dir = std::env::temp_dir().join(format!("tlroa-farm-out-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("farm.jsonl");
    let outcomes = tlroa::bench::write_farm_samples_to_file(&farm, &out, false).unwrap();
    assert_eq!(outcomes.len(), 20);
    let lines = std::fs::read_to_string(&out).unwrap();
    assert_eq!(lines.lines().count(), 20 * 81);
    let _ = std::fs::remove_dir_all(dir);
}

/// A converter's new table that comes during a fault waits for its next
/// NORMAL measurement: every margin and window of the fault is from the old
/// table (as if the new one never came), and then the new one is in use.
#[test]
fn a_table_that_comes_during_a_fault_waits_for_normal() {
    let scenario = FarmScenario::from_toml_str(
        r#"
        duration_s = 9.0
        output_rate_hz = 2000
        [system]
        preset = "paper-eq19"
        pre_id_pu = 0.8
        [[fault]]
        inception_s = 6.6
        clearing_s = 6.8
        ramp_ka_per_s = 28.4
        [[converter]]
        id = "wt-1"
        "#,
    )
    .unwrap();
    // Configured at 1 pu: it drifts at ~4 s, long before the fault.
    let run = |serve_in_fault: bool| {
        let farm = Farm::uniform((*profile("paper-eq19", |_| {})).clone());
        let mut monitor = Monitor::farm(farm, MonitorConfig::default());
        let mut tables = Tables::default();
        let startup = monitor.prefetch();
        tables.serve(&mut monitor, startup);
        let first = monitor.prefetch();
        assert!(first.is_empty());
        let mut held = Vec::new();
        let mut outs = Vec::new();
        let mut swapped_at = None;
        for (_, r) in FarmSimulation::new(&scenario).unwrap() {
            let m = r.unwrap().sample.to_measurement();
            let t = m.stamp.as_secs_f64();
            let mut out = monitor.push(&m);
            held.append(&mut out.table_requests);
            if serve_in_fault && (6.7..6.7005).contains(&t) {
                assert_eq!(held.len(), 1, "the drift's table was asked for");
                let before = Arc::clone(monitor.table_of("wt-1").unwrap());
                tables.serve(&mut monitor, std::mem::take(&mut held));
                assert!(
                    Arc::ptr_eq(&before, monitor.table_of("wt-1").unwrap()),
                    "staged"
                );
            }
            if out.table_changed {
                swapped_at = Some(t);
            }
            outs.push(out);
        }
        (monitor, outs, swapped_at)
    };
    let (monitor, served, swapped_at) = run(true);
    let (_, never, _) = run(false);
    let swapped_at = swapped_at.expect("the new table went in");
    let settled = served
        .iter()
        .flat_map(|o| &o.events)
        .find_map(|e| match e {
            Event::Settled { t_s, .. } => Some(*t_s),
            _ => None,
        })
        .expect("settled");
    assert!(
        swapped_at >= settled,
        "in at {swapped_at} s, settled at {settled} s"
    );
    let text = |o: &Output| format!("{:?} {:?}", o.margin, o.windows);
    let until = served.iter().position(|o| o.table_changed).unwrap();
    assert!(served[..until]
        .iter()
        .map(text)
        .eq(never[..until].iter().map(text)));
    assert!(served[..until].iter().any(|o| !o.windows.is_empty()));
    let t = monitor.table_of("wt-1").unwrap();
    let ib = t.params.base.current_peak_a;
    assert!((t.scenario.pre_fault.i_d_a / ib - 0.8).abs() < 0.011);
}

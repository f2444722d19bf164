//! The monitor, in process: synthetic measurement streams from the bench's
//! reduced-order plant (exactly the engine's model) for the paper scenario.

use std::sync::Arc;
use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::bench::{Scenario as BenchScenario, Simulation};
use tlroa::model::Settings;
use tlroa::monitor::{Event, Monitor, MonitorConfig, Output};
use tlroa::table::TlroaTable;
use tlroa::wire::{ConverterMeasurement, Phase, Time};

fn table() -> Arc<TlroaTable> {
    let s = Settings::preset("paper-eq19").unwrap();
    Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap())
}

fn scenario(clearing_s: f64, ramp_ka: f64, extra: &str) -> BenchScenario {
    let toml = format!(
        r#"
converter_id = "wt-01"
duration_s = 4.5
output_rate_hz = 10000
[system]
preset = "paper-eq19"
[[fault]]
inception_s = 0.1
clearing_s = {clearing_s}
ramp_ka_per_s = {ramp_ka}
[plant]
kind = "reduced-order"
{extra}
"#
    );
    BenchScenario::from_toml_str(&toml).unwrap()
}

fn measurement(s: &tlroa::bench::Sample) -> ConverterMeasurement {
    s.to_measurement()
}

fn run(monitor: &mut Monitor, sc: &BenchScenario) -> Vec<Output> {
    Simulation::new(sc)
        .unwrap()
        .map(|r| monitor.push(&measurement(&r.unwrap().sample)))
        .collect()
}

#[test]
fn published_windows_agree_with_the_offline_answer() {
    let t = table();
    let offline = {
        let pred = FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, 1.0).unwrap();
        all_windows(&pred, &t)
    };
    let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
    let outs = run(&mut monitor, &scenario(0.9, 28.4, ""));
    // The first ClearingWindows of the fault, per ramp rate, vs `tlroa windows`.
    let first: Vec<_> = outs
        .iter()
        .flat_map(|o| o.windows.iter())
        .take(t.entries.len())
        .collect();
    assert_eq!(first.len(), 2);
    for (w, off) in first.iter().zip(&offline) {
        assert_eq!(w.ramp_rate, off.ramp_a_per_s);
        assert_eq!(
            w.window_start.len(),
            off.stable_intervals_s.len(),
            "{w:?} vs {off:?}"
        );
        for (k, iv) in off.stable_intervals_s.iter().enumerate() {
            // The monitor sees the fault a few samples late and predicts from
            // its own estimate; edges inside the horizon agree within 1 ms.
            if iv[0] > 0.0 {
                assert!(
                    (w.window_start[k] - iv[0]).abs() < 1e-3,
                    "start {k}: {} vs {}",
                    w.window_start[k],
                    iv[0]
                );
            }
            if iv[1] < 0.99 {
                assert!(
                    (w.window_end[k] - iv[1]).abs() < 1e-3,
                    "end {k}: {} vs {}",
                    w.window_end[k],
                    iv[1]
                );
            }
        }
    }
    // Every later refresh agrees too (the estimate follows the same trajectory).
    let last: Vec<_> = outs
        .iter()
        .flat_map(|o| o.windows.iter())
        .filter(|w| w.ramp_rate == 28.4e3)
        .collect();
    assert!(
        last.len() > 100,
        "windows at ≥ 100 Hz: {} refreshes over 0.8 s",
        last.len()
    );
    let mid = last[last.len() / 2];
    for (k, iv) in offline[0].stable_intervals_s.iter().enumerate() {
        if iv[1] < 0.99 && iv[1] > 0.5 {
            assert!((mid.window_end[k] - iv[1]).abs() < 1e-3);
        }
    }
    // During the fault a margin for every measurement.
    let fault_samples = outs
        .iter()
        .filter(|o| {
            o.margin
                .as_ref()
                .is_some_and(|m| m.phase == Phase::Fault as u8)
        })
        .count();
    assert!((7990..=8000).contains(&fault_samples), "{fault_samples}");
}

fn events(outs: &[Output]) -> Vec<&Event> {
    outs.iter().flat_map(|o| o.events.iter()).collect()
}

/// The first clearing's verdict: the ramp rates predicted stable [A/s] and
/// the fault's duration [s].
fn first_cleared(outs: &[Output]) -> (Vec<f64>, f64) {
    events(outs)
        .iter()
        .find_map(|e| match e {
            Event::FaultCleared {
                predicted_stable_ramps_a_per_s,
                fault_duration_s,
                ..
            } => Some((predicted_stable_ramps_a_per_s.clone(), *fault_duration_s)),
            _ => None,
        })
        .expect("a clearing event")
}

#[test]
fn phases_and_verdicts_follow_the_true_outcome() {
    let t = table();
    // Inside the first window of both ramps, between the two critical times,
    // in the gap after the first 28.4 kA/s window, and in the second window.
    for (clear_after, ramp, stable_ramps, settles) in [
        (0.10, 42.6, vec![28.4e3, 42.6e3], true),
        (0.25, 28.4, vec![28.4e3], true),
        // (0.25 s at 42.6 kA/s is not time-limited stable but settles
        // eventually: the brute force's "eventually" interval runs to 0.284 s.)
        (0.30, 42.6, vec![28.4e3], false),
        (0.42, 28.4, vec![], false),
        (0.55, 28.4, vec![28.4e3], true),
    ] {
        let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
        let outs = run(&mut monitor, &scenario(0.1 + clear_after, ramp, ""));
        let ev = events(&outs);
        let (predicted, duration) = first_cleared(&outs);
        assert!((duration - clear_after).abs() < 1e-3, "{duration}");
        assert_eq!(predicted, stable_ramps, "cleared after {clear_after} s");
        let settled = ev.iter().any(|e| matches!(e, Event::Settled { .. }));
        let lost = ev.iter().any(|e| matches!(e, Event::LostSync { .. }));
        assert_eq!(
            settled, settles,
            "cleared after {clear_after} s at {ramp} kA/s: {ev:?}"
        );
        assert_eq!(lost, !settles);
        if settles {
            assert_eq!(monitor.stats().rejected(), 0);
        }
    }
}

/// Each class of bad input is counted, never panics, and a converter fed
/// bad data during a fault is never reported stable.
#[test]
fn bad_input_is_counted_and_never_reported_stable() {
    let t = table();
    let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
    let samples: Vec<_> = Simulation::new(&scenario(0.3, 28.4, ""))
        .unwrap()
        .map(|r| measurement(&r.unwrap().sample))
        .collect();
    // Run into the fault (inception at 0.1 s; 0.15 s is inside the first window).
    let k_fault = 1500;
    for m in &samples[..k_fault] {
        monitor.push(m);
    }
    let good = monitor.push(&samples[k_fault]).margin.unwrap();
    assert_eq!(good.phase, Phase::Fault as u8);
    assert!(good.ramps[0].stable_if_cleared_now, "{good:?}");
    let mut k = k_fault + 1;
    let mut next = || {
        k += 1;
        samples[k].clone()
    };
    let never_stable = |o: &Output| {
        o.margin.as_ref().is_none_or(|m| {
            m.ramps.iter().all(|r| !r.stable_if_cleared_now) && m.recommended_ramp_rate.is_nan()
        })
    };

    // NaN / Inf
    let mut m = next();
    m.v_d = f64::NAN;
    assert!(never_stable(&monitor.push(&m)));
    let mut m = next();
    m.i_q = f64::INFINITY;
    assert!(never_stable(&monitor.push(&m)));
    assert_eq!(monitor.stats().not_finite, 2);
    // Right after bad data the converter is not trusted, even with good samples.
    let o = monitor.push(&next());
    assert!(never_stable(&o), "{o:?}");
    // A late sample (older than the newest, never seen), a copy of one
    // already used (the same sample over a second transport).
    let m = next();
    monitor.push(&m);
    let mut back = m.clone();
    back.stamp = Time::from_secs_f64(m.stamp.as_secs_f64() - 0.01 - 37e-9);
    assert!(never_stable(&monitor.push(&back)));
    assert!(never_stable(&monitor.push(&m)));
    assert_eq!(monitor.stats().time_backwards, 1);
    assert_eq!(monitor.stats().duplicates, 1);
    // Absurd magnitudes.
    let mut m = next();
    m.i_d = 1e9;
    assert!(never_stable(&monitor.push(&m)));
    let mut m = next();
    m.pll_frequency = -1e4;
    assert!(never_stable(&monitor.push(&m)));
    assert_eq!(monitor.stats().absurd, 2);
    // Missing: only the sample `next` skipped at the start. The rejected
    // ones came, and are not counted missing too (they were: 5).
    assert_eq!(monitor.stats().missing, 1);
    // Trust returns after enough good samples (inside the first window still).
    let mut last = Output::default();
    for _ in 0..30 {
        last = monitor.push(&next());
    }
    assert!(
        last.margin.as_ref().unwrap().ramps[0].stable_if_cleared_now,
        "{last:?}"
    );
    // A gap during a deep dip: the grid angle cannot be propagated across
    // it, so the converter stays untrusted until the voltage is back.
    for _ in 0..100 {
        next();
    }
    let o = monitor.push(&next());
    assert_eq!(monitor.stats().gaps, 1);
    assert!(never_stable(&o));
    for _ in 0..100 {
        assert!(never_stable(&monitor.push(&next())));
    }
    // Undecodable payloads are counted by the adapter.
    monitor.count_undecodable();
    assert_eq!(monitor.stats().undecodable, 1);
}

#[test]
fn unknown_converters_beyond_the_limit_are_rejected() {
    let t = table();
    let cfg = MonitorConfig {
        max_converters: 3,
        ..MonitorConfig::default()
    };
    let mut monitor = Monitor::new(t, cfg);
    let s = Simulation::new(&scenario(0.3, 28.4, ""))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .sample;
    for k in 0..5 {
        let mut m = measurement(&s);
        m.converter_id = format!("wt-{k}");
        let o = monitor.push(&m);
        assert_eq!(o.events.is_empty(), k < 3, "{k}: {o:?}");
    }
    assert_eq!(monitor.stats().too_many_converters, 2);
}

/// On the averaged converter model (current loops of finite bandwidth, so
/// the currents take ~1 ms to step and `L di/dt` is kilovolts meanwhile) the
/// estimate still follows the true δ through the whole dip, and the verdicts
/// at clearing are the offline ones.
#[test]
fn averaged_plant_estimate_follows_the_truth() {
    let t = table();
    for (clear_after, want) in [(0.30, vec![28.4e3]), (0.42, vec![])] {
        let sc = BenchScenario::from_toml_str(
            &format!(
                "converter_id = \"wt-01\"\nduration_s = 2.0\n[system]\npreset = \"paper-eq19\"\n[[fault]]\ninception_s = 0.1\nclearing_s = {}\nramp_ka_per_s = 28.4\n[plant]\nkind = \"averaged\"\n",
                0.1 + clear_after
            ),
        )
        .unwrap();
        let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
        let mut worst: f64 = 0.0;
        let mut predicted = None;
        for r in Simulation::new(&sc).unwrap() {
            let r = r.unwrap();
            let out = monitor.push(&measurement(&r.sample));
            if let Some(e) = out.estimate {
                if r.sample.time > 0.01 && r.sample.time < 0.1 + clear_after {
                    let err = tlroa::model::pll::wrap_angle(e.delta_rad - r.truth.delta_rad).abs();
                    worst = worst.max(err);
                }
            }
            for e in out.events {
                if let Event::FaultCleared {
                    predicted_stable_ramps_a_per_s,
                    ..
                } = e
                {
                    predicted = Some(predicted_stable_ramps_a_per_s);
                }
            }
        }
        assert!(worst < 1e-6, "δ estimate off by {worst} rad");
        assert_eq!(predicted, Some(want), "cleared after {clear_after} s");
    }
}

/// Window predictions handed out (as the node does, `defer_windows`) and
/// given back before the measurement that applies them give exactly the
/// outputs of the in-line monitor; one never given back is skipped, the
/// converter goes on (a new prediction starts) and its verdicts do not
/// change.
#[test]
fn deferred_windows_give_the_in_line_outputs() {
    let t = table();
    let sc = scenario(0.3, 28.4, "");
    let samples: Vec<ConverterMeasurement> = Simulation::new(&sc)
        .unwrap()
        .map(|r| measurement(&r.unwrap().sample))
        .collect();
    let mut inline = Monitor::new(t.clone(), MonitorConfig::default());
    let reference: Vec<Output> = samples.iter().map(|m| inline.push(m)).collect();

    let run_deferred = |drop_job: Option<u64>| {
        let mut m = Monitor::new(t.clone(), MonitorConfig::default());
        m.defer_windows();
        let mut jobs = Vec::new();
        let mut outs = Vec::new();
        let mut handed_out = 0;
        for meas in &samples {
            if let Some(seq) = m.waiting_for(meas) {
                let k = jobs
                    .iter()
                    .position(|j: &tlroa::monitor::WindowsJob| j.seq == seq)
                    .expect("the job is out");
                let job = jobs.remove(k);
                if drop_job != Some(seq) {
                    m.windows_ready(job.run());
                } else {
                    m.windows_ready(tlroa::monitor::WindowsResult::abandoned(
                        &job.converter_id,
                        seq,
                    ));
                }
            }
            let mut out = m.push(meas);
            if let Some(job) = out.windows_job.take() {
                handed_out += 1;
                jobs.push(*job);
            }
            outs.push(out);
        }
        (outs, handed_out)
    };
    let (outs, handed_out) = run_deferred(None);
    // A 200-ms fault, a prediction every 5 ms.
    assert!(handed_out >= 35, "{handed_out} predictions handed out");
    assert_eq!(outs.len(), reference.len());
    // Debug text: exact for floats, and NaN (no window) equals NaN.
    for (k, (a, b)) in outs.iter().zip(&reference).enumerate() {
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "output {k} differs");
    }

    let (outs, _) = run_deferred(Some(3));
    let windows = |o: &[Output]| o.iter().map(|o| o.windows.len()).sum::<usize>();
    assert!(windows(&outs) < windows(&reference) && windows(&outs) > 0);
    let verdicts = |o: &[Output]| -> Vec<Option<Vec<bool>>> {
        o.iter()
            .map(|o| {
                o.margin
                    .as_ref()
                    .map(|m| m.ramps.iter().map(|r| r.stable_if_cleared_now).collect())
            })
            .collect()
    };
    assert_eq!(verdicts(&outs), verdicts(&reference));
    assert_eq!(
        format!("{:?}", events(&outs)),
        format!("{:?}", events(&reference))
    );
}

/// A converter whose samples stop is stale after 200 of its intervals (20
/// ms at 10 kHz, on the node's clock): a margin that says so (never
/// stable, the phase as last known), repeated at the normal margin rate,
/// events when it goes stale and when data resumes, and forgotten after a
/// long silence. Without arrival times (in-line use) nothing is ever stale.
#[test]
fn silence_is_stale_never_stable() {
    use tlroa::monitor::Received;
    use tlroa::wire::DataStatus;
    let t = table();
    let cfg = MonitorConfig::default();
    let mut monitor = Monitor::new(t.clone(), cfg.clone());
    let samples: Vec<_> = Simulation::new(&scenario(0.3, 28.4, ""))
        .unwrap()
        .map(|r| measurement(&r.unwrap().sample))
        .collect();
    // Arrival on the node's clock: the stamps plus 1000 s.
    let at = |m: &ConverterMeasurement| Received {
        at_s: 1000.0 + m.stamp.as_secs_f64(),
        source: 0,
    };
    // Into the fault (inception at 0.1 s), then silence.
    let k_stop = 1500;
    for m in &samples[..k_stop] {
        monitor.receive(m, at(m));
    }
    let last = at(&samples[k_stop - 1]).at_s;
    assert!(monitor.liveness(last + 0.015).is_empty(), "not yet");
    let outs = monitor.liveness(last + 0.025);
    assert_eq!(outs.len(), 1, "{outs:?}");
    let stale = outs[0].margin.as_ref().expect("a stale margin");
    assert_eq!(stale.data_status(), Some(DataStatus::Stale));
    assert_eq!(stale.phase(), Some(Phase::Fault));
    assert!(stale.stamp > samples[k_stop - 1].stamp);
    assert!(stale.ramps.iter().all(|r| !r.stable_if_cleared_now));
    assert!(stale.recommended_ramp_rate.is_nan());
    assert!(matches!(outs[0].events[..], [Event::Stale { .. }]));
    // Repeated at the normal margin rate (10 Hz) while the silence lasts.
    let repeats = (1..=10)
        .map(|k| monitor.liveness(last + 0.025 + 0.1001 * k as f64))
        .filter(|o| o.iter().any(|o| o.margin.is_some()))
        .count();
    assert_eq!(repeats, 10);
    // Data again (4 s later on both clocks): a resumption event, and the
    // margins are not trusted until enough good samples have come.
    let mut resumed = samples[k_stop].clone();
    resumed.stamp = Time::from_secs_f64(resumed.stamp.as_secs_f64() + 4.0);
    let o = monitor.receive(&resumed, at(&resumed));
    let m = o.margin.expect("margin");
    assert_eq!(m.data_status(), Some(DataStatus::Untrusted));
    assert!(m.ramps.iter().all(|r| !r.stable_if_cleared_now));
    let outs = monitor.liveness(at(&resumed).at_s + 1e-3);
    assert!(
        matches!(outs[..], [Output { ref events, .. }] if matches!(events[..], [Event::Resumed { .. }])),
        "{outs:?}"
    );
    assert_eq!(monitor.stats().stale, 1);
    // Nothing at all for evict_after_s: forgotten.
    let outs = monitor.liveness(at(&resumed).at_s + cfg.evict_after_s + 1.0);
    assert!(
        matches!(outs[..], [Output { ref events, .. }] if matches!(events[..], [Event::Evicted { .. }])),
        "{outs:?}"
    );
    assert_eq!(monitor.converter_ids().count(), 0);
    assert_eq!(monitor.stats().evicted, 1);

    // In line (no arrival times), never stale.
    let mut inline = Monitor::new(t, cfg);
    for m in &samples[..k_stop] {
        inline.push(m);
    }
    assert!(inline.liveness(1e12).is_empty());
}

/// The events and margins of the paper's fault (paper-eq19, 28.4 kA/s,
/// inception at 0.1 s) cleared `clearing_after_s` later on `plant` (a
/// `[plant]` table plus anything else of the scenario).
fn slip_run(clearing_after_s: f64, rate_hz: u32, plant: &str) -> (Vec<Event>, Vec<Output>) {
    let toml = format!(
        "converter_id = \"wt-slip\"\nduration_s = 4.0\noutput_rate_hz = {rate_hz}\n[system]\npreset = \"paper-eq19\"\n\
         [[fault]]\ninception_s = 0.1\nclearing_s = {}\nramp_ka_per_s = 28.4\n{plant}\n",
        0.1 + clearing_after_s
    );
    let sc = BenchScenario::from_toml_str(&toml).unwrap();
    let mut sim = Simulation::new(&sc).unwrap();
    let mut monitor = Monitor::new(table(), MonitorConfig::default());
    let outs: Vec<Output> = sim
        .by_ref()
        .map(|r| monitor.push(&measurement(&r.unwrap().sample)))
        .collect();
    // What the bench says happened: the checks below follow it.
    eprintln!("bench truth: {:?}", sim.outcome().faults[0].verdict);
    let events = outs.iter().flat_map(|o| o.events.clone()).collect();
    (events, outs)
}

/// One pole slip after clearing, then re-synchronisation one 2π image
/// over (the bench's truth: `pole_slips: 1`, δ settles at −5.16 rad): the
/// monitor says LOST_SYNC with an event at the slip, then
/// RE-SYNCHRONISED after 1 pole slip, never "settled"; nothing is stable
/// while synchronism is lost.
fn check_slip_and_resync(events: &[Event], outs: &[Output]) {
    let lost = events
        .iter()
        .position(|e| matches!(e, Event::LostSync { .. }))
        .unwrap_or_else(|| panic!("no LOST_SYNC: {events:?}"));
    let resync = events
        .iter()
        .position(|e| matches!(e, Event::Resynchronised { pole_slips: 1, .. }))
        .unwrap_or_else(|| panic!("no re-synchronisation after 1 slip: {events:?}"));
    assert!(lost < resync, "{events:?}");
    assert!(
        !events.iter().any(|e| matches!(e, Event::Settled { .. })),
        "{events:?}"
    );
    let mut phases: Vec<u8> = outs
        .iter()
        .filter_map(|o| o.margin.as_ref().map(|m| m.phase))
        .collect();
    phases.dedup();
    assert_eq!(
        phases,
        [
            Phase::Normal,
            Phase::Fault,
            Phase::Recovery,
            Phase::LostSync,
            Phase::Normal
        ]
        .map(|p| p as u8),
    );
    for m in outs.iter().filter_map(|o| o.margin.as_ref()) {
        if m.phase() == Some(Phase::LostSync) {
            assert!(m.ramps.iter().all(|r| !r.stable_if_cleared_now), "{m:?}");
        }
    }
}

/// The engine's own model, cleared in the gap between the first two
/// 28.4 kA/s windows (0.46 s): one slip, then re-synchronised.
#[test]
fn a_pole_slip_on_the_reduced_order_plant() {
    let (events, outs) = slip_run(0.46, 2000, "[plant]\nkind = \"reduced-order\"");
    check_slip_and_resync(&events, &outs);
}

/// The issue's case: the averaged plant (300 Hz current loops, no limiter,
/// no noise) cleared 0.476 s after inception (its windows are ~10 ms later
/// than the reduced-order ones): one slip, δ settles at −5.16 rad.
#[test]
fn a_pole_slip_on_the_averaged_plant() {
    let (events, outs) = slip_run(0.476, 10_000, "[plant]\nkind = \"averaged\"");
    check_slip_and_resync(&events, &outs);
}

/// A lab's averaged plant: PLL frequency limiter, sensor noise and
/// sampling jitter, at 10 kHz: the same slip, seen through the noise.
#[test]
fn a_pole_slip_on_the_limited_noisy_averaged_plant() {
    let (events, outs) = slip_run(
        0.476,
        10_000,
        "[plant]\nkind = \"averaged\"\npll_frequency_limit_hz = 10\n\
         [noise]\nseed = 42\nvoltage_std_pu = 0.002\ncurrent_std_pu = 0.002\njitter_std_us = 2",
    );
    check_slip_and_resync(&events, &outs);
}

/// Slipping for good (cleared at 0.42 s: the PLL runs away, 109 slips on
/// the reduced-order plant, 28 with the limiter): LOST_SYNC at the first
/// slip, and never settled or re-synchronised.
#[test]
fn slipping_for_good_is_lost_sync_and_stays_so() {
    for plant in [
        "[plant]\nkind = \"reduced-order\"",
        "[plant]\nkind = \"averaged\"\npll_frequency_limit_hz = 10",
    ] {
        let (events, _) = slip_run(0.42, 2000, plant);
        let lost = events.iter().find_map(|e| match e {
            Event::LostSync { t_s, .. } => Some(*t_s),
            _ => None,
        });
        // The bench's first slip is at 0.57–0.60 s; the monitor's within 50 ms.
        let t = lost.unwrap_or_else(|| panic!("{plant}: no LOST_SYNC: {events:?}"));
        assert!((0.55..0.65).contains(&t), "{plant}: LOST_SYNC at {t} s");
        assert!(
            !events
                .iter()
                .any(|e| matches!(e, Event::Settled { .. } | Event::Resynchronised { .. })),
            "{plant}: {events:?}"
        );
    }
}

/// A converter whose clock steps back (a reboot, an NTP step) in normal
/// operation and again during the fault: after 50 consistent samples on the
/// new timeline it is re-synchronised (an event; trust re-earned), never
/// locked out until its clock passes the old maximum; the times kept move
/// with the clock (the fault's duration is the undisturbed one). Across a
/// step in a deep dip the grid angle cannot be carried over: the converter
/// stays untrusted until the voltage is back, so nothing more than the
/// undisturbed run is ever claimed stable.
#[test]
fn a_clock_stepped_back_is_resynchronised() {
    let t = table();
    let samples: Vec<ConverterMeasurement> = Simulation::new(&scenario(0.3, 28.4, ""))
        .unwrap()
        .map(|r| measurement(&r.unwrap().sample))
        .collect();
    let mut reference = Monitor::new(t.clone(), MonitorConfig::default());
    let ref_outs: Vec<Output> = samples.iter().map(|m| reference.push(m)).collect();
    let (want, want_s) = first_cleared(&ref_outs);
    // Back by 100 s from sample 500 (NORMAL) on; by 30 s more from sample
    // 2000 (inside the fault, 0.1–0.4 s) in the second run.
    for in_fault in [false, true] {
        let shift = |k: usize| -> f64 {
            (if k >= 500 { -100.0 } else { 0.0 })
                + (if in_fault && k >= 2000 { -30.0 } else { 0.0 })
        };
        let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
        let outs: Vec<Output> = samples
            .iter()
            .enumerate()
            .map(|(k, m)| {
                let mut m = m.clone();
                m.stamp = Time::from_secs_f64(m.stamp.as_secs_f64() + 1000.0 + shift(k));
                monitor.push(&m)
            })
            .collect();
        let steps: Vec<f64> = outs
            .iter()
            .flat_map(|o| &o.events)
            .filter_map(|e| match e {
                Event::ClockStepped { step_s, .. } => Some(*step_s),
                _ => None,
            })
            .collect();
        let want_steps: &[f64] = if in_fault {
            &[-100.0, -30.0]
        } else {
            &[-100.0]
        };
        assert_eq!(steps.len(), want_steps.len(), "{steps:?}");
        for (s, w) in steps.iter().zip(want_steps) {
            assert!((s - w).abs() < 1e-4, "step {s} vs {w}");
        }
        // 49 samples late before each re-synchronisation, no more.
        assert_eq!(monitor.stats().time_backwards, 49 * want_steps.len() as u64);
        let (got, got_s) = first_cleared(&outs);
        assert!((got_s - want_s).abs() < 1e-3, "{got_s} vs {want_s}");
        if in_fault {
            assert!(got.iter().all(|r| want.contains(r)), "{got:?} vs {want:?}");
        } else {
            assert_eq!(got, want);
        }
        // Trusted again by the end, and settled.
        assert!(outs
            .iter()
            .flat_map(|o| &o.events)
            .any(|e| matches!(e, Event::Settled { .. })));
        let last = outs.iter().rev().find_map(|o| o.margin.as_ref()).unwrap();
        assert_eq!(last.data_status(), Some(tlroa::wire::DataStatus::Ok));
    }
}

/// paper-eq19 with a 3 Hz PLL frequency limiter, engine and plant (the
/// reduced-order plant takes the `[system]`'s limiter).
fn limited_table() -> Arc<TlroaTable> {
    let s = Settings {
        pll_freq_limit_hz: Some(3.0),
        ..Settings::preset("paper-eq19").unwrap()
    };
    Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap())
}

fn limited_scenario(clearing_after_s: f64) -> BenchScenario {
    let toml = format!(
        "converter_id = \"wt-01\"\nduration_s = 4.5\noutput_rate_hz = 10000\n\
         [system]\npreset = \"paper-eq19\"\npll_freq_limit_hz = 3.0\n\
         [[fault]]\ninception_s = 0.1\nclearing_s = {}\nramp_ka_per_s = 28.4\n",
        0.1 + clearing_after_s
    );
    BenchScenario::from_toml_str(&toml).unwrap()
}

/// The PLL sits at its 3 Hz limit from ~0.55 s after inception: the monitor
/// carries ξ through it and its verdict at clearing is the limited engine's
/// offline one; a 3 ms hole in the stream at the limit (shorter than a gap)
/// leaves ξ not known, and nothing is stable until clearing.
#[test]
fn at_the_pll_frequency_limit_verdicts_follow_the_limited_engine_or_are_not_known() {
    let t = limited_table();
    let pred = FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, 1.0).unwrap();
    let offline = all_windows(&pred, &t);
    let lim = 2.0 * std::f64::consts::PI * 3.0;
    let cleared = |outs: &[Output]| first_cleared(outs).0;
    let mut seen_both = false;
    for clear_after in [0.60, 0.70, 0.84] {
        let expected: Vec<f64> = offline
            .iter()
            .filter(|w| w.stable_at(clear_after))
            .map(|w| w.ramp_a_per_s)
            .collect();
        seen_both |= expected.len() == 2;
        let samples: Vec<_> = Simulation::new(&limited_scenario(clear_after))
            .unwrap()
            .map(|r| measurement(&r.unwrap().sample))
            .collect();
        // At the limit when cleared.
        let k_clear = ((0.1 + clear_after) * 1e4) as usize - 5;
        let w = samples[k_clear].pll_frequency - 2.0 * std::f64::consts::PI * 50.0;
        assert!((w.abs() - lim).abs() < 1e-9, "ω = {w} at clearing");
        let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
        let outs: Vec<Output> = samples.iter().map(|m| monitor.push(m)).collect();
        assert_eq!(cleared(&outs), expected, "cleared after {clear_after} s");
        // Its margins at the limit are the offline ones, from the carried ξ.
        let (mut worst, mut n) = (0.0f64, 0);
        for m in outs.iter().filter_map(|o| o.margin.as_ref()) {
            // (The debounce samples after clearing are FAULT too, past the fault-on trajectory.)
            let at_limit = (m.omega.abs() - lim).abs() < 1e-9;
            if m.phase != Phase::Fault as u8 || !at_limit || m.fault_elapsed >= clear_after {
                continue;
            }
            for (r, e) in m.ramps.iter().zip(&t.entries) {
                let d = e
                    .tlroa
                    .signed_distance(&pred.post_clearing_point(e, m.fault_elapsed));
                worst = worst.max((r.boundary_distance - d).abs());
            }
            n += 1;
        }
        assert!(n > 400, "{n} margins at the limit");
        eprintln!("cleared after {clear_after} s: {n} margins at the limit, within {worst:.2e} of the offline ones");
        assert!(worst < 1e-6, "{worst}"); // measured 3e-9
                                          // The same stream with 3 ms missing at the limit, 20 ms before clearing.
        let hole = k_clear - 200..k_clear - 170;
        let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
        let outs: Vec<Output> = samples
            .iter()
            .enumerate()
            .filter(|(k, _)| !hole.contains(k))
            .map(|(_, m)| monitor.push(m))
            .collect();
        assert_eq!(monitor.stats().gaps, 0, "3 ms is not a gap");
        let after_hole = hole.start..k_clear - 30;
        for o in &outs[after_hole] {
            let m = o.margin.as_ref().unwrap();
            assert_eq!(m.phase, Phase::Fault as u8);
            assert!(m.ramps.iter().all(|r| !r.stable_if_cleared_now), "{m:?}");
        }
        assert_eq!(
            cleared(&outs),
            Vec::<f64>::new(),
            "not known after the hole"
        );
    }
    assert!(
        seen_both,
        "a clearing time stable for both ramp rates was tested"
    );
}

/// A shallow fault (0.84 pu left, inside the 0–0.9 pu the engine covers)
/// is a fault for the monitor too: FAULT over the fault, its clearing
/// verdict the offline one, back to NORMAL. At the default 0.8 pu threshold
/// it read NORMAL throughout, its TLRoAs computed and never used.
#[test]
fn a_shallow_fault_is_a_fault_too() {
    let mut s = Settings::preset("paper-eq19").unwrap();
    s.fault_vg_pu = 0.84;
    let t = Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap());
    let sc = BenchScenario::from_toml_str(
        r#"
converter_id = "wt-01"
duration_s = 3.0
output_rate_hz = 10000
[system]
preset = "paper-eq19"
fault_vg_pu = 0.84
[[fault]]
inception_s = 0.1
clearing_s = 0.35
ramp_ka_per_s = 28.4
[plant]
kind = "reduced-order"
"#,
    )
    .unwrap();
    let mut monitor = Monitor::new(t.clone(), MonitorConfig::default());
    let outs = run(&mut monitor, &sc);
    // The phase of the first margin at or after sample k (10 kHz).
    let phase_from = |k: usize| {
        outs[k..]
            .iter()
            .find_map(|o| o.margin.as_ref())
            .map(|m| m.phase)
    };
    assert_eq!(phase_from(500), Some(Phase::Normal as u8));
    assert_eq!(phase_from(2000), Some(Phase::Fault as u8));
    assert_eq!(phase_from(3400), Some(Phase::Fault as u8));
    let (predicted, _) = first_cleared(&outs);
    let pred = FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, 1.0).unwrap();
    let offline: Vec<f64> = all_windows(&pred, &t)
        .iter()
        .filter(|w| {
            w.stable_intervals_s
                .iter()
                .any(|iv| (iv[0]..=iv[1]).contains(&0.25))
        })
        .map(|w| w.ramp_a_per_s)
        .collect();
    assert!(!offline.is_empty());
    assert_eq!(predicted, offline);
    let ev = events(&outs);
    assert!(
        ev.iter().any(|e| matches!(e, Event::Settled { .. })),
        "{ev:?}"
    );
    assert_eq!(phase_from(outs.len() - 3000), Some(Phase::Normal as u8));
}

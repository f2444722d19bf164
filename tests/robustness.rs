//! Random and adversarial input (proptest): the decoders and
//! `Monitor::receive` never panic, whatever they are given, and the monitor
//! never calls anything stable from data it could not trust.
//!
//! The monitor is driven with the bench's paper fault (a real stream, so
//! that trusted stable margins do occur) mutated sample by sample: fields
//! NaN, infinite or absurd, stamps stepped back, forward, repeated or at the
//! ends of their range, foreign and odd converter ids, two sources, arrival
//! times missing or out of order, the liveness timer in between.

use std::sync::{Arc, OnceLock};

use proptest::prelude::*;
use tlroa::bench::{Scenario, Simulation};
use tlroa::model::Settings;
use tlroa::monitor::{Monitor, MonitorConfig, Output, Received};
use tlroa::table::TlroaTable;
use tlroa::wire::{
    self, ClearingWindows, ConverterMeasurement, DataStatus, StabilityMargin, Time, TlroaBoundary,
};

fn table() -> Arc<TlroaTable> {
    static T: OnceLock<Arc<TlroaTable>> = OnceLock::new();
    T.get_or_init(|| {
        let s = Settings::preset("paper-eq19").unwrap();
        Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap())
    })
    .clone()
}

/// The paper's fault at 2 kHz: inception 0.05 s, cleared 0.15 s later.
fn stream() -> &'static [ConverterMeasurement] {
    static S: OnceLock<Vec<ConverterMeasurement>> = OnceLock::new();
    S.get_or_init(|| {
        let sc = Scenario::from_toml_str(
            "converter_id = \"wt-p\"\nduration_s = 0.6\noutput_rate_hz = 2000\n\
             [system]\npreset = \"paper-eq19\"\n\
             [[fault]]\ninception_s = 0.05\nclearing_s = 0.2\nramp_ka_per_s = 28.4\n",
        )
        .unwrap();
        Simulation::new(&sc)
            .unwrap()
            .map(|r| r.unwrap().sample.to_measurement())
            .collect()
    })
}

/// What happens to one sample of the stream.
#[derive(Debug, Clone)]
enum Mutation {
    Pass,
    /// Field `k` of (v_d, v_q, i_d, i_q, angle, frequency) set to `v`.
    Field(usize, f64),
    /// Stamp moved by this many seconds.
    Shift(f64),
    /// Stamp at an end of its range.
    Stamp(Time),
    /// Sent again right after (a second transport, or a stuck feed).
    Twice,
    /// Under another converter id.
    Id(String),
}

fn odd_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(1e12),
        -1e7..1e7f64,
    ]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        20 => Just(Mutation::Pass),
        2 => (0..6usize, odd_f64()).prop_map(|(k, v)| Mutation::Field(k, v)),
        2 => prop_oneof![-10.0..-1e-4f64, 1e-4..10.0f64, Just(-1e9), Just(1e9)].prop_map(Mutation::Shift),
        1 => prop_oneof![
            Just(Time { sec: i32::MAX, nanosec: 999_999_999 }),
            Just(Time { sec: i32::MIN, nanosec: 0 }),
            Just(Time::default()),
            Just(Time { sec: 1, nanosec: u32::MAX }),
        ]
        .prop_map(Mutation::Stamp),
        2 => Just(Mutation::Twice),
        1 => prop_oneof![
            Just(String::new()),
            Just("wt-other".to_string()),
            Just("wt/p*?#$".to_string()),
            "\\PC{0,40}",
        ]
        .prop_map(Mutation::Id),
    ]
}

/// Every margin: nothing stable unless the data is OK and the state is
/// inside the TLRoA; the recommendation only among stable ramps.
fn check_margin(m: &StabilityMargin) -> Result<(), TestCaseError> {
    let any_stable = m.ramps.iter().any(|r| r.stable_if_cleared_now);
    if m.data_status() != Some(DataStatus::Ok) {
        prop_assert!(!any_stable, "stable from untrusted data: {m:?}");
    }
    for r in &m.ramps {
        if r.stable_if_cleared_now {
            prop_assert!(
                r.boundary_distance.is_finite() && r.boundary_distance > 0.0,
                "{m:?}"
            );
        }
    }
    prop_assert_eq!(m.recommended_ramp_rate.is_finite(), any_stable, "{:?}", m);
    Ok(())
}

fn check_output(o: &Output) -> Result<(), TestCaseError> {
    if let Some(m) = &o.margin {
        check_margin(m)?;
    }
    for w in &o.windows {
        prop_assert_eq!(w.window_start.len(), w.window_end.len());
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    /// The monitor on a mutated stream: no panic, never stable from
    /// untrusted data, and garbage costs trust: the margins of the samples
    /// that follow a non-finite or absurd one are not stable.
    #[test]
    fn the_monitor_takes_anything(
        mutations in prop::collection::vec(mutation(), 1200),
        sources in prop::collection::vec(0..6usize, 1200),
        tick_every in 1..200usize,
        deferred in any::<bool>(),
    ) {
        let cfg = MonitorConfig { max_converters: 4, ..MonitorConfig::default() };
        let mut monitor = Monitor::new(table(), cfg.clone());
        if deferred {
            monitor.defer_windows();
        }
        let mut untrusted_left: std::collections::HashMap<String, u32> = Default::default();
        let mut jobs = Vec::new();
        for (k, (m0, mu)) in stream().iter().zip(&mutations).enumerate() {
            let mut m = m0.clone();
            let mut copies = 1;
            let mut garbage = false;
            match mu {
                Mutation::Pass => {}
                Mutation::Field(f, v) => {
                    let fields = [&mut m.v_d, &mut m.v_q, &mut m.i_d, &mut m.i_q, &mut m.pll_angle, &mut m.pll_frequency];
                    *fields.into_iter().nth(*f).unwrap() = *v;
                    garbage = true;
                }
                Mutation::Shift(dt) => m.stamp = Time::from_secs_f64(m.stamp.as_secs_f64() + dt),
                Mutation::Stamp(t) => m.stamp = *t,
                Mutation::Twice => copies = 2,
                Mutation::Id(id) => m.converter_id = id.clone(),
            }
            // Arrival on the node's clock, sometimes not known.
            let at_s = if k % 7 == 3 { f64::NAN } else { 1000.0 + k as f64 * 5e-4 };
            let rejected_before = monitor.stats().rejected();
            let late_before = monitor.stats().time_backwards;
            for c in 0..copies {
                let accepted_before = monitor.stats().accepted;
                let out = monitor.receive(&m, Received { at_s, source: sources[k] + c });
                check_output(&out)?;
                // Counted in samples used: the margin of the n-th sample
                // used after garbage is trusted only from n = trust_after.
                if monitor.stats().accepted > accepted_before {
                    if let Some(left) = untrusted_left.get_mut(&m.converter_id).filter(|l| **l > 0) {
                        if let Some(margin) = &out.margin {
                            prop_assert!(margin.ramps.iter().all(|r| !r.stable_if_cleared_now),
                                "stable {} samples after garbage: {margin:?}", cfg.trust_after_samples - *left);
                        }
                        *left -= 1;
                    }
                }
                if let Some(job) = out.windows_job {
                    jobs.push(*job);
                }
            }
            // Garbage the monitor saw (not finite, absurd, an angle that
            // jumped): the next trust_after_samples - 1 margins of it are
            // untrusted.
            let rejected = monitor.stats().rejected() > rejected_before
                && monitor.stats().time_backwards == late_before;
            if garbage && rejected {
                untrusted_left.insert(m.converter_id.clone(), cfg.trust_after_samples - 1);
            }
            // Deferred predictions come back late, out of order, or never.
            if k % 13 == 0 {
                if let Some(job) = jobs.pop() {
                    monitor.windows_ready(job.run());
                }
            }
            if k % tick_every == 0 {
                for out in monitor.liveness(1000.0 + k as f64 * 5e-4 + (k % 3) as f64 * 0.05) {
                    check_output(&out)?;
                }
            }
        }
        let s = monitor.stats();
        prop_assert!(s.accepted <= 2 * stream().len() as u64);
    }

    /// Any bytes: each decoder gives a value or an error, never a panic.
    #[test]
    fn decoders_take_any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..600), cdr in any::<bool>()) {
        let mut b = bytes;
        if cdr && b.len() >= 4 {
            b[..4].copy_from_slice(&wire::CDR_LE_HEADER);
        }
        let _ = wire::decode::<ConverterMeasurement>(&b);
        let _ = wire::decode::<StabilityMargin>(&b);
        let _ = wire::decode::<ClearingWindows>(&b);
        let _ = wire::decode::<TlroaBoundary>(&b);
    }

    /// A measurement with any field values (NaN included) and any id goes
    /// through the wire unchanged; every cut or flipped byte of it is an
    /// error or a value, never a panic.
    #[test]
    fn measurements_round_trip_and_survive_damage(
        sec in any::<i32>(), nanosec in 0..1_000_000_000u32, id in "\\PC{0,64}",
        v in prop::array::uniform6(odd_f64()), cut in any::<prop::sample::Index>(), flip in any::<(prop::sample::Index, u8)>(),
    ) {
        let m = ConverterMeasurement {
            stamp: Time { sec, nanosec }, converter_id: id,
            v_d: v[0], v_q: v[1], i_d: v[2], i_q: v[3], pll_angle: v[4], pll_frequency: v[5],
        };
        let b = wire::encode(&m).unwrap();
        let back: ConverterMeasurement = wire::decode(&b).unwrap();
        prop_assert_eq!(format!("{back:?}"), format!("{m:?}"));
        let _ = wire::decode::<ConverterMeasurement>(&b[..cut.index(b.len())]);
        let mut d = b.clone();
        let i = flip.0.index(d.len());
        d[i] ^= flip.1;
        let _ = wire::decode::<ConverterMeasurement>(&d);
    }
}

/// Runs `tlroa ARGS` (at most 60 s; SIGTERM after `term_after`); its exit
/// code and stderr.
#[cfg(feature = "zenoh")]
fn tlroa(
    args: &[&str],
    cache: &std::path::Path,
    term_after: Option<std::time::Duration>,
) -> (Option<i32>, String) {
    use std::time::{Duration, Instant};
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_tlroa"))
        .args(args)
        .env("XDG_CACHE_HOME", cache)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("tlroa");
    let end = Instant::now() + Duration::from_secs(60);
    let term_at = term_after.map(|d| Instant::now() + d);
    while child.try_wait().unwrap().is_none() {
        if term_at.is_some_and(|t| Instant::now() > t) {
            let _ = std::process::Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status();
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!("tlroa {args:?} still running after 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Every number flag of `monitor`, `bench` and `replay` given NaN,
/// infinity, 1e300, a negative or zero: a clean run or one error line and
/// exit code 2, never a panic. The monitor runs for 0 s on a loopback port
/// of its own, Zenoh only.
#[cfg(feature = "zenoh")]
#[test]
fn no_flag_panics() {
    let cache = std::env::temp_dir().join(format!("tlroa-flags-{}", std::process::id()));
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
        .to_string();
    let listen = format!("tcp/127.0.0.1:{port}");
    let values = ["nan", "inf", "-inf", "1e300", "-1", "0"];
    let check = |args: Vec<&str>| {
        // Runs until a signal: ended after 3 s.
        let forever = args
            .iter()
            .any(|a| *a == "--duration-s=inf" || *a == "--duration-s=1e300");
        let term = forever.then_some(std::time::Duration::from_secs(3));
        let (code, stderr) = tlroa(&args, &cache, term);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(
            matches!(code, Some(0 | 2)),
            "{args:?}: exit {code:?}: {stderr}"
        );
        if code == Some(2) {
            let errors: Vec<&str> = stderr
                .lines()
                .filter(|l| l.starts_with("tlroa: "))
                .collect();
            assert_eq!(errors.len(), 1, "{args:?}: {stderr}");
        }
    };
    for flag in [
        "--fault-enter-pu",
        "--fault-exit-pu",
        "--normal-margin-hz",
        "--windows-period-s",
        "--windows-delay-s",
        "--stale-after-intervals",
        "--stale-min-s",
        "--evict-after-s",
        "--duration-s",
        "--max-converters",
    ] {
        for v in values {
            let fv = format!("{flag}={v}");
            let mut args = vec!["monitor", "--no-dds", "--zenoh-listen", &listen, &fv];
            if flag != "--duration-s" {
                args.extend(["--duration-s", "0"]);
            }
            check(args);
        }
    }
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/launch-scripts/scenarios/paper-fault-rom.toml"
    );
    let out = cache.join("bench.csv");
    let out = out.to_str().unwrap();
    for flag in ["--rate-hz"] {
        for v in values {
            let fv = format!("{flag}={v}");
            check(vec!["bench", "--scenario", scenario, "--out", out, &fv]);
        }
    }
    for flag in ["--start-delay-s", "--wait-subscribers-s"] {
        for v in values.iter().filter(|v| **v != "0") {
            let fv = format!("{flag}={v}");
            // Fails on the flag before it opens a transport, or (0 s and
            // nobody to wait for) publishes into loopback.
            check(vec![
                "bench",
                "--scenario",
                scenario,
                "--no-dds",
                "--zenoh-connect",
                &listen,
                &fv,
            ]);
        }
    }
    let rrd = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/shallow-dip.rrd");
    for v in values {
        let fv = format!("--rel-tol={v}");
        check(vec!["replay", rrd, &fv]);
    }
    let _ = std::fs::remove_dir_all(&cache);
}

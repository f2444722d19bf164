//! The live path as a user runs it: the `tlroa` binary's `monitor` and
//! `bench` as separate processes, with the flags a newcomer types, inside a
//! private network namespace (DDS discovery is multicast; Zenoh on the
//! default loopback endpoint, free in a namespace of our own).
//!
//! Busy 2-core machines: every wait has a generous time-out (tens of
//! seconds) and nothing asserts on wall-clock timing except where the
//! figure is the point, with bounds stated beside it.

#![cfg(all(feature = "zenoh", feature = "ros2"))]

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::in_private_netns;
use serde_json::Value;
use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::model::Settings;
use tlroa::monitor::MonitorConfig;
use tlroa::table::TlroaTable;
use tlroa::wire::{DataStatus, Phase, StabilityMargin};

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn tlroa() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_tlroa"));
    c.current_dir(repo());
    c
}

/// One of these tests at a time: each runs a monitor and a bench at 10 kHz
/// (and some a CPU hog); two at once on two cores measure each other.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// A scratch directory of the test (its table cache among others).
fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("live-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// A running `tlroa monitor`; its stderr lines arrive on `lines`.
struct MonitorProc {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl MonitorProc {
    /// `tlroa monitor ARGS --json` with its table cache in `dir`.
    fn spawn(args: &[&str], dir: &Path) -> MonitorProc {
        let mut child = tlroa()
            .arg("monitor")
            .args(args)
            .arg("--json")
            .env("XDG_CACHE_HOME", dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn tlroa monitor");
        let stderr = child.stderr.take().expect("stderr");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                eprintln!("monitor: {line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        MonitorProc {
            child,
            lines,
            seen: Vec::new(),
        }
    }

    /// Waits for a stderr line containing `what` (at most `timeout`).
    fn wait_for(&mut self, what: &str, timeout: Duration) -> String {
        let end = Instant::now() + timeout;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.contains(what) {
                        return l;
                    }
                }
                Err(_) => break,
            }
        }
        panic!(
            "no {what:?} from the monitor within {timeout:?}: {:#?}",
            self.seen
        );
    }

    /// Until the table is in use (computed, or loaded from the cache).
    fn wait_ready(&mut self) {
        let end = Instant::now() + Duration::from_secs(120);
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let l = self.wait_for("TLRoA table", left);
            assert!(!l.contains("failed"), "{l}");
            if l.contains("ready") || l.contains("from the cache") {
                return;
            }
        }
    }

    /// SIGTERM, then the JSON report and every stderr line.
    fn stop(mut self) -> (Value, Vec<String>) {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let out = self.child.wait_with_output().expect("monitor exits");
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(5)) {
            self.seen.push(l);
        }
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "monitor: {:?}\n{stdout}", out.status);
        let report = stdout
            .lines()
            .find_map(|l| serde_json::from_str::<Value>(l).ok())
            .unwrap_or_else(|| panic!("no JSON report: {stdout}"));
        eprintln!("monitor report: {report}");
        (report, self.seen)
    }
}

/// `tlroa bench ARGS` to its end; returns its stdout.
fn bench(args: &[&str]) -> String {
    let out = tlroa()
        .arg("bench")
        .args(args)
        .output()
        .expect("run tlroa bench");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "bench: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("bench: {stdout}");
    stdout
}

/// The paper-table1 scenario's samples (3.5 s at 10 kHz, both ends).
const ROM_SAMPLES: u64 = 35_001;
const ROM_SCENARIO: &str = "launch-scripts/scenarios/paper-fault-rom.toml";

/// The offline verdict at the scenario's clearing (250 ms after
/// inception): which ramp rates [kA/s] are stable (`tlroa windows`).
fn offline_stable_ka(preset: &str, cleared_after_s: f64) -> Vec<String> {
    let s = Settings::preset(preset).expect("preset");
    let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).expect("table");
    let horizon = MonitorConfig::default().horizon_ahead_s;
    let pred = FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, horizon).expect("pred");
    all_windows(&pred, &t)
        .iter()
        .filter(|w| w.stable_at(cleared_after_s))
        .map(|w| format!("{:.1} kA/s", w.ramp_a_per_s / 1e3))
        .collect()
}

/// The monitor's "fault CLEARED … predicted stable with: …" verdict.
fn cleared_verdict(lines: &[String]) -> String {
    let l = lines
        .iter()
        .find(|l| l.contains("fault CLEARED"))
        .unwrap_or_else(|| panic!("no clearing reported: {lines:#?}"));
    l.split("predicted stable with: ")
        .nth(1)
        .expect("verdict")
        .to_string()
}

/// The two commands of the issue, exactly as a newcomer types them (both
/// transports on: every sample arrives twice): every sample is one
/// measurement, ≥ 99 % are accepted (measured: 100 %), the copies are
/// counted as duplicates, not rejections, windows are published and the
/// verdict at clearing is the offline one.
#[test]
fn default_flags_on_both_transports() {
    let _one = serial();
    if !in_private_netns("default_flags_on_both_transports") {
        return;
    }
    let dir = scratch("defaults");
    let mut monitor = MonitorProc::spawn(&["--preset", "paper-table1"], &dir);
    monitor.wait_ready();
    let out = bench(&["--scenario", ROM_SCENARIO]);
    assert!(out.contains("resynchronised"), "{out}");
    std::thread::sleep(Duration::from_millis(500));
    let (r, lines) = monitor.stop();
    let accepted = r["accepted"].as_u64().expect("accepted");
    assert!(
        accepted as f64 >= 0.99 * ROM_SAMPLES as f64,
        "accepted {accepted} of {ROM_SAMPLES}: {r}"
    );
    assert!(r["accepted_share"].as_f64() >= Some(0.99), "{r}");
    assert_eq!(r["rejected"]["time_backwards"], 0, "{r}");
    // Every copy over the second transport is a duplicate, not a rejection.
    let received: u64 = ["zenoh", "ros2"]
        .iter()
        .map(|t| r["sources"][t]["received"].as_u64().unwrap_or(0))
        .sum();
    let rejected: u64 = r["rejected"]
        .as_object()
        .expect("rejected")
        .iter()
        .filter(|(k, _)| *k != "gaps")
        .map(|(_, v)| v.as_u64().unwrap_or(0))
        .sum();
    assert_eq!(
        accepted + r["duplicates"].as_u64().unwrap() + rejected,
        received,
        "{r}"
    );
    assert!(r["windows_published"].as_u64() > Some(0), "{r}");
    let want = offline_stable_ka("paper-table1", 0.25);
    assert_eq!(cleared_verdict(&lines), want.join(", "), "{lines:#?}");
    assert!(lines.iter().any(|l| l.contains("SETTLED")), "{lines:#?}");
}

/// ROS 2 DDS alone carries the 10 kHz stream (measured: every sample):
/// ≥ 99.9 % delivered, and what was lost would be counted (gaps in the
/// converter's stamps).
#[test]
fn dds_alone_carries_a_10khz_stream() {
    let _one = serial();
    if !in_private_netns("dds_alone_carries_a_10khz_stream") {
        return;
    }
    let dir = scratch("dds");
    let mut monitor = MonitorProc::spawn(&["--preset", "paper-table1", "--no-zenoh"], &dir);
    monitor.wait_ready();
    bench(&["--scenario", ROM_SCENARIO, "--no-zenoh"]);
    std::thread::sleep(Duration::from_millis(500));
    let (r, _) = monitor.stop();
    let received = r["sources"]["ros2"]["received"].as_u64().expect("ros2");
    assert!(
        received as f64 >= 0.999 * ROM_SAMPLES as f64,
        "DDS delivered {received} of {ROM_SAMPLES}: {r}"
    );
    // What did not arrive between two that did is counted as missing.
    let accepted = r["accepted"].as_u64().unwrap();
    assert!(
        accepted + r["missing"].as_u64().unwrap() <= ROM_SAMPLES,
        "{r}"
    );
    assert_eq!(accepted, received, "{r}");
}

/// What a Zenoh subscriber in the test got from the monitor, with the
/// instant each margin arrived.
struct MarginTap {
    session: zenoh::Session,
    _sub: zenoh::pubsub::Subscriber<()>,
    got: std::sync::Arc<std::sync::Mutex<Vec<(Instant, StabilityMargin)>>>,
}

impl MarginTap {
    /// Subscribes to every converter's margins at `endpoint`.
    async fn connect(endpoint: &str) -> MarginTap {
        let cfg = tlroa::transport::Config::zenoh_only(vec![], vec![endpoint.to_string()]);
        let session = zenoh::open(tlroa::transport::zenoh::session_config(&cfg).expect("config"))
            .await
            .expect("zenoh session");
        let got: std::sync::Arc<std::sync::Mutex<Vec<(Instant, StabilityMargin)>>> =
            Default::default();
        let sink = std::sync::Arc::clone(&got);
        let _sub = session
            .declare_subscriber("tlroa/*/stability_margin")
            .callback(move |s| {
                if let Ok(m) = tlroa::wire::decode::<StabilityMargin>(&s.payload().to_bytes()) {
                    sink.lock().unwrap().push((Instant::now(), m));
                }
            })
            .await
            .expect("subscriber");
        MarginTap { session, _sub, got }
    }

    fn margins(&self) -> Vec<(Instant, StabilityMargin)> {
        self.got.lock().unwrap().clone()
    }

    /// Waits (at most `timeout`) for a margin that `pred` accepts; its arrival.
    async fn wait_for(
        &self,
        timeout: Duration,
        pred: impl Fn(&StabilityMargin) -> bool,
    ) -> Option<Instant> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Some((t, _)) = self.got.lock().unwrap().iter().find(|(_, m)| pred(m)) {
                return Some(*t);
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        None
    }

    async fn close(self) {
        drop(self._sub);
        let _ = self.session.close().await;
    }
}

fn kill(child: &mut Child, signal: &str) {
    let _ = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status();
    let _ = child.wait();
}

/// The bench SIGKILLed 0.1 s into the fault: the monitor's margins say the
/// data is stale within its staleness time (20 ms at 10 kHz; bound here
/// 1 s for a busy machine), keep saying it at 10 Hz, and nothing after the
/// bench died is ever stable. Measured: feed death → first stale margin.
#[test]
fn a_feed_killed_mid_fault_goes_stale() {
    let _one = serial();
    if !in_private_netns("a_feed_killed_mid_fault_goes_stale") {
        return;
    }
    let dir = scratch("feed-killed");
    let mut monitor = MonitorProc::spawn(&["--preset", "paper-table1"], &dir);
    monitor.wait_ready();
    let (killed, margins) = common::runtime().block_on(async {
        let tap = MarginTap::connect("tcp/127.0.0.1:7447").await;
        let mut bench = tlroa()
            .args(["bench", "--scenario", ROM_SCENARIO])
            .stdout(Stdio::null())
            .spawn()
            .expect("bench");
        let fault = tap
            .wait_for(Duration::from_secs(60), |m| {
                m.phase() == Some(Phase::Fault) && m.data_status() == Some(DataStatus::Ok)
            })
            .await
            .expect("a FAULT margin");
        tokio::time::sleep_until((fault + Duration::from_millis(100)).into()).await;
        kill(&mut bench, "-KILL");
        let killed = Instant::now();
        tokio::time::sleep(Duration::from_millis(1500)).await;
        let margins = tap.margins();
        tap.close().await;
        (killed, margins)
    });
    let (_, lines) = monitor.stop();
    let live = margins
        .iter()
        .rposition(|(_, m)| m.data_status() != Some(DataStatus::Stale))
        .expect("live margins");
    let (last_live_at, last_live) = &margins[live];
    assert_eq!(last_live.phase(), Some(Phase::Fault), "killed mid-fault");
    let after = &margins[live + 1..];
    assert!(!after.is_empty(), "no stale margin");
    for (_, m) in after {
        assert_eq!(m.data_status(), Some(DataStatus::Stale));
        assert_eq!(m.phase(), Some(Phase::Fault), "the phase as last known");
        assert!(m.ramps.iter().all(|r| !r.stable_if_cleared_now), "{m:?}");
    }
    let first_stale = after[0].0;
    let death_to_stale = first_stale.saturating_duration_since(killed);
    let silence_to_stale = first_stale.saturating_duration_since(*last_live_at);
    eprintln!(
        "feed death → first stale margin: {:.1} ms (last live margin → first stale: {:.1} ms); {} stale margins in {:.1} s",
        death_to_stale.as_secs_f64() * 1e3,
        silence_to_stale.as_secs_f64() * 1e3,
        after.len(),
        after.last().unwrap().0.duration_since(first_stale).as_secs_f64()
    );
    assert!(
        death_to_stale < Duration::from_secs(1),
        "{death_to_stale:?}"
    );
    // Repeated at the normal margin rate (10 Hz) over the ~1.4 s that follow.
    assert!(after.len() >= 8, "{} stale margins", after.len());
    assert!(lines.iter().any(|l| l.contains("STALE")), "{lines:#?}");
}

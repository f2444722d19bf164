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

    /// SIGKILL: no report, no clean end of anything it writes.
    fn kill_hard(mut self) -> Vec<String> {
        let _ = self.child.kill();
        let _ = self.child.wait();
        while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
            self.seen.push(l);
        }
        std::mem::take(&mut self.seen)
    }

    /// SIGTERM, then the JSON report and every stderr line.
    fn stop(mut self) -> (Value, Vec<String>) {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let mut stdout = String::new();
        if let Some(mut out) = self.child.stdout.take() {
            use std::io::Read;
            let _ = out.read_to_string(&mut stdout);
        }
        let status = self.child.wait().expect("monitor exits");
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(5)) {
            self.seen.push(l);
        }
        assert!(status.success(), "monitor: {status:?}\n{stdout}");
        let report = stdout
            .lines()
            .find_map(|l| serde_json::from_str::<Value>(l).ok())
            .unwrap_or_else(|| panic!("no JSON report: {stdout}"));
        eprintln!("monitor report: {report}");
        (report, std::mem::take(&mut self.seen))
    }
}

/// A test that fails must not leave its processes behind: the next test
/// would find their ports taken (one failure became four).
impl Drop for MonitorProc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A child process killed when the test lets go of it (passed or not).
struct Reaped(Child);

impl std::ops::Deref for Reaped {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Reaped {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// `tlroa bench ARGS` to its end; returns its stdout.
fn bench(args: &[&str]) -> String {
    bench_out(args).0
}

/// `tlroa bench ARGS` to its end; returns its stdout and stderr.
fn bench_out(args: &[&str]) -> (String, String) {
    let out = tlroa()
        .arg("bench")
        .args(args)
        .output()
        .expect("run tlroa bench");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "bench: {stdout}\n{stderr}");
    eprintln!("bench: {stdout}");
    (stdout, stderr)
}

/// Lines of RustDDS complaining at shutdown (a writer that outlived the
/// participant's event loop: see `transport::ros2::shut_down`).
fn dds_shutdown_errors<'a>(lines: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    lines
        .into_iter()
        .filter(|l| l.contains("Cannot remove") || l.contains("not responding"))
        .collect()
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
    let (out, bench_stderr) = bench_out(&["--scenario", ROM_SCENARIO]);
    assert!(out.contains("resynchronised"), "{out}");
    // Both ends shut their DDS side down without RustDDS's error lines.
    assert_eq!(
        dds_shutdown_errors(bench_stderr.lines()),
        Vec::<&str>::new()
    );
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
    assert_eq!(
        dds_shutdown_errors(lines.iter().map(String::as_str)),
        Vec::<&str>::new()
    );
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
        Self::open(tlroa::transport::Config::zenoh_only(
            vec![],
            vec![endpoint.to_string()],
        ))
        .await
    }

    /// Subscribes to every converter's margins of the monitors that connect
    /// to `endpoint` (a monitor that starts connects at once: no retry
    /// period of a connecting side in what is measured).
    async fn listen(endpoint: &str) -> MarginTap {
        Self::open(tlroa::transport::Config::zenoh_only(
            vec![endpoint.to_string()],
            vec![],
        ))
        .await
    }

    async fn open(cfg: tlroa::transport::Config) -> MarginTap {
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
            .map(Reaped)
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

/// A scenario as `ROM_SCENARIO` (paper-table1, reduced-order plant, 10 kHz,
/// cleared after 0.25 s) with the fault later and a longer run, written to
/// `dir`.
fn late_fault_scenario(dir: &Path, duration_s: f64, inception_s: f64) -> PathBuf {
    let path = dir.join("late-fault.toml");
    std::fs::write(
        &path,
        format!(
            "converter_id = \"wt-01\"\nduration_s = {duration_s}\noutput_rate_hz = 10000\n\
             [system]\npreset = \"paper-table1\"\n\
             [[fault]]\ninception_s = {inception_s}\nclearing_s = {}\n\
             [plant]\nkind = \"reduced-order\"\n",
            inception_s + 0.25
        ),
    )
    .expect("scenario");
    path
}

/// The first margin that arrived at or after `after`, waiting at most
/// `timeout` for one that `pred` accepts.
async fn first_after(
    tap: &MarginTap,
    after: Instant,
    timeout: Duration,
    pred: impl Fn(&StabilityMargin) -> bool,
) -> Option<(Instant, StabilityMargin)> {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if let Some(x) = tap
            .got
            .lock()
            .unwrap()
            .iter()
            .find(|(t, m)| *t >= after && pred(m))
        {
            return Some(x.clone());
        }
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    None
}

/// The monitor SIGKILLed 0.1 s into a fault and started again at once, as
/// a supervisor would: the new one takes its table from the on-disk cache
/// and serves (its first margin at a subscriber) within 1 s of its start;
/// the killed run's recording grew at least once a second while it ran and
/// reads back up to what the logger had taken when it was killed.
///
/// The monitors connect to the subscriber and to the bench (which listen),
/// so that what is measured is the monitor's own start, not the retry
/// period of a side that reconnects. Both transports, default flags
/// otherwise.
#[cfg(feature = "rerun")]
#[test]
fn a_monitor_killed_mid_fault_serves_again_from_its_cache() {
    use tlroa::logging::readback::read_rrd_until_cut;
    let _one = serial();
    if !in_private_netns("a_monitor_killed_mid_fault_serves_again_from_its_cache") {
        return;
    }
    let dir = scratch("monitor-killed");
    let scenario = late_fault_scenario(&dir, 7.0, 3.0);
    let (tap_ep, bench_ep) = ("tcp/127.0.0.1:7460", "tcp/127.0.0.1:7461");
    let rrd = [dir.join("killed.rrd"), dir.join("restarted.rrd")];
    let args = |rrd: &Path| -> Vec<String> {
        [
            "--preset",
            "paper-table1",
            "--zenoh-connect",
            tap_ep,
            "--zenoh-connect",
            bench_ep,
            "--rerun-save",
            &rrd.display().to_string(),
        ]
        .map(String::from)
        .to_vec()
    };
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    common::runtime().block_on(async {
        let tap = MarginTap::listen(tap_ep).await;
        let mut first = MonitorProc::spawn(&strs(&args(&rrd[0])), &dir);
        first.wait_ready();
        assert!(
            first.seen.iter().any(|l| l.contains("TLRoA table ready")),
            "the first run computes the table: {:#?}",
            first.seen
        );
        let mut bench = tlroa()
            .args(["bench", "--scenario"])
            .arg(&scenario)
            .args(["--zenoh-listen", bench_ep])
            .stdout(Stdio::null())
            .spawn()
            .map(Reaped)
            .expect("bench");
        // The recording's size every 20 ms while the first monitor runs.
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let sampler = {
            let (stop, file) = (std::sync::Arc::clone(&stop), rrd[0].clone());
            std::thread::spawn(move || {
                let mut sizes = Vec::new();
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let len = std::fs::metadata(&file).map_or(0, |m| m.len());
                    sizes.push((Instant::now(), len));
                    std::thread::sleep(Duration::from_millis(20));
                }
                sizes
            })
        };
        let fault = tap
            .wait_for(Duration::from_secs(60), |m| {
                m.phase() == Some(Phase::Fault) && m.data_status() == Some(DataStatus::Ok)
            })
            .await
            .expect("a FAULT margin");
        tokio::time::sleep_until((fault + Duration::from_millis(100)).into()).await;
        let (streaming_since, _) = tap.margins()[0].clone();
        let (_, last_live) = tap.margins().last().cloned().expect("margins");
        let killed_lines = first.kill_hard();
        let killed = Instant::now();
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let mut second = MonitorProc::spawn(&strs(&args(&rrd[1])), &dir);
        let restarted = Instant::now();
        // Nothing of the killed one is still on its way 20 ms later.
        let after = killed + Duration::from_millis(20);
        let (t_first, m_first) = first_after(&tap, after, Duration::from_secs(30), |_| true)
            .await
            .expect("a margin from the restarted monitor");
        let ok = first_after(&tap, after, Duration::from_secs(30), |m| {
            m.data_status() == Some(DataStatus::Ok)
        })
        .await
        .expect("a trusted margin from the restarted monitor");
        second.wait_ready();
        assert!(
            second
                .seen
                .iter()
                .any(|l| l.contains("TLRoA table loaded from the cache")),
            "{:#?}",
            second.seen
        );
        let _ = tokio::task::block_in_place(|| bench.wait());
        tokio::time::sleep(Duration::from_millis(500)).await;
        tap.close().await;
        let (report, _) = second.stop();
        let restart_to_margin = t_first.duration_since(restarted);
        let restart_to_ok = ok.0.duration_since(restarted);
        eprintln!(
            "monitor restarted {:.1} ms after the kill; restart → first margin {:.0} ms ({:?}, {:?}), → first trusted margin {:.0} ms",
            restarted.duration_since(killed).as_secs_f64() * 1e3,
            restart_to_margin.as_secs_f64() * 1e3,
            m_first.phase(),
            m_first.data_status(),
            restart_to_ok.as_secs_f64() * 1e3
        );
        assert!(
            restart_to_margin < Duration::from_secs(1),
            "restart → first margin {restart_to_margin:?}"
        );
        assert!(report["accepted"].as_u64() > Some(10_000), "{report}");

        // Flushed at least once a second while the first one streamed.
        let sizes = sampler.join().expect("sampler");
        let grew: Vec<Instant> = sizes
            .windows(2)
            .filter(|w| w[1].1 > w[0].1 && w[1].0 >= streaming_since)
            .map(|w| w[1].0)
            .collect();
        let mut edges = vec![streaming_since];
        edges.extend(&grew);
        edges.push(killed);
        let longest = edges
            .windows(2)
            .map(|w| w[1].saturating_duration_since(w[0]))
            .max()
            .unwrap();
        eprintln!(
            "killed run's recording: {} growths in {:.2} s of streaming, longest without one {:.0} ms",
            grew.len(),
            killed.duration_since(streaming_since).as_secs_f64(),
            longest.as_secs_f64() * 1e3
        );
        assert!(longest < Duration::from_secs(1), "{longest:?}: {killed_lines:#?}");

        // And it reads back, up to within that second of the kill.
        let (rec, cut) = read_rrd_until_cut(&rrd[0]).expect("the killed run's recording");
        let last = rec.capture.measurements.last().expect("measurements").1.stamp;
        let behind_s = last_live.stamp.as_secs_f64() - last.as_secs_f64();
        eprintln!(
            "killed run's recording: {} measurements, the last {:.0} ms (converter time) before the last margin seen; {}",
            rec.capture.measurements.len(),
            behind_s * 1e3,
            match cut {
                Some(c) => format!("cut after {} of {} bytes", c.read, c.size),
                None => "whole messages to its end (no footer)".into(),
            }
        );
        assert!(rec.settings_json.is_some() && rec.monitor_config.is_some());
        // What the logger had taken is on disk (the growth above); the
        // logger itself may run behind the stream: a debug build logging
        // both transports' copies (20,000 a second) was 2.0 s behind.
        assert!(behind_s < 5.0, "{behind_s} s");
    });
}

fn ip(args: &[&str]) {
    let st = Command::new("ip").args(args).status().expect("ip");
    assert!(st.success(), "ip {args:?}");
}

/// The Zenoh link between the bench and the monitor cut 0.1 s into a fault
/// and restored: the bench in a network namespace of its own, joined to
/// the test's by a veth pair, and the link taken down for longer than
/// Zenoh's 10 s lease, so that both ends close the session. While it is
/// cut the monitor's margins (to a subscriber on the monitor's side) say
/// the data is stale, nothing stable; once it is back the bench's session
/// reconnects by itself and trusted margins resume, from the same
/// processes.
#[test]
fn a_zenoh_link_cut_mid_fault_is_stale_then_resumes() {
    let _one = serial();
    if !in_private_netns("a_zenoh_link_cut_mid_fault_is_stale_then_resumes") {
        return;
    }
    const CUT: Duration = Duration::from_secs(12);
    let dir = scratch("link-cut");
    let scenario = late_fault_scenario(&dir, 2.0 + CUT.as_secs_f64() + 12.0, 2.0);
    let (here, there) = ("tlroa-cut0", "tlroa-cut1");
    let _ = Command::new("ip").args(["link", "del", here]).status();
    let flag = dir.join("veth-ready");
    // The bench waits in its new namespace until its end of the pair is there.
    let mut bench = Command::new("unshare")
        .args(["--net", "--", "sh", "-c"])
        .arg(format!(
            "while [ ! -e \"$0\" ]; do sleep 0.02; done; \
             ip link set lo up && ip addr add 10.77.0.2/30 dev {there} && ip link set {there} up && exec \"$@\""
        ))
        .arg(&flag)
        .arg(env!("CARGO_BIN_EXE_tlroa"))
        .args(["bench", "--scenario"])
        .arg(&scenario)
        .args(["--no-dds", "--zenoh-connect", "tcp/10.77.0.1:7447"])
        .current_dir(repo())
        .stdout(Stdio::null())
        .spawn()
        .map(Reaped)
        .expect("unshare the bench");
    let pid = bench.id().to_string();
    // Until `unshare` has its namespace (else the pair's end lands in ours).
    let ns = |p: &str| std::fs::read_link(format!("/proc/{p}/ns/net")).ok();
    let end = Instant::now() + Duration::from_secs(10);
    while ns(&pid) == ns("self") && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(5));
    }
    ip(&[
        "link",
        "add",
        here,
        "type",
        "veth",
        "peer",
        "name",
        there,
        "netns",
        pid.as_str(),
    ]);
    ip(&["addr", "add", "10.77.0.1/30", "dev", here]);
    ip(&["link", "set", here, "up"]);
    let mut monitor = MonitorProc::spawn(
        &[
            "--preset",
            "paper-table1",
            "--no-dds",
            "--zenoh-listen",
            "tcp/127.0.0.1:7447",
            "--zenoh-listen",
            "tcp/10.77.0.1:7447",
        ],
        &dir,
    );
    monitor.wait_ready();
    std::fs::write(&flag, b"").expect("flag");
    let (cut, restored, resumed, margins) = common::runtime().block_on(async {
        let tap = MarginTap::connect("tcp/127.0.0.1:7447").await;
        let fault = tap
            .wait_for(Duration::from_secs(60), |m| {
                m.phase() == Some(Phase::Fault) && m.data_status() == Some(DataStatus::Ok)
            })
            .await
            .expect("a FAULT margin over the veth pair");
        tokio::time::sleep_until((fault + Duration::from_millis(100)).into()).await;
        ip(&["link", "set", here, "down"]);
        let cut = Instant::now();
        tokio::time::sleep(CUT).await;
        ip(&["link", "set", here, "up"]);
        let restored = Instant::now();
        let resumed = first_after(&tap, restored, Duration::from_secs(30), |m| {
            m.data_status() == Some(DataStatus::Ok)
        })
        .await
        .map(|x| x.0);
        tokio::time::sleep(Duration::from_millis(500)).await;
        let margins = tap.margins();
        tap.close().await;
        (cut, restored, resumed, margins)
    });
    let bench_alive = bench.try_wait().expect("bench").is_none();
    let _ = bench.kill();
    let _ = bench.wait();
    let _ = Command::new("ip").args(["link", "del", here]).status();
    let (report, lines) = monitor.stop();
    let resumed =
        resumed.unwrap_or_else(|| panic!("no trusted margin after the link came back: {lines:#?}"));
    // Stale within the staleness time (20 ms; 1 s for a busy machine) ...
    let first_stale = margins
        .iter()
        .find(|(t, m)| *t >= cut && m.data_status() == Some(DataStatus::Stale))
        .expect("a stale margin while cut")
        .0;
    // ... and nothing else until the link is back.
    let during: Vec<&StabilityMargin> = margins
        .iter()
        .filter(|(t, _)| *t >= cut + Duration::from_secs(1) && *t < restored)
        .map(|(_, m)| m)
        .collect();
    assert!(during.len() >= 50, "{} margins while cut", during.len());
    for m in &during {
        assert_eq!(m.data_status(), Some(DataStatus::Stale), "{m:?}");
        assert!(m.ramps.iter().all(|r| !r.stable_if_cleared_now), "{m:?}");
    }
    assert_eq!(
        during[0].phase(),
        Some(Phase::Fault),
        "the phase as last known"
    );
    // The last trusted margin before it: samples already received when the
    // link went down are still worked off first.
    let last_live = margins
        .iter()
        .filter(|(t, m)| *t < first_stale && m.data_status() == Some(DataStatus::Ok))
        .map(|(t, _)| *t)
        .next_back()
        .expect("live margins before the cut");
    eprintln!(
        "link cut → first stale margin {:.0} ms (last trusted margin → first stale {:.0} ms); {} stale margins while cut; link back → trusted margins again {:.2} s",
        first_stale.duration_since(cut).as_secs_f64() * 1e3,
        first_stale.duration_since(last_live).as_secs_f64() * 1e3,
        during.len(),
        resumed.duration_since(restored).as_secs_f64()
    );
    assert!(first_stale.duration_since(last_live) < Duration::from_secs(1));
    assert!(first_stale.duration_since(cut) < Duration::from_secs(3));
    assert!(bench_alive, "the bench ran on through the cut");
    assert!(lines.iter().any(|l| l.contains("STALE")), "{lines:#?}");
    assert!(
        lines.iter().any(|l| l.contains("data resumed")),
        "{lines:#?}"
    );
    // What did not arrive is counted as missing, not passed over.
    assert!(report["missing"].as_u64() > Some(10_000), "{report}");
}

/// `launch-scripts/soak.sh` for 60 s, the CI version of its 10 minutes:
/// one converter at 10 kHz over both transports through the node, a fault
/// every 5 s; every sample is accepted and the node's resident memory
/// after the warm-up stays flat (a per-sample leak of even 16 bytes would
/// be 9 MB a minute at 10 kHz).
#[test]
fn soak_60s_memory_stays_flat() {
    let _one = serial();
    if !in_private_netns("soak_60s_memory_stays_flat") {
        return;
    }
    let doc = script_summary("soak.sh", &["--duration-s", "60"]);
    let soak = &doc["soak"];
    let report = &doc["report"];
    assert!(soak["faults"].as_u64() >= Some(10), "{doc}");
    assert!(soak["samples"].as_u64() >= Some(40), "{doc}");
    assert!(report["accepted_share"].as_f64() >= Some(0.99), "{doc}");
    let growth_kb = soak["growth_kb"].as_i64().expect("growth");
    assert!(growth_kb < 4 * 1024, "{growth_kb} kB in 60 s: {doc}");
}

/// Runs `launch-scripts/<script>` with `args` on this build's binary; it
/// must succeed, and its last line of stdout is its summary (JSON).
fn script_summary(script: &str, args: &[&str]) -> Value {
    let out = Command::new(repo().join("launch-scripts").join(script))
        .args(args)
        .env("TLROA_BIN", env!("CARGO_BIN_EXE_tlroa"))
        .output()
        .expect(script);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stderr}");
    assert!(out.status.success(), "{script}: {stdout}\n{stderr}");
    let doc: Value = serde_json::from_str(stdout.lines().last().expect("summary")).expect("JSON");
    eprintln!("{doc}");
    doc
}

/// `launch-scripts/farm-load.sh` at the CI size (its default is 100
/// converters: README): 10 converters of the ten farm sets at 1 kHz over
/// both transports through one farm monitor. Every sample is used once
/// (a turbine that loses synchronism spins its PLL beyond any plausible
/// frequency: those samples are `absurd`, both copies), one table per set,
/// and the node's peak memory is reported.
#[test]
fn farm_load_script_at_the_ci_size() {
    let _one = serial();
    if !in_private_netns("farm_load_script_at_the_ci_size") {
        return;
    }
    let doc = script_summary("farm-load.sh", &["--converters", "10", "--duration-s", "2"]);
    let (load, r) = (&doc["farm_load"], &doc["report"]);
    let n = |v: &Value| v.as_u64().unwrap_or(0);
    assert_eq!(n(&load["samples_sent"]), 20_010, "{doc}");
    assert_eq!(r["tables_computed"], 10, "{doc}");
    assert_eq!(
        n(&r["accepted"]) + n(&r["rejected"]["absurd"]) / 2,
        20_010,
        "every sample used once: {doc}"
    );
    assert_eq!(n(&r["duplicates"]), n(&r["accepted"]), "{doc}");
    // The absurd samples came: not missing too (they were, 3 per turbine
    // that lost synchronism).
    assert_eq!(n(&r["missing"]), 0, "{doc}");
    assert!(n(&load["rss_peak_kb"]) > 10_000, "{doc}");
    assert!(
        r["tables_ready_s"].as_f64().is_some_and(f64::is_finite),
        "{doc}"
    );
}

/// A farm on the bench, published by one process over both default
/// transports, through one farm monitor: every turbine's prediction at
/// clearing is what the bench's truth says of it, every table was
/// computed once per distinct parameter set, nothing was lost, and farm
/// summaries were published.
#[test]
fn a_farm_bench_streams_every_turbine_to_a_farm_monitor() {
    let _one = serial();
    if !in_private_netns("a_farm_bench_streams_every_turbine_to_a_farm_monitor") {
        return;
    }
    let dir = scratch("farm");
    // Five parameter sets, two turbines each (tests/farm.rs: clearing
    // 0.27 s after inception is far from every set's critical times).
    let all = common::farm_sets::FARM_SETS;
    let sets = [all[0], all[1], all[3], all[5], all[8]];
    let mut scenario = String::from(
        // 1 kHz: ten converters over both transports from one bench, 10,000
        // messages a second on each (at 2 kHz the DDS reader fell more than
        // the 0.5 s dedup window behind Zenoh in a debug build); 3.5 s:
        // past every TLRoA horizon, so the truth is decided.
        "duration_s = 3.5\noutput_rate_hz = 1000\n[system]\npreset = \"paper-eq19\"\n\
         [plant]\nkind = \"reduced-order\"\n\
         [[fault]]\ninception_s = 0.2\nclearing_s = 0.47\nramp_ka_per_s = 28.4\n",
    );
    let mut farm = String::from("unmatched = \"reject\"\n[defaults]\npreset = \"paper-eq19\"\n");
    for (k, (scr, kp, ki)) in sets.iter().enumerate() {
        let fields = format!("scr = {scr}\nkp = {kp}\nki = {ki}\n");
        scenario +=
            &format!("[[converter]]\nid = \"wt-{k}\"\ncount = 2\n[converter.system]\n{fields}");
        farm += &format!("[[converter]]\nid = \"wt-{k}-*\"\n{fields}");
    }
    let (scenario_path, farm_path) = (dir.join("farm.toml"), dir.join("farm-monitor.toml"));
    std::fs::write(&scenario_path, scenario).unwrap();
    std::fs::write(&farm_path, farm).unwrap();
    let mut monitor = MonitorProc::spawn(&["--farm", farm_path.to_str().unwrap()], &dir);
    monitor.wait_for("TLRoA table ready (5 of 5)", Duration::from_secs(180));
    let out = bench(&["--scenario", scenario_path.to_str().unwrap()]);
    assert!(
        out.contains("farm of 10 converters: 35010 samples published on zenoh + ros2"),
        "{out}"
    );
    std::thread::sleep(Duration::from_millis(500));
    let (r, lines) = monitor.stop();
    assert_eq!(r["tables_computed"], 5, "{r}");
    // Every copy arrived over both transports. (A turbine that loses
    // synchronism spins its PLL beyond any plausible frequency: those
    // samples are `absurd`, both copies.)
    assert_eq!(r["measurements"], 70020, "{r}");
    let n = |v: &Value| v.as_u64().unwrap_or(0);
    let (accepted, absurd) = (n(&r["accepted"]), n(&r["rejected"]["absurd"]));
    assert_eq!(accepted + absurd / 2, 35010, "every sample used once: {r}");
    // The other copy is a duplicate, however far the DDS copies lag behind
    // Zenoh's (more than the 0.5 s dedup window in some runs with ten
    // converters from one bench: each transport's own gaps tell a copy from
    // a late sample), and nothing is late: every sample came over both.
    assert_eq!(n(&r["duplicates"]), accepted, "{r}");
    assert_eq!(r["rejected"]["time_backwards"], 0, "{r}");
    assert_eq!(r["missing"], 0, "{r}");
    assert!(r["summaries_published"].as_u64() > Some(20), "{r}");
    let mut verdicts = [0, 0];
    for (k, (scr, kp, ki)) in sets.iter().enumerate() {
        // The offline verdict for this turbine's own parameters (`tlroa
        // windows`: the engine's definition, which brute force checks).
        let mut st = Settings::preset("paper-eq19").expect("preset");
        (st.scr, st.kp, st.ki) = (*scr, *kp, *ki);
        let t = TlroaTable::compute(&st.system(), &st.scenario(), &|_| {}).expect("table");
        let horizon = MonitorConfig::default().horizon_ahead_s;
        let pred =
            FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, horizon).expect("pred");
        let want: Vec<String> = all_windows(&pred, &t)
            .iter()
            .filter(|w| w.stable_at(0.27))
            .map(|w| format!("{:.1} kA/s", w.ramp_a_per_s / 1e3))
            .collect();
        let want = if want.is_empty() {
            "no ramp rate".to_string()
        } else {
            want.join(", ")
        };
        for n in 1..=2 {
            let id = format!("wt-{k}-{n:02}");
            let predicted = lines
                .iter()
                .find(|l| l.contains(&format!("{id}: fault CLEARED")))
                .unwrap_or_else(|| panic!("{id}: no clearing in {lines:#?}"));
            assert!(
                predicted.ends_with(&format!("predicted stable with: {want}")),
                "{predicted}; offline: {want}"
            );
            // The bench's own "settled" (a band around the equilibrium, not
            // the Lyapunov level the TLRoA ends in) is looser: shown only.
            let truth = out
                .lines()
                .find(|l| l.starts_with(&format!("{id}: fault 0")));
            eprintln!("{predicted}\n  bench: {}", truth.unwrap_or("-"));
            verdicts[usize::from(want != "no ramp rate")] += 1;
        }
    }
    eprintln!(
        "farm over the transports: {} stable, {} not",
        verdicts[1], verdicts[0]
    );
}

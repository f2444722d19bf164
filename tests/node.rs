//! End to end through the real monitor node (`node::run`, in process on a
//! multi-thread runtime): a physically meaningful measurement stream in, the
//! node's StabilityMargin and ClearingWindows out, checked against the
//! offline answer (`FaultOnPrediction::from_pre_fault` + `all_windows`).
//!
//! The stream is the bench's paper scenario (preset `paper-eq19`, fault at
//! 0.1 s, cleared at 0.4 s, 28.4 kA/s, 10 kHz), generated here and
//! - handed to a Python peer (`peer.py zenoh-stream` / `dds-stream`, PyPI
//!   eclipse-zenoh and cyclonedds) as a JSON-lines file to publish; the peer
//!   decodes what the node publishes and prints it back;
//! - or sent by `transport::feed::Feed`, as the bench does, to a Rust Zenoh
//!   subscriber (averaged plant).
//!
//! rclpy checks the ROS graph while the real node runs.
//!
//! Network: Zenoh on explicit `tcp/127.0.0.1:PORT` endpoints (a free port per
//! test) with scouting off; DDS only inside the private network namespace of
//! `launch-scripts/netns-run.sh` (the test re-executes itself there).
//!
//! Busy 2-core machines: the streams are paced by what comes back (never
//! more than 0.15 s of stream time ahead of the newest margin), every wait
//! has a generous time-out, and nothing asserts on wall-clock timing; the
//! checks are on the data's own stamps.

#![cfg(all(feature = "zenoh", feature = "ros2"))]

mod common;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{free_port, in_private_netns, msgs_overlay, runtime, Peer};
use serde_json::Value;
use tlroa::assessment::{all_windows, FaultOnPrediction, RampWindows};
use tlroa::bench::{Scenario, Simulation, Truth};
use tlroa::model::pll::{Inputs, PllModel};
use tlroa::model::{Settings, Vec2};
use tlroa::monitor::{Monitor, MonitorConfig};
use tlroa::node::{self, NodeOptions, NodeReport};
use tlroa::table::TlroaTable;
use tlroa::transport::{self, feed::Feed, Config};
use tlroa::wire::{
    self, ClearingWindows, ConverterMeasurement, DataStatus, Message, Phase, RampMargin,
    StabilityMargin, TlroaBoundary,
};
use tokio::sync::{mpsc, oneshot};

const CONVERTER: &str = "wt1";
const PRESET: &str = "paper-eq19";
const INCEPTION_S: f64 = 0.1;
const CLEARING_S: f64 = 0.4;
const RAMP_KA_PER_S: f64 = 28.4;
/// Simulated time: the fault, the recovery and the settling, with room.
const DURATION_S: f64 = 2.0;
/// Stream time the sender may run ahead of the newest margin [s]: more than
/// the NORMAL margin period (0.1 s), far less than the queues hold.
const WINDOW_S: f64 = 0.15;

fn settings() -> Settings {
    Settings::preset(PRESET).expect("preset")
}

/// The CPU-hog test runs alone; the others may run side by side.
static MACHINE: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn shared_machine() -> std::sync::RwLockReadGuard<'static, ()> {
    MACHINE.read().unwrap_or_else(|p| p.into_inner())
}

/// The bench's plant model.
#[derive(Debug, Clone, Copy)]
enum Plant {
    ReducedOrder,
    Averaged,
}

/// The measurement stream of the paper scenario on `plant`, with the
/// plant's true state beside each measurement.
fn with_truth(plant: Plant) -> Vec<(ConverterMeasurement, Truth)> {
    let kind = match plant {
        Plant::ReducedOrder => "reduced-order",
        Plant::Averaged => "averaged",
    };
    let toml = format!(
        "converter_id = \"{CONVERTER}\"\nduration_s = {DURATION_S}\noutput_rate_hz = 10000\n\
         [system]\npreset = \"{PRESET}\"\n\
         [[fault]]\ninception_s = {INCEPTION_S}\nclearing_s = {CLEARING_S}\nramp_ka_per_s = {RAMP_KA_PER_S}\n\
         [plant]\nkind = \"{kind}\"\n"
    );
    let sc = Scenario::from_toml_str(&toml).expect("scenario");
    Simulation::new(&sc)
        .expect("simulation")
        .map(|r| {
            let r = r.expect("sample");
            (r.sample.to_measurement(), r.truth)
        })
        .collect()
}

/// The table (computed once per process) and the offline answer: windows
/// from the pre-fault equilibrium over the monitor's 1 s horizon.
fn offline() -> &'static (Arc<TlroaTable>, Vec<RampWindows>) {
    static OFFLINE: std::sync::OnceLock<(Arc<TlroaTable>, Vec<RampWindows>)> =
        std::sync::OnceLock::new();
    OFFLINE.get_or_init(|| {
        let s = settings();
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).expect("table");
        let horizon = MonitorConfig::default().horizon_ahead_s;
        let pred =
            FaultOnPrediction::from_pre_fault(&t.params, &t.scenario, horizon).expect("prediction");
        let w = all_windows(&pred, &t);
        (Arc::new(t), w)
    })
}

/// The peer is done once it has the margin of the stream's last NORMAL
/// period (one margin per 1/normal_margin_rate_hz of stream time).
fn until_stamp(seq: &[ConverterMeasurement]) -> f64 {
    let last = seq.last().expect("samples").stamp.as_secs_f64();
    last - 1.0 / MonitorConfig::default().normal_margin_rate_hz - 1e-3
}

/// Writes `seq` as JSON lines (serde_json's form of the wire type).
fn write_jsonl(seq: &[ConverterMeasurement], name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("node-{name}-{}.jsonl", std::process::id()));
    let mut text = String::new();
    for m in seq {
        text.push_str(&serde_json::to_string(m).expect("json"));
        text.push('\n');
    }
    std::fs::write(&path, text).expect("write the stream file");
    path
}

/// What came back from the node.
#[derive(Debug, Default)]
struct Collected {
    margins: Vec<StabilityMargin>,
    windows: Vec<ClearingWindows>,
    boundaries: Vec<TlroaBoundary>,
}

/// The real node, running on the test's runtime.
struct RunningNode {
    stop: oneshot::Sender<()>,
    task: tokio::task::JoinHandle<anyhow::Result<NodeReport>>,
}

impl RunningNode {
    /// Starts `node::run` and returns once its table is in use (computed in
    /// the background, as at a first start without a cache).
    async fn start(transport: Config) -> RunningNode {
        Self::start_with(transport, None, 1 << 16).await
    }

    /// With an observer and its queue length.
    async fn start_with(
        transport: Config,
        observer: Option<Box<dyn tlroa::monitor::Observer>>,
        observer_queue: usize,
    ) -> RunningNode {
        let opts = NodeOptions {
            settings: settings(),
            monitor: MonitorConfig::default(),
            farm: None,
            transport,
            cache_dir: None,
            observer_queue,
            partial_table_after: node::PARTIAL_TABLE_AFTER,
        };
        let (line_tx, mut lines) = mpsc::unbounded_channel::<String>();
        let status = move |l: &str| {
            eprintln!("node: {l}");
            let _ = line_tx.send(l.to_string());
        };
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(node::run(opts, observer, status, async move {
            let _ = stopped.await;
        }));
        let ready = tokio::time::timeout(Duration::from_secs(180), async {
            while let Some(l) = lines.recv().await {
                assert!(!l.contains("table failed"), "{l}");
                if l.contains("TLRoA table ready") || l.contains("loaded from the cache") {
                    return true;
                }
            }
            false
        })
        .await;
        if ready != Ok(true) {
            let why = if task.is_finished() {
                format!("{:?}", task.await)
            } else {
                "no table within 180 s".into()
            };
            panic!("the node did not become ready: {why}");
        }
        RunningNode { stop, task }
    }

    /// Shuts the node down (it works off what has arrived) and returns its report.
    async fn stop(self) -> NodeReport {
        let _ = self.stop.send(());
        tokio::time::timeout(Duration::from_secs(60), self.task)
            .await
            .expect("the node stops within 60 s")
            .expect("node task")
            .expect("node::run")
    }
}

fn zenoh_node(port: u16) -> Config {
    Config::zenoh_only(vec![format!("tcp/127.0.0.1:{port}")], vec![])
}

fn dds_node(namespace: &str, domain: u16) -> Config {
    Config {
        zenoh: false,
        dds: true,
        ros_namespace: namespace.into(),
        ros_domain_id: domain,
        dds_loopback_only: true,
        ..Config::default()
    }
}

/// The phases as they follow one another (runs collapsed).
fn phase_runs(margins: &[StabilityMargin]) -> Vec<Phase> {
    let mut runs: Vec<Phase> = Vec::new();
    for m in margins {
        let p = Phase::try_from(m.phase).expect("a known phase");
        if runs.last() != Some(&p) {
            runs.push(p);
        }
    }
    runs
}

fn stable_flags(ramps: &[RampMargin]) -> Vec<(f64, bool)> {
    ramps
        .iter()
        .map(|r| (r.ramp_rate, r.stable_if_cleared_now))
        .collect()
}

/// What every run through the node must show, whatever the transport.
/// `every_fault_margin`: the plant is the engine's own model, so no sample
/// is rejected and the last FAULT margin already carries the verdict; on the
/// averaged plant the ~7 pu samples right after clearing are rejected and
/// the few FAULT margins after them are untrusted (never "stable").
fn check_run(
    sent: &[ConverterMeasurement],
    got: &mut Collected,
    settles: bool,
    every_fault_margin: bool,
) {
    let (table, offline) = offline();
    // A feed that pauses (the peers pace themselves by the margins that
    // come back; a busy machine) can make the converter stale for a while:
    // those margins say so and are never stable; the rest is checked below.
    got.margins.retain(|m| {
        let stale = m.data_status() == Some(DataStatus::Stale);
        assert!(!stale || m.ramps.iter().all(|r| !r.stable_if_cleared_now));
        !stale
    });
    let margins = &mut got.margins;
    margins.sort_by_key(|m| m.stamp);
    let n = margins.len();
    margins.dedup_by(|a, b| a.stamp == b.stamp);
    assert_eq!(margins.len(), n, "a margin came twice");
    assert!(
        margins.iter().all(|m| m.converter_id == CONVERTER),
        "foreign converter id"
    );

    // NORMAL → FAULT → RECOVERY (→ NORMAL once settled).
    let mut want = vec![Phase::Normal, Phase::Fault, Phase::Recovery];
    if settles {
        want.push(Phase::Normal);
    }
    assert_eq!(phase_runs(margins), want);

    // A margin for every measurement of the fault phase, which spans the
    // true fault (detection and clearing are debounced by 10 samples).
    let fault: Vec<&StabilityMargin> = margins
        .iter()
        .filter(|m| m.phase == Phase::Fault as u8)
        .collect();
    let (first, last) = (fault[0], fault[fault.len() - 1]);
    let (t0, t1) = (first.stamp.as_secs_f64(), last.stamp.as_secs_f64());
    assert!(
        (INCEPTION_S..INCEPTION_S + 3e-3).contains(&t0),
        "FAULT from {t0}"
    );
    assert!(
        (CLEARING_S..CLEARING_S + 3e-3).contains(&t1),
        "FAULT until {t1}"
    );
    let in_fault = sent
        .iter()
        .filter(|m| m.stamp >= first.stamp && m.stamp <= last.stamp)
        .count();
    eprintln!(
        "FAULT {t0}..{t1}: {} margins, {in_fault} measurements",
        fault.len()
    );
    if every_fault_margin {
        assert_eq!(fault.len(), in_fault, "a fault-phase margin is missing");
    }

    // The clearing verdict: RECOVERY carries the margins frozen at clearing
    // (the monitor's FaultCleared prediction); it is the offline one.
    let cleared_after = CLEARING_S - INCEPTION_S;
    let want_verdict: Vec<(f64, bool)> = offline
        .iter()
        .map(|w| (w.ramp_a_per_s, w.stable_at(cleared_after)))
        .collect();
    let recovery = margins
        .iter()
        .find(|m| m.phase == Phase::Recovery as u8)
        .expect("a RECOVERY margin");
    assert_eq!(
        stable_flags(&recovery.ramps),
        want_verdict,
        "verdict at clearing"
    );
    eprintln!(
        "verdict at clearing: {:?}; last FAULT margin: {:?}",
        stable_flags(&recovery.ramps),
        stable_flags(&last.ramps)
    );
    if every_fault_margin {
        assert_eq!(stable_flags(&last.ramps), want_verdict, "last FAULT margin");
    }

    got.windows.sort_by_key(|w| w.stamp);
    // 28.4 kA/s has more than one window in this scenario (the paper's point).
    let w284 = got
        .windows
        .iter()
        .find(|w| w.ramp_rate == RAMP_KA_PER_S * 1e3)
        .expect("28.4 kA/s windows");
    assert!(w284.window_start.len() >= 2, "{w284:?}");
    assert_eq!(table.entries.len(), offline.len());
}

/// The offline answer from the plant's *true* state at the instant of the
/// node's first ClearingWindows (same inputs, horizon and table as the
/// monitor): what the node should have published, given perfect estimates.
fn offline_from_truth(
    first: &ClearingWindows,
    run: &[(ConverterMeasurement, Truth)],
) -> Vec<RampWindows> {
    let (table, _) = offline();
    let t = first.stamp.as_secs_f64();
    let (_, x) = run
        .iter()
        .find(|(m, _)| m.stamp == first.stamp)
        .expect("the windows' stamp is a sample's");
    let model = PllModel::new(&table.params);
    let u = Inputs::from(table.scenario.fault);
    let elapsed = t - first.fault_inception.as_secs_f64();
    // ξ is the PLL's integrator: δ̇ = k_p v_q + ξ, with the true (L di/dt
    // included) v_q, as the estimator forms it from the measured one.
    let state = Vec2::new(x.delta_rad, x.omega_rad_s - model.kp * x.v_q_v);
    let horizon = elapsed + MonitorConfig::default().horizon_ahead_s;
    let pred =
        FaultOnPrediction::from_state(model, u, elapsed, state, horizon).expect("prediction");
    all_windows(&pred, table)
}

/// The first ClearingWindows of each ramp rate against `reference` (an
/// offline answer): as many windows, every edge within `tol_s` except those
/// where the reference's interval is open at its start or horizon.
fn check_first_windows(windows: &[ClearingWindows], reference: &[RampWindows], tol_s: f64) {
    assert!(!windows.is_empty(), "no ClearingWindows");
    for off in reference {
        let w = windows
            .iter()
            .find(|w| w.ramp_rate == off.ramp_a_per_s)
            .unwrap_or_else(|| panic!("no windows for {} A/s", off.ramp_a_per_s));
        assert_eq!(w.converter_id, CONVERTER);
        let iv = &off.stable_intervals_s;
        assert_eq!(w.window_start.len(), iv.len(), "{w:?} vs {off:?}");
        let (start, horizon) = (iv[0][0], iv[iv.len() - 1][1]);
        for (k, iv) in iv.iter().enumerate() {
            if iv[0] > start + 1e-9 {
                let d = (w.window_start[k] - iv[0]).abs();
                assert!(d < tol_s, "{} A/s start {k}: {w:?} vs {off:?}", w.ramp_rate);
            }
            if iv[1] < horizon - 1e-9 {
                let d = (w.window_end[k] - iv[1]).abs();
                assert!(d < tol_s, "{} A/s end {k}: {w:?} vs {off:?}", w.ramp_rate);
            }
        }
    }
}

/// The first windows against the offline answer. Reduced-order plant: the
/// engine's own model, so the answer from the pre-fault equilibrium
/// (`tlroa windows`) within 1 ms. Averaged plant: its finite-bandwidth
/// current step at inception moves δ differently from the model's ideal
/// jump, so the node's first prediction (from its estimate of the measured
/// fault-on state) is the offline answer from the plant's true state there,
/// within 1 ms; from the pre-fault equilibrium it is ~11 ms late (checked
/// loosely: same windows within 20 ms).
fn check_windows(plant: Plant, run: &[(ConverterMeasurement, Truth)], windows: &[ClearingWindows]) {
    let rom = &offline().1;
    match plant {
        Plant::ReducedOrder => check_first_windows(windows, rom, 1e-3),
        Plant::Averaged => {
            let first = windows.first().expect("ClearingWindows");
            check_first_windows(windows, &offline_from_truth(first, run), 1e-3);
            check_first_windows(windows, rom, 20e-3);
        }
    }
}

/// What the node reported: it got every measurement and lost nothing.
/// `absurd` measurements may be rejected: the averaged plant's PCC voltage
/// is ~7 pu (the L di/dt of the current step) for 0.2 ms at inception and
/// at clearing, beyond the monitor's 5 pu sanity limit.
fn check_report(r: &NodeReport, sent: usize, absurd: u64) {
    eprintln!("node report: {r:?}");
    assert_eq!(
        r.measurements, sent as u64,
        "measurements the node received"
    );
    assert_eq!(r.before_table, 0);
    // One converter profile: one table, computed or loaded once; the farm
    // summary went out while the converter was known.
    assert_eq!(r.tables_computed + r.tables_loaded, 1);
    assert!(r.summaries_published > 0);
    assert!(r.monitor.absurd <= absurd, "{:?}", r.monitor);
    assert_eq!(r.monitor.rejected(), r.monitor.absurd, "{:?}", r.monitor);
    assert_eq!(r.monitor.gaps, 0, "{:?}", r.monitor);
    assert_eq!(r.transport.inbound_dropped, 0);
    assert_eq!(r.transport.outbound_dropped, 0);
    assert_eq!(r.transport.outbound_failed, 0);
    // Every margin's time in the node was measured.
    assert_eq!(r.residence.count, r.margins_published);
}

/// The same checks on the pure monitor, no transport: if this passes and a
/// transport test fails, the transport path is at fault.
#[test]
fn in_process_reference() {
    let _machine = shared_machine();
    let (table, _) = offline();
    for (plant, settles) in [(Plant::ReducedOrder, true), (Plant::Averaged, true)] {
        let run = with_truth(plant);
        let seq: Vec<ConverterMeasurement> = run.iter().map(|(m, _)| m.clone()).collect();
        let mut monitor = Monitor::new(table.clone(), MonitorConfig::default());
        let mut got = Collected::default();
        for m in &seq {
            let out = monitor.push(m);
            got.margins.extend(out.margin);
            got.windows.extend(out.windows);
        }
        eprintln!(
            "{plant:?}: {} samples, {} margins",
            seq.len(),
            got.margins.len()
        );
        check_run(
            &seq,
            &mut got,
            settles,
            matches!(plant, Plant::ReducedOrder),
        );
        check_windows(plant, &run, &got.windows);
    }
}

/// JSON from the peer (NaN arrives as null) → the wire type.
fn margin_from_json(v: &Value) -> StabilityMargin {
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    StabilityMargin {
        stamp: serde_json::from_value(v["stamp"].clone()).expect("stamp"),
        converter_id: v["converter_id"].as_str().unwrap_or_default().into(),
        phase: v["phase"].as_u64().expect("phase") as u8,
        data_status: v["data_status"].as_u64().expect("data_status") as u8,
        fault_elapsed: f(&v["fault_elapsed"]),
        delta: f(&v["delta"]),
        omega: f(&v["omega"]),
        recommended_ramp_rate: f(&v["recommended_ramp_rate"]),
        ramps: v["ramps"]
            .as_array()
            .expect("ramps")
            .iter()
            .map(|r| RampMargin {
                ramp_rate: f(&r["ramp_rate"]),
                stable_if_cleared_now: r["stable_if_cleared_now"].as_bool().expect("bool"),
                boundary_distance: f(&r["boundary_distance"]),
                time_to_window_close: f(&r["time_to_window_close"]),
                time_to_next_window: f(&r["time_to_next_window"]),
            })
            .collect(),
    }
}

/// Runs `peer.py <args>` against the running node until it is done; returns
/// what it decoded.
async fn stream_through_peer(args: &[&str]) -> Collected {
    let mut peer = Peer::spawn(args);
    let mut got = Collected::default();
    let mut done = None;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(150);
    while let Ok(Some(ev)) = tokio::time::timeout_at(deadline, peer.events.recv()).await {
        match ev["event"].as_str() {
            Some("received") => {
                let v = &ev["value"];
                match ev["type"].as_str() {
                    Some(StabilityMargin::NAME) => got.margins.push(margin_from_json(v)),
                    Some(ClearingWindows::NAME) => got
                        .windows
                        .push(serde_json::from_value(v.clone()).expect("windows")),
                    Some(TlroaBoundary::NAME) => got
                        .boundaries
                        .push(serde_json::from_value(v.clone()).expect("boundary")),
                    other => panic!("unexpected type {other:?}"),
                }
            }
            Some("done") => {
                done = Some(ev);
                break;
            }
            _ => eprintln!("peer: {ev}"),
        }
    }
    let code = tokio::task::block_in_place(|| peer.wait(Duration::from_secs(20)));
    eprintln!("peer done: {done:?}, exit {code:?}");
    assert_eq!(code, Some(0), "peer failed: {done:?}");
    got
}

fn peer_stream_args<'a>(file: &'a str, rate: &'a str, until: &'a str) -> Vec<&'a str> {
    vec![
        "--file",
        file,
        "--converter",
        CONVERTER,
        "--rate",
        rate,
        "--window-s",
        "0.15",
        "--until-stamp",
        until,
        "--timeout",
        "120",
    ]
}

/// PyPI eclipse-zenoh streams the paper scenario (reduced-order plant) into
/// the real node over Zenoh and decodes its margins and windows.
#[test]
fn zenoh_python_peer_through_the_node() {
    let _machine = shared_machine();
    let run = with_truth(Plant::ReducedOrder);
    let seq: Vec<ConverterMeasurement> = run.iter().map(|(m, _)| m.clone()).collect();
    let file = write_jsonl(&seq, "zenoh");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let until = until_stamp(&seq).to_string();
    let file_s = file.display().to_string();
    let (mut got, report) = runtime().block_on(async {
        let node = RunningNode::start(zenoh_node(port)).await;
        let mut args = vec!["zenoh-stream", "--endpoint", &endpoint];
        args.extend(peer_stream_args(&file_s, "4000", &until));
        let got = stream_through_peer(&args).await;
        (got, node.stop().await)
    });
    let _ = std::fs::remove_file(&file);
    check_report(&report, seq.len(), 0);
    check_run(&seq, &mut got, true, true);
    check_windows(Plant::ReducedOrder, &run, &got.windows);
    assert_eq!(got.boundaries.len(), offline().0.entries.len());
}

/// Streams the paper scenario (reduced-order plant) into the real node over
/// DDS with `peer.py <peer...>` (which gets the domain, the namespace and the
/// stream arguments appended) and checks what came back.
fn dds_stream_through_the_node(peer: &[&str], ns: &str, domains: [u16; 2], name: &str) {
    let run = with_truth(Plant::ReducedOrder);
    let seq: Vec<ConverterMeasurement> = run.iter().map(|(m, _)| m.clone()).collect();
    let file = write_jsonl(&seq, name);
    let until = until_stamp(&seq).to_string();
    let file_s = file.display().to_string();
    // The node's DDS subscription is best effort with a short history: on a
    // very busy machine a stalled reader task can lose a run of samples on
    // the way in (the node reports it). Such a run proves nothing about the
    // answer; it is tried once more, on a fresh domain.
    for (attempt, domain) in domains.into_iter().enumerate() {
        let d = domain.to_string();
        let (mut got, report) = runtime().block_on(async {
            let node = RunningNode::start(dds_node(ns, domain)).await;
            let mut args = peer.to_vec();
            args.extend(["--domain", &d, "--namespace", ns]);
            args.extend(peer_stream_args(&file_s, "2000", &until));
            let got = stream_through_peer(&args).await;
            (got, node.stop().await)
        });
        if report.measurements < seq.len() as u64 && attempt == 0 {
            eprintln!(
                "DDS lost {} of {} measurements on the way in; once more",
                seq.len() as u64 - report.measurements,
                seq.len()
            );
            continue;
        }
        let _ = std::fs::remove_file(&file);
        check_report(&report, seq.len(), 0);
        check_run(&seq, &mut got, true, true);
        check_windows(Plant::ReducedOrder, &run, &got.windows);
        assert_eq!(got.boundaries.len(), offline().0.entries.len());
        return;
    }
}

/// PyPI cyclonedds does the same over DDS, inside the private namespace.
#[test]
fn dds_cyclonedds_peer_through_the_node() {
    let _machine = shared_machine();
    if !in_private_netns("dds_cyclonedds_peer_through_the_node") {
        return;
    }
    dds_stream_through_the_node(&["dds-stream"], "/bench", [11, 12], "dds");
}

/// A ROS 2 user's view: `msgs/` built with colcon against the Jazzy wheels
/// (`launch-scripts/build-msgs.sh`), and rclpy streaming the paper scenario
/// into the real node with the generated `tlroa_msgs.msg` classes and
/// decoding its margins, windows and boundaries with them.
#[test]
fn colcon_built_msgs_through_the_node_with_rclpy() {
    let _machine = shared_machine();
    let overlay = msgs_overlay().display().to_string();
    if !in_private_netns("colcon_built_msgs_through_the_node_with_rclpy") {
        return;
    }
    dds_stream_through_the_node(
        &["rclpy-stream", "--overlay", &overlay],
        "/lab",
        [13, 14],
        "rclpy",
    );
}

/// rclpy (Fast DDS) sees the real node and its four topics with their
/// `tlroa_msgs/msg/...` types in the ROS graph.
#[test]
fn rclpy_sees_the_running_node() {
    let _machine = shared_machine();
    if !in_private_netns("rclpy_sees_the_running_node") {
        return;
    }
    let domain = 13u16;
    let report = runtime().block_on(async {
        let node = RunningNode::start(dds_node("/", domain)).await;
        tokio::task::block_in_place(|| common::rclpy_sees_the_monitor(domain));
        node.stop().await
    });
    assert_eq!(report.transport.outbound_failed, 0);
}

/// The bench → monitor path of `tlroa demo`, Rust only: `Feed` publishes the
/// averaged plant's stream over Zenoh on loopback, the real node assesses
/// it, a Rust Zenoh subscriber decodes what it publishes.
/// A table whose last ramp rate is still being traced is served as it
/// stands (that ramp rate not known), then whole: the node says so in
/// that order and counts it (`partial_table_after` 0: every partial table
/// goes out; `paper-eq19` at 28.4 and 2 kA/s takes 10 ms and 0.7 s per
/// ramp rate in release, so the first is done long before the second).
#[test]
fn a_table_is_served_in_part_while_a_ramp_rate_is_computed() {
    let _machine = shared_machine();
    let mut settings = Settings::preset("paper-eq19").unwrap();
    settings.ramp_ka_per_s = vec![28.4, 2.0];
    let opts = NodeOptions {
        settings,
        monitor: MonitorConfig::default(),
        farm: None,
        transport: zenoh_node(free_port()),
        cache_dir: None,
        observer_queue: 1 << 10,
        partial_table_after: Duration::ZERO,
    };
    let (whole, seen, report) = runtime().block_on(async {
        let (line_tx, mut lines) = mpsc::unbounded_channel::<String>();
        let status = move |l: &str| {
            let _ = line_tx.send(l.to_string());
        };
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(node::run(opts, None, status, async move {
            let _ = stopped.await;
        }));
        let mut seen = Vec::new();
        let whole = tokio::time::timeout(Duration::from_secs(180), async {
            while let Some(l) = lines.recv().await {
                let done = l.contains("TLRoA table ready");
                seen.push(l);
                if done {
                    return true;
                }
            }
            false
        })
        .await;
        let _ = stop.send(());
        let report = tokio::time::timeout(Duration::from_secs(60), task)
            .await
            .expect("the node stops within 60 s")
            .expect("node task")
            .expect("node::run");
        (whole, seen, report)
    });
    assert_eq!(whole, Ok(true), "{seen:#?}");
    let at = |what: &str| seen.iter().position(|l| l.contains(what));
    let partly = at("partly ready").unwrap_or_else(|| panic!("{seen:#?}"));
    assert!(
        seen[partly].contains("NOT KNOWN: TLRoA still being computed"),
        "{}",
        seen[partly]
    );
    assert!(partly < at("TLRoA table ready").unwrap());
    assert_eq!((report.tables_partial, report.tables_computed), (1, 1));
}

#[test]
fn bench_feed_through_the_node_over_zenoh() {
    let _machine = shared_machine();
    let run = with_truth(Plant::Averaged);
    let seq: Vec<ConverterMeasurement> = run.iter().map(|(m, _)| m.clone()).collect();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let until = until_stamp(&seq);
    let client = Config::zenoh_only(vec![], vec![endpoint]);
    let got: Arc<Mutex<Collected>> = Arc::default();
    // The newest margin's stamp [s, f64 bits], kept by the subscriber so the
    // pacing loop does not hold its lock (a subscriber slowed by that made
    // the node drop margins, counted).
    let newest_bits = Arc::new(std::sync::atomic::AtomicU64::new(0f64.to_bits()));
    let report = runtime().block_on(async {
        let node = RunningNode::start(zenoh_node(port)).await;
        let mut feed = Feed::open(&client).await.expect("feed");
        let session = zenoh::open(transport::zenoh::session_config(&client).expect("config"))
            .await
            .expect("zenoh session");
        let sink = Arc::clone(&got);
        let newest = Arc::clone(&newest_bits);
        let _margins = session
            .declare_subscriber(transport::zenoh::stability_margin_key(CONVERTER))
            .callback(move |s| {
                let m = wire::decode::<StabilityMargin>(&s.payload().to_bytes()).expect("margin");
                let t = m.stamp.as_secs_f64();
                newest.fetch_max(t.to_bits(), std::sync::atomic::Ordering::Relaxed);
                sink.lock().unwrap().margins.push(m);
            })
            .await
            .expect("subscriber");
        let sink = Arc::clone(&got);
        let _windows = session
            .declare_subscriber(transport::zenoh::clearing_windows_key(CONVERTER))
            .callback(move |s| {
                let w = wire::decode::<ClearingWindows>(&s.payload().to_bytes()).expect("windows");
                sink.lock().unwrap().windows.push(w);
            })
            .await
            .expect("subscriber");
        // Connected: a probe publisher on the measurement key matches the
        // node's subscriber (never put; the feed's session connected first).
        let probe = session
            .declare_publisher(transport::zenoh::measurement_key(CONVERTER))
            .await
            .expect("probe");
        let t_match = tokio::time::Instant::now() + Duration::from_secs(30);
        while !probe.matching_status().await.is_ok_and(|s| s.matching()) {
            assert!(tokio::time::Instant::now() < t_match, "no Zenoh match");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        drop(probe);
        tokio::time::sleep(Duration::from_millis(300)).await;

        // Stamps are positive: their f64 bits order as the values do.
        let latest = || {
            f64::from_bits(newest_bits.load(std::sync::atomic::Ordering::Relaxed))
                .max(seq[0].stamp.as_secs_f64() - 1e-9)
        };
        let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
        let mut newest = latest();
        for m in &seq {
            let t = m.stamp.as_secs_f64();
            while t - newest > WINDOW_S {
                assert!(
                    tokio::time::Instant::now() < deadline,
                    "stalled at {t} s: newest margin {newest} s"
                );
                tokio::time::sleep(Duration::from_millis(1)).await;
                newest = latest();
            }
            feed.send(m).await.expect("feed send");
        }
        while latest() < until {
            assert!(
                tokio::time::Instant::now() < deadline,
                "last margin missing"
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        feed.close().await;
        let report = node.stop().await;
        let _ = session.close().await;
        report
    });
    check_report(&report, seq.len(), 4);
    let mut got = std::mem::take(&mut *got.lock().unwrap());
    eprintln!(
        "averaged plant: {} margins, {} windows",
        got.margins.len(),
        got.windows.len()
    );
    check_run(&seq, &mut got, true, false);
    check_windows(Plant::Averaged, &run, &got.windows);
}

/// CPU-hog processes (a busy loop each), ended when dropped.
struct CpuHog(Vec<std::process::Child>);

impl CpuHog {
    fn on_every_core() -> CpuHog {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        CpuHog(
            (0..n)
                .map(|_| {
                    std::process::Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .spawn()
                        .expect("sh")
                })
                .collect(),
        )
    }
}

impl Drop for CpuHog {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A logger that takes 1 ms per measurement (a tenth of the stream's rate).
struct SlowObserver;

impl tlroa::monitor::Observer for SlowObserver {
    fn measurement(&mut self, _m: &ConverterMeasurement, _out: &tlroa::monitor::Output) {
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Nothing on the margin path waits: with a busy loop on every core
/// (processes started and ended here), a logger that takes 1 ms per
/// measurement and a Zenoh subscriber that sleeps 1 ms in its callback,
/// the node still keeps up with the 10 kHz stream in real time and a
/// normal subscriber gets every margin of the fault; what the slow ones
/// could not take is dropped for them only, and counted. The residence
/// percentiles are printed (a loaded machine: no bound but a generous one).
#[test]
fn the_margin_path_never_waits() {
    let _machine = MACHINE.write().unwrap_or_else(|p| p.into_inner());
    let run = with_truth(Plant::ReducedOrder);
    let seq: Vec<ConverterMeasurement> = run.iter().map(|(m, _)| m.clone()).collect();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let client = Config::zenoh_only(vec![], vec![endpoint]);
    let fast: Arc<Mutex<Vec<StabilityMargin>>> = Arc::default();
    let slow_got = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (report, wall) = runtime().block_on(async {
        let node =
            RunningNode::start_with(zenoh_node(port), Some(Box::new(SlowObserver)), 1024).await;
        let open = || async {
            zenoh::open(transport::zenoh::session_config(&client).expect("config"))
                .await
                .expect("zenoh session")
        };
        let (fast_session, slow_session) = (open().await, open().await);
        let sink = Arc::clone(&fast);
        let _fast = fast_session
            .declare_subscriber(transport::zenoh::stability_margin_key(CONVERTER))
            .callback(move |s| {
                let m = wire::decode::<StabilityMargin>(&s.payload().to_bytes()).expect("margin");
                sink.lock().unwrap().push(m);
            })
            .await
            .expect("subscriber");
        let counter = Arc::clone(&slow_got);
        let _slow = slow_session
            .declare_subscriber(transport::zenoh::stability_margin_key(CONVERTER))
            .callback(move |_| {
                std::thread::sleep(Duration::from_millis(1));
                counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
            .await
            .expect("subscriber");
        let mut feed = Feed::open(&client).await.expect("feed");
        let alone = feed
            .wait_for_subscribers(CONVERTER, Duration::from_secs(30))
            .await
            .expect("wait");
        assert!(alone.is_empty(), "no match on {alone:?}");
        tokio::time::sleep(Duration::from_millis(300)).await;
        let hog = CpuHog::on_every_core();
        // In real time, ten samples per millisecond.
        let t0 = tokio::time::Instant::now();
        let s0 = seq[0].stamp.as_secs_f64();
        for (k, m) in seq.iter().enumerate() {
            if k % 10 == 0 {
                let at = Duration::from_secs_f64(m.stamp.as_secs_f64() - s0);
                tokio::time::sleep_until(t0 + at).await;
            }
            feed.send(m).await.expect("feed send");
        }
        let sent_in = t0.elapsed();
        // Every margin of the fault at the fast subscriber, soon.
        let last_fault = seq
            .iter()
            .rev()
            .find(|m| (INCEPTION_S..CLEARING_S).contains(&m.stamp.as_secs_f64()))
            .unwrap()
            .stamp;
        let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
        while !fast.lock().unwrap().iter().any(|m| m.stamp >= last_fault) {
            assert!(tokio::time::Instant::now() < deadline, "fault margins late");
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        let caught_up = t0.elapsed();
        drop(hog);
        tokio::time::sleep(Duration::from_millis(300)).await;
        feed.close().await;
        let report = node.stop().await;
        let _ = fast_session.close().await;
        let _ = slow_session.close().await;
        (report, (sent_in, caught_up))
    });
    let r = &report;
    eprintln!("node report: {r:?}");
    let stream_s = seq.last().unwrap().stamp.as_secs_f64() - seq[0].stamp.as_secs_f64();
    eprintln!(
        "under a CPU hog on every core, a 1-ms logger and a 1-ms subscriber: stream of {stream_s:.2} s sent in {:.2} s, the fault's last margin at the fast subscriber {:.2} s after the start; residence p50 {} µs, p99 {} µs, max {} µs; observer dropped {}, the slow subscriber got {} and lost {} margins (Zenoh counted), the fast one got {}",
        wall.0.as_secs_f64(),
        wall.1.as_secs_f64(),
        r.residence.p50_us,
        r.residence.p99_us,
        r.residence.max_us,
        r.observer_dropped,
        slow_got.load(std::sync::atomic::Ordering::Relaxed),
        r.transport.outbound_lost[0][0],
        fast.lock().unwrap().len()
    );
    assert_eq!(r.measurements, seq.len() as u64);
    assert_eq!(r.monitor.accepted, seq.len() as u64);
    // The node kept up: the stream went out in (about) real time, and the
    // fault's margins were all out well before the stream ended (a node
    // that waited for the 1-ms logger would take ten times the stream).
    assert!(wall.0.as_secs_f64() < stream_s + 5.0, "{wall:?}");
    assert!(wall.1.as_secs_f64() < stream_s + 5.0, "{wall:?}");
    // The fast subscriber has every margin of the fault phase.
    let fast = fast.lock().unwrap();
    let fault_margins = fast
        .iter()
        .filter(|m| m.phase() == Some(Phase::Fault))
        .count();
    let in_fault = seq
        .iter()
        .filter(|m| (INCEPTION_S + 0.003..CLEARING_S).contains(&m.stamp.as_secs_f64()))
        .count();
    assert!(fault_margins >= in_fault, "{fault_margins} of {in_fault}");
    // The slow ones lost what they could not take, counted.
    assert!(r.observer_dropped > 0, "{r:?}");
    // The fast subscriber lost nothing of what the node published (what
    // Zenoh or the node's queue dropped, for the slow one, is counted).
    let published = r.margins_published + r.stale_margins;
    assert!(
        fast.len() as u64 + r.transport.outbound_lost[0][0] >= published,
        "fast {} + lost {} of {published}",
        fast.len(),
        r.transport.outbound_lost[0][0]
    );
    assert_eq!(
        r.transport.outbound_lost[0][1], 0,
        "windows are never dropped"
    );
    assert!(r.residence.p99_us < 100_000.0, "{r:?}");
}

//! The transports against real peers: PyPI `eclipse-zenoh`, `cyclonedds` and
//! `rclpy` (Fast DDS), run as subprocesses from `tests/peers/peer.py` with the
//! venv of `launch-scripts/setup-python.sh` (or `$TLROA_PYTHON`).
//!
//! Network: Zenoh tests use explicit `tcp/127.0.0.1:PORT` endpoints (a
//! distinct port per test) with multicast and gossip scouting off on both
//! sides. Each DDS test re-executes itself (this test binary, filtered to that
//! one test) inside `launch-scripts/netns-run.sh`, a private network
//! namespace with only `lo`, so DDS multicast discovery never leaves it.
//!
//! The Rust side stands in for the monitor: it echoes what it receives into
//! checks and publishes fixed messages. With a real monitor node, the same
//! `transport::start` / `Publisher::publish` calls are what it makes.

#![cfg(any(feature = "zenoh", feature = "ros2"))]

use std::{
    io::{BufRead, BufReader},
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    sync::OnceLock,
    time::{Duration, Instant},
};

use serde_json::Value;
use tlroa::{
    transport::{self, Config, Inbound, Outbound},
    wire::{
        ClearingWindows, ConverterMeasurement, Message, RampMargin, StabilityMargin, Time,
        TlroaBoundary,
    },
};
use tokio::sync::mpsc;

const CONVERTER: &str = "wt1";

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The peers' interpreter: `$TLROA_PYTHON`, else the venv that
/// `setup-python.sh` makes (idempotent, quiet when already installed).
fn python() -> &'static PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        if let Some(p) = std::env::var_os("TLROA_PYTHON") {
            return PathBuf::from(p);
        }
        let out = Command::new("bash")
            .arg(repo().join("launch-scripts/setup-python.sh"))
            .stderr(Stdio::inherit())
            .output()
            .expect("run launch-scripts/setup-python.sh");
        assert!(out.status.success(), "setup-python.sh failed");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let venv = stdout
            .lines()
            .last()
            .expect("setup-python.sh prints the venv path");
        PathBuf::from(venv.trim()).join("bin/python")
    })
}

/// A running `peer.py`; its stdout JSON events arrive on `events`.
struct Peer {
    child: Child,
    events: mpsc::UnboundedReceiver<Value>,
}

impl Peer {
    fn spawn(args: &[&str]) -> Peer {
        let mut child = Command::new(python())
            .arg(repo().join("tests/peers/peer.py"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn peer.py");
        let stdout = child.stdout.take().expect("peer stdout");
        let (tx, events) = mpsc::unbounded_channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                match serde_json::from_str::<Value>(&line) {
                    Ok(v) => {
                        let _ = tx.send(v);
                    }
                    Err(_) => eprintln!("peer: {line}"),
                }
            }
        });
        Peer { child, events }
    }

    fn wait(&mut self, timeout: Duration) -> Option<i32> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

fn margin() -> StabilityMargin {
    StabilityMargin {
        stamp: Time::from_secs_f64(1000.25),
        converter_id: CONVERTER.into(),
        phase: StabilityMargin::PHASE_FAULT,
        fault_elapsed: 0.085,
        delta: 1.2,
        omega: -4.5,
        recommended_ramp_rate: f64::NAN,
        ramps: vec![
            RampMargin {
                ramp_rate: 10.0,
                stable_if_cleared_now: true,
                boundary_distance: 0.125,
                time_to_window_close: 0.04,
                time_to_next_window: f64::NAN,
            },
            RampMargin {
                ramp_rate: 20.0,
                stable_if_cleared_now: false,
                boundary_distance: -0.5,
                time_to_window_close: f64::NAN,
                time_to_next_window: 0.3,
            },
        ],
    }
}

fn windows() -> ClearingWindows {
    ClearingWindows {
        stamp: Time::from_secs_f64(1000.25),
        converter_id: CONVERTER.into(),
        fault_inception: Time::from_secs_f64(1000.165),
        horizon: 2.0,
        ramp_rate: 10.0,
        window_start: vec![0.0, 0.4],
        window_end: vec![0.125, 0.55],
    }
}

fn boundary(ramp_rate: f64) -> TlroaBoundary {
    TlroaBoundary {
        converter_id: CONVERTER.into(),
        ramp_rate,
        settle_time: 1.5,
        level: 0.75,
        delta: vec![0.0, 1.0, 0.0, -1.0],
        omega: vec![2.0, 0.0, -2.0, 0.0 + ramp_rate * 1e-3],
    }
}

fn fixtures() -> Vec<Outbound> {
    vec![
        Outbound::Margin(margin()),
        Outbound::Windows(windows()),
        Outbound::Boundary(boundary(10.0)),
        Outbound::Boundary(boundary(20.0)),
    ]
}

fn json<T: serde::Serialize>(v: &T) -> Value {
    serde_json::to_value(v).expect("to json")
}

/// What one exchange produced, for the checks.
#[derive(Default)]
struct Exchange {
    measurements: Vec<ConverterMeasurement>,
    undecodable: Vec<(&'static str, String)>,
    events: Vec<Value>,
    exit: Option<i32>,
}

impl Exchange {
    fn of(&self, event: &str) -> impl Iterator<Item = &Value> {
        let event = event.to_owned();
        self.events.iter().filter(move |e| e["event"] == *event)
    }
}

/// Runs the transport against `peers[0]` (plus helpers): republishes the
/// fixtures every 300 ms from the first measurement on, until the main peer
/// is done.
async fn exchange(config: Config, mut peers: Vec<Peer>, budget: Duration) -> Exchange {
    let (tx, mut rx) = mpsc::channel(4096);
    let publisher = transport::start(&config, tx)
        .await
        .expect("start transport");
    let mut ex = Exchange::default();
    let deadline = tokio::time::Instant::now() + budget;
    let mut tick = tokio::time::interval(Duration::from_millis(300));
    let mut publishing = false;
    loop {
        tokio::select! {
            inbound = rx.recv() => match inbound {
                Some(Inbound::Measurement(m)) => {
                    publishing = true;
                    ex.measurements.push(m);
                }
                Some(Inbound::Undecodable { transport, error }) => ex.undecodable.push((transport, error)),
                None => break,
            },
            ev = peers[0].events.recv() => match ev {
                Some(ev) => {
                    let done = ev["event"] == "done";
                    ex.events.push(ev);
                    if done {
                        break;
                    }
                }
                None => break,
            },
            _ = tick.tick() => {
                if publishing {
                    for f in fixtures() {
                        publisher.publish(f);
                    }
                }
            }
            _ = tokio::time::sleep_until(deadline) => break,
        }
    }
    ex.exit = tokio::task::block_in_place(|| peers[0].wait(Duration::from_secs(10)));
    // Drain what is still queued (e.g. late undecodable payloads).
    while let Ok(m) = rx.try_recv() {
        match m {
            Inbound::Measurement(m) => ex.measurements.push(m),
            Inbound::Undecodable { transport, error } => ex.undecodable.push((transport, error)),
        }
    }
    assert_eq!(
        publisher.stats().outbound_dropped,
        0,
        "{:?}",
        publisher.stats()
    );
    publisher.close().await;
    drop(peers);
    ex
}

/// Every measurement the Rust side decoded is one the peer sent, field by
/// field; the peer decoded every fixture field by field.
fn check_common(ex: &Exchange) {
    eprintln!(
        "exchange: {} measurements in, {} undecodable, {} peer events ({} received), peer exit {:?}",
        ex.measurements.len(),
        ex.undecodable.len(),
        ex.events.len(),
        ex.of("received").count(),
        ex.exit
    );
    if let Some((t, e)) = ex.undecodable.first() {
        eprintln!("first undecodable ({t}): {e}");
    }
    assert_eq!(ex.exit, Some(0), "peer failed; events: {:#?}", ex.events);
    let sent: Vec<&Value> = ex.of("sent").map(|e| &e["value"]).collect::<Vec<_>>();
    assert!(!ex.measurements.is_empty(), "no measurement arrived");
    for m in &ex.measurements {
        let v = json(m);
        assert!(sent.contains(&&v), "received {v} was never sent");
    }
    let received = |ty: &str| -> Vec<Value> {
        ex.of("received")
            .filter(|e| e["type"] == ty)
            .map(|e| e["value"].clone())
            .collect()
    };
    for f in fixtures() {
        let (ty, want) = match &f {
            Outbound::Margin(m) => (StabilityMargin::NAME, json(m)),
            Outbound::Windows(w) => (ClearingWindows::NAME, json(w)),
            Outbound::Boundary(b) => (TlroaBoundary::NAME, json(b)),
        };
        let got = received(ty);
        assert!(
            got.contains(&want),
            "peer never decoded {ty} {want}; it got {got:#?}"
        );
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime")
}

#[cfg(feature = "zenoh")]
fn zenoh_only(port: u16) -> Config {
    Config {
        zenoh: true,
        zenoh_listen: vec![format!("tcp/127.0.0.1:{port}")],
        zenoh_connect: vec![],
        dds: false,
        ..Config::default()
    }
}

#[cfg(feature = "zenoh")]
#[test]
fn zenoh_python_peer_round_trip() {
    let port = 27447;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let ex = runtime().block_on(async {
        let peer = Peer::spawn(&[
            "zenoh",
            "--endpoint",
            &endpoint,
            "--converter",
            CONVERTER,
            "--boundaries",
            "2",
            "--query-ramp",
            "20",
        ]);
        exchange(zenoh_only(port), vec![peer], Duration::from_secs(60)).await
    });
    check_common(&ex);

    // Keys carry the converter id.
    for e in ex.of("received") {
        let key = e["key"].as_str().unwrap_or_default();
        assert!(key.starts_with("tlroa/wt1/"), "key {key}");
    }
    // Garbage on the measurement key: Undecodable, never a panic.
    let garbage = ex.of("sent_garbage").count();
    assert!(garbage >= 3, "peer sent {garbage} garbage payloads");
    assert_eq!(ex.undecodable.len(), garbage, "{:?}", ex.undecodable);
    assert!(
        ex.undecodable.iter().all(|(t, _)| *t == "zenoh"),
        "undecodable: {:?}",
        ex.undecodable
    );
    // The boundary queryable: all ramp rates, or the one asked for.
    let queries: Vec<&Value> = ex.of("query").collect();
    assert_eq!(queries.len(), 2, "{queries:#?}");
    let mut all = queries[0]["values"].as_array().cloned().unwrap_or_default();
    all.sort_by(|a, b| {
        a["ramp_rate"]
            .as_f64()
            .partial_cmp(&b["ramp_rate"].as_f64())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    assert_eq!(all, vec![json(&boundary(10.0)), json(&boundary(20.0))]);
    assert_eq!(
        queries[1]["values"].as_array().cloned().unwrap_or_default(),
        vec![json(&boundary(20.0))]
    );
}

/// Runs the calling test's body in a private network namespace: outside one,
/// re-executes this test binary (only `name`) under `netns-run.sh` and
/// returns false; inside (`TLROA_NETNS=1`) returns true.
#[cfg(feature = "ros2")]
fn in_private_netns(name: &str) -> bool {
    if std::env::var("TLROA_NETNS").as_deref() == Ok("1") {
        return true;
    }
    let _ = python(); // set up the venv outside, where the registry is reachable
    let exe = std::env::current_exe().expect("test binary");
    let mut cmd = Command::new(repo().join("launch-scripts/netns-run.sh"));
    cmd.arg(exe)
        .args([name, "--exact", "--nocapture", "--test-threads=1"])
        .env("TLROA_PYTHON", python());
    let status = cmd
        .status()
        .expect("run netns-run.sh (needs root for unshare -n)");
    assert!(
        status.success(),
        "{name} failed inside the network namespace"
    );
    false
}

#[cfg(feature = "ros2")]
fn dds_only(namespace: &str, domain: u16) -> Config {
    Config {
        zenoh: false,
        dds: true,
        ros_namespace: namespace.into(),
        ros_domain_id: domain,
        dds_loopback_only: true,
        ..Config::default()
    }
}

#[cfg(feature = "ros2")]
#[test]
fn dds_cyclonedds_peer_round_trip() {
    if !in_private_netns("dds_cyclonedds_peer_round_trip") {
        return;
    }
    let (ns, domain) = ("/lab", 7u16);
    let ex = runtime().block_on(async {
        let d = domain.to_string();
        let peer = Peer::spawn(&[
            "dds",
            "--domain",
            &d,
            "--namespace",
            ns,
            "--boundaries",
            "2",
            "--timeout",
            "40",
        ]);
        let garbage = Peer::spawn(&[
            "dds-garbage",
            "--domain",
            &d,
            "--namespace",
            ns,
            "--timeout",
            "15",
        ]);
        exchange(
            dds_only(ns, domain),
            vec![peer, garbage],
            Duration::from_secs(60),
        )
        .await
    });
    check_common(&ex);
    // Late joiner got both boundaries from the transient-local history.
    let late: Vec<Value> = ex.of("late").map(|e| e["value"].clone()).collect();
    for r in [10.0, 20.0] {
        assert!(
            late.contains(&json(&boundary(r))),
            "late joiner lacks {r}: {late:#?}"
        );
    }
    assert!(
        ex.undecodable.iter().any(|(t, _)| *t == "ros2"),
        "the short struct from dds-garbage was not reported: {:?}",
        ex.undecodable
    );
}

#[cfg(feature = "ros2")]
#[test]
fn rclpy_sees_node_and_topic_types() {
    if !in_private_netns("rclpy_sees_node_and_topic_types") {
        return;
    }
    let domain = 9u16;
    let config = dds_only("/", domain);
    let topic = |base: &str, ty: String| format!("/tlroa/{base}={ty}");
    let expect = [
        topic("measurement", ConverterMeasurement::ros_type()),
        topic("stability_margin", StabilityMargin::ros_type()),
        topic("clearing_windows", ClearingWindows::ros_type()),
        topic("boundary", TlroaBoundary::ros_type()),
    ];
    let (code, events) = runtime().block_on(async {
        let (tx, _rx) = mpsc::channel(64);
        let publisher = transport::start(&config, tx)
            .await
            .expect("start transport");
        let d = domain.to_string();
        let mut args = vec![
            "rclpy-graph",
            "--domain",
            &d,
            "--expect-node",
            "/tlroa_monitor",
        ];
        for e in &expect {
            args.extend(["--expect-topic", e.as_str()]);
        }
        let mut peer = Peer::spawn(&args);
        let code = tokio::task::block_in_place(|| peer.wait(Duration::from_secs(60)));
        let mut events = vec![];
        while let Ok(e) = peer.events.try_recv() {
            events.push(e);
        }
        publisher.close().await;
        (code, events)
    });
    assert_eq!(
        code,
        Some(0),
        "rclpy did not see the node/topics: {events:#?}"
    );
    let graph = events
        .iter()
        .find(|e| e["event"] == "graph")
        .expect("graph event");
    eprintln!("rclpy graph: {graph}");
    let nodes = graph["nodes"].as_array().cloned().unwrap_or_default();
    assert!(nodes.contains(&Value::from("/tlroa_monitor")), "{nodes:?}");
}

/// ROS 2's own `.msg` parser (rosidl_adapter, from the rclpy wheels) reads
/// `msgs/msg/*.msg` exactly as `wire::Message` describes the Rust types.
#[test]
fn rosidl_parser_agrees_with_wire() {
    let mut peer = Peer::spawn(&["msg-spec"]);
    assert_eq!(
        peer.wait(Duration::from_secs(60)),
        Some(0),
        "peer.py msg-spec failed"
    );
    let mut spec = None;
    while let Ok(e) = peer.events.try_recv() {
        if e["event"] == "msg_spec" {
            spec = Some(e["specs"].clone());
        }
    }
    let spec = spec.expect("msg_spec event");
    fn rust<M: Message>() -> (String, Value) {
        let fields: Vec<Value> = M::FIELDS
            .iter()
            .map(|(n, t)| serde_json::json!([n, t]))
            .collect();
        let consts: Vec<Value> = M::CONSTANTS
            .iter()
            .map(|(n, t, v)| serde_json::json!([n, t, v]))
            .collect();
        (
            M::NAME.to_string(),
            serde_json::json!({"fields": fields, "constants": consts}),
        )
    }
    let want: serde_json::Map<String, Value> = [
        rust::<ConverterMeasurement>(),
        rust::<RampMargin>(),
        rust::<StabilityMargin>(),
        rust::<ClearingWindows>(),
        rust::<TlroaBoundary>(),
    ]
    .into_iter()
    .collect();
    assert_eq!(spec, Value::Object(want));
}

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

mod common;

use std::time::Duration;

#[cfg(feature = "ros2")]
use common::in_private_netns;
use common::{runtime, Peer};
use serde_json::Value;
use tlroa::{
    transport::{self, Config, Inbound, Outbound},
    wire::{
        ClearingWindows, ConverterMeasurement, ConverterSummary, FarmSummary, Message, RampMargin,
        StabilityMargin, Time, TlroaBoundary,
    },
};
use tokio::sync::mpsc;

const CONVERTER: &str = "wt1";

fn margin() -> StabilityMargin {
    StabilityMargin {
        stamp: Time::from_secs_f64(1000.25),
        converter_id: CONVERTER.into(),
        phase: StabilityMargin::PHASE_FAULT,
        data_status: StabilityMargin::DATA_UNTRUSTED,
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
        Outbound::Summary(summary()),
    ]
}

fn summary() -> FarmSummary {
    FarmSummary {
        stamp: Time::from_secs_f64(1000.25),
        in_fault: 1,
        lost_sync: 0,
        stale: 1,
        not_known: 0,
        converters: vec![
            ConverterSummary {
                converter_id: CONVERTER.into(),
                phase: 1,
                data_status: 0,
                min_boundary_distance: 0.125,
                stable_if_cleared_now: vec![true, false],
                ramp_rates: vec![10.0, 20.0],
                recommended_ramp_rate: 10.0,
                time_to_next_change: 0.0625,
            },
            ConverterSummary {
                converter_id: "wt2".into(),
                phase: 0,
                data_status: 1,
                min_boundary_distance: f64::NAN,
                stable_if_cleared_now: vec![false, false],
                ramp_rates: vec![10.0, 20.0],
                recommended_ramp_rate: f64::NAN,
                time_to_next_change: f64::NAN,
            },
        ],
    }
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
            Outbound::Summary(f) => (FarmSummary::NAME, json(f)),
        };
        let got = received(ty);
        assert!(
            got.contains(&want),
            "peer never decoded {ty} {want}; it got {got:#?}"
        );
    }
}

#[cfg(feature = "zenoh")]
fn zenoh_only(port: u16) -> Config {
    Config::zenoh_only(vec![format!("tcp/127.0.0.1:{port}")], vec![])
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

    // Keys carry the converter id; the farm summary is the monitor's.
    for e in ex.of("received") {
        let key = e["key"].as_str().unwrap_or_default();
        if e["type"] == FarmSummary::NAME {
            assert_eq!(key, "tlroa/farm_summary");
        } else {
            assert!(key.starts_with("tlroa/wt1/"), "key {key}");
        }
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
    runtime().block_on(async {
        let (tx, _rx) = mpsc::channel(64);
        let publisher = transport::start(&config, tx)
            .await
            .expect("start transport");
        tokio::task::block_in_place(|| common::rclpy_sees_the_monitor(domain));
        publisher.close().await;
    });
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
        rust::<ConverterSummary>(),
        rust::<FarmSummary>(),
    ]
    .into_iter()
    .collect();
    assert_eq!(spec, Value::Object(want));
}

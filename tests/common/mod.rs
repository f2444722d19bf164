//! Helpers shared by the tests that run real Python peers
//! (`tests/transport.rs`, `tests/node.rs`): the venv's interpreter, a peer
//! subprocess whose JSON lines arrive on a channel, the tokio runtime, and
//! the re-exec into a private network namespace for DDS.

// Each test crate uses a different subset.
#![allow(dead_code)]

pub mod farm_sets;

use std::{
    io::{BufRead, BufReader},
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    sync::OnceLock,
    time::{Duration, Instant},
};

use serde_json::Value;
use tokio::sync::mpsc;

pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The peers' interpreter: `$TLROA_PYTHON`, else the venv that
/// `setup-python.sh` makes (idempotent, quiet when already installed).
pub fn python() -> &'static PathBuf {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        if let Some(p) = std::env::var_os("TLROA_PYTHON") {
            return PathBuf::from(p);
        }
        PathBuf::from(last_line_of("setup-python.sh")).join("bin/python")
    })
}

/// Runs `launch-scripts/<script>` and returns the path it prints last.
fn last_line_of(script: &str) -> String {
    let out = Command::new("bash")
        .arg(repo().join("launch-scripts").join(script))
        .stderr(Stdio::inherit())
        .output()
        .unwrap_or_else(|e| panic!("run launch-scripts/{script}: {e}"));
    assert!(out.status.success(), "{script} failed");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last();
    last.unwrap_or_else(|| panic!("{script} printed nothing"))
        .trim()
        .to_string()
}

/// The colcon install prefix of `msgs/` (`launch-scripts/build-msgs.sh`:
/// idempotent; needs the registry only the first time, so call it outside the
/// network namespace first).
pub fn msgs_overlay() -> &'static PathBuf {
    static OVERLAY: OnceLock<PathBuf> = OnceLock::new();
    OVERLAY.get_or_init(|| PathBuf::from(last_line_of("build-msgs.sh")))
}

/// The Zenoh router, zenohd 1.10.2: `$TLROA_ZENOHD`, else what
/// `launch-scripts/setup-zenohd.sh` installs (idempotent: the cached binary
/// once it is there; needs the registry only the first time, so call it
/// outside the network namespace first).
pub fn zenohd() -> &'static PathBuf {
    static ZENOHD: OnceLock<PathBuf> = OnceLock::new();
    ZENOHD.get_or_init(|| {
        if let Some(p) = std::env::var_os("TLROA_ZENOHD") {
            return PathBuf::from(p);
        }
        PathBuf::from(last_line_of("setup-zenohd.sh"))
    })
}

/// A running `peer.py`; its stdout JSON events arrive on `events`.
pub struct Peer {
    pub child: Child,
    pub events: mpsc::UnboundedReceiver<Value>,
}

impl Peer {
    pub fn spawn(args: &[&str]) -> Peer {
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

    /// The exit code, or `None` if the peer is still running after `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Option<i32> {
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

/// Two workers, as the binary runs: the DDS and Zenoh backends want a
/// multi-thread runtime.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime")
}

/// A loopback TCP port that was free a moment ago (for Zenoh endpoints that
/// do not collide with other tests running at the same time).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("bind 127.0.0.1:0")
        .port()
}

/// Runs the calling test's body in a private network namespace: outside one,
/// re-executes this test binary (only `name`) under `netns-run.sh` and
/// returns false; inside (`TLROA_NETNS=1`) returns true.
#[cfg(any(feature = "ros2", feature = "zenoh"))]
pub fn in_private_netns(name: &str) -> bool {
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

/// Runs the rclpy graph probe on `domain` against a running monitor node and
/// checks that it saw the node `/tlroa_monitor` and its four topics with their
/// `tlroa_msgs/msg/...` types; returns the graph. Blocks: call it with
/// `block_in_place` from async code.
pub fn rclpy_sees_the_monitor(domain: u16) -> Value {
    use tlroa::wire::{
        ClearingWindows, ConverterMeasurement, Message, StabilityMargin, TlroaBoundary,
    };
    let topic = |base: &str, ty: String| format!("/tlroa/{base}={ty}");
    let expect = [
        topic("measurement", ConverterMeasurement::ros_type()),
        topic("stability_margin", StabilityMargin::ros_type()),
        topic("clearing_windows", ClearingWindows::ros_type()),
        topic("boundary", TlroaBoundary::ros_type()),
    ];
    let d = domain.to_string();
    let mut args = vec![
        "rclpy-graph",
        "--domain",
        &d,
        "--timeout",
        "90",
        "--expect-node",
        "/tlroa_monitor",
    ];
    for e in &expect {
        args.extend(["--expect-topic", e.as_str()]);
    }
    let mut peer = Peer::spawn(&args);
    let code = peer.wait(Duration::from_secs(120));
    let mut events = vec![];
    while let Ok(e) = peer.events.try_recv() {
        events.push(e);
    }
    assert_eq!(
        code,
        Some(0),
        "rclpy did not see the node/topics: {events:#?}"
    );
    let graph = events
        .iter()
        .find(|e| e["event"] == "graph")
        .expect("graph event")
        .clone();
    eprintln!("rclpy graph: {graph}");
    let nodes = graph["nodes"].as_array().cloned().unwrap_or_default();
    assert!(nodes.contains(&Value::from("/tlroa_monitor")), "{nodes:?}");
    for e in &expect {
        let (name, ty) = e.split_once('=').expect("NAME=TYPE");
        let types = graph["topics"][name]
            .as_array()
            .cloned()
            .unwrap_or_default();
        assert!(types.contains(&Value::from(ty)), "{name}: {types:?}");
    }
    graph
}

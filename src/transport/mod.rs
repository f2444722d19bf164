//! Transports (features `zenoh`, `ros2`): the monitor's only contact with the
//! network, behind one transport-neutral interface.
//!
//! - Inbound: every transport decodes what it receives on its own callback
//!   thread and offers [`Inbound`] to the one [`InboundQueue`] given to
//!   [`start`]: a bounded tokio channel (tests), or the node, which pushes
//!   it through the monitor right there. Payloads that do not decode arrive
//!   as [`Inbound::Undecodable`], never as a panic. An offer not taken (a
//!   full queue, a stopped node) drops the sample, counted: a stale
//!   measurement is worth less than the next one.
//! - Outbound: [`Publisher::publish`] never waits on the network: each
//!   transport takes bounded queues drained by sender threads or tasks of its
//!   own; a full queue drops the message, counted per publisher
//!   ([`Stats::outbound_lost`]). Margins (short queues: a late margin is worth
//!   little) are dropped for a subscriber too slow for them, and counted: by
//!   Zenoh's session (`Drop`, per link; [`Publisher::stats_with_transports`]
//!   reads its counters) or as the reliable DDS writer refuses them.
//!   Windows and boundaries, where a loss is worse, wait for room in the
//!   transport (Zenoh `Block`, a waiting DDS write) on their own sender.
//!
//! Defaults keep every byte on loopback: Zenoh in peer mode listening on
//! `tcp/127.0.0.1:7447` with multicast and gossip scouting off; RustDDS
//! restricted to `127.0.0.1`. Dropping the last [`Publisher`] clone (or
//! [`Publisher::close`]) shuts the transports down.

use std::sync::{
    atomic::{AtomicBool, AtomicU64, Ordering},
    Arc,
};

use tokio::sync::mpsc;

use crate::wire::{
    ClearingWindows, ConverterMeasurement, FarmSummary, StabilityMargin, TlroaBoundary,
};

pub mod feed;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod shard;
#[cfg(feature = "zenoh")]
pub mod zenoh;

pub use shard::Shard;

/// Which transport a message came over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    Zenoh = 0,
    Ros2 = 1,
}

impl Source {
    pub const ALL: [Source; 2] = [Source::Zenoh, Source::Ros2];

    /// `"zenoh"` or `"ros2"`.
    pub fn name(self) -> &'static str {
        match self {
            Source::Zenoh => "zenoh",
            Source::Ros2 => "ros2",
        }
    }

    /// A small index (0, 1), e.g. for per-transport counters.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// What the network delivers to the monitor.
#[derive(Debug, Clone, PartialEq)]
pub enum Inbound {
    Measurement(ConverterMeasurement),
    /// A payload on the measurement topic/key that is not a
    /// `ConverterMeasurement`.
    Undecodable {
        /// `"zenoh"` or `"ros2"`.
        transport: &'static str,
        error: String,
    },
}

/// What the monitor sends out.
#[derive(Debug, Clone, PartialEq)]
pub enum Outbound {
    Margin(StabilityMargin),
    Windows(ClearingWindows),
    /// Also kept per (converter, ramp rate) to answer Zenoh queries and, over
    /// DDS, to late joiners (transient-local).
    Boundary(TlroaBoundary),
    /// Every converter at a glance (one key, one topic for the monitor).
    Summary(FarmSummary),
}

impl Outbound {
    /// The kinds, in the order of [`Outbound::kind`].
    pub const KINDS: [&'static str; 4] = [
        "stability_margin",
        "clearing_windows",
        "boundary",
        "farm_summary",
    ];

    /// 0 margin, 1 windows, 2 boundary, 3 farm summary (an index into
    /// [`Outbound::KINDS`]).
    pub fn kind(&self) -> usize {
        match self {
            Outbound::Margin(_) => 0,
            Outbound::Windows(_) => 1,
            Outbound::Boundary(_) => 2,
            Outbound::Summary(_) => 3,
        }
    }

    /// The converter a message is about (empty for the farm summary).
    pub fn converter_id(&self) -> &str {
        match self {
            Outbound::Margin(m) => &m.converter_id,
            Outbound::Windows(w) => &w.converter_id,
            Outbound::Boundary(b) => &b.converter_id,
            Outbound::Summary(_) => "",
        }
    }
}

/// Which transports to run and where. `Default` is loopback-only with both
/// transports on.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Config {
    /// Run the Zenoh transport (needs feature `zenoh`).
    pub zenoh: bool,
    /// Zenoh endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoints to connect to (other peers or a router).
    pub zenoh_connect: Vec<String>,
    /// Zenoh's own configuration (JSON5, read by the zenoh crate): the base
    /// that the fields here are applied on top of. `None`: the file named by
    /// `ZENOH_CONFIG` if that is set, else Zenoh's defaults with this
    /// crate's loopback ones.
    pub zenoh_config_file: Option<std::path::PathBuf>,
    /// `"peer"` or `"client"` (a client talks to one router only); `None`:
    /// the file's mode, else peer.
    pub zenoh_mode: Option<String>,
    /// The converters this node serves (sharding; see [`Shard`]).
    pub converters: Shard,
    /// This node's name: the attachment of every output it puts on Zenoh,
    /// and its rank among the monitors of its shard (hot standby).
    pub node_id: String,
    /// Run the ROS 2 / DDS transport (needs feature `ros2`).
    pub dds: bool,
    /// ROS namespace of the node; topics are `<ns>/tlroa/...`.
    pub ros_namespace: String,
    /// ROS 2 domain id (`ROS_DOMAIN_ID`), 0..=232.
    pub ros_domain_id: u16,
    /// Restrict RustDDS to the loopback interface (multicast joins, sends and
    /// advertised locators on 127.0.0.1 only).
    pub dds_loopback_only: bool,
    /// Subscribe to measurements best effort (matches best-effort writers,
    /// e.g. ROS 2's sensor-data QoS, but a loss is not repaired) instead of
    /// reliable.
    pub dds_best_effort: bool,
    /// Outbound queue length per transport before `publish` drops.
    pub queue_len: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            zenoh: true,
            zenoh_listen: vec!["tcp/127.0.0.1:7447".into()],
            zenoh_connect: vec![],
            zenoh_config_file: None,
            zenoh_mode: None,
            converters: Shard::default(),
            node_id: default_node_id(),
            dds: true,
            ros_namespace: "/".into(),
            ros_domain_id: 0,
            dds_loopback_only: true,
            dds_best_effort: false,
            // 1.6 s of margins at 10 kHz: rides out a slow consumer or a busy
            // machine without dropping (1024 measured too short under load).
            queue_len: 16384,
        }
    }
}

impl Config {
    /// Zenoh only, on the given endpoints (the rest as [`Config::default`]).
    pub fn zenoh_only(listen: Vec<String>, connect: Vec<String>) -> Config {
        Config {
            zenoh: true,
            zenoh_listen: listen,
            zenoh_connect: connect,
            dds: false,
            ..Config::default()
        }
    }
}

/// `<hostname>-<pid>`, each character that cannot stand in a key chunk
/// written `_`.
pub fn default_node_id() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "tlroa".into());
    let id = format!("{host}-{}", std::process::id());
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Why a transport could not start.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("invalid transport configuration: {0}")]
    Config(String),
    #[error("transport {0} is not compiled in (cargo feature missing)")]
    NotCompiled(&'static str),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("ros2/dds: {0}")]
    Ros2(String),
}

/// Counters of one running set of transports.
#[derive(Debug, Default)]
pub struct Stats {
    /// Outbound messages lost: a transport's queue was full, or the
    /// transport refused them (a slow subscriber filled its send window).
    pub outbound_dropped: AtomicU64,
    /// The same, per publisher: `[transport][kind]` ([`Source::index`],
    /// [`Outbound::kind`]).
    pub outbound_lost: [[AtomicU64; Outbound::KINDS.len()]; 2],
    /// Outbound messages that failed to encode or send (logged).
    pub outbound_failed: AtomicU64,
    /// Inbound samples dropped because the monitor's queue was full or closed.
    pub inbound_dropped: AtomicU64,
    /// Inbound payloads that did not decode.
    pub inbound_undecodable: AtomicU64,
    /// Inbound measurements of converters outside this node's shard (DDS
    /// carries them all; Zenoh delivers only the shard's), not taken.
    pub inbound_outside_shard: AtomicU64,
    /// Outputs not put because another monitor of the shard publishes
    /// (hot standby; boundaries are still kept for queries after a takeover).
    pub outbound_standby: AtomicU64,
    /// Times this node became the publishing monitor of its shard after
    /// having followed.
    pub takeovers: AtomicU64,
}

/// A snapshot of [`Stats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StatsSnapshot {
    pub outbound_dropped: u64,
    /// Per publisher: `[transport][kind]` ([`Source::index`], [`Outbound::kind`]).
    pub outbound_lost: [[u64; Outbound::KINDS.len()]; 2],
    pub outbound_failed: u64,
    pub inbound_dropped: u64,
    pub inbound_undecodable: u64,
    pub inbound_outside_shard: u64,
    pub outbound_standby: u64,
    pub takeovers: u64,
}

impl Stats {
    /// Count `msg` as lost on `transport`.
    pub fn lost(&self, transport: Source, msg: &Outbound) {
        self.outbound_dropped.fetch_add(1, Ordering::Relaxed);
        self.outbound_lost[transport.index()][msg.kind()].fetch_add(1, Ordering::Relaxed);
    }

    pub fn snapshot(&self) -> StatsSnapshot {
        StatsSnapshot {
            outbound_dropped: self.outbound_dropped.load(Ordering::Relaxed),
            outbound_lost: self
                .outbound_lost
                .each_ref()
                .map(|t| t.each_ref().map(|c| c.load(Ordering::Relaxed))),
            outbound_failed: self.outbound_failed.load(Ordering::Relaxed),
            inbound_dropped: self.inbound_dropped.load(Ordering::Relaxed),
            inbound_undecodable: self.inbound_undecodable.load(Ordering::Relaxed),
            inbound_outside_shard: self.inbound_outside_shard.load(Ordering::Relaxed),
            outbound_standby: self.outbound_standby.load(Ordering::Relaxed),
            takeovers: self.takeovers.load(Ordering::Relaxed),
        }
    }
}

/// Where the transports put what they receive: a tokio bounded sender, or
/// the node (`node.rs`). `offer` runs on a transport's receive thread: it
/// must not wait for long.
pub trait InboundQueue: Send + Sync + 'static {
    /// Queues `msg`, which came over `from`; `false` when it could not be
    /// queued (full or closed).
    fn offer(&self, msg: Inbound, from: Source) -> bool;

    /// `converter_id`'s feed said it is gone (its Zenoh liveliness token
    /// vanished): no more measurements are coming. Runs on a transport's
    /// thread, like [`InboundQueue::offer`].
    fn feed_gone(&self, _converter_id: &str) {}
}

impl InboundQueue for mpsc::Sender<Inbound> {
    fn offer(&self, msg: Inbound, _from: Source) -> bool {
        self.try_send(msg).is_ok()
    }
}

/// The inbound side shared by the transports' receive paths.
#[derive(Clone)]
pub(crate) struct InboundSink {
    queue: Arc<dyn InboundQueue>,
    stats: Arc<Stats>,
    shard: Shard,
}

impl InboundSink {
    /// Non-blocking: callable from a transport's own callback threads.
    pub(crate) fn deliver(&self, decoded: Result<ConverterMeasurement, String>, from: Source) {
        let msg = match decoded {
            Ok(m) if !self.shard.matches(&m.converter_id) => {
                self.stats
                    .inbound_outside_shard
                    .fetch_add(1, Ordering::Relaxed);
                return;
            }
            Ok(m) => Inbound::Measurement(m),
            Err(error) => {
                self.stats
                    .inbound_undecodable
                    .fetch_add(1, Ordering::Relaxed);
                let transport = from.name();
                log::debug!("{transport}: undecodable measurement: {error}");
                Inbound::Undecodable { transport, error }
            }
        };
        if !self.queue.offer(msg, from) {
            self.stats.inbound_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// A feed's liveliness token vanished (only for converters of the shard).
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    pub(crate) fn feed_gone(&self, converter_id: &str) {
        if self.shard.matches(converter_id) {
            self.queue.feed_gone(converter_id);
        }
    }
}

/// One transport's outbound side.
pub(crate) trait Lane: Send + Sync {
    fn name(&self) -> &'static str;
    /// Hands `msg` to the transport without waiting on the network; counts
    /// in `stats` what it drops or fails to send.
    fn send(&self, msg: &Arc<Outbound>, stats: &Stats);
    /// Forget what is kept for `converter_id` (its publishers, boundaries).
    fn forget(&self, _converter_id: &str) {}
    /// Keep `msg` without sending it (a standby's boundaries, to answer
    /// queries and republish once it takes over).
    fn keep(&self, _msg: &Arc<Outbound>) {}
}

/// A lane that only queues (for the tests of `Publisher`).
#[cfg(test)]
struct QueueLane {
    tx: mpsc::Sender<Arc<Outbound>>,
}

#[cfg(test)]
impl Lane for QueueLane {
    fn name(&self) -> &'static str {
        "test"
    }

    fn send(&self, msg: &Arc<Outbound>, stats: &Stats) {
        if self.tx.try_send(Arc::clone(msg)).is_err() {
            stats.lost(Source::Ros2, msg);
        }
    }
}

struct Inner {
    lanes: Vec<Box<dyn Lane>>,
    stats: Arc<Stats>,
    /// Whether this node publishes (false while another monitor of its
    /// shard does: hot standby). Set by the Zenoh lane's watch of the
    /// shard's monitors; always true without Zenoh.
    active: Arc<AtomicBool>,
    tasks: std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>,
    /// The Zenoh session, for its own counters.
    #[cfg(feature = "zenoh")]
    zenoh: Option<::zenoh::Session>,
}

/// The monitor's handle on the running transports. Cheap to clone; the
/// transports stop when the last clone is dropped.
#[derive(Clone)]
pub struct Publisher {
    inner: Arc<Inner>,
}

impl Publisher {
    /// Hands `msg` to every running transport without waiting on the
    /// network; a full queue drops it there and counts it in
    /// [`Stats::outbound_dropped`]. Callable from any thread.
    pub fn publish(&self, msg: Outbound) {
        let msg = Arc::new(msg);
        if !self.is_active() {
            self.inner
                .stats
                .outbound_standby
                .fetch_add(1, Ordering::Relaxed);
            if matches!(*msg, Outbound::Boundary(_)) {
                for lane in &self.inner.lanes {
                    lane.keep(&msg);
                }
            }
            return;
        }
        for lane in &self.inner.lanes {
            lane.send(&msg, &self.inner.stats);
        }
    }

    /// Whether this node publishes: false while it is the standby of
    /// another monitor of its shard.
    pub fn is_active(&self) -> bool {
        self.inner.active.load(Ordering::Acquire)
    }

    /// Forget what the transports keep for `converter_id` (it was evicted:
    /// its declared publishers, its boundaries for queries).
    pub fn forget(&self, converter_id: &str) {
        for lane in &self.inner.lanes {
            lane.forget(converter_id);
        }
    }

    /// Names of the running transports (`"zenoh"`, `"ros2"`).
    pub fn transports(&self) -> Vec<&'static str> {
        self.inner.lanes.iter().map(|l| l.name()).collect()
    }

    pub fn stats(&self) -> StatsSnapshot {
        self.inner.stats.snapshot()
    }

    /// [`Publisher::stats`] with what the transports themselves dropped
    /// added in: Zenoh's margins for subscribers slower than the stream
    /// (its session's counters; a reliable DDS writer refuses instead, and
    /// that is counted as it happens).
    pub async fn stats_with_transports(&self) -> StatsSnapshot {
        #[allow(unused_mut)]
        let mut s = self.stats();
        #[cfg(feature = "zenoh")]
        if let Some(session) = &self.inner.zenoh {
            if let Some(n) = zenoh::dropped_by_session(session).await {
                s.outbound_lost[Source::Zenoh.index()][0] += n;
                s.outbound_dropped += n;
            }
        }
        s
    }

    /// Flushes the queues and closes the transports, if this is the last
    /// clone; otherwise just drops this one.
    pub async fn close(self) {
        let Ok(inner) = Arc::try_unwrap(self.inner) else {
            return;
        };
        let Inner { lanes, tasks, .. } = inner;
        drop(lanes);
        let tasks = tasks.into_inner().unwrap_or_else(|p| p.into_inner());
        for t in tasks {
            let _ = t.await;
        }
    }
}

/// Starts the transports that `config` enables (must be called inside a
/// tokio runtime). Inbound traffic goes to `inbound`.
pub async fn start(
    config: &Config,
    inbound: impl InboundQueue,
) -> Result<Publisher, TransportError> {
    if config.queue_len == 0 {
        return Err(TransportError::Config("queue_len must be > 0".into()));
    }
    let stats = Arc::new(Stats::default());
    let sink = InboundSink {
        queue: Arc::new(inbound),
        stats: Arc::clone(&stats),
        shard: config.converters.clone(),
    };
    let active = Arc::new(AtomicBool::new(true));
    let mut lanes: Vec<Box<dyn Lane>> = Vec::new();
    let mut tasks = Vec::new();
    #[cfg(feature = "zenoh")]
    let mut zenoh_session = None;

    if config.zenoh {
        #[cfg(feature = "zenoh")]
        {
            let (lane, task) = zenoh::start(
                config,
                sink.clone(),
                Arc::clone(&stats),
                Arc::clone(&active),
            )
            .await?;
            zenoh_session = Some(lane.session.clone());
            tasks.push(task);
            lanes.push(Box::new(lane));
        }
        #[cfg(not(feature = "zenoh"))]
        return Err(TransportError::NotCompiled("zenoh"));
    }
    if config.dds {
        #[cfg(feature = "ros2")]
        {
            let (lane, task) = ros2::start(config, sink.clone(), Arc::clone(&stats))?;
            tasks.push(task);
            lanes.push(Box::new(lane));
        }
        #[cfg(not(feature = "ros2"))]
        return Err(TransportError::NotCompiled("ros2"));
    }
    Ok(Publisher {
        inner: Arc::new(Inner {
            lanes,
            stats,
            active,
            tasks: std::sync::Mutex::new(tasks),
            #[cfg(feature = "zenoh")]
            zenoh: zenoh_session,
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `publish` never waits: a full lane drops and counts.
    #[test]
    fn full_queue_drops_instead_of_blocking() {
        let (tx, mut rx) = mpsc::channel(2);
        let publisher = Publisher {
            inner: Arc::new(Inner {
                lanes: vec![Box::new(QueueLane { tx })],
                stats: Arc::default(),
                active: Arc::new(AtomicBool::new(true)),
                tasks: std::sync::Mutex::new(vec![]),
                #[cfg(feature = "zenoh")]
                zenoh: None,
            }),
        };
        for _ in 0..5 {
            publisher.publish(Outbound::Boundary(TlroaBoundary::default()));
        }
        assert_eq!(publisher.stats().outbound_dropped, 3);
        assert_eq!(publisher.stats().outbound_lost[Source::Ros2.index()][2], 3);
        assert!(rx.try_recv().is_ok() && rx.try_recv().is_ok() && rx.try_recv().is_err());
        assert_eq!(publisher.transports(), vec!["test"]);
    }

    /// Over any transport, a monitor takes only its shard's converters.
    #[test]
    fn measurements_outside_the_shard_are_counted_not_taken() {
        let (tx, mut rx) = mpsc::channel(8);
        let stats = Arc::new(Stats::default());
        let sink = InboundSink {
            queue: Arc::new(tx),
            stats: Arc::clone(&stats),
            shard: Shard::parse("wt-a*").unwrap(),
        };
        for id in ["wt-a1", "wt-b1", "wt-a22", "xwt-a1"] {
            let m = ConverterMeasurement {
                converter_id: id.into(),
                ..ConverterMeasurement::default()
            };
            sink.deliver(Ok(m), Source::Ros2);
        }
        let mut got = Vec::new();
        while let Ok(Inbound::Measurement(m)) = rx.try_recv() {
            got.push(m.converter_id);
        }
        assert_eq!(got, ["wt-a1", "wt-a22"]);
        assert_eq!(stats.snapshot().inbound_outside_shard, 2);
    }

    #[test]
    fn defaults_stay_on_loopback() {
        let c = Config::default();
        assert_eq!(c.zenoh_listen, vec!["tcp/127.0.0.1:7447".to_string()]);
        assert!(c.zenoh_connect.is_empty() && c.dds_loopback_only);
    }
}

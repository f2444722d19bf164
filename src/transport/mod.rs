//! Transports (features `zenoh`, `ros2`): the monitor's only contact with the
//! network, behind one transport-neutral interface.
//!
//! - Inbound: every transport decodes what it receives and pushes
//!   [`Inbound`] into the one `tokio::sync::mpsc::Sender` given to [`start`];
//!   payloads that do not decode arrive as [`Inbound::Undecodable`], never as
//!   a panic. A full inbound queue drops the sample (counted): a stale
//!   measurement is worth less than the next one.
//! - Outbound: [`Publisher::publish`] is `try_send` into one bounded queue per
//!   transport, so the monitor's hot path never waits on the network; a full
//!   queue drops the message (counted). One task per transport drains its
//!   queue and does the I/O.
//!
//! Defaults keep every byte on loopback: Zenoh in peer mode listening on
//! `tcp/127.0.0.1:7447` with multicast and gossip scouting off; RustDDS
//! restricted to `127.0.0.1`. Dropping the last [`Publisher`] clone (or
//! [`Publisher::close`]) shuts the transports down.

use std::sync::{
    atomic::{AtomicU64, Ordering},
    Arc,
};

use tokio::sync::mpsc;

use crate::wire::{ClearingWindows, ConverterMeasurement, StabilityMargin, TlroaBoundary};

pub mod feed;
#[cfg(feature = "ros2")]
pub mod ros2;
#[cfg(feature = "zenoh")]
pub mod zenoh;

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
}

impl Outbound {
    pub fn converter_id(&self) -> &str {
        match self {
            Outbound::Margin(m) => &m.converter_id,
            Outbound::Windows(w) => &w.converter_id,
            Outbound::Boundary(b) => &b.converter_id,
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
    /// Run the ROS 2 / DDS transport (needs feature `ros2`).
    pub dds: bool,
    /// ROS namespace of the node; topics are `<ns>/tlroa/...`.
    pub ros_namespace: String,
    /// ROS 2 domain id (`ROS_DOMAIN_ID`), 0..=232.
    pub ros_domain_id: u16,
    /// Restrict RustDDS to the loopback interface (multicast joins, sends and
    /// advertised locators on 127.0.0.1 only).
    pub dds_loopback_only: bool,
    /// Outbound queue length per transport before `publish` drops.
    pub queue_len: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            zenoh: true,
            zenoh_listen: vec!["tcp/127.0.0.1:7447".into()],
            zenoh_connect: vec![],
            dds: true,
            ros_namespace: "/".into(),
            ros_domain_id: 0,
            dds_loopback_only: true,
            // 1.6 s of margins at 10 kHz: rides out a slow consumer or a busy
            // machine without dropping (1024 measured too short under load).
            queue_len: 16384,
        }
    }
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
    /// Outbound messages dropped because a transport's queue was full.
    pub outbound_dropped: AtomicU64,
    /// Outbound messages that failed to encode or send (logged).
    pub outbound_failed: AtomicU64,
    /// Inbound samples dropped because the monitor's queue was full or closed.
    pub inbound_dropped: AtomicU64,
    /// Inbound payloads that did not decode.
    pub inbound_undecodable: AtomicU64,
}

/// A snapshot of [`Stats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StatsSnapshot {
    pub outbound_dropped: u64,
    pub outbound_failed: u64,
    pub inbound_dropped: u64,
    pub inbound_undecodable: u64,
}

impl Stats {
    pub fn snapshot(&self) -> StatsSnapshot {
        StatsSnapshot {
            outbound_dropped: self.outbound_dropped.load(Ordering::Relaxed),
            outbound_failed: self.outbound_failed.load(Ordering::Relaxed),
            inbound_dropped: self.inbound_dropped.load(Ordering::Relaxed),
            inbound_undecodable: self.inbound_undecodable.load(Ordering::Relaxed),
        }
    }
}

/// The inbound side shared by the transports' receive paths.
#[derive(Clone)]
pub(crate) struct InboundSink {
    tx: mpsc::Sender<Inbound>,
    stats: Arc<Stats>,
}

impl InboundSink {
    /// Non-blocking: callable from a transport's own callback threads.
    pub(crate) fn deliver(
        &self,
        decoded: Result<ConverterMeasurement, String>,
        transport: &'static str,
    ) {
        let msg = match decoded {
            Ok(m) => Inbound::Measurement(m),
            Err(error) => {
                self.stats
                    .inbound_undecodable
                    .fetch_add(1, Ordering::Relaxed);
                log::debug!("{transport}: undecodable measurement: {error}");
                Inbound::Undecodable { transport, error }
            }
        };
        if self.tx.try_send(msg).is_err() {
            self.stats.inbound_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// One transport's outbound queue.
struct Lane {
    name: &'static str,
    tx: mpsc::Sender<Arc<Outbound>>,
}

struct Inner {
    lanes: Vec<Lane>,
    stats: Arc<Stats>,
    tasks: std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>,
}

/// The monitor's handle on the running transports. Cheap to clone; the
/// transports stop when the last clone is dropped.
#[derive(Clone)]
pub struct Publisher {
    inner: Arc<Inner>,
}

impl Publisher {
    /// Queues `msg` on every running transport without waiting; a full queue
    /// drops it there and counts it in [`Stats::outbound_dropped`].
    pub fn publish(&self, msg: Outbound) {
        let msg = Arc::new(msg);
        for lane in &self.inner.lanes {
            if lane.tx.try_send(Arc::clone(&msg)).is_err() {
                self.inner
                    .stats
                    .outbound_dropped
                    .fetch_add(1, Ordering::Relaxed);
                log::trace!("{}: outbound queue full, dropped", lane.name);
            }
        }
    }

    /// Names of the running transports (`"zenoh"`, `"ros2"`).
    pub fn transports(&self) -> Vec<&'static str> {
        self.inner.lanes.iter().map(|l| l.name).collect()
    }

    pub fn stats(&self) -> StatsSnapshot {
        self.inner.stats.snapshot()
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

/// The outbound half of a lane, handed to a transport's task.
pub(crate) type OutboundRx = mpsc::Receiver<Arc<Outbound>>;

/// Starts the transports that `config` enables (must be called inside a
/// tokio runtime). Inbound traffic goes to `inbound`.
pub async fn start(
    config: &Config,
    inbound: mpsc::Sender<Inbound>,
) -> Result<Publisher, TransportError> {
    if config.queue_len == 0 {
        return Err(TransportError::Config("queue_len must be > 0".into()));
    }
    let stats = Arc::new(Stats::default());
    let sink = InboundSink {
        tx: inbound,
        stats: Arc::clone(&stats),
    };
    let mut lanes = Vec::new();
    let mut tasks = Vec::new();

    if config.zenoh {
        #[cfg(feature = "zenoh")]
        {
            let (tx, rx) = mpsc::channel(config.queue_len);
            tasks.push(zenoh::start(config, sink.clone(), rx, Arc::clone(&stats)).await?);
            lanes.push(Lane { name: "zenoh", tx });
        }
        #[cfg(not(feature = "zenoh"))]
        return Err(TransportError::NotCompiled("zenoh"));
    }
    if config.dds {
        #[cfg(feature = "ros2")]
        {
            let (tx, rx) = mpsc::channel(config.queue_len);
            tasks.push(ros2::start(config, sink.clone(), rx, Arc::clone(&stats))?);
            lanes.push(Lane { name: "ros2", tx });
        }
        #[cfg(not(feature = "ros2"))]
        return Err(TransportError::NotCompiled("ros2"));
    }
    Ok(Publisher {
        inner: Arc::new(Inner {
            lanes,
            stats,
            tasks: std::sync::Mutex::new(tasks),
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
                lanes: vec![Lane { name: "test", tx }],
                stats: Arc::default(),
                tasks: std::sync::Mutex::new(vec![]),
            }),
        };
        for _ in 0..5 {
            publisher.publish(Outbound::Boundary(TlroaBoundary::default()));
        }
        assert_eq!(publisher.stats().outbound_dropped, 3);
        assert!(rx.try_recv().is_ok() && rx.try_recv().is_ok() && rx.try_recv().is_err());
        assert_eq!(publisher.transports(), vec!["test"]);
    }

    #[test]
    fn defaults_stay_on_loopback() {
        let c = Config::default();
        assert_eq!(c.zenoh_listen, vec!["tcp/127.0.0.1:7447".to_string()]);
        assert!(c.zenoh_connect.is_empty() && c.dds_loopback_only);
    }
}

//! Zenoh transport: the same CDR payloads as ROS 2, on plain keys.
//!
//! | key                              | direction | payload                |
//! |----------------------------------|-----------|------------------------|
//! | `tlroa/<id>/measurement`         | in        | `ConverterMeasurement` |
//! | `tlroa/<id>/stability_margin`    | out       | `StabilityMargin`      |
//! | `tlroa/<id>/clearing_windows`    | out       | `ClearingWindows`      |
//! | `tlroa/<id>/boundary`            | out + get | `TlroaBoundary`        |
//! | `tlroa/farm_summary`             | out       | `FarmSummary`          |
//!
//! The boundary key is also a queryable: a `get` on `tlroa/<id>/boundary`
//! (or `tlroa/*/boundary`) replies with the latest boundary of every ramp
//! rate of the matching converters; `?ramp_rate=<A/s>` selects one. All
//! replies share the key, so query with consolidation `None` to receive them
//! all (the default consolidation keeps one reply per key).
//!
//! Session: peer mode, multicast and gossip scouting off, so it talks only to
//! the endpoints it is given.

use std::{
    collections::{BTreeMap, HashMap},
    sync::{atomic::Ordering, Arc, Mutex},
};

use zenoh::{
    bytes::Encoding,
    key_expr::KeyExpr,
    qos::{CongestionControl, Priority},
    query::Query,
    Wait,
};

use super::{Config, InboundSink, Lane, Outbound, Source, Stats, TransportError};
use crate::wire::{self, ConverterMeasurement};

/// The transport's name in [`super::Inbound::Undecodable`].
pub const NAME: &str = "zenoh";
/// What the monitor subscribes to.
pub const MEASUREMENT_SUBSCRIPTION: &str = "tlroa/*/measurement";
/// What the boundary queryable answers.
pub const BOUNDARY_QUERYABLE: &str = "tlroa/*/boundary";

pub fn measurement_key(converter_id: &str) -> String {
    format!("tlroa/{converter_id}/measurement")
}
pub fn stability_margin_key(converter_id: &str) -> String {
    format!("tlroa/{converter_id}/stability_margin")
}
pub fn clearing_windows_key(converter_id: &str) -> String {
    format!("tlroa/{converter_id}/clearing_windows")
}
pub fn boundary_key(converter_id: &str) -> String {
    format!("tlroa/{converter_id}/boundary")
}
/// Every converter of the monitor at a glance.
pub const FARM_SUMMARY_KEY: &str = "tlroa/farm_summary";

/// Whether `converter_id` can stand as one key chunk: non-empty, no `/` and
/// none of Zenoh's wildcard or reserved characters.
pub fn is_key_chunk(converter_id: &str) -> bool {
    !converter_id.is_empty() && !converter_id.contains(['/', '*', '$', '?', '#'])
}

fn zerr(context: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::Zenoh(format!("{context}: {e}"))
}

/// The session configuration: peer, explicit endpoints, no scouting that
/// could reach beyond them.
pub fn session_config(config: &Config) -> Result<zenoh::Config, TransportError> {
    let json = |v: &Vec<String>| serde_json::to_string(v).map_err(|e| zerr("endpoints", e));
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: &str| {
        c.insert_json5(key, value)
            .map_err(|e| zerr(&format!("config {key} = {value}"), e))
    };
    set("mode", r#""peer""#)?;
    set("listen/endpoints", &json(&config.zenoh_listen)?)?;
    set("connect/endpoints", &json(&config.zenoh_connect)?)?;
    set("scouting/multicast/enabled", "false")?;
    set("scouting/gossip/enabled", "false")?;
    // Room for a burst of margins (16 batches is Zenoh's maximum; they are
    // allocated lazily).
    set("transport/link/tx/queue/size/interactive_high", "16")?;
    // A margin for a link whose queue is full waits at most 100 µs before it
    // is dropped (Zenoh's default, 1 ms, let a subscriber that takes 1 ms
    // per margin throttle the margin sender to its pace, every link's).
    set(
        "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
        "100",
    )?;
    // The admin space, read only: the session's own counters (what it
    // dropped for a slow subscriber) are read back from it for the report.
    set("adminspace/enabled", "true")?;
    set("adminspace/permissions/read", "true")?;
    set("adminspace/permissions/write", "false")?;
    Ok(c)
}

/// Messages this session dropped because a link's transmission queue was
/// full (a subscriber slower than the stream), from its own counters
/// (Zenoh's `stats`, in the admin space). The node's only droppable puts
/// are its margins. `None` if it cannot be read.
pub async fn dropped_by_session(session: &zenoh::Session) -> Option<u64> {
    let selector = format!("@/{}/peer?_stats=true", session.zid());
    let replies = session
        .get(selector)
        .timeout(std::time::Duration::from_secs(2))
        .await
        .ok()?;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let json: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes()).ok()?;
        return json["stats"]["tx_n_dropped"].as_u64();
    }
    None
}

/// The margins' Zenoh priority: a transmission queue apart from the rest.
const MARGIN_PRIORITY: Priority = Priority::InteractiveHigh;

/// Margins queued for their sender thread at most: 0.4 s at 10 kHz, to
/// ride out a subscriber that stalls for a moment. Beyond that a margin is
/// dropped (counted) rather than sent later still.
const MARGIN_QUEUE: usize = 4096;

/// Latest boundary payload per (converter, ramp-rate bits).
type BoundaryStore = Arc<Mutex<BTreeMap<(String, u64), (KeyExpr<'static>, f64, Vec<u8>)>>>;

/// The outbound side: a queue per sender thread, so that the caller (the
/// thread that received the measurement) never waits on the network; what
/// cannot be queued for them is dropped here and counted per publisher.
///
/// Margins (on a Zenoh priority of their own) are `Drop`: when a
/// subscriber is slower than the stream, Zenoh drops the margins of that
/// subscriber's link only, and counts them (read back by
/// [`dropped_by_session`]); `Block` let one sleeping subscriber hold every
/// other subscriber's margins up. Windows and boundaries, where a loss is
/// worse, wait for room (`Block`) on a thread of their own.
pub(crate) struct ZenohLane {
    /// For the session's own counters.
    pub(crate) session: zenoh::Session,
    margins: std::sync::mpsc::SyncSender<Job>,
    others: std::sync::mpsc::SyncSender<Job>,
    /// Dropped with the lane: tells the closing task to close the session.
    _closed: tokio::sync::oneshot::Sender<()>,
}

pub(crate) async fn start(
    config: &Config,
    sink: InboundSink,
    stats: Arc<Stats>,
) -> Result<(ZenohLane, tokio::task::JoinHandle<()>), TransportError> {
    let session = zenoh::open(session_config(config)?)
        .await
        .map_err(|e| zerr("open", e))?;

    let subscriber = session
        .declare_subscriber(MEASUREMENT_SUBSCRIPTION)
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            let decoded = wire::decode::<ConverterMeasurement>(&bytes)
                .map_err(|e| format!("{}: {e}", sample.key_expr()));
            sink.deliver(decoded, Source::Zenoh);
        })
        .await
        .map_err(|e| zerr("declare subscriber", e))?;

    let store: BoundaryStore = Arc::default();
    let answer_from = Arc::clone(&store);
    let queryable = session
        .declare_queryable(BOUNDARY_QUERYABLE)
        .callback(move |query| answer_boundary_query(&query, &answer_from))
        .await
        .map_err(|e| zerr("declare queryable", e))?;

    let (margins, margins_rx) = std::sync::mpsc::sync_channel(MARGIN_QUEUE);
    let (others, others_rx) = std::sync::mpsc::sync_channel(config.queue_len);
    let spawn = |name: &str, rx, store| {
        let sender = Sender {
            session: session.clone(),
            outputs: HashMap::new(),
            store,
            stats: Arc::clone(&stats),
        };
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || sender.run(&rx))
            .map_err(|e| zerr("sender thread", e))
    };
    let threads = [
        spawn("tlroa-zenoh-margins", margins_rx, None)?,
        spawn("tlroa-zenoh-out", others_rx, Some(store))?,
    ];

    let (closed_tx, closed_rx) = tokio::sync::oneshot::channel::<()>();
    let closing = session.clone();
    let task = tokio::spawn(async move {
        let _ = closed_rx.await;
        // The lane's queues are closed: the senders put what is queued and end.
        let _ = tokio::task::spawn_blocking(move || {
            for t in threads {
                let _ = t.join();
            }
        })
        .await;
        drop(subscriber);
        drop(queryable);
        if let Err(e) = closing.close().await {
            log::warn!("zenoh: close: {e}");
        }
    });
    let lane = ZenohLane {
        session: session.clone(),
        margins,
        others,
        _closed: closed_tx,
    };
    Ok((lane, task))
}

/// What a sender thread is given.
enum Job {
    Put(Arc<Outbound>),
    /// Drop what is kept for this converter (publishers, boundaries).
    Forget(String),
}

impl Lane for ZenohLane {
    fn name(&self) -> &'static str {
        NAME
    }

    fn send(&self, msg: &Arc<Outbound>, stats: &Stats) {
        let queue = match **msg {
            Outbound::Margin(_) => &self.margins,
            _ => &self.others,
        };
        match queue.try_send(Job::Put(Arc::clone(msg))) {
            Ok(()) => {}
            Err(std::sync::mpsc::TrySendError::Full(_)) => stats.lost(Source::Zenoh, msg),
            Err(std::sync::mpsc::TrySendError::Disconnected(_)) => {
                stats.outbound_failed.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    fn forget(&self, converter_id: &str) {
        // Waits for room: rare, and the thread must not keep it for ever.
        for q in [&self.margins, &self.others] {
            let _ = q.send(Job::Forget(converter_id.to_owned()));
        }
    }
}

/// One sender thread: declares the publishers of the converters it sees
/// (a declared key travels as a number and its routes are resolved once)
/// and puts, waiting for room in Zenoh's queue.
struct Sender {
    session: zenoh::Session,
    outputs: HashMap<(String, usize), zenoh::pubsub::Publisher<'static>>,
    /// The boundaries for the queryable (the thread that puts them).
    store: Option<BoundaryStore>,
    stats: Arc<Stats>,
}

impl Sender {
    fn run(mut self, rx: &std::sync::mpsc::Receiver<Job>) {
        while let Ok(job) = rx.recv() {
            match job {
                Job::Put(msg) => {
                    if let Err(e) = self.put(&msg) {
                        self.stats.outbound_failed.fetch_add(1, Ordering::Relaxed);
                        log::warn!("zenoh: {e}");
                    }
                }
                Job::Forget(id) => {
                    self.outputs.retain(|(c, _), _| *c != id);
                    if let Some(Ok(mut map)) = self.store.as_ref().map(|s| s.lock()) {
                        map.retain(|(c, _), _| *c != id);
                    }
                }
            }
        }
    }

    fn publisher(&mut self, msg: &Outbound) -> Result<&zenoh::pubsub::Publisher<'static>, String> {
        let id = msg.converter_id();
        let key = (id.to_owned(), msg.kind());
        if !self.outputs.contains_key(&key) {
            let (ke, priority) = match msg {
                Outbound::Margin(_) => (stability_margin_key(id), MARGIN_PRIORITY),
                Outbound::Windows(_) => (clearing_windows_key(id), Priority::Data),
                Outbound::Boundary(_) => (boundary_key(id), Priority::Data),
                Outbound::Summary(_) => (FARM_SUMMARY_KEY.to_string(), Priority::Data),
            };
            // Margins on a Zenoh priority of their own, batched: from their
            // sender thread, batched margins measured p50 99–115 µs, p99
            // 0.87–1.0 ms end to end (express: 135–148 µs, 1.0–1.2 ms), and
            // under a CPU hog a batch takes many margins where an express
            // margin takes a batch each: with express margins, a tx task
            // starved for 2 ms dropped margins of a normal subscriber.
            let margin = priority == MARGIN_PRIORITY;
            let p = self
                .session
                .declare_publisher(ke.clone())
                .encoding(Encoding::APPLICATION_CDR)
                .priority(priority)
                .express(false)
                .congestion_control(if margin {
                    CongestionControl::Drop
                } else {
                    CongestionControl::Block
                })
                .wait()
                .map_err(|e| format!("declare publisher {ke}: {e}"))?;
            self.outputs.insert(key.clone(), p);
        }
        Ok(&self.outputs[&key])
    }

    fn put(&mut self, msg: &Outbound) -> Result<(), String> {
        let id = msg.converter_id();
        if !matches!(msg, Outbound::Summary(_)) && !is_key_chunk(id) {
            return Err(format!(
                "converter id {id:?} cannot be a key chunk; not sent"
            ));
        }
        let bytes = match msg {
            Outbound::Margin(m) => wire::encode(m),
            Outbound::Windows(w) => wire::encode(w),
            Outbound::Boundary(b) => wire::encode(b),
            Outbound::Summary(s) => wire::encode(s),
        }
        .map_err(|e| format!("{id}: {e}"))?;
        let store = self.store.clone();
        let publisher = self.publisher(msg)?;
        let ke = publisher.key_expr().clone().into_owned();
        if let (Outbound::Boundary(b), Some(store)) = (msg, store) {
            if let Ok(mut map) = store.lock() {
                map.insert(
                    (b.converter_id.clone(), b.ramp_rate.to_bits()),
                    (ke.clone(), b.ramp_rate, bytes.clone()),
                );
            }
        }
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| format!("put {ke}: {e}"))
    }
}

fn answer_boundary_query(query: &Query, store: &BoundaryStore) {
    let wanted_rate = query
        .parameters()
        .get("ramp_rate")
        .and_then(|s| s.parse::<f64>().ok());
    let replies: Vec<(KeyExpr<'static>, Vec<u8>)> = {
        let Ok(map) = store.lock() else { return };
        map.values()
            .filter(|(ke, rate, _)| {
                ke.intersects(query.key_expr())
                    && wanted_rate
                        .is_none_or(|w| (w - rate).abs() <= 1e-9 * w.abs().max(rate.abs()))
            })
            .map(|(ke, _, bytes)| (ke.clone(), bytes.clone()))
            .collect()
    };
    for (ke, bytes) in replies {
        if let Err(e) = query
            .reply(ke, bytes)
            .encoding(Encoding::APPLICATION_CDR)
            .wait()
        {
            log::warn!("zenoh: boundary reply: {e}");
        }
    }
}

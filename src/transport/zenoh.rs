//! Zenoh transport: the same CDR payloads as ROS 2, on plain keys.
//!
//! | key                              | direction | payload                |
//! |----------------------------------|-----------|------------------------|
//! | `tlroa/<id>/measurement`         | in        | `ConverterMeasurement` |
//! | `tlroa/<id>/stability_margin`    | out       | `StabilityMargin`      |
//! | `tlroa/<id>/clearing_windows`    | out       | `ClearingWindows`      |
//! | `tlroa/<id>/boundary`            | out + get | `TlroaBoundary`        |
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

use zenoh::{bytes::Encoding, key_expr::KeyExpr, qos::Priority, query::Query, Wait};

use super::{Config, InboundSink, Lane, Outbound, Stats, TransportError};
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
    // Express margins take a batch each: room for a burst of them (16 is
    // Zenoh's maximum; batches are allocated lazily).
    set("transport/link/tx/queue/size/interactive_high", "16")?;
    Ok(c)
}

/// The margins' Zenoh priority: a transmission queue apart from the rest.
const MARGIN_PRIORITY: Priority = Priority::InteractiveHigh;

/// Latest boundary payload per (converter, ramp-rate bits).
type BoundaryStore = Arc<Mutex<BTreeMap<(String, u64), (KeyExpr<'static>, f64, Vec<u8>)>>>;

/// The declared publishers of one converter's three output keys.
struct Outputs {
    margin: zenoh::pubsub::Publisher<'static>,
    windows: zenoh::pubsub::Publisher<'static>,
    boundary: zenoh::pubsub::Publisher<'static>,
}

/// The outbound side: puts straight from the caller's thread.
pub(crate) struct ZenohLane {
    session: zenoh::Session,
    /// Publishers per converter, declared on its first output (a declared
    /// key travels as a number and its routes are resolved once).
    outputs: Mutex<HashMap<String, Arc<Outputs>>>,
    store: BoundaryStore,
    /// Dropped with the lane: tells the closing task to close the session.
    _closed: tokio::sync::oneshot::Sender<()>,
}

pub(crate) async fn start(
    config: &Config,
    sink: InboundSink,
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
            sink.deliver(decoded, NAME);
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

    let (closed_tx, closed_rx) = tokio::sync::oneshot::channel::<()>();
    let closing = session.clone();
    let task = tokio::spawn(async move {
        let _ = closed_rx.await;
        drop(subscriber);
        drop(queryable);
        if let Err(e) = closing.close().await {
            log::warn!("zenoh: close: {e}");
        }
    });
    let lane = ZenohLane {
        session,
        outputs: Mutex::default(),
        store,
        _closed: closed_tx,
    };
    Ok((lane, task))
}

impl ZenohLane {
    fn outputs(&self, id: &str) -> Result<Arc<Outputs>, String> {
        let mut map = self.outputs.lock().map_err(|_| "publisher map poisoned")?;
        if let Some(o) = map.get(id) {
            return Ok(Arc::clone(o));
        }
        // Margins are express, on a queue of their own: a batched put that
        // finds Zenoh's sender reading its queue makes the sender back off
        // until its next 1-ms timer tick, and margins come in bursts (one per
        // queued measurement). Measured with the latency bench: the 2-ms
        // stalls of whole bursts are gone, p99 ~2.1 → ~1.1 ms. Windows and
        // boundaries stay batched.
        let declare = |key: String, priority: Priority| {
            self.session
                .declare_publisher(key.clone())
                .encoding(Encoding::APPLICATION_CDR)
                .priority(priority)
                .express(priority == MARGIN_PRIORITY)
                .wait()
                .map_err(|e| format!("declare publisher {key}: {e}"))
        };
        let o = Arc::new(Outputs {
            margin: declare(stability_margin_key(id), MARGIN_PRIORITY)?,
            windows: declare(clearing_windows_key(id), Priority::Data)?,
            boundary: declare(boundary_key(id), Priority::Data)?,
        });
        map.insert(id.to_owned(), Arc::clone(&o));
        Ok(o)
    }

    fn put(&self, msg: &Outbound) -> Result<(), String> {
        let id = msg.converter_id();
        if !is_key_chunk(id) {
            return Err(format!(
                "converter id {id:?} cannot be a key chunk; not sent"
            ));
        }
        let outputs = self.outputs(id)?;
        let (publisher, bytes) = match msg {
            Outbound::Margin(m) => (&outputs.margin, wire::encode(m)),
            Outbound::Windows(w) => (&outputs.windows, wire::encode(w)),
            Outbound::Boundary(b) => (&outputs.boundary, wire::encode(b)),
        };
        let ke = publisher.key_expr();
        let bytes = bytes.map_err(|e| format!("{ke}: {e}"))?;
        if let Outbound::Boundary(b) = msg {
            if let Ok(mut map) = self.store.lock() {
                map.insert(
                    (b.converter_id.clone(), b.ramp_rate.to_bits()),
                    (ke.clone().into_owned(), b.ramp_rate, bytes.clone()),
                );
            }
        }
        // Not express: batching keeps up with a margin per measurement at
        // 10 kHz when a bench streams as fast as it can (express puts
        // measured no better latency and dropped under that load).
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| format!("put {ke}: {e}"))
    }
}

impl Lane for ZenohLane {
    fn name(&self) -> &'static str {
        NAME
    }

    fn send(&self, msg: &Arc<Outbound>, stats: &Stats) {
        if let Err(e) = self.put(msg) {
            stats.outbound_failed.fetch_add(1, Ordering::Relaxed);
            log::warn!("zenoh: {e}");
        }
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

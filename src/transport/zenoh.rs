//! Zenoh transport: the same CDR payloads as ROS 2, on plain keys.
//!
//! | key                              | direction | payload                |
//! |----------------------------------|-----------|------------------------|
//! | `tlroa/<id>/measurement`         | in        | `ConverterMeasurement` |
//! | `tlroa/<id>/stability_margin`    | out       | `StabilityMargin`      |
//! | `tlroa/<id>/clearing_windows`    | out       | `ClearingWindows`      |
//! | `tlroa/<id>/boundary`            | out + get | `TlroaBoundary`        |
//! | `tlroa/farm_summary[/<shard>]`   | out       | `FarmSummary`          |
//! | `tlroa/<id>/feed`                | liveliness| the bench's feed of `<id>` |
//! | `tlroa/monitors/<shard>/<rank>`  | liveliness| a monitor of a shard   |
//!
//! The boundary key is also a queryable: a `get` on `tlroa/<id>/boundary`
//! (or `tlroa/*/boundary`) replies with the latest boundary of every ramp
//! rate of the matching converters; `?ramp_rate=<A/s>` selects one. All
//! replies share the key, so query with consolidation `None` to receive them
//! all (the default consolidation keeps one reply per key).
//!
//! A monitor subscribes, answers and watches feeds only for the converters
//! of its shard (`<id>` = the shard's key chunk, [`super::Shard`]); every
//! output it puts carries its node id as the attachment; only the
//! publishing monitor of a shard puts or answers (hot standby).
//!
//! Session: Zenoh's own configuration file if one is given (`--zenoh-config`,
//! else `ZENOH_CONFIG`), with the node's flags applied on top; without one,
//! peer mode, gossip off, loopback endpoints only. Multicast scouting is
//! always off: the node talks only to the endpoints it is given.

use std::{
    collections::{BTreeMap, BTreeSet, HashMap},
    path::PathBuf,
    sync::{
        atomic::{AtomicBool, Ordering},
        Arc, Mutex,
    },
};

use zenoh::{
    bytes::{Encoding, ZBytes},
    key_expr::KeyExpr,
    qos::{CongestionControl, Priority},
    query::Query,
    sample::SampleKind,
    Wait,
};

use super::{shard, Config, InboundSink, Lane, Outbound, Source, Stats, TransportError};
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
/// The farm summary of a monitor of shard `shard`: `tlroa/farm_summary` for
/// the whole farm, else one key per shard so that shards never collide
/// (`tlroa/farm_summary/**` takes them all).
pub fn farm_summary_key(shard: &super::Shard) -> String {
    if shard.is_all() {
        FARM_SUMMARY_KEY.into()
    } else {
        format!("{FARM_SUMMARY_KEY}/{}", shard.name())
    }
}
/// The liveliness token a feed (the bench) declares per converter.
pub fn feed_token_key(converter_id: &str) -> String {
    format!("tlroa/{converter_id}/feed")
}
/// The liveliness tokens of the monitors of shard `shard_name`
/// ([`super::Shard::name`]), one chunk per monitor ([`shard::rank`]).
pub fn monitors_key(shard_name: &str, rank: &str) -> String {
    format!("tlroa/monitors/{shard_name}/{rank}")
}

/// The file Zenoh's configuration is read from: the one given, else
/// `ZENOH_CONFIG` (as Zenoh's own tools read it), else none.
pub fn config_file(config: &Config) -> Option<PathBuf> {
    config_file_or(
        config,
        std::env::var_os(zenoh::Config::DEFAULT_CONFIG_PATH_ENV),
    )
}

fn config_file_or(config: &Config, env: Option<std::ffi::OsString>) -> Option<PathBuf> {
    config
        .zenoh_config_file
        .clone()
        .or_else(|| env.filter(|v| !v.is_empty()).map(PathBuf::from))
}

/// Whether `converter_id` can stand as one key chunk: non-empty, no `/` and
/// none of Zenoh's wildcard or reserved characters.
pub fn is_key_chunk(converter_id: &str) -> bool {
    !converter_id.is_empty() && !converter_id.contains(['/', '*', '$', '?', '#'])
}

fn zerr(context: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::Zenoh(format!("{context}: {e}"))
}

/// The session configuration: Zenoh's own file (or its defaults), then the
/// node's settings on top: the mode and endpoints when given (without a
/// file: peer, the given endpoints and nothing else), multicast scouting
/// off whatever the file says, and the transmission settings below.
pub fn session_config(config: &Config) -> Result<zenoh::Config, TransportError> {
    let json = |v: &Vec<String>| serde_json::to_string(v).map_err(|e| zerr("endpoints", e));
    let file = config_file(config);
    let mut c = match &file {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| {
            TransportError::Config(format!("zenoh config file {}: {e}", path.display()))
        })?,
        None => zenoh::Config::default(),
    };
    let from_file = file.is_some();
    let mut set = |key: &str, value: &str| {
        c.insert_json5(key, value)
            .map_err(|e| zerr(&format!("config {key} = {value}"), e))
    };
    match config.zenoh_mode.as_deref() {
        Some(m @ ("peer" | "client")) => set("mode", &format!("{m:?}"))?,
        Some(other) => {
            return Err(TransportError::Config(format!(
                "zenoh mode {other:?}: peer or client (a router is zenohd's job)"
            )))
        }
        None if !from_file => set("mode", r#""peer""#)?,
        None => {}
    }
    if !config.zenoh_listen.is_empty() || !from_file {
        set("listen/endpoints", &json(&config.zenoh_listen)?)?;
    }
    if !config.zenoh_connect.is_empty() || !from_file {
        set("connect/endpoints", &json(&config.zenoh_connect)?)?;
    }
    // Never multicast: the hard rule of the deployment (explicit endpoints,
    // a router for discovery), whatever a file says.
    set("scouting/multicast/enabled", "false")?;
    if !from_file {
        set("scouting/gossip/enabled", "false")?;
    }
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
    if let Some(ep) = tls_endpoint(&c) {
        return Err(TransportError::Config(format!(
            "zenoh endpoint {ep:?}: the `tls/` link is refused. Zenoh 1.10.2's TLS link reads \
             and writes one rustls stream from two threads at once (eclipse-zenoh/zenoh#2557); \
             it crashed this monitor with SIGSEGV under load. Use `quic/` (TLS 1.3 over UDP, \
             the same `transport/link/tls` certificates and keys), as launch-scripts/deploy/ does"
        )));
    }
    match session_mode(&c).as_str() {
        "peer" => {}
        "client" if !config.zenoh_listen.is_empty() => {
            return Err(TransportError::Config(
                "zenoh client mode cannot listen: drop --zenoh-listen or use peer mode".into(),
            ))
        }
        "client" => {}
        other => {
            return Err(TransportError::Config(format!(
                "zenoh mode {other:?}: peer or client (a router is zenohd's job)"
            )))
        }
    }
    Ok(c)
}

/// The first `tls/` endpoint `c` listens on or connects to, if any (the
/// endpoints may be a list or one list per mode).
fn tls_endpoint(c: &zenoh::Config) -> Option<String> {
    fn find(v: &serde_json::Value) -> Option<String> {
        match v {
            serde_json::Value::String(s) if s.starts_with("tls/") => Some(s.clone()),
            serde_json::Value::Array(a) => a.iter().find_map(find),
            serde_json::Value::Object(o) => o.values().find_map(find),
            _ => None,
        }
    }
    ["listen/endpoints", "connect/endpoints"]
        .iter()
        .find_map(|key| {
            let json = c.get_json(key).ok()?;
            find(&serde_json::from_str(&json).ok()?)
        })
}

/// The mode a session of `c` runs in (`peer` when it does not say).
pub fn session_mode(c: &zenoh::Config) -> String {
    c.get_json("mode")
        .ok()
        .and_then(|m| serde_json::from_str(&m).ok())
        .unwrap_or_else(|| "peer".into())
}

/// Messages this session dropped because a link's transmission queue was
/// full (a subscriber slower than the stream), from its own counters
/// (Zenoh's `stats`, in the admin space). The node's only droppable puts
/// are its margins. `None` if it cannot be read.
pub async fn dropped_by_session(session: &zenoh::Session) -> Option<u64> {
    for mode in ["peer", "client"] {
        let selector = format!("@/{}/{mode}?_stats=true", session.zid());
        let replies = session
            .get(selector)
            .timeout(std::time::Duration::from_secs(2))
            .await
            .ok()?;
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            let json: serde_json::Value =
                serde_json::from_slice(&sample.payload().to_bytes()).ok()?;
            return json["stats"]["tx_n_dropped"].as_u64();
        }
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
    active: Arc<AtomicBool>,
) -> Result<(ZenohLane, tokio::task::JoinHandle<()>), TransportError> {
    if !is_key_chunk(&config.node_id) {
        return Err(TransportError::Config(format!(
            "node id {:?}: one key chunk (no `/`, `*`, `$`, `?`, `#`)",
            config.node_id
        )));
    }
    let session = zenoh::open(session_config(config)?)
        .await
        .map_err(|e| zerr("open", e))?;
    let chunk = config.converters.key_chunk();

    let measurements = sink.clone();
    let routes = RouteCache::start(&session)?;
    let subscriber = session
        .declare_subscriber(format!("tlroa/{chunk}/measurement"))
        .callback(move |sample| {
            routes.see(sample.key_expr().as_str());
            let bytes = sample.payload().to_bytes();
            let decoded = wire::decode::<ConverterMeasurement>(&bytes)
                .map_err(|e| format!("{}: {e}", sample.key_expr()));
            measurements.deliver(decoded, Source::Zenoh);
        })
        .await
        .map_err(|e| zerr("declare subscriber", e))?;

    // A feed's token vanishing: its converter is stale at once (a feed that
    // dies silently is still caught by the staleness timeout).
    let feeds = session
        .liveliness()
        .declare_subscriber(format!("tlroa/{chunk}/feed"))
        .callback(move |sample| {
            if sample.kind() == SampleKind::Delete {
                if let Some(id) = sample.key_expr().as_str().split('/').nth(1) {
                    sink.feed_gone(id);
                }
            }
        })
        .await
        .map_err(|e| zerr("declare liveliness subscriber", e))?;

    let store: BoundaryStore = Arc::default();
    let answer_from = Arc::clone(&store);
    let answering = Arc::clone(&active);
    let attachment = ZBytes::from(config.node_id.clone().into_bytes());
    let reply_attachment = attachment.clone();
    let queryable = session
        .declare_queryable(format!("tlroa/{chunk}/boundary"))
        .callback(move |query| {
            // Only the publishing monitor of the shard answers.
            if answering.load(Ordering::Acquire) {
                answer_boundary_query(&query, &answer_from, &reply_attachment);
            }
        })
        .await
        .map_err(|e| zerr("declare queryable", e))?;

    let (margins, margins_rx) = std::sync::mpsc::sync_channel(MARGIN_QUEUE);
    let (others, others_rx) = std::sync::mpsc::sync_channel(config.queue_len);
    // The watch's way to the sender thread, taken back before the thread is
    // joined (the watch's callback lives as long as the session's subscriber).
    let wake: Wake = Arc::new(Mutex::new(Some(others.clone())));
    let standby = Standby::join(&session, config, active, Arc::clone(&wake), &stats).await?;

    let spawn = |name: &str, rx, store| {
        let sender = Sender {
            session: session.clone(),
            outputs: HashMap::new(),
            store,
            stats: Arc::clone(&stats),
            attachment: attachment.clone(),
            summary_key: farm_summary_key(&config.converters),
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
        if let Ok(mut w) = wake.lock() {
            *w = None;
        }
        // The lane's queues are closed: the senders put what is queued and end.
        let _ = tokio::task::spawn_blocking(move || {
            for t in threads {
                let _ = t.join();
            }
        })
        .await;
        drop(subscriber);
        drop(feeds);
        drop(queryable);
        drop(standby);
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

/// Zenoh resolves the route of a sample whose key is not a resource of the
/// session's routing tables by matching that key against every declared
/// one, again for every sample (`Resource::get_matches`; perf: about half
/// of a monitor's CPU at 100 converters × 1 kHz, more than all of our code).
/// A key declared on the session (`declare_keyexpr`) is such a resource,
/// and its route is computed once and cached. So each converter's
/// measurement key is declared once, when its first sample arrives, on a
/// thread of its own: a declaration takes the tables' write lock, which the
/// receiving thread may be holding.
struct RouteCache {
    seen: Mutex<std::collections::HashSet<String>>,
    declare: std::sync::mpsc::Sender<String>,
}

/// Keys declared at most (a stream of made-up converter ids must not grow
/// the tables without end; past this, samples are routed uncached).
const ROUTE_CACHE_KEYS: usize = 65_536;

impl RouteCache {
    fn start(session: &zenoh::Session) -> Result<RouteCache, TransportError> {
        let (tx, rx) = std::sync::mpsc::channel::<String>();
        let session = session.clone();
        std::thread::Builder::new()
            .name("tlroa-zenoh-keys".into())
            .spawn(move || {
                // Kept declared for the session's life; the thread ends
                // when the subscriber (and with it the sender) is dropped.
                let mut declared = Vec::new();
                for key in rx {
                    match session.declare_keyexpr(key).wait() {
                        Ok(k) => declared.push(k),
                        Err(e) => log::debug!("zenoh: declare key: {e}"),
                    }
                }
            })
            .map_err(|e| zerr("key thread", e))?;
        Ok(RouteCache {
            seen: Mutex::default(),
            declare: tx,
        })
    }

    /// A sample arrived on `key`: declare it if it is new.
    fn see(&self, key: &str) {
        let Ok(mut seen) = self.seen.lock() else {
            return;
        };
        if seen.len() >= ROUTE_CACHE_KEYS || seen.contains(key) {
            return;
        }
        seen.insert(key.to_owned());
        let _ = self.declare.send(key.to_owned());
    }
}

/// This monitor's place in its shard: its liveliness token, and the watch
/// of the shard's tokens that decides whether it publishes.
struct Standby {
    _token: zenoh::liveliness::LivelinessToken,
    _watch: zenoh::pubsub::Subscriber<()>,
}

/// How long a starting monitor asks for the shard's monitors before it
/// decides whether it publishes.
const MONITORS_QUERY: std::time::Duration = std::time::Duration::from_secs(1);

impl Standby {
    /// Declares this monitor's token, learns the shard's other monitors
    /// (before the first output: a monitor that joins a running shard
    /// starts as its standby) and keeps `active` up to date.
    async fn join(
        session: &zenoh::Session,
        config: &Config,
        active: Arc<AtomicBool>,
        others: Wake,
        stats: &Arc<Stats>,
    ) -> Result<Standby, TransportError> {
        let start_ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        let me = shard::rank(start_ms, &config.node_id);
        let name = config.converters.name();
        let token = session
            .liveliness()
            .declare_token(monitors_key(&name, &me))
            .await
            .map_err(|e| zerr("declare liveliness token", e))?;
        let live: Arc<Mutex<BTreeSet<String>>> = Arc::default();
        let role = Role {
            me,
            shard: name.clone(),
            live: Arc::clone(&live),
            active,
            others,
            stats: Arc::clone(stats),
        };
        let watching = role.clone();
        let watch = session
            .liveliness()
            .declare_subscriber(monitors_key(&name, "*"))
            .history(true)
            .callback(move |sample| {
                let Some(rank) = sample.key_expr().as_str().rsplit('/').next() else {
                    return;
                };
                watching.update(rank, sample.kind() == SampleKind::Put);
            })
            .await
            .map_err(|e| zerr("declare liveliness subscriber", e))?;
        let replies = session
            .liveliness()
            .get(monitors_key(&name, "*"))
            .timeout(MONITORS_QUERY)
            .await
            .map_err(|e| zerr("liveliness get", e))?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                if let Some(rank) = sample.key_expr().as_str().rsplit('/').next() {
                    role.update(rank, true);
                }
            }
        }
        if !role.active.load(Ordering::Acquire) {
            log::warn!(
                "zenoh: standby for converters {:?}: another monitor publishes",
                config.converters.pattern()
            );
        }
        Ok(Standby {
            _token: token,
            _watch: watch,
        })
    }
}

/// What decides, on every change of the shard's tokens, whether this
/// monitor publishes.
#[derive(Clone)]
struct Role {
    me: String,
    shard: String,
    live: Arc<Mutex<BTreeSet<String>>>,
    active: Arc<AtomicBool>,
    others: Wake,
    stats: Arc<Stats>,
}

/// The sender thread of windows and boundaries, while it runs.
type Wake = Arc<Mutex<Option<std::sync::mpsc::SyncSender<Job>>>>;

impl Role {
    fn update(&self, rank: &str, alive: bool) {
        let Ok(mut live) = self.live.lock() else {
            return;
        };
        if alive {
            live.insert(rank.to_owned());
        } else {
            live.remove(rank);
        }
        let now = shard::is_active(&self.me, &live);
        let was = self.active.swap(now, Ordering::AcqRel);
        if now && !was {
            self.stats.takeovers.fetch_add(1, Ordering::Relaxed);
            log::warn!(
                "zenoh: {} takes over shard {} ({rank} gone)",
                self.me,
                self.shard
            );
            // What a late joiner needs from the new publisher: the
            // boundaries kept while following.
            if let Ok(Some(tx)) = self.others.lock().as_deref() {
                let _ = tx.try_send(Job::Republish);
            }
        } else if was && !now {
            log::warn!(
                "zenoh: {} follows in shard {} ({} publishes)",
                self.me,
                self.shard,
                live.first().map_or("?", String::as_str)
            );
        }
    }
}

/// What a sender thread is given.
enum Job {
    Put(Arc<Outbound>),
    /// Keep a boundary for queries without putting it (standby).
    Keep(Arc<Outbound>),
    /// Put every kept boundary (this monitor took over).
    Republish,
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

    fn keep(&self, msg: &Arc<Outbound>) {
        let _ = self.others.try_send(Job::Keep(Arc::clone(msg)));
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
    /// The node's id, on every put: which monitor produced it.
    attachment: ZBytes,
    /// Where this monitor's farm summary goes (per shard).
    summary_key: String,
}

impl Sender {
    fn run(mut self, rx: &std::sync::mpsc::Receiver<Job>) {
        while let Ok(job) = rx.recv() {
            let done = match job {
                Job::Put(msg) => self.put(&msg, true),
                Job::Keep(msg) => self.put(&msg, false),
                Job::Republish => self.republish(),
                Job::Forget(id) => {
                    self.outputs.retain(|(c, _), _| *c != id);
                    if let Some(Ok(mut map)) = self.store.as_ref().map(|s| s.lock()) {
                        map.retain(|(c, _), _| *c != id);
                    }
                    Ok(())
                }
            };
            if let Err(e) = done {
                self.stats.outbound_failed.fetch_add(1, Ordering::Relaxed);
                log::warn!("zenoh: {e}");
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
                Outbound::Summary(_) => (self.summary_key.clone(), Priority::Data),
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

    /// Encodes `msg`, keeps it if it is a boundary, and puts it if `send`.
    fn put(&mut self, msg: &Outbound, send: bool) -> Result<(), String> {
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
        if let (Outbound::Boundary(b), Some(store)) = (msg, &self.store) {
            let ke = KeyExpr::new(boundary_key(id)).map_err(|e| format!("{id}: {e}"))?;
            if let Ok(mut map) = store.lock() {
                map.insert(
                    (b.converter_id.clone(), b.ramp_rate.to_bits()),
                    (ke, b.ramp_rate, bytes.clone()),
                );
            }
        }
        if !send {
            return Ok(());
        }
        let attachment = self.attachment.clone();
        let publisher = self.publisher(msg)?;
        publisher
            .put(bytes)
            .attachment(attachment)
            .wait()
            .map_err(|e| format!("put {}: {e}", publisher.key_expr()))
    }

    /// Puts every kept boundary (after a takeover).
    fn republish(&mut self) -> Result<(), String> {
        let Some(store) = &self.store else {
            return Ok(());
        };
        let kept: Vec<(KeyExpr<'static>, Vec<u8>)> = match store.lock() {
            Ok(map) => map
                .values()
                .map(|(k, _, b)| (k.clone(), b.clone()))
                .collect(),
            Err(_) => return Ok(()),
        };
        for (ke, bytes) in kept {
            self.session
                .put(&ke, bytes)
                .encoding(Encoding::APPLICATION_CDR)
                .attachment(self.attachment.clone())
                .wait()
                .map_err(|e| format!("put {ke}: {e}"))?;
        }
        Ok(())
    }
}

fn answer_boundary_query(query: &Query, store: &BoundaryStore, attachment: &ZBytes) {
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
            .attachment(attachment.clone())
            .wait()
        {
            log::warn!("zenoh: boundary reply: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn get(c: &zenoh::Config, key: &str) -> serde_json::Value {
        serde_json::from_str(&c.get_json(key).expect(key)).expect("json")
    }

    fn file(name: &str, text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("tlroa-{name}-{}.json5", std::process::id()));
        std::fs::write(&p, text).expect("write config");
        p
    }

    #[test]
    fn without_a_file_a_loopback_peer_without_scouting() {
        let c = session_config(&Config::default()).unwrap();
        assert_eq!(get(&c, "mode"), "peer");
        assert_eq!(
            get(&c, "listen/endpoints"),
            serde_json::json!(["tcp/127.0.0.1:7447"])
        );
        assert_eq!(get(&c, "connect/endpoints"), serde_json::json!([]));
        assert_eq!(get(&c, "scouting/multicast/enabled"), false);
        assert_eq!(get(&c, "scouting/gossip/enabled"), false);
    }

    #[test]
    fn a_tls_endpoint_is_refused_with_the_reason_and_quic_is_not() {
        let flag = Config {
            zenoh_connect: vec!["tls/127.0.0.1:7447".into()],
            ..Config::default()
        };
        let e = session_config(&flag).unwrap_err().to_string();
        assert!(
            e.contains("\"tls/127.0.0.1:7447\"") && e.contains("#2557"),
            "{e}"
        );
        assert!(e.contains("quic/"), "{e}");
        // In a file too, per mode or not.
        let path = file(
            "tls",
            r#"{ mode: "peer", listen: { endpoints: { peer: ["tls/127.0.0.1:17004"] } } }"#,
        );
        let from_file = Config {
            zenoh_config_file: Some(path.clone()),
            zenoh_listen: vec![],
            ..Config::default()
        };
        let e = session_config(&from_file).unwrap_err().to_string();
        assert!(e.contains("tls/127.0.0.1:17004"), "{e}");
        let _ = std::fs::remove_file(path);
        // The deployment's configs, as shipped: QUIC, accepted.
        for role in ["monitor", "bench", "operator"] {
            let shipped = Config {
                zenoh_config_file: Some(
                    Path::new(env!("CARGO_MANIFEST_DIR"))
                        .join(format!("launch-scripts/deploy/{role}.json5")),
                ),
                zenoh_listen: vec![],
                ..Config::default()
            };
            let c = session_config(&shipped).unwrap_or_else(|e| panic!("{role}: {e}"));
            assert_eq!(
                get(&c, "connect/endpoints"),
                serde_json::json!(["quic/router.tlroa.invalid:7447"]),
                "{role}"
            );
        }
    }

    #[test]
    fn a_file_is_the_base_and_the_flags_go_on_top() {
        let path = file(
            "base",
            r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:17001"] },
                 scouting: { multicast: { enabled: true }, gossip: { enabled: true } },
                 transport: { link: { tx: { lease: 1234 } } } }"#,
        );
        let base = Config {
            zenoh_config_file: Some(path.clone()),
            zenoh_listen: vec![],
            ..Config::default()
        };
        let c = session_config(&base).unwrap();
        // The file's own settings stay …
        assert_eq!(get(&c, "mode"), "client");
        assert_eq!(
            get(&c, "connect/endpoints"),
            serde_json::json!(["tcp/127.0.0.1:17001"])
        );
        assert_eq!(get(&c, "transport/link/tx/lease"), 1234);
        assert_eq!(get(&c, "scouting/gossip/enabled"), true);
        // … but never multicast scouting.
        assert_eq!(get(&c, "scouting/multicast/enabled"), false);
        // Flags given replace the file's values.
        let over = Config {
            zenoh_mode: Some("peer".into()),
            zenoh_connect: vec!["tcp/127.0.0.1:17002".into()],
            zenoh_listen: vec!["tcp/127.0.0.1:17003".into()],
            ..base.clone()
        };
        let c = session_config(&over).unwrap();
        assert_eq!(get(&c, "mode"), "peer");
        assert_eq!(
            get(&c, "connect/endpoints"),
            serde_json::json!(["tcp/127.0.0.1:17002"])
        );
        assert_eq!(
            get(&c, "listen/endpoints"),
            serde_json::json!(["tcp/127.0.0.1:17003"])
        );
        assert_eq!(get(&c, "transport/link/tx/lease"), 1234);
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn zenoh_config_names_the_file_unless_one_is_given() {
        let env = Some(std::ffi::OsString::from("/etc/zenoh/farm.json5"));
        let none = Config::default();
        assert_eq!(
            config_file_or(&none, env.clone()),
            Some(PathBuf::from("/etc/zenoh/farm.json5"))
        );
        assert_eq!(config_file_or(&none, Some("".into())), None);
        assert_eq!(config_file_or(&none, None), None);
        let given = Config {
            zenoh_config_file: Some("mine.json5".into()),
            ..Config::default()
        };
        assert_eq!(
            config_file_or(&given, env),
            Some(PathBuf::from("mine.json5"))
        );
    }

    #[test]
    fn bad_files_and_modes_are_refused_clearly() {
        let missing = Config {
            zenoh_config_file: Some("/nonexistent/tlroa.json5".into()),
            ..Config::default()
        };
        let e = session_config(&missing).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/tlroa.json5"), "{e}");
        let router = file("router", r#"{ mode: "router" }"#);
        let e = session_config(&Config {
            zenoh_config_file: Some(router.clone()),
            zenoh_listen: vec![],
            ..Config::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("zenohd"), "{e}");
        let _ = std::fs::remove_file(router);
        let e = session_config(&Config {
            zenoh_mode: Some("router".into()),
            ..Config::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("peer or client"), "{e}");
        let e = session_config(&Config {
            zenoh_mode: Some("client".into()),
            ..Config::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("cannot listen"), "{e}");
    }
}

//! The monitor node: transports in, monitor, transports and observer out.
//!
//! Each measurement is pushed through the [`Monitor`] on the thread that
//! received it (a Zenoh callback, the ROS 2 reader task), under one mutex,
//! and its margin is handed straight to the transports' queues from there.
//! Nothing on that path waits: not for a window prediction, the logger, the
//! disk, or a slow subscriber. Around it:
//! - clearing-window predictions, 100 times the cost of a margin, run on a
//!   pool at nice 10 ([`Monitor::defer_windows`]); one that is not back
//!   when its measurement comes is applied at the first measurement after
//!   it is (late windows go out late, margins never do);
//! - the observer (the Rerun logger) runs on its own thread, fed in order
//!   through a bounded queue; what does not fit is dropped and counted;
//! - the TLRoA tables, one per distinct key (settings + operating point,
//!   shared by identical converters), come from the on-disk cache or are
//!   computed and stored on a pool while the transports are already up
//!   (asked for by the monitor: at start-up for every profile of the farm,
//!   when a converter's operating point drifts); the control thread hands
//!   each to the monitor between two measurements, which gives it to the
//!   converters of that key only, and ends the node on shutdown.

use std::future::Future;
use std::path::PathBuf;
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use crate::model::Settings;
use crate::monitor::farm::Farm;
use crate::monitor::intake::SourceCounts;
use crate::monitor::profile::Profile;
use crate::monitor::tables::{TableKey, TableRequest};
use crate::monitor::{
    Event, Monitor, MonitorConfig, Observer, Output, Received, Stats, WindowsResult,
};
use crate::table::{cache, TlroaTable};
use crate::transport::{self, Inbound, InboundQueue, Outbound, Publisher, Source, StatsSnapshot};
use crate::wire::ConverterMeasurement;

/// Everything the node needs to run.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// The converters' parameters, unless `farm` says otherwise.
    pub settings: Settings,
    /// Thresholds (unless `farm` says otherwise) and the farm-wide limits.
    pub monitor: MonitorConfig,
    /// Per-converter profiles; `None`: every converter gets `settings` and
    /// `monitor`.
    pub farm: Option<Farm>,
    pub transport: transport::Config,
    /// Where TLRoA tables are cached; `None` computes every time.
    pub cache_dir: Option<PathBuf>,
    /// Measurements queued for the observer (the logger) at most; what does
    /// not fit is not observed (counted: [`NodeReport::observer_dropped`]).
    pub observer_queue: usize,
    /// A table whose ramp rates are not all done this long after the first
    /// is served as it stands meanwhile ([`PARTIAL_TABLE_AFTER`]).
    pub partial_table_after: Duration,
}

/// What the node did, for the final report.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeReport {
    pub monitor: Stats,
    pub transport: StatsSnapshot,
    pub measurements: u64,
    pub margins_published: u64,
    pub windows_published: u64,
    /// Margins of measurements whose converter had no table yet (not known).
    pub before_table: u64,
    /// Converters that took a table from the background (a first one, or
    /// a new one after a drift).
    pub tables_swapped: u64,
    /// Farm summaries published.
    pub summaries_published: u64,
    /// Distinct tables computed (one per key).
    pub tables_computed: u64,
    /// Distinct tables loaded from the cache.
    pub tables_loaded: u64,
    /// Tables that failed (no ramp rate could be computed).
    pub tables_failed: u64,
    /// Tables served in part while a slow ramp rate was still computed.
    pub tables_partial: u64,
    /// Seconds from start until every table asked for at start-up was
    /// ready (NaN if some never was).
    pub tables_ready_s: f64,
    pub events: u64,
    /// Time each margin spent in the node, from the transport's receive
    /// callback (payload decoded) until the margin was handed back to the
    /// transports: the node's own share of the end-to-end latency.
    pub residence: Residence,
    /// Window predictions not back when their measurement came (the machine
    /// is short of CPU): they went out late.
    pub windows_late: u64,
    /// Measurements the observer (the logger) was too slow to take.
    pub observer_dropped: u64,
    /// Margins that said a converter's data is stale (not in
    /// `margins_published`, which counts the margins of measurements).
    pub stale_margins: u64,
    /// Per transport: what arrived, and the gaps in its own sequence.
    pub sources: Vec<(&'static str, SourceCounts)>,
}

impl NodeReport {
    /// Accepted measurements per distinct sample offered (accepted +
    /// missing + late + rejected), in [0, 1]; NaN before any.
    pub fn accepted_share(&self) -> f64 {
        let m = &self.monitor;
        let offered = m.accepted + m.missing + m.rejected();
        m.accepted as f64 / offered as f64
    }
}

/// Percentiles of the node's residence time [µs].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Residence {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// Residence times at 1 % precision from 1 µs to 10 s.
struct ResidenceHistogram(hdrhistogram::Histogram<u64>);

impl ResidenceHistogram {
    fn new() -> Self {
        ResidenceHistogram(
            hdrhistogram::Histogram::new_with_bounds(1, 10_000_000, 2).expect("valid bounds"),
        )
    }

    fn record(&mut self, since: Instant) {
        let us = since.elapsed().as_micros().clamp(1, 10_000_000) as u64;
        self.0.saturating_record(us);
    }

    fn summary(&self) -> Residence {
        let h = &self.0;
        if h.is_empty() {
            return Residence::default();
        }
        Residence {
            count: h.len(),
            p50_us: h.value_at_quantile(0.5) as f64,
            p99_us: h.value_at_quantile(0.99) as f64,
            max_us: h.max() as f64,
        }
    }
}

/// Progress and status lines for people (the binary prints them).
pub trait Status: Send {
    fn line(&mut self, text: &str);
}

impl<F: FnMut(&str) + Send> Status for F {
    fn line(&mut self, text: &str) {
        self(text)
    }
}

/// What reaches the control thread.
enum Control {
    /// Boxed: large beside the other variant.
    Table(Box<TableDone>),
    Stop,
}

/// A table job's end, or what it has so far.
struct TableDone {
    key: TableKey,
    from_cache: bool,
    result: Result<TlroaTable, crate::Error>,
    /// Some ramp rates are still being computed (the job goes on).
    partial: bool,
}

impl TableDone {
    /// To the control thread (gone when the node stops: nothing to do).
    fn send(self, tx: &mpsc::Sender<Control>) {
        let _ = tx.send(Control::Table(Box::new(self)));
    }
}

/// The default of [`NodeOptions::partial_table_after`]: most tables' ramp
/// rates finish within milliseconds of each other, one that is slow to
/// trace or to fail takes seconds.
pub const PARTIAL_TABLE_AFTER: Duration = Duration::from_millis(300);

/// What the observer thread is given, in the order it happened.
enum Observed {
    Table(Arc<TlroaTable>),
    Measurement(Box<(ConverterMeasurement, Output)>),
    /// Between measurements: staleness, eviction.
    Status(Box<Output>),
}

/// The transports hand each measurement to the worker on their own thread.
struct ToMonitor(Arc<Mutex<Worker>>);

impl InboundQueue for ToMonitor {
    fn offer(&self, msg: Inbound, from: Source) -> bool {
        let received = Instant::now();
        match self.0.lock() {
            Ok(mut w) if !w.stopped => {
                w.inbound(msg, from, received);
                true
            }
            // Stopped, or a panic poisoned the worker: not taken (counted
            // as dropped by the transport).
            _ => false,
        }
    }

    fn feed_gone(&self, converter_id: &str) {
        if let Ok(mut w) = self.0.lock() {
            if !w.stopped {
                w.feed_gone(converter_id);
            }
        }
    }
}

/// Run until `shutdown` resolves; returns what happened.
pub async fn run(
    opts: NodeOptions,
    observer: Option<Box<dyn Observer>>,
    status: impl Status + 'static,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<NodeReport> {
    let (ctl_tx, ctl_rx) = mpsc::channel();
    let (observer_tx, observer_thread) = match observer {
        Some(o) => {
            let (tx, rx) = mpsc::sync_channel(opts.observer_queue.max(1));
            let t = std::thread::Builder::new()
                .name("tlroa-observer".into())
                .spawn(move || observe(o, &rx))?;
            (Some(tx), Some(t))
        }
        None => (None, None),
    };
    let farm = match opts.farm.clone() {
        Some(f) => f,
        None => Farm::uniform(Profile::new(opts.settings.clone(), opts.monitor.clone())?),
    };
    let mut monitor = Monitor::farm(farm, opts.monitor.clone());
    monitor.defer_windows();
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get().min(4));
    let table_pool = |name: &'static str, nice: i32| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(move |i| format!("{name}-{i}"))
            .start_handler(move |_| set_nice(nice))
            .build()
    };
    let worker = Arc::new(Mutex::new(Worker {
        opts,
        publisher: None,
        observer: observer_tx,
        status: Box::new(status),
        stopped: false,
        to_control: ctl_tx.clone(),
        monitor,
        tables_pool: table_pool("tlroa-table", 0)?,
        retable_pool: table_pool("tlroa-retable", RECOMPUTE_NICE)?,
        tables_asked: 0,
        tables_done: 0,
        startup_tables: 0,
        next_summary_s: 0.0,
        report: NodeReport {
            tables_ready_s: f64::NAN,
            ..NodeReport::default()
        },
        started: Instant::now(),
        residence: ResidenceHistogram::new(),
        windows: mpsc::channel(),
        windows_pool: rayon::ThreadPoolBuilder::new()
            .num_threads(std::thread::available_parallelism().map_or(2, |n| n.get().min(4)))
            .thread_name(|i| format!("tlroa-windows-{i}"))
            .start_handler(|_| set_nice(WINDOWS_NICE))
            .build()?,
    }));
    let transport_cfg = lock(&worker).opts.transport.clone();
    let publisher = transport::start(&transport_cfg, ToMonitor(Arc::clone(&worker))).await?;
    lock(&worker).start(publisher.clone());

    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let control = Arc::clone(&worker);
    std::thread::Builder::new()
        .name("tlroa-control".into())
        .spawn(move || {
            loop {
                match ctl_rx.recv_timeout(LIVENESS_TICK) {
                    Ok(Control::Table(t)) => lock(&control).table(*t),
                    Ok(Control::Stop) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                }
                let mut w = lock(&control);
                w.liveness();
                w.summary();
            }
            let _ = done_tx.send(lock(&control).finish());
        })?;
    shutdown.await;
    let _ = ctl_tx.send(Control::Stop);
    let mut report = done_rx
        .await
        .map_err(|_| anyhow::anyhow!("the node's control thread panicked"))?;
    report.transport = publisher.stats_with_transports().await;
    // The worker (and its publisher clone) goes with the transports' last
    // callbacks; ours closes them.
    drop(worker);
    publisher.close().await;
    if let Some(t) = observer_thread {
        let _ = tokio::task::spawn_blocking(move || t.join()).await;
    }
    Ok(report)
}

/// How often the control thread looks for stale converters: a dead feed is
/// published as stale within this of the staleness timeout.
const LIVENESS_TICK: Duration = Duration::from_millis(5);

/// The worker even if a panic poisoned its mutex (for the final report).
fn lock(w: &Mutex<Worker>) -> std::sync::MutexGuard<'_, Worker> {
    w.lock().unwrap_or_else(|p| p.into_inner())
}

/// How often the observer thread checkpoints what it has observed (the
/// recording on disk): a node killed outright loses at most this much of
/// what the logger had taken, plus what was still queued for it.
const CHECKPOINT_PERIOD: Duration = Duration::from_millis(500);

/// The observer thread: everything in order, a checkpoint every
/// [`CHECKPOINT_PERIOD`], then flush.
fn observe(mut o: Box<dyn Observer>, rx: &mpsc::Receiver<Observed>) {
    let mut checkpointed = Instant::now();
    loop {
        let left = CHECKPOINT_PERIOD.saturating_sub(checkpointed.elapsed());
        match rx.recv_timeout(left) {
            Ok(Observed::Table(t)) => o.table(&t),
            Ok(Observed::Measurement(b)) => o.measurement(&b.0, &b.1),
            Ok(Observed::Status(out)) => o.status(&out),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if checkpointed.elapsed() >= CHECKPOINT_PERIOD {
            o.checkpoint();
            checkpointed = Instant::now();
        }
    }
    o.flush();
}

/// The calling thread's `nice` value (Linux; best effort elsewhere).
///
/// The node's background work runs below the receive threads: the window
/// predictions at nice 10, a table recomputed while one is in use at nice
/// 15. Not `SCHED_IDLE`: that gets no CPU at all while other processes keep
/// both cores busy (no window published in a whole fault once the node
/// stopped waiting for them, a first table took 36 s instead of 0.1 s under
/// a CPU hog). At a positive nice a receive thread that wakes still
/// preempts them at once, and they still make progress.
fn set_nice(nice: i32) {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain syscalls on the calling thread.
        let rc = unsafe {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS, tid, nice)
        };
        if rc != 0 {
            log::debug!("nice {nice}: {}", std::io::Error::last_os_error());
        }
    }
}

/// The window predictions' `nice`.
const WINDOWS_NICE: i32 = 10;
/// A table recomputed for a drift while another is in use (the tables of
/// start-up and of new converters at normal priority: until they are
/// ready, their converters are not known).
const RECOMPUTE_NICE: i32 = 15;

/// The node's state, behind one mutex.
struct Worker {
    opts: NodeOptions,
    /// Set once the transports are up.
    publisher: Option<Publisher>,
    observer: Option<mpsc::SyncSender<Observed>>,
    status: Box<dyn Status>,
    stopped: bool,
    /// For the table threads' results.
    to_control: mpsc::Sender<Control>,
    monitor: Monitor,
    /// Tables of start-up and new converters (normal priority) …
    tables_pool: rayon::ThreadPool,
    /// … and of drifts (nice 15).
    retable_pool: rayon::ThreadPool,
    /// Table jobs started and finished (the start-up progress line).
    tables_asked: u64,
    tables_done: u64,
    /// Jobs asked for at start-up, before any measurement.
    startup_tables: u64,
    /// When the next farm summary is due [s on the node's clock].
    next_summary_s: f64,
    report: NodeReport,
    /// The node's clock starts here (arrival times, staleness).
    started: Instant,
    residence: ResidenceHistogram,
    /// Deferred window predictions come back here.
    windows: (mpsc::Sender<WindowsResult>, mpsc::Receiver<WindowsResult>),
    /// Its own pool: a table computation on the global one must not hold
    /// the predictions up.
    windows_pool: rayon::ThreadPool,
}

impl Worker {
    fn start(&mut self, publisher: Publisher) {
        self.status.line(&format!(
            "transports up: {} (loopback unless configured otherwise)",
            publisher.transports().join(", ")
        ));
        self.publisher = Some(publisher);
        let requests = self.monitor.prefetch();
        self.startup_tables = requests.len() as u64;
        self.status.line(&format!(
            "computing {} TLRoA table(s) in the background (one per distinct converter profile; cached ones are loaded)",
            requests.len()
        ));
        for r in requests {
            self.spawn_table(r);
        }
    }

    fn finish(&mut self) -> NodeReport {
        self.stopped = true;
        let m = &self.monitor;
        self.report.monitor = m.stats().clone();
        self.report.sources = Source::ALL
            .iter()
            .map(|s| (s.name(), m.stats().sources[s.index()]))
            .collect();
        // Closing the channel lets the observer flush and end.
        self.observer = None;
        self.publisher = None;
        self.report.residence = self.residence.summary();
        self.report.clone()
    }

    fn publish(&self, msg: Outbound) {
        if let Some(p) = &self.publisher {
            p.publish(msg);
        }
    }

    /// Hand `x` to the observer if its queue has room (never waits).
    fn observe(&mut self, x: Observed) {
        if let Some(tx) = &self.observer {
            match tx.try_send(x) {
                Ok(()) => {}
                Err(mpsc::TrySendError::Full(_)) => self.report.observer_dropped += 1,
                Err(mpsc::TrySendError::Disconnected(_)) => self.observer = None,
            }
        }
    }

    /// Staleness and eviction, on the node's clock: stale margins out,
    /// events to the status lines and the observer, evicted converters
    /// forgotten by the transports.
    fn liveness(&mut self) {
        let outs = self.monitor.liveness(self.started.elapsed().as_secs_f64());
        for out in outs {
            self.status_output(out);
        }
    }

    /// The farm summary when it is due: 10 Hz, 100 Hz while any converter
    /// is in a fault (kept on a schedule, so the control thread's 5 ms tick
    /// does not stretch the period).
    fn summary(&mut self) {
        let now = self.started.elapsed().as_secs_f64();
        if now < self.next_summary_s || self.monitor.converter_ids().next().is_none() {
            return;
        }
        let s = self.monitor.summary();
        self.next_summary_s = (self.next_summary_s + s.period_s()).max(now);
        self.report.summaries_published += 1;
        self.publish(Outbound::Summary(s));
    }

    /// A feed said it is gone: its converter is stale now, not after its
    /// silence timeout.
    fn feed_gone(&mut self, converter_id: &str) {
        let now_s = self.started.elapsed().as_secs_f64();
        if let Some(out) = self.monitor.mark_stale(converter_id, now_s) {
            self.status_output(out);
        }
    }

    /// Publish and announce an output made between measurements.
    fn status_output(&mut self, out: Output) {
        if let Some(p) = &self.publisher {
            if let Some(margin) = &out.margin {
                self.report.stale_margins += 1;
                p.publish(Outbound::Margin(margin.clone()));
            }
            for e in &out.events {
                self.report.events += 1;
                if let Event::Evicted { converter_id, .. } = e {
                    p.forget(converter_id);
                }
            }
        }
        for e in &out.events {
            self.status.line(&e.to_string());
        }
        self.observe(Observed::Status(Box::new(out)));
    }

    /// Load or compute the table of a request on a pool (a drift's at
    /// nice 15), off every lock, store a computed one in the cache there,
    /// then hand it to the control thread. The monitor asks for each key once.
    fn spawn_table(&mut self, r: TableRequest) {
        self.tables_asked += 1;
        let tx = self.to_control.clone();
        let cache_dir = self.opts.cache_dir.clone();
        let partial_after = self.opts.partial_table_after;
        let pool = if r.drift {
            &self.retable_pool
        } else {
            &self.tables_pool
        };
        pool.spawn(move || {
            let TableRequest {
                key,
                settings,
                drift,
            } = r;
            // The latest partial table not yet sent, and whether the job
            // is over: sends happen under this lock, so a partial table
            // never arrives after the whole one.
            let state: Arc<Mutex<(bool, Option<TlroaTable>)>> = Arc::default();
            let done = |from_cache, result| {
                let mut st = state.lock().unwrap_or_else(|p| p.into_inner());
                st.0 = true;
                TableDone {
                    key: key.clone(),
                    from_cache,
                    result,
                    partial: false,
                }
                .send(&tx);
            };
            if let Some(dir) = &cache_dir {
                match cache::load(dir, &settings) {
                    cache::Lookup::Hit(t) => return done(true, Ok(*t)),
                    cache::Lookup::Unusable(why) => {
                        log::warn!(
                            "the cached TLRoA table cannot be used ({why}): computing it again"
                        )
                    }
                    cache::Lookup::Miss => {}
                }
            }
            // A drifted converter keeps its whole table until the new one
            // is whole; at start the ramp rates that are ready are served.
            let on_partial = |t: TlroaTable| {
                if drift {
                    return;
                }
                state.lock().unwrap_or_else(|p| p.into_inner()).1 = Some(t);
                let (state, tx, key) = (Arc::clone(&state), tx.clone(), key.clone());
                std::thread::spawn(move || {
                    std::thread::sleep(partial_after);
                    let mut st = state.lock().unwrap_or_else(|p| p.into_inner());
                    if let (false, Some(t)) = (st.0, st.1.take()) {
                        TableDone {
                            key,
                            from_cache: false,
                            result: Ok(t),
                            partial: true,
                        }
                        .send(&tx);
                    }
                });
            };
            let result = TlroaTable::compute_progressive(
                &settings.system(),
                &settings.scenario(),
                &on_partial,
            );
            // (A failed ramp rate too: its failure is as repeatable.)
            if let (Ok(table), Some(dir)) = (&result, &cache_dir) {
                if let Err(e) = cache::store(dir, &settings, table) {
                    log::warn!("could not cache the table: {e}");
                }
            }
            done(false, result);
        });
    }

    /// A table job ended: give the table to the monitor (its converters
    /// take it), say so, announce the boundaries of the converters whose
    /// table changed.
    fn table(&mut self, done: TableDone) {
        if done.partial {
            return self.partial_table(done);
        }
        self.tables_done += 1;
        let progress = format!("{} of {}", self.tables_done, self.tables_asked);
        let key = done.key;
        let result = match done.result {
            Ok(t) => {
                if done.from_cache {
                    self.report.tables_loaded += 1;
                } else {
                    self.report.tables_computed += 1;
                }
                let how = if done.from_cache {
                    "loaded from the cache"
                } else {
                    "ready"
                };
                self.status.line(&format!(
                    "TLRoA table {how} ({progress}): {}",
                    describe(&t, done.from_cache)
                ));
                Ok(Arc::new(t))
            }
            Err(e) => {
                self.report.tables_failed += 1;
                self.status.line(&format!(
                    "TLRoA table failed ({progress}): {e}; its converters are not known"
                ));
                Err(e.to_string())
            }
        };
        if self.tables_done >= self.startup_tables && self.report.tables_ready_s.is_nan() {
            self.report.tables_ready_s = self.started.elapsed().as_secs_f64();
            if self.startup_tables > 1 {
                self.status.line(&format!(
                    "all {} start-up TLRoA tables done after {:.2} s",
                    self.startup_tables, self.report.tables_ready_s
                ));
            }
        }
        if let Ok(t) = &result {
            self.observe(Observed::Table(Arc::clone(t)));
        }
        self.hand_over(&key, result);
    }

    /// Give a table to the monitor; announce the boundaries of the
    /// converters that took it.
    fn hand_over(&mut self, key: &TableKey, result: Result<Arc<TlroaTable>, String>) {
        let changed = self.monitor.table_ready(key, result);
        for id in changed {
            self.report.tables_swapped += 1;
            for b in self.monitor.boundaries(&id) {
                self.publish(Outbound::Boundary(b));
            }
        }
    }

    /// Some ramp rates of a table are ready, others still computed: its
    /// converters are served with these meanwhile (the others not known),
    /// and take the whole table when it comes.
    fn partial_table(&mut self, done: TableDone) {
        let Ok(t) = done.result else {
            return;
        };
        self.report.tables_partial += 1;
        self.status.line(&format!(
            "TLRoA table partly ready, served meanwhile: {}",
            describe(&t, false)
        ));
        let t = Arc::new(t);
        self.observe(Observed::Table(Arc::clone(&t)));
        self.hand_over(&done.key, Ok(t));
    }

    fn inbound(&mut self, inbound: Inbound, from: Source, received: Instant) {
        if self.publisher.is_none() {
            // Before the transports are all up: nowhere to publish yet.
            self.report.before_table += 1;
            return;
        }
        let m = &mut self.monitor;
        let meas = match inbound {
            Inbound::Undecodable { transport, error } => {
                m.count_undecodable();
                log::debug!("{transport}: {error}");
                return;
            }
            Inbound::Measurement(meas) => meas,
        };
        self.report.measurements += 1;
        // Window predictions that came back since (never waited for).
        while let Ok(r) = self.windows.1.try_recv() {
            m.windows_ready(r);
        }
        let at = Received {
            at_s: received.duration_since(self.started).as_secs_f64(),
            source: from.index(),
        };
        let mut out = m.receive(&meas, at);
        self.report.windows_late += u64::from(out.windows_late);
        if let Some(job) = out.windows_job.take() {
            let tx = self.windows.0.clone();
            self.windows_pool.spawn(move || {
                let _ = tx.send(job.run());
            });
        }
        let requests = std::mem::take(&mut out.table_requests);
        let publisher = self.publisher.as_ref().expect("set before any measurement");
        if out.new_converter || out.table_changed {
            for b in m.boundaries(&meas.converter_id) {
                publisher.publish(Outbound::Boundary(b));
            }
        }
        // Out before the observer and the status lines: the margin is what
        // the operator waits for. Copied only when the observer wants it too.
        let observed = self.observer.is_some();
        let margin = if observed {
            out.margin.clone()
        } else {
            out.margin.take()
        };
        if let Some(margin) = margin {
            self.report.margins_published += 1;
            if margin.data_status == crate::wire::StabilityMargin::DATA_NOT_KNOWN {
                self.report.before_table += 1;
            }
            publisher.publish(Outbound::Margin(margin));
            self.residence.record(received);
        }
        let windows = if observed {
            out.windows.clone()
        } else {
            std::mem::take(&mut out.windows)
        };
        for w in windows {
            self.report.windows_published += 1;
            publisher.publish(Outbound::Windows(w));
        }
        for e in &out.events {
            self.report.events += 1;
            if !matches!(e, Event::Rejected { .. }) {
                self.status.line(&e.to_string());
            }
        }
        if observed {
            self.observe(Observed::Measurement(Box::new((meas, out))));
        }
        for r in requests {
            self.spawn_table(r);
        }
    }
}

/// One line about a table: per ramp rate its samples and time, or why not.
fn describe(t: &TlroaTable, from_cache: bool) -> String {
    let ramps: Vec<String> = t
        .ramps()
        .map(|r| match r {
            Ok(e) if from_cache => format!("{:.1} kA/s", e.ramp_a_per_s / 1e3),
            Ok(e) => format!(
                "{:.1} kA/s: {} samples, {:.0} ms",
                e.ramp_a_per_s / 1e3,
                e.tlroa.samples(),
                e.tlroa.compute_ms
            ),
            Err(f) => format!("{:.1} kA/s NOT KNOWN: {}", f.ramp_a_per_s / 1e3, f.reason),
        })
        .collect();
    ramps.join("; ")
}

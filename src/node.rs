//! The monitor node: transports in, monitor, transports and observer out.
//!
//! The monitor runs on its own OS thread, fed by one bounded std channel
//! that the transports' receive callbacks offer into directly: a
//! measurement reaches [`Monitor::push`] one thread wake-up after it left
//! the network, and its margin goes back out from the same thread (Zenoh
//! puts synchronously). Clearing-window predictions, 100 times the cost of
//! a margin, run on rayon's pool ([`Monitor::defer_windows`]) and come back
//! before the measurement that applies them. The TLRoA table comes from the
//! on-disk cache or is computed on a background thread while the
//! transports are already up; a table for a drifted operating point is
//! computed the same way and swapped in between two measurements.

use std::future::Future;
use std::path::PathBuf;
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use crate::model::Settings;
use crate::monitor::{Event, Monitor, MonitorConfig, Observer, Stats, WindowsResult};
use crate::table::{cache, TlroaTable};
use crate::transport::{self, Inbound, InboundQueue, Outbound, Publisher, StatsSnapshot};

/// Everything the node needs to run.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub settings: Settings,
    pub monitor: MonitorConfig,
    pub transport: transport::Config,
    /// Where TLRoA tables are cached; `None` computes every time.
    pub cache_dir: Option<PathBuf>,
    /// Inbound queue length: the node never drops while it keeps up.
    pub inbound_queue: usize,
}

/// What the node did, for the final report.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeReport {
    pub monitor: Stats,
    pub transport: StatsSnapshot,
    pub measurements: u64,
    pub margins_published: u64,
    pub windows_published: u64,
    /// Measurements that arrived before the first table was ready.
    pub before_table: u64,
    pub tables_swapped: u64,
    pub events: u64,
    /// Time each margin spent in the node, from the transport's receive
    /// callback (payload decoded) until the margin was handed back to the
    /// transports: the node's own share of the end-to-end latency.
    pub residence: Residence,
    /// Measurements that had to wait for their window prediction (it was
    /// late: the machine is short of CPU).
    pub windows_waited: u64,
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

/// What reaches the monitor thread, in arrival order.
enum Input {
    /// With the instant the transport handed it over.
    Inbound(Inbound, Instant),
    /// Boxed: rare, and large beside a measurement.
    Table(Box<(Settings, Result<TlroaTable, crate::Error>)>),
    /// Work off what arrived before, then end.
    Stop,
}

/// The transports offer straight into the monitor thread's queue.
struct ToMonitor(mpsc::SyncSender<Input>);

impl InboundQueue for ToMonitor {
    fn offer(&self, msg: Inbound) -> bool {
        self.0.try_send(Input::Inbound(msg, Instant::now())).is_ok()
    }
}

/// Run until `shutdown` resolves; returns what happened.
pub async fn run(
    opts: NodeOptions,
    observer: Option<Box<dyn Observer>>,
    status: impl Status + 'static,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<NodeReport> {
    let (tx, rx) = mpsc::sync_channel(opts.inbound_queue.max(1));
    let publisher = transport::start(&opts.transport, ToMonitor(tx.clone())).await?;
    let (done_tx, done_rx) = tokio::sync::oneshot::channel();
    let worker = Worker {
        opts,
        publisher: publisher.clone(),
        observer,
        status,
        to_self: tx.clone(),
        monitor: None,
        recomputing: false,
        report: NodeReport::default(),
        residence: ResidenceHistogram::new(),
        windows: mpsc::channel(),
        windows_pool: rayon::ThreadPoolBuilder::new()
            .num_threads(std::thread::available_parallelism().map_or(2, |n| n.get().min(4)))
            .thread_name(|i| format!("tlroa-windows-{i}"))
            .start_handler(|_| background_priority())
            .build()?,
    };
    std::thread::Builder::new()
        .name("tlroa-monitor".into())
        .spawn(move || {
            let _ = done_tx.send(worker.run(&rx));
        })?;
    tokio::pin!(done_rx);
    let ended = tokio::select! {
        () = shutdown => None,
        r = &mut done_rx => Some(r),
    };
    let result = match ended {
        Some(r) => r,
        None => {
            // A full queue makes this send wait for the monitor to drain it.
            let _ = tokio::task::spawn_blocking(move || tx.send(Input::Stop).is_ok()).await;
            done_rx.await
        }
    };
    let mut report = result.map_err(|_| anyhow::anyhow!("the monitor thread panicked"))?;
    report.transport = publisher.stats();
    publisher.close().await;
    Ok(report)
}

/// Lowest CPU priority for the calling thread (Linux `SCHED_IDLE`): the
/// window predictions and table computations yield the core to the monitor
/// thread the moment a measurement wakes it. On two cores, at normal
/// priority, they held the margins up to 0.9 ms at p99 (measured with the
/// latency bench); best effort elsewhere.
fn background_priority() {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: plain syscall on the calling thread with a valid param.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
        if rc != 0 {
            log::debug!("SCHED_IDLE: {}", std::io::Error::last_os_error());
        }
    }
}

/// The monitor thread's state.
struct Worker<S> {
    opts: NodeOptions,
    publisher: Publisher,
    observer: Option<Box<dyn Observer>>,
    status: S,
    /// For the table threads' results.
    to_self: mpsc::SyncSender<Input>,
    monitor: Option<Monitor>,
    recomputing: bool,
    report: NodeReport,
    residence: ResidenceHistogram,
    /// Deferred window predictions come back here.
    windows: (mpsc::Sender<WindowsResult>, mpsc::Receiver<WindowsResult>),
    /// Its own pool: a table computation on the global one must not hold
    /// the predictions up.
    windows_pool: rayon::ThreadPool,
}

impl<S: Status> Worker<S> {
    fn run(mut self, rx: &mpsc::Receiver<Input>) -> NodeReport {
        self.status.line(&format!(
            "transports up: {} (loopback unless configured otherwise)",
            self.publisher.transports().join(", ")
        ));
        let cached = self
            .opts
            .cache_dir
            .as_deref()
            .and_then(|d| cache::load(d, &self.opts.settings));
        if let Some(t) = cached {
            self.status.line("TLRoA table loaded from the cache");
            let mut m = Monitor::new(Arc::new(t), self.opts.monitor.clone());
            m.defer_windows();
            if let Some(o) = self.observer.as_mut() {
                o.table(m.table());
            }
            self.monitor = Some(m);
        } else {
            self.status.line(&format!(
                "computing the TLRoA table for {} ramp rate(s) in the background",
                self.opts.settings.ramp_ka_per_s.len()
            ));
            self.spawn_table(self.opts.settings.clone());
        }
        // Ends on Stop; the senders (ours, the transports') outlive the loop.
        while let Ok(input) = rx.recv() {
            match input {
                Input::Stop => break,
                Input::Table(t) => {
                    let (settings, result) = *t;
                    self.table(settings, result)
                }
                Input::Inbound(inbound, received) => self.inbound(inbound, received),
            }
        }
        if let Some(m) = &self.monitor {
            self.report.monitor = m.stats().clone();
        }
        if let Some(o) = self.observer.as_mut() {
            o.flush();
        }
        self.report.residence = self.residence.summary();
        self.report
    }

    fn spawn_table(&self, settings: Settings) {
        let tx = self.to_self.clone();
        let spawned = std::thread::Builder::new()
            .name("tlroa-table".into())
            .spawn(move || {
                background_priority();
                let r = TlroaTable::compute(&settings.system(), &settings.scenario(), &|_| {});
                let _ = tx.send(Input::Table(Box::new((settings, r))));
            });
        if let Err(e) = spawned {
            let _ = self.to_self.try_send(Input::Table(Box::new((
                self.opts.settings.clone(),
                Err(crate::Error::Config(format!(
                    "no thread for the table: {e}"
                ))),
            ))));
        }
    }

    fn table(&mut self, settings: Settings, result: Result<TlroaTable, crate::Error>) {
        self.recomputing = false;
        let table = match result {
            Ok(t) => t,
            Err(e) => {
                self.status.line(&format!("TLRoA table failed: {e}"));
                return;
            }
        };
        if let Some(dir) = &self.opts.cache_dir {
            if let Err(e) = cache::store(dir, &settings, &table) {
                self.status.line(&format!("could not cache the table: {e}"));
            }
        }
        let samples: Vec<String> = table
            .entries
            .iter()
            .map(|e| {
                format!(
                    "{:.1} kA/s: {} samples, {:.0} ms",
                    e.ramp_a_per_s / 1e3,
                    e.tlroa.samples(),
                    e.tlroa.compute_ms
                )
            })
            .collect();
        self.status
            .line(&format!("TLRoA table ready ({})", samples.join("; ")));
        let table = Arc::new(table);
        match &mut self.monitor {
            Some(m) => {
                m.swap_table(table);
                self.report.tables_swapped += 1;
            }
            None => {
                let mut m = Monitor::new(table, self.opts.monitor.clone());
                m.defer_windows();
                self.monitor = Some(m);
            }
        }
        let m = self.monitor.as_ref().expect("set above");
        if let Some(o) = self.observer.as_mut() {
            o.table(m.table());
        }
        for id in m.converter_ids() {
            for b in m.boundaries(id) {
                self.publisher.publish(Outbound::Boundary(b));
            }
        }
    }

    fn inbound(&mut self, inbound: Inbound, received: Instant) {
        let Some(m) = self.monitor.as_mut() else {
            self.report.before_table += 1;
            return;
        };
        let meas = match inbound {
            Inbound::Undecodable { transport, error } => {
                m.count_undecodable();
                log::debug!("{transport}: {error}");
                return;
            }
            Inbound::Measurement(meas) => meas,
        };
        self.report.measurements += 1;
        while let Ok(r) = self.windows.1.try_recv() {
            m.windows_ready(r);
        }
        // The prediction this measurement applies must be in: wait for it
        // (it had windows_delay_s; a dead job is given up after a second).
        let mut waited = false;
        while let Some(seq) = m.waiting_for(&meas) {
            waited = true;
            match self.windows.1.recv_timeout(Duration::from_secs(1)) {
                Ok(r) => m.windows_ready(r),
                Err(_) => {
                    log::warn!("{}: window prediction {seq} lost", meas.converter_id);
                    m.windows_ready(WindowsResult::abandoned(&meas.converter_id, seq));
                }
            }
        }
        self.report.windows_waited += u64::from(waited);
        let mut out = m.push(&meas);
        if let Some(job) = out.windows_job.take() {
            let tx = self.windows.0.clone();
            self.windows_pool.spawn(move || {
                let _ = tx.send(job.run());
            });
        }
        if out.new_converter {
            for b in m.boundaries(&meas.converter_id) {
                self.publisher.publish(Outbound::Boundary(b));
            }
        }
        // Out before the observer and the status lines: the margin is what
        // the operator waits for.
        if let Some(margin) = out.margin.clone() {
            self.report.margins_published += 1;
            self.publisher.publish(Outbound::Margin(margin));
            self.residence.record(received);
        }
        for w in &out.windows {
            self.report.windows_published += 1;
            self.publisher.publish(Outbound::Windows(w.clone()));
        }
        if let Some(o) = self.observer.as_mut() {
            o.measurement(&meas, &out);
        }
        let mut drift = None;
        for e in &out.events {
            self.report.events += 1;
            match e {
                Event::TableRequested { pre_fault, .. } => drift = Some(*pre_fault),
                Event::Rejected { .. } => {}
                other => self.status.line(&describe(other)),
            }
        }
        if let Some(pre_fault) = drift.filter(|_| !self.recomputing) {
            self.recomputing = true;
            let mut s = self.opts.settings.clone();
            let ib = m.table().params.base.current_peak_a;
            s.pre_id_pu = pre_fault.i_d_a / ib;
            s.pre_iq_pu = pre_fault.i_q_a / ib;
            s.post_id_pu = s.pre_id_pu;
            self.status.line(&format!(
                "operating point drifted to i_d = {:.3} pu, i_q = {:.3} pu: recomputing the table",
                s.pre_id_pu, s.pre_iq_pu
            ));
            self.spawn_table(s);
        }
    }
}

/// One line for people.
pub fn describe(e: &Event) -> String {
    match e {
        Event::FaultDetected {
            converter_id,
            inception_s,
        } => format!("{converter_id}: FAULT detected at t = {inception_s:.4} s"),
        Event::FaultCleared {
            converter_id,
            clearing_s,
            fault_duration_s,
            predicted_stable_ramps_a_per_s,
        } => {
            let ramps: Vec<String> = predicted_stable_ramps_a_per_s
                .iter()
                .map(|r| format!("{:.1} kA/s", r / 1e3))
                .collect();
            format!(
                "{converter_id}: fault CLEARED at t = {clearing_s:.4} s after {:.1} ms; predicted stable with: {}",
                fault_duration_s * 1e3,
                if ramps.is_empty() { "no ramp rate".to_string() } else { ramps.join(", ") }
            )
        }
        Event::Settled { converter_id, t_s } => {
            format!("{converter_id}: SETTLED at t = {t_s:.4} s")
        }
        Event::LostSync { converter_id, t_s } => {
            format!("{converter_id}: LOSS OF SYNCHRONISM at t = {t_s:.4} s")
        }
        Event::Rejected {
            converter_id,
            reason,
        } => format!("{converter_id}: rejected input ({reason:?})"),
        Event::TableRequested { converter_id, .. } => {
            format!("{converter_id}: operating point drifted")
        }
    }
}

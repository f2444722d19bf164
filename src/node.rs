//! The monitor node: transports in, monitor, transports and observer out.
//!
//! One loop reads [`Inbound`] from the transports, pushes each measurement
//! through the pure [`Monitor`], publishes what comes out and shows it to
//! the observer (the Rerun logger). The TLRoA table comes from the on-disk
//! cache or is computed on a blocking thread while the transports are
//! already up; a table for a drifted operating point is computed the same
//! way and swapped in between two measurements.

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;

use tokio::sync::mpsc;

use crate::model::Settings;
use crate::monitor::{Event, Monitor, MonitorConfig, Observer, Stats};
use crate::table::{cache, TlroaTable};
use crate::transport::{self, Inbound, Outbound, StatsSnapshot};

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

fn compute(settings: Settings) -> Result<TlroaTable, crate::Error> {
    TlroaTable::compute(&settings.system(), &settings.scenario(), &|_| {})
}

/// Run until `shutdown` resolves; returns what happened.
pub async fn run(
    opts: NodeOptions,
    mut observer: Option<Box<dyn Observer>>,
    mut status: impl Status,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<NodeReport> {
    let (tx, mut rx) = mpsc::channel(opts.inbound_queue.max(1));
    let publisher = transport::start(&opts.transport, tx).await?;
    status.line(&format!(
        "transports up: {} (loopback unless configured otherwise)",
        publisher.transports().join(", ")
    ));
    let (table_tx, mut table_rx) = mpsc::channel::<(Settings, Result<TlroaTable, crate::Error>)>(2);
    let cached = opts
        .cache_dir
        .as_deref()
        .and_then(|d| cache::load(d, &opts.settings));
    let mut monitor: Option<Monitor> = None;
    if let Some(t) = cached {
        status.line("TLRoA table loaded from the cache");
        monitor = Some(Monitor::new(Arc::new(t), opts.monitor.clone()));
    } else {
        status.line(&format!(
            "computing the TLRoA table for {} ramp rate(s) in the background",
            opts.settings.ramp_ka_per_s.len()
        ));
        spawn_table(&table_tx, opts.settings.clone());
    }
    if let (Some(m), Some(o)) = (&monitor, observer.as_mut()) {
        o.table(m.table());
    }
    let mut report = NodeReport::default();
    let mut recomputing = false;
    tokio::pin!(shutdown);
    let mut stopping = false;
    loop {
        tokio::select! {
            biased;
            // On shutdown stop accepting, but work off what has arrived.
            () = &mut shutdown, if !stopping => {
                stopping = true;
                rx.close();
            }
            Some((settings, result)) = table_rx.recv() => {
                recomputing = false;
                match result {
                    Ok(table) => {
                        if let Some(dir) = &opts.cache_dir {
                            if let Err(e) = cache::store(dir, &settings, &table) {
                                status.line(&format!("could not cache the table: {e}"));
                            }
                        }
                        let samples: Vec<String> = table.entries.iter().map(|e| format!("{:.1} kA/s: {} samples, {:.0} ms", e.ramp_a_per_s / 1e3, e.tlroa.samples(), e.tlroa.compute_ms)).collect();
                        status.line(&format!("TLRoA table ready ({})", samples.join("; ")));
                        let table = Arc::new(table);
                        match &mut monitor {
                            Some(m) => { m.swap_table(table); report.tables_swapped += 1; }
                            None => monitor = Some(Monitor::new(table, opts.monitor.clone())),
                        }
                        let m = monitor.as_ref().expect("set above");
                        if let Some(o) = observer.as_mut() { o.table(m.table()); }
                        for id in m.converter_ids() {
                            for b in m.boundaries(id) { publisher.publish(Outbound::Boundary(b)); }
                        }
                    }
                    Err(e) => status.line(&format!("TLRoA table failed: {e}")),
                }
            }
            inbound = rx.recv() => {
                let Some(inbound) = inbound else { break };
                let Some(m) = monitor.as_mut() else {
                    report.before_table += 1;
                    continue;
                };
                match inbound {
                    Inbound::Undecodable { transport, error } => {
                        m.count_undecodable();
                        log::debug!("{transport}: {error}");
                    }
                    Inbound::Measurement(meas) => {
                        report.measurements += 1;
                        let out = m.push(&meas);
                        if out.new_converter {
                            for b in m.boundaries(&meas.converter_id) { publisher.publish(Outbound::Boundary(b)); }
                        }
                        if let Some(o) = observer.as_mut() { o.measurement(&meas, &out); }
                        for e in &out.events {
                            report.events += 1;
                            match e {
                                Event::TableRequested { pre_fault, .. } if !recomputing => {
                                    recomputing = true;
                                    let mut s = opts.settings.clone();
                                    let ib = m.table().params.base.current_peak_a;
                                    s.pre_id_pu = pre_fault.i_d_a / ib;
                                    s.pre_iq_pu = pre_fault.i_q_a / ib;
                                    s.post_id_pu = s.pre_id_pu;
                                    status.line(&format!("operating point drifted to i_d = {:.3} pu, i_q = {:.3} pu: recomputing the table", s.pre_id_pu, s.pre_iq_pu));
                                    spawn_table(&table_tx, s);
                                }
                                Event::Rejected { .. } => {}
                                other => status.line(&describe(other)),
                            }
                        }
                        if let Some(margin) = out.margin { report.margins_published += 1; publisher.publish(Outbound::Margin(margin)); }
                        for w in out.windows { report.windows_published += 1; publisher.publish(Outbound::Windows(w)); }
                    }
                }
            }
        }
    }
    if let Some(m) = &monitor {
        report.monitor = m.stats().clone();
    }
    report.transport = publisher.stats();
    publisher.close().await;
    if let Some(o) = observer.as_mut() {
        o.flush();
    }
    Ok(report)
}

fn spawn_table(
    tx: &mpsc::Sender<(Settings, Result<TlroaTable, crate::Error>)>,
    settings: Settings,
) {
    let tx = tx.clone();
    tokio::task::spawn_blocking(move || {
        let r = compute(settings.clone());
        let _ = tx.blocking_send((settings, r));
    });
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

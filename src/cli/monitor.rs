//! `tlroa monitor` (the node) and `tlroa demo` (the node fed by an embedded
//! bench over Zenoh on loopback: the main job, no external server).

#[cfg(feature = "zenoh")]
use super::engine::compute_table;
use super::params::ParamArgs;
#[cfg(feature = "zenoh")]
use super::status::StatusLine;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;
use tlroa::monitor::MonitorConfig;
use tlroa::node::{self, NodeOptions, NodeReport};
#[cfg(feature = "zenoh")]
use tlroa::table::cache;
use tlroa::transport;
#[cfg(any(feature = "zenoh", feature = "rerun"))]
use tlroa::transport::feed::Feed;
#[cfg(feature = "rerun")]
use tlroa::wire::ConverterMeasurement;

/// Transport flags. Defaults are loopback-only; a LAN is an explicit choice.
#[derive(Debug, Clone, Args)]
pub struct TransportArgs {
    /// Zenoh endpoint to listen on (repeatable) [default: tcp/127.0.0.1:7447
    /// in peer mode without a config file].
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable): other peers or a router.
    #[arg(long = "zenoh-connect", value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// Zenoh's own configuration file (JSON5: TLS, authentication,
    /// timeouts…); the flags here are applied on top. Default: the file
    /// named by ZENOH_CONFIG, if set. Multicast scouting stays off.
    #[arg(long = "zenoh-config", value_name = "FILE.json5")]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode [default: the config file's, else peer].
    #[arg(long = "zenoh-mode", value_parser = ["peer", "client"])]
    pub zenoh_mode: Option<String>,
    /// The converters this monitor serves: one key chunk, `*` for any run
    /// of characters (e.g. wt-0*). Monitors with disjoint patterns split a
    /// farm; monitors with the same pattern are one shard, one publishing
    /// and the others its hot standbys.
    #[arg(long = "converters", value_name = "PATTERN", default_value = "*")]
    pub converters: transport::Shard,
    /// This monitor's name: the attachment of its Zenoh outputs and its
    /// rank among its shard's monitors [default: <hostname>-<pid>].
    #[arg(long = "node-id", value_name = "NAME")]
    pub node_id: Option<String>,
    /// Do not run the Zenoh transport.
    #[arg(long = "no-zenoh")]
    pub no_zenoh: bool,
    /// Do not run the ROS 2 (DDS) transport.
    #[arg(long = "no-dds")]
    pub no_dds: bool,
    /// ROS namespace of the node; topics are <ns>/tlroa/...
    #[arg(long = "ros-namespace", default_value = "/")]
    pub ros_namespace: String,
    /// ROS 2 domain id.
    #[arg(long = "ros-domain-id", default_value_t = 0)]
    pub ros_domain_id: u16,
    /// Let DDS use every network interface (default: 127.0.0.1 only).
    #[arg(long = "dds-all-interfaces")]
    pub dds_all_interfaces: bool,
    /// Subscribe to measurements best effort over DDS (to hear best-effort
    /// writers such as ROS 2 sensor-data QoS; a lost sample is not repaired).
    #[arg(long = "dds-best-effort")]
    pub dds_best_effort: bool,
}

impl TransportArgs {
    pub fn config(&self) -> transport::Config {
        let from_file = self.zenoh_config.is_some()
            || std::env::var_os("ZENOH_CONFIG").is_some_and(|v| !v.is_empty());
        // Loopback unless told otherwise: a file or a client has its own.
        let zenoh_listen = if self.zenoh_listen.is_empty()
            && !from_file
            && self.zenoh_mode.as_deref() != Some("client")
        {
            transport::Config::default().zenoh_listen
        } else {
            self.zenoh_listen.clone()
        };
        transport::Config {
            zenoh: !self.no_zenoh,
            zenoh_listen,
            zenoh_connect: self.zenoh_connect.clone(),
            zenoh_config_file: self.zenoh_config.clone(),
            zenoh_mode: self.zenoh_mode.clone(),
            converters: self.converters.clone(),
            node_id: self
                .node_id
                .clone()
                .unwrap_or_else(transport::default_node_id),
            dds: !self.no_dds,
            ros_namespace: self.ros_namespace.clone(),
            ros_domain_id: self.ros_domain_id,
            dds_loopback_only: !self.dds_all_interfaces,
            dds_best_effort: self.dds_best_effort,
            ..transport::Config::default()
        }
    }
}

/// Thresholds of the monitor (per-unit of the converter's base at this edge).
#[derive(Debug, Clone, Args)]
pub struct MonitorArgs {
    /// Estimated grid voltage below which a fault starts [pu] (raised for a
    /// converter whose configured fault would not cross it: then 0.9 of the
    /// pre-fault voltage, or just above a shallower fault's residual).
    #[arg(long = "fault-enter-pu", default_value_t = MonitorConfig::default().fault_enter_pu)]
    pub fault_enter_pu: f64,
    /// … above which it ends [pu].
    #[arg(long = "fault-exit-pu", default_value_t = MonitorConfig::default().fault_exit_pu)]
    pub fault_exit_pu: f64,
    /// Margin rate outside faults [Hz] (every measurement during faults).
    #[arg(long = "normal-margin-hz", default_value_t = MonitorConfig::default().normal_margin_rate_hz)]
    pub normal_margin_hz: f64,
    /// Clearing-window refresh period during a fault [s]; 0 = every measurement.
    #[arg(long = "windows-period-s", default_value_t = MonitorConfig::default().windows_period_s)]
    pub windows_period_s: f64,
    /// Windows are applied this long after the measurement they are
    /// predicted from [s], computed meanwhile off the margins' path; at most
    /// windows-period-s. 0 = at once, in line.
    #[arg(long = "windows-delay-s", default_value_t = MonitorConfig::default().windows_delay_s)]
    pub windows_delay_s: f64,
    /// Converters tracked at most.
    #[arg(long = "max-converters", default_value_t = MonitorConfig::default().max_converters)]
    pub max_converters: usize,
    /// A converter is stale after this many of its intervals between arrivals
    /// without a usable sample (its margins then say DATA_STALE) …
    #[arg(long = "stale-after-intervals", default_value_t = MonitorConfig::default().stale_after_intervals)]
    pub stale_after_intervals: f64,
    /// … and never sooner than this [s].
    #[arg(long = "stale-min-s", default_value_t = MonitorConfig::default().stale_min_s)]
    pub stale_min_s: f64,
    /// Forget a converter after this long without any sample [s].
    #[arg(long = "evict-after-s", default_value_t = MonitorConfig::default().evict_after_s)]
    pub evict_after_s: f64,
    /// Directory of the TLRoA table cache.
    #[arg(long = "cache-dir", value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
    /// Compute the table even if a cached one exists (and do not store it).
    #[arg(long = "no-cache")]
    pub no_cache: bool,
}

impl MonitorArgs {
    pub fn config(&self) -> Result<MonitorConfig> {
        let c = MonitorConfig {
            fault_enter_pu: self.fault_enter_pu,
            fault_exit_pu: self.fault_exit_pu,
            normal_margin_rate_hz: self.normal_margin_hz,
            windows_period_s: self.windows_period_s,
            windows_delay_s: self.windows_delay_s,
            max_converters: self.max_converters,
            stale_after_intervals: self.stale_after_intervals,
            stale_min_s: self.stale_min_s,
            evict_after_s: self.evict_after_s,
            ..MonitorConfig::default()
        };
        let ok = c.fault_enter_pu > 0.0
            && c.fault_exit_pu >= c.fault_enter_pu
            && c.normal_margin_rate_hz > 0.0
            && c.windows_period_s >= 0.0
            && (0.0..=c.windows_period_s.max(0.0)).contains(&c.windows_delay_s)
            && c.max_converters > 0
            && c.stale_after_intervals > 0.0
            && c.stale_min_s.is_finite()
            && c.stale_min_s > 0.0
            && c.evict_after_s > c.stale_min_s;
        if !ok {
            anyhow::bail!("monitor thresholds: need 0 < fault-enter-pu ≤ fault-exit-pu, normal-margin-hz > 0, windows-period-s ≥ 0, 0 ≤ windows-delay-s ≤ windows-period-s, max-converters > 0, stale-after-intervals > 0, 0 < stale-min-s < evict-after-s (finite)");
        }
        c.validate()?;
        Ok(c)
    }

    pub fn cache_dir(&self) -> Option<PathBuf> {
        if self.no_cache {
            return None;
        }
        self.cache_dir.clone().or_else(default_cache_dir)
    }
}

/// `$XDG_CACHE_HOME/tlroa/tables`, else `~/.cache/tlroa/tables`.
fn default_cache_dir() -> Option<PathBuf> {
    std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .map(|d| d.join("tlroa").join("tables"))
}

#[derive(Debug, Args)]
pub struct MonitorCmd {
    #[command(flatten)]
    pub params: ParamArgs,
    #[command(flatten)]
    pub monitor: MonitorArgs,
    #[command(flatten)]
    pub transport: TransportArgs,
    /// Farm file: per-converter parameters and thresholds, matched by id or
    /// glob (launch-scripts/farm.example.toml); the flags above are the
    /// defaults its entries start from.
    #[arg(long, value_name = "FILE.toml")]
    pub farm: Option<PathBuf>,
    #[cfg(feature = "rerun")]
    #[command(flatten)]
    pub rerun: super::record::RerunArgs,
    /// Stop after this long [s] (default: until SIGINT/SIGTERM).
    #[arg(long = "duration-s")]
    pub duration_s: Option<f64>,
    /// Print the final report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The Rerun observer of the node, when the binary has the `rerun` feature.
#[cfg(feature = "rerun")]
mod rerun_observer {
    use anyhow::Result;
    pub use tlroa::logging::Layout;
    use tlroa::logging::RerunLogger;
    use tlroa::monitor::{MonitorConfig, Observer, Output};
    use tlroa::wire::ConverterMeasurement;

    /// Adapts the Rerun logger to the node's observer.
    struct RerunObserver(RerunLogger);

    impl Observer for RerunObserver {
        fn table(&mut self, table: &tlroa::table::TlroaTable) {
            self.0.log_table(table);
        }
        fn measurement(&mut self, m: &ConverterMeasurement, out: &Output) {
            self.0.log(m, out);
        }
        fn status(&mut self, out: &Output) {
            self.0.log_status(out);
        }
        fn flush(&mut self) {
            if let Err(e) = self.0.flush() {
                eprintln!("tlroa: rerun: {e}");
            }
        }
        fn checkpoint(&mut self) {
            if let Err(e) = self.0.checkpoint() {
                log::warn!("rerun: checkpoint: {e}");
            }
        }
    }

    pub fn observer(
        args: &crate::cli::record::RerunArgs,
        settings: &tlroa::model::Settings,
        cfg: &MonitorConfig,
        layout: Layout,
    ) -> Result<Option<Box<dyn Observer>>> {
        let sinks = args.sinks();
        if !sinks.any() {
            return Ok(None);
        }
        let mut logger = RerunLogger::with_layout("tlroa-monitor", &sinks, layout)?;
        logger.log_settings(settings, cfg);
        Ok(Some(Box::new(RerunObserver(logger))))
    }
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    // The rmw_zenoh-style and DDS backends want a multi-thread runtime.
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("tokio runtime")
}

/// `--duration-s`: a number of seconds ≥ 0; infinity (or more than a
/// timer can hold) runs until a signal.
fn run_for(duration_s: Option<f64>) -> Result<Option<Duration>> {
    match duration_s {
        None => Ok(None),
        Some(d) if d.is_nan() || d < 0.0 => {
            anyhow::bail!("--duration-s must be a number of seconds ≥ 0, got {d}")
        }
        Some(d) => Ok(Duration::try_from_secs_f64(d)
            .ok()
            .filter(|d| *d < Duration::from_secs(100 * 365 * 86_400))),
    }
}

async fn stop_signal(duration: Option<Duration>) {
    let term = async {
        #[cfg(unix)]
        {
            if let Ok(mut s) =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            {
                s.recv().await;
                return;
            }
        }
        std::future::pending::<()>().await
    };
    let timeout = async {
        match duration {
            Some(d) => tokio::time::sleep(d).await,
            None => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {},
        _ = term => {},
        _ = timeout => {},
    }
}

fn print_report(r: &NodeReport, json: bool) -> Result<()> {
    let m = &r.monitor;
    let lost: serde_json::Map<String, serde_json::Value> = transport::Source::ALL
        .iter()
        .flat_map(|s| {
            transport::Outbound::KINDS
                .iter()
                .enumerate()
                .map(move |(k, kind)| {
                    (
                        format!("{}/{kind}", s.name()),
                        r.transport.outbound_lost[s.index()][k].into(),
                    )
                })
        })
        .collect();
    if json {
        println!(
            "{}",
            serde_json::json!({
                "measurements": r.measurements,
                "margins_published": r.margins_published,
                "windows_published": r.windows_published,
                "windows_late": r.windows_late,
                "stale_margins": r.stale_margins,
                "stale": m.stale,
                "evicted": m.evicted,
                "before_table": r.before_table,
                "tables_swapped": r.tables_swapped,
                "summaries_published": r.summaries_published,
                "tables_computed": r.tables_computed,
                "tables_loaded": r.tables_loaded,
                "tables_failed": r.tables_failed,
                "tables_partial": r.tables_partial,
                "tables_ready_s": r.tables_ready_s,
                "events": r.events,
                "accepted": m.accepted,
                "accepted_share": r.accepted_share(),
                "duplicates": m.duplicates,
                "missing": m.missing,
                "clock_steps": m.clock_steps,
                "rejected": {"not_finite": m.not_finite, "time_backwards": m.time_backwards,
                             "gaps": m.gaps, "angle_jumps": m.angle_jumps, "absurd": m.absurd, "too_many_converters": m.too_many_converters, "undecodable": m.undecodable},
                "sources": r.sources.iter().map(|(name, c)| (name.to_string(), serde_json::json!({"received": c.received, "missing": c.missing}))).collect::<serde_json::Map<_, _>>(),
                "transport": {"inbound_dropped": r.transport.inbound_dropped, "inbound_undecodable": r.transport.inbound_undecodable,
                              "outbound_dropped": r.transport.outbound_dropped, "outbound_failed": r.transport.outbound_failed,
                              "outbound_lost": lost, "inbound_outside_shard": r.transport.inbound_outside_shard,
                              "outbound_standby": r.transport.outbound_standby, "takeovers": r.transport.takeovers},
                "observer_dropped": r.observer_dropped,
                "residence_us": {"count": r.residence.count, "p50": r.residence.p50_us, "p99": r.residence.p99_us, "max": r.residence.max_us},
            })
        );
    } else {
        println!(
            "monitor stopped: {} measurements ({} accepted, {} duplicates, {} missing, {} rejected), {} margins and {} clearing-window messages published, {} dropped inbound, {} lost outbound",
            r.measurements,
            m.accepted,
            m.duplicates,
            m.missing,
            m.rejected(),
            r.margins_published,
            r.windows_published,
            r.transport.inbound_dropped,
            r.transport.outbound_dropped
        );
        for (name, c) in r.sources.iter().filter(|(_, c)| c.received > 0) {
            println!(
                "  {name}: {} received, {} missing in its own sequence",
                c.received, c.missing
            );
        }
        if r.residence.count > 0 {
            println!(
                "time in the node, received → margin sent: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} margins)",
                r.residence.p50_us, r.residence.p99_us, r.residence.max_us, r.residence.count
            );
        }
    }
    Ok(())
}

impl MonitorCmd {
    /// The farm file's profiles over the flags' settings, if one is given.
    pub fn farm(
        &self,
        settings: &tlroa::model::Settings,
        cfg: &MonitorConfig,
    ) -> Result<Option<tlroa::monitor::farm::Farm>> {
        Ok(self
            .farm
            .as_deref()
            .map(|p| tlroa::monitor::farm::Farm::from_toml_file(p, settings, cfg))
            .transpose()?)
    }
}

pub fn monitor(cmd: &MonitorCmd) -> Result<()> {
    let settings = cmd.params.resolve()?;
    let cfg = cmd.monitor.config()?;
    let farm = cmd.farm(&settings, &cfg)?;
    #[cfg(feature = "rerun")]
    let layout = if farm.is_some() {
        rerun_observer::Layout::Farm
    } else {
        rerun_observer::Layout::Converter
    };
    let duration = run_for(cmd.duration_s)?;
    let opts = NodeOptions {
        settings: settings.clone(),
        monitor: cfg.clone(),
        farm,
        transport: cmd.transport.config(),
        cache_dir: cmd.monitor.cache_dir(),
        observer_queue: 1 << 16,
        partial_table_after: node::PARTIAL_TABLE_AFTER,
    };
    #[cfg(feature = "rerun")]
    let obs = rerun_observer::observer(&cmd.rerun, &settings, &cfg, layout)?;
    #[cfg(not(feature = "rerun"))]
    let obs: Option<Box<dyn tlroa::monitor::Observer>> = None;
    let rt = runtime()?;
    let report = rt.block_on(node::run(
        opts,
        obs,
        |l: &str| eprintln!("{l}"),
        stop_signal(duration),
    ))?;
    print_report(&report, cmd.json)
}

#[cfg(feature = "zenoh")]
#[derive(Debug, Args)]
pub struct DemoCmd {
    #[command(flatten)]
    pub params: ParamArgs,
    /// Fault duration of the embedded bench [ms].
    #[arg(long = "clearing-ms", default_value_t = 300.0)]
    pub clearing_ms: f64,
    /// Post-fault ramp rate the bench's converter uses [kA/s].
    #[arg(long = "bench-ramp-ka-per-s", default_value_t = 28.4)]
    pub bench_ramp_ka_per_s: f64,
    /// Loopback port of the monitor's Zenoh endpoint.
    #[arg(long, default_value_t = 7447)]
    pub port: u16,
    /// Stream as fast as possible instead of in real time.
    #[arg(long = "as-fast-as-possible")]
    pub fast: bool,
    #[cfg(feature = "rerun")]
    #[command(flatten)]
    pub rerun: DemoRerunArgs,
}

/// The demo's recording: saved by default, so there is always something to
/// open in the viewer afterwards.
#[cfg(all(feature = "zenoh", feature = "rerun"))]
#[derive(Debug, Clone, Args)]
pub struct DemoRerunArgs {
    /// Write the recording to this .rrd file.
    #[arg(
        long = "rerun-save",
        value_name = "FILE.rrd",
        default_value = "demo.rrd"
    )]
    pub save: PathBuf,
    /// Save no recording.
    #[arg(long = "no-rerun-save")]
    pub no_save: bool,
    /// Also stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
    #[arg(long = "rerun-connect", value_name = "URL")]
    pub connect: Option<String>,
    /// Also start a viewer (`rerun` on PATH) and stream to it.
    #[arg(long = "rerun-spawn")]
    pub spawn: bool,
}

#[cfg(all(feature = "zenoh", feature = "rerun"))]
impl DemoRerunArgs {
    pub fn args(&self) -> super::record::RerunArgs {
        super::record::RerunArgs {
            save: (!self.no_save).then(|| self.save.clone()),
            connect: self.connect.clone(),
            spawn: self.spawn,
        }
    }
}

#[cfg(feature = "zenoh")]
pub fn demo(cmd: &DemoCmd) -> Result<()> {
    let settings = cmd.params.resolve()?;
    let cfg = MonitorConfig::default();
    let cache_dir = default_cache_dir();
    // The table first (cached), so the node is ready before the bench starts.
    let cached = match cache_dir.as_deref().map(|d| cache::load(d, &settings)) {
        Some(cache::Lookup::Hit(t)) => Some(*t),
        Some(cache::Lookup::Unusable(why)) => {
            eprintln!("tlroa: the cached TLRoA table cannot be used ({why}): computing it again");
            None
        }
        _ => None,
    };
    let table = match cached {
        Some(t) => t,
        None => {
            let t = compute_table(&settings)?;
            if let Some(d) = &cache_dir {
                let _ = cache::store(d, &settings, &t);
            }
            t
        }
    };
    let pred = tlroa::assessment::FaultOnPrediction::from_pre_fault(
        &table.params,
        &table.scenario,
        settings.horizon_s,
    )?;
    println!("offline prediction (tlroa windows):");
    for w in tlroa::assessment::all_windows(&pred, &table) {
        let iv: Vec<String> = w
            .stable_intervals_s
            .iter()
            .map(|i| format!("[{:.3}, {:.3}]", i[0], i[1]))
            .collect();
        println!(
            "  {:.1} kA/s stable if cleared within {} s after inception",
            w.ramp_a_per_s / 1e3,
            iv.join(" ")
        );
    }
    let endpoint = format!("tcp/127.0.0.1:{}", cmd.port);
    let opts = NodeOptions {
        settings: settings.clone(),
        monitor: cfg.clone(),
        farm: None,
        transport: transport::Config::zenoh_only(vec![endpoint.clone()], vec![]),
        cache_dir: cache_dir.clone(),
        observer_queue: 1 << 16,
        partial_table_after: node::PARTIAL_TABLE_AFTER,
    };
    let scenario_toml = format!(
        "converter_id = \"wt-demo\"\nduration_s = {}\noutput_rate_hz = 10000\n[system]\n{}\n[[fault]]\ninception_s = 0.5\nclearing_s = {}\nramp_ka_per_s = {}\n[plant]\nkind = \"averaged\"\n",
        0.5 + cmd.clearing_ms / 1e3 + 3.5,
        system_toml(&settings)?,
        0.5 + cmd.clearing_ms / 1e3,
        cmd.bench_ramp_ka_per_s
    );
    let scenario = tlroa::bench::Scenario::from_toml_str(&scenario_toml)?;
    println!(
        "bench: averaged converter model, fault at t = 0.5 s, cleared after {} ms, ramp {} kA/s, streaming 10 kHz over Zenoh to {endpoint}{}",
        cmd.clearing_ms,
        cmd.bench_ramp_ka_per_s,
        if cmd.fast { " as fast as possible" } else { " in real time" }
    );
    #[cfg(feature = "rerun")]
    let rerun_args = cmd.rerun.args();
    #[cfg(feature = "rerun")]
    let recorder = rerun_observer::observer(
        &rerun_args,
        &settings,
        &cfg,
        rerun_observer::Layout::Converter,
    )?;
    #[cfg(not(feature = "rerun"))]
    let recorder: Option<Box<dyn tlroa::monitor::Observer>> = None;
    let status = StatusLine::new();
    let obs: Box<dyn tlroa::monitor::Observer> = Box::new(Observers(
        recorder.into_iter().chain([status.observer()]).collect(),
    ));
    let fast = cmd.fast;
    let rt = runtime()?;
    let lines = status.clone();
    let report = rt.block_on(async move {
        let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
        let node = tokio::spawn(node::run(
            opts,
            Some(obs),
            move |l: &str| lines.println(&format!("monitor: {l}")),
            async move {
                let _ = done_rx.await;
            },
        ));
        let feed_cfg = transport::Config::zenoh_only(vec![], vec![endpoint]);
        tokio::time::sleep(Duration::from_millis(500)).await;
        let mut feed = Feed::open(&feed_cfg).await?;
        tokio::time::sleep(Duration::from_millis(300)).await;
        let start = tokio::time::Instant::now();
        let sim = tlroa::bench::Simulation::new(&scenario)?;
        for (k, r) in sim.enumerate() {
            let s = r?.sample;
            if !fast && k % 10 == 0 {
                tokio::time::sleep_until(start + Duration::from_secs_f64(s.time)).await;
            }
            feed.send(&s.to_measurement()).await?;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        feed.close().await;
        let _ = done_tx.send(());
        node.await.context("monitor task")?
    });
    status.finish();
    let report = report?;
    print_report(&report, false)?;
    if report.measurements == 0 {
        anyhow::bail!("the monitor received nothing from the bench");
    }
    #[cfg(feature = "rerun")]
    if let Some(path) = &rerun_args.save {
        let mb = std::fs::metadata(path).map_or(0.0, |m| m.len() as f64 / 1e6);
        println!(
            "recording saved: {} ({mb:.1} MB); open it with:",
            path.display()
        );
        println!("    {}", open_command(path));
    }
    Ok(())
}

/// Several observers of one node, in order (the recording, the status line).
#[cfg(feature = "zenoh")]
struct Observers(Vec<Box<dyn tlroa::monitor::Observer>>);

#[cfg(feature = "zenoh")]
impl tlroa::monitor::Observer for Observers {
    fn table(&mut self, table: &tlroa::table::TlroaTable) {
        for o in &mut self.0 {
            o.table(table);
        }
    }
    fn measurement(&mut self, m: &tlroa::wire::ConverterMeasurement, out: &tlroa::monitor::Output) {
        for o in &mut self.0 {
            o.measurement(m, out);
        }
    }
    fn status(&mut self, out: &tlroa::monitor::Output) {
        for o in &mut self.0 {
            o.status(out);
        }
    }
    fn flush(&mut self) {
        for o in &mut self.0 {
            o.flush();
        }
    }
    fn checkpoint(&mut self) {
        for o in &mut self.0 {
            o.checkpoint();
        }
    }
}

/// The command that opens a recording in the viewer: `rerun` on PATH, else
/// the one `launch-scripts/setup-python.sh` installs, else how to get it.
#[cfg(feature = "rerun")]
pub fn open_command(rrd: &std::path::Path) -> String {
    let file = shell_word(&rrd.display().to_string());
    if let Some(exe) = find_viewer() {
        let exe = exe.display().to_string();
        let exe = if exe == "rerun" {
            exe
        } else {
            shell_word(&exe)
        };
        return format!("{exe} {file}");
    }
    // The viewer must be the version this build logs with.
    format!(
        "rerun {file}    (the viewer: pip install rerun-sdk=={}, or launch-scripts/setup-python.sh)",
        rerun::build_info().version
    )
}

/// `rerun` if it is on PATH, else the venv's (`$TLROA_VENV`, default
/// `~/.cache/tlroa/venv`).
#[cfg(feature = "rerun")]
pub fn find_viewer() -> Option<PathBuf> {
    let on_path = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join("rerun").is_file()))
        .unwrap_or(false);
    if on_path {
        return Some(PathBuf::from("rerun"));
    }
    let venv = std::env::var_os("TLROA_VENV")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/tlroa/venv")))?;
    let exe = venv.join("bin/rerun");
    exe.is_file().then_some(exe)
}

/// Quoted for a POSIX shell when it needs to be.
#[cfg(feature = "rerun")]
fn shell_word(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./+=:@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The `[system]` table of a bench scenario for these settings.
#[cfg(feature = "zenoh")]
fn system_toml(s: &tlroa::model::Settings) -> Result<String> {
    let v = toml::Value::try_from(s).context("settings to TOML")?;
    let t = v.as_table().context("settings are a table")?;
    let mut out = String::new();
    for (k, v) in t {
        out.push_str(&format!("{k} = {v}\n"));
    }
    Ok(out)
}

/// Where a stream of measurements goes (`tlroa replay --republish`).
#[cfg(feature = "rerun")]
#[derive(Debug, Clone, Args)]
pub struct FeedArgs {
    /// Zenoh endpoint to connect to (repeatable): the monitor's listener.
    #[arg(
        long = "zenoh-connect",
        value_name = "ENDPOINT",
        default_value = "tcp/127.0.0.1:7447"
    )]
    pub zenoh_connect: Vec<String>,
    /// Do not publish over Zenoh.
    #[arg(long = "no-zenoh")]
    pub no_zenoh: bool,
    /// Do not publish over ROS 2 / DDS.
    #[arg(long = "no-dds")]
    pub no_dds: bool,
    /// Publish as fast as possible instead of at the recorded pace.
    #[arg(long = "as-fast-as-possible")]
    pub fast: bool,
}

/// Publish measurements at the pace of their own stamps (relative to the
/// first), until done or SIGINT; returns how many were sent.
#[cfg(feature = "rerun")]
pub fn republish(measurements: &[ConverterMeasurement], args: &FeedArgs) -> Result<u64> {
    if args.no_zenoh && args.no_dds {
        anyhow::bail!("--no-zenoh and --no-dds leave nothing to publish on");
    }
    let config = transport::Config {
        zenoh: !args.no_zenoh,
        zenoh_listen: vec![],
        zenoh_connect: args.zenoh_connect.clone(),
        dds: !args.no_dds,
        ..transport::Config::default()
    };
    let Some(first) = measurements.first() else {
        return Ok(0);
    };
    let t_first = first.stamp.as_secs_f64();
    runtime()?.block_on(async {
        let mut feed = Feed::open(&config).await?;
        // Let the subscribers discover the publisher before the first sample.
        tokio::time::sleep(Duration::from_millis(300)).await;
        let start = tokio::time::Instant::now();
        let ctrl_c = tokio::signal::ctrl_c();
        tokio::pin!(ctrl_c);
        let mut sent = 0;
        for m in measurements {
            if !args.fast {
                let at = Duration::from_secs_f64((m.stamp.as_secs_f64() - t_first).max(0.0));
                tokio::select! {
                    _ = tokio::time::sleep_until(start + at) => {}
                    _ = &mut ctrl_c => break,
                }
            }
            feed.send(m).await?;
            sent += 1;
        }
        feed.close().await;
        Ok(sent)
    })
}

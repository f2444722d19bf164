//! `tlroa record`: a bench scenario through the monitor into a Rerun
//! recording (bench → `Monitor::push` → `RerunLogger`), as fast as it runs.
//! Also the `--rerun-*` sink flags and the stop-on-signal flag that other
//! subcommands share.

use super::engine::compute_table;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use tlroa::bench::{ScenarioFile, Simulation};
use tlroa::logging::{RerunLogger, Sinks};
use tlroa::model::{Overrides, Settings};
use tlroa::monitor::{Monitor, MonitorConfig};
use tlroa::wire::ConverterMeasurement;

/// Where to send a Rerun recording; any combination.
#[derive(Debug, Clone, Default, Args)]
pub struct RerunArgs {
    /// Write the recording to this .rrd file.
    #[arg(long = "rerun-save", value_name = "FILE.rrd")]
    pub save: Option<PathBuf>,
    /// Stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
    #[arg(long = "rerun-connect", value_name = "URL")]
    pub connect: Option<String>,
    /// Start a viewer (`rerun` on PATH) and stream to it.
    #[arg(long = "rerun-spawn")]
    pub spawn: bool,
}

impl RerunArgs {
    pub fn sinks(&self) -> Sinks {
        Sinks {
            save: self.save.clone(),
            connect: self.connect.clone(),
            spawn: self.spawn,
        }
    }
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Bench scenario (TOML, see launch-scripts/scenarios/ and recordings/scenarios/).
    #[arg(long, value_name = "FILE.toml")]
    pub scenario: PathBuf,
    /// The .rrd file to write (same as --rerun-save).
    #[arg(long, value_name = "FILE.rrd")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub rerun: RerunArgs,
}

static STOP: AtomicBool = AtomicBool::new(false);

/// Set on SIGINT/SIGTERM so that loops end cleanly and recordings are
/// flushed complete (the default action would kill the process mid-file).
/// Only an atomic store happens in the handler: async-signal-safe.
pub fn stop_flag() -> &'static AtomicBool {
    #[cfg(unix)]
    {
        extern "C" fn on_signal(_: i32) {
            STOP.store(true, Ordering::SeqCst);
        }
        extern "C" {
            fn signal(signum: i32, handler: extern "C" fn(i32)) -> usize;
        }
        const SIGINT: i32 = 2;
        const SIGTERM: i32 = 15;
        // SAFETY: `signal` is the C library's; the handler only stores to an atomic.
        unsafe {
            signal(SIGINT, on_signal);
            signal(SIGTERM, on_signal);
        }
    }
    &STOP
}

/// A bench sample as the message a converter would send.
pub fn measurement(s: &tlroa::bench::Sample) -> ConverterMeasurement {
    s.to_measurement()
}

pub fn record(args: &RecordArgs) -> Result<()> {
    let stop = stop_flag();
    let mut sinks = args.rerun.sinks();
    if let Some(out) = &args.out {
        if sinks.save.is_some() {
            anyhow::bail!("give the file once: --out or --rerun-save");
        }
        sinks.save = Some(out.clone());
    }
    if !sinks.any() {
        anyhow::bail!(
            "nowhere to record to: give --out FILE.rrd, --rerun-connect or --rerun-spawn"
        );
    }
    let origin = args.scenario.display().to_string();
    let text =
        std::fs::read_to_string(&args.scenario).with_context(|| format!("cannot read {origin}"))?;
    let file = ScenarioFile::from_toml_str(&text, &origin)?;
    let scenario = file.resolve()?;
    // The monitor's table for the same system the bench simulates (the bench
    // resolves its `[system]` on the same default preset).
    let settings = Settings::resolve("paper-table1", Some(&file.system), &Overrides::default())?;
    let table = Arc::new(compute_table(&settings)?);
    let cfg = MonitorConfig::default();
    let mut monitor = Monitor::new(table.clone(), cfg.clone());
    let name = args
        .scenario
        .file_stem()
        .map_or("tlroa".into(), |s| s.to_string_lossy().into_owned());
    let mut logger = RerunLogger::new(&name, &sinks)?;
    logger.log_settings(&settings, &cfg);
    logger.log_scenario(&text);
    logger.log_table(&table);
    let mut sim = Simulation::new(&scenario)?;
    let (mut samples, mut events) = (0u64, Vec::new());
    for r in sim.by_ref() {
        if stop.load(Ordering::SeqCst) {
            eprintln!("tlroa: interrupted; the recording so far is flushed");
            break;
        }
        let m = measurement(&r?.sample);
        let out = monitor.push(&m);
        logger.log(&m, &out);
        samples += 1;
        events.extend(out.events.iter().map(tlroa::logging::record::event_line));
    }
    logger.flush()?;
    drop(logger);
    let outcome = sim.outcome();
    println!("{samples} measurements recorded");
    for e in &events {
        println!("  {}: {}", e.converter_id, e.text);
    }
    for f in &outcome.faults {
        println!(
            "  bench truth, fault {}: cleared {:.4} s after inception: {}",
            f.fault,
            f.clearing_s - f.inception_s,
            serde_json::to_string(&f.verdict)?
        );
    }
    if let Some(p) = &sinks.save {
        let bytes = std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
        println!("{}: {:.2} MB", p.display(), bytes as f64 / 1e6);
    }
    if stop.load(Ordering::SeqCst) {
        std::process::exit(130);
    }
    Ok(())
}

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
use tlroa::logging::{Layout, RerunLogger, Sinks};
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
    /// A farm scenario's monitor profiles (launch-scripts/farm.example.toml);
    /// default: each converter exactly as the bench simulates it.
    #[arg(long, value_name = "FILE.toml")]
    pub farm: Option<PathBuf>,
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
    if tlroa::bench::farm::is_farm(&text) {
        return record_farm(args, &text, &origin, &sinks);
    }
    if args.farm.is_some() {
        anyhow::bail!("--farm is for farm scenarios (with [[converter]] entries); {origin} is one converter's");
    }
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
    let truths: Vec<_> = sim
        .outcome()
        .faults
        .into_iter()
        .map(|f| (String::new(), f))
        .collect();
    report(samples, &events, &truths, &sinks)
}

/// What a recording run prints at its end: the count, the monitor's
/// events, the bench's truth per fault (labelled by converter in a farm),
/// the file's size; exit code 130 when it was interrupted.
fn report(
    samples: u64,
    events: &[tlroa::logging::record::EventLine],
    truths: &[(String, tlroa::bench::FaultOutcome)],
    sinks: &Sinks,
) -> Result<()> {
    println!("{samples} measurements recorded");
    for e in events {
        println!("  {}: {}", e.converter_id, e.text);
    }
    for (label, f) in truths {
        let engine = match f.time_limited_stable() {
            Some(true) => "; time-limited stable (V ≤ c at the horizon)",
            Some(false) => "; not time-limited stable (V > c at the horizon)",
            None => "",
        };
        println!(
            "  bench truth, {label}fault {}: cleared {:.4} s after inception: {}{engine}",
            f.fault,
            f.clearing_s - f.inception_s,
            serde_json::to_string(&f.verdict)?
        );
    }
    if let Some(p) = &sinks.save {
        let bytes = std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
        println!("{}: {:.2} MB", p.display(), bytes as f64 / 1e6);
    }
    if stop_flag().load(Ordering::SeqCst) {
        std::process::exit(130);
    }
    Ok(())
}

/// A farm scenario through one farm monitor: every converter its own
/// profile (the farm file's, or exactly the bench's), the tables of the
/// distinct profiles computed first (in parallel, with a progress bar),
/// the farm overview on top of the recording.
fn record_farm(args: &RecordArgs, text: &str, origin: &str, sinks: &Sinks) -> Result<()> {
    use rayon::prelude::*;
    use tlroa::bench::farm::{FarmScenarioFile, FarmSimulation};
    use tlroa::monitor::farm::Farm;
    use tlroa::monitor::profile::Profile;
    use tlroa::table::TlroaTable;

    let stop = stop_flag();
    let file = FarmScenarioFile::from_toml_str(text, origin)?;
    let scenario = file.resolve()?;
    let cfg = MonitorConfig::default();
    let base = Settings::resolve("paper-table1", Some(&file.system), &Overrides::default())?;
    let farm = match &args.farm {
        Some(path) => Farm::from_toml_file(path, &base, &cfg)?,
        None => {
            let mut entries = Vec::new();
            for (id, o) in file.monitor_overrides()? {
                let s = Settings::resolve("paper-table1", Some(&o), &Overrides::default())
                    .with_context(|| format!("converter {id}"))?;
                let p = Profile::new(s, cfg.clone()).with_context(|| format!("converter {id}"))?;
                entries.push((id, Arc::new(p)));
            }
            Farm {
                default: None,
                entries,
            }
        }
    };
    let mut monitor = Monitor::farm(farm, cfg.clone());
    let requests = monitor.prefetch();
    let bar = super::progress::bar(requests.len() as u64, "TLRoA tables");
    let results: Vec<_> = requests
        .into_par_iter()
        .map(|r| {
            let t = TlroaTable::compute(&r.settings.system(), &r.settings.scenario(), &|_| {});
            bar.inc(1);
            (r.key, t)
        })
        .collect();
    bar.finish_and_clear();
    let name = args
        .scenario
        .file_stem()
        .map_or("tlroa-farm".into(), |s| s.to_string_lossy().into_owned());
    let mut logger = RerunLogger::with_layout(&name, sinks, Layout::Farm)?;
    logger.log_settings(&base, &cfg);
    logger.log_scenario(text);
    let (mut ok, mut failed) = (0usize, 0usize);
    for (key, t) in results {
        match t {
            Ok(t) => {
                ok += 1;
                monitor.table_ready(&key, Ok(Arc::new(t)));
            }
            Err(e) => {
                failed += 1;
                eprintln!("tlroa: a table failed (its converters are not known): {e}");
                monitor.table_ready(&key, Err(e.to_string()));
            }
        }
    }
    println!(
        "{} converters, {ok} distinct tables ({failed} failed)",
        scenario.converters.len()
    );
    let mut sim = FarmSimulation::new(&scenario)?;
    let (mut samples, mut events) = (0u64, Vec::new());
    for (_, r) in sim.by_ref() {
        if stop.load(Ordering::SeqCst) {
            eprintln!("tlroa: interrupted; the recording so far is flushed");
            break;
        }
        let m = measurement(&r?.sample);
        let mut out = monitor.push(&m);
        // A drift's table, in line (a recording has time).
        for r in std::mem::take(&mut out.table_requests) {
            let t = TlroaTable::compute(&r.settings.system(), &r.settings.scenario(), &|_| {});
            monitor.table_ready(&r.key, t.map(Arc::new).map_err(|e| e.to_string()));
        }
        logger.log(&m, &out);
        samples += 1;
        events.extend(out.events.iter().map(tlroa::logging::record::event_line));
    }
    logger.flush()?;
    drop(logger);
    let truths: Vec<_> = scenario
        .converters
        .iter()
        .zip(sim.outcomes())
        .flat_map(|(sc, o)| {
            o.faults
                .into_iter()
                .map(move |f| (format!("{} ", sc.converter_id), f))
        })
        .collect();
    report(samples, &events, &truths, sinks)
}

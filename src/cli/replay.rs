//! `tlroa replay FILE.rrd`: read the measurements back from a recording, run
//! the monitor on them again (same settings, same push order, as fast as it
//! goes) and compare with what was recorded.
//!
//! Exit 0 when every margin, window and event agrees (floats within
//! `--rel-tol`, default `record::FLOAT_TOL` = 1e-9 relative), 1 with a readable diff when they do not,
//! 2 when the file cannot be read or replayed.

use super::engine::compute_table;
use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::sync::Arc;
use tlroa::logging::monitor_config_from_json;
use tlroa::logging::readback::{read_rrd, Recording};
use tlroa::logging::record::{self, Capture, FLOAT_TOL};
use tlroa::model::Settings;
use tlroa::monitor::{Monitor, MonitorConfig};

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A recording made by `tlroa record` or any run with the Rerun logger.
    pub file: PathBuf,
    /// Show at most this many differences.
    #[arg(long = "max-diffs", default_value_t = 20)]
    pub max_diffs: usize,
    /// Relative float tolerance of the comparison (absolute below 1). The
    /// default only absorbs libm differences; a recording made by an older
    /// engine differs by its TLRoA polygon (see `--boundary-tol`): use ~1e-3.
    #[arg(long = "rel-tol", default_value_t = FLOAT_TOL)]
    pub rel_tol: f64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Send the measurements to the transports at their original pace
    /// (to a running `tlroa monitor`), instead of comparing.
    #[arg(long)]
    pub republish: bool,
    #[cfg(any(feature = "zenoh", feature = "ros2"))]
    #[command(flatten)]
    pub feed: super::monitor::FeedArgs,
}

/// The settings and monitor configuration a recording was made with.
pub fn recorded_settings(rec: &Recording) -> Result<(Settings, MonitorConfig)> {
    let json = rec.settings_json.as_deref().context(
        "the recording has no config/settings; it cannot be replayed with the same parameters",
    )?;
    let settings: Settings =
        serde_json::from_str(json).context("config/settings is not a valid Settings JSON")?;
    settings.validate()?;
    let cfg = rec.monitor_config.as_deref().context(
        "the recording has no config/monitor; it cannot be replayed with the same monitor settings",
    )?;
    let cfg = monitor_config_from_json(cfg).map_err(anyhow::Error::msg)?;
    Ok((settings, cfg))
}

/// Run the monitor on the recorded measurements, in the recorded order.
pub fn recompute(rec: &Recording, settings: &Settings, cfg: &MonitorConfig) -> Result<Capture> {
    let table = Arc::new(compute_table(settings)?);
    let mut monitor = Monitor::new(table, cfg.clone());
    Ok(record::recompute(&rec.capture, &mut monitor))
}

pub fn replay(args: &ReplayArgs) -> Result<()> {
    if args.republish {
        #[cfg(any(feature = "zenoh", feature = "ros2"))]
        {
            let rec = read_rrd(&args.file)?;
            let ms: Vec<_> = rec
                .capture
                .measurements
                .iter()
                .map(|(_, m)| m.clone())
                .collect();
            let sent = super::monitor::republish(&ms, &args.feed)?;
            println!("republished {sent} of {} measurements", ms.len());
            return Ok(());
        }
        #[cfg(not(any(feature = "zenoh", feature = "ros2")))]
        anyhow::bail!(
            "this tlroa is built without the zenoh and ros2 features: nothing to republish on"
        );
    }
    if !(args.rel_tol.is_finite() && args.rel_tol >= 0.0) {
        anyhow::bail!(
            "--rel-tol must be a finite number ≥ 0, got {}",
            args.rel_tol
        );
    }
    let rec = read_rrd(&args.file)?;
    let (settings, cfg) = recorded_settings(&rec)?;
    let started = std::time::Instant::now();
    let cap = recompute(&rec, &settings, &cfg)?;
    let ms = started.elapsed().as_secs_f64() * 1e3;
    let diffs = rec.capture.diff(&cap, args.max_diffs, args.rel_tol);
    let r = &rec.capture;
    if args.json {
        println!(
            "{}",
            json!({
                "file": args.file.display().to_string(),
                "measurements": r.measurements.len(),
                "margins": r.margins.len(),
                "windows": r.windows.len(),
                "events": r.events.iter().map(|e| &e.1.text).collect::<Vec<_>>(),
                "replay_ms": ms,
                "rel_tol": args.rel_tol,
                "agree": diffs.is_empty(),
                "differences": diffs,
            })
        );
    } else {
        println!(
            "{}: {} measurements, {} margins, {} clearing-window messages, {} events; replayed in {ms:.0} ms (table included)",
            args.file.display(),
            r.measurements.len(),
            r.margins.len(),
            r.windows.len(),
            r.events.len()
        );
        for (_, e) in &r.events {
            println!("  {}: {}", e.converter_id, e.text);
        }
        if diffs.is_empty() {
            println!(
                "replay agrees with the recording (floats within {:e} relative).",
                args.rel_tol
            );
        } else {
            println!("replay DIFFERS from the recording:");
            for d in &diffs {
                println!("  {d}");
            }
        }
    }
    if !diffs.is_empty() {
        use std::io::Write;
        let _ = std::io::stdout().flush();
        std::process::exit(1);
    }
    Ok(())
}

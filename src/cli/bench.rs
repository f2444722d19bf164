//! `tlroa bench --scenario FILE.toml` (run the lab test-bench plant) and
//! `tlroa bench validate` (the TLRoA's clearing windows against the plant).
//!
//! ## What "stable" means here
//!
//! The TLRoA criterion is *inside `V ≤ c` at clearing + ramp + settle*
//! (`c` = 0.001 for the paper: |Δδ| ≲ 4.5 mrad, |ω| ≲ 0.09 rad/s), measured
//! from the nearest 2π image of the post-fault equilibrium. The bench's own
//! verdict ([`tlroa::bench::Verdict`]) uses bands (0.02 rad, 0.5 rad/s by
//! default) that are 4–6 times wider, so "in the bands by the deadline" is
//! reached about half a second earlier than "in the ellipse" and its window
//! edges are not the TLRoA's. `bench validate` therefore decides *observed
//! time-limited stable* exactly as the TLRoA does: `V` of the plant's true
//! (δ, ω) at the deadline (linearly interpolated between the two samples
//! around it) against the table's level. The bench's band verdicts are
//! reported beside it: settled in the bands by the deadline, and
//! *eventually* settled (the run extended by `--extra-s`).
//!
//! ## Observed critical clearing times
//!
//! `--bisect` scans the clearing time on a `--scan-step-s` grid, bisects
//! every change of the verdict to `--bisect-tol-s`, and pairs the observed
//! edges with the predicted ones in order (or, if the sequences differ, by
//! the nearest edge of the same direction within `--search-s`).
//!
//! Measured on paper-eq19: the reduced-order plant reproduces every edge
//! within the bisection tolerance; the averaged plant at the default 300 Hz
//! current loop has every edge 9–12 ms *later* (1.1 ms at 3 kHz: ∝ 1/α),
//! because i_d leaves 1 pu at inception through the loop's lag and the
//! `ω_g L i_d` term of v_q winds up the PLL integrator by `k_i ω_g L Δi_d/α`
//! (≈ 0.4 rad/s). Conservative for closing edges, not for re-opening ones.

use super::params::ParamArgs;
use super::progress;
use anyhow::{bail, Result};
use clap::{Args, Subcommand, ValueEnum};
use serde_json::json;
use std::io::Write;
use std::path::PathBuf;
use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::bench::edges::{check_edges, overrides_of, CheckOptions, INCEPTION_S};
use tlroa::bench::{
    self, BenchError, FaultFile, FaultOutcome, Outcome, PlantFile, PlantKind, Scenario,
    ScenarioFile, Verdict,
};
use tlroa::model::Settings;

/// `tlroa bench`: run a scenario, or `tlroa bench validate`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub action: Option<BenchAction>,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(Debug, Subcommand)]
pub enum BenchAction {
    /// Predicted clearing-window edges against the plant, cleared just before and after each.
    Validate(ValidateArgs),
}

/// Flags of a scenario run.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (see launch-scripts/scenarios/*.toml).
    #[arg(long, value_name = "FILE.toml")]
    pub scenario: Option<PathBuf>,
    /// Write the measurements to a file instead of publishing them (.csv or .jsonl).
    #[arg(long, value_name = "FILE.csv|FILE.jsonl")]
    pub out: Option<PathBuf>,
    /// Append the ground truth (true δ, ω, grid angle, phase) to every line of --out.
    #[arg(long, requires = "out")]
    pub truth: bool,
    /// Print the outcome as one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Sample rate of the stream [Hz] (default: the scenario's `output_rate_hz`).
    #[arg(long = "rate-hz")]
    pub rate_hz: Option<f64>,
    /// Publish as fast as the plant runs instead of in real time.
    #[arg(long = "as-fast-as-possible", conflicts_with = "out")]
    pub as_fast_as_possible: bool,
    /// Zenoh endpoint to connect to (repeatable; default tcp/127.0.0.1:7447,
    /// the monitor's default listener, unless --zenoh-listen is given).
    #[arg(
        long = "zenoh-connect",
        value_name = "ENDPOINT",
        conflicts_with = "out"
    )]
    pub zenoh_connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable; default none).
    #[arg(long = "zenoh-listen", value_name = "ENDPOINT", conflicts_with = "out")]
    pub zenoh_listen: Vec<String>,
    /// Zenoh's own configuration file (JSON5); the flags here are applied
    /// on top, and with a file there is no default endpoint. Default: the
    /// file named by ZENOH_CONFIG, if set.
    #[cfg(any(feature = "zenoh", feature = "ros2"))]
    #[arg(
        long = "zenoh-config",
        value_name = "FILE.json5",
        conflicts_with = "out"
    )]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode [default: the config file's, else peer].
    #[cfg(any(feature = "zenoh", feature = "ros2"))]
    #[arg(long = "zenoh-mode", value_parser = ["peer", "client"], conflicts_with = "out")]
    pub zenoh_mode: Option<String>,
    /// Wait this long after opening the transports before the first sample,
    /// so that subscribers can discover the publisher [s].
    #[arg(long = "start-delay-s", default_value_t = 0.0, conflicts_with = "out")]
    pub start_delay_s: f64,
    /// Wait at most this long for a subscriber on every transport before
    /// the first sample [s] (DDS discovery takes a few hundred ms: samples
    /// sent before it are lost to DDS).
    #[arg(
        long = "wait-subscribers-s",
        default_value_t = 5.0,
        conflicts_with = "out"
    )]
    pub wait_subscribers_s: f64,
    /// Do not publish over Zenoh.
    #[arg(long = "no-zenoh", conflicts_with = "out")]
    pub no_zenoh: bool,
    /// Do not publish over ROS 2 / DDS.
    #[arg(long = "no-dds", conflicts_with = "out")]
    pub no_dds: bool,
}

/// Which plant `bench validate` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlantChoice {
    /// dq current loops, L-grid current, SRF-PLL (the default).
    Averaged,
    /// The engine's own model (ideal current control): must agree exactly.
    ReducedOrder,
}

/// Flags of `bench validate`.
#[derive(Debug, Args)]
pub struct ValidateArgs {
    #[command(flatten)]
    pub params: ParamArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Clear this long before and after each predicted edge [s].
    #[arg(long = "offset-s", default_value_t = 2e-3)]
    pub offset_s: f64,
    /// Also locate the observed critical clearing time near each edge by bisection.
    #[arg(long)]
    pub bisect: bool,
    /// Bisection tolerance on the clearing time [s].
    #[arg(long = "bisect-tol-s", default_value_t = 1e-4)]
    pub bisect_tol_s: f64,
    /// Clearing-time grid of the search for observed edges [s]; narrower windows can be missed.
    #[arg(long = "scan-step-s", default_value_t = 1e-3)]
    pub scan_step_s: f64,
    /// Pair a predicted edge with an observed one at most this far away, when
    /// the two sequences do not pair up in order [s].
    #[arg(long = "search-s", default_value_t = 20e-3)]
    pub search_s: f64,
    /// Plant to run.
    #[arg(long, value_enum, default_value_t = PlantChoice::Averaged)]
    pub plant: PlantChoice,
    /// Closed-loop current-control bandwidth of the averaged plant [Hz].
    #[arg(long = "current-bandwidth-hz", default_value_t = bench::DEFAULT_CURRENT_BANDWIDTH_HZ)]
    pub current_bandwidth_hz: f64,
    /// Run on this long after the deadline for the "eventually settled" verdict [s].
    #[arg(long = "extra-s", default_value_t = 3.0)]
    pub extra_s: f64,
    /// Sample rate of the plant runs [Hz] (the deadline state is interpolated between samples).
    #[arg(long = "output-rate-hz", default_value_t = 2000.0)]
    pub output_rate_hz: f64,
}

pub fn run(args: &BenchArgs) -> Result<()> {
    match &args.action {
        Some(BenchAction::Validate(v)) => validate_cmd(v),
        None => run_scenario(&args.run),
    }
}

// ---------------------------------------------------------------------------
// tlroa bench --scenario
// ---------------------------------------------------------------------------

/// A bench error on one line: the TOML parser's multi-line report (location,
/// source snippet, message) becomes `origin: line L, column C: message`.
pub fn one_line(e: &BenchError) -> String {
    match e {
        BenchError::Parse { origin, message } if message.contains('\n') => {
            let lines: Vec<&str> = message.lines().map(str::trim).collect();
            let at = lines[0]
                .trim_start_matches("TOML parse error at ")
                .to_string();
            // The snippet lines are "|", "N | text" or "| ^^^"; the message follows them.
            let is_snippet = |l: &str| {
                l.is_empty()
                    || l.starts_with('|')
                    || l.split_once(" |")
                        .is_some_and(|(n, _)| n.trim().parse::<u64>().is_ok())
            };
            let msg: Vec<&str> = lines[1..]
                .iter()
                .copied()
                .filter(|l| !is_snippet(l))
                .collect();
            format!("scenario {origin}: {at}: {}", msg.join("; "))
        }
        other => other.to_string().replace('\n', " "),
    }
}

fn bench_err(e: BenchError) -> anyhow::Error {
    anyhow::anyhow!(one_line(&e))
}

fn run_scenario(args: &RunArgs) -> Result<()> {
    let Some(path) = args.scenario.as_deref() else {
        bail!("give --scenario FILE.toml (or use `tlroa bench validate`)");
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    if bench::farm::is_farm(&text) {
        return run_farm(args, path, &text);
    }
    let mut sc = Scenario::from_toml_file(path).map_err(bench_err)?;
    if let Some(r) = args.rate_hz {
        sc.output_rate_hz = r;
        sc.validate()
            .map_err(|e| anyhow::anyhow!("--rate-hz: {}", one_line(&e)))?;
    }
    let samples = (sc.duration_s * sc.output_rate_hz + 1e-9).floor() as u64 + 1;
    let started = std::time::Instant::now();
    let (outcome, sent, interrupted) = match args.out.as_deref() {
        Some(out_path) => {
            let o = bench::write_samples_to_file(&sc, out_path, args.truth).map_err(bench_err)?;
            (o, samples, false)
        }
        None => publish(&sc, args)?,
    };
    let wall_s = started.elapsed().as_secs_f64();
    let mut out = std::io::stdout().lock();
    let target = match args.out.as_deref() {
        Some(p) => p.display().to_string(),
        None => transport_names(args).join(" + "),
    };
    if args.json {
        let doc = json!({
            "scenario": path,
            "out": args.out,
            "transports": args.out.is_none().then(|| transport_names(args)),
            "samples": sent,
            "interrupted": interrupted,
            "duration_s": sc.duration_s,
            "rate_hz": sc.output_rate_hz,
            "wall_s": wall_s,
            "all_settled": outcome.all_settled(),
            "outcome": outcome,
        });
        writeln!(out, "{}", serde_json::to_string(&doc)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "{}: {sent} samples of {} s at {} Hz {} {target} in {wall_s:.2} s{}",
        sc.converter_id,
        sc.duration_s,
        sc.output_rate_hz,
        if args.out.is_some() {
            "written to"
        } else {
            "published on"
        },
        if interrupted {
            " (interrupted: the outcome so far)"
        } else {
            ""
        }
    )?;
    for line in outcome_words(&outcome) {
        writeln!(out, "{line}")?;
    }
    Ok(())
}

/// A farm scenario: every converter's samples, interleaved, to `--out`;
/// each converter's true outcome.
fn run_farm(args: &RunArgs, path: &std::path::Path, text: &str) -> Result<()> {
    let file = bench::farm::FarmScenarioFile::from_toml_str(text, &path.display().to_string())
        .map_err(bench_err)?;
    let mut farm = file.resolve().map_err(bench_err)?;
    if let Some(r) = args.rate_hz {
        for sc in &mut farm.converters {
            sc.output_rate_hz = r;
            sc.validate()
                .map_err(|e| anyhow::anyhow!("--rate-hz: {}", one_line(&e)))?;
        }
    }
    let started = std::time::Instant::now();
    let (outcomes, sent, interrupted) = match args.out.as_deref() {
        Some(out_path) => {
            let o = bench::write_farm_samples_to_file(&farm, out_path, args.truth)
                .map_err(bench_err)?;
            let samples: u64 = farm
                .converters
                .iter()
                .map(|sc| (sc.duration_s * sc.output_rate_hz + 1e-9).floor() as u64 + 1)
                .sum();
            (o, samples, false)
        }
        None => publish_farm(&farm, args)?,
    };
    let wall_s = started.elapsed().as_secs_f64();
    let target = match args.out.as_deref() {
        Some(p) => format!("written to {}", p.display()),
        None => format!("published on {}", transport_names(args).join(" + ")),
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        let per: serde_json::Map<String, serde_json::Value> = farm
            .converters
            .iter()
            .zip(&outcomes)
            .map(|(sc, o)| Ok((sc.converter_id.clone(), serde_json::to_value(o)?)))
            .collect::<Result<_, serde_json::Error>>()?;
        let doc = json!({
            "scenario": path,
            "out": args.out,
            "transports": args.out.is_none().then(|| transport_names(args)),
            "converters": farm.converters.len(),
            "samples": sent,
            "interrupted": interrupted,
            "wall_s": wall_s,
            "outcomes": per,
        });
        writeln!(out, "{}", serde_json::to_string(&doc)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "farm of {} converters: {sent} samples {target} in {wall_s:.2} s{}",
        farm.converters.len(),
        if interrupted {
            " (interrupted: the outcome so far)"
        } else {
            ""
        }
    )?;
    for (sc, o) in farm.converters.iter().zip(&outcomes) {
        for line in outcome_words(o) {
            writeln!(out, "{}: {line}", sc.converter_id)?;
        }
    }
    Ok(())
}

fn transport_names(args: &RunArgs) -> Vec<&'static str> {
    let mut v = Vec::new();
    if !args.no_zenoh {
        v.push("zenoh");
    }
    if !args.no_dds {
        v.push("ros2");
    }
    v
}

/// What both publish paths start from: the flags checked, the transports'
/// configuration (loopback by default), the runtime.
#[cfg(any(feature = "zenoh", feature = "ros2"))]
fn publish_setup(args: &RunArgs) -> Result<(tlroa::transport::Config, tokio::runtime::Runtime)> {
    use tlroa::transport::Config;
    if args.no_zenoh && args.no_dds {
        bail!(
            "--no-zenoh and --no-dds leave nothing to publish on; use --out FILE to write a file"
        );
    }
    let from_file = args.zenoh_config.is_some()
        || std::env::var_os("ZENOH_CONFIG").is_some_and(|v| !v.is_empty());
    let zenoh_connect =
        if args.zenoh_connect.is_empty() && args.zenoh_listen.is_empty() && !from_file {
            vec!["tcp/127.0.0.1:7447".to_string()]
        } else {
            args.zenoh_connect.clone()
        };
    let config = Config {
        zenoh: !args.no_zenoh,
        zenoh_listen: args.zenoh_listen.clone(),
        zenoh_connect,
        zenoh_config_file: args.zenoh_config.clone(),
        zenoh_mode: args.zenoh_mode.clone(),
        dds: !args.no_dds,
        ..Config::default()
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    for (flag, v) in [
        ("--start-delay-s", args.start_delay_s),
        ("--wait-subscribers-s", args.wait_subscribers_s),
    ] {
        if !(v.is_finite() && (0.0..=3600.0).contains(&v)) {
            bail!("{flag} must be a number of seconds in [0, 3600], got {v}");
        }
    }
    Ok((config, rt))
}

/// Publish every sample as a `ConverterMeasurement`, paced in real time
/// unless `--as-fast-as-possible`; stamps are the start's wall-clock time
/// plus the sample time. Ctrl-C stops early. Returns (outcome so far,
/// samples sent, interrupted).
#[cfg(any(feature = "zenoh", feature = "ros2"))]
fn publish(sc: &Scenario, args: &RunArgs) -> Result<(Outcome, u64, bool)> {
    let mut sim = tlroa::bench::Simulation::new(sc).map_err(bench_err)?;
    let (sent, interrupted) = publish_samples(
        args,
        std::slice::from_ref(&sc.converter_id),
        &mut sim.by_ref().map(|r| r.map(|r| r.sample)),
    )?;
    Ok((sim.outcome(), sent, interrupted))
}

/// Publish a farm's converters from one process: each on its own key,
/// interleaved in time order, paced as [`publish`] paces one.
#[cfg(any(feature = "zenoh", feature = "ros2"))]
fn publish_farm(
    farm: &bench::farm::FarmScenario,
    args: &RunArgs,
) -> Result<(Vec<Outcome>, u64, bool)> {
    let mut sim = bench::farm::FarmSimulation::new(farm).map_err(bench_err)?;
    let ids: Vec<String> = farm
        .converters
        .iter()
        .map(|c| c.converter_id.clone())
        .collect();
    let (sent, interrupted) = publish_samples(
        args,
        &ids,
        &mut sim.by_ref().map(|(_, r)| r.map(|r| r.sample)),
    )?;
    Ok((sim.outcomes(), sent, interrupted))
}

#[cfg(not(any(feature = "zenoh", feature = "ros2")))]
fn publish_farm(_: &bench::farm::FarmScenario, _: &RunArgs) -> Result<(Vec<Outcome>, u64, bool)> {
    bail!("this tlroa is built without the zenoh and ros2 features: nothing to publish on; use --out FILE.csv|FILE.jsonl")
}

/// Publish `samples` (of the converters `ids`) on the transports the flags
/// say; returns (samples sent, interrupted).
#[cfg(any(feature = "zenoh", feature = "ros2"))]
fn publish_samples(
    args: &RunArgs,
    ids: &[String],
    samples: &mut dyn Iterator<Item = Result<tlroa::bench::Sample, BenchError>>,
) -> Result<(u64, bool)> {
    use std::time::{Duration, SystemTime, UNIX_EPOCH};
    use tlroa::transport::feed::Feed;
    use tlroa::wire::{ConverterMeasurement, Time};
    let (config, rt) = publish_setup(args)?;
    rt.block_on(async {
        let mut feed = Feed::open(&config).await?;
        let wait = Duration::from_secs_f64(args.wait_subscribers_s);
        // Every converter's publishers declared (and matched) before the
        // first sample; the wait is shared.
        let until = tokio::time::Instant::now() + wait;
        for id in ids {
            let left = until.saturating_duration_since(tokio::time::Instant::now());
            let alone = feed.wait_for_subscribers(id, left).await?;
            if !alone.is_empty() {
                eprintln!(
                    "tlroa: {id}: no subscriber on {} after {:.1} s; streaming anyway",
                    alone.join(", "),
                    args.wait_subscribers_s
                );
            }
        }
        tokio::time::sleep(Duration::from_secs_f64(args.start_delay_s)).await;
        let epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        let t0 = tokio::time::Instant::now();
        let ctrl_c = tokio::signal::ctrl_c();
        tokio::pin!(ctrl_c);
        let (mut sent, mut interrupted) = (0u64, false);
        for r in samples {
            let s = r.map_err(bench_err)?;
            let at = Duration::from_secs_f64(s.time.max(0.0));
            if !args.as_fast_as_possible {
                tokio::select! {
                    _ = tokio::time::sleep_until(t0 + at) => {}
                    _ = &mut ctrl_c => { interrupted = true; break; }
                }
            }
            let stamp = epoch + at;
            let m = ConverterMeasurement {
                stamp: Time {
                    sec: i32::try_from(stamp.as_secs()).unwrap_or(i32::MAX),
                    nanosec: stamp.subsec_nanos(),
                },
                ..s.to_measurement()
            };
            feed.send(&m).await?;
            sent += 1;
        }
        feed.close().await;
        Ok((sent, interrupted))
    })
}

#[cfg(not(any(feature = "zenoh", feature = "ros2")))]
fn publish(_: &Scenario, _: &RunArgs) -> Result<(Outcome, u64, bool)> {
    bail!("this tlroa is built without the zenoh and ros2 features: nothing to publish on; use --out FILE.csv|FILE.jsonl")
}

/// The true outcome of a run, one sentence per fault.
pub fn outcome_words(o: &Outcome) -> Vec<String> {
    o.faults.iter().map(fault_words).collect()
}

fn fault_words(f: &FaultOutcome) -> String {
    let head = format!(
        "fault {} (on at {:.3} s, cleared at {:.3} s after {:.1} ms):",
        f.fault,
        f.inception_s,
        f.clearing_s,
        (f.clearing_s - f.inception_s) * 1e3
    );
    // The engine's own verdict: in `V ≤ c` at the horizon, or not.
    let engine = match f.time_limited_stable() {
        Some(true) => format!(
            " Time-limited stable: inside V ≤ c at the TLRoA horizon ({:.3} s).",
            f.deadline_s
        ),
        Some(false) => format!(
            " Not time-limited stable: outside V ≤ c at the TLRoA horizon ({:.3} s).",
            f.deadline_s
        ),
        None => String::new(),
    };
    let words = match f.verdict {
        Verdict::Settled {
            at_s,
            equilibrium_delta_rad,
            pole_slips,
        } => {
            let by = if f.settled_by_deadline() {
                format!("before the TLRoA horizon ({:.3} s)", f.deadline_s)
            } else {
                format!("after the TLRoA horizon ({:.3} s)", f.deadline_s)
            };
            let slips = match pole_slips {
                0 => "without a pole slip".to_string(),
                1 => format!("after 1 pole slip, at δ = {equilibrium_delta_rad:.3} rad"),
                n => format!("after {n} pole slips, at δ = {equilibrium_delta_rad:.3} rad"),
            };
            format!("{head} resynchronised, settled (in the bands) at {at_s:.3} s {by}, {slips}.")
        }
        Verdict::LostSynchronism { at_s, pole_slips } => format!(
            "{head} LOST SYNCHRONISM: first pole slip at {at_s:.3} s, {pole_slips} slip(s), never settled."
        ),
        Verdict::Undecided => format!(
            "{head} undecided: still swinging when its window ended (make duration_s longer)."
        ),
    };
    words + &engine
}

// ---------------------------------------------------------------------------
// tlroa bench validate
// ---------------------------------------------------------------------------

/// A bench scenario of the settings' fault for one ramp rate; the clearing
/// time and duration are set per run by [`tlroa::bench::edges::observe`].
pub fn template(
    settings: &Settings,
    plant: PlantChoice,
    current_bandwidth_hz: f64,
    output_rate_hz: f64,
) -> Result<Scenario, BenchError> {
    let plant = match plant {
        PlantChoice::ReducedOrder => PlantFile::default(),
        PlantChoice::Averaged => PlantFile {
            kind: PlantKind::Averaged,
            current_bandwidth_hz: Some(current_bandwidth_hz),
            ..PlantFile::default()
        },
    };
    ScenarioFile {
        converter_id: Some("bench-validate".into()),
        duration_s: INCEPTION_S + 1.0,
        output_rate_hz: Some(output_rate_hz),
        system: overrides_of(settings),
        faults: vec![FaultFile {
            inception_s: INCEPTION_S,
            clearing_s: INCEPTION_S + 0.01,
            ..FaultFile::default()
        }],
        plant,
        ..ScenarioFile::default()
    }
    .resolve()
}

fn validate_cmd(args: &ValidateArgs) -> Result<()> {
    for (name, v) in [
        ("--offset-s", args.offset_s),
        ("--bisect-tol-s", args.bisect_tol_s),
        ("--search-s", args.search_s),
        ("--scan-step-s", args.scan_step_s),
        ("--extra-s", args.extra_s),
        ("--output-rate-hz", args.output_rate_hz),
        ("--current-bandwidth-hz", args.current_bandwidth_hz),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be a positive number, got {v}");
        }
    }
    if args.output_rate_hz < 200.0 {
        bail!(
            "--output-rate-hz must be ≥ 200 Hz (the deadline state is interpolated between samples), got {}",
            args.output_rate_hz
        );
    }
    let settings = args.params.resolve()?;
    let table = super::engine::compute_table(&settings)?;
    let pred =
        FaultOnPrediction::from_pre_fault(&table.params, &table.scenario, settings.horizon_s)?;
    let windows = all_windows(&pred, &table);
    let template = template(
        &settings,
        args.plant,
        args.current_bandwidth_hz,
        args.output_rate_hz,
    )
    .map_err(bench_err)?;
    let opts = CheckOptions {
        offset_s: args.offset_s,
        bisect: args.bisect.then_some((args.scan_step_s, args.bisect_tol_s)),
        search_s: args.search_s,
        extra_s: args.extra_s,
    };
    let n: usize = windows
        .iter()
        .map(|w| w.critical_clearing_times_s.len())
        .sum();
    let bar = progress::bar(n as u64, "plant runs at the edges");
    let started = std::time::Instant::now();
    let (checks, observed) =
        check_edges(&template, &table, &windows, &opts, &|| bar.inc(1)).map_err(bench_err)?;
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();
    let all_agree = checks.iter().all(|c| c.agree);
    let max_diff = checks
        .iter()
        .filter_map(|c| c.difference_s)
        .map(f64::abs)
        .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.max(d))));
    let plant = match args.plant {
        PlantChoice::Averaged => format!(
            "averaged (current loop {} Hz, filter {} pu)",
            args.current_bandwidth_hz,
            bench::DEFAULT_FILTER_L_PU
        ),
        PlantChoice::ReducedOrder => "reduced-order (the engine's model)".to_string(),
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        let doc = json!({
            "settings": settings,
            "plant": plant,
            "current_bandwidth_hz": (args.plant == PlantChoice::Averaged).then_some(args.current_bandwidth_hz),
            "level": table.level,
            "lyapunov_abc": table.lyapunov.coefficients(),
            "offset_s": args.offset_s,
            "bisect_tol_s": args.bisect.then_some(args.bisect_tol_s),
            "scan_step_s": args.bisect.then_some(args.scan_step_s),
            "extra_s": args.extra_s,
            "output_rate_hz": args.output_rate_hz,
            "windows": windows,
            "edges": checks,
            "observed": observed,
            "all_agree": all_agree,
            "max_abs_difference_s": max_diff,
            "wall_s": wall_s,
        });
        writeln!(out, "{}", serde_json::to_string(&doc)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "Plant: {plant}; preset {}; cleared {:.1} ms before and after each predicted edge.",
        args.params.preset.as_deref().unwrap_or("paper-eq19"),
        args.offset_s * 1e3
    )?;
    writeln!(
        out,
        "Stable = inside V ≤ {:.1e} at clearing + ramp + {} s (the TLRoA's definition) from the plant's true δ, ω;\n\
         'eventually' = the bench's band verdict after {} s more.",
        table.level, settings.settle_s, args.extra_s
    )?;
    let sw = |s: bool| if s { "stable" } else { "unstable" };
    let so = |s: Option<bool>| s.map_or("-", |s| if s { "stable" } else { "unstable" });
    writeln!(
        out,
        "\n{:>7}  {:>8}  {:>19}  {:>19}  {:>19}  {:>5}  {:>10}  {:>8}",
        "kA/s",
        "edge s",
        "expected −/+",
        "observed −/+",
        "eventually −/+",
        "agree",
        "observed s",
        "Δ ms"
    )?;
    for c in &checks {
        writeln!(
            out,
            "{:>7.1}  {:>8.4}  {:>19}  {:>19}  {:>19}  {:>5}  {:>10}  {:>8}",
            c.ramp_ka_per_s,
            c.edge_s,
            format!("{}/{}", sw(c.expected_before), sw(c.expected_after)),
            format!(
                "{}/{}",
                sw(c.before.time_limited_stable),
                sw(c.after.time_limited_stable)
            ),
            format!(
                "{}/{}",
                so(c.before.eventually_settled),
                so(c.after.eventually_settled)
            ),
            if c.agree { "yes" } else { "NO" },
            c.observed_edge_s.map_or(
                if args.bisect {
                    "not found".into()
                } else {
                    "-".into()
                },
                |t| format!("{t:.4}")
            ),
            c.difference_s
                .map_or("-".into(), |d| format!("{:+.2}", d * 1e3)),
        )?;
    }
    for o in &observed {
        let list: Vec<String> = o.edges.iter().map(|e| format!("{:.4}", e.edge_s)).collect();
        writeln!(
            out,
            "{:>7.1}  observed edges (scan {} ms, bisection {} ms): {}{}",
            o.ramp_ka_per_s,
            args.scan_step_s * 1e3,
            args.bisect_tol_s * 1e3,
            if list.is_empty() {
                "none".into()
            } else {
                list.join(", ")
            },
            if o.paired_in_order {
                "; paired with the predicted ones in order"
            } else {
                "; NOT the predicted sequence: paired by nearest edge of the same direction"
            }
        )?;
    }
    writeln!(
        out,
        "\n{} of {} edges agree on both sides{}; the plant runs took {wall_s:.1} s.",
        checks.iter().filter(|c| c.agree).count(),
        checks.len(),
        max_diff.map_or(String::new(), |d| format!(
            "; observed critical clearing times within {:.2} ms of the predicted ones",
            d * 1e3
        )),
    )?;
    Ok(())
}

//! `tlroa windows`, `tlroa boundary`, `tlroa validate`.

use super::params::ParamArgs;
use super::progress;
use anyhow::Result;
use clap::Args;
use serde_json::json;
use std::io::Write;
use tlroa::assessment::{all_windows, FaultOnPrediction};
use tlroa::model::Settings;
use tlroa::table::TlroaTable;
use tlroa::validate::{validate, validate_boundary};

#[derive(Debug, Args)]
pub struct EngineArgs {
    #[command(flatten)]
    pub params: ParamArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct ValidateArgs {
    #[command(flatten)]
    pub common: EngineArgs,
    /// Clearing-time grid step of the brute force [s].
    #[arg(long = "grid-step-s", default_value_t = 1e-3)]
    pub grid_step_s: f64,
    /// Disagreements this close to a TLRoA edge are not counted as errors [s].
    #[arg(long = "edge-margin-s", default_value_t = 0.5e-3)]
    pub edge_margin_s: f64,
    /// Boundary probes: this many in-band boundary segments per ramp rate
    /// get a point simulated to either side of their midpoint (0: none).
    #[arg(long = "boundary-probes", default_value_t = 200)]
    pub boundary_probes: usize,
    /// How far off the boundary the probes sit, in boundary tolerances.
    #[arg(long = "probe-offset-tols", default_value_t = 1.0)]
    pub probe_offset_tols: f64,
}

/// Compute the table with a progress bar (one tick per ramp rate).
pub fn compute_table(settings: &Settings) -> Result<TlroaTable, tlroa::Error> {
    let sc = settings.scenario();
    let bar = progress::bar(sc.ramp_rates_a_per_s.len() as u64, "TLRoA per ramp rate");
    let table = TlroaTable::compute(&settings.system(), &sc, &|_| bar.inc(1));
    bar.finish_and_clear();
    table
}

/// The ramp rates whose TLRoA could not be had, as JSON entries in the
/// scenario's order (beside the others' in each command's output).
fn not_known_json(table: &TlroaTable) -> Vec<serde_json::Value> {
    table
        .ramps()
        .filter_map(|r| r.err())
        .map(|f| json!({"ramp_ka_per_s": f.ramp_a_per_s / 1e3, "not_known": f.reason}))
        .collect()
}

/// Say which ramp rates are not known, in plain words.
fn write_not_known(out: &mut impl Write, table: &TlroaTable) -> std::io::Result<()> {
    for f in table.ramps().filter_map(|r| r.err()) {
        writeln!(
            out,
            "\nramp {:.1} kA/s  NOT KNOWN (no TLRoA; never read as stable): {}",
            f.ramp_a_per_s / 1e3,
            f.reason
        )?;
    }
    Ok(())
}

/// After the output: a ramp rate asked for and not answered is a failure
/// of the command (exit code 2), never a silent omission.
fn fail_if_not_known(table: &TlroaTable) -> Result<()> {
    let missing: Vec<String> = table
        .ramps()
        .filter_map(|r| r.err())
        .map(|f| format!("{:.1} kA/s", f.ramp_a_per_s / 1e3))
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    anyhow::bail!(
        "the TLRoA of {} of {} ramp rate(s) is not known: {} (reasons above)",
        missing.len(),
        table.scenario.ramp_rates_a_per_s.len(),
        missing.join(", ")
    )
}

fn header(settings: &Settings, table: &TlroaTable) -> serde_json::Value {
    json!({
        "settings": settings,
        "level": table.level,
        "auto_level": table.auto_level,
        "lyapunov_abc": table.lyapunov.coefficients(),
        "horizon_s": settings.horizon_s,
        "metric": {"omega_scale_rad_s": settings.omega_scale_rad_s, "boundary_tol": settings.boundary_tol},
    })
}

pub fn windows(args: &EngineArgs) -> Result<()> {
    let mut out = std::io::stdout().lock();
    let settings = args.params.resolve()?;
    let table = compute_table(&settings)?;
    let pred =
        FaultOnPrediction::from_pre_fault(&table.params, &table.scenario, settings.horizon_s)?;
    let started = std::time::Instant::now();
    let windows = all_windows(&pred, &table);
    let windows_ms = started.elapsed().as_secs_f64() * 1e3;
    if args.json {
        let mut doc = header(&settings, &table);
        doc["ramp_rates"] = windows
            .iter()
            .zip(&table.entries)
            .map(|(w, e)| {
                json!({
                    "ramp_ka_per_s": w.ramp_a_per_s / 1e3,
                    "stable_intervals_s": w.stable_intervals_s,
                    "critical_clearing_times_s": w.critical_clearing_times_s,
                    "boundary_samples": e.tlroa.samples(),
                    "tlroa_area_rad2_per_s": e.tlroa.area(),
                    "covered_omega_rad_s": e.tlroa.covered_x2,
                    "tracking": e.tlroa.stats,
                    "compute_ms": e.tlroa.compute_ms,
                })
            })
            .collect();
        doc["not_known"] = json!(not_known_json(&table));
        doc["windows_ms"] = json!(windows_ms);
        writeln!(out, "{}", serde_json::to_string(&doc)?)?;
        return fail_if_not_known(&table);
    }
    let (a, b, c) = table.lyapunov.coefficients();
    writeln!(
        out,
        "V = {a:.4}·Δδ² + {b:.5}·Δδ·ω + {c:.4}·ω²,  level c = {:.4e}, settle {} s, horizon {} s",
        table.level, settings.settle_s, settings.horizon_s
    )?;
    for (w, e) in windows.iter().zip(&table.entries) {
        writeln!(
            out,
            "\nramp {:.1} kA/s  (TLRoA: {} boundary samples, area {:.1} rad²/s, {:.0} ms)",
            w.ramp_a_per_s / 1e3,
            e.tlroa.samples(),
            e.tlroa.area(),
            e.tlroa.compute_ms
        )?;
        writeln!(out, "  stable if cleared within (s after fault inception):")?;
        for iv in &w.stable_intervals_s {
            let open = if iv[1] >= settings.horizon_s {
                "  (open at the horizon)"
            } else {
                ""
            };
            writeln!(out, "    {:8.4} … {:8.4}{open}", iv[0], iv[1])?;
        }
        if w.stable_intervals_s.is_empty() {
            writeln!(out, "    never, within the horizon")?;
        }
        let ccts: Vec<String> = w
            .critical_clearing_times_s
            .iter()
            .map(|t| format!("{t:.4}"))
            .collect();
        writeln!(
            out,
            "  critical clearing times: {}",
            if ccts.is_empty() {
                "none".into()
            } else {
                ccts.join(", ")
            }
        )?;
    }
    write_not_known(&mut out, &table)?;
    fail_if_not_known(&table)
}

pub fn boundary(args: &EngineArgs) -> Result<()> {
    let mut out = std::io::stdout().lock();
    let settings = args.params.resolve()?;
    let table = compute_table(&settings)?;
    if args.json {
        let mut doc = header(&settings, &table);
        doc["ramp_rates"] = table
            .entries
            .iter()
            .map(|e| {
                let v = e.tlroa.vertices();
                json!({
                    "ramp_ka_per_s": e.ramp_a_per_s / 1e3,
                    "delta_rad": v.iter().map(|p| p[0]).collect::<Vec<_>>(),
                    "omega_rad_s": v.iter().map(|p| p[1]).collect::<Vec<_>>(),
                    "samples": e.tlroa.samples(),
                    "covered_omega_rad_s": e.tlroa.covered_x2,
                    "tracking": e.tlroa.stats,
                    "level": e.tlroa.level,
                    "settle_s": e.tlroa.settle_s,
                    "compute_ms": e.tlroa.compute_ms,
                })
            })
            .collect();
        doc["not_known"] = json!(not_known_json(&table));
        writeln!(out, "{}", serde_json::to_string(&doc)?)?;
        return fail_if_not_known(&table);
    }
    for e in &table.entries {
        let v = e.tlroa.vertices();
        let (dmin, dmax) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p[0]), a.1.max(p[0])));
        let (wmin, wmax) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p[1]), a.1.max(p[1])));
        writeln!(
            out,
            "ramp {:.1} kA/s: {} boundary points (segments ≤ {} in the metric with ω/{} rad/s inside the covered band ω ∈ [{:.1}, {:.1}] rad/s); in the band δ ∈ [{dmin:.3}, {dmax:.3}] rad, ω ∈ [{wmin:.2}, {wmax:.2}] rad/s, area {:.1} rad²/s; {:.0} ms, settling integrated {:.2} of {} s",
            e.ramp_a_per_s / 1e3,
            e.tlroa.samples(),
            settings.boundary_tol,
            settings.omega_scale_rad_s,
            e.tlroa.covered_x2.0,
            e.tlroa.covered_x2.1,
            e.tlroa.area(),
            e.tlroa.compute_ms,
            e.tlroa.stats.settle_integrated_s,
            settings.settle_s,
        )?;
    }
    write_not_known(&mut out, &table)?;
    writeln!(out, "(use --json for the polygons)")?;
    fail_if_not_known(&table)
}

pub fn validate_cmd(args: &ValidateArgs) -> Result<()> {
    let mut out = std::io::stdout().lock();
    let settings = args.common.params.resolve()?;
    let table = compute_table(&settings)?;
    let pred =
        FaultOnPrediction::from_pre_fault(&table.params, &table.scenario, settings.horizon_s)?;
    let n = tlroa::validate::clearing_grid(0.0, settings.horizon_s, args.grid_step_s).len() as u64
        * table.entries.len() as u64;
    let bar = progress::bar(n, "brute-force clearing times");
    let report = validate(&table, &pred, args.grid_step_s, args.edge_margin_s, &|| {
        bar.inc(1)
    })?;
    bar.finish_and_clear();
    let boundary = if args.boundary_probes > 0 {
        let bar = progress::bar(table.entries.len() as u64, "boundary probes per ramp rate");
        let b = table
            .entries
            .iter()
            .map(|e| {
                let r = validate_boundary(&table, e, args.boundary_probes, args.probe_offset_tols);
                bar.inc(1);
                r
            })
            .collect::<Result<Vec<_>, _>>()?;
        bar.finish_and_clear();
        b
    } else {
        Vec::new()
    };
    // A probe called stable that does not settle is a wrong answer; one
    // called unstable that settles is a piece of the region the TLRoA
    // missed (conservative): reported, not failed.
    let ok = report.iter().all(|r| {
        r.disagreements_away_from_edges == 0
            && r.eventual_violations == 0
            && r.window_midpoints_unstable == 0
    }) && boundary.iter().all(|b| b.false_stable == 0);
    if args.common.json {
        let mut doc = header(&settings, &table);
        doc["grid_step_s"] = json!(args.grid_step_s);
        doc["edge_margin_s"] = json!(args.edge_margin_s);
        doc["agree"] = json!(ok);
        doc["boundary_probes"] = json!(boundary);
        doc["not_known"] = json!(not_known_json(&table));
        doc["ramp_rates"] = report
            .iter()
            .map(|r| {
                json!({
                    "ramp_ka_per_s": r.ramp_a_per_s / 1e3,
                    "tlroa_intervals_s": r.tlroa.stable_intervals_s,
                    "brute_force_intervals_s": r.brute_force_intervals_s,
                    "eventually_stable_intervals_s": r.eventually_stable_intervals_s,
                    "grid_points": r.grid_points,
                    "disagreements": r.disagreements,
                    "disagreements_away_from_edges": r.disagreements_away_from_edges,
                    "eventual_violations": r.eventual_violations,
                    "window_midpoints_unstable": r.window_midpoints_unstable,
                })
            })
            .collect();
        writeln!(out, "{}", serde_json::to_string(&doc)?)?;
    } else {
        for r in &report {
            writeln!(
                out,
                "ramp {:.1} kA/s, {} clearing times every {} s:",
                r.ramp_a_per_s / 1e3,
                r.grid_points,
                args.grid_step_s
            )?;
            writeln!(
                out,
                "  TLRoA       {}",
                fmt_intervals(&r.tlroa.stable_intervals_s)
            )?;
            writeln!(
                out,
                "  brute force {}",
                fmt_intervals(&r.brute_force_intervals_s)
            )?;
            writeln!(
                out,
                "  eventually  {}",
                fmt_intervals(&r.eventually_stable_intervals_s)
            )?;
            writeln!(
            out,
                "  {} disagreements, {} of them farther than {} s from an edge; {} TLRoA-stable points not eventually stable",
                r.disagreements, r.disagreements_away_from_edges, args.edge_margin_s, r.eventual_violations
            )?;
        }
        for b in &boundary {
            writeln!(
                out,
                "ramp {:.1} kA/s, boundary probes {} tolerance(s) off: {} simulated ({} of them in the middle of a thin tongue; {} in a thinner one or outside the band, left out), {} called stable that do not settle, {} called unstable that settle",
                b.ramp_a_per_s / 1e3,
                b.offset_tols,
                b.probes,
                b.tongue_probes,
                b.skipped,
                b.false_stable,
                b.false_unstable
            )?;
            for (p, d) in &b.examples {
                writeln!(
                    out,
                    "  at δ {:.4} rad, ω {:.3} rad/s (signed distance {:.4})",
                    p[0], p[1], d
                )?;
            }
        }
        write_not_known(&mut out, &table)?;
        writeln!(
            out,
            "{}",
            if ok {
                "TLRoA and brute force agree."
            } else {
                "TLRoA and brute force DISAGREE."
            }
        )?;
    }
    if !ok {
        anyhow::bail!("validation failed: the TLRoA answer differs from brute force");
    }
    fail_if_not_known(&table)
}

fn fmt_intervals(v: &[[f64; 2]]) -> String {
    if v.is_empty() {
        return "none".into();
    }
    v.iter()
        .map(|w| format!("[{:.4}, {:.4}]", w[0], w[1]))
        .collect::<Vec<_>>()
        .join(" ")
}

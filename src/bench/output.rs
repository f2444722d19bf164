//! Writing a run to a file, without any transport.
//!
//! Two formats, chosen by the file extension: CSV (`.csv`, a header line,
//! then one line per sample) and JSON lines (`.jsonl` / `.ndjson`, one object
//! per sample). Floats are written in the shortest round-trip form: CSV
//! read back with `str::parse::<f64>` gives the very same samples (JSON read
//! with serde_json's default parser may differ by an ulp).

use std::io::{BufWriter, Write};
use std::path::Path;

use super::outcome::Outcome;
use super::scenario::Scenario;
use super::sim::{Record, Simulation};
use super::BenchError;

/// File format of [`write_samples`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Csv,
    JsonLines,
}

impl Format {
    /// From a path's extension: `.csv` or `.jsonl` / `.ndjson`.
    pub fn from_path(path: &Path) -> Result<Format, BenchError> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("csv") => Ok(Format::Csv),
            Some("jsonl") | Some("ndjson") => Ok(Format::JsonLines),
            _ => Err(BenchError::Invalid(format!(
                "{}: output format is chosen by extension, .csv or .jsonl",
                path.display()
            ))),
        }
    }
}

/// CSV header of the sample fields (then the truth fields if asked for).
pub const CSV_HEADER: &str = "time,converter_id,v_d,v_q,i_d,i_q,pll_angle,pll_frequency";
/// CSV header of the appended ground truth.
pub const CSV_TRUTH_HEADER: &str = "true_delta,true_omega,grid_angle,phase";

fn write_err(e: std::io::Error) -> BenchError {
    BenchError::Write(e.to_string())
}

fn write_record<W: Write>(
    w: &mut W,
    r: &Record,
    format: Format,
    truth: bool,
) -> Result<(), BenchError> {
    let s = &r.sample;
    match format {
        Format::Csv => {
            write!(
                w,
                "{},{},{},{},{},{},{},{}",
                s.time, s.converter_id, s.v_d, s.v_q, s.i_d, s.i_q, s.pll_angle, s.pll_frequency
            )
            .map_err(write_err)?;
            if truth {
                let t = &r.truth;
                let phase = match t.phase {
                    super::PhaseKind::PreFault => "pre-fault".to_string(),
                    super::PhaseKind::FaultOn(k) => format!("fault-on-{k}"),
                    super::PhaseKind::PostFault(k) => format!("post-fault-{k}"),
                };
                write!(
                    w,
                    ",{},{},{},{phase}",
                    t.delta_rad, t.omega_rad_s, t.grid_angle_rad
                )
                .map_err(write_err)?;
            }
            writeln!(w).map_err(write_err)
        }
        Format::JsonLines => {
            let res = if truth {
                serde_json::to_writer(
                    &mut *w,
                    &serde_json::json!({ "sample": s, "truth": r.truth }),
                )
            } else {
                serde_json::to_writer(&mut *w, s)
            };
            res.map_err(|e| BenchError::Write(e.to_string()))?;
            writeln!(w).map_err(write_err)
        }
    }
}

/// Run `scenario` and write every sample to `w`; `truth` appends the ground
/// truth (CSV columns, or a `{"sample", "truth"}` object per line).
pub fn write_samples<W: Write>(
    scenario: &Scenario,
    w: &mut W,
    format: Format,
    truth: bool,
) -> Result<Outcome, BenchError> {
    if scenario.converter_id.contains([',', '\n', '"']) && format == Format::Csv {
        return Err(BenchError::Invalid(
            "converter_id must not contain ',', '\"' or a newline in CSV output".into(),
        ));
    }
    let mut sim = Simulation::new(scenario)?;
    if format == Format::Csv {
        if truth {
            writeln!(w, "{CSV_HEADER},{CSV_TRUTH_HEADER}").map_err(write_err)?;
        } else {
            writeln!(w, "{CSV_HEADER}").map_err(write_err)?;
        }
    }
    for r in sim.by_ref() {
        write_record(w, &r?, format, truth)?;
    }
    w.flush().map_err(write_err)?;
    Ok(sim.outcome())
}

/// Run a farm and write every converter's samples to a file, interleaved
/// in time order (the format follows the extension); each converter's
/// outcome, in the farm's order.
pub fn write_farm_samples_to_file(
    farm: &super::farm::FarmScenario,
    path: &Path,
    truth: bool,
) -> Result<Vec<Outcome>, BenchError> {
    let format = Format::from_path(path)?;
    if format == Format::Csv
        && farm
            .converters
            .iter()
            .any(|s| s.converter_id.contains([',', '\n', '"']))
    {
        return Err(BenchError::Invalid(
            "converter ids must not contain ',', '\"' or a newline in CSV output".into(),
        ));
    }
    let file = std::fs::File::create(path).map_err(|e| BenchError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    let mut w = BufWriter::new(file);
    if format == Format::Csv {
        if truth {
            writeln!(w, "{CSV_HEADER},{CSV_TRUTH_HEADER}").map_err(write_err)?;
        } else {
            writeln!(w, "{CSV_HEADER}").map_err(write_err)?;
        }
    }
    let mut sim = super::farm::FarmSimulation::new(farm)?;
    for (_, r) in sim.by_ref() {
        write_record(&mut w, &r?, format, truth)?;
    }
    w.flush().map_err(write_err)?;
    Ok(sim.outcomes())
}

/// [`write_samples`] to a file; the format follows the extension.
pub fn write_samples_to_file(
    scenario: &Scenario,
    path: &Path,
    truth: bool,
) -> Result<Outcome, BenchError> {
    let format = Format::from_path(path)?;
    let file = std::fs::File::create(path).map_err(|e| BenchError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    let mut w = BufWriter::new(file);
    write_samples(scenario, &mut w, format, truth)
}

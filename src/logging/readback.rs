//! Read a `.rrd` written by [`super::RerunLogger`] back into a [`Capture`]
//! plus the recorded configuration, with the SDK's own decoder (the `sdk`
//! feature pulls `re_log_encoding`'s decoder in through `re_entity_db`, so no
//! extra rerun feature is needed).

use super::paths::{self, field, ReplayKind};
use super::record::{time_from_ns, Capture, EventLine};
use crate::wire::{ClearingWindows, ConverterMeasurement, RampMargin, StabilityMargin};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use rerun::ComponentIdentifier;
use std::io::BufReader;
use std::path::Path;

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot open {path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not a readable Rerun recording: {message}")]
    Decode { path: String, message: String },
    #[error("{path}: entity {entity}: {message}")]
    Malformed {
        path: String,
        entity: String,
        message: String,
    },
    #[error("{path} ends after {read} of its {size} bytes: the recording was cut off (not flushed, or copied while written)")]
    Truncated { path: String, read: u64, size: u64 },
    #[error("{path} holds no tlroa measurements (replay/…/measurement); was it made by `tlroa record` or the logger?")]
    Empty { path: String },
}

/// What a recording holds.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// The resolved `Settings` as JSON.
    pub settings_json: Option<String>,
    /// The `MonitorConfig` the live monitor ran with (JSON, see
    /// [`super::monitor_config_from_json`]).
    pub monitor_config: Option<String>,
    /// The bench scenario TOML, for recordings made from the bench.
    pub scenario_toml: Option<String>,
    /// The lines of the viewer's event log (`events/…`), in file order:
    /// for people, not compared by replay.
    pub event_log: Vec<String>,
    pub capture: Capture,
}

/// Read the recording at `path`; a file cut off in the middle of a
/// message is an error ([`ReadError::Truncated`]).
pub fn read_rrd(path: &Path) -> Result<Recording, ReadError> {
    read(path).and_then(|(rec, cut)| match cut {
        None => Ok(rec),
        Some(c) => Err(ReadError::Truncated {
            path: path.display().to_string(),
            read: c.read,
            size: c.size,
        }),
    })
}

/// Where a recording was cut off: the first `read` of its `size` bytes
/// are whole messages, the rest a message the writer never finished.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cut {
    pub read: u64,
    pub size: u64,
}

/// Read what a recording holds up to where it was cut off, if it was: the
/// recording of a process that was killed (or crashed) while it wrote, up
/// to the last message the logger had finished writing. (The node hands
/// what it logged to the file at least once a second; a process killed
/// between two messages leaves a file [`read_rrd`] reads whole, only
/// without the footer a clean exit writes.)
pub fn read_rrd_until_cut(path: &Path) -> Result<(Recording, Option<Cut>), ReadError> {
    read(path)
}

fn read(path: &Path) -> Result<(Recording, Option<Cut>), ReadError> {
    let shown = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| ReadError::Io {
        path: shown.clone(),
        source,
    })?;
    let decode = |message: String| ReadError::Decode {
        path: shown.clone(),
        message,
    };
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut rec = Recording::default();
    let mut messages = DecoderApp::decode_lazy(BufReader::new(file));
    for msg in messages.by_ref() {
        let msg = msg.map_err(|e| decode(e.to_string()))?;
        let LogMsg::ArrowMsg(store, arrow) = &msg else {
            continue;
        };
        // Blueprints travel in the same file; only the recording's data counts.
        if store.kind() != rerun::StoreKind::Recording {
            continue;
        }
        let chunk = Chunk::from_arrow_msg(arrow).map_err(|e| decode(e.to_string()))?;
        read_chunk(&chunk, &mut rec).map_err(|message| ReadError::Malformed {
            path: shown.clone(),
            entity: chunk.entity_path().to_string(),
            message,
        })?;
    }
    // The decoder stops quietly at a partial message; a cut file must not
    // replay as if it were whole.
    let read = messages.num_bytes_processed();
    if read == 0 {
        return Err(decode("no Rerun file header".into()));
    }
    let cut = (read < size).then_some(Cut { read, size });
    if rec.capture.measurements.is_empty() {
        return Err(match cut {
            Some(Cut { read, size }) => ReadError::Truncated {
                path: shown,
                read,
                size,
            },
            None => ReadError::Empty { path: shown },
        });
    }
    rec.capture.sort();
    Ok((rec, cut))
}

fn read_chunk(chunk: &Chunk, rec: &mut Recording) -> Result<(), String> {
    let entity = chunk.entity_path().to_string();
    let entity = entity.trim_start_matches('/');
    let text_field = rerun::TextDocument::descriptor_text().component;
    let slot = match entity {
        paths::SETTINGS => Some(&mut rec.settings_json),
        paths::MONITOR_CONFIG => Some(&mut rec.monitor_config),
        paths::SCENARIO => Some(&mut rec.scenario_toml),
        _ => None,
    };
    if let Some(slot) = slot {
        if let Some(t) = chunk.iter_slices::<String>(text_field).flatten().last() {
            *slot = Some(t.as_str().to_string());
        }
        return Ok(());
    }
    if entity.starts_with("events/") {
        let field = rerun::TextLog::descriptor_text().component;
        rec.event_log.extend(
            chunk
                .iter_slices::<String>(field)
                .flatten()
                .map(|t| t.as_str().to_string()),
        );
        return Ok(());
    }
    let Some((id, kind)) = paths::parse_replay(chunk.entity_path()) else {
        return Ok(());
    };
    let rows = Rows {
        chunk,
        n: chunk.num_rows(),
    };
    let cap = &mut rec.capture;
    let seqs = rows.i64s(field::SEQ)?;
    let seq = |r: usize| seqs[r].first().map(|s| *s as u64).ok_or("empty seq");
    match kind {
        ReplayKind::Measurement => {
            let stamp = rows.one_i64(field::STAMP_NS)?;
            let [v_d, v_q, i_d, i_q, angle, freq] = [
                field::V_D,
                field::V_Q,
                field::I_D,
                field::I_Q,
                field::PLL_ANGLE,
                field::PLL_FREQUENCY,
            ]
            .map(|f| rows.one_f64(f));
            let (v_d, v_q, i_d, i_q, angle, freq) = (v_d?, v_q?, i_d?, i_q?, angle?, freq?);
            for r in 0..rows.n {
                cap.measurements.push((
                    seq(r)?,
                    ConverterMeasurement {
                        stamp: time_from_ns(stamp[r]),
                        converter_id: id.clone(),
                        v_d: v_d[r],
                        v_q: v_q[r],
                        i_d: i_d[r],
                        i_q: i_q[r],
                        pll_angle: angle[r],
                        pll_frequency: freq[r],
                    },
                ));
            }
        }
        ReplayKind::Margin => {
            let stamp = rows.one_i64(field::STAMP_NS)?;
            let phase = rows.one_i64(field::PHASE)?;
            let data_status = rows.one_i64(field::DATA_STATUS)?;
            let elapsed = rows.one_f64(field::FAULT_ELAPSED)?;
            let delta = rows.one_f64(field::DELTA)?;
            let omega = rows.one_f64(field::OMEGA)?;
            let recommended = rows.one_f64(field::RECOMMENDED)?;
            let rate = rows.f64s(field::RAMP_RATE)?;
            let stable = rows.i64s(field::STABLE)?;
            let dist = rows.f64s(field::DISTANCE)?;
            let close = rows.f64s(field::TIME_TO_CLOSE)?;
            let next = rows.f64s(field::TIME_TO_NEXT)?;
            for r in 0..rows.n {
                let n = rate[r].len();
                if [
                    stable[r].len(),
                    dist[r].len(),
                    close[r].len(),
                    next[r].len(),
                ] != [n; 4]
                {
                    return Err(format!("row {r}: ramp fields of different lengths"));
                }
                let ramps = (0..n)
                    .map(|k| RampMargin {
                        ramp_rate: rate[r][k],
                        stable_if_cleared_now: stable[r][k] != 0,
                        boundary_distance: dist[r][k],
                        time_to_window_close: close[r][k],
                        time_to_next_window: next[r][k],
                    })
                    .collect();
                cap.margins.push((
                    seq(r)?,
                    StabilityMargin {
                        stamp: time_from_ns(stamp[r]),
                        converter_id: id.clone(),
                        phase: u8::try_from(phase[r]).map_err(|_| format!("phase {}", phase[r]))?,
                        data_status: u8::try_from(data_status[r])
                            .map_err(|_| format!("data status {}", data_status[r]))?,
                        fault_elapsed: elapsed[r],
                        delta: delta[r],
                        omega: omega[r],
                        recommended_ramp_rate: recommended[r],
                        ramps,
                    },
                ));
            }
        }
        ReplayKind::Windows => {
            let stamp = rows.one_i64(field::STAMP_NS)?;
            let inception = rows.one_i64(field::INCEPTION_NS)?;
            let horizon = rows.one_f64(field::HORIZON)?;
            let rate = rows.one_f64(field::RAMP_RATE)?;
            let start = rows.f64s(field::WINDOW_START)?;
            let end = rows.f64s(field::WINDOW_END)?;
            for r in 0..rows.n {
                if start[r].len() != end[r].len() {
                    return Err(format!("row {r}: window starts and ends differ in number"));
                }
                cap.windows.push((
                    seq(r)?,
                    ClearingWindows {
                        stamp: time_from_ns(stamp[r]),
                        converter_id: id.clone(),
                        fault_inception: time_from_ns(inception[r]),
                        horizon: horizon[r],
                        ramp_rate: rate[r],
                        window_start: start[r].to_vec(),
                        window_end: end[r].to_vec(),
                    },
                ));
            }
        }
        ReplayKind::Events => {
            let text = rows.strings(field::TEXT)?;
            for (r, lines) in text.into_iter().enumerate() {
                for text in lines {
                    cap.events.push((
                        seq(r)?,
                        EventLine {
                            converter_id: id.clone(),
                            text,
                        },
                    ));
                }
            }
        }
    }
    Ok(())
}

/// A chunk's columns sliced per row, checked to have one batch per row.
struct Rows<'a> {
    chunk: &'a Chunk,
    n: usize,
}

impl<'a> Rows<'a> {
    /// Every row must carry the field exactly once (one batch per row).
    fn column<T>(&self, name: &str, v: Vec<T>) -> Result<Vec<T>, String> {
        if v.len() != self.n {
            return Err(format!(
                "field {name}: {} batches for {} rows (missing or of another type)",
                v.len(),
                self.n
            ));
        }
        Ok(v)
    }

    fn f64s(&self, name: &'static str) -> Result<Vec<&'a [f64]>, String> {
        let v = self
            .chunk
            .iter_slices::<f64>(ComponentIdentifier::from(name))
            .collect();
        self.column(name, v)
    }

    fn i64s(&self, name: &'static str) -> Result<Vec<&'a [i64]>, String> {
        let v = self
            .chunk
            .iter_slices::<i64>(ComponentIdentifier::from(name))
            .collect();
        self.column(name, v)
    }

    fn strings(&self, name: &'static str) -> Result<Vec<Vec<String>>, String> {
        let v = self
            .chunk
            .iter_slices::<String>(ComponentIdentifier::from(name))
            .map(|row| row.iter().map(|s| s.as_str().to_string()).collect())
            .collect();
        self.column(name, v)
    }

    /// A field of one value per row.
    fn one_f64(&self, name: &'static str) -> Result<Vec<f64>, String> {
        self.f64s(name)?
            .into_iter()
            .map(|s| match s {
                [x] => Ok(*x),
                other => Err(format!("field {name}: {} values, want 1", other.len())),
            })
            .collect()
    }

    fn one_i64(&self, name: &'static str) -> Result<Vec<i64>, String> {
        self.i64s(name)?
            .into_iter()
            .map(|s| match s {
                [x] => Ok(*x),
                other => Err(format!("field {name}: {} values, want 1", other.len())),
            })
            .collect()
    }
}

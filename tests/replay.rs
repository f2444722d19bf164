//! Replay every recording in `recordings/` and check its verdicts; check the
//! logger → file → readback round trip, that replay notices a changed
//! output, and that a corrupt file is one error line with exit code 2.
//! (The viewer's pictures of recordings: `tests/viewer.rs`.)
//!
//! A committed recording that today's monitor does not reproduce exactly
//! fails here: after an intended change to the monitor or the engine,
//! remake them all with `launch-scripts/remake-recordings.sh`.
#![cfg(feature = "rerun")]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use tlroa::bench::{Scenario as BenchScenario, Simulation};
use tlroa::logging::monitor_config_from_json;
use tlroa::logging::readback::read_rrd;
use tlroa::logging::record::{self, Capture, FLOAT_TOL};
use tlroa::logging::{RerunLogger, Sinks};
use tlroa::model::Settings;
use tlroa::monitor::{Monitor, MonitorConfig};
use tlroa::table::TlroaTable;
use tlroa::wire::{ConverterMeasurement, Phase};

fn recordings() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings")
}

fn tlroa() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tlroa"))
}

/// What a recording must show.
struct Expected {
    name: &'static str,
    /// Ramps [kA/s] the `FaultCleared` event predicts stable.
    stable_ramps_ka: &'static [f64],
    settles: bool,
    /// (ramp kA/s, window index, edge index 0/1, value s since inception)
    /// of the first prediction (the monitor sees the fault a sample late at
    /// 2 kHz and predicts from its own estimate of the first fault samples).
    /// Regression values: the program's own offline answer (`tlroa windows
    /// --preset paper-eq19`), copied here; that answer is checked
    /// independently against brute-force simulation in `tests/engine.rs`.
    edges: &'static [(f64, usize, usize, f64)],
    /// Tolerance of those edges [s].
    edge_tol_s: f64,
}

const EXPECTED: &[Expected] = &[
    Expected {
        name: "first-window-both",
        stable_ramps_ka: &[28.4, 42.6],
        settles: true,
        edges: &[(28.4, 0, 1, 0.383), (42.6, 0, 1, 0.1615)],
        edge_tol_s: 2e-3,
    },
    Expected {
        name: "between-critical-times",
        stable_ramps_ka: &[28.4],
        settles: true,
        edges: &[
            (28.4, 0, 1, 0.383),
            (28.4, 1, 0, 0.472),
            (42.6, 0, 1, 0.1615),
        ],
        edge_tol_s: 2e-3,
    },
    Expected {
        name: "gap-loss-of-sync",
        stable_ramps_ka: &[],
        settles: false,
        edges: &[(28.4, 0, 1, 0.383), (28.4, 1, 0, 0.472)],
        edge_tol_s: 2e-3,
    },
    Expected {
        name: "later-window-reentry",
        stable_ramps_ka: &[28.4],
        settles: true,
        edges: &[(28.4, 1, 0, 0.472), (28.4, 1, 1, 0.674)],
        edge_tol_s: 2e-3,
    },
    Expected {
        name: "shallow-dip",
        stable_ramps_ka: &[28.4, 42.6],
        settles: true,
        edges: &[],
        edge_tol_s: 0.0,
    },
    Expected {
        name: "noisy-first-window",
        stable_ramps_ka: &[28.4, 42.6],
        settles: true,
        // 0.002 pu noise on the first fault samples moves the first edges by ms.
        edges: &[(28.4, 0, 1, 0.383), (42.6, 0, 1, 0.1615)],
        edge_tol_s: 10e-3,
    },
];

fn texts(c: &Capture) -> Vec<&str> {
    c.events.iter().map(|e| e.1.text.as_str()).collect()
}

fn check_verdicts(e: &Expected, c: &Capture) {
    let ev = texts(c);
    let name = e.name;
    assert!(
        ev.iter()
            .filter(|t| t.starts_with("fault detected"))
            .count()
            == 1,
        "{name}: {ev:?}"
    );
    let labels: Vec<String> = e
        .stable_ramps_ka
        .iter()
        .map(|r| format!("{r:.1} kA/s"))
        .collect();
    let cleared = ev
        .iter()
        .find(|t| t.starts_with("fault cleared"))
        .unwrap_or_else(|| panic!("{name}: no clearing in {ev:?}"));
    assert!(
        cleared.ends_with(&format!("predicted stable ramps: [{}]", labels.join(", "))),
        "{name}: {cleared}"
    );
    let settled = ev.iter().any(|t| t.starts_with("settled"));
    let lost = ev.iter().any(|t| t.starts_with("lost synchronism"));
    assert_eq!(settled, e.settles, "{name}: {ev:?}");
    assert_eq!(lost, !e.settles, "{name}: {ev:?}");
    // Phases in order: NORMAL → FAULT → RECOVERY → NORMAL or LOST SYNC.
    let mut phases: Vec<u8> = c.margins.iter().map(|m| m.1.phase).collect();
    phases.dedup();
    let last = if e.settles {
        Phase::Normal
    } else {
        Phase::LostSync
    };
    assert_eq!(
        phases,
        vec![
            Phase::Normal as u8,
            Phase::Fault as u8,
            Phase::Recovery as u8,
            last as u8
        ],
        "{name}"
    );
    // The first prediction's window edges, per ramp.
    for &(ramp_ka, k, edge, want) in e.edges {
        let w = c
            .windows
            .iter()
            .map(|w| &w.1)
            .find(|w| (w.ramp_rate - ramp_ka * 1e3).abs() < 1.0)
            .unwrap_or_else(|| panic!("{name}: no windows for {ramp_ka} kA/s"));
        let got = if edge == 0 {
            w.window_start[k]
        } else {
            w.window_end[k]
        };
        assert!(
            (got - want).abs() < e.edge_tol_s,
            "{name}: {ramp_ka} kA/s window {k} edge {edge}: {got} vs {want}"
        );
    }
}

/// The monitor of a recording's settings, re-run on its measurements.
fn recomputed(rec: &tlroa::logging::readback::Recording) -> Capture {
    let settings: Settings = serde_json::from_str(rec.settings_json.as_deref().unwrap()).unwrap();
    let cfg = monitor_config_from_json(rec.monitor_config.as_deref().unwrap()).unwrap();
    let table =
        Arc::new(TlroaTable::compute(&settings.system(), &settings.scenario(), &|_| {}).unwrap());
    let mut monitor = Monitor::new(table, cfg);
    record::recompute(&rec.capture, &mut monitor)
}

#[test]
fn every_recording_replays_and_shows_its_verdict() {
    for e in EXPECTED {
        let path = recordings().join(format!("{}.rrd", e.name));
        let size = std::fs::metadata(&path).expect("recording exists").len();
        assert!(size <= 5_000_000, "{}: {size} bytes", e.name);
        let rec = read_rrd(&path).expect("readable");
        assert!(rec.settings_json.is_some() && rec.scenario_toml.is_some());
        // What was recorded shows the expected outcome, and today's
        // monitor makes exactly the same of the same measurements.
        check_verdicts(e, &rec.capture);
        let again = recomputed(&rec);
        let diffs = rec.capture.diff(&again, 10, FLOAT_TOL);
        assert!(
            diffs.is_empty(),
            "{}: today's monitor differs from the recording (remake the recordings with launch-scripts/remake-recordings.sh after an intended change): {diffs:#?}",
            e.name
        );
        let out = tlroa()
            .args(["replay", "--json"])
            .arg(&path)
            .output()
            .expect("runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}: {stdout} {}",
            e.name,
            String::from_utf8_lossy(&out.stderr)
        );
        let doc: serde_json::Value = serde_json::from_str(&stdout).expect("replay --json");
        assert_eq!(doc["agree"], true, "{stdout}");
    }
}

#[test]
fn every_recording_is_listed() {
    let mut on_disk: Vec<String> = std::fs::read_dir(recordings())
        .unwrap()
        .filter_map(|d| {
            let p = d.ok()?.path();
            let stem = p.file_stem()?.to_string_lossy().into_owned();
            (p.extension()? == "rrd").then_some(stem)
        })
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = EXPECTED.iter().map(|e| e.name.to_string()).collect();
    listed.sort();
    assert_eq!(on_disk, listed);
    let readme = std::fs::read_to_string(recordings().join("README.md")).unwrap();
    for e in EXPECTED {
        assert!(readme.contains(&format!("`{}.rrd`", e.name)), "{}", e.name);
        assert!(recordings()
            .join(format!("scenarios/{}.toml", e.name))
            .exists());
    }
}

fn measurement(s: &tlroa::bench::Sample) -> ConverterMeasurement {
    s.to_measurement()
}

/// Record a short run to `path`; `tamper` may change an output before it is
/// logged. Returns the capture of what was logged.
fn record_to(path: &Path, tamper: impl Fn(u64, &mut tlroa::monitor::Output)) -> Capture {
    let settings = Settings::preset("paper-eq19").unwrap();
    let table =
        Arc::new(TlroaTable::compute(&settings.system(), &settings.scenario(), &|_| {}).unwrap());
    let cfg = MonitorConfig::default();
    let mut monitor = Monitor::new(table.clone(), cfg.clone());
    let sinks = Sinks {
        save: Some(path.to_path_buf()),
        ..Default::default()
    };
    let mut logger = RerunLogger::new("test", &sinks).unwrap();
    logger.log_settings(&settings, &cfg);
    logger.log_table(&table);
    let sc = BenchScenario::from_toml_str(
        r#"
converter_id = "odd id/ü"
duration_s = 0.6
output_rate_hz = 2000
[system]
preset = "paper-eq19"
[[fault]]
inception_s = 0.1
clearing_s = 0.2
ramp_ka_per_s = 42.6
"#,
    )
    .unwrap();
    let mut cap = Capture::default();
    for (k, r) in Simulation::new(&sc).unwrap().enumerate() {
        let m = measurement(&r.unwrap().sample);
        let mut out = monitor.push(&m);
        tamper(k as u64 + 1, &mut out);
        logger.log(&m, &out);
        cap.push(k as u64 + 1, &m, &out);
    }
    logger.flush().unwrap();
    cap
}

#[test]
fn logged_capture_reads_back_exactly() {
    let dir = std::env::temp_dir().join(format!("tlroa-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("round-trip.rrd");
    let cap = record_to(&path, |_, _| {});
    let back = read_rrd(&path).unwrap();
    assert_eq!(back.capture.measurements, cap.measurements);
    assert!(back.capture.diff(&cap, 10, FLOAT_TOL).is_empty());
    assert_eq!(back.capture.events, cap.events);
    assert!(!cap.windows.is_empty() && !cap.margins.is_empty());
    let out = tlroa().arg("replay").arg(&path).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn replay_reports_a_changed_output() {
    let dir = std::env::temp_dir().join(format!("tlroa-tamper-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tampered.rrd");
    // Flip the first FAULT margin's verdict of the first ramp rate.
    let flipped = std::sync::atomic::AtomicBool::new(false);
    record_to(&path, |_, out| {
        if let Some(m) = out.margin.as_mut() {
            if m.phase == Phase::Fault as u8
                && !flipped.swap(true, std::sync::atomic::Ordering::SeqCst)
            {
                m.ramps[0].stable_if_cleared_now = !m.ramps[0].stable_if_cleared_now;
            }
        }
    });
    let out = tlroa().arg("replay").arg(&path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("DIFFERS") && stdout.contains("28.4 kA/s stable"),
        "{stdout}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn corrupt_or_missing_files_are_one_line_and_exit_2() {
    let dir = std::env::temp_dir().join(format!("tlroa-corrupt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.rrd");
    std::fs::write(&junk, b"this is not a recording at all").unwrap();
    // A real recording cut in the middle.
    let src = std::fs::read(recordings().join("first-window-both.rrd")).unwrap();
    let cut = dir.join("cut.rrd");
    std::fs::write(&cut, &src[..src.len() / 2]).unwrap();
    for p in [junk, cut, dir.join("missing.rrd")] {
        let out = tlroa().arg("replay").arg(&p).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {stderr}", p.display());
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.starts_with("tlroa: "), "{stderr}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A recording of the live node (`tlroa demo`: the bench streams over Zenoh
/// on loopback into the node, window predictions computed on the node's
/// pool, the logger on its own thread) replays exactly with the in-line
/// monitor.
#[cfg(feature = "zenoh")]
#[test]
fn a_live_node_recording_replays_exactly() {
    let dir = std::env::temp_dir().join(format!("tlroa-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("live.rrd");
    // A free loopback port for the node's Zenoh endpoint.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = tlroa()
        .args(["demo", "--as-fast-as-possible", "--port", &port.to_string()])
        .arg("--rerun-save")
        .arg(&rrd)
        // Its own table cache: what the node uses is what replay computes.
        .env("XDG_CACHE_HOME", &dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "demo: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let replay = tlroa()
        .args(["replay", "--json"])
        .arg(&rrd)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&replay.stdout);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(replay.status.code(), Some(0), "{stdout}");
    let doc: serde_json::Value = serde_json::from_str(&stdout).expect("replay --json");
    assert_eq!(doc["agree"], true, "{stdout}");
    // The deferred windows are in the recording, not only margins.
    assert!(doc["windows"].as_u64() > Some(0), "{stdout}");
    assert!(doc["margins"].as_u64() > Some(1000), "{stdout}");
}

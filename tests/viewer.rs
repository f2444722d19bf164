//! The Rerun viewer (PyPI rerun-sdk 0.36.3, under Xvfb with Mesa's software
//! Vulkan) opens recordings made by the logger with the logger's layout,
//! and a verdict reads the same everywhere: the lane of a ramp rate that is
//! stable if cleared now is green, of one that is not, red; the TLRoAs are
//! drawn in the ramp palette, which holds neither.
#![cfg(all(feature = "zenoh", feature = "rerun"))]

mod common;

use serde_json::Value;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tlroa::logging::readback::read_rrd;
use tlroa::style;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tlroa-viewer-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A screenshot of the viewer showing `rrd` (1280×800 logical pixels; the
/// viewer may render at 2× scale).
fn screenshot(rrd: &Path, dir: &Path) -> PathBuf {
    // One viewer at a time: on two cores, viewers side by side take their
    // screenshots before they have read their files.
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = ONE.lock().unwrap_or_else(|p| p.into_inner());
    let rerun = common::python().with_file_name("rerun");
    let png = dir.join("viewer.png");
    // Rerun's usage analytics off, in a config of the test's own (the tests
    // run without a network anyway).
    let off = Command::new(&rerun)
        .args(["analytics", "disable"])
        .env("XDG_CONFIG_HOME", dir)
        .output()
        .expect("rerun");
    assert!(off.status.success());
    let mut child = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x800x24"])
        .arg(&rerun)
        .arg(rrd)
        .arg("--screenshot-to")
        .arg(&png)
        .args(["--window-size", "1280x800", "--bind", "127.0.0.1"])
        // A port of its own: a viewer that finds its port taken hands the
        // file to the viewer there and exits (the tests run side by side).
        .args(["--port", &free_port().to_string()])
        .env("XDG_RUNTIME_DIR", dir)
        .env("XDG_CONFIG_HOME", dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        // A group of its own, ended as a whole below (xvfb-run, Xvfb, the viewer).
        .process_group(0)
        .spawn()
        .expect("xvfb-run (launch-scripts/setup-python.sh installs it)");
    let deadline = Instant::now() + Duration::from_secs(120);
    // The viewer saves the screenshot, then exits; rerun 0.36.3 panics on
    // that way out (exit 102) after the file is written, so the file is what
    // counts.
    while child.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    if child.try_wait().unwrap().is_none() {
        let _ = Command::new("kill")
            .args(["-TERM", &format!("-{}", child.id())])
            .status();
    }
    let _ = child.wait();
    assert!(png.exists(), "no screenshot from the viewer");
    // Kept for a look when an assertion on it fails.
    let keep = std::env::temp_dir().join(format!(
        "tlroa-viewer-last-{}.png",
        rrd.file_stem().unwrap().to_string_lossy()
    ));
    let _ = std::fs::copy(&png, keep);
    png
}

/// Screenshots of `rrd` until `check` accepts one, three at most: the
/// viewer shows the file's own layout once it has read it, and on a loaded
/// machine a screenshot is sometimes taken before (its heuristic layout).
/// A wrong colour fails every time.
fn check_screenshots(rrd: &Path, dir: &Path, check: impl Fn(&Path) -> Result<(), String>) {
    let mut last = String::new();
    for _ in 0..3 {
        match check(&screenshot(rrd, dir)) {
            Ok(()) => return,
            Err(e) => last = e,
        }
    }
    panic!("{last}");
}

/// `Err(message)` unless `cond`.
fn ensure(cond: bool, message: impl FnOnce() -> String) -> Result<(), String> {
    if cond {
        Ok(())
    } else {
        Err(message())
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn rgb(c: style::Rgb) -> String {
    format!("rgb:{},{},{}", c[0], c[1], c[2])
}

/// Pixel counts and lane-like bands of each match: `green`, `red` (a hue,
/// at any shade) or `rgb:R,G,B` (tests/peers/screenshot.py).
fn colours(png: &Path, matches: &[String]) -> Value {
    colours_with(png, matches, &[])
}

/// [`colours`] with more arguments of tests/peers/screenshot.py (e.g.
/// `--min-run` for shapes smaller than a lane).
fn colours_with(png: &Path, matches: &[String], args: &[&str]) -> Value {
    let mut cmd = Command::new(common::python());
    cmd.arg(common::repo().join("tests/peers/screenshot.py"))
        .arg("--file")
        .arg(png)
        .args(args);
    for m in matches {
        cmd.args(["--match", m]);
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn bands(doc: &Value, k: usize) -> Vec<[i64; 4]> {
    doc["bands"][k]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let v: Vec<i64> = b
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_i64().unwrap())
                .collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}

/// A converter in normal operation whose table has two ramp rates: at
/// 28.4 kA/s a fault cleared at once is stable (`tlroa windows`: stable
/// within [0, 0.383] s), at 300 kA/s never. So the whole recording has one
/// lane green and one red; the screenshot must show exactly that.
#[test]
fn the_stable_lane_is_green_and_the_unstable_lane_red() {
    let dir = scratch("lanes");
    let scenario = dir.join("normal-two-ramps.toml");
    std::fs::write(
        &scenario,
        r#"converter_id = "wt-07"
duration_s = 1.5
output_rate_hz = 2000
[system]
preset = "paper-eq19"
ramp_ka_per_s = [28.4, 300.0]
[plant]
kind = "reduced-order"
"#,
    )
    .unwrap();
    let rrd = dir.join("lanes.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_tlroa"))
        .args(["record", "--scenario"])
        .arg(&scenario)
        .arg("--out")
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // What the monitor said: trusted margins, 28.4 stable and 300 not.
    let rec = read_rrd(&rrd).unwrap();
    let trusted: Vec<_> = rec
        .capture
        .margins
        .iter()
        .map(|m| &m.1)
        .filter(|m| m.ramps.iter().all(|r| r.boundary_distance.is_finite()))
        .collect();
    assert!(trusted.len() >= 10, "{} trusted margins", trusted.len());
    for m in &trusted {
        assert!(m.ramps[0].stable_if_cleared_now && !m.ramps[1].stable_if_cleared_now);
    }

    check_screenshots(&rrd, &dir, |png| {
        let doc = colours(
            png,
            &[
                "green".into(),
                "red".into(),
                rgb(style::ramp(0)),
                rgb(style::ramp(1)),
            ],
        );
        let width = doc["width"].as_i64().unwrap();
        ensure(width >= 1280, || format!("{doc}"))?;
        let (green, red) = (bands(&doc, 0), bands(&doc, 1));
        // One lane each (the margin lines are thinner than a lane, the
        // markers shorter): the stable lane green, the unstable lane red,
        // one above the other in the lanes view (ramp_28_4 before
        // ramp_300), on the same time axis.
        ensure(green.len() == 1 && red.len() == 1, || {
            format!("green bands {green:?}, red bands {red:?}; {doc}")
        })?;
        let (g, r) = (green[0], red[0]);
        ensure(g[1] <= r[0] && r[0] - g[1] < 120, || {
            format!("the 28.4 kA/s lane right above the 300 kA/s one: {g:?} {r:?}")
        })?;
        let overlap = g[3].min(r[3]) - g[2].max(r[2]);
        ensure(overlap > (g[3] - g[2]).min(r[3] - r[2]) / 2, || {
            format!("one time axis: {g:?} {r:?}")
        })?;
        ensure(g[3] - g[2] > width / 10, || {
            format!("a lane across the time axis: {g:?}")
        })?;
        // The TLRoAs in the ramp palette, which no lane uses. (The 300 kA/s
        // TLRoA is a small ellipse that the markers' label may cover: only
        // the first ramp's is counted.)
        ensure(doc["counts"][2].as_i64() > Some(500), || {
            format!("TLRoA colour drawn: {doc}")
        })?;
        ensure(
            bands(&doc, 2).is_empty() && bands(&doc, 3).is_empty(),
            || format!("{doc}"),
        )
    });
    let _ = std::fs::remove_dir_all(&dir);
}

/// A committed fault recording opens with the layout and shows both
/// verdicts (during its fault one ramp rate turns unstable).
#[test]
fn a_fault_recording_shows_both_verdicts() {
    let dir = scratch("fault");
    let rrd = common::repo().join("recordings/between-critical-times.rrd");
    check_screenshots(&rrd, &dir, |png| {
        let doc = colours(png, &["green".into(), "red".into()]);
        let ok = doc["counts"][0].as_i64() > Some(5000)
            && doc["counts"][1].as_i64() > Some(2000)
            && !bands(&doc, 0).is_empty()
            && !bands(&doc, 1).is_empty();
        ensure(ok, || format!("{doc}"))
    });
    let _ = std::fs::remove_dir_all(&dir);
}

/// A feed that sends a late sample after every sample (older than the one
/// before it, never seen: a second transport that lags and lost its
/// copies): the replay rows keep each of the rejections, the event log says
/// how many per second, in a line or two, instead of a WARN line per
/// sample. (A plain copy of a sample is a duplicate, not a rejection.)
#[test]
fn the_event_log_summarises_repeated_rejections() {
    use std::sync::Arc;
    use tlroa::bench::{Scenario, Simulation};
    use tlroa::logging::{RerunLogger, Sinks};
    use tlroa::model::Settings;
    use tlroa::monitor::{Monitor, MonitorConfig};
    use tlroa::table::TlroaTable;

    let dir = scratch("rejections");
    let rrd = dir.join("twice.rrd");
    let settings = Settings::preset("paper-eq19").unwrap();
    let table =
        Arc::new(TlroaTable::compute(&settings.system(), &settings.scenario(), &|_| {}).unwrap());
    let cfg = MonitorConfig::default();
    let mut monitor = Monitor::new(table.clone(), cfg.clone());
    let sinks = Sinks {
        save: Some(rrd.clone()),
        ..Default::default()
    };
    let mut logger = RerunLogger::new("twice", &sinks).unwrap();
    logger.log_settings(&settings, &cfg);
    logger.log_table(&table);
    let sc = Scenario::from_toml_str(
        "converter_id = \"wt-2x\"\nduration_s = 2.4\noutput_rate_hz = 2000\n[system]\npreset = \"paper-eq19\"\n",
    )
    .unwrap();
    let mut sent = 0;
    for r in Simulation::new(&sc).unwrap() {
        let m = r.unwrap().sample.to_measurement();
        let mut late = m.clone();
        late.stamp = tlroa::wire::Time::from_secs_f64(m.stamp.as_secs_f64() - 0.25e-3);
        for m in [&m, &late] {
            let out = monitor.push(m);
            logger.log(m, &out);
        }
        sent += 1;
    }
    logger.flush().unwrap();
    drop(logger);
    let rec = read_rrd(&rrd).unwrap();
    let rejected_events = rec
        .capture
        .events
        .iter()
        .filter(|e| e.1.text.starts_with("rejected input"))
        .count();
    assert_eq!(
        rejected_events, sent,
        "every late sample is in the replay rows"
    );
    let summaries: Vec<&String> = rec
        .event_log
        .iter()
        .filter(|l| l.contains("rejected"))
        .collect();
    // 2.4 s of stream: a summary per second, the rest at the end.
    assert!((2..=4).contains(&summaries.len()), "{summaries:?}");
    let counted: usize = summaries
        .iter()
        .map(|l| {
            let n = l.split_whitespace().nth(1).unwrap();
            assert!(l.ends_with("time backwards"), "{l}");
            n.parse::<usize>().unwrap()
        })
        .sum();
    assert_eq!(counted, sent, "{summaries:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A farm recording (11 turbines, one grid fault) opens on the farm
/// overview: a lane per turbine in its verdict's colour over time. Lanes
/// of all three colours show in the overview on top: green (before the
/// fault, and after a clearing inside a stable window), red (during the
/// fault, once no ramp rate would still be stable), and grey all along for
/// the turbine whose data the monitor does not trust yet (its profile asks
/// for more samples than the run has).
#[test]
fn the_farm_overview_shows_every_turbine_in_its_verdicts_colour() {
    let dir = scratch("farm");
    // Ten parameter sets on five feeders (tests/farm.rs: both verdicts
    // occur when cleared 0.27 s after inception).
    let sets = common::farm_sets::FARM_SETS;
    let mut scenario = String::from(
        // Short and at 1 kHz: the viewer takes its screenshot once it has
        // read the file, and a long file is read after it.
        "duration_s = 0.4\noutput_rate_hz = 1000\n[system]\npreset = \"paper-eq19\"\n\
         [plant]\nkind = \"reduced-order\"\n\
         [[fault]]\ninception_s = 0.01\nclearing_s = 0.28\nramp_ka_per_s = 28.4\n",
    );
    // Trusted from the first sample: the viewer takes its screenshot
    // before it has read the whole file, so the colours come early.
    let mut farm = String::from(
        "unmatched = \"reject\"\n[defaults]\npreset = \"paper-eq19\"\n[defaults.monitor]\ntrust_after_samples = 1\n",
    );
    for f in 0..5 {
        let residual = if f % 3 == 1 { 0.1 } else { 0.0 };
        scenario += &format!("[[feeder]]\nname = \"f{f}\"\nresidual_vg_pu = {residual}\n");
    }
    let entry = |id: &str, k: usize, extra: &str| {
        let (scr, kp, ki) = sets[k];
        let residual = if (k / 2) % 3 == 1 { 0.1 } else { 0.0 };
        (
            format!(
                "[[converter]]\nid = \"{id}\"\nfeeder = \"f{}\"\n[converter.system]\nscr = {scr}\nkp = {kp}\nki = {ki}\n",
                k / 2
            ),
            format!("[[converter]]\nid = \"{id}\"\nscr = {scr}\nkp = {kp}\nki = {ki}\nfault_vg_pu = {residual}\n{extra}"),
        )
    };
    for k in 0..sets.len() {
        let (sc, fm) = entry(&format!("wt-{k}"), k, "");
        scenario += &sc;
        farm += &fm;
    }
    let (sc, fm) = entry(
        // Sorted second: in view without scrolling.
        "wt-0-untrusted",
        0,
        "monitor = { trust_after_samples = 100000 }\n",
    );
    scenario += &sc;
    farm += &fm;
    let (scenario_path, farm_path) = (dir.join("farm.toml"), dir.join("farm-monitor.toml"));
    std::fs::write(&scenario_path, scenario).unwrap();
    std::fs::write(&farm_path, farm).unwrap();
    let rrd = dir.join("farm.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_tlroa"))
        .args(["record", "--scenario"])
        .arg(&scenario_path)
        .arg("--farm")
        .arg(&farm_path)
        .arg("--out")
        .arg(&rrd)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("11 converters, 10 distinct tables (0 failed)"),
        "{stdout}"
    );
    // (That each verdict is the bench's is tests/farm.rs's: this run ends
    // before the turbines settle.)
    check_screenshots(&rrd, &dir, |png| {
        let doc = colours_with(
            png,
            &["green".into(), "red".into(), "grey".into()],
            &["--min-run", "60", "--min-height", "10"],
        );
        let height = doc["height"].as_i64().unwrap();
        // Lanes in the overview (the top 40 % of the window).
        let lanes = |k: usize| -> usize {
            bands(&doc, k)
                .iter()
                .filter(|b| b[1] <= height * 45 / 100)
                .count()
        };
        let (g, r, u) = (lanes(0), lanes(1), lanes(2));
        ensure(g >= 1 && r >= 1 && u >= 1, || {
            format!("green {g}, red {r}, grey {u} lane bands in the overview; {doc}")
        })
    });
    let _ = std::fs::remove_dir_all(&dir);
}

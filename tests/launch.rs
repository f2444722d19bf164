//! The ways in: `launch-scripts/tlroa.launch.py` (every command line it
//! builds passes the real argument parser, `tlroa --dry-run`), the shell
//! scripts that start the viewer, the monitor and the bench as processes of
//! their own (`lab.sh`, end to end on loopback), `demo.sh` and `tlroa demo`
//! (a recording by default, and the command that opens it).
#![cfg(all(feature = "zenoh", feature = "rerun"))]

mod common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use tlroa::logging::readback::read_rrd;

fn tlroa_exe() -> &'static str {
    env!("CARGO_BIN_EXE_tlroa")
}

fn scripts() -> PathBuf {
    common::repo().join("launch-scripts")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tlroa-launch-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The launch file's command lines for each set of launch arguments, from
/// its own builders (plain Python: no ROS 2 needed).
fn launch_commands(cases: &Value) -> Vec<Value> {
    let driver = r#"
import importlib.util, json, sys
spec = importlib.util.spec_from_file_location("tlroa_launch", sys.argv[1])
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
names = [a[0] for a in mod.ARGUMENTS]
assert len(names) == len(set(names)), names
out = []
for case in json.loads(sys.argv[2]):
    try:
        out.append({"commands": mod.commands(case)})
    except ValueError as e:
        out.append({"error": str(e)})
print(json.dumps({"names": names, "cases": out}))
"#;
    let out = Command::new("python3")
        .arg("-c")
        .arg(driver)
        .arg(scripts().join("tlroa.launch.py"))
        .arg(cases.to_string())
        .output()
        .expect("python3");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let doc: Value = serde_json::from_str(&text(&out.stdout)).unwrap();
    // Every declared argument is one the builders know (they fill defaults
    // from the same list and reject names they do not know).
    assert!(doc["names"].as_array().unwrap().len() >= 15);
    doc["cases"].as_array().unwrap().clone()
}

/// A command line of the launch file's JSON.
fn argv_of(v: &Value) -> Vec<String> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect()
}

fn dry_run(argv: &[String]) -> Output {
    Command::new(tlroa_exe())
        .arg("--dry-run")
        .args(&argv[1..])
        .output()
        .unwrap()
}

#[test]
fn every_launch_file_command_passes_the_real_parser() {
    let dir = scratch("launch-file");
    let config = dir.join("converter.toml");
    std::fs::write(
        &config,
        "scr = 2.5\nkp = 0.05\nramp_ka_per_s = [28.4, 42.6, 56.8]\n",
    )
    .unwrap();
    let scenario = common::repo().join("launch-scripts/scenarios/paper-fault-rom.toml");
    let tlroa = tlroa_exe();
    let ok_cases = serde_json::json!([
        {"tlroa": tlroa},
        {"tlroa": tlroa, "preset": "paper-table1"},
        {"tlroa": tlroa, "preset": "paper-eq19", "config": config},
        {"tlroa": tlroa, "zenoh": "false"},
        {"tlroa": tlroa, "dds": "false", "zenoh_listen": "tcp/127.0.0.1:7500 tcp/127.0.0.1:7501",
         "zenoh_connect": "tcp/127.0.0.1:7600"},
        {"tlroa": tlroa, "ros_namespace": "/feeder_a", "ros_domain_id": "7", "dds_all_interfaces": "true"},
        {"tlroa": tlroa, "rerun_save": dir.join("x.rrd"), "rerun_connect": "rerun+http://127.0.0.1:9876/proxy"},
        {"tlroa": tlroa, "rerun_spawn": "true"},
        {"tlroa": tlroa, "viewer": "true", "viewer_port": "9900", "bench": "true"},
        {"tlroa": tlroa, "bench": "true", "scenario": scenario, "dds": "false"},
        {"tlroa": tlroa, "monitor_args": "--windows-period-s 0.01 --fault-enter-pu 0.5 --duration-s 30"},
    ]);
    let mut checked = 0;
    for (case, got) in ok_cases
        .as_array()
        .unwrap()
        .iter()
        .zip(launch_commands(&ok_cases))
    {
        let cmds = got["commands"]
            .as_array()
            .unwrap_or_else(|| panic!("{case}: {got}"));
        assert!(cmds.iter().any(|c| c[0] == "monitor"), "{case}: {got}");
        for c in cmds {
            let argv = argv_of(&c[1]);
            if c[0] == "viewer" {
                // A script of ours, not tlroa: it exists and is executable.
                let meta = std::fs::metadata(&argv[0]).unwrap();
                assert!(std::os::unix::fs::PermissionsExt::mode(&meta.permissions()) & 0o111 != 0);
                assert_eq!(argv[1..], ["--port", "9900"]);
                continue;
            }
            assert_eq!(argv[0], tlroa, "{case}");
            let out = dry_run(&argv);
            assert!(
                out.status.success(),
                "{case}: {argv:?}: {}",
                text(&out.stderr)
            );
            assert!(text(&out.stdout).starts_with("dry run: arguments accepted"));
            checked += 1;
        }
    }
    assert!(checked >= 13, "{checked}");

    // The dry run is the real parser: what the binary refuses, it refuses,
    // in one line with exit code 2.
    let bad_cases = serde_json::json!([
        {"tlroa": tlroa, "preset": "paper-nope"},
        {"tlroa": tlroa, "config": dir.join("missing.toml")},
        {"tlroa": tlroa, "zenoh": "false", "dds": "false"},
        {"tlroa": tlroa, "monitor_args": "--fault-enter-pu -1"},
        {"tlroa": tlroa, "monitor_args": "--no-such-flag"},
        // Zenoh's `tls/` link is unsound (eclipse-zenoh/zenoh#2557): refused.
        {"tlroa": tlroa, "monitor_args": "--zenoh-mode client --zenoh-connect tls/127.0.0.1:7447"},
        {"tlroa": tlroa, "bench": "true", "scenario": dir.join("missing.toml")},
    ]);
    for (case, got) in bad_cases
        .as_array()
        .unwrap()
        .iter()
        .zip(launch_commands(&bad_cases))
    {
        let cmds = got["commands"].as_array().unwrap();
        let failed: Vec<String> = cmds
            .iter()
            .filter_map(|c| {
                let argv = argv_of(&c[1]);
                let out = dry_run(&argv);
                (out.status.code() == Some(2)).then(|| text(&out.stderr))
            })
            .collect();
        assert_eq!(failed.len(), 1, "{case}: {failed:?}");
        assert_eq!(failed[0].trim().lines().count(), 1, "{failed:?}");
        assert!(failed[0].starts_with("tlroa: "), "{failed:?}");
    }

    // A launch argument that is not true/false, or not declared, is refused
    // by the launch file itself.
    let refused = launch_commands(&serde_json::json!([{"zenoh": "maybe"}, {"no_such": "1"}]));
    assert!(
        refused.iter().all(|r| r["error"].is_string()),
        "{refused:?}"
    );

    // The farm file goes to `monitor --farm`, read as the monitor would:
    // the documented example is accepted, a file with a mistake refused in
    // one line that names the entry.
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch-scripts/farm.example.toml");
    let got = launch_commands(&serde_json::json!([{"tlroa": tlroa, "farm": example}]));
    let argv = argv_of(&got[0]["commands"][0][1]);
    let at = argv
        .iter()
        .position(|a| a == "--farm")
        .expect("--farm passed");
    assert_eq!(Path::new(&argv[at + 1]), example);
    let out = dry_run(&argv);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("farm of 4 entries and defaults"),
        "{}",
        text(&out.stdout)
    );
    let farm = dir.join("farm.toml");
    std::fs::write(&farm, "[[converter]]\nid = \"wt-0*\"\nscrr = 1.2\n").unwrap();
    let got = launch_commands(&serde_json::json!([{"tlroa": tlroa, "farm": farm}]));
    let out = dry_run(&argv_of(&got[0]["commands"][0][1]));
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("id wt-0*") && err.contains("scrr"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `lab.sh`: the viewer, the monitor and the bench as three processes on
/// loopback. The viewer runs without a window (`--viewer-save`: the real
/// Rerun viewer binary, writing what it receives), so what it was sent is
/// read back and checked against the monitor's own recording.
#[test]
fn lab_runs_viewer_monitor_and_bench_as_processes() {
    let dir = scratch("lab");
    let rerun = common::python().with_file_name("rerun");
    let (monitor_rrd, viewer_rrd) = (dir.join("monitor.rrd"), dir.join("viewer.rrd"));
    let out = Command::new("bash")
        .arg(scripts().join("lab.sh"))
        .args(["--zenoh-port", &free_port().to_string()])
        .args(["--viewer-port", &free_port().to_string()])
        .arg("--viewer-save")
        .arg(&viewer_rrd)
        .arg("--save")
        .arg(&monitor_rrd)
        .env("TLROA_BIN", tlroa_exe())
        .env("TLROA_RERUN", &rerun)
        // The monitor's own table cache.
        .env("XDG_CACHE_HOME", &dir)
        .current_dir(&dir)
        .output()
        .unwrap();
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    // The monitor's report: every sample of the 3.5 s, 10 kHz scenario.
    let report = stdout
        .lines()
        .find(|l| l.starts_with("monitor stopped:"))
        .unwrap_or_else(|| panic!("{stdout}\n{stderr}"));
    let n: u64 = report
        .split_whitespace()
        .nth(2)
        .and_then(|w| w.parse().ok())
        .unwrap();
    assert!(n >= 34_650, "{report}");
    assert!(
        stdout.contains("bench truth") || stdout.contains("fault"),
        "{stdout}"
    );
    let mine = read_rrd(&monitor_rrd).expect("the monitor's recording");
    let seen = read_rrd(&viewer_rrd).expect("what the viewer received");
    assert_eq!(mine.capture.measurements.len() as u64, n);
    assert_eq!(seen.capture.measurements, mine.capture.measurements);
    assert_eq!(seen.capture.events, mine.capture.events);
    // The default scenario clears the paper's fault after 0.3 s: inside the
    // 28.4 kA/s window [0, 0.383] s, past the 42.6 kA/s one [0, 0.1615] s.
    let cleared = mine
        .capture
        .events
        .iter()
        .find(|e| e.1.text.starts_with("fault cleared"))
        .expect("a clearing");
    assert!(
        cleared
            .1
            .text
            .ends_with("predicted stable ramps: [28.4 kA/s]"),
        "{}",
        cleared.1.text
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lab_refuses_bad_options_in_one_line() {
    for args in [&["--transport", "carrier-pigeon"][..], &["--frobnicate"]] {
        let out = Command::new("bash")
            .arg(scripts().join("lab.sh"))
            .args(args)
            .env("TLROA_BIN", tlroa_exe())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert_eq!(text(&out.stderr).trim().lines().count(), 1, "{args:?}");
    }
}

/// `tlroa demo` saves `demo.rrd` in the current directory unless told not
/// to, and ends with the command that opens it.
#[test]
fn the_demo_saves_a_recording_and_says_how_to_open_it() {
    let dir = scratch("demo");
    let run = |extra: &[&str]| {
        Command::new(tlroa_exe())
            .args(["demo", "--as-fast-as-possible", "--port"])
            .arg(free_port().to_string())
            .args(extra)
            .env("XDG_CACHE_HOME", &dir)
            .current_dir(&dir)
            .output()
            .unwrap()
    };
    let out = run(&[]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    let rrd = dir.join("demo.rrd");
    let rec = read_rrd(&rrd).expect("demo.rrd");
    // As fast as possible on a loaded machine Zenoh may drop some of the
    // 43 001 samples (counted by the node, not this test's subject).
    let n = rec.capture.measurements.len();
    assert!(n > 10_000, "{n} measurements recorded\n{stdout}");
    assert!(
        rec.capture
            .events
            .iter()
            .any(|e| e.1.text.starts_with("fault cleared")),
        "{stdout}"
    );
    let lines: Vec<&str> = stdout.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with("recording saved: demo.rrd"))
        .unwrap_or_else(|| panic!("{stdout}"));
    let open = lines[at + 1].trim();
    assert!(
        open.contains("rerun") && open.contains("demo.rrd"),
        "{open}"
    );
    // The event lines still reach stdout when there is no terminal.
    assert!(
        stdout.contains("monitor: wt-demo: FAULT detected"),
        "{stdout}"
    );

    std::fs::remove_file(&rrd).unwrap();
    let out = run(&["--no-rerun-save"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(!rrd.exists());
    assert!(!text(&out.stdout).contains("recording saved"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `demo.sh` runs the demo with the binary it is given (TLROA_BIN: no
/// build inside the test's own cargo run).
#[test]
fn demo_sh_runs_the_demo() {
    let dir = scratch("demo-sh");
    let out = Command::new("bash")
        .arg(scripts().join("demo.sh"))
        .args(["--as-fast-as-possible", "--no-rerun-save", "--port"])
        .arg(free_port().to_string())
        .env("TLROA_BIN", tlroa_exe())
        .env("XDG_CACHE_HOME", &dir)
        .current_dir(&dir)
        .output()
        .unwrap();
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", text(&out.stderr));
    assert!(stdout.contains("offline prediction"), "{stdout}");
    assert!(stdout.contains("monitor stopped:"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The build step of the scripts (`lib/tlroa.sh`): a first build says up
/// front that it takes minutes, and hands cargo's progress through; a
/// rebuild says nothing more. A stand-in `cargo` on PATH records what it is
/// asked (the real first build is the 15 minutes this note is about).
#[test]
fn a_first_build_is_announced_before_cargo_runs() {
    let dir = scratch("first-build");
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let fake = bin.join("cargo");
    std::fs::write(
        &fake,
        "#!/bin/sh\necho \"cargo $*\" >&2\necho 'cargo-progress' >&2\n",
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let target = dir.join("target");
    let build = |target: &Path| {
        let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap());
        Command::new("bash")
            .arg("-c")
            .arg(format!(
                "set -e; source {}; tlroa_build; echo \"TLROA=$TLROA\"",
                scripts().join("lib/tlroa.sh").display()
            ))
            .env("PATH", path)
            .env_remove("TLROA_BIN")
            .env("CARGO_TARGET_DIR", target)
            .output()
            .unwrap()
    };
    let out = build(&target);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let note = stderr.find("several minutes").expect("the note");
    let cargo = stderr.find("cargo build --locked").expect("cargo ran");
    assert!(note < cargo, "{stderr}");
    assert!(stderr.contains("--bin tlroa") && stderr.contains("cargo-progress"));
    assert!(text(&out.stdout).contains(&format!("TLROA={}/debug/tlroa", target.display())));
    // Built before: cargo still checks (and rebuilds what changed), no note.
    std::fs::create_dir_all(target.join("debug")).unwrap();
    std::fs::copy(&fake, target.join("debug/tlroa")).unwrap();
    let out = build(&target);
    let stderr = text(&out.stderr);
    assert!(
        out.status.success() && !stderr.contains("several minutes"),
        "{stderr}"
    );
    assert!(stderr.contains("cargo build --locked"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

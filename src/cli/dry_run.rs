//! `tlroa --dry-run …`: parse the command line, resolve the parameters and
//! read the files it names (config, scenario, recording) as the command
//! would before it starts, then say so and exit without running anything.
//! The launch files and scripts in `launch-scripts/` are tested with it:
//! every command line they build must pass here.

use super::{bench, Command};
use anyhow::Result;
use std::path::Path;

/// Check `command`; the one-line summary of what would run.
pub fn check(command: &Command) -> Result<String> {
    let what = match command {
        Command::Windows(a) | Command::Boundary(a) => {
            let s = a.params.resolve()?;
            format!("{} ramp rate(s)", s.ramp_ka_per_s.len())
        }
        Command::Validate(a) => {
            a.common.params.resolve()?;
            format!("grid step {} s", a.grid_step_s)
        }
        #[cfg(any(feature = "zenoh", feature = "ros2"))]
        Command::Monitor(m) => {
            let s = m.params.resolve()?;
            let cfg = m.monitor.config()?;
            let farm = m.farm(&s, &cfg)?;
            let t = m.transport.config();
            let mut on = Vec::new();
            if t.zenoh {
                #[cfg(feature = "zenoh")]
                {
                    // Made as the node would (a bad file or endpoint is an
                    // error here).
                    tlroa::transport::zenoh::session_config(&t)?;
                    if let Some(f) = tlroa::transport::zenoh::config_file(&t) {
                        on.push(format!("Zenoh (config {})", f.display()));
                    }
                }
                on.push(format!(
                    "Zenoh (mode {}, listen {:?}, connect {:?}, converters {})",
                    t.zenoh_mode.as_deref().unwrap_or("from config"),
                    t.zenoh_listen,
                    t.zenoh_connect,
                    t.converters
                ));
            }
            if t.dds {
                on.push(format!("ROS 2 DDS (namespace {})", t.ros_namespace));
            }
            if on.is_empty() {
                anyhow::bail!("--no-zenoh and --no-dds leave no transport to listen on");
            }
            let farm = match farm {
                Some(f) => format!(
                    ", farm of {} entr{}{}",
                    f.entries.len(),
                    if f.entries.len() == 1 { "y" } else { "ies" },
                    if f.default.is_some() {
                        " and defaults"
                    } else {
                        ", others rejected"
                    }
                ),
                None => String::new(),
            };
            format!(
                "{} ramp rate(s), transports {}{farm}",
                s.ramp_ka_per_s.len(),
                on.join(" + ")
            )
        }
        #[cfg(feature = "zenoh")]
        Command::Demo(d) => {
            d.params.resolve()?;
            format!("fault cleared after {} ms", d.clearing_ms)
        }
        Command::Bench(b) => match &b.action {
            Some(bench::BenchAction::Validate(v)) => {
                v.params.resolve()?;
                "bench validate".to_string()
            }
            None => {
                let Some(path) = b.run.scenario.as_deref() else {
                    anyhow::bail!("give --scenario FILE.toml (or use `tlroa bench validate`)");
                };
                scenario(path)?
            }
        },
        #[cfg(feature = "rerun")]
        Command::Record(r) => scenario(&r.scenario)?,
        #[cfg(feature = "rerun")]
        Command::Replay(r) => {
            std::fs::metadata(&r.file)
                .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", r.file.display()))?;
            format!("recording {}", r.file.display())
        }
        #[cfg(feature = "plot")]
        Command::Plot(p) => {
            p.params.resolve()?;
            format!("figures into {}", p.out_dir.display())
        }
    };
    Ok(format!("dry run: arguments accepted ({what}); nothing run"))
}

fn scenario(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
    if tlroa::bench::farm::is_farm(&text) {
        let farm =
            tlroa::bench::farm::FarmScenarioFile::from_toml_str(&text, &path.display().to_string())
                .and_then(|f| f.resolve())
                .map_err(|e| anyhow::anyhow!("{}", bench::one_line(&e)))?;
        return Ok(format!(
            "farm scenario {}: {} converters",
            path.display(),
            farm.converters.len()
        ));
    }
    let sc = tlroa::bench::Scenario::from_toml_file(path)
        .map_err(|e| anyhow::anyhow!("{}", bench::one_line(&e)))?;
    Ok(format!(
        "scenario {}: {} s at {} Hz",
        path.display(),
        sc.duration_s,
        sc.output_rate_hz
    ))
}

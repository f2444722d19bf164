//! The `tlroa` command line: a file per subcommand; `main` maps errors to exit codes.

pub mod bench;
pub mod dry_run;
pub mod engine;
#[cfg(any(feature = "zenoh", feature = "ros2"))]
pub mod monitor;
pub mod params;
#[cfg(feature = "plot")]
pub mod plot;
pub mod progress;
#[cfg(feature = "rerun")]
pub mod record;
#[cfg(feature = "rerun")]
pub mod replay;
#[cfg(feature = "zenoh")]
pub mod status;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "tlroa",
    version,
    about = "Transient-stability monitor for grid-following converters: time-limited regions of attraction and clearing windows per post-fault ramp rate."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Check the arguments, the parameters and the files they name, say
    /// what would run, and exit without running it.
    #[arg(long = "dry-run", global = true)]
    pub dry_run: bool,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Stable clearing intervals and critical clearing times per ramp rate.
    Windows(engine::EngineArgs),
    /// The TLRoA polygons per ramp rate.
    Boundary(engine::EngineArgs),
    /// Compare the TLRoA answer with brute-force forward simulation.
    Validate(engine::ValidateArgs),
    /// The monitor node: subscribe to measurements, publish margins and windows.
    #[cfg(any(feature = "zenoh", feature = "ros2"))]
    Monitor(monitor::MonitorCmd),
    /// The main job on an embedded default: the monitor fed by a simulated
    /// lab bench over Zenoh on loopback.
    #[cfg(feature = "zenoh")]
    Demo(monitor::DemoCmd),
    /// Lab test-bench plant: run a scenario, or `bench validate` the windows against it.
    Bench(bench::BenchArgs),
    /// Record a bench scenario through the monitor into a Rerun recording.
    #[cfg(feature = "rerun")]
    Record(record::RecordArgs),
    /// Re-run the monitor on a recording's measurements and compare with what it recorded.
    #[cfg(feature = "rerun")]
    Replay(replay::ReplayArgs),
    /// The paper's figures as PNG and SVG: TLRoAs with the post-clearing trajectory, δ and ω vs clearing time.
    #[cfg(feature = "plot")]
    Plot(plot::PlotArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    if cli.dry_run {
        println!("{}", dry_run::check(&cli.command)?);
        return Ok(());
    }
    match &cli.command {
        Command::Windows(a) => engine::windows(a),
        Command::Boundary(a) => engine::boundary(a),
        Command::Validate(a) => engine::validate_cmd(a),
        Command::Bench(a) => bench::run(a),
        #[cfg(any(feature = "zenoh", feature = "ros2"))]
        Command::Monitor(a) => monitor::monitor(a),
        #[cfg(feature = "zenoh")]
        Command::Demo(a) => monitor::demo(a),
        #[cfg(feature = "rerun")]
        Command::Record(a) => record::record(a),
        #[cfg(feature = "rerun")]
        Command::Replay(a) => replay::replay(a),
        #[cfg(feature = "plot")]
        Command::Plot(a) => plot::plot(a),
    }
}

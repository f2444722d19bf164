//! The `tlroa` command line: a file per subcommand; `main` maps errors to exit codes.

pub mod bench;
pub mod engine;
pub mod params;
pub mod progress;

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
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Stable clearing intervals and critical clearing times per ramp rate.
    Windows(engine::EngineArgs),
    /// The TLRoA polygons per ramp rate.
    Boundary(engine::EngineArgs),
    /// Compare the TLRoA answer with brute-force forward simulation.
    Validate(engine::ValidateArgs),
    /// Lab test-bench plant: run a scenario, or `bench validate` the windows against it.
    Bench(bench::BenchArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match &cli.command {
        Command::Windows(a) => engine::windows(a),
        Command::Boundary(a) => engine::boundary(a),
        Command::Validate(a) => engine::validate_cmd(a),
        Command::Bench(a) => bench::run(a),
    }
}

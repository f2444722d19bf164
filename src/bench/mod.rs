//! Lab test-bench plant simulator (see issue 4).
//!
//! A [`Scenario`] (TOML in `launch-scripts/scenarios/`, per-unit at the edge,
//! SI inside) runs one of two plants from its pre-fault equilibrium through
//! a sequence of faults and produces the measurement stream a converter
//! would publish (`ConverterMeasurement`: [`Sample`]), with the ground
//! truth beside it ([`Truth`]) and the run's true [`Outcome`] per fault.
//!
//! - [`PlantConfig::ReducedOrder`]: exactly the engine's model (ideal current
//!   control, [`crate::model::PllModel::jump`] at current steps).
//! - [`PlantConfig::Averaged`]: dq current PI loops with decoupling and
//!   voltage feed-forward, the L-grid current as a state, the SRF-PLL with an
//!   optional frequency limiter; fixed-step RK4 (or Dormand–Prince).
//!
//! Entry points: [`Simulation`] (an iterator, for paced transports),
//! [`run_with`] (a callback), [`run`] (outcome only, for bisection on a
//! clearing time: edit `scenario.faults[k].clearing_s` and call it again),
//! [`write_samples_to_file`] (CSV or JSON lines).

pub mod edges;
pub mod farm;
mod outcome;
mod output;
mod plant;
mod scenario;
mod schedule;
mod sim;

pub use outcome::{FaultOutcome, Outcome, Verdict, RUNAWAY_RAD_S};
pub use output::{
    write_farm_samples_to_file, write_samples, write_samples_to_file, Format, CSV_HEADER,
    CSV_TRUTH_HEADER,
};
pub use scenario::{
    AveragedConfig, Fault, FaultFile, Noise, NoiseFile, OutcomeCriteria, OutcomeFile, PlantConfig,
    PlantFile, PlantKind, Scenario, ScenarioFile, Solver, SolverKind, DEFAULT_CURRENT_BANDWIDTH_HZ,
    DEFAULT_FILTER_L_PU, DEFAULT_FILTER_X_OVER_R, DEFAULT_OUTPUT_RATE_HZ, DEFAULT_RK4_STEP_S,
};
pub use schedule::PhaseKind;
pub use sim::{Record, Sample, Simulation, Truth, CHUNK_S};

/// Why a scenario could not be run. Each carries one message naming the problem.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("cannot read or create {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// TOML syntax, a missing field, an unknown field, a wrong type.
    #[error("scenario {origin}: {message}")]
    Parse { origin: String, message: String },
    /// A value out of range or inconsistent timing.
    #[error("invalid scenario: {0}")]
    Invalid(String),
    /// A steady state the run needs does not exist.
    #[error("no equilibrium: {0}")]
    NoEquilibrium(String),
    #[error("simulation failed at t = {t_s:.6} s: {reason}")]
    Simulation { t_s: f64, reason: String },
    #[error("cannot write samples: {0}")]
    Write(String),
}

impl From<crate::Error> for BenchError {
    fn from(e: crate::Error) -> Self {
        match e {
            crate::Error::Config(m) => BenchError::Invalid(m),
            crate::Error::NoEquilibrium(m) => BenchError::NoEquilibrium(m),
            other => BenchError::Invalid(other.to_string()),
        }
    }
}

impl From<BenchError> for crate::Error {
    fn from(e: BenchError) -> Self {
        match e {
            BenchError::NoEquilibrium(m) => crate::Error::NoEquilibrium(m),
            other => crate::Error::Config(other.to_string()),
        }
    }
}

/// Run a scenario to the end and return its true outcome (no samples are built).
pub fn run(scenario: &Scenario) -> Result<Outcome, BenchError> {
    Simulation::new(scenario)?.finish()
}

/// Run a scenario, handing every record to `on_record`, and return the outcome.
pub fn run_with<F: FnMut(&Record)>(
    scenario: &Scenario,
    mut on_record: F,
) -> Result<Outcome, BenchError> {
    let mut sim = Simulation::new(scenario)?;
    for r in sim.by_ref() {
        on_record(&r?);
    }
    Ok(sim.outcome())
}

impl Sample {
    /// The message a converter would send for this sample.
    pub fn to_measurement(&self) -> crate::wire::ConverterMeasurement {
        crate::wire::ConverterMeasurement {
            stamp: crate::wire::Time::from_secs_f64(self.time),
            converter_id: self.converter_id.clone(),
            v_d: self.v_d,
            v_q: self.v_q,
            i_d: self.i_d,
            i_q: self.i_q,
            pll_angle: self.pll_angle,
            pll_frequency: self.pll_frequency,
        }
    }
}

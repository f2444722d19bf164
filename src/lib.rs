//! # tlroa — transient-stability monitor for grid-following converters
//!
//! During a grid fault a converter's PLL angle drifts; whether it
//! re-synchronises after clearing depends on *when* the fault is cleared and
//! on the post-fault active-current ramp rate. For each ramp rate this crate
//! computes a time-limited region of attraction (TLRoA) by mapping a Lyapunov
//! ellipse around the post-fault equilibrium backwards through the settling
//! time and the ramp, then follows the fault-on trajectory (through the PLL
//! jump at clearing) in and out of it: the clearing windows.
//!
//! ## Layout (the data path, top to bottom)
//!
//! - [`model`]: parameters (SI, per-unit at the edges), the PLL model, the
//!   [`model::PlanarSystem`] trait the engine works on, Van der Pol.
//! - [`integration`]: adaptive Dormand–Prince 5(4) with dense output.
//! - [`lyapunov`]: `PA + AᵀP + Q = 0`, the quadratic V, the automatic level.
//! - [`tlroa`]: the backward map of the ellipse with adaptive sampling, and
//!   the boundary's signed-distance index.
//! - [`assessment`]: fault-on trajectory, clearing windows, recommended ramp.
//! - [`validate`]: brute-force forward simulation to check the TLRoA answer.
//! - [`table`]: the TLRoA of every ramp rate, computed in parallel.
//! - [`monitor`]: measurement → state estimate → fault phase → TLRoA lookup;
//!   pure, push-driven, no I/O.
//! - [`wire`]: the `tlroa_msgs` types and their CDR encoding.
//! - [`transport`]: Zenoh and ROS 2 (DDS) adapters (features `zenoh`, `ros2`).
//! - [`node`]: the running monitor: transports → monitor → publish + observe.
//! - [`logging`]: the Rerun observer (feature `rerun`).
//! - [`bench`]: the lab test-bench plant simulator.
//! - [`style`]: the colours every picture shares (green stable, red not,
//!   grey not known; a ramp palette without them).
//!
//! Units: SI everywhere inside (V and A *peak*, rad, rad/s, s); names carry
//! the unit where it is not obvious (`_s`, `_rad`, `_a_per_s`).

// Range checks are written `!(x > 0.0)` on purpose: they reject NaN too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod assessment;
pub mod bench;
pub mod integration;
#[cfg(feature = "rerun")]
pub mod logging;
pub mod lyapunov;
pub mod model;
pub mod monitor;
#[cfg(any(feature = "zenoh", feature = "ros2"))]
pub mod node;
pub mod style;
pub mod table;
pub mod tlroa;
#[cfg(any(feature = "zenoh", feature = "ros2"))]
pub mod transport;
pub mod validate;
pub mod wire;

/// Errors of the engine. The binary maps every one of them to exit code 2.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("no post-fault equilibrium: {0}")]
    NoEquilibrium(String),
    #[error("the linearisation is not Hurwitz (eigenvalues {0}); no Lyapunov ellipse exists")]
    NotHurwitz(String),
    #[error("integration failed: {0}")]
    Integration(#[from] integration::IntegrationError),
    #[error("TLRoA boundary did not converge: {0}")]
    Boundary(String),
}

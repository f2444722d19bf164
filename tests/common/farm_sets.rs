//! The ten converter types of the farm tests and benchmark: variants of
//! `paper-eq19` (SCR at the terminals, PLL k_p, k_i) whose TLRoAs are cheap,
//! chosen so that, cleared 0.27 s after inception at 28.4 kA/s, both
//! verdicts occur and no set has a critical clearing time within 3 ms of it
//! (tests/farm.rs checks both). Shared by tests/farm.rs, tests/live.rs,
//! tests/viewer.rs and benches/farm.rs (`#[path]`: the core-only crates
//! cannot take `common`, which needs tokio).

/// (SCR, k_p [rad/s per V], k_i [rad/s² per V]).
pub const FARM_SETS: [(f64, f64, f64); 10] = [
    (1.1097, 0.025, 1.5),
    (1.1097, 0.02, 1.5),
    (1.1097, 0.025, 1.2),
    (1.13, 0.025, 1.5),
    (1.05, 0.025, 1.5),
    (1.05, 0.03, 1.5),
    (1.12, 0.025, 1.5),
    (1.05, 0.025, 1.2),
    (1.05, 0.025, 1.8),
    (1.1097, 0.02, 1.8),
];

//! The TLRoA of every ramp-rate setting of a scenario.
//!
//! The final post-fault system is the same for every ramp rate, so the
//! Lyapunov function and its level are found once; the backward maps are
//! independent and run in parallel (rayon, one ramp rate per task).

use crate::lyapunov::{auto_level, AutoLevel, QuadraticLyapunov};
use crate::model::pll::PostFault;
use crate::model::{Level, Mat2, Scenario, SystemParams};
use crate::tlroa::{Tlroa, TlroaOptions};
use crate::Error;
use rayon::prelude::*;

/// One ramp-rate setting: its post-clearing system and TLRoA.
#[derive(Debug, Clone)]
pub struct RampEntry {
    /// [A/s]
    pub ramp_a_per_s: f64,
    pub system: PostFault,
    pub tlroa: Tlroa,
}

/// The TLRoAs of all ramp rates of a scenario, sharing one Lyapunov function.
#[derive(Debug, Clone)]
pub struct TlroaTable {
    pub params: SystemParams,
    pub scenario: Scenario,
    pub lyapunov: QuadraticLyapunov,
    /// The level used (given, or found).
    pub level: f64,
    /// How the level was found, when it was `auto`.
    pub auto_level: Option<AutoLevel>,
    /// In the scenario's order of ramp rates.
    pub entries: Vec<RampEntry>,
}

impl TlroaTable {
    /// Compute every ramp rate's TLRoA; `on_done` is called (from any thread)
    /// as each one finishes, for progress bars.
    pub fn compute(
        params: &SystemParams,
        scenario: &Scenario,
        on_done: &(dyn Fn(f64) + Sync),
    ) -> Result<TlroaTable, Error> {
        let systems: Vec<PostFault> = scenario
            .ramp_rates_a_per_s
            .iter()
            .map(|&r| PostFault::new(params, scenario, r))
            .collect::<Result<_, _>>()?;
        let first = systems
            .first()
            .ok_or_else(|| Error::Config("at least one ramp rate is needed".into()))?;
        let q = Mat2::new(
            scenario.q[0][0],
            scenario.q[0][1],
            scenario.q[1][0],
            scenario.q[1][1],
        );
        let lyapunov = QuadraticLyapunov::for_system(first, &q)?;
        let (level, auto) = match scenario.level {
            Level::Given(c) => (c, None),
            Level::Auto => {
                let a = auto_level(first, &lyapunov, 720, 1e3);
                (a.level, Some(a))
            }
        };
        let opts = TlroaOptions::new(
            level,
            scenario.settle_s,
            scenario.boundary_tol,
            scenario.omega_scale_rad_s,
        );
        let entries = systems
            .into_par_iter()
            .map(|system| {
                let tlroa = Tlroa::compute(&system, &lyapunov, &opts)?;
                on_done(system.ramp_a_per_s);
                Ok(RampEntry {
                    ramp_a_per_s: system.ramp_a_per_s,
                    system,
                    tlroa,
                })
            })
            .collect::<Result<Vec<_>, Error>>()?;
        Ok(TlroaTable {
            params: *params,
            scenario: scenario.clone(),
            lyapunov,
            level,
            auto_level: auto,
            entries,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Settings;

    #[test]
    fn faster_ramp_has_the_smaller_tlroa() {
        for preset in ["paper-eq19", "paper-table1"] {
            let s = Settings::preset(preset).unwrap();
            let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
            let (slow, fast) = (&t.entries[0].tlroa, &t.entries[1].tlroa);
            eprintln!(
                "{preset}: areas {:.3} / {:.3}, samples {} / {}, {:.1} / {:.1} ms",
                slow.area(),
                fast.area(),
                slow.samples(),
                fast.samples(),
                slow.compute_ms,
                fast.compute_ms
            );
            assert!(fast.area() < slow.area());
        }
    }
}

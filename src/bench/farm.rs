//! A wind farm on the bench: many converters, each with its own parameters,
//! and one grid fault that every converter sees at once, with the residual
//! voltage of its feeder.
//!
//! A farm scenario file (TOML; `launch-scripts/scenarios/farm-*.toml`):
//! the shared `duration_s`, `output_rate_hz`, `[system]` (defaults of every
//! converter), `[[fault]]` (the grid fault: times, ramp), `[plant]`,
//! `[noise]`, `[outcome]` as in a one-converter scenario; `[[feeder]]`
//! entries (`name`, `residual_vg_pu`, optionally the grid at its end: `scr`,
//! `x_over_r`); `[[converter]]` entries (`id`, or `id` + `count` for
//! `id-01` … `id-NN`; `feeder`; a `[converter.system]` of its own). A
//! converter's settings: the farm's `[system]`, its feeder's grid, its own.

use super::scenario::{FaultFile, NoiseFile, OutcomeFile, PlantFile, Scenario, ScenarioFile};
use super::sim::{Record, Simulation};
use super::{BenchError, Outcome};
use crate::model::Overrides;
use serde::Deserialize;

/// A farm scenario as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FarmScenarioFile {
    pub duration_s: f64,
    pub output_rate_hz: Option<f64>,
    #[serde(default)]
    pub system: Overrides,
    #[serde(default, rename = "fault")]
    pub faults: Vec<FaultFile>,
    #[serde(default)]
    pub plant: PlantFile,
    pub noise: Option<NoiseFile>,
    #[serde(default)]
    pub outcome: OutcomeFile,
    #[serde(default, rename = "feeder")]
    pub feeders: Vec<FeederFile>,
    #[serde(rename = "converter")]
    pub converters: Vec<FarmConverterFile>,
}

/// One feeder: what the fault leaves of the voltage at its end, and its grid.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeederFile {
    pub name: String,
    /// Residual grid voltage during the fault [pu].
    pub residual_vg_pu: Option<f64>,
    pub scr: Option<f64>,
    pub x_over_r: Option<f64>,
}

/// One converter (or `count` alike) of the farm.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FarmConverterFile {
    pub id: String,
    /// Converters `id-01` … `id-NN` alike (default: one, named `id`).
    pub count: Option<usize>,
    pub feeder: Option<String>,
    #[serde(default)]
    pub system: Overrides,
}

/// Whether a scenario file's text is a farm's (it has `[[converter]]`).
pub fn is_farm(text: &str) -> bool {
    toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("converter"))
}

/// A resolved farm: one bench scenario per converter, all on the same
/// clock and rate.
#[derive(Debug, Clone)]
pub struct FarmScenario {
    pub converters: Vec<Scenario>,
}

impl FarmScenarioFile {
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, BenchError> {
        toml::from_str(text).map_err(|e| BenchError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })
    }

    /// Every converter's own scenario.
    pub fn resolve(&self) -> Result<FarmScenario, BenchError> {
        let mut converters = Vec::new();
        for (id, system, faults) in self.expanded()? {
            let file = ScenarioFile {
                converter_id: Some(id),
                duration_s: self.duration_s,
                output_rate_hz: self.output_rate_hz,
                system,
                faults,
                plant: self.plant.clone(),
                noise: self.noise.clone(),
                outcome: self.outcome.clone(),
            };
            converters.push(file.resolve()?);
        }
        Ok(FarmScenario { converters })
    }

    /// What a monitor of this farm is configured with, per converter id:
    /// its parameters over the feeder's grid, with the residual voltage its
    /// feeder sees during the (first) fault as the configured fault. (A
    /// monitor only knows what its farm file says; this is the farm file
    /// that matches the bench exactly.)
    pub fn monitor_overrides(&self) -> Result<Vec<(String, Overrides)>, BenchError> {
        Ok(self
            .expanded()?
            .into_iter()
            .map(|(id, system, faults)| {
                let fault = Overrides {
                    fault_vg_pu: faults.first().and_then(|f| f.residual_vg_pu),
                    ..Overrides::default()
                };
                (id, system.then(&fault))
            })
            .collect())
    }

    /// Each converter: its id, its system over its feeder's grid, the
    /// faults as its feeder sees them.
    fn expanded(&self) -> Result<Vec<(String, Overrides, Vec<FaultFile>)>, BenchError> {
        let bad = |message: String| BenchError::Parse {
            origin: "farm scenario".into(),
            message,
        };
        if self.converters.is_empty() {
            return Err(bad("a farm needs at least one [[converter]]".into()));
        }
        let mut out = Vec::new();
        let mut seen = std::collections::HashSet::new();
        for c in &self.converters {
            let feeder = match &c.feeder {
                None => None,
                Some(name) => Some(
                    self.feeders
                        .iter()
                        .find(|f| &f.name == name)
                        .ok_or_else(|| bad(format!("converter {}: no feeder '{name}'", c.id)))?,
                ),
            };
            let grid = Overrides {
                scr: feeder.and_then(|f| f.scr),
                x_over_r: feeder.and_then(|f| f.x_over_r),
                ..Overrides::default()
            };
            let system = self.system.then(&grid).then(&c.system);
            let faults: Vec<FaultFile> = self
                .faults
                .iter()
                .map(|f| FaultFile {
                    residual_vg_pu: feeder.and_then(|fd| fd.residual_vg_pu).or(f.residual_vg_pu),
                    ..f.clone()
                })
                .collect();
            let ids: Vec<String> = match c.count {
                None => vec![c.id.clone()],
                Some(n) => (1..=n).map(|k| format!("{}-{k:02}", c.id)).collect(),
            };
            for id in ids {
                if !seen.insert(id.clone()) {
                    return Err(bad(format!("converter id '{id}' twice")));
                }
                out.push((id, system.clone(), faults.clone()));
            }
        }
        Ok(out)
    }
}

impl FarmScenario {
    pub fn from_toml_str(text: &str) -> Result<FarmScenario, BenchError> {
        FarmScenarioFile::from_toml_str(text, "<string>")?.resolve()
    }
}

/// Every converter's stream, interleaved in time order (one sample of each
/// converter per output period, in the file's order), with the converter's
/// index.
pub struct FarmSimulation {
    sims: Vec<Simulation>,
    next: usize,
    done: Vec<bool>,
}

impl FarmSimulation {
    pub fn new(farm: &FarmScenario) -> Result<Self, BenchError> {
        let sims = farm
            .converters
            .iter()
            .map(Simulation::new)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(FarmSimulation {
            done: vec![false; sims.len()],
            sims,
            next: 0,
        })
    }

    /// Each converter's true outcome (complete once the iterator is done).
    pub fn outcomes(&self) -> Vec<Outcome> {
        self.sims.iter().map(Simulation::outcome).collect()
    }
}

impl Iterator for FarmSimulation {
    type Item = (usize, Result<Record, BenchError>);

    fn next(&mut self) -> Option<Self::Item> {
        for _ in 0..self.sims.len() {
            let k = self.next;
            self.next = (self.next + 1) % self.sims.len();
            if self.done[k] {
                continue;
            }
            match self.sims[k].next() {
                Some(r) => return Some((k, r)),
                None => self.done[k] = true,
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converters_take_their_feeder_and_their_own_settings() {
        let farm = FarmScenario::from_toml_str(
            r#"
            duration_s = 0.3
            output_rate_hz = 1000
            [system]
            preset = "paper-eq19"
            [[fault]]
            inception_s = 0.1
            clearing_s = 0.2
            [[feeder]]
            name = "a"
            residual_vg_pu = 0.2
            scr = 1.5
            [[converter]]
            id = "wt-a"
            count = 3
            feeder = "a"
            [[converter]]
            id = "wt-x"
            [converter.system]
            scr = 2.0
            "#,
        )
        .unwrap();
        let ids: Vec<&str> = farm
            .converters
            .iter()
            .map(|s| s.converter_id.as_str())
            .collect();
        assert_eq!(ids, ["wt-a-01", "wt-a-02", "wt-a-03", "wt-x"]);
        let (a, x) = (&farm.converters[0], &farm.converters[3]);
        let vb = a.system.base.voltage_peak_v;
        assert!((a.faults[0].during.v_g_v / vb - 0.2).abs() < 1e-12);
        assert_eq!(x.faults[0].during.v_g_v, 0.0);
        assert!(
            a.system.grid.l_h > x.system.grid.l_h,
            "SCR 1.5 is weaker than 2.0"
        );
        let mut sim = FarmSimulation::new(&farm).unwrap();
        let order: Vec<usize> = sim.by_ref().take(8).map(|(k, _)| k).collect();
        assert_eq!(order, [0, 1, 2, 3, 0, 1, 2, 3]);
        let n = sim.count() + 8;
        assert_eq!(n, 4 * 301);
        for (text, says) in [
            (
                "duration_s = 1\n[[converter]]\nid = \"a\"\nfeeder = \"f\"\n",
                "no feeder 'f'",
            ),
            (
                "duration_s = 1\n[[converter]]\nid = \"a\"\n[[converter]]\nid = \"a\"\n",
                "twice",
            ),
        ] {
            let e = FarmScenario::from_toml_str(text).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        assert!(is_farm("duration_s = 1\n[[converter]]\nid = \"a\"\n"));
        assert!(!is_farm("duration_s = 1\nconverter_id = \"a\"\n"));
    }
}

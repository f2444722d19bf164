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
        let (shell, systems) = Self::prepare(params, scenario)?;
        let opts = TlroaOptions::new(
            shell.level,
            scenario.settle_s,
            scenario.boundary_tol,
            scenario.omega_scale_rad_s,
        );
        let lyapunov = shell.lyapunov;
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
        Ok(TlroaTable { entries, ..shell })
    }

    /// Everything but the TLRoAs: the systems, the Lyapunov function, the level.
    fn prepare(
        params: &SystemParams,
        scenario: &Scenario,
    ) -> Result<(TlroaTable, Vec<PostFault>), Error> {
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
        Ok((
            TlroaTable {
                params: *params,
                scenario: scenario.clone(),
                lyapunov,
                level,
                auto_level: auto,
                entries: Vec::new(),
            },
            systems,
        ))
    }
}

/// On-disk cache of tables, keyed by a hash of every setting that affects them.
pub mod cache {
    use super::*;
    use crate::model::Settings;
    use crate::tlroa::StoredTlroa;
    use sha2::{Digest, Sha256};
    use std::path::{Path, PathBuf};

    /// Bump when the engine changes what it computes.
    // 2: tables cached before 2026-12-13 differ from what the engine computes
    // now (found by replaying a live recording made with a cached table).
    const ENGINE_VERSION: u32 = 2;

    #[derive(serde::Serialize, serde::Deserialize)]
    struct Stored {
        key: String,
        entries: Vec<(f64, StoredTlroa)>,
    }

    /// The hash of everything that goes into a table: all settings except the
    /// assessment horizon, and the engine version.
    pub fn key(settings: &Settings) -> String {
        let mut s = settings.clone();
        s.horizon_s = 0.0;
        let text = serde_json::to_string(&(ENGINE_VERSION, &s)).expect("settings serialise");
        let digest = Sha256::digest(text.as_bytes());
        digest.iter().take(16).map(|b| format!("{b:02x}")).collect()
    }

    fn path(dir: &Path, key: &str) -> PathBuf {
        dir.join(format!("tlroa-table-{key}.json"))
    }

    /// A cached table for these settings, if one is stored and readable.
    pub fn load(dir: &Path, settings: &Settings) -> Option<TlroaTable> {
        let key = key(settings);
        let text = std::fs::read_to_string(path(dir, &key)).ok()?;
        let stored: Stored = serde_json::from_str(&text).ok()?;
        if stored.key != key || stored.entries.len() != settings.ramp_ka_per_s.len() {
            return None;
        }
        let (shell, systems) =
            TlroaTable::prepare(&settings.system(), &settings.scenario()).ok()?;
        let entries = systems
            .into_iter()
            .zip(stored.entries)
            .map(|(system, (ramp, t))| {
                (ramp == system.ramp_a_per_s).then(|| RampEntry {
                    ramp_a_per_s: ramp,
                    system,
                    tlroa: Tlroa::from_stored(t),
                })
            })
            .collect::<Option<Vec<_>>>()?;
        Some(TlroaTable { entries, ..shell })
    }

    /// Store a table (atomically: write, then rename).
    pub fn store(dir: &Path, settings: &Settings, table: &TlroaTable) -> std::io::Result<PathBuf> {
        std::fs::create_dir_all(dir)?;
        let key = key(settings);
        let stored = Stored {
            key: key.clone(),
            entries: table
                .entries
                .iter()
                .map(|e| (e.ramp_a_per_s, e.tlroa.to_stored()))
                .collect(),
        };
        let final_path = path(dir, &key);
        let tmp = final_path.with_extension("json.tmp");
        std::fs::write(
            &tmp,
            serde_json::to_vec(&stored).map_err(std::io::Error::other)?,
        )?;
        std::fs::rename(&tmp, &final_path)?;
        Ok(final_path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Settings;

    #[test]
    fn cache_round_trips_and_is_keyed_by_the_settings() {
        let s = Settings::preset("paper-eq19").unwrap();
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("tlroa-cache-test-{}", std::process::id()));
        cache::store(&dir, &s, &t).unwrap();
        let back = cache::load(&dir, &s).unwrap();
        for (a, b) in t.entries.iter().zip(&back.entries) {
            assert_eq!(a.tlroa.vertices(), b.tlroa.vertices());
            for p in [
                crate::model::Vec2::new(0.5, 3.0),
                crate::model::Vec2::new(-2.0, 10.0),
            ] {
                assert_eq!(a.tlroa.signed_distance(&p), b.tlroa.signed_distance(&p));
            }
        }
        let mut other = s.clone();
        other.scr = 1.3;
        assert!(cache::load(&dir, &other).is_none());
        assert_ne!(cache::key(&s), cache::key(&other));
        let _ = std::fs::remove_dir_all(dir);
    }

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

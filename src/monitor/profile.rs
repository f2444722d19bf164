//! What one converter is configured as: its parameters (per-unit, the
//! settings its tables are keyed by) and what the monitor derives from them
//! once, in SI (the PLL model, the phase thresholds, the input limits).
//!
//! A converter's model does not depend on its table: a converter whose
//! table is not ready yet is still estimated and phased, only not assessed.

use super::phase::PhaseConfig;
use super::MonitorConfig;
use crate::model::pll::{PllModel, PostFault};
use crate::model::{Scenario, Settings, SystemParams};
use crate::table::TlroaTable;
use crate::Error;

/// A converter's configuration, shared by every converter it matches.
#[derive(Debug, Clone)]
pub struct Profile {
    /// The per-unit settings its tables are computed from (the table key is
    /// their hash); `None` when the monitor was given one table and no
    /// settings ([`super::Monitor::new`]): it is never recomputed.
    pub settings: Option<Settings>,
    pub model: ConverterModel,
}

impl Profile {
    /// A profile from settings and monitor thresholds; impossible
    /// parameters (no equilibrium) are an error here, not at the first sample.
    pub fn new(settings: Settings, cfg: MonitorConfig) -> Result<Profile, Error> {
        settings.validate()?;
        let (params, scenario) = (settings.system(), settings.scenario());
        let first = *scenario
            .ramp_rates_a_per_s
            .first()
            .ok_or_else(|| Error::Config("at least one ramp rate is needed".into()))?;
        let stable = PostFault::new(&params, &scenario, first)?.stable_delta_rad();
        Ok(Profile {
            model: ConverterModel::new(params, scenario, stable, cfg),
            settings: Some(settings),
        })
    }

    /// The profile of a given table (no settings: never recomputed).
    pub fn of_table(table: &TlroaTable, cfg: MonitorConfig) -> Profile {
        let stable = table.first_system().stable_delta_rad();
        Profile {
            settings: None,
            model: ConverterModel::new(table.params, table.scenario.clone(), stable, cfg),
        }
    }
}

/// What the monitor derives once from a converter's parameters, SI.
#[derive(Debug, Clone)]
pub struct ConverterModel {
    pub params: SystemParams,
    /// The configured scenario (pre-fault point, fault, post-fault target,
    /// ramp rates) before any drift.
    pub scenario: Scenario,
    pub pll: PllModel,
    pub cfg: MonitorConfig,
    pub(super) phase: PhaseConfig,
    /// Below this |v_g| δ is propagated, not read from the voltage [V].
    pub(super) observable_min_v: f64,
    /// Largest |v| [V] and |i| [A] accepted.
    pub(super) max_v: f64,
    pub(super) max_i: f64,
    /// The post-fault stable equilibrium [rad].
    pub(super) stable_delta_rad: f64,
}

/// A dip must go this far below the FAULT threshold [pu] to be taken for
/// the configured fault.
const DETECT_MARGIN_PU: f64 = 0.02;
/// A configured "fault" less deep than this [pu] is no dip to detect.
const NO_DIP_PU: f64 = 0.05;

/// The |v_g| thresholds [pu] that start and end a fault: the configured
/// ones, raised where the converter's own configured fault would not cross
/// them. A dip to 0.84 pu (the engine covers residual voltages up to
/// 0.9 pu) never entered FAULT at the default 0.8 pu, so that converter's
/// TLRoAs were computed and never used, and it read NORMAL through its
/// fault. Raised, FAULT starts at 0.9 of the pre-fault voltage (where grid
/// codes start a low-voltage ride-through; a grid in normal operation stays
/// above it), or, for a fault that leaves more than that, just above the
/// residual voltage, never beyond halfway to the pre-fault voltage; it
/// ends halfway between that and the pre-fault voltage. A fault with no
/// real dip (within 0.05 pu of the pre-fault voltage) keeps the configured
/// thresholds.
pub(super) fn fault_thresholds_pu(
    enter_pu: f64,
    exit_pu: f64,
    pre_fault_pu: f64,
    residual_pu: f64,
) -> (f64, f64) {
    if residual_pu + DETECT_MARGIN_PU <= enter_pu || residual_pu > pre_fault_pu - NO_DIP_PU {
        return (enter_pu, exit_pu);
    }
    let enter = (0.9 * pre_fault_pu)
        .max(residual_pu + 2.0 * DETECT_MARGIN_PU)
        .min(0.5 * (pre_fault_pu + residual_pu));
    (enter, exit_pu.max(0.5 * (pre_fault_pu + enter)))
}

impl ConverterModel {
    fn new(
        params: SystemParams,
        scenario: Scenario,
        stable_delta_rad: f64,
        cfg: MonitorConfig,
    ) -> Self {
        let base = params.base;
        let v = base.voltage_peak_v;
        // The slowest ramp takes longest to reach the target.
        let slowest_ramp = scenario
            .ramp_rates_a_per_s
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let ramp_s = (scenario.post_fault.i_d_a - scenario.fault.i_d_a).abs() / slowest_ramp;
        let (fault_enter_pu, fault_exit_pu) = fault_thresholds_pu(
            cfg.fault_enter_pu,
            cfg.fault_exit_pu,
            scenario.pre_fault.v_g_v / v,
            scenario.fault.v_g_v / v,
        );
        let phase = PhaseConfig {
            fault_enter_v: fault_enter_pu * v,
            fault_exit_v: fault_exit_pu * v,
            debounce_samples: cfg.debounce_samples.max(1),
            settle_delta_rad: 0.05,
            settle_omega_rad_s: 1.0,
            settle_hold_s: 0.05,
            recovery_timeout_s: ramp_s + scenario.settle_s + 2.0,
            saddle_delta_rad: std::f64::consts::PI - stable_delta_rad,
        };
        ConverterModel {
            pll: PllModel::new(&params),
            observable_min_v: cfg.observable_min_pu * v,
            max_v: cfg.max_magnitude_pu * v,
            max_i: cfg.max_magnitude_pu * base.current_peak_a,
            params,
            scenario,
            cfg,
            phase,
            stable_delta_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::fault_thresholds_pu;

    #[test]
    fn thresholds_are_raised_only_for_a_dip_they_would_miss() {
        // The paper's deep fault: the configured thresholds.
        assert_eq!(fault_thresholds_pu(0.8, 0.85, 1.0, 0.2), (0.8, 0.85));
        assert_eq!(fault_thresholds_pu(0.8, 0.85, 1.0, 0.78), (0.8, 0.85));
        // A shallow one: at the grid codes' 0.9 pu, exit beyond.
        let (enter, exit) = fault_thresholds_pu(0.8, 0.85, 1.0, 0.84);
        assert!((enter - 0.9).abs() < 1e-12 && (exit - 0.95).abs() < 1e-12);
        // Shallower than that: just above the residual voltage …
        let (enter, exit) = fault_thresholds_pu(0.8, 0.85, 1.0, 0.9);
        assert!((enter - 0.94).abs() < 1e-12 && (exit - 0.97).abs() < 1e-12);
        // … never beyond halfway to the pre-fault voltage.
        let (enter, _) = fault_thresholds_pu(0.8, 0.85, 1.0, 0.94);
        assert!((enter - 0.97).abs() < 1e-12);
        // Relative to the pre-fault voltage.
        let (enter, _) = fault_thresholds_pu(0.8, 0.85, 1.05, 0.84);
        assert!((enter - 0.945).abs() < 1e-12);
        // A user's higher exit is kept.
        assert_eq!(fault_thresholds_pu(0.8, 0.97, 1.0, 0.84).1, 0.97);
        // No real dip: nothing to detect, nothing raised.
        assert_eq!(fault_thresholds_pu(0.8, 0.85, 1.0, 0.97), (0.8, 0.85));
    }
}

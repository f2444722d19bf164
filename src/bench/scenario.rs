//! Bench scenarios: the TOML file (per-unit, engineering units) and its
//! validated SI form.
//!
//! A file names a parameter preset plus overrides (the `[system]` table is a
//! [`crate::model::Overrides`]), then a sequence of `[[fault]]`s whose
//! unspecified fields default to the preset's fault and post-fault values,
//! the plant, the output, the measurement noise and the outcome criteria.
//! Conversion to SI happens once, in [`ScenarioFile::resolve`]; everything
//! downstream works on [`Scenario`], whose fields are public so a bisection
//! loop can move a clearing time and call [`super::run`] again.

use serde::Deserialize;
use std::f64::consts::PI;
use std::path::Path;

use super::BenchError;
use crate::model::{GridParams, OperatingPoint, Overrides, PllModel, Settings, SystemParams};

/// Default output rate [Hz]: the lab bench's measurement stream.
pub const DEFAULT_OUTPUT_RATE_HZ: f64 = 10_000.0;
/// Default closed-loop current-control bandwidth [Hz], see [`AveragedConfig`].
pub const DEFAULT_CURRENT_BANDWIDTH_HZ: f64 = 300.0;
/// Default filter (converter-side) inductance [pu of the base impedance].
pub const DEFAULT_FILTER_L_PU: f64 = 0.1;
/// Default filter X/R.
pub const DEFAULT_FILTER_X_OVER_R: f64 = 30.0;
/// Default largest RK4 step of the averaged plant [s].
pub const DEFAULT_RK4_STEP_S: f64 = 25e-6;

// ---------------------------------------------------------------------------
// File format (per-unit at the edge)
// ---------------------------------------------------------------------------

/// A scenario file as written (per-unit, kA/s, Hz, µs). See
/// `launch-scripts/scenarios/*.toml` for documented examples.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Name put into every sample's `converter_id` (default `"bench"`).
    pub converter_id: Option<String>,
    /// Simulated time from the pre-fault equilibrium [s].
    pub duration_s: f64,
    /// Output sample rate [Hz] (default 10 kHz).
    pub output_rate_hz: Option<f64>,
    /// Preset name plus overrides: rating, grid, PLL gains, pre-fault
    /// operating point and the default fault (default preset `paper-table1`).
    #[serde(default)]
    pub system: Overrides,
    /// The faults, in time order.
    #[serde(default, rename = "fault")]
    pub faults: Vec<FaultFile>,
    /// Plant selection and its parameters (default: the reduced-order model).
    #[serde(default)]
    pub plant: PlantFile,
    /// Measurement noise and sampling jitter (default: none).
    pub noise: Option<NoiseFile>,
    /// Settled / lost-synchronism criteria.
    #[serde(default)]
    pub outcome: OutcomeFile,
}

/// One fault as written. Unset fields take the `[system]` settings' values.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultFile {
    /// Fault inception [s from the start of the run].
    pub inception_s: f64,
    /// Fault clearing [s from the start of the run].
    pub clearing_s: f64,
    /// Residual grid voltage behind the impedance during the fault [pu].
    pub residual_vg_pu: Option<f64>,
    /// Active current during the fault [pu].
    pub id_pu: Option<f64>,
    /// Reactive current during the fault [pu]; negative = capacitive support.
    pub iq_pu: Option<f64>,
    /// Grid-code reactive-current gain K: `i_q = −min(K·(1 − V_res), iq_max_pu)`.
    /// Exclusive with `iq_pu`.
    pub grid_code_k: Option<f64>,
    /// Limit of the grid-code reactive current [pu] (default 1).
    pub iq_max_pu: Option<f64>,
    /// Grid voltage after clearing [pu].
    pub post_vg_pu: Option<f64>,
    /// Target of the post-fault active-current ramp [pu].
    pub post_id_pu: Option<f64>,
    /// Reactive current after clearing [pu].
    pub post_iq_pu: Option<f64>,
    /// Post-fault active-current ramp rate [kA/s] (default: the first of `ramp_ka_per_s`).
    pub ramp_ka_per_s: Option<f64>,
    /// Rate of the reactive-current removal at clearing [kA/s]; unset = a step
    /// (the engine's convention).
    pub iq_removal_ka_per_s: Option<f64>,
    /// SCR after clearing (a line tripped); unset = the grid is unchanged.
    pub post_scr: Option<f64>,
    /// X/R after clearing (default: the pre-fault X/R).
    pub post_x_over_r: Option<f64>,
}

/// Which plant runs the scenario.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantKind {
    /// The engine's reduced-order model: ideal current control, PLL jumps at current steps.
    #[default]
    ReducedOrder,
    /// Averaged converter: dq current PI loops, grid R–L current, SRF-PLL.
    Averaged,
}

/// Integration method of the averaged plant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
///
/// Dormand–Prince is the default because it measured faster *and* more
/// accurate (`benches/plant.rs`): with the voltage feed-forward the fast
/// current modes are excited only at events, and between them the adaptive
/// step grows to milliseconds, while RK4 must keep ≤ 50 µs throughout.
/// RK4 stays for a fixed cost per sample.
pub enum SolverKind {
    /// Classic fixed-step RK4.
    Rk4,
    /// The adaptive Dormand–Prince 5(4) of [`crate::integration`] (the default).
    #[default]
    Dopri5,
}

/// The `[plant]` table. Only `kind` applies to the reduced-order plant.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantFile {
    #[serde(default)]
    pub kind: PlantKind,
    /// Closed-loop current-control bandwidth [Hz] (default 300 Hz).
    pub current_bandwidth_hz: Option<f64>,
    /// Converter-side filter inductance [pu] (default 0.1).
    pub filter_l_pu: Option<f64>,
    /// Filter X/R (default 30).
    pub filter_x_over_r: Option<f64>,
    /// Cut-off of a first-order low-pass on the PCC-voltage feed-forward [Hz];
    /// unset = ideal (unfiltered) feed-forward.
    pub voltage_feedforward_hz: Option<f64>,
    /// PLL frequency limiter |f_pll − f_g| ≤ limit [Hz], with anti-windup;
    /// unset = the `[system]`'s `pll_freq_limit_hz` (the engine's), or none.
    /// The reduced-order plant always has the engine's.
    pub pll_frequency_limit_hz: Option<f64>,
    /// Integration method (default `dopri5`).
    pub solver: Option<SolverKind>,
    /// Largest RK4 step [µs] (default 25 µs; only with `solver = "rk4"`).
    pub rk4_step_us: Option<f64>,
    /// Relative tolerance of `dopri5` (default 1e-9).
    pub dopri5_rtol: Option<f64>,
}

/// The `[noise]` table: Gaussian, seeded, reproducible.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseFile {
    pub seed: u64,
    /// Standard deviation of the v_d, v_q measurement noise [pu].
    #[serde(default)]
    pub voltage_std_pu: f64,
    /// Standard deviation of the i_d, i_q measurement noise [pu].
    #[serde(default)]
    pub current_std_pu: f64,
    /// Standard deviation of the sampling instant [µs] (clipped to ±45 % of the period).
    #[serde(default)]
    pub jitter_std_us: f64,
}

/// The `[outcome]` table: when a run counts as settled.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutcomeFile {
    /// Band around the post-fault stable equilibrium (mod 2π) [rad] (default 0.02).
    pub delta_band_rad: Option<f64>,
    /// Band on the PLL frequency deviation [rad/s] (default 0.5).
    pub omega_band_rad_s: Option<f64>,
    /// The state must stay in both bands this long to count as settled [s] (default 0.3,
    /// about one PLL oscillation period).
    pub min_hold_s: Option<f64>,
}

// ---------------------------------------------------------------------------
// SI form
// ---------------------------------------------------------------------------

/// A validated scenario in SI (V and A peak, Ω, H, s, rad/s).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub converter_id: String,
    /// Converter, PLL gains and the pre-fault grid.
    pub system: SystemParams,
    /// Pre-fault grid voltage and currents (the run starts at their stable equilibrium).
    pub pre_fault: OperatingPoint,
    pub faults: Vec<Fault>,
    /// Settling time the engine allows after the ramp [s] (from the settings).
    pub settle_s: f64,
    /// The engine's target set `V ≤ c` (from the settings): its level and
    /// the `Q` of its Lyapunov function, so that the truth says
    /// "time-limited stable" exactly as the engine means it.
    pub level: crate::model::Level,
    pub q: [[f64; 2]; 2],
    /// Simulated time [s].
    pub duration_s: f64,
    /// Output sample rate [Hz].
    pub output_rate_hz: f64,
    pub plant: PlantConfig,
    pub noise: Option<Noise>,
    pub outcome: OutcomeCriteria,
}

/// One fault and what follows it, SI.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    /// [s from the start of the run]
    pub inception_s: f64,
    /// [s from the start of the run]
    pub clearing_s: f64,
    /// Residual grid voltage and the fault currents.
    pub during: OperatingPoint,
    /// After clearing: grid voltage, `i_d_a` is the ramp target, `i_q_a` the reactive current.
    pub post: OperatingPoint,
    /// Active-current ramp from `during.i_d_a` to `post.i_d_a` [A/s].
    pub ramp_a_per_s: f64,
    /// Reactive-current removal rate [A/s]; `None` = a step at clearing.
    pub iq_removal_a_per_s: Option<f64>,
    /// Grid after clearing (a line tripped); `None` = unchanged.
    pub post_grid: Option<GridParams>,
}

/// The plant and its parameters, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantConfig {
    ReducedOrder,
    Averaged(AveragedConfig),
}

/// Averaged converter model parameters, SI.
///
/// Default current-loop bandwidth 300 Hz: a 12 MVA / 690 V converter bank
/// switches at about 2.5–3 kHz; with double-update sampling (~5 kHz) the
/// 1.5-sample computation + PWM delay costs `360°·f_c·1.5/f_s` of phase, so
/// a first-order (IMC) loop keeps ≈ 60° margin only up to ~300 Hz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AveragedConfig {
    /// Closed-loop current bandwidth α [rad/s]; the PI is `k_p = α L_f`, `k_i = α R_f`.
    pub current_bandwidth_rad_s: f64,
    /// Converter-side filter inductance [H].
    pub filter_l_h: f64,
    /// Filter resistance [Ω].
    pub filter_r_ohm: f64,
    /// Low-pass cut-off of the PCC-voltage feed-forward [rad/s]; `None` = ideal.
    pub voltage_feedforward_rad_s: Option<f64>,
    /// PLL frequency-deviation limit [rad/s]; `None` = no limiter.
    pub pll_frequency_limit_rad_s: Option<f64>,
    pub solver: Solver,
}

/// Integration method and its one parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solver {
    /// Fixed-step RK4; steps are at most `max_step_s` and end exactly at events.
    Rk4 { max_step_s: f64 },
    /// Adaptive Dormand–Prince 5(4).
    Dopri5 { rtol: f64 },
}

/// Measurement noise and sampling jitter, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub seed: u64,
    /// [V peak]
    pub voltage_std_v: f64,
    /// [A peak]
    pub current_std_a: f64,
    /// [s]
    pub jitter_std_s: f64,
}

/// Settled when `|δ − δ_s mod 2π| < delta_band_rad` and `|ω| < omega_band_rad_s`
/// from some instant to the end of the fault's window, for at least `min_hold_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutcomeCriteria {
    pub delta_band_rad: f64,
    pub omega_band_rad_s: f64,
    pub min_hold_s: f64,
}

impl Default for OutcomeCriteria {
    fn default() -> Self {
        OutcomeCriteria {
            delta_band_rad: 0.02,
            omega_band_rad_s: 0.5,
            min_hold_s: 0.3,
        }
    }
}

impl ScenarioFile {
    /// Parse TOML text; `origin` names it in errors (a path or "<string>").
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, BenchError> {
        toml::from_str(text).map_err(|e| BenchError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })
    }

    /// Convert to SI and check it: one [`BenchError`] naming the first problem.
    pub fn resolve(&self) -> Result<Scenario, BenchError> {
        let settings = Settings::resolve("paper-table1", Some(&self.system), &Overrides::default())
            .map_err(BenchError::from)?;
        let system = settings.system();
        let base = system.base;
        let (vb, ib) = (base.voltage_peak_v, base.current_peak_a);
        let mut faults = Vec::with_capacity(self.faults.len());
        for (k, f) in self.faults.iter().enumerate() {
            let name = |field: &str| format!("fault[{k}].{field}");
            let residual = f.residual_vg_pu.unwrap_or(settings.fault_vg_pu);
            let iq = match (f.iq_pu, f.grid_code_k) {
                (Some(_), Some(_)) => {
                    return Err(BenchError::Invalid(format!(
                        "{} and {} are exclusive: give the fault current or the grid-code gain",
                        name("iq_pu"),
                        name("grid_code_k")
                    )))
                }
                (Some(iq), None) => iq,
                (None, Some(kg)) => {
                    positive(&name("grid_code_k"), kg)?;
                    let max = f.iq_max_pu.unwrap_or(1.0);
                    positive(&name("iq_max_pu"), max)?;
                    -(kg * (1.0 - residual)).clamp(0.0, max)
                }
                (None, None) => settings.fault_iq_pu,
            };
            if f.iq_max_pu.is_some() && f.grid_code_k.is_none() {
                return Err(BenchError::Invalid(format!(
                    "{} only applies with {}",
                    name("iq_max_pu"),
                    name("grid_code_k")
                )));
            }
            let id = f.id_pu.unwrap_or(settings.fault_id_pu);
            let post_vg = f.post_vg_pu.unwrap_or(settings.post_vg_pu);
            let post_id = f.post_id_pu.unwrap_or(settings.post_id_pu);
            let post_iq = f.post_iq_pu.unwrap_or(settings.post_iq_pu);
            let ramp = f.ramp_ka_per_s.unwrap_or(settings.ramp_ka_per_s[0]);
            non_negative(&name("residual_vg_pu"), residual)?;
            positive(&name("post_vg_pu"), post_vg)?;
            for (field, v) in [
                ("id_pu", id),
                ("iq_pu", iq),
                ("post_id_pu", post_id),
                ("post_iq_pu", post_iq),
            ] {
                per_unit_current(&name(field), v)?;
            }
            positive(&name("ramp_ka_per_s"), ramp)?;
            if let Some(r) = f.iq_removal_ka_per_s {
                positive(&name("iq_removal_ka_per_s"), r)?;
            }
            if f.post_x_over_r.is_some() && f.post_scr.is_none() {
                return Err(BenchError::Invalid(format!(
                    "{} needs {} (the weaker grid's SCR)",
                    name("post_x_over_r"),
                    name("post_scr")
                )));
            }
            let post_grid = match f.post_scr {
                None => None,
                Some(scr) => {
                    positive(&name("post_scr"), scr)?;
                    let xr = f.post_x_over_r.unwrap_or(settings.x_over_r);
                    positive(&name("post_x_over_r"), xr)?;
                    Some(grid_from_scr(&system.grid, base.impedance_ohm, scr, xr))
                }
            };
            faults.push(Fault {
                inception_s: f.inception_s,
                clearing_s: f.clearing_s,
                during: OperatingPoint {
                    v_g_v: residual * vb,
                    i_d_a: id * ib,
                    i_q_a: iq * ib,
                },
                post: OperatingPoint {
                    v_g_v: post_vg * vb,
                    i_d_a: post_id * ib,
                    i_q_a: post_iq * ib,
                },
                ramp_a_per_s: ramp * 1e3,
                iq_removal_a_per_s: f.iq_removal_ka_per_s.map(|r| r * 1e3),
                post_grid,
            });
        }
        let plant = self.plant.resolve(&system)?;
        let noise = match &self.noise {
            None => None,
            Some(n) => {
                non_negative("noise.voltage_std_pu", n.voltage_std_pu)?;
                non_negative("noise.current_std_pu", n.current_std_pu)?;
                non_negative("noise.jitter_std_us", n.jitter_std_us)?;
                Some(Noise {
                    seed: n.seed,
                    voltage_std_v: n.voltage_std_pu * vb,
                    current_std_a: n.current_std_pu * ib,
                    jitter_std_s: n.jitter_std_us * 1e-6,
                })
            }
        };
        let d = OutcomeCriteria::default();
        let outcome = OutcomeCriteria {
            delta_band_rad: self.outcome.delta_band_rad.unwrap_or(d.delta_band_rad),
            omega_band_rad_s: self.outcome.omega_band_rad_s.unwrap_or(d.omega_band_rad_s),
            min_hold_s: self.outcome.min_hold_s.unwrap_or(d.min_hold_s),
        };
        let sc = Scenario {
            converter_id: self
                .converter_id
                .clone()
                .unwrap_or_else(|| "bench".to_string()),
            system,
            pre_fault: settings.scenario().pre_fault,
            faults,
            settle_s: settings.settle_s,
            level: settings.level,
            q: settings.q,
            duration_s: self.duration_s,
            output_rate_hz: self.output_rate_hz.unwrap_or(DEFAULT_OUTPUT_RATE_HZ),
            plant,
            noise,
            outcome,
        };
        sc.validate()?;
        Ok(sc)
    }
}

impl PlantFile {
    fn resolve(&self, system: &SystemParams) -> Result<PlantConfig, BenchError> {
        match self.kind {
            PlantKind::ReducedOrder => {
                let set = [
                    ("current_bandwidth_hz", self.current_bandwidth_hz.is_some()),
                    ("filter_l_pu", self.filter_l_pu.is_some()),
                    ("filter_x_over_r", self.filter_x_over_r.is_some()),
                    (
                        "voltage_feedforward_hz",
                        self.voltage_feedforward_hz.is_some(),
                    ),
                    (
                        "pll_frequency_limit_hz",
                        self.pll_frequency_limit_hz.is_some(),
                    ),
                    ("solver", self.solver.is_some()),
                    ("rk4_step_us", self.rk4_step_us.is_some()),
                    ("dopri5_rtol", self.dopri5_rtol.is_some()),
                ];
                if let Some((field, _)) = set.iter().find(|(_, s)| *s) {
                    return Err(BenchError::Invalid(format!(
                        "plant.{field} only applies to kind = \"averaged\" \
                         (the reduced-order plant is exactly the engine's model; \
                         its PLL frequency limiter is [system] pll_freq_limit_hz)"
                    )));
                }
                Ok(PlantConfig::ReducedOrder)
            }
            PlantKind::Averaged => {
                let zb = system.base.impedance_ohm;
                let w = system.base.omega_rad_s;
                let bw = self
                    .current_bandwidth_hz
                    .unwrap_or(DEFAULT_CURRENT_BANDWIDTH_HZ);
                let lf = self.filter_l_pu.unwrap_or(DEFAULT_FILTER_L_PU);
                let xr = self.filter_x_over_r.unwrap_or(DEFAULT_FILTER_X_OVER_R);
                positive("plant.current_bandwidth_hz", bw)?;
                positive("plant.filter_l_pu", lf)?;
                positive("plant.filter_x_over_r", xr)?;
                if let Some(f) = self.voltage_feedforward_hz {
                    positive("plant.voltage_feedforward_hz", f)?;
                }
                if let Some(f) = self.pll_frequency_limit_hz {
                    positive("plant.pll_frequency_limit_hz", f)?;
                }
                let solver = match self.solver.unwrap_or_default() {
                    SolverKind::Rk4 => {
                        if self.dopri5_rtol.is_some() {
                            return Err(BenchError::Invalid(
                                "plant.dopri5_rtol only applies to solver = \"dopri5\"".into(),
                            ));
                        }
                        let h = self
                            .rk4_step_us
                            .map(|us| us * 1e-6)
                            .unwrap_or(DEFAULT_RK4_STEP_S);
                        positive("plant.rk4_step_us", h)?;
                        Solver::Rk4 { max_step_s: h }
                    }
                    SolverKind::Dopri5 => {
                        if self.rk4_step_us.is_some() {
                            return Err(BenchError::Invalid(
                                "plant.rk4_step_us only applies to solver = \"rk4\"".into(),
                            ));
                        }
                        let rtol = self.dopri5_rtol.unwrap_or(1e-9);
                        if !(rtol.is_finite() && rtol > 0.0 && rtol < 1e-2) {
                            return Err(BenchError::Invalid(format!(
                                "plant.dopri5_rtol must be in (0, 0.01), got {rtol}"
                            )));
                        }
                        Solver::Dopri5 { rtol }
                    }
                };
                let l = lf * zb / w;
                Ok(PlantConfig::Averaged(AveragedConfig {
                    current_bandwidth_rad_s: 2.0 * PI * bw,
                    filter_l_h: l,
                    filter_r_ohm: lf * zb / xr,
                    voltage_feedforward_rad_s: self.voltage_feedforward_hz.map(|f| 2.0 * PI * f),
                    // The plant's own limiter, else the engine's (`[system]`).
                    pll_frequency_limit_rad_s: self
                        .pll_frequency_limit_hz
                        .map(|f| 2.0 * PI * f)
                        .or(system.pll.freq_limit_rad_s),
                    solver,
                }))
            }
        }
    }
}

impl Scenario {
    /// Read, parse, convert and validate a scenario file.
    pub fn from_toml_file(path: &Path) -> Result<Scenario, BenchError> {
        let text = std::fs::read_to_string(path).map_err(|e| BenchError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        ScenarioFile::from_toml_str(&text, &path.display().to_string())?.resolve()
    }

    /// Parse, convert and validate scenario TOML text.
    pub fn from_toml_str(text: &str) -> Result<Scenario, BenchError> {
        ScenarioFile::from_toml_str(text, "<string>")?.resolve()
    }

    /// Sampling period of the output [s].
    pub fn output_period_s(&self) -> f64 {
        1.0 / self.output_rate_hz
    }

    /// The grid in force after fault `k` is cleared (the pre-fault grid if no
    /// fault before or at `k` tripped a line).
    pub fn grid_after(&self, k: usize) -> GridParams {
        self.faults[..=k.min(self.faults.len().saturating_sub(1))]
            .iter()
            .rev()
            .find_map(|f| f.post_grid)
            .unwrap_or(self.system.grid)
    }

    /// Check timing, rates and that every steady state the run needs exists.
    /// [`super::run`] calls this, so edited scenarios are checked too.
    pub fn validate(&self) -> Result<(), BenchError> {
        positive("duration_s", self.duration_s)?;
        if self.duration_s > 1e5 {
            return Err(BenchError::Invalid(format!(
                "duration_s = {} s is longer than a bench run (1e5 s)",
                self.duration_s
            )));
        }
        positive("output_rate_hz", self.output_rate_hz)?;
        if self.output_rate_hz > 1e6 {
            return Err(BenchError::Invalid(format!(
                "output_rate_hz = {} is above 1 MHz",
                self.output_rate_hz
            )));
        }
        let mut prev_clear: Option<f64> = None;
        for (k, f) in self.faults.iter().enumerate() {
            if !(f.inception_s.is_finite() && f.inception_s >= 0.0) {
                return Err(BenchError::Invalid(format!(
                    "fault[{k}].inception_s must be ≥ 0, got {}",
                    f.inception_s
                )));
            }
            if !(f.clearing_s.is_finite() && f.clearing_s > f.inception_s) {
                return Err(BenchError::Invalid(format!(
                    "fault[{k}] clears at {} s, not after its inception at {} s",
                    f.clearing_s, f.inception_s
                )));
            }
            if let Some(pc) = prev_clear {
                if f.inception_s <= pc {
                    return Err(BenchError::Invalid(format!(
                        "fault[{k}] starts at {} s, before fault[{}] clears at {pc} s: faults overlap",
                        f.inception_s,
                        k - 1
                    )));
                }
            }
            if !(f.ramp_a_per_s.is_finite() && f.ramp_a_per_s > 0.0) {
                return Err(BenchError::Invalid(format!(
                    "fault[{k}] ramp rate must be positive, got {} A/s",
                    f.ramp_a_per_s
                )));
            }
            if let Some(r) = f.iq_removal_a_per_s {
                if !(r.is_finite() && r > 0.0) {
                    return Err(BenchError::Invalid(format!(
                        "fault[{k}] reactive-current removal rate must be positive, got {r} A/s"
                    )));
                }
            }
            prev_clear = Some(f.clearing_s);
        }
        if let Some(pc) = prev_clear {
            if self.duration_s <= pc {
                return Err(BenchError::Invalid(format!(
                    "duration_s = {} s ends before the last fault clears at {pc} s",
                    self.duration_s
                )));
            }
        }
        self.check_equilibria()?;
        self.check_plant()?;
        if let Some(n) = &self.noise {
            for (name, v) in [
                ("noise voltage std", n.voltage_std_v),
                ("noise current std", n.current_std_a),
                ("noise jitter std", n.jitter_std_s),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(BenchError::Invalid(format!("{name} must be ≥ 0, got {v}")));
                }
            }
        }
        let o = &self.outcome;
        positive("outcome.delta_band_rad", o.delta_band_rad)?;
        positive("outcome.omega_band_rad_s", o.omega_band_rad_s)?;
        non_negative("outcome.min_hold_s", o.min_hold_s)?;
        Ok(())
    }

    fn check_equilibria(&self) -> Result<(), BenchError> {
        let model = |g: &GridParams| PllModel {
            r_ohm: g.r_ohm,
            l_h: g.l_h,
            ..PllModel::new(&self.system)
        };
        let pre = model(&self.system.grid);
        pre.equilibria(&self.pre_fault.into())
            .map_err(|e| BenchError::NoEquilibrium(format!("pre-fault: {e}")))?;
        let mut grid = self.system.grid;
        for (k, f) in self.faults.iter().enumerate() {
            let during = model(&grid);
            if during.inertia(f.during.i_d_a) <= 0.0 {
                return Err(BenchError::NoEquilibrium(format!(
                    "fault[{k}]: 1 − k_p·L·i_d ≤ 0 at i_d = {:.1} A",
                    f.during.i_d_a
                )));
            }
            grid = f.post_grid.unwrap_or(grid);
            let post = model(&grid);
            if post.inertia(f.during.i_d_a) <= 0.0 {
                return Err(BenchError::NoEquilibrium(format!(
                    "after fault[{k}]: 1 − k_p·L·i_d ≤ 0 at i_d = {:.1} A",
                    f.during.i_d_a
                )));
            }
            post.equilibria(&f.post.into())
                .map_err(|e| BenchError::NoEquilibrium(format!("after fault[{k}]: {e}")))?;
        }
        Ok(())
    }

    fn check_plant(&self) -> Result<(), BenchError> {
        let PlantConfig::Averaged(a) = &self.plant else {
            return Ok(());
        };
        positive("current bandwidth", a.current_bandwidth_rad_s)?;
        positive("filter inductance", a.filter_l_h)?;
        non_negative("filter resistance", a.filter_r_ohm)?;
        if let Some(w) = a.voltage_feedforward_rad_s {
            positive("feed-forward cut-off", w)?;
        }
        if let Some(w) = a.pll_frequency_limit_rad_s {
            positive("PLL frequency limit", w)?;
        }
        match a.solver {
            Solver::Rk4 { max_step_s } => {
                positive("RK4 step", max_step_s)?;
                // RK4 is stable for |hλ| < 2.78; keep well inside so it is also accurate.
                let fastest = a
                    .current_bandwidth_rad_s
                    .max(a.voltage_feedforward_rad_s.unwrap_or(0.0));
                if max_step_s * fastest > 0.5 {
                    return Err(BenchError::Invalid(format!(
                        "RK4 step {:.1} µs is too long for a {:.0} rad/s loop: \
                         keep step × bandwidth ≤ 0.5 (step ≤ {:.1} µs)",
                        max_step_s * 1e6,
                        fastest,
                        0.5 / fastest * 1e6
                    )));
                }
            }
            Solver::Dopri5 { rtol } => {
                if !(rtol.is_finite() && rtol > 0.0 && rtol < 1e-2) {
                    return Err(BenchError::Invalid(format!(
                        "dopri5 rtol must be in (0, 0.01), got {rtol}"
                    )));
                }
            }
        }
        Ok(())
    }
}

/// The grid of a given SCR and X/R on the same base (as [`Settings::system`] does).
fn grid_from_scr(pre: &GridParams, z_base_ohm: f64, scr: f64, x_over_r: f64) -> GridParams {
    let z = z_base_ohm / scr;
    let r = z / (1.0 + x_over_r * x_over_r).sqrt();
    GridParams {
        r_ohm: r,
        l_h: r * x_over_r / pre.omega_rad_s,
        ..*pre
    }
}

fn positive(name: &str, v: f64) -> Result<(), BenchError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(BenchError::Invalid(format!(
            "{name} must be a positive number, got {v}"
        )))
    }
}

fn non_negative(name: &str, v: f64) -> Result<(), BenchError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(BenchError::Invalid(format!("{name} must be ≥ 0, got {v}")))
    }
}

fn per_unit_current(name: &str, v: f64) -> Result<(), BenchError> {
    if v.is_finite() && v.abs() <= 10.0 {
        Ok(())
    } else {
        Err(BenchError::Invalid(format!(
            "{name} must be a number within ±10 pu, got {v}"
        )))
    }
}

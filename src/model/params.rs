//! Parameters and scenarios.
//!
//! Everything the engine computes with is SI: volts and amperes *peak*
//! (amplitude-invariant dq), ohms, henries, seconds, radians. Per-unit values
//! exist only at the edges (command-line flags, config files, presets) and
//! are converted once, by [`Settings::system`] and [`Settings::scenario`].

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::Error;

/// Per-unit base of the converter, derived from its rating.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PerUnitBase {
    /// Base voltage: grid line-neutral peak [V].
    pub voltage_peak_v: f64,
    /// Base current: `S_b / (1.5 V_b)`, peak [A].
    pub current_peak_a: f64,
    /// Base impedance `V_b / I_b` [Ω].
    pub impedance_ohm: f64,
    /// Nominal grid angular frequency [rad/s].
    pub omega_rad_s: f64,
}

/// The grid seen from the converter terminals, in SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridParams {
    /// Grid resistance [Ω].
    pub r_ohm: f64,
    /// Grid inductance [H].
    pub l_h: f64,
    /// Nominal grid angular frequency ω_g [rad/s].
    pub omega_rad_s: f64,
    /// Nominal grid voltage, line-neutral peak [V].
    pub v_nominal_v: f64,
}

/// SRF-PLL PI gains on the q-axis voltage, in SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PllGains {
    /// Proportional gain [rad/s per V].
    pub kp: f64,
    /// Integral gain [rad/s² per V].
    pub ki: f64,
    /// Limit of the PLL frequency deviation |ω| [rad/s], with back-calculation
    /// anti-windup (see [`crate::model::pll`]); `None` = unlimited.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub freq_limit_rad_s: Option<f64>,
}

/// Converter + grid, in SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SystemParams {
    pub grid: GridParams,
    pub pll: PllGains,
    pub base: PerUnitBase,
}

/// Grid voltage and dq currents held over one phase of a scenario, in SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OperatingPoint {
    /// Grid voltage magnitude behind the impedance, line-neutral peak [V].
    pub v_g_v: f64,
    /// Active current [A, peak].
    pub i_d_a: f64,
    /// Reactive current [A, peak] (negative = capacitive support, as in the paper's fault).
    pub i_q_a: f64,
}

/// The Lyapunov level `c` of the initial set `V ≤ c`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Level {
    /// A given level (the paper uses 0.001).
    Given(f64),
    /// The largest level on whose sublevel set V̇ < 0 holds for the nonlinear
    /// post-fault system, found numerically (see [`crate::lyapunov::auto_level`]).
    #[serde(with = "auto_tag")]
    Auto,
}

mod auto_tag {
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str("auto")
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<(), D::Error> {
        let s = String::deserialize(d)?;
        if s == "auto" {
            Ok(())
        } else {
            Err(serde::de::Error::custom(
                "level must be a number or \"auto\"",
            ))
        }
    }
}

impl std::str::FromStr for Level {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Level::Auto);
        }
        let c: f64 = s
            .parse()
            .map_err(|_| format!("level must be a positive number or 'auto', got '{s}'"))?;
        if c.is_finite() && c > 0.0 {
            Ok(Level::Given(c))
        } else {
            Err(format!(
                "level must be a positive number or 'auto', got '{s}'"
            ))
        }
    }
}

/// A fault scenario, in SI: what the TLRoA table and the assessment need.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// Before the fault (the converter sits at its stable equilibrium).
    pub pre_fault: OperatingPoint,
    /// During the fault: residual grid voltage and the fault currents.
    pub fault: OperatingPoint,
    /// After clearing: `i_d_a` is the ramp *target*; the ramp starts from `fault.i_d_a`.
    pub post_fault: OperatingPoint,
    /// Post-fault active-current ramp rates [A/s], one TLRoA each.
    pub ramp_rates_a_per_s: Vec<f64>,
    /// Time allowed to settle after the ramp ends [s].
    pub settle_s: f64,
    /// Lyapunov level of the initial set.
    pub level: Level,
    /// The `Q` of `PA + AᵀP + Q = 0`, in (δ − δ_s [rad], ω [rad/s]) coordinates.
    pub q: [[f64; 2]; 2],
    /// Clearing-time horizon of the assessment [s since fault inception].
    pub horizon_s: f64,
    /// Boundary tolerance: every TLRoA polygon segment is shorter than this
    /// in the metric `sqrt(Δδ² + (Δω / omega_scale)²)` [rad].
    pub boundary_tol: f64,
    /// Frequency scale of that metric [rad/s].
    pub omega_scale_rad_s: f64,
}

/// User-facing settings: per-unit and engineering units, as presets, config
/// files and flags spell them. Converted to SI by [`Settings::system`] and
/// [`Settings::scenario`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    pub rated_mva: f64,
    pub grid_kv_ll: f64,
    pub freq_hz: f64,
    pub scr: f64,
    pub x_over_r: f64,
    /// [rad/s per V]
    pub kp: f64,
    /// [rad/s² per V]
    pub ki: f64,
    pub pre_vg_pu: f64,
    pub pre_id_pu: f64,
    pub pre_iq_pu: f64,
    pub fault_vg_pu: f64,
    pub fault_id_pu: f64,
    pub fault_iq_pu: f64,
    pub post_vg_pu: f64,
    pub post_id_pu: f64,
    pub post_iq_pu: f64,
    pub ramp_ka_per_s: Vec<f64>,
    pub settle_s: f64,
    pub level: Level,
    pub q: [[f64; 2]; 2],
    pub horizon_s: f64,
    pub boundary_tol: f64,
    pub omega_scale_rad_s: f64,
    /// PLL frequency limiter |f_pll − f_g| ≤ this [Hz], with back-calculation
    /// anti-windup; absent = unlimited (and the settings hash is unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pll_freq_limit_hz: Option<f64>,
}

/// Optional overrides of [`Settings`]: the fields of a `--config FILE.toml`,
/// and (in the binary) the parameter flags. Unset fields keep their value.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    pub preset: Option<String>,
    pub rated_mva: Option<f64>,
    pub grid_kv_ll: Option<f64>,
    pub freq_hz: Option<f64>,
    pub scr: Option<f64>,
    pub x_over_r: Option<f64>,
    pub kp: Option<f64>,
    pub ki: Option<f64>,
    pub pre_vg_pu: Option<f64>,
    pub pre_id_pu: Option<f64>,
    pub pre_iq_pu: Option<f64>,
    pub fault_vg_pu: Option<f64>,
    pub fault_id_pu: Option<f64>,
    pub fault_iq_pu: Option<f64>,
    pub post_vg_pu: Option<f64>,
    pub post_id_pu: Option<f64>,
    pub post_iq_pu: Option<f64>,
    pub ramp_ka_per_s: Option<Vec<f64>>,
    pub settle_s: Option<f64>,
    pub level: Option<Level>,
    pub q: Option<[[f64; 2]; 2]>,
    pub horizon_s: Option<f64>,
    pub boundary_tol: Option<f64>,
    pub omega_scale_rad_s: Option<f64>,
    pub pll_freq_limit_hz: Option<f64>,
}

/// The SCR that reproduces the paper's eq. (19) Lyapunov coefficients
/// (a = 49.66, b = 0.0026, c = 0.129) with everything else as Table I.
/// Found by solving for a = 49.66; the paper does not say why it differs.
pub const PAPER_EQ19_SCR: f64 = 1.1097;

/// Names of the built-in presets.
pub const PRESETS: &[&str] = &["paper-table1", "paper-eq19"];

/// The fields that [`Settings`] and [`Overrides`] share by name (the
/// overrides' `Option`s replace the settings' values), listed once for
/// [`Settings::apply`] and [`Overrides::then`]. (`pll_freq_limit_hz` is
/// an `Option` on both sides; `preset` is an override's alone.)
macro_rules! settings_fields {
    ($m:ident) => {
        $m!(
            rated_mva,
            grid_kv_ll,
            freq_hz,
            scr,
            x_over_r,
            kp,
            ki,
            pre_vg_pu,
            pre_id_pu,
            pre_iq_pu,
            fault_vg_pu,
            fault_id_pu,
            fault_iq_pu,
            post_vg_pu,
            post_id_pu,
            post_iq_pu,
            ramp_ka_per_s,
            settle_s,
            level,
            q,
            horizon_s,
            boundary_tol,
            omega_scale_rad_s
        )
    };
}

impl Settings {
    /// A built-in preset by name.
    pub fn preset(name: &str) -> Result<Settings, Error> {
        let table1 = Settings {
            rated_mva: 12.0,
            grid_kv_ll: 0.69,
            freq_hz: 50.0,
            scr: 1.2,
            x_over_r: 18.6,
            kp: 0.025,
            ki: 1.5,
            pre_vg_pu: 1.0,
            pre_id_pu: 1.0,
            pre_iq_pu: 0.0,
            fault_vg_pu: 0.0,
            fault_id_pu: 0.01,
            fault_iq_pu: -1.0,
            post_vg_pu: 1.0,
            post_id_pu: 1.0,
            post_iq_pu: 0.0,
            ramp_ka_per_s: vec![28.4, 42.6],
            settle_s: 2.25,
            level: Level::Given(0.001),
            q: [[1.0, 0.0], [0.0, 1.0]],
            horizon_s: 1.0,
            boundary_tol: 0.02,
            omega_scale_rad_s: 20.0,
            pll_freq_limit_hz: None,
        };
        match name {
            "paper-table1" => Ok(table1),
            "paper-eq19" => Ok(Settings {
                scr: PAPER_EQ19_SCR,
                ..table1
            }),
            other => Err(Error::Config(format!(
                "unknown preset '{other}' (known: {})",
                PRESETS.join(", ")
            ))),
        }
    }

    /// Apply overrides: every field that is set replaces the current value.
    pub fn apply(&mut self, o: &Overrides) {
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = &o.$f { self.$f = v.clone(); } )* };
        }
        settings_fields!(set);
        if o.pll_freq_limit_hz.is_some() {
            self.pll_freq_limit_hz = o.pll_freq_limit_hz;
        }
    }

    /// Preset, then config file, then flags: each layer overrides the one before.
    pub fn resolve(
        default_preset: &str,
        config: Option<&Overrides>,
        flags: &Overrides,
    ) -> Result<Settings, Error> {
        let name = flags
            .preset
            .as_deref()
            .or(config.and_then(|c| c.preset.as_deref()))
            .unwrap_or(default_preset);
        let mut s = Settings::preset(name)?;
        if let Some(c) = config {
            s.apply(c);
        }
        s.apply(flags);
        s.validate()?;
        Ok(s)
    }

    /// Reject values no physical converter has, with a message that names the field.
    pub fn validate(&self) -> Result<(), Error> {
        let positive = [
            ("rated_mva", self.rated_mva),
            ("grid_kv_ll", self.grid_kv_ll),
            ("freq_hz", self.freq_hz),
            ("scr", self.scr),
            ("x_over_r", self.x_over_r),
            ("kp", self.kp),
            ("ki", self.ki),
            ("pre_vg_pu", self.pre_vg_pu),
            ("post_vg_pu", self.post_vg_pu),
            ("settle_s", self.settle_s),
            ("horizon_s", self.horizon_s),
            ("boundary_tol", self.boundary_tol),
            ("omega_scale_rad_s", self.omega_scale_rad_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Config(format!(
                    "{name} must be a positive number, got {v}"
                )));
            }
        }
        let finite = [
            ("pre_id_pu", self.pre_id_pu),
            ("pre_iq_pu", self.pre_iq_pu),
            ("fault_vg_pu", self.fault_vg_pu),
            ("fault_id_pu", self.fault_id_pu),
            ("fault_iq_pu", self.fault_iq_pu),
            ("post_id_pu", self.post_id_pu),
            ("post_iq_pu", self.post_iq_pu),
        ];
        for (name, v) in finite {
            if !v.is_finite() || v.abs() > 10.0 {
                return Err(Error::Config(format!(
                    "{name} must be a number within ±10 pu, got {v}"
                )));
            }
        }
        if self.fault_vg_pu < 0.0 {
            return Err(Error::Config(format!(
                "fault_vg_pu must be ≥ 0, got {}",
                self.fault_vg_pu
            )));
        }
        if self.ramp_ka_per_s.is_empty() {
            return Err(Error::Config("at least one ramp rate is needed".into()));
        }
        for &r in &self.ramp_ka_per_s {
            if !(r.is_finite() && r > 0.0) {
                return Err(Error::Config(format!(
                    "ramp rates must be positive (kA/s), got {r}"
                )));
            }
        }
        if let Level::Given(c) = self.level {
            if !(c.is_finite() && c > 0.0) {
                return Err(Error::Config(format!("level must be positive, got {c}")));
            }
        }
        if let Some(f) = self.pll_freq_limit_hz {
            if !(f.is_finite() && f > 0.0) {
                return Err(Error::Config(format!(
                    "pll_freq_limit_hz must be a positive number of Hz, got {f}"
                )));
            }
        }
        let q = self.q;
        let q_ok = q[0][0] > 0.0
            && q[0][0] * q[1][1] - q[0][1] * q[1][0] > 0.0
            && (q[0][1] - q[1][0]).abs() < 1e-12;
        if !q_ok {
            return Err(Error::Config(format!(
                "Q must be symmetric positive definite, got {q:?}"
            )));
        }
        Ok(())
    }

    /// The per-unit base of this rating.
    pub fn base(&self) -> PerUnitBase {
        let v = self.grid_kv_ll * 1e3 * (2.0f64 / 3.0).sqrt();
        let i = self.rated_mva * 1e6 / (1.5 * v);
        PerUnitBase {
            voltage_peak_v: v,
            current_peak_a: i,
            impedance_ohm: v / i,
            omega_rad_s: 2.0 * PI * self.freq_hz,
        }
    }

    /// Converter and grid in SI.
    pub fn system(&self) -> SystemParams {
        let base = self.base();
        let z = base.impedance_ohm / self.scr;
        let r = z / (1.0 + self.x_over_r * self.x_over_r).sqrt();
        let x = r * self.x_over_r;
        SystemParams {
            grid: GridParams {
                r_ohm: r,
                l_h: x / base.omega_rad_s,
                omega_rad_s: base.omega_rad_s,
                v_nominal_v: base.voltage_peak_v,
            },
            pll: PllGains {
                kp: self.kp,
                ki: self.ki,
                freq_limit_rad_s: self.pll_freq_limit_hz.map(|f| 2.0 * PI * f),
            },
            base,
        }
    }

    /// The fault scenario in SI.
    pub fn scenario(&self) -> Scenario {
        let b = self.base();
        let op = |vg: f64, id: f64, iq: f64| OperatingPoint {
            v_g_v: vg * b.voltage_peak_v,
            i_d_a: id * b.current_peak_a,
            i_q_a: iq * b.current_peak_a,
        };
        Scenario {
            pre_fault: op(self.pre_vg_pu, self.pre_id_pu, self.pre_iq_pu),
            fault: op(self.fault_vg_pu, self.fault_id_pu, self.fault_iq_pu),
            post_fault: op(self.post_vg_pu, self.post_id_pu, self.post_iq_pu),
            ramp_rates_a_per_s: self.ramp_ka_per_s.iter().map(|r| r * 1e3).collect(),
            settle_s: self.settle_s,
            level: self.level,
            q: self.q,
            horizon_s: self.horizon_s,
            boundary_tol: self.boundary_tol,
            omega_scale_rad_s: self.omega_scale_rad_s,
        }
    }
}

impl Overrides {
    /// These overrides with `later`'s set fields on top.
    pub fn then(&self, later: &Overrides) -> Overrides {
        let mut o = self.clone();
        macro_rules! set {
            ($($f:ident),*) => { $( if later.$f.is_some() { o.$f = later.$f.clone(); } )* };
        }
        set!(preset, pll_freq_limit_hz);
        settings_fields!(set);
        o
    }

    /// Read a `--config FILE.toml`.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Overrides, Error> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("cannot read {}: {e}", path.display())))?;
        toml::from_str(&text).map_err(|e| Error::Config(format!("{}: {e}", path.display())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_base_and_impedance_match_model_notes() {
        let s = Settings::preset("paper-table1").unwrap();
        let sys = s.system();
        assert!((sys.base.voltage_peak_v - 563.38).abs() < 0.01);
        assert!((sys.base.current_peak_a - 14_200.0).abs() < 1.0);
        assert!((sys.base.impedance_ohm - 39.675e-3).abs() < 1e-5);
        assert!((sys.grid.r_ohm - 1.7750e-3).abs() < 1e-6);
        assert!((sys.grid.l_h - 105.09e-6).abs() < 0.01e-6);
        // 28.4 kA/s is 2 pu/s of I_b.
        assert!((28.4e3 / sys.base.current_peak_a - 2.0).abs() < 1e-3);
    }

    #[test]
    fn layers_override_in_order() {
        let config = Overrides {
            scr: Some(2.0),
            kp: Some(0.03),
            ..Default::default()
        };
        let flags = Overrides {
            scr: Some(3.0),
            ..Default::default()
        };
        let s = Settings::resolve("paper-table1", Some(&config), &flags).unwrap();
        assert_eq!(s.scr, 3.0);
        assert_eq!(s.kp, 0.03);
        assert_eq!(s.ki, 1.5);
    }

    #[test]
    fn bad_values_are_rejected_with_the_field_name() {
        let flags = Overrides {
            ramp_ka_per_s: Some(vec![-1.0]),
            ..Default::default()
        };
        let e = Settings::resolve("paper-eq19", None, &flags).unwrap_err();
        assert!(e.to_string().contains("ramp"), "{e}");
        assert!(Settings::preset("nope").is_err());
        let toml_err: Result<Overrides, _> = toml::from_str("scr = 1.0\nbogus = 2\n");
        assert!(toml_err.is_err());
        let lvl: Overrides = toml::from_str("level = \"auto\"\nramp_ka_per_s = [10.0]").unwrap();
        assert_eq!(lvl.level, Some(Level::Auto));
    }
}

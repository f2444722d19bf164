//! The parameter flags every subcommand shares, and their resolution:
//! preset, then `--config FILE.toml`, then flags.

use clap::Args;
use std::path::PathBuf;
use tlroa::model::{Level, Overrides, Settings};

/// System and scenario parameters (per-unit and engineering units at this edge).
#[derive(Debug, Clone, Args)]
pub struct ParamArgs {
    /// Built-in parameter set: paper-table1 (Table I as printed, SCR 1.2) or
    /// paper-eq19 (SCR 1.1097, reproduces the paper's eq. 19).
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// TOML file with any of the fields below (snake_case); flags override it.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Short-circuit ratio at the converter terminals.
    #[arg(long, allow_negative_numbers = true)]
    pub scr: Option<f64>,
    /// Grid X/R ratio.
    #[arg(long = "x-over-r", allow_negative_numbers = true)]
    pub x_over_r: Option<f64>,
    /// PLL proportional gain [rad/s per V].
    #[arg(long, allow_negative_numbers = true)]
    pub kp: Option<f64>,
    /// PLL integral gain [rad/s² per V].
    #[arg(long, allow_negative_numbers = true)]
    pub ki: Option<f64>,
    /// Converter rating [MVA].
    #[arg(long = "rated-mva", allow_negative_numbers = true)]
    pub rated_mva: Option<f64>,
    /// Grid voltage, line-line RMS [kV].
    #[arg(long = "grid-kv-ll", allow_negative_numbers = true)]
    pub grid_kv_ll: Option<f64>,
    /// Grid frequency [Hz].
    #[arg(long = "freq-hz", allow_negative_numbers = true)]
    pub freq_hz: Option<f64>,
    /// Pre-fault active current [pu].
    #[arg(long = "pre-id-pu", allow_negative_numbers = true)]
    pub pre_id_pu: Option<f64>,
    /// Pre-fault reactive current [pu].
    #[arg(long = "pre-iq-pu", allow_negative_numbers = true)]
    pub pre_iq_pu: Option<f64>,
    /// Residual grid voltage during the fault [pu].
    #[arg(long = "fault-vg-pu", allow_negative_numbers = true)]
    pub fault_vg_pu: Option<f64>,
    /// Active current during the fault [pu].
    #[arg(long = "fault-id-pu", allow_negative_numbers = true)]
    pub fault_id_pu: Option<f64>,
    /// Reactive current during the fault [pu] (negative: the paper's fault support).
    #[arg(long = "fault-iq-pu", allow_negative_numbers = true)]
    pub fault_iq_pu: Option<f64>,
    /// Post-fault active current target [pu].
    #[arg(long = "post-id-pu", allow_negative_numbers = true)]
    pub post_id_pu: Option<f64>,
    /// Post-fault reactive current [pu].
    #[arg(long = "post-iq-pu", allow_negative_numbers = true)]
    pub post_iq_pu: Option<f64>,
    /// Post-fault active-current ramp rate [kA/s]; repeat for several.
    #[arg(
        long = "ramp-ka-per-s",
        value_name = "KA_PER_S",
        allow_negative_numbers = true
    )]
    pub ramp_ka_per_s: Vec<f64>,
    /// Settling time after the ramp [s].
    #[arg(long = "settle-s", allow_negative_numbers = true)]
    pub settle_s: Option<f64>,
    /// Lyapunov level c of the initial set, or 'auto'.
    #[arg(long)]
    pub level: Option<Level>,
    /// Longest TLRoA polygon segment in the scaled metric sqrt(Δδ² + (Δω/ω_scale)²) [rad].
    #[arg(long = "boundary-tol", allow_negative_numbers = true)]
    pub boundary_tol: Option<f64>,
    /// ω_scale of that metric [rad/s].
    #[arg(long = "omega-scale-rad-s", allow_negative_numbers = true)]
    pub omega_scale_rad_s: Option<f64>,
    /// Clearing-time horizon [s since fault inception].
    #[arg(long = "horizon-s", allow_negative_numbers = true)]
    pub horizon_s: Option<f64>,
    /// PLL frequency limiter |f_pll − f_g| ≤ this [Hz], with back-calculation
    /// anti-windup (T_t = k_p/k_i); unset = unlimited.
    #[arg(long = "pll-freq-limit-hz", allow_negative_numbers = true)]
    pub pll_freq_limit_hz: Option<f64>,
}

impl ParamArgs {
    fn overrides(&self) -> Overrides {
        Overrides {
            preset: self.preset.clone(),
            rated_mva: self.rated_mva,
            grid_kv_ll: self.grid_kv_ll,
            freq_hz: self.freq_hz,
            scr: self.scr,
            x_over_r: self.x_over_r,
            kp: self.kp,
            ki: self.ki,
            pre_vg_pu: None,
            pre_id_pu: self.pre_id_pu,
            pre_iq_pu: self.pre_iq_pu,
            fault_vg_pu: self.fault_vg_pu,
            fault_id_pu: self.fault_id_pu,
            fault_iq_pu: self.fault_iq_pu,
            post_vg_pu: None,
            post_id_pu: self.post_id_pu,
            post_iq_pu: self.post_iq_pu,
            ramp_ka_per_s: (!self.ramp_ka_per_s.is_empty()).then(|| self.ramp_ka_per_s.clone()),
            settle_s: self.settle_s,
            level: self.level,
            q: None,
            horizon_s: self.horizon_s,
            boundary_tol: self.boundary_tol,
            omega_scale_rad_s: self.omega_scale_rad_s,
            pll_freq_limit_hz: self.pll_freq_limit_hz,
        }
    }

    /// Preset → config file → flags, validated.
    pub fn resolve(&self) -> Result<Settings, tlroa::Error> {
        let config = self
            .config
            .as_deref()
            .map(Overrides::from_toml_file)
            .transpose()?;
        Settings::resolve("paper-eq19", config.as_ref(), &self.overrides())
    }
}

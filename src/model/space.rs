//! The realistic parameter space of grid-following converters that the
//! engine is held to (issue 9), drawn at random for sweeps and tests.
//!
//! Ranges, per unit of the converter's rating unless a unit is given: SCR
//! 1.05–10, X/R 3–30, PLL natural frequency ω_n 10–100 rad/s with damping
//! ζ 0.15–1.2 (k_i = ω_n²/V_g, k_p = 2ζω_n/V_g, V_g the grid's peak phase
//! voltage in V), pre- and post-fault i_d 0.1–1, residual voltage 0–0.9,
//! fault i_d 0–0.3, fault i_q −1.2–0, ramp rates 0.5–10 pu/s (two, distinct),
//! settling time 0.2–5 s. Everything else is the `paper-table1` converter.

use super::Settings;
use rand::Rng;

/// One draw from the space (log-uniform where the range spans decades).
pub fn random_settings<R: Rng + ?Sized>(rng: &mut R) -> Settings {
    let mut s = Settings::preset("paper-table1").expect("preset exists");
    let log_uniform = |rng: &mut R, lo: f64, hi: f64| (rng.random_range(lo.ln()..hi.ln())).exp();
    s.scr = log_uniform(rng, 1.05, 10.0);
    s.x_over_r = log_uniform(rng, 3.0, 30.0);
    let omega_n = log_uniform(rng, 10.0, 100.0);
    let zeta = rng.random_range(0.15..1.2);
    let v_g = s.base().voltage_peak_v;
    s.ki = omega_n * omega_n / v_g;
    s.kp = 2.0 * zeta * omega_n / v_g;
    s.pre_id_pu = rng.random_range(0.1..1.0);
    s.post_id_pu = if rng.random_bool(0.5) {
        s.pre_id_pu
    } else {
        rng.random_range(0.1..1.0)
    };
    s.fault_vg_pu = rng.random_range(0.0..0.9);
    s.fault_id_pu = rng.random_range(0.0..0.3);
    s.fault_iq_pu = rng.random_range(-1.2..0.0);
    let i_base_ka = s.base().current_peak_a / 1e3;
    let a = log_uniform(rng, 0.5, 10.0);
    let mut b = log_uniform(rng, 0.5, 10.0);
    if (a - b).abs() < 0.05 * a {
        b = if a > 5.0 { a / 2.0 } else { a * 2.0 };
    }
    s.ramp_ka_per_s = vec![a.min(b) * i_base_ka, a.max(b) * i_base_ka];
    s.settle_s = if rng.random_bool(0.25) {
        2.25
    } else {
        log_uniform(rng, 0.2, 5.0)
    };
    s
}

/// The PLL frequency limit [Hz] that limiter sweeps give a draw whose
/// fault-on PLL peaks at `peak_omega_rad_s`: 60 % of the peak, so that the
/// limit engages; `None` below 1.2 Hz (real limiters sit at a few Hz: a
/// fault that drives the PLL less has nothing for one to cut).
pub fn sweep_limit_hz(peak_omega_rad_s: f64) -> Option<f64> {
    let hz = 0.6 * peak_omega_rad_s / std::f64::consts::TAU;
    (hz >= 1.2).then_some(hz)
}

/// The same settings as command-line flags (for reports a user can rerun).
pub fn as_flags(s: &Settings) -> String {
    let ramps: Vec<String> = s
        .ramp_ka_per_s
        .iter()
        .map(|r| format!("--ramp-ka-per-s {r:.4}"))
        .collect();
    format!(
        "--preset paper-table1 --scr {:.4} --x-over-r {:.3} --kp {:.6} --ki {:.5} --pre-id-pu {:.4} --post-id-pu {:.4} --fault-vg-pu {:.4} --fault-id-pu {:.4} --fault-iq-pu {:.4} --settle-s {:.4} {}",
        s.scr, s.x_over_r, s.kp, s.ki, s.pre_id_pu, s.post_id_pu, s.fault_vg_pu, s.fault_id_pu, s.fault_iq_pu, s.settle_s, ramps.join(" ")
    ) + &s
        .pll_freq_limit_hz
        .map(|hz| format!(" --pll-freq-limit-hz {hz}"))
        .unwrap_or_default()
}

//! State estimate from one dq measurement.
//!
//! The PLL frame is the converter's own, so the grid voltage behind the
//! impedance follows from the measured PCC voltage and current,
//! `v_g = v − R i − jω L i` (the `L di/dt` term is left out: at 10 kHz its
//! finite difference turns current noise into volts of voltage noise, and
//! during a 2 pu/s ramp it is 0.5 % of V_g). In the PLL frame the grid vector
//! is `V_g (cos δ, −sin δ)`, so δ = atan2(−v_gq, v_gd) while |v_g| is large
//! enough to trust (readings far from the tracked grid phase are gated out
//! unless they persist); in a deep dip the grid angle is propagated at
//! nominal frequency from the last trusted instant. ω is the measured PLL frequency
//! less ω_g, and the PI integrator state is exact from what the PLL sees:
//! ξ = ω − k_p v_q.
//!
//! With a PLL frequency limiter that identity holds only while the limiter
//! is inactive; at the limit ω says nothing about ξ. The back-calculation
//! law `ξ̇ = (k_i/k_p)(ω − ξ)` (exact in and out of saturation, see
//! [`crate::model::pll`]) is a first-order filter of the measured ω, so ξ
//! is carried from the last sample clear of the limit through every sample
//! near it (within [`LIMIT_BAND`] of it), ω taken linear between samples.
//! Without such a sample, or across a gap longer than
//! [`MAX_PROPAGATION_GAP_S`], ξ is not known and neither is the verdict.

use crate::model::pll::{wrap_angle, Inputs, PllModel};
use crate::model::Vec2;
use crate::wire::ConverterMeasurement;

/// One estimate, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Sample time [s].
    pub t_s: f64,
    /// δ = θ_pll − θ_g wrapped into (−π, π] [rad].
    pub delta_rad: f64,
    /// PLL frequency deviation [rad/s].
    pub omega_rad_s: f64,
    /// PI integrator state ξ [rad/s].
    pub xi_rad_s: f64,
    /// Estimated grid voltage magnitude behind the impedance [V peak].
    pub v_g_v: f64,
    /// Whether δ came from the measured voltage (true) or was propagated.
    pub delta_observed: bool,
    /// Whether ξ is known (false: the PLL sat at its frequency limit with
    /// no unsaturated sample to carry ξ from).
    pub xi_known: bool,
    pub i_d_a: f64,
    pub i_q_a: f64,
}

impl Estimate {
    /// (δ, ξ): the model's state.
    pub fn state(&self) -> Vec2 {
        Vec2::new(self.delta_rad, self.xi_rad_s)
    }
    /// The measured inputs (V_g, i_d, i_q).
    pub fn inputs(&self) -> Inputs {
        Inputs {
            v_g: self.v_g_v,
            i_d: self.i_d_a,
            i_q: self.i_q_a,
            di_q_dt: 0.0,
        }
    }
}

/// A reading of the grid phase further than this from the tracked one is an
/// outlier [rad]: the `L di/dt` the estimate leaves out is kilovolts for a
/// millisecond after a current step, and would otherwise be read as a grid
/// angle and then propagated through the whole dip.
const PHASE_GATE_RAD: f64 = 0.15;
/// An outlying phase that persists this long is a real phase jump [s].
const PHASE_JUMP_CONFIRM_S: f64 = 0.005;
/// Smoothing of the tracked phase per accepted reading.
const PHASE_GAIN: f64 = 0.2;

/// Tracks the grid phase offset φ = θ_g − ω_g t (constant on a grid at
/// nominal frequency), gating outliers.
#[derive(Debug, Clone, Default)]
struct GridPhase {
    offset_rad: Option<f64>,
    /// An outlying reading and since when it persists.
    pending: Option<(f64, f64)>,
}

impl GridPhase {
    fn observe(&mut self, t_s: f64, phi: f64) {
        let Some(cur) = self.offset_rad else {
            self.offset_rad = Some(phi);
            return;
        };
        let d = wrap_angle(phi - cur);
        if d.abs() < PHASE_GATE_RAD {
            self.offset_rad = Some(cur + PHASE_GAIN * d);
            self.pending = None;
            return;
        }
        match self.pending {
            Some((since, p)) if wrap_angle(phi - p).abs() < PHASE_GATE_RAD => {
                if t_s - since >= PHASE_JUMP_CONFIRM_S {
                    self.offset_rad = Some(phi);
                    self.pending = None;
                }
            }
            _ => self.pending = Some((t_s, phi)),
        }
    }
}

/// A measured |ω| within this share of the PLL's frequency limit counts as
/// at the limit: ξ is carried by the filter law rather than read off ω (the
/// law holds on both sides, so a wide band costs nothing).
pub const LIMIT_BAND: f64 = 0.01;
/// Longest time between samples over which ξ is carried at the limit [s]:
/// the limiter may have let go and caught again in a longer gap.
pub const MAX_PROPAGATION_GAP_S: f64 = 2e-3;

/// Keeps the grid phase between samples.
#[derive(Debug, Clone)]
pub struct StateEstimator {
    model: PllModel,
    /// Below this |v_g| [V] δ is not read from the voltage.
    observable_min_v: f64,
    phase: GridPhase,
    /// (t [s], ω [rad/s], ξ [rad/s]) of the last sample whose ξ is known,
    /// kept only with a frequency limiter.
    last_xi: Option<(f64, f64, f64)>,
}

impl StateEstimator {
    pub fn new(model: PllModel, observable_min_v: f64) -> Self {
        StateEstimator {
            model,
            observable_min_v,
            phase: GridPhase::default(),
            last_xi: None,
        }
    }

    /// Forget the grid angle (after a gap in the data it cannot be
    /// propagated), and ξ carried at the frequency limit.
    pub fn reset(&mut self) {
        self.phase = GridPhase::default();
        self.last_xi = None;
    }

    /// ξ at `t_s` for measured ω and v_q: algebraic clear of the limit,
    /// carried by `ξ̇ = (k_i/k_p)(ω − ξ)` near it; `None` if not known.
    fn xi(&mut self, t_s: f64, omega: f64, v_q: f64) -> Option<f64> {
        let md = &self.model;
        let Some(lim) = md.omega_limit_rad_s else {
            return Some(omega - md.kp * v_q);
        };
        let xi = if omega.abs() < (1.0 - LIMIT_BAND) * lim {
            Some(omega - md.kp * v_q)
        } else {
            match self.last_xi {
                Some((t0, w0, xi0)) if t_s > t0 && t_s - t0 <= MAX_PROPAGATION_GAP_S => {
                    // Exact for ω linear from w0 to ω over h.
                    let ah = md.ki / md.kp * (t_s - t0);
                    let g = -(-ah).exp_m1();
                    Some((1.0 - g) * xi0 + g * w0 + (omega - w0) * (1.0 - g / ah))
                }
                _ => None,
            }
        };
        self.last_xi = xi.map(|x| (t_s, omega, x));
        xi
    }

    pub fn update(&mut self, m: &ConverterMeasurement, t_s: f64) -> Estimate {
        let md = &self.model;
        let omega_pll = m.pll_frequency;
        // Grid voltage behind R + jωL in the PLL frame.
        let v_gd = m.v_d - md.r_ohm * m.i_d + omega_pll * md.l_h * m.i_q;
        let v_gq = m.v_q - md.r_ohm * m.i_q - omega_pll * md.l_h * m.i_d;
        let v_g = v_gd.hypot(v_gq);
        let observed = v_g >= self.observable_min_v;
        if observed {
            // θ_g = θ_pll − δ with δ = atan2(−v_gq, v_gd).
            let phi = m.pll_angle - (-v_gq).atan2(v_gd) - md.omega_g_rad_s * t_s;
            self.phase.observe(t_s, wrap_angle(phi));
        }
        let delta = match self.phase.offset_rad {
            Some(phi) => wrap_angle(m.pll_angle - md.omega_g_rad_s * t_s - phi),
            // Never seen the grid: nothing to say (not trusted, see `delta_observed`).
            None => 0.0,
        };
        let omega = omega_pll - md.omega_g_rad_s;
        let xi = self.xi(t_s, omega, m.v_q);
        Estimate {
            t_s,
            delta_rad: wrap_angle(delta),
            omega_rad_s: omega,
            // Not known: a number still (the state machine needs one), never trusted.
            xi_rad_s: xi.unwrap_or(omega),
            xi_known: xi.is_some(),
            v_g_v: v_g,
            delta_observed: self.phase.offset_rad.is_some(),
            i_d_a: m.i_d,
            i_q_a: m.i_q,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integration::{integrate, Tolerances};
    use crate::model::Settings;
    use crate::wire::Time;

    /// The paper's fault on a PLL limited to 3 Hz, sampled at 10 kHz:
    /// (t, true ξ, measurement) per sample; the limiter engages after ~0.6 s.
    fn limited_fault_run() -> (PllModel, Vec<(f64, f64, ConverterMeasurement)>) {
        let s = Settings {
            pll_freq_limit_hz: Some(3.0),
            ..Settings::preset("paper-eq19").unwrap()
        };
        let p = s.system();
        let m = PllModel::new(&p);
        let sc = s.scenario();
        let u = Inputs::from(sc.fault);
        let mut x = Vec2::new(
            m.equilibria(&sc.pre_fault.into()).unwrap().stable_delta_rad,
            0.0,
        );
        let tol = Tolerances {
            rtol: 1e-12,
            atol: 1e-12,
            ..Tolerances::default()
        };
        let h = 1e-4;
        let mut out = Vec::new();
        for k in 0..10_000 {
            let t = k as f64 * h;
            if k > 0 {
                x = integrate(|_t, x: &Vec2| m.derivative(x, &u), 0.0, x, h, &[], &tol).unwrap();
            }
            let w = m.limited_omega(&x, &u);
            // v_q as the PLL sees it, with the actual δ̇.
            let v_q = m.v_q(&x, &u) + (w - m.omega(&x, &u)) * m.l_h * u.i_d;
            let meas = ConverterMeasurement {
                stamp: Time::from_secs_f64(t),
                converter_id: "c".into(),
                v_d: 0.0,
                v_q,
                i_d: u.i_d,
                i_q: u.i_q,
                pll_angle: m.omega_g_rad_s * t + x[0],
                pll_frequency: m.omega_g_rad_s + w,
            };
            out.push((t, x[1], meas));
        }
        (m, out)
    }

    /// At the limit ξ is carried from the last sample clear of it, to the
    /// model's ξ; a monitor that has not seen ξ off the limit, or lost the
    /// thread in a gap, says ξ is not known.
    #[test]
    fn xi_at_the_frequency_limit_is_carried_or_not_known() {
        let (m, run) = limited_fault_run();
        let lim = m.omega_limit_rad_s.unwrap();
        let at_limit = |meas: &ConverterMeasurement| {
            (meas.pll_frequency - m.omega_g_rad_s).abs() >= lim * (1.0 - 1e-12)
        };
        let saturated = run.iter().filter(|r| at_limit(&r.2)).count();
        assert!(saturated > 2000, "{saturated} samples at the limit");
        let mut est = StateEstimator::new(m, 1.0);
        let mut worst = 0.0f64;
        for (t, xi, meas) in &run {
            let e = est.update(meas, *t);
            assert!(e.xi_known, "{t}");
            worst = worst.max((e.xi_rad_s - xi).abs());
        }
        // ξ moves by tens of rad/s at the limit; carried, it stays on the model's.
        assert!(worst < 1e-5, "ξ off by {worst} rad/s"); // measured 2.2e-6, at the kink
                                                         // Read off ω at the limit, ξ would be wrong by far more.
        let naive =
            |meas: &ConverterMeasurement| meas.pll_frequency - m.omega_g_rad_s - m.kp * meas.v_q;
        let naive_worst = run
            .iter()
            .map(|(_, xi, meas)| (naive(meas) - xi).abs())
            .fold(0.0, f64::max);
        assert!(naive_worst > 0.3, "{naive_worst}");
        let meas_last = &run[run.len() - 1].2;
        // Started at the limit: not known, and stays so while at the limit.
        let first_sat = run.iter().position(|r| at_limit(&r.2)).unwrap();
        let mut late = StateEstimator::new(m, 1.0);
        for (t, _, meas) in &run[first_sat + 10..] {
            assert!(!late.update(meas, *t).xi_known, "{t}");
        }
        // A gap longer than MAX_PROPAGATION_GAP_S at the limit: not known after it.
        let mut gap = StateEstimator::new(m, 1.0);
        let skip = first_sat + 100;
        let n_gap = (MAX_PROPAGATION_GAP_S / 1e-4) as usize + 5;
        for (k, (t, _, meas)) in run.iter().enumerate() {
            if k > skip && k <= skip + n_gap {
                continue;
            }
            let e = gap.update(meas, *t);
            assert_eq!(e.xi_known, k <= skip, "{t}");
        }
        // Without a limiter, ξ is ω − k_p v_q as ever.
        let free = PllModel {
            omega_limit_rad_s: None,
            ..m
        };
        let e = StateEstimator::new(free, 1.0).update(&meas_last.clone(), 1.0);
        assert!(e.xi_known && e.xi_rad_s == naive(meas_last));
    }
}

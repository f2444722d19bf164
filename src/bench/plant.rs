//! The two plants behind one small trait.
//!
//! A plant integrates its own state `x ∈ ℝᴺ` through the [`Phase`]s and says,
//! for any `(t, x)`, what the converter measures and what the truth is
//! ([`Observation`]). The simulation loop ([`super::sim`]) owns stepping,
//! sampling, noise and jitter, so both plants share them.

use nalgebra::SVector;

use super::scenario::{AveragedConfig, Solver};
use super::schedule::Phase;
use crate::model::Vec2;

/// What a plant reports at one instant (noise-free), SI.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Observation {
    /// δ = θ_pll − θ_g [rad], continuous (unwrapped).
    pub delta_rad: f64,
    /// dδ/dt = ω_pll − ω_g [rad/s].
    pub omega_rad_s: f64,
    /// PCC voltage in the PLL frame [V peak].
    pub v_d: f64,
    pub v_q: f64,
    /// Converter current in the PLL frame [A peak].
    pub i_d: f64,
    pub i_q: f64,
}

/// A plant the simulation loop can drive.
pub(crate) trait Plant<const N: usize> {
    /// The state at the pre-fault stable equilibrium.
    fn initial_state(&self, pre: &Phase) -> SVector<f64, N>;
    /// The state just after entering phase `to` from references `from` [A]
    /// (the ROM's jump; identity for a plant whose currents are states).
    fn enter(&self, x: &SVector<f64, N>, from: (f64, f64), to: &Phase) -> SVector<f64, N>;
    /// dx/dt and the observation at `(t, x)` within `phase`.
    fn eval(&self, phase: &Phase, t: f64, x: &SVector<f64, N>) -> (SVector<f64, N>, Observation);
    /// How to integrate it.
    fn solver(&self) -> Solver;
}

// ---------------------------------------------------------------------------
// Reduced-order model
// ---------------------------------------------------------------------------

/// The engine's model: ideal current control, state (δ, ξ), jumps at current
/// steps, the `[system]`'s PLL frequency limiter if it sets one.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ReducedOrder;

impl Plant<2> for ReducedOrder {
    fn initial_state(&self, pre: &Phase) -> Vec2 {
        let u = pre.inputs(pre.t0);
        let d = pre.model.equilibria(&u).map_or(0.0, |e| e.stable_delta_rad);
        Vec2::new(d, 0.0)
    }

    fn enter(&self, x: &Vec2, from: (f64, f64), to: &Phase) -> Vec2 {
        let target = to.refs(to.t0);
        if from == target {
            *x
        } else {
            // A line trip switches the impedance at the clearing instant; the
            // currents then move through the new one (the averaged plant's limit).
            to.model.jump(x, from, target)
        }
    }

    #[inline]
    fn eval(&self, phase: &Phase, t: f64, x: &Vec2) -> (Vec2, Observation) {
        let m = &phase.model;
        let u = phase.inputs(t);
        // The model's own vector field (with its frequency limiter, if any);
        // v_q as the PLL sees it, with the actual (limited) δ̇ in its L i_d term.
        let dx = m.derivative(x, &u);
        let omega = dx[0];
        let v_q = m.v_q(x, &u) + (omega - m.omega(x, &u)) * m.l_h * u.i_d;
        let w = m.omega_g_rad_s + omega;
        let v_d =
            u.v_g * x[0].cos() + m.r_ohm * u.i_d + m.l_h * phase.i_d.slope - w * m.l_h * u.i_q;
        (
            dx,
            Observation {
                delta_rad: x[0],
                omega_rad_s: omega,
                v_d,
                v_q,
                i_d: u.i_d,
                i_q: u.i_q,
            },
        )
    }

    fn solver(&self) -> Solver {
        Solver::Dopri5 { rtol: 1e-10 }
    }
}

// ---------------------------------------------------------------------------
// Averaged converter model
// ---------------------------------------------------------------------------

/// State indices of the averaged plant.
pub(crate) mod ix {
    /// δ [rad]
    pub const DELTA: usize = 0;
    /// PLL integrator ξ [rad/s]
    pub const XI: usize = 1;
    /// Current in the PLL frame [A]
    pub const ID: usize = 2;
    pub const IQ: usize = 3;
    /// Current-PI integrator outputs [V]
    pub const ZD: usize = 4;
    pub const ZQ: usize = 5;
    /// Filtered PCC-voltage feed-forward in the PLL frame [V]
    pub const FD: usize = 6;
    pub const FQ: usize = 7;
}

/// Number of states of the averaged plant.
pub(crate) const AVG_N: usize = 8;

/// Averaged converter on an L-grid.
///
/// Circuit: bridge voltage `e` → filter `R_f + L_f` → PCC (`v`, measured) →
/// grid `R + L` → `V_g`. No shunt capacitor (an L filter, or an LCL whose
/// capacitor is negligible at the current-loop bandwidth), so the converter
/// current is the grid current and is one dynamic state. In the PLL frame
/// (rotating at `ω = ω_g + δ̇`):
///
/// `e = R_f i + L_f di/dt + jω L_f i + v`, `v = V_g e^{−jδ} + R i + L di/dt + jω L i`.
///
/// Control: `e = v_ff + PI(i* − i) + jω L_f i` with the PI tuned by internal
/// model control on the filter, `k_p = α L_f`, `k_i = α R_f`. With ideal
/// feed-forward (`v_ff = v`) the closed loop is exactly `α/(s + α)` in each
/// axis, independent of the grid, and α → ∞ is the engine's model. A filtered
/// feed-forward makes the loop see `L_f + L` above its cut-off.
///
/// PLL: `δ̇ = sat(k_p v_q + ξ)`, `ξ̇ = k_i v_q − (k_p v_q + ξ − δ̇)/T_t`
/// (back-calculation anti-windup, tracking time `T_t = k_p/k_i`, the PI's
/// integral time). Back-calculation keeps the vector field continuous;
/// conditional integration would slide along the limit and stall the
/// adaptive integrator. `v_q` contains `L di_q/dt` and `δ̇ L i_d`, so `δ̇`
/// is solved from a linear algebraic loop.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Averaged {
    pub cfg: AveragedConfig,
    kp_c: f64,
    ki_c: f64,
}

impl Averaged {
    pub fn new(cfg: AveragedConfig) -> Self {
        Averaged {
            kp_c: cfg.current_bandwidth_rad_s * cfg.filter_l_h,
            ki_c: cfg.current_bandwidth_rad_s * cfg.filter_r_ohm,
            cfg,
        }
    }
}

impl Plant<AVG_N> for Averaged {
    fn initial_state(&self, pre: &Phase) -> SVector<f64, AVG_N> {
        let u = pre.inputs(pre.t0);
        let m = &pre.model;
        let d = m.equilibria(&u).map_or(0.0, |e| e.stable_delta_rad);
        let mut x = SVector::<f64, AVG_N>::zeros();
        x[ix::DELTA] = d;
        x[ix::ID] = u.i_d;
        x[ix::IQ] = u.i_q;
        // At rest the PI output only balances the filter resistance.
        x[ix::ZD] = self.cfg.filter_r_ohm * u.i_d;
        x[ix::ZQ] = self.cfg.filter_r_ohm * u.i_q;
        x[ix::FD] = u.v_g * d.cos() + m.r_ohm * u.i_d - m.omega_g_rad_s * m.l_h * u.i_q;
        x[ix::FQ] = 0.0;
        x
    }

    fn enter(&self, x: &SVector<f64, AVG_N>, _: (f64, f64), _: &Phase) -> SVector<f64, AVG_N> {
        *x
    }

    #[inline]
    fn eval(
        &self,
        phase: &Phase,
        t: f64,
        x: &SVector<f64, AVG_N>,
    ) -> (SVector<f64, AVG_N>, Observation) {
        let m = &phase.model;
        let (r, l, wg, vg) = (m.r_ohm, m.l_h, m.omega_g_rad_s, phase.v_g);
        let (lf, rf) = (self.cfg.filter_l_h, self.cfg.filter_r_ohm);
        let (id_ref, iq_ref) = phase.refs(t);
        let (delta, xi, i_d, i_q) = (x[ix::DELTA], x[ix::XI], x[ix::ID], x[ix::IQ]);
        let (e_d, e_q) = (id_ref - i_d, iq_ref - i_q);
        let u_d = self.kp_c * e_d + x[ix::ZD];
        let u_q = self.kp_c * e_q + x[ix::ZQ];
        let (s, c) = delta.sin_cos();
        // v_q = c0 + β·δ̇ (δ̇ enters through the frame rotation of L i).
        let (c0, beta, ff) = match self.cfg.voltage_feedforward_rad_s {
            None => {
                let diq = (u_q - rf * i_q) / lf;
                (-vg * s + r * i_q + l * diq + wg * l * i_d, l * i_d, None)
            }
            Some(_) => {
                let lt = lf + l;
                let rt = rf + r;
                let fq = x[ix::FQ] + u_q - rt * i_q + vg * s;
                let fd = x[ix::FD] + u_d - rt * i_d - vg * c;
                let rho = lf / lt;
                (
                    -vg * s + r * i_q + l / lt * fq + wg * l * i_d * rho,
                    l * i_d * rho,
                    Some((fd, fq, lt)),
                )
            }
        };
        let w_free = (m.kp * c0 + xi) / (1.0 - m.kp * beta);
        // δ − sat(k_p v_q(δ̇) + ξ) is increasing in δ̇ (k_p β < 1), so clamping the
        // unsaturated solution is the unique solution of the saturated loop.
        let omega = match self.cfg.pll_frequency_limit_rad_s {
            Some(lim) => w_free.clamp(-lim, lim),
            None => w_free,
        };
        let v_q = c0 + beta * omega;
        let w = wg + omega;
        let (did, diq) = match ff {
            None => ((u_d - rf * i_d) / lf, (u_q - rf * i_q) / lf),
            Some((fd, fq, lt)) => ((fd + w * l * i_q) / lt, (fq - w * l * i_d) / lt),
        };
        let v_d = vg * c + r * i_d + l * did - w * l * i_q;
        // The PI's unlimited output minus the limited one, fed back over T_t = k_p/k_i.
        let windup = m.kp * v_q + xi - omega;
        let xi_dot = m.ki * v_q - windup * m.ki / m.kp;
        let mut dx = SVector::<f64, AVG_N>::zeros();
        dx[ix::DELTA] = omega;
        dx[ix::XI] = xi_dot;
        dx[ix::ID] = did;
        dx[ix::IQ] = diq;
        dx[ix::ZD] = self.ki_c * e_d;
        dx[ix::ZQ] = self.ki_c * e_q;
        if let Some(wf) = self.cfg.voltage_feedforward_rad_s {
            dx[ix::FD] = wf * (v_d - x[ix::FD]);
            dx[ix::FQ] = wf * (v_q - x[ix::FQ]);
        }
        (
            dx,
            Observation {
                delta_rad: delta,
                omega_rad_s: omega,
                v_d,
                v_q,
                i_d,
                i_q,
            },
        )
    }

    fn solver(&self) -> Solver {
        self.cfg.solver
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::schedule::{Affine, PhaseKind};
    use crate::model::{Inputs, PllModel, Settings};
    use std::f64::consts::PI;

    /// The engine's limited vector field (through the ROM plant) equals the
    /// averaged plant's formula wherever the averaged plant's currents sit at
    /// their references with no current transient (ideal current control):
    /// inside, at and beyond the limit, on the fault and after clearing.
    #[test]
    fn the_roms_limited_pll_is_the_averaged_plants() {
        let s = Settings {
            pll_freq_limit_hz: Some(3.0),
            ..Settings::preset("paper-table1").unwrap()
        };
        let sys = s.system();
        let model = PllModel::new(&sys);
        let lim = 2.0 * PI * 3.0;
        assert_eq!(model.omega_limit_rad_s, Some(lim));
        let zb = sys.base.impedance_ohm;
        let w = sys.base.omega_rad_s;
        let avg = Averaged::new(AveragedConfig {
            current_bandwidth_rad_s: 2.0 * PI * 300.0,
            filter_l_h: 0.1 * zb / w,
            filter_r_ohm: 0.1 * zb / 30.0,
            voltage_feedforward_rad_s: None,
            pll_frequency_limit_rad_s: Some(lim),
            solver: Solver::Dopri5 { rtol: 1e-9 },
        });
        let (vb, ib) = (sys.base.voltage_peak_v, sys.base.current_peak_a);
        let mut beyond = 0;
        for (v_g, i_d, i_q) in [(0.3 * vb, 0.01 * ib, -ib), (vb, 0.6 * ib, 0.0)] {
            let phase = Phase {
                t0: 0.0,
                t1: 1.0,
                kind: PhaseKind::PreFault,
                v_g,
                grid: sys.grid,
                model,
                i_d: Affine {
                    at_t0: i_d,
                    slope: 0.0,
                },
                i_q: Affine {
                    at_t0: i_q,
                    slope: 0.0,
                },
            };
            let u = Inputs {
                v_g,
                i_d,
                i_q,
                di_q_dt: 0.0,
            };
            for delta in [-2.5, -0.4, 0.7, 2.0] {
                for k in -12..=12 {
                    let omega_u = 5.0 * k as f64;
                    let x = model.state(&Vec2::new(delta, omega_u), &u);
                    let mut xa = SVector::<f64, AVG_N>::zeros();
                    xa[ix::DELTA] = x[0];
                    xa[ix::XI] = x[1];
                    xa[ix::ID] = i_d;
                    xa[ix::IQ] = i_q;
                    // The current PIs hold the filter's resistive drop: di/dt = 0.
                    xa[ix::ZD] = avg.cfg.filter_r_ohm * i_d;
                    xa[ix::ZQ] = avg.cfg.filter_r_ohm * i_q;
                    let (da, oa) = avg.eval(&phase, 0.5, &xa);
                    let (dr, or) = ReducedOrder.eval(&phase, 0.5, &x);
                    assert!(da[ix::ID].abs() < 1e-6 && da[ix::IQ].abs() < 1e-6);
                    let tol = 1e-9 * (1.0 + dr.norm());
                    assert!((da[ix::DELTA] - dr[0]).abs() < tol, "{delta}, {omega_u}");
                    assert!(
                        (da[ix::XI] - dr[1]).abs() < tol,
                        "{delta}, {omega_u}: {da} vs {dr}"
                    );
                    assert!((oa.v_q - or.v_q).abs() < 1e-9 * vb, "{delta}, {omega_u}");
                    assert!(dr[0].abs() <= lim);
                    beyond += usize::from(omega_u.abs() > lim);
                }
            }
        }
        assert!(beyond > 50);
    }
}

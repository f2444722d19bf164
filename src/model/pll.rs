//! Reduced-order model of a grid-following converter's SRF-PLL on a weak grid.
//!
//! The current controller is ideal (the currents follow their references),
//! the grid is `V_g ∠θ_g` behind `R + jω L`, and the PLL is a PI on the q-axis
//! PCC voltage. With `δ = θ_pll − θ_g` and the PI integrator state ξ:
//!
//! $$ v_q = -V_g \sin\delta + R i_q + L \dot i_q + (\omega_g + \dot\delta) L i_d $$
//! $$ \dot\delta = k_p v_q + \xi, \qquad \dot\xi = k_i v_q $$
//!
//! Eliminating the algebraic loop (`v_q` contains `δ̇`) with `M = 1 − k_p L i_d`:
//!
//! $$ v_q = \frac{-V_g \sin\delta + R i_q + L \dot i_q + \omega_g L i_d + L i_d \xi}{M} $$
//!
//! Differentiating `δ̇` once more gives the paper's swing equation (15)–(16);
//! the first-order form needs no second derivatives of the references.
//! All quantities SI (V and A peak, Ω, H, rad, rad/s).
//!
//! # The frequency limiter
//!
//! A PLL may clamp its frequency deviation, `δ̇ = sat(k_p v_q + ξ)` with
//! `|δ̇| ≤ ω_max`, its integrator wound back by back-calculation with the
//! tracking time `T_t = k_p/k_i` (the bench's averaged plant, the same law):
//!
//! $$ \dot\xi = k_i v_q - \frac{k_p v_q + \xi - \dot\delta}{T_t} = \frac{k_i}{k_p}(\dot\delta - \xi) $$
//!
//! (unsaturated, `δ̇ − ξ = k_p v_q` and this is `k_i v_q`). The loop
//! `δ̇ = sat(k_p v_q(δ̇) + ξ)` has the unique solution `δ̇ = sat(ω_u)` with
//! `ω_u = (k_p a + ξ)/M` the unlimited one (`δ̇ − sat(k_p v_q(δ̇) + ξ)` is
//! increasing in δ̇ as `k_p L i_d < 1`). The state stays (δ, ξ); the vector
//! field is Lipschitz, not differentiable on `|ω_u| = ω_max`.
//!
//! The plane of the TLRoA is (δ, ω_u): the same chart as without the limiter,
//! one to one (the actual δ̇ is constant on the saturated part and could not
//! tell ξ apart there), and ω_u = δ̇ wherever the limiter is inactive: at the
//! equilibria and on the initial ellipse (required: `table::InitialSet::of`
//! refuses a level that reaches the limit and holds the automatic one
//! below it).
//!
//! At a current step the Dirac in v_q saturates the limiter: δ̇ stays bounded
//! by ω_max and ξ̇ by `(k_i/k_p)(ω_max + |ξ|)`, so over a current transient
//! of length τ → 0 neither δ nor ξ moves: with the limiter the jump map is
//! the identity on (δ, ξ), and δ̇ jumps only through the algebraic ω_u
//! (tested against a first-order current loop).

use super::params::{OperatingPoint, Scenario, SystemParams};
use super::{Mat2, PlanarSystem, Vec2};
use crate::integration::Lanes;
use crate::Error;
use std::f64::consts::PI;
use wide::{CmpGe, CmpGt, CmpLt};

/// Grid voltage and converter currents at one instant, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Grid voltage magnitude [V peak].
    pub v_g: f64,
    /// Active current [A peak].
    pub i_d: f64,
    /// Reactive current [A peak].
    pub i_q: f64,
    /// d i_q / dt [A/s]; zero for the ideal (stepped) references.
    pub di_q_dt: f64,
}

impl From<OperatingPoint> for Inputs {
    fn from(op: OperatingPoint) -> Self {
        Inputs {
            v_g: op.v_g_v,
            i_d: op.i_d_a,
            i_q: op.i_q_a,
            di_q_dt: 0.0,
        }
    }
}

/// The PLL + grid model with its parameters (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PllModel {
    pub r_ohm: f64,
    pub l_h: f64,
    pub omega_g_rad_s: f64,
    pub kp: f64,
    pub ki: f64,
    /// Limit of |δ̇| [rad/s] with back-calculation anti-windup; `None` = none.
    pub omega_limit_rad_s: Option<f64>,
}

/// The two equilibria of one period: stable node/focus and saddle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Equilibria {
    /// `asin γ` [rad]
    pub stable_delta_rad: f64,
    /// `π − asin γ` [rad]
    pub saddle_delta_rad: f64,
}

impl PllModel {
    pub fn new(p: &SystemParams) -> Self {
        PllModel {
            r_ohm: p.grid.r_ohm,
            l_h: p.grid.l_h,
            omega_g_rad_s: p.grid.omega_rad_s,
            kp: p.pll.kp,
            ki: p.pll.ki,
            omega_limit_rad_s: p.pll.freq_limit_rad_s,
        }
    }

    /// `M = 1 − k_p L i_d`, the equivalent inertia; must stay positive.
    #[inline]
    pub fn inertia(&self, i_d: f64) -> f64 {
        1.0 - self.kp * self.l_h * i_d
    }

    /// q-axis PCC voltage in the PLL frame [V] for state (δ, ξ).
    #[inline]
    pub fn v_q(&self, x: &Vec2, u: &Inputs) -> f64 {
        let (delta, xi) = (x[0], x[1]);
        let num = -u.v_g * delta.sin()
            + self.r_ohm * u.i_q
            + self.l_h * u.di_q_dt
            + self.omega_g_rad_s * self.l_h * u.i_d
            + self.l_h * u.i_d * xi;
        num / self.inertia(u.i_d)
    }

    /// (δ̇, ξ̇) [rad/s, rad/s²]; with the limiter, saturated where
    /// |ω_u| > ω_max (see the module notes), the unlimited law elsewhere.
    #[inline]
    pub fn derivative(&self, x: &Vec2, u: &Inputs) -> Vec2 {
        let vq = self.v_q(x, u);
        let w = self.kp * vq + x[1];
        match self.omega_limit_rad_s {
            Some(lim) if w.abs() > lim => {
                let ws = lim.copysign(w);
                Vec2::new(ws, self.ki / self.kp * (ws - x[1]))
            }
            _ => Vec2::new(w, self.ki * vq),
        }
    }

    /// The unlimited PLL frequency deviation ω_u [rad/s], algebraic in (δ, ξ):
    /// δ̇ without a limiter, the second coordinate of the TLRoA's plane.
    #[inline]
    pub fn omega(&self, x: &Vec2, u: &Inputs) -> f64 {
        self.kp * self.v_q(x, u) + x[1]
    }

    /// The PLL's actual frequency deviation δ̇ = sat(ω_u) [rad/s] (what it
    /// reports); [`Self::omega`] where no limiter is set or it is inactive.
    #[inline]
    pub fn limited_omega(&self, x: &Vec2, u: &Inputs) -> f64 {
        self.limit(self.omega(x, u))
    }

    /// `sat(ω)`: ω clamped to the limit, if one is set.
    #[inline]
    pub fn limit(&self, omega: f64) -> f64 {
        match self.omega_limit_rad_s {
            Some(lim) => omega.clamp(-lim, lim),
            None => omega,
        }
    }

    /// Inverse of [`Self::omega`]: the ξ that gives frequency deviation ω at δ.
    #[inline]
    pub fn xi_from_omega(&self, delta: f64, omega: f64, u: &Inputs) -> f64 {
        // ω = (k_p a + ξ)/M with a = −V_g sin δ + R i_q + L di_q/dt + ω_g L i_d.
        let a = -u.v_g * delta.sin()
            + self.r_ohm * u.i_q
            + self.l_h * u.di_q_dt
            + self.omega_g_rad_s * self.l_h * u.i_d;
        self.inertia(u.i_d) * omega - self.kp * a
    }

    /// State (δ, ξ) → plane (δ, ω).
    #[inline]
    pub fn plane(&self, x: &Vec2, u: &Inputs) -> Vec2 {
        Vec2::new(x[0], self.omega(x, u))
    }

    /// Plane (δ, ω) → state (δ, ξ).
    #[inline]
    pub fn state(&self, p: &Vec2, u: &Inputs) -> Vec2 {
        Vec2::new(p[0], self.xi_from_omega(p[0], p[1], u))
    }

    /// `sin δ̃ = γ = (R i_q + ω_g L i_d) / V_g`.
    pub fn gamma(&self, u: &Inputs) -> f64 {
        (self.r_ohm * u.i_q + self.omega_g_rad_s * self.l_h * u.i_d) / u.v_g
    }

    /// Equilibria for constant inputs; an error if there is none (|γ| ≥ 1,
    /// the grid cannot carry that current) or the inertia is not positive.
    pub fn equilibria(&self, u: &Inputs) -> Result<Equilibria, Error> {
        if self.inertia(u.i_d) <= 0.0 {
            return Err(Error::NoEquilibrium(format!(
                "1 − k_p·L·i_d = {:.4} ≤ 0: the PLL has no positive inertia at i_d = {:.1} A",
                self.inertia(u.i_d),
                u.i_d
            )));
        }
        if !(u.v_g > 0.0) {
            return Err(Error::NoEquilibrium(format!(
                "grid voltage {:.1} V: no synchronous equilibrium without a grid",
                u.v_g
            )));
        }
        let g = self.gamma(u);
        if !(g.abs() < 1.0) {
            return Err(Error::NoEquilibrium(format!(
                "sin δ = (R i_q + ω_g L i_d)/V_g = {g:.4}: |γ| ≥ 1, the grid cannot carry this current"
            )));
        }
        let s = g.asin();
        Ok(Equilibria {
            stable_delta_rad: s,
            saddle_delta_rad: PI - s,
        })
    }

    /// Jacobian of (δ̇, ω̇) at the stable equilibrium, in (δ − δ_s, ω)
    /// coordinates (the paper's linearisation):
    /// `A = [[0, 1], [−k_i V_g cos δ_s / M, (k_i L i_d − k_p V_g cos δ_s)/M]]`.
    pub fn jacobian_plane(&self, u: &Inputs) -> Result<Mat2, Error> {
        let eq = self.equilibria(u)?;
        let m = self.inertia(u.i_d);
        let c = eq.stable_delta_rad.cos();
        Ok(Mat2::new(
            0.0,
            1.0,
            -self.ki * u.v_g * c / m,
            (self.ki * self.l_h * u.i_d - self.kp * u.v_g * c) / m,
        ))
    }

    /// The jump of (δ, ξ) when the current references step from `from` to
    /// `to` (ideal current control).
    ///
    /// A step Δi_q puts a Dirac of weight `L Δi_q / M` into v_q. When i_d steps
    /// at the same instant the weight depends on the path; we take the straight
    /// path in (i_d, i_q), which is what a first-order current loop with equal
    /// d and q time constants follows, so the limit τ → 0 of that loop is this
    /// jump (tested): `∫₀¹ L Δi_q / M(i_d(s)) ds = (Δi_q/Δi_d)·ln(M₀/M₁)/k_p`.
    ///
    /// With the frequency limiter the step saturates it and neither δ nor ξ
    /// moves (module notes): the identity.
    pub fn jump(&self, x: &Vec2, from: (f64, f64), to: (f64, f64)) -> Vec2 {
        if self.omega_limit_rad_s.is_some() {
            return *x;
        }
        let (id0, iq0) = from;
        let (id1, iq1) = to;
        let diq = iq1 - iq0;
        let did = id1 - id0;
        let m0 = self.inertia(id0);
        // Weight of the v_q Dirac [V·s].
        let weight = if (self.kp * self.l_h * did).abs() < 1e-9 * m0 {
            self.l_h * diq / m0
        } else {
            let m1 = self.inertia(id1);
            diq / did * (m0 / m1).ln() / self.kp
        };
        Vec2::new(x[0] + self.kp * weight, x[1] + self.ki * weight)
    }
}

/// The post-clearing system: V_g and i_q at their post-fault values, i_d
/// ramping at `ramp_a_per_s` from its fault value to the target, then held.
/// Time 0 is the clearing instant, just after the jump.
#[derive(Debug, Clone, PartialEq)]
pub struct PostFault {
    pub model: PllModel,
    pub v_g: f64,
    pub i_q: f64,
    pub i_d_start: f64,
    pub i_d_target: f64,
    pub ramp_a_per_s: f64,
    /// `[ramp end]` [s]
    breakpoints: [f64; 1],
    final_inputs: Inputs,
    stable_delta_rad: f64,
    jacobian: Mat2,
}

impl PostFault {
    /// The post-clearing system of `scenario` for one ramp rate.
    pub fn new(p: &SystemParams, scenario: &Scenario, ramp_a_per_s: f64) -> Result<Self, Error> {
        if !(ramp_a_per_s.is_finite() && ramp_a_per_s > 0.0) {
            return Err(Error::Config(format!(
                "ramp rate must be positive, got {ramp_a_per_s} A/s"
            )));
        }
        let model = PllModel::new(p);
        let post = scenario.post_fault;
        let i_d_start = scenario.fault.i_d_a;
        let final_inputs = Inputs::from(post);
        // Every input the ramp passes through must keep M > 0.
        for i_d in [i_d_start, post.i_d_a] {
            if model.inertia(i_d) <= 0.0 {
                return Err(Error::NoEquilibrium(format!(
                    "1 − k_p·L·i_d ≤ 0 at i_d = {i_d:.1} A"
                )));
            }
        }
        let eq = model.equilibria(&final_inputs)?;
        let jacobian = model.jacobian_plane(&final_inputs)?;
        let ramp_s = (post.i_d_a - i_d_start).abs() / ramp_a_per_s;
        Ok(PostFault {
            model,
            v_g: post.v_g_v,
            i_q: post.i_q_a,
            i_d_start,
            i_d_target: post.i_d_a,
            ramp_a_per_s,
            breakpoints: [ramp_s],
            final_inputs,
            stable_delta_rad: eq.stable_delta_rad,
            jacobian,
        })
    }

    /// Duration of the ramp [s].
    pub fn ramp_s(&self) -> f64 {
        self.breakpoints[0]
    }

    /// Inputs at time `t` after clearing.
    #[inline]
    pub fn inputs(&self, t: f64) -> Inputs {
        let i_d = if t >= self.breakpoints[0] {
            self.i_d_target
        } else {
            let dir = (self.i_d_target - self.i_d_start).signum();
            self.i_d_start + dir * self.ramp_a_per_s * t.max(0.0)
        };
        Inputs {
            v_g: self.v_g,
            i_d,
            i_q: self.i_q,
            di_q_dt: 0.0,
        }
    }

    /// The final stable equilibrium angle δ_s [rad].
    pub fn stable_delta_rad(&self) -> f64 {
        self.stable_delta_rad
    }

    /// Inputs after the ramp.
    pub fn final_inputs(&self) -> Inputs {
        self.final_inputs
    }
}

impl PlanarSystem for PostFault {
    #[inline]
    fn derivative(&self, t: f64, x: &Vec2) -> Vec2 {
        self.model.derivative(x, &self.inputs(t))
    }
    /// [`PllModel::derivative`] with [`Self::inputs`], four abreast, the
    /// same operations in the same order (only `sin` is `wide`'s, within an
    /// ulp or two of libm's).
    #[inline]
    fn derivative_lanes(&self, t: Lanes, x: [Lanes; 2]) -> [Lanes; 2] {
        let m = &self.model;
        let s = Lanes::splat;
        let dir = (self.i_d_target - self.i_d_start).signum();
        let on_ramp = s(self.i_d_start) + s(dir * self.ramp_a_per_s) * t.max(Lanes::ZERO);
        let i_d = t
            .cmp_ge(s(self.breakpoints[0]))
            .blend(s(self.i_d_target), on_ramp);
        let (delta, xi) = (x[0], x[1]);
        let num = s(-self.v_g) * delta.sin()
            + s(m.r_ohm * self.i_q)
            + s(m.l_h * 0.0)
            + s(m.omega_g_rad_s * m.l_h) * i_d
            + s(m.l_h) * i_d * xi;
        let vq = num / (s(1.0) - s(m.kp * m.l_h) * i_d);
        let w = s(m.kp) * vq + xi;
        match m.omega_limit_rad_s {
            Some(lim) => {
                let sat = w.abs().cmp_gt(s(lim));
                let ws = w.cmp_lt(Lanes::ZERO).blend(s(-lim), s(lim));
                [
                    sat.blend(ws, w),
                    sat.blend(s(m.ki / m.kp) * (ws - xi), s(m.ki) * vq),
                ]
            }
            None => [w, s(m.ki) * vq],
        }
    }
    fn breakpoints(&self) -> &[f64] {
        &self.breakpoints
    }
    #[inline]
    fn to_plane(&self, t: f64, x: &Vec2) -> Vec2 {
        self.model.plane(x, &self.inputs(t))
    }
    #[inline]
    fn from_plane(&self, t: f64, p: &Vec2) -> Vec2 {
        self.model.state(p, &self.inputs(t))
    }
    fn equilibrium_plane(&self) -> Vec2 {
        Vec2::new(self.stable_delta_rad, 0.0)
    }
    fn jacobian_plane(&self) -> Mat2 {
        self.jacobian
    }
    fn plane_velocity_final(&self, p: &Vec2) -> Vec2 {
        // d/dt (δ, ω) with constant inputs: δ̇ = ω, ω̇ = (k_p v̇_q + ξ̇) with
        // v̇_q = (−V_g cos δ · ω + L i_d ξ̇)/M and ξ̇ = k_i v_q.
        let u = &self.final_inputs;
        let m = &self.model;
        let x = m.state(p, u);
        if let Some(lim) = m.omega_limit_rad_s.filter(|lim| p[1].abs() > *lim) {
            // Saturated: δ̇ = ±ω_max, ω_u = (k_p a(δ) + ξ)/M moves with
            // ȧ = −V_g cos δ · δ̇ and the wound-back ξ̇.
            let ws = lim.copysign(p[1]);
            let xi_dot = m.ki / m.kp * (ws - x[1]);
            let w_dot = (-m.kp * u.v_g * p[0].cos() * ws + xi_dot) / m.inertia(u.i_d);
            return Vec2::new(ws, w_dot);
        }
        let vq = m.v_q(&x, u);
        let xi_dot = m.ki * vq;
        let vq_dot = (-u.v_g * p[0].cos() * p[1] + m.l_h * u.i_d * xi_dot) / m.inertia(u.i_d);
        Vec2::new(p[1], m.kp * vq_dot + xi_dot)
    }
    fn period(&self) -> Option<f64> {
        Some(2.0 * PI)
    }
}

/// Wrap an angle into (−π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Settings;

    fn table1() -> (SystemParams, Scenario) {
        let s = Settings::preset("paper-table1").unwrap();
        (s.system(), s.scenario())
    }

    #[test]
    fn linearisation_is_oscillatory_as_the_notes_say() {
        let (p, sc) = table1();
        let m = PllModel::new(&p);
        let a = m.jacobian_plane(&sc.post_fault.into()).unwrap();
        let ev = a.complex_eigenvalues();
        assert!((ev[0].re + 2.89).abs() < 0.05, "{ev:?}");
        assert!((ev[0].im.abs() - 21.9).abs() < 0.2, "{ev:?}");
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences_of_the_plane_flow() {
        let (p, sc) = table1();
        for ramp in [28.4e3, 42.6e3] {
            let sys = PostFault::new(&p, &sc, ramp).unwrap();
            let e = sys.equilibrium_plane();
            let h = 1e-6;
            let mut fd = Mat2::zeros();
            for j in 0..2 {
                let mut dp = Vec2::zeros();
                dp[j] = h * if j == 0 { 1.0 } else { 10.0 };
                let col = (sys.plane_velocity_final(&(e + dp))
                    - sys.plane_velocity_final(&(e - dp)))
                    / (2.0 * dp[j]);
                fd.set_column(j, &col);
            }
            let a = sys.jacobian_plane();
            assert!((fd - a).abs().max() < 1e-5 * a.abs().max(), "{fd} vs {a}");
        }
    }

    #[test]
    fn chart_roundtrips_and_equilibrium_is_still() {
        let (p, sc) = table1();
        let sys = PostFault::new(&p, &sc, 28.4e3).unwrap();
        let pt = Vec2::new(0.3, -7.0);
        for t in [0.0, 0.1, 5.0] {
            let back = sys.to_plane(t, &sys.from_plane(t, &pt));
            assert!((back - pt).norm() < 1e-12);
        }
        let eq = sys.from_plane(10.0, &sys.equilibrium_plane());
        assert!(sys.derivative(10.0, &eq).norm() < 1e-9);
        // The paper's fault jump: i_q 0 → −1 pu at i_d = 0.01 pu gives Δδ ≈ −0.037 rad
        // (here the clearing step, which is the reverse: +0.037).
        let m = PllModel::new(&p);
        let ib = p.base.current_peak_a;
        let j = m.jump(&Vec2::zeros(), (0.01 * ib, 0.0), (0.01 * ib, -ib));
        assert!((j[0] + 0.037).abs() < 0.001, "{j}");
        assert!((m.jump(&j, (0.01 * ib, -ib), (0.01 * ib, 0.0))).norm() < 1e-12);
    }

    /// Distance, after 40 τ, between a first-order current loop
    /// `di/dt = (i_ref − i)/τ` from `from` to `to` (equal τ on both axes, so
    /// the path in (i_d, i_q) is straight) started at `x0`, and the ideal
    /// dynamics at the final currents started at `jumped` (the jump map's
    /// image of `x0`).
    fn current_loop_error(
        m: &PllModel,
        v_g: f64,
        x0: Vec2,
        jumped: Vec2,
        (from, to): ((f64, f64), (f64, f64)),
        tau: f64,
    ) -> f64 {
        use crate::integration::{integrate, Tolerances};
        let f = |_t: f64, y: &nalgebra::Vector4<f64>| {
            let did = (to.0 - y[2]) / tau;
            let diq = (to.1 - y[3]) / tau;
            let u = Inputs {
                v_g,
                i_d: y[2],
                i_q: y[3],
                di_q_dt: diq,
            };
            let d = m.derivative(&Vec2::new(y[0], y[1]), &u);
            nalgebra::Vector4::new(d[0], d[1], did, diq)
        };
        let tol = Tolerances {
            rtol: 1e-11,
            atol: 1e-12,
            ..Tolerances::default()
        };
        let t_end = 40.0 * tau;
        let y0 = nalgebra::Vector4::new(x0[0], x0[1], from.0, from.1);
        let y = integrate(f, 0.0, y0, t_end, &[], &tol).unwrap();
        let u_end = Inputs {
            v_g,
            i_d: to.0,
            i_q: to.1,
            di_q_dt: 0.0,
        };
        let ideal = integrate(
            |_t, x: &Vec2| m.derivative(x, &u_end),
            0.0,
            jumped,
            t_end,
            &[],
            &tol,
        )
        .unwrap();
        (Vec2::new(y[0], y[1]) - ideal).norm()
    }

    /// A first-order current loop `di/dt = (i_ref − i)/τ` (equal τ on both
    /// axes, so the path in (i_d, i_q) is straight) converges, as τ → 0, to
    /// the jump map: for a step of i_q alone and for i_d and i_q together.
    #[test]
    fn first_order_current_loop_converges_to_the_jump_map() {
        let (p, _) = table1();
        let m = PllModel::new(&p);
        let ib = p.base.current_peak_a;
        let vg = p.base.voltage_peak_v;
        let x0 = Vec2::new(0.9, 0.0);
        for (from, to) in [
            ((0.01 * ib, 0.0), (0.01 * ib, -ib)),
            ((ib, 0.0), (0.01 * ib, -ib)),
        ] {
            let jumped = m.jump(&x0, from, to);
            // Integrated over 40 τ, against the jump followed by the same
            // short stretch of ideal dynamics at the final currents.
            let errors: Vec<f64> = [1e-3, 1e-4, 1e-5, 1e-6]
                .iter()
                .map(|&tau| current_loop_error(&m, vg, x0, jumped, (from, to), tau))
                .collect();
            // Error shrinks with τ and, once τ is short against the PLL's
            // own dynamics, at first order (the Dirac smeared over τ):
            // measured ratios 0.56, 0.10, 0.10 for the i_q step.
            assert!(errors.windows(2).all(|w| w[1] < 0.6 * w[0]), "{errors:?}");
            assert!(
                errors[3] / errors[2] < 0.15 && errors[2] / errors[1] < 0.15,
                "{errors:?}"
            );
            assert!(errors[3] < 0.03 * (jumped - x0).norm(), "{errors:?}");
        }
    }

    fn limited(p: &SystemParams, hz: f64) -> PllModel {
        PllModel {
            omega_limit_rad_s: Some(2.0 * PI * hz),
            ..PllModel::new(p)
        }
    }

    /// The paper's fault inputs, SI.
    fn fault_inputs(p: &SystemParams) -> Inputs {
        let ib = p.base.current_peak_a;
        Inputs {
            v_g: 0.3 * p.base.voltage_peak_v,
            i_d: 0.01 * ib,
            i_q: -ib,
            di_q_dt: 0.0,
        }
    }

    /// Inside the limit the limited field is the unlimited one, bit for bit;
    /// beyond it δ̇ = ±ω_max and ξ̇ = (k_i/k_p)(±ω_max − ξ); continuous across.
    #[test]
    fn limited_vector_field_inside_at_and_beyond_the_limit() {
        let (p, _) = table1();
        let free = PllModel::new(&p);
        let m = limited(&p, 3.0);
        let lim = 2.0 * PI * 3.0;
        let u = fault_inputs(&p);
        let mut beyond = 0;
        for &delta in &[-2.0, -0.5, 0.3, 1.0, 2.9] {
            for k in -40..=40 {
                // ξ from ω_u = k rad/s at this δ.
                let x = Vec2::new(delta, free.xi_from_omega(delta, k as f64, &u));
                let w = free.omega(&x, &u);
                let (f0, f1) = (free.derivative(&x, &u), m.derivative(&x, &u));
                if w.abs() <= lim {
                    assert_eq!(f0, f1, "ω_u {w}");
                } else {
                    beyond += 1;
                    let ws = lim.copysign(w);
                    assert_eq!(f1[0], ws);
                    assert!((f1[1] - m.ki / m.kp * (ws - x[1])).abs() < 1e-12 * f1[1].abs());
                    assert_eq!(m.limited_omega(&x, &u), ws);
                }
            }
            // Continuous at the kink: ω_u = lim (1 ± 1e-9).
            for sign in [-1.0, 1.0] {
                let at =
                    |w: f64| m.derivative(&Vec2::new(delta, free.xi_from_omega(delta, w, &u)), &u);
                let (a, b) = (at(sign * lim * (1.0 - 1e-9)), at(sign * lim * (1.0 + 1e-9)));
                assert!((a - b).norm() < 1e-6 * a.norm(), "{a} vs {b}");
            }
        }
        assert!(beyond > 100);
        // The chart and the equilibria do not change.
        let pt = Vec2::new(0.4, 50.0);
        assert_eq!(m.state(&pt, &u), free.state(&pt, &u));
        assert_eq!(m.equilibria(&u).unwrap(), free.equilibria(&u).unwrap());
    }

    /// A first-order current loop with the limiter converges, as τ → 0, to
    /// the limiter's jump map: the identity on (δ, ξ) (the Dirac in v_q
    /// saturates the PLL, which bounds δ̇ and ξ̇).
    #[test]
    fn with_the_limiter_a_fast_current_loop_converges_to_no_jump() {
        let (p, _) = table1();
        let m = limited(&p, 5.0);
        let ib = p.base.current_peak_a;
        let vg = p.base.voltage_peak_v;
        let x0 = Vec2::new(0.9, 0.0);
        let unlimited_jump = PllModel::new(&p).jump(&x0, (0.01 * ib, 0.0), (0.01 * ib, -ib));
        for (from, to) in [
            ((0.01 * ib, 0.0), (0.01 * ib, -ib)),
            ((ib, 0.0), (0.01 * ib, -ib)),
            ((0.01 * ib, -ib), (0.01 * ib, 0.0)),
        ] {
            assert_eq!(m.jump(&x0, from, to), x0);
            let errors: Vec<f64> = [1e-3, 1e-4, 1e-5, 1e-6]
                .iter()
                .map(|&tau| current_loop_error(&m, vg, x0, x0, (from, to), tau))
                .collect();
            // The PLL saturates for about τ·ln(k_p W/(τ ω_max)) (W the Dirac's
            // weight), so δ and ξ move O(τ ln 1/τ): measured 0.45, 0.45,
            // 0.074, 0.010 for the i_q step; the unlimited jump is 2.2 away.
            assert!(errors[1..].windows(2).all(|w| w[1] < w[0]), "{errors:?}");
            assert!(errors[3] < 0.2 * errors[2], "{errors:?}");
            assert!(
                errors[3] < 0.01 * (unlimited_jump - x0).norm(),
                "{errors:?}"
            );
        }
    }

    /// The final system's plane velocity, saturated or not, is the time
    /// derivative of the chart along the limited flow.
    #[test]
    fn limited_plane_velocity_is_the_chart_along_the_flow() {
        let (p, sc) = table1();
        let mut p3 = p;
        p3.pll.freq_limit_rad_s = Some(2.0 * PI * 3.0);
        let sys = PostFault::new(&p3, &sc, 28.4e3).unwrap();
        assert_eq!(sys.model.omega_limit_rad_s, p3.pll.freq_limit_rad_s);
        let t = 10.0; // after the ramp: the final inputs
        for pt in [
            Vec2::new(0.5, 5.0),
            Vec2::new(0.5, 30.0),
            Vec2::new(-2.0, -40.0),
            Vec2::new(2.5, 19.0),
        ] {
            let x = sys.from_plane(t, &pt);
            let f = sys.derivative(t, &x);
            let h = 1e-7;
            let fd = (sys.to_plane(t, &(x + h * f)) - sys.to_plane(t, &(x - h * f))) / (2.0 * h);
            let v = sys.plane_velocity_final(&pt);
            assert!((fd - v).norm() < 1e-5 * v.norm(), "{pt}: {fd} vs {v}");
        }
    }

    /// Dormand–Prince's error control across the kink: trajectories that
    /// enter and leave the limit converge with the tolerance to a tight reference.
    #[test]
    fn the_integrator_resolves_the_limiters_kink() {
        use crate::integration::{integrate, Tolerances};
        let (p, _) = table1();
        let m = limited(&p, 1.0);
        let u = Inputs {
            v_g: p.base.voltage_peak_v,
            i_d: p.base.current_peak_a,
            i_q: 0.0,
            di_q_dt: 0.0,
        };
        // 0.6 rad off the equilibrium: the oscillation hits ±1 Hz several times.
        let x0 = m.state(
            &Vec2::new(m.equilibria(&u).unwrap().stable_delta_rad + 0.9, 0.0),
            &u,
        );
        let run = |rtol: f64| {
            let tol = Tolerances {
                rtol,
                atol: rtol * 1e-2,
                ..Tolerances::default()
            };
            integrate(|_t, x: &Vec2| m.derivative(x, &u), 0.0, x0, 1.0, &[], &tol).unwrap()
        };
        // Count the kink crossings on a 1 ms grid.
        let mut crossings = 0;
        let mut x = x0;
        let mut was = false;
        for _ in 0..1000 {
            x = integrate(
                |_t, x: &Vec2| m.derivative(x, &u),
                0.0,
                x,
                1e-3,
                &[],
                &Tolerances::default(),
            )
            .unwrap();
            let sat = m.omega(&x, &u).abs() > m.omega_limit_rad_s.unwrap();
            crossings += usize::from(sat != was);
            was = sat;
        }
        assert!(
            crossings >= 2,
            "the trajectory crosses the kink {crossings} times"
        );
        let reference = run(1e-13);
        let errs: Vec<f64> = [1e-6, 1e-8, 1e-10]
            .iter()
            .map(|&r| (run(r) - reference).norm())
            .collect();
        eprintln!("{crossings} kink crossings; errors at rtol 1e-6, 1e-8, 1e-10: {errs:?}");
        assert!(
            errs[0] < 1e-3 && errs[1] < 1e-5 && errs[2] < 1e-7,
            "{errs:?}"
        );
    }

    #[test]
    fn impossible_operating_points_are_errors() {
        let (p, mut sc) = table1();
        sc.post_fault.i_d_a *= 2.0; // γ > 1 on SCR 1.2
        assert!(matches!(
            PostFault::new(&p, &sc, 28.4e3),
            Err(Error::NoEquilibrium(_))
        ));
        let (p, sc) = table1();
        assert!(PostFault::new(&p, &sc, -1.0).is_err());
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0, -PI, -3.0, 0.0, PI, 4.0, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI);
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-9
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9
            );
        }
    }
}

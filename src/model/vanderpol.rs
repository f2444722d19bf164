//! The reversed Van der Pol system, the paper's eq. (5):
//!
//! $$ \dot x_1 = -x_2, \qquad \dot x_2 = x_1 - x_2 (1 - x_1^2) $$
//!
//! Its origin is stable and its region of attraction is bounded by the
//! (μ = 1) Van der Pol limit cycle, max |x₁| = 2.00862. A test case for the
//! engine that has nothing to do with the PLL.

use super::{Mat2, PlanarSystem, Vec2};

/// The reversed Van der Pol oscillator (autonomous, dimensionless).
#[derive(Debug, Clone, Copy, Default)]
pub struct ReversedVanDerPol;

impl PlanarSystem for ReversedVanDerPol {
    fn derivative(&self, _t: f64, x: &Vec2) -> Vec2 {
        Vec2::new(-x[1], x[0] - x[1] * (1.0 - x[0] * x[0]))
    }
    fn equilibrium_plane(&self) -> Vec2 {
        Vec2::zeros()
    }
    fn jacobian_plane(&self) -> Mat2 {
        Mat2::new(0.0, -1.0, 1.0, -1.0)
    }
    fn plane_velocity_final(&self, p: &Vec2) -> Vec2 {
        self.derivative(0.0, p)
    }
}

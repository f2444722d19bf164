//! Models: the planar systems the TLRoA engine works on.
//!
//! The engine needs very little of a model: a vector field that may depend on
//! time (the post-fault ramp), the instants where the inputs are not smooth
//! (so the integrator stops exactly there), and a *chart* between the state
//! the model integrates in and the plane the Lyapunov ellipse and the TLRoA
//! are drawn in. For the PLL the state is (δ, ξ) and the plane is (δ, ω);
//! for Van der Pol both are (x₁, x₂).

pub mod params;
pub mod pll;
pub mod space;
pub mod vanderpol;

pub use params::{
    GridParams, Level, OperatingPoint, Overrides, PerUnitBase, PllGains, Scenario, Settings,
    SystemParams,
};
pub use pll::{Inputs, PllModel, PostFault};
pub use vanderpol::ReversedVanDerPol;

use crate::integration::{lane_by_lane, Lanes};

/// A point of a planar system.
pub type Vec2 = nalgebra::Vector2<f64>;
/// A 2×2 matrix (Jacobians, Lyapunov matrices).
pub type Mat2 = nalgebra::Matrix2<f64>;

/// A time-varying planar system, as the TLRoA engine sees it.
///
/// Time `t` is in seconds from the instant the TLRoA is drawn at (the
/// clearing instant for the PLL). The final inputs hold from the last
/// breakpoint on, and [`PlanarSystem::equilibrium_plane`] is the equilibrium
/// of that final, autonomous system.
pub trait PlanarSystem: Sync {
    /// Time derivative of the state at `t`.
    fn derivative(&self, t: f64, x: &Vec2) -> Vec2;

    /// [`Self::derivative`] at four (t, x) at once, lane by lane (front
    /// tracking advances its points four abreast). This default asks
    /// `derivative` lane by lane; a model whose field has a vectorised form
    /// gives it (the PLL: the `sin` of four angles at once).
    fn derivative_lanes(&self, t: Lanes, x: [Lanes; 2]) -> [Lanes; 2] {
        lane_by_lane(|t, x| self.derivative(t, x), t, x)
    }

    /// Instants (s, ascending) where the inputs have a kink or a step.
    fn breakpoints(&self) -> &[f64] {
        &[]
    }

    /// State to plane coordinates at time `t`.
    fn to_plane(&self, _t: f64, x: &Vec2) -> Vec2 {
        *x
    }

    /// Plane coordinates to state at time `t` (inverse of [`Self::to_plane`]).
    #[allow(clippy::wrong_self_convention)]
    fn from_plane(&self, _t: f64, p: &Vec2) -> Vec2 {
        *p
    }

    /// The stable equilibrium of the final system, in plane coordinates.
    fn equilibrium_plane(&self) -> Vec2;

    /// Jacobian of the final system's vector field in plane coordinates at
    /// the equilibrium (the `A` of `PA + AᵀP + Q = 0`).
    fn jacobian_plane(&self) -> Mat2;

    /// Time derivative of the plane coordinates under the *final* autonomous
    /// system, used to check V̇ < 0 for the automatic Lyapunov level.
    fn plane_velocity_final(&self, p: &Vec2) -> Vec2;

    /// Period of the first plane coordinate, if it is an angle (2π for δ).
    fn period(&self) -> Option<f64> {
        None
    }
}

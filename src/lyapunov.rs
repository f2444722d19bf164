//! Quadratic Lyapunov functions from the linearisation.
//!
//! For a Hurwitz `A`, `PA + AᵀP + Q = 0` has a unique `P ≻ 0` for any
//! `Q ≻ 0`, and `V(x) = xᵀPx` decreases along the linearised flow. Its
//! sublevel set `V ≤ c` is a region of attraction of the *nonlinear* system
//! only as long as `V̇ < 0` holds on it; [`auto_level`] finds the largest such `c`.

use crate::model::{Mat2, PlanarSystem, Vec2};
use crate::Error;
use nalgebra::{DMatrix, DVector};

/// Solve `PA + AᵀP + Q = 0` for an n×n Hurwitz `A` and symmetric `Q`.
///
/// Vectorised as `(I ⊗ Aᵀ + Aᵀ ⊗ I) vec(P) = −vec(Q)` and solved by LU:
/// exact for the small n this engine meets (n ≤ ~20).
pub fn solve_lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, Error> {
    let n = a.nrows();
    if a.ncols() != n || q.nrows() != n || q.ncols() != n {
        return Err(Error::Config(format!(
            "Lyapunov equation needs square A and Q of one size, got {}×{} and {}×{}",
            a.nrows(),
            a.ncols(),
            q.nrows(),
            q.ncols()
        )));
    }
    check_hurwitz(a)?;
    let at = a.transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    let k = eye.kronecker(&at) + at.kronecker(&eye);
    let rhs = -DVector::from_column_slice(q.as_slice());
    let vec_p = k
        .lu()
        .solve(&rhs)
        .ok_or_else(|| Error::NotHurwitz("singular Lyapunov operator".into()))?;
    let p = DMatrix::from_column_slice(n, n, vec_p.as_slice());
    // Symmetrise away rounding.
    Ok((&p + p.transpose()) * 0.5)
}

/// An error unless every eigenvalue of `a` has a negative real part.
pub fn check_hurwitz(a: &DMatrix<f64>) -> Result<(), Error> {
    let ev = a.complex_eigenvalues();
    if ev.iter().all(|l| l.re < 0.0 && l.re.is_finite()) {
        Ok(())
    } else {
        let list: Vec<String> = ev
            .iter()
            .map(|l| format!("{:.4}{:+.4}i", l.re, l.im))
            .collect();
        Err(Error::NotHurwitz(list.join(", ")))
    }
}

/// `V(x) = (x − x̃)ᵀ P (x − x̃)` on the plane of a planar system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadraticLyapunov {
    pub p: Mat2,
    pub center: Vec2,
}

impl QuadraticLyapunov {
    /// From the system's linearisation with the given `Q`.
    pub fn for_system<S: PlanarSystem + ?Sized>(sys: &S, q: &Mat2) -> Result<Self, Error> {
        let a = sys.jacobian_plane();
        let pd = solve_lyapunov(
            &DMatrix::from_column_slice(2, 2, a.as_slice()),
            &DMatrix::from_column_slice(2, 2, q.as_slice()),
        )?;
        Ok(QuadraticLyapunov {
            p: Mat2::from_column_slice(pd.as_slice()),
            center: sys.equilibrium_plane(),
        })
    }

    /// The paper's `V = a x₁² + b x₁x₂ + c x₂²` coefficients `(a, b, c)`.
    pub fn coefficients(&self) -> (f64, f64, f64) {
        (self.p[(0, 0)], 2.0 * self.p[(0, 1)], self.p[(1, 1)])
    }

    /// V at a plane point, taken literally (no 2π images).
    #[inline]
    pub fn value(&self, x: &Vec2) -> f64 {
        let d = x - self.center;
        d.dot(&(self.p * d))
    }

    /// V from the nearest image of the equilibrium when the first coordinate
    /// has period `period`.
    #[inline]
    pub fn value_periodic(&self, x: &Vec2, period: Option<f64>) -> f64 {
        match period {
            None => self.value(x),
            Some(p) => {
                let mut d = x - self.center;
                d[0] -= (d[0] / p).round() * p;
                d.dot(&(self.p * d))
            }
        }
    }

    /// The point of the level curve `V = c` at parameter `theta`:
    /// `x̃ + √c · L⁻ᵀ (cos θ, sin θ)` with `P = L Lᵀ`.
    pub fn level_point(&self, c: f64, theta: f64) -> Vec2 {
        let l = self
            .p
            .cholesky()
            .expect("P from a Hurwitz A and Q ≻ 0 is positive definite")
            .l();
        let u = Vec2::new(theta.cos(), theta.sin());
        let y = l
            .transpose()
            .solve_upper_triangular(&u)
            .expect("L is invertible");
        self.center + y * c.sqrt()
    }

    /// `V̇` along the system's final autonomous flow.
    #[inline]
    pub fn derivative<S: PlanarSystem + ?Sized>(&self, sys: &S, x: &Vec2) -> f64 {
        let d = x - self.center;
        2.0 * d.dot(&(self.p * sys.plane_velocity_final(x)))
    }
}

/// The largest level found on whose sublevel set V̇ < 0, with how it was checked.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AutoLevel {
    /// The level reported (a safety factor below the first V̇ ≥ 0 found).
    pub level: f64,
    /// The smallest V at which V̇ ≥ 0 was found (∞ if none up to the search limit).
    pub first_nonnegative_level: f64,
    /// Directions checked.
    pub directions: usize,
}

/// Search outward along `directions` rays of the ellipse family for the
/// first point where V̇ ≥ 0 (geometric march, then bisection), and report
/// 0.9 × the smallest such V. `max_level` bounds the search.
pub fn auto_level<S: PlanarSystem + ?Sized>(
    sys: &S,
    v: &QuadraticLyapunov,
    directions: usize,
    max_level: f64,
) -> AutoLevel {
    let mut first = f64::INFINITY;
    for k in 0..directions {
        let th = 2.0 * std::f64::consts::PI * k as f64 / directions as f64;
        // March the level c = c0·1.05^j along this ray.
        let mut c_lo = 0.0;
        let mut c = 1e-12;
        let mut found = None;
        while c <= max_level.min(first) {
            let x = v.level_point(c, th);
            if v.derivative(sys, &x) >= 0.0 {
                found = Some(c);
                break;
            }
            c_lo = c;
            c *= 1.05;
        }
        if let Some(mut c_hi) = found {
            for _ in 0..40 {
                let mid = 0.5 * (c_lo + c_hi);
                if v.derivative(sys, &v.level_point(mid, th)) >= 0.0 {
                    c_hi = mid;
                } else {
                    c_lo = mid;
                }
            }
            first = first.min(c_hi);
        }
    }
    let level = if first.is_finite() {
        0.9 * first
    } else {
        max_level
    };
    AutoLevel {
        level,
        first_nonnegative_level: first,
        directions,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::pll::PostFault;
    use crate::model::{ReversedVanDerPol, Settings};

    #[test]
    fn van_der_pol_eq_10_11_gives_p_equal_q() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, -1.0, 1.0, -1.0]);
        let q = DMatrix::from_row_slice(2, 2, &[1.0, -0.5, -0.5, 1.0]);
        let p = solve_lyapunov(&a, &q).unwrap();
        assert!((&p - &q).abs().max() < 1e-12, "{p}");
        let v = QuadraticLyapunov::for_system(&ReversedVanDerPol, &Mat2::new(1.0, -0.5, -0.5, 1.0))
            .unwrap();
        assert_eq!(v.coefficients(), (1.0, -1.0, 1.0));
    }

    #[test]
    fn residual_vanishes_for_a_3x3_system() {
        let a = DMatrix::from_row_slice(3, 3, &[-1.0, 2.0, 0.0, -2.0, -1.0, 0.5, 0.0, 0.0, -3.0]);
        let q = DMatrix::identity(3, 3);
        let p = solve_lyapunov(&a, &q).unwrap();
        let r = &p * &a + a.transpose() * &p + &q;
        assert!(r.abs().max() < 1e-12);
        assert!(p.clone().cholesky().is_some());
    }

    #[test]
    fn non_hurwitz_is_a_clear_error() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 1.0, 0.0]);
        let e = solve_lyapunov(&a, &DMatrix::identity(2, 2)).unwrap_err();
        assert!(matches!(e, Error::NotHurwitz(_)));
        assert!(e.to_string().contains("Hurwitz"));
    }

    fn coefficients(preset: &str) -> (f64, f64, f64) {
        let s = Settings::preset(preset).unwrap();
        let sys = PostFault::new(&s.system(), &s.scenario(), 28.4e3).unwrap();
        QuadraticLyapunov::for_system(&sys, &Mat2::identity())
            .unwrap()
            .coefficients()
    }

    fn within(x: f64, want: f64, rel: f64) -> bool {
        ((x - want) / want).abs() <= rel
    }

    /// Independent check: the coefficients the paper prints beside its
    /// eq. 19 (a, b, c = 49.66, 0.0026, 0.129) for its example converter.
    #[test]
    fn paper_eq19_coefficients_are_the_papers() {
        let (a, b, c) = coefficients("paper-eq19");
        assert!(
            within(a, 49.66, 0.005) && within(b, 0.0026, 0.005) && within(c, 0.129, 0.005),
            "{a} {b} {c}"
        );
    }

    /// Regression values, not an independent check: the paper prints no
    /// coefficients for its Table I converter (SCR 1.2); these are this
    /// program's own output for it, rounded and copied here (the same as
    /// the reference notes' §4). A change means the Lyapunov solve or the
    /// preset changed; the eq. 19 test above is the one compared with the
    /// paper.
    #[test]
    fn paper_table1_coefficients_regression_values() {
        let (a, b, c) = coefficients("paper-table1");
        assert!(
            within(a, 42.14, 0.005) && within(b, 0.00205, 0.005) && within(c, 0.0866, 0.005),
            "{a} {b} {c}"
        );
    }

    #[test]
    fn level_points_lie_on_the_level_and_auto_level_is_checked() {
        let v = QuadraticLyapunov::for_system(&ReversedVanDerPol, &Mat2::new(1.0, -0.5, -0.5, 1.0))
            .unwrap();
        for k in 0..16 {
            let x = v.level_point(0.7, k as f64 * 0.4);
            assert!((v.value(&x) - 0.7).abs() < 1e-12);
        }
        let auto = auto_level(&ReversedVanDerPol, &v, 360, 100.0);
        // V̇ ≥ 0 somewhere on a larger level, and never below the reported one.
        assert!(auto.first_nonnegative_level.is_finite());
        for k in 0..720 {
            for frac in [0.1, 0.5, 0.99] {
                let x = v.level_point(auto.level * frac, k as f64 * 0.0087);
                assert!(v.derivative(&ReversedVanDerPol, &x) < 0.0);
            }
        }
    }
}

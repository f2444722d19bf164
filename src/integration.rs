//! Adaptive Dormand–Prince 5(4) integration with dense output.
//!
//! Hand-written rather than taken from `ode_solvers` (0.6): the engine needs
//! every solution to stop *exactly* at input breakpoints (the end of the
//! ramp, where the vector field has a kink) with one-sided evaluations on
//! each side, to run backwards, to advance a solution on its own steps
//! across calls and read it between them from the dense output ([`Run`]:
//! front tracking advances a thousand solutions interval by interval), and to
//! allocate nothing per step; `ode_solvers`' `Dopri5` stores every step in
//! `Vec`s and has no breakpoint stops. No side-by-side timing was made;
//! `benches/engine.rs` measures this one.
//!
//! Reference: Hairer, Nørsett, Wanner, *Solving ODEs I*, §II.5 (DOPRI5 and
//! its continuous extension of order 4).

use nalgebra::SVector;
use wide::{CmpGe, CmpGt, CmpLe, CmpLt};

/// Four f64 lanes: [`runs_at`] advances four solutions abreast.
pub type Lanes = wide::f64x4;
/// A planar state.
pub type Planar = SVector<f64, 2>;

/// A planar field `f` at four (t, x), lane by lane: the four-abreast form
/// of a field that has no vectorised one.
pub fn lane_by_lane(f: impl Fn(f64, &Planar) -> Planar, t: Lanes, x: [Lanes; 2]) -> [Lanes; 2] {
    let (t, a, b) = (t.to_array(), x[0].to_array(), x[1].to_array());
    let mut o = [[0.0; 4]; 2];
    for l in 0..4 {
        let d = f(t[l], &Planar::new(a[l], b[l]));
        (o[0][l], o[1][l]) = (d[0], d[1]);
    }
    [Lanes::new(o[0]), Lanes::new(o[1])]
}

/// Error control and limits of one integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component (in the state's units).
    pub atol: f64,
    /// Largest step [s]; `f64::INFINITY` for none.
    pub h_max: f64,
    /// Steps (accepted + rejected) before giving up.
    pub max_steps: usize,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances {
            rtol: 1e-8,
            atol: 1e-10,
            h_max: f64::INFINITY,
            max_steps: 200_000,
        }
    }
}

/// Why an integration stopped short.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IntegrationError {
    #[error("step size underflow at t = {t:.6} s (the solution is not smooth or escapes)")]
    StepUnderflow { t: f64 },
    #[error("more than {max_steps} steps before t = {t:.6} s")]
    TooManySteps { t: f64, max_steps: usize },
    #[error("the solution is not finite at t = {t:.6} s")]
    NotFinite { t: f64 },
}

/// One accepted step with its continuous extension.
#[derive(Debug, Clone, Copy)]
pub struct DenseStep<const N: usize> {
    pub t0: f64,
    pub t1: f64,
    r: [SVector<f64, N>; 5],
}

impl<const N: usize> DenseStep<N> {
    /// The solution at `t` within `[t0, t1]` (4th-order interpolant).
    #[inline]
    pub fn at(&self, t: f64) -> SVector<f64, N> {
        let th = (t - self.t0) / (self.t1 - self.t0);
        let th1 = 1.0 - th;
        let r = &self.r;
        r[0] + (r[1] + (r[2] + (r[3] + r[4] * th1) * th) * th1) * th
    }
}

/// ln 10⁻⁴: the PI controller's floor on the previous step's error. Its
/// powers err^−0.17 · err_prev^0.04 are formed as one `exp` of logarithms
/// (`powf` twice per step was 11 % of a TLRoA's instructions).
const LN_1E_4: f64 = -9.210_340_371_976_184;

/// PI step-size control after an accepted step (Hairer's β = 0.04): the
/// factor for the next step and the new ln of the previous error.
#[inline]
fn accepted_factor(err: f64, ln_err_prev: f64, reject_last: bool) -> (f64, f64) {
    let ln_err = err.max(1e-10).ln();
    let fac = 0.9 * (-0.17 * ln_err + 0.04 * ln_err_prev).exp();
    (
        fac.clamp(0.2, if reject_last { 1.0 } else { 10.0 }),
        ln_err.max(LN_1E_4),
    )
}

/// The step-size factor after a rejected step (`err` > 1).
#[inline]
fn rejected_factor(err: f64) -> f64 {
    (0.9 * err.powf(-0.2)).clamp(0.2, 1.0)
}

// Dormand–Prince coefficients.
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const A71: f64 = 35.0 / 384.0;
const A73: f64 = 500.0 / 1113.0;
const A74: f64 = 125.0 / 192.0;
const A75: f64 = -2187.0 / 6784.0;
const A76: f64 = 11.0 / 84.0;
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;
const D1: f64 = -12715105075.0 / 11282082432.0;
const D3: f64 = 87487479700.0 / 32700410799.0;
const D4: f64 = -10690763975.0 / 1880347072.0;
const D5: f64 = 701980252875.0 / 199316789632.0;
const D6: f64 = -1453857185.0 / 822651844.0;
const D7: f64 = 69997945.0 / 29380423.0;

/// Integrate `dx/dt = f(t, x)` from `(t0, x0)` to `t1` (either direction),
/// restarting exactly at every breakpoint (ascending) strictly between them.
/// Returns `x(t1)`.
pub fn integrate<const N: usize, F>(
    f: F,
    t0: f64,
    x0: SVector<f64, N>,
    t1: f64,
    breakpoints: &[f64],
    tol: &Tolerances,
) -> Result<SVector<f64, N>, IntegrationError>
where
    F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    drive::<N, F, _, false>(f, t0, x0, t1, breakpoints, tol, None, |_| {}).map(|r| r.0)
}

/// As [`integrate`], starting with step size `h0` (e.g. the last step of a
/// previous call on the same solution) and returning the last step size too:
/// for a solution advanced interval by interval without losing its step.
#[allow(clippy::too_many_arguments)]
pub fn integrate_resuming<const N: usize, F>(
    f: F,
    t0: f64,
    x0: SVector<f64, N>,
    t1: f64,
    breakpoints: &[f64],
    tol: &Tolerances,
    h0: Option<f64>,
) -> Result<(SVector<f64, N>, f64), IntegrationError>
where
    F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    drive::<N, F, _, false>(f, t0, x0, t1, breakpoints, tol, h0, |_| {})
}

/// As [`integrate`], and call `observe` with every accepted step and its
/// continuous extension (the extension costs one more combination of the
/// stages per step, so it is only formed here).
pub fn integrate_dense<const N: usize, F, O>(
    f: F,
    t0: f64,
    x0: SVector<f64, N>,
    t1: f64,
    breakpoints: &[f64],
    tol: &Tolerances,
    observe: O,
) -> Result<SVector<f64, N>, IntegrationError>
where
    F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    O: FnMut(&DenseStep<N>),
{
    drive::<N, F, O, true>(f, t0, x0, t1, breakpoints, tol, None, observe).map(|r| r.0)
}

#[allow(clippy::too_many_arguments)]
fn drive<const N: usize, F, O, const DENSE: bool>(
    f: F,
    t0: f64,
    x0: SVector<f64, N>,
    t1: f64,
    breakpoints: &[f64],
    tol: &Tolerances,
    h0: Option<f64>,
    mut observe: O,
) -> Result<(SVector<f64, N>, f64), IntegrationError>
where
    F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    O: FnMut(&DenseStep<N>),
{
    let dir = if t1 >= t0 { 1.0 } else { -1.0 };
    let inside = |b: &f64| (b - t0) * dir > 0.0 && (t1 - b) * dir > 0.0;
    // Breakpoints are ascending: walk them forwards or backwards with the
    // direction of travel, then finish at t1. No allocation on this path.
    let forward = breakpoints.iter().filter(|b| dir > 0.0 && inside(b));
    let backward = breakpoints.iter().rev().filter(|b| dir < 0.0 && inside(b));
    let mut t = t0;
    let mut x = x0;
    let mut h_prev: Option<f64> = h0;
    let mut steps = 0usize;
    for &seg_end in forward.chain(backward).chain(std::iter::once(&t1)) {
        let (xe, h) = segment::<N, F, O, DENSE>(
            &f,
            t,
            x,
            seg_end,
            dir,
            tol,
            h_prev,
            &mut steps,
            &mut observe,
        )?;
        x = xe;
        t = seg_end;
        h_prev = Some(h);
    }
    Ok((x, h_prev.unwrap_or(0.0)))
}

/// Integrate one smooth segment; returns the end state and the last step size.
#[allow(clippy::too_many_arguments)]
fn segment<const N: usize, F, O, const DENSE: bool>(
    f: &F,
    t0: f64,
    x0: SVector<f64, N>,
    t1: f64,
    dir: f64,
    tol: &Tolerances,
    h_hint: Option<f64>,
    steps: &mut usize,
    observe: &mut O,
) -> Result<(SVector<f64, N>, f64), IntegrationError>
where
    F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    O: FnMut(&DenseStep<N>),
{
    let span = (t1 - t0).abs();
    // A segment shorter than the rounding of its ends (a breakpoint met by
    // a start time that was shifted onto it) has nothing to integrate.
    if span <= 4.0 * f64::EPSILON * t0.abs().max(t1.abs()) {
        return Ok((x0, h_hint.unwrap_or(0.0)));
    }
    let seg = (t0.min(t1), t0.max(t1));
    let f = |s: f64, y: &SVector<f64, N>| f(inner(seg, s), y);
    let mut t = t0;
    let mut x = x0;
    let mut k1 = f(t, &x);
    let mut h = match h_hint {
        Some(h) if h > 0.0 => h,
        _ => initial_step(&f, t, &x, &k1, dir, tol),
    }
    .min(tol.h_max)
    .min(span);
    let mut ln_err_prev: f64 = LN_1E_4;
    let mut reject_last = false;
    loop {
        *steps += 1;
        if *steps > tol.max_steps {
            return Err(IntegrationError::TooManySteps {
                t,
                max_steps: tol.max_steps,
            });
        }
        let remaining = (t1 - t).abs();
        let last = h >= remaining * (1.0 - 1e-12);
        // The step the controller wanted, before cutting it to the end.
        let h_wanted = h;
        if last {
            h = remaining;
        }
        let hs = h * dir;
        let t_new = if last { t1 } else { t + hs };
        let st = attempt(&f, t, &x, &k1, hs, t_new, tol);
        let (x_new, k7, err) = (st.x_new, st.k7, st.err);
        if !err.is_finite() || !x_new.iter().all(|v| v.is_finite()) {
            // Treat as a rejection with a hard shrink; give up if the step is already tiny.
            h *= 0.1;
            reject_last = true;
            if h < 1e-14 * t.abs().max(1.0) {
                return Err(IntegrationError::NotFinite { t });
            }
            continue;
        }
        if err <= 1.0 {
            if DENSE {
                observe(&st.dense(t, t_new, &x, &k1, hs));
            }
            t = t_new;
            x = x_new;
            k1 = k7;
            let fac;
            (fac, ln_err_prev) = accepted_factor(err, ln_err_prev, reject_last);
            reject_last = false;
            if last {
                // Hand on the step the controller would take next.
                return Ok((x, (h_wanted.max(h) * fac).min(tol.h_max)));
            }
            h = (h * fac).min(tol.h_max);
        } else {
            h *= rejected_factor(err);
            reject_last = true;
        }
        if h < 1e-14 * t.abs().max(1.0) {
            return Err(IntegrationError::StepUnderflow { t });
        }
    }
}

/// One attempted Dormand–Prince step: the new state, its derivative (the
/// next step's first stage), the scaled error, and the stages the dense
/// output needs.
struct Attempt<const N: usize> {
    x_new: SVector<f64, N>,
    k7: SVector<f64, N>,
    err: f64,
    k3: SVector<f64, N>,
    k4: SVector<f64, N>,
    k5: SVector<f64, N>,
    k6: SVector<f64, N>,
}

#[inline(always)]
fn attempt<const N: usize, F>(
    f: &F,
    t: f64,
    x: &SVector<f64, N>,
    k1: &SVector<f64, N>,
    hs: f64,
    t_new: f64,
    tol: &Tolerances,
) -> Attempt<N>
where
    F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    let (x, k1) = (*x, *k1);
    let k2 = f(t + C2 * hs, &(x + k1 * (A21 * hs)));
    let k3 = f(t + C3 * hs, &(x + (k1 * A31 + k2 * A32) * hs));
    let k4 = f(t + C4 * hs, &(x + (k1 * A41 + k2 * A42 + k3 * A43) * hs));
    let k5 = f(
        t + C5 * hs,
        &(x + (k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54) * hs),
    );
    let k6 = f(
        t + hs,
        &(x + (k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65) * hs),
    );
    let x_new = x + (k1 * A71 + k3 * A73 + k4 * A74 + k5 * A75 + k6 * A76) * hs;
    let k7 = f(t_new, &x_new);
    let e = (k1 * E1 + k3 * E3 + k4 * E4 + k5 * E5 + k6 * E6 + k7 * E7) * hs;
    let mut err = 0.0;
    for i in 0..N {
        let r = e[i] / (tol.atol + tol.rtol * x[i].abs().max(x_new[i].abs()));
        err += r * r;
    }
    Attempt {
        x_new,
        k7,
        err: (err / N as f64).sqrt(),
        k3,
        k4,
        k5,
        k6,
    }
}

impl<const N: usize> Attempt<N> {
    /// The accepted step's continuous extension.
    #[inline]
    fn dense(
        &self,
        t: f64,
        t_new: f64,
        x: &SVector<f64, N>,
        k1: &SVector<f64, N>,
        hs: f64,
    ) -> DenseStep<N> {
        let (x, k1) = (*x, *k1);
        let (k3, k4, k5, k6, k7) = (self.k3, self.k4, self.k5, self.k6, self.k7);
        let dx = self.x_new - x;
        let r3 = k1 * hs - dx;
        let r4 = dx - k7 * hs - r3;
        let r5 = (k1 * D1 + k3 * D3 + k4 * D4 + k5 * D5 + k6 * D6 + k7 * D7) * hs;
        DenseStep {
            t0: t,
            t1: t_new,
            r: [x, dx, r3, r4, r5],
        }
    }
}

/// A solution advanced on its own steps across many calls, as front
/// tracking advances a thousand of them interval by interval: a call asks
/// for the solution at an instant and gets it from the continuous
/// extension of the step that passed it, so the steps need not end there
/// (stopping every solution exactly at every interval's end cost a
/// shortened step and a fresh first stage per solution and interval). Its
/// steps never pass `stop`, the end of its smooth segment (a breakpoint,
/// or the end of the integration), where they end exactly.
#[derive(Debug, Clone, Copy)]
pub struct Run<const N: usize> {
    /// Time and state at the end of the last accepted step.
    t: f64,
    x: SVector<f64, N>,
    /// f(t, x): the next step's first stage.
    k1: SVector<f64, N>,
    /// The step the controller takes next.
    h: f64,
    /// ln of the last accepted step's error (at least ln 10⁻⁴).
    ln_err_prev: f64,
    /// The smooth segment (lo, hi) the run lives in, and its direction.
    seg: (f64, f64),
    dir: f64,
    /// The last accepted step (it covers the instants passed last).
    last: Option<DenseStep<N>>,
}

impl<const N: usize> Run<N> {
    /// Start at `(t, x)`, heading for `stop` (the end of the smooth
    /// segment whose other end is `other`), with step size `h0` if given.
    pub fn start<F>(
        f: F,
        t: f64,
        x: SVector<f64, N>,
        stop: f64,
        other: f64,
        h0: Option<f64>,
        tol: &Tolerances,
    ) -> Self
    where
        F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        let dir = if stop >= t { 1.0 } else { -1.0 };
        let seg = (stop.min(other), stop.max(other));
        let f = |s: f64, y: &SVector<f64, N>| f(inner(seg, s), y);
        let k1 = f(t, &x);
        let h = match h0 {
            Some(h) if h > 0.0 => h,
            _ => initial_step(&f, t, &x, &k1, dir, tol),
        }
        .min(tol.h_max);
        Run {
            t,
            x,
            k1,
            h,
            ln_err_prev: LN_1E_4,
            seg,
            dir,
            last: None,
        }
    }

    /// The end of the run's smooth segment in its direction.
    pub fn stop(&self) -> f64 {
        if self.dir > 0.0 {
            self.seg.1
        } else {
            self.seg.0
        }
    }

    /// The step size the run takes next.
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// The solution at `t_out` (between the run's time and its stop), the
    /// run stepped on until it has passed `t_out` or ended at the stop.
    pub fn at<F>(
        &mut self,
        f: F,
        t_out: f64,
        tol: &Tolerances,
    ) -> Result<SVector<f64, N>, IntegrationError>
    where
        F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        let seg = self.seg;
        let f = |s: f64, y: &SVector<f64, N>| f(inner(seg, s), y);
        let mut steps = 0usize;
        let mut reject_last = false;
        // Passed already: in the last step (or at its end).
        while (t_out - self.t) * self.dir > 0.0 {
            let (hs, t_new, last) = self.next_step(&mut steps, tol)?;
            let st = attempt(&f, self.t, &self.x, &self.k1, hs, t_new, tol);
            if self.take(st, hs, t_new, &mut reject_last, tol)? && last {
                break;
            }
        }
        self.read(t_out)
    }

    /// The next attempt's signed step, end time, and whether it ends at the
    /// stop; counts it against `tol.max_steps`.
    #[inline]
    fn next_step(
        &self,
        steps: &mut usize,
        tol: &Tolerances,
    ) -> Result<(f64, f64, bool), IntegrationError> {
        *steps += 1;
        if *steps > tol.max_steps {
            return Err(IntegrationError::TooManySteps {
                t: self.t,
                max_steps: tol.max_steps,
            });
        }
        let stop = self.stop();
        let remaining = (stop - self.t).abs();
        let mut h = self.h.min(tol.h_max);
        let last = h >= remaining * (1.0 - 1e-12);
        if last {
            h = remaining;
        }
        let hs = h * self.dir;
        Ok((hs, if last { stop } else { self.t + hs }, last))
    }

    /// Accept or reject an attempt of signed step `hs` ending at `t_new`;
    /// true if it was accepted.
    #[inline]
    fn take(
        &mut self,
        st: Attempt<N>,
        hs: f64,
        t_new: f64,
        reject_last: &mut bool,
        tol: &Tolerances,
    ) -> Result<bool, IntegrationError> {
        let (t, h) = (self.t, hs.abs());
        let err = st.err;
        if !err.is_finite() || !st.x_new.iter().all(|v| v.is_finite()) {
            self.h = h * 0.1;
            *reject_last = true;
            if self.h < 1e-14 * t.abs().max(1.0) {
                return Err(IntegrationError::NotFinite { t });
            }
            return Ok(false);
        }
        let accepted = err <= 1.0;
        if accepted {
            self.last = Some(st.dense(t, t_new, &self.x, &self.k1, hs));
            self.t = t_new;
            self.x = st.x_new;
            self.k1 = st.k7;
            let fac;
            (fac, self.ln_err_prev) = accepted_factor(err, self.ln_err_prev, *reject_last);
            *reject_last = false;
            // A step cut to the stop hands on the one it would have taken.
            self.h = (self.h.max(h) * fac).min(tol.h_max);
        } else {
            self.h = h * rejected_factor(err);
            *reject_last = true;
        }
        if self.h < 1e-14 * self.t.abs().max(1.0) {
            return Err(IntegrationError::StepUnderflow { t: self.t });
        }
        Ok(accepted)
    }

    /// The solution at `t_out`, which the last step has passed or reached.
    fn read(&self, t_out: f64) -> Result<SVector<f64, N>, IntegrationError> {
        let dir = self.dir;
        if t_out == self.t {
            return Ok(self.x);
        }
        match &self.last {
            Some(s) if (t_out - s.t0) * dir >= 0.0 && (s.t1 - t_out) * dir >= 0.0 => {
                Ok(s.at(t_out))
            }
            // Before the last step (asked for an instant already passed):
            // not how the run is used.
            _ => panic!(
                "Run::at({t_out}) outside its last step (run at {}, stop {})",
                self.t,
                self.stop()
            ),
        }
    }
}

/// Advance planar runs to `t_out` four abreast; returns their states there
/// and the vector-field evaluations made for them.
///
/// Each lane steps its own run with its own step size, by the algorithm of
/// [`Run::at`] (the same stages in the same order; the step control's `ln`
/// and `exp` are `wide`'s, so steps and states agree with `Run::at`'s to
/// rounding, 10⁻¹⁰ in the test), and takes up the next run once its run has
/// passed `t_out`. `f` evaluates the field at four
/// (t, x) at once: a vectorised field (`sin` of four angles) made front
/// tracking about twice as fast as one solution at a time.
pub fn runs_at<F>(
    f: F,
    runs: &mut [&mut Run<2>],
    t_out: f64,
    tol: &Tolerances,
) -> Result<(Vec<SVector<f64, 2>>, usize), IntegrationError>
where
    F: Fn(Lanes, [Lanes; 2]) -> [Lanes; 2],
{
    let t_outs = vec![t_out; runs.len()];
    runs_to(f, runs, &t_outs, tol)
}

/// Integrate planar solutions, each from its own `(t0, x0)` and first step,
/// to a common `t1`, four abreast: for each, the steps of
/// [`integrate_resuming`] (restarting exactly at every breakpoint between,
/// the last step cut to end at `t1`). Returns `(x(t1), last step)` of each
/// and the evaluations of `g` (those of `f`, one or two per start, are the
/// caller's to count).
pub fn integrate_many<F, G>(
    f: F,
    g: G,
    jobs: &[(f64, Planar, Option<f64>)],
    t1: f64,
    breakpoints: &[f64],
    tol: &Tolerances,
) -> Result<(Vec<(Planar, f64)>, usize), IntegrationError>
where
    F: Fn(f64, &Planar) -> Planar,
    G: Fn(Lanes, [Lanes; 2]) -> [Lanes; 2],
{
    let mut cur = jobs.to_vec();
    let mut evaluations = 0;
    loop {
        // Each unfinished solution's next smooth piece: to the nearest
        // breakpoint strictly between, or to t1.
        let (mut which, mut runs, mut stops) = (Vec::new(), Vec::new(), Vec::new());
        for (k, job) in cur.iter_mut().enumerate() {
            let (t, x, h) = *job;
            if t == t1 {
                continue;
            }
            let dir = if t1 >= t { 1.0 } else { -1.0 };
            let stop = breakpoints
                .iter()
                .copied()
                .filter(|&b| (b - t) * dir > 0.0 && (t1 - b) * dir > 0.0)
                .min_by(|a, b| ((a - t) * dir).total_cmp(&((b - t) * dir)))
                .unwrap_or(t1);
            // Shorter than the rounding of its ends: nothing to integrate.
            if (stop - t).abs() <= 4.0 * f64::EPSILON * t.abs().max(stop.abs()) {
                job.0 = stop;
                continue;
            }
            runs.push(Run::start(&f, t, x, stop, t, h, tol));
            which.push(k);
            stops.push(stop);
        }
        if which.is_empty() {
            if cur.iter().all(|j| j.0 == t1) {
                break;
            }
            continue;
        }
        let mut refs: Vec<&mut Run<2>> = runs.iter_mut().collect();
        let (ys, e) = runs_to(&g, &mut refs, &stops, tol)?;
        evaluations += e;
        for (((&k, y), r), &stop) in which.iter().zip(ys).zip(&runs).zip(&stops) {
            cur[k] = (stop, y, Some(r.step_size()));
        }
    }
    Ok((
        cur.into_iter()
            .map(|(_, x, h)| (x, h.unwrap_or(0.0)))
            .collect(),
        evaluations,
    ))
}

/// [`runs_at`] with an instant per run.
///
/// The lanes hold their runs' state in registers from step to step and
/// take or reject attempts with vector arithmetic (the step-size control's
/// `ln` and `exp` too); a run's state goes back into it, with the
/// continuous extension of its last step, only when its lane is done with
/// it. Per lane this is [`Run::at`]'s algorithm.
fn runs_to<F>(
    f: F,
    runs: &mut [&mut Run<2>],
    t_outs: &[f64],
    tol: &Tolerances,
) -> Result<(Vec<Planar>, usize), IntegrationError>
where
    F: Fn(Lanes, [Lanes; 2]) -> [Lanes; 2],
{
    const W: usize = 4;
    let n = runs.len();
    let mut out = vec![Planar::zeros(); n];
    let mut evaluations = 0usize;
    // Lane registers; an idle lane keeps stale values (its results unused).
    let mut busy: [Option<usize>; W] = [None; W];
    let mut steps = [0usize; W];
    let (mut t, mut h, mut ln_prev, mut rejected) = ([0.0; W], [0.0; W], [0.0; W], [0.0; W]);
    let (mut x, mut k1) = ([[0.0; W]; 2], [[0.0; W]; 2]);
    let (mut dir, mut stop, mut t_out) = ([1.0; W], [0.0; W], [0.0; W]);
    // Stage times are kept in [a, b] (`inner`).
    let (mut a, mut b) = ([0.0; W], [0.0; W]);
    let mut next = 0usize;
    let s = Lanes::splat;
    let lanes = |v: &[f64; W]| Lanes::new(*v);
    loop {
        // Idle lanes take up runs that still have to step.
        for l in 0..W {
            while busy[l].is_none() && next < n {
                let k = next;
                next += 1;
                let r = &runs[k];
                if (t_outs[k] - r.t) * r.dir <= 0.0 {
                    out[k] = r.read(t_outs[k])?;
                    continue;
                }
                busy[l] = Some(k);
                steps[l] = 0;
                (t[l], h[l], ln_prev[l], rejected[l]) = (r.t, r.h, r.ln_err_prev, 0.0);
                for i in 0..2 {
                    (x[i][l], k1[i][l]) = (r.x[i], r.k1[i]);
                }
                (dir[l], stop[l], t_out[l]) = (r.dir, r.stop(), t_outs[k]);
                let (lo, hi) = r.seg;
                let eps = 1e-12 * lo.abs().max(hi.abs()).max(1.0);
                (a[l], b[l]) = if lo + eps < hi - eps {
                    (lo + eps, hi - eps)
                } else {
                    (0.5 * (lo + hi), 0.5 * (lo + hi))
                };
            }
        }
        let active = busy.iter().flatten().count();
        if active == 0 {
            return Ok((out, evaluations));
        }
        for l in 0..W {
            if let Some(k) = busy[l] {
                steps[l] += 1;
                if steps[l] > tol.max_steps {
                    return Err(IntegrationError::TooManySteps {
                        t: runs[k].t,
                        max_steps: tol.max_steps,
                    });
                }
            }
        }
        evaluations += 6 * active;
        // The step: the controller's, cut to the stop (`Run::next_step`).
        let (tv, dirv, stopv) = (lanes(&t), lanes(&dir), lanes(&stop));
        let remaining = (stopv - tv).abs();
        let hc = lanes(&h).min(s(tol.h_max));
        let last = hc.cmp_ge(remaining * s(1.0 - 1e-12));
        let hv = last.blend(remaining, hc);
        let hs = hv * dirv;
        let t_new = last.blend(stopv, tv + hs);
        let (av, bv) = (lanes(&a), lanes(&b));
        let at = |c: f64| (tv + hs * c).max(av).min(bv);
        let xv = [lanes(&x[0]), lanes(&x[1])];
        let k1v = [lanes(&k1[0]), lanes(&k1[1])];
        let st = attempt_lanes(
            &f,
            [
                at(C2),
                at(C3),
                at(C4),
                at(C5),
                (tv + hs).max(av).min(bv),
                t_new.max(av).min(bv),
            ],
            xv,
            k1v,
            hs,
            tol,
        );
        let err = st.err;
        let finite = err.is_finite() & st.x_new[0].is_finite() & st.x_new[1].is_finite();
        let ok = finite & err.cmp_le(s(1.0));
        // Step-size control (`accepted_factor`, `rejected_factor`).
        let ln_err = err.max(s(1e-10)).ln();
        let fac = s(0.9) * (s(-0.17) * ln_err + s(0.04) * lanes(&ln_prev)).exp();
        let rej = lanes(&rejected).cmp_gt(s(0.5));
        let fac = fac.max(s(0.2)).min(rej.blend(s(1.0), s(10.0)));
        let h_ok = (lanes(&h).max(hv) * fac).min(s(tol.h_max));
        let h_bad = hv * (s(0.9) * (s(-0.2) * ln_err).exp()).max(s(0.2)).min(s(1.0));
        let h_new = ok.blend(h_ok, finite.blend(h_bad, hv * s(0.1)));
        let t_next = ok.blend(t_new, tv);
        // Underflow (and, where not finite, a step already tiny).
        let floor = s(1e-14) * t_next.abs().max(s(1.0));
        let under = h_new.cmp_lt(floor).move_mask();
        let (okm, finm, lastm) = (ok.move_mask(), finite.move_mask(), last.move_mask());
        let arr = |v: &[Lanes; 2]| [v[0].to_array(), v[1].to_array()];
        let (x_new, k7) = (arr(&st.x_new), arr(&st.k7));
        let (h_new, t_next, t_new, hs) = (
            h_new.to_array(),
            t_next.to_array(),
            t_new.to_array(),
            hs.to_array(),
        );
        let ln_next = ln_err.max(s(LN_1E_4)).to_array();
        for l in 0..W {
            let Some(k) = busy[l] else { continue };
            let bit = 1 << l;
            if under & bit != 0 {
                return Err(if finm & bit == 0 {
                    IntegrationError::NotFinite { t: t[l] }
                } else {
                    IntegrationError::StepUnderflow { t: t_next[l] }
                });
            }
            h[l] = h_new[l];
            if okm & bit == 0 {
                rejected[l] = 1.0;
                continue;
            }
            // Accepted.
            let (t0, x0, k10) = (
                t[l],
                Planar::new(x[0][l], x[1][l]),
                Planar::new(k1[0][l], k1[1][l]),
            );
            t[l] = t_new[l];
            ln_prev[l] = ln_next[l];
            rejected[l] = 0.0;
            for i in 0..2 {
                (x[i][l], k1[i][l]) = (x_new[i][l], k7[i][l]);
            }
            if lastm & bit != 0 || (t_out[l] - t[l]) * dir[l] <= 0.0 {
                // Done with this run: its state back, with the last step's
                // continuous extension.
                let v = |a: &[Lanes; 2]| Planar::new(a[0].to_array()[l], a[1].to_array()[l]);
                let one = Attempt {
                    x_new: Planar::new(x_new[0][l], x_new[1][l]),
                    k7: Planar::new(k7[0][l], k7[1][l]),
                    err: 0.0,
                    k3: v(&st.k3),
                    k4: v(&st.k4),
                    k5: v(&st.k5),
                    k6: v(&st.k6),
                };
                let r = &mut *runs[k];
                r.last = Some(one.dense(t0, t[l], &x0, &k10, hs[l]));
                (r.t, r.x, r.k1, r.h, r.ln_err_prev) = (t[l], one.x_new, one.k7, h[l], ln_prev[l]);
                out[k] = r.read(t_out[l])?;
                busy[l] = None;
            }
        }
    }
}

/// [`attempt`] four abreast (planar): the stage times are given, already
/// kept inside each lane's segment.
struct LaneAttempt {
    x_new: [Lanes; 2],
    k7: [Lanes; 2],
    err: Lanes,
    k3: [Lanes; 2],
    k4: [Lanes; 2],
    k5: [Lanes; 2],
    k6: [Lanes; 2],
}

#[inline(always)]
fn attempt_lanes<F>(
    f: &F,
    ts: [Lanes; 6],
    x: [Lanes; 2],
    k1: [Lanes; 2],
    hs: Lanes,
    tol: &Tolerances,
) -> LaneAttempt
where
    F: Fn(Lanes, [Lanes; 2]) -> [Lanes; 2],
{
    // Component by component, each sum in `attempt`'s order.
    macro_rules! c {
        (|$i:ident| $e:expr) => {
            [
                {
                    let $i = 0;
                    $e
                },
                {
                    let $i = 1;
                    $e
                },
            ]
        };
    }
    let k2 = f(ts[0], c!(|i| x[i] + k1[i] * (hs * A21)));
    let k3 = f(ts[1], c!(|i| x[i] + (k1[i] * A31 + k2[i] * A32) * hs));
    let k4 = f(
        ts[2],
        c!(|i| x[i] + (k1[i] * A41 + k2[i] * A42 + k3[i] * A43) * hs),
    );
    let k5 = f(
        ts[3],
        c!(|i| x[i] + (k1[i] * A51 + k2[i] * A52 + k3[i] * A53 + k4[i] * A54) * hs),
    );
    let k6 = f(
        ts[4],
        c!(|i| {
            x[i] + (k1[i] * A61 + k2[i] * A62 + k3[i] * A63 + k4[i] * A64 + k5[i] * A65) * hs
        }),
    );
    let x_new = c!(|i| {
        x[i] + (k1[i] * A71 + k3[i] * A73 + k4[i] * A74 + k5[i] * A75 + k6[i] * A76) * hs
    });
    let k7 = f(ts[5], x_new);
    let mut err = Lanes::ZERO;
    for i in 0..2 {
        let e = (k1[i] * E1 + k3[i] * E3 + k4[i] * E4 + k5[i] * E5 + k6[i] * E6 + k7[i] * E7) * hs;
        let r =
            e / (Lanes::splat(tol.atol) + Lanes::splat(tol.rtol) * x[i].abs().max(x_new[i].abs()));
        err += r * r;
    }
    LaneAttempt {
        x_new,
        k7,
        err: (err / Lanes::splat(2.0)).sqrt(),
        k3,
        k4,
        k5,
        k6,
    }
}

/// `s` kept strictly inside the smooth segment `(lo, hi)`: at a breakpoint
/// the inputs may step, and each side must see its own one-sided limit.
#[inline]
fn inner((lo, hi): (f64, f64), s: f64) -> f64 {
    let eps = 1e-12 * lo.abs().max(hi.abs()).max(1.0);
    let (a, b) = (lo + eps, hi - eps);
    if a < b {
        s.clamp(a, b)
    } else {
        0.5 * (lo + hi)
    }
}

/// Hairer's starting-step heuristic.
fn initial_step<const N: usize, F>(
    f: &F,
    t: f64,
    x: &SVector<f64, N>,
    k1: &SVector<f64, N>,
    dir: f64,
    tol: &Tolerances,
) -> f64
where
    F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    let sc = |i: usize| tol.atol + tol.rtol * x[i].abs();
    let norm = |v: &SVector<f64, N>| {
        (v.iter()
            .enumerate()
            .map(|(i, a)| (a / sc(i)).powi(2))
            .sum::<f64>()
            / N as f64)
            .sqrt()
    };
    let d0 = norm(x);
    let d1 = norm(k1);
    let h0 = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    };
    let x1 = x + k1 * (h0 * dir);
    let k2 = f(t + h0 * dir, &x1);
    let d2 = norm(&(k2 - k1)) / h0;
    let h1 = if d1.max(d2) <= 1e-15 {
        (h0 * 1e-3).max(1e-6)
    } else {
        (0.01 / d1.max(d2)).powf(0.2)
    };
    (100.0 * h0).min(h1)
}

/// A solution stored as its dense steps, for evaluation at any time in range.
#[derive(Debug, Clone, Default)]
pub struct Trajectory<const N: usize> {
    steps: Vec<DenseStep<N>>,
}

impl<const N: usize> Trajectory<N> {
    /// Integrate forward from `(t0, x0)` to `t1` and keep every step.
    pub fn forward<F>(
        f: F,
        t0: f64,
        x0: SVector<f64, N>,
        t1: f64,
        breakpoints: &[f64],
        tol: &Tolerances,
    ) -> Result<Self, IntegrationError>
    where
        F: Fn(f64, &SVector<f64, N>) -> SVector<f64, N>,
    {
        assert!(t1 > t0, "Trajectory::forward needs t1 > t0");
        let mut steps = Vec::new();
        integrate_dense(f, t0, x0, t1, breakpoints, tol, |s| steps.push(*s))?;
        Ok(Trajectory { steps })
    }

    /// Start and end time.
    pub fn span(&self) -> (f64, f64) {
        (
            self.steps.first().map_or(0.0, |s| s.t0),
            self.steps.last().map_or(0.0, |s| s.t1),
        )
    }

    /// The accepted steps, in time order.
    pub fn steps(&self) -> &[DenseStep<N>] {
        &self.steps
    }

    /// Index of the step that contains `t` (clamped to the span).
    #[inline]
    pub fn step_index(&self, t: f64) -> usize {
        let i = self.steps.partition_point(|s| s.t1 < t);
        i.min(self.steps.len().saturating_sub(1))
    }

    /// The solution at `t` (clamped to the span).
    #[inline]
    pub fn at(&self, t: f64) -> SVector<f64, N> {
        let s = &self.steps[self.step_index(t)];
        s.at(t.clamp(s.t0, s.t1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    /// A damped pendulum whose input ramps until t = 0.3 (a kink there, as
    /// at the end of the post-fault ramp), and the same four abreast.
    fn pendulum(t: f64, x: &Planar) -> Planar {
        let u = if t < 0.3 { 0.5 * t } else { 0.15 };
        Planar::new(x[1], -x[0].sin() - 0.4 * x[1] + u)
    }
    fn pendulum_lanes(t: Lanes, x: [Lanes; 2]) -> [Lanes; 2] {
        lane_by_lane(pendulum, t, x)
    }

    #[test]
    fn four_abreast_is_one_at_a_time() {
        let tol = Tolerances {
            rtol: 1e-6,
            atol: 1e-9,
            ..Tolerances::default()
        };
        let close = |a: &Planar, b: &Planar| (a - b).norm() <= 1e-10 * (1.0 + b.norm());
        // Seven solutions (not a multiple of four), backwards across the kink.
        let jobs: Vec<(f64, Planar, Option<f64>)> = (0..7)
            .map(|k| {
                let k = k as f64;
                (1.0 - 0.05 * k, Planar::new(0.3 * k, 1.0 - 0.2 * k), None)
            })
            .collect();
        let (many, evaluations) =
            integrate_many(pendulum, pendulum_lanes, &jobs, 0.0, &[0.3], &tol).unwrap();
        assert!(evaluations > 0);
        for (&(t0, x0, h0), (x, h)) in jobs.iter().zip(&many) {
            let (one, h1) = integrate_resuming(pendulum, t0, x0, 0.0, &[0.3], &tol, h0).unwrap();
            assert!(close(x, &one), "from t = {t0}: {x} against {one}");
            // The step handed on may differ: `segment` hands on one cut to
            // a segment shorter than its first step, a run the uncut one.
            assert!(*h > 0.0 && h1 > 0.0, "last step {h} against {h1}");
        }
        // Runs read between their steps, interval by interval, to the kink.
        let mut four: Vec<Run<2>> = jobs
            .iter()
            .map(|&(t0, x0, _)| Run::start(pendulum, t0, x0, 0.3, t0, None, &tol))
            .collect();
        let mut one = four.clone();
        for t_out in [0.68, 0.62, 0.61, 0.45, 0.3] {
            let mut refs: Vec<&mut Run<2>> = four.iter_mut().collect();
            let (xs, _) = runs_at(pendulum_lanes, &mut refs, t_out, &tol).unwrap();
            for (r, x) in one.iter_mut().zip(&xs) {
                let y = r.at(pendulum, t_out, &tol).unwrap();
                assert!(close(x, &y), "at {t_out}: {x} against {y}");
            }
        }
    }

    #[test]
    fn harmonic_oscillator_forward_and_back() {
        let f = |_t: f64, x: &Vector2<f64>| Vector2::new(x[1], -x[0]);
        let tol = Tolerances::default();
        let x1 = integrate(f, 0.0, Vector2::new(1.0, 0.0), 10.0, &[], &tol).unwrap();
        assert!((x1[0] - 10f64.cos()).abs() < 1e-7, "{x1}");
        let x0 = integrate(f, 10.0, x1, 0.0, &[], &tol).unwrap();
        assert!((x0 - Vector2::new(1.0, 0.0)).norm() < 1e-7, "{x0}");
    }

    #[test]
    fn stops_exactly_at_breakpoints_and_dense_output_is_accurate() {
        // dx/dt = 1 before t = 0.3, then −2: a kink the stepper must not smear.
        let f = |t: f64, _x: &Vector2<f64>| {
            if t < 0.3 {
                Vector2::new(1.0, 0.0)
            } else {
                Vector2::new(-2.0, 0.0)
            }
        };
        let mut ends = vec![];
        let x = integrate_dense(
            f,
            0.0,
            Vector2::zeros(),
            1.0,
            &[0.3],
            &Tolerances::default(),
            |s: &DenseStep<2>| ends.push(s.t1),
        )
        .unwrap();
        assert!((x[0] - (0.3 - 1.4)).abs() < 1e-12, "{x}");
        assert!(ends.contains(&0.3));
        // backwards through the same kink
        let x0 = integrate(f, 1.0, x, 0.0, &[0.3], &Tolerances::default()).unwrap();
        assert!(x0.norm() < 1e-12);

        let g = |_t: f64, x: &Vector2<f64>| Vector2::new(x[1], -x[0]);
        let tr = Trajectory::forward(
            g,
            0.0,
            Vector2::new(0.0, 1.0),
            6.0,
            &[],
            &Tolerances::default(),
        )
        .unwrap();
        for k in 0..600 {
            let t = k as f64 * 0.01;
            assert!((tr.at(t)[0] - t.sin()).abs() < 1e-6, "t={t}");
        }
    }

    #[test]
    fn escaping_solution_fails_loudly() {
        let f = |_t: f64, x: &Vector2<f64>| Vector2::new(x[0] * x[0], 0.0);
        let r = integrate(
            f,
            0.0,
            Vector2::new(1.0, 0.0),
            2.0,
            &[],
            &Tolerances::default(),
        );
        assert!(r.is_err());
    }
}

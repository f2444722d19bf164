//! The scenario as a list of phases with affine inputs.
//!
//! Between two events (inception, clearing, the end of a ramp) the grid is
//! fixed and every current reference is affine in time, so both plants see a
//! smooth vector field inside a phase and the integrators stop exactly at
//! its ends. The engine's convention after clearing: i_q steps (or ramps)
//! to its post-fault value, i_d ramps from its *fault* value to the target.

use super::scenario::Scenario;
use crate::lyapunov::QuadraticLyapunov;
use crate::model::{GridParams, Inputs, OperatingPoint, PllModel, PostFault, SystemParams};

/// What the converter is going through at an instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "phase", content = "fault", rename_all = "kebab-case")]
pub enum PhaseKind {
    /// Before the first fault.
    PreFault,
    /// Fault `k` is on.
    FaultOn(usize),
    /// Fault `k` has been cleared (ramp and settling).
    PostFault(usize),
}

/// `value(t) = at_t0 + slope·(t − t0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Affine {
    pub at_t0: f64,
    pub slope: f64,
}

/// One smooth stretch of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Phase {
    pub t0: f64,
    pub t1: f64,
    pub kind: PhaseKind,
    /// Grid voltage behind the impedance [V peak].
    pub v_g: f64,
    /// The grid of this phase.
    pub grid: GridParams,
    /// The engine's model on this phase's grid.
    pub model: PllModel,
    /// i_d reference [A], slope [A/s].
    pub i_d: Affine,
    /// i_q reference [A], slope [A/s].
    pub i_q: Affine,
}

impl Phase {
    /// References (i_d, i_q) [A] at `t`.
    #[inline]
    pub fn refs(&self, t: f64) -> (f64, f64) {
        let dt = t - self.t0;
        (
            self.i_d.at_t0 + self.i_d.slope * dt,
            self.i_q.at_t0 + self.i_q.slope * dt,
        )
    }

    /// References at the end of the phase (the left limit at `t1`).
    pub fn refs_end(&self) -> (f64, f64) {
        self.refs(self.t1)
    }

    /// The ROM's inputs at `t` (ideal current control: i = reference).
    #[inline]
    pub fn inputs(&self, t: f64) -> Inputs {
        let (i_d, i_q) = self.refs(t);
        Inputs {
            v_g: self.v_g,
            i_d,
            i_q,
            di_q_dt: self.i_q.slope,
        }
    }
}

/// Per-fault facts the outcome needs: the post-fault equilibria and window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FaultTargets {
    pub inception_s: f64,
    pub clearing_s: f64,
    /// End of the fault's observation window (next inception or the run's end) [s].
    pub window_end_s: f64,
    /// Clearing + ramp + the settings' settle time: the engine's TLRoA horizon [s].
    pub deadline_s: f64,
    pub stable_delta_rad: f64,
    pub saddle_delta_rad: f64,
    /// The engine's target set of this fault's post-fault system (`None`
    /// when it has no stable equilibrium or a non-Hurwitz linearisation).
    pub target_set: Option<TargetSet>,
}

/// `V ≤ c` around the post-fault equilibrium, on the (δ, ω) plane: the set
/// the TLRoA's states must be in at clearing + ramp + settle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TargetSet {
    pub lyapunov: QuadraticLyapunov,
    pub level: f64,
}

impl TargetSet {
    /// The engine's initial set ([`crate::table::InitialSet`]).
    fn of(params: &SystemParams, f: &super::scenario::Fault, sc: &Scenario) -> Option<Self> {
        let engine = crate::model::Scenario {
            pre_fault: sc.pre_fault,
            fault: f.during,
            post_fault: f.post,
            ramp_rates_a_per_s: vec![f.ramp_a_per_s],
            settle_s: sc.settle_s,
            level: sc.level,
            q: sc.q,
            horizon_s: 1.0,
            boundary_tol: 0.02,
            omega_scale_rad_s: 1.0,
        };
        let system = PostFault::new(params, &engine, f.ramp_a_per_s).ok()?;
        let set = crate::table::InitialSet::of(&system, sc.q, sc.level).ok()?;
        Some(TargetSet {
            lyapunov: set.lyapunov,
            level: set.level,
        })
    }

    /// V of the plane point (δ [rad], ω [rad/s]) from the nearest 2π image.
    pub fn value(&self, delta_rad: f64, omega_rad_s: f64) -> f64 {
        self.lyapunov.value_periodic(
            &crate::model::Vec2::new(delta_rad, omega_rad_s),
            Some(2.0 * std::f64::consts::PI),
        )
    }
}

/// The scenario's phases, in time order and covering `[0, duration]`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Schedule {
    pub phases: Vec<Phase>,
    /// Pre-fault references, the state the run starts from.
    pub pre_refs: (f64, f64),
    /// The pre-fault phase's data (also when it has zero length).
    pub pre: Phase,
    pub targets: Vec<FaultTargets>,
}

/// A ramp from `from` to `to` at `rate` [unit/s], `tau` after its start:
/// (value, slope).
fn ramp(from: f64, to: f64, rate: f64, tau: f64) -> (f64, f64) {
    let span = (to - from).abs();
    let done = rate * tau.max(0.0);
    if done >= span {
        (to, 0.0)
    } else {
        let dir = (to - from).signum();
        (from + dir * done, dir * rate)
    }
}

/// Post-fault regime: what the references do after one clearing.
struct PostRegime {
    clearing_s: f64,
    v_g: f64,
    id_from: f64,
    id_to: f64,
    id_rate: f64,
    iq_from: f64,
    iq_to: f64,
    iq_rate: Option<f64>,
}

impl PostRegime {
    fn at(&self, t: f64) -> (Affine, Affine) {
        let tau = t - self.clearing_s;
        let (d, ds) = ramp(self.id_from, self.id_to, self.id_rate, tau);
        let (q, qs) = match self.iq_rate {
            None => (self.iq_to, 0.0),
            Some(r) => ramp(self.iq_from, self.iq_to, r, tau),
        };
        (
            Affine {
                at_t0: d,
                slope: ds,
            },
            Affine {
                at_t0: q,
                slope: qs,
            },
        )
    }

    /// Instants where a ramp ends.
    fn ramp_ends(&self) -> [f64; 2] {
        let d = self.clearing_s + (self.id_to - self.id_from).abs() / self.id_rate;
        let q = match self.iq_rate {
            None => self.clearing_s,
            Some(r) => self.clearing_s + (self.iq_to - self.iq_from).abs() / r,
        };
        [d, q]
    }
}

impl Schedule {
    /// Build the phases of a (validated) scenario.
    pub fn new(sc: &Scenario) -> Schedule {
        let base_model = PllModel::new(&sc.system);
        let model_on = |g: &GridParams| PllModel {
            r_ohm: g.r_ohm,
            l_h: g.l_h,
            ..base_model
        };
        let constant = |v: f64| Affine {
            at_t0: v,
            slope: 0.0,
        };
        let hold = |t0: f64, t1: f64, kind, op: &OperatingPoint, grid: &GridParams| Phase {
            t0,
            t1,
            kind,
            v_g: op.v_g_v,
            grid: *grid,
            model: model_on(grid),
            i_d: constant(op.i_d_a),
            i_q: constant(op.i_q_a),
        };
        let mut phases = Vec::new();
        let mut grid = sc.system.grid;
        let pre_end = sc.faults.first().map_or(sc.duration_s, |f| f.inception_s);
        let pre = hold(0.0, pre_end, PhaseKind::PreFault, &sc.pre_fault, &grid);
        if pre_end > 0.0 {
            phases.push(pre);
        }
        let mut targets = Vec::with_capacity(sc.faults.len());
        for (k, f) in sc.faults.iter().enumerate() {
            phases.push(hold(
                f.inception_s,
                f.clearing_s,
                PhaseKind::FaultOn(k),
                &f.during,
                &grid,
            ));
            grid = f.post_grid.unwrap_or(grid);
            let regime = PostRegime {
                clearing_s: f.clearing_s,
                v_g: f.post.v_g_v,
                id_from: f.during.i_d_a,
                id_to: f.post.i_d_a,
                id_rate: f.ramp_a_per_s,
                iq_from: f.during.i_q_a,
                iq_to: f.post.i_q_a,
                iq_rate: f.iq_removal_a_per_s,
            };
            let end = sc
                .faults
                .get(k + 1)
                .map_or(sc.duration_s, |n| n.inception_s);
            let mut cuts = vec![f.clearing_s];
            cuts.extend(
                regime
                    .ramp_ends()
                    .into_iter()
                    .filter(|&t| t > f.clearing_s && t < end),
            );
            cuts.sort_by(f64::total_cmp);
            cuts.dedup();
            cuts.push(end);
            for w in cuts.windows(2) {
                let (a, b) = (w[0], w[1]);
                if b <= a {
                    continue;
                }
                // Evaluate the ramps in the middle: at `a` itself a ramp may just end.
                let (id_mid, iq_mid) = regime.at(0.5 * (a + b));
                let half = 0.5 * (b - a);
                phases.push(Phase {
                    t0: a,
                    t1: b,
                    kind: PhaseKind::PostFault(k),
                    v_g: regime.v_g,
                    grid,
                    model: model_on(&grid),
                    i_d: Affine {
                        at_t0: id_mid.at_t0 - id_mid.slope * half,
                        slope: id_mid.slope,
                    },
                    i_q: Affine {
                        at_t0: iq_mid.at_t0 - iq_mid.slope * half,
                        slope: iq_mid.slope,
                    },
                });
            }
            let ramp_end = regime.ramp_ends()[0].max(regime.ramp_ends()[1]);
            // Validated: the post-fault equilibrium exists.
            let eq = model_on(&grid).equilibria(&f.post.into()).ok();
            let (s, u) = eq.map_or((0.0, std::f64::consts::PI), |e| {
                (e.stable_delta_rad, e.saddle_delta_rad)
            });
            let params = SystemParams { grid, ..sc.system };
            targets.push(FaultTargets {
                inception_s: f.inception_s,
                clearing_s: f.clearing_s,
                window_end_s: end,
                deadline_s: ramp_end + sc.settle_s,
                stable_delta_rad: s,
                saddle_delta_rad: u,
                target_set: TargetSet::of(&params, f, sc),
            });
        }
        Schedule {
            phases,
            pre_refs: (sc.pre_fault.i_d_a, sc.pre_fault.i_q_a),
            pre,
            targets,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_reaches_and_holds_target() {
        assert_eq!(ramp(0.0, 10.0, 2.0, 1.0), (2.0, 2.0));
        assert_eq!(ramp(0.0, 10.0, 2.0, 6.0), (10.0, 0.0));
        assert_eq!(ramp(5.0, 1.0, 2.0, 1.0), (3.0, -2.0));
        assert_eq!(ramp(5.0, 5.0, 2.0, 1.0), (5.0, 0.0));
    }
}

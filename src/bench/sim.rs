//! The simulation loop: chunked integration, sampling, noise, jitter.
//!
//! The run is integrated lazily in chunks of at most [`CHUNK_S`] that never
//! straddle a phase boundary, so a caller pacing the stream in real time
//! holds only a few milliseconds of solution. Fixed-step RK4 chunks are
//! sampled by cubic Hermite interpolation (the derivatives at both ends of
//! every step are known for free); Dormand–Prince chunks by its dense output.

use nalgebra::SVector;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::outcome::{Outcome, OutcomeTracker};
use super::plant::{Averaged, Observation, Plant, ReducedOrder, AVG_N};
use super::scenario::{Noise, PlantConfig, Scenario, Solver};
use super::schedule::{PhaseKind, Schedule};
use super::BenchError;
use crate::integration::{Tolerances, Trajectory};

/// Longest stretch integrated ahead of the sample being produced [s].
pub const CHUNK_S: f64 = 0.01;

/// One measurement, exactly the fields of the ROS message `ConverterMeasurement`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Sampling instant [s from the start of the run].
    pub time: f64,
    pub converter_id: String,
    /// PCC voltage, d axis of the PLL frame [V peak].
    pub v_d: f64,
    /// PCC voltage, q axis of the PLL frame [V peak].
    pub v_q: f64,
    /// Converter current, d axis of the PLL frame [A peak].
    pub i_d: f64,
    /// Converter current, q axis of the PLL frame [A peak].
    pub i_q: f64,
    /// The PLL's own angle θ_pll = ω_g t + δ [rad], unwrapped.
    pub pll_angle: f64,
    /// The PLL's frequency ω_g + δ̇ [rad/s, absolute].
    pub pll_frequency: f64,
}

/// The ground truth behind one sample (noise-free), for tests and scoring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Truth {
    /// Sampling instant [s] (equal to the sample's `time`).
    pub time_s: f64,
    /// True δ = θ_pll − θ_g [rad], unwrapped.
    pub delta_rad: f64,
    /// True dδ/dt [rad/s].
    pub omega_rad_s: f64,
    /// True grid phase θ_g = ω_g t [rad] (θ_g(0) = 0), unwrapped.
    pub grid_angle_rad: f64,
    /// Noise-free PCC voltage in the PLL frame [V peak].
    pub v_d_v: f64,
    pub v_q_v: f64,
    /// Noise-free converter current in the PLL frame [A peak].
    pub i_d_a: f64,
    pub i_q_a: f64,
    #[serde(flatten)]
    pub phase: PhaseKind,
}

/// A sample with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    pub sample: Sample,
    pub truth: Truth,
}

/// One RK4 step with what its Hermite interpolant needs.
#[derive(Debug, Clone, Copy)]
struct HermiteStep<const N: usize> {
    t0: f64,
    h: f64,
    x0: SVector<f64, N>,
    x1: SVector<f64, N>,
    f0: SVector<f64, N>,
    f1: SVector<f64, N>,
}

impl<const N: usize> HermiteStep<N> {
    #[inline]
    fn at(&self, t: f64) -> SVector<f64, N> {
        let s = ((t - self.t0) / self.h).clamp(0.0, 1.0);
        let s2 = s * s;
        let s3 = s2 * s;
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        self.x0 * h00 + self.f0 * (h10 * self.h) + self.x1 * h01 + self.f1 * (h11 * self.h)
    }
}

enum ChunkSolution<const N: usize> {
    Hermite(Vec<HermiteStep<N>>),
    Dense(Trajectory<N>),
}

/// The generic integrator core of one plant.
struct Core<P: Plant<N>, const N: usize> {
    plant: P,
    schedule: Schedule,
    duration_s: f64,
    phase_ix: usize,
    /// Current chunk `[a, b]` within `schedule.phases[phase_ix]`.
    a: f64,
    b: f64,
    sol: ChunkSolution<N>,
    cursor: usize,
    /// State at `b` (left limit).
    x_end: SVector<f64, N>,
}

impl<P: Plant<N>, const N: usize> Core<P, N> {
    fn new(plant: P, schedule: Schedule, duration_s: f64) -> Result<Self, BenchError> {
        let x0 = plant.initial_state(&schedule.pre);
        let first = schedule.phases[0];
        let x0 = plant.enter(&x0, schedule.pre_refs, &first);
        let sol = match plant.solver() {
            Solver::Rk4 { .. } => ChunkSolution::Hermite(Vec::new()),
            Solver::Dopri5 { .. } => ChunkSolution::Dense(Trajectory::default()),
        };
        let mut core = Core {
            plant,
            schedule,
            duration_s,
            phase_ix: 0,
            a: 0.0,
            b: 0.0,
            sol,
            cursor: 0,
            x_end: x0,
        };
        core.solve_chunk(0.0, x0)?;
        Ok(core)
    }

    fn last_chunk(&self) -> bool {
        self.phase_ix + 1 == self.schedule.phases.len()
            && self.b >= self.schedule.phases[self.phase_ix].t1
    }

    /// Integrate `[a, min(a + CHUNK_S, phase end)]` from `x`.
    fn solve_chunk(&mut self, a: f64, x: SVector<f64, N>) -> Result<(), BenchError> {
        let phase = self.schedule.phases[self.phase_ix];
        let mut b = (a + CHUNK_S).min(phase.t1);
        if phase.t1 - b < 1e-6 * CHUNK_S {
            b = phase.t1; // no slivers before a phase boundary
        }
        self.a = a;
        self.b = b;
        self.cursor = 0;
        let plant = &self.plant;
        let f = |t: f64, y: &SVector<f64, N>| plant.eval(&phase, t, y).0;
        match (&mut self.sol, plant.solver()) {
            (ChunkSolution::Hermite(steps), Solver::Rk4 { max_step_s }) => {
                steps.clear();
                let n = ((b - a) / max_step_s).ceil().max(1.0) as usize;
                let h = (b - a) / n as f64;
                let mut y = x;
                let mut k1 = f(a, &y);
                for i in 0..n {
                    let t = a + i as f64 * h;
                    let k2 = f(t + 0.5 * h, &(y + k1 * (0.5 * h)));
                    let k3 = f(t + 0.5 * h, &(y + k2 * (0.5 * h)));
                    let t1 = if i + 1 == n { b } else { t + h };
                    let k4 = f(t1, &(y + k3 * h));
                    let y1 = y + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
                    let f1 = f(t1, &y1);
                    steps.push(HermiteStep {
                        t0: t,
                        h: t1 - t,
                        x0: y,
                        x1: y1,
                        f0: k1,
                        f1,
                    });
                    y = y1;
                    k1 = f1;
                }
                if !y.iter().all(|v| v.is_finite()) {
                    return Err(BenchError::Simulation {
                        t_s: b,
                        reason: "the state is not finite (RK4 step too long?)".into(),
                    });
                }
                self.x_end = y;
            }
            (ChunkSolution::Dense(traj), Solver::Dopri5 { rtol }) => {
                let tol = Tolerances {
                    rtol,
                    atol: rtol * 1e-2,
                    ..Tolerances::default()
                };
                *traj = Trajectory::forward(f, a, x, b, &[], &tol).map_err(|e| {
                    BenchError::Simulation {
                        t_s: a,
                        reason: e.to_string(),
                    }
                })?;
                self.x_end = traj.at(b);
            }
            _ => unreachable!("the chunk storage is chosen from the same solver"),
        }
        Ok(())
    }

    /// Move on to the chunk that contains `t` (right-continuous at phase boundaries).
    fn seek(&mut self, t: f64) -> Result<(), BenchError> {
        while t >= self.b && !self.last_chunk() {
            let mut x = self.x_end;
            let phase = self.schedule.phases[self.phase_ix];
            if self.b >= phase.t1 {
                self.phase_ix += 1;
                let next = self.schedule.phases[self.phase_ix];
                x = self.plant.enter(&x, phase.refs_end(), &next);
            }
            self.solve_chunk(self.b, x)?;
        }
        Ok(())
    }

    fn state_at(&mut self, t: f64) -> SVector<f64, N> {
        match &self.sol {
            ChunkSolution::Hermite(steps) => {
                while self.cursor + 1 < steps.len()
                    && t > steps[self.cursor].t0 + steps[self.cursor].h
                {
                    self.cursor += 1;
                }
                steps[self.cursor].at(t)
            }
            ChunkSolution::Dense(traj) => traj.at(t),
        }
    }

    fn observe(&mut self, t: f64) -> Result<(Observation, PhaseKind), BenchError> {
        let t = t.clamp(0.0, self.duration_s);
        self.seek(t)?;
        let x = self.state_at(t);
        let phase = self.schedule.phases[self.phase_ix];
        let (_, obs) = self.plant.eval(&phase, t, &x);
        Ok((obs, phase.kind))
    }
}

enum Inner {
    Rom(Box<Core<ReducedOrder, 2>>),
    Avg(Box<Core<Averaged, AVG_N>>),
}

/// Gaussian noise and jitter, in the fixed draw order jitter, v_d, v_q, i_d, i_q.
struct NoiseSource {
    rng: StdRng,
    cfg: Noise,
}

impl NoiseSource {
    fn gauss(&mut self, std: f64) -> f64 {
        if std > 0.0 {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            std * z
        } else {
            0.0
        }
    }
}

/// A running bench simulation: an iterator of [`Record`]s at the output rate.
///
/// Samples are computed on demand, so a transport can pace the iterator in
/// real time. After the last sample, [`Simulation::outcome`] is the run's
/// true outcome; [`Simulation::finish`] runs to the end without building samples.
pub struct Simulation {
    inner: Inner,
    converter_id: String,
    omega_g_rad_s: f64,
    period_s: f64,
    duration_s: f64,
    next_k: u64,
    last_k: u64,
    noise: Option<NoiseSource>,
    tracker: OutcomeTracker,
    failed: bool,
}

impl Simulation {
    /// Start a (validated) scenario at its pre-fault equilibrium.
    pub fn new(scenario: &Scenario) -> Result<Simulation, BenchError> {
        scenario.validate()?;
        let schedule = Schedule::new(scenario);
        let tracker = OutcomeTracker::new(&schedule.targets, scenario.outcome);
        let inner = match scenario.plant {
            PlantConfig::ReducedOrder => Inner::Rom(Box::new(Core::new(
                ReducedOrder,
                schedule,
                scenario.duration_s,
            )?)),
            PlantConfig::Averaged(cfg) => Inner::Avg(Box::new(Core::new(
                Averaged::new(cfg),
                schedule,
                scenario.duration_s,
            )?)),
        };
        let period_s = scenario.output_period_s();
        Ok(Simulation {
            inner,
            converter_id: scenario.converter_id.clone(),
            omega_g_rad_s: scenario.system.grid.omega_rad_s,
            period_s,
            duration_s: scenario.duration_s,
            next_k: 0,
            last_k: (scenario.duration_s * scenario.output_rate_hz + 1e-9).floor() as u64,
            noise: scenario.noise.map(|cfg| NoiseSource {
                rng: StdRng::seed_from_u64(cfg.seed),
                cfg,
            }),
            tracker,
            failed: false,
        })
    }

    /// Number of samples the run produces in total.
    pub fn sample_count(&self) -> u64 {
        self.last_k + 1
    }

    /// Outcome of the samples produced so far (final once the iterator is done).
    pub fn outcome(&self) -> Outcome {
        self.tracker.outcome()
    }

    /// Run the remaining samples (truth only) and return the outcome. Stops
    /// early once the last fault's PLL has slipped and run away.
    pub fn finish(mut self) -> Result<Outcome, BenchError> {
        while self.next_k <= self.last_k && !self.tracker.decided() {
            self.step(false)?;
        }
        Ok(self.tracker.outcome())
    }

    /// Produce sample `next_k`; the `Sample` only if `build` (saves the id clone).
    fn step(&mut self, build: bool) -> Result<Option<Record>, BenchError> {
        let k = self.next_k;
        self.next_k += 1;
        let t_nom = k as f64 * self.period_s;
        let mut t = t_nom;
        if let Some(n) = &mut self.noise {
            let lim = 0.45 * self.period_s;
            let j = n.gauss(n.cfg.jitter_std_s).clamp(-lim, lim);
            t = (t_nom + j).clamp(0.0, self.duration_s);
        }
        let (obs, phase) = match &mut self.inner {
            Inner::Rom(c) => c.observe(t)?,
            Inner::Avg(c) => c.observe(t)?,
        };
        self.tracker.push(t, obs.delta_rad, obs.omega_rad_s);
        let truth = Truth {
            time_s: t,
            delta_rad: obs.delta_rad,
            omega_rad_s: obs.omega_rad_s,
            grid_angle_rad: self.omega_g_rad_s * t,
            v_d_v: obs.v_d,
            v_q_v: obs.v_q,
            i_d_a: obs.i_d,
            i_q_a: obs.i_q,
            phase,
        };
        // Draw the measurement noise even when not building, so `finish`
        // after a partial iteration stays on the same random sequence.
        let (mut v_d, mut v_q, mut i_d, mut i_q) = (obs.v_d, obs.v_q, obs.i_d, obs.i_q);
        if let Some(n) = &mut self.noise {
            v_d += n.gauss(n.cfg.voltage_std_v);
            v_q += n.gauss(n.cfg.voltage_std_v);
            i_d += n.gauss(n.cfg.current_std_a);
            i_q += n.gauss(n.cfg.current_std_a);
        }
        if !build {
            return Ok(None);
        }
        let sample = Sample {
            time: t,
            converter_id: self.converter_id.clone(),
            v_d,
            v_q,
            i_d,
            i_q,
            pll_angle: truth.grid_angle_rad + obs.delta_rad,
            pll_frequency: self.omega_g_rad_s + obs.omega_rad_s,
        };
        Ok(Some(Record { sample, truth }))
    }
}

impl Iterator for Simulation {
    type Item = Result<Record, BenchError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.next_k > self.last_k {
            return None;
        }
        match self.step(true) {
            Ok(r) => r.map(Ok),
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = (self.last_k + 1).saturating_sub(self.next_k) as usize;
        (n, Some(n))
    }
}

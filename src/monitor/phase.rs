//! Fault phases: NORMAL → FAULT → RECOVERY → NORMAL, or LOST_SYNC.
//!
//! A fault is a dip of the *estimated grid* voltage (not of |v_pcc|, which
//! can rise during a fault on a weak grid). Entering and leaving are
//! debounced by a number of consecutive samples, so the one-sample spikes
//! of a current step do not toggle the phase.
//!
//! A pole slip is what the bench's truth calls one: after clearing, δ
//! leaves the cell it was in, the cells of the δ axis being cut by the
//! post-fault saddles `δ_u + 2πn` (δ_u = π − δ_s). The first one is LOST_SYNC
//! at once; settling later near any 2π image of δ_s is a
//! re-synchronisation (with the number of cells crossed), not a plain
//! "settled".

use crate::model::pll::wrap_angle;
use crate::wire::Phase;
use std::f64::consts::TAU;

/// Thresholds of the phase machine, SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseConfig {
    /// |v_g| below this starts a fault [V].
    pub fault_enter_v: f64,
    /// |v_g| above this ends it [V].
    pub fault_exit_v: f64,
    /// Consecutive samples that confirm a change.
    pub debounce_samples: u32,
    /// Settled: |δ − δ_s| (nearest 2π image) below this [rad] …
    pub settle_delta_rad: f64,
    /// … and |ω| below this [rad/s] …
    pub settle_omega_rad_s: f64,
    /// … held this long [s].
    pub settle_hold_s: f64,
    /// Not settled this long after clearing is a loss of synchronism [s].
    pub recovery_timeout_s: f64,
    /// The post-fault saddle's principal image π − δ_s [rad]: its 2π
    /// images bound the cells of a pole slip.
    pub saddle_delta_rad: f64,
}

/// What a sample changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transition {
    /// The fault began at this time [s] (the first sample of the dip).
    FaultDetected {
        inception_s: f64,
    },
    /// The voltage came back at this time [s].
    Cleared {
        clearing_s: f64,
    },
    Settled {
        t_s: f64,
    },
    /// A pole slip after clearing, or no settling within the timeout.
    LostSync {
        t_s: f64,
    },
    /// Settled again after a loss of synchronism, `pole_slips` cells from
    /// where it was at clearing.
    Resynchronised {
        t_s: f64,
        pole_slips: u32,
    },
}

#[derive(Debug, Clone)]
pub struct PhaseMachine {
    cfg: PhaseConfig,
    phase: Phase,
    streak: u32,
    streak_start_s: f64,
    inception_s: f64,
    clearing_s: f64,
    /// Unwrapped δ since clearing, for pole slips.
    delta_unwrapped: f64,
    delta_prev: f64,
    /// The saddle-bounded cell δ was in at clearing.
    cell_at_clearing: i64,
    settled_since: Option<f64>,
}

impl PhaseMachine {
    pub fn new(cfg: PhaseConfig) -> Self {
        PhaseMachine {
            cfg,
            phase: Phase::Normal,
            streak: 0,
            streak_start_s: 0.0,
            inception_s: 0.0,
            clearing_s: 0.0,
            delta_unwrapped: 0.0,
            delta_prev: 0.0,
            cell_at_clearing: 0,
            settled_since: None,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }
    /// Start of the current or last fault [s].
    pub fn inception_s(&self) -> f64 {
        self.inception_s
    }
    /// End of the last fault [s].
    pub fn clearing_s(&self) -> f64 {
        self.clearing_s
    }

    /// The cell of (unwrapped) `delta`: bounded by the saddles' images.
    fn cell(&self, delta: f64) -> i64 {
        ((delta - self.cfg.saddle_delta_rad) / TAU).floor() as i64 + 1
    }

    /// Cells crossed since clearing (net).
    pub fn pole_slips(&self) -> u32 {
        (self.cell(self.delta_unwrapped) - self.cell_at_clearing).unsigned_abs() as u32
    }

    /// The converter's clock stepped by `step_s`: the times kept move with it.
    pub fn shift_clock(&mut self, step_s: f64) {
        self.streak_start_s += step_s;
        self.inception_s += step_s;
        self.clearing_s += step_s;
        if let Some(s) = self.settled_since.as_mut() {
            *s += step_s;
        }
    }

    /// Feed one estimate; `delta_s` is the post-fault stable equilibrium angle.
    pub fn push(
        &mut self,
        t_s: f64,
        v_g: f64,
        delta: f64,
        omega: f64,
        delta_s: f64,
    ) -> Option<Transition> {
        let cfg = self.cfg;
        let dipped = v_g < cfg.fault_enter_v;
        let restored = v_g > cfg.fault_exit_v;
        match self.phase {
            Phase::Normal | Phase::Recovery | Phase::LostSync if dipped => {
                if self.streak == 0 {
                    self.streak_start_s = t_s;
                }
                self.streak += 1;
                if self.streak >= cfg.debounce_samples {
                    self.streak = 0;
                    self.phase = Phase::Fault;
                    self.inception_s = self.streak_start_s;
                    self.settled_since = None;
                    return Some(Transition::FaultDetected {
                        inception_s: self.inception_s,
                    });
                }
                None
            }
            Phase::Fault => {
                if restored {
                    if self.streak == 0 {
                        self.streak_start_s = t_s;
                    }
                    self.streak += 1;
                    if self.streak >= cfg.debounce_samples {
                        self.streak = 0;
                        self.phase = Phase::Recovery;
                        self.clearing_s = self.streak_start_s;
                        self.delta_unwrapped = delta;
                        self.delta_prev = delta;
                        self.cell_at_clearing = self.cell(delta);
                        return Some(Transition::Cleared {
                            clearing_s: self.clearing_s,
                        });
                    }
                } else {
                    self.streak = 0;
                }
                None
            }
            Phase::Recovery | Phase::LostSync | Phase::Normal => {
                self.streak = 0;
                if self.phase == Phase::Normal {
                    return None;
                }
                self.delta_unwrapped += wrap_angle(delta - self.delta_prev);
                self.delta_prev = delta;
                let near = wrap_angle(delta - delta_s).abs() < cfg.settle_delta_rad
                    && omega.abs() < cfg.settle_omega_rad_s;
                if near {
                    let since = *self.settled_since.get_or_insert(t_s);
                    if t_s - since >= cfg.settle_hold_s {
                        let lost = self.phase == Phase::LostSync;
                        self.phase = Phase::Normal;
                        self.settled_since = None;
                        return Some(if lost {
                            Transition::Resynchronised {
                                t_s,
                                pole_slips: self.pole_slips(),
                            }
                        } else {
                            Transition::Settled { t_s }
                        });
                    }
                } else {
                    self.settled_since = None;
                }
                let slipped = self.cell(self.delta_unwrapped) != self.cell_at_clearing;
                let late = t_s - self.clearing_s > cfg.recovery_timeout_s;
                if self.phase == Phase::Recovery && (slipped || late) {
                    self.phase = Phase::LostSync;
                    return Some(Transition::LostSync { t_s });
                }
                None
            }
        }
    }
}

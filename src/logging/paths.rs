//! Every entity path, timeline and field name of a `tlroa` recording, in one
//! place: the logger writes them, the blueprint shows them, replay reads them.
//!
//! Layout (`{id}` is the converter id, `{ramp}` a ramp label like `28.4 kA/s`):
//!
//! | path | what | archetype |
//! |---|---|---|
//! | `config/settings` | resolved `Settings` as JSON (static) | `TextDocument` |
//! | `config/monitor` | the `MonitorConfig` (static) | `TextDocument` |
//! | `config/scenario` | the bench scenario, if any (static) | `TextDocument` |
//! | `phase_plane/tlroa/{ramp}` | TLRoA polygon (static) | `LineStrips2D` |
//! | `phase_plane/{id}/post_clearing/{ramp}` | post-clearing state if cleared now | `Points2D` |
//! | `phase_plane/{id}/trajectory/{ramp}` | its predicted post-clearing trajectory | `LineStrips2D` |
//! | `phase_plane/{id}/state` | the estimated fault-on state | `Points2D` |
//! | `measurement/{id}/{voltage,current,pll_angle,pll_frequency}` | raw measurement | `Scalars` |
//! | `estimate/{id}/{delta,omega,v_g}` | state estimate | `Scalars` |
//! | `margin/{id}/distance` | signed boundary distance per ramp | `Scalars` |
//! | `lanes/{id}/phase`, `lanes/{id}/stable/{ramp}` | phase, stable-if-cleared-now | `StateChange` |
//! | `windows/{id}/lanes` | latest predicted clearing windows per ramp | `LineStrips2D` |
//! | `events/{id}` | fault detected, cleared, settled, lost sync, rejected | `TextLog` |
//! | `replay/{id}/{measurement,margin,windows,events}` | machine-readable copy for replay | `AnyValues` |
//!
//! The phase plane is a 2D view whose y axis points *down*, and δ [rad] and
//! ω [rad/s] differ by an order of magnitude, so points are logged at
//! `(δ, −ω / ω_scale)`, with ω_scale the settings' `omega_scale_rad_s` (the
//! metric the boundary tolerance is stated in): +ω is up, and one unit of y
//! is ω_scale rad/s.

use rerun::{EntityPath, EntityPathPart};

/// Timeline of the measurement stamp (duration for bench runs that start
/// at 0, timestamp for wall-clock stamps).
pub const TIMELINE_STAMP: &str = "stamp";
/// Timeline of the host's wall clock when the sample was logged.
pub const TIMELINE_WALL_CLOCK: &str = "wall_clock";
/// Timeline of the push order (replay feeds the monitor in this order).
pub const TIMELINE_SAMPLE: &str = "sample";

/// Stamps below this [s] are run time (duration), above it epoch time.
pub const EPOCH_STAMP_MIN_S: i64 = 1_000_000_000;

pub const SETTINGS: &str = "config/settings";
pub const MONITOR_CONFIG: &str = "config/monitor";
pub const SCENARIO: &str = "config/scenario";

/// Field names of the `replay/…` entities (the `AnyValues` component names).
pub mod field {
    pub const SEQ: &str = "seq";
    pub const STAMP_NS: &str = "stamp_ns";
    pub const V_D: &str = "v_d";
    pub const V_Q: &str = "v_q";
    pub const I_D: &str = "i_d";
    pub const I_Q: &str = "i_q";
    pub const PLL_ANGLE: &str = "pll_angle";
    pub const PLL_FREQUENCY: &str = "pll_frequency";
    pub const PHASE: &str = "phase";
    pub const FAULT_ELAPSED: &str = "fault_elapsed";
    pub const DELTA: &str = "delta";
    pub const OMEGA: &str = "omega";
    pub const RECOMMENDED: &str = "recommended_ramp_rate";
    pub const RAMP_RATE: &str = "ramp_rate";
    pub const STABLE: &str = "stable_if_cleared_now";
    pub const DISTANCE: &str = "boundary_distance";
    pub const TIME_TO_CLOSE: &str = "time_to_window_close";
    pub const TIME_TO_NEXT: &str = "time_to_next_window";
    pub const INCEPTION_NS: &str = "fault_inception_ns";
    pub const HORIZON: &str = "horizon";
    pub const WINDOW_START: &str = "window_start";
    pub const WINDOW_END: &str = "window_end";
    pub const TEXT: &str = "text";
}

/// The last segment of a `replay/…` entity: what it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplayKind {
    Measurement,
    Margin,
    Windows,
    Events,
}

impl ReplayKind {
    pub const ALL: [ReplayKind; 4] = [
        ReplayKind::Measurement,
        ReplayKind::Margin,
        ReplayKind::Windows,
        ReplayKind::Events,
    ];
    pub fn name(self) -> &'static str {
        match self {
            ReplayKind::Measurement => "measurement",
            ReplayKind::Margin => "margin",
            ReplayKind::Windows => "windows",
            ReplayKind::Events => "events",
        }
    }
}

/// `28.4 kA/s`: the label of a ramp rate given in A/s.
pub fn ramp_label(ramp_a_per_s: f64) -> String {
    format!("{:.1} kA/s", ramp_a_per_s / 1e3)
}

fn path(parts: &[&str]) -> EntityPath {
    EntityPath::new(parts.iter().map(|p| EntityPathPart::new(*p)).collect())
}

pub fn tlroa(ramp_a_per_s: f64) -> EntityPath {
    path(&["phase_plane", "tlroa", &ramp_label(ramp_a_per_s)])
}

pub fn post_clearing(id: &str, ramp_a_per_s: f64) -> EntityPath {
    path(&[
        "phase_plane",
        id,
        "post_clearing",
        &ramp_label(ramp_a_per_s),
    ])
}

pub fn trajectory(id: &str, ramp_a_per_s: f64) -> EntityPath {
    path(&["phase_plane", id, "trajectory", &ramp_label(ramp_a_per_s)])
}

pub fn fault_on_state(id: &str) -> EntityPath {
    path(&["phase_plane", id, "state"])
}

/// `what` is one of `voltage` (v_d, v_q), `current` (i_d, i_q), `pll_angle`, `pll_frequency`.
pub fn measurement(id: &str, what: &str) -> EntityPath {
    path(&["measurement", id, what])
}

/// `what` is one of `delta`, `omega`, `v_g`.
pub fn estimate(id: &str, what: &str) -> EntityPath {
    path(&["estimate", id, what])
}

pub fn margin_distance(id: &str) -> EntityPath {
    path(&["margin", id, "distance"])
}

pub fn phase_lane(id: &str) -> EntityPath {
    path(&["lanes", id, "phase"])
}

pub fn stable_lane(id: &str, ramp_a_per_s: f64) -> EntityPath {
    path(&["lanes", id, "stable", &ramp_label(ramp_a_per_s)])
}

pub fn window_lanes(id: &str) -> EntityPath {
    path(&["windows", id, "lanes"])
}

pub fn events(id: &str) -> EntityPath {
    path(&["events", id])
}

pub fn replay(id: &str, kind: ReplayKind) -> EntityPath {
    path(&["replay", id, kind.name()])
}

/// `(converter id, kind)` of a `replay/{id}/{kind}` path, else `None`.
pub fn parse_replay(p: &EntityPath) -> Option<(String, ReplayKind)> {
    let parts: Vec<&str> = p.iter().map(|x| x.unescaped_str()).collect();
    match parts.as_slice() {
        ["replay", id, kind] => ReplayKind::ALL
            .into_iter()
            .find(|k| k.name() == *kind)
            .map(|k| (id.to_string(), k)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replay_paths_round_trip_odd_ids() {
        for id in ["wt-01", "a b/c", "ünï"] {
            let p = replay(id, ReplayKind::Margin);
            assert_eq!(parse_replay(&p), Some((id.to_string(), ReplayKind::Margin)));
        }
        assert_eq!(parse_replay(&events("x")), None);
    }
}

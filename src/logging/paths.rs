//! Every entity path, timeline and field name of a `tlroa` recording, in one
//! place: the logger writes them, the blueprint shows them, replay reads them.
//!
//! Layout (`{id}` is the converter id, `{ramp}` a ramp rate as a plain path
//! part, `ramp_28_4` for 28.4 kA/s: the viewer shows it without escapes; the
//! label `28.4 kA/s` is on the data, in the legend):
//!
//! | path | what | archetype |
//! |---|---|---|
//! | `config/settings` | resolved `Settings` as JSON (static) | `TextDocument` |
//! | `config/monitor` | the `MonitorConfig` (static) | `TextDocument` |
//! | `config/scenario` | the bench scenario, if any (static) | `TextDocument` |
//! | `phase_plane/tlroa/{ramp}` | TLRoA polygon (static) | `LineStrips2D` |
//! | `phase_plane/{id}/post_clearing` | post-clearing state per ramp if cleared now, in its verdict's colour | `Points2D` |
//! | `phase_plane/{id}/trajectory/{ramp}` | its predicted post-clearing trajectory | `LineStrips2D` |
//! | `phase_plane/{id}/state` | the estimated fault-on state | `Points2D` |
//! | `measurement/{id}/{voltage,current,pll_angle,pll_frequency}` | raw measurement | `Scalars` |
//! | `estimate/{id}/{delta,omega,v_g}` | state estimate | `Scalars` |
//! | `margin/{id}/{ramp}` | signed boundary distance, in its verdict's colour | `Scalars` |
//! | `lanes/{id}/phase`, `lanes/{id}/stable/{ramp}` | phase, verdict if cleared now | `StateChange` |
//! | `windows/{id}/lanes`, `windows/{id}/names` | latest predicted clearing windows per ramp (green), the rest of the horizon (red) | `LineStrips2D`, `Points2D` |
//! | `events/{id}` | fault detected, cleared, settled, lost sync; rejections counted per second | `TextLog` |
//! | `replay/{id}/{measurement,margin,windows,events}` | machine-readable copy for replay | `AnyValues` |
//! | `farm/turbines/{id}` | farm recordings: a lane per turbine, its verdict if cleared now | `StateChange` |
//! | `farm/count/{stable,unstable,unknown}` | farm recordings: turbines per verdict | `Scalars` |
//!
//! The phase plane is a 2D view whose y axis points *down*, and δ [rad] and
//! ω [rad/s] differ by an order of magnitude, so points are logged at
//! `(δ, −ω / ω_scale)`, with ω_scale the settings' `omega_scale_rad_s` (the
//! metric the boundary tolerance is stated in): +ω is up, and one unit of y
//! is ω_scale rad/s.

use rerun::{EntityPath, EntityPathPart};

/// Timeline of the measurement stamps (duration for bench runs that start
/// at 0, timestamp for wall-clock stamps): the viewer opens on it, and it is
/// what a replay shares with the live run.
pub const TIMELINE_MEASUREMENT: &str = "measurement_time";
/// Timeline of the push order (replay feeds the monitor in this order).
pub const TIMELINE_SAMPLE: &str = "sample";

/// Stamps below this [s] are run time (duration), above it epoch time.
pub const EPOCH_STAMP_MIN_S: i64 = 1_000_000_000;

pub const SETTINGS: &str = "config/settings";
/// The farm overview's lanes (farm recordings only).
pub const FARM_TURBINES: &str = "farm/turbines";

/// `farm/turbines/{id}`: one turbine's lane in the farm overview.
pub fn farm_turbine(converter_id: &str) -> EntityPath {
    path(&["farm", "turbines", converter_id])
}
/// Its counts' parent.
pub const FARM_COUNT: &str = "farm/count";

/// `farm/count/stable`: turbines whose verdict is `word` ([`crate::style::Verdict::word`]).
pub fn farm_count(word: &str) -> String {
    format!("{FARM_COUNT}/{word}")
}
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
    pub const DATA_STATUS: &str = "data_status";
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

/// `ramp_28_4`: a ramp rate given in A/s as an entity path part that needs
/// no escaping, to 1 A/s (so 28.4 and 28.45 kA/s stay apart).
pub fn ramp_part(ramp_a_per_s: f64) -> String {
    let ka = (ramp_a_per_s.abs()).round() / 1e3;
    let sign = if ramp_a_per_s < 0.0 { "minus_" } else { "" };
    format!("ramp_{sign}{}", format!("{ka}").replace('.', "_"))
}

fn path(parts: &[&str]) -> EntityPath {
    EntityPath::new(parts.iter().map(|p| EntityPathPart::new(*p)).collect())
}

pub fn tlroa(ramp_a_per_s: f64) -> EntityPath {
    path(&["phase_plane", "tlroa", &ramp_part(ramp_a_per_s)])
}

/// The post-clearing states of every ramp rate if cleared now.
pub fn post_clearing(id: &str) -> EntityPath {
    path(&["phase_plane", id, "post_clearing"])
}

pub fn trajectory(id: &str, ramp_a_per_s: f64) -> EntityPath {
    path(&["phase_plane", id, "trajectory", &ramp_part(ramp_a_per_s)])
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

/// The boundary distance of one ramp rate (an entity each, so that each
/// line takes its own verdict's colour).
pub fn margin_distance(id: &str, ramp_a_per_s: f64) -> EntityPath {
    path(&["margin", id, &ramp_part(ramp_a_per_s)])
}

pub fn phase_lane(id: &str) -> EntityPath {
    path(&["lanes", id, "phase"])
}

pub fn stable_lane(id: &str, ramp_a_per_s: f64) -> EntityPath {
    path(&["lanes", id, "stable", &ramp_part(ramp_a_per_s)])
}

pub fn window_lanes(id: &str) -> EntityPath {
    path(&["windows", id, "lanes"])
}

/// The ramp-rate names at the start of the window lanes.
pub fn window_lane_names(id: &str) -> EntityPath {
    path(&["windows", id, "names"])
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

    #[test]
    fn ramp_paths_read_plainly() {
        assert_eq!(ramp_part(28_400.0), "ramp_28_4");
        assert_eq!(ramp_part(42_600.0), "ramp_42_6");
        assert_eq!(ramp_part(30_000.0), "ramp_30");
        assert_eq!(ramp_part(28_450.0), "ramp_28_45");
        assert_eq!(ramp_part(14_200.4), "ramp_14_2");
        let p = stable_lane("wt-01", 28_400.0);
        assert_eq!(p.to_string(), "/lanes/wt-01/stable/ramp_28_4");
        assert_eq!(
            margin_distance("wt-01", 42_600.0).to_string(),
            "/margin/wt-01/ramp_42_6"
        );
        assert_eq!(tlroa(28_400.0).to_string(), "/phase_plane/tlroa/ramp_28_4");
    }
}

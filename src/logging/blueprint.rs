//! The default viewer layout, sent from Rust with every recording so that a
//! fault reads at a glance: margins and lanes over time on the left, the
//! phase plane with every TLRoA and the predicted windows on the right; the
//! time panel on the measurement time (what a replay shares with the live
//! run), not the wall clock; the side panels collapsed, so the views fill
//! the window.

use super::paths;
use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView,
    StateTimelineView, Tabs, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

/// Margins over time, phase/stability lanes, the event log | the phase plane,
/// the window lanes, the raw measurements and the estimate.
pub fn default_blueprint() -> Blueprint {
    let left: ContainerLike = Vertical::new([
        TimeSeriesView::new(
            "Boundary distance per ramp [rad]: > 0 stable if cleared now (green), < 0 not (red)",
        )
        .with_origin("/margin")
        .into(),
        StateTimelineView::new(
            "Phase, and per ramp: stable if cleared now (green), not (red), not known (grey)",
        )
        .with_origin("/lanes")
        .into(),
        TextLogView::new("Events").with_origin("/events").into(),
    ])
    .with_row_shares([0.4, 0.3, 0.3])
    .into();
    let right: ContainerLike = Vertical::new([
        Spatial2DView::new(
            "Phase plane δ → ω ↑: TLRoA per ramp, fault-on state (white), cleared now (green/red)",
        )
        .with_origin("/phase_plane")
        .into(),
        Spatial2DView::new(
            "Predicted clearing windows per ramp [s since inception]: green stable, red not",
        )
        .with_origin("/windows")
        .into(),
        Tabs::new([
            TimeSeriesView::new("Measurements")
                .with_origin("/measurement")
                .into(),
            TimeSeriesView::new("State estimate")
                .with_origin("/estimate")
                .into(),
        ])
        .into(),
    ])
    .with_row_shares([0.5, 0.2, 0.3])
    .into();
    Blueprint::new(Horizontal::new([left, right]))
        .with_auto_views(false)
        .with_auto_layout(false)
        // The operator's views fill the window; the side panels are one click away.
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_state(PanelState::Collapsed)
                .with_timeline(paths::TIMELINE_MEASUREMENT),
        )
}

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
    with_panels(Blueprint::new(detail()))
}

/// A farm: the overview on top (every turbine in its verdict's colour, the
/// turbines per verdict over time), every converter's detail below (the
/// default layout; one turbine is picked in the viewer's entity tree).
pub fn farm_blueprint() -> Blueprint {
    let overview: ContainerLike = Horizontal::new([
        StateTimelineView::new(
            "Farm: a lane per turbine, green = stable if cleared now, red = not, grey = stale or not known",
        )
        .with_origin(format!("/{}", paths::FARM_TURBINES))
        .into(),
        TimeSeriesView::new("Turbines per verdict")
            .with_origin(format!("/{}", paths::FARM_COUNT))
            .into(),
    ])
    .with_column_shares([0.65, 0.35])
    .into();
    with_panels(Blueprint::new(
        Vertical::new([overview, detail()]).with_row_shares([0.4, 0.6]),
    ))
}

/// The views of the converters (all of them, or the one picked).
fn detail() -> ContainerLike {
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
    Horizontal::new([left, right]).into()
}

fn with_panels(bp: Blueprint) -> Blueprint {
    bp.with_auto_views(false)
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

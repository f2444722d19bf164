//! The default viewer layout, sent from Rust with every recording so that a
//! fault reads at a glance: margins and lanes over time on the left, the
//! phase plane with every TLRoA and the predicted windows on the right.

use rerun::blueprint::{
    Blueprint, ContainerLike, Horizontal, Spatial2DView, StateTimelineView, Tabs, TextLogView,
    TimeSeriesView, Vertical,
};

/// Margins over time, phase/stability lanes, the event log | the phase plane,
/// the window lanes, the raw measurements and the estimate.
pub fn default_blueprint() -> Blueprint {
    let left: ContainerLike = Vertical::new([
        TimeSeriesView::new("Boundary distance per ramp (> 0: stable if cleared now)")
            .with_origin("/margin")
            .into(),
        StateTimelineView::new("Phase and stable-if-cleared-now lanes")
            .with_origin("/lanes")
            .into(),
        TextLogView::new("Events").with_origin("/events").into(),
    ])
    .with_row_shares([0.4, 0.3, 0.3])
    .into();
    let right: ContainerLike = Vertical::new([
        Spatial2DView::new("Phase plane: δ [rad] → , ω/ω_scale ↑, TLRoA per ramp")
            .with_origin("/phase_plane")
            .into(),
        Spatial2DView::new("Predicted clearing windows [s since inception]")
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
}

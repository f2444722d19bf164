//! The colours every picture of `tlroa` shares (the Rerun logger, `tlroa
//! plot`), so that a verdict reads the same everywhere: **green** = stable
//! if cleared now, **red** = not, **grey** = not known (untrusted or stale
//! data, no table yet). Ramp rates are told apart by a palette that holds
//! neither green nor red, so a ramp's colour never reads as a verdict.

use crate::wire::{RampMargin, StabilityMargin};

/// An sRGB colour.
pub type Rgb = [u8; 3];

/// Stable if cleared now / inside a stable clearing window.
pub const STABLE_GREEN: Rgb = [44, 160, 44];
/// Not stable if cleared now / outside every stable window.
pub const UNSTABLE_RED: Rgb = [214, 39, 40];
/// Not known: the data cannot be trusted, is stale, or there is no table.
pub const UNKNOWN_GREY: Rgb = [150, 150, 150];

/// Ramp rates in table order (their TLRoAs, trajectories, plot curves):
/// blue, purple, orange, cyan, brown, pink (no green, no red, no grey).
pub const RAMP_PALETTE: [Rgb; 6] = [
    [31, 119, 180],
    [128, 60, 190],
    [255, 127, 14],
    [23, 190, 207],
    [140, 86, 75],
    [227, 119, 194],
];

/// The colour of the `k`-th ramp rate of a table.
pub fn ramp(k: usize) -> Rgb {
    RAMP_PALETTE[k % RAMP_PALETTE.len()]
}

/// What a picture says about one ramp rate at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Verdict {
    Stable,
    Unstable,
    /// Untrusted or stale data, or nothing to judge by.
    Unknown,
}

impl Verdict {
    pub const ALL: [Verdict; 3] = [Verdict::Stable, Verdict::Unstable, Verdict::Unknown];

    /// The verdict a margin gives one of its ramp rates: the one place that
    /// decides what a picture calls stable. No distance (untrusted data) or
    /// a phase this build does not know is not known, never stable.
    pub fn of(margin: &StabilityMargin, ramp: &RampMargin) -> Verdict {
        if margin.phase().is_none() || !ramp.boundary_distance.is_finite() {
            Verdict::Unknown
        } else if ramp.stable_if_cleared_now {
            Verdict::Stable
        } else {
            Verdict::Unstable
        }
    }

    pub fn color(self) -> Rgb {
        match self {
            Verdict::Stable => STABLE_GREEN,
            Verdict::Unstable => UNSTABLE_RED,
            Verdict::Unknown => UNKNOWN_GREY,
        }
    }

    /// The word for people (and the state value of the viewer's lanes).
    pub fn word(self) -> &'static str {
        match self {
            Verdict::Stable => "stable",
            Verdict::Unstable => "unstable",
            Verdict::Unknown => "unknown",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::Phase;

    fn margin(phase: u8, stable: bool, distance: f64) -> (StabilityMargin, RampMargin) {
        let r = RampMargin {
            ramp_rate: 28_400.0,
            stable_if_cleared_now: stable,
            boundary_distance: distance,
            ..RampMargin::default()
        };
        let m = StabilityMargin {
            phase,
            ramps: vec![r.clone()],
            ..StabilityMargin::default()
        };
        (m, r)
    }

    #[test]
    fn untrusted_or_unknown_is_never_stable() {
        let (m, r) = margin(Phase::Fault as u8, true, 0.3);
        assert_eq!(Verdict::of(&m, &r), Verdict::Stable);
        let (m, r) = margin(Phase::Fault as u8, false, -0.3);
        assert_eq!(Verdict::of(&m, &r), Verdict::Unstable);
        // Untrusted data: no distance.
        let (m, r) = margin(Phase::Fault as u8, true, f64::NAN);
        assert_eq!(Verdict::of(&m, &r), Verdict::Unknown);
        // A phase a newer peer sends that this build does not know.
        let (m, r) = margin(200, true, 0.3);
        assert_eq!(Verdict::of(&m, &r), Verdict::Unknown);
    }

    /// L1 distance in RGB.
    fn dist(a: Rgb, b: Rgb) -> u32 {
        a.iter().zip(b).map(|(x, y)| x.abs_diff(y) as u32).sum()
    }

    #[test]
    fn ramp_colours_never_read_as_a_verdict() {
        for c in RAMP_PALETTE {
            for v in Verdict::ALL {
                assert!(dist(c, v.color()) > 90, "{c:?} is close to {v:?}");
            }
        }
        assert!(dist(STABLE_GREEN, UNSTABLE_RED) > 200);
    }
}

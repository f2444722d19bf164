//! The farm overview: one lane per turbine over time, in the colour of its
//! latest margin's verdict (green = stable if cleared now with some ramp
//! rate, red = with none, grey = stale, untrusted or not known), and the
//! number of turbines per verdict over time. An operator reads the farm at
//! a glance (which turbines are red now, since when), then opens one
//! turbine's detail (the converter views).
//!
//! Logged only when a turbine's verdict changes: a lane keeps its state
//! until the next change, and 100 turbines at 1 kHz must not write 100,000
//! states a second.

use super::converter::{color, Scene};
use super::paths;
use crate::style::Verdict;
use crate::wire::{DataStatus, StabilityMargin};
use std::collections::BTreeMap;

/// What the overview says of one converter's latest margin: stable if
/// some ramp rate is, unstable if every ramp rate was judged and none is,
/// else not known. Data that is not trusted is never stable.
pub fn verdict(margin: &StabilityMargin) -> Verdict {
    if margin.data_status != DataStatus::Ok as u8 {
        return Verdict::Unknown;
    }
    // One pass, no allocation (this runs for every margin logged).
    let (mut any, mut all_unstable) = (false, true);
    for r in &margin.ramps {
        match Verdict::of(margin, r) {
            Verdict::Stable => return Verdict::Stable,
            Verdict::Unstable => any = true,
            Verdict::Unknown => all_unstable = false,
        }
    }
    if any && all_unstable {
        Verdict::Unstable
    } else {
        Verdict::Unknown
    }
}

/// The overview's state: each converter's verdict, in id order.
#[derive(Debug, Default)]
pub(super) struct FarmView {
    verdicts: BTreeMap<String, Verdict>,
    /// The bound of the logger's views (a feed of ever new ids must not
    /// grow the overview without bound).
    max: usize,
}

impl FarmView {
    pub(super) fn new(max: usize) -> Self {
        FarmView {
            verdicts: BTreeMap::new(),
            max,
        }
    }

    pub(super) fn set_max(&mut self, max: usize) {
        self.max = max;
    }

    /// Take a converter's latest margin; log its lane and the counts if its
    /// verdict changed.
    pub(super) fn margin(&mut self, scene: &Scene, margin: &StabilityMargin) {
        let v = verdict(margin);
        let id = &margin.converter_id;
        let full = self.verdicts.len() >= self.max;
        match self.verdicts.get_mut(id) {
            Some(old) if *old == v => return,
            Some(old) => *old = v,
            None if full => return,
            None => {
                let lane = rerun::StateConfiguration::new()
                    .with_values(Verdict::ALL.map(Verdict::word))
                    .with_labels(Verdict::ALL.map(|v| format!("{id}: {}", v.word())))
                    .with_colors(Verdict::ALL.map(|v| color(v.color())));
                scene.ok(scene.rec.log_static(paths::farm_turbine(id), &lane));
                self.verdicts.insert(id.clone(), v);
            }
        }
        let st = rerun::StateChange::single(v.word());
        scene.ok(scene.rec.log(paths::farm_turbine(id), &st));
        self.log_counts(scene);
    }

    /// A converter forgotten by the monitor leaves the overview.
    pub(super) fn forget(&mut self, scene: &Scene, converter_id: &str) {
        if self.verdicts.remove(converter_id).is_some() {
            scene.ok(scene
                .rec
                .log(paths::farm_turbine(converter_id), &rerun::Clear::flat()));
            self.log_counts(scene);
        }
    }

    fn log_counts(&self, scene: &Scene) {
        for v in Verdict::ALL {
            let count = self.verdicts.values().filter(|x| **x == v).count();
            let series = paths::farm_count(v.word());
            scene.ok(scene
                .rec
                .log(series.as_str(), &rerun::Scalars::single(count as f64)));
        }
    }

    /// The count series' colours and names (static, once).
    pub(super) fn log_styles(scene: &Scene) {
        for v in Verdict::ALL {
            let style = rerun::SeriesLines::new()
                .with_colors([color(v.color())])
                .with_names([format!("{} turbines", v.word())]);
            scene.ok(scene.rec.log_static(paths::farm_count(v.word()), &style));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{Phase, RampMargin};

    fn margin(status: DataStatus, phase: Phase, stable: &[bool]) -> StabilityMargin {
        StabilityMargin {
            converter_id: "wt-1".into(),
            phase: phase as u8,
            data_status: status as u8,
            ramps: stable
                .iter()
                .map(|&s| RampMargin {
                    ramp_rate: 28_400.0,
                    stable_if_cleared_now: s,
                    boundary_distance: if s { 0.2 } else { -0.2 },
                    ..RampMargin::default()
                })
                .collect(),
            ..StabilityMargin::default()
        }
    }

    #[test]
    fn one_stable_ramp_is_green_none_red_untrusted_grey() {
        use DataStatus::*;
        assert_eq!(
            verdict(&margin(Ok, Phase::Fault, &[false, true])),
            Verdict::Stable
        );
        assert_eq!(
            verdict(&margin(Ok, Phase::Fault, &[false, false])),
            Verdict::Unstable
        );
        assert_eq!(
            verdict(&margin(Ok, Phase::LostSync, &[false])),
            Verdict::Unstable
        );
        for s in [Untrusted, Stale, NotKnown] {
            assert_eq!(
                verdict(&margin(s, Phase::Fault, &[true])),
                Verdict::Unknown,
                "{s:?}"
            );
        }
        // No ramp rate judged (no table): not known.
        assert_eq!(verdict(&margin(Ok, Phase::Normal, &[])), Verdict::Unknown);
        // A distance that is not known is not a verdict.
        let mut m = margin(Ok, Phase::Fault, &[true]);
        m.ramps[0].boundary_distance = f64::NAN;
        assert_eq!(verdict(&m), Verdict::Unknown);
    }
}

//! Which profile a converter id gets: the first entry whose pattern
//! matches it (an id, or a glob with `*` and `?`), else the default, else
//! none (the converter is rejected: [`super::BadInput::UnknownConverter`]).
//!
//! A farm file (TOML, `tlroa monitor --farm FILE.toml`; the commented
//! example is `launch-scripts/farm.example.toml`) holds `[defaults]` and
//! `[[converter]]` entries, each with any [`Settings`] field (`preset`
//! included) and a `[….monitor]` table of thresholds ([`MonitorOverrides`]).
//! An entry's settings: its preset (or the defaults' preset, else the base
//! settings the caller gives, i.e. the single-converter flags), then the
//! defaults' fields, then its own. `unmatched = "defaults"` (the default)
//! gives ids no entry matches the defaults; `"reject"` rejects them.

use super::profile::Profile;
use super::MonitorConfig;
use crate::model::{Overrides, Settings};
use crate::Error;
use serde::Deserialize;
use std::sync::Arc;

/// The profiles of a farm, matched by converter id.
#[derive(Debug, Clone, Default)]
pub struct Farm {
    /// For ids no entry matches; `None` rejects them.
    pub default: Option<Arc<Profile>>,
    /// (pattern, profile), first match wins.
    pub entries: Vec<(String, Arc<Profile>)>,
}

impl Farm {
    /// Every converter gets `profile`.
    pub fn uniform(profile: Profile) -> Farm {
        Farm {
            default: Some(Arc::new(profile)),
            entries: Vec::new(),
        }
    }

    /// The profile of `converter_id`, if it has one.
    pub fn profile(&self, converter_id: &str) -> Option<&Arc<Profile>> {
        self.entries
            .iter()
            .find(|(p, _)| glob_match(p, converter_id))
            .map(|(_, prof)| prof)
            .or(self.default.as_ref())
    }

    /// Every distinct profile (the default first), e.g. to ask for their
    /// tables at start-up.
    pub fn profiles(&self) -> impl Iterator<Item = &Arc<Profile>> {
        self.default
            .iter()
            .chain(self.entries.iter().map(|(_, p)| p))
    }
}

/// Optional overrides of the monitor's per-converter thresholds (the
/// `monitor` table of a farm-file entry), per-unit as the flags spell them.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorOverrides {
    pub fault_enter_pu: Option<f64>,
    pub fault_exit_pu: Option<f64>,
    pub observable_min_pu: Option<f64>,
    pub debounce_samples: Option<u32>,
    pub normal_margin_rate_hz: Option<f64>,
    pub windows_period_s: Option<f64>,
    pub windows_delay_s: Option<f64>,
    pub horizon_ahead_s: Option<f64>,
    pub max_gap_s: Option<f64>,
    pub stale_after_intervals: Option<f64>,
    pub stale_min_s: Option<f64>,
    pub evict_after_s: Option<f64>,
    pub trust_after_samples: Option<u32>,
    pub max_magnitude_pu: Option<f64>,
    pub max_frequency_deviation_rad_s: Option<f64>,
    pub retable_drift_pu: Option<f64>,
}

impl MonitorOverrides {
    /// Every field that is set replaces the one of `cfg`.
    pub fn apply(&self, cfg: &mut MonitorConfig) {
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { cfg.$f = v; } )* };
        }
        set!(
            fault_enter_pu,
            fault_exit_pu,
            observable_min_pu,
            debounce_samples,
            normal_margin_rate_hz,
            windows_period_s,
            windows_delay_s,
            horizon_ahead_s,
            max_gap_s,
            stale_after_intervals,
            stale_min_s,
            evict_after_s,
            trust_after_samples,
            max_magnitude_pu,
            max_frequency_deviation_rad_s,
            retable_drift_pu
        );
    }
}

/// What ids no entry matches get.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Unmatched {
    #[default]
    Defaults,
    Reject,
}

/// One entry as written: settings fields, `monitor`, and (for
/// `[[converter]]`) `id`.
#[derive(Debug, Clone, Default)]
struct Entry {
    id: Option<String>,
    settings: Overrides,
    monitor: MonitorOverrides,
}

impl Entry {
    fn parse(mut t: toml::Table, what: &str) -> Result<Entry, Error> {
        let bad = |e: String| Error::Config(format!("farm file, {what}: {e}"));
        let id = match t.remove("id") {
            None => None,
            Some(toml::Value::String(s)) if !s.is_empty() => Some(s),
            Some(v) => return Err(bad(format!("id must be a non-empty string, got {v}"))),
        };
        let monitor = match t.remove("monitor") {
            None => MonitorOverrides::default(),
            Some(v) => v.try_into().map_err(|e| bad(format!("monitor: {e}")))?,
        };
        let settings = toml::Value::Table(t)
            .try_into()
            .map_err(|e| bad(e.to_string()))?;
        Ok(Entry {
            id,
            settings,
            monitor,
        })
    }

    /// This entry's profile over the defaults, over the base.
    fn profile(
        &self,
        defaults: &Entry,
        base: &Settings,
        base_cfg: &MonitorConfig,
        what: &str,
    ) -> Result<Profile, Error> {
        let preset = self
            .settings
            .preset
            .as_ref()
            .or(defaults.settings.preset.as_ref());
        let mut s = match preset {
            Some(p) => Settings::preset(p)?,
            None => base.clone(),
        };
        s.apply(&defaults.settings);
        s.apply(&self.settings);
        let mut cfg = base_cfg.clone();
        defaults.monitor.apply(&mut cfg);
        self.monitor.apply(&mut cfg);
        let named = |e: Error| Error::Config(format!("farm file, {what}: {e}"));
        cfg.validate().map_err(named)?;
        Profile::new(s, cfg).map_err(named)
    }
}

impl Farm {
    /// Read a farm file (see the module docs); `base` and `base_cfg` are
    /// what an entry starts from (the single-converter flags).
    pub fn from_toml_str(
        text: &str,
        base: &Settings,
        base_cfg: &MonitorConfig,
    ) -> Result<Farm, Error> {
        let bad = |e: String| Error::Config(format!("farm file: {e}"));
        let mut doc: toml::Table = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        let unmatched: Unmatched = match doc.remove("unmatched") {
            None => Unmatched::default(),
            Some(v) => v.try_into().map_err(|e| {
                bad(format!(
                    "unmatched must be \"defaults\" or \"reject\" ({e})"
                ))
            })?,
        };
        let defaults = match doc.remove("defaults") {
            None => Entry::default(),
            Some(toml::Value::Table(t)) => Entry::parse(t, "[defaults]")?,
            Some(_) => return Err(bad("[defaults] must be a table".into())),
        };
        if defaults.id.is_some() {
            return Err(bad("[defaults] has no id".into()));
        }
        let converters = match doc.remove("converter") {
            None => Vec::new(),
            Some(toml::Value::Array(a)) => a,
            Some(_) => {
                return Err(bad(
                    "converter must be an array of tables ([[converter]])".into()
                ))
            }
        };
        if let Some(k) = doc.keys().next() {
            return Err(bad(format!(
                "unknown key '{k}' (known: unmatched, defaults, converter)"
            )));
        }
        let mut entries = Vec::with_capacity(converters.len());
        for (k, v) in converters.into_iter().enumerate() {
            let toml::Value::Table(t) = v else {
                return Err(bad(format!("[[converter]] #{} must be a table", k + 1)));
            };
            let what = match t.get("id").and_then(|v| v.as_str()) {
                Some(id) => format!("[[converter]] #{} (id {id})", k + 1),
                None => format!("[[converter]] #{}", k + 1),
            };
            let e = Entry::parse(t, &what)?;
            let Some(id) = e.id.clone() else {
                return Err(bad(format!(
                    "{what} needs an id (a converter id or a glob such as wt-0*)"
                )));
            };
            entries.push((id, Arc::new(e.profile(&defaults, base, base_cfg, &what)?)));
        }
        let default = match unmatched {
            Unmatched::Defaults => Some(Arc::new(Entry::default().profile(
                &defaults,
                base,
                base_cfg,
                "[defaults]",
            )?)),
            Unmatched::Reject => None,
        };
        Ok(Farm { default, entries })
    }

    /// [`Farm::from_toml_str`] of a file.
    pub fn from_toml_file(
        path: &std::path::Path,
        base: &Settings,
        base_cfg: &MonitorConfig,
    ) -> Result<Farm, Error> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::Config(format!("cannot read {}: {e}", path.display())))?;
        Farm::from_toml_str(&text, base, base_cfg)
            .map_err(|e| Error::Config(format!("{}: {e}", path.display())))
    }
}

/// `*` matches any run of characters, `?` one; everything else itself.
pub fn glob_match(pattern: &str, text: &str) -> bool {
    let (p, t): (Vec<char>, Vec<char>) = (pattern.chars().collect(), text.chars().collect());
    let (mut pi, mut ti) = (0, 0);
    // The last `*` seen and the text position it was tried at.
    let mut star: Option<(usize, usize)> = None;
    while ti < t.len() {
        match p.get(pi) {
            Some('*') => {
                star = Some((pi, ti));
                pi += 1;
            }
            Some(&c) if c == '?' || c == t[ti] => {
                pi += 1;
                ti += 1;
            }
            _ => match star {
                // Let the last `*` take one more character.
                Some((sp, st)) => {
                    pi = sp + 1;
                    ti = st + 1;
                    star = Some((sp, st + 1));
                }
                None => return false,
            },
        }
    }
    p[pi..].iter().all(|&c| c == '*')
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> (Settings, MonitorConfig) {
        (
            Settings::preset("paper-eq19").unwrap(),
            MonitorConfig::default(),
        )
    }

    #[test]
    fn entries_layer_over_the_defaults_over_the_base() {
        let (s, c) = base();
        let farm = Farm::from_toml_str(
            r#"
            [defaults]
            x_over_r = 10.0
            monitor = { fault_enter_pu = 0.7 }
            [[converter]]
            id = "wt-0*"
            scr = 2.0
            [converter.monitor]
            fault_exit_pu = 0.9
            [[converter]]
            id = "wt-01"
            scr = 3.0
            [[converter]]
            id = "t1-*"
            preset = "paper-table1"
            [[converter]]
            id = "lim-*"
            pll_freq_limit_hz = 3.0
            "#,
            &s,
            &c,
        )
        .unwrap();
        let p = |id: &str| farm.profile(id).unwrap().settings.clone().unwrap();
        assert_eq!(
            (p("wt-01").scr, p("wt-01").x_over_r),
            (2.0, 10.0),
            "first match wins"
        );
        assert_eq!(p("wt-17").scr, s.scr, "the defaults over the base");
        assert_eq!(p("wt-17").x_over_r, 10.0);
        assert_eq!(p("t1-3").scr, 1.2, "its own preset");
        // A converter's own PLL frequency limiter: its model and its table key.
        let lim = farm.profile("lim-1").unwrap();
        assert_eq!(
            lim.model.pll.omega_limit_rad_s,
            Some(6.0 * std::f64::consts::PI)
        );
        assert_eq!(
            farm.profile("wt-17").unwrap().model.pll.omega_limit_rad_s,
            None
        );
        assert_ne!(
            crate::table::cache::key(&p("lim-1")),
            crate::table::cache::key(&p("wt-17"))
        );
        let cfg = &farm.profile("wt-02").unwrap().model.cfg;
        assert_eq!((cfg.fault_enter_pu, cfg.fault_exit_pu), (0.7, 0.9));
        assert_eq!(
            farm.profile("x").unwrap().model.cfg.fault_exit_pu,
            c.fault_exit_pu
        );
    }

    #[test]
    fn unmatched_ids_are_rejected_when_the_file_says_so_and_mistakes_are_named() {
        let (s, c) = base();
        let farm = Farm::from_toml_str(
            "unmatched = \"reject\"\n[[converter]]\nid = \"wt-*\"\n",
            &s,
            &c,
        )
        .unwrap();
        assert!(farm.profile("wt-9").is_some());
        assert!(farm.profile("pv-1").is_none());
        for (text, says) in [
            ("[[converter]]\nscr = 2.0\n", "needs an id"),
            ("[[converter]]\nid = \"a\"\nscrr = 2.0\n", "#1 (id a)"),
            (
                "[[converter]]\nid = \"a\"\nscr = -2.0\n",
                "scr must be a positive",
            ),
            (
                "[[converter]]\nid = \"a\"\nmonitor = { fault_enter_pu = 0.9 }\n",
                "fault_enter_pu",
            ),
            ("[defaults]\nmonitor = { nope = 1 }\n", "[defaults]"),
            ("unmatched = \"maybe\"\n", "unmatched"),
            ("turbines = 3\n", "unknown key 'turbines'"),
        ] {
            let e = Farm::from_toml_str(text, &s, &c).unwrap_err().to_string();
            assert!(e.contains(says), "{text}: {e}");
        }
    }

    #[test]
    fn globs_match_ids() {
        for (p, t, want) in [
            ("wt-01", "wt-01", true),
            ("wt-01", "wt-011", false),
            ("wt-0*", "wt-07", true),
            ("wt-0*", "wt-0", true),
            ("wt-0*", "wt-17", false),
            ("*", "", true),
            ("wt-?2", "wt-12", true),
            ("wt-?2", "wt-122", false),
            ("*-a*b", "feeder-axxb", true),
            ("*-a*b", "feeder-axxbc", false),
            ("f?-*-*", "f1-x-y", true),
            ("", "x", false),
        ] {
            assert_eq!(glob_match(p, t), want, "{p} vs {t}");
        }
    }
}

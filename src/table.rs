//! The TLRoA of every ramp-rate setting of a scenario.
//!
//! The final post-fault system is the same for every ramp rate, so the
//! Lyapunov function and its level are found once; the backward maps are
//! independent and run in parallel (rayon, one ramp rate per task). They
//! also fail independently: a ramp rate whose TLRoA the engine cannot
//! compute is kept as a [`FailedRamp`] with its reason, the others are
//! used, and that ramp rate is reported as not known (never stable).

use crate::lyapunov::{auto_level, AutoLevel, QuadraticLyapunov};
use crate::model::pll::PostFault;
use crate::model::{Level, Mat2, Scenario, SystemParams};
use crate::tlroa::{Tlroa, TlroaOptions};
use crate::validate::validate_boundary;
use crate::Error;
use rayon::prelude::*;

/// One ramp-rate setting: its post-clearing system and TLRoA.
#[derive(Debug, Clone)]
pub struct RampEntry {
    /// [A/s]
    pub ramp_a_per_s: f64,
    pub system: PostFault,
    pub tlroa: Tlroa,
}

/// A ramp-rate setting whose TLRoA could not be computed.
#[derive(Debug, Clone)]
pub struct FailedRamp {
    /// [A/s]
    pub ramp_a_per_s: f64,
    pub system: PostFault,
    /// Why, in one line (the engine's error).
    pub reason: String,
}

/// One ramp rate of a table: its TLRoA, or why there is none.
pub type RampSlot<'a> = Result<&'a RampEntry, &'a FailedRamp>;

/// The TLRoAs of all ramp rates of a scenario, sharing one Lyapunov function.
#[derive(Debug, Clone)]
pub struct TlroaTable {
    pub params: SystemParams,
    pub scenario: Scenario,
    pub lyapunov: QuadraticLyapunov,
    /// The level used (given, or found).
    pub level: f64,
    /// How the level was found, when it was `auto`.
    pub auto_level: Option<AutoLevel>,
    /// The ramp rates whose TLRoA was computed, in the scenario's order.
    pub entries: Vec<RampEntry>,
    /// The ramp rates whose TLRoA could not be computed (not known).
    pub failed: Vec<FailedRamp>,
    /// Computed with engine options other than the defaults
    /// ([`TlroaTable::compute_with`]): not what the cache's key stands for.
    tuned: bool,
    /// Some ramp rates still being computed ([`STILL_COMPUTING`]).
    partial: bool,
}

/// The reason of a ramp rate that a partial table
/// ([`TlroaTable::compute_progressive`]) does not have yet.
pub const STILL_COMPUTING: &str = "TLRoA still being computed";

/// Boundary segments probed per ramp rate of a limited PLL
/// ([`TlroaTable::checked`]): 400 finds the 5 wrong probes of the one
/// limited converter of the space known to need it (seed 92026 draw 5 of
/// `model::space`, 43.6 kA/s); 0.22–0.29 s of CPU per ramp rate on the 3 Hz
/// presets (release, measured through `tlroa validate`).
pub const LIMITED_PROBE_SEGMENTS: usize = 400;

impl TlroaTable {
    /// Compute every ramp rate's TLRoA; `on_done` is called (from any thread)
    /// as each one finishes, for progress bars. A ramp rate whose TLRoA
    /// fails is kept in [`TlroaTable::failed`]; it is an error only when
    /// the shared part (systems, Lyapunov function, level) fails or no ramp
    /// rate at all could be computed.
    pub fn compute(
        params: &SystemParams,
        scenario: &Scenario,
        on_done: &(dyn Fn(f64) + Sync),
    ) -> Result<TlroaTable, Error> {
        Self::compute_with(params, scenario, &|_| {}, on_done)
    }

    /// [`TlroaTable::compute`] with the engine's options adjusted by `tune`
    /// (e.g. a sample cap).
    pub fn compute_with(
        params: &SystemParams,
        scenario: &Scenario,
        tune: &(dyn Fn(&mut TlroaOptions) + Sync),
        on_done: &(dyn Fn(f64) + Sync),
    ) -> Result<TlroaTable, Error> {
        Self::compute_inner(params, scenario, tune, on_done, None)
    }

    /// [`TlroaTable::compute`], and `on_partial` called (from any thread)
    /// with the table as it stands each time a ramp rate is done while
    /// others are not: those are not known, with [`STILL_COMPUTING`] as
    /// their reason. A monitor can serve the ramp rates that are ready
    /// instead of waiting seconds for one that is slow to trace or to fail.
    pub fn compute_progressive(
        params: &SystemParams,
        scenario: &Scenario,
        on_partial: &(dyn Fn(TlroaTable) + Sync),
    ) -> Result<TlroaTable, Error> {
        Self::compute_inner(params, scenario, &|_| {}, &|_| {}, Some(on_partial))
    }

    fn compute_inner(
        params: &SystemParams,
        scenario: &Scenario,
        tune: &(dyn Fn(&mut TlroaOptions) + Sync),
        on_done: &(dyn Fn(f64) + Sync),
        on_partial: Option<&(dyn Fn(TlroaTable) + Sync)>,
    ) -> Result<TlroaTable, Error> {
        let (shell, systems) = Self::prepare(params, scenario)?;
        let mut opts = TlroaOptions::new(
            shell.level,
            scenario.settle_s,
            scenario.boundary_tol,
            scenario.omega_scale_rad_s,
        );
        // Resolve and index only the ω band the fault's post-clearing
        // states reach; without a pre-fault equilibrium there is no fault
        // trajectory to bound it, and the whole plane is traced.
        opts.band_x2 = systems
            .first()
            .and_then(|post| crate::assessment::clearing_band(params, scenario, post).ok());
        let defaults = opts;
        tune(&mut opts);
        let tuned = opts != defaults;
        let lyapunov = shell.lyapunov;
        let all = systems.clone();
        // The ramp rates done so far, in the scenario's order (for partial tables).
        let done: std::sync::Mutex<Vec<Option<Result<RampEntry, FailedRamp>>>> =
            std::sync::Mutex::new(vec![None; all.len()]);
        // Boxed: a failure is rare and large beside an entry.
        let results: Vec<Result<RampEntry, Box<(FailedRamp, Error)>>> = systems
            .into_par_iter()
            .enumerate()
            .map(|(k, system)| {
                let r = Tlroa::compute(&system, &lyapunov, &opts);
                on_done(system.ramp_a_per_s);
                let r = match r {
                    Ok(tlroa) => shell.checked(RampEntry {
                        ramp_a_per_s: system.ramp_a_per_s,
                        system,
                        tlroa,
                    }),
                    Err(e) => Err(Box::new((
                        FailedRamp {
                            ramp_a_per_s: system.ramp_a_per_s,
                            system,
                            reason: one_line(&e.to_string()),
                        },
                        e,
                    ))),
                };
                if let Some(on_partial) = on_partial {
                    let partial = {
                        let mut done = done.lock().unwrap_or_else(|p| p.into_inner());
                        done[k] = Some(match &r {
                            Ok(e) => Ok(e.clone()),
                            Err(b) => Err(b.0.clone()),
                        });
                        shell.partial(&done, &all, tuned)
                    };
                    if let Some(t) = partial {
                        on_partial(t);
                    }
                }
                r
            })
            .collect();
        let (mut entries, mut failed, mut first_error) = (Vec::new(), Vec::new(), None);
        for r in results {
            match r {
                Ok(e) => entries.push(e),
                Err(b) => {
                    let (f, e) = *b;
                    failed.push(f);
                    first_error.get_or_insert(e);
                }
            }
        }
        match first_error {
            Some(e) if entries.is_empty() => Err(e),
            _ => Ok(TlroaTable {
                entries,
                failed,
                tuned,
                ..shell
            }),
        }
    }

    /// The table as it stands while some ramp rates are still computed
    /// (`None` once all are done, or while none is usable).
    fn partial(
        &self,
        done: &[Option<Result<RampEntry, FailedRamp>>],
        systems: &[PostFault],
        tuned: bool,
    ) -> Option<TlroaTable> {
        let ready = done.iter().any(|d| matches!(d, Some(Ok(_))));
        if !ready || done.iter().all(Option::is_some) {
            return None;
        }
        let mut t = TlroaTable {
            tuned,
            partial: true,
            ..self.clone()
        };
        for (d, system) in done.iter().zip(systems) {
            match d {
                Some(Ok(e)) => t.entries.push(e.clone()),
                Some(Err(f)) => t.failed.push(f.clone()),
                None => t.failed.push(FailedRamp {
                    ramp_a_per_s: system.ramp_a_per_s,
                    system: system.clone(),
                    reason: STILL_COMPUTING.into(),
                }),
            }
        }
        Some(t)
    }

    /// With a PLL frequency limiter the backward problem can be ill
    /// conditioned (in saturation ξ leaves the limit backwards at
    /// e^{(k_i/k_p)t}, and the normal errors of the front with it), so each
    /// limited TLRoA is checked against brute force before it is served:
    /// boundary probes ([`validate_boundary`], [`LIMITED_PROBE_SEGMENTS`]
    /// segments, one tolerance off). A ramp rate with a probe called stable
    /// that does not settle is not known, with the rejection as its error.
    fn checked(&self, e: RampEntry) -> Result<RampEntry, Box<(FailedRamp, Error)>> {
        // (Only a limited PLL is probed.)
        if self.params.pll.freq_limit_rad_s.is_none() {
            return Ok(e);
        }
        let reason = match validate_boundary(self, &e, LIMITED_PROBE_SEGMENTS, 1.0) {
            Ok(b) if b.false_stable == 0 => return Ok(e),
            Err(err) => format!("TLRoA not checked against brute force: {err}"),
            Ok(b) => format!(
                "TLRoA not trusted: {} states one boundary tolerance inside it do not settle by brute force ({} probed to either side; a PLL frequency limiter makes the backward problem ill-conditioned here)",
                b.false_stable, b.probes
            ),
        };
        let reason = one_line(&reason);
        Err(Box::new((
            FailedRamp {
                ramp_a_per_s: e.ramp_a_per_s,
                system: e.system,
                reason: reason.clone(),
            },
            Error::Boundary(reason),
        )))
    }

    /// Every ramp rate of the scenario, in its order: the TLRoA, or why not.
    pub fn ramps(&self) -> impl Iterator<Item = RampSlot<'_>> + '_ {
        self.scenario.ramp_rates_a_per_s.iter().filter_map(|&r| {
            match self.entries.iter().find(|e| e.ramp_a_per_s == r) {
                Some(e) => Some(Ok(e)),
                None => self.failed.iter().find(|f| f.ramp_a_per_s == r).map(Err),
            }
        })
    }

    /// The post-clearing system of the scenario's first ramp rate (its
    /// equilibrium is every ramp rate's: the final system is shared).
    pub fn first_system(&self) -> &PostFault {
        match self.ramps().next() {
            Some(Ok(e)) => &e.system,
            Some(Err(f)) => &f.system,
            None => unreachable!("a table has at least one ramp rate"),
        }
    }

    /// Whether every ramp rate's TLRoA was computed.
    pub fn is_complete(&self) -> bool {
        self.failed.is_empty()
    }

    /// Whether some ramp rates are still being computed (a table given
    /// out by [`TlroaTable::compute_progressive`] before its end).
    pub fn is_partial(&self) -> bool {
        self.partial
    }

    /// Everything but the TLRoAs: the systems, the Lyapunov function, the level.
    fn prepare(
        params: &SystemParams,
        scenario: &Scenario,
    ) -> Result<(TlroaTable, Vec<PostFault>), Error> {
        let systems: Vec<PostFault> = scenario
            .ramp_rates_a_per_s
            .iter()
            .map(|&r| PostFault::new(params, scenario, r))
            .collect::<Result<_, _>>()?;
        let first = systems
            .first()
            .ok_or_else(|| Error::Config("at least one ramp rate is needed".into()))?;
        let InitialSet {
            lyapunov,
            level,
            auto_level: auto,
        } = InitialSet::of(first, scenario.q, scenario.level)?;
        Ok((
            TlroaTable {
                params: *params,
                scenario: scenario.clone(),
                lyapunov,
                level,
                auto_level: auto,
                entries: Vec::new(),
                failed: Vec::new(),
                tuned: false,
                partial: false,
            },
            systems,
        ))
    }
}

/// The engine's initial set `V ≤ c` around the post-fault equilibrium: the
/// Lyapunov function of the linearised final system with the settings' `Q`,
/// and the level, given or automatic (held clear of a PLL frequency limit).
/// The bench's truth uses the same set ([`crate::bench`]'s target set).
#[derive(Debug, Clone, Copy)]
pub struct InitialSet {
    pub lyapunov: QuadraticLyapunov,
    pub level: f64,
    /// How the automatic level was found (`None` when given).
    pub auto_level: Option<AutoLevel>,
}

impl InitialSet {
    /// Of the final system of `system` (any ramp rate's: they share it).
    pub fn of(system: &PostFault, q: [[f64; 2]; 2], level: Level) -> Result<InitialSet, Error> {
        let q = Mat2::new(q[0][0], q[0][1], q[1][0], q[1][1]);
        let lyapunov = QuadraticLyapunov::for_system(system, &q)?;
        // The level at which the ellipse's |ω| reaches the PLL's frequency
        // limit: the initial set, where the linearisation and V hold, must
        // stay clear of the limiter's kink (max ω on V = c is √(c (P⁻¹)₂₂)).
        let limit_level = system.model.omega_limit_rad_s.map(|lim| {
            let p_inv_22 = lyapunov
                .p
                .try_inverse()
                .map_or(f64::INFINITY, |m| m[(1, 1)]);
            lim * lim / p_inv_22
        });
        let (level, auto_level) = match level {
            Level::Given(c) => (c, None),
            Level::Auto => {
                let mut a = auto_level(system, &lyapunov, 720, 1e3);
                if let Some(cap) = limit_level {
                    a.level = a.level.min(AUTO_LEVEL_UNDER_LIMIT * cap);
                }
                (a.level, Some(a))
            }
        };
        if let (Some(cap), Some(lim)) = (limit_level, system.model.omega_limit_rad_s) {
            if !(level < cap) {
                return Err(Error::Config(format!(
                    "the PLL frequency limit {:.3} Hz is reached inside the initial set V ≤ {level} \
                     (|ω| up to {:.3} rad/s there): the limiter must be inactive around the \
                     post-fault equilibrium; lower the level or raise the limit",
                    lim / std::f64::consts::TAU,
                    lim * (level / cap).sqrt()
                )));
            }
        }
        Ok(InitialSet {
            lyapunov,
            level,
            auto_level,
        })
    }
}

/// With a frequency limit, the automatic level at most this share of the
/// level where the ellipse reaches the limit: |ω| up to 0.9 × the limit on
/// it (the level goes with ω², so 0.9²).
const AUTO_LEVEL_UNDER_LIMIT: f64 = 0.81;

/// The first line of an error message, for status lines and margins.
fn one_line(s: &str) -> String {
    s.lines().next().unwrap_or_default().to_string()
}

/// On-disk cache of tables, keyed by a hash of every setting that affects them.
pub mod cache {
    use super::*;
    use crate::model::Settings;
    use crate::tlroa::StoredTlroa;
    use sha2::{Digest, Sha256};
    use std::path::{Path, PathBuf};

    /// Bump when the engine changes what it computes.
    // 2: tables cached before 2026-12-13 differ from what the engine computes
    // now (found by replaying a live recording made with a cached table).
    // 3: front tracking on the current front, the covered ω band (which
    // depends on the horizon).
    // 4: the settling phase cut short on a Hausdorff test of the in-band
    // front (the normal-speed test never passed on fast PLLs); crowded
    // points near the band dropped.
    // 5: straight in-band segments tracked up to 2 tolerances (split to the
    // tolerance at t = 0); far family points guessed on the current curve.
    // 6: the convergence test on the cylinder (δ folded); a skip that
    // mattered resumes from the front at the skip when that is cheaper.
    // 7: a family's scattered points put on the current curve instead.
    // 8: far points' tolerance grows 4× faster with their distance.
    // 9: points advanced four abreast (`wide`'s `sin`, within an ulp or two
    // of libm's: the same steps, states differing in the last bits).
    // 10: the lanes' step control in vector arithmetic (`wide`'s ln, exp).
    // 11: a limited PLL's TLRoA is served only if its boundary probes agree
    // with brute force (`TlroaTable::checked`).
    // 12: a limited PLL's probes include the middle of thin tongues
    // (`validate::validate_boundary`), which can refuse what 11 served.
    // 13: a TLRoA with thin tongues is traced again at rtol 10⁻⁷
    // (`Tlroa::has_thin_tongue`).
    // 14: the retry at rtol 10⁻⁷ has 6× the work cap: ramp rates that
    // failed (and were cached as failed) can be computed now.
    // 15: the settling phase is skipped once the front covers the compared
    // band on the cylinder (`front.rs`, `band_covered`).
    const ENGINE_VERSION: u32 = 15;

    #[derive(serde::Serialize, serde::Deserialize)]
    struct Stored {
        key: String,
        entries: Vec<(f64, StoredTlroa)>,
        /// Ramp rates [A/s] whose TLRoA failed, and why: a failure is as
        /// deterministic as a TLRoA (the caps count work, not time), so a
        /// restart need not spend the seconds it took to fail again.
        #[serde(default)]
        failed: Vec<(f64, String)>,
    }

    /// The hash of everything that goes into a table: all settings (the
    /// horizon too: it bounds the covered ω band) and the engine version.
    pub fn key(settings: &Settings) -> String {
        let text = serde_json::to_string(&(ENGINE_VERSION, settings)).expect("settings serialise");
        let digest = Sha256::digest(text.as_bytes());
        digest.iter().take(16).map(|b| format!("{b:02x}")).collect()
    }

    fn path(dir: &Path, key: &str) -> PathBuf {
        dir.join(format!("tlroa-table-{key}.json"))
    }

    /// What the cache has for some settings.
    #[derive(Debug)]
    pub enum Lookup {
        Hit(Box<TlroaTable>),
        /// No file for them (or no cache directory).
        Miss,
        /// A file is there but cannot be used (truncated, corrupt, written
        /// for other settings, a polygon that is not one): recompute, and
        /// say why.
        Unusable(String),
    }

    impl Lookup {
        pub fn hit(self) -> Option<TlroaTable> {
            match self {
                Lookup::Hit(t) => Some(*t),
                _ => None,
            }
        }
    }

    /// A stored polygon the index can be built from: at least three
    /// vertices, as many δ as ω, every number finite.
    fn check_stored(t: &StoredTlroa) -> Result<(), String> {
        let n = t.delta_rad.len();
        if n < 3 || t.omega_rad_s.len() != n {
            return Err(format!(
                "a polygon of {n} δ and {} ω values",
                t.omega_rad_s.len()
            ));
        }
        let finite = t
            .delta_rad
            .iter()
            .chain(&t.omega_rad_s)
            .chain([&t.duration_s, &t.level, &t.settle_s, &t.boundary_tol])
            .all(|x| x.is_finite());
        if !finite {
            return Err("a number that is not finite".into());
        }
        Ok(())
    }

    /// The cached table for these settings, if one is stored and usable.
    /// Never panics on what it reads: anything wrong is [`Lookup::Unusable`].
    pub fn load(dir: &Path, settings: &Settings) -> Lookup {
        let key = key(settings);
        let file = path(dir, &key);
        let text = match std::fs::read_to_string(&file) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Lookup::Miss,
            Err(e) => return Lookup::Unusable(format!("{}: {e}", file.display())),
        };
        let bad = |why: String| Lookup::Unusable(format!("{}: {why}", file.display()));
        let stored: Stored = match serde_json::from_str(&text) {
            Ok(s) => s,
            Err(e) => return bad(format!("not a table ({e})")),
        };
        if stored.key != key {
            return bad(format!("written for other settings (key {})", stored.key));
        }
        if stored.entries.len() + stored.failed.len() != settings.ramp_ka_per_s.len() {
            return bad(format!(
                "{} ramp rates, the settings have {}",
                stored.entries.len() + stored.failed.len(),
                settings.ramp_ka_per_s.len()
            ));
        }
        let (shell, systems) = match TlroaTable::prepare(&settings.system(), &settings.scenario()) {
            Ok(x) => x,
            Err(e) => return bad(e.to_string()),
        };
        let (mut entries, mut failed) = (Vec::new(), Vec::new());
        let (mut ok, mut not) = (stored.entries.into_iter(), stored.failed.into_iter());
        let (mut next_ok, mut next_not) = (ok.next(), not.next());
        // Both lists are in the settings' order; each ramp rate is in one.
        for system in systems {
            let ramp = system.ramp_a_per_s;
            if next_not.as_ref().is_some_and(|(r, _)| *r == ramp) {
                let (_, reason) = next_not.take().expect("just checked");
                next_not = not.next();
                failed.push(FailedRamp {
                    ramp_a_per_s: ramp,
                    system,
                    reason,
                });
                continue;
            }
            let Some((stored_ramp, t)) = next_ok.take() else {
                return bad(format!("no TLRoA or failure stored for {ramp} A/s"));
            };
            next_ok = ok.next();
            if stored_ramp != ramp {
                return bad(format!(
                    "ramp rate {stored_ramp} A/s, the settings' is {ramp}"
                ));
            }
            if let Err(why) = check_stored(&t) {
                return bad(format!("{ramp} A/s: {why}"));
            }
            let tlroa = match Tlroa::from_stored(t) {
                Ok(t) => t,
                Err(e) => return bad(format!("{ramp} A/s: {e}")),
            };
            entries.push(RampEntry {
                ramp_a_per_s: ramp,
                system,
                tlroa,
            });
        }
        if entries.is_empty() {
            return bad("no ramp rate with a TLRoA".into());
        }
        // Used: the newest in the pruning order.
        let _ = std::fs::File::options()
            .append(true)
            .open(&file)
            .and_then(|f| f.set_modified(std::time::SystemTime::now()));
        Lookup::Hit(Box::new(TlroaTable {
            entries,
            failed,
            ..shell
        }))
    }

    /// Tables kept in a cache directory: each operating point the monitor
    /// drifted to leaves one, so the least recently used go.
    pub const KEEP: usize = 8;

    /// Remove all but the `keep` most recently used tables (stored or
    /// loaded) of `dir`; returns how many went.
    pub fn prune(dir: &Path, keep: usize) -> std::io::Result<usize> {
        let mut files: Vec<(std::time::SystemTime, PathBuf)> = std::fs::read_dir(dir)?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("tlroa-table-") && n.ends_with(".json"))
            })
            .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
            .collect();
        files.sort_by_key(|f| std::cmp::Reverse(f.0));
        let mut removed = 0;
        for (_, p) in files.into_iter().skip(keep) {
            if std::fs::remove_file(&p).is_ok() {
                removed += 1;
            }
        }
        Ok(removed)
    }

    /// Store a table (atomically: write, then rename), its failed ramp
    /// rates with their reasons. A table computed with adjusted engine
    /// options (not what the key stands for), without any TLRoA or still
    /// partial is not stored: an [`std::io::ErrorKind::InvalidInput`] error.
    pub fn store(dir: &Path, settings: &Settings, table: &TlroaTable) -> std::io::Result<PathBuf> {
        let refuse = |why: &str| Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, why));
        if table.tuned {
            return refuse("a table computed with adjusted engine options is not cached");
        }
        if table.entries.is_empty() {
            return refuse("a table without a TLRoA is not cached");
        }
        if table.partial {
            return refuse("a table whose ramp rates are still being computed is not cached");
        }
        std::fs::create_dir_all(dir)?;
        let key = key(settings);
        let stored = Stored {
            key: key.clone(),
            entries: table
                .entries
                .iter()
                .map(|e| (e.ramp_a_per_s, e.tlroa.to_stored()))
                .collect(),
            failed: table
                .ramps()
                .filter_map(|r| r.err())
                .map(|f| (f.ramp_a_per_s, f.reason.clone()))
                .collect(),
        };
        let final_path = path(dir, &key);
        // A file of this process's own: two processes may store at once.
        let tmp = final_path.with_extension(format!("{}.tmp", std::process::id()));
        std::fs::write(
            &tmp,
            serde_json::to_vec(&stored).map_err(std::io::Error::other)?,
        )?;
        std::fs::rename(&tmp, &final_path)?;
        let _ = prune(dir, KEEP);
        Ok(final_path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The initial ellipse must clear the PLL's frequency limit: a given
    /// level that reaches it is refused in one line, the automatic level is
    /// held below it (max |ω| on the ellipse 0.9 × the limit).
    #[test]
    fn the_initial_set_stays_clear_of_the_frequency_limit() {
        let mut s = Settings::preset("paper-eq19").unwrap();
        s.level = Level::Auto;
        let (free, _) = TlroaTable::prepare(&s.system(), &s.scenario()).unwrap();
        // Auto level 0.016: |ω| up to 0.35 rad/s on its ellipse; limit it at 0.3 rad/s.
        let lim = 0.3;
        s.pll_freq_limit_hz = Some(lim / std::f64::consts::TAU);
        let (t, _) = TlroaTable::prepare(&s.system(), &s.scenario()).unwrap();
        let omega_max = |level: f64| (level * t.lyapunov.p.try_inverse().unwrap()[(1, 1)]).sqrt();
        assert!(omega_max(free.level) > lim, "{}", free.level);
        assert!((omega_max(t.level) - 0.9 * lim).abs() < 1e-9, "{}", t.level);
        s.level = Level::Given(free.level);
        let e = TlroaTable::prepare(&s.system(), &s.scenario()).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("limiter must be inactive") && !msg.contains('\n'),
            "{msg}"
        );
        // Below the limit, a given level is kept.
        let given = 0.5 * t.level;
        s.level = Level::Given(given);
        assert_eq!(
            TlroaTable::prepare(&s.system(), &s.scenario())
                .unwrap()
                .0
                .level,
            given
        );
    }
    use crate::model::Settings;

    #[test]
    fn cache_round_trips_and_is_keyed_by_the_settings() {
        let s = Settings::preset("paper-eq19").unwrap();
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("tlroa-cache-test-{}", std::process::id()));
        cache::store(&dir, &s, &t).unwrap();
        let back = cache::load(&dir, &s).hit().unwrap();
        for (a, b) in t.entries.iter().zip(&back.entries) {
            assert_eq!(a.tlroa.vertices(), b.tlroa.vertices());
            for p in [
                crate::model::Vec2::new(0.5, 3.0),
                crate::model::Vec2::new(-2.0, 10.0),
            ] {
                assert_eq!(a.tlroa.signed_distance(&p), b.tlroa.signed_distance(&p));
            }
        }
        let mut other = s.clone();
        other.scr = 1.3;
        assert!(matches!(cache::load(&dir, &other), cache::Lookup::Miss));
        assert_ne!(cache::key(&s), cache::key(&other));
        let _ = std::fs::remove_dir_all(dir);
    }

    /// A truncated, corrupt, foreign or hand-edited file is unusable, with
    /// a reason, never a panic; storing again replaces it.
    #[test]
    fn bad_cache_files_are_unusable_and_say_why() {
        let s = Settings::preset("paper-eq19").unwrap();
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("tlroa-cache-bad-{}", std::process::id()));
        let file = cache::store(&dir, &s, &t).unwrap();
        let good = std::fs::read_to_string(&file).unwrap();
        let mut other = s.clone();
        other.scr = 1.3;
        let foreign_file = cache::store(&dir, &other, &t).unwrap();
        let foreign = std::fs::read_to_string(&foreign_file).unwrap();
        let mut doc: serde_json::Value = serde_json::from_str(&good).unwrap();
        doc["entries"][0][1]["delta_rad"] = serde_json::json!([0.1, 0.2]);
        doc["entries"][0][1]["omega_rad_s"] = serde_json::json!([1.0, 2.0]);
        let two_vertices = doc.to_string();
        let mut doc: serde_json::Value = serde_json::from_str(&good).unwrap();
        doc["entries"][1][1]["omega_rad_s"][3] = serde_json::json!(null);
        let a_null = doc.to_string();
        let mut doc: serde_json::Value = serde_json::from_str(&good).unwrap();
        doc["entries"][1][1]["delta_rad"][0] = serde_json::json!(123456.5);
        let infinite = doc.to_string().replace("123456.5", "1e400");
        let cases = [
            ("truncated", good[..good.len() / 2].to_string()),
            ("empty", String::new()),
            ("not JSON", "\u{0}\u{1} garbage".to_string()),
            ("foreign", foreign),
            ("two vertices", two_vertices),
            ("a null", a_null),
            ("infinite", infinite),
        ];
        for (what, text) in cases {
            std::fs::write(&file, text).unwrap();
            match cache::load(&dir, &s) {
                cache::Lookup::Unusable(why) => eprintln!("{what}: {why}"),
                other => panic!("{what}: {other:?}"),
            }
        }
        cache::store(&dir, &s, &t).unwrap();
        assert!(cache::load(&dir, &s).hit().is_some());
        let _ = std::fs::remove_dir_all(dir);
    }

    /// Only the most recently used tables stay (each drift recompute
    /// stores one).
    #[test]
    fn the_cache_keeps_the_most_recently_used_tables() {
        let s = Settings::preset("paper-eq19").unwrap();
        let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("tlroa-cache-prune-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let count = || std::fs::read_dir(&dir).unwrap().count();
        for k in 0..cache::KEEP + 5 {
            let mut drifted = s.clone();
            drifted.pre_iq_pu = 0.01 * k as f64;
            cache::store(&dir, &drifted, &t).unwrap();
            // The newest is kept; a moment apart, so the order is clear.
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(count(), cache::KEEP);
        let mut newest = s.clone();
        newest.pre_iq_pu = 0.01 * (cache::KEEP + 4) as f64;
        assert!(cache::load(&dir, &newest).hit().is_some());
        let mut oldest = s.clone();
        oldest.pre_iq_pu = 0.0;
        assert!(matches!(cache::load(&dir, &oldest), cache::Lookup::Miss));
        let _ = std::fs::remove_dir_all(dir);
    }

    /// A sample cap between the two ramp rates' sample counts fails the
    /// one that needs more: the table keeps the other, says why for the
    /// failed one, and (its cap not the default) is not cached; a cap
    /// below both fails the table.
    #[test]
    fn one_ramp_rate_that_fails_leaves_the_others() {
        let s = Settings::preset("paper-eq19").unwrap();
        let (p, sc) = (s.system(), s.scenario());
        let full = TlroaTable::compute(&p, &sc, &|_| {}).unwrap();
        assert!(full.is_complete());
        let n: Vec<usize> = full.entries.iter().map(|e| e.tlroa.samples()).collect();
        let (big, small) = if n[0] > n[1] { (0, 1) } else { (1, 0) };
        assert!(n[big] > n[small], "sample counts {n:?}");
        let cap = (n[big] + n[small]) / 2;
        let done = std::sync::atomic::AtomicUsize::new(0);
        let t = TlroaTable::compute_with(&p, &sc, &|o| o.max_samples = cap, &|_| {
            done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .unwrap();
        assert_eq!(done.into_inner(), 2, "progress counts the failed ramp too");
        assert_eq!(t.entries.len(), 1);
        assert_eq!(t.failed.len(), 1);
        let f = &t.failed[0];
        assert_eq!(f.ramp_a_per_s, sc.ramp_rates_a_per_s[big]);
        assert!(f.reason.contains(&cap.to_string()), "{}", f.reason);
        assert!(!f.reason.contains('\n'));
        let slots: Vec<bool> = t.ramps().map(|r| r.is_ok()).collect();
        let mut want = vec![true, true];
        want[big] = false;
        assert_eq!(
            slots, want,
            "the scenario's order, the failed one in its place"
        );
        assert_eq!(
            t.entries[0].tlroa.vertices(),
            full.entries[small].tlroa.vertices()
        );
        // Computed with a cap of its own: not what the cache's key stands for.
        let dir = std::env::temp_dir().join(format!("tlroa-cache-tuned-{}", std::process::id()));
        let e = cache::store(&dir, &s, &t).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        assert!(matches!(cache::load(&dir, &s), cache::Lookup::Miss));
        let none = TlroaTable::compute_with(&p, &sc, &|o| o.max_samples = 3, &|_| {});
        assert!(matches!(none, Err(crate::Error::Boundary(_))), "{none:?}");
        let _ = std::fs::remove_dir_all(dir);
    }

    /// A table with a failed ramp rate is cached with the failure's reason
    /// (a restart does not spend the seconds it took to fail again), in its
    /// place among the ramp rates; one whose ramp rates all failed is not
    /// stored.
    #[test]
    fn a_failed_ramp_rate_is_cached_with_its_reason() {
        let s = Settings::preset("paper-eq19").unwrap();
        let full = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("tlroa-cache-failure-{}", std::process::id()));
        for gone in 0..2 {
            let mut t = full.clone();
            let e = t.entries.remove(gone);
            let reason = format!("more than 4000000 point-intervals ({gone})");
            t.failed.push(FailedRamp {
                ramp_a_per_s: e.ramp_a_per_s,
                system: e.system,
                reason: reason.clone(),
            });
            cache::store(&dir, &s, &t).unwrap();
            let back = cache::load(&dir, &s).hit().unwrap();
            let slots: Vec<Result<f64, String>> = back
                .ramps()
                .map(|r| r.map(|e| e.ramp_a_per_s).map_err(|f| f.reason.clone()))
                .collect();
            let mut want: Vec<Result<f64, String>> =
                full.entries.iter().map(|e| Ok(e.ramp_a_per_s)).collect();
            want[gone] = Err(reason);
            assert_eq!(slots, want);
            let kept = &back.entries[0];
            assert_eq!(
                kept.tlroa.vertices(),
                full.entries[1 - gone].tlroa.vertices()
            );
            assert_eq!(back.failed[0].system.ramp_a_per_s, e.ramp_a_per_s);
        }
        // Every ramp rate failed: not a table to keep.
        let mut none = full.clone();
        for e in std::mem::take(&mut none.entries) {
            none.failed.push(FailedRamp {
                ramp_a_per_s: e.ramp_a_per_s,
                system: e.system,
                reason: "x".into(),
            });
        }
        let e = cache::store(&dir, &s, &none).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        let _ = std::fs::remove_dir_all(dir);
    }

    /// While a ramp rate is still traced the table as it stands is given
    /// out: the ready ramp rates, the others not known with
    /// [`STILL_COMPUTING`], never cached; the whole table then has the same
    /// TLRoAs.
    #[test]
    fn a_partial_table_has_the_ramp_rates_that_are_ready() {
        let s = Settings::preset("paper-eq19").unwrap();
        let partials = std::sync::Mutex::new(Vec::new());
        let t = TlroaTable::compute_progressive(&s.system(), &s.scenario(), &|p| {
            partials.lock().unwrap().push(p)
        })
        .unwrap();
        assert!(t.is_complete() && !t.is_partial());
        let partials = partials.into_inner().unwrap();
        // Two ramp rates: the first one done leaves one to go.
        assert_eq!(partials.len(), 1);
        let p = &partials[0];
        assert!(p.is_partial());
        assert_eq!((p.entries.len(), p.failed.len()), (1, 1));
        assert_eq!(p.failed[0].reason, STILL_COMPUTING);
        let ready = &p.entries[0];
        let whole = t
            .entries
            .iter()
            .find(|e| e.ramp_a_per_s == ready.ramp_a_per_s);
        assert_eq!(whole.unwrap().tlroa.vertices(), ready.tlroa.vertices());
        let order: Vec<f64> = p
            .ramps()
            .map(|r| r.map_or_else(|f| f.ramp_a_per_s, |e| e.ramp_a_per_s))
            .collect();
        assert_eq!(order, s.scenario().ramp_rates_a_per_s);
        let dir = std::env::temp_dir().join(format!("tlroa-cache-partial-{}", std::process::id()));
        let e = cache::store(&dir, &s, p).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        assert!(matches!(cache::load(&dir, &s), cache::Lookup::Miss));
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn faster_ramp_has_the_smaller_tlroa() {
        for preset in ["paper-eq19", "paper-table1"] {
            let s = Settings::preset(preset).unwrap();
            let t = TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap();
            let (slow, fast) = (&t.entries[0].tlroa, &t.entries[1].tlroa);
            eprintln!(
                "{preset}: areas {:.3} / {:.3}, samples {} / {}, {:.1} / {:.1} ms",
                slow.area(),
                fast.area(),
                slow.samples(),
                fast.samples(),
                slow.compute_ms,
                fast.compute_ms
            );
            assert!(fast.area() < slow.area());
        }
    }
}

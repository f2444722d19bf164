//! The boundary-probe check shared by the engine tests (`tests/engine.rs`,
//! `tests/engine_limiter.rs`, `tests/engine_space.rs`); included by path so
//! that they need none of `common/mod.rs`'s transport helpers.

use tlroa::table::TlroaTable;
use tlroa::validate::validate_boundary;

/// For every ramp rate of `table`: at least `min_probes` points one
/// tolerance to either side of up to `segments` in-band boundary segments
/// (or in the middle of a thin tongue there) were simulated, and each is on
/// the side the TLRoA says (brute force). `rerun` goes into the failure
/// message (how to reproduce it).
#[allow(dead_code)] // (not every test file that includes this uses it)
pub fn boundary_agrees(
    name: &str,
    table: &TlroaTable,
    segments: usize,
    min_probes: usize,
    rerun: &str,
) {
    for e in &table.entries {
        let b = validate_boundary(table, e, segments, 1.0).unwrap();
        eprintln!("{name} {:.1} kA/s boundary: {b:?}", e.ramp_a_per_s / 1e3);
        assert!(b.probes >= min_probes, "{name}: {b:?}");
        assert!(
            b.false_stable == 0 && b.false_unstable == 0,
            "{name}, {} A/s: the boundary is not where brute force puts the edge: {b:?}{rerun}",
            e.ramp_a_per_s
        );
    }
}

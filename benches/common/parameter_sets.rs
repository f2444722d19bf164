//! The parameter sets of the per-set engine benchmarks (`benches/engine.rs`,
//! `per_set`), shared with `examples/per_set.rs` (`#[path]`): the presets
//! and the first seven draws of `model::space` with seed 20261215 (the seed
//! of tests/engine_space.rs), taken in order, not chosen for speed (draw 2,
//! whose front winds onto a rotating periodic orbit, is the slowest).

use rand::SeedableRng;
use tlroa::model::space::random_settings;
use tlroa::model::Settings;

pub const SPACE_SEED: u64 = 20261215;
const SPACE_DRAWS: [usize; 7] = [0, 1, 2, 3, 4, 5, 6];

/// Draw `k` of `model::space` with [`SPACE_SEED`].
pub fn space_draw(k: usize) -> Settings {
    let mut rng = rand::rngs::StdRng::seed_from_u64(SPACE_SEED);
    (0..=k).map(|_| random_settings(&mut rng)).last().unwrap()
}

/// The benchmark's sets, named.
pub fn parameter_sets() -> Vec<(String, Settings)> {
    let mut sets: Vec<(String, Settings)> = ["paper-eq19", "paper-table1"]
        .iter()
        .map(|p| (p.to_string(), Settings::preset(p).unwrap()))
        .collect();
    for k in SPACE_DRAWS {
        sets.push((format!("space-{k}"), space_draw(k)));
    }
    sets
}

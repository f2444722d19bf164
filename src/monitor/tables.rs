//! The monitor's TLRoA tables, keyed by what determines them.
//!
//! A key is the hash of a converter's settings at its operating point (the
//! on-disk cache's key, [`crate::table::cache::key`]): identical turbines
//! share one table in memory and one file on disk. The set is bounded: past
//! [`TableSet::capacity`] the least recently used table that no converter
//! holds goes (a converter owns its table through an `Arc`, so one in use
//! never does).

use crate::model::Settings;
use crate::table::TlroaTable;
use std::collections::HashMap;
use std::sync::Arc;

/// What a table is keyed by.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TableKey(String);

impl TableKey {
    /// The key of the table these settings give.
    pub fn of(settings: &Settings) -> TableKey {
        TableKey(crate::table::cache::key(settings))
    }

    /// The key of a table given to the monitor with no settings.
    pub(super) fn given() -> TableKey {
        TableKey("given".into())
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for TableKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A table the monitor needs and does not have: compute it (or load it)
/// and give it back with [`super::Monitor::table_ready`]. Asked for once
/// per key.
#[derive(Debug, Clone, PartialEq)]
pub struct TableRequest {
    pub key: TableKey,
    pub settings: Settings,
    /// For a converter that drifted (it keeps its table meanwhile: the
    /// node computes it at a lower priority).
    pub drift: bool,
}

/// The tables in memory, at most `capacity` of them unless in use.
#[derive(Debug)]
pub struct TableSet {
    capacity: usize,
    tables: HashMap<TableKey, (Arc<TlroaTable>, u64)>,
    tick: u64,
}

impl TableSet {
    pub fn new(capacity: usize) -> Self {
        TableSet {
            capacity: capacity.max(1),
            tables: HashMap::new(),
            tick: 0,
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn len(&self) -> usize {
        self.tables.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tables.is_empty()
    }

    /// The table of `key`, if in memory (now the most recently used).
    pub fn get(&mut self, key: &TableKey) -> Option<Arc<TlroaTable>> {
        self.tick += 1;
        let tick = self.tick;
        self.tables.get_mut(key).map(|(t, used)| {
            *used = tick;
            Arc::clone(t)
        })
    }

    /// Keep `table` under `key`; then drop the least recently used tables
    /// that nobody holds, down to the capacity.
    pub fn insert(&mut self, key: TableKey, table: Arc<TlroaTable>) {
        self.tick += 1;
        self.tables.insert(key, (table, self.tick));
        while self.tables.len() > self.capacity {
            let unused = self
                .tables
                .iter()
                .filter(|(_, (t, _))| Arc::strong_count(t) == 1)
                .min_by_key(|(_, (_, used))| *used)
                .map(|(k, _)| k.clone());
            match unused {
                Some(k) => {
                    self.tables.remove(&k);
                }
                None => break,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_set_keeps_tables_in_use_and_drops_the_least_recently_used() {
        let s = Settings::preset("paper-eq19").unwrap();
        let t = Arc::new(TlroaTable::compute(&s.system(), &s.scenario(), &|_| {}).unwrap());
        let key = |k: u32| TableKey(format!("k{k}"));
        let mut set = TableSet::new(2);
        let held = Arc::new((*t).clone());
        set.insert(key(0), Arc::clone(&held));
        set.insert(key(1), Arc::new((*t).clone()));
        set.insert(key(2), Arc::new((*t).clone()));
        // k0 is held by a converter: k1, the least recently used free one, went.
        assert_eq!(set.len(), 2);
        assert!(set.get(&key(0)).is_some());
        assert!(set.get(&key(1)).is_none());
        assert!(set.get(&key(2)).is_some());
        drop(held);
        set.get(&key(2));
        set.insert(key(3), Arc::new((*t).clone()));
        assert!(set.get(&key(0)).is_none(), "k0 was free and oldest");
        assert_eq!(set.len(), 2);
        assert_ne!(TableKey::of(&s), TableKey::given());
    }
}

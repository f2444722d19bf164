//! The monitor: measurement → state estimate → fault phase → TLRoA lookup.

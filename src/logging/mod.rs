//! Rerun logging (feature `rerun`).

//! tlroa

//! Lab test-bench plant simulator (see issue 4).

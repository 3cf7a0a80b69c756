//! Cross-crate integration tests of SSMG-Nav on real floorplans.
//!
//! The tests live in this package's `tests/` folder; they find the floorplans through
//! `SSMG_FLOORPLANS` (default `../shared/floorplans` beside the workspace). Crate-level
//! tests stay in each crate.

//! Cross-crate end-to-end tests of SSMG-Nav (no library code: see `tests/`).
//!
//! `tests/e2e.rs` runs short lifelong episodes through the real seams on one floorplan
//! of each source (a generated house, a `HouseExpo` house, a Raster-to-Vector apartment,
//! a ROS map) and reads the MCAP log back.

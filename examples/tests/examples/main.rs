//! Integration tests of `ssmg-examples`: the `ssmg` command as a user runs it, and the
//! world, sensors, simulated models and base.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
// Determinism is asserted bit for bit, so some float comparisons are exact on purpose.
#![allow(clippy::unwrap_used, clippy::float_cmp)]

mod cli;
mod sim;

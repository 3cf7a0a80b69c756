//! Example programs of ssmg, in `examples/`: each is a whole program a user can copy.
//! This library is empty; `cargo run -p ssmg-examples --example NAME` runs one, and
//! `cargo test -p ssmg-examples` builds and runs them (`tests/examples.rs`).
//!
//! - `own_models`: your own detector, captioner, scorer and a chat model behind
//!   [`VlmReasoner`](https://docs.rs/ssmg-vlm), plugged into a navigator that drives a
//!   driver.
//! - `sim_robot`: the gridworld's robot behind ROS 2 topics, for trying `ssmg ros2`
//!   without a robot.
//! - `belief_spread`: how informative the reasoner's node beliefs are, by layout kind.

//! `nav_msgs/Odometry` bytes: decoded, taken as the base's pose (or refused), then a
//! good depth frame posed by it.
#![no_main]

#[path = "ros2_common.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(m) = ssmg_ros2::msg::decode::<ssmg_ros2::msg::Odometry>(data) else {
        return;
    };
    let mut p = common::pairer(true, false);
    let _ = p.odometry(&m);
    let _ = p.base_pose(&m.header.stamp);
    let _ = p.depth(common::good_depth(), 0.0);
    common::integrate_all(&mut p);
});

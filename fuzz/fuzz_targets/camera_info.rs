//! `sensor_msgs/CameraInfo` bytes: decoded, taken by the pairer (or refused), then a
//! good depth frame paired with it and integrated.
#![no_main]

#[path = "ros2_common.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(info) = ssmg_ros2::msg::decode::<ssmg_ros2::msg::CameraInfo>(data) else {
        return;
    };
    let mut p = common::pairer(false, true);
    let _ = p.camera_info(&info);
    let _ = p.depth(common::good_depth(), 0.0);
    common::integrate_all(&mut p);
});

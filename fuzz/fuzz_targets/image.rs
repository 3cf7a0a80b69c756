//! `sensor_msgs/Image` bytes as the node reads them: decoded, then as colour and as
//! depth through the pairer, and whatever frame results into a map.
#![no_main]

#[path = "ros2_common.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(img) = ssmg_ros2::msg::decode::<ssmg_ros2::msg::Image>(data) else {
        return;
    };
    let mut p = common::pairer(true, true);
    if let Ok(rgb) = ssmg_ros2::convert::rgb_of(&img) {
        assert_eq!(rgb.data().len(), rgb.width() * rgb.height() * 3);
        p.colour(&img.header.stamp, Some(rgb));
    }
    let _ = p.depth(common::depth_input(&img), 0.0);
    common::integrate_all(&mut p);
});

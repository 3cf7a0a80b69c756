//! `tf2_msgs/TFMessage` bytes, on `/tf` and on `/tf_static`: decoded, each transform
//! taken by the pairer (or refused), then a good depth frame posed by them.
#![no_main]

#[path = "ros2_common.rs"]
mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(m) = ssmg_ros2::msg::decode::<ssmg_ros2::msg::TfMessage>(data) else {
        return;
    };
    for is_static in [false, true] {
        let mut p = common::pairer(true, false);
        for t in &m.transforms {
            let _ = p.transform(t, is_static);
        }
        let _ = p.base_pose(&common::STAMP);
        let _ = p.depth(common::good_depth(), 0.0);
        common::integrate_all(&mut p);
    }
});

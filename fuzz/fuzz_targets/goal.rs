//! `std_msgs/String` bytes on the goal topic: decoded and read as a goal (with and
//! without a picture), or refused with a reason.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(m) = ssmg_ros2::msg::decode::<ssmg_ros2::msg::StringMsg>(data) else {
        return;
    };
    let picture = ssmg_map::RgbImage::new(2, 2, vec![9; 12]).ok();
    for p in [None, picture.as_ref()] {
        if let Err(why) = ssmg_ros2::goal::parse_goal(&m.data, p) {
            let why = why.to_string();
            assert!(!why.is_empty() && why.len() < 70_000);
        }
    }
});

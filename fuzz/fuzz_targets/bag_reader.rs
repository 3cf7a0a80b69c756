//! Bytes as an MCAP file: read by the bag reader, every message handed on bounded by
//! the limits, and each decoded as the replay decodes the topics it reads.
#![no_main]

use std::io::Write;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("ssmg-fuzz-bag-{}.mcap", std::process::id()));
    let Ok(mut f) = std::fs::File::create(&path) else {
        return;
    };
    if f.write_all(data).is_err() {
        return;
    }
    drop(f);
    let limits = ssmg_ros2::bag::BagLimits {
        max_message_bytes: 1 << 20,
        max_chunk_bytes: 4 << 20,
        max_definition_bytes: 1 << 16,
    };
    let _ = ssmg_ros2::bag::read_messages(&path, &limits, |_| true, |m| {
        assert!(m.data.len() as u64 <= limits.max_message_bytes);
        let _ = ssmg_ros2::msg::decode::<ssmg_ros2::msg::Image>(m.data);
        let _ = ssmg_ros2::msg::decode::<ssmg_ros2::msg::TfMessage>(m.data);
        Ok(())
    });
});

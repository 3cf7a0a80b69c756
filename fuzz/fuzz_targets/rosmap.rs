//! A ROS map: the YAML text and the PGM bytes, split at the first NUL byte of the input.
#![no_main]

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (yaml, image) = (&data[..split], data.get(split + 1..).unwrap_or_default());
    let Ok(yaml) = std::str::from_utf8(yaml) else {
        return;
    };
    if let Ok(map) = ssmg_map::RosMap::from_parts(yaml, Path::new("fuzz.yaml"), image) {
        // What loads must give states and fractions of its own size.
        assert_eq!(map.states().spec().len(), map.spec().len());
        let f = map.fractions();
        assert!(f.iter().all(|v| (0.0..=1.0).contains(v)));
    }
});

//! A HouseExpo JSON floorplan into a world.
#![no_main]

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(world) = ssmg_sim::world::houseexpo_from_str(text, Path::new("fuzz.json"), 0) {
        assert!(world.navigable().data().iter().any(|&b| b));
    }
});

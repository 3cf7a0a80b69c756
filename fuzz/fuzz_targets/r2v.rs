//! A Raster-to-Vector TSV floorplan into a world.
#![no_main]

use std::path::Path;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let scale = ssmg_sim::world::R2V_DEFAULT_M_PER_PX;
    if let Ok(world) = ssmg_sim::world::r2v_from_str(text, Path::new("fuzz.txt"), scale, 0) {
        assert!(!world.rooms.is_empty());
    }
});

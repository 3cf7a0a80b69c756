//! An episode set (JSON) and its check before any step.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(set) = serde_json::from_slice::<ssmg_sim::eval::EpisodeSet>(data)
        && set.check().is_ok()
    {
        assert!(!set.episodes.is_empty());
        assert!(set.episodes.iter().all(|e| !e.subtasks.is_empty()));
    }
});

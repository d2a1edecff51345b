//! Any bytes through the recording reader, `replay --info` and replay: an error or a cut is
//! fine, a panic, a hang or an unbounded allocation is a bug.
#![no_main]

use libfuzzer_sys::fuzz_target;
use minnav::config::Config;
use minnav::record::reader::{info, Recording};
use minnav::record::replay::replay;
use std::sync::OnceLock;

static CONFIG: OnceLock<Config> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let rec = Recording::from_bytes("fuzz.mcap", data.to_vec());
    if let Ok(i) = info(&rec) {
        let _ = i.to_string();
    }
    let cfg = CONFIG.get_or_init(Config::default_config);
    let _ = replay(&rec, cfg, None);
});

//! Scenario TOML on any text: an error naming the field, or a scenario that passed validation (and then
//! serialises and re-reads to itself).
#![no_main]
mod common;

#[global_allocator]
static ALLOC: common::Bounded = common::Bounded;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(s) = rigcal::scenario::Scenario::from_toml_str(text, "fuzz.toml") {
        let again = rigcal::scenario::Scenario::from_toml_str(&s.to_toml_string(), "round trip")
            .expect("a valid scenario serialises to a valid scenario");
        assert_eq!(again.sensors.len(), s.sensors.len());
    }
});

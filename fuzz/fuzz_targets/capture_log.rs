//! A dataset's capture_log.json on any bytes beside a valid manifest: an error naming the file and field,
//! or a dataset that opens.
#![no_main]
mod common;

#[global_allocator]
static ALLOC: common::Bounded = common::Bounded;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let dir = common::scratch_dataset();
    std::fs::write(dir.join("capture_log.json"), data).expect("scratch capture log");
    let _ = rigcal::dataset::RecordedDataset::open(dir);
});

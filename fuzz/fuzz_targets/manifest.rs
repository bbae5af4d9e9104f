//! A dataset's manifest.json on any bytes, through the solver's reader (`RecordedDataset::open`) and
//! verify's (`read_manifest`): an error naming the file and field, or a nominal rig that validates.
#![no_main]
mod common;

#[global_allocator]
static ALLOC: common::Bounded = common::Bounded;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let dir = common::scratch_dataset();
    std::fs::write(dir.join("manifest.json"), data).expect("scratch manifest");
    if let Ok(ds) = rigcal::dataset::RecordedDataset::open(dir) {
        assert!(ds.nominal.problems().is_empty());
    }
    let _ = rigcal::dataset::read_manifest(dir);
});

//! calibration.json on any bytes, read against the example dataset's rig as `export` reads it: an error
//! naming the file and field, or a rig whose every exported pose is finite.
#![no_main]
mod common;

#[global_allocator]
static ALLOC: common::Bounded = common::Bounded;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let dir = common::scratch_dataset();
    let path = dir.join("calibration.json");
    std::fs::write(&path, data).expect("scratch calibration");
    if let Ok(rig) = rigcal::export::ExportRig::load(&path, dir, true) {
        for s in &rig.sensors {
            let pose = s.vehicle_from_sensor;
            assert!(
                pose.translation.is_finite() && pose.rotation.is_finite(),
                "a non-finite pose exported for {}",
                s.name
            );
        }
    }
});

//! The PCD reader (ascii, binary, binary_compressed) on any bytes: an error or a cloud, never a panic, a hang
//! or an allocation over 1 GiB; every point it returns is finite ("no return" points are counted instead).
#![no_main]
mod common;

#[global_allocator]
static ALLOC: common::Bounded = common::Bounded;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(cloud) = rigcal::dataset::pcd::decode_cloud(data, "fuzz.pcd") {
        for p in &cloud.points {
            assert!(
                [p.x, p.y, p.z].iter().all(|v| v.is_finite()),
                "a non-finite point passed as a return: {p:?}"
            );
        }
    }
});

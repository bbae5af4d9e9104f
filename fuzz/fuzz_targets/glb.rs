//! The glTF/GLB scene reader on any bytes: an error or a scene, never a panic, an endless node cycle or an
//! allocation over 1 GiB.
#![no_main]
mod common;

#[global_allocator]
static ALLOC: common::Bounded = common::Bounded;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = rigcal::scene::gltf_io::read_glb(data, "fuzz.glb");
});

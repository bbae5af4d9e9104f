//! Shared by the GPU integration tests.

use std::sync::OnceLock;

use rigcal::sensors::camera::Renderer;

/// The one renderer of a test binary (a device per run, as `generate` does). Without an adapter the tests fail
/// with the install hint, unless `RIGCAL_SKIP_GPU_TESTS` is set, in which case they skip.
pub fn renderer() -> Option<&'static Renderer> {
    static R: OnceLock<Result<Renderer, String>> = OnceLock::new();
    match R.get_or_init(|| Renderer::new().map_err(|e| e.to_string())) {
        Ok(r) => Some(r),
        Err(e) if std::env::var_os("RIGCAL_SKIP_GPU_TESTS").is_some() => {
            eprintln!("skipping (RIGCAL_SKIP_GPU_TESTS): {e}");
            None
        }
        Err(e) => panic!("{e}"),
    }
}

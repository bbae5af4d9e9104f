//! The split-sum environment BRDF of the scene shader's specular lobe: for a view angle and roughness, the
//! directional albedo `F0·A + B` of rigcal's GGX term (GGX distribution, Schlick-GGX Smith masking with
//! `k = α/2`, Schlick Fresnel, `α = roughness²`; `shaders/scene.wgsl`'s `ggx_specular`), integrated numerically
//! once per run and looked up bilinearly, by the shader and by [`super::Ambient`] for the ground's own
//! specular bounce (docs/camera.md, "Light transport").

use std::sync::OnceLock;

/// Nodes per axis of the table: `n·v = i / (SIZE − 1)`, `roughness = j / (SIZE − 1)`.
pub(crate) const ENV_BRDF_SIZE: usize = 32;
/// GGX-distributed samples per node (a Hammersley set).
const SAMPLES: u32 = 1024;
/// The least `n·v` and roughness the table is evaluated at (the shader clamps roughness to 0.02 too).
const MIN_N_V: f64 = 0.01;
const MIN_ROUGHNESS: f64 = 0.02;

/// `(A, B)` at one view angle and roughness: `∫ spec · cos θ_l dω_l = F0·A + B`.
fn integrate(n_v: f64, roughness: f64) -> [f64; 2] {
    let n_v = n_v.max(MIN_N_V);
    let a = (roughness.max(MIN_ROUGHNESS).powi(2)).max(1e-3);
    let a2 = a * a;
    let k = a * 0.5;
    let v = [(1.0 - n_v * n_v).max(0.0).sqrt(), 0.0, n_v];
    let (mut sum_a, mut sum_b) = (0.0, 0.0);
    for i in 0..SAMPLES {
        let u1 = (i as f64 + 0.5) / SAMPLES as f64;
        let u2 = (i.reverse_bits() as f64) / 4_294_967_296.0;
        let cos_h = ((1.0 - u1) / (1.0 + (a2 - 1.0) * u1)).sqrt();
        let sin_h = (1.0 - cos_h * cos_h).max(0.0).sqrt();
        let phi = std::f64::consts::TAU * u2;
        let h = [sin_h * phi.cos(), sin_h * phi.sin(), cos_h];
        let v_h = v[0] * h[0] + v[1] * h[1] + v[2] * h[2];
        let n_l = 2.0 * v_h * h[2] - v[2];
        if n_l <= 0.0 || v_h <= 0.0 {
            continue;
        }
        // f·cos/pdf with pdf = D·(n·h) / (4 v·h), the shader's clamps included.
        let g = (n_l / (n_l * (1.0 - k) + k)) * (n_v / (n_v * (1.0 - k) + k));
        let weight = g * n_l * 4.0 * v_h / ((4.0 * n_l * n_v).max(1e-4) * cos_h);
        let fc = (1.0 - v_h).powi(5);
        sum_a += weight * (1.0 - fc);
        sum_b += weight * fc;
    }
    [sum_a / SAMPLES as f64, sum_b / SAMPLES as f64]
}

/// The table, row-major by roughness then `n·v`, `[A, B, 0, 0]` per node (a `vec4` array for a uniform
/// buffer).
pub(crate) fn table() -> &'static [[f32; 4]] {
    static TABLE: OnceLock<Vec<[f32; 4]>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let step = 1.0 / (ENV_BRDF_SIZE - 1) as f64;
        (0..ENV_BRDF_SIZE * ENV_BRDF_SIZE)
            .map(|i| {
                let (j, k) = (i / ENV_BRDF_SIZE, i % ENV_BRDF_SIZE);
                let [a, b] = integrate(k as f64 * step, j as f64 * step);
                [a as f32, b as f32, 0.0, 0.0]
            })
            .collect()
    })
}

/// `(A, B)` bilinear in the table, as the shader looks it up.
pub(crate) fn lookup(n_v: f64, roughness: f64) -> [f64; 2] {
    let t = table();
    let last = (ENV_BRDF_SIZE - 1) as f64;
    let x = n_v.clamp(0.0, 1.0) * last;
    let y = roughness.clamp(0.0, 1.0) * last;
    let (x0, y0) = (
        (x.floor() as usize).min(ENV_BRDF_SIZE - 2),
        (y.floor() as usize).min(ENV_BRDF_SIZE - 2),
    );
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |i: usize, j: usize, c: usize| t[j * ENV_BRDF_SIZE + i][c] as f64;
    let lerp = |a: f64, b: f64, f: f64| a + (b - a) * f;
    [0, 1].map(|c| {
        lerp(
            lerp(at(x0, y0, c), at(x0 + 1, y0, c), fx),
            lerp(at(x0, y0 + 1, c), at(x0 + 1, y0 + 1, c), fx),
            fy,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_smooth_lobe_at_normal_view_reflects_f0_and_a_rough_grazing_one_less_than_all() {
        // Near-mirror, head-on: the lobe is all inside the hemisphere and Fresnel is F0: A ≈ 1, B ≈ 0.
        let [a, b] = integrate(1.0, 0.05);
        assert!((a - 1.0).abs() < 0.02 && b < 0.01, "A {a}, B {b}");
        // Energy: a white F0 never reflects more than it receives, and masking loses some at grazing view.
        for (n_v, r) in [(0.05, 0.9), (0.3, 0.5), (0.7, 1.0)] {
            let [a, b] = lookup(n_v, r);
            assert!(
                a + b <= 1.02 && a + b > 0.3,
                "n·v {n_v}, roughness {r}: {}",
                a + b
            );
        }
        // Lookup reproduces the nodes.
        let [a, b] = lookup(0.5, 0.6);
        let [ea, eb] = integrate(0.5, 0.6);
        assert!((a - ea).abs() < 0.01 && (b - eb).abs() < 0.01);
    }
}

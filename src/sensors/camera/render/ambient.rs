//! The light that does not come straight from the sun: the sky dome, and the ground's bounce of sun and sky
//! (docs/camera.md, "Light transport").
//!
//! The sky is uniform: radiance `L_sky = E_sky / π` in every direction above the horizon, so that a
//! horizontal surface open to the whole sky receives the scenario's `sky_irradiance` `E_sky`. Below the
//! horizon lies the ground (the area-weighted mean material of the scene's lowest surfaces, their texture
//! included), lit by the sun at elevation `h` and by the whole sky. Its outgoing radiance is taken as uniform
//! over directions, with the flux its BRDF reflects: diffuse albedo `ρ_g` plus the specular lobe's directional
//! albedo `S(μ) = F0·A(μ) + B(μ)` ([`super::env_brdf`]) for the sun's `μ = sin h` and, for the sky, its
//! cosine-weighted mean `S̄`:
//! `π L_g = (ρ_g + S(sin h)) · E_sun sin h + (ρ_g + S̄) · E_sky`. A surface of normal `n` sees the two hemispheres split by its tilt from the
//! vertical up axis `u`:
//!
//! `E_ambient(n) = π L_sky · (1 + n·u)/2 + π L_g · (1 − n·u)/2`.
//!
//! Without a ground (a scene with nothing below its casters) the sky fills both hemispheres.

use std::collections::BTreeMap;

use glam::{DVec3, Vec3};

use super::texture::mean_linear_rgb;
use super::{luma, SceneGeometry};
use crate::geometry::RigidTransform;
use crate::scenario::Lighting;
use crate::scene::Scene;

/// The ambient field of one frame, in the camera optical frame and the units of the scenario's `Lighting`
/// (π × radiance).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Ambient {
    /// Unit vector up (the vehicle's +z) in the optical frame.
    pub up: DVec3,
    /// `π L_sky = E_sky`.
    pub sky: f64,
    /// `π L` of the lower hemisphere, linear RGB: the ground's `ρ_g · E_g`, or the sky where there is no
    /// ground.
    pub below: [f64; 3],
    /// The share of `below`'s luminance that is the sun's light off the ground (0 without a ground): what a
    /// shadow on the ground takes away from it.
    pub below_sun_share: f64,
    /// The ground's height along `up` in the optical frame (`up · p` of its points), if there is one.
    pub ground_offset: Option<f64>,
}

impl Ambient {
    pub fn new(
        scene: &Scene,
        geometry: &SceneGeometry,
        lighting: &Lighting,
        optical_from_vehicle: &RigidTransform,
    ) -> Self {
        let up = (optical_from_vehicle.rotation * DVec3::Z).normalize();
        let sky = lighting.sky_irradiance;
        let sin_h = lighting.sun_elevation_deg.to_radians().sin().max(0.0);
        let sun_on_ground = lighting.sun_irradiance * sin_h;
        let ground = ground_material(scene, geometry);
        let mut below_sun = [0.0f64; 3];
        let below = match &ground {
            Some(g) => {
                let [sun_a, sun_b] = super::env_brdf::lookup(sin_h, g.roughness);
                // The cosine-weighted mean over the hemisphere, ∫ S(μ) 2μ dμ, by the midpoint rule.
                const STEPS: usize = 16;
                let (mut sky_a, mut sky_b) = (0.0, 0.0);
                for k in 0..STEPS {
                    let mu = (k as f64 + 0.5) / STEPS as f64;
                    let [a, b] = super::env_brdf::lookup(mu, g.roughness);
                    sky_a += a * 2.0 * mu / STEPS as f64;
                    sky_b += b * 2.0 * mu / STEPS as f64;
                }
                below_sun =
                    [0, 1, 2].map(|c| (g.diffuse[c] + g.f0[c] * sun_a + sun_b) * sun_on_ground);
                [0, 1, 2].map(|c| below_sun[c] + (g.diffuse[c] + g.f0[c] * sky_a + sky_b) * sky)
            }
            None => [sky; 3],
        };
        let below_sun_share = if luma(below) > 0.0 {
            luma(below_sun) / luma(below)
        } else {
            0.0
        };
        // The ground: the lowest of the surfaces that cast no shadow.
        let ground_offset = ground.as_ref().and_then(|_| {
            geometry
                .vertices
                .iter()
                .zip(&geometry.casts_shadow)
                .filter(|(_, &c)| !c)
                .map(|(v, _)| Vec3::from_array(v.position).as_dvec3().dot(up))
                .reduce(f64::min)
        });
        Self {
            up,
            sky,
            below,
            below_sun_share,
            ground_offset,
        }
    }

    /// `E_ambient(n)` per RGB channel (module docs), `n` a unit normal in the optical frame.
    pub fn diffuse_irradiance(&self, n: Vec3) -> [f32; 3] {
        let t = n.as_dvec3().dot(self.up).clamp(-1.0, 1.0);
        let (above, below) = ((1.0 + t) * 0.5, (1.0 - t) * 0.5);
        self.below.map(|b| (self.sky * above + b * below) as f32)
    }
}

/// The ground's material, averaged over its area.
struct GroundMaterial {
    /// Linear base colour × (1 − metallic), the texture's mean texel included.
    diffuse: [f64; 3],
    /// `mix(0.04, base, metallic)`.
    f0: [f64; 3],
    roughness: f64,
}

/// The area-weighted mean material of the triangles that cast no shadow (the ground: what rises no more than
/// 1 cm above the scene's lowest vertex); `None` if there are none.
fn ground_material(scene: &Scene, geometry: &SceneGeometry) -> Option<GroundMaterial> {
    // The mean of a texture only the ground's triangles sample, computed once per call and only for those: a
    // model's large textures stay out of every frame's ambient.
    let mut texture_means: BTreeMap<usize, [f64; 3]> = BTreeMap::new();
    let mut texture_mean = |i: usize| -> Option<[f64; 3]> {
        let t = scene.textures.get(i)?;
        Some(*texture_means.entry(i).or_insert_with(|| mean_linear_rgb(t)))
    };
    let mut total = [0.0f64; 3];
    let mut f0 = [0.0f64; 3];
    let mut roughness = 0.0;
    let mut area_sum = 0.0;
    for draw in &geometry.draws {
        let Some(m) = scene.materials.get(draw.material) else {
            continue;
        };
        let tris = &geometry.indices[draw.first as usize..(draw.first + draw.count) as usize];
        let mut ground = tris
            .chunks_exact(3)
            .filter(|t| !geometry.casts_shadow[t[0] as usize])
            .peekable();
        if ground.peek().is_none() {
            continue;
        }
        let tex = m
            .base_color_texture
            .and_then(&mut texture_mean)
            .unwrap_or([1.0; 3]);
        let metallic = m.metallic.clamp(0.0, 1.0) as f64;
        let k = 1.0 - metallic;
        for t in ground {
            let p = |i: u32| Vec3::from_array(geometry.vertices[i as usize].position).as_dvec3();
            let area = 0.5 * (p(t[1]) - p(t[0])).cross(p(t[2]) - p(t[0])).length();
            for c in 0..3 {
                let base = m.base_color[c] as f64 * tex[c];
                total[c] += area * base * k;
                f0[c] += area * (0.04 * k + base * metallic);
            }
            roughness += area * (m.roughness as f64).clamp(0.02, 1.0);
            area_sum += area;
        }
    }
    (area_sum > 0.0).then(|| GroundMaterial {
        diffuse: total.map(|t| t / area_sum),
        f0: f0.map(|t| t / area_sum),
        roughness: roughness / area_sum,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ambient(up: DVec3) -> Ambient {
        Ambient {
            up,
            sky: 0.4,
            below: [0.1; 3],
            below_sun_share: 0.0,
            ground_offset: None,
        }
    }

    #[test]
    fn a_horizontal_face_sees_the_sky_a_vertical_one_half_sky_half_ground() {
        let a = ambient(DVec3::Z);
        assert!((a.diffuse_irradiance(Vec3::Z)[0] - 0.4).abs() < 1e-6);
        assert!((a.diffuse_irradiance(-Vec3::Z)[0] - 0.1).abs() < 1e-6);
        assert!((a.diffuse_irradiance(Vec3::X)[1] - 0.25).abs() < 1e-6);
    }
}

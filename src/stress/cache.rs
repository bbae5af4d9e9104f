//! Renders each distinct camera frame once per run.
//!
//! A frame's linear irradiance depends only on what the camera sees — the scene's geometry, visible materials
//! and textures, the lighting, the camera's pose, intrinsics, distortion and samples per pixel — and not on the
//! lidar models, the targets' NIR reflectivity or the CCD stages (noise, exposure, PSF blur: applied after
//! rendering by `sensors::camera::expose`). [`RenderCache`] keys frames by a hash of exactly those inputs, so a
//! lidar or CCD sweep renders the scenario's frames once in all, and a geometry sweep (board slant, lens
//! distortion) renders only the frames whose view changed.

use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use crate::generate::CameraSource;
use crate::geometry::RigidTransform;
use crate::scenario::{CameraModel, Lighting};
use crate::scene::Scene;
use crate::sensors::camera::{CameraError, RenderedFrame};

type Slot = Arc<OnceLock<Result<Arc<RenderedFrame>, Arc<CameraError>>>>;

/// A [`CameraSource`] in front of another that renders each distinct view once.
pub struct RenderCache<'a> {
    inner: &'a dyn CameraSource,
    slots: Mutex<HashMap<u64, Slot>>,
    renders: AtomicUsize,
    hits: AtomicUsize,
}

impl<'a> RenderCache<'a> {
    pub fn new(inner: &'a dyn CameraSource) -> Self {
        Self {
            inner,
            slots: Mutex::new(HashMap::new()),
            renders: AtomicUsize::new(0),
            hits: AtomicUsize::new(0),
        }
    }

    /// Frames rendered so far.
    pub fn renders(&self) -> usize {
        self.renders.load(Ordering::Relaxed)
    }

    /// Frames handed out from the cache so far.
    pub fn hits(&self) -> usize {
        self.hits.load(Ordering::Relaxed)
    }
}

fn hash_f32s<H: Hasher>(h: &mut H, v: &[f32]) {
    for x in v {
        x.to_bits().hash(h);
    }
}

fn hash_transform<H: Hasher>(h: &mut H, t: &RigidTransform) {
    for v in t.rotation.to_cols_array() {
        v.to_bits().hash(h);
    }
    for v in t.translation.to_array() {
        v.to_bits().hash(h);
    }
}

/// Hash of every input the renderer reads (the CCD model and NIR reflectivities excluded).
fn view_key(
    scene: &Scene,
    model: &CameraModel,
    lighting: &Lighting,
    vehicle_from_camera: &RigidTransform,
) -> u64 {
    // SipHash with fixed keys: the same on every run and machine.
    let mut h = std::hash::DefaultHasher::new();
    for o in &scene.objects {
        o.target_id.hash(&mut h);
        hash_transform(&mut h, &o.vehicle_from_object);
        for p in &o.primitives {
            for q in &p.positions {
                hash_f32s(&mut h, q);
            }
            for n in &p.normals {
                hash_f32s(&mut h, n);
            }
            for uv in &p.uvs {
                hash_f32s(&mut h, uv);
            }
            p.indices.hash(&mut h);
            p.material.hash(&mut h);
        }
    }
    for m in &scene.materials {
        hash_f32s(&mut h, &m.base_color);
        hash_f32s(&mut h, &[m.metallic, m.roughness]);
        m.base_color_texture.hash(&mut h);
        m.double_sided.hash(&mut h);
    }
    for t in &scene.textures {
        (t.width, t.height).hash(&mut h);
        t.rgba8.hash(&mut h);
    }
    let geometry = CameraModel {
        ccd: Default::default(),
        ..model.clone()
    };
    // Plain data: serialisation cannot fail; an empty string would only merge keys, never split them.
    serde_json::to_string(&geometry)
        .unwrap_or_default()
        .hash(&mut h);
    serde_json::to_string(lighting)
        .unwrap_or_default()
        .hash(&mut h);
    hash_transform(&mut h, vehicle_from_camera);
    h.finish()
}

impl CameraSource for RenderCache<'_> {
    fn render(
        &self,
        scene: &Scene,
        model: &CameraModel,
        lighting: &Lighting,
        vehicle_from_camera: &RigidTransform,
    ) -> Result<Arc<RenderedFrame>, CameraError> {
        let key = view_key(scene, model, lighting, vehicle_from_camera);
        let slot = {
            let mut slots = self.slots.lock().unwrap_or_else(|p| p.into_inner());
            slots.entry(key).or_default().clone()
        };
        let mut rendered_here = false;
        // Called from plain (non-rayon) worker threads: a second caller of the same key waits here.
        let result = slot.get_or_init(|| {
            rendered_here = true;
            self.renders.fetch_add(1, Ordering::Relaxed);
            self.inner
                .render(scene, model, lighting, vehicle_from_camera)
                .map_err(Arc::new)
        });
        if !rendered_here {
            self.hits.fetch_add(1, Ordering::Relaxed);
        }
        result.clone().map_err(CameraError::Shared)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::LoadedScenario;
    use crate::scene::build::SceneBuilder;

    struct Counting(AtomicUsize);

    impl CameraSource for Counting {
        fn render(
            &self,
            _: &Scene,
            model: &CameraModel,
            _: &Lighting,
            _: &RigidTransform,
        ) -> Result<Arc<RenderedFrame>, CameraError> {
            self.0.fetch_add(1, Ordering::Relaxed);
            let n = (model.width_px * model.height_px) as usize;
            Ok(Arc::new(RenderedFrame {
                width: model.width_px,
                height: model.height_px,
                irradiance: vec![0.5; n],
                depth_m: vec![f32::INFINITY; n],
                target_id: vec![0; n],
            }))
        }
    }

    #[test]
    fn a_view_renders_once_and_only_visible_inputs_split_keys() {
        let loaded = LoadedScenario::load("small").unwrap();
        let scene = SceneBuilder::new(&loaded).unwrap().frame(3).unwrap();
        let (spec, model) = loaded.scenario.cameras().next().unwrap();
        let pose = spec.vehicle_from_sensor();
        let light = &loaded.scenario.lighting;
        let inner = Counting(AtomicUsize::new(0));
        let cache = RenderCache::new(&inner);
        cache.render(&scene, model, light, &pose).unwrap();
        // CCD changes and NIR reflectivity do not change the view.
        let mut noisy = model.clone();
        noisy.ccd.read_noise_e = 500.0;
        noisy.ccd.exposure_time_s = 0.02;
        let mut nir = scene.clone();
        nir.materials
            .iter_mut()
            .for_each(|m| m.nir_reflectivity = 0.02);
        cache.render(&nir, &noisy, light, &pose).unwrap();
        assert_eq!((cache.renders(), cache.hits()), (1, 1));
        // Distortion, samples and the scene's geometry do.
        let mut distorted = model.clone();
        distorted.distortion[0] = -0.1;
        cache.render(&scene, &distorted, light, &pose).unwrap();
        let mut spp = model.clone();
        spp.samples_per_pixel += 1;
        cache.render(&scene, &spp, light, &pose).unwrap();
        let mut moved = scene.clone();
        moved.objects[0].vehicle_from_object.translation.x += 0.01;
        cache.render(&moved, model, light, &pose).unwrap();
        assert_eq!(cache.renders(), 4);
        assert_eq!(inner.0.load(Ordering::Relaxed), 4);
    }
}

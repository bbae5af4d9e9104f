//! The scene: every surface of one frame in the vehicle frame, built from glTF models.
//!
//! Both sensors consume the same [`Scene`]: the lidar traces [`Scene::world_triangles`] through a BVH, the
//! camera rasterises its objects. A dataset stores it as glTF ([`gltf_io::write_glb`]) so that any other tool
//! can re-trace it: the static part once (`scene_static.glb`), each frame's targets beside the frame
//! (`targets.glb`; docs/dataset.md); [`gltf_io::read_glb`] reads either back.

pub mod build;
pub mod gltf_io;
pub mod models;
pub mod site;

use glam::{DVec3, Vec3};

use crate::geometry::RigidTransform;
use crate::scenario::TargetKind;

/// A glTF metallic-roughness material plus the near-infrared reflectivity the lidar sees
/// (glTF `extras.nir_reflectivity`).
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    pub name: String,
    /// Linear RGBA base colour factor.
    pub base_color: [f32; 4],
    pub metallic: f32,
    pub roughness: f32,
    /// Index into [`Scene::textures`] of the base-colour texture (sRGB), multiplied by `base_color`.
    pub base_color_texture: Option<usize>,
    /// Lambertian reflectivity at the lidar's wavelength (905 nm), 0–1.
    pub nir_reflectivity: f32,
    pub double_sided: bool,
}

/// An 8-bit sRGB RGBA texture.
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Row-major RGBA8, top row first (glTF UV (0,0) is the top-left corner).
    pub rgba8: Vec<u8>,
}

/// One triangle list with one material, in its object's frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Primitive {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub indices: Vec<u32>,
    pub material: usize,
}

/// A placed model: a target, a piece of clutter or the ground.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneObject {
    pub name: String,
    /// Ground-truth id written into every lidar point and camera pixel that sees it (0 = background).
    pub target_id: u32,
    pub target_kind: Option<TargetKind>,
    pub vehicle_from_object: RigidTransform,
    pub primitives: Vec<Primitive>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    pub objects: Vec<SceneObject>,
    pub materials: Vec<Material>,
    pub textures: Vec<Texture>,
}

/// A triangle in the vehicle frame with what a sensor needs to know about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldTriangle {
    pub vertices: [Vec3; 3],
    pub material: u32,
    pub target_id: u32,
}

impl Scene {
    /// Every triangle transformed into the vehicle frame, objects in order.
    pub fn world_triangles(&self) -> Vec<WorldTriangle> {
        let mut out = Vec::new();
        for obj in &self.objects {
            let t = obj.vehicle_from_object;
            for prim in &obj.primitives {
                let world: Vec<Vec3> = prim
                    .positions
                    .iter()
                    .map(|p| {
                        t.transform_point(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                            .as_vec3()
                    })
                    .collect();
                for tri in prim.indices.chunks_exact(3) {
                    out.push(WorldTriangle {
                        vertices: [
                            world[tri[0] as usize],
                            world[tri[1] as usize],
                            world[tri[2] as usize],
                        ],
                        material: prim.material as u32,
                        target_id: obj.target_id,
                    });
                }
            }
        }
        out
    }

    /// Appends `other`'s objects, materials and textures (re-indexed) under `vehicle_from_model`,
    /// with `target_id` / `kind` set on every object added.
    pub fn append(
        &mut self,
        other: Scene,
        vehicle_from_model: RigidTransform,
        target_id: u32,
        target_kind: Option<TargetKind>,
    ) {
        let tex_base = self.textures.len();
        let mat_base = self.materials.len();
        self.textures.extend(other.textures);
        self.materials
            .extend(other.materials.into_iter().map(|mut m| {
                m.base_color_texture = m.base_color_texture.map(|t| t + tex_base);
                m
            }));
        for mut obj in other.objects {
            obj.vehicle_from_object = vehicle_from_model * obj.vehicle_from_object;
            obj.target_id = target_id;
            obj.target_kind = target_kind;
            for p in &mut obj.primitives {
                p.material += mat_base;
            }
            self.objects.push(obj);
        }
    }

    pub fn triangle_count(&self) -> usize {
        self.objects
            .iter()
            .flat_map(|o| &o.primitives)
            .map(|p| p.indices.len() / 3)
            .sum()
    }
}

//! [`SceneTracer`]: the frame's triangles in an obvhs compressed wide BVH (CWBVH), with what the lidar needs
//! to know about every triangle (NIR reflectivity, unit normal, target id, culling).

use std::time::Duration;

use glam::{Vec3, Vec3A};
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit as ObvhsHit};
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

use crate::scene::{Scene, WorldTriangle};

/// Twice the area below which a triangle is degenerate and left out of the BVH (m²).
const DEGENERATE_DOUBLE_AREA_M2: f32 = 1e-12;

/// A ray's closest hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the ray in units of the direction's length (metres for a unit direction).
    pub t: f32,
    /// Index into [`Scene::world_triangles`] (and [`SceneTracer::triangle`]).
    pub triangle: u32,
}

/// What the lidar needs to know about one scene triangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangleInfo {
    /// Unit geometric normal of the front face (glTF counter-clockwise winding), vehicle frame; zero when
    /// the triangle is degenerate.
    pub normal: Vec3,
    /// Lambertian reflectivity at 905 nm, 0–1 (the material's `nir_reflectivity`).
    pub nir_reflectivity: f32,
    /// Ground-truth id of the object the triangle belongs to (0 = background).
    pub target_id: u32,
    /// Whether the back face is seen too; a single-sided triangle is invisible from behind.
    pub double_sided: bool,
}

/// The BVH of one frame's scene, built once per frame and shared by every lidar (and every thread).
///
/// Single-sided triangles are back-face culled exactly as the camera's rasteriser culls them: a ray that
/// meets a single-sided triangle from behind passes through it.
pub struct SceneTracer {
    /// `None` for a scene without a single non-degenerate triangle.
    bvh: Option<CwBvh>,
    /// The triangles in BVH primitive order (so traversal needs no index indirection).
    bvh_triangles: Vec<RtTriangle>,
    /// Per BVH primitive slot: the index into [`Self::triangles`].
    bvh_to_triangle: Vec<u32>,
    /// Per BVH primitive slot: whether back faces are culled.
    bvh_cull_back: Vec<bool>,
    triangles: Vec<TriangleInfo>,
}

impl SceneTracer {
    /// Builds the BVH of `scene`'s [`Scene::world_triangles`].
    pub fn new(scene: &Scene) -> Self {
        Self::from_world_triangles(&scene.world_triangles(), |m| {
            scene
                .materials
                .get(m as usize)
                .map(|mat| (mat.nir_reflectivity, mat.double_sided))
        })
    }

    /// Builds the BVH from triangles already in the vehicle frame; `material(index)` gives a material's
    /// `(nir_reflectivity, double_sided)` (`None` for a dangling index: such triangles are black and
    /// double-sided, so they still occlude).
    pub fn from_world_triangles(
        world: &[WorldTriangle],
        material: impl Fn(u32) -> Option<(f32, bool)>,
    ) -> Self {
        let mut triangles = Vec::with_capacity(world.len());
        let mut bvh_input = Vec::with_capacity(world.len());
        let mut bvh_input_index = Vec::with_capacity(world.len());
        for (i, tri) in world.iter().enumerate() {
            let [a, b, c] = tri.vertices;
            let cross = (b - a).cross(c - a);
            let finite = a.is_finite() && b.is_finite() && c.is_finite();
            let usable = finite && cross.length() > DEGENERATE_DOUBLE_AREA_M2;
            let (nir_reflectivity, double_sided) = material(tri.material).unwrap_or((0.0, true));
            triangles.push(TriangleInfo {
                normal: if usable {
                    cross.normalize()
                } else {
                    Vec3::ZERO
                },
                nir_reflectivity: nir_reflectivity.clamp(0.0, 1.0),
                target_id: tri.target_id,
                double_sided,
            });
            if usable {
                bvh_input.push(Triangle {
                    v0: a.into(),
                    v1: b.into(),
                    v2: c.into(),
                });
                bvh_input_index.push(i as u32);
            }
        }
        if bvh_input.is_empty() {
            return Self {
                bvh: None,
                bvh_triangles: Vec::new(),
                bvh_to_triangle: Vec::new(),
                bvh_cull_back: Vec::new(),
                triangles,
            };
        }
        // Scenes are small (thousands of triangles) and traced ~10⁵ times per frame: the slow, high-quality
        // build (spatial pre-splits, more reinsertion) pays for itself in traversal.
        let bvh = build_cwbvh_from_tris(
            &bvh_input,
            BvhBuildParams::slow_build(),
            &mut Duration::default(),
        );
        let bvh_to_triangle: Vec<u32> = bvh
            .primitive_indices
            .iter()
            .map(|&k| bvh_input_index[k as usize])
            .collect();
        let bvh_triangles = bvh
            .primitive_indices
            .iter()
            .map(|&k| RtTriangle::from(&bvh_input[k as usize]))
            .collect();
        let bvh_cull_back = bvh_to_triangle
            .iter()
            .map(|&i| !triangles[i as usize].double_sided)
            .collect();
        Self {
            bvh: Some(bvh),
            bvh_triangles,
            bvh_to_triangle,
            bvh_cull_back,
            triangles,
        }
    }

    /// Number of scene triangles (degenerate ones included).
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The lidar-relevant properties of triangle `index` (an index of [`Scene::world_triangles`]).
    pub fn triangle(&self, index: u32) -> Option<&TriangleInfo> {
        self.triangles.get(index as usize)
    }

    /// Closest hit of the ray `origin + t·dir`, `0 < t ≤ t_max` (see [`Self::trace_range`]).
    pub fn trace(&self, origin: Vec3, dir: Vec3, t_max: f32) -> Option<RayHit> {
        self.trace_range(origin, dir, 0.0, t_max)
    }

    /// Closest hit with `t_min ≤ t ≤ t_max`; `t` is in units of `|dir|`. Back faces of single-sided
    /// triangles are skipped.
    #[inline]
    pub fn trace_range(&self, origin: Vec3, dir: Vec3, t_min: f32, t_max: f32) -> Option<RayHit> {
        let bvh = self.bvh.as_ref()?;
        // `+ 0.0` turns −0.0 components into +0.0: obvhs picks the slab order from `direction < 0` but
        // divides by the signed zero, so a −0.0 component would miss every box.
        let ray = Ray::new(
            Vec3A::from(origin),
            Vec3A::from(dir) + Vec3A::ZERO,
            t_min,
            t_max,
        );
        let mut hit = ObvhsHit::none();
        let tris = &self.bvh_triangles;
        let cull = &self.bvh_cull_back;
        let found = bvh.ray_traverse(ray, &mut hit, |ray, slot| {
            let tri = &tris[slot];
            let t = tri.intersect(ray);
            // RtTriangle's `ng` is the *negated* front normal: a front-face hit has ng·d > 0.
            if t < f32::INFINITY && cull[slot] && tri.ng.dot(ray.direction) < 0.0 {
                f32::INFINITY
            } else {
                t
            }
        });
        found.then(|| RayHit {
            t: hit.t,
            triangle: self.bvh_to_triangle[hit.primitive_id as usize],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad_facing_minus_x(x: f32, target_id: u32, material: u32) -> Vec<WorldTriangle> {
        // Square 10 m × 10 m in the plane x = const, front face towards −x (CCW seen from −x).
        let p = |y: f32, z: f32| Vec3::new(x, y, z);
        let (a, b, c, d) = (p(5.0, -5.0), p(-5.0, -5.0), p(-5.0, 5.0), p(5.0, 5.0));
        vec![
            WorldTriangle {
                vertices: [a, b, c],
                material,
                target_id,
            },
            WorldTriangle {
                vertices: [a, c, d],
                material,
                target_id,
            },
        ]
    }

    #[test]
    fn closest_hit_distance_and_triangle() {
        let mut tris = quad_facing_minus_x(10.0, 1, 0);
        tris.extend(quad_facing_minus_x(4.0, 2, 0));
        let tracer = SceneTracer::from_world_triangles(&tris, |_| Some((0.5, true)));
        let hit = tracer.trace(Vec3::ZERO, Vec3::X, 100.0).expect("hit");
        assert!((hit.t - 4.0).abs() < 1e-5, "t = {}", hit.t);
        let info = tracer.triangle(hit.triangle).expect("triangle");
        assert_eq!(info.target_id, 2);
        assert!(info.normal.abs_diff_eq(-Vec3::X, 1e-6), "{:?}", info.normal);
        // Beyond t_max: nothing; t_min skips the near quad.
        assert!(tracer.trace(Vec3::ZERO, Vec3::X, 3.9).is_none());
        let far = tracer
            .trace_range(Vec3::ZERO, Vec3::X, 5.0, 100.0)
            .expect("far hit");
        assert!((far.t - 10.0).abs() < 1e-5);
        // Pointing away: miss.
        assert!(tracer.trace(Vec3::ZERO, -Vec3::X, 100.0).is_none());
    }

    #[test]
    fn single_sided_back_faces_are_culled() {
        // Material 0 single-sided, material 1 double-sided.
        let mut tris = quad_facing_minus_x(10.0, 1, 0);
        tris.extend(quad_facing_minus_x(20.0, 2, 1));
        let tracer = SceneTracer::from_world_triangles(&tris, |m| Some((0.5, m == 1)));
        // From the front (−x side) the single-sided quad is seen.
        let front = tracer
            .trace(Vec3::new(0.0, 1.0, 0.3), Vec3::X, 100.0)
            .expect("front hit");
        assert!((front.t - 10.0).abs() < 1e-5);
        // From behind it is invisible; the double-sided one is seen from behind.
        // (Off the quads' diagonals: obvhs' Möller–Trumbore test is not watertight on shared edges.)
        let back = tracer
            .trace(Vec3::new(30.0, 1.0, 0.3), -Vec3::X, 100.0)
            .expect("back hit");
        assert!((back.t - 10.0).abs() < 1e-5, "t = {}", back.t);
        assert_eq!(tracer.triangle(back.triangle).map(|t| t.target_id), Some(2));
        let behind_single = tracer.trace(Vec3::new(15.0, 1.0, 0.3), -Vec3::X, 100.0);
        assert!(behind_single.is_none(), "{behind_single:?}");
    }

    #[test]
    fn negative_zero_direction_components_still_hit() {
        let tracer = SceneTracer::from_world_triangles(&quad_facing_minus_x(20.0, 1, 0), |_| {
            Some((0.5, true))
        });
        // -Vec3::X is (−1, −0, −0).
        let hit = tracer
            .trace(Vec3::new(30.0, 1.0, 0.3), -Vec3::X, 100.0)
            .expect("hit");
        assert!((hit.t - 10.0).abs() < 1e-5);
    }

    #[test]
    fn empty_and_degenerate_scenes_trace_nothing() {
        let empty = SceneTracer::new(&Scene::default());
        assert!(empty.trace(Vec3::ZERO, Vec3::X, 100.0).is_none());
        let degenerate = [WorldTriangle {
            vertices: [
                Vec3::new(5.0, 0.0, 0.0),
                Vec3::new(5.0, 1.0, 0.0),
                Vec3::new(5.0, 2.0, 0.0),
            ],
            material: 0,
            target_id: 1,
        }];
        let tracer = SceneTracer::from_world_triangles(&degenerate, |_| None);
        assert_eq!(tracer.triangle_count(), 1);
        assert!(tracer.trace(Vec3::ZERO, Vec3::X, 100.0).is_none());
    }
}

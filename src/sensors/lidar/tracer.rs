//! [`SceneTracer`]: a scene's triangles in an obvhs compressed wide BVH (CWBVH), with what the lidar needs
//! to know about every triangle (NIR reflectivity, unit normal, target id, culling); [`FrameTracer`]: two
//! levels, the static scene's BVH (built once per run) and the frame's targets'.

use std::time::Duration;

use glam::{UVec2, Vec3, Vec3A};
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
use obvhs::cwbvh::node::{extract_byte64, CwBvhNode};
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit as ObvhsHit};
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

use crate::scene::{Scene, WorldTriangle};

/// Rays traced together by one bundle traversal; longer bundles are split into chunks of this size.
pub(crate) const MAX_BUNDLE_RAYS: usize = 32;
/// Padding of every BVH box in the conservative bundle test (metres), against rounding in the interval
/// arithmetic. It only adds candidate triangles; hits are still exact per ray.
const BUNDLE_BOX_PAD_M: f32 = 1e-4;

/// Scenes up to this many triangles get obvhs' slow, high-quality build; larger ones (a test site of
/// 10⁵–10⁷ triangles, built once per run) its medium build, which aims at Embree's build time.
const SLOW_BUILD_MAX_TRIANGLES: usize = 100_000;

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

/// A BVH over a scene's triangles, shared by every lidar (and every thread): the static scene's, built once
/// per run, and each frame's targets', joined by a [`FrameTracer`]; or a whole scene's.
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
    pub(crate) fn from_world_triangles(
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
        // Small scenes (thousands of triangles) are traced ~10⁵ times per frame: the slow, high-quality build
        // (spatial pre-splits, more reinsertion) pays for itself in traversal. A large static scene is built
        // once per run, and the slow build's pre-splits would take longer than its scans.
        let params = if bvh_input.len() <= SLOW_BUILD_MAX_TRIANGLES {
            BvhBuildParams::slow_build()
        } else {
            BvhBuildParams::medium_build()
        };
        let bvh = build_cwbvh_from_tris(&bvh_input, params, &mut Duration::default());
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

    /// Closest hits of a bundle of rays sharing `origin` (`hits[i]` for `dirs[i]`; `hits` must be at least
    /// as long as `dirs`), each exactly what [`Self::trace_range`] returns up to ties between triangles at
    /// the same distance.
    ///
    /// One BVH traversal serves up to [`MAX_BUNDLE_RAYS`] rays: a node is entered if any ray of the bundle
    /// could hit it (interval arithmetic over the bundle's direction components), and leaf triangles are
    /// tested against every ray. A lidar beam's sub-rays are within a fraction of a degree of each other, so
    /// this visits nearly the nodes of one ray for the price of the leaf tests of all.
    pub fn trace_bundle(
        &self,
        origin: Vec3,
        dirs: &[Vec3],
        t_min: f32,
        t_max: f32,
        hits: &mut [Option<RayHit>],
    ) {
        for (d, h) in dirs
            .chunks(MAX_BUNDLE_RAYS)
            .zip(hits.chunks_mut(MAX_BUNDLE_RAYS))
        {
            self.trace_bundle_chunk(origin, d, t_min, t_max, h);
        }
    }

    fn trace_bundle_chunk(
        &self,
        origin: Vec3,
        dirs: &[Vec3],
        t_min: f32,
        t_max: f32,
        hits: &mut [Option<RayHit>],
    ) {
        let n = dirs.len().min(hits.len());
        hits[..n].fill(None);
        let Some(bvh) = self.bvh.as_ref() else {
            return;
        };
        if n == 0 {
            return;
        }
        let o = Vec3A::from(origin);
        let mut rays = [Ray::new_inf(Vec3A::ZERO, Vec3A::X); MAX_BUNDLE_RAYS];
        let mut slot = [u32::MAX; MAX_BUNDLE_RAYS];
        let (mut dlo, mut dhi) = (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY));
        let mut mean = Vec3A::ZERO;
        for (ray, &d) in rays.iter_mut().zip(&dirs[..n]) {
            let d = Vec3A::from(d) + Vec3A::ZERO;
            *ray = Ray::new(o, d, t_min, t_max);
            dlo = dlo.min(d);
            dhi = dhi.max(d);
            mean += d;
        }
        let bundle = Bundle::new(o, dlo, dhi, t_min);
        let mut bundle_t_max = t_max;
        let tris = &self.bvh_triangles;
        let cull = &self.bvh_cull_back;
        let mut state = bvh.new_traversal(mean);
        let mut node: &CwBvhNode;
        obvhs::traverse!(
            bvh,
            node,
            state,
            bundle.node_hitmask(node, bundle_t_max, state.oct_inv4),
            {
                let k = state.primitive_id as usize;
                let tri = &tris[k];
                let mut changed = false;
                for (ray, s) in rays[..n].iter_mut().zip(slot.iter_mut()) {
                    let t = tri.intersect(ray);
                    if t < ray.tmax && !(cull[k] && tri.ng.dot(ray.direction) < 0.0) {
                        ray.tmax = t;
                        *s = k as u32;
                        changed = true;
                    }
                }
                if changed {
                    bundle_t_max = rays[..n].iter().fold(0.0f32, |m, r| m.max(r.tmax));
                }
            }
        );
        for ((h, ray), &s) in hits.iter_mut().zip(&rays[..n]).zip(&slot[..n]) {
            if s != u32::MAX {
                *h = Some(RayHit {
                    t: ray.tmax,
                    triangle: self.bvh_to_triangle[s as usize],
                });
            }
        }
    }
}

/// What a scan traces through: a [`SceneTracer`], or a [`FrameTracer`] (a static scene and a frame's
/// targets).
pub trait Tracer: Sync {
    /// [`SceneTracer::trace_bundle`].
    fn trace_bundle(
        &self,
        origin: Vec3,
        dirs: &[Vec3],
        t_min: f32,
        t_max: f32,
        hits: &mut [Option<RayHit>],
    );
    /// [`SceneTracer::triangle`], `index` as [`RayHit::triangle`] gives it.
    fn triangle(&self, index: u32) -> Option<&TriangleInfo>;
}

impl Tracer for SceneTracer {
    fn trace_bundle(
        &self,
        origin: Vec3,
        dirs: &[Vec3],
        t_min: f32,
        t_max: f32,
        hits: &mut [Option<RayHit>],
    ) {
        SceneTracer::trace_bundle(self, origin, dirs, t_min, t_max, hits);
    }

    fn triangle(&self, index: u32) -> Option<&TriangleInfo> {
        SceneTracer::triangle(self, index)
    }
}

/// Two-level tracing of one frame: the static scene's BVH (ground and clutter, built once per run and
/// shared by every frame) and a small BVH of the frame's targets (built per frame). A ray's hit is the closer
/// of the two (the static one on an exact tie); a hit's triangle index is the static scene's, or the
/// static triangle count plus the target's: the index into the whole frame's [`Scene::world_triangles`]
/// when the frame's scene is the static scene followed by its targets (as `SceneBuilder::frame` builds it).
pub struct FrameTracer<'a> {
    static_scene: &'a SceneTracer,
    targets: SceneTracer,
    offset: u32,
}

impl<'a> FrameTracer<'a> {
    /// `targets` holds the frame's own triangles.
    pub fn new(static_scene: &'a SceneTracer, targets: SceneTracer) -> Self {
        let offset = static_scene.triangle_count() as u32;
        Self {
            static_scene,
            targets,
            offset,
        }
    }

    /// Triangles of both levels.
    pub fn triangle_count(&self) -> usize {
        self.static_scene.triangle_count() + self.targets.triangle_count()
    }
}

impl Tracer for FrameTracer<'_> {
    fn trace_bundle(
        &self,
        origin: Vec3,
        dirs: &[Vec3],
        t_min: f32,
        t_max: f32,
        hits: &mut [Option<RayHit>],
    ) {
        let mut near = [None; MAX_BUNDLE_RAYS];
        for (d, h) in dirs
            .chunks(MAX_BUNDLE_RAYS)
            .zip(hits.chunks_mut(MAX_BUNDLE_RAYS))
        {
            self.static_scene
                .trace_bundle_chunk(origin, d, t_min, t_max, h);
            let n = d.len().min(h.len());
            self.targets
                .trace_bundle_chunk(origin, d, t_min, t_max, &mut near[..n]);
            for (h, t) in h.iter_mut().zip(&near[..n]) {
                if let Some(t) = t {
                    if h.is_none_or(|s| t.t < s.t) {
                        *h = Some(RayHit {
                            t: t.t,
                            triangle: self.offset + t.triangle,
                        });
                    }
                }
            }
        }
    }

    fn triangle(&self, index: u32) -> Option<&TriangleInfo> {
        match index.checked_sub(self.offset) {
            None => self.static_scene.triangle(index),
            Some(i) => self.targets.triangle(i),
        }
    }
}

/// A bundle of rays from one origin whose direction components lie in `[dlo, dhi]` per axis.
struct Bundle {
    origin: Vec3A,
    dlo: Vec3A,
    dhi: Vec3A,
    inv_dlo: Vec3A,
    inv_dhi: Vec3A,
    t_min: f32,
}

impl Bundle {
    fn new(origin: Vec3A, dlo: Vec3A, dhi: Vec3A, t_min: f32) -> Self {
        Self {
            origin,
            dlo,
            dhi,
            inv_dlo: Vec3A::ONE / dlo,
            inv_dhi: Vec3A::ONE / dhi,
            t_min,
        }
    }

    /// The CWBVH hitmask of `node`'s children that some ray of the bundle may hit before `t_max`.
    #[inline(always)]
    fn node_hitmask(&self, node: &CwBvhNode, t_max: f32, oct_inv4: u32) -> u32 {
        let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
        let ext = node.compute_extent();
        let p = Vec3A::from(node.p);
        let mut mask = 0;
        for child in 0..8 {
            if node.is_child_empty(child) {
                continue;
            }
            let local = node.local_child_aabb(child);
            let lo = p + ext * local.min - Vec3A::splat(BUNDLE_BOX_PAD_M);
            let hi = p + ext * local.max + Vec3A::splat(BUNDLE_BOX_PAD_M);
            if self.may_hit(lo, hi, t_max) {
                mask |= extract_byte64(child_bits8, child) << extract_byte64(bit_index8, child);
            }
        }
        mask
    }

    /// Conservative: false only if no ray `origin + t·d`, `d` in the direction box, `t_min ≤ t ≤ t_max`,
    /// meets the box `[lo, hi]`.
    #[inline(always)]
    fn may_hit(&self, lo: Vec3A, hi: Vec3A, t_max: f32) -> bool {
        let nlo = lo - self.origin;
        let nhi = hi - self.origin;
        let mut enter = self.t_min;
        let mut exit = t_max;
        for a in 0..3 {
            let (e, x) = axis_interval(
                nlo[a],
                nhi[a],
                self.dlo[a],
                self.dhi[a],
                self.inv_dlo[a],
                self.inv_dhi[a],
            );
            enter = enter.max(e);
            exit = exit.min(x);
        }
        enter <= exit
    }
}

/// The range of `t` over which `o + t·d` (slab offsets `nlo = min − o ≤ nhi = max − o`) can lie inside the
/// slab for some `d ∈ [dlo, dhi]`, as `(earliest entry, latest exit)`; an empty range when none can.
#[inline(always)]
fn axis_interval(nlo: f32, nhi: f32, dlo: f32, dhi: f32, inv_dlo: f32, inv_dhi: f32) -> (f32, f32) {
    const INF: f32 = f32::INFINITY;
    if nlo > 0.0 {
        // Slab ahead on the + side: only d > 0 reaches it.
        if dhi <= 0.0 {
            return (INF, -INF);
        }
        (nlo * inv_dhi, if dlo > 0.0 { nhi * inv_dlo } else { INF })
    } else if nhi < 0.0 {
        if dlo >= 0.0 {
            return (INF, -INF);
        }
        (nhi * inv_dlo, if dhi < 0.0 { nlo * inv_dhi } else { INF })
    } else {
        // Origin inside the slab.
        let exit = if dlo > 0.0 {
            nhi * inv_dlo
        } else if dhi < 0.0 {
            nlo * inv_dhi
        } else {
            INF
        };
        (-INF, exit)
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
    fn bundles_hit_exactly_what_single_rays_hit() {
        // A cluttered scene: many small squares at random poses, a ground plane, single- and double-sided.
        let mut tris = Vec::new();
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut uniform = || {
            state = crate::sensors::lidar::splitmix64(state);
            (state >> 11) as f32 / (1u64 << 53) as f32
        };
        for i in 0..300 {
            let c = Vec3::new(
                3.0 + 40.0 * uniform(),
                -20.0 + 40.0 * uniform(),
                -1.0 + 3.0 * uniform(),
            );
            let n =
                Vec3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5).normalize_or(Vec3::X);
            let u = n.any_orthonormal_vector() * (0.05 + 0.6 * uniform());
            let v = n.cross(u);
            let id = i % 7;
            tris.push(WorldTriangle {
                vertices: [c - u - v, c + u - v, c + u + v],
                material: i % 2,
                target_id: id,
            });
            tris.push(WorldTriangle {
                vertices: [c - u - v, c + u + v, c - u + v],
                material: i % 2,
                target_id: id,
            });
        }
        let g = Vec3::new(0.0, 0.0, -0.3);
        tris.push(WorldTriangle {
            vertices: [
                g + Vec3::new(-60.0, -60.0, 0.0),
                g + Vec3::new(60.0, -60.0, 0.0),
                g + Vec3::new(60.0, 60.0, 0.0),
            ],
            material: 0,
            target_id: 0,
        });
        let tracer = SceneTracer::from_world_triangles(&tris, |m| Some((0.5, m == 1)));
        let origin = Vec3::new(0.2, 0.1, 0.4);
        let mut checked_hits = 0;
        for k in 0..2000 {
            // Bundles of 21 rays within ±0.04° × ±0.4°, also some wide ones (±5°) and axis-straddling ones.
            let spread = if k % 10 == 0 { 0.09 } else { 0.007 };
            let az = (uniform() - 0.5) * 2.0;
            let el = (uniform() - 0.5) * 0.1;
            let dirs: Vec<Vec3> = (0..21)
                .map(|i| {
                    let da = ((i % 3) as f32 - 1.0) * spread * 0.1;
                    let de = ((i / 3) as f32 - 3.0) * spread / 3.0;
                    let (a, e) = (az + da, el + de);
                    Vec3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin())
                })
                .collect();
            let mut hits = vec![None; dirs.len()];
            tracer.trace_bundle(origin, &dirs, 0.3, 200.0, &mut hits);
            for (d, h) in dirs.iter().zip(&hits) {
                let single = tracer.trace_range(origin, *d, 0.3, 200.0);
                assert_eq!(single.map(|s| s.t), h.map(|s| s.t), "bundle {k} dir {d}");
                checked_hits += usize::from(single.is_some());
            }
        }
        assert!(
            checked_hits > 10_000,
            "the scene should be hit often ({checked_hits})"
        );

        // A bundle longer than MAX_BUNDLE_RAYS is split into chunks, each still exact.
        let dirs: Vec<Vec3> = (0..(2 * MAX_BUNDLE_RAYS + 5))
            .map(|i| Vec3::new(1.0, -0.4 + 0.8 * i as f32 / 70.0, -0.05).normalize())
            .collect();
        let mut hits = vec![None; dirs.len()];
        tracer.trace_bundle(origin, &dirs, 0.3, 200.0, &mut hits);
        let singles: Vec<Option<f32>> = dirs
            .iter()
            .map(|d| tracer.trace_range(origin, *d, 0.3, 200.0).map(|h| h.t))
            .collect();
        let bundled: Vec<Option<f32>> = hits.iter().map(|h| h.map(|h| h.t)).collect();
        assert_eq!(bundled, singles);
        assert!(singles.iter().filter(|h| h.is_some()).count() > 30);
    }

    #[test]
    fn two_levels_hit_what_one_bvh_of_the_whole_scene_hits() {
        // A static part (a ground and random squares) and a few "targets" in front of and among them.
        let mut state = 0x0bad_5eed_1234_5678u64;
        let mut uniform = || {
            state = crate::sensors::lidar::splitmix64(state);
            (state >> 11) as f32 / (1u64 << 53) as f32
        };
        let mut square = |tris: &mut Vec<WorldTriangle>, id: u32, near: bool| {
            let (x0, dx) = if near { (3.0, 10.0) } else { (5.0, 40.0) };
            let c = Vec3::new(
                x0 + dx * uniform(),
                -15.0 + 30.0 * uniform(),
                -0.5 + 2.0 * uniform(),
            );
            let n = Vec3::new(-1.0, uniform() - 0.5, uniform() - 0.5).normalize();
            let u = n.any_orthonormal_vector() * (0.2 + 0.8 * uniform());
            let v = n.cross(u);
            let m = u32::from(uniform() < 0.5);
            tris.push(WorldTriangle {
                vertices: [c - u - v, c + u - v, c + u + v],
                material: m,
                target_id: id,
            });
            tris.push(WorldTriangle {
                vertices: [c - u - v, c + u + v, c - u + v],
                material: m,
                target_id: id,
            });
        };
        let mut static_tris = Vec::new();
        for _ in 0..400 {
            square(&mut static_tris, 0, false);
        }
        let g = Vec3::new(0.0, 0.0, -0.6);
        static_tris.push(WorldTriangle {
            vertices: [
                g + Vec3::new(-60.0, -60.0, 0.0),
                g + Vec3::new(60.0, -60.0, 0.0),
                g + Vec3::new(60.0, 60.0, 0.0),
            ],
            material: 0,
            target_id: 0,
        });
        let mut target_tris = Vec::new();
        for id in 1..=6 {
            square(&mut target_tris, id, true);
        }
        let material = |m: u32| Some((0.3 + 0.4 * m as f32, m == 1));
        let whole: Vec<WorldTriangle> = static_tris.iter().chain(&target_tris).copied().collect();
        let one = SceneTracer::from_world_triangles(&whole, material);
        let static_tracer = SceneTracer::from_world_triangles(&static_tris, material);
        let two = FrameTracer::new(
            &static_tracer,
            SceneTracer::from_world_triangles(&target_tris, material),
        );
        assert_eq!(two.triangle_count(), whole.len());
        let origin = Vec3::new(0.1, -0.2, 0.3);
        let (mut on_targets, mut on_static) = (0, 0);
        for _ in 0..3000 {
            let (az, el) = ((uniform() - 0.5) * 2.4, (uniform() - 0.5) * 0.3);
            // 40 rays: longer than one bundle chunk.
            let dirs: Vec<Vec3> = (0..40)
                .map(|i| {
                    let (a, e) = (az + (i % 4) as f32 * 1e-3, el + (i / 4) as f32 * 2e-3);
                    Vec3::new(e.cos() * a.cos(), e.cos() * a.sin(), e.sin())
                })
                .collect();
            let (mut h1, mut h2) = (vec![None; 40], vec![None; 40]);
            one.trace_bundle(origin, &dirs, 0.3, 200.0, &mut h1);
            Tracer::trace_bundle(&two, origin, &dirs, 0.3, 200.0, &mut h2);
            for (a, b) in h1.iter().zip(&h2) {
                assert_eq!(a.map(|h| h.t), b.map(|h| h.t));
                let (Some(a), Some(b)) = (a, b) else { continue };
                let ta = one.triangle(a.triangle).map(|t| t.target_id);
                let tb = Tracer::triangle(&two, b.triangle).map(|t| t.target_id);
                assert_eq!(ta, tb);
                assert_eq!(one.triangle(a.triangle), Tracer::triangle(&two, b.triangle));
                if ta > Some(0) {
                    on_targets += 1;
                } else {
                    on_static += 1;
                }
            }
        }
        assert!(
            on_targets > 1000 && on_static > 1000,
            "{on_targets} / {on_static}"
        );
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

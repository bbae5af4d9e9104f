//! The scene flattened for the GPU: one vertex and index buffer in the camera optical frame, one draw per
//! primitive, which vertices cast shadows, and the feature edges (boundaries and creases) drawn as lines.

use glam::{DMat3, DVec3};

use super::pipelines::Vertex;
use crate::geometry::RigidTransform;
use crate::scene::{Primitive, Scene};
use crate::sensors::camera::CameraError;

/// One draw call: a range of the index buffer with one material.
pub(crate) struct Draw {
    pub first: u32,
    pub count: u32,
    pub material: usize,
}

/// Where one scene object lies in the flattened buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ObjectSpan {
    /// Its triangles: `indices[first_index .. first_index + index_count]`.
    pub first_index: u32,
    pub index_count: u32,
    /// Whether it casts shadows (see [`SceneGeometry::casts_shadow`]).
    pub caster: bool,
}

/// The scene flattened into one vertex and index buffer in the camera optical frame.
pub(crate) struct SceneGeometry {
    pub vertices: Vec<Vertex>,
    pub indices: Vec<u32>,
    pub draws: Vec<Draw>,
    /// Per vertex: whether its object can cast a shadow (it rises above the lowest surface of the scene).
    pub casts_shadow: Vec<bool>,
    /// Line list (pairs into `vertices`) of every feature edge: see [`feature_edges`].
    pub lines: Vec<u32>,
    /// Per scene object, in the scene's order: its triangles.
    pub objects: Vec<ObjectSpan>,
    /// Per vertex: the index of its object in [`Self::objects`].
    pub object_of_vertex: Vec<u32>,
}

/// Two faces of one surface meeting at more than this angle make a crease (a feature edge).
const CREASE_COS: f64 = 0.999_85; // 1°

/// An object that rises less than this above the lowest vertex of the scene (the ground) casts no shadow and
/// does not size the shadow map.
const SHADOW_CASTER_MIN_HEIGHT_M: f64 = 0.01;

/// The edges of one primitive's triangles (`tris`, indices into `positions`) where what a pixel sees can
/// change: a boundary (one triangle), a crease (faces more than 1° apart, or wound oppositely, as the two
/// sides of a sheet) or a non-manifold edge — i.e. every edge except those inside a flat, welded or
/// unwelded, tessellation. Vertices are matched by position.
fn feature_edges(positions: &[DVec3], tris: &[u32]) -> Vec<[u32; 2]> {
    use std::collections::BTreeMap;
    type PositionKey = [i64; 3];
    let key = |i: u32| -> PositionKey {
        let p = positions[i as usize] * 1e6;
        [p.x.round() as i64, p.y.round() as i64, p.z.round() as i64]
    };
    // Edge (ordered position keys) → (a vertex pair, face normals).
    let mut edges: BTreeMap<(PositionKey, PositionKey), ([u32; 2], Vec<DVec3>)> = BTreeMap::new();
    for t in tris.chunks_exact(3) {
        let (a, b, c) = (
            positions[t[0] as usize],
            positions[t[1] as usize],
            positions[t[2] as usize],
        );
        let n = (b - a).cross(c - a).normalize_or_zero();
        for (i, j) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let (ki, kj) = (key(i), key(j));
            if ki == kj {
                continue;
            }
            let k = if ki < kj { (ki, kj) } else { (kj, ki) };
            edges
                .entry(k)
                .or_insert_with(|| ([i, j], Vec::new()))
                .1
                .push(n);
        }
    }
    edges
        .into_values()
        .filter(|(_, normals)| normals.len() != 2 || normals[0].dot(normals[1]) < CREASE_COS)
        .map(|(pair, _)| pair)
        .collect()
}

/// Per object: the lowest and highest vehicle-frame z of its vertices.
fn object_heights(scene: &Scene) -> Vec<(f64, f64)> {
    scene
        .objects
        .iter()
        .map(|obj| {
            obj.primitives
                .iter()
                .flat_map(|p| &p.positions)
                .map(|p| {
                    (obj.vehicle_from_object * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).z
                })
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), z| {
                    (lo.min(z), hi.max(z))
                })
        })
        .collect()
}

/// A primitive's vertex normals in the optical frame (`rot`: optical from object): its own where it has one
/// per vertex, otherwise area-weighted from its faces (`pos`: its optical-frame positions).
fn vertex_normals(prim: &Primitive, rot: DMat3, pos: &[DVec3]) -> Vec<DVec3> {
    let nv = prim.positions.len();
    if prim.normals.len() == nv {
        return prim
            .normals
            .iter()
            .map(|n| (rot * DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64)).normalize_or_zero())
            .collect();
    }
    let mut acc = vec![DVec3::ZERO; nv];
    for t in prim.indices.chunks_exact(3) {
        let (a, b, c) = (pos[t[0] as usize], pos[t[1] as usize], pos[t[2] as usize]);
        let n = (b - a).cross(c - a);
        for &i in t {
            acc[i as usize] += n;
        }
    }
    acc.into_iter().map(|n| n.normalize_or_zero()).collect()
}

impl SceneGeometry {
    /// Flattens `scene` into the optical frame of a camera at `optical_from_vehicle`; an index out of its
    /// primitive's vertex range is an [`CameraError::InvalidScene`].
    pub fn build(
        scene: &Scene,
        optical_from_vehicle: &RigidTransform,
    ) -> Result<Self, CameraError> {
        let mut geometry = Self {
            vertices: Vec::new(),
            indices: Vec::new(),
            draws: Vec::new(),
            casts_shadow: Vec::new(),
            lines: Vec::new(),
            objects: Vec::new(),
            object_of_vertex: Vec::new(),
        };
        let heights = object_heights(scene);
        let lowest = heights.iter().map(|h| h.0).fold(f64::INFINITY, f64::min);
        for (obj, &(_, top)) in scene.objects.iter().zip(&heights) {
            let caster = top > lowest + SHADOW_CASTER_MIN_HEIGHT_M;
            let optical_from_object = optical_from_vehicle.then(&obj.vehicle_from_object);
            let first_index = geometry.indices.len() as u32;
            let first_vertex = geometry.vertices.len();
            for (pi, prim) in obj.primitives.iter().enumerate() {
                let nv = prim.positions.len();
                if let Some(&bad) = prim.indices.iter().find(|&&i| i as usize >= nv) {
                    return Err(CameraError::InvalidScene(format!(
                        "object {:?} primitive {pi}: index {bad} out of range ({nv} vertices)",
                        obj.name
                    )));
                }
                geometry.push_primitive(prim, &optical_from_object, obj.target_id, caster);
            }
            let object = geometry.objects.len() as u32;
            geometry.objects.push(ObjectSpan {
                first_index,
                index_count: geometry.indices.len() as u32 - first_index,
                caster,
            });
            let added = geometry.vertices.len() - first_vertex;
            geometry
                .object_of_vertex
                .extend(std::iter::repeat_n(object, added));
        }
        Ok(geometry)
    }

    /// Appends one primitive (indices already checked) of an object at `optical_from_object`.
    fn push_primitive(
        &mut self,
        prim: &Primitive,
        optical_from_object: &RigidTransform,
        target_id: u32,
        caster: bool,
    ) {
        let nv = prim.positions.len();
        let base = self.vertices.len() as u32;
        let pos: Vec<DVec3> = prim
            .positions
            .iter()
            .map(|p| {
                optical_from_object.transform_point(DVec3::new(
                    p[0] as f64,
                    p[1] as f64,
                    p[2] as f64,
                ))
            })
            .collect();
        let normals = vertex_normals(prim, optical_from_object.rotation, &pos);
        let surface = self.draws.len() as u32 + 1;
        self.casts_shadow.extend(std::iter::repeat_n(caster, nv));
        for i in 0..nv {
            let uv = prim.uvs.get(i).copied().unwrap_or([0.0, 0.0]);
            self.vertices.push(Vertex {
                position: pos[i].as_vec3().to_array(),
                normal: normals[i].as_vec3().to_array(),
                uv,
                target_id,
                surface,
            });
        }
        let first = self.indices.len() as u32;
        let count = (prim.indices.len() / 3 * 3) as u32;
        self.lines.extend(
            feature_edges(&pos, &prim.indices[..count as usize])
                .into_iter()
                .flat_map(|[i, j]| [i + base, j + base]),
        );
        self.indices
            .extend(prim.indices[..count as usize].iter().map(|i| i + base));
        if count > 0 {
            self.draws.push(Draw {
                first,
                count,
                material: prim.material,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feature_edges_are_boundaries_and_creases_not_the_inside_of_a_flat_tessellation() {
        // A flat 2 × 2 grid of quads (8 triangles, unwelded: every triangle has its own vertices).
        let mut pos = Vec::new();
        let mut tris = Vec::new();
        for (gx, gy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
            let c = |dx: f64, dy: f64| DVec3::new(gx + dx, gy + dy, 0.0);
            for t in [
                [c(0.0, 0.0), c(1.0, 0.0), c(1.0, 1.0)],
                [c(0.0, 0.0), c(1.0, 1.0), c(0.0, 1.0)],
            ] {
                let base = pos.len() as u32;
                pos.extend(t);
                tris.extend([base, base + 1, base + 2]);
            }
        }
        // Only the 8 unit edges of the outline remain.
        assert_eq!(feature_edges(&pos, &tris).len(), 8);
        // Folding the second column up by 90° adds its 2 crease edges.
        let folded: Vec<DVec3> = pos
            .iter()
            .map(|p| {
                if p.x > 1.0 {
                    DVec3::new(1.0, p.y, p.x - 1.0)
                } else {
                    *p
                }
            })
            .collect();
        assert_eq!(feature_edges(&folded, &tris).len(), 10);
    }
}

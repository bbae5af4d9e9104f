//! The sun's shadow map: which triangles cast shadows, the orthographic sun view fitted to them, and the
//! depth range that converts the metric bias of the lookup into light-clip depth.

use glam::{DVec3, Mat4, Vec3, Vec4};

use super::pipelines::Vertex;
use super::SceneGeometry;

/// Side of the square sun shadow map, texels.
pub(crate) const SHADOW_MAP_SIZE: u32 = 2048;
/// Shadow casters and receivers further than this from the camera are left out of the shadow map's extent.
pub(crate) const SHADOW_RADIUS_M: f64 = 60.0;
/// Normal offset applied before the shadow-map lookup, in shadow-map texels.
pub(super) const SHADOW_NORMAL_OFFSET_TEXELS: f64 = 1.5;
/// Constant depth bias of the shadow lookup, in metres along the sun direction.
pub(super) const SHADOW_DEPTH_BIAS_M: f64 = 0.01;

/// Per vertex: whether its triangles go into the shadow map — those of shadow casters (the ground, the lowest
/// surface, shadows nothing) that the analytic occluders do not draw (`analytic`, per object).
pub(super) fn map_casters(geometry: &SceneGeometry, analytic: &[bool]) -> Vec<bool> {
    geometry
        .casts_shadow
        .iter()
        .zip(&geometry.object_of_vertex)
        .map(|(&c, &o)| c && !analytic.get(o as usize).copied().unwrap_or(false))
        .collect()
}

/// The indices of the triangles that go into the shadow map (`casters`: [`map_casters`]).
pub(super) fn caster_indices(geometry: &SceneGeometry, casters: &[bool]) -> Vec<u32> {
    geometry
        .indices
        .chunks_exact(3)
        .filter(|t| casters[t[0] as usize])
        .flatten()
        .copied()
        .collect()
}

/// The orthographic sun view, as a column-major matrix `light_from_optical` (xy in [-1, 1], z in [0, 1],
/// 0 nearest the sun) and the size of one shadow texel in metres. Its footprint is fitted to the shadow
/// casters within [`SHADOW_RADIUS_M`] of the camera (their shadows fall inside it, since the view is along the
/// sun); its depth range covers every vertex.
pub(super) fn shadow_projection(
    vertices: &[Vertex],
    casts_shadow: &[bool],
    sun: DVec3,
) -> (Mat4, f64) {
    let forward = -sun;
    // Any axis not along the view direction spans the view plane with it.
    let reference = if forward.z.abs() < 0.9 {
        DVec3::Z
    } else {
        DVec3::X
    };
    let right = reference.cross(forward).normalize();
    let up = forward.cross(right);
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let mut zlo = f64::INFINITY;
    let mut zhi = f64::NEG_INFINITY;
    for (v, &caster) in vertices.iter().zip(casts_shadow) {
        let p = Vec3::from_array(v.position).as_dvec3();
        let l = DVec3::new(p.dot(right), p.dot(up), p.dot(forward));
        zlo = zlo.min(l.z);
        zhi = zhi.max(l.z);
        if caster && p.length() <= SHADOW_RADIUS_M {
            lo = lo.min(l);
            hi = hi.max(l);
        }
    }
    if !lo.x.is_finite() {
        lo = DVec3::splat(-1.0);
        hi = DVec3::splat(1.0);
    }
    if !zlo.is_finite() {
        zlo = -1.0;
        zhi = 1.0;
    }
    let margin = 0.5;
    let (cx, cy) = ((lo.x + hi.x) * 0.5, (lo.y + hi.y) * 0.5);
    let half = ((hi.x - lo.x).max(hi.y - lo.y) * 0.5 + margin).max(1.0);
    let (z0, z1) = (zlo - margin, zhi + margin);
    let dz = z1 - z0;
    // Rows: x_l = (p·right − cx)/half, y_l = (p·up − cy)/half, z_l = (p·forward − z0)/dz.
    let rows = [
        (right / half, -cx / half),
        (up / half, -cy / half),
        (forward / dz, -z0 / dz),
    ];
    let row = |r: (DVec3, f64)| Vec4::new(r.0.x as f32, r.0.y as f32, r.0.z as f32, r.1 as f32);
    let m = Mat4::from_cols(row(rows[0]), row(rows[1]), row(rows[2]), Vec4::W).transpose();
    (m, 2.0 * half / SHADOW_MAP_SIZE as f64)
}

/// Metres per unit of light-clip depth, from the matrix's z row.
pub(super) fn geometry_depth_range(light_from_optical: &Mat4) -> f64 {
    let zrow = light_from_optical.row(2);
    1.0 / (zrow.truncate().length() as f64).max(1e-12)
}

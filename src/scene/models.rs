//! Procedural models: the three calibration targets (from their dimensions) and the builtin clutter.
//!
//! These functions are the single source of the committed glTF assets in `assets/targets/` and
//! `assets/clutter/`: `rigcal assets --out assets` rewrites them, and a test checks the committed files are
//! byte-identical to what this code writes, so a dimension change regenerates them.
//!
//! Every model is returned in its own local frame (x forward, y left, z up, metres; the ground at z = 0):
//! * **triangle** (target 1): the plane y = 0, base from (−w/2, 0, 0) to (+w/2, 0, 0), apex (0, 0, h).
//! * **V corner** (target 2): the apex edge is the z axis; the faces run back from it, at ±opening/2 from −x,
//!   for `face_width_m`; +x points from the apex towards the sensor.
//! * **chessboard** (target 3): the plane x = 0, centred at the origin, facing +x; as seen by a viewer in
//!   front of it columns run towards +y (the viewer's right) and rows towards −z. Inner corner (r, c) is at
//!   y = (c − (cols−1)/2)·s, z = ((rows−1)/2 − r)·s ([`chessboard_inner_corners`]).

use glam::DVec3;

use super::{Material, Primitive, Scene, SceneObject, Texture};
use crate::geometry::RigidTransform;
use crate::scenario::{ChessboardTarget, Ground, TriangleTarget, VCornerTarget};

/// Names accepted as `builtin:NAME` clutter models.
pub const BUILTIN_CLUTTER: &[&str] = &["wall", "pole", "boxcar"];

/// An untextured, double-sided material with its NIR reflectivity (the builtin models' and the test site's).
pub(super) fn material(
    name: &str,
    rgb: [f32; 3],
    nir: f64,
    metallic: f32,
    roughness: f32,
) -> Material {
    Material {
        name: name.to_string(),
        base_color: [rgb[0], rgb[1], rgb[2], 1.0],
        metallic,
        roughness,
        base_color_texture: None,
        nir_reflectivity: nir as f32,
        double_sided: true,
    }
}

fn single_object(name: &str, primitives: Vec<Primitive>, materials: Vec<Material>) -> Scene {
    Scene {
        objects: vec![SceneObject {
            name: name.to_string(),
            target_id: 0,
            target_kind: None,
            vehicle_from_object: RigidTransform::IDENTITY,
            primitives,
        }],
        materials,
        textures: Vec::new(),
    }
}

/// A planar quad `a b c d` (counter-clockwise seen from the side its normal points to), UVs (0,1) (1,1)
/// (1,0) (0,0) on a, b, c, d.
fn quad(a: DVec3, b: DVec3, c: DVec3, d: DVec3, material: usize) -> Primitive {
    let n = (b - a).cross(d - a).normalize();
    let p = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32];
    Primitive {
        positions: vec![p(a), p(b), p(c), p(d)],
        normals: vec![p(n); 4],
        uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
        indices: vec![0, 1, 2, 0, 2, 3],
        material,
    }
}

/// Merges primitives that share a material into one.
fn merge(prims: Vec<Primitive>) -> Vec<Primitive> {
    let mut out: Vec<Primitive> = Vec::new();
    for p in prims {
        let slot = match out.iter_mut().find(|o| o.material == p.material) {
            Some(o) => o,
            None => {
                out.push(Primitive {
                    material: p.material,
                    ..Default::default()
                });
                out.last_mut().expect("just pushed")
            }
        };
        let base = slot.positions.len() as u32;
        slot.positions.extend(p.positions);
        slot.normals.extend(p.normals);
        slot.uvs.extend(p.uvs);
        slot.indices.extend(p.indices.iter().map(|i| i + base));
    }
    out
}

/// Target 1: the vertical triangle.
pub fn triangle_target(t: &TriangleTarget) -> Scene {
    let (w, h) = (t.base_m, t.height_m);
    let p = |x: f64, z: f64| [x as f32, 0.0, z as f32];
    let prim = Primitive {
        positions: vec![p(-w / 2.0, 0.0), p(w / 2.0, 0.0), p(0.0, h)],
        normals: vec![[0.0, -1.0, 0.0]; 3],
        uvs: vec![[0.0, 1.0], [1.0, 1.0], [0.5, 0.0]],
        indices: vec![0, 1, 2],
        material: 0,
    };
    single_object(
        "target1_triangle",
        vec![prim],
        vec![material(
            "target1_white",
            t.base_color,
            t.nir_reflectivity,
            0.0,
            0.7,
        )],
    )
}

/// The two face directions of the V (unit vectors from the apex along each face, horizontal).
pub fn v_corner_face_directions(v: &VCornerTarget) -> [DVec3; 2] {
    let half = (v.opening_deg / 2.0).to_radians();
    [
        DVec3::new(-half.cos(), half.sin(), 0.0),
        DVec3::new(-half.cos(), -half.sin(), 0.0),
    ]
}

/// Target 2: the V-shaped corner.
pub fn v_corner_target(v: &VCornerTarget) -> Scene {
    let [left, right] = v_corner_face_directions(v);
    let up = DVec3::Z * v.height_m;
    let (l, r) = (left * v.face_width_m, right * v.face_width_m);
    // Both faces wound so their normals point outwards, towards +x (the sensor side).
    let face_left = quad(DVec3::ZERO, l, l + up, up, 0);
    let face_right = quad(r, DVec3::ZERO, up, r + up, 0);
    single_object(
        "target2_v_corner",
        merge(vec![face_left, face_right]),
        vec![material(
            "target2_grey",
            v.base_color,
            v.nir_reflectivity,
            0.0,
            0.6,
        )],
    )
}

/// The board's inner corners in its local frame, row-major (see the module docs).
pub fn chessboard_inner_corners(c: &ChessboardTarget) -> Vec<DVec3> {
    let [cols, rows] = c.inner_corners;
    let s = c.square_m;
    let mut out = Vec::with_capacity((cols * rows) as usize);
    for r in 0..rows {
        for col in 0..cols {
            out.push(DVec3::new(
                0.0,
                (col as f64 - (cols - 1) as f64 / 2.0) * s,
                ((rows - 1) as f64 / 2.0 - r as f64) * s,
            ));
        }
    }
    out
}

/// Target 3: the chessboard as geometry — one quad per square (material 0 white, 1 black) and a white margin —
/// so edges are exact for the renderer and each square carries its own NIR reflectivity. The square in the
/// top-left corner (as seen from the front) is black.
pub fn chessboard_target(c: &ChessboardTarget) -> Scene {
    let [cols, rows] = [c.inner_corners[0] + 1, c.inner_corners[1] + 1];
    let s = c.square_m;
    let half_w = cols as f64 * s / 2.0;
    let half_h = rows as f64 * s / 2.0;
    let m = c.margin_m;
    let at = |y: f64, z: f64| DVec3::new(0.0, y, z);
    // Seen from +x, +y is to the right and +z up: a quad (y0,z0)-(y1,z0)-(y1,z1)-(y0,z1) has normal +x.
    let rect = |y0: f64, z0: f64, y1: f64, z1: f64, mat: usize| {
        quad(at(y0, z0), at(y1, z0), at(y1, z1), at(y0, z1), mat)
    };
    let mut prims = Vec::new();
    for r in 0..rows {
        for col in 0..cols {
            let y0 = -half_w + col as f64 * s;
            let z1 = half_h - r as f64 * s;
            let black = (r + col) % 2 == 0;
            prims.push(rect(y0, z1 - s, y0 + s, z1, usize::from(black)));
        }
    }
    if m > 0.0 {
        let (ow, oh) = (half_w + m, half_h + m);
        prims.push(rect(-ow, half_h, ow, oh, 0)); // top
        prims.push(rect(-ow, -oh, ow, -half_h, 0)); // bottom
        prims.push(rect(-ow, -half_h, -half_w, half_h, 0)); // left
        prims.push(rect(half_w, -half_h, ow, half_h, 0)); // right
    }
    single_object(
        "target3_chessboard",
        merge(prims),
        vec![
            material(
                "chessboard_white",
                [0.80, 0.80, 0.80],
                c.nir_reflectivity_white,
                0.0,
                0.8,
            ),
            material(
                "chessboard_black",
                [0.03, 0.03, 0.03],
                c.nir_reflectivity_black,
                0.0,
                0.8,
            ),
        ],
    )
}

/// A deterministic asphalt-like texture (value noise), tiled every 2 m on the ground.
fn asphalt_texture() -> Texture {
    const N: u32 = 128;
    // A SplitMix64 stream.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        let v = crate::seeds::mix64(state);
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        v
    };
    let mut rgba8 = Vec::with_capacity((N * N * 4) as usize);
    for _ in 0..N * N {
        let g = 96 + (next() % 64) as u8;
        rgba8.extend_from_slice(&[g, g, g.saturating_sub(4), 255]);
    }
    Texture {
        name: "asphalt".into(),
        width: N,
        height: N,
        rgba8,
    }
}

/// The ground plane `z = height_m`, a textured square of side `extent_m` centred on the vehicle origin.
pub fn ground(g: &Ground) -> Scene {
    let e = g.extent_m / 2.0;
    let z = g.height_m;
    let mut prim = quad(
        DVec3::new(-e, -e, z),
        DVec3::new(e, -e, z),
        DVec3::new(e, e, z),
        DVec3::new(-e, e, z),
        0,
    );
    let tiles = (g.extent_m / 2.0) as f32;
    for uv in &mut prim.uvs {
        uv[0] *= tiles;
        uv[1] *= tiles;
    }
    let mut mat = material("ground", g.base_color, g.nir_reflectivity, 0.0, 0.9);
    mat.base_color_texture = Some(0);
    mat.double_sided = false;
    // The texture carries the asphalt's brightness; scale the factor so the mean stays `base_color`.
    let mean = 127.5 / 255.0f32;
    let srgb_mean_linear = ((mean + 0.055) / 1.055).powf(2.4);
    for ch in 0..3 {
        mat.base_color[ch] = (g.base_color[ch] / srgb_mean_linear).min(1.0);
    }
    let mut scene = single_object("ground", vec![prim], vec![mat]);
    scene.textures.push(asphalt_texture());
    scene
}

/// An axis-aligned box from `lo` to `hi`, outward normals.
fn cuboid(lo: DVec3, hi: DVec3, material: usize) -> Vec<Primitive> {
    let c = |x: bool, y: bool, z: bool| {
        DVec3::new(
            if x { hi.x } else { lo.x },
            if y { hi.y } else { lo.y },
            if z { hi.z } else { lo.z },
        )
    };
    vec![
        quad(
            c(true, false, false),
            c(true, true, false),
            c(true, true, true),
            c(true, false, true),
            material,
        ), // +x
        quad(
            c(false, true, false),
            c(false, false, false),
            c(false, false, true),
            c(false, true, true),
            material,
        ), // -x
        quad(
            c(true, true, false),
            c(false, true, false),
            c(false, true, true),
            c(true, true, true),
            material,
        ), // +y
        quad(
            c(false, false, false),
            c(true, false, false),
            c(true, false, true),
            c(false, false, true),
            material,
        ), // -y
        quad(
            c(false, false, true),
            c(true, false, true),
            c(true, true, true),
            c(false, true, true),
            material,
        ), // +z
        quad(
            c(false, true, false),
            c(true, true, false),
            c(true, false, false),
            c(false, false, false),
            material,
        ), // -z
    ]
}

/// A vertical cylinder of `radius` from z = 0 to `height`, `segments` facets, smooth side normals.
fn cylinder(radius: f64, height: f64, segments: u32, material: usize) -> Primitive {
    let mut p = Primitive {
        material,
        ..Default::default()
    };
    for i in 0..=segments {
        let a = i as f64 / segments as f64 * std::f64::consts::TAU;
        let (s, c) = a.sin_cos();
        for z in [0.0, height] {
            p.positions
                .push([(radius * c) as f32, (radius * s) as f32, z as f32]);
            p.normals.push([c as f32, s as f32, 0.0]);
            p.uvs
                .push([i as f32 / segments as f32, if z == 0.0 { 1.0 } else { 0.0 }]);
        }
    }
    for i in 0..segments {
        let b = 2 * i;
        p.indices
            .extend_from_slice(&[b, b + 2, b + 3, b, b + 3, b + 1]);
    }
    // Top cap.
    let centre = p.positions.len() as u32;
    p.positions.push([0.0, 0.0, height as f32]);
    p.normals.push([0.0, 0.0, 1.0]);
    p.uvs.push([0.5, 0.5]);
    for i in 0..=segments {
        let a = i as f64 / segments as f64 * std::f64::consts::TAU;
        p.positions.push([
            (radius * a.cos()) as f32,
            (radius * a.sin()) as f32,
            height as f32,
        ]);
        p.normals.push([0.0, 0.0, 1.0]);
        p.uvs.push([0.5, 0.5]);
    }
    for i in 0..segments {
        p.indices
            .extend_from_slice(&[centre, centre + 1 + i, centre + 2 + i]);
    }
    p
}

/// The builtin clutter names beside [`BUILTIN_CLUTTER`]: the test site, generated on demand
/// ([`super::site`]; not a committed asset).
pub const BUILTIN_SITE_NAMES: &str = "site, site:N (N = 100000 … 10000000 triangles)";

/// A builtin clutter model by name (see [`BUILTIN_CLUTTER`] and [`BUILTIN_SITE_NAMES`]).
pub fn builtin_clutter(name: &str) -> Option<Scene> {
    if let Some(n) = super::site::builtin_site_triangles(name) {
        return super::site::site(n).ok();
    }
    match name {
        // A 24 m × 4 m building wall, 0.3 m thick, its front face at x = 0 facing +x.
        "wall" => Some(single_object(
            "wall",
            merge(cuboid(
                DVec3::new(-0.3, -12.0, 0.0),
                DVec3::new(0.0, 12.0, 4.0),
                0,
            )),
            vec![material(
                "wall_concrete",
                [0.45, 0.42, 0.38],
                0.55,
                0.0,
                0.9,
            )],
        )),
        // A 3.5 m street-light pole of 6 cm radius.
        "pole" => Some(single_object(
            "pole",
            vec![cylinder(0.06, 3.5, 24, 0)],
            vec![material(
                "pole_galvanised",
                [0.55, 0.56, 0.58],
                0.4,
                0.8,
                0.4,
            )],
        )),
        // A parked box-car: body and cabin, 4.4 m long along local x.
        "boxcar" => {
            let mut prims = cuboid(DVec3::new(-2.2, -0.9, 0.3), DVec3::new(2.2, 0.9, 1.25), 0);
            prims.extend(cuboid(
                DVec3::new(-1.4, -0.85, 1.25),
                DVec3::new(0.9, 0.85, 1.8),
                0,
            ));
            for (x, y) in [(-1.4, -0.8), (-1.4, 0.8), (1.4, -0.8), (1.4, 0.8)] {
                let mut wheel = cuboid(
                    DVec3::new(x - 0.32, y - 0.1, 0.0),
                    DVec3::new(x + 0.32, y + 0.1, 0.62),
                    1,
                );
                prims.append(&mut wheel);
            }
            Some(single_object(
                "boxcar",
                merge(prims),
                vec![
                    material("boxcar_paint", [0.05, 0.12, 0.35], 0.3, 0.6, 0.35),
                    material("boxcar_tyre", [0.02, 0.02, 0.02], 0.03, 0.0, 0.9),
                ],
            ))
        }
        _ => None,
    }
}

/// The committed glTF assets: `(path relative to assets/, GLB bytes)`, targets at the `paper` preset's
/// dimensions. `rigcal assets --out assets` writes them; `tests/assets.rs` checks the committed copies.
pub fn asset_files(
    dims: &crate::scenario::TargetDimensions,
) -> Result<Vec<(String, Vec<u8>)>, super::gltf_io::GltfError> {
    let mut out = vec![
        (
            "targets/target1_triangle.glb".to_string(),
            super::gltf_io::write_glb(&triangle_target(&dims.triangle))?,
        ),
        (
            "targets/target2_v_corner.glb".to_string(),
            super::gltf_io::write_glb(&v_corner_target(&dims.v_corner))?,
        ),
        (
            "targets/target3_chessboard.glb".to_string(),
            super::gltf_io::write_glb(&chessboard_target(&dims.chessboard))?,
        ),
    ];
    for name in BUILTIN_CLUTTER {
        if let Some(scene) = builtin_clutter(name) {
            out.push((
                format!("clutter/{name}.glb"),
                super::gltf_io::write_glb(&scene)?,
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::LoadedScenario;

    fn dims() -> crate::scenario::TargetDimensions {
        LoadedScenario::load("paper").unwrap().scenario.targets
    }

    #[test]
    fn triangle_has_the_configured_base_and_height() {
        let d = dims();
        let s = triangle_target(&d.triangle);
        let tris = s.world_triangles();
        assert_eq!(tris.len(), 1);
        let v = tris[0].vertices;
        assert!((v[1].x - v[0].x - d.triangle.base_m as f32).abs() < 1e-6);
        assert!((v[2].z - d.triangle.height_m as f32).abs() < 1e-6);
        assert!(v.iter().all(|p| p.y == 0.0));
    }

    #[test]
    fn v_faces_meet_at_the_apex_with_the_opening_angle() {
        let d = dims();
        let [a, b] = v_corner_face_directions(&d.v_corner);
        assert!((a.angle_between(b).to_degrees() - d.v_corner.opening_deg).abs() < 1e-9);
        let s = v_corner_target(&d.v_corner);
        // Normals point to the sensor side (+x).
        for n in &s.objects[0].primitives[0].normals {
            assert!(n[0] > 0.5, "{n:?}");
        }
    }

    #[test]
    fn chessboard_squares_tile_the_board() {
        let d = dims();
        let c = &d.chessboard;
        let s = chessboard_target(c);
        let area: f64 = s
            .world_triangles()
            .iter()
            .map(|t| {
                let [a, b, cc] = t.vertices.map(|v| v.as_dvec3());
                (b - a).cross(cc - a).length() / 2.0
            })
            .sum();
        let [w, h] = c.size_m();
        assert!((area - w * h).abs() < 1e-6, "{area} vs {}", w * h);
        let corners = chessboard_inner_corners(c);
        assert_eq!(corners.len(), 35);
        // The centre corner of a 7 × 5 board is the origin; the first is top-left seen from the front.
        assert!(corners[2 * 7 + 3].length() < 1e-12);
        assert!(corners[0].y < 0.0 && corners[0].z > 0.0);
    }

    #[test]
    fn every_builtin_exists() {
        for name in BUILTIN_CLUTTER {
            let s = builtin_clutter(name).unwrap();
            assert!(s.triangle_count() > 0);
        }
        assert!(builtin_clutter("tree").is_none());
    }
}

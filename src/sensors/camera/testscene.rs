//! Hand-built scenes for the camera's tests, goldens, benchmark and corner check: a chessboard made of
//! separate black and white square quads with a white margin (as the scene builder makes it), and a ground
//! quad. Board frame: origin at the board centre, x across the face (to the right for a viewer facing it),
//! y up, z the face normal (towards the viewer).

use glam::{DMat3, DVec3};

use crate::geometry::RigidTransform;
use crate::scenario::{ChessboardTarget, TargetKind};
use crate::scene::{Material, Primitive, Scene, SceneObject, Texture};

/// Linear base colours of the board's squares.
pub const BLACK_LINEAR: f32 = 0.03;
pub const WHITE_LINEAR: f32 = 0.8;

fn material(name: &str, grey: f32, roughness: f32, nir: f32, texture: Option<usize>) -> Material {
    Material {
        name: name.into(),
        base_color: [grey, grey, grey, 1.0],
        metallic: 0.0,
        roughness,
        base_color_texture: texture,
        nir_reflectivity: nir,
        double_sided: true,
    }
}

fn push_quad(prim: &mut Primitive, x0: f64, x1: f64, y0: f64, y1: f64) {
    let base = prim.positions.len() as u32;
    for (x, y) in [(x0, y0), (x1, y0), (x1, y1), (x0, y1)] {
        prim.positions.push([x as f32, y as f32, 0.0]);
        prim.normals.push([0.0, 0.0, 1.0]);
        prim.uvs.push([0.0, 0.0]);
    }
    prim.indices
        .extend([base, base + 1, base + 2, base, base + 2, base + 3]);
}

/// `vehicle_from_board` for a board whose centre is at `centre` and whose face normal points along the
/// heading `facing_yaw` (radians, vehicle frame; π faces a viewer further back along −x).
pub fn vehicle_from_board(centre: DVec3, facing_yaw: f64) -> RigidTransform {
    let n = DVec3::new(facing_yaw.cos(), facing_yaw.sin(), 0.0);
    let x = DVec3::Z.cross(n);
    RigidTransform::new(DMat3::from_cols(x, DVec3::Z, n), centre)
}

/// A board facing the viewer at `eye` from `centre`, turned by `slant` (radians) about its vertical axis.
pub fn board_facing(eye: DVec3, centre: DVec3, slant: f64) -> RigidTransform {
    let to_eye = eye - centre;
    vehicle_from_board(centre, to_eye.y.atan2(to_eye.x) + slant)
}

/// Inner corners in the board frame, row-major: top row first, left to right (board +x).
pub fn inner_corners_in_board(board: &ChessboardTarget) -> Vec<DVec3> {
    let [cols, rows] = board.inner_corners;
    let s = board.square_m;
    let mut out = Vec::with_capacity((cols * rows) as usize);
    for j in 0..rows {
        for i in 0..cols {
            let x = (i as f64 - (cols - 1) as f64 / 2.0) * s;
            let y = ((rows - 1) as f64 / 2.0 - j as f64) * s;
            out.push(DVec3::new(x, y, 0.0));
        }
    }
    out
}

/// Inner corners of a placed board in the vehicle frame, row-major.
pub fn inner_corners_in_vehicle(
    board: &ChessboardTarget,
    vehicle_from_board: &RigidTransform,
) -> Vec<DVec3> {
    inner_corners_in_board(board)
        .into_iter()
        .map(|p| *vehicle_from_board * p)
        .collect()
}

/// Appends a chessboard object (black and white squares as separate quads, the margin as four white strips).
pub fn add_chessboard(
    scene: &mut Scene,
    board: &ChessboardTarget,
    vehicle_from_board: RigidTransform,
    target_id: u32,
) {
    let m0 = scene.materials.len();
    scene.materials.push(material(
        "board_black",
        BLACK_LINEAR,
        0.8,
        board.nir_reflectivity_black as f32,
        None,
    ));
    scene.materials.push(material(
        "board_white",
        WHITE_LINEAR,
        0.8,
        board.nir_reflectivity_white as f32,
        None,
    ));
    let [cols, rows] = board.inner_corners;
    let s = board.square_m;
    let (w, h) = ((cols + 1) as f64 * s, (rows + 1) as f64 * s);
    let mut black = Primitive {
        material: m0,
        ..Default::default()
    };
    let mut white = Primitive {
        material: m0 + 1,
        ..Default::default()
    };
    for b in 0..=rows {
        for a in 0..=cols {
            let x0 = -w / 2.0 + a as f64 * s;
            let y1 = h / 2.0 - b as f64 * s;
            let prim = if (a + b) % 2 == 0 {
                &mut black
            } else {
                &mut white
            };
            push_quad(prim, x0, x0 + s, y1 - s, y1);
        }
    }
    let m = board.margin_m;
    if m > 0.0 {
        push_quad(&mut white, -w / 2.0 - m, w / 2.0 + m, h / 2.0, h / 2.0 + m);
        push_quad(
            &mut white,
            -w / 2.0 - m,
            w / 2.0 + m,
            -h / 2.0 - m,
            -h / 2.0,
        );
        push_quad(&mut white, -w / 2.0 - m, -w / 2.0, -h / 2.0, h / 2.0);
        push_quad(&mut white, w / 2.0, w / 2.0 + m, -h / 2.0, h / 2.0);
    }
    scene.objects.push(SceneObject {
        name: format!("chessboard_{target_id}"),
        target_id,
        target_kind: Some(TargetKind::Chessboard),
        vehicle_from_object: vehicle_from_board,
        primitives: vec![black, white],
    });
}

/// Appends a square ground quad `z = height` of side `extent`, optionally with a checker texture of
/// `texture_cells` cells (to exercise base-colour textures), tiled every `tile_m` metres.
pub fn add_ground(
    scene: &mut Scene,
    height: f64,
    extent: f64,
    grey: f32,
    texture_cells: Option<u32>,
    tile_m: f64,
) {
    let tex = texture_cells.map(|cells| {
        let size = cells * 8;
        let mut rgba = Vec::with_capacity((size * size * 4) as usize);
        for y in 0..size {
            for x in 0..size {
                let v = if ((x / 8) + (y / 8)) % 2 == 0 {
                    255
                } else {
                    170
                };
                rgba.extend([v, v, v, 255]);
            }
        }
        scene.textures.push(Texture {
            name: "ground_checker".into(),
            width: size,
            height: size,
            rgba8: rgba,
        });
        scene.textures.len() - 1
    });
    scene
        .materials
        .push(material("ground", grey, 0.9, 0.25, tex));
    let mut prim = Primitive {
        material: scene.materials.len() - 1,
        ..Default::default()
    };
    let e = extent / 2.0;
    let uv_scale = extent / tile_m.max(1e-3);
    for (x, y, u, v) in [
        (-e, -e, 0.0, 0.0),
        (e, -e, 1.0, 0.0),
        (e, e, 1.0, 1.0),
        (-e, e, 0.0, 1.0),
    ] {
        prim.positions.push([x as f32, y as f32, height as f32]);
        prim.normals.push([0.0, 0.0, 1.0]);
        prim.uvs
            .push([(u * uv_scale) as f32, (v * uv_scale) as f32]);
    }
    prim.indices.extend([0, 1, 2, 0, 2, 3]);
    scene.objects.push(SceneObject {
        name: "ground".into(),
        target_id: 0,
        target_kind: None,
        vehicle_from_object: RigidTransform::IDENTITY,
        primitives: vec![prim],
    });
}

/// A vertical post (a box) under the board so that it casts a shadow and occludes the ground.
pub fn add_box(scene: &mut Scene, centre: DVec3, half: DVec3, grey: f32, target_id: u32) {
    scene.materials.push(material("box", grey, 0.6, 0.5, None));
    let mut prim = Primitive {
        material: scene.materials.len() - 1,
        ..Default::default()
    };
    let faces = [
        (DVec3::X, DVec3::Y, DVec3::Z),
        (-DVec3::X, DVec3::Z, DVec3::Y),
        (DVec3::Y, DVec3::Z, DVec3::X),
        (-DVec3::Y, DVec3::X, DVec3::Z),
        (DVec3::Z, DVec3::X, DVec3::Y),
        (-DVec3::Z, DVec3::Y, DVec3::X),
    ];
    for (n, a, b) in faces {
        let base = prim.positions.len() as u32;
        let c = n * half;
        let (a, b) = (a * half, b * half);
        for (sa, sb) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let p = c + a * sa + b * sb;
            prim.positions.push([p.x as f32, p.y as f32, p.z as f32]);
            prim.normals.push([n.x as f32, n.y as f32, n.z as f32]);
            prim.uvs.push([0.0, 0.0]);
        }
        prim.indices
            .extend([base, base + 1, base + 2, base, base + 2, base + 3]);
    }
    scene.objects.push(SceneObject {
        name: format!("box_{target_id}"),
        target_id,
        target_kind: None,
        vehicle_from_object: RigidTransform::new(DMat3::IDENTITY, centre),
        primitives: vec![prim],
    });
}

/// The `paper` preset's chessboard (7 × 5 inner corners, 0.1 m squares, 0.05 m margin).
pub fn paper_board() -> ChessboardTarget {
    ChessboardTarget {
        inner_corners: [7, 5],
        square_m: 0.1,
        margin_m: 0.05,
        centre_height_m: 1.025,
        nir_reflectivity_white: 0.8,
        nir_reflectivity_black: 0.06,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn board_frame_is_right_handed_and_faces_the_viewer() {
        let eye = DVec3::new(1.9, 0.0, 1.55);
        let centre = DVec3::new(7.0, 0.5, 1.025);
        let t = board_facing(eye, centre, 0.0);
        assert!((t.rotation.determinant() - 1.0).abs() < 1e-12);
        let normal = t.rotation * DVec3::Z;
        assert!(normal.dot((eye - centre).normalize()) > 0.99);
        // Board +x is to the viewer's right (vehicle −y when looking along +x).
        assert!((t.rotation * DVec3::X).y < -0.9);
        let corners = inner_corners_in_vehicle(&paper_board(), &t);
        assert_eq!(corners.len(), 35);
        assert!(corners[0].z > corners[34].z, "row-major from the top");
    }
}

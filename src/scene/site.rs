//! The test site: a parking lot at the size of a real one, for scenes of 10⁵–10⁷ triangles.
//!
//! [`site`] builds, deterministically from the triangle count alone, a yard around the `paper` preset's
//! placements (the site frame is the vehicle frame of a vehicle standing at its origin; x forward, y left,
//! z up, metres, the ground at z = 0):
//! * **parked cars** in three rows — ahead across x ≈ 22–27 m (behind every target: the boards stand in front
//!   of cars), left along y ≈ 13–17 m and right along y ≈ −13…−18 m — each a smooth body, a glasshouse and
//!   four tyres, tessellated to [`CAR_MIN_TRIANGLES`]–[`CAR_MAX_TRIANGLES`] triangles; the slots nearest the
//!   targets fill first;
//! * **kerbs** along each row, **lamp posts** (8 m, arm and head) along the kerbs, a **building façade** at
//!   x = 34 m with three storeys of framed windows, and a slatted **fence** around the lot at x = −20 m and
//!   y = ±24 m.
//!
//! Every material carries its NIR reflectivity (glTF `extras.nir_reflectivity`): car paints 0.08–0.70, glass
//! 0.05, tyres 0.03, concrete 0.45, brick 0.35, aluminium 0.50, galvanised steel 0.40.
//!
//! The cars take what the fixed parts leave of the requested total: as many cars as hold at least
//! [`CAR_MIN_TRIANGLES`] each (one at least, every slot at most), so the total lands within 1 % of the request.
//! `rigcal assets site --triangles N --out FILE.glb` writes it as glTF (y-up, metres); the clutter model
//! `builtin:site` (or `builtin:site:N`) places it in a scenario, as the `paper-site` preset does.

use glam::{DVec2, DVec3};
use thiserror::Error;

use super::{Material, Primitive, Scene, SceneObject};
use crate::geometry::RigidTransform;

/// The triangles of `builtin:site` (and of `rigcal assets site` without `--triangles`).
pub const SITE_DEFAULT_TRIANGLES: usize = 1_000_000;
/// The range of site sizes [`site`] builds.
pub const SITE_MIN_TRIANGLES: usize = 100_000;
pub const SITE_MAX_TRIANGLES: usize = 10_000_000;
/// Triangles of one parked car, at least and at most.
pub const CAR_MIN_TRIANGLES: usize = 50_000;
pub const CAR_MAX_TRIANGLES: usize = 500_000;

/// Front face of the building façade (site x, metres), its height and its half-length along y.
const FACADE_X_M: f64 = 34.0;
const FACADE_HEIGHT_M: f64 = 9.0;
const FACADE_HALF_LENGTH_M: f64 = 28.0;
/// The fence: behind the vehicle at x = −20 m and along y = ±24 m, 2 m high.
const FENCE_BACK_X_M: f64 = -20.0;
const FENCE_SIDE_Y_M: f64 = 24.0;
const FENCE_HEIGHT_M: f64 = 2.0;
/// Parking slot pitch (metres between neighbouring cars of a row).
const SLOT_PITCH_M: f64 = 2.6;

#[derive(Debug, Error, PartialEq)]
pub enum SiteError {
    #[error("a site of {0} triangles: choose {SITE_MIN_TRIANGLES} … {SITE_MAX_TRIANGLES}")]
    TriangleCount(usize),
}

/// The site's materials, in [`Scene::materials`] order.
const MATERIALS: &[(&str, [f32; 3], f64, f32, f32)] = &[
    // name, linear base colour, NIR reflectivity, metallic, roughness
    ("paint_white", [0.80, 0.80, 0.78], 0.70, 0.3, 0.35),
    ("paint_silver", [0.55, 0.56, 0.58], 0.55, 0.8, 0.30),
    ("paint_black", [0.02, 0.02, 0.02], 0.08, 0.3, 0.30),
    ("paint_red", [0.45, 0.03, 0.02], 0.35, 0.3, 0.35),
    ("paint_blue", [0.04, 0.10, 0.35], 0.25, 0.3, 0.35),
    ("car_glass", [0.02, 0.025, 0.03], 0.05, 0.0, 0.05),
    ("tyre_rubber", [0.02, 0.02, 0.02], 0.03, 0.0, 0.90),
    ("kerb_concrete", [0.50, 0.48, 0.44], 0.45, 0.0, 0.90),
    ("facade_brick", [0.35, 0.16, 0.10], 0.35, 0.0, 0.85),
    ("window_glass", [0.03, 0.04, 0.05], 0.06, 0.0, 0.05),
    ("window_aluminium", [0.60, 0.61, 0.62], 0.50, 0.9, 0.40),
    ("galvanised_steel", [0.55, 0.56, 0.58], 0.40, 0.8, 0.40),
];
const PAINTS: usize = 5;
const CAR_GLASS: usize = 5;
const TYRE: usize = 6;
const CONCRETE: usize = 7;
const BRICK: usize = 8;
const WINDOW_GLASS: usize = 9;
const ALUMINIUM: usize = 10;
const STEEL: usize = 11;

fn materials() -> Vec<Material> {
    MATERIALS
        .iter()
        .map(|&(name, rgb, nir, metallic, roughness)| {
            super::models::material(name, rgb, nir, metallic, roughness)
        })
        .collect()
}

/// A parking slot: the car's centre on the ground and its heading (its long axis).
#[derive(Debug, Clone, Copy)]
struct Slot {
    centre: DVec2,
    yaw_deg: f64,
}

/// Every slot of the lot, nearest the targets (around (12, 0)) first.
fn slots() -> Vec<Slot> {
    let mut out = Vec::new();
    // Ahead: 9 cars nose to the building, long axis along x.
    for k in 0..9 {
        out.push(Slot {
            centre: DVec2::new(24.5, -10.4 + SLOT_PITCH_M * k as f64),
            yaw_deg: 0.0,
        });
    }
    // Left and right rows: 14 cars each, long axis along y.
    for k in 0..14 {
        let x = -5.0 + SLOT_PITCH_M * k as f64;
        out.push(Slot {
            centre: DVec2::new(x, 15.0),
            yaw_deg: 90.0,
        });
        out.push(Slot {
            centre: DVec2::new(x, -15.5),
            yaw_deg: -90.0,
        });
    }
    let focus = DVec2::new(12.0, 0.0);
    // Stable sort: ties keep the order above.
    out.sort_by(|a, b| {
        a.centre
            .distance(focus)
            .total_cmp(&b.centre.distance(focus))
    });
    out
}

/// The site's footprints in its own frame, as axis-aligned rectangles `(lo, hi)` on the ground: every car
/// slot (occupied or not), kerb, lamp post, the façade and the fence (for the placement rules' occlusion
/// check, `scenario::rigs`).
pub fn site_footprints() -> Vec<(DVec2, DVec2)> {
    let mut out: Vec<(DVec2, DVec2)> = slots()
        .iter()
        .map(|s| {
            let half = if s.yaw_deg == 0.0 {
                DVec2::new(2.45, 0.98)
            } else {
                DVec2::new(0.98, 2.45)
            };
            (s.centre - half, s.centre + half)
        })
        .collect();
    for k in kerbs() {
        out.push((k.0.truncate(), k.1.truncate()));
    }
    for p in lamp_posts() {
        out.push((p - DVec2::splat(0.1), p + DVec2::splat(0.1)));
    }
    out.push((
        DVec2::new(FACADE_X_M - 0.1, -FACADE_HALF_LENGTH_M),
        DVec2::new(FACADE_X_M + 0.4, FACADE_HALF_LENGTH_M),
    ));
    for (a, b) in fence_lines() {
        out.push((a.min(b) - DVec2::splat(0.05), a.max(b) + DVec2::splat(0.05)));
    }
    out
}

/// The kerbs: 0.2 m wide, 0.15 m high boxes along the aisle side of each row.
fn kerbs() -> Vec<(DVec3, DVec3)> {
    vec![
        (DVec3::new(21.6, -12.0, 0.0), DVec3::new(21.8, 12.0, 0.15)),
        (DVec3::new(-7.0, 12.3, 0.0), DVec3::new(30.0, 12.5, 0.15)),
        (DVec3::new(-7.0, -12.8, 0.0), DVec3::new(30.0, -12.6, 0.15)),
    ]
}

/// Lamp posts on the kerbs (site x, y).
fn lamp_posts() -> Vec<DVec2> {
    let mut v = Vec::new();
    for x in [0.0, 12.0, 24.0] {
        v.push(DVec2::new(x, 12.4));
        v.push(DVec2::new(x, -12.7));
    }
    v.push(DVec2::new(21.7, 7.5));
    v.push(DVec2::new(21.7, -7.5));
    v
}

/// The fence's runs, from post to post.
fn fence_lines() -> Vec<(DVec2, DVec2)> {
    let (x0, x1, y) = (FENCE_BACK_X_M, FACADE_X_M, FENCE_SIDE_Y_M);
    vec![
        (DVec2::new(x0, -y), DVec2::new(x0, y)),
        (DVec2::new(x0, y), DVec2::new(x1, y)),
        (DVec2::new(x0, -y), DVec2::new(x1, -y)),
    ]
}

/// A builder of one primitive, with helpers for boxes and the lat-long superellipsoid.
struct Mesh {
    prim: Primitive,
}

impl Mesh {
    fn new(material: usize) -> Self {
        Self {
            prim: Primitive {
                material,
                ..Default::default()
            },
        }
    }

    /// A planar quad `a b c d`, counter-clockwise seen from the side its normal points to.
    fn quad(&mut self, a: DVec3, b: DVec3, c: DVec3, d: DVec3) {
        let n = (b - a).cross(d - a).normalize_or_zero();
        let base = self.prim.positions.len() as u32;
        for (v, uv) in [
            (a, [0.0, 1.0]),
            (b, [1.0, 1.0]),
            (c, [1.0, 0.0]),
            (d, [0.0, 0.0]),
        ] {
            self.prim.positions.push(v.as_vec3().to_array());
            self.prim.normals.push(n.as_vec3().to_array());
            self.prim.uvs.push(uv);
        }
        self.prim
            .indices
            .extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
    }

    /// An axis-aligned box from `lo` to `hi`, outward normals, 12 triangles.
    fn cuboid(&mut self, lo: DVec3, hi: DVec3) {
        let c = |x: bool, y: bool, z: bool| {
            DVec3::new(
                if x { hi.x } else { lo.x },
                if y { hi.y } else { lo.y },
                if z { hi.z } else { lo.z },
            )
        };
        let (f, t) = (false, true);
        self.quad(c(t, f, f), c(t, t, f), c(t, t, t), c(t, f, t)); // +x
        self.quad(c(f, t, f), c(f, f, f), c(f, f, t), c(f, t, t)); // -x
        self.quad(c(t, t, f), c(f, t, f), c(f, t, t), c(t, t, t)); // +y
        self.quad(c(f, f, f), c(t, f, f), c(t, f, t), c(f, f, t)); // -y
        self.quad(c(f, f, t), c(t, f, t), c(t, t, t), c(f, t, t)); // +z
        self.quad(c(f, t, f), c(t, t, f), c(t, f, f), c(f, f, f)); // -z
    }

    /// A superellipsoid `|x/a|^(2/e2)…` around `centre` with semi-axes `radii`, exponents `e1` (along the
    /// polar axis) and `e2` (around it), on a lat-long grid of `nu` rings × `nv` segments
    /// (`2·nv·(nu − 1)` triangles, none degenerate). The polar axis is z, or y with `polar_y` (a tyre).
    /// Smooth normals: face normals accumulated per vertex, welded across the seam and at the poles.
    #[allow(clippy::too_many_arguments)]
    fn superellipsoid(
        &mut self,
        centre: DVec3,
        radii: DVec3,
        e1: f64,
        e2: f64,
        nu: u32,
        nv: u32,
        polar_y: bool,
    ) {
        let sp = |x: f64, e: f64| x.signum() * x.abs().powf(e);
        let base = self.prim.positions.len() as u32;
        let idx = |i: u32, j: u32| base + i * (nv + 1) + j;
        let mut pos = Vec::with_capacity(((nu + 1) * (nv + 1)) as usize);
        for i in 0..=nu {
            let u =
                -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * f64::from(i) / f64::from(nu);
            let (su, cu) = u.sin_cos();
            // The poles exactly on the axis.
            let (su, cu) = if i == 0 {
                (-1.0, 0.0)
            } else if i == nu {
                (1.0, 0.0)
            } else {
                (su, cu)
            };
            for j in 0..=nv {
                let v = std::f64::consts::TAU * f64::from(j % nv) / f64::from(nv);
                let (sv, cv) = v.sin_cos();
                let local = DVec3::new(
                    radii.x * sp(cu, e1) * sp(cv, e2),
                    radii.y * sp(cu, e1) * sp(sv, e2),
                    radii.z * sp(su, e1),
                );
                // Polar axis y: Rx(+90°), (x, y, z) → (x, −z, y), a proper rotation (winding kept).
                let p = if polar_y {
                    DVec3::new(local.x, -local.z, local.y)
                } else {
                    local
                };
                pos.push(centre + p);
                self.prim
                    .uvs
                    .push([j as f32 / nv as f32, 1.0 - i as f32 / nu as f32]);
            }
        }
        let mut normals = vec![DVec3::ZERO; pos.len()];
        let first = self.prim.indices.len();
        for i in 0..nu {
            for j in 0..nv {
                let (a, b, c, d) = (idx(i, j), idx(i, j + 1), idx(i + 1, j + 1), idx(i + 1, j));
                if i != 0 {
                    self.prim.indices.extend_from_slice(&[a, b, c]);
                }
                if i != nu - 1 {
                    self.prim.indices.extend_from_slice(&[a, c, d]);
                }
            }
        }
        for t in self.prim.indices[first..].chunks_exact(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|k| (k - base) as usize);
            let n = (pos[b] - pos[a]).cross(pos[c] - pos[a]);
            for k in [a, b, c] {
                normals[k] += n;
            }
        }
        let row = (nv + 1) as usize;
        for i in 0..=nu as usize {
            let s = normals[i * row] + normals[i * row + nv as usize];
            normals[i * row] = s;
            normals[i * row + nv as usize] = s;
        }
        for i in [0, nu as usize] {
            let s: DVec3 = normals[i * row..(i + 1) * row].iter().sum();
            normals[i * row..(i + 1) * row].fill(s);
        }
        for (p, n) in pos.iter().zip(&normals) {
            self.prim.positions.push(p.as_vec3().to_array());
            self.prim
                .normals
                .push(n.normalize_or(DVec3::Z).as_vec3().to_array());
        }
    }

    fn triangles(&self) -> usize {
        self.prim.indices.len() / 3
    }
}

/// A lat-long grid of about `triangles` triangles: `(nu, nv)` with `nv ≈ 2·nu`.
fn grid_for(triangles: usize) -> (u32, u32) {
    let nu = ((triangles as f64 / 4.0).sqrt().round() as u32).max(4);
    let nv = ((triangles as f64 / (2.0 * f64::from(nu - 1))).round() as u32).max(8);
    (nu, nv)
}

/// One parked car of about `triangles` triangles, local frame (long axis x, front +x, on the ground),
/// its dimensions and paint drawn from `variant`.
fn car(triangles: usize, variant: u64) -> (Vec<Primitive>, usize) {
    let r = |k: u64| (crate::seeds::mix64(variant ^ (k << 56)) >> 11) as f64 / (1u64 << 53) as f64;
    let length = 4.0 + 0.8 * r(1);
    let width = 1.72 + 0.18 * r(2);
    let paint = (crate::seeds::mix64(variant) % PAINTS as u64) as usize;
    let wheel_r = 0.31 + 0.03 * r(3);
    let mut body = Mesh::new(paint);
    let (nu, nv) = grid_for(triangles * 55 / 100);
    body.superellipsoid(
        DVec3::new(0.0, 0.0, 0.78),
        DVec3::new(length / 2.0, width / 2.0, 0.45),
        0.35,
        0.25,
        nu,
        nv,
        false,
    );
    let mut glass = Mesh::new(CAR_GLASS);
    let (nu, nv) = grid_for(triangles * 25 / 100);
    glass.superellipsoid(
        DVec3::new(-0.05 * length, 0.0, 1.2),
        DVec3::new(0.27 * length, 0.45 * width, 0.42 + 0.05 * r(4)),
        0.5,
        0.4,
        nu,
        nv,
        false,
    );
    let mut tyres = Mesh::new(TYRE);
    let (nu, nv) = grid_for(triangles * 5 / 100);
    let ax = length / 2.0 - 0.78;
    let ay = width / 2.0 - 0.13;
    for (x, y) in [(ax, ay), (ax, -ay), (-ax, ay), (-ax, -ay)] {
        tyres.superellipsoid(
            DVec3::new(x, y, wheel_r),
            DVec3::new(wheel_r, wheel_r, 0.11),
            0.15,
            1.0,
            nu,
            nv,
            true,
        );
    }
    let n = body.triangles() + glass.triangles() + tyres.triangles();
    (vec![body.prim, glass.prim, tyres.prim], n)
}

/// The façade at x = [`FACADE_X_M`] facing −x: a brick wall, three storeys of framed windows.
fn facade() -> Vec<Primitive> {
    let mut wall = Mesh::new(BRICK);
    wall.cuboid(
        DVec3::new(FACADE_X_M, -FACADE_HALF_LENGTH_M, 0.0),
        DVec3::new(FACADE_X_M + 0.4, FACADE_HALF_LENGTH_M, FACADE_HEIGHT_M),
    );
    let mut glass = Mesh::new(WINDOW_GLASS);
    let mut frames = Mesh::new(ALUMINIUM);
    let x = FACADE_X_M - 0.01;
    let (w, h, f) = (1.4, 1.6, 0.06);
    for storey in 0..3 {
        let z0 = 1.0 + 3.0 * f64::from(storey);
        for k in 0..18 {
            let yc = -25.5 + 3.0 * f64::from(k);
            let (y0, y1, z1) = (yc - w / 2.0, yc + w / 2.0, z0 + h);
            // Facing −x: seen from −x, +y is to the left; (y1, z0) → (y0, z0) → (y0, z1) → (y1, z1) is CCW.
            glass.quad(
                DVec3::new(x, y1, z0),
                DVec3::new(x, y0, z0),
                DVec3::new(x, y0, z1),
                DVec3::new(x, y1, z1),
            );
            let xf = (FACADE_X_M - f, FACADE_X_M);
            frames.cuboid(
                DVec3::new(xf.0, y0 - f, z0 - f),
                DVec3::new(xf.1, y1 + f, z0),
            );
            frames.cuboid(
                DVec3::new(xf.0, y0 - f, z1),
                DVec3::new(xf.1, y1 + f, z1 + f),
            );
            frames.cuboid(DVec3::new(xf.0, y0 - f, z0), DVec3::new(xf.1, y0, z1));
            frames.cuboid(DVec3::new(xf.0, y1, z0), DVec3::new(xf.1, y1 + f, z1));
        }
    }
    vec![wall.prim, glass.prim, frames.prim]
}

/// A vertical cylinder of `radius` from `base` up `height`, `segments` facets, side and top cap.
fn post(m: &mut Mesh, base: DVec3, radius: f64, height: f64, segments: u32) {
    for i in 0..segments {
        let a0 = std::f64::consts::TAU * f64::from(i) / f64::from(segments);
        let a1 = std::f64::consts::TAU * f64::from(i + 1) / f64::from(segments);
        let p = |a: f64, z: f64| base + DVec3::new(radius * a.cos(), radius * a.sin(), z);
        m.quad(p(a0, 0.0), p(a1, 0.0), p(a1, height), p(a0, height));
        let top = m.prim.positions.len() as u32;
        for v in [base + DVec3::Z * height, p(a0, height), p(a1, height)] {
            m.prim.positions.push(v.as_vec3().to_array());
            m.prim.normals.push([0.0, 0.0, 1.0]);
            m.prim.uvs.push([0.5, 0.5]);
        }
        m.prim.indices.extend_from_slice(&[top, top + 1, top + 2]);
    }
}

/// Kerbs, lamp posts and the fence.
fn street_furniture() -> Vec<Primitive> {
    let mut kerb = Mesh::new(CONCRETE);
    for (lo, hi) in kerbs() {
        kerb.cuboid(lo, hi);
    }
    let mut steel = Mesh::new(STEEL);
    for p in lamp_posts() {
        let base = DVec3::new(p.x, p.y, 0.0);
        post(&mut steel, base, 0.09, 8.0, 16);
        // The arm reaches over the aisle (towards the site's centre line), the head at its end.
        let dir = if p.y.abs() < 10.0 {
            DVec3::new(-1.0, 0.0, 0.0)
        } else {
            DVec3::new(0.0, -p.y.signum(), 0.0)
        };
        let tip = base + dir * 1.5 + DVec3::Z * 7.9;
        let root = base + DVec3::Z * 7.9;
        steel.cuboid(
            root.min(tip) - DVec3::splat(0.04),
            root.max(tip) + DVec3::splat(0.04),
        );
        steel.cuboid(
            tip - DVec3::new(0.3, 0.3, 0.15),
            tip + DVec3::new(0.3, 0.3, 0.0),
        );
    }
    for (a, b) in fence_lines() {
        let len = a.distance(b);
        let along = (b - a) / len;
        let posts = (len / 2.5).round() as u32;
        for k in 0..=posts {
            let p = a + along * (len * f64::from(k) / f64::from(posts));
            post(
                &mut steel,
                DVec3::new(p.x, p.y, 0.0),
                0.04,
                FENCE_HEIGHT_M,
                12,
            );
        }
        for z in [0.1, FENCE_HEIGHT_M - 0.1] {
            let (lo, hi) = (a.min(b), a.max(b));
            steel.cuboid(
                DVec3::new(lo.x - 0.02, lo.y - 0.02, z - 0.02),
                DVec3::new(hi.x + 0.02, hi.y + 0.02, z + 0.02),
            );
        }
        let slats = (len / 0.12).floor() as u32;
        for k in 1..slats {
            let p = a + along * (0.12 * f64::from(k));
            steel.cuboid(
                DVec3::new(p.x - 0.01, p.y - 0.01, 0.05),
                DVec3::new(p.x + 0.01, p.y + 0.01, FENCE_HEIGHT_M - 0.05),
            );
        }
    }
    vec![kerb.prim, steel.prim]
}

/// The test site of about `triangles` triangles (within 1 %), in its own frame (module docs).
pub fn site(triangles: usize) -> Result<Scene, SiteError> {
    if !(SITE_MIN_TRIANGLES..=SITE_MAX_TRIANGLES).contains(&triangles) {
        return Err(SiteError::TriangleCount(triangles));
    }
    let object = |name: String, primitives: Vec<Primitive>, pose: RigidTransform| SceneObject {
        name,
        target_id: 0,
        target_kind: None,
        vehicle_from_object: pose,
        primitives,
    };
    let mut objects = vec![
        object("facade".into(), facade(), RigidTransform::IDENTITY),
        object(
            "kerbs_lamps_fence".into(),
            street_furniture(),
            RigidTransform::IDENTITY,
        ),
    ];
    let fixed: usize = objects
        .iter()
        .flat_map(|o| &o.primitives)
        .map(|p| p.indices.len() / 3)
        .sum();
    let budget = triangles.saturating_sub(fixed);
    let slots = slots();
    let cars = (budget / CAR_MIN_TRIANGLES).clamp(1, slots.len());
    let per_car = (budget / cars).clamp(CAR_MIN_TRIANGLES, CAR_MAX_TRIANGLES);
    for (k, slot) in slots.iter().take(cars).enumerate() {
        let (prims, _) = car(per_car, k as u64);
        let pose = RigidTransform::from_rpy(
            DVec3::new(slot.centre.x, slot.centre.y, 0.0),
            0.0,
            0.0,
            slot.yaw_deg.to_radians(),
        );
        objects.push(object(format!("car_{k:02}"), prims, pose));
    }
    Ok(Scene {
        objects,
        materials: materials(),
        textures: Vec::new(),
    })
}

/// The triangles of `builtin:site` / `builtin:site:N` (`None` for another name or an unreadable count).
pub fn builtin_site_triangles(name: &str) -> Option<usize> {
    match name.strip_prefix("site")? {
        "" => Some(SITE_DEFAULT_TRIANGLES),
        rest => rest.strip_prefix(':')?.parse().ok(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::gltf_io;

    #[test]
    fn the_site_has_the_requested_triangles_and_cars_of_the_allowed_size() {
        for n in [SITE_MIN_TRIANGLES, 1_000_000] {
            let s = site(n).unwrap();
            let total = s.triangle_count();
            assert!(
                (total as f64 - n as f64).abs() <= 0.01 * n as f64,
                "{total} for {n}"
            );
            let cars: Vec<usize> = s
                .objects
                .iter()
                .filter(|o| o.name.starts_with("car_"))
                .map(|o| o.primitives.iter().map(|p| p.indices.len() / 3).sum())
                .collect();
            assert!(!cars.is_empty());
            for c in &cars {
                assert!(
                    (CAR_MIN_TRIANGLES * 99 / 100..=CAR_MAX_TRIANGLES).contains(c),
                    "a car of {c} triangles"
                );
            }
            if n == 1_000_000 {
                assert!(cars.len() >= 15, "{} cars", cars.len());
            }
            // Every index in range, every normal unit length, every material's NIR reflectivity set.
            for p in s.objects.iter().flat_map(|o| &o.primitives) {
                assert!(p.indices.iter().all(|&i| (i as usize) < p.positions.len()));
                assert_eq!(p.normals.len(), p.positions.len());
                assert!(p
                    .normals
                    .iter()
                    .all(|n| (glam::Vec3::from(*n).length() - 1.0).abs() < 1e-3));
            }
            assert!(s
                .materials
                .iter()
                .all(|m| m.nir_reflectivity > 0.0 && m.nir_reflectivity < 1.0));
        }
        assert_eq!(site(99_999), Err(SiteError::TriangleCount(99_999)));
        assert_eq!(
            site(SITE_MAX_TRIANGLES + 1),
            Err(SiteError::TriangleCount(SITE_MAX_TRIANGLES + 1))
        );
    }

    #[test]
    fn the_site_is_deterministic_and_round_trips_through_gltf() {
        let a = gltf_io::write_glb(&site(SITE_MIN_TRIANGLES).unwrap()).unwrap();
        let b = gltf_io::write_glb(&site(SITE_MIN_TRIANGLES).unwrap()).unwrap();
        assert!(a == b, "two builds differ");
        let back = gltf_io::read_glb(&a, "site.glb").unwrap();
        let orig = site(SITE_MIN_TRIANGLES).unwrap();
        assert_eq!(back.triangle_count(), orig.triangle_count());
        // The same world triangles (vehicle frame, z up) after the y-up round trip.
        let (wa, wb) = (orig.world_triangles(), back.world_triangles());
        for (x, y) in wa.iter().zip(&wb).step_by(997) {
            for k in 0..3 {
                assert!(x.vertices[k].abs_diff_eq(y.vertices[k], 1e-4));
            }
        }
        // Nothing below the ground or above the façade.
        let zs = wa.iter().flat_map(|t| t.vertices.map(|v| v.z));
        let (lo, hi) = zs.fold((f32::MAX, f32::MIN), |(l, h), z| (l.min(z), h.max(z)));
        assert!(
            lo >= -1e-4 && hi <= FACADE_HEIGHT_M as f32 + 1e-4,
            "{lo} … {hi}"
        );
    }

    #[test]
    fn cars_are_closed_outward_facing_surfaces_on_the_ground() {
        let (prims, n) = car(CAR_MIN_TRIANGLES, 3);
        assert!((n as f64 - CAR_MIN_TRIANGLES as f64).abs() < 0.01 * CAR_MIN_TRIANGLES as f64);
        let body = &prims[0];
        // Outward: the signed volume of the body (divergence theorem) is positive and near a box's.
        let p = |i: u32| glam::Vec3::from(body.positions[i as usize]).as_dvec3();
        let vol: f64 = body
            .indices
            .chunks_exact(3)
            .map(|t| p(t[0]).dot(p(t[1]).cross(p(t[2]))) / 6.0)
            .sum();
        assert!(vol > 2.0 && vol < 4.8 * 1.9 * 0.9, "volume {vol}");
        // The tyres touch the ground.
        let lowest = prims[2]
            .positions
            .iter()
            .map(|v| v[2])
            .fold(f32::MAX, f32::min);
        assert!(lowest.abs() < 1e-3, "{lowest}");
    }

    #[test]
    fn builtin_names_parse() {
        assert_eq!(builtin_site_triangles("site"), Some(SITE_DEFAULT_TRIANGLES));
        assert_eq!(builtin_site_triangles("site:250000"), Some(250_000));
        assert_eq!(builtin_site_triangles("site:x"), None);
        assert_eq!(builtin_site_triangles("sites"), None);
        assert_eq!(builtin_site_triangles("wall"), None);
    }
}

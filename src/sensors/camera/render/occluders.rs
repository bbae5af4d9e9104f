//! The near field's occluders, drawn exactly (docs/camera.md, "Light transport").
//!
//! Each small shadow-casting object (the targets, the clutter: at most [`MAX_OBJECT_TRIANGLES`] triangles)
//! becomes a few convex planar polygons — one per connected flat face whose triangles tile its convex hull,
//! otherwise one per triangle — cut into pieces no wider than [`PIECE_SIZE_M`] so that far pieces can be
//! skipped one by one. [`super::near_field`] then adds to the GPU's open-field shade, at every pixel:
//!
//! * the **sun's visibility** ([`Occluders::sun_hidden`]): the fraction of the sun's disc (angular radius
//!   [`SUN_ANGULAR_RADIUS_DEG`]) that each polygon hides, exactly (the disc ∩ polygon area in the gnomonic
//!   projection along the sun), over 2 × 2 sub-cells of the pixel's footprint, each disc widened by its
//!   sub-cell's second moment — the penumbra and the CCD pixel's box filter, so that a shadow edge lies
//!   where the geometry puts it;
//! * the **sky and ground each polygon hides** ([`Occluders::ambient_hidden`]): Lambert's cosine-weighted
//!   solid angle of the polygon clipped to the receiver's tangent plane, split at the horizon, which it
//!   replaces by its own radiance — its diffuse albedo under the sun (on its lit share) and the open ambient
//!   field: one bounce of light off the occluders.
//!
//! Objects too large to be drawn this way (a site's static scene) stay in the shadow map and hide no sky.

use std::collections::BTreeMap;

use glam::{DVec2, DVec3, Vec3};

use super::texture::mean_linear_rgb;
use super::{luma, Ambient, SceneGeometry};
use crate::scene::Scene;

/// Half the sun's 0.53° apparent diameter.
pub(crate) const SUN_ANGULAR_RADIUS_DEG: f64 = 0.265;
/// Faces wider than this are cut into pieces about this size, metres.
const PIECE_SIZE_M: f64 = 2.0;
/// Vertices of one polygon at most; a larger convex face is split into a fan of such pieces.
const MAX_POLYGON_VERTICES: usize = 8;
/// An object of more polygons (before cutting into pieces) than this is left to the shadow map.
const MAX_OBJECT_POLYGONS: usize = 64;
/// Polygon pieces of a frame at most; the objects nearest the camera come first.
const MAX_PIECES: usize = 4096;
/// An object of more triangles than this is not even looked at.
const MAX_OBJECT_TRIANGLES: usize = 2048;
/// Two triangles lie in one plane when their normals agree to this cosine (0.36°) ...
const PLANE_COS: f64 = 0.999_98;
/// ... and their planes are this close, metres.
const PLANE_DIST_M: f64 = 5e-4;
/// A face's triangles tile its convex hull when their areas add up to it within this fraction.
const HULL_AREA_TOL: f64 = 1e-3;

/// One convex planar polygon of an occluder, optical frame.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Polygon {
    /// In order around the polygon, at most [`MAX_POLYGON_VERTICES`].
    pub vertices: Vec<DVec3>,
    /// Unit normal: outwards for a closed object, arbitrary (one side of the sheet) otherwise.
    pub normal: DVec3,
    /// Diffuse albedo, linear RGB (base colour × texture mean × (1 − metallic)), area-weighted.
    pub albedo: [f64; 3],
    /// π × radiance of the side the normal points to, then of the other side (linear RGB).
    pub radiance: [[f64; 3]; 2],
}

impl Polygon {
    fn offset(&self) -> f64 {
        self.normal.dot(self.vertices[0])
    }

    /// Area, m² (the polygon is convex and planar).
    fn area(&self) -> f64 {
        let v = &self.vertices;
        (1..v.len().saturating_sub(1))
            .map(|i| (v[i] - v[0]).cross(v[i + 1] - v[0]).length())
            .sum::<f64>()
            * 0.5
    }

    /// Points spread over the polygon with weights summing to 1: in each triangle of its fan, the centroid
    /// and the midpoints between it and the corners.
    fn samples(&self) -> Vec<(DVec3, f64)> {
        let v = &self.vertices;
        let area = self.area().max(1e-300);
        let mut out = Vec::new();
        for i in 1..v.len().saturating_sub(1) {
            let (a, b, c) = (v[0], v[i], v[i + 1]);
            let w = 0.5 * (b - a).cross(c - a).length() / area / 4.0;
            let g = (a + b + c) / 3.0;
            out.extend([
                (g, w),
                ((g + a) * 0.5, w),
                ((g + b) * 0.5, w),
                ((g + c) * 0.5, w),
            ]);
        }
        out
    }

    /// A sphere about the vertex centroid through the farthest vertex.
    fn bounding_sphere(&self) -> (DVec3, f64) {
        let centre = self.centroid();
        let radius = self
            .vertices
            .iter()
            .map(|x| (*x - centre).length())
            .fold(0.0, f64::max);
        (centre, radius)
    }

    fn centroid(&self) -> DVec3 {
        self.vertices.iter().copied().sum::<DVec3>() / self.vertices.len() as f64
    }

    /// The distance along `dir` from `origin` to this polygon, if the ray hits it.
    fn hit(&self, origin: DVec3, dir: DVec3) -> Option<f64> {
        let den = self.normal.dot(dir);
        if den.abs() < 1e-12 {
            return None;
        }
        let t = (self.offset() - self.normal.dot(origin)) / den;
        if t <= 1e-6 {
            return None;
        }
        let x = origin + dir * t;
        let n = self.vertices.len();
        let mut sign = 0.0;
        for i in 0..n {
            let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
            let s = (b - a).cross(x - a).dot(self.normal);
            if s.abs() < 1e-15 {
                continue;
            }
            if sign == 0.0 {
                sign = s.signum();
            } else if s.signum() != sign {
                return None;
            }
        }
        Some(t)
    }
}

/// One object drawn by its polygons.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct OccluderObject {
    /// Bounding sphere, optical frame.
    pub centre: DVec3,
    pub radius: f64,
    /// Closed and consistently wound: only a polygon's outer side can be seen or face the sun.
    pub closed: bool,
    pub polygons: Vec<Polygon>,
}

/// Up to this many vertices in a clipped polygon.
const RING: usize = 16;

/// A convex polygon of at most [`RING`] vertices, on the stack.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Ring {
    pub v: [DVec3; RING],
    pub n: usize,
}

impl Ring {
    fn new(points: &[DVec3]) -> Self {
        let mut r = Self {
            v: [DVec3::ZERO; RING],
            n: points.len().min(RING),
        };
        r.v[..r.n].copy_from_slice(&points[..r.n]);
        r
    }

    fn points(&self) -> &[DVec3] {
        &self.v[..self.n]
    }

    /// The part where `k · q + w ≥ 0` (Sutherland–Hodgman, one plane).
    fn clip(&self, k: DVec3, w: f64) -> Self {
        let mut out = Self {
            v: [DVec3::ZERO; RING],
            n: 0,
        };
        if self.n == 0 {
            return out;
        }
        let mut push = |q: DVec3| {
            if out.n < RING {
                out.v[out.n] = q;
                out.n += 1;
            }
        };
        let mut prev = self.v[self.n - 1];
        let mut d_prev = k.dot(prev) + w;
        for &cur in self.points() {
            let d_cur = k.dot(cur) + w;
            if (d_prev >= 0.0) != (d_cur >= 0.0) {
                push(prev + (cur - prev) * (d_prev / (d_prev - d_cur)));
            }
            if d_cur >= 0.0 {
                push(cur);
            }
            prev = cur;
            d_prev = d_cur;
        }
        out
    }

    fn offset(&self, by: DVec3) -> Self {
        let mut r = *self;
        for q in &mut r.v[..r.n] {
            *q -= by;
        }
        r
    }
}

/// One convex piece of an occluder polygon, ready for the per-pixel tests.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Piece {
    /// Index into [`Occluders::objects`].
    pub object: usize,
    pub closed: bool,
    pub ring: Ring,
    pub normal: DVec3,
    /// `normal · vertex`.
    pub offset: f64,
    pub area: f64,
    /// Bounding sphere.
    pub centre: DVec3,
    pub radius: f64,
    /// Luminance of π × radiance of the normal's side, then of the other.
    pub luminance: [f64; 2],
    /// Not an occluder but the shadow another piece casts on the ground: it darkens the ground's bounce
    /// where a receiver sees it, and takes no part in the sun's test.
    pub ground_shadow: bool,
}

impl Piece {
    /// Whether the piece can hide any of the sun's disc (tangent radius `r_sun`, direction `l`) from a point
    /// within `reach` of `p`: its bounding sphere ahead along the sun and within the widened cone.
    fn may_shade(&self, p: DVec3, l: DVec3, reach: f64, r_sun: f64) -> bool {
        let c = self.centre - p;
        let t = c.dot(l);
        t >= -self.radius
            && (c - l * t).length() - self.radius - reach - 2.0 * r_sun * (t + self.radius).max(0.0)
                <= 0.0
    }

    /// The distance from `q` along the sun `l` to the piece's plane (to its centre's depth when the plane is
    /// nearly along the sun), at least 1 mm: where the pixel footprint's angular size is taken.
    fn along_sun(&self, q: DVec3, l: DVec3) -> f64 {
        let n_l = self.normal.dot(l);
        if n_l.abs() > 0.05 {
            (self.offset - self.normal.dot(q)) / n_l
        } else {
            (self.centre - q).dot(l)
        }
        .max(1e-3)
    }
}

/// The frame's analytic occluders.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Occluders {
    pub objects: Vec<OccluderObject>,
    /// Every polygon piece, object by object.
    pub pieces: Vec<Piece>,
    /// Per object of the geometry ([`SceneGeometry::objects`]): drawn here, and so left out of the shadow
    /// map.
    pub analytic: Vec<bool>,
}

type PositionKey = [i64; 3];

fn key(p: DVec3) -> PositionKey {
    let p = p * 1e6;
    [p.x.round() as i64, p.y.round() as i64, p.z.round() as i64]
}

/// `Some(true)` if the triangles close a volume with the winding pointing out, `Some(false)` if they close
/// it wound inwards, `None` if they do not close one (a sheet, or inconsistent winding).
fn closed_orientation(tris: &[[DVec3; 3]]) -> Option<bool> {
    let mut directed: BTreeMap<(PositionKey, PositionKey), i32> = BTreeMap::new();
    for t in tris {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            *directed.entry((key(a), key(b))).or_default() += 1;
        }
    }
    let closed = directed
        .iter()
        .all(|(&(a, b), &n)| n == 1 && directed.get(&(b, a)) == Some(&1));
    if !closed || tris.is_empty() {
        return None;
    }
    let volume: f64 = tris.iter().map(|t| t[0].dot(t[1].cross(t[2]))).sum();
    Some(volume > 0.0)
}

/// The convex hull of 2-D points, counter-clockwise, without collinear points (Andrew's monotone chain).
fn convex_hull(points: &[(DVec2, usize)]) -> Vec<usize> {
    let mut pts: Vec<(DVec2, usize)> = points.to_vec();
    pts.sort_by(|a, b| a.0.x.total_cmp(&b.0.x).then(a.0.y.total_cmp(&b.0.y)));
    pts.dedup_by(|a, b| (a.0 - b.0).length_squared() < 1e-18);
    if pts.len() < 3 {
        return pts.iter().map(|p| p.1).collect();
    }
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<(DVec2, usize)> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(DVec2, usize)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2].0, hull[hull.len() - 1].0, p.0) <= 1e-15
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull.iter().map(|p| p.1).collect()
}

/// A flat face: triangles of one plane that share vertices.
struct Face {
    normal: DVec3,
    tris: Vec<usize>,
}

/// The object's triangles grouped into flat connected faces.
fn faces(tris: &[[DVec3; 3]], normals: &[DVec3]) -> Vec<Face> {
    // Planes first.
    let mut planes: Vec<(DVec3, f64, Vec<usize>)> = Vec::new();
    for (i, (t, &n)) in tris.iter().zip(normals).enumerate() {
        let d = n.dot(t[0]);
        match planes
            .iter_mut()
            .find(|(pn, pd, _)| pn.dot(n) > PLANE_COS && (pd - d).abs() < PLANE_DIST_M)
        {
            Some(p) => p.2.push(i),
            None => planes.push((n, d, vec![i])),
        }
    }
    // Then connected components within each plane (union-find over shared vertex positions).
    let mut out = Vec::new();
    for (normal, _, members) in planes {
        let mut parent: Vec<usize> = (0..members.len()).collect();
        fn find(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        let mut first_at: BTreeMap<PositionKey, usize> = BTreeMap::new();
        for (m, &t) in members.iter().enumerate() {
            for v in tris[t] {
                match first_at.get(&key(v)) {
                    Some(&other) => {
                        let (a, b) = (find(&mut parent, m), find(&mut parent, other));
                        parent[a] = b;
                    }
                    None => {
                        first_at.insert(key(v), m);
                    }
                }
            }
        }
        let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (m, &t) in members.iter().enumerate() {
            let root = find(&mut parent, m);
            groups.entry(root).or_default().push(t);
        }
        out.extend(groups.into_values().map(|tris| Face { normal, tris }));
    }
    out
}

/// The convex polygons of one face: its hull (split into fans of at most [`MAX_POLYGON_VERTICES`]) when its
/// triangles tile it, else its triangles.
fn face_polygons(face: &Face, tris: &[[DVec3; 3]], albedo: &[[f64; 3]]) -> Vec<Polygon> {
    let n = face.normal;
    let u = n.any_orthonormal_vector();
    let v = n.cross(u);
    let mut area_sum = 0.0;
    let mut weighted = [0.0f64; 3];
    let mut points = Vec::new();
    for &t in &face.tris {
        let [a, b, c] = tris[t];
        let area = 0.5 * (b - a).cross(c - a).length();
        area_sum += area;
        for ch in 0..3 {
            weighted[ch] += area * albedo[t][ch];
        }
        for p in [a, b, c] {
            points.push((DVec2::new(p.dot(u), p.dot(v)), points.len()));
        }
    }
    let mean_albedo = weighted.map(|w| w / area_sum.max(1e-300));
    let all: Vec<DVec3> = face.tris.iter().flat_map(|&t| tris[t]).collect();
    let hull = convex_hull(&points);
    let hull_area = {
        let p: Vec<DVec2> = hull.iter().map(|&i| points[i].0).collect();
        let m = p.len();
        0.5 * (0..m).map(|i| p[i].perp_dot(p[(i + 1) % m])).sum::<f64>()
    };
    let tiles = hull.len() >= 3
        && [1.0, 2.0]
            .iter()
            .any(|k| (area_sum - k * hull_area).abs() <= HULL_AREA_TOL * hull_area);
    let polygon = |vertices: Vec<DVec3>, albedo: [f64; 3]| Polygon {
        vertices,
        normal: n,
        albedo,
        radiance: [[0.0; 3]; 2],
    };
    if !tiles {
        return face
            .tris
            .iter()
            .map(|&t| polygon(tris[t].to_vec(), albedo[t]))
            .collect();
    }
    let ring: Vec<DVec3> = hull.iter().map(|&i| all[i]).collect();
    let mut out = Vec::new();
    let mut first = 1;
    while first + 1 < ring.len() {
        let last = (first + MAX_POLYGON_VERTICES - 2).min(ring.len() - 1);
        let mut piece = vec![ring[0]];
        piece.extend_from_slice(&ring[first..=last]);
        out.push(polygon(piece, mean_albedo));
        first = last;
    }
    out
}

impl Occluders {
    /// The analytic occluders of a frame: every shadow caster of the geometry that fits, nearest the camera
    /// first, their polygons lit by `sun` (unit, optical frame, irradiance `sun_irradiance`) and `ambient`.
    pub fn build(
        scene: &Scene,
        geometry: &SceneGeometry,
        ambient: &Ambient,
        sun: DVec3,
        sun_irradiance: f64,
    ) -> Self {
        let mut candidates: Vec<(usize, OccluderObject)> = geometry
            .objects
            .iter()
            .enumerate()
            .filter(|(_, span)| {
                span.caster && (span.index_count as usize) / 3 <= MAX_OBJECT_TRIANGLES
            })
            .filter_map(|(i, _)| object_polygons(scene, geometry, i).map(|o| (i, o)))
            .collect();
        candidates.sort_by(|a, b| {
            (a.1.centre.length() - a.1.radius).total_cmp(&(b.1.centre.length() - b.1.radius))
        });
        let mut analytic = vec![false; geometry.objects.len()];
        let mut pieces = 0;
        let mut objects = Vec::new();
        for (i, mut obj) in candidates {
            obj.polygons = obj.polygons.iter().flat_map(cut_into_pieces).collect();
            if pieces + obj.polygons.len() <= MAX_PIECES {
                pieces += obj.polygons.len();
                analytic[i] = true;
                objects.push(obj);
            }
        }
        let mut occluders = Self {
            objects,
            pieces: Vec::new(),
            analytic,
        };
        occluders.light(ambient, sun, sun_irradiance);
        occluders.pieces = occluders
            .objects
            .iter()
            .enumerate()
            .flat_map(|(o, obj)| {
                obj.polygons.iter().map(move |poly| {
                    let (centre, radius) = poly.bounding_sphere();
                    Piece {
                        object: o,
                        closed: obj.closed,
                        ring: Ring::new(&poly.vertices),
                        normal: poly.normal,
                        offset: poly.offset(),
                        area: poly.area(),
                        centre,
                        radius,
                        luminance: [luma(poly.radiance[0]), luma(poly.radiance[1])],
                        ground_shadow: false,
                    }
                })
            })
            .collect();
        if let Some(ground) = ambient.ground_offset {
            let shadows = ground_shadows(&occluders.pieces, ambient.up, ground, sun);
            occluders.pieces.extend(shadows);
        }
        occluders
    }

    /// Each polygon side's π × radiance: diffuse albedo × (the sun on the share of it that the other
    /// polygons leave lit, plus the open ambient field).
    fn light(&mut self, ambient: &Ambient, sun: DVec3, sun_irradiance: f64) {
        let all: Vec<Polygon> = self
            .objects
            .iter()
            .flat_map(|o| o.polygons.iter().cloned())
            .collect();
        let mut k = 0;
        for obj in &mut self.objects {
            for poly in &mut obj.polygons {
                let samples = poly.samples();
                for (side, sign) in [1.0, -1.0].into_iter().enumerate() {
                    if obj.closed && side == 1 {
                        continue;
                    }
                    let m = poly.normal * sign;
                    let cos = m.dot(sun);
                    // The lit share of the side: the sun tested at area-weighted points over it.
                    let lit = if cos > 0.0 {
                        samples
                            .iter()
                            .filter(|(x, _)| {
                                let origin = *x + m * 1e-4;
                                !all.iter()
                                    .enumerate()
                                    .any(|(j, q)| j != k && q.hit(origin, sun).is_some())
                            })
                            .map(|(_, weight)| weight)
                            .sum::<f64>()
                    } else {
                        0.0
                    };
                    let e_sun = sun_irradiance * cos.max(0.0) * lit;
                    let e_amb = ambient.diffuse_irradiance(m.as_vec3());
                    poly.radiance[side] =
                        [0, 1, 2].map(|ch| poly.albedo[ch] * (e_sun + e_amb[ch] as f64));
                }
                k += 1;
            }
        }
    }
}

/// The polygon cut along its longest edge and across it into a grid of pieces at most about
/// [`PIECE_SIZE_M`] wide (itself if it is smaller).
fn cut_into_pieces(poly: &Polygon) -> Vec<Polygon> {
    let v = &poly.vertices;
    let longest = (0..v.len())
        .map(|i| v[(i + 1) % v.len()] - v[i])
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .unwrap_or(DVec3::X);
    let a = longest.normalize_or_zero();
    if a == DVec3::ZERO {
        return vec![poly.clone()];
    }
    let b = poly.normal.cross(a);
    let range = |axis: DVec3| {
        v.iter()
            .map(|x| x.dot(axis))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                (lo.min(d), hi.max(d))
            })
    };
    let ((a0, a1), (b0, b1)) = (range(a), range(b));
    let (na, nb) = (
        ((a1 - a0) / PIECE_SIZE_M).ceil().max(1.0) as usize,
        ((b1 - b0) / PIECE_SIZE_M).ceil().max(1.0) as usize,
    );
    if na * nb == 1 {
        return vec![poly.clone()];
    }
    let ring = Ring::new(v);
    let (sa, sb) = ((a1 - a0) / na as f64, (b1 - b0) / nb as f64);
    let mut out = Vec::new();
    for i in 0..na {
        for j in 0..nb {
            let (lo_a, lo_b) = (a0 + sa * i as f64, b0 + sb * j as f64);
            let mut cell = ring;
            if i > 0 {
                cell = cell.clip(a, -lo_a);
            }
            if i + 1 < na {
                cell = cell.clip(-a, lo_a + sa);
            }
            if j > 0 {
                cell = cell.clip(b, -lo_b);
            }
            if j + 1 < nb {
                cell = cell.clip(-b, lo_b + sb);
            }
            if cell.n >= 3 {
                let piece = Polygon {
                    vertices: cell.points().to_vec(),
                    ..poly.clone()
                };
                if piece.area() > 1e-12 {
                    out.push(piece);
                }
            }
        }
    }
    out
}

/// A piece's bound on its form factor below which it is skipped: (area / π d²) × the largest cosine at the
/// receiver, with d the distance to its bounding sphere.
pub(super) const SKY_CULL: f64 = 0.005;

/// The sub-cell centres of a pixel (2 × 2), in pixels from its centre.
const SUB_CELLS: [(f64, f64); 4] = [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)];

/// What the occluders hide of a receiver's ambient field.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct AmbientHidden {
    /// Cosine-weighted shares of the hemisphere about the normal covered above and below the horizon.
    pub above: f64,
    pub below: f64,
    /// Luminance of π × radiance the covering polygons send, weighted by their shares.
    pub bounce: f64,
    /// Cosine-weighted share of the hemisphere that sees the ground in the occluders' shadows.
    pub dark: f64,
}

/// The shadows the pieces cast on the ground plane (`up · p = ground`) under the sun `l`: each sun-facing
/// piece (any side of a sheet) projected along the sun onto it. A closed convex object's sun-facing faces
/// tile its shadow once; overlaps between objects are clamped by the receiver.
fn ground_shadows(pieces: &[Piece], up: DVec3, ground: f64, l: DVec3) -> Vec<Piece> {
    let rise = up.dot(l);
    if rise <= 1e-3 {
        return Vec::new();
    }
    pieces
        .iter()
        .filter(|pc| !(pc.closed && pc.normal.dot(l) <= 0.0))
        .filter_map(|pc| {
            let mut ring = pc.ring;
            for q in &mut ring.v[..ring.n] {
                let height = (up.dot(*q) - ground).max(0.0);
                *q -= l * (height / rise);
            }
            let poly = Polygon {
                vertices: ring.points().to_vec(),
                normal: up,
                albedo: [0.0; 3],
                radiance: [[0.0; 3]; 2],
            };
            let area = poly.area();
            (area > 1e-6).then(|| {
                let (centre, radius) = poly.bounding_sphere();
                Piece {
                    object: pc.object,
                    closed: false,
                    ring,
                    normal: up,
                    offset: ground,
                    area,
                    centre,
                    radius,
                    luminance: [0.0; 2],
                    ground_shadow: true,
                }
            })
        })
        .collect()
}

/// The tangent of the sun disc's angular radius: its radius in the gnomonic projection.
pub(super) fn sun_disc_radius() -> f64 {
    SUN_ANGULAR_RADIUS_DEG.to_radians().tan()
}

/// The sun seen from a receiver: the unit direction `l`, an orthonormal pair `e1`, `e2` across it (the
/// gnomonic projection's axes), the disc's radius there, and the pixel footprint `fx`, `fy` with its
/// component along the sun removed.
struct SunView {
    l: DVec3,
    e1: DVec3,
    e2: DVec3,
    r_sun: f64,
    fx: DVec3,
    fy: DVec3,
}

impl SunView {
    fn new(l: DVec3, dpx: DVec3, dpy: DVec3) -> Self {
        let e1 = l.any_orthonormal_vector();
        Self {
            l,
            e1,
            e2: l.cross(e1),
            r_sun: sun_disc_radius(),
            fx: dpx - l * dpx.dot(l),
            fy: dpy - l * dpy.dot(l),
        }
    }

    /// The footprint's extent across the sun, metres per pixel.
    fn spread(&self) -> f64 {
        self.fx.length() + self.fy.length()
    }

    /// A piece seen along the sun from `origin` (see [`projected`]).
    fn project(&self, ring: &Ring, origin: DVec3) -> ([DVec2; RING], usize) {
        projected(ring, origin, self.e1, self.e2, self.l)
    }
}

/// The 2-D cross product.
fn cross2(a: DVec2, b: DVec2) -> f64 {
    a.perp_dot(b)
}

/// Signed area of the disc of radius r about the origin ∩ the triangle (origin, a, b); the chord is found
/// from the line's distance to the origin, so a far vertex costs no precision.
fn disc_wedge(a: DVec2, b: DVec2, r: f64) -> f64 {
    let d = b - a;
    let len = d.length();
    let half_r2 = 0.5 * r * r;
    if len < 1e-300 {
        return 0.0;
    }
    let dir = d / len;
    let h = cross2(a, dir);
    if h.abs() >= r {
        return half_r2 * cross2(a, b).atan2(a.dot(b));
    }
    let s0 = -a.dot(dir);
    let w = (r * r - h * h).sqrt();
    let (s1, s2) = ((s0 - w).clamp(0.0, len), (s0 + w).clamp(0.0, len));
    let (p1, p2) = (a + dir * s1, a + dir * s2);
    half_r2 * cross2(a, p1).atan2(a.dot(p1))
        + 0.5 * cross2(p1, p2)
        + half_r2 * cross2(p2, b).atan2(p2.dot(b))
}

/// A piece seen from `origin` along the unit `l` in the gnomonic projection `(q·e1, q·e2) / q·l`, clipped to
/// the half-space ahead (`q·l > 0`).
fn projected(ring: &Ring, origin: DVec3, e1: DVec3, e2: DVec3, l: DVec3) -> ([DVec2; RING], usize) {
    let mut h = ring.offset(origin);
    for q in &mut h.v[..h.n] {
        *q = DVec3::new(q.dot(e1), q.dot(e2), q.dot(l));
    }
    let scale = h.points().iter().map(|q| q.length()).fold(0.0, f64::max);
    let h = h.clip(DVec3::Z, -1e-9 * scale.max(1e-9));
    let mut out = [DVec2::ZERO; RING];
    for (o, q) in out.iter_mut().zip(h.points()) {
        *o = DVec2::new(q.x / q.z, q.y / q.z);
    }
    (out, h.n)
}

/// Where a disc of radius r about the origin lies against a convex 2-D polygon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DiscPlace {
    Outside,
    Inside,
    Across,
}

fn disc_place(poly: &[DVec2], r: f64) -> DiscPlace {
    if poly.len() < 3 {
        return DiscPlace::Outside;
    }
    let m = poly.len();
    let twice_area: f64 = (0..m).map(|i| cross2(poly[i], poly[(i + 1) % m])).sum();
    let sign = if twice_area >= 0.0 { 1.0 } else { -1.0 };
    let mut inner = f64::INFINITY;
    for i in 0..m {
        let (a, b) = (poly[i], poly[(i + 1) % m]);
        let d = b - a;
        let len = d.length();
        if len < 1e-300 {
            continue;
        }
        // Distance of the origin inside this edge's line (negative: outside).
        let g = sign * cross2(d / len, -a);
        if g <= -r {
            return DiscPlace::Outside;
        }
        inner = inner.min(g);
    }
    if inner >= r {
        DiscPlace::Inside
    } else {
        DiscPlace::Across
    }
}

/// The fraction of a disc of radius r about the origin that a convex 2-D polygon covers.
fn disc_fraction(poly: &[DVec2], r: f64) -> f64 {
    match disc_place(poly, r) {
        DiscPlace::Outside => 0.0,
        DiscPlace::Inside => 1.0,
        DiscPlace::Across => {
            let m = poly.len();
            let area: f64 = (0..m)
                .map(|i| disc_wedge(poly[i], poly[(i + 1) % m], r))
                .sum();
            (area.abs() / (std::f64::consts::PI * r * r)).min(1.0)
        }
    }
}

/// Lambert's formula: the cosine-weighted solid angle of a polygon (vertices relative to the receiver, above
/// its tangent plane) as a fraction of the hemisphere about the unit normal `n`.
fn form_factor(ring: &Ring, n: DVec3) -> f64 {
    if ring.n < 3 {
        return 0.0;
    }
    let mut sum = 0.0;
    let mut a = ring.v[ring.n - 1].normalize_or_zero();
    for q in ring.points() {
        let b = q.normalize_or_zero();
        let c = a.cross(b);
        let len = c.length();
        if len > 1e-15 {
            sum += len.atan2(a.dot(b)) * n.dot(c) / len;
        }
        a = b;
    }
    sum.abs() / std::f64::consts::TAU
}

impl Occluders {
    /// The fraction of the sun's disc (unit direction `l`) left open at `p` by the pieces `candidates`
    /// (ascending), over the pixel footprint `dpx`, `dpy` (the surface's change per pixel in x and y): the
    /// mean over 2 × 2 sub-cells, each an exact disc ∩ polygon test with the disc's radius² widened by
    /// |footprint|²/24 (a half-pixel box's variance, 1/48 px² per axis, matched by a disc's r²/4). Pieces of
    /// one object add; objects combine as independent occluders.
    pub fn sun_visibility(
        &self,
        candidates: &[u32],
        p: DVec3,
        dpx: DVec3,
        dpy: DVec3,
        l: DVec3,
    ) -> f64 {
        let sun = SunView::new(l, dpx, dpy);
        let r_sun = sun.r_sun;
        let foot2 = (sun.fx.length_squared() + sun.fy.length_squared()) / 24.0;
        let spread = sun.spread();
        let reach = dpx.length().max(dpy.length());
        let mut vis = [1.0f64; 4];
        let mut hidden = [0.0f64; 4];
        let mut object = usize::MAX;
        let fold = |vis: &mut [f64; 4], hidden: &mut [f64; 4]| {
            for j in 0..4 {
                vis[j] *= 1.0 - hidden[j].min(1.0);
                hidden[j] = 0.0;
            }
        };
        for &k in candidates {
            let pc = &self.pieces[k as usize];
            if pc.object != object {
                fold(&mut vis, &mut hidden);
                object = pc.object;
            }
            let n_l = pc.normal.dot(l);
            if (pc.closed && n_l <= 0.0) || (pc.normal.dot(p) - pc.offset).abs() < 1e-3 {
                continue;
            }
            if !pc.may_shade(p, l, reach, r_sun) {
                continue;
            }
            let along = |q: DVec3| pc.along_sun(q, l);
            let (poly, m) = sun.project(&pc.ring, p);
            match disc_place(&poly[..m], r_sun + spread / along(p)) {
                DiscPlace::Outside => continue,
                DiscPlace::Inside => {
                    hidden.iter_mut().for_each(|h| *h += 1.0);
                    continue;
                }
                DiscPlace::Across => {}
            }
            for (j, (ox, oy)) in SUB_CELLS.iter().enumerate() {
                let pj = p + dpx * *ox + dpy * *oy;
                let dist = along(pj);
                let r = (r_sun * r_sun + foot2 / (dist * dist)).sqrt();
                let (poly, m) = sun.project(&pc.ring, pj);
                hidden[j] += disc_fraction(&poly[..m], r);
            }
        }
        fold(&mut vis, &mut hidden);
        vis.iter().sum::<f64>() / 4.0
    }

    /// The sun's visibility for every point within `cells` pixels of `p` (footprint `dpx`, `dpy`), when it is
    /// the same for all of them: `Some(0)` if one piece hides the whole disc from each, `Some(1)` if no piece
    /// reaches any of their discs, `None` otherwise.
    pub fn sun_settled(
        &self,
        candidates: &[u32],
        p: DVec3,
        dpx: DVec3,
        dpy: DVec3,
        l: DVec3,
        cells: f64,
    ) -> Option<f64> {
        let sun = SunView::new(l, dpx, dpy);
        let r_sun = sun.r_sun;
        let spread = sun.spread() * (cells + 1.0);
        let reach = dpx.length().max(dpy.length()) * (cells + 1.0);
        let mut across = false;
        for &k in candidates {
            let pc = &self.pieces[k as usize];
            let n_l = pc.normal.dot(l);
            if pc.closed && n_l <= 0.0 {
                continue;
            }
            // Its own plane, or one that passes within reach: not settled here.
            let side = pc.normal.dot(p) - pc.offset;
            if side.abs() < 1e-3 {
                continue;
            }
            if side.abs() < reach {
                across = true;
                continue;
            }
            if !pc.may_shade(p, l, reach, r_sun) {
                continue;
            }
            let dist = pc.along_sun(p, l);
            let (poly, m) = sun.project(&pc.ring, p);
            match disc_place(&poly[..m], r_sun + spread / dist) {
                DiscPlace::Outside => {}
                DiscPlace::Inside => return Some(0.0),
                DiscPlace::Across => across = true,
            }
        }
        (!across).then_some(1.0)
    }

    /// What the pieces `candidates` hide of the ambient field at `p` (unit normal `n`, unit up `u`), and the
    /// light they send instead.
    pub fn ambient_hidden(
        &self,
        candidates: &[u32],
        p: DVec3,
        n: DVec3,
        u: DVec3,
    ) -> AmbientHidden {
        let mut out = AmbientHidden::default();
        // The ground in shadow: the patches overlap as if independent over the lower share `open` of the
        // hemisphere (a sheet's two sides' shadows, and different objects', do overlap; the pieces of one
        // face do not, and lose only the product of their shares).
        let open = (0.5 - 0.5 * n.dot(u).clamp(-1.0, 1.0)).max(1e-9);
        let add_dark = |dark: &mut f64, patch: f64| {
            let (a, b) = ((*dark / open).min(1.0), (patch / open).min(1.0));
            *dark = open * (1.0 - (1.0 - a) * (1.0 - b));
        };
        for &k in candidates {
            let pc = &self.pieces[k as usize];
            let side = pc.normal.dot(p) - pc.offset;
            if side.abs() < 1e-3 || (pc.closed && side <= 0.0) {
                continue;
            }
            let c = pc.centre - p;
            let d_min = c.length() - pc.radius;
            if d_min > 0.0 {
                let cos_max = ((c.dot(n) + pc.radius) / d_min).min(1.0);
                if cos_max <= 0.0
                    || pc.area * cos_max < SKY_CULL * std::f64::consts::PI * d_min * d_min
                {
                    continue;
                }
            }
            let rel = pc.ring.offset(p);
            // Wholly above the tangent plane and on one side of the horizon (to 1e-6 rad): no clipping.
            let (mut cut, mut up_side, mut down_side) = (false, false, false);
            for q in rel.points() {
                let tol = 1e-6 * q.length();
                cut |= q.dot(n) < -tol;
                let h = q.dot(u);
                up_side |= h > tol;
                down_side |= h < -tol;
            }
            let (above, below) = if !(cut || up_side && down_side) {
                let f = form_factor(&rel, n);
                if down_side {
                    (0.0, f)
                } else {
                    (f, 0.0)
                }
            } else {
                let seen = rel.clip(n, 0.0);
                if seen.n < 3 {
                    continue;
                }
                (
                    form_factor(&seen.clip(u, 0.0), n),
                    form_factor(&seen.clip(-u, 0.0), n),
                )
            };
            if pc.ground_shadow {
                add_dark(&mut out.dark, above + below);
                continue;
            }
            let luminance = pc.luminance[if side > 0.0 { 0 } else { 1 }];
            out.above += above;
            out.below += below;
            out.bounce += luminance * (above + below);
        }
        out
    }
}

/// Object `index` of the geometry as polygons, or `None` if it has too many.
fn object_polygons(
    scene: &Scene,
    geometry: &SceneGeometry,
    index: usize,
) -> Option<OccluderObject> {
    let span = geometry.objects[index];
    let (lo, hi) = (
        span.first_index as usize,
        (span.first_index + span.index_count) as usize,
    );
    let pos = |i: u32| Vec3::from_array(geometry.vertices[i as usize].position).as_dvec3();
    let mut tris = Vec::new();
    let mut albedo = Vec::new();
    let mut texture_means: BTreeMap<usize, [f64; 3]> = BTreeMap::new();
    for draw in &geometry.draws {
        let (first, last) = (draw.first as usize, (draw.first + draw.count) as usize);
        if first < lo || last > hi {
            continue;
        }
        let base = match scene.materials.get(draw.material) {
            Some(m) => {
                let tex = m
                    .base_color_texture
                    .and_then(|i| {
                        let t = scene.textures.get(i)?;
                        Some(*texture_means.entry(i).or_insert_with(|| mean_linear_rgb(t)))
                    })
                    .unwrap_or([1.0; 3]);
                let k = 1.0 - m.metallic.clamp(0.0, 1.0) as f64;
                [0, 1, 2].map(|c| m.base_color[c] as f64 * tex[c] * k)
            }
            None => [0.5; 3],
        };
        for t in geometry.indices[first..last].chunks_exact(3) {
            let tri = [pos(t[0]), pos(t[1]), pos(t[2])];
            if (tri[1] - tri[0]).cross(tri[2] - tri[0]).length() > 1e-12 {
                tris.push(tri);
                albedo.push(base);
            }
        }
    }
    if tris.is_empty() {
        return None;
    }
    let orientation = closed_orientation(&tris);
    let normals: Vec<DVec3> = tris
        .iter()
        .map(|t| {
            let n = (t[1] - t[0]).cross(t[2] - t[0]).normalize();
            match orientation {
                Some(true) => n,
                Some(false) => -n,
                // A sheet: one normal per plane, whichever way it was wound.
                None => {
                    let a = n.abs();
                    let major = if a.x >= a.y && a.x >= a.z {
                        n.x
                    } else if a.y >= a.z {
                        n.y
                    } else {
                        n.z
                    };
                    n * major.signum()
                }
            }
        })
        .collect();
    let mut polygons = Vec::new();
    for face in faces(&tris, &normals) {
        polygons.extend(face_polygons(&face, &tris, &albedo));
        if polygons.len() > MAX_OBJECT_POLYGONS {
            return None;
        }
    }
    let (mut lo3, mut hi3) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for t in &tris {
        for &p in t {
            lo3 = lo3.min(p);
            hi3 = hi3.max(p);
        }
    }
    let centre = (lo3 + hi3) * 0.5;
    let radius = tris
        .iter()
        .flatten()
        .map(|p| (*p - centre).length())
        .fold(0.0, f64::max);
    Some(OccluderObject {
        centre,
        radius,
        closed: orientation.is_some(),
        polygons,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> [[DVec3; 3]; 2] {
        [[a, b, c], [a, c, d]]
    }

    fn cube() -> Vec<[DVec3; 3]> {
        // The unit cube's faces, each as its corners (bit 2 = x, 1 = y, 0 = z), counter-clockwise seen from
        // outside.
        let corner =
            |i: usize| DVec3::new((i >> 2 & 1) as f64, (i >> 1 & 1) as f64, (i & 1) as f64);
        let faces = [
            [0, 2, 6, 4], // z = 0
            [1, 5, 7, 3], // z = 1
            [0, 4, 5, 1], // y = 0
            [2, 3, 7, 6], // y = 1
            [0, 1, 3, 2], // x = 0
            [4, 6, 7, 5], // x = 1
        ];
        faces
            .iter()
            .flat_map(|f| quad(corner(f[0]), corner(f[1]), corner(f[2]), corner(f[3])))
            .collect()
    }

    #[test]
    fn a_cube_is_closed_and_outward_and_a_sheet_is_not_closed() {
        let c = cube();
        assert_eq!(closed_orientation(&c), Some(true));
        let inward: Vec<[DVec3; 3]> = c.iter().map(|t| [t[0], t[2], t[1]]).collect();
        assert_eq!(closed_orientation(&inward), Some(false));
        assert_eq!(closed_orientation(&c[..10]), None);
    }

    #[test]
    fn a_tiled_face_becomes_its_hull_and_an_l_shape_stays_triangles() {
        // A 2 × 1 grid of unit squares (4 triangles) in z = 0: one rectangle of 4 vertices.
        let v = |x: f64, y: f64| DVec3::new(x, y, 0.0);
        let mut tris: Vec<[DVec3; 3]> = Vec::new();
        tris.extend(quad(v(0., 0.), v(1., 0.), v(1., 1.), v(0., 1.)));
        tris.extend(quad(v(1., 0.), v(2., 0.), v(2., 1.), v(1., 1.)));
        let normals = vec![DVec3::Z; tris.len()];
        let albedo = vec![[0.5; 3], [0.5; 3], [0.1; 3], [0.1; 3]];
        let fs = faces(&tris, &normals);
        assert_eq!(fs.len(), 1);
        let polys = face_polygons(&fs[0], &tris, &albedo);
        assert_eq!(polys.len(), 1);
        assert_eq!(polys[0].vertices.len(), 4);
        assert!((polys[0].albedo[0] - 0.3).abs() < 1e-12);
        // An L of three squares does not tile its hull: its 6 triangles stay.
        tris.extend(quad(v(0., 1.), v(1., 1.), v(1., 2.), v(0., 2.)));
        let normals = vec![DVec3::Z; tris.len()];
        let albedo = vec![[0.5; 3]; tris.len()];
        let fs = faces(&tris, &normals);
        assert_eq!(fs.len(), 1);
        assert_eq!(face_polygons(&fs[0], &tris, &albedo).len(), 6);
        // Two squares apart in one plane are two faces.
        let apart: Vec<[DVec3; 3]> = [
            quad(v(0., 0.), v(1., 0.), v(1., 1.), v(0., 1.)),
            quad(v(3., 0.), v(4., 0.), v(4., 1.), v(3., 1.)),
        ]
        .concat();
        assert_eq!(faces(&apart, &[DVec3::Z; 4]).len(), 2);
    }

    #[test]
    fn a_many_sided_face_is_split_into_convex_fans() {
        // A regular 20-gon as a triangle fan about its centre.
        let ring: Vec<DVec3> = (0..20)
            .map(|i| {
                let a = i as f64 / 20.0 * std::f64::consts::TAU;
                DVec3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        let tris: Vec<[DVec3; 3]> = (0..20)
            .map(|i| [DVec3::ZERO, ring[i], ring[(i + 1) % 20]])
            .collect();
        let fs = faces(&tris, &vec![DVec3::Z; 20]);
        let polys = face_polygons(&fs[0], &tris, &vec![[1.0; 3]; 20]);
        assert!(polys
            .iter()
            .all(|p| p.vertices.len() <= MAX_POLYGON_VERTICES));
        // The pieces cover the 20-gon's area exactly once.
        let area: f64 = polys
            .iter()
            .map(|p| {
                let m = p.vertices.len();
                0.5 * (1..m - 1)
                    .map(|i| {
                        (p.vertices[i] - p.vertices[0])
                            .cross(p.vertices[i + 1] - p.vertices[0])
                            .z
                    })
                    .sum::<f64>()
                    .abs()
            })
            .sum();
        let exact = 0.5 * 20.0 * (std::f64::consts::TAU / 20.0).sin();
        assert!((area - exact).abs() < 1e-9, "{area} vs {exact}");
    }

    fn square(centre: DVec3, half: f64) -> Ring {
        let c = |x: f64, y: f64| centre + DVec3::new(x, y, 0.0);
        Ring::new(&[
            c(-half, -half),
            c(half, -half),
            c(half, half),
            c(-half, half),
        ])
    }

    #[test]
    fn the_disc_fraction_is_exact_for_a_half_plane_a_chord_and_a_cover() {
        let r = 0.01;
        let big = |x0: f64| {
            [
                DVec2::new(x0, -1.0),
                DVec2::new(1.0, -1.0),
                DVec2::new(1.0, 1.0),
                DVec2::new(x0, 1.0),
            ]
        };
        // The edge through the centre hides half the disc; at distance d, the circular segment
        // (θ − sin θ)/2π with θ = 2 acos(d/r); clear of the disc, none; over it, all.
        assert!((disc_fraction(&big(0.0), r) - 0.5).abs() < 1e-12);
        let d = 0.004;
        let theta = 2.0 * (d / r).acos();
        let segment = (theta - theta.sin()) / std::f64::consts::TAU;
        assert!((disc_fraction(&big(d), r) - segment).abs() < 1e-12);
        assert!((disc_fraction(&big(-d), r) - (1.0 - segment)).abs() < 1e-12);
        assert_eq!(disc_fraction(&big(0.02), r), 0.0);
        assert_eq!(disc_fraction(&big(-0.5), r), 1.0);
        // Wound the other way round: the same.
        let mut rev = big(d);
        rev.reverse();
        assert!((disc_fraction(&rev, r) - segment).abs() < 1e-12);
        // A vertex a million radii away costs no precision.
        let far = [
            DVec2::new(d, -1e4),
            DVec2::new(1e4, 0.0),
            DVec2::new(d, 1e4),
        ];
        assert!((disc_fraction(&far, r) - segment).abs() < 1e-9);
    }

    #[test]
    fn lamberts_form_factor_matches_the_closed_form_for_a_parallel_rectangle() {
        // A receiver at the origin facing +z, a rectangle a × b in the plane z = h with a corner straight
        // above it: F = (1/2π)[X/√(1+X²) atan(Y/√(1+X²)) + Y/√(1+Y²) atan(X/√(1+Y²))], X = a/h, Y = b/h.
        let (a, b, h) = (1.3, 0.7, 0.9);
        let ring = Ring::new(&[
            DVec3::new(0.0, 0.0, h),
            DVec3::new(a, 0.0, h),
            DVec3::new(a, b, h),
            DVec3::new(0.0, b, h),
        ]);
        let (x, y) = (a / h, b / h);
        let exact = (x / (1.0 + x * x).sqrt() * (y / (1.0 + x * x).sqrt()).atan()
            + y / (1.0 + y * y).sqrt() * (x / (1.0 + y * y).sqrt()).atan())
            / std::f64::consts::TAU;
        assert!((form_factor(&ring, DVec3::Z) - exact).abs() < 1e-12);
        // An infinite plane overhead is the whole hemisphere.
        assert!(
            (form_factor(&square(DVec3::new(0.0, 0.0, 1.0), 1e5), DVec3::Z) - 1.0).abs() < 1e-4
        );
    }

    /// Occluders of one open square sheet (a single piece) of side `2 half` at `centre`, facing ±z.
    fn sheet(centre: DVec3, half: f64) -> Occluders {
        let ring = square(centre, half);
        Occluders {
            objects: Vec::new(),
            pieces: vec![Piece {
                object: 0,
                closed: false,
                ring,
                normal: DVec3::Z,
                offset: centre.z,
                area: 4.0 * half * half,
                centre,
                radius: half * std::f64::consts::SQRT_2,
                luminance: [0.5, 0.1],
                ground_shadow: false,
            }],
            analytic: vec![true],
        }
    }

    #[test]
    fn the_sun_under_a_sheet_is_hidden_and_its_edge_lies_where_the_geometry_puts_it() {
        let occ = sheet(DVec3::new(0.0, 0.0, 1.0), 0.5);
        let sun = DVec3::Z;
        let foot = (DVec3::X * 0.002, DVec3::Y * 0.002);
        let vis = |x: f64| occ.sun_visibility(&[0], DVec3::new(x, 0.0, 0.0), foot.0, foot.1, sun);
        assert_eq!(vis(0.0), 0.0);
        assert_eq!(vis(0.6), 1.0);
        // Under the sheet's edge, half the disc and half the pixel: exactly half, by symmetry.
        assert!((vis(0.5) - 0.5).abs() < 1e-9, "{}", vis(0.5));
        // Across the edge the open fraction rises monotonically over the penumbra (about 2 × 4.6 mm at
        // 1 m, widened by the 2 mm pixel).
        let xs: Vec<f64> = (-8..=8).map(|i| 0.5 + i as f64 * 0.001).collect();
        let v: Vec<f64> = xs.iter().map(|&x| vis(x)).collect();
        assert!(v.windows(2).all(|w| w[1] >= w[0]), "{v:?}");
        assert!(v[0] < 0.02 && v[16] > 0.98, "{v:?}");
        // The sun's own disc, the pixel shrunk to nothing: the closed-form chord at 2 mm off the edge.
        let r = sun_disc_radius();
        let theta = 2.0 * (0.002 / r).acos();
        let segment = (theta - theta.sin()) / std::f64::consts::TAU;
        let point = occ.sun_visibility(
            &[0],
            DVec3::new(0.498, 0.0, 0.0),
            DVec3::ZERO,
            DVec3::ZERO,
            sun,
        );
        assert!((point - segment).abs() < 1e-6, "{point} vs {segment}");
        // Settled: under the middle for the whole neighbourhood, and not at the edge.
        let settled =
            |x: f64| occ.sun_settled(&[0], DVec3::new(x, 0.0, 0.0), foot.0, foot.1, sun, 6.0);
        assert_eq!(settled(0.0), Some(0.0));
        assert_eq!(settled(0.9), Some(1.0));
        assert_eq!(settled(0.5), None);
    }

    #[test]
    fn a_sheet_overhead_hides_its_form_factor_of_sky_and_sends_its_own_light() {
        let occ = sheet(DVec3::new(0.0, 0.0, 1.0), 0.5);
        let hidden = occ.ambient_hidden(&[0], DVec3::ZERO, DVec3::Z, DVec3::Z);
        let exact = 4.0 * {
            let x: f64 = 0.5;
            2.0 * (x / (1.0 + x * x).sqrt() * (x / (1.0 + x * x).sqrt()).atan())
                / std::f64::consts::TAU
        };
        assert!(
            (hidden.above - exact).abs() < 1e-12,
            "{} vs {exact}",
            hidden.above
        );
        assert_eq!(hidden.below, 0.0);
        // Seen from below, the sheet's back (luminance 0.1) is what it sends.
        assert!((hidden.bounce - 0.1 * exact).abs() < 1e-12);
        // A vertical receiver beside it, level with it: the sheet straddles its horizon, half above.
        let mut side = sheet(DVec3::new(1.0, 0.0, 0.0), 0.5);
        let piece = &mut side.pieces[0];
        let c = |y: f64, z: f64| DVec3::new(1.0, y, z);
        piece.ring = Ring::new(&[c(-0.5, -0.5), c(0.5, -0.5), c(0.5, 0.5), c(-0.5, 0.5)]);
        (piece.normal, piece.offset) = (DVec3::X, 1.0);
        let h = side.ambient_hidden(&[0], DVec3::ZERO, DVec3::X, DVec3::Z);
        assert!(h.above > 0.0 && (h.above - h.below).abs() < 1e-12, "{h:?}");
        // Behind the receiver's tangent plane: nothing.
        let behind = side.ambient_hidden(&[0], DVec3::ZERO, -DVec3::X, DVec3::Z);
        assert_eq!(behind, AmbientHidden::default());
    }

    #[test]
    fn a_sheets_shadow_on_the_ground_is_it_moved_along_the_sun_and_darkens_what_sees_it() {
        // A 1 m square 1 m above the ground z = 0, the sun at 45° from +x: its shadow is the same square
        // 1 m towards −x on the ground.
        let occ = sheet(DVec3::new(0.0, 0.0, 1.0), 0.5);
        let l = DVec3::new(1.0, 0.0, 1.0).normalize();
        let shadows = ground_shadows(&occ.pieces, DVec3::Z, 0.0, l);
        assert_eq!(shadows.len(), 1);
        let sh = &shadows[0];
        assert!(sh.ground_shadow && (sh.area - 1.0).abs() < 1e-12);
        assert!(
            (sh.centre - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12,
            "{}",
            sh.centre
        );
        // A receiver facing down 0.5 m above the shadow's centre sees it as dark ground, exactly its form
        // factor (a square of half-side 0.5 at distance 0.5, four corner rectangles of X = Y = 1).
        let mut both = occ.clone();
        both.pieces.extend(shadows);
        let hidden = both.ambient_hidden(&[1], DVec3::new(-1.0, 0.0, 0.5), -DVec3::Z, DVec3::Z);
        let x: f64 = 1.0;
        let corner = 2.0 * (x / (1.0 + x * x).sqrt() * (x / (1.0 + x * x).sqrt()).atan())
            / std::f64::consts::TAU;
        assert!((hidden.dark - 4.0 * corner).abs() < 1e-9, "{hidden:?}");
        assert_eq!((hidden.above, hidden.below, hidden.bounce), (0.0, 0.0, 0.0));
        // The sun at the horizon casts none.
        assert!(ground_shadows(&occ.pieces, DVec3::Z, 0.0, DVec3::X).is_empty());
    }

    #[test]
    fn a_ray_hits_a_polygon_inside_and_misses_it_outside() {
        let p = Polygon {
            vertices: vec![
                DVec3::new(0., 0., 1.),
                DVec3::new(1., 0., 1.),
                DVec3::new(1., 1., 1.),
                DVec3::new(0., 1., 1.),
            ],
            normal: DVec3::Z,
            albedo: [0.5; 3],
            radiance: [[0.0; 3]; 2],
        };
        assert_eq!(p.hit(DVec3::new(0.5, 0.5, 0.0), DVec3::Z), Some(1.0));
        assert_eq!(p.hit(DVec3::new(1.5, 0.5, 0.0), DVec3::Z), None);
        assert_eq!(p.hit(DVec3::new(0.5, 0.5, 2.0), DVec3::Z), None);
    }
}

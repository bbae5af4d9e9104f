//! The near field, added to the centre pass's shade on the CPU (docs/camera.md, "Light transport").
//!
//! The GPU shades every pixel centre under the open field — the sun past the shadow map's casters, the whole
//! sky and the ground's bounce — and writes beside the shade what that shade is made of (`scene.wgsl`'s
//! `Shade`): the sun term `S`, the derivatives `α`, `β` of the shade by the cosine-weighted share of the upper
//! and lower hemisphere, the diffuse albedo `D`, the specular ambient's weights `s↑`, `s↓` and the normal.
//! Here, in f64, the [`Occluders`] near each pixel give the sun's open fraction `V` and the shares they
//! cover, `c↑` and `c↓`, with the light `B` they send instead (mean `B / (c↑ + c↓)`), and
//!
//! `ΔY = −S (1 − V) − α c↑ − β c↓ + D B + (B / (c↑ + c↓)) (s↑ c↑ + s↓ c↓)`.
//!
//! Tiles of 16 × 16 pixels keep only the pieces that can matter to any of their surface points: those whose
//! form-factor bound reaches [`super::occluders::SKY_CULL`], and those whose shadow (the bounding sphere swept
//! away from the sun, widened by the disc and the footprint) can reach the tile's bounding box.

use glam::DVec3;
use rayon::prelude::*;

use super::occluders::{sun_disc_radius, AmbientHidden, Occluders, SKY_CULL};
use super::{Ambient, RasterCamera};

/// Side of a culling tile, pixels.
const TILE: usize = 16;

/// The centre pass's planes the near field reads, row-major, one entry per pixel.
pub(super) struct Planes<'a> {
    /// Depth along the optical axis, metres; 0 for the sky.
    pub depth_m: &'a [f32],
    /// `(S, α, β, D)`.
    pub a: &'a [[f32; 4]],
    /// `(s↑, s↓, octahedral normal)`.
    pub b: &'a [[f32; 4]],
}

/// Inverse of `scene.wgsl`'s `octahedral`.
fn octahedral_decode(x: f32, y: f32) -> DVec3 {
    let (x, y) = (x as f64, y as f64);
    let z = 1.0 - x.abs() - y.abs();
    let (x, y) = if z < 0.0 {
        ((1.0 - y.abs()) * x.signum(), (1.0 - x.abs()) * y.signum())
    } else {
        (x, y)
    };
    DVec3::new(x, y, z).normalize_or_zero()
}

/// The surface point at a pixel centre.
struct Point {
    /// Index into the image.
    index: usize,
    p: DVec3,
    n: DVec3,
}

/// The ray through raster point `(u, v)` in the optical frame, scaled to unit depth.
fn ray(cam: &RasterCamera, u: f64, v: f64) -> DVec3 {
    let k = &cam.intrinsics;
    DVec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0)
}

impl Point {
    /// The surface's change per pixel in x and y: the neighbouring pixels' rays met with the tangent plane;
    /// at grazing incidence, at most 20× the fronto-parallel footprint.
    fn footprint(&self, cam: &RasterCamera) -> (DVec3, DVec3) {
        let w = cam.width as usize;
        let (x, y) = ((self.index % w) as f64, (self.index / w) as f64);
        let (p, n, z) = (self.p, self.n, self.p.z);
        let r0 = ray(cam, x, y);
        let step = |r1: DVec3| {
            let den = n.dot(r1);
            let flat = (r1 - r0) * z;
            let limit = 20.0 * flat.length();
            if den.abs() < 1e-9 {
                return flat;
            }
            let d = r1 * (n.dot(p) / den) - p;
            if d.length() > limit {
                d * (limit / d.length())
            } else {
                d
            }
        };
        (step(ray(cam, x + 1.0, y)), step(ray(cam, x, y + 1.0)))
    }
}

/// One culling tile: the pieces that can shadow it and those that can hide its sky.
struct Tile {
    sun: Vec<u32>,
    sky: Vec<u32>,
}

/// A node of the grid: the surface and normal at its pixel, what the occluders hide of its ambient field, and
/// the sun's visibility where it is the same for every point within [`GRID`] pixels.
#[derive(Clone, Copy)]
struct Node {
    surface: f32,
    p: DVec3,
    n: DVec3,
    hidden: AmbientHidden,
    sun: Option<f64>,
}

impl Node {
    /// Nothing hidden, the sun open over its whole neighbourhood: the near field changes nothing here.
    fn is_open(&self) -> bool {
        self.hidden.above == 0.0
            && self.hidden.below == 0.0
            && self.hidden.dark == 0.0
            && self.sun == Some(1.0)
    }
}

/// Spacing of the grid on which the occluders' share of the sky is computed and between which it is
/// interpolated, pixels (a divisor of [`TILE`]). It varies smoothly on one flat surface; where the four
/// nodes around a pixel are not all on its surface with one normal, the pixel gets its own. A pixel whose
/// nodes are all open on its surface is left as it is; one whose sun is settled at a node takes it.
const GRID: usize = 4;

/// The surface point at pixel `index`, if it sees one.
fn point(cam: &RasterCamera, planes: &Planes<'_>, index: usize) -> Option<Point> {
    let z = planes.depth_m[index] as f64;
    if !(z > 0.0 && z.is_finite()) {
        return None;
    }
    let w = cam.width as usize;
    let (x, y) = ((index % w) as f64, (index / w) as f64);
    let b = planes.b[index];
    Some(Point {
        index,
        p: ray(cam, x, y) * z,
        n: octahedral_decode(b[2], b[3]),
    })
}

/// The change of the shade at each pixel (module docs), added to `centre`'s shade (`[shade, surface]` per
/// pixel). `sun` is the unit sun direction, both in the optical frame.
pub(super) fn apply(
    occluders: &Occluders,
    ambient: &Ambient,
    sun: DVec3,
    cam: &RasterCamera,
    planes: Planes<'_>,
    centre: &mut [[f32; 2]],
) {
    if occluders.pieces.is_empty() {
        return;
    }
    let (w, h) = (cam.width as usize, cam.height as usize);
    let (tiles_x, tiles_y) = (w.div_ceil(TILE), h.div_ceil(TILE));
    let tiles: Vec<Tile> = (0..tiles_x * tiles_y)
        .into_par_iter()
        .map(|t| {
            let (x0, y0) = ((t % tiles_x) * TILE, (t / tiles_x) * TILE);
            let (xs, ys) = (x0..(x0 + TILE).min(w), y0..(y0 + TILE).min(h));
            match TileBounds::of_depths(cam, &planes, xs, ys) {
                Some(bounds) => {
                    let (sun_list, sky_list) = tile_candidates(occluders, &bounds, sun);
                    Tile {
                        sun: sun_list,
                        sky: sky_list,
                    }
                }
                None => Tile {
                    sun: Vec::new(),
                    sky: Vec::new(),
                },
            }
        })
        .collect();
    let tile_of = |index: usize| &tiles[(index / w / TILE) * tiles_x + (index % w) / TILE];
    let (nodes_x, nodes_y) = ((w - 1) / GRID + 1, (h - 1) / GRID + 1);
    let surfaces: &[[f32; 2]] = centre;
    let nodes: Vec<Option<Node>> = (0..nodes_x * nodes_y)
        .into_par_iter()
        .map(|k| {
            let index = (k / nodes_x) * GRID * w + (k % nodes_x) * GRID;
            let pt = point(cam, &planes, index)?;
            let tile = tile_of(index);
            Some(Node {
                surface: surfaces[index][1],
                p: pt.p,
                n: pt.n,
                hidden: if tile.sky.is_empty() {
                    AmbientHidden::default()
                } else {
                    occluders.ambient_hidden(&tile.sky, pt.p, pt.n, ambient.up)
                },
                sun: if tile.sun.is_empty() {
                    Some(1.0)
                } else {
                    let (dpx, dpy) = pt.footprint(cam);
                    occluders.sun_settled(&tile.sun, pt.p, dpx, dpy, sun, GRID as f64 * 1.5)
                },
            })
        })
        .collect();
    let rows = TILE * w;
    centre
        .par_chunks_mut(rows)
        .enumerate()
        .for_each(|(band, out)| {
            let y0 = band * TILE;
            for (local, px) in out.iter_mut().enumerate() {
                let index = y0 * w + local;
                let tile = tile_of(index);
                if tile.sun.is_empty() && tile.sky.is_empty() {
                    continue;
                }
                let surface = px[1];
                let around = nodes_around(nodes_x, w, h, index);
                // Every weighted node open and on this pixel's surface: nothing to add.
                if around.iter().all(|&(k, weight)| {
                    weight == 0.0 || nodes[k].is_some_and(|n| n.surface == surface && n.is_open())
                }) {
                    continue;
                }
                let Some(pt) = point(cam, &planes, index) else {
                    continue;
                };
                // The fast path: every weighted node in this pixel's tangent plane (the near field is a
                // smooth function of the position there).
                let mut flat = true;
                let mut settled = None;
                let mut hidden = AmbientHidden::default();
                for &(k, weight) in &around {
                    if weight == 0.0 {
                        continue;
                    }
                    match &nodes[k] {
                        Some(node)
                            if node.n.dot(pt.n) >= 0.999_99
                                && pt.n.dot(node.p - pt.p).abs() < 1e-3 =>
                        {
                            settled = settled.or(node.sun);
                            hidden.above += weight * node.hidden.above;
                            hidden.below += weight * node.hidden.below;
                            hidden.bounce += weight * node.hidden.bounce;
                            hidden.dark += weight * node.hidden.dark;
                        }
                        _ => {
                            flat = false;
                            break;
                        }
                    }
                }
                let (hidden, settled) = match flat {
                    true => (hidden, settled),
                    false => (
                        if tile.sky.is_empty() {
                            AmbientHidden::default()
                        } else {
                            occluders.ambient_hidden(&tile.sky, pt.p, pt.n, ambient.up)
                        },
                        if tile.sun.is_empty() { Some(1.0) } else { None },
                    ),
                };
                let delta = shade_change(
                    occluders, ambient, sun, cam, &planes, &pt, &tile.sun, hidden, settled,
                );
                px[0] += delta as f32;
            }
        });
}

/// The four grid nodes around pixel `index` (their indices) with their bilinear weights; a node past the
/// image's edge has weight 0.
fn nodes_around(nodes_x: usize, w: usize, h: usize, index: usize) -> [(usize, f64); 4] {
    let (x, y) = (index % w, index / w);
    let (gx, gy) = (x / GRID, y / GRID);
    let (fx, fy) = (
        (x % GRID) as f64 / GRID as f64,
        (y % GRID) as f64 / GRID as f64,
    );
    [
        (0, 0, (1.0 - fx) * (1.0 - fy)),
        (1, 0, fx * (1.0 - fy)),
        (0, 1, (1.0 - fx) * fy),
        (1, 1, fx * fy),
    ]
    .map(|(dx, dy, weight)| {
        let (nx, ny) = (gx + dx, gy + dy);
        if nx * GRID >= w || ny * GRID >= h || weight == 0.0 {
            (0, 0.0)
        } else {
            (ny * nodes_x + nx, weight)
        }
    })
}

/// What the culling knows of a tile's surface points: their bounding box and the largest pixel footprint.
struct TileBounds {
    lo: DVec3,
    hi: DVec3,
    reach: f64,
}

impl TileBounds {
    /// From the depth range of the tile's pixels alone (`xs`, `ys`): the box of its pixels' rays between the
    /// nearest and farthest depth, the footprint at its largest (20× the fronto-parallel one), no normals.
    fn of_depths(
        cam: &RasterCamera,
        planes: &Planes<'_>,
        xs: std::ops::Range<usize>,
        ys: std::ops::Range<usize>,
    ) -> Option<Self> {
        let w = cam.width as usize;
        let (mut z_lo, mut z_hi) = (f64::INFINITY, 0.0f64);
        for y in ys.clone() {
            for x in xs.clone() {
                let z = planes.depth_m[y * w + x] as f64;
                if z > 0.0 && z.is_finite() {
                    z_lo = z_lo.min(z);
                    z_hi = z_hi.max(z);
                }
            }
        }
        if z_hi <= 0.0 {
            return None;
        }
        let k = &cam.intrinsics;
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for u in [xs.start as f64 - 0.5, xs.end as f64 - 0.5] {
            for v in [ys.start as f64 - 0.5, ys.end as f64 - 0.5] {
                for z in [z_lo, z_hi] {
                    let p = ray(cam, u, v) * z;
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
            }
        }
        Some(Self {
            lo,
            hi,
            reach: 20.0 * z_hi / k.fx.min(k.fy) * std::f64::consts::SQRT_2,
        })
    }
}

/// The pieces that can shadow (first) or hide sky from (second) any point within `bounds`, ascending.
fn tile_candidates(occluders: &Occluders, bounds: &TileBounds, l: DVec3) -> (Vec<u32>, Vec<u32>) {
    let TileBounds { lo, hi, reach } = *bounds;
    let (centre, half) = ((lo + hi) * 0.5, (hi - lo).length() * 0.5);
    let r_sun = sun_disc_radius();
    let (mut sun, mut sky) = (Vec::new(), Vec::new());
    let corners: [DVec3; 8] = std::array::from_fn(|i| {
        DVec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        )
    });
    for (k, pc) in occluders.pieces.iter().enumerate() {
        let k = k as u32;
        // Every point of the tile on the piece's plane (its own face): the piece hides nothing from them;
        // behind a closed object's face: no sky.
        let (side_lo, side_hi) =
            corners
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
                    let s = pc.normal.dot(*q) - pc.offset;
                    (a.min(s), b.max(s))
                });
        if side_lo > -1e-3 && side_hi < 1e-3 {
            continue;
        }
        let behind = pc.closed && side_hi <= 1e-3;
        let c = pc.centre - centre;
        let dist = c.length();
        let d = dist - half - pc.radius;
        if !behind && (d <= 0.0 || pc.area >= SKY_CULL * std::f64::consts::PI * d * d) {
            sky.push(k);
        }
        if pc.ground_shadow || (pc.closed && pc.normal.dot(l) <= 0.0) {
            continue;
        }
        let t = c.dot(l);
        let r = pc.radius + half;
        if t >= -r && (c - l * t).length() - r - reach - 2.0 * r_sun * (t + r).max(0.0) <= 0.0 {
            sun.push(k);
        }
    }
    (sun, sky)
}

/// ΔY at one point (module docs), given what the occluders hide of its ambient field and, where it is
/// settled, the sun's visibility.
#[allow(clippy::too_many_arguments)] // the point's inputs, each used once
fn shade_change(
    occluders: &Occluders,
    ambient: &Ambient,
    sun: DVec3,
    cam: &RasterCamera,
    planes: &Planes<'_>,
    pt: &Point,
    sun_list: &[u32],
    hidden: AmbientHidden,
    settled_sun: Option<f64>,
) -> f64 {
    let [s, alpha, beta, diffuse] = planes.a[pt.index].map(|x| x as f64);
    let [spec_up, spec_down] = [planes.b[pt.index][0] as f64, planes.b[pt.index][1] as f64];
    let mut delta = 0.0;
    if s > 0.0 && !sun_list.is_empty() {
        let v = settled_sun.unwrap_or_else(|| {
            let (dpx, dpy) = pt.footprint(cam);
            occluders.sun_visibility(sun_list, pt.p, dpx, dpy, sun)
        });
        delta -= s * (1.0 - v);
    }
    let covered = hidden.above + hidden.below;
    let tilt = pt.n.dot(ambient.up).clamp(-1.0, 1.0);
    if hidden.dark > 0.0 {
        // The ground it sees in shadow, where the occluders do not hide it, lacks the sun's share.
        let open_down = 0.5 - 0.5 * tilt - hidden.below;
        delta -= beta * ambient.below_sun_share * hidden.dark.min(open_down.max(0.0));
    }
    if covered > 0.0 {
        let (open_up, open_down) = (0.5 + 0.5 * tilt, 0.5 - 0.5 * tilt);
        let (up, down) = (hidden.above.min(open_up), hidden.below.min(open_down));
        // Where the hemispheres were over-covered (overlapping occluders), their light shrinks with them.
        let bounce = hidden.bounce * (up + down) / covered;
        let mean = hidden.bounce / covered;
        delta +=
            -alpha * up - beta * down + diffuse * bounce + mean * (spec_up * up + spec_down * down);
    }
    delta
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_octahedral_decoding_inverts_the_shaders_encoding() {
        // scene.wgsl's `octahedral`, in f64.
        let encode = |n: DVec3| {
            let m = n / (n.x.abs() + n.y.abs() + n.z.abs());
            let sign = |v: f64| if v >= 0.0 { 1.0 } else { -1.0 };
            if m.z >= 0.0 {
                (m.x, m.y)
            } else {
                ((1.0 - m.y.abs()) * sign(m.x), (1.0 - m.x.abs()) * sign(m.y))
            }
        };
        for n in [
            DVec3::new(0.3, -0.5, 0.8),
            DVec3::new(-0.7, 0.2, -0.6),
            DVec3::new(0.0, 0.0, -1.0),
            DVec3::new(0.1, 0.9, -0.2),
        ] {
            let n = n.normalize();
            let (x, y) = encode(n);
            let back = octahedral_decode(x as f32, y as f32);
            assert!((back - n).length() < 1e-6, "{n} → {back}");
        }
    }
}

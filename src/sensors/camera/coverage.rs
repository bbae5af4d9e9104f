//! Sub-pixel coverage: the sample pattern, the edge mask, the tiling of edge pixels into a coverage atlas,
//! and the box-filter resolve.
//!
//! A CCD pixel integrates irradiance over its square area. The renderer shades every surface once, at the
//! pixel centres (the centre pass), and integrates only *coverage* — which surface each of `n` sub-pixel
//! samples sees — and only where that can differ from the centre: at **edge pixels**, whose 3×3 neighbourhood
//! holds more than one surface or touches a feature edge (every silhouette, boundary and crease, drawn as
//! lines, so a sliver thinner than a pixel is caught too). Every other pixel takes its centre value, which is
//! what all its samples would add up to.
//!
//! The `n` samples of a pixel are the points of a **rank-1 lattice** — sample `t` at
//! `((t + ½)/n, ((t·k mod n) + ½)/n)` from the pixel's top-left corner, `k` coprime to `n` — so every column
//! and every row of the `n × n` sub-grid holds one sample (axis-aligned edges resolve to 1/n px). For
//! `n = m²`, `k = m + 1` also puts one sample in each cell of the `m × m` grid (multi-jittered). Because the
//! lattice contains the integer pixel grid, an integer affine map takes it onto the pixel centres of a
//! finer raster ([`SampleLattice::lattice_from_pixel`]): one rasterisation of the scene into that raster
//! samples every pixel's `n` samples at once. Edge pixels are grouped into `tile × tile` tiles; each edge tile
//! gets a slot of the coverage atlas (one scissored draw), and the resolve reads the `n` surface ids of each
//! edge pixel back from its slot.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use super::render::{Ambient, RasterCamera, SceneGeometry, LUMA, NEAR_PLANE_M};
use crate::pinhole::Intrinsics;
use crate::scenario::Lighting;
use crate::scene::Scene;

/// The per-pixel sample pattern and its map onto a finer raster.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleLattice {
    /// Samples per pixel.
    pub n: u32,
    /// Lattice generator: sample `t` sits at row `t·k mod n` of the `n × n` sub-grid.
    pub k: u32,
    /// Integer matrix taking a point of the image raster (pixel units, relative to the lattice origin) to
    /// lattice coordinates: the samples of pixel `(px, py)` are at `lattice_from_pixel · (px, py) + d[t]`.
    pub lattice_from_pixel: [[i64; 2]; 2],
    /// Lattice coordinates of the samples of pixel (0, 0), in sample order.
    pub d: Vec<[i64; 2]>,
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

fn dot(a: [i64; 2], b: [i64; 2]) -> i64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Lagrange–Gauss reduction of a 2-D integer lattice basis: the two shortest independent vectors.
fn reduce(mut a: [i64; 2], mut b: [i64; 2]) -> ([i64; 2], [i64; 2]) {
    loop {
        if dot(a, a) > dot(b, b) {
            std::mem::swap(&mut a, &mut b);
        }
        let aa = dot(a, a);
        // mu = round(a·b / a·a), in integers.
        let ab = dot(a, b);
        let mu = (2 * ab + aa).div_euclid(2 * aa);
        if mu == 0 {
            return (a, b);
        }
        b = [b[0] - mu * a[0], b[1] - mu * a[1]];
    }
}

impl SampleLattice {
    pub fn new(samples: u32) -> Self {
        let n = samples.max(1);
        let m = (n as f64).sqrt().round() as u32;
        let k = if n == 1 {
            0
        } else if m * m == n {
            m + 1
        } else {
            // The generator whose reduced basis is longest (the most even spread); ties go to the smaller k.
            (1..n)
                .filter(|&k| gcd(k as u64, n as u64) == 1)
                .max_by_key(|&k| {
                    let (a, _) = reduce([1, k as i64], [0, n as i64]);
                    (dot(a, a), std::cmp::Reverse(k))
                })
                .unwrap_or(1)
        };
        // Basis of the lattice in n-scaled coordinates, sample t at (t, t·k mod n).
        let (mut e1, e2) = reduce([1, k as i64], [0, n as i64]);
        if e1[0] * e2[1] - e2[0] * e1[1] < 0 {
            // Keep the map orientation-preserving (the finer raster is turned, not mirrored).
            e1 = [-e1[0], -e1[1]];
        }
        let det = e1[0] * e2[1] - e2[0] * e1[1];
        let adj = [[e2[1], -e2[0]], [-e1[1], e1[0]]];
        let ni = n as i64;
        // det = ±n, so n / det · adj is integer.
        let lattice_from_pixel = [
            [adj[0][0] * ni / det, adj[0][1] * ni / det],
            [adj[1][0] * ni / det, adj[1][1] * ni / det],
        ];
        let d = (0..ni)
            .map(|t| {
                let p = [t, (t * k as i64) % ni];
                [dot(adj[0], p) / det, dot(adj[1], p) / det]
            })
            .collect();
        Self {
            n,
            k,
            lattice_from_pixel,
            d,
        }
    }

    /// Sample offsets from the pixel centre, pixel units in `(-½, ½)²`, u right, v down.
    pub fn offsets(&self) -> Vec<[f64; 2]> {
        let n = self.n as u64;
        (0..n)
            .map(|t| {
                [
                    (t as f64 + 0.5) / n as f64 - 0.5,
                    (((t * self.k as u64) % n) as f64 + 0.5) / n as f64 - 0.5,
                ]
            })
            .collect()
    }

    /// Lattice coordinates of a pixel's top-left corner relative to the lattice origin `(½n, ½n)`.
    pub fn of_pixel(&self, px: i64, py: i64) -> [i64; 2] {
        let m = &self.lattice_from_pixel;
        [m[0][0] * px + m[0][1] * py, m[1][0] * px + m[1][1] * py]
    }

    /// The lattice coordinates spanned by the samples of a `tile × tile` block of pixels whose top-left pixel
    /// is (0, 0): (min, max) per axis.
    pub fn tile_extent(&self, tile: u32) -> ([i64; 2], [i64; 2]) {
        let t = tile.max(1) as i64 - 1;
        let mut lo = [i64::MAX; 2];
        let mut hi = [i64::MIN; 2];
        for (px, py) in [(0, 0), (t, 0), (0, t), (t, t)] {
            let c = self.of_pixel(px, py);
            for a in 0..2 {
                lo[a] = lo[a].min(c[a]);
                hi[a] = hi[a].max(c[a]);
            }
        }
        let (mut dlo, mut dhi) = ([i64::MAX; 2], [i64::MIN; 2]);
        for d in &self.d {
            for a in 0..2 {
                dlo[a] = dlo[a].min(d[a]);
                dhi[a] = dhi[a].max(d[a]);
            }
        }
        (
            [lo[0] + dlo[0], lo[1] + dlo[1]],
            [hi[0] + dhi[0], hi[1] + dhi[1]],
        )
    }
}

/// Whether each pixel (row-major) is an edge pixel: its 3×3 neighbourhood (clamped at the border) holds a
/// surface other than its own, or touches a feature-edge pixel (`lines[i] != 0`).
pub fn edge_pixels(width: usize, height: usize, surface: &[u32], lines: &[u8]) -> Vec<bool> {
    let mut out = vec![false; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(y, row)| {
        let ys = [y.saturating_sub(1), y, (y + 1).min(height - 1)];
        for (x, edge) in row.iter_mut().enumerate() {
            let own = surface[y * width + x];
            let xs = [x.saturating_sub(1), x, (x + 1).min(width - 1)];
            *edge = ys.iter().any(|&yy| {
                xs.iter().any(|&xx| {
                    let i = yy * width + xx;
                    surface[i] != own || lines[i] != 0
                })
            });
        }
    });
    out
}

/// The `tile × tile` tiles (top-left pixel, row-major order) holding at least one edge pixel.
pub fn edge_tiles(width: usize, height: usize, edge: &[bool], tile: usize) -> Vec<[u32; 2]> {
    let (tw, th) = (width.div_ceil(tile), height.div_ceil(tile));
    let mut out = Vec::new();
    for ty in 0..th {
        for tx in 0..tw {
            let any = (ty * tile..((ty + 1) * tile).min(height)).any(|y| {
                edge[y * width + tx * tile..y * width + ((tx + 1) * tile).min(width)]
                    .iter()
                    .any(|&e| e)
            });
            if any {
                out.push([(tx * tile) as u32, (ty * tile) as u32]);
            }
        }
    }
    out
}

/// What the resolve needs of the centre pass and the scene.
pub struct CentreImage<'a> {
    pub width: usize,
    pub height: usize,
    /// Shade at each pixel centre (linear irradiance).
    pub shade: &'a [f32],
    /// Surface id at each pixel centre (1 + draw index; 0 = sky).
    pub surface: &'a [u32],
    /// Value of a sample that sees the sky.
    pub sky: f32,
}

impl CentreImage<'_> {
    /// Value of one sample of pixel `(x, y)` that sees `surface`: the centre shade when the centre sees the
    /// same surface, else the mean shade of the neighbouring pixel centres (3×3) on it, else `fallback()` — a
    /// feature thinner than a pixel that no centre sees.
    pub fn sample_value(
        &self,
        x: usize,
        y: usize,
        surface: u32,
        fallback: impl FnOnce() -> f32,
    ) -> f32 {
        if surface == 0 {
            return self.sky;
        }
        let i = y * self.width + x;
        if self.surface[i] == surface {
            return self.shade[i];
        }
        let (mut sum, mut count) = (0.0f32, 0.0f32);
        for yy in [y.saturating_sub(1), y, (y + 1).min(self.height - 1)] {
            for xx in [x.saturating_sub(1), x, (x + 1).min(self.width - 1)] {
                let j = yy * self.width + xx;
                if self.surface[j] == surface {
                    sum += self.shade[j];
                    count += 1.0;
                }
            }
        }
        if count > 0.0 {
            sum / count
        } else {
            fallback()
        }
    }

    /// Value of a pixel whose samples all see its centre's surface.
    pub fn interior_value(&self, i: usize) -> f32 {
        if self.surface[i] == 0 {
            self.sky
        } else {
            self.shade[i]
        }
    }
}

/// A read-back coverage atlas: per sample, 1 + the index of the triangle it sees (0 = sky), row-major.
pub struct Atlas<'a> {
    pub ids: &'a [u32],
    /// Texels per row.
    pub width: usize,
    /// [`SampleLattice::tile_extent`]`(tile).0`: the lattice coordinates a slot's top-left texel holds, relative
    /// to its tile.
    pub extent_min: [i64; 2],
}

impl Atlas<'_> {
    /// The box-filter value of every edge pixel of the tile whose top-left pixel is `tile_origin`, drawn into
    /// the slot whose top-left texel is `slot_origin`: (pixel index, mean of its samples' values).
    /// `triangle(t)` gives triangle `t`'s surface id and its fallback shade (see
    /// [`CentreImage::sample_value`]); it is evaluated once per distinct triangle a pixel's samples see.
    #[allow(clippy::too_many_arguments)]
    pub fn resolve_tile(
        &self,
        lattice: &SampleLattice,
        tile_origin: [u32; 2],
        tile: u32,
        slot_origin: [i64; 2],
        edge: &[bool],
        image: &CentreImage<'_>,
        triangle: impl Fn(usize) -> (u32, f32),
    ) -> Vec<(usize, f32)> {
        let (w, h) = (image.width, image.height);
        let [tx, ty] = tile_origin.map(|c| c as usize);
        let mut out = Vec::new();
        // (id, value) of the triangles this pixel's samples have seen so far.
        let mut seen: Vec<(u32, f32)> = Vec::with_capacity(4);
        for y in ty..(ty + tile as usize).min(h) {
            for x in tx..(tx + tile as usize).min(w) {
                if !edge[y * w + x] {
                    continue;
                }
                let c = lattice.of_pixel((x - tx) as i64, (y - ty) as i64);
                let base = [
                    c[0] - self.extent_min[0] + slot_origin[0],
                    c[1] - self.extent_min[1] + slot_origin[1],
                ];
                seen.clear();
                let mut sum = 0.0f64;
                for d in &lattice.d {
                    let texel = (base[1] + d[1]) as usize * self.width + (base[0] + d[0]) as usize;
                    let id = self.ids[texel];
                    let v = match seen.iter().find(|e| e.0 == id) {
                        Some(e) => e.1,
                        None => {
                            let v = if id == 0 {
                                image.sky
                            } else {
                                let (surface, fallback) = triangle(id as usize - 1);
                                image.sample_value(x, y, surface, || fallback)
                            };
                            seen.push((id, v));
                            v
                        }
                    };
                    sum += v as f64;
                }
                out.push((y * w + x, (sum / lattice.n as f64) as f32));
            }
        }
        out
    }
}

/// Sub-pixel sample offsets in `(-0.5, 0.5)²` (pixel units, u right, v down) for `samples` samples: the
/// rank-1 lattice of [`SampleLattice`] (one sample in each of the n rows and n columns).
pub(crate) fn sample_offsets(samples: u32) -> Vec<[f64; 2]> {
    SampleLattice::new(samples).offsets()
}

/// Side of an edge tile in image pixels, at most (smaller when the slot would exceed [`MAX_SLOT_SIDE`]).
pub(crate) const EDGE_TILE_PX: u32 = 8;
/// Largest side of one edge tile's slot in the atlas, texels: sets the tile size for large sample counts.
const MAX_SLOT_SIDE: i64 = 512;

/// Side of an edge tile in image pixels: [`EDGE_TILE_PX`], halved until its atlas slot fits
/// [`MAX_SLOT_SIDE`].
pub(crate) fn coverage_tile_px(lattice: &SampleLattice) -> u32 {
    let mut tile = EDGE_TILE_PX;
    while tile > 1 {
        let (lo, hi) = lattice.tile_extent(tile);
        if (hi[0] - lo[0]).max(hi[1] - lo[1]) < MAX_SLOT_SIDE {
            break;
        }
        tile /= 2;
    }
    tile
}

/// Tile range (inclusive, tile indices `x0, x1, y0, y1`) that the image bounding box of a triangle wholly in
/// front of the near plane (plus a pixel) reaches in a `w × h` image of `t`-pixel tiles; `None` when it misses
/// the image.
fn triangle_tile_range(
    k: &Intrinsics,
    p: &[DVec3; 3],
    w: i64,
    h: i64,
    t: i64,
) -> Option<(i64, i64, i64, i64)> {
    let (mut umin, mut umax, mut vmin, mut vmax) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for q in p {
        let u = k.fx * q.x / q.z + k.cx;
        let v = k.fy * q.y / q.z + k.cy;
        umin = umin.min(u);
        umax = umax.max(u);
        vmin = vmin.min(v);
        vmax = vmax.max(v);
    }
    let px = |u: f64, hi: i64| (u.clamp(-2.0, hi as f64 + 1.0)).round() as i64;
    let (a, b) = (px(umin - 1.5, w), px(umax + 1.5, w));
    let (c, d) = (px(vmin - 1.5, h), px(vmax + 1.5, h));
    if b < 0 || a >= w || d < 0 || c >= h {
        return None;
    }
    Some((
        a.max(0) / t,
        b.min(w - 1) / t,
        c.max(0) / t,
        d.min(h - 1) / t,
    ))
}

/// The triangles each edge tile's coverage draw needs: those whose image bounding box (plus a pixel) reaches
/// the tile, and every triangle crossing the near plane (its projection is unbounded); triangles wholly
/// behind the near plane are left out. Returns indices into the de-indexed coverage vertices (three per
/// triangle) and, per tile, its range of them.
pub(crate) fn tile_triangles(
    geometry: &SceneGeometry,
    cam: &RasterCamera,
    tiles: &[[u32; 2]],
    tile: u32,
) -> (Vec<u32>, Vec<std::ops::Range<u32>>) {
    let (w, h) = (cam.width as i64, cam.height as i64);
    let t = tile as i64;
    let (tw, th) = ((w + t - 1) / t, (h + t - 1) / t);
    let mut slot_of = vec![usize::MAX; (tw * th) as usize];
    for (s, c) in tiles.iter().enumerate() {
        slot_of[(c[1] as i64 / t * tw + c[0] as i64 / t) as usize] = s;
    }
    let mut lists: Vec<Vec<u32>> = vec![Vec::new(); tiles.len()];
    for (tri, idx) in geometry.indices.chunks_exact(3).enumerate() {
        let p: [DVec3; 3] = std::array::from_fn(|k| {
            Vec3::from_array(geometry.vertices[idx[k] as usize].position).as_dvec3()
        });
        let behind = p.iter().filter(|p| p.z <= NEAR_PLANE_M).count();
        if behind == 3 {
            continue;
        }
        let range = if behind > 0 {
            Some((0, tw - 1, 0, th - 1))
        } else {
            triangle_tile_range(&cam.intrinsics, &p, w, h, t)
        };
        let Some((x0, x1, y0, y1)) = range else {
            continue;
        };
        for ty in y0..=y1 {
            for tx in x0..=x1 {
                let s = slot_of[(ty * tw + tx) as usize];
                if s != usize::MAX {
                    let v = 3 * tri as u32;
                    lists[s].extend([v, v + 1, v + 2]);
                }
            }
        }
    }
    let mut indices = Vec::with_capacity(lists.iter().map(Vec::len).sum());
    let ranges = lists
        .into_iter()
        .map(|l| {
            let start = indices.len() as u32;
            indices.extend(l);
            start..indices.len() as u32
        })
        .collect();
    (indices, ranges)
}

/// What the resolve needs per triangle: its surface id, and the shade of a sample whose surface no
/// neighbouring pixel centre sees (a feature thinner than a pixel): Lambertian sun + ambient (sky and ground
/// bounce, [`Ambient`]) on the untextured base colour, no shadow, with the normal of the triangle's first
/// vertex turned towards the camera.
pub(crate) struct FallbackShade {
    /// Per triangle: its surface id (1 + its draw's index, as the centre pass writes it).
    pub surface: Vec<u32>,
    /// Per triangle: (position, normal) of its first vertex, optical frame.
    first_vertex: Vec<([f32; 3], [f32; 3])>,
    /// Per triangle: its diffuse albedo, luma-weighted per channel (`base_color·(1 − metallic)`).
    diffuse: Vec<[f32; 3]>,
    sun: [f32; 3],
    sun_irradiance: f32,
    ambient: Ambient,
}

impl FallbackShade {
    /// The fallback shades of `geometry`'s triangles under `lighting`, `sun` the unit sun direction in the
    /// optical frame.
    pub fn new(
        scene: &Scene,
        geometry: &SceneGeometry,
        lighting: &Lighting,
        sun: DVec3,
        ambient: &Ambient,
    ) -> Self {
        let triangles = geometry.indices.len() / 3;
        let mut diffuse = vec![[0.5f32; 3]; triangles];
        let mut surface = vec![0u32; triangles];
        for (d, draw) in geometry.draws.iter().enumerate() {
            let albedo = scene
                .materials
                .get(draw.material)
                .map(|m| {
                    let k = 1.0 - m.metallic.clamp(0.0, 1.0);
                    [
                        m.base_color[0] * k,
                        m.base_color[1] * k,
                        m.base_color[2] * k,
                    ]
                })
                .unwrap_or([0.5; 3]);
            for t in draw.first / 3..(draw.first + draw.count) / 3 {
                diffuse[t as usize] = albedo;
                surface[t as usize] = d as u32 + 1;
            }
        }
        let first_vertex = geometry
            .indices
            .chunks_exact(3)
            .map(|t| {
                let v = &geometry.vertices[t[0] as usize];
                (v.position, v.normal)
            })
            .collect();
        Self {
            surface,
            first_vertex,
            diffuse,
            sun: sun.as_vec3().to_array(),
            sun_irradiance: lighting.sun_irradiance as f32,
            ambient: *ambient,
        }
    }

    /// The fallback shade of triangle `tri`.
    pub fn of_triangle(&self, tri: usize) -> f32 {
        let (p, n) = self.first_vertex[tri];
        let v = -Vec3::from_array(p).normalize_or_zero();
        let mut n = Vec3::from_array(n).normalize_or_zero();
        if n.dot(v) < 0.0 {
            n = -n;
        }
        let sun = self.sun_irradiance * n.dot(Vec3::from_array(self.sun)).max(0.0);
        let ambient = self.ambient.diffuse_irradiance(n);
        let d = self.diffuse[tri];
        (0..3)
            .map(|c| d[c] * LUMA[c] as f32 * (sun + ambient[c]))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattice_samples_fill_every_row_column_and_cell_once() {
        for n in [1u32, 4, 16, 64, 256] {
            let lat = SampleLattice::new(n);
            let s = lat.offsets();
            assert_eq!(s.len(), n as usize);
            let idx = |v: f64, cells: f64| ((v + 0.5) * cells).floor() as i64;
            let mut xs: Vec<i64> = s.iter().map(|p| idx(p[0], n as f64)).collect();
            let mut ys: Vec<i64> = s.iter().map(|p| idx(p[1], n as f64)).collect();
            xs.sort();
            ys.sort();
            assert_eq!(xs, (0..n as i64).collect::<Vec<_>>(), "n = {n}");
            assert_eq!(ys, (0..n as i64).collect::<Vec<_>>(), "n = {n}");
            let m = (n as f64).sqrt() as i64;
            let mut cells: Vec<(i64, i64)> = s
                .iter()
                .map(|p| (idx(p[0], m as f64), idx(p[1], m as f64)))
                .collect();
            cells.sort();
            cells.dedup();
            assert_eq!(cells.len(), n as usize, "n = {n}: one sample per cell");
            let mean = s.iter().fold([0.0, 0.0], |a, p| {
                [a[0] + p[0] / n as f64, a[1] + p[1] / n as f64]
            });
            assert!(mean[0].abs() < 1e-12 && mean[1].abs() < 1e-12);
        }
        assert_eq!(SampleLattice::new(1).offsets(), vec![[0.0, 0.0]]);
        // 64 samples: a raster 8× finer turned by atan(1/7) ≈ 8.1°.
        assert_eq!(SampleLattice::new(64).lattice_from_pixel, [[9, -1], [1, 7]]);
        // Not a square: still one sample per row and column.
        let s = SampleLattice::new(10).offsets();
        let mut ys: Vec<i64> = s
            .iter()
            .map(|p| ((p[1] + 0.5) * 10.0).floor() as i64)
            .collect();
        ys.sort();
        assert_eq!(ys, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn lattice_map_sends_every_sample_to_distinct_integer_coordinates() {
        for n in [1u32, 7, 10, 64, 100] {
            let lat = SampleLattice::new(n);
            let offs = lat.offsets();
            // Back from lattice coordinates to the image raster: q = origin + E·c / n, E = inverse map.
            let m = lat.lattice_from_pixel;
            let det = (m[0][0] * m[1][1] - m[0][1] * m[1][0]) as f64;
            assert_eq!(
                det.abs(),
                n as f64,
                "n = {n}: the lattice has n points per pixel"
            );
            let inv = |c: [i64; 2]| {
                let (a, b) = (c[0] as f64, c[1] as f64);
                [
                    (m[1][1] as f64 * a - m[0][1] as f64 * b) / det,
                    (-m[1][0] as f64 * a + m[0][0] as f64 * b) / det,
                ]
            };
            let mut seen = std::collections::BTreeSet::new();
            for (px, py) in [(0i64, 0i64), (3, 0), (0, 5), (2, 7)] {
                let base = lat.of_pixel(px, py);
                for (t, d) in lat.d.iter().enumerate() {
                    let c = [base[0] + d[0], base[1] + d[1]];
                    assert!(
                        seen.insert(c),
                        "n = {n}: two samples share lattice coordinates"
                    );
                    // The lattice origin is the first sample position of pixel (0, 0): (½n, ½n).
                    let q = inv(c);
                    let o = 0.5 / n as f64;
                    let expect = [
                        px as f64 + offs[t][0] + 0.5 - o,
                        py as f64 + offs[t][1] + 0.5 - o,
                    ];
                    assert!(
                        (q[0] - expect[0]).abs() < 1e-9 && (q[1] - expect[1]).abs() < 1e-9,
                        "n = {n}, pixel ({px}, {py}), sample {t}: {q:?} vs {expect:?}"
                    );
                }
            }
            let (lo, hi) = lat.tile_extent(4);
            for py in 0..4 {
                for px in 0..4 {
                    let base = lat.of_pixel(px, py);
                    for d in &lat.d {
                        for a in 0..2 {
                            assert!((lo[a]..=hi[a]).contains(&(base[a] + d[a])));
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn edge_pixels_are_the_3x3_neighbourhood_of_a_surface_change_or_a_feature_line() {
        let (w, h) = (8, 6);
        let mut surface = vec![1u32; w * h];
        for y in 0..h {
            for x in 5..w {
                surface[y * w + x] = 2;
            }
        }
        let mut lines = vec![0u8; w * h];
        lines[w + 1] = 1;
        let edge = edge_pixels(w, h, &surface, &lines);
        for y in 0..h {
            for x in 0..w {
                let near_change = (4..=5).contains(&x);
                let near_line = x <= 2 && y <= 2;
                assert_eq!(edge[y * w + x], near_change || near_line, "({x}, {y})");
            }
        }
        assert_eq!(edge_tiles(w, h, &edge, 4), vec![[0, 0], [4, 0], [4, 4]]);
    }

    #[test]
    fn samples_across_an_edge_take_the_neighbouring_centre_shade_or_the_fallback() {
        let surface = [1u32, 1, 2, 1, 1, 2, 0, 0, 0];
        let shade = [0.1f32, 0.2, 0.9, 0.3, 0.4, 0.7, 0.0, 0.0, 0.0];
        let img = CentreImage {
            width: 3,
            height: 3,
            shade: &shade,
            surface: &surface,
            sky: 5.0,
        };
        assert_eq!(img.sample_value(1, 1, 1, || -1.0), 0.4);
        assert!((img.sample_value(1, 1, 2, || -1.0) - 0.8).abs() < 1e-6);
        assert_eq!(img.sample_value(1, 1, 0, || -1.0), 5.0);
        assert_eq!(img.sample_value(1, 1, 3, || -1.0), -1.0);
        assert_eq!(img.interior_value(7), 5.0);
    }

    #[test]
    fn resolve_averages_each_edge_pixel_over_its_own_samples_in_its_slot() {
        // A 4 × 2 image in one 4-px tile; pixel (1, 0) is an edge pixel whose samples right of its centre
        // see triangle 1 (surface 2), the rest triangle 0 (surface 1); pixel (2, 1) sees the sky at every
        // sample; the others are interior.
        let lat = SampleLattice::new(16);
        let offs = lat.offsets();
        let (lo, hi) = lat.tile_extent(4);
        let slot_origin = [3i64, 1];
        let width = (hi[0] - lo[0] + 1 + 5) as usize;
        let height = (hi[1] - lo[1] + 1 + 2) as usize;
        let mut ids = vec![u32::MAX; width * height];
        let mut put = |px: i64, py: i64, id_of: &dyn Fn([f64; 2]) -> u32| {
            let c = lat.of_pixel(px, py);
            for (d, o) in lat.d.iter().zip(&offs) {
                let x = c[0] + d[0] - lo[0] + slot_origin[0];
                let y = c[1] + d[1] - lo[1] + slot_origin[1];
                ids[y as usize * width + x as usize] = id_of(*o);
            }
        };
        put(1, 0, &|o| if o[0] > 0.0 { 2 } else { 1 });
        put(2, 1, &|_| 0);
        let surface = [1u32, 1, 2, 2, 1, 1, 0, 2];
        let shade = [0.2f32, 0.2, 0.6, 0.6, 0.2, 0.2, 0.0, 0.6];
        let image = CentreImage {
            width: 4,
            height: 2,
            shade: &shade,
            surface: &surface,
            sky: 3.0,
        };
        let mut edge = vec![false; 8];
        edge[1] = true;
        edge[6] = true;
        let atlas = Atlas {
            ids: &ids,
            width,
            extent_min: lo,
        };
        let out = atlas.resolve_tile(&lat, [0, 0], 4, slot_origin, &edge, &image, |t| {
            ([1, 2][t], -1.0)
        });
        assert_eq!(out.len(), 2);
        // Half the samples on each surface: (0.2 + 0.6) / 2; pixel (1, 0) sees surface 2 at its right
        // neighbour's centre (0.6) and surface 1 at its own (0.2).
        assert_eq!(out[0].0, 1);
        assert!((out[0].1 - 0.4).abs() < 1e-6, "{}", out[0].1);
        assert_eq!(out[1], (6, 3.0));
    }

    #[test]
    fn sample_pattern_is_stratified_in_cells_rows_and_columns() {
        let s = sample_offsets(64);
        assert_eq!(s.len(), 64);
        let mut xs: Vec<i64> = s
            .iter()
            .map(|p| ((p[0] + 0.5) * 64.0).floor() as i64)
            .collect();
        let mut ys: Vec<i64> = s
            .iter()
            .map(|p| ((p[1] + 0.5) * 64.0).floor() as i64)
            .collect();
        xs.sort();
        ys.sort();
        assert_eq!(xs, (0..64).collect::<Vec<_>>());
        assert_eq!(ys, (0..64).collect::<Vec<_>>());
        let mut cells: Vec<(i64, i64)> = s
            .iter()
            .map(|p| {
                (
                    ((p[0] + 0.5) * 8.0).floor() as i64,
                    ((p[1] + 0.5) * 8.0).floor() as i64,
                )
            })
            .collect();
        cells.sort();
        cells.dedup();
        assert_eq!(cells.len(), 64);
        let mean = s
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / 64.0, a[1] + p[1] / 64.0]);
        assert!(mean[0].abs() < 1e-12 && mean[1].abs() < 1e-12);
        assert_eq!(sample_offsets(1), vec![[0.0, 0.0]]);
        assert!(sample_offsets(10).len() >= 10);
    }
}

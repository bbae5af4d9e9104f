// rigcal camera: the coverage pass. The scene is rasterised into the coverage atlas, whose texel centres are
// the sub-pixel samples (a rank-1 lattice) of the edge pixels of one tile per slot (see
// src/sensors/camera/coverage.rs); each sample records the nearest triangle it sees (1 + its index; the
// cleared 0 is the sky). Shading is not repeated here: the resolve gives each sample the centre-pass shade of
// its surface.

struct Tile {
    // clip.x = dot(clip_x.xyz, p), clip.y = dot(clip_y.xyz, p), clip.z = near, clip.w = p.z (reverse-Z).
    clip_x: vec4<f32>,
    clip_y: vec4<f32>,
    // x = near plane (m).
    near: vec4<f32>,
};

@group(0) @binding(0) var<uniform> tile: Tile;

struct VertexIn {
    // Optical frame (x right, y down, z forward), metres.
    @location(0) position: vec3<f32>,
    @location(1) triangle: u32,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) @interpolate(flat) triangle: u32,
};

@vertex
fn vs_coverage(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = vec4<f32>(dot(tile.clip_x.xyz, v.position), dot(tile.clip_y.xyz, v.position), tile.near.x, v.position.z);
    out.triangle = v.triangle;
    return out;
}

@fragment
fn fs_coverage(inp: VertexOut) -> @location(0) u32 {
    return inp.triangle;
}

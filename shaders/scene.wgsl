// rigcal camera: scene shading in the camera optical frame (x right, y down, z forward, metres).
//
// Shading is decoupled from coverage. The centre pass (`fs_centre`, after a depth pre-pass, depth compare
// Equal) shades the visible surface once at every pixel centre and writes shade, surface id, depth and
// target id. The sub-pixel samples of edge pixels are rasterised by coverage.wgsl, which records only the
// triangle each sample sees; the resolve (src/sensors/camera/coverage.rs) gives each sample the centre shade
// of its surface — at its own pixel, or across an edge at the neighbouring pixels whose centres lie on that
// surface — and the box-filter mean over the pixel's area.

struct Pass {
    // x_clip = proj.x * x + proj.z * z, y_clip = proj.y * y + proj.w * z, z_clip = near, w_clip = z.
    proj: vec4<f32>,
    // light_clip = light_from_optical * (p, 1): orthographic sun view, xy in [-1, 1], z in [0, 1].
    light_from_optical: mat4x4<f32>,
    // Unit vector towards the sun (optical frame), w = sun irradiance.
    sun: vec4<f32>,
    // x = sky irradiance E_sky (= π × the sky's radiance), y = sky background value, z unused, w = near plane (m).
    sky: vec4<f32>,
    // x = shadow-map texel size in light clip units, y = normal offset (m), z = constant depth bias.
    shadow: vec4<f32>,
    // xyz = unit vector up (the vehicle's +z) in the optical frame.
    up: vec4<f32>,
    // xyz = π × the radiance of the lower hemisphere (the ground's bounce ρ_g · E_g), linear RGB.
    below: vec4<f32>,
};

struct Material {
    base_color: vec4<f32>,
    // x = metallic, y = roughness, z = 1 if a base-colour texture is bound.
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> pass_u: Pass;
@group(0) @binding(1) var shadow_map: texture_depth_2d;
@group(0) @binding(2) var shadow_sampler: sampler_comparison;
// The split-sum environment BRDF (src/sensors/camera/render/env_brdf.rs): ENV_BRDF_SIZE² nodes, row-major by
// roughness then n·v, each (A, B, 0, 0).
@group(0) @binding(3) var<uniform> env_brdf_table: array<vec4<f32>, 1024>;
const ENV_BRDF_SIZE: u32 = 32u;
@group(1) @binding(0) var<uniform> material: Material;
@group(1) @binding(1) var base_tex: texture_2d<f32>;
@group(1) @binding(2) var base_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) target_id: u32,
    @location(4) surface: u32,
};

struct VertexOut {
    @invariant @builtin(position) clip: vec4<f32>,
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) @interpolate(flat) target_id: u32,
    @location(4) @interpolate(flat) surface: u32,
};

const PI: f32 = 3.14159265358979;
// Rec. 709 / sRGB luminance weights of linear RGB: the mono CCD's spectral response.
const LUMA: vec3<f32> = vec3<f32>(0.2126, 0.7152, 0.0722);

fn clip_from_optical(p: vec3<f32>) -> vec4<f32> {
    let pr = pass_u.proj;
    return vec4<f32>(pr.x * p.x + pr.z * p.z, pr.y * p.y + pr.w * p.z, pass_u.sky.w, p.z);
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = clip_from_optical(v.position);
    out.pos = v.position;
    out.normal = v.normal;
    out.uv = v.uv;
    out.target_id = v.target_id;
    out.surface = v.surface;
    return out;
}

// Fraction of the sun visible from `p`: one hardware 2×2 PCF tap of the comparison sampler.
fn sun_visibility(p: vec3<f32>, n: vec3<f32>) -> f32 {
    let offset_p = p + n * pass_u.shadow.y;
    let lc = pass_u.light_from_optical * vec4<f32>(offset_p, 1.0);
    let uv = vec2<f32>(lc.x * 0.5 + 0.5, 0.5 - lc.y * 0.5);
    if (uv.x < 0.0 || uv.x > 1.0 || uv.y < 0.0 || uv.y > 1.0 || lc.z > 1.0) {
        return 1.0;
    }
    return textureSampleCompareLevel(shadow_map, shadow_sampler, uv, lc.z - pass_u.shadow.z);
}

fn ggx_specular(n: vec3<f32>, v: vec3<f32>, l: vec3<f32>, f0: vec3<f32>, roughness: f32) -> vec3<f32> {
    let h = normalize(v + l);
    let n_l = max(dot(n, l), 0.0);
    let n_v = max(dot(n, v), 1e-4);
    let n_h = max(dot(n, h), 0.0);
    let v_h = max(dot(v, h), 0.0);
    let a = max(roughness * roughness, 1e-3);
    let a2 = a * a;
    let d_den = n_h * n_h * (a2 - 1.0) + 1.0;
    let d = a2 / (PI * d_den * d_den);
    let k = a * 0.5;
    let g = (n_l / (n_l * (1.0 - k) + k)) * (n_v / (n_v * (1.0 - k) + k));
    let f = f0 + (vec3<f32>(1.0) - f0) * pow(1.0 - v_h, 5.0);
    return d * g * f / max(4.0 * n_l * n_v, 1e-4);
}

// The split-sum environment BRDF: the directional albedo F0·A + B of `ggx_specular`'s lobe at this roughness
// and view angle, bilinear in the table integrated on the CPU.
fn env_brdf(f0: vec3<f32>, roughness: f32, n_v: f32) -> vec3<f32> {
    let last = f32(ENV_BRDF_SIZE - 1u);
    let x = clamp(n_v, 0.0, 1.0) * last;
    let y = clamp(roughness, 0.0, 1.0) * last;
    let x0 = min(u32(x), ENV_BRDF_SIZE - 2u);
    let y0 = min(u32(y), ENV_BRDF_SIZE - 2u);
    let fx = x - f32(x0);
    let fy = y - f32(y0);
    let i = y0 * ENV_BRDF_SIZE + x0;
    let row0 = mix(env_brdf_table[i].xy, env_brdf_table[i + 1u].xy, fx);
    let row1 = mix(env_brdf_table[i + ENV_BRDF_SIZE].xy, env_brdf_table[i + ENV_BRDF_SIZE + 1u].xy, fx);
    let ab = mix(row0, row1, fy);
    return f0 * ab.x + vec3<f32>(ab.y);
}

// The shade of a pixel centre, and what the CPU needs to add the near field's occluders to it
// (src/sensors/camera/render/near_field.rs): ΔY = −sun·(1 − V) − sky_cov·covered.x − below_cov·covered.y
// + diffuse·bounce + occluder_mean·(spec_up·covered.x + spec_down·covered.y).
struct Shade {
    // Luminance of the open field (sun past the shadow map's casters, sky and ground unoccluded).
    y: f32,
    // Luminance of the sun term (past the shadow map's casters).
    sun: f32,
    // ∂Y/∂(cosine-weighted share of the upper / lower hemisphere), diffuse and specular.
    sky_cov: f32,
    below_cov: f32,
    // Luminance-weighted diffuse albedo.
    diffuse: f32,
    // The specular ambient's weight on what covers the upper / lower hemisphere, per unit share.
    spec_up: f32,
    spec_down: f32,
    // Shading normal, turned towards the camera.
    normal: vec3<f32>,
};

// Linear irradiance at the sensor for a surface point, in the units of the scenario's `Lighting`
// (π × radiance: a white Lambertian surface facing the sun reads sun + sky irradiance). Light transport
// (docs/camera.md): the sun (shadow-mapped, GGX + Lambert), the uniform sky above the horizon and the ground's
// bounce below it, split by the normal's tilt, and their specular reflection through the split-sum
// environment BRDF — the open field. The near field's occluders are added on the CPU from `Shade`.
fn shade(inp: VertexOut, lod: f32) -> Shade {
    var base = material.base_color.rgb;
    // Sampled in uniform control flow (untextured materials bind a 1×1 white texture): lavapipe (Mesa 22.3)
    // leaks ≈ 4 MB of host memory per frame for a textureSampleLevel inside a divergent branch
    // (`cargo bench --bench corpus -- memory`).
    let texel = textureSampleLevel(base_tex, base_sampler, inp.uv, lod).rgb;
    if (material.params.z > 0.5) {
        base = base * texel;
    }
    let metallic = clamp(material.params.x, 0.0, 1.0);
    let roughness = clamp(material.params.y, 0.02, 1.0);
    let v = normalize(-inp.pos);
    var n = normalize(inp.normal);
    if (dot(n, v) < 0.0) {
        n = -n;
    }
    let l = pass_u.sun.xyz;
    let n_l = max(dot(n, l), 0.0);
    let diffuse = base * (1.0 - metallic);
    let f0 = mix(vec3<f32>(0.04), base, metallic);
    let up = pass_u.up.xyz;
    let sky = vec3<f32>(pass_u.sky.x);
    let below = pass_u.below.xyz;
    let tilt = clamp(dot(n, up), -1.0, 1.0);
    let ambient = sky * (0.5 + 0.5 * tilt) + below * (0.5 - 0.5 * tilt);
    // The sky's share of the specular lobe: the mirror direction's side of the horizon for a smooth surface,
    // the diffuse split for a rough one.
    let mirror = reflect(-v, n);
    let sky_share = mix(smoothstep(-0.1, 0.1, dot(mirror, up)), 0.5 + 0.5 * tilt, roughness);
    let n_v = max(dot(n, v), 1e-4);
    let env = sky * sky_share + below * (1.0 - sky_share);
    let spec_albedo = env_brdf(f0, roughness, n_v);
    var radiance_pi = diffuse * ambient + spec_albedo * env;
    var sun_term = vec3<f32>(0.0);
    if (n_l > 0.0) {
        let vis = sun_visibility(inp.pos, n);
        let spec = ggx_specular(n, v, l, f0, roughness) * PI;
        sun_term = (diffuse + spec) * (pass_u.sun.w * n_l * vis);
    }
    var out: Shade;
    out.y = dot(radiance_pi + sun_term, LUMA);
    out.sun = dot(sun_term, LUMA);
    // Per unit share of each hemisphere: the sky's share of the specular lobe spread over the upper share.
    let open_up = 0.5 + 0.5 * tilt;
    let open_down = 0.5 - 0.5 * tilt;
    var spec_up = 0.0;
    var spec_down = 0.0;
    if (open_up > 1e-4) {
        spec_up = sky_share / open_up;
    }
    if (open_down > 1e-4) {
        spec_down = (1.0 - sky_share) / open_down;
    }
    out.sky_cov = dot(diffuse + spec_albedo * spec_up, LUMA) * pass_u.sky.x;
    out.below_cov = dot((diffuse + spec_albedo * spec_down) * below, LUMA);
    out.diffuse = dot(diffuse, LUMA);
    let spec_luma = dot(spec_albedo, LUMA);
    out.spec_up = spec_luma * spec_up;
    out.spec_down = spec_luma * spec_down;
    out.normal = n;
    return out;
}

// Octahedral encoding of a unit vector.
fn octahedral(n: vec3<f32>) -> vec2<f32> {
    let m = n / (abs(n.x) + abs(n.y) + abs(n.z));
    if (m.z >= 0.0) {
        return m.xy;
    }
    return (vec2<f32>(1.0) - abs(m.yx)) * select(vec2<f32>(-1.0), vec2<f32>(1.0), m.xy >= vec2<f32>(0.0));
}

// Mip level of the base-colour texture for a pixel footprint (must be called in uniform control flow).
fn texture_lod(uv: vec2<f32>) -> f32 {
    let size = vec2<f32>(textureDimensions(base_tex));
    let dx = dpdx(uv) * size;
    let dy = dpdy(uv) * size;
    let rho = max(dot(dx, dx), dot(dy, dy));
    return max(0.5 * log2(max(rho, 1e-12)), 0.0);
}

struct CentreOut {
    @location(0) shade_surface: vec4<f32>,
    @location(1) depth: vec4<f32>,
    @location(2) target_id: vec4<u32>,
    // (sun, sky_cov, below_cov, diffuse) and (spec_up, spec_down, octahedral normal): see `Shade`.
    @location(3) near_a: vec4<f32>,
    @location(4) near_b: vec4<f32>,
};

@fragment
fn fs_centre(inp: VertexOut) -> CentreOut {
    let lod = texture_lod(inp.uv);
    var out: CentreOut;
    let s = shade(inp, lod);
    out.shade_surface = vec4<f32>(s.y, f32(inp.surface), 0.0, 0.0);
    out.near_a = vec4<f32>(s.sun, s.sky_cov, s.below_cov, s.diffuse);
    out.near_b = vec4<f32>(s.spec_up, s.spec_down, octahedral(s.normal));
    out.depth = vec4<f32>(inp.pos.z, 0.0, 0.0, 0.0);
    out.target_id = vec4<u32>(inp.target_id, 0u, 0u, 0u);
    return out;
}

// Feature edges (every surface boundary, silhouette and crease), drawn as lines: the edge mask grows them by a
// pixel, so even a sliver thinner than a pixel that no centre sees gets sub-pixel samples.
@fragment
fn fs_edge_line() -> @location(0) vec4<f32> {
    return vec4<f32>(1.0, 0.0, 0.0, 0.0);
}

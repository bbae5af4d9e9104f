// rigcal camera: depth-only sun shadow map. Positions are in the camera optical frame; `light_from_optical`
// is the orthographic sun view (xy in [-1, 1], z in [0, 1], 0 = nearest the sun).

struct Light {
    light_from_optical: mat4x4<f32>,
};

@group(0) @binding(0) var<uniform> light: Light;

@vertex
fn vs_shadow(@location(0) position: vec3<f32>) -> @builtin(position) vec4<f32> {
    return light.light_from_optical * vec4<f32>(position, 1.0);
}

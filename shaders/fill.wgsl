// rigcal camera benchmark: the fill-rate floor. One full-screen triangle per sample pass, a constant
// fragment, additively blended into the same R32Float accumulator the camera uses.

struct Fill {
    value: vec4<f32>,
};

@group(0) @binding(0) var<uniform> fill: Fill;

@vertex
fn vs_fill(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let x = f32(i32(i & 1u) * 4 - 1);
    let y = f32(i32(i >> 1u) * 4 - 1);
    return vec4<f32>(x, y, 0.0, 1.0);
}

@fragment
fn fs_fill() -> @location(0) vec4<f32> {
    return fill.value;
}

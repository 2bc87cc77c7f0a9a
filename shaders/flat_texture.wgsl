// Flat textures (src/gpu/texture.rs `flat_texture`): a tensor's values 4 to a texel in rows of
// `per_row` texels, which llvmpipe loads as whole vectors where it loads storage buffers one lane
// and one component at a time. Past the tensor's last element they hold anything.

// Texel q: elements 4q .. 4q + 3.
fn flat_texel(t: texture_storage_2d<rgba32float, read>, q: u32, per_row: u32) -> vec4<f32> {
    return textureLoad(t, vec2<i32>(i32(q % per_row), i32(q / per_row)));
}

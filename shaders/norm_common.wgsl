// Shared by norm.wgsl and norm_texture.wgsl: the parameter block and the index helpers.

struct Params {
    rows: u32,    // number of rows (all leading dimensions flattened)
    dim: u32,     // row length (the normalised / softmaxed axis)
    eps: f32,
    affine: u32,  // layer norm: 0 plain, 1 gamma and beta per feature, 2 adaLN modulation per item
    tokens: u32,  // rows per batch item (the adaLN scale/shift and the gate are per item)
    with_base: u32,  // gated_residual: 1 to add in0
    texels_per_row: u32, // texture kernels: texel q of a flat tensor is (q % this, q / this)
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;

fn index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 64u;
}

// The per-item vector index of element i of a [B, tokens, dim] tensor: item * dim + feature.
fn channel(i: u32) -> u32 {
    return (i / (p.tokens * p.dim)) * p.dim + i % p.dim;
}

// The gated residual kernel takes 4 elements of [B, tokens, dim] per invocation: when dim is a
// multiple of 4 those share one row, so the index arithmetic runs once.
fn first_of_four(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return 4u * index(gid, groups);
}

fn shares_row(first: u32) -> bool {
    return p.dim % 4u == 0u && first + 3u < p.rows * p.dim;
}

// Offset of row r's batch item in a [B, dim] per-item vector.
fn item_base(r: u32) -> u32 {
    return (r / max(p.tokens, 1u)) * p.dim;
}

// The kernels with one invocation c per (batch item, texel of 4 features) of a [B, D] result
// (D a multiple of 4), summing over the item's tokens: how many invocations there are, the row
// of the item's token t, and the flat texel of c's features in that row.
fn item_texel_count() -> u32 {
    return (p.rows / p.tokens) * (p.dim / 4u);
}

fn item_token_row(c: u32, t: u32) -> u32 {
    return (c / (p.dim / 4u)) * p.tokens + t;
}

fn item_token_texel(c: u32, t: u32) -> u32 {
    return item_token_row(c, t) * (p.dim / 4u) + c % (p.dim / 4u);
}

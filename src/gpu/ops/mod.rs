//! GPU ops, one file per family: the WGSL wrapper, a plain Rust CPU reference and the pieces the
//! tape's backward pass needs.

pub mod elementwise;
pub mod matmul;
#[cfg(test)]
mod matmul_codegen;
pub mod reduce;
pub mod norm;
pub mod shape;
pub mod attention;
pub mod ppo;

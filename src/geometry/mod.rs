//! Object geometry: triangle meshes, OBJ import, the 15-object catalogue, point queries (nearest
//! surface point, inside test), BPS features, signed distance.

pub mod bps;
pub mod mesh;
pub mod objects;
pub mod query;
pub mod sdf;

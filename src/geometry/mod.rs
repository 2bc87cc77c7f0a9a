//! Object geometry: triangle meshes, OBJ import, the 15-object catalogue, BPS features, signed distance.

pub mod mesh;
pub mod objects;

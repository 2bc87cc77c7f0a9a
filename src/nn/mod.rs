//! Neural-network building blocks on the GPU engine: linear, norms, attention, MLP, embeddings, DiT.
//!
//! Layers hold [`params::ParamId`]s into one [`params::ParamStore`] (built with a seeded
//! [`params::Builder`]); a forward pass runs on a [`params::Graph`] (tape + bound parameters).

pub mod attention;
pub mod dit;
pub mod embeddings;
pub mod init;
pub mod linear;
pub mod mlp;
pub mod norm;
pub mod params;
pub mod parity;

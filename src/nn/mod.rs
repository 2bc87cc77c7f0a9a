//! Neural-network building blocks on the GPU engine: linear, norms, attention, MLP, embeddings, DiT.

pub mod parity;

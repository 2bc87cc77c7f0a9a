//! Support shared by the nn integration tests.

#[allow(dead_code)] // each test binary uses a different part of the reference
pub mod dit_reference;

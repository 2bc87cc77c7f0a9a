//! Support shared by the nn integration tests.

pub mod dit_reference;

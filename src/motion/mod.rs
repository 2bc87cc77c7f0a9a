//! Human motion: skeleton, rotations, forward kinematics, the frame vector, key actions and
//! the conversion to simulator body states.

pub mod features;
pub mod fk;
pub mod keyactions;
pub mod kinematics;
pub mod rotation;
pub mod skeleton;
#[cfg(test)]
mod test_support;

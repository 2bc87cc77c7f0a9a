//! Procedural human-object interaction sequences in the layout of FullBodyManipulation (DATA.md,
//! "Synthetic interactions"): a subject starts 0.3-1.0 m from an object (as in OMOMO, so the
//! 120-frame test window from frame 0 holds the interaction), steps up to it, grasps it,
//! lifts/carries, pushes, pulls or rotates it along a waypoint path, puts it down and steps back. Every frame is built
//! through forward kinematics, so bone lengths are exact; stance feet are planted; palms lie on
//! the object's surface while in contact.

pub mod body;
pub mod gait;
pub mod generate;
pub mod grasp;
pub mod ik;
pub mod library;
pub mod object;
pub mod path;
pub mod plan;
pub mod prompts;
pub mod sequence;
pub mod subjects;

pub use generate::{generate_sequence, generate_splits, write_dataset, GENERATOR};
pub use library::ObjectLibrary;
pub use plan::DEFAULT_SEQUENCES;

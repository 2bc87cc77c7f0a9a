//! Forward kinematics: local joint rotations + root translation -> global joint positions and
//! rotations. The palms (22, 23) have no rotation of their own; they move rigidly with the wrists.

use super::skeleton::{Skeleton, NUM_JOINTS, NUM_ROT_JOINTS, PARENTS};
use glam::{Quat, Vec3};

/// One posed body: global positions of all 24 joints and global rotations of the 22 rotating ones.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalPose {
    pub positions: [Vec3; NUM_JOINTS],
    pub rotations: [Quat; NUM_ROT_JOINTS],
}

/// Global rotation that drives joint `j`'s own frame (the palms use their wrist's).
pub fn rotation_joint(j: usize) -> usize {
    if j < NUM_ROT_JOINTS { j } else { PARENTS[j].unwrap_or(0) }
}

/// `local[j]` rotates joint j's frame relative to its parent's (`local[0]` is the root orientation);
/// `root` is the pelvis position in the world.
pub fn forward(skel: &Skeleton, root: Vec3, local: &[Quat; NUM_ROT_JOINTS]) -> GlobalPose {
    let mut rotations = [Quat::IDENTITY; NUM_ROT_JOINTS];
    let mut positions = [Vec3::ZERO; NUM_JOINTS];
    positions[0] = root;
    rotations[0] = local[0].normalize();
    for j in 1..NUM_JOINTS {
        let parent = PARENTS[j].unwrap_or(0);
        let parent_rot = rotations[rotation_joint(parent)];
        positions[j] = positions[parent] + parent_rot * skel.offsets[j];
        if j < NUM_ROT_JOINTS {
            rotations[j] = (parent_rot * local[j]).normalize();
        }
    }
    GlobalPose { positions, rotations }
}

//! Forward kinematics: local joint rotations + root translation -> global joint positions and
//! rotations. The palms (22, 23) have no rotation of their own; they move rigidly with the wrists.

use super::features::Frame;
use super::rotation::quat_from_mat3;
use super::skeleton::{Skeleton, NUM_JOINTS, NUM_ROT_JOINTS, PARENTS};
use glam::{Quat, Vec3};

/// One posed body: global positions of all 24 joints and global rotations of the 22 rotating ones.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalPose {
    pub positions: [Vec3; NUM_JOINTS],
    pub rotations: [Quat; NUM_ROT_JOINTS],
}

impl GlobalPose {
    /// The body of a decoded frame (joint positions and global rotations), e.g. to get the local
    /// rotations of a reference frame with [`inverse`].
    pub fn from_frame(frame: &Frame) -> GlobalPose {
        GlobalPose { positions: frame.joint_pos, rotations: frame.joint_rot.map(quat_from_mat3) }
    }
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

/// Inverse kinematics in the sense of "global -> local": the root translation and the local
/// rotations (`local[j] = global[parent]⁻¹ · global[j]`, `local[0] = global[0]`) that
/// [`forward`] turns back into `pose`. Positions other than the root are not read: they follow
/// from the skeleton, so a pose whose bone lengths differ from the skeleton's comes back with the
/// skeleton's lengths.
pub fn inverse(pose: &GlobalPose) -> (Vec3, [Quat; NUM_ROT_JOINTS]) {
    let g = &pose.rotations;
    let local = std::array::from_fn(|j| match PARENTS[j] {
        None => g[j].normalize(),
        Some(parent) => (g[parent].normalize().conjugate() * g[j].normalize()).normalize(),
    });
    (pose.positions[0], local)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::test_support::Rng;
    use crate::motion::skeleton::BodyShape;

    fn random_skeleton(rng: &mut Rng) -> Skeleton {
        Skeleton::from_shape(BodyShape {
            height_m: rng.range(1.55, 1.9),
            leg: rng.range(0.9, 1.1),
            arm: rng.range(0.9, 1.1),
            width: rng.range(0.9, 1.1),
        })
    }

    fn same_rotation(a: Quat, b: Quat) -> bool {
        a.dot(b).abs() > 1.0 - 1e-5
    }

    #[test]
    fn rest_pose_reproduces_rest_positions() {
        let skel = Skeleton::neutral();
        let root = Vec3::new(0.3, -1.0, 0.95);
        let pose = forward(&skel, root, &[Quat::IDENTITY; NUM_ROT_JOINTS]);
        for (p, r) in pose.positions.iter().zip(skel.rest_positions()) {
            assert!((*p - (root + r)).length() < 1e-6);
        }
    }

    #[test]
    fn forward_of_inverse_and_inverse_of_forward_are_identities() {
        let mut rng = Rng::new(11);
        for _ in 0..100 {
            let skel = random_skeleton(&mut rng);
            let root = rng.vec3(2.0);
            let local: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|_| rng.rotation());
            let pose = forward(&skel, root, &local);
            // IK ∘ FK = identity on local rotations.
            let (root_back, local_back) = inverse(&pose);
            assert_eq!(root_back, root);
            for j in 0..NUM_ROT_JOINTS {
                assert!(same_rotation(local_back[j], local[j]), "joint {j}");
            }
            // FK ∘ IK = identity on the global pose.
            let again = forward(&skel, root_back, &local_back);
            for j in 0..NUM_JOINTS {
                assert!((again.positions[j] - pose.positions[j]).length() < 1e-5, "joint {j}");
            }
            for j in 0..NUM_ROT_JOINTS {
                assert!(same_rotation(again.rotations[j], pose.rotations[j]), "joint {j}");
            }
        }
    }

    #[test]
    fn inverse_recovers_independent_global_rotations() {
        // Global rotations drawn independently of any local pose: IK then FK must give them back.
        let mut rng = Rng::new(12);
        let skel = random_skeleton(&mut rng);
        let rotations: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|_| rng.rotation());
        let given = GlobalPose { positions: [Vec3::new(0.0, 0.0, 1.0); NUM_JOINTS], rotations };
        let (root, local) = inverse(&given);
        let pose = forward(&skel, root, &local);
        for (j, (got, want)) in pose.rotations.iter().zip(&rotations).enumerate() {
            assert!(same_rotation(*got, *want), "joint {j}");
        }
        // Bones follow the skeleton: each child sits at its parent plus the parent-rotated offset.
        for (j, parent) in PARENTS.iter().enumerate().skip(1) {
            let parent = parent.expect("non-root");
            let expected = pose.positions[parent] + rotations[rotation_joint(parent)] * skel.offsets[j];
            assert!((pose.positions[j] - expected).length() < 1e-5, "joint {j}");
        }
    }

    #[test]
    fn local_rotations_come_back_from_a_frame_vector() {
        let mut rng = Rng::new(14);
        let skel = random_skeleton(&mut rng);
        let local: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|_| rng.rotation());
        let pose = forward(&skel, Vec3::new(1.0, 2.0, 0.9), &local);
        let frame = Frame {
            obj_pos: Vec3::ZERO,
            obj_rot: glam::Mat3::IDENTITY,
            joint_pos: pose.positions,
            joint_rot: pose.rotations.map(glam::Mat3::from_quat),
            contact: [0.0; 4],
        };
        let decoded = Frame::from_vector(&frame.to_vector()).expect("220 floats");
        let (root, back) = inverse(&GlobalPose::from_frame(&decoded));
        assert_eq!(root, pose.positions[0]);
        for j in 0..NUM_ROT_JOINTS {
            assert!(back[j].dot(local[j]).abs() > 1.0 - 1e-5, "joint {j}");
        }
    }

    #[test]
    fn palms_move_rigidly_with_their_wrists() {
        let mut rng = Rng::new(13);
        let skel = Skeleton::neutral();
        let local: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|_| rng.small_rotation(1.0));
        let pose = forward(&skel, Vec3::ZERO, &local);
        for (palm, wrist) in [(22, 20), (23, 21)] {
            let d = pose.positions[palm] - pose.positions[wrist];
            assert!((d.length() - skel.bone_length(palm)).abs() < 1e-6);
            assert!((pose.rotations[wrist].inverse() * d - skel.offsets[palm]).length() < 1e-6);
            assert_eq!(rotation_joint(palm), wrist);
        }
    }
}

//! How deep the humanoid's colliders reach into the object's when both are posed as a reference
//! frame says. A reference that puts a knee inside a box cannot be tracked without pushing the box
//! away, so this is a feasibility measure of the data (`data check`), in the simulator's own
//! collision shapes.

use super::humanoid::HumanoidDesc;
use super::world::ObjectDesc;
use crate::motion::kinematics::SimState;
use crate::motion::skeleton::{joint, NUM_JOINTS};
use anyhow::{ensure, Result};
use glam::Vec3;
use rapier3d::parry::math::Pose;
use rapier3d::parry::query;
use rapier3d::parry::shape::{Shape, SharedShape};

/// Bodies whose contact with the object is intended: wrists and palms (the hand boxes).
pub const HAND_BODIES: [usize; 4] = [joint::LEFT_WRIST, joint::RIGHT_WRIST, joint::LEFT_PALM, joint::RIGHT_PALM];

/// The collision shapes of one humanoid and one object, ready to be posed.
pub struct OverlapProbe {
    /// (body, placement in the body frame, shape) of every humanoid collider.
    body_shapes: Vec<(usize, Vec3, Box<dyn Shape>)>,
    /// (placement in the object's rest frame, shape) of every object part.
    object_parts: Vec<(Pose, SharedShape)>,
}

impl OverlapProbe {
    pub fn new(humanoid: &HumanoidDesc, object: &ObjectDesc) -> Result<OverlapProbe> {
        ensure!(humanoid.bodies.len() == NUM_JOINTS, "humanoid has {} bodies, expected {NUM_JOINTS}", humanoid.bodies.len());
        let body_shapes = humanoid
            .bodies
            .iter()
            .enumerate()
            .flat_map(|(j, b)| b.geoms.iter().map(move |g| {
                let (at, shape) = g.shape();
                (j, at, shape)
            }))
            .collect();
        Ok(OverlapProbe { body_shapes, object_parts: object.parts_shapes()? })
    }

    /// Deepest penetration of each body into the object in `state` (m; 0 where they are apart).
    pub fn depths(&self, state: &SimState) -> [f32; NUM_JOINTS] {
        let object = Pose::from_parts(state.object.pos, state.object.rot);
        let parts: Vec<(Pose, &SharedShape)> = self.object_parts.iter().map(|(p, s)| (object * *p, s)).collect();
        let mut depth = [0.0f32; NUM_JOINTS];
        for (j, at, shape) in &self.body_shapes {
            let b = &state.bodies[*j];
            let pose = Pose::from_parts(b.pos + b.rot * *at, b.rot);
            for (part_pose, part) in &parts {
                // Every pair of convex primitives is supported by parry's default dispatcher.
                if let Ok(Some(c)) = query::contact(&pose, shape.as_ref(), part_pose, part.as_ref(), 0.0) {
                    depth[*j] = depth[*j].max(-c.dist);
                }
            }
        }
        depth
    }

}

/// The deepest of `depth` (from [`OverlapProbe::depths`]) over the bodies other than the hands,
/// and which body it is.
pub fn deepest_non_hand(depth: &[f32; NUM_JOINTS]) -> (f32, usize) {
    (0..NUM_JOINTS).filter(|j| !HAND_BODIES.contains(j)).map(|j| (depth[j], j)).fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
}

/// How deep each hand block (its wrist or palm half) reaches into the object: [left, right].
pub fn hand_depths(depth: &[f32; NUM_JOINTS]) -> [f32; 2] {
    [depth[joint::LEFT_WRIST].max(depth[joint::LEFT_PALM]), depth[joint::RIGHT_WRIST].max(depth[joint::RIGHT_PALM])]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::objects::{Primitive, Shape as PartShape};
    use crate::motion::kinematics::BodyState;
    use crate::motion::skeleton::Skeleton;
    use crate::sim::config::TaskConfig;
    use crate::sim::humanoid::Geom;
    use crate::sim::runs::standing_reference;
    use glam::Quat;

    /// Half side of the test cube (m): small enough to touch one body at a time.
    const HALF: f32 = 0.03;

    /// The standing neutral humanoid and a probe against a 6 cm cube.
    fn standing_with_cube() -> (OverlapProbe, SimState, HumanoidDesc) {
        let skel = Skeleton::neutral();
        let reference = standing_reference(&skel, None, 2, &TaskConfig::default());
        let part = Primitive { shape: PartShape::Cuboid { half_extents: Vec3::splat(HALF) }, center: Vec3::ZERO, rotation: Quat::IDENTITY };
        let cube = ObjectDesc { parts: vec![part], mass_kg: 1.0 };
        let probe = OverlapProbe::new(&reference.humanoid, &cube).unwrap();
        (probe, reference.states[0].clone(), (*reference.humanoid).clone())
    }

    #[test]
    fn a_cube_in_front_of_the_shin_overlaps_by_the_depth_it_was_placed_at() {
        let (probe, mut state, humanoid) = standing_with_cube();
        let Geom::Capsule { from, to, radius } = humanoid.bodies[joint::LEFT_KNEE].geoms[0] else { panic!("the shin is a capsule") };
        // The shin turned exactly upright; the cube halfway down it, its -x face `gap` ahead.
        let b = &mut state.bodies[joint::LEFT_KNEE];
        b.rot = Quat::from_rotation_arc((to - from).normalize(), -Vec3::Z);
        let mid = b.pos + b.rot * ((from + to) * 0.5);
        for (gap, want) in [(0.05, 0.0), (-0.01, 0.01), (-0.03, 0.03)] {
            state.object = BodyState { pos: mid + Vec3::X * (radius + gap + HALF), ..BodyState::REST };
            let depth = probe.depths(&state);
            assert!((depth[joint::LEFT_KNEE] - want).abs() < 1e-3, "gap {gap}: shin depth {} want {want}", depth[joint::LEFT_KNEE]);
            let others = (0..NUM_JOINTS).filter(|&j| j != joint::LEFT_KNEE).map(|j| depth[j]).fold(0.0f32, f32::max);
            assert_eq!(others, 0.0, "gap {gap}: only the shin touches the cube");
            assert_eq!(deepest_non_hand(&depth), if want > 0.0 { (depth[joint::LEFT_KNEE], joint::LEFT_KNEE) } else { (0.0, 0) });
        }
    }

    #[test]
    fn a_cube_in_the_hand_is_a_hand_overlap_only() {
        let (probe, mut state, humanoid) = standing_with_cube();
        // The cube's top 1 cm above the lowest point of the right palm body (fingers hang down).
        let b = &state.bodies[joint::RIGHT_PALM];
        let lowest = humanoid.bodies[joint::RIGHT_PALM]
            .geoms
            .iter()
            .map(|g| {
                let (at, shape) = g.shape();
                shape.compute_aabb(&Pose::from_parts(b.pos + b.rot * at, b.rot)).mins
            })
            .fold(Vec3::splat(f32::MAX), Vec3::min);
        let centre = (b.pos + b.rot * humanoid.bodies[joint::RIGHT_PALM].geoms[0].shape().0).truncate();
        state.object = BodyState { pos: centre.extend(lowest.z + 0.01 - HALF), ..BodyState::REST };
        let depth = probe.depths(&state);
        assert!(depth[joint::RIGHT_PALM] > 0.005, "palm depth {}", depth[joint::RIGHT_PALM]);
        assert_eq!(deepest_non_hand(&depth), (0.0, 0), "depths {depth:?}");
        assert_eq!(hand_depths(&depth), [0.0, depth[joint::RIGHT_WRIST].max(depth[joint::RIGHT_PALM])]);
    }
}

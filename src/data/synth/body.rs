//! One body pose from high-level inputs: base pose and posture (crouch + forward bend + lean) give
//! the pelvis and torso; leg IK puts the ankles on their foot targets; arm IK puts the wrists where
//! the palms must be (or lets the arms hang and swing). Global rotations are turned into local
//! ones and the frame is built by forward kinematics, so bone lengths are exactly the skeleton's.

use super::ik::Limb;
use super::path::BasePose;
use crate::motion::fk::{forward, GlobalPose};
use crate::motion::skeleton::{joint as J, Skeleton, NUM_ROT_JOINTS, PARENTS};
use glam::{Quat, Vec3};

/// Forward pitch of the whole torso at full bend (rad).
const BEND_PITCH_RAD: f32 = 1.35;
/// Pelvis drop at full bend as a fraction of the standing pelvis height (a deep squat).
const CROUCH_FRACTION: f32 = 0.52;
/// Pelvis moves back at full bend (fraction of body height / 1.70 m), for balance.
const BACK_SHIFT_M: f32 = 0.14;
/// Share of the torso pitch taken by pelvis, spine1, spine2, spine3 (cumulative), neck and head.
const PITCH_SHARES: [f32; 6] = [0.40, 0.60, 0.80, 1.0, 0.75, 0.55];
/// Leg IK never asks for more than this share of the full leg length (keeps a soft knee).
pub const LEG_REACH_SHARE: f32 = 0.995;
/// Shoulder abduction of a hanging arm away from the body (rad).
const HANG_ABDUCTION_RAD: f32 = 0.12;

/// How the trunk is held: `bend` in [0, 1] (0 upright, 1 deep squat with a strong forward bend)
/// plus an extra forward lean (rad, negative leans back).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Posture {
    pub bend: f32,
    pub lean_rad: f32,
}

impl Posture {
    pub fn lerp(self, other: Posture, s: f32) -> Posture {
        Posture { bend: self.bend + (other.bend - self.bend) * s, lean_rad: self.lean_rad + (other.lean_rad - self.lean_rad) * s }
    }

    fn pitch(&self) -> f32 {
        BEND_PITCH_RAD * self.bend + self.lean_rad
    }
}

/// A wrist target: position of the wrist joint and its global rotation (world).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WristGoal {
    pub pos: Vec3,
    pub rot: Quat,
}

impl WristGoal {
    /// The wrist goal that puts palm joint `palm_joint` at `palm` with wrist rotation `rot`.
    pub fn for_palm(skel: &Skeleton, palm_joint: usize, palm: Vec3, rot: Quat) -> WristGoal {
        WristGoal { pos: palm - rot * skel.offsets[palm_joint], rot }
    }

    pub fn blend(self, other: WristGoal, s: f32) -> WristGoal {
        WristGoal { pos: self.pos.lerp(other.pos, s), rot: self.rot.slerp(other.rot, s).normalize() }
    }
}

/// Per-frame pelvis placement before the legs are considered.
#[derive(Clone, Copy, Debug)]
pub struct Trunk {
    pub pelvis: Vec3,
    pub rots: TrunkRotations,
}

/// Global rotations of pelvis, spine1-3, neck, head (in that order).
#[derive(Clone, Copy, Debug)]
pub struct TrunkRotations(pub [Quat; 6]);

const TRUNK_JOINTS: [usize; 6] = [J::PELVIS, J::SPINE1, J::SPINE2, J::SPINE3, J::NECK, J::HEAD];

/// Everything needed to pose one frame.
#[derive(Clone, Copy, Debug)]
pub struct PoseInputs {
    pub trunk: Trunk,
    /// Ankle targets and foot headings, left then right.
    pub feet: [(Vec3, f32); 2],
    /// Wrist targets, left then right, with a blend weight from the hanging arm (0) to the goal
    /// (1); `None` lets the arm hang.
    pub wrists: [Option<(WristGoal, f32)>; 2],
    /// Arm swing angle of the left arm (rad, forward positive); the right arm swings opposite.
    pub arm_swing_rad: f32,
}

fn scale(skel: &Skeleton) -> f32 {
    skel.shape.height_m / crate::motion::skeleton::NEUTRAL_HEIGHT_M
}

/// Trunk placement for a base pose and posture, with the pelvis at height `pelvis_z` (m).
pub fn trunk(skel: &Skeleton, base: BasePose, posture: Posture, pelvis_z: f32) -> Trunk {
    let yaw = Quat::from_rotation_z(base.yaw);
    let pitch = posture.pitch();
    let rots = TrunkRotations(PITCH_SHARES.map(|share| (yaw * Quat::from_rotation_y(share * pitch)).normalize()));
    let back = (yaw * Vec3::X) * (BACK_SHIFT_M * scale(skel) * posture.bend);
    Trunk { pelvis: Vec3::new(base.xy.x, base.xy.y, pelvis_z) - back, rots }
}

/// Pelvis height wanted for a posture before leg reach is considered (m).
pub fn desired_pelvis_height(skel: &Skeleton, posture: Posture, dip_m: f32) -> f32 {
    skel.pelvis_rest_height() * (1.0 - CROUCH_FRACTION * posture.bend) - dip_m
}

/// Highest pelvis height at which both ankles can reach their targets with a trunk like `t`.
pub fn max_pelvis_height(skel: &Skeleton, t: &Trunk, feet: &[(Vec3, f32); 2]) -> f32 {
    [(J::LEFT_HIP, J::LEFT_KNEE, J::LEFT_ANKLE, 0), (J::RIGHT_HIP, J::RIGHT_KNEE, J::RIGHT_ANKLE, 1)]
        .iter()
        .map(|&(hip, knee, ankle, side)| {
            let hip_off = t.rots.0[0] * skel.offsets[hip];
            let reach = LEG_REACH_SHARE * (skel.bone_length(knee) + skel.bone_length(ankle));
            let target = feet[side].0;
            let horizontal = (t.pelvis.truncate() + hip_off.truncate()).distance(target.truncate());
            target.z - hip_off.z + (reach * reach - horizontal * horizontal).max(0.0).sqrt()
        })
        .fold(f32::MAX, f32::min)
}

/// Poses one frame: global rotations from the inputs, then locals, then forward kinematics.
pub fn pose(skel: &Skeleton, inp: &PoseInputs) -> GlobalPose {
    let mut rot = [Quat::IDENTITY; NUM_ROT_JOINTS];
    for (k, &j) in TRUNK_JOINTS.iter().enumerate() {
        rot[j] = inp.trunk.rots.0[k];
    }
    rot[J::LEFT_COLLAR] = rot[J::SPINE3];
    rot[J::RIGHT_COLLAR] = rot[J::SPINE3];
    let mut pos = [Vec3::ZERO; 24];
    pos[0] = inp.trunk.pelvis;
    let place = |pos: &mut [Vec3; 24], rot: &[Quat; NUM_ROT_JOINTS], j: usize| {
        let p = PARENTS[j].unwrap_or(0);
        pos[j] = pos[p] + rot[p] * skel.offsets[j];
    };
    for j in [J::LEFT_HIP, J::RIGHT_HIP, J::SPINE1, J::SPINE2, J::SPINE3, J::LEFT_COLLAR, J::RIGHT_COLLAR, J::LEFT_SHOULDER, J::RIGHT_SHOULDER] {
        place(&mut pos, &rot, j);
    }
    let heading = Quat::from_rotation_z(yaw_of(inp.trunk.rots.0[0]));
    for (side, (hip, knee, ankle, toe)) in [(J::LEFT_HIP, J::LEFT_KNEE, J::LEFT_ANKLE, J::LEFT_FOOT), (J::RIGHT_HIP, J::RIGHT_KNEE, J::RIGHT_ANKLE, J::RIGHT_FOOT)].into_iter().enumerate() {
        let limb = Limb { upper: skel.offsets[knee], lower: skel.offsets[ankle] };
        let outward = if side == 0 { 0.15 } else { -0.15 };
        let s = limb.solve(pos[hip], rot[J::PELVIS], inp.feet[side].0, heading * Vec3::new(1.0, outward, 0.0));
        rot[hip] = s.root_rot;
        rot[knee] = s.mid_rot;
        rot[ankle] = Quat::from_rotation_z(inp.feet[side].1);
        rot[toe] = rot[ankle];
    }
    for (side, (collar, shoulder, elbow, wrist)) in [(J::LEFT_COLLAR, J::LEFT_SHOULDER, J::LEFT_ELBOW, J::LEFT_WRIST), (J::RIGHT_COLLAR, J::RIGHT_SHOULDER, J::RIGHT_ELBOW, J::RIGHT_WRIST)].into_iter().enumerate() {
        let limb = Limb { upper: skel.offsets[elbow], lower: skel.offsets[wrist] };
        let hanging = hanging_wrist(skel, &limb, pos[shoulder], heading, side, inp.arm_swing_rad);
        let goal = inp.wrists[side].map_or(hanging, |(g, w)| if w >= 1.0 { g } else { hanging.blend(g, w) });
        let outward = if side == 0 { 0.5 } else { -0.5 };
        let s = limb.solve(pos[shoulder], rot[collar], goal.pos, heading * Vec3::new(-0.3, outward, -1.0));
        rot[shoulder] = s.root_rot;
        rot[elbow] = s.mid_rot;
        rot[wrist] = goal.rot;
    }
    let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
    local[0] = rot[0];
    for j in 1..NUM_ROT_JOINTS {
        let p = PARENTS[j].unwrap_or(0);
        local[j] = (rot[p].inverse() * rot[j]).normalize();
    }
    forward(skel, inp.trunk.pelvis, &local)
}

/// Shoulder positions of a trunk (for reach checks before posing).
pub fn shoulders(skel: &Skeleton, t: &Trunk) -> [Vec3; 2] {
    let spine3 = t.pelvis + t.rots.0[0] * skel.offsets[J::SPINE1] + t.rots.0[1] * skel.offsets[J::SPINE2] + t.rots.0[2] * skel.offsets[J::SPINE3];
    [(J::LEFT_COLLAR, J::LEFT_SHOULDER), (J::RIGHT_COLLAR, J::RIGHT_SHOULDER)]
        .map(|(c, s)| spine3 + t.rots.0[3] * (skel.offsets[c] + skel.offsets[s]))
}

/// Wrist of a relaxed arm: hanging (along gravity, whatever the trunk's bend) slightly forward and
/// out from the shoulder, elbow a little bent, swung about the lateral axis of the heading `frame`;
/// the palm faces the thigh.
fn hanging_wrist(skel: &Skeleton, limb: &Limb, shoulder: Vec3, frame: Quat, side: usize, swing_left_rad: f32) -> WristGoal {
    let s = scale(skel);
    let sign = if side == 0 { 1.0 } else { -1.0 };
    let swing = Quat::from_rotation_y(-sign * swing_left_rad);
    let length = 0.9 * (limb.upper.length() + limb.lower.length());
    let offset = Vec3::new(0.08 * s, sign * 0.06 * s, -(length * length - 0.01 * s * s).max(0.0).sqrt());
    let rot = (frame * swing * Quat::from_rotation_x(-sign * (std::f32::consts::FRAC_PI_2 - HANG_ABDUCTION_RAD))).normalize();
    WristGoal { pos: shoulder + frame * swing * offset, rot }
}

/// Heading (rotation about z) of a rotation whose x axis points roughly forward.
fn yaw_of(q: Quat) -> f32 {
    let x = q * Vec3::X;
    x.y.atan2(x.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;

    fn standing(skel: &Skeleton, posture: Posture) -> (Trunk, [(Vec3, f32); 2]) {
        let base = BasePose { xy: Vec2::new(0.5, -0.2), yaw: 0.6 };
        let t0 = trunk(skel, base, posture, 0.0);
        let fwd = Vec3::new(base.yaw.cos(), base.yaw.sin(), 0.0);
        let left = Vec3::new(-fwd.y, fwd.x, 0.0);
        let feet = [0.1, -0.1].map(|w| (Vec3::new(base.xy.x, base.xy.y, skel.ankle_height) - fwd * 0.05 + left * w, base.yaw));
        let z = desired_pelvis_height(skel, posture, 0.0).min(max_pelvis_height(skel, &t0, &feet));
        (trunk(skel, base, posture, z), feet)
    }

    #[test]
    fn feet_land_on_targets_and_bones_keep_their_lengths() {
        let skel = Skeleton::neutral();
        for bend in [0.0, 0.5, 1.0] {
            let (t, feet) = standing(&skel, Posture { bend, lean_rad: 0.0 });
            let g = pose(&skel, &PoseInputs { trunk: t, feet, wrists: [None, None], arm_swing_rad: 0.2 });
            assert!((g.positions[J::LEFT_ANKLE] - feet[0].0).length() < 1e-5, "bend {bend}");
            assert!((g.positions[J::RIGHT_ANKLE] - feet[1].0).length() < 1e-5);
            let toe_z = g.positions[J::LEFT_FOOT].z;
            assert!((toe_z - (skel.ankle_height - 0.06)).abs() < 1e-5, "flat foot, toe {toe_z}");
            let hanging = g.positions[J::LEFT_PALM].z;
            assert!(hanging < g.positions[J::LEFT_SHOULDER].z - 0.4, "arm hangs");
            let sh = shoulders(&skel, &t);
            assert!((sh[0] - g.positions[J::LEFT_SHOULDER]).length() < 1e-5);
        }
    }

    #[test]
    fn wrist_goals_put_the_palm_on_the_point() {
        let skel = Skeleton::neutral();
        let (t, feet) = standing(&skel, Posture::default());
        let sh = shoulders(&skel, &t);
        let palm = sh[1] + Vec3::new(0.2, 0.1, -0.35);
        let rot = Quat::from_rotation_x(0.5);
        let goal = WristGoal::for_palm(&skel, J::RIGHT_PALM, palm, rot);
        let g = pose(&skel, &PoseInputs { trunk: t, feet, wrists: [None, Some((goal, 1.0))], arm_swing_rad: 0.0 });
        assert!((g.positions[J::RIGHT_PALM] - palm).length() < 1e-5);
        assert!(g.rotations[J::RIGHT_WRIST].abs_diff_eq(rot, 1e-5));
    }
}

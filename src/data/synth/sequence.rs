//! Assembles one interaction sequence: a timeline of phases (a step or two to the object while
//! reaching for it, grasp, lift, transport, put down, release, step back) gives per-frame base
//! poses, postures and the object's attachment to the body; the footstep plan gives the feet;
//! reach checks raise the bend where the hands need it; the pelvis is lowered where the legs need
//! it; every frame is then posed by IK and forward kinematics.

use super::body::{self, desired_pelvis_height, max_pelvis_height, Posture, PoseInputs, WristGoal};
use super::gait::{balance_shift, plan_feet, Cadence, FootTrack, GaitParams, StepWindow};
use super::grasp::{palm_joint, Grasp};
use super::ik::Limb;
use super::object::ObjectModel;
use super::path::{self, dir, heading, min_jerk, wrap_angle, BasePose, FPS};
use super::plan::Kind;
use crate::rng::Rng;
use super::subjects::Subject;
use crate::motion::features::Frame;
use crate::motion::skeleton::{joint as J, Skeleton};
use glam::{Mat3, Quat, Vec2, Vec3};

/// Wrist goals must lie within this share of the arm's length from the shoulder.
const ARM_REACH_SHARE: f32 = 0.97;
/// Half width (frames) of the filters that smooth the bend and the pelvis height.
const SMOOTH_RADIUS: usize = 6;
/// Frames with both feet down between steps.
const DOUBLE_SUPPORT_FRAMES: f32 = 2.0;
/// Longest sequence (frames): 20 s.
pub const MAX_FRAMES: usize = 600;

/// The object's pose relative to the base frame (origin on the floor under the base point, x along
/// the heading), or in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidPose {
    pub rot: Quat,
    pub pos: Vec3,
}

impl RigidPose {
    fn in_base(self, base: BasePose) -> RigidPose {
        let yaw = Quat::from_rotation_z(base.yaw);
        RigidPose { rot: (yaw * self.rot).normalize(), pos: Vec3::new(base.xy.x, base.xy.y, 0.0) + yaw * self.pos }
    }

    fn relative_to(self, base: BasePose) -> RigidPose {
        let inv = Quat::from_rotation_z(-base.yaw);
        RigidPose { rot: (inv * self.rot).normalize(), pos: inv * (self.pos - Vec3::new(base.xy.x, base.xy.y, 0.0)) }
    }

    fn lerp(self, other: RigidPose, s: f32) -> RigidPose {
        RigidPose { rot: self.rot.slerp(other.rot, s).normalize(), pos: self.pos.lerp(other.pos, s) }
    }
}

/// The per-frame plan before posing.
#[derive(Default)]
struct Timeline {
    base: Vec<BasePose>,
    posture: Vec<Posture>,
    /// Object pose relative to the base while the body moves it.
    attached: Vec<Option<RigidPose>>,
    /// Blend of the holding hands from hanging (0) to their grasp (1).
    reach: Vec<f32>,
    hands_in_contact: Vec<bool>,
    /// 1 while the feet step (walking windows), else 0.
    walking: Vec<f32>,
    windows: Vec<StepWindow>,
}

/// What a timeline phase holds constant or interpolates.
#[derive(Clone, Copy)]
struct PhaseState {
    posture: Posture,
    attached: Option<RigidPose>,
    reach: f32,
    contact: bool,
}

impl Timeline {
    fn last_base(&self) -> BasePose {
        *self.base.last().expect("a timeline starts with a walk")
    }

    /// `frames` frames standing at the last base pose, interpolating from `a` to `b` (min-jerk).
    fn transition(&mut self, frames: usize, a: PhaseState, b: PhaseState) {
        let base = self.last_base();
        for k in 1..=frames {
            let s = min_jerk(k as f32 / frames as f32);
            self.push(base, PhaseState {
                posture: a.posture.lerp(b.posture, s),
                attached: match (a.attached, b.attached) {
                    (Some(x), Some(y)) => Some(x.lerp(y, s)),
                    (x, y) => if s < 1.0 { x } else { y },
                },
                reach: a.reach + (b.reach - a.reach) * s,
                contact: if k == frames { b.contact } else { a.contact },
            }, 0.0);
        }
    }

    /// Walks along `poses` (the first may repeat the last base pose), then stands while the
    /// closing steps finish.
    fn walk(&mut self, poses: &[BasePose], cadence: Cadence, state: PhaseState) {
        self.walk_with(poses, cadence, |_| state);
    }

    /// Like [`Timeline::walk`], with the state of each frame given by `state(frames after the
    /// base stops)` (negative while it still moves).
    fn walk_with(&mut self, poses: &[BasePose], cadence: Cadence, state: impl Fn(isize) -> PhaseState) {
        let start = self.base.len().saturating_sub(1);
        let moving_end = start + poses.len() - 1;
        let since_stop = |frame: usize| frame as isize - moving_end as isize;
        for p in poses.iter().skip(usize::from(!self.base.is_empty())) {
            self.push(*p, state(since_stop(self.base.len())), 1.0);
        }
        let end = start + cadence.window_frames(moving_end - start);
        let last = self.last_base();
        while self.base.len() <= end {
            self.push(last, state(since_stop(self.base.len())), 1.0);
        }
        self.windows.push(StepWindow { start, moving_end, cadence });
    }

    fn push(&mut self, base: BasePose, s: PhaseState, walking: f32) {
        self.base.push(base);
        self.posture.push(s.posture);
        self.attached.push(s.attached);
        self.reach.push(s.reach);
        self.hands_in_contact.push(s.contact);
        self.walking.push(walking);
    }
}

/// Everything random about one sequence, drawn up front so the layout is easy to read.
struct Draws {
    object_xy: Vec2,
    object_yaw: f32,
    approach_m: f32,
    approach_angle: f32,
    transport_m: f32,
    transport_angle: f32,
    transport_bend: f32,
    turn_rad: f32,
    step_back_m: f32,
}

impl Draws {
    fn new(rng: &mut Rng) -> Draws {
        Draws {
            object_xy: Vec2::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)),
            object_yaw: rng.range(-std::f32::consts::PI, std::f32::consts::PI),
            approach_m: rng.range(APPROACH_MIN_M, 1.0),
            approach_angle: rng.range(-0.6, 0.6),
            transport_m: rng.range(1.0, 2.2),
            transport_angle: rng.sign() * rng.range(0.0, 1.6),
            transport_bend: rng.range(-0.3, 0.3),
            turn_rad: rng.sign() * rng.range(1.0, 1.9),
            step_back_m: rng.range(0.3, 0.6),
        }
    }
}

/// A generated sequence before it is stored.
pub struct Generated {
    pub frames: Vec<Frame>,
    /// Transport direction relative to the grasp heading (rad), or the turn angle for `Rotate`.
    pub direction_rad: f32,
}

/// Subject-specific gait geometry.
fn gait_params(skel: &Skeleton) -> GaitParams {
    let s = skel.shape.height_m / crate::motion::skeleton::NEUTRAL_HEIGHT_M;
    let rest = skel.rest_positions();
    GaitParams {
        half_width_m: rest[J::LEFT_HIP].y.abs() + 0.03 * s,
        ankle_back_m: -rest[J::LEFT_ANKLE].x,
        ankle_height_m: skel.ankle_height,
        clearance_m: 0.08 * s,
    }
}

/// Step timing for walking at `speed_mps`: slower walking takes shorter, slower steps.
fn cadence(subject: &Subject, speed_mps: f32) -> Cadence {
    let step = subject.step_length_m * (speed_mps / subject.walk_speed_mps).sqrt();
    let step_s = (step / speed_mps).clamp(0.55, 0.75);
    Cadence { step_frames: step_s * FPS, swing_frames: step_s * FPS - DOUBLE_SUPPORT_FRAMES }
}

/// Generates one sequence of `kind` with `object` (rest frame aligned so the subject approaches
/// from -x) held by `grasp`; the object starts upright on the floor.
pub fn generate(subject: &Subject, kind: Kind, object: &ObjectModel, grasp: &Grasp, rng: &mut Rng) -> anyhow::Result<Generated> {
    let draws = Draws::new(rng);
    let mut scale = 1.0;
    loop {
        let g = generate_scaled(subject, kind, object, grasp, &draws, scale);
        if g.frames.len() <= MAX_FRAMES || scale < 0.3 {
            anyhow::ensure!(g.frames.len() <= MAX_FRAMES, "sequence has {} frames, more than {MAX_FRAMES}", g.frames.len());
            return Ok(g);
        }
        scale *= 0.75;
    }
}

/// One attempt with walking distances scaled by `scale` (shrunk until the sequence fits 20 s).
fn generate_scaled(subject: &Subject, kind: Kind, object: &ObjectModel, grasp: &Grasp, d: &Draws, scale: f32) -> Generated {
    let skel = subject.skeleton();
    let s = skel.shape.height_m / crate::motion::skeleton::NEUTRAL_HEIGHT_M;
    let rest_pose = RigidPose { rot: Quat::from_rotation_z(d.object_yaw), pos: Vec3::new(d.object_xy.x, d.object_xy.y, object.rest_height()) };

    // Where to stand: the holding palms ~0.36 m ahead (one-hand grips: also 0.2 m to the right),
    // the object's near side at least 0.22 m ahead so the toes stay clear.
    let palm = grasp.mean_palm();
    let one_hand = grasp.hands[0].is_none();
    let ahead = (0.36 * s).max(0.22 * s + palm.x - object.min.x);
    let lateral = if one_hand { -0.2 * s } else { 0.0 };
    let planned_rel = Vec2::new(ahead - palm.x, lateral - palm.y);
    let yaw_g = d.object_yaw;
    let stand = BasePose { xy: d.object_xy - glam::Mat2::from_angle(yaw_g) * planned_rel, yaw: yaw_g };

    let mut tl = Timeline::default();
    let free = |posture: Posture| PhaseState { posture, attached: None, reach: 0.0, contact: false };
    // 1. A step or two to the object, arriving along its heading (OMOMO's takes start next to the
    // object), reaching for it while the body slows down.
    let start_dir = dir(yaw_g + d.approach_angle);
    let approach_m = (d.approach_m * scale).max(APPROACH_MIN_M);
    let start = stand.xy - start_dir * approach_m;
    let lead_in = stand.xy - dir(yaw_g) * (0.4 * approach_m);
    let walk_speed = subject.walk_speed_mps;
    let approach = path::walk(&[start, lead_in, stand.xy], walk_speed, false);
    // The object rests on the floor; it is held relative to where the walk actually ends (heading
    // smoothing may leave it a hair off `stand`).
    let rel0 = rest_pose.relative_to(*approach.last().expect("a walk has frames"));
    let grasp_posture = Posture { bend: 0.0, lean_rad: match kind { Kind::Push => 0.12, Kind::Pull => -0.08, _ => 0.0 } };
    let at_rest = PhaseState { posture: grasp_posture, attached: None, reach: 1.0, contact: false };
    let held0 = PhaseState { attached: Some(rel0), contact: true, ..at_rest };
    let reach_frames = frames(REACH_SECONDS) as isize;
    tl.walk_with(&approach, cadence(subject, walk_speed), |since_stop| {
        // The reach is centred on the moment the base stops; the closing steps (at least one
        // step and a swing, > 30 frames) outlast its second half, so the palms land while standing
        // and the grip settles before the closing steps end.
        let k = since_stop + reach_frames / 2;
        match k {
            k if k <= 0 => free(Posture::default()),
            k if k >= reach_frames => held0,
            k => {
                let s = min_jerk(k as f32 / reach_frames as f32);
                PhaseState { posture: Posture::default().lerp(grasp_posture, s), reach: s, ..free(Posture::default()) }
            }
        }
    });

    // 2. Lift to the carrying pose (lifting kinds only).
    let rel1 = if kind.lifts() { carry_pose(&skel, object, grasp, rel0) } else { rel0 };
    let carried = PhaseState { attached: Some(rel1), ..held0 };
    let lift_frames = if kind.lifts() { frames(lift_seconds(rel0.pos.distance(rel1.pos))) } else { 0 };
    tl.transition(lift_frames, held0, carried);

    // 3. Transport.
    let here = tl.last_base();
    let direction_rad = match kind {
        Kind::Rotate => {
            let centre = rel0.in_base(here).pos.truncate();
            let poses = path::arc_around(centre, here, d.turn_rad, ROTATE_SPEED_MPS * s);
            tl.walk(&poses, cadence(subject, ROTATE_SPEED_MPS), carried);
            d.turn_rad
        }
        Kind::Pull => {
            let length = (d.transport_m * 0.5 * scale).max(0.6);
            let goal = here.xy - dir(here.yaw) * length;
            let speed = 0.45 * walk_speed;
            tl.walk(&path::walk(&[here.xy, goal], speed, true), cadence(subject, speed), carried);
            std::f32::consts::PI
        }
        Kind::LiftCarry | Kind::OneHandCarry | Kind::Push => {
            let (angle, speed, length) = if kind == Kind::Push {
                (d.transport_angle * 0.3, 0.55 * walk_speed, (d.transport_m * 0.6 * scale).max(0.8))
            } else {
                (d.transport_angle, 0.8 * walk_speed, (d.transport_m * scale).max(1.0))
            };
            let lead = here.xy + dir(here.yaw) * 0.7;
            let goal_dir = dir(here.yaw + angle);
            let goal = lead + goal_dir * length;
            let via = lead.lerp(goal, 0.5) + Vec2::new(-goal_dir.y, goal_dir.x) * d.transport_bend * length;
            tl.walk(&path::walk(&[here.xy, lead, via, goal], speed, false), cadence(subject, speed), carried);
            wrap_angle(heading(goal - here.xy) - here.yaw)
        }
    };

    // 4. Put down, release, step back, stand.
    tl.transition(lift_frames, carried, held0);
    tl.transition(frames(0.2), held0, held0);
    tl.transition(frames(0.8), PhaseState { contact: false, attached: None, ..at_rest }, free(Posture::default()));
    let here = tl.last_base();
    let back = here.xy - dir(here.yaw) * d.step_back_m;
    tl.walk(&path::walk(&[here.xy, back], 0.45, true), cadence(subject, 0.45), free(Posture::default()));
    tl.transition(frames(0.4), free(Posture::default()), free(Posture::default()));

    let frames = pose_timeline(&skel, &tl, object, grasp, rest_pose);
    Generated { frames, direction_rad }
}

/// Shortest approach (m): at least one step.
const APPROACH_MIN_M: f32 = 0.3;
/// Duration of the reach for the object (s).
const REACH_SECONDS: f32 = 0.9;
/// Walking speed around an object being turned (m/s, neutral body size).
const ROTATE_SPEED_MPS: f32 = 0.4;

/// Peak speed of the object while it is lifted or put down (m/s).
const LIFT_PEAK_SPEED_MPS: f32 = 1.2;

/// Duration of a lift over `distance_m`: min-jerk peaks at 1.875 times the mean speed.
fn lift_seconds(distance_m: f32) -> f32 {
    (1.875 * distance_m / LIFT_PEAK_SPEED_MPS).max(0.8)
}

/// Seconds to frames.
fn frames(seconds: f32) -> usize {
    (seconds * FPS).round() as usize
}

/// Lift (m) of a one-hand object held by a pole, and the least lift of any carried object.
const MIN_LIFT_M: f32 = 0.12;

/// The carrying pose relative to the base: two-hand objects in front at about hip height with the
/// near side clear of the torso; objects held by a top handle hang beside the right leg, turned a
/// quarter so their long side runs along the walk; pole grips lift where they were grasped; always
/// at least 12 cm off the floor.
fn carry_pose(skel: &Skeleton, object: &ObjectModel, grasp: &Grasp, rel0: RigidPose) -> RigidPose {
    let s = skel.shape.height_m / crate::motion::skeleton::NEUTRAL_HEIGHT_M;
    if let [None, Some(hand)] = grasp.hands {
        let top_handle = (hand.wrist_rot * Vec3::Z).z > 0.7;
        if !top_handle {
            return RigidPose { pos: rel0.pos + Vec3::Z * MIN_LIFT_M, ..rel0 };
        }
        let rot = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let palm_rest = rel0.pos + hand.palm;
        let palm = Vec3::new(0.08 * s, -0.28 * s, (0.80 * s).max(palm_rest.z + MIN_LIFT_M));
        return RigidPose { rot, pos: palm - rot * hand.palm };
    }
    let palm = grasp.mean_palm();
    let x = (0.30 * s - palm.x).max(0.22 * s - object.min.x);
    let z = (0.95 * s - palm.z).max(MIN_LIFT_M - object.min.z);
    RigidPose { rot: rel0.rot, pos: Vec3::new(x, -palm.y, z) }
}

/// Poses every frame of a timeline.
fn pose_timeline(skel: &Skeleton, tl: &Timeline, object: &ObjectModel, grasp: &Grasp, rest_pose: RigidPose) -> Vec<Frame> {
    let n = tl.base.len();
    let gait = gait_params(skel);
    let feet = plan_feet(&tl.base, &tl.windows, &gait);
    let objects = object_poses(tl, rest_pose);
    let goals: Vec<[Option<(WristGoal, f32)>; 2]> = (0..n).map(|t| wrist_goals(skel, grasp, objects[t], tl.reach[t])).collect();
    let foot = |t: usize| [(feet[0].ankle[t], feet[0].yaw[t]), (feet[1].ankle[t], feet[1].yaw[t])];
    // The trunk follows the balanced path; the object and the hands' goals keep the base path.
    let shift = balance_shift(&tl.base, &feet, &gait, skel.pelvis_rest_height());
    let trunk_base = |t: usize| BasePose { xy: tl.base[t].xy + shift[t], yaw: tl.base[t].yaw };
    let walking = box_average(&tl.walking, SMOOTH_RADIUS);

    // Bend where the hands need it, then smooth without going below the need.
    let needed: Vec<f32> = (0..n).map(|t| needed_bend(skel, trunk_base(t), tl.posture[t], &foot(t), &goals[t])).collect();
    let bend = box_average(&window_max(&needed, SMOOTH_RADIUS), SMOOTH_RADIUS);
    let posture = |t: usize| Posture { bend: bend[t], ..tl.posture[t] };
    let s = skel.shape.height_m / crate::motion::skeleton::NEUTRAL_HEIGHT_M;

    // Pelvis height: what the posture wants, lowered where the legs cannot reach the feet.
    let limit: Vec<f32> = (0..n)
        .map(|t| {
            let want = desired_pelvis_height(skel, posture(t), 0.02 * s * walking[t]);
            want.min(max_pelvis_height(skel, &body::trunk(skel, trunk_base(t), posture(t), want), &foot(t)))
        })
        .collect();
    let pelvis_z = box_average(&window_min(&limit, SMOOTH_RADIUS), SMOOTH_RADIUS);
    let swing = arm_swing(tl, &walking, s);

    (0..n)
        .map(|t| {
            let trunk = body::trunk(skel, trunk_base(t), posture(t), pelvis_z[t]);
            let g = body::pose(skel, &PoseInputs { trunk, feet: foot(t), wrists: goals[t], arm_swing_rad: swing[t] });
            let contact = |hand: usize| f32::from(u8::from(tl.hands_in_contact[t] && grasp.hands[hand].is_some()));
            let planted = |f: &FootTrack| f32::from(u8::from(f.planted[t]));
            Frame {
                obj_pos: objects[t].pos,
                obj_rot: Mat3::from_quat(objects[t].rot * object.align),
                joint_pos: g.positions,
                joint_rot: g.rotations.map(Mat3::from_quat),
                contact: [contact(0), contact(1), planted(&feet[0]), planted(&feet[1])],
            }
        })
        .collect()
}

/// World pose of the object at every frame: where the body holds it, else where it was left.
fn object_poses(tl: &Timeline, rest_pose: RigidPose) -> Vec<RigidPose> {
    let mut last = rest_pose;
    tl.attached
        .iter()
        .zip(&tl.base)
        .map(|(a, b)| {
            if let Some(rel) = a {
                last = rel.in_base(*b);
            }
            last
        })
        .collect()
}

/// Wrist goals of the holding hands for an object pose, with the reach blend.
fn wrist_goals(skel: &Skeleton, grasp: &Grasp, obj: RigidPose, reach: f32) -> [Option<(WristGoal, f32)>; 2] {
    std::array::from_fn(|side| {
        let h = grasp.hands[side]?;
        if reach <= 0.0 {
            return None;
        }
        let goal = WristGoal::for_palm(skel, palm_joint(side), obj.pos + obj.rot * h.palm, (obj.rot * h.wrist_rot).normalize());
        Some((goal, reach))
    })
}

/// Smallest bend (at least the planned one) at which every wrist goal is within reach.
fn needed_bend(skel: &Skeleton, base: BasePose, planned: Posture, feet: &[(Vec3, f32); 2], goals: &[Option<(WristGoal, f32)>; 2]) -> f32 {
    if goals.iter().all(|g| g.is_none_or(|(_, w)| w <= 0.0)) {
        return planned.bend;
    }
    let arms = [(J::LEFT_ELBOW, J::LEFT_WRIST), (J::RIGHT_ELBOW, J::RIGHT_WRIST)]
        .map(|(e, w)| Limb { upper: skel.offsets[e], lower: skel.offsets[w] });
    let reachable = |bend: f32| {
        let posture = Posture { bend, ..planned };
        let want = desired_pelvis_height(skel, posture, 0.0);
        let probe = body::trunk(skel, base, posture, want);
        let t = body::trunk(skel, base, posture, want.min(max_pelvis_height(skel, &probe, feet)));
        let shoulders = body::shoulders(skel, &t);
        (0..2).all(|side| goals[side].is_none_or(|(g, w)| w <= 0.0 || g.pos.distance(shoulders[side]) <= ARM_REACH_SHARE * arms[side].reach()))
    };
    (0..=50).map(|k| planned.bend + (1.0 - planned.bend) * k as f32 / 50.0).find(|b| reachable(*b)).unwrap_or(1.0)
}

/// Arm swing of the left arm while walking (rad): in phase with the distance walked.
fn arm_swing(tl: &Timeline, walking: &[f32], s: f32) -> Vec<f32> {
    let mut travelled = 0.0;
    let mut prev = tl.base[0].xy;
    tl.base
        .iter()
        .zip(walking)
        .map(|(b, w)| {
            travelled += b.xy.distance(prev);
            prev = b.xy;
            0.25 * w * (std::f32::consts::PI * travelled / (0.8 * s)).sin()
        })
        .collect()
}

/// Moving average over `2 r + 1` frames (shorter at the ends).
fn box_average(x: &[f32], r: usize) -> Vec<f32> {
    (0..x.len()).map(|t| {
        let w = &x[t.saturating_sub(r)..(t + r + 1).min(x.len())];
        w.iter().sum::<f32>() / w.len() as f32
    }).collect()
}

/// Moving minimum over `2 r + 1` frames: averaging it with the same radius never exceeds `x`.
fn window_min(x: &[f32], r: usize) -> Vec<f32> {
    (0..x.len()).map(|t| x[t.saturating_sub(r)..(t + r + 1).min(x.len())].iter().copied().fold(f32::MAX, f32::min)).collect()
}

/// Moving maximum over `2 r + 1` frames: averaging it with the same radius never falls below `x`.
fn window_max(x: &[f32], r: usize) -> Vec<f32> {
    (0..x.len()).map(|t| x[t.saturating_sub(r)..(t + r + 1).min(x.len())].iter().copied().fold(f32::MIN, f32::max)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opening_filter_never_exceeds_the_limit() {
        let x: Vec<f32> = (0..60).map(|t| ((t as f32) * 0.7).sin() + if t == 30 { -3.0 } else { 0.0 }).collect();
        let y = box_average(&window_min(&x, 4), 4);
        assert!(x.iter().zip(&y).all(|(a, b)| *b <= *a + 1e-6));
        let z = box_average(&window_max(&x, 4), 4);
        assert!(x.iter().zip(&z).all(|(a, b)| *b >= *a - 1e-6));
    }
}

//! Footstep plan and foot trajectories. While the base walks, feet step alternately at the
//! subject's cadence; a stance foot is planted (ankle position and foot rotation constant, so the
//! toe is fixed too), a swing foot lifts first, then travels with a smooth profile and lands flat.
//! Each walking window ends with two closing steps that bring the feet under the stopped body.

use super::path::{dir, wrap_angle, BasePose, FPS};
use glam::{Vec2, Vec3};

const GRAVITY_M_S2: f32 = 9.81;

/// Step timing of one walking window (frames at 30 fps).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cadence {
    /// Frames from one foot's lift to the other foot's lift.
    pub step_frames: f32,
    /// Frames a foot is in the air per step (less than `step_frames`: double support in between).
    pub swing_frames: f32,
}

impl Cadence {
    /// Frames a walking window occupies when the base moves for `moving_frames` frames: the moving
    /// steps, two closing steps, and the last landing.
    pub fn window_frames(&self, moving_frames: usize) -> usize {
        let moving_steps = (moving_frames as f32 / self.step_frames).ceil();
        ((moving_steps + 1.0) * self.step_frames + self.swing_frames).ceil() as usize + 1
    }
}

/// Foot geometry of one subject (metres).
#[derive(Clone, Copy, Debug)]
pub struct GaitParams {
    /// Lateral distance of each ankle from the base line (m).
    pub half_width_m: f32,
    /// How far the ankles stand behind the base point, along the heading (m).
    pub ankle_back_m: f32,
    /// Ankle joint height above the floor when the foot is flat (m).
    pub ankle_height_m: f32,
    /// Peak lift of a full step (m).
    pub clearance_m: f32,
}

/// Steps happen from `start`; the base moves until `moving_end`, then two closing steps follow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepWindow {
    pub start: usize,
    pub moving_end: usize,
    pub cadence: Cadence,
}

/// Per-frame ankle position, foot heading and stance flag of one foot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FootTrack {
    pub ankle: Vec<Vec3>,
    pub yaw: Vec<f32>,
    pub planted: Vec<bool>,
}

/// Placements closer than this to the current one are skipped (m, rad).
const SKIP_DISTANCE_M: f32 = 0.015;
const SKIP_ANGLE_RAD: f32 = 0.05;
/// Fraction of the swing spent lifting before the foot starts to travel (and, mirrored, landing).
const LIFT_FRACTION: f32 = 0.06;

impl GaitParams {
    /// Where foot `side` (0 left, 1 right) stands for a base pose.
    fn placement(&self, base: BasePose, side: usize) -> (Vec2, f32) {
        let forward = dir(base.yaw);
        let left = Vec2::new(-forward.y, forward.x);
        let lateral = if side == 0 { self.half_width_m } else { -self.half_width_m };
        (base.xy - forward * self.ankle_back_m + left * lateral, base.yaw)
    }
}

/// One planned swing of a foot.
#[derive(Clone, Copy, Debug)]
struct Swing {
    side: usize,
    lift: usize,
    land: usize,
    to: (Vec2, f32),
}

/// Plans both feet over the whole sequence. Outside the windows the feet stay where they are.
pub fn plan_feet(base: &[BasePose], windows: &[StepWindow], p: &GaitParams) -> [FootTrack; 2] {
    let n = base.len();
    let mut swings = Vec::new();
    let mut parity = 0;
    for w in windows {
        let c = w.cadence;
        let lead = c.step_frames - 0.5 * c.swing_frames;
        let moving_steps = ((w.moving_end - w.start) as f32 / c.step_frames).ceil() as usize;
        for k in 0..moving_steps + 2 {
            let lift = (w.start as f32 + k as f32 * c.step_frames).round() as usize;
            let land = (lift as f32 + c.swing_frames).round() as usize;
            let aim = if k < moving_steps { ((land as f32 + lead).round() as usize).min(w.moving_end) } else { w.moving_end };
            let side = (parity + k) % 2;
            swings.push(Swing { side, lift: lift.min(n - 1), land: land.min(n - 1), to: p.placement(base[aim.min(n - 1)], side) });
        }
        parity = (parity + moving_steps) % 2;
    }
    [0, 1].map(|side| foot_track(base[0], side, swings.iter().filter(|s| s.side == side), p, n))
}

fn foot_track<'a>(first: BasePose, side: usize, swings: impl Iterator<Item = &'a Swing>, p: &GaitParams, n: usize) -> FootTrack {
    let mut at = p.placement(first, side);
    let mut track = FootTrack::default();
    let push = |track: &mut FootTrack, xy: Vec2, yaw: f32, lift: f32, planted: bool| {
        track.ankle.push(Vec3::new(xy.x, xy.y, p.ankle_height_m + lift));
        track.yaw.push(yaw);
        track.planted.push(planted);
    };
    for s in swings {
        let far = s.to.0.distance(at.0) > SKIP_DISTANCE_M || wrap_angle(s.to.1 - at.1).abs() > SKIP_ANGLE_RAD;
        if !far || s.land <= s.lift {
            continue;
        }
        while track.ankle.len() <= s.lift {
            push(&mut track, at.0, at.1, 0.0, true);
        }
        let step_len = s.to.0.distance(at.0);
        let clearance = p.clearance_m.min(0.03 + 0.15 * step_len);
        let span = (s.land - s.lift) as f32;
        for t in s.lift + 1..s.land {
            let phase = (t - s.lift) as f32 / span;
            let (progress, height) = swing_shape(phase);
            let yaw = at.1 + wrap_angle(s.to.1 - at.1) * progress;
            push(&mut track, at.0.lerp(s.to.0, progress), yaw, clearance * height, false);
        }
        at = s.to;
    }
    while track.ankle.len() < n {
        push(&mut track, at.0, at.1, 0.0, true);
    }
    track.ankle.truncate(n);
    track.yaw.truncate(n);
    track.planted.truncate(n);
    track
}

/// Shift of the body from the base path (m, world xy, one per frame) that makes the steps
/// balanceable: over each stance foot sideways, leaning into every start and stop, faster or
/// slower along the path as the feet change.
///
/// The linear inverted pendulum couples the centre of mass c to the support point p (the stance
/// foot's middle, the feet's midpoint in double support) by c − c̈/ω² = p, ω = √(g / z). Its
/// bounded solution is p convolved with the two-sided exponential (ω/2)·e^(−ω|τ|), so the
/// body's path is the support points so smoothed. Sideways it sways toward each stance foot by
/// about 1 − sech(ωT/2) of the foot's offset (a third of it at a 0.6 s step) and crosses the
/// midline with the speed that carries it back; along the path it leans forward before the
/// first step and back before stopping. Without it the centre of mass stayed between the feet
/// while one foot was in the air and started and stopped with the base path, which no physical
/// body can balance (measured on the default data: the zero-moment point outside the stance
/// foot in 97 % of the single-support frames; 6.5 % with the shift).
pub fn balance_shift(base: &[BasePose], feet: &[FootTrack; 2], p: &GaitParams, com_height_m: f32) -> Vec<Vec2> {
    let n = base.len();
    let support: Vec<Vec2> = (0..n)
        .map(|t| {
            let (l, r) = (feet[0].ankle[t].truncate(), feet[1].ankle[t].truncate());
            let ankle = match (feet[0].planted[t], feet[1].planted[t]) {
                (true, false) => l,
                (false, true) => r,
                _ => (l + r) * 0.5,
            };
            ankle + dir(base[t].yaw) * p.ankle_back_m
        })
        .collect();
    let omega = (GRAVITY_M_S2 / com_height_m).sqrt() / FPS;
    // Cut where the kernel has fallen to e^−8.
    let reach = (8.0 / omega).ceil() as isize;
    let kernel: Vec<f32> = (-reach..=reach).map(|k| (-omega * k.abs() as f32).exp()).collect();
    let weight: f32 = kernel.iter().sum();
    (0..n as isize)
        .map(|t| {
            let at = |k: isize| support[(t + k).clamp(0, n as isize - 1) as usize];
            (-reach..=reach).zip(&kernel).map(|(k, w)| at(k) * *w).sum::<Vec2>() / weight - base[t as usize].xy
        })
        .collect()
}

/// Horizontal progress (0 -> 1, smoothstep between lift-off and touch-down) and normalised height
/// (a C1 bump, 1 at mid-swing) of a swing at `phase` in [0, 1].
pub fn swing_shape(phase: f32) -> (f32, f32) {
    let travel = ((phase - LIFT_FRACTION) / (1.0 - 2.0 * LIFT_FRACTION)).clamp(0.0, 1.0);
    let progress = travel * travel * (3.0 - 2.0 * travel);
    let bump = 16.0 * phase * phase * (1.0 - phase) * (1.0 - phase);
    (progress, bump)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synth::path::walk;

    fn params() -> GaitParams {
        GaitParams { half_width_m: 0.1, ankle_back_m: 0.05, ankle_height_m: 0.1, clearance_m: 0.08 }
    }

    #[test]
    fn stance_feet_stay_fixed_and_feet_end_under_the_body() {
        let p = params();
        let mut base = walk(&[Vec2::ZERO, Vec2::new(2.0, 0.0), Vec2::new(3.0, 1.0)], 0.8, false);
        let moving = base.len();
        let cadence = Cadence { step_frames: 16.0, swing_frames: 12.0 };
        let total = cadence.window_frames(moving);
        let last = *base.last().expect("poses");
        base.resize(total + 10, last);
        let feet = plan_feet(&base, &[StepWindow { start: 0, moving_end: moving - 1, cadence }], &p);
        for f in &feet {
            assert_eq!(f.ankle.len(), base.len());
            for t in 1..f.ankle.len() {
                if f.planted[t] && f.planted[t - 1] {
                    assert_eq!(f.ankle[t], f.ankle[t - 1], "stance foot moved at {t}");
                    assert_eq!(f.yaw[t], f.yaw[t - 1]);
                }
                assert!(f.ankle[t].z >= p.ankle_height_m);
            }
            assert!(f.planted.iter().filter(|x| !**x).count() > 20, "the foot stepped");
            assert!(f.planted[total..].iter().all(|x| *x), "feet settle inside the window");
        }
        let mid = (feet[0].ankle[total] + feet[1].ankle[total]) * 0.5;
        assert!((mid.truncate() - (last.xy - dir(last.yaw) * 0.05)).length() < 1e-4, "{mid:?}");
        // Never both feet in the air.
        assert!((0..base.len()).all(|t| feet[0].planted[t] || feet[1].planted[t]));
    }

    #[test]
    fn balance_shift_solves_the_pendulum_and_sways_over_the_stance_foot() {
        let p = params();
        let mut base = walk(&[Vec2::ZERO, Vec2::new(4.0, 0.0)], 0.8, false);
        let moving = base.len();
        let cadence = Cadence { step_frames: 18.0, swing_frames: 16.0 };
        let last = *base.last().expect("poses");
        base.resize(cadence.window_frames(moving) + 60, last);
        let feet = plan_feet(&base, &[StepWindow { start: 0, moving_end: moving - 1, cadence }], &p);
        let shift = balance_shift(&base, &feet, &p, 0.9);
        // The two-sided exponential a^|k| is the exact Green's function of
        // y − (y[t+1] − 2y[t] + y[t−1]) / w² = p with w² = (1 − a)² / a: away from the ends, the
        // zero-moment point of the shifted body is the support point at every frame.
        let a = (-(GRAVITY_M_S2 / 0.9f32).sqrt() / FPS).exp();
        let w2 = (1.0 - a) * (1.0 - a) / a;
        let margin = 80;
        let mut toward_stance = (0, 0);
        for t in margin..base.len() - margin {
            let c = |t: usize| base[t].xy + shift[t];
            let zmp = c(t) - (c(t + 1) - 2.0 * c(t) + c(t - 1)) / w2;
            let (l, r) = (feet[0].ankle[t].truncate(), feet[1].ankle[t].truncate());
            let ankle = match (feet[0].planted[t], feet[1].planted[t]) {
                (true, false) => l,
                (false, true) => r,
                _ => (l + r) * 0.5,
            };
            let support = ankle + dir(base[t].yaw) * p.ankle_back_m;
            // f32 second differences amplify rounding by 1/w² ≈ 90.
            assert!(zmp.distance(support) < 1e-3, "frame {t}: zero-moment point {zmp} vs support {support}");
            if feet[0].planted[t] != feet[1].planted[t] {
                let stance_left = feet[0].planted[t];
                toward_stance.1 += 1;
                toward_stance.0 += usize::from((shift[t].y > 0.0) == stance_left);
            }
        }
        assert!(toward_stance.1 > 50 && toward_stance.0 * 10 >= toward_stance.1 * 9, "sways toward the stance foot in {toward_stance:?} single-support frames");
    }

    #[test]
    fn swing_lifts_before_travelling() {
        assert_eq!(swing_shape(0.0), (0.0, 0.0));
        assert_eq!(swing_shape(1.0), (1.0, 0.0));
        let (p, h) = swing_shape(LIFT_FRACTION);
        assert!(p == 0.0 && h > 0.05, "{p} {h}");
        assert!((swing_shape(0.5).1 - 1.0).abs() < 1e-6);
    }
}

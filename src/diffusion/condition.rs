//! The paper's conditions C of one window: the masked motion S (the values that are given, per
//! token) with its mask, and the object's geometry as a BPS feature in the window's axes.
//!
//! Given values (METRICS.md protocol): the whole initial frame (token 0, with its time); the
//! object's x, y at frames 29, 59, 89 and x, y, z at frame 119 (with their times); in the dense
//! layout every token's time. Everything is in normalised canonical coordinates, so the same
//! numbers come from a dataset window (training, `generate --data`) and from a user's spec.

use super::tokens::{frame_token, TokenLayout, CONDITION_FRAMES, TIME, TOKEN_DIM, time_of_frame};
use crate::data::dataset::WINDOW_LEN;
use crate::geometry::bps::bps_of_rotated;
use crate::geometry::query::MeshQuery;
use crate::motion::features::{canonicalize, CanonicalFrame, PositionNormalizer, FRAME_DIM, OBJ_POS, OBJ_ROT};
use crate::motion::rotation::mat3_from_rows;
use anyhow::{ensure, Result};
use glam::{Mat3, Vec3};

/// What is known about a window before generating it (normalised canonical coordinates).
#[derive(Clone, Debug, PartialEq)]
pub struct WindowCondition {
    /// Frame 0: the full 220-float frame (contacts in {0, 1}).
    pub first: Vec<f32>,
    /// Object centroid x, y at frames 29, 59, 89.
    pub waypoints_xy: [[f32; 2]; 3],
    /// Object centroid x, y, z at frame 119.
    pub goal: [f32; 3],
    /// Whether `goal[2]` is given (inside a long sequence only the x, y of a waypoint are).
    pub goal_z_known: bool,
    /// The object's rotation at frame 0 in canonical axes (for its BPS feature).
    pub object_rotation: Mat3,
}

impl WindowCondition {
    /// The conditions of a normalised canonical window [120, 220] (the ground truth's own).
    pub fn from_window(window: &[f32], object_rotation: Mat3) -> Result<WindowCondition> {
        ensure!(window.len() == WINDOW_LEN * FRAME_DIM, "a window must have {WINDOW_LEN} frames, got {} floats", window.len());
        let obj = |f: usize| &window[f * FRAME_DIM + OBJ_POS.start..f * FRAME_DIM + OBJ_POS.end];
        let [_, a, b, c, goal] = CONDITION_FRAMES;
        Ok(WindowCondition {
            first: window[..FRAME_DIM].to_vec(),
            waypoints_xy: [a, b, c].map(|f| [obj(f)[0], obj(f)[1]]),
            goal: [obj(goal)[0], obj(goal)[1], obj(goal)[2]],
            goal_z_known: true,
            object_rotation,
        })
    }

    /// Conditions from world values: the first frame (220 floats, world axes, metres), object
    /// centroid targets at frames 29, 59, 89 (x, y used) and 119 (z used when `goal_z_known`).
    /// Returns them with the canonical frame of `first` (to bring the result back to the world).
    pub fn from_world(first: &[f32], targets: [Vec3; 4], goal_z_known: bool, normalizer: &PositionNormalizer) -> Result<(WindowCondition, CanonicalFrame)> {
        ensure!(first.len() == FRAME_DIM, "the first frame must have {FRAME_DIM} floats, got {}", first.len());
        let mut frames = first.repeat(5);
        for (k, t) in targets.iter().enumerate() {
            frames[(k + 1) * FRAME_DIM + OBJ_POS.start..(k + 1) * FRAME_DIM + OBJ_POS.end].copy_from_slice(&t.to_array());
        }
        let canonical = canonicalize(&mut frames)?;
        let object_rotation = rotation_of(&frames[..FRAME_DIM]);
        normalizer.normalize(&mut frames)?;
        let obj = |k: usize| &frames[k * FRAME_DIM + OBJ_POS.start..k * FRAME_DIM + OBJ_POS.end];
        let cond = WindowCondition {
            first: frames[..FRAME_DIM].to_vec(),
            waypoints_xy: [1, 2, 3].map(|k| [obj(k)[0], obj(k)[1]]),
            goal: [obj(4)[0], obj(4)[1], obj(4)[2]],
            goal_z_known,
            object_rotation,
        };
        Ok((cond, canonical))
    }

    /// S and its mask, [tokens, TOKEN_DIM] each (row-major), for `layout`.
    pub fn token_conditions(&self, layout: TokenLayout) -> (Vec<f32>, Vec<f32>) {
        let n = layout.tokens();
        let mut values = vec![0.0f32; n * TOKEN_DIM];
        let mut mask = vec![0.0f32; n * TOKEN_DIM];
        let mut give = |token: usize, index: usize, value: f32| {
            values[token * TOKEN_DIM + index] = value;
            mask[token * TOKEN_DIM + index] = 1.0;
        };
        if layout.times_known() {
            for t in 0..n {
                give(t, TIME, time_of_frame(t));
            }
        }
        let tokens = layout.condition_tokens();
        for (i, v) in frame_token(&self.first, 0).enumerate() {
            give(tokens[0], i, v);
        }
        for (k, xy) in self.waypoints_xy.iter().enumerate() {
            let token = tokens[k + 1];
            give(token, OBJ_POS.start, xy[0]);
            give(token, OBJ_POS.start + 1, xy[1]);
            give(token, TIME, time_of_frame(CONDITION_FRAMES[k + 1]));
        }
        let token = tokens[4];
        give(token, OBJ_POS.start, self.goal[0]);
        give(token, OBJ_POS.start + 1, self.goal[1]);
        if self.goal_z_known {
            give(token, OBJ_POS.start + 2, self.goal[2]);
        }
        give(token, TIME, time_of_frame(CONDITION_FRAMES[4]));
        (values, mask)
    }
}

/// The object rotation of a frame (its 3×3 rows).
pub fn rotation_of(frame: &[f32]) -> Mat3 {
    mat3_from_rows(&std::array::from_fn(|i| frame[OBJ_ROT.start + i]))
}

/// A world window [120, 220] in canonical axes (positions in metres) and its canonical frame.
pub fn canonical_window(world: &[f32]) -> Result<(Vec<f32>, CanonicalFrame)> {
    let mut w = world.to_vec();
    let c = canonicalize(&mut w)?;
    Ok((w, c))
}

/// The object's geometry condition: the BPS feature of its rest mesh (`query`, centred at
/// `centre`) rotated as at frame 0 in canonical axes.
pub fn object_bps(query: &MeshQuery, centre: Vec3, cond: &WindowCondition) -> Vec<f32> {
    bps_of_rotated(query, centre, cond.object_rotation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::tokens::{encode_tokens, DEFAULT_KEY_TOKENS};

    fn ramp_window() -> Vec<f32> {
        (0..WINDOW_LEN * FRAME_DIM).map(|i| ((i * 37) % 101) as f32 / 101.0).collect()
    }

    #[test]
    fn given_values_equal_the_tokens_they_condition() {
        let w = ramp_window();
        let cond = WindowCondition::from_window(&w, Mat3::IDENTITY).unwrap();
        for layout in [TokenLayout::DEFAULT, TokenLayout::Dense] {
            let frames: Vec<usize> = match layout {
                TokenLayout::Dense => (0..WINDOW_LEN).collect(),
                _ => CONDITION_FRAMES.iter().copied().chain(1..=DEFAULT_KEY_TOKENS - 5).collect(),
            };
            let tokens = encode_tokens(&w, &frames).unwrap();
            let (values, mask) = cond.token_conditions(layout);
            let given = mask.iter().filter(|&&m| m == 1.0).count();
            let expected = TOKEN_DIM + 3 * 3 + 4 + if layout.times_known() { WINDOW_LEN - 5 } else { 0 };
            assert_eq!(given, expected, "{layout:?}");
            for (i, m) in mask.iter().enumerate() {
                if *m == 1.0 {
                    assert_eq!(values[i], tokens[i], "{layout:?} value {i}");
                } else {
                    assert_eq!(values[i], 0.0);
                }
            }
        }
    }
}

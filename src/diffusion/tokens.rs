//! The fixed-size token set the generator denoises, and its decoding back to key frames.
//!
//! A 120-frame window (canonical axes, positions normalised) becomes `tokens` rows of
//! [`TOKEN_DIM`] floats: the 220-float frame vector with its contact labels mapped from {0, 1} to
//! {−1, 1}, then the frame's time mapped from 0..=119 to [−1, 1]. Every value then lies in about
//! [−1, 1], the range the diffusion noise is scaled for. Layouts:
//! - [`TokenLayout::Keys`] (the method): token 0 = frame 0, tokens 1-4 = frames 29, 59, 89, 119
//!   (the condition frames), then the other key actions in time order, chosen by the max-error
//!   split with the condition frames forced and, below the threshold, by the same greedy rule
//!   until the budget is used. The model predicts the free tokens' times itself.
//! - [`TokenLayout::Dense`] (the "w/o key action" ablation): all 120 frames in time order.

use crate::data::dataset::WINDOW_LEN;
use crate::motion::features::{CONTACT, FRAME_DIM, JOINT_ROT6D, OBJ_POS, OBJ_ROT};
use crate::motion::keyactions::{default_joint_weights, extract, ExtractOptions};
use crate::motion::rotation::{mat3_from_6d, mat3_to_6d, mat3_to_rows};
use crate::motion::skeleton::NUM_JOINTS;
use anyhow::{bail, ensure, Result};
use serde::{Deserialize, Serialize};

/// Frames of a window that carry conditions (METRICS.md): full pose at 0, object x, y at 29, 59,
/// 89, object x, y, z at 119.
pub const CONDITION_FRAMES: [usize; 5] = [0, 29, 59, 89, 119];
/// Floats per token: the frame vector and its time.
pub const TOKEN_DIM: usize = FRAME_DIM + 1;
/// Index of the time in a token.
pub const TIME: usize = FRAME_DIM;
/// Default number of key-action tokens per window (the 5 condition frames included).
pub const DEFAULT_KEY_TOKENS: usize = 25;
/// Weighted-error threshold below which the greedy split would stop (m); tokens beyond it are
/// filled by the same rule, so it only decides which keys are "needed" in statistics.
const KEY_THRESHOLD_M: f32 = 1e-6;

/// How a window becomes tokens.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TokenLayout {
    /// `tokens` key actions; `weighted` = critical joints weigh 1.0, the others 0.5 (else all 1.0).
    Keys { tokens: usize, weighted: bool },
    /// Every frame of the window.
    Dense,
}

impl TokenLayout {
    /// The method's layout: 25 weighted key actions.
    pub const DEFAULT: TokenLayout = TokenLayout::Keys { tokens: DEFAULT_KEY_TOKENS, weighted: true };

    /// Tokens per window.
    pub fn tokens(&self) -> usize {
        match self {
            TokenLayout::Keys { tokens, .. } => *tokens,
            TokenLayout::Dense => WINDOW_LEN,
        }
    }

    /// Token index of each condition frame (same order as [`CONDITION_FRAMES`]).
    pub fn condition_tokens(&self) -> [usize; 5] {
        match self {
            TokenLayout::Keys { .. } => [0, 1, 2, 3, 4],
            TokenLayout::Dense => CONDITION_FRAMES,
        }
    }

    /// Whether every token's time is known in advance (dense: yes; keys: only the condition tokens').
    pub fn times_known(&self) -> bool {
        matches!(self, TokenLayout::Dense)
    }

    pub fn validate(&self) -> Result<()> {
        if let TokenLayout::Keys { tokens, .. } = self {
            ensure!((CONDITION_FRAMES.len()..=WINDOW_LEN).contains(tokens),
                "a key-action window needs between {} and {WINDOW_LEN} tokens, got {tokens}", CONDITION_FRAMES.len());
        }
        Ok(())
    }

    /// The frame of each token for a window of 120 frames (metres, any axes): condition frames
    /// first, then the other keys in time order (keys layout); 0..120 (dense).
    pub fn token_frames(&self, window: &[f32]) -> Result<Vec<usize>> {
        ensure!(window.len() == WINDOW_LEN * FRAME_DIM, "a window must have {WINDOW_LEN} frames, got {} floats", window.len());
        let TokenLayout::Keys { tokens, weighted } = *self else { return Ok((0..WINDOW_LEN).collect()) };
        self.validate()?;
        let joint_weights = if weighted { default_joint_weights() } else { [1.0; NUM_JOINTS] };
        let opts = ExtractOptions { threshold_m: KEY_THRESHOLD_M, joint_weights, forced: CONDITION_FRAMES.to_vec(), max_keys: Some(tokens) };
        let mut keys = extract(window, &opts)?;
        fill_largest_gaps(&mut keys, tokens);
        let free = keys.into_iter().filter(|k| !CONDITION_FRAMES.contains(k));
        Ok(CONDITION_FRAMES.iter().copied().chain(free).collect())
    }
}

/// Adds the middle frame of the widest gap between keys until there are `budget` keys (for
/// windows whose motion is exactly piecewise linear, where the error split finds nothing more).
fn fill_largest_gaps(keys: &mut Vec<usize>, budget: usize) {
    while keys.len() < budget {
        let Some((a, b)) = keys.windows(2).map(|w| (w[0], w[1])).filter(|(a, b)| b - a > 1).max_by_key(|(a, b)| b - a) else { return };
        keys.push((a + b) / 2);
        keys.sort_unstable();
    }
}

/// Frame index (0..=119) → token time in [−1, 1].
pub fn time_of_frame(frame: usize) -> f32 {
    2.0 * frame as f32 / (WINDOW_LEN - 1) as f32 - 1.0
}

/// Token time → the nearest frame index, clamped to the window.
pub fn frame_of_time(time: f32) -> usize {
    let f = ((time + 1.0) * 0.5 * (WINDOW_LEN - 1) as f32).round();
    if f.is_nan() { 0 } else { f.clamp(0.0, (WINDOW_LEN - 1) as f32) as usize }
}

/// Tokens [frames.len(), TOKEN_DIM] of a normalised canonical window at `frames`.
pub fn encode_tokens(window: &[f32], frames: &[usize]) -> Result<Vec<f32>> {
    ensure!(window.len() == WINDOW_LEN * FRAME_DIM, "a window must have {WINDOW_LEN} frames, got {} floats", window.len());
    let mut out = Vec::with_capacity(frames.len() * TOKEN_DIM);
    for &f in frames {
        ensure!(f < WINDOW_LEN, "token frame {f} is outside the {WINDOW_LEN}-frame window");
        out.extend(frame_token(&window[f * FRAME_DIM..(f + 1) * FRAME_DIM], f));
    }
    Ok(out)
}

/// The token of one normalised canonical frame (220 floats) at window frame `f`.
pub fn frame_token(frame: &[f32], f: usize) -> impl Iterator<Item = f32> + '_ {
    let values = frame.iter().enumerate().map(|(i, &x)| if CONTACT.contains(&i) { 2.0 * x - 1.0 } else { x });
    values.chain(std::iter::once(time_of_frame(f)))
}

/// Per-float weights of the L1 loss over a token ([`TOKEN_DIM`]): the object position's 3 floats
/// weigh `object_weight` against 1 for every other float, rescaled to mean 1 so the loss keeps
/// its scale. Why: with equal weights the object's position is 3 of 221 floats, and the model
/// learns to copy a resting object from token 0 far later than it learns the body.
pub fn loss_weights(object_weight: f32) -> Vec<f32> {
    let mut w: Vec<f32> = (0..TOKEN_DIM).map(|i| if OBJ_POS.contains(&i) { object_weight } else { 1.0 }).collect();
    let mean = w.iter().sum::<f32>() / TOKEN_DIM as f32;
    w.iter_mut().for_each(|x| *x /= mean);
    w
}

/// Key frames decoded from predicted tokens: frame indices strictly increasing from 0 to 119,
/// and their 220-float frames (still normalised, canonical).
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedKeys {
    pub frames: Vec<usize>,
    pub vectors: Vec<f32>,
}

/// Decodes tokens [n, TOKEN_DIM]: times rounded to frames (clamped to the window), sorted; when
/// two tokens land on one frame the one with the lower token index wins (the condition tokens come
/// first); contacts back to {0, 1} (predicted probability > 0.5); rotations re-orthonormalised.
/// Frames 0 and 119 must be present (the condition tokens pin them).
pub fn decode_tokens(tokens: &[f32]) -> Result<DecodedKeys> {
    ensure!(!tokens.is_empty() && tokens.len().is_multiple_of(TOKEN_DIM), "tokens must be a positive multiple of {TOKEN_DIM} floats, got {}", tokens.len());
    let mut by_frame: Vec<(usize, usize)> = tokens.chunks_exact(TOKEN_DIM).enumerate().map(|(i, t)| (frame_of_time(t[TIME]), i)).collect();
    by_frame.sort_unstable();
    by_frame.dedup_by_key(|(f, _)| *f);
    let frames: Vec<usize> = by_frame.iter().map(|(f, _)| *f).collect();
    if frames.first() != Some(&0) || frames.last() != Some(&(WINDOW_LEN - 1)) {
        bail!("decoded key frames {frames:?} do not span the window 0..={}", WINDOW_LEN - 1);
    }
    let mut vectors = Vec::with_capacity(frames.len() * FRAME_DIM);
    for &(_, i) in &by_frame {
        let mut v = tokens[i * TOKEN_DIM..i * TOKEN_DIM + FRAME_DIM].to_vec();
        clean_frame(&mut v);
        vectors.extend_from_slice(&v);
    }
    Ok(DecodedKeys { frames, vectors })
}

/// Contacts to {0, 1} (token value > 0), 6D rotations and the object's rotation rows made proper
/// rotations (Gram-Schmidt of the first two rows).
fn clean_frame(v: &mut [f32]) {
    for c in &mut v[CONTACT] {
        *c = if *c > 0.0 { 1.0 } else { 0.0 };
    }
    for o in JOINT_ROT6D.step_by(6) {
        let d: [f32; 6] = std::array::from_fn(|i| v[o + i]);
        v[o..o + 6].copy_from_slice(&mat3_to_6d(mat3_from_6d(&d)));
    }
    let rows: [f32; 6] = std::array::from_fn(|i| v[OBJ_ROT.start + i]);
    v[OBJ_ROT].copy_from_slice(&mat3_to_rows(mat3_from_6d(&rows)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_round_trip_and_clamp() {
        for f in [0, 1, 29, 59, 118, 119] {
            assert_eq!(frame_of_time(time_of_frame(f)), f);
        }
        assert_eq!(frame_of_time(-3.0), 0);
        assert_eq!(frame_of_time(7.0), 119);
        assert_eq!(frame_of_time(f32::NAN), 0);
    }

    #[test]
    fn loss_weights_have_mean_one_and_the_asked_object_ratio() {
        let w = loss_weights(20.0);
        assert!((w.iter().sum::<f32>() / TOKEN_DIM as f32 - 1.0).abs() < 1e-5);
        assert!((w[OBJ_POS.start] / w[TIME] - 20.0).abs() < 1e-4 && w[1] == w[0] && w[2] == w[0]);
        assert!(loss_weights(1.0).iter().all(|&x| x == 1.0));
    }

    #[test]
    fn gaps_fill_at_their_middles() {
        let mut k = vec![0, 10, 11, 20];
        fill_largest_gaps(&mut k, 6);
        assert_eq!(k, vec![0, 5, 10, 11, 15, 20]);
        let mut full = vec![0, 1, 2];
        fill_largest_gaps(&mut full, 5);
        assert_eq!(full, vec![0, 1, 2]);
    }

    #[test]
    fn dense_and_too_small_layouts() {
        let window = vec![0.0; WINDOW_LEN * FRAME_DIM];
        assert_eq!(TokenLayout::Dense.token_frames(&window).unwrap(), (0..120).collect::<Vec<_>>());
        let err = TokenLayout::Keys { tokens: 3, weighted: true }.token_frames(&window).unwrap_err().to_string();
        assert!(err.contains("between 5 and 120 tokens"), "{err}");
    }
}

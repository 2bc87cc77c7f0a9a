//! Key actions: the sparse frames the diffusion model predicts, and their interpolation back to
//! dense motion.
//!
//! Extraction (SimGenHOI): the first and last frames are keys. Between two neighbouring keys the
//! motion is approximated by interpolation (positions lerped, rotations slerped); a frame's error
//! is `max over joints of wⱼ · ‖jⱼ − ĵⱼ‖` (m) and a segment's error the max over its frames. The
//! segment with the largest error is split at its worst frame, which becomes a key, until every
//! segment's error is below the threshold (or the key budget is spent). Splitting the globally
//! worst segment first gives the same keys as splitting every segment recursively when there is
//! no budget, and the most useful keys first when there is one.

use super::features::{frame_count, Frame, CONTACT, FRAME_DIM, JOINT_POS, JOINT_ROT6D, OBJ_POS, OBJ_ROT};
use super::rotation::{mat3_to_rows, quat_from_6d, quat_to_6d, slerp};
use super::skeleton::{is_critical, NUM_JOINTS, NUM_ROT_JOINTS};
use anyhow::{ensure, Context, Result};
use glam::{Mat3, Quat, Vec3};

/// Weight of a critical joint (wrists, palms, ankles, toes): the threshold applies to them in metres.
pub const CRITICAL_JOINT_WEIGHT: f32 = 1.0;
/// Weight of every other joint: they may stray twice as far (in metres) as the critical ones.
pub const OTHER_JOINT_WEIGHT: f32 = 0.5;
/// Default extraction threshold on the weighted joint error (m).
pub const DEFAULT_THRESHOLD_M: f32 = 0.05;

/// Per-joint weights: [`CRITICAL_JOINT_WEIGHT`] for the critical joints, [`OTHER_JOINT_WEIGHT`] else.
pub fn default_joint_weights() -> [f32; NUM_JOINTS] {
    std::array::from_fn(|j| if is_critical(j) { CRITICAL_JOINT_WEIGHT } else { OTHER_JOINT_WEIGHT })
}

/// Options of [`extract`].
#[derive(Clone, Debug, PartialEq)]
pub struct ExtractOptions {
    /// Stop when every segment's weighted error is below this (m, > 0).
    pub threshold_m: f32,
    /// Weight of each of the 24 joints in the error (>= 0).
    pub joint_weights: [f32; NUM_JOINTS],
    /// Frames that are always keys (e.g. the waypoint frames 29, 59, 89, 119 of a window).
    pub forced: Vec<usize>,
    /// Upper bound on the number of keys, endpoints and forced frames included.
    pub max_keys: Option<usize>,
}

impl Default for ExtractOptions {
    fn default() -> Self {
        ExtractOptions { threshold_m: DEFAULT_THRESHOLD_M, joint_weights: default_joint_weights(), forced: Vec::new(), max_keys: None }
    }
}

/// The frames strictly between two neighbouring keys `a` and `b`, with their worst frame.
#[derive(Clone, Copy, Debug)]
struct Segment {
    a: usize,
    b: usize,
    /// Largest weighted error (m) of an interior frame and where it is; (0, None) without interior.
    error_m: f32,
    worst: Option<usize>,
}

/// Key frame indices (sorted, first and last frame included) of `frames` (a positive multiple of
/// 220 floats).
pub fn extract(frames: &[f32], opts: &ExtractOptions) -> Result<Vec<usize>> {
    let n = frame_count(frames)?;
    let mut keys = mandatory_keys(n, opts)?;
    let mut segments: Vec<Segment> = keys.windows(2).map(|k| segment(frames, k[0], k[1], &opts.joint_weights)).collect();
    let budget = opts.max_keys.unwrap_or(usize::MAX);
    while keys.len() < budget {
        let Some((i, worst)) = worst_segment(&segments, opts.threshold_m) else { break };
        let s = segments[i];
        segments.splice(i..=i, [segment(frames, s.a, worst, &opts.joint_weights), segment(frames, worst, s.b, &opts.joint_weights)]);
        keys.push(worst);
    }
    keys.sort_unstable();
    Ok(keys)
}

/// Endpoints and forced frames, sorted and deduplicated, after checking the options.
fn mandatory_keys(n: usize, opts: &ExtractOptions) -> Result<Vec<usize>> {
    ensure!(opts.threshold_m.is_finite() && opts.threshold_m > 0.0, "key-action threshold must be a positive number of metres, got {}", opts.threshold_m);
    ensure!(opts.joint_weights.iter().all(|w| w.is_finite() && *w >= 0.0), "joint weights must be finite and >= 0, got {:?}", opts.joint_weights);
    if let Some(bad) = opts.forced.iter().find(|&&f| f >= n) {
        anyhow::bail!("forced key frame {bad} is outside the motion's {n} frames (0..{})", n - 1);
    }
    let mut keys: Vec<usize> = [0, n - 1].into_iter().chain(opts.forced.iter().copied()).collect();
    keys.sort_unstable();
    keys.dedup();
    if let Some(max) = opts.max_keys {
        ensure!(max >= keys.len(), "--max-keys {max} is fewer than the {} frames that must be keys (first, last and forced frames)", keys.len());
    }
    Ok(keys)
}

/// The segment with the largest error at or above the threshold, and its worst frame.
fn worst_segment(segments: &[Segment], threshold_m: f32) -> Option<(usize, usize)> {
    let mut best: Option<(usize, usize, f32)> = None;
    for (i, s) in segments.iter().enumerate() {
        if let Some(worst) = s.worst {
            if s.error_m >= threshold_m && best.is_none_or(|(_, _, e)| s.error_m > e) {
                best = Some((i, worst, s.error_m));
            }
        }
    }
    best.map(|(i, worst, _)| (i, worst))
}

/// Error of the linear interpolation of joint positions between keys `a` and `b`.
fn segment(frames: &[f32], a: usize, b: usize, weights: &[f32; NUM_JOINTS]) -> Segment {
    let (fa, fb) = (frame_at(frames, a), frame_at(frames, b));
    let mut seg = Segment { a, b, error_m: 0.0, worst: None };
    for t in a + 1..b {
        let s = fraction(a, b, t);
        let f = frame_at(frames, t);
        let e = (0..NUM_JOINTS)
            .map(|j| {
                let approx = lerp(Frame::joint_from_vector(fa, j), Frame::joint_from_vector(fb, j), s);
                weights[j] * (Frame::joint_from_vector(f, j) - approx).length()
            })
            .fold(0.0, f32::max);
        if seg.worst.is_none() || e > seg.error_m {
            seg.error_m = e;
            seg.worst = Some(t);
        }
    }
    seg
}

fn frame_at(frames: &[f32], t: usize) -> &[f32] {
    &frames[t * FRAME_DIM..(t + 1) * FRAME_DIM]
}

/// Where frame `t` lies between keys `a` and `b`, in [0, 1].
fn fraction(a: usize, b: usize, t: usize) -> f32 {
    (t - a) as f32 / (b - a) as f32
}

/// The one lerp extraction and interpolation share, so the errors extraction measures are exactly
/// those of [`interpolate`].
fn lerp(a: Vec3, b: Vec3, s: f32) -> Vec3 {
    a + (b - a) * s
}

/// The key frames of `frames` at `indices`, [indices.len(), 220] row-major.
pub fn key_frames(frames: &[f32], indices: &[usize]) -> Result<Vec<f32>> {
    let n = frame_count(frames)?;
    let mut out = Vec::with_capacity(indices.len() * FRAME_DIM);
    for &k in indices {
        ensure!(k < n, "key frame {k} is outside the motion's {n} frames");
        out.extend_from_slice(frame_at(frames, k));
    }
    Ok(out)
}

/// A key frame with its rotations decoded once. Every rotation, the object's 3x3 included, is
/// read from its first two rows through Gram-Schmidt, so keys from a network that are not quite
/// orthonormal still interpolate through proper rotations.
struct DecodedKey<'a> {
    vector: &'a [f32],
    obj_rot: Quat,
    joint_rot: [Quat; NUM_ROT_JOINTS],
}

impl<'a> DecodedKey<'a> {
    fn new(vector: &'a [f32]) -> DecodedKey<'a> {
        let two_rows = |o: usize| -> Quat { quat_from_6d(&std::array::from_fn(|i| vector[o + i])) };
        DecodedKey {
            vector,
            obj_rot: two_rows(OBJ_ROT.start),
            joint_rot: std::array::from_fn(|j| two_rows(JOINT_ROT6D.start + 6 * j)),
        }
    }
}

/// Dense frames from key frames: `keys` holds one 220-float frame per entry of `indices`
/// (strictly increasing frame numbers); the result covers frames `indices[0]..=indices[last]`.
/// Key frames are copied verbatim. Between keys: object and joint positions are lerped, the
/// object rotation and the 22 joint rotations slerped (6D -> matrix -> quaternion, shorter arc),
/// and each contact label is that of the NEARER key (the earlier one at the exact midpoint), so a
/// contact switches halfway between the keys that disagree.
pub fn interpolate(indices: &[usize], keys: &[f32]) -> Result<Vec<f32>> {
    ensure!(!indices.is_empty(), "no key frames to interpolate");
    ensure!(keys.len() == indices.len() * FRAME_DIM,
        "{} key frame indices but {} floats of key frames (expected {} = indices x {FRAME_DIM})", indices.len(), keys.len(), indices.len() * FRAME_DIM);
    ensure!(indices.windows(2).all(|w| w[0] < w[1]), "key frame indices must be strictly increasing, got {indices:?}");
    let decoded: Vec<DecodedKey> = keys.chunks_exact(FRAME_DIM).map(DecodedKey::new).collect();
    let (first, last) = (indices[0], indices[indices.len() - 1]);
    let mut out = Vec::with_capacity((last - first + 1) * FRAME_DIM);
    out.extend_from_slice(decoded[0].vector);
    for (k, pair) in indices.windows(2).enumerate() {
        let (ka, kb) = (&decoded[k], &decoded[k + 1]);
        for t in pair[0] + 1..pair[1] {
            out.extend_from_slice(&blend(ka, kb, fraction(pair[0], pair[1], t)));
        }
        out.extend_from_slice(kb.vector);
    }
    Ok(out)
}

/// The frame a fraction `s` of the way from key `a` to key `b`.
fn blend(a: &DecodedKey, b: &DecodedKey, s: f32) -> [f32; FRAME_DIM] {
    let (va, vb) = (a.vector, b.vector);
    let mut out = [0.0; FRAME_DIM];
    for o in std::iter::once(OBJ_POS.start).chain(JOINT_POS.step_by(3)) {
        let p = lerp(Vec3::from_slice(&va[o..o + 3]), Vec3::from_slice(&vb[o..o + 3]), s);
        out[o..o + 3].copy_from_slice(&p.to_array());
    }
    out[OBJ_ROT].copy_from_slice(&mat3_to_rows(Mat3::from_quat(slerp(a.obj_rot, b.obj_rot, s))));
    for j in 0..NUM_ROT_JOINTS {
        let o = JOINT_ROT6D.start + 6 * j;
        out[o..o + 6].copy_from_slice(&quat_to_6d(slerp(a.joint_rot[j], b.joint_rot[j], s)));
    }
    let nearer = if s <= 0.5 { va } else { vb };
    out[CONTACT].copy_from_slice(&nearer[CONTACT]);
    out
}

/// How well a reconstruction matches the original motion (both [n, 220], same n).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ReconstructionError {
    /// Largest joint position error over frames and joints (m).
    pub max_joint_m: f32,
    /// Mean joint position error over frames and joints (m).
    pub mean_joint_m: f32,
    /// Largest weighted joint error (m): what extraction keeps below its threshold.
    pub max_weighted_m: f32,
    /// Largest object centroid error (m).
    pub max_object_m: f32,
    /// Fraction of (frame, label) contact pairs that agree (labels read as > 0.5).
    pub contact_agreement: f32,
}

/// Compares a reconstruction with the original, weighting joints by `weights` for `max_weighted_m`.
pub fn reconstruction_error(original: &[f32], reconstructed: &[f32], weights: &[f32; NUM_JOINTS]) -> Result<ReconstructionError> {
    let n = frame_count(original).context("original motion")?;
    ensure!(reconstructed.len() == original.len(),
        "reconstruction has {} frames, the original {n}", reconstructed.len() / FRAME_DIM);
    let mut e = ReconstructionError { max_joint_m: 0.0, mean_joint_m: 0.0, max_weighted_m: 0.0, max_object_m: 0.0, contact_agreement: 0.0 };
    let (mut sum_m, mut agree) = (0.0f64, 0usize);
    for (f, r) in original.chunks_exact(FRAME_DIM).zip(reconstructed.chunks_exact(FRAME_DIM)) {
        for (j, w) in weights.iter().enumerate() {
            let d = (Frame::joint_from_vector(f, j) - Frame::joint_from_vector(r, j)).length();
            sum_m += d as f64;
            e.max_joint_m = e.max_joint_m.max(d);
            e.max_weighted_m = e.max_weighted_m.max(w * d);
        }
        let obj = Vec3::from_slice(&f[OBJ_POS]) - Vec3::from_slice(&r[OBJ_POS]);
        e.max_object_m = e.max_object_m.max(obj.length());
        agree += f[CONTACT].iter().zip(&r[CONTACT]).filter(|(a, b)| (**a > 0.5) == (**b > 0.5)).count();
    }
    e.mean_joint_m = (sum_m / (n * NUM_JOINTS) as f64) as f32;
    e.contact_agreement = agree as f32 / (n * CONTACT.len()) as f32;
    Ok(e)
}

/// Key-action statistics of a motion cut into consecutive, non-overlapping windows.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct KeyActionSummary {
    /// Windows evaluated (a trailing part shorter than the window is left out).
    pub windows: usize,
    /// Frames in those windows.
    pub frames: usize,
    /// Key frames over all windows.
    pub keys: usize,
    pub min_keys_per_window: usize,
    pub max_keys_per_window: usize,
    /// Largest joint position error of the interpolated motion (m).
    pub max_joint_error_m: f32,
    /// Mean joint position error of the interpolated motion over frames and joints (m).
    pub mean_joint_error_m: f32,
    /// Largest weighted joint error (m), below the threshold unless the key budget ran out.
    pub max_weighted_error_m: f32,
    /// Largest object centroid error of the interpolated motion (m).
    pub max_object_error_m: f32,
    /// Fraction of contact labels the interpolated motion gets right.
    pub contact_agreement: f32,
}

impl KeyActionSummary {
    /// Extracts key actions from every whole `window_len`-frame window of `frames` (windows start
    /// at frames 0, window_len, 2·window_len, ...), interpolates them back and measures the error.
    /// `None` when the motion is shorter than one window.
    pub fn of_motion(frames: &[f32], window_len: usize, opts: &ExtractOptions) -> Result<Option<KeyActionSummary>> {
        frame_count(frames)?;
        ensure!(window_len >= 2, "a key-action window needs at least 2 frames, got {window_len}");
        let parts = frames
            .chunks_exact(window_len * FRAME_DIM)
            .enumerate()
            .map(|(w, window)| Self::of_window(window, opts).with_context(|| format!("window {w} (frames {}..{})", w * window_len, (w + 1) * window_len)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self::combine(&parts))
    }

    fn of_window(window: &[f32], opts: &ExtractOptions) -> Result<KeyActionSummary> {
        let keys = extract(window, opts)?;
        let e = reconstruction_error(window, &interpolate(&keys, &key_frames(window, &keys)?)?, &opts.joint_weights)?;
        Ok(KeyActionSummary {
            windows: 1,
            frames: window.len() / FRAME_DIM,
            keys: keys.len(),
            min_keys_per_window: keys.len(),
            max_keys_per_window: keys.len(),
            max_joint_error_m: e.max_joint_m,
            mean_joint_error_m: e.mean_joint_m,
            max_weighted_error_m: e.max_weighted_m,
            max_object_error_m: e.max_object_m,
            contact_agreement: e.contact_agreement,
        })
    }

    /// Pools summaries (maxima of maxima, frame-weighted means); `None` for an empty list.
    pub fn combine(parts: &[KeyActionSummary]) -> Option<KeyActionSummary> {
        let min_keys_per_window = parts.iter().map(|p| p.min_keys_per_window).min()?;
        let max_keys_per_window = parts.iter().map(|p| p.max_keys_per_window).max()?;
        let frames: usize = parts.iter().map(|p| p.frames).sum();
        let weighted_mean = |f: fn(&KeyActionSummary) -> f32| {
            (parts.iter().map(|p| f(p) as f64 * p.frames as f64).sum::<f64>() / frames as f64) as f32
        };
        let max = |f: fn(&KeyActionSummary) -> f32| parts.iter().map(f).fold(0.0, f32::max);
        Some(KeyActionSummary {
            windows: parts.iter().map(|p| p.windows).sum(),
            frames,
            keys: parts.iter().map(|p| p.keys).sum(),
            min_keys_per_window,
            max_keys_per_window,
            max_joint_error_m: max(|p| p.max_joint_error_m),
            mean_joint_error_m: weighted_mean(|p| p.mean_joint_error_m),
            max_weighted_error_m: max(|p| p.max_weighted_error_m),
            max_object_error_m: max(|p| p.max_object_error_m),
            contact_agreement: weighted_mean(|p| p.contact_agreement),
        })
    }

    /// Mean number of key frames per window.
    pub fn keys_per_window(&self) -> f32 {
        self.keys as f32 / self.windows as f32
    }

    /// Dense frames per key frame.
    pub fn compression_ratio(&self) -> f32 {
        self.frames as f32 / self.keys as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::rotation::{geodesic_angle, quat_from_mat3};
    use crate::motion::test_support::{smooth_random_motion, Rng};

    /// Every position moves at its own constant velocity; rotations and contacts are constant.
    fn constant_velocity_motion(rng: &mut Rng, n: usize) -> Vec<f32> {
        let (_, base) = smooth_random_motion(rng, 1);
        let velocity: Vec<Vec3> = (0..=NUM_JOINTS).map(|_| rng.vec3(0.05)).collect();
        let mut frames = Vec::with_capacity(n * FRAME_DIM);
        for t in 0..n {
            let mut f = base.clone();
            for (k, o) in std::iter::once(OBJ_POS.start).chain(JOINT_POS.step_by(3)).enumerate() {
                let p = Vec3::from_slice(&f[o..o + 3]) + velocity[k] * t as f32;
                f[o..o + 3].copy_from_slice(&p.to_array());
            }
            frames.extend_from_slice(&f);
        }
        frames
    }

    fn reconstruct(frames: &[f32], keys: &[usize]) -> Vec<f32> {
        interpolate(keys, &key_frames(frames, keys).expect("keys in range")).expect("valid keys")
    }

    #[test]
    fn threshold_is_met_on_random_smooth_motions() {
        let mut rng = Rng::new(31);
        for threshold_m in [0.01, 0.03, 0.1] {
            for _ in 0..5 {
                let (_, frames) = smooth_random_motion(&mut rng, 120);
                let opts = ExtractOptions { threshold_m, ..ExtractOptions::default() };
                let keys = extract(&frames, &opts).expect("extract");
                assert_eq!((keys[0], keys[keys.len() - 1]), (0, 119));
                assert!(keys.windows(2).all(|w| w[0] < w[1]));
                assert!(keys.len() < 120, "threshold {threshold_m}: every frame became a key");
                let e = reconstruction_error(&frames, &reconstruct(&frames, &keys), &opts.joint_weights).expect("same length");
                assert!(e.max_weighted_m < threshold_m, "threshold {threshold_m}: error {}", e.max_weighted_m);
            }
        }
    }

    #[test]
    fn lower_thresholds_and_larger_budgets_only_add_keys() {
        let mut rng = Rng::new(32);
        let (_, frames) = smooth_random_motion(&mut rng, 120);
        let keys_at = |threshold_m, max_keys| extract(&frames, &ExtractOptions { threshold_m, max_keys, ..ExtractOptions::default() }).expect("extract");
        let coarse = keys_at(0.08, None);
        let fine = keys_at(0.02, None);
        assert!(fine.len() > coarse.len() && coarse.iter().all(|k| fine.contains(k)), "{coarse:?} vs {fine:?}");
        for max in 2..fine.len() {
            let (a, b) = (keys_at(0.02, Some(max)), keys_at(0.02, Some(max + 1)));
            assert_eq!(a.len(), max, "the budget is used when the threshold is not met");
            assert!(a.iter().all(|k| b.contains(k)));
        }
        assert_eq!(keys_at(0.02, Some(fine.len() + 5)), fine, "an unused budget changes nothing");
    }

    #[test]
    fn constant_velocity_motion_keeps_only_the_endpoints() {
        let mut rng = Rng::new(33);
        for n in [2, 3, 50, 120] {
            let frames = constant_velocity_motion(&mut rng, n);
            let opts = ExtractOptions { threshold_m: 1e-3, ..ExtractOptions::default() };
            assert_eq!(extract(&frames, &opts).expect("extract"), vec![0, n - 1]);
        }
        let one = constant_velocity_motion(&mut rng, 1);
        assert_eq!(extract(&one, &ExtractOptions::default()).expect("extract"), vec![0]);
    }

    #[test]
    fn forced_frames_are_keys_and_the_budget_is_respected() {
        let mut rng = Rng::new(34);
        let (_, frames) = smooth_random_motion(&mut rng, 120);
        let forced = vec![29, 59, 89, 119];
        let opts = ExtractOptions { threshold_m: 0.02, forced: forced.clone(), ..ExtractOptions::default() };
        let keys = extract(&frames, &opts).expect("extract");
        assert!(forced.iter().all(|f| keys.contains(f)), "{keys:?}");
        let e = reconstruction_error(&frames, &reconstruct(&frames, &keys), &opts.joint_weights).expect("same length");
        assert!(e.max_weighted_m < 0.02);
        for max in [5, 7, 10] {
            let capped = extract(&frames, &ExtractOptions { max_keys: Some(max), ..opts.clone() }).expect("extract");
            assert!(capped.len() <= max && forced.iter().all(|f| capped.contains(f)), "{capped:?}");
        }
        let constant = constant_velocity_motion(&mut rng, 120);
        assert_eq!(extract(&constant, &opts).expect("extract"), vec![0, 29, 59, 89, 119]);
    }

    #[test]
    fn bad_options_give_clear_errors() {
        let mut rng = Rng::new(35);
        let (_, frames) = smooth_random_motion(&mut rng, 20);
        let err = |opts: ExtractOptions| format!("{:#}", extract(&frames, &opts).expect_err("invalid"));
        assert!(err(ExtractOptions { forced: vec![20], ..Default::default() }).contains("outside"));
        assert!(err(ExtractOptions { max_keys: Some(2), forced: vec![5], ..Default::default() }).contains("fewer than the 3"));
        assert!(err(ExtractOptions { threshold_m: 0.0, ..Default::default() }).contains("positive"));
        let mut weights = default_joint_weights();
        weights[3] = f32::NAN;
        assert!(err(ExtractOptions { joint_weights: weights, ..Default::default() }).contains("weights"));
        assert!(extract(&frames[..100], &ExtractOptions::default()).is_err());
        assert!(interpolate(&[0, 0], &frames[..2 * FRAME_DIM]).is_err(), "not increasing");
        assert!(interpolate(&[0, 3], &frames[..FRAME_DIM]).is_err(), "too few floats");
        assert!(interpolate(&[], &[]).is_err());
        assert!(key_frames(&frames, &[25]).is_err());
    }

    #[test]
    fn interpolation_reproduces_key_frames_exactly() {
        let mut rng = Rng::new(36);
        let (_, frames) = smooth_random_motion(&mut rng, 60);
        let keys = [3, 10, 11, 30, 59];
        let dense = reconstruct(&frames, &keys);
        assert_eq!(dense.len(), (59 - 3 + 1) * FRAME_DIM);
        for k in keys {
            assert_eq!(frame_at(&dense, k - 3), frame_at(&frames, k), "key {k}");
        }
        assert_eq!(reconstruct(&frames, &[7]), frame_at(&frames, 7));
    }

    #[test]
    fn interpolation_lerps_slerps_and_takes_the_nearer_contact() {
        let key = |x: f32, yaw: f32, contact: f32| {
            Frame {
                obj_pos: Vec3::new(x, 0.0, 0.5),
                obj_rot: Mat3::from_rotation_z(yaw),
                joint_pos: std::array::from_fn(|j| Vec3::new(x, j as f32, 1.0)),
                joint_rot: [Mat3::from_rotation_x(yaw); NUM_ROT_JOINTS],
                contact: [contact; 4],
            }
            .to_vector()
        };
        let keys = [key(0.0, 0.0, 0.0), key(4.0, 1.2, 1.0)].concat();
        let dense = interpolate(&[0, 4], &keys).expect("valid keys");
        for t in 1..4 {
            let f = Frame::from_vector(frame_at(&dense, t)).expect("frame");
            let s = t as f32 / 4.0;
            assert!((f.obj_pos - Vec3::new(4.0 * s, 0.0, 0.5)).length() < 1e-6);
            assert!((f.joint_pos[9] - Vec3::new(4.0 * s, 9.0, 1.0)).length() < 1e-6);
            assert!(geodesic_angle(quat_from_mat3(f.obj_rot), Quat::from_rotation_z(1.2 * s)) < 1e-4);
            assert!(geodesic_angle(quat_from_mat3(f.joint_rot[21]), Quat::from_rotation_x(1.2 * s)) < 1e-4);
            let expected_contact = if t <= 2 { 0.0 } else { 1.0 };
            assert_eq!(f.contact, [expected_contact; 4], "frame {t}");
        }
    }

    #[test]
    fn slightly_scaled_key_rotations_interpolate_through_proper_rotations() {
        let mut rng = Rng::new(38);
        let (_, frames) = smooth_random_motion(&mut rng, 9);
        let mut keys = key_frames(&frames, &[0, 8]).expect("keys in range");
        for key in keys.chunks_exact_mut(FRAME_DIM) {
            // Every rotation 5 % too long, as a network might predict it.
            for i in OBJ_ROT.chain(JOINT_ROT6D) {
                key[i] *= 1.05;
            }
        }
        let dense = interpolate(&[0, 8], &keys).expect("valid keys");
        for t in 1..8 {
            let f = frame_at(&dense, t);
            let obj = crate::motion::rotation::mat3_from_rows(&std::array::from_fn(|i| f[OBJ_ROT.start + i]));
            assert!((obj * obj.transpose()).abs_diff_eq(Mat3::IDENTITY, 1e-5) && (obj.determinant() - 1.0).abs() < 1e-5);
            let r0 = Vec3::from_slice(&f[JOINT_ROT6D.start..JOINT_ROT6D.start + 3]);
            assert!((r0.length() - 1.0).abs() < 1e-5, "6D rows are unit length");
        }
    }

    #[test]
    fn reconstruction_error_by_hand() {
        let a = [0.0; FRAME_DIM];
        let mut b = [0.0; FRAME_DIM];
        b[JOINT_POS.start + 3 * 20] = 0.3; // left wrist (critical) 0.3 m off along x
        b[JOINT_POS.start + 3 * 3 + 2] = 0.4; // spine1 0.4 m off along z
        b[OBJ_POS.start + 1] = 0.2;
        b[CONTACT.start] = 1.0;
        let e = reconstruction_error(&a, &b, &default_joint_weights()).expect("same length");
        assert!((e.max_joint_m - 0.4).abs() < 1e-6);
        assert!((e.max_weighted_m - 0.3).abs() < 1e-6, "0.3 x 1.0 beats 0.4 x 0.5");
        assert!((e.mean_joint_m - 0.7 / 24.0).abs() < 1e-6);
        assert!((e.max_object_m - 0.2).abs() < 1e-6);
        assert!((e.contact_agreement - 0.75).abs() < 1e-6);
        assert!(reconstruction_error(&a, &[0.0; 2 * FRAME_DIM], &default_joint_weights()).is_err());
    }

    #[test]
    fn summary_pools_windows() {
        let mut rng = Rng::new(37);
        let constant = constant_velocity_motion(&mut rng, 250);
        let opts = ExtractOptions { threshold_m: 1e-3, ..ExtractOptions::default() };
        let s = KeyActionSummary::of_motion(&constant, 120, &opts).expect("valid").expect("two windows");
        assert_eq!((s.windows, s.frames, s.keys), (2, 240, 4), "the 10-frame tail is left out");
        assert_eq!((s.keys_per_window(), s.compression_ratio()), (2.0, 60.0));
        assert!(s.max_joint_error_m < 1e-3 && s.contact_agreement == 1.0);
        assert!(KeyActionSummary::of_motion(&constant[..100 * FRAME_DIM], 120, &opts).expect("valid").is_none());
        let (_, smooth) = smooth_random_motion(&mut rng, 60);
        let a = KeyActionSummary::of_motion(&smooth, 60, &opts).expect("valid").expect("one window");
        let both = KeyActionSummary::combine(&[a.clone(), s.clone()]).expect("non-empty");
        assert_eq!((both.windows, both.frames, both.keys), (3, 300, a.keys + 4));
        assert_eq!((both.min_keys_per_window, both.max_keys_per_window), (2, a.keys));
        assert_eq!(both.max_joint_error_m, a.max_joint_error_m.max(s.max_joint_error_m));
        let mean = (a.mean_joint_error_m * 60.0 + s.mean_joint_error_m * 240.0) / 300.0;
        assert!((both.mean_joint_error_m - mean).abs() < 1e-7);
        assert!(KeyActionSummary::combine(&[]).is_none());
        assert!(KeyActionSummary::of_motion(&constant, 1, &opts).is_err());
    }
}

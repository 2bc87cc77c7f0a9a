//! Floor height H_feet and foot sliding FS (METRICS.md, after the CHOIS/OMOMO evaluation code).

use crate::motion::features::Frame;
use crate::motion::skeleton::{joint, TOES};

/// Toe speed below which a frame counts as static for the floor estimate (m/frame).
pub const TOE_STATIC_SPEED_M_PER_FRAME: f32 = 0.005;
/// DBSCAN neighbourhood radius for static toe heights (m).
pub const FLOOR_DBSCAN_EPS_M: f32 = 0.005;
/// DBSCAN minimum neighbourhood size, the point itself included (scikit-learn's `min_samples`).
pub const FLOOR_DBSCAN_MIN_POINTS: usize = 3;
/// Foot-sliding height threshold of the ankles (m above the floor).
pub const FS_ANKLE_HEIGHT_M: f32 = 0.08;
/// Foot-sliding height threshold of the toes (m above the floor).
pub const FS_TOE_HEIGHT_M: f32 = 0.04;
/// The joints foot sliding averages over, with their height thresholds (m).
pub const FS_JOINTS: [(usize, f32); 4] = [
    (joint::LEFT_ANKLE, FS_ANKLE_HEIGHT_M),
    (joint::LEFT_FOOT, FS_TOE_HEIGHT_M),
    (joint::RIGHT_ANKLE, FS_ANKLE_HEIGHT_M),
    (joint::RIGHT_FOOT, FS_TOE_HEIGHT_M),
];

/// Floor height of a motion (m): heights of toes 10/11 on frames where that toe moves less than
/// [`TOE_STATIC_SPEED_M_PER_FRAME`] to the next frame (the last frame reuses the previous speed),
/// clustered by 1-D DBSCAN; the median of the lowest cluster. With static frames but no cluster, the
/// median of all static heights (what CHOIS's code gets from its noise label); with no static frame
/// (or fewer than two frames), 0 like CHOIS.
pub fn floor_height_m(frames: &[Frame]) -> f32 {
    if frames.len() < 2 {
        return 0.0;
    }
    let mut heights = Vec::new();
    for toe in TOES {
        for t in 0..frames.len() {
            let (a, b) = if t + 1 < frames.len() { (t, t + 1) } else { (t - 1, t) };
            let speed = (frames[b].joint_pos[toe] - frames[a].joint_pos[toe]).length();
            if speed < TOE_STATIC_SPEED_M_PER_FRAME {
                heights.push(frames[t].joint_pos[toe].z);
            }
        }
    }
    if heights.is_empty() {
        return 0.0;
    }
    heights.sort_by(f32::total_cmp);
    match dbscan_1d_sorted(&heights, FLOOR_DBSCAN_EPS_M, FLOOR_DBSCAN_MIN_POINTS).first() {
        Some(lowest) => median_sorted(lowest),
        None => median_sorted(&heights),
    }
}

/// DBSCAN on sorted 1-D values: a core value has at least `min_points` values (itself included)
/// within `eps` (inclusive); cores closer than `eps` are density-connected; a non-core value within
/// `eps` of a core joins that core's cluster (the lower cluster when two reach it); the rest is
/// noise. Returns the clusters in ascending order, each sorted.
pub fn dbscan_1d_sorted(values: &[f32], eps: f32, min_points: usize) -> Vec<Vec<f32>> {
    let n = values.len();
    // Neighbourhood [lo[i], hi[i]) of each value, by two moving pointers over the sorted values.
    let (mut lo, mut hi) = (0usize, 0usize);
    let mut core = vec![false; n];
    for i in 0..n {
        while values[i] - values[lo] > eps {
            lo += 1;
        }
        while hi < n && values[hi] - values[i] <= eps {
            hi += 1;
        }
        core[i] = hi - lo >= min_points;
    }
    let mut label: Vec<Option<usize>> = vec![None; n];
    let mut clusters = 0;
    let mut last_core: Option<usize> = None;
    for i in (0..n).filter(|&i| core[i]) {
        match last_core {
            Some(c) if values[i] - values[c] <= eps => label[i] = label[c],
            _ => {
                label[i] = Some(clusters);
                clusters += 1;
            }
        }
        last_core = Some(i);
    }
    // Border values: nearest core below first (lower cluster), else nearest core above.
    let mut border = label.clone();
    for i in (0..n).filter(|&i| !core[i]) {
        let below = (0..i).rev().take_while(|&j| values[i] - values[j] <= eps).find(|&j| core[j]);
        let above = (i + 1..n).take_while(|&j| values[j] - values[i] <= eps).find(|&j| core[j]);
        border[i] = below.or(above).and_then(|j| label[j]);
    }
    let mut out = vec![Vec::new(); clusters];
    for (v, l) in values.iter().zip(border) {
        if let Some(l) = l {
            out[l].push(*v);
        }
    }
    out
}

/// Median of sorted values (mean of the two middle ones for an even count, like numpy).
pub fn median_sorted(values: &[f32]) -> f32 {
    let n = values.len();
    if n == 0 {
        return 0.0;
    }
    if n % 2 == 1 { values[n / 2] } else { 0.5 * (values[n / 2 - 1] + values[n / 2]) }
}

/// Foot sliding of one joint above `floor_m`: Σ over frames t < T−1 with height h_t < `threshold_m`
/// of d_t·(2 − 2^(h_t/threshold)), d_t the xy displacement to frame t+1 (m), divided by T, × 1000.
pub fn joint_foot_sliding(frames: &[Frame], joint: usize, threshold_m: f32, floor_m: f32) -> f32 {
    let t_len = frames.len();
    if t_len < 2 {
        return 0.0;
    }
    let sum: f32 = frames
        .windows(2)
        .map(|w| {
            let (p, q) = (w[0].joint_pos[joint], w[1].joint_pos[joint]);
            let h = p.z - floor_m;
            if h < threshold_m { (q - p).truncate().length() * (2.0 - 2f32.powf(h / threshold_m)) } else { 0.0 }
        })
        .sum();
    sum / t_len as f32 * 1000.0
}

/// FS of a motion above its floor height `floor_m`: mean of [`joint_foot_sliding`] over the two
/// ankles (0.08 m) and the two toes (0.04 m). Unit: mm per frame, height-weighted.
pub fn foot_sliding(frames: &[Frame], floor_m: f32) -> f32 {
    FS_JOINTS.iter().map(|&(j, h)| joint_foot_sliding(frames, j, h, floor_m)).sum::<f32>() / FS_JOINTS.len() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dbscan_separates_dense_groups_and_noise() {
        let v = [0.030, 0.031, 0.032, 0.050, 0.080, 0.081, 0.0815, 0.0905];
        let c = dbscan_1d_sorted(&v, 0.005, 3);
        assert_eq!(c, vec![vec![0.030, 0.031, 0.032], vec![0.080, 0.081, 0.0815]]);
        // A chain of values 4 mm apart is one cluster (density-connected through cores).
        let chain: Vec<f32> = (0..10).map(|i| i as f32 * 0.004).collect();
        assert_eq!(dbscan_1d_sorted(&chain, 0.005, 3).len(), 1);
        assert!(dbscan_1d_sorted(&[0.0, 0.1, 0.2], 0.005, 3).is_empty());
        // A border value (not core) within eps of a core belongs to its cluster.
        let b = dbscan_1d_sorted(&[0.0, 0.001, 0.002, 0.0065], 0.005, 3);
        assert_eq!(b, vec![vec![0.0, 0.001, 0.002, 0.0065]]);
    }

    #[test]
    fn median_like_numpy() {
        assert_eq!(median_sorted(&[1.0, 2.0, 4.0]), 2.0);
        assert_eq!(median_sorted(&[1.0, 2.0, 4.0, 10.0]), 3.0);
    }
}

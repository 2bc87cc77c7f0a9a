//! Where training episodes start: reference state initialisation weighted toward the starts the
//! policy fails from.
//!
//! Uniform initialisation spends most episodes where the policy already copes, while evaluation
//! runs every reference from its first frame and stops at the first failure, so one hard moment
//! (a grasp, a lift) hides everything after it. PHC samples hard *sequences* more often; here each
//! reference is cut into bins of `bin_frames` frames, and a bin is drawn with probability
//! proportional to its frame count × (`floor` + its recent failure rate), a failure being an
//! episode from that bin that a termination rule ended within `fail_steps` policy steps. The
//! rate is a Beta(1, 1)-smoothed ratio of decayed counts (`decay` per iteration), so a bin's
//! weight follows the current policy and an unvisited bin counts as failing half the time.
//!
//! The counts change only between steps, in environment order, so a run is the same for any
//! thread count; they are saved in checkpoints so a resumed run samples as an uninterrupted one.

use crate::rng::Rng;
use anyhow::{ensure, Result};
use serde::{Deserialize, Serialize};

/// Settings of failure-weighted starts (`TrainConfig::hard_starts`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardStartConfig {
    /// Frames per bin of a reference (30 = 1 s).
    pub bin_frames: usize,
    /// An episode that a termination rule ends within this many policy steps counts as failed.
    pub fail_steps: usize,
    /// Weight every bin keeps whatever its failure rate, so easy starts are still practised.
    pub floor: f32,
    /// Factor applied to every bin's counts once per iteration (1 = never forget).
    pub decay: f32,
}

/// Defaults sized for the default data and run: 360 train references of ~420 frames make ~2,600
/// bins of 2 s, and 64 environments end ~60 episodes per iteration (2,048 policy steps at ~35
/// per episode), so a decay of 0.995 per iteration keeps ~4-5 episodes per bin in the counts.
/// With 1 s bins and 0.98 there were ~0.5, so the Beta prior decided every weight and the draw
/// stayed almost uniform.
impl Default for HardStartConfig {
    fn default() -> Self {
        HardStartConfig { bin_frames: 60, fail_steps: 30, floor: 0.1, decay: 0.995 }
    }
}

impl HardStartConfig {
    pub fn validate(&self) -> Result<()> {
        ensure!(self.bin_frames > 0 && self.fail_steps > 0, "hard_starts: bin_frames and fail_steps must be positive");
        ensure!(self.floor.is_finite() && self.floor > 0.0, "hard_starts: floor {} must be positive", self.floor);
        ensure!(self.decay > 0.0 && self.decay <= 1.0, "hard_starts: decay {} must lie in (0, 1]", self.decay);
        Ok(())
    }
}

/// Per-bin failure counts over a set of references and the draw they weight.
#[derive(Clone, Debug)]
pub struct StartSampler {
    config: HardStartConfig,
    /// Index of each reference's first bin in the flat arrays.
    first_bin: Vec<usize>,
    /// Startable frames in each flat bin.
    bin_len: Vec<usize>,
    /// Decayed number of failed episodes per bin.
    failures: Vec<f32>,
    /// Decayed number of episodes per bin.
    episodes: Vec<f32>,
}

impl StartSampler {
    /// A sampler for references of `frames[r]` frames each (at least 2).
    pub fn new(config: HardStartConfig, frames: &[usize]) -> Result<StartSampler> {
        config.validate()?;
        ensure!(!frames.is_empty() && frames.iter().all(|&f| f >= 2), "every reference needs at least 2 frames to start from");
        // Every frame but the last can start an episode.
        let startable = frames.iter().map(|f| f - 1);
        let mut first_bin = Vec::with_capacity(frames.len());
        let mut bin_len = Vec::new();
        for s in startable {
            first_bin.push(bin_len.len());
            bin_len.extend((0..s).step_by(config.bin_frames).map(|start| config.bin_frames.min(s - start)));
        }
        let bins = bin_len.len();
        Ok(StartSampler { config, first_bin, bin_len, failures: vec![0.0; bins], episodes: vec![0.0; bins] })
    }

    pub fn config(&self) -> &HardStartConfig {
        &self.config
    }

    pub fn bins(&self) -> usize {
        self.failures.len()
    }

    /// Smoothed failure rate of flat bin `b`.
    pub fn failure_rate(&self, b: usize) -> f32 {
        (self.failures[b] + 1.0) / (self.episodes[b] + 2.0)
    }

    fn bin_of(&self, reference: usize, frame: usize) -> usize {
        self.first_bin[reference] + frame / self.config.bin_frames
    }

    /// (reference, frame of it, frames in it) of flat bin `b`.
    fn bin_span(&self, b: usize) -> (usize, usize, usize) {
        let r = self.first_bin.partition_point(|&f| f <= b) - 1;
        (r, (b - self.first_bin[r]) * self.config.bin_frames, self.bin_len[b])
    }

    fn weight(&self, b: usize) -> f64 {
        self.bin_len[b] as f64 * (self.config.floor + self.failure_rate(b)) as f64
    }

    /// A start (reference, frame): a bin by weight, then a frame of it uniformly.
    pub fn draw(&self, rng: &mut Rng) -> (usize, usize) {
        let total: f64 = (0..self.bins()).map(|b| self.weight(b)).sum();
        let mut u = rng.unit_f64() * total;
        let mut chosen = self.bins() - 1;
        for b in 0..self.bins() {
            u -= self.weight(b);
            if u < 0.0 {
                chosen = b;
                break;
            }
        }
        let (r, start, len) = self.bin_span(chosen);
        (r, start + rng.below(len))
    }

    /// Counts an episode that started at (`reference`, `frame`) and lasted `steps` policy steps,
    /// `terminated` when a rule ended it.
    pub fn record(&mut self, reference: usize, frame: usize, steps: usize, terminated: bool) {
        let b = self.bin_of(reference, frame);
        self.episodes[b] += 1.0;
        if terminated && steps <= self.config.fail_steps {
            self.failures[b] += 1.0;
        }
    }

    /// Once per iteration: older episodes count less.
    pub fn decay(&mut self) {
        let d = self.config.decay;
        self.failures.iter_mut().chain(self.episodes.iter_mut()).for_each(|c| *c *= d);
    }

    /// The counts (failures then episodes) for a checkpoint.
    pub fn counts(&self) -> Vec<f32> {
        [self.failures.as_slice(), self.episodes.as_slice()].concat()
    }

    /// Restores counts written by [`StartSampler::counts`].
    pub fn set_counts(&mut self, counts: &[f32]) -> Result<()> {
        let n = self.bins();
        ensure!(counts.len() == 2 * n, "the checkpoint's start-sampler counts have {} floats, these references need {}", counts.len(), 2 * n);
        ensure!(counts.iter().all(|c| c.is_finite() && *c >= 0.0), "the checkpoint's start-sampler counts are not all finite and non-negative");
        self.failures.copy_from_slice(&counts[..n]);
        self.episodes.copy_from_slice(&counts[n..]);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sampler(frames: &[usize]) -> StartSampler {
        StartSampler::new(HardStartConfig { bin_frames: 10, fail_steps: 5, floor: 0.1, decay: 0.5 }, frames).unwrap()
    }

    #[test]
    fn bins_cover_every_startable_frame_once() {
        let s = sampler(&[25, 11, 2]);
        // 24 startable frames → 3 bins (10, 10, 4); 10 → 1; 1 → 1.
        assert_eq!(s.bins(), 5);
        let spans: Vec<_> = (0..s.bins()).map(|b| s.bin_span(b)).collect();
        assert_eq!(spans, vec![(0, 0, 10), (0, 10, 10), (0, 20, 4), (1, 0, 10), (2, 0, 1)]);
        assert_eq!(s.bin_of(0, 23), 2);
        assert_eq!(s.bin_of(1, 9), 3);
    }

    #[test]
    fn without_episodes_draws_are_uniform_over_frames() {
        let s = sampler(&[21, 11]);
        let mut rng = Rng::new(7);
        let mut per_ref = [0usize; 2];
        let mut last_frame_drawn = false;
        for _ in 0..30_000 {
            let (r, f) = s.draw(&mut rng);
            assert!(f + 1 < [21, 11][r], "frame {f} of reference {r} cannot start an episode");
            last_frame_drawn |= r == 0 && f == 19;
            per_ref[r] += 1;
        }
        assert!(last_frame_drawn);
        // 20 vs 10 startable frames.
        let share = per_ref[0] as f64 / 30_000.0;
        assert!((share - 2.0 / 3.0).abs() < 0.015, "share of reference 0: {share}");
    }

    #[test]
    fn failing_bins_are_drawn_more_and_forgotten_with_decay() {
        let mut s = sampler(&[21]);
        for _ in 0..50 {
            s.record(0, 3, 2, true); // bin 0: terminated early
            s.record(0, 15, 2, false); // bin 1: reached the end
            s.record(0, 15, 40, true); // bin 1: terminated, but late
        }
        assert!(s.failure_rate(0) > 0.95 && s.failure_rate(1) < 0.02, "{} {}", s.failure_rate(0), s.failure_rate(1));
        let mut rng = Rng::new(3);
        let in_bin0 = (0..10_000).filter(|_| s.draw(&mut rng).1 < 10).count() as f64 / 10_000.0;
        let expected = (0.1 + s.failure_rate(0)) / (0.2 + s.failure_rate(0) + s.failure_rate(1));
        assert!((in_bin0 - expected as f64).abs() < 0.015, "{in_bin0} vs {expected}");
        for _ in 0..40 {
            s.decay();
        }
        assert!((s.failure_rate(0) - 0.5).abs() < 1e-3, "decayed counts fall back to the prior: {}", s.failure_rate(0));
    }

    #[test]
    fn counts_round_trip_and_reject_a_wrong_size() {
        let mut s = sampler(&[21, 5]);
        s.record(1, 2, 1, true);
        s.record(0, 12, 9, true);
        let mut t = sampler(&[21, 5]);
        t.set_counts(&s.counts()).unwrap();
        assert_eq!(t.counts(), s.counts());
        let err = sampler(&[21]).set_counts(&s.counts()).unwrap_err().to_string();
        assert!(err.contains("need 4"), "{err}");
        assert!(t.set_counts(&[f32::NAN; 6]).is_err());
    }

    #[test]
    fn bad_settings_are_rejected() {
        for c in [HardStartConfig { bin_frames: 0, ..HardStartConfig::default() }, HardStartConfig { floor: 0.0, ..HardStartConfig::default() }, HardStartConfig { decay: 1.5, ..HardStartConfig::default() }] {
            assert!(StartSampler::new(c, &[10]).is_err());
        }
        assert!(StartSampler::new(HardStartConfig::default(), &[1]).is_err());
    }
}

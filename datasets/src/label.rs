//! Terminal-reward labels for the Mario-like world, as the appendix builds
//! them: trajectories are down-sampled (every second step), and half of the
//! training samples end where their trajectory died, half are cut short.
//!
//! A sample that ends in death (or at the flag) is labelled with its distance.
//! A cut sample is labelled with its distance plus the *mean future score*:
//! the mean extra distance that the trajectories which got further went
//! beyond it. So a cut sample is not punished for stopping where nothing
//! went wrong. All of this comes from the exploration data itself.

use crate::store::Trajectory;
use rand::Rng as _;
use sap_envs::Invalid;
use sap_envs::seed;
use serde::{Deserialize, Serialize};

/// Where a cut sample ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CutAt {
    /// At a step drawn uniformly over the trajectory, as the paper's text
    /// reads. Many cuts are short prefixes of start steps labelled with about
    /// the data's mean, so the steps every trajectory shares carry it.
    #[default]
    Uniform,
    /// 1 or 2 raw steps before the trajectory's end, as the authors' code
    /// does (`trunc_death` in `prior_learning/mario/preprocess.py`): a cut
    /// sample is the whole episode but its fatal steps, so it contrasts with
    /// the full sample of the same episode exactly where the episode ended.
    End,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabelConfig {
    /// Keep every `downsample`-th step (appendix: 2).
    pub downsample: usize,
    /// Share of samples cut short (appendix: half).
    pub cut_share: f32,
    /// Where a cut sample ends: `"uniform"` (the paper's text) or `"end"`
    /// (the authors' code, the default).
    pub cut_at: CutAt,
    /// Full samples also keep their last step (the one that ended the
    /// episode) when the down-sampling would skip it, as the authors' code
    /// does (the default); off, they keep every `downsample`-th step only (the
    /// paper's text).
    pub keep_last: bool,
    /// Pad every sample with black, action-0 steps to this many kept steps
    /// and leave out longer samples (the authors' code and the default: 512, so episodes of
    /// more than about 1024 raw steps are not scorer samples, though they
    /// count in the mean future). The padded steps' one score is a free
    /// per-step constant of the fit, `r ~ J(real steps) + (pad_to - L) c`. 0: off
    /// (the paper's text).
    pub pad_to: usize,
}

/// The default is the authors' code, which measured better here
/// (docs/research-log.md); [`LabelConfig::PAPER`] is the paper's text.
impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            cut_at: CutAt::End,
            keep_last: true,
            pad_to: 512,
            ..Self::PAPER
        }
    }
}

/// Most kept steps a sample may be padded to.
pub const MAX_PAD: usize = 100_000;

impl LabelConfig {
    /// The appendix: every second step, half the samples cut at a uniform step.
    pub const PAPER: Self = Self {
        downsample: 2,
        cut_share: 0.5,
        cut_at: CutAt::Uniform,
        keep_last: false,
        pad_to: 0,
    };

    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=64).contains(&self.downsample) {
            return Err(Invalid(format!(
                "downsample = {} is outside 1..=64",
                self.downsample
            )));
        }
        if !(0.0..=1.0).contains(&self.cut_share) {
            return Err(Invalid(format!(
                "cut_share = {} is outside [0, 1]",
                self.cut_share
            )));
        }
        if self.pad_to > MAX_PAD {
            return Err(Invalid(format!(
                "pad_to = {} is above {MAX_PAD}",
                self.pad_to
            )));
        }
        Ok(())
    }
}

/// One training sample: which trajectory, which of its steps, and the label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    pub trajectory: usize,
    /// Step indices kept (`0, d, 2d, ...` before the end).
    pub steps: Vec<usize>,
    pub label: f32,
    pub cut: bool,
    /// Raw steps the sample covers: its label's distance is that of state `end`.
    pub end: usize,
}

/// Mean of `D - d` over the distances `D` in `sorted` (ascending) beyond `d`; 0 if none.
/// `suffix[i]` is the sum of `sorted[i..]`.
fn mean_future_sorted(sorted: &[f32], suffix: &[f64], d: f32) -> f32 {
    let i = sorted.partition_point(|&x| x <= d);
    let n = sorted.len() - i;
    if n == 0 {
        0.0
    } else {
        ((suffix[i] - f64::from(d) * n as f64) / n as f64) as f32
    }
}

/// The mean future score of reaching distance `d`, among trajectories with final
/// distances `finals`.
pub fn mean_future(finals: &[f32], d: f32) -> f32 {
    let (sorted, suffix) = prepare(finals);
    mean_future_sorted(&sorted, &suffix, d)
}

fn prepare(finals: &[f32]) -> (Vec<f32>, Vec<f64>) {
    let mut sorted = finals.to_vec();
    sorted.sort_by(f32::total_cmp);
    let mut suffix = vec![0.0; sorted.len() + 1];
    for i in (0..sorted.len()).rev() {
        suffix[i] = suffix[i + 1] + f64::from(sorted[i]);
    }
    (sorted, suffix)
}

/// Labels every trajectory once. `progress(a, b)` is the distance of state `b`
/// from the trajectory's start `a` (for the platformer, `x_pos` minus the
/// start's). A `cut_share` of the trajectories is cut (where `cut_at` says) and
/// labelled with the distance there plus the mean future score (their future
/// is unknown to the sample); the others keep every step and their final
/// distance. An episode that ran out of time is over as surely as one that
/// died, so its final distance is its label too: adding a mean future to it
/// would pay a run that stood still until the time limit as if it had gone on.
/// With `pad_to`, samples of more kept steps are left out (their trajectories
/// still count in the mean future).
pub fn label<S>(
    trajectories: &[Trajectory<S>],
    progress: impl Fn(&S, &S) -> f32,
    config: &LabelConfig,
    seed: u64,
) -> Vec<Sample> {
    let finals: Vec<f32> = trajectories
        .iter()
        .map(|t| match (t.states.first(), t.states.last()) {
            (Some(a), Some(b)) => progress(a, b),
            _ => 0.0,
        })
        .collect();
    let (sorted, suffix) = prepare(&finals);
    let mut rng = seed::rng(seed::derive(seed, "label"));
    let d = config.downsample.max(1);
    trajectories
        .iter()
        .enumerate()
        .filter(|(_, t)| !t.is_empty())
        .filter_map(|(i, t)| {
            let len = t.len();
            let cut = rng.random::<f32>() < config.cut_share;
            // A cut keeps a prefix of 1..=len steps; a full sample all of them.
            let end = match (cut, config.cut_at) {
                (false, _) => len,
                (true, CutAt::Uniform) => rng.random_range(1..=len),
                (true, CutAt::End) => len.saturating_sub(rng.random_range(1..=2)).max(1),
            };
            let reached = progress(&t.states[0], &t.states[end]);
            let label = if cut {
                reached + mean_future_sorted(&sorted, &suffix, reached)
            } else {
                finals[i]
            };
            let mut steps: Vec<usize> = (0..end).step_by(d).collect();
            if !cut && config.keep_last && steps.last() != Some(&(len - 1)) {
                steps.push(len - 1);
            }
            let too_long = config.pad_to > 0 && steps.len() > config.pad_to;
            (!too_long).then_some(Sample {
                trajectory: i,
                steps,
                label,
                cut,
                end,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trajectory on a line: states are positions.
    fn line(steps: &[f32], terminated: bool) -> Trajectory<f32> {
        Trajectory {
            states: steps.to_vec(),
            actions: vec![0; steps.len() - 1],
            terminal_reward: steps[steps.len() - 1] - steps[0],
            terminated,
        }
    }

    #[test]
    fn mean_future_is_the_mean_extra_distance_of_those_who_went_further() {
        let finals = [100.0, 300.0, 600.0, 50.0];
        assert_eq!(mean_future(&finals, 200.0), 250.0); // (100 + 400) / 2
        assert_eq!(mean_future(&finals, 600.0), 0.0);
        assert_eq!(mean_future(&finals, 0.0), 262.5); // mean of all
        assert_eq!(mean_future(&[], 3.0), 0.0);
    }

    #[test]
    fn labels_follow_the_appendix() {
        let ts: Vec<Trajectory<f32>> = (0..400)
            .map(|i| {
                let n = 5 + i % 17;
                let xs: Vec<f32> = (0..=n).map(|k| (k * (1 + i % 5)) as f32).collect();
                line(&xs, i % 10 != 0)
            })
            .collect();
        let finals: Vec<f32> = ts.iter().map(|t| t.terminal_reward).collect();
        let config = LabelConfig::PAPER;
        let samples = label(&ts, |a, b| b - a, &config, 3);
        assert_eq!(samples.len(), 400);
        assert_eq!(samples, label(&ts, |a, b| b - a, &config, 3), "seeded");
        let cut = samples.iter().filter(|s| s.cut).count();
        assert!((160..=240).contains(&cut), "about half cut: {cut}");
        for s in &samples {
            let t = &ts[s.trajectory];
            assert!(
                s.steps.windows(2).all(|w| w[1] == w[0] + 2),
                "every second step"
            );
            assert_eq!(s.steps[0], 0);
            if s.cut {
                let end = *s.steps.last().expect("steps");
                // The label is the distance at the cut plus the mean future.
                let reached: Vec<f32> = (end..=t.len())
                    .map(|e| t.states[e] - t.states[0])
                    .filter(|&r| (r + mean_future(&finals, r) - s.label).abs() < 1e-3)
                    .collect();
                assert!(!reached.is_empty(), "label {} of a cut sample", s.label);
                assert!(s.label >= t.states[end] - t.states[0]);
            } else {
                assert_eq!(s.label, t.terminal_reward);
                assert!(t.len() - s.steps.last().expect("steps") <= 2);
            }
        }
    }

    fn lines(n: usize) -> Vec<Trajectory<f32>> {
        (0..n)
            .map(|i| {
                let len = 5 + i % 17;
                line(&(0..=len).map(|k| k as f32).collect::<Vec<_>>(), true)
            })
            .collect()
    }

    /// `cut_at = "end"` cuts 1 or 2 raw steps before the end, never earlier;
    /// `"uniform"` cuts anywhere.
    #[test]
    fn cut_at_end_drops_only_the_last_one_or_two_steps() {
        let ts = lines(300);
        let at = |cut_at| {
            let config = LabelConfig {
                cut_at,
                ..LabelConfig::PAPER
            };
            let samples = label(&ts, |a, b| b - a, &config, 5);
            let cuts: Vec<usize> = samples
                .iter()
                .filter(|s| s.cut)
                .map(|s| ts[s.trajectory].len() - s.end)
                .collect();
            cuts
        };
        let end = at(CutAt::End);
        assert!(end.len() > 100);
        assert!(end.iter().all(|&d| d == 1 || d == 2), "{end:?}");
        assert!(end.contains(&1) && end.contains(&2));
        let uniform = at(CutAt::Uniform);
        assert!(
            uniform.iter().any(|&d| d > 2),
            "uniform cuts reach further back"
        );
    }

    /// `keep_last` keeps the fatal step of a full sample; off, every second
    /// step of a 6-step trajectory skips step 5.
    #[test]
    fn keep_last_keeps_the_step_that_ended_the_episode() {
        let ts = vec![line(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0], true)];
        let full = |keep_last| LabelConfig {
            cut_share: 0.0,
            keep_last,
            ..LabelConfig::PAPER
        };
        let steps = |c: &LabelConfig| label(&ts, |a, b| b - a, c, 0)[0].steps.clone();
        assert_eq!(steps(&full(false)), [0, 2, 4]);
        assert_eq!(steps(&full(true)), [0, 2, 4, 5]);
        // Already kept: not twice.
        let odd = vec![line(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], true)];
        assert_eq!(
            label(&odd, |a, b| b - a, &full(true), 0)[0].steps,
            [0, 2, 4]
        );
    }

    /// With `pad_to`, samples of more kept steps are left out, and the mean
    /// future still counts their trajectories.
    #[test]
    fn pad_to_leaves_out_longer_samples_but_not_their_distances() {
        let ts = vec![
            line(&(0..=40).map(|k| k as f32).collect::<Vec<_>>(), true),
            line(&[0.0, 1.0, 2.0, 3.0], true),
        ];
        let config = LabelConfig {
            cut_share: 1.0,
            cut_at: CutAt::End,
            pad_to: 8,
            ..LabelConfig::PAPER
        };
        let samples = label(&ts, |a, b| b - a, &config, 1);
        assert_eq!(samples.len(), 1);
        assert_eq!(samples[0].trajectory, 1);
        // Cut 1 or 2 steps short of 3; the mean future counts the 40-step run.
        let reached = samples[0].end as f32;
        let future = ((40.0 - reached) + (3.0 - reached)) / 2.0;
        assert_eq!(samples[0].label, reached + future);
        assert!(
            LabelConfig {
                pad_to: MAX_PAD + 1,
                ..LabelConfig::PAPER
            }
            .validate()
            .is_err()
        );
    }
}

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
use sap_envs::seed;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabelConfig {
    /// Keep every `downsample`-th step (appendix: 2).
    pub downsample: usize,
    /// Share of samples cut short (appendix: half).
    pub cut_share: f32,
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            downsample: 2,
            cut_share: 0.5,
        }
    }
}

impl LabelConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=64).contains(&self.downsample) {
            return Err(format!(
                "downsample = {} is outside 1..=64",
                self.downsample
            ));
        }
        if !(0.0..=1.0).contains(&self.cut_share) {
            return Err(format!("cut_share = {} is outside [0, 1]", self.cut_share));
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
/// start's). A `cut_share` of the trajectories is cut at a random step and
/// labelled with the distance there plus the mean future score (their future
/// is unknown to the sample); the others keep every step and their final
/// distance. An episode that ran out of time is over as surely as one that
/// died, so its final distance is its label too: adding a mean future to it
/// would pay a run that stood still until the time limit as if it had gone on.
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
        .map(|(i, t)| {
            let len = t.len();
            let cut = rng.random::<f32>() < config.cut_share;
            // A cut keeps a prefix of 1..=len steps; a full sample all of them.
            let end = if cut { rng.random_range(1..=len) } else { len };
            let reached = progress(&t.states[0], &t.states[end]);
            let label = if cut {
                reached + mean_future_sorted(&sorted, &suffix, reached)
            } else {
                finals[i]
            };
            Sample {
                trajectory: i,
                steps: (0..end).step_by(d).collect(),
                label,
                cut,
            }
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
        let config = LabelConfig::default();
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
}

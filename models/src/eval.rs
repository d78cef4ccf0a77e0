//! Evaluation: run policies for seeded episodes, summarise returns with 95%
//! confidence intervals, and write the report format of ARCHITECTURE.md.

use crate::error::Result;
use crate::plan::{Dynamics, Plan, PlannerConfig, Scorer, plan};
use sap_datasets::Policy;
use sap_datasets::explore::run_episode;
use sap_envs::seed::{self, Rng};
use sap_envs::{Env, EnvError};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Mean with a two-sided 95% Student-t interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub n: usize,
    pub mean: f64,
    pub ci95_low: f64,
    pub ci95_high: f64,
}

/// 97.5% quantile of Student's t with `df` degrees of freedom (Cornish-Fisher
/// expansion around the normal quantile; exact table values below 5 df).
pub fn t975(df: usize) -> f64 {
    const SMALL: [f64; 5] = [12.706, 4.303, 3.182, 2.776, 2.571];
    if df == 0 {
        return f64::INFINITY;
    }
    if df <= SMALL.len() {
        return SMALL[df - 1];
    }
    let z: f64 = 1.959_963_984_540_054;
    let v = df as f64;
    let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
    z + (z3 + z) / (4.0 * v)
        + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * v * v)
        + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * v.powi(3))
}

pub fn summarise(values: &[f32]) -> Summary {
    let values: Vec<f64> = values.iter().map(|&v| f64::from(v)).collect();
    summarise_f64(&values)
}

/// [`summarise`] of values already in `f64` (per-seed means, say).
pub fn summarise_f64(values: &[f64]) -> Summary {
    let n = values.len();
    let mean = values.iter().sum::<f64>() / n.max(1) as f64;
    if n < 2 {
        return Summary {
            n,
            mean,
            ci95_low: mean,
            ci95_high: mean,
        };
    }
    let var = values.iter().map(|&v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let half = t975(n - 1) * (var / n as f64).sqrt();
    Summary {
        n,
        mean,
        ci95_low: mean - half,
        ci95_high: mean + half,
    }
}

/// Returns (sums of the world's rewards) of `episodes` episodes of `policy`,
/// episode `i` seeded by `seed::nth(seed, i)`.
pub fn episode_returns<E: Env>(
    env: &mut E,
    policy: &mut dyn Policy<E>,
    episodes: usize,
    seed: u64,
) -> Result<Vec<f32>, EnvError> {
    let all: Vec<usize> = (0..episodes).collect();
    returns_of(env, policy, &all, seed)
}

/// [`episode_returns`] of the episodes numbered `episodes` only (a shard's),
/// each exactly as in the whole run: its own seed, and the policy told its
/// number first (an exploration schedule follows it).
pub fn returns_of<E: Env>(
    env: &mut E,
    policy: &mut dyn Policy<E>,
    episodes: &[usize],
    seed: u64,
) -> Result<Vec<f32>, EnvError> {
    episodes
        .iter()
        .map(|&i| {
            policy.set_episode(i);
            run_episode(env, policy, seed::nth(seed, i as u64)).map(|t| t.terminal_reward)
        })
        .collect()
}

/// Every world's evaluation loop: `episodes(method, level)` for every pair,
/// `workers` pairs at a time, as `results[level][method]`. Each pair seeds
/// its own episodes, so the schedule changes no number.
pub fn by_level_and_method<M: Sync, L: Sync>(
    methods: &[M],
    levels: &[L],
    workers: usize,
    episodes: impl Fn(&M, &L) -> Result<Vec<f32>> + Sync,
) -> Result<Vec<Vec<Vec<f32>>>> {
    by_pair(methods, levels, workers, |m, l, _| episodes(m, l))
}

/// [`by_level_and_method`] telling each job its pair's number (level-major),
/// by which a shard picks its episodes.
pub fn by_pair<M: Sync, L: Sync>(
    methods: &[M],
    levels: &[L],
    workers: usize,
    episodes: impl Fn(&M, &L, usize) -> Result<Vec<f32>> + Sync,
) -> Result<Vec<Vec<Vec<f32>>>> {
    let jobs: Vec<(&L, &M, usize)> = levels
        .iter()
        .flat_map(|l| methods.iter().map(move |m| (l, m)))
        .enumerate()
        .map(|(k, (l, m))| (l, m, k))
        .collect();
    let mut results = run_jobs(&jobs, workers, |&(l, m, k)| episodes(m, l, k)).into_iter();
    levels
        .iter()
        .map(|_| results.by_ref().take(methods.len()).collect())
        .collect()
}

/// Runs `run` on every job with `workers` threads taking jobs in turn; the
/// results come back in the jobs' order. Evaluation jobs seed their own
/// episodes, so what they return does not depend on the schedule.
pub fn run_jobs<J: Sync, R: Send>(
    jobs: &[J],
    workers: usize,
    run: impl Fn(&J) -> R + Sync,
) -> Vec<R> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers.max(1))
            .map(|_| {
                scope.spawn(|| {
                    let mut done = vec![];
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                        let Some(job) = jobs.get(k) else { break };
                        done.push((k, run(job)));
                    }
                    done
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    results.sort_by_key(|(k, _)| *k);
    results.into_iter().map(|(_, r)| r).collect()
}

/// MPC as a policy: plan from the current state, execute the first action.
pub struct MpcPolicy<S> {
    pub config: PlannerConfig,
    pub scorer: Box<dyn Scorer<S>>,
    pub dynamics: Box<dyn Dynamics<S>>,
    /// The last decision, for callers that show plans.
    pub last: Option<Plan>,
}

impl<S> std::fmt::Debug for MpcPolicy<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpcPolicy")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl<S> MpcPolicy<S> {
    pub fn new(
        config: PlannerConfig,
        scorer: Box<dyn Scorer<S>>,
        dynamics: Box<dyn Dynamics<S>>,
    ) -> Self {
        Self {
            config,
            scorer,
            dynamics,
            last: None,
        }
    }
}

impl<E: Env> Policy<E> for MpcPolicy<E::State> {
    fn act(&mut self, env: &E, state: &E::State, rng: &mut Rng) -> usize {
        let p = plan(
            &self.config,
            env.spec().action_count(),
            self.scorer.as_mut(),
            self.dynamics.as_mut(),
            state,
            rng,
        );
        let a = p.action;
        self.last = Some(p);
        a
    }
}

/// Most episodes an evaluation runs per method and level, in every world.
pub const MAX_EPISODES: usize = 100_000;

/// An `[eval] episodes` value, refused outside `1..=MAX_EPISODES`.
pub fn check_episodes(episodes: usize) -> Result<(), sap_envs::Invalid> {
    if (1..=MAX_EPISODES).contains(&episodes) {
        Ok(())
    } else {
        Err(sap_envs::Invalid(format!(
            "episodes = {episodes} is outside 1..={MAX_EPISODES}"
        )))
    }
}

/// The level name of a row that averages a split's levels.
pub const MEAN_LEVEL: &str = "mean";

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
}

/// One row of `report.json` (ARCHITECTURE.md, "Machine-readable outputs").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportRow {
    pub env: String,
    pub method: String,
    pub level: String,
    pub split: Split,
    pub episodes: usize,
    pub metric: String,
    pub mean: f64,
    pub ci95_low: f64,
    pub ci95_high: f64,
}

impl ReportRow {
    pub fn new(
        env: &str,
        method: &str,
        level: &str,
        split: Split,
        metric: &str,
        s: Summary,
    ) -> Self {
        Self {
            env: env.into(),
            method: method.into(),
            level: level.into(),
            split,
            episodes: s.n,
            metric: metric.into(),
            mean: s.mean,
            ci95_low: s.ci95_low,
            ci95_high: s.ci95_high,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub rows: Vec<ReportRow>,
}

impl Report {
    /// A Markdown table per split: one row per method, one column per level.
    pub fn to_markdown(&self, title: &str, notes: &str) -> String {
        let mut md = format!("# {title}\n\n{notes}\n");
        for split in [Split::Train, Split::Test] {
            let rows: Vec<&ReportRow> = self.rows.iter().filter(|r| r.split == split).collect();
            if rows.is_empty() {
                continue;
            }
            let mut levels: Vec<&str> = vec![];
            let mut methods: Vec<&str> = vec![];
            for r in &rows {
                if !levels.contains(&r.level.as_str()) {
                    levels.push(&r.level);
                }
                if !methods.contains(&r.method.as_str()) {
                    methods.push(&r.method);
                }
            }
            let name = if split == Split::Train {
                "Training level"
            } else {
                "Unseen levels (zero-shot)"
            };
            let metric = &rows[0].metric;
            let _ = writeln!(md, "\n## {name}: mean {metric} [95% CI]\n");
            let _ = writeln!(md, "| method | {} |", levels.join(" | "));
            let _ = writeln!(md, "|---|{}", "---|".repeat(levels.len()));
            for m in methods {
                let cells: Vec<String> = levels
                    .iter()
                    .map(
                        |l| match rows.iter().find(|r| r.method == m && r.level == *l) {
                            Some(r) if r.episodes == 0 => "- (n=0)".into(),
                            Some(r) => format!(
                                "{:.2} [{:.2}, {:.2}] (n={})",
                                r.mean, r.ci95_low, r.ci95_high, r.episodes
                            ),
                            None => "-".into(),
                        },
                    )
                    .collect();
                let _ = writeln!(md, "| {m} | {} |", cells.join(" | "));
            }
        }
        md
    }

    pub fn write(&self, dir: &Path, title: &str, notes: &str) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        let json = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(dir.join("report.json"), json + "\n")?;
        std::fs::write(dir.join("report.md"), self.to_markdown(title, notes))
    }

    pub fn find(&self, method: &str, level: &str) -> Option<&ReportRow> {
        self.rows
            .iter()
            .find(|r| r.method == method && r.level == level)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_tables() {
        for (df, t) in [
            (1, 12.706),
            (5, 2.571),
            (10, 2.228),
            (19, 2.093),
            (30, 2.042),
            (99, 1.984),
            (1000, 1.962),
        ] {
            assert!((t975(df) - t).abs() < 2e-3, "df {df}: {} vs {t}", t975(df));
        }
    }

    #[test]
    fn summary_of_known_values() {
        let s = summarise(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(s.mean, 3.0);
        // sd = sqrt(2.5), se = sqrt(0.5), t(4) = 2.776.
        assert!((s.ci95_high - 3.0 - 2.776 * 0.5f64.sqrt()).abs() < 1e-3);
        assert_eq!(summarise(&[7.0]).ci95_low, 7.0);
    }

    #[test]
    fn markdown_has_a_row_per_method() {
        let s = summarise(&[1.0, 2.0]);
        let report = Report {
            rows: vec![
                ReportRow::new("gridworld", "sap", "train", Split::Train, "return", s),
                ReportRow::new("gridworld", "random", "train", Split::Train, "return", s),
                ReportRow::new("gridworld", "sap", "test-1", Split::Test, "return", s),
            ],
        };
        let md = report.to_markdown("t", "");
        assert!(md.contains("| sap | 1.50"));
        assert!(md.contains("| random | 1.50"));
        assert!(md.contains("## Unseen levels"));
    }
}

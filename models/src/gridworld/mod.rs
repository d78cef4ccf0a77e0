//! The gridworld experiment end to end: collect exploration data on the
//! training layout, train SAP and its no-spatial ablation, evaluate them
//! zero-shot on unseen layouts against a random policy and an oracle that
//! plans with the hidden reward. The command line and the tests call these
//! functions; nothing here re-implements the world.

use crate::aggregate::{TrainConfig, TrainReport};
use crate::checkpoint::{NOSPATIAL_FILE, SAP_FILE, ScorerCheckpoint};
use crate::error::CheckpointError;
use crate::error::{Error, Result};
use crate::eval::{MpcPolicy, Split, by_pair, returns_of};
use crate::plan::{EnvDynamics, PlannerConfig, TrueReward};
use crate::rollout::{Decision, Explained, Rollout, imagine, record};
use crate::scorer::{ScorerConfig, ScoringNet, ViewScorer};
use crate::scorer::{ViewDataset, train_scorer};
use crate::shard::{Layout, Shape, Shard};
use crate::weights::WeightSource;
use sap_datasets::{
    BiasedRandomWalk, Dataset, DatasetHeader, ExploreConfig, Policy, UniformRandom, collect_dataset,
};
use sap_envs::gridworld::{GridState, Gridworld, GridworldConfig, LayoutId, MOVES, action_region};
use sap_envs::{ContingentView, Env, seed};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const ENV: &str = "gridworld";
/// A method this world evaluates: SAP and its no-spatial ablation planned
/// with the world's dynamics, a random policy, the oracle that plans with
/// the hidden reward, and the exploration policy itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Sap,
    SapNospatial,
    Random,
    Oracle,
    Explore,
}

impl Method {
    /// In report order.
    pub const ALL: [Method; 5] = [
        Method::Sap,
        Method::SapNospatial,
        Method::Random,
        Method::Oracle,
        Method::Explore,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::Sap => "sap",
            Method::SapNospatial => "sap-nospatial",
            Method::Random => "random",
            Method::Oracle => "oracle",
            Method::Explore => "explore",
        }
    }

    pub fn parse(name: &str) -> Result<Self> {
        Error::pick_method(&Self::ALL, Method::name, name)
    }
}

/// Evaluation knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Number of unseen layouts (`test-1` ..).
    pub test_layouts: usize,
    /// Episodes per method and layout.
    pub episodes: usize,
    /// Methods to evaluate (see [`Method`]).
    pub methods: Vec<String>,
    /// Also evaluate on the training layout.
    pub train_layout: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            test_layouts: 5,
            episodes: 20,
            methods: ["sap", "sap-nospatial", "random", "oracle"]
                .map(String::from)
                .to_vec(),
            train_layout: true,
        }
    }
}

pub const MAX_TEST_LAYOUTS: usize = 1000;

/// Everything one gridworld run needs; each section defaults to the paper's values.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridworldExperiment {
    pub env: GridworldConfig,
    pub explore: ExploreConfig,
    pub scorer: ScorerConfig,
    pub train: TrainConfig,
    pub plan: PlannerConfig,
    pub eval: EvalConfig,
}

impl GridworldExperiment {
    pub fn validate(&self) -> Result<()> {
        let section = Error::in_section::<()>;
        section("env", self.env.validate())?;
        section("explore", self.explore.validate())?;
        section("train", crate::scorer::validate_training(&self.train))?;
        section("plan", self.plan.validate())?;
        if self.scorer.hidden.iter().any(|&h| h == 0 || h > 4096) {
            return Err(Error::config("scorer", "hidden widths must be in 1..=4096"));
        }
        let e = &self.eval;
        if !(1..=MAX_TEST_LAYOUTS).contains(&e.test_layouts) {
            return Err(Error::config(
                "eval",
                format!(
                    "test_layouts = {} is outside 1..={MAX_TEST_LAYOUTS}",
                    e.test_layouts
                ),
            ));
        }
        Error::in_section("eval", crate::eval::check_episodes(e.episodes))?;
        for m in &e.methods {
            Method::parse(m).map_err(|err| Error::config("eval", err.to_string()))?;
        }
        Ok(())
    }

    pub fn world(&self, layout: LayoutId) -> Result<Gridworld> {
        Ok(Gridworld::new(&self.env, layout)?)
    }
}

/// Collects the exploration data on the training layout.
pub fn collect_data(
    exp: &GridworldExperiment,
    seed: u64,
    progress: &mut dyn FnMut(usize),
) -> Result<Dataset<GridState>> {
    exp.validate()?;
    let mut env = exp.world(LayoutId::Train)?;
    let mut policy = BiasedRandomWalk::new(exp.explore.clone());
    let header = DatasetHeader {
        env: ENV.into(),
        level: LayoutId::Train.name(),
        env_config: serde_json::to_value(&exp.env).map_err(Error::internal)?,
        policy: serde_json::to_value(&exp.explore).map_err(Error::internal)?,
        seed,
    };
    let n = exp.explore.trajectories;
    Ok(collect_dataset(&mut env, &mut policy, n, header, progress)?)
}

/// Rebuilds the world a dataset was collected in, from its header.
pub fn dataset_world(data: &Dataset<GridState>) -> Result<Gridworld> {
    let cfg: GridworldConfig = serde_json::from_value(data.header.env_config.clone())
        .map_err(|e| Error::data(format!("dataset header: env_config: {e}")))?;
    let layout = LayoutId::parse(&data.header.level)?;
    let env = Gridworld::new(&cfg, layout)?;
    let mut probe = env.clone();
    for (i, t) in data.trajectories.iter().enumerate() {
        if let Some(bad) = t.states.iter().find(|s| probe.set_state(s).is_err()) {
            return Err(Error::data(format!(
                "trajectory {i}: state {bad:?} does not fit the dataset's world"
            )));
        }
        if t.actions.iter().any(|&a| usize::from(a) >= MOVES.len()) {
            return Err(Error::data(format!("trajectory {i}: action out of range")));
        }
    }
    Ok(env)
}

/// Trains one scorer (`spatial` chooses SAP or the ablation) on a dataset
/// collected in `env` (see [`dataset_world`]).
pub fn train_method(
    data: &Dataset<GridState>,
    env: &Gridworld,
    scorer: &ScorerConfig,
    train: &TrainConfig,
    seed: u64,
    progress: &mut dyn FnMut(usize, f32),
) -> Result<ScorerCheckpoint> {
    let views = ViewDataset::from_trajectories(env, &data.trajectories);
    let method = if scorer.spatial {
        "sap"
    } else {
        "sap-nospatial"
    };
    let (net, report): (ScoringNet, TrainReport) =
        train_scorer(&views, scorer, train, seed::derive(seed, method), progress)?;
    ScorerCheckpoint::new(
        method,
        ENV,
        data.header.env_config.clone(),
        &net,
        train,
        seed,
        report,
    )
}

/// Learned score of each object category: the score of stepping onto a cell
/// of that (noise-free) category, minus that of stepping onto an empty cell,
/// with every other sub-region empty, averaged over the four moves.
pub fn category_scores(net: &ScoringNet, env: &Gridworld) -> Vec<f32> {
    let cats = env.categories();
    let (l, f) = (env.view_shape().regions, env.config().feature_dim);
    let empty_view: Vec<f32> = (0..l)
        .flat_map(|_| cats.feature(cats.empty()).to_vec())
        .collect();
    let actions = MOVES.len();
    let mut views = empty_view.clone();
    for c in 0..cats.objects() {
        for a in 0..actions {
            let mut v = empty_view.clone();
            let r = action_region(env.config(), a);
            v[r * f..(r + 1) * f].copy_from_slice(cats.feature(c));
            views.extend(v);
        }
    }
    let s = net.step_scores(&views);
    (0..cats.objects())
        .map(|c| {
            (0..actions)
                .map(|a| s[(1 + c * actions + a) * actions + a] - s[a])
                .sum::<f32>()
                / actions as f32
        })
        .collect()
}

/// Per-category mean of the learned step score over every real move into a
/// cell of that category in `env`'s layout (real, noisy views), for the
/// categories that occur there; paired with their hidden rewards.
pub fn layout_category_scores(net: &ScoringNet, env: &Gridworld) -> (Vec<f32>, Vec<f32>) {
    let n = env.config().size;
    let r = env.config().view_radius;
    let cats = env.categories().clone();
    let mut states = vec![];
    let mut targets = vec![];
    for row in 0..n {
        for col in 0..n {
            for (a, (dr, dc)) in MOVES.iter().enumerate() {
                let (tr, tc) = (row as i32 + dr, col as i32 + dc);
                if (0..n as i32).contains(&tr) && (0..n as i32).contains(&tc) {
                    let s = GridState::start(n, row as u16, col as u16);
                    let cat = env.category_at(&s, tr as usize + r, tc as usize + r);
                    states.push((s, a));
                    targets.push(cat);
                }
            }
        }
    }
    let views: Vec<f32> = states.iter().flat_map(|(s, _)| env.view(s)).collect();
    let scores = net.step_scores(&views);
    let mut sum = vec![0.0f32; cats.objects()];
    let mut count = vec![0usize; cats.objects()];
    for (i, ((_, a), &c)) in states.iter().zip(&targets).enumerate() {
        sum[c] += scores[i * MOVES.len() + a];
        count[c] += 1;
    }
    (0..cats.objects())
        .filter(|&c| count[c] > 0)
        .map(|c| (sum[c] / count[c] as f32, cats.hidden_reward(c)))
        .unzip()
}

/// Spearman rank correlation (average ranks for ties).
pub fn spearman(a: &[f32], b: &[f32]) -> f64 {
    fn ranks(x: &[f32]) -> Vec<f64> {
        let mut idx: Vec<usize> = (0..x.len()).collect();
        idx.sort_by(|&i, &j| x[i].total_cmp(&x[j]));
        let mut r = vec![0.0; x.len()];
        let mut i = 0;
        while i < idx.len() {
            let mut j = i;
            while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
                j += 1;
            }
            for &k in &idx[i..=j] {
                r[k] = (i + j) as f64 / 2.0;
            }
            i = j + 1;
        }
        r
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    if va == 0.0 || vb == 0.0 {
        0.0
    } else {
        cov / (va * vb).sqrt()
    }
}

/// The trained scorers an evaluation can use.
#[derive(Debug, Clone, Default)]
pub struct Models {
    pub sap: Option<ScoringNet>,
    pub sap_nospatial: Option<ScoringNet>,
}

impl Models {
    /// Loads the scorers in `source` that fit `exp`'s world. With
    /// `same_training`, they must also have been trained with `exp`'s scorer
    /// and training configs (how shipped weights are matched to a run's config).
    pub fn load(
        source: &WeightSource,
        exp: &GridworldExperiment,
        same_training: bool,
    ) -> Result<Self> {
        let mut models = Models::default();
        for file in [SAP_FILE, NOSPATIAL_FILE] {
            let Some(ckpt) = ScorerCheckpoint::read(source, file)? else {
                continue;
            };
            let refuse = |detail: String| CheckpointError::Invalid {
                path: format!("{}/{file}", source.label()).into(),
                detail,
            };
            let env_config: GridworldConfig = serde_json::from_value(ckpt.env_config.clone())
                .map_err(|e| refuse(format!("env_config: {e}")))?;
            if ckpt.env != ENV || env_config != exp.env {
                Err(refuse(
                    "trained for another world configuration than this run's [env]".into(),
                ))?;
            }
            if same_training && (ckpt.train != exp.train || ckpt.scorer.hidden != exp.scorer.hidden)
            {
                Err(refuse(
                    "trained with another [train] or [scorer] config than this run's".into(),
                ))?;
            }
            let net = ckpt.net();
            if ckpt.scorer.spatial {
                models.sap = Some(net)
            } else {
                models.sap_nospatial = Some(net)
            }
        }
        Ok(models)
    }
}

/// A gridworld policy: MPC (whose decisions the explorer shows) or another one.
pub enum GridAgent {
    Mpc(Box<MpcPolicy<GridState>>),
    Other(Box<dyn Policy<Gridworld>>),
}

impl std::fmt::Debug for GridAgent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GridAgent::Mpc(p) => p.fmt(f),
            GridAgent::Other(_) => f.write_str("GridAgent::Other"),
        }
    }
}

impl Policy<Gridworld> for GridAgent {
    fn begin_episode(&mut self, env: &Gridworld, rng: &mut seed::Rng) {
        match self {
            GridAgent::Mpc(p) => Policy::<Gridworld>::begin_episode(p.as_mut(), env, rng),
            GridAgent::Other(p) => p.begin_episode(env, rng),
        }
    }

    fn act(&mut self, env: &Gridworld, state: &GridState, rng: &mut seed::Rng) -> usize {
        match self {
            GridAgent::Mpc(p) => p.act(env, state, rng),
            GridAgent::Other(p) => p.act(env, state, rng),
        }
    }
}

impl Explained<Gridworld> for GridAgent {
    /// The imagined paths come from the planner's own dynamics, as it planned.
    fn explain(&mut self, env: &Gridworld, state: &GridState, keep: usize) -> Option<Decision> {
        let GridAgent::Mpc(mpc) = self else {
            return None;
        };
        let plan = mpc.last.clone()?;
        Some(Decision::from_plan(&plan, keep, |actions| {
            imagine(mpc.dynamics.as_mut(), state, actions, |s| {
                env.cell_centre(s.row.into(), s.col.into())
            })
        }))
    }
}

/// The agent of `method` in `env`.
pub fn agent_for(
    method: Method,
    exp: &GridworldExperiment,
    env: &Gridworld,
    models: &Models,
) -> Result<GridAgent> {
    let mpc = |scorer: Box<dyn crate::plan::Scorer<GridState>>| {
        GridAgent::Mpc(Box::new(MpcPolicy::new(
            exp.plan.clone(),
            scorer,
            Box::new(EnvDynamics::new(env.clone())),
        )))
    };
    let learned = |net: &Option<ScoringNet>| -> Result<GridAgent> {
        let net = net
            .clone()
            .ok_or_else(|| Error::MissingNetwork(method.name().into()))?;
        Ok(mpc(Box::new(ViewScorer::new(env.clone(), net)?)))
    };
    match method {
        Method::Sap => learned(&models.sap),
        Method::SapNospatial => learned(&models.sap_nospatial),
        Method::Oracle => Ok(mpc(Box::new(TrueReward::new(env.clone())))),
        Method::Random => Ok(GridAgent::Other(Box::new(UniformRandom))),
        Method::Explore => Ok(GridAgent::Other(Box::new(BiasedRandomWalk::new(
            exp.explore.clone(),
        )))),
    }
}

/// One recorded episode of `method` in `env` from `seed`, keeping `keep`
/// candidates per decision; positions are cell centres in the picture's
/// pixels. Also returns the episode's states (the start and one per step).
pub fn rollout(
    exp: &GridworldExperiment,
    models: &Models,
    env: &mut Gridworld,
    method: &str,
    (seed, keep): (u64, usize),
    stop: &dyn Fn() -> bool,
) -> Result<(Rollout, Vec<GridState>)> {
    let mut agent = agent_for(Method::parse(method)?, exp, env, models)?;
    let picture = env.clone();
    let (steps, end, t) = record(env, &mut agent, (seed, keep), stop, &|s| {
        (picture.cell_centre(s.row.into(), s.col.into()), 0)
    })?;
    let r = Rollout {
        method: method.to_string(),
        level: env.layout().name(),
        seed,
        steps,
        end,
        result: t.terminal_reward,
        metric: "return".into(),
        terminated: t.terminated,
        ending: if t.terminated {
            "episode over"
        } else {
            "time limit"
        }
        .into(),
        voxels: vec![],
    };
    Ok((r, t.states))
}

/// `base` (what is collected by then) with the agent at `(row, col)`.
fn placed(base: &GridState, row: u16, col: u16) -> GridState {
    GridState {
        row,
        col,
        ..base.clone()
    }
}

/// One-step scores with the agent at every cell of the grid, the objects
/// collected in `base` gone (none at an episode's start): `[row][col][action]`.
pub fn score_grid(net: &ScoringNet, env: &Gridworld, base: &GridState) -> Vec<f32> {
    let n = env.config().size;
    let views: Vec<f32> = (0..n * n)
        .flat_map(|i| env.view(&placed(base, (i / n) as u16, (i % n) as u16)))
        .collect();
    net.step_scores(&views)
}

/// Per action, each sub-region's score with the agent at `(row, col)` of
/// `base`: `[action][region]` (regions in the world's window order).
pub fn cell_region_scores(
    net: &ScoringNet,
    env: &Gridworld,
    base: &GridState,
    (row, col): (u16, u16),
) -> Vec<Vec<f32>> {
    net.by_action(&env.view(&placed(base, row, col)))
}

/// The cells of an evaluation, and how their returns become its report:
/// every configured method on the training layout (if asked) and on
/// `test_layouts` unseen layouts; besides one row per layout, rows with level
/// `all-test` pool the unseen layouts.
pub fn eval_shape(exp: &GridworldExperiment) -> Result<Shape> {
    let methods = exp
        .eval
        .methods
        .iter()
        .map(|m| Ok(Method::parse(m)?.name().to_string()))
        .collect::<Result<Vec<_>>>()?;
    Ok(Shape {
        env: ENV.into(),
        methods,
        levels: eval_layouts(exp)
            .into_iter()
            .map(|(l, split)| (l.name(), split))
            .collect(),
        episodes: exp.eval.episodes,
        metric: "return".into(),
        layout: Layout::ByMethodPooled,
    })
}

fn eval_layouts(exp: &GridworldExperiment) -> Vec<(LayoutId, Split)> {
    let cfg = &exp.eval;
    let mut layouts: Vec<(LayoutId, Split)> = vec![];
    if cfg.train_layout {
        layouts.push((LayoutId::Train, Split::Train));
    }
    layouts.extend((1..=cfg.test_layouts as u32).map(|k| (LayoutId::Test(k), Split::Test)));
    layouts
}

/// The returns of the episodes `shard` takes, as `results[layout][method]`.
/// Episodes share start states across methods (seeded by layout and episode
/// index), so methods are compared on equal terms.
pub fn evaluate_shard(
    exp: &GridworldExperiment,
    models: &Models,
    seed: u64,
    shard: Shard,
    progress: &mut (dyn FnMut(&str, &str) + Send),
) -> Result<Vec<Vec<Vec<f32>>>> {
    exp.validate()?;
    let cfg = &exp.eval;
    let categories = Arc::new(sap_envs::gridworld::Categories::new(&exp.env));
    let layouts = eval_layouts(exp);
    let methods = cfg
        .methods
        .iter()
        .map(|m| Method::parse(m))
        .collect::<Result<Vec<_>>>()?;
    let progress = std::sync::Mutex::new(progress);
    by_pair(&methods, &layouts, 2, |&method, &(layout, _), pair| {
        let episodes = shard.episodes(pair, cfg.episodes);
        if episodes.is_empty() {
            return Ok(vec![]);
        }
        let name = layout.name();
        if let Ok(mut p) = progress.lock() {
            p(method.name(), &name);
        }
        let mut env = Gridworld::with_categories(&exp.env, layout, categories.clone())?;
        let mut policy = agent_for(method, exp, &env, models)?;
        Ok(returns_of(
            &mut env,
            &mut policy,
            &episodes,
            seed::derive(seed, &format!("eval/{name}")),
        )?)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_known_orders() {
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 1.0, 2.0], &[1.0, 2.0, 3.0]) - 0.866_025).abs() < 1e-5);
    }

    #[test]
    fn experiment_validation_names_section_and_field() {
        let mut e = GridworldExperiment::default();
        e.eval.methods.push("magic".into());
        assert!(
            e.validate()
                .expect_err("bad method")
                .to_string()
                .contains("[eval] unknown method `magic`")
        );
        let e = GridworldExperiment {
            plan: PlannerConfig {
                horizon: 0,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(
            e.validate()
                .expect_err("bad horizon")
                .to_string()
                .starts_with("[plan] horizon")
        );
    }

    /// A small but real run: exploration data, SAP training, category ranking.
    #[test]
    fn sap_learns_the_hidden_reward_ranking() {
        let mut exp = GridworldExperiment::default();
        exp.explore.trajectories = 600;
        exp.train.iterations = 3000;
        exp.train.lr_decay_at = 2500;
        let data = collect_data(&exp, 1, &mut |_| {}).expect("collects");
        let env = dataset_world(&data).expect("the data's world");
        let ckpt =
            train_method(&data, &env, &exp.scorer, &exp.train, 1, &mut |_, _| {}).expect("trains");
        let net = ckpt.net();
        let rho = spearman(
            &category_scores(&net, &env),
            env.categories().hidden_rewards(),
        );
        assert!(rho >= 0.9, "category Spearman {rho}");
        let unseen = exp.world(LayoutId::Test(1)).expect("valid");
        let (learned, hidden) = layout_category_scores(&net, &unseen);
        let rho = spearman(&learned, &hidden);
        assert!(rho >= 0.9, "unseen-layout Spearman {rho}");

        // The explorer's score grid is the planner's scorer at every cell
        // (with nothing collected, and with every object collected: then no
        // cell's view shows one), and each cell's sub-region scores sum to it.
        let start = GridState::start(8, 0, 0);
        let cleared = GridState {
            consumed: vec![u64::MAX; start.consumed.len()],
            ..start.clone()
        };
        let mut scorer = ViewScorer::new(unseen.clone(), net.clone()).expect("fits");
        for base in [&start, &cleared] {
            let grid = score_grid(&net, &unseen, base);
            assert_eq!(grid.len(), 8 * 8 * 4);
            for (row, col) in [(0u16, 0u16), (3, 5), (7, 2)] {
                let s = placed(base, row, col);
                let mut out = [0.0f32; 4];
                crate::plan::Scorer::score(
                    &mut scorer,
                    &[s.clone(), s.clone(), s.clone(), s],
                    &[0, 1, 2, 3],
                    &mut out,
                );
                let regions = cell_region_scores(&net, &unseen, base, (row, col));
                for a in 0..4 {
                    let i = (usize::from(row) * 8 + usize::from(col)) * 4 + a;
                    assert!((grid[i] - out[a]).abs() < 1e-4, "{} vs {}", grid[i], out[a]);
                    assert_eq!(regions[a].len(), 9);
                    assert!((regions[a].iter().sum::<f32>() - grid[i]).abs() < 1e-4);
                }
            }
        }
        let empty = score_grid(&net, &unseen, &cleared);
        assert_ne!(
            score_grid(&net, &unseen, &start),
            empty,
            "collected objects leave the views"
        );
        // SAP's rollout on the unseen layout earns more than a random walk's.
        let models = Models {
            sap: Some(net),
            sap_nospatial: None,
        };
        let mut env = unseen.clone();
        let ret = |m: &str, env: &mut Gridworld| {
            (0..10)
                .map(|seed| {
                    rollout(&exp, &models, env, m, (seed, 1), &|| false)
                        .expect("runs")
                        .0
                        .result
                })
                .sum::<f32>()
        };
        let (sap, random) = (ret("sap", &mut env), ret("random", &mut env));
        assert!(
            sap > random + 2.0,
            "sap {sap} vs random {random} over 10 episodes"
        );
    }

    #[test]
    fn a_rollout_records_each_decision_and_its_imagined_paths() {
        let exp = GridworldExperiment::default();
        let mut env = exp.world(LayoutId::Test(2)).expect("valid");
        let models = Models::default();
        let (r, states) =
            rollout(&exp, &models, &mut env, "oracle", (7, 3), &|| false).expect("oracle");
        assert_eq!((r.steps.len(), r.metric.as_str()), (20, "return"));
        assert_eq!(states.len(), 21, "the start and a state after each step");
        assert_eq!(states[20].collected, r.result);
        assert!(!r.terminated, "gridworld episodes end by the time limit");
        for (i, s) in r.steps.iter().enumerate() {
            let d = s.decision.as_ref().expect("MPC decides every step");
            assert_eq!(
                (d.samples, d.candidates.len()),
                (256, 3),
                "4^4 = 256, exhaustive"
            );
            let chosen = &d.candidates[0];
            assert_eq!(chosen.actions[0], s.action, "the chosen plan comes first");
            assert_eq!(chosen.value, d.value_max, "the oracle picks a best plan");
            assert_eq!((chosen.path.len(), chosen.done.len()), (4, 4));
            // The dynamics are the world itself: the first imagined cell is where the agent goes.
            let next = r.steps.get(i + 1).map_or(r.end, |n| [n.x, n.y]);
            assert_eq!(chosen.path[0], next);
        }
        assert!(
            r.result > 0.0,
            "the oracle collects positive rewards: {}",
            r.result
        );
        let again = rollout(&exp, &models, &mut env, "oracle", (7, 3), &|| false);
        assert_eq!(
            again.as_ref().ok().map(|a| &a.0),
            Some(&r),
            "the same seed, the same rollout"
        );
        let (random, _) =
            rollout(&exp, &models, &mut env, "random", (7, 3), &|| false).expect("random");
        assert!(random.steps.iter().all(|s| s.decision.is_none()));
        assert!(
            rollout(&exp, &models, &mut env, "sap", (7, 3), &|| false).is_err(),
            "no net"
        );
        assert!(matches!(
            rollout(&exp, &models, &mut env, "nope", (7, 3), &|| false),
            Err(Error::Method { .. })
        ));
        assert!(
            matches!(
                rollout(&exp, &models, &mut env, "oracle", (7, 3), &|| true),
                Err(Error::Stopped)
            ),
            "stopped"
        );
    }
}

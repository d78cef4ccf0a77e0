//! Score probes: does a method's one-step score (the quantity the greedy map
//! takes the argmax of) rank actions as the true world does? The paper reads
//! its scores as "the agent intends to jump over obstacles and avoid
//! dangerous monsters"; these turn that reading into two numbers per level.
//!
//! States are sampled from the episodes of some visiting policies (the
//! exploration policy, a planner). From each, every action is held for a
//! few agent steps in the world without sticky actions. The *death* probe
//! asks, over the pairs of actions where exactly one dies, how often the
//! survivor scores higher; the *progress* probe, over the pairs where both
//! live and one gains more distance, how often that one does. Ties count
//! one half, so a constant score is at chance (0.5).

use super::agent::agent_for;
use super::config::{Method, PlatformerExperiment, Score};
use super::eval::Worlds;
use super::models::{Models, Net};
use super::net::HISTORY;
use super::planner::FrozenScorer;
use super::policy::{Agent, ClonePolicy, PlatformerMpc, RightwardPrior};
use crate::error::{Error, Result};
use crate::eval::{MEAN_LEVEL, Report, ReportRow, Split, run_jobs, summarise_f64};
use crate::plan::Scorer as _;
use rand::seq::SliceRandom;
use sap_datasets::Policy;
use sap_datasets::explore::run_episode;
use sap_datasets::platformer::Sight;
use sap_envs::platformer::Platformer;
use sap_envs::{MarioWorld, seed};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What holding one action did from a probed state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Outcome {
    pub died: bool,
    /// Distance gained (level pixels), up to the death if it died.
    pub gain: i32,
}

/// Holds each action for `hold` agent steps from `state` in `world` (which
/// should be sticky-free: the probe asks about the action itself).
pub fn outcomes<E: MarioWorld>(
    world: &mut E,
    state: &E::State,
    hold: usize,
) -> Result<Vec<Outcome>> {
    (0..world.spec().action_count())
        .map(|a| held(world, state, a, hold))
        .collect()
}

/// What holding action `a` for `hold` agent steps from `state` did.
fn held<E: MarioWorld>(world: &mut E, state: &E::State, a: usize, hold: usize) -> Result<Outcome> {
    let x0 = E::x_pos(state);
    world.set_state(state)?;
    let mut ended = false;
    for _ in 0..hold {
        if world.advance(a)?.done() {
            ended = true;
            break;
        }
    }
    let end = world.state().ok_or(sap_envs::EnvError::NotReset)?;
    let (terminated, _) = world.status(end);
    Ok(Outcome {
        died: ended && terminated && !E::reached_flag(end),
        gain: E::x_pos(end) - x0,
    })
}

/// A pixel of [`greedy_deaths`]: holding the map's action from there lives.
pub const LIVES: u8 = 0;
/// It dies, and another action held as long lives: the map is wrong there.
pub const DIES: u8 = 1;
/// It dies, as every other action would.
pub const ALL_DIE: u8 = 2;
/// No label: no action there, or the agent cannot stand in that place.
pub const UNLABELLED: u8 = 255;

/// The death probe's labels on a greedy map of the still scene at `camera`
/// (`greedy[y * width + x]`, 255 where it has no action): from the agent
/// placed at rest at each pixel ([`Platformer::placed_state`]), whether
/// holding the map's action for `hold` steps of the sticky-free world dies
/// ([`DIES`], [`ALL_DIE`]) or not ([`LIVES`]). Both cores share the rows.
pub fn greedy_deaths(
    world: &Platformer,
    camera: i32,
    greedy: &[u8],
    width: usize,
    hold: usize,
) -> Result<Vec<u8>> {
    let label = |world: &mut Platformer, i: usize| -> Result<u8> {
        let (x, y) = ((i % width) as i32, (i / width) as i32);
        let Some(state) = (greedy[i] != UNLABELLED)
            .then(|| world.placed_state(camera, x, y))
            .flatten()
        else {
            return Ok(UNLABELLED);
        };
        if !held(world, &state, usize::from(greedy[i]), hold)?.died {
            return Ok(LIVES);
        }
        let all = outcomes(world, &state, hold)?;
        Ok(if all.iter().any(|o| !o.died) {
            DIES
        } else {
            ALL_DIE
        })
    };
    let half = greedy.len().div_ceil(2);
    std::thread::scope(|scope| {
        let parts: Vec<_> = [0..half, half..greedy.len()]
            .into_iter()
            .map(|range| {
                let mut world = world.without_sticky();
                scope.spawn(move || {
                    range
                        .map(|i| label(&mut world, i))
                        .collect::<Result<Vec<u8>>>()
                })
            })
            .collect();
        let mut out = Vec::with_capacity(greedy.len());
        for p in parts {
            out.extend(p.join().unwrap_or_else(|e| std::panic::resume_unwind(e))?);
        }
        Ok(out)
    })
}

/// The two questions a probe asks of a pair of actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Probe {
    Death,
    Progress,
    /// The death probe over pairs of moving actions only (NOOP, action 0,
    /// left out): standing still rarely dies, so a score that prefers any
    /// movement loses the death probe whatever it knows of dangers; here
    /// MBHP's prior ties every pair (0.5) and a score is above it only if it
    /// tells the deadly move from the safe one.
    #[serde(rename = "death-moving")]
    DeathMoving,
}

impl Probe {
    pub const ALL: [Probe; 3] = [Probe::Death, Probe::Progress, Probe::DeathMoving];

    pub fn name(self) -> &'static str {
        match self {
            Probe::Death => "death",
            Probe::Progress => "progress",
            Probe::DeathMoving => "death-moving",
        }
    }

    /// Whether action `a` is the better of the pair `(a, b)`, when this probe
    /// counts the pair.
    fn better(self, (a, oa): (usize, Outcome), (b, ob): (usize, Outcome)) -> Option<bool> {
        match self {
            Probe::Death => (oa.died != ob.died).then_some(!oa.died),
            Probe::DeathMoving => (a > 0 && b > 0 && oa.died != ob.died).then_some(!oa.died),
            Probe::Progress => {
                (!oa.died && !ob.died && oa.gain != ob.gain).then_some(oa.gain > ob.gain)
            }
        }
    }

    /// The share of the pairs this probe counts at one state whose better
    /// action scores higher (ties one half); `None` without such a pair.
    pub fn share(self, scores: &[f32], outcomes: &[Outcome]) -> Option<f64> {
        let (mut right, mut pairs) = (0.0, 0usize);
        for a in 0..outcomes.len() {
            for b in a + 1..outcomes.len() {
                let Some(a_better) = self.better((a, outcomes[a]), (b, outcomes[b])) else {
                    continue;
                };
                let (hi, lo) = if a_better { (a, b) } else { (b, a) };
                pairs += 1;
                right += match scores[hi].total_cmp(&scores[lo]) {
                    std::cmp::Ordering::Greater => 1.0,
                    std::cmp::Ordering::Equal => 0.5,
                    std::cmp::Ordering::Less => 0.0,
                };
            }
        }
        (pairs > 0).then(|| right / pairs as f64)
    }
}

/// A method's one-step score of every action at a state.
#[derive(Debug)]
pub enum OneStep {
    /// SAP's or the no-spatial scorer, summed over its sub-regions at the
    /// agent's place on the state's own frame.
    Scorer(Box<FrozenScorer>),
    /// A cloned policy's action probabilities (ranked as its logits).
    Clone(Box<ClonePolicy>),
    /// MBHP's +1 for every rightward action.
    Prior,
}

impl OneStep {
    pub fn new<E: MarioWorld>(
        method: &Method,
        exp: &PlatformerExperiment,
        env: &E,
        models: &Models,
    ) -> Result<Self> {
        method.check_one_step()?;
        let need = |net: Net| models.need_score(net).map(|c| FrozenScorer::new(&c.params));
        match method.clone() {
            Method::Mpc {
                score: Score::Sap, ..
            } => Ok(Self::Scorer(Box::new(need(Net::Sap)?))),
            Method::Mpc {
                score: Score::SapNospatial,
                ..
            } => Ok(Self::Scorer(Box::new(need(Net::SapNospatial)?))),
            Method::Mpc {
                score: Score::SapEnsemble,
                ..
            } => Ok(Self::Scorer(Box::new(FrozenScorer::mean_of(
                &models.ensemble_of()?,
            )))),
            Method::Mpc {
                score: Score::Mbhp, ..
            } => Ok(Self::Prior),
            Method::Mpc { .. } => Err(Error::unsupported(format!(
                "`{method}` has no one-step score to probe"
            ))),
            m => match agent_for(&m, exp, env, models)? {
                Agent::Clone(p) => Ok(Self::Clone(p)),
                _ => Err(Error::unsupported(format!(
                    "`{method}` is not a cloned policy"
                ))),
            },
        }
    }

    pub fn scores<E: MarioWorld>(&mut self, env: &E, state: &E::State) -> Vec<f32> {
        let actions = env.spec().action_count();
        match self {
            OneStep::Scorer(s) => {
                s.set_frame(&env.observe(state).data);
                let (x, y) = env.obs_position(state);
                s.region_scores(x, y, actions)
                    .iter()
                    .map(|r| r.iter().sum())
                    .collect()
            }
            OneStep::Clone(p) => p.probabilities(env, state),
            OneStep::Prior => {
                let all: Vec<usize> = (0..actions).collect();
                let mut out = vec![0.0; actions];
                RightwardPrior.score(&vec![(); actions], &all, &mut out);
                out
            }
        }
    }
}

/// One probed state: where it came from, what each action did, and each
/// method's scores of the actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Probed {
    pub visitor: String,
    pub episode: usize,
    pub step: u32,
    pub x_pos: i32,
    pub outcomes: Vec<Outcome>,
    pub scores: BTreeMap<String, Vec<f32>>,
    /// The region probe (`[probe] regions`): for each of SAP's sub-regions,
    /// whether leaving its score out changes the action SAP's planner
    /// chooses here (same sequences, same tie-breaks).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub region_changes: Vec<bool>,
}

/// The probed states of one level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelProbe {
    pub level: String,
    pub split: Split,
    pub states: Vec<Probed>,
}

/// Draws states from the visitors' episodes on `env` and probes them.
pub fn probe_level<E: MarioWorld + Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    env: &mut E,
    seed: u64,
) -> Result<Vec<Probed>> {
    let c = &exp.probe;
    let mut methods: Vec<(String, OneStep)> = c
        .methods
        .iter()
        .map(|m| Ok((m.to_string(), OneStep::new(m, exp, env, models)?)))
        .collect::<Result<_>>()?;
    let mut world = env.without_sticky();
    let mut regions = match (models.score(Net::Sap), c.regions) {
        (Some(sap), true) if sap.params.config.positions > 1 => {
            let sap = Method::Mpc {
                score: Score::Sap,
                perfect: false,
                horizon: None,
            };
            match agent_for(&sap, exp, env, models)? {
                Agent::Mpc(p) => Some(p),
                _ => None,
            }
        }
        _ => None,
    };
    let mut probed = vec![];
    for visitor in &c.visitors {
        let mut agent = agent_for(visitor, exp, env, models)?;
        let episodes = seed::derive(seed, &format!("probe/{visitor}"));
        let mut pick = seed::rng(seed::derive(episodes, "pick"));
        for i in 0..c.episodes {
            Policy::<E>::set_episode(&mut agent, i);
            let t = run_episode(env, &mut agent, seed::nth(episodes, i as u64))?;
            // The states an action was taken in (the last one ends the episode).
            let mut steps: Vec<usize> = (0..t.actions.len()).collect();
            steps.shuffle(&mut pick);
            steps.truncate(c.states_per_episode);
            steps.sort_unstable();
            for k in steps {
                let s = &t.states[k];
                let region_changes = match &mut regions {
                    Some(mpc) => {
                        let key = format!("probe/regions/{visitor}/{i}/{k}");
                        region_changes(mpc, env, &t.states[..=k], seed::derive(seed, &key))
                    }
                    None => vec![],
                };
                probed.push(Probed {
                    visitor: visitor.to_string(),
                    episode: i,
                    step: E::step_count(s),
                    x_pos: E::x_pos(s),
                    outcomes: outcomes(&mut world, s, c.hold)?,
                    scores: methods
                        .iter_mut()
                        .map(|(m, o)| (m.clone(), o.scores(env, s)))
                        .collect(),
                    region_changes,
                });
            }
        }
    }
    Ok(probed)
}

/// Whether SAP's planner, deciding at the last of `states` (an episode's
/// states up to there, which give the dynamics its history), chooses another
/// action when each sub-region's score in turn is left out.
fn region_changes<E: MarioWorld>(
    mpc: &mut PlatformerMpc<E>,
    env: &E,
    states: &[E::State],
    seed: u64,
) -> Vec<bool> {
    let Some((state, before)) = states.split_last() else {
        return vec![];
    };
    for s in &before[before.len().saturating_sub(HISTORY)..] {
        mpc.follow(env, s);
    }
    let chosen = mpc.decide(env, state, &mut seed::rng(seed)).action;
    (0..)
        .map_while(|r| mpc.decide_without(env, state, r, &mut seed::rng(seed)))
        .map(|p| p.action != chosen)
        .collect()
}

/// The region probe's report: per level and sub-region (`region-K` in the
/// method column), the share of probed states where leaving that region's
/// score out changes SAP's chosen action, with a Student-t 95% interval over
/// states; then a `mean` row per split.
pub fn region_report(env: &str, levels: &[LevelProbe]) -> Report {
    let metric = "share of decisions that change without the region";
    let regions = levels
        .iter()
        .flat_map(|l| l.states.iter().map(|s| s.region_changes.len()))
        .max()
        .unwrap_or(0);
    let shares = |states: &mut dyn Iterator<Item = &Probed>, r: usize| -> Vec<f64> {
        states
            .filter_map(|s| s.region_changes.get(r).map(|&c| f64::from(u8::from(c))))
            .collect()
    };
    let mut rows = vec![];
    for r in 0..regions {
        let name = format!("region-{r}");
        for l in levels {
            let s = summarise_f64(&shares(&mut l.states.iter(), r));
            rows.push(ReportRow::new(env, &name, &l.level, l.split, metric, s));
        }
        for split in [Split::Train, Split::Test] {
            let of_split: Vec<&LevelProbe> = levels.iter().filter(|l| l.split == split).collect();
            if of_split.len() < 2 {
                continue;
            }
            let mut all = of_split.iter().flat_map(|l| l.states.iter());
            let s = summarise_f64(&shares(&mut all, r));
            rows.push(ReportRow::new(env, &name, MEAN_LEVEL, split, metric, s));
        }
    }
    Report { rows }
}

/// Probes every level of `worlds` (`workers` at a time); the level named
/// `train_level` is the training split.
pub fn probe<E: MarioWorld + Sight>(
    exp: &PlatformerExperiment,
    models: &Models,
    worlds: &Worlds<E>,
    train_level: &str,
    seed: u64,
    workers: usize,
) -> Result<Vec<LevelProbe>> {
    Error::in_section("probe", exp.probe.validate())?;
    let jobs: Vec<usize> = (0..worlds.names.len()).collect();
    run_jobs(&jobs, workers, |&l| {
        let mut env = (worlds.make)(l)?;
        Ok(LevelProbe {
            level: worlds.names[l].clone(),
            split: if worlds.names[l] == train_level {
                Split::Train
            } else {
                Split::Test
            },
            states: probe_level(exp, models, &mut env, seed)?,
        })
    })
    .into_iter()
    .collect()
}

/// One probe's report: per level and method, the mean over states of each
/// state's share, with a Student-t 95% interval over states (`episodes` is
/// the states that had a counted pair); then a `mean` row per split over
/// all of its levels' states.
pub fn report(env: &str, levels: &[LevelProbe], methods: &[Method], probe: Probe) -> Report {
    let methods: Vec<String> = methods.iter().map(|m| m.to_string()).collect();
    let metric = format!("{}-probe accuracy", probe.name());
    let shares = |states: &mut dyn Iterator<Item = &Probed>, m: &str| -> Vec<f64> {
        states
            .filter_map(|s| probe.share(s.scores.get(m)?, &s.outcomes))
            .collect()
    };
    let mut rows = vec![];
    for l in levels {
        for m in &methods {
            let s = summarise_f64(&shares(&mut l.states.iter(), m));
            rows.push(ReportRow::new(env, m, &l.level, l.split, &metric, s));
        }
    }
    for split in [Split::Train, Split::Test] {
        let of_split: Vec<&LevelProbe> = levels.iter().filter(|l| l.split == split).collect();
        if of_split.len() < 2 {
            continue;
        }
        for m in &methods {
            let mut all = of_split.iter().flat_map(|l| l.states.iter());
            let s = summarise_f64(&shares(&mut all, m));
            rows.push(ReportRow::new(env, m, MEAN_LEVEL, split, &metric, s));
        }
    }
    Report { rows }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::platformer::config::ProbeConfig;
    use crate::platformer::models::{NetCheckpoint, Trained};
    use sap_envs::Env;
    use sap_envs::level::{self, Format, Level};
    use sap_envs::platformer::Platformer;

    /// SAP's networks (random, seeded) with every score from sub-region
    /// `region` alone: leaving out any other region changes nothing.
    pub(crate) fn one_region_models(exp: &PlatformerExperiment, region: usize) -> Models {
        use super::super::data::ViewKind;
        use super::super::net::{DynamicsCnnParams, ScoreCnnParams};
        let mut sap = ScoreCnnParams::init(&exp.score_net(ViewKind::Regions), 11);
        let (k, p) = (sap.out.d_output, sap.config.positions);
        for (o, b) in sap.out.bias.iter_mut().enumerate() {
            if o % p != region {
                *b = 0.0;
            }
        }
        for (j, w) in sap.out.weight.iter_mut().enumerate() {
            if (j % k) % p != region {
                *w = 0.0;
            }
        }
        Models::default()
            .with(
                Net::Sap,
                Trained::Score(NetCheckpoint::new(
                    "sap",
                    "platformer",
                    "train",
                    0,
                    (),
                    (),
                    sap,
                )),
            )
            .and_then(|m| {
                m.with(
                    Net::Dynamics,
                    Trained::Dynamics(NetCheckpoint::new(
                        "dynamics",
                        "platformer",
                        "train",
                        0,
                        (),
                        (),
                        DynamicsCnnParams::init(&exp.dynamics_net, 5),
                    )),
                )
            })
            .expect("the kinds match")
    }

    /// A level where the agent stands two tiles before a pit too wide to
    /// jump: every rightward action held long enough dies, NOOP lives.
    fn pit_level() -> Level {
        let mut rows: Vec<String> = vec!["-".repeat(40); 13];
        rows.push(format!(
            "{}{}{}",
            "X".repeat(5),
            "-".repeat(14),
            "X".repeat(21)
        ));
        let text = format!("{}\n{}\n", level::CANONICAL_HEADER, rows.join("\n"));
        level::parse(&text, "pit", Some(Format::Canonical)).expect("layout")
    }

    fn pit() -> Platformer {
        PlatformerExperiment::default()
            .world(pit_level())
            .expect("world")
    }

    /// On the pit level's still scene, a map that always runs right dies
    /// from the ground before the pit (standing would live), over the pit
    /// whatever it does, and lives beyond it; inside the ground it has no label.
    #[test]
    fn greedy_death_labels_tell_the_avoidable_death_from_the_certain_one() {
        let env = pit();
        let width = sap_envs::platformer::OBS;
        let greedy = vec![1u8; width * width];
        let far = env.max_camera();
        let labels = greedy_deaths(&env, 0, &greedy, width, 20).expect("labels");
        let beyond = greedy_deaths(&env, far, &greedy, width, 20).expect("labels");
        let world = &env.start_state(0).world;
        let at = |camera: i32, col: i32, row: i32| {
            let mut w = world.clone();
            w.camera = camera;
            let (x, y) = env.obs_point(&w, col * 16 + 8, row * 16 + 8);
            assert!((0..width as i32).contains(&x) && (0..width as i32).contains(&y));
            if let Some(s) = env.placed_state(camera, x, y) {
                assert_eq!(env.obs_position(&s.world), (x, y), "placed where asked");
            }
            let map = if camera == 0 { &labels } else { &beyond };
            map[y as usize * width + x as usize]
        };
        assert_eq!(at(0, 3, 12), DIES, "on the ground before the pit");
        assert_eq!(at(0, 11, 6), ALL_DIE, "in the air over the pit");
        assert_eq!(at(far, 30, 12), LIVES, "beyond the pit");
        assert_eq!(at(0, 2, 13), UNLABELLED, "inside the ground");
        let mut noop = greedy.clone();
        noop.iter_mut().for_each(|a| *a = 0);
        let standing = greedy_deaths(&env, 0, &noop, width, 20).expect("labels");
        let i = labels.iter().position(|&l| l == DIES).expect("a death");
        assert_eq!(standing[i], LIVES, "standing still where running dies");
        let mut none = greedy;
        none[i] = UNLABELLED;
        assert_eq!(
            greedy_deaths(&env, 0, &none, width, 20).expect("labels")[i],
            UNLABELLED
        );
    }

    #[test]
    fn before_a_wide_pit_only_standing_still_survives_and_the_probes_say_so() {
        let mut env = pit();
        env.reset(0);
        let start = env.state().cloned().expect("state");
        let mut world = env.without_sticky();
        let out = outcomes(&mut world, &start, 20).expect("outcomes");
        assert_eq!(out.len(), 5);
        assert!(!out[0].died && out[0].gain == 0, "NOOP stays: {out:?}");
        assert!(
            out[1..].iter().all(|o| o.died),
            "every rightward action falls: {out:?}"
        );
        assert!(out[1..].iter().all(|o| o.gain > 0));

        // The prior prefers every dying action: wrong on all four pairs.
        let mut prior = OneStep::Prior;
        let p = prior.scores(&env, &start);
        assert_eq!(p, [0.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(Probe::Death.share(&p, &out), Some(0.0));
        // A cautious score is right on all of them; a constant one is chance.
        let cautious = [1.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(Probe::Death.share(&cautious, &out), Some(1.0));
        assert_eq!(Probe::Death.share(&[3.0; 5], &out), Some(0.5));
        // No two survive, so progress has no pair here; every move dies, so
        // the moving-only death probe has none either.
        assert_eq!(Probe::Progress.share(&p, &out), None);
        assert_eq!(Probe::DeathMoving.share(&cautious, &out), None);
        // Among moves, two live and two die: four pairs, NOOP in none.
        let mixed: Vec<Outcome> = [false, false, true, true, false]
            .map(|died| Outcome { died, gain: 8 })
            .to_vec();
        let knows = [-9.0, 2.0, 0.0, 0.0, 1.0];
        assert_eq!(Probe::DeathMoving.share(&knows, &mixed), Some(1.0));
        assert_eq!(Probe::DeathMoving.share(&p, &mixed), Some(0.5));
        let reckless = [9.0, 0.0, 2.0, 2.0, 0.0];
        assert_eq!(Probe::DeathMoving.share(&reckless, &mixed), Some(0.0));
        assert_eq!(Probe::Death.share(&reckless, &mixed), Some(2.0 / 6.0));

        // A few steps only: nobody has reached the pit yet, and the gains
        // differ, so progress ranks by gain.
        let near = (1..20)
            .map(|h| outcomes(&mut world, &start, h).expect("outcomes"))
            .find(|o| o.iter().all(|o| !o.died) && o[1].gain > o[0].gain)
            .expect("a hold short of the pit where running gains");
        let by_gain: Vec<f32> = near.iter().map(|o| o.gain as f32).collect();
        assert_eq!(Probe::Progress.share(&by_gain, &near), Some(1.0));
        let against: Vec<f32> = by_gain.iter().map(|g| -g).collect();
        assert_eq!(Probe::Progress.share(&against, &near), Some(0.0));
    }

    #[test]
    fn a_probe_run_draws_seeded_states_and_reports_per_level_and_split() {
        let mut exp = PlatformerExperiment::default();
        exp.env.max_steps = 60;
        exp.probe = ProbeConfig {
            methods: Method::list(&["mbhp"]).expect("a method"),
            visitors: vec![Method::Explore],
            episodes: 2,
            states_per_episode: 5,
            hold: 20,
            regions: true,
        };
        let levels = [
            pit_level(),
            sap_datasets::levels::shipped("train").expect("level"),
        ];
        let names: Vec<String> = levels.iter().map(|l| l.name.clone()).collect();
        let make = |l: usize| exp.world(levels[l].clone());
        let worlds = Worlds {
            env: "platformer",
            names: &names,
            make: &make,
        };
        let models = Models::default();
        let a = probe(&exp, &models, &worlds, "pit", 7, 2).expect("probe");
        assert_eq!(
            a,
            probe(&exp, &models, &worlds, "pit", 7, 1).expect("probe")
        );
        assert_ne!(
            a,
            probe(&exp, &models, &worlds, "pit", 8, 2).expect("probe")
        );
        assert_eq!(a[0].split, Split::Train);
        assert_eq!(a[1].split, Split::Test);
        for l in &a {
            assert_eq!(l.states.len(), 10, "{}", l.level);
        }
        let r = report("platformer", &a, &exp.probe.methods, Probe::Death);
        assert_eq!(r.rows.len(), 2, "one level per split: no mean rows");
        let pit_row = r.find("mbhp", "pit").expect("row");
        // Before the pit the prior always prefers the fall.
        assert!(pit_row.episodes > 0);
        assert!(pit_row.mean < 0.5, "{pit_row:?}");

        exp.probe.methods = Method::list(&["oracle"]).expect("a method");
        assert!(exp.probe.validate().is_err());
        exp.probe.methods = Method::list(&["mbhp"]).expect("a method");
        exp.probe.hold = 0;
        assert!(exp.probe.validate().is_err());
    }

    /// A scorer whose every score comes from one sub-region: leaving any
    /// other out never changes SAP's decision; leaving that one out does.
    #[test]
    fn the_region_probe_finds_the_one_region_that_scores() {
        use super::super::data::ViewKind;
        let mut exp = PlatformerExperiment::default();
        exp.env.max_steps = 60;
        exp.plan.samples = 32;
        exp.probe = ProbeConfig {
            methods: Method::list(&["sap"]).expect("a method"),
            visitors: vec![Method::Explore],
            episodes: 1,
            states_per_episode: 12,
            hold: 4,
            regions: true,
        };
        let models = one_region_models(&exp, 3);
        let p = exp.score_net(ViewKind::Regions).positions;
        let level = sap_datasets::levels::shipped("train").expect("level");
        let names = vec![level.name.clone()];
        let make = |_: usize| exp.world(level.clone());
        let worlds = Worlds {
            env: "platformer",
            names: &names,
            make: &make,
        };
        let a = probe(&exp, &models, &worlds, "train", 3, 1).expect("probe");
        let states = &a[0].states;
        assert_eq!(states.len(), 12);
        assert!(states.iter().all(|s| s.region_changes.len() == p));
        let changed = |r: usize| states.iter().filter(|s| s.region_changes[r]).count();
        for r in (0..p).filter(|&r| r != 3) {
            assert_eq!(changed(r), 0, "region {r}");
        }
        assert!(changed(3) > 0, "region 3 changes no decision");
        let report = region_report("platformer", &a);
        assert_eq!(report.rows.len(), p, "one level: no mean rows");
        let row = report.find("region-3", "train").expect("row");
        assert!(row.mean > 0.0 && row.episodes == 12, "{row:?}");
        assert_eq!(report.find("region-0", "train").map(|r| r.mean), Some(0.0));
    }
}

//! `sap grid FILE.toml`: an experiment grid (seeds x data settings x
//! evaluations) expanded into a job list, one JSON line per `sap` command,
//! for any scheduler: Ray (`docs/examples/ray_grid.py`), a Kubernetes Indexed Job,
//! a Slurm array or a shell loop (docs/scale-out.md).
//!
//! Every job is one seeded `sap` command writing one folder, so a job re-run
//! anywhere writes the same bytes; evaluations split into `--shard K/N`
//! jobs and a `sap report merge` job after them.

use crate::args::World;
use crate::run::{located, read_config};
use anyhow::{Context, Result, bail};
use sap_envs::nes::Stage;
use sap_models::gridworld::config::GridworldExperiment;
use sap_models::platformer::models::Net;
use sap_models::shard::MAX_SHARDS;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The most jobs a grid expands to (a bound on what a file can ask for).
pub const MAX_JOBS: usize = 100_000;

/// A grid file. Relative config and level paths are read from the grid
/// file's folder when a file is there (else they name presets and shipped
/// levels); `out` is relative to where the jobs run.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// `gridworld`, `platformer` or `nes` (the worlds whose evaluation shards).
    pub env: World,
    /// Every job's folder is under it: `OUT/s{seed}/{data}/...`.
    pub out: PathBuf,
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    /// Config layers every job takes, before its data setting's and evaluation's.
    #[serde(default)]
    pub config: Vec<PathBuf>,
    /// `nes`: the ROM every job reads (default: `$SAP_SMB_ROM` where the job runs).
    pub rom: Option<PathBuf>,
    pub data: Vec<DataSetting>,
    /// None: a grid that only trains (its networks' fits are the result).
    #[serde(default)]
    pub eval: Vec<EvalSetting>,
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

/// One way of collecting and training: collected and trained once per seed.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSetting {
    pub name: String,
    #[serde(default)]
    pub config: Vec<PathBuf>,
    /// The training level (Mario worlds; default: the world's).
    pub level: Option<PathBuf>,
    /// `explore` (default) or `privileged` (platformer).
    pub policy: Option<String>,
    /// Mario worlds: the networks, one `sap train` job per group (say
    /// `[["sap"], ["dynamics"]]`, which two cores train at once); default:
    /// one job training `sap train`'s default networks.
    pub nets: Option<Vec<Vec<String>>>,
}

/// One evaluation of every data setting's networks.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSetting {
    pub name: String,
    /// `eval` (default) or `probe` (Mario worlds: `sap probe` of the
    /// networks, its `methods` the probed ones; one job, no shards).
    #[serde(default)]
    pub command: EvalCommand,
    /// Mario worlds: the levels (default: the world's).
    #[serde(default)]
    pub levels: Vec<PathBuf>,
    /// Default: the config's.
    pub methods: Option<Vec<String>>,
    /// Episodes per method and level (default: the config's).
    pub episodes: Option<usize>,
    /// `sap eval --shard K/N` jobs and a merge; 1: one plain `sap eval`.
    #[serde(default = "one")]
    pub shards: usize,
    /// Config layers of this evaluation only (planner settings, say).
    #[serde(default)]
    pub config: Vec<PathBuf>,
    /// The networks it needs, when the data settings train them in groups:
    /// it takes only the groups holding them, and waits only for those
    /// (default: every group).
    pub nets: Option<Vec<String>>,
}

/// What an `[[eval]]` runs on the networks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalCommand {
    #[default]
    Eval,
    Probe,
}

impl EvalCommand {
    fn name(self) -> &'static str {
        match self {
            EvalCommand::Eval => "eval",
            EvalCommand::Probe => "probe",
        }
    }
}

fn one() -> usize {
    1
}

/// One command of the list.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Job {
    /// `collect/s0/runner`, `train/s0/runner`, `eval/s0/runner/eval/2of4`, `merge/s0/runner/eval`.
    pub id: String,
    /// Jobs that must have finished first (earlier in the list).
    pub needs: Vec<String>,
    /// The command; `argv[0]` is `sap`, for the scheduler to point at its binary.
    pub argv: Vec<String>,
    /// Files and folders it reads (configs, layouts, data, networks).
    pub inputs: Vec<String>,
    /// The folder it writes.
    pub outputs: Vec<String>,
    /// Written last (atomically): the job finished when it exists.
    pub done: String,
    /// Cores it keeps busy.
    pub cpus: usize,
}

/// Reads and expands a grid file.
pub fn expand_file(path: &Path) -> Result<Vec<Job>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let grid: Grid = toml::from_str(&text).map_err(|e| located(path, &text, &e))?;
    let base = path.parent().unwrap_or(Path::new(""));
    expand(&grid, base).with_context(|| path.display().to_string())
}

/// `p` from the grid file's folder when a file is there, else as written
/// (a preset, a shipped level, or a path where the jobs run).
fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_relative() && base.join(p).exists() {
        base.join(p)
    } else {
        p.to_path_buf()
    }
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// Names become folder names and job ids.
fn check_name(what: &str, name: &str, seen: &mut Vec<String>) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if !ok {
        bail!("{what} name {name:?}: use 1 to 64 letters, digits, `-` or `_`");
    }
    if seen.iter().any(|n| n == name) {
        bail!("{what} name {name:?} is used twice");
    }
    seen.push(name.into());
    Ok(())
}

/// What the world's commands would refuse, refused now rather than on a
/// cluster: the config layers (read and validated), methods, levels.
fn check_config(
    world: World,
    layers: &[PathBuf],
    methods: Option<&Vec<String>>,
    command: EvalCommand,
) -> Result<()> {
    let what = crate::run::config_name(layers);
    match world {
        World::Gridworld => {
            let mut exp: GridworldExperiment = read_config(layers)?;
            if let Some(m) = methods {
                exp.eval.methods = crate::args::methods(&format!("{what}: methods"), m.clone())?;
            }
            exp.validate().map_err(|e| anyhow::anyhow!("{what}: {e}"))
        }
        _ => {
            let mut exp = super::platformer::experiment(layers)?;
            match (methods, command) {
                (Some(m), EvalCommand::Eval) => {
                    exp.eval.methods = crate::args::methods(&format!("{what}: methods"), m.clone())?
                }
                (Some(m), EvalCommand::Probe) => {
                    exp.probe.methods =
                        crate::args::methods(&format!("{what}: methods"), m.clone())?
                }
                (None, _) => {}
            }
            exp.validate().map_err(|e| anyhow::anyhow!("{what}: {e}"))
        }
    }
}

fn check_level(world: World, level: &Path) -> Result<()> {
    match world {
        World::Gridworld => bail!("gridworld layouts are named by the config, not by levels"),
        World::Nes => Stage::parse(&s(level))
            .map(|_| ())
            .map_err(anyhow::Error::msg),
        _ => super::platformer::load_level(level).map(|_| ()),
    }
}

/// The files among `paths` (not presets or shipped levels).
fn files(paths: &[PathBuf]) -> Vec<String> {
    paths.iter().filter(|p| p.is_file()).map(|p| s(p)).collect()
}

/// `[flag, value]` per value.
fn flags<'a>(
    flag: &'a str,
    values: impl IntoIterator<Item = String> + 'a,
) -> impl Iterator<Item = String> + 'a {
    values.into_iter().flat_map(move |v| [flag.to_string(), v])
}

/// A data setting checked, its paths resolved.
struct Setting<'a> {
    name: &'a str,
    /// The grid's config layers, then the setting's.
    layers: Vec<PathBuf>,
    /// `sap collect`'s own flags (`--level`, `--policy`) and the files they name.
    collect: (Vec<String>, Vec<String>),
    /// One `sap train` per group; `None`: the default networks.
    groups: Vec<Option<&'a [String]>>,
    evals: Vec<Evaluation<'a>>,
}

/// An evaluation of one data setting, checked, its paths resolved.
struct Evaluation<'a> {
    eval: &'a EvalSetting,
    /// The grid's, the data setting's and the evaluation's config layers.
    layers: Vec<PathBuf>,
    levels: Vec<PathBuf>,
    /// The train groups whose networks it takes.
    groups: Vec<usize>,
}

/// The job list of `grid`, in an order that runs every job after its needs.
pub fn expand(grid: &Grid, base: &Path) -> Result<Vec<Job>> {
    let world = grid.env;
    if world == World::Reacher {
        bail!(
            "env \"reacher\": expected gridworld, platformer or nes (the reacher's evaluation does not shard)"
        );
    }
    if grid.seeds.is_empty() || grid.data.is_empty() {
        bail!("a grid needs at least one seed and one [[data]]");
    }
    for (i, seed) in grid.seeds.iter().enumerate() {
        if grid.seeds[..i].contains(seed) {
            bail!("seed {seed} is listed twice");
        }
    }
    if grid.rom.is_some() && world != World::Nes {
        bail!("rom is for env = \"nes\"");
    }
    let mut names = vec![];
    for e in &grid.eval {
        check_name("eval", &e.name, &mut names)?;
        if e.shards == 0 || e.shards > MAX_SHARDS {
            bail!(
                "eval {:?}: shards {} not in 1..={MAX_SHARDS}",
                e.name,
                e.shards
            );
        }
        if e.episodes == Some(0) {
            bail!("eval {:?}: episodes must be at least 1", e.name);
        }
        if e.command == EvalCommand::Probe
            && (world == World::Gridworld || e.shards > 1 || e.episodes.is_some())
        {
            bail!(
                "eval {:?}: a probe is one job of a Mario world's networks (no shards; its episodes are [probe]'s)",
                e.name
            );
        }
        for l in &e.levels {
            check_level(world, &resolve(base, l)).with_context(|| format!("eval {:?}", e.name))?;
        }
    }
    let per_seed: usize = grid
        .data
        .iter()
        .map(|d| {
            let evals: usize = grid
                .eval
                .iter()
                .map(|e| e.shards + usize::from(e.shards > 1))
                .sum();
            1 + d.nets.as_ref().map_or(1, Vec::len) + evals
        })
        .sum();
    let total = per_seed.saturating_mul(grid.seeds.len());
    if total > MAX_JOBS {
        bail!("the grid expands to {total} jobs, more than {MAX_JOBS}");
    }
    let mut names = vec![];
    let mut settings = vec![];
    for d in &grid.data {
        check_name("data", &d.name, &mut names)?;
        settings.push(setting(grid, world, base, d).with_context(|| format!("data {:?}", d.name))?);
    }
    let rom: Vec<String> = flags("--rom", grid.rom.iter().map(|r| s(&resolve(base, r)))).collect();
    let mut jobs = Vec::with_capacity(total);
    for setting in &settings {
        for &seed in &grid.seeds {
            let root = grid.out.join(format!("s{seed}")).join(setting.name);
            // What every command of this seed and setting takes.
            let run = |cmd: &[&str], layers: &[PathBuf], out: &Path| -> Vec<String> {
                let mut argv: Vec<String> = std::iter::once("sap")
                    .chain(cmd.iter().copied())
                    .map(String::from)
                    .collect();
                argv.extend(["--env".into(), grid.env.to_string()]);
                argv.extend(flags("--config", layers.iter().map(|p| s(p))));
                argv.extend(["--seed".into(), seed.to_string(), "--out".into(), s(out)]);
                argv.extend(rom.iter().cloned());
                argv
            };
            let id = |kind: &str| format!("{kind}/s{seed}/{}", setting.name);
            let data = root.join("data");
            let mut argv = run(&["collect"], &setting.layers, &data);
            argv.extend(setting.collect.0.iter().cloned());
            jobs.push(Job {
                id: id("collect"),
                needs: vec![],
                argv,
                inputs: [files(&setting.layers), setting.collect.1.clone()].concat(),
                outputs: vec![s(&data)],
                done: s(&data.join("run.json")),
                cpus: 2,
            });
            let mut models = vec![];
            let mut trained = vec![];
            for group in &setting.groups {
                let (job_id, dir) = match group {
                    None => (id("train"), root.join("models")),
                    Some(nets) => (
                        format!("{}/{}", id("train"), nets.join("+")),
                        root.join(format!("models-{}", nets.join("+"))),
                    ),
                };
                let mut argv = run(&["train"], &setting.layers, &dir);
                argv.extend(["--data".into(), s(&data)]);
                argv.extend(flags("--nets", group.map(|n| n.join(","))));
                jobs.push(Job {
                    id: job_id.clone(),
                    needs: vec![id("collect")],
                    argv,
                    inputs: [files(&setting.layers), vec![s(&data)]].concat(),
                    outputs: vec![s(&dir)],
                    done: s(&dir.join("run.json")),
                    // `sap train` trains two networks at a time.
                    cpus: group.map_or(2, |n| n.len().min(2)),
                });
                trained.push(job_id);
                models.push(s(&dir));
            }
            for Evaluation {
                eval: e,
                layers,
                levels,
                groups,
            } in &setting.evals
            {
                let models: Vec<String> = groups.iter().map(|&g| models[g].clone()).collect();
                let trained: Vec<String> = groups.iter().map(|&g| trained[g].clone()).collect();
                let dir = root.join(&e.name);
                let eval_id = format!("{}/{}", id("eval"), e.name);
                let eval = |out: &Path| {
                    let mut argv = run(&[e.command.name()], layers, out);
                    argv.extend(flags("--models", models.iter().cloned()));
                    argv.extend(flags("--level", levels.iter().map(|l| s(l))));
                    argv.extend(flags("--methods", e.methods.as_ref().map(|m| m.join(","))));
                    argv.extend(flags("--episodes", e.episodes.map(|n| n.to_string())));
                    argv
                };
                let inputs = [files(layers), files(levels), models.clone()].concat();
                if e.shards == 1 {
                    jobs.push(Job {
                        id: eval_id,
                        needs: trained.clone(),
                        argv: eval(&dir),
                        inputs,
                        outputs: vec![s(&dir)],
                        done: s(&dir.join("run.json")),
                        cpus: 2,
                    });
                    continue;
                }
                let n = e.shards;
                let shards: Vec<PathBuf> = (0..n)
                    .map(|k| dir.join(format!("shard-{k}of{n}")))
                    .collect();
                for (k, shard) in shards.iter().enumerate() {
                    let mut argv = eval(shard);
                    argv.extend(["--shard".into(), format!("{k}/{n}")]);
                    jobs.push(Job {
                        id: format!("{eval_id}/{k}of{n}"),
                        needs: trained.clone(),
                        argv,
                        inputs: inputs.clone(),
                        outputs: vec![s(shard)],
                        done: s(&shard.join(super::report::PARTIAL)),
                        cpus: 2,
                    });
                }
                let shards: Vec<String> = shards.iter().map(|p| s(p)).collect();
                let mut argv: Vec<String> = ["sap", "report", "merge"].map(String::from).to_vec();
                argv.extend(shards.iter().cloned());
                argv.extend(["--out".into(), s(&dir)]);
                jobs.push(Job {
                    id: format!("{}/{}", id("merge"), e.name),
                    needs: (0..n).map(|k| format!("{eval_id}/{k}of{n}")).collect(),
                    argv,
                    inputs: shards,
                    outputs: vec![s(&dir)],
                    done: s(&dir.join("report.md")),
                    cpus: 1,
                });
            }
        }
    }
    Ok(jobs)
}

/// Checks data setting `d` and what its evaluations take.
fn setting<'a>(
    grid: &'a Grid,
    world: World,
    base: &Path,
    d: &'a DataSetting,
) -> Result<Setting<'a>> {
    let mario = world != World::Gridworld;
    let resolved = |more: &[&[PathBuf]]| -> Vec<PathBuf> {
        std::iter::once(grid.config.as_slice())
            .chain(more.iter().copied())
            .flatten()
            .map(|p| resolve(base, p))
            .collect()
    };
    let layers = resolved(&[&d.config]);
    check_config(world, &layers, None, EvalCommand::Eval)?;
    let mut collect = (vec![], vec![]);
    if let Some(l) = &d.level {
        if !mario {
            bail!("gridworld layouts are named by the config");
        }
        let l = resolve(base, l);
        check_level(world, &l)?;
        collect.1 = files(std::slice::from_ref(&l));
        collect.0.extend(["--level".into(), s(&l)]);
    }
    match d.policy.as_deref() {
        None | Some("explore") => {}
        Some("privileged") if world == World::Platformer => {
            collect.0.extend(["--policy".into(), "privileged".into()]);
        }
        Some(p) => bail!("policy {p:?}: expected explore or privileged (the platformer's)"),
    }
    let groups = match &d.nets {
        None => vec![None],
        Some(_) if !mario => bail!("nets are for the Mario worlds"),
        Some(g) => {
            if g.is_empty() || g.iter().any(Vec::is_empty) {
                bail!("nets needs groups of at least one network");
            }
            let all: Vec<&String> = g.iter().flatten().collect();
            for n in &all {
                Net::trained(n).with_context(|| format!("nets: {n:?}"))?;
            }
            if let Some((_, n)) = all.iter().enumerate().find(|(i, n)| all[..*i].contains(n)) {
                bail!("network {n:?} is in two groups");
            }
            g.iter().map(|n| Some(n.as_slice())).collect()
        }
    };
    let mut evals = vec![];
    for e in &grid.eval {
        if !mario && !e.levels.is_empty() {
            bail!(
                "eval {:?}: gridworld layouts are named by the config, not by levels",
                e.name
            );
        }
        let layers = resolved(&[&d.config, &e.config]);
        check_config(world, &layers, e.methods.as_ref(), e.command)
            .with_context(|| format!("eval {:?}", e.name))?;
        let levels = e.levels.iter().map(|l| resolve(base, l)).collect();
        let taken = match (&e.nets, &d.nets) {
            (None, _) => (0..groups.len()).collect(),
            (Some(_), None) => bail!(
                "eval {:?}: nets picks among the data setting's nets groups",
                e.name
            ),
            (Some(nets), Some(g)) => {
                if let Some(n) = nets.iter().find(|n| !g.iter().flatten().any(|m| m == *n)) {
                    bail!(
                        "eval {:?}: network {n:?} is in none of the nets groups",
                        e.name
                    );
                }
                (0..g.len())
                    .filter(|&i| g[i].iter().any(|m| nets.contains(m)))
                    .collect()
            }
        };
        evals.push(Evaluation {
            eval: e,
            layers,
            levels,
            groups: taken,
        });
    }
    Ok(Setting {
        name: &d.name,
        layers,
        collect,
        groups,
        evals,
    })
}

/// `sap grid FILE.toml`: the job list on stdout, a count on stderr.
pub fn command(path: &Path) -> Result<()> {
    let jobs = expand_file(path)?;
    let mut out = String::new();
    for j in &jobs {
        out.push_str(&serde_json::to_string(j)?);
        out.push('\n');
    }
    print!("{out}");
    let kind = |k: &str| jobs.iter().filter(|j| j.id.starts_with(k)).count();
    tracing::info!(
        jobs = jobs.len(),
        collect = kind("collect/"),
        train = kind("train/"),
        eval = kind("eval/"),
        merge = kind("merge/"),
        "grid"
    );
    Ok(())
}

//! Sharded evaluation: a run takes a deterministic share of its (level,
//! method, episode) cells with exactly the seeds the whole run would use, and
//! writes them as a partial report; [`merge`] checks that partials belong to
//! one run and cover it exactly once, and builds the report the whole run
//! would have written.

use crate::error::{Error, Result};
use crate::eval::{Report, ReportRow, Split, summarise};
use sap_envs::Invalid;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Shard `index` of `count` (`K/N` on the command line, `0 <= K < N`): cell
/// `c` of the run's cell order (level, then method, then episode) is its when
/// `c % count == index`, so every shard gets a share of every method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// The most shards a run is split into.
pub const MAX_SHARDS: usize = 10_000;

/// The most cells a merge accepts (a bound on what a partial file can ask
/// the merge to allocate).
pub const MAX_CELLS: usize = 50_000_000;

impl Shard {
    /// The whole run.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    pub fn parse(s: &str) -> std::result::Result<Self, Invalid> {
        let bad = || {
            Invalid(format!(
                "--shard {s:?}: expected K/N with 0 <= K < N <= {MAX_SHARDS}"
            ))
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            k.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    pub fn takes(&self, cell: usize) -> bool {
        cell % self.count == self.index
    }

    /// The episodes of pair `pair` (level-major, then method) this shard runs.
    pub fn episodes(&self, pair: usize, episodes: usize) -> Vec<usize> {
        (0..episodes)
            .filter(|e| self.takes(pair * episodes + e))
            .collect()
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// How a world turns its returns into report rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Per level, every method (the Mario worlds).
    ByLevel,
    /// Per method, every level and then `all-test` pooling the unseen ones
    /// (the gridworld).
    ByMethodPooled,
}

/// What an evaluation's cells are and how they become report rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shape {
    pub env: String,
    pub methods: Vec<String>,
    pub levels: Vec<(String, Split)>,
    pub episodes: usize,
    pub metric: String,
    pub layout: Layout,
}

/// Everything that must agree between the shards of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunKey {
    pub shape: Shape,
    pub seed: u64,
    /// The run's whole config, as `config.toml` holds it.
    pub config: String,
    /// A digest of the evaluated networks' files (or `shipped`).
    pub models: String,
    pub title: String,
}

/// One episode's result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub level: usize,
    pub method: usize,
    pub episode: usize,
    pub value: f32,
}

/// What a sharded `sap eval` writes (`partial.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Partial {
    pub shard: Shard,
    pub run: RunKey,
    /// The report's notes (they name the models' folders, which may differ
    /// between machines; the merge takes the first partial's).
    pub notes: String,
    pub cells: Vec<Cell>,
}

impl Partial {
    /// The cells of `results[level][method]`, the returns of the episodes
    /// `shard` takes of each pair, in that order.
    pub fn new(run: RunKey, notes: String, shard: Shard, results: &[Vec<Vec<f32>>]) -> Self {
        let mut cells = vec![];
        for (l, by_method) in results.iter().enumerate() {
            for (m, values) in by_method.iter().enumerate() {
                let pair = l * run.shape.methods.len() + m;
                let episodes = shard.episodes(pair, run.shape.episodes);
                for (&episode, &value) in episodes.iter().zip(values) {
                    cells.push(Cell {
                        level: l,
                        method: m,
                        episode,
                        value,
                    });
                }
            }
        }
        Partial {
            shard,
            run,
            notes,
            cells,
        }
    }
}

/// The report of complete `results[level][method]` (every episode, in order).
pub fn assemble(run: &Shape, results: &[Vec<Vec<f32>>]) -> Report {
    let row = |m: usize, name: &str, split: Split, values: &[f32]| {
        ReportRow::new(
            &run.env,
            &run.methods[m],
            name,
            split,
            &run.metric,
            summarise(values),
        )
    };
    let mut report = Report::default();
    match run.layout {
        Layout::ByLevel => {
            for ((name, split), by_method) in run.levels.iter().zip(results) {
                for (m, values) in by_method.iter().enumerate() {
                    report.rows.push(row(m, name, *split, values));
                }
            }
        }
        Layout::ByMethodPooled => {
            for m in 0..run.methods.len() {
                let mut pooled = vec![];
                for ((name, split), by_method) in run.levels.iter().zip(results) {
                    report.rows.push(row(m, name, *split, &by_method[m]));
                    if *split == Split::Test {
                        pooled.extend_from_slice(&by_method[m]);
                    }
                }
                if !pooled.is_empty() {
                    report.rows.push(row(m, "all-test", Split::Test, &pooled));
                }
            }
        }
    }
    report
}

/// Merges the partials of one run into its report and notes. Refuses
/// partials of different runs (naming what differs) and a set that misses or
/// repeats cells (naming them).
pub fn merge(partials: &[Partial]) -> Result<(RunKey, String, Report)> {
    let first = partials
        .first()
        .ok_or_else(|| Error::data("no partial reports to merge"))?;
    for p in &partials[1..] {
        if let Some(what) = differs(&first.run, &p.run) {
            return Err(Error::data(format!(
                "shard {} is of another run than shard {}: its {what} differs",
                p.shard, first.shard
            )));
        }
    }
    let run = &first.run.shape;
    let (levels, methods, episodes) = (run.levels.len(), run.methods.len(), run.episodes);
    let total = levels
        .checked_mul(methods)
        .and_then(|n| n.checked_mul(episodes))
        .filter(|&n| n <= MAX_CELLS)
        .ok_or_else(|| {
            Error::data(format!(
                "a run of {levels} levels x {methods} methods x {episodes} episodes is over {MAX_CELLS} cells"
            ))
        })?;
    let mut seen: Vec<Option<f32>> = vec![None; total];
    let mut repeated = vec![];
    for c in partials.iter().flat_map(|p| &p.cells) {
        if c.level >= levels || c.method >= methods || c.episode >= episodes {
            return Err(Error::data(format!(
                "a cell outside the run: level {}, method {}, episode {}",
                c.level, c.method, c.episode
            )));
        }
        let slot = &mut seen[(c.level * methods + c.method) * episodes + c.episode];
        if slot.replace(c.value).is_some() {
            repeated.push(*c);
        }
    }
    let name = |c: usize| {
        let (pair, episode) = (c / episodes, c % episodes);
        format!(
            "{} on {} episode {episode}",
            run.methods[pair % methods],
            run.levels[pair / methods].0
        )
    };
    if !repeated.is_empty() {
        let cells: Vec<usize> = repeated
            .iter()
            .map(|c| (c.level * methods + c.method) * episodes + c.episode)
            .collect();
        return Err(Error::data(listing("duplicated", &cells, name)));
    }
    let missing: Vec<usize> = (0..seen.len()).filter(|&c| seen[c].is_none()).collect();
    if !missing.is_empty() {
        return Err(Error::data(listing("missing", &missing, name)));
    }
    let values: Vec<f32> = seen.into_iter().flatten().collect();
    let results: Vec<Vec<Vec<f32>>> = values
        .chunks(methods * episodes)
        .map(|level| level.chunks(episodes).map(<[f32]>::to_vec).collect())
        .collect();
    Ok((
        first.run.clone(),
        first.notes.clone(),
        assemble(run, &results),
    ))
}

/// "N missing cells: a, b, c, ..." (at most ten named).
fn listing(what: &str, cells: &[usize], name: impl Fn(usize) -> String) -> String {
    let mut s = format!(
        "{} {what} cell{}: ",
        cells.len(),
        if cells.len() == 1 { "" } else { "s" }
    );
    for (i, &c) in cells.iter().take(10).enumerate() {
        let _ = write!(s, "{}{}", if i > 0 { ", " } else { "" }, name(c));
    }
    if cells.len() > 10 {
        s.push_str(", ...");
    }
    s
}

/// The first field two runs disagree on.
fn differs(a: &RunKey, b: &RunKey) -> Option<&'static str> {
    let (x, y) = (&a.shape, &b.shape);
    [
        (x.env != y.env, "world"),
        (a.seed != b.seed, "seed"),
        (a.config != b.config, "config"),
        (a.models != b.models, "models"),
        (x.methods != y.methods, "method list"),
        (x.levels != y.levels, "level list"),
        (x.episodes != y.episodes, "episode count"),
        (
            x.metric != y.metric || x.layout != y.layout || a.title != b.title,
            "report kind",
        ),
    ]
    .into_iter()
    .find_map(|(d, what)| d.then_some(what))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run() -> RunKey {
        RunKey {
            shape: Shape {
                env: "w".into(),
                methods: vec!["a".into(), "b".into()],
                levels: vec![("train".into(), Split::Train), ("x".into(), Split::Test)],
                episodes: 5,
                metric: "return".into(),
                layout: Layout::ByMethodPooled,
            },
            seed: 3,
            config: "c".into(),
            models: "m".into(),
            title: "t".into(),
        }
    }

    /// Distinct values per cell: level * 100 + method * 10 + episode.
    fn whole(shard: Shard) -> Vec<Vec<Vec<f32>>> {
        let r = run();
        (0..2)
            .map(|l| {
                (0..2)
                    .map(|m| {
                        shard
                            .episodes(l * 2 + m, r.shape.episodes)
                            .into_iter()
                            .map(|e| (l * 100 + m * 10 + e) as f32)
                            .collect()
                    })
                    .collect()
            })
            .collect()
    }

    fn partial(shard: Shard) -> Partial {
        Partial::new(run(), "n".into(), shard, &whole(shard))
    }

    #[test]
    fn shards_parse_and_split_the_cells_once() {
        assert_eq!(
            Shard::parse("2/3").expect("ok"),
            Shard { index: 2, count: 3 }
        );
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2", "0/10001"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let shards: Vec<Shard> = (0..3).map(|k| Shard { index: k, count: 3 }).collect();
        for pair in 0..4 {
            let mut all: Vec<usize> = shards.iter().flat_map(|s| s.episodes(pair, 5)).collect();
            all.sort_unstable();
            assert_eq!(all, (0..5).collect::<Vec<_>>());
        }
    }

    #[test]
    fn merged_shards_give_the_whole_runs_report() {
        let expected = assemble(&run().shape, &whole(Shard::WHOLE));
        let parts: Vec<Partial> = (0..3)
            .rev()
            .map(|k| partial(Shard { index: k, count: 3 }))
            .collect();
        let (_, notes, report) = merge(&parts).expect("merges");
        assert_eq!(report, expected);
        assert_eq!(notes, "n");
        // Rows per method: the two levels, then the pooled unseen one.
        assert_eq!(report.rows.len(), 6);
        assert_eq!(report.rows[2].level, "all-test");
        assert_eq!(report.rows[0].mean, 2.0);
    }

    #[test]
    fn merge_bounds_the_run_a_partial_claims() {
        let mut p = partial(Shard::WHOLE);
        p.run.shape.episodes = usize::MAX / 2;
        let e = merge(&[p]).expect_err("huge").to_string();
        assert!(e.contains("cells"), "{e}");
    }

    #[test]
    fn merge_names_missing_duplicated_and_foreign_partials() {
        let (a, b) = (
            partial(Shard { index: 0, count: 2 }),
            partial(Shard { index: 1, count: 2 }),
        );
        let e = merge(std::slice::from_ref(&a))
            .expect_err("half")
            .to_string();
        assert!(
            e.starts_with("10 missing cells: a on train episode 1, "),
            "{e}"
        );
        let e = merge(&[a.clone(), b.clone(), b.clone()])
            .expect_err("twice")
            .to_string();
        assert!(e.contains("10 duplicated cells"), "{e}");
        let mut other = b.clone();
        other.run.seed = 4;
        let e = merge(&[a.clone(), other]).expect_err("seed").to_string();
        assert!(e.contains("its seed differs"), "{e}");
        let mut other = b;
        other.run.config.push('x');
        let e = merge(&[a, other]).expect_err("config").to_string();
        assert!(e.contains("its config differs"), "{e}");
    }
}

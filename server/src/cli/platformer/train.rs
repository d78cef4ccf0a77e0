//! `sap train` on the Mario worlds: every network from one dataset.

use super::setup::{env_name, experiment};
use crate::args::World;
use crate::args::{Common, bar, data_path};
use crate::run::{RunRecord, create_out, git_revision, write_run};
use anyhow::{Context as _, Result, bail};
use sap_datasets::Dataset;
use sap_envs::nes::NesStep;
use sap_envs::platformer::PlatformerState;
use sap_models::platformer::data::NesSteps;
use sap_models::platformer::models::{Net, default_nets};
use sap_models::platformer::train::{train_models, train_models_in};
use serde_json::json;
use std::io::Write;
use std::path::Path;
use tracing::info;

/// The learning curves `sap train` writes as it goes: one JSON line per log point.
pub const CURVES: &str = "curves.jsonl";

pub fn train(common: &Common, data: &Path, nets: Option<Vec<String>>) -> Result<()> {
    let exp = experiment(&common.config)?;
    if !common.level.is_empty() {
        bail!("--level is not used by `sap train`: the data's header holds its level");
    }
    let path = data_path(data);
    let env = env_name(common.env);
    // Read before the output folder exists, so a bad --data leaves nothing behind.
    let dataset = if common.env == World::Nes {
        Stored::Nes(Dataset::read(&path, env)?)
    } else {
        Stored::Engine(Dataset::read(&path, env)?)
    };
    let header = match &dataset {
        Stored::Nes(d) => &d.header,
        Stored::Engine(d) => &d.header,
    };
    let nets = match nets {
        Some(names) => names
            .iter()
            .map(|n| Net::trained(n))
            .collect::<Result<Vec<_>, _>>()?,
        None => default_nets(header),
    };
    let out = create_out(&common.out)?;
    // One bar per network (two train at a time), and every log point as a
    // line of `curves.jsonl` as it comes, so a killed run keeps its curves.
    let bars = indicatif::MultiProgress::new();
    let mut shown: Vec<(String, indicatif::ProgressBar)> = vec![];
    let curves_path = out.join(CURVES);
    let mut curves = std::fs::File::create(&curves_path)
        .with_context(|| format!("{}: cannot write", curves_path.display()))?;
    let started = std::time::Instant::now();
    let mut warned = false;
    let mut progress = |net: Net, i: usize, total: usize, loss: f32| {
        let net = net.name();
        let line = json!({
            "net": net,
            "iteration": i,
            "total": total,
            "loss": loss,
            "seconds": started.elapsed().as_secs_f64(),
        });
        if let Err(e) = writeln!(curves, "{line}")
            && !std::mem::replace(&mut warned, true)
        {
            tracing::warn!(path = %curves_path.display(), "learning curves not written: {e}");
        }
        let pb = match shown.iter().position(|(n, _)| n == net) {
            Some(k) => &shown[k].1,
            None => {
                shown.push((net.to_string(), bars.add(bar(total as u64, net))));
                &shown[shown.len() - 1].1
            }
        };
        pb.set_position(i as u64);
        if i == total {
            pb.finish_and_clear();
            info!(net, loss, "trained");
        }
    };
    let models = match &dataset {
        Stored::Nes(d) => train_models_in(&exp, &NesSteps, d, &nets, common.seed, &mut progress),
        Stored::Engine(d) => train_models(&exp, d, &nets, common.seed, &mut progress),
    }
    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    models.save(&out).map_err(anyhow::Error::msg)?;
    let mut metrics = serde_json::Map::new();
    for (net, t) in models.iter() {
        let mut r = t.report().clone();
        // The ensemble's report is one per member.
        let each = match r.as_array_mut() {
            Some(members) => members.iter_mut().collect(),
            None => vec![&mut r],
        };
        for m in each {
            if let Some(o) = m.as_object_mut() {
                o.remove("curve");
            }
        }
        info!(net = net.name(), report = %r, "trained");
        metrics.insert(net.name().into(), r);
    }
    write_run(
        &out,
        &RunRecord {
            command: "train",
            env,
            seed: common.seed,
            git_revision: git_revision(),
            config: &exp,
            metrics: serde_json::Value::Object(metrics),
        },
    )
}

/// Exploration data of either Mario backend.
enum Stored {
    Engine(Dataset<PlatformerState>),
    Nes(Dataset<NesStep>),
}

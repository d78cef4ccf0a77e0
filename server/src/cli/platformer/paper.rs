//! The paper's figures and tables on the platformer: `sap reconstruct`, `sap reproduce`, `sap objects`.

use super::collect::collect;
use super::eval::{eval, eval_levels};
use super::setup::experiment;
use super::train::train;
use crate::args::Common;
use crate::args::{CollectPolicy, World};
use crate::run::create_out;
use anyhow::{Context as _, Result, bail};
use sap_models::platformer as plat;
use sap_models::platformer::models::{Models, Net};
use sap_models::weights::WeightSource;
use serde_json::json;
use std::path::{Path, PathBuf};
use tracing::info;

/// Frames shown per level by `sap reconstruct`, and frames its errors average over.
const SHOWN: usize = 6;
const MEASURED: usize = 400;

/// DARLA's autoencoders on exploration frames of each level: writes
/// `reconstructions.png` (per level a row: each shown frame, its DAE and its
/// VAE reconstruction) and `reconstructions.json` (mean squared pixel error
/// of each autoencoder per level).
pub fn reconstruct(common: &Common, models_dir: &Path) -> Result<()> {
    use sap_models::platformer::darla::{FrozenDarla, PIXELS};
    use sap_models::platformer::data::{WHOLE, WHOLE_DIM, clone_data};
    let mut exp = experiment(&common.config)?;
    let models = Models::load(&WeightSource::Dir(models_dir.to_path_buf()), plat::ENV)
        .map_err(anyhow::Error::msg)?;
    let darla = models
        .darla()
        .ok_or_else(|| anyhow::anyhow!("{}: no `darla` checkpoint", models_dir.display()))?;
    let net = FrozenDarla::new(&darla.params).map_err(anyhow::Error::msg)?;
    let levels = eval_levels(&common.level)?;
    let out = create_out(&common.out)?;
    exp.explore.trajectories = 8;
    let scale = 3u32;
    let side = WHOLE as u32 * scale;
    let mut sheet = image::GrayImage::new(side * 3 * SHOWN as u32, side * levels.len() as u32);
    let mut errors = serde_json::Map::new();
    for (row, level) in levels.iter().enumerate() {
        let name = level.name.clone();
        let data = plat::collect::collect_data(&exp, level.clone(), common.seed, &mut |_| {})
            .map_err(anyhow::Error::msg)?;
        let env = plat::collect::dataset_world(&data).map_err(anyhow::Error::msg)?;
        let views = clone_data(&env, &data.trajectories, MEASURED, common.seed).views;
        let frames: Vec<f32> = views
            .chunks(WHOLE_DIM)
            .flat_map(|v| {
                v[WHOLE_DIM - PIXELS..]
                    .iter()
                    .map(|&b| f32::from(b) / 255.0)
            })
            .collect();
        let [dae, vae] = net
            .reconstruct_frames(&frames)
            .map_err(anyhow::Error::msg)?;
        let mse = |r: &[f32]| {
            r.iter()
                .zip(&frames)
                .map(|(a, b)| f64::from(a - b).powi(2))
                .sum::<f64>()
                / frames.len().max(1) as f64
        };
        errors.insert(
            name,
            json!({"frames": frames.len() / PIXELS, "dae_pixel_mse": mse(&dae), "vae_pixel_mse": mse(&vae)}),
        );
        let n = frames.len() / PIXELS;
        for k in 0..SHOWN.min(n) {
            // Evenly through the drawn frames.
            let f = k * n / SHOWN;
            for (col, img) in [&frames, &dae, &vae].into_iter().enumerate() {
                let pixels = &img[f * PIXELS..(f + 1) * PIXELS];
                let x0 = (k * 3 + col) as u32 * side;
                for (i, &v) in pixels.iter().enumerate() {
                    let g = image::Luma([(v.clamp(0.0, 1.0) * 255.0).round() as u8]);
                    let (x, y) = ((i % WHOLE) as u32 * scale, (i / WHOLE) as u32 * scale);
                    for dy in 0..scale {
                        for dx in 0..scale {
                            sheet.put_pixel(x0 + x + dx, row as u32 * side + y + dy, g);
                        }
                    }
                }
            }
        }
    }
    let png = out.join("reconstructions.png");
    sheet
        .save(&png)
        .with_context(|| format!("{}: cannot write", png.display()))?;
    let text = serde_json::to_string_pretty(&errors)? + "\n";
    std::fs::write(out.join("reconstructions.json"), text)
        .with_context(|| format!("{}: cannot write reconstructions.json", out.display()))?;
    info!(out = %out.display(), "reconstructed");
    Ok(())
}

/// The training level and the unseen ones of `sap reproduce` (VGLC Processed names).
pub const REPRODUCE_TRAIN: &str = "mario-1-1";
pub const REPRODUCE_TEST: [&str; 5] = [
    "mario-2-1",
    "mario-3-1",
    "mario-4-1",
    "mario-5-1",
    "mario-6-1",
];
/// The planning-horizon ablation: its methods and levels (the paper's table).
pub const HORIZON_METHODS: [&str; 6] = ["sap-h8", "sap", "sap-h12", "mbhp-h8", "mbhp", "mbhp-h12"];
pub const HORIZON_LEVELS: [&str; 2] = ["mario-1-1", "mario-2-1"];

pub fn reproduce(
    common: &Common,
    levels_dir: Option<&Path>,
    episodes: Option<usize>,
) -> Result<()> {
    if common.env != World::Platformer {
        bail!("`sap reproduce` runs the platformer experiment; use --env platformer");
    }
    if !common.level.is_empty() {
        bail!("--level is not used by `sap reproduce`: its levels are fixed (see the README)");
    }
    // A name is read from the shipped copies (see `args::read_level`).
    let file = |n: &str| match levels_dir {
        Some(dir) => dir.join("vglc/Processed").join(format!("{n}.txt")),
        None => PathBuf::from(n),
    };
    if let Some(dir) = levels_dir {
        for n in std::iter::once(REPRODUCE_TRAIN).chain(REPRODUCE_TEST) {
            if !file(n).is_file() {
                bail!(
                    "{}: not found in --levels {}",
                    file(n).display(),
                    dir.display()
                );
            }
        }
    }
    let out = create_out(&common.out)?;
    let step = |dir: &str, level: Vec<PathBuf>| Common {
        env: common.env,
        config: common.config.clone(),
        seed: common.seed,
        out: out.join(dir),
        level,
        rom: None,
    };
    info!("collecting on {REPRODUCE_TRAIN}");
    collect(
        &step("data", vec![file(REPRODUCE_TRAIN)]),
        CollectPolicy::Explore,
        None,
    )?;
    info!("training");
    train(&step("models", vec![]), &out.join("data"), None)?;
    let models = [out.join("models")];
    let all: Vec<PathBuf> = std::iter::once(REPRODUCE_TRAIN)
        .chain(REPRODUCE_TEST)
        .map(file)
        .collect();
    info!("evaluating");
    eval(&step("eval", all), &models, None, episodes, None)?;
    info!("planning horizons");
    eval(
        &step("horizons", HORIZON_LEVELS.map(file).to_vec()),
        &models,
        Some(HORIZON_METHODS.map(String::from).to_vec()),
        episodes,
        None,
    )?;
    let grids = object_grids(&WeightSource::Dir(out.join("models")), "sap")?;
    std::fs::write(
        out.join("objects.json"),
        serde_json::to_string_pretty(&grids)? + "\n",
    )
    .with_context(|| format!("{}: cannot write objects.json", out.display()))?;
    info!(out = %out.display(), "reproduced");
    Ok(())
}

/// Prints the object grids of a trained scorer as one JSON object: per
/// object, the scores `[action][position]` (positions as
/// `sap_models::platformer::visual::AROUND`) and the lowest position of "right".
pub fn objects(models_dir: Option<&Path>, net: &str) -> Result<()> {
    let dir = WeightSource::or_shipped(models_dir, plat::ENV);
    println!(
        "{}",
        serde_json::to_string_pretty(&object_grids(&dir, net)?)?
    );
    Ok(())
}

fn object_grids(dir: &WeightSource, net: &str) -> Result<serde_json::Value> {
    use sap_models::platformer::visual::{AROUND, Object, ObjectGrid};
    let models = Models::load(dir, plat::ENV).map_err(anyhow::Error::msg)?;
    let params = match net.parse() {
        Ok(n @ (Net::Sap | Net::SapNospatial)) => models.score(n),
        _ => bail!("--net {net}: expected sap or sap-nospatial"),
    }
    .map(|c| &c.params)
    .ok_or_else(|| anyhow::anyhow!("{}: no `{net}` checkpoint", dir.label()))?;
    let mut out = serde_json::Map::new();
    for o in Object::ALL {
        let g = ObjectGrid::new(params, o).map_err(anyhow::Error::msg)?;
        let right = 1;
        out.insert(
            o.name().into(),
            json!({
                "scores": g.scores,
                "lowest_right": AROUND[g.lowest(right)],
                "agent_left_is_lowest_right": g.lowest(right) == 3,
            }),
        );
    }
    Ok(json!({
        "positions": AROUND,
        "actions": sap_envs::platformer::ACTION_NAMES,
        "objects": out,
    }))
}

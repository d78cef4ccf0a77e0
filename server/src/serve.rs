//! `sap serve`: the explorer on the shipped weights or a run's, every world
//! it can load, until SIGTERM or Ctrl-C.

use anyhow::{Context, Result, bail};
use sap_models::weights::WeightSource;
use std::path::Path;

/// Loads the worlds and runs the explorer until SIGTERM or Ctrl-C.
/// `data` keeps uploads, `runs` holds the evaluation reports the page shows;
/// `models`: the platformer's networks' folders, then the gridworld's and
/// the reacher's.
pub fn serve(
    (addr, allow_hosts): (&str, &[String]),
    (data, runs): (&Path, &Path),
    models: &[std::path::PathBuf],
    [grid_models, reacher_models]: [Option<&Path>; 2],
    nes: (Option<&Path>, Option<&Path>),
) -> Result<()> {
    use crate::explorer::{
        Explorer, gridworld::GridworldView, platformer::PlatformerView, reacher::ReacherView,
        store::Store, world::Limits,
    };
    let limits = Limits::default();
    let store = |world: &str| {
        Store::open(data, world)
            .map(|s| s.with_quota(limits.uploads))
            .with_context(|| format!("cannot use {} for uploads", data.display()))
    };
    let sources: Vec<WeightSource> = match models {
        [] => vec![WeightSource::Shipped(sap_models::platformer::ENV)],
        dirs => dirs.iter().map(|d| WeightSource::Dir(d.clone())).collect(),
    };
    let nets =
        sap_models::platformer::experiment::Models::load_all(&sources, sap_models::platformer::ENV)
            .unwrap_or_else(|e| {
                tracing::warn!("no platformer networks ({e}); serving the methods that need none");
                Default::default()
            });
    let platformer =
        PlatformerView::new(nets, Some(store("platformer")?)).map_err(anyhow::Error::msg)?;
    let source = WeightSource::or_shipped(grid_models, sap_models::gridworld::ENV);
    let scorers = sap_models::gridworld::Models::load(&source, &Default::default(), false)
        .unwrap_or_else(|e| {
            tracing::warn!("no gridworld scorers ({e:#}); serving the methods that need none");
            Default::default()
        });
    let gridworld =
        GridworldView::new(scorers, Some(store("gridworld")?)).map_err(anyhow::Error::msg)?;
    let source = WeightSource::or_shipped(reacher_models, sap_models::reacher::ENV);
    let nets =
        sap_models::reacher::ReacherNets::load(&source, &Default::default()).unwrap_or_else(|e| {
            tracing::warn!("no reacher networks ({e:#}); serving the methods that need none");
            Default::default()
        });
    let reacher = ReacherView::new(nets, Some(store("reacher")?)).map_err(anyhow::Error::msg)?;
    let mut worlds: Vec<std::sync::Arc<dyn crate::explorer::world::WorldView>> = vec![
        std::sync::Arc::new(platformer),
        std::sync::Arc::new(gridworld),
        std::sync::Arc::new(reacher),
    ];
    if let Some(view) = nes_view(nes)? {
        worlds.push(std::sync::Arc::new(view));
    }
    let explorer = Explorer::new(worlds, limits).with_runs(runs.to_path_buf());
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?
        .block_on(async {
            let listener = tokio::net::TcpListener::bind(addr)
                .await
                .with_context(|| format!("cannot listen on {addr}"))?;
            crate::explorer::serve(listener, allow_hosts, explorer, std::future::pending()).await
        })
}

/// The real game's view when a ROM is given (flag or $SAP_SMB_ROM): a ROM or
/// networks that were asked for and cannot be used stop the server.
fn nes_view(
    (rom, models): (Option<&Path>, Option<&Path>),
) -> Result<Option<crate::explorer::nes::NesView>> {
    use sap_envs::nes::{NesError, Rom, rom_path};
    let path = match rom_path(rom) {
        Ok(p) => p,
        Err(NesError::NoRom) if models.is_none() => {
            tracing::info!(
                "no Super Mario Bros ROM (--rom or $SAP_SMB_ROM): not serving the real game"
            );
            return Ok(None);
        }
        Err(e) => bail!("--nes-models needs the real game: {e}"),
    };
    let rom = Rom::read(&path)?;
    let nets = match models {
        Some(dir) => {
            let source = WeightSource::Dir(dir.to_path_buf());
            sap_models::platformer::experiment::Models::load(
                &source,
                sap_models::platformer::NES_ENV,
            )
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("cannot load the NES networks in {}", dir.display()))?
        }
        None => Default::default(),
    };
    let view = crate::explorer::nes::NesView::new(nets, rom).map_err(anyhow::Error::msg)?;
    Ok(Some(view))
}

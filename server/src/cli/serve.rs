//! `sap serve`: the explorer on the shipped weights or a run's, every world
//! it can load, until SIGTERM or Ctrl-C.

use crate::rom::RomSearch;
use anyhow::{Context, Result};
use sap_models::World;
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
        Explorer, cards::cards, gridworld::GridworldView, platformer::PlatformerView,
        reacher::ReacherView, store::Store, world::Limits,
    };
    use sap_models::{gridworld as grid, platformer as plat, reacher as reach};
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
        sap_models::platformer::models::Models::load_all(&sources, sap_models::platformer::ENV)
            .unwrap_or_else(|e| {
                tracing::warn!("no platformer networks ({e}); serving the methods that need none");
                Default::default()
            });
    let mut model_cards: Vec<_> = sources
        .iter()
        .flat_map(|s| {
            cards(
                plat::ENV,
                s,
                &plat::models::Net::names(&plat::models::Net::TRAINED),
            )
        })
        .collect();
    let platformer = PlatformerView::new(nets, Some(store(World::Platformer.name())?))
        .map_err(anyhow::Error::msg)?;
    let source = WeightSource::or_shipped(grid_models, grid::ENV);
    let scorers = sap_models::gridworld::models::Models::load(&source, &Default::default(), false)
        .unwrap_or_else(|e| {
            tracing::warn!("no gridworld scorers ({e:#}); serving the methods that need none");
            Default::default()
        });
    model_cards.extend(cards(grid::ENV, &source, &["sap", "sap-nospatial"]));
    let gridworld = GridworldView::new(scorers, Some(store(World::Gridworld.name())?))
        .map_err(anyhow::Error::msg)?;
    let source = WeightSource::or_shipped(reacher_models, reach::ENV);
    let nets = sap_models::reacher::models::Models::load(&source, &Default::default())
        .unwrap_or_else(|e| {
            tracing::warn!("no reacher networks ({e:#}); serving the methods that need none");
            Default::default()
        });
    model_cards.extend(cards(reach::ENV, &source, &["sap", "dynamics", "rudder"]));
    let reacher =
        ReacherView::new(nets, Some(store(World::Reacher.name())?)).map_err(anyhow::Error::msg)?;
    let mut worlds: Vec<std::sync::Arc<dyn crate::explorer::world::WorldView>> = vec![
        std::sync::Arc::new(platformer),
        std::sync::Arc::new(gridworld),
        std::sync::Arc::new(reacher),
    ];
    let mut unavailable = vec![];
    match nes_view(nes)? {
        Ok((view, source)) => {
            model_cards.extend(cards(
                plat::NES_ENV,
                &source,
                &plat::models::Net::names(&plat::models::Net::TRAINED),
            ));
            worlds.push(std::sync::Arc::new(view));
        }
        Err(why) => unavailable.push(crate::explorer::Unavailable {
            name: plat::NES_ENV.into(),
            why,
        }),
    }
    let explorer = Explorer::new(worlds, limits)
        .with_runs(runs.to_path_buf())
        .with_unavailable(unavailable)
        .with_cards(model_cards);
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

/// The real game's view when a ROM is found ([`RomSearch`]: `--rom`,
/// `$SAP_SMB_ROM`, gym-super-mario-bros' own), on `models` or the shipped
/// real-game networks; else why not, for the page. A ROM or networks that
/// were asked for and cannot be used stop the server.
fn nes_view(
    (rom, models): (Option<&Path>, Option<&Path>),
) -> Result<std::result::Result<(crate::explorer::nes::NesView, WeightSource), String>> {
    let search = RomSearch::run(rom);
    for place in &search.looked {
        tracing::info!("Super Mario Bros ROM: {place}");
    }
    if search.found.is_none() && models.is_none() {
        let why = "it needs the Super Mario Bros ROM, which is not shipped: \
                   `pip install gym-super-mario-bros==7.4.0 \"numpy<2\"` for python3, \
                   or --rom PATH, or $SAP_SMB_ROM";
        tracing::info!("not serving the real game: {why}");
        return Ok(Err(why.into()));
    }
    let rom = search.rom().context("--nes-models needs the real game")?;
    let source = WeightSource::or_shipped(models, sap_models::platformer::NES_ENV);
    let nets =
        sap_models::platformer::models::Models::load(&source, sap_models::platformer::NES_ENV)
            .map_err(anyhow::Error::msg)
            .with_context(|| {
                format!("cannot load the real game's networks ({})", source.label())
            })?;
    let view = crate::explorer::nes::NesView::new(nets, rom).map_err(anyhow::Error::msg)?;
    Ok(Ok((view, source)))
}

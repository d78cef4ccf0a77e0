//! The HTTP API: one handler per route, the OpenAPI document, the static
//! page, and [`router`], which assembles the whole service.

use super::app::Explorer;
use super::error::{ApiError, ErrorBody, LayoutProblem};
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::guard;
use super::reports::{self as report_files, ReportInfo};
use super::world::*;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Serialize;
use std::sync::Arc;
use utoipa::{OpenApi, ToSchema};

type State = axum::extract::State<Arc<Explorer>>;

#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    pub status: String,
    pub worlds: Vec<String>,
}

#[utoipa::path(get, path = "/healthz", responses((status = 200, body = Health)))]
async fn healthz(state: State) -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        worlds: state.worlds.iter().map(|w| w.info().name).collect(),
    })
}

/// Every world with its actions, methods, score models and objects.
#[utoipa::path(get, path = "/api/worlds", responses((status = 200, body = Vec<WorldInfo>)))]
async fn worlds(state: State) -> Json<Vec<WorldInfo>> {
    Json(state.worlds.iter().map(|w| w.info()).collect())
}

/// Worlds this server knows but cannot serve here, each with what would enable it.
#[utoipa::path(get, path = "/api/worlds/unavailable",
    responses((status = 200, body = Vec<super::app::Unavailable>)))]
async fn unavailable(state: State) -> Json<Vec<super::app::Unavailable>> {
    Json(state.unavailable.clone())
}

#[derive(Debug, Serialize, ToSchema)]
pub struct ModelInfo {
    pub world: String,
    pub name: String,
    /// `scorer` (heatmaps, object grids), `method` (rollouts) or `network`
    /// (every loaded checkpoint, dynamics models included).
    pub kind: String,
    /// For scorers and networks: what it was trained on and how it fit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub card: Option<super::cards::ModelCard>,
}

/// The loaded score networks, the rollout methods they make possible, and
/// every loaded network with its model card.
#[utoipa::path(get, path = "/api/models", responses((status = 200, body = Vec<ModelInfo>)))]
async fn models(state: State) -> Json<Vec<ModelInfo>> {
    let card = |world: &str, name: &str| {
        state
            .cards
            .iter()
            .find(|c| c.world == world && c.network == name)
            .cloned()
    };
    let mut out = vec![];
    for w in &state.worlds {
        let info = w.info();
        for (kind, names) in [("scorer", &info.models), ("method", &info.methods)] {
            out.extend(names.iter().map(|n| ModelInfo {
                world: info.name.clone(),
                name: n.clone(),
                kind: kind.into(),
                card: (kind == "scorer").then(|| card(&info.name, n)).flatten(),
            }));
        }
    }
    out.extend(state.cards.iter().map(|c| ModelInfo {
        world: c.world.clone(),
        name: c.network.clone(),
        kind: "network".into(),
        card: Some(c.clone()),
    }));
    Json(out)
}

#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct LevelsQuery {
    /// Only this world's levels (all worlds when absent).
    pub world: Option<String>,
}

#[utoipa::path(get, path = "/api/levels", params(LevelsQuery),
    responses((status = 200, body = Vec<LevelSummary>), (status = 404, body = ErrorBody)))]
async fn levels(
    state: State,
    ApiQuery(q): ApiQuery<LevelsQuery>,
) -> Result<Json<Vec<LevelSummary>>, ApiError> {
    Ok(Json(match q.world {
        Some(w) => state.world(&w)?.levels(),
        None => state.worlds.iter().flat_map(|w| w.levels()).collect(),
    }))
}

/// Parses a layout (any legend the level parser reads) and keeps it under a
/// server-made id; problems come back with their line and column (422).
#[utoipa::path(post, path = "/api/levels", request_body = UploadRequest,
    responses((status = 201, body = LevelSummary), (status = 422, body = ErrorBody),
        (status = 413, body = ErrorBody), (status = 507, body = ErrorBody)))]
async fn upload(
    state: State,
    ApiJson(req): ApiJson<UploadRequest>,
) -> Result<impl IntoResponse, ApiError> {
    let world = state.world(&req.world)?;
    let s = state
        .queued(move |_| world.upload(&req.name, &req.text))
        .await?;
    Ok((StatusCode::CREATED, Json(s)))
}

#[utoipa::path(get, path = "/api/levels/{id}", params(("id" = String, Path), WorldQuery),
    responses((status = 200, body = LevelDetail), (status = 404, body = ErrorBody)))]
async fn level(
    state: State,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<WorldQuery>,
) -> Result<Json<LevelDetail>, ApiError> {
    Ok(Json(state.world(&q.world)?.level(&id)?))
}

/// Deletes an uploaded level (its stored text too); shipped levels stay (403).
#[utoipa::path(delete, path = "/api/levels/{id}", params(("id" = String, Path), WorldQuery),
    responses((status = 204, description = "Deleted"), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody)))]
async fn delete_level(
    state: State,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<WorldQuery>,
) -> Result<StatusCode, ApiError> {
    let world = state.world(&q.world)?;
    state.queued(move |_| world.delete(&id)).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// The whole level drawn, everything where it starts.
#[utoipa::path(get, path = "/api/levels/{id}/png", params(("id" = String, Path), WorldQuery),
    responses((status = 200, content_type = "image/png", body = Vec<u8>),
        (status = 404, body = ErrorBody)))]
async fn level_png(
    state: State,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<WorldQuery>,
) -> Result<Response, ApiError> {
    let world = state.world(&q.world)?;
    let png = state.queued(move |_| world.level_png(&id)).await?;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}

/// The world's hidden rewards beside a scorer's learned ones (the gridworld).
#[utoipa::path(get, path = "/api/scores/truth", params(TruthQuery),
    responses((status = 200, body = Truth), (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn truth(state: State, ApiQuery(q): ApiQuery<TruthQuery>) -> Result<Json<Truth>, ApiError> {
    let world = state.world(&q.world)?;
    Ok(Json(
        state
            .queued(move |_| world.truth(&q.level, &q.model))
            .await?,
    ))
}

/// A kept rollout step's screen as the world drew it: every creature where
/// it was at that step (the level picture has them where they start).
#[utoipa::path(get, path = "/api/rollouts/{id}/screens/{step}",
    params(("id" = String, Path), ("step" = usize, Path, maximum = 2147483647), ScreenQuery),
    responses((status = 200, content_type = "image/png", body = Vec<u8>),
        (status = 404, body = ErrorBody), (status = 422, body = ErrorBody)))]
async fn rollout_screen(
    state: State,
    ApiPath((id, step)): ApiPath<(String, usize)>,
    ApiQuery(q): ApiQuery<ScreenQuery>,
) -> Result<Response, ApiError> {
    let world = state.world(&q.world)?;
    let at = super::kept::StepRef { id, step };
    let png = state
        .queued(move |_| world.step_screen(&at, &q.level))
        .await?;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}

/// A voxel world's level as boxes (the reacher's table, blocks, goal and
/// start), for a 3D view such as `web/viser/`.
#[utoipa::path(get, path = "/api/levels/{id}/voxels", params(("id" = String, Path), WorldQuery),
    responses((status = 200, body = VoxelScene), (status = 404, body = ErrorBody)))]
async fn level_voxels(
    state: State,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<WorldQuery>,
) -> Result<Json<VoxelScene>, ApiError> {
    Ok(Json(state.world(&q.world)?.voxels(&id)?))
}

/// One-step scores of every action with the agent at every pixel of a frame
/// (a level's, or a kept rollout step's: `rollout`), as floats or packed (`encoding`).
#[utoipa::path(post, path = "/api/scores/heatmap", request_body = FrameRequest,
    responses((status = 200, body = ScoreMap), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn heatmap(
    state: State,
    ApiJson(req): ApiJson<FrameRequest>,
) -> Result<Json<ScoreMap>, ApiError> {
    let world = state.world(&req.world)?;
    let encoding = req.encoding;
    let map = state.queued(move |_| world.score_map(&req)).await?;
    Ok(Json(map.encoded(encoding)))
}

/// The paper's greedy-action map (Fig. 3c): the best one-step action at every pixel.
#[utoipa::path(post, path = "/api/scores/greedy", request_body = FrameRequest,
    responses((status = 200, body = ScoreMap), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn greedy(
    state: State,
    ApiJson(req): ApiJson<FrameRequest>,
) -> Result<Json<ScoreMap>, ApiError> {
    let world = state.world(&req.world)?;
    let mut map = state.queued(move |_| world.score_map(&req)).await?;
    map.scores = vec![];
    Ok(Json(map))
}

/// The greedy map with the death probe's labels: from each pixel, does
/// holding the map's action die within a few steps (our engine only).
#[utoipa::path(post, path = "/api/scores/deaths", request_body = DeathsRequest,
    responses((status = 200, body = Deaths), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn deaths(
    state: State,
    ApiJson(req): ApiJson<DeathsRequest>,
) -> Result<Json<Deaths>, ApiError> {
    let world = state.world(&req.frame.world)?;
    Ok(Json(state.queued(move |_| world.deaths(&req)).await?))
}

/// The agent placed at a pixel: its eight sub-region scores per action.
#[utoipa::path(post, path = "/api/scores/regions", request_body = RegionsRequest,
    responses((status = 200, body = RegionScores), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
async fn regions(
    state: State,
    ApiJson(req): ApiJson<RegionsRequest>,
) -> Result<Json<RegionScores>, ApiError> {
    let world = state.world(&req.frame.world)?;
    Ok(Json(state.queued(move |_| world.regions(&req)).await?))
}

/// The agent in the 8 positions around an object, scored per action (the appendix figure).
#[utoipa::path(get, path = "/api/scores/object-grid", params(ObjectGridQuery),
    responses((status = 200, body = ObjectGrid), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
async fn object_grid(
    state: State,
    ApiQuery(q): ApiQuery<ObjectGridQuery>,
) -> Result<Json<ObjectGrid>, ApiError> {
    let world = state.world(&q.world)?;
    Ok(Json(
        state
            .queued(move |_| world.object_grid(&q.object, &q.model))
            .await?,
    ))
}

/// A seeded episode of a method in a level, with each decision's candidates;
/// its states are kept under the answer's `id` (the newest few rollouts'),
/// so a score request can name any of its steps.
#[utoipa::path(post, path = "/api/rollouts", request_body = RolloutRequest,
    responses((status = 200, body = RolloutBody), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn rollouts(
    state: State,
    ApiJson(req): ApiJson<RolloutRequest>,
) -> Result<Json<RolloutBody>, ApiError> {
    let world = state.world(&req.world)?;
    let limits = state.limits.clone();
    let rollout = state
        .heavy(move |stop| world.rollout(&req, &limits, stop))
        .await?;
    Ok(Json(RolloutBody { rollout }))
}

/// The evaluation reports (`report.json`) under the run folder `sap serve --runs` names.
#[utoipa::path(get, path = "/api/reports", responses((status = 200, body = Vec<ReportInfo>)))]
async fn reports(state: State) -> Json<Vec<ReportInfo>> {
    Json(
        state
            .runs
            .as_deref()
            .map(report_files::list)
            .unwrap_or_default(),
    )
}

#[derive(Debug, serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ReportQuery {
    /// A listed report's `path`.
    pub path: String,
}

/// One report: per method, level and split its mean and 95% interval.
#[utoipa::path(get, path = "/api/reports/report", params(ReportQuery),
    responses((status = 200, body = Object), (status = 404, body = ErrorBody),
        (status = 422, body = ErrorBody)))]
async fn report(
    state: State,
    ApiQuery(q): ApiQuery<ReportQuery>,
) -> Result<Json<sap_models::eval::Report>, ApiError> {
    let root = state
        .runs
        .clone()
        .ok_or_else(|| ApiError::not_found("this server was started without a run folder"))?;
    Ok(Json(
        state
            .queued(move |_| report_files::read(&root, &q.path))
            .await?,
    ))
}

/// The server's limits, and what it keeps in memory that no setting changes.
#[derive(Debug, Serialize, ToSchema)]
pub struct LimitsAnswer {
    #[serde(flatten)]
    pub limits: Limits,
    /// Level pictures kept in memory per world, bytes (the least recently
    /// asked for are dropped first, and drawn again when asked for).
    pub picture_cache_bytes_per_world: usize,
    /// Request heads, bytes (431 past it), and request targets (414 past it).
    pub max_head_bytes: usize,
    pub max_target_bytes: usize,
}

#[utoipa::path(get, path = "/api/limits", responses((status = 200, body = LimitsAnswer)))]
async fn limits(state: State) -> Json<LimitsAnswer> {
    Json(LimitsAnswer {
        limits: state.limits.clone(),
        picture_cache_bytes_per_world: super::catalog::PICTURE_CACHE_BYTES,
        max_head_bytes: super::conn::MAX_HEAD_BYTES,
        max_target_bytes: super::conn::MAX_TARGET_BYTES,
    })
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "SAP Explorer",
        description = "Learned scores, greedy maps, object grids and MPC rollouts of SAP."
    ),
    paths(
        healthz,
        worlds,
        unavailable,
        models,
        levels,
        upload,
        level,
        delete_level,
        level_png,
        level_voxels,
        heatmap,
        greedy,
        deaths,
        regions,
        object_grid,
        rollouts,
        rollout_screen,
        truth,
        reports,
        report,
        limits
    ),
    components(schemas(ErrorBody, LayoutProblem))
)]
struct ApiDoc;

/// The document: each operation's own answers, and the errors every
/// operation can give (a bad path or query, an unknown `Host`, a busy
/// server; a missing world or level where one is named) and every body can
/// (too large, not JSON, invalid); links from an upload to its level. A
/// flattened request (`RegionsRequest`, `DeathsRequest`) is written as the one closed object it
/// is, not as two that exclude each other.
pub fn openapi_doc() -> serde_json::Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).unwrap_or_default();
    let error = |what: &str| {
        serde_json::json!({"description": what, "content": {"application/json":
            {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}})
    };
    let paths = doc["paths"]
        .as_object_mut()
        .into_iter()
        .flat_map(|p| p.values_mut());
    for op in paths.flat_map(|item| {
        item.as_object_mut()
            .into_iter()
            .flat_map(|i| i.values_mut())
    }) {
        let body = op.get("requestBody").is_some();
        let named = body || op.get("parameters").is_some();
        let Some(responses) = op["responses"].as_object_mut() else {
            continue;
        };
        let mut add = |status: &str, what: &str| {
            responses.entry(status).or_insert_with(|| error(what));
        };
        add("400", "A malformed path, query or body");
        add("421", "A `Host` this server does not answer as");
        add("500", "A failure inside the server");
        add(
            "503",
            "Every worker busy, the request's deadline passed, or shutting down",
        );
        if named {
            add("404", "No such world, level or loaded network");
        }
        if body {
            add("413", "A body over `max_body_bytes`");
            add("415", "A body that is not `application/json`");
            add("422", "A well-formed body with an invalid value");
        }
    }
    // An upload's answer names the level, for a client (or a stateful
    // tester) to read, draw and explore next.
    let link = |op: &str| {
        serde_json::json!({"operationId": op, "parameters":
            {"path.id": "$response.body#/id", "query.world": "$response.body#/world"}})
    };
    doc["paths"]["/api/levels"]["post"]["responses"]["201"]["links"] = serde_json::json!({
        "level": link("level"), "picture": link("level_png"), "voxels": link("level_voxels")});
    let named = doc["components"]["schemas"].clone();
    let schemas = doc["components"]["schemas"].as_object_mut();
    for schema in schemas.into_iter().flat_map(|s| s.values_mut()) {
        let Some(parts) = schema.get("allOf").and_then(|a| a.as_array()).cloned() else {
            continue;
        };
        let (mut properties, mut required) = (serde_json::Map::new(), vec![]);
        for part in &parts {
            let part = match part["$ref"].as_str() {
                Some(r) => &named[r.rsplit('/').next().unwrap_or("")],
                None => part,
            };
            properties.extend(part["properties"].as_object().cloned().unwrap_or_default());
            required.extend(part["required"].as_array().cloned().unwrap_or_default());
        }
        let description = schema.get("description").cloned();
        *schema = serde_json::json!({"type": "object", "properties": properties,
            "required": required, "additionalProperties": false});
        if let Some(d) = description {
            schema["description"] = d;
        }
    }
    doc
}

async fn openapi() -> Response {
    Json(openapi_doc()).into_response()
}

async fn not_found() -> ApiError {
    ApiError::not_found("no such route")
}

async fn method_not_allowed() -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        "this route does not take that method",
    )
}

fn panic_response(_: Box<dyn std::any::Any + Send + 'static>) -> Response {
    ApiError::internal("the request failed inside the server").into_response()
}

/// The static page (no build step), compiled in so the binary serves it
/// from anywhere: the HTML, its style and its ES modules (`web/js/`).
pub const PAGE: [(&str, &str, &str); 15] = [
    (
        "/",
        "text/html; charset=utf-8",
        include_str!("../../../web/index.html"),
    ),
    (
        "/style.css",
        "text/css; charset=utf-8",
        include_str!("../../../web/style.css"),
    ),
    ("/js/main.js", JS, include_str!("../../../web/js/main.js")),
    ("/js/state.js", JS, include_str!("../../../web/js/state.js")),
    ("/js/api.js", JS, include_str!("../../../web/js/api.js")),
    ("/js/hash.js", JS, include_str!("../../../web/js/hash.js")),
    (
        "/js/scores.js",
        JS,
        include_str!("../../../web/js/scores.js"),
    ),
    ("/js/draw.js", JS, include_str!("../../../web/js/draw.js")),
    (
        "/js/pointer.js",
        JS,
        include_str!("../../../web/js/pointer.js"),
    ),
    (
        "/js/rollout.js",
        JS,
        include_str!("../../../web/js/rollout.js"),
    ),
    ("/js/plot.js", JS, include_str!("../../../web/js/plot.js")),
    (
        "/js/panels.js",
        JS,
        include_str!("../../../web/js/panels.js"),
    ),
    (
        "/js/reports.js",
        JS,
        include_str!("../../../web/js/reports.js"),
    ),
    (
        "/js/uploads.js",
        JS,
        include_str!("../../../web/js/uploads.js"),
    ),
    (
        "/js/export.js",
        JS,
        include_str!("../../../web/js/export.js"),
    ),
];

const JS: &str = "text/javascript; charset=utf-8";

/// The whole service.
pub fn router(explorer: Arc<Explorer>) -> Router {
    let body_limit = explorer.limits.max_body_bytes;
    let mut r = Router::new()
        .route("/healthz", get(healthz))
        .route("/api/openapi.json", get(openapi))
        .route("/api/worlds", get(worlds))
        .route("/api/worlds/unavailable", get(unavailable))
        .route("/api/models", get(models))
        .route("/api/limits", get(limits))
        .route("/api/levels", get(levels).post(upload))
        .route("/api/levels/{id}", get(level).delete(delete_level))
        .route("/api/levels/{id}/png", get(level_png))
        .route("/api/levels/{id}/voxels", get(level_voxels))
        .route("/api/scores/heatmap", post(heatmap))
        .route("/api/scores/greedy", post(greedy))
        .route("/api/scores/deaths", post(deaths))
        .route("/api/scores/regions", post(regions))
        .route("/api/scores/object-grid", get(object_grid))
        .route("/api/rollouts", post(rollouts))
        .route("/api/rollouts/{id}/screens/{step}", get(rollout_screen))
        .route("/api/scores/truth", get(truth))
        .route("/api/reports", get(reports))
        .route("/api/reports/report", get(report));
    for (path, mime, body) in PAGE {
        r = r.route(
            path,
            get(move || async move { ([(header::CONTENT_TYPE, mime)], body) }),
        );
    }
    r.fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::extract::DefaultBodyLimit::max(body_limit))
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(
            panic_response,
        ))
        .layer(axum::middleware::from_fn_with_state(
            explorer.clone(),
            guard::guard,
        ))
        .with_state(explorer)
}

//! The explorer's JSON API through its `Router` (no socket): every endpoint,
//! every error code, uploads that survive a restart, and load shedding.

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use http_body_util::BodyExt as _;
use sap_models::platformer::models::{FORMAT, FORMAT_VERSION, Models, Net, NetCheckpoint, Trained};
use sap_models::platformer::net::{ScoreCnnConfig, ScoreCnnParams};
use sap_server::explorer::gridworld::GridworldView;
use sap_server::explorer::platformer::PlatformerView;
use sap_server::explorer::reacher::ReacherView;
use sap_server::explorer::store::Store;
use sap_server::explorer::world::Limits;
use sap_server::explorer::{Explorer, router};
use serde_json::{Value, json};
use std::path::Path;
use std::sync::Arc;
use tower::ServiceExt as _;

/// A scorer with seeded random weights: the API's job is to serve what the
/// model says, whatever it learned.
pub fn models() -> Models {
    let sap = NetCheckpoint {
        format: FORMAT.into(),
        version: FORMAT_VERSION,
        net: "sap".into(),
        env: "platformer".into(),
        level: "train".into(),
        seed: 0,
        train: json!({}),
        report: json!({}),
        params: ScoreCnnParams::init(&ScoreCnnConfig::default(), 3),
    };
    Models::default()
        .with(Net::Sap, Trained::Score(sap))
        .expect("a scorer")
}

/// Both worlds, as `sap serve` has them: the platformer with [`models`],
/// the gridworld with its shipped scorers.
pub fn app(data: &Path, limits: Limits) -> axum::Router {
    let store = |w: &str| Some(Store::open(data, w).expect("store"));
    let view = PlatformerView::new(models(), store("platformer")).expect("view");
    let exp = sap_models::gridworld::config::GridworldExperiment::default();
    let scorers = sap_models::gridworld::models::Models::load(
        &sap_models::weights::WeightSource::Shipped("gridworld"),
        &exp,
        true,
    )
    .expect("shipped gridworld weights");
    let grid = GridworldView::new(scorers, store("gridworld")).expect("gridworld view");
    router(Arc::new(Explorer::new(
        vec![Arc::new(view), Arc::new(grid)],
        limits,
    )))
}

pub async fn call(
    app: &axum::Router,
    method: &str,
    uri: &str,
    body: Option<Value>,
) -> (StatusCode, Value) {
    let (status, bytes, _) = raw(
        app,
        method,
        uri,
        body.map(|b| b.to_string()),
        "application/json",
    )
    .await;
    let v = serde_json::from_slice(&bytes).unwrap_or_else(|_| {
        panic!(
            "{method} {uri}: not JSON: {}",
            String::from_utf8_lossy(&bytes)
        )
    });
    (status, v)
}

pub async fn raw(
    app: &axum::Router,
    method: &str,
    uri: &str,
    body: Option<String>,
    content_type: &str,
) -> (StatusCode, Vec<u8>, String) {
    let mut req = Request::builder().method(method).uri(uri);
    if body.is_some() {
        req = req.header(header::CONTENT_TYPE, content_type);
    }
    let req = req
        .body(body.map_or_else(Body::empty, Body::from))
        .expect("request");
    let resp = app.clone().oneshot(req).await.expect("infallible");
    let status = resp.status();
    let mime = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    let bytes = resp
        .into_body()
        .collect()
        .await
        .expect("body")
        .to_bytes()
        .to_vec();
    (status, bytes, mime)
}

/// The picture in a JSON answer's PNG `data:` URL.
pub fn data_url_picture(url: &Value) -> image::DynamicImage {
    use base64::Engine as _;
    let data = url
        .as_str()
        .and_then(|p| p.strip_prefix("data:image/png;base64,"))
        .expect("a PNG data URL");
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(data)
        .expect("base64");
    image::load_from_memory(&bytes).expect("a PNG")
}

/// The newest frame of a stacked Mario observation as gray levels.
pub fn newest_frame(obs: &[f32]) -> Vec<u8> {
    obs[obs.len() - 84 * 84..]
        .iter()
        .map(|v| (v * 255.0).round() as u8)
        .collect()
}

/// A Mario rollout's `observations` sheet, cut into its 84x84 gray frames.
pub fn observations(rollout: &Value) -> Vec<Vec<u8>> {
    let o = &rollout["observations"];
    assert_eq!(
        (o["side"].as_u64(), o["columns"].as_u64()),
        (Some(84), Some(32))
    );
    let count = o["count"].as_u64().expect("a count") as usize;
    let sheet = data_url_picture(&o["png"]).to_luma8();
    assert_eq!(sheet.width() as usize, 84 * count.min(32));
    assert_eq!(sheet.height() as usize, 84 * count.div_ceil(32));
    (0..count)
        .map(|i| {
            let (x0, y0) = ((i % 32) * 84, (i / 32) * 84);
            (0..84 * 84)
                .map(|k| {
                    sheet
                        .get_pixel((x0 + k % 84) as u32, (y0 + k / 84) as u32)
                        .0[0]
                })
                .collect()
        })
        .collect()
}

/// A rollout's answer without its `id` (each answer is kept under its own).
pub fn unkept(mut answer: Value) -> Value {
    if let Some(r) = answer["rollout"].as_object_mut() {
        r.remove("id");
    }
    answer
}

/// A packed score map's scores (NaN where the agent cannot be).
pub fn unpack(map: &Value) -> Vec<f64> {
    use base64::Engine as _;
    let p = &map["packed"];
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(p["data"].as_str().expect("packed data"))
        .expect("base64");
    let (offset, scale) = (
        p["offset"].as_f64().expect("offset"),
        p["scale"].as_f64().expect("scale"),
    );
    bytes
        .chunks(2)
        .map(|c| match u16::from_le_bytes([c[0], c[1]]) {
            u16::MAX => f64::NAN,
            code => offset + scale * f64::from(code),
        })
        .collect()
}

/// A kept rollout's steps scored from their own frames: at a few steps the
/// step's score map (asked by the rollout's `id`) has, at the agent's cell
/// for the action taken, the summed score the rollout reported; so do the
/// placed agent's regions there; the map's camera is the step's; the
/// packed encoding carries the same scores in far fewer bytes; and a step
/// past the end, a forgotten id or another level are refused. Returns the
/// maps (floats) of the steps checked.
pub async fn check_step_scores(
    app: &axum::Router,
    (world, level, other_level): (&str, &str, &str),
    answer: &Value,
) -> Vec<Value> {
    let r = &answer["rollout"];
    let id = r["id"].as_str().expect("a kept rollout's id");
    let scored = &r["scored"];
    let steps = r["steps"].as_array().expect("steps");
    let cells = scored["cells"].as_array().expect("cells");
    assert_eq!(cells.len(), steps.len() + 1, "a cell per state");
    assert_eq!(scored["scores"].as_array().map(Vec::len), Some(steps.len()));
    let frame = |step: usize, extra: Value| {
        let mut f = json!({"world": world, "level": level, "model": scored["model"],
            "rollout": {"id": id, "step": step}});
        f.as_object_mut()
            .expect("object")
            .extend(extra.as_object().cloned().unwrap_or_default());
        f
    };
    let mut maps = vec![];
    for t in [0, steps.len() / 2, steps.len() - 1, steps.len()] {
        let (s, map) = call(
            app,
            "POST",
            "/api/scores/heatmap",
            Some(frame(t, json!({}))),
        )
        .await;
        assert_eq!(s, StatusCode::OK, "step {t}: {map}");
        let (w, h) = (
            map["width"].as_i64().expect("w"),
            map["height"].as_i64().expect("h"),
        );
        let scores: Vec<f64> = map["scores"]
            .as_array()
            .expect("scores")
            .iter()
            .map(|v| v.as_f64().unwrap_or(f64::NAN))
            .collect();
        let actions = map["action_names"].as_array().expect("names").len();
        if let Some(st) = steps.get(t) {
            assert_eq!(map["camera"], st["camera"], "step {t}'s own camera");
            let cell = &cells[t];
            let (x, y) = (cell[0].as_i64().expect("x"), cell[1].as_i64().expect("y"));
            if (0..w).contains(&x) && (0..h).contains(&y) {
                let a = st["action"].as_u64().expect("action") as usize;
                let want = scored["scores"][t].as_f64().expect("score");
                let got = scores[((y * w + x) as usize) * actions + a];
                assert!(
                    (got - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "step {t}: map {got} vs rollout {want}"
                );
                let (s, regions) = call(
                    app,
                    "POST",
                    "/api/scores/regions",
                    Some(frame(t, json!({"x": x, "y": y}))),
                )
                .await;
                assert_eq!(s, StatusCode::OK, "{regions}");
                let total = regions["totals"][a].as_f64().expect("total");
                assert!(
                    (total - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "step {t}: regions {total} vs {want}"
                );
            }
        }
        let (s, bytes, _) = raw(
            app,
            "POST",
            "/api/scores/heatmap",
            Some(frame(t, json!({"encoding": "q16"})).to_string()),
            "application/json",
        )
        .await;
        assert_eq!(s, StatusCode::OK);
        let packed: Value = serde_json::from_slice(&bytes).expect("JSON");
        assert_eq!(packed["scores"], json!([]));
        let half = packed["packed"]["scale"].as_f64().expect("scale") / 2.0 + 1e-6;
        let decoded = unpack(&packed);
        assert_eq!(decoded.len(), scores.len());
        for (d, f) in decoded.iter().zip(&scores) {
            assert!(
                d.is_nan() == f.is_nan() && (f.is_nan() || (d - f).abs() <= half * 1.01),
                "{d} vs {f}"
            );
        }
        let (data, text) = (
            packed["packed"]["data"].as_str().map_or(0, str::len),
            map["scores"].to_string().len(),
        );
        assert!(data * 3 < text, "packed scores {data} bytes vs {text}");
        assert!(bytes.len() < map.to_string().len());
        maps.push(map);
    }
    // A step the server does not have: past the rollout's end, of a rollout
    // not kept, of a rollout of another level.
    let refused = [
        (frame(steps.len() + 1, json!({})), StatusCode::NOT_FOUND),
        (
            json!({"world": world, "level": level, "rollout": {"id": "r0", "step": 0}}),
            StatusCode::NOT_FOUND,
        ),
        (
            json!({"world": world, "level": other_level, "rollout": {"id": id, "step": 0}}),
            StatusCode::NOT_FOUND,
        ),
    ];
    for (body, status) in refused {
        let (s, e) = call(app, "POST", "/api/scores/heatmap", Some(body.clone())).await;
        assert_eq!(s, status, "{body}: {e}");
        assert!(e["message"].is_string());
    }
    maps
}

fn error_code(v: &Value) -> &str {
    v["code"].as_str().unwrap_or_else(|| {
        let text = v.to_string();
        panic!("not an error object: {}", &text[..text.len().min(300)])
    })
}

/// A small playable layout in the canonical legend: ground, a pipe, a pit.
fn layout() -> String {
    let w = 40;
    let mut rows = vec!["-".repeat(w); 14];
    rows[11].replace_range(20..22, "pp");
    rows[12].replace_range(20..22, "pp");
    rows[13] = format!("{}{}{}", "X".repeat(28), "--", "X".repeat(w - 30));
    format!("; sap-level 1\n{}\n", rows.join("\n"))
}

#[tokio::test]
async fn the_api_serves_levels_scores_object_grids_and_rollouts() {
    let dir = tempfile::tempdir().expect("tempdir");
    let app = app(dir.path(), Limits::default());
    let (s, v) = call(&app, "GET", "/healthz", None).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("ok")));

    let (_, worlds) = call(&app, "GET", "/api/worlds", None).await;
    let w = &worlds[0];
    assert_eq!(w["name"], "platformer");
    assert_eq!(w["models"], json!(["sap"]));
    let methods: Vec<&str> = w["methods"]
        .as_array()
        .expect("methods")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(methods.contains(&"sap-perfect") && methods.contains(&"mbhp-perfect"));
    assert!(
        !methods.contains(&"sap"),
        "no dynamics network is loaded: {methods:?}"
    );
    let (_, models) = call(&app, "GET", "/api/models", None).await;
    assert!(
        models
            .as_array()
            .expect("list")
            .iter()
            .any(|m| m["name"] == "sap" && m["kind"] == "scorer")
    );

    let (_, levels) = call(&app, "GET", "/api/levels?world=platformer", None).await;
    let ids: Vec<&str> = levels
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|l| l["id"].as_str())
        .collect();
    // The paper's layouts first (its training level is the page's default), then ours, then VGLC's Multi-layer.
    assert_eq!(ids.len(), 15 + 3 + 13);
    assert_eq!(&ids[..2], ["mario-1-1", "mario-1-2"]);
    assert_eq!(&ids[15..19], ["train", "caves", "keep", "mario-multi-1-1"]);
    let source = |id: &str| {
        levels
            .as_array()
            .expect("list")
            .iter()
            .find(|l| l["id"] == id)
            .expect("listed")["source"]
            .clone()
    };
    assert_eq!(
        [
            source("mario-5-1"),
            source("caves"),
            source("mario-multi-8-3")
        ],
        [
            json!("vglc-processed"),
            json!("shipped"),
            json!("vglc-multi-layer")
        ]
    );
    let (s, d) = call(&app, "GET", "/api/levels/train", None).await;
    assert_eq!(s, StatusCode::OK);
    let rows = d["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 14);
    assert!(rows.iter().all(|r| r.as_str().map(str::len) == Some(200)));
    let (s, png, mime) = raw(&app, "GET", d["png"].as_str().expect("png url"), None, "").await;
    assert_eq!((s, mime.as_str()), (StatusCode::OK, "image/png"));
    let img = image::load_from_memory(&png).expect("a PNG");
    assert_eq!(
        (img.width() as i64, img.height() as i64),
        (
            d["pixel_width"].as_i64().expect("w"),
            d["pixel_height"].as_i64().expect("h")
        )
    );

    // The heatmap, the greedy map and a placed agent agree with each other.
    let frame = json!({"level": "train", "camera": 300, "model": "sap"});
    let (s, map) = call(&app, "POST", "/api/scores/heatmap", Some(frame.clone())).await;
    assert_eq!(s, StatusCode::OK, "{map}");
    assert_eq!(map["camera"], 300);
    let scores: Vec<f64> = map["scores"]
        .as_array()
        .expect("scores")
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    let greedy: Vec<u64> = map["greedy"]
        .as_array()
        .expect("greedy")
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    assert_eq!((scores.len(), greedy.len()), (84 * 84 * 5, 84 * 84));
    for (i, &g) in greedy.iter().enumerate() {
        let s = &scores[i * 5..i * 5 + 5];
        let best = s.iter().cloned().fold(f64::MIN, f64::max);
        assert_eq!(s[g as usize], best, "greedy at {i}");
    }
    let (_, g2) = call(&app, "POST", "/api/scores/greedy", Some(frame.clone())).await;
    assert_eq!(g2["greedy"], map["greedy"]);
    assert_eq!(g2["scores"], json!([]));
    let mut placed = frame.clone();
    placed["x"] = json!(40);
    placed["y"] = json!(61);
    let (s, r) = call(&app, "POST", "/api/scores/regions", Some(placed)).await;
    assert_eq!(s, StatusCode::OK, "{r}");
    for a in 0..5 {
        let total = r["totals"][a].as_f64().expect("total");
        let at = scores[(61 * 84 + 40) * 5 + a];
        assert!(
            (total - at).abs() <= 1e-4 * at.abs().max(1.0),
            "a{a}: {total} vs {at}"
        );
    }
    assert_eq!(r["corners"].as_array().map(Vec::len), Some(8));

    let (s, g) = call(
        &app,
        "GET",
        "/api/scores/object-grid?object=koopa&model=sap",
        None,
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{g}");
    let right: Vec<f64> = g["scores"][1]
        .as_array()
        .expect("row")
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    assert_eq!(right.len(), 8);
    let lowest = g["lowest"][1].as_u64().expect("lowest") as usize;
    assert!(right.iter().all(|&v| v >= right[lowest]));

    // A seeded rollout, the same twice, with each decision's chosen plan first.
    let req = json!({"level": "train", "method": "sap-perfect", "seed": 4, "max_steps": 8,
        "horizon": 3, "samples": 16, "candidates": 2});
    let (s, a) = call(&app, "POST", "/api/rollouts", Some(req.clone())).await;
    assert_eq!(s, StatusCode::OK, "{a}");
    let steps = a["rollout"]["steps"].as_array().expect("steps");
    assert_eq!(steps.len(), 8);
    for st in steps {
        let c = &st["decision"]["candidates"];
        assert_eq!(c.as_array().map(Vec::len), Some(2));
        assert_eq!(c[0]["actions"][0], st["action"]);
        assert_eq!(c[0]["path"].as_array().map(Vec::len), Some(3));
    }
    let (_, b) = call(&app, "POST", "/api/rollouts", Some(req)).await;
    assert_ne!(a["rollout"]["id"], b["rollout"]["id"], "each is kept apart");
    assert_eq!(unkept(a.clone()), unkept(b));
    // Each step's frame is scored as the agent saw it (Mario drawn in, at
    // the step's camera), not as the level's still scene.
    let maps = check_step_scores(&app, ("platformer", "train", "caves"), &a).await;
    let camera = &a["rollout"]["steps"][4]["camera"];
    let (_, still) = call(
        &app,
        "POST",
        "/api/scores/heatmap",
        Some(json!({"level": "train", "camera": camera})),
    )
    .await;
    assert_eq!(still["camera"], maps[1]["camera"]);
    assert_ne!(still["scores"], maps[1]["scores"], "the step's own frame");
    // What the networks saw: the start state's observation, then one per step.
    let seen = observations(&a["rollout"]);
    assert_eq!(seen.len(), 9);
    let level = sap_datasets::levels::shipped("train").expect("shipped");
    let world = sap_models::platformer::config::PlatformerExperiment::default()
        .world(level)
        .expect("world");
    let start = sap_envs::Env::observe(&world, &world.start_state(4)).data;
    assert_eq!(
        seen[0],
        newest_frame(&start),
        "the first is the start's newest frame"
    );
    assert!(seen.windows(2).any(|w| w[0] != w[1]), "the frames change");

    let (s, doc) = call(&app, "GET", "/api/openapi.json", None).await;
    assert_eq!(s, StatusCode::OK);
    for p in [
        "/healthz",
        "/api/levels",
        "/api/levels/{id}",
        "/api/levels/{id}/voxels",
        "/api/scores/heatmap",
        "/api/scores/greedy",
        "/api/scores/object-grid",
        "/api/rollouts",
    ] {
        assert!(doc["paths"].get(p).is_some(), "{p} is documented");
    }
    let (s, e) = call(&app, "GET", "/api/levels/train/voxels", None).await;
    assert_eq!(
        (s, e["code"].clone()),
        (StatusCode::NOT_FOUND, json!("not_found")),
        "{e}"
    );
    let (s, page, mime) = raw(&app, "GET", "/", None, "").await;
    assert_eq!(s, StatusCode::OK);
    assert!(
        mime.starts_with("text/html") && String::from_utf8_lossy(&page).contains("/js/main.js")
    );
    // Every module of the page is served, and each module it imports is one of them.
    let web = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../web/js");
    let mut files: Vec<_> = std::fs::read_dir(&web)
        .expect("web/js")
        .flatten()
        .map(|e| e.path())
        .collect();
    files.sort();
    assert!(files.len() > 5, "the page's modules: {files:?}");
    let mut graph = Graph::new();
    for f in files {
        let name = f
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string();
        let (s, body, mime) = raw(&app, "GET", &format!("/js/{name}"), None, "").await;
        assert_eq!(s, StatusCode::OK, "{name} is served");
        assert!(mime.starts_with("text/javascript"), "{name}: {mime}");
        assert_eq!(
            body,
            std::fs::read(&f).expect("module"),
            "{name} as on disk"
        );
        for import in String::from_utf8_lossy(&body)
            .lines()
            .filter_map(|l| l.split(" from './").nth(1))
        {
            let target = import.trim_end_matches("';");
            assert!(
                web.join(target).exists(),
                "{name} imports {target}, which is not a module"
            );
            graph
                .entry(name.clone())
                .or_default()
                .push(target.to_string());
        }
    }
    // The modules' imports flow one way: none reaches itself.
    fn reaches(graph: &Graph, from: &str, to: &str, seen: &mut Vec<String>) -> bool {
        graph.get(from).into_iter().flatten().any(|n| {
            n == to
                || (!seen.contains(n) && {
                    seen.push(n.clone());
                    reaches(graph, n, to, seen)
                })
        })
    }
    for m in graph.keys() {
        assert!(
            !reaches(&graph, m, m, &mut vec![]),
            "{m} imports itself around a circle: {graph:?}"
        );
    }
}

type Graph = std::collections::BTreeMap<String, Vec<String>>;

#[tokio::test]
async fn uploads_are_validated_kept_across_restarts_and_plannable() {
    let dir = tempfile::tempdir().expect("tempdir");
    let app1 = app(dir.path(), Limits::default());
    let bad = format!("{}\nXXXX\n", layout().trim_end().replace("pp", "p7"));
    let (s, e) = call(
        &app1,
        "POST",
        "/api/levels",
        Some(json!({"name": "bad", "text": bad})),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(error_code(&e), "invalid_layout");
    let p = &e["problems"][0];
    assert!(
        p["line"].as_u64() > Some(1) && p["col"].as_u64() >= Some(1),
        "{e}"
    );

    let text = layout();
    let (s, up) = call(
        &app1,
        "POST",
        "/api/levels",
        Some(json!({"name": "mine", "text": text})),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{up}");
    let id = up["id"].as_str().expect("id").to_string();
    assert_eq!(
        (up["source"].as_str(), up["width"].as_u64()),
        (Some("upload"), Some(40))
    );
    let (_, again) = call(
        &app1,
        "POST",
        "/api/levels",
        Some(json!({"name": "mine", "text": text})),
    )
    .await;
    assert_eq!(again["id"], up["id"], "the same text is the same level");

    // A new server on the same data folder still has it, and plans in it zero-shot.
    let app2 = app(dir.path(), Limits::default());
    let (_, levels) = call(&app2, "GET", "/api/levels", None).await;
    assert!(
        levels
            .as_array()
            .expect("list")
            .iter()
            .any(|l| l["id"] == id.as_str() && l["name"] == "mine")
    );
    let (s, map) = call(
        &app2,
        "POST",
        "/api/scores/heatmap",
        Some(json!({"level": id})),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{map}");
    let (s, r) = call(
        &app2,
        "POST",
        "/api/rollouts",
        Some(json!({"level": id, "method": "mbhp-perfect", "max_steps": 5, "samples": 8})),
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{r}");
    assert_eq!(r["rollout"]["level"], "mine");

    // Deleting it: gone from the list, its routes and the next server; a
    // shipped level is refused, and a second delete finds nothing.
    let uri = format!("/api/levels/{id}?world=platformer");
    let (s, body, _) = raw(&app2, "DELETE", &uri, None, "").await;
    assert_eq!((s, body.len()), (StatusCode::NO_CONTENT, 0));
    let (s, _) = call(&app2, "GET", &uri, None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    let (s, e) = call(&app2, "DELETE", &uri, None).await;
    assert_eq!((s, error_code(&e)), (StatusCode::NOT_FOUND, "not_found"));
    let (s, e) = call(&app2, "DELETE", "/api/levels/train?world=platformer", None).await;
    assert_eq!(
        (s, error_code(&e)),
        (StatusCode::FORBIDDEN, "fixed_level"),
        "{e}"
    );
    let app3 = app(dir.path(), Limits::default());
    let (_, levels) = call(&app3, "GET", "/api/levels", None).await;
    let ids: Vec<&str> = levels
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|l| l["id"].as_str())
        .collect();
    assert!(
        !ids.contains(&id.as_str()) && ids.contains(&"train"),
        "{ids:?}"
    );
    let (s, up) = call(
        &app3,
        "POST",
        "/api/levels",
        Some(json!({"name": "mine again", "text": text})),
    )
    .await;
    assert_eq!(
        (s, up["id"].as_str()),
        (StatusCode::CREATED, Some(id.as_str()))
    );
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .filter_map(Value::as_f64)
        .collect()
}

/// The gridworld through the same routes: its layouts, score maps per cell
/// (the shipped SAP scorer), the agent's nine sub-regions, rollouts whose
/// imagined paths are where the agent then goes, and an uploaded layout
/// planned in zero-shot, still there after a restart.
#[tokio::test]
async fn the_gridworld_is_served_through_the_same_routes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let one = app(dir.path(), Limits::default());
    let (_, worlds) = call(&one, "GET", "/api/worlds", None).await;
    let w = &worlds[1];
    assert_eq!(w["name"], "gridworld");
    assert_eq!(w["models"], json!(["sap", "sap-nospatial"]));
    assert_eq!(
        w["methods"],
        json!(["sap", "sap-nospatial", "random", "oracle", "explore"])
    );
    assert_eq!(w["arrows"][3], json!([1.0, 0.0]), "right moves along x");
    assert_eq!(
        (w["objects"].clone(), w["episode_steps"].clone()),
        (json!([]), json!(20))
    );

    let (_, levels) = call(&one, "GET", "/api/levels?world=gridworld", None).await;
    let ids: Vec<&str> = levels
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|l| l["id"].as_str())
        .collect();
    assert_eq!(
        ids,
        ["train", "test-1", "test-2", "test-3", "test-4", "test-5"]
    );
    let (s, d) = call(&one, "GET", "/api/levels/test-1?world=gridworld", None).await;
    assert_eq!(s, StatusCode::OK, "{d}");
    let rows = d["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 8);
    assert!(rows.iter().all(|r| r.as_str().map(str::len) == Some(8)));
    let (s, png, _) = raw(&one, "GET", d["png"].as_str().expect("png"), None, "").await;
    assert_eq!(s, StatusCode::OK);
    let img = image::load_from_memory(&png).expect("a PNG");
    assert_eq!(
        (img.width(), img.height()),
        (240, 240),
        "10 x 10 cells of 24 px"
    );

    // The score map: every cell, every action; the placed agent's regions sum to it.
    let frame = json!({"world": "gridworld", "level": "test-1", "model": "sap"});
    let (s, map) = call(&one, "POST", "/api/scores/heatmap", Some(frame.clone())).await;
    assert_eq!(s, StatusCode::OK, "{map}");
    assert_eq!(
        (map["width"].clone(), map["height"].clone()),
        (json!(8), json!(8))
    );
    assert_eq!(map["rect"], json!([24.0, 24.0, 192.0, 192.0]));
    let scores = floats(&map["scores"]);
    assert_eq!(scores.len(), 8 * 8 * 4);
    let mut placed = frame.clone();
    placed["x"] = json!(5);
    placed["y"] = json!(2);
    let (s, r) = call(&one, "POST", "/api/scores/regions", Some(placed.clone())).await;
    assert_eq!(s, StatusCode::OK, "{r}");
    assert_eq!(r["corners"].as_array().map(Vec::len), Some(9));
    assert_eq!(
        (r["corners"][4].clone(), r["side"].clone()),
        (json!([5, 2]), json!(1))
    );
    for a in 0..4 {
        let total = r["totals"][a].as_f64().expect("total");
        let at = scores[(2 * 8 + 5) * 4 + a];
        assert!((total - at).abs() <= 1e-4, "a{a}: {total} vs {at}");
    }
    // What SAP learned shows in the map: the score of moving into a cell
    // ranks that cell's hidden reward (the appendix's claim, on an unseen layout).
    let exp = sap_models::gridworld::config::GridworldExperiment::default();
    let env = exp
        .world(sap_envs::gridworld::LayoutId::Test(1))
        .expect("test-1");
    let (mut learned, mut hidden) = (vec![], vec![]);
    for row in 0..8u16 {
        for col in 0..8u16 {
            let s = sap_envs::gridworld::GridState::start(8, row, col);
            for a in 0..4 {
                let into = sap_envs::gridworld::MOVES[a];
                let (r2, c2) = (i32::from(row) + into.0, i32::from(col) + into.1);
                if (0..8).contains(&r2) && (0..8).contains(&c2) {
                    learned.push(scores[(usize::from(row) * 8 + usize::from(col)) * 4 + a] as f32);
                    hidden.push(env.reward_of(&s, a));
                }
            }
        }
    }
    let rho = sap_models::gridworld::probe::spearman(&learned, &hidden);
    assert!(
        rho > 0.9,
        "Spearman of the served scores and hidden rewards: {rho}"
    );

    // The ablation has no sub-regions; cells outside the grid and object grids are refused.
    let mut whole = placed.clone();
    whole["model"] = json!("sap-nospatial");
    let (s, e) = call(&one, "POST", "/api/scores/regions", Some(whole)).await;
    assert_eq!(
        (s, error_code(&e)),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid_request")
    );
    placed["x"] = json!(8);
    let (s, e) = call(&one, "POST", "/api/scores/regions", Some(placed)).await;
    assert_eq!(
        (s, error_code(&e)),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid_request")
    );
    let uri = "/api/scores/object-grid?world=gridworld&object=koopa";
    let (s, e) = call(&one, "GET", uri, None).await;
    assert_eq!((s, error_code(&e)), (StatusCode::NOT_FOUND, "not_found"));

    // A rollout: the dynamics are the world, so the chosen plan's first
    // imagined cell is where the agent is next.
    let req = json!({"world": "gridworld", "level": "test-1", "method": "sap", "seed": 3,
        "candidates": 2});
    let (s, a) = call(&one, "POST", "/api/rollouts", Some(req.clone())).await;
    assert_eq!(s, StatusCode::OK, "{a}");
    let r = &a["rollout"];
    assert_eq!(
        (r["metric"].clone(), r["level"].clone()),
        (json!("return"), json!("test-1"))
    );
    let steps = r["steps"].as_array().expect("steps");
    assert_eq!(steps.len(), 20);
    for (i, st) in steps.iter().enumerate() {
        let c = &st["decision"]["candidates"];
        assert_eq!(c[0]["actions"][0], st["action"]);
        let next = steps
            .get(i + 1)
            .map_or(r["end"].clone(), |n| json!([n["x"], n["y"]]));
        assert_eq!(c[0]["path"][0], next, "step {i}");
    }
    let (_, b) = call(&one, "POST", "/api/rollouts", Some(req)).await;
    assert_eq!(
        unkept(a.clone()),
        unkept(b),
        "the same seed, the same rollout"
    );
    // At the end, what SAP collected is gone from the step's frame.
    assert!(a["rollout"]["result"].as_f64() > Some(0.0), "SAP collects");
    let maps = check_step_scores(&one, ("gridworld", "test-1", "test-2"), &a).await;
    let (_, start) = call(
        &one,
        "POST",
        "/api/scores/heatmap",
        Some(json!({"world": "gridworld", "level": "test-1"})),
    )
    .await;
    assert_eq!(
        start["scores"], maps[0]["scores"],
        "nothing collected at the start"
    );
    assert_ne!(
        start["scores"], maps[3]["scores"],
        "collected objects are gone"
    );

    // Upload: problems with their line and column; then a layout never seen,
    // where SAP collects more than a random walk (4 seeds each).
    let bad = json!({"world": "gridworld", "name": "bad", "text": "012\n0x1\n012\n"});
    let (s, e) = call(&one, "POST", "/api/levels", Some(bad)).await;
    assert_eq!(
        (s, error_code(&e)),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid_layout")
    );
    assert_eq!(
        (
            e["problems"][0]["line"].clone(),
            e["problems"][0]["col"].clone()
        ),
        (json!(2), json!(2))
    );
    let text: String = (0..6)
        .map(|r| format!("{}\n", if r % 2 == 0 { "0123ab" } else { "cdef45" }))
        .collect();
    let up = json!({"world": "gridworld", "name": "stripes", "text": text});
    let (s, up) = call(&one, "POST", "/api/levels", Some(up)).await;
    assert_eq!(s, StatusCode::CREATED, "{up}");
    assert_eq!(
        (up["width"].clone(), up["world"].clone()),
        (json!(6), json!("gridworld"))
    );
    let id = up["id"].as_str().expect("id").to_string();
    let app2 = app(dir.path(), Limits::default());
    let total = |method: &'static str| {
        let (app2, id) = (app2.clone(), id.clone());
        async move {
            let mut sum = 0.0;
            for seed in 0..4 {
                let req =
                    json!({"world": "gridworld", "level": id, "method": method, "seed": seed});
                let (s, r) = call(&app2, "POST", "/api/rollouts", Some(req)).await;
                assert_eq!(s, StatusCode::OK, "{r}");
                assert_eq!(r["rollout"]["level"], "stripes");
                sum += r["rollout"]["result"].as_f64().expect("result");
            }
            sum
        }
    };
    let (sap, random) = (total("sap").await, total("random").await);
    assert!(sap > random + 8.0, "sap {sap} vs random {random}");
}

#[tokio::test]
async fn every_error_is_a_json_object_with_its_status() {
    let dir = tempfile::tempdir().expect("tempdir");
    let limits = Limits {
        max_body_bytes: 4096,
        ..Limits::default()
    };
    let app = app(dir.path(), limits);
    let cases: Vec<(&str, &str, Option<Value>, StatusCode, &str)> = vec![
        ("GET", "/nowhere", None, StatusCode::NOT_FOUND, "not_found"),
        (
            "DELETE",
            "/api/levels",
            None,
            StatusCode::METHOD_NOT_ALLOWED,
            "method_not_allowed",
        ),
        (
            "GET",
            "/api/levels?world=mars",
            None,
            StatusCode::NOT_FOUND,
            "not_found",
        ),
        (
            "GET",
            "/api/levels/nope",
            None,
            StatusCode::NOT_FOUND,
            "not_found",
        ),
        (
            "GET",
            "/api/levels/nope/png",
            None,
            StatusCode::NOT_FOUND,
            "not_found",
        ),
        (
            "POST",
            "/api/scores/heatmap",
            Some(json!({"level": "nope"})),
            StatusCode::NOT_FOUND,
            "not_found",
        ),
        (
            "POST",
            "/api/scores/heatmap",
            Some(json!({"level": "train", "model": "x"})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "POST",
            "/api/scores/heatmap",
            Some(json!({"level": "train", "model": "sap-nospatial"})),
            StatusCode::NOT_FOUND,
            "not_found",
        ),
        (
            "POST",
            "/api/scores/heatmap",
            Some(json!({"level": "train", "camera": "left"})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "POST",
            "/api/scores/heatmap",
            Some(json!({"level": "train", "extra": 1})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "POST",
            "/api/scores/regions",
            Some(json!({"level": "train", "x": 100000, "y": 0})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "GET",
            "/api/scores/object-grid?object=dragon",
            None,
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "GET",
            "/api/scores/object-grid",
            None,
            StatusCode::BAD_REQUEST,
            "bad_request",
        ),
        (
            "POST",
            "/api/rollouts",
            Some(json!({"level": "train", "method": "teleport"})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "POST",
            "/api/rollouts",
            // A method whose network this server has not loaded: not the input's fault.
            Some(json!({"level": "train", "method": "sap"})),
            StatusCode::NOT_FOUND,
            "not_found",
        ),
        (
            "POST",
            "/api/rollouts",
            Some(json!({"level": "train", "horizon": 0})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "POST",
            "/api/rollouts",
            Some(json!({"level": "train", "samples": 100000})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "POST",
            "/api/rollouts",
            Some(json!({"level": "train", "max_steps": 100000})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
        (
            "POST",
            "/api/levels",
            Some(json!({"text": "x".repeat(5000)})),
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
        ),
        (
            "POST",
            "/api/levels",
            Some(json!({"name": "a\u{7}b", "text": layout()})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
        ),
    ];
    for (method, uri, body, status, code) in cases {
        let (s, v) = call(&app, method, uri, body).await;
        assert_eq!((s, error_code(&v)), (status, code), "{method} {uri}: {v}");
        assert!(!v["message"].as_str().unwrap_or("").is_empty());
    }
    // A model error names the models this world has, not another world's.
    for (model, want) in [
        ("x", "unknown score model `x` (loaded here: sap)"),
        (
            "sap-nospatial",
            "no trained `sap-nospatial` network is loaded (loaded here: sap)",
        ),
    ] {
        let body = json!({"level": "train", "model": model});
        let (_, v) = call(&app, "POST", "/api/scores/heatmap", Some(body)).await;
        assert_eq!(v["message"], want);
    }
    // A mistyped field is named, in a person's words.
    let body = json!({"level": "train", "method": "sap-perfect", "seed": -1});
    let (s, v) = call(&app, "POST", "/api/rollouts", Some(body)).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(
        v["message"],
        "`seed`: invalid value: integer `-1`, expected a whole number >= 0"
    );
    let (s, bytes, _) = raw(
        &app,
        "POST",
        "/api/scores/heatmap",
        Some("{\"level\":".into()),
        "application/json",
    )
    .await;
    let v: Value = serde_json::from_slice(&bytes).expect("json");
    assert_eq!(
        (s, error_code(&v)),
        (StatusCode::BAD_REQUEST, "bad_request")
    );
    let (s, bytes, _) = raw(
        &app,
        "POST",
        "/api/scores/heatmap",
        Some("level=train".into()),
        "text/plain",
    )
    .await;
    let v: Value = serde_json::from_slice(&bytes).expect("json");
    assert_eq!(
        (s, error_code(&v)),
        (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_media_type")
    );
}

#[tokio::test]
async fn busy_workers_shed_load_and_deadlines_stop_work() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path(), "platformer").expect("store");
    let view = PlatformerView::new(models(), Some(store)).expect("view");
    let limits = Limits {
        workers: 1,
        rollout_workers: 1,
        queue_ms: 1_000,
        rollout_queue_ms: 100,
        ..Limits::default()
    };
    let explorer = Arc::new(Explorer::new(vec![Arc::new(view)], limits));
    let app1 = router(explorer.clone());
    // A pool's one worker is held until we let go (`rollout`: the rollouts').
    let hold = |explorer: Arc<Explorer>, rollout: bool| {
        let (release, held) = std::sync::mpsc::channel::<()>();
        let job = tokio::spawn(async move {
            let work = move |_: &dyn Fn() -> bool| Ok(held.recv().is_ok());
            if rollout {
                explorer.heavy(work).await
            } else {
                explorer.queued(work).await
            }
        });
        (release, job)
    };
    let held = |explorer: &Explorer, rollout: bool| {
        let (cheap, rollouts) = explorer.free_workers();
        (if rollout { rollouts } else { cheap }) == 0
    };
    let (release, busy) = hold(explorer.clone(), true);
    while !held(&explorer, true) {
        tokio::task::yield_now().await;
    }
    // Meanwhile a rollout is refused after its short wait, and a score map
    // is served at once: rollouts have a budget of their own.
    let rollout = json!({"level": "train", "method": "mbhp-perfect", "max_steps": 5});
    let t = std::time::Instant::now();
    let (s, v) = call(&app1, "POST", "/api/rollouts", Some(rollout.clone())).await;
    assert_eq!(
        (s, error_code(&v)),
        (StatusCode::SERVICE_UNAVAILABLE, "busy")
    );
    let waited = t.elapsed();
    assert!(
        (100..1_000).contains(&waited.as_millis()),
        "the rollout waited {waited:?}"
    );
    let heatmap = Some(json!({"level": "train"}));
    let t = std::time::Instant::now();
    let (s, _) = call(&app1, "POST", "/api/scores/heatmap", heatmap.clone()).await;
    assert_eq!(s, StatusCode::OK, "score maps do not wait behind rollouts");
    assert!(t.elapsed().as_millis() < 1_000, "{:?}", t.elapsed());
    release.send(()).expect("the worker waits");
    assert!(matches!(busy.await, Ok(Ok(true))));
    // With the other pool's worker held, a score map is refused after its longer wait.
    let (release, busy) = hold(explorer.clone(), false);
    while !held(&explorer, false) {
        tokio::task::yield_now().await;
    }
    let t = std::time::Instant::now();
    let (s, v) = call(
        &app1,
        "POST",
        "/api/scores/heatmap",
        Some(json!({"level": "train"})),
    )
    .await;
    assert_eq!(
        (s, error_code(&v)),
        (StatusCode::SERVICE_UNAVAILABLE, "busy")
    );
    assert!(
        t.elapsed() >= std::time::Duration::from_millis(1_000),
        "{:?}",
        t.elapsed()
    );
    let (s, _) = call(&app1, "GET", "/healthz", None).await;
    assert_eq!(s, StatusCode::OK, "cheap requests still answer");
    release.send(()).expect("the worker waits");
    assert!(matches!(busy.await, Ok(Ok(true))));
    // A score map queued behind a worker that frees up within the wait is served.
    let (release, busy) = hold(explorer.clone(), false);
    while !held(&explorer, false) {
        tokio::task::yield_now().await;
    }
    let queued = tokio::spawn({
        let app = app1.clone();
        async move {
            call(
                &app,
                "POST",
                "/api/scores/heatmap",
                Some(json!({"level": "train"})),
            )
            .await
        }
    });
    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    release.send(()).expect("the worker waits");
    assert!(matches!(busy.await, Ok(Ok(true))));
    let (s, _) = queued.await.expect("the queued request finishes");
    assert_eq!(s, StatusCode::OK, "served once the worker was free");
    // So is a rollout (after a stage's first boot, say).
    let (release, busy) = hold(explorer.clone(), true);
    while !held(&explorer, true) {
        tokio::task::yield_now().await;
    }
    let queued = tokio::spawn({
        let app = app1.clone();
        async move { call(&app, "POST", "/api/rollouts", Some(rollout)).await }
    });
    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    release.send(()).expect("the worker waits");
    assert!(matches!(busy.await, Ok(Ok(true))));
    let (s, _) = queued.await.expect("the queued rollout finishes");
    assert_eq!(s, StatusCode::OK, "served once the worker was free");
    // A zero deadline: the rollout is stopped and reported, not left running.
    let app2 = app(
        dir.path(),
        Limits {
            timeout_secs: 0,
            ..Limits::default()
        },
    );
    let (s, v) = call(
        &app2,
        "POST",
        "/api/rollouts",
        Some(json!({"level": "train", "method": "mbhp-perfect"})),
    )
    .await;
    assert_eq!(
        (s, error_code(&v)),
        (StatusCode::SERVICE_UNAVAILABLE, "timeout")
    );
}

/// The reacher alone, on its shipped networks, as `sap serve` has it.
fn reacher_app(data: &Path) -> axum::Router {
    let nets = sap_models::reacher::models::Models::load(
        &sap_models::weights::WeightSource::Shipped("reacher"),
        &Default::default(),
    )
    .expect("shipped reacher weights");
    let store = Some(Store::open(data, "reacher").expect("store"));
    let view = ReacherView::new(nets, store).expect("reacher view");
    router(Arc::new(Explorer::new(
        vec![Arc::new(view)],
        Limits::default(),
    )))
}

/// The reacher through the same routes: configurations A-D seen from the
/// side, score maps over a slice of the table (the shipped scorer favours
/// moving towards the goal almost everywhere), the 26 sub-regions of a
/// placed hand summing to its map cell, the x slice changing what is solid,
/// JSON uploads with field-precise problems, the voxel scene, and a SAP
/// rollout that reaches the goal of an uploaded layout zero-shot.
#[tokio::test]
async fn the_reacher_is_served_through_the_same_routes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let app = reacher_app(dir.path());
    let (_, worlds) = call(&app, "GET", "/api/worlds", None).await;
    let w = &worlds[0];
    assert_eq!(w["name"], "reacher");
    assert_eq!(w["models"], json!(["sap"]));
    assert_eq!(w["methods"].as_array().map(Vec::len), Some(8), "{w}");
    assert_eq!(w["slice"], json!([0, 199, 100]));
    assert_eq!(w["arrows"][3], json!([1.0, 1.0]), "+x+y-z: ahead and down");

    let (_, levels) = call(&app, "GET", "/api/levels?world=reacher", None).await;
    let ids: Vec<&str> = levels
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|l| l["id"].as_str())
        .collect();
    assert_eq!(ids, ["A", "B", "C", "D"]);
    let (s, d) = call(&app, "GET", "/api/levels/C?world=reacher", None).await;
    assert_eq!(s, StatusCode::OK, "{d}");
    let text: Vec<&str> = d["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let layout: Value = serde_json::from_str(&text.join("\n")).expect("the layout as JSON");
    assert_eq!(layout["blocks"].as_array().map(Vec::len), Some(3));
    assert_eq!(d["screen"], json!([400, 160, 180]));
    let (s, png, _) = raw(&app, "GET", d["png"].as_str().expect("png"), None, "").await;
    assert_eq!(s, StatusCode::OK);
    let img = image::load_from_memory(&png).expect("a PNG");
    assert_eq!(
        (img.width(), img.height()),
        (400, 400),
        "200 voxels of 2 px"
    );

    // The map: 200 y by 80 z at the start's slice; in free space the
    // shipped scorer's greedy action moves towards the goal.
    let frame = json!({"world": "reacher", "level": "A"});
    let (s, map) = call(&app, "POST", "/api/scores/heatmap", Some(frame.clone())).await;
    assert_eq!(s, StatusCode::OK, "{map}");
    assert_eq!(
        (map["width"].clone(), map["height"].clone()),
        (json!(200), json!(80))
    );
    assert_eq!(map["rect"], json!([0.0, 180.0, 400.0, 160.0]));
    // Scores are null where the hand cannot be, and there only.
    let scores: Vec<f64> = map["scores"]
        .as_array()
        .expect("scores")
        .iter()
        .map(|v| v.as_f64().unwrap_or(f64::NAN))
        .collect();
    assert_eq!(scores.len(), 200 * 80 * 8);
    let greedy: Vec<u64> = map["greedy"]
        .as_array()
        .expect("greedy")
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    let env = sap_envs::reacher::Reacher::paper(&Default::default(), "A").expect("A");
    let solid = |i: usize| env.solid([100, (i % 200) as i32, 109 - (i / 200) as i32]);
    for i in 0..200 * 80 {
        assert_eq!(scores[i * 8].is_nan(), solid(i), "cell {i}");
        assert_eq!(greedy[i] == 255, solid(i), "cell {i}");
    }
    let free: Vec<usize> = (0..200 * 80).filter(|&i| !solid(i)).collect();
    let ahead = free.iter().filter(|&&i| greedy[i] & 2 == 2).count();
    assert!(
        ahead as f64 > 0.9 * free.len() as f64,
        "{ahead} of {} free cells prefer +y",
        free.len()
    );

    // A placed hand: 26 named regions whose sums are its map cell.
    let mut placed = frame.clone();
    placed["x"] = json!(20);
    placed["y"] = json!(60); // z = 109 - 60 = 49
    let (s, r) = call(&app, "POST", "/api/scores/regions", Some(placed.clone())).await;
    assert_eq!(s, StatusCode::OK, "{r}");
    assert_eq!(r["names"].as_array().map(Vec::len), Some(26));
    assert_eq!(r["names"][0], "-x-y-z");
    assert_eq!(r["side"], 5);
    // Region 13 is +x in the hand's own y and z: its box starts 2 voxels behind and reaches 2 above.
    assert_eq!(
        (r["names"][13].clone(), r["corners"][13].clone()),
        (json!("+x"), json!([18, 58]))
    );
    let i = (60 * 200 + 20) * 8;
    for (a, total) in floats(&r["totals"]).iter().enumerate() {
        assert!(
            (total - scores[i + a]).abs() < 1e-4,
            "action {a}: {total} vs {}",
            scores[i + a]
        );
    }
    placed["y"] = json!(75); // z = 34: inside the table
    let (s, e) = call(&app, "POST", "/api/scores/regions", Some(placed.clone())).await;
    assert_eq!(
        (s, e["code"].clone()),
        (StatusCode::UNPROCESSABLE_ENTITY, json!("invalid_request"))
    );
    placed["y"] = json!(80);
    let (s, _) = call(&app, "POST", "/api/scores/regions", Some(placed)).await;
    assert_eq!(
        s,
        StatusCode::UNPROCESSABLE_ENTITY,
        "row 80 is outside the frame"
    );
    let (s, e) = call(
        &app,
        "POST",
        "/api/scores/heatmap",
        Some(json!({"world": "reacher", "level": "A", "slice": 200})),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");

    // Uploads: problems name the field; a block across part of the table
    // is solid in one slice and open in another.
    let bad = json!({"world": "reacher", "name": "bad", "text": r#"{"name": "bad", "blocks": [{"min": [0, 0.6, 0.4], "max": [1.3, 0.65, 2.5]}]}"#});
    let (s, e) = call(&app, "POST", "/api/levels", Some(bad)).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{e}");
    assert_eq!(e["problems"][0]["field"], "blocks[0].max[2]", "{e}");
    let text = r#"{"name": "wall and gap", "blocks": [
        {"min": [0, 0.3, 0.4], "max": [2, 0.35, 0.46]},
        {"min": [0, 0.6, 0.4], "max": [1.3, 0.65, 0.55]}]}"#;
    let (s, up) = call(
        &app,
        "POST",
        "/api/levels",
        Some(json!({"world": "reacher", "name": "gap", "text": text})),
    )
    .await;
    assert_eq!(s, StatusCode::CREATED, "{up}");
    let id = up["id"].as_str().expect("id").to_string();
    let (_, v) = call(
        &app,
        "GET",
        &format!("/api/levels/{id}/voxels?world=reacher"),
        None,
    )
    .await;
    assert_eq!(v["blocks"][1], json!([[0, 60, 40], [130, 65, 55]]), "{v}");
    assert_eq!(
        (
            v["table_top"].clone(),
            v["goal_y"].clone(),
            v["start"].clone()
        ),
        (json!(40), json!(100), json!([100, 10, 42]))
    );
    let at = |slice: i32| json!({"world": "reacher", "level": id, "slice": slice, "x": 62, "y": 109 - 45});
    let (s, _) = call(&app, "POST", "/api/scores/regions", Some(at(100))).await;
    assert_eq!(
        s,
        StatusCode::UNPROCESSABLE_ENTITY,
        "inside the partial block at x = 100"
    );
    let (s, _) = call(&app, "POST", "/api/scores/regions", Some(at(150))).await;
    assert_eq!(s, StatusCode::OK, "beside it at x = 150");
    let (s, e) = call(&app, "GET", "/api/levels/A/voxels?world=nowhere", None).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{e}");
    let (s, _) = call(
        &app,
        "GET",
        "/api/scores/object-grid?world=reacher&object=koopa",
        None,
    )
    .await;
    assert_eq!(s, StatusCode::NOT_FOUND);

    // SAP with the learned dynamics plans in the uploaded layout: it reaches
    // the goal, each chosen plan's first imagined position is where the hand
    // goes, and random gets nowhere near.
    let run = |method: &str| json!({"world": "reacher", "level": id, "method": method, "seed": 1, "samples": 128, "max_steps": 400, "candidates": 2});
    let (s, body) = call(&app, "POST", "/api/rollouts", Some(run("sap"))).await;
    assert_eq!(s, StatusCode::OK, "{body}");
    let r = &body["rollout"];
    let steps = r["steps"].as_array().expect("steps");
    assert_eq!(
        (r["metric"].clone(), r["terminated"].clone()),
        (json!("progress"), json!(true)),
        "{}",
        steps.len()
    );
    assert!(steps.len() < 250, "{} steps", steps.len());
    assert_eq!(r["voxels"].as_array().map(Vec::len), Some(steps.len() + 1));
    // The learned dynamics predicts 99.8% of held-out moves exactly.
    let predicted = steps
        .iter()
        .zip(steps.iter().skip(1))
        .filter(|(now, next)| {
            now["decision"]["candidates"][0]["path"][0] == json!([next["x"], next["y"]])
        })
        .count();
    assert!(
        predicted + 2 >= steps.len() - 1,
        "{predicted} of {} moves as imagined",
        steps.len() - 1
    );
    // Its steps scored from their frames: the side view cut at the hand.
    let maps = check_step_scores(&app, ("reacher", &id, "A"), &body).await;
    let slice = |m: &Value| m["rect"].clone();
    assert_eq!(
        slice(&maps[0]),
        slice(&maps[3]),
        "the same picture rectangle"
    );
    let (_, random) = call(&app, "POST", "/api/rollouts", Some(run("random"))).await;
    let progress = random["rollout"]["result"].as_f64().expect("result");
    assert!(progress < 0.3, "random progress {progress} m");
}

/// Evaluation reports under the run folder: listed, served parsed, and
/// nothing else (no such name, a file that is not a report, no folder).
#[tokio::test]
async fn reports_under_the_run_folder_are_listed_and_served() {
    let dir = tempfile::tempdir().expect("tempdir");
    let eval = dir.path().join("grid/eval");
    std::fs::create_dir_all(&eval).expect("dir");
    let row = json!({"env": "gridworld", "method": "sap", "level": "test-1", "split": "test",
        "episodes": 10, "metric": "return", "mean": 1.25, "ci95_low": 0.5, "ci95_high": 2.0});
    std::fs::write(eval.join("report.json"), json!({"rows": [row]}).to_string()).expect("write");
    std::fs::create_dir_all(dir.path().join("bad")).expect("dir");
    std::fs::write(dir.path().join("bad/report.json"), "{\"rows\": 3}").expect("write");
    let with = router(Arc::new(
        Explorer::new(vec![], Limits::default()).with_runs(dir.path().to_path_buf()),
    ));
    let (s, list) = call(&with, "GET", "/api/reports", None).await;
    assert_eq!(s, StatusCode::OK);
    let paths: Vec<&str> = list
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|r| r["path"].as_str())
        .collect();
    assert_eq!(paths, ["bad", "grid/eval"]);
    let (s, r) = call(&with, "GET", "/api/reports/report?path=grid/eval", None).await;
    assert_eq!((s, r["rows"][0].clone()), (StatusCode::OK, row));
    let (s, e) = call(&with, "GET", "/api/reports/report?path=bad", None).await;
    assert_eq!(
        (s, error_code(&e)),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid_request")
    );
    let (s, _) = call(&with, "GET", "/api/reports/report?path=../etc", None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    let without = router(Arc::new(Explorer::new(vec![], Limits::default())));
    let (s, list) = call(&without, "GET", "/api/reports", None).await;
    assert_eq!((s, list), (StatusCode::OK, json!([])));
    let (s, _) = call(&without, "GET", "/api/reports/report?path=grid/eval", None).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
}

/// A world the server knows but cannot serve (the real game without its ROM)
/// is listed with what would enable it, and naming it says so instead of
/// answering about another world.
#[tokio::test]
async fn an_unavailable_world_says_how_to_enable_it() {
    let why = "it needs the Super Mario Bros ROM";
    let app = router(Arc::new(
        Explorer::new(vec![], Limits::default()).with_unavailable(vec![
            sap_server::explorer::Unavailable {
                name: "nes".into(),
                why: why.into(),
            },
        ]),
    ));
    let (s, list) = call(&app, "GET", "/api/worlds/unavailable", None).await;
    assert_eq!(
        (s, list),
        (StatusCode::OK, json!([{"name": "nes", "why": why}]))
    );
    let (s, e) = call(&app, "GET", "/api/levels?world=nes", None).await;
    assert_eq!((s, error_code(&e)), (StatusCode::NOT_FOUND, "not_found"));
    assert_eq!(
        e["message"],
        format!("world `nes` is not served here: {why}")
    );
    let (_, e) = call(&app, "GET", "/api/levels?world=zzz", None).await;
    assert!(
        e["message"]
            .as_str()
            .expect("message")
            .starts_with("no world `zzz`")
    );
}

/// The gridworld's hidden rewards beside its shipped scorer's learned ones:
/// the rank correlation the training run measured, every cell's category;
/// a world without hidden rewards says so.
#[tokio::test]
async fn the_gridworld_shows_its_hidden_rewards_beside_the_learned_ones() {
    let dir = tempfile::tempdir().expect("tempdir");
    let app = app(dir.path(), Limits::default());
    let (s, t) = call(
        &app,
        "GET",
        "/api/scores/truth?world=gridworld&level=train&model=sap",
        None,
    )
    .await;
    assert_eq!(s, StatusCode::OK, "{t}");
    let run = crate::common::json(&format!(
        "{}/../models/weights/gridworld/run.json",
        env!("CARGO_MANIFEST_DIR")
    ));
    let trained = crate::common::f(&run["metrics"]["sap"], "category_spearman_train");
    assert!(
        (crate::common::f(&t, "spearman") - trained).abs() < 1e-9,
        "{t}"
    );
    assert_eq!(t["hidden"].as_array().map(Vec::len), Some(16));
    assert_eq!(t["learned"].as_array().map(Vec::len), Some(16));
    let cells = t["cells"].as_array().expect("cells");
    assert_eq!(cells.len(), 64);
    assert!(
        cells
            .iter()
            .all(|c| c.is_null() || c.as_u64().is_some_and(|c| c < 16))
            && cells.iter().any(Value::is_u64),
        "{t}"
    );
    let (s, e) = call(&app, "GET", "/api/scores/truth?level=train", None).await;
    assert_eq!((s, error_code(&e)), (StatusCode::NOT_FOUND, "not_found"));
}

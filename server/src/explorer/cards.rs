//! Model cards: what each loaded network was trained on and how well it fit,
//! read from its checkpoint and the run folder beside it (`run.json`,
//! `config.toml`, `exploration.json`), so the page can say where a score
//! comes from.

use sap_models::weights::WeightSource;
use serde::Serialize;
use serde_json::{Value, json};
use utoipa::ToSchema;

/// One network's provenance. Fields a checkpoint's folder does not record are absent.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct ModelCard {
    pub world: String,
    /// The network (`sap`, `dynamics`, ...), as its checkpoint file is named.
    pub network: String,
    /// Where it was loaded from (a folder, or the shipped weights).
    pub source: String,
    /// The level its training data came from (absent where the checkpoint
    /// does not record it: the gridworld's and the reacher's scorers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The training data: its size and the exploration policy's config.
    #[schema(value_type = Object)]
    pub data: Value,
    /// The training budget: the trainer's config as the checkpoint keeps it.
    #[schema(value_type = Object)]
    pub budget: Value,
    /// The fit: the training report (final loss, fit RMSE or hold-out
    /// figures, the loss curve and, when held out, the hold-out curve).
    #[schema(value_type = Object)]
    pub fit: Value,
    /// What the training run measured of it (`run.json`'s metrics: fit RMSE,
    /// hold-out figures, the gridworld's rank correlation with the hidden rewards).
    #[schema(value_type = Object)]
    pub measured: Value,
    /// The git revision of the `sap` that trained it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub revision: Option<String>,
    /// FNV-1a 64 of the run's `config.toml`: equal digests, equal configs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config_digest: Option<String>,
}

/// The card of each of `networks` that `source` holds, in that order.
pub fn cards(world: &str, source: &WeightSource, networks: &[&str]) -> Vec<ModelCard> {
    let json_file = |name: &str| -> Option<Value> {
        let f = source.file(name).ok()??;
        serde_json::from_slice(&f.bytes).ok()
    };
    let run = json_file("run.json").unwrap_or(Value::Null);
    let exploration = json_file(sap_models::platformer::models::EXPLORATION_FILE);
    let digest = source
        .file("config.toml")
        .ok()
        .flatten()
        .map(|f| format!("{:016x}", fnv1a(&f.bytes)));
    let mut data = json!({});
    if let Some(explore) = run["config"].get("explore") {
        data["policy"] = explore.clone();
        if let Some(n) = explore.get("trajectories") {
            data["trajectories"] = n.clone();
        }
    }
    if let Some(e) = &exploration {
        if let Some(d) = e["distances"].as_array() {
            let mean = d.iter().filter_map(Value::as_f64).sum::<f64>() / d.len().max(1) as f64;
            data["trajectories"] = json!(d.len());
            data["mean_distance"] = json!(mean);
        }
        data["level"] = e["level"].clone();
    }
    networks
        .iter()
        .filter_map(|&net| {
            let (_, meta) = source.checkpoint(net).ok()??;
            let text = |k: &str| meta[k].as_str().map(str::to_string);
            Some(ModelCard {
                world: world.to_string(),
                network: net.to_string(),
                source: source.label(),
                level: text("level"),
                seed: meta["seed"].as_u64(),
                data: data.clone(),
                budget: meta["train"].clone(),
                fit: meta["report"].clone(),
                measured: run["metrics"][net].clone(),
                revision: run["git_revision"].as_str().map(str::to_string),
                config_digest: digest.clone(),
            })
        })
        .collect()
}

/// 64-bit FNV-1a: a stable digest with no dependency.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_card_says_what_the_shipped_platformer_scorer_was_trained_on() {
        let source = WeightSource::Shipped("platformer");
        let c = cards("platformer", &source, &["sap", "bc", "dynamics"]);
        assert_eq!(
            c.iter().map(|c| c.network.as_str()).collect::<Vec<_>>(),
            ["sap", "dynamics"],
            "only the networks shipped"
        );
        let sap = &c[0];
        assert_eq!(
            (sap.level.as_deref(), sap.seed),
            (Some("mario-1-1"), Some(3))
        );
        assert_eq!(sap.data["trajectories"], 3000);
        assert_eq!(sap.budget["iterations"], 1500);
        assert!(sap.fit["fit_rmse"].as_f64().is_some_and(|r| r > 0.0));
        assert!(sap.fit["curve"].as_array().is_some_and(|c| c.len() > 10));
        assert!(sap.revision.as_deref().is_some_and(|r| r.len() >= 7));
        assert_eq!(sap.config_digest.as_deref().map(str::len), Some(16));
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}

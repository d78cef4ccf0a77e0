//! Where checkpoints live and how they are stored on disk.
//!
//! A checkpoint is written as safetensors, the format PyTorch, JAX and numpy
//! users open with one call: every `weight` and `bias` array is a float32
//! tensor named by its path in the checkpoint (`params.c1.weight`), shaped as
//! the layer uses it (`[d_input, d_output]` for a linear layer, `[c_out, c_in,
//! 3, 3]` for a convolution), and every other field (format, configs, seed,
//! training report) is a metadata entry holding that field's JSON. Reading
//! puts the tensors back in place, so the file loads to the same struct as the
//! older JSON checkpoints, which are still read.
//!
//! The shipped weights (`models/weights/`) are compiled into the binary, so a
//! `sap` installed anywhere finds them.

use crate::error::{Error, Result, WeightsError};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Serialize, de::DeserializeOwned};
use serde_json::{Map, Value};
use std::borrow::Cow;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub const SAFETENSORS: &str = "safetensors";

/// Where a run's checkpoint files are read from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WeightSource {
    /// A `sap train` output folder.
    Dir(PathBuf),
    /// A world's shipped weights (`gridworld`, `platformer`, `reacher`,
    /// `nes`: networks, not the game's ROM), compiled into the binary.
    Shipped(&'static str),
}

macro_rules! shipped {
    ($($world:literal: [$($file:literal),+]),+ $(,)?) => {
        /// `(world, file, bytes)` of every shipped weights file.
        const SHIPPED: &[(&str, &str, &[u8])] = &[$($(
            ($world, $file, include_bytes!(concat!("../weights/", $world, "/", $file))),
        )+)+];
    };
}

// Each world's networks, and the run's record and config for its model cards.
shipped! {
    "gridworld": ["sap.safetensors", "sap-nospatial.safetensors", "run.json", "config.toml"],
    "platformer": ["sap.safetensors", "dynamics.safetensors", "exploration.json", "run.json", "config.toml"],
    "reacher": ["sap.safetensors", "dynamics.safetensors", "rudder.safetensors", "run.json", "config.toml"],
    "nes": ["sap.safetensors", "dynamics.safetensors", "exploration.json", "run.json", "config.toml"],
}

/// A file the source holds: its name for messages and its bytes.
#[derive(Debug)]
pub struct SourceFile {
    pub label: String,
    pub bytes: Cow<'static, [u8]>,
}

impl WeightSource {
    /// `dir`, or the shipped weights of `world` when `dir` is `None`.
    pub fn or_shipped(dir: Option<&Path>, world: &'static str) -> Self {
        dir.map_or(Self::Shipped(world), |d| Self::Dir(d.to_path_buf()))
    }

    /// How messages name this source.
    pub fn label(&self) -> String {
        match self {
            Self::Dir(d) => d.display().to_string(),
            Self::Shipped(w) => format!("the shipped {w} weights"),
        }
    }

    /// The file `name`, if the source holds it.
    pub fn file(&self, name: &str) -> Result<Option<SourceFile>, WeightsError> {
        match self {
            Self::Dir(dir) => {
                let path = dir.join(name);
                let label = path.display().to_string();
                match std::fs::read(&path) {
                    Ok(b) => Ok(Some(SourceFile {
                        label,
                        bytes: Cow::Owned(b),
                    })),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                    Err(e) => Err(WeightsError::Io(label, e)),
                }
            }
            Self::Shipped(world) => Ok(SHIPPED
                .iter()
                .find(|(w, f, _)| w == world && *f == name)
                .map(|(w, f, b)| SourceFile {
                    label: format!("<shipped>/{w}/{f}"),
                    bytes: Cow::Borrowed(*b),
                })),
        }
    }

    /// Checkpoint `stem` as JSON: `stem.safetensors`, else the older `stem.json`.
    pub fn checkpoint(&self, stem: &str) -> Result<Option<(String, Value)>, WeightsError> {
        if let Some(f) = self.file(&format!("{stem}.{SAFETENSORS}"))? {
            let value = decode(&f.bytes)
                .map_err(|e| WeightsError::Format(f.label.clone(), e.to_string()))?;
            return Ok(Some((f.label, value)));
        }
        match self.file(&format!("{stem}.json"))? {
            Some(f) => {
                let value = serde_json::from_slice(&f.bytes)
                    .map_err(|e| WeightsError::Format(f.label.clone(), e.to_string()))?;
                Ok(Some((f.label, value)))
            }
            None => Ok(None),
        }
    }
}

/// Typed checkpoint `stem` from `source`, if present.
pub fn read<T: DeserializeOwned>(
    source: &WeightSource,
    stem: &str,
) -> Result<Option<(String, T)>, WeightsError> {
    let Some((label, value)) = source.checkpoint(stem)? else {
        return Ok(None);
    };
    let t = serde_json::from_value(value)
        .map_err(|e| WeightsError::Format(label.clone(), e.to_string()))?;
    Ok(Some((label, t)))
}

/// Writes `value` as `dir/stem.safetensors` (through a temporary file, so a
/// failed write leaves any earlier checkpoint whole).
pub fn write<T: Serialize>(value: &T, dir: &Path, stem: &str) -> Result<PathBuf, WeightsError> {
    let path = dir.join(format!("{stem}.{SAFETENSORS}"));
    let label = path.display().to_string();
    let json = serde_json::to_value(value)
        .map_err(|e| WeightsError::Format(label.clone(), e.to_string()))?;
    let bytes = encode(json).map_err(|e| WeightsError::Format(label.clone(), e.to_string()))?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(|e| WeightsError::Io(label.clone(), e))?;
    std::fs::rename(&tmp, &path).map_err(|e| WeightsError::Io(label, e))?;
    Ok(path)
}

/// Keys whose float arrays become tensors.
const TENSOR_KEYS: [&str; 2] = ["weight", "bias"];

/// A checkpoint's JSON as safetensors bytes.
pub fn encode(mut value: Value) -> Result<Vec<u8>> {
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = vec![];
    take_tensors(&mut value, "", &mut tensors)?;
    let Value::Object(top) = value else {
        return Err(Error::data("a checkpoint is a JSON object"));
    };
    let metadata: HashMap<String, String> =
        top.into_iter().map(|(k, v)| (k, v.to_string())).collect();
    let views = tensors
        .iter()
        .map(|(name, shape, data)| {
            TensorView::new(Dtype::F32, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| Error::data(format!("{name}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize(views, Some(metadata)).map_err(Error::internal)
}

/// Safetensors bytes (as [`encode`] writes them) back to the checkpoint's JSON.
pub fn decode(bytes: &[u8]) -> Result<Value> {
    let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| Error::data(e.to_string()))?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| Error::data(e.to_string()))?;
    let mut top = Map::new();
    for (k, v) in meta.metadata().iter().flatten() {
        let v = serde_json::from_str(v).map_err(|e| Error::data(format!("metadata `{k}`: {e}")))?;
        top.insert(k.clone(), v);
    }
    let mut value = Value::Object(top);
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(Error::data(format!(
                "{name}: {:?}, expected F32",
                view.dtype()
            )));
        }
        let floats: Vec<Value> = view
            .data()
            .chunks_exact(4)
            .map(|c| {
                // Through the shortest decimal that reads back as this f32:
                // the number a JSON checkpoint's text gives.
                let x = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                let x: f64 = x.to_string().parse().unwrap_or(f64::NAN);
                serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
            })
            .collect();
        put(&mut value, &name, Value::Array(floats))?;
    }
    Ok(value)
}

/// Moves every `weight`/`bias` float array out of `value` (its place left
/// empty), with its dotted path and the shape its layer uses.
fn take_tensors(
    value: &mut Value,
    path: &str,
    out: &mut Vec<(String, Vec<usize>, Vec<u8>)>,
) -> Result<()> {
    let join = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match value {
        Value::Object(map) => {
            let dims = |k: &str| map.get(k).and_then(Value::as_u64).map(|d| d as usize);
            let (linear, conv) = (
                dims("d_input").zip(dims("d_output")),
                dims("c_out").zip(dims("c_in")),
            );
            for key in TENSOR_KEYS {
                let Some(Value::Array(xs)) = map.get(key) else {
                    continue;
                };
                let mut data = Vec::with_capacity(xs.len() * 4);
                for x in xs {
                    let x = x
                        .as_f64()
                        .ok_or_else(|| Error::data(format!("{}: not a number", join(key))))?;
                    data.extend_from_slice(&(x as f32).to_le_bytes());
                }
                let n = xs.len();
                let shape = match (key, linear, conv) {
                    ("weight", Some((i, o)), _) if i * o == n => vec![i, o],
                    ("weight", _, Some((o, i))) if o * i * 9 == n => vec![o, i, 3, 3],
                    ("weight", _, Some((o, i))) if o * i * 27 == n => vec![o, i, 3, 3, 3],
                    _ => vec![n],
                };
                out.push((join(key), shape, data));
                map.insert(key.to_string(), Value::Array(vec![]));
            }
            for (k, v) in map.iter_mut() {
                if !TENSOR_KEYS.contains(&k.as_str()) {
                    take_tensors(v, &join(k), out)?;
                }
            }
        }
        Value::Array(items) => {
            for (i, v) in items.iter_mut().enumerate() {
                take_tensors(v, &join(&i.to_string()), out)?;
            }
        }
        _ => {}
    }
    Ok(())
}

/// Sets the field at dotted `path` (objects by key, arrays by index).
fn put(value: &mut Value, path: &str, leaf: Value) -> Result<()> {
    let mut at = value;
    for part in path.split('.') {
        at = match at {
            Value::Object(map) => map.get_mut(part).ok_or_else(|| {
                Error::data(format!("tensor {path}: no field `{part}` in the metadata"))
            })?,
            Value::Array(items) => part
                .parse::<usize>()
                .ok()
                .and_then(|i| items.get_mut(i))
                .ok_or_else(|| {
                    Error::data(format!("tensor {path}: no item `{part}` in the metadata"))
                })?,
            _ => {
                return Err(Error::data(format!(
                    "tensor {path}: `{part}` is not a container"
                )));
            }
        };
    }
    *at = leaf;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// As a JSON checkpoint's text reads.
    fn checkpoint() -> Value {
        let conv: Vec<String> = (0..18)
            .map(|i| (i as f32 * 0.1 - 0.7).to_string())
            .collect();
        let text = format!(
            r#"{{"format": "sap-net", "seed": 7, "train": {{"lr": 0.001, "hidden": [32, 16]}},
            "params": {{
                "convs": [{{"c_in": 1, "c_out": 2, "weight": [{}], "bias": [0.5, -1e-7]}}],
                "fc": {{"d_input": 2, "d_output": 3, "weight": [1, 2.5, 3, 4, 5, {}],
                        "bias": [0, 1, 2]}}}}}}"#,
            conv.join(", "),
            f32::MIN_POSITIVE
        );
        serde_json::from_str(&text).expect("valid JSON")
    }

    #[test]
    fn a_checkpoint_round_trips_to_the_bit_with_layer_shapes() {
        let v = checkpoint();
        let bytes = encode(v.clone()).expect("encodes");
        let back = decode(&bytes).expect("decodes");
        // Integers in weight arrays come back as floats; every value is the same f32.
        let floats = |v: &Value| -> [Vec<f32>; 3] {
            let at = |x: &Value| serde_json::from_value(x.clone()).expect("floats");
            let p = &v["params"];
            [
                at(&p["fc"]["weight"]),
                at(&p["convs"][0]["weight"]),
                at(&p["convs"][0]["bias"]),
            ]
        };
        assert_eq!(floats(&back), floats(&v));
        assert_eq!(back["params"]["convs"][0]["c_out"], 2);
        assert_eq!((&back["train"], &back["seed"]), (&v["train"], &v["seed"]));
        let st = SafeTensors::deserialize(&bytes).expect("safetensors");
        let shape = |n: &str| st.tensor(n).expect(n).shape().to_vec();
        assert_eq!(shape("params.convs.0.weight"), [2, 1, 3, 3]);
        assert_eq!(shape("params.fc.weight"), [2, 3]);
        assert_eq!(shape("params.fc.bias"), [3]);
        let (_, meta) = SafeTensors::read_metadata(&bytes).expect("header");
        let meta = meta.metadata().clone().expect("metadata");
        assert_eq!(meta["train"], r#"{"hidden":[32,16],"lr":0.001}"#);
        assert_eq!(meta["seed"], "7");
    }

    #[test]
    fn damaged_files_are_errors_not_panics() {
        let bytes = encode(checkpoint()).expect("encodes");
        for cut in [0, 7, 8, 40, bytes.len() - 1] {
            assert!(decode(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        assert!(decode(b"{\"format\": 1}").is_err());
        assert!(encode(json!([1, 2])).is_err());
    }

    #[test]
    fn a_folder_prefers_safetensors_and_still_reads_json() {
        let dir = tempfile::tempdir().expect("tmp");
        let src = WeightSource::Dir(dir.path().to_path_buf());
        assert!(src.checkpoint("sap").expect("no error").is_none());
        std::fs::write(dir.path().join("sap.json"), r#"{"seed": 1}"#).expect("write");
        assert_eq!(
            src.checkpoint("sap").expect("ok").expect("json").1,
            json!({"seed": 1})
        );
        write(&json!({"seed": 2}), dir.path(), "sap").expect("write");
        assert_eq!(
            src.checkpoint("sap").expect("ok").expect("st").1,
            json!({"seed": 2})
        );
        std::fs::write(dir.path().join("bad.safetensors"), b"nonsense").expect("write");
        assert!(src.checkpoint("bad").is_err());
    }

    #[test]
    fn every_shipped_file_is_embedded() {
        for (world, file, bytes) in SHIPPED {
            let src = WeightSource::Shipped(world);
            assert_eq!(
                src.file(file).expect("ok").expect("present").bytes.len(),
                bytes.len()
            );
            if let Some(stem) = file.strip_suffix(".safetensors") {
                assert!(
                    src.checkpoint(stem).expect("decodes").is_some(),
                    "{world}/{file}"
                );
            }
        }
        assert!(
            WeightSource::Shipped("platformer")
                .file("bc.safetensors")
                .expect("ok")
                .is_none()
        );
    }
}

//! Rewrites older JSON checkpoints as safetensors beside them (the JSON
//! files still load; this is for sharing a run with Python users):
//!
//! cargo run --release -p sap-models --example to_safetensors -- runs/m/sap.json ...

use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files: Vec<String> = std::env::args().skip(1).collect();
    if files.is_empty() {
        return Err("usage: to_safetensors CHECKPOINT.json ...".into());
    }
    for f in files {
        let path = Path::new(&f);
        let value: serde_json::Value = serde_json::from_slice(&std::fs::read(path)?)?;
        if value.get("format").and_then(|f| f.as_str()).is_none() {
            return Err(format!("{f}: not a checkpoint (no `format` field)").into());
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let stem = path.file_stem().ok_or("no file name")?.to_string_lossy();
        let out = sap_models::weights::write(&value, dir, &stem)?;
        // What was written must read back as what was read.
        let back = sap_models::weights::decode(&std::fs::read(&out)?)?;
        if back != value {
            return Err(format!("{}: does not read back as {f}", out.display()).into());
        }
        println!("{}", out.display());
    }
    Ok(())
}

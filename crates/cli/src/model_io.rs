//! Reading and writing datasets and model files, with errors that name the file.

use std::path::Path;

use anyhow::{Context, Result};
use softctl_core::dataset::Dataset;
use softctl_core::model::{LearnedModel, ModelFile, check_header};

/// Reads and validates a dataset CSV.
pub fn read_dataset(path: &Path) -> Result<(Dataset, Vec<u8>)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let text = std::str::from_utf8(&bytes)
        .with_context(|| format!("{} is not UTF-8 text", path.display()))?;
    let data = Dataset::parse_csv(&path.display().to_string(), text, softctl_core::DT)?;
    Ok((data, bytes))
}

/// Hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Writes a model file as pretty JSON.
pub fn write_model(path: &Path, model: &ModelFile) -> Result<()> {
    let text = serde_json::to_string_pretty(model)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// Reads a model file: format and version first, then every field, shape and value.
pub fn read_model(path: &Path) -> Result<(ModelFile, LearnedModel)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    check_header(
        value.get("format").and_then(|v| v.as_str()),
        value.get("version").and_then(|v| v.as_u64()),
    )
    .with_context(|| path.display().to_string())?;
    let file: ModelFile = serde_json::from_value(value)
        .with_context(|| format!("{} is not a valid model file", path.display()))?;
    let model = file
        .to_runtime()
        .with_context(|| path.display().to_string())?;
    Ok((file, model))
}

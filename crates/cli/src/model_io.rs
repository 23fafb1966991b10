//! Reading and writing datasets and model files, with errors that name the file.

use std::path::Path;

use anyhow::{Context, Result};
use softctl_core::dataset::Dataset;
use softctl_core::model::{LearnedModel, MODEL_VERSION, ModelError, ModelFile, check_header};

/// Reads and validates a dataset CSV.
pub fn read_dataset(path: &Path) -> Result<(Dataset, Vec<u8>)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        // name the line, as every other dataset error does
        let at = e.valid_up_to();
        let line = 1 + bytes[..at].iter().filter(|&&b| b == b'\n').count();
        anyhow::anyhow!(
            "{} line {line}: not UTF-8 text (invalid byte 0x{:02x} at byte offset {at})",
            path.display(),
            bytes[at]
        )
    })?;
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

/// Writes a model file as pretty JSON; refuses (and writes nothing) if any number in it is
/// not finite, which JSON would turn into `null`.
pub fn write_model(path: &Path, model: &ModelFile) -> Result<()> {
    model
        .check_finite()
        .with_context(|| format!("refusing to write {}", path.display()))?;
    let text = serde_json::to_string_pretty(model)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// Reads a model file: format and version first, then every field, shape and value.
pub fn read_model(path: &Path) -> Result<(ModelFile, LearnedModel)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let format = value.get("format").and_then(|v| v.as_str());
    let version = value.get("version");
    let in_file = || path.display().to_string();
    // the format first, then the version: a version that is there but is not a whole number
    // (1.5, "1") is named as found rather than as a missing one
    check_header(format, Some(u64::from(MODEL_VERSION))).with_context(in_file)?;
    if let Some(v) = version.filter(|v| v.as_u64().is_none()) {
        return Err(ModelError::BadVersion {
            found: format!("`version` is {v}"),
            supported: MODEL_VERSION,
        })
        .with_context(in_file);
    }
    check_header(format, version.and_then(|v| v.as_u64())).with_context(in_file)?;
    let file: ModelFile = serde_json::from_value(value)
        .with_context(|| format!("{} is not a valid model file", path.display()))?;
    let model = file
        .to_runtime()
        .with_context(|| path.display().to_string())?;
    Ok((file, model))
}

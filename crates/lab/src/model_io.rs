//! Reading and writing datasets and model files, with errors that name the file.

use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::Vector3;
use softctl_core::identify::dataset::{Dataset, DatasetError};
use softctl_core::model::LearnedModel;

/// What identification takes from a dataset's sidecar `<file>.meta.json`, when there is
/// one (older sidecars lack some fields).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DatasetMeta {
    /// The plant's period, s.
    pub dt: Option<f64>,
    /// The plant's pressure limit, kPa.
    pub p_max: Option<f64>,
    /// The rest pose measured before the first command, mm.
    pub rest: Option<Vector3<f64>>,
}

/// Reads the sidecar of `csv` (absent or unreadable: all fields `None`; a field of the
/// wrong type is an error naming it).
pub fn read_meta(csv: &Path) -> Result<DatasetMeta> {
    let path = crate::collect::meta_path(csv);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(DatasetMeta::default());
    };
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let number = |name: &str| -> Result<Option<f64>> {
        match v.get(name) {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(x) => match x.as_f64().filter(|x| x.is_finite() && *x > 0.0) {
                Some(x) => Ok(Some(x)),
                None => anyhow::bail!(
                    "{}: field `{name}` is not a positive number ({x})",
                    path.display()
                ),
            },
        }
    };
    let rest = match v.get("rest") {
        None | Some(serde_json::Value::Null) => None,
        Some(r) => {
            let a: [f64; 3] = serde_json::from_value(r.clone()).with_context(|| {
                format!("{}: field `rest` is not [x, y, z] in mm", path.display())
            })?;
            if !a.iter().all(|x| x.is_finite()) {
                anyhow::bail!("{}: field `rest` is not finite", path.display());
            }
            Some(Vector3::from(a))
        }
    };
    Ok(DatasetMeta {
        dt: number("dt")?,
        p_max: number("p_max")?,
        rest,
    })
}

/// Reads and validates a dataset CSV, at the period its sidecar names (or, without one, the
/// spacing of its first two rows), with the sidecar's facts.
pub fn read_dataset(path: &Path) -> Result<(Dataset, Vec<u8>, DatasetMeta)> {
    use crate::limits::{MAX_DATASET_BYTES, MAX_HEADER_BYTES};
    use std::io::BufRead;
    let meta = read_meta(path)?;
    let name = path.display().to_string();
    // the header first: a file that is not a dataset is named by its first line, not read
    // whole (nor, beyond the size bound, read at all)
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut head = Vec::new();
    std::io::Read::take(std::io::BufReader::new(&file), MAX_HEADER_BYTES)
        .read_until(b'\n', &mut head)
        .with_context(|| format!("cannot read {}", path.display()))?;
    if !head.ends_with(b"\n") && head.len() as u64 >= MAX_HEADER_BYTES {
        anyhow::bail!(
            "{name} line 1: no line break in its first {MAX_HEADER_BYTES} bytes: not a dataset (its header is `{}`)",
            softctl_core::identify::dataset::HEADER
        );
    }
    let head = crate::limits::utf8(path, &head)?;
    let dt = meta.dt.unwrap_or(softctl_core::DT);
    match Dataset::parse_csv(&name, head, dt) {
        Ok(_) | Err(DatasetError::NoRows { .. }) => {}
        Err(e) => return Err(e.into()),
    }
    let bytes = crate::limits::read_bytes(path, MAX_DATASET_BYTES)?;
    let text = crate::limits::utf8(path, &bytes)?;
    let data = match meta.dt {
        Some(dt) => Dataset::parse_csv(&name, text, dt)?,
        None => Dataset::parse_csv_any_period(&name, text)?,
    };
    Ok((data, bytes, meta))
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
pub fn write_model(path: &Path, model: &LearnedModel) -> Result<()> {
    let text = model
        .to_json()
        .with_context(|| format!("refusing to write {}", path.display()))?;
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Reads a model file: format and version first, then every field, shape and value.
pub fn read_model(path: &Path) -> Result<LearnedModel> {
    let text = crate::limits::read_text(path, crate::limits::MAX_TEXT_BYTES)?;
    LearnedModel::from_json(&text).with_context(|| path.display().to_string())
}

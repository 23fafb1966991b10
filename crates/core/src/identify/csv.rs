//! The strict CSV reading shared by the dataset (`t,P1_cmd,…,z`) and path (`t,x,y,z`)
//! files: a header that must name every required column once (in any order, extra columns
//! allowed), rows with the header's field count, and finite numbers. Every problem names
//! the file, the line and the column.

/// What is wrong with a CSV file, at the level of its shape and numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvError {
    /// No header at all.
    #[error("{file}: empty file, expected the header `{header}`")]
    Empty {
        /// File name.
        file: String,
        /// The expected header.
        header: &'static str,
    },
    /// A required column is absent from the header.
    #[error("{file} line 1: missing column `{name}` (the header must be `{header}`)")]
    MissingColumn {
        /// File name.
        file: String,
        /// The absent column.
        name: &'static str,
        /// The expected header.
        header: &'static str,
    },
    /// The header names a column twice.
    #[error("{file} line 1: column `{name}` appears twice")]
    DuplicateColumn {
        /// File name.
        file: String,
        /// The repeated column.
        name: String,
    },
    /// A row with another number of fields than the header.
    #[error("{file} line {line}: {found} fields, the header has {expected}")]
    FieldCount {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Fields in the row.
        found: usize,
        /// Fields in the header.
        expected: usize,
    },
    /// A field that does not parse as a number.
    #[error("{file} line {line}, column {column}: `{value}` is not a number")]
    NotANumber {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The text found (at most 40 characters).
        value: String,
    },
    /// A finite number far outside anything physical (an overflowing value, a unit error).
    #[error(
        "{file} line {line}, column {column}: {value:e} {unit} is absurd (|{column}| must be at most {bound:e} {unit})"
    )]
    Absurd {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The value.
        value: f64,
        /// The largest magnitude accepted, in `unit`.
        bound: f64,
        /// The column's unit (`mm`, `kPa`, `s`).
        unit: &'static str,
    },
    /// NaN or infinity.
    #[error("{file} line {line}, column {column}: {value} is not a finite number")]
    NotFinite {
        /// File name.
        file: String,
        /// 1-based line.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The value.
        value: f64,
    },
}

/// The non-blank lines of `text` with their 1-based numbers, `\r` removed, after a leading
/// UTF-8 byte-order mark (which spreadsheet programs write) is dropped.
pub(crate) fn lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.strip_prefix('\u{feff}')
        .unwrap_or(text)
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty())
}

/// A parsed header: where each required column is, and how many fields a row has.
#[derive(Debug, Clone)]
pub(crate) struct Header {
    /// Position of each required column, in the order asked for.
    pub index: Vec<usize>,
    /// Number of fields of the header.
    pub fields: usize,
}

/// Reads the header line (the first non-blank one, or `None` for an empty file).
pub(crate) fn header(
    file: &str,
    first: Option<(usize, &str)>,
    columns: &[&'static str],
    expected: &'static str,
) -> Result<Header, CsvError> {
    let Some((_, line)) = first else {
        return Err(CsvError::Empty {
            file: file.to_owned(),
            header: expected,
        });
    };
    let names: Vec<&str> = line.split(',').map(str::trim).collect();
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(CsvError::DuplicateColumn {
                file: file.to_owned(),
                name: (*n).to_owned(),
            });
        }
    }
    let index = columns
        .iter()
        .map(|col| {
            names
                .iter()
                .position(|n| n == col)
                .ok_or(CsvError::MissingColumn {
                    file: file.to_owned(),
                    name: col,
                    header: expected,
                })
        })
        .collect::<Result<_, _>>()?;
    Ok(Header {
        index,
        fields: names.len(),
    })
}

/// Splits a row into `out` (trimmed fields), checking the field count.
pub(crate) fn split<'a>(
    file: &str,
    line: usize,
    row: &'a str,
    header: &Header,
    out: &mut Vec<&'a str>,
) -> Result<(), CsvError> {
    split_fields(file, line, row, header.fields, out)
}

/// Splits a row into `out` (trimmed fields), checking that there are `fields` of them.
pub(crate) fn split_fields<'a>(
    file: &str,
    line: usize,
    row: &'a str,
    fields: usize,
    out: &mut Vec<&'a str>,
) -> Result<(), CsvError> {
    out.clear();
    out.extend(row.split(',').map(str::trim));
    if out.len() != fields {
        return Err(CsvError::FieldCount {
            file: file.to_owned(),
            line,
            found: out.len(),
            expected: fields,
        });
    }
    Ok(())
}

/// A finite number, or `None` for an empty field.
pub(crate) fn number(
    file: &str,
    line: usize,
    column: &'static str,
    raw: &str,
) -> Result<Option<f64>, CsvError> {
    if raw.is_empty() {
        return Ok(None);
    }
    let value: f64 = raw.parse().map_err(|_| CsvError::NotANumber {
        file: file.to_owned(),
        line,
        column,
        value: raw.chars().take(40).collect(),
    })?;
    if !value.is_finite() {
        return Err(CsvError::NotFinite {
            file: file.to_owned(),
            line,
            column,
            value,
        });
    }
    Ok(Some(value))
}

/// `value` (of `column`, in `unit`), or [`CsvError::Absurd`] if its magnitude exceeds
/// `bound`.
pub(crate) fn plausible(
    file: &str,
    line: usize,
    column: &'static str,
    value: f64,
    bound: f64,
    unit: &'static str,
) -> Result<f64, CsvError> {
    if value.abs() <= bound {
        Ok(value)
    } else {
        Err(CsvError::Absurd {
            file: file.to_owned(),
            line,
            column,
            value,
            bound,
            unit,
        })
    }
}

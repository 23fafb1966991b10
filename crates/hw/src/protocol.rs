//! The JSON-lines messages of the external plant protocol (docs/conventions.md, "The exec-plant
//! protocol"; `docs/protocol.md` for lab users) and their validation.
//!
//! One JSON object per line, discriminated by its `"type"` field:
//!
//! | direction | message |
//! |---|---|
//! | plant → controller, once | [`Hello`]: `{"type":"hello","dt":0.02,"p_max_kpa":241.0,"channels":3,"t":0.0,"tip_mm":[x,y,z],"pressure_kpa":[p1,p2,p3]}` |
//! | controller → plant | [`Step`]: `{"type":"step","pressure_cmd_kpa":[p1,p2,p3]}` |
//! | plant → controller, per step | [`MeasurementMsg`]: `{"type":"measurement","t":T,"tip_mm":[x,y,z] or null,"pressure_kpa":[p1,p2,p3]}` |
//! | controller → plant, last | [`Message::Stop`]: `{"type":"stop"}` |
//!
//! Units: kPa gauge, mm, s. `tip_mm` is `null` when there is no tip measurement this sample;
//! the field itself must be present.
//!
//! The serde types serialize to exactly these lines. To *read* a line, use the validators
//! ([`parse_line`], [`expect_hello`], [`expect_measurement`], [`expect_command`]): they parse
//! and check everything, and their [`ProtocolError`] names the line number, quotes the line
//! (truncated to [`EXCERPT_CHARS`] characters) and says precisely what is wrong.

use std::fmt;

use nalgebra::Vector3;
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{Map, Value};
use softctl_core::chambers::Pressures;
use softctl_core::{Measurement, PlantInfo};

/// The most pressure channels (chambers) the protocol carries; a plant says how many it
/// has in its hello (`channels`), and every pressure array then has that many entries.
pub const MAX_CHANNELS: u64 = softctl_core::chambers::MAX_CHANNELS as u64;

/// Longest excerpt of an offending line quoted in a [`ProtocolError`], in characters.
pub const EXCERPT_CHARS: usize = 200;

/// The first line a plant writes: its sample period, pressure limit and first measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hello {
    /// Sample period, s. Positive.
    pub dt: f64,
    /// Largest pressure the plant accepts, kPa gauge. Positive.
    pub p_max_kpa: f64,
    /// Number of pressure channels n, 1 to 8 (the paper's actuator: 3); `pressure_kpa`
    /// and every later pressure array have n entries.
    pub channels: u64,
    /// Time of the initial measurement, s.
    pub t: f64,
    /// Initial tip position, mm, actuator frame; `None` (JSON `null`) if not measured.
    #[serde(deserialize_with = "present_or_null")]
    pub tip_mm: Option<[f64; 3]>,
    /// Initial chamber pressures, kPa gauge (n).
    pub pressure_kpa: Pressures,
    /// Optional human-readable name of the plant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

/// A command from the controller: hold these pressures for one period `dt`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    /// Commanded chamber pressures, kPa gauge (n).
    pub pressure_cmd_kpa: Pressures,
}

/// The plant's answer to a [`Step`]: the sample taken at the end of the held period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementMsg {
    /// Time of the sample, s. Must be the previous sample's `t` plus `dt` (within `dt/2`).
    pub t: f64,
    /// Tip position, mm, actuator frame; `None` (JSON `null`): no tip measurement this sample.
    #[serde(deserialize_with = "present_or_null")]
    pub tip_mm: Option<[f64; 3]>,
    /// Measured chamber pressures, kPa gauge (n).
    pub pressure_kpa: Pressures,
}

/// Any protocol message, as one JSON line with a `"type"` tag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum Message {
    /// `{"type":"hello",...}`, plant → controller, first line.
    Hello(Hello),
    /// `{"type":"step",...}`, controller → plant.
    Step(Step),
    /// `{"type":"measurement",...}`, plant → controller, one per step.
    Measurement(MeasurementMsg),
    /// `{"type":"stop"}`, controller → plant, last line.
    Stop,
}

/// `Option<T>` whose field must be present (it may be `null`).
fn present_or_null<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Option::<T>::deserialize(d)
}

impl Message {
    /// The message's `"type"` tag.
    pub fn kind(&self) -> &'static str {
        match self {
            Message::Hello(_) => "hello",
            Message::Step(_) => "step",
            Message::Measurement(_) => "measurement",
            Message::Stop => "stop",
        }
    }

    /// The message as one JSON line, without the trailing newline.
    ///
    /// Fails with [`Problem::NonFinite`] if a number is NaN or infinite (JSON has no such
    /// numbers; serde_json would silently write `null`).
    pub fn to_line(&self) -> Result<String, Problem> {
        self.check()?;
        serde_json::to_string(self).map_err(|e| Problem::Json(e.to_string()))
    }

    /// Checks the content of a message: finite numbers and, for a hello, `channels = 3`,
    /// positive `dt` and `p_max_kpa`.
    pub fn check(&self) -> Result<(), Problem> {
        match self {
            Message::Hello(h) => h.check(),
            Message::Step(s) => finite_array("pressure_cmd_kpa", s.pressure_cmd_kpa.as_slice()),
            Message::Measurement(m) => m.check(),
            Message::Stop => Ok(()),
        }
    }
}

impl Hello {
    /// The hello a server writes for `info` (`name` = the plant's description).
    pub fn from_info(info: &PlantInfo) -> Self {
        let m = MeasurementMsg::from_measurement(&info.initial);
        Hello {
            dt: info.dt,
            p_max_kpa: info.p_max,
            channels: m.pressure_kpa.len() as u64,
            t: m.t,
            tip_mm: m.tip_mm,
            pressure_kpa: m.pressure_kpa,
            name: Some(info.description.clone()),
        }
    }

    /// The initial measurement carried by the hello.
    pub fn initial(&self) -> Measurement {
        MeasurementMsg {
            t: self.t,
            tip_mm: self.tip_mm,
            pressure_kpa: self.pressure_kpa,
        }
        .to_measurement()
    }

    /// Checks `channels` (1 to 8, and as many entries in `pressure_kpa`), `dt > 0`,
    /// `p_max_kpa > 0` and that every number is finite.
    pub fn check(&self) -> Result<(), Problem> {
        if !(1..=MAX_CHANNELS).contains(&self.channels) {
            return Err(Problem::Channels(self.channels));
        }
        if self.pressure_kpa.len() as u64 != self.channels {
            return Err(Problem::ChannelCount {
                field: "pressure_kpa",
                len: self.pressure_kpa.len(),
                channels: self.channels as usize,
            });
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(Problem::DtNotPositive(self.dt));
        }
        if !(self.p_max_kpa.is_finite() && self.p_max_kpa > 0.0) {
            return Err(Problem::PMaxNotPositive(self.p_max_kpa));
        }
        finite("t", None, self.t)?;
        if let Some(tip) = &self.tip_mm {
            finite_array("tip_mm", tip)?;
        }
        finite_array("pressure_kpa", self.pressure_kpa.as_slice())
    }
}

impl MeasurementMsg {
    /// The wire form of `m`.
    pub fn from_measurement(m: &Measurement) -> Self {
        MeasurementMsg {
            t: m.t,
            tip_mm: m.tip.map(|p| [p[0], p[1], p[2]]),
            pressure_kpa: m.pressure,
        }
    }

    /// The measurement as the core type.
    pub fn to_measurement(&self) -> Measurement {
        Measurement {
            t: self.t,
            tip: self.tip_mm.map(Vector3::from),
            pressure: self.pressure_kpa,
        }
    }

    /// Checks that every number is finite.
    pub fn check(&self) -> Result<(), Problem> {
        finite("t", None, self.t)?;
        if let Some(tip) = &self.tip_mm {
            finite_array("tip_mm", tip)?;
        }
        finite_array("pressure_kpa", self.pressure_kpa.as_slice())
    }

    /// Checks that the measurement has the plant's `channels` pressures.
    pub fn check_channels(&self, channels: usize) -> Result<(), Problem> {
        if self.pressure_kpa.len() == channels {
            Ok(())
        } else {
            Err(Problem::ChannelCount {
                field: "pressure_kpa",
                len: self.pressure_kpa.len(),
                channels,
            })
        }
    }
}

fn finite(field: &'static str, index: Option<usize>, value: f64) -> Result<(), Problem> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Problem::NonFinite {
            field,
            index,
            value,
        })
    }
}

fn finite_array(field: &'static str, a: &[f64]) -> Result<(), Problem> {
    a.iter()
        .enumerate()
        .try_for_each(|(i, &v)| finite(field, Some(i), v))
}

/// What is wrong with a line. Its `Display` is one phrase, e.g. ``missing field `tip_mm` in
/// the measurement``.
#[derive(Debug, Clone, PartialEq)]
pub enum Problem {
    /// The line is not valid UTF-8.
    NotUtf8,
    /// The line is not JSON; the parser's message (with the column).
    NotJson(String),
    /// The line is JSON but not an object.
    NotObject,
    /// The object has no `"type"` field.
    MissingType,
    /// `"type"` is not a string.
    TypeNotString,
    /// `"type"` names no message of the protocol (as found, control characters escaped,
    /// cut to 40 characters).
    UnknownType(String),
    /// A known message type, but not one expected here.
    UnexpectedType {
        /// What was expected here (e.g. "`measurement`").
        expected: &'static str,
        /// The type that came.
        got: String,
    },
    /// A field is missing, unknown, or of the wrong JSON type (serde's message).
    Field {
        /// The message type.
        kind: &'static str,
        /// What is wrong, e.g. ``missing field `tip_mm` ``.
        detail: String,
    },
    /// An array field with a number of entries no plant has (a tip of other than 3, a
    /// pressure array of none or more than 8).
    WrongLength {
        /// The field.
        field: &'static str,
        /// Its number of entries.
        len: usize,
    },
    /// A pressure array with another number of entries than the plant's `channels`.
    ChannelCount {
        /// The field.
        field: &'static str,
        /// Its number of entries.
        len: usize,
        /// The plant's `channels`.
        channels: usize,
    },
    /// A number is NaN or infinite.
    NonFinite {
        /// The field.
        field: &'static str,
        /// Index in the array field, 0-based, if the field is an array.
        index: Option<usize>,
        /// The value.
        value: f64,
    },
    /// `channels` is not 3.
    Channels(u64),
    /// `dt` is not a positive number.
    DtNotPositive(f64),
    /// `dt` differs from the period the controller runs at.
    DtMismatch {
        /// The plant's `dt`, s.
        got: f64,
        /// The expected `dt`, s.
        expected: f64,
        /// The tolerance, s.
        tolerance: f64,
    },
    /// `p_max_kpa` is not a positive number.
    PMaxNotPositive(f64),
    /// `t` does not increase.
    TimeNotIncreasing {
        /// This sample's `t`, s.
        t: f64,
        /// The previous sample's `t`, s.
        prev: f64,
    },
    /// `t` increases but is not the previous `t` plus `dt` within `dt/2`.
    TimeOffGrid {
        /// This sample's `t`, s.
        t: f64,
        /// The previous sample's `t`, s.
        prev: f64,
        /// The sample period, s.
        dt: f64,
    },
    /// A step command outside `[0, p_max]`.
    CommandOutOfRange {
        /// Chamber, 1-based.
        channel: usize,
        /// The commanded value, kPa.
        value: f64,
        /// The limit, kPa.
        p_max: f64,
    },
    /// The line is longer than the reader accepts.
    TooLong(usize),
    /// serde_json could not write a message.
    Json(String),
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Problem::NotUtf8 => write!(f, "not valid UTF-8"),
            Problem::NotJson(e) => write!(f, "not JSON ({e})"),
            Problem::NotObject => write!(f, "not a JSON object"),
            Problem::MissingType => write!(f, "no `type` field"),
            Problem::TypeNotString => write!(f, "`type` is not a string"),
            Problem::UnknownType(t) => write!(
                f,
                "unknown message type `{t}` (expected hello, step, measurement or stop)"
            ),
            Problem::UnexpectedType { expected, got } => {
                write!(f, "unexpected message type `{got}`, expected {expected}")
            }
            Problem::Field { kind, detail } => write!(f, "{detail} in the {kind}"),
            Problem::WrongLength { field, len } => {
                let expected = if *field == "tip_mm" {
                    "3".to_string()
                } else {
                    format!("1 to {MAX_CHANNELS}")
                };
                write!(f, "`{field}` has {len} entries, expected {expected}")
            }
            Problem::ChannelCount {
                field,
                len,
                channels,
            } => {
                write!(
                    f,
                    "`{field}` has {len} entries, but the plant has {channels} channels"
                )
            }
            Problem::NonFinite {
                field,
                index: Some(i),
                value,
            } => {
                write!(f, "non-finite value {value} in `{field}[{i}]`")
            }
            Problem::NonFinite {
                field,
                index: None,
                value,
            } => {
                write!(f, "non-finite value {value} in `{field}`")
            }
            Problem::Channels(c) => write!(f, "`channels` is {c}, expected 1 to {MAX_CHANNELS}"),
            Problem::DtNotPositive(dt) => write!(f, "`dt` is {dt}, must be positive"),
            Problem::DtMismatch {
                got,
                expected,
                tolerance,
            } => write!(
                f,
                "`dt` is {got} s, but the controller runs at dt = {expected} s (tolerance {tolerance} s)"
            ),
            Problem::PMaxNotPositive(p) => write!(f, "`p_max_kpa` is {p}, must be positive"),
            Problem::TimeNotIncreasing { t, prev } => {
                write!(f, "`t` = {t} s is not after the previous t = {prev} s")
            }
            Problem::TimeOffGrid { t, prev, dt } => write!(
                f,
                "`t` = {t} s, expected previous t + dt = {} s (within dt/2 = {} s)",
                prev + dt,
                dt / 2.0
            ),
            Problem::CommandOutOfRange {
                channel,
                value,
                p_max,
            } => write!(
                f,
                "pressure command for chamber {channel} is {value} kPa, outside [0, {p_max}]"
            ),
            Problem::TooLong(n) => write!(f, "line longer than {n} bytes"),
            Problem::Json(e) => write!(f, "could not write JSON: {e}"),
        }
    }
}

impl std::error::Error for Problem {}

/// Which stream a line came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// The plant's stdout, as read by the controller (`exec:` plants).
    PlantOutput,
    /// The controller's commands, as read by the server (`softctl serve-plant`).
    Input,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Origin::PlantOutput => "plant output",
            Origin::Input => "input",
        })
    }
}

/// A protocol violation: which line, what it said, and what is wrong with it.
///
/// Displays as one line, e.g. ``plant output line 3 (answer to step 2): missing field `tip_mm`
/// in the measurement; the line was: {"type":"measurement","t":0.04,...}``.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin} line {line_no}{context}: {problem}; the line was: {excerpt}")]
pub struct ProtocolError {
    /// The stream the line came from.
    pub origin: Origin,
    /// Line number in that stream, 1-based.
    pub line_no: usize,
    /// The line, control characters escaped, truncated to [`EXCERPT_CHARS`] characters.
    pub excerpt: String,
    /// What is wrong.
    pub problem: Problem,
    /// Extra context after the line number, e.g. `" (answer to step 2)"`; may be empty.
    pub context: String,
}

impl ProtocolError {
    /// An error about `line`, number `line_no` of `origin`.
    pub fn new(origin: Origin, line_no: usize, line: &str, problem: Problem) -> Self {
        ProtocolError {
            origin,
            line_no,
            excerpt: excerpt(line),
            problem,
            context: String::new(),
        }
    }

    /// Sets the context shown after the line number (`" (answer to step 2)"`).
    pub fn with_context(mut self, context: impl Into<String>) -> Self {
        self.context = context.into();
        self
    }
}

/// `line` with control characters escaped, cut to [`EXCERPT_CHARS`] characters (then
/// followed by `… (N bytes)`).
pub fn excerpt(line: &str) -> String {
    let mut out = String::new();
    for (i, c) in line.chars().enumerate() {
        if i >= EXCERPT_CHARS {
            out.push_str(&format!("… ({} bytes)", line.len()));
            return out;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    if out.is_empty() {
        out.push_str("(empty)");
    }
    out
}

/// Text from the line (a `type`, a field name inside serde's message) made fit for a
/// one-line error: control characters escaped (a JSON string may hold `\n`), at most
/// `max` characters, then `…`.
fn one_line(text: &str, max: usize) -> String {
    let mut out = String::new();
    for (i, c) in text.chars().enumerate() {
        if i >= max {
            out.push('…');
            break;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// Longest `type` quoted in an error, characters.
const TYPE_CHARS: usize = 40;

/// Longest serde message quoted in an error, characters (it may quote a field name).
const DETAIL_CHARS: usize = 300;

/// The serde_json message without its `at line 1 column N` (one line is parsed at a time),
/// with `at column N` instead; one line, at most [`DETAIL_CHARS`] characters.
fn json_error(e: &serde_json::Error) -> String {
    let s = e.to_string();
    let s = match s.rfind(" at line ") {
        Some(i) if e.column() > 0 => format!("{} at column {}", &s[..i], e.column()),
        Some(i) => s[..i].to_string(),
        None => s,
    };
    one_line(&s, DETAIL_CHARS)
}

/// Wire form of the array fields: any length, so a wrong length gets its own message.
type Arr = Vec<f64>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHello {
    dt: f64,
    p_max_kpa: f64,
    channels: u64,
    t: f64,
    #[serde(deserialize_with = "present_or_null")]
    tip_mm: Option<Arr>,
    pressure_kpa: Arr,
    #[serde(default)]
    name: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStep {
    pressure_cmd_kpa: Arr,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMeasurement {
    t: f64,
    #[serde(deserialize_with = "present_or_null")]
    tip_mm: Option<Arr>,
    pressure_kpa: Arr,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStop {}

fn three(field: &'static str, a: Arr) -> Result<[f64; 3], Problem> {
    let len = a.len();
    <[f64; 3]>::try_from(a).map_err(|_| Problem::WrongLength { field, len })
}

/// A pressure array of 1 to 8 entries (the plant's count is checked by the session).
fn pressures(field: &'static str, a: Arr) -> Result<Pressures, Problem> {
    Pressures::from_slice(&a).map_err(|_| Problem::WrongLength {
        field,
        len: a.len(),
    })
}

fn fields<T: for<'de> Deserialize<'de>>(
    kind: &'static str,
    map: Map<String, Value>,
) -> Result<T, Problem> {
    serde_json::from_value(Value::Object(map)).map_err(|e| Problem::Field {
        kind,
        detail: json_error(&e),
    })
}

/// Parses and checks one line as any protocol message.
///
/// Checks: valid JSON object, a known `type`, exactly the fields of that type (none
/// missing — `tip_mm` must be present even when `null` — none unknown, right JSON types),
/// arrays of 3 entries, finite numbers, and for a hello `channels = 3`, `dt > 0`,
/// `p_max_kpa > 0`. Leading and trailing whitespace is ignored.
///
/// ```
/// use softctl_hw::protocol::{parse_line, Message, Problem};
/// let m = parse_line(r#"{"type":"step","pressure_cmd_kpa":[0,120,241]}"#).unwrap();
/// assert!(matches!(m, Message::Step(_)));
/// let e = parse_line(r#"{"type":"measurement","t":0.02,"pressure_kpa":[0,0,0]}"#);
/// assert_eq!(e.unwrap_err().to_string(), "missing field `tip_mm` in the measurement");
/// ```
pub fn parse_line(line: &str) -> Result<Message, Problem> {
    let value: Value =
        serde_json::from_str(line.trim()).map_err(|e| Problem::NotJson(json_error(&e)))?;
    let Value::Object(mut map) = value else {
        return Err(Problem::NotObject);
    };
    let kind = match map.remove("type") {
        None => return Err(Problem::MissingType),
        Some(Value::String(s)) => s,
        Some(_) => return Err(Problem::TypeNotString),
    };
    let msg = match kind.as_str() {
        "hello" => {
            let r: RawHello = fields("hello", map)?;
            Message::Hello(Hello {
                dt: r.dt,
                p_max_kpa: r.p_max_kpa,
                channels: r.channels,
                t: r.t,
                tip_mm: r.tip_mm.map(|a| three("tip_mm", a)).transpose()?,
                pressure_kpa: pressures("pressure_kpa", r.pressure_kpa)?,
                name: r.name,
            })
        }
        "step" => {
            let r: RawStep = fields("step", map)?;
            Message::Step(Step {
                pressure_cmd_kpa: pressures("pressure_cmd_kpa", r.pressure_cmd_kpa)?,
            })
        }
        "measurement" => {
            let r: RawMeasurement = fields("measurement", map)?;
            Message::Measurement(MeasurementMsg {
                t: r.t,
                tip_mm: r.tip_mm.map(|a| three("tip_mm", a)).transpose()?,
                pressure_kpa: pressures("pressure_kpa", r.pressure_kpa)?,
            })
        }
        "stop" => {
            let _: RawStop = fields("stop", map)?;
            Message::Stop
        }
        _ => return Err(Problem::UnknownType(one_line(&kind, TYPE_CHARS))),
    };
    msg.check()?;
    Ok(msg)
}

/// Checks that a sample at `t` may follow one at `prev` with period `dt`: `t > prev` and
/// `|t − (prev + dt)| ≤ dt/2`.
pub fn check_time(t: f64, prev: f64, dt: f64) -> Result<(), Problem> {
    if t <= prev {
        return Err(Problem::TimeNotIncreasing { t, prev });
    }
    if (t - (prev + dt)).abs() > dt / 2.0 {
        return Err(Problem::TimeOffGrid { t, prev, dt });
    }
    Ok(())
}

/// Validates line `line_no` of a plant's output as its hello (see [`parse_line`] for the
/// checks).
pub fn expect_hello(line_no: usize, line: &str) -> Result<Hello, ProtocolError> {
    let err = |p| ProtocolError::new(Origin::PlantOutput, line_no, line, p);
    match parse_line(line).map_err(err)? {
        Message::Hello(h) => Ok(h),
        other => Err(err(Problem::UnexpectedType {
            expected: "`hello` (the plant's first line)",
            got: other.kind().to_string(),
        })),
    }
}

/// Validates line `line_no` of a plant's output as the measurement following a sample at
/// `prev_t` with period `dt` (see [`parse_line`] and [`check_time`] for the checks).
pub fn expect_measurement(
    line_no: usize,
    line: &str,
    prev_t: f64,
    dt: f64,
) -> Result<MeasurementMsg, ProtocolError> {
    let err = |p| ProtocolError::new(Origin::PlantOutput, line_no, line, p);
    match parse_line(line).map_err(err)? {
        Message::Measurement(m) => {
            check_time(m.t, prev_t, dt).map_err(err)?;
            Ok(m)
        }
        other => Err(err(Problem::UnexpectedType {
            expected: "`measurement`",
            got: other.kind().to_string(),
        })),
    }
}

/// Validates line `line_no` of a controller's commands: a [`Message::Step`] or
/// [`Message::Stop`].
pub fn expect_command(line_no: usize, line: &str) -> Result<Message, ProtocolError> {
    let err = |p| ProtocolError::new(Origin::Input, line_no, line, p);
    match parse_line(line).map_err(err)? {
        m @ (Message::Step(_) | Message::Stop) => Ok(m),
        other => Err(err(Problem::UnexpectedType {
            expected: "`step` or `stop`",
            got: other.kind().to_string(),
        })),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HELLO: &str = r#"{"type":"hello","dt":0.02,"p_max_kpa":241.0,"channels":3,"t":0.0,"tip_mm":[1,2,150],"pressure_kpa":[0,0,0]}"#;

    fn problem(line: &str) -> String {
        parse_line(line).unwrap_err().to_string()
    }

    /// Found by fuzzing (fuzz/, target exec_protocol): a `type` or a field name holding an
    /// escaped newline made the error two lines; a long one made it as long as the line.
    #[test]
    fn text_from_the_line_is_quoted_on_one_line() {
        let crash = r#"{"type":"measurem\nt","t":0.14,"tip_mm":[1.25,-0.1]}"#;
        assert_eq!(
            problem(crash),
            "unknown message type `measurem\\nt` (expected hello, step, measurement or stop)"
        );
        let e = expect_measurement(4, crash, 0.12, 0.02)
            .unwrap_err()
            .to_string();
        assert!(!e.contains('\n'), "{e}");
        let field = r#"{"type":"stop","a\u0007\r\nb":1}"#;
        assert_eq!(
            problem(field),
            "unknown field `a\\u{7}\\r\\nb`, there are no fields in the stop"
        );
        let long = format!(r#"{{"type":"{}"}}"#, "x".repeat(100_000));
        let e = problem(&long);
        assert!(e.len() < 200, "{} bytes", e.len());
        assert!(e.contains("xxx…`"), "{e}");
        let long = format!(r#"{{"type":"stop","{}":1}}"#, "y".repeat(100_000));
        assert!(problem(&long).len() < 400);
    }

    #[test]
    fn parses_every_message_type() {
        let Message::Hello(h) = parse_line(HELLO).unwrap() else {
            panic!("not a hello")
        };
        assert_eq!(h.tip_mm, Some([1.0, 2.0, 150.0]));
        assert_eq!(h.channels, 3);
        assert!(h.name.is_none());
        let named = r#"{"type":"hello","name":"rig A","dt":0.02,"p_max_kpa":200,"channels":3,"t":0,"tip_mm":null,"pressure_kpa":[0,0,0]}"#;
        let Message::Hello(h) = parse_line(named).unwrap() else {
            panic!("not a hello")
        };
        assert_eq!(h.name.as_deref(), Some("rig A"));
        assert!(h.tip_mm.is_none());
        assert!(matches!(
            parse_line(r#"{"type":"step","pressure_cmd_kpa":[1,2,3]}"#).unwrap(),
            Message::Step(Step { pressure_cmd_kpa }) if pressure_cmd_kpa.as_slice() == [1.0, 2.0, 3.0]
        ));
        let m = r#" {"type":"measurement","t":0.02,"tip_mm":null,"pressure_kpa":[1,2,3]} "#;
        assert!(matches!(parse_line(m).unwrap(), Message::Measurement(_)));
        assert_eq!(parse_line(r#"{"type":"stop"}"#).unwrap(), Message::Stop);
    }

    #[test]
    fn serializes_to_the_documented_lines() {
        let step = Message::Step(Step {
            pressure_cmd_kpa: Pressures::three([0.0, 120.5, 241.0]),
        });
        assert_eq!(
            step.to_line().unwrap(),
            r#"{"type":"step","pressure_cmd_kpa":[0.0,120.5,241.0]}"#
        );
        assert_eq!(Message::Stop.to_line().unwrap(), r#"{"type":"stop"}"#);
        let m = Message::Measurement(MeasurementMsg {
            t: 0.04,
            tip_mm: None,
            pressure_kpa: Pressures::three([1.0, 2.0, 3.0]),
        });
        assert_eq!(
            m.to_line().unwrap(),
            r#"{"type":"measurement","t":0.04,"tip_mm":null,"pressure_kpa":[1.0,2.0,3.0]}"#
        );
        let Message::Hello(h) = parse_line(HELLO).unwrap() else {
            panic!("not a hello")
        };
        let line = Message::Hello(h.clone()).to_line().unwrap();
        assert!(!line.contains("name"), "{line}");
        assert_eq!(parse_line(&line).unwrap(), Message::Hello(h.clone()));
        // The serde derive reads what it writes, too.
        let back: Message = serde_json::from_str(&line).unwrap();
        assert_eq!(back, Message::Hello(h));
    }

    #[test]
    fn refuses_to_write_non_finite_numbers() {
        let m = Message::Measurement(MeasurementMsg {
            t: 0.02,
            tip_mm: Some([0.0, f64::NAN, 0.0]),
            pressure_kpa: Pressures::zeros(softctl_core::Channels::THREE),
        });
        assert_eq!(
            m.to_line().unwrap_err().to_string(),
            "non-finite value NaN in `tip_mm[1]`"
        );
    }

    #[test]
    fn says_precisely_what_is_wrong() {
        assert!(problem("hello").starts_with("not JSON (expected value at column 1"));
        assert!(problem(r#"{"type":"measurement","t":NaN}"#).starts_with("not JSON"));
        assert_eq!(problem("[1,2]"), "not a JSON object");
        assert_eq!(problem(r#"{"t":0}"#), "no `type` field");
        assert_eq!(problem(r#"{"type":3}"#), "`type` is not a string");
        assert!(problem(r#"{"type":"hi"}"#).starts_with("unknown message type `hi`"));
        let tip = HELLO.replace("tip_mm", "tip");
        assert!(
            problem(&tip).starts_with("unknown field `tip`"),
            "{}",
            problem(&tip)
        );
        assert_eq!(
            problem(r#"{"type":"measurement","t":0.02,"pressure_kpa":[0,0,0]}"#),
            "missing field `tip_mm` in the measurement"
        );
        assert_eq!(
            problem(r#"{"type":"measurement","t":0.02,"tip_mm":[1,2],"pressure_kpa":[0,0,0]}"#),
            "`tip_mm` has 2 entries, expected 3"
        );
        assert!(
            problem(r#"{"type":"measurement","t":"0","tip_mm":null,"pressure_kpa":[0,0,0]}"#)
                .starts_with("invalid type: string \"0\", expected f64")
        );
        assert_eq!(
            problem(&HELLO.replace("\"channels\":3", "\"channels\":2")),
            "`pressure_kpa` has 3 entries, but the plant has 2 channels"
        );
        assert_eq!(
            problem(&HELLO.replace("\"channels\":3", "\"channels\":9")),
            "`channels` is 9, expected 1 to 8"
        );
        assert_eq!(
            problem(r#"{"type":"step","pressure_cmd_kpa":[]}"#),
            "`pressure_cmd_kpa` has 0 entries, expected 1 to 8"
        );
        assert_eq!(
            problem(&HELLO.replace("0.02", "0")),
            "`dt` is 0, must be positive"
        );
        assert_eq!(
            problem(&HELLO.replace("241.0", "-1")),
            "`p_max_kpa` is -1, must be positive"
        );
        assert!(problem(r#"{"type":"stop","now":true}"#).starts_with("unknown field `now`"));
        assert!(
            problem(r#"{"type":"measurement","t":1e999,"tip_mm":null,"pressure_kpa":[0,0,0]}"#)
                .starts_with("not JSON (number out of range")
        );
    }

    #[test]
    fn checks_the_time_grid() {
        assert!(check_time(0.02, 0.0, 0.02).is_ok());
        assert!(check_time(0.029, 0.0, 0.02).is_ok());
        assert!(matches!(
            check_time(0.0, 0.0, 0.02),
            Err(Problem::TimeNotIncreasing { .. })
        ));
        assert!(matches!(
            check_time(0.04, 0.0, 0.02),
            Err(Problem::TimeOffGrid { .. })
        ));
        let e = check_time(0.05, 0.0, 0.02).unwrap_err().to_string();
        assert_eq!(
            e,
            "`t` = 0.05 s, expected previous t + dt = 0.02 s (within dt/2 = 0.01 s)"
        );
    }

    #[test]
    fn errors_name_and_quote_the_line() {
        let e = expect_measurement(7, HELLO, 0.0, 0.02).unwrap_err();
        assert_eq!(e.line_no, 7);
        let s = e.to_string();
        assert!(
            s.starts_with("plant output line 7: unexpected message type `hello`"),
            "{s}"
        );
        assert!(s.ends_with(HELLO), "{s}");
        let e = expect_hello(1, r#"{"type":"stop"}"#)
            .unwrap_err()
            .with_context(" (first line)");
        assert!(
            e.to_string()
                .starts_with("plant output line 1 (first line): unexpected")
        );
        let e = expect_command(4, HELLO).unwrap_err().to_string();
        assert!(
            e.starts_with(
                "input line 4: unexpected message type `hello`, expected `step` or `stop`"
            ),
            "{e}"
        );
        let long = format!("{{\"type\":\"x{}\"}}", "y".repeat(1000));
        let e = expect_hello(1, &long).unwrap_err();
        assert_eq!(
            e.excerpt.chars().count(),
            EXCERPT_CHARS + " (1012 bytes)".len() + 1
        );
        assert!(e.excerpt.ends_with("… (1012 bytes)"), "{}", e.excerpt);
        assert_eq!(excerpt("a\tb\u{1b}"), "a\\tb\\u{1b}");
        assert_eq!(excerpt(""), "(empty)");
    }

    #[test]
    fn measurement_round_trips_through_the_core_type() {
        let m = Measurement {
            t: 0.5,
            tip: Some(Vector3::new(1.0, -2.0, 3.0)),
            pressure: Pressures::three([4.0, 5.0, 6.0]),
        };
        assert_eq!(MeasurementMsg::from_measurement(&m).to_measurement(), m);
        let none = Measurement { tip: None, ..m };
        assert_eq!(MeasurementMsg::from_measurement(&none).tip_mm, None);
    }
}
